"""SSP export of every paper scenario and the same traces in libcosim as in the fmpy master."""
from __future__ import annotations

import zipfile
from xml.etree import ElementTree

import pytest

from scenarios.interop.cosim_check import DEFAULT_TOLERANCE, cosim_check, run_libcosim
from scenarios.interop.ssp import NAMESPACES, export_ssp, reference_start_values
from scenarios.spec import PAPER_SCENARIOS, load_scenario

#: Long enough to pass the first 2 s blend into the cruise of every LSPB (the CLI runs 12 s).
TEST_STOP_TIME = 3.0
NS = {k: v for k, v in NAMESPACES.items()}


@pytest.fixture(scope="module")
def ssp_dir(tmp_path_factory, fmu_dir):
    out = tmp_path_factory.mktemp("ssp")
    for name in PAPER_SCENARIOS:
        export_ssp(name, out / f"{name}.ssp", fmu_dir)
    return out


@pytest.mark.parametrize("name", PAPER_SCENARIOS)
def test_exported_system_structure(ssp_dir, name):
    scenario = load_scenario(name)
    with zipfile.ZipFile(ssp_dir / f"{name}.ssp") as archive:
        members = set(archive.namelist())
        text = archive.read("SystemStructure.ssd").decode()
    assert {"resources/WAcrobotPlant.fmu", "resources/WAcrobotController.fmu",
            "resources/WAcrobotReference.fmu"} <= members
    # libcosim matches these literal prefixes.
    for prefix in ("<ssd:SystemStructureDescription", "<ssd:Component", "<ssv:ParameterSet",
                   "<ssc:Annotation type=\"com.opensimulationplatform\"",
                   "<osp:FixedStepAlgorithm"):
        assert prefix in text
    root = ElementTree.fromstring(text.encode())
    assert root.get("version") == "1.0"
    experiment = root.find("ssd:DefaultExperiment", NS)
    assert float(experiment.get("stopTime")) == scenario.stop_time
    step = experiment.find(".//osp:FixedStepAlgorithm", NS)
    assert float(step.get("baseStepSize")) == scenario.step
    connections = {(c.get("startElement"), c.get("startConnector"), c.get("endElement"),
                    c.get("endConnector")) for c in root.iter(f"{{{NS['ssd']}}}Connection")}
    assert len(connections) == 20   # 6 states, 4 references, 8 plan signals, 2 torques
    assert ("controller", "tau2", "plant", "tau2") in connections
    assert ("reference", "arm_ref", "controller", "arm_ref") in connections
    assert ("reference", "tau2_ff", "controller", "tau2_ff") in connections
    bound = {}
    for component in root.iter(f"{{{NS['ssd']}}}Component"):
        for p in component.iter(f"{{{NS['ssv']}}}Parameter"):
            value = next(iter(p))
            bound[(component.get("name"), p.get("name"))] = (value.tag.split("}")[1],
                                                             value.get("value"))
    expected = {("plant", k): v for k, v in scenario.plant_start_values().items()}
    expected.update({("controller", k): v for k, v in scenario.controller_start_values().items()})
    expected.update({("reference", k): v for k, v in reference_start_values(scenario).items()})
    assert set(bound) == set(expected)
    for key, value in expected.items():
        kind, text_value = bound[key]
        assert float(text_value) == value, key     # exact round trip
    assert bound[("controller", "tracked_arm")] == ("Integer", str(scenario.tracked_arm))


@pytest.mark.parametrize("name", PAPER_SCENARIOS)
def test_libcosim_agrees_with_the_fmpy_master(ssp_dir, name):
    report = cosim_check(name, stop_time=TEST_STOP_TIME, ssp=ssp_dir / f"{name}.ssp")
    assert report.ok, report.table()
    assert set(report.differences) >= {"theta1", "theta2", "theta3", "tau1", "tau2", "x_ref"}
    for signal, difference in report.differences.items():
        assert difference <= DEFAULT_TOLERANCE, signal


def test_cosim_check_detects_a_different_binding(ssp_dir, tmp_path):
    """Negative control: a wrong initial state in the SSP must make the comparison fail."""
    source = ssp_dir / "wheels.ssp"
    broken = tmp_path / "wheels-broken.ssp"
    with zipfile.ZipFile(source) as zin, zipfile.ZipFile(broken, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "SystemStructure.ssd":
                text = data.decode()
                marker = ('<ssv:Parameter name="theta2_start">\n'
                          '                    <ssv:Real value="0.0"')
                assert marker in text
                data = text.replace(marker, marker.replace('"0.0"', '"1e-06"')).encode()
            zout.writestr(item, data)
    report = cosim_check("wheels", stop_time=0.5, ssp=broken)
    assert not report.ok
    assert report.differences["theta2"] == pytest.approx(1e-6, rel=0.5)


def test_libcosim_uses_the_annotated_step(ssp_dir):
    samples = run_libcosim(ssp_dir / "arm.ssp", stop_time=0.01, step=1e-3)
    assert list(samples["time"]) == pytest.approx([k * 1e-3 for k in range(11)], abs=1e-15)
    # Reference source: r(t0) after initialisation, then r(t_j) after j steps.
    scenario = load_scenario("arm")
    refs = scenario.references(samples["time"])
    assert samples["arm_ref"] == pytest.approx(refs["arm_ref"], abs=1e-15)
    # The plant starts where the bindings put it.
    assert samples["theta2"][0] == scenario.initial_state[1]


def test_export_ssp_command(tmp_path, fmu_dir):
    from scenarios.cli import main

    out = tmp_path / "arm.ssp"
    assert main(["export-ssp", "arm", "-o", str(out), "--fmu-dir", str(fmu_dir)]) == 0
    assert zipfile.is_zipfile(out)
    assert main(["export-ssp", "no-such-scenario", "-o", str(out)]) == 2
