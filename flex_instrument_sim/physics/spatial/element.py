"""The SPACAR spatial beam element: deformations, internal forces and exact tangent stiffness.

After Jonker, "A finite element dynamic analysis of spatial mechanisms with flexible links",
Comput. Methods Appl. Mech. Engrg. 76 (1989) 17-40, and Jonker & Meijaard, "SPACAR - computer
program for dynamic analysis of flexible spatial mechanisms and manipulators" (1990): a two-node
element between nodes p and q, each with a position x (m) and a node frame R = [e_x, e_y, e_z]
(rotation.py), e_x along the undeformed wire. With l = x_q - x_p and l0 the undeformed length, the
generalised deformations (Deformation) are

    e_bzp = -e_y^p . l,  e_bzq =  e_y^q . l      bending about z, the planar pair (beam.py)
    e_byp =  e_z^p . l,  e_byq = -e_z^q . l      bending about y, the out-of-plane pair
    e_t   = atan2(e_z^p . e_y^q - e_y^p . e_z^q,  e_y^p . e_y^q + e_z^p . e_z^q)   twist (rad)
    e_1   = |l| - l0 + (2 e_bzp^2 + e_bzp e_bzq + 2 e_bzq^2 + 2 e_byp^2 + e_byp e_byq + 2 e_byq^2) / (30 l0)

The bending pairs and the elongation (with SPACAR's second-order term) are those of the planar
element, so that a motion in the XY plane gives the planar model's deformations exactly.
**(choice)** The twist is Jonker's (l0/2)(e_z^p . e_y^q - e_y^p . e_z^q) = l0 sin(psi) made exact
for a pure twist psi by the atan2 form: a straight wire twists by M L / (G J) at any load.

Stresses (exact for Euler-Bernoulli cubic shape functions and uniform torsion):
s_1 = EA/l0 e_1, each bending pair EI/l0^3 [[4, -2], [-2, 4]], s_t = GJ/l0 e_t.

Element dofs: node p's (x, y, z, theta_x, theta_y, theta_z), then node q's, where theta
are incremental rotation vectors in the tube frame (R <- exp(theta) R). The internal force is
f = D^T s (N, and N m about the tube axes) with D = de/dq; its exact tangent under that update is

    K = D^T S D + sum_i s_i d2e_i/dq2 - 1/2 [f_theta]x   (on each node's rotation block)

where the last term comes from composing rotations, exp(a) exp(b) = exp(a + b + a x b / 2 + ...);
it makes K unsymmetric away from equilibrium. Everything works on flat arrays (numba kernels).
"""

from __future__ import annotations

import math
from enum import auto

from ..jit import inline_kernel, kernel
from ..layout import Indices


class Axis(Indices):
    """Components of a 3-vector and columns of a node frame R (e_x, e_y, e_z)."""

    X = auto()
    Y = auto()
    Z = auto()


class SpatialDof(Indices):
    """The coordinates of one node in every nodal vector: position (m), incremental rotation (rad)."""

    X = auto()
    Y = auto()
    Z = auto()
    RX = auto()
    RY = auto()
    RZ = auto()


DOFS_PER_NODE = len(SpatialDof)
ELEMENT_DOFS = 2 * DOFS_PER_NODE
#: Element dof offsets of the position and rotation of nodes p and q (plain ints: numba iterates
#: over tuples of them).
P_POS, P_ROT = int(SpatialDof.X), int(SpatialDof.RX)
Q_POS, Q_ROT = DOFS_PER_NODE + P_POS, DOFS_PER_NODE + P_ROT


class Deformation(Indices):
    """Generalised deformations of one element (m, the twist in rad)."""

    ELONGATION = auto()
    BEND_Z_P = auto()  #: bending about z (in the node's x-y plane) at p
    BEND_Z_Q = auto()
    BEND_Y_P = auto()  #: bending about y (in the node's x-z plane) at p
    BEND_Y_Q = auto()
    TWIST = auto()


N_DEFORMATIONS = len(Deformation)


class SectionStiffness(Indices):
    """Entries of the packed section stiffness: EA (N), EI about y and z (N m^2), GJ (N m^2)."""

    EA = auto()
    EI_Y = auto()
    EI_Z = auto()
    GJ = auto()


N_SECTION_STIFFNESS = len(SectionStiffness)


@inline_kernel
def _chord_bending(row, sign, c, rot, chord, e, D, H, hessian):
    """Row `row` of e, D (and H if hessian) for e = sign * c . chord, c a frame vector of the node
    whose rotation dofs start at element dof `rot`."""
    cl = c[0] * chord[0] + c[1] * chord[1] + c[2] * chord[2]
    e[row] = sign * cl
    # d(c)/d(theta) = theta x c, so de/dtheta = sign * c x chord.
    D[row, rot + 0] = sign * (c[1] * chord[2] - c[2] * chord[1])
    D[row, rot + 1] = sign * (c[2] * chord[0] - c[0] * chord[2])
    D[row, rot + 2] = sign * (c[0] * chord[1] - c[1] * chord[0])
    for k in range(3):
        D[row, P_POS + k] = -sign * c[k]
        D[row, Q_POS + k] = sign * c[k]
    if not hessian:
        return
    # d2(sign c x chord)/d(x_q) = sign [c]x (rows theta, columns x_q); x_p has the opposite sign.
    skew = ((0.0, -c[2], c[1]), (c[2], 0.0, -c[0]), (-c[1], c[0], 0.0))
    for i in range(3):
        for j in range(3):
            value = sign * skew[i][j]
            H[row, rot + i, Q_POS + j] = H[row, Q_POS + j, rot + i] = value
            H[row, rot + i, P_POS + j] = H[row, P_POS + j, rot + i] = -value
            # exp(theta) c = c + theta x c + theta x (theta x c) / 2 + ...
            H[row, rot + i, rot + j] = sign * (0.5 * (chord[i] * c[j] + chord[j] * c[i]) - (cl if i == j else 0.0))


@inline_kernel
def _add_frame_product(sign, u, v, grad, hess, hessian):
    """Add the gradient (12,) (and if hessian the Hessian (12, 12)) in the rotation dofs of
    sign * u . v, u a frame vector of node p and v one of node q; return its value."""
    uv = u[0] * v[0] + u[1] * v[1] + u[2] * v[2]
    cross = (u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0])
    for i in range(3):
        grad[P_ROT + i] += sign * cross[i]
        grad[Q_ROT + i] -= sign * cross[i]
        if not hessian:
            continue
        for j in range(3):
            delta = uv if i == j else 0.0
            own = sign * (0.5 * (u[i] * v[j] + v[i] * u[j]) - delta)
            hess[P_ROT + i, P_ROT + j] += own
            hess[Q_ROT + i, Q_ROT + j] += own
            # (theta_p x u) . (theta_q x v): delta_ij (u . v) - v_i u_j.
            hess[P_ROT + i, Q_ROT + j] += sign * (delta - v[i] * u[j])
            hess[Q_ROT + j, P_ROT + i] += sign * (delta - v[i] * u[j])
    return sign * uv


@kernel
def element_deformation(xp, Rp, xq, Rq, l0, e, D, H, hessian=True):
    """Fill e (6,), D = de/dq (6, 12) and, if hessian, H = d2e/dq2 (6, 12, 12) for nodes at xp, xq
    (3,) (m) with frames Rp, Rq (3, 3) and reference length l0 (m); layouts Deformation and node
    p's SpatialDof then node q's. Without the Hessian (all a residual needs) H is not touched."""
    D[:, :] = 0.0
    if hessian:
        H[:, :, :] = 0.0
    chord = (xq[0] - xp[0], xq[1] - xp[1], xq[2] - xp[2])
    length = math.sqrt(chord[0] * chord[0] + chord[1] * chord[1] + chord[2] * chord[2])
    _chord_bending(Deformation.BEND_Z_P, -1.0, Rp[:, Axis.Y], P_ROT, chord, e, D, H, hessian)
    _chord_bending(Deformation.BEND_Z_Q, 1.0, Rq[:, Axis.Y], Q_ROT, chord, e, D, H, hessian)
    _chord_bending(Deformation.BEND_Y_P, 1.0, Rp[:, Axis.Z], P_ROT, chord, e, D, H, hessian)
    _chord_bending(Deformation.BEND_Y_Q, -1.0, Rq[:, Axis.Z], Q_ROT, chord, e, D, H, hessian)

    # Twist psi = atan2(a, b): a = 2 sin(psi), b = 2 cos(psi) for a pure twist. The derivatives of
    # a go into the twist row, those of b into the elongation row until the elongation needs it, so
    # that the kernel allocates nothing.
    t, n = Deformation.TWIST, Deformation.ELONGATION
    yp, zp, yq, zq = Rp[:, Axis.Y], Rp[:, Axis.Z], Rq[:, Axis.Y], Rq[:, Axis.Z]
    a = _add_frame_product(1.0, zp, yq, D[t], H[t], hessian) + _add_frame_product(-1.0, yp, zq, D[t], H[t], hessian)
    b = _add_frame_product(1.0, yp, yq, D[n], H[n], hessian) + _add_frame_product(1.0, zp, zq, D[n], H[n], hessian)
    r2 = a * a + b * b
    e[t] = math.atan2(a, b)
    # dpsi = (b da - a db) / r^2 into the twist row, dlnr = (a da + b db) / r^2 into the elongation
    # row (a and b depend on the rotations alone).
    inv_r2 = 1.0 / r2
    for i in (P_ROT, P_ROT + 1, P_ROT + 2, Q_ROT, Q_ROT + 1, Q_ROT + 2):
        da, db = D[t, i], D[n, i]
        D[t, i] = (b * da - a * db) * inv_r2
        D[n, i] = (a * da + b * db) * inv_r2
    if hessian:
        # d2 psi = (b d2a - a d2b) / r^2 - (dpsi dlnr^T + dlnr dpsi^T)
        for i in (P_ROT, P_ROT + 1, P_ROT + 2, Q_ROT, Q_ROT + 1, Q_ROT + 2):
            for j in (P_ROT, P_ROT + 1, P_ROT + 2, Q_ROT, Q_ROT + 1, Q_ROT + 2):
                H[t, i, j] = ((b * H[t, i, j] - a * H[n, i, j]) * inv_r2 - D[t, i] * D[n, j] - D[n, i] * D[t, j])
        H[n, :, :] = 0.0
    D[n, :] = 0.0
    _elongation(chord, length, l0, e, D, H, hessian)


@inline_kernel
def _elongation(chord, length, l0, e, D, H, hessian):
    """The elongation's row of e, D (and H) with the second-order term of both bending pairs, whose
    rows are filled."""
    c30 = 1.0 / (30.0 * l0)
    pairs = ((Deformation.BEND_Z_P, Deformation.BEND_Z_Q), (Deformation.BEND_Y_P, Deformation.BEND_Y_Q))
    n = Deformation.ELONGATION
    e[n] = length - l0
    for first, second in pairs:
        ep, eq = e[first], e[second]
        e[n] += (2.0 * ep * ep + ep * eq + 2.0 * eq * eq) * c30
        gp, gq = (4.0 * ep + eq) * c30, (ep + 4.0 * eq) * c30
        for i in range(ELEMENT_DOFS):
            D[n, i] += gp * D[first, i] + gq * D[second, i]
            if not hessian:
                continue
            fi, si = D[first, i], D[second, i]
            for j in range(i, ELEMENT_DOFS):  # symmetric: the upper triangle, mirrored
                fj, sj = D[first, j], D[second, j]
                h = c30 * (4.0 * fi * fj + fi * sj + si * fj + 4.0 * si * sj) + gp * H[first, i, j] + gq * H[second, i, j]
                H[n, i, j] += h
                if j != i:
                    H[n, j, i] += h
    for k in range(3):
        u = chord[k] / length
        D[n, Q_POS + k] += u
        D[n, P_POS + k] -= u
        if not hessian:
            continue
        for m in range(3):
            # Hessian of |chord|: (I - u u^T) / |chord|, with the signs of chord = x_q - x_p.
            h = ((1.0 if k == m else 0.0) - u * chord[m] / length) / length
            H[n, Q_POS + k, Q_POS + m] += h
            H[n, P_POS + k, P_POS + m] += h
            H[n, Q_POS + k, P_POS + m] -= h
            H[n, P_POS + k, Q_POS + m] -= h


@inline_kernel
def element_stresses(e, l0, stiffness, s):
    """Fill s (6,) (N for the elongation and bending, N m for the twist) from e (6,) for an element
    of reference length l0 (m) and the packed SectionStiffness."""
    s[Deformation.ELONGATION] = stiffness[SectionStiffness.EA] / l0 * e[Deformation.ELONGATION]
    for first, second, ei in ((Deformation.BEND_Z_P, Deformation.BEND_Z_Q, stiffness[SectionStiffness.EI_Z]),
                              (Deformation.BEND_Y_P, Deformation.BEND_Y_Q, stiffness[SectionStiffness.EI_Y])):
        k = ei / (l0 * l0 * l0)
        s[first] = k * (4.0 * e[first] - 2.0 * e[second])
        s[second] = k * (-2.0 * e[first] + 4.0 * e[second])
    s[Deformation.TWIST] = stiffness[SectionStiffness.GJ] / l0 * e[Deformation.TWIST]


@kernel
def element_force(xp, Rp, xq, Rq, l0, stiffness, e, D, H, s, SD, f, K):
    """Internal force f (12,) (N, N m; tube frame) and its exact tangent K = df/dq (12, 12) under
    the incremental rotation update; e, D, H (element_deformation), s (element_stresses) and
    SD = S D (6, 12) are filled on the way."""
    element_deformation(xp, Rp, xq, Rq, l0, e, D, H)
    element_stresses(e, l0, stiffness, s)
    stress_force_tangent(l0, stiffness, D, H, s, SD, f, K)


@inline_kernel
def section_times(D, l0, stiffness, SD):
    """SD = S D (6, 12): the stresses per unit of each dof (element_stresses on each column)."""
    ea = stiffness[SectionStiffness.EA] / l0
    gj = stiffness[SectionStiffness.GJ] / l0
    kz = stiffness[SectionStiffness.EI_Z] / (l0 * l0 * l0)
    ky = stiffness[SectionStiffness.EI_Y] / (l0 * l0 * l0)
    zp, zq, yp, yq = Deformation.BEND_Z_P, Deformation.BEND_Z_Q, Deformation.BEND_Y_P, Deformation.BEND_Y_Q
    for j in range(ELEMENT_DOFS):
        SD[Deformation.ELONGATION, j] = ea * D[Deformation.ELONGATION, j]
        SD[zp, j] = kz * (4.0 * D[zp, j] - 2.0 * D[zq, j])
        SD[zq, j] = kz * (-2.0 * D[zp, j] + 4.0 * D[zq, j])
        SD[yp, j] = ky * (4.0 * D[yp, j] - 2.0 * D[yq, j])
        SD[yq, j] = ky * (-2.0 * D[yp, j] + 4.0 * D[yq, j])
        SD[Deformation.TWIST, j] = gj * D[Deformation.TWIST, j]


@inline_kernel
def add_half_moment_cross(K, rot, mx, my, mz):
    """K's rotation block at dofs rot .. rot + 2 minus 1/2 [m]x (the moment m = (mx, my, mz), N m):
    the rotations' composition term of the tangent."""
    K[rot + 0, rot + 1] += 0.5 * mz
    K[rot + 1, rot + 0] -= 0.5 * mz
    K[rot + 2, rot + 0] += 0.5 * my
    K[rot + 0, rot + 2] -= 0.5 * my
    K[rot + 1, rot + 2] += 0.5 * mx
    K[rot + 2, rot + 1] -= 0.5 * mx


@kernel
def stress_force_tangent(l0, stiffness, D, H, s, SD, f, K):
    """f = D^T s and K = D^T S D + sum_i s_i H_i - 1/2 [f_theta]x (each node's rotation block) for
    the stresses s (6,) of an element with D, H of element_deformation; SD = S D (6, 12) on the way.
    s may hold more than S e (the dynamic model adds its damping stresses): K is then the exact
    derivative of f at those stresses held."""
    section_times(D, l0, stiffness, SD)
    f[:] = 0.0
    K[:, :] = 0.0
    # D^T S D and sum_i s_i H_i are symmetric: the upper triangle, mirrored below.
    for r in range(N_DEFORMATIONS):
        sr = s[r]
        for i in range(ELEMENT_DOFS):
            dri = D[r, i]
            f[i] += dri * sr
            for j in range(i, ELEMENT_DOFS):
                K[i, j] += dri * SD[r, j] + sr * H[r, i, j]
    for i in range(1, ELEMENT_DOFS):
        for j in range(i):
            K[i, j] = K[j, i]
    for rot in (P_ROT, Q_ROT):
        add_half_moment_cross(K, rot, f[rot], f[rot + 1], f[rot + 2])


# -- the Hessians contracted, without forming them (the Newton Jacobian's hot path) --------------------
#
# Each bending row's Hessian couples its node's rotations with the chord (element_deformation's
# _chord_bending), the twist row's only the rotations, through the four frame products; the
# elongation's is its bending pairs' (outer products of their D rows and their Hessians scaled by
# its gradient) plus that of |chord|. So sum_i s_i H_i and H_i v reduce to a few 3-vectors and 3x3
# blocks: about a tenth of the operations of forming H (6 x 12 x 12) and contracting it.

#: The frame products of the twist (element_deformation): (u of node p's frame, v of node q's, the
#: product's sign in a = 2 sin psi (0: in b = 2 cos psi)). Columns of Axis.
_TWIST_PRODUCTS = ((int(Axis.Z), int(Axis.Y), 1.0), (int(Axis.Y), int(Axis.Z), -1.0),
                   (int(Axis.Y), int(Axis.Y), 0.0), (int(Axis.Z), int(Axis.Z), 0.0))
#: Each bending row with its node (0: p, 1: q), frame column and sign (element_deformation).
_BENDING_ROWS = ((int(Deformation.BEND_Z_P), 0, int(Axis.Y), -1.0), (int(Deformation.BEND_Z_Q), 1, int(Axis.Y), 1.0),
                 (int(Deformation.BEND_Y_P), 0, int(Axis.Z), 1.0), (int(Deformation.BEND_Y_Q), 1, int(Axis.Z), -1.0))
#: The bending pairs, as element_deformation's elongation takes them.
_PAIRS = ((int(Deformation.BEND_Z_P), int(Deformation.BEND_Z_Q)), (int(Deformation.BEND_Y_P), int(Deformation.BEND_Y_Q)))


@inline_kernel
def _twist_terms(Rp, Rq, M):
    """For the twist psi = atan2(a, b): M (3, 3) = sum_k alpha_k u_k v_k^T and returns tau = sum_k
    alpha_k u_k . v_k with alpha = (b, -b, -a, -a) / r^2 over _TWIST_PRODUCTS (so that the twist's
    Hessian's own-rotation blocks are (M + M^T) / 2 - tau I, its p-q block tau I - M^T, less the
    rank-2 term of dlnr), and dlnr = d ln r / d theta_p (r^2 = a^2 + b^2; its theta_q part is the
    negative)."""
    a = 0.0
    b = 0.0
    for col_u, col_v, sign in _TWIST_PRODUCTS:
        uv = Rp[0, col_u] * Rq[0, col_v] + Rp[1, col_u] * Rq[1, col_v] + Rp[2, col_u] * Rq[2, col_v]
        if sign != 0.0:
            a += sign * uv
        else:
            b += uv
    inv_r2 = 1.0 / (a * a + b * b)
    tau = 0.0
    dl0 = dl1 = dl2 = 0.0
    for col_u, col_v, sign in _TWIST_PRODUCTS:
        alpha = (sign * b if sign != 0.0 else -a) * inv_r2
        # the product's gradient in theta_p is u x v; d ln r collects a da + b db
        weight = (sign * a if sign != 0.0 else b) * inv_r2
        u0, u1, u2 = Rp[0, col_u], Rp[1, col_u], Rp[2, col_u]
        v0, v1, v2 = Rq[0, col_v], Rq[1, col_v], Rq[2, col_v]
        tau += alpha * (u0 * v0 + u1 * v1 + u2 * v2)
        dl0 += weight * (u1 * v2 - u2 * v1)
        dl1 += weight * (u2 * v0 - u0 * v2)
        dl2 += weight * (u0 * v1 - u1 * v0)
        for i, ui in ((0, u0), (1, u1), (2, u2)):
            M[i, 0] += alpha * ui * v0
            M[i, 1] += alpha * ui * v1
            M[i, 2] += alpha * ui * v2
    return tau, dl0, dl1, dl2


@kernel
def add_stress_hessian(xp, Rp, xq, Rq, l0, e, D, s, K, W, M):
    """Add sum_i s_i d2e_i/dq2 to K (12, 12) + D^T W for the element of element_deformation (e, D
    from it) at the stresses s (6,), without forming the Hessians: the elongation's outer products
    of its bending pairs' D rows are D^T Q D, added to W (6, 12) as Q D; the rest goes into K.
    M: a (3, 3) scratch."""
    chord = (xq[0] - xp[0], xq[1] - xp[1], xq[2] - xp[2])
    length = math.sqrt(chord[0] * chord[0] + chord[1] * chord[1] + chord[2] * chord[2])
    n = Deformation.ELONGATION
    s_n = s[n]
    c30 = s_n / (30.0 * l0)
    # The elongation's bending pairs: s_n c30 [D_f; D_s]^T [[4, 1], [1, 4]] [D_f; D_s].
    for first, second in _PAIRS:
        for j in range(ELEMENT_DOFS):
            fj, sj = D[first, j], D[second, j]
            W[first, j] += c30 * (4.0 * fj + sj)
            W[second, j] += c30 * (fj + 4.0 * sj)
    # Each bending row's Hessian, scaled by its stress and the elongation's gradient in it
    # (sigma_i = s_i + s_n de_n/de_i): per node w = sum sign sigma c over its two rows; the node's
    # rotations against the chord (skew(w)) and against themselves.
    inv30 = 1.0 / (30.0 * l0)
    zp, zq, yp, yq = Deformation.BEND_Z_P, Deformation.BEND_Z_Q, Deformation.BEND_Y_P, Deformation.BEND_Y_Q
    sig_zp = -(s[zp] + s_n * (4.0 * e[zp] + e[zq]) * inv30)  # e_y^p, sign -1
    sig_zq = s[zq] + s_n * (e[zp] + 4.0 * e[zq]) * inv30  # e_y^q, sign +1
    sig_yp = s[yp] + s_n * (4.0 * e[yp] + e[yq]) * inv30  # e_z^p, sign +1
    sig_yq = -(s[yq] + s_n * (e[yp] + 4.0 * e[yq]) * inv30)  # e_z^q, sign -1
    for node in range(2):
        R = Rp if node == 0 else Rq
        sy, sz = (sig_zp, sig_yp) if node == 0 else (sig_zq, sig_yq)
        w0 = sy * R[0, Axis.Y] + sz * R[0, Axis.Z]
        w1 = sy * R[1, Axis.Y] + sz * R[1, Axis.Z]
        w2 = sy * R[2, Axis.Y] + sz * R[2, Axis.Z]
        rot = P_ROT if node == 0 else Q_ROT
        skew = ((0.0, -w2, w1), (w2, 0.0, -w0), (-w1, w0, 0.0))
        w = (w0, w1, w2)
        wl = w0 * chord[0] + w1 * chord[1] + w2 * chord[2]
        for i in range(3):
            for j in range(3):
                value = skew[i][j]
                K[rot + i, Q_POS + j] += value
                K[Q_POS + j, rot + i] += value
                K[rot + i, P_POS + j] -= value
                K[P_POS + j, rot + i] -= value
                K[rot + i, rot + j] += 0.5 * (chord[i] * w[j] + chord[j] * w[i]) - (wl if i == j else 0.0)
    # |chord|'s Hessian: (I - u u^T) / |chord| with the signs of chord = x_q - x_p.
    for k in range(3):
        for m in range(3):
            h = s_n * ((1.0 if k == m else 0.0) - chord[k] * chord[m] / (length * length)) / length
            K[Q_POS + k, Q_POS + m] += h
            K[P_POS + k, P_POS + m] += h
            K[Q_POS + k, P_POS + m] -= h
            K[P_POS + k, Q_POS + m] -= h
    # The twist: s_t ((M + M^T)/2 - tau I) on each node's rotations, s_t (tau I - M^T) from p to q,
    # and -s_t (dpsi dlnr^T + dlnr dpsi^T).
    t = Deformation.TWIST
    s_t = s[t]
    M[:, :] = 0.0
    tau, dl0, dl1, dl2 = _twist_terms(Rp, Rq, M)
    dl = (dl0, dl1, dl2)
    for i in range(3):
        for j in range(3):
            own = s_t * (0.5 * (M[i, j] + M[j, i]) - (tau if i == j else 0.0))
            across = s_t * ((tau if i == j else 0.0) - M[j, i])
            K[P_ROT + i, P_ROT + j] += own
            K[Q_ROT + i, Q_ROT + j] += own
            K[P_ROT + i, Q_ROT + j] += across
            K[Q_ROT + j, P_ROT + i] += across
            # dpsi and dlnr are opposite on q's rotations
            rank2 = s_t * (D[t, P_ROT + i] * dl[j] + dl[i] * D[t, P_ROT + j])
            K[P_ROT + i, P_ROT + j] -= rank2
            K[Q_ROT + i, Q_ROT + j] -= rank2
            K[P_ROT + i, Q_ROT + j] += rank2
            K[Q_ROT + i, P_ROT + j] += rank2


@kernel
def hessian_times_rates(xp, Rp, xq, Rq, l0, e, D, v, base, G, M):
    """G (6, 12) = H v: each row i is d2e_i/dq2 times the element's rates v[base:base + 12]
    (velocities, angular velocities), for the element of element_deformation (e, D from it),
    without forming the Hessians. M: a (3, 3) scratch."""
    chord = (xq[0] - xp[0], xq[1] - xp[1], xq[2] - xp[2])
    length = math.sqrt(chord[0] * chord[0] + chord[1] * chord[1] + chord[2] * chord[2])
    G[:, :] = 0.0
    dv = (v[base + Q_POS] - v[base + P_POS], v[base + Q_POS + 1] - v[base + P_POS + 1],
          v[base + Q_POS + 2] - v[base + P_POS + 2])
    for row, node, col, sign in _BENDING_ROWS:
        c = Rp if node == 0 else Rq
        rot = P_ROT if node == 0 else Q_ROT
        c0, c1, c2 = c[0, col], c[1, col], c[2, col]
        w0, w1, w2 = v[base + rot], v[base + rot + 1], v[base + rot + 2]
        cw = c0 * w0 + c1 * w1 + c2 * w2
        lw = chord[0] * w0 + chord[1] * w1 + chord[2] * w2
        cl = c0 * chord[0] + c1 * chord[1] + c2 * chord[2]
        # the rotation's row: sign (c x dv + (chord (c . w) + c (chord . w)) / 2 - (c . chord) w)
        G[row, rot + 0] = sign * (c1 * dv[2] - c2 * dv[1] + 0.5 * (chord[0] * cw + c0 * lw) - cl * w0)
        G[row, rot + 1] = sign * (c2 * dv[0] - c0 * dv[2] + 0.5 * (chord[1] * cw + c1 * lw) - cl * w1)
        G[row, rot + 2] = sign * (c0 * dv[1] - c1 * dv[0] + 0.5 * (chord[2] * cw + c2 * lw) - cl * w2)
        # the positions' rows: sign (w x c) at q, the negative at p
        wc = (w1 * c2 - w2 * c1, w2 * c0 - w0 * c2, w0 * c1 - w1 * c0)
        for k in range(3):
            G[row, Q_POS + k] = sign * wc[k]
            G[row, P_POS + k] = -sign * wc[k]
    n = Deformation.ELONGATION
    inv30 = 1.0 / (30.0 * l0)
    for first, second in _PAIRS:
        rf = rs = 0.0
        for j in range(ELEMENT_DOFS):
            rf += D[first, j] * v[base + j]
            rs += D[second, j] * v[base + j]
        ep, eq = e[first], e[second]
        gp, gq = (4.0 * ep + eq) * inv30, (ep + 4.0 * eq) * inv30
        cf, cs = (4.0 * rf + rs) * inv30, (rf + 4.0 * rs) * inv30
        for j in range(ELEMENT_DOFS):
            G[n, j] += cf * D[first, j] + cs * D[second, j] + gp * G[first, j] + gq * G[second, j]
    ud = (chord[0] * dv[0] + chord[1] * dv[1] + chord[2] * dv[2]) / (length * length)
    for k in range(3):
        h = (dv[k] - chord[k] * ud) / length
        G[n, Q_POS + k] += h
        G[n, P_POS + k] -= h
    t = Deformation.TWIST
    M[:, :] = 0.0
    tau, dl0, dl1, dl2 = _twist_terms(Rp, Rq, M)
    wp = (v[base + P_ROT], v[base + P_ROT + 1], v[base + P_ROT + 2])
    wq = (v[base + Q_ROT], v[base + Q_ROT + 1], v[base + Q_ROT + 2])
    rate_t = 0.0
    for j in range(3):
        rate_t += D[t, P_ROT + j] * (wp[j] - wq[j])
    rate_l = dl0 * (wp[0] - wq[0]) + dl1 * (wp[1] - wq[1]) + dl2 * (wp[2] - wq[2])
    dl = (dl0, dl1, dl2)
    for i in range(3):
        own_p = own_q = across_p = across_q = 0.0
        for j in range(3):
            own = 0.5 * (M[i, j] + M[j, i]) - (tau if i == j else 0.0)
            own_p += own * wp[j]
            own_q += own * wq[j]
            across_p += ((tau if i == j else 0.0) - M[j, i]) * wq[j]  # p's row, q's columns
            across_q += ((tau if i == j else 0.0) - M[i, j]) * wp[j]  # q's row, p's columns
        rank2 = D[t, P_ROT + i] * rate_l + dl[i] * rate_t
        G[t, P_ROT + i] = own_p + across_p - rank2
        G[t, Q_ROT + i] = own_q + across_q + rank2
