"""Nonlinear vertical-plane AUV model (paper Section 2, Eqs. 1-7, Appendix A).

State ``(u, w, q, x_c, z_c, theta_c)``: surge and heave speed (m/s), pitch rate
(rad/s), position of the reference point C in the earth frame (m, z positive
down) and pitch angle (rad, positive nose up).  Inputs: wing angle ``beta``
(rad) and propeller rotation rate ``nu`` (rev/s).

The hot path (:func:`vehicle_derivatives`, :func:`rk4_step`) is plain scalar
``math`` on floats: it is called four times per internal integration step and a
numpy call costs more than the whole right-hand side.

Readings of the printed equations (see ``docs/modelling.md``):

* Coriolis, Eq. (1): the Appendix A matrix ``Cr`` (rigid-body term
  ``m q (-w + x_g q, u + z_g q, -x_g u - z_g w)``), which is what the linear
  model Eq. (10) is built on.  ``coriolis="eq1"`` flips the sign of the (u, w)
  block to the matrix printed in Eq. (1).
* Wing moment, Eq. (6), third row: force times lever arm
  ``M_w = -Z_w (-0.2 c_w cos(beta) + d_aw) + X_w (0.2 c_w sin(beta))``;
  ``wing_moment="printed"`` keeps the extra ``0.5 rho S_w V^2`` factor.
* Cross-flow lift, Eq. (6): ``2.1 |alpha| alpha`` (a symmetric wing);
  ``crossflow="printed"`` gives the printed ``2.1 alpha^2``.
* Propeller pitch moment, Eq. (7), third row: kept (``propeller_pitch_moment``),
  as the paper adds it to the pitch row.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace

import numpy as np

#: Names of the vehicle state components, in order.
STATE_NAMES = ("u", "w", "q", "x_c", "z_c", "theta_c")

_COEFFICIENT_NAMES = ("C_xu", "C_zw", "C_zq", "C_mw", "C_mq")


def _p(default, unit, description):
    return field(default=default, metadata={"unit": unit, "description": description})


@dataclass(frozen=True)
class VehicleParams:
    """Every Appendix A coefficient, SI units, the paper's values as defaults."""

    # Hydrodynamic drag matrix D_h (Appendix A); the force is u * D_h * (u, w, q).
    C_xu: float = _p(-51.0, "kg/m", "surge drag coefficient, D_h[0,0]")
    C_zw: float = _p(-303.0, "kg/m", "heave drag coefficient, D_h[1,1]")
    C_zq: float = _p(-300.0, "kg", "heave force from pitch rate, D_h[1,2]")
    C_mw: float = _p(303.0, "kg", "Munk moment from heave, D_h[2,1] (destabilising, > 0)")
    C_mq: float = _p(-360.0, "kg.m", "pitch damping, D_h[2,2]")
    # Rigid body.
    m: float = _p(800.0, "kg", "vehicle mass")
    I_yy: float = _p(660.0, "kg.m2", "moment of inertia about the y axis")
    g: float = _p(9.8, "m/s2", "gravitational acceleration")
    rho: float = _p(1025.0, "kg/m3", "sea-water density")
    x_g: float = _p(0.0, "m", "centre of gravity, x in the body frame")
    z_g: float = _p(0.0, "m", "centre of gravity, z in the body frame")
    x_b: float = _p(0.0, "m", "centre of buoyancy, x in the body frame (paper: xf)")
    z_b: float = _p(0.0, "m", "centre of buoyancy, z in the body frame (paper: zf)")
    volume: float = _p(800.0 / 1025.0, "m3", "displaced volume (paper: Vol = m/rho, neutral)")
    # Added masses (Appendix A: all zero; 'always negative').
    X_udot: float = _p(0.0, "kg", "added mass in surge (paper: Xu_p)")
    X_wdot: float = _p(0.0, "kg", "added mass surge/heave (paper: Xw_p)")
    X_qdot: float = _p(0.0, "kg.m", "added mass surge/pitch (paper: Xq_p)")
    Z_wdot: float = _p(0.0, "kg", "added mass in heave (paper: Zw_p)")
    Z_qdot: float = _p(0.0, "kg.m", "added mass heave/pitch (paper: Zq_p)")
    M_qdot: float = _p(0.0, "kg.m2", "added inertia in pitch (paper: Mq_p)")
    # Wings (Eq. 6).
    C_zow: float = _p(1.25 / (15.0 * math.pi / 180.0), "1/rad", "wing lift reference coefficient")
    C_xow: float = _p(0.01, "1", "wing drag reference coefficient")
    d_aw: float = _p(-1.5, "m", "wing location along x from C")
    c_w: float = _p(0.2, "m", "wing chord")
    b_w: float = _p(1.0, "m", "wing span")
    crossflow_coefficient: float = _p(2.1, "1", "cross-flow lift coefficient of Eq. (6)")
    beta_max: float = _p(math.pi / 2.0, "rad", "wing deflection limit |beta| <= beta_max")
    # Propeller (Eq. 7).
    C_t0: float = _p(0.50539, "1", "thrust polynomial K_T(J), J^0")
    C_t1: float = _p(-0.088971, "1", "thrust polynomial K_T(J), J^1")
    C_t2: float = _p(-0.22960, "1", "thrust polynomial K_T(J), J^2")
    C_t3: float = _p(0.046836, "1", "thrust polynomial K_T(J), J^3")
    C_q0: float = _p(0.090271, "1", "torque polynomial K_Q(J), J^0")
    C_q1: float = _p(-0.013470, "1", "torque polynomial K_Q(J), J^1")
    C_q2: float = _p(-0.023529, "1", "torque polynomial K_Q(J), J^2")
    C_q3: float = _p(-0.002005, "1", "torque polynomial K_Q(J), J^3")
    C_n: float = _p(0.1, "1", "propeller heave-force coefficient")
    D_p: float = _p(0.4, "m", "propeller diameter")
    d_ap: float = _p(-1.75, "m", "propeller location along x from C (not used by Eq. 7)")
    # Readings of the printed equations (MODEL-NOTES); numeric so they map to FMI Reals.
    coriolis_sign: float = _p(1.0, "1", "+1: Appendix A Cr, m q (-w, u, 0); -1: Eq. (1) as printed")
    crossflow_abs: float = _p(1.0, "1", "1: 2.1|a|a (symmetric wing); 0: 2.1 a^2 as printed")
    wing_moment_printed: float = _p(0.0, "1", "1: keep the extra 0.5 rho S V^2 factor of Eq. (6) row 3")
    propeller_pitch_moment: float = _p(1.0, "1", "1: include -rho|nu|nu D^5 K_Q(J) in pitch (Eq. 7)")

    @property
    def S_w(self) -> float:
        """Wing surface S_w = b_w c_w (m^2)."""
        return self.b_w * self.c_w

    def validate(self) -> None:
        """Raise ``ValueError`` naming the first physically impossible value."""
        positive = ("m", "I_yy", "rho", "c_w", "b_w", "D_p", "beta_max", "volume")
        for name in positive:
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"vehicle parameter {name}={value!r} must be > 0")
        for f in fields(self):
            value = getattr(self, f.name)
            if not math.isfinite(value):
                raise ValueError(f"vehicle parameter {f.name}={value!r} must be finite")
        if self.coriolis_sign not in (1.0, -1.0):
            raise ValueError(f"vehicle parameter coriolis_sign={self.coriolis_sign!r} must be +1 or -1")
        if abs(np.linalg.det(inertia_matrix(self))) < 1e-12:
            raise ValueError("vehicle inertia matrix M_I is singular (check m, I_yy and added masses)")

    def with_scaled_hydrodynamics(self, scale: float) -> "VehicleParams":
        """Copy with the drag matrix D_h coefficients multiplied by ``scale``.

        Figures 32-33 halve the coefficients in the controller's model only.
        """
        return replace(self, **{n: getattr(self, n) * scale for n in _COEFFICIENT_NAMES})


def vehicle_param_fields():
    """The dataclass fields of :class:`VehicleParams` (name, default, unit, description)."""
    return [(f.name, f.default, f.metadata["unit"], f.metadata["description"]) for f in fields(VehicleParams)]


def inertia_matrix(p: VehicleParams) -> np.ndarray:
    """Inertia matrix M_I of Eq. (1) including added masses (Appendix A ``Mi``)."""
    m = p.m
    return np.array(
        [
            [m - p.X_udot, -p.X_wdot, m * p.z_g - p.X_qdot],
            [-p.X_wdot, m - p.Z_wdot, -m * p.x_g - p.Z_qdot],
            [m * p.z_g - p.X_qdot, -m * p.x_g - p.Z_qdot, p.I_yy - p.M_qdot],
        ]
    )


def wing_force(p: VehicleParams, u: float, w: float, beta: float) -> tuple[float, float, float]:
    """Wing force and moment U_cw of Eq. (6): (X_w [N], Z_w [N], M_w [N.m]).

    The incidence is epsilon = asin(w / V) (Eq. 4) with V^2 = u^2 + w^2 (Eq. 3).
    """
    v2 = u * u + w * w
    if v2 == 0.0:
        return 0.0, 0.0, 0.0
    eps = math.asin(w / math.sqrt(v2))
    alpha = eps + beta
    lift = p.C_zow * alpha
    cross = abs(alpha) * alpha if p.crossflow_abs else alpha * alpha
    c_zsw = -(lift + p.crossflow_coefficient * cross)
    c_xsw = -(p.C_xow + p.c_w * lift * lift / (2.0 * math.pi * p.b_w))
    dyn = 0.5 * p.rho * p.S_w * v2
    sb, cb = math.sin(beta), math.cos(beta)
    x_w = dyn * (c_zsw * sb + c_xsw * cb)
    z_w = dyn * (c_zsw * cb - c_xsw * sb)
    m_w = -z_w * (-0.2 * p.c_w * cb + p.d_aw) + x_w * (0.2 * p.c_w * sb)
    if p.wing_moment_printed:
        m_w *= dyn
    return x_w, z_w, m_w


def propeller_force(p: VehicleParams, u: float, w: float, nu: float) -> tuple[float, float, float]:
    """Propeller force and moment U_cp of Eq. (7): (X_p [N], Z_p [N], M_p [N.m]).

    J_p = u / |nu D_p| (Eq. 5); thrust rho |nu| nu D^4 K_T(J), heave force
    -rho |nu| D^3 w C_n and pitch moment -rho |nu| nu D^5 K_Q(J).
    """
    if nu == 0.0:
        return 0.0, 0.0, 0.0
    d = p.D_p
    j = u / abs(nu * d)
    rn = p.rho * abs(nu)
    k_t = p.C_t0 + j * (p.C_t1 + j * (p.C_t2 + j * p.C_t3))
    x_p = rn * nu * d**4 * k_t
    z_p = -rn * d**3 * w * p.C_n
    m_p = 0.0
    if p.propeller_pitch_moment:
        k_q = p.C_q0 + j * (p.C_q1 + j * (p.C_q2 + j * p.C_q3))
        m_p = -rn * nu * d**5 * k_q
    return x_p, z_p, m_p


def restoring_force(p: VehicleParams, theta_c: float) -> tuple[float, float, float]:
    """Gravity and buoyancy term Gamma_g of Eq. (1) (zero for the paper's neutral AUV).

    Body-frame components with z down and theta positive nose up:
    (-(W-B) sin(theta), (W-B) cos(theta), -(z_g W - z_b B) sin(theta) - (x_g W - x_b B) cos(theta)).
    """
    weight = p.m * p.g
    buoyancy = p.rho * p.g * p.volume
    s, c = math.sin(theta_c), math.cos(theta_c)
    net = weight - buoyancy
    return (
        -net * s,
        net * c,
        -(p.z_g * weight - p.z_b * buoyancy) * s - (p.x_g * weight - p.x_b * buoyancy) * c,
    )


class VehicleDynamics:
    """Right-hand side of Eqs. (1)-(2) with M_I^{-1} precomputed.

    Holds only derived constants of a :class:`VehicleParams`; no state.
    """

    __slots__ = ("params", "_minv")

    def __init__(self, params: VehicleParams):
        params.validate()
        self.params = params
        self._minv = tuple(float(v) for v in np.linalg.inv(inertia_matrix(params)).ravel())

    def derivatives(self, s: tuple, beta: float, nu: float) -> tuple:
        """Time derivative of the state ``s = (u, w, q, x_c, z_c, theta_c)``."""
        p = self.params
        u, w, q, _x, _z, th = s
        xw, zw, mw = wing_force(p, u, w, beta)
        xp, zp, mp = propeller_force(p, u, w, nu)
        mq = p.m * q * p.coriolis_sign
        fx = mq * (-w + p.x_g * q) + u * p.C_xu * u + xw + xp
        fz = mq * (u + p.z_g * q) + u * (p.C_zw * w + p.C_zq * q) + zw + zp
        fm = p.m * q * (-p.x_g * u - p.z_g * w) + u * (p.C_mw * w + p.C_mq * q) + mw + mp
        if p.m * p.g != p.rho * p.g * p.volume or p.x_g or p.z_g or p.x_b or p.z_b:
            gx, gz, gm = restoring_force(p, th)
            fx, fz, fm = fx + gx, fz + gz, fm + gm
        a = self._minv
        st, ct = math.sin(th), math.cos(th)
        return (
            a[0] * fx + a[1] * fz + a[2] * fm,
            a[3] * fx + a[4] * fz + a[5] * fm,
            a[6] * fx + a[7] * fz + a[8] * fm,
            u * ct + w * st,
            -u * st + w * ct,
            q,
        )

    def rk4_step(self, s: tuple, beta: float, nu: float, dt: float) -> tuple:
        """One classical Runge-Kutta step of length ``dt`` (s), inputs held."""
        f = self.derivatives
        k1 = f(s, beta, nu)
        h2 = 0.5 * dt
        k2 = f(tuple(a + h2 * b for a, b in zip(s, k1)), beta, nu)
        k3 = f(tuple(a + h2 * b for a, b in zip(s, k2)), beta, nu)
        k4 = f(tuple(a + dt * b for a, b in zip(s, k3)), beta, nu)
        h6 = dt / 6.0
        return tuple(a + h6 * (b1 + 2.0 * b2 + 2.0 * b3 + b4) for a, b1, b2, b3, b4 in zip(s, k1, k2, k3, k4))

    def integrate(self, s: tuple, beta: float, nu: float, h: float, dt: float) -> tuple:
        """Integrate over a communication step ``h`` with internal steps of ``dt``.

        The internal grid does not depend on ``h``: whole steps of ``dt`` and one
        shorter last step for the remainder, so that any (variable) ``h`` works.
        """
        n = int(h / dt + 1e-9)
        for _ in range(n):
            s = self.rk4_step(s, beta, nu, dt)
        rest = h - n * dt
        if rest > 1e-12 * max(h, 1.0):
            s = self.rk4_step(s, beta, nu, rest)
        return s

    def kinetic_energy(self, s: tuple) -> float:
        """Kinetic energy 0.5 v^T M_I v (J) of the body velocities v = (u, w, q)."""
        v = np.array(s[:3])
        return 0.5 * float(v @ inertia_matrix(self.params) @ v)


def surge_force_at_trim(p: VehicleParams, u0: float, nu: float) -> float:
    """Net surge force (N) at (u0, w=0, q=0, beta=0, theta=0) for propeller rate ``nu``."""
    xw, _, _ = wing_force(p, u0, 0.0, 0.0)
    xp, _, _ = propeller_force(p, u0, 0.0, nu)
    gx, _, _ = restoring_force(p, 0.0)
    return p.C_xu * u0 * u0 + xw + xp + gx


def trim_propeller_rate(p: VehicleParams, u0: float) -> float:
    """Propeller rate nu0 (rev/s) balancing surge at u0 (Eq. 1 first row, steady).

    Solves ``C_xu u0^2 + X_w(beta=0) + X_p(nu, u0) = 0`` for nu > 0 with Brent's
    method; u0 = 2 m/s gives nu0 = 5.45 rev/s with the Appendix A values.
    """
    from scipy.optimize import brentq

    if not (math.isfinite(u0) and u0 > 0.0):
        raise ValueError(f"u0={u0!r} must be > 0 m/s")
    # The K_T polynomial is a fit over J <= ~1.3; below that rate (J > 1.25)
    # its cubic term extrapolates to spurious thrust, so the search starts there.
    lo = u0 / (1.25 * p.D_p)
    if surge_force_at_trim(p, u0, lo) >= 0.0:
        raise ValueError(f"no propeller rate in the K_T fit range balances surge at u0={u0} m/s")
    hi = 2.0 * lo
    while surge_force_at_trim(p, u0, hi) < 0.0:
        hi *= 2.0
        if hi > 1e4:
            raise ValueError(f"no propeller rate balances surge drag at u0={u0} m/s")
    return float(brentq(lambda nu: surge_force_at_trim(p, u0, nu), lo, hi, xtol=1e-12))


def saturate(value: float, limit: float) -> float:
    """Clip ``value`` to ``[-limit, limit]``."""
    return max(-limit, min(limit, value))
