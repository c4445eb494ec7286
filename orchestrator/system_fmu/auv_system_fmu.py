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

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.default_experiment import DefaultExperiment
from pythonfmu.enums import Fmi2Initial, Fmi2Status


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
