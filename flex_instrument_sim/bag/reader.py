"""Reading recordings: topics, their schemas, the plant's metadata, and every topic's serialized
messages in time order (read chunk by chunk, with the chunks' CRCs checked)."""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Iterator, Optional, Sequence, Union

import lz4.frame
import numpy as np
import yaml
import zstandard
from numba import njit
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.summary import Summary

#: The name of the metadata record the plant writes (scenario, rates).
METADATA_NAME = "flex_instrument_sim"
#: The bytes every MCAP file starts and ends with.
MAGIC = b"\x89MCAP0\r\n"


class RecordingError(ValueError):
    """A file that cannot be read as a recording; the message names the file and what is wrong."""


@dataclass(frozen=True)
class RawMessage:
    topic: str
    type_name: str
    time_ns: int
    data: bytes


@dataclass(frozen=True)
class StoredSchema:
    """A message definition as the file stores it: the type name, its encoding (ros2msg for
    ROS 2) and its text."""

    name: str
    encoding: str
    data: bytes


@dataclass
class Recording:
    """A finished MCAP file: its channels, message counts and time span (from the summary, or from
    a linear pass over a file written without one)."""

    path: Path
    topics: dict[str, str]            # topic -> type name ('' without a schema)
    counts: dict[str, int]            # topic -> messages
    start_ns: int
    end_ns: int
    metadata: dict[str, dict[str, str]]
    channel_metadata: dict[str, dict[str, str]]  # topic -> offered_qos_profiles, topic_type_hash
    encodings: dict[str, str]                  # topic -> message encoding ('cdr' for ROS 2)
    schemas: dict[str, Optional[StoredSchema]]  # topic -> its schema (None without one)
    _payloads: Optional[dict[str, tuple[np.ndarray, list[bytes]]]] = field(default=None, repr=False)

    @property
    def plant(self) -> Optional[dict[str, str]]:
        """The plant's metadata record (scenario, rates), if the plant wrote this file."""
        return self.metadata.get(METADATA_NAME)

    def payloads(self, topic: str) -> tuple[np.ndarray, list[bytes]]:
        """(log times in s, serialized messages) of one topic in time order; the first call reads
        the whole file once and keeps every topic in memory (analysis reads them all anyway)."""
        if self._payloads is None:
            collected = _all_messages(self.path)
            if sum(len(times) for times, _ in collected.values()) != sum(self.counts.values()):
                collected = _linear_messages(self.path)  # messages outside the indexed chunks
            self._payloads = {}
            for name, (times, payloads) in collected.items():
                times_ns = np.asarray(times, dtype=np.int64)
                if np.any(np.diff(times_ns) < 0):
                    order = np.argsort(times_ns, kind="stable")
                    times_ns, payloads = times_ns[order], [payloads[i] for i in order]
                self._payloads[name] = (times_ns * 1e-9, payloads)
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
                                                                  starting_at=start_ns, ending_at=end_ns,
                                                                  log_time_order=True):
                yield RawMessage(channel.topic, schema.name if schema else "", message.log_time, message.data)


def require_mcap(path: Path) -> None:
    """RecordingError unless path is a file that starts like an MCAP file."""
    if not path.is_file():
        raise RecordingError(f"{path}: no such file")
    with open(path, "rb") as stream:
        head = stream.read(len(MAGIC))
    if head != MAGIC:
        what = "it is empty" if not head else "it does not start with the MCAP magic bytes"
        raise RecordingError(f"{path}: not an MCAP file ({what})")


def _doctor_hint(path: Path) -> str:
    return f"run `flex-instrument-sim doctor {path}` to see and recover what is readable"


def open_recording(path: Union[str, Path]) -> Recording:
    """The channels, counts and metadata of a finished MCAP file, or RecordingError saying why it
    cannot be used."""
    path = Path(path)
    require_mcap(path)
    size = path.stat().st_size
    with open(path, "rb") as stream:
        stream.seek(size - len(MAGIC))
        finished = size >= 2 * len(MAGIC) and stream.read() == MAGIC
    if not finished:
        raise RecordingError(f"{path}: cut off: the file ends without the MCAP footer (was the recording "
                             f"interrupted?): {_doctor_hint(path)}")
    try:
        with open(path, "rb") as stream:
            reader = make_reader(stream)
            summary = reader.get_summary()
            if _is_complete(summary):
                metadata = {record.name: dict(record.metadata) for record in reader.iter_metadata()}
                statistics = summary.statistics
                return _recording(path, summary.schemas, summary.channels, statistics.channel_message_counts,
                                  statistics.message_start_time, statistics.message_end_time, metadata)
        return _linear_pass(path)
    except (McapError, ValueError, struct.error) as error:  # mcap's reader raises all three on corrupt records
        raise RecordingError(f"{path}: not a readable MCAP file ({type(error).__name__}: {error}): "
                             f"{_doctor_hint(path)}") from None


def _is_complete(summary: Optional[Summary]) -> bool:
    """Whether a summary has the statistics and every channel (a writer may leave either out)."""
    return (summary is not None and summary.statistics is not None
            and summary.statistics.channel_count == len(summary.channels))


def _linear_pass(path: Path) -> Recording:
    """The recording's channels, counts and metadata read record by record."""
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    counts: dict[int, int] = {}
    metadata: dict[str, dict[str, str]] = {}
    start_ns, end_ns = None, None
    with open(path, "rb") as stream:
        for record in StreamReader(stream, validate_crcs=True).records:
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                channels[record.id] = record
            elif isinstance(record, Message):
                counts[record.channel_id] = counts.get(record.channel_id, 0) + 1
                start_ns = record.log_time if start_ns is None else min(start_ns, record.log_time)
                end_ns = record.log_time if end_ns is None else max(end_ns, record.log_time)
            elif isinstance(record, Metadata):
                metadata[record.name] = dict(record.metadata)
    return _recording(path, schemas, channels, counts, start_ns or 0, end_ns or 0, metadata)


def _recording(path: Path, schemas: dict[int, Schema], channels: dict[int, Channel], counts: dict[int, int],
               start_ns: int, end_ns: int, metadata: dict[str, dict[str, str]]) -> Recording:
    stored = {i: StoredSchema(s.name, s.encoding, s.data) for i, s in schemas.items()}
    topic_counts: dict[str, int] = {}
    for channel_id, channel in channels.items():  # a topic may have several channels
        topic_counts[channel.topic] = topic_counts.get(channel.topic, 0) + counts.get(channel_id, 0)
    return Recording(
        path,
        topics={c.topic: stored[c.schema_id].name if c.schema_id in stored else "" for c in channels.values()},
        counts=topic_counts,
        start_ns=start_ns, end_ns=end_ns, metadata=metadata,
        channel_metadata={c.topic: dict(c.metadata) for c in channels.values()},
        encodings={c.topic: c.message_encoding for c in channels.values()},
        schemas={c.topic: stored.get(c.schema_id) for c in channels.values()},
    )


#: Every message of a file: topic -> (log times in ns, serialized messages), in file order.
Collected = dict[str, tuple[list[int], list[bytes]]]


def _by_topic(channels: dict[int, Channel], by_channel: dict[int, tuple[list[int], list[bytes]]]) -> Collected:
    collected: Collected = {}
    for channel_id, (times, payloads) in by_channel.items():
        topic = channels[channel_id].topic if channel_id in channels else ""
        if topic in collected:
            collected[topic][0].extend(times)
            collected[topic][1].extend(payloads)
        else:
            collected[topic] = (times, payloads)
    return collected


_MESSAGE_OPCODE = 0x05
_RECORD_PREFIX = 9  # opcode (1) and record length (8)
_DECOMPRESS = {
    "": lambda data, size: data,
    "zstd": lambda data, size: zstandard.ZstdDecompressor().decompress(data, max_output_size=size),
    "lz4": lambda data, size: lz4.frame.decompress(data),
}


#: A message record's bytes before its data: channel id (2), sequence (4), log time (8), publish
#: time (8).
_MESSAGE_HEAD_BYTES = 22
_LOG_TIME_OFFSET = 6
#: The columns of `_scan_messages`'s table.
_CHANNEL, _LOG_TIME, _DATA_START, _DATA_END = range(4)


@njit(cache=True)
def _scan_messages(records: np.ndarray, table: np.ndarray) -> int:
    """Fill table's rows with channel id, log time (ns), data start and end (byte offsets) of each
    message record in records (a chunk's uncompressed bytes), in order; returns how many. Compiled:
    a Python loop over the records took most of a report's reading time."""
    position, end, count = 0, records.shape[0], 0
    while position + _RECORD_PREFIX <= end:
        length = 0
        for b in range(8):
            length |= np.int64(records[position + 1 + b]) << (8 * b)
        start = position + _RECORD_PREFIX
        if records[position] == _MESSAGE_OPCODE and start + _MESSAGE_HEAD_BYTES <= end:
            log_time = 0
            for b in range(8):
                log_time |= np.int64(records[start + _LOG_TIME_OFFSET + b]) << (8 * b)
            table[count, _CHANNEL] = np.int64(records[start]) | (np.int64(records[start + 1]) << 8)
            table[count, _LOG_TIME] = log_time
            table[count, _DATA_START] = start + _MESSAGE_HEAD_BYTES
            table[count, _DATA_END] = min(start + length, end)
            count += 1
        position = start + length
    return count


def _all_messages(path: Path) -> Collected:
    """Every message, chunk by chunk in file order. Reads the chunk records straight from the
    summary's chunk indexes, because the general reader's per-message overhead dominates a
    report; a file without chunk indexes is read linearly."""
    with open(path, "rb") as stream:
        summary = make_reader(stream).get_summary()
        if summary is None or not summary.chunk_indexes:
            return _linear_messages(path)
        by_channel: dict[int, tuple[list[int], list[bytes]]] = {}
        for index in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
            records = _chunk_records(path, stream, index.chunk_start_offset, index.chunk_length)
            table = np.empty((len(records) // (_RECORD_PREFIX + _MESSAGE_HEAD_BYTES) + 1, 4), dtype=np.int64)
            table = table[:_scan_messages(np.frombuffer(records, dtype=np.uint8), table)]
            channel_ids, first = np.unique(table[:, _CHANNEL], return_index=True)
            for channel_id in channel_ids[np.argsort(first)].tolist():  # in the order they come
                rows = table[table[:, _CHANNEL] == channel_id]
                times, payloads = by_channel.setdefault(channel_id, ([], []))
                times.extend(rows[:, _LOG_TIME].tolist())
                payloads.extend([records[start:end] for start, end in rows[:, _DATA_START:].tolist()])
    return _by_topic(summary.channels, by_channel)


def _chunk_records(path: Path, stream: IO[bytes], offset: int, length: int) -> bytes:
    """The uncompressed records of the chunk at offset (bytes from the file's start), checked
    against the chunk's CRC (0: none written)."""
    stream.seek(offset + _RECORD_PREFIX)
    body = stream.read(length - _RECORD_PREFIX)
    where = f"{path}: chunk at offset {offset}"
    try:
        _, _, uncompressed_size, stored_crc, name_length = struct.unpack_from("<QQQII", body, 0)
        compression = body[32:32 + name_length].decode()
        (records_length,) = struct.unpack_from("<Q", body, 32 + name_length)
    except (struct.error, UnicodeDecodeError):
        raise RecordingError(f"{where}: not a chunk record (the chunk index points elsewhere): {_doctor_hint(path)}") from None
    if compression not in _DECOMPRESS:
        raise RecordingError(f"{where}: compression {compression!r} is not supported (zstd, lz4 or none)")
    start = 32 + name_length + 8
    try:
        records = _DECOMPRESS[compression](body[start:start + records_length], uncompressed_size)
    except (zstandard.ZstdError, RuntimeError) as error:
        raise RecordingError(f"{where}: does not decompress ({error}): {_doctor_hint(path)}") from None
    if stored_crc != 0:
        actual = zlib.crc32(records)
        if actual != stored_crc:
            raise RecordingError(f"{where}: CRC mismatch (stored {stored_crc:#010x}, computed {actual:#010x}): "
                                 f"the file is corrupt; {_doctor_hint(path)}")
    return records


def _linear_messages(path: Path) -> Collected:
    """Every message, record by record (CRCs checked)."""
    channels: dict[int, Channel] = {}
    by_channel: dict[int, tuple[list[int], list[bytes]]] = {}
    with open(path, "rb") as stream:
        try:
            for record in StreamReader(stream, validate_crcs=True).records:
                if isinstance(record, Channel):
                    channels[record.id] = record
                elif isinstance(record, Message):
                    times, payloads = by_channel.setdefault(record.channel_id, ([], []))
                    times.append(record.log_time)
                    payloads.append(record.data)
        except (McapError, ValueError, struct.error) as error:
            raise RecordingError(f"{path}: unreadable ({type(error).__name__}: {error}): {_doctor_hint(path)}") from None
    return _by_topic(channels, by_channel)
