"""Sensors and link in a running plant (lockstep, so that every run is exact in simulated time):
a delayed command acts from the first step at or after its delay, each output's age is its
latency plus the link's delay, the same seed twice gives the same messages, resim gives them
again bit for bit, and the truth is recorded beside the measurement."""

from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from flex_instrument_sim.bag.reader import open_recording
from flex_instrument_sim.analysis.report import report
from flex_instrument_sim.analysis.streams import load
from flex_instrument_sim.bag.resim import resimulate
from flex_instrument_sim.interface.table import NODE_NAME, port
from flex_instrument_sim.ros.messages import stamp, time_of
from flex_instrument_sim.testing import plant_session, wait_until

BASE = "insertion_arc_mu05.yaml"
MEASURED = ("/joint_states", "/tip/pose", "/proximal/wrench", "/tip/wrench", "/tube/wrench", "/contact/forces")


def _config(tmp_path: Path, text: str) -> str:
    path = tmp_path / "impaired.yaml"
    path.write_text(f"extends: {BASE}\n{text}")
    return str(path)


class ClockedCommands:
    """A controller clocked on /clock (not on joint_states, which may be late or lost): at each
    clock tick t it sends velocity(t) (m/s). Its first command, once the plant's /clock reaches
    this controller and the test's own subscription, answers the outputs published before."""

    def __init__(self, session, velocity):
        client = session.client
        self.velocity = velocity
        self.command = client.publisher("insertion/velocity_cmd", Float64)
        client.node.create_subscription(Clock, "/clock", self._on_clock, 10)
        session.wait_for_listeners("clock", 2)
        session.command("insertion/velocity_cmd", Float64(data=velocity(0.0)))

    def _on_clock(self, message: Clock) -> None:
        self.command.publish(Float64(data=self.velocity(time_of(message.clock))))


def _run(config: str, record: Path, publish_rate_hz: float, until_s: float, velocity) -> dict:
    """A lockstep run to until_s with a clocked controller, recorded; returns the plant's diagnostics."""
    with plant_session({"time_mode": "lockstep", "config": config, "publish_rate": publish_rate_hz,
                        "lockstep_timeout": 30.0, "record_path": str(record)}) as session:
        client = session.client
        clock = client.subscribe("/clock", Clock)
        ClockedCommands(session, velocity)
        clock.wait_for(lambda m: time_of(m.clock) >= until_s, timeout_s=120.0)
        loop = session.node.loop
        assert loop.lockstep_timeouts == 0
        assert loop._level() == (DiagnosticStatus.OK, "running")  # the impairments were asked for
        return loop.diagnostics_values()


_NAMES = {"/joint_states": "joint_states", "/tip/pose": "tip_pose", "/proximal/wrench": "proximal_wrench",
          "/tip/wrench": "tip_wrench", "/tube/wrench": "tube_wrench"}


def _decoded(recording, topic: str):
    """(log times s, stamps s, values) of a fixed-shape output (ground_truth/... too) in a recording."""
    name = topic.removeprefix("/ground_truth")
    times, payloads = recording.payloads(topic)
    decoded = port(_NAMES[name]).layout(0).decode(payloads)
    return times, decoded.stamp_s, decoded.values


def test_a_delayed_command_acts_at_its_delay_and_each_output_is_latency_plus_delay_old(tmp_path):
    """publish_rate = physics rate (1 kHz): a velocity command sent at t = 0.1 s acts from the step
    starting at 0.1 + 0.05 s; joint_states (latency 2 ms) reaches the controller 2 + 10 ms after its
    state, tip/pose (30 ms) 40 ms after, tube/wrench (no sensor) 10 ms after, within one step."""
    config = _config(tmp_path, "sensors: {joint_position: {latency_s: 0.002}, tip_position: {latency_s: 0.03}}\n"
                               "link: {commands: {delay_s: 0.05}, outputs: {delay_s: 0.01}}\n")
    record = tmp_path / "run.mcap"
    values = _run(config, record, 1000.0, 0.2, lambda t: 0.01 if t >= 0.1 - 1e-9 else 0.0)
    assert values["link_command_delay_s"] == "0.05" and values["link_output_delay_s"] == "0.01"
    recording = open_recording(record)
    # the truth: the drive is at rest up to the state at 0.150 s and moves in the step after
    _, stamps, truth = _decoded(recording, "/ground_truth/joint_states")
    speed = dict(zip(np.round(stamps * 1000).astype(int), truth[:, 1]))
    assert all(abs(speed[ms]) < 1e-12 for ms in range(100, 151))
    assert speed[151] > 1e-7
    for topic, age_s in (("/joint_states", 0.012), ("/tip/pose", 0.04), ("/tube/wrench", 0.01)):
        times, stamps, _ = _decoded(recording, topic)
        assert len(times) > 100, topic
        assert np.all(np.abs(times - stamps - age_s) <= 1e-3 + 1e-9), topic
    # the recorded commands are as they arrived: the first moving one at 0.1 s
    times, payloads = recording.payloads("/insertion/velocity_cmd")
    moving = [t for t, data in zip(times, payloads) if port("velocity_cmd").layout(0).values_of(data)[0] > 0.0]
    assert abs(moving[0] - 0.1) < 1e-9


IMPAIRED = """sensors:
  seed: 7
  joint_position: {noise_std: 2.0e-6, quantization: 1.0e-6, range: [-0.1, 1.2]}
  joint_velocity: {noise_std: 1.0e-4}
  joint_effort: {noise_std: 1.0e-4, bias: 2.0e-4, drift_std: 1.0e-5, latency_s: 0.02}
  tip_position: {noise_std: 5.0e-5, latency_s: 0.03}
  tip_orientation: {noise_std: 0.002}
  wrench: {force_noise_std: 1.0e-4, torque_noise_std: 1.0e-6}
link:
  commands: {delay_s: 0.05, jitter_s: 0.005, loss: 0.1}
  outputs: {delay_s: 0.02, jitter_s: 0.003, loss: 0.1, burst_loss: {enter: 0.05, exit: 0.5}}
"""


def _velocity(t: float) -> float:
    return 0.02 if t < 0.3 else -0.01


def test_the_same_seed_twice_is_identical_and_resim_gives_every_message_bit_for_bit(tmp_path):
    config = _config(tmp_path, IMPAIRED)
    first, second = tmp_path / "first.mcap", tmp_path / "second.mcap"
    diagnostics = _run(config, first, 100.0, 0.6, _velocity)
    _run(config, second, 100.0, 0.6, _velocity)
    assert int(diagnostics["commands_lost"]) > 0 and int(diagnostics["link_outputs_dropped"]) > 0
    assert diagnostics["sensors_on"] == ("joint_position, joint_velocity, joint_effort, tip_position, tip_orientation, "
                                         "wrench")
    runs = [open_recording(path) for path in (first, second)]
    again = tmp_path / "again.mcap"
    resimulate(runs[0], again)
    resimulated = open_recording(again)
    seeded = tmp_path / "seed8.mcap"
    resimulate(runs[0], seeded, overrides={"sensors": {"seed": 8}})
    other_seed = open_recording(seeded)
    end_s = 0.55  # before the runs' ends, which differ by the last few periods
    for topic in MEASURED + ("/ground_truth/joint_states", "/ground_truth/tip/pose", "/insertion/velocity_cmd"):
        recorded = [(t, data) for t, data in zip(*runs[0].payloads(topic)) if t <= end_s]
        assert len(recorded) > 10, topic
        assert [(t, data) for t, data in zip(*runs[1].payloads(topic)) if t <= end_s] == recorded, topic
        assert [(t, data) for t, data in zip(*resimulated.payloads(topic)) if t <= end_s] == recorded, topic
    # measured is not the truth: fewer (lost, still in flight), noisy, the bias in the effort
    _, stamps, measured = _decoded(runs[0], "/joint_states")
    _, true_stamps, truth = _decoded(runs[0], "/ground_truth/joint_states")
    assert len(stamps) < 0.9 * len(true_stamps)
    by_stamp = dict(zip(np.round(true_stamps, 6), truth))
    error = np.array([m - by_stamp[s] for s, m in zip(np.round(stamps, 6), measured)])
    steps = measured[:, 0] / 1e-6  # joint_position quantized to 1 um
    assert np.all(np.abs(steps - np.round(steps)) < 1e-6)
    assert 0.0 < np.abs(error[:, 0]).max() < 1e-5 and 0.0 < np.abs(error[:, 1]).max() < 1e-3
    assert np.mean(error[:, 2]) == pytest.approx(2e-4, abs=1e-4)
    # joint_effort is the one sensor of the drive force: joint_states' effort is proximal/wrench's fx
    _, wrench_stamps, wrench = _decoded(runs[0], "/proximal/wrench")
    effort = dict(zip(np.round(stamps, 6), measured[:, 2]))
    shared = [(effort[s], fx) for s, fx in zip(np.round(wrench_stamps, 6), wrench[:, 0]) if s in effort]
    assert len(shared) > 10 and all(a == b for a, b in shared)
    # the report finds the plant at the root (not under ground_truth) and draws measured against true
    drawn = report(runs[0], tmp_path / "report")
    assert {"sensors.png", "link.png", "motion.png"} <= set(drawn.summary["figures"])
    assert load(runs[0]).plant.namespace == "" and set(load(runs[0]).plant.ground_truth) == {
        "joint_states", "tip_pose", "proximal_wrench", "tip_wrench"}
    # another seed: other noise (and other commands lost, so another motion)
    _, _, other = _decoded(other_seed, "/joint_states")
    assert not np.array_equal(other[:10, 1], measured[:10, 1])


def _uncommanded_run(config: str, record: Path, time_mode: str, until_s: float) -> None:
    """A recorded run without commands to until_s of simulated time: fast, or external with /clock
    ticks of 10 ms, each sent once the plant has reached the last."""
    with plant_session({"time_mode": time_mode, "config": config, "publish_rate": 100.0,
                        "record_path": str(record)}) as session:
        node = session.node
        if time_mode == "external":
            clock = session.client.publisher("/clock", Clock)
            for tick in range(1, round(until_s / 0.01) + 1):
                clock.publish(Clock(clock=stamp(tick * 0.01)))
                wait_until(lambda target=tick * 0.01: node.plant.time_s >= target - 1e-9, 30.0, f"the plant at {tick * 0.01:g} s")
        else:
            wait_until(lambda: node.plant.time_s >= until_s, 60.0, f"the plant at {until_s:g} s")


def test_fast_and_external_modes_give_the_same_measured_outputs_bit_for_bit(tmp_path):
    """The same seed in fast and in external mode: every measured output (lost, delayed, noisy) the
    same bytes at the same simulated time, the losses too."""
    config = _config(tmp_path, IMPAIRED)
    runs = {}
    for time_mode in ("fast", "external"):
        _uncommanded_run(config, tmp_path / f"{time_mode}.mcap", time_mode, 0.5)
        runs[time_mode] = open_recording(tmp_path / f"{time_mode}.mcap")
    end_s = 0.45  # before the runs' ends
    for topic in MEASURED:
        fast, external = ([(t, data) for t, data in zip(*runs[mode].payloads(topic)) if t <= end_s] for mode in runs)
        assert len(fast) > 10 and fast == external, topic
    _, stamps, _ = _decoded(runs["fast"], "/joint_states")
    _, true_stamps, _ = _decoded(runs["fast"], "/ground_truth/joint_states")
    assert np.count_nonzero(stamps <= end_s) < 0.95 * np.count_nonzero(true_stamps <= end_s)  # some were lost


#: The closed-loop story (doc/sensors-and-link.md): the README's example controller, gain 5 1/s,
#: answering every joint_states (100 Hz, lockstep), with this round trip (all of it on the
#: command link, so that every joint_states still arrives and is answered at once).
ROUND_TRIP_S = 0.2


@pytest.mark.parametrize("round_trip_s", [0.0, ROUND_TRIP_S])
def test_the_example_controller_settles_without_delay_and_overshoots_with_a_round_trip(tmp_path, round_trip_s):
    """At 0 the controller reaches 10 mm without overshoot (at most 10.05 mm); at a 0.2 s round trip
    (gain x delay = 1, past the 1/e of a delayed integrator's critical damping) it overshoots to
    more than 15 mm and swings back below 7 mm: it oscillates."""
    from test_example_controller import InsertionController

    config = _config(tmp_path, f"link: {{commands: {{delay_s: {round_trip_s}}}}}\n")
    with plant_session({"time_mode": "lockstep", "config": config, "lockstep_timeout": 30.0}) as session:
        client = session.client
        joints = client.subscribe("joint_states", JointState)
        InsertionController(client.node, target_m=0.010)
        first = client.publisher("insertion/velocity_cmd", Float64)
        # a best-effort command that arrives before the plant has matched its publisher is lost, and
        # a lockstep plant then waits: both publishers (this one and the controller's) matched first
        subscription = next(sub for sub, port in session.node.command_subscriptions
                            if port.topic == "insertion/velocity_cmd")
        wait_until(lambda: subscription.get_publisher_count() >= 2, 30.0, "the plant matching both publishers")
        first.publish(Float64(data=0.0))    # answers the initial outputs, published before the controller subscribed
        joints.wait_for(lambda m: time_of(m.header.stamp) >= 1.5, timeout_s=120.0)
        assert session.node.loop.lockstep_timeouts == 0
    positions = np.array([m.position[0] for m in joints.messages if time_of(m.header.stamp) <= 1.5])
    peak = int(np.argmax(positions))
    if round_trip_s == 0.0:
        assert positions[peak] < 0.01005 and abs(positions[-1] - 0.010) < 1e-4
    else:
        assert positions[peak] > 0.015 and positions[peak:].min() < 0.007


def test_a_runtime_change_of_the_link_acts_from_the_next_period_and_resim_makes_it_again(tmp_path):
    config = _config(tmp_path, "link: {outputs: {delay_s: 0.01}}\n")
    record, again = tmp_path / "run.mcap", tmp_path / "again.mcap"
    with plant_session({"time_mode": "lockstep", "config": config, "publish_rate": 100.0, "lockstep_timeout": 30.0,
                        "record_path": str(record)}) as session:
        client = session.client
        clock = client.subscribe("/clock", Clock)
        ClockedCommands(session, _velocity)
        clock.wait_for(lambda m: time_of(m.clock) >= 0.2, timeout_s=60.0)
        (result,) = client.set_parameters(NODE_NAME, {"link_output_delay": 0.03})
        assert result.successful
        changed_s = session.node.plant.time_s
        clock.wait_for(lambda m: time_of(m.clock) >= changed_s + 0.2, timeout_s=60.0)
        assert session.node.loop.lockstep_timeouts == 0
        assert session.node.diagnostics_values()["link_output_delay_s"] == "0.03"
    source = open_recording(record)
    assert source.counts["/parameter_events"] == 1
    times, stamps, _ = _decoded(source, "/joint_states")
    ages = np.round((times - stamps) * 1000.0, 6)
    assert set(ages[stamps < 0.2 - 1e-9]) == {10.0}
    assert set(ages[stamps > changed_s + 0.01]) == {30.0}
    resimulate(source, again)
    resimulated = open_recording(again)
    for topic in MEASURED:
        assert resimulated.payloads(topic)[1] == source.payloads(topic)[1], topic


def test_in_realtime_the_delays_are_paced_on_the_simulated_clock(tmp_path):
    """The plant's own clock decides when a delayed output goes out: each joint_states is published
    at the step 50 ms of simulated time after its state, however the wall clock went."""
    config = _config(tmp_path, "link: {outputs: {delay_s: 0.05}}\n")
    record = tmp_path / "realtime.mcap"
    with plant_session({"config": config, "publish_rate": 100.0, "record_path": str(record),
                        "publish_ground_truth": True}) as session:
        joints = session.client.subscribe("joint_states", JointState)
        truth = session.client.subscribe("ground_truth/joint_states", JointState)
        first_s = time_of(truth.wait_for(timeout_s=10.0).header.stamp)
        joints.wait_for(lambda m: time_of(m.header.stamp) >= max(first_s + 0.3, 0.5), timeout_s=30.0)
    times, stamps, _ = _decoded(open_recording(record), "/joint_states")
    assert len(times) >= 50
    assert np.all(np.abs(times - stamps - 0.05) <= 1e-3 + 1e-9)
    # the truth, published at once beside: without sensors the same values under the same stamps
    exact = {(m.header.stamp.sec, m.header.stamp.nanosec): list(m.position) + list(m.velocity) for m in truth.messages}
    seen = [list(m.position) + list(m.velocity) == exact[(m.header.stamp.sec, m.header.stamp.nanosec)]
            for m in joints.messages if (m.header.stamp.sec, m.header.stamp.nanosec) in exact]
    assert len(seen) >= 20 and all(seen)
