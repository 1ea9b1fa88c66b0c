"""What `fit-hysteresis` fits: the input x_in (insertion, m) and the tip travel x_out (arc length
of the tip's closest point on the tube's centre line, m) of a SOURCE, and the plant its held-out
runs use.

SOURCE is an MCAP recording of the plant (joint_states position; tip/pose against the recorded
tube), a `simulate` output folder or its timeseries.csv (insertion_m, tip_arc_length_m), or a
scenario (a file or packaged name), simulated first. The part fitted: a scenario's (first) sine
phase where the scenario drove the record (simulated here, or a timeseries.csv of it) and the
record covers a cycle of it; otherwise the whole record (a recording's input is whatever was
commanded). The plant: the scenario simulated, the one a recording recorded, the one summary.json
beside a timeseries.csv names, or `--plant`.
"""

from __future__ import annotations

import copy
import csv
import json
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Optional

import numpy as np

from ..bag.reader import open_recording
from ..core.config import ConfigError, Scenario, load_scenario, resolve_config
from ..core.simulation import run_scenario
from ..physics import InstrumentInTube, Tube
from .hysteresis_fit import Record
from .hysteresis_tracking import run_transient, sine_index
from .metrics import Hysteresis, hysteresis
from .streams import load, recorded_scenario


class SourceError(ValueError):
    """A SOURCE that gives nothing to fit; the message names it and what is missing."""


@dataclass(frozen=True)
class Measured:
    """A SOURCE's record to fit and what it is: where it came from, which part was used, the
    plant for the held-out runs (and that plant after its transient, where it was simulated here),
    and for a sine the frequency (Hz) and the last cycle's loop (metrics.hysteresis)."""

    record: Record
    source: str
    data: str
    plant: Scenario
    transient: Optional[InstrumentInTube] = None
    frequency_hz: Optional[float] = None
    loop: Optional[Hysteresis] = None


def measure(source: str, overrides: Optional[dict] = None, plant: Optional[str] = None) -> Measured:
    """The Measured of SOURCE (see the module doc); overrides apply to the scenarios loaded by name
    (a scenario SOURCE, plant, the one summary.json names), not to a recording's own."""
    path = Path(source)
    chosen = load_scenario(plant, overrides) if plant is not None else None
    if path.suffix == ".mcap":
        return _recording(path, chosen)
    if path.is_dir() or path.suffix == ".csv":
        return _timeseries(path / "timeseries.csv" if path.is_dir() else path, overrides, chosen)
    try:
        resolve_config(source)
    except ConfigError:
        raise SourceError(f"SOURCE {source!r} is neither an MCAP recording (.mcap), a simulate output folder or its "
                          "timeseries.csv, nor a scenario file or packaged scenario name") from None
    return _simulated(load_scenario(source, overrides), chosen)


def _sine_part(scenario: Scenario, time_s: np.ndarray) -> Optional[tuple[np.ndarray, float, float, float]]:
    """(mask of the scenario's first sine phase, its start and end (s), its frequency (Hz)) if
    the record covers a cycle of it."""
    index = sine_index(scenario)
    if index is None:
        return None
    phase = scenario.drive.phases[index]
    start = scenario.drive.phase_start_s(index)
    end = start + phase.duration_s
    inside = (time_s >= start - 1e-9) & (time_s <= end + 1e-9)
    if inside.sum() < 3 or time_s[inside][-1] - time_s[inside][0] < 1.0 / phase.frequency_hz - 1e-9:
        return None
    return inside, start, end, phase.frequency_hz


def _measured(time_s: np.ndarray, x_in_m: np.ndarray, x_out_m: np.ndarray, source: str, plant: Scenario,
              sine_from: Optional[Scenario], transient: Optional[InstrumentInTube] = None) -> Measured:
    """The Measured of a whole record: its sine part if sine_from (the scenario that drove it)
    has one it covers, else all of it."""
    if not np.all(np.isfinite(x_out_m)):
        raise SourceError(f"SOURCE {source} has no tip travel: {np.count_nonzero(~np.isfinite(x_out_m))} of "
                          f"{len(x_out_m)} samples of it are not finite (a run without a tube?)")
    part = _sine_part(sine_from, time_s) if sine_from is not None else None
    if part is None:
        data = f"the whole record, {time_s[0]:.3f} s to {time_s[-1]:.3f} s"
        return Measured(Record.of(time_s, x_in_m, x_out_m, f"SOURCE {source}"), source, data, plant, transient)
    inside, start, end, frequency = part
    t, x_in, x_out = time_s[inside], x_in_m[inside], x_out_m[inside]
    data = f"the sine phase of {sine_from.name}, {start:.3f} s to {end:.3f} s"
    return Measured(Record.of(t, x_in, x_out, f"SOURCE {source}"), source, data, plant, transient, frequency,
                    hysteresis(t, x_in, x_out, 1.0 / frequency))


def _simulated(scenario: Scenario, plant: Optional[Scenario]) -> Measured:
    """Simulate the scenario: its phases before the sine once (kept for the held-out runs when
    the scenario is their plant), then the rest recorded, on the scenario's clock."""
    index = sine_index(scenario)
    if index is None:
        transient = scenario.build_model()
        series = run_scenario(scenario, model=transient)
    else:
        transient = run_transient(scenario)
        rest = replace(scenario, drive=scenario.drive.from_phase(index))
        series = run_scenario(rest, model=copy.deepcopy(transient))
    return _measured(series["time_s"], series["insertion_m"], series["tip_arc_length_m"], f"{scenario.name} (simulated)",
                     scenario if plant is None else plant, scenario, transient if plant is None else None)


def _timeseries(path: Path, overrides: Optional[dict], plant: Optional[Scenario]) -> Measured:
    """A simulate output's timeseries.csv; its scenario is the one summary.json beside it names."""
    if not path.is_file():
        raise SourceError(f"SOURCE {path} does not exist: a simulate output folder holds timeseries.csv")
    with open(path, newline="") as handle:
        header = next(csv.reader(handle), [])
    wanted = ("time_s", "insertion_m", "tip_arc_length_m")
    missing = [column for column in wanted if column not in header]
    if missing:
        raise SourceError(f"SOURCE {path} has no column {', '.join(missing)}: not a simulate timeseries.csv "
                          f"(it has {', '.join(header[:6]) or 'no header'}{', ...' if len(header) > 6 else ''})")
    table = np.loadtxt(path, delimiter=",", skiprows=1, usecols=[header.index(c) for c in wanted], ndmin=2)
    scenario = plant if plant is not None else _summary_scenario(path, overrides)
    return _measured(table[:, 0], table[:, 1], table[:, 2], str(path), scenario, scenario)


def _summary_scenario(path: Path, overrides: Optional[dict]) -> Scenario:
    summary = path.parent / "summary.json"
    name = json.loads(summary.read_text()).get("scenario") if summary.is_file() else None
    if name is None:
        raise SourceError(f"SOURCE {path}: no summary.json beside it names its scenario: pass --plant SCENARIO "
                          "(the plant of the held-out runs, and whose sine phase is fitted)")
    try:
        return load_scenario(name, overrides)
    except ConfigError as error:
        raise SourceError(f"SOURCE {path}: its scenario {name!r} (summary.json) cannot be loaded ({error}): "
                          "pass --plant SCENARIO") from None


def _recording(path: Path, plant: Optional[Scenario]) -> Measured:
    """joint_states position against the tip's travel along the recorded tube (tip/pose
    interpolated to the joint_states times); the whole record."""
    recording = open_recording(path)
    streams = load(recording).plant
    missing = [name for name in ("joint_states", "tip_pose") if getattr(streams, name) is None]
    if missing:
        raise SourceError(f"SOURCE {path} has no tip travel: no plant {' or '.join(missing)} topic in it "
                          f"(topics: {', '.join(recording.topics) or 'none'})")
    recorded = recorded_scenario(recording)
    tube: Optional[Tube] = streams.tube if streams.tube is not None else (plant.tube if plant is not None else None)
    if tube is None:
        raise SourceError(f"SOURCE {path} has no tip travel: no recorded scenario to take the tube from "
                          "(pass --plant SCENARIO)")
    chosen = plant if plant is not None else recorded
    if chosen is None:
        raise SourceError(f"SOURCE {path}: no recorded scenario to run the held-out profiles on: pass --plant SCENARIO")
    joints, tip = streams.joint_states, streams.tip_pose
    t = joints.time_s
    tip_xy = np.column_stack([np.interp(t, tip.time_s, tip.values[:, 0]), np.interp(t, tip.time_s, tip.values[:, 1])])
    return _measured(t, joints.values[:, 0], tube.arc_lengths(tip_xy),
                     f"{path} ({streams.namespace}/joint_states, {streams.namespace}/tip/pose)", chosen, None)
