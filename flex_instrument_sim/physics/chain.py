"""The centre line chained in 3-D: validation, the packed rows of `centre_line`, and poses along it.

The chain carries a frame F = [t n b] (columns: tangent, normal, binormal; tube frame), which is
the identity at the entrance O. It is carried without twist (parallel transport, the rotation-
minimising frame) along every segment:
- line: F stays;
- arc: it bends toward m = cos(plane) n + sin(plane) b (angle > 0; < 0 toward -m) and F turns
  with it about t x m by the angle;
- helix: it curves toward m too, rising along t x m (pitch > 0); relative to the helix's Frenet
  frame the carried normal turns by -torsion per metre;
- Bezier: F is carried by the double-reflection method (Wang et al., ACM TOG 27(1), 2008) over
  `BEZIER_SAMPLES` samples, then made orthonormal again.
So in a planar chain n is the left normal and b = +Z throughout, and a following arc with plane 0
bends in the plane of the carried normal.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from .bezier import QUINTIC_COEFFS
from .centre_line import (
    CLOSEST_3D, SEGMENT_PARAMS_3D, TAIL, ArcPar3, BezierPar3, Closest3d, HelixPar3, LinePar3, SegmentTail,
    bezier_length, bezier_speed, closest_point_3d_kernel, closest_points_3d, segment_frame,
)
from .segments import Arc, Bezier, Helix, Line, Segment, SegmentKind, TubeError, segment_name

#: Samples of a Bezier segment for its carried frame, its largest curvature and poses along it.
BEZIER_SAMPLES = 2001
#: Samples per full turn of an arc or helix for its box.
_BOX_SAMPLES_PER_TURN = 256


@dataclass(frozen=True)
class ClosestPoint3d:
    """The closest point of the 3-D centre line to a point p (tube frame).

    inside: False beyond the exit (no wall there); point_m: c (3,); tangent: unit t;
    curvature_1_m: curvature vector k = d2c/ds2 (1/m); offset_m: radial offset d = p - c (m, (3,),
    perpendicular to t); arc_length_m: s of c from the entrance (< 0 behind it).
    """

    inside: bool
    point_m: np.ndarray
    tangent: np.ndarray
    curvature_1_m: np.ndarray
    offset_m: np.ndarray
    arc_length_m: float


def _rotate(axis: np.ndarray, angle_rad: float, vectors: np.ndarray) -> np.ndarray:
    """Columns of vectors (3, k) turned by angle_rad about the unit axis (Rodrigues)."""
    cos_a, sin_a = math.cos(angle_rad), math.sin(angle_rad)
    return (vectors * cos_a + np.cross(axis, vectors.T).T * sin_a
            + np.outer(axis, axis @ vectors) * (1.0 - cos_a))


def _orthonormal(tangent: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """The frame [t n b] of a tangent and a near-normal, made orthonormal."""
    t = tangent / np.linalg.norm(tangent)
    n = normal - (normal @ t) * t
    n /= np.linalg.norm(n)
    return np.column_stack([t, n, np.cross(t, n)])


def _reflect(v: np.ndarray, r: np.ndarray) -> np.ndarray:
    """r reflected in the plane normal to v (r unchanged if v = 0)."""
    vv = float(v @ v)
    return r if vv == 0.0 else r - (2.0 * float(v @ r) / vv) * v


def _double_reflection(x0, t0, n0, x1, t1) -> np.ndarray:
    """The normal at x1 (tangent t1) carried from (x0, t0, n0) by one double-reflection step."""
    v1 = x1 - x0
    return _reflect(t1 - _reflect(v1, t0), _reflect(v1, n0))


class _Frame:
    """Point, tangent, curvature vector and arc length of one packed segment at u (Python side)."""

    def __init__(self) -> None:
        self._out = np.empty(CLOSEST_3D)

    def __call__(self, kind: int, row: np.ndarray, u: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        segment_frame(kind, row, u, self._out)
        out = self._out
        return (out[Closest3d.CX:Closest3d.CZ + 1].copy(), out[Closest3d.TX:Closest3d.TZ + 1].copy(),
                out[Closest3d.KX:Closest3d.KZ + 1].copy(), float(out[Closest3d.S]))


class CentreLine:
    """A validated chain of segments in 3-D, packed for `closest_point_3d_kernel`.

    Raises TubeError naming the segment for a bad length, radius, angle, pitch or number of turns,
    and for a Bezier curve that does not start where the chain is, along its tangent.
    """

    def __init__(self, segments: Sequence[Segment]):
        self.segments = tuple(segments)
        count = len(segments)
        self.segment_types = np.empty(count, dtype=np.int64)
        self.segment_params = np.zeros((count, SEGMENT_PARAMS_3D))
        #: the carried frame [t n b] at each segment's start
        self.start_frames = np.empty((count, 3, 3))
        self._frame = _Frame()
        self._bezier_tables: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        position, frame, s0 = np.zeros(3), np.eye(3), 0.0
        for index, segment in enumerate(segments):
            row = self.segment_params[index]
            row[TAIL + SegmentTail.S0] = s0
            self.start_frames[index] = frame
            kind = self._pack(index, segment, position, frame, row)
            self.segment_types[index] = kind
            position, tangent, _, s0 = self._frame(kind, row, 1.0)
            frame = self._end_frame(index, segment, row, frame, tangent)
            self._set_box(kind, row)
        self.length_m = s0
        self.end_frame = frame

    # -- construction ------------------------------------------------------------------------

    def _pack(self, index: int, segment: Segment, position: np.ndarray, frame: np.ndarray, row: np.ndarray) -> int:
        name = segment_name(index, segment)
        t, n, b = frame.T
        if isinstance(segment, Line):
            if not segment.length_m > 0.0:
                raise TubeError(f"{name}: length_m must be > 0, got {segment.length_m}")
            row[LinePar3.X:LinePar3.Z + 1], row[LinePar3.TX:LinePar3.TZ + 1] = position, t
            row[LinePar3.LENGTH] = segment.length_m
            return SegmentKind.LINE
        if isinstance(segment, (Arc, Helix)):
            if not segment.radius_m > 0.0:
                raise TubeError(f"{name}: radius_m must be > 0, got {segment.radius_m}")
            toward = math.cos(segment.plane_rad) * n + math.sin(segment.plane_rad) * b
        if isinstance(segment, Arc):
            if not 0.0 < abs(segment.angle_rad) < 2.0 * math.pi:
                raise TubeError(f"{name}: angle must be non-zero and less than a full turn, got {segment.angle_rad} rad")
            inward = math.copysign(1.0, segment.angle_rad) * toward
            row[ArcPar3.CX:ArcPar3.CZ + 1] = position + segment.radius_m * inward
            row[ArcPar3.RADIUS], row[ArcPar3.SWEEP] = segment.radius_m, abs(segment.angle_rad)
            row[ArcPar3.E1X:ArcPar3.E1Z + 1], row[ArcPar3.E2X:ArcPar3.E2Z + 1] = -inward, t
            return SegmentKind.ARC
        if isinstance(segment, Helix):
            if not segment.pitch_m != 0.0:
                raise TubeError(f"{name}: pitch_m must be non-zero (a flat turn is an arc), got {segment.pitch_m}")
            if not segment.turns > 0.0:
                raise TubeError(f"{name}: turns must be > 0, got {segment.turns}")
            r, c = segment.radius_m, segment.pitch_m / (2.0 * math.pi)
            speed, side = math.hypot(r, c), np.cross(t, toward)
            row[HelixPar3.AX:HelixPar3.AZ + 1] = position + r * toward
            row[HelixPar3.E1X:HelixPar3.E1Z + 1] = -toward
            row[HelixPar3.E2X:HelixPar3.E2Z + 1] = (r * t - c * side) / speed
            row[HelixPar3.E3X:HelixPar3.E3Z + 1] = (c * t + r * side) / speed
            row[HelixPar3.RADIUS], row[HelixPar3.PITCH_C] = r, c
            row[HelixPar3.SWEEP] = 2.0 * math.pi * segment.turns
            return SegmentKind.HELIX
        if isinstance(segment, Bezier):
            self._check_bezier(name, segment, position, t, row)
            return SegmentKind.BEZIER
        raise TubeError(f"tube segment {index}: unknown segment type {type(segment).__name__}")

    @staticmethod
    def _check_bezier(name: str, segment: Bezier, position: np.ndarray, tangent: np.ndarray, row: np.ndarray) -> None:
        given = segment.control_points_m
        if len(given) != 4 or any(len(p) not in (2, 3) for p in given):
            raise TubeError(f"{name}: needs four control points (x, y) or (x, y, z), got {given!r}")
        points = np.array([(*p, 0.0) if len(p) == 2 else p for p in given], dtype=float)
        gap = float(np.linalg.norm(points[0] - position))
        if gap > 1e-9:
            raise TubeError(f"{name}: P1 = {points[0].tolist()} must be the end of the previous segment "
                            f"{position.tolist()} (gap {gap:.3g} m)")
        start, end = points[1] - points[0], points[3] - points[2]
        if np.linalg.norm(start) < 1e-9 or np.linalg.norm(end) < 1e-9:
            raise TubeError(f"{name}: P2 must differ from P1 and P3 from P4 (the end tangents)")
        kink = math.atan2(float(np.linalg.norm(np.cross(start, tangent))), float(start @ tangent))
        if kink > 1e-6:
            raise TubeError(f"{name}: not tangent-continuous, P2 - P1 turns {math.degrees(kink):.4g} deg from the "
                            f"incoming tangent {np.round(tangent, 6).tolist()}")
        row[BezierPar3.P1X:BezierPar3.P4Z + 1] = points.ravel()

    def _end_frame(self, index: int, segment: Segment, row: np.ndarray, frame: np.ndarray,
                   tangent: np.ndarray) -> np.ndarray:
        if isinstance(segment, Line):
            return frame
        if isinstance(segment, Arc):
            return _orthonormal(tangent, self._arc_frame(row, frame, 1.0)[:, 1])
        if isinstance(segment, Helix):
            return self._helix_frame(row, segment.plane_rad, 1.0)
        return self._carry_along_bezier(index, row, frame)

    @staticmethod
    def _arc_frame(row: np.ndarray, start: np.ndarray, u: float) -> np.ndarray:
        axis = np.cross(row[ArcPar3.E1X:ArcPar3.E1Z + 1], row[ArcPar3.E2X:ArcPar3.E2Z + 1])
        return _rotate(axis, u * row[ArcPar3.SWEEP], start)

    def _helix_frame(self, row: np.ndarray, plane_rad: float, u: float) -> np.ndarray:
        _, tangent, curvature, _ = self._frame(SegmentKind.HELIX, row, u)
        r, c = row[HelixPar3.RADIUS], row[HelixPar3.PITCH_C]
        principal = curvature / np.linalg.norm(curvature)
        binormal = np.cross(tangent, principal)
        travelled_m = math.hypot(r, c) * u * row[HelixPar3.SWEEP]
        turned = -plane_rad - c / (r * r + c * c) * travelled_m
        return _orthonormal(tangent, math.cos(turned) * principal + math.sin(turned) * binormal)

    def _carry_along_bezier(self, index: int, row: np.ndarray, frame: np.ndarray) -> np.ndarray:
        """The carried normal at the samples of a Bezier segment (kept for poses), and the end frame."""
        us = np.linspace(0.0, 1.0, BEZIER_SAMPLES)
        samples = [self._frame(SegmentKind.BEZIER, row, u) for u in us]
        points = np.array([p for p, _, _, _ in samples])
        tangents = np.array([t for _, t, _, _ in samples])
        normals = np.empty_like(points)
        normals[0] = frame[:, 1]
        for j in range(1, len(us)):
            normals[j] = _double_reflection(points[j - 1], tangents[j - 1], normals[j - 1], points[j], tangents[j])
        self._bezier_tables[index] = (points, tangents, normals)
        return _orthonormal(tangents[-1], normals[-1])

    def _set_box(self, kind: int, row: np.ndarray) -> None:
        """A box that holds the segment: a Bezier curve's control points (their hull holds it), a
        line's ends, or samples of an arc or helix grown by the largest gap of a chord to the curve."""
        if kind == SegmentKind.BEZIER:
            points, grow = row[BezierPar3.P1X:BezierPar3.P4Z + 1].reshape(4, 3), 0.0
        elif kind == SegmentKind.LINE:
            points, grow = np.array([self._frame(kind, row, u)[0] for u in (0.0, 1.0)]), 0.0
        else:
            sweep = row[ArcPar3.SWEEP] if kind == SegmentKind.ARC else row[HelixPar3.SWEEP]
            count = max(8, int(math.ceil(sweep / (2.0 * math.pi) * _BOX_SAMPLES_PER_TURN)))
            points = np.array([self._frame(kind, row, u)[0] for u in np.linspace(0.0, 1.0, count + 1)])
            # the curve leaves a chord of length h by at most kappa h^2 / 8 (radius r >= 1 / kappa)
            radius = row[ArcPar3.RADIUS] if kind == SegmentKind.ARC else row[HelixPar3.RADIUS]
            chord = float(np.max(np.linalg.norm(np.diff(points, axis=0), axis=1)))
            grow = chord * chord / (8.0 * radius) * 1.01
        low, high = points.min(axis=0) - grow, points.max(axis=0) + grow
        for axis, (lo, hi) in enumerate(zip(low, high)):
            row[TAIL + SegmentTail.X_MIN + 2 * axis], row[TAIL + SegmentTail.X_MAX + 2 * axis] = lo, hi

    def max_curvature_1_m(self, index: int) -> float:
        """The largest curvature (1/m) of one segment (sampled for a Bezier curve)."""
        kind, row = self.segment_types[index], self.segment_params[index]
        if kind == SegmentKind.LINE:
            return 0.0
        if kind == SegmentKind.ARC:
            return 1.0 / row[ArcPar3.RADIUS]
        if kind == SegmentKind.HELIX:
            r, c = row[HelixPar3.RADIUS], row[HelixPar3.PITCH_C]
            return r / (r * r + c * c)
        return max(float(np.linalg.norm(self._frame(kind, row, u)[2])) for u in np.linspace(0.0, 1.0, BEZIER_SAMPLES))

    # -- queries ---------------------------------------------------------------------------

    def closest_point(self, point_m: Sequence[float]) -> ClosestPoint3d:
        """The closest point on the centre line to a point (x, y, z) in the tube frame (m)."""
        p = np.asarray(point_m, dtype=float).reshape(3)
        out = np.empty(CLOSEST_3D)
        inside = closest_point_3d_kernel(p[0], p[1], p[2], self.segment_types, self.segment_params,
                                         np.empty(QUINTIC_COEFFS), out)
        c = out[Closest3d.CX:Closest3d.CZ + 1]
        return ClosestPoint3d(bool(inside), c.copy(), out[Closest3d.TX:Closest3d.TZ + 1].copy(),
                              out[Closest3d.KX:Closest3d.KZ + 1].copy(), p - c, float(out[Closest3d.S]))

    def arc_lengths(self, points_m: np.ndarray) -> np.ndarray:
        """Arc length (m) along the centre line of the closest point to each of (n, 3) points."""
        points = np.ascontiguousarray(points_m, dtype=float).reshape(-1, 3)
        out = np.empty((len(points), CLOSEST_3D))
        closest_points_3d(points, self.segment_types, self.segment_params, np.empty(QUINTIC_COEFFS), out)
        return out[:, Closest3d.S].copy()

    def pose_at(self, arc_length_m: float) -> tuple[np.ndarray, np.ndarray]:
        """Point (m) and carried frame [t n b] (3, 3) at a distance along the centre line; before
        the entrance (s < 0) the line is extended along -X, beyond the exit along the exit tangent."""
        s = float(arc_length_m)
        if s <= 0.0:
            return np.array([s, 0.0, 0.0]), np.eye(3)
        last = len(self.segment_types) - 1
        if s >= self.length_m:
            end = self._frame(self.segment_types[last], self.segment_params[last], 1.0)[0]
            return end + (s - self.length_m) * self.end_frame[:, 0], self.end_frame.copy()
        starts = self.segment_params[:, TAIL + SegmentTail.S0]
        index = int(np.searchsorted(starts, s, side="right")) - 1
        kind, row, start = self.segment_types[index], self.segment_params[index], self.start_frames[index]
        u = self._parameter_at(index, s - starts[index])
        point, tangent, _, _ = self._frame(kind, row, u)
        if kind == SegmentKind.LINE:
            return point, start.copy()
        if kind == SegmentKind.ARC:
            return point, _orthonormal(tangent, self._arc_frame(row, start, u)[:, 1])
        if kind == SegmentKind.HELIX:
            return point, self._helix_frame(row, self.segments[index].plane_rad, u)
        points, tangents, normals = self._bezier_tables[index]
        j = min(int(u * (BEZIER_SAMPLES - 1)), BEZIER_SAMPLES - 2)
        normal = _double_reflection(points[j], tangents[j], normals[j], point, tangent)
        return point, _orthonormal(tangent, normal)

    def _parameter_at(self, index: int, along_m: float) -> float:
        """u at a distance along one segment (m): closed form, or Newton on a Bezier curve's length."""
        kind, row = self.segment_types[index], self.segment_params[index]
        if kind == SegmentKind.LINE:
            return along_m / row[LinePar3.LENGTH]
        if kind == SegmentKind.ARC:
            return along_m / (row[ArcPar3.RADIUS] * row[ArcPar3.SWEEP])
        if kind == SegmentKind.HELIX:
            return along_m / (math.hypot(row[HelixPar3.RADIUS], row[HelixPar3.PITCH_C]) * row[HelixPar3.SWEEP])
        u = along_m / bezier_length(row, 1.0)
        for _ in range(50):
            step = (bezier_length(row, u) - along_m) / bezier_speed(row, u)
            u = min(max(u - step, 0.0), 1.0)
            if abs(step) < 1e-15:
                break
        return u

    def points(self, spacing_m: float = 1e-3) -> np.ndarray:
        """Points (n, 3) along the centre line, for plots and markers."""
        count = max(2, int(math.ceil(self.length_m / spacing_m)) + 1)
        return np.array([self.pose_at(s)[0] for s in np.linspace(0.0, self.length_m, count)])
