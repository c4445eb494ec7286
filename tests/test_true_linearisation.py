"""auv_cosim.linearisation: the vehicle and altimeter linearised at the trim, and designs checked on it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from auv_cosim.altimeter import altimeter_reading
from auv_cosim.fwlqg import FrequencyWeights, fw_lqg_design
from auv_cosim.linear_model import heave_pitch_inertia, linear_model
from auv_cosim.linearisation import (design_on_both_models, plant_phase_deg, propeller_moment_trim,
                                     true_linear_model)
from auv_cosim.lqg import DesignParams, lqg_ltr_design
from auv_cosim.seabed import make_profile
from auv_cosim.vehicle import VehicleDynamics, VehicleParams, trim_propeller_rate

PAPER = VehicleParams()


def finite_difference_model(p: VehicleParams, u0: float, step: float = 1e-7) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) on (w, q, theta, k, x_f) by plain central differences of VehicleDynamics.derivatives and of the
    altimeter's altitude along the motion (y(t + dt) - y(t - dt)) / 2 dt, the disturbance rows by hand."""
    dyn = VehicleDynamics(p)
    nu = trim_propeller_rate(p, u0)
    floor = make_profile("line", slope=0.0)
    base = np.array([u0, 0.0, 0.0, 0.0, -10.0, 0.0])

    def rates(s, beta):
        return np.array(dyn.derivatives(tuple(s), beta, nu))

    h = 1e-3  # the altitude over a flat floor is linear in (x_c, z_c): any step gives its gradient
    grad_y = np.array([(altimeter_reading(floor, base[3] + h, base[4], 0.0, 0.0).altitude
                        - altimeter_reading(floor, base[3] - h, base[4], 0.0, 0.0).altitude) / (2 * h),
                       (altimeter_reading(floor, base[3], base[4] + h, 0.0, 0.0).altitude
                        - altimeter_reading(floor, base[3], base[4] - h, 0.0, 0.0).altitude) / (2 * h)])

    def k_rate(s, beta):
        return grad_y @ rates(s, beta)[3:5]  # k' = y' along the motion (x_c', z_c')

    A = np.zeros((5, 5))
    B = np.zeros((5, 1))
    for column, index in ((0, 1), (1, 2), (2, 5)):  # w, q, theta (= theta_c over a flat floor)
        plus, minus = base.copy(), base.copy()
        plus[index] += step
        minus[index] -= step
        A[0:2, column] = (rates(plus, 0.0)[1:3] - rates(minus, 0.0)[1:3]) / (2 * step)
        A[2, column] = (rates(plus, 0.0)[5] - rates(minus, 0.0)[5]) / (2 * step)
        A[3, column] = (k_rate(plus, 0.0) - k_rate(minus, 0.0)) / (2 * step)
    B[0:2, 0] = (rates(base, step)[1:3] - rates(base, -step)[1:3]) / (2 * step)
    A[2, 4], A[4, 4] = 0.1, -0.1
    return A, B


@pytest.mark.parametrize("u0", [1.0, 2.0, 3.0])
def test_true_linearisation_equals_a_finite_difference_jacobian_of_the_vehicle(u0):
    model = true_linear_model(PAPER, u0)
    A, B = finite_difference_model(PAPER, u0)
    np.testing.assert_allclose(model.A, A, rtol=0, atol=1e-6)
    np.testing.assert_allclose(model.B, B, rtol=0, atol=1e-6)


@pytest.mark.parametrize("u0", [1.0, 2.0, 3.0])
def test_true_linearisation_is_eq10_plus_the_incidence_lift_and_propeller_damping(u0):
    """Analytic: Eq. (10) with dZ/dw += -1/2 rho S_w u0 C_zow - rho nu D^3 C_n, dM/dw += -dZ_w/dw (d_aw - 0.2 c_w)."""
    nu = trim_propeller_rate(PAPER, u0)
    dz_incidence = -0.5 * PAPER.rho * PAPER.b_w * PAPER.c_w * u0 * PAPER.C_zow
    forces = np.array([dz_incidence - PAPER.rho * nu * PAPER.D_p**3 * PAPER.C_n,
                       -dz_incidence * (PAPER.d_aw - 0.2 * PAPER.c_w)])
    expected = linear_model(PAPER, u0)
    expected.A[0:2, 0] += np.linalg.solve(heave_pitch_inertia(PAPER), forces)
    model = true_linear_model(PAPER, u0)
    np.testing.assert_allclose(model.A, expected.A, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(model.B, expected.B, rtol=1e-7, atol=1e-9)
    np.testing.assert_array_equal(model.G, expected.G)
    np.testing.assert_array_equal(model.C, expected.C)


def test_restoring_term_enters_the_theta_column():
    heavy = VehicleParams(z_g=0.05)  # centre of gravity 5 cm below C: a righting moment -z_g W sin(theta)
    model = true_linear_model(heavy, 2.0)
    # M_I couples surge and pitch through m z_g: (M_I^-1)[2, 2] = 1 / (I_yy - m z_g^2)
    expected = -0.05 * heavy.m * heavy.g / (heavy.I_yy - heavy.m * 0.05**2)
    assert model.A[1, 2] == pytest.approx(expected, rel=1e-6)
    assert true_linear_model(PAPER, 2.0).A[1, 2] == 0.0


def test_the_two_models_disagree_at_low_frequency_as_the_issue_says():
    eq10, true = linear_model(PAPER, 2.0), true_linear_model(PAPER, 2.0)
    assert plant_phase_deg(eq10) == pytest.approx(-150.5, abs=0.5)
    assert plant_phase_deg(true) == pytest.approx(-4.2, abs=0.5)
    assert max(np.linalg.eigvals(eq10.A).real) > 0.15  # Eq. (10) is open-loop unstable, the vehicle is not
    assert max(np.linalg.eigvals(true.A[:2, :2]).real) == pytest.approx(-1.558, abs=1e-3)


def test_figure6_fw_design_is_stable_on_eq10_and_unstable_on_the_vehicle():
    both = design_on_both_models(fw_lqg_design(PAPER, DesignParams(), FrequencyWeights()), PAPER)
    assert both["eq10"]["stable"] and not both["true"]["stable"]
    assert max(both["true"]["poles"].real) == pytest.approx(0.0117, abs=5e-4)
    lqg = design_on_both_models(lqg_ltr_design(PAPER, DesignParams()), PAPER)
    assert lqg["eq10"]["stable"] and lqg["true"]["stable"]


def test_propeller_moment_trim_is_an_equilibrium_of_the_nonlinear_vehicle():
    x_0, beta_0 = propeller_moment_trim(PAPER, 2.0)
    nu = trim_propeller_rate(PAPER, 2.0)
    w_0, theta_0 = x_0[0], x_0[2]
    rates = VehicleDynamics(PAPER).derivatives((2.0, w_0, 0.0, 0.0, -10.0, theta_0), beta_0, nu)
    # the nonlinear residual of a linear trim: second order in (w_0, beta_0) ~ 1e-2
    assert abs(rates[1]) < 1e-4 and abs(rates[2]) < 1e-4
    assert beta_0 == pytest.approx(-0.0092, abs=2e-4) and w_0 == pytest.approx(0.0111, abs=2e-4)
    assert 2.0 * math.sin(theta_0) - w_0 * math.cos(theta_0) == pytest.approx(0.0, abs=1e-6)  # k' = 0


def test_design_cli_prints_both_models(capsys):
    from orchestrator.cli import main

    assert main(["design", "--fw", "--true-linearisation"]) == 0
    out = capsys.readouterr().out
    assert "true linearisation" in out and "UNSTABLE (max Re +0.01171 1/s)" in out
    assert main(["design", "--true-linearisation", "--json"]) == 0
    import json

    result = json.loads(capsys.readouterr().out)
    assert result["true_linearisation"]["closed_loop_stable"] is True
    assert result["plant_phase_deg"]["eq10"] == pytest.approx(-150.5, abs=0.5)
