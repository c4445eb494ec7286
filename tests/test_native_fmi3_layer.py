"""The shared native FMI 3.0 Co-Simulation layer (fmus/common/native/fmi3Functions.c) on a toy model.

The toy (tests/native_toy) is a first-order low-pass y' = (u - y)/tau, y(0) = 0, integrated exactly
over each step, so with a constant input y(t) = u (1 - exp(-t/tau)) holds to rounding.  A module
fixture compiles model_common.c + fmi3Functions.c + the toy's model.c with the strict flags every
native FMU is built with (the compiler must print nothing) into the binary of an FMU tree with
modelDescription.xml and sources/ + sources/buildDescription.xml, zipped to toy.fmu.  The tests:

* the binary exports exactly the functions of fmi3Functions.h;
* fmpy's validation finds no problem;
* fmpy's simulation matches the exact solution within 1e-12 with a fixed and a varying step, and
  across a step of the input;
* a C host (tests/native_toy/fmi3_host.c, dlopen, no Python) runs 100 load/instantiate/step/free/
  unload cycles and the misuse cases, each with the status the layer documents; again under valgrind
  (10 cycles; skipped without valgrind) with no errors and no leaks;
* fmpy's source build (build_platform_binary: CMake, skipped without cmake) of the FMU with its binary
  removed gives a binary that simulates identically.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parent.parent
NATIVE = REPO / "fmus" / "common" / "native"
TOY = REPO / "tests" / "native_toy"
PLATFORM = "x86_64-linux"

STRICT_FLAGS = ["-std=c99", "-O2", "-fPIC", "-fvisibility=hidden", "-Wall", "-Wextra", "-Werror", "-pedantic"]

TAU, U, GAIN = 0.7, 2.0, 3.0
START_VALUES = {"tau": TAU, "u": U, "gain": GAIN}
STOP = 3.0


def fmi_headers() -> Path:
    import fmpy

    return Path(fmpy.__file__).parent / "c-code"


def instantiation_token() -> str:
    return re.search(r'instantiationToken="([^"]+)"', (TOY / "modelDescription3.xml").read_text()).group(1)


def exact(t, tau=TAU, u=U, y0=0.0):
    """The toy's output from y0 at t = 0 with a constant input."""
    return u + (y0 - u) * np.exp(-np.asarray(t) / tau)


@pytest.fixture(scope="module")
def toy(tmp_path_factory):
    """The toy FMU built with the strict flags: {"fmu": toy.fmu, "binary": toy.so, "tree": the unzipped tree}."""
    if shutil.which("gcc") is None:
        pytest.skip("gcc not available")
    root = tmp_path_factory.mktemp("native_toy")
    tree = root / "toy"
    binary = tree / "binaries" / PLATFORM / "toy.so"
    binary.parent.mkdir(parents=True)
    sources = [NATIVE / "model_common.c", NATIVE / "fmi3Functions.c", TOY / "model.c"]
    command = (["gcc"] + STRICT_FLAGS + [f"-I{fmi_headers()}", f"-I{TOY}", f"-I{NATIVE}", "-shared", "-o", str(binary)]
               + [str(s) for s in sources] + ["-lm"])
    result = subprocess.run(command, capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert result.stdout == "" and result.stderr == "", "the strict build printed something:\n" + result.stderr
    shutil.copy(TOY / "modelDescription3.xml", tree / "modelDescription.xml")
    (tree / "sources").mkdir()
    for path in [NATIVE / "model.h", NATIVE / "model_common.c", NATIVE / "fmi3Functions.c", TOY / "config.h",
                 TOY / "model.c", TOY / "buildDescription.xml"]:
        shutil.copy(path, tree / "sources" / path.name)
    fmu = root / "toy.fmu"
    with zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as archive:
        for path in sorted(tree.rglob("*")):
            if path.is_file():
                archive.write(path, path.relative_to(tree).as_posix())
    return {"fmu": fmu, "binary": binary, "tree": tree}


def declared_functions() -> set[str]:
    header = (fmi_headers() / "fmi3Functions.h").read_text()
    return set(re.findall(r"^FMI3_Export\s+fmi3\w+TYPE\s+(fmi3\w+);", header, flags=re.M))


def test_strict_build_exports_exactly_the_fmi3_functions(toy):
    if shutil.which("nm") is None:
        pytest.skip("nm not available")
    listing = subprocess.run(["nm", "-D", "--defined-only", str(toy["binary"])], capture_output=True, text=True,
                             check=True).stdout
    exported = {line.split()[-1] for line in listing.splitlines() if line.strip()}
    declared = declared_functions()
    assert len(declared) == 75
    assert exported == declared


def test_fmpy_validation_finds_no_problem(toy):
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(toy["fmu"])) == []


def simulate(fmu, **options):
    import fmpy

    return fmpy.simulate_fmu(str(fmu), start_values=dict(START_VALUES), stop_time=STOP, output=["y", "y_gain"],
                             **options)


def test_fixed_step_simulation_is_the_exact_solution(toy):
    result = simulate(toy["fmu"], output_interval=0.01)
    t = result["time"]
    assert len(t) == 301 and t[-1] == pytest.approx(STOP, abs=1e-12)
    assert np.allclose(np.diff(t), 0.01, rtol=0, atol=1e-12)
    assert np.max(np.abs(result["y"] - exact(t))) <= 1e-12
    assert np.array_equal(result["y_gain"], GAIN * result["y"])
    assert result["y"][-1] == pytest.approx(U * (1 - np.exp(-STOP / TAU)), abs=1e-12)


def test_varying_step_simulation_is_the_exact_solution(toy):
    # A constant input with (empty) input events at odd times: fmpy steps to each event, so the step size
    # changes (0.007, 0.003, 0.01, ..., 0.001, ...).
    events = [0.137, 0.52, 1.911]
    times = [0.0] + [e for e in events for _ in (0, 1)] + [STOP]
    signals = np.array([(ti, U) for ti in times], dtype=[("time", np.float64), ("u", np.float64)])
    result = simulate(toy["fmu"], output_interval=0.01, input=signals)
    t = result["time"]
    steps = np.diff(t)
    steps = steps[steps > 0]
    assert steps.min() < 0.005 and steps.max() == pytest.approx(0.01, abs=1e-12)
    assert all(np.min(np.abs(t - e)) <= 1e-12 for e in events)
    assert np.max(np.abs(result["y"] - exact(t))) <= 1e-12


def test_a_step_of_the_input_follows_the_piecewise_exact_solution(toy):
    t1, u2 = 1.234, -1.0
    signals = np.array([(0.0, U), (t1, U), (t1, u2), (STOP, u2)], dtype=[("time", np.float64), ("u", np.float64)])
    result = simulate(toy["fmu"], output_interval=0.01, input=signals)
    t, y = result["time"], result["y"]
    y1 = U * (1 - np.exp(-t1 / TAU))
    expected = np.where(t <= t1, exact(t), u2 + (y1 - u2) * np.exp(-(t - t1) / TAU))
    assert np.max(np.abs(y - expected)) <= 1e-12


# ---- the C host ----------------------------------------------------------------------------------

# What each case of fmi3_host.c returns: an fmi3Status (0 OK, 1 Warning, 3 Error) or, for *_instance,
# whether an instance came back, for the yes/no checks 1 = yes, and counts where named so.
EXPECTED = {
    "cycles_ok": 100,  # as many as asked for
    # misuse: each an Error, the instance in the Error state afterwards
    "unknown_vr": 3, "unknown_vr_then_enter_init": 3, "wrong_type_setter": 3, "set_output": 3, "set_time": 3,
    "set_input_in_step_mode": 0, "set_tunable_in_step_mode": 0, "set_fixed_in_step_mode": 3,
    "nvalues_mismatch": 3, "dostep_before_init": 3, "get_after_terminate": 0, "dostep_after_terminate": 3,
    "time_jump": 3, "set_nan_input": 0, "dostep_nan_input": 3, "nan_step": 3, "zero_step": 3,
    "negative_step": 3, "dostep_null_pointer": 3, "step_to_stop_time": 0, "step_past_stop_time": 3,
    "start_time_nan": 3, "tau_negative_exit_init": 3,
    "get_float32_empty": 0, "get_clock_empty": 0, "get_float32": 3, "set_boolean": 3, "get_clock": 3,
    "enter_event_mode": 3, "enter_step_mode": 3, "enter_configuration_mode": 3, "get_continuous_states": 3,
    "number_of_dependencies": 3,
    "null_instance_dostep": 3, "null_instance_get": 3, "null_instance_get_state": 3,
    "null_instance_directional": 3,
    "no_logger_instance": 1, "no_logger_unknown_vr": 3, "no_logger_wrong_token": 0,
    # instantiation refusals: no instance, one error message each
    "wrong_token_instance": 0, "null_token_instance": 0, "empty_name_instance": 0, "event_mode_used_instance": 0,
    "intermediate_variables_instance": 0, "model_exchange_instance": 0, "scheduled_execution_instance": 0,
    "instantiation_errors_logged": 7,
    # the Error state: getters, fmi3SetFMUState, fmi3Reset work; the rest is refused
    "error_entered": 3, "error_status_variable": 3, "error_get": 0, "error_set": 3, "error_dostep": 3,
    "error_terminate": 3, "error_get_state": 3, "error_serialized_size": 0, "error_debug_logging": 0, "error_set_state": 0,
    "error_restored_y_equal": 1, "error_restored_dostep": 0, "restored_status_variable": 0,
    "error_again": 3, "error_reset": 0,
    "reset_y_start": 1, "reset_tau_start": 1, "reset_enter_init": 0, "reset_exit_init": 0, "reset_dostep": 0,
    "errors_logged": 6,
    # accessors
    "instantiated_get": 0, "instantiated_tau_start": 1, "set_int32": 0, "get_int32": 0, "int32_values": 1,
    "set_string": 0, "get_string": 0, "string_value": 1, "init_time": 1, "dostep_flags": 0,
    "dostep_flags_false": 1, "dostep_last_time": 1, "step_y_exact": 1, "step_y_gain": 1, "step_time": 1,
    "set_fixed_string_in_step_mode": 3,
    # debug logging: logEvents messages (n = 2: one per two steps) only while it is on
    "logging_off_messages": 0, "debug_logging_on": 0, "logging_on_messages": 2,
    "debug_logging_unknown_category": 1, "debug_logging_null_categories": 3,
    # FMU states
    "serialized_size": 0, "serialize": 0, "deserialize": 0, "set_deserialized": 0, "roundtrip_y_exact": 1,
    "roundtrip_continuation_exact": 1, "free_null_state": 0, "deserialize_other_instance": 0,
    "set_other_instance": 0, "other_instance_y_exact": 1, "foreign_state": 3, "deserialize_wrong_size": 3,
    "deserialize_garbage": 3, "deserialize_null": 3, "serialize_wrong_size": 3, "states_got": 8, "state_9": 3,
    "state_after_free": 0, "state_overwrite": 0,
    "two_instances_independent": 1,
}


@pytest.fixture(scope="module")
def c_host(toy, tmp_path_factory):
    binary = tmp_path_factory.mktemp("fmi3_host") / "fmi3_host"
    result = subprocess.run(["gcc", "-std=c99", "-O1", "-g", "-Wall", "-Wextra", "-Werror", "-pedantic",
                             f"-I{fmi_headers()}", "-o", str(binary), str(TOY / "fmi3_host.c"), "-ldl", "-lm"],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0 and result.stderr == "", result.stderr
    return binary


def run_host(prefix: list[str], c_host, toy, cycles: int) -> subprocess.CompletedProcess:
    return subprocess.run(prefix + [str(c_host), str(toy["binary"]), instantiation_token(), str(cycles)],
                          capture_output=True, text=True, timeout=300)


def check_host_output(stdout: str, cycles: int):
    lines = [line.split() for line in stdout.splitlines()]
    values = {line[0]: line[1:] for line in lines}
    assert len(values) == len(lines), "a case printed twice"
    assert values.pop("version") == ["3.0"]
    first, last = (float(v) for v in values.pop("cycles_y"))
    # 10 steps of 0.1 s with tau = 0.5 s, u = 2 from y = 0
    assert first == last and abs(first - exact(1.0, tau=0.5, u=2.0)) <= 1e-12
    got = {name: int(v[0]) for name, v in values.items()}
    assert got == dict(EXPECTED, cycles_ok=cycles)


def test_c_host_cycles_and_misuse_give_the_documented_statuses(c_host, toy):
    result = run_host([], c_host, toy, 100)
    assert result.returncode == 0, result.stderr
    check_host_output(result.stdout, 100)
    assert result.stderr == ""  # every message the cases provoke is counted, none unexpected


def test_c_host_under_valgrind_has_no_errors_and_no_leaks(c_host, toy):
    if shutil.which("valgrind") is None:
        pytest.skip("valgrind not available")
    # 10 load/unload cycles instead of 100 (valgrind makes each dlopen slow); every misuse case as before
    result = run_host(["valgrind", "--error-exitcode=1", "--leak-check=full"], c_host, toy, 10)
    assert result.returncode == 0, result.stderr[-3000:]
    assert "ERROR SUMMARY: 0 errors" in result.stderr
    check_host_output(result.stdout, 10)


# ---- fmpy's source build -------------------------------------------------------------------------

def test_source_build_of_the_fmu_simulates_identically(toy, tmp_path):
    if shutil.which("cmake") is None:
        pytest.skip("cmake not available")
    from fmpy import extract
    from fmpy.build import build_platform_binary

    unzipdir = tmp_path / "toy"
    extract(str(toy["fmu"]), str(unzipdir))
    shutil.rmtree(unzipdir / "binaries")
    (tmp_path / "build").mkdir()
    build_platform_binary(str(unzipdir), build_dir=str(tmp_path / "build"))
    rebuilt = unzipdir / "binaries" / PLATFORM / "toy.so"
    assert rebuilt.is_file()
    a = simulate(toy["fmu"], output_interval=0.01)
    b = simulate(unzipdir, output_interval=0.01)
    assert np.array_equal(a["time"], b["time"])
    assert np.array_equal(a["y"], b["y"]) and np.array_equal(a["y_gain"], b["y_gain"])
