"""One operating-speed knob: a bare parameter name sets every component that has it; u0 that disagree are said.

The speed loop drives the vehicle to controller.u0 (auv_cosim/controller.py,
PI on nu around the surge trim), so plant.u0 alone only sets the initial
speed: after 60 s the surge speed is the controller's u0, whatever the plant's.
"""

import re
import warnings

import numpy as np
import pytest

from orchestrator.cli import main as _main
from orchestrator.errors import ParameterWarning, UserError
from orchestrator.master import run_ssp


def main(argv) -> int:
    try:
        return _main([str(a) for a in argv])
    except SystemExit as exc:
        return exc.code


def test_bare_u0_sets_plant_estimator_and_controller(packed_ssp):
    with warnings.catch_warnings():
        warnings.simplefilter("error", ParameterWarning)  # agreeing speeds: no warning
        run = run_ssp(str(packed_ssp), scenario="fig03", start_values=[("u0", "3")], stop_time=60.0,
                      monolithic=True, progress=False)
    assert {c: run.parameters[c]["u0"] for c in ("plant", "estimator", "controller")} == {
        "plant": 3.0, "estimator": 3.0, "controller": 3.0}
    assert run.warnings == []
    assert abs(run["u"][-1] - 3.0) < 0.01  # the speed loop holds the new operating speed
    # a later qualified name still wins for its component
    mixed = run_ssp(str(packed_ssp), scenario="fig03", start_values=[("R_c", "50"), ("controller.R_c", "10")],
                    stop_time=1.0, monolithic=True, progress=False)
    assert mixed.parameters["estimator"]["R_c"] == 50.0 and mixed.parameters["controller"]["R_c"] == 10.0
    assert "R_c" not in mixed.parameters["plant"]  # the plant has no R_c


def test_plant_u0_alone_warns_once_and_the_vehicle_ends_at_the_controllers_speed(packed_ssp):
    with pytest.warns(ParameterWarning) as caught:
        run = run_ssp(str(packed_ssp), scenario="fig03", start_values={"plant.u0": 1.0}, stop_time=60.0,
                      monolithic=True, progress=False)
    assert len(caught) == 1 and run.warnings == [str(caught[0].message)]
    assert "plant.u0 = 1 m/s, estimator.u0 = 2 m/s, controller.u0 = 2 m/s disagree" in run.warnings[0]
    assert run["u"][0] == 1.0 and abs(run["u"][-1] - 2.0) < 0.01


def test_the_cli_prints_the_warning_as_one_line_and_refuses_an_unknown_bare_name(packed_ssp, tmp_path, capsys):
    rc = main(["simulate", packed_ssp, "--monolithic", "--stop-time", "1", "--start-values", "plant.u0", "1.5",
               "--output-file", tmp_path / "r.csv"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 0 and len(err) == 1 and err[0].startswith("auv-cosim simulate: warning: plant.u0 = 1.5 m/s")
    rc = main(["simulate", packed_ssp, "--monolithic", "--stop-time", "1", "--start-values", "u00", "1.5",
               "--output-file", tmp_path / "r.csv"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and err == ["auv-cosim simulate: error: --start-values: no component has a parameter 'u00'; "
                               "did you mean u0?"]
    with pytest.raises(UserError, match="not <component>.<parameter>"):  # an SSV keeps qualified names
        from orchestrator.master import parameter_list
        from orchestrator.ssp_files import Parameter, SystemDescription

        system = SystemDescription("", "s", [], [], [Parameter("u0", "Real", "1", "x.ssv")], set(), None)
        parameter_list(system, {}, None, [])


def test_a_sweep_over_bare_u0_gives_distinct_speeds_and_one_over_plant_u0_does_not(tmp_path, capsys):
    from orchestrator import sweep

    points = sweep.grid_points(["u0=1,2,3"])
    assert points[0] == {"plant.u0": 1.0, "estimator.u0": 1.0, "controller.u0": 1.0}
    plant_only = sweep.grid_points(["plant.u0=1,2,3"])
    finals = {}
    for label, grid in (("u0", points), ("plant.u0", plant_only)):
        specs = sweep.make_specs("fig03", grid, 60.0, 0.05, monolithic=True, trajectory_dir=tmp_path / label)
        table = sweep.ResultTable(tmp_path / f"{label}.parquet")
        counts = sweep.run_sweep(specs, table, serial=True, progress=False)
        assert counts["ok"] == 3
        finals[label] = [float(np.asarray(__import__("pandas").read_parquet(tmp_path / label / f"{s.run_id}.parquet")
                                          ["u"])[-1]) for s in specs]
        if label == "u0":
            assert sweep.speed_warning(specs) is None
        else:
            assert sweep.speed_warning(specs).startswith("2 of 3 runs: plant.u0 = 1 m/s")
    np.testing.assert_allclose(finals["u0"], [1.0, 2.0, 3.0], atol=0.01)
    np.testing.assert_allclose(finals["plant.u0"], [2.0, 2.0, 2.0], atol=0.01)
    with pytest.raises(sweep.SweepError, match="no component has it"):
        sweep.grid_points(["speed=1,2"])


def test_the_sweep_cli_warns_about_plant_u0(tmp_path, capsys):
    rc = main(["sweep", "--scenario", "fig03", "--grid", "plant.u0=1,2", "--stop-time", "1", "--monolithic",
               "--serial", "--no-progress", "-o", tmp_path / "s.parquet"])
    captured = capsys.readouterr()
    assert rc == 0 and "2 runs: 0 already done, 2 ok" in captured.out
    assert re.fullmatch(r"auv-cosim sweep: warning: 1 of 2 runs: plant\.u0 = 1 m/s, .* disagree: .*\n", captured.err)
