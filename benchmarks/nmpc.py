"""The NMPC (controller.kind = nmpc, auv_cosim/nmpc.py) on the paper's scenarios: solvers, solve times, quality.

    python benchmarks/nmpc.py                 # default solver on fig25, fig27, fig29, fig33 (about 1 min)
    python benchmarks/nmpc.py --solvers       # + qpOASES and DAQP (CasADi) QPs, SQP to convergence, IPOPT
    python benchmarks/nmpc.py --bounds        # + the best max|y - y_d| any wing command reaches (minutes)

Prints, per scenario, the LQG/LTR+EKF run of the scenario as it is and the
same scenario with ``controller.kind = nmpc`` (the estimator unchanged, as
``--start-values controller.kind nmpc`` runs it): max |y - y_d|, the ratio
(issue 15 asks <= 0.7), the minimum altitude, and the NMPC's wall time per
step (p50, p99, max; the communication step is 0.05 s) and its fallbacks.
The in-process loop (auv_cosim.closed_loop.run_reference) runs the same
controller object the FMU wraps.  Wall times depend on the machine and its
load, which is printed with them.

``--solvers`` measures the alternatives on the same runs, each with a time
limit of 10 s so that every step is solved and timed (the default limit,
0.04 s, would turn a slow solver's steps into LQ fallbacks): the SQP real-time
iteration with the compiled interior-point QP (the default), with qpOASES or
DAQP through CasADi's ``conic``, the SQP iterated to convergence, and IPOPT
(CasADi ``nlpsol``, L-BFGS) on the same NLP.

``--bounds``: for each scenario, the least max |y - y_d| over 8 s that any
piecewise-constant wing command (16 pieces of 0.5 s, within the scenario's
|beta| limit, at most 0.6 rad) achieves from the scenario's initial state,
knowing that state and the floor exactly (scipy's differential evolution on
the plant itself): what no controller, with whatever information, can beat.
Then the NMPC fed the plant's true state instead of x_hat: how much of the
gap is the estimator's.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

SCENARIOS = ("fig25", "fig27", "fig29", "fig33")
STEP = 0.05
STOP = 100.0


def run(values: dict, controller_overrides: dict, qp_plugin: str | None = None) -> dict:
    """One in-process run of 100 s; ``qp_plugin`` swaps the NMPC's QP solver (auv_cosim.nmpc.QP_PLUGIN)."""
    from auv_cosim import nmpc
    from auv_cosim.closed_loop import run_reference
    from auv_cosim.faults import RunStopped

    saved = nmpc.QP_PLUGIN
    if qp_plugin is not None:
        nmpc.QP_PLUGIN = qp_plugin
    started = time.perf_counter()
    try:
        results = run_reference(values["plant"], values["estimator"], dict(values["controller"], **controller_overrides),
                                STOP, STEP)
    except RunStopped as exc:
        results = exc.results
    finally:
        nmpc.QP_PLUGIN = saved
    results["wall_time_s"] = time.perf_counter() - started
    return results


def summary(results: dict) -> dict:
    from auv_cosim.metrics import run_metrics

    m = run_metrics(results)
    solve = np.asarray(results["solve_time"])[1:]
    return {"max_e": m["max_abs_altitude_error"], "min_alt": m["min_altitude"], "rms_conv": m["rms_altitude_error_converged"],
            "p50": float(np.percentile(solve, 50)), "p99": float(np.percentile(solve, 99)), "max": float(np.max(solve)),
            "fallbacks": int(results["nmpc_fallbacks"][-1]), "wall": results["wall_time_s"], "steps": len(solve)}


def machine_line() -> str:
    cpu = "unknown"
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    load = os.getloadavg() if hasattr(os, "getloadavg") else (math.nan,) * 3
    return f"{os.cpu_count()} cores, {cpu}, load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}"


def table_default(scenarios: dict) -> None:
    print(f"NMPC (default: SQP-RTI, compiled interior-point QP, time limit 0.04 s) against LQG/LTR+EKF, "
          f"{STOP:g} s at {STEP:g} s; {machine_line()}")
    print(f"{'scenario':<9} {'LQG max|e|':>10} {'NMPC max|e|':>11} {'ratio':>6} {'<=0.7':>6} {'min alt LQ/NMPC':>16} "
          f"{'solve p50/p99/max (ms)':>24} {'p99<=50ms':>9} {'fallbacks':>9}")
    for name in SCENARIOS:
        _d, values = scenarios[name]
        lq = summary(run(values, {}))
        nm = summary(run(values, {"kind": "nmpc"}))
        ratio = nm["max_e"] / lq["max_e"]
        print(f"{name:<9} {lq['max_e']:>10.3f} {nm['max_e']:>11.3f} {ratio:>6.2f} {'yes' if ratio <= 0.7 else 'no':>6} "
              f"{lq['min_alt']:>7.2f} / {nm['min_alt']:<6.2f} "
              f"{nm['p50'] * 1e3:>7.2f} / {nm['p99'] * 1e3:6.2f} / {nm['max'] * 1e3:6.1f} "
              f"{'yes' if nm['p99'] <= STEP else 'no':>9} {nm['fallbacks']:>9}")


def table_solvers(scenarios: dict, names) -> None:
    print(f"\nSolvers on the same runs, time limit 10 s (every step solved and timed); {machine_line()}")
    variants = (("SQP-RTI, interior-point QP (default)", {}, None),
                ("SQP-RTI, qpOASES (CasADi conic)", {}, "qpoases"),
                ("SQP-RTI, DAQP (CasADi conic)", {}, "daqp"),
                ("SQP to convergence (<= 20 QPs)", {"nmpc_solver": "sqp"}, None),
                ("IPOPT (CasADi nlpsol, L-BFGS)", {"nmpc_solver": "ipopt"}, None))
    print(f"{'scenario':<9} {'solver':<38} {'max|e| (m)':>10} {'solve p50/p99/max (ms)':>26} {'run (s)':>8}")
    for name in names:
        _d, values = scenarios[name]
        for label, overrides, plugin in variants:
            s = summary(run(values, {"kind": "nmpc", "nmpc_time_limit": 10.0, **overrides}, plugin))
            print(f"{name:<9} {label:<38} {s['max_e']:>10.3f} {s['p50'] * 1e3:>8.2f} / {s['p99'] * 1e3:7.2f} / "
                  f"{s['max'] * 1e3:7.1f} {s['wall']:>8.1f}", flush=True)


def best_possible(values: dict, beta_limit: float, horizon: float = 8.0, pieces: int = 16) -> float:
    """Least max |y - y_d| over ``horizon`` s of a piecewise-constant beta, by differential evolution."""
    from scipy.optimize import differential_evolution

    from auv_cosim.parameters import make_controller, make_plant

    nu = make_controller(values["controller"]).nu
    y_d = make_plant(values["plant"]).config.y_d
    steps = int(round(horizon / STEP))
    per_piece = steps // pieces

    def peak(betas):
        plant = make_plant(values["plant"])
        worst = abs(plant.altitude - y_d)
        try:
            for k in range(steps):
                plant.step(STEP, float(betas[min(k // per_piece, pieces - 1)]), nu)
                worst = max(worst, abs(plant.altitude - y_d))
        except (ValueError, OverflowError, ArithmeticError):
            return 1e3
        return worst if math.isfinite(worst) else 1e3

    result = differential_evolution(peak, [(-beta_limit, beta_limit)] * pieces, maxiter=60, popsize=12, seed=1,
                                    tol=1e-6, polish=True)
    return float(result.fun)


def oracle_nmpc(values: dict) -> float:
    """max |y - y_d| of the NMPC fed the plant's true state (w, q, theta, k, x_f = f / C_f) instead of x_hat."""
    from auv_cosim.parameters import make_controller, make_estimator, make_plant

    plant = make_plant(values["plant"])
    estimator = make_estimator(values["estimator"])
    controller = make_controller(dict(values["controller"], kind="nmpc", nmpc_time_limit=10.0))
    c_f = controller.nmpc.c_f
    y_d = plant.config.y_d
    beta, nu = controller.beta, controller.nu
    worst = abs(plant.altitude - y_d)
    for _ in range(int(round(STOP / STEP))):
        plant.step(STEP, beta, nu)
        estimator.step(STEP, beta, plant.altitude_deviation, plant.altitude_valid)
        true_state = [plant.w, plant.q, plant.theta, plant.altitude - y_d, plant.f / c_f]
        beta, nu = controller.step(STEP, plant.u, x_hat=true_state)
        worst = max(worst, abs(plant.altitude - y_d))
    return worst


def table_bounds(scenarios: dict) -> None:
    print(f"\nWhat any controller can reach: the least max|y - y_d| over the first 8 s with the state and floor known "
          f"(differential evolution over 16 wing angles), and the NMPC fed the true state; {machine_line()}")
    print(f"{'scenario':<9} {'|beta| <=':>9} {'LQG/LTR+EKF':>11} {'0.7 x LQG':>9} {'best possible':>13} "
          f"{'NMPC, true state':>16} {'NMPC, x_hat':>11}")
    for name in SCENARIOS:
        _d, values = scenarios[name]
        limit = min(values["controller"].get("beta_max", math.pi / 2), 0.6)
        lq = summary(run(values, {}))["max_e"]
        nm = summary(run(values, {"kind": "nmpc"}))["max_e"]
        started = time.perf_counter()
        bound = best_possible(values, limit)
        print(f"{name:<9} {limit:>9.3f} {lq:>11.3f} {0.7 * lq:>9.3f} {bound:>13.3f} {oracle_nmpc(values):>16.3f} "
              f"{nm:>11.3f}   ({time.perf_counter() - started:.0f} s)", flush=True)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--solvers", action="store_true", help="also time the other solvers (IPOPT: minutes)")
    parser.add_argument("--solver-scenarios", nargs="+", default=["fig25"], help="scenarios of --solvers")
    parser.add_argument("--bounds", action="store_true", help="also the best-possible bound and the true-state NMPC")
    args = parser.parse_args(argv)
    from auv_cosim.scenarios import load_scenarios

    scenarios = load_scenarios()
    table_default(scenarios)
    if args.solvers:
        table_solvers(scenarios, args.solver_scenarios)
    if args.bounds:
        table_bounds(scenarios)
    return 0


if __name__ == "__main__":
    sys.exit(main())
