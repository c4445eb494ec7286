"""``auv-cosim build``: the component FMUs, their native C builds and ``system.ssp`` (an SSP that is also an FMU).

Writes ``<output-dir>/fmus/{plant,estimator,controller}.fmu`` (pythonfmu),
``<output-dir>/native/{plant,estimator,controller}.fmu`` and their
``*_fmi3.fmu`` (C99, no Python: FMI 2.0 and FMI 3.0 co-simulation, sources
inside; see docs/native_fmus.md) and
``<output-dir>/system.ssp``: ``SystemStructure.ssd``
at the root, the FMUs and the scenario SSV files under ``resources/``, and at
the same time an FMI 2.0 co-simulation FMU (``fmpy simulate build/system.ssp``
runs the headline scenario).  With all three components native, also
``<output-dir>/system-native.ssp``: the same SSD and scenarios over the native
FMUs.  See docs/system_ssp.md.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from ..resources import scenario_dir, ssd_source

#: ssp/ of the checkout or of the installed package (orchestrator/resources.py)
SSD_SOURCE = ssd_source()
SCENARIO_SOURCES = scenario_dir()


def register(subparsers) -> None:
    p = subparsers.add_parser("build", help="build the component FMUs and system.ssp (SSP + FMU)",
                              description=__doc__)
    p.add_argument("--output-dir", default="build", metavar="DIR",
                   help="where to write fmus/*.fmu and system.ssp (default: build)")
    p.set_defaults(func=run)


def _size(path: Path) -> str:
    return f"{path.stat().st_size / 1e6:.1f} MB"


#: What the build writes under --output-dir: directories and files (a file where a directory goes, or the
#: other way round, is refused before anything is built).
BUILD_DIRECTORIES = ("fmus", "native")
BUILD_FILES = ("system.ssp", "system-native.ssp", "fmus/plant.fmu", "fmus/estimator.fmu", "fmus/controller.fmu")


def check_output_dir(out_dir: Path) -> None:
    """--output-dir can hold the build: it and its subdirectories exist or can be made, are writable, and no
    file or directory is in the way of what the build writes; else one :class:`UserError`."""
    from ..errors import UserError

    if out_dir.exists() and not out_dir.is_dir():
        raise UserError(f"--output-dir {out_dir}: exists and is not a directory")
    for name in BUILD_DIRECTORIES:
        if (out_dir / name).exists() and not (out_dir / name).is_dir():
            raise UserError(f"--output-dir {out_dir}: {out_dir / name} is a file where the build writes a "
                            "directory; move it away")
    for name in BUILD_FILES:
        if (out_dir / name).is_dir():
            raise UserError(f"--output-dir {out_dir}: {out_dir / name} is a directory where the build writes a "
                            "file; move it away")
    try:
        for name in BUILD_DIRECTORIES:
            (out_dir / name).mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"--output-dir {out_dir}: cannot create it: {exc.strerror or exc}") from None
    import os

    for directory in (out_dir,) + tuple(out_dir / name for name in BUILD_DIRECTORIES):
        if not os.access(directory, os.W_OK | os.X_OK):
            raise UserError(f"--output-dir {out_dir}: {directory} is not writable")


def run(args) -> int:
    import zipfile

    from ..errors import UserError
    from ..fmu_build import build_fmus
    from ..native_build import NativeBuildError, build_native_fmus
    from ..system_build import build_system_ssp

    out_dir = Path(args.output_dir)
    check_output_dir(out_dir)
    started = time.perf_counter()
    fmus = build_fmus(out_dir / "fmus")
    for name, path in fmus.items():
        print(f"wrote {path}  ({name}, {_size(path)})")
    try:
        native = build_native_fmus(out_dir / "native")
    except NativeBuildError as exc:  # the compiler's own output first, for whoever changed the C sources
        print(exc, file=sys.stderr)
        raise UserError("native FMUs: the C compiler failed (its output above)") from None
    for name, path in native.items():
        with zipfile.ZipFile(path) as zf:
            platforms = sorted({n.split("/")[1] for n in zf.namelist() if n.startswith("binaries/")})
        print(f"wrote {path}  ({name}, native C, {', '.join(platforms)}, {_size(path)})")
    systems = {"system.ssp": fmus}
    if all(component in native for component in fmus):  # the whole loop native: the same SSD over the C FMUs
        systems["system-native.ssp"] = {component: native[component] for component in fmus}
    for file_name, components in systems.items():
        system = build_system_ssp(out_dir / file_name, components, SSD_SOURCE, SCENARIO_SOURCES)
        with zipfile.ZipFile(system) as zf:
            names = zf.namelist()
        scenarios = sorted(n[len("resources/"):-4] for n in names
                           if n.startswith("resources/") and n.endswith(".ssv") and n.count("/") == 1
                           and n[len("resources/"):-4] not in fmus)
        kind = "native C FMUs" if file_name != "system.ssp" else "FMUs"
        print(f"wrote {system}  (SSP with {len(components)} {kind} and {len(scenarios)} scenarios, "
              f"and an FMI 2.0 co-simulation FMU; {_size(system)})")
    warm_up_kernels(out_dir / "system.ssp")
    print(f"built in {time.perf_counter() - started:.1f} s; try: auv-cosim simulate {out_dir / 'system.ssp'}")
    return 0


#: Scenarios whose short runs compile every kernel a run of the matrix calls (the linear estimator and the
#: full EKF; the NMPC's kernels compile at its first run).
WARM_UP_SCENARIOS = ("fig03", "fig07")


def warm_up_kernels(system_ssp: Path) -> None:
    """Run each of :data:`WARM_UP_SCENARIOS` for one step through the new ``system.ssp``, so numba compiles
    the FMUs' kernels into its on-disk cache now (``~/.cache/auv-cosim``, per version of the library):
    otherwise the first ``auv-cosim simulate`` after a build paid 10-30 s of compilation."""
    from ..errors import UserError
    from ..master import ExtractedFmus, run_ssp

    started = time.perf_counter()
    extracted = ExtractedFmus()  # nothing of the build's FMUs kept loaded in this process afterwards
    try:
        for scenario in WARM_UP_SCENARIOS:
            run_ssp(str(system_ssp), scenario=scenario, stop_time=0.05, progress=False, keep_results=False,
                    extracted=extracted)
    except UserError as exc:  # the files are built; say why the first run will be slow, do not fail the build
        print(f"warning: the warm-up run of {system_ssp} failed ({exc}); the first run compiles the kernels",
              file=sys.stderr)
        return
    print(f"compiled kernels ready in {time.perf_counter() - started:.1f} s (numba's cache: the first run "
          "does not compile them)")
