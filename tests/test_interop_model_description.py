"""Model descriptions that other FMI tools accept: validators, units, structure, resources."""
from __future__ import annotations

import json
import subprocess
import sys
import zipfile
from pathlib import Path
from xml.etree import ElementTree

import pytest

from fmu_src.runtime.provenance import FINGERPRINT_FILE, REQUIREMENTS_FILE
from scenarios.packaging.build import FMU_SCRIPTS

MODELS = tuple(FMU_SCRIPTS)


def _xml(fmu: Path):
    with zipfile.ZipFile(fmu) as z:
        return ElementTree.fromstring(z.read("modelDescription.xml"))


@pytest.fixture(scope="module", params=MODELS)
def fmu(request, fmu_dir):
    path = fmu_dir / f"{request.param}.fmu"
    assert path.is_file(), f"{path} was not built"
    return path


def test_fmpy_validate_reports_nothing(fmu):
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(fmu)) == []


def test_fmutool_check_reports_nothing(fmu):
    # The fmu-manipulation-toolbox offline checker (`fmutool -input X.fmu -check`).
    code = ("import sys; from fmu_manipulation_toolbox.cli.fmutool import fmutool; "
            "sys.argv = ['fmutool', '-input', sys.argv[1], '-check']; fmutool()")
    run = subprocess.run([sys.executable, "-c", code, str(fmu)], capture_output=True, text=True,
                         timeout=120)
    output = run.stdout + run.stderr
    assert run.returncode == 0, output
    assert "This FMU seems to be compliant with FMI-2.0." in output
    assert "No semantic error against the FMI-2 standard." in output
    complaints = [line for line in output.splitlines()
                  if line.split("|")[0].strip() not in ("INFO", "")]
    assert complaints == [], output


def test_every_variable_is_explicit_and_documented(fmu):
    root = _xml(fmu)
    units = {u.get("name") for u in root.iter("Unit")}
    assert units, "no UnitDefinitions"
    for sv in root.iter("ScalarVariable"):
        name = sv.get("name")
        assert sv.get("causality") in ("input", "output", "parameter"), name
        assert sv.get("variability"), f"{name} has no explicit variability"
        assert sv.get("description"), f"{name} has no description"
        real = sv.find("Real")
        if real is not None:
            assert real.get("unit") in units, f"{name}: unit {real.get('unit')} not defined"
        if sv.get("causality") in ("input", "parameter"):
            assert next(iter(sv)).get("start") is not None, f"{name} has no start value"


def test_header_and_default_experiment(fmu):
    root = _xml(fmu)
    for attr in ("author", "version", "description"):
        assert root.get(attr), f"fmiModelDescription has no {attr}"
    experiment = root.find("DefaultExperiment")
    assert experiment is not None
    assert float(experiment.get("stepSize")) == pytest.approx(1e-3)
    assert float(experiment.get("stopTime")) > float(experiment.get("startTime"))


def test_model_structure_lists_outputs_and_initial_unknowns(fmu):
    root = _xml(fmu)
    variables = list(root.iter("ScalarVariable"))
    index = {str(i + 1): v for i, v in enumerate(variables)}
    outputs = {str(i + 1) for i, v in enumerate(variables) if v.get("causality") == "output"}
    structure = root.find("ModelStructure")
    listed = [u.get("index") for u in structure.find("Outputs")]
    initial = {u.get("index"): u for u in structure.find("InitialUnknowns")}
    assert set(listed) == outputs and len(listed) == len(outputs)
    assert set(initial) == outputs
    for _idx, unknown in initial.items():
        deps = unknown.get("dependencies").split()
        assert all(index[d].get("causality") in ("input", "parameter") for d in deps)
        assert len(unknown.get("dependenciesKind", "").split()) == len(deps)


def test_plant_outputs_do_not_depend_on_its_inputs(fmu_dir):
    """No direct feedthrough: importers must see no algebraic loop with the controller."""
    root = _xml(fmu_dir / "WAcrobotPlant.fmu")
    structure = root.find("ModelStructure")
    for section in ("Outputs", "InitialUnknowns"):
        variables = list(root.iter("ScalarVariable"))
        for unknown in structure.find(section):
            deps = [variables[int(d) - 1] for d in unknown.get("dependencies").split()]
            assert all(v.get("causality") != "input" for v in deps), section


def test_controller_initial_outputs_depend_on_its_inputs(fmu_dir):
    root = _xml(fmu_dir / "WAcrobotController.fmu")
    variables = list(root.iter("ScalarVariable"))
    tau1 = next(i + 1 for i, v in enumerate(variables) if v.get("name") == "tau1")
    unknown = next(u for u in root.find("ModelStructure/InitialUnknowns")
                   if u.get("index") == str(tau1))
    names = {variables[int(d) - 1].get("name") for d in unknown.get("dependencies").split()}
    assert {"theta1", "theta2", "omega3", "x_ref", "arm_ref", "tracked_arm"} <= names


@pytest.mark.parametrize("model, needs", [("WAcrobotPlant", {"numpy"}),
                                          ("WAcrobotController", {"numpy", "scipy", "control",
                                                                  "threadpoolctl"}),
                                          ("WAcrobotReference", {"numpy", "scipy", "control",
                                                                 "threadpoolctl"})])
def test_requirements_file_is_what_pythonfmu_deploy_installs(fmu_dir, model, needs, monkeypatch):
    import pythonfmu.deploy as deploy

    calls = []

    def fake_run(cmd, **kwargs):
        requirements = Path(cmd[cmd.index("-r") + 1]).read_text()
        calls.append((cmd, requirements))

    monkeypatch.setattr(deploy.subprocess, "run", fake_run)
    deploy.deploy(fmu_dir / f"{model}.fmu")
    (cmd, requirements), = calls
    assert cmd[1:4] == ["-m", "pip", "install"]
    listed = {line.split(">")[0].split("=")[0].strip() for line in requirements.splitlines()
              if line.strip() and not line.startswith("#")}
    assert listed == needs
    with zipfile.ZipFile(fmu_dir / f"{model}.fmu") as z:
        assert f"resources/{REQUIREMENTS_FILE}" in z.namelist()


def test_fingerprint_describes_the_bundled_sources(fmu):
    import hashlib

    with zipfile.ZipFile(fmu) as z:
        record = json.loads(z.read(f"resources/{FINGERPRINT_FILE}"))
        names = set(z.namelist())
        for package, manifest in record["packages"].items():
            bundled = {n[len(f"resources/{package}/"):] for n in names
                       if n.startswith(f"resources/{package}/") and n.endswith(".py")}
            assert bundled == set(manifest), package
            for rel, digest in manifest.items():
                data = z.read(f"resources/{package}/{rel}")
                assert hashlib.sha256(data).hexdigest() == digest, f"{package}/{rel}"
        script = record["script"]
        assert hashlib.sha256(z.read(f"resources/{script['module']}.py")).hexdigest() \
            == script["sha256"]
        # No other slave script and no build tooling ride along.
        assert not any(n.startswith("resources/fmu_src/wacrobot_") or
                       n in ("resources/fmu_src/build.py", "resources/fmu_src/doc_tables.py")
                       for n in names)
    assert record["model_identifier"] == fmu.stem


def test_importing_doc_variable_tables_are_up_to_date(fmu_dir):
    """docs/importing.md's tables are generated; regenerate with
    `python -m scenarios.packaging.doc_tables`."""
    from scenarios.packaging.doc_tables import update_doc

    doc = Path(__file__).resolve().parent.parent / "docs" / "importing.md"
    assert doc.is_file()
    assert update_doc(fmu_dir, doc, check=True) == [], \
        "stale variable tables in docs/importing.md: run `python -m scenarios.packaging.doc_tables`"
