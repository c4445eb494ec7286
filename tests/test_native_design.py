"""The native FMUs' design code gives the Python library's (scipy's) gains and sampled filters.

tests/native_probe/design_probe.c calls the C design functions in the order of
the native controller's exitInitializationMode; compiled here with the FMUs'
own flags and sources, it is compared over random valid parameter sets
(speeds, weights, hydro scales, vehicle coefficients, FW weight filters) with
:func:`auv_cosim.lqg.lqg_ltr_design`, :func:`auv_cosim.fwlqg.fw_lqg_design`,
:func:`auv_cosim.estimation.sampled_filter` and
:func:`auv_cosim.vehicle.trim_propeller_rate`.  Parameter sets the library
refuses must be refused by the C code too, and the other way round.
"""

from __future__ import annotations

import ctypes
import math
import shutil
import subprocess
from dataclasses import astuple, fields, replace
from pathlib import Path

import numpy as np
import pytest

from auv_cosim.estimation import sampled_filter
from auv_cosim.fwlqg import FrequencyWeights, fw_lqg_design
from auv_cosim.lqg import DesignParams, lqg_ltr_design
from auv_cosim.vehicle import VehicleParams, trim_propeller_rate
from orchestrator.native_build import CFLAGS, COMMON_DIR, fmi_headers

PROBE = Path(__file__).parent / "native_probe" / "design_probe.c"
SOURCES = ("auv_vehicle.c", "auv_design.c", "linalg.c", "auv_estimator.c", "auv_dynamics.c", "auv_linearisation.c")
RELATIVE = 1e-10  #: the issue's bound on the gains, relative to the largest entry


@pytest.fixture(scope="module")
def probe(tmp_path_factory):
    if shutil.which("gcc") is None:
        pytest.skip("gcc not available")
    out = tmp_path_factory.mktemp("probe") / "design_probe.so"
    command = ["gcc", *CFLAGS, "-shared", "-o", str(out), f"-I{COMMON_DIR}", f"-I{fmi_headers()}", str(PROBE),
               *[str(COMMON_DIR / name) for name in SOURCES], "-lm"]
    done = subprocess.run(command, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0 and not (done.stdout + done.stderr).strip(), done.stderr
    lib = ctypes.CDLL(str(out))
    assert lib.probe_vehicle_size() == len(fields(VehicleParams))
    return lib


def _ptr(array: np.ndarray):
    return array.ctypes.data_as(ctypes.POINTER(ctypes.c_double))


def _c_arrays(vehicle: VehicleParams, design: DesignParams):
    v = np.array(astuple(vehicle), dtype=float)
    d = np.array([design.u0, design.R_c, design.R_o, design.A_d, design.G_d, design.hydro_scale])
    return v, d


def c_lqg(probe, vehicle, design):
    """(A, K, M, nu_trim) of the C design, or the refusal message."""
    v, d = _c_arrays(vehicle, design)
    A, K, M, nu = np.zeros(25), np.zeros(5), np.zeros(5), ctypes.c_double()
    why = ctypes.create_string_buffer(256)
    if probe.probe_lqg(_ptr(v), _ptr(d), _ptr(A), _ptr(K), _ptr(M), ctypes.byref(nu), why):
        return why.value.decode()
    return A.reshape(5, 5), K, M, nu.value


def c_fw(probe, vehicle, design, weights: FrequencyWeights):
    v, d = _c_arrays(vehicle, design)
    w = np.array(astuple(weights), dtype=float)
    n, K, M = ctypes.c_int(), np.zeros(8), np.zeros(8)
    why = ctypes.create_string_buffer(256)
    if probe.probe_fw(_ptr(v), _ptr(d), _ptr(w), ctypes.byref(n), _ptr(K), _ptr(M), why):
        return why.value.decode()
    return K[:n.value], M[:n.value]


def c_sampled(probe, vehicle, design, h):
    v, d = _c_arrays(vehicle, design)
    Phi, Gamma, Q_d, L, P, S = np.zeros(25), np.zeros(5), np.zeros(25), np.zeros(5), np.zeros(25), ctypes.c_double()
    why = ctypes.create_string_buffer(256)
    if probe.probe_sampled(_ptr(v), _ptr(d), ctypes.c_double(h), _ptr(Phi), _ptr(Gamma), _ptr(Q_d), _ptr(L), _ptr(P),
                           ctypes.byref(S), why):
        return why.value.decode()
    return Phi.reshape(5, 5), Gamma, Q_d.reshape(5, 5), L, P.reshape(5, 5), S.value


def relative_error(a, b) -> float:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


def random_parameters(rng) -> tuple[VehicleParams, DesignParams, FrequencyWeights]:
    """A random vehicle (Appendix A coefficients within +-30 %, small offsets and added masses) and design."""
    base = VehicleParams()
    scaled = {name: getattr(base, name) * rng.uniform(0.7, 1.3)
              for name in ("C_xu", "C_zw", "C_zq", "C_mw", "C_mq", "m", "I_yy", "C_zow", "c_w", "b_w", "d_aw")}
    vehicle = replace(base, **scaled, x_g=rng.uniform(-0.05, 0.05), Z_wdot=-rng.uniform(0.0, 200.0),
                      M_qdot=-rng.uniform(0.0, 100.0), Z_qdot=rng.uniform(-20.0, 20.0),
                      coriolis_sign=float(rng.choice([1.0, -1.0])))
    design = DesignParams(u0=rng.uniform(0.5, 4.0), R_c=10 ** rng.uniform(-1, 3), R_o=10 ** rng.uniform(-3, 1),
                          A_d=-(10 ** rng.uniform(-2, 0)), G_d=10 ** rng.uniform(-1, 1.5),
                          hydro_scale=rng.uniform(0.3, 1.5))
    corner, ratio = 10 ** rng.uniform(-2, 0), float(rng.choice([1.0, 3.0, 10.0, 100.0]))
    weights = FrequencyWeights.from_corner(corner, ratio)
    if rng.uniform() < 0.3:  # an unequal pair, and gains other than 1
        weights = replace(weights, fw_k1=rng.uniform(0.5, 2.0), fw_k2=rng.uniform(0.5, 2.0),
                          fw_a2=weights.fw_a2 * rng.uniform(0.5, 2.0))
    return vehicle, design, weights


def python_or_refusal(function, *args):
    try:
        return function(*args)
    except ValueError as exc:
        return str(exc)


def test_appendix_a_design_equals_scipy(probe):
    vehicle, design = VehicleParams(), DesignParams()
    A, K, M, nu = c_lqg(probe, vehicle, design)
    reference = lqg_ltr_design(vehicle, design)
    # the same operations in the same order; numpy's 2 x 2 solve (LAPACK through OpenBLAS) may multiply by a
    # reciprocal where the C code divides: one ulp
    np.testing.assert_allclose(A, reference.model.A, rtol=2.3e-16, atol=0.0)
    assert relative_error(K, reference.K.ravel()) < RELATIVE
    assert relative_error(M, reference.M.ravel()) < RELATIVE
    assert nu == pytest.approx(trim_propeller_rate(vehicle, design.u0), rel=1e-14)
    assert nu == pytest.approx(5.45, abs=0.01)  # the documented trim at 2 m/s


def test_gains_equal_scipy_over_random_parameter_sets(probe):
    rng = np.random.default_rng(20261217)
    compared, refused, worst = 0, 0, {"K": 0.0, "M": 0.0, "nu": 0.0, "K_bar": 0.0, "M_bar": 0.0}
    for _ in range(160):
        vehicle, design, weights = random_parameters(rng)
        native = c_lqg(probe, vehicle, design)
        python = python_or_refusal(lqg_ltr_design, vehicle, design)
        if isinstance(python, str):
            assert isinstance(native, str), f"C accepted what Python refused: {python}"
            refused += 1
            continue
        assert not isinstance(native, str), f"C refused a design Python accepts: {native}"
        _A, K, M, nu = native
        worst["K"] = max(worst["K"], relative_error(K, python.K.ravel()))
        worst["M"] = max(worst["M"], relative_error(M, python.M.ravel()))
        worst["nu"] = max(worst["nu"], abs(nu / trim_propeller_rate(vehicle, design.u0) - 1.0))
        fw_native = c_fw(probe, vehicle, design, weights)
        fw_python = python_or_refusal(fw_lqg_design, vehicle, design, weights)
        assert isinstance(fw_native, str) == isinstance(fw_python, str), (fw_native, fw_python)
        if not isinstance(fw_python, str):
            worst["K_bar"] = max(worst["K_bar"], relative_error(fw_native[0], fw_python.K_bar.ravel()))
            worst["M_bar"] = max(worst["M_bar"], relative_error(fw_native[1], fw_python.M_bar.ravel()))
        compared += 1
    assert compared >= 100, (compared, refused)
    assert max(worst.values()) < RELATIVE, worst


@pytest.mark.parametrize("h", [1e-3, 0.01, 0.05, 0.1, 0.5, 2.0])
def test_sampled_filter_equals_scipy(probe, h):
    rng = np.random.default_rng(int(h * 1e4))
    for _ in range(10):
        vehicle, design, _w = random_parameters(rng)
        python_design = python_or_refusal(lqg_ltr_design, vehicle, design)
        if isinstance(python_design, str):
            continue
        Phi, Gamma, Q_d, L, P, S = c_sampled(probe, vehicle, design, h)
        reference = sampled_filter(python_design.model, python_design.Q_o, python_design.R_o, h)
        assert relative_error(Phi, reference.Phi) < 1e-13
        assert relative_error(Gamma, reference.Gamma) < 1e-12
        assert relative_error(Q_d, reference.Q_d) < 1e-11
        assert relative_error(P, reference.P_prior) < RELATIVE
        assert relative_error(L, reference.L) < RELATIVE
        assert S == pytest.approx(reference.S, rel=RELATIVE)


def test_refusals_name_the_parameter(probe):
    vehicle = VehicleParams()
    assert "R_c" in c_lqg(probe, vehicle, replace(DesignParams(), R_c=-1.0))
    assert "A_d" in c_lqg(probe, vehicle, replace(DesignParams(), A_d=0.5))
    assert "I_yy" in c_lqg(probe, replace(vehicle, I_yy=0.0), DesignParams())
    assert "coriolis_sign" in c_lqg(probe, replace(vehicle, coriolis_sign=0.5), DesignParams())
    assert "fw_b2" in c_fw(probe, vehicle, DesignParams(), replace(FrequencyWeights(), fw_b2=-1.0))
    assert "h=" in c_sampled(probe, vehicle, DesignParams(), math.nan)


def test_a_design_without_stabilising_solution_is_refused(probe):
    # No wing (C_zow = C_xow = 0): beta moves nothing and the unstable Munk mode stays: no stabilising
    # solution of Eq. (21).  The library refuses it (PBH), the C code must too (the Riccati solver).
    vehicle = replace(VehicleParams(), C_zow=0.0, C_xow=0.0)
    assert isinstance(python_or_refusal(lqg_ltr_design, vehicle, DesignParams()), str)
    message = c_lqg(probe, vehicle, DesignParams())
    assert isinstance(message, str) and "design refused" in message


def c_propeller_trim(probe, vehicle: VehicleParams, u0: float, nu: float):
    """(bias, x_0, beta_0, d s'/d s, d s'/d beta) of the C code, or the refusal message."""
    v = np.array(astuple(vehicle), dtype=float)
    bias, x_0, beta_0 = np.zeros(5), np.zeros(5), ctypes.c_double()
    jac_s, jac_beta = np.zeros(36), np.zeros(6)
    why = ctypes.create_string_buffer(256)
    if probe.probe_propeller_trim(_ptr(v), ctypes.c_double(u0), ctypes.c_double(nu), _ptr(bias), _ptr(x_0),
                                  ctypes.byref(beta_0), _ptr(jac_s), _ptr(jac_beta), why):
        return why.value.decode()
    return bias, x_0, beta_0.value, jac_s.reshape(6, 6), jac_beta


def test_propeller_moment_trim_equals_the_library(probe):
    """propeller_moment_bias, vehicle_jacobian and propeller_moment_trim (the native controller's beta_0 - K x_0
    of propeller_moment_model = 1) over random vehicles and speeds, at the speed loop's propeller rate."""
    from auv_cosim.linear_model import propeller_moment_bias
    from auv_cosim.linearisation import DIFFERENCE_STEP, propeller_moment_trim, vehicle_jacobian

    rng = np.random.default_rng(20261218)
    compared, worst = 0, {"bias": 0.0, "jacobian": 0.0, "x_0": 0.0, "beta_0": 0.0}
    cases = [(VehicleParams(), DesignParams())] + [random_parameters(rng)[:2] for _ in range(60)]
    for vehicle, design in cases:
        nu = python_or_refusal(trim_propeller_rate, vehicle, design.u0)
        if isinstance(nu, str) or isinstance(python_or_refusal(lqg_ltr_design, vehicle, design), str):
            continue
        model_vehicle = vehicle.with_scaled_hydrodynamics(design.hydro_scale)
        bias, x_0, beta_0, jac_s, jac_beta = c_propeller_trim(probe, model_vehicle, design.u0, nu)
        p_x_0, p_beta_0 = propeller_moment_trim(model_vehicle, design.u0, nu)
        p_jac_s, p_jac_beta = vehicle_jacobian(model_vehicle, (design.u0, 0.0, 0.0, 0.0, -10.0, 0.0), 0.0, nu,
                                               DIFFERENCE_STEP)
        worst["bias"] = max(worst["bias"], relative_error(bias, propeller_moment_bias(model_vehicle, design.u0, nu)))
        worst["jacobian"] = max(worst["jacobian"], relative_error(jac_s, p_jac_s), relative_error(jac_beta, p_jac_beta))
        worst["x_0"] = max(worst["x_0"], relative_error(x_0, p_x_0))
        worst["beta_0"] = max(worst["beta_0"], abs(beta_0 - p_beta_0) / abs(p_beta_0))
        compared += 1
    assert compared >= 40, compared
    # the same operations in the same order over the vehicle's body_rates (bit for bit those of the plant); the
    # 2 x 2 solves of numpy may multiply by a reciprocal where the C code divides: an ulp or two
    assert worst["jacobian"] == 0.0, worst
    assert max(worst.values()) < 1e-14, worst
    # the paper's vehicle at 2 m/s (docs/modelling.md): beta_0 = -0.0092 rad, w_0 = 0.011 m/s
    _bias, x_0, beta_0, _j, _b = c_propeller_trim(probe, VehicleParams(), 2.0, trim_propeller_rate(VehicleParams(),
                                                                                                  2.0))
    assert beta_0 == pytest.approx(-0.0092, abs=1e-4) and x_0[0] == pytest.approx(0.011, abs=1e-3)
    assert "u0=" in c_propeller_trim(probe, VehicleParams(), -1.0, 5.0)
