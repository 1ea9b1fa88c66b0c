"""Where a point is relative to the tube's centre line in 3-D: closest point, tangent, curvature.

**(interim)** A planar tube (physics/tube.py) whose plane is the XY plane turned about X by
plane_deg (0: the XY plane; 90: bending toward +Z): the 3-D closest point of a curve in a plane that
holds the X axis is the planar closest point of the point's projection into that plane. The general
3-D tube kernel replaces this function (same outputs).
"""

from __future__ import annotations

from enum import auto

from ..jit import kernel
from ..layout import Indices
from ..tube import closest_point_kernel


class Foot(Indices):
    """Entries of the foot table a tube query fills: closest point c (m), unit tangent t and
    curvature vector k = dt/ds (1/m), tube frame."""

    CX = auto()
    CY = auto()
    CZ = auto()
    TX = auto()
    TY = auto()
    TZ = auto()
    KX = auto()
    KY = auto()
    KZ = auto()


N_FOOT = len(Foot)


@kernel
def tube_frame(px, py, pz, seg_type, seg_par, plane_cos, plane_sin, quintic, foot):
    """Fill foot (Foot) for the point (px, py, pz) (m); returns whether the point is inside the
    tube (False beyond the exit). plane_cos, plane_sin: of the plane's turn about X."""
    # The point in the plane's coordinates (x, u along the plane's second axis).
    u = plane_cos * py + plane_sin * pz
    inside, cx, cu, tx, tu, kappa, _, _ = closest_point_kernel(px, u, seg_type, seg_par, quintic)
    foot[Foot.CX], foot[Foot.CY], foot[Foot.CZ] = cx, plane_cos * cu, plane_sin * cu
    foot[Foot.TX], foot[Foot.TY], foot[Foot.TZ] = tx, plane_cos * tu, plane_sin * tu
    # The planar curvature turns the tangent toward its left normal (-tu, tx) in the plane.
    foot[Foot.KX], foot[Foot.KY], foot[Foot.KZ] = -kappa * tu, plane_cos * kappa * tx, plane_sin * kappa * tx
    return inside
