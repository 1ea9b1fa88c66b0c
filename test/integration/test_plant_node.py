"""The plant node against INTERFACE.md, through the project's own harness (in-process plants)."""

import math
import os
import threading

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseArray, PoseStamped, TwistStamped, WrenchStamped
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray
from std_srvs.srv import SetBool, Trigger
from visualization_msgs.msg import MarkerArray

from flex_instrument_sim.ros.messages import message_class, stamp, time_of
from flex_instrument_sim.core.config import packaged_config_dir
from flex_instrument_sim.core.pacing import DEFAULT_REALTIME_PRIORITY
from flex_instrument_sim.testing import LATCHED, plant_session, wait_until

FAST = {"time_mode": "fast"}
STAMPED = {
    "tip/pose": PoseStamped, "tip/twist": TwistStamped, "tip/wrench": WrenchStamped,
    "proximal/wrench": WrenchStamped, "tube/wrench": WrenchStamped, "instrument/nodes": PoseArray,
    "joint_states": JointState,
}


def _diagnostic_values(message: DiagnosticArray) -> dict[str, str]:
    return {kv.key: kv.value for kv in message.status[0].values}


def _insertion(message: JointState) -> float:
    return message.position[0]


def test_every_output_topic_is_published_with_the_simulation_time_and_frame_tube():
    with plant_session(FAST) as session:
        client = session.client
        logs = {topic: client.subscribe(topic, kind) for topic, kind in STAMPED.items()}
        contact = client.subscribe("contact/forces", Float64MultiArray)
        markers = client.subscribe("contact/markers", MarkerArray)
        clock = client.subscribe("/clock", Clock)
        diagnostics = client.subscribe("diagnostics", DiagnosticArray)
        for topic, log in logs.items():
            message = log.wait_for(lambda m: time_of(m.header.stamp) > 0.0)
            assert message.header.frame_id == "tube", topic
        joints = logs["joint_states"].wait_for(lambda m: time_of(m.header.stamp) > 0.5)
        assert joints.name == ["insertion"] and len(joints.position) == len(joints.velocity) == len(joints.effort) == 1
        # The stamps are simulated time: outputs 10 ms apart at the default 100 Hz. In fast mode a
        # subscriber slower than the plant loses some from its keep-last history: the gaps are then
        # whole periods (the plant runs in this process, and a fast one leaves this client's thread
        # few turns: a clean-clone CI run had taken one tip pose by then).
        wait_until(lambda: len(logs["tip/pose"]) >= 10, 30.0, "ten tip poses")
        periods = np.diff([time_of(m.header.stamp) for m in logs["tip/pose"].messages]) / 0.01
        assert np.all(np.abs(periods - np.round(periods)) < 1e-6) and np.all(np.round(periods) >= 1)
        assert np.any(np.round(periods) == 1)
        forces = contact.wait_for()
        assert [d.label for d in forces.layout.dim] == ["node", "x,y,z,fx,fy,fz,fn,ft"]
        assert forces.layout.dim[0].size == 11 and len(forces.data) == 11 * 8
        assert len(logs["instrument/nodes"].last.poses) == 11
        assert len(markers.wait_for().markers) == 11
        assert time_of(clock.wait_for(lambda m: time_of(m.clock) > 0.1).clock) > 0.1
        status = diagnostics.wait_for(timeout_s=5.0).status[0]
        values = _diagnostic_values(diagnostics.last)
        assert status.level == DiagnosticStatus.OK
        for key in ("real_time_factor", "step_time_mean_us", "deadline_misses", "solver_iterations_mean", "refused_commands"):
            assert key in values
        # tube/markers is latched: a subscriber that comes late still gets the centre line and walls.
        tube = client.subscribe("tube/markers", MarkerArray, LATCHED).wait_for()
        assert {m.ns for m in tube.markers} >= {"centre_line", "wall_a_0", "wall_b_1"}


def test_position_command_is_shaped_by_max_speed_and_held():
    # realtime: in fast mode a loaded machine's subscriber falls behind the bursts and loses
    # samples of the keep-last-10 history, which moves the arrival it sees.
    with plant_session({"time_mode": "realtime", "max_speed": 0.02, "max_accel": 1.0}) as session:
        joints = session.client.subscribe("joint_states", JointState)
        joints.wait_for()
        session.command("insertion/position_cmd", Float64(data=0.01))
        arrived = joints.wait_for(lambda m: _insertion(m) == pytest.approx(0.01, abs=1e-12), timeout_s=20.0)
        samples = [(time_of(m.header.stamp), _insertion(m)) for m in joints.messages[: joints.messages.index(arrived) + 1]]
        speeds = [(x1 - x0) / (t1 - t0) for (t0, x0), (t1, x1) in zip(samples, samples[1:])]
        assert max(speeds) <= 0.02 * (1 + 1e-9) and min(speeds) >= 0.0
        start = next(t0 for (t0, _), v in zip(samples, speeds) if v > 0.0)
        # 10 mm at 20 mm/s with 1 m/s^2 takes 0.52 s: not a jump.
        assert time_of(arrived.header.stamp) - start == pytest.approx(0.52, abs=0.03)


def test_velocity_command_moves_then_times_out_to_rest_and_force_mode_reports_its_effort():
    with plant_session({**FAST, "command_timeout": 0.2}) as session:
        client = session.client
        joints = client.subscribe("joint_states", JointState)
        joints.wait_for()
        session.command("insertion/velocity_cmd", Float64(data=0.05))
        joints.wait_for(lambda m: m.velocity[0] == pytest.approx(0.05, rel=1e-3))
        at_rest = joints.wait_for(lambda m: _insertion(m) > 0.005 and abs(m.velocity[0]) < 1e-9, timeout_s=20.0)
        assert _insertion(at_rest) < 0.05   # stopped by the timeout, not run away
        seen = len(joints)
        session.command("insertion/force_cmd", Float64(data=0.0005))
        pushed = joints.wait_for(lambda m: m.effort[0] == pytest.approx(0.0005), after=seen)
        later = joints.wait_for(lambda m: time_of(m.header.stamp) > time_of(pushed.header.stamp) + 0.5)
        assert _insertion(later) > _insertion(pushed)  # a free wire pushed by a force moves forward


@pytest.mark.parametrize("topic, value, reason", [
    ("insertion/position_cmd", math.nan, "not a finite number"),
    ("insertion/velocity_cmd", math.inf, "not a finite number"),
    ("insertion/position_cmd", 5.0, "outside the insertion range"),
    ("insertion/force_cmd", 10.0, "exceeds max_force"),
])
def test_bad_commands_are_refused_counted_and_the_last_good_one_kept(topic, value, reason):
    with plant_session(FAST) as session:
        client, node = session.client, session.node
        joints = client.subscribe("joint_states", JointState)
        diagnostics = client.subscribe("diagnostics", DiagnosticArray)
        session.command("insertion/position_cmd", Float64(data=0.004))
        session.command(topic, Float64(data=value))
        joints.wait_for(lambda m: _insertion(m) == pytest.approx(0.004, abs=1e-12), timeout_s=20.0)
        report = diagnostics.wait_for(lambda m: _diagnostic_values(m)["refused_commands"] == "1", timeout_s=5.0)
        assert report.status[0].level == DiagnosticStatus.WARN
        assert node.plant.shaper.command.value == 0.004
        assert node.plant.fault is None


def test_reset_restores_the_initial_state_with_monotonic_time_and_pause_stops_stepping():
    with plant_session(FAST) as session:
        client, node = session.client, session.node
        joints = client.subscribe("joint_states", JointState)
        session.command("insertion/position_cmd", Float64(data=0.02))
        joints.wait_for(lambda m: _insertion(m) == pytest.approx(0.02, abs=1e-12), timeout_s=20.0)
        before = time_of(joints.last.header.stamp)
        reply = client.call("reset", Trigger, Trigger.Request())
        assert reply.success and "initial state" in reply.message
        seen = len(joints)
        after = joints.wait_for(lambda m: _insertion(m) == 0.0, after=seen)
        assert time_of(after.header.stamp) >= before
        later = joints.wait_for(lambda m: time_of(m.header.stamp) > time_of(after.header.stamp) + 0.2)
        assert _insertion(later) == 0.0   # the command was cleared: the drive holds its initial position
        assert client.call("pause", SetBool, SetBool.Request(data=True)).message == "paused"
        held = node.plant.time_s
        client.call("pause", SetBool, SetBool.Request(data=True))  # a round trip later, still where it was
        assert node.plant.time_s == held
        assert client.call("pause", SetBool, SetBool.Request(data=False)).message == "running"
        joints.wait_for(lambda m: time_of(m.header.stamp) > held + 0.1)


def test_parameters_out_of_range_or_fixed_are_refused_with_a_reason_and_runtime_ones_apply():
    with plant_session(FAST) as session:
        client, node = session.client, session.node
        name = "flex_instrument_plant"
        (result,) = client.set_parameters(name, {"real_time_factor": 1000.0})
        assert not result.successful and "real_time_factor" in result.reason
        (result,) = client.set_parameters(name, {"physics_rate": 500.0})
        assert not result.successful and "restart the node" in result.reason
        (result,) = client.set_parameters(name, {"publish_rate": 5000.0})
        assert not result.successful and "exceeds physics_rate" in result.reason
        (result,) = client.set_parameters(name, {"max_speed": 0.01})
        assert result.successful
        wait_until(lambda: node.plant.limits.max_speed_m_s == 0.01, 5.0, "the loop making the new limit")  # its next take
        (result,) = client.set_parameters(name, {"max_rotation_speed": 1.0})   # the planar model has no rotation
        assert not result.successful and not node.has_parameter("max_rotation_speed")
        values = client.get_parameters(name, ["config", "time_mode", "physics_rate", "publish_rate", "command_timeout"])
        assert values == {"config": "insertion_arc_mu0.yaml", "time_mode": "fast", "physics_rate": 1000.0,
                          "publish_rate": 100.0, "command_timeout": 0.5}


@pytest.mark.wall_clock
def test_realtime_mode_follows_the_wall_clock_times_the_factor():
    """The plant in a process of its own (in this one its loop would wait for the GIL of the test's
    threads, which a busy machine holds up), its pace taken from the publish times of its outputs
    (the middleware's source timestamps), not from when this process got round to taking them."""
    with plant_session({"time_mode": "realtime", "real_time_factor": 2.0}, in_process=False) as session:
        joints = session.client.subscribe("joint_states", JointState)
        first = joints.wait_for()
        count = len(joints)
        last = joints.wait_for(lambda m: time_of(m.header.stamp) >= time_of(first.header.stamp) + 1.0, after=count)
        wall = joints.sent_s[joints.messages.index(last)] - joints.sent_s[joints.messages.index(first)]
        simulated = time_of(last.header.stamp) - time_of(first.header.stamp)
        assert simulated / wall == pytest.approx(2.0, rel=0.15)


def _fifo_refused() -> bool:
    """Whether this process may not put a thread under SCHED_FIFO (tried on a thread of its own)."""
    refused = []

    def probe() -> None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
        except PermissionError:
            refused.append(True)

    thread = threading.Thread(target=probe)
    thread.start()
    thread.join()
    return bool(refused)


@pytest.mark.parametrize("parameters, scheduling", [
    ({}, f"SCHED_FIFO {DEFAULT_REALTIME_PRIORITY}"),        # real time by default
    ({"realtime_priority": 10}, "SCHED_FIFO 10"),
    ({"realtime_priority": 0}, "normal"),                    # the normal policy when asked
])
def test_realtime_priority_sets_the_loop_s_policy_and_it_keeps_the_wall_clock_pace(parameters, scheduling):
    """The loop's thread under SCHED_FIFO (by default at ros2_control's priority), sleeping until
    shortly before each step, or under the normal policy, keeps real time; where the OS refuses the
    policy, the loop runs at the normal one and says so."""
    with plant_session({"time_mode": "realtime", **parameters}) as session:
        diagnostics = session.client.subscribe("diagnostics", DiagnosticArray)
        joints = session.client.subscribe("joint_states", JointState)
        values = _diagnostic_values(diagnostics.wait_for(timeout_s=5.0))
        policy = os.sched_getscheduler(session.node.loop._thread.native_id)
        if scheduling == "normal" or _fifo_refused():
            assert values["loop_scheduling"] == "normal" and policy == os.SCHED_OTHER
        else:
            assert values["loop_scheduling"] == scheduling and policy == os.SCHED_FIFO
        first = joints.wait_for()
        last = joints.wait_for(lambda m: time_of(m.header.stamp) >= time_of(first.header.stamp) + 1.0,
                               after=joints.messages.index(first) + 1)
        wall = joints.arrivals_s[joints.messages.index(last)] - joints.arrivals_s[joints.messages.index(first)]
        assert (time_of(last.header.stamp) - time_of(first.header.stamp)) / wall == pytest.approx(1.0, rel=0.15)


def _external_run() -> list[tuple]:
    """Drive an external-mode plant with /clock ticks of 10 ms and a command at tick 5."""
    with plant_session({"time_mode": "external"}) as session:
        client, node = session.client, session.node
        joints = client.subscribe("joint_states", JointState)
        tip = client.subscribe("tip/pose", PoseStamped)
        clock = client.publisher("/clock", Clock)
        trace = []
        for tick in range(1, 41):
            if tick == 5:
                accepted = node.accepted_commands
                session.command("insertion/position_cmd", Float64(data=0.003))
                wait_until(lambda accepted=accepted: node.accepted_commands > accepted, 5.0, "the command to arrive")
            target = tick * 0.01

            def at_target(message, target=target):
                return abs(time_of(message.header.stamp) - target) < 1e-9

            clock.publish(Clock(clock=stamp(target)))
            joint = joints.wait_for(at_target)
            pose = tip.wait_for(at_target).pose
            trace.append((time_of(joint.header.stamp), joint.position[0], joint.velocity[0], joint.effort[0],
                          pose.position.x, pose.position.y, pose.orientation.z))
        assert node.plant.time_s == pytest.approx(0.4, abs=1e-9)
        return trace


def test_external_mode_steps_to_the_clock_and_two_runs_are_identical():
    first, second = _external_run(), _external_run()
    assert [t for t, *_ in first] == pytest.approx([0.01 * k for k in range(1, 41)], abs=1e-9)
    assert first[-1][1] > 0.0           # the command moved the drive
    assert first == second              # bit for bit


def test_a_physics_failure_is_reported_as_error_and_reset_recovers(tmp_path):
    config = tmp_path / "fragile.yaml"
    config.write_text(f"extends: {packaged_config_dir() / 'insertion_arc_mu0.yaml'}\nname: fragile\n"
                      "solver: {max_iterations: 1, max_substep_halvings: 0}\n")
    with plant_session({**FAST, "config": str(config)}) as session:
        client, node = session.client, session.node
        diagnostics = client.subscribe("diagnostics", DiagnosticArray)
        session.command("insertion/force_cmd", Float64(data=1.0))
        error = diagnostics.wait_for(lambda m: m.status[0].level == DiagnosticStatus.ERROR, timeout_s=10.0)
        assert "did not converge" in error.status[0].message
        assert client.call("reset", Trigger, Trigger.Request()).success
        assert node.plant.fault is None
        seen = len(diagnostics)
        diagnostics.wait_for(lambda m: m.status[0].level != DiagnosticStatus.ERROR, after=seen, timeout_s=5.0)


def test_an_error_in_the_loop_faults_the_plant_instead_of_ending_the_loop():
    with plant_session(FAST) as session:
        client, node = session.client, session.node
        diagnostics = client.subscribe("diagnostics", DiagnosticArray)
        step = node.plant.step
        failures = []

        def fail_once() -> bool:
            if not failures:
                failures.append(node.plant.time_s)
                raise RuntimeError("injected")
            return step()
        node.plant.step = fail_once
        error = diagnostics.wait_for(lambda m: m.status[0].level == DiagnosticStatus.ERROR, timeout_s=10.0)
        assert "the plant's loop failed: RuntimeError('injected')" in error.status[0].message
        assert node.plant.time_s == failures[0]  # held where it failed
        assert client.call("reset", Trigger, Trigger.Request()).success
        wait_until(lambda: node.plant.time_s > failures[0] + 0.1, 10.0, "the loop stepping again after the reset")


def test_without_crtk_msgs_the_plant_runs_without_the_crtk_state_topics_and_warns_once(monkeypatch):
    """Where crtk_msgs could not be built (no compiler): operating_state and state_command are left
    out, one warning names them, and the other CRTK topics still work."""
    from flex_instrument_sim.bag.schema import SchemaError
    from flex_instrument_sim.ros import plant_node

    def without_crtk_msgs(type_name: str):
        if type_name.startswith("crtk_msgs/"):
            raise SchemaError(f"message type {type_name} is not installed")
        return message_class(type_name)

    warnings = []
    monkeypatch.setattr(plant_node, "message_class", without_crtk_msgs)
    monkeypatch.setattr(plant_node.PlantNode, "get_logger", lambda self: _Warnings(warnings))
    with plant_session({"time_mode": "fast"}) as session:
        topics = {p.topic for p in session.node.ports}
        measured = session.client.subscribe("measured_js", JointState)
        session.command("servo_jp", JointState(position=[0.002]))
        measured.wait_for(lambda m: abs(m.position[0] - 0.002) < 1e-9, timeout_s=10.0)
    assert "servo_jp" in topics and not topics & {"operating_state", "state_command"}
    crtk_warnings = [w for w in warnings if "crtk_msgs" in w]
    assert len(crtk_warnings) == 1 and "operating_state" in crtk_warnings[0] and "state_command" in crtk_warnings[0]


class _Warnings:
    """A logger that keeps the warnings (and drops the rest)."""

    def __init__(self, kept: list):
        self.kept = kept

    def warning(self, text: str, **_) -> None:
        self.kept.append(text)

    def info(self, text: str, **_) -> None:
        pass

    error = info
