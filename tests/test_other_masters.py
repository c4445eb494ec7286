"""The same small closed loop in OSP libcosim (libcosimpy), ecos (ecospy) and the project's fmpy loop.

Stepping orders.  The project master is Gauss-Seidel (plant, estimator,
controller, each reading the newest outputs); it must equal the in-process
reference ``run_reference`` to 1e-9.  libcosim's fixed-step algorithm and ecos
step every FMU from the outputs of the previous communication point (Jacobi):
compared with Gauss-Seidel, the estimator sees the plant's measurement one
step late and the controller sees x_hat and u one step late, so the loop has
two more samples of delay.  Both are therefore compared to 1e-9 with the same
Jacobi order written with fmpy (same FMUs, same order, so they must agree to
rounding), and the Jacobi run is compared with the Gauss-Seidel one within a
bound: over this 10 s run the extra 0.1 s of loop delay changes the altitude
error of the 1.5 m initial transient by at most 0.084 m and the wing angle by
at most 0.19 rad (at the sharpest moment of the transient), and the runs end
0.023 m apart; the bounds below are a little over twice those figures.
"""

from __future__ import annotations

import ctypes
import sys
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description

from auv_cosim.closed_loop import SIGNAL_NAMES, run_reference
from fmu_helpers import CONNECTIONS, ORDER, as_columns, run_fmpy_loop

STOP, STEP = 10.0, 0.05
PLANT = {"noise_std": 0.02, "seed": 11}
ESTIMATOR = {"mode": "full_ekf"}
CONTROLLER = {}
VALUES = {"plant": PLANT, "estimator": ESTIMATOR, "controller": CONTROLLER}
N_STEPS = int(round(STOP / STEP))


def _variables(fmu):
    return {v.name: v for v in read_model_description(str(fmu)).modelVariables}


def run_libcosim(fmus: dict, values: dict) -> dict:
    """Rows after each step (t = h ... STOP) from libcosim's fixed-step (Jacobi) algorithm."""
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    log_output_level(CosimLogLevel.WARNING)
    execution = CosimExecution.from_step_size(int(round(STEP * 1e9)))
    index, variables = {}, {}
    for name in ORDER:
        index[name] = execution.add_local_slave(CosimLocalSlave(fmu_path=str(fmus[name]), instance_name=name))
        variables[name] = _variables(fmus[name])
        for parameter, value in values[name].items():
            var = variables[name][parameter]
            setter = {"Real": execution.real_initial_value, "Integer": execution.integer_initial_value,
                      "String": execution.string_initial_value}[var.type]
            assert setter(index[name], var.valueReference, value)
    for source, output, sink, input_name in CONNECTIONS:
        execution.connect_real_variables(index[source], variables[source][output].valueReference,
                                         index[sink], variables[sink][input_name].valueReference)
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    columns = _columns_by_component()
    rows = []
    for k in range(N_STEPS):
        assert execution.step(), execution.status()
        row = {}
        for name, names in columns.items():
            refs = [variables[name][n].valueReference for n in names]
            row.update(zip(names, observer.last_real_values(index[name], refs)))
        rows.append([(k + 1) * STEP] + [row[n] for n in SIGNAL_NAMES])
    return as_columns(rows)


def _columns_by_component() -> dict:
    estimator = ("w_hat", "q_hat", "theta_hat", "k_hat", "x_f_hat", "f_hat")
    controller = ("beta", "nu", "solve_time", "nmpc_fallbacks")
    plant = tuple(n for n in SIGNAL_NAMES if n not in estimator + controller)
    return {"plant": plant, "estimator": estimator, "controller": controller}


def _load_tbb() -> None:
    # ecospy's libecosc.so needs libtbb.so.12; the `tbb` wheel puts it in the
    # environment's lib/ without the loader knowing: load it globally first.
    for candidate in (Path(sys.prefix) / "lib" / "libtbb.so.12", Path(sys.base_prefix) / "lib" / "libtbb.so.12"):
        if candidate.exists():
            ctypes.CDLL(str(candidate), mode=ctypes.RTLD_GLOBAL)
            return


def run_ecos(fmus: dict, values: dict) -> dict:
    """Rows after each step (t = h ... STOP) from ecos's fixed-step master."""
    _load_tbb()
    from ecospy import EcosSimulation, EcosSimulationStructure

    structure = EcosSimulationStructure()
    for name in ORDER:
        structure.add_model(name, str(fmus[name]))
    for source, output, sink, input_name in CONNECTIONS:
        structure.make_real_connection(f"{source}::{output}", f"{sink}::{input_name}")
    structure.add_parameter_set("scenario", {f"{c}::{p}": v for c, parameters in values.items()
                                             for p, v in parameters.items()})
    simulation = EcosSimulation(structure=structure, step_size=STEP)
    try:
        assert simulation.init(parameter_set="scenario")
        columns = _columns_by_component()
        rows = []
        for k in range(N_STEPS):
            simulation.step()
            row = {n: simulation.get_real(f"{c}::{n}") for c, names in columns.items() for n in names}
            rows.append([(k + 1) * STEP] + [row[n] for n in SIGNAL_NAMES])
        simulation.terminate()
    finally:
        simulation.free()
        structure.free()
    return as_columns(rows)


@pytest.fixture(scope="module")
def fmpy_runs(built_fmus):
    return {algorithm: run_fmpy_loop(built_fmus, PLANT, ESTIMATOR, CONTROLLER, STOP, STEP, algorithm)
            for algorithm in ("gauss-seidel", "jacobi")}


def _assert_close(a: dict, b: dict, tol: float, skip_first_row_of_a: bool = False):
    for name in SIGNAL_NAMES:
        x = a[name][1:] if skip_first_row_of_a else a[name]
        np.testing.assert_allclose(x, b[name], rtol=0.0, atol=tol, err_msg=name)


def test_fmpy_gauss_seidel_loop_equals_the_monolithic_reference(fmpy_runs):
    reference = run_reference(PLANT, ESTIMATOR, CONTROLLER, STOP, STEP)
    _assert_close(fmpy_runs["gauss-seidel"], reference, 1e-9)


@pytest.mark.slow
def test_libcosim_equals_the_same_jacobi_order_in_fmpy(built_fmus, fmpy_runs):
    _assert_close(fmpy_runs["jacobi"], run_libcosim(built_fmus, VALUES), 1e-9, skip_first_row_of_a=True)


@pytest.mark.slow
def test_ecos_equals_the_same_jacobi_order_in_fmpy(built_fmus, fmpy_runs):
    _assert_close(fmpy_runs["jacobi"], run_ecos(built_fmus, VALUES), 1e-9, skip_first_row_of_a=True)


def test_jacobi_and_gauss_seidel_differ_only_by_the_extra_loop_delay(fmpy_runs):
    gs, jacobi = fmpy_runs["gauss-seidel"], fmpy_runs["jacobi"]
    assert np.abs(jacobi["altitude_error"] - gs["altitude_error"]).max() < 0.2
    assert np.abs(jacobi["beta"] - gs["beta"]).max() < 0.4
    assert abs(jacobi["altitude_error"][-1] - gs["altitude_error"][-1]) < 0.05
    # Both hold the vehicle near the desired altitude at the end of the run.
    assert abs(gs["altitude_error"][-1]) < 0.5 and abs(jacobi["altitude_error"][-1]) < 0.5
