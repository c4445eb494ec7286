"""Atomic file output: write to a temporary file beside the target, then rename.

Used for every result the project writes (plots, tables, JSON), so that a
reader never sees a half-written file under the final name and an aborted
write leaves nothing behind.
"""

from __future__ import annotations

import os


def write_atomically(path, write) -> None:
    """Call ``write(tmp_path)`` and rename the result to ``path`` (``os.replace``).

    The temporary file is in the target's directory (created if needed), keeps
    the target's suffix (so writers that infer the format from it work) and is
    created by the writer itself, so it gets the usual umask permissions.  On
    any exception it is removed and the exception propagates.
    """
    path = os.fspath(path)
    directory = os.path.dirname(os.path.abspath(path))
    os.makedirs(directory, exist_ok=True)
    name = os.path.basename(path)
    suffix = os.path.splitext(name)[1]
    tmp = os.path.join(directory, f".{name}.tmp-{os.getpid()}{suffix}")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
