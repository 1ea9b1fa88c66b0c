"""A single-producer single-consumer byte ring in shared memory: the plant's loop puts serialized
messages in, a writer process takes them out (bag/recording_process.py).

The memory is an anonymous file (memfd) that the consumer process inherits by its descriptor: it
has no name, so nothing is left behind when either process is killed. Layout: a header of four
counters (uint64: bytes put, bytes taken, messages dropped, messages written to the file), then
`capacity` bytes of records, each (channel id uint32, length uint32, time ns int64, bytes),
copied in two parts where it wraps around the end. The counters only grow; only the producer
writes `put`, only the consumer `taken`: each side reads the other's counter and writes its own
after the record bytes, and an aligned 8-byte store is seen whole (x86-64 and arm64 alike; the
order of stores is x86-64's, the machines the plant runs on in realtime).
"""

from __future__ import annotations

import mmap
import os
import struct
from enum import IntEnum

#: One record's header: channel id, payload length (bytes), time (ns).
RECORD = struct.Struct("<IIq")
#: Bytes before the records (the counters, padded to a cache line).
HEADER_BYTES = 64


class Counter(IntEnum):
    PUT = 0
    TAKEN = 1
    DROPPED = 2
    WRITTEN = 3


class RecordTooLarge(ValueError):
    """A message that could never fit in the ring."""


class Ring:
    """The ring over `capacity` bytes (see module doc). create() in the producer, attach() in the
    consumer; put() and take() are O(record size) and never block."""

    def __init__(self, fd: int, capacity: int):
        self.fd = fd
        self.capacity = capacity
        self._memory = mmap.mmap(fd, HEADER_BYTES + capacity)
        view = memoryview(self._memory)
        self._counters = view[:4 * 8].cast("Q")
        self._data = view[HEADER_BYTES:]
        self._put = self._counters[Counter.PUT]
        self._taken = self._counters[Counter.TAKEN]

    @classmethod
    def create(cls, capacity: int) -> "Ring":
        """A new, empty ring of capacity bytes (>= one record header); pass its fd to the consumer
        process (subprocess pass_fds)."""
        if capacity < RECORD.size:
            raise ValueError(f"a ring needs at least {RECORD.size} bytes, got {capacity}")
        fd = os.memfd_create("flex_instrument_sim_ring", 0)
        os.ftruncate(fd, HEADER_BYTES + capacity)
        return cls(fd, capacity)

    @classmethod
    def attach(cls, fd: int, capacity: int) -> "Ring":
        """The ring created by another process, by the descriptor it passed down."""
        return cls(fd, capacity)

    def count(self, counter: Counter) -> int:
        return self._counters[counter]

    def count_drop(self, messages: int = 1) -> None:
        """Count messages the producer could not put (producer side)."""
        self._counters[Counter.DROPPED] += messages

    def count_written(self, messages: int) -> None:
        """Count messages the consumer has written out (consumer side)."""
        self._counters[Counter.WRITTEN] += messages

    def used(self) -> int:
        """Bytes put and not yet taken."""
        return self._counters[Counter.PUT] - self._counters[Counter.TAKEN]

    def has_room(self, size: int) -> bool:
        """Whether a payload of size bytes fits now."""
        return self._put + RECORD.size + size - self._counters[Counter.TAKEN] <= self.capacity

    def put(self, channel: int, time_ns: int, data: bytes, messages: int = 1) -> bool:
        """Copy one record in; False (and its messages counted as dropped) if the ring is full.
        RecordTooLarge if it is larger than the whole ring."""
        size = RECORD.size + len(data)
        if size > self.capacity:
            raise RecordTooLarge(f"a message of {len(data)} bytes (plus a {RECORD.size}-byte header) cannot fit in a "
                                 f"ring of {self.capacity} bytes")
        put = self._put
        if put + size - self._counters[Counter.TAKEN] > self.capacity:
            self.count_drop(messages)
            return False
        start = put % self.capacity
        end = start + size
        if end <= self.capacity:
            RECORD.pack_into(self._data, start, channel, len(data), time_ns)
            self._data[start + RECORD.size:end] = data
        else:
            self._copy_in(start, RECORD.pack(channel, len(data), time_ns) + data)
        self._put = put + size
        self._counters[Counter.PUT] = self._put
        return True

    def take(self, limit: int = 1 << 30) -> list[tuple[int, int, bytes]]:
        """Up to limit records (channel, time ns, bytes), oldest first; frees their room."""
        put = self._counters[Counter.PUT]
        taken = self._taken
        records = []
        while taken < put and len(records) < limit:
            channel, length, time_ns = RECORD.unpack(self._copy_out(taken, RECORD.size))
            records.append((channel, time_ns, self._copy_out(taken + RECORD.size, length)))
            taken += RECORD.size + length
        self._taken = taken
        self._counters[Counter.TAKEN] = taken
        return records

    def _copy_in(self, start: int, record: bytes) -> None:
        first = self.capacity - start
        self._data[start:] = record[:first]
        self._data[:len(record) - first] = record[first:]

    def _copy_out(self, position: int, length: int) -> bytes:
        start = position % self.capacity
        end = start + length
        if end <= self.capacity:
            return bytes(self._data[start:end])
        return bytes(self._data[start:]) + bytes(self._data[:end - self.capacity])

    def close(self) -> None:
        """Unmap and close the descriptor (the memory goes when the other side has closed too)."""
        self._counters.release()
        self._data.release()
        self._memory.close()
        os.close(self.fd)
