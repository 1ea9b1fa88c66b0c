"""Finite-difference checks of the hand-derived derivatives of the hot path (MODEL.md §2, §4, §5).

Every check compares an analytic derivative with central differences
(f(x + h) - f(x - h)) / ((x + h) - (x - h)), the denominator being the step actually taken in
floating point, and fails when the largest difference exceeds TOL times the largest entry of the
block compared (each block is named in its test). The steps keep truncation and round-off far
below TOL: H_LENGTH and H_ANGLE for coordinates, H_SPEED and H_RATE for velocities (H_SPEED is
1e-4 of the friction transition 1/c_v at c_v = 1e3 s/m).

Covered elsewhere, not repeated here: the element's D and H near the straight element along +X
(test_beam.py) and the derivatives of `normal_force` (test_contact_and_tube.py).
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np
import pytest

from flex_instrument_sim.physics import (
    Arc, Bezier, ContactLaw, FrictionLaw, FrictionModel, Instrument, InstrumentInTube, Line, TipSpring,
    Tube, WireSection,
)
from flex_instrument_sim.physics import kernels as K
from flex_instrument_sim.physics.beam import DOFS_PER_NODE, NodeDof, element_deformation
from flex_instrument_sim.physics.contact import ContactRegion, friction_ratio
from flex_instrument_sim.physics.segments import BendingSection
from flex_instrument_sim.physics.tube import QUINTIC_COEFFS, SegmentKind, closest_point_kernel

TOL = 1e-6  #: largest difference allowed, relative to the largest entry of the block
H_LENGTH = 1e-8  #: m
H_ANGLE = 1e-7  #: rad
H_SPEED = 1e-7  #: m/s
H_RATE = 1e-7  #: rad/s

C_V = 1e3  #: friction regularisation (s/m): the tanh transition is about 1/C_V = 1 mm/s wide
INNER, OUTER = 2.0e-3, 2.5e-3  #: contact offsets a, b (m)
#: Radial offsets (m) inside each region, clear of the boundaries by far more than any step.
REGION_2 = INNER + 0.5 * (OUTER - INNER)
REGION_3 = OUTER + 2e-4
FREE = 0.5e-3

FRICTION_LAWS = {
    "coulomb": FrictionLaw(FrictionModel.COULOMB, 0.5, 0.5, 1.0, C_V),
    "stribeck": FrictionLaw(FrictionModel.STRIBECK, 0.3, 0.5, 1e-3, C_V),
}
#: Tangential speeds (m/s) at the contact nodes: several times 1/c_v (sliding, tanh saturated) or
#: of the order of 1/c_v (near stick, where dg/dv_t is largest).
TANGENTIAL_SPEEDS = {"sliding": 20.0 / C_V, "near_stick": 0.7 / C_V}


def central_difference(f: Callable[[np.ndarray], np.ndarray], x: np.ndarray, steps: np.ndarray) -> np.ndarray:
    """d f / d x by central differences: the derivative along x_j in the last axis."""
    columns = []
    for j, h in enumerate(steps):
        up, down = x.copy(), x.copy()
        up[j] += h
        down[j] -= h
        columns.append((f(up) - f(down)) / (up[j] - down[j]))
    return np.stack(columns, axis=-1)


def relative_error(analytic: np.ndarray, numeric: np.ndarray) -> float:
    """Largest difference relative to the largest analytic entry."""
    return float(np.max(np.abs(analytic - numeric)) / np.max(np.abs(analytic)))


def _pose(tube: Tube, arc_length_m: float, offset_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A point offset_m to the left of the centre line at an arc length, and the centre line's
    unit tangent and left normal there."""
    point, heading = tube.pose_at(arc_length_m)
    tangent = np.array([math.cos(heading), math.sin(heading)])
    normal = np.array([-tangent[1], tangent[0]])
    return point + offset_m * normal, tangent, normal


def _segment_kind(tube: Tube, point: np.ndarray) -> int:
    _, _, _, _, _, _, segment, _ = closest_point_kernel(point[0], point[1], tube.segment_types, tube.segment_params,
                                                        np.empty(QUINTIC_COEFFS))
    return int(tube.segment_types[segment])


def _tube_with_bezier(arc: Arc, straight_before_m: float) -> Tube:
    """Line, arc, a cubic Bezier curve turning back the other way, and a line out."""
    head = [Line(straight_before_m), arc]
    start = Tube(head, INNER, OUTER)
    end, heading = start.pose_at(start.length_m)
    t = np.array([math.cos(heading), math.sin(heading)])
    n = np.array([-t[1], t[0]])
    scale = 4.0 * arc.radius_m
    points = (end, end + 0.35 * scale * t, end + 0.7 * scale * t - 0.15 * scale * n, end + 0.95 * scale * t - 0.4 * scale * n)
    return Tube([*head, Bezier(tuple(tuple(p) for p in points)), Line(0.1)], INNER, OUTER)


# -- the element ------------------------------------------------------------------------------


def _element(q: np.ndarray, l0: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    e, D, H = np.zeros(3), np.zeros((3, 6)), np.zeros((3, 6, 6))
    element_deformation(*q, l0, e, D, H)
    return e, D, H


@pytest.mark.parametrize("heading", np.linspace(-math.pi, math.pi, 8, endpoint=False) + 0.3,
                         ids=lambda heading: f"{math.degrees(heading):.0f}deg")
def test_element_D_and_H_at_any_heading_stretch_and_bend(heading):
    """D = de/dq_e against differences of e, H = d2e/dq_e2 against differences of D, row by row
    (one block per deformation e_i), for an element pointing anywhere in the plane, shortened
    or stretched by 20 % and with end rotations up to about 1 rad."""
    rng = np.random.default_rng(int(1000 * (heading + 4.0)))
    l0 = 0.1
    steps = np.array([H_LENGTH, H_LENGTH, H_ANGLE] * 2)
    for stretch in (0.8, 1.0, 1.2):
        start = rng.normal(0.0, 0.1, 2)
        end = start + stretch * l0 * np.array([math.cos(heading), math.sin(heading)])
        bends = rng.uniform(-1.0, 1.0, 2)
        q = np.array([*start, heading + bends[0], *end, heading + bends[1]])
        _, D, H = _element(q, l0)
        numeric_D = central_difference(lambda x: _element(x, l0)[0], q, steps)
        numeric_H = central_difference(lambda x: _element(x, l0)[1], q, steps)
        for i in range(3):
            assert relative_error(D[i], numeric_D[i]) < TOL, (stretch, i)
            assert relative_error(H[i], numeric_H[i]) < TOL, (stretch, i)


# -- the nodal contact law ----------------------------------------------------------------------


@pytest.fixture(scope="module")
def curved_contact():
    """A model whose wall terms are all of one order: a tight arc (kappa = 50 1/m) and Bezier
    curve, so that the foot point's rotation (kappa / (1 - kappa w)) counts; a soft wall, fast
    sliding and a wire radius of the order of the clearance for the moment row."""
    tube = _tube_with_bezier(Arc(0.02, 1.5), 0.05)
    section = WireSection(1.0, 1e-3, 1e-3, 1e-9, 2e-3)
    return InstrumentInTube(Instrument(0.1, 2, section), tube, ContactLaw(100.0, 1.0), FRICTION_LAWS["coulomb"])


def _node_contact(model: InstrumentInTube, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(fx, fy, mz) and the 3x4 jac at x = (px, py, vx, vy)."""
    jac, out = np.zeros((DOFS_PER_NODE, K.N_CONTACT_WRT)), np.zeros(K.N_NODE_OUT)
    K.node_contact(x[0], x[1], x[2], x[3], model._prm, model._seg_type, model._seg_par, np.empty(QUINTIC_COEFFS), jac, out)
    return out, jac


SEGMENTS = {  # where on the curved_contact tube (arc length, m) and which segment that is
    "line": (0.03, SegmentKind.LINE),
    "arc": (0.05 + 0.02 * 0.75, SegmentKind.ARC),
    "bezier": (0.05 + 0.02 * 1.5 + 0.03, SegmentKind.BEZIER),
}


@pytest.mark.parametrize("friction", sorted(FRICTION_LAWS))
@pytest.mark.parametrize("side", [1.0, -1.0], ids=["left", "right"])
@pytest.mark.parametrize("region, offset", [(ContactRegion.TRANSITION, REGION_2), (ContactRegion.FULL, REGION_3)],
                         ids=["transition", "full"])
@pytest.mark.parametrize("segment", sorted(SEGMENTS))
def test_node_contact_jacobian(curved_contact, segment, region, offset, side, friction):
    """jac = d(fx, fy, mz)/d(px, py, vx, vy) against differences of out[:3], one block per row
    (the moment row is the wire radius times the tangential force), sliding and near stick."""
    model = curved_contact
    model.set_friction(FRICTION_LAWS[friction])
    arc_length, kind = SEGMENTS[segment]
    point, tangent, normal = _pose(model.tube, arc_length, side * offset)
    assert _segment_kind(model.tube, point) == kind
    steps = np.array([H_LENGTH, H_LENGTH, H_SPEED, H_SPEED])
    for speed in TANGENTIAL_SPEEDS.values():
        velocity = speed * tangent + side * 0.01 * normal  # along the wall and a little into it
        x = np.array([*point, *velocity])
        out, jac = _node_contact(model, x)
        assert out[K.NodeOut.REGION] == region and out[K.NodeOut.FN] < 0.0
        numeric = central_difference(lambda y: _node_contact(model, y)[0][: DOFS_PER_NODE], x, steps)
        for row in NodeDof:
            assert relative_error(jac[row], numeric[row]) < TOL, (speed, row.name)


#: Coefficients per segment of the curved_contact tube (line, arc, Bezier, line): each boundary a jump.
ALONG_COEFFICIENTS = {
    "coulomb": ((0.2, 0.2), (0.6, 0.6), (0.1, 0.1), (0.9, 0.9)),
    "stribeck": ((0.2, 0.3), (0.6, 0.9), (0.1, 0.2), (0.5, 0.6)),
}


def _blend_points(tube: Tube) -> dict[str, tuple[float, int]]:
    """Arc lengths (m) inside the 5 mm blend of each boundary, off its centre, and the boundary's index."""
    ends = np.cumsum(tube.segment_lengths_m)
    return {"line_arc": (ends[0] + 1e-3, 1), "arc_bezier": (ends[1] - 1.5e-3, 2), "bezier_line": (ends[2] - 1e-3, 3)}


@pytest.mark.parametrize("friction", sorted(FRICTION_LAWS))
@pytest.mark.parametrize("boundary", ["line_arc", "arc_bezier", "bezier_line"])
def test_node_contact_jacobian_across_a_friction_blend(curved_contact, boundary, friction):
    """Within friction_blend_m of a boundary between segments of different coefficients the node's
    coefficients follow its foot point: jac against differences as above (full contact, left,
    sliding and near stick), and the sliding friction lies strictly between the two segments'."""
    model = curved_contact
    law = FRICTION_LAWS[friction]
    model.set_friction(FrictionLaw(law.model, law.kinetic_coefficient, law.static_coefficient, law.stribeck_speed_m_s,
                                   law.regularisation_s_m, ALONG_COEFFICIENTS[friction], 0.005))
    try:
        arc_length, index = _blend_points(model.tube)[boundary]
        point, tangent, normal = _pose(model.tube, arc_length, REGION_3)
        steps = np.array([H_LENGTH, H_LENGTH, H_SPEED, H_SPEED])
        for name, speed in TANGENTIAL_SPEEDS.items():
            x = np.array([*(point), *(speed * tangent + 0.01 * normal)])
            out, jac = _node_contact(model, x)
            numeric = central_difference(lambda y: _node_contact(model, y)[0][: DOFS_PER_NODE], x, steps)
            for row in NodeDof:
                assert relative_error(jac[row], numeric[row]) < TOL, (name, row.name)
            if name == "sliding":
                ratio = abs(out[K.NodeOut.FT] / out[K.NodeOut.FN])
                low, high = sorted((ALONG_COEFFICIENTS[friction][index - 1][0], ALONG_COEFFICIENTS[friction][index][0]))
                assert low + 0.01 < ratio < high - 0.01
    finally:
        model.set_friction(law)


@pytest.fixture(scope="module")
def steered_contact():
    """curved_contact's wire and wall in a tube whose arc is a bending section (kappa = 25 1/m at
    1.2 rad) being steered at 0.05 rad/s: its wall and the line after it move (a few mm/s)."""
    length = 0.048
    bending = BendingSection(1, length, 1.2, -3.0, 3.0, 1.0)
    tube = Tube(bending.segments_at((Line(0.05), Line(length), Line(0.1)), 1.2), INNER, OUTER)
    section = WireSection(1.0, 1e-3, 1e-3, 1e-9, 2e-3)
    model = InstrumentInTube(Instrument(0.1, 2, section), tube, ContactLaw(100.0, 1.0), FRICTION_LAWS["coulomb"],
                             bending=bending)
    model.set_bend(1.2, 0.05)
    return model


@pytest.mark.parametrize("friction", sorted(FRICTION_LAWS))
@pytest.mark.parametrize("side", [1.0, -1.0], ids=["left", "right"])
@pytest.mark.parametrize("where_m", [0.05 + 0.03, 0.05 + 0.048 + 0.02], ids=["in_the_section", "after_it"])
def test_node_contact_jacobian_on_a_moving_wall(steered_contact, where_m, side, friction):
    """With the wall moving (the section steered), jac against differences as above: the wall's
    velocity at the node depends on where its foot is and, after the section, on the node's
    position (the rigid rotation about the section's end)."""
    model = steered_contact
    model.set_friction(FRICTION_LAWS[friction])
    point, tangent, normal = _pose(model.tube, where_m, side * REGION_3)
    steps = np.array([H_LENGTH, H_LENGTH, H_SPEED, H_SPEED])
    for speed in TANGENTIAL_SPEEDS.values():
        x = np.array([*point, *(speed * tangent + side * 0.01 * normal)])
        out, jac = _node_contact(model, x)
        assert out[K.NodeOut.FN] < 0.0
        numeric = central_difference(lambda y: _node_contact(model, y)[0][: DOFS_PER_NODE], x, steps)
        for row in NodeDof:
            assert relative_error(jac[row], numeric[row]) < TOL, (speed, row.name)


# -- friction ---------------------------------------------------------------------------------


@pytest.mark.parametrize("friction", sorted(FRICTION_LAWS))
def test_friction_ratio_slope(friction):
    """dg/dv_t against differences of g from sticking through the Stribeck dip to sliding, both
    directions; the block is the slope over all speeds (its largest entry is mu c_v at v_t = 0)."""
    law = FRICTION_LAWS[friction]
    args = (int(law.model), law.kinetic_coefficient, law.static_coefficient, law.stribeck_speed_m_s, law.regularisation_s_m)
    speeds = np.array([0.0, 0.1, 0.5, 1.0, 2.0, 5.0, 20.0]) / C_V
    speeds = np.concatenate([-speeds[1:], speeds])
    analytic = np.array([friction_ratio(v, *args)[1] for v in speeds])
    numeric = np.array([central_difference(lambda x: np.array([friction_ratio(x[0], *args)[0]]), np.array([v]), [H_SPEED])[0, 0]
                        for v in speeds])
    assert relative_error(analytic, numeric) < TOL


# -- the assembled tangent -------------------------------------------------------------------------


#: Element stiffnesses of one order with the wall's (EA/l0 ~ 12 EI/l0^3 ~ k), a wire radius of
#: the order of the clearance and strong material damping, so that every term of the tangent,
#: the damping's dependence on q through D(q) included, stands well above TOL of the whole.
BALANCED = WireSection(axial_stiffness_n=50.0, bending_stiffness_nm2=1e-3, mass_per_length_kg_m=1e-3,
                       rotary_inertia_kg_m=1e-9, diameter_m=2e-3)
ELEMENT_M = 0.03
#: Radial offset of each node (m, left of the centre line > 0), from the proximal node (in the
#: guide) to the tip: nodes in the transition and full regions on both sides of the line, the arc
#: and the Bezier curve, and some free.
OFFSETS = [0.0, -FREE, REGION_2, REGION_2, -REGION_3, -REGION_2, REGION_3, FREE,
           REGION_2, -REGION_3, REGION_3, -REGION_2, REGION_2]
FIRST_NODE_M = 0.015  #: arc length of the proximal node; the others follow every ELEMENT_M


@pytest.fixture(scope="module")
def wire_in_tube():
    """The balanced wire, material damping on, in a line-arc-Bezier tube with a tip spring."""
    tube = _tube_with_bezier(Arc(0.15, 1.0), 0.1)
    n_elements = len(OFFSETS) - 1
    return InstrumentInTube(
        Instrument(n_elements * ELEMENT_M, n_elements, BALANCED), tube, ContactLaw(1e3, 1.0), FRICTION_LAWS["coulomb"],
        tip_load=TipSpring(200.0, (0.4, -0.05)), material_damping_s=1e-2,
    )


def _configuration(model: InstrumentInTube, tangential_speed: float) -> tuple[np.ndarray, np.ndarray]:
    """Nodes at OFFSETS along the centre line, turned up to 0.3 rad from it; velocities of 0.1 m/s
    and 3 rad/s, except at the contact nodes: the tangential speed (either way) and 0.01 m/s
    into the wall."""
    rng = np.random.default_rng(5)
    q, v = np.zeros(model.instrument.n_dofs), np.zeros(model.instrument.n_dofs)
    for node, offset in enumerate(OFFSETS):
        point, tangent, normal = _pose(model.tube, FIRST_NODE_M + node * ELEMENT_M, offset)
        base = DOFS_PER_NODE * node
        q[base + NodeDof.X], q[base + NodeDof.Y] = point
        q[base + NodeDof.PHI] = math.atan2(tangent[1], tangent[0]) + rng.uniform(-0.3, 0.3)
        if abs(offset) >= INNER:
            velocity = rng.choice([-1.0, 1.0]) * tangential_speed * tangent + math.copysign(0.01, offset) * normal
        else:
            velocity = rng.normal(0.0, 0.1, 2)
        v[base + NodeDof.X], v[base + NodeDof.Y] = velocity
        v[base + NodeDof.PHI] = rng.normal(0.0, 3.0)
    return q, v


def _assemble(model: InstrumentInTube, q: np.ndarray, v: np.ndarray, coef_k: float, coef_c: float) -> K.Workspace:
    ws = K.Workspace(model.instrument.n_dofs)
    K.assemble(q, v, model._prm, model._l0, model._seg_type, model._seg_par, coef_k, coef_c,
               ws.residual, ws.band, ws.scratch, ws.node_out, ws.node_trig, ws.node_jac)
    return ws


def _dense(band: np.ndarray) -> np.ndarray:
    n = band.shape[0]
    dense = np.zeros((n, n))
    for i in range(n):
        for j in range(max(0, i - K.KL), min(n, i + K.KU + 1)):
            dense[i, j] = band[i, j - i + K.KL]
    return dense


@pytest.mark.parametrize("regime", sorted(TANGENTIAL_SPEEDS))
@pytest.mark.parametrize("friction", sorted(FRICTION_LAWS))
def test_assembled_tangent(wire_in_tube, friction, regime):
    """The band of `assemble` with (coef_k, coef_c) = (1, 0) is d(residual)/dq and with (0, 1)
    d(residual)/dv: each against differences of the residual, the block being the whole matrix."""
    model = wire_in_tube
    model.set_friction(FRICTION_LAWS[friction])
    q, v = _configuration(model, TANGENTIAL_SPEEDS[regime])
    ws = _assemble(model, q, v, 1.0, 0.0)
    regions = ws.node_out[:, K.NodeOut.REGION]
    expected = [ContactRegion.FREE if abs(w) < INNER else (ContactRegion.TRANSITION if abs(w) <= OUTER else ContactRegion.FULL)
                for w in OFFSETS]
    np.testing.assert_array_equal(regions, expected)
    in_contact = regions >= ContactRegion.TRANSITION
    assert np.all(ws.node_out[in_contact, K.NodeOut.FN] < 0.0)
    kinds = {_segment_kind(model.tube, q[DOFS_PER_NODE * node : DOFS_PER_NODE * node + 2]) for node in np.flatnonzero(in_contact)}
    assert kinds == {SegmentKind.LINE, SegmentKind.ARC, SegmentKind.BEZIER}

    q_steps = np.tile([H_LENGTH, H_LENGTH, H_ANGLE], len(OFFSETS))
    v_steps = np.tile([H_SPEED, H_SPEED, H_RATE], len(OFFSETS))
    d_dq = central_difference(lambda x: _assemble(model, x, v, 0.0, 0.0).residual.copy(), q, q_steps)
    d_dv = central_difference(lambda x: _assemble(model, q, x, 0.0, 0.0).residual.copy(), v, v_steps)
    assert relative_error(_dense(ws.band), d_dq) < TOL
    assert relative_error(_dense(_assemble(model, q, v, 0.0, 1.0).band), d_dv) < TOL
