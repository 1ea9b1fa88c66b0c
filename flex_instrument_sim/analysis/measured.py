"""A measured run as arrays: its input (the insertion) and the outputs it has (the drive force, the
tip's travel along the tube), from an MCAP recording of the plant's topics or from a CSV file.

An MCAP file (the plant's own, or a real instrument's on the same topics, under any namespace):
joint_states gives the times, the insertion (position) and the drive force (effort); tip/pose,
where recorded, the tip's travel: its position on the joint_states times, projected on the
given tube's centre line. A CSV file: a header row, then one row per sample of `time_s` and
`insertion_m` and at least one of `drive_force_n` and `tip_travel_m` (other columns are left
out); a `simulate` run's timeseries.csv is read as it is (its `drive_force_x_n` and
`tip_arc_length_m`). Times count from the first sample.
"""

from __future__ import annotations

import csv
import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np

from ..bag.reader import open_recording
from ..physics import Tube
from .report_figures import travel
from .streams import load

#: The outputs a measured run can have, by their CSV columns, and the TimeSeries column of each
#: (which is also the name `simulate`'s timeseries.csv gives it).
OUTPUTS = {"drive_force_n": "drive_force_x_n", "tip_travel_m": "tip_arc_length_m"}


class MeasuredError(ValueError):
    """A measured run that cannot be used; the message names the file and what is missing or bad."""


@dataclass(frozen=True)
class Measured:
    """A measured run: where it came from, its sample times (s, from 0, increasing), the insertion
    (m) and the outputs it has: drive force (N) and tip travel along the tube (m; only its changes
    count), each on the sample times."""

    source: str
    time_s: np.ndarray
    insertion_m: np.ndarray
    drive_force_n: Optional[np.ndarray] = None
    tip_travel_m: Optional[np.ndarray] = None

    def outputs(self) -> dict[str, np.ndarray]:
        """The outputs it has, by their names in OUTPUTS."""
        return {name: getattr(self, name) for name in OUTPUTS if getattr(self, name) is not None}


def load_measured(path: Path, tube: Tube) -> Measured:
    """The measured run in path (.mcap or .csv, see the module doc); tube: the one the tip's
    travel is measured along. MeasuredError naming what is wrong; RecordingError for an MCAP
    file that cannot be read."""
    path = Path(path)
    if not path.is_file():
        raise MeasuredError(f"{path}: no such file (MEASURED is an .mcap recording or a .csv file)")
    suffix = path.suffix.lower()
    if suffix == ".mcap":
        measured = _from_recording(path, tube)
    elif suffix == ".csv":
        measured = _from_csv(path)
    else:
        raise MeasuredError(f"{path}: MEASURED must be an .mcap recording or a .csv file, not {suffix or 'no suffix'!r}")
    _check(measured)
    return measured


def _from_recording(path: Path, tube: Tube) -> Measured:
    plant = load(open_recording(path)).plant
    joints = plant.joint_states
    if joints is None:
        raise MeasuredError(f"{path}: no joint_states (sensor_msgs/msg/JointState of the plant's insertion joint, "
                            "under any namespace): the insertion and the drive force come from it")
    tip = None
    if plant.tip_pose is not None:
        tip = travel(dataclasses.replace(plant, tube=tube)).x_out_m
    return Measured(str(path), joints.time_s - joints.time_s[0], joints.values[:, 0],
                    joints.values[:, plant.joint_column("insertion", "effort")], tip)


def _from_csv(path: Path) -> Measured:
    try:
        with open(path, newline="") as handle:
            rows = list(csv.reader(handle))
    except (OSError, UnicodeDecodeError) as error:
        raise MeasuredError(f"{path}: cannot be read as a CSV file ({error})") from None
    if not rows:
        raise MeasuredError(f"{path}: is empty; it needs a header row with time_s, insertion_m and at least one of "
                            f"{', '.join(OUTPUTS)}")
    header = [name.strip() for name in rows[0]]
    found = {}  # column -> its index in the header, by its own name or else by simulate's
    for name in ("time_s", "insertion_m", *OUTPUTS):
        index = next((header.index(n) for n in (name, OUTPUTS.get(name, name)) if n in header), None)
        if index is not None:
            found[name] = index
    missing = [name for name in ("time_s", "insertion_m") if name not in found]
    if missing or not any(name in found for name in OUTPUTS):
        needed = missing or [f"one of {', '.join(OUTPUTS)}"]
        raise MeasuredError(f"{path}: has no column {' nor '.join(needed)} (its columns: {', '.join(header) or 'none'}); "
                            f"MEASURED needs time_s, insertion_m and at least one of {', '.join(OUTPUTS)}")
    columns = {name: np.empty(len(rows) - 1) for name in found}
    for line, row in enumerate(rows[1:], start=2):
        for name, index in found.items():
            text = row[index].strip() if index < len(row) else ""
            try:
                value = float(text)
            except ValueError:
                value = math.nan
            if not math.isfinite(value):
                raise MeasuredError(f"{path}: line {line}: {header[index]} = {text!r} is not a finite number")
            columns[name][line - 2] = value
    time_s = columns.pop("time_s")
    return Measured(str(path), time_s - time_s[0] if time_s.size else time_s, columns.pop("insertion_m"), **columns)


def _check(measured: Measured) -> None:
    """Enough samples, times that increase, and finite outputs that vary."""
    source, time_s = measured.source, measured.time_s
    if len(time_s) < 3:
        raise MeasuredError(f"{source}: has {len(time_s)} samples; a measured run needs at least 3")
    back = np.flatnonzero(np.diff(time_s) <= 0.0)
    if back.size:
        raise MeasuredError(f"{source}: sample {back[0] + 1} at {time_s[back[0] + 1]:g} s does not come after the one "
                            f"before it ({time_s[back[0]]:g} s; times from the first sample)")
    for name, values in {"insertion_m": measured.insertion_m, **measured.outputs()}.items():
        bad = np.flatnonzero(~np.isfinite(values))
        if bad.size:
            raise MeasuredError(f"{source}: {name} at sample {bad[0]} ({time_s[bad[0]]:g} s) = {float(values[bad[0]])!r} is "
                                "not a finite number")
    for name, values in measured.outputs().items():
        if np.ptp(values) == 0.0:
            raise MeasuredError(f"{source}: {name} does not vary (all {values[0]:g}): nothing to fit it to")
