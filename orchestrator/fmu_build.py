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

import hashlib
import importlib
import importlib.util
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

from orchestrator.resources import fmu_sources

#: fmus/ of the checkout or of the installed package (orchestrator/resources.py)
FMU_SOURCES = fmu_sources()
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


def _slave_class(module_name: str, adapter_name: str = "auv_fmu_adapter"):
    ComponentSlave = sys.modules[adapter_name].ComponentSlave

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
    declare_output_structure(root)
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)


def declare_output_structure(root) -> None:
    """ModelStructure as the adapter behaves (pythonfmu 0.7.0 writes ``<Unknown index=.../>`` only).

    Outputs change only in doStep (no direct feedthrough of an input set since the last step), so each
    ``Outputs/Unknown`` has ``dependencies=""``; those ``initial="calculated"`` from the parameters (the
    adapter computes them in Initialization Mode) are the ``InitialUnknowns`` (depending on the
    parameters and inputs, the default of an absent ``dependencies``).
    """
    structure = root.find("ModelStructure")
    outputs = structure.find("Outputs")
    variables = list(root.iter("ScalarVariable"))
    indices = []
    for unknown in outputs.findall("Unknown") if outputs is not None else []:
        unknown.set("dependencies", "")
        if variables[int(unknown.get("index")) - 1].get("initial") == "calculated":  # not the exact ones
            indices.append(unknown.get("index"))
    for old in structure.findall("InitialUnknowns"):
        structure.remove(old)
    if indices:
        initial = ET.Element("InitialUnknowns")
        for index in indices:
            ET.SubElement(initial, "Unknown", index=index)
        structure.insert(list(structure).index(outputs) + 1, initial)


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


def _source_adapter():
    """The adapter module of the source tree (its helpers: library digest, start-values file name)."""
    name = "_auv_fmu_adapter_source"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, ADAPTER_FILE)
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
    return sys.modules[name]


def module_names(component: str, library_digest: str) -> tuple[str, str]:
    """``(adapter module, script module)`` names of one build: the sources' names with a content digest.

    pythonfmu imports the script by its module name and the script imports the adapter, once per
    process: two builds of one FMU with different code must not share those names, or the second FMU
    runs the first one's code.  Builds of the very same code get the same names (and share the modules).
    """
    adapter = hashlib.sha256(ADAPTER_FILE.read_bytes() + b"\0" + library_digest.encode()).hexdigest()[:16]
    adapter_name = f"{ADAPTER_FILE.stem}_{adapter}"
    script = FMU_SCRIPTS[component]
    digest = hashlib.sha256(script.read_bytes() + b"\0" + adapter_name.encode()).hexdigest()[:16]
    return adapter_name, f"{script.stem}_{digest}"


def _stage(component: str, staging: Path, library_dir: Path) -> tuple[Path, str]:
    """Copy the script, the adapter, the library and the requirements into ``staging``; (script, adapter name).

    The script and the adapter get the module names of :func:`module_names`; the script's import of the
    adapter is rewritten to the adapter's name.
    """
    helpers = _source_adapter()
    shutil.copytree(library_dir, staging / "auv_cosim",
                    ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    digest = helpers.library_digest(staging / "auv_cosim")
    (staging / helpers.LIBRARY_DIGEST_FILE).write_text(digest + "\n")
    adapter_name, script_name = module_names(component, digest)
    shutil.copy2(ADAPTER_FILE, staging / f"{adapter_name}.py")
    source = FMU_SCRIPTS[component].read_text()
    import_line = f"from {ADAPTER_FILE.stem} import "
    if source.count(import_line) != 1:
        raise RuntimeError(f"{FMU_SCRIPTS[component]}: expected one line '{import_line}...'")
    (staging / f"{script_name}.py").write_text(source.replace(import_line, f"from {adapter_name} import "))
    requirements = REQUIREMENTS + COMPONENT_REQUIREMENTS.get(component, ())
    (staging / "requirements.txt").write_text("\n".join(requirements) + "\n")
    return staging / f"{script_name}.py", adapter_name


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
        names = ()
        try:
            script, adapter_name = _stage(component, staging, Path(library_dir or Path(auv_cosim.__file__).parent))
            names = (script.stem, adapter_name)
            importlib.invalidate_caches()
            importlib.import_module(script.stem)
            slave_class = _slave_class(script.stem, adapter_name)
            adapter = sys.modules[adapter_name]
            lib = adapter.load_library(staging)
            start_file = staging / adapter.start_values_file(component)
            start_file.write_text(json.dumps(slave_class.start_values(lib), indent=1, sort_keys=True))
            project_files = [staging / f"{adapter_name}.py", staging / "auv_cosim", staging / "requirements.txt",
                             staging / adapter.LIBRARY_DIGEST_FILE, start_file]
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
            # pythonfmu cannot return fmi2Error; the shim maps the adapter's fmi_status = 3 to it, and (strict)
            # refuses what FMI 2.0 does not allow before any Python runs.  The adapter's setters only store
            # values (doStep checks them), so the shim skips the flag after a set.
            from orchestrator.system_fmu.status_shim import install_status_shim

            install_status_shim(tmp_fmu, slave_class.__name__, setters_refuse=False, strict=True)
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
                if top in names or top.startswith("auv_cosim_"):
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
