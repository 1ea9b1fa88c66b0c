"""`bench --ros --only`, the pacing baseline and `bench --soak`, run briefly (the figures themselves
are measured by `bench --ros` and `bench --soak`: doc/speed.md)."""

import re
import subprocess
import sys

import pytest

from diagnostic_msgs.msg import DiagnosticStatus

from flex_instrument_sim.apps.bench import PARTS, bench_pacing_baseline, bench_realtime, refuse_a_fault
from flex_instrument_sim.apps.errors import BenchError
from flex_instrument_sim.ros.messages import diagnostic_array


def _bench(*args: str, timeout: float = 180.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "flex_instrument_sim.apps.cli", "bench", *args], capture_output=True,
                          text=True, timeout=timeout)


def test_only_names_the_parts_when_one_does_not_exist():
    run = _bench("--ros", "--only", "realtime,nope")
    assert run.returncode == 2 and run.stdout == ""
    assert run.stderr == f"flex-instrument-sim: bench --only: no part nope; the parts are {', '.join(PARTS)}\n"
    # realtime is the plant's defaults (SCHED_FIFO); the normal policy has lines of its own
    assert {"realtime", "realtime_recording", "pacing_baseline", "realtime_normal", "realtime_recording_normal",
            "pacing_baseline_normal", "view"} <= set(PARTS)


def test_a_part_refuses_to_wait_on_a_faulted_plant_and_names_the_fault():
    refuse_a_fault(diagnostic_array(1.0, DiagnosticStatus.OK, "running", {}), "fast mode")
    refuse_a_fault(diagnostic_array(1.0, DiagnosticStatus.WARN, "3 commands refused", {}), "fast mode")
    fault = diagnostic_array(1.0, DiagnosticStatus.ERROR, "physics failed, reset to recover: ruckig", {})
    with pytest.raises(BenchError, match="^fast mode: the plant faulted: physics failed, reset to recover: ruckig$"):
        refuse_a_fault(fault, "fast mode")


def test_the_pacing_baseline_paces_one_step_a_millisecond():
    result = bench_pacing_baseline(2.0)
    # 2000 periods in 2 s; a resync after a stall of more than 20 periods drops the lost ones.
    assert 1000 <= result.steps <= 2001
    assert 0 <= result.deadline_misses <= result.steps


def test_the_realtime_part_s_controller_deserializes_the_plant_s_outputs_and_commands_at_1_khz():
    """bench --ros realtime's load is a user's controller: a process of its own that takes every
    joint_states and proximal/wrench (deserialized) and sends a velocity command each millisecond."""
    result = bench_realtime(2.0)
    assert 1000 <= result.steps <= 5000     # 2 s between 1 Hz diagnostics, a loaded machine's waits around them
    seconds = result.controller["seconds"]
    assert seconds > 2.0
    # Its 1 ms timer and the plant's 1 kHz outputs: alone it keeps up (bench --ros prints the rates);
    # beside other work a Python executor falls behind (140 Hz of each at load 10), but it never stops.
    for what in ("commands", "joint_states", "wrenches"):
        assert result.controller[what] / seconds > 50.0, result.controller
    assert "controller_commands_hz=" in result.line()


@pytest.mark.wall_clock   # a realtime recording at 1 kHz: beside the other worker, its writer may drop (counted)
def test_a_short_soak_prints_a_sample_per_period_and_the_slopes():
    run = _bench("--soak", "0.05", "--soak-sample-s", "1")
    assert run.returncode == 0, run.stdout + run.stderr
    lines = run.stdout.splitlines()
    samples = [dict(re.findall(r"(\w+)=([-\d.]+)", line)) for line in lines[:-1]]
    assert len(samples) == 3 and all(line.startswith("soak minute=") for line in lines[:-1])
    for k, sample in enumerate(samples, 1):
        assert float(sample["minute"]) == pytest.approx(k / 60.0, abs=0.01)   # one a second, +-0.6 s
        assert float(sample["rss_mb"]) > 50.0 and float(sample["writer_rss_mb"]) > 5.0
        assert float(sample["step_time_mean_us"]) > 0.0 and sample["recording_drops"] == "0"
    summary = dict(re.findall(r"(\w+)=([-\d.]+)", lines[-1]))
    assert set(summary) == {"minutes", "samples", "rss_growth_mb_per_h", "writer_rss_growth_mb_per_h",
                            "step_time_trend_us_per_h"}
    assert summary["samples"] == "3"


def test_the_step_bench_runs_only_the_lines_asked_and_names_them_when_one_does_not_exist(capsys):
    from flex_instrument_sim.apps.cli import BENCH_LINES, main
    assert main(["bench", "--only", "planar,nope"]) == 2
    printed = capsys.readouterr()
    assert printed.out == "" and printed.err == (f"flex-instrument-sim: bench --only: no line nope; the lines are "
                                                 f"{', '.join(BENCH_LINES)} (with --ros: the parts of `bench --ros`)\n")
    assert main(["bench", "--only", "sensors_and_link", "--seconds", "0.25"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 1 and lines[0].startswith("sensors_and_link outputs_off_us=")


def test_the_step_bench_prints_the_fastest_block_beside_the_mean_for_each_model():
    run = _bench("--elements", "3", "--spatial-elements", "3", "--seconds", "1")
    assert run.returncode == 0, run.stderr
    *lines, impairments = run.stdout.splitlines()
    # each size of each model, then the first planar size with friction along the tube and with a steered section
    assert [line.split(" step_us=")[0] for line in lines] == ["elements=3", "model=spatial elements=3",
                                                              "friction=along elements=3", "tube=steered elements=3"]
    # the cost of the sensors and the link: paired timings of a published step's outputs, off and on
    assert impairments.startswith("sensors_and_link ")
    costs = {key: float(value) for key, value in re.findall(r"(\w+)=([-\d.]+)", impairments)}
    assert set(costs) == {"outputs_off_us", "outputs_on_us", "added_us", "added_spread_us", "added_lossless_us"}
    assert costs["outputs_off_us"] > 0.0 and costs["outputs_on_us"] > 0.0 and costs["added_spread_us"] >= 0.0
    for line in lines:
        figures = {key: float(value) for key, value in re.findall(r"(\w+)=([\d.]+)", line)}
        assert set(figures) >= {"step_us", "rtf", "mean_step_us", "mean_rtf"}
        assert 0.0 < figures["step_us"] <= figures["mean_step_us"]   # the fastest of four 0.25 s blocks
        # dt = 1 ms, so rtf * step_us = 1000 up to the rounding of both to one decimal (3.95 us prints 4.0)
        rounding = 0.05 * (figures["rtf"] + figures["step_us"]) + 0.0025
        assert abs(figures["rtf"] * figures["step_us"] - 1e3) <= rounding
