"""Writing rosbag2-compatible MCAP (INTERFACE.md, Recording): profile ros2, one ros2msg schema per
type built from the installed .msg files, cdr channels with offered_qos_profiles and
topic_type_hash, zstd chunks, indexes and statistics in the summary.

`BagWriter` writes serialized messages. Writing happens in a background thread that takes batches
of (channel, time, bytes) from a queue, so that a real-time loop only pays for serialising (one
hand-over per message between two threads cost more than the step itself); close() drains the
queue and finishes the file (summary, indexes), which is what SIGINT/SIGTERM handlers call: an
interrupted run leaves a complete file.
"""

from __future__ import annotations

import queue
import threading
from pathlib import Path
from typing import Optional, Union

import yaml
from mcap.writer import CompressionType, Writer

from ..interface.table import Qos
from .schema import message_definition, type_hash

LIBRARY = "flex_instrument_sim"
#: Chunks of this size are compressed and indexed as they fill (bytes).
CHUNK_SIZE = 1 << 20
#: Messages handed to the writer thread at once.
BATCH_SIZE = 256


def offered_qos_yaml(profiles: list[Qos]) -> str:
    return yaml.safe_dump([p.as_dict() for p in profiles], sort_keys=False)


class BagWriter:
    """An MCAP file being written; topics are added as they are met."""

    def __init__(self, path: Union[str, Path], metadata: Optional[dict[str, dict[str, str]]] = None):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._stream = open(self.path, "wb")
        self._writer = Writer(self._stream, chunk_size=CHUNK_SIZE, compression=CompressionType.ZSTD)
        self._writer.start(profile="ros2", library=LIBRARY)
        for name, values in (metadata or {}).items():
            self._writer.add_metadata(name, values)
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._queue: "queue.SimpleQueue[Optional[list[tuple[int, int, bytes]]]]" = queue.SimpleQueue()
        self._batch: list[tuple[int, int, bytes]] = []
        self._thread = threading.Thread(target=self._drain, name="mcap-writer", daemon=True)
        self._thread.start()
        self._lock = threading.Lock()
        self.messages_written = 0
        self.error: Optional[BaseException] = None
        self.closed = False

    def add_topic(self, topic: str, type_name: str, qos: Optional[list[Qos]] = None,
                  type_hash_string: Optional[str] = None) -> int:
        """Register a channel for topic (type 'pkg/msg/Type'); returns its id (idempotent)."""
        with self._lock:
            if topic in self._channels:
                return self._channels[topic]
            if type_name not in self._schemas:
                self._schemas[type_name] = self._writer.register_schema(
                    name=type_name, encoding="ros2msg", data=message_definition(type_name).encode())
            metadata = {
                "offered_qos_profiles": offered_qos_yaml(qos or [Qos()]),
                "topic_type_hash": type_hash(type_name) if type_hash_string is None else type_hash_string,
            }
            self._channels[topic] = self._writer.register_channel(topic, "cdr", self._schemas[type_name], metadata)
            return self._channels[topic]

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
                        self._writer.add_message(channel, log_time=time_ns, data=data, publish_time=time_ns)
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
        self._writer.finish()
        self._stream.close()
        if self.error is not None:
            raise RuntimeError(f"writing {self.path} failed: {self.error}") from self.error

    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
