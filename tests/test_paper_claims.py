"""The paper's claims (Sec. 5.2, 6.2, App. C) that hold in our runs, asserted on run_metrics.

Only claims that hold are asserted here; those that do not (maximum deviation
halved in every pair, linear design converging with beta saturated, max|beta|
falling with u0, better f estimates) are findings on the report page
(``auv-cosim report``, docs/report.md), not tests to bend.  Where a claim
holds only on part of the matrix, the part is named with the reason.
"""

import math

import pytest

from auv_cosim.metrics import run_metrics
from orchestrator.report import PAIRS, SPEED_FAMILIES

pytestmark = pytest.mark.slow

#: Pairs on floors that excite beta (line, sinusoid); the parabola runs stay within ~1 deg of beta.
EXCITED_PAIRS = [(a, b) for a, b in PAIRS if a not in ("fig04", "fig14", "fig20", "fig26")]


@pytest.fixture(scope="module")
def metrics(reference_matrix_runs):
    outcomes = {n: o for n, o in reference_matrix_runs.items() if n.startswith("fig")}
    assert all(o.results is not None for o in outcomes.values()), {n: o.error for n, o in outcomes.items()}
    return {n: run_metrics(o.results) for n, o in outcomes.items()}


@pytest.mark.parametrize("lin, ekf", PAIRS)
def test_ekf_converges_at_least_twice_as_fast(metrics, lin, ekf):
    # paper: "approximately three times"; we measure 2.1x to 17x, or the linear run never converges
    t_lin, t_ekf = metrics[lin]["convergence_time"], metrics[ekf]["convergence_time"]
    assert math.isfinite(t_ekf)
    assert t_lin >= 2.0 * t_ekf


@pytest.mark.parametrize("lin, ekf", PAIRS)
def test_ekf_lowers_rms_and_maximum_altitude_deviation(metrics, lin, ekf):
    # holds in every pair; "at least halved" (the paper's wording) only in 5 of 14, see the report
    assert metrics[ekf]["rms_altitude_error"] < metrics[lin]["rms_altitude_error"]
    assert metrics[ekf]["max_abs_altitude_error"] < metrics[lin]["max_abs_altitude_error"]
    assert metrics[ekf]["min_altitude"] > metrics[lin]["min_altitude"]


@pytest.mark.parametrize("lin, ekf", PAIRS)
def test_ekf_estimates_w_and_q_better(metrics, lin, ekf):
    # the paper's reason for the chattering-free beta: better estimates of w and q
    for x in ("w", "q", "theta"):
        assert metrics[ekf][f"rms_{x}_estimation_error"] < metrics[lin][f"rms_{x}_estimation_error"], x


@pytest.mark.parametrize("lin, ekf", EXCITED_PAIRS)
def test_ekf_removes_the_chattering_of_beta(metrics, lin, ekf):
    assert metrics[ekf]["beta_total_variation_rate"] <= 0.5 * metrics[lin]["beta_total_variation_rate"]
    assert metrics[ekf]["beta_reversal_rate"] < metrics[lin]["beta_reversal_rate"]


@pytest.mark.parametrize("name", ["fig25", "fig27"])
def test_ekf_design_converges_with_beta_saturated_at_10_deg(metrics, name):
    m = metrics[name]
    assert m["max_abs_beta"] <= math.radians(10.0) + 1e-12
    assert math.isfinite(m["convergence_time"]) and m["min_altitude"] > 0.0


@pytest.mark.parametrize("family", sorted(SPEED_FAMILIES))
def test_higher_speed_lowers_the_rms_wing_angle(metrics, family):
    rms = [metrics[SPEED_FAMILIES[family][u]]["rms_beta"] for u in (1, 2, 3)]
    assert rms[0] > rms[1] > rms[2]


@pytest.mark.parametrize("family", [("linear", "line"), ("linear", "parabola"), ("EKF", "line"), ("EKF", "sinusoid")])
def test_higher_speed_converges_sooner(metrics, family):
    # not on the linear sinusoid (25 s at 1 m/s, 95 s at 2 m/s); EKF parabola never leaves the band
    t = [metrics[SPEED_FAMILIES[family][u]]["convergence_time"] for u in (1, 2, 3)]
    assert t[0] > t[1] > t[2]


@pytest.mark.parametrize("family", [f for f in sorted(SPEED_FAMILIES) if f != ("EKF", "parabola")])
def test_maximum_deviation_does_not_depend_on_speed(metrics, family):
    # within 20 % of the u0 = 2 m/s value; not on the EKF parabola (0.17 / 0.21 / 0.25 m)
    dev = [metrics[SPEED_FAMILIES[family][u]]["max_abs_altitude_error"] for u in (1, 2, 3)]
    assert all(abs(d - dev[1]) <= 0.2 * dev[1] for d in dev)


def test_halved_coefficients_break_the_linear_design_not_the_ekf(metrics):
    lin, ekf = metrics["fig32"], metrics["fig33"]
    assert lin["min_altitude"] <= 0.0 and math.isinf(lin["convergence_time"])  # hits the floor
    assert ekf["min_altitude"] > 8.0 and math.isfinite(ekf["convergence_time"])


@pytest.mark.parametrize("lin, ekf", [("fig28", "fig29"), ("fig30", "fig31")])
def test_ekf_handles_the_initial_offset_better(metrics, lin, ekf):
    assert metrics[ekf]["convergence_time"] < metrics[lin]["convergence_time"]
    assert metrics[ekf]["max_abs_altitude_error"] < metrics[lin]["max_abs_altitude_error"]


@pytest.mark.xfail(reason="FW-LQG with the Figure 6 basic weights (F1 low-pass corner 0.01 rad/s) hardly moves the "
                          "wing (max|beta| ~1 deg) and hits the floor at t = 10-25 s; see docs/report.md", strict=False)
@pytest.mark.parametrize("name", ["fw_line", "fw_parabola", "fw_sinusoid"])
def test_fw_lqg_design_follows_the_floor(name, reference_matrix_runs):
    outcome = reference_matrix_runs[name]
    assert outcome.results is not None and outcome.stopped is None, outcome.stopped or outcome.error
    m = run_metrics(outcome.results)
    assert m["min_altitude"] > 0.0 and math.isfinite(m["convergence_time"])


def test_report_page_states_every_claim_with_a_verdict(tmp_path):
    from orchestrator.report import HOLDS, build_report

    summary = build_report(str(tmp_path), only=["fig03", "fig07", "fig32", "fig33"], workers=1, figures=False,
                           diagnose=False)
    page = (tmp_path / "index.md").read_text()
    assert "| claim | paper's figures | our numbers | verdict |" in page
    verdicts = {c.title: c.verdict for c in summary["claims"]}
    assert verdicts["EKF convergence about 3x faster"] == HOLDS
    assert verdicts["Halved coefficients: the linear design fails, the EKF design holds"] == HOLDS
    assert "fig32 (linear)" in page and "(hit the floor)" in page and "](figures/" not in page  # no figures
    assert "**fig03 (linear) vs fig07 (EKF)**" in page
    header = (tmp_path / "metrics.csv").read_text().splitlines()[0].split(",")
    assert header[:3] == ["scenario", "band", "max_abs_altitude_error"]


@pytest.mark.parametrize("argv, message", [
    (["report", "--only", "fig03", "nope"], "unknown scenario(s) nope"),
    (["report", "--band", "0"], "--band 0.0 must be > 0 m"),
    (["report", "--cosim", "--ssp", "/nonexistent/system.ssp", "--only", "fig03"], "--cosim needs /nonexistent"),
    (["report", "--regenerate-references", "--only", "nope"], "unknown scenario(s) nope"),
])
def test_report_command_bad_input_is_one_line(capsys, argv, message):
    from orchestrator.cli import main

    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err and "Traceback" not in err
