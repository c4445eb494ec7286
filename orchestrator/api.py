"""The Python API: run the closed loop from a script or a notebook, get a DataFrame and the plot.

Stable names (also importable from the package ``auv_cosim``)::

    from auv_cosim import simulate, list_scenarios, parameter_table

    run = simulate("fig09", u0=3)          # build/system.ssp, scenario fig09, every component's u0 = 3 m/s
    frame = run.to_pandas()                # index time (s), one column per signal (SI units)
    run.metrics()["max_abs_altitude_error"]
    run.plot()                             # the eight charts; a notebook shows the Figure inline

:func:`simulate` is :func:`orchestrator.master.run_ssp` (the ``auv-cosim
simulate`` of the CLI) with the rows kept in memory and no output file by
default; the SSP is unzipped and its FMUs loaded once per process, so a
second call costs the run itself.
"""

from __future__ import annotations

from pathlib import Path


def default_ssp() -> Path:
    """``build/system.ssp`` of the checkout, or of the current directory when installed (``auv-cosim build``)."""
    from .resources import build_dir

    return build_dir() / "system.ssp"


def simulate(scenario: str | None = None, *, ssp=None, stop_time: float | None = None,
             step_size: float | None = None, output_interval: float | None = None, start_values=None,
             monolithic: bool = False, replace: dict | None = None, output_file: str | None = None,
             progress: bool = False, **parameters):
    """Run one scenario of an SSP and return its recorded signals.

    Parameters
    ----------
    scenario : str, optional
        A scenario of the SSP (``auv-cosim scenarios``: ``fig03`` ... ``fig33``, ``fw_*``, ``fault_*``,
        ``nmpc_*``, ``prop_*``); default: the set the SSD binds (fig07, the headline).
    ssp : str or path, optional
        The ``.ssp`` archive or extracted directory; default :func:`default_ssp`.
    stop_time, step_size, output_interval : float, optional
        s; defaults 100 s and 0.05 s (the SSD's), the interval one step.
    start_values : mapping or sequence of (name, value), optional
        Overrides by ``<component>.<parameter>`` (``{"plant.slope": 0.3}``) or bare name.
    monolithic : bool
        The in-process reference loop instead of the FMUs (the same parameters; equal to rounding).
    replace : dict, optional
        ``{component: FMU path}`` run in place of the SSP's (e.g. the native controller).
    output_file : str, optional
        Also stream the rows to this CSV.
    progress : bool
        A progress bar on stderr for long runs.
    **parameters
        Bare-name overrides, applied to every component that has the parameter and after
        ``start_values``: ``u0=3`` is the operating speed of plant, estimator and controller,
        ``R_c=50`` the control weight of estimator and controller (``auv-cosim info SSP --parameters``
        lists them).

    Returns
    -------
    orchestrator.master.RunResult
        A dict of 1-D arrays (``"time"`` and every signal) with ``to_pandas()``, ``plot()``,
        ``metrics()``, ``summary``, ``settings``, ``parameters``, ``load_time_s``, ``step_time_s``.

    Raises
    ------
    orchestrator.errors.UserError
        Bad input (one message naming the file, parameter or value); its subclasses
        ``CollisionError`` and ``DivergenceError`` for a run that hit the floor or diverged.
    """
    from .errors import UserError
    from .master import run_ssp

    path = Path(ssp) if ssp is not None else default_ssp()
    if not path.exists():
        raise UserError(f"{path}: no such SSP; build it with `auv-cosim build` (or pass ssp=...)")
    pairs = list(start_values.items() if hasattr(start_values, "items") else (start_values or ()))
    pairs += list(parameters.items())
    return run_ssp(str(path), scenario=scenario, start_values=pairs, stop_time=stop_time, step_size=step_size,
                   output_interval=output_interval, output_file=output_file, monolithic=monolithic,
                   progress=progress, keep_results=True, replace=replace)


def list_scenarios(ssp=None) -> dict:
    """``{name: caption}`` of the SSP's scenarios (default :func:`default_ssp`), as ``auv-cosim scenarios``."""
    from .commands.scenarios import load

    _path, scenarios, _default = load(str(ssp if ssp is not None else default_ssp()))
    return {name: pset.description for name, pset in scenarios.items()}


def parameter_table(ssp=None):
    """Every parameter of every component of the SSP as a ``pandas.DataFrame`` (as ``auv-cosim info
    --parameters``): component, name, type, default, bound (the SSD's value), unit, description."""
    import os
    import tempfile

    import pandas as pd

    from .commands.info import component_description, parameter_rows
    from .ssp_files import open_ssp, read_ssd, reported_as

    path = str(ssp if ssp is not None else default_ssp())
    rows = []
    with tempfile.TemporaryDirectory(prefix="auv_cosim_") as workdir:
        directory = open_ssp(path, os.path.join(workdir, "ssp"))
        with reported_as(path, directory):
            system = read_ssd(directory)
            for i, c in enumerate(system.components):
                md = component_description(system, c, os.path.join(workdir, f"fmu_{i}"))
                rows += [{"component": c.name, **row} for row in parameter_rows(system, c.name, md)]
    return pd.DataFrame(rows, columns=["component", "name", "type", "default", "bound", "unit", "description"])
