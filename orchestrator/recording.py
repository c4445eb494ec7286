"""CSV recorder: rows streamed to disk as the run goes, the file finished atomically.

While a run goes, rows are appended to ``<output>.partial`` (in the output's
directory) and flushed at least once a second.  When the run reaches its stop
time, :meth:`CsvRecorder.finish` renames it to ``<output>`` with
``os.replace``, so the final name only ever holds a complete run (an earlier
file of that name stays untouched until then).  When a run is aborted
(Ctrl-C, a failing FMU, a collision or divergence), :meth:`CsvRecorder.abort`
closes ``<output>.partial`` after its last complete row and keeps it: a
well-formed CSV of everything computed up to the abort, never a half-written
file under the final name.

Memory: a recorder keeps no Python objects per row.  With ``keep=True`` the
rows go into one preallocated float64 array (:meth:`results`; grown by
doubling if a run writes more rows than announced), with ``keep=False``
nothing is kept but the :class:`RunSummary` accumulators, so a 1-hour run
costs the same memory as a 100 s one.
"""

from __future__ import annotations

import os
import math
import time

import numpy as np

from .errors import UserError

PARTIAL_SUFFIX = ".partial"


def _text(value) -> str:
    # repr of a Python float is the shortest text that reads back to the same double.
    return repr(float(value))


class RunSummary:
    """Running figures of one run, updated per row: what the CLI prints without keeping the rows.

    ``max_abs_altitude_error``, ``final_altitude_error`` and ``max_abs_beta``
    equal :func:`auv_cosim.metrics.run_metrics` on the same rows exactly;
    ``rms_altitude_error`` sums e^2 row by row (numpy's mean sums pairwise),
    so it may differ from run_metrics' in the last bits (relative ~1e-15).
    When the rows are kept, :meth:`of_rows` computes it as run_metrics does.
    """

    def __init__(self, columns):
        self._error = columns.index("altitude_error")
        self._beta = columns.index("beta")
        self.rows = 0
        self.max_abs_altitude_error = 0.0
        self.final_altitude_error = math.nan
        self.max_abs_beta = 0.0
        self._sum_squares = 0.0

    def add(self, row) -> None:
        e = row[self._error]
        self.rows += 1
        self.final_altitude_error = e
        self._sum_squares += e * e
        self.max_abs_altitude_error = max(self.max_abs_altitude_error, abs(e))
        self.max_abs_beta = max(self.max_abs_beta, abs(row[self._beta]))

    @property
    def rms_altitude_error(self) -> float:
        if self._rms is not None:
            return self._rms
        return math.sqrt(self._sum_squares / self.rows) if self.rows else math.nan

    _rms = None

    @classmethod
    def of_rows(cls, columns, rows: np.ndarray) -> "RunSummary":
        """The same figures from a ``(rows, columns)`` array, computed as run_metrics does."""
        summary = cls(columns)
        summary.rows = len(rows)
        if len(rows):
            e, beta = rows[:, summary._error], rows[:, summary._beta]
            summary.max_abs_altitude_error = float(np.max(np.abs(e)))
            summary.final_altitude_error = float(e[-1])
            summary.max_abs_beta = float(np.max(np.abs(beta)))
            summary._rms = float(np.sqrt(np.mean(np.square(e))))
        return summary


class _Rows:
    """The rows written so far: count, last time, summary, and (``keep``) a float64 array of them."""

    def __init__(self, columns, keep: bool, capacity: int):
        self.columns = tuple(columns)
        self.count = 0
        self.last_time = math.nan
        self._running = RunSummary(self.columns)  # only without kept rows (a kept array gives it at the end)
        self._array = np.empty((max(1, capacity), len(self.columns))) if keep else None

    def add(self, row) -> None:
        if self._array is not None:
            if self.count == len(self._array):
                self._array = np.concatenate([self._array, np.empty_like(self._array)])
            self._array[self.count] = row
        else:
            self._running.add(row)
        self.count += 1
        self.last_time = row[0]

    def add_rows(self, block: np.ndarray) -> None:
        """The rows of a ``(m, columns)`` float64 array, as :meth:`add` of each would."""
        m = len(block)
        if not m:
            return
        if self._array is not None:
            while self.count + m > len(self._array):
                self._array = np.concatenate([self._array, np.empty_like(self._array)])
            self._array[self.count:self.count + m] = block
        else:
            for row in block.tolist():  # row by row: the summary's sums stay those of add
                self._running.add(row)
        self.count += m
        self.last_time = float(block[-1, 0])

    @property
    def summary(self) -> RunSummary:
        return self._running if self._array is None else RunSummary.of_rows(self.columns, self.results())

    def results(self):
        """``(rows, columns)`` array of the kept rows (a view), or ``None`` when the rows were not kept."""
        return None if self._array is None else self._array[:self.count]


class CsvRecorder:
    """Write ``columns`` then one line per :meth:`write`; ``time`` (first column) with 12 significant digits.

    ``keep``: also keep the rows for :meth:`results` (a float64 array
    preallocated for ``capacity`` rows); either way :attr:`summary`,
    :attr:`count` and :attr:`last_time` follow the rows written.
    """

    def __init__(self, path: str, columns, flush_interval_s: float = 1.0, keep: bool = True, capacity: int = 1024):
        self.path = path
        self.partial_path = path + PARTIAL_SUFFIX
        directory = os.path.dirname(os.path.abspath(path))
        self.columns = tuple(columns)
        self._rows = _Rows(self.columns, keep, capacity)
        try:
            os.makedirs(directory, exist_ok=True)
            if os.path.isdir(path):
                raise IsADirectoryError(f"{path} is a directory")
            self._file = open(self.partial_path, "w", newline="", encoding="utf-8")
        except OSError as exc:
            raise UserError(f"cannot write the output file {path}: {exc.strerror or exc}") from None
        self._file.write(",".join(self.columns) + "\n")
        self._flush_interval = flush_interval_s
        self._last_flush = time.monotonic()

    count = property(lambda self: self._rows.count, doc="rows written")
    last_time = property(lambda self: self._rows.last_time, doc="time of the last row written (s)")
    summary = property(lambda self: self._rows.summary, doc=":class:`RunSummary` of the rows written")

    def results(self):
        return self._rows.results()

    def write(self, row) -> None:
        self._rows.add(row)
        self._write_text(row)
        self._flush_now_and_then()

    def write_rows(self, block: np.ndarray) -> None:
        """Each row of a ``(m, columns)`` float64 array, as :meth:`write` would."""
        self._rows.add_rows(block)
        for row in block.tolist():
            self._write_text(row)
        self._flush_now_and_then()

    def _write_text(self, row) -> None:
        self._file.write("%.12g," % row[0] + ",".join([_text(v) for v in row[1:]]) + "\n")

    def _flush_now_and_then(self) -> None:
        now = time.monotonic()
        if now - self._last_flush > self._flush_interval:
            self._file.flush()
            self._last_flush = now

    def finish(self) -> str:
        """Close and move the complete file to its final name; returns that name."""
        self._file.close()
        os.replace(self.partial_path, self.path)
        return self.path

    def abort(self) -> str:
        """Close after the last complete row and keep ``<output>.partial``; returns its name."""
        self._file.close()
        return self.partial_path

    def discard(self) -> None:
        """Close and remove the partial file (nothing computed worth keeping)."""
        self._file.close()
        os.remove(self.partial_path)


class MemoryRecorder:
    """Same interface as :class:`CsvRecorder`, rows kept in memory only (no output file)."""

    def __init__(self, columns, keep: bool = True, capacity: int = 1024):
        self.columns = tuple(columns)
        self._rows = _Rows(self.columns, keep, capacity)
        self.path = self.partial_path = None

    count = CsvRecorder.count
    last_time = CsvRecorder.last_time
    summary = CsvRecorder.summary

    def results(self):
        return self._rows.results()

    def write(self, row) -> None:
        self._rows.add(row)

    def write_rows(self, block: np.ndarray) -> None:
        self._rows.add_rows(block)

    def finish(self):
        return None

    def abort(self):
        return None

    def discard(self) -> None:
        pass
