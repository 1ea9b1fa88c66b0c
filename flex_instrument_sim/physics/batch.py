"""Many planar instruments in the same tube stepped at once: one compiled call advances all of
them by a number of physics steps (a control period), in parallel over the instruments (numba
prange), each under its own velocity command followed by a jerk-limited drive, and then reads each
out (`Reading`: insertion, drive velocity and force, tip position and its travel along the tube).

The learning environments (`flex_instrument_sim.gym`) use it for one instrument as for many, so a
single environment and a batch of them step with the same arithmetic. Each instrument's arrays are
those of the model's compiled step (`InstrumentInTube.kernel_arrays`), stacked along a first axis;
the step is `kernels.dynamic_step`, the same as `InstrumentInTube.step`'s, with the same halving of
a step that does not converge (`model.advance_in_halves`) and the same last resort where even that
fails (`model.advance_backtracking`), written as loops in the kernel.

The drive (`follow_velocity`) is the motor drive of a velocity command as a compiled follower,
not the Python command shaper of the plant (`core.plant.CommandShaper`): its reference speed
ramps to the command, the acceleration changing at most at max_jerk up to max_accel and easing
off so as to meet the command exactly, without overshoot; near the ends of the insertion range it
slows down as it could still stop there at max_accel (the position is then held inside the range).
One instrument is stepped in one thread (`step_each`), many in parallel (`step_batch`): the same
compiled work per instrument (`_step_instrument`). The threads are numba's threading layer's: TBB
where it is installed (a dependency of this package), whose work stealing lets the calling thread
finish what a thread held off its core by other processes has not started.
"""

from __future__ import annotations

import math
from dataclasses import replace
from enum import auto

import numpy as np
from numba import njit, prange

from . import kernels as K
from .beam import DOFS_PER_NODE, NodeDof
from .jit import BoundKernels, compiled_entry, inline_kernel, kernel
from .layout import Indices
from .drive import DriveMode
from .model import InitialShape, InstrumentInTube
from .tube import QUINTIC_COEFFS, closest_point_kernel, foot_arc_length


class Reference(Indices):
    """Entries of a drive's reference state: insertion (m), speed (m/s), acceleration (m/s^2)."""

    X = auto()
    V = auto()
    A = auto()


N_REFERENCE = len(Reference)


class FollowerLimit(Indices):
    """Entries of the follower's limits: speed (m/s), acceleration (m/s^2), jerk (m/s^3) and the
    insertion range (m)."""

    MAX_SPEED = auto()
    MAX_ACCEL = auto()
    MAX_JERK = auto()
    MIN_X = auto()
    MAX_X = auto()


N_FOLLOWER_LIMITS = len(FollowerLimit)


@inline_kernel
def follow_velocity(reference, command_m_s, limits, h):
    """Advance the drive's reference (Reference: m, m/s, m/s^2) by h (s) toward the speed
    command_m_s (m/s), jerk-limited (FollowerLimit)."""
    max_speed, max_accel = limits[FollowerLimit.MAX_SPEED], limits[FollowerLimit.MAX_ACCEL]
    max_jerk = limits[FollowerLimit.MAX_JERK]
    low, high = limits[FollowerLimit.MIN_X], limits[FollowerLimit.MAX_X]
    x, v, a = reference[Reference.X], reference[Reference.V], reference[Reference.A]
    goal = min(max(command_m_s, -max_speed), max_speed)
    # the fastest speed from which the drive still stops at the end it moves toward
    goal = min(goal, math.sqrt(2.0 * max_accel * max(high - x, 0.0)))
    goal = max(goal, -math.sqrt(2.0 * max_accel * max(x - low, 0.0)))
    gap = goal - v
    if abs(gap) <= 0.5 * max_jerk * h * h and abs(a) <= max_jerk * h:
        a_new = 0.0
        v_new = goal
        x_new = x + 0.5 * (v + goal) * h
    else:
        # The acceleration a_new to end this step with: the speed still to gain after it, gap - h (a +
        # a_new) / 2, is what easing a_new off to 0 at max_jerk gains, a_new^2 / (2 max_jerk) + h a_new / 2
        # (steps of h, trapezoidal): the goal is met without overshoot. Worked with |gap| (sign).
        sign = 1.0 if gap > 0.0 else -1.0
        along = sign * a
        rest = max(abs(gap) - 0.5 * h * along, 0.0)
        wanted = min(0.5 * (math.sqrt(max_jerk * max_jerk * h * h + 8.0 * max_jerk * rest) - max_jerk * h), max_accel)
        a_new = sign * min(max(wanted, along - max_jerk * h), along + max_jerk * h)
        v_new = v + 0.5 * (a + a_new) * h
        x_new = x + v * h + h * h * (a / 3.0 + a_new / 6.0)
    if x_new > high or x_new < low:
        x_new, v_new, a_new = min(max(x_new, low), high), 0.0, 0.0
    reference[Reference.X], reference[Reference.V], reference[Reference.A] = x_new, v_new, a_new


@inline_kernel
def _in_halves(dofs, fixed, prm, l0, seg_type, seg_par, step, band, scratch, node_out, node_trig, node_jac,
               h, drive_x, max_iterations, max_halvings):
    """A step of h (s) to the drive position drive_x (m) that did not converge whole, in halves as
    model.advance_in_halves does (a failed piece halved again, the targets interpolated) down to
    h / 2^max_halvings. Returns the Newton iterations, or -1 (the state then part way)."""
    if max_halvings == 0:
        return -1
    ticks = 1 << max_halvings  # the step in the smallest pieces
    start = dofs[K._STATE + K.StateRow.Q, K.DRIVE_DOF]
    at, size, iterations = 0, ticks // 2, 0
    while at < ticks:
        target = start + (drive_x - start) * ((at + size) / ticks)
        done = K.dynamic_step(dofs, fixed, prm, l0, seg_type, seg_par, step, band, scratch, node_out, node_trig,
                              node_jac, h * size / ticks, target, max_iterations)
        if done < 0:
            size //= 2
            if size == 0:
                return -1
            continue
        iterations += done
        at += size
        while 2 * size < ticks and at % (2 * size) == 0:  # both halves of a piece done: back to its size
            size *= 2
    return iterations


@inline_kernel
def _copy_state(dofs, to_row, from_row):
    """The block of StateRow rows of the dofs table at from_row copied to the one at to_row."""
    for r in range(K.N_STATE_ROWS):
        for i in range(dofs.shape[1]):
            dofs[to_row + r, i] = dofs[from_row + r, i]


@inline_kernel
def _advance(dofs, fixed, prm, l0, seg_type, seg_par, step, band, scratch, node_out, node_trig, node_jac,
             h, drive_x, max_iterations, max_halvings):
    """dynamic_step of h (s) to the drive position drive_x (m); if it does not converge, in halves
    (_in_halves); if not even so, from its start again with Newton backtracking, whole and then in
    halves: the tiers of the model's step (model.advance_backtracking). Returns the Newton
    iterations, or -1 (the step not completed; the state part way)."""
    done = K.dynamic_step(dofs, fixed, prm, l0, seg_type, seg_par, step, band, scratch, node_out, node_trig,
                          node_jac, h, drive_x, max_iterations)
    if done >= 0:
        return done
    _copy_state(dofs, K._SAVED, K._STATE)
    done = _in_halves(dofs, fixed, prm, l0, seg_type, seg_par, step, band, scratch, node_out, node_trig, node_jac,
                      h, drive_x, max_iterations, max_halvings)
    if done >= 0:
        return done
    _copy_state(dofs, K._STATE, K._SAVED)
    step[K.StepSetting.BACKTRACK] = 1.0
    done = K.dynamic_step(dofs, fixed, prm, l0, seg_type, seg_par, step, band, scratch, node_out, node_trig,
                          node_jac, h, drive_x, max_iterations)
    if done < 0:
        done = _in_halves(dofs, fixed, prm, l0, seg_type, seg_par, step, band, scratch, node_out, node_trig,
                          node_jac, h, drive_x, max_iterations, max_halvings)
    step[K.StepSetting.BACKTRACK] = 0.0
    return done


class Reading(Indices):
    """Entries of an instrument's readings after a call (`InstrumentBatch.readings`): insertion
    (m), drive velocity (m/s, the proximal node's), drive force (N, the axial force the drive
    applies), tip position x and y (m, tube frame) and tip travel (m: the arc length along the
    centre line of the tip's closest point, `tube.foot_arc_length`)."""

    INSERTION = auto()
    DRIVE_VELOCITY = auto()
    DRIVE_FORCE = auto()
    TIP_X = auto()
    TIP_Y = auto()
    TIP_TRAVEL = auto()


N_READINGS = len(Reading)


@inline_kernel
def _read(dofs, step, scratch, seg_type, seg_par, arc_starts, arc_u, arc_length, readings):
    """An instrument's Reading entries from its dofs table and step settings (scratch: its
    workspace's, for the closest point; the arc_* tables: `Tube.arc_length_tables`)."""
    tip = dofs.shape[1] - DOFS_PER_NODE
    q = dofs[K._STATE + K.StateRow.Q]
    readings[Reading.INSERTION] = q[K.DRIVE_DOF] - step[K.StepSetting.DRIVE_ORIGIN]
    readings[Reading.DRIVE_VELOCITY] = dofs[K._STATE + K.StateRow.V, K.DRIVE_DOF]
    readings[Reading.DRIVE_FORCE] = dofs[K._REACTION, K.DRIVE_DOF]
    px, py = q[tip + NodeDof.X], q[tip + NodeDof.Y]
    readings[Reading.TIP_X], readings[Reading.TIP_Y] = px, py
    _, cx, cy, tx, ty, _, segment, u = closest_point_kernel(px, py, seg_type, seg_par,
                                                            scratch[K._QUINTIC : K._QUINTIC + QUINTIC_COEFFS])
    readings[Reading.TIP_TRAVEL] = foot_arc_length(segment, u, (px - cx) * tx + (py - cy) * ty, seg_type.shape[0] - 1,
                                                   arc_starts, arc_u, arc_length)


@inline_kernel
def _step_instrument(i, dofs, fixed, prm, l0, seg_type, seg_par, step, band, scratch, node_out, node_trig, node_jac,
                     reference, limits, command_m_s, arc_starts, arc_u, arc_length, skip, failed, readings, h, steps,
                     max_iterations, max_halvings):
    """step_batch's work on instrument i."""
    failed[i] = False
    if not skip[i]:
        for _ in range(steps):
            follow_velocity(reference[i], command_m_s[i], limits, h)
            drive_x = step[i, K.StepSetting.DRIVE_ORIGIN] + reference[i, Reference.X]
            if _advance(dofs[i], fixed, prm, l0, seg_type, seg_par, step[i], band[i], scratch[i], node_out[i],
                        node_trig[i], node_jac[i], h, drive_x, max_iterations, max_halvings) < 0:
                failed[i] = True
                break
    _read(dofs[i], step[i], scratch[i], seg_type, seg_par, arc_starts, arc_u, arc_length, readings[i])


@njit(cache=True, error_model="numpy", _nrt=False, parallel=True)
def step_batch(dofs, fixed, prm, l0, seg_type, seg_par, step, band, scratch, node_out, node_trig, node_jac,
               reference, limits, command_m_s, arc_starts, arc_u, arc_length, skip, failed, readings, h, steps,
              max_iterations, max_halvings):
    """Advance every instrument i but those where skip[i] by steps physics steps of h (s), its drive
    following command_m_s[i] (m/s; follow_velocity) and held at the reference's position at the
    end of each step, then fill readings[i] (Reading) of every instrument. The per-instrument
    arrays have the instrument first; fixed, prm, l0 and the tube are shared. failed[i]: whether a
    step did not converge even in the smallest pieces (the instrument then stopped part way)."""
    for i in prange(dofs.shape[0]):
        _step_instrument(i, dofs, fixed, prm, l0, seg_type, seg_par, step, band, scratch, node_out, node_trig,
                         node_jac, reference, limits, command_m_s, arc_starts, arc_u, arc_length, skip, failed, readings, h,
                         steps, max_iterations, max_halvings)


@kernel
def step_each(dofs, fixed, prm, l0, seg_type, seg_par, step, band, scratch, node_out, node_trig, node_jac,
              reference, limits, command_m_s, arc_starts, arc_u, arc_length, skip, failed, readings, h, steps,
              max_iterations, max_halvings):
    """step_batch in one thread: for a single instrument, which gains nothing from the threads and
    would wait for them at every call."""
    for i in range(dofs.shape[0]):
        _step_instrument(i, dofs, fixed, prm, l0, seg_type, seg_par, step, band, scratch, node_out, node_trig,
                         node_jac, reference, limits, command_m_s, arc_starts, arc_u, arc_length, skip, failed, readings, h,
                         steps, max_iterations, max_halvings)


class InstrumentBatch(BoundKernels):
    """n instruments like `template` (a planar InstrumentInTube in a tube), each placed by `place`
    and stepped together by `advance`, under the drive limits (FollowerLimit), with physics steps
    of h (s) and `steps` of them per call. After each, `readings` (n, Reading) holds every
    instrument's readings and `failed` which did not complete the call's steps."""

    COMPILED = ("_step",)

    def __init__(self, template: InstrumentInTube, n: int, limits: np.ndarray, h: float, steps: int):
        if template.tube is None:
            raise ValueError("an InstrumentBatch needs a tube")
        self.template = template
        self.n = n
        self.limits = np.ascontiguousarray(limits, dtype=float)
        arrays = template.kernel_arrays(DriveMode.POSITION)  # the drive holds x at the reference
        stacked = lambda array: np.repeat(array[None], n, axis=0)  # noqa: E731
        self.dofs = stacked(arrays.dofs)
        self.step_settings = stacked(arrays.step_settings)
        self.reference = np.zeros((n, N_REFERENCE))
        self.failed = np.zeros(n, dtype=np.bool_)
        self.readings = np.zeros((n, N_READINGS))
        #: the speed commands (m/s) of the next call, written by `advance`
        self.command_m_s = np.zeros(n)
        self._scratch = stacked(arrays.scratch)
        #: what the readings take beside an instrument's own arrays: the tube, packed
        self._tube = (arrays.segment_types, arrays.segment_params, *template.tube.arc_length_tables())
        solver = template.solver
        # every argument of the compiled call but the skip mask, in its order
        self._arguments = (
            self.dofs, arrays.fixed, arrays.parameters, arrays.element_lengths_m, arrays.segment_types,
            arrays.segment_params, self.step_settings, stacked(arrays.band), self._scratch, stacked(arrays.node_out),
            stacked(arrays.node_trig), stacked(arrays.node_jac), self.reference, self.limits, self.command_m_s,
            *self._tube[2:])
        self._settings = (self.failed, self.readings, float(h), int(steps), int(solver.max_iterations),
                          int(solver.max_substep_halvings))
        self._bind_kernels()

    def _bind_kernels(self) -> None:
        skip = np.zeros(self.n, dtype=np.bool_)
        self._step = compiled_entry(step_each if self.n == 1 else step_batch, (*self._arguments, skip, *self._settings))

    def place(self, i: int, insertion_m: float) -> None:
        """Instrument i at rest on the centre line with its tip at arc length insertion_m (m),
        settled to static equilibrium, its drive holding there (its readings updated)."""
        model = self.template
        model.initial = replace(model.initial, shape=InitialShape.CENTRE_LINE, insertion_m=float(insertion_m))
        model.reset()
        arrays = model.kernel_arrays()
        self.dofs[i] = arrays.dofs
        self.step_settings[i] = arrays.step_settings
        self.reference[i] = (insertion_m, 0.0, 0.0)
        _read(self.dofs[i], self.step_settings[i], self._scratch[i], *self._tube, self.readings[i])

    def advance(self, command_m_s: np.ndarray, skip: np.ndarray) -> None:
        """The call's physics steps of every instrument but those where skip (a bool array), under
        its speed command (m/s); then `readings` and `failed`."""
        self.command_m_s[:] = command_m_s
        self._step(*self._arguments, np.ascontiguousarray(skip, dtype=np.bool_), *self._settings)

    def node_xy_m(self, i: int) -> np.ndarray:
        """(n_nodes, 2) node positions (m) of instrument i."""
        q = self.dofs[i, K._STATE + K.StateRow.Q]
        return np.column_stack([q[NodeDof.X :: DOFS_PER_NODE], q[NodeDof.Y :: DOFS_PER_NODE]])


def follower_limits(max_speed_m_s: float, max_accel_m_s2: float, max_jerk_m_s3: float, min_insertion_m: float,
                    max_insertion_m: float) -> np.ndarray:
    """The follower's limits (FollowerLimit) as the kernel takes them."""
    limits = np.zeros(N_FOLLOWER_LIMITS)
    limits[[FollowerLimit.MAX_SPEED, FollowerLimit.MAX_ACCEL, FollowerLimit.MAX_JERK, FollowerLimit.MIN_X,
            FollowerLimit.MAX_X]] = (max_speed_m_s, max_accel_m_s2, max_jerk_m_s3, min_insertion_m, max_insertion_m)
    return limits

