"""The plant as users start it: a separate process, ROS arguments, signals, and a colcon build."""

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import JointState

from flex_instrument_sim.ros.graph import plant_command
from flex_instrument_sim.ros.messages import time_of
from flex_instrument_sim.testing import RosClient, isolate_ros_traffic, isolated_domain_id, plant_session, wait_until

REPO = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_ends_the_plant_within_a_second_without_a_traceback(signum):
    with plant_session({"time_mode": "fast"}, in_process=False) as session:
        session.client.subscribe("joint_states", JointState).wait_for(lambda m: time_of(m.header.stamp) > 0.5)
        started = time.monotonic()
        code = session.plant.stop(signum)
        took = time.monotonic() - started
    assert code == 0, session.plant.output
    assert took < 1.0
    assert "Traceback" not in session.plant.output


def test_namespace_remap_and_params_file_are_honoured(tmp_path):
    params = tmp_path / "plant.yaml"
    params.write_text("/**:\n  ros__parameters:\n    time_mode: fast\n    publish_rate: 50.0\n")
    with plant_session(namespace="/left", in_process=False, ros_args=["--params-file", str(params)]) as session:
        joints = session.client.subscribe("joint_states", JointState)
        assert joints.topic == "/left/joint_states"
        joints.wait_for_count(10, timeout_s=30.0)
        # 50 Hz from the file: stamps 20 ms apart (a fast-mode plant may outrun the client, which
        # then misses some messages, so count the gaps in 20 ms steps).
        stamps = [time_of(m.header.stamp) for m in joints.messages]
        gaps = [round((b - a) / 0.02, 6) for a, b in zip(stamps, stamps[1:])]
        assert min(gaps) == 1.0 and all(g == int(g) for g in gaps)
        values = session.client.get_parameters("/left/flex_instrument_plant", ["time_mode", "publish_rate"])
        assert values == {"time_mode": "fast", "publish_rate": 50.0}


@pytest.mark.parametrize("parameter, message", [
    ("time_mode:=warp", "time_mode = 'warp' is not one of realtime, fast, external, lockstep"),
    ("realtime_priority:=120", "realtime_priority = 120 is not a whole number from 0 to 99"),
])
def test_a_bad_parameter_stops_the_start_with_a_message_naming_it(parameter, message):
    env = {**os.environ, **isolate_ros_traffic(isolated_domain_id())}
    run = subprocess.run([sys.executable, "-m", "flex_instrument_sim.apps.cli", "plant", "--ros-args", "-p", parameter],
                         env=env, capture_output=True, text=True, timeout=60)
    assert run.returncode == 2
    assert message in run.stderr


@pytest.mark.skipif(os.geteuid() == 0 and shutil.which("setpriv") is None,
                    reason="as root, dropping CAP_SYS_NICE needs setpriv (util-linux)")
def test_a_plant_the_os_refuses_sched_fifo_warns_once_and_runs_at_the_normal_policy():
    """Real time by default: where the OS refuses SCHED_FIFO (here: root without CAP_SYS_NICE, and
    no rtprio limit), the realtime plant says so in one warning and keeps running."""
    without_sys_nice = ["setpriv", "--bounding-set", "-sys_nice", "--inh-caps", "-sys_nice"] if os.geteuid() == 0 else []
    domain = isolated_domain_id()
    env = {**os.environ, **isolate_ros_traffic(domain)}
    process = subprocess.Popen([*without_sys_nice, *plant_command({"time_mode": "realtime"})], env=env,
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    client = RosClient(domain)
    try:
        diagnostics = client.subscribe("diagnostics", DiagnosticArray, timeout_s=60.0)
        values = {kv.key: kv.value for kv in diagnostics.wait_for(timeout_s=10.0).status[0].values}
    finally:
        client.close()
        process.send_signal(signal.SIGINT)
        output, _ = process.communicate(timeout=10)
    assert values["loop_scheduling"] == "normal"
    warnings = [line for line in output.splitlines() if "realtime_priority" in line]
    assert len(warnings) == 1 and "SCHED_FIFO priority 50 refused" in warnings[0], output


@pytest.mark.skipif(shutil.which("colcon", path=str(Path(sys.executable).parent)) is None,
                    reason="colcon is not installed (it comes with the test extra)")
def test_colcon_builds_the_package_and_its_installed_executable_starts_the_node(tmp_path):
    workspace = tmp_path / "ws"
    (workspace / "src").mkdir(parents=True)
    (workspace / "src" / "flex_instrument_sim").symlink_to(REPO)
    colcon = str(Path(sys.executable).parent / "colcon")
    build = subprocess.run([colcon, "build", "--base-paths", "src"], cwd=workspace, capture_output=True, text=True, timeout=300)
    assert build.returncode == 0, build.stdout + build.stderr
    install = workspace / "install" / "flex_instrument_sim"
    executable = install / "lib" / "flex_instrument_sim" / "plant"   # what `ros2 run flex_instrument_sim plant` runs
    assert executable.is_file()
    assert (install / "share" / "flex_instrument_sim" / "config" / "insertion_arc_mu0.yaml").is_file()
    assert (install / "share" / "ament_index" / "resource_index" / "packages" / "flex_instrument_sim").is_file()
    site = next((install / "lib").glob("python3*/site-packages"))
    domain = isolated_domain_id()
    env = {**os.environ, **isolate_ros_traffic(domain), "PYTHONPATH": str(site), "AMENT_PREFIX_PATH": str(install)}
    process = subprocess.Popen([str(executable), "--ros-args", "-p", "time_mode:=fast"], env=env, cwd=tmp_path,
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    client = RosClient(domain)
    try:
        client.subscribe("joint_states", JointState, timeout_s=60.0).wait_for(lambda m: time_of(m.header.stamp) > 0.1)
    finally:
        client.close()
        process.send_signal(signal.SIGINT)
        output, _ = process.communicate(timeout=10)
    assert process.returncode == 0, output
    assert "running insertion_arc_mu0 in fast mode" in output


HELPER = """
import sys, time
from flex_instrument_sim.ros.graph import SubprocessPlant
plant = SubprocessPlant({"time_mode": "realtime"}, int(sys.argv[1]))
print(plant.process.pid, flush=True)
time.sleep(120)
"""


def test_a_plant_whose_starter_is_killed_ends_by_itself(tmp_path):
    """SubprocessPlant's child watches its starter: a benchmark or test killed with SIGKILL leaves
    no plant spinning a core (one such orphan ran for 40 minutes beside a measurement)."""
    script = tmp_path / "starter.py"
    script.write_text(HELPER)
    starter = subprocess.Popen([sys.executable, str(script), str(isolated_domain_id())], stdout=subprocess.PIPE, text=True)
    try:
        plant_pid = int(starter.stdout.readline())
        starter.kill()   # whether or not the plant has started yet: it checks once it runs
        starter.wait(timeout=10)
        wait_until(lambda: not Path(f"/proc/{plant_pid}").exists() or "zombie" in _state(plant_pid), 15.0,
                   f"the orphaned plant {plant_pid} to end")
    finally:
        starter.kill()


def _state(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/status").read_text().split("State:")[1].split("\n")[0].lower()
    except (FileNotFoundError, IndexError):
        return "zombie"
