"""Named scenarios: read the SSV parameter sets of ``ssp/scenarios/``.

One scenario is one SSP 1.0 ``ssv:ParameterSet`` file whose ``name`` is the
scenario name and whose ``description`` is a one-line caption with the paper's
values.  Parameter names are ``<component>.<parameter>`` with the component
one of ``plant``, ``estimator``, ``controller`` and the parameter an entry of
:data:`auv_cosim.parameters.SCHEMAS`.  The SSV files are the single source of
truth for the scenario matrix; this is the single reader (standard library
``xml.etree`` only, so the FMUs may bundle it).
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET

SSV_NS = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"
COMPONENTS = ("plant", "estimator", "controller")
_TYPES = {"Real": float, "Integer": int, "Boolean": lambda s: int(s.strip().lower() in ("true", "1")), "String": str}


def _default_directory() -> str:
    """``ssp/scenarios`` of the checkout; installed from a wheel, the copy the package ships
    (``orchestrator/_shipped/ssp/scenarios``, see orchestrator/resources.py; a path only, this module
    imports nothing of orchestrator: the FMUs bundle it alone)."""
    parent = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    checkout = os.path.join(parent, "ssp", "scenarios")
    shipped = os.path.join(parent, "orchestrator", "_shipped", "ssp", "scenarios")
    return shipped if not os.path.isdir(checkout) and os.path.isdir(shipped) else checkout


#: Default directory of the scenario files (``<repo>/ssp/scenarios``, or the installed package's copy).
DEFAULT_DIRECTORY = _default_directory()


#: Largest SSV file read (bytes): a parameter set is a few kB.
MAX_SSV_BYTES = 16 * 2**20


def _parse_untrusted(path: str):
    """The root element of an XML file that may come from anyone: a regular file of at most
    :data:`MAX_SSV_BYTES`, without a DOCTYPE or entity declaration (how external entities and entity
    expansion bombs get in; expat sees them before ElementTree builds anything).  ``ValueError`` otherwise."""
    import stat
    import xml.parsers.expat

    try:
        info = os.stat(path)
        if not stat.S_ISREG(info.st_mode):
            raise ValueError(f"{path}: cannot read SSV file: not a regular file (a FIFO or a device?)")
        if info.st_size > MAX_SSV_BYTES:
            raise ValueError(f"{path}: cannot read SSV file: {info.st_size} bytes, at most {MAX_SSV_BYTES}")
        with open(path, "rb") as handle:
            data = handle.read(MAX_SSV_BYTES + 1)
    except OSError as exc:
        raise ValueError(f"{path}: cannot read SSV file: {exc}") from None

    def refuse(*_args):
        raise ValueError("DOCTYPE")

    check = xml.parsers.expat.ParserCreate()
    check.StartDoctypeDeclHandler = refuse
    check.EntityDeclHandler = refuse
    try:
        check.Parse(data, True)
    except ValueError:
        raise ValueError(f"{path}: cannot read SSV file: a DOCTYPE or entity declaration; DTDs and entities are "
                         "not allowed") from None
    except xml.parsers.expat.ExpatError as exc:
        raise ValueError(f"{path}: cannot read SSV file: {exc}") from None
    try:
        return ET.fromstring(data)
    except ET.ParseError as exc:
        raise ValueError(f"{path}: cannot read SSV file: {exc}") from None


def read_ssv(path: str) -> tuple[str, str, dict]:
    """Parse one SSV file.

    Returns
    -------
    (name, description, {"plant": {...}, "estimator": {...}, "controller": {...}})
        Values typed by their SSV element (``ssv:Real`` -> float,
        ``ssv:Integer`` -> int, ``ssv:String`` -> str).

    Raises
    ------
    ValueError
        One line naming the file and the offending parameter, for malformed
        XML, a name without a known component prefix, a missing or unknown
        value element.  Unknown *parameter* names are caught by
        :func:`auv_cosim.parameters.coerce`, which :func:`validate` applies.
    """
    root = _parse_untrusted(path)
    if root.tag != f"{{{SSV_NS}}}ParameterSet":
        raise ValueError(f"{path}: root element is {root.tag!r}, expected ssv:ParameterSet")
    name = root.get("name") or os.path.splitext(os.path.basename(path))[0]
    description = root.get("description", "")
    values: dict = {c: {} for c in COMPONENTS}
    for param in root.iter(f"{{{SSV_NS}}}Parameter"):
        full = param.get("name", "")
        component, _, pname = full.partition(".")
        if component not in COMPONENTS or not pname:
            raise ValueError(f"{path}: parameter {full!r} is not <component>.<name> with component "
                             f"one of {', '.join(COMPONENTS)}")
        typed = [child for child in param if child.tag.startswith(f"{{{SSV_NS}}}")]
        if len(typed) != 1:
            raise ValueError(f"{path}: parameter {full!r} needs exactly one value element")
        kind = typed[0].tag.split("}", 1)[1]
        if kind not in _TYPES:
            raise ValueError(f"{path}: parameter {full!r} has value type ssv:{kind}; allowed: "
                             + ", ".join("ssv:" + k for k in _TYPES))
        raw = typed[0].get("value")
        if raw is None:
            raise ValueError(f"{path}: parameter {full!r} has no value attribute")
        try:
            values[component][pname] = _TYPES[kind](raw)
        except ValueError:
            raise ValueError(f"{path}: parameter {full!r} value {raw!r} is not a valid ssv:{kind}") from None
    return name, description, values


def validate(values: dict, source: str = "scenario") -> None:
    """Check every component's values against its schema (unknown names or bad types fail)."""
    from .parameters import coerce

    for component in COMPONENTS:
        try:
            coerce(component, values.get(component, {}))
        except ValueError as exc:
            raise ValueError(f"{source}: {exc}") from None


def load_scenarios(directory: str = DEFAULT_DIRECTORY, check: bool = True) -> dict:
    """All scenarios of a directory: ``{name: (description, {"plant": ..., "estimator": ..., "controller": ...})}``.

    Sorted by name.  With ``check`` every parameter set is validated with
    :func:`auv_cosim.parameters.coerce`.  A file whose ``name`` attribute
    differs from its file name is an error (the name is the scenario's key).
    """
    if not os.path.isdir(directory):
        raise ValueError(f"scenario directory {directory!r} does not exist")
    out = {}
    for fname in sorted(os.listdir(directory)):
        if not fname.endswith(".ssv"):
            continue
        path = os.path.join(directory, fname)
        name, description, values = read_ssv(path)
        if name != fname[:-4]:
            raise ValueError(f"{path}: ParameterSet name {name!r} differs from the file name")
        if check:
            validate(values, path)
        out[name] = (description, values)
    return out


def load_scenario(name: str, directory: str = DEFAULT_DIRECTORY) -> tuple[str, dict]:
    """One scenario by name: ``(description, values)``."""
    path = os.path.join(directory, name + ".ssv")
    if not os.path.isfile(path):
        known = sorted(f[:-4] for f in os.listdir(directory) if f.endswith(".ssv")) if os.path.isdir(directory) else []
        raise ValueError(f"unknown scenario {name!r}; known: {', '.join(known)}")
    _name, description, values = read_ssv(path)
    validate(values, path)
    return description, values
