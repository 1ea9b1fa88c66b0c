"""`flex-instrument-sim sweep` on real Dask processes: a scheduler and two workers started as users
start them (`dask scheduler`, `dask worker`, on 127.0.0.1), and the embedded LocalCluster.
Tiny cases (50 ms of simulated time) keep it to seconds."""

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from distributed import Client

from flex_instrument_sim.apps.cli import main

ROOT = Path(__file__).resolve().parents[2]
DASK = Path(sys.executable).parent / "dask"
GRID = """\
base: fine_arc_mu02
until_s: 0.05
grid:
  friction.mu: [0.1, 0.3]
  instrument.material: [stainless_steel, nylon]
"""


def _poll(condition, what: str, processes=(), timeout_s: float = 60.0):
    """condition()'s first truthy value, polled until timeout_s; fails early if a process has ended."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = condition()
        if value:
            return value
        ended = [p.args for p in processes if p.poll() is not None]
        assert not ended, f"ended while waiting for {what}: {ended}"
        time.sleep(0.05)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """(scheduler address, the two workers' addresses) of a scheduler and two one-thread workers,
    ended however the tests end."""
    folder = tmp_path_factory.mktemp("dask")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))}
    log = open(folder / "cluster.log", "w")
    processes: list[subprocess.Popen] = []

    def start(*arguments: str) -> None:
        processes.append(subprocess.Popen([str(DASK), *arguments], cwd=folder, env=env, stdout=log,
                                          stderr=subprocess.STDOUT, start_new_session=True))

    try:
        # port 0: the scheduler picks a free port itself and writes it to its file (no race for it)
        local = ("--host", "127.0.0.1", "--no-dashboard", "--dashboard-address", "127.0.0.1:0")  # HTTP too
        start("scheduler", *local, "--port", "0", "--scheduler-file", "scheduler.json")
        address = _poll(lambda: (folder / "scheduler.json").exists() and json.loads(
            (folder / "scheduler.json").read_text() or "{}").get("address"), "the scheduler file", processes)
        for name in ("w1", "w2"):
            start("worker", address, *local, "--nthreads", "1", "--nworkers", "1", "--name", name)
        with Client(address, timeout=30) as client:
            workers = _poll(lambda: len(client.scheduler_info()["workers"]) == 2 and client.scheduler_info()["workers"],
                            "two workers", processes)
        yield address, set(workers)
    finally:
        for process in reversed(processes):  # each started in a session of its own: its nanny's worker too
            os.killpg(process.pid, signal.SIGTERM)
        for process in processes:
            try:
                process.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(process.pid, signal.SIGKILL)
                process.wait()
        log.close()


def _table(out: Path) -> list[dict]:
    with open(out / "results.csv", newline="") as handle:
        return list(csv.DictReader(handle))


def test_a_grid_runs_on_both_workers_and_a_second_run_runs_nothing(cluster, tmp_path, capsys):
    address, workers = cluster
    spec = tmp_path / "grid.yaml"
    spec.write_text(GRID)
    out = tmp_path / "out"
    assert main(["sweep", str(spec), "--out", str(out), "--scheduler", address, "--quiet"]) == 0
    assert "4 cases: 4 run, 0 already complete (not run again), 0 failed" in capsys.readouterr().out
    rows = _table(out)
    assert [(r["friction.mu"], r["instrument.material"]) for r in rows] == [
        ("0.1", "stainless_steel"), ("0.1", "nylon"), ("0.3", "stainless_steel"), ("0.3", "nylon")]
    assert list(rows[0])[:3] == ["case_id", "friction.mu", "instrument.material"]
    assert list(rows[0])[-3:] == ["wall_time_s", "worker", "error"]
    assert rows[0]["case_id"] == "friction.mu=0.1__instrument.material=stainless_steel"
    for row in rows:
        assert float(row["simulated_s"]) == pytest.approx(0.05)
        assert float(row["peak_drive_force_n"]) > 0 and "peak_node_force_n.node_1_from_tip" in row
        assert 0 < float(row["wall_time_s"]) < 30 and row["error"] == ""
        folder = out / "cases" / row["case_id"]
        assert {"timeseries.csv", "summary.json", "node_paths.png", "wall_force.png"} <= {p.name for p in folder.iterdir()}
    assert {row["worker"] for row in rows} == workers  # 4 tasks, 2 one-thread workers: both get some
    assert (out / "figures" / "peak_drive_force_n.png").stat().st_size > 10_000
    assert (out / "figures" / "wall_time_s.png").exists()
    # nylon's EA is smaller than steel's: the same 50 ms of insertion takes less drive force
    by_material = {r["instrument.material"]: float(r["peak_drive_force_n"]) for r in rows if r["friction.mu"] == "0.1"}
    assert by_material["nylon"] < by_material["stainless_steel"]

    written = {p: p.stat().st_mtime_ns for p in (out / "cases").glob("*/summary.json")}
    assert main(["sweep", str(spec), "--out", str(out), "--scheduler", address, "--quiet"]) == 0
    assert "4 cases: 0 run, 4 already complete (not run again), 0 failed" in capsys.readouterr().out
    assert {p: p.stat().st_mtime_ns for p in (out / "cases").glob("*/summary.json")} == written
    assert _table(out) == rows  # the same workers and wall times, kept in each case's summary


def test_a_bad_spec_is_one_line_and_exit_2_before_anything_runs(tmp_path, capsys):
    spec = tmp_path / "bad.yaml"
    spec.write_text("base: fine_arc_mu02\ngrid:\n  friction.mu: [0.1, -0.3]\n")
    assert main(["sweep", str(spec), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    error = capsys.readouterr().err
    assert error.count("\n") == 1
    assert "bad.yaml: grid case friction.mu=-0.3: " in error and "friction.mu = -0.3 is out of range" in error
    assert not (tmp_path / "out").exists()


def test_the_embedded_cluster_runs_the_cases_and_reports_the_one_that_fails(tmp_path, capsys):
    spec = tmp_path / "cases.yaml"
    spec.write_text("""\
base: fine_arc_mu02
until_s: 0.05
cases:
  - {friction.mu: 0.2}
  - solver.max_iterations: 1          # a 2 m/s jump with one Newton iteration: StepFailure at t = 0
    solver.max_substep_halvings: 0
    drive.profile: [{velocity: {duration_s: 0.05, speed_m_s: 2.0}}]
""")
    out = tmp_path / "out"
    assert main(["sweep", str(spec), "--out", str(out), "--quiet"]) == 1
    captured = capsys.readouterr()
    assert "2 cases: 2 run, 0 already complete (not run again), 1 failed" in captured.out
    assert "1 of 2 cases failed: " in captured.err and "StepFailure: step at t = 0 s did not converge" in captured.err
    good, bad = _table(out)
    assert good["error"] == "" and float(good["peak_drive_force_n"]) > 0
    assert bad["error"].startswith("StepFailure") and bad["peak_drive_force_n"] == ""
    assert bad["worker"].startswith("tcp://127.0.0.1:") and bad["drive.profile"].startswith("[{")
    assert len(bad["case_id"]) < 100 and "/" not in bad["case_id"]
    assert not (out / "cases" / bad["case_id"] / "summary.json").exists()  # a resumed sweep runs it again
