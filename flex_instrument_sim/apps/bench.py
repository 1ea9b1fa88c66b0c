"""`flex-instrument-sim bench --ros`: the plant node's numbers, measured on this machine.

Each part starts the plant as a separate process (as users run it) in an isolated ROS domain:

- realtime: the plant's defaults (the loop under SCHED_FIFO 50), physics 1 kHz, publishing 1 kHz,
  a haptic controller in a process of its own (apps/haptic_controller.py: it deserializes every
  joint_states and proximal/wrench and sends a velocity command tracking the paper's insertion
  every millisecond) for the given wall seconds: deadline misses (from the plant's diagnostics)
  and how far simulated time trails the wall clock at the end;
- latency: position commands published by this process at rest, to the first joint_states that
  moves: median and 99th percentile;
- realtime_recording: the same with record_path set (recording must not slow the plant);
- pacing_baseline: a bare loop paced like the plant (SCHED_FIFO 50), with 20 us of numpy in place
  of the step, taking the same controller's commands and publishing to it
  (apps/pacing_baseline.py): its deadline misses are the machine's share of the realtime figures;
- realtime_normal, realtime_recording_normal, pacing_baseline_normal: the three above with the
  loop at the normal policy (realtime_priority 0);
- fast: the paper's insertion (1 m at 10 mm/s) in fast mode, publishing at 100 Hz of simulated
  time: simulated time over wall time; beside it the bare publisher's (apps/bare_publisher.py,
  the same messages to the same subscribers: the limit DDS sets), and the bare publisher's with 10
  physics steps a period on its thread (what a plant stepping and publishing on one thread reaches);
- streamed: position commands streamed by a controller process (ramps into the frictionless arc at
  100 Hz and 1 kHz, the fine sine in the Bezier tube), in realtime and in lockstep: the force's mean
  and ripple, the sine's backlash and peak force against offline;
- lockstep: a Python controller in this process answering every joint_states at 100 Hz: simulated
  time over wall time;
- report: `report` on 100 s of 1 kHz plant data (made offline): wall seconds;
- view: realtime runs (as realtime) alternating without and with `view` beside the plant and one
  Foxglove client in this process subscribed to joint_states, tip/pose, the wrenches and both
  marker topics (VIEW_PAIRS of each): the median over the pairs of the deadline-miss difference in
  percentage points, and the view's CPU share (% of one core, from /proc) during them and during a
  run at the default publish rate (100 Hz).

`--only NAME[,NAME]` runs some of them (PARTS). `bench --soak` is apps/soak.py.
"""

from __future__ import annotations

import functools
import multiprocessing
import os
import random
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from contextlib import ExitStack, contextmanager, nullcontext
from pathlib import Path
from dataclasses import dataclass
from typing import Callable, ContextManager, Iterator, Optional, Sequence

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

import numpy as np

from ..interface.table import Direction, Port, port, ports
from ..physics import InsertionProfile
from ..core.pacing import DEFAULT_REALTIME_PRIORITY
from ..core.process import HarnessTimeout, wait_until
from ..ros.messages import message_class, time_of
from ..ros.graph import RosClient, SubprocessPlant, cli_command, fresh_domain_id, isolate_ros_traffic
from .errors import BenchError
from .pacing_baseline import WORK_US


#: The plant's own outputs at publish_rate and marker_rate (each gets a subscriber in the fast bench);
#: not the CRTK ones, which carry the same values, so that the numbers compare with earlier runs.
STREAMED = tuple(p for p in ports(Direction.OUTPUT, Direction.MARKERS) if not p.crtk)


@dataclass
class RealtimeResult:
    steps: int
    deadline_misses: int
    controller: dict[str, float]
    simulated_behind_wall_ms: Optional[float] = None
    recording_drops: Optional[int] = None

    def line(self, name: str = "realtime", loop: str = "physics_hz=1000") -> str:
        share = 100.0 * self.deadline_misses / max(self.steps, 1)
        behind = "" if self.simulated_behind_wall_ms is None else \
            f" simulated_behind_wall_ms={self.simulated_behind_wall_ms:.3f}"
        drops = "" if self.recording_drops is None else f" recording_drops={self.recording_drops}"
        seconds = max(self.controller.get("seconds", 0.0), 1e-9)
        rates = " ".join(f"controller_{what}_hz={self.controller.get(what, 0) / seconds:.0f}"
                         for what in ("commands", "joint_states", "wrenches"))
        return (f"{name} {loop} publish_hz=1000 {rates} steps={self.steps} "
                f"deadline_misses={self.deadline_misses} ({share:.3f} %){behind}{drops}")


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


def diagnostic_values(message: DiagnosticArray) -> dict[str, str]:
    return {kv.key: kv.value for kv in message.status[0].values}


def faulted(message: DiagnosticArray) -> bool:
    """Whether the plant's diagnostics report a fault (ERROR: it holds its state until reset)."""
    return message.status[0].level == DiagnosticStatus.ERROR


def refuse_a_fault(message: DiagnosticArray, what: str) -> None:
    """BenchError naming the plant's fault if the diagnostics report one (a faulted plant does not
    simulate: whatever the part waits for would not come)."""
    if faulted(message):
        raise BenchError(f"{what}: the plant faulted: {message.status[0].message}")


@contextmanager
def haptic_load(client: RosClient) -> Iterator[dict[str, float]]:
    """The device's side of a realtime run while the block runs: the haptic controller
    (apps/haptic_controller.py) as a process of its own in the client's domain, which deserializes
    every joint_states and proximal/wrench and sends a velocity command every millisecond, as a
    user's controller does. Enters once its command publisher is matched; yields a dict that holds
    the controller's own counts once the block has ended (seconds, commands, joint_states, wrenches)."""
    counts: dict[str, float] = {}
    env = {**os.environ, "ROS_DOMAIN_ID": str(client.context.get_domain_id()),
           "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    controller = subprocess.Popen([sys.executable, "-m", "flex_instrument_sim.apps.haptic_controller"], env=env,
                                  stdout=subprocess.PIPE, text=True)
    try:
        command_topic = client.name(port("velocity_cmd").topic)
        wait_until(lambda: client.node.count_publishers(command_topic) > 0 or controller.poll() is not None, 60.0,
                   "the haptic controller's command publisher")
        if controller.poll() is not None:
            raise BenchError(f"the haptic controller ended at once with exit code {controller.returncode}")
        yield counts
    finally:
        if controller.poll() is None:
            controller.send_signal(signal.SIGINT)
        try:
            output, _ = controller.communicate(timeout=10.0)
        except subprocess.TimeoutExpired:
            controller.kill()
            output, _ = controller.communicate()
        counts.update((key, float(value)) for key, value in (item.split("=") for item in output.split()))


def bench_realtime(seconds: float, extra_parameters: Optional[dict] = None,
                   beside: Optional[Callable[[int], ContextManager]] = None) -> RealtimeResult:
    """Realtime plant at 1 kHz, publishing at 1 kHz (unless extra_parameters say otherwise), with
    the haptic controller's process (haptic_load) and what beside(domain) runs; its diagnostics
    over `seconds` of wall time, from the first command it took."""
    domain = fresh_domain_id()
    plant = SubprocessPlant({"time_mode": "realtime", "physics_rate": 1000.0, "publish_rate": 1000.0,
                             **(extra_parameters or {})}, domain)
    client = RosClient(domain)
    try:
        diagnostics = client.subscribe("diagnostics", DiagnosticArray, timeout_s=60.0)
        with haptic_load(client) as controller, (beside(domain) if beside else nullcontext()):
            diagnostics.wait_for(lambda m: int(diagnostic_values(m)["accepted_commands"]) > 0, timeout_s=30.0)
            first = diagnostic_values(diagnostics.wait_for(after=len(diagnostics), timeout_s=5.0))
            started = time.monotonic()
            while time.monotonic() - started < seconds:
                time.sleep(0.5)
            end = diagnostics.wait_for(after=len(diagnostics), timeout_s=5.0)
            refuse_a_fault(end, "realtime")
            last = diagnostic_values(end)
    finally:
        client.close()
        plant.stop()
    recording = bool((extra_parameters or {}).get("record_path"))
    return RealtimeResult(int(last["steps"]) - int(first["steps"]),
                          int(last["deadline_misses"]) - int(first["deadline_misses"]), controller,
                          float(last["simulated_behind_wall_ms"]), int(last["recording_drops"]) if recording else None)


def bench_pacing_baseline(seconds: float, priority: int = DEFAULT_REALTIME_PRIORITY) -> RealtimeResult:
    """The bare paced loop (apps/pacing_baseline.py) in its own process for `seconds` (at SCHED_FIFO
    priority if not 0), beside the realtime bench's load (haptic_load)."""
    domain = fresh_domain_id()
    env = {**os.environ, **isolate_ros_traffic(domain)}
    baseline = subprocess.Popen([sys.executable, "-m", "flex_instrument_sim.apps.pacing_baseline", str(seconds),
                                 str(priority)], env=env, stdout=subprocess.PIPE, text=True)
    client = RosClient(domain)
    try:
        with haptic_load(client) as controller:
            output, _ = baseline.communicate(timeout=120.0 + seconds)
    finally:
        if baseline.poll() is None:
            baseline.kill()
        client.close()
    if baseline.returncode != 0:
        raise BenchError(f"the pacing baseline ended with exit code {baseline.returncode}")
    counts = dict(item.split("=") for item in output.split())
    return RealtimeResult(int(counts["steps"]), int(counts["deadline_misses"]), controller)


def bench_latency(trials: int = 200) -> tuple[float, float]:
    """(median, 99th percentile) in ms from a position command to the first joint_states that moves."""
    domain = fresh_domain_id()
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
    domain = fresh_domain_id()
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
        diagnostics.wait_for(lambda m: int(diagnostic_values(m)["accepted_commands"]) > 0, after=seen, timeout_s=60.0)
        first = diagnostics.last
        last = diagnostics.wait_for(lambda m: faulted(m) or (int(diagnostic_values(m)["accepted_commands"]) > 0
                                                             and driver.poll() is not None),
                                    after=diagnostics.messages.index(first) + 1, timeout_s=600.0)
        refuse_a_fault(last, "fast mode")
    finally:
        if driver is not None and driver.poll() is None:
            driver.terminate()
        if sink is not None:
            sink.destroy_node()
        client.close()
        plant.stop()
    simulated = float(diagnostic_values(last)["simulated_time_s"]) - float(diagnostic_values(first)["simulated_time_s"])
    wall = diagnostics.arrivals_s[diagnostics.messages.index(last)] - diagnostics.arrivals_s[diagnostics.messages.index(first)]
    return simulated / wall


def bench_fast_limit(seconds: float = 10.0, physics_steps: int = 0) -> float:
    """What a bare publisher of the same messages reaches with the fast bench's subscribers (this
    process's sink and a driver process): the limit DDS sets on fast mode (apps/bare_publisher.py);
    with physics_steps, the bare publisher also stepping the physics that many times a period."""
    domain = fresh_domain_id()
    env = {**os.environ, **isolate_ros_traffic(domain)}
    publisher = subprocess.Popen([sys.executable, "-m", "flex_instrument_sim.apps.bare_publisher", str(seconds),
                                  str(physics_steps)], env=env, stdout=subprocess.PIPE, text=True)
    client = RosClient(domain)
    driver = sink = None
    try:
        sink = _sink(client, list(STREAMED))
        driver = _driver(domain, "insertion")
        output, _ = publisher.communicate(timeout=120.0 + seconds)
    finally:
        if publisher.poll() is None:
            publisher.kill()
        if driver is not None and driver.poll() is None:
            driver.terminate()
        if sink is not None:
            sink.destroy_node()
        client.close()
    return float(output.strip().rsplit("limit_rtf=", 1)[1])


@dataclass(frozen=True)
class StreamedRun:
    """What a controller saw of a plant while streaming position commands: joint_states and
    tip/pose messages, and the plant time (s) at which the stream's time 0 was."""

    joints: list
    tips: list
    start_s: float


def stream_positions(scenario_yaml: str, time_mode: str, command_rate_hz: float, target_m: Callable[[float], float],
                     duration_s: float, publish_rate_hz: Optional[float] = None, jitter: float = 0.3,
                     seed: int = 1) -> StreamedRun:
    """A controller in this process streams target_m(t) as position commands into a plant process
    running scenario_yaml, for duration_s of plant time. realtime: at command_rate_hz of wall time
    with send times jittered by +-jitter of a period, t the wall time since the stream began, the
    plant publishing at publish_rate_hz (default command_rate_hz); lockstep: one command answering
    each joint_states (published at command_rate_hz), t its stamp, so the stream begins at the
    plant's time 0 as an offline run does; with publish_rate_hz above command_rate_hz the plant
    runs lockstep_outputs_per_command publish periods per command and the controller answers
    the joint_states that end them). target_m must pickle (the realtime controller runs in a process
    of its own): RampTarget, ProfileTarget."""
    domain = fresh_domain_id()
    with tempfile.TemporaryDirectory() as folder:
        config = Path(folder) / "streamed.yaml"
        config.write_text(scenario_yaml)
        lockstep = time_mode == "lockstep"
        publish_rate_hz = command_rate_hz if publish_rate_hz is None else publish_rate_hz
        outputs_per_command = round(publish_rate_hz / command_rate_hz)
        plant = SubprocessPlant({"time_mode": time_mode, "publish_rate": publish_rate_hz, "config": str(config),
                                 "lockstep_timeout": 30.0, "lockstep_outputs_per_command": outputs_per_command},
                                domain)
        client = RosClient(domain)
        spawn = multiprocessing.get_context("spawn")
        started, go, stop = spawn.Event(), spawn.Event(), spawn.Event()
        streamer = None
        try:
            diagnostics = client.subscribe(port("diagnostics").topic, DiagnosticArray, timeout_s=60.0)
            # queues for a whole run at 1 kHz: a measurement held up for a moment loses nothing
            joints = client.subscribe(port("joint_states").topic, JointState, timeout_s=60.0)
            tips = client.subscribe(port("tip_pose").topic, PoseStamped)
            command = client.publisher(port("position_cmd").topic, Float64)
            start_s = 0.0  # realtime: the plant's time of the first output after the stream began
            if lockstep:
                def answer(message: JointState) -> None:
                    stamp_s = time_of(message.header.stamp)
                    if round(stamp_s * publish_rate_hz) % outputs_per_command == 0:
                        command.publish(Float64(data=target_m(stamp_s)))

                answering = client.node.create_subscription(JointState, client.name(port("joint_states").topic),
                                                            answer, 10)
                wait_until(lambda: answering.get_publisher_count() > 0, 60.0, "the plant's joint_states answered")
            # In lockstep the plant waits for an answer to the outputs it sent before we listened,
            # and the first command after discovery may be lost: ask until the plant has moved on
            # from time 0 (from then on `answer` keeps it going). Not at once again: a second
            # command arriving after the plant moved would put it one period ahead of the answers.
            for _ in range(60):
                command.publish(Float64(data=target_m(0.0)))
                try:
                    joints.wait_for(lambda m: time_of(m.header.stamp) > 0.0, timeout_s=0.5)
                    break
                except HarnessTimeout:
                    continue
            if not lockstep:
                # The controller in a process of its own, as users run one: beside this process's
                # subscriptions (2 kHz of messages) a thread here stalled up to 31 ms between sends.
                streamer = spawn.Process(target=_stream, args=(domain, port("position_cmd").topic, target_m,
                                                               command_rate_hz, jitter, seed, started, go, stop),
                                         daemon=True)
                streamer.start()
                if not started.wait(60.0):
                    raise HarnessTimeout("the streaming controller process did not start within 60 s")
                # The plant may match the controller's publisher well after the controller matched
                # it (1.5 s seen): the stream goes once the plant counts commands arriving from it.
                seen = diagnostics.wait_for(after=len(diagnostics), timeout_s=10.0)
                accepted = int(diagnostic_values(seen)["accepted_commands"])
                diagnostics.wait_for(lambda m: int(diagnostic_values(m)["accepted_commands"]) > accepted,
                                     after=diagnostics.messages.index(seen) + 1, timeout_s=30.0)
                go.set()
                start_s = time_of(joints.wait_for(after=len(joints), timeout_s=10.0).header.stamp)
            joints.wait_for(lambda m: time_of(m.header.stamp) >= start_s + duration_s, timeout_s=60.0 + 3 * duration_s)
            tips.wait_for(lambda m: time_of(m.header.stamp) >= start_s + duration_s, timeout_s=10.0)
        finally:
            stop.set()
            if streamer is not None:
                streamer.join(10.0)
                if streamer.is_alive():
                    streamer.kill()
            client.close()
            plant.stop()
    return StreamedRun(list(joints.messages), list(tips.messages), start_s)


def _stream(domain: int, topic: str, target_m: Callable[[float], float], command_rate_hz: float, jitter: float,
            seed: int, started, go, stop) -> None:
    """A controller process: position commands at command_rate_hz of wall time, each send
    jittered by +-jitter of a period, from `started` (its publisher matched) target_m(0), from `go`
    target_m(t), t the wall time since `go`, until `stop`."""
    client = RosClient(domain, name="flex_plant_bench_streamer")
    try:
        command = client.publisher(topic, Float64)
        rng = random.Random(seed)
        started.set()
        wall_start, sent = time.monotonic(), 0
        while not stop.is_set():
            if not go.is_set():
                wall_start, sent = time.monotonic(), 0
            sent += 1
            left = wall_start + (sent + rng.uniform(-jitter, jitter)) / command_rate_hz - time.monotonic()
            if left > 0.0:
                stop.wait(left)
            command.publish(Float64(data=target_m(max(time.monotonic() - wall_start, 0.0) if go.is_set() else 0.0)))
    finally:
        client.close()


@dataclass(frozen=True)
class RampTarget:
    """start_m + speed_m_s t (m), at rest before t = 0."""

    start_m: float
    speed_m_s: float

    def __call__(self, time_s: float) -> float:
        return self.start_m + self.speed_m_s * max(time_s, 0.0)


class ProfileTarget:
    """The insertion a packaged scenario's profile sets at t (m); the scenario is loaded where it is
    first called (so that it pickles as its name and overrides)."""

    def __init__(self, name: str, overrides: dict):
        self.name, self.overrides = name, overrides
        self._drive = None

    def __getstate__(self) -> dict:
        return {"name": self.name, "overrides": self.overrides, "_drive": None}

    def __call__(self, time_s: float) -> float:
        if self._drive is None:
            from ..core.config import load_scenario

            self._drive = load_scenario(self.name, self.overrides).drive
        return self._drive.setpoint(time_s).value


#: The streamed ramp: 10 mm/s from 0.3 m deep in the frictionless arc (the tip 0.2 m into it),
#: where pushing takes EI / (2 R^2) (MODEL.md §8).
RAMP_START_M, RAMP_SPEED_M_S = 0.3, 0.010
RAMP_SCENARIO = ("name: streamed_ramp\nextends: insertion_arc_mu0.yaml\n"
                 f"initial: {{shape: centre_line, insertion_m: {RAMP_START_M}}}\n"
                 "drive: {profile: [{hold: {duration_s: 1.0}}]}\n")  # the controller drives, not the profile


@dataclass(frozen=True)
class RampResult:
    """The axial drive force (joint_states effort) over the measured part of a streamed ramp, N."""

    time_mode: str
    command_rate_hz: float
    mean_force_n: float
    ripple_n: float  # standard deviation

    def line(self) -> str:
        return (f"streamed_ramp time_mode={self.time_mode} commands_hz={self.command_rate_hz:g} "
                f"mean_force_n={self.mean_force_n:.4e} ripple_n={self.ripple_n:.3e}")


def streamed_ramp(time_mode: str, command_rate_hz: float, seconds: float = 3.0, settle_s: float = 1.0) -> RampResult:
    """The ramp streamed (stream_positions); the drive force over `seconds` after `settle_s`."""
    run = stream_positions(RAMP_SCENARIO, time_mode, command_rate_hz,
                           RampTarget(RAMP_START_M, RAMP_SPEED_M_S), settle_s + seconds)
    effort = np.array([m.effort[0] for m in run.joints
                       if settle_s <= time_of(m.header.stamp) - run.start_s <= settle_s + seconds])
    return RampResult(time_mode, command_rate_hz, float(np.mean(effort)), float(np.std(effort)))


#: The paper's fine manipulation in the Bezier tube with mu 0.5, settled fully inserted: a hold,
#: then the 10 mm, 1 Hz sine for 3 cycles. Peaks are compared over the sine alone: the settling
#: of the first steps pushes harder than the sine.
SINE_START_S = 0.5
SINE_OVERRIDES = {
    "initial": {"shape": "centre_line", "insertion_m": 1.0},
    "drive": {"profile": [{"hold": {"duration_s": SINE_START_S}},
                          {"sine": {"amplitude_m": 0.01, "frequency_hz": 1.0, "cycles": 3}}]},
    "output": {"every_n_steps": 1},
}


@dataclass(frozen=True)
class SineResult:
    """Backlash (m) and peak drive force (N) of the streamed fine sine beside the offline run's,
    and how many of the plant's joint_states and tip poses of the sine this process did not get
    (a subscriber held up longer than its queue lost them: the loop is then measured on a part)."""

    time_mode: str
    backlash_m: float
    peak_drive_force_n: float
    offline_backlash_m: float
    offline_peak_drive_force_n: float
    outputs_lost: int = 0

    def line(self) -> str:
        return (f"streamed_sine time_mode={self.time_mode} commands_hz=100 backlash_mm={self.backlash_m * 1e3:.3f} "
                f"(offline {self.offline_backlash_m * 1e3:.3f}) peak_drive_force_n={self.peak_drive_force_n:.4f} "
                f"(offline {self.offline_peak_drive_force_n:.4f}) outputs_lost={self.outputs_lost}")


@functools.cache
def _offline_sine() -> tuple[float, float]:
    """(backlash m, peak drive force N after SINE_START_S) of the streamed sine simulated offline:
    deterministic, so simulated once per process however many streamed runs compare with it."""
    from ..analysis.metrics import peak
    from ..analysis.run_outputs import summarise
    from ..core.config import load_scenario
    from ..core.simulation import run_scenario

    scenario = load_scenario("fine_bezier_mu05", SINE_OVERRIDES)
    series = run_scenario(scenario)
    return summarise(scenario, series)["backlash_m"], peak(series["drive_force_x_n"][series["time_s"] >= SINE_START_S])


def streamed_sine(time_mode: str) -> SineResult:
    """fine_bezier_mu05's sine streamed at 100 Hz (stream_positions) against offline simulate."""
    import yaml

    from ..analysis.metrics import hysteresis, peak
    from ..core.config import load_scenario

    scenario = load_scenario("fine_bezier_mu05", SINE_OVERRIDES)
    offline_backlash_m, offline_peak_n = _offline_sine()
    scenario_yaml = yaml.safe_dump({"extends": "fine_bezier_mu05.yaml", "name": "streamed_sine", **SINE_OVERRIDES})
    publish_rate_hz = 1000.0
    run = stream_positions(scenario_yaml, time_mode, 100.0, ProfileTarget("fine_bezier_mu05", SINE_OVERRIDES),
                           scenario.duration_s, publish_rate_hz=publish_rate_hz)
    time_s = np.array([time_of(m.header.stamp) - run.start_s for m in run.joints])
    x_in = np.array([m.position[0] for m in run.joints])
    tip_time_s = np.array([time_of(m.header.stamp) - run.start_s for m in run.tips])
    tip_xy = np.array([[m.pose.position.x, m.pose.position.y] for m in run.tips])
    along = scenario.tube.arc_lengths(np.column_stack([np.interp(time_s, tip_time_s, tip_xy[:, 0]),
                                                       np.interp(time_s, tip_time_s, tip_xy[:, 1])]))
    window = (time_s >= SINE_START_S) & (time_s <= scenario.duration_s + 1e-9)
    loop = hysteresis(time_s[window], x_in[window], along[window], 1.0)
    effort = np.array([m.effort[0] for m in run.joints])[window]
    lost = sum(int(np.sum(np.round(np.diff(t[(t >= 0.0) & (t <= scenario.duration_s + 1e-9)]) * publish_rate_hz) - 1))
               for t in (time_s, tip_time_s))  # the periods missing between the outputs received
    return SineResult(time_mode, loop.backlash_m, peak(effort), offline_backlash_m, offline_peak_n, lost)


def bench_lockstep(seconds: float) -> float:
    """Simulated over wall time in lockstep mode on the paper's arc case (publishing at 100 Hz)
    with a Python controller in this process answering every joint_states with the paper's
    insertion as a position command."""
    domain = fresh_domain_id()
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
        refuse_a_fault(last, "lockstep")
    finally:
        client.close()
        plant.stop()
    simulated = float(diagnostic_values(last)["simulated_time_s"]) - float(diagnostic_values(first)["simulated_time_s"])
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


#: The topics the view part's Foxglove client subscribes to.
VIEWED = tuple(port(name).full_topic("") for name in ("joint_states", "tip_pose", "tip_wrench", "proximal_wrench",
                                                       "tube_wrench", "contact_markers", "tube_markers"))
#: Realtime runs of the view part without and with the view (alternating).
VIEW_PAIRS = 3


class ViewBeside:
    """`view` beside a plant with a Foxglove client in this process subscribed to VIEWED (reading
    in a thread); after each use, the view's CPU share over it (% of one core)."""

    def __init__(self) -> None:
        self.cpu_percent: list[float] = []

    @contextmanager
    def __call__(self, domain: int) -> Iterator[None]:
        from .foxglove_client import FoxgloveClient, ViewProcess

        view = ViewProcess(domain)
        stop = threading.Event()
        reader = None
        try:
            with ExitStack() as connections:
                client = FoxgloveClient(connections, view.url, keep=False)
                client.wait(lambda: set(VIEWED) <= set(client.channels), "the plant's channels")
                client.subscribe(*VIEWED)
                client.wait(lambda: all(client.count(topic) for topic in VIEWED), "a message on every viewed topic")
                reader = threading.Thread(target=client.read_until, args=(stop,), daemon=True)
                cpu_s, started = view.cpu_s(), time.monotonic()
                reader.start()
                yield
                self.cpu_percent.append(100.0 * (view.cpu_s() - cpu_s) / (time.monotonic() - started))
                if view.process.poll() is not None:
                    raise BenchError(f"view ended with exit code {view.process.returncode} during the run")
                stop.set()
                reader.join()
        finally:
            stop.set()
            if reader is not None and reader.is_alive():
                reader.join()
            view.stop()


def bench_view(seconds: float) -> tuple[list[RealtimeResult], list[RealtimeResult], list[float], float]:
    """(the runs without the view, those with it, the view's CPU shares in those, its CPU share at
    publish_rate 100 Hz): VIEW_PAIRS realtime runs of `seconds` each way, alternating."""
    beside = ViewBeside()
    without, viewed = [], []
    for _ in range(VIEW_PAIRS):
        without.append(bench_realtime(seconds))
        viewed.append(bench_realtime(seconds, beside=beside))
    bench_realtime(seconds, {"publish_rate": 100.0}, beside=beside)
    return without, viewed, beside.cpu_percent[:-1], beside.cpu_percent[-1]


#: The loop's realtime_priority in the *_fifo parts.
FIFO_PRIORITY = 50


#: The realtime_priority of the *_normal parts: the normal policy (the default is SCHED_FIFO).
NORMAL_POLICY = 0


def _realtime(seconds: float, priority: Optional[int] = None) -> None:
    """The plant at its defaults (priority None: SCHED_FIFO), or at realtime_priority `priority`."""
    chosen = {} if priority is None else {"realtime_priority": priority}
    print(bench_realtime(seconds, chosen).line("realtime" if priority is None else "realtime_normal"), flush=True)


def _realtime_recording(seconds: float, priority: Optional[int] = None) -> None:
    chosen = {} if priority is None else {"realtime_priority": priority}
    with tempfile.TemporaryDirectory() as folder:
        recorded = bench_realtime(seconds, {"record_path": str(Path(folder) / "bench.mcap"), **chosen})
    print(recorded.line("realtime_recording" if priority is None else "realtime_recording_normal"), flush=True)


def _pacing_baseline(seconds: float, priority: int = DEFAULT_REALTIME_PRIORITY) -> None:
    name = "pacing_baseline_normal" if priority == NORMAL_POLICY else "pacing_baseline"
    print(bench_pacing_baseline(seconds, priority).line(name, f"pacing_hz=1000 work_us={WORK_US:g}"), flush=True)


def _latency(seconds: float) -> None:
    median_ms, p99_ms = bench_latency()
    print(f"latency position_cmd->joint_states median_ms={median_ms:.2f} p99_ms={p99_ms:.2f} n=200", flush=True)


def _streamed(seconds: float) -> None:
    for time_mode in ("realtime", "lockstep"):
        for rate_hz in (100.0, 1000.0):
            print(streamed_ramp(time_mode, rate_hz).line(), flush=True)
        print(streamed_sine(time_mode).line(), flush=True)


def _fast(seconds: float) -> None:
    """Fast mode, the bare publisher's limit, and that limit with the physics on the publisher's
    thread (10 steps a publish period: what a plant stepping and publishing in one thread could reach)."""
    fast, limit = bench_fast(), bench_fast_limit()
    with_physics = bench_fast_limit(physics_steps=10)
    print(f"fast publish_hz=100 rtf={fast:.1f} limit_rtf={limit:.1f} ({100.0 * fast / limit:.0f} % of the limit) "
          f"limit_with_physics_rtf={with_physics:.1f} ({100.0 * with_physics / limit:.0f} %)", flush=True)


def _lockstep(seconds: float) -> None:
    print(f"lockstep publish_hz=100 controller=python rtf={bench_lockstep(min(seconds, 20.0)):.1f}", flush=True)


def _report(seconds: float) -> None:
    messages, wall = bench_report()
    print(f"report simulated_s=100 rate_hz=1000 messages={messages} wall_s={wall:.1f}", flush=True)


def _share(result: RealtimeResult) -> float:
    return 100.0 * result.deadline_misses / max(result.steps, 1)


def _view(seconds: float) -> None:
    without, viewed, cpu_percent, cpu_percent_100_hz = bench_view(seconds)
    for plain, watched in zip(without, viewed):
        print(plain.line("view_without"), flush=True)
        print(watched.line("view_with"), flush=True)
    difference = statistics.median(_share(w) - _share(p) for p, w in zip(without, viewed))
    print(f"view pairs={len(viewed)} miss_difference_median_pp={difference:+.3f} "
          f"view_cpu_percent_publish_hz_1000={statistics.median(cpu_percent):.1f} "
          f"view_cpu_percent_publish_hz_100={cpu_percent_100_hz:.1f}", flush=True)


#: The parts of `bench --ros`, in the order they run; each prints its lines (seconds: the
#: realtime runs' wall time).
PARTS: dict[str, Callable[[float], None]] = {
    "realtime": _realtime, "realtime_recording": _realtime_recording, "pacing_baseline": _pacing_baseline,
    "realtime_normal": lambda seconds: _realtime(seconds, NORMAL_POLICY),
    "realtime_recording_normal": lambda seconds: _realtime_recording(seconds, NORMAL_POLICY),
    "pacing_baseline_normal": lambda seconds: _pacing_baseline(seconds, NORMAL_POLICY),
    "latency": _latency, "streamed": _streamed, "fast": _fast, "lockstep": _lockstep, "report": _report,
    "view": _view,
}


def run(seconds: float, only: Optional[Sequence[str]] = None) -> int:
    """Run the parts named in `only` (default: all). BenchError naming an unknown part."""
    unknown = [name for name in only or () if name not in PARTS]
    if unknown:
        raise BenchError(f"bench --only: no part {', '.join(unknown)}; the parts are {', '.join(PARTS)}")
    for name, part in PARTS.items():
        if only is None or name in only:
            part(seconds)
    return 0
