"""The true linearisation: a numerical Jacobian of the nonlinear vehicle and altimeter at the trim.

The paper designs on Eq. (10), which keeps the drag, Coriolis and wing-input
terms of Eqs. (1)-(7) linearised at (u0, w = q = 0, beta = 0) but leaves out
what the wing's incidence lift (epsilon = asin(w / V), Eq. 4) and the
propeller's heave force (Eq. 7) contribute to d(w', q')/dw
(``docs/modelling.md``).  This module linearises the library's own vehicle
(:meth:`~auv_cosim.vehicle.VehicleDynamics.derivatives`) and altimeter
(:func:`~auv_cosim.altimeter.altimeter_reading`) numerically at the trim, on
the same state x = (w, q, theta, k, x_f) and with the same disturbance model
(Eq. 14) as Eq. (15), so that a design made on Eq. (10) can be checked on the
plant it is applied to.

Trim: u = u0, w = q = 0, theta_c = 0, beta = 0, nu = nu0
(:func:`~auv_cosim.vehicle.trim_propeller_rate`), the vehicle at altitude
y_d over a flat floor (theta* = 0).  Coordinates: theta = theta_c - theta*,
so theta' = q + f exactly (Eq. 13); k = y - y_d with y the altimeter's
orthogonal distance, k' = grad y . (x_c', z_c') (Eq. 11 at the trim).  The
surge speed u is left out, as in Eq. (10): at the trim d u'/d(w, q, beta) = 0
(the Coriolis and wing-drag terms are quadratic in w, q, alpha), so u is not
excited by beta and the transfer from beta to y is that of the five states.
"""

from __future__ import annotations

import numpy as np

from .altimeter import altimeter_reading
from .linear_model import DisturbanceModel, LinearModel, propeller_moment_bias
from .seabed import make_profile
from .vehicle import VehicleDynamics, VehicleParams, trim_propeller_rate

#: Relative step of the central differences (the Richardson step halves it).
DIFFERENCE_STEP = 1e-6


def _richardson_column(function, point: np.ndarray, index: int, step: float) -> np.ndarray:
    """d function / d point[index] by central differences at ``step`` and ``step / 2``, one Richardson step.

    2 D(h/2) - D(h) cancels the O(h^2) error of a smooth function and is exact
    for the cross-flow term 2.1 |alpha| alpha of Eq. (6), whose central
    difference at alpha = 0 has an O(h) error (it is not twice differentiable there).
    """

    def central(h):
        plus, minus = point.copy(), point.copy()
        plus[index] += h
        minus[index] -= h
        return (np.asarray(function(plus)) - np.asarray(function(minus))) / (2.0 * h)

    return 2.0 * central(0.5 * step) - central(step)


def vehicle_jacobian(vehicle: VehicleParams, state, beta: float, nu: float,
                     step: float = DIFFERENCE_STEP) -> tuple[np.ndarray, np.ndarray]:
    """(d s'/d s [6 x 6], d s'/d beta [6]) of Eqs. (1)-(2) at ``state`` = (u, w, q, x_c, z_c, theta_c).

    Central differences of :meth:`VehicleDynamics.derivatives` with one
    Richardson step (:func:`_richardson_column`), step ``step`` scaled by
    max(1, |value|) per variable.
    """
    dynamics = VehicleDynamics(vehicle)
    point = np.array([*(float(v) for v in state), float(beta)])

    def rates(x):
        return dynamics.derivatives(tuple(x[:6]), x[6], nu)

    columns = [_richardson_column(rates, point, i, step * max(1.0, abs(point[i]))) for i in range(7)]
    jac = np.column_stack(columns)
    return jac[:, :6], jac[:, 6]


def altitude_gradient(profile, x_c: float, z_c: float, step: float = DIFFERENCE_STEP) -> np.ndarray:
    """(dy/dx_c, dy/dz_c) of the altimeter's signed orthogonal distance y (Sec. 3.1), numerically."""
    point = np.array([float(x_c), float(z_c)])

    def altitude(x):
        return altimeter_reading(profile, x[0], x[1], 0.0, 0.0).altitude

    return np.array([_richardson_column(altitude, point, i, step * max(1.0, abs(point[i]))) for i in range(2)])


def true_linear_model(vehicle: VehicleParams, u0: float, disturbance: DisturbanceModel | None = None,
                      nu: float | None = None, y_d: float = 10.0) -> LinearModel:
    """The vehicle (Eqs. 1-7) and altimeter (Sec. 3.1) linearised numerically at the trim, as Eq. (15).

    Parameters
    ----------
    vehicle : the vehicle's coefficients (the plant's, not hydro-scaled)
    u0 : trim surge speed (m/s)
    disturbance : the floor-slope model of Eq. (14) (default A_d = -0.1, G_d = 5)
    nu : propeller rate at the trim (rev/s); default the surge trim at u0
    y_d : altitude of the trim above the flat floor (m); a flat floor makes the result independent of it

    Returns
    -------
    LinearModel
        A, B, G, C on x = (w, q, theta, k, x_f), beta to y = k: the rows of w
        and q from the vehicle's Jacobian (with the incidence lift and the
        propeller heave force that Eq. (10) leaves out, and the restoring
        term in theta), theta' = q + C_f x_f, k' from the altimeter's
        gradient, x_f' = A_f x_f.
    """
    if not (np.isfinite(u0) and u0 > 0.0):
        raise ValueError(f"u0={u0!r} must be > 0 m/s")
    vehicle.validate()
    dist = disturbance or DisturbanceModel()
    dist.validate()
    nu0 = trim_propeller_rate(vehicle, u0) if nu is None else float(nu)
    floor = make_profile("line", slope=0.0, z0=0.0)
    z_c = -float(y_d)  # z down: the flat floor at z = 0 lies y_d below the vehicle
    jac_s, jac_beta = vehicle_jacobian(vehicle, (u0, 0.0, 0.0, 0.0, z_c, 0.0), 0.0, nu0)
    grad_y = altitude_gradient(floor, 0.0, z_c)
    # state indices of (u, w, q, x_c, z_c, theta_c); the position rows are (x_c', z_c')
    w, q, theta_c = 1, 2, 5
    k_rate = grad_y @ jac_s[3:5, :]  # d k'/d s = grad y . d(x_c', z_c')/d s
    A = np.zeros((5, 5))
    A[0:2, 0] = jac_s[1:3, w]
    A[0:2, 1] = jac_s[1:3, q]
    A[0:2, 2] = jac_s[1:3, theta_c]
    A[2, 1] = jac_s[theta_c, q]  # theta_c' = q
    A[2, 4] = dist.C_f
    A[3, 0], A[3, 1], A[3, 2] = k_rate[w], k_rate[q], k_rate[theta_c]
    A[4, 4] = dist.A_f
    B = np.zeros((5, 1))
    B[0:2, 0] = jac_beta[1:3]
    B[3, 0] = grad_y @ jac_beta[3:5]
    G = np.zeros((5, 1))
    G[4, 0] = dist.B_f
    C = np.zeros((1, 5))
    C[0, 3] = 1.0
    return LinearModel(A=A, B=B, G=G, C=C, u0=float(u0))


def propeller_moment_trim(vehicle: VehicleParams, u0: float, nu: float | None = None) -> tuple[np.ndarray, float]:
    """(x_0, beta_0): the equilibrium with k = 0 over a flat floor of the vehicle with its propeller moment.

    The affine model x' = A x + B beta + b of the true linearisation
    (:func:`true_linear_model`) and the propeller's pitch moment at the trim
    (:func:`~auv_cosim.linear_model.propeller_moment_bias`): with q = 0, f = 0
    and k' = 0 (-w + u0 theta = 0) the w and q rows give w_0 and beta_0; x_0 =
    (w_0, 0, w_0 / u0, 0, 0).  The LQ law beta = beta_0 + K (x_hat - x_0) then
    holds the vehicle at k = 0 against the moment, which beta = K x_hat (Eq. 20)
    can only do with a steady altitude offset (docs/modelling.md).  At 2 m/s:
    beta_0 = -0.0092 rad, w_0 = 0.011 m/s.  ``nu``: the propeller rate (rev/s), default the surge trim at u0.
    """
    model = true_linear_model(vehicle, u0, nu=nu)
    b = propeller_moment_bias(vehicle, u0, nu)
    A, B = model.A, model.B
    # unknowns (w, beta); theta = w / u0 enters the w and q rows through A[:, 2] (the restoring term)
    rows = np.array([[A[0, 0] + A[0, 2] / u0, B[0, 0]], [A[1, 0] + A[1, 2] / u0, B[1, 0]]])
    w_0, beta_0 = np.linalg.solve(rows, -b[:2])
    return np.array([w_0, 0.0, w_0 / u0, 0.0, 0.0]), float(beta_0)


#: Frequency (rad/s) at which :func:`design_on_both_models` reports the plants' phase (the issue's comparison).
PHASE_CHECK_RAD_S = 0.1


def plant_phase_deg(model: LinearModel, omega_rad_s: float = PHASE_CHECK_RAD_S) -> float:
    """Phase (deg) of the plant beta -> y, C (j omega I - A)^{-1} B, at ``omega_rad_s``."""
    n = model.A.shape[0]
    value = (model.C @ np.linalg.solve(1j * omega_rad_s * np.eye(n) - model.A, model.B))[0, 0]
    return float(np.degrees(np.angle(value)))


def design_on_both_models(design, vehicle: VehicleParams) -> dict:
    """The closed loop of an LQG/LTR or FW-LQG design on Eq. (10) and on the true linearisation.

    ``design``: :class:`~auv_cosim.lqg.LqgDesign` or :class:`~auv_cosim.fwlqg.FwLqgDesign`
    (designed on Eq. 10 of the hydro-scaled vehicle, as the paper does);
    ``vehicle``: the plant's coefficients (unscaled).  Returns ``{"eq10": ...,
    "true": ...}``, each a dict with ``model`` (LinearModel), ``poles``
    (closed-loop, 1/s), ``stable``, ``margins``
    (:class:`~auv_cosim.lqg.LoopMargins`, meaningful when stable) and
    ``plant_phase_deg`` (at :data:`PHASE_CHECK_RAD_S`).
    """
    params = design.params
    models = {"eq10": design.model, "true": true_linear_model(vehicle, params.u0, params.disturbance)}
    out = {}
    for name, model in models.items():
        plant = model.as_statespace()
        poles = design.closed_loop_poles(plant)
        out[name] = {"model": model, "poles": poles, "stable": bool(np.all(poles.real < 0.0)),
                     "margins": design.margins(plant), "plant_phase_deg": plant_phase_deg(model)}
    return out
