"""The native C controller.fmu (FMI 2.0) and controller_fmi3.fmu (FMI 3.0) against the Python library.

* They pass fmpy's validation (and fmu-manipulation-toolbox's FMI 2.0 check),
  export only FMI functions and need no Python.
* They have the pythonfmu controller.fmu's interface: the same variables,
  value references, types, units and start values.
* Driven with random input sequences (state and output feedback, every
  estimator mode, both kinds, fixed and jittered steps) their outputs equal
  :class:`auv_cosim.controller.Controller`'s within 1e-12.
* Put in the closed loop with ``--replace``, every scenario of
  ``ssp/scenarios`` gives the pythonfmu controller's trajectories within 1e-9 m.
* fmpy's source build (the archive's ``sources/``) rebuilds them with identical results.
"""

from __future__ import annotations

import math
import platform
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave

from auv_cosim.parameters import SCHEMAS, make_controller
from native_helpers import linux_binary, native_scenarios, rows_or_collision, scalar_variables

BIN = Path(sys.executable).parent
STATE_INPUTS = ("w_hat", "q_hat", "theta_hat", "k_hat", "x_f_hat")
INPUTS = STATE_INPUTS + ("altitude_deviation", "u", "altitude_valid")
OUTPUTS = ("beta", "nu", "beta_unsaturated")

#: Parameter sets of the random-input comparison: both feedback modes, every estimator mode, both kinds.
CASES = {
    "state_feedback": {"output_feedback": 0},
    "linear": {"output_feedback": 1, "estimator_mode": "linear"},
    "paper_ekf": {"output_feedback": 1, "estimator_mode": "paper_ekf"},
    "full_ekf": {"output_feedback": 1, "estimator_mode": "full_ekf"},
    "full_ekf_gate_off_halved": {"output_feedback": 1, "estimator_mode": "full_ekf", "innovation_gate": 0.0,
                                 "hydro_scale": 0.5},
    "saturated_3ms": {"output_feedback": 1, "estimator_mode": "paper_ekf", "beta_max": 0.1745, "u0": 3.0,
                      "R_c": 10.0},
    "fw_lqg": {"kind": "fw_lqg"},
    "fw_lqg_ratio3": {"kind": "fw_lqg", "fw_a1": 0.3, "fw_b1": 0.1, "fw_a2": 0.1, "fw_b2": 0.3},
    "fw_lqg_unit": {"kind": "fw_lqg", "fw_a1": 1.0, "fw_b1": 1.0, "fw_a2": 1.0, "fw_b2": 1.0},
    # propeller_moment_model = 1: the internal estimator's bias and the LQ law's trim beta_0 - K x_0
    "prop_state_feedback": {"output_feedback": 0, "propeller_moment_model": 1},
    "prop_linear": {"output_feedback": 1, "estimator_mode": "linear", "propeller_moment_model": 1},
    "prop_paper_ekf": {"output_feedback": 1, "estimator_mode": "paper_ekf", "propeller_moment_model": 1},
    "prop_full_ekf": {"output_feedback": 1, "estimator_mode": "full_ekf", "propeller_moment_model": 1},
    "prop_full_ekf_halved": {"output_feedback": 1, "estimator_mode": "full_ekf", "propeller_moment_model": 1,
                             "hydro_scale": 0.5, "innovation_gate": 0.0},
    "prop_paper_ekf_1ms": {"output_feedback": 1, "estimator_mode": "paper_ekf", "propeller_moment_model": 1, "u0": 1.0},
    "prop_linear_3ms_coupled": {"output_feedback": 1, "estimator_mode": "linear", "propeller_moment_model": 1,
                                "u0": 3.0, "R_c": 10.0, "x_g": 0.02, "Z_wdot": -50.0, "M_qdot": -30.0},
    "prop_fw_lqg": {"kind": "fw_lqg", "propeller_moment_model": 1},
}


class NativeController:
    """One instance of a native controller FMU (FMI 2.0 or 3.0) through fmpy, parameters by name (or of another
    native FMU, with its ``inputs`` and ``outputs``)."""

    def __init__(self, path: Path, parameters: dict, name: str = "controller", inputs=INPUTS, outputs=OUTPUTS):
        self.description = read_model_description(str(path))
        self.variables = {v.name: v for v in self.description.modelVariables}
        self.unzipdir = extract(str(path))
        self.fmi3 = self.description.fmiVersion.startswith("3")
        cls = FMU3Slave if self.fmi3 else FMU2Slave
        self.fmu = cls(guid=self.description.guid, unzipDirectory=self.unzipdir,  # fmpy: guid is the FMI 3 token too
                       modelIdentifier=self.description.coSimulation.modelIdentifier, instanceName=name)
        self.fmu.instantiate()
        if self.fmi3:
            self.fmu.enterInitializationMode(startTime=0.0)
        else:
            self.fmu.setupExperiment(startTime=0.0)
            self.fmu.enterInitializationMode()
        for key, value in parameters.items():
            self.set_parameter(key, value)
        self.fmu.exitInitializationMode()
        self.time = 0.0
        self.in_vrs = [self.variables[n].valueReference for n in inputs]
        self.out_vrs = [self.variables[n].valueReference for n in outputs]

    def set_parameter(self, name, value):
        vr = [self.variables[name].valueReference]
        if isinstance(value, str):
            self.fmu.setString(vr, [value])
        elif isinstance(value, int):
            (self.fmu.setInt32 if self.fmi3 else self.fmu.setInteger)(vr, [value])
        else:
            (self.fmu.setFloat64 if self.fmi3 else self.fmu.setReal)(vr, [float(value)])

    def step(self, h: float, inputs: list) -> list:
        (self.fmu.setFloat64 if self.fmi3 else self.fmu.setReal)(self.in_vrs, inputs)
        self.fmu.doStep(self.time, h)
        self.time += h
        return (self.fmu.getFloat64 if self.fmi3 else self.fmu.getReal)(self.out_vrs)

    def close(self):
        self.fmu.terminate()
        self.fmu.freeInstance()
        shutil.rmtree(self.unzipdir, ignore_errors=True)


def random_inputs(rng, steps: int, jitter: float):
    """(h, inputs) per step: plausible deviations, speeds, estimates, 10 % invalid samples."""
    for _ in range(steps):
        h = 0.05 * (1.0 + jitter * rng.uniform(-1.0, 1.0))
        x_hat = rng.normal(0.0, 0.1, 5)
        yield h, [*x_hat, rng.normal(0.0, 0.3), 2.0 + rng.normal(0.0, 0.05), float(rng.uniform() > 0.1)]


def worst_difference(path: Path, parameters: dict, steps: int, jitter: float, seed: int) -> float:
    native = NativeController(path, parameters)
    reference = make_controller(parameters)
    worst = 0.0
    try:
        for h, inputs in random_inputs(np.random.default_rng(seed), steps, jitter):
            beta, nu, unsaturated = native.step(h, inputs)
            r_beta, r_nu = reference.step(h, inputs[6], x_hat=tuple(inputs[:5]), y=inputs[5], valid=inputs[7] >= 0.5)
            assert math.isfinite(r_beta)
            worst = max(worst, abs(beta - r_beta), abs(nu - r_nu), abs(unsaturated - reference.beta_unsaturated))
    finally:
        native.close()
    return worst


@pytest.mark.parametrize("case", sorted(CASES))
@pytest.mark.parametrize("jitter", [0.0, 0.025])
def test_outputs_equal_the_library_on_random_inputs(native_fmus, case, jitter):
    # jittered: fewer steps, since the library designs a sampled filter per distinct step (25 ms each)
    steps = 120 if jitter else 400
    # a prop_ case draws the inputs of its twin without the model
    assert worst_difference(native_fmus["controller"], CASES[case], steps, jitter,
                            seed=len(case.removeprefix("prop_"))) < 1e-12


def test_propeller_moment_law_holds_the_library_trim(native_fmus):
    """State feedback from x_hat = 0: beta_unsaturated is beta_0 - K x_0 of propeller_moment_trim itself."""
    parameters = CASES["prop_state_feedback"]
    native, reference = NativeController(native_fmus["controller"], parameters), make_controller(parameters)
    try:
        _beta, _nu, unsaturated = native.step(0.05, [0.0] * 5 + [0.0, 2.0, 1.0])
    finally:
        native.close()
    assert reference.beta_offset == pytest.approx(-0.0145, abs=1e-4)  # beta_0 = -0.0092 rad, w_0 = 0.011 m/s
    assert abs(unsaturated - reference.beta_offset) <= 4.4e-16  # an ulp: numpy's 2 x 2 solve


ESTIMATOR_INPUTS = ("beta", "altitude_deviation", "altitude_valid")
ESTIMATOR_OUTPUTS = ("w_hat", "q_hat", "theta_hat", "k_hat", "x_f_hat", "f_hat", "innovation",
                     "normalised_innovation", "rejected_count", "invalid_count")

#: The native estimator.fmu with and without the propeller-moment model, every mode.
ESTIMATOR_CASES = {
    **{f"prop_{mode}": {"mode": mode, "propeller_moment_model": 1} for mode in ("linear", "paper_ekf", "full_ekf")},
    "prop_full_ekf_halved_gate_off": {"mode": "full_ekf", "propeller_moment_model": 1, "hydro_scale": 0.5,
                                      "innovation_gate": 0.0},
    "prop_linear_1ms": {"mode": "linear", "propeller_moment_model": 1, "u0": 1.0},
    "prop_paper_ekf_3ms_tight_gate": {"mode": "paper_ekf", "propeller_moment_model": 1, "u0": 3.0,
                                      "innovation_gate": 4.0, "max_consecutive_rejections": 3},
    "paper_linear": {"mode": "linear"},
    "paper_full_ekf": {"mode": "full_ekf"},
}


def estimator_worst_difference(path: Path, parameters: dict, steps: int, jitter: float, seed: int) -> float:
    """Largest |native - library| of every estimator output over a random input sequence."""
    from auv_cosim.parameters import make_estimator

    native = NativeController(path, parameters, name="estimator", inputs=ESTIMATOR_INPUTS, outputs=ESTIMATOR_OUTPUTS)
    reference = make_estimator(parameters)
    rng = np.random.default_rng(seed)
    worst = 0.0
    try:
        for _ in range(steps):
            h = 0.05 * (1.0 + jitter * rng.uniform(-1.0, 1.0))
            inputs = [rng.normal(0.0, 0.1), rng.normal(0.0, 0.3), float(rng.uniform() > 0.1)]
            outputs = native.step(h, inputs)
            x_hat = reference.step(h, inputs[0], inputs[1], inputs[2] >= 0.5)
            expected = [*x_hat.tolist(), reference.f_hat, reference.innovation, reference.normalised_innovation,
                        float(reference.rejected_count), float(reference.invalid_count)]
            worst = max(worst, max(abs(a - b) for a, b in zip(outputs, expected)))
    finally:
        native.close()
    return worst


@pytest.mark.parametrize("case", sorted(ESTIMATOR_CASES))
@pytest.mark.parametrize("jitter", [0.0, 0.025])
def test_native_estimator_equals_the_library_on_random_inputs(native_fmus, case, jitter):
    steps = 120 if jitter else 400
    assert estimator_worst_difference(native_fmus["estimator"], ESTIMATOR_CASES[case], steps, jitter,
                                      seed=len(case)) < 1e-12


@pytest.mark.parametrize("case", ["prop_linear", "prop_full_ekf"])
def test_native_estimator_fmi3_build_equals_the_library(native_fmus, case):
    assert estimator_worst_difference(native_fmus["estimator_fmi3"], ESTIMATOR_CASES[case], 120, 0.025, seed=7) < 1e-12


@pytest.mark.parametrize("case", ["state_feedback", "full_ekf", "fw_lqg", "prop_full_ekf"])
def test_fmi3_build_equals_the_library(native_fmus, case):
    assert worst_difference(native_fmus["controller_fmi3"], CASES[case], 120, 0.025, seed=7) < 1e-12


def test_fmpy_validate_reports_no_problems(native_fmus):
    for path in native_fmus.values():
        done = subprocess.run([str(BIN / "fmpy"), "validate", str(path)], capture_output=True, text=True, timeout=120)
        assert done.returncode == 0 and "No problems found." in done.stdout, (path.name, done.stdout, done.stderr)


def test_fmutool_check_is_clean(native_fmus):
    done = subprocess.run([str(BIN / "fmutool"), "-input", str(native_fmus["controller"]), "-check"],
                          capture_output=True, text=True, timeout=120)
    output = done.stdout + done.stderr
    assert done.returncode == 0, output
    assert "This FMU seems to be compliant with FMI-2.0." in output, output
    assert "No semantic error against the FMI-2 standard." in output, output
    assert "ERROR" not in output and "WARNING" not in output, output




@pytest.mark.skipif(shutil.which("nm") is None or shutil.which("ldd") is None, reason="binutils missing")
def test_binaries_export_only_fmi_functions_and_need_no_python(native_fmus, tmp_path):
    for key, prefix in (("controller", "fmi2"), ("controller_fmi3", "fmi3")):
        binary = linux_binary(native_fmus[key], tmp_path / key)
        symbols = subprocess.run(["nm", "-D", "--defined-only", str(binary)], capture_output=True, text=True,
                                 check=True).stdout.split()
        exported = {s for s in symbols if s.startswith(("fmi", "auv", "la_", "model_"))}
        assert exported and all(s.startswith(prefix) for s in exported), sorted(exported)
        undefined = subprocess.run(["nm", "-D", "--undefined-only", str(binary)], capture_output=True, text=True,
                                   check=True).stdout
        assert "Py" not in undefined and "malloc" not in undefined.replace("calloc", ""), undefined
        libraries = subprocess.run(["ldd", str(binary)], capture_output=True, text=True, check=True).stdout
        assert "python" not in libraries.lower(), libraries
        linked = {line.split()[0] for line in libraries.splitlines() if "=>" in line}
        assert linked <= {"libm.so.6", "libc.so.6"}, linked




def test_interface_equals_the_pythonfmu_controller(native_fmus, built_fmus):
    native = scalar_variables(native_fmus["controller"])
    python = scalar_variables(built_fmus["controller"])
    assert list(native) == list(python)  # the same names in the same order
    for name, (vr, tag, causality, variability, unit, start, description) in python.items():
        n_vr, n_tag, n_causality, n_variability, n_unit, n_start, n_description = native[name]
        assert (n_vr, n_tag, n_causality, n_variability, n_unit) == (vr, tag, causality, variability, unit), name
        if causality in ("parameter", "input"):
            if tag == "Real":  # pythonfmu prints 16 digits, the native build the exact value (repr)
                assert float(n_start) == pytest.approx(float(start), rel=1e-15), name
            else:
                assert n_start == start, name
        if causality == "output":  # calculated from the parameters (the native build says so)
            assert n_start is None
        if name != "fmi_status":
            assert n_description == description, name
    schema = {name for name, *_ in SCHEMAS["controller"]}
    assert schema <= set(native)


def test_fmi3_variables_equal_the_fmi2_ones(native_fmus):
    fmi2 = {v.name: v for v in read_model_description(str(native_fmus["controller"])).modelVariables}
    fmi3 = {v.name: v for v in read_model_description(str(native_fmus["controller_fmi3"])).modelVariables}
    assert set(fmi3) - set(fmi2) == {"time"} and fmi3["time"].causality == "independent"
    kinds = {"Real": "Float64", "Integer": "Int32", "String": "String"}
    for name, v in fmi2.items():
        w = fmi3[name]
        assert (w.valueReference, w.type, w.causality, w.unit) == (v.valueReference, kinds[v.type], v.causality,
                                                                    v.unit), name


def test_archives_carry_their_sources(native_fmus):
    with zipfile.ZipFile(native_fmus["controller"]) as zf:
        names = set(zf.namelist())
        root = ET.fromstring(zf.read("modelDescription.xml"))
    listed = {f.get("name") for f in root.iter("File")}
    assert listed and all(f"sources/{name}" in names for name in listed)
    assert {"sources/config.h", "sources/model.c", "sources/variables.h", "sources/model.h"} <= names
    with zipfile.ZipFile(native_fmus["controller_fmi3"]) as zf:
        build = ET.fromstring(zf.read("sources/buildDescription.xml"))
        names = set(zf.namelist())
    files = {f.get("name") for f in build.iter("SourceFile")}
    assert "fmi3Functions.c" in files and all(f"sources/{name}" in names for name in files)


def test_the_build_is_deterministic(native_fmus, tmp_path):
    from orchestrator.native_build import build_native_fmu

    # sources, model description, token and binaries (linux64, and win64 with mingw-w64): the same bytes
    first = build_native_fmu("controller", 2, tmp_path / "first" / "controller.fmu")
    again = build_native_fmu("controller", 2, tmp_path / "again" / "controller.fmu")
    assert first.read_bytes() == again.read_bytes()


@pytest.mark.skipif(shutil.which("cmake") is None, reason="cmake not installed")
@pytest.mark.parametrize("key", ["controller", "controller_fmi3"])
def test_fmpy_source_build_gives_identical_results(native_fmus, key, tmp_path):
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
    outputs = []
    for fmu in (native_fmus[key], rebuilt):
        native = NativeController(fmu, CASES["full_ekf"])
        try:
            outputs.append([native.step(h, inputs) for h, inputs in random_inputs(np.random.default_rng(3), 200, 0.02)])
        finally:
            native.close()
    # fmpy's CMake build uses its own flags (-O3, GNU C): on x86-64, which has no FMA in its baseline, the very
    # same numbers (measured: difference 0.0); elsewhere a compiler may contract a*b+c: equal to rounding
    if platform.machine() in ("x86_64", "AMD64"):
        assert outputs[1] == outputs[0]
    else:
        np.testing.assert_allclose(outputs[1], outputs[0], rtol=0.0, atol=1e-12)




@pytest.mark.slow
def test_every_scenario_with_the_native_controller_equals_pythonfmu(native_fmus, system_ssp, tmp_path):
    from auv_cosim.scenarios import load_scenarios
    from orchestrator.errors import UserError
    from orchestrator.master import ExtractedFmus

    extracted = ExtractedFmus(keep_loaded=True)
    worst = {}
    names, refused = native_scenarios()
    for name in names:
        python, stop_p = rows_or_collision(system_ssp, name, None, extracted, tmp_path / f"{name}_py.csv")
        native, stop_c = rows_or_collision(system_ssp, name, {"controller": str(native_fmus["controller"])},
                                           extracted, tmp_path / f"{name}_c.csv")
        assert stop_p == stop_c, name  # the same collision at the same time and place, or none
        assert len(python) == len(native) > 1, name
        np.testing.assert_array_equal(python["time"], native["time"])
        worst[name] = float(np.max(np.abs(python["altitude"] - native["altitude"])))
        assert worst[name] < 1e-9, (name, worst[name])
        assert np.max(np.abs(python["beta"] - native["beta"])) < 1e-9, name
    assert len(worst) >= 36 and {"prop_line", "prop_sinusoid"} <= set(worst)  # with the propeller-moment model
    # the others are refused at initialisation with the reason, not run on something else
    for name, reason in refused.items():
        with pytest.raises(UserError, match=reason):
            rows_or_collision(system_ssp, name, {"controller": str(native_fmus["controller"])}, extracted, tmp_path / f"{name}_c.csv")


@pytest.mark.parametrize("case,h,rel", [("fw_lqg", 1e-4, 1e-6), ("fw_lqg", 1e-5, 1e-4), ("linear", 1e-5, 1e-6),
                                        ("full_ekf", 1e-4, 1e-6)])
def test_small_communication_steps_are_designed(native_fmus, case, h, rel):
    # The sampled filter's DARE is judged with a margin relative to the sampled spectrum's size, so a
    # 0.01 rad/s pole sampled at 10-100 kHz is stable, not "on the unit circle".  Below ~1 ms the DARE is
    # ill-conditioned (R_d = R_o / h, Q_d ~ h): both solutions have relative residuals of 1e-11 and
    # still differ by 1e-8 (1e-6 for FW-LQG at 10 us) relative; scipy fails outright at 0.1 us.
    native = NativeController(native_fmus["controller"], CASES[case])
    reference = make_controller(CASES[case])
    try:
        for k in range(20):
            inputs = [0.0, 0.0, 0.0, 0.0, 0.0, 0.1 * math.cos(0.3 * k), 2.0, 1.0]
            beta, _nu, _u = native.step(h, inputs)
            r_beta, _r_nu = reference.step(h, 2.0, x_hat=(0.0,) * 5, y=inputs[5])
            assert beta == pytest.approx(r_beta, rel=rel, abs=1e-15)
    finally:
        native.close()


def test_a_step_past_the_largest_finite_time_is_refused(native_fmus):
    from fmpy.fmi1 import FMICallException

    native = NativeController(native_fmus["controller"], {})
    try:
        native.step(1e308, [0.0] * 5 + [0.0, 2.0, 1.0])  # to t = 1e308 s: finite
        with pytest.raises(FMICallException):  # to t = 2e308 s: inf
            native.fmu.doStep(1e308, 1e308)
    finally:
        native.fmu.freeInstance()


def _without_nmpc_outputs(source: Path, dest: Path) -> Path:
    """A copy of a native controller.fmu whose model description lacks solve_time and nmpc_fallbacks (its last
    two variables): a third party's LQ controller, say."""
    import re

    with zipfile.ZipFile(source) as zin, zipfile.ZipFile(dest, "w") as zout:
        for info in zin.infolist():
            data = zin.read(info.filename)
            if info.filename == "modelDescription.xml":
                text = data.decode()
                for name in ("solve_time", "nmpc_fallbacks"):
                    index = next(v.valueReference for v in read_model_description(str(source)).modelVariables
                                 if v.name == name) + 1
                    text = re.sub(rf'\s*<!-- index {index} -->\s*<ScalarVariable name="{name}".*?</ScalarVariable>',
                                  "", text, flags=re.S)
                    text = re.sub(rf'\s*<Unknown index="{index}"[^>]*/>', "", text)
                data = text.encode()
            zout.writestr(info, data)
    return dest


def test_a_controller_without_the_nmpc_outputs_runs_in_the_loop(native_fmus, system_ssp, tmp_path):
    from orchestrator.master import run_ssp

    foreign = _without_nmpc_outputs(native_fmus["controller"], tmp_path / "lq_controller.fmu")
    names = {v.name for v in read_model_description(str(foreign)).modelVariables}
    assert "solve_time" not in names and "beta" in names
    run = run_ssp(str(system_ssp), replace={"controller": str(foreign)}, stop_time=5.0, progress=False)
    reference = run_ssp(str(system_ssp), replace={"controller": str(native_fmus["controller"])}, stop_time=5.0,
                        progress=False)
    assert np.array_equal(run["altitude"], reference["altitude"])
    assert not np.any(run["solve_time"]) and not np.any(run["nmpc_fallbacks"])  # recorded as 0
