"""band_solve's elimination split into a factorization and solves (physics/band.make_band_lu), as
the spatial Newton step uses it to keep a factorized Jacobian across steps."""

from __future__ import annotations

import numpy as np

from flex_instrument_sim.physics.band import band_width, make_band_lu, make_band_solver

KL = KU = 11  #: the spatial model's band
band_factor, band_lu_solve = make_band_lu(KL, KU)
band_solve = make_band_solver(KL, KU)


def _random_band(rng: np.random.Generator, n: int) -> np.ndarray:
    """A random matrix with KL sub- and KU super-diagonals in band storage (the fill columns empty),
    no diagonal dominance, so that rows are swapped."""
    band = np.zeros((n, band_width(KL, KU)))
    for i in range(n):
        for j in range(max(0, i - KL), min(n, i + KU + 1)):
            band[i, j - i + KL] = rng.normal()
    return band


def _dense(band: np.ndarray) -> np.ndarray:
    n = band.shape[0]
    dense = np.zeros((n, n))
    for i in range(n):
        for j in range(max(0, i - KL), min(n, i + KU + 1)):
            dense[i, j] = band[i, j - i + KL]
    return dense


def test_the_factors_solve_as_band_solve_bit_for_bit_and_as_a_dense_solve():
    """For matrices of 66 and 17 rows (interior and edge rows; 17 < KL + KU, edge rows only),
    three right-hand sides from one factorization: band_solve's solution to the last bit, and
    numpy.linalg.solve's within 1e-10 of the solution's size."""
    rng = np.random.default_rng(5)
    for n in (66, 17):
        band = _random_band(rng, n)
        dense = _dense(band)
        factors, pivots = band.copy(), np.zeros(n)
        assert band_factor(factors, pivots)
        assert np.any(pivots != np.arange(n))  # partial pivoting did swap rows
        for _ in range(3):
            rhs = rng.normal(size=n)
            x, reference = np.zeros(n), np.zeros(n)
            band_lu_solve(factors, pivots, rhs.copy(), x)
            assert band_solve(band.copy(), rhs.copy(), reference)
            np.testing.assert_array_equal(x, reference)
            expected = np.linalg.solve(dense, rhs)
            assert np.max(np.abs(x - expected)) < 1e-10 * np.max(np.abs(expected))


def test_a_singular_matrix_is_refused():
    """A zero column has no pivot: band_factor returns False, as band_solve does."""
    band = _random_band(np.random.default_rng(6), 30)
    for i in range(30):
        j = 12
        if abs(i - j) <= KL:
            band[i, j - i + KL] = 0.0
    assert not band_factor(band.copy(), np.zeros(30))
    assert not band_solve(band.copy(), np.ones(30), np.zeros(30))
