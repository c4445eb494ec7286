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


def jit(function):
    """``function`` compiled with ``numba.njit`` (cached, GIL released), or unchanged without numba.

    ``error_model="python"`` keeps Python's behaviour for a division by zero
    (ZeroDivisionError, not inf).
    """
    numba = _numba()
    if numba is None:
        return function
    return numba.njit(cache=True, nogil=True, error_model="python")(function)


def enabled() -> bool:
    """True when :func:`jit` compiles (numba importable and not turned off)."""
    return _numba() is not None
