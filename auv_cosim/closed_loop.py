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
"""

from __future__ import annotations

import numpy as np

from .parameters import make_controller, make_estimator, make_plant

#: Recorded signals: (column, unit, description); the CSV and the master use these names.
SIGNALS = (
    ("x_c", "m", "vehicle x position"),
    ("z_c", "m", "vehicle depth (positive down)"),
    ("floor_z", "m", "floor depth under the vehicle"),
    ("altitude", "m", "true altitude y (signed orthogonal distance to the floor)"),
    ("altitude_error", "m", "true altitude deviation y - y_d"),
    ("altitude_deviation", "m", "measured altitude deviation (controller input)"),
    ("beta", "rad", "applied wing angle"),
    ("nu", "rev/s", "propeller rate"),
    ("u", "m/s", "surge speed"),
    ("w", "m/s", "heave speed"),
    ("q", "rad/s", "pitch rate"),
    ("theta_c", "rad", "pitch angle"),
    ("theta", "rad", "pitch relative to the floor theta_c - theta*"),
    ("theta_star", "rad", "floor slope angle at the closest point"),
    ("f", "rad/s", "disturbance f = -d theta*/dt"),
    ("w_hat", "m/s", "estimated heave speed"),
    ("q_hat", "rad/s", "estimated pitch rate"),
    ("theta_hat", "rad", "estimated relative pitch"),
    ("k_hat", "m", "estimated altitude deviation"),
    ("x_f_hat", "1", "estimated disturbance-model state"),
    ("f_hat", "rad/s", "estimated disturbance"),
)
SIGNAL_NAMES = tuple(name for name, _u, _d in SIGNALS)

PLANT_SIGNALS = ("x_c", "z_c", "floor_z", "altitude", "altitude_deviation", "u", "w", "q", "theta_c", "theta",
                 "theta_star", "f")


def step_count(stop_time: float, step: float) -> int:
    """Number of whole communication steps in ``stop_time`` (integer step counting)."""
    n = int(round(stop_time / step))
    if n < 1 or abs(n * step - stop_time) > 1e-9 * max(1.0, stop_time):
        raise ValueError(f"stop time {stop_time} s is not a whole number of steps of {step} s")
    return n


def iterate_reference(plant_values: dict, estimator_values: dict, controller_values: dict,
                      stop_time: float, step: float):
    """Yield one row (tuple in :data:`SIGNALS` order, time first) per communication point."""
    plant = make_plant(plant_values)
    estimator = make_estimator(estimator_values)
    controller = make_controller(controller_values)
    n = step_count(stop_time, step)
    y_d = plant.config.y_d
    beta, nu = controller.beta, controller.nu

    def row(t):
        x = estimator.x_hat
        p = plant
        return (t, p.x_c, p.z_c, p.floor_z, p.altitude, p.altitude - y_d, p.altitude_deviation, beta, nu,
                p.u, p.w, p.q, p.theta_c, p.theta, p.theta_star, p.f,
                x[0], x[1], x[2], x[3], x[4], estimator.f_hat)

    yield row(0.0)
    for k in range(n):
        plant.step(step, beta, nu)
        x_hat = estimator.step(step, beta, plant.altitude_deviation)
        beta, nu = controller.step(step, plant.u, x_hat=x_hat, y=plant.altitude_deviation)
        yield row((k + 1) * step)


def run_reference(plant_values: dict, estimator_values: dict, controller_values: dict,
                  stop_time: float, step: float) -> dict:
    """Run the in-process closed loop; returns ``{"time": array, signal: array, ...}``."""
    rows = np.array(list(iterate_reference(plant_values, estimator_values, controller_values, stop_time, step)))
    names = ("time",) + SIGNAL_NAMES
    return {name: rows[:, i] for i, name in enumerate(names)}
