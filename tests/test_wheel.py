"""A plain install: the wheel of this checkout, installed into a fresh venv, builds and runs outside the checkout.

The venv sees the test environment's third-party packages (numpy, fmpy, ...)
through a ``.pth`` line, so nothing is downloaded but the build backend; it
does not see the checkout: ``auv_cosim`` and ``orchestrator`` are the wheel's,
and every data file the commands read (FMU scripts, adapter, C sources, SSD,
scenarios, references) must come from inside the installed package.
"""

import os
import re
import site
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parent.parent


def _run(args, cwd, timeout=600, env=None):
    done = subprocess.run(args, cwd=cwd, capture_output=True, text=True, timeout=timeout, env=env)
    assert done.returncode == 0, f"{args}: exit {done.returncode}\n{done.stdout}\n{done.stderr}"
    return done


@pytest.mark.slow
def test_the_wheel_builds_and_simulates_outside_the_checkout(tmp_path):
    wheels = tmp_path / "wheels"
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(wheels), str(REPO)], cwd=tmp_path,
         timeout=900)
    (wheel,) = wheels.glob("auv_cosim-*.whl")
    with zipfile.ZipFile(wheel) as zf:
        names = set(zf.namelist())
    for member in ("orchestrator/_shipped/fmus/common/auv_fmu_adapter.py",
                   "orchestrator/_shipped/fmus/plant/auv_plant_fmu.py",
                   "orchestrator/_shipped/fmus/common/native/model_common.c",
                   "orchestrator/_shipped/fmus/controller/native/model.c",
                   "orchestrator/_shipped/ssp/SystemStructure.ssd", "orchestrator/_shipped/ssp/scenarios/fig07.ssv",
                   "orchestrator/_shipped/reference/fig07_ref.csv", "orchestrator/_shipped/reference/fig07_ref.opt",
                   "orchestrator/system_fmu/status_shim.c", "orchestrator/system_fmu/strict_shim.h"):
        assert member in names, member
    assert not any("benchmarks" in n or "/tests/" in n for n in names)

    venv = tmp_path / "venv"
    _run([sys.executable, "-m", "venv", str(venv)], cwd=tmp_path)
    python = venv / "bin" / "python"
    purelib = Path(_run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                        cwd=tmp_path).stdout.strip())
    (purelib / "_test_host_packages.pth").write_text("\n".join(site.getsitepackages()) + "\n")
    _run([str(python), "-m", "pip", "install", "-q", "--no-deps", "--no-index", str(wheel)], cwd=tmp_path)

    work = tmp_path / "elsewhere"
    work.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env["PATH"] = f"{venv / 'bin'}{os.pathsep}{env.get('PATH', '')}"
    where = _run([str(python), "-c", "import auv_cosim, orchestrator, orchestrator.resources as r; "
                  "print(auv_cosim.__file__); print(orchestrator.__file__); print(r.in_checkout())"],
                 cwd=work, env=env).stdout.split()
    assert all(str(purelib) in path for path in where[:2]) and where[2] == "False", where
    cli = str(venv / "bin" / "auv-cosim")
    assert _run([cli, "--version"], cwd=work, env=env).stdout.strip() == "auv-cosim 0.1.0"

    built = _run([cli, "build", "--output-dir", "b"], cwd=work, env=env, timeout=900).stdout
    assert "wrote b/system.ssp" in built and "41 scenarios" in built
    assert (work / "b" / "native" / "controller.fmu").is_file() and (work / "b" / "system-native.ssp").is_file()

    out = _run([cli, "simulate", "b/system.ssp", "--stop-time", "5", "--output-file", "r.csv"], cwd=work,
               env=env).stdout
    assert re.search(r"scenario fig07: 5 s in steps of 0\.05 s \(100 steps\): loading [\d.]+ s, stepping [\d.]+ s",
                     out), out
    rows = np.loadtxt(work / "r.csv", delimiter=",", skiprows=1)
    assert rows.shape == (101, 24)
    # the same numbers as the checkout's own in-process reference run of the headline scenario
    from auv_cosim.closed_loop import run_reference
    from auv_cosim.scenarios import load_scenario

    values = load_scenario("fig07")[1]
    reference = run_reference(values["plant"], values["estimator"], values["controller"], 5.0, 0.05)
    np.testing.assert_allclose(rows[:, 4], reference["altitude"], rtol=0, atol=1e-9)

    listed = _run([cli, "scenarios", "b/system.ssp"], cwd=work, env=env).stdout.splitlines()
    assert len(listed) == len(list((REPO / "ssp" / "scenarios").glob("*.ssv")))
    # regress reads the stored references shipped in the package
    regress = _run([cli, "regress", "b/system.ssp", "--scenarios", "fig03", "--serial", "--no-progress"],
                   cwd=work, env=env).stdout
    assert re.search(r"^fig03\s+pass\s", regress, re.MULTILINE) and "1/1 scenarios pass" in regress, regress
    # report and sweep: their defaults (scenarios, output) are the package's and the current directory's
    _run([cli, "report", "--only", "fig03", "--stop-time", "10", "--no-figures", "--no-diagnostics", "--workers",
          "1", "--no-progress"], cwd=work, env=env)
    assert "| fig03 |" in (work / "build" / "report" / "index.md").read_text()
    swept = _run([cli, "sweep", "--scenario", "fig03", "--grid", "u0=1.5,2.5", "--stop-time", "5", "--monolithic",
                  "--serial", "--no-progress", "-o", "s.parquet"], cwd=work, env=env).stdout
    assert "2 runs: 0 already done, 2 ok, 0 failed" in swept, swept
