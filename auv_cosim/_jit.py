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

numba itself (about 0.4 s to import) is imported at the first call of a
kernel, not when the library is imported: a process that only reads the
parameter schemas (a sweep's scheduler, ``info``, a run on the native FMUs)
never pays for it.  Until then each kernel is a :class:`DeferredKernel`; the
first call compiles (or loads) them all and puts the dispatchers in place of
the stand-ins in the modules of this copy of the library, so a kernel calling
another is typed by numba as before and a compiled call costs what it did.
"""

from __future__ import annotations

import functools
import importlib.util
import os
import sys
import threading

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


def _compiled(function):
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


class DeferredKernel:
    """Stand-in for a kernel until the first call of any kernel of this copy of the library.

    Calling it compiles every kernel (:func:`materialise`) and calls the
    compiled one; a reference kept from before (``from auv_cosim.vehicle
    import body_rates`` in a test) keeps working through it.
    """

    def __init__(self, function):
        functools.update_wrapper(self, function)
        self.py_func = function  # as numba's dispatcher has it: the plain-Python reference
        self.kernel = None

    def __call__(self, *args, **kwargs):
        if self.kernel is None:
            materialise()
        return self.kernel(*args, **kwargs)

    def __repr__(self):
        return f"<deferred kernel {self.__module__}.{self.__qualname__}>"


#: The kernels of this copy of the library still deferred (module state because the modules' globals
#: are: numba resolves a kernel's callees there), and the lock of their one materialisation.
_DEFERRED: list[DeferredKernel] = []
_MATERIALISED: list[bool] = []
_LOCK = threading.Lock()


def jit(function):
    """``function`` as a kernel: a :class:`DeferredKernel` until the first call of a kernel, then (and for
    modules imported later) :func:`_compiled`."""
    with _LOCK:
        if _MATERIALISED:
            return _compiled(function)
        deferred = DeferredKernel(function)
        _DEFERRED.append(deferred)
        return deferred


def materialise() -> None:
    """Compile (or load) every deferred kernel and bind the results where the stand-ins were.

    The stand-ins are replaced in every imported module of this copy of the
    library (``auv_cosim``, or an FMU's ``auv_cosim_<digest>``), including the
    names one module imported from another, before any kernel is compiled.
    """
    with _LOCK:
        if _MATERIALISED:
            return
        for deferred in _DEFERRED:
            deferred.kernel = _compiled(deferred.py_func)
        package = __name__.rpartition(".")[0]
        for name, module in list(sys.modules.items()):
            if module is None or not (name == package or name.startswith(package + ".")):
                continue
            for attribute, value in list(vars(module).items()):
                if isinstance(value, DeferredKernel) and value.kernel is not None:
                    setattr(module, attribute, value.kernel)
        _DEFERRED.clear()
        _MATERIALISED.append(True)


def enabled() -> bool:
    """True when :func:`jit` compiles (numba installed and not turned off); does not import numba."""
    if os.environ.get(JIT_VARIABLE, "1").strip() == "0":
        return False
    return importlib.util.find_spec("numba") is not None
