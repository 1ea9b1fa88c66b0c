"""`study steering`: the paper's fine manipulation (10 mm, 1 Hz sine, stainless steel, mu 0.2) in
its arc case with the 90 deg arc made a bending section of the same length (0.785 m), held at
bend angles 0 to 180 deg: backlash and peak drive force against the bend angle. Figures, a table
(CSV) and report.md into the output folder; every case's own folder as `simulate` writes it.

At 90 deg the section is the paper's arc (radius 0.5 m): that case is `fine_arc_settled`'s run.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Optional

import numpy as np

from ..analysis import figures
from ..analysis.metrics import hysteresis
from ..analysis.run_outputs import sine_window
from ..core.config import Scenario, load_scenario
from .study import CaseResult, run_study_cases
from .sweep import Case

BASE_SCENARIO = "fine_arc_settled"
#: The paper's arc: 90 deg of radius 0.5 m between a 0.1 m entry and a 0.3 m exit straight.
SECTION_LENGTH_M = 0.5 * math.pi / 2
BEND_ANGLES_DEG = (0.0, 30.0, 60.0, 90.0, 120.0, 150.0, 180.0)
AMPLITUDE_M, FREQUENCY_HZ = 0.010, 1.0  #: the paper's fine-manipulation sine


@dataclass(frozen=True)
class SteeringStudy:
    """The study's settings: elements of the wire, the bend angles (deg, the section turning right
    toward -Y as the paper's arc), the sine's cycles (the last is measured) and mu."""

    elements: int = 10
    angles_deg: tuple[float, ...] = BEND_ANGLES_DEG
    cycles: float = 2.0
    mu: float = 0.2
    #: the steered run: bent from 0 to this angle (deg) over this many cycles of the sine
    steered_to_deg: float = 120.0
    steered_cycles: int = 6

    def scenario(self, angle_deg: float) -> Scenario:
        """The case of one bend angle (deg): fine_arc_settled with its arc a bending section at it."""
        return load_scenario(BASE_SCENARIO, {
            "name": case_id(angle_deg),
            "description": f"fine manipulation (10 mm, 1 Hz) through a {SECTION_LENGTH_M:.3f} m bending section held at "
                           f"{angle_deg:g} deg, mu = {self.mu:g}",
            "instrument": {"elements": self.elements},
            "tube": {"segments": [{"line": {"length_m": 0.1}},
                                  {"bending": {"length_m": SECTION_LENGTH_M, "angle_deg": -angle_deg}},
                                  {"line": {"length_m": 0.3}}]},
            "friction": {"mu": self.mu},
            "drive": {"profile": [{"sine": {"amplitude_m": AMPLITUDE_M, "frequency_hz": FREQUENCY_HZ,
                                            "cycles": self.cycles}}]},
        })


    def steered_scenario(self) -> Scenario:
        """The run that bends the section from 0 to steered_to_deg over steered_cycles cycles of
        the sine (the drive's sine going on throughout)."""
        duration = self.steered_cycles / FREQUENCY_HZ
        rate = 0.5 * math.pi * self.steered_to_deg / duration
        return load_scenario(BASE_SCENARIO, {
            "name": STEERED_CASE,
            "description": f"fine manipulation (10 mm, 1 Hz) while the bending section bends from 0 to "
                           f"{self.steered_to_deg:g} deg, mu = {self.mu:g}",
            "instrument": {"elements": self.elements},
            "tube": {"segments": [{"line": {"length_m": 0.1}},
                                  {"bending": {"length_m": SECTION_LENGTH_M, "angle_deg": 0.0,
                                               "max_rate_deg_s": max(90.0, rate)}},
                                  {"line": {"length_m": 0.3}}]},
            "tube_profile": [{"bend": {"angle_deg": -self.steered_to_deg, "duration_s": duration}}],
            "friction": {"mu": self.mu},
            "drive": {"profile": [{"sine": {"amplitude_m": AMPLITUDE_M, "frequency_hz": FREQUENCY_HZ,
                                            "cycles": self.steered_cycles}}]},
        })


#: The case id of the run that bends while the sine goes on.
STEERED_CASE = "steered"


def case_id(angle_deg: float) -> str:
    return f"bend_deg={angle_deg:g}"


def run_steering_study(out: Path, study: SteeringStudy = SteeringStudy(), jobs: int = 1,
                       progress: Optional[Callable[[str, dict], None]] = None,
                       scheduler: Optional[str] = None) -> dict[str, CaseResult]:
    """Run the study's cases into out/<case_id>/ (as `study.run_cases` does the paper's)."""
    cases = [Case(case_id(angle), study.scenario(angle)) for angle in study.angles_deg]
    cases.append(Case(STEERED_CASE, study.steered_scenario()))
    return run_study_cases(cases, out, "steering", jobs, progress, scheduler)


@dataclass(frozen=True)
class Cycle:
    """One cycle of the steered run: its number (1 first), the bend angle at its middle (deg),
    its backlash (mm) and its peak drive force (N)."""

    cycle: int
    bend_deg: float
    backlash_mm: float
    peak_drive_force_n: float


def steered_cycles(result: CaseResult) -> list[Cycle]:
    """The steered run cycle by cycle (each measured as the last cycle of the run up to its end)."""
    window = sine_window(result.scenario, result.series)
    series, period = result.series, 1.0 / FREQUENCY_HZ
    cycles = []
    for number in range(1, int(round(window.time_s[-1] / period)) + 1):
        upto = window.time_s <= number * period + 1e-9
        loop = hysteresis(window.time_s[upto], window.x_in_m[upto], window.x_out_m[upto], period)
        middle = np.argmin(np.abs(series["time_s"] - (number - 0.5) * period))
        within = (series["time_s"] > (number - 1) * period) & (series["time_s"] <= number * period + 1e-9)
        cycles.append(Cycle(number, -math.degrees(series["tube_bend_rad"][middle]), 1e3 * loop.backlash_m,
                            float(np.max(np.abs(series["drive_force_x_n"][within])))))
    return cycles


@dataclass(frozen=True)
class Row:
    """One case's numbers: bend angle (deg), the section's radius (m; inf straight), backlash and
    lost motion (mm), peak drive force and peak total wall force (N), all of the last cycle."""

    case: str
    bend_deg: float
    section_radius_m: float
    backlash_mm: float
    lost_motion_mm: float
    peak_drive_force_n: float
    peak_wall_force_n: float


def rows(results: dict[str, CaseResult], study: SteeringStudy) -> list[Row]:
    """The table, one Row per bend angle in the study's order."""
    table = []
    for angle in study.angles_deg:
        result = results[case_id(angle)]
        s, series = result.summary, result.series
        last = series["time_s"] >= series["time_s"][-1] - 1.0 / FREQUENCY_HZ  # the measured cycle: no start-up jolt
        wall = np.hypot(series["wall_force_x_n"][last], series["wall_force_y_n"][last])
        radius = SECTION_LENGTH_M / math.radians(angle) if angle else math.inf
        table.append(Row(case_id(angle), angle, radius, 1e3 * s["backlash_m"], 1e3 * s["lost_motion_m"],
                         float(np.max(np.abs(series["drive_force_x_n"][last]))), float(np.max(wall))))
    return table


def write_steering_report(results: dict[str, CaseResult], out: Path, study: SteeringStudy = SteeringStudy()) -> Path:
    """steering_against_bend.png, steering_loops.png, steering_study.csv, the steered run's
    steering_while_bending.png and .csv, and report.md in out; returns the report's path."""
    table = rows(results, study)
    fields = list(Row.__dataclass_fields__)
    with open(out / "steering_study.csv", "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(fields)
        writer.writerows([[getattr(row, f) for f in fields] for row in table])
    angles = np.array([row.bend_deg for row in table])
    figures.against(angles, [("backlash, mm", np.array([row.backlash_mm for row in table])),
                             ("peak drive force, N", np.array([row.peak_drive_force_n for row in table]))],
                    out / "steering_against_bend.png", "fine manipulation against the bend angle", "bend angle, deg")
    loops = []
    for angle in study.angles_deg:
        result = results[case_id(angle)]
        window = sine_window(result.scenario, result.series)
        loops.append((f"{angle:g} deg", window.x_in_m, window.x_out_m))
    figures.hysteresis_loops(loops, out / "steering_loops.png", "tip travel against insertion, by bend angle")
    steered = steered_cycles(results[STEERED_CASE])
    window = sine_window(results[STEERED_CASE].scenario, results[STEERED_CASE].series)
    period = 1.0 / FREQUENCY_HZ
    figures.hysteresis_loops(
        [(f"cycle {c.cycle} (bend {c.bend_deg:.0f} deg)", window.x_in_m[each], window.x_out_m[each])
         for c in steered for each in [(window.time_s > (c.cycle - 1) * period) & (window.time_s <= c.cycle * period + 1e-9)]],
        out / "steering_while_bending.png", f"bending 0 to {study.steered_to_deg:g} deg while the sine goes on")
    with open(out / "steering_while_bending.csv", "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(list(Cycle.__dataclass_fields__))
        writer.writerows([[getattr(c, f) for f in Cycle.__dataclass_fields__] for c in steered])
    lines = ["# Fine manipulation through a bending section held at angles", "",
             f"The paper's fine manipulation (x = {1e3 * AMPLITUDE_M:g} mm sin(2 pi {FREQUENCY_HZ:g} Hz t), {study.cycles:g} "
             "cycles, the last measured: its backlash, lost motion and peak forces) of a "
             f"{study.elements}-element stainless-steel wire, mu = {study.mu:g}, through a {SECTION_LENGTH_M:.3f} m bending "
             "section held at each angle (`flex-instrument-sim study steering`); at 90 deg it is the paper's arc. "
             "Backlash: the loop's width at its mid output.", "",
             "| bend, deg | section radius, m | backlash, mm | lost motion, mm | peak drive force, N | peak wall force, N |",
             "| --- | --- | --- | --- | --- | --- |"]
    lines += [f"| {r.bend_deg:g} | {r.section_radius_m:.3g} | {r.backlash_mm:.3g} | {r.lost_motion_mm:.3g} | "
              f"{r.peak_drive_force_n:.3g} | {r.peak_wall_force_n:.3g} |" for r in table]
    lines += ["", "![backlash and peak drive force against the bend angle](steering_against_bend.png)", "",
              "![tip travel against insertion, by bend angle](steering_loops.png)", "",
              f"## Bending from 0 to {study.steered_to_deg:g} deg while the sine goes on", "",
              f"The section bends along a half cosine over {study.steered_cycles} cycles of the same sine "
              "(`tube_profile: [{bend: ...}]`); each cycle's backlash:", "",
              "| cycle | bend at its middle, deg | backlash, mm | peak drive force, N |", "| --- | --- | --- | --- |"]
    lines += [f"| {c.cycle} | {c.bend_deg:.0f} | {c.backlash_mm:.3g} | {c.peak_drive_force_n:.3g} |" for c in steered]
    lines += ["", f"![bending 0 to {study.steered_to_deg:g} deg while the sine goes on](steering_while_bending.png)", ""]
    report = out / "report.md"
    report.write_text("\n".join(lines))
    return report
