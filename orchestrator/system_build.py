"""Build ``system.ssp``: one file that is both an SSP 1.0 archive and an FMI 2.0 co-simulation FMU.

Layout of the archive::

    SystemStructure.ssd              the SSP's system (read by SSP tools)
    modelDescription.xml             the FMU's interface (read by FMI tools)
    binaries/linux64/AuvSystem.so    status shim (fmi2Error from the slave), forwarding to
    binaries/linux64/AuvSystem_pythonfmu.so   pythonfmu's FMI wrapper (win64: pythonfmu's dll alone)
    resources/plant.fmu, estimator.fmu, controller.fmu   the components (SSD ``source``)
    resources/<scenario>.ssv         scenario parameter sets
    resources/<component>.ssv        the SSD's parameter bindings (headline scenario)
    resources/auv_system_fmu.py, slavemodule.txt, requirements.txt, pythonfmu/, auv_cosim/, orchestrator/
                                     the system FMU's slave and the code it runs
    resources/SystemStructure.ssd    copy of the root SSD for the slave (FMI tools extract resources/ only)

The two standards use disjoint names at the root (SSP: ``SystemStructure.ssd``;
FMI: ``modelDescription.xml``, ``binaries/``) and share ``resources/``, so one
zip serves both.  pythonfmu builds the FMU part; :func:`orchestrator.ssp_files.pack_ssp`
writes the SSP part with the FMU's files added, atomically.
"""

from __future__ import annotations

import sys
import tempfile
import zipfile
from pathlib import Path

import auv_cosim
import orchestrator
from auv_cosim.signals import SIGNALS
from orchestrator.errors import UserError

COMPONENTS = ("plant", "estimator", "controller")
SLAVE_SCRIPT = Path(__file__).parent / "system_fmu" / "auv_system_fmu.py"
#: What the slave needs beyond the components' requirements: the nested master's fmpy and its lxml.
SYSTEM_REQUIREMENTS = ("fmpy>=0.3.20", "lxml>=4.9")
MODEL_IDENTIFIER = "AuvSystem"  # the slave's class name, which pythonfmu uses as model identifier


def system_units() -> dict:
    """Unit of every Real variable of the system FMU, by name (``"1"`` when dimensionless)."""
    from orchestrator.system_fmu.system_parameters import system_parameters

    units = {p.name: (p.unit or "1") for p in system_parameters() if p.type is float}
    units.update({name: (unit or "1") for name, unit, _d in SIGNALS})
    return units


#: What the system FMU does not bundle of the packages: bytecode, and the data an installed package ships
#: (orchestrator/_shipped: the FMU sources, scenarios and references the CLI reads; not the FMU's slave).
BUNDLE_IGNORED = ("__pycache__", "*.pyc", "_shipped")


def _staged_package(package_dir: Path, staging: Path) -> Path:
    """A copy of ``package_dir`` under ``staging`` without :data:`BUNDLE_IGNORED` (pythonfmu bundles a
    project directory as it is)."""
    import shutil

    target = staging / "packages" / package_dir.name
    shutil.rmtree(target, ignore_errors=True)
    shutil.copytree(package_dir, target, ignore=shutil.ignore_patterns(*BUNDLE_IGNORED))
    return target


def build_slave_fmu(dest: Path) -> Path:
    """The system FMU alone (pythonfmu archive with units added), without the SSP part."""
    from pythonfmu.builder import FmuBuilder

    from orchestrator.fmu_build import _rewrite_member, add_units
    from orchestrator.system_fmu.status_shim import install_status_shim

    from orchestrator.fmu_build import COMPONENT_REQUIREMENTS, REQUIREMENTS

    requirements = dest.parent / "requirements.txt"
    inner = tuple(r for extra in COMPONENT_REQUIREMENTS.values() for r in extra)  # the FMUs it runs inside
    requirements.write_text("\n".join(REQUIREMENTS + inner + SYSTEM_REQUIREMENTS) + "\n")
    packages = [_staged_package(Path(auv_cosim.__file__).parent, dest.parent),
                _staged_package(Path(orchestrator.__file__).parent, dest.parent), requirements]
    path_before = list(sys.path)
    try:
        fmu = Path(FmuBuilder.build_FMU(SLAVE_SCRIPT, dest=dest, project_files=packages))
    finally:
        sys.path[:] = path_before  # pythonfmu leaves the script's directory on sys.path
    units = system_units()
    _rewrite_member(fmu, "modelDescription.xml", lambda xml: add_units(xml, units))
    install_status_shim(fmu, MODEL_IDENTIFIER)
    return fmu


def build_system_ssp(out_path, fmu_paths: dict, ssd_path, ssv_dir) -> Path:
    """Write ``out_path`` (e.g. ``build/system.ssp``): an SSP archive that is also an FMI 2.0 CS FMU.

    Parameters
    ----------
    out_path : path of the archive to write (its directory is created; written atomically).
    fmu_paths : {"plant": Path, "estimator": Path, "controller": Path} (from ``build_fmus``).
    ssd_path : the SSD source (``ssp/SystemStructure.ssd``).
    ssv_dir : directory of the scenario SSV files (``ssp/scenarios``).
    """
    from orchestrator.ssp_files import pack_ssp

    out_path, ssd_path, ssv_dir = Path(out_path), Path(ssd_path), Path(ssv_dir)
    for name in COMPONENTS:
        if name not in fmu_paths or not Path(fmu_paths[name]).is_file():
            raise UserError(f"component FMU {name}: {fmu_paths.get(name)!s} does not exist")
    if not ssd_path.is_file():
        raise UserError(f"{ssd_path}: SSD file does not exist")
    ssv_paths = sorted(ssv_dir.glob("*.ssv")) if ssv_dir.is_dir() else []
    if not ssv_paths:
        raise UserError(f"{ssv_dir}: no scenario SSV files (directory missing or empty)")
    with tempfile.TemporaryDirectory(prefix="system_fmu_") as tmp:
        fmu = build_slave_fmu(Path(tmp) / "AuvSystem.fmu")
        unpacked = Path(tmp) / "unpacked"
        with zipfile.ZipFile(fmu) as zf:
            zf.extractall(unpacked)
        extra = {p.relative_to(unpacked).as_posix(): str(p) for p in sorted(unpacked.rglob("*")) if p.is_file()}
        # FMI importers extract only modelDescription.xml, binaries/ and resources/: the slave reads this copy
        extra["resources/SystemStructure.ssd"] = str(ssd_path)
        pack_ssp(str(out_path), str(ssd_path), {k: str(v) for k, v in fmu_paths.items()},
                 [str(p) for p in ssv_paths], extra_files=extra)
    return out_path
