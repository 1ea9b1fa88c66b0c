"""The block-tridiagonal band LU (physics/band.make_block_band_lu) that the spatial Newton step
factors once and solves with across steps: against numpy's dense solve."""

from __future__ import annotations

import numpy as np

from flex_instrument_sim.physics.band import block_band_width, make_block_band_lu

BLOCK = 6
KL = 2 * BLOCK - 1
band_factor, band_lu_solve = make_block_band_lu(BLOCK)


def _block_tridiagonal(rng: np.random.Generator, blocks: int, extra: int = 0) -> np.ndarray:
    """Random blocks on the block tridiagonal of a (blocks * BLOCK + extra)-square matrix (the last
    block cut short by extra - BLOCK rows when extra > 0), zero elsewhere."""
    n = blocks * BLOCK + extra
    dense = np.zeros((n, n))
    for i in range(n):
        for j in range(n):
            if abs(i // BLOCK - j // BLOCK) <= 1:
                dense[i, j] = rng.normal()
    return dense


def _banded(dense: np.ndarray) -> np.ndarray:
    n = dense.shape[0]
    band = np.zeros((n, block_band_width(BLOCK)))
    for i in range(n):
        for j in range(max(0, i - KL), min(n, i + KL + 1)):
            band[i, j - i + KL] = dense[i, j]
    return band


def test_the_factors_solve_every_right_hand_side_as_a_dense_solve():
    """Random block-tridiagonal matrices (no diagonal dominance, so that rows are swapped within
    blocks), whole and with a short last block: three right-hand sides from one factorization
    agree with numpy.linalg.solve within 1e-10 of the solution's size."""
    rng = np.random.default_rng(5)
    for blocks, extra in ((11, 0), (4, 3)):
        dense = _block_tridiagonal(rng, blocks, extra)
        band, pivots = _banded(dense), np.zeros(dense.shape[0])
        assert band_factor(band, pivots)
        assert np.any(pivots != np.arange(dense.shape[0]))  # partial pivoting did swap rows
        for _ in range(3):
            rhs = rng.normal(size=dense.shape[0])
            x = np.zeros_like(rhs)
            band_lu_solve(band, pivots, rhs.copy(), x)
            expected = np.linalg.solve(dense, rhs)
            assert np.max(np.abs(x - expected)) < 1e-10 * np.max(np.abs(expected))


def test_a_zero_pivot_is_refused():
    """A diagonal block with a zero column has no pivot within it: band_factor returns False."""
    dense = _block_tridiagonal(np.random.default_rng(6), 3)
    dense[BLOCK : 2 * BLOCK, BLOCK + 2] = 0.0  # column 2 of the middle block's diagonal block
    dense[:BLOCK, BLOCK + 2] = 0.0  # and above it, so that no elimination fills it in
    assert not band_factor(_banded(dense), np.zeros(dense.shape[0]))
