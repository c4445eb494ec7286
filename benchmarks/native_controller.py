"""Cost per macro step of the native C controller.fmu against the pythonfmu one, from a C host and from fmpy.

One macro step is what a master does with the controller each communication step: set the inputs
(altitude_deviation, u, altitude_valid: one set call), doStep, get the outputs (beta, nu: one get call).
The controller runs in output feedback (output_feedback = 1) with the internal estimator linear and
full_ekf, at a fixed step of 0.01 s and at a jittered step, h_k = 0.01 (1 + 0.025 r_k) (100 Hz +- 2.5 %,
r_k a deterministic pseudo-random number in [-1, 1), so every step has another length and needs a new
sampled-filter design).  Cases:

  (a) native    C host   the native build/native/controller.fmu (FMI 2.0) from tests/c_host/
                         native_controller_host.c (dlopen, no Python in the process);
  (b) pythonfmu C host   build/fmus/controller.fmu from the same host, libpython preloaded (LD_PRELOAD) and
                         PYTHONPATH set as tests/test_c_host.py does it, leaving with _exit;
  (c) native    fmpy     and pythonfmu fmpy: FMU2Slave setReal / doStep / getReal from Python;
  (d) native3   fmpy     the FMI 3.0 build/native/controller_fmi3.fmu from fmpy (FMU3Slave setFloat64 /
                         doStep / getFloat64).

Every measurement is a fresh process (start-up, instantiation and the design at exitInitialization-
Mode are not timed; a few untimed warm-up steps are); each prints the microseconds per step of `reps`
timed blocks, whose inputs and steps are computed before the block.  The cases alternate in rounds,
each round in another order, so that load noise hits all of them alike; the table gives the median
over every block of every round and the ratio to the native C-host case of the same estimator and step.
The jittered pythonfmu cases design a new filter in Python (scipy) at every step, so they run only a
hundred steps per round.  Those designs are small-matrix OpenBLAS calls, which slow down several times
when other processes keep the cores busy (OpenBLAS threads; 1.0 ms per design idle, 2.7 ms beside one
busy loop on 2 cores, 0.95 ms with OPENBLAS_NUM_THREADS=1): run it on a quiet machine.

    auv-cosim build            # build/native/*.fmu and build/fmus/controller.fmu
    python benchmarks/native_controller.py [--quick] [--rounds N] [--build-dir build]
"""

from __future__ import annotations

import argparse
import os
import platform
import shutil
import site
import statistics
import subprocess
import sys
import sysconfig
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
HOST_SOURCE = REPO / "tests" / "c_host" / "native_controller_host.c"
HOST_FLAGS = ["-std=c99", "-O2", "-ffp-contract=off", "-Wall", "-Wextra", "-Werror", "-pedantic"]
HOST_VARIABLES = ("output_feedback", "kind", "estimator_mode", "R_c", "altitude_deviation", "u", "altitude_valid",
                  "beta", "nu", "beta_unsaturated")
H, JITTER, SEED = 0.01, 0.025, 1
ESTIMATORS = ("linear", "full_ekf")


@dataclass(frozen=True)
class Case:
    fmu: str  #: native, pythonfmu, native3
    host: str  #: c, fmpy
    estimator: str
    jittered: bool
    steps: int  #: per timed block
    reps: int  #: timed blocks per process
    warmup: int

    @property
    def label(self) -> str:
        return f"{self.fmu} {'C host' if self.host == 'c' else 'fmpy'}"

    @property
    def baseline_key(self) -> tuple:
        return (self.estimator, self.jittered)


def make_cases(quick: bool) -> list[Case]:
    scale = 5 if quick else 1
    cases = []
    for estimator in ESTIMATORS:
        for jittered in (False, True):
            def steps(fixed: int, jitter: int) -> int:
                return max(10, (jitter if jittered else fixed) // scale)

            reps = 3
            cases += [
                Case("native", "c", estimator, jittered, steps(50_000, 2_000), reps, 100),
                Case("pythonfmu", "c", estimator, jittered, steps(2_000, 100), 1 if jittered else reps,
                     5 if jittered else 50),
                Case("native", "fmpy", estimator, jittered, steps(20_000, 2_000), reps, 100),
                Case("pythonfmu", "fmpy", estimator, jittered, steps(2_000, 100), 1 if jittered else reps,
                     5 if jittered else 50),
                Case("native3", "fmpy", estimator, jittered, steps(20_000, 2_000), reps, 100),
            ]
    return cases


# ---- the machine ---------------------------------------------------------------------------------------

def machine() -> list[str]:
    """The machine's lines of the report (run_benchmarks.machine's figures, plus gcc's version)."""
    sys.path.insert(0, str(Path(__file__).parent))
    from run_benchmarks import machine as machine_figures

    figures = machine_figures()
    gcc = subprocess.run(["gcc", "--version"], capture_output=True, text=True).stdout.splitlines()
    return [f"uname -a: {' '.join(platform.uname())}", f"CPU: {figures.get('cpu', '?')}; nproc: {os.cpu_count()}",
            f"Python {platform.python_version()}, fmpy {figures.get('fmpy', '?')}, {gcc[0] if gcc else 'gcc ?'}"]


# ---- the FMUs ------------------------------------------------------------------------------------------

def fmu_paths(build_dir: Path) -> dict[str, Path]:
    paths = {"native": build_dir / "native" / "controller.fmu",
             "native3": build_dir / "native" / "controller_fmi3.fmu",
             "pythonfmu": build_dir / "fmus" / "controller.fmu"}
    missing = [str(p) for p in paths.values() if not p.exists()]
    if missing:
        sys.exit(f"missing {', '.join(missing)}: run `auv-cosim build` first")
    return paths


def prepare(build_dir: Path, work: Path) -> dict:
    """The host binary and each FMU unzipped with the host's arguments."""
    from fmpy import extract, read_model_description

    if shutil.which("gcc") is None:
        sys.exit("gcc not found: the C-host cases need it")
    host = work / "native_controller_host"
    subprocess.run(["gcc", *HOST_FLAGS, "-o", str(host), str(HOST_SOURCE),
                    f"-I{Path(__import__('fmpy').__file__).parent / 'c-code'}", "-ldl", "-lm"], check=True)
    fmus = {}
    for name, path in fmu_paths(build_dir).items():
        description = read_model_description(str(path))
        vr = {v.name: v.valueReference for v in description.modelVariables}
        unzip = Path(extract(str(path), str(work / name)))
        fmus[name] = {"path": path, "dir": unzip, "model": description.coSimulation.modelIdentifier,
                      "guid": description.guid, "version": int(description.fmiVersion[0]),
                      "vr": ",".join(str(vr[n]) for n in HOST_VARIABLES)}
    return {"host": host, "fmus": fmus}


def pythonfmu_environment() -> dict:
    """What a C host needs to load the pythonfmu FMU (tests/test_c_host.py)."""
    libpython = Path(sysconfig.get_config_var("LIBDIR")) / sysconfig.get_config_var("INSTSONAME")
    env = dict(os.environ)
    env["LD_PRELOAD"] = str(libpython)
    env["PYTHONPATH"] = os.pathsep.join(site.getsitepackages())
    return env


def command(case: Case, setup: dict) -> tuple[list[str], dict | None]:
    fmu = setup["fmus"][case.fmu]
    common = [f"steps={case.steps}", f"reps={case.reps}", f"warmup={case.warmup}", f"h={H}",
              f"jitter={JITTER if case.jittered else 0}", f"seed={SEED}", f"estimator={case.estimator}"]
    if case.host == "c":
        args = [str(setup["host"]), "time", f"dir={fmu['dir']}", f"model={fmu['model']}", f"guid={fmu['guid']}",
                f"vr={fmu['vr']}", "output_feedback=1", *common]
        if case.fmu == "pythonfmu":
            return args + ["exit=_exit"], pythonfmu_environment()
        return args, None
    args = [sys.executable, str(Path(__file__).resolve()), "--worker", f"dir={fmu['dir']}",
            f"path={fmu['path']}", f"version={fmu['version']}", *common]
    return args, None


def measure(case: Case, setup: dict) -> list[float]:
    args, env = command(case, setup)
    result = subprocess.run(args, capture_output=True, text=True, env=env, timeout=1800)
    values = [float(line.split()[2]) for line in result.stdout.splitlines() if line.startswith("us_per_step ")]
    if result.returncode != 0 or len(values) != case.reps:
        raise RuntimeError(f"{case}: exit status {result.returncode}\n{result.stdout}\n{result.stderr}")
    return values


# ---- the fmpy worker -------------------------------------------------------------------------------------

def uniforms(seed: int):
    """The C host's r_k in [-1, 1): the MMIX LCG's top 53 bits."""
    state = seed
    while True:
        state = (state * 6364136223846793005 + 1442695040888963407) & 0xFFFFFFFFFFFFFFFF
        yield 2.0 * ((state >> 11) * 2.0 ** -53) - 1.0


def sustained_inputs(k: int) -> list[float]:
    import math

    return [0.3 * math.sin(0.05 * k) + 0.05 * math.cos(0.9 * k), 2.0 + 0.01 * math.sin(0.1 * k),
            0.0 if k % 50 == 49 else 1.0]


def worker(options: dict) -> None:
    """One fmpy measurement (a process of its own): prints "us_per_step <rep> <value>" lines."""
    import math

    from fmpy import read_model_description
    from fmpy.fmi2 import FMU2Slave
    from fmpy.fmi3 import FMU3Slave

    description = read_model_description(options["path"])
    vr = {v.name: v.valueReference for v in description.modelVariables}
    version = int(options["version"])
    slave = (FMU2Slave if version == 2 else FMU3Slave)(
        guid=description.guid, unzipDirectory=options["dir"],
        modelIdentifier=description.coSimulation.modelIdentifier, instanceName="controller")
    slave.instantiate()
    if version == 2:
        slave.setupExperiment(startTime=0.0)
        slave.enterInitializationMode()
        slave.setInteger([vr["output_feedback"]], [1])
        set_real, get_real = slave.setReal, slave.getReal
    else:
        slave.enterInitializationMode(startTime=0.0)
        slave.setInt32([vr["output_feedback"]], [1])
        set_real, get_real = slave.setFloat64, slave.getFloat64
    slave.setString([vr["estimator_mode"]], [options["estimator"]])
    slave.exitInitializationMode()
    do_step = slave.doStep
    inputs_vr = [vr["altitude_deviation"], vr["u"], vr["altitude_valid"]]
    outputs_vr = [vr["beta"], vr["nu"]]
    h0, jitter = float(options["h"]), float(options["jitter"])
    rng = uniforms(int(options["seed"]))
    t, k = 0.0, 0
    for rep in range(-1, int(options["reps"])):
        n = int(options["warmup"]) if rep < 0 else int(options["steps"])
        block = [(h0 * (1.0 + jitter * next(rng)) if jitter > 0.0 else h0, sustained_inputs(k + i)) for i in range(n)]
        start = time.perf_counter()
        for h, values in block:
            set_real(inputs_vr, values)
            do_step(t, h)
            out = get_real(outputs_vr)
            t += h
        elapsed = time.perf_counter() - start
        k += n
        if not all(math.isfinite(x) for x in out):
            raise RuntimeError(f"non-finite output {out} at step {k}")
        if rep >= 0:
            print(f"us_per_step {rep} {1e6 * elapsed / n:.6g}", flush=True)
    slave.terminate()
    slave.freeInstance()
    sys.stdout.flush()
    # a pythonfmu FMU in this process can leave the heap in a state glibc aborts on at exit (docs/fmus.md)
    os._exit(0)


# ---- main -----------------------------------------------------------------------------------------------

def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="2 rounds of a fifth of the steps")
    parser.add_argument("--rounds", type=int, default=None, help="rounds of every case (default 5, --quick 2)")
    parser.add_argument("--build-dir", type=Path, default=REPO / "build")
    parser.add_argument("--worker", nargs="*", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.worker is not None:
        worker(dict(option.split("=", 1) for option in args.worker))
        return
    rounds = args.rounds or (2 if args.quick else 5)
    cases = make_cases(args.quick)
    print("Native C controller.fmu against the pythonfmu controller.fmu: set inputs + doStep + get outputs")
    for line in machine():
        print(line)
    print(f"output_feedback=1; fixed step {H} s, jittered step {H} s x (1 + {JITTER} r), r in [-1, 1); "
          f"{rounds} rounds, cases alternating{' (--quick)' if args.quick else ''}")
    samples: dict[Case, list[float]] = {case: [] for case in cases}
    started = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="auv_native_bench_") as tmp:
        setup = prepare(args.build_dir, Path(tmp))
        for r in range(rounds):
            offset = (r * 7) % len(cases)
            order = cases[offset:] + cases[:offset]
            if r % 2:
                order.reverse()
            for case in order:
                samples[case] += measure(case, setup)
            print(f"  round {r + 1}/{rounds} done ({time.perf_counter() - started:.0f} s)", flush=True)
    medians = {case: statistics.median(values) for case, values in samples.items()}
    baseline = {case.baseline_key: medians[case] for case in cases if case.fmu == "native" and case.host == "c"}
    print()
    header = f"{'estimator':<10} {'step':<9} {'case':<18} {'steps':>7} {'us/step':>11} {'min':>11} {'max':>11} " \
             f"{'x native C':>11}"
    print(header)
    print("-" * len(header))
    for case in cases:
        values = samples[case]
        print(f"{case.estimator:<10} {'jittered' if case.jittered else 'fixed':<9} {case.label:<18} "
              f"{case.steps * len(values):>7} {medians[case]:>11.3f} {min(values):>11.3f} {max(values):>11.3f} "
              f"{medians[case] / baseline[case.baseline_key]:>11.1f}")
    print()
    print("steps: timed steps over all rounds; us/step: median of the timed blocks (min, max beside it); "
          "x native C: ratio to the native FMU from the C host with the same estimator and step")
    print(f"total {time.perf_counter() - started:.0f} s")


if __name__ == "__main__":
    main()
