"""The closed loop without FMI: the in-process reference run (``--monolithic``).

It steps the same :class:`~auv_cosim.plant.Plant`,
:class:`~auv_cosim.estimation.StateEstimator` and
:class:`~auv_cosim.controller.Controller` objects that the FMUs wrap, in the
master's Gauss-Seidel order (plant, estimator, controller), so that it equals
the co-simulation to rounding.

Loop timing: over the step [t_k, t_k+1] the plant integrates with beta_k and
nu_k held; the estimator then predicts over the same step with beta_k and
updates with the measurement at t_k+1; the controller computes
beta_k+1 = sat(K x_hat_k+1) and nu_k+1 from u at t_k+1.  The only sample of
delay is the zero-order hold on beta itself.

Each recorded row is checked (:mod:`auv_cosim.faults`): a NaN or Inf stops
the run naming the component and variable; a true altitude <= 0 stops it as a
collision.  Both raise a :class:`~auv_cosim.faults.RunStopped` after the row
of that instant; :func:`run_reference` attaches the results so far to it.
"""

from __future__ import annotations

import math

import numpy as np

from .faults import RunStopped, check_collision, check_finite, check_model_domain
from .parameters import make_controller, make_estimator, make_plant
from .signals import PLANT_SIGNALS, SIGNAL_NAMES, SIGNALS  # noqa: F401 - defined there, re-exported

#: Component that computes each column of a row, for the divergence message.
_ROW_NAMES = ("time",) + SIGNAL_NAMES
_ROW_OWNER = {name: ("plant" if name in PLANT_SIGNALS or name == "altitude_error" else
                     "controller" if name in ("beta", "nu", "solve_time", "nmpc_fallbacks") else
                     "estimator" if name.endswith("_hat") else "master") for name in _ROW_NAMES}


def step_count(stop_time: float, step: float) -> int:
    """Number of whole communication steps in ``stop_time`` (integer step counting)."""
    n = int(round(stop_time / step))
    if n < 1 or abs(n * step - stop_time) > 1e-9 * max(1.0, stop_time):
        raise ValueError(f"stop time {stop_time} s is not a whole number of steps of {step} s")
    return n


def iterate_reference(plant_values: dict, estimator_values: dict, controller_values: dict,
                      stop_time: float, step: float, stop_at_collision: bool = True):
    """Yield one row (tuple in :data:`SIGNALS` order, time first) per communication point.

    Raises :class:`~auv_cosim.faults.NonFiniteSignal` or (unless
    ``stop_at_collision`` is False) :class:`~auv_cosim.faults.CollisionDetected`
    after yielding the row where it happened.
    """
    plant = make_plant(plant_values)
    estimator = make_estimator(estimator_values)
    controller = make_controller(controller_values)
    n = step_count(stop_time, step)
    y_d = plant.config.y_d
    beta, nu = controller.beta, controller.nu

    def row(t):
        p = plant
        x0, x1, x2, x3, x4 = estimator.x_hat.tolist()  # Python floats, one call
        return (t, p.x_c, p.z_c, p.floor_z, p.altitude, p.altitude - y_d, p.altitude_deviation, beta, nu,
                p.u, p.w, p.q, p.theta_c, p.theta, p.theta_star, p.f,
                x0, x1, x2, x3, x4, estimator.f_hat, controller.solve_time, float(controller.nmpc_fallbacks))

    def check(r):  # after the row is yielded, so that the caller keeps the row where a run stops
        check_finite(_ROW_OWNER, _ROW_NAMES, r, r[0])
        check_model_domain(r[0], plant.u)
        if stop_at_collision:
            check_collision(r[0], plant.x_c, plant.altitude)

    r = row(0.0)
    yield r
    check(r)
    for k in range(n):
        plant.step(step, beta, nu)
        if not math.isfinite(plant.altitude_deviation):  # name the plant, not the estimator it feeds
            check_finite("plant", PLANT_SIGNALS, [getattr(plant, n) for n in PLANT_SIGNALS], (k + 1) * step)
        valid = plant.altitude_valid
        x_hat = estimator.step(step, beta, plant.altitude_deviation, valid)
        beta, nu = controller.step(step, plant.u, x_hat=x_hat, y=plant.altitude_deviation, valid=valid)
        r = row((k + 1) * step)
        yield r
        check(r)


def run_reference(plant_values: dict, estimator_values: dict, controller_values: dict,
                  stop_time: float, step: float, stop_at_collision: bool = True) -> dict:
    """Run the in-process closed loop; returns ``{"time": array, signal: array, ...}``.

    A :class:`~auv_cosim.faults.RunStopped` (collision, NaN/Inf) is re-raised
    with ``.results`` holding the same dict up to and including the row where
    it happened.
    """
    rows = []
    try:
        for r in iterate_reference(plant_values, estimator_values, controller_values, stop_time, step,
                                   stop_at_collision):
            rows.append(r)
    except RunStopped as exc:
        exc.results = _columns(rows)
        raise
    return _columns(rows)


def _columns(rows: list) -> dict:
    table = np.array(rows, dtype=float).reshape(len(rows), len(_ROW_NAMES))
    return {name: table[:, i] for i, name in enumerate(_ROW_NAMES)}
