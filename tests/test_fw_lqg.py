"""Frequency-weighted LQG (Section 5.3, Appendix B, Eqs. 34-38) and its sampled runtime."""

import numpy as np
import pytest
import scipy.optimize

from auv_cosim.estimation import StateEstimator
from auv_cosim.fwlqg import FrequencyWeights, FwLqgController, fw_lqg_design, lead_lag, series, weight_filters
from auv_cosim.lqg import DesignParams, lqg_ltr_design
from auv_cosim.vehicle import VehicleParams

OMEGA = np.logspace(-4, 3, 60)


def response(sys, omega=OMEGA):
    """Frequency response of a SISO control.StateSpace from its matrices (numpy solve per frequency)."""
    A, B, C, D = (np.asarray(m, dtype=float) for m in (sys.A, sys.B, sys.C, sys.D))
    eye = np.eye(A.shape[0])
    if A.shape[0] == 0:
        return np.full(len(omega), D[0, 0], dtype=complex)
    return np.array([D[0, 0] + (C @ np.linalg.solve(1j * w * eye - A, B))[0, 0] for w in omega])


def lead_lag_formula(k, a, b, omega=OMEGA):
    s = 1j * omega
    return k * (1 + s / a) / (1 + s / b)


@pytest.fixture(scope="module")
def fw():
    return fw_lqg_design()


def test_lead_lag_matches_its_transfer_function():
    for k, a, b in ((1.0, 1.0, 0.01), (2.5, 0.01, 1.0), (0.7, 3.0, 3.0)):
        f = lead_lag(k, a, b)
        assert f.nstates == (0 if a == b else 1)
        np.testing.assert_allclose(response(f), lead_lag_formula(k, a, b), rtol=1e-12)
    with pytest.raises(ValueError, match="a=0"):
        lead_lag(1.0, 0.0, 1.0)


def test_weight_filters_are_f1_and_f2_inverse_times_f1():
    w = FrequencyWeights(fw_k1=2.0, fw_a1=1.0, fw_b1=0.05, fw_k2=0.5, fw_a2=0.02, fw_b2=2.0)
    f1, f3 = weight_filters(w)
    F1 = lead_lag_formula(2.0, 1.0, 0.05)
    F2 = lead_lag_formula(0.5, 0.02, 2.0)
    np.testing.assert_allclose(response(f1), F1, rtol=1e-12)
    np.testing.assert_allclose(response(f3), F1 / F2, rtol=1e-10)
    assert FrequencyWeights.from_corner(0.01, 100.0) == FrequencyWeights()
    with pytest.raises(ValueError, match="fw_b2"):
        fw_lqg_design(weights=FrequencyWeights(fw_b2=-1.0))


def test_series_is_control_series_matrix_for_matrix():
    # The design builds F3 = F2^-1 F1 without python-control; its realisation must be control.series's.
    import control

    first, second = lead_lag(2.0, 1.0, 0.05), lead_lag(1.5, 3.0, 0.2)
    ours = series(first, second)
    theirs = control.series(control.ss(*first), control.ss(*second))
    for mine, reference in zip(ours, (theirs.A, theirs.B, theirs.C, theirs.D)):
        np.testing.assert_array_equal(mine, np.asarray(reference))
    np.testing.assert_allclose(response(ours), lead_lag_formula(2.0, 1.0, 0.05) * lead_lag_formula(1.5, 3.0, 0.2),
                               rtol=1e-12)
    static = lead_lag(0.7, 3.0, 3.0)  # no state
    assert series(static, second).nstates == 1 and series(static, static).D[0, 0] == pytest.approx(0.49, rel=1e-15)


def test_augmented_model_realises_p_f3_and_f1_h(fw):
    """The reading of Eq. (36): u_bar -> y is P F3 and xi -> y is H F1 (F1 on xi before the model)."""
    import control

    model = fw.model
    s = 1j * OMEGA
    eye = np.eye(5)
    P = np.array([(model.C @ np.linalg.solve(z * eye - model.A, model.B))[0, 0] for z in s])
    H = np.array([(model.C @ np.linalg.solve(z * eye - model.A, model.G))[0, 0] for z in s])
    F1 = lead_lag_formula(1.0, 1.0, 0.01)
    F3 = F1 / lead_lag_formula(1.0, 0.01, 1.0)
    zero = np.zeros((1, 1))
    np.testing.assert_allclose(response(control.ss(fw.A_bar, fw.B_bar, fw.C_bar, zero)), P * F3, rtol=1e-8)
    np.testing.assert_allclose(response(control.ss(fw.A_bar, fw.G_bar, fw.C_bar, zero)), H * F1, rtol=1e-8)


def test_controller_is_f3_times_c_bar_eq_38(fw):
    import control

    c_fw = response(fw.controller())
    np.testing.assert_allclose(c_fw, response(fw.weighted_controller()) * response(fw.F3), rtol=1e-8)
    np.testing.assert_allclose(c_fw, response(control.series(fw.weighted_controller(), control.ss(*fw.F3))),
                               rtol=1e-8)
    assert fw.controller().nstates == fw.A_bar.shape[0] + fw.n3 == 5 + 2 * 2 + 1


def test_unit_weights_give_the_lqg_ltr_controller():
    lqg = lqg_ltr_design().controller()
    for weights in (FrequencyWeights(1.0, 1.0, 1.0, 1.0, 1.0, 1.0), FrequencyWeights(1.0, 0.3, 0.3, 1.0, 5.0, 5.0),
                    FrequencyWeights.from_corner(0.05, 1.0)):
        np.testing.assert_allclose(response(fw_lqg_design(weights=weights).controller()), response(lqg), rtol=1e-9)


def test_closed_loop_stable_and_separation_minus_the_unexcited_f1_mode(fw):
    """Loop P with C_FW = loop P_bar with C_bar; x1 (F1 on xi) is not in the loop, so one copy of eig(A1) drops."""
    poles = fw.closed_loop_poles()
    assert np.max(poles.real) < 0.0
    A, B, C, K, M = fw.A_bar, fw.B_bar, fw.C_bar, fw.K_bar, fw.M_bar
    expected = list(np.concatenate([np.linalg.eigvals(A + B @ K), np.linalg.eigvals(A - M @ C)]))
    a1 = complex(np.asarray(fw.F1.A)[0, 0])
    expected.pop(int(np.argmin(np.abs(np.array(expected) - a1))))
    expected = np.array(expected)
    assert poles.shape == expected.shape
    rows, cols = scipy.optimize.linear_sum_assignment(np.abs(poles[:, None] - expected[None, :]))
    assert np.max(np.abs(poles[rows] - expected[cols])) < 1e-6
    assert fw.margins().closed_loop_stable


def test_weighting_rejects_high_frequencies(fw):
    """Low-pass F1, high-pass F2 (ratio 100 each): C_FW is far below C_LQG above the band."""
    lqg = np.abs(response(lqg_ltr_design().controller(), np.array([10.0, 100.0])))
    c_fw = np.abs(response(fw.controller(), np.array([10.0, 100.0])))
    assert np.all(c_fw < lqg / 1000.0)


def test_sampled_runtime_with_unit_weights_equals_estimator_plus_k():
    vehicle, params = VehicleParams(), DesignParams()
    runtime = FwLqgController(fw_lqg_design(vehicle, params, FrequencyWeights(1.0, 1.0, 1.0, 1.0, 1.0, 1.0)))
    lqg = lqg_ltr_design(vehicle, params)
    estimator = StateEstimator(vehicle, lqg.model, lqg.Q_o, lqg.R_o, "linear")
    k = lqg.K.ravel()
    rng = np.random.default_rng(3)
    beta = 0.0
    for y in rng.normal(0.0, 0.5, 300):
        beta_fw = runtime.step(0.05, float(y))
        beta = float(k @ estimator.step(0.05, beta, float(y)))
        assert beta_fw == pytest.approx(beta, rel=1e-9, abs=1e-12)


def test_runtime_state_round_trip_is_a_copy(fw):
    runtime = FwLqgController(fw)
    for y in (1.0, 0.5, -0.2):
        runtime.step(0.05, y)
    state = runtime.get_state()
    saved = [np.array(part, copy=True) for part in state]
    first = [runtime.step(0.05, y) for y in (0.3, 0.1)]
    for part, copy in zip(state, saved):  # stepping did not change the saved state
        np.testing.assert_array_equal(part, copy)
    fresh = FwLqgController(fw)
    fresh.set_state(state)
    state[0][:] = 99.0  # set_state copied: mutating the tuple afterwards changes nothing
    assert [fresh.step(0.05, y) for y in (0.3, 0.1)] == pytest.approx(first, rel=1e-12)


def test_controller_fw_branch_uses_the_runtime():
    from auv_cosim.controller import Controller

    c = Controller(VehicleParams(), DesignParams(), kind="fw_lqg")
    runtime = FwLqgController(fw_lqg_design())
    for y in (1.0, 0.8, 0.6):
        beta, _nu = c.step(0.05, 2.0, y=y)
        assert c.beta_unsaturated == pytest.approx(runtime.step(0.05, y), rel=1e-12)


def test_invalid_sample_predicts_without_update(fw):
    """valid=False (altimeter fault): the filter only predicts; a NaN y is ignored."""
    runtime, twin = FwLqgController(fw), FwLqgController(fw)
    for y in (1.0, 0.7):
        runtime.step(0.05, y)
        twin.step(0.05, y)
    beta = runtime.step(0.05, float("nan"), valid=False)
    filt, phi3, gamma3 = twin.discretisation(0.05)
    x_hat = filt.Phi @ twin.x_hat + filt.Gamma * twin.u_bar
    x3 = phi3 @ twin.x3 + gamma3 * twin.u_bar
    expected = float((np.asarray(fw.F3.C) @ x3)[0]) + float(np.asarray(fw.F3.D)[0, 0]) * float((fw.K_bar @ x_hat)[0])
    assert np.isfinite(beta) and beta == pytest.approx(expected, rel=1e-12)
    np.testing.assert_allclose(runtime.x_hat, x_hat, rtol=1e-12)
