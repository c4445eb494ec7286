"""The Gauss-Seidel master: equality with the in-process reference, timing, parameters, recording, aborts."""

from __future__ import annotations

import csv
import time

import numpy as np
import pytest

from auv_cosim.closed_loop import SIGNAL_NAMES, run_reference
from auv_cosim.scenarios import load_scenario
from orchestrator.errors import CollisionError, UserError
from orchestrator.master import COLUMNS, FmuSystem, run_ssp


def _reference(name: str, stop_time: float, step: float, overrides: dict | None = None) -> dict:
    """run_reference with the scenario as the scenario developer's reader sees it (not through the SSP)."""
    _description, values = load_scenario(name)
    for full, value in (overrides or {}).items():
        component, _, parameter = full.partition(".")
        values[component][parameter] = value
    return run_reference(values["plant"], values["estimator"], values["controller"], stop_time, step)


def _max_diff(a: dict, b: dict) -> float:
    return max(float(np.max(np.abs(np.asarray(a[k]) - np.asarray(b[k])))) for k in COLUMNS)


@pytest.mark.slow
def test_cosimulation_equals_monolithic_and_reference_to_1e9_on_every_signal(packed_ssp):
    cosim = run_ssp(str(packed_ssp), stop_time=30.0)  # default: the SSD-bound set, fig07
    mono = run_ssp(str(packed_ssp), stop_time=30.0, monolithic=True)
    reference = _reference("fig07", 30.0, 0.05)
    assert cosim.scenario == mono.scenario == "fig07"
    assert set(COLUMNS) == {"time", *SIGNAL_NAMES} and len(cosim["time"]) == 601
    assert _max_diff(cosim, mono) <= 1e-9
    assert _max_diff(cosim, reference) <= 1e-9
    # The run is not trivial: the headline transient is there (paper Fig. 7(b): about 1.5 m).
    assert 0.5 < np.max(np.abs(cosim["altitude_error"])) < 3.0
    # No needless delay: the beta recorded at t_k is K x_hat(t_k) of the *same* instant (Eq. 20), i.e. the
    # controller stepped after the estimator within the step; K from the design library, not from the FMU.
    from auv_cosim.lqg import DesignParams, lqg_ltr_design
    from auv_cosim.vehicle import VehicleParams

    K = lqg_ltr_design(VehicleParams(), DesignParams()).K.ravel()  # fig07's design values are the defaults
    x_hat = np.column_stack([cosim[c] for c in ("w_hat", "q_hat", "theta_hat", "k_hat", "x_f_hat")])
    beta = np.clip(x_hat @ K, -np.radians(90.0), np.radians(90.0))
    assert np.max(np.abs(cosim["beta"][1:] - beta[1:])) < 1e-12
    assert np.max(np.abs(cosim["beta"][2:] - beta[1:-1])) > 1e-3  # a one-step-late beta would not match


@pytest.mark.slow
def test_other_scenario_and_start_values_reach_the_fmus(packed_ssp):
    overrides = {"plant.slope": 0.3, "controller.R_c": 10.0, "estimator.R_c": 10.0}
    cosim = run_ssp(str(packed_ssp), scenario="fig08", start_values=overrides, stop_time=10.0, output_interval=0.25)
    reference = _reference("fig08", 10.0, 0.05, overrides)
    assert cosim.scenario == "fig08"
    assert _max_diff(cosim, {k: v[::5] for k, v in reference.items()}) <= 1e-9
    assert cosim.parameters["plant"]["slope"] == 0.3


def test_time_stamps_are_k_times_h_and_the_output_interval_a_subsample(packed_ssp):
    full = run_ssp(str(packed_ssp), stop_time=3.0, step_size=0.1, monolithic=True)
    sub = run_ssp(str(packed_ssp), stop_time=3.0, step_size=0.1, output_interval=0.4, monolithic=True)
    assert np.array_equal(full["time"], np.arange(31) * 0.1)  # integer counting, no accumulated sum
    k = list(range(0, 31, 4)) + [30]  # every 4th step, and the stop time
    assert np.array_equal(sub["time"], full["time"][k])
    assert _max_diff(sub, {c: v[k] for c, v in full.items()}) == 0.0


@pytest.mark.slow
def test_outputs_are_propagated_after_initialisation_no_zero_start(packed_ssp):
    from auv_cosim.controller import trim_propeller_rate
    from auv_cosim.vehicle import VehicleParams

    r = run_ssp(str(packed_ssp), stop_time=0.5)
    nu_trim = trim_propeller_rate(VehicleParams(), 2.0)
    assert nu_trim > 1.0 and r["nu"][0] == pytest.approx(nu_trim, rel=1e-12)
    # With nu held at 0 over the first step the surge speed would fall; at trim it stays at u0.
    assert abs(r["u"][1] - 2.0) < 1e-6
    assert r["beta"][0] == 0.0


@pytest.mark.slow
def test_c_step_and_python_step_give_the_same_run(packed_ssp, monkeypatch):
    """orchestrator/_stepper.c and FmuSystem._step_python: the same calls in the same order, to the bit."""
    from orchestrator import master

    if master._c_stepper() is None:
        pytest.skip("orchestrator._stepper not built")
    c_run = run_ssp(str(packed_ssp), scenario="fig07", stop_time=5.0, progress=False)
    monkeypatch.setenv(master.STEPPER_VARIABLE, "python")
    python_run = run_ssp(str(packed_ssp), scenario="fig07", stop_time=5.0, progress=False)
    assert c_run.fmi_time_s["stepper"] == "c" and python_run.fmi_time_s["stepper"] == "python"
    assert len(c_run["time"]) == 101
    assert _max_diff(c_run, python_run) == 0.0
    # untraced, the C step reads no clock; traced (the benchmarks), it sums the time inside each FMI
    # function: all of it inside the run, doStep the largest
    assert [c_run.fmi_time_s[f] for f in master.STEP_FUNCTIONS] == [0.0, 0.0, 0.0]
    monkeypatch.delenv(master.STEPPER_VARIABLE)
    untraced_run = master.FmuSystem.run

    def traced_run(self, k_first, k_stop, h, n_steps, every, rows, trace=None):
        return untraced_run(self, k_first, k_stop, h, n_steps, every, rows, np.zeros((k_stop - k_first, 4)))

    monkeypatch.setattr(master.FmuSystem, "run", traced_run)
    traced = run_ssp(str(packed_ssp), scenario="fig07", stop_time=5.0, progress=False)
    assert _max_diff(c_run, traced) == 0.0
    inside = traced.fmi_time_s
    assert inside["stepper"] == "c"
    assert 0.0 < inside["fmi2SetReal"] < inside["fmi2DoStep"] < traced.wall_time_s
    assert 0.0 < inside["fmi2GetReal"] < inside["fmi2DoStep"]


def _instantiated_fmus(packed_ssp, tmp_path, monkeypatch, stepper: str) -> FmuSystem:
    """The SSP's FMUs with the default scenario, instantiated for 10 s, stepped by ``stepper`` (skip if not built)."""
    from orchestrator import master
    from orchestrator.master import parameter_list, typed_values
    from orchestrator.ssp_files import open_ssp, read_ssd

    if stepper == "c" and master._c_stepper() is None:
        pytest.skip("orchestrator._stepper not built")
    monkeypatch.setenv(master.STEPPER_VARIABLE, stepper)
    system = read_ssd(open_ssp(str(packed_ssp), str(tmp_path / "ssp")))
    fmus = FmuSystem(system, str(tmp_path))
    _name, params = parameter_list(system, {}, None, None)
    fmus.instantiate(typed_values(params, fmus.parameter_types()), 10.0)
    return fmus


@pytest.mark.slow
@pytest.mark.parametrize("stepper", ["c", "python"])
def test_refused_step_names_the_fmu_and_its_message(packed_ssp, tmp_path, monkeypatch, stepper):
    """A NaN reaching the plant's input: its fmi2DoStep returns fmi2Error; the failure names the plant."""
    from fmpy.fmi1 import FMICallException

    fmus = _instantiated_fmus(packed_ssp, tmp_path, monkeypatch, stepper)
    try:
        assert fmus.stepper == stepper
        assert fmus.step(0.0, 0.05) is True
        plant = next(s for s in fmus.slaves if s.name == "plant")
        fmus.buffer[plant.in_src[0]] = float("nan")  # the controller's beta, as the plant will read it
        with pytest.raises(FMICallException) as caught:
            fmus.step(0.05, 0.05)
        assert caught.value.status == 3  # fmi2Error (the status shim), not fmi2Discard
        error = fmus.failure(caught.value, 0.05)
        assert "plant" in str(error) and "doStep at t=0.05 s failed" in str(error)
        assert "not a finite number" in str(error)
    finally:
        fmus.free()
def test_unknown_scenario_parameter_and_bad_values_are_user_errors(packed_ssp, tmp_path):
    out = tmp_path / "r.csv"
    cases = [
        (dict(scenario="fig99"), "unknown scenario 'fig99'; known scenarios: .*fig07, fig08"),
        (dict(start_values={"plant.slop": 0.3}), "plant has no parameter 'slop'; did you mean plant.slope"),
        (dict(start_values={"vehicle.slope": 0.3}), "not <component>.<parameter>"),
        (dict(start_values=[("plant.slope", "steep")]), "plant.slope='steep' is not a finite number"),
        (dict(start_values=[("plant.seed", "1.5")]), "plant.seed='1.5' is not an integer"),
        (dict(stop_time=0.0), "stop time 0.0 must be a finite number > 0"),
        (dict(stop_time=-1.0), "must be a finite number > 0"),
        (dict(stop_time=1.0, step_size=0.3), "not a whole number of communication steps"),
        (dict(stop_time=1.0, output_interval=0.07), "output interval 0.07 s is not a whole number"),
    ]
    for kwargs, message in cases:
        with pytest.raises(UserError, match=message if ".*" in message else message.replace("(", r"\(").replace(".", r"\.")):
            run_ssp(str(packed_ssp), output_file=str(out), monolithic=True, **kwargs)
        assert list(tmp_path.iterdir()) == []  # nothing written, not even a partial file


def test_unknown_parameter_is_caught_against_the_fmu_too(packed_ssp, tmp_path):
    with pytest.raises(UserError, match="controller has no parameter 'R_x'"):
        run_ssp(str(packed_ssp), start_values={"controller.R_x": 1.0}, output_file=str(tmp_path / "r.csv"))
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_value_the_fmu_refuses_fails_at_initialisation_with_its_message(packed_ssp, tmp_path):
    # The FMU reports a bad value through its logger (status OK); the master turns it into one line.
    with pytest.raises(UserError, match="plant: initialisation failed: .*seabed kind 'moon' is not one of line"):
        run_ssp(str(packed_ssp), start_values={"plant.seabed_kind": "moon"}, output_file=str(tmp_path / "r.csv"))
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow
@pytest.mark.parametrize("stepper", ["c", "python"])
def test_run_records_the_rows_it_should_and_stops_at_a_refusal(packed_ssp, tmp_path, monkeypatch, stepper):
    """FmuSystem.run: rows at multiples of ``every`` and at the last step, a full row block, a refused step."""
    fmus = _instantiated_fmus(packed_ssp, tmp_path, monkeypatch, stepper)
    h = 0.05
    try:
        assert fmus.stepper == stepper
        rows, trace = np.full((10, len(COLUMNS)), np.nan), np.zeros((5, 4))
        assert fmus.run(0, 5, h, 100, 2, rows, trace) == (0, 5, 2)  # steps 2 and 4 recorded
        assert rows[0, 0] == 2 * h and rows[1, 0] == 4 * h and np.isnan(rows[2:]).all()
        assert np.all(np.diff(trace[:, 0]) > 0.0)
        if stepper == "c":  # the C step times its doStep calls (the Python step leaves 0)
            assert np.all(trace[:, 1:] > 0.0)
            assert np.all(trace[:, 1:].sum(axis=1) < np.diff(np.append(trace[:, 0], time.perf_counter())))
            # doStep takes longer than setReal (the median of the 5 steps: one preempted call on a shared
            # machine must not decide it)
            assert np.median(trace[:, 2]) > np.median(trace[:, 1])
        assert fmus.run(5, 6, h, 6, 4, rows) == (0, 6, 1)  # the last step is recorded whatever every is
        assert tuple(rows[0].tolist()) == fmus.row(6 * h)
        assert fmus.run(6, 20, h, 100, 1, rows[:3]) == (0, 9, 3)  # stops when the rows are full
        assert rows[2, 0] == 9 * h
        plant = next(s for s in fmus.slaves if s.name == "plant")
        fmus.buffer[plant.in_src[0]] = float("nan")  # the controller's beta, as the plant will read it
        assert fmus.run(9, 20, h, 100, 1, rows) == (2, 9, 0)  # refused at step 9, no row
        assert fmus.refusal.status == 3 and fmus.failed is plant
        assert "not a finite number" in str(fmus.failure(fmus.refusal, 9 * h))
    finally:
        fmus.free()


def _read_csv(path):
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    return rows[0], np.array(rows[1:], dtype=float)


def test_interrupted_run_keeps_a_complete_partial_file_and_not_the_final_name(packed_ssp, tmp_path, monkeypatch):
    import orchestrator.master as master
    from auv_cosim import closed_loop

    reference = _reference("fig07", 2.0, 0.05)
    original = closed_loop.iterate_reference

    def interrupted(*args, **kwargs):
        for k, row in enumerate(original(*args, **kwargs)):
            if k == 40:
                raise KeyboardInterrupt
            yield row

    monkeypatch.setattr(closed_loop, "iterate_reference", interrupted)
    out = tmp_path / "results" / "run.csv"
    with pytest.raises(KeyboardInterrupt):
        master.run_ssp(str(packed_ssp), stop_time=10.0, output_file=str(out), monolithic=True)
    assert not out.exists()
    header, table = _read_csv(str(out) + ".partial")
    assert tuple(header) == COLUMNS and table.shape == (40, len(COLUMNS))
    assert table[-1, 0] == pytest.approx(39 * 0.05)
    assert np.allclose(table[:, 1:], np.column_stack([reference[c] for c in SIGNAL_NAMES])[:40], rtol=0, atol=1e-12)


def test_completed_run_replaces_the_output_and_removes_the_partial(packed_ssp, tmp_path):
    out = tmp_path / "run.csv"
    out.write_text("old\n")
    r = run_ssp(str(packed_ssp), stop_time=1.0, output_file=str(out), monolithic=True)
    header, table = _read_csv(out)
    assert tuple(header) == COLUMNS and table.shape == (21, len(COLUMNS))
    assert np.array_equal(table[:, COLUMNS.index("altitude_error")], r["altitude_error"])  # repr round-trips
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.csv"]


def test_collision_stops_with_exit_code_3_and_keeps_the_rows(packed_ssp, tmp_path):
    out = tmp_path / "c.csv"
    # Start 0.5 m above the 0.5 rad slope: the initial transient (about 1.5 m down) hits the floor.
    start = {"plant.altitude_offset": -9.5}
    with pytest.raises(CollisionError) as info:
        run_ssp(str(packed_ssp), start_values=start, stop_time=30.0, output_file=str(out), monolithic=True)
    assert info.value.exit_code == 3 and "kept in" in str(info.value)
    _header, table = _read_csv(str(out) + ".partial")
    altitude = table[:, COLUMNS.index("altitude")]
    assert altitude[-1] <= 0.0 and np.all(altitude[:-1] > 0.0)
    assert not out.exists()


def test_progress_bar_only_on_a_terminal_and_after_the_delay(packed_ssp, monkeypatch):
    import io

    import orchestrator.master as master

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    for tty, delay, shown in ((True, 0.0, True), (True, 60.0, False), (False, 0.0, False)):
        stream = Terminal() if tty else io.StringIO()
        monkeypatch.setattr(master.sys, "stderr", stream)
        monkeypatch.setattr(master, "PROGRESS_DELAY_S", delay)
        run_ssp(str(packed_ssp), stop_time=5.0, monolithic=True)
        assert ("step/s" in stream.getvalue() or "s/step" in stream.getvalue()) is shown, (tty, delay)
