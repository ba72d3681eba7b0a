"""The controller FMU through fmpy: agreement with TrackingController, timing, bad input."""
from __future__ import annotations

import math
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
import zipfile

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException

from controller import TrackingController
from plant import WAcrobotParameters
from scenarios.engine.fmu_log import FmuLog

FMI_DISCARD = 2
INPUTS = ("theta1", "theta2", "theta3", "omega1", "omega2", "omega3",
          "x_ref", "v_ref", "arm_ref", "arm_rate_ref")
PLAN_INPUTS = ("theta1_plan", "theta2_plan", "theta3_plan", "omega1_plan", "omega2_plan",
               "omega3_plan", "tau1_ff", "tau2_ff")
OUTPUTS = ("tau1", "tau2", "theta2_ref", "theta3_abs_ref", "tau2_eq")
INTEGERS = ("tracked_arm", "schedule_points", "mode")


@pytest.fixture(scope="module")
def controller_fmu(fmu_dir):
    return fmu_dir / "WAcrobotController.fmu"


@pytest.fixture(scope="module")
def unzip_dir(controller_fmu, tmp_path_factory):
    from fmpy import extract
    return extract(str(controller_fmu), unzipdir=str(tmp_path_factory.mktemp("ctrl_unzipped")))


class ControllerFmu:
    """The controller FMU via fmpy's FMU2Slave, logging on, messages in ``self.log``."""

    def __init__(self, path, unzip_dir, parameters=None, inputs=None, log=None):
        from fmpy import read_model_description
        from fmpy.fmi2 import FMU2Slave

        self.md = read_model_description(str(path))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.log = FmuLog() if log is None else log
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=unzip_dir,
                             modelIdentifier="WAcrobotController", instanceName="ctrl")
        self.fmu.instantiate(callbacks=self.log.callbacks, loggingOn=True)
        self.fatal = False
        try:
            self.fmu.setupExperiment(startTime=0.0)
            self.fmu.enterInitializationMode()
            for name, value in (parameters or {}).items():
                if name in INTEGERS:
                    self.fmu.setInteger([self.vr[name]], [int(value)])
                else:
                    self.fmu.setReal([self.vr[name]], [float(value)])
            self.set_inputs(inputs or [0.0] * 10)
            self.fmu.exitInitializationMode()
        except FMICallException:
            self.fatal = True
            raise

    def set_inputs(self, values):
        self.fmu.setReal([self.vr[n] for n in INPUTS], list(values))

    def outputs(self):
        return tuple(self.fmu.getReal([self.vr[n] for n in OUTPUTS]))

    def step(self, t, h, values):
        self.set_inputs(values)
        self.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)
        return self.outputs()

    def close(self):
        if not self.fatal:   # after fmi2Fatal FMI forbids calling into the instance
            self.fmu.terminate()
            self.fmu.freeInstance()


@pytest.fixture
def open_controller(controller_fmu, unzip_dir):
    opened = []

    def factory(parameters=None, inputs=None, log=None):
        c = ControllerFmu(controller_fmu, unzip_dir, parameters, inputs, log)
        opened.append(c)
        return c

    yield factory
    for c in opened:
        c.close()


def random_inputs(rng, tracked_arm):
    sigma = rng.uniform(-1.1, 1.1) if tracked_arm == 1 else rng.uniform(-0.75, 0.75)
    state = [rng.uniform(-5, 5), rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5),
             rng.normal(), rng.normal(), rng.normal()]
    return state + [rng.uniform(-1, 1), rng.normal(scale=0.2), sigma, rng.normal(scale=0.1)]


def expected(ctrl, values):
    return tuple(ctrl.output(tuple(values[:6]), *values[6:]))


def test_model_description_units_descriptions_integers(controller_fmu):
    with zipfile.ZipFile(controller_fmu) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
    variables = {v.get("name"): v for v in root.iter("ScalarVariable")}
    from controller.swingup import GAIN_COLUMNS

    for name in INPUTS + PLAN_INPUTS + GAIN_COLUMNS:
        assert variables[name].get("causality") == "input"
    for name in OUTPUTS + ("caught",):
        assert variables[name].get("causality") == "output"
    assert variables["K1_theta2"].find("Real").get("unit") == "N.m/rad"
    assert variables["K2_omega3"].find("Real").get("unit") == "N.m.s/rad"
    for name in INTEGERS:
        assert variables[name].find("Integer") is not None
        assert variables[name].get("causality") == "parameter"
    for name, v in variables.items():
        assert v.get("description"), name
        if v.find("Real") is not None:
            assert v.find("Real").get("unit"), name
    units = {"theta1": "rad", "omega3": "rad/s", "x_ref": "m", "v_ref": "m/s", "tau1": "N.m",
             "tau2_eq": "N.m", "schedule_min": "rad", "tau2_max": "N.m", "m1": "kg"}
    for name, unit in units.items():
        assert variables[name].find("Real").get("unit") == unit
    for name in ("m1", "m2", "m3", "l1", "l2", "l3", "lc2", "lc3", "I1", "I2", "I3", "g",
                 "Q1", "Q2", "Q3", "Q4", "Q5", "Q6", "R1", "R2", "tau1_max"):
        assert variables[name].get("causality") == "parameter", name
    index = {v.get("name"): i + 1 for i, v in enumerate(root.iter("ScalarVariable"))}
    outputs = {int(u.get("index")): u for u in root.find("ModelStructure/Outputs")}
    tau1_deps = set(map(int, outputs[index["tau1"]].get("dependencies").split()))
    assert tau1_deps == {index[n] for n in INPUTS + PLAN_INPUTS + GAIN_COLUMNS}


def test_fmpy_validate_reports_no_problems(controller_fmu):
    fmpy_cli = shutil.which("fmpy") or str(
        __import__("pathlib").Path(sys.executable).with_name("fmpy"))
    result = subprocess.run([fmpy_cli, "validate", str(controller_fmu)], capture_output=True,
                            text=True, timeout=120)
    assert "No problems found" in result.stdout, result.stdout + result.stderr


@pytest.mark.parametrize("tracked_arm", [1, 2])
def test_outputs_match_tracking_controller(open_controller, tracked_arm):
    rng = np.random.default_rng(tracked_arm)
    ctrl = TrackingController(WAcrobotParameters(), tracked_arm)
    first = random_inputs(rng, tracked_arm)
    fmu = open_controller(dict(tracked_arm=tracked_arm), inputs=first)
    assert fmu.outputs() == pytest.approx(expected(ctrl, first), rel=1e-15, abs=1e-15)
    for k in range(20):
        values = random_inputs(rng, tracked_arm)
        assert fmu.step(k * 1e-3, 1e-3, values) == \
            pytest.approx(expected(ctrl, values), rel=1e-15, abs=1e-15)


def test_parameters_reach_the_design(open_controller):
    params = dict(m3=0.8, lc3=0.25, Q1=20.0, R2=0.2, tracked_arm=1, schedule_min=-0.5,
                  schedule_max=0.9, schedule_points=8, tau1_max=0.5)
    ctrl = TrackingController(WAcrobotParameters(m3=0.8, lc3=0.25), 1,
                              Q=(20, 100, 100, 0, 0, 0), R=(0.1, 0.2), schedule_min=-0.5,
                              schedule_max=0.9, schedule_points=8, tau1_max=0.5)
    values = [0.2, 0.5, -0.3, 0.1, -0.2, 0.3, 0.01, 0.02, 0.45, 0.05]
    fmu = open_controller(params, inputs=values)
    assert fmu.outputs() == pytest.approx(expected(ctrl, values), rel=1e-15, abs=1e-15)
    assert fmu.outputs()[0] == pytest.approx(0.5) or abs(fmu.outputs()[0]) < 0.5


def test_outputs_change_only_at_do_step(open_controller):
    """Timing contract: computed from the inputs set before doStep, then held."""
    ctrl = TrackingController()
    first = [0.0, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    fmu = open_controller(inputs=first)
    held = fmu.outputs()
    assert held == pytest.approx(expected(ctrl, first), rel=1e-15)
    second = [0.0, -0.1, 0.05, 0.0, 0.0, 0.0, 0.0, 0.0, 0.2, 0.0]
    fmu.set_inputs(second)
    assert fmu.outputs() == held                    # setReal alone changes nothing
    fmu.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=1e-3)
    assert fmu.outputs() == pytest.approx(expected(ctrl, second), rel=1e-15)


def test_infeasible_reference_during_step_discards_and_keeps_outputs(open_controller):
    fmu = open_controller(dict(tracked_arm=2))
    good = [0.0] * 8 + [0.5, 0.0]
    before = fmu.step(0.0, 1e-3, good)
    with pytest.raises(FMICallException) as info:
        fmu.step(1e-3, 1e-3, [0.0] * 8 + [1.2, 0.0])
    assert info.value.status == FMI_DISCARD
    assert fmu.outputs() == before
    text = " ".join(fmu.log.errors())
    assert "theta3_abs" in text and "feasible range" in text and "0.92" in text
    assert fmu.step(1e-3, 1e-3, good) == before      # recovers (the refused step did not advance)


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_non_finite_input_discards(open_controller, bad):
    fmu = open_controller()
    before = fmu.step(0.0, 1e-3, [0.0] * 10)
    values = [0.0] * 10
    values[INPUTS.index("omega2")] = bad
    with pytest.raises(FMICallException) as info:
        fmu.step(1e-3, 1e-3, values)
    assert info.value.status == FMI_DISCARD
    assert fmu.outputs() == before
    assert any("omega2" in m and "not finite" in m for m in fmu.log.errors())
    fmu.step(1e-3, 1e-3, [0.0] * 10)   # a finite value clears the fault (still at 1 ms)


@pytest.mark.parametrize("parameters, inputs, words", [
    (dict(Q2=-1.0), None, ("Q2", "non-negative")),
    (dict(R1=0.0, R2=0.0), None, ("R1", "positive")),
    (dict(R2=math.nan), None, ("R2", "not finite")),
    (dict(tracked_arm=3), None, ("tracked_arm", "1", "2")),
    (dict(tracked_arm=2, schedule_min=0.0, schedule_max=1.0), None, ("schedule", "0.92")),
    (dict(schedule_points=0), None, ("schedule_points",)),
    (dict(tau2_max=-1.0), None, ("tau2_max", "positive")),
    (dict(m3=-0.7), None, ("m3",)),
    (None, [0.0] * 8 + [2.0, 0.0], ("initial reference", "theta2", "feasible range")),
])
def test_bad_parameters_or_initial_reference_fail_initialisation(open_controller, parameters,
                                                                 inputs, words):
    log = FmuLog()
    with pytest.raises(FMICallException) as info:
        open_controller(parameters, inputs, log)
    assert info.value.status >= FMI_DISCARD    # pythonfmu: fmi2Fatal at exitInitializationMode
    text = log.text()
    for word in words:
        assert word in text, (word, text)


def test_fixed_parameter_change_after_initialisation_is_refused(open_controller):
    # The set itself is refused (fmi2Fatal: pythonfmu 0.7's only non-OK status for a set).
    for call, name, value in (("setInteger", "tracked_arm", 2), ("setReal", "Q1", 1.0)):
        fmu = open_controller()
        with pytest.raises(FMICallException) as info:
            getattr(fmu.fmu, call)([fmu.vr[name]], [value])
        fmu.fatal = True
        assert info.value.status == 4
        text = " ".join(fmu.log.errors())
        assert name in text and "fixed parameter" in text


def test_fmu_state_round_trip(open_controller):
    fmu = open_controller()
    fmu.step(0.0, 1e-3, [0.0, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.3, 0.0])
    state = fmu.fmu.getFMUstate()
    held = fmu.outputs()
    fmu.step(1e-3, 1e-3, [0.0] * 10)
    fmu.fmu.setFMUstate(state)
    assert fmu.outputs() == held
    fmu.fmu.freeFMUstate(state)
