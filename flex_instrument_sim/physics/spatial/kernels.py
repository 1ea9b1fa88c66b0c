"""The spatial model's hot path: residual and exact Jacobian, Newton loop, one compiled call a step.

Unknowns: each node's step increment Delta (6: translation, m; rotation vector, rad, tube frame)
from the state at t_n, the new orientation being exp(Delta_rot) R_n (quaternions). Generalised-alpha
on this Lie group (Arnold & Bruls 2007): with spatial angular velocities,

    Delta = h v_n + h^2 (1/2 - beta) abar_n + h^2 beta abar_{n+1}
    v_{n+1} = v_n + h ((1 - gamma) abar_n + gamma abar_{n+1})
    (1 - alpha_m) abar_{n+1} + alpha_m abar_n = (1 - alpha_f) a_{n+1} + alpha_f a_n

and equilibrium at t_{n+1}: inertia + f_int(x, R, v) - f_ext(x, v) = 0. Lumped inertia: the node's
mass on its translations; on its rotations J = m_r (I + kappa e_x e_x^T) (m_r the transverse rotary
inertia, kappa = polar / transverse - 1 = 1 for a round wire), torque J a + omega x J omega.
The element tangent (element.py) is with respect to incremental rotations delta (R <- exp(delta) R);
a change of Delta turns the frame by delta = J_l(Delta) dDelta (rotation.left_jacobian), so the
Jacobian's rotation columns are the tangent's times J_l. Dofs node by node (SpatialDof): an element
couples 12 consecutive unknowns, the Jacobian is banded with 11 sub- and super-diagonals.

The proximal node (node 0) is in the guide: y, z and the rotations about y and z held at 0, x and the
rotation about x prescribed by the drive unless it applies a force or a torque about that axis.
"""

from __future__ import annotations

import math
from enum import auto

from ..band import band_width, make_band_lu
from ..jit import inline_kernel, kernel
from ..kernels import BACKTRACK_ITERATIONS, MIN_UPDATE_SHARE
from ..layout import Indices, pack_blocks
from ..centre_line import CLOSEST_3D, closest_point_3d_kernel
from ..tube import QUINTIC_COEFFS
from .contact import (
    N_CONTACT_ROWS, N_CONTACT_WORK, N_CONTACT_WRT, N_WALL_PARAMS, ContactOut, ContactWrt, node_contact,
)
from .element import (
    DOFS_PER_NODE, ELEMENT_DOFS, N_DEFORMATIONS, N_SECTION_STIFFNESS, P_ROT, Q_ROT, SpatialDof,
    add_half_moment_cross, add_stress_hessian, element_deformation, element_stresses, hessian_times_rates, section_times,
)
from .bending import N_BEND_PARAMS, wall_velocity
from .rotation import left_jacobian, quaternion_to_matrix, rotate_quaternion


class Param(Indices):
    """Entries of the parameter vector (SI units). The section stiffness (element.SectionStiffness)
    comes first and the wall's entries (contact.WallParam) in its order, so that each is a slice."""

    EA = auto()  #: axial stiffness (N)
    EI_Y = auto()  #: bending stiffnesses (N m^2)
    EI_Z = auto()
    GJ = auto()  #: torsional stiffness (N m^2)
    WALL_A = auto()  #: inner contact offset a (m)
    WALL_B = auto()  #: outer contact offset b (m)
    WALL_K = auto()  #: wall stiffness (N/m)
    WALL_C = auto()  #: wall damping (N s/m)
    FRICTION_MODEL = auto()  #: a FrictionModel code
    MU_C = auto()
    MU_S = auto()
    V_S = auto()  #: Stribeck speed (m/s)
    C_V = auto()  #: friction regularisation (s/m)
    WIRE_RADIUS = auto()  #: r_o, the contact point's distance from the axis (m)
    FRICTION_ALONG = auto()  #: 1: the coefficients vary along the tube (contact.AlongColumn columns in seg_par)
    FRICTION_BLEND_M = auto()  #: their blend across a segment boundary (m)
    DAMPING_S = auto()  #: material damping time (s)
    POLAR_EXTRA = auto()  #: kappa = polar / transverse rotary inertia - 1
    TIP_FX = auto()  #: dead tip force (N) and moment (N m), tube frame
    TIP_FY = auto()
    TIP_FZ = auto()
    TIP_MX = auto()
    TIP_MY = auto()
    TIP_MZ = auto()
    TIP_K = auto()  #: tip spring stiffness (N/m; 0: none) and its anchor (m)
    TIP_X = auto()
    TIP_Y = auto()
    TIP_Z = auto()
    DRIVE_FORCE = auto()  #: axial force on the proximal node when force-driven (N)
    DRIVE_TORQUE = auto()  #: torque about X on the proximal node when torque-driven (N m)
    BEND = auto()  #: the first of the bending section's N_BEND_PARAMS entries (bending.BendParam)


N_PARAMS = len(Param) - 1 + N_BEND_PARAMS
_BEND_FIRST = int(Param.BEND)
_BEND_LAST = _BEND_FIRST + N_BEND_PARAMS
_STIFFNESS = slice(int(Param.EA), int(Param.EA) + N_SECTION_STIFFNESS)
_WALL_FIRST = int(Param.WALL_A)
_WALL_LAST = _WALL_FIRST + N_WALL_PARAMS


class StepSetting(Indices):
    """Entries of the step-settings vector: time step (s), generalised-alpha coefficients, residual
    tolerances (N, N m), the drive's insertion target (x of node 0, m) and rotation target (rad)
    at the end of the step, the drive's accumulated rotation at t_n (rad), the x of zero insertion,
    the time step (s) of the dynamic Jacobian whose factors the band keeps (0: none) and whether
    Newton backtracks (1: the last resort of a step that fails even in its smallest substeps)."""

    H = auto()
    ALPHA_M = auto()
    ALPHA_F = auto()
    BETA = auto()
    GAMMA = auto()
    FORCE_TOL = auto()
    MOMENT_TOL = auto()
    DRIVE_X = auto()
    DRIVE_ANGLE = auto()
    ANGLE = auto()
    DRIVE_ORIGIN = auto()
    FACTOR_H = auto()
    BACKTRACK = auto()  #: 1: newton_solve backs along an update that leaves the residual no smaller


N_STEP = len(StepSetting)


class DriveCode(Indices):
    """An axis' drive mode as the kernels take it: reach a position, hold a velocity, apply a load."""

    POSITION = auto()
    VELOCITY = auto()
    LOAD = auto()


class Row(Indices):
    """Rows of the per-dof table: the state at t_n (V, A, ABAR), the trial state, the step
    increment Delta, the lumped mass, the support reactions, the residual, the Newton update,
    whether the dof is held (1.0) or free (0.0), and the row swaps of the factorized Jacobian in
    the band (band_factor's pivots)."""

    V = auto()
    A = auto()
    ABAR = auto()
    TRIAL_V = auto()
    TRIAL_A = auto()
    TRIAL_ABAR = auto()
    INCREMENT = auto()
    MASS = auto()
    REACTION = auto()
    RESIDUAL = auto()
    DELTA = auto()
    FIXED = auto()
    PIVOT = auto()


N_ROWS = len(Row)
#: Node 0's dofs: the guide holds y, z and the rotations about y and z; the drive sets x and the
#: rotation about x (the tube's entry tangent) unless it applies a force or a torque.
DRIVE_DOF = int(SpatialDof.X)
ROTATION_DOF = int(SpatialDof.RX)
GUIDED_DOFS = (int(SpatialDof.Y), int(SpatialDof.Z), int(SpatialDof.RY), int(SpatialDof.RZ))

KL = KU = ELEMENT_DOFS - 1
BAND_WIDTH = band_width(KL, KU)
band_factor, band_lu_solve = make_band_lu(KL, KU)

#: The blocks of one flat scratch array (shapes): one element's e, damped strain, s, D, H (empty:
#: the hot path contracts the Hessians without forming them, element.add_stress_hessian; the block
#: is the typed array element_deformation takes for H, untouched with hessian=False), S D, W (the
#: Jacobian's D^T W), K and G = d(D v)/dq; the contact scratch; the closest centre-line point and
#: Bezier quintic; J_l of the element's nodes; a 3 x 3 scratch of the twist's Hessian.
SCRATCH = pack_blocks((
    ("e", (N_DEFORMATIONS,)), ("strain", (N_DEFORMATIONS,)), ("s", (N_DEFORMATIONS,)),
    ("D", (N_DEFORMATIONS, ELEMENT_DOFS)), ("H", (0, ELEMENT_DOFS, ELEMENT_DOFS)),
    ("SD", (N_DEFORMATIONS, ELEMENT_DOFS)), ("W", (N_DEFORMATIONS, ELEMENT_DOFS)), ("K", (ELEMENT_DOFS, ELEMENT_DOFS)),
    ("G", (N_DEFORMATIONS, ELEMENT_DOFS)), ("contact", (N_CONTACT_WORK, N_CONTACT_WRT)), ("foot", (CLOSEST_3D,)),
    ("quintic", (QUINTIC_COEFFS,)), ("J", (2, 3, 3)), ("M", (3, 3)), ("wall_v", (2, 3)), ("wall_dv", (3, 3)),
))
_OFF = SCRATCH.offsets
_E, _STRAIN, _S, _D, _H, _SD, _W, _K, _G, _CW, _FOOT, _QUINTIC, _J, _M, _WV, _WDV = (
    _OFF[name] for name in ("e", "strain", "s", "D", "H", "SD", "W", "K", "G", "contact", "foot", "quintic", "J", "M",
                            "wall_v", "wall_dv"))
SCRATCH_SIZE = SCRATCH.size
_D_SHAPE = (N_DEFORMATIONS, ELEMENT_DOFS)
_H_SHAPE = (0, ELEMENT_DOFS, ELEMENT_DOFS)
_K_SHAPE = (ELEMENT_DOFS, ELEMENT_DOFS)
_CW_SHAPE = (N_CONTACT_WORK, N_CONTACT_WRT)


@kernel
def scratch_views(scratch):
    """The scratch blocks as arrays of their shapes: e, strain, s, D, H, SD, W, K, G, contact,
    foot, quintic, J, M, wall_v (the wall's velocity, the node's relative to it), wall_dv."""
    return (
        scratch[_E:_STRAIN], scratch[_STRAIN:_S], scratch[_S:_D], scratch[_D:_H].reshape(_D_SHAPE),
        scratch[_H:_SD].reshape(_H_SHAPE), scratch[_SD:_W].reshape(_D_SHAPE), scratch[_W:_K].reshape(_D_SHAPE),
        scratch[_K:_G].reshape(_K_SHAPE), scratch[_G:_CW].reshape(_D_SHAPE), scratch[_CW:_FOOT].reshape(_CW_SHAPE),
        scratch[_FOOT:_QUINTIC], scratch[_QUINTIC:_J], scratch[_J:_M].reshape((2, 3, 3)),
        scratch[_M:_WV].reshape((3, 3)), scratch[_WV:_WDV].reshape((2, 3)), scratch[_WDV:SCRATCH_SIZE].reshape((3, 3)),
    )


@inline_kernel
def _band_add(band, i, j, value):
    band[i, j - i + KL] += value


@kernel
def place_nodes(pos, quat, increment, frames):
    """Trial nodes from the state and the step increment: pos[1] = pos[0] + Delta_pos,
    quat[1] = exp(Delta_rot) quat[0], frames (n, 3, 3) their rotation matrices."""
    for node in range(pos.shape[1]):
        base = DOFS_PER_NODE * node
        for k in range(3):
            pos[1, node, k] = pos[0, node, k] + increment[base + k]
            quat[1, node, k] = quat[0, node, k]
        quat[1, node, 3] = quat[0, node, 3]
        rotate_quaternion(increment[base + P_ROT : base + P_ROT + 3], quat[1, node])
        quaternion_to_matrix(quat[1, node], frames[node])


@inline_kernel
def _element_strain(v, base, damping, e, D, strain):
    """strain = e + damping * de/dt of the element whose dofs start at v[base] (de/dt = D v)."""
    for r in range(N_DEFORMATIONS):
        rate = 0.0
        for j in range(ELEMENT_DOFS):
            rate += D[r, j] * v[base + j]
        strain[r] = e[r] + damping * rate


@kernel
def assemble_residual(dofs, pos, frames, prm, l0, seg_type, seg_par, views, node_out, node_jac):
    """Row RESIDUAL = f_int - f_ext (N, N m; no inertia) at the trial nodes (pos[1], frames) and
    velocities (row TRIAL_V); node_out (ContactOut) and node_jac the contact at each node."""
    e, strain, s, D, H, _, _, _, _, cwork, foot, quintic, _, _, wall_v, wall_dv = views
    residual, v = dofs[Row.RESIDUAL], dofs[Row.TRIAL_V]
    n_nodes = pos.shape[1]
    residual[:] = 0.0
    stiffness = prm[_STIFFNESS]
    damping = prm[Param.DAMPING_S]
    x = pos[1]
    for el in range(n_nodes - 1):
        base = DOFS_PER_NODE * el
        element_deformation(x[el], frames[el], x[el + 1], frames[el + 1], l0[el], e, D, H, False)
        _element_strain(v, base, damping, e, D, strain)
        element_stresses(strain, l0[el], stiffness, s)
        for i in range(ELEMENT_DOFS):
            acc = 0.0
            for r in range(N_DEFORMATIONS):
                acc += D[r, i] * s[r]
            residual[base + i] += acc

    wall, bend = prm[_WALL_FIRST:_WALL_LAST], prm[_BEND_FIRST:_BEND_LAST]
    relative = wall_v[1]
    for node in range(n_nodes):
        base = DOFS_PER_NODE * node
        out = node_out[node]
        inside = seg_type.shape[0] > 0 and closest_point_3d_kernel(x[node, 0], x[node, 1], x[node, 2], seg_type,
                                                                   seg_par, quintic, foot)
        if not inside:
            out[:] = 0.0
            continue
        # Relative to the wall, which moves where a bending section is being steered.
        moving = wall_velocity(x[node], foot, bend, wall_v[0], wall_dv)
        for k in range(3):
            relative[k] = v[base + k] - wall_v[0, k] if moving else v[base + k]
        jac = node_jac[node]
        node_contact(x[node], relative, v[base + P_ROT : base + P_ROT + 3], foot, wall, seg_par, jac, cwork, out)
        if out[ContactOut.FN] != 0.0:
            for r in range(N_CONTACT_ROWS):
                residual[base + r] -= out[ContactOut.FX + r]
            if moving:  # d/dp through the relative velocity: - d/dv . d v_wall / dp
                for r in range(N_CONTACT_ROWS):
                    jv0, jv1, jv2 = jac[r, ContactWrt.V], jac[r, ContactWrt.V + 1], jac[r, ContactWrt.V + 2]
                    for k in range(3):
                        jac[r, ContactWrt.P + k] -= jv0 * wall_dv[0, k] + jv1 * wall_dv[1, k] + jv2 * wall_dv[2, k]

    tip = DOFS_PER_NODE * (n_nodes - 1)
    k_tip = prm[Param.TIP_K]
    for k in range(3):
        residual[tip + k] -= prm[Param.TIP_FX + k] - k_tip * (x[n_nodes - 1, k] - prm[Param.TIP_X + k])
        residual[tip + P_ROT + k] -= prm[Param.TIP_MX + k]
    residual[DRIVE_DOF] -= prm[Param.DRIVE_FORCE]
    residual[ROTATION_DOF] -= prm[Param.DRIVE_TORQUE]


@inline_kernel
def _rotation_columns(dofs, node, J):
    """J = J_l(Delta_rot) of the node."""
    base = DOFS_PER_NODE * node + P_ROT
    left_jacobian(dofs[Row.INCREMENT, base : base + 3], J)


@kernel
def add_jacobian(dofs, pos, frames, prm, l0, coef_c, band, views, node_out, node_jac):
    """band += d(residual)/d(Delta) with the velocities' share scaled by coef_c = d v / d Delta
    (0 in a static solve), at the state of the last assemble_residual."""
    e, strain, s, D, H, SD, W, K, G, _, _, _, J, M, _, _ = views
    v = dofs[Row.TRIAL_V]
    n_nodes = pos.shape[1]
    stiffness = prm[_STIFFNESS]
    damping = prm[Param.DAMPING_S]
    x = pos[1]
    for el in range(n_nodes - 1):
        base = DOFS_PER_NODE * el
        l0e = l0[el]
        xp, Rp, xq, Rq = x[el], frames[el], x[el + 1], frames[el + 1]
        element_deformation(xp, Rp, xq, Rq, l0e, e, D, H, False)
        _element_strain(v, base, damping, e, D, strain)
        element_stresses(strain, l0e, stiffness, s)
        # K + D^T W = D^T S D + sum_i s_i H_i - 1/2 [f_theta]x (element.stress_force_tangent's
        # tangent at the damped stresses s) + c D^T S G for the damping force D^T S c D v through
        # D(q): G = d(D v)/d delta = H v + the composition term 1/2 (D_rot x omega) on each node's
        # rotations. The Hessians are contracted without being formed (element.add_stress_hessian).
        section_times(D, l0e, stiffness, SD)
        if damping != 0.0:
            hessian_times_rates(xp, Rp, xq, Rq, l0e, e, D, v, base, G, M)
            for r in range(N_DEFORMATIONS):
                for rot in (P_ROT, Q_ROT):
                    d0, d1, d2 = D[r, rot], D[r, rot + 1], D[r, rot + 2]
                    w0, w1, w2 = v[base + rot], v[base + rot + 1], v[base + rot + 2]
                    G[r, rot] += 0.5 * (d1 * w2 - d2 * w1)
                    G[r, rot + 1] += 0.5 * (d2 * w0 - d0 * w2)
                    G[r, rot + 2] += 0.5 * (d0 * w1 - d1 * w0)
            section_times(G, l0e, stiffness, W)
            for r in range(N_DEFORMATIONS):
                for j in range(ELEMENT_DOFS):
                    W[r, j] = SD[r, j] + damping * W[r, j]
        else:
            for r in range(N_DEFORMATIONS):
                for j in range(ELEMENT_DOFS):
                    W[r, j] = SD[r, j]
        K[:, :] = 0.0
        add_stress_hessian(xp, Rp, xq, Rq, l0e, e, D, s, K, W, M)
        for rot in (P_ROT, Q_ROT):
            mx = my = mz = 0.0
            for r in range(N_DEFORMATIONS):
                mx += D[r, rot] * s[r]
                my += D[r, rot + 1] * s[r]
                mz += D[r, rot + 2] * s[r]
            add_half_moment_cross(K, rot, mx, my, mz)
        # The rotation columns turn with the increment: [:, rot] J_l(Delta_rot) at each node, for
        # K's and W's (so for D^T W).
        _rotation_columns(dofs, el, J[0])
        _rotation_columns(dofs, el + 1, J[1])
        for end, rot in ((0, P_ROT), (1, Q_ROT)):
            for i in range(ELEMENT_DOFS):
                k0, k1, k2 = K[i, rot], K[i, rot + 1], K[i, rot + 2]
                for c in range(3):
                    K[i, rot + c] = k0 * J[end, 0, c] + k1 * J[end, 1, c] + k2 * J[end, 2, c]
            for r in range(N_DEFORMATIONS):
                w0, w1, w2 = W[r, rot], W[r, rot + 1], W[r, rot + 2]
                for c in range(3):
                    W[r, rot + c] = w0 * J[end, 0, c] + w1 * J[end, 1, c] + w2 * J[end, 2, c]
        if damping != 0.0 and coef_c != 0.0:
            # The damping force's velocity share: c (S D)^T D, times d v / d Delta.
            c = coef_c * damping
            for r in range(N_DEFORMATIONS):
                for j in range(ELEMENT_DOFS):
                    W[r, j] += c * SD[r, j]
        # K += D^T W row by row of D (W's rows are contiguous); D's zeros (the twist's positions,
        # each bending row's other node's rotation) skipped.
        for r in range(N_DEFORMATIONS):
            for i in range(ELEMENT_DOFS):
                d = D[r, i]
                if d != 0.0:
                    for j in range(ELEMENT_DOFS):
                        K[i, j] += d * W[r, j]
        for i in range(ELEMENT_DOFS):
            row = band[base + i]
            for j in range(ELEMENT_DOFS):
                row[j - i + KL] += K[i, j]

    for node in range(n_nodes):
        if node_out[node, ContactOut.FN] != 0.0:
            base = DOFS_PER_NODE * node
            jac = node_jac[node]
            for r in range(N_CONTACT_ROWS):
                for k in range(3):
                    _band_add(band, base + r, base + k, -(jac[r, ContactWrt.P + k] + coef_c * jac[r, ContactWrt.V + k]))
                    _band_add(band, base + r, base + P_ROT + k, -coef_c * jac[r, ContactWrt.W + k])

    k_tip = prm[Param.TIP_K]
    if k_tip != 0.0:
        tip = DOFS_PER_NODE * (n_nodes - 1)
        for k in range(3):
            _band_add(band, tip + k, tip + k, k_tip)


@kernel
def add_inertia(dofs, frames, prm, c_mass, c_damp, band, jacobian, J):
    """The inertia forces at the trial state (accelerations TRIAL_A, velocities TRIAL_V, frames):
    added to row RESIDUAL, or if jacobian their derivatives d/d(Delta) added to band instead
    (c_mass = d a / d Delta, c_damp = d v / d Delta). J: a (3, 3) scratch."""
    residual, mass = dofs[Row.RESIDUAL], dofs[Row.MASS]
    a, w_all = dofs[Row.TRIAL_A], dofs[Row.TRIAL_V]
    kappa = prm[Param.POLAR_EXTRA]
    for node in range(frames.shape[0]):
        base = DOFS_PER_NODE * node
        rb = base + P_ROT
        m_r = mass[rb]
        e = (frames[node, 0, 0], frames[node, 1, 0], frames[node, 2, 0])
        al = (a[rb], a[rb + 1], a[rb + 2])
        w = (w_all[rb], w_all[rb + 1], w_all[rb + 2])
        ea = e[0] * al[0] + e[1] * al[1] + e[2] * al[2]
        ew = e[0] * w[0] + e[1] * w[1] + e[2] * w[2]
        wxe = (w[1] * e[2] - w[2] * e[1], w[2] * e[0] - w[0] * e[2], w[0] * e[1] - w[1] * e[0])
        if not jacobian:
            for k in range(3):
                residual[base + k] += mass[base + k] * a[base + k]
                residual[rb + k] += m_r * (al[k] + kappa * (e[k] * ea + wxe[k] * ew))
            continue
        for k in range(3):
            _band_add(band, base + k, base + k, c_mass * mass[base + k])
        _rotation_columns(dofs, node, J)
        ex = ((0.0, -e[2], e[1]), (e[2], 0.0, -e[0]), (-e[1], e[0], 0.0))
        wx = ((0.0, -w[2], w[1]), (w[2], 0.0, -w[0]), (-w[1], w[0], 0.0))
        for i in range(3):
            # d tau_i / d e_m, then times d e / d Delta = -[e]x J_l
            dte = (kappa * ((ea if i == 0 else 0.0) + e[i] * al[0] + ew * wx[i][0] + wxe[i] * w[0]),
                   kappa * ((ea if i == 1 else 0.0) + e[i] * al[1] + ew * wx[i][1] + wxe[i] * w[1]),
                   kappa * ((ea if i == 2 else 0.0) + e[i] * al[2] + ew * wx[i][2] + wxe[i] * w[2]))
            for j in range(3):
                de_j = 0.0
                for m in range(3):
                    de_j -= dte[m] * (ex[m][0] * J[0, j] + ex[m][1] * J[1, j] + ex[m][2] * J[2, j])
                acc_part = (1.0 if i == j else 0.0) + kappa * e[i] * e[j]
                vel_part = kappa * (-ex[i][j] * ew + wxe[i] * e[j])
                _band_add(band, rb + i, rb + j, m_r * (c_mass * acc_part + c_damp * vel_part + de_j))


@kernel
def trial_rates(dofs, step, dynamic):
    """Rows TRIAL_ABAR, TRIAL_V, TRIAL_A from the state and the increment (generalised-alpha;
    zero if not dynamic)."""
    v, a, abar = dofs[Row.V], dofs[Row.A], dofs[Row.ABAR]
    v_new, a_new, abar_new = dofs[Row.TRIAL_V], dofs[Row.TRIAL_A], dofs[Row.TRIAL_ABAR]
    inc = dofs[Row.INCREMENT]
    if not dynamic:
        v_new[:] = 0.0
        a_new[:] = 0.0
        abar_new[:] = 0.0
        return
    h = step[StepSetting.H]
    alpha_m, alpha_f = step[StepSetting.ALPHA_M], step[StepSetting.ALPHA_F]
    beta, gamma = step[StepSetting.BETA], step[StepSetting.GAMMA]
    c_acc = 1.0 / (beta * h * h)
    for i in range(dofs.shape[1]):
        abar_new[i] = (inc[i] - h * v[i] - h * h * (0.5 - beta) * abar[i]) * c_acc
        v_new[i] = v[i] + h * ((1.0 - gamma) * abar[i] + gamma * abar_new[i])
        a_new[i] = ((1.0 - alpha_m) * abar_new[i] + alpha_m * abar[i] - alpha_f * a[i]) / (1.0 - alpha_f)


@kernel
def step_coefficients(step, dynamic):
    """(d a / d Delta, d v / d Delta) of the generalised-alpha step (0, 0 when static)."""
    if not dynamic:
        return 0.0, 0.0
    h, beta = step[StepSetting.H], step[StepSetting.BETA]
    c_mass = (1.0 - step[StepSetting.ALPHA_M]) / ((1.0 - step[StepSetting.ALPHA_F]) * beta * h * h)
    return c_mass, step[StepSetting.GAMMA] / (beta * h)


@kernel
def evaluate(dofs, pos, quat, frames, prm, l0, seg_type, seg_par, step, dynamic, views, node_out, node_jac):
    """The trial state of the increment (row INCREMENT) and its residual (row RESIDUAL, with inertia)."""
    place_nodes(pos, quat, dofs[Row.INCREMENT], frames)
    trial_rates(dofs, step, dynamic)
    assemble_residual(dofs, pos, frames, prm, l0, seg_type, seg_par, views, node_out, node_jac)
    add_inertia(dofs, frames, prm, 0.0, 0.0, dofs, False, views[12][0])


@kernel
def jacobian(dofs, pos, frames, prm, l0, step, dynamic, band, views, node_out, node_jac):
    """band = d(residual)/d(Delta) at the state of the last evaluate."""
    c_mass, c_damp = step_coefficients(step, dynamic)
    band[:, :] = 0.0
    if dynamic:
        add_inertia(dofs, frames, prm, c_mass, c_damp, band, True, views[12][0])
    add_jacobian(dofs, pos, frames, prm, l0, c_damp, band, views, node_out, node_jac)


@kernel
def evaluate_scratch(dofs, pos, quat, frames, prm, l0, seg_type, seg_par, step, dynamic, scratch, node_out, node_jac):
    """evaluate with the scratch array (for calls from Python)."""
    evaluate(dofs, pos, quat, frames, prm, l0, seg_type, seg_par, step, dynamic, scratch_views(scratch), node_out,
             node_jac)


@kernel
def jacobian_scratch(dofs, pos, frames, prm, l0, step, dynamic, band, scratch, node_out, node_jac):
    """jacobian with the scratch array (for calls from Python)."""
    jacobian(dofs, pos, frames, prm, l0, step, dynamic, band, scratch_views(scratch), node_out, node_jac)


@inline_kernel
def _predict(dofs, pos, step, dynamic):
    """Row INCREMENT: the predictor Delta = h v + h^2 a / 2 (dynamic; else 0), the held dofs at
    their prescribed increments."""
    inc, fixed, v, a = dofs[Row.INCREMENT], dofs[Row.FIXED], dofs[Row.V], dofs[Row.A]
    h = step[StepSetting.H]
    if dynamic:
        for i in range(inc.shape[0]):
            inc[i] = h * v[i] + 0.5 * h * h * a[i]
    else:
        inc[:] = 0.0
    for dof in GUIDED_DOFS:
        inc[dof] = 0.0
    if fixed[DRIVE_DOF] != 0.0:
        inc[DRIVE_DOF] = step[StepSetting.DRIVE_X] - pos[0, 0, 0]
    if fixed[ROTATION_DOF] != 0.0:
        inc[ROTATION_DOF] = step[StepSetting.DRIVE_ANGLE] - step[StepSetting.ANGLE]


@inline_kernel
def _converged(dofs, step):
    """Whether the residual is within the tolerances at the free dofs; the held dofs' residual
    moves to row REACTION (what the supports apply) and is zeroed."""
    residual, fixed, reaction = dofs[Row.RESIDUAL], dofs[Row.FIXED], dofs[Row.REACTION]
    converged = True
    for i in range(residual.shape[0]):
        if fixed[i] != 0.0:
            reaction[i] = residual[i]
            residual[i] = 0.0
        else:
            tol = step[StepSetting.MOMENT_TOL] if i % DOFS_PER_NODE >= P_ROT else step[StepSetting.FORCE_TOL]
            if not abs(residual[i]) <= tol:
                converged = False
    return converged


@inline_kernel
def _merit(dofs, step):
    """The sum of the residual's squares over their tolerances (after _converged: the held dofs'
    entries are 0)."""
    residual = dofs[Row.RESIDUAL]
    merit = 0.0
    for i in range(residual.shape[0]):
        tol = step[StepSetting.MOMENT_TOL] if i % DOFS_PER_NODE >= P_ROT else step[StepSetting.FORCE_TOL]
        merit += (residual[i] / tol) ** 2
    return merit


@inline_kernel
def _update(dofs, band, prm):
    """The Newton update from the factorized band: INCREMENT += scale DELTA, DELTA = -A^-1 RESIDUAL,
    scaled so that no node moves more than half the wall's transition nor turns more than 0.5 rad.
    Returns the largest move (m) and turn (rad) of DELTA at the free dofs, and the scale."""
    residual, delta, fixed, inc = dofs[Row.RESIDUAL], dofs[Row.DELTA], dofs[Row.FIXED], dofs[Row.INCREMENT]
    n = residual.shape[0]
    for i in range(n):
        residual[i] = -residual[i]
    band_lu_solve(band, dofs[Row.PIVOT], residual, delta)
    largest_move = largest_turn = 0.0
    for i in range(n):
        if fixed[i] == 0.0:
            if i % DOFS_PER_NODE >= P_ROT:
                largest_turn = max(largest_turn, abs(delta[i]))
            else:
                largest_move = max(largest_move, abs(delta[i]))
    max_move = 0.5 * (prm[Param.WALL_B] - prm[Param.WALL_A])
    max_turn = 0.5
    scale = min(1.0, max_move / largest_move) if largest_move > 0.0 else 1.0
    if largest_turn * scale > max_turn:
        scale = max_turn / largest_turn
    for i in range(n):
        if fixed[i] == 0.0:
            inc[i] += scale * delta[i]
    return largest_move, largest_turn, scale


@kernel
def newton_solve(dofs, pos, quat, frames, prm, l0, seg_type, seg_par, step, dynamic, max_iterations,
                 band, scratch, node_out, node_jac):
    """Solve one step from the state (rows V, A, ABAR; pos[0], quat[0]) for the increment Delta
    (row INCREMENT) into the trial state (rows TRIAL_*, pos[1], quat[1], frames).

    dynamic: generalised-alpha (module docstring), from the predictor Delta = h v + h^2 a / 2 with
    the held dofs at their prescribed increments; otherwise static equilibrium f(q, 0) = 0 from the
    state. Row FIXED says which dofs are held; the drive's x target is step[DRIVE_X], its rotation
    target step[DRIVE_ANGLE] (from step[ANGLE] at t_n).
    Returns the Newton iterations, or -1 if it did not converge. On success the row REACTION holds
    the residual at the held dofs (what the supports apply), node_out the contact forces.
    The segment table must be packed at the bending section's angle and plane (the model's
    set_bend and set_bend_plane repack it).

    Modified Newton across steps: a dynamic solve of the same h and held dofs as the one whose
    Jacobian the band keeps factorized (FACTOR_H) first takes one update with that Jacobian from
    the predictor. A kept Jacobian ages by the motion of the steps since (in bench's arc about 1e-5
    of its entries a step), and one update of it mostly reaches the tolerances. If it does not, the
    solve starts again from the predictor with a fresh Jacobian at every iteration (max_iterations
    of them), the same iterates as without a kept Jacobian: a hard step (stick-slip, a jump) takes
    the path it always took, which its substeps, and so the motion after it, depend on.
    Where step[StepSetting.BACKTRACK] is set, an update that leaves the residual no smaller is
    halved back along itself, and the solve may take BACKTRACK_ITERATIONS times max_iterations, as
    in the planar newton_solve.
    """
    views = scratch_views(scratch)
    h = step[StepSetting.H]
    tried_kept = 0
    if dynamic and step[StepSetting.FACTOR_H] == h:
        _predict(dofs, pos, step, dynamic)
        evaluate(dofs, pos, quat, frames, prm, l0, seg_type, seg_par, step, dynamic, views, node_out, node_jac)
        if _converged(dofs, step):
            return 0
        _update(dofs, band, prm)
        evaluate(dofs, pos, quat, frames, prm, l0, seg_type, seg_par, step, dynamic, views, node_out, node_jac)
        if _converged(dofs, step):
            return 1
        tried_kept = 1
    fixed, inc, delta = dofs[Row.FIXED], dofs[Row.INCREMENT], dofs[Row.DELTA]
    n = dofs.shape[1]
    _predict(dofs, pos, step, dynamic)
    tiny_move, tiny_turn = 1e-14, 1e-13
    settled = False
    backtrack = step[StepSetting.BACKTRACK] != 0.0
    most_iterations = BACKTRACK_ITERATIONS * max_iterations if backtrack else max_iterations
    merit_before = math.inf  # the scaled residual's square where the last update started
    taken = share = 0.0  # the multiple of DELTA that update moved, and the share of it kept since
    iteration = 0
    while True:
        evaluate(dofs, pos, quat, frames, prm, l0, seg_type, seg_par, step, dynamic, views, node_out, node_jac)
        if _converged(dofs, step) or settled:
            return iteration + tried_kept
        if backtrack:
            merit = _merit(dofs, step)
            if not merit < merit_before and share * taken > MIN_UPDATE_SHARE:
                # The update left the residual no smaller: back along it to half the share (as the
                # planar newton_solve) and evaluate there, with no new Jacobian.
                share *= 0.5
                for i in range(n):
                    if fixed[i] == 0.0:
                        inc[i] -= share * taken * delta[i]
                continue
            merit_before = merit
        if iteration == most_iterations:
            break
        jacobian(dofs, pos, frames, prm, l0, step, dynamic, band, views, node_out, node_jac)
        for i in range(n):
            if fixed[i] != 0.0:
                band[i, :] = 0.0
                band[i, KL] = 1.0
        if not band_factor(band, dofs[Row.PIVOT]):
            break
        step[StepSetting.FACTOR_H] = h if dynamic else 0.0
        largest_move, largest_turn, taken = _update(dofs, band, prm)
        share = 1.0
        iteration += 1
        # The solution is as good as round-off allows: accept it after one more evaluation.
        settled = largest_move <= tiny_move * (1.0 + abs(pos[1, 0, 0])) and largest_turn <= tiny_turn
    step[StepSetting.FACTOR_H] = 0.0
    return -1


@kernel
def accept_trial(dofs, pos, quat, step):
    """The trial state becomes the state (the drive's rotation accumulated)."""
    step[StepSetting.ANGLE] += dofs[Row.INCREMENT, ROTATION_DOF]
    for r in range(3):
        for i in range(dofs.shape[1]):
            dofs[Row.V + r, i] = dofs[Row.TRIAL_V + r, i]
    for node in range(pos.shape[1]):
        for k in range(3):
            pos[0, node, k] = pos[1, node, k]
        for k in range(4):
            quat[0, node, k] = quat[1, node, k]


@kernel
def _hold_axes(dofs, step, insertion_code, rotation_code):
    """Row FIXED for the axes' codes (the guided dofs always held); a change drops the kept
    Jacobian (its held rows are unit rows)."""
    fixed = dofs[Row.FIXED]
    drive = 0.0 if insertion_code == DriveCode.LOAD else 1.0
    rotation = 0.0 if rotation_code == DriveCode.LOAD else 1.0
    if fixed[DRIVE_DOF] != drive or fixed[ROTATION_DOF] != rotation:
        step[StepSetting.FACTOR_H] = 0.0
    fixed[:] = 0.0
    for dof in GUIDED_DOFS:
        fixed[dof] = 1.0
    fixed[DRIVE_DOF] = drive
    fixed[ROTATION_DOF] = rotation


@kernel
def _axis_target(code, value, start, h):
    """The position an axis reaches at the end of a step of h (s): a POSITION setpoint itself,
    a VELOCITY held over the step from start, a LOAD leaves it where it is."""
    if code == DriveCode.POSITION:
        return value
    if code == DriveCode.VELOCITY:
        return start + value * h
    return start


@kernel
def solve_piece(dofs, pos, quat, frames, prm, l0, seg_type, seg_par, step, band, scratch, node_out, node_jac,
                insertion_code, drive_x, rotation_code, drive_angle, dynamic, h, max_iterations):
    """One solve of h (s) to the absolute drive targets drive_x (m, node 0's x) and drive_angle
    (rad), the axes held as the codes say; on success the trial state becomes the state.
    Returns the Newton iterations, or -1 (the state unchanged)."""
    _hold_axes(dofs, step, insertion_code, rotation_code)
    step[StepSetting.H] = h
    step[StepSetting.DRIVE_X] = drive_x
    step[StepSetting.DRIVE_ANGLE] = drive_angle
    iterations = newton_solve(dofs, pos, quat, frames, prm, l0, seg_type, seg_par, step, dynamic, max_iterations,
                              band, scratch, node_out, node_jac)
    if iterations >= 0:
        accept_trial(dofs, pos, quat, step)
    return iterations


@kernel
def drive_step(dofs, pos, quat, frames, prm, l0, seg_type, seg_par, step, band, scratch, node_out, node_jac,
               insertion_code, insertion_value, rotation_code, rotation_value, h, max_iterations):
    """A whole step of h (s) under the two axes' setpoints (DriveCode and value: m, m/s or N for
    insertion; rad, rad/s or N m for rotation). Returns the Newton iterations or -1."""
    origin = step[StepSetting.DRIVE_ORIGIN]
    x_target = origin + _axis_target(insertion_code, insertion_value, pos[0, 0, 0] - origin, h)
    angle_target = _axis_target(rotation_code, rotation_value, step[StepSetting.ANGLE], h)
    prm[Param.DRIVE_FORCE] = insertion_value if insertion_code == DriveCode.LOAD else 0.0
    prm[Param.DRIVE_TORQUE] = rotation_value if rotation_code == DriveCode.LOAD else 0.0
    return solve_piece(dofs, pos, quat, frames, prm, l0, seg_type, seg_par, step, band, scratch, node_out, node_jac,
                       insertion_code, x_target, rotation_code, angle_target, True, h, max_iterations)


@kernel
def element_deformations(pos, quat, frames, l0, scratch, out):
    """out[el] (Deformation) of every element at the state's nodes (pos[0], quat[0]); frames
    (n, 3, 3) are filled with the state's node frames on the way."""
    views = scratch_views(scratch)
    e, D, H = views[0], views[3], views[4]
    for node in range(frames.shape[0]):
        quaternion_to_matrix(quat[0, node], frames[node])
    x = pos[0]
    for el in range(l0.shape[0]):
        element_deformation(x[el], frames[el], x[el + 1], frames[el + 1], l0[el], e, D, H, False)
        for r in range(N_DEFORMATIONS):
            out[el, r] = e[r]
