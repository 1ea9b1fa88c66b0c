"""The baseline of the realtime figures: a bare loop paced like the plant (the same RealtimePacer,
1 ms period, spinning between steps) that does what the plant's loop does around a step without
the physics: it takes the velocity commands that arrived, computes WORK_US of numpy in place of
the step, and publishes joint_states and proximal/wrench (the same serialized messages every
period). Its deadline misses are what the machine costs any 1 kHz Python loop beside the same
controller and subscribers; the plant's misses read as a ratio to them.

    python -m flex_instrument_sim.apps.pacing_baseline SECONDS [PRIORITY]   (in the bench's ROS domain)

It waits until its outputs have a subscriber and its commands a publisher, then runs for SECONDS
and prints `steps=N deadline_misses=M`. PRIORITY (1 to 99): paced as the plant with that
realtime_priority (SCHED_FIFO, sleeping until shortly before each period); SystemExit if refused.
"""

from __future__ import annotations

import math
import sys
import time

import numpy as np
import rclpy
from rclpy.node import Node

from ..core.config import DEFAULT_SCENARIO, load_scenario
from ..core.pacing import FIFO_SPIN_S, RealtimePacer, use_fifo_scheduling
from ..core.process import wait_until
from ..interface.table import NODE_NAME, OutputEncoder, port
from ..ros.messages import message_class, qos_profile
from ..ros.plant_loop import take

PERIOD_S = 1e-3
#: The work standing in for a step, us (a 10-element step is 15 to 20 us on this machine: doc/speed.md).
WORK_US = 20.0
_PUBLISHED = (port("joint_states"), port("proximal_wrench"))
_COMMAND = port("velocity_cmd")


class Work:
    """A fixed amount of numpy arithmetic that takes about work_us when the core is free
    (calibrated once), so that a preempted period still does the same work."""

    def __init__(self, work_us: float):
        self._a = np.linspace(0.0, 1.0, 64)
        self._b = np.empty_like(self._a)
        started = time.perf_counter()
        for _ in range(1000):
            self._one()
        one_s = (time.perf_counter() - started) / 1000
        self.repeats = max(1, round(work_us * 1e-6 / one_s))

    def _one(self) -> None:
        np.multiply(self._a, 1.0000001, out=self._b)
        np.add(self._b, 1e-9, out=self._a)

    def __call__(self) -> None:
        for _ in range(self.repeats):
            self._one()


def run(seconds: float, work_us: float = WORK_US, priority: int = 0) -> RealtimePacer:
    """Pace for `seconds` of wall time once the bench's controller and subscribers are there (at
    SCHED_FIFO priority if not 0); returns the pacer (its steps and deadline misses)."""
    rclpy.init()
    node = Node(f"{NODE_NAME}_pacing_baseline")
    publishers = [node.create_publisher(message_class(p.type_name), p.topic, qos_profile(p.qos)) for p in _PUBLISHED]
    commands = node.create_subscription(message_class(_COMMAND.type_name), _COMMAND.topic, lambda _: None,
                                        qos_profile(_COMMAND.qos))
    scenario = load_scenario(DEFAULT_SCENARIO)
    out = scenario.build_model().output()
    encoder = OutputEncoder(scenario.instrument.n_nodes)
    messages = [encoder.encode(p, out) for p in _PUBLISHED]
    work = Work(work_us)
    wait_until(lambda: all(p.get_subscription_count() > 0 for p in publishers) and commands.get_publisher_count() > 0,
               60.0, "the bench's subscribers and controller")
    spin_s = math.inf
    if priority:
        refused = use_fifo_scheduling(priority)
        if refused is not None:
            raise SystemExit(f"pacing_baseline: {refused}")
        spin_s = FIFO_SPIN_S
    pacer = RealtimePacer(PERIOD_S)
    started = time.monotonic()
    while time.monotonic() - started < seconds:
        pacer.wait_until_due(spin_s=spin_s)
        take(commands, raw=True)
        work()
        for publisher, data in zip(publishers, messages):
            publisher.publish(data)
        pacer.step_done()
    node.destroy_node()
    rclpy.try_shutdown()
    return pacer


if __name__ == "__main__":
    paced = run(float(sys.argv[1]), priority=int(sys.argv[2]) if len(sys.argv) > 2 else 0)
    print(f"steps={paced.steps} deadline_misses={paced.deadline_misses}", flush=True)
