"""Named layouts of the packed arrays that the compiled kernels share with the typed classes.

`Indices` names the entries of a vector (or the rows or columns of a table): an `IntEnum` whose
members written with `auto()` are 0, 1, 2, ... in order, so that its length is the size of the
layout. numba reads the members as compile-time integer constants.

`pack_blocks` lays named arrays of given shapes one after another into one flat array and keeps
their offsets by name, so that no offset is computed by hand.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum
from typing import Sequence


class Indices(IntEnum):
    """Base of the index enums: auto() numbers the members 0, 1, 2, ... in order."""

    @staticmethod
    def _generate_next_value_(name: str, start: int, count: int, last_values: list) -> int:
        return count


@dataclass(frozen=True)
class BlockLayout:
    """Named blocks packed one after another: the offset (entries) and shape of each, and the
    total size of the flat array."""

    offsets: dict[str, int]
    shapes: dict[str, tuple[int, ...]]
    size: int


def pack_blocks(blocks: Sequence[tuple[str, tuple[int, ...]]]) -> BlockLayout:
    """Offsets of the (name, shape) blocks laid out in the given order, without gaps."""
    offsets: dict[str, int] = {}
    shapes: dict[str, tuple[int, ...]] = {}
    size = 0
    for name, shape in blocks:
        if name in offsets:
            raise ValueError(f"block {name!r} appears twice in the layout")
        offsets[name], shapes[name] = size, tuple(shape)
        size += math.prod(shape)
    return BlockLayout(offsets, shapes, size)
