"""The `flex-instrument-sim` command: offline simulation, the paper's study, sweeps and
identification, the ROS 2 plant and driver, recording, replay, re-simulation and reports, and the
benchmarks."""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Callable, Optional, Sequence

import numpy as np

from ..core.config import DEFAULT_SCENARIO, ConfigError, load_scenario, merge, nest, parse_override
from ..physics import StepFailure
from ..bag.reader import RecordingError
from ..core.process import split_ros_args
from .errors import BenchError, IdentifyError, SweepError


def simulate(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from ..analysis.run_outputs import write_run
    from ..core.simulation import run_scenario

    overrides: dict = {}
    for text in args.set or []:
        overrides = merge(overrides, parse_override(text))
    scenario = load_scenario(args.config, overrides or None)
    out = Path(args.out)
    with tqdm(total=round(scenario.duration_s, 3), unit="sim s", desc=scenario.name, disable=args.quiet,
              bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.1f}/{total:.1f} sim s [{elapsed}<{remaining}]") as bar:
        started = time.perf_counter()
        series = run_scenario(scenario, progress=lambda t: bar.update(round(t - bar.n, 3)))
        wall = time.perf_counter() - started
    simulated = float(series["time_s"][-1])
    summary = write_run(scenario, series, out, {"wall_time_s": wall, "real_time_factor": simulated / wall},
                        args.frames if args.animate else None)
    print(json.dumps(summary, indent=2))
    print(f"wrote timeseries.csv, summary.json and the figures{' (insertion.gif too)' if args.animate else ''} to {out}")
    return 0


def study(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from .study import PAPER_CASES, run_cases, write_report
    from .study_spatial import SpatialStudy, run_spatial_study, write_spatial_report
    from .study_steering import SteeringStudy, run_steering_study, write_steering_report

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    spatial, steering = SpatialStudy(), SteeringStudy()
    total = {"spatial": len(spatial.grid()), "steering": len(steering.angles_deg) + 1}.get(args.study, len(PAPER_CASES))
    if args.study != "paper" and args.until is not None:
        raise SystemExit(f"study {args.study}: --until is for the paper study (the loops need whole cycles)")
    with tqdm(total=total, unit="case", desc=f"{args.study} study", disable=args.quiet) as bar:
        def progress(name: str, summary: dict) -> None:
            bar.write(f"{name}: {summary['simulated_s']:.1f} sim s in {summary['wall_time_s']:.1f} s")
            bar.update(1)

        if args.study == "spatial":
            results = run_spatial_study(out, spatial, jobs=args.jobs, progress=progress, scheduler=args.scheduler)
        elif args.study == "steering":
            results = run_steering_study(out, steering, jobs=args.jobs, progress=progress, scheduler=args.scheduler)
        else:
            results = run_cases(out, jobs=args.jobs, until_s=args.until, progress=progress, scheduler=args.scheduler)
    if args.study == "spatial":
        report = write_spatial_report(results, out, spatial)
    elif args.study == "steering":
        report = write_steering_report(results, out, steering)
    else:
        report = write_report(results, out, cut_short_s=args.until)
    print(f"wrote {report}")
    return 0


def run_sweep(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from .sweep import CaseOutcome, run_cases
    from .sweep_results import write_results
    from .sweep_spec import load_spec

    spec = load_spec(args.spec)
    out = Path(args.out)
    with tqdm(total=len(spec.cases), unit="case", desc="sweep", disable=args.quiet) as bar:
        def progress(outcome: CaseOutcome) -> None:
            if outcome.error is not None:
                bar.write(f"{outcome.case.case_id}: failed: {outcome.error}")
            bar.update(1)

        outcomes = run_cases(spec.cases, out / "cases", scheduler=args.scheduler, workers=args.workers,
                             progress=progress)
    table, drawn = write_results(outcomes, out)
    failed = [outcome for outcome in outcomes if outcome.error is not None]
    skipped = sum(outcome.skipped for outcome in outcomes)
    print(f"{len(outcomes)} cases: {len(outcomes) - skipped} run, {skipped} already complete (not run again), "
          f"{len(failed)} failed")
    print(f"wrote {table}, {len(drawn)} figures (the metrics that vary) in {out / 'figures'} and one folder per "
          f"case in {out / 'cases'}")
    if failed:
        print(f"flex-instrument-sim: {len(failed)} of {len(outcomes)} cases failed: "
              + "; ".join(f"{o.case.case_id}: {o.error}" for o in failed), file=sys.stderr)
        return 1
    return 0


def run_identify(args: argparse.Namespace) -> int:
    from .identify import SMOOTHING_S, FitSettings, prepare, run_fit, write_outputs
    from .sweep import dask_client

    started = time.perf_counter()
    smoothing_s = SMOOTHING_S if args.smoothing is None else args.smoothing
    fit = prepare(Path(args.measured), args.config, args.fit, args.bounds or (), smoothing_s)
    budget = {"population_per_key": args.population, "generations": args.generations,
              "local_evaluations": args.local_evaluations}
    settings = FitSettings(**{name: value for name, value in budget.items() if value is not None})

    printed: dict = {}  # stage -> the best point last printed in it

    def progress(stage: str, count: int, best) -> None:
        """A line when a stage starts or finds a better point."""
        if args.quiet or (stage in printed and printed[stage] is best):
            return
        printed[stage] = best
        found = "none ran yet" if best is None else f"best residual {best.residual:.4g} (" + ", ".join(
            f"{key}={value:.6g}" for key, value in best.values.items()) + ")"
        print(f"{stage}: {count} simulated in this batch; {found}", file=sys.stderr, flush=True)

    with dask_client(args.scheduler, args.workers) as client:
        identified = run_fit(fit, client, settings, progress)
    out = Path(args.out)
    written = write_outputs(fit, identified, out, time.perf_counter() - started)
    print(f"residual {identified.best.residual:.4g} after {len(identified.evaluations)} simulations in "
          f"{identified.wall_time_s:.1f} s on {identified.workers} workers; wrote {', '.join(p.name for p in written)} "
          f"to {out}")
    print(json.dumps(identified.best.values))
    return 0


def _seconds(text: str) -> float:
    value = float(text)
    if not (math.isfinite(value) and value >= 0.0):
        raise argparse.ArgumentTypeError(f"{text} is not a duration in seconds (0 or more)")
    return value


def _positive(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value} is not a positive whole number")
    return value


def run_plant(args: argparse.Namespace) -> int:
    from ..ros.plant_node import main as plant_main

    return plant_main(["flex-instrument-sim plant", *args.ros_args])


def _forward(name: str, arguments: Sequence[str], ros_args: Sequence[str]) -> int:
    from importlib import import_module

    return import_module(f"flex_instrument_sim.ros.{FORWARDED[name]}").main([*arguments, *ros_args])


#: Commands whose arguments go to their own module's parser untouched.
FORWARDED = {"drive": "driver_node", "record": "record", "replay": "replay", "view": "view"}


def run_demo(args: argparse.Namespace) -> int:
    from .demo import run

    return run(Path(args.out), args.time_mode, frames=args.frames)


def run_resim(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from ..bag.reader import open_recording
    from ..bag.recording_process import RECORDING_METADATA_NAME
    from ..bag.resim import resimulate

    overrides: dict = {}
    for text in args.set or []:
        overrides = merge(overrides, parse_override(text))
    source = open_recording(args.recording)
    total = (source.end_ns - source.start_ns) * 1e-9
    with tqdm(total=round(total, 3), unit="sim s", disable=args.quiet, desc="resim",
              bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.1f}/{total:.1f} sim s [{elapsed}<{remaining}]") as bar:
        applied = resimulate(source, Path(args.out), args.config, overrides or None,
                             progress=lambda t: bar.update(round(min(t, total) - bar.n, 3)))
    print(f"re-simulated {total:.3f} s with {applied} commands into {args.out}")
    dropped = int(source.metadata.get(RECORDING_METADATA_NAME, {}).get("messages_dropped", "0"))
    if dropped:
        print(f"flex-instrument-sim resim: {args.recording} lost {dropped} messages while recording (a full buffer, "
              "diagnostics recording_drops): lost commands or parameter changes make the re-simulation differ",
              file=sys.stderr)
    return 0


def run_doctor(args: argparse.Namespace) -> int:
    from ..bag.doctor import diagnose, rewrite

    found = diagnose(Path(args.recording))
    print(found.describe())
    if args.rewrite:
        print(f"wrote {rewrite(found, Path(args.rewrite))} messages to {args.rewrite} (complete and indexed)")
        return 0
    if not found.complete:
        print(f"flex-instrument-sim: {args.recording} is cut off; `flex-instrument-sim doctor {args.recording} "
              "--rewrite FIXED.mcap` writes its readable part as a complete file", file=sys.stderr)
        return 1
    return 0


def run_report(args: argparse.Namespace) -> int:
    from ..analysis.report import report
    from ..bag.reader import open_recording

    done = report(open_recording(args.recording), Path(args.out), args.shape_times, args.frames if args.animate else None)
    summary, lines = done.summary, list(done.lines)
    if done.wrote_anything:
        print(json.dumps({k: v for k, v in summary.items() if k not in ("messages", "skipped")}, indent=2))
        lines.append(f"wrote {len(summary['figures'])} figures, {len(summary['csv'])} CSV files and summary.json to {args.out}")
    print("\n".join(lines))
    if done.problem is not None:
        print(f"flex-instrument-sim: {done.problem}", file=sys.stderr)
    return 0 if done.wrote_anything else 2


def run_fit_hysteresis(args: argparse.Namespace) -> int:
    from ..analysis.hysteresis_fit import FitError
    from ..analysis.hysteresis_source import SourceError
    from ..core.plant import CommandRefused
    from .fit_hysteresis import run, summary_line

    overrides: dict = {}
    for text in args.set or []:
        overrides = merge(overrides, parse_override(text))
    try:
        result = run(args.source, args.model, Path(args.out), overrides or None, args.plant)
    except (SourceError, FitError, CommandRefused) as error:
        print(f"flex-instrument-sim: {error}", file=sys.stderr)
        return 2
    print(summary_line(result))
    return 0


def gym_example(args: argparse.Namespace) -> int:
    """The learning environments' worked example: a proportional controller and a random policy on ReachTip-v0."""
    from .gym_example import run as run_example

    if args.episodes < 1:
        print(f"flex-instrument-sim: --episodes {args.episodes}: must be at least 1", file=sys.stderr)
        return 2
    run_example(args.episodes, args.seed, args.gain)
    return 0


def bench(args: argparse.Namespace) -> int:
    """Time the step during insertion with contact and friction (dt = 1 ms), or the ROS node."""
    if args.soak is not None:
        from .soak import soak

        return soak(args.soak, args.soak_sample_s)
    if args.ros:
        from .bench import run

        return run(args.seconds or 60.0, args.only.split(",") if args.only else None)
    if args.gym:
        from .gym_bench import run as run_gym

        return run_gym(args.seconds or 5.0)
    seconds = args.seconds or 5.0
    only = args.only.split(",") if args.only else list(BENCH_LINES)
    unknown = [name for name in only if name not in BENCH_LINES]
    if unknown:
        raise BenchError(f"bench --only: no line {', '.join(unknown)}; the lines are {', '.join(BENCH_LINES)} "
                         "(with --ros: the parts of `bench --ros`)")

    def timed(label: str, model_name: str, n_elements: int, overrides: Optional[dict] = None) -> None:
        step_us, rtf, mean_step_us, mean_rtf = _time_steps(model_name, n_elements, seconds, overrides)
        print(f"{label}elements={n_elements} step_us={step_us:.1f} rtf={rtf:.1f} mean_step_us={mean_step_us:.1f} "
              f"mean_rtf={mean_rtf:.1f}", flush=True)

    for model_name, sizes in (("planar", args.elements), ("spatial", args.spatial_elements)):
        if model_name in only:
            for n_elements in sizes:
                timed("" if model_name == "planar" else f"model={model_name} ", model_name, n_elements)
    # Beside the first planar size's line (10 elements by default): the same with the friction varying along
    # the tube (mu 0.4 in the exit straight, which the timed insertion does not reach, so that the motion is
    # the same): the cost of the lookup; and with the arc a bending section steered (+-10 deg at 0.5 Hz about
    # -90 deg) while timed: the cost of a steerable section against the fixed tube, timed in blocks
    # alternating with the fixed tube's (added_pct: the median of the pairs' ratios).
    if args.elements and "friction_along" in only:
        timed("friction=along ", "planar", args.elements[0], nest("tube.segments[2].line.friction.mu", 0.4))
    if args.elements and "tube_steered" in only:
        n_elements = args.elements[0]
        steered, fixed = _time_steps("planar", n_elements, seconds, STEERED_BENCH, paired_with={})
        print(f"tube=steered elements={n_elements} step_us={steered[0]:.1f} rtf={steered[1]:.1f} "
              f"mean_step_us={steered[2]:.1f} mean_rtf={steered[3]:.1f} fixed_step_us={fixed[0]:.1f} "
              f"added_pct={fixed[4]:.1f}", flush=True)
    if "sensors_and_link" in only:
        off_us, on_us, added_us, spread_us, lossless_us = _time_impairments(max(10, round(40 * seconds)))
        print(f"sensors_and_link outputs_off_us={off_us:.1f} outputs_on_us={on_us:.1f} added_us={added_us:.2f} "
              f"added_spread_us={spread_us:.2f} added_lossless_us={lossless_us:.2f}", flush=True)
    return 0


#: The lines of the offline `bench`, for --only: the planar model's step at each --elements, the
#: spatial model's at each --spatial-elements, the first planar size with friction along the tube
#: and with a steered section, and the cost of the sensors and the link.
BENCH_LINES = ("planar", "spatial", "friction_along", "tube_steered", "sensors_and_link")


#: bench's sensors_and_link line: every sensor and both directions of the link on (the values of
#: doc/sensors-and-link.md's example).
BENCH_IMPAIRMENTS = {
    "sensors": {"seed": 7, "joint_position": {"noise_std": 2e-6, "quantization": 1e-6, "range": [-0.1, 1.2]},
                "joint_velocity": {"noise_std": 1e-4},
                "joint_effort": {"noise_std": 1e-4, "bias": 2e-4, "drift_std": 1e-5, "latency_s": 0.002},
                "tip_position": {"noise_std": 5e-5, "latency_s": 0.03}, "tip_orientation": {"noise_std": 0.002},
                "wrench": {"force_noise_std": 1e-4, "torque_noise_std": 1e-6}},
    "link": {"commands": {"delay_s": 0.05, "jitter_s": 0.005, "loss": 0.01,
                          "burst_loss": {"enter": 0.001, "exit": 0.5}},
             "outputs": {"delay_s": 0.02, "jitter_s": 0.002, "loss": 0.1, "burst_loss": {"enter": 0.01, "exit": 0.5}}},
}


#: The link's losses taken out of BENCH_IMPAIRMENTS (sensors_and_link's added_lossless_us): the
#: cost of the sensors and the link when every message arrives (a lost output is not serialized).
BENCH_LOSSLESS = {"link": {direction: {"loss": 0.0, "burst_loss": {"enter": 0.0}} for direction in ("commands", "outputs")}}


def _time_impairments(pairs: int = 200, periods: int = 100) -> tuple[float, float, float, float, float]:
    """(us per published step of its outputs with everything off, with every sensor and both
    directions of the link on, the median of the paired differences, their interquartile range,
    and the median of the paired differences with nothing lost): `pairs` alternating blocks of
    `periods` publish periods (100 Hz) each (off, on, on without losses), in this process. Off:
    every periodic output serialized from the step's outputs, as the loop does when each has a
    subscriber; on: the same outputs measured, put in flight and serialized when they arrive, and
    one command sent through the command link and taken when due."""
    from dataclasses import replace

    from ..interface.impairments import Impairments, impaired_outputs
    from ..interface.table import OutputEncoder, port

    scenario = load_scenario(DEFAULT_SCENARIO, BENCH_IMPAIRMENTS)
    model = scenario.build_model()
    outputs = impaired_outputs(scenario.spatial)
    velocity_cmd = port("velocity_cmd")
    command = velocity_cmd.layout(0).encode([0.01])
    encoder = OutputEncoder(scenario.instrument.n_nodes, scenario.spatial)
    period_s = 0.01
    impaired = Impairments(scenario, 1e-3, period_s)
    lossless = Impairments(load_scenario(DEFAULT_SCENARIO, merge(BENCH_IMPAIRMENTS, BENCH_LOSSLESS)), 1e-3, period_s)
    first = model.output()
    outs = [replace(first, time_s=k * period_s) for k in range(pairs * periods + 1)]

    def off(block: int) -> float:
        started = time.perf_counter()
        for out in outs[block * periods:(block + 1) * periods]:
            for output in outputs:
                encoder.encode(output, out)
        return time.perf_counter() - started

    def on(block: int, impairments: Impairments) -> float:
        started = time.perf_counter()
        for out in outs[block * periods:(block + 1) * periods]:
            now_s = out.time_s
            impairments.send(now_s, velocity_cmd, command)
            impairments.commands_due(now_s)
            impairments.capture(out)
            for output, values, stamp_s in impairments.outputs_due(now_s):
                encoder.encode_values(output, values, stamp_s)
        return time.perf_counter() - started

    off(0), on(0, impaired), on(0, lossless)  # warm up
    timings = np.array([(off(block), on(block, impaired), on(block, lossless)) for block in range(pairs)]) / periods * 1e6
    added = timings[:, 1] - timings[:, 0]
    low, high = np.percentile(added, [25, 75])
    return (float(np.median(timings[:, 0])), float(np.median(timings[:, 1])), float(np.median(added)), float(high - low),
            float(np.median(timings[:, 2] - timings[:, 0])))


#: Simulated seconds per timed block of `_time_steps`.
BLOCK_S = 0.25
#: Blocks per BLOCK_S of a paired timing: short blocks, so that other load falls on both of a pair.
PAIRED_SPLIT = 5

#: bench's tube=steered line: the default case's arc a bending section of its length, held while the
#: wire goes in, then steered +-10 deg at 0.5 Hz about -90 deg while timed.
STEERED_BENCH = {"tube": {"segments": [{"line": {"length_m": 0.1}},
                                       {"bending": {"length_m": 0.25 * math.pi, "angle_deg": -90.0}},
                                       {"line": {"length_m": 0.3}}]},
                 "tube_profile": [{"hold": {"duration_s": 25.0}},
                                  {"bend_sine": {"amplitude_deg": 10.0, "frequency_hz": 0.5, "cycles": 1000}}]}


def _block_stepper(model_name: str, n_elements: int, seconds: float, extra_overrides: Optional[dict],
                   per_block: int) -> tuple[Callable[[int], float], int, float]:
    """(run, blocks, dt): run(block) steps block `block` of per_block steps of the default case's
    model (instrument.model model_name) with n_elements and mu = 0.5 (then extra_overrides; a
    tube_profile among them steers the bending section each step) and returns its seconds; the
    blocks cover `seconds` of insertion into the arc at dt = 1 ms, after 25 s of it untimed."""
    overrides = merge({"instrument": {"elements": n_elements, "model": model_name}, "friction": {"mu": 0.5}},
                      extra_overrides or {})
    scenario = load_scenario(DEFAULT_SCENARIO, overrides)
    model = scenario.build_model()
    dt = scenario.solver.time_step_s
    steer = scenario.tube_profile
    # Warm up into the arc (compiles the kernels, brings the wire into contact).
    steps_to_arc = int(25.0 / dt)
    for k in range(1, steps_to_arc + 1):
        model.step(scenario.drive.setpoint(k * dt), dt)
    blocks = max(1, int(round(seconds / (per_block * dt))))
    timed = range(steps_to_arc + 1, steps_to_arc + blocks * per_block + 1)
    setpoints = [scenario.drive.setpoint(k * dt) for k in timed]
    bends = [steer.at(k * dt) for k in timed] if steer is not None else []

    def run(block: int) -> float:
        chosen = slice(block * per_block, (block + 1) * per_block)
        started = time.perf_counter()
        if steer is None:
            for setpoint in setpoints[chosen]:  # the profile is evaluated beforehand
                model.step(setpoint, dt)
        else:
            for setpoint, bend in zip(setpoints[chosen], bends[chosen]):
                model.set_bend(*bend)
                model.step(setpoint, dt)
        return time.perf_counter() - started

    return run, blocks, dt


def _time_steps(model_name: str, n_elements: int, seconds: float, extra_overrides: Optional[dict] = None,
                paired_with: Optional[dict] = None):
    """(step time in us, real-time factor, mean step time in us, mean real-time factor) of
    _block_stepper's steps. The step time is that of the fastest block of BLOCK_S: this machine
    runs the same steps at two speeds for seconds at a time (doc/speed.md), and, as Python's timeit
    says of its repeats, the fastest is the code's and the rest other load's.

    paired_with (overrides of a second model): both timed in alternating blocks of BLOCK_S /
    PAIRED_SPLIT (the fastest of those); returns the four figures of each, the second's followed by
    the median over the pairs of how much longer (%) the first's block took than the second's."""
    per_block = int(round(BLOCK_S / 1e-3))
    if paired_with is None:
        run, blocks, dt = _block_stepper(model_name, n_elements, seconds, extra_overrides, per_block)
        return _step_figures(np.array([run(block) for block in range(blocks)]), dt, per_block)
    per_block //= PAIRED_SPLIT
    (run_a, blocks, dt), (run_b, _, _) = [_block_stepper(model_name, n_elements, seconds, overrides, per_block)
                                          for overrides in (extra_overrides, paired_with)]
    pairs = np.array([(run_a(block), run_b(block)) for block in range(blocks)])
    added_pct = 100.0 * (float(np.median(pairs[:, 0] / pairs[:, 1])) - 1.0)
    return _step_figures(pairs[:, 0], dt, per_block), (*_step_figures(pairs[:, 1], dt, per_block), added_pct)


def _step_figures(block_s: np.ndarray, dt: float, per_block: int) -> tuple[float, float, float, float]:
    """(fastest step us, its real-time factor, mean step us, mean real-time factor) of timed
    blocks (s) of per_block steps of dt (s)."""
    fastest, mean = float(block_s.min()) / per_block, float(block_s.mean()) / per_block
    return fastest * 1e6, dt / fastest, mean * 1e6, dt / mean


def _frame_count(text: str) -> int:
    from ..analysis.animation import MAX_FRAMES

    value = int(text)
    if not 1 <= value <= MAX_FRAMES:
        raise argparse.ArgumentTypeError(f"{value} frames: an animation has 1 to {MAX_FRAMES}")
    return value


def _animation_options(command: argparse.ArgumentParser, always: bool = False) -> None:
    """--animate (unless always) and --frames N: the run's insertion.gif."""
    if not always:
        command.add_argument("--animate", action="store_true", help="also write insertion.gif: the instrument in "
                             "the tube over the run, the wall forces as arrows")
    command.add_argument("--frames", type=_frame_count, default=100, metavar="N",
                         help="frames of insertion.gif (default 100, at most 200)")


def _cluster_options(command: argparse.ArgumentParser, workers_default: str) -> None:
    """--scheduler ADDRESS or --workers N: where the command's Dask tasks run."""
    where = command.add_mutually_exclusive_group()
    where.add_argument("--scheduler", metavar="ADDRESS", help="run on this Dask scheduler (tcp://HOST:PORT) instead "
                       "of an embedded LocalCluster")
    where.add_argument("--workers", type=_positive, metavar="N",
                       help=f"worker processes of the embedded LocalCluster {workers_default}")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="flex-instrument-sim", description=__doc__)
    commands = parser.add_subparsers(dest="command", required=True)
    sim = commands.add_parser("simulate", help="run one scenario offline: CSV, summary.json and figures")
    sim.add_argument("config", nargs="?", default=DEFAULT_SCENARIO, help="scenario YAML (or a packaged name)")
    sim.add_argument("--out", required=True, help="output folder")
    sim.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a key, e.g. friction.mu=0.5")
    sim.add_argument("--quiet", action="store_true", help="no progress bar")
    _animation_options(sim)
    sim.set_defaults(run=simulate)
    paper = commands.add_parser("study", help="run a whole study and write its report")
    paper.add_argument("study", choices=["paper", "spatial", "steering"], help="which study: the paper's ten cases, "
                       "the spatial model's rotational hysteresis against mu and the arc's radius, or fine manipulation "
                       "through a bending section held at angles 0 to 180 deg")
    paper.add_argument("--out", required=True, help="output folder (report.md, figures, one folder per case)")
    where = paper.add_mutually_exclusive_group()
    where.add_argument("--jobs", type=_positive, default=os.cpu_count() or 1,
                       help="worker processes of the embedded Dask cluster (default: the CPU count)")
    where.add_argument("--scheduler", metavar="ADDRESS", help="run the cases on this Dask scheduler (tcp://HOST:PORT)")
    paper.add_argument("--until", type=float, metavar="SECONDS", help="cut every run short at this simulated time (a quick look)")
    paper.add_argument("--quiet", action="store_true", help="no progress bar")
    paper.set_defaults(run=study)
    sweep = commands.add_parser("sweep", help="run a grid or list of cases on Dask: results.csv, figures, a folder "
                                "per case; cases already complete are not run again")
    sweep.add_argument("spec", metavar="SPEC", help="sweep file (YAML: base, grid or cases, until_s) or a packaged "
                       "sweep's name")
    sweep.add_argument("--out", required=True, help="output folder (results.csv, figures/, cases/<case_id>/); "
                       "a Dask cluster's workers must see it at the same path")
    _cluster_options(sweep, "(default: the CPU count, at most one per case to run)")
    sweep.add_argument("--quiet", action="store_true", help="no progress bar")
    sweep.set_defaults(run=run_sweep)
    ident = commands.add_parser("identify", help="fit config keys so that the base scenario, driven by a measured "
                                "insertion, reproduces the measured drive force and tip travel (on Dask)")
    ident.add_argument("measured", metavar="MEASURED", help="an MCAP recording (joint_states, tip/pose) or a CSV file "
                       "(time_s, insertion_m, and drive_force_n and/or tip_travel_m; or simulate's timeseries.csv)")
    ident.add_argument("--config", required=True, metavar="BASE", help="the base scenario (YAML or a packaged name); "
                       "it should start the way the measured run did (initial.shape)")
    ident.add_argument("--fit", required=True, nargs="+", metavar="KEY", help="dotted keys to fit, e.g. friction.mu "
                       "contact.stiffness_n_m")
    ident.add_argument("--bounds", nargs="+", metavar="KEY=LO,HI", help="bounds of a key (needed for a key without "
                       "default bounds), e.g. friction.mu=0.1,0.6")
    ident.add_argument("--out", required=True, help="output folder (identified.json, identified.yaml, "
                       "evaluations.csv, measured_vs_fitted.png)")
    _cluster_options(ident, "(default: the CPU count)")
    ident.add_argument("--smoothing", type=_seconds, metavar="SECONDS", help="average the outputs over this window "
                       "before comparing (default 0.05; 0: as they are)")
    ident.add_argument("--population", type=_positive, metavar="N", help="differential evolution's population per "
                       "key (default 8)")
    ident.add_argument("--generations", type=_positive, metavar="N", help="differential evolution's generations "
                       "after the first (default 3)")
    ident.add_argument("--local-evaluations", type=_positive, metavar="N", help="simulations of the local stage "
                       "(Nelder-Mead; default 40)")
    ident.add_argument("--quiet", action="store_true", help="no progress lines")
    ident.set_defaults(run=run_identify)
    plant = commands.add_parser("plant", help="run the ROS 2 plant node: "
                                "flex-instrument-sim plant [--ros-args -p name:=value ...]")
    plant.set_defaults(run=run_plant)
    # Listed for --help only: main() hands their arguments to their own parsers.
    for name, summary in (
            ("drive", "publish the paper's command profiles to a running plant: drive [--rate-hz HZ] insertion|sine "
                      "[--help]"),
            ("record", "record topics of a running ROS graph to MCAP: record OUT.mcap [TOPIC ...] [--all]"),
            ("replay", "publish a recording on its topics: replay IN.mcap [--rate R] [--loop] [--topics ...] "
                       "[--start S] [--end S] [--clock]"),
            ("view", "serve a running plant's topics to the Foxglove app (Foxglove WebSocket): view [--namespace NS] "
                     "[--host 127.0.0.1] [--port 8765]")):
        commands.add_parser(name, help=summary, add_help=False)
    resim = commands.add_parser("resim", help="feed a recording's commands into a fresh plant and record the result")
    resim.add_argument("recording", help="an MCAP file the plant recorded")
    resim.add_argument("--config", help="scenario YAML (default: the one recorded)")
    resim.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a key, e.g. friction.mu=0.5")
    resim.add_argument("--out", required=True, help="the MCAP file to write")
    resim.add_argument("--quiet", action="store_true", help="no progress bar")
    resim.set_defaults(run=run_resim)
    doctor = commands.add_parser("doctor", help="say what is readable in a cut-off MCAP file; --rewrite a complete copy")
    doctor.add_argument("recording")
    doctor.add_argument("--rewrite", metavar="OUT.mcap", help="write the readable part as a complete, indexed file")
    doctor.set_defaults(run=run_doctor)
    report = commands.add_parser("report", help="figures, one CSV per topic and summary.json from a recording")
    report.add_argument("recording")
    report.add_argument("--out", required=True, help="output folder")
    report.add_argument("--shape-times", type=float, nargs="+", metavar="S", help="times (s) of the shape figure")
    _animation_options(report)
    report.set_defaults(run=run_report)
    demo = commands.add_parser("demo", help="plant and driver together on the packaged default, recorded and reported")
    demo.add_argument("--out", required=True, help="output folder (run.mcap, insertion.gif, report/)")
    demo.add_argument("--time-mode", choices=["lockstep", "fast", "realtime"], default="lockstep",
                      help="lockstep: the plant waits for the driver's command each period (as fast as both go); "
                           "fast: the plant runs ahead of the driver; realtime: the insertion's 101 s")
    _animation_options(demo, always=True)
    demo.set_defaults(run=run_demo)
    hyst = commands.add_parser("fit-hysteresis", help="fit an input-to-tip-travel hysteresis model and its inverse "
                               "(feed-forward compensation); test both on held-out motions of the plant")
    hyst.add_argument("source", metavar="SOURCE", help="an MCAP recording of the plant, a simulate output folder or its "
                      "timeseries.csv, or a scenario (file or packaged name, simulated first)")
    hyst.add_argument("--model", required=True, choices=["backlash", "prandtl-ishlinskii", "bouc-wen"])
    hyst.add_argument("--out", required=True, help="output folder (hysteresis.json, fit.png, held_out.png)")
    hyst.add_argument("--plant", metavar="SCENARIO", help="the scenario of the held-out runs (default: SOURCE's own: "
                      "the one simulated, recorded, or named in summary.json)")
    hyst.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a key of the scenarios loaded by "
                      "name (a scenario SOURCE, --plant, the one summary.json names), e.g. friction.mu=0.5")
    hyst.set_defaults(run=run_fit_hysteresis)
    example = commands.add_parser("gym-example", help="a proportional controller and a random policy on the learning "
                                  "environment ReachTip-v0: success rate and mean time to target")
    example.add_argument("--episodes", type=int, default=100, help="episodes per policy (default 100)")
    example.add_argument("--seed", type=int, default=0, help="episode i is seeded SEED + i (default 0)")
    example.add_argument("--gain", type=float, default=30.0, help="the proportional controller's gain, m/s of speed "
                         "command per m of tip error (default 30)")
    example.set_defaults(run=gym_example)
    timing = commands.add_parser("bench", help="time the physics step during insertion with contact and friction")
    timing.add_argument("--elements", type=int, nargs="+", default=[10, 50, 100, 200])
    timing.add_argument("--spatial-elements", type=int, nargs="*", default=[10, 50],
                        help="sizes of the spatial model timed after the planar ones (model=spatial lines)")
    timing.add_argument("--seconds", type=float, help="simulated seconds timed per size (default 5), or with --ros "
                        "the wall seconds of the realtime run (default 60), with --gym per environment (default 5)")
    timing.add_argument("--ros", action="store_true", help="time the plant node: realtime deadline misses, "
                        "command latency, fast-mode real-time factor")
    timing.add_argument("--gym", action="store_true", help="env-steps per second of the learning environments: one "
                        "env, SyncVectorEnv of 16, batched 16 and 64 (--seconds of wall time each, default 5)")
    timing.add_argument("--only", metavar="NAME[,NAME]", help="only these lines (planar, spatial, friction_along, "
                        "tube_steered, sensors_and_link), or with --ros these parts (e.g. "
                        "realtime,realtime_recording,pacing_baseline); a wrong name is answered with the list")
    timing.add_argument("--soak", type=float, metavar="MINUTES", help="run the plant in realtime at 1 kHz with "
                        "recording and a 1 kHz controller for MINUTES: its memory and step time each minute, and "
                        "their growth per hour")
    timing.add_argument("--soak-sample-s", type=float, default=60.0, help=argparse.SUPPRESS)
    timing.set_defaults(run=bench)
    return parser


def main(argv: Optional[Sequence[str]] = None) -> int:
    # ROS arguments (--ros-args -p name:=value -r __ns:=/ns ...) go to rclpy untouched.
    own, ros_args = split_ros_args(sys.argv[1:] if argv is None else argv)
    if own and own[0] in FORWARDED:  # their own parsers read every option, wherever it stands
        return _forward(own[0], own[1:], ros_args)
    args = build_parser().parse_args(own)
    args.ros_args = ros_args
    try:
        return args.run(args)
    except (ConfigError, StepFailure, RecordingError, SweepError, IdentifyError, BenchError) as error:
        print(f"flex-instrument-sim: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
