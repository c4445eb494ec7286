"""``auv-cosim scenarios``: list the scenario parameter sets of an SSP or of a source directory."""

from __future__ import annotations

import os
import tempfile

from ..errors import UserError


def register(subparsers) -> None:
    p = subparsers.add_parser("scenarios", help="list the scenarios (SSV parameter sets) with their descriptions",
                              description=__doc__)
    p.add_argument("path", nargs="?", default=None, metavar="SSP",
                   help=".ssp archive, extracted SSP, or source directory such as ssp/ "
                        "(default build/system.ssp if it exists, else the repository's ssp/)")
    p.set_defaults(func=run)


def load(path: str | None) -> tuple[str, dict, str | None]:
    """``(path, {name: ParameterSet}, default set name)`` of an SSP or a source directory."""
    from ..ssp_files import SSD_NAME, open_ssp, read_ssd, scenarios_in, scenarios_in_directory

    if path is None:
        from auv_cosim.scenarios import DEFAULT_DIRECTORY

        path = "build/system.ssp" if os.path.isfile("build/system.ssp") else os.path.dirname(DEFAULT_DIRECTORY)
    source_dir = os.path.isdir(path) and (os.path.isdir(os.path.join(path, "scenarios"))
                                          or not os.path.isfile(os.path.join(path, SSD_NAME)))
    if source_dir:  # ssp/ (SSD source + scenarios/) or a plain directory of SSV files
        scenarios = scenarios_in_directory(path)
        return path, scenarios, None
    with tempfile.TemporaryDirectory(prefix="auv_cosim_") as workdir:
        system = read_ssd(open_ssp(path, workdir))
        return path, scenarios_in(system), system.default_set_name


def run(args) -> int:
    path, scenarios, default = load(args.path)
    if not scenarios:
        raise UserError(f"{path}: no scenario SSV files found")
    width = max(len(n) for n in scenarios)
    for name, pset in scenarios.items():
        mark = " (default)" if name == default else ""
        print(f"{name:<{width}}  {pset.description}{mark}")
    return 0
