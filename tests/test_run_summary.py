"""RunSummary over blocks of rows (the master's path) equals it row by row, bit for bit."""

from __future__ import annotations

import numpy as np

from orchestrator.master import COLUMNS
from orchestrator.recording import RunSummary

FIGURES = ("rows", "max_abs_altitude_error", "final_altitude_error", "max_abs_beta", "max_solve_time",
           "nmpc_fallbacks", "rms_altitude_error")


def test_blocks_give_the_row_by_row_figures_exactly():
    rng = np.random.default_rng(7)
    for _ in range(100):
        rows = rng.normal(size=(int(rng.integers(1, 700)), len(COLUMNS))) * rng.uniform(1e-3, 1e3)
        by_row, by_block = RunSummary(COLUMNS), RunSummary(COLUMNS)
        for row in rows.tolist():
            by_row.add(row)
        i = 0
        while i < len(rows):
            j = i + int(rng.integers(1, 300))
            by_block.add_block(rows[i:j])
            i = j
        for name in FIGURES:
            assert getattr(by_block, name) == getattr(by_row, name), name


def test_block_sum_is_sequential_not_pairwise():
    # 1 + 1e-16 * many: a pairwise sum keeps the small terms, a sequential one loses each of them
    rows = np.zeros((1001, len(COLUMNS)))
    rows[0, COLUMNS.index("altitude_error")] = 1.0
    rows[1:, COLUMNS.index("altitude_error")] = 1e-8  # squares 1e-16, below half an ulp of 1
    summary = RunSummary(COLUMNS)
    summary.add_block(rows)
    assert summary._sum_squares == 1.0
    assert float(np.sum(np.square(rows[:, COLUMNS.index("altitude_error")]))) != 1.0
