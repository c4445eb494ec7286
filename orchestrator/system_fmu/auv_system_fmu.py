"""pythonfmu slave of the system FMU (``build/system.ssp`` as an FMI 2.0 co-simulation FMU).

The FMU's ``resources/`` hold this script, ``slavemodule.txt``, the bundled
packages ``auv_cosim``, ``orchestrator`` and ``pythonfmu``, the three
component FMUs, the SSV files and a copy of the archive's root
``SystemStructure.ssd``.  ``do_step(t, H)`` advances the project's
Gauss-Seidel master (:mod:`orchestrator.master`) by ``H / step_size`` inner
communication steps over those FMUs, with fmpy inside the embedded Python.

Status handling follows the component FMUs (``fmus/common/auv_fmu_adapter.py``):
no exception leaves a callback (pythonfmu 0.7 would turn it into fmi2Fatal and
drop the instance); a problem is logged with status fmi2Error, the Integer
local ``fmi_status`` (value reference 0) is set to 3 and, for ``do_step``,
the step is refused.  The status shim that the build links in front of
pythonfmu's library reports that as fmi2Error.
"""

from __future__ import annotations

import math
import os
import shutil
import sys
import tempfile

#: The packages this FMU bundles in ``resources/`` and imports from a stable copy (:func:`_use_stable_packages`).
BUNDLED_PACKAGES = ("auv_cosim", "orchestrator", "pythonfmu")
#: Environment variable naming the cache directory (as the component FMUs' library copies; default ~/.cache/auv-cosim).
CACHE_VARIABLE = "AUV_COSIM_CACHE_DIR"


def _packages_digest(root: str) -> str:
    """SHA-256 over the relative paths and bytes of the bundled packages' files under ``root`` (no bytecode)."""
    import hashlib

    digest = hashlib.sha256()
    for package in BUNDLED_PACKAGES:
        for folder, dirs, files in os.walk(os.path.join(root, package)):
            dirs[:] = sorted(d for d in dirs if d != "__pycache__")
            for name in sorted(files):
                if name.endswith(".pyc"):
                    continue
                path = os.path.join(folder, name)
                with open(path, "rb") as handle:
                    digest.update(os.path.relpath(path, root).encode() + b"\0" + handle.read() + b"\0")
    return digest.hexdigest()


#: A copy not used for this long is removed when a new copy is made (s): 30 days, as the library copies.
UNUSED_COPY_LIFETIME_S = 30 * 24 * 3600.0


def _remove_unused_copies(folder: str) -> None:
    """Remove the copies (and abandoned temporary directories) in ``folder`` untouched for the copy lifetime."""
    import time

    oldest = time.time() - UNUSED_COPY_LIFETIME_S
    for entry in os.scandir(folder):
        try:
            if entry.is_dir() and entry.stat().st_mtime < oldest:
                doomed = os.path.join(folder, f".removing-{entry.name}-{os.getpid()}")
                os.rename(entry.path, doomed)  # renamed first: a process looking it up sees it whole or not at all
                shutil.rmtree(doomed, ignore_errors=True)
        except OSError:  # another process removed or renamed it first
            continue


def _use_stable_packages() -> str | None:
    """Import the bundled packages from a copy at a path that depends on their content only.

    A host unzips the FMU to a new directory each time, and the FMU bundles no
    bytecode: importing ``auv_cosim``, ``orchestrator`` and ``pythonfmu`` from
    there compiled their sources again in every process (0.1-0.15 s of ``fmpy
    simulate build/system.ssp``).  Their copy in
    ``$AUV_COSIM_CACHE_DIR/system/<digest>`` (default ``~/.cache/auv-cosim``)
    keeps its ``__pycache__``: written once to a temporary directory and
    renamed into place, checked against its digest at each use (a copy
    edited by hand is not used), put first on ``sys.path``.  Without a
    writable cache, or when the host has already imported one of them (a
    test, the project's master), nothing changes (None).  The copy leaves
    ``sys.path`` once the script's imports are done: the packages' modules
    imported later are found through the packages' own paths.
    """
    if any(name in sys.modules for name in BUNDLED_PACKAGES):
        return None
    resources = os.path.dirname(os.path.abspath(__file__))
    if not all(os.path.isfile(os.path.join(resources, p, "__init__.py")) for p in BUNDLED_PACKAGES):
        return None  # run from the source tree
    try:
        digest = _packages_digest(resources)
        root = os.environ.get(CACHE_VARIABLE) or os.path.join(
            os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"), "auv-cosim")
        target = os.path.join(root, "system", digest)
        if not os.path.isdir(target):
            os.makedirs(os.path.dirname(target), exist_ok=True)
            _remove_unused_copies(os.path.dirname(target))
            staging = tempfile.mkdtemp(prefix=f".{digest[:16]}-", dir=os.path.dirname(target))
            for package in BUNDLED_PACKAGES:
                shutil.copytree(os.path.join(resources, package), os.path.join(staging, package),
                                ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
            try:
                os.rename(staging, target)
            except OSError:  # another process put its copy there first
                shutil.rmtree(staging, ignore_errors=True)
        if _packages_digest(target) != digest:
            return None
        try:
            os.utime(target)
        except OSError:
            pass
    except OSError:  # read-only or full cache: imported from resources/ as before
        return None
    sys.path.insert(0, target)
    return target


_STABLE_PACKAGES = _use_stable_packages()

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, String  # noqa: E402
from pythonfmu.default_experiment import DefaultExperiment  # noqa: E402
from pythonfmu.enums import Fmi2Initial, Fmi2Status  # noqa: E402


def _import_library_interpreted() -> None:
    """Import this FMU's own ``auv_cosim`` with its kernels left as Python (``AUV_COSIM_JIT=0``).

    The system FMU's copy of the library only names the signals and
    parameters and builds each component once to check its values
    (:func:`orchestrator.system_fmu.inner_run.check_with_library`); the
    component FMUs step their own compiled copies.  Compiled, this copy's
    kernels were compiled anew by numba in every process (numba caches by the
    source's path, and a host unzips the FMU to a new directory each time):
    4-5 s of ``fmpy simulate build/system.ssp``.  The variable is restored at
    once, so the component FMUs loaded later compile as usual.
    """
    if "auv_cosim" in sys.modules:  # the host's own copy (a test, the project's master): used as it is
        return
    previous = os.environ.get("AUV_COSIM_JIT")
    os.environ["AUV_COSIM_JIT"] = "0"
    try:
        import auv_cosim.parameters  # noqa: F401 - decorates (or not) every kernel of the library
    finally:
        if previous is None:
            del os.environ["AUV_COSIM_JIT"]
        else:
            os.environ["AUV_COSIM_JIT"] = previous


_import_library_interpreted()

from auv_cosim.signals import SIGNALS  # noqa: E402
from orchestrator.system_fmu.system_parameters import effective_value, start_values, system_parameters  # noqa: E402

if _STABLE_PACKAGES is not None and _STABLE_PACKAGES in sys.path:
    sys.path.remove(_STABLE_PACKAGES)

# pythonfmu 0.7.0 re-executes this script at every fmi2Instantiate and then drops one reference to the
# module dict it only borrowed; without one extra reference per execution the dict is freed twice at
# process exit ("corrupted double-linked list").  Same workaround as hold_module_dict in
# fmus/common/auv_fmu_adapter.py (see docs/fmus.md).
globals().setdefault("_pythonfmu_dict_references", []).append(globals())

_FMI_TYPES = {float: Real, int: Integer, str: String}
STATUS_VARIABLE = "fmi_status"  # value reference 0, read by the status shim (same convention as the components)
STATUS_OK, STATUS_ERROR = 0, 3


def ssp_view(resources: str) -> str:
    """A directory laid out as the SSP root: ``SystemStructure.ssd`` and ``resources`` -> this FMU's resources.

    FMI importers extract only what FMI defines (fmpy skips other root
    entries), so the SSD is also stored as ``resources/SystemStructure.ssd``;
    through the link its sources (``resources/plant.fmu``, ...) resolve as in the SSP.
    """
    view = tempfile.mkdtemp(prefix="auv_system_ssp_")
    shutil.copyfile(os.path.join(resources, "SystemStructure.ssd"), os.path.join(view, "SystemStructure.ssd"))
    os.symlink(os.path.abspath(resources), os.path.join(view, "resources"), target_is_directory=True)
    return view


class AuvSystem(Fmi2Slave):
    """The closed loop plant -> estimator -> controller as one co-simulation FMU."""

    author = "auv-cosim"
    description = ("AUV bottom following: the SSP system (plant, estimator, controller FMUs in resources/) "
                   "run by the project's Gauss-Seidel master inside this FMU")
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=100.0, step_size=0.05)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.fmi_status = STATUS_OK
        self._overrides = {}  # system parameters set through FMI, by name
        self._scenario_cache = None  # (name, values) for reporting parameter values
        self._run = None
        self._view = None
        self._failure = None
        self._fixed = None  # parameter values once initialised
        self._outputs = {name: 0.0 for name, _u, _d in SIGNALS}
        self.register_variable(
            Integer(STATUS_VARIABLE, causality=Fmi2Causality.local, variability=Fmi2Variability.discrete,
                    description="FMI status of the last call as the FMU sees it: 0 ok, 3 error (read by the status shim)",
                    getter=lambda: self.fmi_status),
            nested=False)
        for p in system_parameters():
            self.register_variable(
                _FMI_TYPES[p.type](p.name, causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                                   description=p.description,
                                   getter=lambda n=p.name: self._parameter(n),
                                   setter=lambda v, n=p.name: self._set_parameter(n, v)),
                nested=False)
        for name, _unit, description in SIGNALS:
            self.register_variable(
                Real(name, causality=Fmi2Causality.output, variability=Fmi2Variability.continuous,
                     initial=Fmi2Initial.exact, description=description,
                     getter=lambda n=name: self._outputs[n]),
                nested=False)

    # -- parameters -----------------------------------------------------------------------------
    def _parameter(self, name):
        if self._fixed is not None:  # after initialisation: the values of the run (importers poll them)
            return self._fixed[name]
        if name in self._overrides:
            return self._overrides[name]
        if name in ("scenario", "step_size"):
            return next(p.default for p in system_parameters() if p.name == name)
        scenario = self._parameter("scenario")
        if self._scenario_cache is None or self._scenario_cache[0] != scenario:
            try:
                from auv_cosim.scenarios import read_ssv

                values = read_ssv(os.path.join(self.resources, f"{scenario}.ssv"))[2]
            except (ValueError, OSError, TypeError):  # build time (no SSVs yet) or unknown name: schema default
                values = {}
            self._scenario_cache = (scenario, values)
        return effective_value(name, self._scenario_cache[1], self._overrides)

    def _set_parameter(self, name, value):
        if self._fixed is not None:
            self._error(f"parameter {name} is fixed: it cannot change after initialisation")
            return
        self.fmi_status = STATUS_OK
        self._overrides[name] = value

    def _error(self, message):
        self.fmi_status = STATUS_ERROR
        self.log(message, status=Fmi2Status.error, category="logStatusError")

    # -- FMI ------------------------------------------------------------------------------------
    def exit_initialization_mode(self):
        from orchestrator.system_fmu.inner_run import InnerRun

        self.fmi_status = STATUS_OK
        try:
            step = self._parameter("step_size")
            if not (math.isfinite(step) and step > 0.0):
                raise ValueError(f"parameter step_size={step!r} must be a finite number > 0 s")
            self._view = ssp_view(self.resources)
            self._run = InnerRun(self._view, self._parameter("scenario"), start_values(self._overrides), step)
            self._fixed = {p.name: self._parameter(p.name) for p in system_parameters()}
            self._read_outputs()
        except Exception as exc:  # noqa: BLE001 - must not escape: pythonfmu would report fmi2Fatal
            self._close()
            self._failure = f"system FMU: initialisation failed: {exc}"
            self._error(self._failure)

    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self._start_time = float(start_time)

    _start_time = 0.0

    def do_step(self, current_time, step_size):
        self.fmi_status = STATUS_OK
        run = self._run
        if run is None:
            self._error(self._failure or "system FMU: fmi2DoStep before a successful initialisation")
            return False
        expected = self._start_time + run.time
        if abs(current_time - expected) > 1e-9 * max(1.0, abs(expected)):
            self._error(f"system FMU: fmi2DoStep at t={current_time!r} s but the system is at t={expected!r} s "
                        "(it only steps forward from the last communication point)")
            return False
        h = run.step_size
        n = round(step_size / h) if math.isfinite(step_size) else 0
        if n < 1 or abs(n * h - step_size) > 1e-9 * max(1.0, step_size):
            self._error(f"system FMU: communication step {step_size!r} s is not a whole number of inner steps "
                        f"of step_size={h!r} s; use a multiple of it or set the parameter step_size")
            return False
        try:
            for _ in range(n):
                run.step()
        except Exception as exc:  # noqa: BLE001
            # The inner FMUs cannot go on after a refused step: free them now rather than at process exit.
            self._close()
            self._failure = f"system FMU: inner co-simulation failed: {exc}"
            self._error(self._failure)
            return False
        self._read_outputs()
        return True

    def _read_outputs(self):
        self._outputs.update(self._run.signals())

    def _close(self):
        if self._run is not None:
            self._run.close()
            self._run = None
        if self._view is not None:
            shutil.rmtree(self._view, ignore_errors=True)
            self._view = None

    def terminate(self):
        self._close()
