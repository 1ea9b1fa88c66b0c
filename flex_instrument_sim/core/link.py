"""The link between a controller and the plant, in simulated time (`link:`; no ROS): each message
delayed by delay_s plus a normal jitter (the total never below 0), lost with a probability, and
in bursts (a Gilbert-Elliott channel), one random stream per direction keyed by the seed.

`LinkChannel` draws, for each message of each of its streams (one stream per command topic; one
per output topic), whether it is lost and its delay; the draws are made in blocks of BLOCK_DRAWS,
so that a draw costs an index, and are the same whatever the messages are used for. `DelayLine`
holds the commands in flight until they are due, `OutputLine` the periodic outputs (as arrays).

Order (without `reorder`): a message is never due before the one drawn before it on its stream,
whether that one was lost or, for an output, built at all; so every due time follows from the
draws alone, not from who subscribes.
"""

from __future__ import annotations

import heapq
import itertools
import math
from dataclasses import replace
from typing import Any, Optional, Sequence

import numpy as np
from numba.core import types

from ..physics.jit import compiled_entry, kernel
from .config import LinkDirection

#: Draws made at once per stream (one per publish period, or per command).
BLOCK_DRAWS = 256
#: The random streams, each keyed by the seed and its index here (SeedSequence spawn_key): one per
#: measured quantity and one per direction of the link. Adding one appends it here.
STREAMS = ("joint_position", "joint_velocity", "joint_effort", "tip_position", "tip_orientation",
           "wrench_force", "wrench_torque", "commands", "outputs")


def random_stream(seed: int, name: str, index: int = 0) -> np.random.Generator:
    """The random stream `name` (one of STREAMS; index: its sub-stream, such as a command topic's)
    of seed: the same numbers for the same seed, whatever else draws."""
    key = (STREAMS.index(name),) if index == 0 else (STREAMS.index(name), index)
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed, spawn_key=key)))


def due(due_s: float, now_s: float, time_step_s: float) -> bool:
    """Whether something due at due_s (s) acts at the step starting at now_s: the first step at or
    after due_s (within a thousandth of a step, for the rounding of the plant's clock)."""
    return due_s <= now_s + 1e-3 * time_step_s


class LinkChannel:
    """One direction of the link over `width` message streams (see module doc). delay_s,
    jitter_s (s) and loss may change at runtime (`set`), from the next draw on; the burst channel's
    probabilities are fixed."""

    def __init__(self, spec: LinkDirection, width: int, rng: np.random.Generator):
        self.spec = spec
        self.width = width
        self._rng = rng
        self._bad = [False] * width  # the burst channel's state of each stream
        self._next = BLOCK_DRAWS
        self._jitter = self._loss_draws = self._burst = None
        #: The block's draws: each message's delay (s, >= 0) and whether it is lost, (BLOCK_DRAWS, width).
        self.block_delays_s = np.zeros((BLOCK_DRAWS, width))
        self.block_lost = np.zeros((BLOCK_DRAWS, width), dtype=bool)
        self._rows: Optional[tuple[list, list]] = None  # the block's draws as lists (for `draw`)
        #: Messages drawn and lost so far.
        self.messages = 0
        self.lost = 0

    def set(self, **changes: float) -> None:
        """Change delay_s, jitter_s or loss (LinkDirection fields) from the next draw on."""
        for name, value in changes.items():
            if name not in ("delay_s", "jitter_s", "loss"):
                raise ValueError(f"a link's {name} cannot change at runtime")
            self.spec = replace(self.spec, **{name: float(value)})
        if self._jitter is not None:
            self._derive(self._next)

    def advance(self) -> int:
        """Draw the next message of every stream: its row in block_delays_s and block_lost."""
        if self._next == BLOCK_DRAWS:
            self._refill()
        k = self._next
        self._next = k + 1
        self.messages += self.width
        self.lost += self._lost_counts[k]
        return k

    def draw(self) -> tuple[list[float], list[bool]]:
        """The next message of every stream: its delay (s, >= 0) and whether it is lost, `width`
        each."""
        k = self.advance()
        if self._rows is None:
            self._rows = self.block_delays_s.tolist(), self.block_lost.tolist()
        return self._rows[0][k], self._rows[1][k]

    def _refill(self) -> None:
        shape = (BLOCK_DRAWS, self.width)
        self._jitter = self._rng.standard_normal(shape)
        self._loss_draws = self._rng.random(shape)
        burst = self.spec.burst_loss
        if burst.enter > 0.0:
            self._burst = gilbert_elliott(self._rng.random(shape), np.array(self._bad), burst.enter, burst.exit)
            self._bad = self._burst[-1].tolist()
        self._next = 0
        self._derive(0)

    def _derive(self, start: int) -> None:
        """The delays and losses of the block's draws from `start` on, from its raw draws."""
        spec = self.spec
        delays = self.block_delays_s[start:]
        np.multiply(self._jitter[start:], spec.jitter_s, out=delays)
        delays += spec.delay_s
        np.maximum(delays, 0.0, out=delays)
        np.less(self._loss_draws[start:], spec.loss, out=self.block_lost[start:])
        if self._burst is not None:
            self.block_lost[start:] |= self._burst[start:]
        self._rows = None
        self._lost_counts = np.count_nonzero(self.block_lost, axis=1).tolist()


def gilbert_elliott(changes: np.ndarray, bad: np.ndarray, enter: float, leave: float) -> np.ndarray:
    """The states (True: bad) of a Gilbert-Elliott channel over rows of uniform draws `changes`
    (draws, streams), from the states `bad` before the first row: a good stream turns bad where its
    draw < enter, a bad one good where its draw >= leave."""
    states = np.empty(changes.shape, dtype=bool)
    _walk_gilbert_elliott(changes, np.asarray(bad, dtype=bool), enter, leave, states)
    return states


@kernel
def _walk_gilbert_elliott(changes, bad, enter, leave, states):  # pragma: no cover
    """gilbert_elliott's chain walked draw by draw into states (compiled: the dozen numpy passes
    over the block that avoid a Python loop cost more than the rest of a block's draws)."""
    draws, streams = changes.shape
    for i in range(streams):
        state = bad[i]
        for k in range(draws):
            state = changes[k, i] >= leave if state else changes[k, i] < enter
            states[k, i] = state


class DelayLine:
    """Messages in flight, each due at a simulated time: `put` then `take(now_s)` the due ones in
    order of due time (then of putting). Per stream (an index), a message is never due before the
    one put before it, lost or not, unless `reorder`."""

    def __init__(self, streams: int, reorder: bool = False):
        self._heap: list = []
        self._order = itertools.count()
        self._last_due = [-math.inf] * streams
        self.reorder = reorder
        #: When the next message is due (s; inf: none in flight).
        self.next_due_s = math.inf

    def put(self, due_s: float, stream: int, item: Any, lost: bool = False) -> Optional[float]:
        """Put item of stream in flight, due at due_s (s; later if it would overtake); returns when
        it is due. A lost one is not put (returns None) but holds back the next as if it were."""
        if not self.reorder:
            last_due_s = self._last_due[stream]
            if due_s < last_due_s:
                due_s = last_due_s
            else:
                self._last_due[stream] = due_s
        if lost:
            return None
        heapq.heappush(self._heap, (due_s, next(self._order), item))
        if due_s < self.next_due_s:
            self.next_due_s = due_s
        return due_s

    def take(self, now_s: float, time_step_s: float) -> list:
        """The items due by the step starting at now_s (`due`), in order, and out of flight."""
        heap, taken, pop = self._heap, [], heapq.heappop
        by_s = now_s + 1e-3 * time_step_s  # as `due`
        while heap and heap[0][0] <= by_s:
            taken.append(pop(heap)[2])
        self.next_due_s = heap[0][0] if heap else math.inf
        return taken

    def __len__(self) -> int:
        return len(self._heap)


class OutputLine:
    """The periodic outputs in flight, as arrays: `put` once a publish period the message of each
    of `streams` streams (an output topic each), `take(now_s)` the due ones. A period holds a row of
    due times (s; inf: not in flight), a payload row of floats (`rows[slot]`: the measured values;
    `parts[slot]`: views of its parts of `payload_widths`) and an item (`items[slot]`, the period's
    outputs); a slot is reused once nothing of its period is in flight, and the ring doubles when
    full. A period costs one compiled call, a step at which something is due another (a heap push
    and pop per message, as DelayLine makes them, cost several times as much)."""

    def __init__(self, streams: int, payload_widths: Sequence[int], reorder: bool = False, periods: int = 64):
        self.streams = streams
        bounds = np.cumsum([0, *payload_widths]).tolist()
        self._part_bounds = list(zip(bounds[:-1], bounds[1:]))
        self.payload_width = bounds[-1]
        self.reorder = reorder
        self._last_due = np.full(streams, -math.inf)  # each stream's last due time, lost or built or not
        self._head = np.zeros(1, dtype=np.int64)  # the oldest period that may still have a message in flight
        self._tail = 0  # periods put so far
        #: When the next message is due (s; inf: none in flight).
        self.next_due_s = math.inf
        self._allocate(periods)
        floats, bools = types.Array(types.float64, 1, "A"), types.Array(types.boolean, 1, "A")
        self._put = compiled_entry(_put_period, (self._due, self._slot_due, self._head, self._last_due, reorder, 0, 0.0,
                                                 floats, types.Array(types.float64, 2, "A"),
                                                 types.Array(types.boolean, 2, "A"), 0, bools))
        self._take = compiled_entry(_take_due, (self._due, self._slot_due, self._head, 0, 0.0, self._taken_slots,
                                                self._taken_streams, self._taken_due))

    def _allocate(self, periods: int) -> None:
        self._due = np.full((periods, self.streams), math.inf)
        self._slot_due = np.full(periods, math.inf)  # the earliest due time of each slot's messages
        self._payload = np.zeros((periods, self.payload_width))
        #: Each slot's payload row, its parts (views made once: a view costs as much as the rest of a message) and item.
        self.rows = list(self._payload)
        self.parts = [tuple(row[first:last] for first, last in self._part_bounds) for row in self.rows]
        self.items: list[Any] = [None] * periods
        self._taken_slots = np.zeros(periods * self.streams, dtype=np.int64)  # take's answer
        self._taken_streams = np.zeros(periods * self.streams, dtype=np.int64)
        self._taken_due = np.zeros(periods * self.streams)
        # memoryviews of the answer: slicing one and reading its ints costs half what numpy's slice and tolist do
        self._taken_views = memoryview(self._taken_slots), memoryview(self._taken_streams)

    def _grow(self) -> None:
        """Twice the slots, the periods in flight moved to their new ones."""
        old_due, old_slot_due, old_payload, old_items = self._due, self._slot_due, self._payload, self.items
        old_periods = len(old_due)
        self._allocate(2 * old_periods)
        for period in range(int(self._head[0]), self._tail):
            old, new = period % old_periods, period % len(self._due)
            self._due[new], self._slot_due[new], self._payload[new] = old_due[old], old_slot_due[old], old_payload[old]
            self.items[new] = old_items[old]

    def put(self, time_s: float, latencies_s: np.ndarray, delays_s: np.ndarray, lost: np.ndarray, row: int,
            wanted: np.ndarray, item: Any) -> int:
        """The period at time_s (s): each stream's message due at time_s + its latency (s) + its
        delay (delays_s[row], s), in flight unless lost[row] or not wanted (bools); returns its
        slot (whose payload row the caller may fill)."""
        slot = self._tail % len(self._due)
        first_due_s = self._put(self._due, self._slot_due, self._head, self._last_due, self.reorder, self._tail, time_s,
                                latencies_s, delays_s, lost, row, wanted)
        if first_due_s == _FULL:
            self._grow()
            return self.put(time_s, latencies_s, delays_s, lost, row, wanted, item)
        self.items[slot] = item
        self._tail += 1
        if first_due_s < self.next_due_s:
            self.next_due_s = first_due_s
        return slot

    def take(self, now_s: float, time_step_s: float) -> tuple[Sequence[int], Sequence[int]]:
        """The messages due by the step starting at now_s (`due`), in order of due time (then of
        putting), and out of flight: (their slots, their streams), good until the next take."""
        taken, self.next_due_s = self._take(self._due, self._slot_due, self._head, self._tail,
                                            now_s + 1e-3 * time_step_s,  # as `due`
                                            self._taken_slots, self._taken_streams, self._taken_due)
        slots, streams = self._taken_views
        return slots[:taken], streams[:taken]

    def __len__(self) -> int:
        return int(np.count_nonzero(self._due < math.inf))


#: _put_period's answer when every slot has a period in flight.
_FULL = -math.inf


@kernel
def _put_period(due, slot_due, head, last_due, reorder, tail, time_s, latencies_s, delays_s, lost, row,
                wanted):  # pragma: no cover
    """OutputLine.put's due times in slot tail % slots (head advanced past the empty periods
    first if the ring is full): the earliest of them (inf: none in flight), or _FULL."""
    slots, streams = due.shape
    if tail - head[0] >= slots:
        first = head[0]
        while first < tail and slot_due[first % slots] == np.inf:
            first += 1
        head[0] = first
        if tail - first >= slots:
            return -np.inf
    slot = tail % slots
    earliest = np.inf
    for i in range(streams):
        due_s = time_s + latencies_s[i] + delays_s[row, i]
        if not reorder:
            if due_s < last_due[i]:
                due_s = last_due[i]
            else:
                last_due[i] = due_s
        if wanted[i] and not lost[row, i]:
            due[slot, i] = due_s
            earliest = min(earliest, due_s)
        else:
            due[slot, i] = np.inf
    slot_due[slot] = earliest
    return earliest


@kernel
def _take_due(due, slot_due, head, tail, by_s, taken_slots, taken_streams, taken_due):  # pragma: no cover
    """OutputLine.take: the messages of the periods from head to tail due by by_s into taken_slots
    and taken_streams in order of due time, then of putting (an insertion sort, stable), marked out
    of flight; head past the periods with nothing left. (how many, the next due time)."""
    slots, streams = due.shape
    count = 0
    next_due = np.inf
    for period in range(head[0], tail):
        slot = period % slots
        if slot_due[slot] > by_s:
            next_due = min(next_due, slot_due[slot])
            continue
        left = np.inf
        for i in range(streams):
            due_s = due[slot, i]
            if due_s <= by_s:
                j = count
                while j > 0 and taken_due[j - 1] > due_s:
                    taken_due[j] = taken_due[j - 1]
                    taken_slots[j] = taken_slots[j - 1]
                    taken_streams[j] = taken_streams[j - 1]
                    j -= 1
                taken_due[j] = due_s
                taken_slots[j] = slot
                taken_streams[j] = i
                count += 1
                due[slot, i] = np.inf
            else:
                left = min(left, due_s)
        slot_due[slot] = left
        next_due = min(next_due, left)
    first = head[0]
    while first < tail and slot_due[first % slots] == np.inf:
        first += 1
    head[0] = first
    return count, next_due


class CommandLink:
    """The commands' direction over `topics` command topics: each command sent at a simulated time
    arrives delay later, or is lost; each topic its own random stream (one draw per command, in
    the order its commands are sent) and its own order (never overtaking unless reorder)."""

    def __init__(self, spec: LinkDirection, seed: int, topics: int = 1):
        self.channels = [LinkChannel(spec, 1, random_stream(seed, "commands", topic)) for topic in range(topics)]
        self.line = DelayLine(topics, spec.reorder)

    def set(self, **changes: float) -> None:
        """Change delay_s, jitter_s or loss of every topic from its next command on."""
        for channel in self.channels:
            channel.set(**changes)

    @property
    def spec(self) -> LinkDirection:
        return self.channels[0].spec

    @property
    def lost(self) -> int:
        """Commands lost so far."""
        return sum(channel.lost for channel in self.channels)

    def send(self, time_s: float, item: Any, topic: int = 0) -> Optional[float]:
        """Send item on a topic (its index) at time_s (s): when it is due, or None if it is lost."""
        delays, lost = self.channels[topic].draw()
        return self.line.put(time_s + delays[0], topic, item, lost[0])

    def arrived(self, now_s: float, time_step_s: float) -> list:
        """The commands due by the step starting at now_s, in order."""
        if not due(self.line.next_due_s, now_s, time_step_s):
            return []
        return self.line.take(now_s, time_step_s)
