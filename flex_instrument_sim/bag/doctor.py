"""`flex-instrument-sim doctor`: what is readable in an MCAP file that was cut off (a hard kill,
a full disk), and the readable part rewritten as a complete, indexed file."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

from mcap.records import Channel, DataEnd, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from .reader import require_mcap
from .writer import CHUNK_SIZE, LIBRARY


@dataclass
class Diagnosis:
    """What a linear read of the file found."""

    path: Path
    profile: str = "ros2"
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    messages: list[Message] = field(default_factory=list)
    metadata: list[Metadata] = field(default_factory=list)
    complete: bool = False        # the data section ended properly (DataEnd and Footer read)
    problem: Optional[str] = None  # why reading stopped early

    def counts(self) -> dict[str, int]:
        counts = {c.topic: 0 for c in self.channels.values()}
        for message in self.messages:
            counts[self.channels[message.channel_id].topic] += 1
        return counts

    def describe(self) -> str:
        state = "complete" if self.complete else f"cut off ({self.problem})"
        lines = [f"{self.path}: {state}; {len(self.messages)} readable messages on {len(self.channels)} topics"]
        if self.messages:
            start = min(m.log_time for m in self.messages) * 1e-9
            end = max(m.log_time for m in self.messages) * 1e-9
            lines.append(f"  time {start:.6f} .. {end:.6f} s ({end - start:.3f} s)")
        for topic, count in sorted(self.counts().items()):
            lines.append(f"  {topic}: {count}")
        return "\n".join(lines)


def diagnose(path: Path) -> Diagnosis:
    """Read records one by one until the file ends or breaks (RecordingError if it is no MCAP file)."""
    require_mcap(path)
    found = Diagnosis(path)
    with open(path, "rb") as stream:
        try:
            for record in StreamReader(stream, emit_chunks=False).records:
                if isinstance(record, Header):
                    found.profile = record.profile
                elif isinstance(record, Schema):
                    found.schemas[record.id] = record
                elif isinstance(record, Channel):
                    found.channels[record.id] = record
                elif isinstance(record, Message):
                    found.messages.append(record)
                elif isinstance(record, Metadata):
                    found.metadata.append(record)
                elif isinstance(record, (DataEnd, Footer)):
                    found.complete = True
        except Exception as error:  # any truncation or corruption ends the readable part
            found.problem = f"{type(error).__name__}: {error}" if str(error) else type(error).__name__
    if not found.complete and found.problem is None:
        found.problem = "the file ends before its summary"
    return found


def rewrite(found: Diagnosis, out: Path) -> int:
    """Write the readable part as a complete file (same profile, schemas, channels and metadata); returns
    the messages written."""
    with open(out, "wb") as stream:
        writer = Writer(stream, chunk_size=CHUNK_SIZE, compression=CompressionType.ZSTD)
        writer.start(profile=found.profile, library=f"{LIBRARY} doctor")
        for record in found.metadata:
            writer.add_metadata(record.name, dict(record.metadata))
        schema_ids = {old: writer.register_schema(s.name, s.encoding, s.data) for old, s in found.schemas.items()}
        channel_ids = {old: writer.register_channel(c.topic, c.message_encoding, schema_ids.get(c.schema_id, 0), dict(c.metadata))
                       for old, c in found.channels.items()}
        for message in sorted(found.messages, key=lambda m: m.log_time):
            writer.add_message(channel_ids[message.channel_id], log_time=message.log_time, data=message.data,
                               publish_time=message.publish_time, sequence=message.sequence)
        writer.finish()
    return len(found.messages)
