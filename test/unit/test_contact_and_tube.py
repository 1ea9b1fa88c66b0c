"""Contact and friction laws, and the tube's closest point (MODEL.md §3-5, §8)."""

import math

import numpy as np
import pytest

from flex_instrument_sim.physics import Arc, Bezier, Line, Tube, TubeError
from flex_instrument_sim.physics.contact import friction_ratio, normal_force
from flex_instrument_sim.physics.tube import _cannot_be_closer, _segment_point

K, A, B, C = 1e6, 2.0e-3, 2.1e-3, 10.0  # b - a = 0.1 mm


def test_contact_law_values():
    assert normal_force(A + 1e-4, 0.0, A, B, K, C)[0] == pytest.approx(-50.0)
    assert normal_force(A + 0.5e-4, 0.0, A, B, K, C)[0] == pytest.approx(-12.5)
    assert normal_force(A - 1e-6, 1.0, A, B, K, C) == (0.0, 0.0, 0.0)


@pytest.mark.parametrize("speed", [0.0, 0.01, -0.02])
@pytest.mark.parametrize("edge", [A, B])
def test_contact_law_is_c1_at_both_region_boundaries(edge, speed):
    h = 1e-12
    below, above = normal_force(edge - h, speed, A, B, K, C), normal_force(edge + h, speed, A, B, K, C)
    assert below[0] == pytest.approx(above[0], abs=1e-5)
    assert below[1] == pytest.approx(above[1], abs=1e-6 * K)  # slope continuous on the scale of k


def test_contact_law_derivatives_match_finite_differences():
    for offset in np.linspace(A + 1e-6, B + 1e-4, 13):
        for speed in (-0.01, 0.0, 0.02):
            f, dfdx, dfdv = normal_force(offset, speed, A, B, K, C)
            h = 1e-9
            assert dfdx == pytest.approx(
                (normal_force(offset + h, speed, A, B, K, C)[0] - normal_force(offset - h, speed, A, B, K, C)[0]) / (2 * h),
                rel=1e-5,
                abs=1e-3,
            )
            assert dfdv == pytest.approx(
                (normal_force(offset, speed + 1e-6, A, B, K, C)[0] - normal_force(offset, speed - 1e-6, A, B, K, C)[0]) / 2e-6,
                rel=1e-6,
                abs=1e-9,
            )


def test_coulomb_friction_opposes_sliding_and_saturates():
    mu = 0.3
    for speed in (-0.1, -1e-3, 1e-3, 0.1):
        g, _ = friction_ratio(speed, 0, mu, mu, 1.0, 1e6)
        # F_t = g F_n with F_n < 0: the force has the opposite sign of the sliding speed.
        assert np.sign(g * -1.0) == -np.sign(speed)
        assert abs(g) == pytest.approx(mu, rel=1e-9)
    assert friction_ratio(0.0, 0, mu, mu, 1.0, 1e6)[0] == 0.0


def test_stribeck_law():
    mu_s, mu_c, v_s = 0.094, 0.074, 1e-3
    for speed in (2e-4, 5e-4, 1e-3, 2e-3, 5e-3, 2e-2):
        g, dg = friction_ratio(speed, 1, mu_c, mu_s, v_s, 1e9)
        assert g == pytest.approx(0.074 + 0.020 * math.exp(-((speed / v_s) ** 2)), rel=1e-9)
        h = 1e-9
        fd = (friction_ratio(speed + h, 1, mu_c, mu_s, v_s, 1e9)[0] - friction_ratio(speed - h, 1, mu_c, mu_s, v_s, 1e9)[0]) / (
            2 * h
        )
        assert dg == pytest.approx(fd, rel=1e-5, abs=1e-6)


BEZIER_POINTS = ((0.1, 0.0), (0.18, 0.0), (0.25, -0.07), (0.25, -0.15))


def _bezier(u):
    p = np.array(BEZIER_POINTS)
    u = np.asarray(u)[:, None]
    return (1 - u) ** 3 * p[0] + 3 * u * (1 - u) ** 2 * p[1] + 3 * u**2 * (1 - u) * p[2] + u**3 * p[3]


def test_bezier_closest_point_equals_dense_sampling():
    tube = Tube([Line(0.1), Bezier(BEZIER_POINTS), Line(0.2)], 2e-3, 2.5e-3)
    dense = _bezier(np.linspace(0.0, 1.0, 2_000_001))
    rng = np.random.default_rng(7)
    for u in rng.uniform(0.02, 0.98, 40):
        point = _bezier([u])[0] + rng.normal(0.0, 2e-3, 2)
        found = tube.closest_point(point)
        sampled = np.min(np.linalg.norm(dense - point, axis=1))
        assert found.offset_m == pytest.approx(sampled, abs=1e-9)
        assert found.offset_m <= sampled + 1e-12
        # the foot of the perpendicular: the offset is normal to the tangent
        assert abs(np.dot(point - found.point_m, found.tangent)) < 1e-9


def test_line_and_arc_closest_points_in_closed_form():
    tube = Tube([Line(0.1), Arc(0.5, -math.pi / 2), Line(0.3)], 2e-3, 2.5e-3)
    centre = np.array([0.1, -0.5])
    for angle in np.linspace(0.05, 1.5, 7):
        direction = np.array([math.sin(angle), math.cos(angle)])
        point = centre + 0.503 * direction
        found = tube.closest_point(point)
        np.testing.assert_allclose(found.point_m, centre + 0.5 * direction, atol=1e-12)
        assert found.offset_m == pytest.approx(0.003, abs=1e-12)
        assert found.curvature_1_m == pytest.approx(-2.0)
        assert found.arc_length_m == pytest.approx(0.1 + 0.5 * angle, abs=1e-6)
    behind = tube.closest_point((-0.2, 0.001))  # the entry straight continues behind the entrance
    assert behind.inside and behind.arc_length_m == pytest.approx(-0.2) and behind.offset_m == pytest.approx(0.001)
    assert not tube.closest_point((0.6, -0.9)).inside  # beyond the exit


def test_tube_that_is_not_tangent_continuous_is_refused_naming_the_segment():
    with pytest.raises(TubeError, match=r"segment 1 \(bezier\).*not tangent-continuous"):
        Tube([Line(0.1), Bezier(((0.1, 0.0), (0.2, 0.05), (0.3, 0.0), (0.4, 0.0)))], 2e-3, 2.5e-3)
    with pytest.raises(TubeError, match=r"segment 1 \(bezier\).*P1"):
        Tube([Line(0.1), Bezier(((0.11, 0.0), (0.2, 0.0), (0.3, 0.0), (0.4, 0.0)))], 2e-3, 2.5e-3)


def test_tube_whose_curvature_breaks_uniqueness_is_refused_naming_the_segment():
    with pytest.raises(TubeError, match=r"segment 1 \(arc\).*radius of curvature 0.002 m"):
        Tube([Line(0.1), Arc(0.002, 1.0)], 2e-3, 2.5e-3)
    with pytest.raises(TubeError, match=r"segment 1 \(bezier\).*not larger than the outer offset"):
        Tube([Line(0.1), Bezier(((0.1, 0.0), (0.101, 0.0), (0.101, -0.001), (0.101, -0.002)))], 2e-3, 2.5e-3)


def test_closest_point_distance_bounds_never_exceed_the_distance():
    """The kernel skips an arc or Bezier segment when a lower bound on the distance to it (its box,
    an arc's circle) rules it out; the bound must never exceed the true distance. Against dense
    samples of each segment (an upper bound on it), for points near and far, on arcs turning
    either way through several quadrants and on a Bezier curve."""
    chain = Tube([Line(0.1), Arc(0.3, 2.5), Arc(0.2, -4.0)], 1e-3, 2e-3)
    end, heading = chain.pose_at(chain.length_m)
    ahead = np.array([math.cos(heading), math.sin(heading)])
    side = np.array([-ahead[1], ahead[0]])
    bezier = (tuple(end), tuple(end + 0.1 * ahead), tuple(end + 0.2 * ahead + 0.15 * side), tuple(end + 0.1 * side))
    tube = Tube([Line(0.1), Arc(0.3, 2.5), Arc(0.2, -4.0), Bezier(bezier)], 1e-3, 2e-3)
    rng = np.random.default_rng(3)
    checked = skipped = 0
    for kind, par in zip(tube.segment_types, tube.segment_params):
        samples = np.array([_segment_point(kind, par, u) for u in np.linspace(0.0, 1.0, 20_001)])
        centre = samples.mean(axis=0)
        for spread in (1e-3, 0.05, 0.3, 1.0):
            for point in centre + rng.normal(0.0, spread, (50, 2)):
                nearest = float(np.min(np.sum((samples - point) ** 2, axis=1)))
                assert not _cannot_be_closer(kind, par, point[0], point[1], nearest * (1.0 + 1e-9) + 1e-300)
                checked += 1
                skipped += _cannot_be_closer(kind, par, point[0], point[1], 0.25 * nearest)
    assert checked == 800 and skipped > 100  # and the bounds do rule segments out


def test_non_planar_tube_refuses_the_planar_queries_naming_the_segment():
    tube = Tube([Line(0.1), Arc(0.5, 1.0), Arc(0.5, 0.5, math.pi / 2)], 2e-3, 2.5e-3)
    assert not tube.planar
    for query in (lambda: tube.segment_params, lambda: tube.closest_point((0.1, 0.0)), lambda: tube.centre_line()):
        with pytest.raises(TubeError, match=r"^tube segment 2 \(arc\): plane_deg = 90 turns it out of the XY plane"):
            query()
    assert tube.closest_point_3d((0.05, 0.001, 0.0)).arc_length_m == pytest.approx(0.05, abs=1e-15)


def test_two_coordinate_bezier_points_mean_z_zero():
    flat = [(0.1, 0.0), (0.2, 0.0), (0.3, 0.05), (0.35, 0.1)]
    two = Tube([Line(0.1), Bezier(tuple(flat))], 2e-3, 2.5e-3)
    three = Tube([Line(0.1), Bezier(tuple((x, y, 0.0) for x, y in flat))], 2e-3, 2.5e-3)
    assert two.planar and three.planar
    np.testing.assert_array_equal(two.segment_params, three.segment_params)
    np.testing.assert_array_equal(two.segment_params_3d, three.segment_params_3d)


def test_3d_bezier_must_leave_along_the_incoming_tangent():
    with pytest.raises(TubeError, match=r"segment 2 \(bezier\): not tangent-continuous, P2 - P1 turns 45 deg"):
        Tube([Line(0.1), Arc(0.2, math.pi / 2, math.pi / 2),
              Bezier(((0.3, 0.0, 0.2), (0.3, 0.1, 0.3), (0.3, 0.2, 0.4), (0.3, 0.3, 0.5)))], 2e-3, 2.5e-3)
