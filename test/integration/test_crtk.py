"""CRTK (Collaborative Robotics Toolkit) teleoperation I/O: clients shaped like crtk_python_client's
`crtk.utils` (its topic names, its message filling: positions alone, no joint names; its QoS:
reliable, keep last 10, volatile, state_command latched) drive the plant by CRTK names alone."""

import math

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped, WrenchStamped
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from flex_instrument_sim.bag.reader import open_recording
from flex_instrument_sim.analysis.report import report
from flex_instrument_sim.bag.resim import resimulate
from flex_instrument_sim.interface.table import port
from flex_instrument_sim.ros.messages import time_of
from flex_instrument_sim.testing import plant_session, wait_until

crtk_msgs = pytest.importorskip("crtk_msgs.msg", reason="crtk_msgs is not built (scripts/setup-env.sh builds it)")

#: crtk_python_client's ral_ros2 publisher and subscriber QoS (queue_size 10), and its latched one.
CRTK_QOS = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST)
CRTK_LATCHED = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST, durability=DurabilityPolicy.TRANSIENT_LOCAL)
LOCKSTEP = {"time_mode": "lockstep", "lockstep_timeout": 30.0}
#: The drive's response time (drive.response_time_s' default), s.
RESPONSE_TIME_S = 0.03


class CrtkClient:
    """What crtk.utils' add_servo_jp, add_move_jp and add_operating_state create, filled as it
    fills them (JointState with positions only; StringStamped stamped by the node's clock)."""

    def __init__(self, node):
        self.node = node
        self._servo_jp = node.create_publisher(JointState, "servo_jp", CRTK_QOS)
        self._move_jp = node.create_publisher(JointState, "move_jp", CRTK_QOS)
        self._state_command = node.create_publisher(crtk_msgs.StringStamped, "state_command", CRTK_LATCHED)

    def wait_matched(self, timeout_s: float = 10.0) -> None:
        for publisher in (self._servo_jp, self._move_jp, self._state_command):
            wait_until(publisher.get_subscription_count, timeout_s, f"the plant on {publisher.topic_name}")

    def _joint_state(self, positions) -> JointState:
        message = JointState()
        message.position = [float(p) for p in positions]
        message.velocity = []
        message.header.stamp = self.node.get_clock().now().to_msg()
        return message

    def servo_jp(self, positions) -> None:
        self._servo_jp.publish(self._joint_state(positions))

    def move_jp(self, positions) -> None:
        self._move_jp.publish(self._joint_state(positions))

    def state_command(self, word: str) -> None:
        message = crtk_msgs.StringStamped(string=word)
        message.header.stamp = self.node.get_clock().now().to_msg()
        self._state_command.publish(message)


def _crtk(session) -> CrtkClient:
    """A client matched on both sides (a best-effort subscription drops what arrives before it has
    matched, although the publisher already counts it)."""
    crtk = CrtkClient(session.client.node)
    crtk.wait_matched()
    for subscription, command in session.node.command_subscriptions:
        if command.topic in ("servo_jp", "move_jp", "state_command"):
            wait_until(lambda s=subscription: s.get_publisher_count() > 0, 10.0, f"the plant on {command.topic}")
    return crtk


def _diagnostic_values(message: DiagnosticArray) -> dict[str, str]:
    return {kv.key: kv.value for kv in message.status[0].values}


def test_a_200_hz_servo_jp_sine_is_followed_within_0_2_mm_and_resim_gives_the_crtk_outputs_again(tmp_path):
    """Lockstep at 200 Hz: every measured_js is answered by the next servo_jp of a 5 mm, 0.5 Hz
    sine (positions alone, as crtk_servo_jp_example sends them). After the drive's response time
    the insertion is within 0.2 mm of the sine (85 um at most, here); the recording has the CRTK
    topics, resim reproduces measured_js and setpoint_js bit for bit, and report writes their CSVs."""
    recorded, again = tmp_path / "servo.mcap", tmp_path / "again.mcap"
    amplitude_m, frequency_hz, rate_hz = 0.005, 0.5, 200.0

    def sine(time_s: float) -> float:
        return amplitude_m * math.sin(2.0 * math.pi * frequency_hz * time_s)

    with plant_session({**LOCKSTEP, "publish_rate": rate_hz, "record_path": str(recorded)}) as session:
        crtk = _crtk(session)
        measured = session.client.subscribe("measured_js", JointState)
        session.client.subscribe("setpoint_js", JointState, qos=CRTK_QOS)  # crtk.utils' add_setpoint_js
        session.client.node.create_subscription(
            JointState, "measured_js", lambda m: crtk.servo_jp([sine(time_of(m.header.stamp) + 1.0 / rate_hz)]), CRTK_QOS)
        session.wait_for_listeners("measured_js", 2)
        crtk.servo_jp([sine(1.0 / rate_hz)])  # answers the initial outputs
        measured.wait_for(lambda m: time_of(m.header.stamp) >= 2.0, timeout_s=120.0)
        assert session.node.loop.lockstep_timeouts == 0
        assert session.node.loop.refused_commands == 0
    samples = [(time_of(m.header.stamp), m.position[0]) for m in measured.messages if time_of(m.header.stamp) <= 2.0]
    assert len(samples) >= 380
    errors = [abs(x - sine(t)) for t, x in samples if t >= RESPONSE_TIME_S]
    assert max(errors) < 2e-4, max(errors)
    assert max(x for _, x in samples) > 0.9 * amplitude_m  # it moved the whole sine
    source = open_recording(recorded)
    for topic in ("/servo_jp", "/measured_js", "/setpoint_js", "/measured_cp", "/operating_state", "/state_command"):
        assert topic in source.topics, topic
    assert source.counts["/servo_jp"] >= 380
    resimulate(source, again)
    resimulated = open_recording(again)
    for topic in ("/measured_js", "/setpoint_js", "/measured_cp"):
        times, payloads = source.payloads(topic)
        resim_times, resim_payloads = resimulated.payloads(topic)
        assert list(resim_times) == list(times) and resim_payloads == payloads, topic
    written = report(source, tmp_path / "report")
    assert written.problem is None
    for name in ("measured_js", "setpoint_js", "servo_jp", "operating_state"):  # state_command has no numbers
        assert (tmp_path / "report" / f"{name}.csv").is_file(), written.lines
    header = (tmp_path / "report" / "setpoint_js.csv").read_text().splitlines()[0]
    assert header == "time_s,position_m,velocity_m_s,effort_n"


def test_move_jp_is_busy_until_it_arrives_without_overshoot_and_operating_state_stamps_increase():
    goal_m = 0.010
    with plant_session({"time_mode": "realtime", "publish_rate": 200.0}) as session:
        crtk = _crtk(session)
        states = session.client.subscribe("operating_state", crtk_msgs.OperatingState, qos=CRTK_QOS)
        measured = session.client.subscribe("measured_js", JointState)
        states.wait_for(lambda m: m.state == "ENABLED" and m.is_homed and not m.is_busy, timeout_s=10.0)
        crtk.move_jp([goal_m])
        busy = states.wait_for(lambda m: m.is_busy, timeout_s=10.0)
        done = states.wait_for(lambda m: not m.is_busy, after=states.messages.index(busy), timeout_s=10.0)
        arrived_s = time_of(done.header.stamp)
        measured.wait_for(lambda m: time_of(m.header.stamp) > arrived_s + 0.2, timeout_s=10.0)
        stamps = [time_of(m.header.stamp) for m in states.messages]
    positions = [m.position[0] for m in measured.messages]
    assert max(positions) <= goal_m + 1e-9  # no overshoot
    at_arrival = [m.position[0] for m in measured.messages if time_of(m.header.stamp) >= arrived_s]
    assert all(abs(x - goal_m) < 1e-9 for x in at_arrival)
    # 10 mm at max_accel 1 m/s^2, max_jerk 100 m/s^3: about 0.22 s (at least the 30 ms response time)
    assert 0.1 < arrived_s - time_of(busy.header.stamp) < 0.5
    assert all(b > a for a, b in zip(stamps, stamps[1:]))


def test_measured_cf_is_tip_wrench(tmp_path):
    """A constant tip force of (0, -0.05) N: what the tip exerts is (0, 0.05, 0) N on both topics."""
    config = tmp_path / "tip_force.yaml"
    config.write_text("extends: insertion_arc_mu0.yaml\nname: tip_force\ntip_load:\n  force: {force_n: [0.0, -0.05]}\n")
    with plant_session({"time_mode": "fast", "config": str(config)}) as session:
        crtk_side = session.client.subscribe("measured_cf", WrenchStamped, qos=CRTK_QOS)
        own = session.client.subscribe("tip/wrench", WrenchStamped)
        last = crtk_side.wait_for(lambda m: time_of(m.header.stamp) > 0.2, timeout_s=30.0)
        twin = own.wait_for(lambda m: m.header.stamp == last.header.stamp, timeout_s=10.0)
    assert last.wrench == twin.wrench
    assert abs(last.wrench.force.y - 0.05) < 1e-12 and last.wrench.force.x == 0.0
    assert last.header.frame_id == "tube"


def test_disable_holds_and_refuses_motion_counted_apart_and_enable_restores_it():
    """Fast mode: realtime's deadline warnings on a loaded machine would hide whether refusals raise the level."""
    with plant_session({"time_mode": "fast", "publish_rate": 100.0}) as session:
        crtk = _crtk(session)
        states = session.client.subscribe("operating_state", crtk_msgs.OperatingState, qos=CRTK_QOS)
        measured = session.client.subscribe("measured_js", JointState)
        diagnostics = session.client.subscribe("diagnostics", DiagnosticArray)
        crtk.servo_jp([0.003])
        measured.wait_for(lambda m: abs(m.position[0] - 0.003) < 1e-9, timeout_s=10.0)
        crtk.state_command("disable")
        disabled = states.wait_for(lambda m: m.state == "DISABLED", timeout_s=10.0)
        session.command("servo_jp", JointState(position=[0.005]))
        session.command("insertion/position_cmd", Float64(data=0.005))
        report = diagnostics.wait_for(lambda m: int(_diagnostic_values(m)["disabled_refusals"]) >= 2, timeout_s=10.0)
        assert report.status[0].level == DiagnosticStatus.OK
        assert _diagnostic_values(report)["refused_commands"] == "0"
        held_s = time_of(report.header.stamp)
        held = [m.position[0] for m in measured.messages
                if time_of(disabled.header.stamp) <= time_of(m.header.stamp) <= held_s]
        assert len(held) > 10 and all(abs(x - 0.003) < 1e-9 for x in held)
        crtk.state_command("enable")
        states.wait_for(lambda m: m.state == "ENABLED", after=states.messages.index(disabled), timeout_s=10.0)
        crtk.servo_jp([0.005])
        moved = measured.wait_for(lambda m: abs(m.position[0] - 0.005) < 1e-9, timeout_s=10.0)
        assert time_of(moved.header.stamp) > held_s
        stamps = [time_of(m.header.stamp) for m in states.messages]
    assert all(b > a for a, b in zip(stamps, stamps[1:]))


def test_a_servo_jp_with_the_wrong_count_is_refused_and_counted_and_crtk_interface_false_leaves_it_out():
    with plant_session({"time_mode": "fast"}) as session:
        diagnostics = session.client.subscribe("diagnostics", DiagnosticArray)
        session.command("servo_jp", JointState(position=[0.001, 0.002]))
        session.command("servo_jp", JointState(name=["elbow"], position=[0.001]))
        report = diagnostics.wait_for(lambda m: _diagnostic_values(m)["refused_commands"] == "2", timeout_s=10.0)
        assert report.status[0].level == DiagnosticStatus.WARN
    with plant_session({"time_mode": "fast", "crtk_interface": False}) as session:
        topics = {p.topic for p in session.node.ports}
    assert "joint_states" in topics and not topics & {"measured_js", "servo_jp", "operating_state", "state_command"}


class VirtualMaster:
    """The leader: a CRTK device whose measured_cp is a virtual master moving in simulated time (x =
    10 mm sin(2 pi 0.5 Hz t)), published for each /clock tick of the plant."""

    def __init__(self, node, amplitude_m: float = 0.010, frequency_hz: float = 0.5):
        self.amplitude_m, self.frequency_hz = amplitude_m, frequency_hz
        self.pose = node.create_publisher(PoseStamped, "leader/measured_cp", CRTK_QOS)
        node.create_subscription(Clock, "/clock", self._on_clock, CRTK_QOS)

    def x_m(self, time_s: float) -> float:
        return self.amplitude_m * math.sin(2.0 * math.pi * self.frequency_hz * time_s)

    def _on_clock(self, message: Clock) -> None:
        pose = PoseStamped()
        pose.header.stamp = message.clock
        pose.pose.position.x = self.x_m(time_of(message.clock))
        pose.pose.orientation.w = 1.0
        self.pose.publish(pose)


class Follower:
    """Teleoperation: the leader's measured_cp x, as it arrives, to the plant's servo_jp."""

    def __init__(self, node):
        self.servo_jp = node.create_publisher(JointState, "servo_jp", CRTK_QOS)
        node.create_subscription(PoseStamped, "leader/measured_cp", self._on_leader, CRTK_QOS)

    def _on_leader(self, message: PoseStamped) -> None:
        self.servo_jp.publish(JointState(position=[message.pose.position.x]))


def test_a_leader_follower_teleoperation_in_lockstep_tracks_the_leaders_x_within_1_mm():
    with plant_session({**LOCKSTEP, "publish_rate": 100.0}) as session:
        node = session.client.node
        measured = session.client.subscribe("measured_js", JointState)
        master = VirtualMaster(node)
        follower = Follower(node)
        wait_until(lambda: follower.servo_jp.get_subscription_count() > 0
                   and session.node.output_publishers["clock"].get_subscription_count() > 0
                   and master.pose.get_subscription_count() > 0, 10.0, "the teleoperation loop's endpoints")
        follower.servo_jp.publish(JointState(position=[0.0]))  # answers the initial outputs
        measured.wait_for(lambda m: time_of(m.header.stamp) >= 3.0, timeout_s=120.0)
        assert session.node.loop.lockstep_timeouts == 0
    after_first_second = [(time_of(m.header.stamp), m.position[0]) for m in measured.messages
                          if 1.0 <= time_of(m.header.stamp) <= 3.0]
    assert len(after_first_second) >= 199
    assert max(abs(x - master.x_m(t)) for t, x in after_first_second) < 1e-3
    assert max(x for _, x in after_first_second) > 0.009  # the follower went the leader's whole way


def test_operating_state_stamps_increase_while_simulated_time_stands_still():
    """Lockstep without a motion command: simulated time stays at 0 (a state_command answers no
    outputs), and each answer is stamped a nanosecond after the last."""
    with plant_session(LOCKSTEP) as session:
        crtk = _crtk(session)
        states = session.client.subscribe("operating_state", crtk_msgs.OperatingState, qos=CRTK_QOS)
        for word, state in (("pause", "PAUSED"), ("resume", "ENABLED"), ("home", "ENABLED")):
            seen = len(states)
            crtk.state_command(word)
            states.wait_for(lambda m, state=state: m.state == state, after=seen, timeout_s=10.0)
        assert session.node.plant.time_s == 0.0
    stamps = [m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec for m in states.messages]
    assert len(stamps) >= 3 and all(b > a for a, b in zip(stamps, stamps[1:])) and stamps[-1] < 1000
    assert all(m.is_homed and not m.is_busy for m in states.messages)


def test_servo_jp_through_a_delayed_command_link_acts_after_the_delay_and_measured_js_is_the_measured_joint_states(
        tmp_path):
    """Lockstep at the physics rate (1 kHz) with a 50 ms command link and a noisy position sensor:
    a servo_jp step sent at t = 0.1 s moves the drive's setpoint from the step starting at 0.15 s
    (setpoint_js unchanged through the state at 0.150 s, moved at 0.151 s); measured_js has the
    same stamps and values as joint_states, which are the truth plus the sensor's noise (std 2 um)."""
    config = tmp_path / "impaired.yaml"
    config.write_text("extends: insertion_arc_mu05.yaml\nsensors: {seed: 3, joint_position: {noise_std: 2.0e-6}}\n"
                      "link: {commands: {delay_s: 0.05}}\n")
    record = tmp_path / "run.mcap"
    with plant_session({**LOCKSTEP, "config": str(config), "publish_rate": 1000.0,
                        "record_path": str(record)}) as session:
        start_m = session.node.plant.output().insertion_m  # lockstep: at rest until the first command

        def target_m(time_s: float) -> float:
            return start_m + (0.005 if time_s >= 0.1 - 1e-9 else 0.0)

        crtk = _crtk(session)
        clock = session.client.subscribe("/clock", Clock)
        session.client.node.create_subscription(Clock, "/clock", lambda m: crtk.servo_jp([target_m(time_of(m.clock))]),
                                                CRTK_QOS)
        session.wait_for_listeners("clock", 2)
        crtk.servo_jp([start_m])  # answers the initial outputs
        clock.wait_for(lambda m: time_of(m.clock) >= 0.25, timeout_s=120.0)
        assert session.node.loop.lockstep_timeouts == 0 and session.node.loop.refused_commands == 0
    recording = open_recording(record)

    def decoded(topic: str, name: str):
        decoded_ = port(name).layout(0).decode(recording.payloads(topic)[1])
        return np.round(decoded_.stamp_s * 1000).astype(int), decoded_.values

    stamps_ms, setpoint = decoded("/setpoint_js", "setpoint_js")
    position = dict(zip(stamps_ms, setpoint[:, 0]))
    assert all(position[ms] == start_m for ms in range(100, 151))
    assert position[151] > start_m + 1e-12
    measured_ms, measured = decoded("/measured_js", "measured_js")
    own_ms, own = decoded("/joint_states", "joint_states")
    assert len(measured_ms) >= 240 and np.array_equal(measured_ms, own_ms) and np.array_equal(measured, own)
    truth_ms, truth = decoded("/ground_truth/joint_states", "joint_states")
    true_position = dict(zip(truth_ms, truth[:, 0]))
    noise = measured[:, 0] - np.array([true_position[ms] for ms in measured_ms])
    assert 1.5e-6 < noise.std() < 2.5e-6 and abs(noise.mean()) < 5e-7
    assert np.array_equal(measured[:, 1:], np.array([truth[list(truth_ms).index(ms), 1:] for ms in measured_ms]))
