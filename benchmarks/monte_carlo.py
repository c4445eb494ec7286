"""Issue 15's Monte Carlo on fig07: LQG/LTR+EKF with and without the propeller-moment model, and the NMPC.

    python benchmarks/monte_carlo.py --run        # the three sweeps (resumable), then the table and the plot
    python benchmarks/monte_carlo.py              # the table (Markdown) and the plot from the stored table

Each variant runs the same 1,000 samples (``--seed 15``: sample i draws from
(15, i) only): fig07 (0.5 rad line, u0 = 2 m/s, R_c = 30, R_o = 0.1, full EKF)
with 0.03 m altimeter noise, every plant D_h coefficient (C_xu, C_zw, C_zq,
C_mw, C_mq) times an independent factor uniform in [0.5, 1.5] (the
controller's and estimator's model stay nominal), and the noise seed drawn
from 0..2^31-1.  The runs are the in-process loop (``--monolithic``, the same
objects as the FMUs) on the sweep's Dask workers.  Variants:

* ``LQG/LTR+EKF``: the paper's estimator and law (fig07 as it is);
* ``LQG/LTR+EKF, propeller model``: ``estimator.propeller_moment_model`` and
  ``controller.propeller_moment_model`` = 1 (the EKF's moment and the LQ
  law's trim, docs/modelling.md);
* ``NMPC``: ``controller.kind = nmpc`` with the same estimator and fallback
  law as the previous variant.

Metrics (auv_cosim.metrics.run_metrics): floor contact = minimum altitude <= 0;
"RMS after convergence" = RMS of y - y_d from the time it stays within 0.5 m;
beta reversals per second = sign changes of the beta increment.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys

import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TABLE = os.path.join(REPO, "build", "mc", "mc_fig07.parquet")
COMMON = ["--scenario", "fig07", "--monolithic", "--monte-carlo", "1000", "--seed", "15", "--hydro-uncertainty",
          "0.5", "--integers", "plant.seed=0,2147483647", "--no-progress"]
SWEEPS = (["--grid", "plant.noise_std=0.03", "controller.kind=lqg_ltr",
           "estimator.propeller_moment_model+controller.propeller_moment_model=0,1"],
          ["--grid", "plant.noise_std=0.03", "controller.kind=nmpc",
           "estimator.propeller_moment_model+controller.propeller_moment_model=1"])
#: (label, controller.kind, propeller_moment_model)
VARIANTS = (("LQG/LTR+EKF (paper)", "lqg_ltr", 0), ("LQG/LTR+EKF, propeller model", "lqg_ltr", 1),
            ("NMPC, propeller model", "nmpc", 1))


def commands(table: str, workers: int) -> list[list[str]]:
    return [["auv-cosim", "sweep", *COMMON, "--workers", str(workers), "-o", table, *grid] for grid in SWEEPS]


def variant_frames(table: str):
    import pandas as pd

    frame = pd.read_parquet(table)
    out = {}
    for label, kind, flag in VARIANTS:
        rows = frame[(frame["param:controller.kind"] == kind)
                     & (frame["param:estimator.propeller_moment_model"] == flag)]
        out[label] = rows
    return out


def markdown_table(frames: dict) -> str:
    header = ("variant", "runs ok / failed", "floor contacts", "min clearance (m)",
              "max|y-y_d| median / p95 / max (m)", "RMS after conv. mean / p95 / max (m)", "runs <= 0.10 m",
              "beta reversals/s mean", "NMPC fallbacks: runs / steps", "solve p99 worst (ms)")
    lines = ["| " + " | ".join(h.replace("|", "\\|") for h in header) + " |", "|" + " --- |" * len(header)]
    for label, rows in frames.items():
        ok = rows[rows["status"] == "ok"]
        failed = len(rows) - len(ok)
        contacts = int((ok["min_altitude"] <= 0.0).sum())
        e, r = ok["max_abs_altitude_error"].to_numpy(), ok["rms_altitude_error_converged"].to_numpy()
        r_finite = r[np.isfinite(r)]
        if "nmpc_fallbacks" in ok and ok["nmpc_fallbacks"].notna().any() and label.startswith("NMPC"):
            fb = ok["nmpc_fallbacks"].to_numpy()
            fallbacks = f"{int((fb > 0).sum())} / {int(fb.sum())}"
            solve = f"{1e3 * float(ok['solve_time_p99'].max()):.1f}"
        else:
            fallbacks, solve = "-", "-"
        lines.append("| " + " | ".join([
            label, f"{len(ok)} / {failed}", str(contacts), f"{ok['min_altitude'].min():.2f}",
            f"{np.median(e):.3f} / {np.percentile(e, 95):.3f} / {e.max():.3f}",
            f"{r_finite.mean():.3f} / {np.percentile(r_finite, 95):.3f} / {r_finite.max():.3f}"
            + ("" if len(r_finite) == len(r) else f" ({len(r) - len(r_finite)} never converge)"),
            f"{(r_finite <= 0.10).mean():.1%}", f"{ok['beta_reversal_rate'].mean():.2f}", fallbacks, solve]) + " |")
    return "\n".join(lines)


def plot(frames: dict, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    from auv_cosim.atomic import write_atomically

    metrics = (("rms_altitude_error_converged", "RMS of y - y_d after convergence (m)"),
               ("max_abs_altitude_error", "max |y - y_d| (m)"),
               ("min_altitude", "minimum altitude (m)"),
               ("beta_reversal_rate", "beta reversals per second (1/s)"))
    fig = Figure(figsize=(11.0, 7.5))
    labels = list(frames)
    for i, (metric, title) in enumerate(metrics):
        ax = fig.add_subplot(2, 2, i + 1)
        data = [frames[label][metric].dropna().to_numpy(dtype=float) for label in labels]
        ax.boxplot(data, showfliers=True, flierprops={"markersize": 2})
        ax.set_xticks(range(1, len(labels) + 1), [label.replace(", ", ",\n") for label in labels], fontsize="small")
        ax.set_title(title, fontsize="medium")
        ax.grid(axis="y", alpha=0.3)
        if metric == "rms_altitude_error_converged":
            ax.axhline(0.10, color="tab:red", lw=0.8, ls="--")
    counts = ", ".join(str(len(f)) for f in frames.values())
    fig.suptitle(f"fig07, 0.03 m altimeter noise, plant D_h x U(0.5, 1.5), noise seeds varied: {counts} runs",
                 fontsize="medium")
    fig.tight_layout()
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    write_atomically(path, lambda tmp: fig.savefig(tmp, format="png", dpi=80))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", action="store_true", help="run (or resume) the sweeps first")
    parser.add_argument("--workers", type=int, default=2, help="Dask workers of the sweeps (default 2)")
    parser.add_argument("--table", default=TABLE, help=f"Parquet table (default {os.path.relpath(TABLE, REPO)})")
    parser.add_argument("--plot", default=os.path.join(REPO, "build", "mc", "mc_fig07.png"), help="plot file")
    args = parser.parse_args(argv)
    if args.run:
        for command in commands(args.table, args.workers):
            print(" ".join(command), flush=True)
            subprocess.run(command, check=True, cwd=REPO)
    print(markdown_table(variant_frames(args.table)))
    plot(variant_frames(args.table), args.plot)
    print(f"plot -> {args.plot}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
