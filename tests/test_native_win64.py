"""The win64 binary of the native controller.fmu runs on Windows and gives the library's numbers.

Needs the mingw-w64 cross compiler (``x86_64-w64-mingw32-gcc``: it builds the
dll into the archive and the Windows host of tests/c_host/win64_controller_host.c)
and wine to run them on Linux; skipped without either (CI has neither: the
linux64 binary is tested everywhere else).
"""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import zipfile
from pathlib import Path

import pytest
from fmpy import read_model_description

from auv_cosim.parameters import make_controller
from orchestrator.native_build import MINGW, build_native_fmu, fmi_headers

HOST = Path(__file__).parent / "c_host" / "win64_controller_host.c"
STEPS = 200


def _wine() -> str | None:
    for candidate in ("wine64", "wine", "/usr/lib/wine/wine64"):
        found = shutil.which(candidate) or (candidate if os.path.isfile(candidate) else None)
        if found:
            return found
    return None


pytestmark = pytest.mark.skipif(shutil.which(MINGW) is None or _wine() is None,
                                reason="needs the mingw-w64 cross compiler and wine")


def test_win64_dll_under_wine_equals_the_library(tmp_path):
    fmu = build_native_fmu("controller", 2, tmp_path / "controller.fmu", windows=True)
    with zipfile.ZipFile(fmu) as zf:
        (tmp_path / "auv_controller.dll").write_bytes(zf.read("binaries/win64/auv_controller.dll"))
    host = tmp_path / "host.exe"
    subprocess.run([MINGW, "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", f"-I{fmi_headers()}", "-o", str(host),
                    str(HOST)], check=True, capture_output=True, timeout=120)
    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    names = ("output_feedback", "altitude_deviation", "u", "beta", "nu", "beta_unsaturated")
    done = subprocess.run([_wine(), str(host), "auv_controller.dll", md.guid, *(str(vr[n]) for n in names),
                           str(STEPS)], cwd=tmp_path, capture_output=True, text=True, timeout=300,
                          env={**os.environ, "WINEDEBUG": "-all"})
    assert done.returncode == 0, done.stderr
    line = next(row for row in done.stdout.splitlines() if row.startswith("final"))
    beta, nu, unsaturated = (float(v) for v in line.split()[1:])
    reference = make_controller({"output_feedback": 1})
    for k in range(STEPS):
        r_beta, r_nu = reference.step(0.05, 2.0 + 0.01 * math.sin(0.1 * k), y=math.exp(-0.05 * k) * math.cos(0.2 * k))
    # Windows' C runtime has its own sin/cos/exp: equal to rounding (measured 6e-17)
    assert beta == pytest.approx(r_beta, abs=1e-12) and nu == pytest.approx(r_nu, abs=1e-12)
    assert unsaturated == pytest.approx(reference.beta_unsaturated, abs=1e-12)
