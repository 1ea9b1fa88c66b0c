"""Finite-difference checks of the spatial model's Newton Jacobian (physics/spatial/kernels.py) and
of its nodal contact Jacobian (physics/spatial/contact.py).

The unknowns are the nodes' step increments Delta (translation, rotation vector); the residual is
inertia + internal (with material damping) - contact - tip spring forces at the trial state the
increments give. Each check compares an analytic block with central differences and fails when the
largest difference exceeds TOL times the largest entry of that block.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from flex_instrument_sim.physics.beam import Instrument
from flex_instrument_sim.physics.centre_line import CLOSEST_3D, closest_point_3d_kernel
from flex_instrument_sim.physics.contact import ContactLaw, ContactRegion, FrictionLaw, FrictionModel
from flex_instrument_sim.physics.drive import TipSpring
from flex_instrument_sim.physics.materials import PAPER_MATERIALS, WireSection
from flex_instrument_sim.physics.model import InitialShape, InitialState, SolverSettings
from flex_instrument_sim.physics.segments import BendingSection
from flex_instrument_sim.physics.spatial import kernels as K
from flex_instrument_sim.physics.contact import with_friction_along
from flex_instrument_sim.physics.spatial.bending import wall_velocity
from flex_instrument_sim.physics.spatial.contact import N_CONTACT_OUT, ContactOut, N_CONTACT_WORK, N_CONTACT_WRT, node_contact
from flex_instrument_sim.physics.spatial.element import DOFS_PER_NODE, P_ROT
from flex_instrument_sim.physics.spatial.model import SpatialInstrumentInTube
from flex_instrument_sim.physics.spatial.rotation import left_jacobian, rotate_quaternion
from flex_instrument_sim.physics.spatial.section import SpatialSection
from flex_instrument_sim.physics.tube import Arc, Line, Tube

TOL = 1e-5  #: largest difference allowed, relative to the largest entry of the block
ROW_FLOOR = 1e-2
H_LENGTH = 1e-9  #: m
H_ANGLE = 1e-8  #: rad
PLANE_RAD = math.radians(35.0)  #: a tube plane off both XY and XZ, so that no component is zero by symmetry
TUBE = Tube([Line(0.1), Arc(0.5, -math.pi / 2, PLANE_RAD), Line(0.3)], 0.002, 0.0025)
STRIBECK = FrictionLaw(FrictionModel.STRIBECK, 0.3, 0.4, 1e-3, 1e3)


#: Stiffnesses so small that the rotary inertia (with its gyroscopic part) dominates its blocks.
SOFT = SpatialSection(1e-6, 1.3e-12, 1e-12, 1e-12)


#: A bending section of 0.2 m in the plane PLANE_RAD at -1 rad, between the two lines of TUBE.
BENDING = BendingSection(1, 0.2, -1.0, -3.0, 3.0, 10.0, PLANE_RAD)


def _model(soft: bool = False, steered: bool = False) -> SpatialInstrumentInTube:
    section = WireSection.round_wire(PAPER_MATERIALS["stainless_steel"], 0.0005)
    tube = Tube(BENDING.segments_at((Line(0.1), Line(0.2), Line(0.3)), BENDING.angle_rad), 0.002, 0.0025) \
        if steered else TUBE
    model = SpatialInstrumentInTube(
        Instrument(0.5, 5, section), tube, ContactLaw(1e6, 10.0), STRIBECK, tip_load=TipSpring(3.0, (0.3, -0.1)),
        solver=SolverSettings(spectral_radius=0.6), initial=InitialState(InitialShape.STRAIGHT, 0.4),
        material_damping_s=1e-3, section=SOFT if soft else None, bending=BENDING if steered else None)
    if steered:  # the wall moves at up to ~0.2 m/s where the wire touches it
        model.set_bend(BENDING.angle_rad, 0.7)
        model.set_bend_plane(PLANE_RAD, -0.4)
    return model


def _disturbed(model: SpatialInstrumentInTube, rng: np.random.Generator, spin_rad_s: float, walls: bool) -> None:
    """Nodes pushed off the centre line (into the wall's regions if walls), turned, moving and
    accelerating."""
    n = model.n_nodes
    model.initial = InitialState(InitialShape.CENTRE_LINE, 0.4)
    model._pos[0], model._quat[0] = model.initial_nodes()  # on the centre line (not settled)
    offsets = np.linspace(0.0021, 0.0027, n) if walls else np.full(n, 0.001)  # transition and full contact, or free
    frames = model.node_frames()  # on the centre line: e_x along it
    for node in range(1, n):
        turn = rng.uniform(0.0, 2.0 * math.pi)
        direction = math.cos(turn) * frames[node][:, 1] + math.sin(turn) * frames[node][:, 2]
        model.positions_m[node] += offsets[node] * direction
        rotate_quaternion(rng.normal(scale=0.3, size=3), model.orientations[node])
    dofs = model._dofs
    dofs[K.Row.V] = rng.normal(scale=2e-3, size=model.n_dofs)
    dofs[K.Row.V, P_ROT::DOFS_PER_NODE] *= spin_rad_s / 2e-3
    dofs[K.Row.A] = rng.normal(scale=1e-2, size=model.n_dofs)
    dofs[K.Row.ABAR] = rng.normal(scale=1e-2, size=model.n_dofs)
    model._step[K.StepSetting.H] = 1e-3


def _residual(model: SpatialInstrumentInTube, increment: np.ndarray) -> np.ndarray:
    model._dofs[K.Row.INCREMENT] = increment
    K.evaluate_scratch(model._dofs, model._pos, model._quat, model._frames, model._prm, model._l0, model._seg_type,
                       model._seg_par, model._step, True, model._scratch, model._node_out, model._node_jac)
    return model._dofs[K.Row.RESIDUAL].copy()


def _jacobian(model: SpatialInstrumentInTube, increment: np.ndarray) -> np.ndarray:
    _residual(model, increment)
    K.jacobian_scratch(model._dofs, model._pos, model._frames, model._prm, model._l0, model._step, True, model._band,
                       model._scratch, model._node_out, model._node_jac)
    n = model.n_dofs
    dense = np.zeros((n, n))
    for i in range(n):
        for j in range(max(0, i - K.KL), min(n, i + K.KU + 1)):
            dense[i, j] = model._band[i, j - i + K.KL]
    return dense


def _central(f, x: np.ndarray, steps: np.ndarray) -> np.ndarray:
    columns = []
    for j, h in enumerate(steps):
        up, down = x.copy(), x.copy()
        up[j] += h
        down[j] -= h
        columns.append((f(up) - f(down)) / (2.0 * h))
    return np.stack(columns, axis=-1)


@pytest.fixture(scope="module", params=["walls", "inertia", "steered"])
def disturbed_jacobians(request) -> tuple[np.ndarray, np.ndarray, SpatialInstrumentInTube]:
    """walls: the paper's wire pressed into the wall; inertia: a soft wire spinning fast (the
    rotary inertia's blocks then dominate); steered: walls, in a bending section whose angle and
    plane turn (the wall's velocity, in the section and after it, depends on where the node is)."""
    soft = request.param == "inertia"
    model = _model(soft, steered=request.param == "steered")
    _disturbed(model, np.random.default_rng(7), 1e3 if soft else 2.0, walls=not soft)
    increment = np.random.default_rng(8).normal(scale=1e-4, size=model.n_dofs)
    steps = np.tile([H_LENGTH] * 3 + [H_ANGLE] * 3, model.n_nodes)
    numeric = _central(lambda inc: _residual(model, inc), increment, steps)
    return _jacobian(model, increment), numeric, model


def test_the_disturbed_state_touches_the_wall_in_both_regions(disturbed_jacobians):
    _, _, model = disturbed_jacobians
    if model.section is SOFT:
        pytest.skip("the soft wire is kept off the wall")
    regions = set(model._node_out[:, ContactOut.REGION].astype(int))
    assert {ContactRegion.TRANSITION, ContactRegion.FULL} <= regions, regions
    if model.bending is not None:  # nodes touch the moving wall in the section and after it
        touching = np.flatnonzero(model._node_out[:, ContactOut.FN] != 0.0)
        arc_lengths = [model.tube.closest_point_3d(model._pos[1, node]).arc_length_m for node in touching]
        assert any(0.1 < s < 0.3 for s in arc_lengths) and any(s > 0.3 for s in arc_lengths), arc_lengths


@pytest.mark.parametrize("rows", ["translation", "rotation"])
@pytest.mark.parametrize("columns", ["translation", "rotation"])
@pytest.mark.parametrize("offset", [0, 1])  # diagonal node blocks and the next node's
def test_model_jacobian_blocks_match_central_differences(disturbed_jacobians, rows, columns, offset):
    analytic, numeric, model = disturbed_jacobians
    r0 = 0 if rows == "translation" else P_ROT
    c0 = 0 if columns == "translation" else P_ROT
    for node in range(model.n_nodes - offset):
        r = slice(DOFS_PER_NODE * node + r0, DOFS_PER_NODE * node + r0 + 3)
        c = slice(DOFS_PER_NODE * (node + offset) + c0, DOFS_PER_NODE * (node + offset) + c0 + 3)
        # A block below ROW_FLOOR of its rows' largest entry is held to that floor (there central
        # differences see round-off of the rows' larger terms; such a block hardly moves Newton).
        scale = max(np.abs(numeric[r, c]).max(), ROW_FLOOR * np.abs(numeric[r]).max())
        assert np.abs(analytic[r, c] - numeric[r, c]).max() <= TOL * scale, (node, rows, columns)


@pytest.mark.parametrize("node", [2, 4])
def test_model_jacobian_check_catches_a_missing_left_jacobian(disturbed_jacobians, node):
    """The rotation columns without the factor J_l(Delta) (the frame taken to turn by Delta
    itself) fail the check: the check sees an error of the order |Delta| = 1e-4."""
    analytic, numeric, model = disturbed_jacobians
    c = slice(DOFS_PER_NODE * node + P_ROT, DOFS_PER_NODE * node + P_ROT + 3)
    J = np.zeros((3, 3))
    left_jacobian(model._dofs[K.Row.INCREMENT, c].copy(), J)
    wrong = analytic[:, c] @ np.linalg.inv(J)
    assert np.abs(wrong - numeric[:, c]).max() > TOL * np.abs(numeric[:, c]).max()


#: STRIBECK with coefficients per segment of TUBE (line, arc, line), blended over 5 mm.
ALONG = FrictionLaw(FrictionModel.STRIBECK, 0.3, 0.4, 1e-3, 1e3, ((0.3, 0.4), (0.6, 0.9), (0.1, 0.2)), 0.005)
ALONG_TABLE = with_friction_along(TUBE.segment_params_3d, ALONG, TUBE.segment_lengths_m)


def _contact(p, v, w, along=False):
    foot = np.zeros(CLOSEST_3D)
    closest_point_3d_kernel(p[0], p[1], p[2], TUBE.segment_types_3d, TUBE.segment_params_3d, np.zeros(6), foot)
    prm = np.array([0.002, 0.0025, 1e6, 10.0, int(STRIBECK.model), 0.3, 0.4, 1e-3, 1e3, 0.25e-3, float(along), 0.005])
    jac, out = np.zeros((6, N_CONTACT_WRT)), np.zeros(N_CONTACT_OUT)
    table = ALONG_TABLE if along else TUBE.segment_params_3d
    node_contact(p, v, w, foot, prm, table, jac, np.zeros((N_CONTACT_WORK, N_CONTACT_WRT)), out)
    return out.copy(), jac


@pytest.mark.parametrize("arc_length_m", [0.1 + 1e-3, 0.1 + 0.5 * math.pi / 2 - 1.5e-3])
def test_contact_jacobian_across_a_friction_blend(arc_length_m):
    """Within 5 mm of a boundary between segments of different coefficients (line to arc, arc to
    line): the Jacobian against central differences, and the sliding friction's ratio |F_t| / |F_n|
    strictly between the two segments' mu_c (slip far above the Stribeck speed)."""
    centre, frame = TUBE.pose_at_3d(arc_length_m)
    p = centre + 0.0024 * (math.cos(0.4) * frame[:, 1] + math.sin(0.4) * frame[:, 2])
    v, w = 0.05 * frame[:, 0] + np.array([1e-3, -2e-3, 0.5e-3]), np.array([3.0, -1.0, 2.0])
    state = np.concatenate([p, v, w])
    split = lambda x: (x[:3], x[3:6], x[6:])
    out, analytic = _contact(*split(state), along=True)
    numeric = _central(lambda x: _contact(*split(x), along=True)[0][:6], state, np.array([H_LENGTH] * 3 + [1e-8] * 6))
    for rows in (slice(0, 3), slice(3, 6)):
        for cols in (slice(0, 3), slice(3, 6), slice(6, 9)):
            scale = np.abs(numeric[rows, cols]).max()
            assert np.abs(analytic[rows, cols] - numeric[rows, cols]).max() <= TOL * scale, (rows, cols)
    ratio = abs(out[ContactOut.FT] / out[ContactOut.FN])
    other = 0.3 if arc_length_m < 0.2 else 0.1  # the line's before the arc, the one's after it
    assert other + 0.01 < ratio < 0.6 - 0.01


@pytest.mark.parametrize("offset_m", [0.00205, 0.0024, 0.0027])
def test_contact_jacobian_matches_central_differences(offset_m):
    """A node on the arc, off the centre line in a skew direction, sliding and spinning."""
    centre, frame = TUBE.pose_at_3d(0.3)  # on the arc
    side, other = frame[:, 1], frame[:, 2]
    p = centre + offset_m * (math.cos(0.4) * side + math.sin(0.4) * other)
    v, w = np.array([1e-3, -2e-3, 0.5e-3]), np.array([3.0, -1.0, 2.0])
    state = np.concatenate([p, v, w])
    split = lambda x: (x[:3], x[3:6], x[6:])
    _, analytic = _contact(*split(state))
    numeric = _central(lambda x: _contact(*split(x))[0][:6], state, np.array([H_LENGTH] * 3 + [1e-8] * 6))
    for rows in (slice(0, 3), slice(3, 6)):
        for cols in (slice(0, 3), slice(3, 6), slice(6, 9)):
            scale = np.abs(numeric[rows, cols]).max()
            assert np.abs(analytic[rows, cols] - numeric[rows, cols]).max() <= TOL * scale, (rows, cols)


@pytest.mark.parametrize("arc_length_m", [0.22, 0.37], ids=["in_the_section", "after_it"])
@pytest.mark.parametrize("which", ["angle", "plane"])
def test_wall_velocity_is_the_rate_of_the_walls_material_point(arc_length_m, which):
    """bending.wall_velocity at a point off the centre line (2.2 mm, toward a direction off n and
    b) with a unit rate of the angle or of the plane, against central differences (1e-6 rad) of
    that material point (its arc length and its offset in the carried frame kept) on the tubes
    the chain packs at the neighbouring angles or planes: within 1e-7 relative."""
    model = _model(steered=True)
    segments, angle, plane = model.tube.segments, BENDING.angle_rad, PLANE_RAD
    point, frame = model.tube.pose_at_3d(arc_length_m)
    local = np.array([0.0, 0.0022 * math.cos(0.7), 0.0022 * math.sin(0.7)])
    p = point + frame @ local

    def material_point(angle_rad: float, plane_rad: float) -> np.ndarray:
        moved, moved_frame = Tube(BENDING.segments_at(segments, angle_rad, plane_rad), 0.002, 0.0025).pose_at_3d(
            arc_length_m)
        return moved + moved_frame @ local

    step = 1e-6
    if which == "angle":
        model.set_bend(angle, 1.0)
        model.set_bend_plane(plane, 0.0)
        expected = (material_point(angle + step, plane) - material_point(angle - step, plane)) / (2 * step)
    else:
        model.set_bend(angle, 0.0)
        model.set_bend_plane(plane, 1.0)
        expected = (material_point(angle, plane + step) - material_point(angle, plane - step)) / (2 * step)
    foot = np.zeros(CLOSEST_3D)
    closest_point_3d_kernel(p[0], p[1], p[2], model._seg_type, model._seg_par, np.zeros(6), foot)
    velocity, gradient = np.zeros(3), np.zeros((3, 3))
    assert wall_velocity(p, foot, model._bend_prm, velocity, gradient)
    assert np.linalg.norm(expected) > 1e-3
    assert np.abs(velocity - expected).max() < 1e-7 * np.linalg.norm(expected)
