"""The nonlinear vehicle (Eqs. 1-7, Appendix A) against independent computations."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from auv_cosim.linear_model import wing_gains
from auv_cosim.vehicle import (
    VehicleDynamics,
    VehicleParams,
    inertia_matrix,
    propeller_force,
    restoring_force,
    trim_propeller_rate,
    wing_force,
)

PAPER = VehicleParams()
#: The paper's vehicle with the wings' force coefficients set to zero (D_h, Coriolis, propeller only).
NO_WINGS = VehicleParams(C_zow=0.0, C_xow=0.0, crossflow_coefficient=0.0)


def surge_balance_roots(p: VehicleParams, u0: float) -> np.ndarray:
    """Positive real nu solving rho nu^2 D^4 K_T(u0 / (nu D)) = -C_xu u0^2 + 0.5 rho S_w u0^2 C_xow.

    Multiplied by nu / (rho D^4) the balance is the cubic
    C_t0 nu^3 + C_t1 a nu^2 + (C_t2 a^2 - R / (rho D^4)) nu + C_t3 a^3 = 0, a = u0 / D.
    """
    a = u0 / p.D_p
    drag = -p.C_xu * u0**2 + 0.5 * p.rho * p.b_w * p.c_w * u0**2 * p.C_xow
    coeffs = [p.C_t0, p.C_t1 * a, p.C_t2 * a * a - drag / (p.rho * p.D_p**4), p.C_t3 * a**3]
    roots = np.roots(coeffs)
    return np.sort(roots[(abs(roots.imag) < 1e-9) & (roots.real > 0)].real)


@pytest.mark.parametrize("u0", [1.0, 2.0, 3.0])
def test_trim_propeller_rate_is_the_closed_form_surge_balance(u0):
    nu0 = trim_propeller_rate(PAPER, u0)
    roots = surge_balance_roots(PAPER, u0)
    # The K_T fit is used for J = u0 / (nu D) <= 1.25: exactly one root is in range.
    in_fit = roots[u0 / (roots * PAPER.D_p) <= 1.25]
    assert len(in_fit) == 1
    assert nu0 == pytest.approx(in_fit[0], rel=1e-10)
    # The whole right-hand side at the trim has no surge acceleration.
    du = VehicleDynamics(PAPER).derivatives((u0, 0.0, 0.0, 0.0, 0.0, 0.0), 0.0, nu0)[0]
    assert abs(du) < 1e-10


def test_trim_at_2_m_s_is_5_45_rev_s_with_a_17_65_N_m_pitch_bias():
    nu0 = trim_propeller_rate(PAPER, 2.0)
    assert nu0 == pytest.approx(5.45, abs=0.005)
    j = 2.0 / (nu0 * 0.4)
    k_q = 0.090271 - 0.013470 * j - 0.023529 * j**2 - 0.002005 * j**3
    expected = -1025.0 * nu0**2 * 0.4**5 * k_q
    assert propeller_force(PAPER, 2.0, 0.0, nu0)[2] == pytest.approx(expected, rel=1e-12)
    assert expected == pytest.approx(-17.65, abs=0.01)
    off = VehicleParams(propeller_pitch_moment=0.0)
    assert propeller_force(off, 2.0, 0.0, nu0)[2] == 0.0


def test_wing_force_of_eq6_term_by_term():
    p, u, w, beta = PAPER, 1.7, -0.3, 0.2
    v2 = u * u + w * w
    alpha = math.asin(w / math.sqrt(v2)) + beta
    c_zow = 1.25 / (15.0 * math.pi / 180.0)
    c_xsw = -(0.01 + 0.2 * (c_zow * alpha) ** 2 / (2.0 * math.pi * 1.0))
    dyn = 0.5 * 1025.0 * 0.2 * v2
    for cross_abs, cross in ((1.0, abs(alpha) * alpha), (0.0, alpha**2)):
        c_zsw = -(c_zow * alpha + 2.1 * cross)
        x_w = dyn * (c_zsw * math.sin(beta) + c_xsw * math.cos(beta))
        z_w = dyn * (c_zsw * math.cos(beta) - c_xsw * math.sin(beta))
        m_w = -z_w * (-0.2 * 0.2 * math.cos(beta) - 1.5) + x_w * (0.2 * 0.2 * math.sin(beta))
        got = wing_force(VehicleParams(crossflow_abs=cross_abs), u, w, beta)
        assert got == pytest.approx((x_w, z_w, m_w), rel=1e-13)
        printed = wing_force(VehicleParams(crossflow_abs=cross_abs, wing_moment_printed=1.0), u, w, beta)
        assert printed[2] == pytest.approx(m_w * dyn, rel=1e-13)


def test_symmetric_wing_reading_is_odd_and_the_printed_one_is_not():
    sym, printed = VehicleParams(), VehicleParams(crossflow_abs=0.0)
    for beta in (0.05, 0.3):
        z_plus, z_minus = wing_force(sym, 2.0, 0.0, beta)[1], wing_force(sym, 2.0, 0.0, -beta)[1]
        assert z_plus == pytest.approx(-z_minus, rel=1e-12)
        # printed 2.1 alpha^2: the cross-flow part has the same sign for +-beta,
        # an even lift of 2 * q_d * 2.1 beta^2 cos(beta) in total.
        zp, zm = wing_force(printed, 2.0, 0.0, beta)[1], wing_force(printed, 2.0, 0.0, -beta)[1]
        dyn = 0.5 * 1025.0 * 0.2 * 4.0
        assert zp + zm == pytest.approx(-2.0 * dyn * 2.1 * beta**2 * math.cos(beta), rel=1e-9)


@pytest.mark.parametrize("cross_abs", [1.0, 0.0])
@pytest.mark.parametrize("u0", [1.0, 2.0, 3.0])
def test_wing_force_linearises_to_gamma_of_eq10(u0, cross_abs):
    """d(Z_w, M_w)/d beta at w = beta = 0 is (gamma_1, gamma_2) exactly (the C_xow terms cancel).

    Central differences with Richardson extrapolation: 2.1 |a| a has a
    second-derivative jump at 0 that puts an O(h) error in a plain difference.
    """
    p = VehicleParams(crossflow_abs=cross_abs)

    def slope(h):
        zp, mp = wing_force(p, u0, 0.0, h)[1:]
        zm, mm = wing_force(p, u0, 0.0, -h)[1:]
        return np.array([zp - zm, mp - mm]) / (2 * h)

    derivative = 2.0 * slope(5e-6) - slope(1e-5)
    np.testing.assert_allclose(derivative, wing_gains(p, u0), rtol=1e-8)


def test_body_forces_match_the_appendix_a_matrices():
    """M_I v' = m q Cr v + u D_h v + Gamma_g with Appendix A's Mi and Cr (wings and propeller off)."""
    p = VehicleParams(C_zow=0.0, C_xow=0.0, crossflow_coefficient=0.0, x_g=0.12, z_g=0.05, x_b=0.02,
                      z_b=-0.03, volume=0.79, X_udot=-40.0, Z_wdot=-300.0, Z_qdot=-20.0, M_qdot=-150.0)
    u, w, q, th = 1.8, 0.2, -0.07, 0.3
    s = (u, w, q, 5.0, 7.0, th)
    vdot = np.array(VehicleDynamics(p).derivatives(s, 0.4, 0.0)[:3])
    v = np.array([u, w, q])
    xg, zg = p.x_g, p.z_g
    cr = np.array([[0.0, -1.0, xg], [1.0, 0.0, zg], [-xg, -zg, 0.0]])
    d_h = np.array([[p.C_xu, 0, 0], [0, p.C_zw, p.C_zq], [0, p.C_mw, p.C_mq]])
    mi = np.array([[p.m - p.X_udot, -p.X_wdot, p.m * zg - p.X_qdot],
                   [-p.X_wdot, p.m - p.Z_wdot, -p.m * xg - p.Z_qdot],
                   [p.m * zg - p.X_qdot, -p.m * xg - p.Z_qdot, p.I_yy - p.M_qdot]])
    W, B = p.m * p.g, p.rho * p.g * p.volume
    gamma = np.array([-(W - B) * math.sin(th), (W - B) * math.cos(th),
                      -(zg * W - p.z_b * B) * math.sin(th) - (xg * W - p.x_b * B) * math.cos(th)])
    np.testing.assert_allclose(mi @ vdot, p.m * q * cr @ v + u * d_h @ v + gamma, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(restoring_force(p, th), gamma, rtol=1e-12)
    np.testing.assert_allclose(inertia_matrix(p), mi)


def test_eq1_coriolis_reading_flips_the_u_w_block():
    s = (2.0, 0.3, 0.1, 0.0, 0.0, 0.0)
    plus = VehicleDynamics(NO_WINGS).derivatives(s, 0.0, 0.0)
    minus = VehicleDynamics(VehicleParams(C_zow=0.0, C_xow=0.0, crossflow_coefficient=0.0,
                                          coriolis_sign=-1.0)).derivatives(s, 0.0, 0.0)
    # m q (-w, u) against m q (w, -u), divided by m.
    assert plus[0] - minus[0] == pytest.approx(-2 * 0.1 * 0.3, rel=1e-12)
    assert plus[1] - minus[1] == pytest.approx(2 * 0.1 * 2.0, rel=1e-12)
    assert plus[2] == pytest.approx(minus[2], rel=1e-14)


def test_kinematics_of_eq2():
    s = (1.9, 0.2, 0.03, 0.0, 0.0, 0.4)
    d = VehicleDynamics(PAPER).derivatives(s, 0.1, 5.0)
    assert d[3] == pytest.approx(1.9 * math.cos(0.4) + 0.2 * math.sin(0.4), rel=1e-14)
    assert d[4] == pytest.approx(-1.9 * math.sin(0.4) + 0.2 * math.cos(0.4), rel=1e-14)
    assert d[5] == 0.03


def test_rk4_matches_an_adaptive_dop853_solution():
    dyn = VehicleDynamics(PAPER)
    nu0 = trim_propeller_rate(PAPER, 2.0)
    s0 = (2.0, 0.1, -0.02, 0.0, 5.0, 0.1)
    s = s0
    for _ in range(100):  # 5 s in communication steps of 0.05 s, internal 0.01 s
        s = dyn.integrate(s, 0.08, nu0, 0.05, 0.01)
    ref = solve_ivp(lambda t, y: dyn.derivatives(tuple(y), 0.08, nu0), (0.0, 5.0), s0, method="DOP853",
                    rtol=1e-12, atol=1e-12).y[:, -1]
    np.testing.assert_allclose(s, ref, rtol=0, atol=1e-8)
    # A communication step that is not a multiple of the internal one ends with one shorter step.
    a = dyn.integrate(s0, 0.08, nu0, 0.035, 0.01)
    b = s0
    for dt in (0.01, 0.01, 0.01, 0.005):
        b = dyn.rk4_step(b, 0.08, nu0, dt)
    assert a == pytest.approx(b, rel=1e-13, abs=1e-15)


def test_kinetic_energy_is_half_v_m_v():
    p = VehicleParams(X_udot=-40.0, Z_wdot=-300.0, M_qdot=-150.0, z_g=0.05)
    v = np.array([1.5, -0.2, 0.3])
    e = VehicleDynamics(p).kinetic_energy(tuple(v) + (0.0, 0.0, 0.0))
    assert e == pytest.approx(0.5 * v @ inertia_matrix(p) @ v, rel=1e-14)


@pytest.mark.parametrize("name,value", [("coriolis_sign", 0.5), ("crossflow_abs", 2.0),
                                        ("wing_moment_printed", -1.0), ("propeller_pitch_moment", 0.3),
                                        ("m", 0.0), ("D_p", float("nan"))])
def test_bad_vehicle_parameters_are_refused_by_name(name, value):
    with pytest.raises(ValueError, match=name):
        VehicleDynamics(VehicleParams(**{name: value}))


def test_reading_switches_are_floats_for_fmi():
    for name in ("coriolis_sign", "crossflow_abs", "wing_moment_printed", "propeller_pitch_moment"):
        assert isinstance(getattr(PAPER, name), float)


# --- Energy: the unforced vehicle (nu = 0, beta = 0, neutral buoyancy) -------------------------


def power(p: VehicleParams, u: float, w: float, q: float) -> float:
    """dE/dt = v . M_I v' (W) of the unforced vehicle, from the right-hand side."""
    vdot = VehicleDynamics(p).derivatives((u, w, q, 0.0, 0.0, 0.0), 0.0, 0.0)[:3]
    return float(np.array([u, w, q]) @ inertia_matrix(p) @ np.array(vdot))


def test_drag_matrix_is_not_symmetric_but_its_symmetric_part_is_negative_definite():
    """C_mw = +303 against C_zq = -300: D_h is not symmetric, but only (D_h + D_h^T)/2 does work.

    Its eigenvalues are about (-51, -360.1, -302.9): u D_h dissipates for any u > 0.
    """
    d_h = np.array([[PAPER.C_xu, 0, 0], [0, PAPER.C_zw, PAPER.C_zq], [0, PAPER.C_mw, PAPER.C_mq]])
    assert not np.allclose(d_h, d_h.T)
    eig = np.linalg.eigvalsh(0.5 * (d_h + d_h.T))
    assert eig.max() < -50.0


def test_coriolis_does_no_work():
    for sign in (1.0, -1.0):
        p = VehicleParams(C_zow=0.0, C_xow=0.0, crossflow_coefficient=0.0, C_xu=0.0, C_zw=0.0, C_zq=0.0,
                          C_mw=0.0, C_mq=0.0, x_g=0.1, x_b=0.1, z_g=0.05, z_b=0.05, coriolis_sign=sign)
        assert abs(power(p, 1.3, -0.4, 0.25)) < 1e-10


def test_paper_wing_can_feed_energy_in_at_large_incidence():
    """With the paper's coefficients the unforced vehicle is NOT dissipative everywhere.

    The wing lift depends on the incidence from w alone (Eq. 4), not on the
    local flow w - d_aw q at the wing, while its moment arm makes it work
    against q: at u = 1 m/s, w = 1 m/s (incidence 45 deg) and q = -2.21
    rad/s, dE/dt = +273 W.  The power is homogeneous of degree 3 in
    (u, w, q), and a scan at u = 1 over |q| <= 20 rad/s finds the first
    positive power at 40.5 deg of incidence.
    """
    assert power(PAPER, 1.0, 1.0, -2.21) == pytest.approx(273.1, abs=0.1)
    assert power(PAPER, 2.0, 2.0, 2 * -2.21) == pytest.approx(8 * power(PAPER, 1.0, 1.0, -2.21), rel=1e-9)
    for eps in np.radians([5.0, 20.0, 35.0]):
        for q in np.linspace(-20.0, 20.0, 81):
            assert power(PAPER, 1.0, math.tan(eps), q) <= 0.0
            assert power(PAPER, 1.0, -math.tan(eps), q) <= 0.0
    # Without the wings only u (D_h + D_h^T)/2 works: dissipative for u > 0.
    assert power(NO_WINGS, 1.0, 1.0, -2.21) < 0.0


def _energy_never_increases(p, u, w_ratio, q_ratio, max_incidence=None):
    """RK4 at 0.01 s over 20 s; stops (without failing) only if u reverses and no max_incidence is set."""
    dyn = VehicleDynamics(p)
    s = (u, w_ratio * u, q_ratio * u, 0.0, 0.0, 0.0)
    e = dyn.kinetic_energy(s)
    for _ in range(2000):
        s = dyn.rk4_step(s, 0.0, 0.0, 0.01)
        if max_incidence is None and s[0] <= 0.0:
            return
        assert s[0] > 0.0
        if max_incidence is not None:
            assert abs(math.atan2(s[1], s[0])) < max_incidence
        e_new = dyn.kinetic_energy(s)
        assert e_new <= e * (1.0 + 1e-12)
        e = e_new


@settings(max_examples=25, deadline=None)
@given(u=st.floats(0.5, 3.0), w_ratio=st.floats(-0.5, 0.5), q_ratio=st.floats(-0.5, 0.5))
def test_unforced_energy_never_increases_below_40_degrees_of_incidence(u, w_ratio, q_ratio):
    """Paper's coefficients, Appendix A Coriolis: from |w| <= u/2 and |q| <= u/2 (1/m) the
    trajectory stays below 40 deg of incidence, where the power is <= 0, and the
    RK4 energy decreases at every step."""
    _energy_never_increases(PAPER, u, w_ratio, q_ratio, max_incidence=math.radians(40.0))


@settings(max_examples=25, deadline=None)
@given(u=st.floats(0.5, 3.0), w_ratio=st.floats(-1.0, 1.0), q_ratio=st.floats(-0.5, 0.5),
       sign=st.sampled_from([1.0, -1.0]))
def test_unforced_energy_never_increases_without_wings(u, w_ratio, q_ratio, sign):
    """D_h + Coriolis (either reading) + propeller at rest: dE/dt = u v.D_h v <= 0 while u > 0.

    Without the wings' weathervane effect the Coriolis term can turn the
    velocity round (e.g. u = 1, w = 1 m/s: u < 0 after a few seconds), and
    with u < 0 the drag u D_h v of Eq. (1) feeds energy in: the property is
    checked up to the first reversal.
    """
    p = VehicleParams(C_zow=0.0, C_xow=0.0, crossflow_coefficient=0.0, coriolis_sign=sign)
    _energy_never_increases(p, u, w_ratio, q_ratio)
