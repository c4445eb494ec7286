"""What a process keeps between runs of one SSP: extraction, parsed SSD/SSV files, loaded FMUs; and what it
reads again: a file that changed."""

import shutil
import zipfile
from pathlib import Path

import fmpy.fmi2
import numpy as np

from orchestrator import archives, master, ssp_files
from orchestrator.master import ExtractedFmus, run_ssp


def _counting(monkeypatch, module, name):
    calls = []
    original = getattr(module, name)

    def counted(*args, **kwargs):
        calls.append(args)
        return original(*args, **kwargs)

    monkeypatch.setattr(module, name, counted)
    return calls


def test_a_repeated_run_reads_unzips_and_loads_nothing_again(packed_ssp, tmp_path, monkeypatch):
    archive = tmp_path / "system.ssp"
    shutil.copyfile(packed_ssp, archive)
    first = run_ssp(str(archive), scenario="fig08", stop_time=1.0, progress=False)
    extracted = _counting(monkeypatch, archives, "extract_members")
    parsed = _counting(monkeypatch, ssp_files, "_parse_xml")
    described = _counting(monkeypatch, archives, "read_fmu")
    constructed = _counting(monkeypatch, fmpy.fmi2.FMU2Slave, "__init__")
    again = run_ssp(str(archive), scenario="fig08", stop_time=1.0, progress=False)
    assert extracted == [] and parsed == []  # no member unzipped, no SSD or SSV parsed and validated again
    assert described == [] and constructed == []  # no model description read, no library loaded again
    for name in ("altitude", "beta", "w_hat", "nu"):
        np.testing.assert_array_equal(first[name], again[name])
    # and a run that shares nothing gives the very same numbers
    alone = run_ssp(str(archive), scenario="fig08", stop_time=1.0, progress=False, extracted=ExtractedFmus())
    np.testing.assert_array_equal(first["altitude"], alone["altitude"])


def _with_slope(src: Path, dst: Path, slope: str) -> Path:
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zout:
        for info in zin.infolist():
            data = zin.read(info.filename)
            if info.filename == "resources/fig07.ssv":
                data = data.replace(b'name="plant.slope"><ssv:Real value="0.5"',
                                    b'name="plant.slope"><ssv:Real value="' + slope.encode() + b'"')
            zout.writestr(info, data)
    return dst


def test_an_ssp_rewritten_in_place_is_read_again(packed_ssp, tmp_path):
    archive = tmp_path / "system.ssp"
    shutil.copyfile(packed_ssp, archive)
    before = run_ssp(str(archive), scenario="fig07", stop_time=5.0, monolithic=True, progress=False)
    _with_slope(packed_ssp, tmp_path / "new.ssp", "0.3")
    (tmp_path / "new.ssp").replace(archive)  # the same path, other bytes
    after = run_ssp(str(archive), scenario="fig07", stop_time=5.0, monolithic=True, progress=False)
    assert after.parameters["plant"]["slope"] == 0.3 and before.parameters["plant"]["slope"] == 0.5
    direct = run_ssp(str(archive), scenario="fig07", stop_time=5.0, monolithic=True, progress=False,
                     start_values={"plant.slope": 0.3}, extracted=ExtractedFmus())
    np.testing.assert_array_equal(after["altitude"], direct["altitude"])
    assert not np.array_equal(after["altitude"], before["altitude"])


def test_an_edited_ssv_of_an_ssp_directory_is_read_again(packed_ssp, tmp_path):
    directory = Path(ssp_files.open_ssp(str(packed_ssp), str(tmp_path / "ssp")))
    first = run_ssp(str(directory), scenario="fig07", stop_time=1.0, monolithic=True, progress=False)
    ssv = directory / "resources" / "fig07.ssv"
    ssv.write_bytes(ssv.read_bytes().replace(b'"plant.slope"><ssv:Real value="0.5"',
                                             b'"plant.slope"><ssv:Real value="0.25"'))
    second = run_ssp(str(directory), scenario="fig07", stop_time=1.0, monolithic=True, progress=False)
    assert (first.parameters["plant"]["slope"], second.parameters["plant"]["slope"]) == (0.5, 0.25)
    ssv.write_bytes(b"<not xml")  # a broken file is refused every time, never served from the cache
    for _ in range(2):
        try:
            run_ssp(str(directory), scenario="fig07", stop_time=1.0, monolithic=True, progress=False)
        except master.UserError as exc:
            assert "fig07.ssv" in str(exc) and "not well-formed" in str(exc)
        else:
            raise AssertionError("the broken SSV was not refused")


def test_reset_native_instances_run_as_fresh_ones(native_system_ssp, tmp_path, monkeypatch):
    # A process that keeps its FMUs loaded resets a compiled FMU's instance after a run (fmi2Reset) and
    # instantiates nothing for the next one: each run equals the same run on fresh instances, bit for bit,
    # whatever the run before it set (a CSV floor, noise, another estimator mode, an error).
    floor = tmp_path / "floor.csv"
    x = np.linspace(-50.0, 400.0, 300)
    floor.write_text("x,z\n" + "".join(f"{a!r},{-0.2 * a + 3.0 * np.sin(a / 30.0)!r}\n" for a in x))
    runs = [("fig07", {}),
            ("fig09", {"plant.seabed_kind": "csv", "plant.csv_path": str(floor)}),
            ("fig08", {"plant.noise_std": 0.03, "plant.seed": 11}),
            ("fig03", {}),
            ("fig07", {"controller.R_c": -1.0}),  # refused at initialisation
            ("fig07", {})]
    shared = ExtractedFmus(keep_loaded=True)
    instantiated = _counting(monkeypatch, fmpy.fmi2.FMU2Slave, "instantiate")
    reused = []
    for scenario, values in runs:
        try:
            reused.append(run_ssp(native_system_ssp, scenario=scenario, start_values=values, stop_time=8.0,
                                  progress=False, extracted=shared))
        except master.UserError as exc:
            reused.append(str(exc))
    assert len(instantiated) == 3  # the first run's three; fmi2Reset also leaves the Error state (FMI 2.0)
    for (scenario, values), first in zip(runs, reused):
        try:
            fresh = run_ssp(native_system_ssp, scenario=scenario, start_values=values, stop_time=8.0,
                            progress=False, extracted=ExtractedFmus())
        except master.UserError as exc:
            assert first == str(exc)
            continue
        assert first.summary.rows == fresh.summary.rows == 161
        for name in master.COLUMNS:
            np.testing.assert_array_equal(first[name], fresh[name], err_msg=f"{scenario} {values} {name}")


def _with_foreign_plant(src: Path, dst: Path) -> Path:
    """``src`` with its plant.fmu's generationTool changed: the same binary, as a foreign FMU."""
    import io

    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zout:
        for info in zin.infolist():
            data = zin.read(info.filename)
            if info.filename == "resources/plant.fmu":
                inner = io.BytesIO()
                with zipfile.ZipFile(io.BytesIO(data)) as fin, zipfile.ZipFile(inner, "w", zipfile.ZIP_DEFLATED) as fout:
                    for member in fin.infolist():
                        content = fin.read(member.filename)
                        if member.filename == "modelDescription.xml":
                            content = content.replace(b'generationTool="auv-cosim native build', b'generationTool="elsewhere')
                        fout.writestr(member, content)
                data = inner.getvalue()
            zout.writestr(info, data)
    return dst


def test_only_this_projects_native_fmus_are_reset_for_reuse(native_system_ssp, tmp_path, monkeypatch):
    # A foreign compiled FMU (here the native plant under another generationTool) is freed and
    # instantiated again for every run: its fmi2Reset is not known to give a fresh instance.
    archive = _with_foreign_plant(Path(native_system_ssp), tmp_path / "foreign.ssp")
    shared = ExtractedFmus(keep_loaded=True)
    instantiated = _counting(monkeypatch, fmpy.fmi2.FMU2Slave, "instantiate")
    runs = [run_ssp(str(archive), scenario="fig07", stop_time=2.0, progress=False, extracted=shared) for _ in range(3)]
    assert sorted(call[0].instanceName for call in instantiated) == ["controller", "estimator"] + ["plant"] * 3
    for run in runs[1:]:
        np.testing.assert_array_equal(run["altitude"], runs[0]["altitude"])
