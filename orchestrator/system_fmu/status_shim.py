"""Put the native status shim (``status_shim.c``) in front of pythonfmu's library in an FMU.

pythonfmu 0.7 cannot return fmi2Error from Python (an exception gives
fmi2Fatal, ``do_step`` returning False gives fmi2Discard).  The slave flags an
error in its Integer variable of value reference 0 instead, and the shim,
exported as ``binaries/linux64/<modelIdentifier>.so``, turns the flag into
fmi2Error; pythonfmu's library moves to ``<modelIdentifier>_pythonfmu.so``
beside it.  Only linux64 is shimmed (built with the C compiler of the build
machine); other platforms keep pythonfmu's statuses.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
import zipfile
from pathlib import Path

from orchestrator.errors import UserError

SOURCE = Path(__file__).with_name("status_shim.c")


def compile_shim(out: Path, setters_refuse: bool = True) -> Path:
    """Compile the shim into the shared library ``out`` with ``$CC`` (default ``cc``).

    ``setters_refuse=False`` is for slaves whose setters never flag an error
    (values are checked at doStep): the shim then does not read the flag after
    fmi2SetReal and friends, one Python call less each.
    """
    compiler = os.environ.get("CC", "cc")
    if shutil.which(compiler) is None:
        raise UserError(f"building system.ssp needs a C compiler for the FMU status shim: {compiler!r} not found "
                        "(install gcc or set CC)")
    cmd = [compiler, "-std=gnu11", "-O2", "-shared", "-fPIC", "-fvisibility=hidden", "-o", str(out), str(SOURCE),
           "-ldl", "-lpthread"] + ([] if setters_refuse else ["-DSETTERS_NEVER_REFUSE"])
    done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode != 0:
        raise UserError(f"compiling {SOURCE.name} failed: {done.stderr.strip().splitlines()[-1:]}")
    return out


def install_status_shim(fmu: Path, model_identifier: str, setters_refuse: bool = True) -> None:
    """Rewrite ``fmu`` (atomically) with the shim as its linux64 library (``setters_refuse``: see compile_shim)."""
    library = f"binaries/linux64/{model_identifier}.so"
    with tempfile.TemporaryDirectory(prefix="status_shim_") as tmp:
        shim = compile_shim(Path(tmp) / "shim.so", setters_refuse)
        fd, tmp_fmu = tempfile.mkstemp(suffix=".fmu", dir=fmu.parent)
        os.close(fd)
        try:
            with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(tmp_fmu, "w", zipfile.ZIP_DEFLATED) as dst:
                if library not in src.namelist():
                    raise UserError(f"{fmu}: no {library} to put the status shim in front of")
                for info in src.infolist():
                    data = src.read(info.filename)
                    if info.filename == library:
                        dst.writestr(f"binaries/linux64/{model_identifier}_pythonfmu.so", data)
                        dst.write(shim, library)
                    else:
                        dst.writestr(info, data)
            os.replace(tmp_fmu, fmu)
        except BaseException:
            Path(tmp_fmu).unlink(missing_ok=True)
            raise
