"""Held-out tracking runs on the plant: a desired tip motion followed without compensation (the
drive moved by the desired displacement) and with it (each step's command from a compensator),
a position command each physics step, by one of two drives (`Drive`): through the plant's command
shaper (`core.plant.CommandShaper`, as a controller's insertion/position_cmd stream is followed,
within the scenario's drive limits), or straight to each command at up to the drive's max_speed
(no acceleration limit, no stream following: as near the compensator alone as the physics steps
allow; set at once, a 2.5 mm jump in 1 ms failed to converge).

Every run starts from the same state: the scenario's phases before its first sine (all of them if
it has none), then an approach stroke that takes the drive back by the fit's amplitude and forward
again (a cosine over APPROACH_S, then APPROACH_REST_S at rest), so that the instrument rests pushed
in, as every model's state assumes after `reset`. The error is the tip's displacement along the
tube from where it rested minus the desired displacement.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from enum import Enum
from typing import Callable, ClassVar, Optional, Union

import numpy as np

from ..compensation import Compensator
from ..core.config import DriveLimits, Scenario
from ..core.plant import CommandShaper
from ..physics import DriveMode, DriveSetpoint, InstrumentInTube, SineProfile
from ..physics.beam import DOFS_PER_NODE, NodeDof

#: The approach stroke before every held-out run (s): the cosine back and forth, then at rest.
APPROACH_S = 1.0
APPROACH_REST_S = 0.2
#: Held-out sine: this fraction of the fit's input amplitude, at this fraction of its frequency
#: (or HELD_OUT_FREQUENCY_HZ where the fit was not a sine), for HELD_OUT_CYCLES cycles.
HELD_OUT_AMPLITUDE = 0.6
HELD_OUT_FREQUENCY = 0.5
HELD_OUT_FREQUENCY_HZ = 0.5
HELD_OUT_CYCLES = 2.0
#: Held-out point-to-point: targets as fractions of the fit's amplitude, each reached by a
#: raised-cosine move of MOVE_S and held for HOLD_S.
POINT_TARGETS = (0.7, -0.3, 0.4, -0.7, 0.0)
MOVE_S = 0.5
HOLD_S = 0.5


@dataclass(frozen=True)
class SineMotion:
    """Desired tip displacement A sin(2 pi f t) (m) for a number of cycles."""

    amplitude_m: float
    frequency_hz: float
    cycles: float
    name: ClassVar[str] = "sine"

    @property
    def duration_s(self) -> float:
        return self.cycles / self.frequency_hz

    def displacement_m(self, time_s: float) -> float:
        return self.amplitude_m * math.sin(2.0 * math.pi * self.frequency_hz * time_s)

    def describe(self) -> dict:
        return {"kind": self.name, "amplitude_m": self.amplitude_m, "frequency_hz": self.frequency_hz, "cycles": self.cycles}


@dataclass(frozen=True)
class PointToPoint:
    """Desired tip displacement (m) stepping from 0 through targets_m, each reached by a
    raised-cosine move of move_s (s) and held for hold_s (s)."""

    targets_m: tuple[float, ...]
    move_s: float
    hold_s: float
    name: ClassVar[str] = "point_to_point"

    @property
    def duration_s(self) -> float:
        return len(self.targets_m) * (self.move_s + self.hold_s)

    def displacement_m(self, time_s: float) -> float:
        leg = min(int(time_s // (self.move_s + self.hold_s)), len(self.targets_m) - 1)
        start = self.targets_m[leg - 1] if leg > 0 else 0.0
        into = min(max(time_s - leg * (self.move_s + self.hold_s), 0.0), self.move_s) / self.move_s
        return start + (self.targets_m[leg] - start) * 0.5 * (1.0 - math.cos(math.pi * into))

    def describe(self) -> dict:
        return {"kind": self.name, "targets_m": list(self.targets_m), "move_s": self.move_s, "hold_s": self.hold_s}


Motion = Union[SineMotion, PointToPoint]


def held_out_motions(amplitude_m: float, fit_frequency_hz: Optional[float]) -> tuple[Motion, ...]:
    """The held-out sine and point-to-point motions for a fit of that input amplitude (m) and
    sine frequency (Hz, None: the fit was not a sine)."""
    frequency = HELD_OUT_FREQUENCY_HZ if fit_frequency_hz is None else HELD_OUT_FREQUENCY * fit_frequency_hz
    return (SineMotion(HELD_OUT_AMPLITUDE * amplitude_m, frequency, HELD_OUT_CYCLES),
            PointToPoint(tuple(f * amplitude_m for f in POINT_TARGETS), MOVE_S, HOLD_S))


def sine_index(scenario: Scenario) -> Optional[int]:
    """Index of the scenario's first sine phase, None without one."""
    return next((i for i, phase in enumerate(scenario.drive.phases) if isinstance(phase, SineProfile)), None)


def run_transient(scenario: Scenario) -> InstrumentInTube:
    """The scenario's model stepped through its phases before the first sine (all without one)."""
    model = scenario.build_model()
    index = sine_index(scenario)
    phases = scenario.drive.phases if index is None else scenario.drive.phases[:index]
    dt = scenario.solver.time_step_s
    for phase in phases:
        for k in range(1, int(round(phase.duration_s / dt)) + 1):
            model.step(phase.setpoint(k * dt), dt)
    return model


class Drive(str, Enum):
    """How a held-out run's commands move the drive."""

    COMMANDED = "commanded"  #: through the plant's command shaper (streamed position commands)
    DIRECT = "direct"  #: straight to each command, at up to the drive's max_speed (no acceleration limit)


@dataclass(frozen=True)
class Tracking:
    """One held-out run: time (s from the motion's start), desired and measured tip displacement
    (m along the tube), the commands and where the drive was (m, insertion)."""

    time_s: np.ndarray
    desired_m: np.ndarray
    travel_m: np.ndarray
    command_m: np.ndarray
    drive_m: np.ndarray

    @property
    def error_m(self) -> np.ndarray:
        return self.travel_m - self.desired_m

    @property
    def rms_m(self) -> float:
        return float(np.sqrt(np.mean(self.error_m**2)))


def _run(model: InstrumentInTube, limits: DriveLimits, dt_s: float, duration_s: float,
         command: Callable[[float], float], drive: Drive) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Step the model for duration_s under position commands command(t) (t from now, s) by the
    drive; returns (times from now, commands, drive positions, tip positions (samples, 2)), the
    first sample before the first step."""
    steps = int(round(duration_s / dt_s))
    shaper = CommandShaper(limits, math.inf, model.insertion_m)
    tip = (DOFS_PER_NODE * (model.instrument.n_nodes - 1)) + np.array([NodeDof.X, NodeDof.Y])
    commands, drives, tips = np.empty(steps + 1), np.empty(steps + 1), np.empty((steps + 1, 2))
    commands[0], drives[0], tips[0] = model.insertion_m, model.insertion_m, model.q[tip]
    for k in range(1, steps + 1):
        commands[k] = command(k * dt_s)
        if drive is Drive.DIRECT:
            reach = limits.max_speed_m_s * dt_s
            setpoint = DriveSetpoint.position(min(max(commands[k], model.insertion_m - reach), model.insertion_m + reach))
        else:
            shaper.accept(DriveMode.POSITION, commands[k], model.time_s)
            setpoint = shaper.setpoint(model.time_s, dt_s, model.insertion_m, float(model.v[0]), model.drive_axial_force_n)
        model.step(setpoint, dt_s)
        drives[k], tips[k] = model.insertion_m, model.q[tip]
    return np.arange(steps + 1) * dt_s, commands, drives, tips


def approach(model: InstrumentInTube, scenario: Scenario, stroke_m: float) -> InstrumentInTube:
    """A copy of model after the approach stroke (module doc; commanded): at rest, pushed in where it was."""
    moved = copy.deepcopy(model)
    start = moved.insertion_m
    dt = scenario.solver.time_step_s
    _run(moved, scenario.limits, dt, APPROACH_S,
         lambda t: start - stroke_m * 0.5 * (1.0 - math.cos(2.0 * math.pi * min(t, APPROACH_S) / APPROACH_S)), Drive.COMMANDED)
    _run(moved, scenario.limits, dt, APPROACH_REST_S, lambda t: start, Drive.COMMANDED)
    return moved


def track(start: InstrumentInTube, scenario: Scenario, motion: Motion, drive: Drive,
          compensator: Optional[Compensator] = None) -> Tracking:
    """Follow the motion from (a copy of) start by the drive: moved by the desired displacement,
    or with the compensator's command for the tip travel it rested at plus the displacement."""
    model = copy.deepcopy(start)
    origin = model.insertion_m
    if compensator is None:
        command = lambda t: origin + motion.displacement_m(t)
    else:
        compensator.reset(origin)
        rest = compensator.output_m
        command = lambda t: compensator.command(rest + motion.displacement_m(t))
    time_s, commands, drives, tips = _run(model, scenario.limits, scenario.solver.time_step_s, motion.duration_s,
                                          command, drive)
    along = scenario.tube.arc_lengths(tips)
    desired = np.array([motion.displacement_m(t) for t in time_s])
    return Tracking(time_s, desired, along - along[0], commands, drives)
