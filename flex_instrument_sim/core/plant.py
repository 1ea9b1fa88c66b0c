"""The plant without ROS: commands in, shaped drive setpoints, physics steps, outputs out.

`CommandShaper` turns the latest insertion command (position, velocity or force) into one drive
setpoint per physics step: positions are approached within the speed and acceleration limits, a
velocity command that goes stale brings the drive to rest, and a command that is not finite or out
of the limits is refused with `CommandRefused`. `Plant` owns the model, keeps the plant's clock
monotonic across resets and holds the last good state when the physics fails. The ROS node
(`ros/plant_node.py`) and re-simulation drive this class; it knows nothing about ROS.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Optional

from .config import DriveLimits, Scenario
from ..physics import DriveMode, DriveSetpoint, InstrumentInTube, StepFailure, StepOutput


class CommandRefused(ValueError):
    """A command that was not applied; the message says which value and why."""


@dataclass(frozen=True)
class Command:
    """An accepted insertion command: mode, value (m, m/s or N) and when it arrived (plant time, s)."""

    mode: DriveMode
    value: float
    received_s: float


class CommandShaper:
    """Drive setpoints from commands, within the limits (m/s, m/s^2, m, N).

    The drive's reference (position and speed) starts where the instrument is; in position mode it
    moves toward the command with a trapezoidal speed profile that stops on the target; in velocity
    mode its speed ramps to the command, and back to 0 once the command is older than timeout_s;
    the insertion range is never left.
    """

    def __init__(self, limits: DriveLimits, timeout_s: float, position_m: float):
        self.limits = limits
        self.timeout_s = timeout_s
        self.reset(position_m)

    def reset(self, position_m: float) -> None:
        """No command: hold position_m at rest."""
        self.command: Optional[Command] = None
        self.reference_m = position_m
        self.reference_speed_m_s = 0.0

    def accept(self, mode: DriveMode, value: float, now_s: float) -> Command:
        """Take a new command, or raise CommandRefused naming the value and the limit."""
        limits = self.limits
        if not math.isfinite(value):
            raise CommandRefused(f"{mode.value} command {value} is not a finite number")
        if mode is DriveMode.POSITION and not limits.min_insertion_m <= value <= limits.max_insertion_m:
            raise CommandRefused(f"position command {value:g} m is outside the insertion range "
                                 f"[{limits.min_insertion_m:g}, {limits.max_insertion_m:g}] m")
        if mode is DriveMode.VELOCITY and abs(value) > limits.max_speed_m_s:
            raise CommandRefused(f"velocity command {value:g} m/s exceeds max_speed {limits.max_speed_m_s:g} m/s")
        if mode is DriveMode.FORCE and abs(value) > limits.max_force_n:
            raise CommandRefused(f"force command {value:g} N exceeds max_force {limits.max_force_n:g} N")
        self.command = Command(mode, value, now_s)
        return self.command

    def setpoint(self, now_s: float, dt_s: float, insertion_m: float, speed_m_s: float) -> DriveSetpoint:
        """The setpoint for the step from now_s to now_s + dt_s, given where the drive is."""
        command = self.command
        if command is not None and command.mode is DriveMode.FORCE:
            self.reference_m, self.reference_speed_m_s = insertion_m, speed_m_s
            return DriveSetpoint.force(command.value)
        if command is None:
            target_speed = 0.0
        elif command.mode is DriveMode.POSITION:
            target_speed = self._speed_toward(command.value, dt_s)
        elif now_s - command.received_s > self.timeout_s:
            target_speed = 0.0
        else:
            target_speed = command.value
        change = self.limits.max_accel_m_s2 * dt_s
        speed = min(max(target_speed, self.reference_speed_m_s - change), self.reference_speed_m_s + change)
        position = self.reference_m + speed * dt_s
        if command is not None and command.mode is DriveMode.POSITION:
            if (position - command.value) * (self.reference_m - command.value) <= 0.0:
                position, speed = command.value, 0.0  # arrived: stop on the target
        low, high = self.limits.min_insertion_m, self.limits.max_insertion_m
        if not low <= position <= high:
            position, speed = min(max(position, low), high), 0.0
        self.reference_m, self.reference_speed_m_s = position, speed
        return DriveSetpoint.position(position)

    def _speed_toward(self, target_m: float, dt_s: float) -> float:
        """Fastest speed (m/s) that still stops on target_m braking at max_accel in steps of dt_s,
        at most max_speed, and never past the target within one step."""
        error = target_m - self.reference_m
        brake = self.limits.max_accel_m_s2 * dt_s
        # v dt + v^2 / (2 a) + (a dt) v / (2 a) <= |error|: the discrete stopping distance from v.
        stopping = -0.5 * brake + math.sqrt(0.25 * brake * brake + 2.0 * self.limits.max_accel_m_s2 * abs(error))
        return math.copysign(min(self.limits.max_speed_m_s, stopping, abs(error) / dt_s), error)


class Plant:
    """The instrument in the tube stepped at a fixed time step under shaped commands.

    time_s is the plant's clock (s): it starts at 0 and never goes back, also across reset().
    A step that fails even with substeps leaves the last good state and sets `fault` (a message);
    the plant then stays put until reset().
    """

    def __init__(self, scenario: Scenario, time_step_s: float, command_timeout_s: float = 0.5):
        if not time_step_s > 0.0:
            raise ValueError(f"time_step_s must be > 0, got {time_step_s}")
        self.scenario = scenario
        self.time_step_s = time_step_s
        self.model: InstrumentInTube = scenario.build_model()
        # One step and back: the compiled kernels load now, not in the first real-time step.
        self.model.step(DriveSetpoint.position(self.model.insertion_m), time_step_s)
        self.model.reset()
        self.shaper = CommandShaper(scenario.limits, command_timeout_s, self.model.insertion_m)
        self.steps = 0
        self.fault: Optional[str] = None

    @property
    def time_s(self) -> float:
        return self.model.time_s

    def set_speed_limits(self, max_speed_m_s: float, max_accel_m_s2: float) -> None:
        """Change the drive's speed (m/s) and acceleration (m/s^2) limits from the next step."""
        self.shaper.limits = replace(self.shaper.limits, max_speed_m_s=max_speed_m_s, max_accel_m_s2=max_accel_m_s2)

    def command(self, mode: DriveMode, value: float) -> Command:
        """Apply an insertion command from the next step on (raises CommandRefused)."""
        return self.shaper.accept(mode, value, self.time_s)

    def step(self) -> bool:
        """One physics step; False (and nothing changes) if the plant is faulted or the step fails."""
        if self.fault is not None:
            return False
        model = self.model
        setpoint = self.shaper.setpoint(self.time_s, self.time_step_s, model.insertion_m, float(model.v[0]))
        try:
            model.step(setpoint, self.time_step_s)
        except StepFailure as failure:
            self.fault = str(failure)
            return False
        self.steps += 1
        return True

    def reset(self) -> None:
        """Back to the configured initial state and no command; the clock keeps running forward."""
        self.model.reset(self.time_s)
        self.shaper.reset(self.model.insertion_m)
        self.fault = None

    def output(self) -> StepOutput:
        """The outputs at the current state, stamped with the plant's clock."""
        return self.model.output()
