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
