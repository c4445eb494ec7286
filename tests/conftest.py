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
