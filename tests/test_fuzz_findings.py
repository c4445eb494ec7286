"""The fuzz findings of issue 16 (bad, hostile and faulty input), each as a case that failed before.

Files and runs: a run never writes over a file it reads; a hostile scenario name cannot choose where
the results go; two runs onto one output each give a whole file; a write that fails mid-run is one
line, exit 2, and a ``.partial`` of whole rows; SIGTERM is an interrupt and leaves nothing in
$TMPDIR, and Ctrl-C during start-up prints no traceback; archives: sizes and ratios limited, only the
members a run uses extracted, duplicate and unsafe names refused, component sources inside the SSP,
no DTD or entity reaches a parser; FIFOs and devices are refused.  Numbers and exit codes: overflowing
times, stopTime="0", an empty --output-file, integers beyond 32 bits, a co-simulated divergence
(exit 4, as in-process), one line instead of a traceback in every verb, sweeps and reports refusing
what simulate refuses before their first run, messages naming the parameter and the user's archive,
and a CSV floor of 1e5 points as cheap per step as a short one.  Then more bad input of our own.

(The FMI misuse findings are in tests/test_fmi_misuse.py; the jittered step in tests/test_step_cache.py.)
"""

from __future__ import annotations

import math
import os
import re
import resource
import shutil
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

from orchestrator.cli import main as _main
from orchestrator.errors import UserError
from orchestrator.master import COLUMNS, run_ssp
from orchestrator.ssp_files import SSD_NAME, open_ssp

REPO = Path(__file__).resolve().parent.parent
ENV = {**os.environ, "PYTHONPATH": str(REPO)}


def main(argv) -> int:
    try:
        return _main([str(a) for a in argv])
    except SystemExit as exc:
        return exc.code


def one_line(capsys, rc, expected_code: int, *fragments: str) -> str:
    """The verb exited with ``expected_code`` and wrote one line (no traceback) holding each fragment."""
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert rc == expected_code, (rc, captured.err)
    assert len(lines) == 1 and "Traceback" not in captured.err, captured.err
    for fragment in fragments:
        assert re.search(fragment, lines[0]), (fragment, lines[0])
    return lines[0]


def rewrite(src: Path, dst: Path, members: dict | None = None, drop=(), extra=()) -> Path:
    """A copy of the archive ``src`` with members replaced (``{name: bytes or fn(bytes)}``), dropped or added
    (``extra``: (name, bytes) pairs, duplicates allowed)."""
    members = members or {}
    import warnings

    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zout, \
            warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "Duplicate name" is what some cases want
        for item in zin.infolist():
            if item.filename in drop:
                continue
            data = zin.read(item.filename)
            if item.filename in members:
                change = members[item.filename]
                data = change(data) if callable(change) else change
            zout.writestr(item, data)
        for name, data in extra:
            zout.writestr(name, data)
    return dst


@pytest.fixture
def ssp_dir(packed_ssp, tmp_path):
    """The packed SSP extracted to a directory (a user's unpacked SSP)."""
    directory = tmp_path / "unpacked"
    with zipfile.ZipFile(packed_ssp) as zf:
        zf.extractall(directory)
    return directory


# =============================================================================== 1. a run destroys its input

def test_an_output_that_is_a_file_the_run_reads_is_refused(packed_ssp, ssp_dir, tmp_path, capsys):
    ssp = tmp_path / "s.ssp"
    shutil.copyfile(packed_ssp, ssp)
    floor = tmp_path / "floor.csv"
    floor.write_text("x,z\n" + "\n".join(f"{x},{0.5 * x}" for x in range(0, 400, 10)) + "\n")
    before = {p: p.read_bytes() for p in (ssp, ssp_dir / SSD_NAME, floor)}
    os.link(ssp, tmp_path / "hard_link.ssp")
    cases = [
        (ssp, ["--output-file", ssp]),  # the SSP itself
        (ssp, ["--output-file", tmp_path / "hard_link.ssp"]),  # the same file by another name
        (ssp_dir, ["--output-file", ssp_dir / SSD_NAME]),  # the SSD of an extracted SSP
        (ssp_dir, ["--output-file", ssp_dir / "resources" / "plant.fmu"]),
        (ssp, ["--output-file", floor, "--start-values", "plant.seabed_kind", "csv", "plant.csv_path", floor]),
    ]
    for source, options in cases:
        rc = main(["simulate", source, "--monolithic", "--stop-time", "1", *options])
        one_line(capsys, rc, 2, r"a file this run reads; writing it would destroy the input")
    rc = main(["simulate", ssp, "--monolithic", "--stop-time", "1", "--output-file", tmp_path / "p.png", "--plot",
               tmp_path / "p.png"])
    one_line(capsys, rc, 2, r"output file and --plot are the same file .*p\.png: give two names")
    assert {p: p.read_bytes() for p in before} == before  # every input as it was
    assert not (tmp_path / "p.png").exists()


# =============================================================================== 2. hostile scenario names

def test_a_hostile_scenario_name_cannot_choose_where_results_go(ssp_dir, tmp_path, capsys, monkeypatch):
    fig07 = (ssp_dir / "resources" / "fig07.ssv").read_text()
    (ssp_dir / "resources" / "evil.ssv").write_text(fig07.replace('name="fig07"', 'name="../../x"'))
    out_dir = tmp_path / "deep" / "er" / "results"
    monkeypatch.chdir(tmp_path)
    rc = main(["simulate", ssp_dir, "--scenario", "../../x", "--monolithic", "--stop-time", "1",
               "--output-file", f"{out_dir}/{{scenario}}.csv"])
    assert rc == 0, capsys.readouterr().err
    assert sorted(p.name for p in out_dir.iterdir()) == ["_.._x.csv"]  # in the output directory, made safe
    assert not (tmp_path / "deep" / "x.csv").exists() and not (tmp_path / "x.csv").exists()


# =============================================================================== 3. two runs onto one output

def test_two_runs_onto_one_output_each_write_a_whole_file(tmp_path):
    from orchestrator.recording import CsvRecorder

    out = tmp_path / "r.csv"
    a = CsvRecorder(str(out), COLUMNS, flush_interval_s=0.0)
    b = CsvRecorder(str(out), COLUMNS, flush_interval_s=0.0)
    assert a.temporary_path != b.temporary_path  # each run its own temporary file
    rows_a = [tuple([k * 0.05] + [1.0] * (len(COLUMNS) - 1)) for k in range(50)]
    rows_b = [tuple([k * 0.05] + [2.0] * (len(COLUMNS) - 1)) for k in range(80)]
    for k in range(80):  # interleaved, as two processes would
        if k < 50:
            a.write(rows_a[k])
        b.write(rows_b[k])
    a.finish()
    first = out.read_text().splitlines()
    assert len(first) == 51 and all(line.endswith(",1.0") for line in first[1:])
    b.finish()
    second = out.read_text().splitlines()
    assert len(second) == 81 and all(line.endswith(",2.0") for line in second[1:])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.csv"]


@pytest.mark.slow
def test_two_processes_onto_one_output_both_succeed_with_whole_files(packed_ssp, tmp_path):
    out = tmp_path / "same.csv"
    runs = [subprocess.Popen([sys.executable, "-m", "orchestrator.cli", "simulate", str(packed_ssp), "--monolithic",
                              "--stop-time", "60", "--output-file", str(out), "--start-values", "plant.slope",
                              str(slope)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV)
            for slope in (0.3, 0.4)]
    results = [p.communicate(timeout=120) for p in runs]
    assert [p.returncode for p in runs] == [0, 0], results
    lines = out.read_text().splitlines()
    assert lines[0].split(",") == list(COLUMNS) and len(lines) == 1202
    assert all(len(line.split(",")) == len(COLUMNS) for line in lines[1:])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["same.csv"]


# =============================================================================== 4. writes that fail mid-run

def test_a_write_that_fails_mid_run_is_one_line_and_keeps_whole_rows(ssp_dir, tmp_path):
    out = tmp_path / "big.csv"
    limit = 60_000  # bytes: RLIMIT_FSIZE, the file-size limit (a full disk fails the same way)

    def limited():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    done = subprocess.run([sys.executable, "-m", "orchestrator.cli", "simulate", str(ssp_dir), "--monolithic",
                           "--stop-time", "100", "--output-file", str(out)], capture_output=True, text=True,
                          env=ENV, preexec_fn=limited, timeout=120)
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in done.stderr
    assert re.search(rf"cannot write the output file {re.escape(str(out))}: File too large \(\d+ rows up to "
                     rf"t=[\d.]+ s kept in {re.escape(str(out))}\.partial\)", lines[0]), lines[0]
    partial = Path(str(out) + ".partial")
    text = partial.read_text()
    assert text.endswith("\n") and 0 < len(text) <= limit
    rows = text.splitlines()
    assert rows[0].split(",") == list(COLUMNS) and len(rows) > 10
    assert all(len(r.split(",")) == len(COLUMNS) for r in rows[1:])  # whole rows only
    kept = int(re.search(r"\((\d+) rows", lines[0]).group(1))
    assert kept == len(rows) - 1
    assert not out.exists() and not list(tmp_path.glob("big.csv.*.partial"))


# =============================================================================== 5. SIGTERM, temporary files

def _wait_for_rows(directory: Path, pattern: str, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if any(p.read_text().count("\n") > 2 for p in directory.glob(pattern)):
            return
        time.sleep(0.1)
    raise AssertionError("the run wrote no rows")


@pytest.mark.slow
def test_sigterm_is_an_interrupt_keeping_the_rows_and_leaving_nothing_in_tmpdir(packed_ssp, tmp_path):
    scratch = tmp_path / "tmpdir"
    scratch.mkdir()
    out = tmp_path / "long.csv"
    run = subprocess.Popen([sys.executable, "-m", "orchestrator.cli", "simulate", str(packed_ssp), "--stop-time",
                            "5000", "--output-file", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                           text=True, env={**ENV, "TMPDIR": str(scratch)})  # the co-simulation: FMUs unzipped
    _wait_for_rows(tmp_path, "long.csv.*.partial")
    run.send_signal(signal.SIGTERM)
    _out, err = run.communicate(timeout=60)
    assert run.returncode == 143, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and re.fullmatch(r"auv-cosim simulate: terminated \(\d+ rows up to t=[\d.]+ s kept in "
                                            + re.escape(str(out)) + r"\.partial\)", lines[0]), err
    rows = Path(str(out) + ".partial").read_text().splitlines()
    assert all(len(r.split(",")) == len(COLUMNS) for r in rows[1:])
    assert list(scratch.iterdir()) == []  # no unzipped SSP or FMUs left behind


def test_ctrl_c_and_sigterm_during_start_up_print_no_traceback(packed_ssp, tmp_path):
    # at 0.5-0.7 s the signal lands in numba's import: before, CPython's finalisation then sometimes ended the
    # process by SIGINT (exit -2) after the CLI had reported the interrupt
    for sig, code, word, delay in ((signal.SIGINT, 130, "interrupted", 0.4), (signal.SIGTERM, 143, "terminated", 0.4),
                                   (signal.SIGINT, 130, "interrupted", 0.5), (signal.SIGINT, 130, "interrupted", 0.6),
                                   (signal.SIGINT, 130, "interrupted", 0.7)):
        run = subprocess.Popen([sys.executable, "-m", "orchestrator.cli", "simulate", str(packed_ssp),
                                "--monolithic", "--stop-time", "5000", "--output-file", str(tmp_path / "r.csv")],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV,
                               # SIGINT as in a terminal, also when the suite runs in the background (SIG_IGN)
                               preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
        time.sleep(delay)  # importing numpy, scipy, numba, the verbs
        run.send_signal(sig)
        _out, err = run.communicate(timeout=60)
        assert run.returncode == code and "Traceback" not in err, err
        assert len(err.strip().splitlines()) == 1 and word in err, err


@pytest.mark.slow
def test_a_cosimulated_sweep_leaves_nothing_in_tmpdir(packed_ssp, tmp_path):
    scratch = tmp_path / "tmpdir"
    scratch.mkdir()
    done = subprocess.run([sys.executable, "-m", "orchestrator.cli", "sweep", "--grid", "controller.R_c=10,30",
                           "--stop-time", "1", "--ssp", str(packed_ssp), "-o", str(tmp_path / "s.parquet"),
                           "--workers", "1", "--no-progress"], capture_output=True, text=True,
                          env={**ENV, "TMPDIR": str(scratch)}, timeout=300)
    assert done.returncode == 0 and "2 ok" in done.stdout, done.stdout + done.stderr
    assert list(scratch.iterdir()) == []  # before: the workers' unzipped FMUs and Dask's scratch space


# =============================================================================== 6. archives

def test_a_member_inflating_past_the_ratio_limit_is_refused(packed_ssp, tmp_path, capsys):
    bomb = rewrite(packed_ssp, tmp_path / "bomb.ssp", {"resources/fig07.ssv": b"\0" * (3 * 2**20)})
    rc = main(["simulate", bomb, "--monolithic", "--stop-time", "1", "--output-file", tmp_path / "r.csv"])
    one_line(capsys, rc, 2, r"bomb\.ssp: archive member 'resources/fig07\.ssv' inflates \d[\d,]* bytes to "
                            r"3,145,728 \(ratio over 200: a zip bomb\?\); refused")


def test_only_the_members_a_run_uses_are_extracted(packed_ssp, tmp_path):
    junk = rewrite(packed_ssp, tmp_path / "junk.ssp", extra=[("documentation/big.bin", os.urandom(2**20)),
                                                             ("resources/notes.txt", b"x")])
    directory = open_ssp(str(junk), str(tmp_path / "x"))
    extracted = sorted(str(p.relative_to(directory)) for p in Path(directory).rglob("*") if p.is_file())
    with zipfile.ZipFile(junk) as zf:
        names = zf.namelist()
    assert "documentation/big.bin" not in extracted and "resources/notes.txt" not in extracted
    assert SSD_NAME in extracted and "resources/plant.fmu" in extracted and "resources/fig07.ssv" in extracted
    assert len(extracted) < len(names)


@pytest.mark.parametrize("extra, message", [
    ([(SSD_NAME, b"<x/>")], r"archive member 'SystemStructure\.ssd' is listed twice; refused"),
    ([("../evil.txt", b"x")], r"archive member '\.\./evil\.txt' has a '\.\.' component that leaves the archive"),
    ([("/etc/evil.txt", b"x")], r"archive member '/etc/evil\.txt' has an absolute path"),
    ([("resources\\evil.txt", b"x")], r"has a backslash"),
], ids=["duplicate-ssd", "dotdot", "absolute", "backslash"])
def test_unsafe_or_duplicate_members_are_refused_by_simulate_info_and_validate(packed_ssp, tmp_path, capsys, extra,
                                                                              message):
    bad = rewrite(packed_ssp, tmp_path / "bad.ssp", extra=extra)
    for verb in (["simulate", bad, "--monolithic", "--output-file", tmp_path / "r.csv"], ["info", bad]):
        one_line(capsys, main(verb), 2, message)
    rc = main(["validate", bad])
    out = capsys.readouterr().out
    assert rc == 1 and re.search(message, out) and "No problems found" not in out, out


def test_a_component_source_outside_the_ssp_is_refused(ssp_dir, tmp_path, capsys):
    outside = tmp_path / "outside.fmu"
    shutil.copyfile(ssp_dir / "resources" / "plant.fmu", outside)
    ssd = ssp_dir / SSD_NAME
    ssd.write_text(ssd.read_text().replace('source="resources/plant.fmu"', 'source="../outside.fmu"'))
    rc = main(["simulate", ssp_dir, "--output-file", tmp_path / "r.csv"])
    one_line(capsys, rc, 2, r"component 'plant': source '\.\./outside\.fmu' points outside the SSP")


ENTITY = ('<?xml version="1.0"?>\n<!DOCTYPE x [<!ENTITY secret SYSTEM "file:///etc/hostname">]>\n')


def test_xml_with_a_doctype_or_external_entity_is_refused(packed_ssp, tmp_path, capsys):
    def with_entity(data: bytes) -> bytes:
        text = data.decode()
        return (ENTITY + text[text.index("?>") + 2:] if text.startswith("<?xml") else ENTITY + text).encode()

    bad = rewrite(packed_ssp, tmp_path / "xxe.ssp", {SSD_NAME: with_entity})
    rc = main(["simulate", bad, "--monolithic", "--output-file", tmp_path / "r.csv"])
    one_line(capsys, rc, 2, r"xxe\.ssp/SystemStructure\.ssd: system structure description has a DOCTYPE declaration; "
                            r"DTDs and entities are not allowed")
    ssv = tmp_path / "xxe.ssv"
    ssv.write_bytes(with_entity((REPO / "ssp" / "scenarios" / "fig07.ssv").read_bytes()))
    rc = main(["sweep", "--scenario", ssv, "--monolithic", "--serial", "-o", tmp_path / "s.parquet"])
    one_line(capsys, rc, 2, r"a DOCTYPE or entity declaration; DTDs and entities are not allowed")


def test_the_xml_parser_is_configured_explicitly():
    from orchestrator.archives import xml_parser

    parser = xml_parser()
    # lxml's options are not readable back; parse an internal entity: configured, it is left unresolved
    from lxml import etree

    root = etree.fromstring(b'<?xml version="1.0"?><!DOCTYPE r [<!ENTITY e "expanded">]><r>&e;</r>', parser)
    assert root.text is None and len(root) == 1  # the entity reference stays a node, not its text
    with open(REPO / "pyproject.toml") as fh:
        assert re.search(r'"lxml>=[\d.]+"', fh.read())  # the parser is a declared dependency


# =============================================================================== 7. FIFOs and devices

def test_fifos_and_devices_are_refused_without_hanging(packed_ssp, tmp_path, capsys):
    fifo = tmp_path / "pipe.ssp"
    os.mkfifo(fifo)
    started = time.monotonic()
    for argv, message in (
        (["simulate", fifo, "--monolithic"], r"pipe\.ssp: is not a regular file \(a FIFO, socket or device\)"),
        (["info", "/dev/zero"], r"/dev/zero: is not a regular file"),
        (["validate", "/dev/zero"], None),
        (["simulate", packed_ssp, "--monolithic", "--output-file", fifo], r"it exists and is not a regular file"),
        (["simulate", packed_ssp, "--monolithic", "--start-values", "plant.seabed_kind", "csv", "plant.csv_path", fifo],
         r"seabed csv file .*pipe\.ssp' does not exist"),  # (the native plant's words too: it is no file)
    ):
        rc = main(argv)
        if message is None:
            out = capsys.readouterr().out
            assert rc == 1 and "/dev/zero: is not a regular file" in out, out
        else:
            one_line(capsys, rc, 2, message)
    assert time.monotonic() - started < 60


# =============================================================================== 8. overflow, zero, empty

@pytest.mark.parametrize("options, message", [
    (["--stop-time", "1e308"], r"stop time 1e\+308 s in steps of 0\.05 s \(step size \(FixedStepAlgorithm "
                               r"baseStepSize of .*\)\) is inf steps; at most 1,000,000,000 communication steps are "
                               r"allowed"),
    (["--step-size", "1e-320"], r"stop time .* in steps of 9\.99989e-321 s \(step size\) is inf steps"),
    (["--output-interval", "1e308"], r"output interval 1e\+308 s is longer than the stop time"),
    (["--output-file", ""], r"--output-file '': give a file name"),
], ids=["stop-1e308", "step-1e-320", "interval-1e308", "empty-output"])
def test_overflowing_times_and_an_empty_output_are_refused(packed_ssp, tmp_path, capsys, options, message):
    rc = main(["simulate", packed_ssp, "--monolithic", *options])
    one_line(capsys, rc, 2, message)


@pytest.mark.parametrize("attribute, value, message", [
    ("stopTime", "0", r"stop time \(DefaultExperiment stopTime of .*SystemStructure\.ssd\) 0\.0 must be a finite "
                      r"number > 0 s"),
    ("baseStepSize", "5e-324", r"in steps of 4\.94066e-324 s \(step size \(FixedStepAlgorithm baseStepSize of"),
])
def test_ssd_experiment_values_are_taken_as_given_and_checked(packed_ssp, tmp_path, capsys, attribute, value, message):
    def change(data: bytes) -> bytes:
        return re.sub(rf'{attribute}="[^"]*"'.encode(), f'{attribute}="{value}"'.encode(), data)

    bad = rewrite(packed_ssp, tmp_path / "exp.ssp", {SSD_NAME: change})
    assert f'{attribute}="{value}"'.encode() in zipfile.ZipFile(bad).read(SSD_NAME)
    rc = main(["simulate", bad, "--monolithic", "--output-file", tmp_path / "r.csv"])
    one_line(capsys, rc, 2, message, r"exp\.ssp/")  # naming the user's archive, not the extraction


# =============================================================================== 9. integers beyond 32 bits

def test_integers_outside_the_fmi_range_are_refused_on_every_path(packed_ssp, tmp_path, capsys):
    from auv_cosim.parameters import make_plant

    for mode in (["--monolithic"], []):  # before: the co-simulation ran the seed 4294967303 - 2**32 = 7
        rc = main(["simulate", packed_ssp, *mode, "--stop-time", "1", "--output-file", tmp_path / "r.csv",
                   "--start-values", "plant.seed", "4294967303"])
        one_line(capsys, rc, 2, r"plant\.seed='4294967303' is outside the FMI Integer range \[-2147483648, "
                                r"2147483647\]")
    with pytest.raises(ValueError, match=r"seed=4294967303 is outside the FMI Integer range"):
        make_plant({"seed": 4294967303})


# =============================================================================== 10. a divergence is exit 4

@pytest.mark.slow
def test_a_cosimulated_divergence_exits_4_naming_the_signal_as_in_process(packed_ssp, tmp_path, capsys):
    messages = []
    for mode in (["--monolithic"], []):
        rc = main(["simulate", packed_ssp, *mode, "--stop-time", "1", "--output-file", tmp_path / "r.csv",
                   "--start-values", "plant.I_yy", "1e-9"])
        messages.append(one_line(capsys, rc, 4, r"divergence: plant\.x_c = nan at t=0\.1 s"))
    assert messages[0] == messages[1]  # the same line from both


# =============================================================================== 11. tracebacks outside simulate

def _broken_fmu_cases(packed_ssp, tmp_path):
    import io

    plant = zipfile.ZipFile(packed_ssp).read("resources/plant.fmu")

    def fmu_with(md: bytes) -> bytes:
        out = io.BytesIO()
        with zipfile.ZipFile(io.BytesIO(plant)) as src, zipfile.ZipFile(out, "w") as dst:
            for item in src.infolist():
                dst.writestr(item, md if item.filename == "modelDescription.xml" else src.read(item.filename))
        return out.getvalue()

    return {
        "missing": rewrite(packed_ssp, tmp_path / "missing.ssp", drop=("resources/plant.fmu",)),
        "corrupt": rewrite(packed_ssp, tmp_path / "corrupt.ssp", {"resources/plant.fmu": plant[:3000]}),
        "bad-md": rewrite(packed_ssp, tmp_path / "badmd.ssp", {"resources/plant.fmu": fmu_with(b"<fmiModel")}),
    }


def test_info_and_validate_on_missing_corrupt_or_bad_fmus_are_one_line(packed_ssp, tmp_path, capsys):
    cases = _broken_fmu_cases(packed_ssp, tmp_path)
    expected = {"missing": r"missing\.ssp/SystemStructure\.ssd: component 'plant': FMU resources/plant\.fmu does not "
                           r"exist in the SSP",
                "corrupt": r"corrupt\.ssp/resources/plant\.fmu: not an FMU \(zip\) archive",
                "bad-md": r"badmd\.ssp/resources/plant\.fmu/modelDescription\.xml: FMU model description is not "
                          r"well-formed XML"}
    for name, path in cases.items():
        one_line(capsys, main(["info", path]), 2, expected[name])
        rc = main(["validate", path])
        out = capsys.readouterr()
        assert rc == 1 and "Traceback" not in out.err and "problem(s) found" in out.out, out
        one_line(capsys, main(["simulate", path, "--output-file", tmp_path / "r.csv"]), 2, "plant")


def test_design_output_onto_a_directory_or_an_unwritable_place(tmp_path, capsys):
    (tmp_path / "adir").mkdir()
    one_line(capsys, main(["design", "-o", tmp_path / "adir"]), 2, r"--output .*adir: is a directory")
    one_line(capsys, main(["design", "-o", "/proc/version"]), 2, r"--output /proc/version: cannot write it")


@pytest.mark.parametrize("options, message", [
    (["--monte-carlo", "2", "--uniform", "plant.slope=0.1,0.2", "--seed", "-1"], r"--seed -1: must be an integer"),
    (["--monte-carlo", "2", "--uniform", "plant.slope=-inf,inf"], r"both numbers must be finite"),
    (["--monte-carlo", "2", "--integers", "plant.seed=0,inf"], r"both numbers must be finite"),
    (["--scheduler", "nonsense://x:-1", "--grid", "plant.slope=0.3"], r"--scheduler 'nonsense://x:-1': cannot "
                                                                        r"connect"),
], ids=["seed", "uniform-inf", "integers-inf", "scheduler"])
def test_sweep_bad_options_are_one_line(packed_ssp, tmp_path, capsys, options, message):
    rc = main(["sweep", "--ssp", packed_ssp, "--stop-time", "1", "-o", tmp_path / "s.parquet", "--no-progress",
               *options])
    one_line(capsys, rc, 2, message)
    assert not (tmp_path / "s.parquet").exists()


def test_report_output_onto_a_file_and_build_output_dir_problems(tmp_path, capsys):
    existing = tmp_path / "file.md"
    existing.write_text("mine")
    one_line(capsys, main(["report", "--output", existing, "--only", "fig07"]), 2,
             r"--output .*file\.md: exists and is not a directory")
    assert existing.read_text() == "mine"
    one_line(capsys, main(["build", "--output-dir", existing]), 2, r"exists and is not a directory")
    one_line(capsys, main(["build", "--output-dir", "/proc/1/nonexistent"]), 2, r"cannot create it")
    collides = tmp_path / "out"
    collides.mkdir()
    (collides / "fmus").write_text("a file where the build writes a directory")
    one_line(capsys, main(["build", "--output-dir", collides]), 2, r"fmus is a file where the build writes a "
                                                                   r"directory")
    (collides / "fmus").unlink()
    (collides / "system.ssp").mkdir()
    one_line(capsys, main(["build", "--output-dir", collides]), 2, r"system\.ssp is a directory where the build "
                                                                   r"writes a file")


# =============================================================================== 12. sweeps and reports check first

@pytest.mark.parametrize("options, message", [
    (["--grid", "plant.u0=nan"], r"plant\.u0='nan' is not a finite number"),
    (["--stop-time", "inf"], r"--stop-time inf must be a finite number > 0 s"),
    (["--stop-time", "1", "--step", "0.3"], r"--stop-time 1 s is not a whole number of communication steps of 0\.3 s"),
    (["--step", "5e-324"], r"--stop-time 100 s in steps of 4\.94066e-324 s \(--step\) is inf steps"),
], ids=["grid-nan", "stop-inf", "not-whole", "step-5e-324"])
def test_sweep_refuses_what_simulate_refuses_before_any_run(tmp_path, capsys, options, message):
    rc = main(["sweep", "--monolithic", "--serial", "-o", tmp_path / "s.parquet", "--no-progress", *options])
    one_line(capsys, rc, 2, message)
    assert not (tmp_path / "s.parquet").exists()  # before: exit 0 and failed rows that count as done


@pytest.mark.parametrize("options, message", [
    (["--stop-time", "1", "--step", "0.3"], r"not a whole number of communication steps"),
    (["--step", "5e-324"], r"is inf steps"),
], ids=["not-whole", "step-5e-324"])
def test_report_refuses_what_simulate_refuses_before_any_run(tmp_path, capsys, options, message):
    rc = main(["report", "--output", tmp_path / "report", "--only", "fig07", *options])
    one_line(capsys, rc, 2, message)
    assert not (tmp_path / "report" / "index.md").exists()


# =============================================================================== 13. messages

def test_solver_failures_name_the_parameters_with_no_warning_lines(packed_ssp, tmp_path, capsys):
    rc = main(["simulate", packed_ssp, "--monolithic", "--output-file", tmp_path / "r.csv", "--start-values",
               "u0", "1e300"])
    line = one_line(capsys, rc, 2, r"\(design parameters u0=1e\+300, R_c=30, R_o=0\.1, A_d=-0\.1, G_d=5, "
                                   r"hydro_scale=1\)")
    assert "RuntimeWarning" not in line
    # a step too long for the estimator's sampled filter: the message names the step
    rc = main(["simulate", packed_ssp, "--monolithic", "--stop-time", "100", "--step-size", "50", "--output-file",
               tmp_path / "r.csv", "--start-values", "plant.internal_step", "50"])
    one_line(capsys, rc, 2, r"no sampled Kalman filter for the communication step h=50 s")


def test_errors_inside_an_archive_name_the_users_archive(packed_ssp, tmp_path, capsys):
    bad = rewrite(packed_ssp, tmp_path / "mine.ssp", {"resources/fig08.ssv": b"<not-xml"})
    rc = main(["simulate", bad, "--scenario", "fig08", "--monolithic", "--output-file", tmp_path / "r.csv"])
    line = one_line(capsys, rc, 2, rf"{re.escape(str(bad))}/resources/fig08\.ssv")
    assert "auv_cosim_" not in line  # not the deleted temporary extraction


# =============================================================================== 14. scale

def test_a_csv_floor_step_costs_the_same_for_1e5_points_as_for_1e3(tmp_path):
    from auv_cosim.parameters import make_plant

    def per_step(points: int) -> float:
        x = np.linspace(0.0, 20_000.0, points)
        path = tmp_path / f"floor{points}.csv"
        path.write_text("x,z\n" + "\n".join(f"{a!r},{0.5 * a + math.sin(a / 50.0)!r}" for a in x.tolist()) + "\n")
        plant = make_plant({"seabed_kind": "csv", "csv_path": str(path)})
        plant.step(0.05, 0.0, 5.4)
        best = math.inf
        for _ in range(3):
            started = time.perf_counter()
            for _ in range(100):
                plant.step(0.05, 0.0, 5.4)
            best = min(best, (time.perf_counter() - started) / 100)
        return best

    small, large = per_step(1_000), per_step(100_000)
    assert large < 3.0 * small + 1e-4, (small, large)  # before: O(N), 0.2 s a step for 1e5 points


def test_kept_rows_of_a_long_run_are_decimated_to_the_bound(packed_ssp, tmp_path):
    result = run_ssp(str(packed_ssp), stop_time=500.0, monolithic=True, output_file=str(tmp_path / "r.csv"),
                     keep_results=True, max_kept_rows=500)
    t = result["time"]
    assert 250 <= len(t) <= 501 and t[0] == 0.0 and t[-1] == 500.0  # the whole span, first and last rows
    assert np.all(np.diff(t) > 0.0)
    steps = np.diff(t[:-1])
    assert np.allclose(steps, steps[0])  # uniform: every 2**j-th row
    assert result.summary.rows == 10_001  # the summary still covers every row
    full = (tmp_path / "r.csv").read_text().count("\n")
    assert full == 10_002  # and the CSV has every row


def test_plot_of_a_long_run_keeps_a_bounded_number_of_rows(packed_ssp, tmp_path, monkeypatch):
    import orchestrator.commands.simulate as simulate
    import orchestrator.master as master

    captured = {}
    real = master.run_ssp

    def spy(*args, **kwargs):
        captured.update(kwargs)
        return real(*args, **kwargs)

    monkeypatch.setattr(master, "run_ssp", spy)
    rc = main(["simulate", packed_ssp, "--monolithic", "--stop-time", "20", "--output-file", tmp_path / "r.csv",
               "--plot", tmp_path / "p.png"])
    assert rc == 0 and (tmp_path / "p.png").stat().st_size > 10_000
    # before: every row of the run preallocated for the plot (a long run died with a 33 GB MemoryError)
    assert captured["keep_results"] and captured["max_kept_rows"] == simulate.PLOT_ROWS == 20_000


# =============================================================================== more bad input of our own

def _ssp_with_ssd(packed_ssp, tmp_path, name, transform):
    return rewrite(packed_ssp, tmp_path / name, {SSD_NAME: lambda data: transform(data.decode()).encode()})


OWN_CASES = [
    # (id, argv builder(packed_ssp, tmp_path) -> argv, fragment of the one line)
    ("plot-empty", lambda s, t: ["simulate", s, "--monolithic", "--plot", ""], r"--plot '': give a file name"),
    ("output-directory", lambda s, t: ["simulate", s, "--monolithic", "--output-file", t], r"is a directory"),
    ("output-dev-null", lambda s, t: ["simulate", s, "--monolithic", "--output-file", "/dev/null"],
     r"it exists and is not a regular file"),
    ("seed-1e10", lambda s, t: ["simulate", s, "--monolithic", "--start-values", "plant.seed", "1e10"],
     r"outside the FMI Integer range"),
    ("seed-below", lambda s, t: ["simulate", s, "--monolithic", "--start-values", "plant.seed", "-2147483649"],
     r"outside the FMI Integer range"),
    ("feedback-2**32", lambda s, t: ["simulate", s, "--monolithic", "--start-values", "controller.output_feedback",
                                     "4294967296"], r"controller\.output_feedback='4294967296' is outside"),
    ("stop-nan", lambda s, t: ["simulate", s, "--monolithic", "--stop-time", "nan"], r"stop time nan must be"),
    ("stop-negative", lambda s, t: ["simulate", s, "--monolithic", "--stop-time", "-5"], r"stop time -5\.0 must be"),
    ("step-inf", lambda s, t: ["simulate", s, "--monolithic", "--step-size", "inf"], r"step size inf must be"),
    ("interval-zero", lambda s, t: ["simulate", s, "--monolithic", "--output-interval", "0"],
     r"output interval 0\.0 must be a finite number > 0 s"),
    ("interval-nan", lambda s, t: ["simulate", s, "--monolithic", "--output-interval", "nan"],
     r"output interval nan must be"),
    ("interval-longer", lambda s, t: ["simulate", s, "--monolithic", "--stop-time", "1", "--output-interval", "2"],
     r"output interval 2 s is longer than the stop time 1 s"),
    ("too-many-steps", lambda s, t: ["simulate", s, "--monolithic", "--stop-time", "1e8", "--step-size", "0.05"],
     r"is 2e\+09 steps; at most 1,000,000,000"),
    ("replace-dev-zero", lambda s, t: ["simulate", s, "--replace", "controller=/dev/zero"], r"no such FMU file"),
    ("ssd-stop-nan", lambda s, t: ["simulate", _ssp_with_ssd(s, t, "n.ssp", lambda x: re.sub(
        r'stopTime="[^"]*"', 'stopTime="nan"', x)), "--monolithic"], r"attribute 'stopTime': 'nan' is not a valid "
                                                                    r"value of the atomic type 'xs:double'"),
    ("ssd-stop-overflow", lambda s, t: ["simulate", _ssp_with_ssd(s, t, "o.ssp", lambda x: re.sub(
        r'stopTime="[^"]*"', 'stopTime="1e400"', x)), "--monolithic"], r"stopTime of .*inf must be"),
    ("ssd-step-negative", lambda s, t: ["simulate", _ssp_with_ssd(s, t, "m.ssp", lambda x: re.sub(
        r'baseStepSize="[^"]*"', 'baseStepSize="-0.05"', x)), "--monolithic"],
     r"baseStepSize of .*-0\.05 must be a finite number > 0"),
    ("ssd-source-absolute", lambda s, t: ["simulate", _ssp_with_ssd(s, t, "a.ssp", lambda x: x.replace(
        'source="resources/plant.fmu"', 'source="/etc/plant.fmu"')), "--monolithic"], r"points outside the SSP"),
    ("ssd-binding-outside", lambda s, t: ["simulate", _ssp_with_ssd(s, t, "b.ssp", lambda x: x.replace(
        'source="resources/plant.ssv"', 'source="../../plant.ssv"')), "--monolithic"],
     r"ParameterBinding source '\.\./\.\./plant\.ssv' points outside the SSP"),
    ("ssd-entity-bomb", lambda s, t: ["info", _ssp_with_ssd(s, t, "e.ssp", lambda x: '<?xml version="1.0"?>'
                                      '<!DOCTYPE a [<!ENTITY a "aaaaaaaaaa"><!ENTITY b "&a;&a;&a;&a;&a;&a;">]>'
                                      + x[x.index("?>") + 2:])], r"has a DOCTYPE declaration"),
    ("ssp-drive-member", lambda s, t: ["info", rewrite(s, t / "z.ssp", extra=[("C:/evil.txt", b"x")])],
     r"archive member 'C:/evil\.txt' has an absolute path"),
    ("ssp-empty-file", lambda s, t: ["simulate", (t / "empty.ssp", (t / "empty.ssp").write_bytes(b""))[0],
                                     "--monolithic"], r"empty\.ssp: not an SSP \(zip\) archive"),
    ("ssp-directory-no-ssd", lambda s, t: ["info", t], r"directory has no SystemStructure\.ssd"),
    ("info-dev-null", lambda s, t: ["info", "/dev/null"], r"/dev/null: is not a regular file"),
    ("design-dev-zero", lambda s, t: ["design", "-o", "/dev/zero"], r"exists and is not a regular file"),
    ("sweep-integers-2**32", lambda s, t: ["sweep", "--monolithic", "--serial", "--monte-carlo", "2", "--integers",
                                           "plant.seed=0,4294967296", "-o", t / "s.parquet"],
     r"the bounds must be in the FMI Integer range"),
    ("sweep-grid-seed-2**32", lambda s, t: ["sweep", "--monolithic", "--serial", "--grid", "plant.seed=4294967296",
                                            "-o", t / "s.parquet"],
     r"seed='?4294967296'? (is outside the FMI Integer range|is not a valid int)"),
    ("sweep-seed-2**63", lambda s, t: ["sweep", "--monolithic", "--serial", "--monte-carlo", "2", "--uniform",
                                       "plant.slope=0.1,0.2", "--seed", str(2**63), "-o", t / "s.parquet"],
     r"--seed 9223372036854775808: must be an integer in \[0, 2\*\*63\)"),
    ("sweep-normal-inf", lambda s, t: ["sweep", "--monolithic", "--serial", "--monte-carlo", "2", "--normal",
                                       "plant.slope=0,inf", "-o", t / "s.parquet"], r"both numbers must be finite"),
    ("sweep-grid-inf", lambda s, t: ["sweep", "--monolithic", "--serial", "--grid", "controller.R_c=inf",
                                     "-o", t / "s.parquet"], r"controller\.R_c='inf' is not a finite number"),
    ("sweep-scenario-fifo", lambda s, t: ["sweep", "--monolithic", "--serial", "--scenario",
                                          (t / "f.ssv", os.mkfifo(t / "f.ssv"))[0], "-o", t / "s.parquet"],
     r"is not a regular file"),
    ("report-output-proc", lambda s, t: ["report", "--output", "/proc/version", "--only", "fig07"],
     r"exists and is not a directory"),
    ("report-stop-nan", lambda s, t: ["report", "--output", t / "r", "--stop-time", "nan"], r"--stop-time nan"),
    ("report-step-longer", lambda s, t: ["report", "--output", t / "r", "--stop-time", "1", "--step", "2"],
     r"--step"),
    ("build-output-proc", lambda s, t: ["build", "--output-dir", "/proc/version"], r"exists and is not a directory"),
    ("validate-fifo-fmu", lambda s, t: ["validate", (t / "p.fmu", os.mkfifo(t / "p.fmu"))[0]], None),
]


@pytest.mark.parametrize("case_id, argv, fragment", OWN_CASES, ids=[c[0] for c in OWN_CASES])
def test_more_bad_input_is_one_line_and_exit_2(packed_ssp, tmp_path, capsys, monkeypatch, case_id, argv, fragment):
    monkeypatch.chdir(tmp_path)
    rc = main(argv(packed_ssp, tmp_path))
    if fragment is None:  # validate reports problems on stdout, exit 1
        out = capsys.readouterr()
        assert rc == 1 and "is not a regular file" in out.out and "Traceback" not in out.err, out
        return
    one_line(capsys, rc, 2, fragment)
    assert not list(tmp_path.glob("**/*.partial")) and not (tmp_path / "build").exists()
