"""SSP files: the SSD against the SSP 1.0 schema (fmpy, pyssp-standard), its structure, pack_ssp, and bad files."""

from __future__ import annotations

import zipfile
from pathlib import Path

import pytest
from lxml import etree

from orchestrator.errors import UserError
from orchestrator.ssp_files import (NS, SSD_NAME, component_parameter_sets, open_ssp, read_parameter_set, read_ssd,
                                    scenarios_in, schema_problems)

REPO = Path(__file__).resolve().parent.parent
SSD = REPO / "ssp" / "SystemStructure.ssd"
SCENARIOS = REPO / "ssp" / "scenarios"

#: The closed loop of docs/CONTRIBUTING-HELPERS.md, written out independently of the SSD.
EXPECTED_CONNECTIONS = {
    ("plant", "altitude_deviation", "estimator", "altitude_deviation"),
    ("plant", "altitude_deviation", "controller", "altitude_deviation"),
    ("plant", "altitude_valid", "estimator", "altitude_valid"),
    ("plant", "altitude_valid", "controller", "altitude_valid"),
    ("plant", "u", "controller", "u"),
    ("controller", "beta", "plant", "beta"),
    ("controller", "beta", "estimator", "beta"),
    ("controller", "nu", "plant", "nu"),
    *{("estimator", x, "controller", x) for x in ("w_hat", "q_hat", "theta_hat", "k_hat", "x_f_hat")},
}


def test_source_ssd_is_valid_against_the_ssp10_schema_of_fmpy_and_pyssp_standard():
    assert schema_problems(etree.parse(str(SSD)).getroot(), "SystemStructureDescription.xsd", str(SSD)) == []
    from pyssp_standard.ssd import SSD as PysspSSD

    with PysspSSD(SSD) as ssd:
        ssd.__check_compliance__()  # xmlschema, XSD 1.1 variant of the schema; raises when invalid
        assert [c.name for c in ssd.system.elements] == ["plant", "estimator", "controller"]


def test_ssd_is_the_portable_subset_with_the_documented_loop():
    root = etree.parse(str(SSD)).getroot()
    systems = root.findall(".//ssd:System", NS)
    assert len(systems) == 1  # one flat root system
    components = root.findall("ssd:System/ssd:Elements/ssd:Component", NS)
    assert [(c.get("name"), c.get("source")) for c in components] == [
        (n, f"resources/{n}.fmu") for n in ("plant", "estimator", "controller")]
    for connector in root.iter(f"{{{NS['ssd']}}}Connector"):
        assert [etree.QName(t).localname for t in connector if isinstance(t.tag, str)] == ["Real"]
    got = {(c.get("startElement"), c.get("startConnector"), c.get("endElement"), c.get("endConnector"))
           for c in root.findall("ssd:System/ssd:Connections/ssd:Connection", NS)}
    assert got == EXPECTED_CONNECTIONS
    # Component-level bindings of a per-component set: what libcosim reads.
    assert [b.get("source") for b in root.iter(f"{{{NS['ssd']}}}ParameterBinding")] == [
        f"resources/{n}.ssv" for n in ("plant", "estimator", "controller")]


def test_component_sets_split_the_headline_scenario_without_losing_a_value():
    from auv_cosim.scenarios import read_ssv

    _name, _d, values = read_ssv(str(SCENARIOS / "fig07.ssv"))  # the scenario developer's reader
    sets = component_parameter_sets(str(SCENARIOS / "fig07.ssv"), ["plant", "estimator", "controller"])
    for component, xml in sets.items():
        root = etree.fromstring(xml)
        assert schema_problems(root, "SystemStructureParameterValues.xsd", component) == []
        assert root.get("name") == "fig07"
        got = {p.get("name"): p[0].get("value") for p in root.findall("ssv:Parameters/ssv:Parameter", NS)}
        assert {k: type(v)(got[k]) for k, v in values[component].items()} == values[component]
        assert set(got) == set(values[component])


def test_packed_ssp_reads_in_fmpy_and_here(packed_ssp, tmp_path):
    from fmpy.ssp.ssd import read_ssd as fmpy_read_ssd

    ssd = fmpy_read_ssd(str(packed_ssp))  # validates the SSD and every bound SSV
    estimator = [e for e in ssd.system.elements if e.name == "estimator"][0]
    bound = {p.name: p.value for p in estimator.parameterBindings[0].parameterValues[0].parameters}
    assert bound["mode"] == "full_ekf"
    system = read_ssd(open_ssp(str(packed_ssp), str(tmp_path)))
    assert system.default_set_name == "fig07"
    assert (system.stop_time, system.step_size) == (100.0, 0.05)
    assert {p.name: p.value for p in system.bindings}["estimator.mode"] == "full_ekf"
    scenarios = scenarios_in(system)
    assert "fig07" in scenarios and "plant" not in scenarios
    assert set(scenarios) == {p.stem for p in SCENARIOS.glob("*.ssv")}


def _zip_with_ssd(path: Path, ssd_text: str, extra: dict | None = None) -> Path:
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr(SSD_NAME, ssd_text)
        for name, data in (extra or {}).items():
            zf.writestr(name, data)
    return path


def test_missing_corrupt_and_non_ssp_archives_are_user_errors(tmp_path):
    with pytest.raises(UserError, match="no such SSP"):
        open_ssp(str(tmp_path / "nope.ssp"), str(tmp_path / "x"))
    (tmp_path / "junk.ssp").write_bytes(b"not a zip at all")
    with pytest.raises(UserError, match="not an SSP \\(zip\\) archive"):
        open_ssp(str(tmp_path / "junk.ssp"), str(tmp_path / "x"))
    with zipfile.ZipFile(tmp_path / "empty.ssp", "w") as zf:
        zf.writestr("readme.txt", "x")
    with pytest.raises(UserError, match="no SystemStructure.ssd"):
        open_ssp(str(tmp_path / "empty.ssp"), str(tmp_path / "x"))


def _extracted(tmp_path, ssd_text: str) -> str:
    d = tmp_path / "ssp"
    (d / "resources").mkdir(parents=True)
    (d / SSD_NAME).write_text(ssd_text)
    for c in ("plant", "estimator", "controller"):
        (d / "resources" / f"{c}.ssv").write_bytes(
            component_parameter_sets(str(SCENARIOS / "fig07.ssv"), [c])[c])
    return str(d)


def test_schema_invalid_ssd_names_the_file_and_line(tmp_path):
    text = SSD.read_text().replace('kind="input"', 'kind="sideways"', 1)
    with pytest.raises(UserError, match=r"fails the SSP 1.0 schema: .*SystemStructure.ssd:\d+:.*sideways"):
        read_ssd(_extracted(tmp_path, text))
    with pytest.raises(UserError, match="not well-formed XML"):
        read_ssd(_extracted(tmp_path / "b", "<ssd:SystemStructureDescription"))


def test_connection_to_a_missing_connector_or_component_is_a_user_error(tmp_path):
    text = SSD.read_text().replace('startConnector="u" endElement="controller"', 'startConnector="speed" endElement="controller"')
    with pytest.raises(UserError, match="plant.speed -> controller.u: component 'plant' has no connector 'speed'"):
        read_ssd(_extracted(tmp_path, text))
    text = SSD.read_text().replace('endElement="plant" endConnector="nu"', 'endElement="vehicle" endConnector="nu"')
    with pytest.raises(UserError, match="no component 'vehicle'"):
        read_ssd(_extracted(tmp_path / "b", text))


def test_inline_system_binding_with_prefix_resolves_to_component_names(tmp_path):
    inline = """<ssd:ParameterBindings><ssd:ParameterBinding prefix="plant.">
      <ssd:ParameterValues><ssv:ParameterSet xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues"
        version="1.0" name="steep"><ssv:Parameters>
        <ssv:Parameter name="slope"><ssv:Real value="0.25"/></ssv:Parameter>
      </ssv:Parameters></ssv:ParameterSet></ssd:ParameterValues>
    </ssd:ParameterBinding></ssd:ParameterBindings>
    <ssd:Elements>"""
    text = SSD.read_text().replace("<ssd:Elements>", inline, 1)
    system = read_ssd(_extracted(tmp_path, text))
    assert [p for p in system.bindings if p.name == "plant.slope"][0].value == "0.25"
    assert system.bindings[0].name == "plant.slope"  # system-level first, component-level after (wins)


def test_bad_ssv_value_type_is_a_user_error(tmp_path):
    bad = (SCENARIOS / "fig07.ssv").read_text().replace('<ssv:Real value="0.5"/>', '<ssv:Real value="steep"/>')
    (tmp_path / "bad.ssv").write_text(bad)
    with pytest.raises(UserError, match="fails the SSP 1.0 schema"):  # xs:double in the schema
        read_parameter_set(str(tmp_path / "bad.ssv"))


@pytest.mark.slow
def test_libcosim_loads_the_ssp_and_applies_the_bound_parameter_sets(packed_ssp):
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimObserver import CosimObserver

    execution = CosimExecution.from_ssp_file(str(packed_ssp))  # step size from the OSP annotation
    slaves = {s.name.decode(): s.index for s in execution.slave_infos()}
    assert set(slaves) == {"plant", "estimator", "controller"}
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    assert execution.simulate_until(int(0.1e9))  # 0.1 s in ns

    def reference(component, name):
        return [v.reference for v in execution.slave_variables(slaves[component]) if v.name.decode() == name][0]

    # fig07 sets estimator.mode = full_ekf (default linear) and controller.R_c = 30 (default 30 too: check mode).
    assert observer.last_string_values(slaves["estimator"], [reference("estimator", "mode")]) == [b"full_ekf"]
    assert observer.last_real_values(slaves["plant"], [reference("plant", "slope")]) == [0.5]


@pytest.mark.slow
def test_fmpy_simulate_ssp_runs_the_packed_ssp(packed_ssp):
    from fmpy.ssp.simulation import simulate_ssp

    result = simulate_ssp(str(packed_ssp), stop_time=0.2, step_size=0.05)  # ignores the bindings, Jacobi stepping
    assert len(result) == 4 and "plant.altitude_error" in result.dtype.names
