"""The whole loop native: our master, libcosim and fmpy.ssp over the native C FMUs, against the pythonfmu ones.

Run after ``auv-cosim build`` (which writes build/system.ssp and, with every
component native, build/system-native.ssp)::

    python benchmarks/native_system.py              # --quick: fewer rounds and a 100-run sweep

Rows, per macro step of the headline fig07 (100 s at 0.05 s), the cases
alternating in rounds so that load on a shared machine hits them alike:

* ``master pythonfmu``: orchestrator.master.run_ssp over build/system.ssp;
* ``master native``: the same over build/system-native.ssp;
* ``master floor``: the same over three do-nothing C FMUs with the very same
  variables (benchmarks/native_floor: the shared FMI layer, no equations):
  what the master and the FMI calls cost without the models;
* ``libcosim native`` and ``fmpy.ssp native``: the other masters over
  system-native.ssp (benchmarks/run_benchmarks.py's measurement functions).

Then a Monte Carlo sweep (``auv-cosim sweep --monte-carlo N
--hydro-uncertainty 0.5 --choice plant.noise_std=0.03 --integers
plant.seed=0,1000000``, 2 workers) on each SSP, timed as whole commands. Goals (issue 14): master native >= 20x faster per macro step
than master pythonfmu and within 3x of the floor; the sweep on
system-native.ssp >= 10x faster than on system.ssp.
"""

from __future__ import annotations

import argparse
import glob
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "benchmarks"))


def floor_ssp(out_dir: Path) -> Path:
    """An SSP of three do-nothing native FMUs with the components' variables, the project's SSD and scenarios."""
    from orchestrator.native_build import build_native_fmu
    from orchestrator.ssp_files import pack_ssp

    floor = REPO / "benchmarks" / "native_floor"
    fmus = {c: str(build_native_fmu(c, 2, out_dir / f"{c}.fmu", windows=False, model_dir=floor))
            for c in ("plant", "estimator", "controller")}
    ssp = out_dir / "floor.ssp"
    pack_ssp(str(ssp), str(REPO / "ssp" / "SystemStructure.ssd"), fmus,
             sorted(glob.glob(str(REPO / "ssp" / "scenarios" / "*.ssv"))))
    return ssp


def per_step_us(result: dict) -> float:
    return 1e6 * result["median_step_s"]


def master_row(ssp: Path, cfg) -> dict:
    from run_benchmarks import bench_master

    return bench_master(argparse.Namespace(ssp=ssp, scenario=cfg.scenario, stop_time=cfg.stop_time,
                                           step=cfg.step, repeat=1))


def other_masters(ssp: Path, cfg) -> dict:
    from run_benchmarks import bench_fmpy, bench_libcosim

    ns = argparse.Namespace(ssp=ssp, scenario=cfg.scenario, stop_time=cfg.stop_time, step=cfg.step, repeat=1)
    rows = {}
    for label, function in (("libcosim native", lambda: bench_libcosim(ns, None)),
                            ("fmpy.ssp native", lambda: bench_fmpy(ns))):
        try:
            rows[label] = function()
        except Exception as exc:  # a master that cannot load it is reported, not fatal
            rows[label] = {"error": f"{type(exc).__name__}: {exc}"}
    return rows


def sweep_seconds(ssp: Path, runs: int, out: Path) -> tuple[float, str]:
    """Wall time of the whole ``auv-cosim sweep`` command (its summary line too)."""
    command = [str(Path(sys.executable).parent / "auv-cosim"), "sweep", "--ssp", str(ssp), "--scenario", "fig07",
               "--monte-carlo", str(runs), "--hydro-uncertainty", "0.5", "--choice", "plant.noise_std=0.03",
               "--integers", "plant.seed=0,1000000", "--workers", "2", "--no-progress", "-o", str(out)]
    started = time.perf_counter()
    done = subprocess.run(command, capture_output=True, text=True, timeout=7200, cwd=REPO)
    elapsed = time.perf_counter() - started
    if done.returncode != 0:
        return elapsed, f"failed: {(done.stderr or done.stdout).strip().splitlines()[-1:]}"
    summary = [line for line in done.stdout.splitlines() if " runs: " in line]
    return elapsed, summary[-1] if summary else ""


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--python-ssp", type=Path, default=REPO / "build" / "system.ssp")
    parser.add_argument("--native-ssp", type=Path, default=REPO / "build" / "system-native.ssp")
    parser.add_argument("--scenario", default="fig07")
    parser.add_argument("--stop-time", type=float, default=100.0)
    parser.add_argument("--step", type=float, default=0.05)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--sweep-runs", type=int, default=1000)
    parser.add_argument("--native-sweeps", type=int, default=3,
                        help="sweeps on system-native.ssp, around the one on system.ssp; their median is compared")
    parser.add_argument("--sweep-only", action="store_true", help="only the sweeps, not the per-step rows")
    parser.add_argument("--quick", action="store_true", help="2 rounds, a 100-run sweep")
    cfg = parser.parse_args(argv)
    if cfg.quick:
        cfg.rounds, cfg.sweep_runs = 2, 100
    for ssp in (cfg.python_ssp, cfg.native_ssp):
        if not ssp.is_file():
            print(f"{ssp}: missing; run `auv-cosim build` first (system-native.ssp needs every component native)",
                  file=sys.stderr)
            return 2
    from run_benchmarks import machine

    print("The whole loop native against pythonfmu: per macro step of", cfg.scenario,
          f"({cfg.stop_time:g} s at {cfg.step:g} s), median over {cfg.rounds} alternating rounds")
    for key, value in machine().items():
        print(f"  {key}: {value}")
    with tempfile.TemporaryDirectory(prefix="auv_native_bench_") as tmp:
        if not cfg.sweep_only:
            master_rows(cfg, Path(tmp))
        sweeps(cfg, Path(tmp))
    return 0


def master_rows(cfg, tmp: Path) -> None:
    """The per-macro-step rows: our master over pythonfmu, native and do-nothing FMUs; the other masters."""
    floor = floor_ssp(tmp)
    cases = {"master pythonfmu": cfg.python_ssp, "master native": cfg.native_ssp, "master floor": floor}
    samples = {label: [] for label in cases}
    others = {}
    for _round in range(cfg.rounds):
        for label, ssp in cases.items():
            samples[label].append(per_step_us(master_row(ssp, cfg)))
        for label, row in other_masters(cfg.native_ssp, cfg).items():
            others.setdefault(label, []).append(row)
    median = {label: float(np.median(values)) for label, values in samples.items()}
    print(f"\n{'case':22s} {'us/step':>10s} {'min':>10s} {'max':>10s}")
    for label, values in samples.items():
        print(f"{label:22s} {median[label]:10.2f} {min(values):10.2f} {max(values):10.2f}")
    for label, rows in others.items():
        good = [per_step_us(r) for r in rows if "error" not in r]
        if good:
            print(f"{label:22s} {np.median(good):10.2f} {min(good):10.2f} {max(good):10.2f}")
        else:
            print(f"{label:22s} {rows[0]['error']}")
    speedup = median["master pythonfmu"] / median["master native"]
    over_floor = median["master native"] / median["master floor"]
    print(f"\nmaster: native {speedup:.1f}x faster per macro step than pythonfmu (goal >= 20x); "
          f"native / floor {over_floor:.2f} (goal <= 3)")


def sweeps(cfg, tmp: Path) -> None:
    """The Monte Carlo sweep as a whole command: once on system.ssp, ``--native-sweeps`` times on
    system-native.ssp (the first before it, the others after; a 10 s command is more exposed to a noisy
    neighbour than a 95 s one, so the median of the native ones is compared)."""
    runs = max(1, cfg.native_sweeps)
    order = [("system-native.ssp", cfg.native_ssp), ("system.ssp", cfg.python_ssp)]
    order += [("system-native.ssp", cfg.native_ssp)] * (runs - 1)
    times: dict = {}
    for i, (label, ssp) in enumerate(order):
        seconds, summary = sweep_seconds(ssp, cfg.sweep_runs, tmp / f"{label}.{i}.parquet")
        times.setdefault(label, []).append(seconds)
        print(f"sweep {cfg.sweep_runs} runs on {label}: {seconds:.1f} s  {summary}")
    native = float(np.median(times["system-native.ssp"]))
    listed = ", ".join(f"{t:.1f}" for t in times["system-native.ssp"])
    print(f"sweep: system-native.ssp {times['system.ssp'][0] / native:.1f}x faster (goal >= 10x): "
          f"{times['system.ssp'][0]:.1f} s against the median of {listed} s")


if __name__ == "__main__":
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    sys.exit(main())
