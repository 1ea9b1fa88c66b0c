"""time_mode lockstep: a publish period is simulated only once a command has answered the last
outputs (or after lockstep_timeout), so a closed loop runs as fast as both sides can and two runs
are identical bit for bit."""

import math

import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from visualization_msgs.msg import MarkerArray

from flex_instrument_sim.analysis.animation import animate_recording
from flex_instrument_sim.analysis.streams import load
from flex_instrument_sim.bag.reader import open_recording
from flex_instrument_sim.bag.resim import resimulate
from flex_instrument_sim.core.config import ConfigError
from flex_instrument_sim.ros.messages import time_of
from flex_instrument_sim.testing import LATCHED, plant_session

LOCKSTEP = {"time_mode": "lockstep", "publish_rate": 100.0, "config": "insertion_arc_mu05.yaml"}


class VelocityLoop:
    """v = gain (target - x), limited: one velocity command per joint_states message."""

    def __init__(self, node, target_m: float = 0.010, gain_1_s: float = 5.0, max_speed_m_s: float = 0.05):
        self.target_m, self.gain_1_s, self.max_speed_m_s = target_m, gain_1_s, max_speed_m_s
        self.command = node.create_publisher(Float64, "insertion/velocity_cmd", 10)
        node.create_subscription(JointState, "joint_states", self._on_joints, 10)

    def _on_joints(self, message: JointState) -> None:
        speed = self.gain_1_s * (self.target_m - message.position[0])
        self.command.publish(Float64(data=max(-self.max_speed_m_s, min(self.max_speed_m_s, speed))))


def _closed_loop_run() -> list[tuple]:
    """1 s of simulated time of the velocity loop against a lockstep plant."""
    with plant_session({**LOCKSTEP, "lockstep_timeout": 30.0}) as session:
        client = session.client
        joints = client.subscribe("joint_states", JointState)
        loop = VelocityLoop(client.node)
        session.wait_for_listeners("joint_states", 2)
        session.command("insertion/velocity_cmd", Float64(data=0.0))  # answers the initial outputs
        joints.wait_for(lambda m: time_of(m.header.stamp) >= 1.0, timeout_s=60.0)
        del loop
        assert session.node.loop.lockstep_timeouts == 0
        return [(time_of(m.header.stamp), m.position[0], m.velocity[0], m.effort[0]) for m in joints.messages
                if time_of(m.header.stamp) <= 1.0]


def test_a_closed_loop_in_lockstep_is_identical_bit_for_bit_and_moves_every_period():
    first, second = _closed_loop_run(), _closed_loop_run()
    assert first == second
    times = [t for t, *_ in first]
    assert len(times) >= 100 and all(abs(b - a - 0.01) < 1e-9 for a, b in zip(times, times[1:]))
    assert first[-1][1] > 0.001  # the controller's commands moved the drive


def test_without_a_command_each_period_waits_for_the_timeout_counts_it_and_warns():
    with plant_session({**LOCKSTEP, "lockstep_timeout": 0.05}) as session:
        client = session.client
        diagnostics = client.subscribe("diagnostics", DiagnosticArray)
        clock = client.subscribe("/clock", Clock)
        report = diagnostics.wait_for(lambda m: m.status[0].level == DiagnosticStatus.WARN, timeout_s=10.0)
        values = {kv.key: kv.value for kv in report.status[0].values}
        assert int(values["lockstep_timeouts"]) >= 5
        assert "lockstep" in report.status[0].message
        # Each period of 10 ms of simulated time waited 50 ms of wall time: about 0.2x real time.
        assert float(values["real_time_factor"]) < 0.3
        clock.wait_for(lambda m: time_of(m.clock) > 0.0, timeout_s=5.0)


#: fine_arc_settled with its 90 deg arc a steerable bending section at -90 deg (the same arc: radius
#: 0.5 m), steered at up to 90 deg/s: the wire lies through it from the start.
STEERED_YAML = f"""extends: fine_arc_settled.yaml
name: steered_arc_settled
tube:
  segments:
    - line: {{length_m: 0.1}}
    - bending: {{length_m: {0.25 * math.pi!r}, angle_deg: -90, max_rate_deg_s: 90}}
    - line: {{length_m: 0.3}}
"""
STEERED_TO_RAD = math.radians(-60.0)


def test_resim_of_a_closed_loop_lockstep_recording_gives_its_outputs_bit_for_bit(tmp_path):
    """The commands act at the period boundary they were taken at, so re-simulation reproduces a
    closed-loop run (which a realtime run with its arrival jitter would not be), a bending section
    steered during it (tube/bend_cmd) too. The section moves to the commanded angle at its max rate
    (90 deg/s), which joint_states' joint bend reports exactly; a command beyond its limits is
    refused and counted; tube/markers follows the section at marker_rate; the report's tube is the
    recorded one at each time, and so is the animation's."""
    config, recorded, again = tmp_path / "steered.yaml", tmp_path / "loop.mcap", tmp_path / "again.mcap"
    config.write_text(STEERED_YAML)
    parameters = {**LOCKSTEP, "config": str(config), "lockstep_timeout": 30.0, "record_path": str(recorded)}
    with plant_session(parameters) as session:
        client = session.client
        joints = client.subscribe("joint_states", JointState)
        markers = client.subscribe("tube/markers", MarkerArray, qos=LATCHED)
        VelocityLoop(client.node, target_m=0.99)
        session.wait_for_listeners("joint_states", 2)
        session.command("insertion/velocity_cmd", Float64(data=0.0))
        joints.wait_for(lambda m: time_of(m.header.stamp) >= 0.1, timeout_s=60.0)
        session.command("tube/bend_cmd", Float64(data=-4.0))  # beyond min_angle_deg -180
        assert session.node.loop.refused_commands == 1
        session.command("tube/bend_cmd", Float64(data=STEERED_TO_RAD))
        joints.wait_for(lambda m: time_of(m.header.stamp) >= 0.6, timeout_s=60.0)
        markers.wait_for(lambda m: _centre_end(m)[1] > -0.9, timeout_s=10.0)
    states = [m for m in joints.messages if time_of(m.header.stamp) <= 0.6]
    assert all(list(m.name) == ["insertion", "bend"] for m in states)
    bend = [(time_of(m.header.stamp), m.position[1], m.velocity[1], m.effort[1]) for m in states]
    moving = [b for b in bend if b[2] != 0.0]
    rate = math.radians(90.0)
    assert bend[0][1] == -0.5 * math.pi and moving and bend[-1][1] == pytest.approx(STEERED_TO_RAD, abs=1e-12)
    # at the max rate all the way but the last step (which lands on the angle)
    assert all(abs(v - rate) < 1e-9 for _, _, v, _ in moving[:-1])
    assert all(abs(b[1] - a[1] - rate * 0.01) < 1e-9 for a, b in zip(moving, moving[1:-1]))
    assert len(moving) == pytest.approx(math.radians(30.0) / rate / 0.01, abs=1.01)
    # the drive holding the bent section against the wire: toward straight (larger angles) the wire pushes
    assert bend[0][3] < -1e-4
    source = open_recording(recorded)
    assert source.counts["/insertion/velocity_cmd"] >= 50 and source.counts["/tube/bend_cmd"] == 2
    # tube/markers: the tube at its start, then again at most at marker_rate (30 Hz) while it moves
    marker_times = [time_of(m.markers[0].header.stamp) for m in markers.messages]
    assert len(marker_times) >= 5 and all(b - a >= 1.0 / 30.0 - 1e-9 for a, b in zip(marker_times, marker_times[1:]))
    streams = load(source).plant
    bending = streams.bending
    for when, angle in ((0.05, -0.5 * math.pi), (0.6, STEERED_TO_RAD)):
        assert streams.tube_at(when).segments == bending.segments_at(streams.tube.segments, angle)
    assert streams.tube_at(0.6).segments[bending.segment_index].radius_m == pytest.approx(0.75, rel=1e-12)
    assert _centre_end(markers.messages[-1]) == pytest.approx(tuple(streams.tube_at(0.6).centre_line()[-1]), abs=1e-9)
    drawn = animate_recording(streams, tmp_path / "insertion.gif", count=2)
    centre = drawn.tube_lines[0].get_xydata()
    assert centre[-1] == pytest.approx(streams.tube_at(0.6).centre_line()[-1], abs=1e-9)
    resimulate(source, again)
    resimulated = open_recording(again)
    for topic in ("/joint_states", "/tip/pose", "/contact/forces"):
        times, payloads = source.payloads(topic)
        resim_times, resim_payloads = resimulated.payloads(topic)
        assert list(resim_times) == list(times) and resim_payloads == payloads, topic


def _centre_end(markers: MarkerArray) -> tuple[float, float]:
    """The last point (x, y) of tube/markers' centre line."""
    point = next(m for m in markers.markers if m.ns == "centre_line").points[-1]
    return point.x, point.y


def test_a_controller_slower_than_the_outputs_answers_every_nth_and_the_plant_waits_for_it():
    """publish_rate 1 kHz, lockstep_outputs_per_command 10: ten outputs 1 ms apart per command,
    so a 100 Hz controller sees every step; no period goes on without its command."""
    with plant_session({**LOCKSTEP, "publish_rate": 1000.0, "lockstep_outputs_per_command": 10,
                        "lockstep_timeout": 30.0}) as session:
        client = session.client
        joints = client.subscribe("joint_states", JointState)
        command = client.publisher("insertion/velocity_cmd", Float64)
        answered = []

        def answer(message: JointState) -> None:  # the first outputs (t = 0) are answered by the kick below
            stamp_ms = round(time_of(message.header.stamp) * 1000.0)
            if stamp_ms > 0 and stamp_ms % 10 == 0:
                answered.append(time_of(message.header.stamp))
                command.publish(Float64(data=0.01))

        client.node.create_subscription(JointState, "joint_states", answer, 10)
        session.wait_for_listeners("joint_states", 2)
        session.command("insertion/velocity_cmd", Float64(data=0.01))
        # The output after t = 0.3 s comes only once the answer to t = 0.3 s has arrived: waiting
        # for t = 0.3 s itself raced the answering callback (29 answers seen).
        joints.wait_for(lambda m: time_of(m.header.stamp) > 0.3 + 1e-6, timeout_s=60.0)
        assert session.node.loop.lockstep_timeouts == 0
    times = [time_of(m.header.stamp) for m in joints.messages if time_of(m.header.stamp) <= 0.3]
    assert all(abs(b - a - 0.001) < 1e-9 for a, b in zip(times, times[1:]))
    assert [round(t * 100.0) for t in answered][:30] == list(range(1, 31))
    assert all(abs(t * 100.0 - round(t * 100.0)) < 1e-6 for t in answered)


def test_lockstep_outputs_per_command_below_one_is_refused_by_name():
    with pytest.raises(ConfigError, match="lockstep_outputs_per_command = 0"):
        with plant_session({**LOCKSTEP, "lockstep_outputs_per_command": 0}):
            pass
