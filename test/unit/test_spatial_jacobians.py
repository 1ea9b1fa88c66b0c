"""Finite-difference checks of the spatial element's derivatives (physics/spatial/element.py).

Rotations are differentiated as Newton moves them: a node frame R turned to exp(theta) R by an
incremental rotation vector theta (tube frame). Every check compares an analytic block with
central differences and fails when the largest difference exceeds TOL times the largest entry of
that block; the blocks are node p's and node q's positions and rotations (rows) against the same
(columns). The last tests show that the check fails for a tangent that is wrong by little.
"""

from __future__ import annotations

import itertools
from typing import Callable

import numpy as np
import pytest

from flex_instrument_sim.physics.spatial import SpatialCantilever, SpatialSection
from flex_instrument_sim.physics.spatial.element import (
    DOFS_PER_NODE, ELEMENT_DOFS, N_DEFORMATIONS, P_POS, P_ROT, Q_POS, Q_ROT, add_stress_hessian, element_force,
    hessian_times_rates,
)
from flex_instrument_sim.physics.spatial.rotation import IDENTITY, quaternion_to_matrix, rotate_quaternion

TOL = 1e-6  #: largest difference allowed, relative to the largest entry of the block
H_LENGTH = 1e-8  #: m
H_ANGLE = 1e-7  #: rad
L0 = 0.1  #: element length (m)
#: Stiffnesses that make the axial, bending and torsion terms of one order (EA/l0 = EI/l0^3 =
#: GJ/l0 = 10), the two bending stiffnesses different so that a mix-up of the pairs shows.
BALANCED = SpatialSection(axial_stiffness_n=1.0, bending_stiffness_y_nm2=1.3e-2, bending_stiffness_z_nm2=1e-2,
                          torsional_stiffness_nm2=1.0)
BLOCKS = {"p_position": P_POS, "p_rotation": P_ROT, "q_position": Q_POS, "q_rotation": Q_ROT}


def _frame(rotation_vector: np.ndarray) -> np.ndarray:
    q = IDENTITY.copy()
    rotate_quaternion(np.asarray(rotation_vector, dtype=float), q)
    frame = np.zeros((3, 3))
    quaternion_to_matrix(q, frame)
    return frame


def _turned(delta: np.ndarray, frame: np.ndarray) -> np.ndarray:
    """frame turned by exp(delta), delta a rotation vector in the tube frame."""
    return _frame(delta) @ frame


class ElementAt:
    """One element at nodes xp, xq with frames Rp, Rq, evaluated at increments dq (12,) of its dofs."""

    def __init__(self, xp, Rp, xq, Rq, section: SpatialSection = BALANCED):
        self.xp, self.Rp, self.xq, self.Rq = xp, Rp, xq, Rq
        self.stiffness = section.packed()

    def __call__(self, dq: np.ndarray) -> dict[str, np.ndarray]:
        out = {"e": np.zeros(N_DEFORMATIONS), "D": np.zeros((N_DEFORMATIONS, ELEMENT_DOFS)),
               "H": np.zeros((N_DEFORMATIONS, ELEMENT_DOFS, ELEMENT_DOFS)), "s": np.zeros(N_DEFORMATIONS),
               "SD": np.zeros((N_DEFORMATIONS, ELEMENT_DOFS)), "f": np.zeros(ELEMENT_DOFS),
               "K": np.zeros((ELEMENT_DOFS, ELEMENT_DOFS))}
        element_force(self.xp + dq[P_POS : P_POS + 3], _turned(dq[P_ROT : P_ROT + 3], self.Rp),
                      self.xq + dq[Q_POS : Q_POS + 3], _turned(dq[Q_ROT : Q_ROT + 3], self.Rq),
                      L0, self.stiffness, out["e"], out["D"], out["H"], out["s"], out["SD"], out["f"], out["K"])
        return out


STEPS = np.array(([H_LENGTH] * 3 + [H_ANGLE] * 3) * 2)


def central_difference(f: Callable[[np.ndarray], np.ndarray], steps: np.ndarray) -> np.ndarray:
    """d f / d(dq) at dq = 0 by central differences: the derivative along dq_j in the last axis."""
    columns = []
    for j, h in enumerate(steps):
        up, down = np.zeros(len(steps)), np.zeros(len(steps))
        up[j], down[j] = h, -h
        columns.append((f(up) - f(down)) / (2.0 * h))
    return np.stack(columns, axis=-1)


def block(matrix: np.ndarray, row: str, column: str) -> np.ndarray:
    r, c = BLOCKS[row], BLOCKS[column]
    return matrix[..., r : r + 3, c : c + 3]


def relative_error(analytic: np.ndarray, numeric: np.ndarray, whole: np.ndarray) -> float:
    """Largest difference relative to the largest analytic entry; for a block that is zero by
    construction, relative to the largest entry of the whole matrix it belongs to."""
    scale = np.max(np.abs(analytic)) or np.max(np.abs(whole))
    return float(np.max(np.abs(analytic - numeric)) / scale)


def block_errors(analytic: np.ndarray, numeric: np.ndarray) -> dict[tuple[str, str], float]:
    """relative_error of every (row, column) block."""
    return {(row, column): relative_error(block(analytic, row, column), block(numeric, row, column), analytic)
            for row, column in itertools.product(BLOCKS, BLOCKS)}


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def composition_term(moments: np.ndarray) -> np.ndarray:
    """-[m]x / 2 on each node's rotation block of a 12-vector of element forces or gradients m."""
    term = np.zeros((ELEMENT_DOFS, ELEMENT_DOFS))
    for rot in (P_ROT, Q_ROT):
        term[rot : rot + 3, rot : rot + 3] = -0.5 * _skew(moments[rot : rot + 3])
    return term


def _configurations():
    """Elements pointing anywhere, shortened or stretched by 20 %, each end bent and twisted by up
    to about 0.6 rad from the chord."""
    rng = np.random.default_rng(7)
    for stretch in (0.8, 1.0, 1.2):
        direction_frame = _frame(rng.normal(0.0, 1.5, 3))
        xp = rng.normal(0.0, 0.1, 3)
        xq = xp + stretch * L0 * direction_frame[:, 0]
        Rp = _turned(rng.uniform(-0.6, 0.6, 3), direction_frame)
        Rq = _turned(rng.uniform(-0.6, 0.6, 3), direction_frame)
        yield stretch, ElementAt(xp, Rp, xq, Rq)


CONFIGURATIONS = list(_configurations())
IDS = [f"stretch{stretch}" for stretch, _ in CONFIGURATIONS]


@pytest.mark.parametrize("element", [c for _, c in CONFIGURATIONS], ids=IDS)
def test_D_is_the_derivative_of_e(element):
    """D = de/dq against differences of e, one block per deformation and node block."""
    analytic = element(np.zeros(ELEMENT_DOFS))["D"]
    numeric = central_difference(lambda dq: element(dq)["e"], STEPS)
    for r in range(N_DEFORMATIONS):
        for name, start in BLOCKS.items():
            error = relative_error(analytic[r, start : start + 3], numeric[r, start : start + 3], analytic[r])
            assert error < TOL, (r, name, error)


@pytest.mark.parametrize("element", [c for _, c in CONFIGURATIONS], ids=IDS)
def test_H_is_the_derivative_of_D(element):
    """Differences of D_r give H_r plus the composition term of D_r (rotations compose), for every
    deformation r and every block of H_r."""
    at_zero = element(np.zeros(ELEMENT_DOFS))
    numeric = central_difference(lambda dq: element(dq)["D"], STEPS)
    for r in range(N_DEFORMATIONS):
        analytic = at_zero["H"][r] + composition_term(at_zero["D"][r])
        for blocks, error in block_errors(analytic, numeric[r]).items():
            assert error < TOL, (r, blocks, error)


@pytest.mark.parametrize("element", [c for _, c in CONFIGURATIONS], ids=IDS)
def test_tangent_is_the_derivative_of_the_internal_force(element):
    """K against differences of f in positions and incremental rotations: all 16 blocks."""
    K = element(np.zeros(ELEMENT_DOFS))["K"]
    numeric = central_difference(lambda dq: element(dq)["f"], STEPS)
    for blocks, error in block_errors(K, numeric).items():
        assert error < TOL, (blocks, error)


@pytest.mark.parametrize("element", [c for _, c in CONFIGURATIONS], ids=IDS)
def test_the_contracted_hessians_are_the_formed_ones(element):
    """What the Newton Jacobian takes instead of H: add_stress_hessian's K + D^T W is sum_i s_i H_i
    and hessian_times_rates' G is H v, for stresses and rates with every entry non-zero, within
    1e-13 of the largest entry (round-off: the same terms summed in another order)."""
    at_zero = element(np.zeros(ELEMENT_DOFS))
    rng = np.random.default_rng(11)
    stresses, rates = rng.normal(size=N_DEFORMATIONS), rng.normal(size=ELEMENT_DOFS + DOFS_PER_NODE)
    args = (element.xp, element.Rp, element.xq, element.Rq, L0, at_zero["e"], at_zero["D"])
    K, W, G, scratch = (np.zeros((ELEMENT_DOFS, ELEMENT_DOFS)), np.zeros((N_DEFORMATIONS, ELEMENT_DOFS)),
                        np.zeros((N_DEFORMATIONS, ELEMENT_DOFS)), np.zeros((3, 3)))
    add_stress_hessian(*args, stresses, K, W, scratch)
    hessian_times_rates(*args, rates, DOFS_PER_NODE, G, scratch)  # the element's rates from an offset
    formed = np.einsum("r,rij->ij", stresses, at_zero["H"])
    assert np.max(np.abs(K + at_zero["D"].T @ W - formed)) < 1e-13 * np.max(np.abs(formed))
    times = np.einsum("rij,j->ri", at_zero["H"], rates[DOFS_PER_NODE:])
    assert np.max(np.abs(G - times)) < 1e-13 * np.max(np.abs(times))


def test_the_tangent_check_fails_for_a_tangent_wrong_by_little():
    """The check of each block fails when one of its entries is off by 10 TOL of the block, when
    the composition term is left out (rotation blocks) and when the geometric stiffness is."""
    _, element = CONFIGURATIONS[1]
    at_zero = element(np.zeros(ELEMENT_DOFS))
    K = at_zero["K"]
    numeric = central_difference(lambda dq: element(dq)["f"], STEPS)
    for row, column in itertools.product(BLOCKS, BLOCKS):
        wrong = K.copy()
        r, c = BLOCKS[row] + 1, BLOCKS[column] + 2
        wrong[r, c] += 10.0 * TOL * np.max(np.abs(block(K, row, column)))
        assert block_errors(wrong, numeric)[row, column] > TOL, (row, column)
    without_composition = block_errors(K - composition_term(at_zero["f"]), numeric)
    assert all(without_composition[rot, rot] > 1e3 * TOL for rot in ("p_rotation", "q_rotation"))
    geometric = np.einsum("r,rij->ij", at_zero["s"], at_zero["H"]) + composition_term(at_zero["f"])
    without_geometric = block_errors(K - geometric, numeric)
    assert min(without_geometric.values()) > 1e3 * TOL


def test_assembled_tangent_of_a_bent_and_twisted_chain():
    """The cantilever's assembled tangent against differences of its internal force, the whole
    matrix as one block, at nodes moved and turned off the straight line (not in equilibrium)."""
    chain = SpatialCantilever(3 * L0, 3, BALANCED)
    rng = np.random.default_rng(3)
    chain.positions_m += rng.normal(0.0, 0.01, chain.positions_m.shape)
    for orientation in chain.orientations:
        rotate_quaternion(rng.uniform(-0.5, 0.5, 3), orientation)
    positions, orientations = chain.positions_m.copy(), chain.orientations.copy()
    tangent = chain.internal_force()[1].copy()

    def internal(delta: np.ndarray) -> np.ndarray:
        chain.positions_m[:] = positions + delta.reshape(-1, DOFS_PER_NODE)[:, :3]
        for node, orientation in enumerate(orientations):
            chain.orientations[node] = orientation
            rotate_quaternion(delta[DOFS_PER_NODE * node + P_ROT : DOFS_PER_NODE * node + P_ROT + 3],
                              chain.orientations[node])
        return chain.internal_force()[0].copy()

    numeric = central_difference(internal, np.tile(STEPS[:DOFS_PER_NODE], chain.n_nodes))
    assert np.max(np.abs(tangent - numeric)) < TOL * np.max(np.abs(tangent))
