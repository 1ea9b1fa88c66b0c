"""Running a scenario offline: step the model through its drive profile and keep a time series."""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Optional

import numpy as np

from .config import InstrumentModel, Scenario, Sensors
from .sensors import Part, SensorSuite, VectorLayout, quantity_spec
from ..physics import InstrumentInTube, StepOutput
from ..physics.spatial.model import SpatialInstrumentInTube, SpatialStepOutput

#: Scalar columns of the time series, with units in the name (the planar model's, all of both).
SCALAR_COLUMNS = (
    "time_s", "insertion_m", "drive_velocity_m_s", "drive_force_x_n", "drive_force_y_n", "drive_moment_z_nm",
    "tip_x_m", "tip_y_m", "tip_angle_rad", "tip_vx_m_s", "tip_vy_m_s", "tip_arc_length_m",
    "wall_force_x_n", "wall_force_y_n", "wall_moment_z_nm", "tip_load_force_x_n", "tip_load_force_y_n",
    "max_bending_stress_pa", "newton_iterations", "substeps",
)
#: What the spatial model adds after them: the drive's rotation about X (rad, from the start) and
#: the torque it applies (N m), the tip's roll about its own tangent (rad, from the start), its z
#: (m), the wall force's z (N).
SPATIAL_COLUMNS = ("drive_rotation_rad", "drive_torque_nm", "tip_rotation_rad", "tip_z_m", "wall_force_z_n")


#: What a tube with a steerable bending section adds last: its angle (rad) and the moment holding it
#: there (N m, positive toward larger angles).
BENDING_COLUMNS = ("tube_bend_rad", "bend_moment_nm")
#: and, in a spatial run, the plane it bends in (rad)
SPATIAL_BENDING_COLUMNS = ("tube_bend_plane_rad",)


def scalar_columns(model: InstrumentModel, bending: bool = False) -> tuple[str, ...]:
    """The time series' scalar columns of a run of this model (planar runs keep their columns),
    with BENDING_COLUMNS where the tube has a bending section that the run steers."""
    if model is InstrumentModel.SPATIAL:
        return SCALAR_COLUMNS + SPATIAL_COLUMNS + (BENDING_COLUMNS + SPATIAL_BENDING_COLUMNS if bending else ())
    return SCALAR_COLUMNS + BENDING_COLUMNS if bending else SCALAR_COLUMNS


def _spatial_scalars(out: SpatialStepOutput) -> tuple[float, ...]:
    return out.drive_rotation_rad, out.drive_torque_nm, out.tip_rotation_rad, out.tip_z_m, out.wall_force_n[2]


@dataclass
class TimeSeries:
    """What a run recorded: scalars by column name (`scalar_columns`, in that order), and per-node
    arrays (samples, nodes[, 2 for the planar model, 3 for the spatial one]), nodes numbered from
    the proximal end (0) to the tip (-1)."""

    scalars: dict[str, np.ndarray]
    node_positions_m: np.ndarray
    normal_force_n: np.ndarray
    tangential_force_n: np.ndarray
    contact_force_n: np.ndarray

    def __len__(self) -> int:
        return len(self.scalars["time_s"])

    def __getitem__(self, column: str) -> np.ndarray:
        return self.scalars[column]

    @property
    def spatial(self) -> bool:
        """Whether the spatial model ran (its columns are there)."""
        return SPATIAL_COLUMNS[0] in self.scalars

    def contact_force_magnitude_n(self) -> np.ndarray:
        if self.contact_force_n.shape[-1] == 3:
            return np.linalg.norm(self.contact_force_n, axis=-1)
        return np.hypot(self.contact_force_n[..., 0], self.contact_force_n[..., 1])

    def write_csv(self, path: Path, measured: Optional[dict[str, np.ndarray]] = None) -> None:
        """One row per sample: the scalar columns (with a spatial run's), then fn_i, ft_i per node
        (i from the proximal end); `measured` (`measured_columns`) replaces those columns, whose
        true values follow as true_{column}."""
        measured = measured or {}
        n_nodes = self.normal_force_n.shape[1]
        columns = list(scalar_columns(InstrumentModel.SPATIAL if self.spatial else InstrumentModel.PLANAR,
                                      BENDING_COLUMNS[0] in self.scalars))
        header = columns + [f"{kind}_{i}_n" for i in range(n_nodes) for kind in ("fn", "ft")] + \
            [f"true_{c}" for c in measured]
        table = np.column_stack(
            [measured.get(c, self.scalars[c]) for c in columns]
            + [np.stack([self.normal_force_n, self.tangential_force_n], axis=2).reshape(len(self), -1)]
            + [self.scalars[c] for c in measured]
        )
        with open(path, "w", newline="") as handle:
            writer = csv.writer(handle)
            writer.writerow(header)
            writer.writerows(table.tolist())


#: The time series' columns a sensor measures (`sensors:`): the quantity and its component (the
#: wrench sensors': proximal 0-2, tip 3-5, as the plant's). tip_angle_rad is not measured.
SENSED_COLUMNS = {
    "insertion_m": ("joint_position", 0), "drive_rotation_rad": ("joint_position", 1),
    "drive_velocity_m_s": ("joint_velocity", 0), "drive_force_x_n": ("joint_effort", 0),
    "drive_torque_nm": ("joint_effort", 1), "tip_x_m": ("tip_position", 0), "tip_y_m": ("tip_position", 1),
    "tip_z_m": ("tip_position", 2), "drive_force_y_n": ("wrench_force", 1), "drive_moment_z_nm": ("wrench_torque", 2),
    "tip_load_force_x_n": ("wrench_force", 3), "tip_load_force_y_n": ("wrench_force", 4),
}


def measured_columns(series: TimeSeries, sensors: Sensors, sample_period_s: float) -> dict[str, np.ndarray]:
    """The columns of series that a sensor of `sensors` measures, as measured (one draw per sample,
    sample_period_s apart; a latency delays a column by whole samples, the first value held before)."""
    chosen = [(c, q, k) for c, (q, k) in SENSED_COLUMNS.items() if c in series.scalars and quantity_spec(sensors, q).on]
    if not chosen:
        return {}
    widths = {"joint_position": 2, "joint_velocity": 1, "joint_effort": 2, "tip_position": 3, "wrench_force": 6,
              "wrench_torque": 6}
    layout = VectorLayout(len(chosen), tuple(Part(q, (i,), (k,)) for i, (_, q, k) in enumerate(chosen)))
    suite = SensorSuite(sensors, widths, [layout], sample_period_s)
    true = np.column_stack([series.scalars[c] for c, _, _ in chosen])
    for i, (_, q, _) in enumerate(chosen):
        lag = round(quantity_spec(sensors, q).latency_s / sample_period_s)
        if lag:
            true[:, i] = np.concatenate([np.full(min(lag, len(true)), true[0, i]), true[:-lag, i]])
    rows = []
    for values in true:
        suite.advance()
        rows.append(suite.measure([values])[0])
    measured = np.array(rows)
    return {c: measured[:, i] for i, (c, _, _) in enumerate(chosen)}


class Recorder:
    """Keeps outputs in preallocated arrays (grown if a run goes on longer than planned)."""

    def __init__(self, model: InstrumentInTube | SpatialInstrumentInTube, capacity: int):
        self.model = model
        self.count = 0
        n = model.instrument.n_nodes
        self.spatial = isinstance(model, SpatialInstrumentInTube)
        self.bending = model.bending is not None
        self.columns = scalar_columns(InstrumentModel.SPATIAL if self.spatial else InstrumentModel.PLANAR, self.bending)
        self._dims = 3 if self.spatial else 2
        self._scalars = np.zeros((capacity, len(self.columns)))
        self._positions = np.zeros((capacity, n, self._dims))
        self._normal = np.zeros((capacity, n))
        self._tangential = np.zeros((capacity, n))
        self._force = np.zeros((capacity, n, self._dims))

    def _grow(self) -> None:
        for name in ("_scalars", "_positions", "_normal", "_tangential", "_force"):
            array = getattr(self, name)
            setattr(self, name, np.concatenate([array, np.zeros_like(array)]))

    def add(self, out: StepOutput) -> None:
        if self.count == len(self._scalars):
            self._grow()
        tube = None if self.bending else self.model.tube
        if self.bending:
            arc = self.model.foot_arc_length_m(out.tip_position_m)
        elif tube is None:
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
        if self.spatial:
            row[len(SCALAR_COLUMNS):len(SCALAR_COLUMNS) + len(SPATIAL_COLUMNS)] = _spatial_scalars(out)
        if self.bending:
            first = len(SCALAR_COLUMNS) + (len(SPATIAL_COLUMNS) if self.spatial else 0)
            row[first:first + len(BENDING_COLUMNS)] = self.model.bend_angle_rad, self.model.bend_moment_nm()
            if self.spatial:
                row[first + len(BENDING_COLUMNS)] = self.model.bend_plane_rad
        self._positions[self.count] = out.node_positions_m[:, : self._dims]
        self._normal[self.count] = out.normal_force_n
        self._tangential[self.count] = out.tangential_force_n
        self._force[self.count] = out.contact_force_n[:, : self._dims]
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
    profile = scenario.tube_profile
    steer = profile.at if profile is not None else None
    turn = profile.plane_at if profile is not None and profile.turns_plane else None
    for k in range(1, steps + 1):
        if steer is not None:
            model.set_bend(*steer(k * dt))
        if turn is not None:
            model.set_bend_plane(*turn(k * dt))
        model.step(scenario.drive.setpoint(k * dt), dt)
        if k % every == 0 or k == steps:
            recorder.add(model.output())
            if progress is not None:
                progress(model.time_s)
    return recorder.series()
