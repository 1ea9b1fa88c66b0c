"""The paper's study: all of its cases, run offline, and a Markdown report with Figs. 7 to 18
redrawn from this model beside the magnitudes the paper shows (MODEL.md §7)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Optional

import numpy as np

from ..analysis import figures
from ..analysis.run_outputs import sine_window
from ..core.config import Scenario, load_scenario
from ..core.simulation import TimeSeries
from . import sweep
from .errors import SweepError
from .sweep import Case, CaseOutcome

#: The paper's cases (packaged configs), in the order the report uses them.
PAPER_CASES = (
    "insertion_arc_mu0",
    "insertion_arc_mu05",
    "insertion_bezier_mu0",
    "fine_arc_mu02",
    "fine_bezier_mu02",
    "fine_bezier_mu05",
    "fine_bezier_mu10",
    "fine_ss_mu05",
    "fine_kevlar_mu05",
    "fine_nylon_mu05",
)


@dataclass
class CaseResult:
    scenario: Scenario
    series: TimeSeries
    summary: dict


def run_cases(
    out: Path, jobs: int = 1, until_s: Optional[float] = None, progress: Optional[Callable[[str, dict], None]] = None,
    scheduler: Optional[str] = None,
) -> dict[str, CaseResult]:
    """Run every paper case into out/<case>/ through the sweep engine: on an embedded LocalCluster
    of `jobs` worker processes, or on the Dask scheduler at `scheduler`; until_s cuts each run
    short (for a quick look; the report then says so). progress(case, summary) after each. Every
    case runs again (no resuming: the report needs each time series). Raises SweepError naming
    the cases that failed, once all have finished."""
    cases = [Case(name, load_scenario(f"{name}.yaml"), until_s=until_s) for name in PAPER_CASES]
    return run_study_cases(cases, out, "paper", jobs, progress, scheduler)


def run_study_cases(cases: list[Case], out: Path, study: str, jobs: int = 1,
                    progress: Optional[Callable[[str, dict], None]] = None,
                    scheduler: Optional[str] = None) -> dict[str, CaseResult]:
    """Run a study's cases into out/<case_id>/ as `run_cases` does (SweepError naming the
    failed cases of `study`); returns each case's result by its id, in order."""

    def done(outcome: CaseOutcome) -> None:
        if progress is not None and outcome.summary is not None:
            progress(outcome.case.case_id, outcome.summary)

    outcomes = sweep.run_cases(cases, out, scheduler=scheduler, workers=jobs, resume=False, keep_series=True,
                               progress=done)
    failed = [outcome for outcome in outcomes if outcome.error is not None]
    if failed:
        raise SweepError(f"{len(failed)} of {len(outcomes)} {study} cases failed: "
                         + "; ".join(f"{o.case.case_id}: {o.error}" for o in failed))
    return {o.case.case_id: CaseResult(o.case.scenario, o.series, o.summary) for o in outcomes}


def _paper_figures(results: dict[str, CaseResult], out: Path) -> list[tuple[str, str]]:
    """Draw Figs. 7-18 into out; returns (file name, caption) per figure drawn."""
    drawn: list[tuple[str, str]] = []

    def case(name: str) -> CaseResult:
        return results[name]

    def add(file: str, caption: str) -> Path:
        drawn.append((file, caption))
        return out / file

    arc, arc_mu05, bezier = case("insertion_arc_mu0"), case("insertion_arc_mu05"), case("insertion_bezier_mu0")
    figures.node_paths(
        arc.series,
        arc.scenario.tube,
        add("fig07_arc_node_paths.png", "Fig. 7: paths of the two distal nodes and their wall forces, 90 deg arc, mu = 0"),
        "Fig. 7: arc, mu = 0",
    )
    figures.distal_forces(
        arc.series,
        add("fig08_arc_distal_forces.png", "Fig. 8: force magnitude at the four distal nodes, arc, mu = 0"),
        "Fig. 8: arc, mu = 0",
    )
    figures.node_paths(
        bezier.series,
        bezier.scenario.tube,
        add("fig09_bezier_node_paths.png", "Fig. 9: distal node paths and forces, Bezier tube, mu = 0"),
        "Fig. 9: Bezier, mu = 0",
    )
    figures.distal_forces(
        bezier.series,
        add("fig10_bezier_distal_forces.png", "Fig. 10: force at the four distal nodes, Bezier tube, mu = 0"),
        "Fig. 10: Bezier, mu = 0",
    )
    figures.final_forces(
        bezier.series,
        bezier.scenario.tube,
        add("fig11_bezier_final_forces.png", "Fig. 11: force at every node after full insertion, Bezier tube"),
        "Fig. 11: Bezier, full insertion",
    )
    figures.wall_force(
        arc.series, add("fig12_arc_wall_force_mu0.png", "Fig. 12: total wall force, arc, mu = 0"), "Fig. 12: arc, mu = 0"
    )
    figures.wall_force(
        arc_mu05.series,
        add("fig13_arc_wall_force_mu05.png", "Fig. 13: total wall force, arc, mu = 0.5"),
        "Fig. 13: arc, mu = 0.5",
    )
    figures.wall_force(
        bezier.series,
        add("fig14_bezier_wall_force_mu0.png", "Fig. 14: total wall force, Bezier tube, mu = 0"),
        "Fig. 14: Bezier, mu = 0",
    )
    fine = sine_window(case("fine_arc_mu02").scenario, case("fine_arc_mu02").series)
    if fine is not None:
        figures.hysteresis_loops(
            [("mu = 0.2", fine.x_in_m, fine.x_out_m)],
            add("fig15_arc_hysteresis.png", "Fig. 15: tip travel against input displacement, arc, mu = 0.2"),
            "Fig. 15: arc, mu = 0.2",
        )
        figures.velocities(
            fine.time_s,
            fine.v_in_m_s,
            fine.v_out_m_s,
            add("fig16_arc_velocities.png", "Fig. 16: input and output velocity (stick-slip), arc, mu = 0.2"),
            "Fig. 16: arc, mu = 0.2",
        )
    for file, caption, title, members in (
        (
            "fig17_bezier_hysteresis_mu.png",
            "Fig. 17: hysteresis in the Bezier tube for mu = 0.2, 0.5, 1.0",
            "Fig. 17: Bezier, effect of mu",
            (("mu = 0.2", "fine_bezier_mu02"), ("mu = 0.5", "fine_bezier_mu05"), ("mu = 1.0", "fine_bezier_mu10")),
        ),
        (
            "fig18_arc_hysteresis_materials.png",
            "Fig. 18: hysteresis for SS, Kevlar and nylon, arc, mu = 0.5",
            "Fig. 18: arc, mu = 0.5, materials",
            (("stainless steel", "fine_ss_mu05"), ("Kevlar", "fine_kevlar_mu05"), ("nylon", "fine_nylon_mu05")),
        ),
    ):
        windows = [(label, sine_window(case(name).scenario, case(name).series)) for label, name in members]
        loops = [(label, w.x_in_m, w.x_out_m) for label, w in windows if w is not None]
        if loops:
            figures.hysteresis_loops(loops, add(file, caption), title)
    return drawn


def _fmt(value: Optional[float], unit: str) -> str:
    return "n/a (run cut short)" if value is None else f"{value:.3g} {unit}"


def _comparison_rows(results: dict[str, CaseResult]) -> list[tuple[str, str, str]]:
    """(quantity, what the paper shows, this model) per row of the report's table."""
    s = {name: r.summary for name, r in results.items()}

    def distal_peak(name: str) -> float:
        return max(s[name]["peak_node_force_n"].values())

    def backlash(name: str) -> Optional[float]:
        value = s[name].get("backlash_m")
        return None if value is None else value * 1e3

    arc_tube = results["insertion_arc_mu0"].scenario.tube
    clearance_bound_mm = 2.0 * arc_tube.inner_offset_m * 0.5 * np.pi * 1e3
    steel = results["insertion_arc_mu0"].scenario.instrument.section
    bent_stress = steel.bending_stress_pa(1.0 / 0.5)
    mu_loops = [backlash(n) for n in ("fine_bezier_mu02", "fine_bezier_mu05", "fine_bezier_mu10")]
    materials = [backlash(n) for n in ("fine_ss_mu05", "fine_kevlar_mu05", "fine_nylon_mu05")]
    rows = [
        ("Fig. 8: peak force, four distal nodes, arc, mu = 0", "about 3.5e-4 N", _fmt(distal_peak("insertion_arc_mu0"), "N")),
        (
            "Fig. 10: peak force, four distal nodes, Bezier, mu = 0",
            "about 8e-3 N",
            _fmt(distal_peak("insertion_bezier_mu0"), "N"),
        ),
        (
            "Fig. 12: peak wall force Fx, Fy (absolute), arc, mu = 0",
            "a few 1e-3 N",
            f"{s['insertion_arc_mu0']['peak_wall_force_x_n']:.3g} N, {s['insertion_arc_mu0']['peak_wall_force_y_n']:.3g} N",
        ),
        (
            "Fig. 13: peak wall force Fx, Fy (absolute), arc, mu = 0.5",
            "up to about 2e-2 N",
            f"{s['insertion_arc_mu05']['peak_wall_force_x_n']:.3g} N, {s['insertion_arc_mu05']['peak_wall_force_y_n']:.3g} N",
        ),
        (
            "Fig. 14: peak wall force Fx, Fy (absolute), Bezier, mu = 0",
            "up to about 3e-2 N",
            f"{s['insertion_bezier_mu0']['peak_wall_force_x_n']:.3g} N, {s['insertion_bezier_mu0']['peak_wall_force_y_n']:.3g} N",
        ),
        (
            "Maximum bending stress, arc (SS, R = 0.5 m)",
            f"E d / (2R) = {bent_stress / 1e6:.0f} MPa (bent wire)",
            _fmt(s["insertion_arc_mu0"]["max_bending_stress_pa"] / 1e6, "MPa"),
        ),
        (
            "Maximum bending stress, Bezier tube",
            "not given",
            _fmt(s["insertion_bezier_mu0"]["max_bending_stress_pa"] / 1e6, "MPa"),
        ),
        (
            "Fig. 15: backlash, arc, mu = 0.2",
            f"a dead band below 2 a theta = {clearance_bound_mm:.1f} mm",
            _fmt(backlash("fine_arc_mu02"), "mm"),
        ),
        ("Fig. 17: backlash, Bezier, mu = 0.2 / 0.5 / 1.0", "wider as mu grows", " / ".join(_fmt(b, "mm") for b in mu_loops)),
        (
            "Fig. 18: backlash, SS / Kevlar / nylon, arc, mu = 0.5",
            "nearly the same",
            " / ".join(_fmt(b, "mm") for b in materials),
        ),
    ]
    return rows


def _distal_force_note(results: dict[str, CaseResult]) -> str:
    """Why the distal node forces differ from Figs. 8 and 10: a static estimate from the paper's own data."""
    scenario = results["insertion_arc_mu0"].scenario
    ei = scenario.instrument.section.bending_stiffness_nm2
    element = scenario.instrument.element_length_m
    radius = 0.5
    estimate = ei / (radius * element)
    return (
        "Where the distal node forces differ from Figs. 8 and 10: to bend the wire to the arc's curvature the "
        f"tip and the next node form a force couple over one element, F ~ EI / (R l) = {ei:.3g} N m^2 / "
        f"({radius} m x {element:.3g} m) = {estimate:.3g} N, which is the magnitude this model gives; the paper's "
        "3.5e-4 N is some 30 times less than that estimate from its own Table 2 (its Fig. 12 total wall force, a "
        "few 1e-3 N, agrees with this model). The Bezier tube's control points are this package's choice "
        "(config/insertion_bezier_mu0.yaml), so Fig. 10's magnitudes are not comparable one to one."
    )


def write_report(results: dict[str, CaseResult], out: Path, cut_short_s: Optional[float] = None) -> Path:
    """report.md in out, with the figures beside it; returns its path."""
    drawn = _paper_figures(results, out)
    lines = ["# The paper's study, redrawn from flex_instrument_sim", ""]
    if cut_short_s is not None:
        lines += [f"**Every run was cut short at {cut_short_s:g} s of simulated time: a quick look, not the study.**", ""]
    lines += [
        "Khatait et al., IMECE 2011: insertion of a flexible instrument into a rigid tube (90 deg arc and",
        "a two-bend Bezier tube) and fine manipulation with a sine input. Each case's own folder holds its",
        "time series (CSV), summary.json and figures.",
        "",
        "## This model beside the paper",
        "",
        "| quantity | paper | this model |",
        "| --- | --- | --- |",
    ]
    lines += [f"| {q} | {p} | {m} |" for q, p, m in _comparison_rows(results)]
    lines += ["", _distal_force_note(results)]
    lines += [
        "",
        "## Cases",
        "",
        "| case | description | simulated s | wall s | real-time factor |",
        "| --- | --- | --- | --- | --- |",
    ]
    for name, r in results.items():
        lines.append(
            f"| [{name}]({name}/summary.json) | {r.scenario.description} | {r.summary['simulated_s']:.1f} | "
            f"{r.summary['wall_time_s']:.1f} | {r.summary['real_time_factor']:.1f} |"
        )
    lines += ["", "## Figures", ""]
    for file, caption in drawn:
        lines += [f"### {caption}", "", f"![{caption}]({file})", ""]
    report = out / "report.md"
    report.write_text("\n".join(lines))
    return report
