"""FMI 2.0 co-simulation adapter shared by plant.fmu, estimator.fmu and controller.fmu.

Every FMU script defines one subclass of :class:`ComponentSlave` that names its
component (a key of :data:`auv_cosim.parameters.SCHEMAS`), its inputs and
outputs and how one step maps onto the library object.  Everything else, the
parameter registration from the schema, building the component in
``exit_initialization_mode``, validating inputs, the whole-hidden-state
``fmi2GetFMUstate``/``fmi2SetFMUstate`` and status handling, lives here once.

This module is bundled, byte for byte the same, into each FMU as the top-level
module ``auv_fmu_adapter``: when several pythonfmu FMUs load into one Python
process the first imported copy of a module name serves all of them, so a
module name shared by FMUs must carry the very same code (see docs/fmus.md).

Status codes (pythonfmu 0.7.0): ``do_step`` returning False gives fmi2Discard,
a Python exception escaping a callback gives fmi2Fatal and releases the
instance's Python objects (later calls, even fmi2FreeInstance, touch freed
objects), and nothing gives fmi2Error.  So no exception is ever allowed out of
a callback: a bad parameter or input is logged with status fmi2Error
(category ``logStatusError``, visible when the host turns logging on), the
local Integer :data:`STATUS_VARIABLE` is set to 3 and the call is refused.
The native status shim that ``build_fmus`` puts in front of pythonfmu's
library (orchestrator/system_fmu/status_shim.c) turns that flag into
fmi2Error; built strict for these FMUs, it also enforces what FMI 2.0 asks of
the host before any Python runs (the state machine, value references and
types, what may be set when, the GUID, co-simulation only, a doStep at the
FMU's time, the FMU states it handed out, the serialised state's header).

FMU state (:meth:`ComponentSlave._get_fmu_state`): the parameters, inputs,
outputs and the library object's whole hidden state; serialised to a flat,
versioned, size- and CRC-checked format of tagged values and float64 arrays
(:func:`encode_state`, :func:`decode_state`), never pickle: bytes from a host
are data, not code.
"""

from __future__ import annotations

import copy
import hashlib
import importlib
import importlib.util
import json
import math
import operator
import struct
import sys
import zlib
from pathlib import Path

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.default_experiment import DefaultExperiment
from pythonfmu.enums import Fmi2Initial, Fmi2Status

#: Name of the local Integer variable holding the status the adapter means for
#: the last call (0 ok, 3 error) since pythonfmu cannot return fmi2Error.  It
#: has value reference 0, where the native status shim reads it.
STATUS_VARIABLE = "fmi_status"
STATUS_OK, STATUS_ERROR = 0, 3

#: DefaultExperiment of every FMU (the project's default run).
DEFAULT_START_TIME, DEFAULT_STOP_TIME, DEFAULT_STEP = 0.0, 100.0, 0.05

#: Interface phases as the serialised state records them (the status shim's codes, status_shim.c).
PHASE_INSTANTIATED, PHASE_INITIALIZING, PHASE_STEPPING, PHASE_TERMINATED = 1, 2, 3, 4


# -- serialised FMU state ----------------------------------------------------------------------------
# Layout (little endian): a fixed header, then the payload, one tagged value (the state dict).
#   magic "AUVPYST\0", format version (u32), byte-order mark 0x01020304 (u32), total size in bytes (u64),
#   the FMU's GUID (48 bytes, NUL padded), CRC-32 of the payload (u32), interface phase (i32), time (f64).
# The status shim checks the header and the CRC in C before any Python sees the bytes; the decoder
# checks every length against what is left, so a crafted state can neither run code (no pickle) nor
# make the decoder read past its end.
STATE_MAGIC = b"AUVPYST\x00"
STATE_FORMAT_VERSION = 1
STATE_BYTE_ORDER = 0x01020304
STATE_HEADER = struct.Struct("<8sIIQ48sIid")
#: Nesting and size limits of a decoded state: this project's states nest 4 deep and hold < 2,000 values.
STATE_MAX_DEPTH, STATE_MAX_ITEMS, STATE_MAX_ARRAY = 16, 100_000, 1 << 20
_ARRAY_TYPES = {b"d": "<f8", b"q": "<i8", b"Q": "<u8", b"?": "|b1"}


class CorruptState(ValueError):
    """Serialised bytes that are not a state of this FMU (the reason in the message)."""


class RefusedState:
    """What :meth:`ComponentSlave._fmu_state_from_bytes` returns for bytes it cannot read.

    pythonfmu calls that method without an instance (no logger) and turns an exception into fmi2Fatal;
    so the refusal travels as this object: it serialises to no bytes (the shim, which asks for its size,
    refuses the deserialisation then) and fmi2SetFMUstate with it is an error naming ``reason``.
    """

    def __init__(self, reason: str):
        self.reason = reason


def _encode_value(value, out: list) -> None:
    if value is None:
        out.append(b"N")
    elif value is True or value is False:
        out.append(b"T" if value else b"F")
    elif isinstance(value, int):
        if -(2**63) <= value < 2**63:
            out.append(b"i" + struct.pack("<q", value))
        else:  # numpy's PCG64 state: 128-bit integers
            raw = value.to_bytes((value.bit_length() + 8) // 8, "little", signed=True)
            out.append(b"I" + struct.pack("<H", len(raw)) + raw)
    elif isinstance(value, float):
        out.append(b"d" + struct.pack("<d", value))
    elif isinstance(value, str):
        raw = value.encode("utf-8")
        out.append(b"s" + struct.pack("<I", len(raw)) + raw)
    elif isinstance(value, (tuple, list)):
        out.append((b"t" if isinstance(value, tuple) else b"l") + struct.pack("<I", len(value)))
        for item in value:
            _encode_value(item, out)
    elif isinstance(value, dict):
        out.append(b"m" + struct.pack("<I", len(value)))
        for key, item in value.items():
            if not isinstance(key, str):
                raise TypeError(f"state dict key {key!r} is not a string")
            _encode_value(key, out)
            _encode_value(item, out)
    elif getattr(value, "ndim", None) == 0 and hasattr(value, "item"):  # a numpy scalar
        _encode_value(value.item(), out)
    elif hasattr(value, "dtype") and hasattr(value, "shape"):  # a numpy array (numpy is not imported here)
        code = next((c for c, t in _ARRAY_TYPES.items() if value.dtype.str.lstrip("<=|") == t.lstrip("<|")), None)
        if code is None or value.ndim > 4:
            raise TypeError(f"state array of dtype {value.dtype} and {value.ndim} dimensions is not serialisable")
        out.append(b"a" + code + struct.pack("<B", value.ndim) + struct.pack(f"<{value.ndim}I", *value.shape))
        out.append(value.astype(_ARRAY_TYPES[code], copy=False).tobytes(order="C"))
    else:
        raise TypeError(f"state value of type {type(value).__name__} is not serialisable")


def encode_state(state, guid: str, phase: int, time: float) -> bytes:
    """The bytes of an FMU state (see the layout above): header, then the tagged payload."""
    parts: list = []
    _encode_value(state, parts)
    payload = b"".join(parts)
    header = STATE_HEADER.pack(STATE_MAGIC, STATE_FORMAT_VERSION, STATE_BYTE_ORDER, STATE_HEADER.size + len(payload),
                               guid.encode("ascii", "replace")[:47], zlib.crc32(payload), int(phase), float(time))
    return header + payload


class _Reader:
    """Cursor over a payload: every read checks the bytes left, every container the nesting and item count."""

    def __init__(self, data: bytes):
        self.data, self.pos, self.items = data, 0, 0

    def take(self, n: int) -> bytes:
        if n < 0 or self.pos + n > len(self.data):
            raise CorruptState(f"truncated payload at byte {self.pos} (needs {n} more)")
        chunk = self.data[self.pos:self.pos + n]
        self.pos += n
        return chunk

    def unpack(self, fmt: str):
        size = struct.calcsize(fmt)
        return struct.unpack(fmt, self.take(size))

    def value(self, depth: int = 0):
        if depth > STATE_MAX_DEPTH:
            raise CorruptState(f"nested deeper than {STATE_MAX_DEPTH}")
        self.items += 1
        if self.items > STATE_MAX_ITEMS:
            raise CorruptState(f"more than {STATE_MAX_ITEMS} values")
        tag = self.take(1)
        if tag == b"N":
            return None
        if tag in (b"T", b"F"):
            return tag == b"T"
        if tag == b"i":
            return self.unpack("<q")[0]
        if tag == b"I":
            (n,) = self.unpack("<H")
            return int.from_bytes(self.take(n), "little", signed=True)
        if tag == b"d":
            return self.unpack("<d")[0]
        if tag == b"s":
            (n,) = self.unpack("<I")
            try:
                return self.take(n).decode("utf-8")
            except UnicodeDecodeError:
                raise CorruptState("a string that is not UTF-8") from None
        if tag in (b"t", b"l"):
            (n,) = self.unpack("<I")
            if n > len(self.data) - self.pos:  # every item takes at least one byte
                raise CorruptState(f"a sequence of {n} items in {len(self.data) - self.pos} bytes")
            items = [self.value(depth + 1) for _ in range(n)]
            return tuple(items) if tag == b"t" else items
        if tag == b"m":
            (n,) = self.unpack("<I")
            if 2 * n > len(self.data) - self.pos:
                raise CorruptState(f"a mapping of {n} items in {len(self.data) - self.pos} bytes")
            out = {}
            for _ in range(n):
                key = self.value(depth + 1)
                if not isinstance(key, str):
                    raise CorruptState("a mapping key that is not a string")
                out[key] = self.value(depth + 1)
            return out
        if tag == b"a":
            import numpy as np

            code = self.take(1)
            if code not in _ARRAY_TYPES:
                raise CorruptState(f"an array of unknown type {code!r}")
            (ndim,) = self.unpack("<B")
            if ndim > 4:
                raise CorruptState(f"an array of {ndim} dimensions")
            shape = self.unpack(f"<{ndim}I")
            count = math.prod(shape)
            if count > STATE_MAX_ARRAY:
                raise CorruptState(f"an array of {count} values")
            dtype = np.dtype(_ARRAY_TYPES[code])
            return np.frombuffer(self.take(count * dtype.itemsize), dtype=dtype).reshape(shape).astype(
                dtype.newbyteorder("="))
        raise CorruptState(f"unknown tag {tag!r} at byte {self.pos - 1}")


def decode_state(data: bytes) -> dict:
    """The state dict of :func:`encode_state`'s bytes, with ``"guid"``, ``"phase"`` and ``"time"`` added.

    Raises :class:`CorruptState` naming what is wrong: the size, magic, version, byte order, CRC, a
    length that runs past the end, bytes left over, or a payload that is not a mapping.
    """
    data = bytes(data)
    if len(data) < STATE_HEADER.size:
        raise CorruptState(f"{len(data)} bytes, shorter than the {STATE_HEADER.size}-byte header")
    magic, version, order, size, guid, crc, phase, time = STATE_HEADER.unpack_from(data)
    if magic != STATE_MAGIC or order != STATE_BYTE_ORDER:
        raise CorruptState("not a serialised state of this FMU (bad magic or byte order)")
    if version != STATE_FORMAT_VERSION:
        raise CorruptState(f"state format version {version}, this FMU reads version {STATE_FORMAT_VERSION}")
    if size != len(data):
        raise CorruptState(f"{len(data)} bytes given, the state's header says {size}")
    payload = data[STATE_HEADER.size:]
    if zlib.crc32(payload) != crc:
        raise CorruptState("the payload fails its CRC-32 check")
    reader = _Reader(payload)
    state = reader.value()
    if reader.pos != len(payload):
        raise CorruptState(f"{len(payload) - reader.pos} bytes left over after the state")
    if not isinstance(state, dict):
        raise CorruptState("the payload is not a mapping")
    state["guid"] = guid.rstrip(b"\0").decode("ascii", "replace")
    state["phase"], state["time"] = phase, time
    return state


def same_structure(template, value, where: str = "state") -> None:
    """Raise :class:`CorruptState` unless ``value`` has the structure of ``template`` (a state of this build).

    Containers: the same type and length, dict keys in the same order; arrays: the same dtype and
    shape; scalars: the same type (an int is not a float).  Where ``template`` holds None (a covariance
    not computed yet, say) ``value`` may hold None or a float64 array, whose shape the library's
    ``set_state`` checks.
    """
    if template is None:
        if value is None or (getattr(value, "dtype", None) is not None and value.dtype.kind == "f"):
            return
        raise CorruptState(f"{where}: {type(value).__name__} where None or an array belongs")
    if isinstance(template, (tuple, list)):
        if type(value) is not type(template) or len(value) != len(template):
            raise CorruptState(f"{where}: expected a {type(template).__name__} of {len(template)} items")
        for i, (a, b) in enumerate(zip(template, value)):
            same_structure(a, b, f"{where}[{i}]")
        return
    if isinstance(template, dict):
        if not isinstance(value, dict) or list(value) != list(template):
            raise CorruptState(f"{where}: expected the keys {', '.join(map(str, template))}")
        for key in template:
            same_structure(template[key], value[key], f"{where}[{key!r}]")
        return
    if getattr(template, "ndim", None) == 0 and hasattr(template, "item"):  # a numpy scalar travels as a Python one
        template = template.item()
    elif hasattr(template, "dtype") and hasattr(template, "shape"):
        if getattr(value, "dtype", None) != template.dtype or value.shape != template.shape:
            raise CorruptState(f"{where}: expected a {template.dtype} array of shape {template.shape}")
        return
    expected = bool if isinstance(template, bool) else int if isinstance(template, int) else type(template)
    if type(value) is not expected:
        raise CorruptState(f"{where}: expected a {expected.__name__}, got a {type(value).__name__}")


#: Resource file holding the SHA-256 of the bundled auv_cosim sources.
LIBRARY_DIGEST_FILE = "auv_cosim.sha256"


def library_digest(package_dir: Path) -> str:
    """SHA-256 over the relative paths and contents of the ``*.py`` files of a package directory."""
    digest = hashlib.sha256()
    for path in sorted(Path(package_dir).rglob("*.py")):
        digest.update(path.relative_to(package_dir).as_posix().encode() + b"\0" + path.read_bytes() + b"\0")
    return digest.hexdigest()


def load_library(resources):
    """The ``auv_cosim`` package bundled in an FMU's resources, imported under a content-addressed name.

    pythonfmu FMUs loaded into one process share one interpreter and one
    ``sys.modules``: a plain ``import auv_cosim`` would give every FMU the copy
    imported first (the host's own, or another FMU's, possibly another
    version).  Importing the bundle as ``auv_cosim_<digest>`` lets FMUs with
    the very same library share one module and keeps different versions apart.
    Without a bundle (the script run from the source tree) the installed
    ``auv_cosim`` is used.
    """
    package_dir = Path(resources or ".") / "auv_cosim"
    digest_file = Path(resources or ".") / LIBRARY_DIGEST_FILE
    if not (package_dir / "__init__.py").is_file():
        return importlib.import_module("auv_cosim")
    digest = digest_file.read_text().strip() if digest_file.is_file() else library_digest(package_dir)
    name = f"auv_cosim_{digest[:16]}"
    if name not in sys.modules:
        package_dir = _stable_copy(package_dir, digest) or package_dir
        spec = importlib.util.spec_from_file_location(
            name, package_dir / "__init__.py", submodule_search_locations=[str(package_dir)]
        )
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        try:
            spec.loader.exec_module(module)
        except BaseException:
            del sys.modules[name]
            raise
    importlib.import_module(f"{name}.parameters")
    return sys.modules[name]


#: Environment variable naming the directory of the stable library copies (default: the user cache).
CACHE_VARIABLE = "AUV_COSIM_CACHE_DIR"


#: A library copy not used for this long is removed when a new copy is made (s): 30 days.
UNUSED_COPY_LIFETIME_S = 30 * 24 * 3600.0


def _stable_copy(package_dir: Path, digest: str) -> Path | None:
    """A copy of the bundled package at a path that depends on its digest only, or None if none can be made.

    A host extracts an FMU to a new directory each time, and numba keys its
    on-disk cache of compiled kernels by the source file's path and time
    stamp (``auv_cosim._jit``): importing the bundle in place would compile
    them again in every process (about 1 s per FMU process).  The copy lives
    in ``$AUV_COSIM_CACHE_DIR`` (default ``~/.cache/auv-cosim``), under
    ``library/<digest>/auv_cosim``, written once to a temporary directory and
    renamed into place, so concurrent processes never see half a copy.  Each
    use touches ``library/<digest>``; making a new copy removes the copies
    (and abandoned temporary directories) untouched for
    :data:`UNUSED_COPY_LIFETIME_S`, so rebuilding the FMUs does not grow the
    cache by one copy (about 1 MB with its compiled kernels) per build forever.
    """
    import os
    import shutil
    import tempfile

    root = os.environ.get(CACHE_VARIABLE) or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"), "auv-cosim")
    target = Path(root) / "library" / digest
    if (target / "auv_cosim" / "__init__.py").is_file():
        # checked against its name (about 1 ms): a copy edited by hand is not used
        if library_digest(target / "auv_cosim") != digest:
            return None
        try:
            os.utime(target)
        except OSError:  # a read-only cache is used as it is
            pass
        return target / "auv_cosim"
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        _remove_unused_copies(target.parent)
        staging = Path(tempfile.mkdtemp(prefix=f".{digest[:16]}-", dir=target.parent))
        shutil.copytree(package_dir, staging / "auv_cosim", ignore=shutil.ignore_patterns("__pycache__"))
        try:
            os.rename(staging, target)
        except OSError:  # another process put its copy there first
            shutil.rmtree(staging, ignore_errors=True)
        return target / "auv_cosim" if (target / "auv_cosim" / "__init__.py").is_file() else None
    except OSError:  # read-only home, full disk: import in place (compiles in each process)
        return None


def _remove_unused_copies(library: Path) -> None:
    """Remove the entries of ``library`` (copies and temporary directories) untouched for the copy lifetime."""
    import os
    import shutil
    import time

    oldest = time.time() - UNUSED_COPY_LIFETIME_S
    for entry in library.iterdir():
        try:
            if entry.is_dir() and entry.stat().st_mtime < oldest:
                # renamed first, so a process looking the copy up sees it whole or not at all
                doomed = entry.with_name(f".removing-{entry.name}-{os.getpid()}")
                os.rename(entry, doomed)
                shutil.rmtree(doomed, ignore_errors=True)
        except OSError:  # another process removed or renamed it first
            continue


def tuple_getter(keys):
    """``f(container)`` -> the tuple of ``container[key]`` for ``keys``, in one C call (``operator.itemgetter``).

    Keys are names of a dict or indices of a tuple.  itemgetter of a single key returns the value
    itself, not a 1-tuple; this always gives a tuple.
    """
    if len(keys) == 1:
        key = keys[0]
        return lambda container: (container[key],)
    return operator.itemgetter(*keys) if keys else (lambda container: ())


def forget_resources_path(resources) -> None:
    """Take the FMU's resources folder off ``sys.path`` again, once the script and its imports are loaded.

    Called in ``exit_initialization_mode``.
    pythonfmu 0.7.0 inserts it at ``sys.path[0]`` on every fmi2Instantiate:
    in a host that runs many FMUs (a sweep worker) the list grew by one dead
    temporary folder per instance, and the folder's bundled copy of pythonfmu
    (without its binaries) shadowed the host's own for any later
    ``import pythonfmu``.  Everything the slave needs is imported by then
    (the library by file path, :func:`load_library`).
    """
    if resources:
        entry = str(resources)
        while entry in sys.path:
            sys.path.remove(entry)


def hold_module_dict(module_globals: dict) -> None:
    """Keep one extra reference to an FMU script's module dict; call once at the script's top level.

    pythonfmu 0.7.0 (``findClass`` in PySlaveInstance.cpp) re-executes the
    script for every fmi2Instantiate and then ``Py_DECREF``s the module dict it
    got from the borrowed-reference ``PyModule_GetDict``: one reference too few
    per instance.  Freed instances then let the dict's count reach zero while
    it is still in use, and the interpreter frees it twice at exit ("corrupted
    double-linked list", SIGABRT).  The script body runs once per
    fmi2Instantiate, so adding one reference each time balances the books.
    """
    module_globals.setdefault("_pythonfmu_dict_references", []).append(module_globals)


def start_values_file(component: str) -> str:
    """Name of the resource file with the default-parameter start values of ``component``."""
    return f"{component}_start_values.json"


class ComponentSlave(Fmi2Slave):
    """Thin FMI adapter around one ``auv_cosim`` component.

    Subclasses set :attr:`component`, :attr:`inputs` and :attr:`outputs` (tuples of
    ``(name, unit, description, default start)``), and implement :meth:`build`,
    :meth:`advance` and :meth:`outputs_of`.
    """

    component = ""
    inputs: tuple = ()
    outputs: tuple = ()

    # -- component-specific hooks ------------------------------------------------
    @classmethod
    def build(cls, lib, parameters: dict):
        """The library object (from package ``lib``) for flat parameter values; ``ValueError`` for a bad value."""
        raise NotImplementedError

    def advance(self, step_size: float) -> None:
        """Advance :attr:`model` over ``step_size`` seconds with the current inputs."""
        raise NotImplementedError

    @classmethod
    def outputs_of(cls, model) -> tuple:
        """Output values of ``model`` (Python floats), in the order of :attr:`outputs`."""
        raise NotImplementedError

    @classmethod
    def start_values(cls, lib) -> dict:
        """Inputs' defaults and the outputs of the component built from default parameters, by name."""
        values = {name: start for name, _u, _d, start in cls.inputs}
        model = cls.build(lib, lib.parameters.defaults(cls.component))
        values.update(zip((name for name, *_ in cls.outputs), cls.outputs_of(model)))
        return values

    # -- FMI callbacks -------------------------------------------------------------
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.default_experiment = DefaultExperiment(
            start_time=DEFAULT_START_TIME, stop_time=DEFAULT_STOP_TIME, step_size=DEFAULT_STEP
        )
        self.lib = load_library(self.resources)
        self.parameters = self.lib.parameters.defaults(self.component)
        start = self._load_start_values()
        #: inputs by name (set by the master); outputs, in the order of :attr:`outputs`, after each step
        self.values = {name: start[name] for name, *_ in self.inputs}
        self.output_values = tuple(start[name] for name, *_ in self.outputs)
        self.model = None
        self.failure: str | None = None
        self.fmi_status = STATUS_OK
        self.phase = PHASE_INSTANTIATED
        self.time = 0.0  #: s, the communication point the next doStep starts from
        #: GUID of the FMU this instance runs in ("" outside one); not ``self.guid``, pythonfmu's, which
        #: its builder writes into the model description
        self.fmu_guid = self._read_guid()
        #: Initialization Mode: (parameters, model or None, outputs or failure) of the last calculation
        self._initial = None
        self._input_names = tuple(name for name, *_ in self.inputs)
        self._pick_inputs = tuple_getter(self._input_names)
        self.register_variable(
            Integer(
                STATUS_VARIABLE,
                causality=Fmi2Causality.local,
                variability=Fmi2Variability.discrete,
                description="status of the last call: 0 ok, 3 error (the linux64 status shim returns fmi2Error for it)",
                getter=lambda: self.fmi_status,
                setter=None,
            ),
            nested=False,
        )
        for name, typ, _default, _unit, description in self.lib.parameters.SCHEMAS[self.component]:
            var_class = {float: Real, int: Integer, str: String}[typ]
            self.register_variable(
                var_class(
                    name,
                    causality=Fmi2Causality.parameter,
                    variability=Fmi2Variability.fixed,
                    initial=Fmi2Initial.exact,
                    description=description,
                    getter=self._parameter_getter(name),
                    setter=self._parameter_setter(name),
                ),
                nested=False,
            )
        for name, _unit, description, _start in self.inputs:
            self.register_variable(
                Real(
                    name,
                    causality=Fmi2Causality.input,
                    variability=Fmi2Variability.continuous,
                    description=description,
                    getter=self._value_getter(name),
                    setter=self._value_setter(name),
                ),
                nested=False,
            )
        for index, (name, _unit, description, _start) in enumerate(self.outputs):
            # calculated, not exact: in Initialization Mode they follow the parameters set (a changed u0
            # moves the trim nu), see _calculate_initial_outputs
            self.register_variable(
                Real(
                    name,
                    causality=Fmi2Causality.output,
                    variability=Fmi2Variability.continuous,
                    initial=Fmi2Initial.calculated,
                    description=description,
                    getter=self._output_getter(index),
                    setter=None,
                ),
                nested=False,
            )

    # -- Real values by value reference -------------------------------------------------
    # pythonfmu 0.7.0's Fmi2Slave.get_real/set_real look each reference up in self.vars, check its type
    # and call a lambda per value on every call.  A master asks for the same references every step, so
    # each distinct list of references gets one reader/writer, built on first use: a list of outputs is
    # one operator.itemgetter call over the output_values tuple, a list of inputs one over the values
    # dict.  A list with other references (parameters, or inputs and outputs mixed) uses the
    # per-variable getters; a non-Real falls back to pythonfmu's own methods (TypeError, as before).
    _real_readers = None
    _real_writers = None

    def _real_accessors(self):
        self._real_readers, self._real_writers = {}, {}
        self._real_getters = {vr: v.getter for vr, v in self.vars.items() if isinstance(v, Real)}
        self._real_setters = {vr: v.setter for vr, v in self.vars.items() if isinstance(v, Real) and v.setter}
        outputs = [name for name, *_ in self.outputs]
        self._input_vrs = {vr: v.name for vr, v in self.vars.items() if v.name in self._input_names}
        self._output_indices = {vr: outputs.index(v.name) for vr, v in self.vars.items() if v.name in outputs}

    def _real_reader(self, vrs: tuple):
        indices = [self._output_indices.get(vr) for vr in vrs]
        if None not in indices:
            pick_outputs = tuple_getter(indices)
            return lambda: list(pick_outputs(self.output_values))
        names = [self._input_vrs.get(vr) for vr in vrs]
        if None not in names:
            pick_inputs = tuple_getter(names)
            return lambda: list(pick_inputs(self.values))
        getters = [self._real_getters[vr] for vr in vrs]  # KeyError: not a Real
        return lambda: [float(g()) for g in getters]

    def _real_writer(self, vrs: tuple):
        names = [self._input_vrs.get(vr) for vr in vrs]  # outputs have no setter (TypeError, as in pythonfmu)
        if None in names:
            setters = [self._real_setters[vr] for vr in vrs]  # KeyError: not a settable Real

            def write(values):
                for setter, value in zip(setters, values):
                    setter(value)

            return write
        return lambda values: self.values.update(zip(names, values))

    # A master asks for the same list of references every step: the last list and its reader are kept, so
    # that the usual call is one list comparison (0.15 us) instead of a tuple, a hash and a lookup (0.5 us).
    _last_read = ((), None)
    _last_written = ((), None)

    def get_real(self, vrs):
        if self.phase == PHASE_INITIALIZING:
            self._calculate_initial_outputs()
        last, read = self._last_read
        if vrs != last:
            read = self._accessor(vrs, "_real_readers", self._real_reader)
            if read is None:
                return super().get_real(vrs)
            self._last_read = (list(vrs), read)
        return read()

    def set_real(self, vrs, values):
        last, write = self._last_written
        if vrs != last:
            write = self._accessor(vrs, "_real_writers", self._real_writer)
            if write is None:
                return super().set_real(vrs, values)
            self._last_written = (list(vrs), write)
        write(values)

    def _accessor(self, vrs, cache: str, build):
        """The reader or writer of ``vrs`` from the dict attribute ``cache``, built on first use; None when
        ``build`` refuses (KeyError: a reference it does not handle, left to pythonfmu's own method)."""
        if self._real_readers is None:
            self._real_accessors()
        key = tuple(vrs)
        accessors = getattr(self, cache)
        accessor = accessors.get(key)
        if accessor is None:
            try:
                accessor = accessors[key] = build(key)
            except KeyError:
                return None
        return accessor

    def _load_start_values(self) -> dict:
        # The built FMU carries the values in a resource file, so that
        # instantiation does not pay for a design at default parameters.
        path = Path(self.resources or ".") / start_values_file(self.component)
        if path.is_file():
            return json.loads(path.read_text())
        return self.start_values(self.lib)

    def _parameter_getter(self, name):
        return lambda: self.parameters[name]

    def _parameter_setter(self, name):
        def set_parameter(value):
            self.parameters[name] = value

        return set_parameter

    def _value_getter(self, name):
        return lambda: self.values[name]

    def _output_getter(self, index):
        return lambda: self.output_values[index]

    def _value_setter(self, name):
        def set_value(value):
            self.values[name] = value

        return set_value

    def _error(self, message: str) -> None:
        self.fmi_status = STATUS_ERROR
        self.log(message, Fmi2Status.error)

    def _read_guid(self) -> str:
        """The GUID of the FMU this instance runs in (its model description beside ``resources/``), or ""."""
        import re

        try:
            head = (Path(self.resources) / ".." / "modelDescription.xml").read_bytes()[:4096]
        except (OSError, TypeError):
            return ""
        match = re.search(rb'\sguid="([^"]{1,47})"', head)
        return match.group(1).decode("ascii", "replace") if match else ""

    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self.time = float(start_time)

    def enter_initialization_mode(self):
        self.phase = PHASE_INITIALIZING

    def _build_checked(self, parameters: dict):
        """``(model, None)`` built from ``parameters``, or ``(None, message)`` for a refused parameter."""
        try:
            return self.build(self.lib, parameters), None
        except ImportError as exc:  # the host's Python lacks a requirement (resources/requirements.txt)
            return None, (f"{self.instance_name}: cannot build the {self.component}: {exc} "
                          "(the Python that runs this FMU needs the packages of its resources/requirements.txt)")
        except Exception as exc:  # a bad parameter must never escape as fmi2Fatal
            return None, f"{self.instance_name}: invalid parameter: {exc}"

    def _calculate_initial_outputs(self) -> None:
        """Outputs of the component built from the parameters set so far (their ``initial="calculated"``).

        Read in Initialization Mode: the component is built once per set of parameters (and reused by
        exitInitializationMode); a refused parameter is an error of the getter (the shim reads the flag
        after getters in Initialization Mode) and leaves the outputs at their start values.
        """
        if self._initial is not None and self._initial[0] == self.parameters:
            return
        model, failure = self._build_checked(self.parameters)
        self._initial = (dict(self.parameters), model, failure)
        if model is not None:
            self.output_values = self.outputs_of(model)
        else:
            self._error(failure)

    def exit_initialization_mode(self):
        # Not in __init__: pythonfmu's builder instantiates the class too and removes the path itself.
        forget_resources_path(self.resources)
        self.fmi_status = STATUS_OK
        if self._initial is not None and self._initial[0] == self.parameters:
            model, self.failure = self._initial[1], self._initial[2]
        else:
            model, self.failure = self._build_checked(self.parameters)
        self._initial = None
        self.model = model
        self.phase = PHASE_STEPPING
        if model is not None:
            self.output_values = self.outputs_of(model)
        else:
            self._error(self.failure)

    def terminate(self):
        self.phase = PHASE_TERMINATED

    def do_step(self, current_time: float, step_size: float) -> bool:
        self.fmi_status = STATUS_OK
        if self.model is None:
            self._error(self.failure or f"{self.instance_name}: doStep before a successful initialization")
            return False
        if not (math.isfinite(step_size) and step_size > 0.0):
            self._error(f"{self.instance_name}: communication step {step_size!r} s must be finite and > 0")
            return False
        values = self.values
        if not math.isfinite(sum(self._pick_inputs(values))):  # one check for all inputs
            for name in self._input_names:
                if not math.isfinite(values[name]):
                    self._error(f"{self.instance_name}: input {name}={values[name]!r} is not a finite number")
                    return False
        try:
            self.advance(step_size)
            self.output_values = self.outputs_of(self.model)
        except Exception as exc:  # a library refusal is a refused step, not a dead instance
            self._error(f"{self.instance_name}: step at t={current_time!r} s refused: {exc}")
            return False
        self.time = current_time + step_size
        return True

    # -- whole hidden state ------------------------------------------------------------
    #: keys of a state, in order (a deserialised state must have exactly these, and guid, phase, time)
    STATE_KEYS = ("component", "parameters", "values", "output_values", "failure", "fmi_status", "model")

    def _get_fmu_state(self):
        # pythonfmu's default saves only the registered variables; the
        # component's hidden state (filter covariance, integrators, RNG) is
        # what makes a restore exact.
        return {
            "component": self.component,
            "parameters": dict(self.parameters),
            "values": dict(self.values),
            "output_values": tuple(self.output_values),
            "failure": self.failure,
            "fmi_status": self.fmi_status,
            "model": None if self.model is None else copy.deepcopy(self.model.get_state()),
            "guid": self.fmu_guid,
            "phase": self.phase,
            "time": self.time,
        }

    def _set_fmu_state(self, state):
        """Restore a state: one of this instance's (``_get_fmu_state``) or a deserialised one, checked first.

        A state that is refused (its bytes were not a state of this FMU, or its contents do not fit this
        build's parameters, inputs, outputs and hidden-state structure) is an error naming the reason; the
        instance is left as it was.  A state of other parameters rebuilds the component from them.
        """
        self.fmi_status = STATUS_OK
        try:
            model = self._checked_state_model(state)
        except CorruptState as exc:
            self._error(f"{self.instance_name}: fmi2SetFMUstate: corrupt state: {exc}")
            return
        self.parameters = dict(state["parameters"])
        self.values = dict(state["values"])
        self.output_values = tuple(state["output_values"])
        self.failure = state["failure"]
        self.fmi_status = state["fmi_status"]
        self.phase, self.time = state["phase"], state["time"]
        self._initial = None
        self.model = model

    def _checked_state_model(self, state):
        """The library object with the state's hidden state set (this instance's, or one built from the
        state's parameters); :class:`CorruptState` when the state does not fit this FMU, nothing changed."""
        if isinstance(state, RefusedState):
            raise CorruptState(state.reason)
        if not isinstance(state, dict) or set(state) != set(self.STATE_KEYS) | {"guid", "phase", "time"}:
            raise CorruptState("not a state of this FMU (its fields differ)")
        if state["component"] != self.component:
            raise CorruptState(f"a state of {state['component']!r}, not of {self.component!r}")
        if state["guid"] != self.fmu_guid:
            raise CorruptState(f"a state of the FMU with GUID {state['guid'] or 'none'}, not of this one "
                               f"({self.fmu_guid or 'none'})")
        same_structure(self.lib.parameters.defaults(self.component), state["parameters"], "parameters")
        same_structure(dict.fromkeys(self._input_names, 0.0), state["values"], "inputs")
        same_structure(tuple(0.0 for _ in self.outputs), state["output_values"], "outputs")
        if not (state["failure"] is None or isinstance(state["failure"], str)) or state["fmi_status"] not in (
                STATUS_OK, STATUS_ERROR):
            raise CorruptState("its status fields are not a status")
        if state["phase"] not in (PHASE_INSTANTIATED, PHASE_INITIALIZING, PHASE_STEPPING, PHASE_TERMINATED) or not (
                isinstance(state["time"], float) and math.isfinite(state["time"])):
            raise CorruptState(f"phase {state['phase']!r} or time {state['time']!r} is not valid")
        if state["model"] is None:
            return None
        model = self.model
        if model is None or state["parameters"] != self.parameters:
            model, failure = self._build_checked(state["parameters"])
            if model is None:
                raise CorruptState(f"its parameters do not build the {self.component}: {failure}")
        before = model.get_state()
        same_structure(before, state["model"], "hidden state")
        try:
            model.set_state(copy.deepcopy(state["model"]))  # and the library's own checks (shapes, RNG state)
        except (ValueError, TypeError, KeyError, IndexError) as exc:
            model.set_state(before)
            raise CorruptState(f"hidden state refused by the {self.component}: {exc}") from None
        return model

    @staticmethod
    def _fmu_state_to_bytes(state) -> bytes:
        if isinstance(state, RefusedState):
            return b""  # the shim refuses a state of no bytes: the deserialisation it came from fails
        core = {key: state[key] for key in ComponentSlave.STATE_KEYS}
        return encode_state(core, state["guid"], state["phase"], state["time"])

    @staticmethod
    def _fmu_state_from_bytes(state: bytes):
        # Never raises (pythonfmu would return fmi2Fatal): bytes that are not a state become a RefusedState.
        try:
            return decode_state(state)
        except CorruptState as exc:
            return RefusedState(str(exc))
        except Exception as exc:  # noqa: BLE001 - whatever the bytes, the host gets an error, not a dead FMU
            return RefusedState(f"unreadable state ({type(exc).__name__}: {exc})")
