"""The flat parameter schemas the FMUs register and the SSV files set."""

import pytest

from auv_cosim.parameters import SCHEMAS, coerce


@pytest.mark.parametrize("component", sorted(SCHEMAS))
def test_schema_names_are_unique_and_typed(component):
    names = [entry[0] for entry in SCHEMAS[component]]
    assert len(names) == len(set(names)), "a name listed twice would be two FMU variables of one value"
    for name, typ, default, unit, description in SCHEMAS[component]:
        assert typ in (float, int, str), name
        assert isinstance(default, typ), name
        assert description, name
        if typ is float:
            assert unit, f"{component}.{name} has no unit"


def test_controller_saturation_is_its_own_parameter_not_the_plant_actuator_limit():
    assert coerce("controller", {"beta_max": 0.1745})["beta_max"] == pytest.approx(0.1745)
    plant_names = {entry[0] for entry in SCHEMAS["plant"]}
    assert "beta_max" in plant_names  # the actuator limit |beta| <= 90 deg of Appendix A
