"""What one offline run leaves in its folder: the time series (CSV), summary.json and its figures."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..core.config import Scenario
from ..core.outline import SteeredOutline
from ..physics import RotationSineProfile, SineProfile
from ..core.simulation import BENDING_COLUMNS, SPATIAL_BENDING_COLUMNS, TimeSeries, measured_columns
from . import figures
from .animation import FILE_NAME as ANIMATION_FILE, animate, series_frames
from .metrics import Hysteresis, hysteresis, peak
from .numbering import DISTAL_NODES, node_index


@dataclass(frozen=True)
class SineWindow:
    """The part of a run under a sine input: time (s from the sine's start), input and output
    displacement (m, input about the sine's centre, output as tip travel along the tube from
    where it started), input and output velocity (m/s), and the last cycle's hysteresis."""

    time_s: np.ndarray
    x_in_m: np.ndarray
    x_out_m: np.ndarray
    v_in_m_s: np.ndarray
    v_out_m_s: np.ndarray
    loop: Hysteresis


def _first_phase(scenario: Scenario, series: TimeSeries, kind: type):
    """(the scenario's first phase of that kind, when it starts (s), the mask of its samples), or
    None if it has none or the run ended before it completed a cycle."""
    for index, phase in enumerate(scenario.drive.phases):
        if not isinstance(phase, kind):
            continue
        start = scenario.drive.phase_start_s(index)
        window = (series["time_s"] >= start) & (series["time_s"] <= start + phase.duration_s + 1e-9)
        t = series["time_s"][window]
        if t.size < 3 or t[-1] - t[0] < 1.0 / phase.frequency_hz - 1e-9:
            return None
        return phase, start, window
    return None


def sine_window(scenario: Scenario, series: TimeSeries) -> SineWindow | None:
    """The window of the scenario's (first) sine phase, or None if it has none or the run ended
    before it completed a cycle."""
    found = _first_phase(scenario, series, SineProfile)
    if found is None:
        return None
    phase, start, window = found
    t = series["time_s"][window]
    travel = series["tip_arc_length_m"][window]
    loop = hysteresis(t, series["insertion_m"][window], travel, 1.0 / phase.frequency_hz)
    return SineWindow(t - start, series["insertion_m"][window] - phase.centre_m, travel - travel[0],
                      series["drive_velocity_m_s"][window], np.gradient(travel, t), loop)


@dataclass(frozen=True)
class RotationWindow:
    """The part of a spatial run under a rotation sine: time (s from the sine's start), the
    drive's rotation about the sine's centre and the tip's roll from where it started (rad), and
    the last cycle's hysteresis (its fields in rad)."""

    time_s: np.ndarray
    roll_in_rad: np.ndarray
    roll_out_rad: np.ndarray
    loop: Hysteresis


def rotation_window(scenario: Scenario, series: TimeSeries) -> RotationWindow | None:
    """The window of the scenario's (first) rotation sine phase, or None if it has none or the run
    ended before it completed a cycle."""
    found = _first_phase(scenario, series, RotationSineProfile)
    if found is None:
        return None
    phase, start, window = found
    t = series["time_s"][window]
    roll_in = series["drive_rotation_rad"][window] - phase.centre_rad
    roll_out = series["tip_rotation_rad"][window]
    return RotationWindow(t - start, roll_in, roll_out - roll_out[0],
                          hysteresis(t, roll_in, roll_out, 1.0 / phase.frequency_hz))


def summarise(scenario: Scenario, series: TimeSeries) -> dict:
    """Peak forces (N), maximum bending stress (Pa), under a sine input backlash (m) and under a
    rotation sine the rotational backlash (deg)."""
    magnitude = series.contact_force_magnitude_n()
    wall = [series["wall_force_x_n"], series["wall_force_y_n"]]
    if series.spatial:
        wall.append(series["wall_force_z_n"])
    summary = {
        "scenario": scenario.name,
        "simulated_s": float(series["time_s"][-1]),
        "peak_drive_force_n": peak(series["drive_force_x_n"]),
        "peak_wall_force_n": peak(np.linalg.norm(wall, axis=0) if series.spatial else np.hypot(*wall)),
        "peak_wall_force_x_n": peak(series["wall_force_x_n"]),
        "peak_wall_force_y_n": peak(series["wall_force_y_n"]),
        "peak_node_force_n": {f"node_{number}_from_tip": peak(magnitude[:, node_index(number, magnitude.shape[1])])
                              for number in DISTAL_NODES[:magnitude.shape[1]]},
        "max_bending_stress_pa": peak(series["max_bending_stress_pa"]),
    }
    sine = sine_window(scenario, series)
    if sine is not None:
        summary["backlash_m"] = sine.loop.backlash_m
        summary["lost_motion_m"] = sine.loop.lost_motion_m
    if series.spatial:
        summary["peak_wall_force_z_n"] = peak(series["wall_force_z_n"])
        summary["peak_drive_torque_nm"] = peak(series["drive_torque_nm"])
        roll = rotation_window(scenario, series)
        if roll is not None:
            summary["rotational_backlash_deg"] = math.degrees(roll.loop.backlash_m)
            summary["rotational_lost_motion_deg"] = math.degrees(roll.loop.lost_motion_m)
    return summary


def draw_run_figures(scenario: Scenario, series: TimeSeries, out: Path) -> list[Path]:
    """The run's figures as PNG in out (a steered tube as it was: at its start, where a run
    starts, and at the end); returns their paths."""
    name = scenario.name
    written = [out / f"{stem}.png" for stem in ("node_paths", "distal_node_forces", "final_node_forces", "wall_force")]
    bend, plane = series.scalars.get(BENDING_COLUMNS[0]), series.scalars.get(SPATIAL_BENDING_COLUMNS[0])
    moved = bend is not None and (bend[-1] != bend[0] or plane is not None and plane[-1] != plane[0])
    end = SteeredOutline(scenario.tube, scenario.bending, spatial=plane is not None).lines(
        bend[-1], None if plane is None else plane[-1]) if moved else None
    figures.node_paths(series, scenario.tube, written[0], f"{name}: distal node paths and forces", end)
    figures.distal_forces(series, written[1], f"{name}: force at the distal nodes")
    figures.final_forces(series, scenario.tube, written[2], f"{name}: forces at the end", end)
    figures.wall_force(series, written[3], f"{name}: total wall force")
    sine = sine_window(scenario, series)
    if sine is not None:
        written += [out / "hysteresis.png", out / "velocities.png"]
        figures.hysteresis_loops([(name, sine.x_in_m, sine.x_out_m)], written[-2], f"{name}: motion hysteresis")
        figures.velocities(sine.time_s, sine.v_in_m_s, sine.v_out_m_s, written[-1], f"{name}: stick-slip")
    roll = rotation_window(scenario, series) if series.spatial else None
    if roll is not None:
        written.append(out / "rotation_hysteresis.png")
        figures.hysteresis_loops([(name, roll.roll_in_rad, roll.roll_out_rad)], written[-1],
                                 f"{name}: rotational hysteresis", figures.ROLL)
    return written


def write_run(scenario: Scenario, series: TimeSeries, out: Path, extra: dict | None = None,
              animation_frames: int | None = None) -> dict:
    """timeseries.csv, the figures (with animation_frames, insertion.gif of that many frames too)
    and summary.json (with `extra` merged in) in out; returns the summary. summary.json comes
    last, whole (written aside, then renamed): a folder that has it has everything."""
    out.mkdir(parents=True, exist_ok=True)
    measured = measured_columns(series, scenario.sensors, scenario.solver.time_step_s * scenario.record_every_n_steps)
    series.write_csv(out / "timeseries.csv", measured)
    summary = {**summarise(scenario, series), **(extra or {})}
    draw_run_figures(scenario, series, out)
    if animation_frames is not None:
        animate(series_frames(series, animation_frames), scenario.tube, out / ANIMATION_FILE,
                f"{scenario.name}: instrument in the tube", scenario.bending)
    partial = out / "summary.json.partial"
    partial.write_text(json.dumps(summary, indent=2) + "\n")
    partial.replace(out / "summary.json")
    return summary
