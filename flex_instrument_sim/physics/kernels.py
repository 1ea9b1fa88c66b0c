"""The hot path: residual and exact Jacobian of the whole instrument, banded solve, Newton loop.

Everything here is compiled with numba and works on flat arrays; the typed classes in `model.py`
pack their data into these arrays once. Degrees of freedom are ordered node by node
(x0, y0, phi0, x1, ...), so one element couples six consecutive unknowns and the Jacobian is banded
with 5 sub- and 5 super-diagonals: the solve costs O(n) in the number of elements.

Parameter vector `prm` (SI units), indices below.
"""

from __future__ import annotations

import numpy as np
from .jit import kernel

from .beam import element_deformation
from .contact import friction_ratio, normal_force
from .tube import closest_point_kernel

# Indices into the parameter vector.
EA, EI, DAMPING_S, WALL_A, WALL_B, WALL_K, WALL_C = 0, 1, 2, 3, 4, 5, 6
FRICTION_MODEL, MU_C, MU_S, V_S, C_V, WIRE_RADIUS = 7, 8, 9, 10, 11, 12
TIP_TYPE, TIP_FX, TIP_FY, TIP_MZ, TIP_K, TIP_X, TIP_Y, DRIVE_FORCE = 13, 14, 15, 16, 17, 18, 19, 20
N_PARAMS = 21
#: Tip-load types.
TIP_NONE, TIP_FORCE, TIP_SPRING = 0, 1, 2

#: Half bandwidth of the Jacobian and the width of its pivoting band storage.
KL = KU = 5
BAND_WIDTH = 2 * KL + KU + 1

# Columns of the per-node output table.
OUT_FX, OUT_FY, OUT_MZ, OUT_FN, OUT_FT, OUT_REGION = 0, 1, 2, 3, 4, 5
N_NODE_OUT = 6


# Rows of the (4, n_dofs) state arrays: coordinates, velocities, accelerations and the
# generalised-alpha pseudo-accelerations.
Q, V, A, ABAR = 0, 1, 2, 3
# Entries of the step-settings vector.
STEP_H, ALPHA_M, ALPHA_F, BETA, GAMMA, FORCE_TOL, MOMENT_TOL, DRIVE_X = 0, 1, 2, 3, 4, 5, 6, 7
N_STEP = 8
# Rows of the (2, n_dofs) vector workspace.
RESIDUAL, DELTA = 0, 1
# Layout of the flat per-element scratch array: e (3), D (3x6), H (3x6x6), Ke, Ce (6x6),
# contact Jacobian (3x4), Bezier quintic (6).
_E, _D, _H, _KE, _CE, _JAC, _QUINTIC, SCRATCH_SIZE = 0, 3, 21, 129, 165, 201, 213, 219


class Workspace:
    """Scratch arrays for one model, allocated once so that the kernels never allocate.
    Few arrays on purpose: each argument of a compiled call costs dispatch time."""

    def __init__(self, n_dofs: int):
        self.band = np.zeros((n_dofs, BAND_WIDTH))
        self.vectors = np.zeros((2, n_dofs))
        self.scratch = np.zeros(SCRATCH_SIZE)
        self.node_out = np.zeros((n_dofs // 3, N_NODE_OUT))
        self.trial = np.zeros((4, n_dofs))

    @property
    def residual(self) -> np.ndarray:
        return self.vectors[RESIDUAL]


@kernel
def _scratch_views(scratch):
    return (
        scratch[_E:_D],
        scratch[_D:_H].reshape((3, 6)),
        scratch[_H:_KE].reshape((3, 6, 6)),
        scratch[_KE:_CE].reshape((6, 6)),
        scratch[_CE:_JAC].reshape((6, 6)),
        scratch[_JAC:_QUINTIC].reshape((3, 4)),
        scratch[_QUINTIC:SCRATCH_SIZE],
    )


@kernel
def _band_add(band, i, j, value):
    band[i, j - i + KL] += value


@kernel
def node_contact(px, py, vx, vy, prm, seg_type, seg_par, quintic, jac, out):
    """Wall force on one node: fills out[:6] (fx, fy, mz, F_n, F_t, region) and
    jac (3x4): d(fx, fy, mz)/d(px, py, vx, vy)."""
    for r in range(6):
        out[r] = 0.0
    jac[:, :] = 0.0
    inside, cx, cy, tx, ty, kappa, _, _ = closest_point_kernel(px, py, seg_type, seg_par, quintic)
    if not inside:
        return
    a, b = prm[WALL_A], prm[WALL_B]
    nx, ny = -ty, tx
    w = (px - cx) * nx + (py - cy) * ny
    offset = abs(w)
    out[OUT_REGION] = 1.0 if offset < a else (2.0 if offset <= b else 3.0)
    if offset < a:
        return
    sg = 1.0 if w >= 0.0 else -1.0
    enx, eny = sg * nx, sg * ny
    vn = enx * vx + eny * vy
    vt = tx * vx + ty * vy
    fn, dfn_dx, dfn_dv = normal_force(offset, vn, a, b, prm[WALL_K], prm[WALL_C])
    if fn >= 0.0:
        return  # wall damping would pull the node into the wall: clipped (MODEL.md §4)
    g, dg = friction_ratio(vt, int(prm[FRICTION_MODEL]), prm[MU_C], prm[MU_S], prm[V_S], prm[C_V])
    ft = fn * g
    ro = prm[WIRE_RADIUS]
    out[OUT_FX] = fn * enx + ft * tx
    out[OUT_FY] = fn * eny + ft * ty
    out[OUT_MZ] = -sg * ro * ft
    out[OUT_FN] = fn
    out[OUT_FT] = ft

    # Moving the node moves its foot point: ds = T.dP / (1 - kappa w).
    scale = kappa / (1.0 - kappa * w)
    vnor = nx * vx + ny * vy
    # Rows over (px, py, vx, vy).
    dfn = (
        dfn_dx * enx - dfn_dv * sg * scale * vt * tx,
        dfn_dx * eny - dfn_dv * sg * scale * vt * ty,
        dfn_dv * enx,
        dfn_dv * eny,
    )
    dvt = (scale * vnor * tx, scale * vnor * ty, tx, ty)
    for c in range(4):
        dft = g * dfn[c] + fn * dg * dvt[c]
        jac[0, c] = enx * dfn[c] + tx * dft
        jac[1, c] = eny * dfn[c] + ty * dft
        jac[2, c] = -sg * ro * dft
    # Rotation of e_n and e_t with the foot point (position columns only).
    den_x, den_y = -sg * scale * tx, -sg * scale * ty  # d e_n = (den_x, den_y) * (T.dP) * T-direction
    jac[0, 0] += fn * den_x * tx + ft * scale * nx * tx
    jac[0, 1] += fn * den_x * ty + ft * scale * nx * ty
    jac[1, 0] += fn * den_y * tx + ft * scale * ny * tx
    jac[1, 1] += fn * den_y * ty + ft * scale * ny * ty


@kernel
def assemble(q, v, prm, l0, seg_type, seg_par, coef_k, coef_c, residual, band, scratch, node_out):
    """residual = f_int(q, v) - f_ext(q, v) (N, N m; no inertia) and
    band += coef_k * d(residual)/dq + coef_c * d(residual)/dv."""
    ws_e, ws_D, ws_H, Ke, Ce, jac, quintic = _scratch_views(scratch)
    n_nodes = q.shape[0] // 3
    residual[:] = 0.0
    ea, ei, damping = prm[EA], prm[EI], prm[DAMPING_S]
    for el in range(n_nodes - 1):
        base = 3 * el
        l0e = l0[el]
        element_deformation(q[base], q[base + 1], q[base + 2], q[base + 3], q[base + 4], q[base + 5], l0e, ws_e, ws_D, ws_H)
        s11 = ea / l0e
        sb = ei / (l0e * l0e * l0e)
        # Deformation rates, then stresses s = S (e + damping * de/dt).
        r0 = r1 = r2 = 0.0
        for j in range(6):
            r0 += ws_D[0, j] * v[base + j]
            r1 += ws_D[1, j] * v[base + j]
            r2 += ws_D[2, j] * v[base + j]
        t0 = ws_e[0] + damping * r0
        t1 = ws_e[1] + damping * r1
        t2 = ws_e[2] + damping * r2
        s0 = s11 * t0
        s1 = sb * (4.0 * t1 - 2.0 * t2)
        s2 = sb * (-2.0 * t1 + 4.0 * t2)
        for i in range(6):
            residual[base + i] += ws_D[0, i] * s0 + ws_D[1, i] * s1 + ws_D[2, i] * s2
        # Material stiffness D^T S D, geometric sum s_i H_i, and the damping term's dependence on q
        # through de/dt = D(q) v: D^T S damping [H_k v]_k.
        for i in range(6):
            sd0 = s11 * ws_D[0, i]
            sd1 = sb * (4.0 * ws_D[1, i] - 2.0 * ws_D[2, i])
            sd2 = sb * (-2.0 * ws_D[1, i] + 4.0 * ws_D[2, i])
            for j in range(6):
                dsd = sd0 * ws_D[0, j] + sd1 * ws_D[1, j] + sd2 * ws_D[2, j]
                Ce[i, j] = damping * dsd
                Ke[i, j] = dsd + s0 * ws_H[0, i, j] + s1 * ws_H[1, i, j] + s2 * ws_H[2, i, j]
        if damping != 0.0:
            for j in range(6):
                h0 = h1 = h2 = 0.0
                for k in range(6):
                    h0 += ws_H[0, j, k] * v[base + k]
                    h1 += ws_H[1, j, k] * v[base + k]
                    h2 += ws_H[2, j, k] * v[base + k]
                for i in range(6):
                    sd0 = s11 * ws_D[0, i]
                    sd1 = sb * (4.0 * ws_D[1, i] - 2.0 * ws_D[2, i])
                    sd2 = sb * (-2.0 * ws_D[1, i] + 4.0 * ws_D[2, i])
                    Ke[i, j] += damping * (sd0 * h0 + sd1 * h1 + sd2 * h2)
        for i in range(6):
            for j in range(6):
                _band_add(band, base + i, base + j, coef_k * Ke[i, j] + coef_c * Ce[i, j])

    for node in range(n_nodes):
        base = 3 * node
        node_contact(q[base], q[base + 1], v[base], v[base + 1], prm, seg_type, seg_par, quintic, jac, node_out[node])
        if node_out[node, OUT_FN] != 0.0:
            residual[base] -= node_out[node, OUT_FX]
            residual[base + 1] -= node_out[node, OUT_FY]
            residual[base + 2] -= node_out[node, OUT_MZ]
            for r in range(3):
                for c in range(2):
                    _band_add(band, base + r, base + c, -(coef_k * jac[r, c] + coef_c * jac[r, 2 + c]))

    tip = 3 * (n_nodes - 1)
    tip_type = int(prm[TIP_TYPE])
    if tip_type == TIP_FORCE:
        residual[tip] -= prm[TIP_FX]
        residual[tip + 1] -= prm[TIP_FY]
        residual[tip + 2] -= prm[TIP_MZ]
    elif tip_type == TIP_SPRING:
        residual[tip] += prm[TIP_K] * (q[tip] - prm[TIP_X])
        residual[tip + 1] += prm[TIP_K] * (q[tip + 1] - prm[TIP_Y])
        _band_add(band, tip, tip, coef_k * prm[TIP_K])
        _band_add(band, tip + 1, tip + 1, coef_k * prm[TIP_K])
    residual[0] -= prm[DRIVE_FORCE]


@kernel
def element_deformations(q, l0, scratch, out):
    """out[el] = (e1, e2, e3) (m) of every element at coordinates q."""
    e, D, H, _, _, _, _ = _scratch_views(scratch)
    for el in range(l0.shape[0]):
        base = 3 * el
        element_deformation(q[base], q[base + 1], q[base + 2], q[base + 3], q[base + 4], q[base + 5], l0[el], e, D, H)
        out[el, 0], out[el, 1], out[el, 2] = e[0], e[1], e[2]


@kernel
def band_solve(band, rhs, x):
    """Solve A x = rhs in place (band and rhs are destroyed) by Gaussian elimination with partial
    pivoting inside the band; A[i, j] is stored at band[i, j - i + KL]. Returns False if singular."""
    n = rhs.shape[0]
    width = KL + KU
    for k in range(n):
        last_row = min(n - 1, k + KL)
        pivot = k
        big = abs(band[k, KL])
        for i in range(k + 1, last_row + 1):
            val = abs(band[i, k - i + KL])
            if val > big:
                big, pivot = val, i
        if big == 0.0 or not np.isfinite(big):
            return False
        last_col = min(n - 1, k + width)
        if pivot != k:
            for j in range(k, last_col + 1):
                tmp = band[k, j - k + KL]
                band[k, j - k + KL] = band[pivot, j - pivot + KL]
                band[pivot, j - pivot + KL] = tmp
            tmp = rhs[k]
            rhs[k] = rhs[pivot]
            rhs[pivot] = tmp
        diag = band[k, KL]
        for i in range(k + 1, last_row + 1):
            factor = band[i, k - i + KL] / diag
            if factor != 0.0:
                for j in range(k + 1, last_col + 1):
                    band[i, j - i + KL] -= factor * band[k, j - k + KL]
                rhs[i] -= factor * rhs[k]
    for i in range(n - 1, -1, -1):
        acc = rhs[i]
        for j in range(i + 1, min(n - 1, i + width) + 1):
            acc -= band[i, j - i + KL] * x[j]
        x[i] = acc / band[i, KL]
    return True


@kernel
def newton_solve(trial, state, fixed, mass, prm, l0, seg_type, seg_par, step, dynamic, max_iterations,
                 reaction, vectors, band, scratch, node_out):
    """Solve one step from `state` (rows Q, V, A, ABAR at t_n) into `trial` (at t_n + h).

    dynamic: generalised-alpha in the Arnold-Bruls form, equilibrium M a + f(q, v) = 0 at t_{n+1},
    starting from the predictor q + h v + h^2 a / 2 with the guide's prescribed values (y = phi = 0,
    and x = step[DRIVE_X] if the drive holds x); otherwise static equilibrium f(q, 0) = 0 from q.
    Returns the number of Newton iterations, or -1 if it did not converge.
    On success trial holds the new state, reaction the residual at the fixed dofs (the force the
    supports apply), and node_out the contact forces at the new coordinates.
    """
    q, v, a, abar = state[Q], state[V], state[A], state[ABAR]
    q_new, v_new, a_new, abar_new = trial[Q], trial[V], trial[A], trial[ABAR]
    residual, delta = vectors[RESIDUAL], vectors[DELTA]
    n = q.shape[0]
    h = step[STEP_H]
    alpha_m, alpha_f, beta, gamma = step[ALPHA_M], step[ALPHA_F], step[BETA], step[GAMMA]
    if dynamic:
        c_acc = 1.0 / (beta * h * h)
        c_mass = (1.0 - alpha_m) / ((1.0 - alpha_f) * beta * h * h)
        c_damp = gamma / (beta * h)
        for i in range(n):
            q_new[i] = q[i] + h * v[i] + 0.5 * h * h * a[i]
        q_new[1] = 0.0
        q_new[2] = 0.0
        if fixed[0]:
            q_new[0] = step[DRIVE_X]
    else:
        c_acc = c_mass = c_damp = 0.0
        q_new[:] = q
    # Largest translation per Newton update: half the contact transition, so that an iterate
    # cannot jump deep into the wall and back; increments below these are round-off.
    max_move = 0.5 * (prm[WALL_B] - prm[WALL_A])
    tiny_move, tiny_turn = 1e-14, 1e-13
    settled = False
    for iteration in range(max_iterations + 1):
        if dynamic:
            for i in range(n):
                abar_new[i] = (q_new[i] - q[i] - h * v[i] - h * h * (0.5 - beta) * abar[i]) * c_acc
                v_new[i] = v[i] + h * ((1.0 - gamma) * abar[i] + gamma * abar_new[i])
                a_new[i] = ((1.0 - alpha_m) * abar_new[i] + alpha_m * abar[i] - alpha_f * a[i]) / (1.0 - alpha_f)
        else:
            v_new[:] = 0.0
            a_new[:] = 0.0
            abar_new[:] = 0.0
        band[:, :] = 0.0
        assemble(q_new, v_new, prm, l0, seg_type, seg_par, 1.0, c_damp, residual, band, scratch, node_out)
        converged = True
        for i in range(n):
            residual[i] += mass[i] * a_new[i]
            if fixed[i]:
                reaction[i] = residual[i]
                residual[i] = 0.0
                band[i, :] = 0.0
                band[i, KL] = 1.0
            else:
                band[i, KL] += c_mass * mass[i]
                tol = step[MOMENT_TOL] if i % 3 == 2 else step[FORCE_TOL]
                if not abs(residual[i]) <= tol:
                    converged = False
        if converged or settled:
            return iteration
        if iteration == max_iterations:
            return -1
        for i in range(n):
            residual[i] = -residual[i]
        if not band_solve(band, residual, delta):
            return -1
        largest_move = largest_turn = 0.0
        for i in range(n):
            if not fixed[i]:
                if i % 3 == 2:
                    largest_turn = max(largest_turn, abs(delta[i]))
                else:
                    largest_move = max(largest_move, abs(delta[i]))
        scale = min(1.0, max_move / largest_move) if largest_move > 0.0 else 1.0
        for i in range(n):
            if not fixed[i]:
                q_new[i] += scale * delta[i]
        # The solution is as good as round-off allows: accept it after one more evaluation.
        settled = largest_move <= tiny_move * (1.0 + abs(q_new[0])) and largest_turn <= tiny_turn
    return -1
