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
"""

from __future__ import annotations

import os
import time

from .errors import UserError

PARTIAL_SUFFIX = ".partial"


def _text(value) -> str:
    # repr of a Python float is the shortest text that reads back to the same double.
    return repr(float(value))


class CsvRecorder:
    """Write ``columns`` then one line per :meth:`write`; ``time`` (first column) with 12 significant digits.

    Also keeps the rows in memory (:attr:`rows`) for the caller's results.
    """

    def __init__(self, path: str, columns, flush_interval_s: float = 1.0):
        self.path = path
        self.partial_path = path + PARTIAL_SUFFIX
        directory = os.path.dirname(os.path.abspath(path))
        self.columns = tuple(columns)
        self.rows: list = []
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

    def write(self, row) -> None:
        self.rows.append(row)
        self._file.write("%.12g," % row[0] + ",".join([_text(v) for v in row[1:]]) + "\n")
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

    def __init__(self, columns):
        self.columns = tuple(columns)
        self.rows: list = []
        self.path = self.partial_path = None

    def write(self, row) -> None:
        self.rows.append(row)

    def finish(self):
        return None

    def abort(self):
        return None

    def discard(self) -> None:
        pass
