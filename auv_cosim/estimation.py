"""State estimators in discrete time for a communication step h (paper Eqs. 19, 23-28).

All three run the same predict/update cycle at each step of length h, with the
wing angle beta held over the step and the measurement y taken at the end of
the step (the newest sample, so the loop gains no extra delay):

* ``linear``: Kalman filter on the linear model (15)-(16).  The prediction is
  the exact zero-order-hold discretisation (Phi = e^{A h}); the gain L is the
  steady-state gain of the sampled version of the continuous design: process
  noise Q_d = int_0^h e^{A s} Q_o e^{A^T s} ds (Van Loan), measurement noise
  R_d = R_o / h.  As h -> 0 this filter tends to the continuous filter with
  gain M of Eq. (24).
* ``paper_ekf``: the paper's EKF, Eqs. (26)-(28): the wing input term is the
  nonlinear U_cw (rows 2-3, through (M_I^p)^{-1}) and k evolves by Eq. (11);
  the prediction integrates these with RK4; the gain is the fixed L above.
* ``full_ekf``: continuous-discrete EKF: the covariance is propagated with the
  Jacobian of the same nonlinear model at each step and the gain recomputed.

The LQ gain K is the same for all three (Section 6.2).

Robustness to altimeter faults (docs/faults.md): a step with ``valid=False``
(no new return) only predicts; an innovation e with e^2 / S above the gate
(chi-square with one degree of freedom, S = C P_prior C^T + R_d) is rejected
and the step only predicts.  The fixed-gain modes track the prior variance of
k for the gate during missed updates (P <- Phi P Phi^T + Q_d from the
steady-state posterior), so that S widens over a dropout; the full EKF has
its own P.  After ``max_consecutive_rejections`` rejections in a row the next
sample is accepted whatever its innovation, so that a lost estimator
re-acquires instead of rejecting for ever.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ._jit import jit
from .linear_model import LinearModel, heave_pitch_inertia
from .step_cache import StepCache, same_step
from .vehicle import VehicleParams, _wing_input_terms, _wing_kernel, _wing_kernel_dw

ESTIMATOR_MODES = ("linear", "paper_ekf", "full_ekf")

def van_loan_discretisation(A: np.ndarray, Q: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Phi = e^{A h} and Q_d = int_0^h e^{A s} Q e^{A^T s} ds by Van Loan's method."""
    # scipy.linalg here, not at the top: its import is 0.2 s of every process that imports the schemas
    # (auv_cosim.parameters), a sweep client or a CLI command among them, and only designs need it.
    import scipy.linalg

    n = A.shape[0]
    big = np.zeros((2 * n, 2 * n))
    big[:n, :n] = -A
    big[:n, n:] = Q
    big[n:, n:] = A.T
    e = scipy.linalg.expm(big * h)
    phi = e[n:, n:].T
    q_d = phi @ e[:n, n:]
    return phi, 0.5 * (q_d + q_d.T)


def zoh_input_matrix(A: np.ndarray, B: np.ndarray, h: float) -> np.ndarray:
    """Gamma = int_0^h e^{A s} ds B, the zero-order-hold input matrix."""
    import scipy.linalg  # see van_loan_discretisation

    n, m = B.shape
    big = np.zeros((n + m, n + m))
    big[:n, :n] = A
    big[:n, n:] = B
    return scipy.linalg.expm(big * h)[:n, n:]


@dataclass(frozen=True)
class SampledFilter:
    """Sampled-data Kalman filter of a continuous design at step h."""

    h: float
    Phi: np.ndarray  #: e^{A h}
    Gamma: np.ndarray  #: ZOH input matrix for beta
    Q_d: np.ndarray  #: discrete process-noise covariance
    R_d: float  #: discrete measurement-noise variance R_o / h
    L: np.ndarray  #: steady-state gain (current-estimator form), 5-vector
    P_prior: np.ndarray  #: steady-state prediction covariance
    S: float  #: steady-state innovation variance C P_prior C^T + R_d (m^2)


@jit
def doubling_dare(a: np.ndarray, g: np.ndarray, q: np.ndarray, tolerance: float, max_iterations: int) -> tuple:
    """X = a^T X a - a^T X b (r + b^T X b)^{-1} b^T X a + q with g = b r^{-1} b^T, by structure-preserving
    doubling (Chu, Fan, Lin 2005); ``(X, iterations)``, iterations -1 without convergence.

    a_{k+1} = a_k W^{-1} a_k, g_{k+1} = g_k + a_k W^{-1} g_k a_k^T, h_{k+1} = h_k + a_k^T h_k W^{-1} a_k with
    W = I + g_k h_k, from (a, g, q); h_k -> X quadratically (12-25 iterations for these filters).  Loops,
    not numpy's products: small matrices, no BLAS call (and no BLAS thread pool) on the way.
    """
    n = a.shape[0]
    a = a.copy()
    g = g.copy()
    x = q.copy()
    w = np.empty((n, n))
    v = np.empty((n, 2 * n))
    t = np.empty((n, n))
    for iteration in range(max_iterations):
        for i in range(n):
            for j in range(n):
                acc = 1.0 if i == j else 0.0
                for k in range(n):
                    acc += g[i, k] * x[k, j]
                w[i, j] = acc
                v[i, j] = a[i, j]
                v[i, n + j] = g[i, j]
        # v <- W^{-1} [a, g]: Gaussian elimination with partial pivoting
        for col in range(n):
            pivot = col
            for r in range(col + 1, n):
                if abs(w[r, col]) > abs(w[pivot, col]):
                    pivot = r
            if w[pivot, col] == 0.0:
                return x, -1
            if pivot != col:
                for j in range(n):
                    w[col, j], w[pivot, j] = w[pivot, j], w[col, j]
                for j in range(2 * n):
                    v[col, j], v[pivot, j] = v[pivot, j], v[col, j]
            for r in range(col + 1, n):
                f = w[r, col] / w[col, col]
                if f != 0.0:
                    for j in range(col, n):
                        w[r, j] -= f * w[col, j]
                    for j in range(2 * n):
                        v[r, j] -= f * v[col, j]
        for col in range(n - 1, -1, -1):
            for j in range(2 * n):
                acc = v[col, j]
                for k in range(col + 1, n):
                    acc -= w[col, k] * v[k, j]
                v[col, j] = acc / w[col, col]
        # x_new = x + a^T x v1 (t = x v1 first); change measured against the largest entry
        for i in range(n):
            for j in range(n):
                acc = 0.0
                for k in range(n):
                    acc += x[i, k] * v[k, j]
                t[i, j] = acc
        change, size = 0.0, 0.0
        for i in range(n):
            for j in range(n):
                acc = 0.0
                for k in range(n):
                    acc += a[k, i] * t[k, j]
                if abs(acc) > change:
                    change = abs(acc)
                x[i, j] += acc
                if abs(x[i, j]) > size:
                    size = abs(x[i, j])
        # g_new = g + a v2 a^T (t = a v2 first), a_new = a v1
        for i in range(n):
            for j in range(n):
                acc = 0.0
                for k in range(n):
                    acc += a[i, k] * v[k, n + j]
                t[i, j] = acc
        for i in range(n):
            for j in range(n):
                acc = 0.0
                for k in range(n):
                    acc += t[i, k] * a[j, k]
                g[i, j] += acc
        for i in range(n):
            for j in range(n):
                acc = 0.0
                for k in range(n):
                    acc += a[i, k] * v[k, j]
                t[i, j] = acc
        for i in range(n):
            for j in range(n):
                a[i, j] = t[i, j]
        if not (change < math.inf and size < math.inf):  # Inf or NaN: diverging, no solution this way
            return x, -1
        if change <= tolerance * size:
            return x, iteration + 1
    return x, -1


#: Doubling stops when an iteration changes X by at most this, relative to its largest entry.
DOUBLING_TOLERANCE, DOUBLING_ITERATIONS = 1e-15, 64


def sampled_filter(model: LinearModel, Q_o: np.ndarray, R_o: float, h: float, doubling: bool = False) -> SampledFilter:
    """Discrete-time equivalent of the continuous filter design (Q_o, R_o) at step ``h`` (s).

    The steady-state prediction covariance solves the discrete Riccati equation with scipy's
    ``solve_discrete_are`` (the QZ method), or with ``doubling`` by :func:`doubling_dare`: the same
    solution to 1e-12 relative (its residual is as small), 10-20 times cheaper (no QZ, no BLAS),
    for the steps after the first of a jittered clock (see :class:`StateEstimator`).  Raises
    ``ValueError`` naming the step when the equation has no solution there.
    """
    if not (math.isfinite(h) and h > 0.0):
        raise ValueError(f"communication step h={h!r} must be > 0 s")
    import scipy.linalg  # see van_loan_discretisation

    phi, q_d = van_loan_discretisation(model.A, Q_o, h)
    gamma = zoh_input_matrix(model.A, model.B, h)
    r_d = R_o / h
    C = model.C
    p_prior, iterations = None, -1
    if doubling:
        g = (C.T @ C) / r_d
        p_prior, iterations = doubling_dare(np.ascontiguousarray(phi.T), g, q_d, DOUBLING_TOLERANCE,
                                            DOUBLING_ITERATIONS)
        p_prior = 0.5 * (p_prior + p_prior.T)
    if iterations < 0:  # scipy's, or what doubling did not solve
        try:
            p_prior = scipy.linalg.solve_discrete_are(phi.T, C.T, q_d, np.array([[r_d]]))
        except (ValueError, np.linalg.LinAlgError) as exc:
            raise ValueError(f"no sampled Kalman filter for the communication step h={h:g} s: its discrete Riccati "
                             f"equation has no solution ({exc}); a shorter step may have one") from None
    s = float((C @ p_prior @ C.T)[0, 0]) + r_d
    if not (math.isfinite(s) and s > 0.0 and np.all(np.isfinite(p_prior))):
        raise ValueError(f"no sampled Kalman filter for the communication step h={h:g} s: the innovation variance "
                         f"S={s:g} m^2 is not > 0; a shorter step may have one")
    L = (p_prior @ C.T).ravel() / s
    return SampledFilter(h=h, Phi=phi, Gamma=gamma.ravel(), Q_d=q_d, R_d=r_d, L=L, P_prior=p_prior, S=s)


def _g(default, unit, description):
    return field(default=default, metadata={"unit": unit, "description": description})


@dataclass(frozen=True)
class GatingParams:
    """Innovation gate of the estimator (docs/faults.md)."""

    innovation_gate: float = _g(
        9.0, "1", "reject a sample when innovation^2 / S exceeds this (chi-square, 1 dof; 9 = 3 sigma); 0: no gate")
    max_consecutive_rejections: int = _g(
        10, "1", "after this many rejections in a row the next sample is accepted (re-acquisition)")

    def validate(self) -> None:
        """Raise ``ValueError`` naming the first invalid gating parameter."""
        if not (isinstance(self.innovation_gate, (int, float)) and math.isfinite(self.innovation_gate)
                and self.innovation_gate >= 0.0):
            raise ValueError(f"estimator parameter innovation_gate={self.innovation_gate!r} must be >= 0 (0: off)")
        if not (isinstance(self.max_consecutive_rejections, int) and self.max_consecutive_rejections >= 1):
            raise ValueError(f"estimator parameter max_consecutive_rejections={self.max_consecutive_rejections!r}"
                             " must be an integer >= 1")


@dataclass(frozen=True)
class EstimatorModelParams:
    """What the estimator's model contains beyond the paper's (docs/modelling.md)."""

    propeller_moment_model: int = _g(
        0, "1", "1: the model includes the propeller's pitch moment at the trim (Eq. 7) as the plant applies it "
                "(estimator: in its model's rates; controller: its internal estimator and the LQ law's trim "
                "beta_0 + K (x_hat - x_0)); 0: the paper's model (Eqs. 15, 20, 26-27) without it")

    def validate(self) -> None:
        """Raise ``ValueError`` naming the first invalid value."""
        if self.propeller_moment_model not in (0, 1):
            raise ValueError(f"parameter propeller_moment_model={self.propeller_moment_model!r} must be 0 (the paper's "
                             "estimator model) or 1 (with the propeller's pitch moment)")


@jit
def linear_prediction(phi: np.ndarray, gamma: np.ndarray, x: np.ndarray, beta: float, out: np.ndarray) -> None:
    """One-step prediction of the sampled linear model into ``out``: x_{k+1|k} = Phi x_k + Gamma beta.

    Phi = e^{A h} and Gamma its zero-order-hold input vector (:class:`SampledFilter`).
    ``out`` (not ``x``) receives the prediction: a compiled function that returns a
    new array pays 0.8 us for it, twice the arithmetic and the call together.
    """
    n = x.shape[0]
    for i in range(n):
        acc = gamma[i] * beta
        for j in range(n):
            acc += phi[i, j] * x[j]
        out[i] = acc


@jit
def corrected_estimate(prior: np.ndarray, gain: np.ndarray, innovation: float, out: np.ndarray) -> None:
    """Measurement update into ``out``: x_{k+1|k+1} = x_{k+1|k} + L e, innovation e = y - C x_{k+1|k}."""
    for i in range(prior.shape[0]):
        out[i] = prior[i] + gain[i] * innovation


@jit
def floor_relative_rates(u: float, w: float, q: float, th: float, xf: float, c_f: float, a_f: float) -> tuple:
    """(theta', k', x_f') of the floor-relative state: Eqs. (13), (11) and (14).

    theta = theta_c - theta* gives theta' = q + f with f = C_f x_f (Eq. 13 and the
    disturbance model 14); the altitude deviation k moves with the body velocity's
    component along the floor normal, k' = u sin(theta) - w cos(theta) (Eq. 11);
    x_f' = A_f x_f (Eq. 14 without its noise).  The EKF (at u = u0) and the NMPC's
    prediction (at the predicted u) share these lines.
    """
    return q + c_f * xf, u * math.sin(th) - w * math.cos(th), a_f * xf


@jit
def estimator_rates(c: tuple, w: float, q: float, th: float, xf: float, wing: tuple) -> tuple:
    """Eqs. (26)-(27) on scalars: (w', q', theta', k', x_f') of the EKF model.

    ``c``: :attr:`NonlinearEstimatorModel.constants`; ``wing``: the held wing
    terms :func:`~auv_cosim.vehicle._wing_input_terms` of beta
    (``_wing_kernel(_wing_input_terms(constants, beta), u, w)`` is ``wing_force(p, u, w, beta)``).
    ``b_w``, ``b_q``: the propeller's pitch moment at the trim through
    (M_I^p)^{-1} (:func:`propeller_moment_bias`), zero in the paper's EKF.
    """
    a00, a01, a10, a11, m00, m01, m10, m11, c_f, u0, a_f, b_w, b_q = c
    _xw, zw, mw = _wing_kernel(wing, u0, w)
    d_theta, d_k, d_xf = floor_relative_rates(u0, w, q, th, xf, c_f, a_f)
    return (
        a00 * w + a01 * q + m00 * zw + m01 * mw + b_w,
        a10 * w + a11 * q + m10 * zw + m11 * mw + b_q,
        d_theta,
        d_k,
        d_xf,
    )


@jit
def _propagate_estimate(c: tuple, x: tuple, wing: tuple, h: float, substeps: int) -> tuple:
    """RK4 of :func:`estimator_rates` over ``h`` in ``substeps`` equal steps.

    The operations and their order are those of the vector form
    x + dt/6 (k1 + 2 k2 + 2 k3 + k4).
    """
    dt = h / substeps
    half, sixth = 0.5 * dt, dt / 6.0
    x0, x1, x2, x3, x4 = x
    for _ in range(substeps):
        a0, a1, a2, a3, a4 = estimator_rates(c, x0, x1, x2, x4, wing)
        b0, b1, b2, b3, b4 = estimator_rates(c, x0 + half * a0, x1 + half * a1, x2 + half * a2, x4 + half * a4, wing)
        c0, c1, c2, c3, c4 = estimator_rates(c, x0 + half * b0, x1 + half * b1, x2 + half * b2, x4 + half * b4, wing)
        d0, d1, d2, d3, d4 = estimator_rates(c, x0 + dt * c0, x1 + dt * c1, x2 + dt * c2, x4 + dt * c4, wing)
        x0 = x0 + sixth * (a0 + 2.0 * b0 + 2.0 * c0 + d0)
        x1 = x1 + sixth * (a1 + 2.0 * b1 + 2.0 * c1 + d1)
        x2 = x2 + sixth * (a2 + 2.0 * b2 + 2.0 * c2 + d2)
        x3 = x3 + sixth * (a3 + 2.0 * b3 + 2.0 * c3 + d3)
        x4 = x4 + sixth * (a4 + 2.0 * b4 + 2.0 * c4 + d4)
    return (x0, x1, x2, x3, x4)


@jit
def estimator_jacobian(c: tuple, wing: tuple, w: float, th: float) -> np.ndarray:
    """df/dx of Eqs. (26)-(27) at heave speed ``w`` and pitch ``th``, analytic.

    The wing's dependence on w (through the incidence, Eq. 4) is
    :func:`~auv_cosim.vehicle._wing_kernel_dw`.  ``c``, ``wing``: as for
    :func:`estimator_rates`.
    """
    a00, a01, a10, a11, m00, m01, m10, m11, c_f, u0, a_f, _b_w, _b_q = c
    dz, dm = _wing_kernel_dw(wing, u0, w)
    jac = np.zeros((5, 5))
    jac[0, 0] = a00 + (m00 * dz + m01 * dm)
    jac[0, 1] = a01
    jac[1, 0] = a10 + (m10 * dz + m11 * dm)
    jac[1, 1] = a11
    jac[2, 1] = 1.0
    jac[2, 4] = c_f
    jac[3, 0] = -math.cos(th)
    jac[3, 2] = u0 * math.cos(th) + w * math.sin(th)
    jac[4, 4] = a_f
    return jac


@jit
def _matmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a @ b`` by loops (any layouts, e.g. a transposed view).

    For the 5 x 5 matrices of the EKF, the BLAS call that numba's ``@`` makes
    costs more than the 125 products.
    """
    n, inner, m = a.shape[0], a.shape[1], b.shape[1]
    out = np.empty((n, m))
    for i in range(n):
        for j in range(m):
            acc = 0.0
            for k in range(inner):
                acc += a[i, k] * b[k, j]
            out[i, j] = acc
    return out


@jit
def ekf_covariance_prior(c: tuple, wing: tuple, w: float, th: float, p: np.ndarray, q_d: np.ndarray,
                         h: float) -> np.ndarray:
    """EKF time update of the covariance (Eq. 28): P_prior = Phi P Phi^T + Q_d.

    Phi = I + F h (I + F h (I/2 + F h / 6)), the 3rd-order series of e^{F h},
    F = :func:`estimator_jacobian` at (w, th); Q_d the sampled process noise.
    """
    fh = estimator_jacobian(c, wing, w, th) * h
    eye = np.eye(5)
    phi = eye + _matmul(fh, eye + _matmul(fh, 0.5 * eye + fh / 6.0))
    return _matmul(_matmul(phi, p), phi.T) + q_d


@jit
def nonlinear_prediction(c: tuple, wing_constants: tuple, x: np.ndarray, beta: float, h: float, substeps: int,
                         x_prior: np.ndarray) -> None:
    """EKF state prediction into ``x_prior``: RK4 of Eqs. (26)-(27) from ``x`` over ``h``, ``beta`` held.

    :func:`_propagate_estimate` in ``substeps`` steps, with the wing terms of
    ``beta`` (``VehicleParams._wing_constants``) computed here: one compiled
    call from Python (each costs about 1 us).
    """
    _propagate_into(c, _wing_input_terms(wing_constants, beta), x, h, substeps, x_prior)


@jit
def _propagate_into(c: tuple, wing: tuple, x: np.ndarray, h: float, substeps: int, x_prior: np.ndarray) -> None:
    """:func:`_propagate_estimate` from the array ``x`` into the array ``x_prior``, wing terms given."""
    x0, x1, x2, x3, x4 = _propagate_estimate(c, (x[0], x[1], x[2], x[3], x[4]), wing, h, substeps)
    x_prior[0], x_prior[1], x_prior[2], x_prior[3], x_prior[4] = x0, x1, x2, x3, x4


@jit
def ekf_time_update(c: tuple, wing_constants: tuple, x: np.ndarray, beta: float, p: np.ndarray, q_d: np.ndarray,
                    h: float, substeps: int, x_prior: np.ndarray) -> np.ndarray:
    """Full-EKF time update over ``h`` with ``beta`` held (Eqs. 26-28); returns P_prior, writes x_prior.

    x_prior as :func:`nonlinear_prediction`; P_prior: :func:`ekf_covariance_prior`
    with F at ``x``.  One compiled call for both, the wing terms formed once.
    """
    wing = _wing_input_terms(wing_constants, beta)
    _propagate_into(c, wing, x, h, substeps, x_prior)
    return ekf_covariance_prior(c, wing, x[0], x[2], p, q_d, h)


@jit
def joseph_update(p_prior: np.ndarray, s: float, r_d: float) -> tuple:
    """EKF measurement update of k (C = e_4): (gain P_prior C^T / S, Joseph-form posterior covariance).

    The posterior (I - K C) P_prior (I - K C)^T + K R_d K^T is symmetrised, so
    it stays symmetric positive definite.
    """
    gain = p_prior[:, 3] / s
    ikc = np.eye(5)
    ikc[:, 3] -= gain
    p_post = _matmul(_matmul(ikc, p_prior), ikc.T) + np.outer(gain, gain) * r_d
    return gain, 0.5 * (p_post + p_post.T)


@jit
def ekf_time_update_into(c: tuple, wing_constants: tuple, x: np.ndarray, beta: float, p: np.ndarray,
                         q_d: np.ndarray, h: float, substeps: int, x_prior: np.ndarray, p_prior: np.ndarray) -> None:
    """:func:`ekf_time_update` with P_prior written into ``p_prior`` (the same numbers).

    Returning a new array from a compiled call costs the caller about 0.8 us
    (the array's box); the estimator's step writes into arrays it owns.
    """
    p_prior[:, :] = ekf_time_update(c, wing_constants, x, beta, p, q_d, h, substeps, x_prior)


@jit
def joseph_update_into(p_prior: np.ndarray, s: float, r_d: float, gain: np.ndarray, p_post: np.ndarray) -> None:
    """:func:`joseph_update` with the gain written into ``gain`` and the posterior into ``p_post``."""
    g, post = joseph_update(p_prior, s, r_d)
    gain[:] = g
    p_post[:, :] = post


class NonlinearEstimatorModel:
    """Right-hand side of the EKF model, Eqs. (26)-(27), and its Jacobian.

    x = (w, q, theta, k, x_f); u0 is the nominal surge speed of Eq. (27).
    """

    def __init__(self, vehicle: VehicleParams, model: LinearModel, bias: np.ndarray | None = None):
        """``bias``: the affine term b of :func:`~auv_cosim.linear_model.propeller_moment_bias` (its w and q
        entries enter Eqs. 26-27); None or zeros for the paper's EKF."""
        self.vehicle = vehicle
        self.u0 = model.u0
        self.a = model.A[:2, :2].copy()
        self.minv = np.linalg.inv(heave_pitch_inertia(vehicle))
        self.c_f = float(model.A[2, 4])
        self.a_f = float(model.A[4, 4])
        b_w, b_q = (0.0, 0.0) if bias is None else (float(bias[0]), float(bias[1]))
        #: the constants ``c`` of :func:`estimator_rates`: A[:2, :2] and M^{-1} by rows, C_f, u0, a_f, the
        #: propeller bias (b_w, b_q), as Python floats (the same IEEE products as the arrays)
        self.constants = tuple(float(v) for v in (*self.a.ravel(), *self.minv.ravel(), self.c_f, self.u0, self.a_f,
                                                  b_w, b_q))

    def derivatives(self, x: np.ndarray, beta: float) -> np.ndarray:
        """dx/dt of x = (w, q, theta, k, x_f), Eqs. (26)-(27)."""
        w, q, th, _k, xf = (float(v) for v in x)
        return np.array(estimator_rates(self.constants, w, q, th, xf,
                                        _wing_input_terms(self.vehicle._wing_constants, float(beta))))

    def propagate(self, x: np.ndarray, beta: float, h: float, substeps: int, out: np.ndarray | None = None
                  ) -> np.ndarray:
        """RK4 of :func:`estimator_rates` over ``h`` in ``substeps`` equal steps, beta held (into ``out``)."""
        out = np.empty(5) if out is None else out
        nonlinear_prediction(self.constants, self.vehicle._wing_constants, np.asarray(x, dtype=float), float(beta),
                             float(h), int(substeps), out)
        return out

    def jacobian(self, x: np.ndarray, beta: float) -> np.ndarray:
        """df/dx at x (:func:`estimator_jacobian`)."""
        wing = _wing_input_terms(self.vehicle._wing_constants, float(beta))
        return estimator_jacobian(self.constants, wing, float(x[0]), float(x[2]))


class StateEstimator:
    """Discrete-time estimator of x = (w, q, theta, k, x_f) in one of :data:`ESTIMATOR_MODES`.

    Outputs after each :meth:`step`: ``x_hat``, ``innovation`` (m, of the last
    valid sample, 0 when there was none), ``normalised_innovation``
    (innovation / sqrt(S)), ``rejected_count`` (samples rejected by the gate)
    and ``invalid_count`` (steps without a valid sample).  The whole hidden
    state is listed in :meth:`get_state`.
    """

    #: RK4 substeps per communication step for the EKF prediction.
    SUBSTEPS = 2

    def __init__(self, vehicle: VehicleParams, model: LinearModel, Q_o: np.ndarray, R_o: float, mode: str = "linear",
                 gating: GatingParams | None = None, bias: np.ndarray | None = None):
        """``bias``: a known constant term b of the model's rates, x' = A x + B beta + b
        (:func:`~auv_cosim.linear_model.propeller_moment_bias`); None: the paper's model."""
        if mode not in ESTIMATOR_MODES:
            raise ValueError(f"estimator mode {mode!r} is not one of {', '.join(ESTIMATOR_MODES)}")
        gating = gating or GatingParams()
        gating.validate()
        self.mode = mode
        self.model = model
        self.Q_o = Q_o
        self.R_o = R_o
        self.gate = float(gating.innovation_gate)
        self.max_consecutive_rejections = int(gating.max_consecutive_rejections)
        self.bias = None if bias is None else np.array(bias, dtype=float).reshape(5)
        self.nonlinear = NonlinearEstimatorModel(vehicle, model, self.bias)
        #: the sampled filter and (linear mode with a bias) int_0^h e^{A s} ds b, per step: a few kept (a rig's
        #: jittered clock asks for a new step every time; an unbounded cache grew by one design per step)
        #: s, the first step this estimator ran: its filter is scipy's (as a fixed-step run has always had it);
        #: the other steps' (a jittered clock) are solved by doubling, 10-20 times cheaper.  Part of the state,
        #: so that a restored state gets the same filters bit for bit.
        self.nominal_step = math.nan
        self._filters = StepCache(self._design_filter)
        self._bias_steps = StepCache(lambda h: zoh_input_matrix(self.model.A, self.bias.reshape(5, 1), h).ravel())
        self.x_hat = np.zeros(5)
        self._prior = np.empty(5)
        self._p_prior = np.empty((5, 5))  # full EKF's scratch: P_prior and the gain of a step
        self._gain = np.empty(5)
        self.P: np.ndarray | None = None
        self.innovation = 0.0
        self.normalised_innovation = 0.0
        self.rejected_count = 0
        self.invalid_count = 0
        self.consecutive_rejections = 0
        # Fixed-gain modes: covariance after missed updates, for the gate only
        # (None: the steady state of the sampled filter holds).
        self._p_missed: np.ndarray | None = None

    def filter_for(self, h: float) -> SampledFilter:
        """The sampled filter for step ``h``, computed for a new step and kept for the few used last."""
        if self.nominal_step != self.nominal_step:  # NaN: the first step is the nominal one
            self.nominal_step = float(h)
        return self._filters(h)

    def _design_filter(self, h: float) -> SampledFilter:
        doubling = round(h, 12) != round(self.nominal_step, 12)
        return sampled_filter(self.model, self.Q_o, self.R_o, h, doubling=doubling)

    def _bias_step(self, h: float) -> np.ndarray:
        """The zero-order-hold effect of the constant bias b over ``h``: int_0^h e^{A s} ds b."""
        return self._bias_steps(h)

    def step(self, h: float, beta: float, y: float, valid: bool = True) -> np.ndarray:
        """Advance one step: predict over ``h`` with ``beta`` held, update with ``y`` at the end.

        Parameters
        ----------
        h : communication step (s)
        beta : wing angle applied over the step (rad)
        y : measured altitude deviation at the end of the step (m)
        valid : False when there is no new valid altimeter sample: predict only

        Raises ``ValueError`` for a non-finite ``beta`` or (valid) ``y``.
        """
        if not (math.isfinite(beta) and (math.isfinite(y) or not valid)):
            raise ValueError(f"estimator input not finite: beta={beta!r}, altitude_deviation={y!r}")
        filt = self.filter_for(h)
        prior = self._prior  # scratch: x_hat itself is a new array each step
        if self.mode == "linear":
            linear_prediction(filt.Phi, filt.Gamma, self.x_hat, float(beta), prior)
            if self.bias is not None:
                prior += self._bias_step(h)
        elif self.mode == "paper_ekf":
            self.nonlinear.propagate(self.x_hat, beta, h, self.SUBSTEPS, prior)
        # Scalars as Python floats: cheaper than numpy scalars, and the same IEEE results.
        if self.mode == "full_ekf":
            p_prior = self._full_ekf_prior(filt, beta, h, prior)
            s = float(p_prior[3, 3]) + filt.R_d
        elif self._p_missed is None:
            p_prior, s = None, filt.S
        else:
            p_prior = filt.Phi @ self._p_missed @ filt.Phi.T + filt.Q_d
            s = float(p_prior[3, 3]) + filt.R_d

        accept = False
        if not valid:
            self.invalid_count += 1
            self.innovation = 0.0
            self.normalised_innovation = 0.0
        else:
            e = y - float(prior[3])
            self.innovation = e
            self.normalised_innovation = e / math.sqrt(s)
            if self.gate > 0.0 and e * e > self.gate * s and self.consecutive_rejections < self.max_consecutive_rejections:
                self.rejected_count += 1
                self.consecutive_rejections += 1
            else:
                accept = True
                self.consecutive_rejections = 0

        if accept:
            if self.mode == "full_ekf":
                gain = self._full_ekf_update(p_prior, s, filt.R_d)
            else:
                gain = filt.L
                self._p_missed = None
            self.x_hat = np.empty(5)  # a new array: a caller may keep the last one
            corrected_estimate(prior, gain, e, self.x_hat)
        else:
            if self.mode == "full_ekf":
                self.P = 0.5 * (p_prior + p_prior.T)
            else:
                self._p_missed = filt.P_prior if p_prior is None else p_prior
            self.x_hat = prior.copy()  # prior is the scratch array
        return self.x_hat

    def _full_ekf_prior(self, filt: SampledFilter, beta: float, h: float, x_prior: np.ndarray) -> np.ndarray:
        """P_prior of :func:`ekf_time_update` (F the Jacobian at x_hat); its x_prior into ``x_prior``."""
        if self.P is None:
            self.P = filt.P_prior - np.outer(filt.L, filt.L) * (filt.P_prior[3, 3] + filt.R_d)
        model = self.nonlinear
        p_prior = self._p_prior  # scratch: read by this step only
        ekf_time_update_into(model.constants, model.vehicle._wing_constants, self.x_hat, float(beta), self.P,
                             filt.Q_d, float(h), self.SUBSTEPS, x_prior, p_prior)
        return p_prior

    def _full_ekf_update(self, p_prior: np.ndarray, s: float, r_d: float) -> np.ndarray:
        """Gain and Joseph-form posterior of :func:`joseph_update`; keeps the posterior in ``P``."""
        self.P = np.empty((5, 5))  # a new array each step, as x_hat: a caller may keep the last one
        joseph_update_into(p_prior, float(s), float(r_d), self._gain, self.P)
        return self._gain

    @property
    def f_hat(self) -> float:
        """Estimated disturbance f_hat = C_f x_f_hat (rad/s)."""
        return self.nonlinear.c_f * float(self.x_hat[4])

    def get_state(self) -> tuple:
        """Copy of the whole hidden state (for fmi2GetFMUstate)."""
        return (self.x_hat.copy(), None if self.P is None else self.P.copy(), self.innovation,
                self.normalised_innovation, self.rejected_count, self.invalid_count, self.consecutive_rejections,
                None if self._p_missed is None else self._p_missed.copy(), self.nominal_step)

    def set_state(self, state: tuple) -> None:
        """Restore :meth:`get_state`'s tuple (its first eight items alone keep the nominal step);
        ``ValueError`` for arrays of the wrong shape (a host's bytes)."""
        (x_hat, P, innovation, normalised_innovation, rejected_count, invalid_count, consecutive_rejections,
         p_missed, *nominal) = state
        n = len(self.x_hat)
        if np.shape(x_hat) != (n,) or any(m is not None and np.shape(m) != (n, n) for m in (P, p_missed)):
            raise ValueError(f"estimator state: x_hat must have {n} values and its covariances be {n} x {n}")
        (self.innovation, self.normalised_innovation, self.rejected_count, self.invalid_count,
         self.consecutive_rejections) = (innovation, normalised_innovation, rejected_count, invalid_count,
                                         consecutive_rejections)
        self.x_hat = np.array(x_hat, dtype=float)
        self.P = None if P is None else np.array(P, dtype=float)
        self._p_missed = None if p_missed is None else np.array(p_missed, dtype=float)
        if nominal and not same_step(nominal[0], self.nominal_step):
            self.nominal_step = float(nominal[0])
            self._filters = StepCache(self._design_filter)  # its entries were designed for another nominal step
