"""The tracking law, in-process closed loops with the plant, and the scenario bounds."""
import math

import numpy as np
import pytest

from controller import LSPB, TrackingController
from plant import (
    InfeasibleEquilibrium,
    WAcrobotModel,
    WAcrobotParameters,
    advance,
    equilibrium_first_arm,
    equilibrium_second_arm,
)

P = WAcrobotParameters()
MODEL = WAcrobotModel(P)
STEP = 1e-3


@pytest.fixture(scope="module")
def arm1():
    return TrackingController(P, 1)


@pytest.fixture(scope="module")
def arm2():
    return TrackingController(P, 2)


def test_output_is_the_documented_law(arm1):
    state = (3.1, 0.42, -0.71, 0.2, -0.1, 0.3)
    out = arm1.output(state, 0.15, 0.05, 0.4, 0.02)
    ref = arm1.reference_state(0.15, 0.05, 0.4, 0.02)
    u = np.array([0.0, ref.tau2_eq]) - arm1.schedule.gain(0.4) @ (np.array(state) - ref.state)
    assert (out.tau1, out.tau2) == pytest.approx(tuple(u), rel=1e-13, abs=1e-13)
    assert (out.theta2_ref, out.theta3_abs_ref, out.tau2_eq) == \
        (ref.theta2_ref, ref.theta3_abs_ref, ref.tau2_eq)


def test_at_reference_the_output_is_the_feed_forward(arm2):
    ref = arm2.reference_state(0.0, 0.0, 0.5, 0.0)
    out = arm2.output(ref.state, 0.0, 0.0, 0.5, 0.0)
    assert out.tau1 == 0.0 and out.tau2 == ref.tau2_eq
    assert out.tau2_eq == pytest.approx(-P.m3 * P.lc3 * P.g * math.sin(0.5), rel=1e-15)


def test_saturation():
    ctrl = TrackingController(P, 1, tau1_max=0.05, tau2_max=0.2)
    out = ctrl.output((0.0, 0.3, 0.0, 0.0, 0.0, 0.0), 0.0, 0.0, 0.0, 0.0)
    free = TrackingController(P, 1).output((0.0, 0.3, 0.0, 0.0, 0.0, 0.0), 0.0, 0.0, 0.0, 0.0)
    assert abs(free.tau1) > 0.05 and abs(free.tau2) > 0.2
    assert out.tau1 == math.copysign(0.05, free.tau1) and out.tau2 == math.copysign(0.2, free.tau2)
    for bad in (0.0, -1.0, math.nan):
        with pytest.raises(ValueError, match="tau1_max"):
            TrackingController(P, 1, tau1_max=bad)


def test_infeasible_reference_raises(arm2):
    with pytest.raises(InfeasibleEquilibrium, match="feasible range"):
        arm2.output((0.0,) * 6, 0.0, 0.0, 1.2, 0.0)


def closed_loop(ctrl, x0, seconds, wheel=None, arm=None, arm_hold=0.0, tracked=1):
    """Plant + controller, 1 ms zero-order hold (controller reads the state at t_k)."""
    x, errors = tuple(x0), []
    for k in range(int(round(seconds / STEP))):
        t = k * STEP
        xr, vr, _ = wheel.evaluate(t) if wheel else (0.0, 0.0, 0.0)
        ar, arr, _ = arm.evaluate(t) if arm else (arm_hold, 0.0, 0.0)
        tau1, tau2, *_ = ctrl.compute(x, xr, vr, ar, arr)
        angle = x[1] if tracked == 1 else x[1] + x[2]
        errors.append((P.l1 * x[0] - xr, angle - ar))
        x = advance(MODEL.derivatives, x, tau1, tau2, STEP)
    return np.array(x), np.abs(np.array(errors))


@pytest.mark.parametrize("theta2", [0.0, 1.0])
def test_returns_to_equilibrium_from_perturbation(arm1, theta2):
    eq = equilibrium_first_arm(theta2, P)
    target = np.array(eq.state(0.0))
    x0 = target + np.array([0.5, 0.03, -0.02, 0.0, 0.1, 0.0])
    x, _ = closed_loop(arm1, x0, 6.0, arm_hold=theta2)
    assert np.max(np.abs(x - target)) < 1e-5


def test_second_arm_branch_returns_to_equilibrium(arm2):
    eq = equilibrium_second_arm(0.5, P)
    target = np.array(eq.state(0.0))
    x, _ = closed_loop(arm2, target + np.array([0.0, 0.02, 0.02, 0.0, 0.0, 0.1]), 6.0,
                       arm_hold=0.5, tracked=2)
    assert np.max(np.abs(x - target)) < 1e-5


def test_wheels_scenario_bound(arm1):
    """wheels 0 -> 1.5 m, LSPB 10 s with 2 s blends, 12 s run (issue 4: <= 0.015 m)."""
    wheel = LSPB(0.0, 1.5, 0.0, 10.0, 2.0)
    x, err = closed_loop(arm1, (0.0,) * 6, 12.0, wheel=wheel)
    assert err[:, 0].max() <= 0.015
    assert err[:, 1].max() <= 0.02
    assert abs(P.l1 * x[0] - 1.5) <= 1e-3 and abs(x[1]) <= 1e-3


def test_arm_scenario_bound(arm1):
    """first arm 0 -> 0.8 rad, wheels still (issue 4: <= 0.002 rad)."""
    arm = LSPB(0.0, 0.8, 0.0, 10.0, 2.0)
    x, err = closed_loop(arm1, (0.0,) * 6, 12.0, arm=arm)
    assert err[:, 1].max() <= 0.002
    assert abs(x[1] - 0.8) <= 1e-3 and abs(P.l1 * x[0]) <= 1e-3


def test_from_parameters_applies_the_fmu_conventions_once():
    """The controller FMU's parameter values, as a mapping or as attributes, give one design."""
    from types import SimpleNamespace

    from controller import DEFAULT_SCHEDULE, NO_LIMIT

    values = dict(m1=1.5, I3=0.014, wheel_reaction=True, tracked_arm=2, Q1=20.0, R2=0.2,
                  schedule_min=0.0, schedule_max=0.0, schedule_points=5, tau1_max=NO_LIMIT,
                  tau2_max=0.7, unrelated=1.0)
    by_mapping = TrackingController.from_parameters(values)
    by_attributes = TrackingController.from_parameters(SimpleNamespace(**values))
    hand = TrackingController(WAcrobotParameters(m1=1.5, I3=0.014, wheel_reaction=True), 2,
                              Q=(20, 100, 100, 0, 0, 0), R=(0.1, 0.2),
                              schedule_min=DEFAULT_SCHEDULE[2][0],
                              schedule_max=DEFAULT_SCHEDULE[2][1], schedule_points=5,
                              tau2_max=0.7)
    for ctrl in (by_mapping, by_attributes):
        assert ctrl.params == hand.params and ctrl.tracked_arm == 2
        assert np.array_equal(ctrl.schedule.grid, np.linspace(-0.8, 0.8, 5))  # 0 and 0: default
        assert np.array_equal(ctrl.schedule.gains, hand.schedule.gains)
        assert ctrl.tau1_max == math.inf and ctrl.tau2_max == 0.7          # 1e9: no limit
    # one point at 0 and 0 is a fixed gain at the upright, not the default range
    fixed = TrackingController.from_parameters(dict(schedule_points=1))
    assert np.array_equal(fixed.schedule.grid, [0.0])
    assert np.array_equal(fixed.schedule.gain(0.7), fixed.schedule.gain(-0.3))


def test_gain_schedule_interval_is_the_interpolated_gain(arm1):
    sched = arm1.schedule
    f, base, delta = sched.interval(0.43)
    k = np.array(base) + f * np.array(delta)
    assert np.allclose(k.reshape(2, 6), sched.gain(np.array(0.43)), rtol=1e-13, atol=1e-13)
    assert 0.0 <= f < 1.0
