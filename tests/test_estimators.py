"""The three estimators (linear, paper EKF Eqs. 26-28, full EKF) against the nonlinear plant."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from auv_cosim.closed_loop import run_reference
from auv_cosim.estimation import NonlinearEstimatorModel
from auv_cosim.linear_model import heave_pitch_inertia, linear_model
from auv_cosim.parameters import make_controller, make_estimator, make_plant
from auv_cosim.vehicle import VehicleParams

PAPER = VehicleParams()


def numerical_jacobian(model: NonlinearEstimatorModel, x: np.ndarray, beta: float, h: float = 1e-6):
    """d f / d (x, beta) by central differences with one Richardson step (2.1 |a| a is not C2 at 0)."""

    def column(e, db, step):
        return (model.derivatives(x + step * e, beta + step * db) - model.derivatives(x - step * e, beta - step * db)) / (
            2 * step)

    cols = []
    for i in range(6):
        e, db = np.zeros(5), 0.0
        if i < 5:
            e[i] = 1.0
        else:
            db = 1.0
        cols.append(2 * column(e, db, h / 2) - column(e, db, h))
    return np.column_stack(cols)


@pytest.mark.parametrize("u0", [1.0, 2.0, 3.0])
def test_paper_ekf_model_is_the_linear_model_plus_the_wing_incidence_for_small_signals(u0):
    """At x = 0, beta = 0 the EKF model (26)-(27) linearises to A, B of Eq. (15) in every entry
    except d(w', q')/dw, which also has the incidence lift of the nonlinear U_cw (Eq. 4):
    (M_I^p)^-1 (-0.5 rho S_w u0 C_zow) (1, -(d_aw - 0.2 c_w)).  The paper's EKF is therefore
    not the linear filter for small signals: its (w, q) model is the stable one of the vehicle."""
    model = linear_model(PAPER, u0)
    ekf = NonlinearEstimatorModel(PAPER, model)
    jac = numerical_jacobian(ekf, np.zeros(5), 0.0)
    dz = -0.5 * PAPER.rho * PAPER.S_w * u0 * PAPER.C_zow
    incidence = np.linalg.solve(heave_pitch_inertia(PAPER), [dz, -dz * (PAPER.d_aw - 0.2 * PAPER.c_w)])
    expected = np.column_stack([model.A, model.B])
    expected[:2, 0] += incidence
    np.testing.assert_allclose(jac, expected, rtol=1e-7, atol=1e-9)
    # the filter's analytic Jacobian (full EKF) agrees with the numerical one
    np.testing.assert_allclose(ekf.jacobian(np.zeros(5), 0.0), expected[:, :5], rtol=1e-6, atol=1e-9)
    # and the printed Eq. (26) wing terms vanish at zero input and state: no bias.
    np.testing.assert_allclose(ekf.derivatives(np.zeros(5), 0.0), 0.0, atol=1e-15)


def test_full_ekf_jacobian_away_from_zero():
    ekf = NonlinearEstimatorModel(PAPER, linear_model(PAPER, 2.0))
    x, beta = np.array([0.3, -0.05, 0.4, 1.0, 0.2]), 0.15
    np.testing.assert_allclose(ekf.jacobian(x, beta), numerical_jacobian(ekf, x, beta)[:, :5], rtol=1e-5, atol=1e-8)


def shadow_run(plant_values: dict, modes, stop_time: float, h: float = 0.05):
    """Closed loop driven by a full EKF; shadow estimators of each mode see the same (beta, y).

    Returns {mode: errors}, errors[k] = (w, q, theta, k)_hat - truth after step k, and the
    full-EKF covariances of the driver.
    """
    plant = make_plant(plant_values)
    driver = make_estimator({"mode": "full_ekf"})
    shadows = {m: make_estimator({"mode": m}) for m in modes}
    controller = make_controller({})
    beta, nu = controller.beta, controller.nu
    y_d = plant.config.y_d
    errors = {m: [] for m in modes}
    covariances = []
    for _ in range(int(round(stop_time / h))):
        plant.step(h, beta, nu)
        truth = np.array([plant.w, plant.q, plant.theta, plant.altitude - y_d])
        for mode, estimator in shadows.items():
            errors[mode].append(estimator.step(h, beta, plant.altitude_deviation)[:4] - truth)
        x_hat = driver.step(h, beta, plant.altitude_deviation)
        covariances.append(driver.P.copy())
        beta, nu = controller.step(h, plant.u, x_hat=x_hat)
    return {m: np.array(v) for m, v in errors.items()}, covariances


@settings(max_examples=4, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), noise=st.floats(0.0, 0.3), kind=st.sampled_from(["line", "parabola"]))
def test_full_ekf_covariance_stays_symmetric_positive_definite(seed, noise, kind):
    _, covariances = shadow_run({"seabed_kind": kind, "noise_std": noise, "seed": seed}, (), 15.0)
    for p in covariances:
        assert np.array_equal(p, p.T)
        assert np.linalg.eigvalsh(p).min() > 0.0


def test_all_three_estimators_converge_on_the_nonlinear_plant():
    """Inclined line, altimeter noise 0.05 m, estimates started at 0 (true theta(0) = -0.5 rad).

    Measured with this loop (RMS over 25-40 s): w 0.080 / 0.058 / 0.010 m/s, q 0.073 / 0.045 /
    0.015 rad/s, theta 0.073 / 0.062 / 0.024 rad, k 0.025 / 0.024 / 0.022 m for linear /
    paper_ekf / full_ekf; the first 5 s have errors up to 0.5-1 m/s, rad/s.
    """
    errors, _ = shadow_run({"noise_std": 0.05, "seed": 1}, ("linear", "paper_ekf", "full_ekf"), 40.0)
    limits = {"linear": (0.10, 0.10, 0.10, 0.035), "paper_ekf": (0.07, 0.06, 0.08, 0.035),
              "full_ekf": (0.02, 0.025, 0.035, 0.035)}
    for mode, e in errors.items():
        start = np.abs(e[:100]).max(axis=0)
        tail = np.sqrt(np.mean(e[500:] ** 2, axis=0))
        assert np.all(tail < limits[mode]), (mode, tail)
        assert np.all(tail[:3] < 0.25 * start[:3]), (mode, tail, start)
    assert np.abs(errors["full_ekf"][500:, 2]).max() < 0.2  # no 2 pi slip of theta_hat


def test_ekfs_estimate_w_and_q_better_than_the_linear_filter_on_the_inclined_line():
    """fig07-like closed loops (line 0.5 rad, u0 = 2 m/s, R_c = 30, R_o = 0.1), one per mode.

    RMS error over 100 s: w 0.100 (linear), 0.030 (paper_ekf), 0.021 (full_ekf) m/s;
    q 0.104, 0.022, 0.019 rad/s: the EKFs are 3-5x better on both.
    """
    rms = {}
    for mode in ("linear", "paper_ekf", "full_ekf"):
        r = run_reference({}, {"mode": mode}, {}, 100.0, 0.05)
        rms[mode] = (np.sqrt(np.mean((r["w_hat"] - r["w"]) ** 2)), np.sqrt(np.mean((r["q_hat"] - r["q"]) ** 2)))
    np.testing.assert_allclose(rms["linear"], (0.100, 0.104), atol=0.01)
    for mode in ("paper_ekf", "full_ekf"):
        assert rms[mode][0] < 0.35 * rms["linear"][0]
        assert rms[mode][1] < 0.25 * rms["linear"][1]
