"""The three FMUs pass fmpy's and fmu-manipulation-toolbox's FMI 2.0 checks and describe themselves fully."""

from __future__ import annotations

import shutil
import subprocess
import sys
import re
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import pytest
from fmpy.fmi1 import FMICallException

from auv_cosim.parameters import SCHEMAS
from fmu_helpers import FmuInstance

COMPONENTS = ("plant", "estimator", "controller")
BIN = Path(sys.executable).parent


def _model_description(fmu: Path) -> ET.Element:
    with zipfile.ZipFile(fmu) as archive:
        return ET.fromstring(archive.read("modelDescription.xml"))


def _run_concurrently(commands: dict) -> dict:
    """Run the commands side by side (each is a fresh interpreter: seconds of start-up)."""
    processes = {key: subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
                 for key, cmd in commands.items()}
    results = {}
    for key, process in processes.items():
        output, _ = process.communicate(timeout=300)
        results[key] = (process.returncode, output)
    return results


def test_fmpy_validate_reports_no_problems(built_fmus):
    results = _run_concurrently({c: [str(BIN / "fmpy"), "validate", str(built_fmus[c])] for c in COMPONENTS})
    for component, (returncode, output) in results.items():
        assert returncode == 0 and "No problems found." in output, (component, output)


def test_fmutool_check_passes(built_fmus):
    results = _run_concurrently(
        {c: [str(BIN / "fmutool"), "-input", str(built_fmus[c]), "-check"] for c in COMPONENTS})
    for component, (returncode, output) in results.items():
        assert returncode == 0, (component, output)
        assert "This FMU seems to be compliant with FMI-2.0." in output, (component, output)
        assert "No semantic error against the FMI-2 standard." in output, (component, output)
        assert "ERROR" not in output, (component, output)


@pytest.mark.parametrize("component", COMPONENTS)
def test_every_variable_has_unit_description_and_schema_parameters(built_fmus, component):
    root = _model_description(built_fmus[component])
    defined_units = {u.get("name") for u in root.find("UnitDefinitions")}
    variables = {v.get("name"): v for v in root.iter("ScalarVariable")}
    for name, var in variables.items():
        assert var.get("description"), name
        real = var.find("Real")
        if real is not None:
            assert real.get("unit") in defined_units, name
    # Parameters are exactly the schema (same names, types, defaults, units).
    fmi_type = {float: "Real", int: "Integer", str: "String"}
    schema = {name: (typ, default, unit) for name, typ, default, unit, _d in SCHEMAS[component]}
    parameters = {n: v for n, v in variables.items() if v.get("causality") == "parameter"}
    assert set(parameters) == set(schema)
    for name, (typ, default, unit) in schema.items():
        var = parameters[name]
        node = var.find(fmi_type[typ])
        assert node is not None, name
        assert var.get("variability") == "fixed" and var.get("initial") == "exact"
        if typ is float:
            assert float(node.get("start")) == pytest.approx(default, rel=1e-15, abs=0.0)
            assert node.get("unit") == (unit or "1")
        else:
            assert typ(node.get("start")) == default
    outputs = [v for v in variables.values() if v.get("causality") == "output"]
    # calculated from the parameters (the adapter computes them in Initialization Mode), not exact
    assert outputs and all(v.get("initial") == "calculated" and v.find("Real").get("start") is None for v in outputs)


@pytest.mark.parametrize("component", COMPONENTS)
def test_archive_has_experiment_documentation_requirements_and_the_same_library(built_fmus, component):
    root = _model_description(built_fmus[component])
    experiment = root.find("DefaultExperiment")
    assert float(experiment.get("stopTime")) == 100.0 and float(experiment.get("stepSize")) == 0.05
    cosim = root.find("CoSimulation")
    assert cosim.get("canGetAndSetFMUstate") == "true"
    with zipfile.ZipFile(built_fmus[component]) as archive:
        names = set(archive.namelist())
        assert "documentation/index.html" in names
        assert "Eq" in archive.read("documentation/index.html").decode()
        requirements = archive.read("resources/requirements.txt").decode().split()
        # casadi: the controller's kind = nmpc only (orchestrator/fmu_build.py COMPONENT_REQUIREMENTS)
        assert {r.split(">=")[0] for r in requirements} == {"numpy", "scipy"} | ({"casadi"} if component == "controller"
                                                                               else set())
        # the script and the adapter carry a digest of their code in their module names (two builds in one process)
        assert any(re.fullmatch(rf"resources/auv_{component}_fmu_[0-9a-f]{{16}}\.py", n) for n in names), names
        assert any(re.fullmatch(r"resources/auv_fmu_adapter_[0-9a-f]{16}\.py", n) for n in names), names
        digest = archive.read("resources/auv_cosim.sha256").decode().strip()
    # One library for all three: the same content digest in every FMU.
    digests = set()
    for other in COMPONENTS:
        with zipfile.ZipFile(built_fmus[other]) as archive:
            digests.add(archive.read("resources/auv_cosim.sha256").decode().strip())
    assert digests == {digest}


def test_invalid_parameter_gives_fmi2error_with_a_message_naming_it(built_fmus):
    messages = []

    def logger(component_environment, instance_name, status, category, message):
        messages.append((status, message.decode()))

    plant = FmuInstance(built_fmus["plant"], "bad_plant", {"u0": -1.0}, logger=logger, initialize=False)
    try:
        with pytest.raises(FMICallException) as failed:
            plant.fmu.exitInitializationMode()
        assert failed.value.status == 3  # fmi2Error, through the status shim
        assert any(status == 3 and "u0=-1.0" in text for status, text in messages), messages
        assert plant.fmu.getInteger([plant.vr("fmi_status")]) == [3]
        assert plant.get("u") == [2.0]  # outputs keep their start values, the process lives on
    finally:
        plant.close()


def test_non_finite_input_gives_fmi2error_and_a_saved_state_resumes(built_fmus):
    messages = []
    controller = FmuInstance(built_fmus["controller"], "ctl", {},
                             logger=lambda *args: messages.append((args[2], args[4].decode())))
    try:
        controller.fmu.doStep(0.0, 0.05)
        saved = controller.fmu.getFMUstate()
        controller.set(w_hat=float("nan"))
        with pytest.raises(FMICallException) as failed:
            controller.fmu.doStep(0.05, 0.05)
        assert failed.value.status == 3
        assert any(status == 3 and "w_hat=nan" in text for status, text in messages), messages
        # FMI 2.0: after fmi2Error a master may go back to a saved state and go on.
        controller.fmu.setFMUstate(saved)
        controller.fmu.freeFMUstate(saved)
        controller.set(w_hat=0.0)
        controller.fmu.doStep(0.05, 0.05)
        assert controller.fmu.getInteger([controller.vr("fmi_status")]) == [0]
    finally:
        controller.close()


def test_two_fmus_bundling_different_library_versions_each_run_their_own(built_fmus, tmp_path):
    """All pythonfmu FMUs share the host's interpreter; each still imports its own bundled auv_cosim.

    A plant.fmu built from a modified library (default y_d = 12 m instead of
    10 m) and the regular one run side by side in this process, each with its
    own library version, and the host's own ``auv_cosim`` is left alone.
    """
    import auv_cosim
    from orchestrator.fmu_build import build_fmu

    library = tmp_path / "auv_cosim"
    shutil.copytree(Path(auv_cosim.__file__).parent, library, ignore=shutil.ignore_patterns("__pycache__"))
    plant_source = library / "plant.py"
    text = plant_source.read_text()
    assert 'y_d: float = _c(10.0,' in text
    plant_source.write_text(text.replace('y_d: float = _c(10.0,', 'y_d: float = _c(12.0,'))
    variant = build_fmu("plant", tmp_path / "variant", library_dir=library)
    regular = FmuInstance(built_fmus["plant"], "regular_plant")
    modified = FmuInstance(variant, "variant_plant")
    try:
        assert regular.get("altitude") == [pytest.approx(10.0)]
        assert modified.get("altitude") == [pytest.approx(12.0)]
        for instance in (regular, modified):
            instance.fmu.doStep(0.0, 0.05)
    finally:
        regular.close()
        modified.close()
    digests = set()
    for fmu in (built_fmus["plant"], variant):
        with zipfile.ZipFile(fmu) as archive:
            digests.add(archive.read("resources/auv_cosim.sha256").decode().strip()[:16])
    assert len(digests) == 2
    assert all(f"auv_cosim_{d}" in sys.modules for d in digests)
    from auv_cosim.plant import PlantConfig

    assert PlantConfig().y_d == 10.0  # the host's library is untouched
