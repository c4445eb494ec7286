"""A jittered communication step (a rig's measured clock): bounded memory, cheap new steps, same numbers.

The estimators and the FW-LQG controller design a sampled filter per step.  Issue 16 found 2-56 ms per
doStep of the estimator and controller FMUs on a clock of 100 Hz +- 2.5 % and memory growing with every
distinct step.  Now: at most :data:`auv_cosim.step_cache.DEFAULT_CAPACITY` designs are kept (least
recently used out); the first step's filter is scipy's (a fixed-step run is bit for bit what it was)
and the others' Riccati equations are solved by doubling (10-20 times cheaper, the same solution to
1e-11); the designs run on one BLAS thread.  A state restored after evictions repeats its steps bit for
bit, since a design is a function of the step and the (saved) nominal step only.
"""

from __future__ import annotations

import math
import time
import tracemalloc

import numpy as np
import pytest
import scipy.linalg

from auv_cosim.estimation import doubling_dare, sampled_filter
from auv_cosim.parameters import make_controller, make_estimator
from auv_cosim.step_cache import DEFAULT_CAPACITY, StepCache, single_threaded_blas


def _jittered(n: int, seed: int = 7, resolution: int | None = None) -> list[float]:
    """Steps of a 100 Hz clock +- 2.5 % (optionally read to 10^-resolution s, so that values recur)."""
    h = 0.01 * (1.0 + 0.025 * np.random.default_rng(seed).uniform(-1.0, 1.0, n))
    return (np.round(h, resolution) if resolution else h).tolist()


def test_step_cache_keeps_the_steps_used_last():
    built = []
    cache = StepCache(lambda h: built.append(h) or h * 2.0, capacity=3)
    assert [cache(h) for h in (1.0, 2.0, 1.0, 3.0, 4.0)] == [2.0, 4.0, 2.0, 6.0, 8.0]
    assert built == [1.0, 2.0, 3.0, 4.0] and len(cache) == 3  # 2.0 was used least recently: out
    assert cache(1.0) == 2.0 and built[-1] == 4.0  # still kept
    assert cache(2.0) == 4.0 and built[-1] == 2.0  # built again
    with pytest.raises(ValueError, match="capacity=0"):
        StepCache(lambda h: h, capacity=0)


MODELS = {
    "estimator": lambda: (lambda e: (e.model, e.Q_o, e.R_o))(make_estimator({})),
    "fw_lqg": lambda: (lambda f: (f._model, f.design.Q_o, f.design.R_o))(
        make_controller({"kind": "fw_lqg", "output_feedback": 1}).fw),
}


@pytest.mark.parametrize("name", MODELS)
def test_doubling_solves_the_same_riccati_equation_as_scipy(name):
    model, Q_o, R_o = MODELS[name]()
    def residual(f):  # of the discrete Riccati equation, relative to the solution's size
        phi, q_d, c, r_d, p = f.Phi, f.Q_d, np.atleast_2d(model.C), f.R_d, f.P_prior
        r = phi @ p @ phi.T - phi @ p @ c.T @ np.linalg.solve(c @ p @ c.T + r_d, c @ p @ phi.T) + q_d - p
        return np.max(np.abs(r)) / np.max(np.abs(p))

    for h in (0.001, 0.0097, 0.01, 0.0103, 0.05, 0.2, 1.0):
        exact, fast = sampled_filter(model, Q_o, R_o, h), sampled_filter(model, Q_o, R_o, h, doubling=True)
        assert np.array_equal(fast.Phi, exact.Phi) and np.array_equal(fast.Q_d, exact.Q_d)
        scale = np.max(np.abs(exact.P_prior))
        # the same solution (to scipy's own error: at h = 1 ms its residual is 1e-13, doubling's 1e-16)
        tolerance = 1e-10 if h >= 0.05 else 1e-8
        assert np.max(np.abs(fast.P_prior - exact.P_prior)) <= tolerance * scale, h
        assert np.max(np.abs(fast.L - exact.L)) <= tolerance * np.max(np.abs(exact.L)), h
        assert residual(fast) <= max(1e-13, 2.0 * residual(exact)), h


def test_doubling_reports_no_convergence_instead_of_a_wrong_answer():
    a = np.eye(2) * 1.5  # unstable and unobservable through g = 0: no stabilising solution
    _x, iterations = doubling_dare(a, np.zeros((2, 2)), np.eye(2), 1e-15, 64)
    assert iterations == -1


def test_a_fixed_step_uses_scipys_filter_bit_for_bit_and_other_steps_doubling():
    estimator = make_estimator({"mode": "full_ekf"})
    estimator.step(0.05, 0.0, 0.1)
    assert estimator.nominal_step == 0.05
    reference = sampled_filter(estimator.model, estimator.Q_o, estimator.R_o, 0.05)
    assert np.array_equal(estimator.filter_for(0.05).P_prior, reference.P_prior)
    other = estimator.filter_for(0.0513)
    assert np.array_equal(other.P_prior,
                          sampled_filter(estimator.model, estimator.Q_o, estimator.R_o, 0.0513, doubling=True).P_prior)


@pytest.mark.parametrize("make", [lambda: make_estimator({"mode": "full_ekf"}),
                                  lambda: make_controller({"output_feedback": 1, "kind": "fw_lqg"})],
                         ids=["estimator", "fw_lqg"])
def test_memory_is_bounded_and_a_restored_state_repeats_after_evictions(make):
    component = make()
    steps = _jittered(DEFAULT_CAPACITY + 1200)

    def step(k, h):
        if hasattr(component, "fw"):
            component.step(h, 2.0, y=0.1 * math.cos(0.05 * k))
            return (component.beta, component.nu, component.beta_unsaturated, *component.fw.x3.tolist())[:5]
        return component.step(h, 0.01 * math.sin(0.1 * k), 0.1 * math.cos(0.05 * k))

    for k, h in enumerate(steps[:DEFAULT_CAPACITY]):
        step(k, h)
    cache = component._filters if hasattr(component, "_filters") else component.fw._steps
    assert len(cache) == DEFAULT_CAPACITY
    saved = component.get_state()
    first = np.empty((1200, 5))  # preallocated: the results must not count as memory the cache holds
    tracemalloc.start()
    for k, h in enumerate(steps[DEFAULT_CAPACITY:DEFAULT_CAPACITY + 600]):
        first[k] = step(DEFAULT_CAPACITY + k, h)
    traced_600 = tracemalloc.get_traced_memory()[0]  # the cache now holds 512 designs made while traced
    for k, h in enumerate(steps[DEFAULT_CAPACITY + 600:], start=600):
        first[k] = step(DEFAULT_CAPACITY + k, h)
    traced_1200 = tracemalloc.get_traced_memory()[0]
    tracemalloc.stop()
    assert len(cache) == DEFAULT_CAPACITY  # before: one design per distinct step, for ever
    # 600 more new designs, a few kB each (1.5-3 MB before), and memory stays where it was
    assert traced_1200 - traced_600 < 100_000, (traced_600, traced_1200)
    component.set_state(saved)
    again = np.empty((1200, 5))
    for k, h in enumerate(steps[DEFAULT_CAPACITY:]):
        again[k] = step(DEFAULT_CAPACITY + k, h)
    assert np.array_equal(again, first)  # designs made again after their eviction: the same numbers


def test_a_new_step_is_much_cheaper_than_a_scipy_design():
    model, Q_o, R_o = MODELS["estimator"]()
    sampled_filter(model, Q_o, R_o, 0.0101, doubling=True)  # numba's compilation, once

    def best(doubling: bool) -> float:
        times = []
        for repeat in range(3):
            started = time.perf_counter()
            with single_threaded_blas():
                for i in range(30):
                    sampled_filter(model, Q_o, R_o, 0.01 * (1.0 + 1e-4 * (i + 30 * repeat)), doubling=doubling)
            times.append((time.perf_counter() - started) / 30)
        return min(times)

    scipy_s, doubling_s = best(False), best(True)
    assert doubling_s * 2.0 < scipy_s, (scipy_s, doubling_s)


def test_designs_run_on_one_blas_thread_and_give_the_host_its_threads_back(monkeypatch):
    from auv_cosim import step_cache

    monkeypatch.delenv("OPENBLAS_NUM_THREADS", raising=False)
    scipy.linalg.expm(np.eye(2))
    step_cache._CONTROLS.clear()
    seen = []
    with single_threaded_blas():
        controls = step_cache._CONTROLS[0]
        seen = [get() for get, _set in controls]
    if not controls:
        pytest.skip("no OpenBLAS found in this process")
    assert seen == [1] * len(controls)
    assert all(get() >= 1 for get, _set in controls)


@pytest.mark.slow
def test_jittered_steps_through_the_fmus_are_cheap_and_memory_stays_flat(built_fmus):
    """estimator.fmu (full EKF) and controller.fmu (FW-LQG, output feedback) on a rig's clock through fmpy."""
    import resource

    from fmu_helpers import FmuInstance

    steps = _jittered(1500)
    for component, parameters, inputs in (
        ("estimator", {"mode": "full_ekf"}, ("altitude_deviation", "beta")),
        ("controller", {"kind": "fw_lqg", "output_feedback": 1}, ("altitude_deviation", "u")),
    ):
        fmu = FmuInstance(built_fmus[component], f"{component}_jitter", parameters)
        try:
            t, times, rss = 0.0, [], []
            for k, h in enumerate(steps):
                fmu.set(**{inputs[0]: 0.1 * math.cos(0.05 * k), inputs[1]: 2.0 if inputs[1] == "u" else 0.0})
                started = time.perf_counter()
                fmu.fmu.doStep(t, h)
                times.append(time.perf_counter() - started)
                t += h
                if k in (500, 1499):
                    with open("/proc/self/statm") as statm:  # resident pages now (not the process's peak)
                        rss.append(int(statm.read().split()[1]) * resource.getpagesize() // 1024)  # kB
        finally:
            fmu.close()
        mean_ms = 1e3 * float(np.mean(times[200:]))
        # measured on 2 busy cores: 0.3-1.5 ms (before: 6-48 ms); the bound leaves room for a loaded CI machine
        assert mean_ms < 10.0, f"{component}: {mean_ms:.2f} ms a jittered step"
        assert rss[1] - rss[0] < 8_000, f"{component}: RSS grew {rss[1] - rss[0]} kB over 1000 steps"
