"""The steerable bending section in 3-D (MODEL.md §10): its packing at an angle theta and a plane
phi, and the velocity of the wall's material points while it moves.

The section starts at P0 with the carried frame F0 = [t0 n0 b0] and bends toward
m = cos(phi) n0 + sin(phi) b0: at sigma in [0, 1] its centre line is
c = P0 + L_b sigma (S(theta sigma) t0 + C(theta sigma) m), S = sin(x) / x, C = (1 - cos x) / x, and
its carried frame Rot(a, theta sigma) F0 about a = t0 x m. The segments after it (lines and arcs)
are fixed in its end frame (E, R = Rot(a, theta) F0): `ref` holds their rows in that frame.

A wall point is fixed in the carried frame at its foot. Per unit theta it moves by
dc/dtheta + sigma a x d in the section (d = p - c) and dE/dtheta + a x (p - E) after it; per unit
phi by t0 x (c - P0) + (t0 - t) x d, and after it t0 x (E - P0) + (t0 - t_E) x (p - E): the plane
turns about t0 and the carried frames with it, less their turn about their own tangent.
"""

from __future__ import annotations

import math
from enum import auto

from ..centre_line import TAIL, ArcPar3, Closest3d as Foot, LinePar3, SegmentTail, closest_point_3d_kernel
from ..jit import inline_kernel, kernel
from ..kernels import bend_end_offset, bend_shape_rates
from ..layout import Indices
from ..segments import SegmentKind
from .contact import ContactOut


class BendParam(Indices):
    """The bending section's entries of the spatial parameter vector, in this order (a slice of
    it): its segment index (-1: the tube does not move), angle theta (rad) and rate (rad/s), plane
    phi (rad) and rate (rad/s), length L_b (m), start P0 (m) and frame t0, n0, b0; then what
    repack_bend writes at (theta, phi): the angle and plane packed (NaN: not yet), m, a, the end
    E (m), dE/dtheta (m/rad) and the end tangent t_E."""

    SEGMENT = auto()
    ANGLE = auto()
    RATE = auto()
    PLANE = auto()
    PLANE_RATE = auto()
    LENGTH = auto()
    P0 = auto()
    P0_Y = auto()
    P0_Z = auto()
    T0 = auto()
    T0_Y = auto()
    T0_Z = auto()
    N0 = auto()
    N0_Y = auto()
    N0_Z = auto()
    B0 = auto()
    B0_Y = auto()
    B0_Z = auto()
    PACKED_ANGLE = auto()
    PACKED_PLANE = auto()
    M = auto()
    M_Y = auto()
    M_Z = auto()
    A = auto()
    A_Y = auto()
    A_Z = auto()
    END = auto()
    END_Y = auto()
    END_Z = auto()
    END_RATE = auto()
    END_RATE_Y = auto()
    END_RATE_Z = auto()
    END_T = auto()
    END_T_Y = auto()
    END_T_Z = auto()


N_BEND_PARAMS = len(BendParam)


@inline_kernel
def _v(bend, at):
    return bend[at], bend[at + 1], bend[at + 2]


@inline_kernel
def _cross(a, b):
    return a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]


@inline_kernel
def _rotate(axis, angle, v):
    """v turned by angle (rad) about the unit axis (Rodrigues)."""
    c, s = math.cos(angle), math.sin(angle)
    ax = _cross(axis, v)
    along = (axis[0] * v[0] + axis[1] * v[1] + axis[2] * v[2]) * (1.0 - c)
    return (v[0] * c + ax[0] * s + axis[0] * along, v[1] * c + ax[1] * s + axis[1] * along,
            v[2] * c + ax[2] * s + axis[2] * along)


@inline_kernel
def _set3(row, at, x):
    row[at], row[at + 1], row[at + 2] = x[0], x[1], x[2]


@inline_kernel
def _placed(frame_t, frame_n, frame_b, origin, local):
    """origin + R local, R's columns the frame's."""
    return (origin[0] + frame_t[0] * local[0] + frame_n[0] * local[1] + frame_b[0] * local[2],
            origin[1] + frame_t[1] * local[0] + frame_n[1] * local[1] + frame_b[1] * local[2],
            origin[2] + frame_t[2] * local[0] + frame_n[2] * local[1] + frame_b[2] * local[2])


@inline_kernel
def _set_box(kind, row):
    """The exact box of a line or an arc: its ends, and per axis the arc's extremes it passes."""
    if kind == SegmentKind.LINE:
        for k in range(3):
            start, end = row[LinePar3.X + k], row[LinePar3.X + k] + row[LinePar3.LENGTH] * row[LinePar3.TX + k]
            row[TAIL + SegmentTail.X_MIN + 2 * k], row[TAIL + SegmentTail.X_MAX + 2 * k] = min(start, end), max(start, end)
        return
    r, sweep = row[ArcPar3.RADIUS], row[ArcPar3.SWEEP]
    for k in range(3):
        e1, e2 = row[ArcPar3.E1X + k], row[ArcPar3.E2X + k]
        centre = row[ArcPar3.CX + k]
        start, end = centre + r * e1, centre + r * (math.cos(sweep) * e1 + math.sin(sweep) * e2)
        low, high = min(start, end), max(start, end)
        # r (cos th e1 + sin th e2) is extreme at th = atan2(e2, e1) (max) and that + pi (min)
        peak = math.atan2(e2, e1)
        for turn in range(-1, 4):
            th = peak + math.pi * turn
            if 0.0 <= th <= sweep:
                value = centre + r * (math.cos(th) * e1 + math.sin(th) * e2)
                low, high = min(low, value), max(high, value)
        row[TAIL + SegmentTail.X_MIN + 2 * k], row[TAIL + SegmentTail.X_MAX + 2 * k] = low, high


@kernel
def repack_bend(seg_type, seg_par, ref, bend):
    """Repack the 3-D segment table from the bending section on at its angle and plane (bend:
    BendParam): the section a line (|theta| < 1e-9) or an arc of radius L_b / |theta| toward
    sign(theta) m; each segment after it placed in the section's end frame from its row of ref;
    exact boxes. Writes the PACKED_* entries and m, a, E, dE/dtheta, t_E."""
    index = int(bend[BendParam.SEGMENT])
    theta, phi, length = bend[BendParam.ANGLE], bend[BendParam.PLANE], bend[BendParam.LENGTH]
    p0, t0, n0, b0 = _v(bend, BendParam.P0), _v(bend, BendParam.T0), _v(bend, BendParam.N0), _v(bend, BendParam.B0)
    cp, sp = math.cos(phi), math.sin(phi)
    m = (cp * n0[0] + sp * b0[0], cp * n0[1] + sp * b0[1], cp * n0[2] + sp * b0[2])
    a = _cross(t0, m)
    row = seg_par[index]
    if abs(theta) < 1e-9:
        seg_type[index] = SegmentKind.LINE
        _set3(row, LinePar3.X, p0)
        _set3(row, LinePar3.TX, t0)
        row[LinePar3.LENGTH] = length
    else:
        seg_type[index] = SegmentKind.ARC
        sign, radius = (1.0 if theta > 0.0 else -1.0), length / abs(theta)
        _set3(row, ArcPar3.CX, (p0[0] + sign * radius * m[0], p0[1] + sign * radius * m[1], p0[2] + sign * radius * m[2]))
        row[ArcPar3.RADIUS], row[ArcPar3.SWEEP] = radius, abs(theta)
        _set3(row, ArcPar3.E1X, (-sign * m[0], -sign * m[1], -sign * m[2]))
        _set3(row, ArcPar3.E2X, t0)
    _set_box(seg_type[index], row)
    cos_t, sin_t = math.cos(theta), math.sin(theta)
    along, side = bend_end_offset(theta, length, cos_t, sin_t)
    end = (p0[0] + along * t0[0] + side * m[0], p0[1] + along * t0[1] + side * m[1], p0[2] + along * t0[2] + side * m[2])
    ds, dc = bend_shape_rates(theta, cos_t, sin_t)
    end_t, end_n, end_b = _rotate(a, theta, t0), _rotate(a, theta, n0), _rotate(a, theta, b0)
    for j in range(index + 1, seg_type.shape[0]):
        local, row = ref[j], seg_par[j]
        if seg_type[j] == SegmentKind.LINE:
            _set3(row, LinePar3.X, _placed(end_t, end_n, end_b, end, _v(local, LinePar3.X)))
            _set3(row, LinePar3.TX, _placed(end_t, end_n, end_b, (0.0, 0.0, 0.0), _v(local, LinePar3.TX)))
        else:
            _set3(row, ArcPar3.CX, _placed(end_t, end_n, end_b, end, _v(local, ArcPar3.CX)))
            _set3(row, ArcPar3.E1X, _placed(end_t, end_n, end_b, (0.0, 0.0, 0.0), _v(local, ArcPar3.E1X)))
            _set3(row, ArcPar3.E2X, _placed(end_t, end_n, end_b, (0.0, 0.0, 0.0), _v(local, ArcPar3.E2X)))
        _set_box(seg_type[j], row)
    bend[BendParam.PACKED_ANGLE], bend[BendParam.PACKED_PLANE] = theta, phi
    _set3(bend, BendParam.M, m)
    _set3(bend, BendParam.A, a)
    _set3(bend, BendParam.END, end)
    _set3(bend, BendParam.END_RATE, (length * (ds * t0[0] + dc * m[0]), length * (ds * t0[1] + dc * m[1]),
                                      length * (ds * t0[2] + dc * m[2])))
    _set3(bend, BendParam.END_T, end_t)


@inline_kernel
def moved(bend):
    """Whether the angle or the plane changed since the table was packed."""
    return bend[BendParam.SEGMENT] >= 0.0 and (bend[BendParam.ANGLE] != bend[BendParam.PACKED_ANGLE]
                                                or bend[BendParam.PLANE] != bend[BendParam.PACKED_PLANE])


@kernel
def repack_if_moved(seg_type, seg_par, ref, bend):
    """repack_bend where the section moved since the table was packed."""
    if moved(bend):
        repack_bend(seg_type, seg_par, ref, bend)


@inline_kernel
def _wall_point_rate_theta(p, foot, bend):
    """(d x_w / d theta, the wall's spin per unit theta, sigma) at the node p with its foot: in the
    section and after it; sigma < 0 before it (at rest)."""
    seg, u = int(foot[Foot.SEGMENT]), foot[Foot.U]
    index = int(bend[BendParam.SEGMENT])
    a = _v(bend, BendParam.A)
    if seg < index:
        return (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), -1.0
    if seg == index:
        sigma = u
        theta, length = bend[BendParam.ANGLE], bend[BendParam.LENGTH]
        phi = theta * sigma
        ds, dc = bend_shape_rates(phi, math.cos(phi), math.sin(phi))
        t0, m = _v(bend, BendParam.T0), _v(bend, BendParam.M)
        d = (p[0] - foot[Foot.CX], p[1] - foot[Foot.CY], p[2] - foot[Foot.CZ])
        ad = _cross(a, d)
        scale = length * sigma * sigma
        spin = (sigma * a[0], sigma * a[1], sigma * a[2])
        return ((scale * (ds * t0[0] + dc * m[0]) + sigma * ad[0], scale * (ds * t0[1] + dc * m[1]) + sigma * ad[1],
                 scale * (ds * t0[2] + dc * m[2]) + sigma * ad[2]), spin, sigma)
    e, de = _v(bend, BendParam.END), _v(bend, BendParam.END_RATE)
    ae = _cross(a, (p[0] - e[0], p[1] - e[1], p[2] - e[2]))
    return (de[0] + ae[0], de[1] + ae[1], de[2] + ae[2]), a, 1.0


@kernel
def wall_velocity(p, foot, bend, vw, dvw):
    """The velocity (m/s) of the wall's material point at the node p (3,) whose closest centre-line
    point is foot (Closest3d), into vw (3,), and its gradient d vw / dp into dvw (3, 3). Returns
    whether the wall moves there (False: both untouched)."""
    theta_rate, plane_rate = bend[BendParam.RATE], bend[BendParam.PLANE_RATE]
    if bend[BendParam.SEGMENT] < 0.0 or (theta_rate == 0.0 and plane_rate == 0.0):
        return False
    rate, _, sigma = _wall_point_rate_theta(p, foot, bend)
    if sigma < 0.0:
        return False
    a, t0 = _v(bend, BendParam.A), _v(bend, BendParam.T0)
    p0 = _v(bend, BendParam.P0)
    if int(foot[Foot.SEGMENT]) == int(bend[BendParam.SEGMENT]):
        c, t, k = _v(foot, Foot.CX), _v(foot, Foot.TX), _v(foot, Foot.KX)
        d = (p[0] - c[0], p[1] - c[1], p[2] - c[2])
        kd = k[0] * d[0] + k[1] * d[1] + k[2] * d[2]
        per_s = 1.0 / (1.0 - kd)  # ds/dp = t^T per_s
        # per unit theta: sigma [a]x + (a x d) t^T / (L_b (1 - k.d))
        ad = _cross(a, d)
        spin_t, along_t = sigma, per_s / bend[BendParam.LENGTH]
        # per unit phi: t0 x (c - P0) + (t0 - t) x d, gradient [t0 - t]x - (k x d) t^T / (1 - k.d)
        turn = (t0[0] - t[0], t0[1] - t[1], t0[2] - t[2])
        kx = _cross(k, d)
        pc = _cross(t0, (c[0] - p0[0], c[1] - p0[1], c[2] - p0[2]))
        td = _cross(turn, d)
        plane = (pc[0] + td[0], pc[1] + td[1], pc[2] + td[2])
        for i in range(3):
            vw[i] = theta_rate * rate[i] + plane_rate * plane[i]
            for j in range(3):
                dvw[i, j] = (theta_rate * along_t * ad[i] - plane_rate * per_s * kx[i]) * t[j]
        spin = (theta_rate * spin_t * a[0] + plane_rate * turn[0], theta_rate * spin_t * a[1] + plane_rate * turn[1],
                theta_rate * spin_t * a[2] + plane_rate * turn[2])
    else:
        e, te = _v(bend, BendParam.END), _v(bend, BendParam.END_T)
        turn = (t0[0] - te[0], t0[1] - te[1], t0[2] - te[2])
        pe = _cross(t0, (e[0] - p0[0], e[1] - p0[1], e[2] - p0[2]))
        td = _cross(turn, (p[0] - e[0], p[1] - e[1], p[2] - e[2]))
        for i in range(3):
            vw[i] = theta_rate * rate[i] + plane_rate * (pe[i] + td[i])
            for j in range(3):
                dvw[i, j] = 0.0
        spin = (theta_rate * a[0] + plane_rate * turn[0], theta_rate * a[1] + plane_rate * turn[1],
                theta_rate * a[2] + plane_rate * turn[2])
    # + [spin]x
    dvw[0, 1] -= spin[2]
    dvw[0, 2] += spin[1]
    dvw[1, 0] += spin[2]
    dvw[1, 2] -= spin[0]
    dvw[2, 0] -= spin[1]
    dvw[2, 1] += spin[0]
    return True


@kernel
def holding_moment(pos, node_out, seg_type, seg_par, bend, quintic, foot):
    """The moment (N m) the section's drive applies to hold it at its angle against the wall
    forces and moments of node_out (contact.ContactOut columns FX..MZ from FX) on the nodes at pos
    (n, 3): the sum of the force times d x_w / d theta and the moment times the wall's spin per
    unit theta. quintic, foot: scratch."""
    total = 0.0
    for node in range(pos.shape[0]):
        if node_out[node, ContactOut.FN] == 0.0:
            continue
        p = pos[node]
        if not closest_point_3d_kernel(p[0], p[1], p[2], seg_type, seg_par, quintic, foot):
            continue
        rate, spin, sigma = _wall_point_rate_theta(p, foot, bend)
        if sigma < 0.0:
            continue
        for k in range(3):
            total += node_out[node, ContactOut.FX + k] * rate[k] + node_out[node, ContactOut.MX + k] * spin[k]
    return total
