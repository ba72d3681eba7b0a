"""The native FMUs as packages: no Python inside, same interface as the pythonfmu FMUs,
clean for fmpy and fmutool, rebuildable from their own sources, loadable beside pythonfmu."""
from __future__ import annotations

import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import pytest

from scenarios.packaging import codegen
from scenarios.packaging.native import NATIVE_MODELS

NAMES = tuple(NATIVE_MODELS)


def _native(native_fmu_dir, name) -> Path:
    path = native_fmu_dir / f"{name}.fmu"
    if not path.is_file():
        from scenarios.packaging.native import NativeModelMissing, model_sources
        try:
            model_sources(name)
        except NativeModelMissing as exc:
            pytest.skip(f"native model not written yet: {exc}")
        raise AssertionError(f"{path} was not built")
    return path


def _md(fmu: Path) -> ET.Element:
    with zipfile.ZipFile(fmu) as zf:
        return ET.fromstring(zf.read("modelDescription.xml"))


@pytest.mark.parametrize("name", NAMES)
def test_binary_links_no_python(native_fmu_dir, tmp_path, name):
    fmu = _native(native_fmu_dir, name)
    with zipfile.ZipFile(fmu) as zf:
        zf.extractall(tmp_path)
    so = tmp_path / "binaries" / "linux64" / f"{name}.so"
    ldd = subprocess.run(["ldd", str(so)], capture_output=True, text=True, check=True).stdout
    assert "python" not in ldd.lower()
    libs = {line.split()[0] for line in ldd.splitlines() if "=>" in line}
    assert libs <= {"libc.so.6", "libm.so.6"}, libs
    undefined = subprocess.run(["nm", "-D", "--undefined-only", str(so)], capture_output=True,
                               text=True, check=True).stdout
    assert not [s for s in undefined.split() if "Py" in s]
    # Only the FMI API is exported (the layer's helpers are hidden: two native FMUs in one
    # process, even loaded RTLD_GLOBAL, cannot interpose each other's functions).
    exported = subprocess.run(["nm", "-D", "--defined-only", str(so)], capture_output=True,
                              text=True, check=True).stdout.split()
    functions = {s for s in exported if s.startswith(("fmi", "wac"))}
    assert functions and all(s.startswith("fmi2") for s in functions), functions


def _variables(root):
    out = {}
    for sv in root.find("ModelVariables"):
        typed = sv[0]
        out[sv.get("name")] = dict(sv.attrib, type=typed.tag, **{f"{typed.tag}.{k}": v
                                                                 for k, v in typed.attrib.items()})
    return out


@pytest.mark.parametrize("name", NAMES)
def test_model_description_equals_pythonfmu_variable_by_variable(native_fmu_dir, fmu_dir, name):
    native, python = _md(_native(native_fmu_dir, name)), _md(fmu_dir / f"{name}.fmu")
    nv, pv = _variables(native), _variables(python)
    extras = {v[0] for v in codegen.NATIVE_EXTRA_VARIABLES.get(name, ())}
    assert set(nv) - set(pv) == extras and set(pv) <= set(nv)
    for var, attrs in pv.items():
        assert nv[var] == attrs, var       # name, value reference, causality, variability,
                                           # initial, description, type, unit, start
    for key in ("modelName", "description", "version", "author", "variableNamingConvention"):
        assert native.get(key) == python.get(key), key
    assert native.find("DefaultExperiment").attrib == python.find("DefaultExperiment").attrib
    assert native.get("guid") != python.get("guid")
    p_units = {u.get("name") for u in python.find("UnitDefinitions")}
    assert p_units <= {u.get("name") for u in native.find("UnitDefinitions")}
    # Outputs and their dependencies are the same (the ME derivatives come on top).
    p_out = [u.attrib for u in python.find("ModelStructure/Outputs")]
    assert [u.attrib for u in native.find("ModelStructure/Outputs")] == p_out
    for interface in native.findall("CoSimulation") + native.findall("ModelExchange"):
        files = [f.get("name") for f in interface.find("SourceFiles")]
        with zipfile.ZipFile(_native(native_fmu_dir, name)) as zf:
            shipped = {Path(n).name for n in zf.namelist() if n.startswith("sources/")}
        assert files and set(files) <= shipped and "fmi_layer.c" in files
    assert (native.find("ModelExchange") is not None) == (name == "WAcrobotPlant")


@pytest.mark.parametrize("name", NAMES)
def test_fmpy_validate_and_fmutool_check_are_clean(native_fmu_dir, name):
    from fmpy.validation import validate_fmu
    fmu = _native(native_fmu_dir, name)
    assert validate_fmu(str(fmu)) == []
    tool = shutil.which("fmutool")
    assert tool, "fmutool (fmu-manipulation-toolbox, test extra) not installed"
    proc = subprocess.run([tool, "-input", str(fmu), "-check"], capture_output=True, text=True)
    text = proc.stdout + proc.stderr
    assert proc.returncode == 0, text
    assert "compliant with FMI-2.0" in text and "No semantic error" in text, text
    # (the FMU's path is echoed: WAcrobotWheelErrors.fmu is no error message)
    messages = text.replace(str(fmu), "").upper().replace("NO SEMANTIC ERROR", "")
    assert "ERROR" not in messages, text


def _run_plant(fmu_path, unzip, steps=200):
    from fmpy import read_model_description
    from fmpy.fmi2 import FMU2Slave
    md = read_model_description(str(fmu_path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=str(unzip),
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="p")
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.setReal([vr["theta2_start"]], [0.4])
    fmu.exitInitializationMode()
    return fmu, vr


def test_both_flavours_run_in_one_process(native_fmu_dir, fmu_dir, tmp_path):
    """A pythonfmu plant and a native plant instantiated side by side, stepped alternately,
    give the same trajectory (different GUIDs and binaries, same model identifier)."""
    from fmpy import extract
    native = _native(native_fmu_dir, "WAcrobotPlant")
    a, vra = _run_plant(native, extract(str(native), unzipdir=str(tmp_path / "n")))
    b, vrb = _run_plant(fmu_dir / "WAcrobotPlant.fmu",
                        extract(str(fmu_dir / "WAcrobotPlant.fmu"), unzipdir=str(tmp_path / "p")))
    names = ("theta1", "theta2", "theta3", "omega1", "omega2", "omega3", "energy")
    for k in range(200):
        for fmu, vr in ((a, vra), (b, vrb)):
            fmu.setReal([vr["tau1"], vr["tau2"]], [0.01, 0.05])
            fmu.doStep(k * 1e-3, 1e-3)
    ya = a.getReal([vra[n] for n in names])
    yb = b.getReal([vrb[n] for n in names])
    assert ya == pytest.approx(yb, rel=1e-12, abs=1e-13)
    assert ya[1] != 0.4     # it moved
    for fmu in (a, b):
        fmu.terminate()
        fmu.freeInstance()


def test_rebuilt_from_its_sources_with_fmpy_gives_the_same_results(native_fmu_dir, tmp_path):
    """Delete the binary, compile sources/ with fmpy's CMake build, same outputs bit for bit
    up to compiler flags (tolerance 1e-13)."""
    pytest.importorskip("fmpy.build")
    if not shutil.which("cmake"):
        pytest.fail("cmake is needed to compile an FMU from its sources with fmpy")
    from fmpy import extract
    from fmpy.build import build_platform_binary
    native = _native(native_fmu_dir, "WAcrobotPlant")
    original = Path(extract(str(native), unzipdir=str(tmp_path / "orig")))
    rebuilt = Path(extract(str(native), unzipdir=str(tmp_path / "rebuilt")))
    shutil.rmtree(rebuilt / "binaries")
    (tmp_path / "cmake").mkdir()
    build_platform_binary(rebuilt, build_dir=tmp_path / "cmake")
    assert (rebuilt / "binaries" / "linux64" / "WAcrobotPlant.so").is_file()
    names = ("theta1", "theta2", "theta3", "omega1", "omega2", "omega3", "energy")
    results = []
    for unzip in (original, rebuilt):
        fmu, vr = _run_plant(native, unzip)
        for k in range(300):
            fmu.setReal([vr["tau1"], vr["tau2"]], [0.02, -0.1])
            fmu.doStep(k * 1e-3, 1e-3)
        results.append(fmu.getReal([vr[n] for n in names]))
        fmu.terminate()
        fmu.freeInstance()
    assert results[0] == pytest.approx(results[1], rel=1e-13, abs=1e-14)


def test_no_compiler_is_one_clear_line(tmp_path):
    env = dict(__import__("os").environ, CC=str(tmp_path / "no-such-cc"))
    proc = subprocess.run([sys.executable, "-m", "scenarios.cli", "build", "--native", "--out",
                           str(tmp_path / "out")], capture_output=True, text=True, env=env)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "no C compiler" in lines[0] and "install gcc" in lines[0], lines
    assert "Traceback" not in proc.stderr


def test_wrong_guid_is_refused_with_a_message(native_fmu_dir, tmp_path):
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    from scenarios.engine.fmu_log import FmuLog
    native = _native(native_fmu_dir, "WAcrobotPlant")
    md = read_model_description(str(native))
    log = FmuLog()
    fmu = FMU2Slave(guid="{00000000-1111-2222-3333-444444444444}",
                    unzipDirectory=extract(str(native), unzipdir=str(tmp_path)),
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="p")
    with pytest.raises(Exception):  # noqa: B017 - fmpy raises a bare Exception here
        fmu.instantiate(callbacks=log.callbacks)
    assert any("GUID" in m and md.guid in m for m in log.errors()), log.text()


def test_generated_sources_in_the_fmu_are_the_committed_ones(native_fmu_dir):
    with zipfile.ZipFile(_native(native_fmu_dir, "WAcrobotPlant")) as zf:
        shipped = zf.read("sources/wacrobot_equations.c").decode()
    assert shipped == (codegen.OUT_DIR / codegen.SOURCE_NAME).read_text()
