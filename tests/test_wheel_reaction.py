"""The wheel-motor reaction option end to end: FMU parameters, scenario files, closed loops.

``wheel_reaction = true`` applies -tau1 to the first arm as well (S = [[1,0],[-1,0],[0,1]],
docs/model.md); false, the default, is the paper's actuation. Plant and controller design model
take it independently, so a robustness study can give them different actuations.
"""
from __future__ import annotations

import ctypes
import math
import zipfile
from xml.etree import ElementTree

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException

from controller import TrackingController
from plant import (
    MAX_SUBSTEP_LIMIT,
    WAcrobotModel,
    WAcrobotParameters,
    equilibrium_first_arm,
    linearize_equilibrium,
)
from scenarios.engine.fmu_log import FmuLog
from scenarios.inprocess import run_inprocess
from scenarios.results import compute_metrics
from scenarios.spec import ScenarioError, load_scenario, scenario_from_dict
from scenarios.stability import is_stable
from scenarios.verification.cases import SIGNALS
from scenarios.verification.plants import ModelPlant

FMI_DISCARD, FMI_FATAL = 2, 4
STATE = ("theta1", "theta2", "theta3", "omega1", "omega2", "omega3")
START = dict(theta1_start=0.3, theta2_start=0.4, theta3_start=-0.9, omega1_start=0.5,
             omega2_start=-1.0, omega3_start=2.0)
REACTION = WAcrobotParameters(wheel_reaction=True)


def _torques(t):
    return 0.3 * math.sin(3.0 * t) + 0.1, 0.4 * math.cos(2.0 * t)


def _wheels(plant_reaction, controller_reaction, stop_time=None, source="wheels+reaction"):
    """The shipped ``wheels`` task with the given actuations (a scenario table, as in a file)."""
    data = {"name": "wheels", "description": "wheels 0 -> 1.5 m", "tracked_arm": 1,
            "wheel": {"start": 0.0, "end": 1.5}, "arm": {"start": 0.0, "end": 0.0},
            "plant": {"wheel_reaction": plant_reaction},
            "controller": {"wheel_reaction": controller_reaction}}
    if stop_time is not None:
        data["stop_time"] = stop_time
    return scenario_from_dict(data, source=source)


# -- plant FMU ----------------------------------------------------------------------------------
def test_plant_fmu_parameter_is_a_fixed_boolean_defaulting_to_the_paper(plant_fmu):
    with zipfile.ZipFile(plant_fmu) as z:
        root = ElementTree.fromstring(z.read("modelDescription.xml"))
    var = next(v for v in root.iter("ScalarVariable") if v.get("name") == "wheel_reaction")
    assert (var.get("causality"), var.get("variability")) == ("parameter", "fixed")
    assert var.find("Boolean").get("start") == "false"
    assert "paper" in var.get("description") and "-tau1" in var.get("description")


def test_plant_fmu_with_reaction_matches_in_process_advance(open_plant):
    fmu = open_plant(START, parameters={"wheel_reaction": True})
    assert fmu.fmu.getBoolean([fmu.vr["wheel_reaction"]]) == [True]
    reacting = ModelPlant(WAcrobotModel(REACTION), [START[f"{n}_start"] for n in STATE])
    paper = ModelPlant(WAcrobotModel(WAcrobotParameters()), [START[f"{n}_start"] for n in STATE])
    t = 0.0
    for h in [1e-3] * 50 + [0.01] * 20 + [0.0037] * 10:
        tau1, tau2 = _torques(t)
        for p in (fmu, reacting, paper):
            p.step(t, h, tau1, tau2)
        t += h
        np.testing.assert_allclose(fmu.outputs(), reacting.outputs(), rtol=0, atol=1e-12)
    # The option acts: with tau1 != 0 the first arm takes a different path.
    out, ref = dict(zip(SIGNALS, fmu.outputs())), dict(zip(SIGNALS, paper.outputs()))
    assert abs(out["theta2"] - ref["theta2"]) > 0.1
    assert abs(out["omega2"] - ref["omega2"]) > 0.1


def test_plant_fmu_without_torque_on_the_wheel_motor_ignores_the_option(open_plant):
    """tau1 = 0: both actuations give the same motion (independent check of the wiring)."""
    fmu = open_plant(START, parameters={"wheel_reaction": True})
    paper = ModelPlant(WAcrobotModel(WAcrobotParameters()), [START[f"{n}_start"] for n in STATE])
    for k in range(20):
        fmu.step(k * 0.01, 0.01, 0.0, 0.2)
        paper.step(k * 0.01, 0.01, 0.0, 0.2)
    np.testing.assert_allclose(fmu.outputs(), paper.outputs(), rtol=0, atol=1e-12)


def test_plant_fmu_reaction_survives_fmu_state_round_trip(open_plant):
    fmu = open_plant(START, parameters={"wheel_reaction": True})
    fmu.step(0.0, 0.01, 0.2, 0.1)
    saved = fmu.fmu.getFMUstate()
    fmu.step(0.01, 0.01, 0.2, 0.1)
    first = fmu.outputs()
    fmu.fmu.setFMUstate(saved)
    assert fmu.fmu.getBoolean([fmu.vr["wheel_reaction"]]) == [True]
    fmu.step(0.01, 0.01, 0.2, 0.1)
    assert fmu.outputs() == first
    fmu.fmu.freeFMUstate(saved)


def test_boolean_changed_after_initialisation_is_refused(open_plant):
    log = FmuLog()
    fmu = open_plant(START, parameters={"wheel_reaction": True}, log=log)
    with pytest.raises(FMICallException) as info:   # refused by the set itself: fmi2Fatal
        fmu.fmu.setBoolean([fmu.vr["wheel_reaction"]], [False])
    fmu.driver.fatal = True   # a raw fmpy call bypassed the stepper: tell its driver
    assert info.value.status == 4
    assert any("wheel_reaction" in m and "fixed parameter" in m for m in log.errors())


def test_any_nonzero_fmi2boolean_is_true(plant_fmu, plant_unzip_dir):
    """A C host may pass 2 for true (fmi2Boolean is an int): stored as True, no fault."""
    from fmpy import read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(str(plant_fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    log = FmuLog()
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=plant_unzip_dir, modelIdentifier="WAcrobotPlant",
                    instanceName="two")
    fmu.instantiate(callbacks=log.callbacks, loggingOn=True)
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    status = fmu.fmi2SetBoolean(fmu.component, (ctypes.c_uint * 1)(vr["wheel_reaction"]), 1,
                                (ctypes.c_int * 1)(2))
    assert status == 0
    fmu.exitInitializationMode()
    assert fmu.getBoolean([vr["wheel_reaction"]]) == [True]
    fmu.terminate()
    fmu.freeInstance()


def test_boolean_call_on_a_real_is_fatal_with_a_message_and_freeable(plant_fmu, plant_unzip_dir):
    from fmpy import read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(str(plant_fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    log = FmuLog()
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=plant_unzip_dir, modelIdentifier="WAcrobotPlant",
                    instanceName="wrong-type")
    fmu.instantiate(callbacks=log.callbacks, loggingOn=True)
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    with pytest.raises(FMICallException) as info:
        fmu.setBoolean([vr["m2"]], [True])
    assert info.value.status == FMI_FATAL
    assert f"valueReference={vr['m2']} is not of type Boolean" in log.text()
    with pytest.raises(FMICallException):
        fmu.getReal([vr["wheel_reaction"]])      # the Real fast path does not hide the type
    fmu.freeInstance()      # must not crash the host (base: survives pythonfmu's cleanup)


@pytest.mark.parametrize("value", [0.0, -1e-3, 0.0100001, 0.05, math.inf])
def test_max_substep_out_of_range_is_refused_with_its_name(open_plant, value):
    log = FmuLog()
    with pytest.raises(FMICallException) as info:
        open_plant(START, parameters={"max_substep": value}, log=log)
    assert info.value.status >= FMI_DISCARD
    text = log.text()
    assert "max_substep" in text
    if math.isfinite(value):
        assert "0 < max_substep <= 0.01 s" in text


def test_max_substep_at_the_limit_is_accepted(open_plant):
    fmu = open_plant(START, parameters={"max_substep": MAX_SUBSTEP_LIMIT})
    ref = ModelPlant(WAcrobotModel(), [START[f"{n}_start"] for n in STATE],
                     max_substep=MAX_SUBSTEP_LIMIT)
    fmu.step(0.0, 0.05, 0.1, 0.2)      # five 10 ms substeps
    ref.step(0.0, 0.05, 0.1, 0.2)
    np.testing.assert_allclose(fmu.outputs(), ref.outputs(), rtol=0, atol=1e-12)


# -- controller FMU -----------------------------------------------------------------------------
def _controller_outputs(controller_fmu, unzip_dir, wheel_reaction, inputs):
    from fmpy import read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(str(controller_fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzip_dir,
                    modelIdentifier="WAcrobotController", instanceName="ctrl")
    fmu.instantiate(callbacks=FmuLog().callbacks, loggingOn=True)
    try:
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.setBoolean([vr["wheel_reaction"]], [wheel_reaction])
        names = STATE + ("x_ref", "v_ref", "arm_ref", "arm_rate_ref")
        fmu.setReal([vr[n] for n in names], list(inputs))
        fmu.exitInitializationMode()
        assert fmu.getBoolean([vr["wheel_reaction"]]) == [wheel_reaction]
        return fmu.getReal([vr[n] for n in ("tau1", "tau2", "theta2_ref", "theta3_abs_ref",
                                            "tau2_eq")])
    finally:
        fmu.terminate()
        fmu.freeInstance()


def test_controller_fmu_designs_on_the_reaction_actuation(fmu_dir, tmp_path):
    from fmpy import extract

    path = fmu_dir / "WAcrobotController.fmu"
    unzip_dir = extract(str(path), unzipdir=str(tmp_path / "ctrl"))
    inputs = (0.1, 0.05, -0.02, 0.3, -0.1, 0.2, 0.2, 0.1, 0.3, 0.05)
    got = _controller_outputs(path, unzip_dir, True, inputs)
    expected = TrackingController(REACTION, 1).compute(inputs[:6], *inputs[6:])
    assert got == pytest.approx(expected, rel=1e-13, abs=1e-13)
    paper = _controller_outputs(path, unzip_dir, False, inputs)
    assert abs(got[0] - paper[0]) > 1e-3           # the LQR gain differs
    assert got[2:] == pytest.approx(paper[2:], abs=1e-15)   # same manifold, same tau2_eq


# -- scenario files -----------------------------------------------------------------------------
def test_scenario_file_passes_the_option_to_plant_and_design_model(tmp_path):
    path = tmp_path / "robust.toml"
    path.write_text('tracked_arm = 1\n[wheel]\nstart = 0.0\nend = 1.5\n'
                    '[plant]\nwheel_reaction = true\n[controller]\nwheel_reaction = false\n')
    s = load_scenario(path)
    assert s.plant_params().wheel_reaction is True
    assert s.design_params().wheel_reaction is False
    assert s.plant_start_values()["wheel_reaction"] is True
    assert s.controller_start_values()["wheel_reaction"] is False


@pytest.mark.parametrize("section, line, key, words", [
    ("plant", "wheel_reaction = 1", "plant.wheel_reaction", "true or false"),
    ("controller", 'wheel_reaction = "yes"', "controller.wheel_reaction", "true or false"),
    ("plant", "max_substep = 0.02", "plant.max_substep", "0 < max_substep <= 0.01 s"),
    ("plant", "max_substep = 0.0", "plant.max_substep", "0 < max_substep <= 0.01 s"),
])
def test_invalid_option_values_in_files_name_the_key(tmp_path, section, line, key, words):
    path = tmp_path / "bad.toml"
    path.write_text(f"tracked_arm = 1\n[{section}]\n{line}\n")
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert info.value.key == key
    assert words in str(info.value)


# -- closed loops -------------------------------------------------------------------------------
def _metrics(scenario, result):
    return compute_metrics(scenario, result.columns, result.data, result.wall_time)


def test_reaction_in_plant_and_design_tracks_wheels_within_the_issue_4_bounds():
    """Measured (Gauss-Seidel, 1 ms): max wheel error 0.01052 m, first arm 0.01693 rad
    (paper actuation: 0.00906 m, 0.01353 rad)."""
    s = _wheels(True, True)
    result = run_inprocess(s)
    assert result.ok, result.error
    e = _metrics(s, result)["tracking_error"]
    assert e["x"]["max"] <= 0.015
    assert e["theta2"]["max"] <= 0.02
    assert e["x"]["max"] == pytest.approx(0.01052, abs=5e-5)
    assert e["theta2"]["max"] == pytest.approx(0.01693, abs=5e-5)
    assert e["x"]["final"] <= 1e-3 and e["theta2"]["final"] <= 1e-3
    assert is_stable(result, s)


def _closed_loop_max_real(plant_reaction, controller_reaction, sigma=0.0):
    pp = WAcrobotParameters(wheel_reaction=plant_reaction)
    a, b = linearize_equilibrium(WAcrobotModel(pp), equilibrium_first_arm(sigma, pp))
    k = np.asarray(TrackingController(WAcrobotParameters(wheel_reaction=controller_reaction),
                                      1).schedule.gain(sigma))
    return float(np.linalg.eigvals(a - b @ k).real.max())


def test_paper_design_on_a_reacting_plant_is_stable_but_misses_the_arm_bound():
    """Robustness, documented behaviour: the LQR designed on the paper's actuation still
    stabilises the reacting plant (linear: slowest closed-loop pole -2.64 1/s at the upright
    instead of -4.68), but it tracks worse: max wheel error 0.01499 m, first arm 0.0235 rad
    (above the 0.02 rad bound), and 2 s after the trajectory the first-arm error is still
    1.4e-4 rad (matched designs: 5e-6 and 1.3e-5 rad)."""
    assert _closed_loop_max_real(True, False) == pytest.approx(-2.6435, abs=1e-3)
    assert _closed_loop_max_real(False, False) == pytest.approx(-4.6762, abs=1e-3)
    s = _wheels(True, False)
    result = run_inprocess(s)
    assert result.ok, result.error
    assert is_stable(result, s)
    e = _metrics(s, result)["tracking_error"]
    assert e["x"]["max"] == pytest.approx(0.01499, abs=5e-5)
    assert e["theta2"]["max"] == pytest.approx(0.02350, abs=5e-5)
    assert e["theta2"]["max"] > 0.02
    assert 1e-5 < e["theta2"]["final"] < 1e-3


def test_reaction_design_on_the_paper_plant_is_unstable():
    """The reverse mismatch: the design counts on the arm receiving -tau1, the paper's plant
    does not; linear closed loop has a pole at +147 1/s and the run falls within 0.1 s."""
    assert _closed_loop_max_real(False, True) == pytest.approx(146.767, abs=1e-2)
    s = _wheels(False, True)
    result = run_inprocess(s, divergence_limit=3.0)
    assert not result.ok
    assert "diverged" in result.error
    assert result.data[-1, 0] < 0.1


# -- through the FMUs ---------------------------------------------------------------------------
@pytest.mark.parametrize("plant_reaction, controller_reaction", [(True, True), (True, False)])
def test_fmu_master_with_the_option_equals_the_in_process_loop(fmu_dir, tmp_path,
                                                               plant_reaction,
                                                               controller_reaction):
    from scenarios.runner import CONTROLLER, PLANT, run_scenario_fmu

    path = tmp_path / "reaction.toml"
    path.write_text(f'tracked_arm = 1\nstop_time = 3.0\n[wheel]\nstart = 0.0\nend = 1.5\n'
                    f'[plant]\nwheel_reaction = {str(plant_reaction).lower()}\n'
                    f'[controller]\nwheel_reaction = {str(controller_reaction).lower()}\n')
    s = load_scenario(path)
    paths = {PLANT: fmu_dir / f"{PLANT}.fmu", CONTROLLER: fmu_dir / f"{CONTROLLER}.fmu"}
    fmu = run_scenario_fmu(s, paths)
    assert fmu.ok, fmu.error
    inproc = run_inprocess(s)
    assert fmu.data.shape == inproc.data.shape == (3001, len(fmu.columns))
    diff = np.abs(fmu.data - inproc.data).max(axis=0)
    assert diff.max() <= 1e-9, f"{fmu.columns[int(np.argmax(diff))]} differs by {diff.max():.3g}"
    # The option reached the FMUs: the default actuation gives a different trace.
    default = run_inprocess(load_scenario("wheels"), stop_time=3.0)
    assert np.abs(fmu.data - default.data).max() > 1e-4


def test_ssp_binds_the_option_as_boolean_and_libcosim_applies_it(fmu_dir, tmp_path):
    from scenarios.interop.cosim_check import DEFAULT_TOLERANCE, cosim_check
    from scenarios.interop.ssp import NAMESPACES, export_ssp

    s = _wheels(True, False, stop_time=0.5, source="reaction-ssp")
    archive = export_ssp(s, tmp_path / "reaction.ssp", fmu_dir)
    with zipfile.ZipFile(archive) as z:
        root = ElementTree.fromstring(z.read("SystemStructure.ssd"))
    bound = {}
    for component in root.iter(f"{{{NAMESPACES['ssd']}}}Component"):
        for p in component.iter(f"{{{NAMESPACES['ssv']}}}Parameter"):
            if p.get("name") == "wheel_reaction":
                value = next(iter(p))
                bound[component.get("name")] = (value.tag.split("}")[1], value.get("value"))
    assert bound == {"plant": ("Boolean", "true"), "controller": ("Boolean", "false")}
    # libcosim (SSD bindings) and the fmpy master (scenario start values) agree, so libcosim
    # applied the Boolean: the paper's actuation gives a trace far outside the tolerance.
    report = cosim_check(s, ssp=archive)
    assert report.ok, report.table()
    for signal, difference in report.differences.items():
        assert difference <= DEFAULT_TOLERANCE, signal
    paper = run_inprocess(_wheels(False, False, stop_time=0.5), coupling="jacobi")
    reacting = run_inprocess(s, coupling="jacobi")
    assert np.abs(paper.column("theta2") - reacting.column("theta2")).max() > 1e-6
