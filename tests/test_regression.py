"""Each scenario's trajectory against its stored reference tests/reference/<scenario>_ref.{csv,opt}.

The references are the in-process reference run, downsampled to every 0.5 s.
After an intended change of the physics or a design, regenerate them with

    python -m orchestrator.report --regenerate-references

and say why in the commit.  A representative subset also runs through the
FMU co-simulation (the master must equal the reference run to 1e-9, so it
must match the same stored trajectory); the whole matrix runs through the
reference loop (marked slow).
"""

import os

import numpy as np
import pytest

from auv_cosim.faults import RunStopped
from auv_cosim.scenarios import load_scenarios
from orchestrator.report import (REFERENCE_COLUMNS, REFERENCE_DIRECTORY, downsample, read_reference,
                                 reference_mismatch, simulate, write_reference)

SCENARIOS = load_scenarios()
WITH_REFERENCE = sorted(n for n in SCENARIOS if os.path.exists(os.path.join(REFERENCE_DIRECTORY, f"{n}_ref.csv")))
#: Through the FMUs: the headline, both estimators, every floor, u0 = 1 and 3, saturation, offset, halved
#: coefficients (fig32 hits the floor: the stop and the rows up to it must match too).
COSIM_SUBSET = ("fig03", "fig07", "fig09", "fig13", "fig22", "fig25", "fig29", "fig32", "fig33")


def _run(name, **kw):
    opts, ref = read_reference(REFERENCE_DIRECTORY, name)
    assert opts["StartTime"] == 0.0
    try:
        results = simulate(SCENARIOS[name][1], opts["StopTime"], opts["StepSize"], **kw)
    except RunStopped as exc:  # e.g. fig32 hits the floor: the reference stops at the same instant
        results = exc.results
    return opts, ref, results


def test_every_matrix_scenario_has_a_reference():
    expected = {n for n in SCENARIOS if n.startswith("fig") or n.startswith("fw_")}
    assert expected <= set(WITH_REFERENCE), sorted(expected - set(WITH_REFERENCE))


def test_opt_files_follow_the_cross_check_layout():
    for name in WITH_REFERENCE:
        with open(os.path.join(REFERENCE_DIRECTORY, f"{name}_ref.opt")) as fh:
            keys = [line.split(",")[0].strip() for line in fh if line.strip()]
        assert keys == ["StartTime", "StopTime", "StepSize", "RelTol"], name


@pytest.mark.slow
@pytest.mark.parametrize("name", WITH_REFERENCE)
def test_reference_run_matches_stored_trajectory(name, reference_matrix_runs):
    opts, ref = read_reference(REFERENCE_DIRECTORY, name)
    assert (opts["StopTime"], opts["StepSize"]) == (100.0, 0.05)  # the settings of the shared matrix run
    outcome = reference_matrix_runs[name]
    assert outcome.results is not None, outcome.error
    assert reference_mismatch(outcome.results, ref, opts["RelTol"]) == []


@pytest.mark.parametrize("name", [n for n in COSIM_SUBSET if n in WITH_REFERENCE])
def test_cosimulation_matches_stored_trajectory(name, packed_ssp):
    opts, ref, results = _run(name, cosim=True, ssp_path=str(packed_ssp))
    assert reference_mismatch(results, ref, opts["RelTol"]) == []


def test_mismatch_is_detected_and_reported(tmp_path):
    # a synthetic run written and read back, then perturbed by 10x the tolerance in one column
    t = np.arange(0.0, 10.0 + 1e-9, 0.05)
    results = {"time": t, **{c: np.sin(t + i) for i, c in enumerate(REFERENCE_COLUMNS)}}
    write_reference(str(tmp_path), "synthetic", results, 10.0, 0.05)
    opts, ref = read_reference(str(tmp_path), "synthetic")
    assert opts == {"StartTime": 0.0, "StopTime": 10.0, "StepSize": 0.05, "RelTol": 1e-6}
    assert ref["time"].size == 21 and np.allclose(ref["time"], np.arange(0.0, 10.5, 0.5))
    assert reference_mismatch(results, ref, opts["RelTol"]) == []
    bumped = dict(results, beta=results["beta"] + 2e-5 * (t > 5))
    problems = reference_mismatch(bumped, ref, opts["RelTol"])
    assert len(problems) == 1 and problems[0].startswith("beta:")
    assert downsample(results, 0.5)["beta"].size == 21
