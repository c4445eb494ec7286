"""Build plant.fmu, estimator.fmu and controller.fmu with pythonfmu (used by ``auv-cosim build``).

Each FMU bundles the very same ``auv_cosim`` package and the shared adapter
module ``auv_fmu_adapter`` (fmus/common), its own uniquely named script
(``auv_<component>_fmu.py``), a ``requirements.txt`` and the start values of its
outputs at default parameters.  After pythonfmu has written the archive, the
model description is completed with what pythonfmu 0.7.0 cannot express: a
``unit`` on every Real variable and the matching ``UnitDefinitions``; and the
native status shim of ``orchestrator/system_fmu/status_shim.py`` goes in front
of pythonfmu's linux64 library so that a refused call returns fmi2Error (needs
a C compiler, ``$CC`` or ``cc``).
"""

from __future__ import annotations

import importlib
import inspect
import json
import math
import os
import re
import shutil
import sys
import tempfile
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import auv_cosim

REPO_ROOT = Path(__file__).resolve().parent.parent
FMU_SOURCES = REPO_ROOT / "fmus"
ADAPTER_FILE = FMU_SOURCES / "common" / "auv_fmu_adapter.py"

#: component -> script (module name unique across the FMUs)
FMU_SCRIPTS = {
    "plant": FMU_SOURCES / "plant" / "auv_plant_fmu.py",
    "estimator": FMU_SOURCES / "estimator" / "auv_estimator_fmu.py",
    "controller": FMU_SOURCES / "controller" / "auv_controller_fmu.py",
}

#: What the bundled code imports at run time (a host must provide these).
REQUIREMENTS = ("numpy>=1.24", "scipy>=1.10")
#: What one FMU needs beyond :data:`REQUIREMENTS`: the controller's kind = nmpc solves with CasADi (imported
#: only for that kind).
COMPONENT_REQUIREMENTS = {"controller": ("casadi>=3.6",)}

#: Model options given to pythonfmu (the adapter saves the whole hidden state, see auv_fmu_adapter).
MODEL_OPTIONS = {"canGetAndSetFMUstate": True, "canSerializeFMUstate": True}

_BASE_UNITS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")
_UNIT_FACTORS = {"rev": ("rad", 2.0 * math.pi)}
_TOKEN = re.compile(r"^([A-Za-z]+)(-?\d*)$")


def unit_base(unit: str) -> tuple[dict, float]:
    """SI exponents and factor of a unit string such as ``kg.m2``, ``rev/m.s`` or ``1/s``.

    Raises ``ValueError`` for a token that is not an SI base unit, rad or rev.
    """
    numerator, _, denominator = unit.partition("/")
    exponents: dict[str, int] = {}
    factor = 1.0
    for part, sign in ((numerator, 1), (denominator, -1)):
        for token in filter(None, part.split(".")):
            if token == "1":
                continue
            match = _TOKEN.match(token)
            if not match:
                raise ValueError(f"unit {unit!r}: cannot read {token!r}")
            name, power = match.group(1), int(match.group(2) or 1) * sign
            if name in _UNIT_FACTORS:
                name, unit_factor = _UNIT_FACTORS[name]
                factor *= unit_factor**power
            if name not in _BASE_UNITS:
                raise ValueError(f"unit {unit!r}: {name!r} is not an SI base unit")
            exponents[name] = exponents.get(name, 0) + power
    return {k: v for k, v in exponents.items() if v}, factor


def _slave_class(module_name: str):
    from auv_fmu_adapter import ComponentSlave

    module = sys.modules[module_name]
    classes = [
        obj for _n, obj in inspect.getmembers(module, inspect.isclass)
        if issubclass(obj, ComponentSlave) and obj is not ComponentSlave
    ]
    if len(classes) != 1:
        raise RuntimeError(f"{module_name} must define exactly one ComponentSlave subclass, found {classes}")
    return classes[0]


def variable_units(slave_class, lib) -> dict[str, str]:
    """Unit of every Real variable of an FMU class, by variable name (``"1"`` when dimensionless)."""
    schema = lib.parameters.SCHEMAS[slave_class.component]
    units = {name: (unit or "1") for name, typ, _d, unit, _desc in schema if typ is float}
    for name, unit, *_ in slave_class.inputs + slave_class.outputs:
        units[name] = unit or "1"
    return units


def add_units(model_description: bytes, units: dict[str, str]) -> bytes:
    """The model description with ``unit`` on every Real and ``UnitDefinitions`` for them.

    Raises ``ValueError`` naming a Real variable without a known unit.
    """
    root = ET.fromstring(model_description)
    used = set()
    for var in root.iter("ScalarVariable"):
        real = var.find("Real")
        if real is None:
            continue
        name = var.get("name")
        if name not in units:
            raise ValueError(f"Real variable {name!r} has no unit")
        real.set("unit", units[name])
        used.add(units[name])
    definitions = ET.Element("UnitDefinitions")
    for unit in sorted(used):
        exponents, factor = unit_base(unit)
        node = ET.SubElement(definitions, "Unit", name=unit)
        base = {k: str(v) for k, v in exponents.items()}
        if factor != 1.0:
            base["factor"] = repr(factor)
        ET.SubElement(node, "BaseUnit", base)
    # FMI 2.0 element order: CoSimulation, UnitDefinitions, TypeDefinitions, LogCategories, ...
    position = list(root).index(root.find("CoSimulation")) + 1
    root.insert(position, definitions)
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)


def _rewrite_member(fmu: Path, member: str, transform) -> None:
    """Replace one archive member by ``transform(old bytes)``, atomically (temp file, os.replace)."""
    fd, tmp_name = tempfile.mkstemp(suffix=".fmu", dir=fmu.parent)
    os.close(fd)
    try:
        with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(tmp_name, "w", zipfile.ZIP_DEFLATED) as dst:
            for info in src.infolist():
                data = src.read(info.filename)
                if info.filename == member:
                    data = transform(data)
                dst.writestr(info.filename, data)
        os.replace(tmp_name, fmu)
    except BaseException:
        Path(tmp_name).unlink(missing_ok=True)
        raise


def _stage(component: str, staging: Path, library_dir: Path) -> Path:
    """Copy the script, the adapter, the library and the requirements into ``staging``."""
    script = FMU_SCRIPTS[component]
    shutil.copy2(script, staging / script.name)
    shutil.copy2(ADAPTER_FILE, staging / ADAPTER_FILE.name)
    shutil.copytree(library_dir, staging / "auv_cosim",
                    ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    requirements = REQUIREMENTS + COMPONENT_REQUIREMENTS.get(component, ())
    (staging / "requirements.txt").write_text("\n".join(requirements) + "\n")
    from auv_fmu_adapter import LIBRARY_DIGEST_FILE, library_digest

    (staging / LIBRARY_DIGEST_FILE).write_text(library_digest(staging / "auv_cosim") + "\n")
    return staging / script.name


def build_fmu(component: str, out_dir: Path, library_dir: Path | None = None) -> Path:
    """Build ``out_dir/<component>.fmu``; returns its path.

    ``library_dir``: the auv_cosim package directory to bundle (default: the imported one).
    """
    from pythonfmu.builder import FmuBuilder

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    dest = out_dir / f"{component}.fmu"
    modules_before = set(sys.modules)
    path_before = list(sys.path)
    with tempfile.TemporaryDirectory(prefix=f"auv_fmu_{component}_") as tmp:
        staging = Path(tmp) / "src"
        staging.mkdir()
        sys.path.insert(0, str(staging))
        try:
            script = _stage(component, staging, Path(library_dir or Path(auv_cosim.__file__).parent))
            importlib.invalidate_caches()
            importlib.import_module(script.stem)
            slave_class = _slave_class(script.stem)
            from auv_fmu_adapter import LIBRARY_DIGEST_FILE, load_library, start_values_file

            lib = load_library(staging)
            start_file = staging / start_values_file(component)
            start_file.write_text(json.dumps(slave_class.start_values(lib), indent=1, sort_keys=True))
            project_files = [staging / ADAPTER_FILE.name, staging / "auv_cosim", staging / "requirements.txt",
                             staging / LIBRARY_DIGEST_FILE, start_file]
            tmp_fmu = Path(tmp) / f"{component}.fmu"
            FmuBuilder.build_FMU(
                script,
                dest=tmp_fmu,
                project_files=project_files,
                documentation_folder=FMU_SOURCES / component / "documentation",
                **MODEL_OPTIONS,
            )
            units = variable_units(slave_class, lib)
            _rewrite_member(tmp_fmu, "modelDescription.xml", lambda xml: add_units(xml, units))
            # pythonfmu cannot return fmi2Error; the shim maps the adapter's fmi_status = 3 to it.  The
            # adapter's setters only store values (doStep checks them), so the shim skips the flag after a set.
            from orchestrator.system_fmu.status_shim import install_status_shim

            install_status_shim(tmp_fmu, slave_class.__name__, setters_refuse=False)
            fd, tmp_dest = tempfile.mkstemp(suffix=".fmu", dir=out_dir)
            os.close(fd)
            shutil.copyfile(tmp_fmu, tmp_dest)
            os.chmod(tmp_dest, 0o644)  # mkstemp makes it 0600; an FMU is meant to be shared
            os.replace(tmp_dest, dest)
        finally:
            # pythonfmu leaves the staging directory on sys.path and its modules
            # imported; an FMU loaded later in this process must import its own copies.
            sys.path[:] = path_before
            for name in set(sys.modules) - modules_before:
                top = name.split(".")[0]
                if top in (FMU_SCRIPTS[component].stem, "auv_fmu_adapter") or top.startswith("auv_cosim_"):
                    del sys.modules[name]
    return dest


def build_fmus(out_dir: Path) -> dict[str, Path]:
    """Build plant.fmu, estimator.fmu and controller.fmu into ``out_dir``; returns {component: path}.

    The library is copied once and the three FMUs bundle that one snapshot, so
    they carry the very same code even if the working tree changes meanwhile.
    """
    with tempfile.TemporaryDirectory(prefix="auv_cosim_snapshot_") as tmp:
        snapshot = Path(tmp) / "auv_cosim"
        shutil.copytree(Path(auv_cosim.__file__).parent, snapshot,
                        ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        return {component: build_fmu(component, Path(out_dir), library_dir=snapshot) for component in FMU_SCRIPTS}
