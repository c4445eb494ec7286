"""``auv-cosim regress``: the scenario matrix against the stored references with other FMUs in the loop.

The detuned controller is a copy of the native controller.fmu whose declared
start value of ``beta_max`` (its wing-angle saturation, 90 deg) is 0.25 rad,
written into modelDescription.xml by the test.  Regress applies a replaced
FMU's declared start values, then the scenario's (every scenario sets R_c, so
a changed R_c start alone changes nothing: checked too).  Which scenarios it
affects and by how much is predicted independently with the in-process
reference loop (no FMU): a saturation at 0.25 rad changes exactly the runs
whose |beta| exceeds 0.25 rad somewhere.
"""

from __future__ import annotations

import re
import shutil
import xml.etree.ElementTree as ET
import zipfile

import numpy as np
import pytest

from auv_cosim.closed_loop import run_reference
from auv_cosim.faults import RunStopped
from auv_cosim.parameters import coerce
from auv_cosim.scenarios import load_scenarios
from orchestrator import regress
from orchestrator.cli import main as _main
from orchestrator.report import REFERENCE_COLUMNS, Outcome, downsample, read_reference
from orchestrator.resources import reference_dir

SCENARIOS = load_scenarios()
#: The scenarios with a stored reference (one being added may not have one yet: regress skips it).
REFERENCED = {n for n in SCENARIOS if (reference_dir() / f"{n}_ref.csv").exists()}
DETUNED_BETA_MAX = 0.25  #: rad, the detuned controller's saturation
#: fig07: saturates (max|beta| 0.36 rad); fig08: never reaches 0.25 rad; fig24: the scenario sets beta_max = 10 deg
#: itself, which wins over the FMU's start value; fig32: the reference hits the floor at 32 s, the saturated loop
#: does not.
DETUNED_SUBSET = ("fig07", "fig08", "fig24", "fig32")


def main(argv) -> int:
    try:
        return _main(argv)
    except SystemExit as exc:
        return exc.code


def _rewrite_model_description(src, dst, transform):
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml":
                data = transform(data.decode()).encode()
            zout.writestr(item, data)
    return dst


def _with_start(src, dst, name, value):
    def transform(text):
        new, count = re.subn(rf'(<ScalarVariable name="{name}"[^>]*>\s*<Real start=")[^"]*', rf"\g<1>{value}", text)
        assert count == 1, name
        return new

    return _rewrite_model_description(src, dst, transform)


@pytest.fixture(scope="module")
def detuned_controller(native_fmus, tmp_path_factory):
    return _with_start(native_fmus["controller"], tmp_path_factory.mktemp("detuned") / "controller.fmu",
                       "beta_max", repr(DETUNED_BETA_MAX))


def _monolithic(name, **controller):
    """The in-process reference loop of a scenario with controller overrides: (results, stopped)."""
    values = {c: coerce(c, SCENARIOS[name][1][c]) for c in ("plant", "estimator", "controller")}
    values["controller"].update(controller)
    try:
        return run_reference(values["plant"], values["estimator"], values["controller"], 100.0, 0.05), False
    except RunStopped as exc:
        return exc.results, True


def _expected_worst(name, results):
    """(signal, |diff|, t) of the reference signal furthest from ``results`` relative to its tolerance."""
    opts, ref = read_reference(str(reference_dir()), name)
    run = downsample(results, 0.5, REFERENCE_COLUMNS)
    n = min(run["time"].size, ref["time"].size)
    best = None
    for column in REFERENCE_COLUMNS:
        err = np.abs(run[column][:n] - ref[column][:n])
        ratio = err.max() / (opts["RelTol"] * (1.0 + np.max(np.abs(ref[column]))))
        if best is None or ratio > best[0]:
            best = (ratio, column, float(err.max()), float(ref["time"][int(np.argmax(err))]))
    return best[1:]


def _table_rows(out: str) -> dict:
    rows = {}
    for line in out.splitlines():
        cells = line.split()
        if cells and cells[0] in SCENARIOS and len(cells) >= 10:
            rows[cells[0]] = cells
    return rows


# ------------------------------------------------------------------------------------------------ whole matrix

@pytest.mark.slow
def test_unchanged_fmus_pass_every_scenario_on_the_embedded_cluster(system_ssp, tmp_path, capsys):
    junit = tmp_path / "ci" / "regress.xml"
    rc = main(["regress", str(system_ssp), "--workers", "2", "--junit", str(junit)])
    out = capsys.readouterr().out
    assert rc == 0, out
    rows = _table_rows(out)
    assert set(rows) == set(SCENARIOS) and len(REFERENCED) >= 34
    assert {n for n, cells in rows.items() if cells[1] == "skipped"} == set(SCENARIOS) - REFERENCED
    rows = {n: cells for n, cells in rows.items() if n in REFERENCED}
    for name, cells in rows.items():
        assert cells[1] == "pass", cells
        difference, tolerance = float(cells[4]), float(cells[5])
        assert difference < 0.1 * tolerance, cells  # measured: at most 4.3e-8 against 1.6e-6 (fault_*, theta_hat)
    assert f"{len(rows)}/{len(rows)} scenarios pass" in out and "embedded Dask cluster (2 workers)" in out
    suite = ET.parse(junit).getroot().find("testsuite")
    assert suite.get("tests") == str(len(SCENARIOS)) and suite.get("failures") == "0" and suite.get("errors") == "0"
    assert suite.get("skipped") == str(len(SCENARIOS) - len(REFERENCED))
    assert {case.get("name") for case in suite.iter("testcase") if case.find("skipped") is None} == set(rows)
    # floor contact where the reference has it (Fig. 32 and the FW-LQG scenarios), nowhere else
    assert {n for n, cells in rows.items() if cells[9] == "yes"} == {"fig32", "fw_line", "fw_parabola", "fw_sinusoid"}


@pytest.mark.slow
def test_native_controller_passes_the_whole_matrix_on_a_given_scheduler(system_ssp, native_fmus, capsys):
    from orchestrator.sweep import local_cluster

    with local_cluster(2) as cluster:
        rc = main(["regress", str(system_ssp), "--replace", f"controller={native_fmus['controller']}",
                   "--scheduler", cluster.scheduler_address])
    out = capsys.readouterr().out
    assert rc == 0, out
    rows = _table_rows(out)
    assert set(rows) == set(SCENARIOS)
    assert all(cells[1] == ("pass" if name in REFERENCED else "skipped") for name, cells in rows.items())
    assert f"Dask scheduler {cluster.scheduler_address}" in out
    assert not any(line.startswith("note:") for line in out.splitlines())  # it has every parameter


# ------------------------------------------------------------------------------------------------ detuned

@pytest.mark.slow
def test_detuned_controller_fails_the_affected_scenarios_naming_the_worst_deviation(
        system_ssp, detuned_controller, tmp_path, capsys):
    junit, summary = tmp_path / "regress.xml", tmp_path / "summary" / "regress.md"
    rc = main(["regress", str(system_ssp), "--replace", f"controller={detuned_controller}", "--scenarios",
               *DETUNED_SUBSET, "--serial", "--junit", str(junit), "--markdown", str(summary)])
    out = capsys.readouterr().out
    assert rc == 1, out
    rows = _table_rows(out)

    # independently: the reference loop without FMUs, with the saturation the detuned FMU declares
    affected = set()
    for name in DETUNED_SUBSET:
        untouched, _ = _monolithic(name)
        if np.max(np.abs(untouched["beta"])) > DETUNED_BETA_MAX:
            affected.add(name)
    assert affected == {"fig07", "fig32"}  # fig24's own beta_max (10 deg) wins over the FMU's start value
    assert {n for n, cells in rows.items() if cells[1] == "FAIL"} == affected
    assert {n for n, cells in rows.items() if cells[1] == "pass"} == set(DETUNED_SUBSET) - affected

    cases = {case.get("name"): case for case in ET.parse(junit).getroot().iter("testcase")}
    assert set(cases) == set(DETUNED_SUBSET)
    saturated, stopped = _monolithic("fig07", beta_max=DETUNED_BETA_MAX)
    assert not stopped and np.max(np.abs(saturated["beta"])) == pytest.approx(DETUNED_BETA_MAX, abs=1e-12)
    signal, difference, at = _expected_worst("fig07", saturated)
    failure = cases["fig07"].find("failure")
    assert failure is not None and cases["fig08"].find("failure") is None
    assert failure.get("message") == f"{signal}: |diff| {difference:.3g} > " + failure.get("message").split("> ")[1]
    assert f"at t={at:g} s" in failure.get("message") and difference > 0.05
    assert rows["fig07"][2:4] == [signal, f"{at:g}"]
    # fig32: the reference hits the floor at 32 s, the saturated loop does not; both are named
    _, stopped_detuned = _monolithic("fig32", beta_max=DETUNED_BETA_MAX)
    assert not stopped_detuned and rows["fig32"][9:] == ["yes", "->", "no"]
    text = cases["fig32"].find("failure").text
    assert "time grid differs" in text and "collision: reference yes, run no" in text

    page = summary.read_text()
    assert "## Failing scenarios" in page and "![fig07" in page and "![fig08" not in page
    for name in affected:
        png = summary.parent / "regress_figures" / f"{name}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_changed_r_c_start_value_is_overridden_by_the_scenario(system_ssp, native_fmus, tmp_path, capsys):
    # every scenario sets controller.R_c: the FMU's own start value only holds where a scenario is silent
    assert all("R_c" in values["controller"] for _d, values in SCENARIOS.values())
    fmu = _with_start(native_fmus["controller"], tmp_path / "controller.fmu", "R_c", "300.0")
    rc = main(["regress", str(system_ssp), "--replace", f"controller={fmu}", "--scenarios", "fig07", "--serial"])
    out = capsys.readouterr().out
    assert rc == 0 and _table_rows(out)["fig07"][1] == "pass", out


# ------------------------------------------------------------------------------------------------ bad input

@pytest.mark.parametrize("transform,expected", [
    (lambda t: t.replace('<ScalarVariable name="nu"', '<ScalarVariable name="nu_cmd"'), "missing nu"),
    (lambda t: re.sub(r'(<ScalarVariable name="beta" .*?unit=")rad', r"\1deg", t, count=1, flags=re.S),
     "beta has unit deg, expected rad"),
])
def test_foreign_controller_that_does_not_fit_is_one_line_exit_2(system_ssp, native_fmus, tmp_path, capsys,
                                                                 transform, expected):
    fmu = _rewrite_model_description(native_fmus["controller"], tmp_path / "foreign.fmu", transform)
    rc = main(["regress", str(system_ssp), "--replace", f"controller={fmu}", "--junit", str(tmp_path / "r.xml")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1, err
    assert err[0] == f"auv-cosim regress: error: --replace controller={fmu}: does not fit the system: {expected}"
    assert not (tmp_path / "r.xml").exists()  # nothing ran, nothing written


def test_foreign_controller_without_a_scenario_parameter_is_one_line_exit_2(system_ssp, native_fmus, tmp_path,
                                                                          capsys):
    # a controller that names its weight otherwise cannot take the scenarios' R_c (nor the SSD's bound fig07 one)
    fmu = _rewrite_model_description(native_fmus["controller"], tmp_path / "foreign.fmu",
                                     lambda t: t.replace('<ScalarVariable name="R_c"', '<ScalarVariable name="Rc_weight"'))
    rc = main(["regress", str(system_ssp), "--replace", f"controller={fmu}", "--scenarios", "fig07", "fig08"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and err == [f"auv-cosim regress: error: --replace controller={fmu}: has no parameter R_c (set by "
                               "fig07, fig08, the SSD's bindings); the scenario's parameters are set by name"], err


@pytest.mark.parametrize("argv,expected", [
    (["--scenarios", "fig9*"], "--scenarios 'fig9*' matches no scenario; known: fault_combined"),
    (["--tolerance", "beta=-1"], "--tolerance 'beta=-1': '-1' is not a number >= 0"),
    (["--tolerance", "speed=1"], "unknown name 'speed'; allowed: reltol, a signal (x_c"),
    (["--replace", "autopilot=x.fmu"], "no component 'autopilot'"),
    (["--workers", "0"], "--workers 0: must be >= 1"),
    (["--references", "/nonexistent/refs"], "--references /nonexistent/refs: no such directory"),
    (["--scheduler", "nonsense"], "--scheduler nonsense: cannot connect: missing port number"),
])
def test_bad_input_is_one_line_exit_2(system_ssp, capsys, argv, expected):
    rc = main(["regress", str(system_ssp), *argv])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and expected in err[0], err


def test_missing_ssp_is_one_line_exit_2(tmp_path, capsys):
    assert main(["regress", str(tmp_path / "system.ssp")]) == 2
    assert capsys.readouterr().err.strip() == (f"auv-cosim regress: error: {tmp_path / 'system.ssp'} not found: "
                                               "run 'auv-cosim build' first")


# ------------------------------------------------------------------------------------------------ comparison

def _stored(name):
    return read_reference(str(reference_dir()), name)


def test_metric_deltas_are_the_reports_metrics_of_run_and_reference():
    from auv_cosim.metrics import run_metrics

    results, _ = _monolithic("fig07", beta_max=DETUNED_BETA_MAX)
    opts, ref = _stored("fig07")
    verdict = regress.compare("fig07", Outcome("fig07", results, None, 0.0), (opts, ref), regress.Tolerances(), 10.0)
    assert verdict.verdict == regress.FAIL
    on_grid = downsample(results, 0.5, ("altitude", "altitude_error", "beta"))
    of_run = run_metrics(on_grid)
    of_reference = run_metrics({"time": ref["time"], "altitude_error": ref["altitude_error"], "beta": ref["beta"],
                                "altitude": ref["altitude_error"] + 10.0})
    for metric in regress.COMPARED_METRICS:
        assert verdict.metrics[metric].delta == pytest.approx(of_run[metric] - of_reference[metric], abs=1e-12)
    # the saturated loop deviates further from y_d: max|e| up, clearance down by the same (a descent)
    assert verdict.metrics["max_abs_altitude_error"].delta == pytest.approx(0.113, abs=5e-4)
    assert verdict.metrics["min_altitude"].delta == pytest.approx(-verdict.metrics["max_abs_altitude_error"].delta)


def test_tolerances_select_what_is_compared():
    results, _ = _monolithic("fig07", beta_max=DETUNED_BETA_MAX)
    stored = _stored("fig07")
    outcome = Outcome("fig07", results, None, 0.0)

    def verdict(*items):
        return regress.compare("fig07", outcome, stored, regress.parse_tolerances(items), 10.0)

    # trajectories off, the report's metrics at 0.2 m / 1 s: the saturated loop keeps the performance
    loose = verdict("reltol=inf", "max_abs_altitude_error=0.2", "min_altitude=0.2", "convergence_time=1")
    assert loose.passed, loose.problems
    tight = verdict("reltol=inf", "max_abs_altitude_error=0.1", "min_altitude=0.2")
    assert not tight.passed and [p.split(":")[0] for p in tight.problems] == ["max_abs_altitude_error"]
    # one signal's tolerance: beta alone held to the stored RelTol
    only_beta = verdict("reltol=inf", *[f"{m}=inf" for m in regress.COMPARED_METRICS], "beta=1e-6")
    assert [p.split(":")[0] for p in only_beta.problems] == ["beta"]
    assert regress.parse_tolerances(["reltol=1e-4", "beta=1e-3"]).signal_reltol("beta", 1e-6) == 1e-3
    assert regress.parse_tolerances(["reltol=1e-4"]).signal_reltol("u", 1e-6) == 1e-4
    assert regress.parse_tolerances([]).signal_reltol("u", 1e-6) == 1e-6


def test_unchanged_run_passes_and_a_run_without_results_is_an_error():
    results, _ = _monolithic("fig08")
    verdict = regress.compare("fig08", Outcome("fig08", results, None, 0.0), _stored("fig08"), regress.Tolerances(),
                              10.0)
    assert verdict.passed and verdict.worst.difference < 1e-9 and verdict.metrics["convergence_time"].delta == 0.0
    failed = regress.compare("fig08", Outcome("fig08", None, "UserError: controller: initialisation failed", 0.1),
                             _stored("fig08"), regress.Tolerances(), 10.0)
    assert failed.verdict == regress.ERROR and failed.problems == ["run failed: UserError: controller: "
                                                                   "initialisation failed"]


def test_scenario_selection_by_glob_patterns():
    chosen = regress.select_scenarios(SCENARIOS, ["fw_*", "fig0[37]"])
    assert list(chosen) == ["fig03", "fig07", "fw_line", "fw_parabola", "fw_sinusoid"]
    assert list(regress.select_scenarios(SCENARIOS, None)) == sorted(SCENARIOS)


# ------------------------------------------------------------------------------------------------ update

@pytest.mark.slow
def test_update_rewrites_what_moved_and_says_so(system_ssp, detuned_controller, tmp_path, capsys):
    references = tmp_path / "references"
    references.mkdir()
    for name in ("fig07", "fig08"):
        for suffix in ("csv", "opt"):
            shutil.copy(reference_dir() / f"{name}_ref.{suffix}", references)
    kept_before = (references / "fig08_ref.csv").read_bytes()
    # without a reference a scenario is skipped, not run
    junit = tmp_path / "skipped.xml"
    assert main(["regress", str(system_ssp), "--scenarios", "fig12", "--references", str(references), "--serial",
                 "--junit", str(junit)]) == 0
    out = capsys.readouterr().out
    assert _table_rows(out)["fig12"][1:3] == ["skipped", "-"] and "0/0 scenarios pass, 0 fail, 1 skipped" in out
    case = ET.parse(junit).getroot().find("testsuite/testcase")
    assert case.get("name") == "fig12" and case.find("skipped").get("message").startswith("no stored reference")
    argv = ["regress", str(system_ssp), "--replace", f"controller={detuned_controller}", "--scenarios", "fig07",
            "fig08", "fig12", "--references", str(references), "--serial"]
    rc = main(argv + ["--update"])
    out = capsys.readouterr().out
    assert rc == 0, out
    rows = _table_rows(out)
    assert [rows[n][1] for n in ("fig07", "fig08", "fig12")] == ["written", "kept", "new"]
    saturated, _ = _monolithic("fig07", beta_max=DETUNED_BETA_MAX)
    signal, difference, at = _expected_worst("fig07", saturated)  # against the shipped (old) reference
    assert rows["fig07"][2:5] == [signal, f"{at:g}", f"{difference:.4g}"]
    assert "references: 2 written (fig07, fig12), 1 unchanged within tolerance and kept" in out
    assert (references / "fig08_ref.csv").read_bytes() == kept_before
    assert (references / "fig07_ref.opt").read_text() == (reference_dir() / "fig07_ref.opt").read_text()
    opts, new = read_reference(str(references), "fig07")
    expected = downsample(saturated, 0.5)
    for column in REFERENCE_COLUMNS:
        assert np.all(np.abs(new[column] - expected[column]) <= 1e-9 * (1 + np.abs(expected[column]))), column
    # and from now on the detuned controller is the reference
    assert main(argv) == 0
    assert all(cells[1] == "pass" for cells in _table_rows(capsys.readouterr().out).values())
