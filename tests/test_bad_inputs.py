"""Catalogue of bad inputs: each gives one clear message naming what is wrong, and leaves no half-written file.

Four levels, from the library up:

* parameters: ``make_plant`` / ``make_estimator`` / ``make_controller`` and the
  step inputs raise ``ValueError`` naming the parameter and what is allowed;
* command line: ``auv-cosim simulate`` prints one line on stderr (no
  traceback), exits non-zero (2 user error, 3 collision, 4 divergence) and
  leaves no output file (a run stopped after it started keeps a well-formed
  ``<output>.partial`` of complete rows only);
* SSP / SSD / SSV files: the same, for broken archives and descriptions;
* FMU: a bad parameter at initialisation or a bad input at a step is answered
  with fmi2Error and a logged message, never fmi2Fatal.

Other files test neighbouring cases (``test_cli_simulate.py``: stop time,
unknown scenario, missing/corrupt/schema-invalid SSP, a connector the FMU
lacks); this catalogue does not repeat them.
"""

from __future__ import annotations

import math
import re
import shutil
import zipfile
from pathlib import Path

import pytest

from auv_cosim.parameters import make_controller, make_estimator, make_plant

REPO = Path(__file__).resolve().parent.parent
H = 0.05


@pytest.fixture
def csv_files(tmp_path):
    """Floor profiles: empty, non-monotonic in x, non-numeric, too short."""
    files = {
        "empty": "",
        "non_monotonic": "x,z\n0,0\n10,1\n5,2\n20,3\n",
        "text": "x,z\n0,0\n10,abc\n20,1\n30,2\n",
        "short": "0,0\n1,1\n",
    }
    paths = {}
    for name, text in files.items():
        paths[name] = tmp_path / f"{name}.csv"
        paths[name].write_text(text)
    return paths


# =============================================================================== parameters (library)

PARAMETER_CASES = [
    # (component, values, fragments the message must contain)
    ("plant", {"m": -800.0}, ["m=-800.0", "> 0"]),  # negative mass
    ("plant", {"b_w": 0.0}, ["b_w=0.0", "> 0"]),  # zero wing area (span)
    ("plant", {"c_w": 0.0}, ["c_w=0.0", "> 0"]),  # zero wing area (chord)
    ("plant", {"beta_max": 0.0}, ["beta_max=0.0", "> 0"]),
    ("plant", {"I_yy": -1.0}, ["I_yy=-1.0", "> 0"]),
    ("plant", {"mass": 1.0}, ["no parameter 'mass'"]),  # unknown parameter
    ("plant", {"m": "heavy"}, ["m='heavy'", "not a valid float"]),  # wrong type
    ("plant", {"seed": 1.5}, ["seed=1.5", "not a valid int"]),
    ("plant", {"slope": math.nan}, ["slope=nan", "finite"]),
    ("plant", {"u0": 0.0}, ["u0=0.0", "> 0"]),
    ("plant", {"y_d": -1.0}, ["y_d=-1.0", "> 0"]),
    ("plant", {"internal_step": 0.0}, ["internal_step=0.0", "> 0"]),
    ("plant", {"noise_std": -0.1}, ["noise_std=-0.1", ">= 0"]),
    ("plant", {"seabed_kind": "moon"}, ["'moon'", "line, parabola, sinusoid, csv, random"]),
    ("plant", {"seabed_kind": "csv"}, ["csv_path"]),
    ("plant", {"outlier_probability": 2.0}, ["outlier_probability=2.0", "[0, 1]"]),
    ("plant", {"dropout_mean_duration": 0.0}, ["dropout_mean_duration=0.0", "> 0"]),
    ("estimator", {"mode": "kalman"}, ["mode='kalman'", "linear, paper_ekf, full_ekf"]),
    ("estimator", {"R_c": 0.0}, ["R_c=0.0", "> 0"]),  # R_c <= 0
    ("estimator", {"R_o": -1.0}, ["R_o=-1.0", "> 0"]),
    ("estimator", {"A_d": 0.1}, ["A_d=0.1", "< 0"]),
    ("estimator", {"R_c": math.inf}, ["R_c=inf"]),
    ("estimator", {"innovation_gate": -1.0}, ["innovation_gate=-1.0", ">= 0"]),
    ("controller", {"beta_max": 0.0}, ["beta_max=0.0", "> 0"]),  # beta_max <= 0
    ("controller", {"beta_max": -0.1}, ["beta_max=-0.1", "> 0"]),
    ("controller", {"R_c": -30.0}, ["R_c=-30.0", "> 0"]),
    ("controller", {"kind": "pid"}, ["'pid'", "lqg_ltr, fw_lqg"]),
    ("controller", {"output_feedback": 2}, ["output_feedback=2", "0 or 1"]),
    ("controller", {"k_p": -1.0}, ["k_p=-1.0", ">= 0"]),
    ("controller", {"nu_max": 0.0}, ["nu_max=0.0", "> 0"]),
    ("controller", {"max_consecutive_rejections": 0, "output_feedback": 1}, ["max_consecutive_rejections=0"]),
]
_MAKERS = {"plant": make_plant, "estimator": make_estimator, "controller": make_controller}


@pytest.mark.parametrize("component, values, fragments", PARAMETER_CASES,
                         ids=[f"{c}-{'-'.join(map(str, v))}" for c, v, _f in PARAMETER_CASES])
def test_bad_parameter_is_refused_naming_it(component, values, fragments):
    with pytest.raises(ValueError) as info:
        _MAKERS[component](values)
    message = str(info.value)
    assert "\n" not in message
    for fragment in fragments:
        assert fragment in message, message


@pytest.mark.parametrize("name, fragments", [
    ("empty", ["contains no points"]),
    ("non_monotonic", ["line 4", "x=5.0", "strictly increasing"]),
    ("text", ["line 3", "not two numbers"]),
    ("short", ["at least 4"]),
])
def test_bad_csv_floor_profile_is_refused_naming_file_and_line(csv_files, name, fragments):
    with pytest.raises(ValueError) as info:
        make_plant({"seabed_kind": "csv", "csv_path": str(csv_files[name])})
    assert str(csv_files[name]) in str(info.value)
    for fragment in fragments:
        assert fragment in str(info.value)


def test_missing_csv_floor_profile_is_refused(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        make_plant({"seabed_kind": "csv", "csv_path": str(tmp_path / "nowhere.csv")})


@pytest.mark.parametrize("component, values, fragment", [
    ("estimator", {"m": -800.0}, "m=-800.0"),
    ("controller", {"m": 0.0}, "m=0.0"),
    ("estimator", {"b_w": 0.0}, "b_w=0.0"),
])
def test_bad_vehicle_parameter_of_a_design_is_refused_naming_it(component, values, fragment):
    with pytest.raises(ValueError, match=re.escape(fragment)):
        _MAKERS[component](values)


@pytest.mark.parametrize("beta, nu, fragment", [(math.nan, 5.0, "beta=nan"), (0.0, math.inf, "nu=inf")])
def test_non_finite_plant_input_is_refused(beta, nu, fragment):
    plant = make_plant({})
    with pytest.raises(ValueError, match=fragment):
        plant.step(H, beta, nu)


def test_non_finite_estimator_input_is_refused():
    with pytest.raises(ValueError, match="altitude_deviation=nan"):
        make_estimator({}).step(H, 0.0, math.nan)


# =============================================================================== command line

def _cli(argv) -> int:
    from orchestrator.cli import main

    try:
        return main(argv)
    except SystemExit as exc:
        return exc.code


def _one_line(capsys, rc, expected_rc, fragments) -> str:
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert rc == expected_rc, err
    assert len(lines) == 1 and "Traceback" not in err, err
    for fragment in fragments:
        assert fragment in lines[0], lines[0]
    return lines[0]


def _assert_nothing_written(directory: Path) -> None:
    leftovers = [p for p in directory.rglob("*") if p.is_file()] if directory.exists() else []
    assert not leftovers, leftovers


def _assert_only_complete_rows(partial: Path, columns) -> list[list[str]]:
    lines = partial.read_text().splitlines()
    assert lines[0].split(",") == list(columns)
    rows = [line.split(",") for line in lines[1:]]
    assert rows and all(len(r) == len(columns) for r in rows)
    return rows


@pytest.fixture
def run_cli(packed_ssp, tmp_path, monkeypatch):
    """``auv-cosim simulate <packed ssp> --output-file <tmp>/out/r.csv <extra>``: (rc, output dir)."""
    monkeypatch.chdir(tmp_path)
    out_dir = tmp_path / "out"

    def run(*extra, monolithic=True, stop_time="1"):
        argv = ["simulate", str(packed_ssp), "--no-progress", "--stop-time", stop_time,
                "--output-file", str(out_dir / "r.csv")] + (["--monolithic"] if monolithic else []) + list(extra)
        return _cli(argv), out_dir

    return run


CLI_PARAMETER_CASES = [
    # (start values, fragments); the library's messages reach the user unchanged
    (["plant.m", "-800"], ["m=-800.0", "> 0"]),
    (["plant.b_w", "0"], ["b_w=0.0"]),
    (["controller.R_c", "0"], ["R_c=0.0"]),
    (["controller.beta_max", "0"], ["beta_max=0.0"]),
    (["estimator.mode", "kalman"], ["'kalman'"]),
    (["plant.outlier_probability", "2"], ["outlier_probability=2.0"]),
    (["estimator.innovation_gate", "-1"], ["innovation_gate=-1.0"]),
    (["plant.seabed_kind", "moon"], ["'moon'"]),
]


@pytest.mark.parametrize("values, fragments", CLI_PARAMETER_CASES, ids=[v[0] for v, _f in CLI_PARAMETER_CASES])
def test_cli_bad_parameter_value_is_one_line_and_writes_nothing(run_cli, capsys, values, fragments):
    rc, out_dir = run_cli("--start-values", *values)
    _one_line(capsys, rc, 2, fragments)
    _assert_nothing_written(out_dir)


@pytest.mark.parametrize("name, fragments", [("empty", ["contains no points"]),
                                             ("non_monotonic", ["strictly increasing"])])
def test_cli_bad_csv_floor_profile(run_cli, csv_files, capsys, name, fragments):
    rc, out_dir = run_cli("--start-values", "plant.seabed_kind", "csv", "plant.csv_path", str(csv_files[name]))
    _one_line(capsys, rc, 2, [str(csv_files[name])] + fragments)
    _assert_nothing_written(out_dir)


@pytest.mark.parametrize("extra, fragments", [
    (["--start-values", "plant.slope", "nan"], ["plant.slope='nan'", "finite"]),  # NaN value
    (["--start-values", "plant.m", "inf"], ["plant.m='inf'", "finite"]),
    (["--start-values", "ship.m", "1"], ["'ship.m'", "plant, estimator, controller"]),
    (["--start-values", "plant.seed", "1.5"], ["plant.seed='1.5'", "integer"]),  # wrong type
    (["--step-size", "-0.05"], ["step size -0.05", "> 0"]),
    (["--step-size", "0.03"], ["not a whole number", "0.03 s"]),
    (["--output-interval", "0.07"], ["output interval 0.07 s", "whole number"]),
])
def test_cli_bad_option_is_one_line_and_writes_nothing(run_cli, capsys, extra, fragments):
    rc, out_dir = run_cli(*extra)
    _one_line(capsys, rc, 2, fragments)
    _assert_nothing_written(out_dir)


def test_cli_output_below_a_regular_file_is_one_line(run_cli, tmp_path, capsys, packed_ssp):
    (tmp_path / "blocker").write_text("not a directory")
    rc = _cli(["simulate", str(packed_ssp), "--monolithic", "--no-progress", "--stop-time", "1",
               "--output-file", str(tmp_path / "blocker" / "r.csv")])
    _one_line(capsys, rc, 2, ["blocker"])
    assert (tmp_path / "blocker").read_text() == "not a directory"


@pytest.mark.slow
def test_cli_collision_exits_3_with_time_position_altitude_and_keeps_complete_rows(run_cli, capsys):
    from orchestrator.master import COLUMNS

    rc, out_dir = run_cli("--scenario", "fig32", stop_time="100")
    line = _one_line(capsys, rc, 3, ["collision:", "t=", "x=", "altitude"])
    assert not (out_dir / "r.csv").exists()
    rows = _assert_only_complete_rows(out_dir / "r.csv.partial", COLUMNS)
    altitude = COLUMNS.index("altitude")
    assert float(rows[-1][altitude]) <= 0.0 and all(float(r[altitude]) > 0.0 for r in rows[:-1])
    assert f"t={float(rows[-1][0]):g} s" in line


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore::RuntimeWarning")
def test_cli_divergence_exits_4_naming_component_and_variable(run_cli, capsys):
    from orchestrator.master import COLUMNS

    # 1 % of +-10 m outliers with the gate switched off drive the EKF to NaN (docs/faults.md).
    rc, out_dir = run_cli("--scenario", "fault_outliers", "--start-values", "estimator.innovation_gate", "0",
                          stop_time="100")
    line = _one_line(capsys, rc, 4, ["divergence:", "= nan at t="])
    assert line.split("divergence: ")[1].split(".")[0] in ("plant", "estimator", "controller")
    assert not (out_dir / "r.csv").exists()
    _assert_only_complete_rows(out_dir / "r.csv.partial", COLUMNS)


@pytest.mark.slow
def test_cli_divergence_in_a_process_prints_only_the_one_line(packed_ssp, tmp_path):
    import os
    import subprocess
    import sys

    proc = subprocess.run([sys.executable, "-m", "orchestrator.cli", "simulate", str(packed_ssp), "--monolithic",
                           "--no-progress", "--scenario", "fault_outliers", "--start-values",
                           "estimator.innovation_gate", "0", "--output-file", str(tmp_path / "r.csv")],
                          capture_output=True, text=True, cwd=tmp_path, env={**os.environ, "PYTHONPATH": str(REPO)})
    assert proc.returncode == 4
    assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr


# =============================================================================== SSP / SSD / SSV files

def _rewrite(src: Path, dst: Path, member: str | None, transform=None, drop: bool = False) -> Path:
    """Copy of the SSP zip with ``member`` transformed (text -> text) or dropped."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            if item.filename == member and drop:
                continue
            data = zin.read(item.filename)
            if item.filename == member and transform is not None:
                data = transform(data.decode()).encode()
            zout.writestr(item, data)
    return dst


def _simulate_file(path: Path, tmp_path: Path, *extra) -> tuple[int, Path]:
    out_dir = tmp_path / "out"
    rc = _cli(["simulate", str(path), "--monolithic", "--no-progress", "--stop-time", "1",
               "--output-file", str(out_dir / "r.csv")] + list(extra))
    return rc, out_dir


def test_ssp_without_its_ssd(packed_ssp, tmp_path, capsys):
    bad = _rewrite(packed_ssp, tmp_path / "nossd.ssp", "SystemStructure.ssd", drop=True)
    rc, out_dir = _simulate_file(bad, tmp_path)
    _one_line(capsys, rc, 2, ["nossd.ssp", "SystemStructure.ssd"])
    _assert_nothing_written(out_dir)


def test_empty_ssp_file(tmp_path, capsys):
    (tmp_path / "empty.ssp").write_bytes(b"")
    rc, out_dir = _simulate_file(tmp_path / "empty.ssp", tmp_path)
    _one_line(capsys, rc, 2, ["empty.ssp"])
    _assert_nothing_written(out_dir)


def test_ssd_that_is_not_xml(packed_ssp, tmp_path, capsys):
    bad = _rewrite(packed_ssp, tmp_path / "notxml.ssp", "SystemStructure.ssd", lambda t: t[: len(t) // 2])
    rc, out_dir = _simulate_file(bad, tmp_path)
    _one_line(capsys, rc, 2, ["SystemStructure.ssd"])
    _assert_nothing_written(out_dir)


def test_dangling_connection_to_an_element_that_does_not_exist(packed_ssp, tmp_path, capsys):
    bad = _rewrite(packed_ssp, tmp_path / "dangling.ssp", "SystemStructure.ssd",
                   lambda t: t.replace('startElement="plant" startConnector="u"',
                                       'startElement="thruster" startConnector="u"', 1))
    rc, out_dir = _simulate_file(bad, tmp_path)
    _one_line(capsys, rc, 2, ["thruster"])
    _assert_nothing_written(out_dir)


def test_scenario_with_an_unknown_parameter(packed_ssp, tmp_path, capsys):
    bad = _rewrite(packed_ssp, tmp_path / "unknown.ssp", "resources/fig08.ssv",
                   lambda t: t.replace('name="plant.u0"', 'name="plant.u00"', 1))
    rc, out_dir = _simulate_file(bad, tmp_path, "--scenario", "fig08")
    _one_line(capsys, rc, 2, ["u00"])
    _assert_nothing_written(out_dir)


def test_scenario_value_of_the_wrong_type(packed_ssp, tmp_path, capsys):
    bad = _rewrite(packed_ssp, tmp_path / "wrongtype.ssp", "resources/fig08.ssv",
                   lambda t: t.replace('<ssv:Real value="2.0"/>', '<ssv:Real value="fast"/>', 1))
    rc, out_dir = _simulate_file(bad, tmp_path, "--scenario", "fig08")
    _one_line(capsys, rc, 2, ["fast"])
    _assert_nothing_written(out_dir)


def test_ssv_that_is_not_a_parameter_set(tmp_path):
    from auv_cosim.scenarios import read_ssv

    path = tmp_path / "bad.ssv"
    path.write_text('<?xml version="1.0"?><ParameterValues name="bad"/>')
    with pytest.raises(ValueError, match=r"bad\.ssv: root element .* expected ssv:ParameterSet"):
        read_ssv(str(path))


# =============================================================================== FMU level

class _Logged:
    """FMU2Slave instance with a logger that keeps (status, message) pairs."""

    def __init__(self, fmu_path, name):
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import (FMU2Slave, calloc, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                               fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, free)

        self.messages = []
        md = read_model_description(str(fmu_path))
        self.unzipdir = extract(str(fmu_path))
        self.variables = {v.name: v for v in md.modelVariables}
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=self.unzipdir,
                             modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        self.callbacks = fmi2CallbackFunctions()
        self.callbacks.logger = fmi2CallbackLoggerTYPE(self._log)
        self.callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self.callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self.fmu.instantiate(callbacks=self.callbacks, loggingOn=True)
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()

    def _log(self, _env, _instance, status, _category, message):
        self.messages.append((status, message.decode()))

    def set(self, name, value):
        v = self.variables[name]
        {"Real": self.fmu.setReal, "Integer": self.fmu.setInteger,
         "String": self.fmu.setString}[v.type]([v.valueReference], [value])

    def error_messages(self):
        return [text for status, text in self.messages if status == 3]

    def close(self):
        try:
            self.fmu.freeInstance()
        finally:
            shutil.rmtree(self.unzipdir, ignore_errors=True)


def _expect_fmi2_error(call):
    from fmpy.fmi1 import FMICallException

    with pytest.raises(FMICallException) as info:
        call()
    assert info.value.status == 3  # fmi2Error, not fmi2Fatal (4) or fmi2Discard (2)


FMU_PARAMETER_CASES = [
    ("plant", "m", -800.0, "m=-800.0"),  # negative mass
    ("plant", "b_w", 0.0, "b_w=0.0"),  # zero wing area
    ("plant", "outlier_probability", 1.5, "outlier_probability=1.5"),
    ("plant", "seabed_kind", "moon", "'moon'"),
    ("estimator", "R_c", 0.0, "R_c=0.0"),
    ("estimator", "mode", "kalman", "'kalman'"),
    ("controller", "beta_max", 0.0, "beta_max=0.0"),
    ("controller", "R_c", -1.0, "R_c=-1.0"),
]


@pytest.mark.slow
@pytest.mark.parametrize("component, name, value, fragment", FMU_PARAMETER_CASES,
                         ids=[f"{c}.{n}={v}" for c, n, v, _f in FMU_PARAMETER_CASES])
def test_fmu_refuses_a_bad_parameter_at_initialisation_with_fmi2_error(built_fmus, component, name, value,
                                                                        fragment):
    inst = _Logged(built_fmus[component], component)
    try:
        inst.set(name, value)
        _expect_fmi2_error(inst.fmu.exitInitializationMode)
        assert any(fragment in text for text in inst.error_messages()), inst.messages
    finally:
        inst.close()


FMU_INPUT_CASES = [
    ("plant", "beta", math.nan),  # NaN input
    ("plant", "nu", math.inf),
    ("estimator", "altitude_deviation", math.nan),
    ("controller", "u", -math.inf),
]


@pytest.mark.slow
@pytest.mark.parametrize("component, name, value", FMU_INPUT_CASES,
                         ids=[f"{c}.{n}={v}" for c, n, v in FMU_INPUT_CASES])
def test_fmu_refuses_a_non_finite_input_at_a_step_with_fmi2_error(built_fmus, component, name, value):
    inst = _Logged(built_fmus[component], component)
    try:
        inst.fmu.exitInitializationMode()
        inst.set(name, value)
        _expect_fmi2_error(lambda: inst.fmu.doStep(0.0, H))
        assert any(name in text and ("nan" in text or "inf" in text) for text in inst.error_messages()), \
            inst.messages
    finally:
        inst.close()
