"""``auv-cosim info``: components, parameters, connections and scenarios of an SSP."""

from __future__ import annotations

import os
import tempfile


def register(subparsers) -> None:
    p = subparsers.add_parser("info", help="show the components, connections and scenarios of an SSP",
                              description=__doc__)
    p.add_argument("ssp", nargs="?", default="build/system.ssp", metavar="SSP",
                   help=".ssp archive or extracted directory (default build/system.ssp)")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..master import check_connections
    from ..ssp_files import open_ssp, read_ssd, reported_as, scenarios_in

    with tempfile.TemporaryDirectory(prefix="auv_cosim_") as workdir:
        directory = open_ssp(args.ssp, os.path.join(workdir, "ssp"))
        with reported_as(args.ssp, directory):
            system = read_ssd(directory)
            descriptions = {c.name: component_description(system, c, os.path.join(workdir, f"fmu_{i}"))
                            for i, c in enumerate(system.components)}
            check_connections(system, descriptions)
            scenarios = scenarios_in(system)
        _print(args, system, descriptions, scenarios)
    return 0


def component_description(system, component, directory: str):
    """fmpy's model description of a component's FMU, or one :class:`UserError` naming the SSP and the FMU."""
    from ..archives import read_fmu
    from ..errors import UserError

    path = system.fmu_path(component)
    if not os.path.lexists(path):
        raise UserError(f"{system.path}: component {component.name!r}: FMU {component.source} does not exist "
                        "in the SSP")
    try:
        return read_fmu(path, directory)
    except UserError as exc:
        raise UserError(f"{system.path}: component {component.name!r}: {exc}") from None


def _print(args, system, descriptions, scenarios) -> None:
    """The lines of ``auv-cosim info``."""
    print(f"SSP          {args.ssp}")
    print(f"System       {system.name}: {len(system.components)} components, {len(system.connections)} connections")
    print(f"Experiment   stop time {system.stop_time if system.stop_time is not None else 'not set'} s, "
          f"step {system.step_size if system.step_size is not None else 'not set'} s")
    print("Components (master order):")
    for c in system.components:
        md = descriptions[c.name]
        kinds = {}
        for v in md.modelVariables:
            kinds[v.causality] = kinds.get(v.causality, 0) + 1
        bound = sum(1 for p in system.bindings if p.name.startswith(c.name + "."))
        print(f"  {c.name:<11} {c.source}  FMI {md.fmiVersion}, {kinds.get('parameter', 0)} parameters "
              f"({bound} bound), {kinds.get('input', 0)} inputs, {kinds.get('output', 0)} outputs"
              f"  [{md.generationTool or ''}]")
    print("Connections:")
    for k in system.connections:
        print(f"  {k}")
    default = system.default_set_name
    print(f"Scenarios    {len(scenarios)} (bound by the SSD: {default or 'none'}): {', '.join(scenarios)}")
