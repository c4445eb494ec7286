"""A run that leaves the model's domain (u <= 0, Section 2) stops there, naming the cause.

Started 9 m below the desired altitude on the Figure 7 floor, the linear wing
law saturates beta at -90 deg, the wing brakes the vehicle to a standstill
and u changes sign at t = 2.5 s; the drag u D_h of Eq. (1) then feeds energy
in and the state reaches NaN about a second later.  Both paths must stop at
the first row with u <= 0, keep the rows before it and agree.
"""

import pytest

from auv_cosim.closed_loop import run_reference
from auv_cosim.faults import ModelDomainExit, check_model_domain
from auv_cosim.scenarios import load_scenario
from orchestrator.cli import main


def _fig07_far_below():
    values = load_scenario("fig07")[1]
    plant = dict(values["plant"], altitude_offset=-9.0)
    return plant, values["estimator"], values["controller"]


def test_check_model_domain_refuses_zero_and_negative_surge_speed():
    check_model_domain(1.0, 1e-9)
    for u in (0.0, -0.5):
        with pytest.raises(ModelDomainExit, match=r"surge speed u=.* <= 0 at t=1 s"):
            check_model_domain(1.0, u)


def test_reference_run_stops_at_the_first_non_positive_surge_speed():
    with pytest.raises(ModelDomainExit) as info:
        run_reference(*_fig07_far_below(), 10.0, 0.05)
    results = info.value.results
    assert 2.0 < info.value.time < 3.0
    assert results["u"][-1] <= 0.0 < results["u"][:-1].min()
    assert len(results["time"]) == round(info.value.time / 0.05) + 1


def test_cosimulation_stops_at_the_same_row_with_exit_code_4(packed_ssp, tmp_path, capsys):
    with pytest.raises(ModelDomainExit) as reference:
        run_reference(*_fig07_far_below(), 10.0, 0.05)
    out = tmp_path / "run.csv"
    code = main(["simulate", str(packed_ssp), "--start-values", "plant.altitude_offset", "-9",
                 "--stop-time", "10", "--output-file", str(out)])
    err = capsys.readouterr().err
    assert code == 4
    assert str(reference.value) in err
    assert not out.exists()
    rows = (tmp_path / "run.csv.partial").read_text().splitlines()
    assert len(rows) == 1 + len(reference.value.results["time"])  # header + the same rows
