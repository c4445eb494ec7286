"""Recording without keeping rows: same CSV, summary equal to run_metrics, memory independent of the run's length."""

from __future__ import annotations

import csv
import tracemalloc

import numpy as np
import pytest

from auv_cosim.metrics import run_metrics
from orchestrator.master import COLUMNS, run_ssp
from orchestrator.recording import CsvRecorder, MemoryRecorder


def test_kept_rows_are_the_written_rows_and_grow_past_the_capacity(tmp_path):
    rng = np.random.default_rng(3)
    rows = [tuple(float(v) for v in r) for r in rng.normal(size=(50, len(COLUMNS)))]
    recorder = CsvRecorder(str(tmp_path / "r.csv"), COLUMNS, capacity=8)  # grows 8 -> 16 -> 32 -> 64
    for row in rows:
        recorder.write(row)
    recorder.finish()
    assert np.array_equal(recorder.results(), np.array(rows))
    with open(tmp_path / "r.csv") as f:
        read = [[float(v) for v in line] for line in list(csv.reader(f))[1:]]
    assert np.array_equal(np.array(read)[:, 1:], np.array(rows)[:, 1:])  # repr round-trips every double
    assert recorder.count == 50 and recorder.last_time == rows[-1][0]


def test_summary_equals_run_metrics_of_the_same_rows():
    rng = np.random.default_rng(4)
    data = rng.normal(size=(400, len(COLUMNS)))
    recorder = MemoryRecorder(COLUMNS, keep=False)
    for row in data:
        recorder.write(tuple(row))
    assert recorder.results() is None
    expected = run_metrics({name: data[:, i] for i, name in enumerate(COLUMNS)})
    s = recorder.summary
    assert s.max_abs_altitude_error == expected["max_abs_altitude_error"]
    assert s.final_altitude_error == expected["final_altitude_error"]
    assert s.max_abs_beta == expected["max_abs_beta"]
    assert s.rms_altitude_error == pytest.approx(expected["rms_altitude_error"], rel=1e-13)
    kept = MemoryRecorder(COLUMNS)  # rows kept: the summary is computed from them as run_metrics does
    for row in data:
        kept.write(tuple(row))
    assert kept.summary.rms_altitude_error == expected["rms_altitude_error"]
    assert kept.summary.max_abs_beta == expected["max_abs_beta"] and kept.summary.rows == 400


def test_run_without_kept_results_writes_the_same_csv(packed_ssp, tmp_path):
    kept = run_ssp(str(packed_ssp), stop_time=5.0, output_file=str(tmp_path / "a.csv"), monolithic=True)
    lean = run_ssp(str(packed_ssp), stop_time=5.0, output_file=str(tmp_path / "b.csv"), monolithic=True,
                   keep_results=False)
    assert (tmp_path / "a.csv").read_bytes() == (tmp_path / "b.csv").read_bytes()
    assert len(lean) == 0 and lean.summary.rows == len(kept["time"]) == 101
    assert lean.summary.max_abs_altitude_error == run_metrics(kept)["max_abs_altitude_error"]


def _traced_peak_bytes(ssp, stop_time, out) -> int:
    tracemalloc.start()
    try:
        run_ssp(str(ssp), stop_time=stop_time, output_file=str(out), monolithic=True, keep_results=False)
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


@pytest.mark.slow
def test_python_memory_of_a_run_does_not_grow_with_its_length(packed_ssp, tmp_path):
    # 10x the rows: before, ~1 kB of tuples per row (+1.8 MB here); now a constant.
    short = _traced_peak_bytes(packed_ssp, 20.0, tmp_path / "short.csv")
    long = _traced_peak_bytes(packed_ssp, 200.0, tmp_path / "long.csv")
    assert long - short < 200_000, (short, long)
