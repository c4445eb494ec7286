"""ComponentSlave.get_real/set_real (getters looked up once) behave as pythonfmu 0.7.0's Fmi2Slave versions."""

from __future__ import annotations

import importlib
import sys
from pathlib import Path

import pytest
from pythonfmu import Fmi2Slave, Real

REPO = Path(__file__).resolve().parent.parent


@pytest.fixture
def plant_slave(monkeypatch):
    for path in (REPO / "fmus" / "common", REPO / "fmus" / "plant"):
        monkeypatch.syspath_prepend(str(path))
    import auv_cosim.parameters  # noqa: F401 - the adapter reads lib.parameters (no bundle here: the installed package)

    module = importlib.import_module("auv_plant_fmu")
    slave = module.AuvPlant(instance_name="plant", resources=None)
    slave.exit_initialization_mode()
    yield slave
    sys.modules.pop("auv_plant_fmu", None)


def test_get_real_equals_pythonfmus(plant_slave):
    reals = [vr for vr, v in plant_slave.vars.items() if isinstance(v, Real)]
    assert len(reals) > 20
    assert plant_slave.get_real(reals) == Fmi2Slave.get_real(plant_slave, reals)
    assert plant_slave.get_real(reals[::-1][:3]) == Fmi2Slave.get_real(plant_slave, reals[::-1][:3])


def test_set_real_sets_inputs_and_parameters_like_pythonfmus(plant_slave):
    by_name = {v.name: vr for vr, v in plant_slave.vars.items()}
    vrs = [by_name["beta"], by_name["nu"], by_name["slope"]]
    plant_slave.set_real(vrs, [0.1, 7.0, 0.3])
    assert plant_slave.values["beta"] == 0.1 and plant_slave.values["nu"] == 7.0
    assert plant_slave.parameters["slope"] == 0.3
    assert plant_slave.get_real(vrs) == [0.1, 7.0, 0.3]


def test_non_real_references_raise_pythonfmus_type_error(plant_slave):
    by_name = {v.name: vr for vr, v in plant_slave.vars.items()}
    integer = by_name["seed"]
    with pytest.raises(TypeError, match="is not of type Real"):
        plant_slave.get_real([by_name["beta"], integer])
    with pytest.raises(TypeError, match="is not of type Real"):
        plant_slave.set_real([integer], [1.0])
    with pytest.raises(TypeError):  # an output has no setter, as in pythonfmu
        plant_slave.set_real([by_name["altitude"]], [1.0])
