"""A tube's centre line and walls as lines of points, for markers and figures (m, tube frame), and
the same of a tube whose bending section is steered, at any angle and plane, in about half a
millisecond (building the Tube again at each angle, as the model does, and sampling it costs 0.1
to 0.3 s)."""

from __future__ import annotations

import math

import numpy as np

from ..physics import Tube
from ..physics.segments import BendingSection

#: The lines' names, as tube/markers' namespaces: the centre line, then the walls at a, then at b.
CENTRE_LINE = "centre_line"

Lines = tuple[tuple[str, np.ndarray], ...]


def tube_lines(tube: Tube, spacing_m: float = 1e-3, spatial: bool = False) -> Lines:
    """(name, (n, 2) or (n, 3) points) of the centre line and of the walls at a and b (wall_a_0,
    wall_a_1, ...: the two sides in the XY plane of a planar tube, four along the 3-D wall, +-n and
    +-b, of any other or where spatial), points spacing_m apart along the centre line."""
    points, frames = _poses(tube, _samples(tube, spacing_m))
    return _lines(points, frames, tube, tube.planar and not spatial)


class SteeredOutline:
    """tube_lines of a tube (at its bending section's configured angle and plane) with the section
    at any angle and plane: the points before the section as they are, the section's own an arc of
    its length in its plane, and those after it carried rigidly with the section's end (only lines
    and arcs follow a bending section), with the frames the centre line carries. Its lines are in
    the XY plane where the tube is planar, its section bends in that plane and not spatial (the
    plane then stays at 0), else along the 3-D wall."""

    def __init__(self, tube: Tube, bending: BendingSection, spacing_m: float = 1e-3, spatial: bool = False):
        self.tube, self.bending, self.spacing_m = tube, bending, spacing_m
        #: whether the lines are in the XY plane (the section's plane then held at 0)
        self.planar = tube.planar and bending.plane_rad == 0.0 and not spatial
        along = _samples(tube, spacing_m)
        points, frames = _poses(tube, along)
        start_s = float(np.sum(tube.segment_lengths_m[:bending.segment_index]))
        before, after = along < start_s, along > start_s + bending.length_m
        self._before = points[before], frames[before]
        self._start = tube.pose_at_3d(start_s)
        self._u = along[~before & ~after] - start_s
        end, end_frame = self._section(bending.angle_rad, bending.plane_rad, np.array([bending.length_m]))
        # the points and frames after the section in the frame of its end: x = end + R local
        self._after = (points[after] - end[0]) @ end_frame[0], np.matmul(end_frame[0].T, frames[after])

    def _section(self, angle_rad: float, plane_rad: float, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Points (len(u), 3) and frames (len(u), 3, 3) at arc lengths u (m) along the section at
        angle_rad in plane_rad (rad, as Arc's)."""
        point0, frame0 = self._start
        tangent0, normal0, binormal0 = frame0.T
        toward = math.cos(plane_rad) * normal0 + math.sin(plane_rad) * binormal0
        curvature = angle_rad / self.bending.length_m
        turn = curvature * u
        if curvature == 0.0:
            ahead, aside = u, np.zeros_like(u)
        else:
            ahead, aside = np.sin(turn) / curvature, (1.0 - np.cos(turn)) / curvature
        points = point0 + ahead[:, None] * tangent0 + aside[:, None] * toward
        return points, np.matmul(_rotations(np.cross(tangent0, toward), turn), frame0)

    def lines(self, angle_rad: float, plane_rad: float | None = None) -> Lines:
        """tube_lines with the bending section at angle_rad and plane_rad (rad; None: its configured
        plane); ValueError for another plane where the lines are in the XY plane."""
        bending = self.bending
        plane_rad = bending.plane_rad if plane_rad is None else plane_rad
        if self.planar and plane_rad != 0.0:
            raise ValueError(f"SteeredOutline.lines: plane {plane_rad:g} rad leaves the XY plane of this outline's lines")
        inside, inside_frames = self._section(angle_rad, plane_rad, self._u)
        end, end_frame = self._section(angle_rad, plane_rad, np.array([bending.length_m]))
        local, local_frames = self._after
        points = np.concatenate([self._before[0], inside, local @ end_frame[0].T + end[0]])
        frames = np.concatenate([self._before[1], inside_frames, np.matmul(end_frame[0], local_frames)])
        return _lines(points, frames, self.tube, self.planar)

    def arc_lengths(self, points_m: np.ndarray, angles_rad: np.ndarray,
                    planes_rad: np.ndarray | None = None) -> np.ndarray:
        """Arc length (m) along the centre line of the closest point to each of the points ((n, 2)
        where the lines are in the XY plane, else (n, 3)), the section at the angle and plane
        beside each (rad; planes None: its configured plane): along the centre line's polyline at
        this outline's spacing (for points within 2.5 mm of a centre line curved to 0.25 m, within
        5e-6 m of the closest point on the curve at 1 mm)."""
        points, angles = np.asarray(points_m, dtype=float), np.asarray(angles_rad, dtype=float)
        planes = np.full(len(angles), self.bending.plane_rad) if planes_rad is None else np.asarray(planes_rad, dtype=float)
        shapes = np.column_stack([angles, planes])
        along = np.empty(len(points))
        for angle, plane in np.unique(shapes, axis=0):
            chosen = np.flatnonzero((shapes == (angle, plane)).all(axis=1))
            along[chosen] = polyline_arc_lengths(self.lines(float(angle), float(plane))[0][1], points[chosen])
        return along


def polyline_arc_lengths(line: np.ndarray, points: np.ndarray, chunk: int = 256) -> np.ndarray:
    """Arc length (m) along a polyline ((k, d) points) of the closest point on it to each of (n, d) points."""
    start, step = line[:-1], np.diff(line, axis=0)
    length2 = np.maximum(np.einsum("ij,ij->i", step, step), 1e-300)
    cumulative = np.concatenate([[0.0], np.cumsum(np.sqrt(length2))])
    along = np.empty(len(points))
    for first in range(0, len(points), chunk):
        p = points[first:first + chunk, None, :]
        t = np.clip(np.einsum("pij,ij->pi", p - start, step) / length2, 0.0, 1.0)
        gap = start + t[..., None] * step - p
        nearest = np.argmin(np.einsum("pij,pij->pi", gap, gap), axis=1)
        rows = np.arange(len(nearest))
        along[first:first + chunk] = cumulative[nearest] + t[rows, nearest] * np.sqrt(length2[nearest])
    return along


def _samples(tube: Tube, spacing_m: float) -> np.ndarray:
    """Arc lengths (m) of the lines' points: the centre line's length in steps of about spacing_m
    (its 3-D length, that of the frames: a planar tube's length_m, its polyline's, is shorter by up
    to some 1e-8 m, which would leave the last point short of the exit)."""
    length_m = tube.chain.length_m
    return np.linspace(0.0, length_m, max(2, int(math.ceil(length_m / spacing_m)) + 1))


def _poses(tube: Tube, along_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Points (n, 3) and carried frames (n, 3, 3; columns tangent, normal, binormal) at the arc lengths."""
    poses = [tube.pose_at_3d(s) for s in along_m]
    return np.array([p for p, _ in poses]), np.array([f for _, f in poses])


def _lines(points: np.ndarray, frames: np.ndarray, tube: Tube, planar: bool) -> Lines:
    """The centre line and the walls at a and b from its points and frames: in the XY plane the two
    sides (+-n), else four lines along the 3-D wall (+-n, +-b)."""
    directions = (frames[:, :, 1], -frames[:, :, 1]) if planar else \
        (frames[:, :, 1], -frames[:, :, 1], frames[:, :, 2], -frames[:, :, 2])
    columns = 2 if planar else 3
    lines = [(CENTRE_LINE, points[:, :columns])]
    for label, offset in (("wall_a", tube.inner_offset_m), ("wall_b", tube.outer_offset_m)):
        lines += [(f"{label}_{side}", (points + offset * direction)[:, :columns]) for side, direction in enumerate(directions)]
    return tuple(lines)


def _rotations(axis: np.ndarray, angles_rad: np.ndarray) -> np.ndarray:
    """(n, 3, 3) rotations about the unit axis by each angle (rad): Rodrigues' formula."""
    cross = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    c, s = np.cos(angles_rad)[:, None, None], np.sin(angles_rad)[:, None, None]
    return c * np.eye(3) + s * cross + (1.0 - c) * np.outer(axis, axis)
