"""``auv-cosim sweep``: grid or Monte Carlo sweep of a scenario on Dask, summary metrics to Parquet.

Examples::

    auv-cosim sweep --scenario fig07 --grid u0=1,2,3 controller.R_c=10,30 -o build/sweep.parquet
    auv-cosim sweep --scenario fig07 --grid estimator.mode=linear,full_ekf \\
        --monte-carlo 50 --seed 1 --hydro-uncertainty 0.5 -o build/mc.parquet --plot build/mc.png
"""

from __future__ import annotations

import sys
from pathlib import Path

from ..errors import UserError

EPILOG = """\
Parameters are <component>.<parameter> of auv_cosim.parameters.SCHEMAS (any name
an SSV can set, see `auv-cosim info SSP --parameters`), or a bare <parameter>
for every component that has it: u0=1,2,3 sets the operating speed (plant,
estimator and controller; plant.u0 alone is only the initial speed, the speed
loop holds controller.u0).  NAME may join several names with '+' to give them
one value (plant.u0+controller.u0=1,2,3).  Setting controller.X for a design
parameter X (u0, R_c, R_o, A_d, G_d, hydro_scale) also sets estimator.X.  Grid
points are crossed with the Monte Carlo samples (the same samples at every
point).  Runs already in the table (same run id: hash of the scenario and its
file, the parameters, stop time, step, engine and the model: the SSP's bytes,
or the library's for --monolithic) are skipped; rows of the same runs by
another model are dropped; failing runs are recorded with their error."""


def register(subparsers) -> None:
    p = subparsers.add_parser("sweep", help="grid / Monte Carlo sweep on Dask, metrics to a Parquet table",
                              description=__doc__.split("\n")[0], epilog=EPILOG,
                              formatter_class=__import__("argparse").RawDescriptionHelpFormatter)
    p.add_argument("--scenario", default="fig07", help="base scenario name or .ssv path (default fig07)")
    p.add_argument("--scenario-dir", type=Path, default=None, help="directory of scenario SSVs (default ssp/scenarios)")
    p.add_argument("--grid", nargs="+", default=[], metavar="NAME=V1,V2", help="grid axes (Cartesian product)")
    p.add_argument("--monte-carlo", type=int, default=0, metavar="N", help="number of random samples")
    p.add_argument("--seed", type=int, default=0, help="seed of the Monte Carlo design (default 0)")
    for kind, meaning in (("uniform", "NAME=LOW,HIGH"), ("normal", "NAME=MEAN,STD"), ("integers", "NAME=LOW,HIGH"),
                          ("choice", "NAME=A,B,...")):
        p.add_argument(f"--{kind}", action="append", default=[], metavar=meaning,
                       help=f"Monte Carlo: {kind} distribution (repeatable)")
    p.add_argument("--hydro-uncertainty", type=float, default=0.0, metavar="A",
                   help="Monte Carlo: multiply each plant C_xu, C_zw, C_zq, C_mw, C_mq by an independent "
                        "factor uniform in [1-A, 1+A] (controller model nominal)")
    p.add_argument("--stop-time", type=float, default=100.0, help="stop time (s, default 100)")
    p.add_argument("--step", type=float, default=0.05, help="communication step (s, default 0.05)")
    p.add_argument("--monolithic", action="store_true", help="in-process run instead of the co-simulation")
    p.add_argument("--ssp", type=Path, default=None, help="system.ssp of the co-simulation (default build/system.ssp)")
    p.add_argument("-o", "--output", type=Path, default=Path("build/sweep.parquet"),
                   help="Parquet table of run metrics (default build/sweep.parquet)")
    p.add_argument("--trajectories", type=Path, default=None, metavar="DIR",
                   help="also write each run's trajectory to DIR/<run_id>.parquet")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--scheduler", default=None, metavar="ADDRESS", help="address of an existing Dask scheduler")
    where.add_argument("--workers", type=int, default=None,
                       help="workers of the embedded LocalCluster (default: one per core)")
    where.add_argument("--serial", action="store_true", help="run in this process, no Dask")
    p.add_argument("--worker-start", choices=("fork", "spawn", "forkserver"), default=None,
                   help="how the embedded LocalCluster starts its workers (default: fork on Linux, after this "
                        "process has loaded the FMUs; else Dask's distributed.worker.multiprocessing-method)")
    p.add_argument("--runs-per-task", type=int, default=None, metavar="N",
                   help="runs per Dask task, executed one after another on one worker (default: enough to "
                        "give each worker thread about two tasks, at most 20,000 macro steps per task)")
    p.add_argument("--retry-failed", action="store_true", help="run again the runs recorded as failed")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--plot", type=Path, default=None, metavar="FILE", help="box plot of a metric's distribution")
    p.add_argument("--plot-metric", default="max_abs_altitude_error", help="metric of --plot")
    p.add_argument("--plot-by", nargs="+", default=None, metavar="NAME",
                   help="group --plot by these parameters (default: the grid parameters)")
    p.set_defaults(func=run)


def run(args) -> int:
    from .. import sweep

    try:
        if args.workers is not None and args.workers < 1:
            raise sweep.SweepError(f"--workers {args.workers}: must be >= 1")
        if args.worker_start and (args.serial or args.scheduler):
            raise sweep.SweepError("--worker-start applies to the embedded cluster only, not with --serial or "
                                   "--scheduler")
        if args.runs_per_task is not None and args.runs_per_task < 1:
            raise sweep.SweepError(f"--runs-per-task {args.runs_per_task}: must be >= 1")
        if args.runs_per_task is not None and args.serial:
            raise sweep.SweepError("--runs-per-task applies to Dask only, not with --serial")
        from ..master import check_timing

        # what simulate refuses is refused here, before the first run (not recorded as failed runs)
        check_timing(args.stop_time, args.step, labels=("--stop-time", "--step", "output interval"))
        points = sweep.grid_points(args.grid)
        samples = None
        distributions = [sweep.parse_distribution(kind, text) for kind in ("uniform", "normal", "integers", "choice")
                         for text in getattr(args, kind)]
        if (distributions or args.hydro_uncertainty) and not args.monte_carlo:
            raise sweep.SweepError("distributions and --hydro-uncertainty need --monte-carlo N")
        if args.monte_carlo and not (distributions or args.hydro_uncertainty):
            raise sweep.SweepError(f"--monte-carlo {args.monte_carlo} draws nothing: give a distribution "
                                   "(--uniform, --normal, --integers, --choice) or --hydro-uncertainty")
        if args.monte_carlo:
            base = sweep.read_ssv(sweep.scenario_path(args.scenario, args.scenario_dir))
            samples = sweep.monte_carlo_samples(args.monte_carlo, args.seed, distributions, args.hydro_uncertainty,
                                                base)
        ssp = args.ssp or sweep.DEFAULT_SSP
        if not args.monolithic and not Path(ssp).is_file():
            raise sweep.SweepError(f"{ssp} not found: run 'auv-cosim build' first, or use --monolithic")
        specs = sweep.make_specs(args.scenario, points, args.stop_time, args.step, args.monolithic, ssp,
                                 args.trajectories, args.scenario_dir, samples)
        warning = sweep.speed_warning(specs)
        if warning:
            sys.stderr.write(f"auv-cosim sweep: warning: {warning}\n")
        table = sweep.ResultTable(args.output)
        counts = sweep.run_sweep(specs, table, workers=args.workers, scheduler=args.scheduler, serial=args.serial,
                                 progress=not args.no_progress, retry_failed=args.retry_failed,
                                 start_method=args.worker_start, runs_per_task=args.runs_per_task)
        if counts["stale"]:
            sys.stdout.write(f"dropped {counts['stale']} row(s) of the same runs by another model or scenario "
                             f"file from {args.output}\n")
        sys.stdout.write(f"{counts['total']} runs: {counts['skipped']} already done, {counts['ok']} ok, "
                         f"{counts['failed']} failed in {counts['wall_time_s']:.1f} s (start-up "
                         f"{counts['startup_s']:.1f} s, runs {counts['execute_s']:.1f} s, shutdown "
                         f"{counts['shutdown_s']:.1f} s) -> {args.output}\n")
        wanted = {s.run_id for s in specs}
        failed = [r for r in table.rows if r.get("status") != "ok" and r["run_id"] in wanted]
        for row in failed[:5]:
            sys.stdout.write(f"  failed {row['run_id']} {row.get('parameters', '')}: {row.get('error', '')}\n")
        if args.plot:
            path = sweep.plot_distributions(table.frame(), args.plot, args.plot_metric, args.plot_by)
            sys.stdout.write(f"plot -> {path}\n")
    except sweep.SweepError as exc:
        raise UserError(str(exc)) from None
    except OSError as exc:
        raise UserError(f"cannot connect or write: {exc}") from None
    return 0
