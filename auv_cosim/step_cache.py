"""Designs per communication step, kept for the few steps used last (least recently used first out).

The estimators and the FW-LQG controller discretise their continuous design
for each communication step h (sampled Kalman filter, Van Loan, ZOH).  A
master with a fixed step needs one design; a rig whose clock jitters (100 Hz
+- 2.5 %, every step a little different) would otherwise fill an unbounded
cache with one design per step ever seen (tens of MB over a long run) and
look each new one up among thousands.  :class:`StepCache` keeps at most
``capacity`` designs, and the design for h is a pure function of h, so
dropping one and making it again gives the very same numbers (an FMU state
restored after an eviction repeats its steps bit for bit).

The designs call LAPACK through scipy; :func:`single_threaded_blas` runs
them on one BLAS thread.  A host that did not limit OpenBLAS's threads (the
CLI does, fmpy or a C host do not) paid for a pool of spinning threads on
every small triangular solve: 15-30 ms for one sampled filter on two busy
cores against 2 ms on one thread.
"""

from __future__ import annotations

import contextlib
import os
from collections import OrderedDict

#: Designs kept: 2.5-5 kB each, so at most 1.3-2.5 MB.  A rig's clock read to 1 us at 100 Hz +- 2.5 % gives
#: about 500 distinct steps, which recur: after the first of each, every step is a hit (the native FMUs
#: keep 4, but a design costs them 50 us, one here 1-3 ms).
DEFAULT_CAPACITY = 512


class StepCache:
    """``cache(h)``: ``build(h)``'s result, built once and kept among the ``capacity`` used last.

    Keys are ``round(h, 12)`` (steps equal to 1e-12 s share a design, as before); the last step asked
    for is answered without a dictionary lookup (a fixed-step master asks for it every step).
    """

    def __init__(self, build, capacity: int = DEFAULT_CAPACITY):
        if capacity < 1:
            raise ValueError(f"StepCache capacity={capacity!r} must be >= 1")
        self._build = build
        self.capacity = capacity
        self._entries: OrderedDict = OrderedDict()
        self._last = (None, None)

    def __call__(self, h: float):
        last_h, last = self._last
        if h == last_h:
            return last
        key = round(h, 12)
        entry = self._entries.get(key)
        if entry is None:
            with single_threaded_blas():
                entry = self._build(h)
            self._entries[key] = entry
            if len(self._entries) > self.capacity:
                self._entries.popitem(last=False)
        else:
            self._entries.move_to_end(key)
        self._last = (h, entry)
        return entry

    def __len__(self) -> int:
        return len(self._entries)


def _openblas_thread_controls() -> list:
    """``(get, set)`` of each OpenBLAS loaded in this process (numpy's and scipy's each bundle one).

    Found by their shared objects' paths in ``/proc/self/maps`` (Linux); elsewhere none (the designs
    then run on whatever threads BLAS has).  The handles are the already loaded libraries.
    """
    import ctypes

    controls = []
    try:
        with open("/proc/self/maps") as maps:
            paths = sorted({line.split()[-1] for line in maps if "openblas" in line.lower() and "/" in line})
    except OSError:
        return controls
    for path in paths:
        try:
            library = ctypes.CDLL(path)
        except OSError:
            continue
        for prefix, suffix in (("scipy_", "64_"), ("scipy_", ""), ("", "64_"), ("", "")):
            getter = getattr(library, f"{prefix}openblas_get_num_threads{suffix}", None)
            setter = getattr(library, f"{prefix}openblas_set_num_threads{suffix}", None)
            if getter is not None and setter is not None:
                getter.restype, getter.argtypes = ctypes.c_int, []
                setter.restype, setter.argtypes = None, [ctypes.c_int]
                controls.append((getter, setter))
                break
    return controls


_CONTROLS: list = []  #: found once per process: ((get, set), ...) of the loaded OpenBLAS libraries


@contextlib.contextmanager
def single_threaded_blas():
    """Inside, every OpenBLAS of the process runs on one thread; the host's settings come back after.

    Does nothing when the environment already asks for one thread, or no OpenBLAS is found.
    """
    if os.environ.get("OPENBLAS_NUM_THREADS") == "1":
        yield
        return
    if not _CONTROLS:
        import scipy.linalg  # noqa: F401 - its OpenBLAS must be loaded when the libraries are looked up

        _CONTROLS.append(tuple(_openblas_thread_controls()))
    saved = [(setter, getter()) for getter, setter in _CONTROLS[0]]
    for setter, threads in saved:
        if threads != 1:
            setter(1)
    try:
        yield
    finally:
        for setter, threads in saved:
            if threads != 1:
                setter(threads)


def same_step(a: float, b: float) -> bool:
    """Equal steps, NaN (no step yet) equal to NaN."""
    return a == b or (a != a and b != b)
