"""The limit that DDS sets on fast mode: a process that publishes what the plant publishes in fast
mode at publish_rate 100 Hz (every output of a publish period, serialized the same way, and the
contact markers at 30 Hz) as fast as it can, without stepping any physics (unless asked, below).
Its simulated time per wall second is the most a plant could reach with the same subscribers on
the same machine.

    python -m flex_instrument_sim.apps.bare_publisher SECONDS [PHYSICS_STEPS]   (in the bench's ROS domain)

It waits for a subscriber on every output, then publishes for SECONDS and prints `limit_rtf=R`.
With PHYSICS_STEPS it also makes that many physics steps of the default case before each publish
period (1 ms each, the insertion profile's position set straight, no drive shaping, no commands)
and publishes their outputs: the most a plant whose publishing thread also steps the physics could reach.
"""

from __future__ import annotations

import sys
import time

import rclpy
from rclpy.node import Node

from ..core.config import DEFAULT_SCENARIO, load_scenario
from ..core.process import wait_until
from ..interface.table import NODE_NAME, Direction, OutputEncoder, port, ports_for
from ..physics import DriveSetpoint
from ..ros.messages import ContactMarkers, message_class, qos_profile
from ..ros.plant_loop import SUBSCRIBERS_PERIOD_S

PUBLISH_PERIOD_S = 0.01
PHYSICS_STEP_S = 0.001
MARKER_PERIOD_S = 1.0 / 30.0


def run(seconds: float, physics_steps: int = 0) -> float:
    """Publish for `seconds` of wall time, after physics_steps physics steps a publish period;
    returns simulated over wall time."""
    rclpy.init()
    node = Node(NODE_NAME)
    outputs = [p for p in ports_for("fast", crtk=False) if p.direction is Direction.OUTPUT]  # as bench's STREAMED
    publishers = {p.name: node.create_publisher(message_class(p.type_name), p.topic, qos_profile(p.qos))
                  for p in outputs + [port("contact_markers")]}
    scenario = load_scenario(DEFAULT_SCENARIO)
    model = scenario.build_model()
    model.load_kernels(PHYSICS_STEP_S)
    drive, start_m = scenario.drive, model.insertion_m - scenario.drive.setpoint(0.0).value
    encoder, markers = OutputEncoder(scenario.instrument.n_nodes), ContactMarkers(scenario.instrument.n_nodes)
    out = model.output()
    wait_until(lambda: all(p.get_subscription_count() > 0 for p in publishers.values()), 60.0,
               "a subscriber on every output")
    periods, last_markers_s, asked_s = 0, -1.0, -1e9
    started = time.monotonic()
    while (now := time.monotonic()) - started < seconds:
        periods += 1
        if physics_steps:
            for _ in range(physics_steps):
                model.step(DriveSetpoint.position(start_m + drive.setpoint(model.time_s).value), PHYSICS_STEP_S)
            out = model.output()
        else:
            out = type(out)(**{**vars(out), "time_s": periods * PUBLISH_PERIOD_S})
        if now - asked_s >= SUBSCRIBERS_PERIOD_S:  # as the plant's loop asks
            heard = [(output, publishers[output.name]) for output in outputs
                     if publishers[output.name].get_subscription_count() > 0]
            asked_s = now
        for output, publisher in heard:
            publisher.publish(encoder.encode(output, out))
        if periods * PUBLISH_PERIOD_S - last_markers_s >= MARKER_PERIOD_S - 1e-9:
            publishers["contact_markers"].publish(markers.serialized(out))
            last_markers_s = periods * PUBLISH_PERIOD_S
    wall_s = time.monotonic() - started
    node.destroy_node()
    rclpy.try_shutdown()
    return periods * PUBLISH_PERIOD_S / wall_s


if __name__ == "__main__":
    print(f"limit_rtf={run(float(sys.argv[1]), int(sys.argv[2]) if len(sys.argv) > 2 else 0):.2f}", flush=True)
