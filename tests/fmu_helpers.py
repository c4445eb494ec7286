"""Driving the project's FMUs from fmpy in tests: one instance wrapper and a Gauss-Seidel loop.

The loop is the master's order of docs/CONTRIBUTING-HELPERS.md (plant, then
estimator, then controller, each reading the newest outputs), written here
with fmpy.fmi2.FMU2Slave so that the FMU tests do not depend on the project
master.
"""

from __future__ import annotations

import shutil

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, fmi2CallbackAllocateMemoryTYPE, \
    fmi2CallbackFreeMemoryTYPE, calloc, free

from auv_cosim.closed_loop import SIGNAL_NAMES, step_count

ESTIMATE_NAMES = ("w_hat", "q_hat", "theta_hat", "k_hat", "x_f_hat")


class FmuInstance:
    """One co-simulation instance of an FMU, initialised with typed parameter values by name."""

    def __init__(self, path, instance_name: str, parameters: dict | None = None, logger=None, initialize=True):
        self.description = read_model_description(str(path))
        self.unzip_dir = extract(str(path))
        self.variables = {v.name: v for v in self.description.modelVariables}
        self.fmu = FMU2Slave(
            guid=self.description.guid,
            unzipDirectory=self.unzip_dir,
            modelIdentifier=self.description.coSimulation.modelIdentifier,
            instanceName=instance_name,
        )
        self.callbacks = None
        if logger is not None:
            # logger(component_environment, instance_name, status, category, message), bytes strings
            self.callbacks = fmi2CallbackFunctions()
            self.callbacks.logger = fmi2CallbackLoggerTYPE(logger)
            self.callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
            self.callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self.fmu.instantiate(loggingOn=logger is not None, callbacks=self.callbacks)
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        for name, value in (parameters or {}).items():
            self.set_parameter(name, value)
        if initialize:
            self.fmu.exitInitializationMode()

    def vr(self, name: str) -> int:
        return self.variables[name].valueReference

    def set_parameter(self, name: str, value) -> None:
        var = self.variables[name]
        if var.type == "Real":
            self.fmu.setReal([var.valueReference], [float(value)])
        elif var.type == "Integer":
            self.fmu.setInteger([var.valueReference], [int(value)])
        else:
            self.fmu.setString([var.valueReference], [str(value)])

    def get(self, *names) -> list[float]:
        return self.fmu.getReal([self.vr(n) for n in names])

    def set(self, **values) -> None:
        self.fmu.setReal([self.vr(n) for n in values], [float(v) for v in values.values()])

    def close(self) -> None:
        try:
            self.fmu.terminate()
        except FMICallException:
            pass  # after fmi2Error only fmi2FreeInstance is allowed
        finally:
            self.fmu.freeInstance()
            shutil.rmtree(self.unzip_dir, ignore_errors=True)


#: The closed loop's connections (source, output, sink, input), docs/CONTRIBUTING-HELPERS.md.
CONNECTIONS = (
    ("plant", "altitude_deviation", "estimator", "altitude_deviation"),
    ("plant", "altitude_deviation", "controller", "altitude_deviation"),
    ("plant", "altitude_valid", "estimator", "altitude_valid"),
    ("plant", "altitude_valid", "controller", "altitude_valid"),
    ("plant", "u", "controller", "u"),
    ("controller", "beta", "plant", "beta"),
    ("controller", "beta", "estimator", "beta"),
    ("controller", "nu", "plant", "nu"),
) + tuple(("estimator", name, "controller", name) for name in ESTIMATE_NAMES)

ORDER = ("plant", "estimator", "controller")
PLANT_OUTPUTS = ("x_c", "z_c", "floor_z", "altitude", "altitude_error", "altitude_deviation", "u", "w", "q",
                 "theta_c", "theta", "theta_star", "f")


def _transfer(instances: dict, sink: str) -> None:
    for source, output, target, name in CONNECTIONS:
        if target == sink:
            instances[sink].set(**{name: instances[source].get(output)[0]})


def record_row(instances: dict, t: float) -> list:
    """One row in ``run_reference`` column order (time first)."""
    row = dict(zip(PLANT_OUTPUTS, instances["plant"].get(*PLANT_OUTPUTS)))
    names = ESTIMATE_NAMES + ("f_hat",)
    row.update(zip(names, instances["estimator"].get(*names)))
    row["beta"], row["nu"], row["solve_time"], row["nmpc_fallbacks"] = instances["controller"].get(
        "beta", "nu", "solve_time", "nmpc_fallbacks")
    return [t] + [row[name] for name in SIGNAL_NAMES]


def as_columns(rows: list) -> dict:
    data = np.array(rows)
    return {name: data[:, i] for i, name in enumerate(("time",) + SIGNAL_NAMES)}


def run_fmpy_loop(fmus: dict, plant_values: dict, estimator_values: dict, controller_values: dict,
                  stop_time: float, step: float, algorithm: str = "gauss-seidel") -> dict:
    """Closed loop of the three FMUs; returns arrays named like ``run_reference``.

    ``gauss-seidel``: the project master's order, each FMU reads the newest
    outputs before its step.  ``jacobi``: every FMU steps with the outputs of
    the previous communication point (what libcosim's fixed-step algorithm
    and ecos do), one extra step of delay per connection.
    """
    values = {"plant": plant_values, "estimator": estimator_values, "controller": controller_values}
    instances = {}
    try:
        for name in ORDER:
            instances[name] = FmuInstance(fmus[name], name, values[name])
        rows = [record_row(instances, 0.0)]
        for k in range(step_count(stop_time, step)):
            t = k * step
            if algorithm == "jacobi":
                for name in ORDER:
                    _transfer(instances, name)
                for name in ORDER:
                    instances[name].fmu.doStep(t, step)
            else:
                for name in ORDER:
                    _transfer(instances, name)
                    instances[name].fmu.doStep(t, step)
            rows.append(record_row(instances, (k + 1) * step))
    finally:
        for instance in instances.values():
            instance.close()
    return as_columns(rows)
