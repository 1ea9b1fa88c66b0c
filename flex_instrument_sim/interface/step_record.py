"""A StepOutput as bytes and back, exactly: what the real-time loop hands to the recording's
writer process, which serializes the outputs from it (bag/recording_process.py). Packing is the
arrays' bytes and one struct of the scalars, a few microseconds, where serializing every output
costs the loop some hundred.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import struct

import numpy as np

from ..physics import DriveMode, StepOutput
from ..physics.spatial.model import SpatialStepOutput

_MODES = list(DriveMode)


@dataclasses.dataclass(frozen=True)
class StepRecord:
    """The byte layout of the StepOutputs of one plant (planar, or spatial: SpatialStepOutput): its
    array fields (name, numpy dtype, shape) in order, then its scalar fields (name, struct code:
    d float, q int, m drive mode)."""

    arrays: tuple[tuple[str, str, tuple[int, ...]], ...]
    scalars: tuple[tuple[str, str], ...]
    spatial: bool = False

    @classmethod
    def like(cls, out: StepOutput) -> "StepRecord":
        """The layout of outputs shaped like out (the plant's first output); a field out leaves
        None (one the plant fills, of a model's output) is not packed and unpacks as None."""
        arrays, scalars = [], []
        for field in dataclasses.fields(out):
            value = getattr(out, field.name)
            if value is None:
                continue
            if isinstance(value, np.ndarray):
                arrays.append((field.name, value.dtype.str, tuple(value.shape)))
            else:
                scalars.append((field.name, "m" if isinstance(value, DriveMode) else "q" if isinstance(value, int) else "d"))
        return cls(tuple(arrays), tuple(scalars), isinstance(out, SpatialStepOutput))

    @classmethod
    def from_json(cls, data: dict) -> "StepRecord":
        return cls(tuple((name, dtype, tuple(shape)) for name, dtype, shape in data["arrays"]),
                   tuple((name, code) for name, code in data["scalars"]), data["spatial"])

    def to_json(self) -> dict:
        return {"arrays": [list(a) for a in self.arrays], "scalars": [list(s) for s in self.scalars],
                "spatial": self.spatial}

    @functools.cached_property
    def _scalar_struct(self) -> struct.Struct:
        return struct.Struct("<" + "".join("q" if code == "m" else code for _, code in self.scalars))

    def pack(self, out: StepOutput) -> bytes:
        scalars = [_MODES.index(getattr(out, name)) if code == "m" else getattr(out, name) for name, code in self.scalars]
        return b"".join([getattr(out, name).tobytes() for name, _, _ in self.arrays]) + self._scalar_struct.pack(*scalars)

    def unpack(self, data: bytes) -> StepOutput:
        """The StepOutput that was packed (arrays read-only, over data)."""
        values: dict = {}
        offset = 0
        for name, dtype, shape in self.arrays:
            array = np.frombuffer(data, dtype, math.prod(shape), offset).reshape(shape)
            values[name] = array
            offset += array.nbytes
        for (name, code), value in zip(self.scalars, self._scalar_struct.unpack_from(data, offset)):
            values[name] = _MODES[value] if code == "m" else value
        return (SpatialStepOutput if self.spatial else StepOutput)(**values)
