"""Recordings read back with independent code (rosbags, the mcap reader with CRCs), replay, resim,
interruption and recovery, and reports."""

import importlib.util
import json
import math
import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from rclpy.serialization import deserialize_message
from rosbags.highlevel import AnyReader
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from flex_instrument_sim.bag.reader import RecordingError, open_recording
from flex_instrument_sim.bag.recording_process import RECORDING_METADATA_NAME
from flex_instrument_sim.bag.schema import SEPARATOR
from flex_instrument_sim.ros.messages import time_of
from flex_instrument_sim.core.process import wait_until
from flex_instrument_sim.interface.table import NODE_NAME
from flex_instrument_sim.testing import RosClient, isolate_ros_traffic, isolated_domain_id, offset_domain_id, plant_session

PLANT_TYPES = {
    "/tip/pose": "geometry_msgs/msg/PoseStamped", "/tip/twist": "geometry_msgs/msg/TwistStamped",
    "/tip/wrench": "geometry_msgs/msg/WrenchStamped", "/proximal/wrench": "geometry_msgs/msg/WrenchStamped",
    "/tube/wrench": "geometry_msgs/msg/WrenchStamped", "/contact/forces": "std_msgs/msg/Float64MultiArray",
    "/contact/markers": "visualization_msgs/msg/MarkerArray", "/instrument/nodes": "geometry_msgs/msg/PoseArray",
    "/joint_states": "sensor_msgs/msg/JointState", "/tube/markers": "visualization_msgs/msg/MarkerArray",
    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray", "/clock": "rosgraph_msgs/msg/Clock",
    "/insertion/position_cmd": "std_msgs/msg/Float64", "/insertion/velocity_cmd": "std_msgs/msg/Float64",
    "/insertion/force_cmd": "std_msgs/msg/Float64", "/joint_commands": "sensor_msgs/msg/JointState",
    "/parameter_events": "rcl_interfaces/msg/ParameterEvent",
    # the CRTK topics (doc/crtk.md), on by default; the state topics where crtk_msgs is built
    "/servo_jp": "sensor_msgs/msg/JointState", "/servo_jv": "sensor_msgs/msg/JointState",
    "/servo_jf": "sensor_msgs/msg/JointState", "/move_jp": "sensor_msgs/msg/JointState",
    "/measured_js": "sensor_msgs/msg/JointState", "/setpoint_js": "sensor_msgs/msg/JointState",
    "/measured_cp": "geometry_msgs/msg/PoseStamped", "/measured_cv": "geometry_msgs/msg/TwistStamped",
    "/measured_cf": "geometry_msgs/msg/WrenchStamped",
    **({"/operating_state": "crtk_msgs/msg/OperatingState", "/state_command": "crtk_msgs/msg/StringStamped"}
       if importlib.util.find_spec("crtk_msgs") else {}),
}
#: The drive's speed limit of the recorded move, m/s: before it starts, and changed while it goes;
#: then the publish rate (Hz, from 100).
SLOW_M_S, FASTER_M_S = 0.002, 0.02
SLOWER_PUBLISH_RATE_HZ = 50.0


def _cli(*args: str, env=None, timeout=120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "flex_instrument_sim.apps.cli", *args], capture_output=True, text=True,
                          timeout=timeout, env=env)


@pytest.fixture(scope="module")
def plant_recording(tmp_path_factory) -> Path:
    """A plant recording (realtime at 2x): max_speed set to SLOW_M_S, a 5 mm position command,
    max_speed set to FASTER_M_S while the drive moves and publish_rate to SLOWER_PUBLISH_RATE_HZ,
    then 2 s more. (At 5x the slow move lasted 0.5 s of wall time, and beside the other worker the
    parameter call came after it had ended in about one run in three.)"""
    path = tmp_path_factory.mktemp("rec") / "plant.mcap"
    with plant_session({"time_mode": "realtime", "real_time_factor": 2.0, "record_path": str(path)}) as session:
        joints = session.client.subscribe("joint_states", JointState)
        (set_slow,) = session.client.set_parameters(NODE_NAME, {"max_speed": SLOW_M_S})
        assert set_slow.successful
        session.command("insertion/position_cmd", Float64(data=0.005))
        # Counted from the command's effect: discovery on a loaded machine can take seconds of plant time.
        moving = joints.wait_for(lambda m: m.position[0] > 0.0, timeout_s=30.0)
        (set_faster,) = session.client.set_parameters(NODE_NAME, {"max_speed": FASTER_M_S})
        (set_rate,) = session.client.set_parameters(NODE_NAME, {"publish_rate": SLOWER_PUBLISH_RATE_HZ})
        assert set_faster.successful and set_rate.successful
        joints.wait_for(lambda m: time_of(m.header.stamp) >= time_of(moving.header.stamp) + 2.0, timeout_s=30.0)
    return path


def test_rosbags_reads_every_message_with_the_recorded_topics_and_types(plant_recording):
    with AnyReader([plant_recording]) as reader:
        assert {c.topic: c.msgtype for c in reader.connections} == PLANT_TYPES
        count = 0
        for connection, _, raw in reader.messages():
            reader.deserialize(raw, connection.msgtype)
            count += 1
    summary = open_recording(plant_recording)
    assert count == sum(summary.counts.values()) > 1000


def test_the_file_is_rosbag2_mcap_with_crcs_schemas_statistics_and_qos(plant_recording):
    with open(plant_recording, "rb") as stream:
        reader = make_reader(stream, validate_crcs=True)
        header, summary = reader.get_header(), reader.get_summary()
        assert header.profile == "ros2"
        assert summary.statistics.message_count == sum(1 for _ in reader.iter_messages())
        assert summary.chunk_indexes and all(c.compression == "zstd" for c in summary.chunk_indexes)
        for channel in summary.channels.values():
            schema = summary.schemas[channel.schema_id]
            assert channel.message_encoding == "cdr" and schema.encoding == "ros2msg"
            assert schema.name == PLANT_TYPES[channel.topic]
            qos = yaml.safe_load(channel.metadata["offered_qos_profiles"])
            assert isinstance(qos, list) and qos[0]["reliability"] in ("reliable", "best_effort")
            assert channel.metadata["topic_type_hash"].startswith("RIHS01_")
        pose = next(s for s in summary.schemas.values() if s.name == "geometry_msgs/msg/PoseStamped").data.decode()
        assert pose.startswith("# A Pose with reference coordinate frame and timestamp")
        assert f"\n{SEPARATOR}\nMSG: std_msgs/Header\n" in pose and f"\n{SEPARATOR}\nMSG: geometry_msgs/Point\n" in pose
    plant = open_recording(plant_recording).plant
    assert plant["physics_rate_hz"] == "1000.0" and yaml.safe_load(plant["scenario_yaml"])["name"] == "insertion_arc_mu0"


def _values(path: Path, topic: str, kind) -> list:
    times, payloads = open_recording(path).payloads(topic)
    return [(round(t, 9), repr(deserialize_message(p, kind))) for t, p in zip(times, payloads)]


def test_the_runtime_parameter_changes_are_recorded_and_acted_on(plant_recording):
    """Three ParameterEvents on /parameter_events, stamped with the plant time they act from; the
    drive kept to SLOW_M_S until the second, then went faster than it (up to FASTER_M_S), and the
    outputs came every 20 ms after the third."""
    recording = open_recording(plant_recording)
    times, payloads = recording.payloads("/parameter_events")
    from rcl_interfaces.msg import ParameterEvent

    events = [deserialize_message(data, ParameterEvent) for data in payloads]
    assert [(p.name, p.value.double_value) for e in events for p in e.changed_parameters] == \
        [("max_speed", SLOW_M_S), ("max_speed", FASTER_M_S), ("publish_rate", SLOWER_PUBLISH_RATE_HZ)]
    assert all(e.node == "/" + NODE_NAME and time_of(e.stamp) == pytest.approx(t, abs=1e-9) for e, t in zip(events, times))
    joint_times, joint_payloads = recording.payloads("/joint_states")
    speeds = np.array([deserialize_message(p, JointState).velocity[0] for p in joint_payloads])
    before = joint_times < times[1]
    # the driven node's velocity follows the drive's jerk-limited reference, which the limit bounds,
    # to within 3 % (0.17 % seen at the end of the ramp up to FASTER_M_S; 1.66 % at SLOW_M_S in about
    # one run in three, the same value to the last digit each time, on the code before this bound too)
    assert 0.9 * SLOW_M_S < speeds[before].max() <= SLOW_M_S * 1.03
    assert SLOW_M_S * 1.5 < speeds[~before].max() <= FASTER_M_S * 1.03
    assert np.diff(joint_times[joint_times > times[2] + 0.02]) == pytest.approx(1.0 / SLOWER_PUBLISH_RATE_HZ, abs=1e-9)


def test_resim_with_the_same_config_reproduces_the_outputs_and_a_change_changes_them(plant_recording, tmp_path):
    """The same outputs, bit for bit, with the speed limits and the publish rate changed at the steps
    they were changed at."""
    same, changed = tmp_path / "same.mcap", tmp_path / "changed.mcap"
    run = _cli("resim", str(plant_recording), "--out", str(same), "--quiet")
    assert run.returncode == 0, run.stderr
    assert _values(same, "/joint_states", JointState) == _values(plant_recording, "/joint_states", JointState)
    from geometry_msgs.msg import PoseStamped
    from std_msgs.msg import Float64MultiArray

    assert _values(same, "/tip/pose", PoseStamped) == _values(plant_recording, "/tip/pose", PoseStamped)
    assert _values(same, "/contact/forces", Float64MultiArray) == _values(plant_recording, "/contact/forces", Float64MultiArray)
    run = _cli("resim", str(plant_recording), "--out", str(changed), "--set", "instrument.material_damping_s=0.01", "--quiet")
    assert run.returncode == 0, run.stderr
    assert _values(changed, "/joint_states", JointState) != _values(plant_recording, "/joint_states", JointState)


def test_report_writes_the_figures_a_csv_per_topic_and_a_summary(plant_recording, tmp_path):
    run = _cli("report", str(plant_recording), "--out", str(tmp_path))
    assert run.returncode == 0, run.stderr
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["figures"] == ["motion.png", "hysteresis.png", "velocities.png", "forces.png", "node_forces.png", "shape.png"]
    assert all((tmp_path / f).stat().st_size > 10_000 for f in summary["figures"])
    assert "joint_states.csv" in summary["csv"] and "contact__forces.csv" in summary["csv"]
    header = (tmp_path / "joint_states.csv").read_text().splitlines()[0]
    assert header == "time_s,position_m,velocity_m_s,effort_n"
    assert summary["insertion_range_m"] == pytest.approx([0.0, 0.005])
    assert [(c["name"], c["value"]) for c in summary["parameter_changes"]] == \
        [("max_speed", SLOW_M_S), ("max_speed", FASTER_M_S), ("publish_rate", SLOWER_PUBLISH_RATE_HZ)]
    assert "parameter_events.csv" not in summary["csv"]


def _plant_process(domain: int, record: Path, *parameters: str) -> subprocess.Popen:
    """A plant in fast mode recording to record, in a process group of its own (with its writer)."""
    env = {**os.environ, **isolate_ros_traffic(domain)}
    command = [sys.executable, "-m", "flex_instrument_sim.apps.cli", "plant", "--ros-args", "-p", "time_mode:=fast",
               "-p", f"record_path:={record}"]
    for parameter in parameters:
        command += ["-p", parameter]
    return subprocess.Popen(command, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)


def _wait_running(domain: int, simulated_s: float) -> None:
    client = RosClient(domain)
    try:
        client.subscribe("joint_states", JointState, timeout_s=60.0).wait_for(
            lambda m: time_of(m.header.stamp) > simulated_s, timeout_s=60.0)
    finally:
        client.close()


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_an_interrupted_plant_leaves_a_complete_file(tmp_path, signum):
    record, domain = tmp_path / "run.mcap", isolated_domain_id()
    process = _plant_process(domain, record)
    _wait_running(domain, 3.0)
    process.send_signal(signum)
    output, _ = process.communicate(timeout=10)
    assert process.returncode == 0, output
    recording = open_recording(record)
    assert recording.counts["/joint_states"] > 300
    assert recording.metadata[RECORDING_METADATA_NAME] == {"messages_written": str(sum(recording.counts.values())),
                                                          "messages_dropped": "0"}
    with AnyReader([record]) as reader:
        assert sum(1 for _ in reader.messages()) == sum(recording.counts.values())


def test_a_ring_too_small_for_a_realtime_plant_counts_its_drops_in_diagnostics_and_in_the_file(tmp_path):
    record = tmp_path / "tiny.mcap"
    # 2 kB hold about one step's outputs at 1 kHz; the writer drains every 10 ms.
    parameters = {"time_mode": "realtime", "publish_rate": 1000.0, "record_path": str(record), "record_buffer_mb": 0.002}
    with plant_session(parameters) as session:
        diagnostics = session.client.subscribe("diagnostics", DiagnosticArray)
        warned = diagnostics.wait_for(lambda m: m.status[0].level == DiagnosticStatus.WARN
                                      and "recorded messages dropped" in m.status[0].message, timeout_s=30.0)
        writer = session.node.loop.recorder.writer
    values = {kv.key: kv.value for kv in warned.status[0].values}
    assert int(values["recording_drops"]) > 0
    recording = open_recording(record)
    counts = recording.metadata[RECORDING_METADATA_NAME]
    assert int(counts["messages_dropped"]) == writer.messages_dropped >= int(values["recording_drops"])
    assert int(counts["messages_written"]) == writer.messages_written == sum(recording.counts.values()) > 0


def _gone(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] == "Z"   # a zombie has ended
    except FileNotFoundError:
        return True


def test_a_killed_plant_s_writer_finishes_the_file_and_ends(tmp_path):
    record, domain = tmp_path / "killed.mcap", isolated_domain_id()
    process = _plant_process(domain, record)
    _wait_running(domain, 3.0)
    process.kill()
    # The writer holds the plant's output open until it has finished the file and ended.
    output, _ = process.communicate(timeout=30)
    writer_pid = int(re.search(r"writer process (\d+)", output).group(1))
    wait_until(lambda: _gone(writer_pid), 10.0, f"the writer process {writer_pid} to end")
    recording = open_recording(record)
    assert recording.counts["/joint_states"] > 300
    assert recording.metadata[RECORDING_METADATA_NAME]["messages_dropped"] == "0"   # fast mode waits for room
    assert recording.metadata[RECORDING_METADATA_NAME]["messages_written"] == str(sum(recording.counts.values()))


def test_a_killed_recording_is_recovered_by_doctor(tmp_path):
    record, domain = tmp_path / "killed.mcap", isolated_domain_id()
    process = _plant_process(domain, record)
    _wait_running(domain, 40.0)
    # Chunks reach the disk as the writer process (at idle priority) gets a core: on a loaded
    # machine (CI) 40 s of plant time were all still in the ring and the file empty. A compressed
    # chunk is over 64 kB; the header and schemas are a few kB.
    wait_until(lambda: record.exists() and record.stat().st_size > 64 * 1024, 120.0, "a chunk of the recording on disk")
    os.killpg(process.pid, signal.SIGKILL)  # the plant and its writer
    process.wait(timeout=10)
    with pytest.raises(RecordingError, match="doctor"):
        open_recording(record)
    report = _cli("doctor", str(record))
    assert report.returncode == 1 and "cut off" in report.stdout and "/joint_states" in report.stdout
    fixed = tmp_path / "fixed.mcap"
    run = _cli("doctor", str(record), "--rewrite", str(fixed))
    assert run.returncode == 0, run.stderr
    recovered = open_recording(fixed)
    assert recovered.counts["/joint_states"] > 0 and recovered.plant is not None
    with AnyReader([fixed]) as reader:
        assert sum(1 for _ in reader.messages()) == sum(recovered.counts.values())


def test_record_takes_topics_of_a_running_graph_and_finishes_on_sigint(tmp_path):
    chosen, everything = tmp_path / "graph.mcap", tmp_path / "all.mcap"
    with plant_session({"time_mode": "fast"}, in_process=False) as session:
        env = {**os.environ, **isolate_ros_traffic(session.domain_id)}
        recorders = [subprocess.Popen([sys.executable, "-m", "flex_instrument_sim.apps.cli", "record", *arguments], env=env,
                                      stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
                     for arguments in ([str(chosen), "/joint_states", "/tip/pose"], [str(everything), "--all"])]
        # Both recorders subscribed, seen from the plant's side.
        wait_until(lambda: session.client.node.count_subscribers("/tip/pose") >= 2, 60.0, "the recorders to subscribe")
        wait_until(lambda: session.client.node.count_subscribers("/diagnostics") >= 1, 60.0, "--all to subscribe")
        diagnostics = session.client.subscribe("diagnostics", DiagnosticArray)
        diagnostics.wait_for_count(2, timeout_s=30.0)
        for recorder in recorders:
            recorder.send_signal(signal.SIGINT)
        outputs = [recorder.communicate(timeout=10)[0] for recorder in recorders]
    assert [r.returncode for r in recorders] == [0, 0], outputs
    recording = open_recording(chosen)
    assert set(recording.topics) == {"/joint_states", "/tip/pose"}
    assert recording.counts["/joint_states"] > 10
    for path in (chosen, everything):
        with AnyReader([path]) as reader:
            assert sum(1 for _ in reader.messages()) == sum(open_recording(path).counts.values())
    recorded_all = open_recording(everything)
    assert {"/joint_states", "/contact/forces", "/diagnostics", "/tube/markers", "/clock"} <= set(recorded_all.topics)
    assert recorded_all.counts["/tube/markers"] == 1   # latched: received although published before
    assert recorded_all.channel_metadata["/tube/markers"]["offered_qos_profiles"].count("transient_local") == 1


def _replay_and_listen(recording: Path, rate: float, domain_offset: int, start_s: float = 0.0) -> tuple[list, list[float]]:
    """The messages a replay publishes (from start_s after the recording's start) and the times it
    sent them (s): send times measure the replay's pacing, not how late this process's executor
    got round to each message."""
    # A domain of its own per replay: a new replay could otherwise match a previous one's
    # subscriber that discovery has not forgotten yet, and start before this one is matched.
    domain = offset_domain_id(domain_offset)
    client = RosClient(domain)
    try:
        log = client.subscribe("/joint_states", JointState, wait_matched=False)
        env = {**os.environ, **isolate_ros_traffic(domain)}
        run = subprocess.run([sys.executable, "-m", "flex_instrument_sim.apps.cli", "replay", str(recording), "--topics",
                              "/joint_states", "--rate", str(rate), "--start", str(start_s), "--wait-for-subscribers", "30"],
                             env=env, capture_output=True, text=True, timeout=120)
        assert run.returncode == 0, run.stderr
        played = open_recording(recording)
        times_s, _ = played.payloads("/joint_states")
        log.wait_for_count(int(np.sum(times_s >= played.start_ns * 1e-9 + start_s)), timeout_s=10.0)
        return log.messages, log.sent_s
    finally:
        client.close()


@pytest.mark.wall_clock  # the replay's pacing within 10 %: a loaded machine moves it (17.3 ms gaps for 20 seen)
def test_replay_publishes_the_same_messages_in_order_with_the_recorded_timing(plant_recording):
    """The recording's last 2 to 3 s (where the drive moves): --start whole seconds after its start."""
    recording = open_recording(plant_recording)
    start_s = float(max(0, math.floor((recording.end_ns - recording.start_ns) * 1e-9 - 2.0)))
    times_s, payloads = recording.payloads("/joint_states")
    recorded = [deserialize_message(p, JointState) for t, p in zip(times_s, payloads)
                if t >= recording.start_ns * 1e-9 + start_s]
    assert len(recorded) > 40
    messages, sent = _replay_and_listen(plant_recording, 1.0, 41, start_s)
    assert [repr(m) for m in messages] == [repr(m) for m in recorded]
    stamps = np.array([time_of(m.header.stamp) for m in recorded])
    # Timing over the second half: the first messages may arrive together while discovery settles.
    half = len(recorded) // 2
    slope = np.polyfit(stamps[half:], np.array(sent[half:]), 1)[0]
    assert slope == pytest.approx(1.0, rel=0.10)                      # wall seconds per recorded second
    gaps = np.diff(sent[half:])
    assert np.median(gaps) == pytest.approx(np.median(np.diff(stamps[half:])), rel=0.10)
    _, fast = _replay_and_listen(plant_recording, 2.0, 42, start_s)
    assert np.polyfit(stamps[half:], np.array(fast[half:]), 1)[0] == pytest.approx(0.5, rel=0.10)   # --rate 2


def test_replay_with_clock_publishes_the_recorded_time(plant_recording):
    domain = offset_domain_id(43)
    client = RosClient(domain)
    try:
        clock = client.subscribe("/clock", Clock, wait_matched=False)
        client.subscribe("/joint_states", JointState, wait_matched=False)
        env = {**os.environ, **isolate_ros_traffic(domain)}
        run = subprocess.run([sys.executable, "-m", "flex_instrument_sim.apps.cli", "replay", str(plant_recording), "--topics",
                              "/joint_states", "--clock", "--start", "0.5", "--end", "1.5",
                              "--wait-for-subscribers", "30"], env=env,
                             capture_output=True, text=True, timeout=120)
        assert run.returncode == 0, run.stderr
        wait_until(lambda: len(clock) > 20, 10.0, "clock messages")
    finally:
        client.close()
    times = [time_of(m.clock) for m in clock.messages]
    start = open_recording(plant_recording).start_ns * 1e-9
    assert times == sorted(times) and start + 0.5 - 0.02 <= times[0] and times[-1] <= start + 1.5 + 1e-9
