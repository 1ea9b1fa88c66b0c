"""Writing rosbag2-compatible MCAP (INTERFACE.md, Recording): profile ros2, one ros2msg schema per
type built from the installed .msg files, cdr channels with offered_qos_profiles and
topic_type_hash, zstd chunks, indexes and statistics in the summary.

`McapFile` writes in the calling thread. `BagWriter` hands batches of (channel, time, bytes) to a
background thread that writes them, for offline recorders and `record`; close() drains the queue
and finishes the file (summary, indexes), which is what SIGINT/SIGTERM handlers call: an
interrupted run leaves a complete file. The real-time plant records through a writer process
instead (recording_process.py).
"""

from __future__ import annotations

import io
import queue
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator, Optional, Union

import yaml
import mcap
from mcap.data_stream import ReadDataStream, RecordBuilder
from mcap.records import ChunkIndex
from mcap.writer import CompressionType, Writer

from ..interface.qos import Qos
from .schema import message_definition, type_hash

LIBRARY = "flex_instrument_sim"
#: Chunks of this size are compressed and indexed as they fill (bytes).
CHUNK_SIZE = 1 << 20
#: The mcap Writer's (private) list of chunk indexes, which McapFile makes compact.
_CHUNK_INDEXES = "_Writer__chunk_indices"
#: Messages handed to the writer thread at once.
BATCH_SIZE = 256


def offered_qos_yaml(profiles: list[Qos]) -> str:
    return yaml.safe_dump([p.as_dict() for p in profiles], sort_keys=False)


@dataclass(frozen=True)
class Topic:
    """A channel to register: topic, type 'pkg/msg/Type', the QoS offered, and its type hash
    (None: the installed type's)."""

    name: str
    type_name: str
    qos: tuple[Qos, ...] = (Qos(),)
    type_hash: Optional[str] = None


#: An MCAP record's opcode (1 byte) and length (8 bytes), before its fields.
_RECORD_HEADER_BYTES = 9


class _CompactChunkIndexes(list):
    """The chunk indexes an mcap Writer keeps for the summary, held as their serialized records:
    as ChunkIndex objects each took about 1 KB, so a writer process grew by 8 to 13 MB per hour
    of 1 kHz recording (two chunks a second). The Writer only appends to the list and, at
    finish(), iterates over it."""

    def append(self, index: ChunkIndex) -> None:
        builder = RecordBuilder()
        index.write(builder)
        super().append(builder.end()[_RECORD_HEADER_BYTES:])

    def __iter__(self) -> Iterator[ChunkIndex]:
        for record in super().__iter__():
            yield ChunkIndex.read(ReadDataStream(io.BytesIO(record)))



class McapFile:
    """An MCAP file written in the calling thread; topics are added as they are met."""

    def __init__(self, path: Union[str, Path], metadata: Optional[dict[str, dict[str, str]]] = None):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._stream = open(self.path, "wb")
        self._writer = Writer(self._stream, chunk_size=CHUNK_SIZE, compression=CompressionType.ZSTD)
        if not isinstance(getattr(self._writer, _CHUNK_INDEXES, None), list):
            raise RuntimeError(f"mcap {mcap.__version__}: its Writer keeps no {_CHUNK_INDEXES} list to make compact")
        setattr(self._writer, _CHUNK_INDEXES, _CompactChunkIndexes())
        self._writer.start(profile="ros2", library=LIBRARY)
        for name, values in (metadata or {}).items():
            self.add_metadata(name, values)
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}

    def add_topic(self, topic: Topic) -> int:
        """Register a channel for topic; returns its id (idempotent)."""
        if topic.name in self._channels:
            return self._channels[topic.name]
        if topic.type_name not in self._schemas:
            self._schemas[topic.type_name] = self._writer.register_schema(
                name=topic.type_name, encoding="ros2msg", data=message_definition(topic.type_name).encode())
        metadata = {
            "offered_qos_profiles": offered_qos_yaml(list(topic.qos)),
            "topic_type_hash": type_hash(topic.type_name) if topic.type_hash is None else topic.type_hash,
        }
        self._channels[topic.name] = self._writer.register_channel(topic.name, "cdr", self._schemas[topic.type_name],
                                                                   metadata)
        return self._channels[topic.name]

    def add_message(self, channel_id: int, time_ns: int, data: bytes) -> None:
        """One serialized message (log and publish time in ns)."""
        self._writer.add_message(channel_id, log_time=time_ns, data=data, publish_time=time_ns)

    def add_metadata(self, name: str, values: dict[str, str]) -> None:
        self._writer.add_metadata(name, values)

    def finish(self) -> None:
        """The summary and indexes: the file is complete after this."""
        self._writer.finish()
        self._stream.close()


class BagWriter:
    """An McapFile written by a background thread (see module doc)."""

    def __init__(self, path: Union[str, Path], metadata: Optional[dict[str, dict[str, str]]] = None):
        self._file = McapFile(path, metadata)
        self.path = self._file.path
        self._queue: "queue.SimpleQueue[Optional[list[tuple[int, int, bytes]]]]" = queue.SimpleQueue()
        self._batch: list[tuple[int, int, bytes]] = []
        self._thread = threading.Thread(target=self._drain, name="mcap-writer", daemon=True)
        self._thread.start()
        self._lock = threading.Lock()
        self.messages_written = 0
        self.messages_dropped = 0  # never: write() queues every message
        self.error: Optional[BaseException] = None
        self.closed = False

    @property
    def running(self) -> bool:
        """Whether the writer thread is still there to write."""
        return self._thread.is_alive()

    def add_topic(self, topic: Topic) -> int:
        """Register a channel for topic; returns its id (idempotent)."""
        with self._lock:
            return self._file.add_topic(topic)

    def write(self, channel_id: int, time_ns: int, data: bytes) -> None:
        """Queue one serialized message (log and publish time in ns); one thread writes."""
        self._batch.append((channel_id, time_ns, data))
        if len(self._batch) >= BATCH_SIZE:
            self._queue.put(self._batch)
            self._batch = []

    def _drain(self) -> None:
        while True:
            batch = self._queue.get()
            if batch is None:
                return
            try:
                with self._lock:
                    for channel, time_ns, data in batch:
                        self._file.add_message(channel, time_ns, data)
                self.messages_written += len(batch)
            except Exception as error:  # kept, and raised by close(): a writer thread cannot raise
                self.error = error

    def close(self) -> None:
        """Write what is queued, then the summary and indexes; the file is complete after this."""
        if self.closed:
            return
        self.closed = True
        if self._batch:
            self._queue.put(self._batch)
        self._queue.put(None)
        self._thread.join()
        self._file.finish()
        if self.error is not None:
            raise RuntimeError(f"writing {self.path} failed: {self.error}") from self.error

    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
