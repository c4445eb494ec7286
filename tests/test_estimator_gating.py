"""Estimator robustness: predict-only steps on invalid samples, the chi-square innovation gate, counters."""

import functools
import math

import numpy as np
import pytest
import scipy.integrate
import scipy.linalg
from hypothesis import given, settings
from hypothesis import strategies as st

from auv_cosim.closed_loop import run_reference
from auv_cosim.parameters import make_controller, make_estimator
from auv_cosim.scenarios import load_scenario

H = 0.05
MODES = ("linear", "paper_ekf", "full_ekf")


@functools.lru_cache(maxsize=None)
def _estimator(mode):
    return make_estimator({"mode": mode})


def _fresh(mode, x_hat=(0.1, -0.02, 0.05, 0.3, 0.2), warm_steps=3):
    """An estimator of ``mode`` at a given x_hat after a few steps (so that P exists in the full EKF)."""
    est = make_estimator({"mode": mode})
    for _ in range(warm_steps):
        est.step(H, 0.01, 0.0)
    est.x_hat = np.array(x_hat, dtype=float)
    return est


def _prediction(est, beta):
    """x_hat after a predict-only step, from a copy (the estimator itself is left untouched)."""
    saved = est.get_state()
    x = est.step(H, beta, 0.0, valid=False).copy()
    est.set_state(saved)
    return x


def _riccati_innovation_variance(phi, q_d, r_d, iterations=20000):
    """Steady-state S = C P C^T + R_d by iterating the prediction Riccati recursion (second method)."""
    p = q_d.copy()
    for _ in range(iterations):
        s = p[3, 3] + r_d
        p_next = phi @ (p - np.outer(p[:, 3], p[3, :]) / s) @ phi.T + q_d
        if np.max(np.abs(p_next - p)) < 1e-14 * np.max(np.abs(p)):
            p = p_next
            break
        p = p_next
    return p[3, 3] + r_d, p


def test_steady_state_innovation_variance_matches_the_riccati_recursion():
    est = _estimator("linear")
    filt = est.filter_for(H)
    s, _p = _riccati_innovation_variance(filt.Phi, filt.Q_d, filt.R_d)
    assert filt.S == pytest.approx(s, rel=1e-8)
    assert filt.R_d == pytest.approx(0.1 / H)  # R_o / h


def test_invalid_step_of_the_linear_filter_is_the_exact_zero_order_hold_prediction():
    est = _fresh("linear")
    x0, beta = est.x_hat.copy(), 0.03
    A, B = est.model.A, est.model.B.ravel()
    sol = scipy.integrate.solve_ivp(lambda _t, x: A @ x + B * beta, (0.0, H), x0, rtol=1e-12, atol=1e-14)
    x = est.step(H, beta, 123.0, valid=False)
    np.testing.assert_allclose(x, sol.y[:, -1], rtol=1e-9, atol=1e-12)
    assert (est.invalid_count, est.rejected_count, est.innovation) == (1, 0, 0.0)


def test_invalid_step_of_the_full_ekf_propagates_state_and_covariance_only():
    est = _fresh("full_ekf")
    x0, p0, beta = est.x_hat.copy(), est.P.copy(), -0.02
    f = est.nonlinear.derivatives
    sol = scipy.integrate.solve_ivp(lambda _t, x: f(x, beta), (0.0, H), x0, rtol=1e-12, atol=1e-14)
    phi = scipy.linalg.expm(est.nonlinear.jacobian(x0, beta) * H)
    filt = est.filter_for(H)
    est.step(H, beta, -50.0, valid=False)
    np.testing.assert_allclose(est.x_hat, sol.y[:, -1], rtol=1e-7, atol=1e-9)  # RK4, 2 substeps
    # The code uses the third-order series of e^{F h}: agreement to the (F h)^4 / 24 term.
    np.testing.assert_allclose(est.P, phi @ p0 @ phi.T + filt.Q_d, rtol=2e-4, atol=1e-9)
    assert np.all(np.linalg.eigvalsh(est.P) > 0.0)


@pytest.mark.parametrize("mode", MODES)
def test_gate_rejects_just_beyond_and_accepts_just_inside_three_sigma(mode):
    est = _fresh(mode)
    gate = 9.0
    prior = _prediction(est, 0.0)
    if mode == "full_ekf":
        # S from the documented formula: (Phi P Phi^T + Q_d)[3, 3] + R_d, Phi the series of e^{F h}.
        F = est.nonlinear.jacobian(est.x_hat, 0.0) * H
        phi = np.eye(5) + F @ (np.eye(5) + F @ (np.eye(5) / 2.0 + F / 6.0))
        filt = est.filter_for(H)
        s = (phi @ est.P @ phi.T + filt.Q_d)[3, 3] + filt.R_d
    else:
        s = est.filter_for(H).S
    threshold = math.sqrt(gate * s)

    saved = est.get_state()
    est.step(H, 0.0, prior[3] + threshold * (1.0 + 1e-6))
    assert est.rejected_count == 1
    np.testing.assert_array_equal(est.x_hat, prior)
    assert est.normalised_innovation == pytest.approx(math.sqrt(gate), rel=1e-5)

    est.set_state(saved)
    est.step(H, 0.0, prior[3] - threshold * (1.0 - 1e-6))
    assert est.rejected_count == 0
    assert est.x_hat[3] < prior[3]  # the update moved k_hat toward the sample


def test_after_the_allowed_rejections_in_a_row_the_next_sample_is_accepted():
    est = make_estimator({"mode": "linear", "max_consecutive_rejections": 3})
    for _ in range(3):
        prior = _prediction(est, 0.0)
        est.step(H, 0.0, prior[3] + 100.0)
        np.testing.assert_array_equal(est.x_hat, prior)
    assert est.rejected_count == 3
    prior = _prediction(est, 0.0)
    est.step(H, 0.0, prior[3] + 100.0)  # re-acquisition
    assert est.rejected_count == 3 and est.consecutive_rejections == 0
    assert est.x_hat[3] > prior[3] + 1.0


def test_gate_zero_accepts_everything():
    est = make_estimator({"mode": "linear", "innovation_gate": 0.0})
    est.step(H, 0.0, 1e4)
    assert est.rejected_count == 0 and est.x_hat[3] > 1.0


def test_fixed_gain_gate_widens_over_a_dropout_by_the_covariance_recursion():
    est = make_estimator({"mode": "linear"})
    filt = est.filter_for(H)
    m = 20
    for _ in range(m):
        est.step(H, 0.0, 0.0, valid=False)
    prior = _prediction(est, 0.0)
    est.step(H, 0.0, prior[3] + 1.0)
    # After m missed updates the prior covariance is m prediction steps from the steady-state prior.
    p = filt.P_prior.copy()
    for _ in range(m):
        p = filt.Phi @ p @ filt.Phi.T + filt.Q_d
    assert est.normalised_innovation == pytest.approx(1.0 / math.sqrt(p[3, 3] + filt.R_d), rel=1e-9)
    assert p[3, 3] + filt.R_d > filt.S
    assert est.invalid_count == m


def test_output_feedback_controller_uses_the_same_gate_and_validity():
    ctl = make_controller({"output_feedback": 1, "estimator_mode": "linear"})
    est = ctl.estimator
    ctl.step(H, 2.0, y=0.0, valid=False)
    assert est.invalid_count == 1
    ctl.step(H, 2.0, y=50.0)
    assert est.rejected_count == 1
    assert make_controller({"output_feedback": 1, "innovation_gate": 4.0}).estimator.gate == 4.0


def test_state_restore_includes_counters_and_the_missed_update_covariance():
    est = make_estimator({"mode": "paper_ekf"})
    est.step(H, 0.0, 0.0, valid=False)
    est.step(H, 0.0, 80.0)
    saved = est.get_state()
    a = [est.step(H, 0.01, 0.1 * k).copy() for k in range(5)]
    counts = (est.rejected_count, est.invalid_count)
    est.set_state(saved)
    b = [est.step(H, 0.01, 0.1 * k).copy() for k in range(5)]
    np.testing.assert_array_equal(a, b)
    assert (est.rejected_count, est.invalid_count) == counts == (1, 1)


def test_non_finite_inputs_are_refused_unless_the_sample_is_invalid():
    est = make_estimator({})
    with pytest.raises(ValueError, match="altitude_deviation=nan"):
        est.step(H, 0.0, math.nan)
    with pytest.raises(ValueError, match="beta=inf"):
        est.step(H, math.inf, 0.0)
    est.step(H, 0.0, math.nan, valid=False)  # no sample: the held value is not read
    assert np.all(np.isfinite(est.x_hat))


@pytest.mark.parametrize("values, name", [
    ({"innovation_gate": -1.0}, "innovation_gate"),
    ({"innovation_gate": math.nan}, "innovation_gate"),
    ({"max_consecutive_rejections": 0}, "max_consecutive_rejections"),
])
def test_bad_gating_parameters_are_refused_naming_the_parameter(values, name):
    with pytest.raises(ValueError, match=name):
        make_estimator(values)
    with pytest.raises(ValueError, match=name):
        make_controller(dict(values, output_feedback=1))


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["fig03", "fig07"])
def test_default_gate_leaves_a_fault_free_run_bit_identical(scenario):
    _d, v = load_scenario(scenario)
    gated = run_reference(v["plant"], v["estimator"], v["controller"], 100.0, H)
    ungated = run_reference(v["plant"], dict(v["estimator"], innovation_gate=0.0), v["controller"], 100.0, H)
    for name in gated:
        np.testing.assert_array_equal(gated[name], ungated[name], err_msg=name)


# -- property: a rejected or invalid sample never moves x_hat beyond the prediction ---------------

_state = st.tuples(*[st.floats(-0.5, 0.5)] * 3, st.floats(-5.0, 5.0), st.floats(-1.0, 1.0))


@settings(max_examples=60, deadline=None)
@given(mode=st.sampled_from(MODES), x_hat=_state, beta=st.floats(-0.5, 0.5),
       y_far=st.floats(20.0, 1e6), sign=st.sampled_from((-1.0, 1.0)), y_any=st.floats(-1e6, 1e6))
def test_rejected_or_invalid_samples_leave_the_prediction(mode, x_hat, beta, y_far, sign, y_any):
    est = _estimator(mode)
    est.set_state((np.array(x_hat), None, 0.0, 0.0, 0, 0, 0, None))
    saved = est.get_state()
    predicted = est.step(H, beta, y_any, valid=False).copy()
    est.set_state(saved)
    # y_far is at least 20 m from the prediction: sqrt(9 S) is < 5 m for these filters.
    rejected = est.step(H, beta, float(predicted[3]) + sign * y_far).copy()
    assert est.rejected_count == 1
    np.testing.assert_array_equal(rejected, predicted)
    est.set_state(saved)
    np.testing.assert_array_equal(est.step(H, beta, 0.0, valid=False), predicted)  # independent of y
