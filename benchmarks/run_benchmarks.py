"""Side-by-side benchmark of the closed loop on one ``build/system.ssp``, one step, one horizon.

Runs, in one process and one invocation (each part alone with ``--only``):

* ``master``     orchestrator.master.run_ssp (our Gauss-Seidel master over fmpy)
* ``fmpy``       fmpy.ssp.simulate_ssp on the same SSP and scenario
* ``libcosim``   OSP libcosim (libcosimpy) loading the same SSP
* ``monolithic`` auv_cosim.closed_loop.run_reference with the same parameters
* ``pycontrol``  the same loop written with python-control (benchmarks/pycontrol_loop.py)
* ``same_loop``  monolithic and master on fig03 (fig07 with the linear estimator): the loop python-control
                 runs (its controller is the continuous LQG/LTR with the linear observer, not the EKF)
* ``floor``      pythonfmu's FMI floor: slaves that do nothing, the same numbers of values set and read per step
                 as ours, stepped by our master's own step code
* ``breakdown``  where our master's time goes (instrumented run)
* ``memory``     peak RSS of a 1-hour vs a 100 s run, each in its own subprocess
* ``sweep``      16-run sweep on 2 Dask workers vs serial
* ``cli``        whole processes: ``auv-cosim simulate`` (headline), the python-control script of the loop,
                 ``fmpy simulate build/system.ssp``, the imports alone a pythonfmu loop needs; a repeated
                 in-process ``run_ssp`` vs python-control's ``input_output_response`` (interleaved rounds,
                 see :func:`bench_cli`)

Timing definitions (per macro step, best of ``--repeat``):

* loop: wall time from the first ``doStep`` to the first ``terminate`` (the
  stepping loop with its recording, without FMU loading and instantiation);
* doStep: wall time inside fmpy's ``FMU2Slave.doStep`` (ctypes call into the
  FMU, pythonfmu's C++ wrapper, the slave's Python ``do_step``);
* master overhead: loop - doStep, everything the master does around the FMUs
  (set/get of the connected values, the connections, recording, bookkeeping).

libcosim calls the FMUs from C++, so its doStep is not visible from Python:
its overhead is loop - (time in the slaves' Python ``do_step``, measured) -
(the per-call crossing cost doStep - Python do_step measured under fmpy on the
same FMUs), labelled as derived.
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
import traceback
from collections import defaultdict
from pathlib import Path

# One BLAS thread for every row (as the auv-cosim CLI sets): the loops multiply 5x5 matrices, where
# OpenBLAS's worker threads only spin and make process CPU time twice the wall time.
for _variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")

import numpy as np  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "benchmarks"))

PARTS = ("monolithic", "pycontrol", "master", "same_loop", "floor", "fmpy", "libcosim", "breakdown", "memory",
         "sweep", "cli")
#: parts measured in interleaved rounds (see main)
ROUND_PARTS = ("monolithic", "pycontrol", "master", "same_loop", "fmpy")
#: rows of the same-loop part: our runs on the estimator of the python-control loop (the linear LQG observer)
SAME_LOOP_ROWS = ("monolithic_lin", "master_lin")


# ----------------------------------------------------------------------------- instrumentation


class Timers:
    """Wall-time accumulators around patched callables; :meth:`restore` undoes every patch."""

    def __init__(self):
        self.total = defaultdict(float)
        self.calls = defaultdict(int)
        self.durations = defaultdict(list)  #: per-call wall times (s)
        self.starts = defaultdict(list)  #: per-call start times (s, perf_counter)
        self.first = {}
        self.first_cpu = {}  #: process CPU time (s) at the first call
        self._undo = []

    def median(self, key: str) -> float:
        """Median wall time of one call (s): robust to the other processes of a shared machine."""
        return float(np.median(self.durations[key])) if self.durations[key] else 0.0

    def stamp(self, key: str, started: float) -> None:
        """Record the first call of ``key`` (wall ``started`` and the process CPU time now)."""
        if key not in self.first:
            self.first[key] = started
            self.first_cpu[key] = time.process_time()

    def add(self, key: str, started: float, elapsed: float) -> None:
        """One timed call of ``key``: started at ``started``, ``elapsed`` s long."""
        self.total[key] += elapsed
        self.calls[key] += 1
        self.durations[key].append(elapsed)
        self.starts[key].append(started)

    def timed(self, original, key: str):
        """``original`` wrapped to add its wall time to ``key`` (and stamp the first call)."""
        clock, stamp, add = time.perf_counter, self.stamp, self.add

        def timed(*args, **kwargs):
            started = clock()
            stamp(key, started)
            try:
                return original(*args, **kwargs)
            finally:
                add(key, started, clock() - started)
        return timed

    def wrap(self, owner, attribute: str, key: str, first_only: bool = False):
        own = isinstance(owner, type) and attribute in owner.__dict__
        original = getattr(owner, attribute)
        clock, stamp = time.perf_counter, self.stamp

        # functools.wraps keeps the signature: fmpy derives the ctypes argtypes of fmi2* from the annotations
        if first_only:  # just stamp the first call (cheap)
            @functools.wraps(original)
            def stamped(*args, **kwargs):
                stamp(key, clock())
                return original(*args, **kwargs)
            setattr(owner, attribute, stamped)
        else:
            setattr(owner, attribute, functools.wraps(original)(self.timed(original, key)))
        # a class attribute inherited from a base is restored by deleting the override
        self._undo.append((owner, attribute, original if own or not isinstance(owner, type) else None))

    def restore(self):
        for owner, attribute, original in reversed(self._undo):
            if original is None:
                delattr(owner, attribute)
            else:
                setattr(owner, attribute, original)
        self._undo.clear()


def wrap_fmpy(timers: Timers, full: bool = False):
    """Time FMU2Slave.doStep (and fmi2SetReal/fmi2GetReal with ``full``); stamp the first terminate.

    Also times the same calls of our master, which does not go through
    FMU2Slave's methods: its Python step calls the ctypes functions of
    :meth:`FmuSystem._step_plan` (wrapped here), its C step sums the time
    inside each FMI function itself (read here from :meth:`FmuSystem.run`'s
    per-step trace).
    """
    from fmpy.fmi2 import FMU2Slave

    from orchestrator.master import FmuSystem

    timers.wrap(FMU2Slave, "doStep", "doStep")
    timers.wrap(FMU2Slave, "terminate", "terminate", first_only=True)
    if full:
        # fmpy's setReal/getReal call fmi2SetReal/fmi2GetReal
        timers.wrap(FMU2Slave, "fmi2SetReal", "setReal")
        timers.wrap(FMU2Slave, "fmi2GetReal", "getReal")
    original_plan = FmuSystem._step_plan

    def timed_plan(s):
        (component, set_real, in_vrs, n_in, in_values, in_src, do_step, get_real, out_vrs, n_out,
         out_values, lo, hi) = original_plan(s)
        if full:
            set_real, get_real = timers.timed(set_real, "setReal"), timers.timed(get_real, "getReal")
        return (component, set_real, in_vrs, n_in, in_values, in_src, timers.timed(do_step, "doStep"), get_real,
                out_vrs, n_out, out_values, lo, hi)

    FmuSystem._step_plan = staticmethod(timed_plan)
    timers._undo.append((FmuSystem, "_step_plan", staticmethod(original_plan)))

    # The C step (orchestrator/_stepper.c) calls the FMUs from C, runs many macro steps per call and
    # writes each step's start and its time inside each FMI function into a trace (FmuSystem.run): one
    # "doStep" entry per macro step, stamped at the step's start, like the Python step's three.
    original_run = FmuSystem.run
    keys = [(key, column) for key, column in (("setReal", 1), ("doStep", 2), ("getReal", 3)) if key == "doStep" or full]

    def traced_run(self, k_first, k_stop, h, n_steps, every, rows, trace=None):
        if self.stepper != "c":
            return original_run(self, k_first, k_stop, h, n_steps, every, rows, trace)
        trace = np.zeros((k_stop - k_first, 4))
        timers.stamp("doStep", time.perf_counter())  # the first call: the loop's start, wall and CPU
        result = original_run(self, k_first, k_stop, h, n_steps, every, rows, trace)
        for started, *seconds in trace[:result[1] - k_first + (result[0] == 2)].tolist():
            timers.stamp("doStep", started)
            for key, column in keys:
                timers.add(key, started, seconds[column - 1])
        return result

    FmuSystem.run = traced_run
    timers._undo.append((FmuSystem, "run", original_run))


def wrap_python_do_step(timers: Timers):
    """Time the slaves' Python ``do_step`` (pythonfmu calls it from C++), once the adapter is loaded."""
    # the FMUs' adapter module is named after a digest of its build's code (auv_fmu_adapter_<digest>)
    adapters = [m for name, m in sys.modules.items() if name.startswith("auv_fmu_adapter_") and hasattr(m, "ComponentSlave")]
    if not adapters:
        return False
    for adapter in adapters:
        timers.wrap(adapter.ComponentSlave, "do_step", "python_do_step")
    return True


def bundled_libraries() -> list[str]:
    """Names of the FMUs' private copies of auv_cosim loaded in this process (``auv_cosim_<hash>``)."""
    return sorted(name for name in sys.modules if name.startswith("auv_cosim_") and "." not in name)


def wrap_library(timers: Timers, package: str = "auv_cosim"):
    """Time the library work by component in ``package`` (the FMUs load their own bundled copy)."""
    import importlib

    plant_module = importlib.import_module(f"{package}.plant")
    timers.wrap(importlib.import_module(f"{package}.vehicle").VehicleDynamics, "integrate", "vehicle integration")
    timers.wrap(plant_module, "altimeter_reading", "altimeter")
    timers.wrap(importlib.import_module(f"{package}.estimation").StateEstimator, "step", "estimator (EKF)")
    timers.wrap(importlib.import_module(f"{package}.controller").Controller, "step", "controller")


# ----------------------------------------------------------------------------- scenario


def scenario_values(name: str) -> dict:
    from auv_cosim.scenarios import load_scenario

    _description, values = load_scenario(name)
    return values


def loop_window(timers: Timers) -> float:
    return timers.first["terminate"] - timers.first["doStep"]


def loop_cpu(timers: Timers) -> float:
    """Process CPU time (s) of the loop window: the work done, whatever else runs on the machine."""
    return timers.first_cpu["terminate"] - timers.first_cpu["doStep"]


def step_statistics(timers: Timers, fmus_per_step: int = 3) -> dict:
    """Median macro-step time, doStep time and their difference (s) from the doStep call trace.

    Macro step k spans from the start of its first doStep to the start of the
    next step's first doStep (the last one to the first terminate); both
    fmpy-based masters step the FMUs in the SSD order, one doStep each.
    """
    starts = np.asarray(timers.starts["doStep"])
    durations = np.asarray(timers.durations["doStep"])
    n = len(starts) // fmus_per_step
    bounds = np.append(starts[::fmus_per_step][:n], timers.first["terminate"])
    step = np.diff(bounds)
    do_step = durations[: n * fmus_per_step].reshape(n, fmus_per_step).sum(axis=1)
    return {"median_step_s": float(np.median(step)), "median_doStep_s": float(np.median(do_step)),
            "median_overhead_s": float(np.median(step - do_step))}


# ----------------------------------------------------------------------------- parts


def bench_monolithic(cfg, scenario: str | None = None) -> dict:
    """iterate_reference (what run_reference and ``--monolithic`` run), rows kept in memory like a recorder."""
    from auv_cosim.closed_loop import SIGNAL_NAMES, iterate_reference

    v = scenario_values(scenario or cfg.scenario)
    best, walls = None, []
    for _ in range(cfg.repeat):
        clock = time.perf_counter
        started = clock()
        rows = iterate_reference(v["plant"], v["estimator"], v["controller"], cfg.stop_time, cfg.step)
        kept = [next(rows)]  # building the components (designs, filters) happens here
        cpu_started = time.process_time()
        marks = [clock()]
        for row in rows:
            kept.append(row)
            marks.append(clock())
        cpu = time.process_time() - cpu_started
        wall = marks[-1] - started
        marks = np.asarray(marks)
        result = {"steps": len(kept) - 1, "wall_s": wall, "loop_s": float(marks[-1] - marks[0]), "cpu_s": cpu,
                  "median_step_s": float(np.median(np.diff(marks))),
                  "max_abs_altitude_error": float(np.max(np.abs(
                      np.asarray(kept)[:, 1 + SIGNAL_NAMES.index("altitude_error")])))}
        walls.append(wall)
        best = result if best is None or result["loop_s"] < best["loop_s"] else best
    best["wall_s"] = min(walls)
    return best


def bench_pycontrol(cfg) -> dict:
    import pycontrol_loop

    v = scenario_values(cfg.scenario)
    best = None
    for _ in range(cfg.repeat):
        r = pycontrol_loop.run(v["plant"], v["controller"], cfg.stop_time, cfg.step)
        best = r if best is None or r["wall_s"] < best["wall_s"] else best
    best["loop_s"] = best["wall_s"]
    best["note"] = "continuous loop, linear LQG observer, solve_ivp RK45 defaults"
    return best


def bench_master(cfg, scenario: str | None = None) -> dict:
    from orchestrator.master import run_ssp

    best, walls = None, []
    for _ in range(cfg.repeat):
        timers = Timers()
        wrap_fmpy(timers)
        try:
            started = time.perf_counter()
            r = run_ssp(str(cfg.ssp), scenario=scenario or cfg.scenario, stop_time=cfg.stop_time,
                        step_size=cfg.step, progress=False)
            wall = time.perf_counter() - started
        finally:
            timers.restore()
        n = len(r["time"]) - 1
        per_step = 1 if r.fmi_time_s["stepper"] == "c" else 3  # the C step times all 3 doSteps of a step at once
        result = {"steps": n, "wall_s": wall, "loop_s": loop_window(timers), "cpu_s": loop_cpu(timers),
                  "doStep_s": timers.total["doStep"],
                  "doStep_calls": timers.calls["doStep"] * (3 if per_step == 1 else 1),
                  "max_abs_altitude_error": _max_abs(r), "stepper": r.fmi_time_s["stepper"],
                  **step_statistics(timers, per_step)}
        walls.append(wall)
        best = result if best is None or result["loop_s"] < best["loop_s"] else best
    best["overhead_s"] = best["loop_s"] - best["doStep_s"]
    best["wall_s"] = min(walls)  # the first run in a process also pays the imports
    return best


def bench_same_loop(cfg) -> dict:
    """Monolithic and master on ``--same-loop-scenario`` (fig03): the estimator python-control runs.

    The python-control loop (benchmarks/pycontrol_loop.py) is the continuous
    LQG/LTR controller of :meth:`auv_cosim.lqg.LqgDesign.controller`, i.e. the
    *linear* observer, not the EKF of the headline scenario.  fig03 is fig07
    with ``estimator.mode = linear``: same plant, floor and controller values
    (checked here), so these rows compare the same closed loop.
    """
    head, same = scenario_values(cfg.scenario), scenario_values(cfg.same_loop_scenario)
    for component in ("plant", "controller"):
        if head[component] != same[component]:
            raise ValueError(f"{cfg.same_loop_scenario} and {cfg.scenario} differ in the {component}'s parameters")
    if same["estimator"].get("mode", "linear") != "linear":
        raise ValueError(f"{cfg.same_loop_scenario}: estimator.mode is not linear")
    mono, master = bench_monolithic(cfg, cfg.same_loop_scenario), bench_master(cfg, cfg.same_loop_scenario)
    for r in (mono, master):
        r["note"] = f"{cfg.same_loop_scenario}: {cfg.scenario} with the linear estimator (the loop python-control runs)"
    return dict(zip(SAME_LOOP_ROWS, (mono, master)))


def _fmpy_string_parameters():
    """fmpy 0.3.32's ssp.simulation.set_value raises 'Unsupported type: String'; add the String case."""
    import fmpy.ssp.simulation as sim

    original = sim.set_value
    if getattr(original, "_strings", False):
        return

    def set_value(component, name, value):
        variable = component.variables[name]
        if variable.type == "String":
            component.fmu.setString([variable.valueReference], [str(value)])
        else:
            original(component, name, value)

    set_value._strings = True
    sim.set_value = set_value


def bench_fmpy(cfg) -> dict:
    from fmpy.ssp.simulation import simulate_ssp
    from fmpy.ssp.ssd import read_ssv

    from orchestrator.sweep import scenario_path

    _fmpy_string_parameters()
    parameter_set = read_ssv(str(scenario_path(cfg.scenario)), validate=False)
    best, walls = None, []
    for _ in range(cfg.repeat):
        timers = Timers()
        wrap_fmpy(timers)
        try:
            started = time.perf_counter()
            r = simulate_ssp(str(cfg.ssp), stop_time=cfg.stop_time, step_size=cfg.step, parameter_set=parameter_set)
            wall = time.perf_counter() - started
        finally:
            timers.restore()
        n = timers.calls["doStep"] // 3  # fmpy steps while time < stop: float accumulation may add one
        result = {"steps": n, "wall_s": wall, "loop_s": loop_window(timers), "cpu_s": loop_cpu(timers),
                  "doStep_s": timers.total["doStep"], "doStep_calls": timers.calls["doStep"],
                  "max_abs_altitude_error": float(np.max(np.abs(r["plant.altitude_error"]))),
                  **step_statistics(timers)}
        walls.append(wall)
        best = result if best is None or result["loop_s"] < best["loop_s"] else best
    best["overhead_s"] = best["loop_s"] - best["doStep_s"]
    best["wall_s"] = min(walls)
    best["note"] = "Jacobi order (every FMU stepped on the previous outputs); String parameters set via a shim"
    return best


def bench_libcosim(cfg, crossing_s_per_call: float | None) -> dict:
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    log_output_level(CosimLogLevel.ERROR)  # its debug log (every FMI call) would flood the report

    from auv_cosim.closed_loop import SIGNAL_NAMES
    from orchestrator.master import SIGNAL_SOURCES

    best = None
    n = int(round(cfg.stop_time / cfg.step))
    for _ in range(cfg.repeat):
        timers = Timers()
        started = time.perf_counter()
        execution = CosimExecution.from_ssp_file(str(cfg.ssp), step_size=int(round(cfg.step * 1e9)))  # ns
        observer = CosimObserver.create_time_series(buffer_size=n + 2)
        execution.add_observer(observer)
        index = {info.name.decode() if isinstance(info.name, bytes) else info.name: info.index
                 for info in execution.slave_infos()}
        references = {}
        for slave, slave_index in index.items():
            for variable in execution.slave_variables(slave_index):
                name = variable.name.decode() if isinstance(variable.name, bytes) else variable.name
                references[(slave, name)] = variable.reference
        for column in SIGNAL_NAMES:  # record what our master records
            slave, variable = SIGNAL_SOURCES[column]
            observer.start_time_series(index[slave], references[(slave, variable)], CosimVariableType.REAL)
        execution.step(1)  # initialisation and the first step
        have_python = wrap_python_do_step(timers)
        clock, marks = time.perf_counter, [time.perf_counter()]
        cpu_started = time.process_time()
        for _ in range(n - 1):  # one step per call, to time each (a ctypes call, ~1 us, per step)
            execution.step(1)
            marks.append(clock())
        cpu = time.process_time() - cpu_started  # all threads of the process, libcosim's included
        timers.restore()
        marks = np.asarray(marks)
        loop = float(marks[-1] - marks[0])
        step = np.diff(marks)
        python = np.zeros(len(step))
        if have_python and timers.starts["python_do_step"]:
            owner = np.searchsorted(marks, np.asarray(timers.starts["python_do_step"])) - 1
            keep = (owner >= 0) & (owner < len(step))
            python = np.bincount(owner[keep], weights=np.asarray(timers.durations["python_do_step"])[keep],
                                 minlength=len(step))
        slave, variable = SIGNAL_SOURCES["altitude_error"]
        _steps, _times, values = observer.time_series_real_samples(index[slave], references[(slave, variable)], 0,
                                                                   n + 1)
        wall = time.perf_counter() - started
        result = {"steps": n - 1, "wall_s": wall, "loop_s": loop, "cpu_s": cpu,
                  "python_do_step_s": timers.total["python_do_step"] if have_python else math.nan,
                  "python_do_step_calls": timers.calls["python_do_step"],
                  "max_abs_altitude_error": float(np.max(np.abs(values))) if len(values) else math.nan,
                  "median_step_s": float(np.median(step)), "_step": step, "_python": python}
        del execution
        best = result if best is None or result["loop_s"] < best["loop_s"] else best
    step, python = best.pop("_step"), best.pop("_python")
    if crossing_s_per_call is not None and best["python_do_step_calls"]:
        calls_per_step = best["python_do_step_calls"] / best["steps"]
        best["doStep_s"] = best["python_do_step_s"] + crossing_s_per_call * best["python_do_step_calls"]
        best["overhead_s"] = best["loop_s"] - best["doStep_s"]
        do_step = python + crossing_s_per_call * calls_per_step
        best["median_doStep_s"] = float(np.median(do_step))
        best["median_overhead_s"] = float(np.median(step - do_step))
        best["overhead_derived"] = True
    best["note"] = "fixed-step (Jacobi) algorithm, 22 signals on a time-series observer"
    return best


NULL_SLAVE_SOURCE = '''\
import operator

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.enums import Fmi2Initial


class NullSlave(Fmi2Slave):
    """{n_in} Real inputs, {n_out} Real outputs, a do_step that does nothing; get/set as our adapter's."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.values = {{}}
        for i in range({n_in}):
            self.values[f"u{{i}}"] = 0.0
            self.register_variable(Real(f"u{{i}}", causality=Fmi2Causality.input,
                                        variability=Fmi2Variability.continuous,
                                        getter=(lambda n=f"u{{i}}": self.values[n]), setter=None))
        for i in range({n_out}):
            self.values[f"y{{i}}"] = float(i + 1)  # > 0: the master's health check passes
            self.register_variable(Real(f"y{{i}}", causality=Fmi2Causality.output,
                                        variability=Fmi2Variability.continuous, initial=Fmi2Initial.exact,
                                        getter=(lambda n=f"y{{i}}": self.values[n])))
        self._names = {{vr: v.name for vr, v in self.vars.items()}}
        self._readers = {{}}

    def get_real(self, vrs):
        key = tuple(vrs)
        pick = self._readers.get(key)
        if pick is None:
            pick = self._readers[key] = operator.itemgetter(*[self._names[vr] for vr in key])
        values = pick(self.values)
        return list(values) if len(key) > 1 else [values]

    def set_real(self, vrs, values):
        names = self._names
        self.values.update(zip([names[vr] for vr in vrs], values))

    def do_step(self, current_time, step_size):
        return True
'''


def bench_floor(cfg) -> dict:
    """pythonfmu's FMI floor under our master: null slaves with our slaves' numbers of inputs and outputs.

    Our master's :meth:`FmuSystem.run` (the very code of the co-simulation:
    macro steps, health checks and rows, as ``run_ssp`` calls it) runs over a
    plan of do-nothing pythonfmu FMUs, one per component, each with the
    numbers of values our master sets and reads on that component.
    """
    import ctypes
    from types import SimpleNamespace

    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    from orchestrator.master import FmuSystem, _gil_keeping, parameter_list, typed_values
    from orchestrator.ssp_files import open_ssp, read_ssd

    with tempfile.TemporaryDirectory(prefix="bench_floor_") as tmp:
        tmp = Path(tmp)
        system = read_ssd(open_ssp(str(cfg.ssp), str(tmp / "ssp")))
        ours = FmuSystem(system, str(tmp))
        _name, params = parameter_list(system, {}, None, None)  # the sizes do not depend on the scenario
        ours.instantiate(typed_values(params, ours.parameter_types()), cfg.stop_time)
        sizes = [(s.name, len(s.in_vrs), len(s.out_vrs), list(s.in_src), s.out_lo, s.out_hi) for s in ours.slaves]
        recorded = (ours.record_slots, ours._recorded, ours.altitude_slot, ours.u_slot)
        width = len(ours.buffer)
        ours.free()
        plan, keep, slaves = [], [], []
        stepper = ours.stepper
        for name, n_in, n_out, in_src, lo, hi in sizes:
            source = tmp / f"null_{name}.py"
            source.write_text(NULL_SLAVE_SOURCE.format(n_in=n_in, n_out=n_out).replace(
                "class NullSlave", f"class Null{name.capitalize()}"))
            # In a subprocess: once an FMU ran in this process, pythonfmu's C++ has put that FMU's resources
            # first on sys.path, and its bundled copy of pythonfmu (without the binaries) would build here.
            subprocess.run([sys.executable, "-m", "pythonfmu", "build", "-f", str(source), "-d", str(tmp / name)],
                           check=True, capture_output=True)
            fmu = tmp / name / f"Null{name.capitalize()}.fmu"
            md = read_model_description(str(fmu))
            slave = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(fmu)),
                              modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
            slave.instantiate()
            slave.setupExperiment(startTime=0.0)
            slave.enterInitializationMode()
            slave.exitInitializationMode()
            vr = {v.name: v.valueReference for v in md.modelVariables}
            functions = _gil_keeping(slave.dll, [getattr(slave.dll, f) for f in
                                                 ("fmi2SetReal", "fmi2DoStep", "fmi2GetReal")])
            in_vrs = (ctypes.c_uint * n_in)(*[vr[f"u{i}"] for i in range(n_in)])
            out_vrs = (ctypes.c_uint * n_out)(*[vr[f"y{i}"] for i in range(n_out)])
            in_values, out_values = (ctypes.c_double * n_in)(), (ctypes.c_double * n_out)()
            plan.append((slave.component, functions[0], in_vrs, n_in, in_values, in_src,
                         functions[1], functions[2], out_vrs, n_out, out_values, lo, hi))
            slaves.append(SimpleNamespace(fmu=slave, in_vrs=list(range(n_in)), in_src=in_src, out_vrs=list(range(n_out)),
                                          out_lo=lo, in_vr_array=in_vrs, in_values=in_values, out_vr_array=out_vrs))
            keep.append(slave)
        null = FmuSystem.__new__(FmuSystem)
        null.slaves = slaves
        null.fmi_seconds = (ctypes.c_double * 3)()
        null.record_slots, null._recorded, null.altitude_slot, null.u_slot = recorded
        if stepper == "c":  # our master's own C step over these slaves (FmuSystem._prepare_c_step)
            null.stepper, null.buffer = "c", (ctypes.c_double * width)()
            null._prepare_c_step()
        else:
            null.stepper, null.buffer, null._plan = "python", [0.0] * width, plan
        n = int(round(cfg.stop_time / cfg.step))
        best = math.inf
        chunk = max(1, min(n // 200, 256))  # as orchestrator.master._cosimulate
        rows = np.empty((chunk, 1 + len(null.record_slots)))
        for _ in range(cfg.repeat):
            starts = []
            for k in range(0, n, chunk):
                trace = np.zeros((min(n, k + chunk) - k, 4))
                trace[:, 0] = time.perf_counter()  # the Python step leaves the start times to us
                code, _k, _rows = null.run(k, min(n, k + chunk), cfg.step, n, 1, rows, trace)
                if code:
                    raise RuntimeError(f"null slaves: run returned code {code}")
                starts.extend(trace[:, 0].tolist())
            starts.append(time.perf_counter())
            best = min(best, float(np.median(np.diff(starts))))
        for slave in keep:
            slave.terminate()
            slave.freeInstance()
    return {"steps": n, "median_step_s": best, "stepper": stepper,
            "calls_per_step": sum(3 if n_in else 2 for _, n_in, *_ in sizes),
            "sizes": {name: (n_in, n_out) for name, n_in, n_out, *_ in sizes}}


def bench_breakdown(cfg) -> dict:
    """One instrumented master run: library components, FMI boundary, recording, master."""
    import orchestrator.recording as recording
    from orchestrator.master import run_ssp

    timers = Timers()
    wrap_fmpy(timers, full=True)
    for recorder in (recording.MemoryRecorder, recording.CsvRecorder):
        timers.wrap(recorder, "write", "recording")
        timers.wrap(recorder, "write_rows", "recording")  # the C step's rows, a block per return to Python
    import fmpy.fmi2

    original_instantiate = fmpy.fmi2.FMU2Slave.instantiate

    wrapped = []

    def instantiate(self, *args, **kwargs):  # wrap the slaves' Python do_step as soon as the adapter is loaded
        result = original_instantiate(self, *args, **kwargs)
        for package in bundled_libraries():
            if package not in wrapped:
                wrap_library(timers, package)
                wrapped.append(package)
        if "adapter" not in wrapped and wrap_python_do_step(timers):
            wrapped.append("adapter")
        return result

    fmpy.fmi2.FMU2Slave.instantiate = instantiate
    try:
        r = run_ssp(str(cfg.ssp), scenario=cfg.scenario, stop_time=cfg.stop_time, step_size=cfg.step, progress=False)
    finally:
        fmpy.fmi2.FMU2Slave.instantiate = original_instantiate
        timers.restore()
    n = len(r["time"]) - 1
    loop = loop_window(timers)
    starts = np.asarray(timers.starts["doStep"])
    per_call = r.fmi_time_s["stepper"] != "c"  # the C step: one doStep entry per macro step (all 3 FMUs)
    bounds = np.append(starts[::3 if per_call else 1][:n], timers.first["terminate"])
    step = np.diff(bounds)

    def per_step(key):  # wall time of the calls of ``key`` in each macro step (s)
        if not timers.starts[key]:
            return np.zeros(len(step))
        owner = np.searchsorted(bounds, np.asarray(timers.starts[key]), side="right") - 1
        keep = (owner >= 0) & (owner < len(step))
        return np.bincount(owner[keep], weights=np.asarray(timers.durations[key])[keep], minlength=len(step))

    library_keys = ("vehicle integration", "altimeter", "estimator (EKF)", "controller")
    library = {k: per_step(k) for k in library_keys}
    library_sum = sum(library.values())
    python = per_step("python_do_step")
    do_step, set_get = per_step("doStep"), per_step("setReal") + per_step("getReal")
    recording_time = per_step("recording")
    fmi_calls = do_step + set_get
    parts = dict(library)
    parts["FMU adapters (Python do_step outside the library)"] = python - library_sum
    parts["FMI crossing (doStep + set/getReal minus Python do_step)"] = fmi_calls - python
    parts["recording"] = recording_time
    parts["master bookkeeping (rest of the loop)"] = step - fmi_calls - recording_time
    if per_call:
        pairs = min(len(timers.durations["doStep"]), len(timers.durations["python_do_step"]))
        crossing = (np.asarray(timers.durations["doStep"][:pairs])
                    - np.asarray(timers.durations["python_do_step"][:pairs]))
    else:  # per macro step: 3 doSteps minus 3 Python do_steps
        pairs = len(step)
        crossing = (do_step - python) / 3.0
    return {"steps": n, "loop_s": loop, "median_step_s": float(np.median(step)),
            "parts_mean_s": {k: float(v.sum() / n) for k, v in parts.items()},
            "parts_median_s": {k: float(np.median(v)) for k, v in parts.items()},
            "boundary_share_mean": float((fmi_calls - library_sum).sum() / step.sum()),
            "boundary_share_median": float(np.median((fmi_calls - library_sum) / step)),
            "overhead_mean_s": float((step - do_step).sum() / n), "overhead_median_s": float(np.median(step - do_step)),
            "set_get_median_s": float(np.median(set_get)),
            "crossing_median_s_per_call": float(np.median(crossing)) if pairs else math.nan,
            "stepper": r.fmi_time_s["stepper"],
            "note": "instrumented run: each of the ~20 timed calls per step adds ~0.3 us"}


def _status_kB(field: str) -> int:
    """A ``/proc/self/status`` field in kB (VmRSS: now, VmHWM: peak of this process image)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1])
    raise KeyError(field)


def _memory_child(args) -> None:
    """Child process: one run streamed to a CSV (``keep_results=False``, as ``auv-cosim simulate`` without
    ``--plot``); prints its RSS before the run and its peak (kB).

    VmHWM (not getrusage's ru_maxrss, which Linux carries over fork/exec from
    the parent) is the peak of this process alone.
    """
    from orchestrator.master import run_ssp

    baseline = _status_kB("VmRSS")
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "run.csv")
        started = time.perf_counter()
        r = run_ssp(args.ssp, scenario=args.scenario, stop_time=args.stop_time, step_size=args.step,
                    output_file=out, monolithic=args.engine == "monolithic", progress=False, keep_results=False)
        wall = time.perf_counter() - started
        size = os.path.getsize(out)
    peak = _status_kB("VmHWM")
    print(json.dumps({"steps": r.summary.rows - 1, "baseline_rss_kB": baseline, "peak_rss_kB": peak, "wall_s": wall,
                      "csv_bytes": size, "ru_maxrss_kB": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss}))


def bench_memory(cfg) -> dict:
    out = {}
    for engine in ("cosim", "monolithic"):
        for stop in (cfg.stop_time, cfg.memory_stop_time):
            cmd = [sys.executable, __file__, "--memory-child", "--engine", engine, "--ssp", str(cfg.ssp),
                   "--scenario", cfg.scenario, "--stop-time", repr(stop), "--step", repr(cfg.step)]
            proc = subprocess.run(cmd, capture_output=True, text=True)
            if proc.returncode != 0:
                out[f"{engine} {stop:g} s"] = {"error": proc.stderr.strip().splitlines()[-1:] or proc.returncode}
                continue
            out[f"{engine} {stop:g} s"] = json.loads(proc.stdout.strip().splitlines()[-1])
    return out


def bench_sweep(cfg) -> dict:
    """16 runs of the headline scenario under +-50% coefficient uncertainty: serial vs 2 Dask workers.

    Each sweep is a fresh ``auv-cosim sweep`` process.  First ``cfg.sweep_repeat`` rounds of
    ``--serial`` then ``--workers 2`` (the embedded LocalCluster, started by the command), with
    nothing else running.  Then ``auv-cosim cluster --workers 2`` is started and left running (what
    iterating on a design with a cluster kept up costs; it warms its workers up with the SSP), and as
    many rounds of ``--serial`` then ``--scheduler`` of it.  A round's ratio compares the two sweeps
    run one after the other, so a drift of the machine's speed over the minutes this takes moves
    both; the medians of the rounds' ratios are the figures.
    """
    import re
    import statistics

    import pandas as pd

    def sweep(tmp, label, extra, attempt):
        table = os.path.join(tmp, f"{label.replace(' ', '_')}_{attempt}.parquet")
        cmd = [sys.executable, "-m", "orchestrator.cli", "sweep", "--scenario", cfg.scenario, "--monte-carlo",
               str(cfg.sweep_runs), "--seed", "1", "--hydro-uncertainty", "0.5", "--stop-time", repr(cfg.stop_time),
               "--step", repr(cfg.step), "--ssp", str(cfg.ssp), "--no-progress", "-o", table] + extra + (
               ["--monolithic"] if cfg.sweep_monolithic else [])
        started = time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO)
        wall = time.perf_counter() - started
        if proc.returncode != 0:
            raise RuntimeError(f"sweep {label} failed: {proc.stderr.strip()[-500:]}")
        split = re.search(r"start-up ([0-9.]+) s, runs ([0-9.]+) s", proc.stdout)
        frame = pd.read_parquet(table)
        # The runs: from the first run's start to the last run's end, by the rows' own clocks (one host,
        # time.time()); the summary line's 0.1 s resolution is 8 % of the parallel runs.
        execute = float(frame["finished_at"].max() - (frame["finished_at"] - frame["wall_time_s"]).min())
        return {"wall_s": wall, "runs": len(frame), "ok": int((frame["status"] == "ok").sum()),
                "sum_run_wall_s": float(frame["wall_time_s"].sum()),
                "sum_run_cpu_s": float(frame["cpu_time_s"].sum()),
                "cpu_per_worker_s": [float(v) for v in frame.groupby("pid")["cpu_time_s"].sum()],
                "startup_s": float(split.group(1)) if split else math.nan,
                "execute_s": execute, "command": " ".join(cmd[1:])}

    rounds = {"2 workers": [], "running cluster": []}  # per round: (serial sweep, parallel sweep)
    with tempfile.TemporaryDirectory() as tmp:
        for attempt in range(cfg.sweep_repeat):
            rounds["2 workers"].append((sweep(tmp, "serial", ["--serial"], attempt),
                                        sweep(tmp, "2 workers", ["--workers", "2"], attempt)))
        cluster = subprocess.Popen([sys.executable, "-m", "orchestrator.cli", "cluster", "--workers", "2",
                                    "--ssp", str(cfg.ssp)], stdout=subprocess.PIPE, text=True, cwd=REPO)
        try:
            line = cluster.stdout.readline()
            if not line.startswith("scheduler "):
                raise RuntimeError(f"auv-cosim cluster did not start: {line.strip()!r}")
            address = line.split()[1]
            for attempt in range(cfg.sweep_repeat):
                rounds["running cluster"].append((sweep(tmp, "serial", ["--serial"], cfg.sweep_repeat + attempt),
                                                  sweep(tmp, "running cluster", ["--scheduler", address], attempt)))
        finally:
            cluster.terminate()
            cluster.communicate(timeout=60)
    out = {"engine": "monolithic" if cfg.sweep_monolithic else "cosim", "rounds": rounds}
    for label, pairs in rounds.items():
        for key, what in (("wall_s", "end_to_end"), ("execute_s", "runs")):
            ratios = [serial[key] / parallel[key] for serial, parallel in pairs]
            out[f"{label}: {what}"] = {"median": statistics.median(ratios), "min": min(ratios), "max": max(ratios),
                                       "rounds": ratios}
    serials = [serial for pairs in rounds.values() for serial, _ in pairs]
    out["serial"] = min(serials, key=lambda r: r["execute_s"])  # the fastest of each kind, to show the split
    for label, pairs in rounds.items():
        out[label] = min((parallel for _, parallel in pairs), key=lambda r: r["execute_s"])
    out["serial_fixed_s"] = statistics.median(r["wall_s"] - r["execute_s"] for r in serials)
    out["serial_runs_s"] = statistics.median(r["execute_s"] for r in serials)
    return out


# ----------------------------------------------------------------------------- report


# ----------------------------------------------------------------------------- cli: whole processes, repeated calls

#: The ``cli`` part's process rows: label -> argv after the interpreter (``{ssp}``, ``{native}``, ``{csv}`` filled in).
CLI_PROCESSES = {
    "auv-cosim simulate (fig07)": ["-m", "orchestrator.cli", "simulate", "{ssp}", "--output-file", "{csv}"],
    "auv-cosim simulate (fig03)": ["-m", "orchestrator.cli", "simulate", "{ssp}", "--scenario", "fig03",
                                   "--output-file", "{csv}"],
    "auv-cosim simulate native": ["-m", "orchestrator.cli", "simulate", "{native}", "--output-file", "{csv}"],
    "python-control script": [str(REPO / "benchmarks" / "pycontrol_loop.py"), "fig07"],
    "fmpy simulate system.ssp": ["-m", "fmpy.cli", "simulate", "{ssp}", "--output-file", "{csv}"],
    # what a process running the pythonfmu FMUs cannot avoid importing: numba (their compiled kernels),
    # scipy.linalg (their designs' Riccati equations and matrix exponentials), fmpy and pythonfmu
    "imports of the pythonfmu loop": ["-c", "import numpy, scipy.linalg, numba, fmpy.fmi2, pythonfmu"],
    "imports without numba, scipy": ["-c", "import numpy, fmpy.fmi2, pythonfmu"],
}
#: The in-process rows: repeated calls in one process after a first one.
CLI_CALLS = ("run_ssp system.ssp", "run_ssp system-native.ssp", "input_output_response")


def _child_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def _timed_process(argv: list, env: dict) -> tuple:
    """(wall s, CPU s) of one whole child process, from fork to exit (its CPU from RUSAGE_CHILDREN)."""
    cpu, started = _child_cpu(), time.perf_counter()
    done = subprocess.run([sys.executable, *argv], env=env, cwd=REPO, capture_output=True, text=True, timeout=600)
    wall = time.perf_counter() - started
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(argv)}: exit {done.returncode}: {done.stderr.strip()[-300:]}")
    return wall, _child_cpu() - cpu


def bench_cli(cfg) -> dict:
    """Whole processes and repeated in-process calls, in interleaved rounds (``--repeat``), after one
    unmeasured round (bytecode written, numba's kernel cache filled, the files in the page cache).

    The processes run as a user runs them: the same interpreter, bytecode caching on (this machine's
    sandbox sets ``PYTHONDONTWRITEBYTECODE``, which makes every process compile the project's sources
    again), one BLAS thread (as the CLI sets).  A process's time is fork to exit; its CPU time from
    ``RUSAGE_CHILDREN``.  In-process: :func:`orchestrator.master.run_ssp` of the headline scenario
    called again in this process (its SSP unzipped, parsed and its FMUs loaded by the first call) and
    python-control's ``input_output_response`` of the same loop, wall and process CPU time per call.
    """
    import pycontrol_loop

    from orchestrator.master import run_ssp

    native = cfg.ssp.with_name("system-native.ssp")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    env.update(OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    walls, cpus = defaultdict(list), defaultdict(list)
    values = scenario_values(cfg.scenario)
    with tempfile.TemporaryDirectory(prefix="bench_cli_") as tmp:
        fill = {"{ssp}": str(cfg.ssp), "{native}": str(native), "{csv}": os.path.join(tmp, "out.csv")}
        calls = {
            "run_ssp system.ssp": lambda: run_ssp(str(cfg.ssp), scenario=cfg.scenario, progress=False),
            "run_ssp system-native.ssp": lambda: run_ssp(str(native), scenario=cfg.scenario, progress=False),
            "input_output_response": lambda: pycontrol_loop.run(values["plant"], values["controller"],
                                                                cfg.stop_time, cfg.step),
        }
        for index in range(cfg.repeat + 1):
            for label, argv in CLI_PROCESSES.items():
                wall, cpu = _timed_process([fill.get(a, a) for a in argv], env)
                if index:
                    walls[label].append(wall)
                    cpus[label].append(cpu)
            for label, call in calls.items():
                cpu, started = time.process_time(), time.perf_counter()
                r = call()
                wall = time.perf_counter() - started
                if label == "input_output_response":  # its own clock: input_output_response alone, not the build
                    wall, cpu_used = r["wall_s"], r["cpu_s"]
                else:
                    cpu_used = time.process_time() - cpu
                if index:
                    walls[label].append(wall)
                    cpus[label].append(cpu_used)
            print(f"[cli] round {index}/{cfg.repeat}{' (warm-up)' if not index else ''} done", file=sys.stderr,
                  flush=True)
    return {label: {"best_wall_s": min(walls[label]), "median_wall_s": float(np.median(walls[label])),
                    "best_cpu_s": min(cpus[label]), "median_cpu_s": float(np.median(cpus[label])),
                    "process": label in CLI_PROCESSES}
            for label in list(CLI_PROCESSES) + list(CLI_CALLS)}


def print_cli(r: dict) -> None:
    """The ``cli`` part's table, its ratios and the issue's goals."""
    p = print
    p("cli: whole processes (fork to exit) and repeated in-process calls, best and median of the rounds;")
    p("wall and CPU time in s (CPU: the work, whatever else runs on the machine):")
    p(f"  {'':<32}{'best wall':>10}{'median':>8}{'best CPU':>10}{'median':>8}")
    for label, row in r.items():
        if label == "run_ssp system.ssp":
            p("  in one process, called again:")
        p(f"  {label:<32}{row['best_wall_s']:>10.3f}{row['median_wall_s']:>8.3f}{row['best_cpu_s']:>10.3f}"
          f"{row['median_cpu_s']:>8.3f}")

    def ratio(slow, fast, key):
        return r[slow][key] / r[fast][key]

    p("ratios (> 1: the second is slower), best and median wall, best CPU:")
    for fast, slow in (("auv-cosim simulate (fig07)", "python-control script"),
                       ("auv-cosim simulate (fig03)", "python-control script"),
                       ("auv-cosim simulate native", "python-control script"),
                       ("run_ssp system.ssp", "input_output_response"),
                       ("run_ssp system-native.ssp", "input_output_response"),
                       ("run_ssp system-native.ssp", "run_ssp system.ssp")):
        p(f"  {fast + ' vs ' + slow:<58}{ratio(slow, fast, 'best_wall_s'):6.2f}x"
          f"{ratio(slow, fast, 'median_wall_s'):7.2f}x{ratio(slow, fast, 'best_cpu_s'):7.2f}x")
    goals = [("auv-cosim simulate system.ssp >= 4x python-control script (process)",
              ratio("python-control script", "auv-cosim simulate (fig07)", "best_wall_s"), 4.0, "x"),
             ("auv-cosim simulate system.ssp <= 1.0 s (process)", r["auv-cosim simulate (fig07)"]["best_wall_s"],
              -1.0, " s"),
             ("repeated run_ssp >= 5x input_output_response",
              ratio("input_output_response", "run_ssp system.ssp", "best_wall_s"), 5.0, "x"),
             ("fmpy simulate build/system.ssp <= 1.5 s (process)", r["fmpy simulate system.ssp"]["best_wall_s"],
              -1.5, " s")]
    p("goals (issue 17; best wall time, CPU time in brackets where it differs from the wall's verdict):")
    for label, value, goal, unit in goals:
        met = value <= -goal if goal < 0 else value >= goal
        p(f"  {label:<72}{value:7.2f}{unit}  {'met' if met else 'NOT met'}")
    p(f"  (CPU: simulate {r['auv-cosim simulate (fig07)']['best_cpu_s']:.2f} s, fmpy simulate "
      f"{r['fmpy simulate system.ssp']['best_cpu_s']:.2f} s, python-control script / simulate "
      f"{ratio('python-control script', 'auv-cosim simulate (fig07)', 'best_cpu_s'):.2f}x)")
    target = r["python-control script"]["best_wall_s"] / 4.0
    floor = r["imports of the pythonfmu loop"]["best_wall_s"]
    p(f"  the 4x goal leaves a simulate process {target:.3f} s; importing numba, scipy.linalg, fmpy and pythonfmu "
      f"alone takes {floor:.3f} s ({r['imports without numba, scipy']['best_wall_s']:.3f} s without numba and "
      "scipy.linalg)")
    p("")


def _max_abs(r) -> float:
    return float(np.max(np.abs(np.asarray(r["altitude_error"]))))


def machine() -> dict:
    cpu = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    import control
    import distributed
    import fmpy

    try:
        from importlib.metadata import version

        libcosim = version("libcosimpy")
    except Exception:  # noqa: BLE001
        libcosim = "?"
    return {"nproc": os.cpu_count(), "cpu": cpu, "python": platform.python_version(), "platform": platform.platform(),
            "fmpy": fmpy.__version__, "control": control.__version__, "libcosimpy": libcosim,
            "distributed": distributed.__version__}


def per_step_us(r: dict, key: str) -> float:
    return 1e6 * r[key] / r["steps"]


def print_report(cfg, results: dict, errors: dict) -> None:
    p = print
    m = machine()
    p(f"machine: {m['nproc']} x {m['cpu']}, Python {m['python']}, {m['platform']}")
    p(f"versions: fmpy {m['fmpy']}, python-control {m['control']}, libcosimpy {m['libcosimpy']}, "
      f"distributed {m['distributed']}")
    p(f"scenario {cfg.scenario}, stop time {cfg.stop_time:g} s, step {cfg.step:g} s, SSP {cfg.ssp}, "
      f"best of {cfg.repeat} interleaved rounds")
    load = cfg.load_average
    p(f"load average (1 min) at start {load[0]:.2f}, at end {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    p("")
    rows = [k for k in ("monolithic", "master", "fmpy", "libcosim", "pycontrol") + SAME_LOOP_ROWS if k in results]
    if rows:
        p("throughput: loop = stepping and recording, without loading the FMUs (best of the repeats); wall and")
        p("process CPU time per macro step (CPU: the work done, whatever else runs on the machine); overhead =")
        p("wall time outside the FMUs' doStep (mean = total / steps; median over the macro steps, robust to load):")
        p(f"{'run':<15}{'steps':>6}{'wall s':>8}{'loop s':>8}{'steps/s':>9}{'us/step':>9}{'median':>8}{'cpu us':>8}"
          f"{'overhead mean':>15}{'median':>8}{'max|y-yd|':>11}")
        for k in rows:
            r = results[k]
            mean_overhead = per_step_us(r, "overhead_s") if "overhead_s" in r else math.nan
            median = 1e6 * r.get("median_step_s", math.nan)
            median_overhead = 1e6 * r.get("median_overhead_s", math.nan)
            cpu = per_step_us(r, "cpu_s") if "cpu_s" in r else math.nan
            mark = "*" if r.get("overhead_derived") else " "
            p(f"{k:<15}{r['steps']:>6}{r['wall_s']:>8.3f}{r['loop_s']:>8.3f}{r['steps'] / r['loop_s']:>9.0f}"
              f"{per_step_us(r, 'loop_s'):>9.1f}{median:>8.1f}{cpu:>8.1f}{mean_overhead:>14.1f}{mark}"
              f"{median_overhead:>8.1f}{r.get('max_abs_altitude_error', math.nan):>11.4f}")
        p("  times in us per macro step; max|y-yd| in m over the run (Jacobi masters and the continuous loop differ)")
        if any(results[k].get("overhead_derived") for k in rows):
            p("  * libcosim: doStep is not visible from Python; overhead = loop - the slaves' Python do_step -")
            p("    the per-call FMI crossing cost measured under fmpy on the same FMUs (breakdown part)")
        for k in rows:
            if results[k].get("note"):
                p(f"  {k}: {results[k]['note']}")
        p("")
        p("ratios of loop time per macro step, measured in this one invocation (> 1: the first is faster):")
        p(f"  {'':<28}{'wall':>8}{'CPU':>8}{'median wall':>13}{'end to end':>12}")

        def ratio(a, b, key):
            ra, rb = results[a], results[b]
            if key not in ra or key not in rb:
                return math.nan
            return (rb[key] / rb["steps"]) / (ra[key] / ra["steps"]) if key != "median_step_s" else rb[key] / ra[key]

        pairs = [("master", "fmpy"), ("master", "libcosim"), ("monolithic", "master"),
                 ("master", "pycontrol"), ("monolithic", "pycontrol"),
                 ("master_lin", "pycontrol"), ("monolithic_lin", "pycontrol")]
        for a, b in pairs:
            if a in results and b in results:
                p(f"  {a + ' vs ' + b:<28}{ratio(a, b, 'loop_s'):>7.2f}x{ratio(a, b, 'cpu_s'):>7.2f}x"
                  f"{ratio(a, b, 'median_step_s'):>12.2f}x{ratio(a, b, 'wall_s'):>11.2f}x")
        targets = []
        for a, goal in (("master_lin", 5.0), ("monolithic_lin", 10.0), ("master", 5.0), ("monolithic", 10.0)):
            if a in results and "pycontrol" in results:
                label = ("co-simulation" if a.startswith("master") else "monolithic") + (
                    " (same loop)" if a in SAME_LOOP_ROWS else f" ({cfg.scenario}, EKF)")
                targets.append((f"{label} >= {goal:g}x python-control", ratio(a, "pycontrol", "loop_s"),
                                ratio(a, "pycontrol", "cpu_s"), goal))
        for other in ("fmpy", "libcosim"):
            if "master" in results and other in results and "median_overhead_s" in results[other]:
                mine, theirs = results["master"], results[other]
                mean_ratio = (mine["overhead_s"] / mine["steps"]) / (theirs["overhead_s"] / theirs["steps"])
                targets.append((f"master overhead <= 0.5 x {other}'s", mean_ratio,
                                mine["median_overhead_s"] / theirs["median_overhead_s"], -0.5))
        if targets:
            p("targets (speed ratios: wall and CPU; overhead ratios: mean and median per step):")
            for label, first, second, goal in targets:
                ok = (lambda v: v <= -goal) if goal < 0 else (lambda v: v >= goal)
                if "EKF" in label:  # python-control's loop has the linear observer: not the same loop
                    p(f"  {label:<48}{first:7.2f} {'':<8}{second:7.2f}   (not the same loop: printed, not a target)")
                    continue
                p(f"  {label:<48}{first:7.2f} {'met' if ok(first) else 'NOT met':<8}{second:7.2f} "
                  f"{'met' if ok(second) else 'NOT met'}")
        p("")
    if "floor" in results:
        f = results["floor"]
        sizes = ", ".join(f"{k} {i} in / {o} out" for k, (i, o) in f["sizes"].items())
        p(f"pythonfmu floor: our master's step code ({f['stepper']} step) over do-nothing pythonfmu slaves ({sizes}; "
          f"{f['calls_per_step']} FMI calls per step):")
        p(f"  median {1e6 * f['median_step_s']:.1f} us per macro step (best of {cfg.repeat})")
        if "pycontrol" in results:
            budget = per_step_us(results["pycontrol"], "loop_s") / 5.0
            p(f"  the 5x co-simulation target allows python-control's {5 * budget:.1f} / 5 = {budget:.1f} us per "
              f"step: the floor alone is {100e6 * f['median_step_s'] / budget:.0f} % of it, before any model work")
        p("")
    if "breakdown" in results:
        b = results["breakdown"]
        p(f"where our master's time goes (instrumented run, {b['stepper']} step, {b['steps']} steps, "
          f"loop {b['loop_s']:.3f} s; "
          f"per macro step: mean {1e6 * b['loop_s'] / b['steps']:.0f} us, median {1e6 * b['median_step_s']:.0f} us):")
        p(f"  {'':<58}{'mean us':>9}{'median us':>11}{'share':>8}")
        for name, seconds in b["parts_mean_s"].items():
            p(f"  {name:<58}{1e6 * seconds:>9.1f}{1e6 * b['parts_median_s'][name]:>11.1f}"
              f"{100 * seconds * b['steps'] / b['loop_s']:>7.1f}%")
        p(f"  share of co-simulation time at the FMI boundary (FMI calls minus library work): "
          f"{100 * b['boundary_share_mean']:.1f} % (median over steps {100 * b['boundary_share_median']:.1f} %)")
        p(f"  master overhead outside doStep: mean {1e6 * b['overhead_mean_s']:.1f} us/step, median "
          f"{1e6 * b['overhead_median_s']:.1f} us/step (of which set/getReal median {1e6 * b['set_get_median_s']:.1f})")
        p(f"  FMI crossing per doStep call (doStep - Python do_step), median: "
          f"{1e6 * b['crossing_median_s_per_call']:.1f} us")
        p("")
    if "memory" in results:
        p("memory (each run in its own subprocess via run_ssp(output_file=...), CSV streamed to disk;")
        p("peak = VmHWM of the child, 'before' = its VmRSS after the imports, before run_ssp):")
        for label, r in results["memory"].items():
            if "error" in r:
                p(f"  {label:<22} error: {r['error']}")
            else:
                p(f"  {label:<18}{r['steps']:>7} steps  peak RSS {r['peak_rss_kB'] / 1024:7.1f} MB  "
                  f"(before the run {r['baseline_rss_kB'] / 1024:6.1f} MB)  CSV {r['csv_bytes'] / 1e6:6.1f} MB  "
                  f"{r['wall_s']:6.1f} s")
        for engine in ("cosim", "monolithic"):
            short, long = (results["memory"].get(f"{engine} {t:g} s", {}) for t in
                           (cfg.stop_time, cfg.memory_stop_time))
            if "peak_rss_kB" in short and "peak_rss_kB" in long:
                growth = (long["peak_rss_kB"] - short["peak_rss_kB"]) / 1024
                p(f"  {engine}: {cfg.memory_stop_time:g} s run peaks {growth:+.1f}"
                  f" MB over the {cfg.stop_time:g} s run")
        p("")
    if "sweep" in results:
        s = results["sweep"]
        p(f"sweep: {cfg.sweep_runs} runs of {cfg.scenario} (+-50% hydrodynamic coefficients), engine {s['engine']}, "
          f"each sweep a fresh CLI process; {cfg.sweep_repeat} rounds of serial then parallel, the embedded "
          f"cluster's rounds first, then those of a kept-up cluster")
        p("  the fastest sweep of each kind: CLI wall time = the rest + start-up (the sweep's summary line) + runs")
        p("  (first run's start to last run's end, from the rows):")
        startup = {"serial": "imports, FMUs loaded", "2 workers": "the same, then the cluster forked",
                   "running cluster": "connect to auv-cosim cluster; its workers are warm"}
        for label in ("serial", "2 workers", "running cluster"):
            r = s[label]
            workers = ", ".join(f"{v:.1f}" for v in r["cpu_per_worker_s"])
            rest = r["wall_s"] - r["startup_s"] - r["execute_s"]
            p(f"  {label:<15} {r['wall_s']:5.2f} s wall = interpreter, CLI and shutdown {rest:.2f} s + start-up "
              f"{r['startup_s']:.1f} s ({startup[label]}) + runs {r['execute_s']:.2f} s")
            p(f"  {'':<15} {r['ok']}/{r['runs']} ok; sum over the runs: {r['sum_run_wall_s']:.1f} s wall, "
              f"{r['sum_run_cpu_s']:.1f} s CPU; run CPU per process: {workers} s")
        p("  speed-up vs serial: median of the rounds' ratios [lowest-highest] (the target: >= 1.7x on the runs,")
        p("  the work a sweep spreads over its workers; end to end adds each command's fixed start-up, see below):")
        for label, text in (("2 workers", "2 workers (embedded LocalCluster)"),
                            ("running cluster", "2 workers of auv-cosim cluster (--scheduler)")):
            for what in ("runs", "end_to_end"):
                r = s[f"{label}: {what}"]
                verdict = f" (target >= 1.7x: {'met' if r['median'] >= 1.7 else 'NOT met'})" if what == "runs" else ""
                p(f"    {text + ', ' + what.replace('_', ' ') + ':':<58}{r['median']:5.2f}x [{r['min']:.2f}-"
                  f"{r['max']:.2f}]{verdict}")
        fixed, runs = s["serial_fixed_s"], s["serial_runs_s"]
        p(f"  end-to-end bound of a command that starts its own workers: with the serial command's fixed {fixed:.1f} s "
          f"(median; each worker needs it too) and its runs ({runs:.1f} s) exactly halved by a cluster that starts in "
          f"no time, end to end would be {(fixed + runs) / (fixed + runs / 2):.2f}x")
        p(f"  command: auv-cosim {s['2 workers']['command'].split('cli ', 1)[-1]}")
        p("")
    if "cli" in results:
        print_cli(results["cli"])
    for part, message in errors.items():
        p(f"{part}: FAILED: {message}")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--ssp", type=Path, default=REPO / "build" / "system.ssp")
    parser.add_argument("--scenario", default="fig07")
    parser.add_argument("--same-loop-scenario", default="fig03",
                        help="the headline scenario with the estimator python-control runs (default fig03: linear)")
    parser.add_argument("--stop-time", type=float, default=100.0)
    parser.add_argument("--step", type=float, default=0.05)
    parser.add_argument("--repeat", type=int, default=5,
                        help="interleaved rounds of the throughput runs, the best of each kept (default 5)")
    parser.add_argument("--only", nargs="+", choices=PARTS, default=None, help="run only these parts")
    parser.add_argument("--skip", nargs="+", choices=PARTS, default=[], help="skip these parts")
    parser.add_argument("--memory-stop-time", type=float, default=3600.0)
    parser.add_argument("--sweep-runs", type=int, default=16)
    parser.add_argument("--sweep-monolithic", action="store_true", help="sweep part on the in-process run")
    parser.add_argument("--sweep-repeat", type=int, default=7,
                        help="rounds of a serial and a 2-worker sweep, per cluster kind (default 7)")
    parser.add_argument("--json", type=Path, default=None, help="also write the raw results as JSON")
    parser.add_argument("--memory-child", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--engine", default="cosim", help=argparse.SUPPRESS)
    cfg = parser.parse_args(argv)
    if cfg.memory_child:
        _memory_child(cfg)
        return 0
    cfg.load_average = os.getloadavg()
    parts = [p for p in (cfg.only or PARTS) if p not in cfg.skip]
    needs_ssp = {"master", "same_loop", "floor", "fmpy", "libcosim", "breakdown", "memory"}
    if not cfg.sweep_monolithic:
        needs_ssp.add("sweep")
    if needs_ssp & set(parts) and not cfg.ssp.is_file():
        print(f"{cfg.ssp} not found: run 'auv-cosim build' first (parts needing it will fail)", file=sys.stderr)
    results, errors = {}, {}
    # breakdown before libcosim: libcosim's derived overhead uses the crossing cost measured here.
    order = [p for p in ("monolithic", "pycontrol", "master", "same_loop", "floor", "fmpy", "breakdown", "libcosim",
                         "memory", "sweep", "cli") if p in parts]
    # The throughput parts run in rounds, each round every part once, the best round of each row kept: a
    # shared machine's speed drifts by tens of per cent over a minute, and interleaving keeps that drift out
    # of the ratios (part after part, a ratio compared the machine at two different times).
    rounds = [p for p in ROUND_PARTS if p in order]
    for index in range(cfg.repeat):
        for part in rounds:
            started = time.perf_counter()
            print(f"[{part}] round {index + 1}/{cfg.repeat} ...", file=sys.stderr, flush=True)
            try:
                once = argparse.Namespace(**{**vars(cfg), "repeat": 1})
                fresh = bench_same_loop(once) if part == "same_loop" else {part: globals()[f"bench_{part}"](once)}
                for key, row in fresh.items():
                    kept = results.get(key)
                    if kept is None or row["loop_s"] < kept["loop_s"]:
                        row["wall_s"] = min(row["wall_s"], kept["wall_s"]) if kept else row["wall_s"]
                        results[key] = row
                    else:
                        kept["wall_s"] = min(kept["wall_s"], row["wall_s"])
            except Exception as exc:  # noqa: BLE001 - a peer tool failing must not stop the others
                errors[part] = f"{type(exc).__name__}: {exc}"
                traceback.print_exc(file=sys.stderr)
            print(f"[{part}] {time.perf_counter() - started:.1f} s", file=sys.stderr, flush=True)
    for part in (p for p in order if p not in rounds):
        started = time.perf_counter()
        print(f"[{part}] running ...", file=sys.stderr, flush=True)
        try:
            if part == "libcosim":
                b = results.get("breakdown")
                crossing = b["crossing_median_s_per_call"] if b else None
                results[part] = bench_libcosim(cfg, crossing)
            elif part == "same_loop":
                results.update(bench_same_loop(cfg))
            else:
                results[part] = globals()[f"bench_{part}"](cfg)
        except Exception as exc:  # noqa: BLE001 - a peer tool failing must not stop the others
            errors[part] = f"{type(exc).__name__}: {exc}"
            traceback.print_exc(file=sys.stderr)
        print(f"[{part}] {time.perf_counter() - started:.1f} s", file=sys.stderr, flush=True)
    print_report(cfg, results, errors)
    if cfg.json:
        cfg.json.write_text(json.dumps({"machine": machine(), "results": results, "errors": errors}, indent=2,
                                       default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
