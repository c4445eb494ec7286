"""Parameter sweeps of the closed loop on Dask: grid and Monte Carlo designs, resumable.

A sweep is a list of :class:`RunSpec` (a base scenario plus parameter
overrides ``<component>.<parameter> -> value``; a bare ``<parameter>`` such
as ``u0`` stands for every component that has it), each identified by a hash
of its inputs and of the model that runs them (:func:`run_id`).  :func:`run_one` executes one
run on a worker and never raises: a failing run comes back as a row with its
error string (a collision with the floor included).  :class:`ResultTable`
keeps the Parquet table of summary metrics, rewritten atomically as runs
finish, so an interrupted sweep keeps what it has done and a restart skips
those runs; rows of the same parameters from another model (another SSP,
another library version) are dropped, not taken for done.

Linked design parameters: the estimator's design must match the
controller's (u0, R_c, R_o, A_d, G_d, hydro_scale, docs/CONTRIBUTING), so an
override of ``controller.X`` for one of those also sets ``estimator.X``
unless the design sets ``estimator.X`` itself.
"""

from __future__ import annotations

import contextlib
import functools
import gc
import hashlib
import itertools
import json
import math
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from auv_cosim.atomic import write_atomically
from auv_cosim.parameters import DESIGN_SCHEMA, INTEGER_MAX, INTEGER_MIN, SCHEMAS, coerce

COMPONENTS = ("plant", "estimator", "controller")
#: Design parameters that must agree between estimator and controller.
LINKED_DESIGN = tuple(name for name, *_ in DESIGN_SCHEMA)
#: Plant hydrodynamic coefficients that ``--hydro-uncertainty`` perturbs (D_h of Appendix A).
HYDRO_COEFFICIENTS = ("C_xu", "C_zw", "C_zq", "C_mw", "C_mq")
#: Version of the run-id recipe; bump when what determines a result changes.  2: the model's digest
#: (the SSP's bytes, or the library's sources for the monolithic engine) is part of it.
RUN_ID_VERSION = 2

from .resources import build_dir, scenario_dir  # noqa: E402 - the checkout's or the installed package's files

DEFAULT_SCENARIO_DIR = scenario_dir()
DEFAULT_SSP = build_dir() / "system.ssp"


class SweepError(ValueError):
    """Bad sweep input (parameter name, value, distribution); the CLI turns it into a UserError."""


# --------------------------------------------------------------------------- parameters


def expand_name(name: str) -> list[str]:
    """``"plant.u0"`` -> ``["plant.u0"]``; a bare ``"u0"`` -> the name on every component that has it
    (``["plant.u0", "estimator.u0", "controller.u0"]``), checked against the component schemas."""
    if "." in name:
        split_name(name)
        return [name]
    owners = [c for c in COMPONENTS if name in {n for n, *_ in SCHEMAS[c]}]
    if not owners:
        import difflib

        close = difflib.get_close_matches(name, sorted({n for c in COMPONENTS for n, *_ in SCHEMAS[c]}), n=3)
        hint = f"; did you mean {', '.join(close)}?" if close else ""
        raise SweepError(f"parameter {name!r}: no component has it (a bare name sets every component that has "
                         f"it; else give <component>.<parameter>){hint}")
    return [f"{c}.{name}" for c in owners]


def split_name(name: str) -> tuple[str, str]:
    """``"plant.u0"`` -> ``("plant", "u0")``, checked against the component schemas."""
    component, _, parameter = name.partition(".")
    if component not in SCHEMAS or not parameter:
        raise SweepError(f"parameter {name!r} must be <component>.<parameter> with component one of "
                         f"{', '.join(COMPONENTS)}")
    if parameter not in {n for n, *_ in SCHEMAS[component]}:
        raise SweepError(f"parameter {name!r}: {component} has no parameter {parameter!r}")
    return component, parameter


def parameter_type(name: str) -> type:
    component, parameter = split_name(name)
    return next(t for n, t, *_ in SCHEMAS[component] if n == parameter)


def typed_value(name: str, text):
    """``text`` converted to the schema type of parameter ``name`` (SweepError if it cannot be).

    Refused as ``auv-cosim simulate`` refuses them: a Real that is not finite (``nan``, ``inf``) and an
    Integer outside the FMI range (:func:`auv_cosim.parameters.coerce`).
    """
    component, parameter = split_name(name)
    if parameter_type(name) is int and isinstance(text, str):
        # coerce() takes no text for an Integer (an SSV types its values); a grid's values are text
        try:
            text = int(text.strip())
        except ValueError:
            raise SweepError(f"{component} parameter {parameter}={text!r} is not a valid int") from None
    try:
        value = coerce(component, {parameter: text})[parameter]
    except ValueError as exc:
        raise SweepError(str(exc)) from None
    if isinstance(value, float) and not math.isfinite(value):
        raise SweepError(f"{name}={text!r} is not a finite number")
    return value


def read_ssv(path: Path) -> dict:
    """Flat ``{"component.parameter": value}`` of a scenario SSV (via :func:`auv_cosim.scenarios.read_ssv`)."""
    from auv_cosim.scenarios import read_ssv as read_nested

    try:
        _name, _description, nested = read_nested(str(path))
    except (OSError, ValueError) as exc:
        raise SweepError(f"cannot read scenario {path}: {exc}") from None
    return {f"{c}.{p}": v for c, params in nested.items() for p, v in params.items()}


def scenario_path(scenario: str, scenario_dir: Path | None = None) -> Path:
    """Path of a scenario given by name (``fig07``) or as an .ssv path (a regular file: not a FIFO)."""
    path = Path(scenario)
    if path.suffix == ".ssv" or path.exists():
        candidate = path
    else:
        candidate = Path(scenario_dir or DEFAULT_SCENARIO_DIR) / f"{scenario}.ssv"
    if candidate.exists() and not candidate.is_file():
        raise SweepError(f"scenario {scenario!r}: {candidate} is not a regular file")
    if not candidate.is_file():
        known = sorted(p.stem for p in Path(scenario_dir or DEFAULT_SCENARIO_DIR).glob("*.ssv"))
        raise SweepError(f"scenario {scenario!r} not found (known: {', '.join(known) or 'none'})")
    return candidate


def component_values(base: dict, overrides: dict) -> dict:
    """Per-component parameter dicts: the base scenario, then the overrides, linked design mirrored."""
    merged = dict(base)
    merged.update(overrides)
    for name in LINKED_DESIGN:
        if f"controller.{name}" in overrides and f"estimator.{name}" not in overrides:
            merged[f"estimator.{name}"] = overrides[f"controller.{name}"]
    values = {c: {} for c in COMPONENTS}
    for name, value in merged.items():
        component, parameter = name.split(".", 1)
        values[component][parameter] = value
    return values


# --------------------------------------------------------------------------- designs


def parse_assignment(text: str) -> tuple[list[str], list[str]]:
    """``"plant.u0=1,2"`` -> (["plant.u0"], ["1", "2"]); ``"a+b=..."`` sets both names to each value; a bare
    name (``"u0=1,2"``) every component that has it (:func:`expand_name`)."""
    names, sep, values = text.partition("=")
    if not sep or not names or not values:
        raise SweepError(f"{text!r} is not NAME=VALUE[,VALUE...]")
    name_list = list(dict.fromkeys(full for n in names.split("+") for full in expand_name(n.strip())))
    return name_list, [v.strip() for v in values.split(",")]


def grid_points(assignments: list[str]) -> list[dict]:
    """Cartesian product of ``NAME=v1,v2,...`` assignments, values typed by the schemas."""
    axes = []
    for text in assignments:
        names, values = parse_assignment(text)
        axes.append([{n: typed_value(n, v) for n in names} for v in values])
    points = []
    for combo in itertools.product(*axes):
        point = {}
        for part in combo:
            point.update(part)
        points.append(point)
    return points or [{}]


@dataclass(frozen=True)
class Distribution:
    """A random parameter of a Monte Carlo design."""

    names: tuple  #: parameters that receive the (same) drawn value
    kind: str  #: uniform, normal, choice
    args: tuple

    def draw(self, rng: np.random.Generator):
        if self.kind == "uniform":
            return float(rng.uniform(*self.args))
        if self.kind == "normal":
            return float(rng.normal(*self.args))
        if self.kind == "integers":
            return int(rng.integers(self.args[0], self.args[1] + 1))
        return self.args[int(rng.integers(len(self.args)))]


def parse_distribution(kind: str, text: str) -> Distribution:
    """``uniform NAME=lo,hi``, ``normal NAME=mean,std``, ``integers NAME=lo,hi``, ``choice NAME=a,b,...``."""
    names, values = parse_assignment(text)
    if kind == "choice":
        return Distribution(tuple(names), kind, tuple(typed_value(names[0], v) for v in values))
    if len(values) != 2:
        raise SweepError(f"--{kind} {text!r}: expected two numbers")
    try:
        a, b = (float(v) for v in values)
    except ValueError:
        raise SweepError(f"--{kind} {text!r}: {values} are not numbers") from None
    if not (math.isfinite(a) and math.isfinite(b)):
        raise SweepError(f"--{kind} {text!r}: both numbers must be finite")
    if kind == "uniform" and not a < b:
        raise SweepError(f"--uniform {text!r}: low {a} must be < high {b}")
    if kind == "normal" and not b >= 0.0:
        raise SweepError(f"--normal {text!r}: standard deviation {b} must be >= 0")
    if kind == "integers":
        if a != int(a) or b != int(b) or a > b:
            raise SweepError(f"--integers {text!r}: expected integers lo <= hi")
        a, b = int(a), int(b)
        if not (INTEGER_MIN <= a and b <= INTEGER_MAX):
            raise SweepError(f"--integers {text!r}: the bounds must be in the FMI Integer range "
                             f"[{INTEGER_MIN}, {INTEGER_MAX}]")
    for name in names:
        expected = (int, float) if kind == "integers" else (float,)
        if parameter_type(name) not in expected:
            raise SweepError(f"--{kind} {text!r}: {name} is a {parameter_type(name).__name__} parameter")
    return Distribution(tuple(names), kind, (a, b))


def monte_carlo_samples(n: int, seed: int, distributions: list[Distribution], hydro_uncertainty: float,
                        base: dict) -> list[dict]:
    """``n`` parameter draws; sample i depends only on (seed, i), so growing n keeps earlier samples.

    ``hydro_uncertainty`` = a multiplies each plant coefficient of
    :data:`HYDRO_COEFFICIENTS` by an independent factor uniform in [1-a, 1+a]
    (the controller's and estimator's model stay nominal).
    """
    if n < 1:
        raise SweepError(f"--monte-carlo {n}: must be >= 1")
    if not 0 <= seed < 2**63:
        raise SweepError(f"--seed {seed}: must be an integer in [0, 2**63)")
    if not (0.0 <= hydro_uncertainty < 1.0):
        raise SweepError(f"--hydro-uncertainty {hydro_uncertainty}: must be in [0, 1)")
    defaults = {name: default for name, _t, default, *_ in SCHEMAS["plant"]}
    samples = []
    for i in range(n):
        rng = np.random.default_rng([seed, i])
        sample = {}
        if hydro_uncertainty > 0.0:
            for coefficient in HYDRO_COEFFICIENTS:
                nominal = base.get(f"plant.{coefficient}", defaults[coefficient])
                factor = rng.uniform(1.0 - hydro_uncertainty, 1.0 + hydro_uncertainty)
                sample[f"plant.{coefficient}"] = float(nominal * factor)
        for dist in distributions:
            value = dist.draw(rng)
            for name in dist.names:
                sample[name] = value
        samples.append(sample)
    return samples


# --------------------------------------------------------------------------- runs


@dataclass(frozen=True)
class RunSpec:
    """One run of a sweep: everything a worker needs, picklable."""

    run_id: str
    scenario: str  #: scenario name
    scenario_file: str  #: its .ssv path
    overrides: dict  #: "component.parameter" -> typed value
    stop_time: float = 100.0
    step: float = 0.05
    monolithic: bool = False
    ssp_path: str = str(DEFAULT_SSP)
    trajectory_dir: str | None = None
    sample: int = -1  #: Monte Carlo index, -1 for a pure grid point
    base: dict = field(default_factory=dict)  #: the scenario's own values (read once by the client)
    model: str = ""  #: the first 16 hex digits of :func:`model_digest` (a row's ``model_sha256``)


def run_id(scenario: str, scenario_text: bytes, overrides: dict, stop_time: float, step: float,
           monolithic: bool, model_sha256: str = "") -> str:
    """The key of a finished run in the results table (16 hex digits of a SHA-256).

    Hashed: the recipe's version, the scenario's name and the bytes of its
    SSV file, the overrides (``repr`` of each typed value), the stop time and
    the step, the engine (co-simulation or monolithic) and ``model_sha256``,
    the digest of the model that runs it (:func:`model_digest`: the SSP's
    bytes, or the library's sources for the monolithic engine).  Not hashed:
    anything outside those files (the installed numpy, scipy, fmpy, the
    machine), so a run repeated in another environment counts as done.
    """
    key = {
        "version": RUN_ID_VERSION,
        "scenario": scenario,
        "scenario_sha256": hashlib.sha256(scenario_text).hexdigest(),
        "overrides": {k: repr(v) for k, v in sorted(overrides.items())},
        "stop_time": repr(float(stop_time)),
        "step": repr(float(step)),
        "engine": "monolithic" if monolithic else "cosim",
        "model_sha256": model_sha256,
    }
    return hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:16]


def model_digest(ssp_path, monolithic: bool) -> str:
    """SHA-256 (hex) of what computes a sweep's runs: the SSP's bytes for the co-simulation (every file,
    by relative path, of an extracted SSP directory), the ``auv_cosim`` sources for the monolithic engine
    (the library the in-process run steps)."""
    digest = hashlib.sha256()
    if monolithic:
        import auv_cosim

        root = Path(auv_cosim.__file__).parent
        files = sorted(root.rglob("*.py"))
    else:
        root = Path(ssp_path)
        if not root.exists():
            raise SweepError(f"{root} not found: run 'auv-cosim build' first, or use --monolithic")
        if root.is_file():  # an archive: the SHA-256 of its bytes
            with open(root, "rb") as handle:
                for chunk in iter(lambda: handle.read(1 << 20), b""):
                    digest.update(chunk)
            return digest.hexdigest()
        files = sorted(p for p in root.rglob("*") if p.is_file())
    for path in files:  # a directory: every file's relative path and bytes
        digest.update(path.relative_to(root).as_posix().encode() + b"\0" + path.read_bytes() + b"\0")
    return digest.hexdigest()


def make_specs(scenario: str, points: list[dict], stop_time: float, step: float, monolithic: bool,
               ssp_path: str | Path = DEFAULT_SSP, trajectory_dir: str | Path | None = None,
               scenario_dir: Path | None = None, samples: list[dict] | None = None) -> list[RunSpec]:
    """Specs of the grid points crossed with the Monte Carlo samples (common samples for every point)."""
    path = scenario_path(scenario, scenario_dir)
    text = path.read_bytes()
    base = read_ssv(path)
    for name, value in base.items():  # the scenario's own values pass the checks a run would apply
        typed_value(name, value)
    name = path.stem
    model = model_digest(ssp_path, monolithic)
    specs, seen = [], set()
    sample_list = list(enumerate(samples)) if samples else [(-1, {})]
    for point in points:
        for index, sample in sample_list:
            overrides = dict(sample)
            overrides.update(point)  # an explicit grid value wins over a drawn one
            rid = run_id(name, text, overrides, stop_time, step, monolithic, model)
            if rid in seen:
                continue
            seen.add(rid)
            specs.append(RunSpec(rid, name, str(path), overrides, float(stop_time), float(step), bool(monolithic),
                                 str(ssp_path), None if trajectory_dir is None else str(trajectory_dir), index,
                                 base, model[:16]))
    return specs


def speed_warning(specs: list[RunSpec]) -> str | None:
    """One line when runs of the sweep have plant, estimator and controller disagree on u0, else None
    (a grid over ``plant.u0`` alone varies only the initial speed: the speed loop holds controller.u0)."""
    from .master import speed_disagreement

    defaults = {c: next(d for n, _t, d, *_ in SCHEMAS[c] if n == "u0") for c in COMPONENTS}
    found = [m for m in (speed_disagreement(component_values(s.base, s.overrides), defaults) for s in specs) if m]
    if not found:
        return None
    return f"{len(found)} of {len(specs)} runs: {found[0]}"


def summary_metrics(results: dict) -> dict:
    """The scalar metrics of :func:`auv_cosim.metrics.run_metrics` for one run's results.

    With the controller's NMPC columns (auv_cosim.closed_loop.SIGNALS) also ``nmpc_fallbacks`` (steps that
    fell back to the LQ law) and ``solve_time_p99`` / ``solve_time_max`` (s, over the steps after t = 0).
    """
    from auv_cosim.metrics import run_metrics

    row = {k: _scalar(v) for k, v in dict(run_metrics(results)).items() if _is_scalar(v)}
    if "nmpc_fallbacks" in results and "solve_time" in results and len(results["solve_time"]) > 1:
        solve = np.asarray(results["solve_time"], dtype=float)[1:]
        row["nmpc_fallbacks"] = float(results["nmpc_fallbacks"][-1])
        row["solve_time_p99"] = float(np.percentile(solve, 99))
        row["solve_time_max"] = float(np.max(solve))
    return row


def _is_scalar(v) -> bool:
    return isinstance(v, (int, float, str, bool, np.integer, np.floating, np.bool_))


def _scalar(v):
    return v.item() if isinstance(v, np.generic) else v


def simulate(spec: RunSpec) -> dict:
    """Results ``{"time": array, signal: array}`` of one run, co-simulated or monolithic."""
    values = component_values(spec.base, spec.overrides)
    if spec.monolithic:
        from auv_cosim.closed_loop import run_reference

        return run_reference(values["plant"], values["estimator"], values["controller"], spec.stop_time, spec.step)
    from .master import run_ssp  # the co-simulation master (orchestrator/master.py)

    # Every schema parameter is given explicitly, so the SSP's bound default
    # scenario cannot leak into a run of another base scenario: the FMUs get
    # exactly the values the monolithic run builds its components from.
    start_values = [(f"{c}.{p}", v) for c in COMPONENTS for p, v in coerce(c, values[c]).items()]
    from .ssp_files import reported_as

    directory = _extracted_fmus().ssp(spec.ssp_path)
    with reported_as(spec.ssp_path, directory):  # a failed row names the user's SSP, not the unzipped copy
        result = run_ssp(directory, start_values=start_values, stop_time=spec.stop_time, step_size=spec.step,
                         progress=False, extracted=_extracted_fmus())
    return {name: np.asarray(column) for name, column in result.items()}


@functools.cache
def _extracted_fmus():
    """Per worker process: the one ExtractedFmus its runs share (SSP and FMUs unzipped once, libraries kept loaded)."""
    from .master import ExtractedFmus

    return ExtractedFmus(keep_loaded=True)


def run_one(spec: RunSpec) -> dict:
    """Execute one run; returns its table row.  Never raises: a failure is a row with ``error``."""
    started, cpu_started = time.perf_counter(), time.process_time()
    row = _row_of(spec)
    row["pid"] = os.getpid()
    try:
        results = simulate(spec)
        row.update(summary_metrics(results))
        if spec.trajectory_dir:
            row["trajectory"] = write_trajectory(Path(spec.trajectory_dir) / f"{spec.run_id}.parquet", results)
        row["status"], row["error"] = "ok", ""
    except Exception as exc:  # noqa: BLE001 - a failing run is data, the sweep goes on
        row["status"], row["error"] = "failed", f"{type(exc).__name__}: {exc}"
    row["wall_time_s"] = time.perf_counter() - started
    row["cpu_time_s"] = time.process_time() - cpu_started  # the work, whatever else shares the machine
    row["finished_at"] = time.time()
    return row


def write_trajectory(path: Path, results: dict) -> str:
    """One run's trajectory as Parquet (columns time and the signals), written atomically."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    path.parent.mkdir(parents=True, exist_ok=True)
    table = pa.table({k: np.asarray(v, dtype=float) for k, v in results.items() if np.ndim(v) == 1})
    write_atomically(path, lambda tmp: pq.write_table(table, tmp))
    return str(path)


# --------------------------------------------------------------------------- table


class ResultTable:
    """Parquet table of run rows, rewritten atomically (temp file + os.replace) as rows are added.

    A Parquet file cannot be appended to in place, so the whole table is
    rewritten; :meth:`add` does so at most every ``flush_interval_s`` (and
    :func:`run_sweep` flushes at the end, also when interrupted), which keeps
    big sweeps from spending their time rewriting the table.
    """

    def __init__(self, path: str | Path, flush_interval_s: float = 1.0):
        # pyarrow is imported here, before the runs: imported at the first flush it took CPU from the workers
        # while the runs were going (2 workers and this process on 2 cores).  Not pandas: see rows_table.
        import pyarrow.json  # noqa: F401
        import pyarrow.parquet  # noqa: F401

        self.path = Path(path)
        self.flush_interval_s = flush_interval_s
        self._last_flush = -math.inf
        self._dirty = False
        self._by_id: dict[str, dict] = {}  # run_id -> row, in the order written
        if self.path.exists():
            import pyarrow.parquet as pq

            try:
                self._by_id = {r["run_id"]: r for r in pq.read_table(self.path).to_pylist()}
            except Exception as exc:  # noqa: BLE001
                raise SweepError(f"cannot read results table {self.path}: {exc}") from None

    @property
    def rows(self) -> list[dict]:
        """The table's rows, one per run id, a run added again last."""
        return list(self._by_id.values())

    def done_ids(self, retry_failed: bool = False) -> set:
        return {i for i, r in self._by_id.items() if not (retry_failed and r.get("status") != "ok")}

    def drop_stale(self, specs: list[RunSpec]) -> int:
        """Remove the rows of the same runs as ``specs`` (scenario, parameters, horizon, engine) that another
        model or another version of the scenario's file computed (another run id); returns how many.

        A row is a run's result only for the model that computed it: one of another ``--ssp`` (or an older
        library, or a table written before run ids held the model) is stale, not done.
        """
        wanted = {_point_key(_row_of(s)): s.run_id for s in specs}
        stale = [i for i, r in self._by_id.items() if wanted.get(_point_key(r), i) != i]
        for i in stale:
            del self._by_id[i]
        if stale:
            self._dirty = True
        return len(stale)

    def add(self, row: dict) -> None:
        self._by_id.pop(row["run_id"], None)  # a retried run replaces its row and moves to the end
        self._by_id[row["run_id"]] = row
        self._dirty = True
        if time.monotonic() - self._last_flush >= self.flush_interval_s:
            self.flush()

    def flush(self) -> None:
        """Write the table now (if anything changed since the last write)."""
        import pyarrow.parquet as pq

        if not self._dirty:
            return
        self.path.parent.mkdir(parents=True, exist_ok=True)
        table = rows_table(self.rows)
        write_atomically(self.path, lambda tmp: pq.write_table(table, tmp))
        self._dirty = False
        self._last_flush = time.monotonic()

    def frame(self):
        """The rows as a pandas DataFrame, the columns and missing values as the file has them."""
        return rows_table(self.rows).to_pandas()


def rows_table(rows: list[dict]):
    """``rows`` as a pyarrow Table: the union of their columns in first-seen order, a column's type
    inferred from all its values (an integer column with a float becomes float64), a missing value or
    NaN stored as null (as pandas' ``to_parquet`` does).

    Parsed by pyarrow's JSON reader from one line of JSON per row: pyarrow's conversion of Python
    values imports pandas when it is installed, 0.45 s of every sweep command (of 7 s for 1,000 runs on
    the native FMUs).  Rows JSON cannot hold as they are (an infinite metric, a column of strings and
    numbers) go through that conversion instead.
    """
    import json

    import pyarrow as pa
    import pyarrow.json

    def plain(value):
        if isinstance(value, np.generic):
            value = value.item()
        return None if isinstance(value, float) and value != value else value

    if not rows:
        return pa.table({})
    try:
        text = "\n".join(json.dumps({k: plain(v) for k, v in row.items()}, allow_nan=False) for row in rows)
        data = text.encode()
        options = pyarrow.json.ReadOptions(block_size=len(data) + 1)  # one block: types inferred from every row
        return pyarrow.json.read_json(pa.BufferReader(data), read_options=options)
    except (TypeError, ValueError, pa.ArrowException):
        names = list(dict.fromkeys(name for row in rows for name in row))
        return pa.table({name: pa.array([row.get(name) for row in rows], from_pandas=True) for name in names})


# --------------------------------------------------------------------------- execution


def run_sweep(specs: list[RunSpec], table: ResultTable, workers: int | None = None, scheduler: str | None = None,
              serial: bool = False, progress: bool = True, retry_failed: bool = False,
              start_method: str | None = None, runs_per_task: int | None = None) -> dict:
    """Run the specs not yet in ``table`` and add their rows as they finish.

    ``serial`` runs in this process (no Dask); else on ``scheduler`` (an
    existing Dask cluster) or an embedded ``LocalCluster`` with ``workers``
    processes (one per core by default), one thread each, started by
    ``start_method`` (default :func:`worker_start_method`).  On Dask, each
    task executes ``runs_per_task`` runs one after another (default
    :func:`default_runs_per_task`); their rows are recorded when the task ends.
    Rows of the same runs computed by another model are dropped first
    (:meth:`ResultTable.drop_stale`, counted as ``stale``).
    Returns counts: total, skipped, ok, failed, stale, the wall time (s) and its
    split: ``startup_s`` (cluster start and :func:`warm_up` of every worker,
    or of this process when serial), ``execute_s`` (the runs themselves, to
    the last row recorded) and ``shutdown_s`` (closing the cluster, the
    table's last write).
    """
    stale = table.drop_stale(specs)
    done = table.done_ids(retry_failed)
    todo = [s for s in specs if s.run_id not in done]
    counts = {"total": len(specs), "skipped": len(specs) - len(todo), "ok": 0, "failed": 0, "stale": stale}
    started = time.perf_counter()
    bar = _progress(len(todo), progress)

    def record(row):
        table.add(row)
        counts["ok" if row["status"] == "ok" else "failed"] += 1
        bar.update(1)
        bar.set_postfix(failed=counts["failed"], refresh=False)

    timing = {}
    try:
        with _temporary_root():
            _execute(todo, record, serial, workers, scheduler, timing, start_method, runs_per_task)
    finally:
        table.flush()
        bar.close()
    ended = time.perf_counter()
    counts["wall_time_s"] = ended - started
    execute_started = timing.get("execute_started", ended)
    execute_ended = timing.get("execute_ended", ended)  # the last row recorded, before the cluster shuts down
    counts["startup_s"], counts["execute_s"] = execute_started - started, execute_ended - execute_started
    counts["shutdown_s"] = ended - execute_ended
    return counts


def _execute(todo, record, serial, workers, scheduler, timing, start_method, runs_per_task) -> None:
    """The runs of :func:`run_sweep`: in this process (``serial``) or on Dask."""
    if not todo:
        return
    if serial:
        warm_up(todo[0])
        with long_lived_objects_frozen():
            timing["execute_started"] = time.perf_counter()
            for spec in todo:
                record(run_one(spec))
            timing["execute_ended"] = time.perf_counter()
    else:
        _run_on_dask(todo, record, workers, scheduler, timing, start_method, runs_per_task)


@contextlib.contextmanager
def _temporary_root():
    """Inside, the FMUs that this process and its Dask workers unzip go below one temporary directory,
    removed at the end: a worker leaves through ``os._exit`` (no ``atexit``), and a sweep left 5 MB of
    unzipped FMUs per worker in ``$TMPDIR``.  A root set by the caller is kept as it is."""
    import shutil
    import tempfile

    from .master import TEMPORARY_ROOT_VARIABLE

    if os.environ.get(TEMPORARY_ROOT_VARIABLE):
        yield
        return
    root = tempfile.mkdtemp(prefix="auv_cosim_sweep_")
    os.environ[TEMPORARY_ROOT_VARIABLE] = root
    try:
        yield
    finally:
        os.environ.pop(TEMPORARY_ROOT_VARIABLE, None)
        shutil.rmtree(root, ignore_errors=True)


def warm_up(spec: RunSpec) -> None:
    """Load what a run needs once per process, so the first run of each worker does not pay it.

    Imports for the monolithic run; for the co-simulation a one-step run of
    the SSP, which also loads the FMUs' bundled library and unpacks the SSP.
    """
    import auv_cosim.closed_loop  # noqa: F401 - scipy and the designs' modules
    import auv_cosim.metrics  # noqa: F401

    if not spec.monolithic:
        from .master import run_ssp

        try:  # with the FMUs unpacked once for the runs to come (and their compiled kernels loaded)
            run_ssp(_extracted_fmus().ssp(spec.ssp_path), stop_time=spec.step, step_size=spec.step, progress=False,
                    extracted=_extracted_fmus())
        except Exception:  # noqa: BLE001 - a broken SSP shows up in the runs' rows, with their errors
            pass


@contextlib.contextmanager
def long_lived_objects_frozen():
    """Collect once, then keep every object alive now out of the cyclic garbage collector until the end.

    Entered in the sweep's own process after :func:`warm_up`: the imports and
    the loaded FMUs are about 200,000 tracked objects, which every full
    collection traverses (0.1 s each, about one per 16 runs of fig07), and in a
    forked worker that traversal writes to each page inherited from this
    process (copy-on-write); Python's documentation recommends ``gc.freeze``
    before ``fork`` for that reason.  The runs' own objects are collected as
    before; on leaving, ``gc.unfreeze`` gives the frozen objects back to the
    collector (a notebook running many sweeps leaks nothing).  Remote workers
    (``--scheduler``) are left alone.
    """
    gc.collect()
    gc.freeze()
    try:
        yield
    finally:
        gc.unfreeze()


def _run_on_dask(todo, record, workers, scheduler, timing, start_method=None, runs_per_task=None):
    from distributed import Client

    if scheduler:
        try:
            client = Client(scheduler, timeout=30)
        except (OSError, ValueError, TypeError, TimeoutError) as exc:
            detail = str(exc).strip().splitlines()
            raise SweepError(f"--scheduler {scheduler!r}: cannot connect: {detail[0] if detail else type(exc).__name__}"
                             " (an address such as tcp://127.0.0.1:8786, see `auv-cosim cluster`)") from None
        _submit_and_collect(client, todo, record, timing, runs_per_task)
        return
    with local_cluster(workers, start_method, warm=todo[0]) as cluster:
        _submit_and_collect(Client(cluster), todo, record, timing, runs_per_task)


#: Macro steps one Dask task may hold (see :func:`default_runs_per_task`): ten headline runs
#: (2,000 steps each), about 1 s of co-simulation on one core of the benchmark machine.
TASK_STEPS = 20_000

#: The same for an SSP whose FMUs are all compiled (no pythonfmu FMU, e.g. ``system-native.ssp``): a
#: macro step there is about 5 us against 50-70 us, so 100 headline runs are again about 1 s.  With ten
#: runs per task (TASK_STEPS) a 1,000-run native sweep spent 6.0-6.3 s in its runs against 4.8-5.0 s
#: with 100, on 2 workers (docs/benchmarks.md): Dask's cost per task was as much as two runs.
COMPILED_TASK_STEPS = 200_000


def default_runs_per_task(n_runs: int, n_threads: int, steps_per_run: int, task_steps: int = TASK_STEPS) -> int:
    """Runs per Dask task: enough to amortise Dask's cost per task, few enough to balance the workers.

    Each task costs the scheduler, the worker and the client a handful of
    messages (submit, compute, finished, fetch the row, release): 5-10 ms of
    CPU per task measured with 2 workers on 2 cores, on the same cores as the
    runs, against 0.1 s for a run of ``fig07``.  16 such runs on 2 workers,
    alternating with serial sweeps, 6 rounds: 1.73x faster than serial with
    one run per task, 1.83x with two, 1.89x with four (docs/benchmarks.md).
    So a task holds ``ceil(n_runs / (2 n_threads))`` runs (each worker
    thread still gets two tasks or more, which keeps them balanced when the
    runs differ in length), but at most ``task_steps`` macro steps (a
    task is the unit of progress: its rows arrive, and survive a Ctrl-C,
    when it ends; :data:`TASK_STEPS`, or :data:`COMPILED_TASK_STEPS` for
    compiled FMUs), and at least one run.
    """
    share = math.ceil(n_runs / (2 * max(1, n_threads)))
    return max(1, min(share, task_steps // max(1, steps_per_run)))


def compiled_fmus_only(spec: RunSpec) -> bool:
    """True when ``spec`` is a co-simulation whose SSP holds no pythonfmu FMU (each is compiled code):
    :func:`default_runs_per_task` then packs :data:`COMPILED_TASK_STEPS` macro steps in a task.  False
    for a monolithic run, and for an SSP that cannot be read (its runs report why)."""
    if spec.monolithic:
        return False
    from .master import is_python_fmu, read_ssd
    from .ssp_files import reported_as

    try:
        extracted = _extracted_fmus()
        directory = extracted.ssp(spec.ssp_path)
        with reported_as(spec.ssp_path, directory):
            system = read_ssd(directory)
            descriptions = [extracted.get(system.fmu_path(c))[0] for c in system.components]
    except Exception:  # noqa: BLE001 - a broken SSP shows up in the runs' rows, with their errors
        return False
    return not any(is_python_fmu(md) for md in descriptions)


def run_batch(specs: list[RunSpec]) -> list[dict]:
    """:func:`run_one` of each spec in turn, in this process: one Dask task of a sweep."""
    return [run_one(spec) for spec in specs]


@contextlib.contextmanager
def local_cluster(workers: int | None = None, start_method: str | None = None, warm: RunSpec | None = None,
                  **options):
    """The embedded ``distributed.LocalCluster`` of sweeps, closed on leaving the ``with`` block.

    ``workers`` processes (default one per core), one thread each, started by
    ``start_method`` (default :func:`worker_start_method`), with the
    housekeeping of :data:`QUIET_CLUSTER`.  Forked workers start from this
    process after :func:`warm_up` of ``warm`` (when given), inside
    :func:`long_lived_objects_frozen`.  ``options``: more LocalCluster
    arguments (``host``, ``scheduler_port``).
    """
    import logging

    import dask
    from distributed import LocalCluster

    start_method = start_method or worker_start_method()
    if start_method == "fork" and warm is not None:
        warm_up(warm)  # here, once: the forked workers inherit the imports, the FMUs and the kernels
    frozen = long_lived_objects_frozen() if start_method == "fork" else contextlib.nullcontext()
    # On while the cluster lives: a nanny reads the settings again when it restarts a worker.  The workers'
    # scratch space goes below the sweep's temporary root (removed at its end), not into $TMPDIR for good.
    from .master import TEMPORARY_ROOT_VARIABLE

    scratch = {"temporary-directory": os.environ[TEMPORARY_ROOT_VARIABLE]} if os.environ.get(
        TEMPORARY_ROOT_VARIABLE) else {}
    with frozen, dask.config.set({"distributed.worker.multiprocessing-method": start_method, **QUIET_CLUSTER,
                                  **scratch}):
        # CRITICAL: the workers' heartbeat complaints while the cluster shuts down are noise; a
        # failing run is reported through its row, not the log.
        cluster = LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1, processes=True,
                               dashboard_address=None, silence_logs=logging.CRITICAL, **options)
        try:
            yield cluster
        finally:
            cluster.close()


#: Dask settings of the embedded LocalCluster: its housekeeping, down to what a sweep of CPU-bound runs
#: needs.  The workers' statistical profiler samples the running task every 10 ms (it takes the GIL from the
#: run) for a dashboard this cluster does not start, and so does the system monitor; the event-loop tick
#: only warns of a blocked loop; a run needs a few MB, so the nannies' memory check can be slower.  Measured
#: with 2 workers on 2 cores (16 runs of fig07): the runs 8 % faster, 1.46-1.58 s against 1.60-1.71 s
#: (docs/benchmarks.md).  A cluster given by ``--scheduler`` keeps its own settings.
QUIET_CLUSTER = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.system-monitor.interval": "5s",
    "distributed.admin.tick.interval": "200ms",
    "distributed.worker.memory.monitor-interval": "1s",
}


def worker_start_method() -> str:
    """How the embedded LocalCluster starts its workers by default: ``fork`` on Linux, else Dask's setting.

    Dask's default, ``spawn``, starts each worker as a new interpreter that
    imports distributed, numpy, scipy and fmpy again and loads
    the FMUs and their compiled kernels: a 16-run sweep's start-up is
    2.2-2.3 s that way against 1.6 s forked, on two cores (2.4-4 s for the
    cluster alone while the designs imported python-control).  Forked from
    this process after :func:`warm_up`, a worker has all of that and the
    cluster starts in about 0.2 s (docs/benchmarks.md).  macOS and Windows
    cannot fork safely, so there Dask's
    ``distributed.worker.multiprocessing-method`` holds; ``auv-cosim sweep
    --worker-start`` chooses explicitly.
    """
    import dask

    return "fork" if sys.platform.startswith("linux") else dask.config.get("distributed.worker.multiprocessing-method")


def _submit_and_collect(client, todo, record, timing, runs_per_task=None):
    from distributed import as_completed

    try:
        client.run(warm_up, todo[0])  # on every worker, in parallel
        timing["execute_started"] = time.perf_counter()
        if runs_per_task is None:
            steps = max(round(s.stop_time / s.step) for s in todo)
            task_steps = COMPILED_TASK_STEPS if compiled_fmus_only(todo[0]) else TASK_STEPS
            runs_per_task = default_runs_per_task(len(todo), sum(client.nthreads().values()), steps, task_steps)
        by_key = {}
        futures = []
        for first in range(0, len(todo), runs_per_task):
            batch = todo[first:first + runs_per_task]
            future = client.submit(run_batch, batch, key=f"runs-{batch[0].run_id}-{len(batch)}", pure=False,
                                   retries=0)
            by_key[future.key] = batch
            futures.append(future)
        for future in as_completed(futures):
            batch = by_key[future.key]
            try:
                rows = future.result()
            except Exception as exc:  # noqa: BLE001 - e.g. a worker died: record its runs as failed, go on
                rows = [_failed_row(spec, exc) for spec in batch]
            for row in rows:
                record(row)
            future.release()
        timing["execute_ended"] = time.perf_counter()
    finally:
        client.close()


def _row_of(spec: RunSpec) -> dict:
    """What a run's row says about the run itself (its id, scenario, engine, model, horizon, parameters)."""
    row = {"run_id": spec.run_id, "scenario": spec.scenario, "engine": "monolithic" if spec.monolithic else "cosim",
           "model_sha256": spec.model, "ssp": "" if spec.monolithic else spec.ssp_path,
           "stop_time": spec.stop_time, "step": spec.step, "sample": spec.sample,
           "parameters": json.dumps(spec.overrides, sort_keys=True)}
    row.update({f"param:{k}": v for k, v in spec.overrides.items()})
    return row


def _point_key(row: dict) -> tuple:
    """What a row's run was, without the model that computed it: scenario, parameters, horizon, engine."""
    return (row.get("scenario"), row.get("parameters"), float(row.get("stop_time", math.nan)),
            float(row.get("step", math.nan)), row.get("engine"))


def _failed_row(spec: RunSpec, exc: BaseException) -> dict:
    """The row of a run whose task failed outside :func:`run_one` (its worker died, say)."""
    row = _row_of(spec)
    row.update({"status": "failed", "error": f"{type(exc).__name__}: {exc}", "finished_at": time.time()})
    return row


def _progress(total: int, enabled: bool):
    from tqdm import tqdm

    return tqdm(total=total, desc="sweep", unit="run", disable=not enabled or total == 0, dynamic_ncols=True)


# --------------------------------------------------------------------------- plot


def plot_distributions(frame, path: str | Path, metric: str = "max_abs_altitude_error", by: list[str] | None = None,
                       title: str | None = None) -> Path:
    """Box plot (with the points over it) of ``metric`` grouped by the parameter columns ``by``.

    By default the groups are the grid parameters: the ``param:`` columns
    that take few distinct values (not the Monte Carlo draws).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = frame[frame["status"] == "ok"] if "status" in frame else frame
    if metric not in ok:
        raise SweepError(f"--plot-metric {metric!r} is not a column of the table "
                         f"(metrics: {', '.join(c for c in ok.columns if _is_metric(ok, c))})")
    if by is None:
        by = [c for c in ok.columns if c.startswith("param:") and 1 < ok[c].nunique() <= 12
              and ok[c].nunique() < max(2, len(ok))]
        # a bare name's columns (u0 on plant, estimator, controller) hold the same values: group by the first
        by = [c for i, c in enumerate(by) if not any(ok[c].equals(ok[b]) for b in by[:i])]
    else:
        by = [_parameter_column(ok, c) for c in by]
        missing = [c for c in by if c not in ok]
        if missing:
            raise SweepError(f"--plot-by {', '.join(m[6:] for m in missing)}: not a swept parameter")
    groups = list(ok.groupby(by, sort=True)) if by else [("all runs", ok)]
    labels, data = [], []
    for key, group in groups:
        key = key if isinstance(key, tuple) else (key,)
        labels.append("\n".join(f"{b[6:]} =\n{k}" for b, k in zip(by, key)) if by else "all runs")
        data.append(group[metric].to_numpy(dtype=float))
    fig, ax = plt.subplots(figsize=(max(5.0, 2.4 * len(data)), 4.6))
    ax.boxplot(data, showfliers=False)
    ax.set_xticks(range(1, len(labels) + 1), labels)
    rng = np.random.default_rng(0)
    for i, values in enumerate(data, start=1):
        ax.plot(i + rng.uniform(-0.12, 0.12, len(values)), values, ".", alpha=0.5, color="tab:blue")
    try:
        from auv_cosim.metrics import METRIC_UNITS

        unit = METRIC_UNITS.get(metric, "")
    except ImportError:
        unit = ""
    ax.set_ylabel(f"{metric} ({unit})" if unit else metric)
    failed = int((frame["status"] != "ok").sum()) if "status" in frame else 0
    ax.set_title(title or f"{metric}: {len(ok)} runs" + (f" ({failed} failed, not shown)" if failed else ""))
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomically(path, lambda tmp: fig.savefig(tmp))
    plt.close(fig)
    return path


def _parameter_column(frame, name: str) -> str:
    """The ``param:`` column of ``--plot-by NAME``: ``param:NAME``, or for a bare name the first component's
    column that the table has (``u0`` -> ``param:plant.u0``)."""
    column = name if name.startswith("param:") else f"param:{name}"
    if column in frame or "." in name:
        return column
    return next((f"param:{c}.{name}" for c in COMPONENTS if f"param:{c}.{name}" in frame), column)


def _is_metric(frame, column: str) -> bool:
    return (not column.startswith("param:") and column not in ("run_id", "sample", "stop_time", "step", "pid",
                                                                 "wall_time_s", "cpu_time_s", "finished_at")
            and frame[column].dtype.kind == "f")


