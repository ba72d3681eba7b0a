"""Issue 13: the dynamically feasible plan (stable inversion), the dynamic controller mode, and
the paper's tasks through the FMUs in both modes.

Independent expectations: the planner's unstable zero against the transmission zeros of the
linearisation (a generalised eigenvalue problem, no inversion involved); the plan against a
free integration of the plant under u_ff alone (scipy's solve_ivp); the dynamic runs against the
quasi-static runs of the same session (``fmu_runs``).
"""
from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from controller import TrackingController
from controller.planner import (
    PLAN_COLUMNS,
    PlanError,
    plan_motion,
    transmission_zeros,
    zero_dynamics_rate,
)
from controller.trajectory import LSPB
from plant import WAcrobotModel, WAcrobotParameters
from scenarios.results import compute_metrics
from scenarios.runner import result_columns, run_scenario_fmu
from scenarios.spec import ScenarioError, load_scenario

TASKS = ("wheels", "wheels-arm-1rad", "arm", "wheels-and-arm")
COUPLINGS = ("gauss-seidel", "jacobi")


# -- the zero dynamics -----------------------------------------------------------------------------
@pytest.mark.parametrize("tracked_arm, sigmas", [(1, (0.0, 0.4, 0.8, 1.0, -0.6)),
                                                 (2, (0.0, 0.3, 0.6, -0.8))])
def test_unstable_zero_equals_the_transmission_zeros(tracked_arm, sigmas):
    for sigma in sigmas:
        rate = zero_dynamics_rate(sigma, tracked_arm=tracked_arm)
        zeros = transmission_zeros(sigma, tracked_arm=tracked_arm)
        assert len(zeros) == 2
        assert np.allclose(np.abs(zeros.imag), 0.0, atol=1e-9)
        assert sorted(zeros.real) == pytest.approx([-rate, rate], rel=1e-6)


def test_upright_zeros_are_the_issue_values():
    assert zero_dynamics_rate(0.0, tracked_arm=1) == pytest.approx(4.64, abs=0.005)
    assert zero_dynamics_rate(0.0, tracked_arm=2) == pytest.approx(5.45, abs=0.005)


# -- the plan --------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def wheels_and_arm_plan():
    return plan_motion(LSPB(0.0, 1.6), LSPB(0.0, 0.8), tracked_arm=1)


def test_plan_outputs_follow_the_lspb_and_start_and_end_at_rest(wheels_and_arm_plan):
    plan = wheels_and_arm_plan
    l1 = plan.params.l1
    t = np.linspace(plan.t_begin, plan.t_end, 3001)
    cols = plan.evaluate(t)
    x, v, _ = LSPB(0.0, 1.6).evaluate(t)
    s, sd, _ = LSPB(0.0, 0.8).evaluate(t)
    assert np.abs(l1 * cols["theta1_plan"] - x).max() <= 1e-15
    assert np.abs(cols["theta2_plan"] - s).max() <= 1e-15
    assert np.abs(cols["omega2_plan"] - sd).max() <= 1e-15
    # Pre-actuation: the second arm moves before the LSPBs start, and settles after they stop.
    before = t < 0.0
    assert np.abs(cols["omega3_plan"][before]).max() > 1e-3
    assert plan.lead == pytest.approx(1.8) and plan.t_begin == pytest.approx(-1.8)
    assert plan.boundary_residual <= 1e-4
    # At both ends the plan is (to the residual) the resting equilibrium: u_ff = (0, tau2_eq).
    start, end = plan.evaluate(plan.t_begin), plan.evaluate(plan.t_end)
    assert abs(start["tau1_ff"]) <= 1e-3 and abs(start["tau2_ff"]) <= 1e-3
    p = plan.params
    tau2_end = (p.m3 * p.l2 + p.m2 * p.lc2) * p.g * math.sin(0.8)
    assert end["tau2_ff"] == pytest.approx(tau2_end, abs=1e-3)


@pytest.mark.parametrize("t0", [-1.0, 0.5, 1.95, 5.0, 8.7])
def test_plant_under_u_ff_alone_reproduces_the_plan(wheels_and_arm_plan, t0):
    """Open loop over 0.4 s (the zero dynamics are unstable: e^(4.9*0.4) = 7x growth of any
    mismatch); t0 = 1.95 s crosses the end of the first blend, where u_ff jumps."""
    plan = wheels_and_arm_plan
    model = WAcrobotModel(plan.params)
    horizon = 0.4

    def rhs(t, x):
        cols = plan.evaluate(t)
        return model.derivatives(*x, cols["tau1_ff"], cols["tau2_ff"])

    start = plan.evaluate(t0)
    x0 = [start[n] for n in PLAN_COLUMNS[:6]]
    times = np.linspace(t0, t0 + horizon, 9)
    sol = solve_ivp(rhs, (t0, t0 + horizon), x0, t_eval=times, rtol=1e-11, atol=1e-12,
                    max_step=0.01)
    assert sol.success
    planned = plan.table(times)[:, :6]
    assert np.abs(sol.y.T - planned).max() <= 1e-5


def test_plan_derivative_matches_the_plant_everywhere(wheels_and_arm_plan):
    plan = wheels_and_arm_plan
    t = np.linspace(plan.t_begin + 1e-3, plan.t_end - 1e-3, 97)
    assert np.abs(plan.derivative_residual(t)).max() <= 1e-5


def test_plan_for_the_second_arm_branch():
    plan = plan_motion(LSPB(0.0, 0.5, duration=6.0, blend=1.5), LSPB(0.0, 0.6), tracked_arm=2)
    t = np.linspace(plan.t_begin, plan.t_end, 1001)
    cols = plan.evaluate(t)
    assert np.abs(cols["theta3_abs_plan"] - LSPB(0.0, 0.6).evaluate(t)[0]).max() <= 1e-15
    assert np.abs(plan.derivative_residual(t[1:-1])).max() <= 1e-5
    assert plan.summary()["untracked_arm"] == "theta2"


def test_infeasible_plans_are_refused_with_the_reason():
    # Too fast: 5 m in 0.5 s would need the second arm past the horizontal.
    with pytest.raises(PlanError, match="theta3_abs = .* rad at t = .* below the horizontal"):
        plan_motion(LSPB(0.0, 5.0, duration=0.5, blend=0.25), LSPB(0.0, 0.0))
    # Beyond the torque limit: the wheels task needs 0.0132 N.m of wheel torque.
    with pytest.raises(PlanError, match=r"needs tau1 = .* N\.m at t = .* beyond tau1_max = 0\.005"):
        plan_motion(LSPB(0.0, 1.5), LSPB(0.0, 0.0), tau_max=(0.005, math.inf))
    with pytest.raises(PlanError, match="lead"):
        plan_motion(LSPB(0.0, 1.5), LSPB(0.0, 0.0), lead=-1.0)


# -- the control law -------------------------------------------------------------------------------
def test_dynamic_law_is_feed_forward_minus_scheduled_feedback():
    ctrl = TrackingController()
    rng = np.random.default_rng(13)
    for _ in range(20):
        sigma = rng.uniform(-1.0, 1.0)
        plan_state = rng.normal(size=6) * 0.3
        error = rng.normal(size=6) * 0.01
        ff = rng.normal(size=2)
        tau1, tau2, th2, th3a, tau2_eq = ctrl.compute_dynamic(
            tuple(plan_state + error), tuple(plan_state), ff[0], ff[1], sigma)
        expected = ff - ctrl.schedule.gain(sigma) @ error
        assert (tau1, tau2) == pytest.approx(tuple(expected), abs=1e-12)
        assert th2 == plan_state[1] and th3a == plan_state[1] + plan_state[2]
        assert tau2_eq == pytest.approx(ctrl.output((0,) * 6, 0, 0, sigma, 0).tau2_eq, abs=1e-15)


# -- through the FMUs ------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def dynamic_runs(fmu_paths):
    runs = {}
    for name in TASKS:
        scenario = load_scenario(name).with_overrides(mode="dynamic")
        for coupling in COUPLINGS:
            runs[name, coupling] = (scenario, run_scenario_fmu(scenario, fmu_paths,
                                                               coupling=coupling))
    return runs


def _metrics(scenario, run):
    assert run.ok, run.error
    return compute_metrics(scenario, run.columns, run.data, run.wall_time)


def _compare(dynamic, quasi_static, arm_name):
    d, q = dynamic["tracking_error"], quasi_static["tracking_error"]
    for quantity in ("x", arm_name):
        assert d[quantity]["max"] <= 0.1 * q[quantity]["max"], quantity
        assert d[quantity]["final"] <= 1e-3, quantity
    for tau in ("tau1", "tau2"):
        assert dynamic["peak_torque"][tau] <= 2.0 * quasi_static["peak_torque"][tau], tau


@pytest.mark.parametrize("coupling", COUPLINGS)
@pytest.mark.parametrize("name", TASKS)
def test_dynamic_mode_tracks_ten_times_tighter(dynamic_runs, fmu_runs, name, coupling):
    scenario, run = dynamic_runs[name, coupling]
    assert run.columns == list(result_columns(scenario))
    # The run starts lead (1.6-1.8 s) before the trajectories, covering the pre-actuation.
    assert run.data[0, 0] == pytest.approx(-1.8 if name != "wheels-arm-1rad" else -1.6)
    assert run.data[-1, 0] == pytest.approx(12.0)
    quasi = fmu_runs[name, coupling]
    _compare(_metrics(scenario, run), _metrics(*quasi), scenario.arm_name)


@pytest.mark.parametrize("coupling", COUPLINGS)
@pytest.mark.parametrize("name", ["wheels", "wheels-and-arm"])
def test_fmu_dynamic_run_equals_the_in_process_loop(dynamic_runs, name, coupling):
    from scenarios.inprocess import run_inprocess

    scenario, fmu = dynamic_runs[name, coupling]
    inproc = run_inprocess(scenario, coupling=coupling)
    assert inproc.ok and inproc.columns == fmu.columns
    assert inproc.data.shape == fmu.data.shape == (13801, len(fmu.columns))
    assert np.abs(inproc.data - fmu.data).max() <= 1e-9


def test_dynamic_run_is_refused_before_it_starts(tmp_path, fmu_paths):
    path = tmp_path / "limited.toml"
    path.write_text('tracked_arm = 1\n[wheel]\nstart = 0.0\nend = 1.5\n'
                    '[controller]\nmode = "dynamic"\ntau1_max = 0.005\n', encoding="utf-8")
    scenario = load_scenario(path)
    with pytest.raises(ScenarioError, match="dynamic mode refused: the plan needs tau1"):
        run_scenario_fmu(scenario, fmu_paths)
    out = tmp_path / "out"
    cli = subprocess.run([sys.executable, "-m", "scenarios.cli", "run", str(path), "--out",
                          str(out), "--quiet"], capture_output=True, text=True, timeout=300)
    assert cli.returncode == 2
    assert cli.stderr.count("\n") == 1 and "beyond tau1_max = 0.005" in cli.stderr
    assert not out.exists()


def test_scenario_file_with_other_distances_durations_and_arm_targets(tmp_path, fmu_paths):
    path = tmp_path / "other.toml"
    path.write_text(
        'tracked_arm = 1\nstop_time = 10.0\n'
        '[wheel]\nstart = 0.2\nend = -0.7\nt0 = 0.5\nduration = 6.0\nblend = 1.5\n'
        '[arm]\nstart = 0.1\nend = -0.5\nt0 = 1.0\nduration = 7.0\nblend = 2.5\n'
        '[controller]\nlead = 2.0\n', encoding="utf-8")
    quasi = load_scenario(path)
    assert quasi.mode == "quasi-static" and quasi.lead == 2.0
    dynamic = quasi.with_overrides(mode="dynamic")
    for coupling in COUPLINGS:
        q_run = run_scenario_fmu(quasi, fmu_paths, coupling=coupling)
        d_run = run_scenario_fmu(dynamic, fmu_paths, coupling=coupling)
        assert d_run.data[0, 0] == pytest.approx(0.5 - 2.0)
        _compare(_metrics(dynamic, d_run), _metrics(quasi, q_run), "theta2")


def test_scenario_keys_mode_and_lead_are_validated(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('tracked_arm = 1\n[controller]\nmode = "fast"\n', encoding="utf-8")
    with pytest.raises(ScenarioError, match="controller.mode.*quasi-static.*dynamic"):
        load_scenario(bad)
    bad.write_text('tracked_arm = 1\n[controller]\nlead = -0.5\n', encoding="utf-8")
    with pytest.raises(ScenarioError, match="controller.lead.*>= 0"):
        load_scenario(bad)
    s = load_scenario("wheels").with_overrides(mode="dynamic")
    assert s.controller_start_values()["mode"] == 2
    assert "mode" not in load_scenario("wheels").controller_start_values()
    assert WAcrobotParameters() == s.design_params()


def test_compare_modes_table_and_figure(dynamic_runs, fmu_runs, tmp_path):
    from scenarios.modes import format_modes_table, mode_row, modes_figure

    quasi, dynamic = fmu_runs["wheels", "gauss-seidel"], dynamic_runs["wheels", "gauss-seidel"]
    rows = [mode_row(*quasi), mode_row(*dynamic)]
    q, d = rows
    assert (q["mode"], d["mode"]) == ("quasi-static", "dynamic")
    assert q["lead"] == 0.0 and d["lead"] == pytest.approx(1.8)
    # The quasi-static untracked-arm excursion is its theta3_abs tracking error (same quantity).
    m = compute_metrics(*quasi[:1], quasi[1].columns, quasi[1].data, quasi[1].wall_time)
    assert q["untracked_excursion"] == pytest.approx(m["tracking_error"]["theta3_abs"]["max"])
    # The plan leans the second arm on purpose: more than the quasi-static lag, well below 0.1.
    assert q["untracked_excursion"] < d["untracked_excursion"] < 0.1
    table = format_modes_table(rows)
    ratio = f"| `wheels` | {d['max_x_error'] / q['max_x_error']:.2g} |"
    assert ratio in table and table.count("| `wheels` |") == 3
    path = modes_figure({"quasi-static": quasi, "dynamic": dynamic}, tmp_path / "w.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("flavour", ["pythonfmu", "native"])
def test_dynamic_ssp_carries_its_plan_and_runs_in_libcosim_like_the_master(
        request, flavour, tmp_path):
    """The reference FMU (both builds) plays the plan from the archive: libcosim, which only has
    the SSP, equals the fmpy master, which sets the plan itself."""
    import zipfile

    from scenarios.interop.cosim_check import cosim_check
    from scenarios.interop.ssp import export_ssp

    fmus = request.getfixturevalue("fmu_dir" if flavour == "pythonfmu" else "native_fmu_dir")
    scenario = load_scenario("wheels-and-arm").with_overrides(
        mode="dynamic", stop_time=0.5 if flavour == "pythonfmu" else 2.5)
    ssp = export_ssp(scenario, tmp_path / "dyn.ssp", fmus)
    with zipfile.ZipFile(ssp) as archive:
        ssd = archive.read("SystemStructure.ssd").decode()
        with zipfile.ZipFile(archive.open("resources/WAcrobotReference.fmu")) as reference:
            table = reference.read("resources/plan.csv").decode().splitlines()
    assert 'startTime="-1.8"' in ssd
    assert table[0] == ("time,theta1_plan,theta2_plan,theta3_plan,omega1_plan,omega2_plan,"
                        "omega3_plan,tau1_ff,tau2_ff")
    assert len(table) == 1 + round((scenario.stop_time + 1.8) / 0.001) + 1
    report = cosim_check(scenario, ssp=ssp)
    assert report.ok, report.table()
    assert report.differences["tau1"] <= 1e-9 and report.differences["theta3"] <= 1e-9


@pytest.mark.parametrize("flavour", ["pythonfmu", "native"])
def test_reference_fmu_in_mode_2_without_a_plan_table_fails_naming_it(request, flavour):
    from fmpy import extract, read_model_description
    from fmpy.fmi1 import FMICallException
    from fmpy.fmi2 import FMU2Slave

    from scenarios.engine.fmu_log import FmuLog

    fmus = request.getfixturevalue("fmu_dir" if flavour == "pythonfmu" else "native_fmu_dir")
    path = fmus / "WAcrobotReference.fmu"
    md = read_model_description(str(path))
    var = {v.name: v for v in md.modelVariables}
    log = FmuLog()
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(path)),
                    modelIdentifier="WAcrobotReference", instanceName="ref")
    fmu.instantiate(callbacks=log.callbacks, loggingOn=True)
    try:
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.setInteger([var["mode"].valueReference], [2])
        with pytest.raises(FMICallException):
            fmu.exitInitializationMode()
        assert any("plan.csv" in str(r) for r in log.records), log.records
    finally:
        fmu.freeInstance()


@pytest.mark.parametrize("flavour", ["pythonfmu", "native"])
def test_reference_fmu_plays_a_plan_table_interpolating_and_across_fmu_states(
        request, flavour, tmp_path):
    """A 3-row table: values between rows are the linear interpolation, the end rows are held
    outside it, and a restored FMU state plays on from where it was saved."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    from scenarios.engine.fmu_log import FmuLog
    from scenarios.interop.ssp import PLAN_NAMES, reference_with_plan

    fmus = request.getfixturevalue("fmu_dir" if flavour == "pythonfmu" else "native_fmu_dir")
    times = np.array([0.0, 0.1, 0.3])
    table = np.array([np.arange(8) + 1.0, 10.0 * (np.arange(8) + 1.0), -np.arange(8) - 1.0])
    path = reference_with_plan(fmus / "WAcrobotReference.fmu", tmp_path, times, table)
    md = read_model_description(str(path))
    var = {v.name: v.valueReference for v in md.modelVariables}
    log = FmuLog()
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(path)),
                    modelIdentifier="WAcrobotReference", instanceName="ref")
    fmu.instantiate(callbacks=log.callbacks, loggingOn=True)
    plan = [var[n] for n in PLAN_NAMES]
    try:
        fmu.setupExperiment(startTime=-0.05)
        fmu.enterInitializationMode()
        fmu.setInteger([var["mode"]], [2])
        fmu.exitInitializationMode()
        assert fmu.getReal(plan) == pytest.approx(table[0], abs=0)     # held before the table
        fmu.doStep(-0.05, 0.1)                                          # -> t = 0.05
        assert fmu.getReal(plan) == pytest.approx(0.5 * (table[0] + table[1]), rel=1e-12)
        state = fmu.getFMUstate()
        fmu.doStep(0.05, 0.2)                                           # -> t = 0.25
        expected = table[1] + 0.75 * (table[2] - table[1])
        assert fmu.getReal(plan) == pytest.approx(expected, rel=1e-12)
        fmu.doStep(0.25, 0.5)                                           # -> 0.75: held
        assert fmu.getReal(plan) == pytest.approx(table[2], abs=0)
        fmu.setFMUstate(state)
        assert fmu.getReal(plan) == pytest.approx(0.5 * (table[0] + table[1]), rel=1e-12)
        fmu.doStep(0.05, 0.2)
        assert fmu.getReal(plan) == pytest.approx(expected, rel=1e-12)
        fmu.freeFMUstate(state)
        fmu.terminate()
    finally:
        fmu.freeInstance()
