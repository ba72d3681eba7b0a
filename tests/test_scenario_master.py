"""The generic fmpy master with the plant FMU alone: stepping, rows, failures, warnings."""
from __future__ import annotations

import math
import re
import warnings

import numpy as np
import pytest

from plant import WAcrobotModel, advance
from scenarios.engine.master import (
    FMIStatusError,
    FMUSpec,
    Master,
    MasterError,
    NonFiniteOutputError,
    StepLimitWarning,
    WiringError,
)


def _plant_master(plant_fmu, start, stop=0.2, step=1e-3, **kw):
    return Master([FMUSpec("plant", str(plant_fmu), start)], [],
                  ["plant.tau1", "plant.tau2"],
                  [("theta2", "plant.theta2"), ("theta3", "plant.theta3"), ("tau2", "plant.tau2")],
                  step_size=step, stop_time=stop, **kw)


def test_plant_alone_matches_the_integrator_and_integer_time(plant_fmu):
    steps = 200
    torques = np.column_stack([0.01 * np.sin(np.arange(steps + 1)), np.full(steps + 1, 0.02)])
    result = _plant_master(plant_fmu, {"theta2_start": 0.01}).run(torques)
    assert result.ok, result.error
    assert result.data.shape == (steps + 1, 4)
    # t_k = k h exactly (no accumulated drift)
    assert np.array_equal(result.column("time"), 1e-3 * np.arange(steps + 1))
    # independent loop on plant/ with the same held torques
    model = WAcrobotModel()
    y = (0.0, 0.01, 0.0, 0.0, 0.0, 0.0)
    for k in range(steps):
        y = advance(model.derivatives, y, torques[k, 0], torques[k, 1], 1e-3)
    assert result.column("theta2")[-1] == pytest.approx(y[1], abs=1e-12)
    assert result.column("theta3")[-1] == pytest.approx(y[2], abs=1e-12)
    # the recorded input is the value applied over the step from t_k
    assert np.array_equal(result.column("tau2")[:-1], torques[:-1, 1])
    assert result.start_values == {"plant": {"theta2_start": 0.01}}


def test_non_finite_input_stops_with_fmu_call_time_and_message(plant_fmu):
    torques = np.zeros((201, 2))
    torques[5, 0] = math.nan
    rows = []

    class Sink:
        def write(self, block):
            rows.append(np.array(block))

    result = _plant_master(plant_fmu, {}).run(torques, sink=Sink(), chunk=2)
    assert not result.ok
    err = result.error
    assert isinstance(err, FMIStatusError)
    assert err.instance == "plant" and err.call == "fmi2DoStep"
    assert err.time == pytest.approx(5e-3)
    assert "not finite" in str(err)             # the FMU's own log message is in the error
    # the rows before the failure are kept and were all handed to the sink
    assert len(result.data) == 5
    assert np.array_equal(np.vstack(rows), result.data)


def test_invalid_parameter_is_fatal_at_initialisation_and_named(plant_fmu):
    result = _plant_master(plant_fmu, {"m1": -1.0}).run(np.zeros((201, 2)))
    assert isinstance(result.error, FMIStatusError)
    assert result.error.call == "fmi2ExitInitializationMode"
    assert result.error.fatal
    assert "m1" in str(result.error)
    assert len(result.data) == 0
    # the fatal instance was left alone (not freed, FMI forbids it) and the host is sound
    again = _plant_master(plant_fmu, {"theta2_start": 0.01}, stop=0.01).run(np.zeros((11, 2)))
    assert again.ok and 0.01 < again.column("theta2")[-1] < 0.0101


@pytest.mark.parametrize("external, record, start, expected", [
    (["plant.tau1", "plant.tau9"], [("x", "plant.x")], {}, "plant has no variable 'tau9'|"
     "external input plant.tau9"),
    (["plant.tau1"], [("x", "robot.x")], {}, "unknown instance"),
    (["plant.x"], [], {}, "external input plant.x is a Real output, not a Real input"),
    (["plant.tau1", "plant.tau1"], [], {}, "driven twice"),
    (["plant.tau1"], [("m", "plant.m1")], {}, "not a Real input or output"),
    (["plant.tau1"], [], {"m7": 1.0}, "start value plant.m7"),
    (["plant.tau1"], [], {"x": 1.0}, "cannot be set"),
])
def test_bad_wiring_is_refused_when_the_master_is_built(plant_fmu, external, record, start,
                                                        expected):
    with pytest.raises(WiringError) as caught:
        Master([FMUSpec("plant", str(plant_fmu), start)], [], external, record,
               step_size=1e-3, stop_time=0.01)
    assert re.search(expected.replace(".", r"\."), str(caught.value)), str(caught.value)
    assert isinstance(caught.value, MasterError) and isinstance(caught.value, ValueError)
    assert "\n" not in str(caught.value)          # one clear line


def test_repeated_runs_are_identical_and_keep_their_own_log(plant_fmu):
    master = _plant_master(plant_fmu, {"theta2_start": 0.01}, stop=0.01)
    torques = np.column_stack([np.linspace(0.0, 0.01, 11), np.full(11, 0.02)])
    first, second = master.run(torques), master.run(torques)
    assert first.ok and second.ok
    assert np.array_equal(first.data, second.data)
    assert len(first.log) == len(second.log) > 0   # the log does not grow across runs
    assert sum("start values" in r.message for r in second.log) == 1


def test_non_finite_output_stops_the_run(plant_fmu):
    # A huge torque on a light wheel overflows the state within a few steps.
    torques = np.full((201, 2), 1e300)
    result = _plant_master(plant_fmu, {}).run(torques)
    assert not result.ok
    assert isinstance(result.error, (NonFiniteOutputError, FMIStatusError))
    assert result.error.instance == "plant"


def test_step_above_the_known_limit_warns(plant_fmu):
    m = _plant_master(plant_fmu, {}, stop=0.02, step=2e-3, stable_step_limit=1e-3)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = m.run(np.zeros((11, 2)))
    assert result.ok
    assert any(issubclass(w.category, StepLimitWarning) for w in caught)
    assert any("exceeds the known stable limit" in r.message for r in result.log)


def test_invalid_master_arguments():
    with pytest.raises(ValueError, match="coupling"):
        Master([], [], [], [], step_size=1e-3, stop_time=1.0, coupling="random")
    with pytest.raises(ValueError, match="whole steps"):
        Master([], [], [], [], step_size=0.3, stop_time=1.0)


@pytest.mark.parametrize("coupling", ["gauss-seidel", "jacobi"])
def test_crossed_wiring_between_two_plants_matches_an_independent_loop(plant_fmu, coupling):
    # Plant b is driven by plant a's arm angles in crossed order (a.theta3 -> b.tau1,
    # a.theta2 -> b.tau2) and a by external torques listed in reverse: neither copy is one
    # contiguous run, so the master's per-run copies are exercised against plant/ directly.
    steps, h = 100, 1e-3
    ext = np.column_stack([np.full(steps + 1, 0.02), 0.01 * np.cos(np.arange(steps + 1))])
    master = Master(
        [FMUSpec("a", str(plant_fmu), {"theta2_start": 0.01}),
         FMUSpec("b", str(plant_fmu), {"theta2_start": -0.01})],
        [("a.theta3", "b.tau1"), ("a.theta2", "b.tau2")],
        ["a.tau2", "a.tau1"],
        [("a_theta2", "a.theta2"), ("a_theta3", "a.theta3"), ("b_tau1", "b.tau1"),
         ("b_tau2", "b.tau2"), ("b_theta2", "b.theta2"), ("b_theta1", "b.theta1")],
        step_size=h, stop_time=steps * h, coupling=coupling)
    result = master.run(ext)
    assert result.ok, result.error

    model = WAcrobotModel()
    ya = (0.0, 0.01, 0.0, 0.0, 0.0, 0.0)
    yb = (0.0, -0.01, 0.0, 0.0, 0.0, 0.0)
    b_inputs = []
    for k in range(steps):
        ya_next = advance(model.derivatives, ya, ext[k, 1], ext[k, 0], h)
        source = ya_next if coupling == "gauss-seidel" else ya
        b_inputs.append((source[2], source[1]))
        yb = advance(model.derivatives, yb, source[2], source[1], h)
        ya = ya_next
    b_inputs = np.array(b_inputs)
    assert np.allclose(result.column("b_tau1")[:-1], b_inputs[:, 0], rtol=0, atol=1e-13)
    assert np.allclose(result.column("b_tau2")[:-1], b_inputs[:, 1], rtol=0, atol=1e-13)
    assert result.column("a_theta2")[-1] == pytest.approx(ya[1], abs=1e-12)
    assert result.column("a_theta3")[-1] == pytest.approx(ya[2], abs=1e-12)
    assert result.column("b_theta2")[-1] == pytest.approx(yb[1], abs=1e-12)
    assert result.column("b_theta1")[-1] == pytest.approx(yb[0], abs=1e-12)
    assert abs(yb[0]) > 1e-6    # b was really driven through the crossed connections
    # Row k holds a's outputs at t_k; b's inputs are those of its step from t_k.
    shift = 1 if coupling == "gauss-seidel" else 0
    assert np.array_equal(result.column("b_tau1")[:-1],
                          result.column("a_theta3")[shift:steps + shift])


@pytest.mark.parametrize("chunk", [0, -3, 2.5, True])
def test_a_chunk_that_is_not_a_positive_whole_number_is_refused(plant_fmu, chunk):
    with pytest.raises(ValueError, match="chunk must be a positive whole number"):
        _plant_master(plant_fmu, {}, stop=0.01).run(np.zeros((11, 2)), chunk=chunk)


@pytest.mark.parametrize("chunk", [1, 3, 10, 11, 10_000])
def test_rows_and_sink_blocks_do_not_depend_on_the_chunk(plant_fmu, chunk):
    torques = np.column_stack([0.01 * np.sin(np.arange(11)), np.full(11, 0.02)])
    master = _plant_master(plant_fmu, {"theta2_start": 0.01}, stop=0.01)
    blocks, calls = [], []

    class Sink:
        def write(self, block):
            blocks.append(np.array(block))

    result = master.run(torques, sink=Sink(), progress=calls.append, chunk=chunk)
    reference = master.run(torques, chunk=1000)
    assert result.ok and np.array_equal(result.data, reference.data)
    assert np.array_equal(np.vstack(blocks), result.data)     # every row once, in order
    assert calls == list(range(chunk, 10, chunk)) + [10]      # after each block and the last
