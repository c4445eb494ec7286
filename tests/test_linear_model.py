"""Eq. (10) against a numerical Jacobian of the nonlinear vehicle (Eqs. 1-7)."""

import math

import numpy as np
import pytest

from auv_cosim.lqg import DesignParams, controller_model
from auv_cosim.linear_model import heave_pitch_inertia, linear_model, wing_gains
from auv_cosim.parameters import make_controller, make_plant
from auv_cosim.vehicle import VehicleDynamics, VehicleParams, trim_propeller_rate

PAPER = VehicleParams()


def heave_pitch_jacobian(p: VehicleParams, u0: float, nu: float) -> np.ndarray:
    """d(w', q')/d(w, q, beta) of VehicleDynamics.derivatives at (u0, 0, 0, 0, 0, 0), beta = 0.

    Central differences (h = 1e-6) with one Richardson step: the cross-flow
    term 2.1 |a| a is not twice differentiable at 0.
    """
    dyn = VehicleDynamics(p)

    def rhs(w, q, beta):
        d = dyn.derivatives((u0, w, q, 0.0, 0.0, 0.0), beta, nu)
        return np.array(d[1:3])

    def column(i, h):
        e = np.zeros(3)
        e[i] = h
        return (rhs(*e) - rhs(*-e)) / (2 * h)

    return np.column_stack([2 * column(i, 5e-7) - column(i, 1e-6) for i in range(3)])


def omitted_terms(p: VehicleParams, u0: float, nu: float) -> np.ndarray:
    """What Eq. (10) leaves out, as d(w', q')/dw (the q and beta columns have none).

    * wing incidence lift: epsilon = asin(w / V) gives dZ_w/dw = -0.5 rho S_w u0 C_zow
      and dM_w/dw = -dZ_w/dw (d_aw - 0.2 c_w) at beta = 0;
    * propeller heave damping -rho |nu| D_p^3 C_n w of Eq. (7).
    """
    dz_incidence = -0.5 * p.rho * p.b_w * p.c_w * u0 * p.C_zow
    dm_incidence = -dz_incidence * (p.d_aw - 0.2 * p.c_w)
    dz_propeller = -p.rho * abs(nu) * p.D_p**3 * p.C_n
    forces = np.array([dz_incidence + dz_propeller, dm_incidence])
    return np.linalg.solve(heave_pitch_inertia(p), forces)


@pytest.mark.parametrize("with_propeller", [False, True])
@pytest.mark.parametrize("u0", [1.0, 2.0, 3.0])
def test_eq10_is_the_jacobian_of_the_vehicle_minus_incidence_and_propeller_damping(u0, with_propeller):
    nu = trim_propeller_rate(PAPER, u0) if with_propeller else 0.0
    model = linear_model(PAPER, u0)
    jac = heave_pitch_jacobian(PAPER, u0, nu)
    a, gamma = model.A[:2, :2], model.B[:2, 0]
    # q column and beta column: exactly Eq. (10) (Coriolis +m u0, drag u0 D_h, gamma).
    np.testing.assert_allclose(jac[:, 1], a[:, 1], rtol=1e-7)
    np.testing.assert_allclose(jac[:, 2], gamma, rtol=1e-7)
    # w column: Eq. (10) plus the terms it omits.
    np.testing.assert_allclose(jac[:, 0], a[:, 0] + omitted_terms(PAPER, u0, nu), rtol=1e-7)


def test_eq10_numbers_at_2_m_s():
    """a_ij = u0 (M_I^p)^-1 [[C_zw, C_zq + m], [C_mw, C_mq]], gamma from the printed formulas."""
    model = linear_model(PAPER, 2.0)
    np.testing.assert_allclose(model.A[:2, :2], [[2 * -303 / 800, 2 * 500 / 800], [2 * 303 / 660, 2 * -360 / 660]],
                               rtol=1e-14)
    dyn = 0.5 * 1025 * 0.2 * 4.0
    c_zow = 1.25 / (15 * math.pi / 180)
    g1 = -dyn * (c_zow - 0.01)
    g2 = dyn * (-1.5 * (c_zow - 0.01) - 0.2 * 0.2 * c_zow)
    np.testing.assert_allclose(wing_gains(PAPER, 2.0), (g1, g2), rtol=1e-14)
    np.testing.assert_allclose(model.B[:2, 0], (g1 / 800, g2 / 660), rtol=1e-14)
    # The omitted incidence term is larger than the drag C_zw itself:
    # -0.5 rho S_w u0 C_zow = -979 N s/m against u0 C_zw = -606 N s/m.
    assert omitted_terms(PAPER, 2.0, 0.0)[0] * 800 == pytest.approx(-978.8, abs=0.1)


def test_x_g_term_and_eq1_coriolis_reading():
    """With x_g != 0 (x_b = x_g, no restoring moment) the pitch row carries -m x_g u0;
    coriolis_sign = -1 flips only the +m of the heave row."""
    for sign in (1.0, -1.0):
        p = VehicleParams(x_g=0.15, x_b=0.15, coriolis_sign=sign)
        model = linear_model(p, 2.0)
        mp = heave_pitch_inertia(p)
        expected = np.linalg.solve(mp, 2.0 * np.array([[p.C_zw, p.C_zq + sign * p.m], [p.C_mw, p.C_mq - p.m * 0.15]]))
        np.testing.assert_allclose(model.A[:2, :2], expected, rtol=1e-13)
        jac = heave_pitch_jacobian(p, 2.0, 0.0)
        np.testing.assert_allclose(jac[:, 1], model.A[:2, 1], rtol=1e-7)
        np.testing.assert_allclose(jac[:, 0], model.A[:2, 0] + omitted_terms(p, 2.0, 0.0), rtol=1e-7)


def test_eq10_is_open_loop_unstable_at_2_m_s_but_the_vehicle_is_not():
    """Footnote 1: the linear model at u0 = 2 m/s is unstable.

    det(a) = (0.7575)(1.0909) - (1.25)(0.9182) = -0.321 < 0: one real pole at
    +0.160 1/s.  The destabilising terms are the Munk moment C_mw > 0 and the
    Coriolis +m u0 in heave, which with u held at u0 moves energy from surge
    into (w, q) (the footnote's "suppression of the Coriolis term from w to
    u").  The nonlinear vehicle's own linearisation at the trim adds the wing
    incidence lift and propeller heave damping (omitted_terms) and is stable:
    poles -1.56 +- 1.22j 1/s (-1.54 +- 1.23j with the propeller at rest).
    """
    a = linear_model(PAPER, 2.0).A[:2, :2]
    poles = np.linalg.eigvals(a)
    assert np.linalg.det(a) == pytest.approx(-0.3213, abs=1e-4)
    assert max(poles.real) == pytest.approx(0.160, abs=1e-3)
    nu0 = trim_propeller_rate(PAPER, 2.0)
    vehicle_poles = np.linalg.eigvals(heave_pitch_jacobian(PAPER, 2.0, nu0)[:, :2])
    np.testing.assert_allclose(sorted(vehicle_poles, key=lambda z: z.imag), [-1.558 - 1.220j, -1.558 + 1.220j], atol=1e-3)
    # The full 5-state model (15) inherits the unstable pole.
    assert max(np.linalg.eigvals(linear_model(PAPER, 2.0).A).real) == pytest.approx(0.160, abs=1e-3)


@pytest.mark.parametrize("u0", [1.0, 3.0])
def test_eq10_is_unstable_at_1_and_3_m_s_too(u0):
    # a scales with u0, so the unstable pole is 0.080 u0 1/s.
    a = linear_model(PAPER, u0).A[:2, :2]
    assert max(np.linalg.eigvals(a).real) == pytest.approx(0.0800 * u0, abs=1e-4)


def test_hydro_scale_changes_the_controller_model_only():
    """Figs. 32-33: the controller's D_h coefficients halved; the plant keeps Appendix A's."""
    scaled = controller_model(PAPER, DesignParams(hydro_scale=0.5))
    p = PAPER
    expected = np.linalg.solve(heave_pitch_inertia(p), 2.0 * np.array(
        [[0.5 * p.C_zw, 0.5 * p.C_zq + p.m], [0.5 * p.C_mw, 0.5 * p.C_mq]]))
    np.testing.assert_allclose(scaled.A[:2, :2], expected, rtol=1e-13)
    # gamma is a wing coefficient, not a D_h one: unchanged.
    np.testing.assert_allclose(scaled.B, linear_model(PAPER, 2.0).B, rtol=1e-14)
    # The flat parameters of a Figs. 32-33 run: the controller is built on the
    # scaled model, the plant on the unscaled vehicle.
    controller = make_controller({"hydro_scale": 0.5})
    np.testing.assert_allclose(controller.design.model.A, scaled.A, rtol=1e-14)
    plant = make_plant({})
    assert plant.vehicle == PAPER
    assert PAPER.with_scaled_hydrodynamics(0.5).C_mw == 151.5 and PAPER.C_mw == 303.0
    s = (2.0, 0.1, 0.02, 0.0, 0.0, 0.05)
    assert plant.dynamics.derivatives(s, 0.1, 5.0) == VehicleDynamics(PAPER).derivatives(s, 0.1, 5.0)
