"""Cubic Bezier curves for the compiled closest-point kernels (MODEL.md §3), planar and 3-D.

The planar kernels call these with z = 0: every z term then adds an exact zero, so their results
are bit-for-bit those of the planar code this was taken from.
"""

from __future__ import annotations

from .jit import inline_kernel, kernel

#: Coefficients of the Bezier closest-point quintic (degree 5), and its sign-change search intervals.
QUINTIC_COEFFS = 6
_QUINTIC_SAMPLES = 32


@inline_kernel
def cubic(p1, p2, p3, p4, u):
    """Value and first and second derivative in u of one coordinate of a cubic Bezier curve."""
    w = 1.0 - u
    value = w * w * w * p1 + 3.0 * u * w * w * p2 + 3.0 * u * u * w * p3 + u * u * u * p4
    first = 3.0 * (w * w * (p2 - p1) + 2.0 * u * w * (p3 - p2) + u * u * (p4 - p3))
    second = 6.0 * (w * (p3 - 2.0 * p2 + p1) + u * (p4 - 2.0 * p3 + p2))
    return value, first, second


@inline_kernel
def _quintic(c, u):
    return c[0] + u * (c[1] + u * (c[2] + u * (c[3] + u * (c[4] + u * c[5]))))


@inline_kernel
def _quintic_slope(c, u):
    return c[1] + u * (2.0 * c[2] + u * (3.0 * c[3] + u * (4.0 * c[4] + u * 5.0 * c[5])))


@kernel
def nearest_parameter(p1x, p1y, p1z, p2x, p2y, p2z, p3x, p3y, p3z, p4x, p4y, p4z, px, py, pz, c):
    """Parameter u in [0, 1] of the curve's point nearest to (px, py, pz): real roots of the
    quintic of MODEL.md §3 in [0, 1] (sign changes on a fine grid, refined by safeguarded Newton)
    and both ends; c is a scratch array of QUINTIC_COEFFS."""
    a1x, a1y, a1z = p1x, p1y, p1z
    a2x, a2y, a2z = -3.0 * p1x + 3.0 * p2x, -3.0 * p1y + 3.0 * p2y, -3.0 * p1z + 3.0 * p2z
    a3x, a3y = 3.0 * p1x - 6.0 * p2x + 3.0 * p3x, 3.0 * p1y - 6.0 * p2y + 3.0 * p3y
    a3z = 3.0 * p1z - 6.0 * p2z + 3.0 * p3z
    a4x = -p1x + 3.0 * p2x - 3.0 * p3x + p4x
    a4y = -p1y + 3.0 * p2y - 3.0 * p3y + p4y
    a4z = -p1z + 3.0 * p2z - 3.0 * p3z + p4z
    c[0] = a1x * a2x + a1y * a2y + a1z * a2z - (px * a2x + py * a2y + pz * a2z)
    c[1] = (2.0 * (a1x * a3x + a1y * a3y + a1z * a3z) + a2x * a2x + a2y * a2y + a2z * a2z
            - 2.0 * (px * a3x + py * a3y + pz * a3z))
    c[2] = (3.0 * (a1x * a4x + a1y * a4y + a1z * a4z) + 3.0 * (a2x * a3x + a2y * a3y + a2z * a3z)
            - 3.0 * (px * a4x + py * a4y + pz * a4z))
    c[3] = 4.0 * (a2x * a4x + a2y * a4y + a2z * a4z) + 2.0 * (a3x * a3x + a3y * a3y + a3z * a3z)
    c[4] = 5.0 * (a3x * a4x + a3y * a4y + a3z * a4z)
    c[5] = 3.0 * (a4x * a4x + a4y * a4y + a4z * a4z)

    best_u = 0.0
    best_d2 = (p1x - px) ** 2 + (p1y - py) ** 2 + (p1z - pz) ** 2
    d2_end = (p4x - px) ** 2 + (p4y - py) ** 2 + (p4z - pz) ** 2
    if d2_end < best_d2:
        best_u, best_d2 = 1.0, d2_end
    lo = 0.0
    f_lo = _quintic(c, lo)
    for j in range(1, _QUINTIC_SAMPLES + 1):
        hi = j / _QUINTIC_SAMPLES
        f_hi = _quintic(c, hi)
        root = -1.0
        if f_lo == 0.0:
            root = lo
        elif f_lo * f_hi < 0.0:
            a, b, fa = lo, hi, f_lo
            u = 0.5 * (a + b)
            for _ in range(60):
                f = _quintic(c, u)
                if f == 0.0:
                    break
                if fa * f < 0.0:
                    b = u
                else:
                    a, fa = u, f
                slope = _quintic_slope(c, u)
                step = u - f / slope if slope != 0.0 else a
                u_next = step if a < step < b else 0.5 * (a + b)
                if abs(u_next - u) < 1e-15:
                    u = u_next
                    break
                u = u_next
            root = u
        if root >= 0.0:
            x = a1x + root * (a2x + root * (a3x + root * a4x))
            y = a1y + root * (a2y + root * (a3y + root * a4y))
            z = a1z + root * (a2z + root * (a3z + root * a4z))
            d2 = (x - px) ** 2 + (y - py) ** 2 + (z - pz) ** 2
            if d2 < best_d2:
                best_u, best_d2 = root, d2
        lo, f_lo = hi, f_hi
    return best_u
