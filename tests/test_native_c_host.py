"""The native controller.fmu (FMI 2.0) driven from a C program: no Python in the host, no LD_PRELOAD.

The host, tests/c_host/native_controller_host.c, is compiled with the strict flags (C99, -Wall -Wextra
-Werror -pedantic) and dlopens binaries/linux64/auv_controller.so of the FMU that the session fixture
``native_fmus`` built.  It sets output_feedback = 1 (and kind, estimator_mode, R_c where a case asks),
steps with a fixed deterministic input sequence and prints the outputs with 17 digits; the same inputs
drive :func:`auv_cosim.parameters.make_controller` here, and the two must agree within 1e-12.

* 100 load / instantiate / initialise / 200 steps / terminate / free / dlclose cycles in one process:
  every cycle prints the same final beta and nu (the same digits), dlclose really unloads the library
  (dlopen RTLD_NOLOAD no longer finds it), and the result is the library's;
* four instances alive at once with different R_c, stepped interleaved in a rotating order: each gives
  its own library result at every step (no state shared between instances);
* 30 runs of the host process: each exits with status 0 through a normal return from main (an atexit
  handler runs, which _exit would skip) and logs nothing else;
* valgrind memcheck on reduced cycle counts: no error, no definite leak (skipped without valgrind);
* 100,000 doSteps with the step varying at every call, h = 0.01 (1 + 0.025 r), r a deterministic
  pseudo-random number in [-1, 1), for LQG/LTR with the linear estimator and for FW-LQG: the resident
  set size does not grow between 10,000 and 100,000 steps (one page allowed), every output is finite,
  and the first 100 steps equal the library's.  The per-step time is printed, not asserted.
"""

from __future__ import annotations

import math
import shutil
import subprocess
from pathlib import Path

import pytest
from fmpy import extract, read_model_description

from auv_cosim.parameters import make_controller

HOST_SOURCE = Path(__file__).parent / "c_host" / "native_controller_host.c"
HOST_FLAGS = ["-std=c99", "-O2", "-ffp-contract=off", "-Wall", "-Wextra", "-Werror", "-pedantic"]
#: the value references the host wants, in its order (vr=...)
HOST_VARIABLES = ("output_feedback", "kind", "estimator_mode", "R_c", "altitude_deviation", "u", "altitude_valid",
                  "beta", "nu", "beta_unsaturated")
STEPS, STEP = 200, 0.05
TOLERANCE = 1e-12
MULTI_R_C = (0.3, 1.0, 3.0, 10.0)
JITTER_STEPS, JITTER_TRACE = 100_000, 100


def fmi_headers() -> Path:
    import fmpy

    return Path(fmpy.__file__).parent / "c-code"


def compile_host(out: Path) -> Path:
    if shutil.which("gcc") is None:
        pytest.skip("gcc not available")
    result = subprocess.run(["gcc", *HOST_FLAGS, "-o", str(out), str(HOST_SOURCE), f"-I{fmi_headers()}", "-ldl",
                             "-lm"], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0 and not result.stderr, result.stderr
    return out


def host_arguments(fmu: Path, unzip_dir: Path) -> list[str]:
    """dir=, model=, guid=, vr= of an FMU for the host (the FMU unzipped into unzip_dir)."""
    description = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in description.modelVariables}
    extract(str(fmu), str(unzip_dir))
    return [f"dir={unzip_dir}", f"model={description.coSimulation.modelIdentifier}", f"guid={description.guid}",
            "vr=" + ",".join(str(vr[name]) for name in HOST_VARIABLES)]


# ---- the library driven by the host's inputs ---------------------------------------------------------

def decay_inputs(k: int) -> tuple[float, float, bool]:
    return math.exp(-0.05 * k) * math.cos(0.2 * k), 2.0 + 0.01 * math.sin(0.1 * k), True


def sustained_inputs(k: int) -> tuple[float, float, bool]:
    return 0.3 * math.sin(0.05 * k) + 0.05 * math.cos(0.9 * k), 2.0 + 0.01 * math.sin(0.1 * k), k % 50 != 49


def uniforms(seed: int = 1):
    """The host's r_k in [-1, 1): the MMIX LCG's top 53 bits."""
    state = seed
    while True:
        state = (state * 6364136223846793005 + 1442695040888963407) & 0xFFFFFFFFFFFFFFFF
        yield 2.0 * ((state >> 11) * 2.0 ** -53) - 1.0


def library_run(parameters: dict, steps: int, step=STEP, inputs=decay_inputs) -> list[tuple[float, float]]:
    """(beta, nu) after each step of make_controller(parameters); ``step``: a float or a list of steps."""
    controller = make_controller(parameters)
    rows = []
    for k in range(steps):
        y, u, valid = inputs(k)
        h = step[k] if isinstance(step, list) else step
        rows.append(controller.step(h, u, y=y, valid=valid))
    return rows


# ---- fixtures ------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def host(tmp_path_factory) -> Path:
    return compile_host(tmp_path_factory.mktemp("native_host") / "native_controller_host")


@pytest.fixture(scope="module")
def fmu_args(native_fmus, tmp_path_factory) -> list[str]:
    return host_arguments(native_fmus["controller"], tmp_path_factory.mktemp("native_controller") / "controller")


def run(host: Path, mode: str, fmu_args: list[str], *options: str, valgrind: bool = False,
        timeout: float = 120) -> subprocess.CompletedProcess:
    prefix = (["valgrind", "-q", "--error-exitcode=1", "--leak-check=full", "--errors-for-leak-kinds=definite"]
              if valgrind else [])
    return subprocess.run([*prefix, str(host), mode, *fmu_args, *options], capture_output=True, text=True,
                          timeout=timeout)


def assert_clean(result: subprocess.CompletedProcess) -> None:
    """Exit status 0 after a normal return from main, "done" last, nothing logged."""
    assert result.returncode == 0, result.stderr
    assert result.stdout.splitlines()[-1] == "done"
    assert result.stderr == "atexit: normal exit\n", result.stderr


def lines(result: subprocess.CompletedProcess, tag: str) -> list[list[str]]:
    return [line.split()[1:] for line in result.stdout.splitlines() if line.split()[0] == tag]


# ---- tests ---------------------------------------------------------------------------------------------

def test_100_load_unload_cycles_give_the_same_library_result(host, fmu_args):
    result = run(host, "cycles", fmu_args, "cycles=100", f"steps={STEPS}", f"h={STEP}", "output_feedback=1")
    assert_clean(result)
    cycles = lines(result, "cycle")
    assert [int(c[0]) for c in cycles] == list(range(100))
    assert {tuple(c[1:]) for c in cycles} == {tuple(cycles[0][1:])}, "a cycle gave other digits than the first"
    assert all(c[4] == "unloaded=1" for c in cycles), "dlclose left the library loaded"
    beta, nu, beta_unsaturated = map(float, cycles[0][1:4])
    beta_py, nu_py = library_run({"output_feedback": 1}, STEPS)[-1]
    assert beta == pytest.approx(beta_py, abs=TOLERANCE) and nu == pytest.approx(nu_py, abs=TOLERANCE)
    assert beta_unsaturated == beta  # not saturated here: the check above is on the law itself
    assert abs(beta) > 1e-4


def test_instances_alive_at_once_share_no_state(host, fmu_args):
    result = run(host, "multi", fmu_args, f"instances={len(MULTI_R_C)}", "rc=" + ",".join(map(str, MULTI_R_C)),
                 f"steps={STEPS}", f"h={STEP}", "output_feedback=1")
    assert_clean(result)
    rows = lines(result, "inst")
    assert len(rows) == len(MULTI_R_C) * STEPS
    by_instance = {i: {} for i in range(len(MULTI_R_C))}
    for i, k, beta, nu in rows:
        by_instance[int(i)][int(k)] = (float(beta), float(nu))
    finals = []
    for i, r_c in enumerate(MULTI_R_C):
        expected = library_run({"output_feedback": 1, "R_c": r_c}, STEPS)
        got = [by_instance[i][k] for k in range(STEPS)]
        worst = max(max(abs(a - b) for a, b in zip(g, e)) for g, e in zip(got, expected))
        assert worst <= TOLERANCE, f"instance {i} (R_c={r_c}) is {worst:.3g} off the library"
        finals.append(got[-1][0])
    # the designs differ, so crosstalk between instances could not go unnoticed
    assert min(abs(a - b) for j, a in enumerate(finals) for b in finals[j + 1:]) > 1e-3


def test_30_host_processes_exit_cleanly(host, fmu_args):
    expected = None
    for _ in range(30):
        result = run(host, "cycles", fmu_args, "cycles=1", "steps=50", f"h={STEP}", "output_feedback=1")
        assert_clean(result)
        got = lines(result, "cycle")[0]
        expected = expected or got
        assert got == expected


def test_valgrind_finds_no_memory_error_and_no_leak(host, fmu_args):
    if shutil.which("valgrind") is None:
        pytest.skip("valgrind not available")
    runs = [("cycles", "cycles=3", "steps=50"),
            ("multi", "instances=2", "rc=1,10", "steps=20"),
            ("jitter", "steps=100", "estimator=full_ekf"),
            ("jitter", "steps=100", "kind=fw_lqg")]
    for mode, *options in runs:
        result = run(host, mode, fmu_args, *options, valgrind=True, timeout=300)
        assert result.returncode == 0, f"{mode} {options}: valgrind reports\n{result.stderr}"
        assert result.stderr == "atexit: normal exit\n", result.stderr
        assert result.stdout.splitlines()[-1] == "done"


JITTER_CASES = {"lqg_ltr linear": ("kind=lqg_ltr", "estimator=linear"),
                "fw_lqg": ("kind=fw_lqg",)}


@pytest.fixture(scope="module", autouse=True)
def jitter_processes(host, fmu_args):
    """Both 100,000-step jittered runs, started with the module's first test so that they run while the
    other tests do (the FW-LQG one takes 30-40 s, a new filter design per step); killed at the end of the
    module if no test waited for them."""
    processes = {name: subprocess.Popen([str(host), "jitter", *fmu_args, *options, f"steps={JITTER_STEPS}",
                                         "h=0.01", "jitter=0.025", "seed=1", f"trace={JITTER_TRACE}"],
                                        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
                 for name, options in JITTER_CASES.items()}
    yield processes
    for process in processes.values():
        if process.poll() is None:
            process.kill()
            process.communicate()


@pytest.fixture(scope="module")
def jitter_runs(jitter_processes):
    results = {}
    for name, process in jitter_processes.items():
        stdout, stderr = process.communicate(timeout=600)
        results[name] = subprocess.CompletedProcess(process.args, process.returncode, stdout, stderr)
    return results


@pytest.mark.slow
@pytest.mark.parametrize("case", list(JITTER_CASES))
def test_jittered_steps_keep_memory_flat_and_outputs_finite(case, jitter_runs):
    result = jitter_runs[case]
    assert_clean(result)
    rss = {int(k): (int(pages), int(size)) for k, pages, size in lines(result, "rss")}
    assert set(rss) == {1_000, 10_000, 100_000}
    page = rss[1_000][1] // rss[1_000][0]
    growth = rss[100_000][1] - rss[10_000][1]
    per_step = float(lines(result, "time")[0][0])
    print(f"\n{case}: RSS {rss[1_000][1]} B after 1,000 steps, {rss[10_000][1]} B after 10,000, "
          f"{rss[100_000][1]} B after 100,000 (growth {growth} B); {per_step:.1f} us per step")
    assert growth <= page, f"RSS grew by {growth} bytes between 10,000 and 100,000 steps"
    assert lines(result, "nonfinite") == [["0"]]
    assert all(math.isfinite(float(x)) for x in lines(result, "final")[0])
    # the first steps, each of another length: the library's results
    trace = lines(result, "trace")
    rng = uniforms(1)
    steps = [0.01 * (1.0 + 0.025 * next(rng)) for _ in range(JITTER_TRACE)]
    assert [float(t[1]) for t in trace] == steps
    assert len(set(steps)) == JITTER_TRACE
    parameters = {"output_feedback": 1, **dict(option.replace("estimator=", "estimator_mode=").split("=")
                                                for option in JITTER_CASES[case])}
    expected = library_run(parameters, JITTER_TRACE, step=steps, inputs=sustained_inputs)
    worst = max(max(abs(float(t[2]) - e[0]), abs(float(t[3]) - e[1])) for t, e in zip(trace, expected))
    assert worst <= TOLERANCE, f"{case}: the jittered trace is {worst:.3g} off the library"
