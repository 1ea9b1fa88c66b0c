"""The rigid tube: a tangent-continuous chain of lines, arcs and cubic Bezier curves (MODEL.md §3).

The chain starts at the tube entrance O = (0, 0) heading along +X (the tube frame of MODEL.md §1).
Lines and arcs continue from the end of the previous segment; a Bezier segment is given by its four
control points in the tube frame and must start where the chain is, along its tangent.

The closest point on the centre line is computed by a compiled kernel (`closest_point_kernel`) that
the contact assembly calls for every node in every Newton iteration.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import auto
from typing import Sequence

import numpy as np
from .bezier import QUINTIC_COEFFS, cubic, nearest_parameter
from .jit import inline_kernel, kernel
from .centre_line import TAIL, SegmentTail
from .chain import CentreLine, ClosestPoint3d
from .layout import Indices
from .segments import Arc, BendingSection, Helix, Line, Segment, SegmentKind, TubeError, planar_violation, segment_name
from .segments import Bezier as Bezier  # re-exported: the segments are imported from here


class LinePar(Indices):
    """Packed parameters of a line: start point (m), unit direction, length (m)."""

    X = auto()
    Y = auto()
    TX = auto()
    TY = auto()
    LENGTH = auto()


class ArcPar(Indices):
    """Packed parameters of an arc: centre (m), radius (m), angle of the radius to the start
    point and swept angle (rad, > 0 turning left); then, derived from those by `_arc_frame` at
    u = 0 and u = 1, the end points (m) and unit tangents there, so that the closest-point
    kernel need not recompute them for every point outside the arc's angular range."""

    CX = auto()
    CY = auto()
    RADIUS = auto()
    START = auto()
    SWEEP = auto()
    P0X = auto()
    P0Y = auto()
    T0X = auto()
    T0Y = auto()
    P1X = auto()
    P1Y = auto()
    T1X = auto()
    T1Y = auto()


class BezierPar(Indices):
    """Packed parameters of a cubic Bezier curve: control points P1..P4 (m), x then y of each
    (the order of the (4, 2) point array ravelled)."""

    P1X = auto()
    P1Y = auto()
    P2X = auto()
    P2Y = auto()
    P3X = auto()
    P3Y = auto()
    P4X = auto()
    P4Y = auto()


class SegmentBox(Indices):
    """The last columns of every row of the packed segment table, after the segment's own
    parameters: a box (m) that holds the segment (for a Bezier curve the box of its control
    points, whose convex hull holds the curve)."""

    X_MIN = auto()
    X_MAX = auto()
    Y_MIN = auto()
    Y_MAX = auto()


#: Columns of the packed segment-parameter table: room for the longest layout, then the box.
_BOX = max(len(LinePar), len(ArcPar), len(BezierPar))
SEGMENT_PARAMS = _BOX + len(SegmentBox)


#: Margin of the closest-point kernel's distance bounds (`_cannot_be_closer`), relative to the size
#: of the coordinates: far above their round-off (about 1e-16 of it), far below any clearance.
_BOUND_MARGIN = 1e-12


@dataclass(frozen=True)
class ClosestPoint:
    """The foot of the perpendicular from a point to the centre line, in the tube frame.

    inside: False before the entrance or beyond the exit (no wall there);
    point_m: closest point P_c; tangent: unit e_t (direction of travel along the tube);
    normal: outward unit e_n = (P0 - P_c)/|P0 - P_c| (the left normal where the offset is 0);
    offset_m: radial offset x_n = |P0 - P_c|; curvature_1_m: signed, positive turning left;
    arc_length_m: distance of P_c along the centre line from the entrance (< 0 behind it).
    """

    inside: bool
    point_m: np.ndarray
    tangent: np.ndarray
    normal: np.ndarray
    offset_m: float
    curvature_1_m: float
    arc_length_m: float


def _rot(angle_rad: float) -> np.ndarray:
    return np.array([math.cos(angle_rad), math.sin(angle_rad)])


class Tube:
    """A validated centre line with the clearance offsets a < b (m) of MODEL.md §4.

    Raises TubeError, naming the segment, if the chain is not tangent-continuous, if a radius of
    curvature is not larger than the outer offset b (the closest point would not be unique) or if
    a helix's turns are closer than the outer diameter 2 b (its channel would overlap itself).

    Every tube has the 3-D centre line of the spatial model (`segment_types_3d`,
    `segment_params_3d`, the `*_3d` queries; `chain`). A planar one (`planar`: all of it in
    z = 0, see `segments.planar_violation`) also has the planar packing and queries of the planar
    model, unchanged; for any other they raise the TubeError of `require_planar`.
    """

    def __init__(self, segments: Sequence[Segment], inner_offset_m: float, outer_offset_m: float):
        if not segments:
            raise TubeError("tube: at least one segment is needed")
        if not 0.0 < inner_offset_m < outer_offset_m:
            raise TubeError(
                f"tube: offsets must satisfy 0 < a < b, got a = {inner_offset_m} m, b = {outer_offset_m} m"
            )
        self.segments = tuple(segments)
        self.inner_offset_m = float(inner_offset_m)
        self.outer_offset_m = float(outer_offset_m)
        self.chain = CentreLine(self.segments)
        self.segment_types_3d, self.segment_params_3d = self.chain.segment_types, self.chain.segment_params
        self._not_planar = next((f"{segment_name(i, seg)}: {why}" for i, seg in enumerate(self.segments)
                                 if (why := planar_violation(seg))), "")
        self.planar = not self._not_planar
        if self.planar:
            self._segment_types, self._segment_params = self._pack()
            self._arc_table = self._build_arc_length_table()
            self.length_m = float(self._arc_table[0][-1])
            self._arc_length_tables = self._split_arc_length_table()
        else:
            self.length_m = self.chain.length_m
        self.min_radius_of_curvature_m = self._check_curvature()

    def bent(self, bending: BendingSection, angle_rad: float, plane_rad: float | None = None) -> Tube:
        """This tube with its bending section at angle_rad and plane_rad (rad; None: the
        section's configured plane), the same clearance offsets."""
        return Tube(bending.segments_at(self.segments, angle_rad, plane_rad), self.inner_offset_m, self.outer_offset_m)

    @property
    def segment_lengths_m(self) -> np.ndarray:
        """The length (m) of each segment along the centre line."""
        starts = self.chain.segment_params[:, TAIL + SegmentTail.S0]
        return np.diff(np.append(starts, self.chain.length_m))

    def require_planar(self) -> None:
        """TubeError naming the first segment that leaves the XY plane, if one does."""
        if self._not_planar:
            raise TubeError(f"{self._not_planar}: the planar model needs a centre line in the XY plane (z = 0)")

    @property
    def segment_types(self) -> np.ndarray:
        """Segment type codes of the planar packing (int64, (n,))."""
        self.require_planar()
        return self._segment_types

    @property
    def segment_params(self) -> np.ndarray:
        """The planar packed segment table (n, SEGMENT_PARAMS)."""
        self.require_planar()
        return self._segment_params

    # -- construction ------------------------------------------------------------------------

    def _pack(self) -> tuple[np.ndarray, np.ndarray]:
        """The planar packing (the chain was validated by `CentreLine`)."""
        return pack_planar(self.segments)

    def _build_arc_length_table(self, samples_per_segment: int = 2001):
        """Cumulative arc length against (segment, parameter), for poses along the centre line."""
        lengths, segs, params = [0.0], [0], [0.0]
        total = 0.0
        for index in range(len(self.segments)):
            u = np.linspace(0.0, 1.0, samples_per_segment)
            points = np.array([_segment_point(self.segment_types[index], self.segment_params[index], t) for t in u])
            steps = np.linalg.norm(np.diff(points, axis=0), axis=1)
            cumulative = total + np.cumsum(steps)
            lengths.extend(cumulative.tolist())
            segs.extend([index] * (samples_per_segment - 1))
            params.extend(u[1:].tolist())
            total = float(cumulative[-1])
        return np.array(lengths), np.array(segs), np.array(params)

    def _split_arc_length_table(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The arc length table of each segment, packed (see `arc_length_tables`), once, since
        finding a segment's rows in the whole table costs most of an arc length query."""
        lengths, segs, params = self._arc_table
        starts, us, arcs = [0], [], []
        for segment in range(len(self.segments)):
            rows = np.flatnonzero(segs == segment)
            us.append(np.concatenate([[0.0], params[rows]]))
            arcs.append(lengths[np.concatenate([[rows[0] - 1], rows])])
            starts.append(starts[-1] + len(rows) + 1)
        return np.array(starts, dtype=np.int64), np.concatenate(us), np.concatenate(arcs)

    def arc_length_tables(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The arc length along the centre line as a function of each segment's parameter u, as
        `foot_arc_length` takes it: (starts, u, arc length m), segment k's rows starts[k] to
        starts[k + 1] (exclusive), u from 0 to 1."""
        return self._arc_length_tables

    def _check_curvature(self) -> float:
        smallest = math.inf
        for index, segment in enumerate(self.segments):
            kappa = self.chain.max_curvature_1_m(index)
            radius = math.inf if kappa == 0.0 else 1.0 / kappa
            if radius <= self.outer_offset_m:
                raise TubeError(
                    f"{segment_name(index, segment)}: minimum radius of curvature "
                    f"{radius:.4g} m is not larger than the outer offset b = {self.outer_offset_m:.4g} m, "
                    "so the closest point on the centre line would not be unique"
                )
            if isinstance(segment, Helix) and not abs(segment.pitch_m) > 2.0 * self.outer_offset_m:
                raise TubeError(f"{segment_name(index, segment)}: pitch_m = {segment.pitch_m:g} must exceed the outer "
                                f"diameter 2 b = {2.0 * self.outer_offset_m:.4g} m, or its turns overlap")
            smallest = min(smallest, radius)
        return smallest

    # -- queries ---------------------------------------------------------------------------

    def closest_point(self, point_m: Sequence[float]) -> ClosestPoint:
        """The closest point on the centre line to a point (x, y) in the tube frame (m)."""
        px, py = float(point_m[0]), float(point_m[1])
        inside, cx, cy, tx, ty, kappa, seg, u = closest_point_kernel(
            px, py, self.segment_types, self.segment_params, np.empty(QUINTIC_COEFFS)
        )
        offset = math.hypot(px - cx, py - cy)
        normal = np.array([px - cx, py - cy]) / offset if offset > 0.0 else np.array([-ty, tx])
        return ClosestPoint(bool(inside), np.array([cx, cy]), np.array([tx, ty]), normal, offset, kappa,
                            foot_arc_length(seg, u, (px - cx) * tx + (py - cy) * ty, len(self.segments) - 1,
                                            *self._arc_length_tables))

    def arc_lengths(self, points_m: np.ndarray) -> np.ndarray:
        """Arc length (m) along the centre line of the closest point to each of (n, 2) points."""
        points = np.ascontiguousarray(points_m, dtype=float).reshape(-1, 2)
        result = np.empty(len(points))
        _arc_lengths(points, self.segment_types, self.segment_params, np.empty(QUINTIC_COEFFS),
                     *self._arc_length_tables, result)
        return result

    def pose_at(self, arc_length_m: float) -> tuple[np.ndarray, float]:
        """Point (m) and heading (rad) at a distance along the centre line; before the entrance
        (s < 0) the line is extended along -X, beyond the exit along the exit tangent."""
        self.require_planar()
        lengths, segs, params = self._arc_table
        if arc_length_m <= 0.0:
            return np.array([arc_length_m, 0.0]), 0.0
        if arc_length_m >= self.length_m:
            end = len(self.segments) - 1
            point, tangent = segment_point_tangent(self.segment_types[end], self.segment_params[end], 1.0)
            return point + (arc_length_m - self.length_m) * tangent, math.atan2(tangent[1], tangent[0])
        j = int(np.searchsorted(lengths, arc_length_m))
        fraction = (arc_length_m - lengths[j - 1]) / (lengths[j] - lengths[j - 1])
        seg = int(segs[j])
        u0 = params[j - 1] if segs[j - 1] == seg else 0.0
        u = u0 + fraction * (params[j] - u0)
        point, tangent = segment_point_tangent(self.segment_types[seg], self.segment_params[seg], u)
        return point, math.atan2(tangent[1], tangent[0])

    def centre_line(self, spacing_m: float = 1e-3) -> np.ndarray:
        """Points (n, 2) along the centre line, for plots and markers."""
        count = max(2, int(math.ceil(self.length_m / spacing_m)) + 1)
        return np.array([self.pose_at(s)[0] for s in np.linspace(0.0, self.length_m, count)])

    # -- 3-D queries (any tube; `chain.CentreLine`) -------------------------------------------------

    def closest_point_3d(self, point_m: Sequence[float]) -> ClosestPoint3d:
        """The closest point of the 3-D centre line to a point (x, y, z) in the tube frame (m)."""
        return self.chain.closest_point(point_m)

    def arc_lengths_3d(self, points_m: np.ndarray) -> np.ndarray:
        """Arc length (m) along the 3-D centre line of the closest point to each of (n, 3) points."""
        return self.chain.arc_lengths(points_m)

    def pose_at_3d(self, arc_length_m: float) -> tuple[np.ndarray, np.ndarray]:
        """Point (m, (3,)) and carried frame (3, 3), columns tangent, normal, binormal, at a distance
        along the centre line (extended straight before the entrance and beyond the exit)."""
        return self.chain.pose_at(arc_length_m)

    def centre_line_3d(self, spacing_m: float = 1e-3) -> np.ndarray:
        """Points (n, 3) along the 3-D centre line, for plots and markers."""
        return self.chain.points(spacing_m)


def _segment_extremes(kind: int, par: np.ndarray) -> np.ndarray:
    """Points (n, 2) whose box holds the packed segment: a line's ends, a Bezier curve's control
    points, an arc's ends and the points of its circle at the headings 0, 90, 180, 270 deg that it
    passes."""
    if kind == SegmentKind.LINE:
        return np.array([_segment_point(kind, par, 0.0), _segment_point(kind, par, 1.0)])
    if kind == SegmentKind.BEZIER:
        return par[BezierPar.P1X : BezierPar.P4Y + 1].reshape(4, 2)
    start, sweep = par[ArcPar.START], par[ArcPar.SWEEP]
    low, high = min(start, start + sweep), max(start, start + sweep)
    quarters = np.arange(math.ceil(low / (0.5 * math.pi)), math.floor(high / (0.5 * math.pi)) + 1) * 0.5 * math.pi
    centre = np.array([par[ArcPar.CX], par[ArcPar.CY]])
    points = [centre + par[ArcPar.RADIUS] * _rot(angle) for angle in [start, start + sweep, *quarters]]
    return np.array(points)


def _segment_point(kind: int, par: np.ndarray, u: float) -> np.ndarray:
    return segment_point_tangent(kind, par, u)[0]


def segment_point_tangent(kind: int, par: np.ndarray, u: float) -> tuple[np.ndarray, np.ndarray]:
    """Point and unit tangent at parameter u in [0, 1] of one packed segment."""
    if kind == SegmentKind.LINE:
        start = np.array([par[LinePar.X], par[LinePar.Y]])
        direction = np.array([par[LinePar.TX], par[LinePar.TY]])
        return start + u * par[LinePar.LENGTH] * direction, direction
    if kind == SegmentKind.ARC:
        centre = np.array([par[ArcPar.CX], par[ArcPar.CY]])
        angle = par[ArcPar.START] + u * par[ArcPar.SWEEP]
        turn = math.copysign(1.0, par[ArcPar.SWEEP])
        return centre + par[ArcPar.RADIUS] * _rot(angle), turn * _rot(angle + 0.5 * math.pi)
    x, y, tx, ty, _ = _bezier_frame(par, u)
    return np.array([x, y]), np.array([tx, ty])


@inline_kernel
def _bezier_frame(par, u):
    """Point, unit tangent and signed curvature of a packed Bezier segment at u."""
    x, dx, ddx = cubic(par[BezierPar.P1X], par[BezierPar.P2X], par[BezierPar.P3X], par[BezierPar.P4X], u)
    y, dy, ddy = cubic(par[BezierPar.P1Y], par[BezierPar.P2Y], par[BezierPar.P3Y], par[BezierPar.P4Y], u)
    speed = math.sqrt(dx * dx + dy * dy)
    return x, y, dx / speed, dy / speed, (dx * ddy - dy * ddx) / (speed * speed * speed)


@inline_kernel
def _arc_frame(par, u):
    """Point (m) and unit tangent (direction of travel) at parameter u of a packed arc."""
    mx, my = par[ArcPar.CX], par[ArcPar.CY]
    radius, start, sweep = par[ArcPar.RADIUS], par[ArcPar.START], par[ArcPar.SWEEP]
    turn = 1.0 if sweep > 0.0 else -1.0
    theta = start + u * sweep
    return mx + radius * math.cos(theta), my + radius * math.sin(theta), -turn * math.sin(theta), turn * math.cos(theta)


@kernel
def _bezier_closest_parameter(par, px, py, c):
    """Parameter u in [0, 1] of the nearest point of a packed planar Bezier segment (z = 0)."""
    return nearest_parameter(par[BezierPar.P1X], par[BezierPar.P1Y], 0.0, par[BezierPar.P2X], par[BezierPar.P2Y], 0.0,
                             par[BezierPar.P3X], par[BezierPar.P3Y], 0.0, par[BezierPar.P4X], par[BezierPar.P4Y], 0.0,
                             px, py, 0.0, c)


@inline_kernel
def _cannot_be_closer(kind, par, px, py, best_d2):
    """True if no point the kernel can find on this arc or Bezier segment is nearer to (px, py)
    than sqrt(best_d2), so that it cannot replace the closest point so far and its (costly)
    search is skipped: by a lower bound on the distance (to the segment's box, and for an arc to
    its circle), less a margin over round-off. Lines cost less than the test and are always
    searched."""
    if kind == SegmentKind.LINE:
        return False
    x_min, x_max = par[_BOX + SegmentBox.X_MIN], par[_BOX + SegmentBox.X_MAX]
    y_min, y_max = par[_BOX + SegmentBox.Y_MIN], par[_BOX + SegmentBox.Y_MAX]
    dx = max(x_min - px, 0.0, px - x_max)
    dy = max(y_min - py, 0.0, py - y_max)
    gap = math.sqrt(dx * dx + dy * dy)
    if kind == SegmentKind.ARC:
        mx, my = par[ArcPar.CX], par[ArcPar.CY]
        gap = max(gap, abs(math.sqrt((px - mx) ** 2 + (py - my) ** 2) - par[ArcPar.RADIUS]))
    gap -= _BOUND_MARGIN * (abs(x_min) + abs(x_max) + abs(y_min) + abs(y_max) + abs(px) + abs(py))
    return gap > 0.0 and gap * gap >= best_d2


@inline_kernel
def closest_point_kernel(px, py, seg_type, seg_par, coeffs):
    """(inside, cx, cy, tx, ty, curvature, segment, u) of the closest centre-line point to
    (px, py): segment index and parameter u in [0, 1] locate it (u < 0 or > 1 on the straight
    extensions at the ends); coeffs is a scratch array of QUINTIC_COEFFS for the Bezier quintic.

    Behind the entrance the centre line continues along the entry tangent: the instrument is
    guided from the drive to the channel. (MODEL.md §3 leaves nodes there free; that makes the
    unguided wire bow out by more than the clearance under the insertion force and re-enter the
    tube with a force jump that Newton cannot follow, so this choice is changed, see doc/physics.md.)
    Beyond the exit there is no wall: inside is False and the node is free.
    """
    if seg_type.shape[0] == 0:
        return False, px, py, 1.0, 0.0, 0.0, -1, 0.0
    best_d2 = np.inf
    bx = by = btx = bty = bk = 0.0
    at_start = at_end = False
    best_seg, best_u = 0, 0.0
    last = seg_type.shape[0] - 1
    for i in range(seg_type.shape[0]):
        par = seg_par[i]
        kind = seg_type[i]
        if _cannot_be_closer(kind, par, px, py, best_d2):
            continue  # it would lose the comparison below
        if kind == SegmentKind.LINE:
            x0, y0, tx, ty, length = par[LinePar.X], par[LinePar.Y], par[LinePar.TX], par[LinePar.TY], par[LinePar.LENGTH]
            t = (px - x0) * tx + (py - y0) * ty
            t = min(max(t, 0.0), length)
            cx, cy, kappa = x0 + t * tx, y0 + t * ty, 0.0
            u = t / length
        elif kind == SegmentKind.ARC:
            mx, my = par[ArcPar.CX], par[ArcPar.CY]
            radius, start, sweep = par[ArcPar.RADIUS], par[ArcPar.START], par[ArcPar.SWEEP]
            turn = 1.0 if sweep > 0.0 else -1.0
            angle = math.atan2(py - my, px - mx)
            travelled = ((angle - start) * turn) % (2.0 * math.pi)
            if travelled <= abs(sweep):
                u = travelled / abs(sweep)
                cx, cy, tx, ty = _arc_frame(par, u)
            elif (par[ArcPar.P0X] - px) ** 2 + (par[ArcPar.P0Y] - py) ** 2 <= (
                    par[ArcPar.P1X] - px) ** 2 + (par[ArcPar.P1Y] - py) ** 2:
                # Outside the arc's angular range: the nearer end (packed with the arc).
                u, cx, cy, tx, ty = 0.0, par[ArcPar.P0X], par[ArcPar.P0Y], par[ArcPar.T0X], par[ArcPar.T0Y]
            else:
                u, cx, cy, tx, ty = 1.0, par[ArcPar.P1X], par[ArcPar.P1Y], par[ArcPar.T1X], par[ArcPar.T1Y]
            kappa = turn / radius
        else:
            u = _bezier_closest_parameter(par, px, py, coeffs)
            cx, cy, tx, ty, kappa = _bezier_frame(par, u)
        d2 = (px - cx) ** 2 + (py - cy) ** 2
        if d2 < best_d2:
            best_d2 = d2
            bx, by, btx, bty, bk = cx, cy, tx, ty, kappa
            best_seg, best_u = i, u
            at_start = i == 0 and u == 0.0
            at_end = i == last and u == 1.0
    along = (px - bx) * btx + (py - by) * bty
    if at_start and along < 0.0:
        # Before the entrance the channel continues straight back to the drive: the entry tangent.
        return True, bx + along * btx, by + along * bty, btx, bty, 0.0, 0, along
    return not (at_end and along > 0.0), bx, by, btx, bty, bk, best_seg, best_u


@inline_kernel
def foot_arc_length(segment, u, along_m, last_segment, starts, table_u, table_arc):
    """Arc length (m) along the centre line of a closest point given as (segment, parameter u,
    distance along the tangent, m), from the tables of `Tube.arc_length_tables` interpolated as
    np.interp does; behind the entrance (segment 0, u < 0) u is that distance itself, beyond the
    exit (the last segment at u = 1) the distance along is added."""
    if segment == 0 and u < 0.0:
        return u
    first, last = starts[segment], starts[segment + 1] - 1
    if u <= table_u[first]:
        arc = table_arc[first]
    elif u >= table_u[last]:
        arc = table_arc[last]
    else:
        low, high = first, last  # table_u[low] < u < table_u[high]
        while high - low > 1:
            middle = (low + high) // 2
            if table_u[middle] <= u:
                low = middle
            else:
                high = middle
        if table_u[low] == u:
            arc = table_arc[low]
        else:
            slope = (table_arc[low + 1] - table_arc[low]) / (table_u[low + 1] - table_u[low])
            arc = slope * (u - table_u[low]) + table_arc[low]
    if segment == last_segment and u == 1.0:
        arc += max(along_m, 0.0)
    return arc


@kernel
def _arc_lengths(points, seg_type, seg_par, coeffs, starts, table_u, table_arc, out):
    """out[i] = the arc length (m) of the closest centre-line point to points[i] (foot_arc_length);
    coeffs: scratch for the Bezier quintic (QUINTIC_COEFFS)."""
    for i in range(points.shape[0]):
        _, cx, cy, tx, ty, _, segment, u = closest_point_kernel(points[i, 0], points[i, 1], seg_type, seg_par, coeffs)
        along = (points[i, 0] - cx) * tx + (points[i, 1] - cy) * ty
        out[i] = foot_arc_length(segment, u, along, seg_type.shape[0] - 1, starts, table_u, table_arc)


def pack_planar(segments: Sequence[Segment]) -> tuple[np.ndarray, np.ndarray]:
    """Segment type codes (n,) and the planar packed table (n, SEGMENT_PARAMS) of a chain in the XY
    plane (validated by the caller: `Tube`), starting at O along +X."""
    types = np.empty(len(segments), dtype=np.int64)
    params = np.zeros((len(segments), SEGMENT_PARAMS))
    position = np.zeros(2)
    heading = 0.0
    for index, segment in enumerate(segments):
        row = params[index]
        if isinstance(segment, Line):
            direction = _rot(heading)
            types[index] = SegmentKind.LINE
            row[LinePar.X], row[LinePar.Y] = position
            row[LinePar.TX], row[LinePar.TY] = direction
            row[LinePar.LENGTH] = segment.length_m
            position = position + segment.length_m * direction
        elif isinstance(segment, Arc):
            turn = math.copysign(1.0, segment.angle_rad)
            centre = position + turn * segment.radius_m * _rot(heading + 0.5 * math.pi)
            start_angle = math.atan2(position[1] - centre[1], position[0] - centre[0])
            types[index] = SegmentKind.ARC
            row[ArcPar.CX], row[ArcPar.CY] = centre
            row[ArcPar.RADIUS], row[ArcPar.START], row[ArcPar.SWEEP] = segment.radius_m, start_angle, segment.angle_rad
            row[ArcPar.P0X], row[ArcPar.P0Y], row[ArcPar.T0X], row[ArcPar.T0Y] = _arc_frame(row, 0.0)
            row[ArcPar.P1X], row[ArcPar.P1Y], row[ArcPar.T1X], row[ArcPar.T1Y] = _arc_frame(row, 1.0)
            position = centre + segment.radius_m * _rot(start_angle + segment.angle_rad)
            heading += segment.angle_rad
        else:
            points = np.array([p[:2] for p in segment.control_points_m], dtype=float)
            end_tangent = points[3] - points[2]
            types[index] = SegmentKind.BEZIER
            row[BezierPar.P1X : BezierPar.P4Y + 1] = points.ravel()
            position = points[3].copy()
            heading = math.atan2(end_tangent[1], end_tangent[0])
        row[_BOX + SegmentBox.X_MIN], row[_BOX + SegmentBox.Y_MIN] = _segment_extremes(types[index], row).min(axis=0)
        row[_BOX + SegmentBox.X_MAX], row[_BOX + SegmentBox.Y_MAX] = _segment_extremes(types[index], row).max(axis=0)
    return types, params
