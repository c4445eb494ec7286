"""CSV recorder: rows streamed to disk as the run goes, the file finished atomically.

While a run goes, rows are appended to a temporary file of its own beside the
output, ``<output>.<random>.partial`` (created exclusively, so two runs onto one
output never share it), in whole rows: the text of complete rows is collected
and written with ``os.write`` at least once a second, and a write that fails
(disk full, file-size limit) is cut back to the last whole row.  When the run
reaches its stop time, :meth:`CsvRecorder.finish` renames the temporary file to
``<output>`` with ``os.replace``, so the final name only ever holds a complete
run (an earlier file of that name stays untouched until then; of two runs onto
one output, the one finishing last wins, each file whole).  When a run is
aborted (Ctrl-C, SIGTERM, a failing FMU, a collision or divergence, a failing
write), :meth:`CsvRecorder.abort` writes what it can, closes the file after its
last complete row and renames it to ``<output>.partial``: a well-formed CSV of
everything computed up to the abort, never a half-written file under the final
name.  A process killed outright (SIGKILL) leaves its ``<output>.<random>.partial``
of whole rows (short of a multi-page ``write`` the kernel cuts, which the
recorder cannot prevent).

Memory: a recorder keeps no Python objects per row.  With ``keep=True`` the
rows go into one float64 array (:meth:`results`; preallocated for the announced
rows up to :data:`INITIAL_ROWS`, grown by doubling), with ``keep=False``
nothing is kept but the :class:`RunSummary` accumulators, so a 1-hour run
costs the same memory as a 100 s one.  ``max_kept`` bounds the kept rows (a
plot of a long run): rows are decimated uniformly, every ``2**j``-th row and
the last one, to at most ``max_kept``.
"""

from __future__ import annotations

import os
import math
import secrets
import stat
import time

import numpy as np

from .errors import UserError

PARTIAL_SUFFIX = ".partial"

#: Rows preallocated at most when a run announces more (the array grows by doubling past it): 11 MB.
INITIAL_ROWS = 1 << 16

#: Collected row text written out at this size even before the flush interval (bytes): a run's memory
#: does not grow with its speed.
WRITE_CHUNK_BYTES = 1 << 16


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
        # the controller's NMPC columns, when recorded: the largest solve time and the fallbacks so far
        self._solve = columns.index("solve_time") if "solve_time" in columns else None
        self._fallbacks = columns.index("nmpc_fallbacks") if "nmpc_fallbacks" in columns else None
        self.rows = 0
        self.max_abs_altitude_error = 0.0
        self.final_altitude_error = math.nan
        self.max_abs_beta = 0.0
        self.max_solve_time = 0.0  #: s, over the recorded rows (0: no NMPC)
        self.nmpc_fallbacks = 0.0  #: at the last recorded row (a count so far)
        self._sum_squares = 0.0

    def add(self, row) -> None:
        e = row[self._error]
        self.rows += 1
        self.final_altitude_error = e
        self._sum_squares += e * e
        self.max_abs_altitude_error = max(self.max_abs_altitude_error, abs(e))
        self.max_abs_beta = max(self.max_abs_beta, abs(row[self._beta]))
        if self._solve is not None:
            self.max_solve_time = max(self.max_solve_time, row[self._solve])
        if self._fallbacks is not None:
            self.nmpc_fallbacks = row[self._fallbacks]

    def add_block(self, block: np.ndarray) -> None:
        """The rows of a ``(m, columns)`` float64 array, in order: the same figures as :meth:`add` row by row,
        bit for bit (the squares summed in row order by ``cumsum``, not numpy's pairwise sum)."""
        if not len(block):
            return
        e = block[:, self._error]
        self.rows += len(block)
        self.final_altitude_error = float(e[-1])
        self._sum_squares = float(np.cumsum(np.concatenate(((self._sum_squares,), e * e)))[-1])
        self.max_abs_altitude_error = max(self.max_abs_altitude_error, float(np.max(np.abs(e))))
        self.max_abs_beta = max(self.max_abs_beta, float(np.max(np.abs(block[:, self._beta]))))
        if self._solve is not None:
            self.max_solve_time = max(self.max_solve_time, float(np.max(block[:, self._solve])))
        if self._fallbacks is not None:
            self.nmpc_fallbacks = float(block[-1, self._fallbacks])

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
            if summary._solve is not None:
                summary.max_solve_time = float(np.max(rows[:, summary._solve]))
            if summary._fallbacks is not None:
                summary.nmpc_fallbacks = float(rows[-1, summary._fallbacks])
            summary._rms = float(np.sqrt(np.mean(np.square(e))))
        return summary


class _Rows:
    """The rows written so far: count, last time, summary, and (``keep``) a float64 array of them.

    ``max_kept``: keep at most that many rows, every ``stride``-th one (row indices 0, stride, 2 stride, ...;
    the stride doubles, and every other kept row goes, whenever the array is full) and the last one.
    """

    def __init__(self, columns, keep: bool, capacity: int, max_kept: int | None = None):
        self.columns = tuple(columns)
        self.count = 0
        self.last_time = math.nan
        self._running = RunSummary(self.columns)  # without kept rows, or with decimated ones
        if max_kept is not None and max_kept < 2:
            raise ValueError(f"max_kept={max_kept!r} must be >= 2")
        self._max_kept = max_kept if keep else None
        rows = min(max(1, capacity), INITIAL_ROWS, max_kept or INITIAL_ROWS)
        self._array = np.empty((rows, len(self.columns))) if keep else None
        self._kept = 0
        self._stride = 1
        self._last_row = None

    @property
    def _exact(self) -> bool:
        """Every row is in the array (the summary comes from it, as run_metrics computes it)."""
        return self._array is not None and self._stride == 1 and self._max_kept is None

    def add(self, row) -> None:
        if self._exact and self._kept < len(self._array):  # the usual case, one row of a monolithic run
            self._array[self._kept] = row
            self._kept += 1
            self.count += 1
            self.last_time = row[0]
            return
        self.add_rows(np.asarray(row, dtype=float).reshape(1, -1))

    def add_rows(self, block: np.ndarray) -> None:
        """The rows of a ``(m, columns)`` float64 array, in order."""
        m = len(block)
        if not m:
            return
        if not self._exact or self._max_kept is not None:
            self._running.add_block(block)
        if self._array is not None:
            self._keep(block)
        self.count += m
        self.last_time = float(block[-1, 0])

    def _keep(self, block: np.ndarray) -> None:
        first_index = self.count  # index of block[0] among all rows
        self._last_row = block[-1].copy()
        i = 0
        while i < len(block):
            offset = -(-(first_index + i) // self._stride) * self._stride - first_index  # next multiple
            wanted = block[offset::self._stride]
            room = len(self._array) - self._kept
            if len(wanted) > room and (self._max_kept is None or len(self._array) < self._max_kept):
                grown = len(self._array) * 2 if self._max_kept is None else min(2 * len(self._array), self._max_kept)
                self._array = np.concatenate([self._array[:self._kept],
                                              np.empty((grown - self._kept, len(self.columns)))])
                continue
            taken = wanted[:room]
            self._array[self._kept:self._kept + len(taken)] = taken
            self._kept += len(taken)
            if len(wanted) <= room:
                return
            i = offset + room * self._stride  # the first row not kept; halve what is kept, then go on
            half = self._array[:self._kept:2].copy()
            self._array[:len(half)] = half
            self._kept = len(half)
            self._stride *= 2

    @property
    def summary(self) -> RunSummary:
        return RunSummary.of_rows(self.columns, self.results()) if self._exact else self._running

    def results(self):
        """``(rows, columns)`` array of the kept rows, or ``None`` when the rows were not kept.

        Every row (a view), or with ``max_kept`` the decimated rows and the last row (a copy).
        """
        if self._array is None:
            return None
        kept = self._array[:self._kept]
        if self._stride > 1 and (self.count - 1) % self._stride:
            return np.concatenate([kept, self._last_row[None, :]])
        return kept


def _create_unique(directory: str, name: str) -> tuple[int, str]:
    """``(fd, path)`` of a new file ``<name>.<random>.partial`` in ``directory``, created exclusively.

    ``os.open`` with ``O_EXCL`` and mode 0o666, so the file gets the usual umask permissions (``mkstemp``
    makes 0o600, not what a result file shared with others should have).
    """
    for _ in range(100):
        path = os.path.join(directory, f"{name}.{secrets.token_hex(4)}{PARTIAL_SUFFIX}")
        try:
            return os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0), 0o666), path
        except FileExistsError:
            continue
    raise FileExistsError(f"no free temporary name beside {os.path.join(directory, name)}")


class CsvRecorder:
    """Write ``columns`` then one line per :meth:`write`; ``time`` (first column) with 12 significant digits.

    ``keep``: also keep the rows for :meth:`results` (``max_kept``: at most that many, decimated); either
    way :attr:`summary`, :attr:`count` and :attr:`last_time` follow the rows written.  After
    :meth:`abort`, :attr:`saved_rows` and :attr:`saved_last_time` say what the ``.partial`` holds.
    A failing write raises :class:`~orchestrator.errors.UserError` naming the output and the reason.
    """

    def __init__(self, path: str, columns, flush_interval_s: float = 1.0, keep: bool = True, capacity: int = 1024,
                 max_kept: int | None = None):
        self.path = path
        self.partial_path = path + PARTIAL_SUFFIX
        directory = os.path.dirname(os.path.abspath(path))
        self.columns = tuple(columns)
        self._rows = _Rows(self.columns, keep, capacity, max_kept)
        try:
            if os.path.isdir(path):
                raise UserError(f"cannot write the output file {path}: it is a directory")
            if os.path.exists(path) and not stat.S_ISREG(os.stat(path).st_mode):
                raise UserError(f"cannot write the output file {path}: it exists and is not a regular file "
                                "(a FIFO or a device); give a file name")
            os.makedirs(directory, exist_ok=True)
            self._fd, self.temporary_path = _create_unique(directory, os.path.basename(path))
        except OSError as exc:
            raise UserError(f"cannot write the output file {path}: {exc.strerror or exc}") from None
        self._pending = [",".join(self.columns) + "\n"]
        self._pending_bytes = len(self._pending[0])
        self._pending_rows = 0
        self._pending_last_time = math.nan
        self._on_disk = 0  #: bytes written, all of them whole rows
        self.saved_rows = 0  #: rows safely on disk
        self.saved_last_time = math.nan
        self._flush_interval = flush_interval_s
        self._last_flush = time.monotonic()

    count = property(lambda self: self._rows.count, doc="rows written")
    last_time = property(lambda self: self._rows.last_time, doc="time of the last row written (s)")
    summary = property(lambda self: self._rows.summary, doc=":class:`RunSummary` of the rows written")

    def results(self):
        return self._rows.results()

    def write(self, row) -> None:
        self._rows.add(row)
        self._collect([row])

    def write_rows(self, block: np.ndarray) -> None:
        """Each row of a ``(m, columns)`` float64 array, as :meth:`write` would."""
        self._rows.add_rows(block)
        self._collect(block.tolist())

    def _collect(self, rows) -> None:
        if not len(rows):
            return
        texts = ["%.12g," % row[0] + ",".join([_text(v) for v in row[1:]]) + "\n" for row in rows]
        self._pending += texts
        self._pending_bytes += sum(map(len, texts))
        self._pending_rows += len(texts)
        self._pending_last_time = float(rows[-1][0])
        now = time.monotonic()
        if now - self._last_flush > self._flush_interval or self._pending_bytes > WRITE_CHUNK_BYTES:
            self._flush()
            self._last_flush = now

    def _flush(self) -> None:
        """Write the collected rows; on a failure cut the file back to its last whole row and raise."""
        if self._fd is None or not self._pending:
            return
        data = "".join(self._pending).encode("utf-8")
        rows, last_time = self._pending_rows, self._pending_last_time
        header = self._on_disk == 0  # the first chunk starts with the header line
        self._pending, self._pending_bytes, self._pending_rows = [], 0, 0
        view = memoryview(data)
        written = 0
        try:
            while written < len(data):
                n = os.write(self._fd, view[written:])
                if n <= 0:
                    raise OSError(28, os.strerror(28))
                written += n
        except OSError as exc:
            self._keep_whole_rows(data[:written], header)
            raise UserError(f"cannot write the output file {self.path}: {exc.strerror or exc}") from None
        self._on_disk += written
        if rows:
            self.saved_rows += rows
            self.saved_last_time = last_time

    def _keep_whole_rows(self, written: bytes, header: bool) -> None:
        """After a write that stopped part way: cut the file after the last whole line that reached it."""
        whole = written[:written.rfind(b"\n") + 1]
        lines = whole.splitlines()
        if header and lines:
            lines = lines[1:]
        try:
            os.ftruncate(self._fd, self._on_disk + len(whole))
            os.lseek(self._fd, self._on_disk + len(whole), os.SEEK_SET)
        except OSError:
            return
        self._on_disk += len(whole)
        if lines:
            self.saved_rows += len(lines)
            self.saved_last_time = float(lines[-1].split(b",", 1)[0])

    def _close(self) -> None:
        if self._fd is not None:
            fd, self._fd = self._fd, None
            os.close(fd)

    def finish(self) -> str:
        """Write the rest, close and move the complete file to its final name; returns that name."""
        self._flush()
        try:
            os.fsync(self._fd)  # the final name must not point at data still only in the page cache
        except OSError:
            pass
        self._close()
        try:
            os.replace(self.temporary_path, self.path)
        except OSError as exc:
            raise UserError(f"cannot write the output file {self.path}: {exc.strerror or exc}") from None
        return self.path

    def abort(self) -> str:
        """Write what can be written, close after the last complete row, keep it as ``<output>.partial``.

        Returns the name of the kept file.
        """
        try:
            self._flush()
        except UserError:
            pass  # cut back to the last whole row already
        self._close()
        try:
            os.replace(self.temporary_path, self.partial_path)
        except OSError:
            return self.temporary_path
        return self.partial_path

    def discard(self) -> None:
        """Close and remove the temporary file (nothing computed worth keeping)."""
        self._close()
        try:
            os.remove(self.temporary_path)
        except FileNotFoundError:
            pass


class MemoryRecorder:
    """Same interface as :class:`CsvRecorder`, rows kept in memory only (no output file)."""

    def __init__(self, columns, keep: bool = True, capacity: int = 1024, max_kept: int | None = None):
        self.columns = tuple(columns)
        self._rows = _Rows(self.columns, keep, capacity, max_kept)
        self.path = self.partial_path = self.temporary_path = None

    count = CsvRecorder.count
    last_time = CsvRecorder.last_time
    summary = CsvRecorder.summary
    saved_rows = property(lambda self: self._rows.count)
    saved_last_time = property(lambda self: self._rows.last_time)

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
