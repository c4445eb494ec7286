"""``auv-cosim info``: components, parameters, connections and scenarios of an SSP."""

from __future__ import annotations

import tempfile


def register(subparsers) -> None:
    p = subparsers.add_parser("info", help="show the components, connections and scenarios of an SSP",
                              description=__doc__)
    p.add_argument("ssp", nargs="?", default="build/system.ssp", metavar="SSP",
                   help=".ssp archive or extracted directory (default build/system.ssp)")
    p.set_defaults(func=run)


def run(args) -> int:
    from fmpy import read_model_description

    from ..master import check_connections
    from ..ssp_files import open_ssp, read_ssd, scenarios_in

    with tempfile.TemporaryDirectory(prefix="auv_cosim_") as workdir:
        system = read_ssd(open_ssp(args.ssp, workdir))
        descriptions = {c.name: read_model_description(system.fmu_path(c), validate=False) for c in system.components}
        check_connections(system, descriptions)
        scenarios = scenarios_in(system)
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
    return 0
