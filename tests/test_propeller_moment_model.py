"""estimator.propeller_moment_model / controller.propeller_moment_model (issue 15, item 3)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from auv_cosim.closed_loop import run_reference
from auv_cosim.linear_model import propeller_moment_bias
from auv_cosim.lqg import DesignParams, lqg_ltr_design
from auv_cosim.metrics import run_metrics
from auv_cosim.parameters import make_controller, make_estimator
from auv_cosim.scenarios import load_scenario
from auv_cosim.vehicle import VehicleParams, trim_propeller_rate

PAPER = VehicleParams()


def test_bias_is_the_printed_propeller_moment_at_the_trim():
    """-rho nu^2 D^5 K_Q(J) / I_yy with K_Q the cubic of Eq. (7), written out here."""
    nu = trim_propeller_rate(PAPER, 2.0)
    j = 2.0 / (nu * PAPER.D_p)
    k_q = PAPER.C_q0 + PAPER.C_q1 * j + PAPER.C_q2 * j**2 + PAPER.C_q3 * j**3
    moment = -PAPER.rho * nu * nu * PAPER.D_p**5 * k_q
    assert moment == pytest.approx(-17.65, abs=0.01)
    np.testing.assert_allclose(propeller_moment_bias(PAPER, 2.0), [0.0, moment / PAPER.I_yy, 0.0, 0.0, 0.0],
                               rtol=1e-12, atol=1e-15)
    off = VehicleParams(propeller_pitch_moment=0.0)
    assert np.all(propeller_moment_bias(off, 2.0) == 0.0)


def test_linear_estimator_predicts_the_affine_model_exactly():
    """The linear filter's prediction with the bias against x' = A x + B beta + b integrated by scipy."""
    design = lqg_ltr_design(PAPER, DesignParams())
    estimator = make_estimator({"mode": "linear", "propeller_moment_model": 1, "innovation_gate": 0.0})
    paper = make_estimator({"mode": "linear", "innovation_gate": 0.0})
    x0, beta, h = np.array([0.05, -0.02, 0.1, 0.3, 0.2]), 0.07, 0.05
    estimator.x_hat, paper.x_hat = x0.copy(), x0.copy()
    A, B = design.model.A, design.model.B.ravel()
    b = propeller_moment_bias(PAPER, 2.0)
    exact = solve_ivp(lambda t, x: A @ x + B * beta + b, (0.0, h), x0, rtol=1e-12, atol=1e-14).y[:, -1]
    with_bias = estimator.step(h, beta, 0.0, valid=False)  # predict only
    without = paper.step(h, beta, 0.0, valid=False)
    np.testing.assert_allclose(with_bias, exact, rtol=0, atol=1e-12)
    assert with_bias[1] - without[1] == pytest.approx(b[1] * h, rel=0.05)  # to first order in h


def test_ekf_rates_add_the_moment_to_the_pitch_row():
    on = make_estimator({"mode": "full_ekf", "propeller_moment_model": 1})
    off = make_estimator({"mode": "full_ekf"})
    x = np.array([0.1, -0.05, 0.2, 0.5, 0.3])
    difference = on.nonlinear.derivatives(x, 0.05) - off.nonlinear.derivatives(x, 0.05)
    np.testing.assert_allclose(difference, propeller_moment_bias(PAPER, 2.0), rtol=1e-12, atol=1e-15)


def test_option_off_by_default_and_validated():
    assert make_estimator({}).bias is None and make_controller({}).beta_offset == 0.0
    for make in (make_estimator, make_controller):
        with pytest.raises(ValueError, match="propeller_moment_model=2 must be 0"):
            make({"propeller_moment_model": 2})


@pytest.mark.parametrize("scenario", ["fig07", "fig25"])
def test_steady_offset_goes_with_the_model_in_estimator_and_law(scenario):
    """fig07: -0.097 m with the paper's estimator; the estimator alone leaves -0.08 m (beta = K x_hat needs an
    offset to hold a constant moment), the trim in the law removes it."""
    _d, values = load_scenario(scenario)

    def final(estimator_flag, controller_flag):
        est = dict(values["estimator"], propeller_moment_model=estimator_flag)
        ctl = dict(values["controller"], propeller_moment_model=controller_flag)
        return run_metrics(run_reference(values["plant"], est, ctl, 100.0, 0.05))["final_altitude_error"]

    paper, estimator_only, both = final(0, 0), final(1, 0), final(1, 1)
    assert paper < -0.09
    assert paper < estimator_only < -0.05
    assert abs(both) < 2e-3


def test_native_builds_have_the_option(native_fmus, tmp_path):
    """The native controller and estimator accept 1 (their outputs equal the library's:
    tests/test_native_controller.py) and refuse 2 with the library's message."""
    from ctypes import byref

    from fmpy import extract, read_model_description
    from fmpy.fmi1 import FMICallException
    from fmpy.fmi2 import (FMU2Slave, calloc, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                           fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, free)
    from fmpy.logging import addLoggerProxy

    for component in ("controller", "estimator"):
        if component not in native_fmus:
            pytest.skip(f"no native {component} build")
        messages = []

        def logger(_env, _name, _status, _category, message):
            messages.append(message.decode())

        description = read_model_description(str(native_fmus[component]))
        variables = {v.name: v for v in description.modelVariables}
        slave = FMU2Slave(guid=description.guid, unzipDirectory=extract(str(native_fmus[component]),
                                                                         unzipdir=str(tmp_path / component)),
                          modelIdentifier=description.coSimulation.modelIdentifier, instanceName=component)
        callbacks = fmi2CallbackFunctions()
        callbacks.logger = fmi2CallbackLoggerTYPE(logger)
        callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        addLoggerProxy(byref(callbacks))  # formats the variadic message in C
        slave.instantiate(callbacks=callbacks)
        try:
            for value in (1, 2):
                slave.reset()
                slave.setupExperiment(startTime=0.0)
                slave.enterInitializationMode()
                slave.setInteger([variables["propeller_moment_model"].valueReference], [value])
                if value == 1:
                    slave.exitInitializationMode()
                    slave.doStep(0.0, 0.05)
                else:
                    with pytest.raises(FMICallException):
                        slave.exitInitializationMode()
            assert not any("native build" in m for m in messages), messages
            assert any("propeller_moment_model=2 must be 0 (the paper's estimator model) or 1" in m
                       for m in messages), messages
        finally:
            slave.freeInstance()
