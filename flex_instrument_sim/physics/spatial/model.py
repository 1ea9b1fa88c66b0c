"""The instrument in the tube in 3-D: SPACAR spatial beams, contact with spin friction, dynamics.

`SpatialInstrumentInTube` has the public shape of the planar `InstrumentInTube` (step, output,
reset, solve_static; state views) with a second drive axis: the rotation of the proximal node about
the tube's entry tangent (X). Each step is one compiled call, `kernels.drive_step`, retried with
halved substeps where it does not converge. Nodes are numbered from the proximal end (0) to the tip.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

import numpy as np

from ..beam import Instrument
from ..contact import N_ALONG, ContactLaw, FrictionLaw, pack_wall_parameters, update_friction_along, with_friction_along
from ..drive import ConstantTipForce, DriveMode, DriveSetpoint, RotationMode, RotationSetpoint, TipLoad, TipSpring
from ..model import (
    DEFAULT_MATERIAL_DAMPING_S, STATIC_MAX_ITERATIONS, GeneralizedAlpha, InitialShape, InitialState, SolverSettings,
    StepFailure, StepOutput, advance_in_tiers, ramp_load,
)
from ..centre_line import CLOSEST_3D, SEGMENT_PARAMS_3D, TAIL, ArcPar3, Closest3d, LinePar3, SegmentTail
from ..centre_line import closest_point_3d_kernel
from ..jit import BoundKernels, compiled_entry
from ..segments import BendingSection, SegmentKind
from ..steering import SteerableTube
from ..tube import QUINTIC_COEFFS, Tube
from . import kernels as K
from .bending import N_BEND_PARAMS, BendParam, holding_moment, repack_if_moved
from .cantilever import SpatialTipLoad, node_frames
from .contact import N_CONTACT_OUT, N_CONTACT_ROWS, N_CONTACT_WRT, ContactOut
from .element import DOFS_PER_NODE, N_DEFORMATIONS, P_ROT, SpatialDof
from .rotation import IDENTITY, Quaternion, matrix_to_quaternion
from .section import DEFAULT_POISSON_RATIO, SpatialSection

#: Polar over transverse rotary inertia of a round section (J = 2 I).
ROUND_POLAR_RATIO = 2.0

#: Each axis' setpoint modes as the kernels' DriveCode (plain ints: what a compiled call takes fastest).
_INSERTION_AXIS = {DriveMode.POSITION: int(K.DriveCode.POSITION), DriveMode.VELOCITY: int(K.DriveCode.VELOCITY),
                   DriveMode.FORCE: int(K.DriveCode.LOAD)}
_ROTATION_AXIS = {RotationMode.POSITION: int(K.DriveCode.POSITION), RotationMode.VELOCITY: int(K.DriveCode.VELOCITY),
                  RotationMode.TORQUE: int(K.DriveCode.LOAD)}
_HOLD = (int(K.DriveCode.POSITION), int(K.DriveCode.POSITION))
_LOAD = int(K.DriveCode.LOAD)

DEFAULT_SOLVER, DEFAULT_INITIAL = SolverSettings(), InitialState()

#: A spatial tip load: the planar ones keep their meaning (force in the XY plane, moment about Z).
SpatialLoad = TipLoad | SpatialTipLoad


@dataclass(frozen=True)
class SpatialStepOutput(StepOutput):
    """StepOutput (node_angles_rad: each node's heading in the XY plane, atan2 of its e_x) and the
    3-D state: node orientations (unit quaternions w, x, y, z: tube frame to node frame), the
    drive's rotation (rad, about X, from the start) and the torque it applies (N m, about X), the
    tip's roll about its own tangent from the start (rad, unwrapped between outputs)."""

    node_orientations: np.ndarray = None
    drive_rotation_rad: float = 0.0
    drive_torque_nm: float = 0.0
    tip_rotation_rad: float = 0.0

    @property
    def tip_z_m(self) -> float:
        return float(self.node_positions_m[-1, 2])


def _quaternion_product(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])


def roll_about_own_axis(reference: np.ndarray, current: np.ndarray) -> float:
    """The twist (rad, in (-pi, pi]) about the body x axis of the rotation from the orientation
    `reference` to `current` (unit quaternions): the swing-twist decomposition's twist."""
    conj = reference * np.array([1.0, -1.0, -1.0, -1.0])
    relative = _quaternion_product(conj, current)
    angle = 2.0 * math.atan2(relative[Quaternion.X], relative[Quaternion.W])
    return math.remainder(angle, 2.0 * math.pi)


class SpatialInstrumentInTube(SteerableTube, BoundKernels):
    """The flexible instrument in 3-D driven into a rigid tube (tube=None: free space; any 3-D
    tube, a steerable bending section in any plane among its segments), in insertion and in
    rotation about the entry tangent."""

    COMPILED = ("_drive_step", "_solve", "_repack", "_holding_moment")
    BEND_SLOTS = tuple(int(K.Param.BEND) + slot for slot in (BendParam.ANGLE, BendParam.RATE, BendParam.PLANE,
                                                               BendParam.PLANE_RATE))

    def __init__(
        self,
        instrument: Instrument,
        tube: Optional[Tube],
        contact: ContactLaw,
        friction: FrictionLaw,
        *,
        tip_load: SpatialLoad = None,
        solver: SolverSettings = DEFAULT_SOLVER,
        initial: InitialState = DEFAULT_INITIAL,
        material_damping_s: float = DEFAULT_MATERIAL_DAMPING_S,
        poisson_ratio: float = DEFAULT_POISSON_RATIO,
        section: Optional[SpatialSection] = None,
        bending: Optional[BendingSection] = None,
    ):
        self.instrument = instrument
        self._init_steering(tube, bending)
        self.contact = contact
        self.friction = friction
        self.solver = solver
        self.initial = initial
        self.material_damping_s = material_damping_s
        self.section = section or SpatialSection.round_wire(instrument.section, poisson_ratio)
        self.scheme = GeneralizedAlpha.from_spectral_radius(solver.spectral_radius)
        n = instrument.n_nodes
        self.n_nodes, self.n_dofs = n, DOFS_PER_NODE * n
        self._l0 = np.full(instrument.n_elements, instrument.element_length_m)
        self._dofs = np.zeros((K.N_ROWS, self.n_dofs))
        self._pos = np.zeros((2, n, 3))
        self._quat = np.zeros((2, n, 4))
        self._frames = np.zeros((n, 3, 3))
        self._band = np.zeros((self.n_dofs, K.BAND_WIDTH))
        self._scratch = np.zeros(K.SCRATCH_SIZE)
        self._node_out = np.zeros((n, N_CONTACT_OUT))
        self._node_jac = np.zeros((n, N_CONTACT_ROWS, N_CONTACT_WRT))
        self._dofs[K.Row.MASS] = self._lumped_mass()
        if tube is None:
            self._seg_type, self._seg_par = np.zeros(0, dtype=np.int64), np.zeros((0, SEGMENT_PARAMS_3D + N_ALONG))
        else:
            self._seg_type, self._seg_par = tube.segment_types_3d.copy(), with_friction_along(
                tube.segment_params_3d, friction, tube.segment_lengths_m)
        self._prm = np.zeros(K.N_PARAMS)
        self._pack_parameters()
        self._bend_ref = self._pack_bending()
        self._bend_scratch = (np.zeros(QUINTIC_COEFFS), np.zeros(CLOSEST_3D))
        self.set_tip_load(tip_load)
        self._step = np.zeros(K.N_STEP)
        S = K.StepSetting
        self._step[[S.ALPHA_M, S.ALPHA_F, S.BETA, S.GAMMA]] = (
            self.scheme.alpha_m, self.scheme.alpha_f, self.scheme.beta, self.scheme.gamma)
        self._step[S.FORCE_TOL], self._step[S.MOMENT_TOL] = solver.force_tol_n, solver.moment_tol_nm
        self._arrays = (self._dofs, self._pos, self._quat, self._frames, self._prm, self._l0, self._seg_type,
                        self._seg_par, self._step, self._band, self._scratch, self._node_out, self._node_jac)
        self._bind_kernels()
        if self.bending is not None:
            self._repack_bend()
        self.reset()

    # -- set-up ------------------------------------------------------------------------------

    def _bind_kernels(self) -> None:
        """drive_step, solve_piece and the bending section's kernels compiled for the types of
        this model's arguments (see compiled_entry)."""
        code, value, h, max_iterations = 0, 0.0, 0.0, 0
        self._drive_step = compiled_entry(K.drive_step, (*self._arrays, code, value, code, value, h, max_iterations))
        self._solve = compiled_entry(K.solve_piece, (*self._arrays, code, value, code, value, True, h, max_iterations))
        self._repack = self._holding_moment = None  # only a tube with a bending section loads them
        if self.bending is not None:
            self._repack = compiled_entry(repack_if_moved, (self._seg_type, self._seg_par, self._bend_ref,
                                                            self._bend_prm))
            self._holding_moment = compiled_entry(holding_moment, (
                self._pos[0], self._node_out, self._seg_type, self._seg_par, self._bend_prm, *self._bend_scratch))

    @property
    def _bend_prm(self) -> np.ndarray:
        """The bending section's entries of the parameters (bending.BendParam), a view."""
        return self._prm[K.Param.BEND : K.Param.BEND + N_BEND_PARAMS]

    def _pack_bending(self) -> np.ndarray:
        """The bending section's start, frame, length, angle and plane into the parameters, and
        the rows of the segments after it in its end frame (the `ref` of bending.repack_bend)."""
        bend, B = self._bend_prm, BendParam
        bend[B.SEGMENT] = -1.0
        ref = np.zeros_like(self._seg_par[:, :SEGMENT_PARAMS_3D])
        if self.bending is None:
            return ref
        tube, index = self._tube, self.bending.segment_index
        kinds = self._seg_type
        if any(kind not in (SegmentKind.LINE, SegmentKind.ARC) for kind in kinds[index + 1 :]):
            raise ValueError(f"tube segment {index} (bending): only lines and arcs can follow a bending section")
        rows = tube.segment_params_3d
        start_point, _ = tube.pose_at_3d(float(rows[index, TAIL + SegmentTail.S0]))
        bend[B.SEGMENT], bend[B.LENGTH] = index, self.bending.length_m
        bend[B.ANGLE], bend[B.PLANE] = self._bend[0], self._bend_plane[0]
        bend[B.PACKED_ANGLE] = bend[B.PACKED_PLANE] = math.nan
        bend[B.P0 : B.P0 + 3] = start_point
        frame = tube.chain.start_frames[index]
        bend[B.T0 : B.T0 + 3], bend[B.N0 : B.N0 + 3], bend[B.B0 : B.B0 + 3] = frame.T
        if index + 1 < len(kinds):
            end_point, end_frame = tube.pose_at_3d(float(rows[index + 1, TAIL + SegmentTail.S0]))
            ref[:] = rows
            for j in range(index + 1, len(kinds)):
                points, vectors = ((LinePar3.X,), (LinePar3.TX,)) if kinds[j] == SegmentKind.LINE else (
                    (ArcPar3.CX,), (ArcPar3.E1X, ArcPar3.E2X))
                for at in points:
                    ref[j, at : at + 3] = end_frame.T @ (rows[j, at : at + 3] - end_point)
                for at in vectors:
                    ref[j, at : at + 3] = end_frame.T @ rows[j, at : at + 3]
        return ref

    def _repack_bend(self) -> None:
        self._repack(self._seg_type, self._seg_par, self._bend_ref, self._bend_prm)

    def set_bend(self, angle_rad: float, rate_rad_s: float = 0.0) -> None:
        """SteerableTube.set_bend (angle rad, rate rad/s), the segment table repacked at once."""
        super().set_bend(angle_rad, rate_rad_s)
        self._repack_bend()

    def set_bend_plane(self, plane_rad: float, rate_rad_s: float = 0.0) -> None:
        """SteerableTube.set_bend_plane (plane rad, rate rad/s), the segment table repacked at once."""
        super().set_bend_plane(plane_rad, rate_rad_s)
        self._repack_bend()

    def bend_moment_nm(self) -> float:
        """The moment (N m) the bending section's drive applies to hold it at its angle against the
        instrument, positive toward larger angles: by virtual work, the wall's force and moment on
        each node times the rate of the wall's material point there per unit angle (MODEL.md §10)."""
        if self.bending is None:
            return 0.0
        return float(self._holding_moment(self._pos[0], self._node_out, self._seg_type, self._seg_par, self._bend_prm,
                                          *self._bend_scratch))

    def foot_arc_length_m(self, point_m: np.ndarray) -> float:
        """Arc length (m) along the tube, at the bending section's current angle and plane, of the
        closest centre-line point to point_m ((x, y, z), m; < 0 behind the entrance)."""
        quintic, foot = self._bend_scratch
        closest_point_3d_kernel(float(point_m[0]), float(point_m[1]), float(point_m[2]), self._seg_type,
                                self._seg_par, quintic, foot)
        return float(foot[Closest3d.S])

    def _lumped_mass(self) -> np.ndarray:
        """Half of each element's mass and transverse rotary inertia at each of its nodes (kg; kg m^2)."""
        planar = self.instrument.lumped_mass().reshape(-1, 3)  # x, y, phi per node
        mass = np.empty((self.n_nodes, DOFS_PER_NODE))
        mass[:, :P_ROT] = planar[:, :1]
        mass[:, P_ROT:] = planar[:, 2:]
        return mass.ravel()

    def _pack_parameters(self) -> None:
        prm, P = self._prm, K.Param
        stiffness = self.section.packed()
        prm[P.EA : P.EA + len(stiffness)] = stiffness
        pack_wall_parameters(prm, P, self.tube, self.contact, self.friction, self.instrument.section.radius_m)
        prm[P.DAMPING_S] = self.material_damping_s
        prm[P.POLAR_EXTRA] = ROUND_POLAR_RATIO - 1.0

    def set_friction(self, friction: FrictionLaw) -> None:
        """Change the friction law (takes effect from the next step)."""
        self.friction = friction
        if self.tube is not None:
            update_friction_along(self._seg_par, friction, self.tube.segment_lengths_m)
        self._pack_parameters()

    def set_tip_load(self, tip_load: SpatialLoad) -> None:
        """Change the load on the tip (takes effect from the next step): a dead force and moment
        (ConstantTipForce in the XY plane, SpatialTipLoad in 3-D) or a spring (TipSpring)."""
        self.tip_load = tip_load
        prm, P = self._prm, K.Param
        prm[P.TIP_FX : P.TIP_Z + 1] = 0.0
        if isinstance(tip_load, ConstantTipForce):
            prm[P.TIP_FX], prm[P.TIP_FY] = tip_load.force_n
            prm[P.TIP_MZ] = tip_load.moment_nm
        elif isinstance(tip_load, SpatialTipLoad):
            prm[P.TIP_FX : P.TIP_FZ + 1] = tip_load.force_n
            prm[P.TIP_MX : P.TIP_MZ + 1] = tip_load.moment_nm
        elif isinstance(tip_load, TipSpring):
            prm[P.TIP_K] = tip_load.stiffness_n_m
            prm[P.TIP_X : P.TIP_X + len(tip_load.anchor_m)] = tip_load.anchor_m

    def initial_nodes(self) -> tuple[np.ndarray, np.ndarray]:
        """Positions (n, 3; m) and orientations (n, 4) of the configured initial state: straight
        along X, or on the centre line with the tube's parallel-transported frames (untwisted)."""
        n = self.n_nodes
        from_tip = self.instrument.length_m - np.arange(n) * self.instrument.element_length_m
        arc = self.initial.insertion_m - from_tip
        positions, orientations = np.zeros((n, 3)), np.tile(IDENTITY, (n, 1))
        if self.initial.shape is InitialShape.STRAIGHT or self.tube is None:
            positions[:, 0] = arc
            return positions, orientations
        for node, length in enumerate(arc):
            positions[node], frame = self.tube.pose_at_3d(float(length))
            orientations[node] = matrix_to_quaternion(frame)
        if np.any(np.abs(positions[0, 1:]) > 1e-12) or np.any(np.abs(orientations[0, 1:]) > 1e-12):
            raise ValueError(
                f"initial insertion_m = {self.initial.insertion_m} m puts the proximal node off the "
                "entrance straight, out of its guide")
        return positions, orientations

    # -- state -------------------------------------------------------------------------------

    @property
    def positions_m(self) -> np.ndarray:
        """(n, 3) node positions (m, tube frame), a view of the state."""
        return self._pos[0]

    @property
    def orientations(self) -> np.ndarray:
        """(n, 4) unit quaternions (w, x, y, z) of the node frames, a view of the state."""
        return self._quat[0]

    @property
    def q(self) -> np.ndarray:
        """Node positions (n, 3; m): the coordinates (the rotations are in `orientations`)."""
        return self.positions_m

    @property
    def v(self) -> np.ndarray:
        """Nodal velocities (m/s; angular velocities in rad/s, tube frame), a view of the state."""
        return self._dofs[K.Row.V]

    @property
    def a(self) -> np.ndarray:
        """Nodal accelerations (m/s^2, rad/s^2), a view of the state."""
        return self._dofs[K.Row.A]

    @property
    def newton_iterations(self) -> int:
        return self._iterations

    @property
    def insertion_m(self) -> float:
        """Proximal insertion, m: 0 when the tip is at the entrance of a straight instrument."""
        return float(self._pos[0, 0, 0] - self._step[K.StepSetting.DRIVE_ORIGIN])

    @property
    def rotation_rad(self) -> float:
        """The drive's rotation about X from the start (rad, accumulated)."""
        return float(self._step[K.StepSetting.ANGLE])

    @property
    def drive_axial_force_n(self) -> float:
        """Axial force the drive applies to the proximal node, N."""
        return float(self._dofs[K.Row.REACTION, K.DRIVE_DOF]) if self._modes[0] != K.DriveCode.LOAD else self._loads[0]

    @property
    def drive_torque_nm(self) -> float:
        """Torque about X the drive applies to the proximal node, N m."""
        return float(self._dofs[K.Row.REACTION, K.ROTATION_DOF]) if self._modes[1] != K.DriveCode.LOAD else self._loads[1]

    def reset(self, time_s: float = 0.0) -> None:
        """Back to the initial state, at rest, at time_s (s), the drive holding its position."""
        self._dofs[[K.Row.V, K.Row.A, K.Row.ABAR, K.Row.REACTION]] = 0.0
        positions, orientations = self.initial_nodes()
        self._pos[:] = positions
        self._quat[:] = orientations
        self._step[K.StepSetting.DRIVE_ORIGIN] = positions[0, 0] - self.initial.insertion_m
        self._step[K.StepSetting.ANGLE] = 0.0
        self._step[K.StepSetting.FACTOR_H] = 0.0  # no kept Jacobian: the same steps from here as a new model's
        self.time_s = time_s
        self._modes = _HOLD
        self._insertion_mode = DriveMode.POSITION
        self._loads = (0.0, 0.0)
        self._iterations, self._substeps = 0, 0
        self._tip_reference = orientations[-1].copy()
        self._tip_roll = 0.0
        if self.initial.shape is InitialShape.CENTRE_LINE and self.tube is not None:
            self.solve_static()
            self._iterations = 0
        else:  # one evaluation (no iteration): the contact and reactions of the initial state
            self._solve_piece(_HOLD, (self.insertion_m, 0.0), False, 1.0, 0)

    # -- stepping ----------------------------------------------------------------------------

    def _solve_piece(self, modes: tuple[int, int], targets: tuple[float, float], dynamic: bool, h: float,
                     max_iterations: int) -> int:
        """One solve to the targets (insertion m, rotation rad) of the axes' DriveCodes."""
        origin = self._step[K.StepSetting.DRIVE_ORIGIN]
        return self._solve(*self._arrays, modes[0], float(origin + targets[0]), modes[1], float(targets[1]),
                           bool(dynamic), float(h), int(max_iterations))

    def _drive_position(self) -> tuple[float, float]:
        return self.insertion_m, self.rotation_rad

    def _solve_dynamic(self, modes: tuple[int, int], targets: tuple[float, float], h: float) -> int:
        iterations = self._solve_piece(modes, targets, True, h, self.solver.max_iterations)
        if iterations >= 0:
            self.time_s += h
        return iterations

    def step(self, setpoint: DriveSetpoint, dt_s: Optional[float] = None) -> None:
        """Advance by dt_s (default: the solver's time step) under the drive setpoint: insertion
        (m, m/s or N) and its rotation part (rad, rad/s or N m about X; None: the rotation held
        where it is). Positions are reached at the end of the step, velocities held over it.
        Raises StepFailure (state unchanged) if even the smallest substep does not converge."""
        h = self.solver.time_step_s if dt_s is None else dt_s
        if not h > 0.0:
            raise ValueError(f"dt_s must be > 0, got {h}")
        rotation = setpoint.rotation or RotationSetpoint.velocity(0.0)
        modes = (_INSERTION_AXIS[setpoint.mode], _ROTATION_AXIS[rotation.mode])
        values = (float(setpoint.value), float(rotation.value))
        iterations = self._drive_step(*self._arrays, modes[0], values[0], modes[1], values[1], float(h),
                                      int(self.solver.max_iterations))
        if iterations >= 0:
            self.time_s += h
            self._iterations, self._substeps = iterations, 1
        else:
            starts = self._drive_position()
            targets = tuple(value if mode == K.DriveCode.POSITION else start + value * h
                            if mode == K.DriveCode.VELOCITY else start for mode, value, start in zip(modes, values, starts))
            saved = (self._dofs.copy(), self._pos.copy(), self._quat.copy(), self._step.copy(), self.time_s)
            try:
                self._iterations, self._substeps = advance_in_tiers(
                    lambda piece_h, piece: self._solve_dynamic(modes, piece, piece_h), self._drive_position,
                    lambda: self.time_s, h, targets, self.solver, lambda: self._restore(saved), self._step,
                    K.StepSetting.BACKTRACK)
            except StepFailure:
                self._restore(saved)
                raise
        self._modes = modes
        self._loads = (values[0] if modes[0] == _LOAD else 0.0, values[1] if modes[1] == _LOAD else 0.0)
        self._insertion_mode = setpoint.mode

    def _restore(self, saved: tuple) -> None:
        """The state saved before a step (dofs, positions, quaternions, step settings, time)."""
        self._dofs[:], self._pos[:], self._quat[:], self._step[:], self.time_s = saved
        self._step[K.StepSetting.FACTOR_H] = 0.0  # the band holds a failed substep's Jacobian

    def load_kernels(self, dt_s: float) -> None:
        """Call every compiled kernel that stepping and output may call (a whole step, the solve of a
        substep, the outputs), then reset(): numba loads each kernel from its cache at its first call,
        which takes ~35 ms, a stall in a real-time loop if it came with the first substepped step."""
        self.step(DriveSetpoint.position(self.insertion_m), dt_s)
        self._solve_dynamic(_HOLD, self._drive_position(), 0.5 * dt_s)
        self.output()
        self.reset()

    def solve_static(self, load_steps: int = 1) -> int:
        """Static equilibrium under the tip load, the drive holding its position and rotation, by
        load stepping (the tip load ramped in load_steps, halved where Newton fails). Returns the
        Newton iterations."""
        P = K.Param
        tip = slice(P.TIP_FX, P.TIP_MZ + 1)
        full = self._prm[tip].copy()
        self._dofs[[K.Row.V, K.Row.A, K.Row.ABAR]] = 0.0

        def solve_at(level: float) -> int:
            self._prm[tip] = level * full
            return self._solve_piece(_HOLD, self._drive_position(), False, 1.0, STATIC_MAX_ITERATIONS)

        try:
            total = ramp_load(solve_at, load_steps)
        finally:
            self._prm[tip] = full
        self._iterations, self._substeps = total, 0
        return total

    # -- outputs -----------------------------------------------------------------------------

    def element_deformations(self) -> np.ndarray:
        """(n_elements, 6) generalised deformations (element.Deformation; m, the twist in rad)."""
        out = np.zeros((len(self._l0), N_DEFORMATIONS))
        K.element_deformations(self._pos, self._quat, np.zeros((self.n_nodes, 3, 3)), self._l0, self._scratch, out)
        return out

    def node_frames(self) -> np.ndarray:
        """(n, 3, 3) node frames (columns e_x along the wire, e_y, e_z; tube frame)."""
        frames = np.zeros((self.n_nodes, 3, 3))
        node_frames(self._quat[0], frames)
        return frames

    def max_curvature_1_m(self) -> float:
        """The largest end curvature of any element in either bending plane (1/m)."""
        e = self.element_deformations()
        l0 = self._l0[:, None]
        bend = np.concatenate([e[:, 1:3], e[:, 3:5]], axis=1)
        ends = np.concatenate([4 * bend[:, 0::2] - 2 * bend[:, 1::2], -2 * bend[:, 0::2] + 4 * bend[:, 1::2]], axis=1)
        return float(np.max(np.abs(ends / l0**2)))

    def output(self) -> SpatialStepOutput:
        """The outputs at the current state (allocates: call it at the rate you record)."""
        rates = self.v.reshape(-1, DOFS_PER_NODE)
        table, out = self._node_out, ContactOut
        positions = self._pos[0].copy()
        frames = self.node_frames()
        force = table[:, out.FX : out.FZ + 1].copy()
        moment = table[:, out.MX : out.MZ + 1].copy()
        reaction = self._dofs[K.Row.REACTION, :DOFS_PER_NODE]
        drive_force = np.array([self.drive_axial_force_n, reaction[SpatialDof.Y], reaction[SpatialDof.Z]])
        drive_moment = np.array([self.drive_torque_nm, reaction[SpatialDof.RY], reaction[SpatialDof.RZ]])
        tip_force, tip_moment = np.zeros(3), np.zeros(3)
        P = K.Param
        tip_force[:] = -self._prm[P.TIP_FX : P.TIP_FZ + 1]
        tip_moment[:] = -self._prm[P.TIP_MX : P.TIP_MZ + 1]
        if self._prm[P.TIP_K] != 0.0:
            tip_force += self._prm[P.TIP_K] * (positions[-1] - self._prm[P.TIP_X : P.TIP_Z + 1])
        roll = roll_about_own_axis(self._tip_reference, self._quat[0, -1])
        self._tip_roll += math.remainder(roll - self._tip_roll, 2.0 * math.pi)
        return SpatialStepOutput(
            time_s=self.time_s,
            insertion_m=self.insertion_m,
            drive_mode=self._insertion_mode,
            node_positions_m=positions,
            node_angles_rad=np.arctan2(frames[:, 1, 0], frames[:, 0, 0]),
            node_velocities_m_s=rates[:, :P_ROT].copy(),
            node_angular_velocities_rad_s=rates[:, P_ROT:].copy(),
            contact_force_n=force,
            contact_moment_nm=moment,
            normal_force_n=table[:, out.FN].copy(),
            tangential_force_n=table[:, out.FT].copy(),
            contact_region=table[:, out.REGION].astype(np.int8),
            wall_force_n=force.sum(axis=0),
            wall_moment_nm=(np.cross(positions, force) + moment).sum(axis=0),
            drive_force_n=drive_force,
            drive_moment_nm=drive_moment,
            tip_load_force_n=tip_force,
            tip_load_moment_nm=tip_moment,
            max_bending_stress_pa=self.instrument.section.bending_stress_pa(self.max_curvature_1_m()),
            newton_iterations=self._iterations,
            substeps=self._substeps,
            drive_setpoint=np.zeros((2, 3)),
            node_orientations=self._quat[0].copy(),
            drive_rotation_rad=self.rotation_rad,
            drive_torque_nm=self.drive_torque_nm,
            tip_rotation_rad=self._tip_roll,
        )
