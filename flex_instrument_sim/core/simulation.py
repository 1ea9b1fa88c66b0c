"""Running a scenario offline: step the model through its drive profile and keep a time series."""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Optional

import numpy as np

from .config import Scenario
from ..physics import InstrumentInTube, StepOutput
from ..physics.spatial import SpatialInstrumentInTube, SpatialStepOutput

#: Scalar columns of the time series, with units in the name.
SCALAR_COLUMNS = (
    "time_s", "insertion_m", "drive_velocity_m_s", "drive_force_x_n", "drive_force_y_n", "drive_moment_z_nm",
    "tip_x_m", "tip_y_m", "tip_angle_rad", "tip_vx_m_s", "tip_vy_m_s", "tip_arc_length_m",
    "wall_force_x_n", "wall_force_y_n", "wall_moment_z_nm", "tip_load_force_x_n", "tip_load_force_y_n",
    "max_bending_stress_pa", "newton_iterations", "substeps",
)
#: Columns a spatial model's run adds: the drive's rotation about X from the start (rad) and the
#: torque it applies (N m), the tip's roll about its own tangent from the start (rad), the tip's z.
SPATIAL_COLUMNS = ("drive_rotation_rad", "drive_torque_nm", "tip_rotation_rad", "tip_z_m")


@dataclass
class TimeSeries:
    """What a run recorded: scalars by column name, and per-node arrays (samples, nodes[, 2]),
    nodes numbered from the proximal end (0) to the tip (-1)."""

    scalars: dict[str, np.ndarray]
    node_positions_m: np.ndarray
    normal_force_n: np.ndarray
    tangential_force_n: np.ndarray
    contact_force_n: np.ndarray

    def __len__(self) -> int:
        return len(self.scalars["time_s"])

    def __getitem__(self, column: str) -> np.ndarray:
        return self.scalars[column]

    def contact_force_magnitude_n(self) -> np.ndarray:
        return np.hypot(self.contact_force_n[..., 0], self.contact_force_n[..., 1])

    def write_csv(self, path: Path) -> None:
        """One row per sample: the scalar columns (with a spatial run's), then fn_i, ft_i per node
        (i from the proximal end)."""
        n_nodes = self.normal_force_n.shape[1]
        header = list(self.scalars) + [f"{kind}_{i}_n" for i in range(n_nodes) for kind in ("fn", "ft")]
        table = np.column_stack(
            [self.scalars[c] for c in self.scalars]
            + [np.stack([self.normal_force_n, self.tangential_force_n], axis=2).reshape(len(self), -1)]
        )
        with open(path, "w", newline="") as handle:
            writer = csv.writer(handle)
            writer.writerow(header)
            writer.writerows(table.tolist())


class Recorder:
    """Keeps outputs in preallocated arrays (grown if a run goes on longer than planned)."""

    def __init__(self, model: InstrumentInTube | SpatialInstrumentInTube, capacity: int):
        self.model = model
        self.count = 0
        n = model.instrument.n_nodes
        self.spatial = isinstance(model, SpatialInstrumentInTube)
        self.columns = SCALAR_COLUMNS + (SPATIAL_COLUMNS if self.spatial else ())
        self._scalars = np.zeros((capacity, len(self.columns)))
        self._positions = np.zeros((capacity, n, 2))
        self._normal = np.zeros((capacity, n))
        self._tangential = np.zeros((capacity, n))
        self._force = np.zeros((capacity, n, 2))

    def _grow(self) -> None:
        for name in ("_scalars", "_positions", "_normal", "_tangential", "_force"):
            array = getattr(self, name)
            setattr(self, name, np.concatenate([array, np.zeros_like(array)]))

    def add(self, out: StepOutput) -> None:
        if self.count == len(self._scalars):
            self._grow()
        tube = self.model.tube
        if tube is None:
            arc = np.nan
        elif self.spatial:
            arc = tube.closest_point_3d(out.tip_position_m).arc_length_m
        else:
            arc = tube.closest_point(out.tip_position_m).arc_length_m
        row = self._scalars[self.count]
        row[: len(SCALAR_COLUMNS)] = (
            out.time_s, out.insertion_m, out.node_velocities_m_s[0, 0], out.drive_force_n[0], out.drive_force_n[1],
            out.drive_moment_nm[2], out.tip_position_m[0], out.tip_position_m[1], out.tip_angle_rad,
            out.tip_velocity_m_s[0], out.tip_velocity_m_s[1], arc, out.wall_force_n[0], out.wall_force_n[1],
            out.wall_moment_nm[2], out.tip_load_force_n[0], out.tip_load_force_n[1], out.max_bending_stress_pa,
            out.newton_iterations, out.substeps,
        )
        if isinstance(out, SpatialStepOutput):
            row[len(SCALAR_COLUMNS) :] = (out.drive_rotation_rad, out.drive_torque_nm, out.tip_rotation_rad, out.tip_z_m)
        self._positions[self.count] = out.node_positions_m[:, :2]
        self._normal[self.count] = out.normal_force_n
        self._tangential[self.count] = out.tangential_force_n
        self._force[self.count] = out.contact_force_n[:, :2]
        self.count += 1

    def series(self) -> TimeSeries:
        n = self.count
        return TimeSeries(
            {c: self._scalars[:n, i].copy() for i, c in enumerate(self.columns)},
            self._positions[:n].copy(), self._normal[:n].copy(), self._tangential[:n].copy(), self._force[:n].copy(),
        )


def run_scenario(
    scenario: Scenario,
    progress: Optional[Callable[[float], None]] = None,
    model: Optional[InstrumentInTube | SpatialInstrumentInTube] = None,
    until_s: Optional[float] = None,
) -> TimeSeries:
    """Step through the scenario's drive profile at the solver's time step (up to until_s, s, if
    given), recording every `record_every_n_steps` steps; progress(simulated_time_s) is called as
    it goes."""
    model = model or scenario.build_model()
    dt = scenario.solver.time_step_s
    duration = scenario.duration_s if until_s is None else min(until_s, scenario.duration_s)
    steps = int(round(duration / dt))
    every = scenario.record_every_n_steps
    recorder = Recorder(model, steps // every + 2)
    recorder.add(model.output())
    for k in range(1, steps + 1):
        model.step(scenario.drive.setpoint(k * dt), dt)
        if k % every == 0 or k == steps:
            recorder.add(model.output())
            if progress is not None:
                progress(model.time_s)
    return recorder.series()
