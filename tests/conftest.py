"""Shared pytest fixtures (append new fixtures; do not rewrite others')."""

import pytest


@pytest.fixture(scope="session")
def built_fmus(tmp_path_factory):
    """plant.fmu, estimator.fmu and controller.fmu built once per session: {component: Path}."""
    from orchestrator.fmu_build import build_fmus

    return build_fmus(tmp_path_factory.mktemp("fmus"))


@pytest.fixture(scope="session")
def packed_ssp(built_fmus, tmp_path_factory):
    """A plain SSP of the closed loop: ssp/SystemStructure.ssd + the built FMUs + ssp/scenarios/*.ssv (pack_ssp)."""
    import glob
    from pathlib import Path

    from orchestrator.ssp_files import pack_ssp

    repo = Path(__file__).resolve().parent.parent
    out = tmp_path_factory.mktemp("ssp") / "system.ssp"
    pack_ssp(str(out), str(repo / "ssp" / "SystemStructure.ssd"), {k: str(v) for k, v in built_fmus.items()},
             sorted(glob.glob(str(repo / "ssp" / "scenarios" / "*.ssv"))))
    return out


@pytest.fixture(scope="session")
def system_ssp(built_fmus, tmp_path_factory):
    """build/system.ssp equivalent: the SSP that is also an FMI 2.0 co-simulation FMU (build_system_ssp)."""
    from pathlib import Path

    from orchestrator.system_build import build_system_ssp

    repo = Path(__file__).resolve().parent.parent
    out = tmp_path_factory.mktemp("system") / "system.ssp"
    return build_system_ssp(out, built_fmus, repo / "ssp" / "SystemStructure.ssd", repo / "ssp" / "scenarios")


@pytest.fixture(scope="session")
def reference_matrix_runs():
    """Every scenario of ssp/scenarios run once per session through the reference loop on 2 processes.

    ``{name: orchestrator.report.Outcome}`` (results kept up to a collision,
    ``outcome.stopped`` set), 100 s at 0.05 s; shared by the regression and
    paper-claim tests so the matrix runs once.
    """
    from auv_cosim.scenarios import load_scenarios
    from orchestrator.report import run_matrix

    return run_matrix(load_scenarios(), workers=2)


# pythonfmu 0.7.0 FMUs loaded into this process can leave the heap corrupted in
# a way glibc only detects at interpreter exit (an abort after the summary has
# been printed; see docs/fmus.md).  Leave through os._exit with pytest's own
# exit status once everything is reported, as `auv-cosim` does.
_EXIT_STATUS = {}


def pytest_sessionfinish(session, exitstatus):
    _EXIT_STATUS["status"] = int(exitstatus)


import pytest as _pytest  # noqa: E402


@_pytest.hookimpl(trylast=True)
def pytest_unconfigure(config):
    if "status" in _EXIT_STATUS and not hasattr(config, "workerinput"):
        from orchestrator.cli import exit_now_if_fmus_loaded

        exit_now_if_fmus_loaded(_EXIT_STATUS["status"])


@_pytest.fixture(scope="session")
def native_fmus(tmp_path_factory):
    """The native C controller FMUs built once per session: {"controller": FMI 2.0 path, "controller_fmi3": FMI 3.0}."""
    import shutil

    if shutil.which("gcc") is None and not __import__("os").environ.get("CC"):
        _pytest.skip("no C compiler")
    from orchestrator.native_build import build_native_fmus

    return build_native_fmus(tmp_path_factory.mktemp("native"))


@_pytest.fixture(scope="session")
def native_system_ssp(native_fmus, tmp_path_factory):
    """build/system-native.ssp equivalent: the SSD and scenarios over the three native FMUs (also an FMU)."""
    from pathlib import Path

    from orchestrator.system_build import COMPONENTS, build_system_ssp

    missing = [c for c in COMPONENTS if c not in native_fmus]
    if missing:
        _pytest.skip(f"no native build of {', '.join(missing)}")
    repo = Path(__file__).resolve().parent.parent
    out = tmp_path_factory.mktemp("system_native") / "system-native.ssp"
    return build_system_ssp(out, {c: native_fmus[c] for c in COMPONENTS}, repo / "ssp" / "SystemStructure.ssd",
                            repo / "ssp" / "scenarios")


# Property tests draw the same examples on every run (a seed derived from each test's name): a CI run
# cannot fail on a draw no earlier run made.  HYPOTHESIS_PROFILE=explore draws afresh each time.
import os as _os  # noqa: E402

from hypothesis import settings as _hypothesis_settings  # noqa: E402

_hypothesis_settings.register_profile("ci", derandomize=True, print_blob=True)
_hypothesis_settings.register_profile("explore", print_blob=True)
_hypothesis_settings.load_profile(_os.environ.get("HYPOTHESIS_PROFILE", "ci"))
