"""``auv-cosim validate``: FMI checks on the built FMUs and SSP checks on the system (fmpy validate + SSP 1.0 schema)."""

from __future__ import annotations

import glob
import os
import tempfile
import zipfile

from ..errors import UserError


def register(subparsers) -> None:
    p = subparsers.add_parser("validate", help="check the built FMUs (FMI 2.0) and system.ssp (SSP 1.0)",
                              description=__doc__)
    p.add_argument("path", nargs="?", default="build", metavar="BUILD_DIR",
                   help="build directory (every *.fmu and *.ssp below it) or one .fmu / .ssp file (default build/)")
    p.set_defaults(func=run)


def fmu_problems(path: str) -> list[str]:
    from fmpy.validation import validate_fmu

    from ..archives import check_archive, parse_xml

    try:
        check_archive(path, "FMU")  # names and sizes first: fmpy reads what it is given
        with zipfile.ZipFile(path) as zf:
            if "modelDescription.xml" not in zf.namelist():
                return [f"{path}: not an FMU: the archive has no modelDescription.xml at its root"]
            with tempfile.TemporaryDirectory(prefix="auv_cosim_md_") as tmp:
                zf.extract("modelDescription.xml", tmp)
                parse_xml(os.path.join(tmp, "modelDescription.xml"), "FMU model description")
    except UserError as exc:
        return [str(exc)]
    try:
        return [f"{path}: {p}" for p in validate_fmu(path)]
    except Exception as exc:  # fmpy raises for archives it cannot open
        return [f"{path}: {exc}"]


def ssp_problems(path: str) -> list[str]:
    """Schema, structure and FMU checks of an SSP; also whether fmpy's read_ssd loads it."""
    from ..archives import check_archive, parse_xml
    from ..master import check_connections
    from ..ssp_files import SSD_NAME, SSD_SCHEMA, SSV_SCHEMA, open_ssp, read_ssd, reported_as, schema_problems
    from .info import component_description

    problems = []
    with tempfile.TemporaryDirectory(prefix="auv_cosim_") as workdir:
        directory = os.path.join(workdir, "ssp")
        try:
            if not os.path.isdir(path):
                check_archive(path, "SSP")  # every member, used or not: fmpy.ssp reads them all below
            directory = open_ssp(path, directory)
        except UserError as exc:
            return [str(exc)]
        with reported_as(path, directory):
            try:
                ssd = os.path.join(directory, SSD_NAME)
                problems += schema_problems(parse_xml(ssd, SSD_NAME), SSD_SCHEMA, ssd)
                for ssv in sorted(glob.glob(os.path.join(directory, "resources", "*.ssv"))):
                    try:
                        problems += schema_problems(parse_xml(ssv, "SSV parameter set"), SSV_SCHEMA, ssv)
                    except UserError as exc:
                        problems.append(str(exc))
                if problems:
                    return [p.replace(os.path.normpath(directory), os.path.normpath(path)) for p in problems]
                system = read_ssd(directory)
                descriptions = {}
                for i, c in enumerate(system.components):
                    fmu = system.fmu_path(c)
                    if not os.path.isfile(fmu):
                        problems.append(f"{path}: component {c.name}: {c.source} is missing")
                        continue
                    fmu_found = fmu_problems(fmu)
                    problems += fmu_found
                    if not fmu_found:
                        descriptions[c.name] = component_description(system, c, os.path.join(workdir, f"fmu_{i}"))
                if len(descriptions) == len(system.components):
                    check_connections(system, descriptions)
            except UserError as exc:
                problems.append(str(exc))
        problems = [p.replace(os.path.normpath(directory), os.path.normpath(path)) for p in problems]
    if os.path.isfile(path) and not problems:
        with zipfile.ZipFile(path) as zf:
            is_fmu = "modelDescription.xml" in zf.namelist()
        if is_fmu:  # the system SSP is an FMU at the same time
            problems += fmu_problems(path)
        try:
            from fmpy.ssp.ssd import read_ssd as fmpy_read_ssd

            fmpy_read_ssd(path)
        except Exception as exc:
            problems.append(f"{path}: fmpy.ssp cannot read it: {str(exc).splitlines()[0]}")
    return problems


def run(args) -> int:
    path = args.path
    problems = []
    if os.path.isdir(path) and not os.path.isfile(os.path.join(path, "SystemStructure.ssd")):
        fmus = sorted(glob.glob(os.path.join(path, "**", "*.fmu"), recursive=True))
        ssps = sorted(glob.glob(os.path.join(path, "**", "*.ssp"), recursive=True))
        if not fmus and not ssps:
            raise UserError(f"{path}: no .fmu or .ssp files to validate (run `auv-cosim build` first)")
        for f in fmus:
            problems += fmu_problems(f)
        for s in ssps:
            problems += ssp_problems(s)
        checked = len(fmus) + len(ssps)
    elif path.endswith(".fmu"):
        if not os.path.lexists(path):
            raise UserError(f"{path}: no such FMU")
        problems, checked = fmu_problems(path), 1
    else:
        problems, checked = ssp_problems(path), 1
    if problems:
        for p in problems:
            print(p)
        print(f"{len(problems)} problem(s) found in {checked} file(s).")
        return 1
    print("No problems found.")
    return 0
