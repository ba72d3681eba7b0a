"""Plant-FMU verification in anyone's CI: installed package, reports, wrong FMUs, cross-check.

The expensive parts run once: a non-editable install of the package (module fixture), a plant
FMU built with a heavier second arm (module fixture), the cross-check export (module fixture).
"""
from __future__ import annotations

import json
import math
import os
import re
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from scenarios.cli import main as wacrobot
from scenarios.verification.cases import REFERENCE_DIR, SIGNALS, load_case
from scenarios.verification.compare import CaseResult, Verification, compare
from scenarios.verification.plants import ModelPlant, simulate
from scenarios.verification.reports import as_json, failure_message, junit_xml
from scenarios.verification.traces import read_trace

ROOT = Path(__file__).resolve().parents[1]
HEAVY_M3 = 0.75          # kg; Table 2 says 0.72


def _run(args, cwd, pythonpath):
    env = dict(os.environ, PYTHONPATH=str(pythonpath))
    return subprocess.run(args, cwd=cwd, env=env, capture_output=True, text=True, timeout=600)


def _junit_cases(path):
    root = ET.parse(path).getroot()
    return {c.get("name"): c for c in root.iter("testcase")}


# -- the installed package ----------------------------------------------------------------------
@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """``pip install --no-deps --target SITE`` of a copy of the sources (not editable)."""
    base = tmp_path_factory.mktemp("installed")
    source = base / "src"
    shutil.copytree(ROOT, source, ignore=shutil.ignore_patterns(
        ".git", "build", "*.egg-info", "__pycache__", ".pytest_cache", "results", "tests",
        "benchmarks", "docs", ".venv", "venv"))
    site = base / "site"
    done = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "--no-compile",
                           "--quiet", "--target", str(site), str(source)],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    return site


def test_installed_package_verifies_a_plant_fmu_outside_the_checkout(installed, plant_fmu,
                                                                      tmp_path):
    work = tmp_path / "ci-job"
    work.mkdir()
    shutil.copy(plant_fmu, work / "MyPlant.fmu")
    script = installed / "bin" / "wacrobot"
    done = _run([str(script), "verify-plant", "MyPlant.fmu", "--junit-xml", "report.xml",
                 "--json", "report.json"], cwd=work, pythonpath=installed)
    assert done.returncode == 0, done.stdout + done.stderr
    shipped = installed / "scenarios" / "verification" / "reference"
    assert f"reference: {shipped}" in done.stdout           # package data, not the checkout
    names = sorted(p.stem for p in REFERENCE_DIR.glob("*.json"))
    checks = len(names) * len(SIGNALS)
    assert "FAIL" not in done.stdout and f"{checks}/{checks} checks passed" in done.stdout
    assert sorted(p.stem for p in shipped.glob("*.json")) == names
    cases = _junit_cases(work / "report.xml")
    assert sorted(cases) == names
    assert not any(c.find("failure") is not None or c.find("error") is not None
                   for c in cases.values())
    report = json.loads((work / "report.json").read_text())
    assert report["passed"] and [c["name"] for c in report["cases"]] == names
    for case in report["cases"]:
        assert {s["signal"] for s in case["signals"]} == set(SIGNALS)
        # A correct plant passes with the 10x margin the windows were chosen for.
        assert all(s["max_error"] < 0.1 * s["tolerance"] for s in case["signals"])


# -- a deliberately wrong plant FMU -------------------------------------------------------------
@pytest.fixture(scope="module")
def heavy_plant_fmu(tmp_path_factory):
    """The plant FMU built with m3 = 0.75 kg as its default (a user's modified plant)."""
    from scenarios.packaging import build

    folder = tmp_path_factory.mktemp("heavy")
    script, _ = build.FMU_SCRIPTS["WAcrobotPlant"]
    modified = folder / "src" / Path(script).name
    modified.parent.mkdir()
    # The slave with a different default for m3 (what a user's edited plant amounts to).
    modified.write_text(Path(script).read_text() + f"""

_unmodified_init = WAcrobotPlant.__init__


def _heavier_second_arm(self, **kwargs):
    _unmodified_init(self, **kwargs)
    self.m3 = {HEAVY_M3}


WAcrobotPlant.__init__ = _heavier_second_arm
""")
    # Built in its own process: pythonfmu instantiates the slave while building, and this
    # process already runs the unmodified slave module of the same name.
    program = (
        "import sys\n"
        "from pathlib import Path\n"
        "from scenarios.packaging import build\n"
        "_, packages = build.FMU_SCRIPTS['WAcrobotPlant']\n"
        "build.FMU_SCRIPTS['WAcrobotPlant'] = (Path(sys.argv[1]), packages)\n"
        "print(build.build_fmus(sys.argv[2], names=['WAcrobotPlant'])['WAcrobotPlant'])\n")
    done = _run([sys.executable, "-c", program, str(modified), str(folder / "fmu")],
                cwd=folder, pythonpath=ROOT)
    assert done.returncode == 0, done.stderr
    return Path(done.stdout.strip().splitlines()[-1])


def test_wrong_plant_fmu_fails_with_exit_1_and_junit_names_the_signal(heavy_plant_fmu, tmp_path):
    # Its own process: this FMU's slave script differs from the correct one's, and pythonfmu
    # FMUs share one interpreter.
    done = _run([sys.executable, "-m", "scenarios.cli", "verify-plant", str(heavy_plant_fmu),
                 "--case", "swing_from_hanging", "--case", "hold_equilibrium_1rad",
                 "--junit-xml", "report.xml", "--json", "report.json"], cwd=tmp_path,
                pythonpath=ROOT)
    assert done.returncode == 1, done.stdout + done.stderr
    assert "FAIL" in done.stdout
    cases = _junit_cases(tmp_path / "report.xml")
    assert sorted(cases) == ["hold_equilibrium_1rad", "swing_from_hanging"]
    report = {c["name"]: c for c in json.loads((tmp_path / "report.json").read_text())["cases"]}
    for name, testcase in cases.items():
        failure = testcase.find("failure")
        assert failure is not None, name
        message = failure.get("message")
        worst = max((s for s in report[name]["signals"] if not s["passed"]),
                    key=lambda s: s["max_error"] / s["tolerance"])
        # "<signal>: max error <e> at t = <t> s exceeds the tolerance <tol> (window ...)"
        m = re.match(r"(\w+): max error (\S+) at t = (\S+) s exceeds the tolerance (\S+) ", message)
        assert m, message
        assert m.group(1) == worst["signal"] and m.group(1) in SIGNALS
        assert float(m.group(2)) == pytest.approx(worst["max_error"], rel=1e-3)
        assert float(m.group(3)) == pytest.approx(worst["time"], rel=1e-5)
        assert float(m.group(4)) == worst["tolerance"]
        assert worst["max_error"] > 10 * worst["tolerance"]        # not marginal
    # The held equilibrium drifts because a heavier arm needs a larger tau2.
    assert not report["hold_equilibrium_1rad"]["passed"]


def test_make_reference_for_the_modified_parameters_then_the_modified_fmu_passes(
        heavy_plant_fmu, tmp_path):
    """The docs/ci.md recipe: make cases for your own parameters, verify against them."""
    definition = dict(name="heavy_swing", description="swing of the heavier arm",
                      initial=dict(theta2_start=math.pi - 0.8, theta3_start=0.5),
                      tau2=dict(offset=0.05), step=0.02, stop_time=1.0,
                      parameters=dict(m3=HEAVY_M3))
    (tmp_path / "heavy_swing.json").write_text(json.dumps(definition))
    refs = tmp_path / "refs"
    assert wacrobot(["make-reference", str(tmp_path / "heavy_swing.json"), "-o", str(refs)]) == 0
    case = load_case(refs / "heavy_swing.json")
    assert case.parameters == {"m3": HEAVY_M3} and 0 < case.window_end <= 1.0
    assert case.tolerances["x"] == pytest.approx(0.05 * 1e-6)
    assert read_trace(refs / "heavy_swing.csv")["time"][-1] == pytest.approx(1.0)
    done = _run([sys.executable, "-m", "scenarios.cli", "verify-plant", str(heavy_plant_fmu),
                 "--reference-dir", str(refs)], cwd=tmp_path, pythonpath=ROOT)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "heavy_swing" in done.stdout and "FAIL" not in done.stdout


# -- reports ------------------------------------------------------------------------------------
def test_junit_failure_message_names_signal_time_error_and_tolerance():
    """An in-process plant with the elbow torque's sign flipped, through the same report code."""
    from plant import WAcrobotModel

    class FlippedElbowTorque(WAcrobotModel):
        def _forces(self, m, t2, t3, w2, w3, tau1, tau2):
            return super()._forces(m, t2, t3, w2, w3, tau1, -tau2)

    case = load_case(REFERENCE_DIR / "sine_near_upright.json")
    reference = read_trace(REFERENCE_DIR / case.csv_name)
    with ModelPlant(FlippedElbowTorque(), case.initial_state()) as p:
        trace = simulate(p, case, until=case.window_end)
    result = CaseResult(case, compare(case, reference, trace))
    verification = Verification(Path("Flipped.fmu"), REFERENCE_DIR, [result])
    # The independent expectation: the worst error/tolerance signal, computed here directly.
    inside = reference["time"] <= case.window_end + 1e-9
    errors = {s: np.abs(trace[s] - reference[s][inside]) for s in case.tolerances}
    worst = max(case.tolerances, key=lambda s: errors[s].max() / case.tolerances[s])
    k = int(np.argmax(errors[worst]))
    testcase = junit_xml(verification).getroot().find("testsuite/testcase")
    assert testcase.get("name") == "sine_near_upright"
    message = testcase.find("failure").get("message")
    assert message.startswith(f"{worst}: max error {errors[worst][k]:.3e} at "
                              f"t = {reference['time'][k]:.6g} s exceeds the tolerance "
                              f"{case.tolerances[worst]:.1e}")
    assert failure_message(result) == message
    data = as_json(verification)
    assert data["passed"] is False and data["cases"][0]["message"] == message
    json.dumps(data, allow_nan=False)          # strict JSON: no inf/nan


def test_reports_of_a_passing_subset(plant_fmu, tmp_path, capsys):
    args = ["verify-plant", str(plant_fmu), "--case", "hold_equilibrium_1rad",
            "--junit-xml", str(tmp_path / "r.xml"), "--json", str(tmp_path / "r.json")]
    assert wacrobot(args) == 0
    root = ET.parse(tmp_path / "r.xml").getroot()
    assert root.get("tests") == "1" and root.get("failures") == "0" and root.get("errors") == "0"
    assert [c.get("name") for c in root.iter("testcase")] == ["hold_equilibrium_1rad"]
    data = json.loads((tmp_path / "r.json").read_text())
    assert data["passed"] and len(data["cases"][0]["signals"]) == len(SIGNALS)


# -- bad input: exit 2, one line ----------------------------------------------------------------
def _one_line_error(capsys):
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and "\n" not in err and "Traceback" not in err, err
    return err


def test_the_controller_fmu_is_refused_with_exit_2(fmu_dir, capsys):
    assert wacrobot(["verify-plant", str(fmu_dir / "WAcrobotController.fmu")]) == 2
    err = _one_line_error(capsys)
    assert "not a WAcrobot plant FMU" in err and "theta3_abs" in err


def test_bad_verify_inputs_exit_2(plant_fmu, tmp_path, capsys):
    not_an_fmu = tmp_path / "broken.fmu"
    not_an_fmu.write_text("not a zip")
    assert wacrobot(["verify-plant", str(not_an_fmu)]) == 2
    assert "not a readable FMU" in _one_line_error(capsys)
    refs = tmp_path / "refs"
    refs.mkdir()
    (refs / "bad.json").write_text(json.dumps(dict(name="bad", step=0.01, stop_time=1.0,
                                                   window_end=1.0, tolerances={"theta9": 1e-6})))
    assert wacrobot(["verify-plant", str(plant_fmu), "--reference-dir", str(refs)]) == 2
    assert "theta9" in _one_line_error(capsys)
    assert wacrobot(["verify-plant", str(plant_fmu), "--case", "no_such_case"]) == 2
    assert "no_such_case" in _one_line_error(capsys)
    assert wacrobot(["verify-plant", str(plant_fmu), "--junit-xml",
                     str(tmp_path / "missing" / "r.xml")]) == 2
    assert "--junit-xml" in _one_line_error(capsys)


@pytest.mark.parametrize("definition, words", [
    (dict(step=0.01, stop_time=1.0), ("name",)),
    (dict(name="a b", step=0.01, stop_time=1.0), ("name",)),
    (dict(name="c", step=0.01, stop_time=1.0, initial=dict(theta2=0.1)),
     ("theta2", "theta2_start")),
    (dict(name="c", step=0.03, stop_time=1.0), ("stop_time", "whole number")),
    (dict(name="c", step=0.01, stop_time=1.0, parameters=dict(m3=-1.0)), ("m3",)),
    (dict(name="c", step=0.01, stop_time=1.0, parameters=dict(mass=1.0)), ("mass",)),
    (dict(name="c", step=0.01, stop_time=1.0, tau1=dict(amp=1.0)), ("tau1", "amp")),
])
def test_bad_case_definitions_exit_2_naming_the_field(tmp_path, capsys, definition, words):
    path = tmp_path / "case.json"
    path.write_text(json.dumps(definition))
    assert wacrobot(["make-reference", str(path), "-o", str(tmp_path / "out")]) == 2
    err = _one_line_error(capsys)
    for word in words:
        assert word in err, err
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


def test_make_reference_without_sympy_says_how_to_get_it(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "sympy", None)
    monkeypatch.delitem(sys.modules, "scenarios.verification.lagrangian", raising=False)
    import scenarios.verification as package
    monkeypatch.delattr(package, "lagrangian", raising=False)
    path = tmp_path / "case.json"
    path.write_text(json.dumps(dict(name="c", step=0.01, stop_time=0.1)))
    assert wacrobot(["make-reference", str(path), "-o", str(tmp_path / "out")]) == 2
    assert 'pip install "wacrobot[reference]"' in _one_line_error(capsys)


# -- the FMI cross-check layout -----------------------------------------------------------------
@pytest.fixture(scope="module")
def cross_check_export(plant_fmu, native_fmu_dir, tmp_path_factory):
    """The pythonfmu plant (CS) and the native plant (CS and ME) exported together."""
    out = tmp_path_factory.mktemp("xc")
    assert wacrobot(["export-cross-check", str(out), "--fmu", str(plant_fmu),
                     "--fmu", str(native_fmu_dir / "WAcrobotPlant.fmu")]) == 0
    return out


def _model_folders(root):
    return sorted(p.parent for p in (root / "fmus").rglob("*.fmu"))


def _native_platforms():
    """The platform folders the native plant gets: linux64, and win64 when mingw-w64 built
    its DLL. (The pythonfmu plant always gets both: pythonfmu 0.7 ships its linux64 and win64
    wrappers in every FMU.)"""
    from scenarios.packaging.platforms import available_platforms
    return ("linux64", "win64") if "win64" in available_platforms(("win64",)) else ("linux64",)


def test_cross_check_export_has_the_layout_and_passes_fmpys_validator(cross_check_export):
    from fmpy.cross_check.validate_vendor_repo import validate_repo

    from scenarios.verification.cross_check import DEFAULT_TAU1, DEFAULT_TAU2

    base = cross_check_export / "fmus" / "2.0"
    folders = _model_folders(cross_check_export)
    expected = [f"cs/{p}/PythonFMU/0.7.0/WAcrobotPlant" for p in ("linux64", "win64")]
    expected += [f"{kind}/{p}/wacrobot/0.1.0/WAcrobotPlant" for p in _native_platforms()
                 for kind in ("cs", "me")]
    assert [f.relative_to(base).as_posix() for f in folders] == sorted(expected)
    fmu_count, result_count, problems = validate_repo(str(cross_check_export))
    assert (fmu_count, problems) == (len(expected), [])
    for folder in folders:
        assert sorted(p.name for p in folder.iterdir()) == sorted([
            "WAcrobotPlant.fmu", "WAcrobotPlant_in.csv", "WAcrobotPlant_ref.csv",
            "WAcrobotPlant_ref.opt", "ReadMe.md", ".wacrobot-folder"])
        # The experiment the FMU's defaults define: 5 s, fmpy's runner step (1 ms doubled to
        # 1000 steps at most: 8 ms).
        opt = dict(line.split(",")
                   for line in (folder / "WAcrobotPlant_ref.opt").read_text().split())
        assert float(opt["StopTime"]) == 5.0 and float(opt["StepSize"]) == 0.008
        ref = read_trace(folder / "WAcrobotPlant_ref.csv")
        assert list(ref) == ["time", *SIGNALS]
        np.testing.assert_array_equal(ref["time"], np.arange(626) * 0.008)
        assert ref["theta2"][0] == 0.0 and np.ptp(ref["theta2"]) > math.pi   # falls, swings over
        # The input is a step function: t_k twice, the held value before and after the jump.
        inputs = read_trace(folder / "WAcrobotPlant_in.csv")
        assert list(inputs) == ["time", "tau1", "tau2"]
        np.testing.assert_array_equal(inputs["time"], np.repeat(ref["time"], 2)[1:-1])
        for name, law in (("tau1", DEFAULT_TAU1), ("tau2", DEFAULT_TAU2)):
            samples = [law(float(t)) for t in ref["time"][:-1]]
            # k over [t_k, t_k+1]
            np.testing.assert_array_equal(inputs[name], np.repeat(samples, 2))
        assert np.ptp(inputs["tau2"]) > 0.19                  # 0.1 N.m amplitude: a real input
    # Same defaults, same experiment: one reference for all three.
    refs = {(f / "WAcrobotPlant_ref.csv").read_bytes() for f in folders}
    assert len(refs) == 1
    # The win64 folders hold the same files as the linux64 ones (one FMU with both binaries).
    for folder in folders:
        twin = Path(str(folder).replace("/linux64/", "/win64/"))
        if twin != folder and twin.is_dir():
            for name in ("WAcrobotPlant.fmu", "WAcrobotPlant_in.csv", "WAcrobotPlant_ref.opt"):
                assert (twin / name).read_bytes() == (folder / name).read_bytes()


def test_cross_check_export_platform_option(native_fmu_dir, tmp_path, capsys):
    native = str(native_fmu_dir / "WAcrobotPlant.fmu")
    assert wacrobot(["export-cross-check", str(tmp_path / "a"), "--fmu", native,
                     "--type", "cs", "--platform", "linux64"]) == 0
    assert [f.relative_to(tmp_path / "a").parts[3] for f in _model_folders(tmp_path / "a")] == [
        "linux64"]
    # A platform the FMU has no binary for: one line, nothing written.
    assert wacrobot(["export-cross-check", str(tmp_path / "b"), "--fmu", native,
                     "--platform", "darwin64"]) == 2
    assert "no darwin64 binary" in _one_line_error(capsys)
    assert not (tmp_path / "b" / "fmus").exists()


def test_fmpy_cross_check_runner_puts_every_result_inside_the_tube(cross_check_export, tmp_path):
    # This machine's folders (the win64 ones hold the same FMUs: see the layout test).
    done = subprocess.run([sys.executable, "-m", "fmpy.cross_check", "--simulate",
                           "--include", "/linux64/", "--fmus_dir", str(cross_check_export),
                           "--report", str(tmp_path / "report.html")],
                          cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    html = (tmp_path / "report.html").read_text()
    rows = re.findall(r"<tr><td>([^<]*)</td>(.*?)</tr>", html, re.S)
    assert sorted(Path(r[0]) for r in rows) == [
        f for f in _model_folders(cross_check_export) if "linux64" in f.parts]
    for folder, cells in rows:
        labels = re.findall(r'class="label (label-\w+)"[^>]*>([^<]*)<', cells)
        # model description, options, input, reference, documentation (n/a), simulation, result
        assert [lab for lab, _ in labels if lab == "label-danger"] == [], folder
        assert labels[-1] == ("label-success", "100 %"), folder   # every sample in the tube


@pytest.mark.filterwarnings("ignore:Please import:DeprecationWarning")   # fmpy's scipy import
def test_model_exchange_export_integrated_by_fmpy_stays_inside_the_tube(cross_check_export):
    """fmpy's runner simulates a CS+ME FMU as co-simulation even in the me/ folder; this runs
    the native plant's Model Exchange interface on the me/ files (CVode at the file's RelTol,
    an input event at every step) and applies the cross-check's own band check."""
    import fmpy
    from fmpy.cross_check import validate_result
    from fmpy.util import read_csv, read_ref_opt_file

    folder = next(f for f in _model_folders(cross_check_export) if "/me/" in f.as_posix())
    opt = read_ref_opt_file(str(folder / "WAcrobotPlant_ref.opt"))
    reference = read_csv(str(folder / "WAcrobotPlant_ref.csv"))
    result = fmpy.simulate_fmu(str(folder / "WAcrobotPlant.fmu"), fmi_type="ModelExchange",
                               step_size=opt["StepSize"], stop_time=opt["StopTime"],
                               relative_tolerance=opt["RelTol"],
                               input=read_csv(str(folder / "WAcrobotPlant_in.csv")),
                               output=list(reference.dtype.names[1:]))
    assert validate_result(result, reference, opt["StartTime"], opt["StopTime"]) is None
    # Closer than the band: the first second (before the chaos amplifies CVode's error).
    early = reference["time"] <= 1.0
    got = np.interp(reference["time"][early], result["time"], result["theta2"])
    assert np.max(np.abs(got - reference["theta2"][early])) < 1e-5


def test_export_refuses_a_controller_fmu(fmu_dir, tmp_path, capsys):
    assert wacrobot(["export-cross-check", str(tmp_path),
                     "--fmu", str(fmu_dir / "WAcrobotController.fmu")]) == 2
    assert "not a WAcrobot plant FMU" in _one_line_error(capsys)
