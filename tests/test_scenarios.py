"""The scenario SSV files encode the paper's matrix (Sec. 5.2, 6.2, Appendix C) and nothing else."""

import math

import pytest

from auv_cosim.parameters import coerce
from auv_cosim.scenarios import load_scenario, load_scenarios, read_ssv

# The matrix as written in the paper's captions, typed in independently of the SSV files:
# figure -> (floor, u0 m/s, R_c, R_o, EKF?, extra)
PAPER_MATRIX = {
    3: ("line", 2, 30, 0.1, False, None), 4: ("parabola", 2, 30, 0.1, False, None),
    5: ("sinusoid", 2, 30, 0.1, False, None),
    7: ("line", 2, 30, 0.1, True, None), 8: ("parabola", 2, 30, 0.1, True, None),
    9: ("sinusoid", 2, 30, 0.1, True, None),
    12: ("line", 1, 30, 0.1, False, None), 13: ("line", 1, 30, 0.1, True, None),
    14: ("parabola", 1, 30, 0.1, False, None), 15: ("parabola", 1, 30, 0.1, True, None),
    16: ("sinusoid", 1, 30, 0.1, False, None), 17: ("sinusoid", 1, 30, 0.1, True, None),
    18: ("line", 3, 30, 0.1, False, None), 19: ("line", 3, 30, 0.1, True, None),
    20: ("parabola", 3, 30, 0.1, False, None), 21: ("parabola", 3, 30, 0.1, True, None),
    22: ("sinusoid", 3, 30, 0.1, False, None), 23: ("sinusoid", 3, 30, 0.1, True, None),
    24: ("line", 2, 50, 1.0, False, "sat"), 25: ("line", 2, 50, 1.0, True, "sat"),
    26: ("parabola", 2, 50, 1.0, False, "sat"), 27: ("parabola", 2, 50, 1.0, True, "sat"),
    28: ("line", 2, 100, 1.0, False, "offset"), 29: ("line", 2, 100, 1.0, True, "offset"),
    30: ("parabola", 2, 100, 1.0, False, "offset"), 31: ("parabola", 2, 100, 1.0, True, "offset"),
    32: ("sinusoid", 2, 10, 1.0, False, "hydro"), 33: ("sinusoid", 2, 10, 1.0, True, "hydro"),
}
SINUSOID_PERIOD_S = {1: 210.0, 2: 100.0, 3: 70.0}
DESIGN_KEYS = ("u0", "R_c", "R_o", "A_d", "G_d", "hydro_scale")


@pytest.fixture(scope="module")
def scenarios():
    return load_scenarios()


def test_every_figure_and_the_fw_designs_are_present(scenarios):
    expected = {f"fig{n:02d}" for n in PAPER_MATRIX} | {"fw_line", "fw_parabola", "fw_sinusoid"}
    assert expected <= set(scenarios)  # other scenarios (e.g. fault_*) may sit beside the matrix
    assert {n for n in scenarios if n.startswith("fig")} == {f"fig{n:02d}" for n in PAPER_MATRIX}


@pytest.mark.parametrize("figure", sorted(PAPER_MATRIX))
def test_figure_parameters_match_the_caption(scenarios, figure):
    floor, u0, r_c, r_o, ekf, extra = PAPER_MATRIX[figure]
    description, v = scenarios[f"fig{figure:02d}"]
    plant, est, ctl = (coerce(c, v[c]) for c in ("plant", "estimator", "controller"))
    assert plant["seabed_kind"] == floor
    assert plant["u0"] == est["u0"] == ctl["u0"] == u0
    assert plant["theta_c0"] == 0.0
    assert ctl["R_c"] == r_c and ctl["R_o"] == r_o
    assert ctl["A_d"] == -0.1 and ctl["G_d"] == 5.0
    for key in DESIGN_KEYS:  # the estimator is designed on the controller's model
        assert est[key] == ctl[key], key
    assert est["mode"] == ("full_ekf" if ekf else "linear")
    assert ctl["kind"] == "lqg_ltr" and ctl["output_feedback"] == 0
    if floor == "line":
        assert plant["slope"] == 0.5
    if floor == "parabola":
        assert plant["curvature"] == 0.15
    if floor == "sinusoid":
        assert plant["period"] == SINUSOID_PERIOD_S[u0]
    assert ctl["beta_max"] == pytest.approx(math.radians(10.0) if extra == "sat" else math.radians(90.0))
    assert plant["altitude_offset"] == (1.0 if extra == "offset" else 0.0)
    assert ctl["hydro_scale"] == (0.5 if extra == "hydro" else 1.0)
    # the caption carries the paper's values
    assert description.startswith(f"Figure {figure}:")
    assert f"R_c={r_c:g}" in description and f"R_o={r_o:g}" in description
    assert f"u0={u0:g} m/s" in description and "A_d=-0.1" in description and "G_d=5.0" in description
    assert ("EKF" in description) == ekf


@pytest.mark.parametrize("floor", ["line", "parabola", "sinusoid"])
def test_fw_scenarios_use_the_fw_design_on_the_fig03_to_fig05_floors(scenarios, floor):
    _d, v = scenarios[f"fw_{floor}"]
    ctl = coerce("controller", v["controller"])
    _d, base = scenarios[{"line": "fig03", "parabola": "fig04", "sinusoid": "fig05"}[floor]]
    assert ctl["kind"] == "fw_lqg"
    assert coerce("plant", v["plant"]) == coerce("plant", base["plant"])
    assert coerce("estimator", v["estimator"]) == coerce("estimator", base["estimator"])


def _write(tmp_path, body, name="bad"):
    path = tmp_path / f"{name}.ssv"
    path.write_text(
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        '<ssv:ParameterSet xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues" '
        f'version="1.0" name="{name}" description="test"><ssv:Parameters>{body}</ssv:Parameters></ssv:ParameterSet>'
    )
    return path


def test_reader_types_values(tmp_path):
    p = _write(tmp_path, '<ssv:Parameter name="plant.seed"><ssv:Integer value="3"/></ssv:Parameter>'
                         '<ssv:Parameter name="controller.R_c"><ssv:Real value="2.5"/></ssv:Parameter>'
                         '<ssv:Parameter name="estimator.mode"><ssv:String value="full_ekf"/></ssv:Parameter>')
    name, description, v = read_ssv(str(p))
    assert (name, description) == ("bad", "test")
    assert v == {"plant": {"seed": 3}, "estimator": {"mode": "full_ekf"}, "controller": {"R_c": 2.5}}


@pytest.mark.parametrize("body, message", [
    ('<ssv:Parameter name="controller.R_cc"><ssv:Real value="1"/></ssv:Parameter>', "no parameter 'R_cc'"),
    ('<ssv:Parameter name="vehicle.m"><ssv:Real value="1"/></ssv:Parameter>', "vehicle.m"),
    ('<ssv:Parameter name="plant.m"><ssv:Real value="heavy"/></ssv:Parameter>', "heavy"),
    ('<ssv:Parameter name="plant.m"><ssv:Enumeration value="1"/></ssv:Parameter>', "ssv:Enumeration"),
    ('<ssv:Parameter name="plant.seed"><ssv:Real value="1.5"/></ssv:Parameter>', "seed"),
])
def test_bad_parameters_fail_with_the_file_and_name(tmp_path, body, message):
    _write(tmp_path, body)
    with pytest.raises(ValueError, match=message) as info:
        load_scenarios(str(tmp_path))
    assert "bad.ssv" in str(info.value)


def test_malformed_xml_and_unknown_scenario(tmp_path):
    (tmp_path / "broken.ssv").write_text("<ssv:ParameterSet")
    with pytest.raises(ValueError, match="broken.ssv"):
        load_scenarios(str(tmp_path))
    with pytest.raises(ValueError, match="unknown scenario 'nope'"):
        load_scenario("nope")
