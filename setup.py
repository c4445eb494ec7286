"""Build of the optional C extension orchestrator._stepper and of the data the installed package ships
(everything else is in pyproject.toml).

``optional=True``: without a C compiler the install still succeeds and the
master steps the FMUs in Python (orchestrator/master.py, same results).

The commands need files that are not modules: the FMU scripts, their adapter
and the native C sources (``fmus/``), the SSD and the scenarios (``ssp/``) and
the stored references (``tests/reference/*_ref.{csv,opt}``, for ``auv-cosim
regress``).  A wheel (or ``pip install .``) carries copies of them as
``orchestrator/_shipped/{fmus,ssp,reference}``, where
``orchestrator/resources.py`` finds them when there is no checkout; an
editable install (``pip install -e .``) reads the checkout's own files.
"""

import shutil
from pathlib import Path

from setuptools import Extension, setup
from setuptools.command.build_py import build_py

HERE = Path(__file__).resolve().parent
#: destination under orchestrator/_shipped -> (source directory of the checkout, glob patterns in it)
SHIPPED = {
    "fmus": ("fmus", ("common/auv_fmu_adapter.py", "common/native/*.c", "common/native/*.h", "*/auv_*_fmu.py",
                      "*/documentation/**/*", "*/native/*.c", "*/native/*.h")),
    "ssp": ("ssp", ("SystemStructure.ssd", "scenarios/*.ssv")),
    "reference": ("tests/reference", ("*_ref.csv", "*_ref.opt")),
}


def shipped_files() -> dict:
    """``{path under orchestrator/_shipped: source file}`` of :data:`SHIPPED`."""
    out = {}
    for destination, (source, patterns) in SHIPPED.items():
        root = HERE / source
        for pattern in patterns:
            for path in sorted(root.glob(pattern)):
                if path.is_file() and "__pycache__" not in path.parts:
                    out[f"{destination}/{path.relative_to(root).as_posix()}"] = path
    return out


class build_py_with_data(build_py):
    """build_py, then the data files of :data:`SHIPPED` into ``orchestrator/_shipped`` of the build."""

    def run(self):
        super().run()
        if getattr(self, "editable_mode", False):  # pip install -e .: resources.py reads the checkout
            return
        target = Path(self.build_lib) / "orchestrator" / "_shipped"
        shutil.rmtree(target, ignore_errors=True)
        files = shipped_files()
        if not any(name.startswith("ssp/") for name in files):
            raise RuntimeError(f"no ssp/ beside {HERE / 'setup.py'}: the package would ship no scenarios")
        for name, source in files.items():
            destination = target / name
            destination.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(source, destination)


# setuptools' own build tree goes to build/setuptools: build/ itself is where `auv-cosim build` writes.
setup(ext_modules=[Extension("orchestrator._stepper", sources=["orchestrator/_stepper.c"], optional=True)],
      cmdclass={"build_py": build_py_with_data}, options={"build": {"build_base": "build/setuptools"}})
