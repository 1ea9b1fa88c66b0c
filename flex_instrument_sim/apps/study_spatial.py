"""`study spatial`: the spatial model's rotational hysteresis (the tip's roll against the drive's
for a rotation sine) against the friction coefficient and against the tube's curvature, with the
wire in tension lying on the wall of a 90 deg arc bent toward +Z. Figures, a table (CSV) and
report.md into the output folder; every case's own folder as `simulate` writes it.

Why tension and a large stroke: a wire pressed on the wall does not slide when it is turned, it
rolls up the wall until the wall force leans by atan(mu); only then does it slide and the friction
torque, about mu N r_o / sqrt(1 + mu^2) (N the wall force, r_o the wire's radius), wind it up. The
tension T of a tip load presses it on the arc's inner wall with N = T theta; rolling that far
takes the drive about atan(mu) (a - r_o) / r_o (a the wall's offset): 185 deg at mu = 0.5 in the
paper's tube, so the sine turns +-360 deg (at 0.1 Hz, within max_rotation_speed).
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Optional

from ..analysis import figures
from ..analysis.run_outputs import rotation_window
from ..core.config import Scenario, load_scenario
from .study import CaseResult, run_study_cases
from .sweep import Case

#: The friction coefficients (at REFERENCE_RADIUS_M) and arc radii (m, at REFERENCE_MU) studied.
MU_VALUES = (0.1, 0.3, 0.5)
ARC_RADII_M = (0.15, 0.3, 0.5)
REFERENCE_MU, REFERENCE_RADIUS_M = 0.5, 0.5
BASE_SCENARIO = "spatial_arc_rotation_mu05"


@dataclass(frozen=True)
class SpatialStudy:
    """The study's settings: elements of the wire, the rotation sine (deg, Hz, cycles; the last
    full cycle is measured), the tip load's tension (N, along the exit line, +Z), the hold before
    the sine (s) and the friction's regularisation c_v (s/m: a tanh of +-0.1 mm/s, below the
    wire's surface speed omega r_o of about 1 mm/s)."""

    elements: int = 10
    amplitude_deg: float = 360.0
    frequency_hz: float = 0.1
    cycles: float = 2.0
    tension_n: float = 0.2
    hold_s: float = 0.2
    regularisation_s_m: float = 1e4
    mu_values: tuple[float, ...] = MU_VALUES
    arc_radii_m: tuple[float, ...] = ARC_RADII_M

    def scenario(self, mu: float, arc_radius_m: float) -> Scenario:
        """The case of one mu and arc radius (m): the packaged rotation example's tube with that
        arc, settled fully inserted on the centre line under the tension."""
        return load_scenario(BASE_SCENARIO, {
            "name": case_id(mu, arc_radius_m),
            "description": f"rotation sine +-{self.amplitude_deg:g} deg, {self.frequency_hz:g} Hz, mu = {mu:g}, "
                           f"arc radius {arc_radius_m:g} m bent toward +Z, tension {self.tension_n:g} N",
            "instrument": {"elements": self.elements},
            "tube": {"segments": [{"line": {"length_m": 0.1}},
                                  {"arc": {"radius_m": arc_radius_m, "angle_deg": 90, "plane_deg": 90}},
                                  {"line": {"length_m": 0.3}}]},
            "friction": {"mu": mu, "regularisation_s_m": self.regularisation_s_m},
            "tip_load": {"force": {"force_n": [0.0, 0.0, self.tension_n]}},
            "initial": {"shape": "centre_line", "insertion_m": 1.0},
            "drive": {"profile": [{"hold": {"duration_s": self.hold_s}},
                                  {"rotation_sine": {"amplitude_deg": self.amplitude_deg,
                                                     "frequency_hz": self.frequency_hz, "cycles": self.cycles}}]},
        })

    def grid(self) -> list[tuple[float, float]]:
        """(mu, arc radius) of each case: mu varied at the reference radius, then the radius at the
        reference mu, each once."""
        pairs = [(mu, REFERENCE_RADIUS_M) for mu in self.mu_values]
        pairs += [(REFERENCE_MU, radius) for radius in sorted(self.arc_radii_m)]
        return list(dict.fromkeys(pairs))


def case_id(mu: float, arc_radius_m: float) -> str:
    return f"mu={mu:g}__arc_radius_m={arc_radius_m:g}"


def capstan_torque_nm(scenario: Scenario, tension_n: float) -> float:
    """The torque (N m) to spin a wire of tension T lying on the 90 deg arc: mu T theta r_o /
    sqrt(1 + mu^2) (it slides once the wall force leans by atan(mu))."""
    mu = scenario.friction.kinetic_coefficient
    return mu * tension_n * 0.5 * math.pi * scenario.instrument.section.radius_m / math.sqrt(1.0 + mu * mu)


def run_spatial_study(out: Path, study: SpatialStudy = SpatialStudy(), jobs: int = 1,
                      progress: Optional[Callable[[str, dict], None]] = None,
                      scheduler: Optional[str] = None) -> dict[str, CaseResult]:
    """Run the study's cases into out/<case_id>/ (as `study.run_cases` does the paper's)."""
    cases = [Case(case_id(mu, radius), study.scenario(mu, radius)) for mu, radius in study.grid()]
    return run_study_cases(cases, out, "spatial", jobs, progress, scheduler)


@dataclass(frozen=True)
class Row:
    """One case's numbers: mu, arc radius (m), rotational backlash and lost motion (deg) of the
    last cycle, peak drive torque and the capstan estimate (N m), peak wall force (N)."""

    case: str
    mu: float
    arc_radius_m: float
    rotational_backlash_deg: float
    rotational_lost_motion_deg: float
    peak_drive_torque_nm: float
    capstan_torque_nm: float
    peak_wall_force_n: float


def rows(results: dict[str, CaseResult], study: SpatialStudy) -> list[Row]:
    """The table, one Row per case in the grid's order."""
    table = []
    for mu, radius in study.grid():
        result = results[case_id(mu, radius)]
        s = result.summary
        table.append(Row(case_id(mu, radius), mu, radius, s["rotational_backlash_deg"], s["rotational_lost_motion_deg"],
                         s["peak_drive_torque_nm"], capstan_torque_nm(result.scenario, study.tension_n),
                         s["peak_wall_force_n"]))
    return table


def write_spatial_report(results: dict[str, CaseResult], out: Path, study: SpatialStudy = SpatialStudy()) -> Path:
    """rotational_hysteresis_mu.png, rotational_hysteresis_radius.png, spatial_study.csv and
    report.md in out; returns the report's path."""
    table = rows(results, study)
    fields = list(Row.__dataclass_fields__)
    with open(out / "spatial_study.csv", "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(fields)
        writer.writerows([[getattr(row, f) for f in fields] for row in table])
    drawn = []
    for file, label, chosen in (
            ("rotational_hysteresis_mu.png", "mu", [(f"mu = {mu:g}", mu, REFERENCE_RADIUS_M) for mu in study.mu_values]),
            ("rotational_hysteresis_radius.png", "arc radius",
             [(f"R = {radius:g} m", REFERENCE_MU, radius) for radius in study.arc_radii_m])):
        if not chosen:
            continue
        loops = []
        for name, mu, radius in chosen:
            result = results[case_id(mu, radius)]
            window = rotation_window(result.scenario, result.series)
            cycle = window.time_s >= window.time_s[-1] - 1.0 / study.frequency_hz
            loops.append((name, window.roll_in_rad[cycle], window.roll_out_rad[cycle] + _offset(window, cycle)))
        title = f"tip roll lag against input roll, by {label}"
        figures.hysteresis_loops(loops, out / file, title, figures.ROLL, lag=True)
        drawn.append((file, title))
    lines = ["# Rotational hysteresis of the spatial model", "",
             f"A rotation sine of +-{study.amplitude_deg:g} deg at {study.frequency_hz:g} Hz ({study.cycles:g} cycles, the "
             f"last measured) of a {study.elements}-element wire under {study.tension_n:g} N of tension in a 90 deg arc "
             "bent toward +Z (`flex-instrument-sim study spatial`). Backlash: the loop's width at its mid output.", "",
             "| mu | arc radius, m | rotational backlash, deg | lost motion, deg | peak drive torque, N m | "
             "capstan mu T theta r_o / sqrt(1 + mu^2), N m | peak wall force, N |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    lines += [f"| {r.mu:g} | {r.arc_radius_m:g} | {r.rotational_backlash_deg:.3g} | {r.rotational_lost_motion_deg:.3g} | "
              f"{r.peak_drive_torque_nm:.3g} | {r.capstan_torque_nm:.3g} | {r.peak_wall_force_n:.3g} |" for r in table]
    lines += [""] + [f"![{title}]({file})\n" for file, title in drawn]
    report = out / "report.md"
    report.write_text("\n".join(lines))
    return report


def _offset(window, cycle) -> float:
    """What centres the tip's roll on the input's over the measured cycle (rad): the tip's roll
    counts from where the sine started, the input's about the sine's centre."""
    return float((window.roll_in_rad[cycle] - window.roll_out_rad[cycle]).mean())

