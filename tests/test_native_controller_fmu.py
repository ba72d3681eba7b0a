"""The native WAcrobotController FMU (fmu_src/native/controller) against the pythonfmu one.

Both flavours get the same parameters and the same input sequence through fmpy and must give
the same outputs (the Python controller is the reference); bad parameters, infeasible
references and FMU states from other instances are handled as the FMI 2.0 state machine and
the pythonfmu flavour demand, with a message naming the cause.
"""
from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave

from scenarios.engine.fmu_log import FmuLog
from scenarios.runner import CONTROLLER, PLANT, run_scenario_fmu

FMI_DISCARD, FMI_ERROR = 2, 3
INPUTS = ("theta1", "theta2", "theta3", "omega1", "omega2", "omega3",
          "x_ref", "v_ref", "arm_ref", "arm_rate_ref")
OUTPUTS = ("tau1", "tau2", "theta2_ref", "theta3_abs_ref", "tau2_eq", "theta2_error",
           "omega2_error", "theta3_abs_error", "omega3_abs_error")
PLAN_INPUTS = ("theta1_plan", "theta2_plan", "theta3_plan", "omega1_plan", "omega2_plan",
               "omega3_plan", "tau1_ff", "tau2_ff")


@pytest.fixture(scope="module")
def native_controller(native_fmu_dir, tmp_path_factory):
    path = native_fmu_dir / f"{CONTROLLER}.fmu"
    return path, extract(str(path), unzipdir=str(tmp_path_factory.mktemp("native_ctrl")))


@pytest.fixture(scope="module")
def python_controller(fmu_dir, tmp_path_factory):
    path = fmu_dir / f"{CONTROLLER}.fmu"
    return path, extract(str(path), unzipdir=str(tmp_path_factory.mktemp("python_ctrl")))


class Controller:
    """One controller instance through fmpy, logging on; ``init`` returns the FMI status."""

    def __init__(self, fmu, name="ctrl"):
        path, unzip_dir = fmu
        self.md = read_model_description(str(path))
        self.var = {v.name: v for v in self.md.modelVariables}
        self.log = FmuLog()
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=unzip_dir,
                             modelIdentifier=CONTROLLER, instanceName=name)
        self.fmu.instantiate(callbacks=self.log.callbacks, loggingOn=True)
        self.fatal = False

    def set(self, name, value):
        v = self.var[name]
        if v.type == "Integer":
            self.fmu.setInteger([v.valueReference], [int(value)])
        elif v.type == "Boolean":
            self.fmu.setBoolean([v.valueReference], [bool(value)])
        else:
            self.fmu.setReal([v.valueReference], [float(value)])

    def init(self, parameters=None, inputs=None):
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        for name, value in (parameters or {}).items():
            self.set(name, value)
        self.set_inputs([0.0] * 10 if inputs is None else inputs)
        initial = self.outputs()   # read in initialisation mode, as libcosim does
        try:
            self.fmu.exitInitializationMode()
        except FMICallException as exc:
            self.fatal = exc.status == 4
            return exc.status, initial
        return 0, initial

    def set_inputs(self, values):
        self.fmu.setReal([self.var[n].valueReference for n in INPUTS], list(values))

    def outputs(self):
        return np.array(self.fmu.getReal([self.var[n].valueReference for n in OUTPUTS]))

    def step(self, t, h, values):
        self.set_inputs(values)
        self.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)
        return self.outputs()

    def close(self):
        if self.fatal:   # after fmi2Fatal FMI forbids calling into the instance
            return
        try:
            self.fmu.terminate()
        except FMICallException:   # not allowed after a failed initialisation
            pass
        self.fmu.freeInstance()


def input_sequence(tracked_arm, n, seed):
    """Plant-like states and smooth references that also leave the default gain grid."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 1e-3
    arm = (0.85 if tracked_arm == 1 else 0.6) * np.sin(2 * np.pi * t / (n * 1e-3)) * 1.5
    arm = np.clip(arm, -1.3, 1.3) if tracked_arm == 1 else np.clip(arm, -0.9, 0.9)
    refs = np.column_stack([0.3 * t, 0.3 + 0 * t, arm, np.gradient(arm, t)])
    states = rng.normal(0.0, [5.0, 0.2, 0.2, 2.0, 0.5, 0.5], size=(n, 6))
    states[:, 1] += arm if tracked_arm == 1 else 0.0
    return np.hstack([states, refs])


CASES = {
    "defaults": {},
    "second_arm": dict(tracked_arm=2),
    "reaction_weights_limits": dict(wheel_reaction=True, Q1=1.0, Q2=50.0, Q3=20.0, Q4=0.5,
                                    Q5=0.1, Q6=0.2, R1=1.0, R2=0.05, tau1_max=0.05,
                                    tau2_max=0.6),
    # every design-model parameter off its default (a value-reference mix-up would show)
    "design_model_grid": dict(m1=1.3, m2=0.3, m3=0.8, l1=0.055, l2=0.16, l3=0.47, lc2=0.08,
                              lc3=0.2, I1=1.6e-3, I2=6.2e-4, I3=1.1e-2, g=9.7,
                              schedule_min=-0.4, schedule_max=0.9, schedule_points=6),
    "fixed_gain": dict(tracked_arm=2, schedule_min=0.25, schedule_max=0.25,
                       schedule_points=1, tau2_max=1e9),
}


@pytest.mark.parametrize("case", CASES)
def test_native_outputs_equal_pythonfmu_step_by_step(native_controller, python_controller,
                                                     case):
    params = CASES[case]
    arm = params.get("tracked_arm", 1)
    inputs = input_sequence(arm, 300, seed=len(case))
    native, python = Controller(native_controller), Controller(python_controller)
    try:
        status_n, initial_n = native.init(params, inputs[0])
        status_p, initial_p = python.init(params, inputs[0])
        assert status_n == status_p == 0, native.log.text()
        # K e with |K| ~ 300 and |e| ~ 5: gains equal to ~1e-12 give torques equal to ~1e-9
        # absolute, 1e-12 of the largest torque
        for a, b in ((initial_n, initial_p), (native.outputs(), python.outputs())):
            assert np.max(np.abs(a - b)) <= 1e-10 * max(1.0, np.max(np.abs(b)))
        out_n = np.array([native.step(k * 1e-3, 1e-3, u) for k, u in enumerate(inputs[1:])])
        out_p = np.array([python.step(k * 1e-3, 1e-3, u) for k, u in enumerate(inputs[1:])])
    finally:
        native.close()
        python.close()
    scale = np.max(np.abs(out_p), axis=0)
    assert np.all(np.abs(out_n - out_p) <= 1e-10 * np.maximum(scale, 1.0))
    if "tau1_max" in params:   # the saturation was active, not just configured
        assert np.sum(np.abs(out_n[:, 0]) == params["tau1_max"]) > 10
    assert not native.log.errors()


@pytest.mark.parametrize("params", [dict(mode=2), dict(mode=2, tracked_arm=2, tau2_max=0.5)])
def test_dynamic_mode_equals_pythonfmu_step_by_step(native_controller, python_controller,
                                                     params):
    arm = params.get("tracked_arm", 1)
    inputs = input_sequence(arm, 200, seed=13)
    rng = np.random.default_rng(5)
    plans = np.hstack([inputs[:, :6] + rng.normal(0.0, 0.05, (200, 6)),
                       rng.normal(0.0, 0.5, (200, 2))])
    runs = []
    for fmu in (native_controller, python_controller):
        ctrl = Controller(fmu)
        try:
            ctrl.fmu.setupExperiment(startTime=0.0)
            ctrl.fmu.enterInitializationMode()
            for name, value in params.items():
                ctrl.set(name, value)
            ctrl.fmu.setReal([ctrl.var[n].valueReference for n in PLAN_INPUTS], list(plans[0]))
            ctrl.set_inputs(inputs[0])
            ctrl.fmu.exitInitializationMode()
            out = [ctrl.outputs()]
            for k in range(1, 200):
                ctrl.fmu.setReal([ctrl.var[n].valueReference for n in PLAN_INPUTS],
                                 list(plans[k]))
                out.append(ctrl.step((k - 1) * 1e-3, 1e-3, inputs[k]))
            runs.append(np.array(out))
        finally:
            ctrl.close()
    native, python = runs
    np.testing.assert_array_equal(native[:, 2], plans[:, 1])   # the planned angles
    assert np.max(np.abs(native - python)) <= 1e-10 * max(1.0, np.max(np.abs(python)))


BAD = [
    (dict(mode=4), "mode = 4"),
    (dict(tracked_arm=3), "tracked_arm"),
    (dict(schedule_points=0), "schedule_points"),
    (dict(schedule_points=1, schedule_min=0.1, schedule_max=0.2), "schedule_points = 1"),
    (dict(tracked_arm=2, schedule_min=-0.5, schedule_max=1.0), "schedule_max"),
    (dict(m1=-1.0), "m1"),
    (dict(lc3=0.5), "lc3"),
    (dict(Q2=-1.0), "Q2"),
    (dict(R1=0.0), "R1"),
    (dict(tau1_max=-2.0), "tau1_max"),
    (dict(g=0.0), "grid point 1 of 25"),      # not stabilisable: the design fails there
]


@pytest.mark.parametrize("params,name", BAD, ids=[n for _, n in BAD])
def test_invalid_parameter_set_is_fmi2error_naming_it(native_controller, params, name):
    ctrl = Controller(native_controller)
    try:
        status, _ = ctrl.init(params)
        assert status == FMI_ERROR
        errors = [r.message for r in ctrl.log.records if r.status == "error"]
        assert any("invalid parameters" in m and name in m for m in errors), ctrl.log.text()
        with pytest.raises(FMICallException):   # the instance is unusable, and says so
            ctrl.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=1e-3)
    finally:
        ctrl.close()


def test_infeasible_reference_discards_the_step_and_keeps_the_outputs(native_controller):
    ctrl = Controller(native_controller)
    try:
        assert ctrl.init(dict(tracked_arm=2), [0.0] * 8 + [0.3, 0.0])[0] == 0
        good = ctrl.step(0.0, 1e-3, [0.0] * 8 + [0.3, 0.0])
        with pytest.raises(FMICallException) as exc:
            ctrl.step(1e-3, 1e-3, [0.0] * 8 + [1.0, 0.0])   # |theta3_abs| > arcsin C = 0.921
        assert exc.value.status == FMI_DISCARD
        np.testing.assert_array_equal(ctrl.outputs(), good)
        assert "reference refused, outputs kept: no equilibrium for theta3_abs = 1 rad" in \
            ctrl.log.errors()[-1]
        after = ctrl.step(1e-3, 1e-3, [0.0] * 8 + [0.4, 0.0])   # a valid one steps again
        assert after[3] == 0.4
    finally:
        ctrl.close()


def test_overflowing_inputs_discard_the_step_like_pythonfmu(native_controller,
                                                           python_controller):
    huge = [1e308, -1e308, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.2, 0.0]   # K e = -inf + inf
    for fmu in (native_controller, python_controller):
        ctrl = Controller(fmu)
        try:
            assert ctrl.init({}, [0.0] * 8 + [0.2, 0.0])[0] == 0
            good = ctrl.step(0.0, 1e-3, [0.0] * 8 + [0.2, 0.0])
            with pytest.raises(FMICallException) as exc:
                ctrl.step(1e-3, 1e-3, huge)
            assert exc.value.status == FMI_DISCARD
            np.testing.assert_array_equal(ctrl.outputs(), good)
            assert "reference refused, outputs kept: non-finite outputs tau1 = nan" in \
                ctrl.log.errors()[-1]
            assert "from the inputs theta1 = 1e+308, theta2 = -1e+308" in ctrl.log.errors()[-1]
        finally:
            ctrl.close()


def test_infeasible_initial_reference_fails_initialisation(native_controller):
    ctrl = Controller(native_controller)
    try:
        status, _ = ctrl.init({}, [0.0] * 8 + [1.7, 0.0])   # theta2 beyond pi/2
        assert status == FMI_ERROR
        assert "initial reference refused: no equilibrium for theta2 = 1.7 rad" in \
            ctrl.log.text()
    finally:
        ctrl.close()


def test_fmu_state_of_another_instance_brings_its_gain_table(native_controller):
    first, second = Controller(native_controller, "a"), Controller(native_controller, "b")
    u = [0.1, 0.05, -0.02, 0.3, 0.1, -0.2, 0.004, 0.1, 0.35, 0.2]
    try:
        assert first.init({}, u)[0] == 0
        assert second.init(dict(R1=1.0, R2=0.5, Q1=3.0), u)[0] == 0
        own = first.fmu.getFMUstate()
        out_first, out_second = first.step(0.0, 1e-3, u), second.step(0.0, 1e-3, u)
        assert np.max(np.abs(out_first[:2] - out_second[:2])) > 1e-3   # different designs
        blob = second.fmu.serializeFMUstate(second.fmu.getFMUstate())
        first.fmu.setFMUstate(first.fmu.deSerializeFMUstate(blob))
        np.testing.assert_array_equal(first.step(1e-3, 1e-3, u), second.step(1e-3, 1e-3, u))
        first.fmu.setFMUstate(own)   # and back: the original design again
        np.testing.assert_array_equal(first.step(0.0, 1e-3, u), out_first)
        first.fmu.freeFMUstate(own)
    finally:
        first.close()
        second.close()


@pytest.mark.parametrize("name", ("wheels-and-arm", "second-arm"))
def test_closed_loop_with_the_native_controller_equals_pythonfmu(native_fmu_dir, fmu_dir,
                                                                 fmu_runs, name):
    # the pythonfmu plant with the native controller, against the session's all-pythonfmu run
    scenario, python = fmu_runs[name, "gauss-seidel"]
    mixed = run_scenario_fmu(scenario, {PLANT: fmu_dir / f"{PLANT}.fmu",
                                        CONTROLLER: native_fmu_dir / f"{CONTROLLER}.fmu"})
    assert python.error is None and mixed.error is None
    assert python.columns == mixed.columns
    assert mixed.data.shape == python.data.shape == (scenario.n_steps + 1, len(mixed.columns))
    assert np.max(np.abs(mixed.data - python.data)) <= 1e-9


@pytest.mark.parametrize("changes", [
    {}, dict(R1=1.0, tracked_arm=2), dict(m3=0.9), dict(I2=0.011), dict(Q3=7.0),
    dict(schedule_points=9), dict(tau2_max=0.001)])
def test_a_reset_instance_designs_for_its_new_parameters(native_controller, changes):
    """fmi2Reset keeps the gain table for the next initialisation (a sweep's runs that share
    the design inputs design once); with any design input changed, the next initialisation
    designs for the new values: the outputs are those of a fresh instance, step by step, also
    after going back to the first parameters."""
    u = [0.1, 0.05, -0.02, 0.3, 0.1, -0.2, 0.004, 0.1, 0.35, 0.2]
    reused = Controller(native_controller, "reused")
    fresh = [Controller(native_controller, f"fresh{i}") for i in range(2)]
    try:
        assert reused.init({}, u)[0] == 0
        reused.step(0.0, 1e-3, u)
        for parameters, other in ((changes, fresh[0]), ({}, fresh[1])):
            reused.fmu.reset()
            assert reused.init(dict(parameters), u)[0] == 0
            assert other.init(dict(parameters), u)[0] == 0
            for k in range(3):
                np.testing.assert_array_equal(reused.step(k * 1e-3, 1e-3, u),
                                              other.step(k * 1e-3, 1e-3, u))
        if changes:
            assert np.max(np.abs(fresh[0].step(3e-3, 1e-3, u)[:2]
                                 - fresh[1].step(3e-3, 1e-3, u)[:2])) > 0.0
    finally:
        reused.close()
        for c in fresh:
            c.close()


def test_rebuilt_from_its_listed_sources_gives_the_same_outputs(native_controller, tmp_path):
    # what another platform's tool does: compile exactly the SourceFiles of the model
    # description from sources/ (plain cc, none of our flags; fmpy's CMake route is tested on
    # the plant in test_native_build.py) and get the same controller
    import subprocess
    import xml.etree.ElementTree as ET
    path, _ = native_controller
    rebuilt = Path(extract(str(path), unzipdir=str(tmp_path / "rebuilt")))
    shutil.rmtree(rebuilt / "binaries")
    listed = [f.get("name") for f in
              ET.parse(rebuilt / "modelDescription.xml").find("CoSimulation/SourceFiles")]
    assert {"controller_core.c", "care.c", "wacrobot_controller.c", "fmi_layer.c"} <= set(listed)
    binary = rebuilt / "binaries" / "linux64" / f"{CONTROLLER}.so"
    binary.parent.mkdir(parents=True)
    compiler = shutil.which("cc") or shutil.which("gcc")
    subprocess.run([compiler, "-shared", "-fPIC", "-O0", f"-I{rebuilt / 'sources'}", "-o",
                    str(binary), *(str(rebuilt / "sources" / n) for n in listed), "-lm"],
                   check=True, capture_output=True, text=True)
    inputs = input_sequence(2, 100, seed=3)
    runs = []
    for fmu in (native_controller, (path, str(rebuilt))):
        ctrl = Controller(fmu)
        try:
            assert ctrl.init(dict(tracked_arm=2, tau2_max=0.5), inputs[0])[0] == 0
            runs.append([ctrl.step(k * 1e-3, 1e-3, u) for k, u in enumerate(inputs[1:])])
        finally:
            ctrl.close()
    np.testing.assert_allclose(runs[1], runs[0], rtol=1e-12, atol=1e-12)
