"""The sweep's table of finished runs is keyed by the model too: another SSP (or engine) is not 'already done'."""

import hashlib
import shutil
import zipfile

import numpy as np
import pandas as pd

from orchestrator import sweep


def _sweep(ssp, table_path, monolithic=False, grid=("controller.R_c=10,30",)):
    specs = sweep.make_specs("fig07", sweep.grid_points(list(grid)), 1.0, 0.05, monolithic, ssp_path=ssp)
    counts = sweep.run_sweep(specs, sweep.ResultTable(table_path), serial=True, progress=False)
    return specs, counts


def test_another_ssp_runs_again_and_replaces_the_stale_rows(packed_ssp, tmp_path):
    other = tmp_path / "other.ssp"
    shutil.copyfile(packed_ssp, other)
    with zipfile.ZipFile(other, "a") as zf:  # other bytes, the same closed loop
        zf.writestr("resources/notes.txt", "another build")
    table = tmp_path / "t.parquet"

    first, counts = _sweep(packed_ssp, table)
    assert (counts["ok"], counts["skipped"], counts["stale"]) == (2, 0, 0)
    by_gain = pd.read_parquet(table).set_index("param:controller.R_c")["max_abs_altitude_error"]
    again, counts = _sweep(packed_ssp, table)
    assert (counts["ok"], counts["skipped"]) == (0, 2)  # the same model: done
    second, counts = _sweep(other, table)
    assert (counts["ok"], counts["skipped"], counts["stale"]) == (2, 0, 2)  # before: "2 already done"
    assert {s.run_id for s in first}.isdisjoint(s.run_id for s in second)

    rows = pd.read_parquet(table)
    assert len(rows) == 2 and set(rows["run_id"]) == {s.run_id for s in second}
    assert set(rows["model_sha256"]) == {hashlib.sha256(other.read_bytes()).hexdigest()[:16]}
    assert set(rows["ssp"]) == {str(other)}
    # the same loop in both archives: the same numbers, now computed by the model the rows name
    np.testing.assert_array_equal(rows.set_index("param:controller.R_c")["max_abs_altitude_error"].sort_index(),
                                  by_gain.sort_index())
    assert by_gain[10.0] != by_gain[30.0]

    # the monolithic engine is another model: keyed by the library's sources
    mono, counts = _sweep(packed_ssp, table, monolithic=True)
    assert (counts["ok"], counts["stale"]) == (2, 0)  # other rows (engine cosim) are other runs, kept
    assert len(pd.read_parquet(table)) == 4


def test_rows_written_before_run_ids_held_the_model_are_stale(tmp_path):
    table_path = tmp_path / "old.parquet"
    specs = sweep.make_specs("fig03", sweep.grid_points(["controller.R_c=10"]), 1.0, 0.05, True)
    old = sweep._row_of(specs[0])
    old.update(run_id="0123456789abcdef", status="ok", error="", max_abs_altitude_error=99.0)
    del old["model_sha256"]
    pd.DataFrame([old]).to_parquet(table_path)
    counts = sweep.run_sweep(specs, sweep.ResultTable(table_path), serial=True, progress=False)
    assert (counts["ok"], counts["skipped"], counts["stale"]) == (1, 0, 1)
    rows = pd.read_parquet(table_path)
    assert list(rows["run_id"]) == [specs[0].run_id] and rows["max_abs_altitude_error"].iloc[0] < 10.0
