"""The tube's centre line in 3-D, packed for the compiled closest-point kernel of the spatial model.

`closest_point_3d_kernel` finds, for a point p, the closest point c of the centre line, the unit
tangent t there, the curvature vector k = d2c/ds2 (kappa times the principal normal; zero on lines)
and the arc length s of c from the entrance. What the spatial contact needs follows from those: the
radial offset d = p - c (perpendicular to t) and ds/dp = t^T / (1 - d . k).

The packed rows (`chain.pack_chain` fills them) hold each segment's own parameters, then the arc
length at its start and a box that holds it (`SegmentTail`). Segment shapes, u in [0, 1]:
line c = X + u L T; arc c = C + r (cos th E1 + sin th E2), th = u sweep (E1 from the centre to the
start, E2 the start tangent); helix c = A + r (cos th E1 + sin th E2) + pitch_c th E3; a cubic Bezier
curve through its control points.
"""

from __future__ import annotations

import math
from enum import auto

from .bezier import cubic, nearest_parameter
from .jit import kernel
from .layout import Indices
from .segments import SegmentKind


class LinePar3(Indices):
    """A line: start point (m), unit direction, length (m)."""

    X = auto()
    Y = auto()
    Z = auto()
    TX = auto()
    TY = auto()
    TZ = auto()
    LENGTH = auto()


class ArcPar3(Indices):
    """An arc: centre (m), radius (m), unit E1 (centre to start point) and E2 (start tangent),
    swept angle (rad, > 0)."""

    CX = auto()
    CY = auto()
    CZ = auto()
    RADIUS = auto()
    E1X = auto()
    E1Y = auto()
    E1Z = auto()
    E2X = auto()
    E2Y = auto()
    E2Z = auto()
    SWEEP = auto()


class HelixPar3(Indices):
    """A helix: a point A on its axis (m), the orthonormal E1, E2 (radial at th = 0 and 90 deg)
    and E3 (the axis), radius (m), rise per radian pitch_c = pitch / (2 pi) (m), swept angle
    (rad, > 0)."""

    AX = auto()
    AY = auto()
    AZ = auto()
    E1X = auto()
    E1Y = auto()
    E1Z = auto()
    E2X = auto()
    E2Y = auto()
    E2Z = auto()
    E3X = auto()
    E3Y = auto()
    E3Z = auto()
    RADIUS = auto()
    PITCH_C = auto()
    SWEEP = auto()


class BezierPar3(Indices):
    """A cubic Bezier curve: control points P1..P4 (m), x, y, z of each."""

    P1X = auto()
    P1Y = auto()
    P1Z = auto()
    P2X = auto()
    P2Y = auto()
    P2Z = auto()
    P3X = auto()
    P3Y = auto()
    P3Z = auto()
    P4X = auto()
    P4Y = auto()
    P4Z = auto()


class SegmentTail(Indices):
    """The last columns of every packed row: arc length (m) at the segment's start, and a box (m)
    that holds the segment."""

    S0 = auto()
    X_MIN = auto()
    X_MAX = auto()
    Y_MIN = auto()
    Y_MAX = auto()
    Z_MIN = auto()
    Z_MAX = auto()


#: Columns of the packed 3-D table: room for the longest layout, then the tail.
TAIL = max(len(LinePar3), len(ArcPar3), len(HelixPar3), len(BezierPar3))
SEGMENT_PARAMS_3D = TAIL + len(SegmentTail)


class Closest3d(Indices):
    """What `closest_point_3d_kernel` writes: closest point c (m), unit tangent t, curvature vector
    k = d2c/ds2 (1/m), arc length s (m) from the entrance, the segment's index and parameter u."""

    CX = auto()
    CY = auto()
    CZ = auto()
    TX = auto()
    TY = auto()
    TZ = auto()
    KX = auto()
    KY = auto()
    KZ = auto()
    S = auto()
    SEGMENT = auto()
    U = auto()


CLOSEST_3D = len(Closest3d)
#: Margin of the box bound, relative to the coordinates' size (as tube._BOUND_MARGIN).
_BOUND_MARGIN = 1e-12
#: 8-point Gauss-Legendre nodes on [-1, 1] and weights, for the arc length of a Bezier curve.
_GAUSS_X = (-0.9602898564975363, -0.7966664774136267, -0.5255324099163290, -0.1834346424956498,
            0.1834346424956498, 0.5255324099163290, 0.7966664774136267, 0.9602898564975363)
_GAUSS_W = (0.1012285362903763, 0.2223810344533745, 0.3137066458778873, 0.3626837833783620,
            0.3626837833783620, 0.3137066458778873, 0.2223810344533745, 0.1012285362903763)
_GAUSS_PANELS = 8


@kernel
def bezier_speed(par, u):
    """|dB/du| (m) of a packed 3-D Bezier segment."""
    _, dx, _ = cubic(par[BezierPar3.P1X], par[BezierPar3.P2X], par[BezierPar3.P3X], par[BezierPar3.P4X], u)
    _, dy, _ = cubic(par[BezierPar3.P1Y], par[BezierPar3.P2Y], par[BezierPar3.P3Y], par[BezierPar3.P4Y], u)
    _, dz, _ = cubic(par[BezierPar3.P1Z], par[BezierPar3.P2Z], par[BezierPar3.P3Z], par[BezierPar3.P4Z], u)
    return math.sqrt(dx * dx + dy * dy + dz * dz)


@kernel
def bezier_length(par, u):
    """Arc length (m) of a packed 3-D Bezier segment from 0 to u: composite Gauss-Legendre, 8 panels
    of 8 points (exact in its derivative, the speed, up to the quadrature's ~1e-13 relative error)."""
    total = 0.0
    width = u / _GAUSS_PANELS
    for panel in range(_GAUSS_PANELS):
        mid = (panel + 0.5) * width
        for j in range(8):
            total += _GAUSS_W[j] * bezier_speed(par, mid + 0.5 * width * _GAUSS_X[j])
    return 0.5 * width * total


@kernel
def _box_gap_squared(par, px, py, pz):
    """A lower bound on the squared distance (m^2) from the point to the segment: to its box,
    less a margin over round-off; 0 inside the box."""
    x_min, x_max = par[TAIL + SegmentTail.X_MIN], par[TAIL + SegmentTail.X_MAX]
    y_min, y_max = par[TAIL + SegmentTail.Y_MIN], par[TAIL + SegmentTail.Y_MAX]
    z_min, z_max = par[TAIL + SegmentTail.Z_MIN], par[TAIL + SegmentTail.Z_MAX]
    dx = max(x_min - px, 0.0, px - x_max)
    dy = max(y_min - py, 0.0, py - y_max)
    dz = max(z_min - pz, 0.0, pz - z_max)
    gap = math.sqrt(dx * dx + dy * dy + dz * dz) - _BOUND_MARGIN * (
        abs(x_min) + abs(x_max) + abs(y_min) + abs(y_max) + abs(z_min) + abs(z_max) + abs(px) + abs(py) + abs(pz))
    return gap * gap if gap > 0.0 else 0.0


@kernel
def _line_nearest(par, px, py, pz):
    length = par[LinePar3.LENGTH]
    x0, y0, z0 = par[LinePar3.X], par[LinePar3.Y], par[LinePar3.Z]
    tx, ty, tz = par[LinePar3.TX], par[LinePar3.TY], par[LinePar3.TZ]
    t = min(max((px - x0) * tx + (py - y0) * ty + (pz - z0) * tz, 0.0), length)
    return t / length, (x0 + t * tx - px) ** 2 + (y0 + t * ty - py) ** 2 + (z0 + t * tz - pz) ** 2


@kernel
def _arc_distance2(par, theta, px, py, pz):
    r, cos_t, sin_t = par[ArcPar3.RADIUS], math.cos(theta), math.sin(theta)
    x = par[ArcPar3.CX] + r * (cos_t * par[ArcPar3.E1X] + sin_t * par[ArcPar3.E2X])
    y = par[ArcPar3.CY] + r * (cos_t * par[ArcPar3.E1Y] + sin_t * par[ArcPar3.E2Y])
    z = par[ArcPar3.CZ] + r * (cos_t * par[ArcPar3.E1Z] + sin_t * par[ArcPar3.E2Z])
    return (x - px) ** 2 + (y - py) ** 2 + (z - pz) ** 2


@kernel
def _arc_nearest(par, px, py, pz):
    """u of the nearest point: the angle of the point's projection on the arc's plane if the arc
    reaches it, else the nearer end."""
    qx, qy, qz = px - par[ArcPar3.CX], py - par[ArcPar3.CY], pz - par[ArcPar3.CZ]
    q1 = qx * par[ArcPar3.E1X] + qy * par[ArcPar3.E1Y] + qz * par[ArcPar3.E1Z]
    q2 = qx * par[ArcPar3.E2X] + qy * par[ArcPar3.E2Y] + qz * par[ArcPar3.E2Z]
    sweep = par[ArcPar3.SWEEP]
    theta = math.atan2(q2, q1)
    if theta < 0.0:
        theta += 2.0 * math.pi
    if theta <= sweep:
        return theta / sweep, _arc_distance2(par, theta, px, py, pz)
    start, end = _arc_distance2(par, 0.0, px, py, pz), _arc_distance2(par, sweep, px, py, pz)
    return (0.0, start) if start <= end else (1.0, end)


@kernel
def _helix_local(par, px, py, pz):
    """The point in the helix's frame: components along E1, E2, E3 from A (m)."""
    qx, qy, qz = px - par[HelixPar3.AX], py - par[HelixPar3.AY], pz - par[HelixPar3.AZ]
    q1 = qx * par[HelixPar3.E1X] + qy * par[HelixPar3.E1Y] + qz * par[HelixPar3.E1Z]
    q2 = qx * par[HelixPar3.E2X] + qy * par[HelixPar3.E2Y] + qz * par[HelixPar3.E2Z]
    q3 = qx * par[HelixPar3.E3X] + qy * par[HelixPar3.E3Y] + qz * par[HelixPar3.E3Z]
    return q1, q2, q3


@kernel
def _helix_distance2(r, c, q1, q2, q3, theta):
    return (r * math.cos(theta) - q1) ** 2 + (r * math.sin(theta) - q2) ** 2 + (c * theta - q3) ** 2


@kernel
def _helix_slope(r_rho, c, q3, alpha, theta):
    """Half the derivative of the squared distance in theta: c (c theta - q3) + r rho sin(theta - alpha)."""
    return c * (c * theta - q3) + r_rho * math.sin(theta - alpha)


@kernel
def _helix_root(r_rho, c, q3, alpha, a, b):
    """The zero of the (increasing) slope in [a, b]: Newton safeguarded by bisection."""
    theta = 0.5 * (a + b)
    for _ in range(60):
        g = _helix_slope(r_rho, c, q3, alpha, theta)
        if g == 0.0:
            break
        if g < 0.0:
            a = theta
        else:
            b = theta
        step = theta - g / (c * c + r_rho * math.cos(theta - alpha))
        if abs(step - theta) < 1e-15 * (1.0 + abs(theta)):
            return step
        theta = step if a < step < b else 0.5 * (a + b)
    return theta


@kernel
def _helix_nearest(par, px, py, pz):
    """u of the nearest point. The squared distance f(th) has slope 2 g(th), g = c (c th - q3) +
    r rho sin(th - alpha); g is monotone between its critical points (cos(th - alpha) = -c^2 /
    (r rho)), so each such interval holds at most one minimum. Only th with |c th - q3| below the
    best distance so far can do better: the intervals are searched in that window."""
    r, c, sweep = par[HelixPar3.RADIUS], par[HelixPar3.PITCH_C], par[HelixPar3.SWEEP]
    q1, q2, q3 = _helix_local(par, px, py, pz)
    r_rho = r * math.hypot(q1, q2)
    alpha = math.atan2(q2, q1)
    best, best_d2 = 0.0, _helix_distance2(r, c, q1, q2, q3, 0.0)
    end_d2 = _helix_distance2(r, c, q1, q2, q3, sweep)
    if end_d2 < best_d2:
        best, best_d2 = sweep, end_d2
    level = q3 / c
    guess = min(max(alpha + 2.0 * math.pi * round((level - alpha) / (2.0 * math.pi)), 0.0), sweep)
    guess_d2 = _helix_distance2(r, c, q1, q2, q3, guess)
    if guess_d2 < best_d2:
        best, best_d2 = guess, guess_d2
    half = math.sqrt(best_d2) / abs(c)
    lo, hi = max(level - half, 0.0), min(level + half, sweep)
    beta = math.acos(-c * c / r_rho) if r_rho > c * c else -1.0
    a = lo
    g_a = _helix_slope(r_rho, c, q3, alpha, a)
    while a < hi:
        b = hi
        if beta > 0.0:
            x = (a - alpha) % (2.0 * math.pi)
            if x < beta:
                step = beta - x
            elif x < 2.0 * math.pi - beta:
                step = 2.0 * math.pi - beta - x
            else:
                step = 2.0 * math.pi - x + beta
            b = min(a + max(step, 1e-12 * (1.0 + abs(a))), hi)
        g_b = _helix_slope(r_rho, c, q3, alpha, b)
        if g_a < 0.0 <= g_b:
            theta = b if g_b == 0.0 else _helix_root(r_rho, c, q3, alpha, a, b)
            d2 = _helix_distance2(r, c, q1, q2, q3, theta)
            if d2 < best_d2:
                best, best_d2 = theta, d2
        a, g_a = b, g_b
    return best / sweep, best_d2


@kernel
def _nearest(kind, par, px, py, pz, coeffs):
    """(u, squared distance) of the segment's point nearest to p."""
    if kind == SegmentKind.LINE:
        return _line_nearest(par, px, py, pz)
    if kind == SegmentKind.ARC:
        return _arc_nearest(par, px, py, pz)
    if kind == SegmentKind.HELIX:
        return _helix_nearest(par, px, py, pz)
    u = nearest_parameter(par[BezierPar3.P1X], par[BezierPar3.P1Y], par[BezierPar3.P1Z],
                          par[BezierPar3.P2X], par[BezierPar3.P2Y], par[BezierPar3.P2Z],
                          par[BezierPar3.P3X], par[BezierPar3.P3Y], par[BezierPar3.P3Z],
                          par[BezierPar3.P4X], par[BezierPar3.P4Y], par[BezierPar3.P4Z], px, py, pz, coeffs)
    x, _, _ = cubic(par[BezierPar3.P1X], par[BezierPar3.P2X], par[BezierPar3.P3X], par[BezierPar3.P4X], u)
    y, _, _ = cubic(par[BezierPar3.P1Y], par[BezierPar3.P2Y], par[BezierPar3.P3Y], par[BezierPar3.P4Y], u)
    z, _, _ = cubic(par[BezierPar3.P1Z], par[BezierPar3.P2Z], par[BezierPar3.P3Z], par[BezierPar3.P4Z], u)
    return u, (x - px) ** 2 + (y - py) ** 2 + (z - pz) ** 2


@kernel
def _write3(out, slot, x, y, z):
    out[slot], out[slot + 1], out[slot + 2] = x, y, z


@kernel
def segment_frame(kind, par, u, out):
    """Write point, unit tangent, curvature vector and arc length at parameter u of one packed
    segment into out (Closest3d slots CX..S)."""
    s0 = par[TAIL + SegmentTail.S0]
    if kind == SegmentKind.LINE:
        t = u * par[LinePar3.LENGTH]
        tx, ty, tz = par[LinePar3.TX], par[LinePar3.TY], par[LinePar3.TZ]
        _write3(out, Closest3d.CX, par[LinePar3.X] + t * tx, par[LinePar3.Y] + t * ty, par[LinePar3.Z] + t * tz)
        _write3(out, Closest3d.TX, tx, ty, tz)
        _write3(out, Closest3d.KX, 0.0, 0.0, 0.0)
        out[Closest3d.S] = s0 + t
    elif kind == SegmentKind.ARC:
        r, theta = par[ArcPar3.RADIUS], u * par[ArcPar3.SWEEP]
        ct, st = math.cos(theta), math.sin(theta)
        e1x, e1y, e1z, e2x, e2y, e2z = (par[ArcPar3.E1X], par[ArcPar3.E1Y], par[ArcPar3.E1Z],
                                        par[ArcPar3.E2X], par[ArcPar3.E2Y], par[ArcPar3.E2Z])
        rx, ry, rz = ct * e1x + st * e2x, ct * e1y + st * e2y, ct * e1z + st * e2z
        _write3(out, Closest3d.CX, par[ArcPar3.CX] + r * rx, par[ArcPar3.CY] + r * ry, par[ArcPar3.CZ] + r * rz)
        _write3(out, Closest3d.TX, ct * e2x - st * e1x, ct * e2y - st * e1y, ct * e2z - st * e1z)
        _write3(out, Closest3d.KX, -rx / r, -ry / r, -rz / r)
        out[Closest3d.S] = s0 + r * theta
    elif kind == SegmentKind.HELIX:
        r, c, theta = par[HelixPar3.RADIUS], par[HelixPar3.PITCH_C], u * par[HelixPar3.SWEEP]
        ct, st = math.cos(theta), math.sin(theta)
        e1x, e1y, e1z, e2x, e2y, e2z = (par[HelixPar3.E1X], par[HelixPar3.E1Y], par[HelixPar3.E1Z],
                                        par[HelixPar3.E2X], par[HelixPar3.E2Y], par[HelixPar3.E2Z])
        e3x, e3y, e3z = par[HelixPar3.E3X], par[HelixPar3.E3Y], par[HelixPar3.E3Z]
        rx, ry, rz = ct * e1x + st * e2x, ct * e1y + st * e2y, ct * e1z + st * e2z
        _write3(out, Closest3d.CX, par[HelixPar3.AX] + r * rx + c * theta * e3x,
                par[HelixPar3.AY] + r * ry + c * theta * e3y, par[HelixPar3.AZ] + r * rz + c * theta * e3z)
        speed = math.sqrt(r * r + c * c)
        _write3(out, Closest3d.TX, (r * (ct * e2x - st * e1x) + c * e3x) / speed,
                (r * (ct * e2y - st * e1y) + c * e3y) / speed, (r * (ct * e2z - st * e1z) + c * e3z) / speed)
        kappa = r / (speed * speed)
        _write3(out, Closest3d.KX, -kappa * rx, -kappa * ry, -kappa * rz)
        out[Closest3d.S] = s0 + speed * theta
    else:
        x, dx, ddx = cubic(par[BezierPar3.P1X], par[BezierPar3.P2X], par[BezierPar3.P3X], par[BezierPar3.P4X], u)
        y, dy, ddy = cubic(par[BezierPar3.P1Y], par[BezierPar3.P2Y], par[BezierPar3.P3Y], par[BezierPar3.P4Y], u)
        z, dz, ddz = cubic(par[BezierPar3.P1Z], par[BezierPar3.P2Z], par[BezierPar3.P3Z], par[BezierPar3.P4Z], u)
        speed2 = dx * dx + dy * dy + dz * dz
        speed = math.sqrt(speed2)
        tx, ty, tz = dx / speed, dy / speed, dz / speed
        along = ddx * tx + ddy * ty + ddz * tz
        _write3(out, Closest3d.CX, x, y, z)
        _write3(out, Closest3d.TX, tx, ty, tz)
        _write3(out, Closest3d.KX, (ddx - along * tx) / speed2, (ddy - along * ty) / speed2,
                (ddz - along * tz) / speed2)
        out[Closest3d.S] = s0 + bezier_length(par, u)


@kernel
def closest_point_3d_kernel(px, py, pz, seg_type, seg_par, coeffs, out):
    """The closest centre-line point to (px, py, pz) (m, tube frame): writes c, t, k, s, segment
    and u into out (`Closest3d`, CLOSEST_3D floats) and returns inside. coeffs: scratch of
    QUINTIC_COEFFS for the Bezier quintic.

    As the planar kernel: behind the entrance the centre line continues straight along the entry
    tangent (inside, s < 0); beyond the exit there is no wall (inside is False) and c lies on the
    straight continuation of the exit tangent (s > length). On both continuations k = 0, so
    p - c is perpendicular to t everywhere.
    """
    best_d2 = math.inf
    best_seg, best_u = 0, 0.0
    for i in range(seg_type.shape[0]):
        par = seg_par[i]
        if _box_gap_squared(par, px, py, pz) >= best_d2:
            continue  # it would lose the comparison below
        u, d2 = _nearest(seg_type[i], par, px, py, pz, coeffs)
        if d2 < best_d2:
            best_d2, best_seg, best_u = d2, i, u
    segment_frame(seg_type[best_seg], seg_par[best_seg], best_u, out)
    out[Closest3d.SEGMENT], out[Closest3d.U] = best_seg, best_u
    tx, ty, tz = out[Closest3d.TX], out[Closest3d.TY], out[Closest3d.TZ]
    along = (px - out[Closest3d.CX]) * tx + (py - out[Closest3d.CY]) * ty + (pz - out[Closest3d.CZ]) * tz
    before = best_seg == 0 and best_u == 0.0 and along < 0.0
    beyond = best_seg == seg_type.shape[0] - 1 and best_u == 1.0 and along > 0.0
    if before or beyond:
        _write3(out, Closest3d.CX, out[Closest3d.CX] + along * tx, out[Closest3d.CY] + along * ty,
                out[Closest3d.CZ] + along * tz)
        _write3(out, Closest3d.KX, 0.0, 0.0, 0.0)
        out[Closest3d.S] += along
    return not beyond


@kernel
def closest_points_3d(points, seg_type, seg_par, coeffs, out):
    """out[i] (CLOSEST_3D) for each of the points (n, 3); returns nothing (inside is not kept)."""
    for i in range(points.shape[0]):
        closest_point_3d_kernel(points[i, 0], points[i, 1], points[i, 2], seg_type, seg_par, coeffs, out[i])
