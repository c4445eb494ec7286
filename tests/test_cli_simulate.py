"""The simulate, scenarios, info and validate verbs: output, and one clear line with a non-zero exit on bad input."""

from __future__ import annotations

import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from orchestrator.cli import main as _main
from orchestrator.master import COLUMNS
from orchestrator.ssp_files import SSD_NAME

REPO = Path(__file__).resolve().parent.parent


def main(argv) -> int:
    """The CLI's exit code, whether it returns it or argparse exits with it."""
    try:
        return _main(argv)
    except SystemExit as exc:
        return exc.code


def _one_line_error(capsys, rc: int, expected: str) -> str:
    captured = capsys.readouterr()
    assert rc != 0
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1, captured.err
    assert "Traceback" not in captured.err
    assert expected in lines[0], lines[0]
    return lines[0]


def _rewrite_ssd(src: Path, dst: Path, transform) -> Path:
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == SSD_NAME:
                data = transform(data.decode()).encode()
            zout.writestr(item, data)
    return dst


def test_simulate_writes_the_csv_and_prints_the_summary(packed_ssp, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rc = main(["simulate", str(packed_ssp), "--stop-time", "2", "--monolithic", "--plot", "plots/run.png"])
    out = capsys.readouterr().out
    assert rc == 0
    assert "scenario fig07: 2 s in steps of 0.05 s (40 steps)" in out
    assert "max |altitude error|" in out and "RMS" in out and "final" in out and "max |beta|" in out
    assert "wall time" in out
    csv_path = tmp_path / "build" / "results" / "fig07.csv"  # default output file
    lines = csv_path.read_text().splitlines()
    assert lines[0].split(",") == list(COLUMNS) and len(lines) == 42
    for column in ("x_c", "z_c", "floor_z", "altitude", "altitude_error", "beta", "nu", "u", "w", "q", "theta",
                   "f", "w_hat", "q_hat", "theta_hat", "k_hat", "f_hat"):
        assert column in COLUMNS
    png = (tmp_path / "plots" / "run.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20000
    assert not list((tmp_path / "plots").glob("*.tmp"))


@pytest.mark.slow
def test_simulate_cosimulation_with_scenario_and_start_values(packed_ssp, tmp_path, capsys):
    out = tmp_path / "fig08.csv"
    rc = main(["simulate", str(packed_ssp), "--scenario", "fig08", "--stop-time", "1", "--output-interval", "0.5",
               "--start-values", "plant.slope", "0.3", "controller.R_c", "10", "--output-file", str(out)])
    assert rc == 0, capsys.readouterr().err
    assert "scenario fig08" in capsys.readouterr().out
    assert [line.split(",")[0] for line in out.read_text().splitlines()] == ["time", "0", "0.5", "1"]


BAD_INPUTS = [
    (["--stop-time", "0"], "stop time 0.0 must be a finite number > 0"),
    (["--stop-time", "-5"], "stop time -5.0 must be a finite number > 0"),
    (["--stop-time", "abc"], "argument --stop-time: invalid float value: 'abc'"),
    (["--scenario", "nope"], "unknown scenario 'nope'; known scenarios:"),
    (["--start-values", "plant.slop", "0.3"], "plant has no parameter 'slop'"),
    (["--start-values", "plant.slope", "steep"], "plant.slope='steep' is not a finite number"),
    (["--start-values", "plant.slope"], "--start-values takes NAME VALUE pairs"),
    (["--plot", "x.bmp"], "unknown image format 'bmp'"),
]


@pytest.mark.parametrize("extra, expected", BAD_INPUTS)
def test_bad_simulate_input_is_one_line_and_leaves_no_file(packed_ssp, tmp_path, capsys, extra, expected):
    out = tmp_path / "out" / "r.csv"
    rc = main(["simulate", str(packed_ssp), "--monolithic", "--output-file", str(out)] + extra)
    _one_line_error(capsys, rc, expected)
    assert not (tmp_path / "out").exists() or not list((tmp_path / "out").iterdir())


def test_missing_corrupt_and_schema_invalid_ssp(packed_ssp, tmp_path, capsys):
    rc = main(["simulate", str(tmp_path / "missing.ssp")])
    _one_line_error(capsys, rc, "missing.ssp: no such SSP file")
    (tmp_path / "corrupt.ssp").write_bytes(packed_ssp.read_bytes()[:5000])  # truncated download
    rc = main(["simulate", str(tmp_path / "corrupt.ssp")])
    _one_line_error(capsys, rc, "corrupt.ssp: not an SSP (zip) archive")
    bad = _rewrite_ssd(packed_ssp, tmp_path / "schema.ssp", lambda t: t.replace('version="1.0" name=', 'name=', 1))
    rc = main(["simulate", str(bad), "--output-file", str(tmp_path / "o.csv")])
    _one_line_error(capsys, rc, "fails the SSP 1.0 schema")
    assert not (tmp_path / "o.csv").exists()


@pytest.mark.slow
def test_connection_to_a_variable_the_fmu_does_not_have(packed_ssp, tmp_path, capsys):
    def rename(text):  # a connector declared in the SSD but absent from plant.fmu
        return (text.replace('<ssd:Connector name="u" kind="output">', '<ssd:Connector name="speed" kind="output">')
                .replace('startConnector="u"', 'startConnector="speed"'))

    bad = _rewrite_ssd(packed_ssp, tmp_path / "conn.ssp", rename)
    rc = main(["simulate", str(bad), "--output-file", str(tmp_path / "o.csv")])
    _one_line_error(capsys, rc, "connection plant.speed -> controller.u: resources/plant.fmu has no variable 'speed'")
    assert not (tmp_path / "o.csv").exists()
    rc = main(["validate", str(bad)])
    out = capsys.readouterr().out
    assert rc == 1 and "has no variable 'speed'" in out


def test_scenarios_lists_names_with_descriptions(packed_ssp, capsys):
    assert main(["scenarios", str(packed_ssp)]) == 0
    lines = capsys.readouterr().out.splitlines()
    fig07 = [line for line in lines if line.startswith("fig07 ")][0]
    assert "Figure 7: inclined line" in fig07 and fig07.endswith("(default)")
    assert len(lines) == len(list((REPO / "ssp" / "scenarios").glob("*.ssv")))
    assert main(["scenarios", str(REPO / "ssp")]) == 0
    assert len(capsys.readouterr().out.splitlines()) == len(lines)


def test_info_shows_components_connections_and_scenarios(packed_ssp, capsys):
    assert main(["info", str(packed_ssp)]) == 0
    out = capsys.readouterr().out
    assert "3 components, 13 connections" in out
    assert "controller.beta -> plant.beta" in out
    assert "plant       resources/plant.fmu" in out and "parameters" in out
    assert "bound by the SSD: fig07" in out


@pytest.mark.slow
def test_validate_passes_the_built_files_and_fails_a_broken_dir(packed_ssp, built_fmus, tmp_path, capsys):
    build = tmp_path / "build"
    build.mkdir()
    for path in built_fmus.values():
        (build / Path(path).name).write_bytes(Path(path).read_bytes())
    (build / "system.ssp").write_bytes(packed_ssp.read_bytes())
    assert main(["validate", str(build)]) == 0
    assert capsys.readouterr().out.strip() == "No problems found."
    (build / "plant.fmu").write_bytes(b"broken")
    assert main(["validate", str(build)]) == 1
    out = capsys.readouterr().out
    assert "plant.fmu" in out and "problem(s) found" in out
    empty = tmp_path / "empty"
    empty.mkdir()
    _one_line_error(capsys, main(["validate", str(empty)]), "no .fmu or .ssp files to validate")


def test_entry_point_reports_one_line_without_traceback(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "orchestrator.cli", "simulate", str(tmp_path / "none.ssp")],
                          capture_output=True, text=True, cwd=tmp_path, env={**os.environ, "PYTHONPATH": str(REPO)})
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        f"auv-cosim simulate: error: {tmp_path / 'none.ssp'}: no such SSP file (build it with `auv-cosim build`)"]


def test_ctrl_c_exits_130_and_keeps_the_rows_in_a_partial_file(packed_ssp, tmp_path):
    import signal
    import time

    out = tmp_path / "long.csv"
    partial = Path(str(out) + ".partial")
    proc = subprocess.Popen([sys.executable, "-m", "orchestrator.cli", "simulate", str(packed_ssp), "--monolithic",
                             "--stop-time", "5000", "--output-file", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path,
                            env={**os.environ, "PYTHONPATH": str(REPO)},
                            # Ctrl-C as in a terminal, also when the suite runs in the background (where the
                            # shell starts it, and so this child, with SIGINT ignored)
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.monotonic() + 60

    def streamed_rows() -> int:  # the run streams into a temporary <out>.<random>.partial of its own
        return max([p.read_text().count("\n") for p in tmp_path.glob("long.csv.*.partial")] or [0])

    while streamed_rows() <= 2 and time.monotonic() < deadline:
        time.sleep(0.1)  # the recorder flushes once a second
    proc.send_signal(signal.SIGINT)
    _stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("auv-cosim simulate: interrupted (") and "kept in" in lines[0]
    assert not out.exists() and not list(tmp_path.glob("long.csv.*.partial"))  # renamed to long.csv.partial
    rows = partial.read_text().splitlines()
    assert rows[0].split(",") == list(COLUMNS) and len(rows) > 2
    assert all(len(r.split(",")) == len(COLUMNS) for r in rows[1:])  # every row complete
    assert float(rows[-1].split(",")[0]) < 5000.0
