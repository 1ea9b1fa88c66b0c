"""Banded Gaussian elimination with partial pivoting, compiled for a given band.

`make_band_solver(kl, ku)` returns a kernel `band_solve(band, rhs, x)` for a matrix with kl sub-
and ku super-diagonals, A[i, j] stored at band[i, j - i + kl] (rows of width band_width(kl, ku):
pivoting lets a row of U reach kl + ku entries right of the diagonal). The band is a closure
constant, so the compiler sees constant loop counts (and unrolls them) for each model's band:
the planar model's (3 dofs per node) and the spatial model's (6). Its helpers are inlined by
numba (jit.inline_kernel), and the rows below a pivot unrolled into constants (literal_unroll):
together about a quarter less time than calls with loops of constant counts.
"""

from __future__ import annotations

import numpy as np
from numba import literal_unroll

from .jit import inline_kernel, kernel


def band_width(kl: int, ku: int) -> int:
    """Columns of the pivoting band storage."""
    return 2 * kl + ku + 1


def make_band_solver(kl: int, ku: int):
    """The band_solve kernel for kl sub- and ku super-diagonals."""
    u_span = kl + ku
    below = tuple(range(1, kl + 1))  # the offsets of the rows below a pivot, for literal_unroll

    @inline_kernel
    def _pivot_row(band, k, rows):
        """The row among k .. k + rows with the largest |A[i, k]| (the first of equals), and that value."""
        pivot = k
        big = abs(band[k, kl])
        for d in range(1, rows + 1):
            val = abs(band[k + d, kl - d])
            if val > big:
                big, pivot = val, k + d
        return pivot, big

    @inline_kernel
    def _swap_rows(band, rhs, k, pivot, cols):
        """Swap rows k and pivot (> k) of A from column k to k + cols, and of rhs."""
        row_k, row_p = band[k], band[pivot]
        shift = k - pivot
        for c in range(cols + 1):
            tmp = row_k[kl + c]
            row_k[kl + c] = row_p[kl + shift + c]
            row_p[kl + shift + c] = tmp
        tmp = rhs[k]
        rhs[k] = rhs[pivot]
        rhs[pivot] = tmp

    @inline_kernel
    def _eliminate_below(band, rhs, k, rows, cols):
        """Subtract multiples of row k (columns k + 1 .. k + cols) from the rows k + 1 .. k + rows."""
        row_k = band[k]
        diag = row_k[kl]
        for d in range(1, rows + 1):
            row = band[k + d]
            factor = row[kl - d] / diag
            if factor != 0.0:
                for c in range(1, cols + 1):
                    row[kl - d + c] -= factor * row_k[kl + c]
                rhs[k + d] -= factor * rhs[k]

    @inline_kernel
    def _eliminate_band(band, rhs, k):
        """_eliminate_below away from the last rows (kl rows, u_span columns), the row offsets
        unrolled into constants and no test of the factor: a zero factor subtracts zeros, which
        changes no value (and a branch per row cost more than the row)."""
        row_k = band[k]
        diag = row_k[kl]
        for d in literal_unroll(below):
            row = band[k + d]
            factor = row[kl - d] / diag
            for c in range(1, u_span + 1):
                row[kl - d + c] -= factor * row_k[kl + c]
            rhs[k + d] -= factor * rhs[k]

    @kernel
    def band_solve(band, rhs, x):
        """Solve A x = rhs in place (band and rhs are destroyed); returns False if singular.

        Away from the last rows every column has kl rows below it and the pivot row kl + ku entries
        right of it: there the loops get constant counts; the last rows take the same steps with
        the counts cut at the matrix edge."""
        n = rhs.shape[0]
        for k in range(n):
            interior = k + u_span < n
            rows = kl if interior else min(n - 1 - k, kl)
            cols = u_span if interior else n - 1 - k
            pivot, big = _pivot_row(band, k, rows)
            if big == 0.0 or not np.isfinite(big):
                return False
            if pivot != k:
                _swap_rows(band, rhs, k, pivot, cols)
            if interior:
                _eliminate_band(band, rhs, k)
            else:
                _eliminate_below(band, rhs, k, rows, cols)
        for i in range(n - 1, -1, -1):
            row = band[i]
            acc = rhs[i]
            if i + u_span < n:
                for c in range(1, u_span + 1):
                    acc -= row[kl + c] * x[i + c]
            else:
                for c in range(1, n - i):
                    acc -= row[kl + c] * x[i + c]
            x[i] = acc / row[kl]
        return True

    return band_solve


def block_band_width(block: int) -> int:
    """Columns of the storage of make_block_band_lu: a block-tridiagonal matrix of block x block
    blocks is banded with 2 block - 1 sub- and super-diagonals, and its factors stay in that band."""
    return 2 * (2 * block - 1) + 1


def make_block_band_lu(block: int):
    """(band_factor, band_lu_solve) kernels for a block-tridiagonal matrix of block x block blocks
    (each unknown couples only to those of its own block and the two neighbouring ones), A[i, j]
    stored at band[i, j - i + kl] with kl = 2 block - 1, rows of block_band_width(block).

    band_factor(band, pivots) factors A = P L U in place (L's multipliers where A's entries below
    the diagonal were, as LINPACK's dgbfa keeps them; pivots[k] the row swapped with row k), with
    the pivot chosen among the rows of column k's own block only: the factors then keep the
    block-tridiagonal reach (row k of U ends, and column k of L ends, with the next block), so
    that column k's elimination touches (2 block - 1 - k % block)^2 entries instead of the full
    band's kl (kl + ku), about a third. A diagonal block that is singular where the whole matrix is
    not would need a swap across blocks; the Jacobians of a chain of beams with lumped masses have
    nonsingular diagonal blocks (each is a node's own stiffness and mass). Returns False if a
    pivot is zero or not finite. band_lu_solve(band, pivots, rhs, x): x = A^-1 rhs from the
    factors (rhs is destroyed), as often as needed for one factorization."""
    kl = 2 * block - 1

    @kernel
    def band_factor(band, pivots):
        """Factor the band in place (see make_block_band_lu); False if a pivot is zero or not finite."""
        n = band.shape[0]
        for k in range(n):
            first = k - k % block
            own_end = min(first + block, n)  # the rows of k's block
            reach = min(first + 2 * block, n)  # the rows and columns that column and row k reach
            pivot = k
            big = abs(band[k, kl])
            for r in range(k + 1, own_end):
                val = abs(band[r, kl + k - r])
                if val > big:
                    big, pivot = val, r
            if big == 0.0 or not np.isfinite(big):
                return False
            pivots[k] = pivot
            row_k = band[k]
            if pivot != k:
                row_p = band[pivot]
                shift = k - pivot
                for c in range(reach - k):
                    tmp = row_k[kl + c]
                    row_k[kl + c] = row_p[kl + shift + c]
                    row_p[kl + shift + c] = tmp
            diag = row_k[kl]
            for d in range(1, reach - k):
                row = band[k + d]
                factor = row[kl - d] / diag
                row[kl - d] = factor
                for c in range(1, reach - k):
                    row[kl - d + c] -= factor * row_k[kl + c]
        return True

    @kernel
    def band_lu_solve(band, pivots, rhs, x):
        """x = A^-1 rhs from band_factor's factors (rhs is destroyed)."""
        n = band.shape[0]
        for k in range(n):
            pivot = int(pivots[k])
            if pivot != k:
                tmp = rhs[k]
                rhs[k] = rhs[pivot]
                rhs[pivot] = tmp
            reach = min(k - k % block + 2 * block, n)
            value = rhs[k]
            for d in range(1, reach - k):
                rhs[k + d] -= band[k + d, kl - d] * value
        for i in range(n - 1, -1, -1):
            row = band[i]
            acc = rhs[i]
            reach = min(i - i % block + 2 * block, n)
            for c in range(1, reach - i):
                acc -= row[kl + c] * x[i + c]
            x[i] = acc / row[kl]

    return band_factor, band_lu_solve
