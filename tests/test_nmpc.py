"""controller.kind = nmpc (auv_cosim/nmpc.py): prediction, sensitivities, QP, constraints, fallback, FMU."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg

from auv_cosim import nmpc
from auv_cosim.closed_loop import run_reference
from auv_cosim.linearisation import true_linear_model
from auv_cosim.parameters import make_controller
from auv_cosim.scenarios import load_scenario
from auv_cosim.seabed import make_profile
from auv_cosim.altimeter import altimeter_reading
from auv_cosim.vehicle import VehicleDynamics, VehicleParams, trim_propeller_rate


def _law(**overrides):
    values = {"kind": "nmpc", **overrides}
    return make_controller(values)


def test_prediction_equals_the_plant_over_an_inclined_line():
    """The floor-relative prediction (Eqs. 13, 11 with f = 0) against the vehicle and the altimeter's geometry."""
    controller = _law(nmpc_substep=0.05, nmpc_interval=0.25, nmpc_horizon=12)
    law = controller.nmpc
    vehicle = VehicleParams()
    dynamics = VehicleDynamics(vehicle)
    nu = trim_propeller_rate(vehicle, 2.0)
    line = make_profile("line", slope=0.3, z0=0.0)
    state = (2.0, 0.1, -0.05, 0.0, -12.0, 0.2)
    first = altimeter_reading(line, state[3], state[4], 0.0, 0.0)
    rng = np.random.default_rng(4)
    betas = rng.uniform(-0.3, 0.3, law.n)
    law.durations[:] = 0.25
    law.durations[0] = 0.05
    law._set_substeps()
    z0 = np.array([state[0], state[1], state[2], state[5], state[5] - first.theta_star, first.altitude - 10.0,
                   0.0])
    predicted = law.predicted_trajectory(z0, betas, nu)
    s = state
    for i, (beta, duration) in enumerate(zip(betas, law.durations)):
        s = dynamics.integrate(s, beta, nu, duration, 0.05)
        reading = altimeter_reading(line, s[3], s[4], 0.0, 0.0)
        assert predicted[i + 1, nmpc.K_INDEX] == pytest.approx(reading.altitude - 10.0, abs=1e-9)
        assert predicted[i + 1, 4] == pytest.approx(s[5] - reading.theta_star, abs=1e-12)
        np.testing.assert_allclose(predicted[i + 1, :3], s[:3], atol=1e-12)


def test_sensitivities_equal_central_differences_of_the_prediction():
    law = _law().nmpc
    rng = np.random.default_rng(7)
    z0 = np.array([2.0, 0.2, -0.1, 0.1, -0.2, 1.5, 0.3])
    betas = rng.uniform(-0.4, 0.4, law.n)
    nu = 5.45
    law.linearise(z0, betas, nu)
    gk = law._gk.copy()
    for j in range(law.n):
        step = 1e-6
        plus, minus = betas.copy(), betas.copy()
        plus[j] += step
        minus[j] -= step
        column = (law.predicted_trajectory(z0, plus, nu)[1:, nmpc.K_INDEX]
                  - law.predicted_trajectory(z0, minus, nu)[1:, nmpc.K_INDEX]) / (2 * step)
        np.testing.assert_allclose(gk[:, j], column, rtol=1e-5, atol=1e-7)


def test_interior_point_qp_agrees_with_qpoases():
    """The compiled QP solver against qpOASES (CasADi) on the NMPC's own QPs from random states."""
    law = _law(beta_max=math.radians(10.0)).nmpc
    rng = np.random.default_rng(11)
    for _ in range(30):
        x_hat = rng.normal(0.0, [0.3, 0.3, 0.5, 3.0, 0.5])
        z0 = law.initial_state(x_hat, 2.0)
        betas = rng.uniform(-0.17, 0.17, law.n)
        law.linearise(z0, betas, 5.45)
        data = law.qp_data(betas, float(rng.uniform(-0.17, 0.17)))
        law.qp_plugin = nmpc.INTERIOR_POINT
        ours = law._solve_qp(data, 1.0)
        law.qp_plugin = "qpoases"
        theirs = law._solve_qp(data, 1.0)
        law.qp_plugin = nmpc.INTERIOR_POINT

        def cost(x):
            return 0.5 * x @ data["h"] @ x + data["g"] @ x

        G, h = nmpc.inequality_form(data)
        assert np.all(G @ ours <= h + 1e-9)
        assert cost(ours) == pytest.approx(cost(theirs), rel=1e-7, abs=1e-9)
        np.testing.assert_allclose(ours, theirs, atol=2e-4)


def test_small_signal_first_move_is_the_lq_law_of_the_true_linearisation():
    """Fine intervals, no rate weight, constraints inactive: the first move tends to -R^-1 B^T P x (CARE)."""
    controller = _law(nmpc_interval=0.05, nmpc_horizon=120, nmpc_weight_beta_rate=0.0, nmpc_beta_rate_max=50.0,
                      nmpc_weight_beta=30.0, nmpc_time_limit=5.0)
    law = controller.nmpc
    model = true_linear_model(VehicleParams(), 2.0)
    P = scipy.linalg.solve_continuous_are(model.A, model.B, model.C.T @ model.C, np.array([[30.0]]))
    gain = -(model.B.T @ P).ravel() / 30.0
    x_hat = np.array([0.002, -0.001, 0.003, 0.02, 0.001])
    nu = trim_propeller_rate(VehicleParams(), 2.0)
    beta = law.step(0.05, x_hat, 2.0, nu, float(gain @ x_hat), 0.0)
    # the RTI iterates on successive steps: repeat the same step from the same state a few times
    for _ in range(5):
        law.durations[:] = 0.05
        beta = law.step(0.05, x_hat, 2.0, nu, float(gain @ x_hat), 0.0)
    # the propeller's pitch moment (in the prediction, not in the linearisation) shifts the move by its trim
    from auv_cosim.linearisation import propeller_moment_trim

    x_0, beta_0 = propeller_moment_trim(VehicleParams(), 2.0)
    expected = beta_0 + gain @ (x_hat - x_0)
    assert beta == pytest.approx(expected, rel=0.05)


@pytest.mark.slow
def test_nmpc_respects_its_constraints_at_every_step():
    description, values = load_scenario("nmpc_line_saturated")
    controller = dict(values["controller"], nmpc_time_limit=10.0)  # no fallback: every step is the NMPC's own
    results = run_reference(values["plant"], values["estimator"], controller, 40.0, 0.05)
    beta = results["beta"]
    beta_max = controller["beta_max"]
    rate_max = make_controller(controller).nmpc.params.nmpc_beta_rate_max
    assert results["nmpc_fallbacks"][-1] == 0
    assert np.all(np.abs(beta) <= beta_max * (1 + 1e-12))
    assert np.max(np.abs(beta)) == pytest.approx(beta_max, rel=1e-9)  # the limit is reached: the test means something
    assert np.all(np.abs(np.diff(beta)) <= rate_max * 0.05 * (1 + 1e-9))
    assert np.max(np.abs(np.diff(beta))) > 0.5 * rate_max * 0.05
    assert np.min(results["altitude"]) > 2.0  # the clearance constraint (soft) is never needed, and never broken
    assert np.all(results["solve_time"][1:] > 0.0)


def test_impossible_time_limit_falls_back_to_the_lq_law_and_says_so():
    description, values = load_scenario("nmpc_line_saturated")
    controller = dict(values["controller"], nmpc_time_limit=1e-9)
    results = run_reference(values["plant"], values["estimator"], controller, 10.0, 0.05)
    steps = len(results["time"]) - 1
    assert results["nmpc_fallbacks"][-1] == steps
    np.testing.assert_array_equal(results["nmpc_fallbacks"], np.arange(steps + 1))
    # the LQ law, saturated and rate-limited, computed here from the LQG/LTR controller of the same design
    lq = make_controller(dict(values["controller"], kind="lqg_ltr"))
    rate = make_controller(controller).nmpc.params.nmpc_beta_rate_max * 0.05
    estimates = np.column_stack([results[n] for n in ("w_hat", "q_hat", "theta_hat", "k_hat", "x_f_hat")])
    beta = 0.0
    for k in range(steps):
        unsaturated = float(lq.K @ estimates[k + 1])
        beta = min(lq.beta_max, max(-lq.beta_max, min(beta + rate, max(beta - rate, unsaturated))))
        assert results["beta"][k + 1] == pytest.approx(beta, abs=1e-15)
    law = make_controller(controller)
    assert law.step(0.05, 2.0, x_hat=[0.0] * 5) is not None and law.nmpc_fallbacks == 1
    assert law.nmpc.status.startswith("time limit")


def test_bad_nmpc_parameters_are_one_line_errors():
    for name, value, allowed in (("nmpc_horizon", 1, "2..400"), ("nmpc_solver", "newton", "sqp_rti"),
                                 ("nmpc_time_limit", 0.0, "> 0"), ("nmpc_min_clearance", 11.0, "below")):
        with pytest.raises(ValueError, match=name) as info:
            _law(**{name: value})
        assert allowed in str(info.value) and "\n" not in str(info.value)


def test_state_restore_continues_identically():
    controller = _law()
    rng = np.random.default_rng(2)
    inputs = [rng.normal(0.0, [0.1, 0.1, 0.2, 1.0, 0.1]) for _ in range(30)]
    for x in inputs[:10]:
        controller.step(0.05, 2.0, x_hat=x)
    saved = controller.get_state()
    first = [controller.step(0.05, 2.0, x_hat=x)[0] for x in inputs[10:]]
    controller.set_state(saved)
    again = [controller.step(0.05, 2.0, x_hat=x)[0] for x in inputs[10:]]
    assert first == again


@pytest.mark.slow
def test_nmpc_controller_fmu_equals_the_in_process_run(packed_ssp):
    """The pythonfmu controller.fmu with kind = nmpc in the co-simulation: the reference run to 1e-9."""
    from orchestrator.master import run_ssp

    description, values = load_scenario("nmpc_line_saturated")
    values = {c: dict(v) for c, v in values.items()}
    values["controller"]["nmpc_time_limit"] = 10.0
    start = [(f"{c}.{p}", v) for c, vs in values.items() for p, v in vs.items()]
    cosim = run_ssp(str(packed_ssp), scenario="nmpc_line_saturated", start_values=start, stop_time=10.0,
                    progress=False)
    reference = run_reference(values["plant"], values["estimator"], values["controller"], 10.0, 0.05)
    for column in ("beta", "altitude_error", "k_hat", "nu", "nmpc_fallbacks"):
        np.testing.assert_allclose(cosim[column], reference[column], rtol=0, atol=1e-9, err_msg=column)
    assert np.all(cosim["solve_time"][1:] > 0.0) and np.all(cosim["solve_time"][1:] < 10.0)


def test_controller_fmu_reports_its_fallbacks(built_fmus):
    """controller.fmu with kind = nmpc: outputs solve_time and nmpc_fallbacks; a fallback is logged as a warning."""
    from fmu_helpers import FmuInstance

    messages = []

    def logger(_env, _name, status, _category, message):
        messages.append((status, message.decode()))

    fmu = FmuInstance(built_fmus["controller"], "controller", {"kind": "nmpc", "nmpc_time_limit": 1e-9},
                      logger=logger)
    try:
        for k in range(3):
            fmu.set(k_hat=-1.0, u=2.0)
            fmu.fmu.doStep(k * 0.05, 0.05)
        solve_time, fallbacks, beta = fmu.get("solve_time", "nmpc_fallbacks", "beta")
        assert fallbacks == 3.0 and solve_time > 0.0
        # the LQ law's K_k k = 0.18 (-1) rad, rate-limited to 1 rad/s over three steps
        assert beta == pytest.approx(-3 * 0.05 * 1.0, rel=1e-12)
        warnings = [m for status, m in messages if "fell back to the LQ law" in m]
        assert len(warnings) == 1 and "time limit" in warnings[0]
    finally:
        fmu.close()


def test_output_feedback_estimator_gets_the_propeller_bias():
    from auv_cosim.linear_model import propeller_moment_bias

    controller = make_controller({"output_feedback": 1, "estimator_mode": "full_ekf", "propeller_moment_model": 1})
    np.testing.assert_allclose(controller.estimator.bias, propeller_moment_bias(VehicleParams(), 2.0), rtol=1e-15)
    assert make_controller({"output_feedback": 1}).estimator.bias is None
