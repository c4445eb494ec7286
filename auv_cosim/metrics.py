"""Metrics of one closed-loop run: the numbers the report and the claim tests compare.

One function, :func:`run_metrics`, over the recorded signals of
:data:`auv_cosim.closed_loop.SIGNALS` (a dict of equal-length 1-D arrays with
``"time"`` in s), so the report, the tests and any sweep compute every
number the same way.

Definitions (e = ``altitude_error`` = true y - y_d, m):

* ``max_abs_altitude_error``: max |e| over the run (the paper's "maximal
  altitude deviation", charts (b)).
* ``rms_altitude_error``: sqrt(mean e^2) over all samples.
* ``convergence_time``: the first sample time t_k from which |e| <= band holds
  at every later sample to the end of the run (s); 0 if it holds throughout,
  ``inf`` if the last sample is outside the band.  The band is an *absolute*
  band on the true altitude deviation, ``band`` metres (default 0.5 m, 5 % of
  the default y_d = 10 m), not a fraction of the initial deviation (which is
  zero in most of the paper's scenarios).
* ``rms_altitude_error_converged``: RMS of e over the samples from
  ``convergence_time`` on (``nan`` if it never converges).
* ``final_altitude_error``: e at the last sample (the steady offset).
* ``max_abs_beta``: max |beta| of the applied (saturated) wing angle (rad).
* ``rms_beta``: sqrt(mean beta^2) (rad), the size of the control action.
* ``beta_total_variation_rate``: sum |beta_k+1 - beta_k| / duration (rad/s),
  the measure of the paper's "chattering" of beta (charts (h)).
* ``beta_reversal_rate``: sign changes of the beta increment per second
  (1/s), counting only increments larger than ``reversal_threshold`` rad so
  rounding noise on a flat signal does not count; a second view of chattering.
* ``rms_<x>_estimation_error`` for x in w, q, theta, f, k: RMS of
  x - x_hat (k: ``altitude_error`` - ``k_hat``).
* ``min_altitude``: minimum of the true altitude y (m), the clearance to
  the floor; <= 0 means the vehicle touched it.
"""

from __future__ import annotations

import math

import numpy as np

#: Default convergence band on |altitude_error| (m).
DEFAULT_BAND = 0.5

#: Estimation-error pairs (true signal, estimate) behind ``rms_<name>_estimation_error``.
ESTIMATION_PAIRS = {
    "w": ("w", "w_hat"),
    "q": ("q", "q_hat"),
    "theta": ("theta", "theta_hat"),
    "f": ("f", "f_hat"),
    "k": ("altitude_error", "k_hat"),
}

#: Metric names in the order the report tabulates them, with units.
METRIC_UNITS = {
    "max_abs_altitude_error": "m",
    "rms_altitude_error": "m",
    "convergence_time": "s",
    "rms_altitude_error_converged": "m",
    "final_altitude_error": "m",
    "max_abs_beta": "rad",
    "rms_beta": "rad",
    "beta_total_variation_rate": "rad/s",
    "beta_reversal_rate": "1/s",
    "rms_w_estimation_error": "m/s",
    "rms_q_estimation_error": "rad/s",
    "rms_theta_estimation_error": "rad",
    "rms_f_estimation_error": "rad/s",
    "rms_k_estimation_error": "m",
    "min_altitude": "m",
}


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x)))) if x.size else math.nan


def convergence_time(time: np.ndarray, error: np.ndarray, band: float = DEFAULT_BAND) -> float:
    """First time from which |error| <= band at every later sample (s); 0 if always, inf if never."""
    outside = np.flatnonzero(np.abs(error) > band)
    if outside.size == 0:
        return float(time[0])
    last = outside[-1]
    if last == error.size - 1:
        return math.inf
    return float(time[last + 1])


def run_metrics(results: dict, band: float = DEFAULT_BAND, reversal_threshold: float = 1e-6) -> dict:
    """Metrics of one run (see the module docstring for each definition).

    Parameters
    ----------
    results : dict of 1-D arrays
        ``"time"`` (s) and the signals of :data:`auv_cosim.closed_loop.SIGNALS`
        (at least ``altitude``, ``altitude_error``, ``beta``; the estimation
        errors are computed for the pairs whose both signals are present).
    band : float
        Convergence band on |altitude_error| (m), absolute.
    reversal_threshold : float
        Smallest |beta increment| (rad) counted by ``beta_reversal_rate``.

    Returns
    -------
    dict
        Metric name -> float (keys of :data:`METRIC_UNITS`, plus ``band``).
    """
    if not (math.isfinite(band) and band > 0.0):
        raise ValueError(f"band={band!r} must be > 0 m")
    t = np.asarray(results["time"], dtype=float)
    e = np.asarray(results["altitude_error"], dtype=float)
    beta = np.asarray(results["beta"], dtype=float)
    if t.ndim != 1 or t.size < 2 or e.shape != t.shape or beta.shape != t.shape:
        raise ValueError("results need equal-length 1-D arrays 'time', 'altitude_error', 'beta' of >= 2 samples")
    duration = float(t[-1] - t[0])
    if not duration > 0.0:
        raise ValueError("results 'time' must increase")

    t_conv = convergence_time(t, e, band)
    after = e[t >= t_conv] if math.isfinite(t_conv) else e[:0]
    d_beta = np.diff(beta)
    moving = d_beta[np.abs(d_beta) > reversal_threshold]
    reversals = int(np.count_nonzero(np.signbit(moving[1:]) != np.signbit(moving[:-1]))) if moving.size > 1 else 0

    out = {
        "band": float(band),
        "max_abs_altitude_error": float(np.max(np.abs(e))),
        "rms_altitude_error": _rms(e),
        "convergence_time": t_conv,
        "rms_altitude_error_converged": _rms(after),
        "final_altitude_error": float(e[-1]),
        "max_abs_beta": float(np.max(np.abs(beta))),
        "rms_beta": _rms(beta),
        "beta_total_variation_rate": float(np.sum(np.abs(d_beta)) / duration),
        "beta_reversal_rate": reversals / duration,
        "min_altitude": float(np.min(results["altitude"])),
    }
    for name, (true, est) in ESTIMATION_PAIRS.items():
        if true in results and est in results:
            out[f"rms_{name}_estimation_error"] = _rms(np.asarray(results[true], float) - np.asarray(results[est], float))
        else:
            out[f"rms_{name}_estimation_error"] = math.nan
    return out
