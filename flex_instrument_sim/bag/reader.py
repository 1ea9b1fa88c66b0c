"""Reading recordings: topics, the plant's metadata, raw messages in time order, and fast numeric
columns for the plant's fixed-layout messages."""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator, Optional, Sequence, Union

import lz4.frame
import numpy as np
import yaml
import zstandard
from mcap.exceptions import McapError
from mcap.reader import make_reader

#: The name of the metadata record the plant writes (scenario, rates).
METADATA_NAME = "flex_instrument_sim"


class RecordingError(ValueError):
    """A file that cannot be read as a recording; the message names the file and what is wrong."""


@dataclass(frozen=True)
class RawMessage:
    topic: str
    type_name: str
    time_ns: int
    data: bytes


@dataclass
class Recording:
    """An indexed MCAP file (see `doctor` for one that is not)."""

    path: Path
    topics: dict[str, str]            # topic -> type name
    counts: dict[str, int]            # topic -> messages
    start_ns: int
    end_ns: int
    metadata: dict[str, dict[str, str]]
    channel_metadata: dict[str, dict[str, str]]  # topic -> offered_qos_profiles, topic_type_hash
    _payloads: Optional[dict[str, tuple[np.ndarray, list[bytes]]]] = field(default=None, repr=False)

    @property
    def plant(self) -> Optional[dict[str, str]]:
        """The plant's metadata record (scenario, rates), if the plant wrote this file."""
        return self.metadata.get(METADATA_NAME)

    def payloads(self, topic: str) -> tuple[np.ndarray, list[bytes]]:
        """(log times in s, serialized messages) of one topic; the first call reads the whole
        file once and keeps every topic in memory (analysis reads them all anyway)."""
        if self._payloads is None:
            collected: dict[str, tuple[list[int], list[bytes]]] = {t: ([], []) for t in self.topics}
            for name, time_ns, data in _all_messages(self.path):
                times, payloads = collected.setdefault(name, ([], []))
                times.append(time_ns)
                payloads.append(data)
            self._payloads = {}
            for name, (times, payloads) in collected.items():
                order = np.argsort(np.asarray(times, dtype=np.int64), kind="stable")
                self._payloads[name] = (np.asarray(times, dtype=np.int64)[order] * 1e-9, [payloads[i] for i in order])
        return self._payloads.get(topic, (np.zeros(0), []))

    def scenario_data(self) -> Optional[dict]:
        plant = self.plant
        return None if plant is None else yaml.safe_load(plant["scenario_yaml"])

    def messages(self, topics: Optional[Sequence[str]] = None, start_ns: Optional[int] = None,
                 end_ns: Optional[int] = None) -> Iterator[RawMessage]:
        """Messages in log-time order (topics: only these; times inclusive, ns)."""
        with open(self.path, "rb") as stream:
            reader = make_reader(stream)
            for schema, channel, message in reader.iter_messages(topics=list(topics) if topics else None,
                                                                  start_time=start_ns,
                                                                  end_time=None if end_ns is None else end_ns + 1,
                                                                  log_time_order=True):
                yield RawMessage(channel.topic, schema.name if schema else "", message.log_time, message.data)


def open_recording(path: Union[str, Path]) -> Recording:
    """Read the summary of a recording, or raise RecordingError saying why it cannot be used."""
    path = Path(path)
    if not path.is_file():
        raise RecordingError(f"{path}: no such file")
    try:
        with open(path, "rb") as stream:
            reader = make_reader(stream)
            summary = reader.get_summary()
            if summary is None or summary.statistics is None:
                raise RecordingError(f"{path}: no summary (the recording was cut off?): "
                                     f"run `flex-instrument-sim doctor {path}`")
            metadata = {record.name: dict(record.metadata) for record in reader.iter_metadata()}
    except McapError as error:
        raise RecordingError(f"{path}: not a readable MCAP file ({error}): run `flex-instrument-sim doctor {path}`") from None
    schemas = summary.schemas
    topics = {c.topic: schemas[c.schema_id].name if c.schema_id in schemas else "" for c in summary.channels.values()}
    counts = {c.topic: summary.statistics.channel_message_counts.get(i, 0) for i, c in summary.channels.items()}
    channel_metadata = {c.topic: dict(c.metadata) for c in summary.channels.values()}
    return Recording(path, topics, counts, summary.statistics.message_start_time,
                     summary.statistics.message_end_time, metadata, channel_metadata)


def tail_doubles(payloads: list[bytes], count: int) -> np.ndarray:
    """(messages, count): the last `count` float64 of each CDR payload (all of equal length), the
    layout of the plant's stamped messages, whose numbers all come after the header."""
    if not payloads:
        return np.zeros((0, count))
    length = len(payloads[0])
    if any(len(p) != length for p in payloads):
        raise RecordingError("messages of one topic differ in length: not a fixed layout")
    block = np.frombuffer(b"".join(payloads), dtype=np.uint8).reshape(len(payloads), length)
    return block[:, length - 8 * count:].copy().view("<f8")


_MESSAGE_OPCODE = 0x05
_DECOMPRESS = {
    "": lambda data, size: data,
    "zstd": lambda data, size: zstandard.ZstdDecompressor().decompress(data, max_output_size=size),
    "lz4": lambda data, size: lz4.frame.decompress(data),
}


def _all_messages(path: Path) -> Iterator[tuple[str, int, bytes]]:
    """(topic, log time ns, data) of every message, chunk by chunk in file order. Reads the chunk
    records straight from their indexes: the general reader's per-message overhead made a report
    of 100 s of 1 kHz data take half a minute."""
    with open(path, "rb") as stream:
        summary = make_reader(stream).get_summary()
        topics = {cid: c.topic for cid, c in summary.channels.items()}
        for index in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
            stream.seek(index.chunk_start_offset + 9)  # opcode (1) and record length (8)
            body = stream.read(index.chunk_length - 9)
            _, _, uncompressed_size, _, name_length = struct.unpack_from("<QQQIi", body, 0)
            compression = body[32:32 + name_length].decode()
            offset = 32 + name_length
            (records_length,) = struct.unpack_from("<Q", body, offset)
            records = _DECOMPRESS[compression](body[offset + 8:offset + 8 + records_length], uncompressed_size)
            position, end = 0, len(records)
            unpack = struct.unpack_from
            while position < end:
                opcode = records[position]
                (length,) = unpack("<Q", records, position + 1)
                start = position + 9
                if opcode == _MESSAGE_OPCODE:
                    channel_id, _, log_time = unpack("<HIQ", records, start)
                    yield topics[channel_id], log_time, records[start + 22:start + length]
                position = start + length
