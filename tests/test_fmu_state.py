"""fmi2GetFMUstate/fmi2SetFMUstate save the whole hidden state: save, step, restore, step repeats exactly.

Each FMU is driven through fmpy with inputs that change every step and in a
configuration whose hidden state is not in any FMI variable: altimeter noise
(RNG state) and the altimeter warm start in the plant, the full-EKF covariance
in the estimator, the speed-loop integral and the internal estimator of the
output-feedback controller, the FW-LQG controller's state.  A control run shows that the hidden state matters:
copying only the registered variables (pythonfmu's default state) does not repeat.
"""

from __future__ import annotations

import math

import pytest

from fmu_helpers import FmuInstance

STEP = 0.05
CASES = {
    "plant": ({"noise_std": 0.2, "seed": 7, "seabed_kind": "sinusoid"},
              lambda k: {"beta": 0.05 * math.sin(0.3 * k), "nu": 5.45 + 0.2 * math.cos(0.1 * k)},
              ("altitude_deviation", "altitude", "u", "w", "q", "theta", "f")),
    "estimator": ({"mode": "full_ekf"},
                  lambda k: {"altitude_deviation": 0.5 * math.sin(0.1 * k), "beta": 0.02 * math.cos(0.2 * k)},
                  ("w_hat", "q_hat", "theta_hat", "k_hat", "x_f_hat", "f_hat", "innovation")),
    "controller": ({"output_feedback": 1},
                   lambda k: {"altitude_deviation": 0.5 * math.sin(0.1 * k), "u": 2.0 + 0.05 * math.sin(0.2 * k)},
                   ("beta", "nu", "beta_unsaturated")),
}
# FW-LQG: the hidden state is the frequency-weighted controller's own state.
CASES["controller-fw_lqg"] = ({"kind": "fw_lqg"},) + CASES["controller"][1:]


def _run(instance, inputs, outputs, first_step, count, first_time=None):
    """``count`` steps with the inputs of steps ``first_step``, ...; from the FMU's time ``first_time``
    (default ``first_step`` STEP: a doStep must start where the FMU's time is)."""
    rows = []
    t = first_step * STEP if first_time is None else first_time
    for k in range(first_step, first_step + count):
        instance.set(**inputs(k))
        instance.fmu.doStep(t, STEP)
        t += STEP
        rows.append(instance.get(*outputs))
    return rows


@pytest.mark.parametrize("component", sorted(CASES))
def test_restore_then_step_repeats_the_outputs_exactly(built_fmus, component):
    parameters, inputs, outputs = CASES[component]
    fmu = built_fmus[component.split("-")[0]]
    instance = FmuInstance(fmu, f"{component}_state", parameters)
    try:
        _run(instance, inputs, outputs, 0, 40)
        saved = instance.fmu.getFMUstate()
        first = _run(instance, inputs, outputs, 40, 30)
        instance.fmu.setFMUstate(saved)
        second = _run(instance, inputs, outputs, 40, 30)
        assert second == first  # bit for bit
        # The serialized form restores the same state.
        restored = instance.fmu.deSerializeFMUstate(instance.fmu.serializeFMUstate(saved))
        instance.fmu.setFMUstate(restored)
        assert _run(instance, inputs, outputs, 40, 30) == first
        instance.fmu.freeFMUstate(restored)
        instance.fmu.freeFMUstate(saved)
    finally:
        instance.close()


def test_hidden_state_is_needed(built_fmus):
    """Setting every registered variable to the saved values is not enough (the default pythonfmu state)."""
    parameters, inputs, outputs = CASES["controller"]
    reference = FmuInstance(built_fmus["controller"], "ctl_ref", parameters)
    fresh = FmuInstance(built_fmus["controller"], "ctl_fresh", parameters)
    try:
        _run(reference, inputs, outputs, 0, 40)
        names = [v.name for v in reference.description.modelVariables
                 if v.type == "Real" and v.causality in ("input",)]
        fresh.set(**dict(zip(names, reference.get(*names))))
        assert _run(fresh, inputs, outputs, 40, 5, first_time=0.0) != _run(reference, inputs, outputs, 40, 5)
    finally:
        reference.close()
        fresh.close()


def test_plant_fmu_result_does_not_depend_on_the_communication_steps(built_fmus):
    """Variable communication steps: the internal RK4 grid (0.01 s) is the plant's own.

    Over 1 s with inputs held, steps of 0.05 s and alternating 0.02/0.03 s give
    the same internal grid (equal to rounding); irregular steps of 0.037 s end
    their last internal step short, which changes the result by RK4's local
    error only.
    """
    names = ("altitude", "u", "w", "q", "theta_c", "x_c", "z_c")

    def run(steps):
        plant = FmuInstance(built_fmus["plant"], "plant_steps", {"seabed_kind": "sinusoid", "internal_step": 0.01})
        try:
            plant.set(beta=0.1, nu=5.0)
            t = 0.0
            for h in steps:
                plant.fmu.doStep(t, h)
                t += h
            return plant.get(*names)
        finally:
            plant.close()

    regular = run([0.05] * 20)
    alternating = run([0.02, 0.03] * 20)
    irregular = run([0.037] * 27 + [1.0 - 27 * 0.037])
    assert alternating == pytest.approx(regular, rel=0.0, abs=1e-12)
    assert irregular == pytest.approx(regular, rel=0.0, abs=1e-7)
    assert regular != run([0.05] * 19)  # and the run did move
