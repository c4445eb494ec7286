"""Altimeter faults in the plant, the run-stopping checks and the fault scenarios (docs/faults.md)."""

import functools
import math
import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from auv_cosim.closed_loop import SIGNAL_NAMES, iterate_reference, run_reference
from auv_cosim.faults import (
    AltimeterFaultConfig,
    AltimeterFaults,
    CollisionDetected,
    NonFiniteSignal,
    RunStopped,
    check_collision,
    check_finite,
)
from auv_cosim.parameters import defaults, make_controller, make_estimator, make_plant
from auv_cosim.scenarios import load_scenario
from auv_cosim.vehicle import VehicleParams, trim_propeller_rate

H = 0.05
NU_TRIM = trim_propeller_rate(VehicleParams(), 2.0)


def _drive(plant, steps, h=H):
    """(time, altitude_valid, measured y, true y) at the communication points, open loop at trim."""
    out = [(plant.time, plant.altitude_valid, plant.altitude_deviation + plant.config.y_d, plant.altitude)]
    for _ in range(steps):
        plant.step(h, 0.0, NU_TRIM)
        out.append((plant.time, plant.altitude_valid, plant.altitude_deviation + plant.config.y_d, plant.altitude))
    return np.array(out)


def test_fault_parameters_are_plant_schema_entries_with_no_fault_defaults():
    plant_defaults = defaults("plant")
    for name in ("altimeter_sample_period", "max_range", "dropout_rate", "dropout_duration",
                 "outlier_probability", "fault_seed"):
        assert name in plant_defaults
    for name in ("altimeter_sample_period", "max_range", "dropout_rate", "dropout_duration", "outlier_probability"):
        assert plant_defaults[name] == 0.0


def test_default_plant_reports_every_sample_valid_and_exact():
    rows = _drive(make_plant({}), 40)
    assert np.all(rows[:, 1] == 1.0)
    # No noise, no faults: the measured altitude is the true one (to the rounding of y - y_d + y_d).
    np.testing.assert_allclose(rows[:, 2], rows[:, 3], rtol=0, atol=1e-12)


def test_scheduled_dropout_flags_the_window_and_holds_the_last_return():
    rows = _drive(make_plant({"dropout_start": 0.5, "dropout_duration": 0.3}), 30)
    t, valid, measured, true = rows.T
    in_window = (t >= 0.5 - 1e-9) & (t < 0.8 - 1e-9)
    assert in_window.sum() == 6  # 0.50, 0.55, ..., 0.75
    np.testing.assert_array_equal(valid, np.where(in_window, 0.0, 1.0))
    last_valid = np.flatnonzero(~in_window & (t < 0.5))[-1]
    np.testing.assert_allclose(measured[in_window], true[last_valid], atol=1e-12)
    np.testing.assert_allclose(measured[~in_window], true[~in_window], atol=1e-12)


def test_slow_altimeter_samples_and_holds_at_its_own_period():
    rows = _drive(make_plant({"altimeter_sample_period": 0.2}), 40)  # 4 communication steps per sample
    t, valid, measured, true = rows.T
    k = np.arange(len(t))
    np.testing.assert_array_equal(valid, (k % 4 == 0).astype(float))
    held_from = 4 * (k // 4)
    np.testing.assert_allclose(measured, true[held_from], atol=1e-12)


def test_returns_beyond_the_maximum_range_are_invalid():
    # Start 2 m above y_d on a level floor; open loop at trim the vehicle keeps an altitude near 12 m,
    # so a range limit between the extremes of the run splits the samples.
    probe = _drive(make_plant({"seabed_kind": "line", "slope": 0.0, "altitude_offset": 2.0}), 200)
    limit = float(np.median(probe[:, 3]))
    rows = _drive(make_plant({"seabed_kind": "line", "slope": 0.0, "altitude_offset": 2.0, "max_range": limit}), 200)
    np.testing.assert_array_equal(rows[:, 1], (rows[:, 3] <= limit).astype(float))
    assert 0 < rows[:, 1].sum() < len(rows)


def test_random_dropouts_cover_the_renewal_fraction_of_time():
    # Alternating renewal process: up times of mean 1/rate, down times of mean D, so the
    # long-run fraction of time in dropout is rate D / (1 + rate D); the onset is tested
    # once per step, which adds about h/2 to each up time.
    rate, mean = 0.5, 1.0
    faults = AltimeterFaults(AltimeterFaultConfig(dropout_rate=rate, dropout_mean_duration=mean, fault_seed=7))
    h, n = 0.05, 200_000
    down = 0
    for k in range(1, n + 1):
        t = k * h
        faults.advance(t, h)
        down += faults.in_dropout(t)
    up_mean = h / (-math.expm1(-rate * h))
    expected = (mean + h / 2) / (up_mean + mean + h / 2)
    assert down / n == pytest.approx(expected, rel=0.05)


def test_outliers_have_the_set_probability_magnitude_and_both_signs():
    p, magnitude = 0.02, 7.5
    faults = AltimeterFaults(AltimeterFaultConfig(outlier_probability=p, outlier_magnitude=magnitude, fault_seed=3))
    offsets = np.array([faults.corrupt(0.0, 10.0, 10.0)[1] - 10.0 for _ in range(100_000)])
    spikes = offsets[offsets != 0.0]
    assert set(np.abs(spikes)) == {magnitude}
    n = len(offsets)
    assert abs(len(spikes) - p * n) < 4 * math.sqrt(n * p * (1 - p))  # binomial, 4 sigma
    assert abs((spikes > 0).mean() - 0.5) < 4 * 0.5 / math.sqrt(len(spikes))


def test_faults_are_reproducible_from_the_seed_and_independent_of_the_noise():
    cfg = {"outlier_probability": 0.1, "dropout_rate": 0.3, "noise_std": 0.2, "seed": 4, "fault_seed": 9}
    a, b = _drive(make_plant(cfg), 200), _drive(make_plant(cfg), 200)
    np.testing.assert_array_equal(a, b)
    # The same faults with another noise seed: identical validity pattern and spikes at the same points.
    c = _drive(make_plant(dict(cfg, seed=5)), 200)
    np.testing.assert_array_equal(a[:, 1], c[:, 1])
    spikes_a = np.abs(a[:, 2] - a[:, 3]) > 3.0
    spikes_c = np.abs(c[:, 2] - c[:, 3]) > 3.0
    np.testing.assert_array_equal(spikes_a, spikes_c)


def test_plant_state_restore_includes_the_fault_generator():
    plant = make_plant({"outlier_probability": 0.2, "dropout_rate": 0.5, "noise_std": 0.1,
                        "altimeter_sample_period": 0.1})
    _drive(plant, 37)
    saved = plant.get_state()
    first = _drive(plant, 100)
    plant.set_state(saved)
    np.testing.assert_array_equal(_drive(plant, 100), first)


@pytest.mark.parametrize("name, value, allowed", [
    ("dropout_rate", -0.1, ">= 0"),
    ("dropout_mean_duration", 0.0, "> 0"),
    ("outlier_probability", 1.5, "[0, 1]"),
    ("outlier_magnitude", -1.0, ">= 0"),
    ("max_range", -5.0, ">= 0"),
    ("altimeter_sample_period", -0.01, ">= 0"),
    ("fault_seed", -1, ">= 0"),
])
def test_bad_fault_parameters_are_refused_naming_the_parameter(name, value, allowed):
    with pytest.raises(ValueError, match=rf"{name}=.*{re.escape(allowed)}"):
        make_plant({name: value})


# -- the run-stopping checks ---------------------------------------------------------------------

def test_check_collision_stops_at_zero_clearance_with_time_position_and_altitude():
    check_collision(1.0, 2.0, 1e-9)  # still clear
    with pytest.raises(CollisionDetected, match=r"t=12\.5 s, x=40\.25 m \(altitude 0 m\)") as info:
        check_collision(12.5, 40.25, 0.0)
    assert (info.value.time, info.value.x, info.value.altitude) == (12.5, 40.25, 0.0)


def test_check_finite_names_component_and_variable():
    check_finite("plant", ("a", "b"), (1.0, 2.0))
    check_finite("plant", ("a", "b"), (1e308, 1e308))  # the fast path overflows; no culprit, no stop
    with pytest.raises(NonFiniteSignal, match=r"divergence: estimator\.k_hat = inf at t=3 s"):
        check_finite("estimator", ("w_hat", "k_hat"), (0.0, math.inf), 3.0)
    with pytest.raises(NonFiniteSignal, match=r"controller\.beta = nan"):
        check_finite({"beta": "controller"}, ("beta",), (math.nan,))


def test_reference_run_stops_at_the_collision_and_keeps_the_rows_so_far():
    # Figure 32 (controller model with halved hydrodynamics, linear estimator) hits the floor.
    _d, v = load_scenario("fig32")
    with pytest.raises(CollisionDetected) as info:
        run_reference(v["plant"], v["estimator"], v["controller"], 100.0, H)
    res = info.value.results
    assert set(res) == {"time", *SIGNAL_NAMES}
    assert res["altitude"][-1] <= 0.0 and np.all(res["altitude"][:-1] > 0.0)
    assert res["time"][-1] == pytest.approx(info.value.time)
    assert info.value.x == res["x_c"][-1]
    assert f"t={res['time'][-1]:.6g} s" in str(info.value)
    # Without the stop the same rows come first (the check only stops, it changes nothing).
    rows = []
    for row in iterate_reference(v["plant"], v["estimator"], v["controller"], res["time"][-1] + H, H,
                                 stop_at_collision=False):
        rows.append(row)
    np.testing.assert_array_equal(np.array(rows)[: len(res["time"]), 4], res["altitude"])


def test_reference_run_stops_on_nan_naming_the_controller(monkeypatch):
    from auv_cosim.controller import Controller

    original = Controller.step
    calls = []

    def step(self, h, u, **kw):  # the 21st step (ending at t = 1.05 s) returns a NaN wing angle
        beta, nu = original(self, h, u, **kw)
        calls.append(None)
        return (math.nan if len(calls) == 21 else beta), nu

    monkeypatch.setattr(Controller, "step", step)
    with pytest.raises(NonFiniteSignal, match=r"controller\.beta = nan at t=1\.05 s") as info:
        run_reference({}, {}, {}, 5.0, H)
    assert len(info.value.results["time"]) == 22 and math.isnan(info.value.results["beta"][-1])
    assert isinstance(info.value, RunStopped)


# -- fault scenarios: the headline case survives ---------------------------------------------------

def _run_scenario(name, **estimator_overrides):
    _d, v = load_scenario(name)
    return run_reference(v["plant"], dict(v["estimator"], **estimator_overrides), v["controller"], 100.0, H)


@pytest.fixture(scope="module")
def nominal_fig07():
    return _run_scenario("fig07")


@pytest.mark.slow
@pytest.mark.parametrize("name, max_deviation", [
    ("fault_dropout", 4.0), ("fault_outliers", 2.0), ("fault_combined", 6.0)])
def test_fault_scenarios_never_touch_the_floor(name, max_deviation, nominal_fig07):
    res = _run_scenario(name)
    assert len(res["time"]) == 2001  # ran to the stop time
    assert res["altitude"].min() > 0.0
    assert np.abs(res["altitude_error"]).max() < max_deviation
    # After the transient (t > 30 s) the faulty run settles within 0.5 m of the nominal one.
    late = res["time"] > 30.0
    assert np.abs(res["altitude_error"][late] - nominal_fig07["altitude_error"][late]).max() < 0.5


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # the ungated EKF overflows on its way to NaN
def test_outlier_scenario_rejects_every_spike_and_diverges_without_the_gate():
    _d, v = load_scenario("fault_outliers")
    plant, estimator = make_plant(v["plant"]), make_estimator(v["estimator"])
    controller = make_controller(v["controller"])
    beta, nu, spikes = controller.beta, controller.nu, 0
    for _ in range(2000):
        plant.step(H, beta, nu)
        if plant.altitude_valid and abs(plant.altitude_deviation - (plant.altitude - plant.config.y_d)) > 5.0:
            spikes += 1
        x_hat = estimator.step(H, beta, plant.altitude_deviation, plant.altitude_valid)
        beta, nu = controller.step(H, plant.u, x_hat=x_hat)
    # Spikes of 10 m against sqrt(S) ~ 1.45 m: every one is far beyond the 3-sigma gate; nothing else is.
    assert spikes > 5 and estimator.rejected_count == spikes
    assert estimator.invalid_count == 0
    # Without the gate the spikes reach the EKF: it diverges (NaN) or at least deviates more.
    gated = _run_scenario("fault_outliers")
    try:
        ungated = _run_scenario("fault_outliers", innovation_gate=0.0)
    except RunStopped:
        return
    assert np.abs(ungated["altitude_error"]).max() > np.abs(gated["altitude_error"]).max() + 0.5



# -- property: faults touch the measurement only ---------------------------------------------------

@settings(max_examples=25, deadline=None)
@given(period=st.sampled_from([0.0, 0.05, 0.1, 0.15, 0.3]), rate=st.floats(0.0, 2.0),
       mean=st.floats(0.05, 1.0), start=st.floats(0.0, 1.0), duration=st.floats(0.0, 1.0),
       probability=st.floats(0.0, 0.5), magnitude=st.floats(0.0, 20.0), seed=st.integers(0, 2**31 - 1))  # the FMI Integer range
def test_faults_change_the_measurement_only_and_hold_it_when_invalid(period, rate, mean, start, duration,
                                                                      probability, magnitude, seed):
    faults = {"altimeter_sample_period": period, "dropout_rate": rate, "dropout_mean_duration": mean,
              "dropout_start": start, "dropout_duration": duration, "outlier_probability": probability,
              "outlier_magnitude": magnitude, "fault_seed": seed}
    clean = _clean_run()
    rows = _drive(make_plant(faults), 30)
    np.testing.assert_array_equal(rows[:, 3], clean[:, 3])  # same true altitude: the vehicle never sees faults
    valid = rows[:, 1] == 1.0
    measured = rows[:, 2]
    # Invalid points repeat the previous measurement; valid ones are the truth or the truth +- magnitude.
    held = ~valid[1:]
    np.testing.assert_array_equal(measured[1:][held], measured[:-1][held])
    offsets = np.abs(measured[valid] - rows[valid, 3])
    assert np.all((offsets < 1e-9) | (np.abs(offsets - magnitude) < 1e-9))


@functools.lru_cache(maxsize=1)
def _clean_run():
    return _drive(make_plant({}), 30)


@pytest.mark.slow
def test_cosimulation_of_the_combined_faults_equals_the_reference(packed_ssp):
    """The FMUs carry altitude_valid through the SSD: the co-simulation equals run_reference under faults."""
    from orchestrator.master import run_ssp

    cosim = run_ssp(str(packed_ssp), scenario="fault_combined", stop_time=10.0, progress=False)
    _d, v = load_scenario("fault_combined")
    ref = run_reference(v["plant"], v["estimator"], v["controller"], 10.0, H)
    for name in ("altitude", "altitude_deviation", "beta", "k_hat", "x_f_hat"):
        np.testing.assert_allclose(np.asarray(cosim[name]), ref[name], rtol=0, atol=1e-9, err_msg=name)
    # The faults are active in this window: the 2 s dropout at the start holds the measurement.
    held = ref["altitude_deviation"][1:40]
    assert np.all(held == held[0])


@pytest.mark.slow
def test_estimator_fmu_counts_invalid_and_rejected_samples(built_fmus):
    from fmu_helpers import FmuInstance

    est = FmuInstance(built_fmus["estimator"], "estimator", {"mode": "linear"})
    lib = make_estimator({"mode": "linear"})
    try:
        for k, (y, valid) in enumerate([(0.1, 1.0), (0.0, 0.0), (50.0, 1.0), (0.2, 1.0)]):
            est.set(altitude_deviation=y, beta=0.01, altitude_valid=valid)
            est.fmu.doStep(k * H, H)
            lib.step(H, 0.01, y, bool(valid))
        counts = est.get("invalid_count", "rejected_count", "normalised_innovation", "k_hat")
        assert counts == [1.0, 1.0, lib.normalised_innovation, lib.x_hat[3]]
    finally:
        est.close()
