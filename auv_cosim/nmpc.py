"""Nonlinear model-predictive wing law (the receding-horizon controller proposed in the paper's Sec. 6.3).

The paper ends by proposing to replace the LQ law beta = K x_hat by a
receding-horizon nonlinear controller that reduces to it for small signals
(Michalska & Mayne) and leaves its experiments to future work.  This module
builds one, as a third ``controller.kind`` (``nmpc``), on what the loop already
has: the estimator's x_hat = (w, q, theta, k, x_f) and the measured surge
speed u, with no look-ahead beyond the single altimeter (the floor ahead is
the estimated disturbance f = C_f x_f of Eq. 14, decaying as the model says).

Prediction model (one place for each equation):

* the vehicle, Eqs. (1)-(7), with the controller's own coefficients
  (:meth:`~auv_cosim.vehicle.VehicleParams.with_scaled_hydrodynamics`, so that
  Figs. 32-33's halved coefficients apply), through
  :func:`~auv_cosim.vehicle.body_rates`: (u', w', q', theta_c');
* the floor-relative state, Eqs. (13), (11), (14), through
  :func:`~auv_cosim.estimation.floor_relative_rates`: (theta', k', x_f');
* RK4 with substeps of at most ``nmpc_substep``, beta held over each shooting
  interval and nu held at the speed loop's command.

The prediction state is z = (u, w, q, theta_c, theta, k, x_f).  theta_c enters
only the restoring term Gamma_g (zero for the paper's neutral vehicle); it is
estimated as theta_hat + theta*_hat with theta*_hat' = -f_hat (Eq. 13),
theta*_hat(0) = 0.

Optimal-control problem over N intervals (the first of length h, the
communication step, the others ``nmpc_interval``; beta_i held over interval i)::

    min  1/2 sum_i [Q_k T_i k_{i+1}^2 + R_beta T_i (beta_i - beta_0)^2 + R_rate (beta_i - beta_{i-1})^2 / T_i]
         + 1/2 (x_N - x_0)^T P (x_N - x_0) + 1/2 rho s^2 + rho s
    s.t. |beta_i| <= beta_max,  |beta_i - beta_{i-1}| <= r T_i  (beta_{-1}: the beta applied now),
         y_d + k_{i+1} >= y_min - s,  s >= 0   (the clearance, soft so the problem is always feasible)

with P the stabilising solution of the continuous Riccati equation of the true
linearisation (:func:`~auv_cosim.linearisation.true_linear_model`) under the
weights (Q_k, R_beta) on x = (w, q, theta, k, x_f): the cost of the rest of the
way under the LQ law of the model the controller predicts with.  (x_0, beta_0)
is the trim that holds k = 0 against the propeller's pitch moment, which the
prediction contains (:func:`~auv_cosim.linearisation.propeller_moment_trim`):
penalising beta itself would trade a steady altitude offset against the wing
angle that trims the vehicle.  Without active constraints, and with R_rate = 0,
the NMPC is that LQ law, beta = beta_0 + K (x - x_0), at small signals.

Solvers (``nmpc_solver``; ``benchmarks/nmpc.py`` measures them):

* ``sqp_rti`` (default): one Gauss-Newton SQP iteration per step (real-time
  iteration, Diehl et al.): the prediction and its sensitivities along the
  previous solution shifted by h, condensed to a dense QP in the N beta moves
  and the slack, solved by qpOASES through CasADi's ``conic``;
* ``sqp``: the same iterations repeated to convergence (at most ``nmpc_max_iterations``);
* ``ipopt``: the same single-shooting NLP solved by IPOPT through CasADi's
  ``nlpsol`` (the model and its Jacobian through a CasADi callback, the
  Hessian by L-BFGS), warm-started from the shifted solution.

It never blocks the loop: the work of a step is bounded (qpOASES' working-set
and CPU-time limits, IPOPT's iteration and wall-time limits), and a step whose
solver fails or whose time exceeds ``nmpc_time_limit`` returns None, on which
:class:`~auv_cosim.controller.Controller` applies the LQ law for that step and
counts a fallback.  Sensitivities are forward differences of the compiled
RK4 (the equations are not written twice, e.g. symbolically).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from ._jit import jit
from .estimation import floor_relative_rates
from .vehicle import VehicleDynamics, VehicleParams, _propeller_input_terms, _wing_input_terms, body_rates

NMPC_SOLVERS = ("sqp_rti", "sqp", "ipopt")
#: The SQP's QP solver: "interior_point" (:func:`interior_point_qp`, compiled, no CasADi) or a CasADi
#: ``conic`` plugin ("qpoases", "daqp", ...); ``benchmarks/nmpc.py`` measures them.
INTERIOR_POINT = "interior_point"
QP_PLUGIN = INTERIOR_POINT
#: Iteration limit and relative tolerance of :func:`interior_point_qp`.
IPM_MAX_ITERATIONS, IPM_TOLERANCE = 50, 1e-12

#: Index of k, and of the (w, q, theta, k, x_f) block, in the prediction state z = (u, w, q, theta_c, theta, k, x_f).
K_INDEX = 5
LINEAR_STATE = (1, 2, 4, 5, 6)
STATE_SIZE = 7


def _n(default, unit, description):
    return field(default=default, metadata={"unit": unit, "description": description})


@dataclass(frozen=True)
class NmpcParams:
    """Horizon, weights, constraints and solver of ``controller.kind = nmpc`` (module docstring)."""

    nmpc_horizon: int = _n(16, "1", "NMPC: shooting intervals N (the first lasts one communication step)")
    nmpc_interval: float = _n(0.25, "s", "NMPC: length of the shooting intervals after the first")
    nmpc_substep: float = _n(0.125, "s", "NMPC: longest RK4 substep of the prediction")
    nmpc_weight_altitude: float = _n(1.0, "1/m2.s", "NMPC: weight Q_k on the altitude deviation k^2 per second")
    nmpc_weight_beta: float = _n(100.0, "1/rad2.s", "NMPC: weight R_beta on beta^2 per second")
    nmpc_weight_beta_rate: float = _n(0.5, "s/rad2", "NMPC: weight R_rate on the wing rate (dbeta/dt)^2 per second")
    nmpc_beta_rate_max: float = _n(1.0, "rad/s", "NMPC: wing rate limit |dbeta/dt| <= r")
    nmpc_y_d: float = _n(10.0, "m", "NMPC: desired altitude y_d of the measured deviation (= plant.y_d)")
    nmpc_min_clearance: float = _n(2.0, "m", "NMPC: minimum clearance y >= y_min over the horizon (soft)")
    nmpc_clearance_weight: float = _n(1.0e4, "1/m2", "NMPC: weight rho of the clearance slack s (rho s^2/2 + rho s)")
    nmpc_time_limit: float = _n(0.04, "s", "NMPC: wall time per step; beyond it the step falls back to the LQ law")
    nmpc_solver: str = _n("sqp_rti", "", "NMPC solver: " + ", ".join(NMPC_SOLVERS))
    nmpc_max_iterations: int = _n(20, "1", "NMPC: iteration limit of the sqp and ipopt solvers")

    def validate(self) -> None:
        """Raise ``ValueError`` naming the first invalid value."""
        if not (isinstance(self.nmpc_horizon, int) and 2 <= self.nmpc_horizon <= 400):
            raise ValueError(f"controller parameter nmpc_horizon={self.nmpc_horizon!r} must be an integer in 2..400")
        if not (isinstance(self.nmpc_max_iterations, int) and self.nmpc_max_iterations >= 1):
            raise ValueError(f"controller parameter nmpc_max_iterations={self.nmpc_max_iterations!r} must be an "
                             "integer >= 1")
        for name in ("nmpc_interval", "nmpc_substep", "nmpc_weight_altitude", "nmpc_weight_beta",
                     "nmpc_beta_rate_max", "nmpc_y_d", "nmpc_clearance_weight", "nmpc_time_limit"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0.0):
                raise ValueError(f"controller parameter {name}={value!r} must be a finite number > 0")
        for name in ("nmpc_weight_beta_rate", "nmpc_min_clearance"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0.0):
                raise ValueError(f"controller parameter {name}={value!r} must be a finite number >= 0")
        if self.nmpc_min_clearance >= self.nmpc_y_d:
            raise ValueError(f"controller parameter nmpc_min_clearance={self.nmpc_min_clearance!r} must be below "
                             f"nmpc_y_d={self.nmpc_y_d!r} m")
        if self.nmpc_solver not in NMPC_SOLVERS:
            raise ValueError(f"controller parameter nmpc_solver={self.nmpc_solver!r} is not one of "
                             f"{', '.join(NMPC_SOLVERS)}")


# ------------------------------------------------------------------------------------------------ kernels

@jit
def prediction_rates(k: tuple, u: float, w: float, q: float, th_c: float, th: float, xf: float, wing: tuple,
                     prop: tuple, c_f: float, a_f: float) -> tuple:
    """dz/dt of z = (u, w, q, theta_c, theta, k, x_f): Eqs. (1)-(7) and Eqs. (13), (11), (14).

    ``k``: :attr:`VehicleDynamics.constants`; ``wing``, ``prop``: the held input
    terms of beta and nu; ``c_f``, ``a_f``: the disturbance model (Eq. 14).
    """
    du, dw, dq, _dx, _dz, dth_c = body_rates(k, u, w, q, th_c, wing, prop)
    dth, dk, dxf = floor_relative_rates(u, w, q, th, xf, c_f, a_f)
    return du, dw, dq, dth_c, dth, dk, dxf


@jit
def _predict_interval(k: tuple, wing: tuple, prop: tuple, c_f: float, a_f: float, z: np.ndarray, duration: float,
                      substeps: int, out: np.ndarray) -> None:
    """RK4 of :func:`prediction_rates` from ``z`` over ``duration`` in ``substeps`` equal steps, into ``out``."""
    dt = duration / substeps
    half, sixth = 0.5 * dt, dt / 6.0
    z0, z1, z2, z3, z4, z5, z6 = z[0], z[1], z[2], z[3], z[4], z[5], z[6]
    for _ in range(substeps):
        a0, a1, a2, a3, a4, a5, a6 = prediction_rates(k, z0, z1, z2, z3, z4, z6, wing, prop, c_f, a_f)
        b0, b1, b2, b3, b4, b5, b6 = prediction_rates(k, z0 + half * a0, z1 + half * a1, z2 + half * a2,
                                                      z3 + half * a3, z4 + half * a4, z6 + half * a6,
                                                      wing, prop, c_f, a_f)
        c0, c1, c2, c3, c4, c5, c6 = prediction_rates(k, z0 + half * b0, z1 + half * b1, z2 + half * b2,
                                                      z3 + half * b3, z4 + half * b4, z6 + half * b6,
                                                      wing, prop, c_f, a_f)
        d0, d1, d2, d3, d4, d5, d6 = prediction_rates(k, z0 + dt * c0, z1 + dt * c1, z2 + dt * c2, z3 + dt * c3,
                                                      z4 + dt * c4, z6 + dt * c6, wing, prop, c_f, a_f)
        z0 = z0 + sixth * (a0 + 2.0 * b0 + 2.0 * c0 + d0)
        z1 = z1 + sixth * (a1 + 2.0 * b1 + 2.0 * c1 + d1)
        z2 = z2 + sixth * (a2 + 2.0 * b2 + 2.0 * c2 + d2)
        z3 = z3 + sixth * (a3 + 2.0 * b3 + 2.0 * c3 + d3)
        z4 = z4 + sixth * (a4 + 2.0 * b4 + 2.0 * c4 + d4)
        z5 = z5 + sixth * (a5 + 2.0 * b5 + 2.0 * c5 + d5)
        z6 = z6 + sixth * (a6 + 2.0 * b6 + 2.0 * c6 + d6)
    out[0], out[1], out[2], out[3], out[4], out[5], out[6] = z0, z1, z2, z3, z4, z5, z6


@jit
def predict(k: tuple, wing_constants: tuple, prop: tuple, c_f: float, a_f: float, z0: np.ndarray,
            betas: np.ndarray, durations: np.ndarray, substeps: np.ndarray, trajectory: np.ndarray) -> None:
    """The predicted states z_0..z_N (rows of ``trajectory``) for the beta sequence ``betas``."""
    trajectory[0, :] = z0
    for i in range(betas.shape[0]):
        wing = _wing_input_terms(wing_constants, betas[i])
        _predict_interval(k, wing, prop, c_f, a_f, trajectory[i], durations[i], substeps[i], trajectory[i + 1])


@jit
def predict_with_sensitivities(k: tuple, wing_constants: tuple, prop: tuple, c_f: float, a_f: float,
                               z0: np.ndarray, betas: np.ndarray, durations: np.ndarray, substeps: np.ndarray,
                               trajectory: np.ndarray, a_mats: np.ndarray, b_vecs: np.ndarray) -> None:
    """:func:`predict`, and per interval i the forward-difference sensitivities of z_{i+1}:
    ``a_mats[i]`` = d z_{i+1} / d z_i (7 x 7), ``b_vecs[i]`` = d z_{i+1} / d beta_i (7).

    Steps sqrt(eps) max(1, |value|): the Gauss-Newton step needs the
    derivatives to a few digits, the prediction itself is exact.
    """
    n = betas.shape[0]
    trajectory[0, :] = z0
    scratch = np.empty(STATE_SIZE)
    perturbed = np.empty(STATE_SIZE)
    rel = 1.4901161193847656e-08  # sqrt(machine epsilon)
    for i in range(n):
        wing = _wing_input_terms(wing_constants, betas[i])
        zi = trajectory[i]
        zn = trajectory[i + 1]
        _predict_interval(k, wing, prop, c_f, a_f, zi, durations[i], substeps[i], zn)
        for j in range(STATE_SIZE):
            for m in range(STATE_SIZE):
                perturbed[m] = zi[m]
            step = rel * max(1.0, abs(zi[j]))
            perturbed[j] = zi[j] + step
            step = perturbed[j] - zi[j]  # the step actually taken, exactly representable
            _predict_interval(k, wing, prop, c_f, a_f, perturbed, durations[i], substeps[i], scratch)
            for m in range(STATE_SIZE):
                a_mats[i, m, j] = (scratch[m] - zn[m]) / step
        beta_step = rel * max(1.0, abs(betas[i]))
        beta_plus = betas[i] + beta_step
        beta_step = beta_plus - betas[i]
        _predict_interval(k, _wing_input_terms(wing_constants, beta_plus), prop, c_f, a_f, zi, durations[i],
                          substeps[i], scratch)
        for m in range(STATE_SIZE):
            b_vecs[i, m] = (scratch[m] - zn[m]) / beta_step


@jit
def condense(a_mats: np.ndarray, b_vecs: np.ndarray, state_sensitivity: np.ndarray, k_sensitivity: np.ndarray) -> None:
    """Sensitivities of the predicted states to the whole beta sequence (single shooting).

    S_0 = 0, S_{i+1} = A_i S_i + b_i e_i^T; ``k_sensitivity[i]`` = row k of
    S_{i+1} (d k_{i+1} / d beta, N), ``state_sensitivity`` = S_N (7 x N).
    """
    n = b_vecs.shape[0]
    s = np.zeros((STATE_SIZE, n))
    t = np.zeros((STATE_SIZE, n))
    for i in range(n):
        for r in range(STATE_SIZE):
            for c in range(i):
                acc = 0.0
                for m in range(STATE_SIZE):
                    acc += a_mats[i, r, m] * s[m, c]
                t[r, c] = acc
            t[r, i] = b_vecs[i, r]
        for r in range(STATE_SIZE):
            for c in range(i + 1):
                s[r, c] = t[r, c]
        for c in range(n):
            k_sensitivity[i, c] = s[K_INDEX, c]
    for r in range(STATE_SIZE):
        for c in range(n):
            state_sensitivity[r, c] = s[r, c]


@jit
def _cholesky_solve(m: np.ndarray, rhs: np.ndarray, out: np.ndarray) -> bool:
    """Solve m out = rhs for symmetric positive definite m (Cholesky in place on a copy); False if not SPD."""
    n = m.shape[0]
    l = m.copy()
    for j in range(n):
        d = l[j, j]
        for k in range(j):
            d -= l[j, k] * l[j, k]
        if not d > 0.0:
            return False
        d = math.sqrt(d)
        l[j, j] = d
        for i in range(j + 1, n):
            acc = l[i, j]
            for k in range(j):
                acc -= l[i, k] * l[j, k]
            l[i, j] = acc / d
    for i in range(n):
        acc = rhs[i]
        for k in range(i):
            acc -= l[i, k] * out[k]
        out[i] = acc / l[i, i]
    for i in range(n - 1, -1, -1):
        acc = out[i]
        for k in range(i + 1, n):
            acc -= l[k, i] * out[k]
        out[i] = acc / l[i, i]
    return True


@jit
def _step_to_boundary(v: np.ndarray, dv: np.ndarray) -> float:
    """Largest alpha in (0, 1] with v + alpha dv >= 0 (v > 0)."""
    alpha = 1.0
    for i in range(v.shape[0]):
        if dv[i] < 0.0:
            a = -v[i] / dv[i]
            if a < alpha:
                alpha = a
    return alpha


@jit
def interior_point_qp(H: np.ndarray, g: np.ndarray, G: np.ndarray, h: np.ndarray, x: np.ndarray,
                      max_iterations: int, tolerance: float) -> int:
    """min 1/2 x^T H x + g^T x subject to G x <= h, by Mehrotra's primal-dual interior-point method.

    H symmetric positive definite (n x n), G (m x n).  Each iteration solves
    (H + G^T diag(z/s) G) dx = r by Cholesky, the predictor with sigma = 0 and
    the corrector with sigma = (mu_aff / mu)^3 and the second-order term, and
    steps 0.99 of the way to the boundary.  Writes x; returns the iterations
    used, or -1 if it did not converge within ``max_iterations`` (relative
    residuals and mu below ``tolerance``) or the system lost definiteness.
    Work is bounded by ``max_iterations`` (about 20 suffice here).
    """
    n, m = H.shape[0], G.shape[0]
    s = np.empty(m)
    z = np.ones(m)
    gx = G @ x  # x: the caller's start (need not be feasible; s starts positive)
    for i in range(m):
        s[i] = max(h[i] - gx[i], 1.0)
    r_d = np.empty(n)
    r_p = np.empty(m)
    w = np.empty(m)
    mat = np.empty((n, n))
    rhs = np.empty(n)
    dx = np.empty(n)
    ds = np.empty(m)
    dz = np.empty(m)
    rc = np.empty(m)
    ds_aff = np.empty(m)
    dz_aff = np.empty(m)
    scale_d = 1.0 + np.max(np.abs(g))
    scale_p = 1.0 + np.max(np.abs(h))
    for iteration in range(max_iterations):
        hx = H @ x
        gtz = G.T @ z
        gx = G @ x
        res_d = 0.0
        for i in range(n):
            r_d[i] = hx[i] + g[i] + gtz[i]
            res_d = max(res_d, abs(r_d[i]))
        res_p = 0.0
        mu = 0.0
        for i in range(m):
            r_p[i] = gx[i] + s[i] - h[i]
            res_p = max(res_p, abs(r_p[i]))
            mu += s[i] * z[i]
        mu /= m
        if res_d <= tolerance * scale_d and res_p <= tolerance * scale_p and mu <= tolerance * scale_d:
            return iteration
        for i in range(m):
            w[i] = z[i] / s[i]
        for a in range(n):
            for b in range(a, n):
                acc = H[a, b]
                for i in range(m):
                    acc += G[i, a] * w[i] * G[i, b]
                mat[a, b] = acc
                mat[b, a] = acc
        for stage in range(2):
            if stage == 0:
                for i in range(m):
                    rc[i] = -s[i] * z[i]
            else:
                alpha_p = _step_to_boundary(s, ds_aff)
                alpha_d = _step_to_boundary(z, dz_aff)
                mu_aff = 0.0
                for i in range(m):
                    mu_aff += (s[i] + alpha_p * ds_aff[i]) * (z[i] + alpha_d * dz_aff[i])
                mu_aff /= m
                sigma = (mu_aff / mu) ** 3
                for i in range(m):
                    rc[i] = -s[i] * z[i] + sigma * mu - ds_aff[i] * dz_aff[i]
            # M dx = -r_d - G^T (S^-1 rc + W r_p)
            for a in range(n):
                acc = -r_d[a]
                for i in range(m):
                    acc -= G[i, a] * (rc[i] / s[i] + w[i] * r_p[i])
                rhs[a] = acc
            if not _cholesky_solve(mat, rhs, dx):
                return -1
            gdx = G @ dx
            for i in range(m):
                ds[i] = -r_p[i] - gdx[i]
                dz[i] = (rc[i] - z[i] * ds[i]) / s[i]
            if stage == 0:
                for i in range(m):
                    ds_aff[i] = ds[i]
                    dz_aff[i] = dz[i]
        alpha = 0.99 * min(_step_to_boundary(s, ds), _step_to_boundary(z, dz))
        alpha = min(1.0, alpha)
        for i in range(n):
            x[i] += alpha * dx[i]
        for i in range(m):
            s[i] += alpha * ds[i]
            z[i] += alpha * dz[i]
    return -1


# ------------------------------------------------------------------------------------------------ controller

def inequality_form(data: dict) -> tuple[np.ndarray, np.ndarray]:
    """(G, h) with G x <= h for the bounds and rows of :meth:`NmpcWingLaw.qp_data` (infinite sides dropped)."""
    n = data["g"].shape[0]
    eye = np.eye(n)
    a = data["a"]
    blocks = [(eye, data["ubx"]), (-eye, -data["lbx"]), (a, data["uba"]), (-a, -data["lba"])]
    rows, limits = [], []
    for matrix, limit in blocks:
        keep = np.isfinite(limit)
        rows.append(matrix[keep])
        limits.append(limit[keep])
    return np.vstack(rows), np.concatenate(limits)


class _stdout_silenced:
    """File descriptor 1 sent to /dev/null for the ``with`` block (a C library's banner), restored after."""

    def __enter__(self):
        import os
        import sys

        try:
            sys.stdout.flush()
            self._saved = os.dup(1)
            null = os.open(os.devnull, os.O_WRONLY)
            os.dup2(null, 1)
            os.close(null)
        except (OSError, ValueError, AttributeError):  # no file descriptor 1 (an embedded host): nothing to hide
            self._saved = None
        return self

    def __exit__(self, *exc):
        import os

        if self._saved is not None:
            os.dup2(self._saved, 1)
            os.close(self._saved)
        return False


class NmpcWingLaw:
    """The NMPC wing law of one controller: its problem data, solver and warm start.

    :meth:`step` returns the wing angle for the next communication step, or
    None when the step must fall back (solver failure, time limit); the last
    step's wall time is :attr:`solve_time` (s) and its outcome :attr:`status`.
    """

    def __init__(self, vehicle: VehicleParams, params: NmpcParams, beta_max: float, c_f: float, a_f: float,
                 terminal_weight: np.ndarray, trim: tuple | None = None, clock=time.perf_counter,
                 qp_plugin: str | None = None):
        """``terminal_weight``: P (5 x 5, :func:`terminal_weight`); ``trim``: (x_0 [5], beta_0) of the cost
        (default zero); ``clock``: the wall clock of the time limit (s); ``qp_plugin``: the SQP's QP
        solver (:data:`QP_PLUGIN`; ``benchmarks/nmpc.py`` measures others).

        The compiled kernels and the solver are made ready here (at the FMU's
        exitInitializationMode), so that the first step is not slower than the others.
        """
        params.validate()
        self.qp_plugin = qp_plugin or QP_PLUGIN  # the module's, looked up now (a benchmark may set it)
        self.params = params
        self.vehicle = vehicle
        self.beta_max = float(beta_max)
        self.c_f, self.a_f = float(c_f), float(a_f)
        self.P = np.asarray(terminal_weight, dtype=float)
        x_0, beta_0 = trim if trim is not None else (np.zeros(5), 0.0)
        self.x_0, self.beta_0 = np.asarray(x_0, dtype=float).reshape(5), float(beta_0)
        self.clock = clock
        self.dynamics = VehicleDynamics(vehicle)
        n = params.nmpc_horizon
        self.n = n
        self.betas = np.zeros(n)  #: the last solution (warm start), beta_i over interval i
        self.durations = np.full(n, float(params.nmpc_interval))
        self.substeps = np.empty(n, dtype=np.int64)
        self._set_substeps()
        self.k_min = params.nmpc_min_clearance - params.nmpc_y_d  #: lowest allowed k (m)
        self.theta_star = 0.0  #: theta*_hat (rad), integrated from -f_hat
        self.solve_time = 0.0
        self.status = "not run"
        self.iterations = 0
        self._trajectory = np.empty((n + 1, STATE_SIZE))
        self._a = np.empty((n, STATE_SIZE, STATE_SIZE))
        self._b = np.empty((n, STATE_SIZE))
        self._gk = np.empty((n, n))
        self._gn = np.empty((STATE_SIZE, n))
        # D beta - e_0 beta_prev = the moves; a lower bidiagonal of +1 / -1
        self._moves = np.eye(n) - np.eye(n, k=-1)
        self._qp = None
        self._nlp = None
        self._warm_up()

    def _warm_up(self) -> None:
        """Compile (or load) the kernels and build the solver with one solve of a problem at rest."""
        z0 = np.zeros(STATE_SIZE)
        z0[0] = 1.0
        self.linearise(z0, self.betas, 0.0)
        if self.params.nmpc_solver == "ipopt":
            self._nlp_solver()
        else:
            with _stdout_silenced():  # qpOASES prints its licence on the first construction
                self._solve_qp(self.qp_data(self.betas, 0.0), math.inf)
        self.iterations = 0
        self.status = "not run"

    def _set_substeps(self) -> None:
        self.substeps[:] = np.maximum(1, np.ceil(self.durations / self.params.nmpc_substep - 1e-9)).astype(np.int64)

    # -- problem pieces ------------------------------------------------------------------
    def initial_state(self, x_hat, u: float) -> np.ndarray:
        """z_0 = (u, w, q, theta_c, theta, k, x_f) from x_hat = (w, q, theta, k, x_f) and the measured u."""
        w, q, theta, k, x_f = (float(v) for v in x_hat)
        return np.array([float(u), w, q, theta + self.theta_star, theta, k, x_f])

    def _shifted_guess(self, h: float) -> np.ndarray:
        """The last solution moved on by h and resampled on the new intervals (first one h long)."""
        starts_old = np.concatenate(([0.0], np.cumsum(self.durations)[:-1]))
        new_durations = np.full(self.n, float(self.params.nmpc_interval))
        new_durations[0] = h
        starts_new = h + np.concatenate(([0.0], np.cumsum(new_durations)[:-1]))
        index = np.clip(np.searchsorted(starts_old, starts_new + 1e-12, side="right") - 1, 0, self.n - 1)
        guess = self.betas[index]
        self.durations = new_durations
        self._set_substeps()
        return np.clip(guess, -self.beta_max, self.beta_max)

    def _propeller_terms(self, nu: float) -> tuple:
        return _propeller_input_terms(self.vehicle._propeller_constants, float(nu))

    def linearise(self, z0: np.ndarray, betas: np.ndarray, nu: float) -> None:
        """Prediction along ``betas`` and its condensed sensitivities (:attr:`_trajectory`, :attr:`_gk`, :attr:`_gn`)."""
        predict_with_sensitivities(self.dynamics.constants, self.vehicle._wing_constants, self._propeller_terms(nu),
                                   self.c_f, self.a_f, z0, betas, self.durations, self.substeps, self._trajectory,
                                   self._a, self._b)
        condense(self._a, self._b, self._gn, self._gk)

    def qp_data(self, betas: np.ndarray, beta_prev: float) -> dict:
        """The condensed Gauss-Newton QP in (delta beta, s) at ``betas`` (after :meth:`linearise`).

        1/2 x^T H x + g^T x, bounds on x, rows A x of the rate and clearance
        constraints (module docstring); ``a`` is (2N) x (N + 1).
        """
        p, n, T = self.params, self.n, self.durations
        qk = p.nmpc_weight_altitude * T
        k_bar = self._trajectory[1:, K_INDEX]
        x_n = self._trajectory[n, LINEAR_STATE] - self.x_0
        gn = self._gn[LINEAR_STATE, :]
        moves = self._moves
        move_weight = p.nmpc_weight_beta_rate / T
        d_bar = moves @ betas
        d_bar[0] -= beta_prev
        gk = self._gk
        H = np.zeros((n + 1, n + 1))
        H[:n, :n] = (gk.T * qk) @ gk + np.diag(p.nmpc_weight_beta * T) + (moves.T * move_weight) @ moves + gn.T @ self.P @ gn
        H[n, n] = p.nmpc_clearance_weight
        g = np.empty(n + 1)
        g[:n] = (gk.T @ (qk * k_bar) + p.nmpc_weight_beta * T * (betas - self.beta_0) + moves.T @ (move_weight * d_bar)
                 + gn.T @ (self.P @ x_n))
        g[n] = p.nmpc_clearance_weight
        a = np.zeros((2 * n, n + 1))
        a[:n, :n] = moves
        a[n:, :n] = gk
        a[n:, n] = 1.0
        rate = p.nmpc_beta_rate_max * T
        lba = np.concatenate((-rate - d_bar, self.k_min - k_bar))
        uba = np.concatenate((rate - d_bar, np.full(n, np.inf)))
        lbx = np.concatenate((-self.beta_max - betas, [0.0]))
        ubx = np.concatenate((self.beta_max - betas, [np.inf]))
        return {"h": 0.5 * (H + H.T), "g": g, "a": a, "lba": lba, "uba": uba, "lbx": lbx, "ubx": ubx}

    def cost(self, z0: np.ndarray, betas: np.ndarray, beta_prev: float, nu: float) -> float:
        """The problem's cost at ``betas`` with the clearance slack its least value (for tests and the sqp solver)."""
        p, n, T = self.params, self.n, self.durations
        traj = np.empty((n + 1, STATE_SIZE))
        predict(self.dynamics.constants, self.vehicle._wing_constants, self._propeller_terms(nu), self.c_f, self.a_f,
                z0, betas, T, self.substeps, traj)
        k = traj[1:, K_INDEX]
        moves = np.diff(np.concatenate(([beta_prev], betas)))
        s = max(0.0, float(np.max(self.k_min - k)))
        x_n = traj[n, LINEAR_STATE] - self.x_0
        return float(0.5 * np.sum(p.nmpc_weight_altitude * T * k * k)
                     + 0.5 * np.sum(p.nmpc_weight_beta * T * (betas - self.beta_0)**2)
                     + 0.5 * np.sum(p.nmpc_weight_beta_rate * moves**2 / T) + 0.5 * x_n @ self.P @ x_n
                     + 0.5 * p.nmpc_clearance_weight * s * s + p.nmpc_clearance_weight * s)

    def predicted_trajectory(self, z0: np.ndarray, betas: np.ndarray, nu: float) -> np.ndarray:
        """z_0..z_N for ``betas`` over the current intervals ((N + 1) x 7)."""
        traj = np.empty((self.n + 1, STATE_SIZE))
        predict(self.dynamics.constants, self.vehicle._wing_constants, self._propeller_terms(nu), self.c_f, self.a_f,
                z0, np.asarray(betas, dtype=float), self.durations, self.substeps, traj)
        return traj

    # -- solvers -----------------------------------------------------------------------------
    def _qp_solver(self):
        if self._qp is None:
            import casadi

            n = self.n
            sparsity = {"h": casadi.Sparsity.dense(n + 1, n + 1), "a": casadi.Sparsity.dense(2 * n, n + 1)}
            options = {"error_on_fail": False}
            if self.qp_plugin == "qpoases":
                # bounded work per step: working-set changes and CPU time (the step's time limit)
                options.update({"printLevel": "none", "hessian_type": "posdef", "nWSR": 20 * (3 * n + 1),
                                "CPUtime": float(self.params.nmpc_time_limit)})
            elif self.qp_plugin == "osqp":
                options["osqp"] = {"verbose": False}
            self._qp = casadi.conic("nmpc_qp", self.qp_plugin, sparsity, options)
        return self._qp

    def _solve_qp(self, data: dict, time_left: float):
        """delta x of the QP, or None (the QP solver failed or ran out of time)."""
        if self.qp_plugin == INTERIOR_POINT:
            G, h = inequality_form(data)
            x = np.zeros(self.n + 1)
            iterations = interior_point_qp(data["h"], data["g"], G, h, x, IPM_MAX_ITERATIONS, IPM_TOLERANCE)
            if iterations < 0 or not np.all(np.isfinite(x)):
                self.status = f"QP solver: no convergence in {IPM_MAX_ITERATIONS} interior-point iterations"
                return None
            return x
        solver = self._qp_solver()
        result = solver(h=data["h"], g=data["g"], a=data["a"], lba=data["lba"], uba=data["uba"], lbx=data["lbx"],
                        ubx=data["ubx"])
        stats = solver.stats()
        if not stats.get("success", False):
            self.status = f"QP solver: {stats.get('return_status', 'failed')}"
            return None
        x = np.asarray(result["x"], dtype=float).ravel()
        if not np.all(np.isfinite(x)):
            self.status = "QP solver: non-finite solution"
            return None
        return x

    def step(self, h: float, x_hat, u: float, nu: float, beta_prev: float, f_hat: float) -> float | None:
        """The wing angle to hold over the next step ``h`` (s), or None to fall back to the LQ law.

        ``x_hat``: (w, q, theta, k, x_f) now; ``u``: measured surge speed (m/s);
        ``nu``: the propeller rate to hold (rev/s); ``beta_prev``: the wing angle
        applied over the step just ended (rad); ``f_hat``: C_f x_f (rad/s), for
        theta*_hat.  The returned beta satisfies |beta| <= beta_max and
        |beta - beta_prev| <= r h.
        """
        started = self.clock()
        limit = self.params.nmpc_time_limit
        self.theta_star -= f_hat * h
        guess = self._shifted_guess(h)
        z0 = self.initial_state(x_hat, u)
        solver = self.params.nmpc_solver
        self.iterations = 0
        try:
            if solver == "ipopt":
                betas = self._solve_ipopt(z0, guess, beta_prev, nu, started)
            else:
                betas = self._solve_sqp(z0, guess, beta_prev, nu, started,
                                        1 if solver == "sqp_rti" else self.params.nmpc_max_iterations)
        except Exception as exc:  # noqa: BLE001 - a solver's exception is a failed step, the loop goes on
            self.status = f"solver error: {type(exc).__name__}: {exc}"
            betas = None
        elapsed = self.clock() - started
        if betas is not None and elapsed > limit:
            self.status = f"time limit: {elapsed:.3g} s > nmpc_time_limit {limit:.3g} s"
            betas = None
        if betas is None:
            # keep the shifted guess, with the wing angle that will be applied instead in front
            self.betas = guess
            self.solve_time = self.clock() - started
            return None
        self.betas = np.clip(betas, -self.beta_max, self.beta_max)
        rate = self.params.nmpc_beta_rate_max * h
        beta = min(self.beta_max, max(-self.beta_max, min(beta_prev + rate, max(beta_prev - rate, float(self.betas[0])))))
        self.betas[0] = beta
        self.status = "ok"
        self.solve_time = self.clock() - started
        return beta

    def after_fallback(self, beta: float) -> None:
        """The law applied ``beta`` instead: the warm start starts from it."""
        self.betas[0] = beta

    def _solve_sqp(self, z0, betas, beta_prev, nu, started, iterations):
        limit = self.params.nmpc_time_limit
        for _ in range(iterations):
            self.linearise(z0, betas, nu)
            if self.clock() - started > limit:
                self.status = f"time limit: passed nmpc_time_limit {limit:.3g} s in the linearisation"
                return None
            x = self._solve_qp(self.qp_data(betas, beta_prev), limit - (self.clock() - started))
            if x is None:
                return None
            self.iterations += 1
            betas = betas + x[:self.n]
            if iterations > 1 and float(np.max(np.abs(x[:self.n]))) < 1e-7:
                break
        return betas

    # -- IPOPT (the measured alternative) ------------------------------------------------------
    def _nlp_solver(self):
        if self._nlp is None:
            self._nlp = _IpoptProblem(self)
        return self._nlp

    def _solve_ipopt(self, z0, guess, beta_prev, nu, started):
        return self._nlp_solver().solve(z0, guess, beta_prev, nu, self.params.nmpc_time_limit - (self.clock() - started))

    # -- state -------------------------------------------------------------------------------------
    def get_state(self) -> tuple:
        return (self.betas.copy(), self.durations.copy(), self.theta_star, self.solve_time, self.status)

    def set_state(self, state: tuple) -> None:
        betas, durations, self.theta_star, self.solve_time, self.status = state
        self.betas = np.array(betas, dtype=float)
        self.durations = np.array(durations, dtype=float)
        self._set_substeps()


class _IpoptProblem:
    """The NMPC's single-shooting NLP for IPOPT (CasADi ``nlpsol``), over the same prediction as the SQP.

    The predicted outputs (k_1..k_N and x_N) and their Jacobian come from
    :func:`predict_with_sensitivities` through a CasADi callback; cost and
    constraints are CasADi expressions of them (the same as
    :meth:`NmpcWingLaw.qp_data`).  L-BFGS Hessian.
    """

    def __init__(self, law: NmpcWingLaw):
        import casadi

        self.law = law
        n = law.n
        p = law.params
        self.context = {"z0": None, "nu": 0.0}
        self.outputs = _rollout_callback_class()("nmpc_rollout", law, self.context)
        x = casadi.MX.sym("x", n + 1)
        beta_prev = casadi.MX.sym("beta_prev")
        durations = casadi.MX.sym("T", n)
        betas, s = x[:n], x[n]
        out = self.outputs(betas)
        k, x_n = out[:n], out[n:] - casadi.DM(law.x_0)
        moves = betas - casadi.vertcat(beta_prev, betas[:n - 1])
        cost = (0.5 * casadi.sum1(p.nmpc_weight_altitude * durations * k**2)
                + 0.5 * casadi.sum1(p.nmpc_weight_beta * durations * (betas - law.beta_0)**2)
                + 0.5 * casadi.sum1(p.nmpc_weight_beta_rate * moves**2 / durations)
                + 0.5 * casadi.mtimes([x_n.T, casadi.DM(law.P), x_n])
                + 0.5 * p.nmpc_clearance_weight * s**2 + p.nmpc_clearance_weight * s)
        constraints = casadi.vertcat(moves - p.nmpc_beta_rate_max * durations,
                                     moves + p.nmpc_beta_rate_max * durations, k + s - law.k_min)
        options = {"print_time": False, "error_on_fail": False,
                   "ipopt": {"print_level": 0, "sb": "yes", "hessian_approximation": "limited-memory",
                             "max_iter": int(p.nmpc_max_iterations), "tol": 1e-6,
                             "warm_start_init_point": "yes", "mu_init": 1e-3}}
        self.solver = casadi.nlpsol("nmpc_nlp", "ipopt",
                                    {"x": x, "p": casadi.vertcat(beta_prev, durations), "f": cost, "g": constraints},
                                    options)
        self.lam_x = np.zeros(n + 1)
        self.lam_g = np.zeros(3 * n)

    def solve(self, z0, guess, beta_prev, nu, time_left):
        n, law = self.law.n, self.law
        if time_left <= 0.0:
            law.status = "time limit: none left for IPOPT"
            return None
        self.context["z0"], self.context["nu"] = z0, nu
        inf = np.inf
        lbg = np.concatenate((np.full(n, -inf), np.zeros(n), np.zeros(n)))
        ubg = np.concatenate((np.zeros(n), np.full(n, inf), np.full(n, inf)))
        lbx = np.concatenate((np.full(n, -law.beta_max), [0.0]))
        ubx = np.concatenate((np.full(n, law.beta_max), [inf]))
        x0 = np.concatenate((guess, [0.0]))
        result = self.solver(x0=x0, p=np.concatenate(([beta_prev], law.durations)), lbx=lbx, ubx=ubx, lbg=lbg,
                             ubg=ubg, lam_x0=self.lam_x, lam_g0=self.lam_g)
        stats = self.solver.stats()
        law.iterations = int(stats.get("iter_count", 0))
        if not stats.get("success", False):
            law.status = f"IPOPT: {stats.get('return_status', 'failed')}"
            return None
        self.lam_x = np.asarray(result["lam_x"]).ravel()
        self.lam_g = np.asarray(result["lam_g"]).ravel()
        return np.asarray(result["x"], dtype=float).ravel()[:n]


def _rollout_callback_class():
    import casadi

    class RolloutCallback(casadi.Callback):
        """beta (N) -> (k_1..k_N, x_N (5)) of the prediction, with its Jacobian from the same sensitivities."""

        def __init__(self, name, law, context, jacobian=False):
            casadi.Callback.__init__(self)
            self.law, self.context, self.jacobian = law, context, jacobian
            self.construct(name, {"enable_fd": False})

        def get_n_in(self):
            return 2 if self.jacobian else 1

        def get_n_out(self):
            return 1

        def get_sparsity_in(self, i):
            n = self.law.n
            return casadi.Sparsity.dense(n, 1) if i == 0 else casadi.Sparsity.dense(n + 5, 1)

        def get_sparsity_out(self, i):
            n = self.law.n
            return casadi.Sparsity.dense(n + 5, n) if self.jacobian else casadi.Sparsity.dense(n + 5, 1)

        def eval(self, arg):
            law = self.law
            betas = np.asarray(arg[0], dtype=float).ravel()
            law.linearise(self.context["z0"], betas, self.context["nu"])
            if self.jacobian:
                return [np.vstack((law._gk, law._gn[LINEAR_STATE, :]))]
            return [np.concatenate((law._trajectory[1:, K_INDEX], law._trajectory[law.n, LINEAR_STATE]))]

        def has_jacobian(self):
            return not self.jacobian

        def get_jacobian(self, name, inames, onames, opts):
            self._jacobian_callback = RolloutCallback(name, self.law, self.context, jacobian=True)
            return self._jacobian_callback

    return RolloutCallback


def terminal_weight(vehicle: VehicleParams, u0: float, disturbance, weights: NmpcParams) -> np.ndarray:
    """P of the terminal cost: the stabilising CARE solution of the true linearisation under (Q_k, R_beta).

    On x = (w, q, theta, k, x_f) (:func:`~auv_cosim.linearisation.true_linear_model`
    of the controller's vehicle at u0): A^T P + P A - P B R^{-1} B^T P + Q = 0
    with Q = Q_k C^T C, R = R_beta, the same weights per second as the stage
    cost, so 1/2 x^T P x is the cost of the rest of the way under its LQ law.
    """
    import scipy.linalg

    from .linearisation import true_linear_model

    model = true_linear_model(vehicle, u0, disturbance)
    q = weights.nmpc_weight_altitude * (model.C.T @ model.C)
    try:
        return scipy.linalg.solve_continuous_are(model.A, model.B, q, np.array([[weights.nmpc_weight_beta]]))
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise ValueError(f"NMPC terminal cost: the Riccati equation of the true linearisation has no stabilising "
                         f"solution ({exc})") from None
