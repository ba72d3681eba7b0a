"""The native FMUs built as FMI 3.0 FMUs: same model code and variables as the FMI 2.0 builds,
clean for fmpy, the whole fmi3Functions.h exported, rebuildable from sources/ alone, and giving
the FMI 2.0 builds' numbers."""
from __future__ import annotations

import shutil
import subprocess
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import pytest

from scenarios.packaging.native import NATIVE_MODELS

NAMES = tuple(NATIVE_MODELS)
FMI3_TYPE = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean"}
STATES = ("theta1", "theta2", "theta3", "omega1", "omega2", "omega3")


def _md(fmu: Path) -> ET.Element:
    with zipfile.ZipFile(fmu) as zf:
        return ET.fromstring(zf.read("modelDescription.xml"))


@pytest.mark.parametrize("name", NAMES)
def test_fmpy_validate_is_clean(native_fmi3_fmu_dir, name):
    from fmpy.validation import validate_fmu
    fmu = native_fmi3_fmu_dir / f"{name}.fmu"
    assert _md(fmu).get("fmiVersion") == "3.0"
    assert validate_fmu(str(fmu)) == []


@pytest.mark.parametrize("name", NAMES)
def test_every_fmi3_function_is_exported_and_nothing_else(native_fmi3_fmu_dir, tmp_path, name):
    from scenarios.packaging.platforms import fmi_function_names
    with zipfile.ZipFile(native_fmi3_fmu_dir / f"{name}.fmu") as zf:
        zf.extractall(tmp_path)
        listing = zf.namelist()
    assert f"binaries/x86_64-linux/{name}.so" in listing
    assert not [n for n in listing if n.startswith("binaries/linux64")]
    so = tmp_path / "binaries" / "x86_64-linux" / f"{name}.so"
    exported = set(subprocess.run(["nm", "-D", "--defined-only", str(so)], capture_output=True,
                                  text=True, check=True).stdout.split())
    expected = fmi_function_names("3.0")
    assert len(expected) == 75        # fmpy 0.3.32's fmi3Functions.h (FMI 3.0.x)
    assert expected <= exported, sorted(expected - exported)
    assert {s for s in exported if s.startswith(("fmi", "wac"))} == expected


def _variables(root, fmi3: bool) -> dict:
    out = {}
    for element in root.find("ModelVariables"):
        if fmi3:
            attrs, tag = dict(element.attrib), element.tag
        else:
            typed = element[0]
            attrs = dict(element.attrib, **typed.attrib)
            tag = FMI3_TYPE[typed.tag]
        name = attrs.pop("name")
        out[name] = dict(attrs, type=tag)
    return out


@pytest.mark.parametrize("name", NAMES)
def test_same_variables_as_the_fmi2_build_by_value_reference(native_fmu_dir,
                                                             native_fmi3_fmu_dir, name):
    fmi2, fmi3 = _md(native_fmu_dir / f"{name}.fmu"), _md(native_fmi3_fmu_dir / f"{name}.fmu")
    v2, v3 = _variables(fmi2, False), _variables(fmi3, True)
    time = v3.pop("time")
    assert time == {"valueReference": str(len(v2)), "causality": "independent",
                    "variability": "continuous", "unit": "s", "type": "Float64",
                    "description": "Simulation time (the independent variable)"}
    index_to_vr = {str(i + 1): attrs["valueReference"] for i, attrs in enumerate(v2.values())}
    assert set(v2) == set(v3)
    for var, attrs in v2.items():
        expected = dict(attrs)
        if "derivative" in expected:     # FMI 2.0: list index of the state; 3.0: its VR
            expected["derivative"] = index_to_vr[expected["derivative"]]
        assert v3[var] == expected, var
    assert fmi3.get("instantiationToken") and fmi2.get("guid") != fmi3.get("instantiationToken")
    for key in ("modelName", "description", "version", "author", "variableNamingConvention"):
        assert fmi3.get(key) == fmi2.get(key), key
    assert fmi3.find("DefaultExperiment").attrib == fmi2.find("DefaultExperiment").attrib
    # ModelStructure: the FMI 2.0 entries, by value reference.
    outputs2 = [(index_to_vr[u.get("index")], u.get("dependencies"))
                for u in fmi2.find("ModelStructure/Outputs")]
    outputs3 = [(u.get("valueReference"), u.get("dependencies"))
                for u in fmi3.find("ModelStructure").findall("Output")]
    assert [vr for vr, _ in outputs3] == [vr for vr, _ in outputs2]
    assert (fmi3.find("ModelExchange") is not None) == (name == "WAcrobotPlant")
    assert fmi3.find("CoSimulation").get("hasEventMode") == "false"


def test_plant_state_derivatives_are_listed_by_value_reference(native_fmi3_fmu_dir):
    root = _md(native_fmi3_fmu_dir / "WAcrobotPlant.fmu")
    vr = {v.get("name"): v.get("valueReference") for v in root.find("ModelVariables")}
    ders = root.find("ModelStructure").findall("ContinuousStateDerivative")
    assert [d.get("valueReference") for d in ders] == [vr[f"der({s})"] for s in STATES]
    # der(theta_i) = omega_i: depends on omega_i only.
    assert [d.get("dependencies") for d in ders[:3]] == [vr[f"omega{i}"] for i in (1, 2, 3)]


@pytest.mark.parametrize("name", NAMES)
def test_build_description_lists_the_shipped_sources(native_fmi3_fmu_dir, name):
    from fmpy.model_description import read_build_description
    fmu = native_fmi3_fmu_dir / f"{name}.fmu"
    (config,) = read_build_description(str(fmu))     # validated against fmpy's XSD
    assert config.modelIdentifier == name
    (files,) = config.sourceFileSets
    with zipfile.ZipFile(fmu) as zf:
        shipped = {Path(n).name for n in zf.namelist() if n.startswith("sources/")}
    assert files.language == "C99"
    assert set(files.sourceFiles) == {n for n in shipped if n.endswith(".c")}
    assert {"fmi_layer.c", "fmi3_functions.c"} <= set(files.sourceFiles)
    assert "fmi2_functions.c" not in shipped and "fmi2Functions.h" not in shipped
    assert "fmi3Functions.h" in shipped
    # FMI 3.0 lists the sources in buildDescription.xml, not in the model description.
    assert _md(fmu).find(".//SourceFiles") is None


def _cs(fmu_path, unzip, name="p"):
    from fmpy import read_model_description
    from fmpy.fmi3 import FMU3Slave
    md = read_model_description(str(fmu_path))
    fmu = FMU3Slave(guid=md.guid, unzipDirectory=str(unzip),
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
    fmu.instantiate()
    return fmu, {v.name: v.valueReference for v in md.modelVariables}


def _plant_run(fmu_path, unzip, steps=300):
    fmu, vr = _cs(fmu_path, unzip)
    fmu.enterInitializationMode(startTime=0.0)
    fmu.setFloat64([vr["theta2_start"]], [0.4])
    fmu.exitInitializationMode()
    for k in range(steps):
        fmu.setFloat64([vr["tau1"], vr["tau2"]], [0.02, -0.1])
        fmu.doStep(k * 1e-3, 1e-3)
    out = fmu.getFloat64([vr[n] for n in STATES + ("energy", "time")])
    fmu.terminate()
    fmu.freeInstance()
    return out


def test_fmi3_plant_steps_exactly_like_the_fmi2_plant(native_fmu_dir, native_fmi3_fmu_dir,
                                                      tmp_path):
    """Same model code, same compiler flags: the same numbers, bit for bit."""
    from fmpy import extract
    from fmpy.fmi2 import FMU2Slave
    fmu3 = native_fmi3_fmu_dir / "WAcrobotPlant.fmu"
    y3 = _plant_run(fmu3, extract(str(fmu3), unzipdir=str(tmp_path / "3")))
    fmu2 = native_fmu_dir / "WAcrobotPlant.fmu"
    from fmpy import read_model_description
    md = read_model_description(str(fmu2))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    p = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(fmu2), unzipdir=str(tmp_path / "2")),
                  modelIdentifier="WAcrobotPlant", instanceName="p")
    p.instantiate()
    p.setupExperiment(startTime=0.0)
    p.enterInitializationMode()
    p.setReal([vr["theta2_start"]], [0.4])
    p.exitInitializationMode()
    for k in range(300):
        p.setReal([vr["tau1"], vr["tau2"]], [0.02, -0.1])
        p.doStep(k * 1e-3, 1e-3)
    y2 = p.getReal([vr[n] for n in STATES + ("energy",)])
    p.terminate()
    p.freeInstance()
    assert y3[:-1] == y2
    assert y3[-1] == pytest.approx(0.3, abs=1e-12)      # `time` reads the FMU's time
    assert y3[1] != 0.4


def _outputs_after_steps(fmu_path, unzip, steps=50):
    """Every Float64 input at 0.01 (the plant's theta2_start at 0.4), ``steps`` steps of 1 ms:
    the outputs."""
    from fmpy import read_model_description
    md = read_model_description(str(fmu_path))
    fmu, vr = _cs(fmu_path, unzip)
    inputs = [v.valueReference for v in md.modelVariables
              if v.causality == "input" and v.type == "Float64"]
    outputs = [v.valueReference for v in md.modelVariables if v.causality == "output"]
    fmu.enterInitializationMode(startTime=0.0)
    if "theta2_start" in vr:
        fmu.setFloat64([vr["theta2_start"]], [0.4])
    fmu.exitInitializationMode()
    for k in range(steps):
        fmu.setFloat64(inputs, [0.01] * len(inputs))
        fmu.doStep(k * 1e-3, 1e-3)
    values = fmu.getFloat64(outputs)
    fmu.terminate()
    fmu.freeInstance()
    return values


@pytest.mark.parametrize("name", NAMES)
def test_rebuilt_from_its_sources_with_fmpy_gives_the_same_results(native_fmi3_fmu_dir,
                                                                   tmp_path, name):
    """Delete the binaries, compile sources/ with fmpy's CMake build (which reads
    sources/buildDescription.xml): the same outputs up to compiler flags."""
    if not shutil.which("cmake"):
        pytest.fail("cmake is needed to compile an FMU from its sources with fmpy")
    from fmpy import extract
    from fmpy.build import build_platform_binary
    fmu = native_fmi3_fmu_dir / f"{name}.fmu"
    original = Path(extract(str(fmu), unzipdir=str(tmp_path / "orig")))
    rebuilt = Path(extract(str(fmu), unzipdir=str(tmp_path / "rebuilt")))
    shutil.rmtree(rebuilt / "binaries")
    (tmp_path / "cmake").mkdir()
    build_platform_binary(rebuilt, build_dir=tmp_path / "cmake")
    assert (rebuilt / "binaries" / "x86_64-linux" / f"{name}.so").is_file()
    expected = _outputs_after_steps(fmu, original)
    assert any(v != 0.0 for v in expected)          # something moved
    assert _outputs_after_steps(fmu, rebuilt) == pytest.approx(expected, rel=1e-13, abs=1e-14)


def test_wrong_instantiation_token_is_refused_with_a_message(native_fmi3_fmu_dir, tmp_path):
    from fmpy import extract, read_model_description
    from fmpy.fmi3 import FMU3Slave

    from scenarios.engine.fmu_log import FmuLog
    native = native_fmi3_fmu_dir / "WAcrobotPlant.fmu"
    md = read_model_description(str(native))
    log = FmuLog()
    fmu = FMU3Slave(guid="{00000000-1111-2222-3333-444444444444}",
                    unzipDirectory=extract(str(native), unzipdir=str(tmp_path)),
                    modelIdentifier="WAcrobotPlant", instanceName="p")
    with pytest.raises(Exception, match="instantiate"):
        fmu.instantiate(logMessage=log.fmi3_callback("p"))
    assert any("instantiationToken" in m and md.guid in m for m in log.errors()), log.text()


def test_fmi_version_3_without_native_is_one_clear_line(tmp_path):
    import os
    import sys
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1]))
    proc = subprocess.run([sys.executable, "-m", "scenarios.cli", "build", "--fmi-version", "3"],
                          capture_output=True, text=True, cwd=tmp_path, env=env)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "--native" in proc.stderr, proc.stderr
    assert not list(tmp_path.iterdir())


def test_build_command_writes_fmi3_into_its_default_folder(tmp_path, monkeypatch, capsys,
                                                           request):
    """``wacrobot build --native --fmi-version 3`` without --out: build/fmu-native-fmi3/."""
    from scenarios.packaging.native import cli_build_native
    monkeypatch.chdir(tmp_path)
    cache = getattr(request.config, "cache", None)   # None with -p no:cacheprovider
    cache_dir = cache.mkdir("wacrobot-native") if cache else None
    assert cli_build_native(None, "linux64", cache_dir=cache_dir, fmi_version=3) == 0
    out = capsys.readouterr().out
    assert out.count("(native, FMI 3.0, x86_64-linux)") == len(NAMES), out   # archive folder
    folder = tmp_path / "build" / "fmu-native-fmi3"
    assert sorted(p.name for p in folder.iterdir()) == sorted(f"{n}.fmu" for n in NAMES)
    assert {_md(folder / f"{n}.fmu").get("fmiVersion") for n in NAMES} == {"3.0"}
