"""system.ssp is an SSP archive and an FMI 2.0 co-simulation FMU at the same time.

As an FMU (fmpy ``simulate_fmu``) it must equal the project's master run on the
same file as an SSP and the in-process reference loop; as an SSP it opens in
libcosim and in ``fmpy.ssp.simulate_ssp``, whose results differ from ours only
by their stepping, which a Jacobi loop written here reproduces.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi2 import FMU2Slave

import auv_cosim
import orchestrator
from auv_cosim.closed_loop import SIGNAL_NAMES, SIGNALS, run_reference
from auv_cosim.scenarios import load_scenario

REPO = Path(__file__).resolve().parent.parent
COMPONENTS = ("plant", "estimator", "controller")


def _diff(fmu_result, other, names=SIGNAL_NAMES, every=1):
    """Largest |difference| over ``names``; ``other`` sampled every ``every`` rows to match ``fmu_result``."""
    return max(float(np.max(np.abs(fmu_result[n] - np.asarray(other[n])[::every]))) for n in names)


# ------------------------------------------------------------------------------------------- layout

def test_archive_holds_the_ssp_and_the_fmu_parts(system_ssp):
    with zipfile.ZipFile(system_ssp) as zf:
        names = set(zf.namelist())
        ssd = zf.read("SystemStructure.ssd")
        slave_module = zf.read("resources/slavemodule.txt").decode().strip()
        bundled = {n: zf.read(n) for n in names if n.startswith(("resources/auv_cosim/", "resources/orchestrator/"))}
        inner_ssd = zf.read("resources/SystemStructure.ssd")
    # SSP part: the SSD at the root, components and parameter sets under resources/
    assert ssd == (REPO / "ssp" / "SystemStructure.ssd").read_bytes()
    assert {f"resources/{c}.fmu" for c in COMPONENTS} <= names
    scenarios = {p.name for p in (REPO / "ssp" / "scenarios").glob("*.ssv")}
    assert {f"resources/{s}" for s in scenarios} <= names
    assert {f"resources/{c}.ssv" for c in COMPONENTS} <= names  # the SSD's bindings
    # FMU part: model description, pythonfmu binary, slave script and bundled packages
    assert {"modelDescription.xml", "binaries/linux64/AuvSystem.so", "binaries/linux64/AuvSystem_pythonfmu.so",
            "resources/auv_system_fmu.py", "resources/requirements.txt"} <= names
    assert slave_module == "auv_system_fmu"
    assert inner_ssd == ssd
    # the bundled packages are the installed code, byte for byte
    for package in (auv_cosim, orchestrator):
        root = Path(package.__file__).parent
        for path in root.rglob("*.py"):
            arcname = f"resources/{package.__name__}/{path.relative_to(root).as_posix()}"
            assert bundled[arcname] == path.read_bytes(), arcname


def test_fmpy_validates_it_as_an_fmu_and_as_an_ssp(system_ssp):
    from fmpy.ssp.ssd import read_ssd
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(system_ssp)) == []
    ssd = read_ssd(str(system_ssp), validate=True)  # SSP 1.0 schema
    assert [c.name for c in ssd.system.elements] == list(COMPONENTS)

    md = read_model_description(str(system_ssp), validate=True)
    assert md.fmiVersion == "2.0" and md.coSimulation is not None
    assert (float(md.defaultExperiment.stopTime), float(md.defaultExperiment.stepSize)) == (100.0, 0.05)
    variables = {v.name: v for v in md.modelVariables}
    outputs = [v for v in md.modelVariables if v.causality == "output"]
    assert [v.name for v in outputs] == list(SIGNAL_NAMES)
    for (name, unit, _d), v in zip(SIGNALS, outputs):
        assert (v.type, v.unit, v.initial) == ("Real", unit, "exact"), name
    assert variables["scenario"].type == "String" and variables["scenario"].start == "fig07"
    assert float(variables["step_size"].start) == 0.05 and variables["step_size"].unit == "s"
    for alias in ("u0", "R_c", "R_o", "A_d", "G_d", "beta_max", "y_d", "altitude_offset", "noise_std", "seed",
                  "estimator_mode"):
        assert variables[alias].causality == "parameter", alias
    assert variables["u0"].unit == "m/s" and variables["seed"].type == "Integer"
    assert variables["plant.slope"].unit == "rad"  # every component parameter, qualified


# ------------------------------------------------------------------------------------------- runs

@pytest.mark.slow
def test_default_run_equals_the_master_and_the_reference_loop(system_ssp):
    """``fmpy simulate system.ssp`` with no arguments: fig07 for 100 s, bounded altitude deviation."""
    from orchestrator.master import run_ssp

    fmu = simulate_fmu(str(system_ssp))  # DefaultExperiment: 100 s; fmpy records (and steps) every 0.1 s
    assert fmu["time"][-1] == pytest.approx(100.0) and len(fmu) == 1001
    master = run_ssp(str(system_ssp))  # the same file as an SSP, steps of 0.05 s
    _d, values = load_scenario("fig07")
    reference = run_reference(values["plant"], values["estimator"], values["controller"], 100.0, 0.05)
    assert np.array_equal(fmu["time"], master["time"][::2])
    assert _diff(fmu, master, every=2) <= 1e-9
    assert _diff(fmu, reference, every=2) <= 1e-9
    deviation = np.abs(fmu["altitude_deviation"])
    assert deviation.max() < 2.0  # measured 1.54 m on the 0.5 rad slope
    assert deviation[fmu["time"] >= 80.0].max() < 0.2


@pytest.mark.slow
def test_start_values_switch_scenario_parameters_and_inner_step(system_ssp):
    from orchestrator.master import run_ssp

    start = {"scenario": "fig08", "R_c": 10.0, "altitude_offset": 1.0, "plant.curvature": 0.1, "step_size": 0.025}
    fmu = simulate_fmu(str(system_ssp), stop_time=10.0, output_interval=0.1, start_values=start)
    master = run_ssp(str(system_ssp), scenario="fig08", stop_time=10.0, step_size=0.025, output_interval=0.1,
                     start_values={"estimator.R_c": 10.0, "controller.R_c": 10.0, "plant.altitude_offset": 1.0,
                                   "plant.curvature": 0.1})
    assert _diff(fmu, master) <= 1e-12
    assert fmu["altitude_error"][0] == pytest.approx(1.0)
    plain = run_ssp(str(system_ssp), scenario="fig08", stop_time=10.0, output_interval=0.1)
    assert _diff(fmu, plain) > 1e-3  # the overrides did change the run


def test_parameters_report_the_value_the_run_uses(system_ssp):
    """Before initialisation: the scenario's value until an alias or a qualified name is set."""
    md = read_model_description(str(system_ssp))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    unzipdir = extract(str(system_ssp))
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipdir, modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName="system")
    try:
        fmu.instantiate()
        fmu.setupExperiment(startTime=0.0)
        assert fmu.getReal([vr["u0"]]) == [2.0] and fmu.getString([vr["estimator_mode"]]) == [b"full_ekf"]
        fmu.setString([vr["scenario"]], ["fig12"])  # u0 = 1 m/s, linear estimator (ssp/scenarios/fig12.ssv)
        assert fmu.getReal([vr["u0"]]) == [1.0] and fmu.getString([vr["estimator_mode"]]) == [b"linear"]
        fmu.setReal([vr["u0"]], [1.5])
        assert fmu.getReal([vr["u0"], vr["plant.u0"], vr["controller.u0"]]) == [1.5, 1.5, 1.5]
        fmu.setReal([vr["plant.u0"]], [1.25])  # the qualified name wins for its own component
        assert fmu.getReal([vr["plant.u0"], vr["estimator.u0"]]) == [1.25, 1.5]
    finally:
        fmu.freeInstance()
        shutil.rmtree(unzipdir, ignore_errors=True)


def _instance(path, start: dict, logger):
    md = read_model_description(str(path))
    unzipdir = extract(str(path))
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipdir, modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName="system")
    from fmpy.fmi2 import fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, fmi2CallbackAllocateMemoryTYPE, \
        fmi2CallbackFreeMemoryTYPE, calloc, free

    callbacks = fmi2CallbackFunctions()
    callbacks.logger = fmi2CallbackLoggerTYPE(logger)
    callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    fmu.instantiate(callbacks=callbacks, loggingOn=False)  # errors are logged even so (the shim keeps logging on)
    fmu.setupExperiment(startTime=0.0)
    variables = {v.name: v for v in md.modelVariables}
    for name, value in start.items():
        v = variables[name]
        {"Real": fmu.setReal, "Integer": fmu.setInteger, "String": fmu.setString}[v.type]([v.valueReference], [value])
    return fmu, variables, unzipdir, callbacks


@pytest.mark.parametrize("start, outer_step, fails_in, message", [
    ({"scenario": "no_such_scenario"}, 0.05, "exitInitializationMode", "unknown scenario 'no_such_scenario'"),
    ({"u0": -1.0}, 0.05, "exitInitializationMode", "plant parameter u0=-1.0 must be > 0"),
    ({"estimator_mode": "bogus"}, 0.05, "exitInitializationMode", "mode='bogus'"),
    ({"step_size": -1.0}, 0.05, "exitInitializationMode", "step_size=-1.0"),
    ({"plant.seabed_kind": "moon"}, 0.05, "exitInitializationMode", "moon"),
    ({"step_size": 0.05}, 0.07, "doStep", "not a whole number of inner steps"),
])
def test_errors_inside_are_fmi2_error_with_a_logged_message(system_ssp, start, outer_step, fails_in, message):
    from fmpy.fmi1 import FMICallException

    messages = []

    def logger(_env, _instance, status, _category, text):
        messages.append((status, text.decode()))

    fmu, _variables, unzipdir, _callbacks = _instance(system_ssp, start, logger)
    try:
        fmu.enterInitializationMode()
        with pytest.raises(FMICallException) as failure:
            fmu.exitInitializationMode()
            fmu.doStep(0.0, outer_step)
        assert failure.value.function == f"fmi2{fails_in[0].upper()}{fails_in[1:]}"
        assert failure.value.status == 3  # fmi2Error, not fmi2Fatal: the host process and instance live on
        assert any(status == 3 and message in text for status, text in messages), messages
    finally:
        fmu.freeInstance()
        shutil.rmtree(unzipdir, ignore_errors=True)


# ------------------------------------------------------------------------------------------- other masters

def _jacobi(ssp_path, stop_time, step, zero_start=False, overrides=None):
    """A Jacobi master written here: every FMU steps on the outputs of the previous communication point.

    ``zero_start`` starts every connection at 0 (as fmpy.ssp.simulate_ssp) instead of the
    outputs after initialisation.  Returns ``{signal: array}`` at t_k = k h (k = 0..n).
    """
    from orchestrator.master import SIGNAL_SOURCES

    workdir = tempfile.mkdtemp()
    try:
        with zipfile.ZipFile(ssp_path) as zf:
            zf.extractall(workdir)
        import xml.etree.ElementTree as ET

        ns = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
              "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues"}
        root = ET.parse(os.path.join(workdir, "SystemStructure.ssd")).getroot()
        fmus, vrs = {}, {}
        for c in root.iterfind(".//ssd:Component", ns):
            name, path = c.get("name"), os.path.join(workdir, c.get("source"))
            md = read_model_description(path)
            vrs[name] = {v.name: v for v in md.modelVariables}
            fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(path, os.path.join(workdir, "x_" + name)),
                            modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
            fmu.instantiate()
            fmu.setupExperiment(startTime=0.0)
            ssv = ET.parse(os.path.join(workdir, "resources", f"{name}.ssv")).getroot()
            values = {p.get("name"): next(iter(p)) for p in ssv.iterfind(".//ssv:Parameter", ns)}
            values = {k: (float(e.get("value")) if e.tag.endswith("Real") else
                          int(e.get("value")) if e.tag.endswith("Integer") else e.get("value"))
                      for k, e in values.items()}
            values.update((overrides or {}).get(name, {}))
            for pname, value in values.items():
                v = vrs[name][pname]
                {"Real": fmu.setReal, "Integer": fmu.setInteger, "String": fmu.setString}[v.type](
                    [v.valueReference], [value])
            fmu.enterInitializationMode()
            fmu.exitInitializationMode()
            fmus[name] = fmu
        links = [(c.get("startElement"), c.get("startConnector"), c.get("endElement"), c.get("endConnector"))
                 for c in root.iterfind(".//ssd:Connection", ns)]

        def get(name, var):
            return fmus[name].getReal([vrs[name][var].valueReference])[0]

        record = {s: [get(*SIGNAL_SOURCES[s])] for s in SIGNAL_NAMES}
        held = {(se, sc): (0.0 if zero_start else get(se, sc)) for se, sc, _e, _c in links}
        n = int(round(stop_time / step))
        for k in range(n):
            for se, sc, ee, ec in links:
                fmus[ee].setReal([vrs[ee][ec].valueReference], [held[(se, sc)]])
            for fmu in fmus.values():
                fmu.doStep(k * step, step)
            held = {(se, sc): get(se, sc) for se, sc, _e, _c in links}
            for s in SIGNAL_NAMES:
                record[s].append(get(*SIGNAL_SOURCES[s]))
        for fmu in fmus.values():
            fmu.terminate()
            fmu.freeInstance()
        return {s: np.array(v) for s, v in record.items()}
    finally:
        shutil.rmtree(workdir, ignore_errors=True)


def _libcosim(ssp_path, stop_time, step):
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from orchestrator.master import SIGNAL_SOURCES

    log_output_level(CosimLogLevel.ERROR)

    n = int(round(stop_time / step))
    execution = CosimExecution.from_ssp_file(str(ssp_path), step_size=int(round(step * 1e9)))  # step in ns
    observer = CosimObserver.create_time_series(buffer_size=n + 10)
    execution.add_observer(observer)
    index = {i.name.decode(): i.index for i in execution.slave_infos()}
    refs = {(s, v.name.decode()): v.reference for s, i in index.items() for v in execution.slave_variables(i)}
    for signal in SIGNAL_NAMES:
        slave, variable = SIGNAL_SOURCES[signal]
        observer.start_time_series(index[slave], refs[(slave, variable)], CosimVariableType.REAL)
    execution.simulate_until(int(round(stop_time * 1e9)))
    out = {}
    for signal in SIGNAL_NAMES:
        slave, variable = SIGNAL_SOURCES[signal]
        # libcosimpy counts the samples it got by the zero step numbers, so a read that includes
        # step 0 loses its last sample: read step 0 (asking for two) and steps 1..n separately.
        t0, _s0, v0 = observer.time_series_real_samples(index[slave], refs[(slave, variable)], 0, 2)
        times, _steps, values = observer.time_series_real_samples(index[slave], refs[(slave, variable)], 1, n)
        out[signal] = np.asarray(list(v0) + list(values))
    out["time"] = np.asarray(list(t0) + list(times)) * 1e-9  # ns
    del execution
    return out


@pytest.mark.slow
def test_libcosim_and_fmpy_ssp_differ_from_the_system_fmu_only_by_their_stepping(system_ssp):
    """Gauss-Seidel (the system FMU) vs libcosim's and fmpy.ssp's Jacobi stepping of the same SSP.

    Each other master equals a Jacobi loop written here to 1e-9, so the gap to
    the system FMU is their stepping (and, for fmpy.ssp, the parameters it
    leaves out); the bounds measured are in docs/system_ssp.md.
    """
    from fmpy.ssp.simulation import simulate_ssp

    stop, h = 20.0, 0.05
    fmu = simulate_fmu(str(system_ssp), stop_time=stop, output_interval=h)

    # libcosim: applies the SSD's bindings (fig07); fixed-step Jacobi from the initialised outputs
    cosim = _libcosim(system_ssp, stop, h)
    assert np.allclose(cosim["time"], fmu["time"], atol=1e-12)
    assert _diff(cosim, _jacobi(system_ssp, stop, h)) <= 1e-9
    gap = float(np.max(np.abs(cosim["altitude"] - fmu["altitude"])))
    assert 1e-3 < gap < 0.15, gap  # measured 0.084 m: one step of delay per component on the loop

    # fmpy.ssp: ignores the bindings (the FMUs' defaults, estimator.mode=linear), starts every
    # connection at 0, and stamps the values at t + h with t
    demo = simulate_ssp(str(system_ssp), stop_time=stop, step_size=h)
    zero = _jacobi(system_ssp, stop, h, zero_start=True, overrides={"estimator": {"mode": "linear"}})
    n = min(len(demo), len(fmu) - 1)  # its loop "while time < stop" may add a step by float accumulation
    assert np.allclose(demo["time"][:n], fmu["time"][:n])
    for signal in ("altitude", "x_c", "z_c", "u", "w", "q"):
        assert np.max(np.abs(demo[f"plant.{signal}"][:n] - zero[signal][1:n + 1])) <= 1e-9, signal
    assert np.max(np.abs(demo["controller.beta"][:n] - zero["beta"][1:n + 1])) <= 1e-9
    linear = simulate_fmu(str(system_ssp), stop_time=stop, output_interval=h, start_values={"estimator_mode": "linear"})
    gap_demo = float(np.max(np.abs(demo["plant.altitude"][:n] - linear["altitude"][1:n + 1])))
    assert 1e-3 < gap_demo < 0.15, gap_demo  # measured 0.070 m


@pytest.mark.slow
def test_libcosim_also_runs_it_as_one_fmu(system_ssp):
    """The file as an FMU in a second importer: libcosim, from its own worker thread, 0.1 s steps."""
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    from orchestrator.master import run_ssp

    log_output_level(CosimLogLevel.ERROR)
    execution = CosimExecution.from_step_size(step_size=100_000_000)  # ns
    index = execution.add_local_slave(CosimLocalSlave(fmu_path=str(system_ssp), instance_name="system"))
    refs = {v.name.decode(): v.reference for v in execution.slave_variables(index)}
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    execution.simulate_until(10_000_000_000)
    names = ("altitude", "x_c", "beta", "w_hat", "f_hat")
    got = observer.last_real_values(index, [refs[n] for n in names])
    del execution
    master = run_ssp(str(system_ssp), stop_time=10.0)
    assert np.allclose(got, [master[n][-1] for n in names], rtol=0, atol=1e-12)


# ------------------------------------------------------------------------------------------- build verb

@pytest.mark.slow
def test_build_verb_writes_the_fmus_and_system_ssp(tmp_path, capsys):
    from orchestrator.cli import main

    assert main(["build", "--output-dir", str(tmp_path / "out")]) == 0
    printed = capsys.readouterr().out
    for component in COMPONENTS:
        path = tmp_path / "out" / "fmus" / f"{component}.fmu"
        assert path.is_file() and str(path) in printed
    system = tmp_path / "out" / "system.ssp"
    assert f"wrote {system}" in printed
    assert read_model_description(str(system)).coSimulation.modelIdentifier == "AuvSystem"
    from orchestrator.native_build import native_components, native_fmu_names

    native = {name for c in native_components() for name in native_fmu_names(c).values()}
    assert {p.name for p in (tmp_path / "out" / "native").iterdir()} == native
    for name in native:
        assert f"wrote {tmp_path / 'out' / 'native' / name}" in printed
    expected = ["fmus", "native", "system.ssp"]
    if set(COMPONENTS) <= set(native_components()):
        expected.insert(2, "system-native.ssp")
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == expected  # no temp files left


def test_build_verb_refuses_an_output_dir_that_is_a_file(tmp_path, capsys):
    from orchestrator.cli import main

    target = tmp_path / "file"
    target.write_text("x")
    assert main(["build", "--output-dir", str(target)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not a directory" in err[0]
