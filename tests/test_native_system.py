"""system-native.ssp: the same SSD and scenarios over the native plant, estimator and controller.

Every scenario of ssp/scenarios run on it equals the run on system.ssp (the
pythonfmu FMUs) within 1e-9 m: the native plant draws its random numbers
with numpy's own PCG64 and ziggurat layout (docs/native_fmus.md), so even the
noisy and faulty scenarios agree to rounding.  The archive is an FMU as
system.ssp is: fmpy simulates it, and it validates as FMU and SSP.
"""

from __future__ import annotations

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmpy.validation import validate_fmu

from orchestrator.errors import UserError
from orchestrator.master import ExtractedFmus
from native_helpers import native_scenarios, rows_or_collision




@pytest.mark.slow
def test_every_scenario_on_the_native_system_equals_system_ssp(system_ssp, native_system_ssp, tmp_path):
    extracted = ExtractedFmus(keep_loaded=True)
    worst = {}
    names, refused = native_scenarios()
    for name in names:
        python, stop_p = rows_or_collision(system_ssp, name, None, extracted, tmp_path / f"{name}_py.csv")
        native, stop_c = rows_or_collision(native_system_ssp, name, None, extracted, tmp_path / f"{name}_c.csv")
        assert stop_p == stop_c, name
        assert len(python) == len(native) > 1, name
        np.testing.assert_array_equal(python["time"], native["time"])
        worst[name] = max(float(np.max(np.abs(python[c] - native[c]))) for c in ("altitude", "z_c", "x_c"))
        assert worst[name] < 1e-9, (name, worst[name])
        assert float(np.max(np.abs(python["beta"] - native["beta"]))) < 1e-9, name
    assert len(worst) >= 36 and {"prop_line", "prop_sinusoid"} <= set(worst)  # with the propeller-moment model
    # the others are refused at initialisation with the reason, not run on something else
    for name, reason in refused.items():
        with pytest.raises(UserError, match=reason):
            rows_or_collision(native_system_ssp, name, None, extracted, tmp_path / f"{name}_c.csv")


def test_the_native_system_is_an_fmu_and_an_ssp(native_system_ssp):
    from fmpy.ssp.ssd import read_ssd

    assert validate_fmu(str(native_system_ssp)) == []
    assert [c.name for c in read_ssd(str(native_system_ssp), validate=True).system.elements] == \
        ["plant", "estimator", "controller"]
    md = read_model_description(str(native_system_ssp))
    assert md.coSimulation.modelIdentifier == "AuvSystem"


def test_fmpy_simulates_the_native_system_as_an_fmu(native_system_ssp, system_ssp):
    native = simulate_fmu(str(native_system_ssp), stop_time=5.0, output_interval=0.05)
    python = simulate_fmu(str(system_ssp), stop_time=5.0, output_interval=0.05)
    assert len(native) == len(python) == 101
    assert np.max(np.abs(native["altitude"] - python["altitude"])) < 1e-9
    assert native["altitude"][-1] > 0.0
