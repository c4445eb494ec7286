"""``auv-cosim design``: JSON content checked against independent computations, and bad input."""

import json
import subprocess
import sys

import numpy as np
import pytest
import control

from orchestrator.cli import main


def run_json(capsys, *args):
    assert main(["design", *args, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_design_json_gains_poles_and_margins(capsys):
    d = run_json(capsys, "--u0", "2", "--Rc", "30", "--Ro", "0.1", "--Ad", "-0.1", "--Gd", "5")
    A, B, G, C = (np.array(d[k]) for k in ("A", "B", "G", "C"))
    K, M = np.array(d["K"]), np.array(d["M"])
    assert A.shape == (5, 5) and K.shape == (1, 5) and M.shape == (5, 1)
    # python-control's lqr / lqe (u = -K x there), not the design's own Riccati calls
    np.testing.assert_allclose(K, -np.asarray(control.lqr(A, B, C.T @ C, np.array([[30.0]]))[0]), rtol=1e-7,
                               atol=1e-10)
    np.testing.assert_allclose(M, np.asarray(control.lqe(A, np.eye(5), C, B @ B.T + G @ G.T, np.array([[0.1]]))[0]),
                               rtol=1e-7, atol=1e-10)
    poles = np.array([complex(re, im) for re, im in d["closed_loop_poles"]])
    expected = np.concatenate([np.linalg.eigvals(A + B @ K), np.linalg.eigvals(A - M @ C)])
    assert np.allclose(np.sort_complex(poles), np.sort_complex(expected), atol=1e-7)
    assert d["closed_loop_stable"] and np.all(poles.real < 0)
    m = d["margins"]
    for key in ("gain_margin", "phase_margin_deg", "disk_margin", "gain_crossover_rad_s", "phase_crossover_rad_s"):
        assert isinstance(m[key], float)
    # Phase margin from the JSON's own matrices: L = -C_ctrl P at the reported crossover has |L| = 1.
    w = m["gain_crossover_rad_s"]
    eye = np.eye(5)
    plant = (C @ np.linalg.solve(1j * w * eye - A, B))[0, 0]
    ctrl = (K @ np.linalg.solve(1j * w * eye - (A + B @ K - M @ C), M))[0, 0]
    loop = -ctrl * plant
    assert abs(loop) == pytest.approx(1.0, rel=1e-6)
    assert m["phase_margin_deg"] == pytest.approx(abs(np.degrees(np.angle(-loop))), rel=1e-6)


def test_design_fw_json_and_hydro_scale(capsys, tmp_path):
    out = tmp_path / "fw.json"
    d = run_json(capsys, "--fw", "--fw-a1", "1", "--fw-b1", "0.01", "--hydro-scale", "0.5", "-o", str(out))
    assert d["kind"] == "fw_lqg" and len(d["K"][0]) == 8 and len(d["closed_loop_poles"]) == 15
    assert np.array(d["controller"]["A"]).shape == (10, 10)
    assert d["params"]["hydro_scale"] == 0.5 and "nominal_plant" in d
    assert json.loads(out.read_text()) == d


def test_design_summary_is_readable(capsys):
    assert main(["design", "--Rc", "50", "--Ro", "1"]) == 0
    text = capsys.readouterr().out
    assert "LQG/LTR design" in text and "closed-loop poles (stable)" in text and "phase" in text


@pytest.mark.parametrize(
    "args, fragment",
    [(["--Rc", "0"], "R_c=0.0"), (["--Ro", "-1"], "R_o=-1.0"), (["--u0", "0"], "u0=0.0"), (["--Ad", "0.2"], "A_d"),
     (["--Rc", "nan"], "R_c=nan"), (["--fw", "--fw-b2", "0"], "fw_b2"), (["--family", "R_c=1"], "--plot")],
)
def test_bad_values_exit_2_with_one_line(capsys, args, fragment):
    assert main(["design", *args]) == 2
    err = capsys.readouterr().err
    assert fragment in err and err.count("\n") == 1 and "Traceback" not in err


def test_non_numeric_value_rejected_by_argparse_without_traceback():
    proc = subprocess.run([sys.executable, "-m", "orchestrator.cli", "design", "--Rc", "abc"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert "invalid float value: 'abc'" in proc.stderr and "Traceback" not in proc.stderr
    assert proc.stderr.count("\n") == 1
