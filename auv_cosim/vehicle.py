"""Nonlinear vertical-plane AUV model (paper Section 2, Eqs. 1-7, Appendix A).

State ``(u, w, q, x_c, z_c, theta_c)``: surge and heave speed (m/s), pitch rate
(rad/s), position of the reference point C in the earth frame (m, z positive
down) and pitch angle (rad, positive nose up).  Inputs: wing angle ``beta``
(rad) and propeller rotation rate ``nu`` (rev/s).

The hot path (:func:`body_rates` and the RK4 of :meth:`VehicleDynamics.integrate`) is plain scalar
``math`` on floats and tuples of floats, compiled with numba when it is
installed (:mod:`auv_cosim._jit`): it is called four times per internal
integration step and a numpy call costs more than the whole right-hand side.

Readings of the printed equations, numeric switches of :class:`VehicleParams`
so that they map to FMI Reals (see ``docs/modelling.md``):

* ``coriolis_sign`` (Eq. 1): +1, the Appendix A matrix ``Cr``, rigid-body term
  ``m q (-w + x_g q, u + z_g q, -x_g u - z_g w)``, which is what the linear
  model Eq. (10) is built on; -1 flips the (u, w) block to the matrix printed
  in Eq. (1).  Either way the term does no work.  Added-mass Coriolis and
  Munk terms beyond D_h are not modelled (the added masses are zero).
* ``wing_moment_printed`` (Eq. 6, third row): 0, force times lever arm
  ``M_w = -Z_w (-0.2 c_w cos(beta) + d_aw) + X_w (0.2 c_w sin(beta))``;
  1 keeps the extra ``0.5 rho S_w V^2`` factor as printed.
* ``crossflow_abs`` (Eq. 6, C_zsw): 1, ``2.1 |alpha| alpha`` (a symmetric
  wing); 0, the printed ``2.1 alpha^2``.
* ``propeller_pitch_moment`` (Eq. 7, third row): 1 adds
  ``-rho |nu| nu D_p^5 K_Q(J)`` to the pitch row as the paper does; 0 drops it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from functools import cached_property

import numpy as np

from ._jit import jit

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

    # Per-parameter-set constants of the hot path, computed on first use.  A
    # cached_property writes the instance __dict__ directly, so it works on a
    # frozen dataclass; it is not a field (eq, hash, replace and the FMU
    # schemas ignore it) and ``replace`` gives a fresh cache.
    # All entries are floats, so that the compiled kernels see one type (tuples of float64).
    @cached_property
    def _wing_constants(self) -> tuple:
        return tuple(float(v) for v in (
            self.C_zow,
            self.C_xow,
            self.crossflow_coefficient,
            bool(self.crossflow_abs),
            self.c_w / (2.0 * math.pi * self.b_w),
            0.5 * self.rho * self.S_w,
            0.2 * self.c_w,
            self.d_aw,
            bool(self.wing_moment_printed),
        ))

    @cached_property
    def _propeller_constants(self) -> tuple:
        d, rho = self.D_p, self.rho
        return tuple(float(v) for v in (
            d,
            rho * d**4,
            rho * d**3 * self.C_n,
            rho * d**5 if self.propeller_pitch_moment else 0.0,
            self.C_t0, self.C_t1, self.C_t2, self.C_t3,
            self.C_q0, self.C_q1, self.C_q2, self.C_q3,
        ))

    @cached_property
    def _restoring_constants(self) -> tuple:
        """(W - B, z_g W - z_b B, x_g W - x_b B) of Gamma_g (N, N.m, N.m)."""
        weight = self.m * self.g
        buoyancy = self.rho * self.g * self.volume
        return (float(weight - buoyancy), float(self.z_g * weight - self.z_b * buoyancy),
                float(self.x_g * weight - self.x_b * buoyancy))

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
        for name in ("crossflow_abs", "wing_moment_printed", "propeller_pitch_moment"):
            if getattr(self, name) not in (0.0, 1.0):
                raise ValueError(f"vehicle parameter {name}={getattr(self, name)!r} must be 0 or 1")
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


@jit
def _wing_input_terms(wing_constants: tuple, beta: float) -> tuple:
    """Everything of Eq. (6) that depends on the parameters and beta only (held over an RK4 step).

    ``wing_constants``: ``VehicleParams._wing_constants``.
    """
    c_zow, c_xow, c_cross, cross_abs, induced, half_rho_s, arm_chord, d_aw, printed = wing_constants
    sb, cb = math.sin(beta), math.cos(beta)
    return (beta, sb, cb, c_zow, c_xow, c_cross, cross_abs, induced, half_rho_s, d_aw - arm_chord * cb,
            arm_chord * sb, printed)


@jit
def _wing_kernel(terms: tuple, u: float, w: float) -> tuple[float, float, float]:
    """Eq. (6) for the input terms of :func:`_wing_input_terms`; see :func:`wing_force`."""
    v2 = u * u + w * w
    if v2 == 0.0:
        return 0.0, 0.0, 0.0
    beta, sb, cb, c_zow, c_xow, c_cross, cross_abs, induced, half_rho_s, lever_z, lever_x, printed = terms
    alpha = math.asin(w / math.sqrt(v2)) + beta
    lift = c_zow * alpha
    c_zsw = -(lift + c_cross * (abs(alpha) * alpha if cross_abs != 0.0 else alpha * alpha))
    c_xsw = -(c_xow + induced * lift * lift)
    dyn = half_rho_s * v2
    x_w = dyn * (c_zsw * sb + c_xsw * cb)
    z_w = dyn * (c_zsw * cb - c_xsw * sb)
    m_w = -z_w * lever_z + x_w * lever_x
    if printed != 0.0:
        m_w *= dyn
    return x_w, z_w, m_w


@jit
def _wing_kernel_dw(terms: tuple, u: float, w: float) -> tuple[float, float]:
    """d/dw of (Z_w, M_w) of :func:`_wing_kernel` at (u, w), analytically (N/(m/s), N.m/(m/s)).

    d alpha / dw = |u| / V^2 (Eq. 4), then the chain rule through the lift, the
    cross-flow and induced-drag terms and q_d = 0.5 rho S_w V^2 (d q_d / dw =
    rho S_w w).  Zero where V = 0 (the kernel is zero there).  The EKF's
    Jacobian uses it: a central difference would turn the last bit of w into
    1e-10 relative of the derivative.
    """
    v2 = u * u + w * w
    if v2 == 0.0:
        return 0.0, 0.0
    beta, sb, cb, c_zow, c_xow, c_cross, cross_abs, induced, half_rho_s, lever_z, lever_x, printed = terms
    alpha = math.asin(w / math.sqrt(v2)) + beta
    d_alpha = abs(u) / v2
    lift = c_zow * alpha
    d_lift = c_zow * d_alpha
    if cross_abs != 0.0:
        cross, d_cross = abs(alpha) * alpha, 2.0 * abs(alpha) * d_alpha
    else:
        cross, d_cross = alpha * alpha, 2.0 * alpha * d_alpha
    c_zsw = -(lift + c_cross * cross)
    d_c_zsw = -(d_lift + c_cross * d_cross)
    c_xsw = -(c_xow + induced * lift * lift)
    d_c_xsw = -(2.0 * induced * lift * d_lift)
    dyn = half_rho_s * v2
    d_dyn = 2.0 * half_rho_s * w
    x_w = dyn * (c_zsw * sb + c_xsw * cb)
    z_w = dyn * (c_zsw * cb - c_xsw * sb)
    d_x_w = d_dyn * (c_zsw * sb + c_xsw * cb) + dyn * (d_c_zsw * sb + d_c_xsw * cb)
    d_z_w = d_dyn * (c_zsw * cb - c_xsw * sb) + dyn * (d_c_zsw * cb - d_c_xsw * sb)
    d_m_w = -d_z_w * lever_z + d_x_w * lever_x
    if printed != 0.0:
        m_w = -z_w * lever_z + x_w * lever_x
        d_m_w = d_m_w * dyn + m_w * d_dyn
    return d_z_w, d_m_w


def wing_force(p: VehicleParams, u: float, w: float, beta: float) -> tuple[float, float, float]:
    """Wing force and moment U_cw of Eq. (6): (X_w [N], Z_w [N], M_w [N.m]).

    The incidence is epsilon = asin(w / V) (Eq. 4) with V^2 = u^2 + w^2 (Eq. 3);
    alpha = epsilon + beta is the angle of the flow on the wing and

    * C_xsw = -(C_xow + c_w (C_zow alpha)^2 / (2 pi b_w)),
    * C_zsw = -(C_zow alpha + 2.1 |alpha| alpha)  (``crossflow_abs=0``: 2.1 alpha^2),
    * X_w = q_d (C_zsw sin(beta) + C_xsw cos(beta)), Z_w = q_d (C_zsw cos(beta) - C_xsw sin(beta)),
      q_d = 0.5 rho S_w V^2,
    * M_w = -Z_w (-0.2 c_w cos(beta) + d_aw) + X_w (0.2 c_w sin(beta))  (force times lever arm;
      ``wing_moment_printed=1`` multiplies it by the printed extra q_d).
    """
    return _wing_kernel(_wing_input_terms(p._wing_constants, beta), u, w)


@jit
def _propeller_input_terms(propeller_constants: tuple, nu: float) -> tuple:
    """Everything of Eq. (7) that depends on the parameters and nu only (held over an RK4 step).

    ``propeller_constants``: ``VehicleParams._propeller_constants``.  For nu = 0
    the propeller at rest gives no force (J_p is undefined there): the thrust,
    heave and torque factors are then zero.
    """
    d, rho_d4, rho_d3_cn, rho_d5, t0, t1, t2, t3, q0, q1, q2, q3 = propeller_constants
    if nu == 0.0:
        return (0.0, 0.0, 0.0, 0.0, t0, t1, t2, t3, q0, q1, q2, q3)
    abs_nu = abs(nu)
    return (1.0 / (abs_nu * d), rho_d4 * abs_nu * nu, rho_d3_cn * abs_nu, rho_d5 * abs_nu * nu,
            t0, t1, t2, t3, q0, q1, q2, q3)


@jit
def _propeller_kernel(terms: tuple, u: float, w: float) -> tuple[float, float, float]:
    """Eq. (7) for the input terms of :func:`_propeller_input_terms`; see :func:`propeller_force`."""
    inv_nu_d, thrust, heave, torque, t0, t1, t2, t3, q0, q1, q2, q3 = terms
    if thrust == 0.0 and heave == 0.0:  # nu = 0
        return 0.0, 0.0, 0.0
    j = u * inv_nu_d
    x_p = thrust * (t0 + j * (t1 + j * (t2 + j * t3)))
    m_p = -torque * (q0 + j * (q1 + j * (q2 + j * q3))) if torque != 0.0 else 0.0
    return x_p, -heave * w, m_p


def propeller_force(p: VehicleParams, u: float, w: float, nu: float) -> tuple[float, float, float]:
    """Propeller force and moment U_cp of Eq. (7): (X_p [N], Z_p [N], M_p [N.m]).

    J_p = u / |nu D_p| (Eq. 5); thrust rho |nu| nu D^4 K_T(J), heave force
    -rho |nu| D^3 w C_n and pitch moment -rho |nu| nu D^5 K_Q(J) (zero when
    ``propeller_pitch_moment=0``), K_T, K_Q the cubic polynomials of Eq. (7).
    """
    return _propeller_kernel(_propeller_input_terms(p._propeller_constants, nu), u, w)


def restoring_force(p: VehicleParams, theta_c: float) -> tuple[float, float, float]:
    """Gravity and buoyancy term Gamma_g of Eq. (1) (zero for the paper's neutral AUV).

    Body-frame components with z down and theta positive nose up:
    (-(W-B) sin(theta), (W-B) cos(theta), -(z_g W - z_b B) sin(theta) - (x_g W - x_b B) cos(theta)).
    """
    net, moment_z, moment_x = p._restoring_constants
    s, c = math.sin(theta_c), math.cos(theta_c)
    return -net * s, net * c, -moment_z * s - moment_x * c


def _float_state(s) -> tuple:
    """The state as a tuple of six Python floats (one compiled signature whatever the caller passes)."""
    u, w, q, x, z, th = s
    return (float(u), float(w), float(q), float(x), float(z), float(th))


@jit
def body_rates(k: tuple, u: float, w: float, q: float, th: float, wing: tuple, prop: tuple) -> tuple:
    """Eqs. (1)-(2) on scalars: d/dt of (u, w, q, x_c, z_c, theta_c); x_c and z_c do not enter.

    ``k``: :attr:`VehicleDynamics.constants`; ``wing``, ``prop``: the held input
    terms of :func:`_wing_input_terms` and :func:`_propeller_input_terms`.
    Forces on the body (N, N.m), with s = ``coriolis_sign``: Coriolis
    ``m q (-s w + x_g q, s u + z_g q, -x_g u - z_g w)``, drag ``u D_h (u, w, q)``,
    wings, propeller, and gravity and buoyancy (:func:`restoring_force`,
    inlined because it reuses sin/cos of theta_c from the kinematics).
    """
    xw, zw, mw = _wing_kernel(wing, u, w)
    xp, zp, mp = _propeller_kernel(prop, u, w)
    (c_xu, c_zw, c_zq, c_mw, c_mq, m, x_g, z_g, sm, net, moment_z, moment_x,
     a0, a1, a2, a3, a4, a5, a6, a7, a8) = k
    st, ct = math.sin(th), math.cos(th)
    mq = m * q
    fx = -sm * q * w + mq * x_g * q + u * c_xu * u + xw + xp - net * st
    fz = sm * q * u + mq * z_g * q + u * (c_zw * w + c_zq * q) + zw + zp + net * ct
    fm = -mq * (x_g * u + z_g * w) + u * (c_mw * w + c_mq * q) + mw + mp - moment_z * st - moment_x * ct
    return (
        a0 * fx + a1 * fz + a2 * fm,
        a3 * fx + a4 * fz + a5 * fm,
        a6 * fx + a7 * fz + a8 * fm,
        u * ct + w * st,
        -u * st + w * ct,
        q,
    )


@jit
def _rk4(k: tuple, s: tuple, wing: tuple, prop: tuple, dt: float) -> tuple:
    """One classical Runge-Kutta step of :func:`body_rates` of length ``dt`` (s), inputs held."""
    u, w, q, x, z, th = s
    h2 = 0.5 * dt
    u1, w1, q1, x1, z1, t1 = body_rates(k, u, w, q, th, wing, prop)
    u2, w2, q2, x2, z2, t2 = body_rates(k, u + h2 * u1, w + h2 * w1, q + h2 * q1, th + h2 * t1, wing, prop)
    u3, w3, q3, x3, z3, t3 = body_rates(k, u + h2 * u2, w + h2 * w2, q + h2 * q2, th + h2 * t2, wing, prop)
    u4, w4, q4, x4, z4, t4 = body_rates(k, u + dt * u3, w + dt * w3, q + dt * q3, th + dt * t3, wing, prop)
    h6 = dt / 6.0
    return (
        u + h6 * (u1 + 2.0 * (u2 + u3) + u4),
        w + h6 * (w1 + 2.0 * (w2 + w3) + w4),
        q + h6 * (q1 + 2.0 * (q2 + q3) + q4),
        x + h6 * (x1 + 2.0 * (x2 + x3) + x4),
        z + h6 * (z1 + 2.0 * (z2 + z3) + z4),
        th + h6 * (t1 + 2.0 * (t2 + t3) + t4),
    )


@jit
def _integrate(k: tuple, wing_constants: tuple, propeller_constants: tuple, s: tuple, beta: float, nu: float,
               h: float, dt: float) -> tuple:
    """RK4 over ``h`` in whole steps of ``dt`` and one shorter last step for the remainder, beta and nu held.

    One compiled call per communication step: the input terms are formed here.
    """
    wing = _wing_input_terms(wing_constants, beta)
    prop = _propeller_input_terms(propeller_constants, nu)
    n = int(h / dt + 1e-9)
    for _ in range(n):
        s = _rk4(k, s, wing, prop, dt)
    rest = h - n * dt
    if rest > 1e-12 * max(h, 1.0):
        s = _rk4(k, s, wing, prop, rest)
    return s


@jit
def _integrate_packed(c: np.ndarray, u: float, w: float, q: float, x: float, z: float, th: float, beta: float,
                      nu: float, h: float, dt: float) -> tuple:
    """:func:`_integrate` with its three tuples of constants packed in one float64 array ``c``.

    ``c`` = :attr:`VehicleDynamics.constants` (21 values), then
    ``VehicleParams._wing_constants`` (9) and ``VehicleParams._propeller_constants``
    (12).  One array and scalars cost numba's dispatcher about 0.9 us, the
    three tuples and the state tuple about 2 us: this is the plant's one
    compiled call per communication step.
    """
    k = (c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7], c[8], c[9], c[10], c[11], c[12], c[13], c[14], c[15],
         c[16], c[17], c[18], c[19], c[20])
    wing_constants = (c[21], c[22], c[23], c[24], c[25], c[26], c[27], c[28], c[29])
    propeller_constants = (c[30], c[31], c[32], c[33], c[34], c[35], c[36], c[37], c[38], c[39], c[40], c[41])
    return _integrate(k, wing_constants, propeller_constants, (u, w, q, x, z, th), beta, nu, h, dt)


class VehicleDynamics:
    """Right-hand side of Eqs. (1)-(2) (:func:`body_rates`) with M_I^{-1} and the per-parameter constants
    precomputed.

    Holds only derived constants of a :class:`VehicleParams`; no state.
    """

    __slots__ = ("params", "constants", "_inertia", "_wing", "_propeller", "_packed")

    def __init__(self, params: VehicleParams):
        params.validate()
        self.params = params
        inertia = inertia_matrix(params)
        self._inertia = tuple(float(v) for v in inertia.ravel())
        minv = tuple(float(v) for v in np.linalg.inv(inertia).ravel())
        #: the constants ``k`` of :func:`body_rates`: D_h entries, (m, x_g, z_g), coriolis_sign * m,
        #: the restoring constants and M_I^{-1} by rows, all floats
        self.constants = tuple(float(v) for v in (
            params.C_xu, params.C_zw, params.C_zq, params.C_mw, params.C_mq, params.m, params.x_g, params.z_g,
            params.coriolis_sign * params.m, *params._restoring_constants, *minv))
        self._wing = params._wing_constants
        self._propeller = params._propeller_constants
        self._packed = np.array(self.constants + self._wing + self._propeller)  # see _integrate_packed

    def derivatives(self, s: tuple, beta: float, nu: float) -> tuple:
        """Time derivative of the state ``s = (u, w, q, x_c, z_c, theta_c)``."""
        return body_rates(self.constants, float(s[0]), float(s[1]), float(s[2]), float(s[5]),
                          _wing_input_terms(self._wing, float(beta)),
                          _propeller_input_terms(self._propeller, float(nu)))

    def rk4_step(self, s: tuple, beta: float, nu: float, dt: float) -> tuple:
        """One classical Runge-Kutta step of length ``dt`` (s), inputs held."""
        return _rk4(self.constants, _float_state(s), _wing_input_terms(self._wing, float(beta)),
                    _propeller_input_terms(self._propeller, float(nu)), float(dt))

    def integrate(self, s: tuple, beta: float, nu: float, h: float, dt: float) -> tuple:
        """Integrate over a communication step ``h`` with internal steps of ``dt``.

        The internal grid does not depend on ``h``: whole steps of ``dt`` and one
        shorter last step for the remainder, so that any (variable) ``h`` works.
        """
        u, w, q, x, z, th = s
        return _integrate_packed(self._packed, float(u), float(w), float(q), float(x), float(z), float(th),
                                 float(beta), float(nu), float(h), float(dt))

    def kinetic_energy(self, s: tuple) -> float:
        """Kinetic energy 0.5 v^T M_I v (J) of the body velocities v = (u, w, q)."""
        u, w, q = s[0], s[1], s[2]
        m = self._inertia
        return 0.5 * (
            u * (m[0] * u + m[1] * w + m[2] * q)
            + w * (m[3] * u + m[4] * w + m[5] * q)
            + q * (m[6] * u + m[7] * w + m[8] * q)
        )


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
    from .roots import brentq  # scipy's brentq, iterate for iterate, without importing scipy.optimize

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
    # xtol 1e-14 rev/s: the root to a few ulps, which is where the native controller's Brent search stops too
    return float(brentq(lambda nu: surge_force_at_trim(p, u0, nu), lo, hi, xtol=1e-14))


def saturate(value: float, limit: float) -> float:
    """Clip ``value`` to ``[-limit, limit]``."""
    return max(-limit, min(limit, value))
