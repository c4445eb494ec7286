"""Where the project's shipped data files are found: the one place to change when they move.

The stored regression references (``<scenario>_ref.csv`` + ``_ref.opt``, the
FMI cross-check layout) live in ``tests/reference/`` of the checkout.  Every
reader and writer of them (``auv-cosim regress``, ``auv-cosim report
--regenerate-references``, the pytest suite) asks :func:`reference_dir`, so
shipping them inside the installed package (a wheel used outside the
checkout) means changing this function only.
"""

from __future__ import annotations

from pathlib import Path

_CHECKOUT = Path(__file__).resolve().parent.parent


def reference_dir() -> Path:
    """The directory of the stored references ``<scenario>_ref.csv`` / ``<scenario>_ref.opt``.

    Returns
    -------
    pathlib.Path
        ``tests/reference`` of the checkout this package runs from.  Not
        checked for existence: a caller that writes references (``regress
        --update``) may create it.
    """
    return _CHECKOUT / "tests" / "reference"
