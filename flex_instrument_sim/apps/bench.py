"""`flex-instrument-sim bench --ros`: the plant node's numbers, measured on this machine.

Each part starts the plant as a separate process (as users run it) in an isolated ROS domain:

- realtime: physics 1 kHz, publishing 1 kHz, a haptic controller in this process (subscribed to
  joint_states and proximal/wrench, sending the paper's insertion as position commands at 1 kHz)
  for the given wall seconds: deadline misses (from the plant's diagnostics) and how far simulated time trails the
  wall clock at the end;
- latency: position commands published by this process at rest, to the first joint_states that
  moves: median and 99th percentile;
- realtime_recording: the same with record_path set (recording must not slow the plant);
- fast: the paper's insertion (1 m at 10 mm/s) in fast mode, publishing at 100 Hz of simulated
  time: simulated time over wall time;
- report: `report` on 100 s of 1 kHz plant data (made offline): wall seconds.
"""

from __future__ import annotations

import os
import statistics
import subprocess
import tempfile
import threading
import time
from pathlib import Path
from dataclasses import dataclass
from typing import Optional

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from ..interface.table import Direction, Port, port, ports
from ..physics import InsertionProfile
from ..core.process import wait_until
from ..ros.messages import message_class
from ..ros.graph import RosClient, SubprocessPlant, cli_command, isolate_ros_traffic, isolated_domain_id


#: The plant's outputs at publish_rate and marker_rate (each gets a subscriber in the fast bench).
STREAMED = ports(Direction.OUTPUT, Direction.MARKERS)


@dataclass
class RealtimeResult:
    steps: int
    deadline_misses: int
    simulated_behind_wall_ms: float

    def line(self) -> str:
        share = 100.0 * self.deadline_misses / max(self.steps, 1)
        return (f"realtime physics_hz=1000 publish_hz=1000 commands_hz=1000 steps={self.steps} "
                f"deadline_misses={self.deadline_misses} ({share:.3f} %) "
                f"simulated_behind_wall_ms={self.simulated_behind_wall_ms:.3f}")


def _sink(client: RosClient, streamed: list[Port]) -> Node:
    """Subscriptions that no executor takes from: the plant really publishes (and DDS delivers)
    every message, while this process spends nothing on them. Returns the node to destroy."""
    sink = Node("flex_plant_bench_sink", context=client.context)
    for port_ in streamed:
        subscription = sink.create_subscription(message_class(port_.type_name), client.name(port_.topic), lambda _: None,
                                                QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE), raw=True)
        wait_until(subscription.get_publisher_count, 30.0, f"a publisher matched on {port_.topic}")
    return sink


def _driver(domain: int, *profile: str) -> subprocess.Popen:
    env = {**os.environ, **isolate_ros_traffic(domain)}
    return subprocess.Popen(cli_command("drive", *profile), env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def _diagnostics(message: DiagnosticArray) -> dict[str, str]:
    return {kv.key: kv.value for kv in message.status[0].values}


def bench_realtime(seconds: float, extra_parameters: Optional[dict] = None) -> RealtimeResult:
    """Realtime plant at 1 kHz, publishing at 1 kHz, with a haptic controller in this process: it
    listens to joint_states and proximal/wrench and sends the paper's insertion as position
    commands at 1 kHz of wall time."""
    domain = isolated_domain_id()
    plant = SubprocessPlant({"time_mode": "realtime", "physics_rate": 1000.0, "publish_rate": 1000.0,
                             **(extra_parameters or {})}, domain)
    client = RosClient(domain)
    stop = threading.Event()
    controller = threading.Thread(target=_haptic_controller, args=(client, stop), daemon=True)
    sink = None
    try:
        diagnostics = client.subscribe("diagnostics", DiagnosticArray, timeout_s=60.0)
        # The device's side of the loop: the plant really publishes both at 1 kHz; this process,
        # sharing the two cores with the plant, spends nothing on them.
        sink = _sink(client, [port("joint_states"), port("proximal_wrench")])
        diagnostics.wait_for(timeout_s=10.0)
        controller.start()
        first = _diagnostics(diagnostics.wait_for(after=len(diagnostics), timeout_s=5.0))
        started = time.monotonic()
        while time.monotonic() - started < seconds:
            time.sleep(0.5)
        last = _diagnostics(diagnostics.wait_for(after=len(diagnostics), timeout_s=5.0))
    finally:
        stop.set()
        if controller.is_alive():
            controller.join()
        if sink is not None:
            sink.destroy_node()
        client.close()
        plant.stop()
    return RealtimeResult(int(last["steps"]) - int(first["steps"]),
                          int(last["deadline_misses"]) - int(first["deadline_misses"]),
                          float(last["simulated_behind_wall_ms"]))


def _haptic_controller(client: RosClient, stop: threading.Event) -> None:
    """Position commands at 1 kHz of wall time following the paper's insertion profile."""
    publisher = client.publisher(port("position_cmd").topic, Float64)
    profile = InsertionProfile(1.0)
    started = time.monotonic()
    tick = 0
    while not stop.is_set():
        tick += 1
        left = started + tick * 1e-3 - time.monotonic()
        if left > 0:
            time.sleep(left)
        publisher.publish(Float64(data=profile.setpoint(time.monotonic() - started).value))


def bench_latency(trials: int = 200) -> tuple[float, float]:
    """(median, 99th percentile) in ms from a position command to the first joint_states that moves."""
    domain = isolated_domain_id()
    plant = SubprocessPlant({"time_mode": "realtime", "physics_rate": 1000.0, "publish_rate": 1000.0}, domain)
    client = RosClient(domain)
    latencies: list[float] = []
    try:
        joints = client.subscribe(port("joint_states").topic, JointState, timeout_s=60.0)
        command = client.publisher(port("position_cmd").topic, Float64)
        joints.wait_for(timeout_s=10.0)
        target = 0.0
        for trial in range(trials):
            rest = joints.wait_for(lambda m, target=target: abs(m.position[0] - target) < 1e-12
                                   and abs(m.velocity[0]) < 1e-12,
                                   after=max(len(joints) - 1, 0), timeout_s=10.0)
            # At rest the prescribed position is exact: the first sample that differs reflects the command.
            seen = len(joints)
            target = 0.001 if trial % 2 == 0 else 0.0
            sent = time.monotonic()
            command.publish(Float64(data=target))
            moved = joints.wait_for(lambda m, rest=rest: m.position[0] != rest.position[0], after=seen, timeout_s=5.0)
            latencies.append((joints.arrivals_s[joints.messages.index(moved, seen)] - sent) * 1e3)
    finally:
        client.close()
        plant.stop()
    latencies.sort()
    return statistics.median(latencies), latencies[min(len(latencies) - 1, int(0.99 * len(latencies)))]


def bench_fast() -> float:
    """Simulated over wall time for the paper's insertion (the scenario driver) in fast mode,
    publishing every output at 100 Hz of simulated time (each has a subscriber)."""
    domain = isolated_domain_id()
    plant = SubprocessPlant({"time_mode": "fast", "publish_rate": 100.0}, domain)
    client = RosClient(domain)
    driver = None
    sink = None
    try:
        diagnostics = client.subscribe("diagnostics", DiagnosticArray, timeout_s=60.0)
        sink = _sink(client, list(STREAMED))
        diagnostics.wait_for(timeout_s=10.0)
        driver = _driver(domain, "insertion")
        seen = len(diagnostics)
        diagnostics.wait_for(lambda m: int(_diagnostics(m)["accepted_commands"]) > 0, after=seen, timeout_s=60.0)
        first = diagnostics.last
        last = diagnostics.wait_for(lambda m: int(_diagnostics(m)["accepted_commands"]) > 0 and driver.poll() is not None,
                                    after=diagnostics.messages.index(first) + 1, timeout_s=600.0)
    finally:
        if driver is not None and driver.poll() is None:
            driver.terminate()
        if sink is not None:
            sink.destroy_node()
        client.close()
        plant.stop()
    simulated = float(_diagnostics(last)["simulated_time_s"]) - float(_diagnostics(first)["simulated_time_s"])
    wall = diagnostics.arrivals_s[diagnostics.messages.index(last)] - diagnostics.arrivals_s[diagnostics.messages.index(first)]
    return simulated / wall


def bench_lockstep(seconds: float) -> float:
    """Simulated over wall time in lockstep mode on the paper's arc case (publishing at 100 Hz)
    with a Python controller in this process answering every joint_states with the paper's
    insertion as a position command."""
    domain = isolated_domain_id()
    plant = SubprocessPlant({"time_mode": "lockstep", "publish_rate": 100.0}, domain)
    client = RosClient(domain)
    profile = InsertionProfile(1.0)
    try:
        command = client.publisher(port("position_cmd").topic, Float64)
        joints = client.node.create_subscription(
            JointState, client.name(port("joint_states").topic),
            lambda m: command.publish(Float64(data=profile.setpoint(m.header.stamp.sec + m.header.stamp.nanosec * 1e-9).value)),
            QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
        wait_until(lambda: joints.get_publisher_count() > 0, 60.0, "the plant's joint_states")
        diagnostics = client.subscribe(port("diagnostics").topic, DiagnosticArray, timeout_s=60.0)
        command.publish(Float64(data=0.0))  # answers the outputs published before the controller was there
        first = diagnostics.wait_for(after=len(diagnostics), timeout_s=10.0)
        started = time.monotonic()
        while time.monotonic() - started < seconds:
            time.sleep(0.5)
        last = diagnostics.wait_for(after=len(diagnostics), timeout_s=10.0)
    finally:
        client.close()
        plant.stop()
    simulated = float(_diagnostics(last)["simulated_time_s"]) - float(_diagnostics(first)["simulated_time_s"])
    wall = diagnostics.arrivals_s[diagnostics.messages.index(last)] - diagnostics.arrivals_s[diagnostics.messages.index(first)]
    return simulated / wall


def bench_report(seconds: float = 100.0) -> tuple[int, float]:
    """(messages, wall s) of `report` on `seconds` of 1 kHz plant data."""
    from ..analysis.report import report
    from ..bag.plant_recorder import write_paper_recording
    from ..bag.reader import open_recording

    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "paper_1khz.mcap"
        write_paper_recording(path, seconds)
        started = time.perf_counter()
        recording = open_recording(path)
        report(recording, Path(folder) / "report")
        return sum(recording.counts.values()), time.perf_counter() - started


def run(seconds: float) -> int:
    print(bench_realtime(seconds).line(), flush=True)
    with tempfile.TemporaryDirectory() as folder:
        recorded = bench_realtime(seconds, {"record_path": str(Path(folder) / "bench.mcap")})
        print(recorded.line().replace("realtime ", "realtime_recording "), flush=True)
    median_ms, p99_ms = bench_latency()
    print(f"latency position_cmd->joint_states median_ms={median_ms:.2f} p99_ms={p99_ms:.2f} n=200", flush=True)
    print(f"fast publish_hz=100 rtf={bench_fast():.1f}", flush=True)
    print(f"lockstep publish_hz=100 controller=python rtf={bench_lockstep(min(seconds, 20.0)):.1f}", flush=True)
    messages, wall = bench_report()
    print(f"report simulated_s=100 rate_hz=1000 messages={messages} wall_s={wall:.1f}", flush=True)
    return 0
