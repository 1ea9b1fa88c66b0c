"""The SPACAR planar element and the static checks of MODEL.md §8 (known answers)."""

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from flex_instrument_sim.physics import ConstantTipForce, DriveSetpoint, SolverSettings
from flex_instrument_sim.physics.beam import element_deformation



def _deformation(q, l0=0.1):
    e, D, H = np.zeros(3), np.zeros((3, 6)), np.zeros((3, 6, 6))
    element_deformation(*q, l0, e, D, H)
    return e, D, H


def test_element_derivatives_match_finite_differences():
    rng = np.random.default_rng(1)
    for _ in range(20):
        q = np.array([0.0, 0.0, 0.0, 0.1, 0.0, 0.0]) + rng.normal(0, [0.01, 0.01, 0.3, 0.01, 0.01, 0.3])
        e, D, H = _deformation(q)
        step = 1e-6
        for j in range(6):
            dq = np.zeros(6)
            dq[j] = step
            ep, Dp, _ = _deformation(q + dq)
            em, Dm, _ = _deformation(q - dq)
            np.testing.assert_allclose(D[:, j], (ep - em) / (2 * step), atol=1e-8)
            np.testing.assert_allclose(H[:, :, j], (Dp - Dm) / (2 * step), atol=1e-6)


def test_constant_curvature_deformations_and_second_order_elongation():
    """A chord of a circle of curvature kappa: e2 = e3 = -kappa l0^2 / 2 (to first order) and
    e1 = arc - l0 ~ 0: the second-order term makes up the chord shortening kappa^2 l^3/24."""
    kappa, l0 = 2.0, 0.1
    half = 0.5 * kappa * l0
    chord = 2.0 / kappa * math.sin(half)
    q = [0.0, 0.0, -half, chord, 0.0, half]  # turning left: positive curvature
    e, _, _ = _deformation(q, l0)
    assert e[1] == pytest.approx(e[2], rel=1e-12)
    assert e[1] == pytest.approx(-kappa * l0**2 / 2, rel=(kappa * l0) ** 2 / 12 + 1e-6)
    # Without the term e1 would be the shortening itself; with it, only a fourth-order rest.
    assert abs(e[0]) < 1e-2 * (kappa**2 * l0**3 / 24)


def test_linear_cantilever_tip_deflection_and_angle(free_beam, steel):
    EI = steel.bending_stiffness_nm2
    length, load = 1.0, 1e-7
    beam = free_beam(4, length, tip_load=ConstantTipForce((0.0, load)))
    beam.solve_static()
    out = beam.output()
    w = out.tip_position_m[1]
    assert w == pytest.approx(load * length**3 / (3 * EI), rel=1e-4)
    assert out.tip_angle_rad == pytest.approx(load * length**2 / (2 * EI), rel=1e-4)


ELASTICA = {  # alpha = P L^2 / EI: (u/L, w/L, tip angle) of the clamped elastica, dead normal load
    1.0: (0.05643, 0.30172, 0.46135),
    2.0: (0.16064, 0.49346, 0.78175),
    5.0: (0.38763, 0.71379, 1.21537),
    10.0: (0.55500, 0.81061, 1.43029),
}


def _elastica(free_beam, alpha, n_elements):
    EI = free_beam(1).instrument.section.bending_stiffness_nm2
    beam = free_beam(n_elements, 1.0, tip_load=ConstantTipForce((0.0, alpha * EI)))
    beam.solve_static(load_steps=10)
    out = beam.output()
    tip = out.tip_position_m
    return np.array([1.0 - (tip[0] - beam.q[0]), tip[1], out.tip_angle_rad])


@pytest.mark.parametrize("alpha", sorted(ELASTICA))
def test_elastica_within_half_a_percent_with_20_elements(alpha, free_beam):
    np.testing.assert_allclose(_elastica(free_beam, alpha, 20), ELASTICA[alpha], rtol=5e-3)


def test_elastica_error_falls_as_h_squared(free_beam):
    exact = np.array(ELASTICA[5.0])
    errors = [np.max(np.abs(_elastica(free_beam, 5.0, n) - exact) / exact) for n in (5, 10, 20)]
    orders = [math.log2(errors[i] / errors[i + 1]) for i in range(2)]
    assert all(1.7 < order < 2.5 for order in orders), (errors, orders)


def _end_moment(free_beam, phi, n_elements, length=1.0):
    EI = free_beam(1).instrument.section.bending_stiffness_nm2
    beam = free_beam(n_elements, length, tip_load=ConstantTipForce((0.0, 0.0), moment_nm=phi * EI / length))
    beam.solve_static(load_steps=8)
    out = beam.output()
    return out, out.node_positions_m[:, :2] - [beam.q[0], 0.0]


@pytest.mark.parametrize("phi", [math.pi / 4, math.pi / 2, math.pi])
def test_pure_end_moment_bends_into_a_circle(phi, free_beam):
    """A tip moment M = phi EI/L bends the wire into a circle of radius EI/M. The element is exact
    to second order in the rotation per element: the error bound 0.2 phi^3/n^2 (tip position, L)
    and 0.6 phi^3/n^2 (tip angle, rad) is what that order allows at n = 20."""
    n, length = 20, 1.0
    out, nodes = _end_moment(free_beam, phi, n, length)
    radius = length / phi
    expected_tip = [radius * math.sin(phi), radius * (1 - math.cos(phi))]
    np.testing.assert_allclose(nodes[-1], expected_tip, atol=0.2 * phi**3 / n**2 * length)
    assert out.tip_angle_rad == pytest.approx(phi, abs=0.6 * phi**3 / n**2)
    np.testing.assert_allclose(np.linalg.norm(nodes - [0.0, radius], axis=1), radius, atol=0.2 * phi**3 / n**2 * length)


def test_pure_end_moment_error_falls_as_h_squared_and_gives_the_bending_stress(free_beam):
    phi = math.pi
    errors = []
    for n in (20, 40):
        out, nodes = _end_moment(free_beam, phi, n)
        errors.append(np.max(np.abs(nodes[-1] - [0.0, 2.0 / phi])))
    assert 3.5 < errors[0] / errors[1] < 4.5
    # sigma = E (d/2) / R for the circle of radius R = L/phi, within the same second-order error.
    out, _ = _end_moment(free_beam, math.pi / 2, 40)
    assert out.max_bending_stress_pa == pytest.approx(200e9 * 0.25e-3 * (math.pi / 2), rel=2e-3)


def _critical_load_factor(free_beam, n_elements):
    """Smallest P L^2/EI at which the tangent stiffness of the axially loaded cantilever loses
    positive definiteness (geometric stiffness included)."""
    length = 1.0
    EI = free_beam(1).instrument.section.bending_stiffness_nm2

    def smallest_eigenvalue(factor):
        beam = free_beam(n_elements, length, tip_load=ConstantTipForce((-factor * EI / length**2, 0.0)))
        beam.solve_static()
        stiffness = beam.tangent_stiffness()[3:, 3:]  # the clamped node's dofs removed
        return np.linalg.eigvalsh(0.5 * (stiffness + stiffness.T))[0]

    return brentq(smallest_eigenvalue, 1.0, 4.0, xtol=1e-10)


def test_buckling_load_one_and_four_elements(free_beam):
    assert _critical_load_factor(free_beam, 1) == pytest.approx(2.486, abs=1e-3)
    assert _critical_load_factor(free_beam, 4) == pytest.approx(2.4675, abs=2e-4)
    assert _critical_load_factor(free_beam, 4) == pytest.approx(math.pi**2 / 4, rel=1e-4)


def test_free_vibration_conserves_energy_without_numerical_damping(free_beam, steel):
    EI = steel.bending_stiffness_nm2
    beam = free_beam(10, 1.0, tip_load=ConstantTipForce((0.0, 0.5 * EI)),
                     solver=SolverSettings(time_step_s=1e-3, spectral_radius=1.0, force_tol_n=1e-10, moment_tol_nm=1e-13))
    beam.solve_static()
    beam.set_tip_load(None)
    start = beam.strain_energy_j()
    energies, kinetic = [], []
    for _ in range(1000):
        beam.step(DriveSetpoint.position(0.0))
        kinetic.append(beam.kinetic_energy_j())
        energies.append(beam.strain_energy_j() + kinetic[-1])
    assert max(abs(e - start) for e in energies) < 1e-3 * start
    assert max(kinetic) > 0.5 * start  # it really vibrated: strain turned into motion


def test_free_vibration_energy_decays_with_numerical_damping(free_beam, steel):
    EI = steel.bending_stiffness_nm2
    beam = free_beam(10, 1.0, tip_load=ConstantTipForce((0.0, 0.5 * EI)),
                     solver=SolverSettings(time_step_s=1e-3, spectral_radius=0.5, force_tol_n=1e-10, moment_tol_nm=1e-13))
    beam.solve_static()
    beam.set_tip_load(None)
    energies = [beam.strain_energy_j()]
    for _ in range(1000):
        beam.step(DriveSetpoint.position(0.0))
        energies.append(beam.strain_energy_j() + beam.kinetic_energy_j())
    # Monotone up to 1e-6 of the initial energy per step: the scheme dissipates its own
    # algorithmic energy, which differs from the physical one by that much.
    assert all(b - a <= 1e-6 * energies[0] for a, b in zip(energies, energies[1:]))
    assert max(energies) <= energies[0]
    assert energies[-1] < energies[0]
