"""The numba-compiled kernels (auv_cosim._jit) give the results of the same source run as plain Python."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from auv_cosim import _jit, estimation, vehicle
from auv_cosim.parameters import make_estimator, make_plant

REPO = Path(__file__).resolve().parent.parent

pytestmark = pytest.mark.skipif(not _jit.enabled(), reason="numba not installed or AUV_COSIM_JIT=0")


def python_version(kernel):
    """The plain-Python function behind a numba dispatcher."""
    return kernel.py_func


@pytest.fixture
def dynamics():
    return make_plant({}).dynamics


def random_states(count: int, seed: int = 7):
    rng = np.random.default_rng(seed)
    for _ in range(count):
        yield (float(rng.uniform(0.5, 3.0)), float(rng.uniform(-0.5, 0.5)), float(rng.uniform(-0.3, 0.3)),
               float(rng.uniform(-10, 10)), float(rng.uniform(-5, 5)), float(rng.uniform(-0.6, 0.6)),
               float(rng.uniform(-0.5, 0.5)), float(rng.uniform(0.0, 9.0)))


def test_vehicle_rates_compiled_equal_python(dynamics):
    worst = 0.0
    for u, w, q, _x, _z, th, beta, nu in random_states(200):
        wing = vehicle._wing_input_terms(dynamics._wing, beta)
        prop = vehicle._propeller_input_terms(dynamics._propeller, nu)
        assert wing == python_version(vehicle._wing_input_terms)(dynamics._wing, beta)
        compiled = np.array(vehicle.body_rates(dynamics.constants, u, w, q, th, wing, prop))
        plain = np.array(python_version(vehicle.body_rates)(dynamics.constants, u, w, q, th, wing, prop))
        worst = max(worst, float(np.max(np.abs(compiled - plain) / np.maximum(np.abs(plain), 1e-300))))
    # No fastmath: the same IEEE operations in the same order; libm and LLVM may differ in sin/cos/asin by an ulp.
    assert worst < 1e-13


def test_vehicle_integration_compiled_equal_python(dynamics):
    for u, w, q, x, z, th, beta, nu in random_states(50, seed=3):
        s = (u, w, q, x, z, th)
        args = (dynamics.constants, dynamics._wing, dynamics._propeller, s, beta, nu, 0.05, 0.01)
        np.testing.assert_allclose(vehicle._integrate(*args), python_version(vehicle._integrate)(*args),
                                   rtol=1e-12, atol=1e-14)


def test_propeller_at_rest_gives_no_force(dynamics):
    prop = vehicle._propeller_input_terms(dynamics._propeller, 0.0)
    assert vehicle._propeller_kernel(prop, 2.0, 0.3) == (0.0, 0.0, 0.0)


def test_ekf_kernels_compiled_equal_python():
    est = make_estimator({"mode": "full_ekf"})
    model = est.nonlinear
    rng = np.random.default_rng(11)
    p = np.diag(rng.uniform(0.01, 1.0, 5))
    q_d = np.diag(rng.uniform(1e-6, 1e-3, 5))
    for _ in range(50):
        w, q, th, xf, beta = rng.uniform(-0.4, 0.4, 5)
        wing = vehicle._wing_input_terms(model.vehicle._wing_constants, float(beta))
        np.testing.assert_allclose(estimation.estimator_rates(model.constants, w, q, th, xf, wing),
                                   python_version(estimation.estimator_rates)(model.constants, w, q, th, xf, wing),
                                   rtol=1e-13, atol=1e-15)
        np.testing.assert_allclose(estimation.estimator_jacobian(model.constants, wing, w, th),
                                   python_version(estimation.estimator_jacobian)(model.constants, wing, w, th),
                                   rtol=1e-9, atol=1e-12)
        prior = estimation.ekf_covariance_prior(model.constants, wing, w, th, p, q_d, 0.05)
        np.testing.assert_allclose(prior, python_version(estimation.ekf_covariance_prior)(
            model.constants, wing, w, th, p, q_d, 0.05), rtol=1e-12, atol=1e-15)
        gain, post = estimation.joseph_update(prior, float(prior[3, 3]) + 0.1, 0.1)
        gain_py, post_py = python_version(estimation.joseph_update)(prior, float(prior[3, 3]) + 0.1, 0.1)
        np.testing.assert_allclose(gain, gain_py, rtol=1e-12)
        np.testing.assert_allclose(post, post_py, rtol=1e-12, atol=1e-15)


def test_ekf_time_update_is_the_propagation_and_the_covariance_prior():
    # One compiled call for Eqs. 26-28: the RK4 of the estimator model and Phi P Phi^T + Q_d, against the
    # separate kernels and numpy's matrix products.
    est = make_estimator({"mode": "full_ekf"})
    model = est.nonlinear
    rng = np.random.default_rng(3)
    a = rng.normal(size=(5, 5))
    p = a @ a.T + np.eye(5)
    q_d = np.diag(rng.uniform(1e-6, 1e-3, 5))
    for _ in range(20):
        x, beta = rng.uniform(-0.3, 0.3, 5), float(rng.uniform(-0.5, 0.5))
        x_prior = np.full(5, np.nan)
        p_prior = estimation.ekf_time_update(model.constants, model.vehicle._wing_constants, x, beta, p, q_d, 0.05, 2,
                                             x_prior)
        wing = vehicle._wing_input_terms(model.vehicle._wing_constants, beta)
        np.testing.assert_array_equal(x_prior, estimation._propagate_estimate(model.constants, tuple(x.tolist()), wing,
                                                                              0.05, 2))
        fh = model.jacobian(x, beta) * 0.05
        phi = np.eye(5) + fh @ (np.eye(5) + fh @ (0.5 * np.eye(5) + fh / 6.0))
        np.testing.assert_allclose(p_prior, phi @ p @ phi.T + q_d, rtol=1e-12, atol=1e-15)
        x_py = np.full(5, np.nan)
        p_py = python_version(estimation.ekf_time_update)(model.constants, model.vehicle._wing_constants, x, beta, p,
                                                            q_d, 0.05, 2, x_py)
        np.testing.assert_allclose(p_prior, p_py, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(x_prior, x_py, rtol=1e-13, atol=1e-15)


def test_linear_filter_kernels_compiled_equal_numpy():
    # Phi x + Gamma beta and prior + L e, written into their output arrays, against numpy's own.
    est = make_estimator({"mode": "linear"})
    filt = est.filter_for(0.05)
    rng = np.random.default_rng(5)
    for _ in range(50):
        x, beta, e = rng.uniform(-1.0, 1.0, 5), float(rng.uniform(-0.5, 0.5)), float(rng.uniform(-2.0, 2.0))
        prior, corrected = np.full(5, np.nan), np.full(5, np.nan)
        estimation.linear_prediction(filt.Phi, filt.Gamma, x, beta, prior)
        np.testing.assert_allclose(prior, filt.Phi @ x + filt.Gamma * beta, rtol=1e-13, atol=1e-15)
        estimation.corrected_estimate(prior, filt.L, e, corrected)
        np.testing.assert_array_equal(corrected, prior + filt.L * e)


@pytest.mark.slow
def test_closed_loop_without_numba_matches(tmp_path):
    """The headline loop run with AUV_COSIM_JIT=0 (plain Python kernels) gives the compiled run's trajectory."""
    code = ("import json, sys\n"
            "from auv_cosim.closed_loop import run_reference\n"
            "from auv_cosim.scenarios import load_scenario\n"
            "values = load_scenario('fig07')[1]\n"
            "r = run_reference(values['plant'], values['estimator'], values['controller'], 20.0, 0.05)\n"
            "json.dump({k: [float(v) for v in r[k]] for k in ('altitude', 'beta', 'w_hat')}, sys.stdout)\n")
    runs = {}
    for flag in ("1", "0"):
        env = dict(os.environ, AUV_COSIM_JIT=flag)
        done = subprocess.run([sys.executable, "-c", code], cwd=REPO, env=env, capture_output=True, text=True,
                              timeout=300)
        assert done.returncode == 0, done.stderr
        runs[flag] = json.loads(done.stdout)
    for key in ("altitude", "beta", "w_hat"):
        compiled, plain = np.array(runs["1"][key]), np.array(runs["0"][key])
        assert len(compiled) == 401
        np.testing.assert_allclose(compiled, plain, rtol=0, atol=1e-9)


def test_packed_constants_give_the_tuple_kernels_result(dynamics):
    """VehicleDynamics.integrate passes its constants as one array (cheaper dispatch): same result to the bit."""
    for u, w, q, x, z, th, beta, nu in random_states(20, seed=5):
        s = (u, w, q, x, z, th)
        assert dynamics.integrate(s, beta, nu, 0.05, 0.01) == vehicle._integrate(
            dynamics.constants, dynamics._wing, dynamics._propeller, s, beta, nu, 0.05, 0.01)
