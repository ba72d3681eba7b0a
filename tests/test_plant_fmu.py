"""The plant FMU through fmpy: agreement with the in-process model, FMU state, bad input."""
from __future__ import annotations

import math
import xml.etree.ElementTree as ET
import zipfile

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException

from plant import WAcrobotModel, WAcrobotParameters, advance
from scenarios.engine.fmu_log import FmuLog
from scenarios.verification.cases import SIGNALS
from scenarios.verification.plants import ModelPlant

FMI_OK, FMI_DISCARD, FMI_FATAL = 0, 2, 4

PARAMETERS = ("m1", "m2", "m3", "l1", "l2", "l3", "lc2", "lc3", "I1", "I2", "I3", "g")
STATE = ("theta1", "theta2", "theta3", "omega1", "omega2", "omega3")
START = dict(theta1_start=0.3, theta2_start=0.4, theta3_start=-0.9, omega1_start=0.5,
             omega2_start=-1.0, omega3_start=2.0)


def _model_description(plant_fmu):
    with zipfile.ZipFile(plant_fmu) as z:
        return ET.fromstring(z.read("modelDescription.xml"))


def test_model_description_has_contract_units_descriptions_and_experiment(plant_fmu):
    root = _model_description(plant_fmu)
    variables = {v.get("name"): v for v in root.iter("ScalarVariable")}
    expected = {"tau1": ("input", "N.m"), "tau2": ("input", "N.m"),
                "theta1": ("output", "rad"), "theta2": ("output", "rad"),
                "theta3": ("output", "rad"), "omega1": ("output", "rad/s"),
                "omega2": ("output", "rad/s"), "omega3": ("output", "rad/s"),
                "theta3_abs": ("output", "rad"), "x": ("output", "m"), "energy": ("output", "J")}
    expected.update({f"{n}_start": ("parameter", u) for n, u in
                     zip(STATE, ("rad",) * 3 + ("rad/s",) * 3)})
    expected.update({n: ("parameter", u) for n, u in zip(
        PARAMETERS, ("kg",) * 3 + ("m",) * 5 + ("kg.m2",) * 3 + ("m/s2",))})
    for name, (causality, unit) in expected.items():
        assert name in variables, name
        assert variables[name].get("causality") == causality, name
        assert variables[name].find("Real").get("unit") == unit, name
    for name, v in variables.items():
        assert v.get("description"), f"{name} has no description"
        real = v.find("Real")
        if real is not None:
            assert real.get("unit"), f"{name} has no unit"
    units = {u.get("name") for u in root.iter("Unit")}
    assert {"rad", "rad/s", "N.m", "J", "kg", "m", "kg.m2", "m/s2"} <= units
    experiment = root.find("DefaultExperiment")
    assert experiment is not None and float(experiment.get("stepSize")) > 0


def test_fmpy_validate_reports_no_problems(plant_fmu):
    from fmpy.validation import validate_fmu
    assert validate_fmu(str(plant_fmu)) == []


def test_outputs_match_in_process_advance(open_plant):
    """Same code, same arithmetic: the FMU trace equals the in-process plant.advance trace."""
    fmu = open_plant(START)
    model = WAcrobotModel()
    ref = ModelPlant(model, [START[f"{n}_start"] for n in STATE])
    assert fmu.outputs() == pytest.approx(ref.outputs(), abs=1e-15)
    t = 0.0
    for h in [1e-3] * 50 + [0.01] * 20 + [0.0037] * 10 + [0.05] * 4:
        tau1, tau2 = 0.05 * math.sin(3.0 * t), 0.4 * math.cos(2.0 * t)
        fmu.step(t, h, tau1, tau2)
        ref.step(t, h, tau1, tau2)
        t += h
        np.testing.assert_allclose(fmu.outputs(), ref.outputs(), rtol=1e-13, atol=1e-13)
    out = dict(zip(SIGNALS, fmu.outputs()))
    assert out["theta3_abs"] == pytest.approx(out["theta2"] + out["theta3"], abs=1e-15)
    assert out["x"] == pytest.approx(WAcrobotParameters().l1 * out["theta1"], abs=1e-15)
    assert out["energy"] == pytest.approx(model.energy(*[out[n] for n in STATE]), rel=1e-14)


def test_parameters_reach_the_model(open_plant):
    params = dict(m3=0.9, lc3=0.2, g=9.7)
    fmu = open_plant(START, parameters=params)
    ref = ModelPlant(WAcrobotModel(WAcrobotParameters().replace(**params)),
                     [START[f"{n}_start"] for n in STATE])
    for k in range(20):
        fmu.step(k * 0.01, 0.01, 0.0, 0.1)
        ref.step(k * 0.01, 0.01, 0.0, 0.1)
    np.testing.assert_allclose(fmu.outputs(), ref.outputs(), rtol=1e-13, atol=1e-13)


def test_angles_are_not_wrapped(open_plant):
    # The first arm starts past the hanging position with enough speed to keep turning.
    fmu = open_plant(initial=dict(theta2_start=3.0, omega2_start=25.0, omega1_start=-20.0))
    trace = []
    for k in range(100):
        fmu.step(k * 0.01, 0.01, 0.0, 0.0)
        trace.append(dict(zip(SIGNALS, fmu.outputs())))
    assert abs(trace[-1]["theta1"]) > 2 * math.pi     # the wheel rolled more than a turn
    theta2 = np.array([row["theta2"] for row in trace])
    assert theta2.max() > 2 * math.pi                  # past a full turn: no wrapping
    assert np.max(np.abs(np.diff(theta2))) < 1.0       # and no 2 pi jumps


def test_fmu_state_replay_gives_identical_outputs(open_plant):
    fmu = open_plant(START)
    for k in range(10):
        fmu.step(k * 0.01, 0.01, 0.02, 0.1)
    saved = fmu.fmu.getFMUstate()
    serialized = fmu.fmu.serializeFMUstate(saved)

    def run():
        rows = []
        for k in range(10, 40):
            fmu.step(k * 0.01, 0.01, 0.02 * math.sin(k), 0.3 * math.cos(k))
            rows.append(fmu.outputs())
        return rows

    first = run()
    fmu.fmu.setFMUstate(saved)
    second = run()
    fmu.fmu.setFMUstate(fmu.fmu.deSerializeFMUstate(serialized))
    third = run()
    assert first == second == third
    fmu.fmu.freeFMUstate(saved)


def _discarded(fmu, t, h, tau1, tau2):
    with pytest.raises(FMICallException) as info:
        fmu.step(t, h, tau1, tau2)
    return info.value.status


@pytest.mark.parametrize("name, index", [("tau1", 0), ("tau2", 1)])
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_torque_discards_step_and_keeps_state(open_plant, name, index, bad):
    log = FmuLog()
    fmu = open_plant(START, log=log)
    fmu.step(0.0, 0.01, 0.01, 0.05)
    before = fmu.outputs()
    torques = [0.01, 0.05]
    torques[index] = bad
    assert _discarded(fmu, 0.01, 0.01, *torques) == FMI_DISCARD
    assert fmu.outputs() == before
    messages = " ".join(log.errors())
    assert name in messages and "not finite" in messages
    # A finite value clears the fault; the instance carries on from the kept state.
    fmu.step(0.01, 0.01, 0.01, 0.05)
    assert fmu.outputs() != before


@pytest.mark.parametrize("h", [0.0, -1e-3, math.nan])
def test_non_positive_step_is_refused(open_plant, h):
    log = FmuLog()
    fmu = open_plant(START, log=log)
    before = fmu.outputs()
    assert _discarded(fmu, 0.0, h, 0.0, 0.0) == FMI_DISCARD
    assert fmu.outputs() == before
    assert any("communication step" in m and "positive" in m for m in log.errors())
    fmu.step(0.0, 1e-3, 0.0, 0.0)


def test_runaway_state_discards_and_keeps_last_good_state(open_plant):
    log = FmuLog()
    fmu = open_plant(START, log=log)
    fmu.step(0.0, 0.01, 0.0, 0.1)
    before = fmu.outputs()
    # Finite but absurd: the accelerations overflow to inf/nan within the step.
    assert _discarded(fmu, 0.01, 0.01, 0.0, 1e300) == FMI_DISCARD
    assert fmu.outputs() == before
    assert any("non-finite" in m and "last good state kept" in m for m in log.errors())
    fmu.step(0.01, 0.01, 0.0, 0.1)
    assert all(math.isfinite(v) for v in fmu.outputs())


@pytest.mark.parametrize("parameters, names", [
    (dict(m2=-1.0), ("m2", "-1")),
    (dict(lc2=0.2), ("lc2", "l2")),
    (dict(lc3=0.5), ("lc3", "l3")),
    (dict(g=math.nan), ("g", "nan")),
    (dict(I3=0.0), ("I3",)),
    (dict(max_substep=0.0), ("max_substep",)),
])
def test_invalid_parameters_fail_initialisation_with_named_message(open_plant, parameters, names):
    log = FmuLog()
    with pytest.raises(FMICallException) as info:
        open_plant(START, parameters=parameters, log=log)
    assert info.value.status >= FMI_DISCARD       # pythonfmu: fmi2Fatal
    text = log.text()
    for name in names:
        assert name in text, (name, text)
    # A fresh instance of the same FMU in the same process works.
    fmu = open_plant(START)
    fmu.step(0.0, 0.01, 0.0, 0.0)
    assert all(math.isfinite(v) for v in fmu.outputs())


def test_fixed_parameter_change_after_initialisation_is_refused(open_plant):
    log = FmuLog()
    fmu = open_plant(START, log=log)
    # The set itself is refused (pythonfmu 0.7 can only say so with fmi2Fatal, see
    # fmu_src.runtime.base); the instance may then only be freed.
    with pytest.raises(FMICallException) as info:
        fmu.fmu.setReal([fmu.vr["m2"]], [5.0])
    fmu.driver.fatal = True   # a raw fmpy call bypassed the stepper: tell its driver
    assert info.value.status == 4
    assert any("m2" in m and "fixed parameter" in m for m in log.errors())


def test_default_experiment_runs_with_simulate_fmu(plant_fmu):
    from fmpy import simulate_fmu
    result = simulate_fmu(str(plant_fmu), stop_time=0.1, output_interval=0.01,
                          start_values=dict(theta2_start=0.1), debug_logging=True)
    assert result["time"][-1] == pytest.approx(0.1)
    state = (0.0, 0.1, 0.0, 0.0, 0.0, 0.0)
    model = WAcrobotModel()
    for _ in range(100):
        state = advance(model.derivatives, state, 0.0, 0.0, 1e-3)
    assert result["theta2"][-1] == pytest.approx(state[1], abs=1e-9)
