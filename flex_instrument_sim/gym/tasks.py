"""The learning tasks on n instruments at once: the plant's instruments (`physics.batch`) placed,
stepped under velocity commands and read out, with each task's targets, reward and end of episode
as numpy over the instruments. The single environment is this with n = 1, the batched one with n.

Observation (`Obs`, all SI), as measured (the scenario's sensors where configured, `sensing`):
insertion (m), drive velocity (m/s, the proximal node's), drive force (N, the axial force the
drive applies), tip travel (m, arc length along the tube's centre line of the tip's closest point)
and target travel minus tip travel (m).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import auto
from pathlib import Path
from typing import Any, Mapping, Optional, Union

import numpy as np
from gymnasium import spaces

from ..core.config import load_scenario, merge, nest
from ..physics import StepFailure
from ..physics.batch import N_READINGS, InstrumentBatch, Reading, follower_limits
from ..physics.layout import Indices
from .sensing import EpisodeSensors, changes_observations

#: The packaged scenario of both tasks: the paper's Bezier tube, mu = 0.5.
DEFAULT_SCENARIO = "fine_bezier_mu05"
#: Control period (s): 10 physics steps of the scenario's 1 ms.
DEFAULT_CONTROL_PERIOD_S = 0.01
#: Episode length (s) of the registered ids' TimeLimit.
EPISODE_S = 10.0


#: Where the static settling of a start does not converge (about one draw in a thousand: a narrow
#: band of insertions, 10 um wide, in the Bezier tube), the start is moved on by this (m), at most
#: this many times: deterministic, so a seed still gives one episode.
PLACING_NUDGE_M = 1e-4
PLACING_ATTEMPTS = 5


class Obs(Indices):
    """Entries of an observation."""

    INSERTION = auto()  #: m
    DRIVE_VELOCITY = auto()  #: m/s
    DRIVE_FORCE = auto()  #: N
    TIP_TRAVEL = auto()  #: m
    ERROR = auto()  #: target travel minus tip travel, m


N_OBS = len(Obs)


@dataclass(frozen=True)
class TaskSettings:
    """What a task draws and rewards (m, s, N).

    start_insertion_m: the range of the random insertion an episode starts from (the instrument
    settled on the centre line); target_offset_m: ReachTip's target travel is the start's tip
    travel plus a uniform draw in +-target_offset_m; reach_tolerance_m and reach_hold_s: ReachTip
    ends (terminated) once the error has stayed below the tolerance this long; sine_amplitude_m,
    sine_frequency_hz: TrackTip's target, the start's tip travel plus this sine (the paper's fine
    manipulation); force_limit_n (None: the scenario's drive.max_force_n) and
    force_penalty_per_n: the reward loses force_penalty_per_n (m/N) per N of drive force above the
    limit."""

    start_insertion_m: tuple[float, float] = (0.3, 0.7)
    target_offset_m: float = 0.05
    reach_tolerance_m: float = 0.5e-3
    reach_hold_s: float = 0.2
    sine_amplitude_m: float = 0.010
    sine_frequency_hz: float = 1.0
    force_limit_n: Optional[float] = None
    force_penalty_per_n: float = 0.01


DEFAULT_SETTINGS = TaskSettings()


class Instruments:
    """n instruments of a scenario under one task ("reach" or "track"), with one random generator
    each (gymnasium's np_random of each environment, handed in at reset). The observations are
    measured (the scenario's sensors, `sensing`, where configured), the reward and the end of an
    episode use the true values."""

    def __init__(self, task: str, n: int, scenario: Union[str, Path] = DEFAULT_SCENARIO,
                 overrides: Optional[Mapping[str, Any]] = None, control_period_s: float = DEFAULT_CONTROL_PERIOD_S,
                 settings: TaskSettings = DEFAULT_SETTINGS):
        if task not in ("reach", "track"):
            raise ValueError(f"task {task!r}: allowed 'reach' or 'track'")
        nested: dict = {}
        for key, value in (overrides or {}).items():
            nested = merge(nested, nest(key, value))
        self.scenario = load_scenario(scenario, nested)
        if self.scenario.spatial:
            raise ValueError(f"scenario {self.scenario.source}: the learning environments take the planar model "
                             "(instrument.model: planar)")
        dt = self.scenario.solver.time_step_s
        steps = round(control_period_s / dt)
        if steps < 1 or not math.isclose(steps * dt, control_period_s, rel_tol=1e-9):
            raise ValueError(f"control_period_s = {control_period_s!r} must be a whole number of the scenario's "
                             f"time steps (solver.time_step_s = {dt:g} s)")
        self.task, self.n, self.settings = task, n, settings
        self.control_period_s = steps * dt
        limits = self.scenario.limits
        self.max_speed_m_s = limits.max_speed_m_s
        self.force_limit_n = limits.max_force_n if settings.force_limit_n is None else settings.force_limit_n
        low_start, high_start = settings.start_insertion_m
        if not limits.min_insertion_m <= low_start <= high_start <= limits.max_insertion_m:
            raise ValueError(f"start_insertion_m = {settings.start_insertion_m!r} must be an increasing pair within "
                             f"the insertion range [{limits.min_insertion_m:g}, {limits.max_insertion_m:g}] m")
        self.tube = self.scenario.tube
        self.batch = InstrumentBatch(self.scenario.build_model(), n, follower_limits(
            limits.max_speed_m_s, limits.max_accel_m_s2, limits.max_jerk_m_s3, limits.min_insertion_m,
            limits.max_insertion_m), dt, steps)
        margin = 0.1  # m of travel beyond the insertion range: the tip lags or leads the drive
        travel_low, travel_high = limits.min_insertion_m - margin, limits.max_insertion_m + margin
        span = travel_high - travel_low
        low, high = np.zeros(N_OBS), np.zeros(N_OBS)
        low[Obs.INSERTION], high[Obs.INSERTION] = limits.min_insertion_m, limits.max_insertion_m
        low[Obs.DRIVE_VELOCITY], high[Obs.DRIVE_VELOCITY] = -2.0 * limits.max_speed_m_s, 2.0 * limits.max_speed_m_s
        low[Obs.DRIVE_FORCE], high[Obs.DRIVE_FORCE] = -10.0 * limits.max_force_n, 10.0 * limits.max_force_n
        low[Obs.TIP_TRAVEL], high[Obs.TIP_TRAVEL] = travel_low, travel_high
        low[Obs.ERROR], high[Obs.ERROR] = -span, span
        self.observation_space = spaces.Box(low, high, dtype=np.float64)
        self.action_space = spaces.Box(-1.0, 1.0, (1,), dtype=np.float32)
        self.start_travel_m = np.zeros(n)
        self.target_travel_m = np.zeros(n)
        self.episode_time_s = np.zeros(n)
        self.tip_travel_m = np.zeros(n)
        self._hold_periods = math.ceil(settings.reach_hold_s / self.control_period_s - 1e-9)
        self._held_periods = np.zeros(n, dtype=np.int64)
        #: what the sensors give (Reading columns: the tip travel of the measured tip position; the
        #: true readings where no sensor is configured)
        self._measured = np.zeros((n, N_READINGS))
        self._sensors: Optional[list[Optional[EpisodeSensors]]] = \
            [None] * n if changes_observations(self.scenario.sensors) else None

    # -- episodes ----------------------------------------------------------------------------

    def reset(self, i: int, rng: np.random.Generator) -> None:
        """A new episode of instrument i, everything random drawn from rng (the start, the target,
        then the seed of its sensors' streams)."""
        settings = self.settings
        start = float(rng.uniform(*settings.start_insertion_m))
        for attempt in range(PLACING_ATTEMPTS):
            try:
                self.batch.place(i, start + attempt * PLACING_NUDGE_M)
                break
            except StepFailure:
                if attempt == PLACING_ATTEMPTS - 1:
                    raise
        travel = float(self.batch.readings[i, Reading.TIP_TRAVEL])
        self.start_travel_m[i] = self.tip_travel_m[i] = travel
        offset = float(rng.uniform(-settings.target_offset_m, settings.target_offset_m)) if self.task == "reach" else 0.0
        self.target_travel_m[i] = travel + offset
        self.episode_time_s[i] = 0.0
        self._held_periods[i] = 0
        if self._sensors is not None:
            self._sensors[i] = EpisodeSensors(self.scenario.sensors, int(rng.integers(2**63)), self.control_period_s)
        self._measure(np.array([i]))

    def advance(self, actions: np.ndarray, skip: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One control period of every instrument but those where skip, under actions (n, 1) in
        [-1, 1] (shares of max_speed). Returns (reward, terminated, failed) over the instruments
        (the skipped ones' meaningless)."""
        batch = self.batch
        batch.advance(np.clip(np.asarray(actions, dtype=float).reshape(self.n), -1.0, 1.0) * self.max_speed_m_s, skip)
        moved = ~skip
        self.episode_time_s[moved] += self.control_period_s
        if self.task == "track":
            settings = self.settings
            self.target_travel_m[:] = self.start_travel_m + settings.sine_amplitude_m * np.sin(
                2.0 * math.pi * settings.sine_frequency_hz * self.episode_time_s)
        readings = batch.readings
        self.tip_travel_m[:] = readings[:, Reading.TIP_TRAVEL]
        error = np.abs(self.target_travel_m - self.tip_travel_m)
        excess = np.maximum(np.abs(readings[:, Reading.DRIVE_FORCE]) - self.force_limit_n, 0.0)
        reward = -error - self.settings.force_penalty_per_n * excess
        if self.task == "reach":
            near = error < self.settings.reach_tolerance_m
            self._held_periods[moved] = np.where(near, self._held_periods + 1, 0)[moved]
            terminated = self._held_periods >= self._hold_periods
        else:
            terminated = np.zeros(self.n, dtype=bool)
        self._measure(np.flatnonzero(moved) if self._sensors is not None else None)
        return reward, terminated, batch.failed.copy()

    def _measure(self, chosen: Optional[np.ndarray]) -> None:
        """The measured readings of the chosen instruments (None: all, with no sensor configured)."""
        readings = self.batch.readings
        if self._sensors is None:
            rows = slice(None) if chosen is None else chosen
            self._measured[rows] = readings[rows]
            return
        joints = slice(Reading.INSERTION, Reading.DRIVE_FORCE + 1)
        tips = slice(Reading.TIP_X, Reading.TIP_Y + 1)
        for i in chosen:
            self._measured[i, joints], self._measured[i, tips] = self._sensors[i].measure(readings[i, joints],
                                                                                           readings[i, tips])
        self._measured[chosen, Reading.TIP_TRAVEL] = self.tube.arc_lengths(self._measured[chosen, tips])

    # -- readings ----------------------------------------------------------------------------

    def observations(self) -> np.ndarray:
        """(n, N_OBS) observations of the measured readings, clipped to the observation space."""
        obs = np.empty((self.n, N_OBS))
        measured = self._measured
        obs[:, Obs.INSERTION] = measured[:, Reading.INSERTION]
        obs[:, Obs.DRIVE_VELOCITY] = measured[:, Reading.DRIVE_VELOCITY]
        obs[:, Obs.DRIVE_FORCE] = measured[:, Reading.DRIVE_FORCE]
        obs[:, Obs.TIP_TRAVEL] = measured[:, Reading.TIP_TRAVEL]
        obs[:, Obs.ERROR] = self.target_travel_m - measured[:, Reading.TIP_TRAVEL]
        return np.clip(obs, self.observation_space.low, self.observation_space.high, out=obs)

    def true_values(self) -> dict[str, np.ndarray]:
        """The true values over the instruments (unclipped), for `info`."""
        readings = self.batch.readings
        return {
            "time_s": self.episode_time_s.copy(),
            "insertion_m": readings[:, Reading.INSERTION].copy(),
            "drive_velocity_m_s": readings[:, Reading.DRIVE_VELOCITY].copy(),
            "drive_force_n": readings[:, Reading.DRIVE_FORCE].copy(),
            "tip_travel_m": self.tip_travel_m.copy(),
            "target_travel_m": self.target_travel_m.copy(),
            "error_m": self.target_travel_m - self.tip_travel_m,
        }
