"""The link between a controller and the plant, in simulated time (`link:`; no ROS): each message
delayed by delay_s plus a normal jitter (the total never below 0), lost with a probability, and
in bursts (a Gilbert-Elliott channel), one random stream per direction keyed by the seed.

`LinkChannel` draws, for each message of each of its streams (one stream of commands; one per
output topic), whether it is lost and its delay; the draws are made in blocks of BLOCK_DRAWS, so
that a draw costs an index, and are the same whatever the messages are used for. `DelayLine`
holds what is in flight until it is due.
"""

from __future__ import annotations

import heapq
import itertools
import math
from dataclasses import replace
from typing import Any, Optional

import numpy as np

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
        self._delays = np.zeros((BLOCK_DRAWS, width))
        self._lost = np.zeros((BLOCK_DRAWS, width), dtype=bool)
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

    def draw(self) -> tuple[list[float], list[bool]]:
        """The next message of every stream: its delay (s, >= 0) and whether it is lost, `width`
        each."""
        if self._next == BLOCK_DRAWS:
            self._refill()
        k = self._next
        self._next = k + 1
        self.messages += self.width
        self.lost += self._lost_counts[k]
        return self._delay_rows[k], self._lost_rows[k]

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
        delays = self._delays[start:]
        np.multiply(self._jitter[start:], spec.jitter_s, out=delays)
        delays += spec.delay_s
        np.maximum(delays, 0.0, out=delays)
        np.less(self._loss_draws[start:], spec.loss, out=self._lost[start:])
        if self._burst is not None:
            self._lost[start:] |= self._burst[start:]
        self._delay_rows = self._delays.tolist()
        self._lost_rows = self._lost.tolist()
        self._lost_counts = np.count_nonzero(self._lost, axis=1).tolist()


def gilbert_elliott(changes: np.ndarray, bad: np.ndarray, enter: float, leave: float) -> np.ndarray:
    """The states (True: bad) of a Gilbert-Elliott channel over rows of uniform draws `changes`
    (draws, streams), from the states `bad` before the first row: a good stream turns bad where its
    draw < enter, a bad one good where its draw >= leave. Without a loop over the draws: a draw that
    gives the same state from either state resets the chain, one that gives the other state from
    either flips it, and the rest hold it."""
    if_good, if_bad = changes < enter, changes >= leave
    resets, flips = if_good == if_bad, if_good & ~if_bad
    flipped = np.cumsum(flips, axis=0)
    rows = np.arange(len(changes))[:, None]
    last_reset = np.maximum.accumulate(np.where(resets, rows, -1), axis=0)
    since = np.maximum(last_reset, 0)
    columns = np.arange(changes.shape[1])
    start = np.where(last_reset >= 0, if_good[since, columns], bad)
    flips_since = flipped - np.where(last_reset >= 0, flipped[since, columns], 0)
    return start ^ (flips_since % 2 == 1)


class DelayLine:
    """Messages in flight, each due at a simulated time: `put` then `take(now_s)` the due ones in
    order of due time (then of putting). Per stream (an index), a message is never due before the
    one put before it unless `reorder`."""

    def __init__(self, streams: int, reorder: bool = False):
        self._heap: list = []
        self._order = itertools.count()
        self._last_due = [-math.inf] * streams
        self.reorder = reorder
        #: When the next message is due (s; inf: none in flight).
        self.next_due_s = math.inf

    def put(self, due_s: float, stream: int, item: Any) -> float:
        """Put item of stream in flight, due at due_s (s; later if it would overtake); returns when it is due."""
        if not self.reorder:
            last_due_s = self._last_due[stream]
            if due_s < last_due_s:
                due_s = last_due_s
            else:
                self._last_due[stream] = due_s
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
        if lost[0]:
            return None
        return self.line.put(time_s + delays[0], topic, item)

    def arrived(self, now_s: float, time_step_s: float) -> list:
        """The commands due by the step starting at now_s, in order."""
        if not due(self.line.next_due_s, now_s, time_step_s):
            return []
        return self.line.take(now_s, time_step_s)
