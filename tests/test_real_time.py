"""``simulate --real-time [FACTOR]``: the macro steps paced against the wall clock (orchestrator/pacing.py)."""

from __future__ import annotations

import math
import time

import numpy as np
import pandas as pd
import pytest

from orchestrator.cli import main
from orchestrator.master import run_ssp
from orchestrator.pacing import SPIN_S, RealTimePacer, check_factor


class FakeClock:
    """A clock the test moves: ``sleep`` advances it, ``work`` is time spent stepping."""

    def __init__(self):
        self.now = 100.0
        self.slept = []

    def __call__(self):
        return self.now

    def sleep(self, seconds):
        # a sleep that wakes at the step's time (the pacer sleeps to SPIN_S before it, then spins)
        self.slept.append(seconds)
        self.now += seconds + SPIN_S

    def work(self, seconds):
        self.now += seconds


def paced(durations, factor=1.0, h=0.05):
    """Run the pacer over steps of the given wall durations on a fake clock: (report, step start times)."""
    clock = FakeClock()
    pacer = RealTimePacer(factor, h, clock=clock, sleep=clock.sleep)
    starts = []
    for k, duration in enumerate(durations):
        pacer.wait(k)
        starts.append(clock.now)
        clock.work(duration)
        pacer.finished(k)
    return pacer.report(), starts


def test_steps_start_on_an_absolute_schedule_after_the_first():
    report, starts = paced([0.2, 0.01, 0.01, 0.01], factor=1.0)
    # the first step (0.2 s: the sampled filters' design) runs before the schedule; step 1 starts at its end
    assert starts[1] == pytest.approx(starts[0] + 0.2)
    assert np.diff(starts[1:]) == pytest.approx([0.05, 0.05])
    assert report.first_step_s == pytest.approx(0.2)
    assert (report.steps, report.overruns) == (3, 0)
    assert report.worst_lateness_s == pytest.approx(0.01 - 0.05)
    assert report.worst_step_s == pytest.approx(0.01)
    assert report.budget_s == 0.05


def test_an_overrun_is_counted_and_the_schedule_is_not_shifted():
    # step 2 takes 0.12 s (2.4 budgets): steps 3 and 4 start at once, step 5 is back on the schedule
    report, starts = paced([0.0, 0.01, 0.12, 0.01, 0.01, 0.01, 0.01])
    origin = starts[1] - 0.05
    assert starts[3] == pytest.approx(starts[2] + 0.12)  # late: at once after the long step
    assert starts[5] == pytest.approx(origin + 5 * 0.05)  # back on t_0 + k h
    assert starts[6] == pytest.approx(origin + 6 * 0.05)
    assert report.overruns == 2  # step 2 (0.07 s late) and step 3 (0.03 s late); step 4 ended in time
    assert report.worst_lateness_s == pytest.approx(0.12 - 0.05)
    assert report.worst_start_delay_s == pytest.approx(0.12 - 0.05)
    assert "2 overruns, worst 70.000 ms late" in report.summary_line()


def test_the_factor_scales_the_wall_time_per_step():
    report, starts = paced([0.0] + [0.001] * 10, factor=4.0, h=0.05)
    assert np.diff(starts[1:]) == pytest.approx([0.0125] * 9)
    assert report.overruns == 0 and report.budget_s == 0.0125


@pytest.mark.parametrize("bad", [0, -1, math.inf, math.nan, "fast"])
def test_bad_factors_are_refused(bad):
    with pytest.raises(ValueError, match=r"real-time factor .*\(1\.0 = real time\)"):
        check_factor(bad)


@pytest.mark.parametrize("bad", ["0", "-2", "inf", "nan"])
def test_cli_refuses_a_bad_factor_in_one_line(packed_ssp, tmp_path, capsys, bad):
    rc = main(["simulate", str(packed_ssp), "--stop-time", "1", "--real-time", bad, "--output-file",
               str(tmp_path / "r.csv")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "real-time factor" in err[0], err
    assert not (tmp_path / "r.csv").exists()


@pytest.mark.parametrize("monolithic", [False, True], ids=["cosim", "monolithic"])
def test_a_paced_run_gives_the_same_numbers_and_takes_its_wall_time(packed_ssp, tmp_path, monolithic):
    free = run_ssp(str(packed_ssp), stop_time=2.0, monolithic=monolithic, progress=False)
    started = time.perf_counter()
    paced_run = run_ssp(str(packed_ssp), stop_time=2.0, monolithic=monolithic, progress=False, real_time=4.0)
    wall = time.perf_counter() - started
    for column in ("altitude", "beta", "z_c"):
        np.testing.assert_array_equal(free[column], paced_run[column])
    # 39 paced steps of 12.5 ms after the first: the last starts 38 budgets after the first paced one
    assert paced_run.pacing.steps == 39 and paced_run.pacing.budget_s == 0.0125
    assert paced_run.step_time_s >= 38 * 0.0125
    assert wall < 39 * 0.0125 + 5.0


def test_a_step_budget_below_the_work_overruns_every_step(packed_ssp):
    r = run_ssp(str(packed_ssp), stop_time=1.0, progress=False, real_time=1e5)  # 0.5 us per 0.05 s step
    assert r.pacing.overruns == r.pacing.steps == 19
    assert r.pacing.worst_lateness_s > 0.0


@pytest.mark.slow
@pytest.mark.parametrize("which", ["native", "pythonfmu"])
def test_twenty_seconds_at_real_time_have_no_overrun(which, system_ssp, native_system_ssp, tmp_path, capsys):
    ssp = native_system_ssp if which == "native" else system_ssp
    out = tmp_path / "rt.csv"
    rc = main(["simulate", str(ssp), "--stop-time", "20", "--real-time", "--no-progress", "--output-file", str(out)])
    printed = capsys.readouterr().out
    assert rc == 0, printed
    line = next(line for line in printed.splitlines() if line.startswith("real time x1:"))
    assert "399 steps of 50 ms wall" in line and " 0 overruns" in line, line
    stepping = float(printed.split("stepping ")[1].split(" s")[0])
    assert 19.85 <= stepping <= 21.0, printed  # the 399th paced step starts 398 x 50 ms after the 1st (printed to 10 ms)
    rows = pd.read_csv(out)
    assert rows["time"].iloc[-1] == pytest.approx(20.0) and len(rows) == 401
