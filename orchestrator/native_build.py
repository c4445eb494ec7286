"""Build the native C FMUs (used by ``auv-cosim build``): no Python inside, FMI 2.0 and FMI 3.0.

``build/native/controller.fmu`` (FMI 2.0 co-simulation) and
``build/native/controller_fmi3.fmu`` (FMI 3.0 co-simulation) are compiled from

* the shared FMI layer and kernels, ``fmus/common/native/`` (``fmi2Functions.c``,
  ``fmi3Functions.c``, ``model_common.c`` over ``model.h``; ``linalg.c``,
  ``auv_vehicle.c``, ``auv_design.c``, ``auv_estimator.c``);
* the FMU's own ``fmus/<component>/native/config.h`` and ``model.c``;
* ``variables.h``, written here from the library's schema
  (:data:`auv_cosim.parameters.SCHEMAS`) and the pythonfmu FMU's inputs and
  outputs, so that the two builds have the same variables, value references,
  units and start values by construction.

Each archive carries its sources (FMI 2.0 ``<SourceFiles>``, FMI 3.0
``sources/buildDescription.xml``) so that any tool can rebuild it, the
linux64 binary built with ``$CC`` (default ``gcc``), and a win64 binary when
the mingw-w64 cross compiler ``x86_64-w64-mingw32-gcc`` is on the PATH
(Debian package ``gcc-mingw-w64-x86-64``).  The build is deterministic: the
same sources give the same instantiation token and the same archive bytes.
"""

from __future__ import annotations

import functools
import hashlib
import importlib.util
import math
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import zipfile
from dataclasses import dataclass
from pathlib import Path
from xml.sax.saxutils import quoteattr

from .resources import fmu_sources

#: The generationTool of the model descriptions this module writes; the master resets (fmi2Reset) and
#: reuses the instances of these FMUs between runs (orchestrator.master.ExtractedFmus.reset_instance).
GENERATION_TOOL = "auv-cosim native build (C99, no Python)"

#: fmus/ of the checkout or of the installed package (orchestrator/resources.py)
FMU_SOURCES = fmu_sources()
COMMON_DIR = FMU_SOURCES / "common" / "native"
FMI_LAYER = {2: "fmi2Functions.c", 3: "fmi3Functions.c"}

#: C99, every warning an error, no contraction of a*b+c into an FMA (the Python reference rounds each
#: operation), only the fmi functions exported.  -O3 (no -ffast-math: IEEE order of operations kept, so the
#: same numbers as -O2) steps the native loop 1.4x faster than -O2 (3.3 against 4.6 us per macro step).
CFLAGS = ("-std=c99", "-O3", "-fPIC", "-fvisibility=hidden", "-ffp-contract=off", "-Wall", "-Wextra", "-Werror",
          "-pedantic")
MINGW = "x86_64-w64-mingw32-gcc"


@dataclass(frozen=True)
class NativeSpec:
    """What differs between the native FMUs besides their own ``fmus/<component>/native/`` files."""

    identifier: str  #: modelIdentifier (the binary's name), distinct from the pythonfmu build's
    model_name: str  #: modelName, as the pythonfmu build's (its slave class)
    string_capacity: int  #: bytes of each String variable in the FMU's state (longest value + 1)
    description: str
    common_sources: tuple  #: translation units of fmus/common/native/ besides model_common.c and the FMI layer


_DESIGN_SOURCES = ("linalg.c", "auv_vehicle.c", "auv_design.c", "auv_estimator.c")

#: The native FMUs; one is built when its ``fmus/<component>/native/model.c`` exists.
NATIVE_SPECS = {
    "plant": NativeSpec("auv_plant", "AuvPlant", 1024,
                        "AUV bottom following: nonlinear vehicle (Eqs. 1-7) over a seabed with an altimeter "
                        "(Section 3), native C build (no Python)", ("auv_vehicle.c", "auv_dynamics.c", "auv_random.c",
                                                           "auv_text.c", "auv_seabed.c", "auv_altimeter.c",
                                                           "auv_faults.c")),
    "estimator": NativeSpec("auv_estimator", "AuvEstimator", 64,
                            "AUV bottom following: state estimator x_hat = (w, q, theta, k, x_f) (Eqs. 19, 23-28), "
                            "native C build (no Python)", _DESIGN_SOURCES),
    "controller": NativeSpec("auv_controller", "AuvController", 64,
                             "AUV bottom following: LQG/LTR or FW-LQG wing law beta = sat(K x_hat) (Eqs. 20-22) and "
                             "speed loop, native C build (no Python)",
                             _DESIGN_SOURCES + ("auv_dynamics.c", "auv_linearisation.c")),
}
STATUS_VARIABLE = ("fmi_status", "status of the last call: 0 ok, 3 error (set with the fmi2Error/fmi3Error it "
                   "goes with)")
DEFAULT_EXPERIMENT = (0.0, 100.0, 0.05)


def own_dir(component: str) -> Path:
    return FMU_SOURCES / component / "native"


def native_components() -> tuple:
    """The components that have native sources, in the loop's order."""
    return tuple(c for c in NATIVE_SPECS if (own_dir(c) / "model.c").is_file())


class NativeBuildError(RuntimeError):
    """The C compiler failed or is missing (the message names the command and its output)."""


@dataclass(frozen=True)
class NativeVariable:
    """One FMI variable of a native FMU, in value-reference order."""

    name: str
    value_reference: int
    type: str  #: Float64, Int32 or String
    causality: str  #: parameter, input, output, local
    variability: str  #: fixed, continuous, discrete
    start: object  #: None for calculated outputs and locals without start
    unit: str
    description: str


_INTERFACE_LOCK = threading.Lock()  # _interface edits sys.path; build_native_fmus builds in threads


@functools.lru_cache(maxsize=None)
def _interface(component: str):
    """(inputs, outputs, start values) of the pythonfmu FMU's slave class (imported once per process).

    inputs, outputs: ``(name, unit, description, start)`` tuples; start values:
    ``{name: value}`` of the slave's ``start_values`` (an input's may differ
    from its tuple's: the plant's ``nu`` starts at the surge trim).
    """
    from orchestrator.fmu_build import FMU_SCRIPTS, FMU_SOURCES

    common = str(FMU_SOURCES / "common")
    _INTERFACE_LOCK.acquire()
    added = common not in sys.path
    if added:
        sys.path.insert(0, common)
    try:
        name = f"_auv_native_interface_{component}"
        spec = importlib.util.spec_from_file_location(name, FMU_SCRIPTS[component])
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        from auv_fmu_adapter import ComponentSlave

        classes = [c for c in vars(module).values()
                   if isinstance(c, type) and issubclass(c, ComponentSlave) and c is not ComponentSlave]
        import auv_cosim.parameters  # noqa: F401  (start_values reads lib.parameters and lib.vehicle)
        import auv_cosim.vehicle  # noqa: F401

        slave = classes[0]
        return slave.inputs, slave.outputs, slave.start_values(sys.modules["auv_cosim"])
    finally:
        if added:
            sys.path.remove(common)
        _INTERFACE_LOCK.release()


def native_variables(component: str) -> list[NativeVariable]:
    """The variables of the native ``component`` FMU: the status local, the schema's parameters, inputs, outputs.

    The same names, order (so value references), units, descriptions and
    start values as the pythonfmu FMU; outputs are ``initial="calculated"``
    (their values follow from the parameters), so they carry no start.
    """
    from auv_cosim.parameters import SCHEMAS

    types = {float: "Float64", int: "Int32", str: "String"}
    variables = [NativeVariable(STATUS_VARIABLE[0], 0, "Int32", "local", "discrete", 0, "", STATUS_VARIABLE[1])]
    for name, typ, default, unit, description in SCHEMAS[component]:
        variables.append(NativeVariable(name, len(variables), types[typ], "parameter", "fixed", default,
                                        (unit or "1") if typ is float else "", description))
    inputs, outputs, starts = _interface(component)
    for name, unit, description, _start in inputs:
        variables.append(NativeVariable(name, len(variables), "Float64", "input", "continuous", float(starts[name]),
                                        unit or "1", description))
    for name, unit, description, _start in outputs:
        variables.append(NativeVariable(name, len(variables), "Float64", "output", "continuous", None,
                                        unit or "1", description))
    return variables


def _c_string(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _c_value(variable: NativeVariable) -> str:
    if variable.type == "String":
        return _c_string(str(variable.start or ""))
    if variable.type == "Int32":
        return str(int(variable.start or 0))
    value = float(variable.start or 0.0)
    if not math.isfinite(value):
        raise ValueError(f"start value of {variable.name} is not finite")
    return repr(value)


def variables_header(component: str, variables: list[NativeVariable], token: str) -> str:
    """``variables.h``: the model identifier, token, ModelVariables struct and the MODEL_VARIABLES table."""
    c_types = {"Float64": "double {};", "Int32": "int32_t {};", "String": "char {}[STRING_CAPACITY];"}
    causality = {"parameter": "Parameter", "input": "Input", "output": "Output", "local": "Local"}
    variability = {"fixed": "Fixed", "tunable": "Tunable", "discrete": "Discrete", "continuous": "Continuous"}
    lines = [
        f"/* variables.h of the native {component}.fmu: generated by orchestrator/native_build.py from",
        f" * auv_cosim.parameters.SCHEMAS[\"{component}\"] and the pythonfmu FMU's inputs and outputs.  Do not edit. */",
        "#ifndef VARIABLES_H", "#define VARIABLES_H", "", "#include <stdint.h>", "",
        f"#define MODEL_IDENTIFIER {_c_string(NATIVE_SPECS[component].identifier)}",
        f"#define INSTANTIATION_TOKEN {_c_string(token)}",
        f"#define STRING_CAPACITY {NATIVE_SPECS[component].string_capacity}",
        f"#define MODEL_STATUS_VARIABLE {STATUS_VARIABLE[0]}", "",
        "typedef struct {",
    ]
    lines += [f"    {c_types[v.type].format(v.name)} /* {v.value_reference}: {v.unit or v.type} */" for v in variables]
    lines += ["} ModelVariables;", "", "/* X(name, value reference, type, causality, variability, start) */",
              "#define MODEL_VARIABLES(X) \\"]
    rows = [f"    X({v.name}, {v.value_reference}, {v.type}, {causality[v.causality]}, {variability[v.variability]}, "
            f"{_c_value(v)})" for v in variables]
    lines += [row + " \\" for row in rows[:-1]] + [rows[-1], ""]
    from auv_cosim.parameters import VEHICLE_SCHEMA

    vehicle = [name for name, *_ in VEHICLE_SCHEMA]
    if all(name in {v.name for v in variables} for name in vehicle):
        # An AuvVehicle (auv_vehicle.h) from the variables of the same names: beta_max is this FMU's
        # beta_max (for the controller its saturation, which make_controller also gives the vehicle).
        copies = " ".join(f"(p)->{name} = (v)->{name};" for name in vehicle)
        lines += ["/* AuvVehicle *p from the ModelVariables *v of the same names */",
                  f"#define AUV_VEHICLE_FROM_VARIABLES(p, v) do {{ {copies} }} while (0)", ""]
    lines += ["#endif", ""]
    for v in variables:
        if v.type == "String" and len(str(v.start).encode()) >= NATIVE_SPECS[component].string_capacity:
            raise ValueError(f"start value of {v.name} is longer than STRING_CAPACITY")
    return "\n".join(lines)


def _token(digest: str) -> str:
    """A GUID-shaped token from a content digest (deterministic builds)."""
    return "{" + f"{digest[:8]}-{digest[8:12]}-{digest[12:16]}-{digest[16:20]}-{digest[20:32]}" + "}"


def _unit_definitions(variables: list[NativeVariable]) -> list[str]:
    from orchestrator.fmu_build import unit_base

    lines = ["  <UnitDefinitions>"]
    for unit in sorted({v.unit for v in variables if v.type == "Float64"}):
        exponents, factor = unit_base(unit)
        attributes = "".join(f" {k}={quoteattr(str(e))}" for k, e in sorted(exponents.items()))
        if factor != 1.0:
            attributes += f" factor={quoteattr(repr(factor))}"
        lines += [f"    <Unit name={quoteattr(unit)}>", f"      <BaseUnit{attributes}/>", "    </Unit>"]
    lines.append("  </UnitDefinitions>")
    return lines


def _start_attribute(variable: NativeVariable) -> str:
    if variable.start is None or variable.causality == "local":
        return ""
    if variable.type == "Float64":
        return f" start={quoteattr(repr(float(variable.start)))}"
    return f" start={quoteattr(str(variable.start))}"


def _initial(variable: NativeVariable) -> str:
    if variable.causality == "parameter":
        return ' initial="exact"'
    if variable.causality == "output":
        return ' initial="calculated"'
    return ""


def model_description_fmi2(component: str, variables: list[NativeVariable], token: str, sources: list[str],
                           description: str) -> str:
    start, stop, step = DEFAULT_EXPERIMENT
    identifier = NATIVE_SPECS[component].identifier
    lines = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        f'<fmiModelDescription fmiVersion="2.0" modelName={quoteattr(NATIVE_SPECS[component].model_name)}'
        f' guid={quoteattr(token)}'
        f' description={quoteattr(description)} generationTool={quoteattr(GENERATION_TOOL)}'
        ' variableNamingConvention="structured" numberOfEventIndicators="0">',
        f'  <CoSimulation modelIdentifier={quoteattr(identifier)} needsExecutionTool="false"'
        ' canHandleVariableCommunicationStepSize="true" canInterpolateInputs="false" maxOutputDerivativeOrder="0"'
        ' canRunAsynchronuously="false" canBeInstantiatedOnlyOncePerProcess="false"'
        ' canNotUseMemoryManagementFunctions="false" canGetAndSetFMUstate="true" canSerializeFMUstate="true"'
        ' providesDirectionalDerivative="false">',
        "    <SourceFiles>",
        *[f"      <File name={quoteattr(name)}/>" for name in sources],
        "    </SourceFiles>",
        "  </CoSimulation>",
        *_unit_definitions(variables),
        "  <LogCategories>",
        '    <Category name="logStatusError" description="Messages of calls that return fmi2Error"/>',
        '    <Category name="logStatusWarning" description="Messages of calls that return fmi2Warning"/>',
        '    <Category name="logEvents" description="Information messages"/>',
        "  </LogCategories>",
        f'  <DefaultExperiment startTime="{start!r}" stopTime="{stop!r}" stepSize="{step!r}"/>',
        "  <ModelVariables>",
    ]
    fmi2_type = {"Float64": "Real", "Int32": "Integer", "String": "String"}
    for v in variables:
        unit = f" unit={quoteattr(v.unit)}" if v.type == "Float64" else ""
        lines += [
            f"    <!-- index {v.value_reference + 1} -->",
            f"    <ScalarVariable name={quoteattr(v.name)} valueReference=\"{v.value_reference}\""
            f" description={quoteattr(v.description)} causality=\"{v.causality}\" variability=\"{v.variability}\""
            f"{_initial(v)}>",
            f"      <{fmi2_type[v.type]}{_start_attribute(v)}{unit}/>",
            "    </ScalarVariable>",
        ]
    outputs = [v for v in variables if v.causality == "output"]
    lines += ["  </ModelVariables>", "  <ModelStructure>", "    <Outputs>"]
    # Outputs change in doStep only: no direct feedthrough from the inputs at a communication point.
    lines += [f'      <Unknown index="{v.value_reference + 1}" dependencies=""/>' for v in outputs]
    lines += ["    </Outputs>", "    <InitialUnknowns>"]
    lines += [f'      <Unknown index="{v.value_reference + 1}"/>' for v in outputs]
    lines += ["    </InitialUnknowns>", "  </ModelStructure>", "</fmiModelDescription>", ""]
    return "\n".join(lines)


def model_description_fmi3(component: str, variables: list[NativeVariable], token: str, description: str) -> str:
    start, stop, step = DEFAULT_EXPERIMENT
    identifier = NATIVE_SPECS[component].identifier
    time_vr = len(variables)
    lines = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        f'<fmiModelDescription fmiVersion="3.0" modelName={quoteattr(NATIVE_SPECS[component].model_name)}'
        f' instantiationToken={quoteattr(token)} description={quoteattr(description)}'
        f' generationTool={quoteattr(GENERATION_TOOL)} variableNamingConvention="structured">',
        f'  <CoSimulation modelIdentifier={quoteattr(identifier)} canHandleVariableCommunicationStepSize="true"'
        ' canGetAndSetFMUState="true" canSerializeFMUState="true" providesDirectionalDerivatives="false"'
        ' hasEventMode="false" providesIntermediateUpdate="false" canReturnEarlyAfterIntermediateUpdate="false"'
        ' fixedInternalStep="false"/>',
        *_unit_definitions(variables + [NativeVariable("time", time_vr, "Float64", "independent", "continuous",
                                                       None, "s", "")]),
        "  <LogCategories>",
        '    <Category name="logStatusError" description="Messages of calls that return fmi3Error"/>',
        '    <Category name="logStatusWarning" description="Messages of calls that return fmi3Warning"/>',
        '    <Category name="logEvents" description="Information messages"/>',
        "  </LogCategories>",
        f'  <DefaultExperiment startTime="{start!r}" stopTime="{stop!r}" stepSize="{step!r}"/>',
        "  <ModelVariables>",
        f'    <Float64 name="time" valueReference="{time_vr}" causality="independent" variability="continuous"'
        ' unit="s" description="simulation time"/>',
    ]
    for v in variables:
        attributes = (f"name={quoteattr(v.name)} valueReference=\"{v.value_reference}\" "
                      f"description={quoteattr(v.description)} causality=\"{v.causality}\" "
                      f"variability=\"{v.variability}\"{_initial(v)}")
        if v.type == "String":
            if v.start is None:
                lines.append(f"    <String {attributes}/>")
            else:
                lines += [f"    <String {attributes}>", f"      <Start value={quoteattr(str(v.start))}/>",
                          "    </String>"]
        else:
            unit = f" unit={quoteattr(v.unit)}" if v.type == "Float64" else ""
            lines.append(f"    <{v.type} {attributes}{unit}{_start_attribute(v)}/>")
    outputs = [v for v in variables if v.causality == "output"]
    lines += ["  </ModelVariables>", "  <ModelStructure>"]
    lines += [f'    <Output valueReference="{v.value_reference}" dependencies=""/>' for v in outputs]
    lines += [f'    <InitialUnknown valueReference="{v.value_reference}"/>' for v in outputs]
    lines += ["  </ModelStructure>", "</fmiModelDescription>", ""]
    return "\n".join(lines)


def build_description_fmi3(component: str, sources: list[str]) -> str:
    lines = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        '<fmiBuildDescription fmiVersion="3.0">',
        f'  <BuildConfiguration modelIdentifier={quoteattr(NATIVE_SPECS[component].identifier)}>',
        '    <SourceFileSet language="C99">',
        *[f"      <SourceFile name={quoteattr(name)}/>" for name in sources],
        "    </SourceFileSet>",
        "  </BuildConfiguration>",
        "</fmiBuildDescription>",
        "",
    ]
    return "\n".join(lines)


def fmi_headers() -> Path:
    """The FMI 2.0 and 3.0 headers (fmpy ships them in its ``c-code`` directory)."""
    import fmpy

    return Path(fmpy.__file__).parent / "c-code"


def component_sources(component: str, fmi_version: int, model_dir: Path | None = None) -> dict[str, bytes]:
    """``{file name: bytes}`` of everything the FMU's binary is compiled from (flat, as in ``sources/``).

    Every header of fmus/common/native/, the FMI layer, model_common.c and the
    spec's common sources, and every file of the component's own
    ``native/`` folder (or ``model_dir``: another model with the same variables, e.g. the benchmark's
    do-nothing floor); ``variables.h`` is generated, its token a digest of the rest.
    """
    spec = NATIVE_SPECS[component]
    files = {path.name: path.read_bytes() for path in sorted(COMMON_DIR.glob("*.h"))}
    for name in (FMI_LAYER[fmi_version], "model_common.c", *spec.common_sources):
        files[name] = (COMMON_DIR / name).read_bytes()
    for path in sorted(Path(model_dir or own_dir(component)).iterdir()):
        if path.suffix in (".c", ".h"):
            if path.name in files:
                raise ValueError(f"{path}: the name {path.name} is taken by a shared source")
            files[path.name] = path.read_bytes()
    variables = native_variables(component)
    digest = hashlib.sha256(f"fmi{fmi_version}\0".encode())
    for name in sorted(files):
        digest.update(name.encode() + b"\0" + files[name] + b"\0")
    digest.update(variables_header(component, variables, "").encode())
    files["variables.h"] = variables_header(component, variables, _token(digest.hexdigest())).encode()
    return files


def token_of(sources: dict[str, bytes]) -> str:
    """The instantiation token written into ``variables.h``."""
    for line in sources["variables.h"].decode().splitlines():
        if line.startswith("#define INSTANTIATION_TOKEN"):
            return line.split('"')[1]
    raise ValueError("variables.h has no INSTANTIATION_TOKEN")


def c_files(component: str, fmi_version: int, model_dir: Path | None = None) -> list[str]:
    """The translation units of the FMU, in compile order."""
    own = sorted(p.name for p in Path(model_dir or own_dir(component)).glob("*.c"))
    return [FMI_LAYER[fmi_version], "model_common.c", *NATIVE_SPECS[component].common_sources, *own]


def _run_compiler(command: list[str], compiler: str) -> None:
    try:
        done = subprocess.run(command, capture_output=True, text=True, timeout=300)
    except FileNotFoundError:
        raise NativeBuildError(f"C compiler {compiler!r} not found (set $CC)") from None
    output = (done.stdout + done.stderr).strip()
    if done.returncode != 0 or output:
        raise NativeBuildError(f"{' '.join(command)} failed:\n{output}")


def _preprocessed(compiler: str, includes: list[str], source: Path) -> bytes:
    """The preprocessed text of ``source``: the key of its object (it changes with every header it includes)."""
    done = subprocess.run([compiler, *CFLAGS, "-E", "-P", *includes, str(source)], capture_output=True, timeout=120)
    if done.returncode != 0:
        raise NativeBuildError(f"{compiler} -E {source.name} failed:\n{done.stderr.decode(errors='replace')}")
    return done.stdout


def compile_binary(source_dir: Path, out: Path, files: list[str], compiler: str = "", windows: bool = False,
                   object_cache: Path | None = None) -> None:
    """Compile ``files`` of ``source_dir`` into the shared library ``out`` with the project's CFLAGS.

    Each file is compiled to an object, then linked.  ``object_cache``: a
    directory of objects keyed by the compiler, the flags, the file and every
    header of ``source_dir``, so that the FMUs of one build compile a shared
    source (linalg.c, the kernels) once per platform, not once per FMU.
    Raises :class:`NativeBuildError` with the compiler's output when it fails or prints anything.
    """
    compiler = compiler or os.environ.get("CC") or "gcc"
    includes = [f"-I{source_dir}", f"-I{fmi_headers()}"]
    objects = []
    with tempfile.TemporaryDirectory(prefix="auv_native_objects_") as tmp:
        for name in files:
            key = hashlib.sha256(f"{compiler}\0{' '.join(CFLAGS)}\0{name}\0".encode()
                                 + _preprocessed(compiler, includes, source_dir / name)).hexdigest()[:32]
            cached = Path(object_cache or tmp) / f"{Path(name).stem}-{key}.o"
            if not cached.is_file():
                staged = Path(tmp) / f"{Path(name).stem}-{key}.{threading.get_ident()}.o"
                _run_compiler([compiler, *CFLAGS, "-c", "-o", str(staged), *includes, str(source_dir / name)],
                              compiler)
                os.replace(staged, cached)  # whole or not at all, also for a build in another thread
            objects.append(str(cached))
        # no link time stamp, no image base hashed from the (temporary) output path, no COFF symbol table
        windows_flags = ["-static-libgcc", "-Wl,--no-insert-timestamp", "-Wl,--disable-auto-image-base", "-s"]
        link = [compiler, "-shared", "-o", str(out), *objects] + (windows_flags if windows else ["-lm"])
        _run_compiler(link, compiler)


def _write_zip(dest: Path, members: dict[str, bytes]) -> None:
    """A deterministic zip (sorted members, fixed time stamps), written atomically."""
    dest.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(suffix=".fmu", dir=dest.parent)
    os.close(fd)
    try:
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
            for name in sorted(members):
                info = zipfile.ZipInfo(name, date_time=(2020, 1, 1, 0, 0, 0))
                info.external_attr = 0o644 << 16
                info.compress_type = zipfile.ZIP_DEFLATED
                zf.writestr(info, members[name])
        os.chmod(tmp, 0o644)
        os.replace(tmp, dest)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def build_native_fmu(component: str, fmi_version: int, dest: Path, windows: bool | None = None,
                     model_dir: Path | None = None, object_cache: Path | None = None) -> Path:
    """Build the native ``component`` FMU for FMI ``fmi_version`` (2 or 3) at ``dest``; returns ``dest``.

    ``windows``: also cross-compile the win64 binary (default: when ``x86_64-w64-mingw32-gcc`` is found).
    ``model_dir``: compile that folder's config.h and model.c instead of the component's own (the same
    variables, other equations).  ``object_cache``: see :func:`compile_binary`.
    """
    dest = Path(dest)
    sources = component_sources(component, fmi_version, model_dir)
    token = token_of(sources)
    identifier = NATIVE_SPECS[component].identifier
    description = NATIVE_SPECS[component].description
    variables = native_variables(component)
    compiled = c_files(component, fmi_version, model_dir)
    members = {f"sources/{name}": data for name, data in sources.items()}
    if fmi_version == 2:
        members["modelDescription.xml"] = model_description_fmi2(
            component, variables, token, compiled, description).encode()
        platform_dirs = {"linux": "linux64", "windows": "win64"}
    else:
        members["modelDescription.xml"] = model_description_fmi3(
            component, variables, token, description).encode()
        members["sources/buildDescription.xml"] = build_description_fmi3(component, compiled).encode()
        platform_dirs = {"linux": "x86_64-linux", "windows": "x86_64-windows"}
    if windows is None:
        windows = shutil.which(MINGW) is not None
    with tempfile.TemporaryDirectory(prefix=f"auv_native_{component}_") as tmp:
        source_dir = Path(tmp) / "sources"
        source_dir.mkdir()
        for name, data in sources.items():
            (source_dir / name).write_bytes(data)
        binary = Path(tmp) / f"{identifier}.so"
        compile_binary(source_dir, binary, compiled, object_cache=object_cache)
        members[f"binaries/{platform_dirs['linux']}/{identifier}.so"] = binary.read_bytes()
        if windows:
            dll = Path(tmp) / f"{identifier}.dll"
            compile_binary(source_dir, dll, compiled, compiler=MINGW, windows=True, object_cache=object_cache)
            members[f"binaries/{platform_dirs['windows']}/{identifier}.dll"] = dll.read_bytes()
    _write_zip(dest, members)
    return dest


def native_fmu_names(component: str) -> dict[int, str]:
    """File names of the native FMUs of ``component`` by FMI version."""
    return {2: f"{component}.fmu", 3: f"{component}_fmi3.fmu"}


def build_native_fmus(out_dir: Path) -> dict[str, Path]:
    """Every native FMU into ``out_dir``: ``{file stem: path}`` (``plant``, ``plant_fmi3``, ``estimator``, ...).

    The FMUs are compiled side by side (one thread per core waiting on its compiler), in the loop's order.
    """
    from concurrent.futures import ThreadPoolExecutor

    # FMI 2.0 builds first: the FMI 3.0 ones then find every shared object in the cache
    jobs = [(component, version, Path(out_dir) / native_fmu_names(component)[version])
            for version in (2, 3) for component in native_components()]
    with tempfile.TemporaryDirectory(prefix="auv_native_cache_") as cache, \
            ThreadPoolExecutor(max_workers=max(1, os.cpu_count() or 1)) as pool:
        futures = [pool.submit(build_native_fmu, component, version, dest, object_cache=Path(cache))
                   for component, version, dest in jobs]
        built = {dest.stem: future.result() for (_c, _v, dest), future in zip(jobs, futures)}
    return {stem: built[stem] for component in native_components()
            for stem in (Path(name).stem for name in native_fmu_names(component).values())}
