"""Banded Gaussian elimination with partial pivoting, compiled for a given band.

`make_band_solver(kl, ku)` returns a kernel `band_solve(band, rhs, x)` for a matrix with kl sub-
and ku super-diagonals, A[i, j] stored at band[i, j - i + kl] (rows of width band_width(kl, ku):
pivoting lets a row of U reach kl + ku entries right of the diagonal). The band is a closure
constant, so the compiler sees constant loop counts (and unrolls them) for each model's band:
the planar model's (3 dofs per node) and the spatial model's (6). Its helpers are inlined by
numba (jit.inline_kernel), and the rows below a pivot unrolled into constants (literal_unroll):
together about a quarter less time than calls with loops of constant counts.
`make_band_lu(kl, ku)` splits the same elimination into a factorization and solves, for a matrix
factored once and solved with many times (the spatial model's Jacobian kept across steps). Both
are built of the same steps: one column of the elimination on the band and on a right-hand side
(_elimination), and the back substitution.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
from numba import literal_unroll

from .jit import inline_kernel, kernel


def band_width(kl: int, ku: int) -> int:
    """Columns of the pivoting band storage."""
    return 2 * kl + ku + 1


def _band_kernel(function: Callable, kl: int, ku: int) -> Callable:
    """function compiled (jit.kernel) under a name that carries its band, name_kl_ku. Numba names
    compiled code by qualified name and a per-process counter, so one factory's kernels for two
    bands could get the same name, and a caller loaded from the cache would then call the other
    band's kernel (seen: a kl = 11 band_solve compiled in the process that then loaded the planar
    step from the cache, whose steps failed)."""
    function.__name__ = f"{function.__name__}_{kl}_{ku}"
    function.__qualname__ = f"{function.__qualname__}_{kl}_{ku}"
    return kernel(function)


def _pivot_search(kl: int):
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

    return _pivot_row


def _back_substitution(kl: int, u_span: int):
    @inline_kernel
    def _back_substitute(band, rhs, x):
        """x from the upper triangle U (rows of u_span entries right of the diagonal, cut at the
        matrix edge) and the eliminated rhs: U x = rhs."""
        n = rhs.shape[0]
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

    return _back_substitute


def _elimination(kl: int, u_span: int):
    """(_factor_column, _forward_column): one column of the elimination, on the band and on a
    right-hand side.

    Away from the last rows a column has kl rows below it and the pivot row u_span entries right
    of it: there the loops get constant counts, the row offsets are unrolled into constants
    (literal_unroll, which wants its loop alone in a function) and the multiplier is not tested
    (a zero one subtracts zeros, which changes no value, and a branch per row cost more than the
    row); the last rows take the same steps with the counts cut at the matrix edge."""
    below = tuple(range(1, kl + 1))  # the offsets of the rows below a pivot, for literal_unroll
    _pivot_row = _pivot_search(kl)

    @inline_kernel
    def _swap_rows(band, k, pivot, cols):
        """Swap rows k and pivot (> k) of A from column k to k + cols."""
        row_k, row_p = band[k], band[pivot]
        shift = k - pivot
        for c in range(cols + 1):
            tmp = row_k[kl + c]
            row_k[kl + c] = row_p[kl + shift + c]
            row_p[kl + shift + c] = tmp

    @inline_kernel
    def _eliminate_band(band, k):
        """Subtract multiples of row k from the kl rows below it (u_span columns), each multiplier
        kept where the entry it eliminated was."""
        row_k = band[k]
        diag = row_k[kl]
        for d in literal_unroll(below):
            row = band[k + d]
            factor = row[kl - d] / diag
            row[kl - d] = factor
            for c in range(1, u_span + 1):
                row[kl - d + c] -= factor * row_k[kl + c]

    @inline_kernel
    def _eliminate_below(band, k, rows, cols):
        """_eliminate_band at the edge: rows k + 1 .. k + rows, columns k + 1 .. k + cols."""
        row_k = band[k]
        diag = row_k[kl]
        for d in range(1, rows + 1):
            row = band[k + d]
            factor = row[kl - d] / diag
            row[kl - d] = factor
            if factor != 0.0:
                for c in range(1, cols + 1):
                    row[kl - d + c] -= factor * row_k[kl + c]

    @inline_kernel
    def _factor_column(band, k):
        """Column k of the factorization in place: the pivot row swapped with row k (from column
        k on), the rows below eliminated, the multipliers kept in L's place (as LINPACK's dgbfa
        keeps them). Returns the pivot row, -1 if the pivot is zero or not finite."""
        n = band.shape[0]
        interior = k + u_span < n
        rows = kl if interior else min(n - 1 - k, kl)
        cols = u_span if interior else n - 1 - k
        pivot, big = _pivot_row(band, k, rows)
        if big == 0.0 or not np.isfinite(big):
            return -1
        if pivot != k:
            _swap_rows(band, k, pivot, cols)
        if interior:
            _eliminate_band(band, k)
        else:
            _eliminate_below(band, k, rows, cols)
        return pivot

    @inline_kernel
    def _forward_band(band, rhs, k):
        """The right-hand side's share of _eliminate_band at column k."""
        value = rhs[k]
        for d in literal_unroll(below):
            rhs[k + d] -= band[k + d, kl - d] * value

    @inline_kernel
    def _forward_column(band, rhs, k, pivot):
        """Column k of the elimination on rhs, with _factor_column's pivot row and multipliers."""
        if pivot != k:
            tmp = rhs[k]
            rhs[k] = rhs[pivot]
            rhs[pivot] = tmp
        n = rhs.shape[0]
        if k + u_span < n:
            _forward_band(band, rhs, k)
        else:
            for d in range(1, min(n - 1 - k, kl) + 1):
                factor = band[k + d, kl - d]
                if factor != 0.0:
                    rhs[k + d] -= factor * rhs[k]

    return _factor_column, _forward_column


def make_band_solver(kl: int, ku: int):
    """The band_solve kernel for kl sub- and ku super-diagonals."""
    u_span = kl + ku
    _factor_column, _forward_column = _elimination(kl, u_span)
    _back_substitute = _back_substitution(kl, u_span)

    def band_solve(band, rhs, x):
        """Solve A x = rhs in place (band and rhs are destroyed); returns False if singular. Each
        column is eliminated in the band, then in rhs."""
        for k in range(rhs.shape[0]):
            pivot = _factor_column(band, k)
            if pivot < 0:
                return False
            _forward_column(band, rhs, k, pivot)
        _back_substitute(band, rhs, x)
        return True

    return _band_kernel(band_solve, kl, ku)


def make_band_lu(kl: int, ku: int):
    """(band_factor, band_lu_solve) kernels: band_solve's elimination split so that one
    factorization serves many right-hand sides. band_factor(band, pivots) factors in place
    (band_solve's steps on the band; pivots[k] the row swapped with row k); False if a pivot is
    zero or not finite. band_lu_solve(band, pivots, rhs, x): x = A^-1 rhs (rhs is destroyed),
    with band_solve's steps on rhs, so that x is band_solve's bit for bit."""
    u_span = kl + ku
    _factor_column, _forward_column = _elimination(kl, u_span)
    _back_substitute = _back_substitution(kl, u_span)

    def band_factor(band, pivots):
        """Factor the band in place (see make_band_lu); False if a pivot is zero or not finite."""
        for k in range(band.shape[0]):
            pivot = _factor_column(band, k)
            if pivot < 0:
                return False
            pivots[k] = pivot
        return True

    def band_lu_solve(band, pivots, rhs, x):
        """x = A^-1 rhs from band_factor's factors (rhs is destroyed)."""
        for k in range(rhs.shape[0]):
            _forward_column(band, rhs, k, int(pivots[k]))
        _back_substitute(band, rhs, x)

    return _band_kernel(band_factor, kl, ku), _band_kernel(band_lu_solve, kl, ku)
