"""Sweeps: designs, run ids, a small Dask sweep that resumes and survives a failing run."""

from __future__ import annotations

import math
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from auv_cosim.closed_loop import run_reference
from auv_cosim.parameters import defaults
from orchestrator import sweep

STOP_TIME = 5.0  # s: short runs, the sweep machinery is what is under test


def test_grid_is_cartesian_product_typed_by_schema():
    points = sweep.grid_points(["plant.u0=1,2,3", "controller.R_c=10,30", "estimator.mode=linear,full_ekf"])
    assert len(points) == 3 * 2 * 2
    assert {(p["plant.u0"], p["controller.R_c"], p["estimator.mode"]) for p in points} == {
        (u, r, m) for u in (1.0, 2.0, 3.0) for r in (10.0, 30.0) for m in ("linear", "full_ekf")
    }
    assert all(isinstance(p["plant.u0"], float) for p in points)


def test_joined_names_share_one_value():
    points = sweep.grid_points(["plant.u0+controller.u0=1,3"])
    assert points == [{"plant.u0": 1.0, "controller.u0": 1.0}, {"plant.u0": 3.0, "controller.u0": 3.0}]


@pytest.mark.parametrize("text", ["plant.nope=1", "pump.u0=1", "plant.u0", "plant.u0=abc", "plant.seed=1.5"])
def test_bad_assignment_names_the_parameter(text):
    with pytest.raises(sweep.SweepError, match=text.split("=")[0].split(".")[-1] if "=" in text else "NAME"):
        sweep.grid_points([text])


def test_controller_design_override_is_mirrored_to_estimator():
    values = sweep.component_values({"estimator.R_c": 30.0, "controller.R_c": 30.0},
                                    {"controller.R_c": 10.0, "controller.hydro_scale": 0.5})
    assert values["estimator"]["R_c"] == 10.0 and values["estimator"]["hydro_scale"] == 0.5
    # an explicit estimator value is kept
    values = sweep.component_values({}, {"controller.R_c": 10.0, "estimator.R_c": 20.0})
    assert values["estimator"]["R_c"] == 20.0


def test_hydro_uncertainty_factors_are_independent_uniform_and_reproducible():
    nominal = defaults("plant")
    samples = sweep.monte_carlo_samples(400, 7, [], 0.5, {})
    factors = np.array([[s[f"plant.{c}"] / nominal[c] for c in sweep.HYDRO_COEFFICIENTS] for s in samples])
    assert factors.min() >= 0.5 and factors.max() <= 1.5
    # uniform on [0.5, 1.5]: mean 1, variance 1/12; coefficients uncorrelated
    assert np.allclose(factors.mean(axis=0), 1.0, atol=0.05)
    assert np.allclose(factors.var(axis=0), 1.0 / 12.0, rtol=0.2)
    corr = np.corrcoef(factors.T)
    assert np.max(np.abs(corr - np.eye(5))) < 0.2
    # only the plant's coefficients; the same seed gives the same samples, a prefix stays a prefix
    assert all(name.startswith("plant.") for s in samples for name in s)
    assert sweep.monte_carlo_samples(10, 7, [], 0.5, {}) == samples[:10]


def test_run_id_depends_on_what_determines_the_result():
    a = sweep.run_id("fig07", b"x", {"plant.u0": 1.0}, 100.0, 0.05, False)
    assert a == sweep.run_id("fig07", b"x", {"plant.u0": 1.0}, 100, 0.05, False)
    others = {sweep.run_id("fig07", b"x", {"plant.u0": 2.0}, 100.0, 0.05, False),
              sweep.run_id("fig07", b"y", {"plant.u0": 1.0}, 100.0, 0.05, False),
              sweep.run_id("fig07", b"x", {"plant.u0": 1.0}, 50.0, 0.05, False),
              sweep.run_id("fig07", b"x", {"plant.u0": 1.0}, 100.0, 0.05, True)}
    assert a not in others and len(others) == 4


def test_result_table_writes_every_rows_columns_and_reads_them_back(tmp_path):
    # A failed row has no metrics, a later row a column the first lacks: the table has the union,
    # missing values null, and a new ResultTable on the file starts from the same rows.
    path = tmp_path / "t.parquet"
    table = sweep.ResultTable(path)
    table.add({"run_id": "a", "status": "failed", "error": "ValueError: R_c", "pid": 7})
    table.add({"run_id": "b", "status": "ok", "error": "", "pid": 8, "max_abs_altitude_error": 1.5367,
               "param:plant.seed": 3})
    table.flush()
    frame = pd.read_parquet(path)
    assert list(frame.columns) == ["run_id", "status", "error", "pid", "max_abs_altitude_error", "param:plant.seed"]
    assert frame["run_id"].tolist() == ["a", "b"] and frame["pid"].tolist() == [7, 8]
    assert np.isnan(frame["max_abs_altitude_error"].iloc[0]) and frame["max_abs_altitude_error"].iloc[1] == 1.5367
    again = sweep.ResultTable(path)
    assert again.done_ids() == {"a", "b"} and again.done_ids(retry_failed=True) == {"b"}
    assert again.rows[1]["param:plant.seed"] == 3 and again.rows[0]["param:plant.seed"] is None


@pytest.mark.slow
def test_small_sweep_on_local_cluster_resumes_and_records_failure(tmp_path):
    table_path = tmp_path / "sweep.parquet"
    # R_c = -1 is rejected by the LQ design: that run must fail alone.
    points = sweep.grid_points(["controller.R_c=10,30,-1"])
    specs = sweep.make_specs("fig07", points, STOP_TIME, 0.05, monolithic=True, trajectory_dir=tmp_path / "traj")
    counts = sweep.run_sweep(specs, sweep.ResultTable(table_path), workers=2, progress=False)
    assert (counts["ok"], counts["failed"], counts["skipped"]) == (2, 1, 0)

    first = pd.read_parquet(table_path).set_index("run_id")
    assert len(first) == 3
    failed = first[first["status"] == "failed"]
    assert len(failed) == 1 and failed["param:controller.R_c"].iloc[0] == -1.0
    assert "R_c" in failed["error"].iloc[0]
    assert first["pid"].nunique() == 2  # both workers took runs

    # The sweep's metrics equal a direct in-process run with the same parameters.
    base = sweep.read_ssv(sweep.scenario_path("fig07"))
    values = sweep.component_values(base, {"controller.R_c": 10.0})
    assert values["estimator"]["R_c"] == 10.0
    direct = run_reference(values["plant"], values["estimator"], values["controller"], STOP_TIME, 0.05)
    row = first[first["param:controller.R_c"] == 10.0].iloc[0]
    assert row["max_abs_altitude_error"] == pytest.approx(np.max(np.abs(direct["altitude_error"])), rel=1e-12)
    trajectory = pd.read_parquet(row["trajectory"])
    assert np.array_equal(trajectory["altitude_error"].to_numpy(), direct["altitude_error"])

    # Resume with one more grid point: only that one runs, earlier rows are untouched.  (Which
    # rows to skip is decided before any executor is involved, so the resume runs in-process.)
    points = sweep.grid_points(["controller.R_c=10,30,-1,50"])
    specs = sweep.make_specs("fig07", points, STOP_TIME, 0.05, monolithic=True)
    counts = sweep.run_sweep(specs, sweep.ResultTable(table_path), serial=True, progress=False)
    assert (counts["ok"], counts["failed"], counts["skipped"]) == (1, 0, 3)
    second = pd.read_parquet(table_path).set_index("run_id")
    assert len(second) == 4
    assert second.loc[first.index, "finished_at"].equals(first["finished_at"])  # not executed again
    assert second.drop(index=first.index)["param:controller.R_c"].tolist() == [50.0]


@pytest.mark.parametrize("n_runs, n_threads, steps, expected", [
    (16, 2, 2000, 4),     # the benchmark's sweep: two tasks of four headline runs per worker
    (3, 2, 2000, 1),      # fewer runs than two per thread: one each
    (1000, 2, 2000, 10),  # a big sweep: at most TASK_STEPS macro steps per task
    (16, 2, 72000, 1),    # 1-hour runs: one per task
    (64, 8, 2000, 4),
])
def test_runs_per_task_balances_threads_and_bounds_the_task(n_runs, n_threads, steps, expected):
    assert sweep.default_runs_per_task(n_runs, n_threads, steps) == expected


def test_compiled_fmus_take_more_runs_per_task(packed_ssp, native_system_ssp):
    def spec(ssp, monolithic=False):
        return sweep.make_specs("fig07", [{}], 1.0, 0.05, monolithic, ssp)[0]

    assert sweep.compiled_fmus_only(spec(native_system_ssp))
    assert not sweep.compiled_fmus_only(spec(packed_ssp))  # pythonfmu FMUs
    assert not sweep.compiled_fmus_only(spec(native_system_ssp, monolithic=True))  # the in-process Python loop
    # the 1,000-run native sweep: 100 headline runs per task (10 with pythonfmu), still two tasks per thread
    assert sweep.default_runs_per_task(1000, 2, 2000, sweep.COMPILED_TASK_STEPS) == 100
    assert sweep.default_runs_per_task(16, 2, 2000, sweep.COMPILED_TASK_STEPS) == 4


@pytest.mark.slow
def test_batched_tasks_record_each_run_with_its_own_status(tmp_path):
    # Two runs per task: the failing run (R_c = -1) shares its task with a good one; each gets its own row.
    points = sweep.grid_points(["controller.R_c=10,-1,30"])
    specs = sweep.make_specs("fig07", points, STOP_TIME, 0.05, monolithic=True)
    table_path = tmp_path / "sweep.parquet"
    counts = sweep.run_sweep(specs, sweep.ResultTable(table_path), workers=2, progress=False, runs_per_task=2)
    assert (counts["ok"], counts["failed"]) == (2, 1)
    table = pd.read_parquet(table_path).set_index("param:controller.R_c")
    assert table.loc[-1.0, "status"] == "failed" and "R_c" in table.loc[-1.0, "error"]
    assert table.loc[10.0, "pid"] == table.loc[-1.0, "pid"]  # one task, one worker
    serial = sweep.run_one(specs[2])
    assert table.loc[30.0, "max_abs_altitude_error"] == serial["max_abs_altitude_error"]


@pytest.mark.parametrize("extra, message", [
    (["--runs-per-task", "0"], "--runs-per-task 0: must be >= 1"),
    (["--runs-per-task", "2", "--serial"], "--runs-per-task applies to Dask only"),
])
def test_cli_bad_runs_per_task_is_one_line_user_error(tmp_path, capsys, extra, message):
    from orchestrator.cli import main

    assert main(["sweep", "--monolithic", "--grid", "plant.u0=1,2", "-o", str(tmp_path / "x.parquet")] + extra) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]
    assert not (tmp_path / "x.parquet").exists()


def test_cli_sweep_serial_writes_table_and_plot(tmp_path, capsys):
    from orchestrator.cli import main

    out = tmp_path / "mc.parquet"
    plot = tmp_path / "mc.png"
    argv = ["sweep", "--scenario", "fig07", "--grid", "estimator.mode=linear,full_ekf", "--monte-carlo", "2",
            "--seed", "3", "--hydro-uncertainty", "0.5", "--stop-time", "2", "--monolithic", "--serial",
            "--no-progress", "-o", str(out), "--plot", str(plot)]
    assert main(argv) == 0
    table = pd.read_parquet(out)
    assert len(table) == 4 and (table["status"] == "ok").all()
    # common random numbers: both estimators see the same two perturbed plants
    draws = table.groupby("param:estimator.mode")["param:plant.C_zw"].apply(sorted)
    assert draws["linear"] == draws["full_ekf"]
    assert plot.stat().st_size > 0
    assert main(argv) == 0  # second time: everything skipped
    assert "4 already done" in capsys.readouterr().out


def test_cli_monte_carlo_without_anything_to_draw_is_one_line_user_error(tmp_path, capsys):
    # N identical samples would silently collapse to one run (same run id)
    from orchestrator.cli import main

    assert main(["sweep", "--monolithic", "--monte-carlo", "8", "-o", str(tmp_path / "x.parquet")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--monte-carlo 8 draws nothing" in err[0]
    assert not (tmp_path / "x.parquet").exists()


def test_cli_worker_start_without_embedded_cluster_is_one_line_user_error(tmp_path, capsys):
    from orchestrator.cli import main

    assert main(["sweep", "--monolithic", "--serial", "--worker-start", "spawn", "-o", str(tmp_path / "x.parquet")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--worker-start applies to the embedded cluster only" in err[0]
    assert not (tmp_path / "x.parquet").exists()


def test_cli_bad_parameter_is_one_line_user_error(tmp_path, capsys):
    from orchestrator.cli import main

    assert main(["sweep", "--grid", "plant.warp=1", "--monolithic", "-o", str(tmp_path / "x.parquet")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "warp" in err[0]


@pytest.mark.slow
def test_cosimulated_runs_equal_monolithic_ones(packed_ssp):
    # Overrides of a plant coefficient and a linked design parameter must reach the FMUs.
    points = sweep.grid_points(["plant.C_zw=-200", "controller.R_c=10,30"])
    rows = {}
    for monolithic in (False, True):
        specs = sweep.make_specs("fig07", points, 2.0, 0.05, monolithic=monolithic, ssp_path=packed_ssp)
        rows[monolithic] = [sweep.run_one(spec) for spec in specs]
    for cosim, mono in zip(rows[False], rows[True]):
        assert cosim["status"] == "ok", cosim["error"]
        assert cosim["engine"] == "cosim" and mono["engine"] == "monolithic"
        assert cosim["max_abs_altitude_error"] == pytest.approx(mono["max_abs_altitude_error"], rel=1e-9, abs=1e-12)
        assert cosim["final_altitude_error"] == pytest.approx(mono["final_altitude_error"], rel=1e-9, abs=1e-12)
    # and they do change the result
    assert rows[True][0]["max_abs_altitude_error"] != rows[True][1]["max_abs_altitude_error"]


@pytest.mark.slow
@pytest.mark.parametrize("start_method", [None, "spawn"])  # None: fork on Linux
def test_cosimulated_sweep_on_forked_or_spawned_workers_equals_serial(packed_ssp, tmp_path, start_method):
    # Forked workers inherit this process's loaded FMUs and kernels (the default on Linux): their runs
    # must be the same runs as in-process ones, and so must those of freshly spawned interpreters.
    import os

    points = sweep.grid_points(["controller.R_c=10,30"])
    specs = sweep.make_specs("fig07", points, 2.0, 0.05, monolithic=False, ssp_path=packed_ssp)
    table_path = tmp_path / "sweep.parquet"
    counts = sweep.run_sweep(specs, sweep.ResultTable(table_path), workers=2, progress=False,
                             start_method=start_method)
    assert (counts["ok"], counts["failed"]) == (2, 0)
    table = pd.read_parquet(table_path).set_index("run_id")
    assert os.getpid() not in set(table["pid"])  # the runs ran in the workers
    for spec in specs:
        serial = sweep.run_one(spec)
        assert serial["status"] == "ok", serial["error"]
        for metric in ("max_abs_altitude_error", "final_altitude_error", "rms_altitude_error", "max_abs_beta"):
            assert table.loc[spec.run_id, metric] == serial[metric], metric



@pytest.mark.slow
def test_cluster_command_serves_sweeps_until_terminated(packed_ssp, tmp_path):
    # `auv-cosim cluster` keeps a warmed-up LocalCluster up; `sweep --scheduler` runs on it, and SIGTERM
    # stops it cleanly (exit 0).
    import signal
    import subprocess
    import sys
    from pathlib import Path

    repo = Path(__file__).resolve().parent.parent
    proc = subprocess.Popen([sys.executable, "-m", "orchestrator.cli", "cluster", "--workers", "2",
                             "--ssp", str(packed_ssp)], cwd=repo, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    try:
        line = proc.stdout.readline()
        assert line.startswith("scheduler tcp://") and "(2 workers, warmed up with" in line, line
        address = line.split()[1]
        points = sweep.grid_points(["controller.R_c=10,30"])
        specs = sweep.make_specs("fig07", points, 2.0, 0.05, monolithic=False, ssp_path=packed_ssp)
        table = sweep.ResultTable(tmp_path / "on_cluster.parquet")
        counts = sweep.run_sweep(specs, table, scheduler=address, progress=False)
        assert (counts["ok"], counts["failed"]) == (2, 0)
        rows = {r["run_id"]: r for r in table.rows}
        for spec in specs:
            assert rows[spec.run_id]["max_abs_altitude_error"] == sweep.run_one(spec)["max_abs_altitude_error"]
    finally:
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    assert "cluster stopped" in out


def test_cluster_command_refuses_bad_options_in_one_line(capsys):
    from orchestrator.cli import main

    assert main(["cluster", "--workers", "0"]) == 2
    assert main(["cluster", "--port", "70000"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["auv-cosim cluster: error: --workers 0: must be >= 1",
                   "auv-cosim cluster: error: --port 70000: must be in 0..65535 (0: a free port)"]


def test_serial_sweep_freezes_the_long_lived_objects_only_while_it_runs(monkeypatch, tmp_path):
    # gc.freeze during the runs (no full collection over the imports' objects), gc.unfreeze after: a
    # notebook that runs many sweeps gets its objects back under the collector.
    import gc

    frozen_during = []
    original = sweep.run_one

    def run_one(spec):
        frozen_during.append(gc.get_freeze_count())
        return original(spec)

    monkeypatch.setattr(sweep, "run_one", run_one)
    specs = sweep.make_specs("fig07", sweep.grid_points(["controller.R_c=10,30"]), 1.0, 0.05, monolithic=True)
    before = gc.get_freeze_count()
    counts = sweep.run_sweep(specs, sweep.ResultTable(tmp_path / "t.parquet"), serial=True, progress=False)
    assert counts["ok"] == 2
    assert len(frozen_during) == 2 and min(frozen_during) > 10_000  # the imports' objects, frozen
    assert gc.get_freeze_count() == before


def test_rows_table_keeps_every_double_and_the_types_without_pandas():
    # The table's rows go through pyarrow's JSON reader: doubles bit for bit, an integer column with a float
    # a float64 column, NaN null; an infinite value (JSON has none) through pyarrow's own conversion.
    rng = np.random.default_rng(1)
    values = np.concatenate([rng.normal(size=2000) * 10.0 ** rng.integers(-300, 300, 2000),
                             [5e-324, 1.7976931348623157e308, -0.0, 0.1]])
    table = sweep.rows_table([{"v": float(v), "n": i, "mixed": i if i % 2 else i + 0.5} for i, v in enumerate(values)])
    back = np.array(table.column("v").to_pylist())
    assert np.array_equal(back.view(np.int64), values.view(np.int64))
    assert [str(table.schema.field(k).type) for k in ("v", "n", "mixed")] == ["double", "int64", "double"]
    assert sweep.rows_table([{"a": np.float64(math.nan)}, {"a": 2.0}]).column("a").to_pylist() == [None, 2.0]
    assert sweep.rows_table([{"a": math.inf}, {"a": 1.0}]).column("a").to_pylist() == [math.inf, 1.0]
    code = ("import sys; from orchestrator import sweep; t = sweep.ResultTable(sys.argv[1]);"
            "t.add({'run_id': 'a', 'status': 'ok', 'x': 1.5}); t.flush(); print('pandas' in sys.modules)")
    with tempfile.TemporaryDirectory() as tmp:
        done = subprocess.run([sys.executable, "-c", code, f"{tmp}/t.parquet"], capture_output=True, text=True,
                              cwd=Path(__file__).resolve().parent.parent, check=True)
    assert done.stdout.strip() == "False"  # 0.45 s of every sweep command
