"""What a new user meets first: --version, usage, help texts, parameter discovery, the summary, the plot, progress."""

import json
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from orchestrator.cli import COMMANDS, build_parser, main as _main, plain_text

REPO = Path(__file__).resolve().parent.parent


def main(argv) -> int:
    try:
        return _main([str(a) for a in argv])
    except SystemExit as exc:
        return exc.code


def test_version_and_a_bare_command_print_what_fmpy_prints(capsys):
    from importlib.metadata import version

    assert main(["--version"]) == 0
    assert capsys.readouterr().out == f"auv-cosim {version('auv-cosim')}\n"
    assert main([]) == 2  # as `fmpy` without arguments: usage on stderr, exit 2
    err = capsys.readouterr().err
    assert err.startswith("usage: auv-cosim [-h] [--version] COMMAND ...")
    assert all(re.search(rf"^    {verb}\b", err, re.MULTILINE) for verb in COMMANDS)


def test_help_texts_have_no_restructuredtext_markup():
    parser = build_parser()
    texts = [parser.format_help()]
    subparsers = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    texts += [sub.format_help() for sub in subparsers.choices.values()]
    assert len(texts) == len(COMMANDS) + 1
    for text in texts:
        assert "``" not in text and not re.search(r":(func|class|mod|data|meth):`", text), text[:300]
        assert not re.search(r"\w::$", text, re.MULTILINE)
    assert plain_text("``auv-cosim build``, :func:`orchestrator.master.run_ssp` and\nExamples::") == \
        "auv-cosim build, orchestrator.master.run_ssp and\nExamples:"


def test_a_verb_imports_only_its_own_module():
    code = ("import sys; from orchestrator.cli import build_parser; build_parser(['simulate', 'x.ssp']); "
            "print(sorted(m for m in sys.modules if m.startswith('orchestrator.commands.')), "
            "'orchestrator.report' in sys.modules, 'numba' in sys.modules, 'matplotlib' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "['orchestrator.commands.simulate'] False False False"


def test_info_parameters_lists_every_parameter_with_unit_and_description(packed_ssp, capsys):
    from auv_cosim.parameters import SCHEMAS

    assert main(["info", packed_ssp, "--parameters"]) == 0
    out = capsys.readouterr().out
    for component, schema in SCHEMAS.items():
        assert f"Parameters of {component} ({len(schema)}; set as {component}.<name>):" in out
    line = next(line for line in out.splitlines() if re.match(r"\s+slope\s", line))
    assert re.match(r"\s+slope\s+Real\s+\S+\s+0\.5\s+rad\s+\S", line), line  # default, fig07's bound 0.5, unit
    assert "A bare name sets every component that has it: --start-values u0 3 sets plant, estimator, controller" in out

    assert main(["info", packed_ssp, "--parameters", "--json"]) == 0
    document = json.loads(capsys.readouterr().out)
    components = {c["name"]: {p["name"]: p for p in c["parameters"]} for c in document["components"]}
    for component, schema in SCHEMAS.items():
        assert list(components[component]) == [name for name, *_ in schema]
        for name, typ, default, unit, description in schema:
            p = components[component][name]
            assert p["unit"] == ((unit or "1") if typ is float else "")  # FMI 2.0 has units on Reals only
            assert p["description"] == description
            if typ is float:
                assert p["default"] == pytest.approx(default, rel=1e-15)
    assert components["controller"]["u0"]["bound"] == 2.0 and components["plant"]["slope"]["bound"] == 0.5
    assert document["default_scenario"] == "fig07" and len(document["scenarios"]) == len(
        list((REPO / "ssp" / "scenarios").glob("*.ssv")))


def test_simulate_prints_loading_and_stepping_apart_and_beta_in_degrees(packed_ssp, tmp_path, capsys):
    rc = main(["simulate", packed_ssp, "--stop-time", "2", "--output-file", tmp_path / "r.csv"])
    out = capsys.readouterr().out.splitlines()
    assert rc == 0
    match = re.fullmatch(r"scenario fig07: 2 s in steps of 0\.05 s \(40 steps\): loading ([\d.]+ m?s), stepping "
                         r"([\d.]+ m?s) \(wall time ([\d.]+ m?s)\)", out[0])
    assert match, out[0]

    def seconds(text: str) -> float:  # "1.23 s" or "4.1 ms" (below 0.1 s)
        value, unit = text.split()
        return float(value) * (1e-3 if unit == "ms" else 1.0)

    loading, stepping, wall = map(seconds, match.groups())
    assert loading > 0 and stepping > 0 and loading + stepping <= wall + 0.011
    beta = np.loadtxt(tmp_path / "r.csv", delimiter=",", skiprows=1, usecols=7)
    assert out[2] == f"max |beta| {math.degrees(np.max(np.abs(beta))):.2f} deg"


def test_the_plot_has_the_caption_degrees_the_band_and_the_beta_limit(packed_ssp):
    from orchestrator.master import run_ssp

    run = run_ssp(str(packed_ssp), scenario="fig25", stop_time=10.0, monolithic=True, progress=False)
    assert run.description.startswith("Figure 25: inclined line") and run.beta_max == pytest.approx(
        math.radians(10.0))
    figure = run.plot()
    assert figure._suptitle.get_text().startswith("fig25: Figure 25: inclined line")
    axes = figure.axes
    beta_axis = axes[7]
    assert beta_axis.get_ylabel() == "beta [deg]"
    (beta_line, *limits) = beta_axis.get_lines()
    np.testing.assert_allclose(beta_line.get_ydata(), np.degrees(run["beta"]))
    assert sorted(line.get_ydata()[0] for line in limits) == pytest.approx([-10.0, 10.0])
    band = [line.get_ydata()[0] for line in axes[1].get_lines()[2:]]
    assert sorted(band) == [-0.5, 0.5]  # auv_cosim.metrics.DEFAULT_BAND
    assert "limit ±10 deg" in [t.get_text() for t in beta_axis.get_legend().get_texts()]


def test_report_shows_scenarios_done_out_of_all(capsys):
    from auv_cosim.scenarios import load_scenarios
    from orchestrator.report import run_matrix

    scenarios = {n: sv for n, sv in load_scenarios().items() if n in ("fig03", "fig07")}
    outcomes = run_matrix(scenarios, stop_time=1.0, workers=1, progress=True)
    assert list(outcomes) == ["fig03", "fig07"]
    err = capsys.readouterr().err
    assert "report:   0%" in err and "| 0/2 " in err and "report: 100%" in err and "| 2/2 " in err
    run_matrix(scenarios, stop_time=1.0, workers=1, progress=None)  # not a terminal: nothing
    assert capsys.readouterr().err == ""
