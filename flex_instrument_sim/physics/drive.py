"""Driving the proximal end and loading the tip (MODEL.md §6).

The proximal node sits in a straight guide (y = 0, phi = 0). Its axial motion is set per step by a
`DriveSetpoint`: a position (insertion, m, 0 = tip at the tube entrance), a velocity (m/s, held
over the step) or an axial force (N, the node then moves freely along X).
Profiles turn time into setpoints: the paper's insertion and sine inputs are built in, and a
measured insertion can be replayed sample by sample (`SampledProfile`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum
from typing import Protocol, Sequence, Union

import numpy as np


class DriveMode(str, Enum):
    POSITION = "position"
    VELOCITY = "velocity"
    FORCE = "force"


@dataclass(frozen=True)
class DriveSetpoint:
    """What the drive does over one step: a mode and its value (m, m/s or N)."""

    mode: DriveMode
    value: float

    @classmethod
    def position(cls, insertion_m: float) -> "DriveSetpoint":
        return cls(DriveMode.POSITION, insertion_m)

    @classmethod
    def velocity(cls, speed_m_s: float) -> "DriveSetpoint":
        return cls(DriveMode.VELOCITY, speed_m_s)

    @classmethod
    def force(cls, force_n: float) -> "DriveSetpoint":
        return cls(DriveMode.FORCE, force_n)


class Profile(Protocol):
    """A drive input over time: the setpoint to reach at time t (s), and how long it lasts."""

    duration_s: float

    def setpoint(self, time_s: float) -> DriveSetpoint: ...


@dataclass(frozen=True)
class InsertionProfile:
    """The paper's insertion: accelerate at accel to speed, cruise, decelerate to rest after
    distance (m) in all; position measured from start_m."""

    distance_m: float
    speed_m_s: float = 0.010
    accel_m_s2: float = 0.010
    start_m: float = 0.0

    @property
    def _ramp_s(self) -> float:
        return min(self.speed_m_s / self.accel_m_s2, math.sqrt(self.distance_m / self.accel_m_s2))

    @property
    def duration_s(self) -> float:
        ramp = self._ramp_s
        peak = self.accel_m_s2 * ramp
        cruise = (self.distance_m - self.accel_m_s2 * ramp * ramp) / peak
        return 2.0 * ramp + cruise

    def position_m(self, time_s: float) -> float:
        ramp, total = self._ramp_s, self.duration_s
        t = min(max(time_s, 0.0), total)
        peak = self.accel_m_s2 * ramp
        if t <= ramp:
            travelled = 0.5 * self.accel_m_s2 * t * t
        elif t <= total - ramp:
            travelled = 0.5 * peak * ramp + peak * (t - ramp)
        else:
            left = total - t
            travelled = self.distance_m - 0.5 * self.accel_m_s2 * left * left
        return self.start_m + travelled

    def setpoint(self, time_s: float) -> DriveSetpoint:
        return DriveSetpoint.position(self.position_m(time_s))


@dataclass(frozen=True)
class SineProfile:
    """Fine manipulation, Eq. 15: x = centre + A sin(2 pi f t) for the given number of cycles."""

    amplitude_m: float = 0.010
    frequency_hz: float = 1.0
    cycles: float = 3.0
    centre_m: float = 0.0

    @property
    def duration_s(self) -> float:
        return self.cycles / self.frequency_hz

    def setpoint(self, time_s: float) -> DriveSetpoint:
        t = min(max(time_s, 0.0), self.duration_s)
        return DriveSetpoint.position(self.centre_m + self.amplitude_m * math.sin(2.0 * math.pi * self.frequency_hz * t))


@dataclass(frozen=True)
class HoldProfile:
    """Hold the drive at a position (m) for a while."""

    duration_s: float
    position_m: float = 0.0

    def setpoint(self, time_s: float) -> DriveSetpoint:
        return DriveSetpoint.position(self.position_m)


@dataclass(frozen=True)
class ConstantVelocityProfile:
    """Move the drive at a constant speed (m/s) for a while."""

    duration_s: float
    speed_m_s: float

    def setpoint(self, time_s: float) -> DriveSetpoint:
        return DriveSetpoint.velocity(self.speed_m_s)


@dataclass(frozen=True)
class ConstantForceProfile:
    """Push the free proximal end with a constant axial force (N) for a while."""

    duration_s: float
    force_n: float

    def setpoint(self, time_s: float) -> DriveSetpoint:
        return DriveSetpoint.force(self.force_n)


@dataclass(frozen=True, eq=False)
class SampledProfile:
    """A sampled insertion (a measured one, say): position setpoints (m) interpolated linearly
    between the samples at time_s (s, from 0, increasing), the last one held after them. Not
    chained (its positions are absolute); equal only to itself (it holds arrays)."""

    time_s: np.ndarray
    insertion_m: np.ndarray

    def __post_init__(self) -> None:
        time_s = np.array(self.time_s, dtype=float)
        insertion_m = np.array(self.insertion_m, dtype=float)
        if time_s.ndim != 1 or time_s.shape != insertion_m.shape or len(time_s) < 2:
            raise ValueError(f"a sampled profile needs two or more (time, insertion) samples of the same count, "
                             f"got shapes {time_s.shape} and {insertion_m.shape}")
        for name, values in (("time_s", time_s), ("insertion_m", insertion_m)):
            bad = np.flatnonzero(~np.isfinite(values))
            if bad.size:
                raise ValueError(f"{name}[{bad[0]}] = {float(values[bad[0]])!r} is not a finite number")
        if time_s[0] != 0.0:
            raise ValueError(f"time_s[0] = {float(time_s[0])!r} must be 0: a profile's time starts at 0")
        back = np.flatnonzero(np.diff(time_s) <= 0.0)
        if back.size:
            i = back[0] + 1
            raise ValueError(f"time_s[{i}] = {float(time_s[i])!r} does not come after time_s[{i - 1}] = {float(time_s[i - 1])!r}")
        time_s.flags.writeable = insertion_m.flags.writeable = False
        object.__setattr__(self, "time_s", time_s)
        object.__setattr__(self, "insertion_m", insertion_m)

    @property
    def duration_s(self) -> float:
        return float(self.time_s[-1])

    def setpoint(self, time_s: float) -> DriveSetpoint:
        return DriveSetpoint.position(float(np.interp(time_s, self.time_s, self.insertion_m)))


@dataclass(frozen=True)
class ProfileSequence:
    """Profiles one after another; each sees its own time from 0."""

    phases: tuple[Profile, ...]

    @property
    def duration_s(self) -> float:
        return sum(phase.duration_s for phase in self.phases)

    def setpoint(self, time_s: float) -> DriveSetpoint:
        start = 0.0
        for phase in self.phases:
            if time_s <= start + phase.duration_s or phase is self.phases[-1]:
                return phase.setpoint(time_s - start)
            start += phase.duration_s
        raise ValueError("an empty profile sequence has no setpoint")

    def phase_start_s(self, index: int) -> float:
        return sum(phase.duration_s for phase in self.phases[:index])


def chain_positions(phases: Sequence[Profile], start_m: float = 0.0) -> tuple[Profile, ...]:
    """Start each position profile where the previous one ended (the first at start_m), so that
    phases can be written relative to each other (a sine about the insertion depth, a hold)."""
    chained: list[Profile] = []
    position = start_m
    for phase in phases:
        if isinstance(phase, InsertionProfile):
            phase = InsertionProfile(phase.distance_m, phase.speed_m_s, phase.accel_m_s2, position)
        elif isinstance(phase, SineProfile):
            phase = SineProfile(phase.amplitude_m, phase.frequency_hz, phase.cycles, position)
        elif isinstance(phase, HoldProfile):
            phase = HoldProfile(phase.duration_s, position)
        end = phase.setpoint(phase.duration_s)
        if end.mode is DriveMode.POSITION:
            position = end.value
        elif end.mode is DriveMode.VELOCITY:
            position += end.value * phase.duration_s
        chained.append(phase)
    return tuple(chained)


@dataclass(frozen=True)
class ConstantTipForce:
    """A dead load on the tip: force (fx, fy) in N and moment about Z in N m, tube frame."""

    force_n: tuple[float, float]
    moment_nm: float = 0.0


@dataclass(frozen=True)
class TipSpring:
    """A linear spring (N/m) from the tip to a fixed anchor point (m, tube frame)."""

    stiffness_n_m: float
    anchor_m: tuple[float, float]


TipLoad = Union[None, ConstantTipForce, TipSpring]
