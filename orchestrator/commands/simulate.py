"""``auv-cosim simulate``: run the closed loop of an SSP with the project's master (fmpy-like options).

Examples::

    auv-cosim simulate build/system.ssp
    auv-cosim simulate build/system.ssp --scenario fig08 --stop-time 50 --plot build/fig08.png
    auv-cosim simulate --start-values plant.slope 0.3 controller.R_c 10 --output-file out.csv
"""

from __future__ import annotations

import argparse
import math
import sys

from ..errors import UserError

DEFAULT_SSP = "build/system.ssp"
DEFAULT_OUTPUT = "build/results/{scenario}.csv"
#: Rows a --plot keeps at most (decimated uniformly): 8 charts of 20,000 points, whatever the run's length.
PLOT_ROWS = 20_000


def register(subparsers) -> None:
    p = subparsers.add_parser("simulate", help="run the closed loop of an SSP (Gauss-Seidel master over the FMUs)",
                              description=__doc__.split("\n")[0], epilog=__doc__.split("\n", 2)[2],
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("ssp", nargs="?", default=DEFAULT_SSP, metavar="SSP",
                   help=f".ssp archive or extracted directory (default {DEFAULT_SSP})")
    p.add_argument("--scenario", default=None, metavar="NAME",
                   help="scenario parameter set in the SSP (default: the SSD's bound set, fig07); see `auv-cosim scenarios`")
    p.add_argument("--stop-time", type=float, default=None, help="stop time in s (default: the SSD's, 100)")
    p.add_argument("--step-size", type=float, default=None, help="communication step in s (default: the SSD's, 0.05)")
    p.add_argument("--output-interval", type=float, default=None,
                   help="interval of the recorded rows in s, a whole number of steps (default: the step size)")
    p.add_argument("--start-values", nargs="+", default=[], metavar="NAME VALUE",
                   help="parameter overrides as pairs <component>.<parameter> VALUE, e.g. plant.slope 0.3")
    p.add_argument("--output-file", default=None,
                   help="CSV of the recorded signals (default build/results/<scenario>.csv)")
    p.add_argument("--plot", default=None, metavar="FILE", help="write the eight charts of the run to FILE (.png, .pdf, .svg)")
    p.add_argument("--monolithic", action="store_true",
                   help="run the in-process reference loop (same parameters, no FMI) instead of the FMUs")
    p.add_argument("--replace", action="append", default=[], metavar="COMPONENT=FMU",
                   help="run FMU in place of the SSP's component (variables matched by name), e.g. "
                        "controller=build/native/controller.fmu; repeatable")
    p.add_argument("--real-time", nargs="?", type=float, const=1.0, default=None, metavar="FACTOR",
                   help="pace the macro steps against the wall clock (1.0 = real time, the default FACTOR; "
                        "2 = twice as fast) and report overruns (count, worst lateness)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def start_value_pairs(tokens: list[str]) -> list[tuple[str, str]]:
    if len(tokens) % 2:
        raise UserError(f"--start-values takes NAME VALUE pairs; {tokens[-1]!r} has no value")
    return list(zip(tokens[0::2], tokens[1::2]))


def replacement_map(items: list[str]) -> dict:
    """``{component: path}`` from ``--replace COMPONENT=FMU`` arguments."""
    out = {}
    for item in items:
        component, sep, path = item.partition("=")
        if not sep or not component or not path:
            raise UserError(f"--replace {item!r}: expected COMPONENT=FMU, e.g. controller=build/native/controller.fmu")
        if component in out:
            raise UserError(f"--replace: component {component!r} given twice")
        out[component] = path
    return out


def duration(seconds: float) -> str:
    """A wall time for the summary: ``1.23 s``, or ``4.1 ms`` below 0.1 s (a short or native run's stepping
    is a few ms, which two decimals of a second would print as 0.00 s)."""
    return f"{seconds:.2f} s" if seconds >= 0.1 else f"{1e3 * seconds:.1f} ms"


def summary_lines(result) -> list[str]:
    """The run's summary from the recorder's running figures (the rows need not be kept)."""
    m = result.summary
    s = result.settings
    return [
        f"scenario {result.scenario or 'default'}: {s.stop_time:g} s in steps of {s.step_size:g} s "
        f"({s.n_steps} steps): loading {duration(result.load_time_s)}, stepping {duration(result.step_time_s)} "
        f"(wall time {duration(result.wall_time_s)})",
        f"max |altitude error| {m.max_abs_altitude_error:.4f} m, RMS {m.rms_altitude_error:.4f} m, "
        f"final {m.final_altitude_error:+.4f} m",
        f"max |beta| {math.degrees(m.max_abs_beta):.2f} deg",
    ] + ([f"NMPC: {int(m.nmpc_fallbacks)} step(s) fell back to the LQ law; longest solve "
          f"{1e3 * m.max_solve_time:.1f} ms (over the recorded rows)"]
         if getattr(m, "max_solve_time", 0.0) > 0.0 else []) + (
        [result.pacing.summary_line()] if getattr(result, "pacing", None) is not None else [])


def plot_title(result, monolithic: bool = False) -> str:
    """The plot's title: the scenario's name and caption (as the report's figures have), wrapped."""
    import textwrap

    name = result.scenario or "default"
    title = f"{name}: {result.description}" if result.description else name
    return textwrap.fill(title + (" (monolithic)" if monolithic else ""), 120)


def run(args) -> int:
    from ..master import run_ssp

    pairs = start_value_pairs(args.start_values)
    for option, value in (("--output-file", args.output_file), ("--plot", args.plot)):
        if value is not None and not value.strip():
            raise UserError(f"{option} '': give a file name (or leave the option out)")
    if args.plot:
        from ..plotting import check_plot_path

        check_plot_path(args.plot)
    result = run_ssp(args.ssp, scenario=args.scenario, start_values=pairs, stop_time=args.stop_time,
                     step_size=args.step_size, output_interval=args.output_interval,
                     output_file=args.output_file or DEFAULT_OUTPUT, monolithic=args.monolithic,
                     progress=False if args.no_progress else None,
                     keep_results=bool(args.plot),  # the CSV streams to disk; rows kept only for the plot
                     max_kept_rows=PLOT_ROWS,  # a long run's plot is decimated, its memory bounded
                     replace=replacement_map(args.replace), other_outputs={"--plot": args.plot},
                     real_time=args.real_time)
    for line in summary_lines(result):
        print(line)
    print(f"results: {result.output_file}")
    if args.plot:
        from ..plotting import plot_run

        print(f"plot: {plot_run(result, args.plot, title=plot_title(result, args.monolithic), beta_max=result.beta_max)}")
    sys.stdout.flush()
    return 0
