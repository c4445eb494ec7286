"""The Python API (README "Python API"): auv_cosim.simulate and friends, DataFrame and plot."""

import numpy as np
import pandas as pd
import pytest

import auv_cosim
from auv_cosim.closed_loop import SIGNAL_NAMES, run_reference
from auv_cosim.scenarios import load_scenario


def test_the_api_is_importable_from_the_library_package():
    from orchestrator import api

    assert auv_cosim.simulate is api.simulate
    assert {"simulate", "list_scenarios", "parameter_table"} <= set(dir(auv_cosim))
    with pytest.raises(AttributeError):
        auv_cosim.no_such_name  # noqa: B018


def test_simulate_returns_the_run_with_a_dataframe_equal_to_the_reference_run(packed_ssp):
    run = auv_cosim.simulate("fig09", ssp=packed_ssp, stop_time=10.0, u0=3.0)
    frame = run.to_pandas()
    assert isinstance(frame, pd.DataFrame) and frame.index.name == "time" and list(frame.columns) == list(SIGNAL_NAMES)
    assert len(frame) == 201 and frame.index[-1] == pytest.approx(10.0)
    assert frame.attrs["units"]["beta"] == "rad" and frame.attrs["units"]["u"] == "m/s"
    # the co-simulation of fig09 at u0 = 3 m/s on every component equals the in-process reference loop
    values = load_scenario("fig09")[1]
    for component in ("plant", "estimator", "controller"):
        values[component]["u0"] = 3.0
    reference = run_reference(values["plant"], values["estimator"], values["controller"], 10.0, 0.05)
    np.testing.assert_allclose(frame["altitude"].to_numpy(), reference["altitude"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(frame["beta"].to_numpy(), reference["beta"], rtol=0, atol=1e-9)
    metrics = run.metrics()
    assert metrics["max_abs_altitude_error"] == pytest.approx(np.max(np.abs(reference["altitude_error"])), abs=1e-9)
    figure = run.plot()
    assert len(figure.axes) == 8 and figure._suptitle.get_text().startswith("fig09: Figure 9")


def test_start_values_monolithic_and_the_discovery_helpers(packed_ssp):
    run = auv_cosim.simulate("fig07", ssp=packed_ssp, stop_time=2.0, monolithic=True,
                             start_values={"plant.slope": 0.3})
    assert run.parameters["plant"]["slope"] == 0.3 and run.settings.n_steps == 40
    scenarios = auv_cosim.list_scenarios(packed_ssp)
    assert scenarios["fig07"].startswith("Figure 7: inclined line")
    table = auv_cosim.parameter_table(packed_ssp)
    assert list(table.columns) == ["component", "name", "type", "default", "bound", "unit", "description"]
    u0 = table[table["name"] == "u0"].set_index("component")
    assert list(u0.index) == ["plant", "estimator", "controller"] and set(u0["unit"]) == {"m/s"}
    assert u0.loc["plant", "bound"] == 2.0


def test_a_missing_ssp_is_one_clear_error(tmp_path):
    from orchestrator.errors import UserError

    with pytest.raises(UserError, match=r"no such SSP; build it with `auv-cosim build`"):
        auv_cosim.simulate(ssp=tmp_path / "none.ssp")
