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
