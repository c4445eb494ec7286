"""``auv-cosim``: command-line tool following fmpy's conventions.

Each verb lives in its own module of :mod:`orchestrator.commands` with a
``register(subparsers)`` function that adds its parser and sets ``func``.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

# One BLAS thread (unless the user chose otherwise): the library multiplies 5x5 matrices, where OpenBLAS's
# worker threads only spin, a second core busy for nothing (process CPU time twice the wall time with them).
# Set before numpy is first imported; Dask's workers get the same from its nanny (pre-spawn-environ).
for _variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")

from .errors import UserError  # noqa: E402

#: Verbs in the order ``--help`` lists them; module names in orchestrator.commands.
COMMANDS = ("build", "simulate", "scenarios", "design", "info", "validate", "report", "sweep", "cluster")


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2, as argparse does, but without the usage block
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        sys.exit(2)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="auv-cosim", description="AUV bottom-following co-simulation (FMI 2.0 / SSP)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for name in COMMANDS:
        try:
            module = importlib.import_module(f"orchestrator.commands.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"orchestrator.commands.{name}":
                continue  # verb not implemented in this version
            raise
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        result = args.func(args)
    except UserError as exc:
        sys.stderr.write(f"auv-cosim {args.command}: error: {exc}\n")
        return exc.exit_code
    except KeyboardInterrupt as exc:
        detail = f" ({exc})" if str(exc) else ""  # e.g. where the master kept the rows computed so far
        sys.stderr.write(f"auv-cosim {args.command}: interrupted{detail}\n")
        return 130
    except BrokenPipeError:  # output piped into head & co.: stop quietly
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    return int(result or 0)


def exit_now_if_fmus_loaded(code: int) -> None:
    """Exit with ``code`` skipping interpreter finalisation if pythonfmu FMUs were loaded; else return.

    pythonfmu 0.7.0 FMUs run inside the host interpreter and now and then leave
    the heap corrupted in a way glibc only notices at process exit (an abort,
    'corrupted double-linked list', in OpenBLAS's thread shutdown; see
    docs/fmus.md).  Every result has been written and renamed by now, so
    leaving through ``os._exit`` after flushing loses nothing and keeps the
    exit status the command chose.
    """
    if "pythonfmu" in sys.modules:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)


def run() -> None:
    """Console-script entry point of ``auv-cosim``."""
    code = main()
    exit_now_if_fmus_loaded(code)
    sys.exit(code)


if __name__ == "__main__":
    run()
