"""Choice of the plant's RK4 ``internal_step``: altitude error against a 1 ms reference.

For each scenario, the monolithic loop (:func:`auv_cosim.closed_loop.run_reference`,
communication step 0.05 s, 100 s) is run with the plant's ``internal_step``
set to each candidate and to 1 ms; the table is max over the run of
|y(internal_step) - y(1 ms)| for the true altitude y (m).  The closed loop is
run each time (the controller sees the altitude the plant produced), so the
figure includes how the integration error feeds back.

    python benchmarks/internal_step_study.py [--scenarios fig07 fig08 ... | all] [--json FILE]

A run that collides with the floor (fig32) is compared up to the collision.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from auv_cosim.closed_loop import run_reference
from auv_cosim.faults import RunStopped
from auv_cosim.scenarios import load_scenario, load_scenarios

SCENARIOS = ("fig07", "fig08", "fig09", "fig19", "fig23")
CANDIDATES = (0.05, 0.025, 0.02, 0.01)
REFERENCE_STEP = 0.001  #: s
TOLERANCE = 1e-5  #: m


def altitude(values: dict, internal_step: float, stop_time: float, step: float) -> np.ndarray:
    """True altitude y every communication step (m); a run stopped by a collision up to the collision."""
    plant = dict(values["plant"], internal_step=internal_step)
    try:
        return run_reference(plant, values["estimator"], values["controller"], stop_time, step)["altitude"]
    except RunStopped as exc:
        return exc.results["altitude"]


def max_difference(a: np.ndarray, b: np.ndarray) -> float:
    n = min(len(a), len(b))  # collided runs: over the rows both have
    return float(np.max(np.abs(a[:n] - b[:n])))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--scenarios", nargs="+", default=list(SCENARIOS))
    parser.add_argument("--stop-time", type=float, default=100.0)
    parser.add_argument("--step", type=float, default=0.05)
    parser.add_argument("--json", default=None)
    args = parser.parse_args(argv)
    if args.scenarios == ["all"]:
        args.scenarios = list(load_scenarios(check=False))
    table = {}
    for name in args.scenarios:
        _description, values = load_scenario(name)
        started = time.perf_counter()
        reference = altitude(values, REFERENCE_STEP, args.stop_time, args.step)
        table[name] = {h: max_difference(altitude(values, h, args.stop_time, args.step), reference)
                       for h in CANDIDATES}
        print(f"{name} (u0 = {values['plant'].get('u0', 2.0):g} m/s): "
              + "  ".join(f"{h:g} s: {e:.2e} m" for h, e in table[name].items())
              + f"  ({time.perf_counter() - started:.1f} s)", flush=True)
    worst = {h: max(table[n][h] for n in table) for h in CANDIDATES}
    chosen = max((h for h in CANDIDATES if worst[h] < TOLERANCE), default=None)
    print("worst over the scenarios: " + "  ".join(f"{h:g} s: {e:.2e} m" for h, e in worst.items()))
    print(f"largest internal_step with max |y - y_ref| < {TOLERANCE:g} m everywhere: {chosen}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"table": table, "worst": worst, "chosen": chosen}, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
