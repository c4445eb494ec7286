"""Reading, validating and packing the SSP: ``SystemStructure.ssd``, SSV parameter sets, the ``.ssp`` archive.

The subset read here is the portable SSP 1.0 one the project writes: one flat
root system of FMU components, component-to-component connections, parameter
bindings either on a component (bare parameter names, as libcosim reads them)
or on the system (names ``<component>.<parameter>``), each from an SSV file
(``source``, relative to the SSD) or inline ``ParameterValues``, with the
``prefix`` attribute prepended to the names (SSP 1.0, ``TParameterBindings``).

Every problem with the user's files is raised as :class:`UserError`, one line
naming the file and what is wrong.
"""

from __future__ import annotations

import collections
import contextlib
import dataclasses
import functools
import os
import threading
import zipfile
from dataclasses import dataclass, field

from lxml import etree

from . import archives
from .errors import UserError

SSD_NAME = "SystemStructure.ssd"
SSD_SCHEMA = "SystemStructureDescription.xsd"
SSV_SCHEMA = "SystemStructureParameterValues.xsd"
NS = {
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
}
VALUE_TYPES = ("Real", "Integer", "Boolean", "String")
#: FMI type of each Python type of :data:`auv_cosim.parameters.SCHEMAS`.
FMI_TYPE_OF = {float: "Real", int: "Integer", bool: "Boolean", str: "String"}
#: The scenario whose values pack_ssp binds in the SSD (the paper's headline figure).
DEFAULT_SCENARIO = "fig07"


@dataclass(frozen=True)
class Parameter:
    """One parameter value as written in an SSV or on the command line (text, not yet converted)."""

    name: str  #: ``<component>.<parameter>`` after resolution
    type: str | None  #: SSV value element (Real, Integer, Boolean, String); None from the command line
    value: str
    origin: str  #: file or option it came from, for messages


@dataclass(frozen=True)
class Connection:
    start_element: str
    start_connector: str
    end_element: str
    end_connector: str

    def __str__(self) -> str:
        return f"{self.start_element}.{self.start_connector} -> {self.end_element}.{self.end_connector}"


@dataclass
class Component:
    name: str
    source: str  #: FMU path relative to the SSD
    connectors: dict  #: connector name -> kind (input, output, parameter, ...)


@dataclass
class ParameterSet:
    name: str
    description: str
    path: str
    parameters: tuple  #: of :class:`Parameter`, names as written in the file


@dataclass
class SystemDescription:
    """What the master needs from an SSD."""

    directory: str  #: directory holding the SSD (the SSP root)
    name: str
    components: list  #: of :class:`Component`, in document order (the master's order)
    connections: list  #: of :class:`Connection`
    bindings: list  #: of :class:`Parameter` with resolved ``<component>.<parameter>`` names
    binding_sources: set  #: SSV paths (relative to the SSD) bound by the SSD
    default_set_name: str | None  #: name of the bound parameter sets, if they agree
    start_time: float = 0.0
    stop_time: float | None = None
    step_size: float | None = None  #: OSP FixedStepAlgorithm baseStepSize annotation
    path: str = field(default="")  #: the SSD file
    #: components run with another FMU (``--replace``): name -> the SSD's own ``source``
    replaced: dict = field(default_factory=dict)

    def component(self, name: str) -> Component:
        for c in self.components:
            if c.name == name:
                return c
        raise KeyError(name)

    def fmu_path(self, component: Component) -> str:
        return os.path.normpath(os.path.join(self.directory, component.source))


# ---------------------------------------------------------------------------- XML helpers

def _parse_xml(path: str, what: str):
    """The root of an XML file of the SSP, parsed without DTDs, entities or network (:func:`archives.parse_xml`)."""
    return archives.parse_xml(path, what)


@functools.cache
def _schema(schema_file: str):
    """One of the SSP 1.0 schemas fmpy ships, compiled once per process (reading its XSD files took
    longer than validating a file against it)."""
    import fmpy  # the schemas' directory only: importing fmpy.ssp.ssd for it took 70 ms

    return etree.XMLSchema(file=os.path.join(os.path.dirname(fmpy.__file__), "ssp", "schema", schema_file))


#: One validation at a time per schema object: lxml keeps the error log on the schema.
_SCHEMA_LOCK = threading.Lock()


def schema_problems(root, schema_file: str, path: str) -> list[str]:
    """Problems of an XML tree against one of the SSP 1.0 schemas fmpy ships (empty if valid)."""
    schema = _schema(schema_file)
    with _SCHEMA_LOCK:
        if schema.validate(root):
            return []
        return [f"{path}:{e.line}: {e.message}" for e in schema.error_log]


def _check_schema(root, schema_file: str, path: str, what: str) -> None:
    problems = schema_problems(root, schema_file, path)
    if problems:
        more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
        raise UserError(f"{what} fails the SSP 1.0 schema: {problems[0]}{more}")


# ---------------------------------------------------------------------------- parsed-file cache

#: Most files whose checked contents :func:`_checked` keeps (a few kB each; the scenario matrix is ~90 SSVs).
CACHED_FILES = 1024
_CHECKED: collections.OrderedDict = collections.OrderedDict()


def file_version(path: str) -> tuple | None:
    """What identifies one version of the file at ``path``: absolute path, device, inode, type, size,
    modification and change times (a rewrite, a ``touch`` or a rename over it changes one of them;
    a symbolic link pointed elsewhere, the device and inode); None when it cannot be read."""
    try:
        st = os.stat(path)
    except (OSError, ValueError):
        return None
    # not realpath: its lstat of every component of the path was most of a cache hit's cost
    return (os.path.abspath(path), st.st_dev, st.st_ino, st.st_mode, st.st_size, st.st_mtime_ns, st.st_ctime_ns)


def _checked(path: str, kind: str, read):
    """``read(path)``, remembered per :func:`file_version` of ``path`` (the process re-reads a file only
    when it changed): the SSD and SSV files a run reads were parsed and schema-validated on every run,
    0.1-0.3 s of a repeated run.  Only successful reads are kept, so a refused file is refused again."""
    version = file_version(path)
    key = (kind, version)
    if version is not None and key in _CHECKED:
        _CHECKED.move_to_end(key)
        return _CHECKED[key]
    value = read(path)
    if version is not None and file_version(path) == version:  # not changed while it was read
        _CHECKED[key] = value
        while len(_CHECKED) > CACHED_FILES:
            _CHECKED.popitem(last=False)
    return value


def _float_attribute(element, name: str, path: str):
    raw = element.get(name)
    if raw is None:
        return None
    try:
        return float(raw)
    except ValueError:
        raise UserError(f"{path}: {name}={raw!r} is not a number") from None


# ---------------------------------------------------------------------------- SSV

def _parameters_of(set_element, origin: str) -> list:
    out = []
    for p in set_element.findall("ssv:Parameters/ssv:Parameter", NS):
        typed = [child for child in p if isinstance(child.tag, str) and child.tag.startswith("{" + NS["ssv"] + "}")]
        kinds = [etree.QName(child).localname for child in typed]
        kinds = [k for k in kinds if k in VALUE_TYPES + ("Enumeration", "Binary")]
        if len(kinds) != 1 or kinds[0] not in VALUE_TYPES:
            raise UserError(f"{origin}: parameter {p.get('name')!r} needs one value of type "
                            + ", ".join("ssv:" + k for k in VALUE_TYPES))
        value = p.find("ssv:" + kinds[0], NS).get("value")
        out.append(Parameter(p.get("name"), kinds[0], value, origin))
    return out


def read_parameter_set(path: str) -> ParameterSet:
    """Read and schema-check one SSV file (fmpy's ``read_ssv`` reads the same subset).

    Read once per version of the file in a process (:func:`_checked`); the result is shared: do not
    change it.
    """
    return _checked(path, "ssv", _read_parameter_set)


def _read_parameter_set(path: str) -> ParameterSet:
    root = _parse_xml(path, "SSV parameter set")
    _check_schema(root, SSV_SCHEMA, path, f"parameter set {path}")
    name = root.get("name") or os.path.splitext(os.path.basename(path))[0]
    return ParameterSet(name, root.get("description", ""), path, tuple(_parameters_of(root, path)))


# ---------------------------------------------------------------------------- SSD

def _bindings(element, directory: str, ssd_path: str, prefix_of_element: str):
    """Parameters bound to ``element``: ``(parameters with full names, sources, set names)``."""
    params, sources, set_names = [], set(), []
    for b in element.findall("ssd:ParameterBindings/ssd:ParameterBinding", NS):
        prefix = b.get("prefix", "")
        source = b.get("source")
        if source is not None:
            if b.get("sourceBase", "SSD") != "SSD":
                raise UserError(f"{ssd_path}: ParameterBinding source {source!r}: only sourceBase=\"SSD\" is supported")
            if not archives.inside(directory, source):
                raise UserError(f"{ssd_path}: ParameterBinding source {source!r} points outside the SSP; "
                                "sources are paths inside it, relative to the SSD")
            path = os.path.join(directory, source)
            if not os.path.isfile(path):
                raise UserError(f"{ssd_path}: ParameterBinding source {source!r} does not exist in the SSP")
            pset = read_parameter_set(path)
            sources.add(os.path.normpath(source))
            sets = [(pset.name, pset.parameters)]
        else:
            origin = f"{ssd_path} (inline ParameterValues)"
            sets = [(s.get("name"), _parameters_of(s, origin))
                    for s in b.findall("ssd:ParameterValues/ssv:ParameterSet", NS)]
        for set_name, parameters in sets:
            set_names.append(set_name)
            for p in parameters:
                params.append(Parameter(prefix_of_element + prefix + p.name, p.type, p.value, p.origin))
    return params, sources, set_names


#: SSD path -> (the versions of the SSD and its bound SSV files, the SystemDescription read from them).
_SYSTEMS: collections.OrderedDict = collections.OrderedDict()


def read_ssd(directory: str) -> SystemDescription:
    """Read and check ``SystemStructure.ssd`` in ``directory`` (an extracted SSP).

    Checks the SSP 1.0 schema, the flat-system subset, component and connector
    names of every connection, and the bound SSV files.  Variables inside the
    FMUs are checked by the master (:func:`orchestrator.master.check_connections`).
    Read once per version of the SSD and its SSV files in a process (a sweep's
    runs read the same SSP); each call returns its own copy, which the caller
    may change (``--replace``).
    """
    path = os.path.join(directory, SSD_NAME)
    cached = _SYSTEMS.get(path)
    if cached is not None and cached[0] == _system_versions(path, cached[1]):
        _SYSTEMS.move_to_end(path)
        return _copy_of(cached[1])
    before = file_version(path)
    system = _read_ssd(directory, path)
    versions = _system_versions(path, system)
    if before is not None and versions[0] == before and None not in versions:  # not changed while read
        _SYSTEMS[path] = (versions, system)
        while len(_SYSTEMS) > CACHED_FILES:
            _SYSTEMS.popitem(last=False)
        return _copy_of(system)
    return system


def _system_versions(path: str, system: SystemDescription) -> tuple:
    sources = sorted(system.binding_sources)
    return (file_version(path),) + tuple(file_version(os.path.join(system.directory, s)) for s in sources)


def _copy_of(system: SystemDescription) -> SystemDescription:
    return dataclasses.replace(system, components=list(system.components), connections=list(system.connections),
                               bindings=list(system.bindings), binding_sources=set(system.binding_sources),
                               replaced=dict(system.replaced))


def _read_ssd(directory: str, path: str) -> SystemDescription:
    root = _checked(path, "ssd", _read_checked_ssd)
    system = root.find("ssd:System", NS)
    if system.find("ssd:Elements/ssd:System", NS) is not None:
        raise UserError(f"{path}: nested systems are not supported (one flat root system)")
    components = []
    for c in system.findall("ssd:Elements/ssd:Component", NS):
        connectors = {k.get("name"): k.get("kind") for k in c.findall("ssd:Connectors/ssd:Connector", NS)}
        if c.get("source") is None:
            raise UserError(f"{path}: component {c.get('name')!r} has no source")
        if not archives.inside(directory, c.get("source")):
            raise UserError(f"{path}: component {c.get('name')!r}: source {c.get('source')!r} points outside the "
                            "SSP; sources are paths inside it, relative to the SSD")
        components.append(Component(c.get("name"), c.get("source"), connectors))
    names = [c.name for c in components]
    if len(set(names)) != len(names):
        raise UserError(f"{path}: component names are not unique: {', '.join(names)}")

    connections = []
    by_name = {c.name: c for c in components}
    for k in system.findall("ssd:Connections/ssd:Connection", NS):
        conn = Connection(k.get("startElement"), k.get("startConnector"), k.get("endElement"), k.get("endConnector"))
        for element, connector, kinds in ((conn.start_element, conn.start_connector, ("output", "parameter", "calculatedParameter")),
                                          (conn.end_element, conn.end_connector, ("input", "parameter"))):
            if element is None:
                raise UserError(f"{path}: connection {conn} leaves the system; only component-to-component connections are supported")
            if element not in by_name:
                raise UserError(f"{path}: connection {conn}: no component {element!r} (components: {', '.join(names)})")
            kind = by_name[element].connectors.get(connector)
            if kind is None:
                raise UserError(f"{path}: connection {conn}: component {element!r} has no connector {connector!r}")
            if kind not in kinds:
                raise UserError(f"{path}: connection {conn}: connector {element}.{connector} is an {kind}, expected {' or '.join(kinds)}")
        connections.append(conn)
    ends = [(c.end_element, c.end_connector) for c in connections]
    for end in set(ends):
        if ends.count(end) > 1:
            raise UserError(f"{path}: input {end[0]}.{end[1]} has more than one incoming connection")

    bindings, sources, set_names = _bindings(system, directory, path, "")
    for c in system.findall("ssd:Elements/ssd:Component", NS):
        b, s, n = _bindings(c, directory, path, c.get("name") + ".")
        bindings += b
        sources |= s
        set_names += n
    distinct = sorted(set(n for n in set_names if n))
    default_set_name = distinct[0] if len(distinct) == 1 else None

    start_time, stop_time, step_size = 0.0, None, None
    experiment = root.find("ssd:DefaultExperiment", NS)
    if experiment is not None:
        start_time = _float_attribute(experiment, "startTime", path) or 0.0
        stop_time = _float_attribute(experiment, "stopTime", path)
        algorithm = experiment.find("ssd:Annotations/ssc:Annotation/osp:Algorithm/osp:FixedStepAlgorithm", NS)
        if algorithm is not None:
            step_size = _float_attribute(algorithm, "baseStepSize", path)
    if start_time != 0.0:
        raise UserError(f"{path}: DefaultExperiment startTime={start_time}: only 0 is supported")
    return SystemDescription(directory, root.get("name") or "", components, connections, bindings, sources,
                             default_set_name, start_time, stop_time, step_size, path)


def _read_checked_ssd(path: str):
    """The root of the SSD at ``path``, parsed and validated against the SSP 1.0 schema (read only)."""
    root = _parse_xml(path, "system structure description")
    _check_schema(root, SSD_SCHEMA, path, f"system structure description {path}")
    return root


# ---------------------------------------------------------------------------- SSP archive

def open_ssp(ssp_path: str, workdir: str) -> str:
    """The directory of the SSD: ``ssp_path`` itself if it is a directory, else the archive extracted into ``workdir``.

    Only what a run reads is extracted (:func:`ssp_members_used`): the SSD, the SSV files under
    ``resources/`` and the files the SSD's components and parameter bindings name; an archive with an
    unsafe or duplicate member name, a member over the size limits of :mod:`orchestrator.archives`,
    or a path that is not a regular file (a FIFO, ``/dev/zero``) is refused with one line.
    """
    if os.path.isdir(ssp_path):
        if not os.path.isfile(os.path.join(ssp_path, SSD_NAME)):
            raise UserError(f"{ssp_path}: directory has no {SSD_NAME}")
        return ssp_path
    if not os.path.lexists(ssp_path):
        raise UserError(f"{ssp_path}: no such SSP file (build it with `auv-cosim build`)")
    with archives.open_archive(ssp_path, "SSP") as zf:
        names = zf.namelist()
        if SSD_NAME not in names:
            raise UserError(f"{ssp_path}: not an SSP: the archive has no {SSD_NAME} at its root")
        os.makedirs(workdir, exist_ok=True)
        archives.extract_members(zf, ssp_path, [SSD_NAME], workdir)
        with reported_as(ssp_path, workdir):
            used = ssp_members_used(os.path.join(workdir, SSD_NAME), names)
        archives.extract_members(zf, ssp_path, used, workdir)
    return workdir


def ssp_members_used(ssd_path: str, names) -> list[str]:
    """The archive members a run reads besides the SSD: ``resources/*.ssv`` and the sources the SSD names.

    Sources leaving the archive are left to :func:`read_ssd`, which refuses them.
    """
    root = _parse_xml(ssd_path, "system structure description")
    wanted = {n for n in names if n.startswith("resources/") and n.endswith(".ssv") and n.count("/") == 1}
    for element in root.iter(f"{{{NS['ssd']}}}Component", f"{{{NS['ssd']}}}ParameterBinding"):
        source = element.get("source")
        if source and archives.inside("", source):
            wanted.add(os.path.normpath(source).replace(os.sep, "/"))
    return sorted(n for n in names if n in wanted)


@contextlib.contextmanager
def reported_as(archive: str, directory: str):
    """Inside, a :class:`UserError` naming a file of the temporary extraction ``directory`` names the
    user's ``archive`` instead (``<archive>/<member>``): the extraction is gone when the user reads it."""
    try:
        yield
    except UserError as exc:
        text = str(exc)
        prefix = os.path.normpath(directory)
        if archive != directory and prefix in text:
            exc.args = (text.replace(prefix, os.path.normpath(archive)),) + exc.args[1:]
        raise


def scenarios_in(system: SystemDescription) -> dict:
    """Scenario parameter sets of an SSP: every ``resources/*.ssv`` that the SSD does not bind, by name."""
    resources = os.path.join(system.directory, "resources")
    out = {}
    if os.path.isdir(resources):
        for fname in sorted(os.listdir(resources)):
            rel = os.path.normpath(os.path.join("resources", fname))
            if fname.endswith(".ssv") and rel not in system.binding_sources:
                pset = read_parameter_set(os.path.join(resources, fname))
                out[pset.name] = pset
    return out


def find_scenario(system: SystemDescription, name: str | None) -> ParameterSet | None:
    """The scenario ``name`` of the SSP, or None: ``resources/<name>.ssv`` when that file carries the
    name (the project's layout: one file read), else the scan of :func:`scenarios_in`."""
    if not name:
        return None
    rel = os.path.normpath(os.path.join("resources", f"{name}.ssv"))
    path = os.path.join(system.directory, rel)
    if rel not in system.binding_sources and archives.inside("", f"resources/{name}.ssv") and os.path.isfile(path):
        pset = read_parameter_set(path)
        if pset.name == name:
            return pset
    return scenarios_in(system).get(name)


def scenarios_in_directory(directory: str) -> dict:
    """Scenario parameter sets of a source directory (``ssp/`` with ``scenarios/``, or a directory of SSV files)."""
    sub = os.path.join(directory, "scenarios")
    folder = sub if os.path.isdir(sub) else directory
    out = {}
    for fname in sorted(os.listdir(folder)):
        if fname.endswith(".ssv"):
            pset = read_parameter_set(os.path.join(folder, fname))
            out[pset.name] = pset
    return out


def _component_set_xml(name: str, description: str, parameters: list) -> bytes:
    ssv = NS["ssv"]
    root = etree.Element(f"{{{ssv}}}ParameterSet", nsmap={"ssv": ssv}, version="1.0", name=name,
                         description=description)
    params = etree.SubElement(root, f"{{{ssv}}}Parameters")
    for p in parameters:
        element = etree.SubElement(params, f"{{{ssv}}}Parameter", name=p.name)
        etree.SubElement(element, f"{{{ssv}}}{p.type}", value=p.value)
    return etree.tostring(root, xml_declaration=True, encoding="UTF-8", pretty_print=True)


def component_parameter_sets(scenario_ssv: str, components) -> dict:
    """Split a scenario SSV (``<component>.<parameter>`` names) into one SSV per component (bare names).

    Returns ``{component: SSV bytes}``; the set name is the scenario's, so
    libcosim's parameter set of that name (and its default set) is the scenario.
    """
    pset = read_parameter_set(scenario_ssv)
    out = {}
    for component in components:
        mine = [Parameter(p.name[len(component) + 1:], p.type, p.value, p.origin)
                for p in pset.parameters if p.name.startswith(component + ".")]
        out[component] = _component_set_xml(pset.name, f"{component} parameters of {pset.name}: {pset.description}",
                                            mine)
    return out


def pack_ssp(out_path: str, ssd_path: str, fmu_paths: dict, ssv_paths, default_scenario: str = DEFAULT_SCENARIO,
             extra_files: dict | None = None) -> str:
    """Write an SSP archive: the SSD at the root, FMUs and SSV files under ``resources/``.

    Parameters
    ----------
    out_path : str
        The ``.ssp`` to write (atomically: temp file in the same directory, then ``os.replace``).
    ssd_path : str
        ``ssp/SystemStructure.ssd``.
    fmu_paths : dict
        ``{component: path of its .fmu}``, stored as the component's ``source``.
    ssv_paths : iterable of str
        Scenario SSV files, stored as ``resources/<file name>``.
    default_scenario : str
        Scenario split into the per-component sets the SSD binds
        (``resources/<component>.ssv``, bare names).
    extra_files : dict, optional
        ``{archive name: path}`` of further files (e.g. an FMU's
        ``modelDescription.xml`` and binaries when the SSP is also an FMU).
    """
    root = _parse_xml(ssd_path, "system structure description")
    _check_schema(root, SSD_SCHEMA, ssd_path, f"system structure description {ssd_path}")
    components = [c.get("name") for c in root.findall("ssd:System/ssd:Elements/ssd:Component", NS)]
    sources = {c.get("name"): c.get("source") for c in root.findall("ssd:System/ssd:Elements/ssd:Component", NS)}
    missing = [c for c in components if c not in fmu_paths]
    if missing:
        raise UserError(f"pack_ssp: no FMU given for component(s) {', '.join(missing)}")
    ssv_paths = list(ssv_paths)
    by_name = {os.path.splitext(os.path.basename(p))[0]: p for p in ssv_paths}
    if default_scenario not in by_name:
        raise UserError(f"pack_ssp: default scenario {default_scenario!r} is not among the SSV files")
    component_sets = component_parameter_sets(by_name[default_scenario], components)
    bound = {os.path.normpath(b.get("source")): b for b in root.iter(f"{{{NS['ssd']}}}ParameterBinding")
             if b.get("source")}
    out_dir = os.path.dirname(os.path.abspath(out_path))
    os.makedirs(out_dir, exist_ok=True)
    tmp = out_path + ".tmp"
    try:
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
            zf.write(ssd_path, SSD_NAME)
            for component in components:
                zf.write(fmu_paths[component], sources[component])
                name = os.path.normpath(f"resources/{component}.ssv")
                if name in bound:
                    zf.writestr(name, component_sets[component])
            for p in ssv_paths:
                arcname = "resources/" + os.path.basename(p)
                if os.path.normpath(arcname) in bound:
                    raise UserError(f"pack_ssp: scenario file {p} collides with the bound set {arcname}")
                zf.write(p, arcname)
            for arcname, p in (extra_files or {}).items():
                zf.write(p, arcname)
        os.replace(tmp, out_path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
    return out_path
