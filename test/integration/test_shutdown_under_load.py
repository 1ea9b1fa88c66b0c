"""A recording plant ends promptly on a busy machine: beside three CPU-bound processes, SIGINT or
SIGTERM ends it within 5 s in every time mode (realtime as the soak runs it, fast, lockstep with the
demo's driver) with a complete file holding everything its ring held. wall_clock: the load would
slow the other worker's tests, and the bound is wall time."""

import os
import signal
import subprocess
import sys
import time

import pytest
from sensor_msgs.msg import JointState

from flex_instrument_sim.bag.reader import open_recording
from flex_instrument_sim.bag.recording_process import RECORDING_METADATA_NAME
from flex_instrument_sim.ros.graph import SubprocessPlant, cli_command, fresh_domain_id, isolate_ros_traffic
from flex_instrument_sim.ros.messages import time_of
from flex_instrument_sim.testing import RosClient

pytestmark = pytest.mark.wall_clock

#: The promise under load: a recording plant is gone this long after the signal, s.
UNDER_LOAD_S = 5.0


class BusyProcesses:
    """CPU-bound processes, started by `start` and killed at the end of the test."""

    def __init__(self):
        self.processes: list[subprocess.Popen] = []

    def start(self, count: int) -> None:
        self.processes += [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(count)]


@pytest.fixture
def busy():
    processes = BusyProcesses()
    yield processes
    for process in processes.processes:
        process.kill()
        process.wait()


@pytest.mark.parametrize("time_mode, publish_rate_hz, signum", [
    ("realtime", 1000.0, signal.SIGINT),   # as the soak runs it
    ("fast", 1000.0, signal.SIGTERM),      # the writer behind the loop: a full ring to drain
    ("lockstep", 100.0, signal.SIGINT),    # as the demo runs it
])
def test_a_recording_plant_beside_three_busy_processes_ends_within_5_s_with_a_complete_file(
        tmp_path, busy, time_mode, publish_rate_hz, signum):
    """The load starts once the plant publishes (its start-up beside it only took the test longer)
    and runs for the 1.5 s of simulated time before the signal and through the stop."""
    record, domain = tmp_path / "run.mcap", fresh_domain_id()
    plant = SubprocessPlant({"time_mode": time_mode, "publish_rate": publish_rate_hz, "record_path": str(record)},
                            domain)
    environment = {**os.environ, **isolate_ros_traffic(domain)}
    # lockstep goes on only with commands: the demo's driver (the paper's insertion, a command each 10 ms)
    driver = subprocess.Popen(cli_command("drive", "insertion"), env=environment, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL) if time_mode == "lockstep" else None
    client = RosClient(domain)
    try:
        joints = client.subscribe("joint_states", JointState, timeout_s=120.0)
        started_s = time_of(joints.wait_for(timeout_s=120.0).header.stamp)
        busy.start(3)
        joints.wait_for(lambda m: time_of(m.header.stamp) > started_s + 1.5, timeout_s=120.0)
    finally:
        client.close()
        started = time.monotonic()
        code = plant.stop(signum, timeout_s=30.0)
        took_s = time.monotonic() - started
        if driver is not None:
            driver.kill()
            driver.wait()
    assert code == 0, plant.output
    assert took_s < UNDER_LOAD_S, plant.output
    recording = open_recording(record)           # complete: summary, indexes, the end's record
    end = recording.metadata[RECORDING_METADATA_NAME]
    assert int(end["messages_written"]) == sum(recording.counts.values()) > 100
    if time_mode != "realtime":                   # only a realtime loop drops what finds the ring full
        assert end["messages_dropped"] == "0"
