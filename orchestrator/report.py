"""The scenario-matrix report: run every scenario, compute its metrics, check the paper's claims.

``auv-cosim report`` (or ``python -m orchestrator.report``) runs all
``ssp/scenarios/*.ssv`` in parallel (``concurrent.futures.ProcessPoolExecutor``),
computes :func:`auv_cosim.metrics.run_metrics` for each, checks each claim
of Sections 5.2 and 6.2 / Appendix C against those numbers and writes
``build/report/``: ``index.md`` (the page), ``metrics.csv``, one eight-chart
figure per scenario in ``figures/`` (:func:`orchestrator.plotting.plot_run`) and, when :mod:`auv_cosim.design_curves`
is available, the Figure 2 / Figure 6 controller-magnitude families.

The same module stores and checks the regression references
``tests/reference/<scenario>_ref.csv`` + ``_ref.opt`` (FMI cross-check layout):
``python -m orchestrator.report --regenerate-references`` rewrites them.

Every verdict threshold is stated on the page next to the numbers; a claim
that does not hold is reported as such, never re-tuned.
"""

from __future__ import annotations

import argparse
import csv
import datetime as _dt
import io
import math
import os
import statistics
import sys
import tempfile
import textwrap
import time as _time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from auv_cosim.atomic import write_atomically
from auv_cosim.metrics import DEFAULT_BAND, METRIC_UNITS, run_metrics
from auv_cosim.scenarios import DEFAULT_DIRECTORY, load_scenarios

from .resources import build_dir, reference_dir

DEFAULT_OUTPUT = str(build_dir() / "report")  # the checkout's build/report, or ./build/report when installed
REFERENCE_DIRECTORY = str(reference_dir())  # tests/reference of the checkout (orchestrator/resources.py)

#: Default run settings (CONTRIBUTING-HELPERS: not in the SSV files).
DEFAULT_STOP_TIME = 100.0
DEFAULT_STEP = 0.05

#: Stored references: one row every REFERENCE_INTERVAL s, these columns, compared at REFERENCE_RELTOL.
REFERENCE_INTERVAL = 0.5
REFERENCE_RELTOL = 1e-6
REFERENCE_COLUMNS = ("x_c", "z_c", "altitude_error", "beta", "nu", "u", "w", "q", "theta_c",
                     "w_hat", "q_hat", "theta_hat", "k_hat", "f_hat")

#: (linear estimator, EKF) figure pairs with identical plant and controller parameters.
PAIRS = (("fig03", "fig07"), ("fig04", "fig08"), ("fig05", "fig09"),
         ("fig12", "fig13"), ("fig14", "fig15"), ("fig16", "fig17"),
         ("fig18", "fig19"), ("fig20", "fig21"), ("fig22", "fig23"),
         ("fig24", "fig25"), ("fig26", "fig27"),
         ("fig28", "fig29"), ("fig30", "fig31"),
         ("fig32", "fig33"))

#: Speed families: (estimator, floor) -> {u0: scenario}.
SPEED_FAMILIES = {
    ("linear", "line"): {1: "fig12", 2: "fig03", 3: "fig18"},
    ("linear", "parabola"): {1: "fig14", 2: "fig04", 3: "fig20"},
    ("linear", "sinusoid"): {1: "fig16", 2: "fig05", 3: "fig22"},
    ("EKF", "line"): {1: "fig13", 2: "fig07", 3: "fig19"},
    ("EKF", "parabola"): {1: "fig15", 2: "fig08", 3: "fig21"},
    ("EKF", "sinusoid"): {1: "fig17", 2: "fig09", 3: "fig23"},
}

#: Verdict thresholds (stated on the page).
SPEEDUP_MIN = 2.0            # "about 3x faster": counted as holding from 2x on
DEVIATION_RATIO_MIN = 2.0    # "at least reduced by half"
CHATTER_RATIO_MIN = 2.0      # "no more highly chattered": beta total variation rate at least halved
SAME_DEVIATION_TOL = 0.2     # "maximal altitude deviations remain the same": within +-20 % of the u0 = 2 value

#: The diagnostic variant: the same matrix with the plant's propeller pitch moment (Eq. 7) switched off.
#: Neither the linear model (15) nor the EKF (26-28) models that constant pitch bias.
DIAGNOSTIC_SUFFIX = "+no_prop_moment"
DIAGNOSTIC_PLANT = {"propeller_pitch_moment": 0.0}

HOLDS, PARTLY, FAILS, NOT_EVALUATED = "holds", "partly holds", "does not hold", "not evaluated"

#: The NMPC (Sec. 6.3, auv_cosim/nmpc.py) on the paper's scenarios that issue 15 names, as
#: ``--start-values controller.kind nmpc`` runs them (everything else, the estimator too, unchanged).
NMPC_FIGURES = ("fig25", "fig27", "fig29", "fig33")
NMPC_SUFFIX = "+nmpc"
#: The LQG/LTR+EKF counterpart of an ``nmpc_*`` scenario: the same parameters with controller.kind = lqg_ltr.
LQG_SUFFIX = "+lqg"
NMPC_RATIO_MAX = 0.7  # issue 15: max |y - y_d| at most 0.7x that of LQG/LTR+EKF
#: (paper's estimator, with the propeller-moment model): the same floor and design, issue 15 item 3.
PROPELLER_PAIRS = (("fig07", "prop_line"), ("fig09", "prop_sinusoid"))


def _is_nmpc(values: dict) -> bool:
    return values.get("controller", {}).get("kind") == "nmpc"


def variant_runs(scenarios: dict) -> dict:
    """The extra runs of the NMPC section: ``fig25+nmpc`` etc. and ``nmpc_*+lqg`` (see the constants)."""
    out = {}
    for name in NMPC_FIGURES:
        if name in scenarios:
            description, values = scenarios[name]
            variant = {c: dict(v) for c, v in values.items()}
            variant["controller"]["kind"] = "nmpc"
            out[name + NMPC_SUFFIX] = (description + " [controller.kind = nmpc]", variant)
    for name, (description, values) in scenarios.items():
        if _is_nmpc(values):
            variant = {c: dict(v) for c, v in values.items()}
            variant["controller"]["kind"] = "lqg_ltr"
            out[name + LQG_SUFFIX] = (description + " [controller.kind = lqg_ltr]", variant)
    return out


# ----------------------------------------------------------------------------------------------- running

DEFAULT_SSP = str(build_dir() / "system.ssp")


def simulate(values: dict, stop_time: float = DEFAULT_STOP_TIME, step: float = DEFAULT_STEP,
             cosim: bool = False, ssp_path: str = DEFAULT_SSP, replace: dict | None = None,
             extracted=None) -> dict:
    """One closed-loop run of a scenario's parameter sets; ``{"time": ..., signal: ...}`` arrays.

    ``cosim=False`` uses the in-process reference loop
    (:func:`auv_cosim.closed_loop.run_reference`); ``cosim=True`` the FMU
    co-simulation master (:func:`orchestrator.master.run_ssp` on ``ssp_path``,
    built by ``auv-cosim build``) with every schema parameter given explicitly,
    so nothing of the SSP's default scenario leaks in.  A run stopped by a
    collision raises :class:`auv_cosim.faults.RunStopped` (reference loop: with
    ``.results`` up to that instant).

    ``replace`` (co-simulation only): ``{component: FMU path}`` run in place of
    the SSP's components (:func:`orchestrator.master.replace_components`); a
    replaced component gets exactly the parameters ``values[component]``
    (it may not have every schema parameter), the others every schema
    parameter.  ``extracted``: an :class:`orchestrator.master.ExtractedFmus`
    whose unzipped SSP and FMUs the run reuses.
    """
    if cosim:
        from auv_cosim.parameters import coerce
        from orchestrator.master import run_ssp  # imported lazily: only the --cosim path needs FMUs

        from auv_cosim.faults import RunStopped
        from orchestrator.errors import CollisionError

        replace = replace or {}
        start_values = [(f"{c}.{p}", v) for c in ("plant", "estimator", "controller")
                        for p, v in (values[c] if c in replace else coerce(c, values[c])).items()]
        if extracted is not None:
            ssp_path = extracted.ssp(ssp_path)
        with tempfile.TemporaryDirectory(prefix="auv_report_") as tmp:
            csv_path = os.path.join(tmp, "run.csv")  # streamed, so a collision keeps the rows up to it
            try:
                result = run_ssp(ssp_path, start_values=start_values, stop_time=stop_time, step_size=step,
                                 output_file=csv_path, progress=False, replace=replace, extracted=extracted)
            except CollisionError as exc:
                with open(csv_path + ".partial") as fh:
                    header = fh.readline().strip().split(",")
                    data = np.loadtxt(fh, delimiter=",", ndmin=2)
                stopped = RunStopped(str(exc).split(" (", 1)[0], float(data[-1, 0]))
                stopped.results = {name: data[:, i] for i, name in enumerate(header)}
                raise stopped from None
        return {name: np.asarray(column) for name, column in result.items()}
    from auv_cosim.closed_loop import run_reference

    return run_reference(values["plant"], values["estimator"], values["controller"], stop_time, step)


@dataclass
class Outcome:
    """One scenario's run: its signals (or the error that stopped it) and the wall time.

    ``stopped`` names an early stop (collision with the floor) whose results up
    to that instant are kept in ``results``; ``error`` a run with no results.
    """

    name: str
    results: dict | None
    error: str | None
    seconds: float
    figure: str | None = None
    stopped: str | None = None


def _run_one(task) -> Outcome:
    name, values, stop_time, step, cosim, ssp_path, figure_path, caption = task
    from auv_cosim.faults import RunStopped

    t0 = _time.perf_counter()
    stopped = None
    try:
        results = simulate(values, stop_time, step, cosim, ssp_path)
    except RunStopped as exc:  # a collision is a result (e.g. Fig. 32), keep the run up to it
        if exc.results is None or len(exc.results["time"]) < 2:
            return Outcome(name, None, f"{type(exc).__name__}: {exc}", _time.perf_counter() - t0)
        results, stopped = exc.results, str(exc)
    except Exception as exc:  # a failing scenario is a finding for the page, not a crash of the report
        return Outcome(name, None, f"{type(exc).__name__}: {exc}".splitlines()[0], _time.perf_counter() - t0)
    figure = None
    if figure_path:
        from orchestrator.plotting import plot_run

        title = textwrap.fill(f"{name}: {caption}" + (f" [{stopped}]" if stopped else ""), 120)
        plot_run(results, figure_path, title, beta_max=_beta_max(values))
        figure = figure_path
    return Outcome(name, results, None, _time.perf_counter() - t0, figure, stopped)


def _beta_max(values: dict) -> float:
    """rad: the controller's wing-angle limit in a scenario's values (the schema's default when not set)."""
    from auv_cosim.parameters import SCHEMAS

    default = next(d for name, _t, d, *_ in SCHEMAS["controller"] if name == "beta_max")
    return float(values.get("controller", {}).get("beta_max", default))


def run_matrix(scenarios: dict, stop_time: float = DEFAULT_STOP_TIME, step: float = DEFAULT_STEP,
               workers: int = 2, cosim: bool = False, figure_dir: str | None = None,
               ssp_path: str = DEFAULT_SSP, progress: bool | None = None) -> dict:
    """Run ``{name: (description, values)}`` on ``workers`` processes; ``{name: Outcome}`` in that order.

    ``progress``: a bar on stderr counting the scenarios done out of all (default: when stderr is a
    terminal); the matrix takes minutes.
    """
    tasks = [(name, values, stop_time, step, cosim, ssp_path,
              os.path.join(figure_dir, f"{name}.png") if figure_dir and "+" not in name else None,
              description)
             for name, (description, values) in scenarios.items()]
    bar = _progress_bar(len(tasks), progress)
    outcomes = {}
    try:
        if workers <= 1:
            for task in tasks:
                outcome = _run_one(task)
                outcomes[outcome.name] = outcome
                bar.update(1)
        else:
            from concurrent.futures import as_completed

            with ProcessPoolExecutor(max_workers=workers) as pool:
                for future in as_completed([pool.submit(_run_one, t) for t in tasks]):
                    outcome = future.result()
                    outcomes[outcome.name] = outcome
                    bar.update(1)
    finally:
        bar.close()
    return {task[0]: outcomes[task[0]] for task in tasks}


def _progress_bar(total: int, enabled: bool | None):
    """tqdm's bar on stderr of ``total`` scenarios (disabled: counts nothing visibly)."""
    from tqdm import tqdm

    if enabled is None:
        enabled = sys.stderr.isatty()
    return tqdm(total=total, desc="report", unit="scenario", file=sys.stderr, disable=not enabled or total == 0,
                dynamic_ncols=True)


# ---------------------------------------------------------------------------------------------- plotting

def _atomic_savefig(fig, path: str) -> None:
    write_atomically(path, lambda tmp: fig.savefig(tmp, dpi=80, format="png"))


def _atomic_write_text(path: str, text: str) -> None:
    def write(tmp):
        with open(tmp, "w", newline="") as fh:
            fh.write(text)

    write_atomically(path, write)


#: Controller-magnitude families drawn on the page: (paper figure, kind, parameter, values).
DESIGN_FAMILIES = (
    (2, "lqg_ltr", "R_c", (1.0, 10.0, 30.0, 100.0, 1000.0)),
    (2, "lqg_ltr", "R_o", (0.01, 0.1, 1.0, 10.0)),
    (2, "lqg_ltr", "G_d", (1.0, 5.0, 25.0)),
    (6, "fw_lqg", "ratio", (1.0, 10.0, 100.0)),
    (6, "fw_lqg", "corner_rad_s", (0.001, 0.01, 0.1)),
)


def design_curve_figures(outdir: str) -> list[tuple[str, str]]:
    """Figure 2 and Figure 6 families (:mod:`auv_cosim.design_curves`) as PNGs under ``outdir/figures``.

    Each shows the controllers' magnitude and their loops on Eq. (10) and on
    the true linearisation (``true_linearisation=True``).  Returns ``[(caption,
    relative path)]``; empty when the module is missing (the page then says
    so).  A family that fails to design is captioned with its error instead.
    """
    try:
        from auv_cosim import design_curves
    except ImportError:
        return []
    made = []
    for fig_no, kind, parameter, values in DESIGN_FAMILIES:
        rel = f"figures/figure{fig_no}_{kind}_{parameter}.png"
        name = "LQG/LTR" if kind == "lqg_ltr" else "FW-LQG"
        caption = (f"Figure {fig_no}: {name} controller magnitude |C(jw)| (y to beta), {parameter} = "
                   + ", ".join(f"{v:g}" for v in values)
                   + "; its loop on Eq. (10) (solid) and on the true linearisation (dashed)")
        try:
            func = design_curves.lqg_ltr_curves if kind == "lqg_ltr" else design_curves.fw_lqg_curves
            curves = func(parameter, values, true_linearisation=True)
            os.makedirs(os.path.join(outdir, "figures"), exist_ok=True)
            design_curves.plot_curves(curves, os.path.join(outdir, rel), caption)
        except Exception as exc:  # a broken design family is reported, the rest of the page still builds
            made.append((f"{caption} — not drawn: {type(exc).__name__}: {exc}", None))
            continue
        made.append((caption, rel))
    return made


#: Designs checked on Eq. (10) and on the true linearisation: (label, kind, DesignParams fields, weights or None).
#: The matrix's LQG/LTR designs, the FW-LQG of the fw_* scenarios (Figure 6's weights) and the from_corner scan
#: of docs/report.md (corner w_c, ratio r).
def _checked_designs():
    designs = [("LQG/LTR, Figs. 3-9", "lqg_ltr", {}, None),
               ("LQG/LTR, Figs. 12-17 (u0 = 1)", "lqg_ltr", {"u0": 1.0}, None),
               ("LQG/LTR, Figs. 18-23 (u0 = 3)", "lqg_ltr", {"u0": 3.0}, None),
               ("LQG/LTR, Figs. 24-27", "lqg_ltr", {"R_c": 50.0, "R_o": 1.0}, None),
               ("LQG/LTR, Figs. 28-31", "lqg_ltr", {"R_c": 100.0, "R_o": 1.0}, None),
               ("LQG/LTR, Figs. 32-33 (hydro_scale 0.5)", "lqg_ltr", {"R_c": 10.0, "R_o": 1.0, "hydro_scale": 0.5},
                None),
               ("FW-LQG, fw_* (Figure 6 weights)", "fw_lqg", {}, (0.01, 100.0))]
    for corner in (0.3, 1.0, 3.0):
        for ratio in (3.0, 10.0, 30.0):
            designs.append((f"FW-LQG, w_c = {corner:g} rad/s, r = {ratio:g}", "fw_lqg", {}, (corner, ratio)))
    return designs


def design_checks() -> list[dict]:
    """Each design of :func:`_checked_designs` closed on Eq. (10) and on the true linearisation.

    ``[{"label", "eq10": {...}, "true": {...}}]`` with, per model, ``stable``,
    ``max_re`` (largest real part of the closed-loop poles, 1/s) and
    ``disk_margin`` (nan when unstable): :func:`auv_cosim.linearisation.design_on_both_models`.
    """
    from dataclasses import replace

    from auv_cosim.fwlqg import FrequencyWeights, fw_lqg_design
    from auv_cosim.linearisation import design_on_both_models
    from auv_cosim.lqg import DesignParams, lqg_ltr_design
    from auv_cosim.vehicle import VehicleParams

    vehicle = VehicleParams()
    rows = []
    for label, kind, fields, corner_ratio in _checked_designs():
        params = replace(DesignParams(), **fields)
        if kind == "fw_lqg":
            design = fw_lqg_design(vehicle, params, FrequencyWeights.from_corner(*corner_ratio))
        else:
            design = lqg_ltr_design(vehicle, params)
        both = design_on_both_models(design, vehicle)
        row = {"label": label}
        for key, loop in both.items():
            row[key] = {"stable": loop["stable"], "max_re": float(np.max(loop["poles"].real)),
                        "disk_margin": loop["margins"].disk_margin if loop["stable"] else math.nan}
        rows.append(row)
    return rows


# ---------------------------------------------------------------------------------------------- claims

@dataclass
class Claim:
    """One claim of the paper, our numbers, and the verdict."""

    title: str
    paper: str
    figures: str
    verdict: str
    summary: str
    header: tuple = ()
    rows: list = field(default_factory=list)
    why: str = ""


def _fmt(x, digits=3):
    if x is None:
        return "-"
    if isinstance(x, str):
        return x
    if isinstance(x, float) and math.isinf(x):
        return "never" if x > 0 else "-inf"
    if isinstance(x, float) and math.isnan(x):
        return "n/a"
    return f"{x:.{digits}g}"


def _ratio(a: float, b: float) -> float:
    """a / b for positive quantities, with inf/0 handled as the limits they are."""
    if math.isinf(a) and math.isinf(b):
        return math.nan
    if b == 0.0:
        return math.inf if a > 0.0 else math.nan
    return a / b


def _verdict(flags: list[bool]) -> str:
    if not flags:
        return NOT_EVALUATED
    if all(flags):
        return HOLDS
    return PARTLY if any(flags) else FAILS


def _available(metrics: dict, *names) -> bool:
    return all(n in metrics for n in names)


def evaluate_claims(metrics: dict, band: float = DEFAULT_BAND) -> list[Claim]:
    """Check the paper's claims on ``{scenario: run_metrics(...)}``; scenarios missing are skipped."""
    claims = []
    pairs = [(a, b) for a, b in PAIRS if _available(metrics, a, b)]

    # 1. EKF converges about three times faster (Sec. 6.2, Figs. 7-9 vs 3-5; all pairs checked)
    rows, flags = [], []
    for lin, ekf in pairs:
        tl, te = metrics[lin]["convergence_time"], metrics[ekf]["convergence_time"]
        speedup = _ratio(tl, te)
        ok = (math.isinf(tl) and math.isfinite(te)) or (not math.isnan(speedup) and speedup >= SPEEDUP_MIN)
        flags.append(ok)
        shown = ("linear never converges" if math.isinf(tl) else
                 "EKF never leaves the band" if te == 0.0 else _fmt(speedup))
        rows.append((f"{lin} / {ekf}", _fmt(tl), _fmt(te), shown, "yes" if ok else "no"))
    finite = [_ratio(metrics[a]["convergence_time"], metrics[b]["convergence_time"]) for a, b in pairs]
    finite = [r for r in finite if math.isfinite(r)]
    med = f"median finite speed-up {statistics.median(finite):.2f}x" if finite else "no finite speed-up"
    claims.append(Claim(
        "EKF convergence about 3x faster", "the time for convergence is much shorter (approximately three times)",
        "7-9 vs 3-5 (Sec. 6.2); all 14 pairs checked", _verdict(flags),
        f"{sum(flags)}/{len(flags)} pairs at least {SPEEDUP_MIN:g}x faster; {med}",
        ("pair (linear / EKF)", f"t_conv linear (s)", "t_conv EKF (s)", "speed-up", f">= {SPEEDUP_MIN:g}x"), rows,
        f"Convergence: |y - y_d| <= {band:g} m from then on. 'never' = still outside the band at the end; "
        "t_conv = 0: never left the band (speed-up infinite)."))

    # 2. maximum altitude deviation at least halved
    rows, flags = [], []
    for lin, ekf in pairs:
        ml, me = metrics[lin]["max_abs_altitude_error"], metrics[ekf]["max_abs_altitude_error"]
        r = _ratio(ml, me)
        flags.append(r >= DEVIATION_RATIO_MIN)
        rows.append((f"{lin} / {ekf}", _fmt(ml), _fmt(me), _fmt(r), "yes" if flags[-1] else "no"))
    lower = sum(1 for a, b in pairs if metrics[b]["max_abs_altitude_error"] < metrics[a]["max_abs_altitude_error"])
    claims.append(Claim(
        "Maximum altitude deviation at least halved with the EKF",
        "the maximal altitude from skidding effects is at least reduced by half",
        "7-9 vs 3-5 (Sec. 6.2); all pairs checked", _verdict(flags),
        f"halved in {sum(flags)}/{len(flags)} pairs; lower with the EKF in {lower}/{len(pairs)}",
        ("pair", "max|y-y_d| linear (m)", "max|y-y_d| EKF (m)", "ratio", ">= 2"), rows))

    # 3. no chattering of beta with the EKF
    rows, flags = [], []
    for lin, ekf in pairs:
        vl, ve = metrics[lin]["beta_total_variation_rate"], metrics[ekf]["beta_total_variation_rate"]
        rl, re_ = metrics[lin]["beta_reversal_rate"], metrics[ekf]["beta_reversal_rate"]
        r = _ratio(vl, ve)
        flags.append(r >= CHATTER_RATIO_MIN)
        rows.append((f"{lin} / {ekf}", _fmt(vl), _fmt(ve), _fmt(r), _fmt(rl), _fmt(re_), "yes" if flags[-1] else "no"))
    claims.append(Claim(
        "No chattering of beta with the EKF", "the control signal input on charts (h) is no more highly chattered",
        "7-9 vs 3-5 (Sec. 6.2); all pairs checked", _verdict(flags),
        f"beta total variation per second at least halved in {sum(flags)}/{len(flags)} pairs",
        ("pair", "TV(beta)/s linear (rad/s)", "TV(beta)/s EKF", "ratio", "reversals/s linear", "reversals/s EKF",
         ">= 2"), rows,
        "Chattering measured as the total variation of beta per second, sum|beta_k+1 - beta_k| / T; "
        "reversals/s counts sign changes of the beta increment."))

    # 4. convergence with beta saturated at 10 deg (Figs. 24-27)
    rows, flags = [], []
    for name in ("fig24", "fig25", "fig26", "fig27"):
        if name not in metrics:
            continue
        m = metrics[name]
        ok = math.isfinite(m["convergence_time"]) and m["min_altitude"] > 0.0
        flags.append(ok)
        rows.append((name, _fmt(math.degrees(m["max_abs_beta"])), _fmt(m["convergence_time"]),
                     _fmt(m["final_altitude_error"]), _fmt(m["min_altitude"]), "yes" if ok else "no"))
    claims.append(Claim(
        "Convergence with beta saturated at 10 deg",
        "saturations on wings turning do not prevent from converging", "24-27 (Sec. 5.2, 6.2, App. C.3)",
        _verdict(flags), f"{sum(flags)}/{len(flags)} saturated runs converge into the band",
        ("scenario", "max|beta| (deg)", "t_conv (s)", "final y-y_d (m)", "min altitude (m)", "converged"), rows,
        f"Converged: inside the {band:g} m band before the end of the run and no floor contact."))

    # 5. higher u0: faster convergence, smaller control action, same maximum deviation
    rows, f_conv, f_rms, f_max, f_dev, skipped = [], [], [], [], [], []
    for (est, floor), fam in SPEED_FAMILIES.items():
        if not _available(metrics, *fam.values()):
            continue
        tc = [metrics[fam[u]]["convergence_time"] for u in (1, 2, 3)]
        rms = [metrics[fam[u]]["rms_beta"] for u in (1, 2, 3)]
        act = [metrics[fam[u]]["max_abs_beta"] for u in (1, 2, 3)]
        dev = [metrics[fam[u]]["max_abs_altitude_error"] for u in (1, 2, 3)]
        if all(t == 0.0 for t in tc):  # never left the band at any speed: nothing to compare
            c_txt = "n/a (never leaves the band)"
            skipped.append(f"{est}, {floor}")
        else:
            c_ok = tc[0] > tc[1] > tc[2]
            f_conv.append(c_ok)
            c_txt = "yes" if c_ok else "no"
        r_ok = rms[0] > rms[1] > rms[2]
        a_ok = act[0] > act[1] > act[2]
        d_ok = all(abs(d - dev[1]) <= SAME_DEVIATION_TOL * dev[1] for d in dev)
        f_rms.append(r_ok)
        f_max.append(a_ok)
        f_dev.append(d_ok)
        rows.append((f"{est}, {floor} ({fam[1]}, {fam[2]}, {fam[3]})",
                     " / ".join(_fmt(x) for x in tc), c_txt,
                     " / ".join(_fmt(math.degrees(x)) for x in rms), "yes" if r_ok else "no",
                     " / ".join(_fmt(math.degrees(x)) for x in act), "yes" if a_ok else "no",
                     " / ".join(_fmt(x) for x in dev), "yes" if d_ok else "no"))
    parts = (("faster convergence", f_conv), ("lower RMS beta", f_rms), ("lower max|beta|", f_max),
             ("same maximum deviation", f_dev))
    claims.append(Claim(
        "Higher u0: faster convergence, smaller control action, about the same maximum deviation",
        "the time of convergence is shorter for increasing velocities, while the control actions are lowered ... "
        "the maximal altitude deviations remain the same",
        "12-23 vs 3-9 (Sec. 5.2, 6.2, App. C.1-C.2)", _verdict(f_conv + f_rms + f_max + f_dev),
        "; ".join(f"{k}: {_verdict(f)} ({sum(f)}/{len(f)})" for k, f in parts),
        ("family (u0 = 1, 2, 3 m/s)", "t_conv (s)", "decreasing", "RMS beta (deg)", "decreasing",
         "max|beta| (deg)", "decreasing", "max|y-y_d| (m)", f"within {SAME_DEVIATION_TOL:.0%} of u0=2"), rows,
        "Control action measured two ways, RMS beta over the run and max|beta| (the initial response to the "
        "floor); 'lowered' means strictly decreasing over u0 = 1, 2, 3 m/s."
        + (f" Not counted for convergence: {', '.join(skipped)}." if skipped else "")))

    # 6. halved hydrodynamic coefficients: linear fails, EKF holds (Figs. 32-33)
    if _available(metrics, "fig32", "fig33"):
        lin, ekf = metrics["fig32"], metrics["fig33"]
        lin_fails = math.isinf(lin["convergence_time"]) or lin["min_altitude"] <= 0.0
        ekf_holds = math.isfinite(ekf["convergence_time"]) and ekf["min_altitude"] > 0.0
        rows = [(n, _fmt(m["convergence_time"]), _fmt(m["max_abs_altitude_error"]), _fmt(m["min_altitude"]),
                 _fmt(math.degrees(m["max_abs_beta"])), _fmt(m["rms_w_estimation_error"]))
                for n, m in (("fig32 (linear)", lin), ("fig33 (EKF)", ekf))]
        claims.append(Claim(
            "Halved coefficients: the linear design fails, the EKF design holds",
            "the controller does no more ensure convergence (Fig. 32) ... robust with respect to uncertainties "
            "on hydrodynamic coefficients (Fig. 33)", "32-33 (Sec. 5.2, 6.2, App. C.5)",
            _verdict([lin_fails, ekf_holds]),
            f"linear {'fails' if lin_fails else 'does not fail'}; EKF {'holds' if ekf_holds else 'does not hold'}",
            ("scenario", "t_conv (s)", "max|y-y_d| (m)", "min altitude (m)", "max|beta| (deg)", "RMS w err (m/s)"),
            rows, "Fails: never inside the band at the end, or floor contact (min altitude <= 0)."))

    # 7. initial offset: EKF shorter convergence and smaller maximum deviation (Figs. 28-31)
    rows, flags = [], []
    for lin, ekf in (("fig28", "fig29"), ("fig30", "fig31")):
        if not _available(metrics, lin, ekf):
            continue
        a, b = metrics[lin], metrics[ekf]
        ok = b["convergence_time"] < a["convergence_time"] and b["max_abs_altitude_error"] < a["max_abs_altitude_error"]
        flags.append(ok)
        rows.append((f"{lin} / {ekf}", _fmt(a["convergence_time"]), _fmt(b["convergence_time"]),
                     _fmt(a["max_abs_altitude_error"]), _fmt(b["max_abs_altitude_error"]), "yes" if ok else "no"))
    claims.append(Claim(
        "Initial altitude offset: the EKF converges sooner with a smaller maximum deviation",
        "the LQG/LTR+EKF controller behaves much better with shorter time of convergence ... and mainly "
        "significant lesser maximum altitude deviations", "28-31 (Sec. 6.2, App. C.4)", _verdict(flags),
        f"{sum(flags)}/{len(flags)} pairs", ("pair", "t_conv linear", "t_conv EKF", "max dev linear (m)",
                                              "max dev EKF (m)", "both better"), rows))

    # 8. better estimate of f with the EKF
    rows, flags = [], []
    for lin, ekf in pairs:
        fl, fe = metrics[lin]["rms_f_estimation_error"], metrics[ekf]["rms_f_estimation_error"]
        flags.append(fe < fl)
        rows.append((f"{lin} / {ekf}", _fmt(fl), _fmt(fe), "yes" if flags[-1] else "no"))
    claims.append(Claim(
        "Better estimate of f with the EKF", "there is a lesser deviation of f_hat ... which then fits better the "
        "real value", "7-9 vs 3-5 (Sec. 6.2)", _verdict(flags), f"RMS(f - f_hat) lower in {sum(flags)}/{len(flags)} pairs",
        ("pair", "RMS f err linear (rad/s)", "RMS f err EKF (rad/s)", "EKF lower"), rows))

    # 9. better estimates of w and q (the paper's reason for claim 3)
    rows_wq, flags_wq = [], []
    for lin, ekf in pairs:
        a, b = metrics[lin], metrics[ekf]
        ok = all(b[f"rms_{x}_estimation_error"] < a[f"rms_{x}_estimation_error"] for x in ("w", "q"))
        flags_wq.append(ok)
        rows_wq.append((f"{lin} / {ekf}", _fmt(a["rms_w_estimation_error"]), _fmt(b["rms_w_estimation_error"]),
                        _fmt(a["rms_q_estimation_error"]), _fmt(b["rms_q_estimation_error"]), "yes" if ok else "no"))
    claims.append(Claim(
        "Better estimates of w and q with the EKF", "due to the better estimations of AUV variables w and q "
        "(charts (c) and (d)) using the nonlinear estimator", "7-9 vs 3-5 (Sec. 6.2)", _verdict(flags_wq),
        f"RMS(w - w_hat) and RMS(q - q_hat) both lower in {sum(flags_wq)}/{len(flags_wq)} pairs",
        ("pair", "RMS w err lin (m/s)", "RMS w err EKF", "RMS q err lin (rad/s)", "RMS q err EKF", "both lower"),
        rows_wq))

    # 10. control actions much lowered with the EKF at identical velocities
    rows, flags = [], []
    for lin, ekf in pairs:
        bl, be = metrics[lin]["max_abs_beta"], metrics[ekf]["max_abs_beta"]
        rl, re_ = metrics[lin]["rms_beta"], metrics[ekf]["rms_beta"]
        flags.append(be < bl and re_ < rl)
        rows.append((f"{lin} / {ekf}", _fmt(math.degrees(bl)), _fmt(math.degrees(be)),
                     _fmt(math.degrees(rl)), _fmt(math.degrees(re_)), "yes" if flags[-1] else "no"))
    claims.append(Claim(
        "Smaller control action with the EKF than with the linear estimator",
        "if compared to the strictly LQG/LTR linear controller results obtained at identical velocities, the "
        "resulting control actions are much lowered", "7-9, 13-23 (Sec. 6.2)", _verdict(flags),
        f"max|beta| and RMS beta both lower in {sum(flags)}/{len(flags)} pairs",
        ("pair", "max|beta| lin (deg)", "max|beta| EKF (deg)", "RMS beta lin (deg)", "RMS beta EKF (deg)", "lower"),
        rows))
    return claims


# ------------------------------------------------------------------------------------------------ page

def _cell(value) -> str:
    return str(value).replace("|", "\\|")  # a bare | would split the Markdown cell


def _md_table(header, rows) -> str:
    out = ["| " + " | ".join(_cell(h) for h in header) + " |", "|" + "|".join(" --- " for _ in header) + "|"]
    out += ["| " + " | ".join(_cell(c) for c in row) + " |" for row in rows]
    return "\n".join(out)


PAIR_METRICS = ("max_abs_altitude_error", "rms_altitude_error", "convergence_time", "rms_altitude_error_converged",
                "final_altitude_error", "max_abs_beta", "rms_beta", "beta_total_variation_rate",
                "rms_w_estimation_error", "rms_q_estimation_error", "rms_theta_estimation_error",
                "rms_f_estimation_error", "min_altitude")


def nmpc_comparison(scenarios: dict, all_metrics: dict, outcomes: dict) -> list[dict]:
    """The NMPC against LQG/LTR+EKF on the same scenario: one row per pair that ran.

    Pairs: (figNN, figNN+nmpc) for :data:`NMPC_FIGURES` and (nmpc_x+lqg,
    nmpc_x) for the ``nmpc_*`` scenarios.  Each row: ``label``, ``lqg`` and
    ``nmpc`` (:func:`run_metrics` dicts), ``ratio`` of max |y - y_d|, the
    NMPC's ``solve_time`` percentiles (s) and ``fallbacks``.
    """
    pairs = [(name, name, name + NMPC_SUFFIX) for name in NMPC_FIGURES]
    pairs += [(name, name + LQG_SUFFIX, name) for name, (_d, values) in scenarios.items() if _is_nmpc(values)]
    rows = []
    for label, lqg, nmpc in pairs:
        if lqg not in all_metrics or nmpc not in all_metrics:
            continue
        results = outcomes[nmpc].results
        solve = np.asarray(results["solve_time"], dtype=float)[1:]  # t = 0 has no solve
        rows.append({"label": label, "lqg": all_metrics[lqg], "nmpc": all_metrics[nmpc],
                     "ratio": _ratio(all_metrics[nmpc]["max_abs_altitude_error"],
                                     all_metrics[lqg]["max_abs_altitude_error"]),
                     "solve_p50": float(np.percentile(solve, 50)), "solve_p99": float(np.percentile(solve, 99)),
                     "solve_max": float(np.max(solve)), "fallbacks": int(results["nmpc_fallbacks"][-1]),
                     "stopped": outcomes[nmpc].stopped or outcomes[lqg].stopped})
    return rows


def _nmpc_section(rows: list[dict], step: float) -> list[str]:
    lines = ["## NMPC (Sec. 6.3) against LQG/LTR+EKF", "",
             "`controller.kind = nmpc` (auv_cosim/nmpc.py, docs/design.md): the receding-horizon law the paper "
             "proposes in Sec. 6.3, on the same state feedback (x_hat of the scenario's estimator, no look-ahead), "
             "predicting with the nonlinear vehicle (Eqs. 1-7) and the controller's own coefficients, |beta| <= "
             "beta_max, |dbeta/dt| <= 1 rad/s, soft clearance y >= 2 m, one SQP real-time iteration per step. "
             f"figNN rows: the paper's scenario with `--start-values controller.kind nmpc` (estimator unchanged); "
             f"nmpc_* rows: the scenario against itself with controller.kind = lqg_ltr. Verdict: max |y - y_d| at "
             f"most {NMPC_RATIO_MAX:g}x that of LQG/LTR+EKF and no floor contact. Solve times are wall times of "
             f"this run (they depend on the machine's load); a step over nmpc_time_limit falls back to the LQ law.",
             ""]
    header = ("scenario", "max|y-y_d| LQG/LTR+EKF (m)", "NMPC (m)", "ratio", f"<= {NMPC_RATIO_MAX:g}",
              "min altitude LQ / NMPC (m)", "RMS after conv. LQ / NMPC (m)", "beta reversals/s LQ / NMPC",
              "solve p50 / p99 / max (ms)", f"p99 <= {step * 1e3:g} ms", "fallbacks")
    body = []
    for r in rows:
        lq, nm = r["lqg"], r["nmpc"]
        contact = nm["min_altitude"] <= 0.0
        body.append((r["label"], _fmt(lq["max_abs_altitude_error"]), _fmt(nm["max_abs_altitude_error"]),
                     _fmt(r["ratio"]), "yes" if r["ratio"] <= NMPC_RATIO_MAX and not contact else "no",
                     f"{_fmt(lq['min_altitude'])} / {_fmt(nm['min_altitude'])}",
                     f"{_fmt(lq['rms_altitude_error_converged'])} / {_fmt(nm['rms_altitude_error_converged'])}",
                     f"{_fmt(lq['beta_reversal_rate'])} / {_fmt(nm['beta_reversal_rate'])}",
                     f"{r['solve_p50'] * 1e3:.2f} / {r['solve_p99'] * 1e3:.2f} / {r['solve_max'] * 1e3:.1f}",
                     "yes" if r["solve_p99"] <= step else "no", str(r["fallbacks"])))
    lines += [_md_table(header, body), "",
              "Why the ratio is not reached on the line (docs/report.md): with |beta| <= 10 deg no wing command, "
              "even one chosen knowing the initial state and the floor, keeps fig25's deviation under 1.73 m "
              "(`benchmarks/nmpc.py` computes that bound); on fig29 and fig33 the estimator's start (x_hat = 0 "
              "while the vehicle is 1 m high and 0.5 rad nose-down to the floor) sets the transient for any law "
              "that uses x_hat.", ""]
    return lines


def _design_section(rows: list[dict]) -> list[str]:
    lines = ["## Designs on Eq. (10) and on the true linearisation", "",
             "Every design is made on Eq. (10), as the paper does. Eq. (10) leaves out the wing's incidence lift "
             "(larger than the C_zw drag) and the propeller's heave force, so at low frequency its phase from beta "
             "to y is -150 deg where the vehicle's own linearisation (numerical Jacobian of Eqs. 1-7 and the "
             "altimeter at the trim, `auv-cosim design --true-linearisation`) has -4 deg at 0.1 rad/s. The same "
             "controllers closed on both:", ""]
    header = ("design", "Eq. (10): stable", "max Re (1/s)", "disk margin", "true lin.: stable", "max Re (1/s)",
              "disk margin")
    body = [(r["label"], "yes" if r["eq10"]["stable"] else "**no**", _fmt(r["eq10"]["max_re"]),
             _fmt(r["eq10"]["disk_margin"]), "yes" if r["true"]["stable"] else "**no**", _fmt(r["true"]["max_re"]),
             _fmt(r["true"]["disk_margin"])) for r in rows]
    return lines + [_md_table(header, body), ""]


def _propeller_section(metrics: dict) -> list[str]:
    rows = [(f"{paper} / {model}", _fmt(metrics[paper]["final_altitude_error"], 3),
             _fmt(metrics[model]["final_altitude_error"], 3), _fmt(metrics[paper]["rms_altitude_error_converged"]),
             _fmt(metrics[model]["rms_altitude_error_converged"]), _fmt(metrics[paper]["max_abs_altitude_error"]),
             _fmt(metrics[model]["max_abs_altitude_error"]))
            for paper, model in PROPELLER_PAIRS if paper in metrics and model in metrics]
    if not rows:
        return []
    return ["## The propeller-moment model (estimator.propeller_moment_model)", "",
            "The plant's propeller pitch moment (Eq. 7, about -17 N m at trim) in the estimator's model and the LQ "
            "law's trim, beta = beta_0 + K (x_hat - x_0) (docs/modelling.md); the paper's scenarios keep the paper's "
            "estimator and law.", "",
            _md_table(("paper / with the model", "final y-y_d paper (m)", "with the model (m)",
                       "RMS after conv. paper (m)", "with the model (m)", "max|y-y_d| paper (m)",
                       "with the model (m)"), rows), ""]


def render_page(scenarios: dict, outcomes: dict, metrics: dict, claims: list, settings: dict,
                design_figures: list, diagnostic: dict | None = None, diagnostic_claims: list | None = None,
                nmpc_rows: list | None = None, designs: list | None = None) -> str:
    """The Markdown page of the report."""
    lines = [
        "# Scenario-matrix report: the paper's claims against our runs", "",
        f"Generated {settings['generated']} by `{settings['command']}` in {settings['wall_time']:.0f} s "
        f"({settings['workers']} worker processes).", "",
        f"- Simulation path: **{settings['path']}**",
        f"- Stop time {settings['stop_time']:g} s, communication step {settings['step']:g} s, "
        "all scenarios from `ssp/scenarios/*.ssv`.",
        f"- Convergence band: |y - y_d| <= {settings['band']:g} m (absolute, true altitude) from the convergence "
        "time to the end of the run.",
        "- Figure captions print A_d = -1 for Figs. 7, 8, 27 and 32 but -.1 everywhere else and say the "
        "parameters are identical to the linear runs; all scenarios use A_d = -0.1.", "",
        "## Claims", "",
    ]
    lines.append(_md_table(("claim", "paper's figures", "our numbers", "verdict"),
                           [(c.title, c.figures, c.summary, f"**{c.verdict}**") for c in claims]))
    lines.append("")
    for i, c in enumerate(claims, 1):
        lines += [f"### {i}. {c.title} — {c.verdict}", "", f"Paper: \"{c.paper}\" (Figs. {c.figures}).", ""]
        if c.rows:
            lines += [_md_table(c.header, c.rows), ""]
        if c.why:
            lines += [c.why, ""]
    stopped = {n: o.stopped for n, o in outcomes.items() if o.stopped}
    if stopped:
        lines += ["## Runs stopped by floor contact", "",
                  "A true altitude <= 0 stops a run (auv_cosim.faults); its metrics cover the run up to that instant.",
                  "", _md_table(("scenario", "stop"), sorted(stopped.items())), ""]
    failed = {n: o.error for n, o in outcomes.items() if o.error}
    if failed:
        lines += ["## Scenarios that did not run", "",
                  _md_table(("scenario", "error"), [(n, e.replace("|", "\\|")) for n, e in sorted(failed.items())]), ""]

    if diagnostic_claims:
        lines += ["## Why: the same matrix without the propeller pitch moment", "",
                  "The plant keeps the paper's propeller pitch moment -rho |nu| nu D_p^5 K_Q(J) of Eq. (7), a "
                  "constant pitch bias of about -17 N m at u0 = 2 m/s that neither the linear model (15) nor the "
                  "EKF (26)-(28) contains, and the disturbance model (A_d = -0.1) has no integrator to remove it. "
                  "The whole matrix was run a second time with `plant.propeller_pitch_moment = 0` (nothing else "
                  "changed) to show what that bias costs:", ""]
        by_title = {c.title: c for c in diagnostic_claims}
        lines.append(_md_table(("claim", "verdict (paper's plant)", "verdict (no propeller pitch moment)",
                                "numbers without it"),
                               [(c.title, c.verdict, by_title[c.title].verdict if c.title in by_title else "-",
                                 by_title[c.title].summary if c.title in by_title else "-") for c in claims]))
        lines += ["", _md_table(("scenario", "final y-y_d (m)", "without", "t_conv (s)", "without",
                                 "RMS f err (rad/s)", "without"),
                                [(n, _fmt(m["final_altitude_error"]), _fmt(diagnostic[n]["final_altitude_error"]),
                                  _fmt(m["convergence_time"]), _fmt(diagnostic[n]["convergence_time"]),
                                  _fmt(m["rms_f_estimation_error"]), _fmt(diagnostic[n]["rms_f_estimation_error"]))
                                 for n, m in metrics.items() if n in diagnostic]), ""]
    if nmpc_rows:
        lines += _nmpc_section(nmpc_rows, settings["step"])
    lines += _propeller_section(metrics)
    if designs:
        lines += _design_section(designs)
    lines += ["## Linear estimator vs EKF, side by side", "",
              "Same plant and controller parameters in each pair; only the estimator differs.", ""]
    header = ("metric", "unit")
    for lin, ekf in PAIRS:
        if not _available(metrics, lin, ekf):
            continue
        rows = [(k, METRIC_UNITS[k], _fmt(metrics[lin][k], 4), _fmt(metrics[ekf][k], 4)) for k in PAIR_METRICS]
        lines += [f"**{lin} (linear) vs {ekf} (EKF)** — {scenarios[lin][0].split(':', 1)[1].split(', LQG')[0].strip()}",
                  "", _md_table(header + (lin, ekf), rows), ""]

    lines += ["## All scenarios", ""]
    rows = []
    for name, (description, _v) in scenarios.items():
        m = metrics.get(name)
        o = outcomes.get(name)
        fig = f"[figure](figures/{name}.png)" if o and o.figure else "-"
        if m is None:
            rows.append((name, description, "failed", "", "", "", "", fig))
            continue
        if o and o.stopped:
            fig += " (hit the floor)"
        rows.append((name, description, _fmt(m["max_abs_altitude_error"]), _fmt(m["rms_altitude_error"]),
                     _fmt(m["convergence_time"]), _fmt(math.degrees(m["max_abs_beta"])),
                     _fmt(m["min_altitude"]), fig))
    lines += [_md_table(("scenario", "caption", "max|y-y_d| (m)", "RMS (m)", "t_conv (s)", "max|beta| (deg)",
                         "min altitude (m)", "charts"), rows), "",
              "Eight charts per scenario: (a) trajectory, (b) altitude deviation, (c) w, (d) q, (e) theta, "
              "(f) k, (g) f, (h) beta; estimates dashed.", ""]
    lines += ["## Controller magnitude families (Figures 2 and 6)", ""]
    if design_figures is None:
        lines += ["Not drawn (figures switched off).", ""]
    elif design_figures:
        for caption, rel in design_figures:
            lines += [f"![{caption}]({rel})" if rel else caption, ""]
    else:
        lines += ["Not drawn: `auv_cosim.design_curves` is not available in this checkout.", ""]
    lines += ["All metrics of every scenario: [metrics.csv](metrics.csv).", ""]
    return "\n".join(lines)


def metrics_csv(metrics: dict) -> str:
    buf = io.StringIO()
    keys = ["band"] + list(METRIC_UNITS)
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(["scenario"] + keys)
    for name, m in metrics.items():
        writer.writerow([name] + [repr(m[k]) for k in keys])
    return buf.getvalue()


def _select(scenarios: dict, only) -> dict:
    if not only:
        return scenarios
    unknown = sorted(set(only) - set(scenarios))
    if unknown:
        raise ValueError(f"unknown scenario(s) {', '.join(unknown)}; known: {', '.join(scenarios)}")
    return {n: scenarios[n] for n in scenarios if n in only}


def build_report(output: str = DEFAULT_OUTPUT, scenario_dir: str = DEFAULT_DIRECTORY,
                 stop_time: float = DEFAULT_STOP_TIME, step: float = DEFAULT_STEP, workers: int = 2,
                 cosim: bool = False, band: float = DEFAULT_BAND, only: list | None = None,
                 figures: bool = True, command: str = "auv-cosim report", diagnose: bool = True,
                 ssp_path: str = DEFAULT_SSP, progress: bool | None = None) -> dict:
    """Run the matrix and write ``output/index.md``, ``metrics.csv``, ``figures/``; returns a summary."""
    t0 = _time.perf_counter()
    scenarios = _select(load_scenarios(scenario_dir), only)
    figure_dir = os.path.join(output, "figures") if figures else None
    to_run = dict(scenarios)
    to_run.update(variant_runs(scenarios))
    if diagnose:
        for name, (description, values) in scenarios.items():
            if _is_nmpc(values):  # the diagnostic concerns the paper's LQ designs (and an NMPC run costs 20x)
                continue
            variant = {c: dict(v) for c, v in values.items()}
            variant["plant"].update(DIAGNOSTIC_PLANT)
            to_run[name + DIAGNOSTIC_SUFFIX] = (description + " [propeller pitch moment off]", variant)
    if cosim and not os.path.exists(ssp_path):
        raise ValueError(f"--cosim needs {ssp_path}; build it with `auv-cosim build`")
    outcomes = run_matrix(to_run, stop_time, step, workers, cosim, figure_dir, ssp_path, progress)
    all_metrics = {n: run_metrics(o.results, band=band) for n, o in outcomes.items() if o.results is not None}
    metrics = {n: m for n, m in all_metrics.items() if "+" not in n}
    diagnostic = {n[: -len(DIAGNOSTIC_SUFFIX)]: m for n, m in all_metrics.items() if n.endswith(DIAGNOSTIC_SUFFIX)}
    outcomes_main = {n: o for n, o in outcomes.items() if "+" not in n}
    claims = evaluate_claims(metrics, band)
    diagnostic_claims = evaluate_claims(diagnostic, band) if diagnose else []
    nmpc_rows = nmpc_comparison(scenarios, all_metrics, outcomes)
    designs = design_checks()
    design_figures = design_curve_figures(output) if figures else None
    settings = {
        "generated": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
        "command": command, "workers": workers, "stop_time": stop_time, "step": step, "band": band,
        "path": "FMU co-simulation (orchestrator.master.run_ssp)" if cosim
        else "in-process reference loop (auv_cosim.closed_loop.run_reference)",
        "wall_time": _time.perf_counter() - t0,
    }
    _atomic_write_text(os.path.join(output, "metrics.csv"), metrics_csv(all_metrics))
    _atomic_write_text(os.path.join(output, "index.md"),
                       render_page(scenarios, outcomes_main, metrics, claims, settings, design_figures,
                                   diagnostic, diagnostic_claims, nmpc_rows, designs))
    return {"output": output, "metrics": metrics, "claims": claims, "outcomes": outcomes_main,
            "diagnostic_metrics": diagnostic, "diagnostic_claims": diagnostic_claims, "nmpc": nmpc_rows,
            "designs": designs,
            "seconds": _time.perf_counter() - t0}


# ------------------------------------------------------------------------------------------ references

def downsample(results: dict, interval: float = REFERENCE_INTERVAL, columns=REFERENCE_COLUMNS) -> dict:
    """Rows of ``results`` at multiples of ``interval`` (s), by integer step counting."""
    t = np.asarray(results["time"])
    step = float(t[1] - t[0])
    stride = int(round(interval / step))
    if stride < 1 or abs(stride * step - interval) > 1e-9:
        raise ValueError(f"reference interval {interval} s is not a whole number of steps of {step} s")
    out = {"time": t[::stride]}
    out.update({c: np.asarray(results[c])[::stride] for c in columns})
    return out


def write_reference(directory: str, name: str, results: dict, stop_time: float, step: float,
                    interval: float = REFERENCE_INTERVAL, reltol: float = REFERENCE_RELTOL) -> None:
    """``<name>_ref.csv`` (downsampled trajectory) and ``<name>_ref.opt`` (StartTime, StopTime, StepSize, RelTol)."""
    ref = downsample(results, interval)
    cols = list(ref)
    buf = io.StringIO()
    buf.write(",".join(f'"{c}"' for c in cols) + "\n")
    for row in zip(*(ref[c] for c in cols)):
        buf.write(",".join(f"{float(x):.12g}" for x in row) + "\n")
    _atomic_write_text(os.path.join(directory, f"{name}_ref.csv"), buf.getvalue())
    _atomic_write_text(os.path.join(directory, f"{name}_ref.opt"),
                       f"StartTime, 0.0\nStopTime, {stop_time!r}\nStepSize, {step!r}\nRelTol, {reltol!r}\n")


def read_reference(directory: str, name: str) -> tuple[dict, dict]:
    """``(options, columns)`` of a stored reference: options from the .opt, columns as arrays."""
    opts = {}
    with open(os.path.join(directory, f"{name}_ref.opt")) as fh:
        for line in fh:
            if line.strip():
                key, _, value = line.partition(",")
                opts[key.strip()] = float(value)
    with open(os.path.join(directory, f"{name}_ref.csv")) as fh:
        header = [h.strip().strip('"') for h in fh.readline().split(",")]
        data = np.loadtxt(fh, delimiter=",", ndmin=2)
    return opts, {h: data[:, i] for i, h in enumerate(header)}


@dataclass(frozen=True)
class SignalDeviation:
    """The largest difference of one signal from its stored reference, and the tolerance it is held to."""

    signal: str
    difference: float  #: |run - reference| at the worst sample (the signal's unit); nan when the run is NaN
    tolerance: float  #: reltol (1 + max|reference|), same unit
    time: float  #: s, time of the worst sample
    within: bool  #: every sample within the tolerance

    @property
    def ratio(self) -> float:
        """difference / tolerance: the measure by which signals of different units are ranked (inf for NaN)."""
        if not math.isfinite(self.difference):
            return math.inf
        return self.difference / self.tolerance if self.tolerance > 0.0 else math.inf

    def describe(self) -> str:
        return f"{self.signal}: |diff| {self.difference:.3g} > {self.tolerance:.3g} at t={self.time:g} s"


def reference_deviations(results: dict, reference: dict, reltol) -> tuple[list[SignalDeviation], str | None]:
    """Each reference column's largest |run - reference| over the samples both have, and a grid mismatch.

    Parameters
    ----------
    results : dict of arrays
        The run, ``"time"`` and at least the reference's columns, at a step
        that divides the reference's interval.
    reference : dict of arrays
        A stored reference (:func:`read_reference`).
    reltol : float or mapping
        Relative tolerance, one for all columns or ``{column: reltol}``; a
        column is held to ``reltol (1 + max|reference column|)``.

    Returns
    -------
    (deviations, grid)
        One :class:`SignalDeviation` per reference column, in its order,
        compared over the common leading samples; ``grid`` is ``None`` when the
        run has the reference's time grid, else one line saying how they
        differ (e.g. the run stopped at a collision the reference does not have).
    """
    interval = float(reference["time"][1] - reference["time"][0])
    run = downsample(results, interval, [c for c in reference if c != "time"])
    n = min(run["time"].size, reference["time"].size)
    grid = None
    if run["time"].shape != reference["time"].shape or not np.allclose(run["time"], reference["time"], atol=1e-9):
        grid = (f"time grid differs: {run['time'].size} rows to t={run['time'][-1]:g} s, reference "
                f"{reference['time'].size} rows to t={reference['time'][-1]:g} s")
        if not np.allclose(run["time"][:n], reference["time"][:n], atol=1e-9):
            return [], grid
    deviations = []
    for c, ref in reference.items():
        if c == "time":
            continue
        tolerance = (reltol[c] if hasattr(reltol, "keys") else reltol) * (1.0 + float(np.max(np.abs(ref))))
        err = np.abs(run[c][:n] - ref[:n])
        within = bool(np.all(err <= tolerance))  # also catches nan
        bad = np.flatnonzero(~np.isfinite(err))
        k = int(bad[0]) if bad.size else int(np.argmax(err))  # a NaN is the worst, from its first sample on
        worst = math.nan if bad.size else float(err[k])
        deviations.append(SignalDeviation(c, worst, tolerance, float(reference["time"][k]), within))
    return deviations, grid


def reference_mismatch(results: dict, reference: dict, reltol: float) -> list[str]:
    """Columns where |run - reference| > reltol (1 + max|reference column|), with the worst sample."""
    deviations, grid = reference_deviations(results, reference, reltol)
    if grid is not None:
        return [grid]
    return [d.describe() for d in deviations if not d.within]


def regenerate_references(directory: str = REFERENCE_DIRECTORY, scenario_dir: str = DEFAULT_DIRECTORY,
                          stop_time: float = DEFAULT_STOP_TIME, step: float = DEFAULT_STEP, workers: int = 2,
                          only: list | None = None, progress: bool | None = None) -> list[str]:
    """Rewrite the stored references from the in-process reference run; returns the scenario names written."""
    scenarios = _select(load_scenarios(scenario_dir), only)
    # an NMPC run falls back to the LQ law for a step over its wall-time limit, so its trajectory depends on the
    # machine's load: not a reference
    scenarios = {n: sv for n, sv in scenarios.items() if not _is_nmpc(sv[1])}
    outcomes = run_matrix(scenarios, stop_time, step, workers, progress=progress)
    written = []
    for name, o in outcomes.items():
        if o.results is None:
            continue  # e.g. a design that does not build yet: no reference to store
        # a run stopped by a collision is stored up to the collision (the test expects the same stop)
        write_reference(directory, name, o.results, stop_time, step)
        written.append(name)
    return written


# ---------------------------------------------------------------------------------------------- command

def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--output", "-o", default=DEFAULT_OUTPUT, help="report directory (default build/report)")
    parser.add_argument("--scenarios", default=DEFAULT_DIRECTORY, metavar="DIR", help="directory of scenario SSV files")
    parser.add_argument("--only", nargs="+", metavar="NAME", help="run only these scenarios")
    parser.add_argument("--stop-time", type=float, default=DEFAULT_STOP_TIME, help="stop time in s (default 100)")
    parser.add_argument("--step", type=float, default=DEFAULT_STEP, help="communication step in s (default 0.05)")
    parser.add_argument("--band", type=float, default=DEFAULT_BAND, help="convergence band on |y - y_d| in m")
    parser.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    parser.add_argument("--cosim", action="store_true", help="run the FMU co-simulation instead of the reference loop")
    parser.add_argument("--ssp", default=DEFAULT_SSP, help="system.ssp for --cosim (default build/system.ssp)")
    parser.add_argument("--no-figures", action="store_true", help="skip the per-scenario figures")
    parser.add_argument("--no-diagnostics", action="store_true",
                        help="skip the second run of the matrix without the propeller pitch moment")
    parser.add_argument("--regenerate-references", action="store_true",
                        help="rewrite tests/reference/<scenario>_ref.{csv,opt} instead of writing the report")
    parser.add_argument("--no-progress", action="store_true",
                        help="no progress bar (default: scenarios done / total on stderr when it is a terminal)")


def _command_line() -> str:
    prog = "auv-cosim" if os.path.basename(sys.argv[0]) == "auv-cosim" else "python -m orchestrator.report"
    return " ".join([prog] + sys.argv[1:])


def run_from_args(args) -> int:
    from orchestrator.errors import UserError

    if not (math.isfinite(args.stop_time) and args.stop_time > 0):
        raise UserError(f"--stop-time {args.stop_time!r} must be > 0 s")
    if not (math.isfinite(args.step) and 0 < args.step <= args.stop_time):
        raise UserError(f"--step {args.step!r} must be > 0 s and <= the stop time")
    if not (math.isfinite(args.band) and args.band > 0):
        raise UserError(f"--band {args.band!r} must be > 0 m")
    if args.workers < 1:
        raise UserError(f"--workers {args.workers!r} must be >= 1")
    from orchestrator.master import check_timing

    check_timing(args.stop_time, args.step, labels=("--stop-time", "--step", "output interval"))
    if not args.regenerate_references:
        check_output_directory(args.output, "--output")
    try:
        if args.regenerate_references:
            written = regenerate_references(REFERENCE_DIRECTORY, args.scenarios, args.stop_time, args.step,
                                            args.workers, args.only, progress=False if args.no_progress else None)
            print(f"wrote {len(written)} references to {os.path.relpath(REFERENCE_DIRECTORY)}")
            return 0
        summary = build_report(args.output, args.scenarios, args.stop_time, args.step, args.workers, args.cosim,
                               args.band, args.only, not args.no_figures, diagnose=not args.no_diagnostics, ssp_path=args.ssp,
                               command=_command_line(), progress=False if args.no_progress else None)
    except ValueError as exc:
        raise UserError(str(exc)) from None
    except OSError as exc:
        raise UserError(f"--output {args.output}: cannot write the report: {exc.strerror or exc}"
                        + (f" ({exc.filename})" if exc.filename else "")) from None
    except ImportError as exc:
        if args.cosim:
            raise UserError(f"--cosim needs orchestrator.master.run_ssp, which is not available: {exc}") from None
        raise
    failed = [n for n, o in summary["outcomes"].items() if o.error]
    print(f"report written to {os.path.join(summary['output'], 'index.md')} in {summary['seconds']:.0f} s"
          + (f"; {len(failed)} scenario(s) failed: {', '.join(failed)}" if failed else ""))
    for c in summary["claims"]:
        print(f"  {c.verdict:>14}: {c.title} ({c.summary})")
    return 0


def check_output_directory(path: str, option: str) -> None:
    """``path`` is a directory that exists or can be made, and is writable; else one :class:`UserError`."""
    from orchestrator.errors import UserError

    if os.path.exists(path) and not os.path.isdir(path):
        raise UserError(f"{option} {path}: exists and is not a directory")
    try:
        os.makedirs(path, exist_ok=True)
    except OSError as exc:
        raise UserError(f"{option} {path}: cannot create the directory: {exc.strerror or exc}") from None
    if not os.access(path, os.W_OK | os.X_OK):
        raise UserError(f"{option} {path}: the directory is not writable")


def main(argv=None) -> int:
    from orchestrator.errors import UserError

    parser = argparse.ArgumentParser(prog="python -m orchestrator.report", description=__doc__.splitlines()[0])
    add_arguments(parser)
    args = parser.parse_args(argv)
    try:
        return run_from_args(args)
    except UserError as exc:
        sys.stderr.write(f"report: error: {exc}\n")
        return exc.exit_code


if __name__ == "__main__":
    sys.exit(main())
