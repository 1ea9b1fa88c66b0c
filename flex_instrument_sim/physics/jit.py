"""The one compilation setting for every hot-path kernel.

cache: compiled code is kept under __pycache__ between runs. error_model="numpy": a division by
zero gives inf/nan (which the solver checks for) instead of a Python exception, which spares a
branch on every division of the hot path.
"""

from numba import njit

kernel = njit(cache=True, error_model="numpy")
