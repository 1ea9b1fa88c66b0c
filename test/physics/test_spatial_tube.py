"""The 3-D centre line (physics/centre_line.py, chain.py) against known answers."""

import math

import numpy as np
import pytest

from flex_instrument_sim.core.config import load_scenario, packaged_config_dir
from flex_instrument_sim.physics.bezier import QUINTIC_COEFFS
from flex_instrument_sim.physics.centre_line import CLOSEST_3D, Closest3d, closest_point_3d_kernel, segment_frame
from flex_instrument_sim.physics.tube import Arc, Bezier, Helix, Line, Tube, closest_point_kernel

A, B = 1e-3, 2e-3  # clearance offsets (m)
RADIUS, PITCH = 0.05, 0.03  # helix (m)
PITCH_C = PITCH / (2.0 * math.pi)
BEZIER_3D = ((0.3, 0.0, 0.0), (0.4, 0.0, 0.0), (0.5, 0.1, 0.05), (0.55, 0.2, 0.15))


def _spatial_chain() -> Tube:
    """Every kind of segment, out of the XY plane: line, arc toward +Z, 3-D Bezier, helix, arc."""
    start = Tube([Line(0.1), Arc(0.2, math.pi / 6, math.pi / 2)], A, B)
    point, frame = start.pose_at_3d(start.length_m)
    t, n = frame[:, 0], frame[:, 1]
    bezier = tuple(tuple(p) for p in (point, point + 0.1 * t, point + 0.2 * t + 0.05 * n, point + 0.25 * t + 0.15 * n))
    return Tube([Line(0.1), Arc(0.2, math.pi / 6, math.pi / 2), Bezier(bezier), Helix(RADIUS, PITCH, 1.5, 0.4),
                 Arc(0.3, -0.8, 1.0), Line(0.1)], A, B)


def _on_segment(tube: Tube, index: int, u: float) -> float:
    """Arc length (m) at parameter u of segment index, from the kernel's own packing."""
    out = np.empty(CLOSEST_3D)
    segment_frame(tube.segment_types_3d[index], tube.segment_params_3d[index], u, out)
    return float(out[Closest3d.S])


def test_arc_bent_toward_z_closest_point_in_closed_form():
    """plane_deg 90: the arc bends from +X toward +Z about the centre (0.1, 0, R); a point offset by
    (dr radially, dy along Y) from the arc's point at angle th has that point as its closest, with
    t = (cos th, 0, sin th), k = (centre - c) / R^2 and s = 0.1 + R th (1e-12)."""
    radius = 0.2
    tube = Tube([Line(0.1), Arc(radius, math.pi / 2, math.pi / 2), Line(0.1)], A, B)
    assert not tube.planar
    centre = np.array([0.1, 0.0, radius])
    rng = np.random.default_rng(11)
    for theta in np.linspace(0.05, 1.5, 9):
        on_arc = centre + radius * np.array([math.sin(theta), 0.0, -math.cos(theta)])
        radial = (on_arc - centre) / radius
        dr, dy = rng.uniform(-0.9 * A, 0.9 * A, 2)
        found = tube.closest_point_3d(on_arc + dr * radial + np.array([0.0, dy, 0.0]))
        assert found.inside
        np.testing.assert_allclose(found.point_m, on_arc, atol=1e-12)
        np.testing.assert_allclose(found.tangent, [math.cos(theta), 0.0, math.sin(theta)], atol=1e-12)
        np.testing.assert_allclose(found.curvature_1_m, (centre - on_arc) / radius**2, atol=1e-10)
        assert found.arc_length_m == pytest.approx(0.1 + radius * theta, abs=1e-12)
    end, frame = tube.pose_at_3d(tube.length_m)
    np.testing.assert_allclose(end, [0.1 + radius, 0.0, radius + 0.1], atol=1e-12)
    np.testing.assert_allclose(frame, [[0, 0, -1], [0, 1, 0], [1, 0, 0]], atol=1e-12)  # t = +Z, n = +Y


def _bezier(points, u):
    p = np.array(points)
    u = np.asarray(u)[:, None]
    return (1 - u) ** 3 * p[0] + 3 * u * (1 - u) ** 2 * p[1] + 3 * u**2 * (1 - u) * p[2] + u**3 * p[3]


def _helix(u_turns, axis_point, e1, e2, e3):
    theta = 2.0 * math.pi * np.asarray(u_turns)[:, None]
    return axis_point + RADIUS * (np.cos(theta) * e1 + np.sin(theta) * e2) + PITCH_C * theta * e3


def test_3d_bezier_closest_point_equals_dense_sampling():
    """Within 1e-9 m of the nearest of 2e6 samples (spacing ~1.6e-7 m: the sampled distance
    overestimates by < 1e-13 m near the foot), and never farther."""
    tube = Tube([Line(0.3), Bezier(BEZIER_3D), Line(0.1)], A, B)
    dense = _bezier(BEZIER_3D, np.linspace(0.0, 1.0, 2_000_001))
    rng = np.random.default_rng(5)
    for u in rng.uniform(0.02, 0.98, 30):
        point = _bezier(BEZIER_3D, [u])[0] + rng.normal(0.0, A, 3)
        found = tube.closest_point_3d(point)
        sampled = float(np.min(np.linalg.norm(dense - point, axis=1)))
        assert np.linalg.norm(found.offset_m) == pytest.approx(sampled, abs=1e-9)
        assert np.linalg.norm(found.offset_m) <= sampled + 1e-12
        assert abs(found.offset_m @ found.tangent) < 1e-12


def test_helix_closest_point_curvature_and_arc_length():
    """Against dense samples (1e-9 m), |k| = r / (r^2 + c^2) with c = pitch / (2 pi) (1e-9
    relative) and s = 0.1 + sqrt(r^2 + c^2) theta at the nearest sample's theta (within the
    samples' spacing in s, 3.9e-7 m)."""
    tube = Tube([Line(0.1), Helix(RADIUS, PITCH, 2.5), Line(0.1)], A, B)
    row = tube.segment_params_3d[1]
    axis_point, e1, e2, e3 = row[0:3], row[3:6], row[6:9], row[9:12]
    turns = np.linspace(0.0, 2.5, 2_000_001)
    dense = _helix(turns, axis_point, e1, e2, e3)
    np.testing.assert_allclose(dense[0], [0.1, 0.0, 0.0], atol=1e-15)
    kappa = RADIUS / (RADIUS**2 + PITCH_C**2)
    rng = np.random.default_rng(9)
    for u in rng.uniform(0.01, 2.49, 30):
        point = _helix([u], axis_point, e1, e2, e3)[0] + rng.normal(0.0, A, 3)
        found = tube.closest_point_3d(point)
        distances = np.linalg.norm(dense - point, axis=1)
        nearest = int(np.argmin(distances))
        assert np.linalg.norm(found.offset_m) == pytest.approx(distances[nearest], abs=1e-9)
        assert np.linalg.norm(found.curvature_1_m) == pytest.approx(kappa, rel=1e-9)
        theta = 2.0 * math.pi * turns[nearest]
        assert found.arc_length_m == pytest.approx(0.1 + math.hypot(RADIUS, PITCH_C) * theta, abs=4e-7)


def test_chain_is_continuous_in_point_tangent_and_carried_frame():
    """At every junction of a chain of all kinds out of the plane, the end of one segment is the
    start of the next in point (1e-12 m), tangent and arc length (1e-12); the carried frames are
    orthonormal and right-handed (1e-12)."""
    tube = _spatial_chain()
    out = np.empty(CLOSEST_3D)
    for i in range(len(tube.segments) - 1):
        segment_frame(tube.segment_types_3d[i], tube.segment_params_3d[i], 1.0, out)
        end = out.copy()
        segment_frame(tube.segment_types_3d[i + 1], tube.segment_params_3d[i + 1], 0.0, out)
        np.testing.assert_allclose(out[Closest3d.CX:Closest3d.TZ + 1], end[Closest3d.CX:Closest3d.TZ + 1], atol=1e-12)
        assert out[Closest3d.S] == pytest.approx(end[Closest3d.S], abs=1e-12)
        frame = tube.chain.start_frames[i + 1]
        np.testing.assert_allclose(frame.T @ frame, np.eye(3), atol=1e-12)
        assert np.linalg.det(frame) == pytest.approx(1.0, abs=1e-12)
        np.testing.assert_allclose(frame[:, 0], out[Closest3d.TX:Closest3d.TZ + 1], atol=1e-12)


def test_carried_frame_on_a_helix_is_the_double_reflection_transport():
    """The closed-form rotation-minimising frame of the helix (pose_at_3d) against the double-
    reflection method on 200 000 samples of it (error O(h^4)): normals within 1e-8."""
    tube = Tube([Line(0.1), Helix(RADIUS, PITCH, 1.0, 0.7)], A, B)
    row = tube.segment_params_3d[1]
    turns = np.linspace(0.0, 1.0, 200_001)
    points = _helix(turns, row[0:3], row[3:6], row[6:9], row[9:12])
    theta = 2.0 * math.pi * turns[:, None]
    tangents = (RADIUS * (np.cos(theta) * row[6:9] - np.sin(theta) * row[3:6]) + PITCH_C * row[9:12])
    tangents /= np.linalg.norm(tangents, axis=1)[:, None]
    normal = tube.pose_at_3d(0.1)[1][:, 1]
    speed = math.hypot(RADIUS, PITCH_C)
    for j in range(1, len(turns)):
        v1 = points[j] - points[j - 1]
        r_l = normal - 2.0 * (v1 @ normal) / (v1 @ v1) * v1
        t_l = tangents[j - 1] - 2.0 * (v1 @ tangents[j - 1]) / (v1 @ v1) * v1
        v2 = tangents[j] - t_l
        normal = r_l - 2.0 * (v2 @ r_l) / (v2 @ v2) * v2 if v2 @ v2 > 0.0 else r_l
        if j % 40_000 == 0:
            frame = tube.pose_at_3d(0.1 + speed * 2.0 * math.pi * turns[j])[1]
            np.testing.assert_allclose(frame[:, 1], normal, atol=1e-8)


def _planar_tubes() -> list[Tube]:
    packaged = [load_scenario(path).tube for path in sorted(packaged_config_dir().glob("*.yaml"))[:3]]
    chain = Tube([Line(0.1), Arc(0.3, 2.5), Arc(0.2, -4.0), Line(0.05)], A, B)
    end, heading = chain.pose_at(chain.length_m)
    ahead = np.array([math.cos(heading), math.sin(heading)])
    side = np.array([-ahead[1], ahead[0]])
    bezier = (tuple(end), tuple(end + 0.1 * ahead), tuple(end + 0.2 * ahead + 0.15 * side), tuple(end + 0.1 * side))
    return [*packaged, Tube([Line(0.1), Arc(0.3, 2.5), Arc(0.2, -4.0), Line(0.05), Bezier(bezier), Line(0.1)], A, B)]


@pytest.mark.parametrize("index", range(4))
def test_planar_chain_is_reproduced_by_the_3d_kernel(index):
    """All z = 0: on 3000 random points (in the tube and up to 5 cm around it) the 3-D kernel's
    point, tangent and curvature vector (kappa times the left normal) equal the planar kernel's
    within 1e-12; beyond the exit its point is the planar end point continued along the exit
    tangent; its arc length is the planar (chord-table) one within 1e-7 m."""
    tube = _planar_tubes()[index]
    assert tube.planar
    line = tube.centre_line(0.002)
    rng = np.random.default_rng(index)
    near = line[rng.integers(0, len(line), 2000)] + rng.normal(0.0, B, (2000, 2))
    around = line.min(axis=0) - 0.05 + (line.max(axis=0) - line.min(axis=0) + 0.1) * rng.random((1000, 2))
    coeffs, out = np.empty(QUINTIC_COEFFS), np.empty(CLOSEST_3D)
    for p in np.vstack([near, around]):
        inside, cx, cy, tx, ty, kappa, _, _ = closest_point_kernel(p[0], p[1], tube.segment_types,
                                                                   tube.segment_params, coeffs)
        inside_3d = closest_point_3d_kernel(p[0], p[1], 0.0, tube.segment_types_3d, tube.segment_params_3d, coeffs, out)
        assert inside_3d == inside
        point = np.array([cx, cy])
        if not inside:
            point = point + ((p - point) @ [tx, ty]) * np.array([tx, ty])
            kappa = 0.0
        np.testing.assert_allclose(out[Closest3d.CX:Closest3d.CZ + 1], [*point, 0.0], atol=1e-12)
        np.testing.assert_allclose(out[Closest3d.TX:Closest3d.TZ + 1], [tx, ty, 0.0], atol=1e-12)
        np.testing.assert_allclose(out[Closest3d.KX:Closest3d.KZ + 1], [-kappa * ty, kappa * tx, 0.0], atol=1e-12)
    sample = near[:200]
    np.testing.assert_allclose(tube.arc_lengths_3d(np.column_stack([sample, np.zeros(200)])),
                               tube.arc_lengths(sample), atol=1e-7)


def test_arc_length_derivative_matches_finite_differences():
    """ds/dp = t^T / (1 - d . k) (d = p - c): central differences of the kernel's s with a step of
    1e-6 m at points within the clearance of every kind of segment (away from the junctions,
    where k jumps), within 1e-6 relative."""
    tube = _spatial_chain()
    rng = np.random.default_rng(2)
    step = 1e-6
    checked = 0
    for index in range(len(tube.segments)):
        for u in rng.uniform(0.1, 0.9, 6):
            s = _on_segment(tube, index, u)
            point, frame = tube.pose_at_3d(s)
            p = point + frame[:, 1:] @ rng.uniform(-B, B, 2) * 0.7
            found = tube.closest_point_3d(p)
            expected = found.tangent / (1.0 - found.offset_m @ found.curvature_1_m)
            numeric = np.array([(tube.arc_lengths_3d(p + step * e) - tube.arc_lengths_3d(p - step * e))[0] / (2 * step)
                                for e in np.eye(3)])
            np.testing.assert_allclose(numeric, expected, rtol=1e-6, atol=1e-7)
            checked += 1
    assert checked == 6 * len(tube.segments)


def test_pose_at_3d_and_arc_length_are_inverse():
    """pose_at_3d(s) lies on the centre line, and its arc length is s again (1e-9 m), on every kind
    of segment, before the entrance and beyond the exit."""
    tube = _spatial_chain()
    for s in np.linspace(-0.05, tube.length_m + 0.05, 97):
        point, frame = tube.pose_at_3d(s)
        found = tube.closest_point_3d(point)
        assert found.arc_length_m == pytest.approx(s, abs=1e-9)
        assert np.linalg.norm(found.offset_m) < 1e-9
        np.testing.assert_allclose(frame[:, 0], found.tangent, atol=1e-9)


def test_planar_chain_poses_agree_with_the_planar_ones():
    """In z = 0 the carried frame is [t, left normal, +Z] and the point the planar pose (1e-6 m:
    the planar one interpolates a table of chords, 2000 per segment, whose sum falls short of an
    arc's length by (angle / 2000)^2 / 24 of it: 1.7e-7 on the 4 rad arc)."""
    tube = _planar_tubes()[-1]
    for s in np.linspace(0.0, tube.length_m, 57):
        point, frame = tube.pose_at_3d(s)
        planar, heading = tube.pose_at(s)
        np.testing.assert_allclose(point, [*planar, 0.0], atol=1e-6)
        t = frame[:, 0]
        np.testing.assert_allclose(frame, np.column_stack([t, [-t[1], t[0], 0.0], [0.0, 0.0, 1.0]]), atol=1e-12)
        assert math.atan2(t[1], t[0]) == pytest.approx(heading, abs=1e-5)  # ds / r of the table's s


def _samples(tube: Tube, per_segment: int) -> np.ndarray:
    out = np.empty(CLOSEST_3D)
    points = []
    for kind, row in zip(tube.segment_types_3d, tube.segment_params_3d):
        for u in np.linspace(0.0, 1.0, per_segment):
            segment_frame(kind, row, u, out)
            points.append(out[Closest3d.CX:Closest3d.CZ + 1].copy())
    return np.array(points)


def test_closest_point_is_global_for_points_anywhere_near_the_chain():
    """Points anywhere in the chain's box grown by 5 cm (far outside the clearance, where several
    segments compete and the box bounds skip some): the foot found (the chain's end where it lies
    on a straight continuation) is never farther than the nearest of 20 001 samples of each
    segment (1e-12 m)."""
    for tube in (_spatial_chain(), Tube([Line(0.1), Helix(RADIUS, PITCH, 2.5, 1.0), Line(0.1)], A, B)):
        dense = _samples(tube, 20_001)
        low, high = dense.min(axis=0) - 0.05, dense.max(axis=0) + 0.05
        ends = dense[0], dense[-1]
        for p in low + (high - low) * np.random.default_rng(1).random((300, 3)):
            found = tube.closest_point_3d(p)
            outside = found.arc_length_m < 0.0 or found.arc_length_m > tube.length_m
            foot = ends[found.arc_length_m > 0.0] if outside else found.point_m
            assert np.linalg.norm(p - foot) <= np.min(np.linalg.norm(dense - p, axis=1)) + 1e-12
