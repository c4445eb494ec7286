"""``auv-cosim``: command-line tool following fmpy's conventions.

Each verb lives in its own module of :mod:`orchestrator.commands` with a
``register(subparsers)`` function that adds its parser and sets ``func``.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import re
import sys

# One BLAS thread (unless the user chose otherwise): the library multiplies 5x5 matrices, where OpenBLAS's
# worker threads only spin, a second core busy for nothing (process CPU time twice the wall time with them).
# Set before numpy is first imported; Dask's workers get the same from its nanny (pre-spawn-environ).
for _variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")

from .errors import UserError  # noqa: E402

#: Verbs in the order ``--help`` lists them; module names in orchestrator.commands.
COMMANDS = ("build", "simulate", "scenarios", "design", "info", "validate", "report", "regress", "sweep", "cluster")


#: reStructuredText markup of the verbs' docstrings (their ``--help`` descriptions): ``code``, :role:`target`
_LITERAL = re.compile(r"``([^`]+)``")
_ROLE = re.compile(r":[a-z]+:`~?([^`]+)`")


def plain_text(text: str) -> str:
    """``text`` without the docstrings' reStructuredText markup: ````x```` and ``:func:`x``` become ``x``,
    a paragraph's closing ``::`` (a literal block follows) becomes ``:``."""
    text = _ROLE.sub(r"\1", _LITERAL.sub(r"\1", text))
    return re.sub(r"(\w)::$", r"\1:", text, flags=re.MULTILINE)


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2, as argparse does, but without the usage block
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        sys.exit(2)

    def format_help(self):
        return plain_text(super().format_help())

    def format_usage(self):
        return plain_text(super().format_usage())


class _Version(argparse.Action):
    """``--version``: the installed distribution's version, looked up only when asked for."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS, help=None):
        super().__init__(option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        sys.stdout.write(f"auv-cosim {version()}\n")
        parser.exit(0)


def version() -> str:
    """The version of the installed ``auv-cosim`` distribution (``unknown`` when it is not installed)."""
    from importlib.metadata import PackageNotFoundError, version as distribution_version

    try:
        return distribution_version("auv-cosim")
    except PackageNotFoundError:
        return "unknown"


def requested_command(argv: list[str]) -> str | None:
    """The verb ``argv`` asks for (its first word that is not an option), if it is one of :data:`COMMANDS`."""
    first = next((token for token in argv if not token.startswith("-")), None)
    return first if first in COMMANDS else None


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The CLI's parser.  With ``argv`` naming a verb, only that verb's module is imported and registered:
    the others (``report`` imports numpy and the metrics) cost a run of ``simulate`` nothing.  Without one
    (``--help``, a typo, no verb) every verb is registered, for the list of verbs and the error's choices."""
    parser = _Parser(prog="auv-cosim", description="AUV bottom-following co-simulation (FMI 2.0 / SSP)")
    parser.add_argument("--version", action=_Version, help="print the version of auv-cosim and exit")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    chosen = requested_command(argv) if argv is not None else None
    for name in (chosen,) if chosen else COMMANDS:
        try:
            module = importlib.import_module(f"orchestrator.commands.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"orchestrator.commands.{name}":
                continue  # verb not implemented in this version
            raise
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Parse ``argv`` and run the verb; returns the exit status (0, 2 bad input, 3 collision, 4 divergence,
    130 Ctrl-C, 143 SIGTERM, 141 a closed pipe).  User errors are one line on stderr, never a traceback."""
    import signal
    import threading

    from .errors import interrupt_exit_code, raise_terminated

    if threading.current_thread() is threading.main_thread() and signal.getsignal(signal.SIGTERM) == signal.SIG_DFL:
        signal.signal(signal.SIGTERM, raise_terminated)  # unwind like Ctrl-C: temporary files go
    command = "auv-cosim"
    try:
        argv = sys.argv[1:] if argv is None else list(argv)
        parser = build_parser(argv)  # imports the verb's module: a Ctrl-C here is an interrupt too
        if not argv:  # a bare ``auv-cosim``: the usage and the verbs, as fmpy does, exit 2
            sys.stderr.write(parser.format_help())
            return 2
        args = parser.parse_args(argv)
        command = f"auv-cosim {args.command}"
        with _warnings_as_lines(command):
            result = args.func(args)
    except UserError as exc:
        sys.stderr.write(f"{command}: error: {exc}\n")
        return exc.exit_code
    except KeyboardInterrupt as exc:
        detail = f" ({exc})" if str(exc) else ""  # e.g. where the master kept the rows computed so far
        what = "terminated" if interrupt_exit_code(exc) != 130 else "interrupted"
        sys.stderr.write(f"{command}: {what}{detail}\n")
        return interrupt_exit_code(exc)
    except BrokenPipeError:  # output piped into head & co.: stop quietly
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    except OSError as exc:  # a file the user named cannot be written or read: their input, not our bug
        where = f"{exc.filename}: " if exc.filename else ""
        sys.stderr.write(f"{command}: error: {where}{exc.strerror or exc}\n")
        return 2
    return int(result or 0)


@contextlib.contextmanager
def _warnings_as_lines(command: str):
    """While a verb runs: numpy's RuntimeWarnings (overflow, invalid value) off, so an overflow on the way to
    a refused value is reported once, by the check that refuses it, as one line naming the parameter; and a
    :class:`~orchestrator.errors.ParameterWarning` (the components disagree on u0) as one line
    ``<command>: warning: ...`` on stderr, each time it is issued.  A warnings filter, not
    ``numpy.errstate``: numpy need not be imported to start the CLI."""
    import warnings

    from .errors import ParameterWarning

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        warnings.simplefilter("always", ParameterWarning)
        shown = warnings.showwarning

        def show(message, category, filename, lineno, file=None, line=None):
            if issubclass(category, ParameterWarning):
                sys.stderr.write(f"{command}: warning: {message}\n")
            else:
                shown(message, category, filename, lineno, file, line)

        warnings.showwarning = show
        yield


def exit_now(code: int) -> None:
    """Flush, remove the unzipped FMUs (``os._exit`` runs no atexit handler) and exit with ``code`` at once,
    skipping interpreter finalisation."""
    sys.stdout.flush()
    sys.stderr.flush()
    master = sys.modules.get("orchestrator.master")
    if master is not None:
        master.remove_temporary_roots()
    os._exit(code)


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
        exit_now(code)


def run() -> None:
    """Console-script entry point of ``auv-cosim``.

    After an interrupt (130, 143) the process leaves through :func:`exit_now` as well: a Ctrl-C that lands
    while an extension module is being imported (numba's, at about 0.5 s) is reported and handled, but
    CPython's finalisation then sometimes ends the process by SIGINT itself (exit -2, not 130).
    """
    code = main()
    if code in (130, 143):
        exit_now(code)
    exit_now_if_fmus_loaded(code)
    sys.exit(code)


if __name__ == "__main__":
    run()
