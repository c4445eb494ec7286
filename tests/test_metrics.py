"""run_metrics against values computed by hand on synthetic signals."""

import math

import numpy as np
import pytest

from auv_cosim.metrics import METRIC_UNITS, convergence_time, run_metrics


def _signals(t, e, beta, **extra):
    out = {"time": np.asarray(t, float), "altitude_error": np.asarray(e, float), "beta": np.asarray(beta, float),
           "altitude": 10.0 + np.asarray(e, float)}
    out.update({k: np.asarray(v, float) for k, v in extra.items()})
    return out


def test_step_sequence_hand_computed():
    t = np.arange(11.0)
    e = [2.0, -1.0, 0.6, 0.4, -0.3, 0.2, 0.1, 0.0, 0.0, 0.0, 0.0]
    beta = [0.0, 0.1, -0.1, 0.1, -0.1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    m = run_metrics(_signals(t, e, beta), band=0.5)
    assert m["max_abs_altitude_error"] == 2.0
    assert m["rms_altitude_error"] == pytest.approx(math.sqrt(5.66 / 11))
    assert m["convergence_time"] == 3.0  # last sample outside 0.5 m is e=0.6 at t=2
    assert m["rms_altitude_error_converged"] == pytest.approx(math.sqrt(0.30 / 8))
    assert m["final_altitude_error"] == 0.0
    assert m["max_abs_beta"] == pytest.approx(0.1)
    assert m["rms_beta"] == pytest.approx(math.sqrt(4 * 0.01 / 11))
    assert m["beta_total_variation_rate"] == pytest.approx(0.8 / 10.0)
    assert m["beta_reversal_rate"] == pytest.approx(4 / 10.0)  # +.1 -.2 +.2 -.2 +.1
    assert m["min_altitude"] == pytest.approx(9.0)
    assert m["band"] == 0.5
    # estimation pairs absent -> nan, but every documented key is present
    assert set(METRIC_UNITS) <= set(m)
    assert math.isnan(m["rms_w_estimation_error"])


def test_sine_wing_angle_total_variation_and_reversals():
    # beta = A sin(2 pi f t) over 5 whole periods: TV per second = 4 A f, one reversal per extremum
    amplitude, freq = 0.2, 0.5
    t = np.linspace(0.0, 10.0, 4001)  # step 0.0025 s hits every extremum t = 0.5 + k
    beta = amplitude * np.sin(2 * np.pi * freq * t)
    m = run_metrics(_signals(t, np.zeros_like(t), beta))
    assert m["beta_total_variation_rate"] == pytest.approx(4 * amplitude * freq, rel=1e-9)
    assert m["beta_reversal_rate"] == pytest.approx(10 / 10.0)
    assert m["max_abs_beta"] == pytest.approx(amplitude)
    assert m["rms_beta"] == pytest.approx(amplitude / math.sqrt(2), rel=1e-3)
    assert m["convergence_time"] == 0.0


def test_exponential_decay_convergence_time():
    tau, step = 4.0, 0.05
    t = np.arange(0.0, 60.0 + step / 2, step)
    e = -2.0 * np.exp(-t / tau)
    crossing = tau * math.log(2.0 / 0.5)  # |e| = 0.5 m at t = tau ln 4
    tc = convergence_time(t, e, 0.5)
    assert crossing <= tc < crossing + step + 1e-12
    # with a band of 0.1 m: tau ln 20
    assert run_metrics(_signals(t, e, 0 * t), band=0.1)["convergence_time"] == pytest.approx(tau * math.log(20), abs=step)
    # RMS of 2 exp(-t/tau) over [0, T]: sqrt(4 tau/(2T) (1 - exp(-2T/tau))), approximated by the samples
    expected = math.sqrt(4 * tau / (2 * 60.0) * (1 - math.exp(-2 * 60.0 / tau)))
    assert run_metrics(_signals(t, e, 0 * t))["rms_altitude_error"] == pytest.approx(expected, rel=2e-2)


def test_never_converging_run():
    t = np.arange(0.0, 10.0, 0.5)
    e = np.linspace(0.0, 3.0, t.size)
    m = run_metrics(_signals(t, e, 0 * t))
    assert m["convergence_time"] == math.inf
    assert math.isnan(m["rms_altitude_error_converged"])


def test_estimation_errors():
    t = np.linspace(0.0, 20.0, 2001)
    s = np.sin(2 * np.pi * t / 5.0)
    sig = _signals(t, 0.3 * s, 0 * t,
                   w=np.ones_like(t), w_hat=np.zeros_like(t),
                   q=0.2 * s, q_hat=0.1 * s,
                   theta=np.full_like(t, 0.5), theta_hat=np.full_like(t, 0.5),
                   f=s, f_hat=np.zeros_like(t),
                   k_hat=np.zeros_like(t))
    m = run_metrics(sig)
    assert m["rms_w_estimation_error"] == pytest.approx(1.0)
    assert m["rms_q_estimation_error"] == pytest.approx(0.1 / math.sqrt(2), rel=1e-3)
    assert m["rms_theta_estimation_error"] == 0.0
    assert m["rms_f_estimation_error"] == pytest.approx(1 / math.sqrt(2), rel=1e-3)
    assert m["rms_k_estimation_error"] == pytest.approx(0.3 / math.sqrt(2), rel=1e-3)
    assert m["min_altitude"] == pytest.approx(10.0 - 0.3, abs=1e-6)


@pytest.mark.parametrize("band", [0.0, -1.0, float("nan")])
def test_bad_band_is_rejected(band):
    t = np.arange(3.0)
    with pytest.raises(ValueError, match="band"):
        run_metrics(_signals(t, t, t), band=band)


def test_rounding_noise_is_not_chattering():
    t = np.arange(0.0, 10.0, 0.05)
    beta = 0.1 + 1e-12 * (-1.0) ** np.arange(t.size)
    assert run_metrics(_signals(t, 0 * t, beta))["beta_reversal_rate"] == 0.0
