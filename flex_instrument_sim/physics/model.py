"""The instrument in the tube: state, time stepping, static equilibrium and the outputs of a step.

`InstrumentInTube` packs its typed parts into the flat arrays of `kernels.py` once, then each
`step` is one compiled call, `kernels.drive_step` (retried with halved substeps if it does not
converge).
Nodes are numbered from the proximal end (0) to the tip (n_elements); every output says so.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum
from typing import Callable, Optional

import numpy as np

from . import kernels as K
from .jit import BoundKernels, compiled_entry
from .outputs import NodeScalar, NodeVector, Total, fill_outputs
from .beam import DOFS_PER_NODE, Instrument, NodeDof
from .contact import (
    N_ALONG, AlongColumn, ContactLaw, FrictionLaw, pack_wall_parameters, update_friction_along, with_friction_along,
)
from .drive import ConstantTipForce, DriveMode, DriveSetpoint, TipLoad, TipSpring
from .segments import BendingSection
from .steering import SteerableTube
from .tube import QUINTIC_COEFFS, SEGMENT_PARAMS, Tube, segment_point_tangent


#: End curvatures of an element from (e2, e3): kappa l0^2 = (4 e2 - 2 e3, -2 e2 + 4 e3).
_END_CURVATURE = np.array([[4.0, -2.0], [-2.0, 4.0]])

#: Newton iterations allowed per load level of a static solve (large moves take many limited steps).
STATIC_MAX_ITERATIONS = 500

#: Material damping time c (s) of the deformation-rate damping s_d = c S de/dt (MODEL.md §2), when
#: none is given (here and in scenario files).
DEFAULT_MATERIAL_DAMPING_S = 1e-4

#: The kernels' code of each drive mode (plain ints: what a compiled call takes fastest).
_DRIVE_CODES = {mode: int(K.DriveCode[mode.name]) for mode in DriveMode}


class StepFailure(RuntimeError):
    """A step that did not converge even with the smallest substep; the state is unchanged."""


def advance_in_halves(solve: Callable[[float, tuple[float, ...]], int], position: Callable[[], tuple[float, ...]],
                      now: Callable[[], float], h: float, targets: tuple[float, ...], solver: "SolverSettings",
                      depth: int = 1) -> tuple[int, int]:
    """A piece of a step of h (s) that did not converge whole, split in halves (the drive's targets
    interpolated from position() to targets) until each converges; solve(h, targets) is one solve
    (Newton iterations, or -1: nothing changed), now() the model's time for the message. Returns
    (Newton iterations, substeps); raises StepFailure below solver.max_substep_halvings."""
    if depth > solver.max_substep_halvings:
        raise StepFailure(
            f"step at t = {now():.6g} s did not converge in {solver.max_iterations} "
            f"Newton iterations even with substeps of {h / 2:.3g} s"
        )
    middle = tuple(start + 0.5 * (target - start) for start, target in zip(position(), targets))
    iterations, substeps = 0, 0
    for piece_targets in (middle, targets):
        done = solve(0.5 * h, piece_targets)
        piece = (done, 1) if done >= 0 else advance_in_halves(solve, position, now, 0.5 * h, piece_targets, solver,
                                                              depth + 1)
        iterations, substeps = iterations + piece[0], substeps + piece[1]
    return iterations, substeps


def advance_backtracking(step_settings: np.ndarray, backtrack_slot: int,
                         solve: Callable[[float, tuple[float, ...]], int], position: Callable[[], tuple[float, ...]],
                         now: Callable[[], float], h: float, targets: tuple[float, ...],
                         solver: "SolverSettings") -> tuple[int, int]:
    """The last resort of a step of h (s) that did not converge even in its smallest substeps, from
    its start again: whole, then in halves (advance_in_halves), with Newton backtracking along each
    update that leaves the residual no smaller and twice the iterations (step_settings[backtrack_slot]
    = 1 meanwhile: the kernels' switch, kernels.BACKTRACK_ITERATIONS).
    Where contact regions or stick and slip change within a step, plain Newton can cycle between
    them at any step size; the first tiers leave every step they converge bit for bit as it was.
    Returns (Newton iterations, substeps); raises StepFailure."""
    step_settings[backtrack_slot] = 1.0
    try:
        done = solve(h, targets)
        return (done, 1) if done >= 0 else advance_in_halves(solve, position, now, h, targets, solver)
    finally:
        step_settings[backtrack_slot] = 0.0


def advance_in_tiers(solve: Callable[[float, tuple[float, ...]], int], position: Callable[[], tuple[float, ...]],
                     now: Callable[[], float], h: float, targets: tuple[float, ...], solver: "SolverSettings",
                     restore: Callable[[], None], step_settings: np.ndarray, backtrack_slot: int) -> tuple[int, int]:
    """A step of h (s) that did not converge whole, as both models take it: in halves
    (advance_in_halves); failing that, from its start again (restore(): the state saved before
    it) as the last resort (advance_backtracking). Returns (Newton iterations, substeps); raises
    StepFailure (the state then part way: the caller restores it)."""
    try:
        return advance_in_halves(solve, position, now, h, targets, solver)
    except StepFailure:
        restore()
        return advance_backtracking(step_settings, backtrack_slot, solve, position, now, h, targets, solver)


def ramp_load(solve_at: Callable[[float], int], load_steps: int) -> int:
    """Load stepping: solve_at(level) for levels up to 1 in load_steps equal increments, each halved
    where Newton fails (solve_at returns its iterations, or -1 with nothing changed). Returns the
    Newton iterations; raises StepFailure when an increment falls below 1e-6."""
    total, reached, increment = 0, 0.0, 1.0 / load_steps
    while reached < 1.0:
        level = min(1.0, reached + increment)
        iterations = solve_at(level)
        if iterations < 0:
            increment *= 0.5
            if increment < 1e-6:
                raise StepFailure(f"static solve did not converge beyond load level {reached:.4g}")
            continue
        total += iterations
        reached = level
    return total


class InitialShape(str, Enum):
    STRAIGHT = "straight"  #: straight along X, tip at x = insertion
    CENTRE_LINE = "centre_line"  #: placed on the centre line, tip at arc length = insertion, then settled to static equilibrium


@dataclass(frozen=True)
class InitialState:
    """Where the instrument starts: shape and insertion depth (m, tip from the entrance)."""

    shape: InitialShape = InitialShape.STRAIGHT
    insertion_m: float = 0.0


@dataclass(frozen=True)
class SolverSettings:
    """Time step (s), generalised-alpha spectral radius rho_inf in [0, 1] (1: no numerical
    damping), Newton limits and residual tolerances (N for forces, N m for moments)."""

    time_step_s: float = 1e-3
    spectral_radius: float = 0.0
    max_iterations: int = 25
    force_tol_n: float = 1e-9
    moment_tol_nm: float = 1e-12
    max_substep_halvings: int = 8


@dataclass(frozen=True)
class GeneralizedAlpha:
    """Chung-Hulbert coefficients for a spectral radius rho_inf (second-order accurate)."""

    alpha_m: float
    alpha_f: float
    beta: float
    gamma: float

    @classmethod
    def from_spectral_radius(cls, rho_inf: float) -> "GeneralizedAlpha":
        alpha_m = (2.0 * rho_inf - 1.0) / (rho_inf + 1.0)
        alpha_f = rho_inf / (rho_inf + 1.0)
        gamma = 0.5 - alpha_m + alpha_f
        return cls(alpha_m, alpha_f, 0.25 * (gamma + 0.5) ** 2, gamma)


@dataclass(frozen=True)
class StepOutput:
    """Everything one step gives, in the tube frame, SI units; arrays are per node, proximal (0)
    to tip (-1), with 3-vectors (z = 0 in the planar model).

    contact_force_n: wall force on each node; normal_force_n (<= 0, toward the centre line) and
    tangential_force_n are its parts along e_n and e_t; contact_region: a ContactRegion code
    (0 outside the tube, 1 free, 2 transition, 3 full contact). wall_force_n / wall_moment_nm: total wall action on the
    instrument, moment about the origin. drive_force_n / drive_moment_nm: what the drive applies to
    the proximal node. tip_load_force_n / tip_load_moment_nm: what the tip exerts on its load.
    """

    time_s: float
    insertion_m: float
    drive_mode: DriveMode
    node_positions_m: np.ndarray
    node_angles_rad: np.ndarray
    node_velocities_m_s: np.ndarray
    node_angular_velocities_rad_s: np.ndarray
    contact_force_n: np.ndarray
    contact_moment_nm: np.ndarray
    normal_force_n: np.ndarray
    tangential_force_n: np.ndarray
    contact_region: np.ndarray
    wall_force_n: np.ndarray
    wall_moment_nm: np.ndarray
    drive_force_n: np.ndarray
    drive_moment_nm: np.ndarray
    tip_load_force_n: np.ndarray
    tip_load_moment_nm: np.ndarray
    max_bending_stress_pa: float
    newton_iterations: int
    substeps: int
    #: (axes, 3): each drive axis' setpoint (insertion, then the spatial model's rotation): position
    #: (m, rad), velocity (m/s, rad/s), effort (N, N m). Zeros from the model; core.Plant fills it.
    drive_setpoint: np.ndarray = None
    #: (joints, 3): the tube's bending section as the plant steers it (bend, then bend_plane where
    #: steered; none without a section): angle (rad), rate (rad/s), effort (N m: the moment holding
    #: it). None from the model; core.Plant fills it.
    bend_state: np.ndarray = None

    @property
    def tip_position_m(self) -> np.ndarray:
        return self.node_positions_m[-1]

    @property
    def tip_angle_rad(self) -> float:
        return float(self.node_angles_rad[-1])

    @property
    def tip_velocity_m_s(self) -> np.ndarray:
        return self.node_velocities_m_s[-1]

    @property
    def drive_axial_force_n(self) -> float:
        return float(self.drive_force_n[0])


@dataclass(frozen=True)
class KernelArrays:
    """The arrays a model's compiled step (`kernels.dynamic_step`) takes, in its argument order:
    the model's own (writing them changes the model), for code that steps copies of its state in
    compiled loops of its own (`batch.InstrumentBatch`).

    Per state (copy them to step another state): dofs, the per-dof table (`kernels.DOF_ROWS`:
    state, trial state, mass, reactions, residual, update; m, rad and their rates); step_settings
    (`kernels.StepSetting`, with the drive's origin, m); and the workspace band, scratch, node_out,
    node_trig, node_jac (`kernels.Workspace`). Shared by every state of the model: fixed (the dofs
    the guide holds under a drive mode), parameters (`kernels.Param`), element_lengths_m and the
    tube's packed segment_types and segment_params."""

    dofs: np.ndarray
    fixed: np.ndarray
    parameters: np.ndarray
    element_lengths_m: np.ndarray
    segment_types: np.ndarray
    segment_params: np.ndarray
    step_settings: np.ndarray
    band: np.ndarray
    scratch: np.ndarray
    node_out: np.ndarray
    node_trig: np.ndarray
    node_jac: np.ndarray


class InstrumentInTube(SteerableTube, BoundKernels):
    """The planar flexible instrument driven into a rigid tube (tube=None: free space)."""

    COMPILED = ("_drive_step", "_fill_outputs", "_repack", "_holding_moment")
    BEND_SLOTS = (int(K.Param.BEND_ANGLE), int(K.Param.BEND_RATE), None, None)

    def __init__(
        self,
        instrument: Instrument,
        tube: Optional[Tube],
        contact: ContactLaw,
        friction: FrictionLaw,
        *,
        tip_load: TipLoad = None,
        solver: SolverSettings = SolverSettings(),
        initial: InitialState = InitialState(),
        material_damping_s: float = DEFAULT_MATERIAL_DAMPING_S,
        bending: Optional[BendingSection] = None,
    ):
        self.instrument = instrument
        self._init_steering(tube, bending)
        self.contact = contact
        self.friction = friction
        self.solver = solver
        self.initial = initial
        self.material_damping_s = material_damping_s
        self.scheme = GeneralizedAlpha.from_spectral_radius(solver.spectral_radius)
        self._l0 = np.full(instrument.n_elements, instrument.element_length_m)
        self._ws = ws = K.Workspace(instrument.n_dofs)
        self._bend_quintic = np.zeros(QUINTIC_COEFFS)  # bend_moment_nm's scratch
        self._mass[:] = instrument.lumped_mass()
        if tube is None:
            self._seg_type, self._seg_par = np.zeros(0, dtype=np.int64), np.zeros((0, SEGMENT_PARAMS + N_ALONG))
        else:
            self._seg_type, self._seg_par = tube.segment_types.copy(), with_friction_along(
                tube.segment_params, friction, tube.segment_lengths_m)
        self._prm = self._pack_parameters()
        self.set_tip_load(tip_load)
        self._step = np.zeros(K.N_STEP)
        S = K.StepSetting
        self._step[[S.ALPHA_M, S.ALPHA_F, S.BETA, S.GAMMA]] = (
            self.scheme.alpha_m, self.scheme.alpha_f, self.scheme.beta, self.scheme.gamma)
        self._step[S.FORCE_TOL], self._step[S.MOMENT_TOL] = solver.force_tol_n, solver.moment_tol_nm
        self._fixed_masks = {mode: self._fixed_mask(mode) for mode in DriveMode}
        fixed_by_code = np.zeros((len(K.DriveCode), instrument.n_dofs), dtype=np.bool_)
        for mode, code in _DRIVE_CODES.items():
            fixed_by_code[code] = self._fixed_masks[mode]
        # What every step passes to the kernel, gathered once (set_friction and set_tip_load
        # write into self._prm, never replace it).
        self._step_arrays = (ws.dofs, fixed_by_code, self._prm, self._l0, self._seg_type, self._seg_par, self._step,
                             ws.band, ws.scratch, ws.node_out, ws.node_trig, ws.node_jac)
        self._bind_kernels()
        self._cache_bend()  # the table is the Tube's, at the section's angle
        self.reset()

    # -- set-up ------------------------------------------------------------------------------

    def _bind_kernels(self) -> None:
        """drive_step and fill_outputs compiled for the types of this model's arguments (see
        compiled_entry)."""
        drive_code, drive_value, h, max_iterations = 0, 0.0, 0.0, 0
        self._drive_step = compiled_entry(K.drive_step, (*self._step_arrays, drive_code, drive_value, h, max_iterations))
        self._repack = compiled_entry(K.repack_if_bent, (self._seg_type, self._seg_par, self._prm))
        n, ws = self.instrument.n_nodes, self._ws
        self._fill_outputs = compiled_entry(fill_outputs, (
            ws.state, ws.node_out, self._l0, ws.scratch, ws.node_trig, np.zeros((len(NodeVector), n, 3)),
            np.zeros((len(NodeScalar), n)), np.zeros((len(Total), 3))))
        self._holding_moment = None  # only a tube with a bending section loads it
        if self.bending is not None:
            self._holding_moment = compiled_entry(K.holding_moment, (
                self.q, ws.node_out, self._seg_type, self._seg_par, self._prm, self._bend_quintic))

    def _pack_parameters(self) -> np.ndarray:
        prm, P = np.zeros(K.N_PARAMS), K.Param
        section = self.instrument.section
        prm[P.EA] = section.axial_stiffness_n
        prm[P.EI] = section.bending_stiffness_nm2
        prm[P.DAMPING_S] = self.material_damping_s
        pack_wall_parameters(prm, P, self.tube, self.contact, self.friction, section.radius_m)
        prm[P.BEND_SEGMENT] = -1.0
        if self.bending is not None and self.tube is not None:
            index = self.bending.segment_index
            start, tangent = segment_point_tangent(self.tube.segment_types[index], self.tube.segment_params[index], 0.0)
            prm[P.BEND_SEGMENT] = index
            prm[P.BEND_ANGLE], prm[P.BEND_RATE] = self._bend
            prm[P.BEND_LENGTH] = self.bending.length_m
            prm[P.BEND_X0], prm[P.BEND_Y0] = start
            prm[P.BEND_HEADING0] = math.atan2(tangent[1], tangent[0])
            prm[P.BEND_T0X], prm[P.BEND_T0Y] = math.cos(prm[P.BEND_HEADING0]), math.sin(prm[P.BEND_HEADING0])
        return prm

    def _cache_bend(self) -> None:
        """The bending section's quantities at its angle, the segment table taken as packed at it."""
        if self.bending is not None:
            K.bend_cache(self._prm)

    def foot_arc_length_m(self, point_m: np.ndarray) -> float:
        """Arc length (m) along the tube, at the bending section's current angle, of the closest
        centre-line point to point_m ((x, y), m; < 0 behind the entrance; along a Bezier its
        parameter scaled to its length)."""
        self._repack(self._seg_type, self._seg_par, self._prm)
        _, _, _, _, _, _, seg, u = K.closest_point_kernel(float(point_m[0]), float(point_m[1]), self._seg_type,
                                                          self._seg_par, np.empty(QUINTIC_COEFFS))
        if u < 0.0:
            return float(u)
        row = self._seg_par[seg, self._seg_par.shape[1] - N_ALONG :]
        return float(row[AlongColumn.S0] + u * row[AlongColumn.LENGTH])

    def bend_moment_nm(self) -> float:
        """The moment (N m) the bending section's drive applies to hold it at its angle against the
        instrument, positive toward larger angles: by virtual work, the wall's force and moment on
        each node times the rate of the wall's material point there per unit angle (MODEL.md §10)."""
        if self.bending is None:
            return 0.0
        self._repack(self._seg_type, self._seg_par, self._prm)
        return float(self._holding_moment(self.q, self._ws.node_out, self._seg_type, self._seg_par, self._prm,
                                          self._bend_quintic))

    def set_tip_load(self, tip_load: TipLoad) -> None:
        """Change the load on the tip (takes effect from the next step)."""
        self.tip_load = tip_load
        prm, P = self._prm, K.Param
        prm[[P.TIP_FX, P.TIP_FY, P.TIP_MZ, P.TIP_K, P.TIP_X, P.TIP_Y]] = 0.0
        prm[P.TIP_TYPE] = K.TipType.NONE
        if isinstance(tip_load, ConstantTipForce):
            prm[P.TIP_TYPE] = K.TipType.FORCE
            prm[P.TIP_FX], prm[P.TIP_FY] = tip_load.force_n
            prm[P.TIP_MZ] = tip_load.moment_nm
        elif isinstance(tip_load, TipSpring):
            prm[P.TIP_TYPE] = K.TipType.SPRING
            prm[P.TIP_K] = tip_load.stiffness_n_m
            prm[P.TIP_X], prm[P.TIP_Y] = tip_load.anchor_m

    def set_friction(self, friction: FrictionLaw) -> None:
        """Change the friction law (takes effect from the next step)."""
        self.friction = friction
        self._repack(self._seg_type, self._seg_par, self._prm)  # at the section's angle before the cache below
        if self.tube is not None:
            update_friction_along(self._seg_par, friction, self.tube.segment_lengths_m)
        self._prm[:] = self._pack_parameters()
        self.set_tip_load(self.tip_load)
        self._cache_bend()

    def initial_coordinates(self) -> np.ndarray:
        """Nodal coordinates (x, y, phi per node) of the configured initial state."""
        n = self.instrument.n_nodes
        from_tip = self.instrument.length_m - np.arange(n) * self.instrument.element_length_m
        arc = self.initial.insertion_m - from_tip
        q = np.zeros(self.instrument.n_dofs)
        if self.initial.shape is InitialShape.STRAIGHT or self.tube is None:
            q[NodeDof.X :: DOFS_PER_NODE] = arc
            return q
        headings = []
        for node, s in enumerate(arc):
            point, heading = self.tube.pose_at(float(s))
            base = DOFS_PER_NODE * node
            q[base + NodeDof.X], q[base + NodeDof.Y] = point
            headings.append(heading)
        q[NodeDof.PHI :: DOFS_PER_NODE] = np.unwrap(headings)
        if np.any(np.abs(q[list(K.GUIDED_DOFS)]) > 1e-12):
            raise ValueError(
                f"initial insertion_m = {self.initial.insertion_m} m puts the proximal node off the "
                "entrance straight, out of its guide (y = 0, phi = 0)"
            )
        return q

    def kernel_arrays(self, mode: DriveMode = DriveMode.POSITION) -> KernelArrays:
        """The arrays of the compiled step under a drive mode (KernelArrays), the model's own."""
        ws = self._ws
        return KernelArrays(ws.dofs, self._fixed_masks[mode], self._prm, self._l0, self._seg_type, self._seg_par,
                            self._step, ws.band, ws.scratch, ws.node_out, ws.node_trig, ws.node_jac)

    @property
    def newton_iterations(self) -> int:
        """Newton iterations of the last step (all its substeps)."""
        return self._iterations

    # Views of the workspace's per-dof table, taken when used: a view kept in an attribute would
    # stop being one in a copy of the model (copy.deepcopy copies each array on its own).
    @property
    def _state(self) -> np.ndarray:
        return self._ws.state

    @property
    def _mass(self) -> np.ndarray:
        return self._ws.mass

    @property
    def _reaction(self) -> np.ndarray:
        return self._ws.reaction

    @property
    def q(self) -> np.ndarray:
        """Nodal coordinates (x, y, phi per node; m, rad), a view of the state."""
        return self._state[K.StateRow.Q]

    @property
    def v(self) -> np.ndarray:
        """Nodal velocities (m/s, rad/s), a view of the state."""
        return self._state[K.StateRow.V]

    @property
    def a(self) -> np.ndarray:
        """Nodal accelerations (m/s^2, rad/s^2), a view of the state."""
        return self._state[K.StateRow.A]

    def reset(self, time_s: float = 0.0) -> None:
        """Back to the initial state, at rest, at time_s (s), drive holding its initial position."""
        self._state[:] = 0.0
        self._state[K.StateRow.Q] = self.initial_coordinates()
        self._x0 = float(self.q[K.DRIVE_DOF]) - self.initial.insertion_m
        self._step[K.StepSetting.DRIVE_ORIGIN] = self._x0
        self.time_s = time_s
        self.drive_mode = DriveMode.POSITION
        self._drive_force_n = 0.0
        self._iterations = 0
        self._substeps = 0
        self._reaction[:] = 0.0
        if self.initial.shape is InitialShape.CENTRE_LINE and self.tube is not None:
            self.solve_static()
            self._iterations = 0
        self._evaluate()

    # -- stepping ----------------------------------------------------------------------------

    @property
    def insertion_m(self) -> float:
        """Proximal insertion, m: 0 when the tip is at the entrance of a straight instrument."""
        return float(self.q[K.DRIVE_DOF]) - self._x0

    @property
    def drive_axial_force_n(self) -> float:
        """Axial force the drive applies to the proximal end, N (the reaction, or the commanded force)."""
        return float(self._reaction[K.DRIVE_DOF]) if self.drive_mode is not DriveMode.FORCE else self._drive_force_n

    def _fixed_mask(self, mode: DriveMode) -> np.ndarray:
        """Dofs held by the guide: y and phi of the proximal node, and x unless force-driven."""
        fixed = np.zeros(self.instrument.n_dofs, dtype=np.bool_)
        fixed[list(K.GUIDED_DOFS)] = True
        fixed[K.DRIVE_DOF] = mode is not DriveMode.FORCE
        return fixed

    def step(self, setpoint: DriveSetpoint, dt_s: Optional[float] = None) -> None:
        """Advance by dt_s (default: the solver's time step) under the drive setpoint.

        A position setpoint is reached at the end of the step; a velocity is held over it.
        Raises StepFailure (state unchanged) if even the smallest substep does not converge.
        """
        h = self.solver.time_step_s if dt_s is None else dt_s
        if not h > 0.0:
            raise ValueError(f"dt_s must be > 0, got {h}")
        mode = setpoint.mode
        # The common case, one compiled call: the drive's target, one solve, the new state.
        iterations = self._drive_step(*self._step_arrays, _DRIVE_CODES[mode], float(setpoint.value), float(h),
                                      int(self.solver.max_iterations))
        if iterations >= 0:
            self.time_s += h
            self._iterations, self._substeps = iterations, 1
        else:
            start = self.insertion_m
            if mode is DriveMode.POSITION:
                target = setpoint.value
            elif mode is DriveMode.VELOCITY:
                target = start + setpoint.value * h
            else:
                target = start
            fixed = self._fixed_masks[mode]
            saved = (self._state.copy(), self.time_s)

            def restore() -> None:
                self._state[:], self.time_s = saved

            try:
                self._iterations, self._substeps = advance_in_tiers(
                    lambda piece_h, targets: self._solve_dynamic(piece_h, targets[0], fixed),
                    lambda: (self.insertion_m,), lambda: self.time_s, h, (target,), self.solver, restore, self._step,
                    K.StepSetting.BACKTRACK)
            except StepFailure:
                restore()
                self._evaluate()
                raise
        self.drive_mode = mode
        self._drive_force_n = float(setpoint.value) if mode is DriveMode.FORCE else 0.0

    def load_kernels(self, dt_s: float) -> None:
        """Call every compiled kernel that stepping and output may call (a whole step, the solve of a
        substep, the outputs), then reset(): numba loads each kernel from its cache at its first call,
        which takes ~35 ms, a stall in a real-time loop if it came with the first substepped step."""
        self.step(DriveSetpoint.position(self.insertion_m), dt_s)
        self._solve_dynamic(0.5 * dt_s, self.insertion_m, self._fixed_masks[DriveMode.POSITION])
        self.output()
        self.reset()

    def _solve_dynamic(self, h: float, target_insertion_m: float, fixed: np.ndarray) -> int:
        ws = self._ws
        iterations = K.dynamic_step(
            ws.dofs, fixed, self._prm, self._l0, self._seg_type, self._seg_par, self._step, ws.band, ws.scratch,
            ws.node_out, ws.node_trig, ws.node_jac, float(h), self._x0 + target_insertion_m, self.solver.max_iterations,
        )
        if iterations >= 0:
            self.time_s += h
        return iterations

    def _newton(self, dynamic: bool, fixed: np.ndarray, max_iterations: int) -> int:
        ws = self._ws
        return K.newton_solve(
            ws.dofs, fixed, self._prm, self._l0, self._seg_type, self._seg_par, self._step, dynamic, max_iterations,
            ws.band, ws.scratch, ws.node_out, ws.node_trig, ws.node_jac,
        )

    def solve_static(self, load_steps: int = 1) -> int:
        """Static equilibrium under the tip load, the drive holding its position, by load stepping
        (the tip load ramped in load_steps, halved where Newton fails). Returns Newton iterations."""
        tip_entries = [K.Param.TIP_FX, K.Param.TIP_FY, K.Param.TIP_MZ]
        full = self._prm[tip_entries].copy()
        fixed = self._fixed_masks[DriveMode.POSITION]
        self._state[[K.StateRow.V, K.StateRow.A, K.StateRow.ABAR]] = 0.0

        def solve_at(level: float) -> int:
            self._prm[tip_entries] = level * full
            iterations = self._newton(False, fixed, STATIC_MAX_ITERATIONS)
            if iterations >= 0:
                self.q[:] = self._ws.trial[K.StateRow.Q]
            return iterations

        try:
            total = ramp_load(solve_at, load_steps)
        finally:
            self._prm[tip_entries] = full
        self._iterations, self._substeps = total, 0
        return total

    def _evaluate(self) -> None:
        """Contact forces and reactions at the current state (after reset)."""
        self._assemble(self.v)
        fixed = self._fixed_masks[self.drive_mode]
        self._reaction[fixed] = self._ws.residual[fixed] + self._mass[fixed] * self.a[fixed]

    def _assemble(self, velocities: np.ndarray) -> None:
        """Residual and static tangent (into the workspace) at the current coordinates."""
        ws = self._ws
        ws.band[:, :] = 0.0
        self._repack(self._seg_type, self._seg_par, self._prm)
        K.assemble(self.q, velocities, self._prm, self._l0, self._seg_type, self._seg_par, 1.0, 0.0,
                   ws.residual, ws.band, ws.scratch, ws.node_out, ws.node_trig, ws.node_jac)

    def tangent_stiffness(self) -> np.ndarray:
        """Dense static tangent stiffness d(f_int - f_ext)/dq (n_dofs x n_dofs) at the current
        state, velocities taken as zero: for stability and buckling analysis."""
        ws, n = self._ws, self.instrument.n_dofs
        self._assemble(np.zeros(n))
        dense = np.zeros((n, n))
        for i in range(n):
            for j in range(max(0, i - K.KL), min(n, i + K.KU + 1)):
                dense[i, j] = ws.band[i, j - i + K.KL]
        self._evaluate()
        return dense

    # -- outputs -----------------------------------------------------------------------------

    def element_deformations(self) -> np.ndarray:
        """(n_elements, 3) generalised deformations e1, e2, e3 (m) at the current state."""
        deformations = np.empty((self.instrument.n_elements, 3))
        K.element_deformations(self.q, self._l0, self._ws.scratch, self._ws.node_trig, deformations)
        return deformations

    def end_curvatures(self) -> np.ndarray:
        """(n_elements, 2) bending curvature (1/m) at both ends of each element, M/EI."""
        e = self.element_deformations()
        return (e[:, 1:] @ _END_CURVATURE) / (self._l0**2)[:, None]

    def strain_energy_j(self) -> float:
        e = self.element_deformations()
        section = self.instrument.section
        bend = section.bending_stiffness_nm2 / self._l0**3 * (4 * e[:, 1] ** 2 - 4 * e[:, 1] * e[:, 2] + 4 * e[:, 2] ** 2)
        return float(0.5 * np.sum(section.axial_stiffness_n / self._l0 * e[:, 0] ** 2 + bend))

    def kinetic_energy_j(self) -> float:
        return float(0.5 * np.sum(self._mass * self.v**2))

    def output(self) -> StepOutput:
        """The outputs at the current state (a few new arrays: call it at the rate you record)."""
        n = self.instrument.n_nodes
        vectors, scalars = np.zeros((len(NodeVector), n, 3)), np.zeros((len(NodeScalar), n))
        totals = np.zeros((len(Total), 3))
        ws = self._ws
        largest_curvature = self._fill_outputs(ws.state, ws.node_out, self._l0, ws.scratch, ws.node_trig,
                                               vectors, scalars, totals)
        totals[Total.WALL_MOMENT, 2] = scalars[NodeScalar.WALL_MOMENT_Z].sum()
        totals[Total.DRIVE_FORCE, 0] = self.drive_axial_force_n
        totals[Total.DRIVE_FORCE, 1] = self._reaction[K.GUIDE_Y_DOF]
        totals[Total.DRIVE_MOMENT, 2] = self._reaction[K.GUIDE_PHI_DOF]
        load = self.tip_load
        if isinstance(load, ConstantTipForce):
            totals[Total.TIP_LOAD_FORCE, :2] = -np.asarray(load.force_n)
            totals[Total.TIP_LOAD_MOMENT, 2] = -load.moment_nm
        elif isinstance(load, TipSpring):
            totals[Total.TIP_LOAD_FORCE, :2] = load.stiffness_n_m * (vectors[NodeVector.POSITION, -1, :2]
                                                                     - np.asarray(load.anchor_m))
        positions, velocities, omega, force, moment = vectors
        return StepOutput(
            time_s=self.time_s,
            insertion_m=self.insertion_m,
            drive_mode=self.drive_mode,
            node_positions_m=positions,
            node_angles_rad=scalars[NodeScalar.ANGLE],
            node_velocities_m_s=velocities,
            node_angular_velocities_rad_s=omega,
            contact_force_n=force,
            contact_moment_nm=moment,
            normal_force_n=scalars[NodeScalar.NORMAL_FORCE],
            tangential_force_n=scalars[NodeScalar.TANGENTIAL_FORCE],
            contact_region=ws.node_out[:, K.NodeOut.REGION].astype(np.int8),
            wall_force_n=totals[Total.WALL_FORCE],
            wall_moment_nm=totals[Total.WALL_MOMENT],
            drive_force_n=totals[Total.DRIVE_FORCE],
            drive_moment_nm=totals[Total.DRIVE_MOMENT],
            tip_load_force_n=totals[Total.TIP_LOAD_FORCE],
            tip_load_moment_nm=totals[Total.TIP_LOAD_MOMENT],
            max_bending_stress_pa=self.instrument.section.bending_stress_pa(largest_curvature),
            newton_iterations=self._iterations,
            substeps=self._substeps,
            drive_setpoint=np.zeros((1, 3)),
        )
