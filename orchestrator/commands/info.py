"""``auv-cosim info``: components, parameters, connections and scenarios of an SSP.

Examples::

    auv-cosim info build/system.ssp
    auv-cosim info build/system.ssp --parameters          # every parameter: default, unit, description
    auv-cosim info build/system.ssp --parameters --json   # the same as JSON

A parameter is set with ``--start-values <component>.<name> VALUE`` (or the
bare name for every component that has it, e.g. ``u0 3``); the column
``bound`` is the value the SSD binds (its default scenario, fig07), which a
run without ``--scenario`` applies over the FMU's default.
"""

from __future__ import annotations

import json
import os
import tempfile


def register(subparsers) -> None:
    import argparse

    p = subparsers.add_parser("info", help="show the components, parameters, connections and scenarios of an SSP",
                              description=__doc__.split("\n")[0], epilog=__doc__.split("\n", 2)[2],
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("ssp", nargs="?", default="build/system.ssp", metavar="SSP",
                   help=".ssp archive or extracted directory (default build/system.ssp)")
    p.add_argument("--parameters", action="store_true",
                   help="list every parameter of each component: type, default, bound value, unit, description")
    p.add_argument("--json", action="store_true", help="print the information as one JSON document")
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
        if args.json:
            print(json.dumps(info_document(args.ssp, system, descriptions, scenarios, args.parameters), indent=1))
        else:
            _print(args, system, descriptions, scenarios)
            if args.parameters:
                _print_parameters(system, descriptions)
    return 0


def parameter_rows(system, component, description) -> list[dict]:
    """One dict per parameter of ``component``'s FMU, in the model description's order: name, FMI type,
    default (the FMU's start value, typed), bound (the SSD's value, or None), unit, description."""
    bound = {p.name.partition(".")[2]: p.value for p in system.bindings if p.name.startswith(component + ".")}
    rows = []
    for v in description.modelVariables:
        if v.causality != "parameter":
            continue
        rows.append({"name": v.name, "type": v.type, "default": _typed(v.start, v.type),
                     "bound": _typed(bound[v.name], v.type) if v.name in bound else None,
                     "unit": v.unit or (v.declaredType.unit if getattr(v, "declaredType", None) is not None
                                        and getattr(v.declaredType, "unit", None) else ""),
                     "description": v.description or ""})
    return rows


def _typed(text, fmi_type: str):
    """A start or bound value (text in the XML) as its JSON type."""
    if text is None:
        return None
    try:
        if fmi_type == "Real":
            return float(text)
        if fmi_type in ("Integer", "Enumeration"):
            return int(text)
        if fmi_type == "Boolean":
            return str(text).strip().lower() in ("true", "1")
    except (TypeError, ValueError):
        pass
    return str(text)


def info_document(path, system, descriptions, scenarios, parameters: bool) -> dict:
    """What ``auv-cosim info --json`` prints."""
    components = []
    for c in system.components:
        md = descriptions[c.name]
        entry = {"name": c.name, "source": c.source, "fmi_version": md.fmiVersion,
                 "generation_tool": md.generationTool or "",
                 "inputs": [v.name for v in md.modelVariables if v.causality == "input"],
                 "outputs": [v.name for v in md.modelVariables if v.causality == "output"]}
        if parameters:
            entry["parameters"] = parameter_rows(system, c.name, md)
        components.append(entry)
    return {"ssp": str(path), "system": system.name, "stop_time": system.stop_time, "step_size": system.step_size,
            "components": components, "connections": [str(k) for k in system.connections],
            "default_scenario": system.default_set_name,
            "scenarios": {name: pset.description for name, pset in scenarios.items()}}


def _print_parameters(system, descriptions) -> None:
    """The table of ``--parameters``: per component, one line per parameter."""
    for c in system.components:
        rows = parameter_rows(system, c.name, descriptions[c.name])
        print(f"Parameters of {c.name} ({len(rows)}; set as {c.name}.<name>):")
        if not rows:
            continue
        text = [(r["name"], r["type"], _shown(r["default"]), "" if r["bound"] is None else _shown(r["bound"]),
                 r["unit"], r["description"]) for r in rows]
        header = ("name", "type", "default", "bound", "unit", "description")
        widths = [max(len(header[i]), *(len(t[i]) for t in text)) for i in range(5)]
        print("  " + "  ".join(h.ljust(w) for h, w in zip(header, widths)) + "  " + header[5])
        for t in text:
            print("  " + "  ".join(v.ljust(w) for v, w in zip(t, widths)) + "  " + t[5])
    owners = [c.name for c in system.components
              if any(v.name == "u0" and v.causality == "parameter" for v in descriptions[c.name].modelVariables)]
    if len(owners) > 1:
        print(f"A bare name sets every component that has it: --start-values u0 3 sets {', '.join(owners)} "
              "(plant.u0 alone is only the initial speed)")


def _shown(value) -> str:
    return f"{value!r}" if isinstance(value, str) else f"{value:g}" if isinstance(value, float) else str(value)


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
