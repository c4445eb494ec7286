"""``auv-cosim regress``: the scenario matrix against its stored references, with other FMUs swapped in.

Examples::

    auv-cosim regress                                            # the SSP's own FMUs, every scenario
    auv-cosim regress --replace controller=build/native/controller.fmu --junit build/regress.xml
    auv-cosim regress --replace controller=my.fmu --scenarios 'fig0*' fw_line --markdown build/regress.md
    auv-cosim regress --replace controller=my.fmu --tolerance reltol=inf max_abs_altitude_error=0.05 \\
        min_altitude=0.05 convergence_time=2                     # the report's metrics only, not trajectories
    auv-cosim regress --update                                   # after an intended change: rewrite what moved
"""

from __future__ import annotations

import argparse
import os
import sys

from ..errors import UserError
from .simulate import DEFAULT_SSP, replacement_map

EPILOG = """\
Each scenario runs for its reference's StopTime at its StepSize.  It passes when
every reference signal stays within RelTol (1 + max|reference|) at every
sample (RelTol from <scenario>_ref.opt), the report's maximum |altitude error|,
convergence time and clearance are within their tolerances of the reference's
(computed on the reference's 0.5 s grid) and it hits the floor exactly when the
reference does.  --tolerance NAME=VALUE: reltol (every signal), a signal name
(its RelTol) or max_abs_altitude_error / min_altitude (m) / convergence_time (s),
absolute; inf switches a check off.  A replaced component gets its own start
values, then the scenario's (it must have every parameter the scenarios set).
A scenario without a stored reference is skipped (--update writes one).
Exit 0: all pass; 1: a scenario fails or did not run; 2: bad input."""


def register(subparsers) -> None:
    p = subparsers.add_parser("regress", help="regression test: the scenario matrix against the stored references "
                                              "(with --replace'd FMUs), table, JUnit XML",
                              description=__doc__.split("\n")[0], epilog=__doc__.split("\n", 2)[2] + "\n" + EPILOG,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("ssp", nargs="?", default=DEFAULT_SSP, metavar="SSP",
                   help=f".ssp archive or extracted directory (default {DEFAULT_SSP})")
    p.add_argument("--replace", action="append", default=[], metavar="COMPONENT=FMU",
                   help="run FMU in place of the SSP's component (variables matched by name), e.g. "
                        "controller=build/native/controller.fmu; repeatable")
    p.add_argument("--scenarios", nargs="+", default=None, metavar="PATTERN",
                   help="scenario names or glob patterns (default: every scenario); see `auv-cosim scenarios`")
    p.add_argument("--tolerance", nargs="+", action="extend", default=[], metavar="NAME=VALUE",
                   help="tolerances instead of the defaults, e.g. reltol=1e-4 beta=1e-3 convergence_time=1")
    p.add_argument("--references", default=None, metavar="DIR",
                   help="directory of the <scenario>_ref.csv/.opt references (default: the shipped ones)")
    p.add_argument("--junit", default=None, metavar="FILE", help="write JUnit XML (one test case per scenario)")
    p.add_argument("--markdown", default=None, metavar="FILE",
                   help="write a Markdown summary with overlay plots of the failing scenarios")
    p.add_argument("--html", default=None, metavar="FILE",
                   help="write an HTML summary with overlay plots of the failing scenarios")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, default=None,
                       help="workers of the embedded Dask LocalCluster (default: one per core)")
    where.add_argument("--scheduler", default=None, metavar="ADDRESS",
                       help="address of an existing Dask scheduler (e.g. of `auv-cosim cluster`)")
    where.add_argument("--serial", action="store_true", help="run in this process, no Dask")
    p.add_argument("--update", action="store_true",
                   help="rewrite the references that moved (and write missing ones) from these runs")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def _writable(option: str, path: str | None) -> None:
    """Refuse now, not after the runs, an output file whose folder cannot be made."""
    if path is None:
        return
    directory = os.path.dirname(os.path.abspath(path))
    try:
        os.makedirs(directory, exist_ok=True)
    except OSError as exc:
        raise UserError(f"{option} {path}: cannot create its folder: {exc.strerror or exc}") from None
    if os.path.isdir(path) or not os.access(directory, os.W_OK):
        raise UserError(f"{option} {path}: not a writable file path")


def run(args) -> int:
    from .. import regress

    if args.workers is not None and args.workers < 1:
        raise UserError(f"--workers {args.workers}: must be >= 1")
    try:
        tolerances = regress.parse_tolerances(args.tolerance)
    except regress.RegressError as exc:
        raise UserError(str(exc)) from None
    if args.references is not None and not os.path.isdir(args.references) and not args.update:
        raise UserError(f"--references {args.references}: no such directory")
    for option in ("junit", "markdown", "html"):
        _writable(f"--{option}", getattr(args, option))
    result = regress.run_regression(args.ssp, replacement_map(args.replace), args.scenarios, tolerances,
                                    args.references, args.workers, args.scheduler, args.serial,
                                    progress=not args.no_progress and sys.stderr.isatty(), unreferenced=args.update)
    status = regress.update_references(result, args.references) if args.update else None
    print(regress.format_table(result.results, status))
    print()
    problems_shown = 4
    for r in result.failed:
        more = len(r.problems) - problems_shown
        print(f"{r.scenario}: " + "; ".join(r.problems[:problems_shown]) + (f"; ({more} more)" if more > 0 else ""))
    print(regress.summary_line(result))
    outputs = [(args.junit, lambda p: regress.write_junit(p, result), "JUnit XML"),
               (args.markdown, lambda p: regress.write_summary(p, result, "markdown"), "summary"),
               (args.html, lambda p: regress.write_summary(p, result, "html"), "summary")]
    for path, write, what in outputs:
        if path:
            try:
                print(f"{what}: {write(path)}")
            except OSError as exc:
                raise UserError(f"cannot write {path}: {exc.strerror or exc}") from None
    if status is not None:
        written = [n for n, s in status.items() if s in ("written", "new")]
        not_written = [n for n, s in status.items() if s.startswith("not written")]
        print(f"references: {len(written)} written ({', '.join(written) or 'none'}), "
              f"{sum(s == 'kept' for s in status.values())} unchanged within tolerance and kept"
              + (f", {len(not_written)} not written (the run failed: {', '.join(not_written)})" if not_written else "")
              + f" in {result.reference_directory}")
        sys.stdout.flush()
        return 1 if not_written else 0
    sys.stdout.flush()
    return 0 if result.passed else 1
