"""Pacing fixed physics steps to the wall clock (no ROS): when each step is due, deadline misses,
and a bounded catch-up after an overrun."""

from __future__ import annotations

import os
import time
from typing import Callable, Optional


#: How long before each step a loop under SCHED_FIFO stops sleeping and spins, s: spinning all the
#: time, it would be throttled by the kernel (sched_rt_runtime_us: 50 ms in every second).
FIFO_SPIN_S = 2e-4
#: The realtime loop's SCHED_FIFO priority by default, the one ros2_control's controller manager
#: runs its loop at.
DEFAULT_REALTIME_PRIORITY = 50


def use_fifo_scheduling(priority: int) -> Optional[str]:
    """Put the calling thread under SCHED_FIFO at priority (1 to 99): it then runs as soon as it is
    due, before every thread of the normal policy. Returns None, or why the OS refused (no
    CAP_SYS_NICE nor rtprio limit)."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except OSError as error:
        return f"SCHED_FIFO priority {priority} refused: {error.strerror}"
    return None


class RealtimePacer:
    """Step k (from 1 after a restart) may start at origin + (k - 1) * period and must finish by
    origin + k * period, period = step_s / real_time_factor (wall s). A step that finishes late is
    a deadline miss; the next steps then start at once to catch up. If the loop is more than
    max_catch_up_steps behind, the lost time is dropped (a resync) instead of being chased.
    """

    def __init__(self, step_s: float, real_time_factor: float = 1.0, max_catch_up_steps: int = 20,
                 clock: Callable[[], float] = time.monotonic, sleep: Callable[[float], None] = time.sleep):
        if not step_s > 0.0 or not real_time_factor > 0.0:
            raise ValueError(f"step_s and real_time_factor must be > 0, got {step_s}, {real_time_factor}")
        self.step_s = step_s
        self.real_time_factor = real_time_factor
        self.max_catch_up_steps = max_catch_up_steps
        self._clock, self._sleep = clock, sleep
        self.steps = 0
        self.deadline_misses = 0
        self.resyncs = 0
        self.lost_wall_s = 0.0
        self.restart()

    @property
    def period_s(self) -> float:
        return self.step_s / self.real_time_factor

    def restart(self) -> None:
        """Start pacing from now (after a pause, or a change of real_time_factor)."""
        self._origin = self._clock()
        self._since_origin = 0
        self._dropped_since_restart_s = 0.0

    def set_real_time_factor(self, real_time_factor: float) -> None:
        self.real_time_factor = real_time_factor
        self.restart()

    def wait_until_due(self, stop: Callable[[], bool] = lambda: False, spin_s: float = 0.0) -> None:
        """Wait until the next step may start (returns early if stop() turns true), sleeping, and
        over the last spin_s (s; math.inf: all the time) yielding the processor in a loop.

        A core that idles between steps wakes up slowly on virtual machines (doc/ros-interface.md, Time modes), so
        spinning keeps the step time steady at the cost of a busy core. Other threads still run:
        each yield releases the interpreter.
        """
        due = self._origin + self._since_origin * self.period_s
        while not stop():
            left = due - self._clock()
            if left <= 0.0:
                return
            if left <= spin_s:
                os.sched_yield()
            else:
                self._sleep(min(left - spin_s, 0.05))

    def step_done(self) -> None:
        """Account for the step just computed: a miss if late, a resync if hopelessly behind."""
        self._since_origin += 1
        self.steps += 1
        now = self._clock()
        deadline = self._origin + self._since_origin * self.period_s
        if now > deadline:
            self.deadline_misses += 1
            behind = now - deadline
            if behind > self.max_catch_up_steps * self.period_s:
                self.resyncs += 1
                self.lost_wall_s += behind
                self._dropped_since_restart_s += behind
                self._origin += behind

    def lag_s(self, at_s: Optional[float] = None) -> float:
        """Wall time (s) by which the paced steps trail the wall clock at at_s (s, the clock's;
        default now) since the last restart (negative: ahead), not counting time dropped by resyncs."""
        return ((self._clock() if at_s is None else at_s) - self._origin) - self._since_origin * self.period_s

    def simulated_behind_s(self) -> float:
        """Simulated time (s) by which the plant trails wall clock x real_time_factor since the last
        restart, time dropped by resyncs included (negative: ahead)."""
        return (self.lag_s() + self._dropped_since_restart_s) * self.real_time_factor
