"""A fresh host process imports the system FMU's bundled packages from a content-addressed copy (bytecode kept).

``fmpy simulate build/system.ssp`` unzips the FMU to a new directory each
time; the FMU bundles no bytecode, so importing ``auv_cosim``,
``orchestrator`` and ``pythonfmu`` from there compiled their sources in every
process.  ``orchestrator/system_fmu/auv_system_fmu.py`` imports them from
``$AUV_COSIM_CACHE_DIR/system/<digest>`` instead; a copy that does not match
its digest is not used.
"""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np


def _fmpy_simulate(system_ssp, cache, out):
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    # interpreted kernels: the component FMUs' library copies land in the same (empty) cache, and 1 s needs no numba
    env.update(AUV_COSIM_CACHE_DIR=str(cache), AUV_COSIM_JIT="0", OPENBLAS_NUM_THREADS="1")
    done = subprocess.run([sys.executable, "-m", "fmpy.cli", "simulate", str(system_ssp), "--stop-time", "1",
                           "--output-file", str(out)], env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    return np.genfromtxt(out, delimiter=",", names=True)


def test_fresh_process_uses_the_cached_copy_and_its_bytecode(system_ssp, tmp_path):
    cache = tmp_path / "cache"
    first = _fmpy_simulate(system_ssp, cache, tmp_path / "a.csv")
    copies = [p for p in (cache / "system").iterdir() if not p.name.startswith(".")]
    assert len(copies) == 1
    copy = copies[0]
    assert sorted(p.name for p in copy.iterdir()) == ["auv_cosim", "orchestrator", "pythonfmu"]
    assert any((copy / "auv_cosim" / "__pycache__").glob("parameters.*.pyc"))  # imported from the copy
    assert any((copy / "orchestrator" / "__pycache__").glob("master.*.pyc"))
    second = _fmpy_simulate(system_ssp, cache, tmp_path / "b.csv")
    assert [p.name for p in (cache / "system").iterdir() if not p.name.startswith(".")] == [copy.name]
    assert np.array_equal(first, second) and len(first) > 1

    # a copy edited by hand is not used: the run imports the FMU's own packages, and gives the same numbers
    signals = copy / "auv_cosim" / "signals.py"
    signals.write_text(signals.read_text() + "\nraise RuntimeError('edited copy imported')\n")
    third = _fmpy_simulate(system_ssp, cache, tmp_path / "c.csv")
    assert np.array_equal(first, third)
