"""Compilation of the scalar hot-path kernels with numba.

The vehicle right-hand side (Eqs. 1-2, 6, 7), its RK4 integration and the
EKF's model rates (Eqs. 26-27) are plain functions of floats and tuples of
floats.  :func:`jit` compiles such a function with ``numba.njit``: the same
source is the Python reference and the compiled kernel, so each equation still
lives in one place.  A compiled call costs about 1 us where the Python one
costs 6-25 us (docs/benchmarks.md).

``AUV_COSIM_JIT=0`` in the environment, or numba missing, leaves the functions
as plain Python (same results to rounding: numba does not reorder floating
point operations without ``fastmath``).  Compiled code is cached on disk next
to the source (``__pycache__``), so a process pays the compilation once per
installed copy of the library.
"""

from __future__ import annotations

import os

#: Environment variable that turns compilation off ("0").
JIT_VARIABLE = "AUV_COSIM_JIT"


def _numba():
    if os.environ.get(JIT_VARIABLE, "1").strip() == "0":
        return None
    try:
        import numba
    except ImportError:
        return None
    return numba


_QUICK_LOAD_CACHE = []  # the class below, made once numba is imported


def _quick_load_cache():
    """numba's ``FunctionCache`` without the target context's refresh before a load from the disk cache.

    numba refreshes its CPU target before every cache load: the first refresh
    of a process registers every typing and lowering implementation numba has
    (its math, cmath, numpy, list, set, unicode ... modules: 0.3-0.5 s).  A
    cached kernel needs none of them: it is machine code, linked against
    numba's helpers and runtime (NRT), which are all this load initialises.  A kernel that is not in the cache (or whose entry does not fit)
    is compiled as before, and numba's compiler refreshes both contexts
    first.  Per dispatcher: numba itself is not patched.
    """
    if not _QUICK_LOAD_CACHE:
        from numba.core.caching import FunctionCache
        from numba.core.runtime import rtsys

        class QuickLoadCache(FunctionCache):
            def load_overload(self, sig, target_context):
                rtsys.initialize(target_context)  # the runtime (NRT) the kernels link to: once per process
                with self._guard_against_spurious_io_errors():
                    return self._load_overload(sig, target_context)

        _QUICK_LOAD_CACHE.append(QuickLoadCache)
    return _QUICK_LOAD_CACHE[0]


def jit(function):
    """``function`` compiled with ``numba.njit`` (cached, GIL released), or unchanged without numba.

    ``error_model="python"`` keeps Python's behaviour for a division by zero
    (ZeroDivisionError, not inf).  The on-disk cache is numba's own, loaded
    without the refresh of the whole target (:func:`_quick_load_cache`).
    """
    numba = _numba()
    if numba is None:
        return function
    dispatcher = numba.njit(nogil=True, error_model="python")(function)
    dispatcher._cache = _quick_load_cache()(dispatcher.py_func)  # what Dispatcher.enable_caching sets
    return dispatcher


def enabled() -> bool:
    """True when :func:`jit` compiles (numba importable and not turned off)."""
    return _numba() is not None
