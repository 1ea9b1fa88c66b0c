"""The plant without ROS: commands in, shaped drive setpoints, physics steps, outputs out.

`CommandShaper` turns the latest command of one drive axis (insertion: position, velocity or
force) into one setpoint per physics step, as a motor drive follows a controller's stream of
commands: smoothly, within the speed, acceleration and jerk limits (ruckig's online trajectory
generation, one step at a time), never leaving the insertion range; a command that is not finite or
out of the limits is refused with `CommandRefused`. The spatial model's rotation about the axis has
a second shaper (angle rad, speed rad/s, torque N m, within `DriveLimits.rotation_axis()`). `Plant`
owns the model, keeps the plant's clock monotonic across resets and holds the last good state when
the physics fails. The ROS node (`ros/plant_node.py`)
and re-simulation drive this class; it knows nothing about ROS.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, replace
from typing import Optional

import numpy as np

from ruckig import ControlInterface, InputParameter, OutputParameter, Result, Ruckig, RuckigError, Trajectory

from .config import DriveLimits, Scenario
from ..physics import (
    DriveMode, DriveSetpoint, InstrumentInTube, RotationMode, RotationSetpoint, StepFailure, StepOutput,
)
from ..physics.segments import BendingSection
from ..physics.spatial.element import SpatialDof
from ..physics.spatial.model import SpatialInstrumentInTube


class CommandRefused(ValueError):
    """A command that was not applied; the message says which value and why."""


class Disabled(CommandRefused):
    """A motion command refused because the drive is disabled (`Plant.disable`)."""


@dataclass(frozen=True)
class AxisWords:
    """How a drive axis' refusals name its commands: a prefix ('' or 'rotation '), the units of
    position, speed and load, the name of its load mode and of its speed and load limits."""

    prefix: str
    position_unit: str
    speed_unit: str
    load_unit: str
    load_mode: str
    speed_limit: str
    load_limit: str

    def mode(self, mode: DriveMode) -> str:
        return self.prefix + (self.load_mode if mode is DriveMode.FORCE else mode.value)


INSERTION = AxisWords("", "m", "m/s", "N", "force", "max_speed", "max_force")
ROTATION = AxisWords("rotation ", "rad", "rad/s", "N m", "torque", "max_rotation_speed", "max_torque")
#: A rotation command in the shaper's (insertion) terms, and the shaped setpoint back.
_AS_INSERTION = {RotationMode.POSITION: DriveMode.POSITION, RotationMode.VELOCITY: DriveMode.VELOCITY,
                 RotationMode.TORQUE: DriveMode.FORCE}
_AS_ROTATION = {DriveMode.POSITION: RotationSetpoint.position, DriveMode.FORCE: RotationSetpoint.torque}


@dataclass(frozen=True)
class Command:
    """An accepted insertion command: mode, value (m, m/s or N), when it arrived (plant time, s)
    and whether a velocity command expires after the shaper's timeout (else it holds until the
    next command, as a stream that is sent only when it changes needs); move: a position goal
    reached as one move of its own, not as part of a stream (CRTK's move_jp)."""

    mode: DriveMode
    value: float
    received_s: float
    expires: bool = True
    move: bool = False


class _StreamFit:
    """A parabola fitted by least squares to a stream of position commands, each weighted by
    exp(-age / smoothing_s): where the stream's setpoint is (m), how fast it moves (m/s) and
    how that changes (m/s^2), as of its latest command.

    A parabola, not a line: a line fitted over the last tens of ms lags at every turn of the hand
    (it overshot a 10 mm, 1 Hz sine by 0.5 mm). Until three commands have arrived at different
    instants the fit is a line, until two a point. A stream stands still once its value has not
    changed for 2 smoothing_s (no command, or the same again): its setpoint is then its latest
    value, at rest; after 2 smoothing_s without any command the next one starts a new stream. The
    weighted sums are kept about the latest command (time in units of smoothing_s, value in m from
    it), so that they stay of order one.
    """

    def __init__(self) -> None:
        self.clear()

    def clear(self) -> None:
        self.time_s = -math.inf
        self.value_m = 0.0
        self.moved_s = -math.inf  # when the value last changed
        self.fit = (0.0, 0.0, 0.0)  # offset from the latest value (m), speed (m/s), acceleration (m/s^2)
        self._smoothing_s = 0.0  # taken from the stream's first command
        self._moments = (0.0, 0.0, 0.0, 0.0, 0.0)  # sum of w u^k, k = 0..4
        self._values = (0.0, 0.0, 0.0)  # sum of w u^k x, k = 0..2

    def add(self, time_s: float, value_m: float, smoothing_s: float) -> None:
        """A command of value_m (m) arriving at time_s (s, not before the last one)."""
        age = time_s - self.time_s
        new = age > 2.0 * self._smoothing_s
        if new:
            self.clear()
            self._smoothing_s = smoothing_s
            age = 0.0
        tau = self._smoothing_s
        d = -age / tau  # the old points' times, u, become u + d; their values x become x - shift
        d2 = d * d
        shift = value_m - self.value_m
        m0, m1, m2, m3, m4 = self._moments
        c0, c1, c2 = self._values
        c0, c1, c2 = c0 - shift * m0, c1 - shift * m1, c2 - shift * m2
        decay = math.exp(d)
        m0, m1, m2, m3, m4 = (
            decay * m0 + 1.0,
            decay * (m1 + d * m0),
            decay * (m2 + 2.0 * d * m1 + d2 * m0),
            decay * (m3 + 3.0 * d * m2 + 3.0 * d2 * m1 + d2 * d * m0),
            decay * (m4 + 4.0 * d * m3 + 6.0 * d2 * m2 + 4.0 * d2 * d * m1 + d2 * d2 * m0),
        )
        c0, c1, c2 = decay * c0, decay * (c1 + d * c0), decay * (c2 + 2.0 * d * c1 + d2 * c0)
        self._moments, self._values = (m0, m1, m2, m3, m4), (c0, c1, c2)
        if new or value_m != self.value_m:
            self.moved_s = time_s
        self.time_s, self.value_m = time_s, value_m
        # the normal equations [[m0 m1 m2] [m1 m2 m3] [m2 m3 m4]] (a, b, c) = (c0, c1, c2), by cofactors
        k11, k12, k13 = m2 * m4 - m3 * m3, m2 * m3 - m1 * m4, m1 * m3 - m2 * m2
        det = m0 * k11 + m1 * k12 + m2 * k13
        if det > 1e-9 * m0 * m2 * m4:
            k22, k23, k33 = m0 * m4 - m2 * m2, m1 * m2 - m0 * m3, m0 * m2 - m1 * m1
            a = (k11 * c0 + k12 * c1 + k13 * c2) / det
            b = (k12 * c0 + k22 * c1 + k23 * c2) / det
            c = (k13 * c0 + k23 * c1 + k33 * c2) / det
        elif m0 * m2 - m1 * m1 > 1e-9 * m0 * m2:  # commands at two instants: a line
            b = (m0 * c1 - m1 * c0) / (m0 * m2 - m1 * m1)
            a, c = (c0 - b * m1) / m0, 0.0
        else:  # at one instant: a point
            a, b, c = c0 / m0, 0.0, 0.0
        self.fit = (a, b / tau, 2.0 * c / (tau * tau))

    def line(self, now_s: float) -> tuple[float, float, float]:
        """The stream's setpoint as of now_s: at m at time s, moving at m/s (a tangent of the
        parabola, the same line until the next command if there is no curvature)."""
        offset, speed, accel = self.fit
        if now_s - self.moved_s > 2.0 * self._smoothing_s:
            return self.moved_s, self.value_m, 0.0
        age = now_s - self.time_s
        if accel == 0.0:
            return self.time_s, self.value_m + offset, speed
        return now_s, self.value_m + offset + (speed + 0.5 * accel * age) * age, speed + accel * age


#: The relative move of the drive's acceleration, then of its position, that takes a state off the
#: boundary of ruckig's profiles where ruckig fails (_off_the_boundary).
_RUCKIG_NUDGE = 1e-9
#: How far (m, or rad on the rotation axis) the drive's move may be from a stream's line before it
#: is planned again (CommandShaper._on_course).
_REPLAN_TOLERANCE = 1e-7


class CommandShaper:
    """Drive setpoints from commands, as a motor drive follows them (m, m/s, m/s^2, m/s^3, N; for
    the rotation axis rad, rad/s, rad/s^2, rad/s^3, N m with `ROTATION` words and
    `DriveLimits.rotation_axis()`).

    The drive's reference (position, speed, acceleration) starts where the instrument is, at rest,
    and moves along jerk-limited moves (ruckig, stepped once per physics step) within max_speed,
    max_accel and max_jerk; a move toward a new goal takes at least response_time_s, so that the
    small corrections a stream asks for all the time are made smoothly, not as fast as possible:
    - position: toward the stream's setpoint, a parabola fitted to the recent commands
      (`_StreamFit`), planned in the frame that moves with it, so that a steady stream is followed
      without stopping on each command; a lone command, or the last of a stream that stopped, is
      reached exactly and without overshoot;
    - velocity: the speed ramps to the command, and to 0 once the command is older than timeout_s;
    - force: the force ramps from the drive's force to the command at max_force_rate.
    The insertion range is never left: where the drive could no longer stop inside it, it brakes
    to its end as hard as it may (a force-driven drive is then held there until the next command).
    """

    def __init__(self, limits: DriveLimits, timeout_s: float, position_m: float, words: AxisWords = INSERTION):
        self.limits = limits
        self.timeout_s = timeout_s
        self.words = words
        self._ruckig = Ruckig(1, 1e-3)
        self._plan = InputParameter(1)  # the move under way, relative to the frame of its goal
        self._out = OutputParameter(1)
        self._brake = InputParameter(1)
        self._brake.control_interface = ControlInterface.Velocity
        self._stop = Trajectory(1)
        self._stream = _StreamFit()
        self.reset(position_m)

    def reset(self, position_m: float) -> None:
        """No command: hold position_m at rest."""
        self.command: Optional[Command] = None
        self.reference_m = position_m
        self.reference_speed_m_s = 0.0
        self.reference_accel_m_s2 = 0.0
        #: The force setpoint (N) while force-driven, else None.
        self.force_n: Optional[float] = None
        self._held_at_m: Optional[float] = None
        self._goal: Optional[tuple] = None  # what the move under way is for; another goal re-plans
        self._setup: Optional[tuple] = None  # the plan's interface, response and limits
        self._frame = (0.0, 0.0, 0.0)  # (s, m, m/s): the goal frame is at m at time s, moving at m/s
        self._arrived = False  # whether the move under way has reached its goal (in the goal's frame)
        self._stream.clear()

    @property
    def moving(self) -> bool:
        """Whether a move (a command accepted with move=True) is under way: its goal not reached yet."""
        return self.command is not None and self.command.move and not self._arrived

    def accept(self, mode: DriveMode, value: float, now_s: float, expires: bool = True, move: bool = False) -> Command:
        """Take a new command, or raise CommandRefused naming the value and the limit; move: a
        position command is a lone goal, reached as one move (never joined to a stream)."""
        limits, words = self.limits, self.words
        if not math.isfinite(value):
            raise CommandRefused(f"{words.mode(mode)} command {value} is not a finite number")
        if mode is DriveMode.POSITION and not limits.min_insertion_m <= value <= limits.max_insertion_m:
            raise CommandRefused(f"{words.mode(mode)} command {value:g} {words.position_unit} is outside the insertion "
                                 f"range [{limits.min_insertion_m:g}, {limits.max_insertion_m:g}] {words.position_unit}")
        if mode is DriveMode.VELOCITY and abs(value) > limits.max_speed_m_s:
            raise CommandRefused(f"{words.mode(mode)} command {value:g} {words.speed_unit} exceeds {words.speed_limit} "
                                 f"{limits.max_speed_m_s:g} {words.speed_unit}")
        if mode is DriveMode.FORCE and abs(value) > limits.max_force_n:
            raise CommandRefused(f"{words.mode(mode)} command {value:g} {words.load_unit} exceeds {words.load_limit} "
                                 f"{limits.max_force_n:g} {words.load_unit}")
        if mode is DriveMode.POSITION:
            if move or self.command is None or self.command.mode is not DriveMode.POSITION \
                    or self.command.move or self._jumps(value, now_s):
                self._stream.clear()  # a jump is a new lone target, not a fast part of the stream
            self._stream.add(now_s, value, limits.stream_smoothing_s)
        if move:
            self._goal, self._arrived = None, False  # planned anew: under way until it arrives
        self._held_at_m = None
        self.command = Command(mode, value, now_s, expires, move and mode is DriveMode.POSITION)
        return self.command

    def _jumps(self, value_m: float, now_s: float) -> bool:
        """Whether a position command lies farther from where the stream is heading than the drive
        could go at max_speed over the stream's smoothing time: a step in the commands (a
        compensator's, an operator's), which the drive should reach as one move, without
        extrapolating the step's apparent speed past it."""
        start_s, position_m, speed_m_s = self._stream.line(now_s)
        if not math.isfinite(start_s):
            return False
        expected_m = position_m + speed_m_s * (now_s - start_s)
        return abs(value_m - expected_m) > self.limits.max_speed_m_s * self.limits.stream_smoothing_s

    def setpoint(self, now_s: float, dt_s: float, insertion_m: float, speed_m_s: float,
                 drive_force_n: float = 0.0) -> DriveSetpoint:
        """The setpoint for the step from now_s to now_s + dt_s, given where the drive is and the
        axial force it applies (N; a force command ramps from it)."""
        command, limits = self.command, self.limits
        if self._ruckig.delta_time != dt_s:
            self._ruckig.delta_time = dt_s
            self._goal = None
        if command is not None and command.mode is DriveMode.FORCE and self._held_at_m is None:
            # moving freely: where the drive will be after this step, if its speed changes as in the last
            accel = 0.0 if self.force_n is None else (speed_m_s - self.reference_speed_m_s) / dt_s
            self.reference_m, self.reference_speed_m_s, self.reference_accel_m_s2 = insertion_m, speed_m_s, 0.0
            self._goal = None
            end = self._end_passed(insertion_m + (speed_m_s + 0.5 * accel * dt_s) * dt_s, speed_m_s + accel * dt_s, 0.0)
            if end is None:
                start = drive_force_n if self.force_n is None else self.force_n
                change = limits.max_force_rate_n_s * dt_s
                self.force_n = min(max(command.value, start - change), start + change)
                return DriveSetpoint.force(self.force_n)
            self._held_at_m = end
        self.force_n = None
        if command is None:
            return DriveSetpoint.position(self.reference_m)
        if self._held_at_m is not None:
            state = self._move((0.0, self._held_at_m, 0.0), now_s, None)
        elif command.mode is DriveMode.POSITION:
            state = self._move(self._stream.line(now_s), now_s, limits.response_time_s)
        else:
            fresh = not command.expires or now_s - command.received_s <= self.timeout_s
            state = self._change_speed(command.value if fresh else 0.0)
        end = self._end_passed(*state)
        if end is not None:
            state = self._move((0.0, end, 0.0), now_s, None)
        position = min(max(state[0], limits.min_insertion_m), limits.max_insertion_m)  # the brake keeps inside
        self.reference_m, self.reference_speed_m_s, self.reference_accel_m_s2 = position, state[1], state[2]
        return DriveSetpoint.position(position)

    def _start(self, goal: tuple, interface: ControlInterface, position_m: float, speed_m_s: float,
               response_s: Optional[float]) -> InputParameter:
        """A new move from the reference, given in the goal's frame (position_m, speed_m_s: the
        reference's there), lasting at least response_s (None: as short as the limits allow)."""
        plan, limits = self._plan, self.limits
        setup = (interface, response_s, limits)
        if setup != self._setup:  # only what changed: each value handed to ruckig costs 0.2 us
            plan.control_interface = interface
            plan.target_position = [0.0]
            plan.target_velocity = [0.0]
            plan.max_acceleration = [limits.max_accel_m_s2]
            plan.max_jerk = [limits.max_jerk_m_s3]
            plan.minimum_duration = response_s
            self._setup = setup
        plan.current_position = [position_m]
        plan.current_velocity = [speed_m_s]
        plan.current_acceleration = [self.reference_accel_m_s2]
        self._goal = goal
        self._arrived = False
        return plan

    def _step(self) -> Result:
        result = _off_the_boundary(self._ruckig.update, self._plan, self._out)
        self._out.pass_to_input(self._plan)  # unchanged input: ruckig goes on along the same move
        return result

    def _move(self, line: tuple[float, float, float], now_s: float,
              response_s: Optional[float]) -> tuple[float, float, float]:
        """One step toward a goal on the line (s, m, m/s: at m at time s, moving at m/s), planned in
        the frame moving with it, where the goal stands still, so that the drive settles on a
        moving goal rather than arriving where it was (m, m/s, m/s^2 at the step's end)."""
        limits = self.limits
        max_speed = limits.max_speed_m_s
        goal = (line, response_s, limits)
        if goal != self._goal and not self._on_course(goal, now_s):
            # a goal faster than the drive is chased at max_speed: the frame leaves ruckig room to move
            speed = min(max(line[2], -0.99 * max_speed), 0.99 * max_speed)
            at = line[1] + speed * (now_s - line[0])
            self._frame = (now_s, at, speed)
            plan = self._start(goal, ControlInterface.Position, self.reference_m - at, self.reference_speed_m_s - speed,
                               response_s)
            plan.max_velocity = [max_speed - speed]
            plan.min_velocity = [-max_speed - speed]
        since, at, speed = self._frame
        at += speed * (now_s + self._ruckig.delta_time - since)
        if self._arrived or self._step() == Result.Finished:
            self._arrived = True  # at rest in the frame until the next plan: ruckig has nothing left to do
            return at, speed, 0.0
        out = self._out
        return out.new_position[0] + at, out.new_velocity[0] + speed, out.new_acceleration[0]

    def _on_course(self, goal: tuple, now_s: float) -> bool:
        """Whether the move under way (its frame) is still the one that goal's line asks for: the
        same response and limits, and its frame within _REPLAN_TOLERANCE of the line's now and over
        the response time. A stream's line is a tangent of its fitted parabola, which moves a little
        at every step even when the stream is straight; re-planning on each costs ruckig a new
        trajectory (about 8 us, the physics step's time at 10 elements)."""
        if self._goal is None or self._goal[1:] != goal[1:]:
            return False
        line, max_speed = goal[0], goal[2].max_speed_m_s
        since, at, speed = self._frame
        line_speed = min(max(line[2], -0.99 * max_speed), 0.99 * max_speed)
        apart = line[1] + line_speed * (now_s - line[0]) - (at + speed * (now_s - since))
        return abs(apart) + abs(line_speed - speed) * (goal[1] or 0.0) <= _REPLAN_TOLERANCE

    def _change_speed(self, target_speed_m_s: float) -> tuple[float, float, float]:
        """One step of changing speed to target_speed_m_s (m, m/s, m/s^2 at the step's end)."""
        goal = (target_speed_m_s, self.limits)
        if goal != self._goal:
            plan = self._start(goal, ControlInterface.Velocity, self.reference_m, self.reference_speed_m_s,
                               self.limits.response_time_s)
            plan.target_velocity = [target_speed_m_s]
        finished = self._step() == Result.Finished
        out = self._out
        if finished:
            return out.new_position[0], target_speed_m_s, 0.0
        return out.new_position[0], out.new_velocity[0], out.new_acceleration[0]

    def _end_passed(self, position_m: float, speed_m_s: float, accel_m_s2: float) -> Optional[float]:
        """The end of the insertion range a drive in this state would pass braking as hard as it
        may (m), or None if it can stop inside."""
        limits = self.limits
        low, high = limits.min_insertion_m, limits.max_insertion_m
        accel, jerk = limits.max_accel_m_s2, limits.max_jerk_m_s3
        # at most this fast, for at most this long, while braking (|accel| <= max_accel)
        fastest = abs(speed_m_s) + 0.5 * accel_m_s2 * accel_m_s2 / jerk
        longest = (abs(accel_m_s2) + 2.0 * accel) / jerk + fastest / accel
        if low + fastest * longest < position_m < high - fastest * longest:
            return None
        brake = self._brake
        brake.current_position = [position_m]
        brake.current_velocity = [speed_m_s]
        brake.current_acceleration = [min(max(accel_m_s2, -accel), accel)]
        brake.target_velocity = [0.0]
        brake.max_acceleration = [accel]
        brake.max_jerk = [jerk]
        _off_the_boundary(self._ruckig.calculate, brake, self._stop)
        reach = self._stop.position_extrema[0]
        if reach.max > high:
            return high
        if reach.min < low:
            return low
        return None


def _off_the_boundary(call, plan: InputParameter, result):
    """ruckig's call(plan, result); if ruckig fails, the same with the current acceleration moved by
    _RUCKIG_NUDGE of itself (and 1e-12 m/s^2), then also the current position (and 1e-15 m).

    Ruckig (0.19) fails on some states that lie exactly on the boundary between two of its profiles,
    and its own steps reach them: braking at max_jerk to rest, v = a^2 / (2 max_jerk), a stream's
    goal a fraction of a millimetre away; at rest exactly as far from the goal as a move whose
    acceleration just reaches max_accel, 2 max_accel^3 / max_jerk^2 (0.2 mm). Off the boundary by
    1e-9 of the acceleration or of the distance, it plans the same move (positions agree to about
    1e-13 m). A RuckigError that remains names the state it failed on, to replay it.
    """
    try:
        return call(plan, result)
    except RuckigError as failure:
        failed = f"{str(failure).strip().splitlines()[0].removesuffix(' input:')} {_described(plan)}"
    for nudged, at_least in (("current_acceleration", 1e-12), ("current_position", 1e-15)):
        setattr(plan, nudged, [getattr(plan, nudged)[0] * (1.0 + _RUCKIG_NUDGE) + at_least])
        try:
            return call(plan, result)
        except RuckigError:
            pass
    raise RuckigError(failed)


def _described(plan: InputParameter) -> str:
    """A ruckig input in full (repr: enough digits to replay it)."""
    fields = ("control_interface", "current_position", "current_velocity", "current_acceleration", "target_position",
              "target_velocity", "max_velocity", "min_velocity", "max_acceleration", "max_jerk", "minimum_duration")
    return "(on " + ", ".join(f"{name} {getattr(plan, name)!r}" for name in fields) + ")"


class BendMode(str, enum.Enum):
    """A command of the tube's bending section: its angle (rad) or its rate (rad/s), or the same of
    its bending plane (the spatial model's, where it steers the plane). An effort is always refused
    (the section is steered by angle), named so that a joint command that gives one is told why."""

    POSITION = "bend position"
    VELOCITY = "bend velocity"
    EFFORT = "bend effort"
    PLANE_POSITION = "bend_plane position"
    PLANE_VELOCITY = "bend_plane velocity"
    PLANE_EFFORT = "bend_plane effort"


#: The bending section's joints, in joint_states' order after the drive's.
BEND_JOINT = "bend"
BEND_PLANE_JOINT = "bend_plane"


def bend_joints(scenario: Scenario) -> tuple[str, ...]:
    """The joints of the scenario's bending section that its plant steers: none without one; bend
    (set_bend); bend and bend_plane where the model also turns the section's plane (the spatial
    model's set_bend_plane)."""
    if scenario.bending is None:
        return ()
    model = SpatialInstrumentInTube if scenario.spatial else InstrumentInTube
    return (BEND_JOINT, BEND_PLANE_JOINT) if model.turns_bend_plane() else (BEND_JOINT,)


class BendShaper:
    """One axis of the bending section's drive (its angle, or its plane's): the latest position
    command is reached at max_rate_rad_s (a constant rate, then at rest on it); a velocity command
    moves it at that rate until a limit (expiring after timeout_s unless held). Commands outside
    [low_rad, high_rad] or faster than max_rate_rad_s are refused. `where` names the limits'
    keys in refusals."""

    def __init__(self, joint: str, low_rad: float, high_rad: float, max_rate_rad_s: float, angle_rad: float,
                 timeout_s: float, where: str):
        self.joint, self.low_rad, self.high_rad, self.max_rate_rad_s = joint, low_rad, high_rad, max_rate_rad_s
        self.timeout_s, self.where = timeout_s, where
        self.reset(angle_rad)

    def reset(self, angle_rad: float) -> None:
        """No command: at rest at angle_rad."""
        self.angle_rad, self.rate_rad_s = angle_rad, 0.0
        self.command: Optional[Command] = None

    def accept(self, velocity: bool, value: float, now_s: float, expires: bool = True) -> Command:
        """Take a position (rad) or, velocity, a rate (rad/s) command, or raise CommandRefused
        naming the value and the limit."""
        mode = f"{self.joint} {'velocity' if velocity else 'position'}"
        if not math.isfinite(value):
            raise CommandRefused(f"{mode} command {value} is not a finite number")
        if velocity and abs(value) > self.max_rate_rad_s:
            raise CommandRefused(f"{mode} command {value:g} rad/s exceeds the section's max rate "
                                 f"{self.max_rate_rad_s:g} rad/s ({self.where}.max_rate_deg_s)")
        if not velocity and not self.low_rad <= value <= self.high_rad:
            raise CommandRefused(f"{mode} command {value:g} rad is outside the section's limits [{self.low_rad:g}, "
                                 f"{self.high_rad:g}] rad ({self.where}.min_angle_deg, max_angle_deg)")
        self.command = Command(DriveMode.VELOCITY if velocity else DriveMode.POSITION, value, now_s, expires)
        return self.command

    def advance(self, now_s: float, dt_s: float) -> bool:
        """Move over the step from now_s to now_s + dt_s (angle_rad: at its end; rate_rad_s: over
        it); whether the angle or the rate changed."""
        command, angle = self.command, self.angle_rad
        if command is None:
            target = angle
        elif command.mode is DriveMode.POSITION:
            target = command.value
        elif command.expires and now_s - command.received_s > self.timeout_s:
            target = angle
        else:
            target = min(max(angle + command.value * dt_s, self.low_rad), self.high_rad)
        largest = self.max_rate_rad_s * dt_s
        new = target if abs(target - angle) <= largest else angle + math.copysign(largest, target - angle)
        rate = (new - angle) / dt_s
        changed = new != angle or rate != self.rate_rad_s
        self.angle_rad, self.rate_rad_s = new, rate
        return changed


def bend_shapers(bending: BendingSection, joints: tuple[str, ...], timeout_s: float) -> tuple[BendShaper, ...]:
    """The shapers of the bending section's joints (`bend_joints`): its angle within its limits, its
    plane without limits, both at most at its max rate."""
    where = f"tube.segments[{bending.segment_index}].bending"
    limits = {BEND_JOINT: (bending.min_angle_rad, bending.max_angle_rad, bending.angle_rad),
              BEND_PLANE_JOINT: (-math.inf, math.inf, bending.plane_rad)}
    return tuple(BendShaper(joint, *limits[joint][:2], bending.max_rate_rad_s, limits[joint][2], timeout_s, where)
                 for joint in joints)


def steps_per_output(time_step_s: float, publish_rate_hz: float) -> int:
    """Physics steps per published output at publish_rate_hz (of simulated time; at least 1)."""
    return max(1, round(1.0 / (time_step_s * publish_rate_hz)))


class Plant:
    """The instrument in the tube stepped at a fixed time step under shaped commands.

    time_s is the plant's clock (s): it starts at 0 and never goes back, also across reset().
    The spatial model has a second drive axis, the rotation about the entry tangent (X):
    `rotation_shaper` (None for the planar model) shapes its commands (RotationMode: rad, rad/s,
    N m) as `shaper` does the insertion's.
    A tube's bending section is steered as further joints (`bend_joints`: bend, and bend_plane where
    the model turns its plane), each by a `BendShaper` (`bend_shapers`, BendMode commands), the
    section set to their angles before each step.
    A step that fails even with substeps leaves the last good state and sets `fault` (a message);
    the plant then stays put until reset().
    """

    def __init__(self, scenario: Scenario, time_step_s: float, command_timeout_s: float = 0.5):
        if not time_step_s > 0.0:
            raise ValueError(f"time_step_s must be > 0, got {time_step_s}")
        self.scenario = scenario
        self.time_step_s = time_step_s
        self.model: InstrumentInTube | SpatialInstrumentInTube = scenario.build_model()
        self.model.load_kernels(time_step_s)  # now, not in a real-time step
        self.shaper = CommandShaper(scenario.limits, command_timeout_s, self.model.insertion_m)
        self.rotation_shaper: Optional[CommandShaper] = None
        if isinstance(self.model, SpatialInstrumentInTube):
            self.rotation_shaper = CommandShaper(scenario.limits.rotation_axis(), command_timeout_s,
                                                 self.model.rotation_rad, ROTATION)
        #: The bending section's joints the plant steers (bend_joints), and their shapers.
        self.bend_joints = bend_joints(scenario)
        self.bend_shapers = bend_shapers(scenario.bending, self.bend_joints, command_timeout_s) if self.bend_joints else ()
        self.steps = 0
        self.fault: Optional[str] = None
        #: Whether the drive takes motion commands (disable() holds it and refuses them).
        self.enabled = True

    @property
    def time_s(self) -> float:
        return self.model.time_s

    @property
    def limits(self) -> DriveLimits:
        """The drive's limits now: the config's, as changed by set_limits."""
        return self.shaper.limits

    def set_limits(self, **changes: float) -> None:
        """Change drive limits (DriveLimits fields by name, in their units: max_speed_m_s,
        max_accel_m_s2, and for the spatial model's rotation max_rotation_speed_rad_s,
        max_rotation_accel_rad_s2) from the next step on."""
        rotation = {"max_rotation_speed_rad_s", "max_rotation_accel_rad_s2", "max_torque_nm"}
        if self.rotation_shaper is None and rotation & changes.keys():
            raise CommandRefused(f"{', '.join(sorted(rotation & changes.keys()))}: the planar model has no drive "
                                 "about the axis (instrument.model: spatial has)")
        self.shaper.limits = replace(self.shaper.limits, **changes)
        if self.rotation_shaper is not None:
            self.rotation_shaper.limits = self.shaper.limits.rotation_axis()

    def set_command_timeout(self, timeout_s: float) -> None:
        """How old a velocity command may be before the drive (both axes) comes to rest, s, from the next step on."""
        self.shaper.timeout_s = timeout_s
        if self.rotation_shaper is not None:
            self.rotation_shaper.timeout_s = timeout_s
        for shaper in self.bend_shapers:
            shaper.timeout_s = timeout_s

    def command(self, mode: DriveMode | RotationMode | BendMode, value: float, expires: bool = True,
                move: bool = False) -> Command:
        """Apply an insertion command (DriveMode), a rotation command (RotationMode; the Command
        has it in the insertion's terms, a torque as FORCE) or a bending section's (BendMode: rad,
        rad/s; a position is always reached as one move) from the next step on (raises
        CommandRefused, Disabled while disabled); expires=False: a velocity command holds until the
        next one instead of timing out; move: a position goal reached as one move (`moving` until
        it arrives)."""
        if not self.enabled:
            raise Disabled(f"{mode.value} command {value:g} refused: the drive is disabled (enable it first)")
        if isinstance(mode, BendMode):
            shaper = self._bend_shaper(mode)
            if mode in (BendMode.EFFORT, BendMode.PLANE_EFFORT):
                raise CommandRefused(f"{mode.value} command {value:g}: the bending section is steered by its angle "
                                     "(a position, rad) or its rate (a velocity, rad/s), not by a moment")
            return shaper.accept(mode in (BendMode.VELOCITY, BendMode.PLANE_VELOCITY), value, self.time_s, expires)
        if isinstance(mode, RotationMode):
            if self.rotation_shaper is None:
                raise CommandRefused(f"rotation {mode.value} command {value:g}: the planar model has no drive about "
                                     "the axis (instrument.model: spatial has)")
            return self.rotation_shaper.accept(_AS_INSERTION[mode], value, self.time_s, expires, move)
        return self.shaper.accept(mode, value, self.time_s, expires, move)

    def _bend_shaper(self, mode: BendMode) -> BendShaper:
        """The shaper of the bending section's joint that mode commands (CommandRefused if the plant has none)."""
        joint = BEND_PLANE_JOINT if mode.value.startswith(BEND_PLANE_JOINT) else BEND_JOINT
        if joint in self.bend_joints:
            return self.bend_shapers[self.bend_joints.index(joint)]
        if self.scenario.bending is None:
            raise CommandRefused(f"{mode.value} command: the tube has no bending section (a segment bending: {{...}})")
        raise CommandRefused(f"{mode.value} command: the {self.scenario.model.value} model does not steer its bending "
                             "section's " + ("plane" if joint == BEND_PLANE_JOINT else "angle"))

    @property
    def shapers(self) -> tuple[CommandShaper, ...]:
        """The drive's shapers: the insertion's, then the rotation's (spatial model)."""
        return (self.shaper,) if self.rotation_shaper is None else (self.shaper, self.rotation_shaper)

    def disable(self) -> None:
        """Bring each axis to rest where it is (within its limits) and hold it there, refusing motion
        commands (Disabled) until enable()."""
        for shaper in self.shapers:
            shaper.accept(DriveMode.VELOCITY, 0.0, self.time_s, expires=False)
        for bend in self.bend_shapers:
            bend.accept(True, 0.0, self.time_s, expires=False)
        self.enabled = False

    def enable(self) -> None:
        """Take motion commands again (the drive holds until the next one)."""
        self.enabled = True

    @property
    def moving(self) -> bool:
        """Whether a move (command(..., move=True)) is under way on either axis."""
        return any(shaper.moving for shaper in self.shapers)

    def step(self) -> bool:
        """One physics step; False (and nothing changes) if the plant is faulted or the step fails."""
        if self.fault is not None:
            return False
        model = self.model
        try:
            setpoint = self.shaper.setpoint(self.time_s, self.time_step_s, model.insertion_m, float(model.v[0]),
                                            model.drive_axial_force_n)
            if self.rotation_shaper is not None:
                turn = self.rotation_shaper.setpoint(self.time_s, self.time_step_s, model.rotation_rad,
                                                     float(model.v[SpatialDof.RX]), model.drive_torque_nm)
                setpoint = DriveSetpoint(setpoint.mode, setpoint.value, _AS_ROTATION[turn.mode](turn.value))
        except RuckigError as failure:
            self.fault = f"the drive's trajectory generator (ruckig) failed at t = {self.time_s:.6f} s: {failure}"
            return False
        steered = [(shaper.angle_rad, shaper.rate_rad_s) for shaper in self.bend_shapers]
        if steered and any([shaper.advance(self.time_s, self.time_step_s) for shaper in self.bend_shapers]):
            self._steer()
        try:
            model.step(setpoint, self.time_step_s)
        except StepFailure as failure:
            self.fault = str(failure)
            if steered:
                for shaper, (angle, rate) in zip(self.bend_shapers, steered):
                    shaper.angle_rad, shaper.rate_rad_s = angle, rate
                self._steer()  # the tube where the last good state has it
            return False
        self.steps += 1
        return True

    def _steer(self) -> None:
        """Set the model's bending section to its shapers' angles: the one place that does."""
        for joint, shaper in zip(self.bend_joints, self.bend_shapers):
            if joint == BEND_JOINT:
                self.model.set_bend(shaper.angle_rad, shaper.rate_rad_s)
            else:
                self.model.set_bend_plane(shaper.angle_rad, shaper.rate_rad_s)

    def reset(self) -> None:
        """Back to the configured initial state and no command; the clock keeps running forward."""
        bending = self.scenario.bending
        for joint, shaper in zip(self.bend_joints, self.bend_shapers):
            shaper.reset(bending.angle_rad if joint == BEND_JOINT else bending.plane_rad)
        if self.bend_shapers:
            self._steer()
        self.model.reset(self.time_s)
        self.shaper.reset(self.model.insertion_m)
        if self.rotation_shaper is not None:
            self.rotation_shaper.reset(self.model.rotation_rad)
        self.fault = None

    def output(self) -> StepOutput:
        """The outputs at the current state, stamped with the plant's clock, with the drive's
        setpoint of each axis (its shaper's reference position and speed; its force or torque
        command while force-driven, else what the drive applies)."""
        out = self.model.output()
        efforts = (float(out.drive_force_n[0]), getattr(out, "drive_torque_nm", 0.0))
        setpoint = [(shaper.reference_m, shaper.reference_speed_m_s, effort if shaper.force_n is None else shaper.force_n)
                    for shaper, effort in zip(self.shapers, efforts)]
        # set on the new, unshared output: dataclasses.replace would cost 20 us, a physics step's time
        object.__setattr__(out, "drive_setpoint", np.array(setpoint))
        object.__setattr__(out, "bend_state", self._bend_state() if self.bend_shapers else _NO_BEND)
        return out

    def _bend_state(self) -> np.ndarray:
        """(joints, 3): each bending joint's angle (rad), rate (rad/s) and effort (N m): bend's the
        moment holding the section at its angle (model.bend_moment_nm), bend_plane's 0 (not modelled)."""
        return np.array([(shaper.angle_rad, shaper.rate_rad_s,
                          self.model.bend_moment_nm() if joint == BEND_JOINT else 0.0)
                         for joint, shaper in zip(self.bend_joints, self.bend_shapers)])


#: StepOutput.bend_state of a plant without a bending section.
_NO_BEND = np.zeros((0, 3))
_NO_BEND.flags.writeable = False
