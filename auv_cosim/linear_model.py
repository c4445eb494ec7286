"""Linearised vertical-plane model for design (paper Eqs. 10, 14-16).

State order ``x = (w, q, theta, k, x_f)``: heave speed (m/s), pitch rate (rad/s),
pitch relative to the floor (rad), model altitude deviation k (m) and the
disturbance-model state x_f.  Input: wing angle beta (rad).  Disturbance input:
white noise xi through ``G``.  Output ``y = k`` (Eq. 16).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .vehicle import VehicleParams, propeller_force, trim_propeller_rate

STATE_NAMES = ("w", "q", "theta", "k", "x_f")


@dataclass(frozen=True)
class DisturbanceModel:
    """Floor-slope disturbance model, Eq. (14): x_f' = A_f x_f + B_f xi, f = C_f x_f.

    The captions' A_d and G_d are A_f and B_f; C_f = -A_f (unit DC gain
    C_f B_f / -A_f ... per unit of B_f), as in Section 4.2.
    """

    A_f: float = field(default=-0.1, metadata={"unit": "1/s", "description": "disturbance-model pole A_d"})
    B_f: float = field(default=5.0, metadata={"unit": "1", "description": "disturbance-model input gain G_d"})

    @property
    def C_f(self) -> float:
        """Output gain C_f = -A_f (the captions' C_d)."""
        return -self.A_f

    def validate(self) -> None:
        if not (math.isfinite(self.A_f) and self.A_f < 0.0):
            raise ValueError(f"A_d={self.A_f!r} must be < 0 (a stable disturbance model)")
        if not (math.isfinite(self.B_f) and self.B_f > 0.0):
            raise ValueError(f"G_d={self.B_f!r} must be > 0")


@dataclass(frozen=True)
class LinearModel:
    """State-space matrices of Eqs. (15)-(16): x' = A x + B beta + G xi, y = C x."""

    A: np.ndarray
    B: np.ndarray
    G: np.ndarray
    C: np.ndarray
    u0: float

    def as_statespace(self):
        """The model from beta to y as a ``control.StateSpace``."""
        import control

        return control.ss(self.A, self.B, self.C, np.zeros((1, 1)))


def wing_gains(p: VehicleParams, u0: float) -> tuple[float, float]:
    """Wing input gains (gamma_1 [N/rad], gamma_2 [N.m/rad]) of Eq. (10) at V = u0.

    gamma_1 = -0.5 rho S_w V^2 (C_zow - C_xow),
    gamma_2 = 0.5 rho S_w V^2 (d_aw (C_zow - C_xow) - 0.2 c_w C_zow).
    """
    dyn = 0.5 * p.rho * p.S_w * u0 * u0
    gamma_1 = -dyn * (p.C_zow - p.C_xow)
    gamma_2 = dyn * (p.d_aw * (p.C_zow - p.C_xow) - 0.2 * p.c_w * p.C_zow)
    return gamma_1, gamma_2


def heave_pitch_inertia(p: VehicleParams) -> np.ndarray:
    """M_I^p, the (w, q) block of the inertia matrix M_I (Eq. 10)."""
    return np.array(
        [
            [p.m - p.Z_wdot, -p.m * p.x_g - p.Z_qdot],
            [-p.m * p.x_g - p.Z_qdot, p.I_yy - p.M_qdot],
        ]
    )


def heave_pitch_matrix(p: VehicleParams, u0: float) -> np.ndarray:
    """(a_ij) of Eq. (10): (M_I^p)^{-1} u0 [[C_zw, C_zq + s m], [C_mw, C_mq - m x_g]].

    The ``+m`` is the Coriolis term m q u of the heave row linearised at
    (u0, 0, 0) (Appendix A ``Cr``; s = ``coriolis_sign``, -1 for Eq. (1) as
    printed); ``- m x_g`` is the pitch-row term -m x_g u q of ``Cr``, which
    the switch does not flip and which is zero for the paper's x_g = 0.
    The wing incidence lift and the propeller heave force also depend on w
    but Eq. (10) leaves them out (``tests/test_linear_model.py`` quantifies
    them).
    """
    coriolis = p.m * p.coriolis_sign
    d = np.array([[p.C_zw, p.C_zq + coriolis], [p.C_mw, p.C_mq - p.m * p.x_g]])
    return np.linalg.solve(heave_pitch_inertia(p), u0 * d)


def linear_model(p: VehicleParams, u0: float, disturbance: DisturbanceModel | None = None) -> LinearModel:
    """Linearised model of Eqs. (15)-(16) at surge speed ``u0`` (m/s)."""
    if not (math.isfinite(u0) and u0 > 0.0):
        raise ValueError(f"u0={u0!r} must be > 0 m/s")
    dist = disturbance or DisturbanceModel()
    dist.validate()
    a = heave_pitch_matrix(p, u0)
    gamma = np.linalg.solve(heave_pitch_inertia(p), np.array(wing_gains(p, u0)))
    A = np.zeros((5, 5))
    A[:2, :2] = a
    A[2, 1] = 1.0
    A[2, 4] = dist.C_f
    A[3, 0] = -1.0
    A[3, 2] = u0
    A[4, 4] = dist.A_f
    B = np.zeros((5, 1))
    B[:2, 0] = gamma
    G = np.zeros((5, 1))
    G[4, 0] = dist.B_f
    C = np.zeros((1, 5))
    C[0, 3] = 1.0
    return LinearModel(A=A, B=B, G=G, C=C, u0=float(u0))


def propeller_moment_bias(p: VehicleParams, u0: float, nu: float | None = None) -> np.ndarray:
    """The affine term b of x' = A x + B beta + b for the propeller's pitch moment at the trim (5-vector).

    Eq. (7) adds -rho |nu| nu D_p^5 K_Q(J) to the pitch row of the vehicle; at
    the trim (u = u0, w = 0, nu = nu0 of :func:`~auv_cosim.vehicle.trim_propeller_rate`,
    J = u0 / (nu0 D_p)) it is a constant moment M_p0 (about -17 N.m at 2 m/s),
    which Eq. (10) leaves out.  b = (M_I^p)^{-1} (Z_p0, M_p0) in the w and q rows
    (Z_p0 = -rho |nu| D^3 w C_n = 0 at w = 0), zero elsewhere; zero when the
    vehicle's ``propeller_pitch_moment`` is 0.  ``nu``: the propeller rate (rev/s),
    default the surge trim at u0.
    """
    nu0 = trim_propeller_rate(p, u0) if nu is None else float(nu)
    _x, z_p, m_p = propeller_force(p, u0, 0.0, nu0)
    b = np.zeros(5)
    b[:2] = np.linalg.solve(heave_pitch_inertia(p), np.array([z_p, m_p]))
    return b
