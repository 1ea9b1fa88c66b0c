"""The `flex-instrument-sim` command: simulate a scenario offline, or time the physics step."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from .config import DEFAULT_SCENARIO, ConfigError, Scenario, load_scenario, merge, parse_override
from .physics import SineProfile, StepFailure


def _summary(scenario: Scenario, series) -> dict:
    from .analysis.metrics import hysteresis, peak

    magnitude = series.contact_force_magnitude_n()
    summary = {
        "scenario": scenario.name,
        "simulated_s": float(series["time_s"][-1]),
        "peak_drive_force_n": peak(series["drive_force_x_n"]),
        "peak_wall_force_n": peak(np.hypot(series["wall_force_x_n"], series["wall_force_y_n"])),
        "peak_node_force_n": {f"node_{2 * k + 1}_from_tip": peak(magnitude[:, -1 - k]) for k in range(min(4, magnitude.shape[1]))},
        "max_bending_stress_pa": peak(series["max_bending_stress_pa"]),
    }
    phases = scenario.drive.phases
    for index, phase in enumerate(phases):
        if isinstance(phase, SineProfile):
            start = scenario.drive.phase_start_s(index)
            window = (series["time_s"] >= start) & (series["time_s"] <= start + phase.duration_s + 1e-9)
            loop = hysteresis(series["time_s"][window], series["insertion_m"][window],
                              series["tip_arc_length_m"][window], 1.0 / phase.frequency_hz)
            summary["backlash_m"] = loop.backlash_m
            summary["lost_motion_m"] = loop.lost_motion_m
    return summary


def _figures(scenario: Scenario, series, out: Path) -> list[Path]:
    from .analysis import figures

    written = []
    name = scenario.name

    def target(stem: str) -> Path:
        written.append(out / f"{stem}.png")
        return written[-1]

    figures.node_paths(series, scenario.tube, target("node_paths"), f"{name}: distal node paths and forces")
    figures.distal_forces(series, target("distal_node_forces"), f"{name}: force at the distal nodes")
    figures.final_forces(series, scenario.tube, target("final_node_forces"), f"{name}: forces at the end")
    figures.wall_force(series, target("wall_force"), f"{name}: total wall force")
    for index, phase in enumerate(scenario.drive.phases):
        if isinstance(phase, SineProfile):
            start = scenario.drive.phase_start_s(index)
            window = series["time_s"] >= start
            t = series["time_s"][window]
            x_in = series["insertion_m"][window] - phase.centre_m
            x_out = series["tip_arc_length_m"][window] - series["tip_arc_length_m"][window][0]
            figures.hysteresis_loop(x_in, x_out, target("hysteresis"), f"{name}: motion hysteresis")
            v_out = np.gradient(series["tip_arc_length_m"][window], t)
            figures.velocities(t - start, series["drive_velocity_m_s"][window], v_out, target("velocities"), f"{name}: stick-slip")
    return written


def simulate(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from .simulation import run_scenario

    overrides: dict = {}
    for text in args.set or []:
        overrides = merge(overrides, parse_override(text))
    scenario = load_scenario(args.config, overrides or None)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    with tqdm(total=round(scenario.duration_s, 3), unit="sim s", desc=scenario.name, disable=args.quiet,
              bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.1f}/{total:.1f} sim s [{elapsed}<{remaining}]") as bar:
        started = time.perf_counter()
        series = run_scenario(scenario, progress=lambda t: bar.update(round(t - bar.n, 3)))
        wall = time.perf_counter() - started
    series.write_csv(out / "timeseries.csv")
    summary = _summary(scenario, series)
    summary["wall_time_s"] = wall
    summary["real_time_factor"] = summary["simulated_s"] / wall
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    written = _figures(scenario, series, out)
    print(json.dumps(summary, indent=2))
    print(f"wrote {out / 'timeseries.csv'}, {out / 'summary.json'} and {len(written)} figures to {out}")
    return 0


def bench(args: argparse.Namespace) -> int:
    """Time the step during insertion with contact and friction (dt = 1 ms)."""
    for n_elements in args.elements:
        scenario = load_scenario(DEFAULT_SCENARIO, {"instrument": {"elements": n_elements}, "friction": {"mu": 0.5}})
        model = scenario.build_model()
        dt = scenario.solver.time_step_s
        # Warm up into the arc (compiles the kernels, brings the wire into contact).
        steps_to_arc = int(25.0 / dt)
        for k in range(1, steps_to_arc + 1):
            model.step(scenario.drive.setpoint(k * dt), dt)
        count = int(args.seconds / dt)
        setpoints = [scenario.drive.setpoint(k * dt) for k in range(steps_to_arc + 1, steps_to_arc + count + 1)]
        started = time.perf_counter()
        for setpoint in setpoints:  # the step alone: the profile is evaluated beforehand
            model.step(setpoint, dt)
        wall = time.perf_counter() - started
        print(f"elements={n_elements} step_us={wall / count * 1e6:.1f} rtf={count * dt / wall:.1f}", flush=True)
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="flex-instrument-sim", description=__doc__)
    commands = parser.add_subparsers(dest="command", required=True)
    sim = commands.add_parser("simulate", help="run one scenario offline: CSV, summary.json and figures")
    sim.add_argument("config", nargs="?", default=DEFAULT_SCENARIO, help="scenario YAML (or a packaged name)")
    sim.add_argument("--out", required=True, help="output folder")
    sim.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a key, e.g. friction.mu=0.5")
    sim.add_argument("--quiet", action="store_true", help="no progress bar")
    sim.set_defaults(run=simulate)
    timing = commands.add_parser("bench", help="time the physics step during insertion with contact and friction")
    timing.add_argument("--elements", type=int, nargs="+", default=[10, 50, 100, 200])
    timing.add_argument("--seconds", type=float, default=5.0, help="simulated seconds timed per size")
    timing.set_defaults(run=bench)
    return parser


def main(argv: Optional[Sequence[str]] = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.run(args)
    except (ConfigError, StepFailure) as error:
        print(f"flex-instrument-sim: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
