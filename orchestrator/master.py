"""Fixed-step Gauss-Seidel master over FMI 2.0 co-simulation FMUs, and :func:`run_ssp`.

Order and timing
----------------
The components are stepped in the SSD's element order, which for
``ssp/SystemStructure.ssd`` is the loop order plant, estimator, controller.
Before each ``doStep`` a component's inputs are set from the *latest* outputs
of the components they are connected to.  Over the step [t_k, t_k+1]:

1. the plant integrates with beta_k, nu_k held (the controller's outputs at t_k);
2. the estimator predicts with beta_k and updates with the measurement
   y(t_k+1) the plant has just produced;
3. the controller computes beta_k+1 = sat(K x_hat_k+1) and nu_k+1 from u(t_k+1).

So the only sample of delay in the loop is the zero-order hold on beta (and nu)
over the next step, the same as in :func:`auv_cosim.closed_loop.iterate_reference`,
which the co-simulation equals to rounding.  A Jacobi master (every FMU stepped
with the previous step's outputs, as ``fmpy.ssp.simulate_ssp`` and libcosim's
fixed-step algorithm do) adds one step of delay per component on the loop.

After ``exitInitializationMode`` all outputs are read and the connected inputs
are set before the first step, so the first step sees the initial beta = 0 and
the trim nu, not zeros.  Time is counted in integer steps, t_k = k h.

Parameters are applied in this order, later ones winning: the FMU's start
values; the SSD's ParameterBindings (the default scenario) or, with
``scenario``, that scenario's SSV instead; ``start_values``.
"""

from __future__ import annotations

import difflib
import math
import operator
import ctypes
import os
import sys
import tempfile
import time
from ctypes import byref
from dataclasses import dataclass

from auv_cosim.signals import PLANT_SIGNALS, SIGNAL_NAMES

from .errors import CollisionError, DivergenceError, UserError
from .recording import CsvRecorder, MemoryRecorder
from .ssp_files import FMI_TYPE_OF, Parameter, find_scenario, open_ssp, read_ssd, reported_as, scenarios_in

#: Where each recorded column comes from: ``column -> (component, FMU variable)``.  The one place of this map.
SIGNAL_SOURCES = {
    **{name: ("plant", name) for name in PLANT_SIGNALS},
    "altitude_error": ("plant", "altitude_error"),
    "beta": ("controller", "beta"),
    "nu": ("controller", "nu"),
    "solve_time": ("controller", "solve_time"),
    "nmpc_fallbacks": ("controller", "nmpc_fallbacks"),
    **{name: ("estimator", name) for name in ("w_hat", "q_hat", "theta_hat", "k_hat", "x_f_hat", "f_hat")},
}
assert set(SIGNAL_SOURCES) == set(SIGNAL_NAMES)
#: Recorded columns an FMU may lack (a controller that is no NMPC, e.g. a third party's): recorded as 0 then.
OPTIONAL_SIGNALS = frozenset({"solve_time", "nmpc_fallbacks"})
#: CSV columns: time, then :data:`auv_cosim.closed_loop.SIGNALS` in order.
COLUMNS = ("time",) + SIGNAL_NAMES

DEFAULT_STOP_TIME = 100.0  #: s, when neither the caller nor the SSD's DefaultExperiment gives one
DEFAULT_STEP_SIZE = 0.05  #: s, when neither the caller nor the SSD's FixedStepAlgorithm annotation gives one
PROGRESS_DELAY_S = 2.0  #: the progress bar appears only on runs still going after this long
_ALTITUDE_COLUMN = COLUMNS.index("altitude")


@dataclass(frozen=True)
class RunSettings:
    stop_time: float  #: s
    step_size: float  #: communication step h, s
    output_interval: float  #: s, a whole number of steps
    n_steps: int
    record_every: int  #: steps between recorded rows


class RunResult(dict):
    """``{"time": array, column: array, ...}`` plus what the run was: scenario, settings, file, wall time."""

    scenario: str | None = None
    settings: RunSettings | None = None
    output_file: str | None = None
    wall_time_s: float = 0.0
    parameters: dict | None = None  #: {component: {name: value}} as applied (overrides only)
    summary = None  #: :class:`orchestrator.recording.RunSummary` of the recorded rows
    #: co-simulation: {"stepper": "c" or "python", "fmi2SetReal"/"fmi2DoStep"/"fmi2GetReal": wall time (s) inside
    #: those calls over the stepping loop (measured by the C step when :meth:`FmuSystem.run` is traced, as the
    #: benchmarks do; else 0.0: the clock reads were a sixth of a step over native FMUs)}
    fmi_time_s: dict | None = None
    #: one-line warnings about the run's parameters (also issued as :class:`orchestrator.errors.ParameterWarning`)
    warnings: list = []
    #: s: reading the SSP, loading and initialising the FMUs (or building the components), before the first step
    load_time_s: float = 0.0
    #: s: the stepping loop with its recording, from the first step to the last row written
    step_time_s: float = 0.0
    description: str | None = None  #: the scenario's caption (its SSV's description), when it has one
    beta_max: float | None = None  #: rad, the controller's wing-angle limit in this run, when it has one
    #: :class:`orchestrator.pacing.PacingReport` of a ``real_time`` run (None: not paced)
    pacing = None

    def to_pandas(self):
        """The recorded rows as a ``pandas.DataFrame``: index ``time`` (s), one column per signal of
        :data:`auv_cosim.signals.SIGNALS` in SI units (``attrs["units"]`` names them).

        Raises ``ValueError`` for a run that kept no rows (``keep_results=False``).
        """
        import pandas as pd

        from auv_cosim.signals import SIGNALS

        if "time" not in self:
            raise ValueError("this run kept no rows (keep_results=False): its results are in its output file")
        frame = pd.DataFrame({name: self[name] for name in SIGNAL_NAMES},
                             index=pd.Index(self["time"], name="time"))
        frame.attrs["units"] = {"time": "s", **{name: unit for name, unit, _d in SIGNALS}}
        frame.attrs["scenario"] = self.scenario
        return frame

    def plot(self, path: str | None = None):
        """The run's eight charts (:func:`orchestrator.plotting.run_figure`) as a matplotlib ``Figure``,
        titled with the scenario's caption; a notebook cell ending with it shows it.  With ``path`` (.png,
        .pdf, .svg) also written there."""
        from .plotting import plot_run, run_figure

        name = self.scenario or "default"
        title = f"{name}: {self.description}" if self.description else name
        if path is not None:
            plot_run(self, path, _wrapped(title), beta_max=self.beta_max)
        return run_figure(self, _wrapped(title), beta_max=self.beta_max)

    def metrics(self) -> dict:
        """The run's metrics (:func:`auv_cosim.metrics.run_metrics`: max and RMS altitude error,
        convergence time, beta statistics, ...)."""
        from auv_cosim.metrics import run_metrics

        return dict(run_metrics(self))


def _wrapped(title: str) -> str:
    import textwrap

    return textwrap.fill(title, 120)


#: Most communication steps a run may have: at 30 us a step (the co-simulation) about 8 hours.  Beyond it
#: a stop time or a step is a typo (1e308 s, 5e-324 s), and step counts stay exact integers in the C step.
MAX_STEPS = 10**9

#: The FMI 2.0 Integer range (fmi2Integer is a 32-bit int): a wider value would be cut by the FMU's setter.
INTEGER_MIN, INTEGER_MAX = -(2**31), 2**31 - 1


def _whole_steps(duration: float, step: float, what: str, step_what: str) -> int:
    ratio = duration / step  # inf when it overflows (1e308 / 0.05, 100 / 5e-324)
    if not math.isfinite(ratio) or ratio > MAX_STEPS + 0.5:
        raise UserError(f"{what} {duration:g} s in steps of {step:g} s ({step_what}) is {ratio:.3g} steps; "
                        f"at most {MAX_STEPS:,} communication steps are allowed")
    n = int(round(ratio))
    if n < 1 or abs(n * step - duration) > 1e-9 * max(1.0, duration):
        raise UserError(f"{what} {duration:g} s is not a whole number of communication steps of {step:g} s")
    return n


def check_timing(stop_time: float, step_size: float, output_interval: float | None = None,
                 labels=("stop time", "step size", "output interval")) -> RunSettings:
    """Stop time, communication step and output interval (s) checked as every run checks them.

    ``labels`` name the three values in messages (with the option or file they came from).  Raises
    :class:`UserError` for a value that is not a finite number > 0, a step longer than the stop time,
    a stop time or interval that is not a whole number of steps or more than :data:`MAX_STEPS` steps,
    an interval longer than the stop time.
    """
    stop_label, step_label, interval_label = labels
    for name, value in ((stop_label, stop_time), (step_label, step_size)):
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0.0):
            raise UserError(f"{name} {value!r} must be a finite number > 0 s")
    if step_size > stop_time:
        raise UserError(f"{step_label} {step_size:g} s is longer than the {stop_label} {stop_time:g} s")
    n = _whole_steps(stop_time, step_size, stop_label, step_label)
    output_interval = step_size if output_interval is None else output_interval
    if not (isinstance(output_interval, (int, float)) and math.isfinite(output_interval) and output_interval > 0.0):
        raise UserError(f"{interval_label} {output_interval!r} must be a finite number > 0 s")
    if output_interval > stop_time:
        raise UserError(f"{interval_label} {output_interval:g} s is longer than the {stop_label} {stop_time:g} s")
    every = _whole_steps(output_interval, step_size, interval_label, step_label)
    return RunSettings(float(stop_time), float(step_size), float(output_interval), n, every)


def run_settings(system, stop_time=None, step_size=None, output_interval=None) -> RunSettings:
    """Stop time, step and output interval (defaults from the SSD, then 100 s / 0.05 s), checked.

    A value the SSD gives is taken as it is (``stopTime="0"`` is refused, not replaced by the default) and
    a message about it names the SSD's attribute.
    """
    stop_label, step_label = "stop time", "step size"
    if stop_time is None:
        if system.stop_time is not None:
            stop_time, stop_label = system.stop_time, f"stop time (DefaultExperiment stopTime of {system.path})"
        else:
            stop_time = DEFAULT_STOP_TIME
    if step_size is None:
        if system.step_size is not None:
            step_size = system.step_size
            step_label = f"step size (FixedStepAlgorithm baseStepSize of {system.path})"
        else:
            step_size = DEFAULT_STEP_SIZE
    return check_timing(stop_time, step_size, output_interval, (stop_label, step_label, "output interval"))


# ---------------------------------------------------------------------------- parameters

def parameter_list(system, scenarios: dict, scenario: str | None, start_values) -> tuple[str | None, list]:
    """The parameters to apply, in order (later ones win), and the scenario's name.

    ``start_values`` is a mapping or a sequence of ``(name, value)`` pairs with
    names ``<component>.<parameter>``, or a bare ``<parameter>`` (``u0``,
    ``R_c``), which :func:`typed_values` applies to every component that has it.
    """
    if scenario is None:
        name, params = system.default_set_name, list(system.bindings)
    else:
        if scenario not in scenarios:
            known = ", ".join(sorted(scenarios)) or "none"
            raise UserError(f"unknown scenario {scenario!r}; known scenarios: {known}")
        name, params = scenario, list(scenarios[scenario].parameters)
    pairs = start_values.items() if hasattr(start_values, "items") else (start_values or ())
    # a number stays a number (convert() takes it as is): a sweep gives every parameter of every run,
    # about 200, and their repr and parsing back were a good part of a native run's time
    params += [Parameter(str(n), None, v if _text_or_number(v) else repr(v), "--start-values") for n, v in pairs]
    components = [c.name for c in system.components]
    for p in params:
        component, dot, rest = p.name.partition(".")
        if not dot and p.origin == "--start-values" and p.name:
            continue  # a bare name: every component that has it (typed_values)
        if not dot or component not in components or not rest:
            raise UserError(f"{p.origin}: parameter {p.name!r} is not <component>.<parameter> with component "
                            f"one of {', '.join(components)}, nor a bare <parameter> (every component that has it)")
    return name, params


def _text_or_number(value) -> bool:
    return isinstance(value, str) or (isinstance(value, (int, float)) and not isinstance(value, bool))


def expand_bare_names(params: list, types: dict) -> list:
    """``params`` with each bare ``<parameter>`` replaced by ``<component>.<parameter>`` of every component of
    ``types`` (``{component: {name: FMI type}}``) that has it, in the components' order, where it stood.

    So ``u0`` sets the plant's initial speed and the estimator's and controller's design speed at once: one
    operating speed.  A bare name no component has is a :class:`UserError` naming the closest ones.
    """
    out = []
    for p in params:
        if "." in p.name:
            out.append(p)
            continue
        owners = [component for component, known in types.items() if p.name in known]
        if not owners:
            every = sorted({name for known in types.values() for name in known})
            close = difflib.get_close_matches(p.name, every, n=3)
            hint = f"; did you mean {', '.join(close)}?" if close else ""
            raise UserError(f"{p.origin}: no component has a parameter {p.name!r}{hint}")
        out += [Parameter(f"{component}.{p.name}", p.type, p.value, p.origin) for component in owners]
    return out


#: Where each component's ``u0`` acts: the plant's is its initial surge speed, the estimator's and the
#: controller's the design (and the speed loop's set point) speed.
SPEED_PARAMETER = "u0"


def speed_disagreement(values: dict, defaults: dict) -> str | None:
    """One line saying that the components' ``u0`` differ, or None when they agree (or only one has it).

    Parameters
    ----------
    values : dict
        ``{component: {name: value}}`` as applied (overrides of the defaults).
    defaults : dict
        ``{component: u0 (m/s)}`` of the components that have a ``u0``, when not set.
    """
    speeds = {component: values.get(component, {}).get(SPEED_PARAMETER, default)
              for component, default in defaults.items()}
    if len(speeds) < 2 or len({float(v) for v in speeds.values()}) == 1:
        return None
    listed = ", ".join(f"{component}.u0 = {float(v):g} m/s" for component, v in speeds.items())
    goal = ("the speed loop holds controller.u0; " if "controller" in speeds else "")
    return (f"{listed} disagree: {goal}plant.u0 is only the initial speed; set u0 (every component) "
            "to change the operating speed")


def convert(text, fmi_type: str, label: str):
    """A parameter's text (or number) converted to its FMI type, or a :class:`UserError` naming it."""
    try:
        if fmi_type == "Real":
            value = float(text)
            if not math.isfinite(value):
                raise ValueError
            return value
        if fmi_type in ("Integer", "Enumeration"):
            value = float(text)
            if value != int(value):
                raise ValueError
            value = int(text) if isinstance(text, str) and text.strip().lstrip("+-").isdigit() else int(value)
            if not INTEGER_MIN <= value <= INTEGER_MAX:
                raise UserError(f"{label}={text!r} is outside the FMI Integer range "
                                f"[{INTEGER_MIN}, {INTEGER_MAX}]")
            return value
        if fmi_type == "Boolean":
            low = str(text).strip().lower()
            if low not in ("true", "false", "1", "0"):
                raise ValueError
            return low in ("true", "1")
        return str(text)
    except (TypeError, ValueError, OverflowError):
        kind = {"Real": "a finite number", "Integer": "an integer", "Enumeration": "an integer",
                "Boolean": "true or false"}.get(fmi_type, fmi_type)
        raise UserError(f"{label}={text!r} is not {kind}") from None


def typed_values(params: list, types: dict) -> dict:
    """``{component: {name: value}}`` from the parameter list; ``types`` is ``{component: {name: FMI type}}``.

    Bare names are expanded first (:func:`expand_bare_names`).
    """
    out = {component: {} for component in types}
    for p in expand_bare_names(params, types):
        component, _, name = p.name.partition(".")
        known = types[component]
        if name not in known:
            close = difflib.get_close_matches(name, known, n=3)
            hint = f"; did you mean {', '.join(component + '.' + c for c in close)}?" if close else ""
            raise UserError(f"{p.origin}: {component} has no parameter {name!r}{hint}")
        out[component][name] = convert(p.value, known[name], f"{p.origin}: {p.name}")
    return out


# ---------------------------------------------------------------------------- FMUs

#: instance name -> FmuLog of the FMUs instantiated last under that name (the master names instances after
#: their components).  fmpy's addLoggerProxy keeps ONE Python logger for the whole process (a static in its
#: native proxy, which formats the printf arguments ctypes cannot pass): every FMU's messages reach the logger
#: registered last.  So every FMU gets the same logger, which routes a message by its instance name.
_LOGS: dict = {}
_ROUTER = []


def _route_log(_env, instance, status, category, message):
    name = instance.decode("utf-8", "replace") if isinstance(instance, bytes) else str(instance)
    log = _LOGS.get(name)
    if log is not None:
        log(_env, instance, status, category, message)


def _routing_logger(callback_type):
    """The one ctypes logger callback of the process (kept alive here), routing by instance name."""
    if not _ROUTER:
        _ROUTER.append(callback_type(_route_log))
    return _ROUTER[0]


class FmuLog:
    """Collects an FMU's log messages so a failure can be reported in one line."""

    def __init__(self):
        self.messages: list[str] = []

    def __call__(self, _env, _instance, status, _category, message):
        if status >= 3:  # error, fatal
            self.messages.append(message.decode("utf-8", "replace").strip())

    def last(self) -> str:
        if not self.messages:
            return ""
        lines = [line.strip() for line in self.messages[-1].splitlines() if line.strip()]
        return lines[-1] if lines else ""


@dataclass
class _Slave:
    name: str
    fmu: object
    log: FmuLog
    callbacks: object
    in_vrs: list
    in_src: list  #: buffer index of each input's source
    out_vrs: list
    out_lo: int  #: this slave's outputs occupy buffer[out_lo:out_hi]
    out_hi: int
    # ctypes arrays built once for the per-step fmi2SetReal/fmi2GetReal (fmpy's setReal/getReal build new
    # ones on every call: 14.9 vs 9.6 us for the plant's 14 outputs)
    in_vr_array: object = None
    in_values: object = None
    out_vr_array: object = None
    out_values: object = None
    python_fmu: bool = False  #: generated by PythonFMU: its FMI calls run Python code (see _gil_keeping)
    resettable: bool = False  #: reset and reused after a clean run (:func:`_resettable`)

    def prepare_real_arrays(self) -> None:
        from fmpy.fmi2 import fmi2Real, fmi2ValueReference

        self.in_vr_array = (fmi2ValueReference * len(self.in_vrs))(*self.in_vrs)
        self.in_values = (fmi2Real * len(self.in_vrs))()
        self.out_vr_array = (fmi2ValueReference * len(self.out_vrs))(*self.out_vrs)
        self.out_values = (fmi2Real * len(self.out_vrs))()


#: Environment variable choosing the master's step: "c" (default when orchestrator._stepper is built) or
#: "python" (the same loop in Python, on fmpy's ctypes functions).
STEPPER_VARIABLE = "AUV_COSIM_STEPPER"

#: The FMI functions of one slave's macro step, in the order called (and of the C step's failure codes).
STEP_FUNCTIONS = ("fmi2SetReal", "fmi2DoStep", "fmi2GetReal")


def _c_stepper():
    """The C step module (orchestrator/_stepper.c), or None when not built or turned off."""
    if os.environ.get(STEPPER_VARIABLE, "c").strip().lower() == "python":
        return None
    try:
        from orchestrator import _stepper
    except ImportError:  # installed without a C compiler (setup.py: optional extension)
        return None
    return _stepper


class _StepperSlave(ctypes.Structure):
    """One slave of the C step's plan; the layout of ``slave_t`` in orchestrator/_stepper.c."""

    _fields_ = [("component", ctypes.c_void_p), ("set_real", ctypes.c_void_p), ("do_step", ctypes.c_void_p),
                ("get_real", ctypes.c_void_p), ("in_vrs", ctypes.c_void_p), ("n_in", ctypes.c_size_t),
                ("in_values", ctypes.c_void_p), ("in_src", ctypes.c_void_p), ("out_vrs", ctypes.c_void_p),
                ("n_out", ctypes.c_size_t), ("out_lo", ctypes.c_long)]


class _StepperRun(ctypes.Structure):
    """What the C run records and checks after each step; the layout of ``run_t`` in orchestrator/_stepper.c."""

    _fields_ = [("plan", ctypes.c_void_p), ("n_slaves", ctypes.c_long), ("buffer", ctypes.c_void_p),
                ("n_buffer", ctypes.c_long), ("seconds", ctypes.c_void_p), ("record_slots", ctypes.c_void_p),
                ("n_record", ctypes.c_long), ("altitude_slot", ctypes.c_long), ("u_slot", ctypes.c_long)]


def _gil_keeping(dll, functions: list) -> list:
    """The same FMI functions of ``dll`` called without releasing the GIL (``ctypes.PyDLL``).

    fmpy loads an FMU with ``ctypes.CDLL``, which releases the GIL around each
    call; a pythonfmu FMU takes it straight back to run its Python slave.
    Keeping it saves that hand-over, 1-1.5 us of the 3-5 us an FMI call costs
    (docs/benchmarks.md).  Only for pythonfmu FMUs: a native FMU would hold the
    GIL through its whole doStep.  ``PyDLL`` of the same path is the same
    loaded library (dlopen counts references), with the argtypes fmpy set.
    """
    library = ctypes.PyDLL(dll._name)
    kept = []
    for function in functions:
        same = getattr(library, function.__name__)
        same.argtypes, same.restype = function.argtypes, function.restype
        kept.append(same)
    return kept


def is_python_fmu(model_description) -> bool:
    """True for an FMU generated by PythonFMU: its FMI calls run Python code in this interpreter."""
    return (model_description.generationTool or "").startswith("PythonFMU")


def _resettable(model_description) -> bool:
    """True for this project's native FMUs (:data:`orchestrator.native_build.GENERATION_TOOL`), whose
    fmi2Reset tests show to give the runs of a fresh instance (``tests/test_run_cache.py``): only their
    instances are reset and reused between runs.  Any other FMU is freed and instantiated again, so a
    foreign FMU whose fmi2Reset leaves something behind cannot change a sweep's results."""
    from .native_build import GENERATION_TOOL

    return (model_description.generationTool or "") == GENERATION_TOOL


def _variables(model_description) -> dict:
    """``{name: ScalarVariable}`` of a model description, built once per description object (the extracted
    FMUs keep theirs across runs, and a run asks a few dozen times; :data:`_VARIABLES_KEPT` kept)."""
    key = id(model_description)
    cached = _VARIABLES.get(key)
    if cached is None or cached[0] is not model_description or cached[1] is not model_description.modelVariables:
        cached = (model_description, model_description.modelVariables,
                  {v.name: v for v in model_description.modelVariables})
        _VARIABLES[key] = cached
        while len(_VARIABLES) > _VARIABLES_KEPT:
            del _VARIABLES[next(iter(_VARIABLES))]
    return cached[2]


#: model descriptions whose variable tables :func:`_variables` keeps (oldest out); the entry holds the
#: description, so an id is never reused while its entry lives
_VARIABLES_KEPT = 64
_VARIABLES: dict = {}


def check_connections(system, model_descriptions: dict) -> None:
    """Every connection joins a Real output to a Real input that exist in the FMUs."""
    for c in system.connections:
        for element, connector, causality in ((c.start_element, c.start_connector, "output"),
                                              (c.end_element, c.end_connector, "input")):
            source = system.component(element).source
            variable = _variables(model_descriptions[element]).get(connector)
            if variable is None:
                raise UserError(f"{system.path}: connection {c}: {source} has no variable {connector!r}")
            if variable.causality != causality:
                raise UserError(f"{system.path}: connection {c}: {source} variable {connector!r} is an "
                                f"{variable.causality}, expected an {causality}")
            if variable.type != "Real":
                raise UserError(f"{system.path}: connection {c}: {source} variable {connector!r} is "
                                f"{variable.type}; only Real signals are supported")


def replace_components(system, replacements) -> None:
    """Point components of ``system`` at other FMUs: ``replacements`` maps component name -> FMU path.

    The replacement must be an FMI 2.0 co-simulation FMU with the variables
    the system uses under the same names; :class:`FmuSystem` checks the
    connections and recorded outputs, :func:`check_replacement` the units.
    Raises :class:`UserError` for an unknown component or a missing file.
    """
    from .ssp_files import Component

    for name, path in dict(replacements or {}).items():
        known = [c.name for c in system.components]
        if name not in known:
            raise UserError(f"--replace {name}={path}: no component {name!r} in {system.path} "
                            f"(components: {', '.join(known)})")
        if not os.path.isfile(path):
            raise UserError(f"--replace {name}={path}: no such FMU file")
        index = known.index(name)
        old = system.components[index]
        system.components[index] = Component(old.name, os.path.abspath(path), old.connectors)
        system.replaced[name] = old.source


def check_replacement(system, component: str, original, replacement) -> None:
    """The replacement FMU has every variable of ``original`` that the system uses, with the same type and unit.

    Used: connection ends and the master's recorded outputs.  One
    :class:`UserError` listing every missing variable and every mismatch.
    """
    used = {c.start_connector for c in system.connections if c.start_element == component}
    used |= {c.end_connector for c in system.connections if c.end_element == component}
    used |= {variable for column, (comp, variable) in SIGNAL_SOURCES.items()
             if comp == component and column not in OPTIONAL_SIGNALS}
    old, new = _variables(original), _variables(replacement)
    missing = sorted(name for name in used if name in old and name not in new)
    different = []
    for name in sorted(used & set(old) & set(new)):
        a, b = old[name], new[name]
        if (a.type, a.causality) != (b.type, b.causality):
            different.append(f"{name} is a {b.type} {b.causality}, expected a {a.type} {a.causality}")
        elif (a.unit or "") != (b.unit or ""):
            different.append(f"{name} has unit {b.unit or 'none'!s}, expected {a.unit or 'none'}")
    if missing or different:
        problems = ([f"missing {', '.join(missing)}"] if missing else []) + different
        raise UserError(f"--replace {component}={system.component(component).source}: does not fit the system: "
                        + "; ".join(problems))


def _parameter_types(model_description) -> dict:
    return {v.name: v.type for v in model_description.modelVariables
            if v.causality in ("parameter", "input") and v.variability != "constant"}


def _set_values(fmu, variables: dict, values: dict) -> None:
    groups = {"Real": ([], []), "Integer": ([], []), "Enumeration": ([], []), "Boolean": ([], []), "String": ([], [])}
    for name, value in values.items():
        v = variables[name]
        groups[v.type][0].append(v.valueReference)
        groups[v.type][1].append(value)
    setters = {"Real": fmu.setReal, "Integer": fmu.setInteger, "Enumeration": fmu.setInteger,
               "Boolean": fmu.setBoolean, "String": fmu.setString}
    for kind, (vrs, vals) in groups.items():
        if vrs:
            setters[kind](vrs, vals)


#: Environment variable naming a directory under which :func:`temporary_root` makes its directories; a sweep
#: sets it for its workers and removes the whole directory at its end (Dask's worker processes leave through
#: ``os._exit`` and never run ``atexit``).
TEMPORARY_ROOT_VARIABLE = "AUV_COSIM_TMP_ROOT"
_TEMPORARY_ROOTS: list = []


def temporary_root(prefix: str) -> str:
    """A new temporary directory of this process, removed by :func:`remove_temporary_roots` (and at exit).

    Under ``$AUV_COSIM_TMP_ROOT`` when it names a directory, else in the system's temporary directory.
    """
    base = os.environ.get(TEMPORARY_ROOT_VARIABLE)
    root = tempfile.mkdtemp(prefix=prefix, dir=base if base and os.path.isdir(base) else None)
    if not _TEMPORARY_ROOTS:
        import atexit

        atexit.register(remove_temporary_roots)
    _TEMPORARY_ROOTS.append(root)
    return root


def remove_temporary_roots() -> None:
    """Remove every directory made by :func:`temporary_root` (the CLI calls it before ``os._exit``)."""
    import shutil

    while _TEMPORARY_ROOTS:
        shutil.rmtree(_TEMPORARY_ROOTS.pop(), ignore_errors=True)


class ExtractedFmus:
    """FMUs (and SSPs) unzipped once and reused by later runs of this process (a sweep's runs on one worker).

    Keyed by the file's path, device, inode, size, modification and change
    times: a rebuilt FMU or SSP is unzipped again.  Unzipping the three FMUs
    was 0.13 s of a 0.5 s run; one directory per FMU also means one loaded
    copy of its shared library instead of one per run.  The directories live
    in one temporary directory removed at interpreter exit (and by the CLI
    before it leaves).  :func:`run_ssp` uses :func:`shared_extracted_fmus`
    unless given another one.
    """

    def __init__(self, root: str | None = None, keep_loaded: bool = False):
        #: folder of the unzipped FMUs: ``root`` (the caller removes it), else a temporary one made on first
        #: use and removed at interpreter exit
        self._root = root
        self._entries: dict = {}
        #: ``keep_loaded``: a run's freed FMU instances go back to :meth:`slave`'s pool, their shared
        #: library kept loaded, for the next run (see :meth:`slave`); a compiled FMU's instance is reset
        #: instead of freed and goes to :meth:`reset_instance`'s pool
        self.keep_loaded = keep_loaded
        self._loaded: dict = {}
        self._reset: dict = {}

    def get(self, path: str) -> tuple:
        """(model description, unzip directory) of the FMU at ``path``; :class:`UserError` for a broken FMU."""
        from .archives import read_fmu

        def unzip(path, directory):
            return read_fmu(path, directory), directory

        return self._extracted(path, "fmu", unzip, lambda entry: entry[1])

    def ssp(self, path: str) -> str:
        """The SSD's directory of the SSP at ``path``, unzipped once (``path`` itself if it is a directory).

        Checked as :func:`orchestrator.ssp_files.open_ssp` checks it: a missing file or a directory without
        an SSD gets its message; the archive's members are checked when it is unzipped.
        """
        if os.path.isdir(path) or not os.path.lexists(path):
            return open_ssp(path, "")  # a directory as it is, or open_ssp's message for a missing file
        return self._extracted(path, "ssp", open_ssp, lambda directory: directory)

    def _extracted(self, path: str, kind: str, unzip, directory_of):
        """``unzip(path, directory)``'s result for the file at ``path``, made once per (path, mtime, size)."""
        from .archives import regular_file

        stat = os.stat(regular_file(path, kind.upper()))
        key = (kind, os.path.abspath(path), stat.st_dev, stat.st_ino, stat.st_size, stat.st_mtime_ns,
               stat.st_ctime_ns)
        entry = self._entries.get(key)
        if entry is None or not os.path.isdir(directory_of(entry)):
            if self._root is None or not os.path.isdir(self._root):
                self._root = temporary_root("auv_cosim_fmus_")
            directory = tempfile.mkdtemp(prefix=f"{kind}_", dir=self._root)
            try:
                entry = unzip(path, directory)
            except BaseException:
                import shutil

                shutil.rmtree(directory, ignore_errors=True)
                raise
            self._entries[key] = entry
        return entry

    def slave(self, description, unzipdir: str, instance_name: str):
        """An fmpy ``FMU2Slave`` of an unzipped FMU, not instantiated: a pooled one, else a new one.

        fmpy's ``FMU2Slave`` loads the shared library and builds the ctypes
        prototype of each FMI function from its signature (13 ms for the three
        FMUs, a tenth of a 100 s sweep run); FMI lets one loaded library
        instantiate again after ``fmi2FreeInstance``, so with ``keep_loaded``
        the runs of a process share them (:meth:`release`).
        """
        from fmpy.fmi2 import FMU2Slave

        pooled = self._loaded.get((unzipdir, instance_name))
        if pooled:
            return pooled.pop()
        return FMU2Slave(guid=description.guid, unzipDirectory=unzipdir,
                         modelIdentifier=description.coSimulation.modelIdentifier, instanceName=instance_name)

    def reset_instance(self, unzipdir: str, instance_name: str):
        """``(fmu, callbacks)``: an instance a finished run reset (:meth:`release`), in the state
        fmi2Instantiate leaves (FMI 2.0, fmi2Reset), with the callbacks it was instantiated with; or None.

        The native plant's instance holds its CSV floor's table (about 5 MB): instantiated anew for
        every run it was 0.8 ms of a sweep's 9 ms run on the native FMUs, mostly the zeroing of that
        memory, where fmi2Reset sets the start values again and leaves the table's memory as it is.
        """
        pooled = self._reset.get((unzipdir, instance_name))
        return pooled.pop() if pooled else None

    def release(self, fmu, reusable: bool, callbacks=None, resettable: bool = False) -> None:
        """Free ``fmu``'s instance; keep its library loaded for :meth:`slave` when pooling and ``reusable``.

        With ``resettable`` (one of this project's native FMUs, :func:`_resettable`, whose run ended
        without an error) and pooling, the instance is reset instead, kept with its ``callbacks`` for
        :meth:`reset_instance`; an FMU whose fmi2Reset fails is freed.  pythonfmu FMUs are always freed
        (fmi2Reset gives them their Python object's own reset, not a new instance), and so are foreign ones.
        Not reusable: after fmi2Fatal (FMI: the FMU may no longer be used) nothing more is called; a
        fresh :meth:`slave` reloads the library.
        """
        if not reusable:
            return
        if self.keep_loaded:
            key = (fmu.unzipDirectory, fmu.instanceName)
            if resettable and callbacks is not None:
                from fmpy.fmi2 import fmi2OK

                if fmu.fmi2Reset(fmu.component) == fmi2OK:
                    self._reset.setdefault(key, []).append((fmu, callbacks))
                    return
            fmu.fmi2FreeInstance(fmu.component)
            self._loaded.setdefault(key, []).append(fmu)
        else:
            fmu.freeInstance()  # and the library


_SHARED_EXTRACTED: list = []


def shared_extracted_fmus() -> ExtractedFmus:
    """The process's default :class:`ExtractedFmus`, libraries kept loaded (``keep_loaded``).

    A repeated :func:`run_ssp` of the same SSP neither unzips nor reads a model
    description nor loads a shared library again: a run of the native system
    costs its stepping and the FMUs' initialisation (docs/benchmarks.md, part
    ``cli``).  Pass ``extracted=ExtractedFmus()`` to :func:`run_ssp` for a run
    that shares nothing.
    """
    if not _SHARED_EXTRACTED:
        _SHARED_EXTRACTED.append(ExtractedFmus(keep_loaded=True))
    return _SHARED_EXTRACTED[0]


class FmuSystem:
    """The FMUs of an SSD, instantiated, parametrised and initialised, ready to be stepped."""

    def __init__(self, system, workdir: str, extracted: "ExtractedFmus | None" = None):
        """``extracted``: FMUs unzipped by earlier runs; without it they are unzipped into ``workdir``."""
        if extracted is None:
            extracted = ExtractedFmus(workdir)
        self.extracted = extracted
        self.system = system
        self.model_descriptions = {}
        self.unzipdirs = {}
        replaced = system.replaced
        for c in system.components:
            path = system.fmu_path(c)
            if not os.path.isfile(path):
                raise UserError(f"{system.path}: component {c.name!r}: FMU {c.source} does not exist in the SSP")
            try:
                self.model_descriptions[c.name], self.unzipdirs[c.name] = extracted.get(path)
            except UserError as exc:
                raise UserError(f"{system.path}: component {c.name!r}: {exc}") from None
            md = self.model_descriptions[c.name]
            if md.fmiVersion != "2.0" or md.coSimulation is None:
                raise UserError(f"{c.source}: not an FMI 2.0 co-simulation FMU (FMI {md.fmiVersion}); the master "
                                "runs FMI 2.0 co-simulation FMUs")
            if c.name in replaced:
                original = os.path.normpath(os.path.join(system.directory, replaced[c.name]))
                if os.path.isfile(original):
                    check_replacement(system, c.name, extracted.get(original)[0], md)
        check_connections(system, self.model_descriptions)
        self.slaves: list[_Slave] = []

    def parameter_types(self) -> dict:
        return {name: _parameter_types(md) for name, md in self.model_descriptions.items()}

    def speed_defaults(self) -> dict:
        """``{component: start value of its u0}`` of the FMUs that have a Real parameter ``u0``."""
        out = {}
        for name, md in self.model_descriptions.items():
            v = _variables(md).get(SPEED_PARAMETER)
            if v is not None and v.type == "Real" and v.causality == "parameter" and v.start is not None:
                try:
                    out[name] = float(v.start)
                except (TypeError, ValueError):
                    continue
        return out

    def instantiate(self, values: dict, stop_time: float) -> None:
        """Instantiate every FMU, apply ``values`` ({component: {name: value}}) and initialise it."""
        from fmpy.fmi2 import (calloc, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                               fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, free)
        from fmpy.logging import addLoggerProxy

        system = self.system
        # Output slots: connection sources and recorded signals, each slave's contiguous.
        wanted = {c.name: [] for c in system.components}
        for c in system.connections:
            if c.start_connector not in wanted[c.start_element]:
                wanted[c.start_element].append(c.start_connector)
        absent = []  # optional columns whose FMU lacks the variable: a constant 0 slot after the outputs
        for column in SIGNAL_NAMES:
            component, variable = SIGNAL_SOURCES[column]
            if component not in wanted:
                raise UserError(f"{system.path}: no component {component!r} for the recorded column {column!r}")
            if column in OPTIONAL_SIGNALS and variable not in _variables(self.model_descriptions[component]):
                absent.append((component, variable))
            elif variable not in wanted[component]:
                wanted[component].append(variable)
        slot = {}
        lo = 0
        for c in system.components:
            for variable in wanted[c.name]:
                slot[(c.name, variable)] = len(slot)
        n_outputs = len(slot)
        for key in absent:
            slot[key] = len(slot)
        #: (component, variable) of each buffer slot
        self.slot_names = list(slot)
        for c in system.components:
            md = self.model_descriptions[c.name]
            variables = _variables(md)
            for variable in wanted[c.name]:
                v = variables.get(variable)
                if v is None or v.type != "Real" or v.causality != "output":
                    raise UserError(f"{c.source} has no Real output {variable!r} (recorded by the master)")
            log = _LOGS[c.name] = FmuLog()
            python_fmu = is_python_fmu(md)
            resettable = _resettable(md)
            reset = self.extracted.reset_instance(self.unzipdirs[c.name], c.name) if resettable else None
            if reset is not None:
                fmu, callbacks = reset
            else:
                callbacks = fmi2CallbackFunctions()
                callbacks.logger = _routing_logger(fmi2CallbackLoggerTYPE)
                callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
                callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
                addLoggerProxy(byref(callbacks))
                fmu = self.extracted.slave(md, self.unzipdirs[c.name], c.name)
            inputs = [k for k in system.connections if k.end_element == c.name]
            slave = _Slave(c.name, fmu, log, callbacks, resettable=resettable,
                           in_vrs=[variables[k.end_connector].valueReference for k in inputs],
                           in_src=[slot[(k.start_element, k.start_connector)] for k in inputs],
                           out_vrs=[variables[v].valueReference for v in wanted[c.name]],
                           out_lo=lo, out_hi=lo + len(wanted[c.name]),
                           python_fmu=python_fmu)
            lo = slave.out_hi
            if reset is None:
                # loggingOn: pythonfmu forwards the FMU's messages only then; kept for the error messages.
                self._call(slave, "instantiate", fmu.instantiate, callbacks=callbacks, loggingOn=True)
            self.slaves.append(slave)
            self._call(slave, "setupExperiment", fmu.setupExperiment, startTime=0.0, stopTime=stop_time)
            self._call(slave, "set parameters", _set_values, fmu, variables, values.get(c.name, {}))
            self._call(slave, "initialisation", fmu.enterInitializationMode)
            self._call(slave, "initialisation", fmu.exitInitializationMode)
        self.stepper = "c" if _c_stepper() is not None else "python"
        # The values of every output the master reads, each slave's contiguous: a list for the Python step,
        # a C array for the C step (which writes the slaves' outputs straight into it).
        self.buffer = (ctypes.c_double * len(slot))() if self.stepper == "c" else [0.0] * len(slot)
        assert lo == n_outputs
        for s in self.slaves:
            s.prepare_real_arrays()
            self.buffer[s.out_lo:s.out_hi] = s.fmu.getReal(s.out_vrs)
        #: wall time (s) inside fmi2SetReal, fmi2DoStep and fmi2GetReal, summed by the C step
        self.fmi_seconds = (ctypes.c_double * 3)()
        self.record_slots = [slot[SIGNAL_SOURCES[column]] for column in SIGNAL_NAMES]
        self._recorded = operator.itemgetter(*self.record_slots)  # one C call for the row's values
        self.altitude_slot = slot[SIGNAL_SOURCES["altitude"]]
        self.u_slot = slot[SIGNAL_SOURCES["u"]]
        if self.stepper == "c":
            self._prepare_c_step()

    @staticmethod
    def _call(slave, what, function, *args, **kwargs):
        logged = len(slave.log.messages)
        try:
            result = function(*args, **kwargs)
        except Exception as exc:
            detail = slave.log.last() or str(exc)
            raise UserError(f"{slave.name}: {what} failed: {detail}") from None
        if len(slave.log.messages) > logged:  # an FMU may report a bad parameter with an OK status
            raise UserError(f"{slave.name}: {what} failed: {slave.log.last()}")
        return result

    def step(self, t: float, h: float) -> bool:
        """One Gauss-Seidel step [t, t + h]: each slave's inputs from the latest outputs, step, read outputs.

        Returns False when a value in :attr:`buffer` is NaN or Inf.  Raises
        fmpy's ``FMICallException`` (with :attr:`failed` set) when a call
        returns a status above fmi2Warning.
        """
        if self.stepper == "c":
            return self._step_c(t, h)
        return self._step_python(t, h)

    def run(self, k_first: int, k_stop: int, h: float, n_steps: int, every: int, rows, trace=None) -> tuple:
        """Steps ``k_first``, ``k_first + 1``, ... at t = k h, recording rows into ``rows``; ``(code, k, n_rows)``.

        After each step k + 1 is healthy when every value is finite and the
        altitude and u are > 0; its row (t, then the recorded columns) goes to
        ``rows[n_rows]`` when k + 1 is a multiple of ``every``, the last step
        ``n_steps`` or unhealthy.  Stops after step ``k_stop - 1``, when
        ``rows`` (a C-contiguous float64 ``(max_rows, len(COLUMNS))`` array)
        is full (code 0), after an unhealthy step (code 1, its row last) or
        when an FMU refuses a call (code 2: ``k`` is that step, no row;
        :attr:`refusal` holds fmpy's ``FMICallException``, :attr:`failed` the
        slave).  ``k``: the next step to run.  ``trace``: optional float64
        ``(k_stop - k_first, 4)`` array receiving each step's start
        (``time.perf_counter``) and its seconds inside ``fmi2SetReal``,
        ``fmi2DoStep`` and ``fmi2GetReal`` (the benchmark's per-step figures;
        0 with the Python step, which does not time its calls).  The C step
        does all of it in one call; :meth:`_run_python` is the same in Python.
        """
        if self.stepper != "c":
            return self._run_python(k_first, k_stop, h, n_steps, every, rows, trace)
        code, k, n_rows = self._c_run(self._c_run_address, h, n_steps, every, k_first, k_stop, rows.ctypes.data,
                                      len(rows), None if trace is None else trace.ctypes.data)
        if code >= 16:
            self._refusal_of_code(code)
            code = 2
        return code, k, n_rows

    def _run_python(self, k_first, k_stop, h, n_steps, every, rows, trace) -> tuple:
        from fmpy.fmi1 import FMICallException

        buf, recorded, altitude_slot, u_slot = self.buffer, self._recorded, self.altitude_slot, self.u_slot
        clock, seconds = time.perf_counter, self.fmi_seconds
        n_rows, k = 0, k_first
        while k < k_stop:
            if trace is not None:
                started, before = clock(), seconds[:]
            try:
                finite = self._step_python(k * h, h)
            except FMICallException:  # raised with self.refusal and self.failed set (_refusal)
                return 2, k, n_rows
            if trace is not None:
                trace[k - k_first] = (started, *(after - was for after, was in zip(seconds[:], before)))
            k += 1
            healthy = finite and buf[altitude_slot] > 0.0 and buf[u_slot] > 0.0
            if k % every == 0 or k == n_steps or not healthy:
                rows[n_rows, 0] = k * h
                rows[n_rows, 1:] = recorded(buf)
                n_rows += 1
            if not healthy:
                return 1, k, n_rows
            if n_rows == len(rows):
                break
        return 0, k, n_rows

    refusal = None

    def _step_c(self, t: float, h: float) -> bool:
        code = self._c_step(self._c_plan_address, self._c_slaves, self._c_buffer_address, self._c_width,
                            t, h, self._c_seconds_address)
        if code < 16:
            return code == 0
        raise self._refusal_of_code(code)

    def _prepare_c_step(self) -> None:
        """The plan of orchestrator/_stepper.c: one _StepperSlave per slave, arrays kept alive here."""
        plan = (_StepperSlave * len(self.slaves))()
        self._c_keep = [plan]
        for entry, s in zip(plan, self.slaves):
            component = s.fmu.component
            entry.component = component.value if isinstance(component, ctypes.c_void_p) else component
            entry.set_real, entry.do_step, entry.get_real = (
                ctypes.cast(getattr(s.fmu.dll, name), ctypes.c_void_p).value for name in STEP_FUNCTIONS)
            in_src = (ctypes.c_long * len(s.in_src))(*s.in_src)
            self._c_keep += [s.in_vr_array, s.in_values, in_src, s.out_vr_array]
            entry.in_vrs, entry.n_in = ctypes.addressof(s.in_vr_array), len(s.in_vrs)
            entry.in_values, entry.in_src = ctypes.addressof(s.in_values), ctypes.addressof(in_src)
            entry.out_vrs, entry.n_out, entry.out_lo = ctypes.addressof(s.out_vr_array), len(s.out_vrs), s.out_lo
        self._c_step, self._c_run = _c_stepper().step, _c_stepper().run
        self._c_slaves, self._c_width = len(self.slaves), len(self.buffer)
        self._c_plan_address = ctypes.addressof(plan)
        self._c_buffer_address = ctypes.addressof(self.buffer)
        self._c_seconds_address = ctypes.addressof(self.fmi_seconds)
        record_slots = (ctypes.c_long * len(self.record_slots))(*self.record_slots)
        run = _StepperRun(self._c_plan_address, len(self.slaves), self._c_buffer_address, len(self.buffer),
                          self._c_seconds_address, ctypes.addressof(record_slots), len(self.record_slots),
                          self.altitude_slot, self.u_slot)
        self._c_keep += [record_slots, run]
        self._c_run_address = ctypes.addressof(run)

    def _step_python(self, t: float, h: float) -> bool:
        buf = self.buffer
        plan = self._plan
        if plan is None:
            plan = self._plan = [self._step_plan(s) for s in self.slaves]
        for k, (component, set_real, in_vrs, n_in, in_values, in_src, do_step, get_real, out_vrs, n_out,
                out_values, lo, hi) in enumerate(plan):
            # fmpy's ctypes functions for the instance, called directly on preallocated arrays: fmpy's
            # wrappers (setReal/getReal/doStep, each through FMU2Slave._call) cost 1-3 us per call more.
            if n_in:
                in_values[:] = [buf[i] for i in in_src]
                status = set_real(component, in_vrs, n_in, in_values)
                if status > 1:
                    raise self._refusal(k, "fmi2SetReal", status)
            status = do_step(component, t, h, 1)
            if status > 1:
                raise self._refusal(k, "fmi2DoStep", status)
            status = get_real(component, out_vrs, n_out, out_values)
            if status > 1:
                raise self._refusal(k, "fmi2GetReal", status)
            buf[lo:hi] = out_values[:]  # [:] is a list: 1.1 us vs 3.3 us iterating ctypes
        return math.isfinite(sum(buf))

    _plan = None

    @staticmethod
    def _step_plan(s) -> tuple:
        functions = [getattr(s.fmu.dll, name) for name in STEP_FUNCTIONS]
        if s.python_fmu:
            functions = _gil_keeping(s.fmu.dll, functions)
        set_real, do_step, get_real = functions
        return (s.fmu.component, set_real, s.in_vr_array, len(s.in_vrs), s.in_values, s.in_src,
                do_step, get_real, s.out_vr_array, len(s.out_vrs), s.out_values, s.out_lo, s.out_hi)

    def _refusal_of_code(self, code: int):
        """:meth:`_refusal` of a C step's failure code 16 + 8 (3 k + call) + status (orchestrator/_stepper.c)."""
        k, status = divmod(code - 16, 8)
        k, call = divmod(k, 3)
        return self._refusal(k, STEP_FUNCTIONS[call], status)

    def _refusal(self, k: int, function: str, status: int):
        """fmpy's exception for slave ``k``'s refused ``function``; :attr:`failed` names the slave for failure()."""
        from fmpy.fmi1 import FMICallException

        self.failed = self.slaves[k]
        self.refusal = FMICallException(function=function, status=status)
        return self.refusal

    failed = None

    def failure(self, exc: Exception, t: float) -> UserError:
        """One line for an exception of :meth:`step`: the FMU that failed and its last error message."""
        s = self.failed
        if s is not None:
            detail = s.log.last() or str(exc)
            return UserError(f"{s.name} ({self.system.component(s.name).source}): doStep at t={t:g} s failed: {detail}")
        return UserError(f"doStep at t={t:g} s failed: {exc}")

    def row(self, t: float) -> tuple:
        return (t,) + self._recorded(self.buffer)

    def non_finite_output(self):
        """``(component, variable, value)`` of the first NaN or Inf output the master holds, or None.

        The recorded columns are looked at first, in :data:`COLUMNS` order (the order the in-process
        run checks them in), then the outputs read only for connections.
        """
        buf = self.buffer
        values = buf[:]
        if math.isfinite(sum(values)):
            return None
        order = list(self.record_slots) + [i for i in range(len(values)) if i not in set(self.record_slots)]
        for i in order:
            if not math.isfinite(values[i]):
                component, variable = self.slot_names[i]
                return component, variable, values[i]
        return None

    def free(self) -> None:
        from fmpy.fmi2 import fmi2Fatal

        for s in self.slaves:
            fatal = self.failed is s and getattr(self.refusal, "status", None) == fmi2Fatal
            try:
                if not fatal:
                    s.fmu.terminate()
            except Exception:
                pass
            try:
                self.extracted.release(s.fmu, reusable=not fatal, callbacks=s.callbacks,
                                       resettable=self.failed is None and s.resettable)
            except Exception:
                pass
        self.slaves = []


# ---------------------------------------------------------------------------- runs

class InterruptFlag:
    """Ctrl-C and SIGTERM as a flag the master polls between steps, so they never land inside an FMU's code.

    pythonfmu FMUs run Python in this interpreter: a KeyboardInterrupt raised
    there would be turned into an FMI error status.  The first SIGINT or
    SIGTERM only sets :attr:`raised`; a second one interrupts at once.  SIGTERM
    is taken over when it would kill the process (its default) or raise
    :class:`~orchestrator.errors.Terminated` (the CLI's handler), so a
    terminated run unwinds like an interrupted one: its rows kept, its
    temporary files removed.  Installed only in the main thread (elsewhere
    Python has no signal handlers).
    """

    def __init__(self):
        self.raised = False
        self.signal_number = None
        self._previous = {}

    def _handler(self, signum, _frame):
        if self.raised:
            raise self._exception()
        self.raised = True
        self.signal_number = signum

    def _exception(self) -> KeyboardInterrupt:
        import signal

        from .errors import Terminated

        return Terminated("SIGTERM") if self.signal_number == signal.SIGTERM else KeyboardInterrupt()

    def __enter__(self):
        import signal
        import threading

        from .errors import raise_terminated

        if threading.current_thread() is not threading.main_thread():
            return self
        if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
            self._previous[signal.SIGINT] = signal.signal(signal.SIGINT, self._handler)
        if signal.getsignal(signal.SIGTERM) in (signal.SIG_DFL, raise_terminated):
            self._previous[signal.SIGTERM] = signal.signal(signal.SIGTERM, self._handler)
        return self

    def __exit__(self, *exc):
        import signal

        for signum, previous in self._previous.items():
            signal.signal(signum, previous)
        self._previous = {}
        return False

    def check(self) -> None:
        if self.raised:
            raise self._exception()


def _progress_bar(total: int, enabled):
    if enabled is None:
        enabled = sys.stderr.isatty()
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, unit="step", file=sys.stderr, delay=PROGRESS_DELAY_S, leave=False, mininterval=0.5)


#: Component of each column, for the divergence message of :func:`auv_cosim.faults.check_finite`.
_COLUMN_OWNER = {"time": "master", **{column: component for column, (component, _v) in SIGNAL_SOURCES.items()}}
_X_COLUMN = COLUMNS.index("x_c")
_U_COLUMN = COLUMNS.index("u")


def _check_row_health(row: tuple) -> None:
    """Raise :class:`auv_cosim.faults.RunStopped` on a NaN/Inf, u <= 0 or a true altitude <= 0 (the reference's checks)."""
    from auv_cosim.faults import check_collision, check_finite, check_model_domain

    check_finite(_COLUMN_OWNER, COLUMNS, row, row[0])
    check_model_domain(row[0], row[_U_COLUMN])
    check_collision(row[0], row[_X_COLUMN], row[_ALTITUDE_COLUMN])


def _stopped_error(exc) -> UserError:
    from auv_cosim.faults import CollisionDetected

    cls = CollisionError if isinstance(exc, CollisionDetected) else DivergenceError
    return cls(str(exc))


def _cosimulate(fmus: FmuSystem, settings: RunSettings, recorder, bar, interrupt: InterruptFlag,
                pacer=None) -> None:
    """The stepping loop; ``pacer`` (:class:`orchestrator.pacing.RealTimePacer`): one step per return to
    Python, each started on the wall clock's schedule."""
    import numpy as np

    from auv_cosim.faults import RunStopped

    h, n, every = settings.step_size, settings.n_steps, settings.record_every
    first = fmus.row(0.0)
    recorder.write(first)
    try:
        _check_row_health(first)
    except RunStopped as exc:
        raise _stopped_error(exc) from None
    # Between two returns to Python: the progress bar's unit (about 200 updates), at most CHUNK_STEPS (the
    # Ctrl-C latency); without a bar CHUNK_STEPS (a native loop's step is ~3 us: each return costs one).
    if pacer is not None:
        chunk = 1
    elif bar is not None:
        chunk = max(1, min(n // 200, CHUNK_STEPS))
    else:
        chunk = CHUNK_STEPS
    rows = np.empty((chunk, len(COLUMNS)))  # at most one row per step
    k = 0
    while k < n:
        interrupt.check()
        if pacer is not None:
            pacer.wait(k)
        code, k_next, n_rows = fmus.run(k, min(n, k + chunk), h, n, every, rows)
        if pacer is not None:
            pacer.finished(k)
        recorder.write_rows(rows[:n_rows])
        if code == 2:
            interrupt.check()
            diverged = fmus.non_finite_output()
            if diverged is not None:
                # An FMU refused a NaN/Inf that an earlier one produced in this macro step: the run
                # diverged (exit 4, as in-process), it is not bad input.
                from auv_cosim.faults import NonFiniteSignal

                raise _stopped_error(NonFiniteSignal(*diverged, (k_next + 1) * h)) from None
            raise fmus.failure(fmus.refusal, k_next * h) from None
        if code == 1:
            try:
                _check_row_health(tuple(rows[n_rows - 1].tolist()))
            except RunStopped as exc:
                raise _stopped_error(exc) from None
        if bar is not None:
            bar.update(k_next - k)
        k = k_next


#: most macro steps the master runs between two looks at Ctrl-C and the progress bar
CHUNK_STEPS = 256


def _start_monolithic(values: dict, settings: RunSettings):
    """The reference loop's row generator and its first row (t = 0): building the components happens here,
    before any output file exists, so a parameter the library refuses writes nothing."""
    from auv_cosim.closed_loop import iterate_reference

    try:
        rows = iterate_reference(values["plant"], values["estimator"], values["controller"],
                                 settings.stop_time, settings.step_size)
        return rows, next(rows)
    except ValueError as exc:
        raise UserError(str(exc)) from None


def _run_monolithic(rows, first: tuple, settings: RunSettings, recorder, bar, interrupt: InterruptFlag,
                    pacer=None) -> None:
    from auv_cosim.faults import RunStopped

    n, every = settings.n_steps, settings.record_every
    chunk = max(1, n // 200)
    k = 0
    row = first
    try:
        while True:
            interrupt.check()
            # The reference stamps (k + 1) * step as well; recompute to be sure of t_k = k h.
            row = (k * settings.step_size,) + tuple(float(v) for v in row[1:])
            healthy = row[_ALTITUDE_COLUMN] > 0.0 and row[_U_COLUMN] > 0.0 and math.isfinite(sum(row))
            if k % every == 0 or k == n or not healthy:
                recorder.write(row)
            if bar is not None and k and k % chunk == 0:
                bar.update(chunk)
            if pacer is not None and k < n:
                pacer.wait(k)
            row = next(rows, None)
            if row is None:
                break
            if pacer is not None:
                pacer.finished(k)
            k += 1
    except RunStopped as exc:
        raise _stopped_error(exc) from None
    except ValueError as exc:
        raise UserError(str(exc)) from None


def _quiet_numerics():
    """No numpy RuntimeWarnings on stderr during a run: overflow on the way to a NaN is reported once,
    by the divergence check, as one line naming the signal."""
    import contextlib
    import warnings

    import numpy as np

    stack = contextlib.ExitStack()
    stack.enter_context(np.errstate(over="ignore", invalid="ignore", divide="ignore", under="ignore"))
    stack.enter_context(warnings.catch_warnings())
    warnings.simplefilter("ignore", RuntimeWarning)
    return stack


def _effective_value(values: dict, fmus, component: str, name: str):
    """A parameter's value in a run: as applied, else the FMU's start value (the schema's default in the
    monolithic run); None when the component has no such Real parameter."""
    if name in values.get(component, {}):
        return values[component][name]
    if fmus is not None:
        md = fmus.model_descriptions.get(component)
        v = _variables(md).get(name) if md is not None else None
        try:
            return float(v.start) if v is not None and v.type == "Real" and v.start is not None else None
        except (TypeError, ValueError):
            return None
    from auv_cosim.parameters import SCHEMAS

    return next((default for n, t, default, *_ in SCHEMAS.get(component, ()) if n == name and t is float), None)


def _schema_speeds() -> dict:
    """``{component: default u0}`` of the schemas (the monolithic run's components)."""
    from auv_cosim.parameters import SCHEMAS

    return {component: default for component, schema in SCHEMAS.items()
            for name, _t, default, *_ in schema if name == SPEED_PARAMETER}


def _schema_types() -> dict:
    from auv_cosim.parameters import SCHEMAS

    return {component: {name: FMI_TYPE_OF[typ] for name, typ, *_ in schema} for component, schema in SCHEMAS.items()}


def run_ssp(ssp_path: str, scenario: str | None = None, start_values=None, stop_time: float | None = None,
            step_size: float | None = None, output_interval: float | None = None, output_file: str | None = None,
            monolithic: bool = False, progress: bool | None = None, keep_results: bool = True,
            extracted: ExtractedFmus | None = None, replace: dict | None = None, max_kept_rows: int | None = None,
            other_outputs: dict | None = None, real_time: float | None = None) -> RunResult:
    """Run the closed loop of an SSP (``.ssp`` archive or extracted directory).

    Parameters
    ----------
    scenario : str, optional
        Name of a scenario SSV in the SSP's ``resources/``, applied instead of
        the SSD's bindings (the default scenario).
    start_values : mapping or sequence of (name, value), optional
        Overrides, names ``<component>.<parameter>`` (e.g. ``plant.slope``).
    stop_time, step_size, output_interval : float, optional
        Seconds; defaults from the SSD (DefaultExperiment stopTime, the OSP
        FixedStepAlgorithm baseStepSize), else 100 s and 0.05 s; the output
        interval defaults to the step and must be a whole number of steps.
    output_file : str, optional
        CSV to write (``{scenario}`` is replaced by the scenario's name, made
        a safe file name: :func:`scenario_file_name`); streamed to a temporary
        ``<file>.<random>.partial`` and renamed when the run completes (to
        ``<file>.partial`` when it stops early).  Refused when it is a file the
        run reads (the SSP, its SSD, an FMU, an SSV, the CSV floor).
    monolithic : bool
        Run :func:`auv_cosim.closed_loop.iterate_reference` in-process with
        the same parameter values instead of the FMUs.
    progress : bool, optional
        Progress bar on stderr; default: when stderr is a terminal (shown only
        once the run has taken :data:`PROGRESS_DELAY_S`).
    keep_results : bool
        Keep the recorded rows (one preallocated float64 array) for the
        result.  With ``False`` and an ``output_file`` the run holds no row in
        memory (peak RSS independent of the run's length); the result then
        has no columns, only ``summary``.
    extracted : ExtractedFmus, optional
        Where the SSP and its FMUs are unzipped and their libraries kept
        loaded; default :func:`shared_extracted_fmus`, so a later run of the
        same (unchanged) SSP in this process reuses them.
    replace : dict, optional
        ``{component: FMU path}``: run these FMUs in place of the SSP's (e.g.
        the native ``build/native/controller.fmu``); variables are matched by
        name, see :func:`replace_components`.
    max_kept_rows : int, optional
        With ``keep_results``: keep at most about this many rows, decimated
        uniformly (a plot of a long run); the summary still covers every row.
    other_outputs : dict, optional
        ``{label: path}`` of further files the caller will write (``--plot``):
        refused, as ``output_file`` is, when one of them is a file the run reads.
    real_time : float, optional
        Pace the macro steps against the wall clock at this factor (1.0 = real
        time: step k starts k h / factor after the first); the result's
        ``pacing`` (:class:`orchestrator.pacing.PacingReport`) counts the
        overruns.  Default: as fast as possible.

    Raises :class:`UserError` (and its :class:`CollisionError`,
    :class:`DivergenceError`) for bad input and stopped runs, one line naming
    the user's file (not the temporary extraction), the parameter or value.

    Returns
    -------
    RunResult
        ``{"time": array, column: array}`` for :data:`COLUMNS` (empty without
        ``keep_results``), with ``scenario``, ``settings``, ``output_file``,
        ``wall_time_s`` and ``summary``
        (:class:`orchestrator.recording.RunSummary`).
    """
    started = time.perf_counter()
    if output_file is not None and not str(output_file).strip():
        raise UserError("output file '': give a file name (default build/results/{scenario}.csv)")
    ssp_path = os.fspath(ssp_path)
    extracted = shared_extracted_fmus() if extracted is None else extracted
    directory = extracted.ssp(ssp_path)
    with reported_as(ssp_path, directory):
        return _run_system(started, ssp_path, directory, None, scenario, start_values, stop_time, step_size,
                           output_interval, output_file, monolithic, progress, keep_results, extracted,
                           replace, max_kept_rows, other_outputs, real_time)


def _run_system(started, ssp_path, directory, workdir, scenario, start_values, stop_time, step_size,
                output_interval, output_file, monolithic, progress, keep_results, extracted, replace,
                max_kept_rows, other_outputs, real_time=None) -> RunResult:
    """:func:`run_ssp` once the SSP is open in ``directory``."""
    pacer = None
    if real_time is not None:
        from .pacing import check_factor

        try:
            real_time = check_factor(real_time)
        except ValueError as exc:
            raise UserError(str(exc)) from None
    system = read_ssd(directory)
    if replace:
        if monolithic:
            raise UserError("--replace swaps FMUs of the co-simulation; the monolithic run has none")
        replace_components(system, replace)
    settings = run_settings(system, stop_time, step_size, output_interval)
    found = find_scenario(system, scenario if scenario is not None else system.default_set_name)
    scenarios = ({scenario: found} if found is not None else scenarios_in(system)) if scenario is not None else {}
    scenario_name, params = parameter_list(system, scenarios, scenario, start_values)
    fmus = None
    if monolithic:
        missing = {"plant", "estimator", "controller"} - {c.name for c in system.components}
        if missing:
            raise UserError(f"{system.path}: the monolithic run needs components plant, estimator, controller")
        values = typed_values(params, _schema_types())
    else:
        fmus = FmuSystem(system, workdir, extracted)
        values = typed_values(params, fmus.parameter_types())
    disagreement = speed_disagreement(values, fmus.speed_defaults() if fmus is not None else _schema_speeds())
    if disagreement:
        import warnings

        from .errors import ParameterWarning

        warnings.warn(disagreement, ParameterWarning, stacklevel=3)
    path = None if output_file is None else output_path(output_file, scenario_name)
    outputs = {"output file": path} if path else {}
    outputs.update({label: p for label, p in (other_outputs or {}).items() if p})
    check_outputs_are_not_inputs(outputs, run_inputs(ssp_path, system, values, scenario is not None))
    interrupt = InterruptFlag()
    stepping_started = stepping_ended = None
    try:
        interrupt.__enter__()
        if fmus is not None:
            try:
                fmus.instantiate(values, settings.stop_time)
            except UserError:
                interrupt.check()  # a Ctrl-C during initialisation is an interrupt, not an FMU error
                raise
            interrupt.check()
        else:
            rows, first = _start_monolithic(values, settings)
        # rows: t = 0, every record_every-th step, the last step, and at most one unhealthy row
        capacity = settings.n_steps // settings.record_every + 3
        if path:
            recorder = CsvRecorder(path, COLUMNS, keep=keep_results, capacity=capacity, max_kept=max_kept_rows)
        else:
            recorder = MemoryRecorder(COLUMNS, keep=keep_results, capacity=capacity, max_kept=max_kept_rows)
        bar = _progress_bar(settings.n_steps, progress)
        quiet = _quiet_numerics()
        quiet.__enter__()
        try:
            if real_time is not None:
                from .pacing import RealTimePacer

                pacer = RealTimePacer(real_time, settings.step_size)
            stepping_started = time.perf_counter()
            if fmus is not None:
                _cosimulate(fmus, settings, recorder, bar, interrupt, pacer)
            else:
                _run_monolithic(rows, first, settings, recorder, bar, interrupt, pacer)
            stepping_ended = time.perf_counter()
            interrupt.check()  # a Ctrl-C after the last step is one too: the rows go to the .partial
            written = recorder.finish()
        except BaseException as exc:
            if not recorder.count:
                recorder.discard()
                raise
            kept = recorder.abort()
            if kept and isinstance(exc, (UserError, KeyboardInterrupt)):
                note = f"{recorder.saved_rows} rows up to t={recorder.saved_last_time:g} s kept in {kept}"
                exc.args = (f"{exc} ({note})" if isinstance(exc, UserError) else note,)
            raise
        finally:
            quiet.__exit__(None, None, None)
            if bar is not None:
                bar.close()
    finally:
        interrupt.__exit__()
        if fmus is not None:
            fmi_time = {"stepper": getattr(fmus, "stepper", None),
                        **dict(zip(STEP_FUNCTIONS, getattr(fmus, "fmi_seconds", (0.0,) * 3)))}
            fmus.free()
    rows = recorder.results()
    result = RunResult({} if rows is None else {name: rows[:, i] for i, name in enumerate(COLUMNS)})
    result.summary = recorder.summary
    result.scenario = scenario_name
    result.settings = settings
    result.output_file = written
    result.wall_time_s = time.perf_counter() - started
    result.load_time_s = stepping_started - started
    result.step_time_s = stepping_ended - stepping_started
    result.description = found.description if found is not None else None
    result.beta_max = _effective_value(values, fmus, "controller", "beta_max")
    result.parameters = values
    result.fmi_time_s = fmi_time if fmus is not None else None
    result.warnings = [disagreement] if disagreement else []
    result.pacing = pacer.report() if pacer is not None else None
    return result


def scenario_file_name(name: str | None) -> str:
    """``name`` (a scenario's, from an SSV the user may not have written) as one safe file-name component.

    Letters, digits and ``_ . + -`` are kept, anything else (``/``, ``\\``, spaces, control characters)
    becomes ``_``; leading dots go (no ``..``, no hidden file); empty gives ``default``; at most 100
    characters.  So ``{scenario}`` in an output template can never leave the template's directory.
    """
    import re

    safe = re.sub(r"[^A-Za-z0-9_.+-]", "_", str(name or "default")).lstrip(".")[:100]
    return safe or "default"


def output_path(template: str, scenario: str | None) -> str:
    """The output file of a run: ``template`` with ``{scenario}`` replaced by :func:`scenario_file_name`.

    Raises :class:`UserError` if the result would leave the template's directory (it cannot, by
    construction; checked all the same) or is a directory.
    """
    template = str(template)
    path = template.replace("{scenario}", scenario_file_name(scenario))
    if "{scenario}" in template:
        expected = os.path.dirname(os.path.abspath(template.replace("{scenario}", "x")))
        if os.path.dirname(os.path.abspath(path)) != expected:
            raise UserError(f"output file {path}: the scenario name {scenario!r} leaves the output directory "
                            f"{expected}")
    if path.endswith(os.sep) or os.path.isdir(path):
        raise UserError(f"output file {path}: is a directory; give a file name")
    return path


def run_inputs(ssp_path: str, system, values: dict, scenarios_read: bool) -> list[str]:
    """Every file a run reads: the SSP (or, for a directory, its SSD, SSV and FMU files), replacement
    FMUs and the plant's CSV floor."""
    files = []
    if os.path.isdir(ssp_path):
        files.append(system.path)
        files += [os.path.join(system.directory, s) for s in system.binding_sources]
        if scenarios_read:
            files += [os.path.join(system.directory, "resources", f)
                      for f in sorted(os.listdir(os.path.join(system.directory, "resources")))
                      if f.endswith(".ssv")] if os.path.isdir(os.path.join(system.directory, "resources")) else []
        files += [system.fmu_path(c) for c in system.components if c.name not in system.replaced]
    else:
        files.append(ssp_path)
    files += [system.fmu_path(system.component(name)) for name in system.replaced]
    csv_path = values.get("plant", {}).get("csv_path")
    if csv_path:
        files.append(csv_path)
    return files


def check_outputs_are_not_inputs(outputs: dict, inputs: list[str]) -> None:
    """Refuse (:class:`UserError`) an output that is one of the run's input files: writing it would
    destroy the input (the results would replace the SSP, its SSD or the CSV floor)."""

    def same(a: str, b: str) -> bool:
        if os.path.realpath(a) == os.path.realpath(b):
            return True
        try:
            return os.path.samefile(a, b)  # hard links
        except OSError:
            return False

    for label, out in outputs.items():
        for candidate in (out, out + ".partial"):
            for source in inputs:
                if same(candidate, source):
                    raise UserError(f"{label} {out} is {source}, a file this run reads; writing it would "
                                    "destroy the input: give another file name")
    labels = list(outputs)
    for i, a in enumerate(labels):
        for b in labels[i + 1:]:
            if same(outputs[a], outputs[b]):
                raise UserError(f"{a} and {b} are the same file {outputs[a]}: give two names")
