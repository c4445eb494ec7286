"""Co-simulation regression tests: the scenario matrix against its stored references, any component swapped in.

:func:`run_regression` runs every selected scenario of ``ssp/scenarios``
through the FMU co-simulation (:func:`orchestrator.report.simulate`) with
the given FMUs in place of the SSP's components (the ``--replace`` of
``auv-cosim simulate``), on the Dask cluster of :mod:`orchestrator.sweep`,
and compares each run with its stored reference ``<scenario>_ref.csv`` /
``_ref.opt`` (:func:`orchestrator.resources.reference_dir`) two ways:

* trajectories: each reference column within ``RelTol (1 + max|reference|)``
  at every 0.5 s sample (:func:`orchestrator.report.reference_deviations`,
  the check of ``tests/test_regression.py``), ``RelTol`` from the ``.opt``
  unless a :class:`Tolerances` overrides it;
* the report's metrics (:func:`auv_cosim.metrics.run_metrics`) of run and
  reference on the reference's time grid: maximum |altitude error|,
  convergence time, clearance (minimum true altitude), and whether the run
  hit the floor (a reference that stops before its StopTime did).

Parameters of a run: the scenario's values.  The SSP's own components get
every schema parameter (the scenario's, else the schema default), as the
report's runs do.  A replaced component gets its own declared start values
(modelDescription.xml) overlaid with the scenario's values, so nothing of the
SSP's default scenario leaks into it; it must have every parameter the
scenarios (and the SSD's bindings, which the master applies first) set, by
name, as with ``simulate --replace``.

:func:`update_references` rewrites the references that moved after an
intended change.  :func:`format_table`, :func:`junit_xml`,
:func:`write_summary` present the result.
"""

from __future__ import annotations

import datetime as _dt
import fnmatch
import functools
import html
import math
import os
import socket
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field

from auv_cosim.atomic import write_atomically

from .errors import UserError
from .report import (DEFAULT_STEP, DEFAULT_STOP_TIME, REFERENCE_COLUMNS, REFERENCE_INTERVAL, REFERENCE_RELTOL,
                     Outcome, SignalDeviation, downsample, read_reference, reference_deviations, write_reference)
from .resources import reference_dir

COMPONENTS = ("plant", "estimator", "controller")

#: The report's metrics compared with the reference's (absolute tolerances, in their METRIC_UNITS).
COMPARED_METRICS = ("max_abs_altitude_error", "convergence_time", "min_altitude")
#: Column headings of the compared metrics in the table.
METRIC_HEADINGS = {"max_abs_altitude_error": "d max|e| (m)", "convergence_time": "d t_conv (s)",
                   "min_altitude": "d clearance (m)"}
#: Columns a run's metrics need (auv_cosim.metrics.run_metrics; clearance from the true altitude).
_METRIC_COLUMNS = ("altitude", "altitude_error", "beta")

PASS, FAIL, ERROR, SKIPPED = "pass", "FAIL", "ERROR", "skipped"
#: Why a scenario without a stored reference is skipped (and what writes one).
NO_REFERENCE = "no stored reference (auv-cosim regress --update writes it)"


class RegressError(ValueError):
    """Bad regress input (tolerance, pattern, reference file); the command turns it into a UserError (exit 2)."""


# ----------------------------------------------------------------------------------------------- tolerances

@dataclass(frozen=True)
class Tolerances:
    """What a run may differ from its reference by.

    ``reltol``: relative tolerance of every trajectory signal (default: each
    reference's ``.opt`` RelTol); ``signals``: ``{signal: reltol}`` for single
    signals; ``metrics``: ``{metric: absolute tolerance}`` for
    :data:`COMPARED_METRICS`.  A metric's default: for max|e| and the
    clearance, the trajectory tolerance of ``altitude_error`` (they cannot
    move by more when the trajectory holds); for the convergence time, one
    reference sample interval (0.5 s: the grid it is measured on).
    """

    reltol: float | None = None
    signals: dict = field(default_factory=dict)
    metrics: dict = field(default_factory=dict)

    def signal_reltol(self, column: str, stored: float) -> float:
        """Relative tolerance of ``column`` against a reference whose .opt says ``stored``."""
        if column in self.signals:
            return self.signals[column]
        return stored if self.reltol is None else self.reltol

    def describe(self) -> str:
        parts = ["reltol=" + ("the .opt's RelTol" if self.reltol is None else f"{self.reltol:g}")]
        parts += [f"{k}={v:g}" for k, v in sorted(self.signals.items())]
        parts += [f"{k}={v:g}" for k, v in sorted(self.metrics.items())]
        return ", ".join(parts)


def parse_tolerances(items) -> Tolerances:
    """``["reltol=1e-4", "beta=1e-3", "convergence_time=1"]`` -> :class:`Tolerances`.

    Names: ``reltol`` (every signal), a reference signal (its relative
    tolerance), or a metric of :data:`COMPARED_METRICS` (absolute, m or s).
    Values are numbers >= 0; ``inf`` switches a check off.
    """
    reltol, signals, metrics = None, {}, {}
    allowed = "reltol, a signal (" + ", ".join(REFERENCE_COLUMNS) + ") or a metric (" + ", ".join(COMPARED_METRICS) + ")"
    for item in items or ():
        name, sep, text = item.partition("=")
        name = name.strip()
        if not sep or not name or not text.strip():
            raise RegressError(f"--tolerance {item!r}: expected NAME=VALUE, NAME one of {allowed}")
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        if not value >= 0.0:  # also nan
            raise RegressError(f"--tolerance {item!r}: {text.strip()!r} is not a number >= 0 (inf: no limit)")
        if name == "reltol":
            reltol = value
        elif name in REFERENCE_COLUMNS:
            signals[name] = value
        elif name in COMPARED_METRICS:
            metrics[name] = value
        else:
            raise RegressError(f"--tolerance {item!r}: unknown name {name!r}; allowed: {allowed}")
    return Tolerances(reltol, signals, metrics)


# ----------------------------------------------------------------------------------------------- inputs

def select_scenarios(scenarios: dict, patterns) -> dict:
    """The scenarios whose names match any of the glob ``patterns`` (all without patterns), in name order."""
    names = sorted(scenarios)
    if not patterns:
        return {n: scenarios[n] for n in names}
    chosen = set()
    for pattern in patterns:
        matched = fnmatch.filter(names, pattern)
        if not matched:
            raise RegressError(f"--scenarios {pattern!r} matches no scenario; known: {', '.join(names)}")
        chosen.update(matched)
    return {n: scenarios[n] for n in names if n in chosen}


def read_stored(directory: str, name: str):
    """``(options, reference)`` of scenario ``name`` in ``directory``, or ``None`` when it has none."""
    if not os.path.exists(os.path.join(directory, f"{name}_ref.csv")):
        return None
    try:
        opts, reference = read_reference(directory, name)
    except (OSError, ValueError) as exc:
        raise RegressError(f"reference {os.path.join(directory, name + '_ref')}.{{csv,opt}} cannot be read: "
                           f"{exc}") from None
    missing = [k for k in ("StopTime", "StepSize", "RelTol") if k not in opts]
    if missing or "time" not in reference or reference["time"].size < 2:
        raise RegressError(f"reference {os.path.join(directory, name + '_ref.opt')}: needs StopTime, StepSize, "
                           "RelTol and a .csv of at least two rows with a time column")
    return opts, reference


def check_components(ssp_path: str, replace: dict) -> tuple[dict, dict]:
    """Raise the one-line :class:`UserError` a run would for a replacement that does not fit the SSP.

    The same checks as ``simulate --replace`` (:func:`orchestrator.master.replace_components`,
    :func:`orchestrator.master.check_replacement`: every variable the system
    connects or records, by name, type and unit), made once before the matrix
    runs instead of in every scenario.  The SSP's own components must also
    have every output the master records and every parameter of the
    library's schema (which each run sets): an SSP built before the library
    changed would otherwise fail each scenario the same way.  Returns the
    replacements' model descriptions, ``{component: fmpy ModelDescription}``,
    and the parameters the SSD's bindings set, ``{component: set of names}``.
    """
    from auv_cosim.parameters import SCHEMAS

    from .master import SIGNAL_SOURCES, FmuSystem, replace_components
    from .ssp_files import open_ssp, read_ssd

    with tempfile.TemporaryDirectory(prefix="auv_regress_") as workdir:
        system = read_ssd(open_ssp(ssp_path, os.path.join(workdir, "ssp")))
        replace_components(system, replace)
        fmus = FmuSystem(system, workdir)
        parameters = fmus.parameter_types()
        for component, description in fmus.model_descriptions.items():
            source = system.component(component).source
            outputs = {v.name for v in description.modelVariables if v.causality == "output" and v.type == "Real"}
            missing = sorted(v for c, v in SIGNAL_SOURCES.values() if c == component and v not in outputs)
            if missing:
                raise UserError(f"{source} has no Real output {', '.join(map(repr, missing))} (recorded by the "
                                f"master){'' if component in replace else ': rebuild it (auv-cosim build)'}")
            if component in replace or component not in SCHEMAS:
                continue
            missing = [name for name, *_ in SCHEMAS[component] if name not in parameters[component]]
            if missing:
                raise UserError(f"{ssp_path}: {source} has no parameter {', '.join(map(repr, missing))} of the "
                                "library's schema: rebuild it (auv-cosim build)")
        bound = {}
        for parameter in system.bindings:
            component, _, name = parameter.name.partition(".")
            bound.setdefault(component, set()).add(name)
        return {component: fmus.model_descriptions[component] for component in replace}, bound


def declared_parameters(description) -> dict:
    """``{name: start text}`` of the parameters a model description declares (causality parameter, with a start)."""
    return {v.name: v.start for v in description.modelVariables
            if v.causality == "parameter" and v.variability != "constant" and v.start is not None}


def run_values(scenario_values: dict, replaced_parameters: dict) -> dict:
    """The parameters of one run, ``{component: {name: value}}``.

    ``replaced_parameters``: ``{component: declared_parameters(its FMU)}``; a
    replaced component gets its declared start values overlaid with the
    scenario's, the others the scenario's values (the report's
    :func:`~orchestrator.report.simulate` fills in the schema defaults).
    """
    values = {}
    for component in COMPONENTS:
        own = dict(scenario_values.get(component, {}))
        values[component] = {**replaced_parameters[component], **own} if component in replaced_parameters else own
    return values


def check_parameters(replace: dict, descriptions: dict, scenarios: dict, bound: dict) -> None:
    """Refuse, in one line, a replacement without a parameter that the scenarios or the SSD's bindings set."""
    for component, description in descriptions.items():
        names = {v.name for v in description.modelVariables if v.causality == "parameter"}
        setters = {}
        for scenario, (_description, values) in scenarios.items():
            for name in values.get(component, {}):
                setters.setdefault(name, []).append(scenario)
        for name in bound.get(component, ()):
            setters.setdefault(name, []).append("the SSD's bindings")
        missing = sorted(name for name in setters if name not in names)
        if missing:
            by = sorted({who for name in missing for who in setters[name]}, key=lambda w: (w.startswith("the"), w))
            shown = ", ".join(by[:4]) + (f" and {len(by) - 4} more" if len(by) > 4 else "")
            raise UserError(f"--replace {component}={replace[component]}: has no parameter "
                            f"{', '.join(missing)} (set by {shown}); the scenario's parameters are set by name")


# ----------------------------------------------------------------------------------------------- running

@dataclass(frozen=True)
class ScenarioTask:
    """One scenario's co-simulation, everything a Dask worker needs (picklable)."""

    name: str
    values: dict  #: {component: {name: value}} (:func:`run_values`)
    stop_time: float  #: s
    step: float  #: communication step, s
    ssp_path: str  #: absolute
    replace: dict  #: {component: absolute FMU path}


@functools.cache
def _extracted_fmus():
    """Per process: the SSP and FMUs unzipped once and their libraries kept loaded for the next scenario."""
    from .master import ExtractedFmus

    return ExtractedFmus(keep_loaded=True)


def run_scenario(task: ScenarioTask) -> Outcome:
    """Co-simulate one scenario; never raises: a run that cannot go on is an :class:`Outcome` with ``error``.

    A collision with the floor is a result (``stopped``, rows kept up to it),
    as in the report.
    """
    from auv_cosim.faults import RunStopped

    from .report import simulate

    started = time.perf_counter()
    stopped = None
    try:
        results = simulate(task.values, task.stop_time, task.step, cosim=True, ssp_path=task.ssp_path,
                           replace=task.replace, extracted=_extracted_fmus())
    except RunStopped as exc:
        if exc.results is None or len(exc.results["time"]) < 2:
            return Outcome(task.name, None, str(exc), time.perf_counter() - started)
        results, stopped = exc.results, str(exc)
    except Exception as exc:  # noqa: BLE001 - a scenario that cannot run is a finding, the matrix goes on
        return Outcome(task.name, None, f"{type(exc).__name__}: {exc}".splitlines()[0], time.perf_counter() - started)
    return Outcome(task.name, results, None, time.perf_counter() - started, stopped=stopped)


def warm_up(task: ScenarioTask) -> None:
    """One step of ``task`` in this process: the FMUs unzipped and loaded, the kernels compiled, for the runs to come."""
    from dataclasses import replace as changed

    run_scenario(changed(task, stop_time=task.step))


def run_tasks(tasks: list, workers: int | None = None, scheduler: str | None = None, serial: bool = False,
              progress: bool = False) -> dict:
    """``{name: Outcome}`` of the tasks: in this process (``serial``), on the Dask scheduler at ``scheduler``,
    or on an embedded ``LocalCluster`` of :func:`orchestrator.sweep.local_cluster` (``workers`` processes,
    default one per core, at most one per task), forked after this process has warmed up."""
    from tqdm import tqdm

    outcomes = {}
    bar = tqdm(total=len(tasks), desc="regress", unit="scenario", disable=not progress or not tasks,
               file=sys.stderr, dynamic_ncols=True)

    def record(outcome):
        outcomes[outcome.name] = outcome
        bar.update(1)
        failed = sum(o.results is None for o in outcomes.values())
        if failed:
            bar.set_postfix(errors=failed, refresh=False)

    try:
        if not tasks:
            return outcomes
        if serial:
            warm_up(tasks[0])  # the first run does not pay the unzipping and loading (its time is in the table)
            for task in tasks:
                record(run_scenario(task))
        elif scheduler:
            from distributed import Client

            try:
                client = Client(scheduler, timeout=30)
            except (OSError, ValueError, TypeError) as exc:  # unreachable, timed out, not an address
                raise UserError(f"--scheduler {scheduler}: cannot connect: {exc}") from None
            _submit_and_collect(client, tasks, record)
        else:
            from distributed import Client

            from .sweep import local_cluster

            count = min(workers or os.cpu_count() or 1, len(tasks))
            warm_up(tasks[0])  # here, once: the forked workers inherit the loaded FMUs and compiled kernels
            with local_cluster(count) as cluster:
                _submit_and_collect(Client(cluster), tasks, record)
    finally:
        bar.close()
    return outcomes


def _submit_and_collect(client, tasks, record) -> None:
    from distributed import as_completed

    try:
        client.run(warm_up, tasks[0])  # remote workers too (on the embedded cluster: already warm)
        by_key, futures = {}, []
        for task in tasks:
            future = client.submit(run_scenario, task, pure=False, retries=0)
            by_key[future.key] = task
            futures.append(future)
        for future in as_completed(futures):
            task = by_key[future.key]
            try:
                outcome = future.result()
            except Exception as exc:  # noqa: BLE001 - e.g. its worker died: the scenario errs, the rest go on
                outcome = Outcome(task.name, None, f"{type(exc).__name__}: {exc}".splitlines()[0], 0.0)
            record(outcome)
            future.release()
    finally:
        client.close()


# ----------------------------------------------------------------------------------------------- comparing

@dataclass(frozen=True)
class MetricDelta:
    """One report metric of the run against the reference's, on the reference's time grid."""

    name: str
    reference: float
    run: float
    tolerance: float  #: absolute, the metric's unit

    @property
    def delta(self) -> float:
        """run - reference (0 when both are the same infinity: neither converges)."""
        if self.run == self.reference:
            return 0.0
        return self.run - self.reference

    @property
    def within(self) -> bool:
        return abs(self.delta) <= self.tolerance  # False for nan


@dataclass
class ScenarioResult:
    """One scenario's verdict and why."""

    scenario: str
    verdict: str  #: :data:`PASS`, :data:`FAIL`, :data:`ERROR` (the run gave no results), :data:`SKIPPED` (no reference)
    problems: list  #: one line per failed check (empty when it passes)
    deviations: list  #: :class:`orchestrator.report.SignalDeviation` per reference signal
    metrics: dict  #: {metric: MetricDelta}
    collision_reference: bool | None  #: the reference stopped before its StopTime (hit the floor)
    collision_run: bool | None
    outcome: Outcome
    reference: dict | None = None  #: the stored reference's columns (for the overlay plots)
    options: dict | None = None  #: its .opt

    @property
    def passed(self) -> bool:
        """Not a failure: passed, or skipped for want of a reference."""
        return self.verdict in (PASS, SKIPPED)

    @property
    def worst(self) -> SignalDeviation | None:
        """The signal furthest from its reference, relative to its tolerance."""
        return max(self.deviations, key=lambda d: d.ratio) if self.deviations else None


def compare(name: str, outcome: Outcome, stored, tolerances: Tolerances, desired_altitude: float) -> ScenarioResult:
    """Verdict of one run against ``stored`` = ``(options, reference)`` (or ``None``: no reference).

    ``desired_altitude``: the scenario's y_d (m); the reference stores the
    altitude error y - y_d, from which its clearance y follows.
    """
    from auv_cosim.metrics import run_metrics

    if stored is None:  # nothing to compare with (the run, if any, is for update_references)
        return ScenarioResult(name, SKIPPED, [NO_REFERENCE], [], {}, None, None, outcome)
    if outcome.results is None:
        return ScenarioResult(name, ERROR, [f"run failed: {outcome.error}"], [], {}, None, None, outcome)
    collision_run = outcome.stopped is not None
    opts, reference = stored
    reltol = {c: tolerances.signal_reltol(c, opts["RelTol"]) for c in reference if c != "time"}
    deviations, grid = reference_deviations(outcome.results, reference, reltol)
    problems = [grid] if grid else []
    problems += [d.describe() for d in sorted(deviations, key=lambda d: -d.ratio) if not d.within]

    interval = float(reference["time"][1] - reference["time"][0])
    collision_reference = bool(reference["time"][-1] < opts["StopTime"] - 0.5 * interval)
    if collision_reference != collision_run:
        problems.append(f"collision: reference {'yes' if collision_reference else 'no'}, run "
                        + (f"yes ({outcome.stopped})" if collision_run else "no"))

    metrics = {}
    error_tolerance = next((d.tolerance for d in deviations if d.signal == "altitude_error"), 0.0)
    defaults = {"max_abs_altitude_error": error_tolerance, "min_altitude": error_tolerance,
                "convergence_time": interval}
    run_grid = downsample(outcome.results, interval, _METRIC_COLUMNS)
    # y = (y - y_d) + y_d: the true altitude the reference does not store
    reference_grid = {"time": reference["time"], "altitude_error": reference["altitude_error"],
                      "beta": reference["beta"], "altitude": reference["altitude_error"] + desired_altitude}
    try:
        of_run, of_reference = run_metrics(run_grid), run_metrics(reference_grid)
    except ValueError as exc:  # e.g. a run that hit the floor within its first sample interval
        problems.append(f"metrics: {exc}")
    else:
        for metric in COMPARED_METRICS:
            delta = MetricDelta(metric, of_reference[metric], of_run[metric],
                                tolerances.metrics.get(metric, defaults[metric]))
            metrics[metric] = delta
            if not delta.within:
                problems.append(f"{metric}: run {_number(delta.run)}, reference {_number(delta.reference)}, "
                                f"delta {_signed(delta.delta)} > {delta.tolerance:.3g}")
    return ScenarioResult(name, FAIL if problems else PASS, problems, deviations, metrics, collision_reference,
                          collision_run, outcome, reference, opts)


# ----------------------------------------------------------------------------------------------- the whole run

@dataclass
class Regression:
    """The outcome of :func:`run_regression`: one :class:`ScenarioResult` per scenario, in name order."""

    results: list
    ssp_path: str
    replace: dict
    reference_directory: str
    tolerances: Tolerances
    seconds: float
    where: str  #: "serial", "embedded Dask cluster (N workers)" or the scheduler's address
    tasks: dict = field(default_factory=dict)  #: {name: ScenarioTask}, for update_references

    @property
    def passed(self) -> bool:
        return all(r.passed for r in self.results)

    @property
    def failed(self) -> list:
        return [r for r in self.results if not r.passed]

    @property
    def skipped(self) -> list:
        return [r for r in self.results if r.verdict == SKIPPED]


def run_regression(ssp_path: str, replace: dict | None = None, patterns=None, tolerances: Tolerances | None = None,
                   reference_directory: str | None = None, workers: int | None = None, scheduler: str | None = None,
                   serial: bool = False, progress: bool = False, scenario_directory: str | None = None,
                   unreferenced: bool = False) -> Regression:
    """Run the selected scenarios with ``replace``'s FMUs in the loop and compare each with its reference.

    Parameters
    ----------
    ssp_path : str
        The closed loop's SSP (``build/system.ssp``).
    replace : dict, optional
        ``{component: FMU path}`` run in place of the SSP's components.
    patterns : list of str, optional
        Glob patterns of scenario names (default: every scenario).
    tolerances : Tolerances, optional
        Default: each reference's RelTol and the metric defaults of :class:`Tolerances`.
    reference_directory : str, optional
        Default :func:`orchestrator.resources.reference_dir`.
    workers, scheduler, serial, progress
        Where the runs go (:func:`run_tasks`) and a progress bar on stderr.
    scenario_directory : str, optional
        Directory of the scenario SSVs (default ``ssp/scenarios``).
    unreferenced : bool
        Also run the scenarios that have no stored reference (for
        :func:`update_references` to write one); they are skipped otherwise.

    Raises
    ------
    UserError
        Bad input (a replacement that does not fit, a pattern, a reference
        file), before anything runs.
    """
    from auv_cosim.parameters import coerce
    from auv_cosim.scenarios import DEFAULT_DIRECTORY, load_scenarios

    started = time.perf_counter()
    tolerances = tolerances or Tolerances()
    reference_directory = str(reference_directory or reference_dir())
    if not os.path.isfile(ssp_path) and not os.path.isdir(ssp_path):
        raise UserError(f"{ssp_path} not found: run 'auv-cosim build' first")
    ssp_path = os.path.abspath(ssp_path)
    given, replace = replace or {}, {c: os.path.abspath(p) for c, p in (replace or {}).items()}
    try:
        scenarios = select_scenarios(load_scenarios(scenario_directory or DEFAULT_DIRECTORY), patterns)
        stored = {name: read_stored(reference_directory, name) for name in scenarios}
    except ValueError as exc:  # RegressError, or a scenario file the library refuses
        raise UserError(str(exc)) from None
    descriptions, bound = check_components(ssp_path, given)  # the paths as given: simulate's messages
    to_run = {n: v for n, v in scenarios.items() if stored[n] is not None or unreferenced}
    check_parameters(given, descriptions, to_run, bound)
    replaced_parameters = {c: declared_parameters(d) for c, d in descriptions.items()}

    tasks = {}
    for name, (_description, scenario_values) in to_run.items():
        values = run_values(scenario_values, replaced_parameters)
        opts = stored[name][0] if stored[name] else {"StopTime": DEFAULT_STOP_TIME, "StepSize": DEFAULT_STEP}
        tasks[name] = ScenarioTask(name, values, float(opts["StopTime"]), float(opts["StepSize"]), ssp_path, replace)

    outcomes = run_tasks(list(tasks.values()), workers, scheduler, serial, progress)
    results = []
    for name, (_description, scenario_values) in scenarios.items():
        y_d = coerce("plant", scenario_values.get("plant", {}))["y_d"]
        outcome = outcomes.get(name) or Outcome(name, None, None, 0.0)  # skipped, not run
        results.append(compare(name, outcome, stored[name], tolerances, y_d))
    if serial:
        where = "serial, in this process"
    elif scheduler:
        where = f"Dask scheduler {scheduler}"
    else:
        where = f"embedded Dask cluster ({min(workers or os.cpu_count() or 1, max(1, len(tasks)))} workers)"
    return Regression(results, ssp_path, replace, reference_directory, tolerances,
                      time.perf_counter() - started, where, tasks)


# ----------------------------------------------------------------------------------------------- updating

def update_references(regression: Regression, directory: str | None = None) -> dict:
    """Rewrite the references of the scenarios that moved (or have none) from the regression's runs.

    A reference within its tolerances is kept as it is (no churn of
    rounding-level differences); a scenario whose run failed is not touched.
    Each reference keeps its StopTime, StepSize, RelTol and sample interval.
    Returns ``{scenario: "written" | "new" | "kept" | "not written: <why>"}``.
    """
    directory = str(directory or regression.reference_directory)
    status = {}
    for result in regression.results:
        outcome = result.outcome
        if outcome.results is None:
            status[result.scenario] = f"not written: {outcome.error or 'not run'}"
            continue
        if result.verdict == PASS:
            status[result.scenario] = "kept"
            continue
        task = regression.tasks[result.scenario]
        opts = result.options or {}
        reference = result.reference
        interval = float(reference["time"][1] - reference["time"][0]) if reference is not None else REFERENCE_INTERVAL
        write_reference(directory, result.scenario, outcome.results, task.stop_time, task.step, interval,
                        opts.get("RelTol", REFERENCE_RELTOL))
        status[result.scenario] = "written" if reference is not None else "new"
    return status


# ----------------------------------------------------------------------------------------------- presenting

def _number(x: float) -> str:
    if isinstance(x, float) and math.isinf(x):
        return "never" if x > 0 else "-inf"
    return f"{x:.4g}"


def _signed(x: float) -> str:
    if math.isinf(x):
        return "+inf" if x > 0 else "-inf"
    return "0" if x == 0.0 else f"{x:+.3g}"


def _collision(result: ScenarioResult) -> str:
    def yes(flag):
        return "-" if flag is None else "yes" if flag else "no"

    if result.collision_reference is None or result.collision_reference == result.collision_run:
        return yes(result.collision_run)
    return f"{yes(result.collision_reference)} -> {yes(result.collision_run)}"


TABLE_HEADINGS = ("scenario", "verdict", "worst signal", "t (s)", "|diff|", "tolerance",
                  *(METRIC_HEADINGS[m] for m in COMPARED_METRICS), "collision")


def table_rows(results: list, status: dict | None = None) -> list:
    """The table's rows (strings) of ``results``; ``status`` replaces the verdict column (``--update``)."""
    rows = []
    for r in results:
        worst = r.worst
        cells = [r.scenario, (status or {}).get(r.scenario, r.verdict)]
        if worst is None:
            cells += ["-", "-", "-", "-"]
        else:
            cells += [worst.signal, f"{worst.time:g}", _number(worst.difference), f"{worst.tolerance:.3g}"]
        cells += [_signed(r.metrics[m].delta) if m in r.metrics else "-" for m in COMPARED_METRICS]
        cells.append(_collision(r))
        rows.append(cells)
    return rows


def format_table(results: list, status: dict | None = None) -> str:
    """Plain-text table: scenario, verdict, worst signal (relative to its tolerance) and its time, its
    |difference| and tolerance (the signal's unit), the metric deltas run - reference, collision."""
    rows = [list(TABLE_HEADINGS)] + table_rows(results, status)
    widths = [max(len(row[i]) for row in rows) for i in range(len(TABLE_HEADINGS))]
    numeric = {3, 4, 5, 6, 7, 8}
    lines = []
    for k, row in enumerate(rows):
        cells = [c.rjust(w) if i in numeric and k else c.ljust(w) for i, (c, w) in enumerate(zip(row, widths))]
        lines.append("  ".join(cells).rstrip())
        if k == 0:
            lines.append("  ".join("-" * w for w in widths))
    return "\n".join(lines)


def _replaced_text(regression: Regression) -> str:
    if not regression.replace:
        return "the SSP's own components"
    return ", ".join(f"{c}={p}" for c, p in sorted(regression.replace.items()))


def summary_line(regression: Regression) -> str:
    failed, skipped = regression.failed, regression.skipped
    n = len(regression.results) - len(skipped)
    errors = sum(r.verdict == ERROR for r in failed)
    return (f"{n - len(failed)}/{n} scenarios pass, {len(failed) - errors} fail"
            + (f", {errors} did not run" if errors else "")
            + (f", {len(skipped)} skipped ({NO_REFERENCE.split(' (')[0]}: {', '.join(r.scenario for r in skipped)})"
               if skipped else "")
            + f" ({_replaced_text(regression)}; {regression.where}; {regression.seconds:.1f} s)")


def junit_xml(regression: Regression) -> bytes:
    """JUnit XML of the regression: one ``testcase`` per scenario (``failure`` / ``error`` with the problems)."""
    failures = sum(r.verdict == FAIL for r in regression.results)
    errors = sum(r.verdict == ERROR for r in regression.results)
    counts = {"tests": str(len(regression.results)), "failures": str(failures), "errors": str(errors),
              "skipped": str(len(regression.skipped)), "time": f"{regression.seconds:.3f}"}
    suites = ET.Element("testsuites", name="auv-cosim regress", **counts)
    suite = ET.SubElement(suites, "testsuite", name="auv-cosim regress", **counts,
                          timestamp=_dt.datetime.now().replace(microsecond=0).isoformat(),
                          hostname=socket.gethostname())
    properties = ET.SubElement(suite, "properties")
    for key, value in [("ssp", regression.ssp_path), ("references", regression.reference_directory),
                       ("tolerances", regression.tolerances.describe()), ("where", regression.where)] + \
            [(f"replace.{c}", p) for c, p in sorted(regression.replace.items())]:
        ET.SubElement(properties, "property", name=key, value=value)
    for r in regression.results:
        case = ET.SubElement(suite, "testcase", classname="auv-cosim.regress", name=r.scenario,
                             time=f"{r.outcome.seconds:.3f}")
        if r.verdict == SKIPPED:
            ET.SubElement(case, "skipped", message=r.problems[0])
            continue
        if r.verdict != PASS:
            tag, kind = ("error", "RunError") if r.verdict == ERROR else ("failure", "ReferenceMismatch")
            element = ET.SubElement(case, tag, message=r.problems[0], type=kind)
            element.text = "\n".join(r.problems)
        worst = r.worst
        details = [f"worst signal: {worst.signal} |diff| {worst.difference:.3g} (tolerance {worst.tolerance:.3g}) "
                   f"at t={worst.time:g} s" if worst else "worst signal: -"]
        details += [f"{m}: run {_number(d.run)}, reference {_number(d.reference)}, delta {_signed(d.delta)} "
                    f"(tolerance {d.tolerance:.3g})" for m, d in r.metrics.items()]
        details.append(f"collision: {_collision(r)}")
        ET.SubElement(case, "system-out").text = "\n".join(details)
    ET.indent(suites)
    return ET.tostring(suites, encoding="utf-8", xml_declaration=True) + b"\n"


def write_junit(path: str, regression: Regression) -> str:
    """Write :func:`junit_xml` to ``path`` atomically; returns the path."""
    data = junit_xml(regression)

    def write(tmp):
        with open(tmp, "wb") as fh:
            fh.write(data)

    write_atomically(path, write)
    return path


def overlay_plot(result: ScenarioResult, path: str) -> str:
    """Reference against run for a failing scenario: altitude error, beta and its worst signals; written atomically."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    from auv_cosim.closed_loop import SIGNALS

    units = {name: unit for name, unit, _d in SIGNALS}
    shown = ["altitude_error", "beta"]
    for d in sorted(result.deviations, key=lambda d: -d.ratio):
        if len(shown) == 4:
            break
        if not d.within and d.signal not in shown:
            shown.append(d.signal)
    by_signal = {d.signal: d for d in result.deviations}
    run, reference = result.outcome.results, result.reference
    fig = Figure(figsize=(11, 2.4 * len(shown)))
    # fixed margins: constrained layout and legend(loc="best") were 0.8 s of a 1 s plot
    fig.subplots_adjust(left=0.08, right=0.98, bottom=0.35 / len(shown), top=1.0 - 0.45 / len(shown), hspace=0.55)
    for ax, signal in zip(fig.subplots(len(shown), 1, squeeze=False)[:, 0], shown):
        ax.plot(reference["time"], reference[signal], "k--", lw=1.2, label="reference")
        ax.plot(run["time"], run[signal], "-", color="tab:red", lw=1.0, label="run")
        d = by_signal.get(signal)
        if d is not None and not d.within:
            ax.axvline(d.time, color="tab:gray", lw=0.8, ls=":")
            ax.set_title(f"{signal}: |diff| {_number(d.difference)} {units.get(signal, '')} at t={d.time:g} s "
                         f"(tolerance {d.tolerance:.3g})", fontsize=9)
        ax.set(xlabel="t [s]", ylabel=f"{signal} [{units.get(signal, '')}]")
        ax.grid(True, lw=0.3)
        ax.legend(loc="upper right", fontsize=8)
    fig.suptitle(f"{result.scenario}: {result.verdict}, {result.problems[0] if result.problems else ''}"[:150])
    write_atomically(path, lambda tmp: fig.savefig(tmp, format="png", dpi=90))
    return path


def write_summary(path: str, regression: Regression, kind: str = "markdown") -> str:
    """A page for a human (``kind`` "markdown" or "html"): the table, each failing scenario's problems and
    its overlay plot (in ``<stem>_figures/`` next to ``path``).  Written atomically; returns the path."""
    directory = os.path.dirname(os.path.abspath(path))
    figures_name = os.path.splitext(os.path.basename(path))[0] + "_figures"
    figures = {}
    for r in regression.failed:
        if r.reference is not None and r.outcome.results is not None:
            overlay_plot(r, os.path.join(directory, figures_name, f"{r.scenario}.png"))
            figures[r.scenario] = f"{figures_name}/{r.scenario}.png"
    title = f"auv-cosim regress: {summary_line(regression)}"
    facts = [("SSP", regression.ssp_path), ("components replaced", _replaced_text(regression)),
             ("references", regression.reference_directory), ("tolerances", regression.tolerances.describe()),
             ("generated", _dt.datetime.now().replace(microsecond=0).isoformat())]
    rows = table_rows(regression.results)
    if kind == "html":
        text = _html_page(title, facts, rows, regression, figures)
    else:
        text = _markdown_page(title, facts, rows, regression, figures)

    def write(tmp):
        with open(tmp, "w", encoding="utf-8", newline="") as fh:
            fh.write(text)

    write_atomically(path, write)
    return path


def _markdown_page(title, facts, rows, regression, figures) -> str:
    def cell(text):
        return str(text).replace("|", "\\|")

    lines = [f"# {title}", ""] + [f"- {k}: `{v}`" for k, v in facts]
    lines += ["", "| " + " | ".join(cell(h) for h in TABLE_HEADINGS) + " |",
              "|" + "|".join(" --- " for _ in TABLE_HEADINGS) + "|"]
    lines += ["| " + " | ".join(cell(c) for c in row) + " |" for row in rows]
    if regression.failed:
        lines += ["", "## Failing scenarios", ""]
    for r in regression.failed:
        lines += [f"### {r.scenario}: {r.verdict}", ""] + [f"- {cell(p)}" for p in r.problems] + [""]
        if r.scenario in figures:
            lines += [f"![{r.scenario}: reference against run]({figures[r.scenario]})", ""]
    return "\n".join(lines) + "\n"


def _html_page(title, facts, rows, regression, figures) -> str:
    esc = html.escape
    out = ["<!DOCTYPE html>", "<html><head><meta charset=\"utf-8\">", f"<title>{esc(title)}</title>",
           "<style>body{font-family:sans-serif} table{border-collapse:collapse} td,th{border:1px solid #ccc;"
           "padding:2px 6px;text-align:right} td:first-child,td:nth-child(2),td:nth-child(3){text-align:left}"
           " .FAIL,.ERROR{background:#fdd}</style></head><body>", f"<h1>{esc(title)}</h1>", "<ul>"]
    out += [f"<li>{esc(k)}: <code>{esc(v)}</code></li>" for k, v in facts]
    out += ["</ul>", "<table>"]
    out.append("<tr>" + "".join(f"<th>{esc(h)}</th>" for h in TABLE_HEADINGS) + "</tr>")
    for row in rows:
        out.append(f"<tr class=\"{esc(row[1])}\">" + "".join(f"<td>{esc(c)}</td>" for c in row) + "</tr>")
    out.append("</table>")
    if regression.failed:
        out.append("<h2>Failing scenarios</h2>")
    for r in regression.failed:
        out += [f"<h3>{esc(r.scenario)}: {esc(r.verdict)}</h3>", "<ul>"]
        out += [f"<li>{esc(p)}</li>" for p in r.problems] + ["</ul>"]
        if r.scenario in figures:
            out.append(f"<img src=\"{esc(figures[r.scenario])}\" alt=\"{esc(r.scenario)}: reference against run\">")
    out.append("</body></html>")
    return "\n".join(out) + "\n"
