"""User-facing errors: reported as one line on stderr with a non-zero exit, no traceback."""


class UserError(Exception):
    """An error caused by the user's input (file, parameter, value).

    The message names the file, parameter or value and what is allowed.
    """

    exit_code = 2


class CollisionError(UserError):
    """The vehicle touched the floor; results up to that time are kept."""

    exit_code = 3


class DivergenceError(UserError):
    """A signal became NaN or Inf; results up to that time are kept."""

    exit_code = 4


class Terminated(KeyboardInterrupt):
    """SIGTERM, handled as Ctrl-C is: a run stops between steps and keeps its rows; exit 128 + 15."""

    signal_number = 15


def raise_terminated(_signum, _frame):
    """SIGTERM handler of the CLI: unwind like Ctrl-C, so ``finally`` blocks remove temporary files."""
    raise Terminated("SIGTERM")


def interrupt_exit_code(exc: BaseException) -> int:
    """The exit status of an interrupt: 128 + the signal number (130 for Ctrl-C, 143 for SIGTERM)."""
    return 128 + getattr(exc, "signal_number", 2)


class ParameterWarning(UserWarning):
    """A run whose parameters are allowed but probably not meant (the components disagree on u0).

    The CLI prints it as one line (``auv-cosim simulate: warning: ...``); the run goes on.
    """
