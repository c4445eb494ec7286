"""Helpers shared by the tests of the native FMUs (tests/test_native_*.py)."""

from __future__ import annotations

import re
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET


def scalar_variables(path: Path) -> dict:
    """``{name: (value reference, type tag, causality, variability, unit, start, description)}`` of an FMI 2.0 FMU."""
    with zipfile.ZipFile(path) as zf:
        root = ET.fromstring(zf.read("modelDescription.xml"))
    out = {}
    for v in root.iter("ScalarVariable"):
        node = next(iter(v))
        out[v.get("name")] = (int(v.get("valueReference")), node.tag, v.get("causality"), v.get("variability"),
                              node.get("unit"), node.get("start"), v.get("description"))
    return out


def native_scenarios() -> tuple[list, dict]:
    """(names of the scenarios the native FMUs run, {name: regex of the error the native build refuses it with}).

    The native build has no NMPC (``controller.kind = nmpc``, docs/native_fmus.md): it refuses it at
    initialisation.  The propeller-moment model (``propeller_moment_model = 1``, prop_line and
    prop_sinusoid) it runs.
    """
    from auv_cosim.scenarios import load_scenarios

    nmpc = re.escape("controller kind 'nmpc' is not one of lqg_ltr, fw_lqg")
    runs, refused = [], {}
    for name, (_caption, values) in sorted(load_scenarios().items()):
        if values["controller"].get("kind") == "nmpc":
            refused[name] = nmpc
        else:
            runs.append(name)
    return runs, refused


def linux_binary(path: Path, tmp_path: Path) -> Path:
    """The FMU's Linux shared library, extracted into ``tmp_path``."""
    with zipfile.ZipFile(path) as zf:
        member = next(n for n in zf.namelist() if n.startswith("binaries/") and n.endswith(".so"))
        tmp_path.mkdir(parents=True, exist_ok=True)
        target = tmp_path / Path(member).name
        target.write_bytes(zf.read(member))
    return target


def rows_or_collision(ssp, scenario: str, replace, extracted, out_file: Path):
    """(rows as a DataFrame, collision message or None) of a co-simulation run; rows kept up to a collision
    (the CLI's exit 3) as the report keeps them."""
    import pandas as pd

    from orchestrator.errors import CollisionError
    from orchestrator.master import run_ssp

    try:
        run_ssp(str(ssp), scenario=scenario, replace=replace, progress=False, extracted=extracted,
                output_file=str(out_file), keep_results=False)
        return pd.read_csv(out_file), None
    except CollisionError as exc:
        return pd.read_csv(str(out_file) + ".partial"), str(exc).split(" (")[0]


#: fmi2Error and fmi3Error
FMI_ERROR = 3


class CheckedCalls:
    """The FMI-misuse probes' checks, for a harness with ``messages``: ``[(status, category, text)]`` logged
    by the instance (tests/test_fmi_misuse.py, tests/test_native_fmi_misuse.py)."""

    messages: list

    @staticmethod
    def status(function, *args, **kwargs) -> int:
        """The status of a call: 0 (OK) or what fmpy raised."""
        from fmpy.fmi1 import FMICallException

        try:
            function(*args, **kwargs)
        except FMICallException as e:
            return e.status
        return 0

    def refused(self, function, *args, pattern: str, **kwargs) -> str:
        """The call gives Error with a logged error whose text matches ``pattern``; returns the text."""
        before = len(self.messages)
        status = self.status(function, *args, **kwargs)
        assert status == FMI_ERROR, f"status {status}, messages {self.messages[before:]}"
        new = self.messages[before:]
        assert new, "no message logged"
        level, category, text = new[-1]
        assert level == FMI_ERROR and category == "logStatusError", new[-1]
        assert re.search(pattern, text), f"{text!r} does not match {pattern!r}"
        return text
