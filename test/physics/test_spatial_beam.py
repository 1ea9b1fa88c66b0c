"""Known answers of the spatial cantilever (MODEL.md §8 and §9), and its planar reduction."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq
from scipy.spatial.transform import Rotation

from flex_instrument_sim.physics import ConstantTipForce
from flex_instrument_sim.physics.spatial import SpatialCantilever, SpatialSection, SpatialTipLoad
from flex_instrument_sim.physics.spatial.element import DOFS_PER_NODE, Axis

from test_beam import ELASTICA


@pytest.fixture(scope="module")
def section(steel) -> SpatialSection:
    """The paper's steel wire, GJ from nu = 0.3 (4.72e-4 N m^2)."""
    return SpatialSection.round_wire(steel)


def _tip_angle(beam: SpatialCantilever, bending_axis: int) -> float:
    """Angle (rad) of the tip's e_x from +X, turning toward the tube axis bending_axis (Y or Z)."""
    tangent = beam.node_frames()[-1][:, Axis.X]
    return math.atan2(tangent[bending_axis], tangent[Axis.X])


@pytest.mark.parametrize("n_elements", [1, 3, 10])
def test_torsion_of_a_straight_wire(section, n_elements):
    """A tip moment M about the axis twists the wire by M L / (G J) (MODEL.md §9: 0.106 rad), at
    any element count, and nothing else moves."""
    length, moment = 0.5, 1e-4
    beam = SpatialCantilever(length, n_elements, section, SpatialTipLoad(moment_nm=(moment, 0.0, 0.0)))
    beam.solve_static()
    expected = moment * length / section.torsional_stiffness_nm2
    assert expected == pytest.approx(0.106, abs=5e-4)
    rotation = beam.tip_rotation_vector_rad()
    assert rotation[Axis.X] == pytest.approx(expected, rel=1e-6)
    assert np.max(np.abs(rotation[[Axis.Y, Axis.Z]])) < 1e-12
    np.testing.assert_allclose(beam.positions_m[:, Axis.X], np.linspace(-length, 0.0, n_elements + 1), atol=1e-15)
    assert np.max(np.abs(beam.positions_m[:, [Axis.Y, Axis.Z]])) < 1e-15


@pytest.mark.parametrize("direction", [(0.0, 1.0, 0.0), (0.0, 0.0, 1.0), (0.0, 0.6, -0.8)], ids=["y", "z", "yz"])
def test_linear_cantilever_tip_deflection(section, direction):
    """A small tip force F along a lateral direction: the tip moves by F L^3 / (3 EI) along it and
    turns by F L^2 / (2 EI) about the axis normal to it (a combined y/z force: the vector sum)."""
    EI, length, load = section.bending_stiffness_z_nm2, 1.0, 1e-7
    force = load * np.array(direction)
    beam = SpatialCantilever(length, 4, section, SpatialTipLoad(force_n=tuple(force)))
    beam.solve_static()
    tip = beam.positions_m[-1]  # it starts at the origin
    np.testing.assert_allclose(tip[1:], force[1:] * length**3 / (3 * EI), rtol=1e-3, atol=1e-3 * load / EI)
    rotation = beam.tip_rotation_vector_rad()
    expected_rotation = np.cross([1.0, 0.0, 0.0], force) * length**2 / (2 * EI)
    np.testing.assert_allclose(rotation, expected_rotation, rtol=1e-3, atol=1e-3 * load / EI)


def _elastica_out_of_plane(section: SpatialSection, alpha: float, n_elements: int) -> np.ndarray:
    """(u/L, w/L, tip angle) of the clamped elastica under a dead tip force alpha EI / L^2 along Z."""
    EI = section.bending_stiffness_y_nm2
    beam = SpatialCantilever(1.0, n_elements, section, SpatialTipLoad(force_n=(0.0, 0.0, alpha * EI)))
    beam.solve_static(load_steps=10)
    tip = beam.positions_m[-1]
    return np.array([-tip[Axis.X], tip[Axis.Z], _tip_angle(beam, Axis.Z)])


@pytest.mark.parametrize("alpha", sorted(ELASTICA))
def test_elastica_out_of_the_plane_within_half_a_percent_with_20_elements(section, alpha):
    np.testing.assert_allclose(_elastica_out_of_plane(section, alpha, 20), ELASTICA[alpha], rtol=5e-3)


def test_elastica_error_falls_as_h_squared(section):
    exact = np.array(ELASTICA[5.0])
    errors = [np.max(np.abs(_elastica_out_of_plane(section, 5.0, n) - exact) / exact) for n in (5, 10, 20)]
    orders = [math.log2(errors[i] / errors[i + 1]) for i in range(2)]
    assert all(1.7 < order < 2.5 for order in orders), (errors, orders)


@pytest.mark.parametrize("load", [(0.0, 5.0, 0.0), (-1.0, 2.0, 1.5)], ids=["elastica", "force_and_moment"])
def test_planar_reduction(free_beam, section, load):
    """Loaded in the XY plane (force fx, fy and moment mz, in units of EI/L^2 and EI/L), the spatial
    cantilever is the planar model's: every node's position and angle within 1e-6 of the largest
    displacement and angle, and nothing leaves the plane."""
    n, length = 10, 1.0
    EI = section.bending_stiffness_z_nm2
    fx, fy, mz = load[0] * EI / length**2, load[1] * EI / length**2, load[2] * EI / length
    planar = free_beam(n, length, tip_load=ConstantTipForce((fx, fy), moment_nm=mz))
    planar.solve_static(load_steps=10)
    expected = planar.output()
    spatial = SpatialCantilever(length, n, section, SpatialTipLoad(force_n=(fx, fy, 0.0), moment_nm=(0.0, 0.0, mz)))
    spatial.solve_static(load_steps=10)
    displacement = expected.node_positions_m - spatial.positions_m[0] - np.linspace([0, 0, 0], [length, 0, 0], n + 1)
    largest = np.max(np.abs(displacement))
    assert np.max(np.abs(spatial.positions_m - expected.node_positions_m)) < 1e-6 * largest
    frames = spatial.node_frames()
    angles = np.unwrap(np.arctan2(frames[:, Axis.Y, Axis.X], frames[:, Axis.X, Axis.X]))
    assert np.max(np.abs(angles - expected.node_angles_rad)) < 1e-6 * np.max(np.abs(expected.node_angles_rad))
    assert np.max(np.abs(frames[:, Axis.Z, Axis.Z] - 1.0)) < 1e-15


@pytest.mark.parametrize("axis", [(0.0, 0.0, 1.0), (0.0, 1.0, 0.0), (0.0, -0.6, 0.8)], ids=["z", "y", "oblique"])
def test_pure_end_moment_bends_into_a_circle(section, axis):
    """A tip moment M = phi EI / L about a lateral axis bends the wire into a circle of radius EI/M
    in the plane normal to that axis; error bounds as the planar test's (second order per element)."""
    n, length, phi = 20, 1.0, math.pi / 2
    EI = section.bending_stiffness_z_nm2
    axis = np.array(axis)
    beam = SpatialCantilever(length, n, section, SpatialTipLoad(moment_nm=tuple(phi * EI / length * axis)))
    beam.solve_static(load_steps=8)
    radius = length / phi
    lateral = np.cross(axis, [1.0, 0.0, 0.0])  # toward the centre of the circle
    nodes = beam.positions_m - beam.positions_m[0]
    bound = 0.2 * phi**3 / n**2 * length
    expected_tip = radius * math.sin(phi) * np.array([1.0, 0.0, 0.0]) + radius * (1 - math.cos(phi)) * lateral
    np.testing.assert_allclose(nodes[-1], expected_tip, atol=bound)
    np.testing.assert_allclose(np.linalg.norm(nodes - radius * lateral, axis=1), radius, atol=bound)
    assert np.max(np.abs(nodes @ axis)) < 1e-12
    np.testing.assert_allclose(beam.tip_rotation_vector_rad(), phi * axis, atol=0.6 * phi**3 / n**2)


def _helix_errors(section: SpatialSection, n_elements: int) -> tuple[float, float]:
    """Largest node position error (m) and tip frame error (rad) of a wire of length 1 m under a
    dead end moment M at 45 deg between its axis X and Z, against the Kirchhoff rod's closed form.

    The internal moment is M everywhere, so the tangent precesses about a = M/|M| at the rate
    omega = |M|/EI (t' = M x t / EI): the centre line is a helix about a through the clamp, and the
    node frame turns as Rot(a, omega s) Rot(X, c s) with the extra twist rate
    c = (M . t)(1/GJ - 1/EI) of a wire whose GJ differs from its EI."""
    length, beta = 1.0, math.pi / 4
    EI, GJ = section.bending_stiffness_z_nm2, section.torsional_stiffness_nm2
    axis = np.array([math.cos(beta), 0.0, math.sin(beta)])
    omega = math.pi / length  # half a turn about the axis
    moment = omega * EI * axis
    twist_rate = omega * EI * math.cos(beta) * (1.0 / GJ - 1.0 / EI)
    beam = SpatialCantilever(length, n_elements, section, SpatialTipLoad(moment_nm=tuple(moment)))
    beam.solve_static(load_steps=8)
    across = np.array([math.sin(beta), 0.0, -math.cos(beta)])  # X = cos(beta) axis + sin(beta) across
    s = np.linspace(0.0, length, n_elements + 1)[:, None]
    expected = (s * math.cos(beta) * axis + math.sin(beta) / omega
                * (np.sin(omega * s) * across + (1.0 - np.cos(omega * s)) * np.cross(axis, across)))
    nodes = beam.positions_m - beam.positions_m[0]
    tip_frame = (Rotation.from_rotvec(omega * length * axis) * Rotation.from_rotvec([twist_rate * length, 0.0, 0.0])).as_matrix()
    frame_error = Rotation.from_matrix(beam.node_frames()[-1].T @ tip_frame).magnitude()
    return float(np.max(np.abs(nodes - expected))), float(frame_error)


def test_skew_end_moment_twists_the_wire_into_a_helix(section):
    """Bending and torsion coupled at large rotation (omega L = pi, GJ = EI / 1.3): the centre line
    and the tip frame within the planar circle test's bounds at 20 elements, the error falling as h^2."""
    coarse, fine = _helix_errors(section, 20), _helix_errors(section, 40)
    turn, n = math.pi, 20
    assert coarse[0] < 0.2 * turn**3 / n**2 and coarse[1] < 0.6 * turn**3 / n**2, coarse
    assert all(3.5 < c / f < 4.5 for c, f in zip(coarse, fine)), (coarse, fine)


def _critical_load_factor(section: SpatialSection, n_elements: int) -> float:
    """Smallest P L^2 / EI_y at which the tangent of the axially compressed cantilever loses
    positive definiteness (the clamped node's dofs removed)."""
    length = 1.0
    EI = section.bending_stiffness_y_nm2

    def smallest_eigenvalue(factor: float) -> float:
        beam = SpatialCantilever(length, n_elements, section, SpatialTipLoad(force_n=(-factor * EI / length**2, 0.0, 0.0)))
        beam.solve_static()
        stiffness = beam.internal_force()[1][DOFS_PER_NODE:, DOFS_PER_NODE:]
        return float(np.linalg.eigvalsh(0.5 * (stiffness + stiffness.T))[0])

    return brentq(smallest_eigenvalue, 1.0, 4.0, xtol=1e-10)


def test_buckling_out_of_the_plane_one_and_four_elements(section):
    """With EI_y = EI_z / 2 the wire buckles out of the XY plane at pi^2 EI_y / (4 L^2): the
    geometric stiffness and the second-order elongation of the out-of-plane pair give SPACAR's
    planar numbers (MODEL.md §8: 2.486 with one element, 2.4675 with four)."""
    weak = SpatialSection(section.axial_stiffness_n, 0.5 * section.bending_stiffness_z_nm2,
                          section.bending_stiffness_z_nm2, section.torsional_stiffness_nm2)
    assert _critical_load_factor(weak, 1) == pytest.approx(2.486, abs=1e-3)
    assert _critical_load_factor(weak, 4) == pytest.approx(math.pi**2 / 4, rel=1e-4)
