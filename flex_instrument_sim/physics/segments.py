"""The segments a tube's centre line is chained from, as given (MODEL.md §3), and their type codes.

Each segment starts where the chain is, along its tangent. The chain carries a frame (t, n, b):
at the entrance O it is (X, Y, Z) of the tube frame; a segment's bending plane is given relative to
the frame at its start (`centre_line` carries it, see there). A chain of lines, arcs with
plane_rad = 0 and Bezier curves in z = 0 is planar: the planar model's tube.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import auto
from typing import Optional, Union

from .layout import Indices


class SegmentKind(Indices):
    """Segment type codes in the packed arrays (planar and 3-D)."""

    LINE = auto()
    ARC = auto()
    BEZIER = auto()
    HELIX = auto()


class TubeError(ValueError):
    """A tube that cannot be used: the message names the segment and the broken condition."""


@dataclass(frozen=True)
class Line:
    """A straight segment of the given length (m)."""

    length_m: float


@dataclass(frozen=True)
class Arc:
    """A circular arc of the given radius (m). plane_rad turns its bending plane about the tangent at
    its start, from the carried normal n toward the binormal b: 0 bends in the (t, n) plane (the XY
    plane of a planar chain), pi/2 toward b (+Z at the entrance). angle_rad > 0 bends toward that
    direction (left, toward +Y, in a planar chain), < 0 away from it."""

    radius_m: float
    angle_rad: float
    plane_rad: float = 0.0


@dataclass(frozen=True)
class Bezier:
    """A cubic Bezier curve with control points P1..P4 (m, absolute in the tube frame, Eq. 5), each
    (x, y) (then z = 0) or (x, y, z)."""

    control_points_m: tuple[tuple[float, ...], ...]


@dataclass(frozen=True)
class Helix:
    """A circular helix of the given radius (m) and pitch (m of rise per turn) over `turns` turns,
    starting tangent to the chain. It curves like an arc with angle > 0 and the same plane_rad:
    toward m = cos(plane) n + sin(plane) b, and rises (pitch > 0) toward t x m (+Z for a helix that
    starts along +X curving toward +Y); pitch < 0 falls the other way. Its curvature is
    r / (r^2 + c^2) and its torsion c / (r^2 + c^2), c = pitch / (2 pi)."""

    radius_m: float
    pitch_m: float
    turns: float
    plane_rad: float = 0.0


Segment = Union[Line, Arc, Bezier, Helix]


@dataclass(frozen=True)
class BendingSection:
    """A steerable bending section, segment `segment_index` of its tube: a fixed length (m) of
    constant curvature whose angle (rad) is an input, within [min_angle_rad, max_angle_rad] and at
    most max_rate_rad_s fast. At angle theta it is an arc of radius length / theta bending in the
    plane plane_rad (as Arc's), straight at 0; the segments after it move rigidly with its end."""

    segment_index: int
    length_m: float
    angle_rad: float
    min_angle_rad: float
    max_angle_rad: float
    max_rate_rad_s: float
    plane_rad: float = 0.0

    def segment_at(self, angle_rad: float, plane_rad: Optional[float] = None) -> Segment:
        """The segment it is at that angle (rad) and plane (rad; None: plane_rad): a Line at 0,
        else an Arc."""
        if angle_rad == 0.0:
            return Line(self.length_m)
        return Arc(self.length_m / abs(angle_rad), angle_rad, self.plane_rad if plane_rad is None else plane_rad)

    def segments_at(self, segments: tuple[Segment, ...], angle_rad: float,
                    plane_rad: Optional[float] = None) -> tuple[Segment, ...]:
        """A tube's segments with this section at that angle and plane (rad; None: plane_rad)."""
        i = self.segment_index
        return (*segments[:i], self.segment_at(angle_rad, plane_rad), *segments[i + 1 :])


def segment_name(index: int, segment: Segment) -> str:
    """How messages name a segment: `tube segment 2 (arc)`."""
    return f"tube segment {index} ({type(segment).__name__.lower()})"


def planar_violation(segment: Segment) -> str:
    """Why a segment leaves the XY plane, or '' if a planar chain may hold it."""
    if isinstance(segment, Helix):
        return "a helix is never planar"
    if isinstance(segment, Arc) and segment.plane_rad != 0.0:
        return f"plane_deg = {math.degrees(segment.plane_rad):g} turns it out of the XY plane"
    if isinstance(segment, Bezier):
        off = [p[2] for p in segment.control_points_m if len(p) == 3 and p[2] != 0.0]
        if off:
            return f"a control point has z = {off[0]:g} m"
    return ""
