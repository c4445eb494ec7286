"""LQG/LTR design (Eqs. 17-24): gains against independent Riccati solutions, poles, margins, refusals."""

import dataclasses
import math

import control
import numpy as np
import pytest
import scipy.optimize

from auv_cosim.linear_model import linear_model
from auv_cosim.lqg import DesignParams, closed_loop_poles, lqg_ltr_design, lqg_ltr_gains
from auv_cosim.vehicle import VehicleParams


@pytest.fixture(scope="module")
def design():
    return lqg_ltr_design()


def frequency_response(A, B, C, D, omega):
    """C (j w I - A)^-1 B + D for a SISO system, one numpy solve per frequency."""
    eye = np.eye(A.shape[0])
    return np.array([D[0, 0] + (C @ np.linalg.solve(1j * w * eye - A, B))[0, 0] for w in omega])


def loop_response(design, omega):
    """L(j w) = -C(j w) P(j w) from the design's matrices (Eqs. 15-16, 19-20), not from python-control."""
    A, B, C, K, M = design.model.A, design.model.B, design.model.C, design.K, design.M
    plant = frequency_response(A, B, C, np.zeros((1, 1)), omega)
    ctrl = frequency_response(A + B @ K - M @ C, M, K, np.zeros((1, 1)), omega)
    return -ctrl * plant


def hamiltonian_riccati(A, B, Q, R):
    """Stabilising ARE solution from the stable invariant subspace of the Hamiltonian matrix."""
    n = A.shape[0]
    H = np.block([[A, -B @ np.linalg.solve(R, B.T)], [-Q, -A.T]])
    values, vectors = np.linalg.eig(H)
    stable = vectors[:, values.real < 0.0]
    assert stable.shape[1] == n
    return np.real(stable[n:] @ np.linalg.inv(stable[:n]))


def test_gains_match_independent_riccati_solutions(design):
    A, B, G, C = design.model.A, design.model.B, design.model.G, design.model.C
    R_c, R_o = 30.0, 0.1
    # First method: python-control's lqr / lqe (u = -K x there, beta = K x here).
    K_lqr, _P, _ = control.lqr(A, B, C.T @ C, np.array([[R_c]]))
    np.testing.assert_allclose(design.K, -np.asarray(K_lqr), rtol=1e-7, atol=1e-10)  # Eq. (22)
    Q_o = B @ B.T + G @ G.T
    M_lqe, _S, _ = control.lqe(A, np.eye(5), C, Q_o, np.array([[R_o]]))
    np.testing.assert_allclose(design.M, np.asarray(M_lqe), rtol=1e-7, atol=1e-10)  # Eq. (24)
    # Second method: the Hamiltonian eigenvector construction, and both ARE residuals (21), (23).
    np.testing.assert_allclose(design.P, hamiltonian_riccati(A, B, C.T @ C, np.array([[R_c]])), rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(design.S, hamiltonian_riccati(A.T, C.T, Q_o, np.array([[R_o]])), rtol=1e-6, atol=1e-8)
    res21 = A.T @ design.P + design.P @ A - design.P @ B @ B.T @ design.P / R_c + C.T @ C
    res23 = A @ design.S + design.S @ A.T - design.S @ C.T @ C @ design.S / R_o + Q_o
    assert np.max(np.abs(res21)) < 1e-9 * max(1.0, np.max(np.abs(design.P)))
    assert np.max(np.abs(res23)) < 1e-9 * max(1.0, np.max(np.abs(design.S))) * 10


def test_open_loop_unstable_closed_loop_stable_with_separation(design):
    A, B, C = design.model.A, design.model.B, design.model.C
    assert np.max(np.linalg.eigvals(A).real) > 0.1  # footnote 1: the linear model is unstable
    poles = design.closed_loop_poles()
    assert poles.shape == (10,)
    assert np.max(poles.real) < -0.09
    # Separation: the poles of the loop are eig(A + B K) and eig(A - M C).
    expected = np.concatenate([np.linalg.eigvals(A + B @ design.K), np.linalg.eigvals(A - design.M @ C)])
    rows, cols = scipy.optimize.linear_sum_assignment(np.abs(poles[:, None] - expected[None, :]))
    assert np.max(np.abs(poles[rows] - expected[cols])) < 1e-7


def test_controller_statespace_is_eqs_19_20(design):
    omega = np.logspace(-3, 2, 30)
    A, B, C, K, M = design.model.A, design.model.B, design.model.C, design.K, design.M
    expected = frequency_response(A - M @ C + B @ K, M, K, np.zeros((1, 1)), omega)
    ctrl = design.controller()
    np.testing.assert_allclose(np.asarray(ctrl(1j * omega)).ravel(), expected, rtol=1e-10)
    # Time domain: a constant y = 1 m gives, in steady state, beta = -K (A + B K - M C)^-1 M.
    dc = float(-(K @ np.linalg.solve(A + B @ K - M @ C, M))[0, 0])
    assert abs(float(np.real(ctrl(0.0))) - dc) < 1e-12


def test_margins_match_grid_crossings_and_gain_scaling(design):
    m = design.margins()
    assert m.closed_loop_stable
    omega = np.logspace(-4, 3, 4000)
    L = loop_response(design, omega)

    def refine(f, i):
        return scipy.optimize.brentq(f, omega[i], omega[i + 1], xtol=1e-13)

    # Gain crossovers |L| = 1 and the phase distance to -180 deg there.
    mag = lambda w: abs(loop_response(design, [w])[0]) - 1.0  # noqa: E731
    w_gc = [refine(mag, i) for i in np.nonzero(np.diff(np.sign(np.abs(L) - 1.0)))[0]]
    pms = [abs(math.degrees(np.angle(-loop_response(design, [w])[0]))) for w in w_gc]
    i = int(np.argmin(pms))
    assert m.phase_margin_deg == pytest.approx(pms[i], rel=1e-6)
    assert m.gain_crossover_rad_s == pytest.approx(w_gc[i], rel=1e-6)
    # Phase crossovers Im L = 0 with Re L < 0; gm = 1 / |L|.
    im = lambda w: loop_response(design, [w])[0].imag  # noqa: E731
    idx = np.nonzero((np.diff(np.sign(L.imag)) != 0) & (L.real[:-1] < 0))[0]
    w_pc = np.array([refine(im, i) for i in idx])
    gms = np.array([1.0 / abs(loop_response(design, [w])[0]) for w in w_pc])
    assert m.gain_margin == pytest.approx(np.min(gms[gms > 1]), rel=1e-6)
    assert m.gain_margin_lower == pytest.approx(np.max(gms[gms < 1]), rel=1e-6)
    # The gain margins mean what they say: scaling the controller just past them destabilises.
    ctrl, plant = design.controller(), design.plant()
    for factor, stable in ((m.gain_margin * 0.99, True), (m.gain_margin * 1.01, False),
                           (m.gain_margin_lower * 1.01, True), (m.gain_margin_lower * 0.99, False)):
        assert bool(np.all(closed_loop_poles(plant, factor * ctrl).real < 0)) is stable, factor
    # Balanced disk margin: alpha = 1 / max |S - 1/2|, and the modulus margin min |1 + L|.
    assert m.disk_margin == pytest.approx(1.0 / np.max(np.abs(1.0 / (1.0 + L) - 0.5)), rel=1e-3)
    assert m.modulus_margin == pytest.approx(np.min(np.abs(1.0 + L)), rel=1e-3)
    assert m.disk_phase_margin_deg == pytest.approx(math.degrees(2 * math.atan(m.disk_margin / 2)), rel=1e-12)
    # Paper's headline design (R_c = 30, R_o = 0.1): a thin robustness margin.
    assert 10.0 < m.phase_margin_deg < 15.0 and 1.2 < m.gain_margin < 1.4


def test_hydro_scale_changes_the_controller_model_not_the_wing_gains():
    nominal = lqg_ltr_design(params=DesignParams(hydro_scale=1.0)).model
    halved = lqg_ltr_design(params=DesignParams(hydro_scale=0.5)).model
    p = VehicleParams()
    # a_11 = u0 C_zw / m (no Coriolis term): halves with D_h; B (wing gains) does not depend on D_h.
    assert nominal.A[0, 0] == pytest.approx(2.0 * p.C_zw / p.m)
    assert halved.A[0, 0] == pytest.approx(0.5 * nominal.A[0, 0])
    np.testing.assert_allclose(halved.B, nominal.B)
    # Figs. 32-33 design (halved D_h in the controller) closed on the nominal linear plant.
    design = lqg_ltr_design(params=DesignParams(R_c=10.0, R_o=1.0, hydro_scale=0.5))
    true = linear_model(p, 2.0)
    assert design.margins().closed_loop_stable  # on its own model
    A_h, B_h, C_h, K, M = design.model.A, design.model.B, design.model.C, design.K, design.M
    by_hand = np.block([[true.A, true.B @ K], [M @ true.C, A_h + B_h @ K - M @ C_h]])
    poles = design.closed_loop_poles(true.as_statespace())
    np.testing.assert_allclose(np.sort_complex(poles), np.sort_complex(np.linalg.eigvals(by_hand)), atol=1e-8)
    assert np.max(poles.real) > 0.1  # unstable: the linear design does not survive the halved model


@pytest.mark.parametrize(
    "change, name",
    [({"R_c": 0.0}, "R_c"), ({"R_c": -1.0}, "R_c"), ({"R_c": math.nan}, "R_c"), ({"R_o": 0.0}, "R_o"),
     ({"u0": 0.0}, "u0"), ({"G_d": 0.0}, "G_d"), ({"A_d": 0.0}, "A_d"), ({"hydro_scale": -0.5}, "hydro_scale")],
)
def test_non_positive_weights_refused_naming_the_parameter(change, name):
    with pytest.raises(ValueError, match=rf"\b{name}="):
        lqg_ltr_design(params=dataclasses.replace(DesignParams(), **change))


def test_non_stabilisable_model_refused():
    # No wing lift: B = 0, the unstable heave/pitch mode cannot be moved.
    with pytest.raises(ValueError, match=r"\(A, B\) is not stabilisable"):
        lqg_ltr_design(VehicleParams(C_zow=0.0, C_xow=0.0))


def test_non_detectable_model_refused_with_its_own_message():
    A = np.diag([1.0, -1.0])
    B = np.array([[1.0], [1.0]])
    G = np.zeros((2, 1))
    C = np.array([[0.0, 1.0]])  # the unstable mode is not seen by y
    with pytest.raises(ValueError, match=r"\(A, C\) is not detectable") as info:
        lqg_ltr_gains(A, B, G, C, 1.0, 1.0)
    assert "stabilisable" not in str(info.value)
    with pytest.raises(ValueError, match=r"R_o=0"):
        lqg_ltr_gains(A, B, G, np.array([[1.0, 1.0]]), 1.0, 0.0)
