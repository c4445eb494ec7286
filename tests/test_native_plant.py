"""The native C plant.fmu (FMI 2.0) and plant_fmi3.fmu (FMI 3.0) against the Python library's Plant.

* They pass fmpy's validation, export only FMI functions, need no Python and allocate nothing but
  the instance (FMI 2.0: the host's allocateMemory; FMI 3.0: calloc in fmi3Instantiate).
* They have the pythonfmu plant.fmu's interface (names, value references, types, units, starts).
* Driven with the same beta/nu sequence as ``auv_cosim.parameters.make_plant(params)`` they give the
  same outputs: every floor kind (line, parabola, sinusoid, a CSV file, the random floor), the
  equation switches, a jittered step and steps of any length, theta_c0 / altitude_offset, a coupled
  inertia matrix, the sample-rate and range faults, outliers and dropouts (the fault generator is
  numpy's PCG64 bit for bit), and measurement noise (normal deviates equal to ~1e-14).
* In the closed loop (``run_ssp(..., replace={"plant": native})``) every deterministic scenario
  equals the pythonfmu plant's run within 1e-9 m (collisions at the same time).
* Noise, faults and the random floor also pass statistics tests (mean and spread of the noise,
  dropout and outlier rates, the floor's RMS height and wavenumber band).
* The CSV floor: a lookup is O(log N) (100,000 points cost about what 100 do), the file errors
  give read_floor_csv's messages, a file beyond the table's capacity is refused naming the limit,
  and a restored FMU state of another csv_path is refused at doStep.
* FMU state: restore and serialisation give the same steps bit for bit (generators included).
"""

from __future__ import annotations

import math
import os
import platform
import re
import shutil
import subprocess
import sys
import time
import zipfile
from ctypes import byref
from pathlib import Path

import numpy as np
import pytest
from fmpy import calloc, extract, free, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE, fmi2CallbackFunctions,
                       fmi2CallbackLoggerTYPE)
from fmpy.fmi3 import FMU3Slave
from fmpy.logging import addLoggerProxy

from auv_cosim.parameters import SCHEMAS, make_plant
from auv_cosim.seabed import read_floor_csv
from native_helpers import linux_binary, rows_or_collision, scalar_variables

BIN = Path(sys.executable).parent
OUTPUTS = ("altitude_deviation", "altitude", "altitude_error", "u", "w", "q", "x_c", "z_c", "theta_c", "theta",
           "theta_star", "f", "floor_z", "altitude_valid")
#: outputs compared absolutely (m): positions and altitudes; the others relative to their scale
POSITIONS = ("altitude_deviation", "altitude", "altitude_error", "x_c", "z_c", "floor_z")
ERROR = 3
SPLINE_CAPACITY = 131072  # AUV_SPLINE_CAPACITY of fmus/common/native/auv_seabed.h


def reference_outputs(plant) -> list[float]:
    """The pythonfmu plant's outputs (fmus/plant/auv_plant_fmu.py, outputs_of) of a library Plant."""
    return [plant.altitude_deviation, plant.altitude, plant.altitude - plant.config.y_d, plant.u, plant.w, plant.q,
            plant.x_c, plant.z_c, plant.theta_c, plant.theta, plant.theta_star, plant.f, plant.floor_z,
            plant.altitude_valid]


class NativePlant:
    """One instance of a native plant FMU through fmpy, parameters by name, with the messages it logged."""

    def __init__(self, path: Path, name: str = "plant"):
        self.description = read_model_description(str(path))
        self.vr = {v.name: v.valueReference for v in self.description.modelVariables}
        self.fmi3 = self.description.fmiVersion.startswith("3")
        self.unzipdir = extract(str(path))
        self.messages: list[tuple[int, str]] = []
        cls = FMU3Slave if self.fmi3 else FMU2Slave
        self.fmu = cls(guid=self.description.guid, unzipDirectory=self.unzipdir,
                       modelIdentifier=self.description.coSimulation.modelIdentifier, instanceName=name)
        if self.fmi3:
            def log3(_env, status, _category, message):
                self.messages.append((status, message.decode()))

            self._log3 = log3
            self.fmu.instantiate(logMessage=self._log3)
        else:
            def log2(_env, _name, status, _category, message):
                self.messages.append((status, message.decode()))

            self.callbacks = fmi2CallbackFunctions()
            self.callbacks.logger = fmi2CallbackLoggerTYPE(log2)
            self.callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
            self.callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
            addLoggerProxy(byref(self.callbacks))
            self.fmu.instantiate(callbacks=self.callbacks)
        self.time = 0.0
        self.out_vrs = [self.vr[n] for n in OUTPUTS]
        self.in_vrs = [self.vr["beta"], self.vr["nu"]]

    def enter(self, parameters: dict):
        if self.fmi3:
            self.fmu.enterInitializationMode(startTime=0.0)
        else:
            self.fmu.setupExperiment(startTime=0.0)
            self.fmu.enterInitializationMode()
        for key, value in parameters.items():
            self.set(key, value)

    def start(self, parameters: dict) -> "NativePlant":
        self.enter(parameters)
        self.fmu.exitInitializationMode()
        return self

    def set(self, name, value):
        vr = [self.vr[name]]
        if isinstance(value, str):
            self.fmu.setString(vr, [value])
        elif isinstance(value, int):
            (self.fmu.setInt32 if self.fmi3 else self.fmu.setInteger)(vr, [value])
        else:
            (self.fmu.setFloat64 if self.fmi3 else self.fmu.setReal)(vr, [float(value)])

    def outputs(self) -> list[float]:
        return list((self.fmu.getFloat64 if self.fmi3 else self.fmu.getReal)(self.out_vrs))

    def step(self, h: float, beta: float, nu: float) -> list[float]:
        (self.fmu.setFloat64 if self.fmi3 else self.fmu.setReal)(self.in_vrs, [beta, nu])
        self.fmu.doStep(self.time, h)
        self.time += h
        return self.outputs()

    def status(self, function, *args) -> int:
        try:
            function(*args)
        except FMICallException as exc:
            return exc.status
        return 0

    def last_error(self) -> str:
        errors = [text for status, text in self.messages if status == ERROR]
        assert errors, self.messages
        return errors[-1]

    def close(self):
        self.status(self.fmu.freeInstance)
        shutil.rmtree(self.unzipdir, ignore_errors=True)


def inputs(steps: int, jitter: float, seed: int, long_steps: bool = False):
    """(h, beta, nu) per step: a slow wing manoeuvre with noise and a varying propeller rate around the trim."""
    rng = np.random.default_rng(seed)
    for k in range(steps):
        h = 0.05 * (1.0 + jitter * rng.uniform(-1.0, 1.0))
        if long_steps and k % 37 == 5:
            h = float(rng.choice([7.3, 0.0031, 1.2345, 0.05 * 3]))
        beta = 0.25 * math.sin(0.05 * k) + float(rng.normal(0.0, 0.03))
        nu = 5.45 + 0.4 * math.sin(0.03 * k)
        yield h, beta, nu


def differences(path: Path, parameters: dict, steps: int = 400, jitter: float = 0.0, seed: int = 1,
                long_steps: bool = False) -> dict:
    """The worst difference of each output between the native FMU and make_plant over a run: absolute (m) for
    POSITIONS, relative to max(1, |value|) for the others; the initial outputs included."""
    native = NativePlant(path).start(parameters)
    reference = make_plant(parameters)
    worst = dict.fromkeys(OUTPUTS, 0.0)

    def compare(a, b):
        for name, x, y in zip(OUTPUTS, a, b):
            assert math.isfinite(x) and math.isfinite(y), (name, x, y)
            d = abs(x - y) if name in POSITIONS else abs(x - y) / max(1.0, abs(y))
            worst[name] = max(worst[name], d)

    try:
        compare(native.outputs(), reference_outputs(reference))
        for h, beta, nu in inputs(steps, jitter, seed, long_steps):
            got = native.step(h, beta, nu)
            reference.step(h, beta, nu)
            compare(got, reference_outputs(reference))
    finally:
        native.close()
    return worst


def write_floor(path: Path, n: int, seed: int = 4, spacing=(0.5, 30.0), roughness: float = 0.3) -> Path:
    """A CSV floor of n points (irregular spacing: the tridiagonal solve pivots) with a header row."""
    rng = np.random.default_rng(seed)
    x = np.cumsum(rng.uniform(*spacing, n)) - 0.2 * spacing[1] * n
    z = -0.1 * x + 5.0 * np.sin(x / 40.0) + rng.normal(0.0, roughness, n)
    with open(path, "w") as handle:
        handle.write("x,z\n")
        handle.writelines(f"{float(a)!r},{float(b)!r}\n" for a, b in zip(x, z))
    return path


@pytest.fixture(scope="module")
def floor_csv(tmp_path_factory):
    return write_floor(tmp_path_factory.mktemp("floor") / "floor.csv", 200)


SWITCHES = {"coriolis_sign": -1.0, "crossflow_abs": 0.0, "propeller_pitch_moment": 0.0}
#: The deterministic cases of the equality test: floor kinds, switches, initial conditions, the deterministic faults.
CASES = {
    "line": {},
    "parabola": {"seabed_kind": "parabola"},
    "sinusoid": {"seabed_kind": "sinusoid"},
    "random": {"seabed_kind": "random", "rough_seed": 7, "rough_rms": 1.5},
    "csv": {"seabed_kind": "csv"},
    "switches_sinusoid": {**SWITCHES, "seabed_kind": "sinusoid"},
    # the printed wing moment multiplies M_w by q_d: unstable with the default wing arm, so with a short one
    "wing_moment_printed": {"wing_moment_printed": 1.0, "d_aw": -0.05, "seabed_kind": "parabola"},
    "theta_c0_offset_parabola": {"theta_c0": 0.1, "altitude_offset": -3.0, "seabed_kind": "parabola"},
    "offset_sinusoid_3ms": {"altitude_offset": 4.0, "u0": 3.0, "seabed_kind": "sinusoid", "amplitude": 5.0},
    "coupled_inertia": {"x_g": 0.05, "z_g": 0.02, "X_wdot": -10.0, "Z_qdot": -5.0, "seabed_kind": "sinusoid"},
    "internal_step_small": {"internal_step": 0.01, "seabed_kind": "random"},
    "sample_rate_and_range": {"altimeter_sample_period": 0.12, "max_range": 10.5},
    "scheduled_dropout": {"dropout_start": 2.0, "dropout_duration": 3.0, "altimeter_sample_period": 0.2},
    "outliers": {"outlier_probability": 0.05, "outlier_magnitude": 4.0, "fault_seed": 2},
    "random_dropouts": {"dropout_rate": 0.3, "dropout_mean_duration": 1.0, "fault_seed": 5},
}


def _case(name: str, floor_csv: Path) -> dict:
    parameters = dict(CASES[name])
    if parameters.get("seabed_kind") == "csv":
        parameters["csv_path"] = str(floor_csv)
    return parameters


def _assert_equal(worst: dict, name: str):
    for output, d in worst.items():
        limit = 1e-9 if output in POSITIONS else 1e-12
        assert d <= limit, (name, output, d)


@pytest.mark.parametrize("name", sorted(CASES))
def test_outputs_equal_the_library(native_fmus, floor_csv, name):
    worst = differences(native_fmus["plant"], _case(name, floor_csv), steps=400)
    _assert_equal(worst, name)
    # every case so far is bit for bit the library's (RK4, geometry, Brent placement, PCG64 draws)
    assert max(worst.values()) == 0.0, (name, {k: v for k, v in worst.items() if v})


@pytest.mark.parametrize("name", ["line", "csv", "random", "switches_sinusoid", "outliers"])
def test_jittered_and_long_steps_equal_the_library(native_fmus, floor_csv, name):
    for key in ("plant", "plant_fmi3"):
        worst = differences(native_fmus[key], _case(name, floor_csv), steps=250, jitter=0.3, seed=3, long_steps=True)
        _assert_equal(worst, (key, name))
        assert max(worst.values()) == 0.0, (key, name, {k: v for k, v in worst.items() if v})


def test_noise_equals_the_library_to_rounding(native_fmus):
    # the normal deviates come from the same PCG64 draws through the same ziggurat; its tables are computed
    # in double precision at instantiation, so a deviate agrees with numpy's to ~1e-14 relative
    for key in ("plant", "plant_fmi3"):
        worst = differences(native_fmus[key], {"noise_std": 0.1, "seed": 3, "altimeter_sample_period": 0.1,
                                               "outlier_probability": 0.02, "dropout_rate": 0.1}, steps=600)
        assert worst["altitude_deviation"] < 1e-13, worst
        assert all(v == 0.0 for k, v in worst.items() if k != "altitude_deviation"), worst


def test_initial_outputs_in_initialization_mode(native_fmus):
    """Outputs are calculated from the parameters set so far (no file is read before exitInitializationMode)."""
    parameters = {"seabed_kind": "sinusoid", "altitude_offset": 2.0, "theta_c0": -0.05}
    native = NativePlant(native_fmus["plant"])
    try:
        native.enter(parameters)
        got = native.outputs()
        expected = reference_outputs(make_plant(parameters))
        assert got == expected
        native.fmu.exitInitializationMode()
        assert native.outputs() == expected
    finally:
        native.close()


# ---- the closed loop -------------------------------------------------------------------------------------

def _random_parts(plant_parameters: dict) -> list[str]:
    """What draws random numbers in a scenario's plant: noise and the random faults."""
    return [k for k in ("noise_std", "dropout_rate", "outlier_probability")
            if float(plant_parameters.get(k, 0.0)) > 0.0]




def _scenario_parameters():
    from auv_cosim.scenarios import load_scenarios

    return {name: values["plant"] for name, (_description, values) in load_scenarios().items()}


#: Each floor kind, the saturation, the offset start, a collision, FW-LQG, the EKF and the halved coefficients:
#: the native plant alone in the loop.  Every scenario with every component native: tests/test_native_system.py.
PLANT_SCENARIOS = ("fig03", "fig07", "fig08", "fig09", "fig25", "fig29", "fig32", "fig33", "fw_line", "fw_sinusoid")


@pytest.mark.slow
def test_deterministic_scenarios_with_the_native_plant_equal_pythonfmu(native_fmus, system_ssp, tmp_path):
    from orchestrator.master import ExtractedFmus

    extracted = ExtractedFmus(keep_loaded=True)
    worst = {}
    scenarios = _scenario_parameters()
    deterministic = sorted(name for name, p in scenarios.items() if not _random_parts(p) and name in PLANT_SCENARIOS)
    for name in deterministic:
        python, stop_p = rows_or_collision(system_ssp, name, None, extracted, tmp_path / f"{name}_py.csv")
        native, stop_c = rows_or_collision(system_ssp, name, {"plant": str(native_fmus["plant"])}, extracted,
                                           tmp_path / f"{name}_c.csv")
        assert stop_p == stop_c, name  # the same collision at the same time and place, or none
        assert len(python) == len(native) > 1, name
        np.testing.assert_array_equal(python["time"], native["time"])
        worst[name] = float(np.max(np.abs(python["altitude"] - native["altitude"])))
        assert worst[name] < 1e-9, (name, worst[name])
        for column in python.columns:
            assert np.max(np.abs(python[column] - native[column])) < 1e-9, (name, column)
    assert len(worst) == len(PLANT_SCENARIOS), sorted(worst)
    print("worst altitude difference per scenario:", worst)


@pytest.mark.slow
def test_random_scenarios_with_the_native_plant_follow_pythonfmu(native_fmus, system_ssp, tmp_path):
    """The scenarios with noise or random faults: the same draws (PCG64), noise equal to rounding."""
    from orchestrator.master import ExtractedFmus

    extracted = ExtractedFmus(keep_loaded=True)
    scenarios = _scenario_parameters()
    for name in sorted(name for name, p in scenarios.items() if _random_parts(p)):
        python, stop_p = rows_or_collision(system_ssp, name, None, extracted, tmp_path / f"{name}_py.csv")
        native, stop_c = rows_or_collision(system_ssp, name, {"plant": str(native_fmus["plant"])}, extracted,
                                           tmp_path / f"{name}_c.csv")
        assert stop_p == stop_c, name
        assert len(python) == len(native) > 1, name
        worst = {column: float(np.max(np.abs(python[column] - native[column]))) for column in python.columns}
        print(name, "worst differences:", {k: v for k, v in worst.items() if v})
        assert worst["altitude"] < 1e-9 and worst["altitude_deviation"] < 1e-9, (name, worst)


# ---- statistics of the random parts ----------------------------------------------------------------------

def _run(path: Path, parameters: dict, steps: int, h: float = 0.05):
    """Outputs (steps x outputs) of a straight run at the trim rate, wings level."""
    native = NativePlant(path).start(parameters)
    try:
        nu = 5.451958427559095
        return np.array([native.step(h, 0.0, nu) for _ in range(steps)])
    finally:
        native.close()


def test_noise_statistics(native_fmus):
    std, n = 0.2, 20000
    rows = _run(native_fmus["plant"], {"noise_std": std, "seed": 11, "seabed_kind": "parabola", "curvature": 0.0},
                n)
    noise = rows[:, OUTPUTS.index("altitude_deviation")] - rows[:, OUTPUTS.index("altitude_error")]
    assert np.all(rows[:, OUTPUTS.index("altitude_valid")] == 1.0)
    assert abs(noise.mean()) < 4.0 * std / math.sqrt(n), noise.mean()
    assert abs(noise.std() / std - 1.0) < 4.0 / math.sqrt(2.0 * n), noise.std()
    # normal tails: 4.55 % beyond 2 sigma, 0.27 % beyond 3 sigma
    assert abs(np.mean(np.abs(noise) > 2 * std) - 0.0455) < 4.0 * math.sqrt(0.0455 / n)
    assert abs(np.mean(np.abs(noise) > 3 * std) - 0.0027) < 4.0 * math.sqrt(0.0027 / n)
    # a different seed, a different sequence
    other = _run(native_fmus["plant"], {"noise_std": std, "seed": 12, "seabed_kind": "parabola", "curvature": 0.0},
                 200)
    assert not np.array_equal(other[:, 0], rows[:200, 0])


def test_dropout_and_outlier_rates(native_fmus):
    n, h = 40000, 0.05
    rate, mean = 0.2, 1.0
    rows = _run(native_fmus["plant"], {"dropout_rate": rate, "dropout_mean_duration": mean, "fault_seed": 3,
                                       "seabed_kind": "parabola", "curvature": 0.0}, n, h)
    valid = rows[:, OUTPUTS.index("altitude_valid")] == 1.0
    # alternating renewal: up periods of mean 1/rate (onsets tested per step), dropouts of mean duration `mean`
    # ending at the first communication point after their end (+h/2 on average)
    onsets = np.flatnonzero(valid[:-1] & ~valid[1:])
    durations = np.diff(np.flatnonzero(np.diff(valid.astype(int)) != 0))[::2] if len(onsets) else []
    up_time = valid.sum() * h
    assert len(onsets) > 200
    assert abs(len(onsets) / up_time / rate - 1.0) < 4.0 / math.sqrt(len(onsets)), len(onsets) / up_time
    down = (~valid).sum() * h / len(onsets)
    assert abs(down / (mean + h / 2) - 1.0) < 4.0 / math.sqrt(len(onsets)), down
    assert len(durations) > 0
    p, magnitude = 0.05, 4.0
    rows = _run(native_fmus["plant"], {"outlier_probability": p, "outlier_magnitude": magnitude, "fault_seed": 9,
                                       "seabed_kind": "parabola", "curvature": 0.0}, n, h)
    error = rows[:, OUTPUTS.index("altitude_deviation")] - rows[:, OUTPUTS.index("altitude_error")]
    spikes = np.abs(np.abs(error) - magnitude) < 1e-9
    assert np.all(spikes | (np.abs(error) < 1e-9))
    assert abs(spikes.mean() - p) < 4.0 * math.sqrt(p * (1 - p) / n), spikes.mean()
    assert abs(np.mean(error[spikes] > 0) - 0.5) < 4.0 * math.sqrt(0.25 / spikes.sum())


def test_random_floor_rms_and_wavenumber_band(native_fmus):
    """The floor under the vehicle over 3 km of bottom following (the library's LQG/LTR controller in the loop)."""
    from auv_cosim.parameters import make_controller

    rms, wavelength = 1.5, 40.0
    parameters = {"seabed_kind": "random", "rough_rms": rms, "rough_wavelength": wavelength, "rough_seed": 21,
                  "mean_slope": 0.0, "z0": 3.0}
    native = NativePlant(native_fmus["plant"]).start(parameters)
    controller = make_controller({"output_feedback": 1})
    rows = []
    try:
        out = native.outputs()
        for _ in range(30000):  # 1500 s at 2 m/s
            beta, nu = controller.step(0.05, out[OUTPUTS.index("u")], y=out[0], valid=out[-1] >= 0.5)
            out = native.step(0.05, beta, nu)
            rows.append(out)
    finally:
        native.close()
    rows = np.array(rows)
    assert rows[:, OUTPUTS.index("altitude")].min() > 0.0
    x, z = rows[:, OUTPUTS.index("x_c")], rows[:, OUTPUTS.index("floor_z")] - 3.0
    assert x[-1] - x[0] > 2500.0
    grid = np.linspace(x[0], x[-1], 2 ** 15)
    height = np.interp(grid, x, z)
    assert abs(np.sqrt(np.mean(height ** 2)) / rms - 1.0) < 0.1
    spectrum = np.abs(np.fft.rfft(height - height.mean())) ** 2
    k = 2.0 * np.pi * np.fft.rfftfreq(len(grid), grid[1] - grid[0])
    k_max = 2.0 * np.pi / wavelength
    band = (k >= 0.9 * k_max / 8.0) & (k <= 1.1 * k_max)
    assert spectrum[band].sum() / spectrum.sum() > 0.95
    # and it is the library's floor: the same seed gives the same heights
    reference = make_plant(parameters).profile
    assert all(reference.z(a) - 3.0 == b for a, b in zip(x[::997], z[::997]))


# ---- the CSV floor ---------------------------------------------------------------------------------------

def _time_per_step(path: Path, parameters: dict, steps: int = 1500) -> float:
    native = NativePlant(path).start(parameters)
    try:
        best = math.inf
        for _ in range(3):
            t0 = time.perf_counter()
            for _ in range(steps // 3):
                native.step(0.05, 0.02, 5.45)
            best = min(best, (time.perf_counter() - t0) / (steps // 3))
        return best
    finally:
        native.close()


def test_a_csv_lookup_is_logarithmic(native_fmus, tmp_path):
    # the same smooth floor through 100 and through 100,000 points (the geometry does the same work on both)
    small = write_floor(tmp_path / "small.csv", 100, spacing=(20.0, 40.0), roughness=0.0)
    large = write_floor(tmp_path / "large.csv", 100_000, spacing=(0.02, 0.04), roughness=0.0)
    times = {}
    for name, path in (("small", small), ("large", large)):
        times[name] = _time_per_step(native_fmus["plant"], {"seabed_kind": "csv", "csv_path": str(path)})
    ratio = times["large"] / times["small"]
    print(f"per step: 100 points {times['small'] * 1e6:.1f} us, 100,000 points {times['large'] * 1e6:.1f} us, "
          f"ratio {ratio:.2f}")
    assert ratio < 3.0, times


def test_the_largest_floor_and_one_point_more(native_fmus, tmp_path):
    path = tmp_path / "capacity.csv"
    x = np.arange(SPLINE_CAPACITY) * 0.5 - 1000.0
    with open(path, "w") as handle:
        handle.writelines(f"{a!r},{-0.05 * a!r}\n" for a in x.tolist())
    native = NativePlant(native_fmus["plant"])
    try:
        native.start({"seabed_kind": "csv", "csv_path": str(path)})
        native.step(0.05, 0.0, 5.45)
    finally:
        native.close()
    with open(path, "a") as handle:
        handle.write(f"{float(x[-1]) + 0.5!r},0.0\n")
    native = NativePlant(native_fmus["plant"])
    try:
        native.enter({"seabed_kind": "csv", "csv_path": str(path)})
        assert native.status(native.fmu.exitInitializationMode) == ERROR
        message = native.last_error()
        assert f"has {SPLINE_CAPACITY + 1} points; the native plant holds at most {SPLINE_CAPACITY}" in message
        assert repr(str(path)) in message
    finally:
        native.close()


BAD_FILES = {
    "empty": b"",
    "comments_only": b"# nothing\n\n   \n",
    "header_only": b"x,z\n",
    "three_points": b"x,z\n0,1\n1,2\n2,3\n",
    "three_columns": b"x,z\n0,1\n1,2\n2,3\n3,4,5\n",
    "one_column": b"x,z\n0,1\n1,2\n2,3\n3\n",
    "not_numbers": b"x,z\n0,1\n1,2\n2,3\nfoo,4\n",
    "not_numbers_quoted": b'x,z\n0,1\n1,2\n2,3\n"3 ",\'4\'\n',
    "not_finite": b"x,z\n0,1\n1,2\n2,3\n1e400,4\n",
    "nan": b"x,z\n0,1\n1,2\n2,3\n5,nan\n",
    "not_increasing": b"x,z\n0,1\n1,2\n2,3\n2.0,4\n",
    "decreasing_crlf": b"x,z\r\n0,1\r\n1,2\r\n0.5,3\r\n",
    "bad_utf8": b"x,z\n0,1\n1,2\n2,3\n\xff,4\n",
    "bad_continuation": b"x,z\n0,1\n1,2\n2,3\n\xe2\x28\xa1\n",
    "truncated_utf8": b"x,z\n0,1\n1,2\n2,3\n3,4\n\xe2\x82",
    "bad_utf8_late": b"0,1\n" * 3000 + b"\xff",
    "field_limit": b"x,z\n0,1\n1,2\n" + b'"' + b"a" * 140000 + b'"\n',
    "unclosed_quote": b'x,z\n0,1\n1,2\n2,3\n"3,4',
    "nul": b"x,z\n0,1\n1,2\n2,3\n3,4\x00\n",
    "second_header": b"x,z\n0,1\nx,z\n",
    "underscore": b"x,z\n0,1\n1,2\n2,3\n1__0,4\n",
    "tab_and_cr": b"x,z\r0,1\r1,\t2\r2,3\r3,4,\r",
    "multiline_quoted_row": b'x,z\n"0\n",1\n1,2\n2,3\n3,4\n5,4,3\n',
    "doubled_quotes": b'x,z\n0,1\n1,2\n2,3\n"3""",4\n',
}

GOOD_FILES = {
    "header_quotes_blanks": b'# floor\n"x","z"\n\n0,1\n 1.5 , 2 \n"2","3"\n1_0,4e0\n',
    "no_header_cr_lf_mixed": b"-5,1\r\n1.,2\r3,-.5\n4,+1E1",
    "comments_between": b"0,0\n#,skip\n1,1\n  # also\n2,0\n3,1\n",
    "non_ascii_header": "x (m),z (m) — positive down\n0,0\n1,1\n2,0\n3,1\n".encode(),
    "plain_numbers": b"0,0\n1,1\n2,0\n3,1\n",
    "unicode_spaces": "x,z\n0,0\n\u00a01.5\u2003, 1\n\u30002,0\x1c\n3,1\n".encode(),
    "bom_drops_the_first_row": b"\xef\xbb\xbf0,1\n1,2\n2,3\n3,4\n4,5\n",
    "multiline_quoted_cell": b'x,z\n"0\n",1\n1,2\n2,3\n3,4\n',
}


def _library_message(path: str) -> str:
    try:
        make_plant({"seabed_kind": "csv", "csv_path": path})
    except ValueError as exc:
        return str(exc)
    raise AssertionError(f"the library accepts {path}")


@pytest.mark.parametrize("key", ["plant", "plant_fmi3"])
def test_csv_file_errors_have_the_library_messages(native_fmus, tmp_path, key):
    cases = {name: tmp_path / f"{name}.csv" for name in BAD_FILES}
    for name, path in cases.items():
        path.write_bytes(BAD_FILES[name])
    cases["missing_path"] = ""
    cases["nonexistent"] = tmp_path / "nowhere.csv"
    cases["directory"] = tmp_path
    unreadable = tmp_path / "unreadable.csv"
    unreadable.write_bytes(b"0,0\n1,1\n2,0\n3,1\n")
    unreadable.chmod(0)
    if os.geteuid() != 0:
        cases["unreadable"] = unreadable
    for name, path in cases.items():
        expected = _library_message(str(path))
        native = NativePlant(native_fmus[key])
        try:
            native.enter({"seabed_kind": "csv", "csv_path": str(path)})
            assert native.status(native.fmu.exitInitializationMode) == ERROR, name
            assert native.last_error() == f"plant: invalid parameter: {expected}", name
            # doStep after the refusal is refused too
            assert native.status(native.fmu.doStep, 0.0, 0.05) == ERROR
        finally:
            native.close()


def test_csv_files_the_library_reads_give_its_floor(native_fmus, tmp_path):
    for name, data in GOOD_FILES.items():
        path = tmp_path / f"{name}.csv"
        path.write_bytes(data)
        read_floor_csv(str(path))  # the library reads it
        worst = differences(native_fmus["plant"], {"seabed_kind": "csv", "csv_path": str(path), "y_d": 3.0},
                            steps=60)
        assert max(worst.values()) == 0.0, (name, worst)


def test_parameter_errors_have_the_library_messages(native_fmus):
    cases = [{"u0": 0.0}, {"y_d": -1.0}, {"internal_step": 0.0}, {"noise_std": -0.1}, {"seed": -2},
             {"rough_seed": -1}, {"theta_c0": math.inf}, {"altimeter_sample_period": -1.0},
             {"dropout_mean_duration": 0.0}, {"outlier_probability": 1.5}, {"fault_seed": -1},
             {"m": -800.0}, {"rho": 0.0}, {"C_xu": math.nan}, {"coriolis_sign": 0.5}, {"crossflow_abs": 2.0},
             {"seabed_kind": "moon"}, {"slope": 2.0}, {"seabed_kind": "parabola", "length_scale": 0.0},
             {"seabed_kind": "sinusoid", "period": -1.0}, {"seabed_kind": "sinusoid", "mean_slope": 1.6},
             {"seabed_kind": "random", "rough_rms": -1.0}, {"seabed_kind": "random", "rough_wavelength": 0.0},
             {"y_d": 1e7}]
    for parameters in cases:
        try:
            make_plant(parameters)
        except ValueError as exc:
            expected = str(exc)
        else:
            raise AssertionError(parameters)
        native = NativePlant(native_fmus["plant"])
        try:
            native.enter(parameters)
            assert native.status(native.fmu.exitInitializationMode) == ERROR, parameters
            assert native.last_error() == f"plant: invalid parameter: {expected}", parameters
        finally:
            native.close()


# ---- FMU state -------------------------------------------------------------------------------------------

NOISY = {"noise_std": 0.1, "seed": 5, "dropout_rate": 0.5, "outlier_probability": 0.1, "fault_seed": 4,
         "altimeter_sample_period": 0.1, "seabed_kind": "random"}


@pytest.mark.parametrize("key", ["plant", "plant_fmi3"])
def test_fmu_state_restores_everything(native_fmus, key):
    native = NativePlant(native_fmus[key]).start(NOISY)
    try:
        steps = list(inputs(120, 0.2, 8))
        for h, beta, nu in steps[:40]:
            native.step(h, beta, nu)
        state = native.fmu.getFMUState()
        t = native.time
        first = [native.step(h, beta, nu) for h, beta, nu in steps[40:]]
        native.fmu.setFMUState(state)
        native.time = t
        again = [native.step(h, beta, nu) for h, beta, nu in steps[40:]]
        assert again == first
        data = native.fmu.serializeFMUState(state)
        native.fmu.freeFMUState(state)
        restored = native.fmu.deserializeFMUState(data)
        native.fmu.setFMUState(restored)
        native.time = t
        assert [native.step(h, beta, nu) for h, beta, nu in steps[40:]] == first
        assert native.fmu.serializeFMUState(restored) == data
        # garbage in the payload is refused (the hidden state fails its checks)
        corrupt = data[:96] + b"\xff" * (len(data) - 96)
        assert native.status(native.fmu.deserializeFMUState, corrupt) == ERROR
        native.fmu.freeFMUState(restored)
    finally:
        native.close()


def test_a_state_of_another_csv_path_is_refused_at_do_step(native_fmus, tmp_path):
    a = write_floor(tmp_path / "a.csv", 80, seed=1)
    b = write_floor(tmp_path / "b.csv", 80, seed=2)
    first = NativePlant(native_fmus["plant"]).start({"seabed_kind": "csv", "csv_path": str(a)})
    second = NativePlant(native_fmus["plant"]).start({"seabed_kind": "csv", "csv_path": str(b)})
    third = NativePlant(native_fmus["plant"]).start({"seabed_kind": "csv", "csv_path": str(a)})
    try:
        for _ in range(10):
            first.step(0.05, 0.01, 5.45)
        data = first.fmu.serializeFMUState(first.fmu.getFMUState())
        expected = first.step(0.05, 0.01, 5.45)
        # the same floor in another instance: restored and continued identically
        third.fmu.setFMUState(third.fmu.deserializeFMUState(data))
        third.time = 0.5
        assert third.step(0.05, 0.01, 5.45) == expected
        # another floor: refused at doStep, asking for a re-initialisation
        second.fmu.setFMUState(second.fmu.deserializeFMUState(data))
        assert second.status(second.fmu.doStep, 0.5, 0.05) == ERROR
        # (fmpy's FMI 2.0 logger proxy is one per process: the message may reach the last instance's logger)
        message = [text for n in (first, second, third) for status, text in n.messages if status == ERROR][-1]
        assert "re-initialise" in message and str(a) in message and str(b) in message, message
    finally:
        for native in (first, second, third):
            native.close()


# ---- the archive, the interface, the real-time rules ------------------------------------------------------

def test_fmpy_validate_reports_no_problems(native_fmus):
    for key in ("plant", "plant_fmi3"):
        done = subprocess.run([str(BIN / "fmpy"), "validate", str(native_fmus[key])], capture_output=True,
                              text=True, timeout=120)
        assert done.returncode == 0 and "No problems found." in done.stdout, (key, done.stdout, done.stderr)




def test_interface_equals_the_pythonfmu_plant(native_fmus, built_fmus):
    native = scalar_variables(native_fmus["plant"])
    python = scalar_variables(built_fmus["plant"])
    assert list(native) == list(python)
    for name, (vr, tag, causality, variability, unit, start, description) in python.items():
        n_vr, n_tag, n_causality, n_variability, n_unit, n_start, n_description = native[name]
        assert (n_vr, n_tag, n_causality, n_variability, n_unit) == (vr, tag, causality, variability, unit), name
        if causality in ("parameter", "input") and name != "nu":  # nu: see the next test
            if tag == "Real":
                assert float(n_start) == pytest.approx(float(start), rel=1e-15), name
            else:
                assert n_start == start, name
        if causality == "output":
            assert n_start is None
        if name != "fmi_status":
            assert n_description == description, name
    assert {name for name, *_ in SCHEMAS["plant"]} <= set(native)
    fmi3 = {v.name: v for v in read_model_description(str(native_fmus["plant_fmi3"])).modelVariables}
    fmi2 = {v.name: v for v in read_model_description(str(native_fmus["plant"])).modelVariables}
    assert set(fmi3) - set(fmi2) == {"time"}
    for name, v in fmi2.items():
        assert (fmi3[name].valueReference, fmi3[name].causality, fmi3[name].unit) == (v.valueReference, v.causality,
                                                                                      v.unit), name


def test_the_nu_start_is_the_pythonfmu_plants(native_fmus, built_fmus):
    native = scalar_variables(native_fmus["plant"])
    python = scalar_variables(built_fmus["plant"])
    assert float(native["nu"][5]) == pytest.approx(float(python["nu"][5]), rel=1e-15)




@pytest.mark.skipif(shutil.which("nm") is None or shutil.which("ldd") is None, reason="binutils missing")
def test_binaries_export_only_fmi_functions_and_allocate_only_the_instance(native_fmus, tmp_path):
    for key, prefix in (("plant", "fmi2"), ("plant_fmi3", "fmi3")):
        binary = linux_binary(native_fmus[key], tmp_path / key)
        defined = subprocess.run(["nm", "-D", "--defined-only", str(binary)], capture_output=True, text=True,
                                 check=True).stdout.split()
        exported = {s for s in defined if re.match(r"^[A-Za-z_]\w*$", s) and s not in ("T", "D", "B", "R")}
        functions = {s for s in exported if not s.startswith("_")}
        assert functions and all(s.startswith(prefix) for s in functions), sorted(functions)
        undefined = subprocess.run(["nm", "-D", "--undefined-only", str(binary)], capture_output=True, text=True,
                                   check=True).stdout
        names = set(re.findall(r"\b(\w+)@", undefined)) | {line.split()[-1] for line in undefined.splitlines()}
        assert not names & {"malloc", "realloc", "aligned_alloc", "posix_memalign"}, sorted(names)
        # FMI 2.0: the host's allocateMemory only; FMI 3.0: calloc in fmi3Instantiate
        assert ("calloc" in names) == (key == "plant_fmi3"), sorted(names)
        assert "Py" not in undefined
        libraries = subprocess.run(["ldd", str(binary)], capture_output=True, text=True, check=True).stdout
        linked = {line.split()[0] for line in libraries.splitlines() if "=>" in line}
        assert linked <= {"libm.so.6", "libc.so.6"}, linked


def test_archives_carry_their_sources_and_a_windowslinux_binary(native_fmus):
    for key in ("plant", "plant_fmi3"):
        with zipfile.ZipFile(native_fmus[key]) as zf:
            names = set(zf.namelist())
        for source in ("model.c", "config.h", "variables.h", "auv_seabed.c", "auv_altimeter.c", "auv_random.c",
                       "auv_faults.c", "auv_dynamics.c", "auv_text.c"):
            assert f"sources/{source}" in names, (key, source)
        if shutil.which("x86_64-w64-mingw32-gcc"):
            assert any(n.endswith("auv_plant.dll") for n in names), key


@pytest.mark.skipif(shutil.which("cmake") is None, reason="cmake not installed")
@pytest.mark.parametrize("key", ["plant", "plant_fmi3"])
def test_fmpy_source_build_gives_identical_results(native_fmus, floor_csv, key, tmp_path):
    from fmpy.build import build_platform_binary

    unzipdir = tmp_path / "unzipped"
    with zipfile.ZipFile(native_fmus[key]) as zf:
        zf.extractall(unzipdir)
    shutil.rmtree(unzipdir / "binaries")
    (tmp_path / "cmake").mkdir()
    build_platform_binary(unzipdir, build_dir=tmp_path / "cmake")
    rebuilt = tmp_path / f"rebuilt_{key}.fmu"
    with zipfile.ZipFile(rebuilt, "w") as zf:
        for path in sorted(unzipdir.rglob("*")):
            if path.is_file():
                zf.write(path, path.relative_to(unzipdir).as_posix())
    for name in ("csv", "outliers", "random"):
        worst = differences(rebuilt, _case(name, floor_csv), steps=150)
        if platform.machine() in ("x86_64", "AMD64"):  # no FMA in the baseline: the very same numbers
            assert max(worst.values()) == 0.0, (name, worst)
        else:
            _assert_equal(worst, name)
