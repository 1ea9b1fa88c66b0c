"""The hot path: residual and exact Jacobian of the whole instrument, banded solve, Newton loop.

Everything here is compiled with numba and works on flat arrays; the typed classes in `model.py`
pack their data into these arrays once, by the layouts below (numba reads their members and the
module-level offsets as compile-time constants). Degrees of freedom are ordered node by node
(x0, y0, phi0, x1, ...), so one element couples six consecutive unknowns and the Jacobian is banded
with 5 sub- and 5 super-diagonals: the solve costs O(n) in the number of elements.

A step is one call from Python, `drive_step`: the drive's target, then `newton_solve`, which
evaluates the residual (`assemble_residual`) and builds the Jacobian (`add_jacobian`) only when
there is an update to solve for, so the evaluation that converges costs a residual alone.
"""

from __future__ import annotations

import math
from enum import auto

import numpy as np

from .band import band_width, make_band_solver
from .jit import inline_kernel, kernel

from .beam import (
    DOFS_PER_NODE, ELEMENT_DOFS, N_DEFORMATIONS, PHI_P, PHI_Q, NodeDof, element_first_order, element_hessian,
)
from .bezier import cubic
from .contact import N_ALONG, AlongColumn, ContactRegion, coefficients_along, friction_ratio, friction_ratio_weights, normal_force
from .layout import Indices, pack_blocks
from .segments import SegmentKind
from .tube import QUINTIC_COEFFS, SEGMENT_PARAMS, ArcPar, BezierPar, LinePar, SegmentBox, _arc_frame, closest_point_kernel


class Param(Indices):
    """Entries of the parameter vector `prm` (SI units)."""

    EA = auto()  #: axial stiffness (N)
    EI = auto()  #: bending stiffness (N m^2)
    DAMPING_S = auto()  #: material damping time (s)
    WALL_A = auto()  #: inner contact offset a (m)
    WALL_B = auto()  #: outer contact offset b (m)
    WALL_K = auto()  #: wall stiffness (N/m)
    WALL_C = auto()  #: wall damping (N s/m)
    FRICTION_MODEL = auto()  #: a FrictionModel code
    MU_C = auto()  #: kinetic friction coefficient
    MU_S = auto()  #: static friction coefficient
    V_S = auto()  #: Stribeck speed (m/s)
    C_V = auto()  #: friction regularisation (s/m)
    WIRE_RADIUS = auto()  #: lever arm of the friction force about the node (m)
    TIP_TYPE = auto()  #: a TipType code
    TIP_FX = auto()  #: tip force (N)
    TIP_FY = auto()
    TIP_MZ = auto()  #: tip moment (N m)
    TIP_K = auto()  #: tip spring stiffness (N/m)
    TIP_X = auto()  #: tip spring anchor (m)
    TIP_Y = auto()
    DRIVE_FORCE = auto()  #: axial force on the proximal node when force-driven (N)
    FRICTION_ALONG = auto()  #: 1: the coefficients vary along the tube (contact.AlongColumn columns in seg_par)
    FRICTION_BLEND_M = auto()  #: their blend across a segment boundary (m)
    BEND_SEGMENT = auto()  #: the index of the moving bending section, -1 if the tube does not move
    BEND_ANGLE = auto()  #: its angle theta (rad)
    BEND_RATE = auto()  #: d theta / dt (rad/s): the wall moves
    BEND_LENGTH = auto()  #: its length L_b (m)
    BEND_X0 = auto()  #: where it starts (m) and its heading there (rad)
    BEND_Y0 = auto()
    BEND_HEADING0 = auto()
    BEND_T0X = auto()  #: the unit tangent there (cos, sin of the heading)
    BEND_T0Y = auto()
    BEND_PACKED = auto()  #: the angle (rad) the segment table is packed at; then, by bend_cache:
    BEND_END_X = auto()  #: the section's end at it (m)
    BEND_END_Y = auto()
    BEND_END_DX = auto()  #: and the end's rate d/dtheta (m/rad)
    BEND_END_DY = auto()


N_PARAMS = len(Param)


class TipType(Indices):
    """The load on the tip, as coded in prm[Param.TIP_TYPE]."""

    NONE = auto()
    FORCE = auto()
    SPRING = auto()


class StepSetting(Indices):
    """Entries of the step-settings vector: time step (s), generalised-alpha coefficients,
    residual tolerances (N, N m), the drive position at the end of the step (m), the drive
    position of zero insertion (m) and whether Newton backtracks (1: the last resort of a step
    that fails even in its smallest substeps, see newton_solve)."""

    H = auto()
    ALPHA_M = auto()
    ALPHA_F = auto()
    BETA = auto()
    GAMMA = auto()
    FORCE_TOL = auto()
    MOMENT_TOL = auto()
    DRIVE_X = auto()
    DRIVE_ORIGIN = auto()
    BACKTRACK = auto()  #: 1: newton_solve backs along an update that leaves the residual no smaller


N_STEP = len(StepSetting)


class StateRow(Indices):
    """Rows of a state block: coordinates, velocities, accelerations and the generalised-alpha
    pseudo-accelerations."""

    Q = auto()
    V = auto()
    A = auto()
    ABAR = auto()


class DriveCode(Indices):
    """The drive's mode as the kernels take it (a DriveMode): the step reaches a position, holds
    a velocity or applies an axial force (the proximal x then free)."""

    POSITION = auto()
    VELOCITY = auto()
    FORCE = auto()


class NodeOut(Indices):
    """Columns of the per-node output table: wall force (N) and moment (N m) on the node, its
    normal and tangential parts (N), and the ContactRegion code."""

    FX = auto()
    FY = auto()
    MZ = auto()
    FN = auto()
    FT = auto()
    REGION = auto()


N_NODE_OUT = len(NodeOut)
# The ContactRegion codes as the floats of the table (numba does not cast an IntEnum to float).
_OUTSIDE, _FREE = float(ContactRegion.OUTSIDE), float(ContactRegion.FREE)
_TRANSITION, _FULL = float(ContactRegion.TRANSITION), float(ContactRegion.FULL)


class ContactWrt(Indices):
    """Columns of the nodal contact Jacobian: d/d(px, py, vx, vy). Its rows are the node's
    dofs (NodeDof): the wall force (fx, fy) and moment mz."""

    PX = auto()
    PY = auto()
    VX = auto()
    VY = auto()


N_CONTACT_WRT = len(ContactWrt)


class NodeTrig(Indices):
    """Columns of the per-node table of the sine and cosine of the node angle phi: taken once per
    evaluation and shared by the two elements at the node."""

    SIN = auto()
    COS = auto()


N_NODE_TRIG = len(NodeTrig)

#: The proximal node (node 0, so its dofs come first) sits in the guide: y and phi are held at 0,
#: and the drive sets x unless it applies a force.
GUIDE_Y_DOF = NodeDof.Y
GUIDE_PHI_DOF = NodeDof.PHI
GUIDED_DOFS = (GUIDE_Y_DOF, GUIDE_PHI_DOF)
DRIVE_DOF = NodeDof.X

#: Half bandwidth of the Jacobian (an element couples ELEMENT_DOFS consecutive dofs) and the
#: width of its pivoting band storage.
KL = KU = ELEMENT_DOFS - 1
BAND_WIDTH = band_width(KL, KU)
band_solve = make_band_solver(KL, KU)

#: Shapes of the blocks of the flat scratch array: e and D = de/dq_e of one element, its Hessians
#: as element_hessian gives them (H0 = d2e1/dq_e2 and the bending rows bend_p, bend_q), the bending
#: stresses times their Hessians G = s2 d2e2/dq_e2 + s3 d2e3/dq_e2, the rows of S D (stress per unit
#: of dq_e) and H v (the rates' dependence on q_e) of its Jacobian, and the Bezier quintic; and of the
#: nodal contact Jacobian (one per node, in node_jac).
_E_SHAPE = (N_DEFORMATIONS,)
_D_SHAPE = _SD_SHAPE = _HV_SHAPE = (N_DEFORMATIONS, ELEMENT_DOFS)
_H0_SHAPE = _G_SHAPE = (ELEMENT_DOFS, ELEMENT_DOFS)
_BEND_SHAPE = (ELEMENT_DOFS,)
_JAC_SHAPE = (DOFS_PER_NODE, N_CONTACT_WRT)
_QUINTIC_SHAPE = (QUINTIC_COEFFS,)
SCRATCH = pack_blocks((
    ("e", _E_SHAPE), ("D", _D_SHAPE), ("H0", _H0_SHAPE), ("bend_p", _BEND_SHAPE), ("bend_q", _BEND_SHAPE),
    ("G", _G_SHAPE), ("SD", _SD_SHAPE), ("Hv", _HV_SHAPE), ("quintic", _QUINTIC_SHAPE),
))
# Offsets as plain module integers for the kernels; each block ends where the next begins.
_E, _D, _H0, _BEND_P, _BEND_Q, _G, _SD, _HV, _QUINTIC = (
    SCRATCH.offsets[name] for name in ("e", "D", "H0", "bend_p", "bend_q", "G", "SD", "Hv", "quintic"))
SCRATCH_SIZE = SCRATCH.size
#: After those blocks the scratch array holds one row per element of what assemble_residual
#: computes and add_jacobian needs again at the same (q, v): e and the stresses s (first row), D
#: (the next N_DEFORMATIONS rows).
ELEMENT_CACHE_SHAPE = (1 + N_DEFORMATIONS, ELEMENT_DOFS)
_CACHE_E, _CACHE_S = 0, N_DEFORMATIONS  # where e and s start in the first row


def scratch_size(n_elements: int) -> int:
    """Entries of the scratch array of a model of n_elements."""
    return SCRATCH_SIZE + n_elements * ELEMENT_CACHE_SHAPE[0] * ELEMENT_CACHE_SHAPE[1]


#: Rows of the per-dof table: the state at t_n and the trial state at t_n + h (each a block of
#: StateRow rows), the lumped mass, the support reactions (at the fixed dofs), the residual, the
#: Newton update, and the state a step started from (where a compiled loop may start it again).
N_STATE_ROWS = len(StateRow)
DOF_ROWS = pack_blocks((
    ("state", (N_STATE_ROWS,)), ("trial", (N_STATE_ROWS,)), ("mass", (1,)), ("reaction", (1,)),
    ("residual", (1,)), ("delta", (1,)), ("saved", (N_STATE_ROWS,)),
))
_STATE, _TRIAL, _MASS, _REACTION, _RESIDUAL, _DELTA, _SAVED = (
    DOF_ROWS.offsets[name] for name in ("state", "trial", "mass", "reaction", "residual", "delta", "saved"))
N_DOF_ROWS = DOF_ROWS.size


class Workspace:
    """The arrays of one model that the kernels read and write, allocated once so that the
    kernels never allocate. Few arrays on purpose: each argument of a compiled call costs
    dispatch time.

    dofs: the per-dof table (DOF_ROWS; its blocks by name below); band: the Jacobian;
    node_out: the contact outputs per node (NodeOut); node_trig and node_jac: what
    `assemble_residual` leaves per node for `add_jacobian` (sin and cos of phi, the contact
    Jacobian)."""

    def __init__(self, n_dofs: int):
        n_nodes = n_dofs // DOFS_PER_NODE
        self.dofs = np.zeros((N_DOF_ROWS, n_dofs))
        self.band = np.zeros((n_dofs, BAND_WIDTH))
        self.scratch = np.zeros(scratch_size(n_nodes - 1))
        self.node_out = np.zeros((n_nodes, N_NODE_OUT))
        self.node_trig = np.zeros((n_nodes, N_NODE_TRIG))
        self.node_jac = np.zeros((n_nodes, *_JAC_SHAPE))

    @property
    def state(self) -> np.ndarray:
        """The state at t_n (StateRow x dofs), a view."""
        return self.dofs[_STATE:_TRIAL]

    @property
    def trial(self) -> np.ndarray:
        """The trial state of the last solve (StateRow x dofs), a view."""
        return self.dofs[_TRIAL:_MASS]

    @property
    def mass(self) -> np.ndarray:
        return self.dofs[_MASS]

    @property
    def reaction(self) -> np.ndarray:
        return self.dofs[_REACTION]

    @property
    def residual(self) -> np.ndarray:
        return self.dofs[_RESIDUAL]


@kernel
def scratch_views(scratch):
    """The blocks of the scratch array as arrays of their shapes (e, D, H0, bend_p, bend_q, G, SD,
    Hv, quintic, then the element cache: elements x ELEMENT_CACHE_SHAPE): taken once per solve and
    handed down, since every reshape is a call into numba's helpers."""
    return (
        scratch[_E:_D],
        scratch[_D:_H0].reshape(_D_SHAPE),
        scratch[_H0:_BEND_P].reshape(_H0_SHAPE),
        scratch[_BEND_P:_BEND_Q],
        scratch[_BEND_Q:_G],
        scratch[_G:_SD].reshape(_G_SHAPE),
        scratch[_SD:_HV].reshape(_SD_SHAPE),
        scratch[_HV:_QUINTIC].reshape(_HV_SHAPE),
        scratch[_QUINTIC:SCRATCH_SIZE],
        scratch[SCRATCH_SIZE:].reshape((-1,) + ELEMENT_CACHE_SHAPE),
    )


@inline_kernel
def _element_geometry(q, node_trig, el):
    """l = (lx, ly) of element el (nodes el and el + 1) and the sines and cosines of its end angles."""
    p, r = DOFS_PER_NODE * el, DOFS_PER_NODE * (el + 1)
    lx, ly = q[r + NodeDof.X] - q[p + NodeDof.X], q[r + NodeDof.Y] - q[p + NodeDof.Y]
    sp, cp = node_trig[el, NodeTrig.SIN], node_trig[el, NodeTrig.COS]
    sq, cq = node_trig[el + 1, NodeTrig.SIN], node_trig[el + 1, NodeTrig.COS]
    return lx, ly, sp, cp, sq, cq


@inline_kernel
def _element_first_order(q, node_trig, el, l0, e, D):
    """element_first_order of element el; returns its _element_geometry."""
    lx, ly, sp, cp, sq, cq = _element_geometry(q, node_trig, el)
    element_first_order(lx, ly, sp, cp, sq, cq, l0, e, D)
    return lx, ly, sp, cp, sq, cq


@inline_kernel
def _node_trig(q, node_trig):
    for node in range(node_trig.shape[0]):
        phi = q[DOFS_PER_NODE * node + NodeDof.PHI]
        node_trig[node, NodeTrig.SIN] = math.sin(phi)
        node_trig[node, NodeTrig.COS] = math.cos(phi)


@inline_kernel
def _element_stresses(v, base, e, D, s11, sb, damping):
    """Stresses s = S (e + damping * de/dt) of the element whose dofs start at v[base]."""
    r0 = r1 = r2 = 0.0
    for j in range(ELEMENT_DOFS):
        r0 += D[0, j] * v[base + j]
        r1 += D[1, j] * v[base + j]
        r2 += D[2, j] * v[base + j]
    t0 = e[0] + damping * r0
    t1 = e[1] + damping * r1
    t2 = e[2] + damping * r2
    return s11 * t0, sb * (4.0 * t1 - 2.0 * t2), sb * (-2.0 * t1 + 4.0 * t2)


@inline_kernel
def _band_add(band, i, j, value):
    band[i, j - i + KL] += value


@inline_kernel
def bend_shape_rates(phi, c, s):
    """(S', C') at phi = theta sigma (c, s: its cosine and sine), the derivatives of S = sin(phi) / phi
    and C = (1 - cos phi) / phi: a bending section's point at sigma is P0 + L_b sigma (S t0 + C n0),
    so d/dtheta of it is L_b sigma^2 (S' t0 + C' n0)."""
    if abs(phi) < 1e-4:
        return -phi / 3.0, 0.5 - phi * phi / 8.0
    return (phi * c - s) / (phi * phi), (phi * s - 1.0 + c) / (phi * phi)


@inline_kernel
def bend_end_offset(theta, length, c, s):
    """(along, side) (m): the end of a bending section of length L_b at angle theta (c, s: its cosine
    and sine) from its start, along its start tangent and toward the side it bends to: L_b (S, C)."""
    if abs(theta) < 1e-8:
        return length, 0.5 * length * theta
    return length * s / theta, length * (1.0 - c) / theta


@inline_kernel
def bend_wall_point_rate(sigma, prm):
    """(dx/dtheta, dy/dtheta, dheading/dtheta) of the wall's material point at sigma in [0, 1] along
    the bending section (sigma > 1: rigidly beyond it, at its end)."""
    theta, length = prm[Param.BEND_ANGLE], prm[Param.BEND_LENGTH]
    sigma = min(sigma, 1.0)
    phi = theta * sigma
    ds, dc = bend_shape_rates(phi, math.cos(phi), math.sin(phi))
    t0x, t0y = prm[Param.BEND_T0X], prm[Param.BEND_T0Y]
    scale = length * sigma * sigma
    return scale * (ds * t0x - dc * t0y), scale * (ds * t0y + dc * t0x), sigma


@inline_kernel
def _wall_at_rest(seg, u, prm):
    """Whether the wall's material points at a foot at parameter u of segment seg stay put when
    the bending section moves: no section, or the foot before it."""
    bend = int(prm[Param.BEND_SEGMENT])
    return bend < 0 or seg < bend or u < 0.0


@inline_kernel
def _wall_rate_per_angle(px, py, cx, cy, seg, u, prm):
    """(dx/dtheta (m/rad), dy/dtheta (m/rad), dheading/dtheta) of the wall's material point at the
    node (px, py), whose foot (cx, cy) at parameter u of segment seg is not _wall_at_rest: in the
    bending section (sigma = u) dc/dtheta + sigma z x (p - c); after it, rigidly with its end E,
    dE/dtheta + z x (p - E)."""
    if seg == int(prm[Param.BEND_SEGMENT]):
        dcx, dcy, spin = bend_wall_point_rate(u, prm)
        return dcx - spin * (py - cy), dcy + spin * (px - cx), spin
    ex, ey = prm[Param.BEND_END_X], prm[Param.BEND_END_Y]
    return prm[Param.BEND_END_DX] - (py - ey), prm[Param.BEND_END_DY] + (px - ex), 1.0


@inline_kernel
def _wall_velocity(px, py, cx, cy, tx, ty, kappa, w, seg, u, prm):
    """Velocity (m/s) of the wall's material point at the node (px, py), whose foot is (cx, cy) at
    parameter u of segment seg, and its gradient d(vw)/d(px, py) (j00, j01, j10, j11): theta' times
    _wall_rate_per_angle; at rest before the bending section."""
    rate = prm[Param.BEND_RATE]
    if rate == 0.0 or _wall_at_rest(seg, u, prm):
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    dx, dy, spin = _wall_rate_per_angle(px, py, cx, cy, seg, u, prm)
    if seg == int(prm[Param.BEND_SEGMENT]):
        # d sigma / dp = t / (L_b (1 - kappa w)); z x (p - c) = -w t; the dc/dsigma terms cancel.
        per = -w / (prm[Param.BEND_LENGTH] * (1.0 - kappa * w))
        return (rate * dx, rate * dy,
                rate * per * tx * tx, rate * (per * tx * ty - spin), rate * (per * ty * tx + spin), rate * per * ty * ty)
    return rate * dx, rate * dy, 0.0, -rate, rate, 0.0


@kernel
def holding_moment(q, node_out, seg_type, seg_par, prm, quintic):
    """The moment (N m) the bending section's drive applies to hold it at its angle against the
    wall's forces and moments of node_out (NodeOut FX, FY, MZ) on the nodes at q, by virtual work:
    their sum times _wall_rate_per_angle at each node. quintic: scratch (QUINTIC_COEFFS)."""
    total = 0.0
    for node in range(node_out.shape[0]):
        if node_out[node, NodeOut.FN] == 0.0:
            continue
        base = DOFS_PER_NODE * node
        px, py = q[base + NodeDof.X], q[base + NodeDof.Y]
        _, cx, cy, _, _, _, seg, u = closest_point_kernel(px, py, seg_type, seg_par, quintic)
        if _wall_at_rest(seg, u, prm):
            continue
        dx, dy, spin = _wall_rate_per_angle(px, py, cx, cy, seg, u, prm)
        total += node_out[node, NodeOut.FX] * dx + node_out[node, NodeOut.FY] * dy + node_out[node, NodeOut.MZ] * spin
    return total


_BOX = SEGMENT_PARAMS - len(SegmentBox)
#: cos(k pi / 2) for k = 0..3 (sin(k pi / 2) = cos((k + 3) pi / 2))
_QUARTER_COS = (1.0, 0.0, -1.0, 0.0)


@kernel
def bend_cache(prm):
    """What the wall's velocity needs of the bending section at its angle prm[BEND_ANGLE]
    (BEND_END_*), and that angle as the one the segment table is packed at (BEND_PACKED)."""
    theta, length = prm[Param.BEND_ANGLE], prm[Param.BEND_LENGTH]
    c, s = math.cos(theta), math.sin(theta)
    along, side = bend_end_offset(theta, length, c, s)
    ds, dc = bend_shape_rates(theta, c, s)
    t0x, t0y = prm[Param.BEND_T0X], prm[Param.BEND_T0Y]
    prm[Param.BEND_PACKED] = theta
    prm[Param.BEND_END_X] = prm[Param.BEND_X0] + along * t0x - side * t0y
    prm[Param.BEND_END_Y] = prm[Param.BEND_Y0] + along * t0y + side * t0x
    prm[Param.BEND_END_DX], prm[Param.BEND_END_DY] = length * (ds * t0x - dc * t0y), length * (ds * t0y + dc * t0x)


@kernel
def repack_from_bend(seg_type, seg_par, prm):
    """Repack the planar segment table from the bending section on, for its angle prm[BEND_ANGLE]:
    the section a line (|theta| < 1e-9) or an arc of radius L_b / |theta|, each line and arc after
    it chained from its end with its own length, or radius and sweep (as tube.pack_planar); and
    bend_cache."""
    bend = int(prm[Param.BEND_SEGMENT])
    bend_cache(prm)
    x, y, heading = prm[Param.BEND_X0], prm[Param.BEND_Y0], prm[Param.BEND_HEADING0]
    theta, length = prm[Param.BEND_ANGLE], prm[Param.BEND_LENGTH]
    for i in range(bend, seg_type.shape[0]):
        row = seg_par[i]
        if i == bend:
            if abs(theta) < 1e-9:
                seg_type[i] = SegmentKind.LINE
                row[LinePar.LENGTH] = length
            else:
                seg_type[i] = SegmentKind.ARC
                row[ArcPar.RADIUS], row[ArcPar.SWEEP] = length / abs(theta), theta
        tx, ty = math.cos(heading), math.sin(heading)
        if seg_type[i] == SegmentKind.LINE:
            row[LinePar.X], row[LinePar.Y], row[LinePar.TX], row[LinePar.TY] = x, y, tx, ty
            ex, ey = x + row[LinePar.LENGTH] * tx, y + row[LinePar.LENGTH] * ty
            row[_BOX + SegmentBox.X_MIN], row[_BOX + SegmentBox.X_MAX] = min(x, ex), max(x, ex)
            row[_BOX + SegmentBox.Y_MIN], row[_BOX + SegmentBox.Y_MAX] = min(y, ey), max(y, ey)
            x, y = ex, ey
            continue
        radius, sweep = row[ArcPar.RADIUS], row[ArcPar.SWEEP]
        turn = 1.0 if sweep > 0.0 else -1.0
        cx, cy = x - turn * radius * ty, y + turn * radius * tx
        start = math.atan2(y - cy, x - cx)
        row[ArcPar.CX], row[ArcPar.CY], row[ArcPar.START] = cx, cy, start
        row[ArcPar.P0X], row[ArcPar.P0Y], row[ArcPar.T0X], row[ArcPar.T0Y] = _arc_frame(row, 0.0)
        row[ArcPar.P1X], row[ArcPar.P1Y], row[ArcPar.T1X], row[ArcPar.T1Y] = _arc_frame(row, 1.0)
        x, y = row[ArcPar.P1X], row[ArcPar.P1Y]
        heading += sweep
        # The box: both ends and the circle's points at the headings of 0, 90, 180, 270 deg it passes.
        low, high = min(start, start + sweep), max(start, start + sweep)
        x_min, x_max = min(row[ArcPar.P0X], x), max(row[ArcPar.P0X], x)
        y_min, y_max = min(row[ArcPar.P0Y], y), max(row[ArcPar.P0Y], y)
        quarter = math.ceil(low / (0.5 * math.pi))
        while quarter * 0.5 * math.pi <= high:
            cos_q, sin_q = _QUARTER_COS[quarter % 4], _QUARTER_COS[(quarter + 3) % 4]  # exact: the box only bounds
            qx, qy = cx + radius * cos_q, cy + radius * sin_q
            x_min, x_max, y_min, y_max = min(x_min, qx), max(x_max, qx), min(y_min, qy), max(y_max, qy)
            quarter += 1
        row[_BOX + SegmentBox.X_MIN], row[_BOX + SegmentBox.X_MAX] = x_min, x_max
        row[_BOX + SegmentBox.Y_MIN], row[_BOX + SegmentBox.Y_MAX] = y_min, y_max


@kernel
def repack_if_bent(seg_type, seg_par, prm):
    """repack_from_bend where the tube has a bending section whose angle changed since the
    segment table was packed (a few comparisons otherwise)."""
    if prm[Param.BEND_SEGMENT] >= 0.0 and prm[Param.BEND_ANGLE] != prm[Param.BEND_PACKED]:
        repack_from_bend(seg_type, seg_par, prm)


@inline_kernel
def _foot_parameter_length(seg, u, seg_type, seg_par):
    """(sigma, dsigma/ds) of a foot point at parameter u of segment seg: sigma = S0 + u L, the arc
    length along lines and arcs, and along a Bezier its parameter scaled to its length; behind
    the entrance (u < 0, in m) the arc length u."""
    if u < 0.0:
        return u, 1.0
    first = seg_par.shape[1] - N_ALONG
    par = seg_par[seg]
    length = par[first + AlongColumn.LENGTH]
    sigma = par[first + AlongColumn.S0] + u * length
    if seg_type[seg] != SegmentKind.BEZIER:
        return sigma, 1.0
    _, dx, _ = cubic(par[BezierPar.P1X], par[BezierPar.P2X], par[BezierPar.P3X], par[BezierPar.P4X], u)
    _, dy, _ = cubic(par[BezierPar.P1Y], par[BezierPar.P2Y], par[BezierPar.P3Y], par[BezierPar.P4Y], u)
    return sigma, length / math.sqrt(dx * dx + dy * dy)


@inline_kernel
def node_contact(px, py, vx, vy, prm, seg_type, seg_par, quintic, jac, out):
    """Wall force on one node: fills the row out (NodeOut: fx, fy, mz, F_n, F_t, region) and
    jac (NodeDof x ContactWrt): d(fx, fy, mz)/d(px, py, vx, vy)."""
    for r in range(N_NODE_OUT):
        out[r] = 0.0
    out[NodeOut.REGION] = _OUTSIDE
    jac[:, :] = 0.0
    inside, cx, cy, tx, ty, kappa, seg, u = closest_point_kernel(px, py, seg_type, seg_par, quintic)
    if not inside:
        return
    a, b = prm[Param.WALL_A], prm[Param.WALL_B]
    nx, ny = -ty, tx
    w = (px - cx) * nx + (py - cy) * ny
    offset = abs(w)
    if offset < a:
        out[NodeOut.REGION] = _FREE
        return
    out[NodeOut.REGION] = _TRANSITION if offset <= b else _FULL
    sg = 1.0 if w >= 0.0 else -1.0
    enx, eny = sg * nx, sg * ny
    # Relative to the wall, which moves where a bending section is being steered.
    vwx, vwy, j00, j01, j10, j11 = _wall_velocity(px, py, cx, cy, tx, ty, kappa, w, seg, u, prm)
    vx, vy = vx - vwx, vy - vwy
    vn = enx * vx + eny * vy
    vt = tx * vx + ty * vy
    fn, dfn_dx, dfn_dv = normal_force(offset, vn, a, b, prm[Param.WALL_K], prm[Param.WALL_C])
    if fn >= 0.0:
        return  # wall damping would pull the node into the wall: clipped (MODEL.md §4)
    model, v_s, c_v = int(prm[Param.FRICTION_MODEL]), prm[Param.V_S], prm[Param.C_V]
    mu_c, mu_s, dmu_c, dmu_s = prm[Param.MU_C], prm[Param.MU_S], 0.0, 0.0
    sigma_per_s = 1.0
    if prm[Param.FRICTION_ALONG] != 0.0:
        sigma, sigma_per_s = _foot_parameter_length(seg, u, seg_type, seg_par)
        mu_c, mu_s, dmu_c, dmu_s = coefficients_along(sigma, seg_par, seg_par.shape[1] - N_ALONG,
                                                      prm[Param.FRICTION_BLEND_M])
    g, dg = friction_ratio(vt, model, mu_c, mu_s, v_s, c_v)
    ft = fn * g
    ro = prm[Param.WIRE_RADIUS]
    out[NodeOut.FX] = fn * enx + ft * tx
    out[NodeOut.FY] = fn * eny + ft * ty
    out[NodeOut.MZ] = -sg * ro * ft
    out[NodeOut.FN] = fn
    out[NodeOut.FT] = ft

    # Moving the node moves its foot point: ds = T.dP / (1 - kappa w).
    scale = kappa / (1.0 - kappa * w)
    vnor = nx * vx + ny * vy
    # Gradients over the columns ContactWrt (px, py, vx, vy).
    dfn = (
        dfn_dx * enx - dfn_dv * sg * scale * vt * tx - dfn_dv * (enx * j00 + eny * j10),
        dfn_dx * eny - dfn_dv * sg * scale * vt * ty - dfn_dv * (enx * j01 + eny * j11),
        dfn_dv * enx,
        dfn_dv * eny,
    )
    dvt = (scale * vnor * tx - (tx * j00 + ty * j10), scale * vnor * ty - (tx * j01 + ty * j11), tx, ty)
    dg_ds = 0.0  # through the coefficients, where they change along the tube: dg/ds, ds = T.dP / (1 - kappa w)
    if dmu_c != 0.0 or dmu_s != 0.0:
        w_c, w_s, t, _ = friction_ratio_weights(vt, model, v_s, c_v)
        dg_ds = (w_c * dmu_c + w_s * dmu_s) * t * sigma_per_s / (1.0 - kappa * w)
    dg_dp = (dg_ds * tx, dg_ds * ty, 0.0, 0.0)
    for c in range(N_CONTACT_WRT):
        dft = g * dfn[c] + fn * dg * dvt[c] + fn * dg_dp[c]
        jac[NodeDof.X, c] = enx * dfn[c] + tx * dft
        jac[NodeDof.Y, c] = eny * dfn[c] + ty * dft
        jac[NodeDof.PHI, c] = -sg * ro * dft
    # Rotation of e_n and e_t with the foot point (position columns only).
    den_x, den_y = -sg * scale * tx, -sg * scale * ty  # d e_n = (den_x, den_y) * (T.dP) * T-direction
    jac[NodeDof.X, ContactWrt.PX] += fn * den_x * tx + ft * scale * nx * tx
    jac[NodeDof.X, ContactWrt.PY] += fn * den_x * ty + ft * scale * nx * ty
    jac[NodeDof.Y, ContactWrt.PX] += fn * den_y * tx + ft * scale * ny * tx
    jac[NodeDof.Y, ContactWrt.PY] += fn * den_y * ty + ft * scale * ny * ty


@kernel
def assemble(q, v, prm, l0, seg_type, seg_par, coef_k, coef_c, residual, band, scratch, node_out, node_trig, node_jac):
    """residual = f_int(q, v) - f_ext(q, v) (N, N m; no inertia) and
    band += coef_k * d(residual)/dq + coef_c * d(residual)/dv."""
    views = scratch_views(scratch)
    assemble_residual(q, v, prm, l0, seg_type, seg_par, residual, views, node_out, node_trig, node_jac)
    add_jacobian(q, v, prm, l0, coef_k, coef_c, band, views, node_out, node_trig, node_jac)


@kernel
def assemble_residual(q, v, prm, l0, seg_type, seg_par, residual, views, node_out, node_trig, node_jac):
    """residual = f_int(q, v) - f_ext(q, v) (N, N m; no inertia) and the contact outputs node_out;
    leaves in node_trig, node_jac and the element cache (the last of views, the scratch_views of the
    scratch array) what add_jacobian needs at the same (q, v)."""
    quintic, cache = views[-2], views[-1]
    n_nodes = q.shape[0] // DOFS_PER_NODE
    residual[:] = 0.0
    ea, ei, damping = prm[Param.EA], prm[Param.EI], prm[Param.DAMPING_S]
    _node_trig(q, node_trig)
    for el in range(n_nodes - 1):
        base = DOFS_PER_NODE * el
        l0e = l0[el]
        row, D = cache[el, 0], cache[el, 1:]
        _element_first_order(q, node_trig, el, l0e, row, D)
        s0, s1, s2 = _element_stresses(v, base, row, D, ea / l0e, ei / (l0e * l0e * l0e), damping)
        row[_CACHE_S], row[_CACHE_S + 1], row[_CACHE_S + 2] = s0, s1, s2
        for i in range(ELEMENT_DOFS):
            residual[base + i] += D[0, i] * s0 + D[1, i] * s1 + D[2, i] * s2

    for node in range(n_nodes):
        base = DOFS_PER_NODE * node
        x, y, phi = base + NodeDof.X, base + NodeDof.Y, base + NodeDof.PHI
        out = node_out[node]
        node_contact(q[x], q[y], v[x], v[y], prm, seg_type, seg_par, quintic, node_jac[node], out)
        if out[NodeOut.FN] != 0.0:
            residual[x] -= out[NodeOut.FX]
            residual[y] -= out[NodeOut.FY]
            residual[phi] -= out[NodeOut.MZ]

    tip = DOFS_PER_NODE * (n_nodes - 1)
    tip_x, tip_y, tip_phi = tip + NodeDof.X, tip + NodeDof.Y, tip + NodeDof.PHI
    tip_type = int(prm[Param.TIP_TYPE])
    if tip_type == TipType.FORCE:
        residual[tip_x] -= prm[Param.TIP_FX]
        residual[tip_y] -= prm[Param.TIP_FY]
        residual[tip_phi] -= prm[Param.TIP_MZ]
    elif tip_type == TipType.SPRING:
        residual[tip_x] += prm[Param.TIP_K] * (q[tip_x] - prm[Param.TIP_X])
        residual[tip_y] += prm[Param.TIP_K] * (q[tip_y] - prm[Param.TIP_Y])
    residual[DRIVE_DOF] -= prm[Param.DRIVE_FORCE]


@kernel
def add_jacobian(q, v, prm, l0, coef_k, coef_c, band, views, node_out, node_trig, node_jac):
    """band += coef_k * d(residual)/dq + coef_c * d(residual)/dv at the (q, v) of the last
    assemble_residual (whose node_out, node_trig, node_jac and element cache it reads)."""
    _, _, H0, bend_p, bend_q, G, SD, Hv, _, cache = views
    n_nodes = q.shape[0] // DOFS_PER_NODE
    ea, ei, damping = prm[Param.EA], prm[Param.EI], prm[Param.DAMPING_S]
    for el in range(n_nodes - 1):
        base = DOFS_PER_NODE * el
        l0e = l0[el]
        row, ws_D = cache[el, 0], cache[el, 1:]
        lx, ly, sp, cp, sq, cq = _element_geometry(q, node_trig, el)
        element_hessian(lx, ly, sp, cp, sq, cq, l0e, row, ws_D, H0, bend_p, bend_q)
        s11 = ea / l0e
        sb = ei / (l0e * l0e * l0e)
        s0, s1, s2 = row[_CACHE_S], row[_CACHE_S + 1], row[_CACHE_S + 2]
        for i in range(ELEMENT_DOFS):
            SD[0, i] = s11 * ws_D[0, i]
            SD[1, i] = sb * (4.0 * ws_D[1, i] - 2.0 * ws_D[2, i])
            SD[2, i] = sb * (-2.0 * ws_D[1, i] + 4.0 * ws_D[2, i])
        # The bending Hessians share no non-zero entry: their stress-weighted sum is one term per entry.
        G[:, :] = 0.0
        for k in range(ELEMENT_DOFS):
            G[PHI_P, k] = G[k, PHI_P] = s1 * bend_p[k]
            G[PHI_Q, k] = G[k, PHI_Q] = s2 * bend_q[k]
        if damping != 0.0:
            vp, vq = v[base + PHI_P], v[base + PHI_Q]
            for j in range(ELEMENT_DOFS):
                h0 = 0.0
                for k in range(ELEMENT_DOFS):
                    h0 += H0[j, k] * v[base + k]
                Hv[0, j], Hv[1, j], Hv[2, j] = h0, bend_p[j] * vp, bend_q[j] * vq
            h1 = h2 = 0.0
            for k in range(ELEMENT_DOFS):
                h1 += bend_p[k] * v[base + k]
                h2 += bend_q[k] * v[base + k]
            Hv[1, PHI_P], Hv[2, PHI_Q] = h1, h2
        # Stiffness: material D^T S D, geometric sum s_i H_i, and the damping term's dependence on
        # q through de/dt = D(q) v: D^T S damping [H_k v]_k. Damping: damping D^T S D.
        for i in range(ELEMENT_DOFS):
            row = band[base + i]
            for j in range(ELEMENT_DOFS):
                dsd = SD[0, i] * ws_D[0, j] + SD[1, i] * ws_D[1, j] + SD[2, i] * ws_D[2, j]
                ke = dsd + s0 * H0[i, j] + G[i, j]
                if damping != 0.0:
                    ke += damping * (SD[0, i] * Hv[0, j] + SD[1, i] * Hv[1, j] + SD[2, i] * Hv[2, j])
                row[j - i + KL] += coef_k * ke + coef_c * (damping * dsd)

    for node in range(n_nodes):
        if node_out[node, NodeOut.FN] != 0.0:
            base = DOFS_PER_NODE * node
            x, y = base + NodeDof.X, base + NodeDof.Y
            jac = node_jac[node]
            for r in range(DOFS_PER_NODE):  # the rows of jac are the node's dofs
                _band_add(band, base + r, x, -(coef_k * jac[r, ContactWrt.PX] + coef_c * jac[r, ContactWrt.VX]))
                _band_add(band, base + r, y, -(coef_k * jac[r, ContactWrt.PY] + coef_c * jac[r, ContactWrt.VY]))

    if int(prm[Param.TIP_TYPE]) == TipType.SPRING:
        tip = DOFS_PER_NODE * (n_nodes - 1)
        tip_x, tip_y = tip + NodeDof.X, tip + NodeDof.Y
        _band_add(band, tip_x, tip_x, coef_k * prm[Param.TIP_K])
        _band_add(band, tip_y, tip_y, coef_k * prm[Param.TIP_K])


@kernel
def element_deformations(q, l0, scratch, node_trig, out):
    """out[el] = (e1, e2, e3) (m) of every element at coordinates q."""
    e, D = scratch_views(scratch)[:2]
    _node_trig(q, node_trig)
    for el in range(l0.shape[0]):
        _element_first_order(q, node_trig, el, l0[el], e, D)
        for i in range(N_DEFORMATIONS):
            out[el, i] = e[i]


@inline_kernel
def _merit(residual, step):
    """The sum of the residual's squares over their tolerances (forces and moments; the held dofs'
    entries are 0)."""
    merit = 0.0
    for i in range(residual.shape[0]):
        tol = step[StepSetting.MOMENT_TOL] if i % DOFS_PER_NODE == NodeDof.PHI else step[StepSetting.FORCE_TOL]
        merit += (residual[i] / tol) ** 2
    return merit


#: The least share of a Newton update that backtracking keeps (halving from 1: at most six
#: evaluations back along one update), below which the iterate stays where it got to.
MIN_UPDATE_SHARE = 1.0 / 64.0
#: A backtracking solve's Newton iterations, in multiples of the solver's max_iterations.
BACKTRACK_ITERATIONS = 2


@kernel
def newton_solve(dofs, fixed, prm, l0, seg_type, seg_par, step, dynamic, max_iterations,
                 band, scratch, node_out, node_trig, node_jac):
    """Solve one step from the state (rows Q, V, A, ABAR at t_n) into the trial state (at t_n + h)
    of the per-dof table dofs.

    dynamic: generalised-alpha in the Arnold-Bruls form, equilibrium M a + f(q, v) = 0 at t_{n+1},
    starting from the predictor q + h v + h^2 a / 2 with the guide's prescribed values (GUIDED_DOFS
    at 0, and x = step[StepSetting.DRIVE_X] if the drive holds x); otherwise static equilibrium
    f(q, 0) = 0 from q. fixed: the dofs held by the guide.
    Returns the number of Newton iterations, or -1 if it did not converge.
    On success the trial rows hold the new state, the reaction row the residual at the fixed dofs
    (the force the supports apply), and node_out the contact forces at the new coordinates.
    A bending section steered since the last solve is repacked first (repack_if_bent).
    Where step[StepSetting.BACKTRACK] is set (the last resort of a step, model.advance_backtracking),
    an update that leaves the residual no smaller, by the sum of its squares over the tolerances,
    is halved back along itself, down to MIN_UPDATE_SHARE of it, each a residual without a new
    Jacobian and not counted as an iteration, and the solve may take BACKTRACK_ITERATIONS times
    max_iterations: where contact regions or stick and slip change within a step, the full updates
    can cycle between them without end.
    """
    repack_if_bent(seg_type, seg_par, prm)
    state, trial = dofs[_STATE:_TRIAL], dofs[_TRIAL:_MASS]
    q, v, a, abar = state[StateRow.Q], state[StateRow.V], state[StateRow.A], state[StateRow.ABAR]
    q_new, v_new, a_new, abar_new = trial[StateRow.Q], trial[StateRow.V], trial[StateRow.A], trial[StateRow.ABAR]
    mass, reaction, residual, delta = dofs[_MASS], dofs[_REACTION], dofs[_RESIDUAL], dofs[_DELTA]
    views = scratch_views(scratch)
    n = q.shape[0]
    h = step[StepSetting.H]
    alpha_m, alpha_f = step[StepSetting.ALPHA_M], step[StepSetting.ALPHA_F]
    beta, gamma = step[StepSetting.BETA], step[StepSetting.GAMMA]
    if dynamic:
        c_acc = 1.0 / (beta * h * h)
        c_mass = (1.0 - alpha_m) / ((1.0 - alpha_f) * beta * h * h)
        c_damp = gamma / (beta * h)
        for i in range(n):
            q_new[i] = q[i] + h * v[i] + 0.5 * h * h * a[i]
        for dof in GUIDED_DOFS:
            q_new[dof] = 0.0
        if fixed[DRIVE_DOF]:
            q_new[DRIVE_DOF] = step[StepSetting.DRIVE_X]
    else:
        c_acc = c_mass = c_damp = 0.0
        for i in range(n):
            q_new[i] = q[i]
    # Largest translation per Newton update: half the contact transition, so that an iterate
    # cannot jump deep into the wall and back; increments below these are round-off.
    max_move = 0.5 * (prm[Param.WALL_B] - prm[Param.WALL_A])
    tiny_move, tiny_turn = 1e-14, 1e-13
    settled = False
    backtrack = step[StepSetting.BACKTRACK] != 0.0
    most_iterations = BACKTRACK_ITERATIONS * max_iterations if backtrack else max_iterations
    merit_before = math.inf  # the scaled residual's square where the last update started
    taken = share = 0.0  # the multiple of delta that update moved, and the share of it kept since
    iteration = 0
    while True:
        if dynamic:
            for i in range(n):
                abar_new[i] = (q_new[i] - q[i] - h * v[i] - h * h * (0.5 - beta) * abar[i]) * c_acc
                v_new[i] = v[i] + h * ((1.0 - gamma) * abar[i] + gamma * abar_new[i])
                a_new[i] = ((1.0 - alpha_m) * abar_new[i] + alpha_m * abar[i] - alpha_f * a[i]) / (1.0 - alpha_f)
        else:
            v_new[:] = 0.0
            a_new[:] = 0.0
            abar_new[:] = 0.0
        assemble_residual(q_new, v_new, prm, l0, seg_type, seg_par, residual, views, node_out, node_trig, node_jac)
        converged = True
        for i in range(n):
            residual[i] += mass[i] * a_new[i]
            if fixed[i]:
                reaction[i] = residual[i]
                residual[i] = 0.0
            else:
                tol = step[StepSetting.MOMENT_TOL] if i % DOFS_PER_NODE == NodeDof.PHI else step[StepSetting.FORCE_TOL]
                if not abs(residual[i]) <= tol:
                    converged = False
        if converged or settled:
            return iteration
        if backtrack:
            merit = _merit(residual, step)
            if not merit < merit_before and share * taken > MIN_UPDATE_SHARE:
                # The update left the residual no smaller (it crossed into or out of contact, or
                # stick and slip): back along it to half the share and evaluate there, with no new
                # Jacobian.
                share *= 0.5
                for i in range(n):
                    if not fixed[i]:
                        q_new[i] -= share * taken * delta[i]
                continue
            merit_before = merit
        if iteration == most_iterations:
            return -1
        # The Jacobian only when there is an update to solve for: not at the converged evaluation.
        band[:, :] = 0.0
        add_jacobian(q_new, v_new, prm, l0, 1.0, c_damp, band, views, node_out, node_trig, node_jac)
        for i in range(n):
            if fixed[i]:
                band[i, :] = 0.0
                band[i, KL] = 1.0
            else:
                band[i, KL] += c_mass * mass[i]
        for i in range(n):
            residual[i] = -residual[i]
        if not band_solve(band, residual, delta):
            return -1
        largest_move = largest_turn = 0.0
        for i in range(n):
            if not fixed[i]:
                if i % DOFS_PER_NODE == NodeDof.PHI:
                    largest_turn = max(largest_turn, abs(delta[i]))
                else:
                    largest_move = max(largest_move, abs(delta[i]))
        taken = min(1.0, max_move / largest_move) if largest_move > 0.0 else 1.0
        share = 1.0
        for i in range(n):
            if not fixed[i]:
                q_new[i] += taken * delta[i]
        iteration += 1
        # The solution is as good as round-off allows: accept it after one more evaluation.
        settled = largest_move <= tiny_move * (1.0 + abs(q_new[DRIVE_DOF])) and largest_turn <= tiny_turn


@kernel
def dynamic_step(dofs, fixed, prm, l0, seg_type, seg_par, step, band, scratch, node_out, node_trig, node_jac,
                 h, drive_x, max_iterations):
    """One generalised-alpha step of h (s) to the drive position drive_x (m; used where the drive
    holds x): newton_solve, then on success the trial state becomes the state. Returns the Newton
    iterations, or -1 (the state unchanged)."""
    step[StepSetting.H] = h
    step[StepSetting.DRIVE_X] = drive_x
    iterations = newton_solve(dofs, fixed, prm, l0, seg_type, seg_par, step, True, max_iterations,
                              band, scratch, node_out, node_trig, node_jac)
    if iterations >= 0:
        for r in range(N_STATE_ROWS):
            for i in range(dofs.shape[1]):
                dofs[_STATE + r, i] = dofs[_TRIAL + r, i]
    return iterations


@kernel
def drive_step(dofs, fixed_by_code, prm, l0, seg_type, seg_par, step, band, scratch, node_out, node_trig, node_jac,
               drive_code, drive_value, h, max_iterations):
    """A whole step of h (s) under a drive setpoint: a DriveCode and its value (m, m/s or N). A
    position (insertion) is reached at the end of the step, a velocity is held over it, a force
    applied with x free; fixed_by_code[drive_code] are the dofs the guide holds. Sets the drive
    force of prm, then dynamic_step: returns its Newton iterations or -1 (the state unchanged)."""
    origin = step[StepSetting.DRIVE_ORIGIN]
    start = dofs[_STATE + StateRow.Q, DRIVE_DOF] - origin
    if drive_code == DriveCode.POSITION:
        target = drive_value
    elif drive_code == DriveCode.VELOCITY:
        target = start + drive_value * h
    else:
        target = start
    prm[Param.DRIVE_FORCE] = drive_value if drive_code == DriveCode.FORCE else 0.0
    return dynamic_step(dofs, fixed_by_code[drive_code], prm, l0, seg_type, seg_par, step, band, scratch, node_out,
                        node_trig, node_jac, h, origin + target, max_iterations)
