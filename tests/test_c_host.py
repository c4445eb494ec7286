"""controller.fmu driven from a C program (gcc, dlopen, libpython preloaded) gives the library's outputs.

The C host (tests/c_host/controller_host.c) loads binaries/linux64/<model>.so,
instantiates with the resources URI, sets output_feedback = 1, steps with a
fixed input sequence and prints beta and nu with 17 digits.  The same inputs
drive :class:`auv_cosim.controller.Controller` in this process; both must
agree to rounding.  The pythonfmu library is not linked against libpython, so
the host preloads it (LD_PRELOAD); the embedded interpreter finds numpy, scipy
and python-control through PYTHONPATH.  The host leaves with _exit after
fmi2FreeInstance: a normal exit unloads the library, whose destructor runs
Py_Finalize with numpy and scipy loaded, which crashed in 4 of 30 runs
(SIGSEGV after all output was written; docs/fmus.md).
"""

from __future__ import annotations

import math
import os
import shutil
import site
import subprocess
import sysconfig
from pathlib import Path

import pytest
from fmpy import extract, read_model_description

from auv_cosim.parameters import make_controller

HOST_SOURCE = Path(__file__).parent / "c_host" / "controller_host.c"
STEPS, STEP = 60, 0.05


def libpython_path() -> Path:
    """The shared libpython of this interpreter (what a C host must preload)."""
    return Path(sysconfig.get_config_var("LIBDIR")) / sysconfig.get_config_var("INSTSONAME")


def fmi_headers() -> Path:
    import fmpy

    return Path(fmpy.__file__).parent / "c-code"


def python_driven(steps: int) -> list[tuple[float, float]]:
    controller = make_controller({"output_feedback": 1})
    rows = []
    for k in range(steps):
        y, u = 1.0 * math.exp(-0.05 * k) * math.cos(0.2 * k), 2.0 + 0.01 * math.sin(0.1 * k)
        rows.append(controller.step(STEP, u, y=y))
    return rows


@pytest.fixture(scope="module")
def c_host(tmp_path_factory):
    if shutil.which("gcc") is None:
        pytest.skip("gcc not available")
    binary = tmp_path_factory.mktemp("c_host") / "controller_host"
    subprocess.run(["gcc", "-O1", "-Wall", "-Werror", "-o", str(binary), str(HOST_SOURCE), f"-I{fmi_headers()}",
                    "-ldl", "-lm"], check=True, capture_output=True, text=True, timeout=120)
    return binary


def run_host(c_host, fmu: Path, unzip_dir: Path, exit_mode: str, env_extra: dict) -> subprocess.CompletedProcess:
    description = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in description.modelVariables}
    extract(str(fmu), str(unzip_dir))
    args = [str(c_host), str(unzip_dir), description.coSimulation.modelIdentifier, description.guid, str(STEPS),
            exit_mode] + [str(vr[n]) for n in ("output_feedback", "altitude_deviation", "u", "beta", "nu")]
    env = dict(os.environ)
    env.update(env_extra)
    return subprocess.run(args, capture_output=True, text=True, env=env, timeout=300)


def test_c_host_outputs_equal_the_library_driven_from_python(built_fmus, c_host, tmp_path):
    environment = {"LD_PRELOAD": str(libpython_path()), "PYTHONPATH": os.pathsep.join(site.getsitepackages())}
    result = run_host(c_host, built_fmus["controller"], tmp_path / "controller", "_exit", environment)
    assert result.returncode == 0, result.stderr
    rows = [line.split() for line in result.stdout.splitlines()]
    assert [int(r[0]) for r in rows] == list(range(1, STEPS + 1))
    expected = python_driven(STEPS)
    for (_k, beta, nu), (beta_py, nu_py) in zip(rows, expected):
        assert float(beta) == pytest.approx(beta_py, abs=1e-12)
        assert float(nu) == pytest.approx(nu_py, abs=1e-12)
    assert any(abs(float(r[1])) > 0.1 for r in rows)  # the controller did act


def test_c_host_without_libpython_preloaded_cannot_load_the_fmu(built_fmus, c_host, tmp_path):
    result = run_host(c_host, built_fmus["controller"], tmp_path / "controller", "_exit",
                      {"LD_PRELOAD": "", "PYTHONPATH": os.pathsep.join(site.getsitepackages())})
    # The status shim loads, pythonfmu's library behind it does not: fmi2Instantiate returns NULL.
    assert result.returncode == 4
    assert "undefined symbol: _Py" in result.stderr and "fmi2Instantiate failed" in result.stderr
