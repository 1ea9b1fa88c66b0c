"""Reading recordings: topics, the plant's metadata, raw messages in time order, and fast numeric
columns for the plant's fixed-layout messages."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator, Optional, Sequence, Union

import numpy as np
import yaml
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
            for message in self.messages():
                times, data = collected.setdefault(message.topic, ([], []))
                times.append(message.time_ns)
                data.append(message.data)
            self._payloads = {t: (np.asarray(times, dtype=np.int64) * 1e-9, data) for t, (times, data) in collected.items()}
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
