"""Where the project's data files are found: the one place to change when they move.

The commands need files that are not Python modules: the FMU scripts and
their shared adapter (``fmus/``), the native C sources (``fmus/common/native``,
``fmus/<component>/native``), the SSD and the scenario SSV files (``ssp/``)
and the stored regression references (``tests/reference/<scenario>_ref.csv``
+ ``_ref.opt``, the FMI cross-check layout).

* Run from a checkout (an editable install, ``pip install -e .``), they are
  the checkout's own files, so an edit is seen at once.
* Installed from a wheel or ``pip install .``, they are the copies that
  ``setup.py`` (its ``build_py``) puts into the package as
  ``orchestrator/_shipped/{fmus,ssp,reference}``; there is no checkout then.

Every reader (``auv-cosim build``, ``simulate``, ``report``, ``regress``,
``sweep``, the pytest suite) asks the functions here.
"""

from __future__ import annotations

import functools
import os
from pathlib import Path

_PACKAGE_DIR = Path(__file__).resolve().parent
_CHECKOUT = _PACKAGE_DIR.parent
#: Directory of the data files inside an installed package (written by setup.py's build_py).
SHIPPED_DIR = _PACKAGE_DIR / "_shipped"
#: What a checkout has that an installed package's parent directory (site-packages) has not.
_CHECKOUT_MARKERS = ("pyproject.toml", "fmus/common/auv_fmu_adapter.py", "ssp/SystemStructure.ssd")


@functools.cache
def in_checkout() -> bool:
    """True when this package runs from a source checkout (its files beside the package), not an install."""
    return all((_CHECKOUT / marker).is_file() for marker in _CHECKOUT_MARKERS)


def data_dir() -> Path:
    """The directory holding ``fmus/`` and ``ssp/``: the checkout, else the installed package's shipped copy."""
    return _CHECKOUT if in_checkout() else SHIPPED_DIR


def fmu_sources() -> Path:
    """``fmus/``: the FMU scripts, ``common/auv_fmu_adapter.py`` and the native C sources."""
    return data_dir() / "fmus"


def ssd_source() -> Path:
    """``ssp/SystemStructure.ssd``, the closed loop's SSD that ``auv-cosim build`` packs."""
    return data_dir() / "ssp" / "SystemStructure.ssd"


def scenario_dir() -> Path:
    """``ssp/scenarios``, one SSV file per scenario."""
    return data_dir() / "ssp" / "scenarios"


def reference_dir() -> Path:
    """The directory of the stored references ``<scenario>_ref.csv`` / ``<scenario>_ref.opt``.

    Returns
    -------
    pathlib.Path
        ``tests/reference`` of the checkout this package runs from, else the
        installed package's ``_shipped/reference``.  Not checked for
        existence: a caller that writes references (``regress --update``)
        may create it.
    """
    return _CHECKOUT / "tests" / "reference" if in_checkout() else SHIPPED_DIR / "reference"


def build_dir() -> Path:
    """Where commands write and look for what ``auv-cosim build`` makes, by default.

    The checkout's ``build/`` when running from a checkout (whatever the
    current directory), else ``build/`` in the current directory (an
    installed package has no checkout to write into).
    """
    return _CHECKOUT / "build" if in_checkout() else Path(os.curdir) / "build"
