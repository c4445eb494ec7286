"""Where the FMUs' bundled library is imported from, what they leave on sys.path, and FMUs reused by sweeps."""

from __future__ import annotations

import importlib
import shutil
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parent.parent


@pytest.fixture
def adapter(monkeypatch):
    monkeypatch.syspath_prepend(str(REPO / "fmus" / "common"))
    return importlib.import_module("auv_fmu_adapter")


def extracted_bundle(fmu: Path, into: Path) -> Path:
    """The FMU's resources folder, unzipped as a host would."""
    with zipfile.ZipFile(fmu) as archive:
        archive.extractall(into)
    return into / "resources"


def test_bundle_is_imported_from_a_copy_named_by_its_digest(adapter, built_fmus, tmp_path, monkeypatch):
    cache = tmp_path / "cache"
    monkeypatch.setenv(adapter.CACHE_VARIABLE, str(cache))
    resources = extracted_bundle(built_fmus["plant"], tmp_path / "plant")
    digest = (resources / adapter.LIBRARY_DIGEST_FILE).read_text().strip()
    copy = adapter._stable_copy(resources / "auv_cosim", digest)
    assert copy == cache / "library" / digest / "auv_cosim"
    assert adapter.library_digest(copy) == digest == adapter.library_digest(resources / "auv_cosim")
    # a second extraction elsewhere (a new run) finds the same copy: numba's cache next to it stays valid
    again = extracted_bundle(built_fmus["plant"], tmp_path / "plant_again")
    assert adapter._stable_copy(again / "auv_cosim", digest) == copy
    # the module is imported from the copy (this process's own import of it is put back afterwards)
    name = f"auv_cosim_{digest[:16]}"
    saved = {k: sys.modules.pop(k) for k in list(sys.modules) if k == name or k.startswith(name + ".")}
    try:
        lib = adapter.load_library(str(resources))
        assert Path(lib.__file__).parent == copy
    finally:
        for key in [k for k in sys.modules if k == name or k.startswith(name + ".")]:
            sys.modules.pop(key)
        sys.modules.update(saved)


def test_a_new_copy_removes_the_copies_unused_for_the_lifetime(adapter, built_fmus, tmp_path, monkeypatch):
    import os
    import time

    cache = tmp_path / "cache"
    monkeypatch.setenv(adapter.CACHE_VARIABLE, str(cache))
    library = cache / "library"
    resources = extracted_bundle(built_fmus["plant"], tmp_path / "plant")
    digest = (resources / adapter.LIBRARY_DIGEST_FILE).read_text().strip()
    long_ago = time.time() - adapter.UNUSED_COPY_LIFETIME_S - 3600.0
    for name in ("old_copy", ".abandoned-staging", "recent_copy"):
        (library / name / "auv_cosim").mkdir(parents=True)
    for name in ("old_copy", ".abandoned-staging"):
        os.utime(library / name, (long_ago, long_ago))
    # the current bundle's copy, untouched for as long but looked up again: the lookup touches it
    shutil.copytree(resources / "auv_cosim", library / digest / "auv_cosim")
    os.utime(library / digest, (long_ago, long_ago))
    assert adapter._stable_copy(resources / "auv_cosim", digest) == library / digest / "auv_cosim"
    assert (library / digest).stat().st_mtime > long_ago + 3000.0
    assert {p.name for p in library.iterdir()} == {"old_copy", ".abandoned-staging", "recent_copy",
                                                   digest}  # a lookup removes nothing
    # a new bundle's first copy removes what was untouched for the lifetime, and nothing else
    copy = adapter._stable_copy(resources / "auv_cosim", "f" * 64)
    assert copy == library / ("f" * 64) / "auv_cosim" and (copy / "__init__.py").is_file()
    assert {p.name for p in library.iterdir()} == {"recent_copy", digest, "f" * 64}


def test_a_copy_edited_by_hand_is_not_used(adapter, built_fmus, tmp_path, monkeypatch):
    monkeypatch.setenv(adapter.CACHE_VARIABLE, str(tmp_path / "cache"))
    resources = extracted_bundle(built_fmus["plant"], tmp_path / "plant")
    digest = (resources / adapter.LIBRARY_DIGEST_FILE).read_text().strip()
    copy = adapter._stable_copy(resources / "auv_cosim", digest)
    with open(copy / "vehicle.py", "a") as f:
        f.write("\n# edited\n")
    assert adapter._stable_copy(resources / "auv_cosim", digest) is None  # the bundle is imported in place


def test_an_unwritable_cache_falls_back_to_the_bundle(adapter, built_fmus, tmp_path, monkeypatch):
    blocker = tmp_path / "not_a_directory"
    blocker.write_text("")
    monkeypatch.setenv(adapter.CACHE_VARIABLE, str(blocker))
    resources = extracted_bundle(built_fmus["plant"], tmp_path / "plant")
    digest = (resources / adapter.LIBRARY_DIGEST_FILE).read_text().strip()
    assert adapter._stable_copy(resources / "auv_cosim", digest) is None


def test_runs_leave_no_fmu_resources_on_sys_path(packed_ssp):
    from orchestrator.master import run_ssp

    before = list(sys.path)
    for _ in range(2):
        run_ssp(str(packed_ssp), scenario="fig07", stop_time=0.5, progress=False)
    assert sys.path == before  # pythonfmu adds the resources folder per instance; the adapter takes it off


def test_sweep_runs_reuse_the_unzipped_fmus_with_the_same_results(packed_ssp, tmp_path):
    from orchestrator.master import ExtractedFmus, run_ssp
    from orchestrator.ssp_files import open_ssp

    directory = open_ssp(str(packed_ssp), str(tmp_path / "ssp"))
    extracted = ExtractedFmus(keep_loaded=True)
    first = run_ssp(directory, scenario="fig07", stop_time=2.0, progress=False, extracted=extracted)
    folders = sorted(Path(entry[1]) for entry in extracted._entries.values())
    pooled = {key: list(fmus) for key, fmus in extracted._loaded.items()}
    assert sorted(name for _dir, name in pooled) == ["controller", "estimator", "plant"]
    second = run_ssp(directory, scenario="fig07", stop_time=2.0, progress=False, extracted=extracted)
    assert sorted(Path(entry[1]) for entry in extracted._entries.values()) == folders and len(folders) == 3
    assert extracted._loaded == pooled  # the second run instantiated the same loaded FMU2Slave objects again
    fresh = run_ssp(directory, scenario="fig07", stop_time=2.0, progress=False)
    other = run_ssp(directory, scenario="fig03", stop_time=2.0, progress=False, extracted=extracted)
    for name in ("altitude", "beta", "w_hat"):
        np.testing.assert_array_equal(first[name], second[name])
        np.testing.assert_array_equal(first[name], fresh[name])
    # a reused instance starts from its new parameters, nothing of the last run carried over
    np.testing.assert_array_equal(other["w_hat"], run_ssp(directory, scenario="fig03", stop_time=2.0,
                                                          progress=False)["w_hat"])
    assert not np.array_equal(other["w_hat"], first["w_hat"])
    # a rebuilt FMU (new mtime and size) is unzipped again
    fmu = next(Path(directory).rglob("plant.fmu"))
    shutil.copyfile(fmu, tmp_path / "plant.fmu")
    with zipfile.ZipFile(fmu, "a") as archive:
        archive.writestr("documentation/extra.txt", "rebuilt")
    extracted.get(str(fmu))
    assert len(extracted._entries) == 4


def test_an_ssp_archive_is_unzipped_once_per_version(packed_ssp, tmp_path):
    import os

    from orchestrator.master import ExtractedFmus

    archive = tmp_path / "system.ssp"
    shutil.copyfile(packed_ssp, archive)
    extracted = ExtractedFmus()
    directory = extracted.ssp(str(archive))
    assert (Path(directory) / "SystemStructure.ssd").is_file()
    assert extracted.ssp(str(archive)) == directory  # the second run of a sweep worker: no unzip
    assert extracted.ssp(directory) == directory  # a directory is used as it is
    with zipfile.ZipFile(archive, "a") as zf:  # rebuilt: new size and mtime (an SSV: extracted, a run reads it)
        zf.writestr("resources/extra.ssv", "rebuilt")
    os.utime(archive, None)
    again = extracted.ssp(str(archive))
    assert again != directory and (Path(again) / "resources" / "extra.ssv").read_text() == "rebuilt"
