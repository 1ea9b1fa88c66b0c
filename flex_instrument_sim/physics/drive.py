"""Driving the proximal end and loading the tip (MODEL.md §6).

The proximal node sits in a straight guide (y = 0, phi = 0). Its axial motion is set per step by a
`DriveSetpoint`: a position (insertion, m, 0 = tip at the tube entrance), a velocity (m/s, held
over the step) or an axial force (N, the node then moves freely along X).
Profiles turn time into setpoints: the paper's insertion and sine inputs are built in, and a
measured insertion can be replayed through a cubic spline of its samples (`SampledProfile`).

The spatial model is also driven about the axis: a setpoint's `rotation` part (`RotationSetpoint`:
an angle in rad, a speed in rad/s or a torque in N m, about +X). The rotation phases
(`RotationProfile`, `RotationSineProfile`, `TorqueProfile`) hold the insertion while they run; in a
spatial scenario's sequence (`ProfileSequence.held_rotation_rad`) the other phases hold the angle.
Planar setpoints have no rotation part.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, replace
from enum import Enum
from typing import Optional, Protocol, Sequence, Union

import numpy as np


class DriveMode(str, Enum):
    POSITION = "position"
    VELOCITY = "velocity"
    FORCE = "force"


class RotationMode(str, Enum):
    POSITION = "position"
    VELOCITY = "velocity"
    TORQUE = "torque"


@dataclass(frozen=True)
class RotationSetpoint:
    """What the drive does about the axis over one step: an angle (rad), a speed (rad/s) or a
    torque (N m, about +X of the tube frame; the proximal end then turns freely)."""

    mode: RotationMode
    value: float

    @classmethod
    def position(cls, angle_rad: float) -> "RotationSetpoint":
        return cls(RotationMode.POSITION, angle_rad)

    @classmethod
    def velocity(cls, speed_rad_s: float) -> "RotationSetpoint":
        return cls(RotationMode.VELOCITY, speed_rad_s)

    @classmethod
    def torque(cls, torque_nm: float) -> "RotationSetpoint":
        return cls(RotationMode.TORQUE, torque_nm)


@dataclass(frozen=True)
class DriveSetpoint:
    """What the drive does over one step: a mode and its value (m, m/s or N), and for the spatial
    model what it does about the axis (None: planar)."""

    mode: DriveMode
    value: float
    rotation: Optional[RotationSetpoint] = None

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


def _ramp_s(distance: float, speed: float, accel: float) -> float:
    return min(speed / accel, math.sqrt(distance / accel))


def _move_duration_s(distance: float, speed: float, accel: float) -> float:
    """Duration (s) of a rest-to-rest move over distance (> 0) at the given peak speed and accel."""
    ramp = _ramp_s(distance, speed, accel)
    peak = accel * ramp
    cruise = (distance - accel * ramp * ramp) / peak
    return 2.0 * ramp + cruise


def _travelled(distance: float, speed: float, accel: float, time_s: float) -> float:
    """How far a rest-to-rest move (accelerate, cruise, decelerate) has gone at time_s."""
    ramp, total = _ramp_s(distance, speed, accel), _move_duration_s(distance, speed, accel)
    t = min(max(time_s, 0.0), total)
    peak = accel * ramp
    if t <= ramp:
        return 0.5 * accel * t * t
    if t <= total - ramp:
        return 0.5 * peak * ramp + peak * (t - ramp)
    left = total - t
    return distance - 0.5 * accel * left * left


@dataclass(frozen=True)
class InsertionProfile:
    """The paper's insertion: accelerate at accel to speed, cruise, decelerate to rest after
    distance (m) in all; position measured from start_m."""

    distance_m: float
    speed_m_s: float = 0.010
    accel_m_s2: float = 0.010
    start_m: float = 0.0

    @property
    def duration_s(self) -> float:
        return _move_duration_s(self.distance_m, self.speed_m_s, self.accel_m_s2)

    def position_m(self, time_s: float) -> float:
        return self.start_m + _travelled(self.distance_m, self.speed_m_s, self.accel_m_s2, time_s)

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


@dataclass(frozen=True)
class RotationProfile:
    """Turn the proximal end by angle_rad (either sign) from start_rad, rest to rest like the
    insertion (peak speed rad/s, accel rad/s^2), holding the insertion at insertion_m (m)."""

    angle_rad: float
    speed_rad_s: float = math.radians(90.0)
    accel_rad_s2: float = math.radians(180.0)
    start_rad: float = 0.0
    insertion_m: float = 0.0

    @property
    def duration_s(self) -> float:
        return _move_duration_s(abs(self.angle_rad), self.speed_rad_s, self.accel_rad_s2)

    def angle_at(self, time_s: float) -> float:
        turned = _travelled(abs(self.angle_rad), self.speed_rad_s, self.accel_rad_s2, time_s)
        return self.start_rad + math.copysign(turned, self.angle_rad)

    def setpoint(self, time_s: float) -> DriveSetpoint:
        return DriveSetpoint(DriveMode.POSITION, self.insertion_m, RotationSetpoint.position(self.angle_at(time_s)))


@dataclass(frozen=True)
class RotationSineProfile:
    """Roll back and forth: angle = centre + A sin(2 pi f t) (rad) for the given number of cycles,
    holding the insertion at insertion_m (m)."""

    amplitude_rad: float = math.radians(45.0)
    frequency_hz: float = 0.5
    cycles: float = 3.0
    centre_rad: float = 0.0
    insertion_m: float = 0.0

    @property
    def duration_s(self) -> float:
        return self.cycles / self.frequency_hz

    def setpoint(self, time_s: float) -> DriveSetpoint:
        t = min(max(time_s, 0.0), self.duration_s)
        angle = self.centre_rad + self.amplitude_rad * math.sin(2.0 * math.pi * self.frequency_hz * t)
        return DriveSetpoint(DriveMode.POSITION, self.insertion_m, RotationSetpoint.position(angle))


@dataclass(frozen=True)
class TorqueProfile:
    """Turn the free proximal end with a constant torque (N m, about +X) for a while, holding the
    insertion at insertion_m (m)."""

    duration_s: float
    torque_nm: float
    insertion_m: float = 0.0

    def setpoint(self, time_s: float) -> DriveSetpoint:
        return DriveSetpoint(DriveMode.POSITION, self.insertion_m, RotationSetpoint.torque(self.torque_nm))


ROTATION_PHASES = (RotationProfile, RotationSineProfile, TorqueProfile)


@dataclass(frozen=True, eq=False)
class SampledProfile:
    """A sampled insertion (a measured one, say): position setpoints (m) on a C2 cubic spline
    through the samples at time_s (s, from 0, increasing), the last one held after them. The
    spline keeps the drive's velocity and acceleration continuous between the samples and through
    reversals (linear interpolation held the velocity from one sample to the next, then jumped);
    its ends are not-a-knot: a run's first and last samples may be in motion, so neither a zero
    slope (clamped) nor a zero curvature (natural) is assumed. Two samples give a straight line.
    Not chained (its positions are absolute); equal only to itself (it holds arrays)."""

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
        from scipy.interpolate import CubicSpline  # here: it takes seconds to import, and only a replay needs it

        spline = CubicSpline(time_s, insertion_m, bc_type="not-a-knot")
        time_s.flags.writeable = insertion_m.flags.writeable = False
        object.__setattr__(self, "time_s", time_s)
        object.__setattr__(self, "insertion_m", insertion_m)
        # Evaluated by hand (one step's call of the spline object costs ~0.1 ms, more than the step):
        # each interval's start (s) and its cubic's coefficients, highest power first.
        object.__setattr__(self, "_knots_s", time_s[:-1].tolist())
        object.__setattr__(self, "_cubics", spline.c.T.tolist())

    @property
    def duration_s(self) -> float:
        return float(self.time_s[-1])

    def position_m(self, time_s: float) -> float:
        """The spline at time_s (s); the first sample before 0, the last one after the end."""
        if time_s >= self.duration_s:
            return float(self.insertion_m[-1])
        t = max(time_s, 0.0)
        i = max(bisect.bisect_right(self._knots_s, t) - 1, 0)
        a, b, c, d = self._cubics[i]
        u = t - self._knots_s[i]
        return ((a * u + b) * u + c) * u + d

    def setpoint(self, time_s: float) -> DriveSetpoint:
        return DriveSetpoint.position(self.position_m(time_s))


@dataclass(frozen=True)
class ProfileSequence:
    """Profiles one after another; each sees its own time from 0.

    held_rotation_rad: for the spatial model, the angle (rad) each phase starts at
    (`chain_rotations`); a phase without a rotation part then holds it. Empty for the planar model:
    the setpoints are the phases' own."""

    phases: tuple[Profile, ...]
    held_rotation_rad: tuple[float, ...] = ()

    @property
    def duration_s(self) -> float:
        return sum(phase.duration_s for phase in self.phases)

    def setpoint(self, time_s: float) -> DriveSetpoint:
        start = 0.0
        for index, phase in enumerate(self.phases):
            if time_s <= start + phase.duration_s or phase is self.phases[-1]:
                setpoint = phase.setpoint(time_s - start)
                if self.held_rotation_rad and setpoint.rotation is None:
                    held = RotationSetpoint.position(self.held_rotation_rad[index])
                    return DriveSetpoint(setpoint.mode, setpoint.value, held)
                return setpoint
            start += phase.duration_s
        raise ValueError("an empty profile sequence has no setpoint")

    def phase_start_s(self, index: int) -> float:
        return sum(phase.duration_s for phase in self.phases[:index])

    def from_phase(self, index: int) -> "ProfileSequence":
        """The phases from index on (with the angles they hold)."""
        return ProfileSequence(self.phases[index:], self.held_rotation_rad[index:])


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
        elif isinstance(phase, ROTATION_PHASES):
            phase = replace(phase, insertion_m=position)
        end = phase.setpoint(phase.duration_s)
        if end.mode is DriveMode.POSITION:
            position = end.value
        elif end.mode is DriveMode.VELOCITY:
            position += end.value * phase.duration_s
        chained.append(phase)
    return tuple(chained)


def chain_rotations(phases: Sequence[Profile], start_rad: float = 0.0) -> tuple[tuple[Profile, ...], tuple[float, ...]]:
    """Start each rotation or rotation-sine phase at the angle the previous phases left (the first
    at start_rad), and the angle (rad) every phase starts at, which the others hold. Where a torque
    takes the drive is not known beforehand: the angle stays (as for a force in chain_positions)."""
    chained: list[Profile] = []
    starts: list[float] = []
    angle = start_rad
    for phase in phases:
        starts.append(angle)
        if isinstance(phase, RotationProfile):
            phase = replace(phase, start_rad=angle)
            angle += phase.angle_rad
        elif isinstance(phase, RotationSineProfile):
            phase = replace(phase, centre_rad=angle)
        chained.append(phase)
    return tuple(chained), tuple(starts)


@dataclass(frozen=True)
class ConstantTipForce:
    """A dead load on the tip: force (fx, fy) in N and moment about Z in N m, tube frame."""

    force_n: tuple[float, float]
    moment_nm: float = 0.0


@dataclass(frozen=True)
class TipSpring:
    """A linear spring (N/m) from the tip to a fixed anchor point (m, tube frame): (x, y) for the
    planar model, (x, y, z) for the spatial one."""

    stiffness_n_m: float
    anchor_m: tuple[float, ...]


TipLoad = Union[None, ConstantTipForce, TipSpring]


@dataclass(frozen=True)
class BendProfile:
    """The bending section's angle over a run (`tube_profile:`): phases one after another from
    start_rad, each ("bend", target angle rad, duration s) moving it along a half cosine (no jolt
    at either end), ("bend_sine", amplitude rad, frequency Hz, cycles) about where it is, or
    ("hold", duration s); after the last it stays. ("bend_plane", target plane rad, duration s)
    turns the plane it bends in from start_plane_rad, along a half cosine, the angle held."""

    start_rad: float
    phases: tuple[tuple, ...]
    start_plane_rad: float = 0.0

    @property
    def turns_plane(self) -> bool:
        """Whether a phase turns the section's plane."""
        return any(phase[0] == "bend_plane" for phase in self.phases)

    def plane_at(self, time_s: float) -> tuple[float, float]:
        """(plane rad, its rate rad/s) at time_s (s)."""
        plane = self.start_plane_rad
        for phase in self.phases:
            length = _bend_phase_duration(phase)
            moves = phase[0] == "bend_plane"
            if time_s < length:
                return _half_cosine(plane, phase[1], phase[2], max(time_s, 0.0)) if moves else (plane, 0.0)
            plane = phase[1] if moves else plane
            time_s -= length
        return plane, 0.0

    @property
    def duration_s(self) -> float:
        return sum(_bend_phase_duration(phase) for phase in self.phases)

    def at(self, time_s: float) -> tuple[float, float]:
        """(angle rad, rate rad/s) at time_s (s)."""
        angle = self.start_rad
        for phase in self.phases:
            length = _bend_phase_duration(phase)
            if time_s < length:
                return _bend_phase_at(phase, angle, max(time_s, 0.0))
            angle = _bend_phase_at(phase, angle, length)[0]
            time_s -= length
        return angle, 0.0

    def extremes_rad(self) -> tuple[float, float, float]:
        """(lowest, highest angle, fastest rate) the profile reaches (rad, rad/s)."""
        low = high = angle = self.start_rad
        fastest = 0.0
        for phase in self.phases:
            if phase[0] == "bend":
                fastest = max(fastest, 0.5 * math.pi * abs(phase[1] - angle) / phase[2])
                angle = phase[1]
                low, high = min(low, angle), max(high, angle)
            elif phase[0] == "bend_sine":
                low, high = min(low, angle - phase[1]), max(high, angle + phase[1])
                fastest = max(fastest, 2.0 * math.pi * phase[2] * phase[1])
        return low, high, fastest


def _bend_phase_duration(phase: tuple) -> float:
    return phase[3] / phase[2] if phase[0] == "bend_sine" else phase[-1]


def _half_cosine(start: float, target: float, duration_s: float, time_s: float) -> tuple[float, float]:
    """(value, rate) at time_s of a move from start to target along a half cosine over duration_s."""
    along = math.pi * time_s / duration_s
    return (start + (target - start) * 0.5 * (1.0 - math.cos(along)),
            (target - start) * 0.5 * math.pi / duration_s * math.sin(along))


def _bend_phase_at(phase: tuple, start_rad: float, time_s: float) -> tuple[float, float]:
    if phase[0] == "bend":
        return _half_cosine(start_rad, phase[1], phase[2], time_s)
    if phase[0] == "bend_sine":
        _, amplitude, frequency, _ = phase
        omega = 2.0 * math.pi * frequency
        return start_rad + amplitude * math.sin(omega * time_s), amplitude * omega * math.cos(omega * time_s)
    return start_rad, 0.0
