"""The one compilation setting for every hot-path kernel.

cache: compiled code is kept under __pycache__ between runs. error_model="numpy": a division by
zero gives inf/nan (which the solver checks for) instead of a Python exception, which spares a
branch on every division of the hot path.

_nrt=False: no numba runtime, so no reference counting. With it, every array view made in a
kernel (a row of a table, a block of the scratch array, an array passed to a compiled callee)
costs an atomic increment and decrement of the parent's count; in the step that was about a
third of the time at 10 elements. The kernels only read and write arrays that the caller owns,
so nothing needs counting; the price is that a kernel cannot allocate (np.empty, a temporary
for an array copy: numba then refuses to compile with "NRT required but not enabled"), so all
scratch space comes from the caller.


inline_kernel: the same, inlined into its callers by numba itself (inline="always"), for the small
helpers of a loop whose constants must reach them: LLVM's own inlining comes too late there to fold
the constant offsets of a literal_unroll (and the negative-index checks on them) into the caller.
"""

from typing import Callable, Sequence

from numba import njit, typeof
from numba.core import types
from numba.core.dispatcher import Dispatcher

kernel = njit(cache=True, error_model="numpy", _nrt=False)
inline_kernel = njit(cache=True, error_model="numpy", _nrt=False, inline="always")


def compiled_entry(dispatcher: Dispatcher, args: Sequence[object]) -> Callable:
    """The compiled function of a kernel for the numba types of args, called without numba's
    dispatch, which looks up the type of every argument on every call (about 1 us for the 16
    arguments of a step). Call it only with arguments of exactly those types (a model's own
    arrays, Python ints and floats where args had them). An arg may be a numba type itself (for
    an array of any layout, types.Array(types.float64, 1, "A"))."""
    return dispatcher.compile(tuple(arg if isinstance(arg, types.Type) else typeof(arg) for arg in args))


class BoundKernels:
    """Base of a model whose compiled entries, the attributes named in COMPILED, are set by its
    _bind_kernels: compiled functions do not pickle, so a copy (a Dask worker's) binds its own."""

    COMPILED: tuple[str, ...] = ()

    def _bind_kernels(self) -> None:
        raise NotImplementedError

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        for name in self.COMPILED:
            del state[name]
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._bind_kernels()
