"""CDR layouts of fixed-shape messages: one description that both encodes and decodes them.

Plain CDR as ROS 2 writes it: a 4-byte encapsulation header (00 01 00 00: little-endian), then the
fields in order, each primitive aligned to its own size counted from after the header; a string
is a uint32 length (NUL included) and its bytes; a sequence is a uint32 count and its elements.

A `Layout` is built once per message shape (say, a PoseArray of 11 poses) by `LayoutBuilder`: the
constant parts (frame id, names, counts, labels) are written into a template, and the variable
parts are a stamp slot and runs of float64 slots. Encoding copies the template and packs the stamp
and the numbers in; decoding reads the same slots of many messages at once with numpy, after
checking that every constant byte matches the template (so a message of another shape is refused,
never misread). Padding bytes are zero, so equal values give equal bytes.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from functools import cached_property
from typing import Optional, Sequence

import numpy as np

#: Little-endian plain CDR.
ENCAPSULATION = b"\x00\x01\x00\x00"
_HEADER_BYTES = len(ENCAPSULATION)
_STAMP = struct.Struct("<iI")
_UINT32 = struct.Struct("<I")


class LayoutMismatch(ValueError):
    """Messages that do not have the layout they were decoded with; the message says how."""


def nanoseconds(time_s: float) -> int:
    """A time in seconds as integer nanoseconds (a stamp's, an MCAP log time), rounded."""
    return int(round(time_s * 1e9))


def stamp_parts(time_s: float) -> tuple[int, int]:
    """(sec, nanosec) of a time in seconds (>= 0), rounded to the nanosecond."""
    return divmod(nanoseconds(time_s), 1_000_000_000)


@dataclass(frozen=True)
class Decoded:
    """Numbers read from messages of one layout: stamps (s, None without a stamp slot) and
    values (messages, n_values) in slot order."""

    stamp_s: Optional[np.ndarray]
    values: np.ndarray


@dataclass(frozen=True)
class Layout:
    """A message shape: the serialized template, the stamp slot's offset (or None) and the runs
    (offset, count) of float64 slots, all in bytes from the start of the serialized message."""

    template: bytes
    stamp_offset: Optional[int]
    runs: tuple[tuple[int, int], ...]

    @cached_property
    def n_values(self) -> int:
        return sum(count for _, count in self.runs)

    def encode(self, values: np.ndarray, time_s: Optional[float] = None) -> bytes:
        """The serialized message with these float64 values (n_values, in slot order) and stamp."""
        data = bytearray(self.template)
        if self.stamp_offset is not None:
            _STAMP.pack_into(data, self.stamp_offset, *stamp_parts(time_s or 0.0))
        raw = np.ascontiguousarray(values, dtype="<f8").tobytes()
        if len(raw) != 8 * self.n_values:
            raise ValueError(f"{len(raw) // 8} values for a layout of {self.n_values}")
        start = 0
        for offset, count in self.runs:
            data[offset:offset + 8 * count] = raw[start:start + 8 * count]
            start += 8 * count
        return bytes(data)

    def values_of(self, data: bytes) -> tuple[float, ...]:
        """The float64 values of one serialized message of this layout (LayoutMismatch if its
        length or encapsulation differs); the constant bytes are not compared."""
        if len(data) != len(self.template) or data[:2] != ENCAPSULATION[:2]:
            raise LayoutMismatch(f"a message of {len(data)} bytes starting {bytes(data[:4]).hex()}: the layout has "
                                 f"{len(self.template)} bytes of little-endian plain CDR")
        values: tuple[float, ...] = ()
        for offset, count in self.runs:
            values += struct.unpack_from(f"<{count}d", data, offset)
        return values

    def _variable_mask(self) -> np.ndarray:
        mask = np.zeros(len(self.template), dtype=bool)
        if self.stamp_offset is not None:
            mask[self.stamp_offset:self.stamp_offset + _STAMP.size] = True
        for offset, count in self.runs:
            mask[offset:offset + 8 * count] = True
        return mask

    def decode(self, payloads: Sequence[bytes]) -> Decoded:
        """The stamps and values of many serialized messages of this layout; LayoutMismatch if
        any differs from the template in its length or in a constant byte."""
        length = len(self.template)
        lengths = {len(p) for p in payloads}
        if lengths - {length}:
            raise LayoutMismatch(f"message lengths {sorted(lengths)[:3]} bytes, the layout has {length}")
        block = np.frombuffer(b"".join(payloads), dtype=np.uint8).reshape(len(payloads), length)
        constant = ~self._variable_mask()
        template = np.frombuffer(self.template, dtype=np.uint8)
        differs = np.any(block[:, constant] != template[constant], axis=1)
        if differs.any():
            first = int(np.argmax(differs))
            raise LayoutMismatch(f"message {first} differs from the layout outside its numbers "
                                 "(another frame id, joint name, count or label)")
        stamp_s = None
        if self.stamp_offset is not None:
            sec = block[:, self.stamp_offset:self.stamp_offset + 4].copy().view("<i4")[:, 0]
            nanosec = block[:, self.stamp_offset + 4:self.stamp_offset + 8].copy().view("<u4")[:, 0]
            stamp_s = sec + nanosec * 1e-9
        values = np.concatenate([block[:, offset:offset + 8 * count].copy().view("<f8") for offset, count in self.runs],
                                axis=1) if self.runs else np.zeros((len(payloads), 0))
        return Decoded(stamp_s, values)


class LayoutBuilder:
    """Builds a Layout field by field, in the message definition's order."""

    def __init__(self) -> None:
        self._data = bytearray(ENCAPSULATION)
        self._stamp_offset: Optional[int] = None
        self._runs: list[tuple[int, int]] = []

    def _align(self, size: int) -> None:
        self._data += bytes(-(len(self._data) - _HEADER_BYTES) % size)

    def stamp(self) -> "LayoutBuilder":
        """builtin_interfaces/Time (int32 sec, uint32 nanosec): the message's one stamp slot."""
        if self._stamp_offset is not None:
            raise ValueError("a layout has at most one stamp slot")
        self._align(4)
        self._stamp_offset = len(self._data)
        self._data += bytes(_STAMP.size)
        return self

    def uint32(self, value: int) -> "LayoutBuilder":
        """A constant uint32 (also a sequence's element count)."""
        self._align(4)
        self._data += _UINT32.pack(value)
        return self

    def string(self, text: str) -> "LayoutBuilder":
        """A constant string."""
        encoded = text.encode() + b"\0"
        self.uint32(len(encoded))
        self._data += encoded
        return self

    def doubles(self, count: int) -> "LayoutBuilder":
        """count float64 slots in a row."""
        self._align(8)
        if self._runs and self._runs[-1][0] + 8 * self._runs[-1][1] == len(self._data):
            offset, previous = self._runs.pop()
            self._runs.append((offset, previous + count))
        else:
            self._runs.append((len(self._data), count))
        self._data += bytes(8 * count)
        return self

    def header(self, frame_id: str) -> "LayoutBuilder":
        """std_msgs/Header: the stamp slot and a constant frame id."""
        return self.stamp().string(frame_id)

    def build(self) -> Layout:
        return Layout(bytes(self._data), self._stamp_offset, tuple(self._runs))


# The message shapes the plant uses (each a function of what varies between plants).

def float64() -> Layout:
    """std_msgs/Float64."""
    return LayoutBuilder().doubles(1).build()


def clock() -> Layout:
    """rosgraph_msgs/Clock: the stamp alone."""
    return LayoutBuilder().stamp().build()


def stamped_doubles(count: int, frame_id: str) -> Layout:
    """A Header followed by count float64: PoseStamped (7), TwistStamped and WrenchStamped (6)."""
    return LayoutBuilder().header(frame_id).doubles(count).build()


def pose_array(n_poses: int, frame_id: str) -> Layout:
    """geometry_msgs/PoseArray of n_poses (7 float64 each: position, orientation quaternion)."""
    return LayoutBuilder().header(frame_id).uint32(n_poses).doubles(7 * n_poses).build()


def joint_state(names: Sequence[str], frame_id: str) -> Layout:
    """sensor_msgs/JointState with position, velocity and effort for each named joint."""
    builder = LayoutBuilder().header(frame_id).uint32(len(names))
    for name in names:
        builder.string(name)
    for _ in ("position", "velocity", "effort"):
        builder.uint32(len(names)).doubles(len(names))
    return builder.build()


def float64_multi_array(dimensions: Sequence[tuple[str, int, int]]) -> Layout:
    """std_msgs/Float64MultiArray with layout.dim = (label, size, stride) each, data_offset 0 and
    the product of the sizes as data."""
    builder = LayoutBuilder().uint32(len(dimensions))
    for label, size, stride in dimensions:
        builder.string(label).uint32(size).uint32(stride)
    count = int(np.prod([size for _, size, _ in dimensions])) if dimensions else 0
    return builder.uint32(0).uint32(count).doubles(count).build()


@dataclass(frozen=True)
class JointStateFields:
    """The joint names and the position, velocity and effort arrays of a sensor_msgs/JointState
    (each array may be empty or as long as the names)."""

    names: tuple[str, ...]
    position: tuple[float, ...]
    velocity: tuple[float, ...]
    effort: tuple[float, ...]


class _Reader:
    """Reads plain little-endian CDR field by field."""

    def __init__(self, data: bytes):
        if data[:2] != ENCAPSULATION[:2]:
            raise LayoutMismatch(f"encapsulation {data[:4].hex()} is not little-endian plain CDR")
        self._data, self._at = data, _HEADER_BYTES

    def _align(self, size: int) -> None:
        self._at += -(self._at - _HEADER_BYTES) % size

    def uint32(self) -> int:
        self._align(4)
        (value,) = _UINT32.unpack_from(self._data, self._at)
        self._at += 4
        return value

    def string(self) -> str:
        length = self.uint32()
        text = self._data[self._at:self._at + length - 1].decode()
        self._at += length
        return text

    def doubles(self) -> tuple[float, ...]:
        count = self.uint32()
        if count == 0:
            return ()  # no alignment: an empty sequence may end the message
        self._align(8)
        values = struct.unpack_from(f"<{count}d", self._data, self._at)
        self._at += 8 * count
        return values


def read_joint_state(data: bytes) -> JointStateFields:
    """The fields of a serialized sensor_msgs/JointState (LayoutMismatch if it is not one)."""
    try:
        reader = _Reader(data)
        reader.uint32(), reader.uint32(), reader.string()  # header: stamp, frame_id
        names = tuple(reader.string() for _ in range(reader.uint32()))
        return JointStateFields(names, reader.doubles(), reader.doubles(), reader.doubles())
    except (struct.error, UnicodeDecodeError) as error:
        raise LayoutMismatch(f"not a sensor_msgs/JointState ({error})") from None


def read_string_stamped(data: bytes) -> str:
    """The string of a serialized crtk_msgs/StringStamped (header, string; LayoutMismatch if it is not one)."""
    try:
        reader = _Reader(data)
        reader.uint32(), reader.uint32(), reader.string()  # header: stamp, frame_id
        return reader.string()
    except (struct.error, UnicodeDecodeError) as error:
        raise LayoutMismatch(f"not a crtk_msgs/StringStamped ({error})") from None
