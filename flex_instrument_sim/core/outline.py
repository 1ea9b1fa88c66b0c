"""A tube's centre line and walls as lines of points, for markers and figures (m, tube frame), and
the same of a tube whose bending section is steered, at any angle, in well under a millisecond
(building the Tube again at each angle, as the model does, and sampling it costs about 0.2 s)."""

from __future__ import annotations

import math

import numpy as np

from ..physics import Tube
from ..physics.segments import BendingSection

#: The lines' names, as tube/markers' namespaces: the centre line, then the walls at a, then at b.
CENTRE_LINE = "centre_line"

Lines = tuple[tuple[str, np.ndarray], ...]


def tube_lines(tube: Tube, spacing_m: float = 1e-3) -> Lines:
    """(name, (n, 2) or (n, 3) points) of the centre line and of the walls at a and b (wall_a_0,
    wall_a_1, ...: the two sides in the XY plane of a planar tube, four along the 3-D wall, +-n and
    +-b, of any other), points spacing_m apart along the centre line."""
    if tube.planar:
        centre, walls = tube.centre_line(spacing_m), tube.walls
    else:
        centre, walls = tube.centre_line_3d(spacing_m), tube.walls_3d
    lines = [(CENTRE_LINE, centre)]
    for label, offset in (("wall_a", tube.inner_offset_m), ("wall_b", tube.outer_offset_m)):
        lines += [(f"{label}_{side}", wall) for side, wall in enumerate(walls(offset, spacing_m))]
    return tuple(lines)


class SteeredOutline:
    """tube_lines of a tube (at its bending section's configured angle) with the section at any
    angle: the points before the section as they are, the section's own an arc of its length, and
    those after it carried rigidly with the section's end (only lines and arcs follow a bending
    section). Planar tubes whose section bends in the XY plane; any other is built again."""

    def __init__(self, tube: Tube, bending: BendingSection, spacing_m: float = 1e-3):
        self.tube, self.bending, self.spacing_m = tube, bending, spacing_m
        self.planar = tube.planar and bending.plane_rad == 0.0
        if not self.planar:
            return
        count = max(2, int(math.ceil(tube.length_m / spacing_m)) + 1)
        along = np.linspace(0.0, tube.length_m, count)
        poses = [tube.pose_at(s) for s in along]
        points, headings = np.array([p for p, _ in poses]), np.array([h for _, h in poses])
        start_s = float(np.sum(tube.segment_lengths_m[:bending.segment_index]))
        end_s = start_s + bending.length_m
        before, after = along < start_s, along > end_s
        self._before = points[before], headings[before]
        self._start = tube.pose_at(start_s)
        self._u = along[~before & ~after] - start_s
        end, end_heading = self._section(bending.angle_rad, np.array([bending.length_m]))
        self._after = _rotated(points[after] - end[0], -end_heading), headings[after] - end_heading

    def _section(self, angle_rad: float, u: np.ndarray) -> tuple[np.ndarray, float]:
        """Points (len(u), 2) at arc lengths u along the section at angle_rad, and its end heading."""
        (x0, y0), heading = self._start
        curvature = angle_rad / self.bending.length_m
        if curvature == 0.0:
            local = np.column_stack([u, np.zeros_like(u)])
        else:
            local = np.column_stack([np.sin(curvature * u), 1.0 - np.cos(curvature * u)]) / curvature
        return _rotated(local, heading) + (x0, y0), heading + angle_rad

    def lines(self, angle_rad: float) -> Lines:
        """tube_lines with the bending section at angle_rad (rad)."""
        bending, tube = self.bending, self.tube
        if not self.planar:
            return tube_lines(tube.bent(bending, angle_rad), self.spacing_m)
        heading0 = self._start[1]
        inside, end_heading = self._section(angle_rad, self._u)
        end, _ = self._section(angle_rad, np.array([bending.length_m]))
        local, local_headings = self._after
        points = np.concatenate([self._before[0], inside, _rotated(local, end_heading) + end[0]])
        headings = np.concatenate([self._before[1], heading0 + angle_rad / bending.length_m * self._u,
                                   local_headings + end_heading])
        normals = np.column_stack([-np.sin(headings), np.cos(headings)])
        lines = [(CENTRE_LINE, points)]
        for label, offset in (("wall_a", tube.inner_offset_m), ("wall_b", tube.outer_offset_m)):
            lines += [(f"{label}_0", points + offset * normals), (f"{label}_1", points - offset * normals)]
        return tuple(lines)


    def arc_lengths(self, points_m: np.ndarray, angles_rad: np.ndarray) -> np.ndarray:
        """Arc length (m) along the centre line of the closest point to each of (n, 2) points, the
        section at the angle beside each (rad): along the centre line's polyline at this outline's
        spacing (for points within 2.5 mm of a centre line curved to 0.25 m, within 5e-6 m of the
        closest point on the curve at 1 mm)."""
        if not self.planar:
            raise ValueError("SteeredOutline.arc_lengths: a planar tube whose section bends in the XY plane only")
        points, angles = np.asarray(points_m, dtype=float), np.asarray(angles_rad, dtype=float)
        along = np.empty(len(points))
        for angle in np.unique(angles):
            chosen = np.flatnonzero(angles == angle)
            along[chosen] = polyline_arc_lengths(self.lines(float(angle))[0][1], points[chosen])
        return along


def polyline_arc_lengths(line: np.ndarray, points: np.ndarray, chunk: int = 256) -> np.ndarray:
    """Arc length (m) along a polyline ((k, 2) points) of the closest point on it to each of (n, 2) points."""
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


def _rotated(points: np.ndarray, angle_rad: float) -> np.ndarray:
    """(n, 2) points turned by angle_rad about the origin."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return points @ np.array([[c, s], [-s, c]])
