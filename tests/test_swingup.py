"""The swing-up mode (issue 23): plan, time-varying LQR, catch; targets under model error.

The targets (by 17 s |wrap(theta2)|, |theta3| < 0.01 rad, rates < 0.1 rad/s; |x| <= 1 m;
|tau1| <= 0.5, |tau2| <= 3 N.m) are checked by :func:`scenarios.swingup.swingup_check` on
starts and +-10 % plant errors chosen here (not the shipped scenario's), in process; the FMU
path is shown equal to the in-process loop to rounding (both flavours) on the shipped scenario.
A negative control (the elbow limited to 0.6 N.m) fails the same checker.
"""
import dataclasses
import math

import numpy as np
import pytest

from controller.swingup import (
    CATCH_ENTER,
    CATCH_LEAVE,
    PLAN_MARGIN,
    SwingUpError,
    catch_update,
    plan_swingup,
    wrap_angle,
)
from plant import WAcrobotModel, WAcrobotParameters
from scenarios.inprocess import run_inprocess
from scenarios.spec import ScenarioError, load_scenario
from scenarios.swingup import scenario_swingup_plan, swingup_check

LIMITS = (0.5, 3.0)
TABLE2 = WAcrobotParameters().as_dict()
#: (start theta2 - pi, start theta3, plant error per parameter): starts near the edges of the
#: target's range, errors at corners of the +-10 % box and one inside it.
CASES = [
    (0.28, -0.14, dict(m2=+0.1, m3=-0.1, I2=+0.1, I3=-0.1, lc3=+0.1)),
    (-0.26, 0.13, dict(m2=-0.1, m3=+0.1, I2=-0.1, I3=+0.1, lc3=-0.1)),
    (0.05, 0.08, dict(m2=+0.07, m3=+0.09, I2=-0.04, I3=-0.08, lc3=+0.06)),
]


def _scenario(theta2_offset, theta3, errors=None, **controller):
    base = load_scenario("swing-up")
    params = dict(base.controller_parameters, **controller)
    plant = {k: TABLE2[k] * (1 + v) for k, v in (errors or {}).items()}
    return dataclasses.replace(
        base, initial_state=(0.0, math.pi + theta2_offset, theta3, 0.0, 0.0, 0.0),
        plant_parameters=plant, controller_parameters=params)


def _check(result, limits=LIMITS):
    assert result.error is None, result.error
    return swingup_check(result.columns, result.data, limits)


# -- the catch latch ---------------------------------------------------------------------------
def test_wrap_angle_matches_the_definition():
    for a in (0.0, math.pi, -math.pi, 3 * math.pi + 0.1, -7.0, 2 * math.pi - 1e-12):
        w = wrap_angle(a)
        assert -math.pi <= w < math.pi
        assert abs(math.remainder(a - w, 2 * math.pi)) < 1e-12


def test_catch_latch_has_hysteresis():
    l1 = 0.05
    inside = (0.0, 2 * math.pi + 0.5 * CATCH_ENTER[0], 0.0, 0.0, 0.0, 0.0)
    between = (0.0, 0.5 * (CATCH_ENTER[0] + CATCH_LEAVE[0]), 0.0, 0.0, 0.0, 0.0)
    outside = (0.0, 1.1 * CATCH_LEAVE[0], 0.0, 0.0, 0.0, 0.0)
    fast = (0.0, 0.0, 0.0, 0.0, 0.5 * (CATCH_ENTER[1] + CATCH_LEAVE[1]), 0.0)
    assert catch_update(False, inside, 0.0, l1) is True      # angles wrapped: 2 pi is upright
    assert catch_update(False, between, 0.0, l1) is False    # not yet caught: stays free
    assert catch_update(True, between, 0.0, l1) is True      # caught: stays caught
    assert catch_update(True, fast, 0.0, l1) is True
    assert catch_update(False, fast, 0.0, l1) is False
    assert catch_update(True, outside, 0.0, l1) is False
    # the wheel position counts from the reference
    away = (0.15 / l1, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert catch_update(False, away, 0.0, l1) is False and catch_update(False, away, 0.15, l1)


# -- the plan ----------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def plan():
    return plan_swingup((0.0, math.pi + 0.2, -0.1, 0.0, 0.0, 0.0), x_target=0.3,
                        tau_max=LIMITS)


def test_plan_ends_upright_at_the_target_within_its_margin(plan):
    assert plan.target[1] == pytest.approx(2 * math.pi) and plan.target[2] == 0.0
    assert plan.target[0] * 0.05 == pytest.approx(0.3)
    assert np.max(np.abs(plan.states[-1] - plan.target)) < 1e-3
    peaks = np.max(np.abs(plan.torques), axis=0)
    # the optimiser kept 80 % (plus the tiny correction of the nominal closed loop)
    assert peaks[0] <= PLAN_MARGIN * LIMITS[0] + 1e-3 and peaks[1] <= PLAN_MARGIN * LIMITS[1] + 1e-3
    # after the plan: the target, zero torque and the last (upright) gain
    row = plan.row(plan.t_end + 5.0)
    assert row[:6] == tuple(plan.target) and row[6:8] == (0.0, 0.0)


def test_plan_rows_obey_the_design_model(plan):
    """Independent integration (scipy, tight tolerance) of Table 2 under the planned torques
    held over each step reproduces the planned states over 0.2 s windows."""
    from scipy.integrate import solve_ivp

    model = WAcrobotModel()
    for k0 in (0, 900, 1800):
        x = plan.states[k0]
        for k in range(k0, k0 + 200):
            u = plan.torques[k]
            sol = solve_ivp(lambda t, y, u=u: model.derivatives(*y, *u), (0, plan.step), x,
                            rtol=1e-11, atol=1e-12)
            x = sol.y[:, -1]
        assert np.max(np.abs(x - plan.states[k0 + 200])) < 1e-6


def test_time_varying_lqr_rejects_a_start_error(plan):
    """Started 0.05 rad off the plan on the design model, the tracked loop is back on it by the
    plan's end (the gains are right; open-loop playback is not)."""
    from plant import advance

    model = WAcrobotModel()
    lim = np.array(LIMITS)
    for feedback in (True, False):
        x = plan.states[0] + np.array([0.0, 0.05, -0.05, 0.0, 0.0, 0.0])
        for k in range(plan.n):
            u = plan.torques[k] - (plan.gains[k] @ (x - plan.states[k]) if feedback else 0.0)
            u = np.clip(u, -lim, lim)
            x = np.array(advance(model.derivatives, tuple(x), u[0], u[1], plan.step))
        error = np.max(np.abs(x - plan.target))
        assert (error < 0.01) if feedback else (error > 0.3)


def test_plan_refuses_infeasible_limits_and_bad_input():
    with pytest.raises(SwingUpError, match="no swing-up plan within 80 % of .* tau2_max = 0.05"):
        # a coarse grid: IPOPT gives up sooner
        plan_swingup((0.0, math.pi, 0.0, 0.0, 0.0, 0.0), tau_max=(0.5, 0.05), intervals=10)
    with pytest.raises(SwingUpError, match="finite positive torque limits"):
        plan_swingup((0.0, math.pi, 0.0, 0.0, 0.0, 0.0), tau_max=(math.inf, 3.0))
    with pytest.raises(SwingUpError, match="whole number of communication steps"):
        plan_swingup((0.0, math.pi, 0.0, 0.0, 0.0, 0.0), duration=2.5, intervals=7)


def test_scenario_without_torque_limits_is_refused():
    s = load_scenario("swing-up")
    s = dataclasses.replace(s, controller_parameters={
        k: v for k, v in s.controller_parameters.items() if k != "tau2_max"})
    with pytest.raises(ScenarioError, match="tau2_max.*finite torque limit"):
        scenario_swingup_plan(s)


# -- the targets, in process -------------------------------------------------------------------
@pytest.mark.parametrize("offset, theta3, errors", CASES)
def test_swingup_meets_the_targets_under_model_error(offset, theta3, errors):
    s = _scenario(offset, theta3, errors)
    result = run_inprocess(s)
    check = _check(result)
    assert check["success"], check["failures"]
    assert check["settle_time"] <= 17.0 and check["max_abs_x"] <= 1.0
    assert check["peak_tau1"] <= 0.5 and check["peak_tau2"] <= 3.0
    col = {n: result.data[:, i] for i, n in enumerate(result.columns)}
    # caught once, never released (no chattering), before it settled
    assert np.count_nonzero(np.diff(col["caught"]) != 0) == 1
    assert check["catch_time"] <= check["settle_time"]
    # the arms really turned over: the first arm went from hanging to upright
    assert abs(wrap_angle(col["theta2"][0])) > 2.8 and check["min_elbow_height"] < -0.14


def test_negative_control_fails_the_same_checker(monkeypatch):
    """The elbow limited to 0.6 N.m (the plan needs ~1.4): tracking the same plan cannot
    swing up, and the checker says so."""
    import scenarios.swingup as swingup

    good = _scenario(*CASES[2][:2])
    plan = scenario_swingup_plan(good)
    weak = _scenario(*CASES[2][:2], tau2_max=0.6)
    monkeypatch.setattr(swingup, "scenario_swingup_plan", lambda s: plan)
    check = _check(run_inprocess(weak), limits=(0.5, 0.6))
    assert not check["success"]
    assert any("not settled" in f for f in check["failures"])
    assert check["peak_tau2"] <= 0.6 + 1e-12   # the limit is hard


# -- the FMU path ------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def shipped_inprocess():
    s = load_scenario("swing-up").with_overrides(stop_time=4.0)
    return s, run_inprocess(s)


@pytest.mark.parametrize("flavour", ["pythonfmu", "native"])
def test_fmus_equal_the_inprocess_loop(request, flavour, shipped_inprocess):
    from scenarios.runner import CONTROLLER, PLANT, run_scenario_fmu

    s, reference = shipped_inprocess
    folder = request.getfixturevalue("fmu_dir" if flavour == "pythonfmu" else "native_fmu_dir")
    paths = {name: folder / f"{name}.fmu" for name in (PLANT, CONTROLLER)}
    run = run_scenario_fmu(s, paths)
    assert run.ok, run.error
    assert list(run.columns) == list(reference.columns)
    col = {n: i for i, n in enumerate(run.columns)}
    for name in ("theta1", "theta2", "theta3", "omega2", "tau1", "tau2", "caught"):
        assert np.max(np.abs(run.data[:, col[name]] - reference.data[:, col[name]])) < 1e-9, name
    assert np.max(np.abs(run.data[:, col["tau1"]])) <= 0.5
    assert np.max(run.data[:, col["caught"]]) == 1.0


# -- sweeps ------------------------------------------------------------------------------------
def test_swing_up_sweep_has_catch_settle_and_success_columns(tmp_path):
    """Two draws of the shipped swing-up sweep, in process: the table gets the swing-up
    columns, each run's verdict is the checker's, and the other sweeps' columns are unchanged."""
    from pathlib import Path

    from scenarios.sweep.driver import run_serial
    from scenarios.sweep.spec import METRICS, SWINGUP_METRICS, load_sweep
    from scenarios.sweep.summary import load_table

    shipped = Path(__file__).resolve().parents[1] / "scenarios" / "sweep_files"
    sweep = load_sweep(shipped / "swing-up-mismatch.toml").with_draws(2)
    assert sweep.metrics == METRICS + SWINGUP_METRICS
    assert load_sweep(shipped / "mismatch.toml").metrics == METRICS
    run_serial(sweep, tmp_path, engine="inprocess")
    header = (tmp_path / "samples.csv").read_text().splitlines()[0].split(",")
    assert header[-4:] == [*SWINGUP_METRICS, "message"]
    rows = load_table(tmp_path / "samples.csv")
    assert len(rows) == 2
    for row in rows:
        assert row["status"] == "ok" and row["swing_up_success"] == 1.0, row
        assert 0 < row["catch_time"] <= row["settle_time"] <= 17.0
        assert abs(row["initial.theta2"] - math.pi) <= 0.3
