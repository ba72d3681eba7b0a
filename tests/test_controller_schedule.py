"""The LQR family and gain schedule against independent computations."""
import math

import control
import numpy as np
import pytest
import scipy.linalg

from controller import DEFAULT_SCHEDULE, GainSchedule, survey_manifold, weight_matrix
from plant import (
    WAcrobotModel,
    WAcrobotParameters,
    equilibrium_first_arm,
    equilibrium_second_arm,
    linearize_equilibrium,
)

P = WAcrobotParameters()
MODEL = WAcrobotModel(P)
Q = np.diag([10.0, 100.0, 100.0, 0.0, 0.0, 0.0])
R = np.diag([0.1, 0.1])


@pytest.fixture(scope="module")
def schedules():
    return {arm: GainSchedule(P, arm) for arm in (1, 2)}


def riccati_gain(eq):
    A, B = linearize_equilibrium(MODEL, eq)
    X = scipy.linalg.solve_continuous_are(A, B, Q, R)
    return np.linalg.solve(R, B.T @ X), A, B


@pytest.mark.parametrize("arm", [1, 2])
def test_upright_gain_equals_riccati_solution(schedules, arm):
    K_ref, _, _ = riccati_gain(equilibrium_first_arm(0.0, P))
    K = schedules[arm].gain(0.0)
    assert np.max(np.abs(K - K_ref)) <= 1e-9 * np.max(np.abs(K_ref))


def test_gain_at_theta2_one_rad_equals_riccati_solution():
    sched = GainSchedule(P, 1, schedule_min=0.0, schedule_max=1.0, schedule_points=5)
    K_ref, _, _ = riccati_gain(equilibrium_first_arm(1.0, P))
    assert np.max(np.abs(sched.gain(1.0) - K_ref)) <= 1e-9 * np.max(np.abs(K_ref))


@pytest.mark.parametrize("arm", [1, 2])
def test_closed_loop_poles_of_every_grid_point_in_left_half_plane(schedules, arm):
    sched = schedules[arm]
    fn = equilibrium_first_arm if arm == 1 else equilibrium_second_arm
    for sigma, K in zip(sched.grid, sched.gains):
        A, B = linearize_equilibrium(MODEL, fn(float(sigma), P))
        poles = np.linalg.eigvals(A - B @ K)   # recomputed, not the stored ones
        assert np.max(poles.real) < -1.0, (sigma, poles)


@pytest.mark.parametrize("arm", [1, 2])
def test_interpolation_hits_grid_points_and_is_linear_between(schedules, arm):
    sched = schedules[arm]
    for sigma, K in zip(sched.grid, sched.gains):
        np.testing.assert_allclose(sched.gain(float(sigma)), K, rtol=1e-13, atol=1e-12)
    mid = 0.5 * (sched.grid[3] + sched.grid[4])
    np.testing.assert_allclose(sched.gain(mid), 0.5 * (sched.gains[3] + sched.gains[4]),
                               rtol=1e-13, atol=1e-12)
    np.testing.assert_allclose(sched.gain(sched.grid), sched.gains, rtol=1e-13, atol=1e-12)


def test_clamped_outside_the_grid(schedules):
    sched = schedules[1]
    np.testing.assert_array_equal(sched.gain(-5.0), sched.gains[0])
    np.testing.assert_array_equal(sched.gain(5.0), sched.gains[-1])
    np.testing.assert_allclose(sched.gain(np.array([-5.0, 5.0])), sched.gains[[0, -1]])


def test_default_ranges(schedules):
    assert (schedules[1].schedule_min, schedules[1].schedule_max) == DEFAULT_SCHEDULE[1]
    assert schedules[2].grid[-1] == pytest.approx(0.8) and 0.8 < 0.9211
    assert schedules[1].grid[1] - schedules[1].grid[0] == pytest.approx(0.1)


def test_matches_python_control_gain_scheduled_controller(schedules):
    """Same gains and points through control.create_statefbk_iosystem (scheduling on xd[1])."""
    sched = schedules[1]
    A, B = linearize_equilibrium(MODEL, equilibrium_first_arm(0.0, P))
    sys = control.ss(A, B, np.eye(6), 0)
    ctrl, _ = control.create_statefbk_iosystem(
        sys, (list(sched.gains), list(sched.grid)), gainsched_indices=[1])
    rng = np.random.default_rng(3)
    for _ in range(10):
        sigma = rng.uniform(-1.15, 1.15)
        xd = np.array([2.0, sigma, -0.8 * sigma, 0.1, 0.05, -0.04])
        ud = np.array([0.0, 0.9])
        x = xd + rng.normal(scale=0.05, size=6)
        u_pc = ctrl.output(0.0, [], np.concatenate([xd, ud, x]))
        u_ours = ud - sched.gain(sigma) @ (x - xd)
        np.testing.assert_allclose(u_ours, u_pc, rtol=1e-10, atol=1e-10)


@pytest.mark.parametrize("arm", [1, 2])
def test_whole_branch_is_stabilisable(arm):
    survey = survey_manifold(P, arm, samples=41)
    assert np.all(survey["margin"] > 1e-4)
    assert np.all(survey["max_real_pole"] < -4.0)


@pytest.mark.parametrize("kwargs, match", [
    (dict(Q=(10, -1, 100, 0, 0, 0)), "Q2"),
    (dict(Q=np.array([[1.0, 2.0, 0, 0, 0, 0], [2.0, 1.0, 0, 0, 0, 0]] + [[0] * 6] * 4)),
     "semi-definite"),
    (dict(R=(0.0, 0.0)), "R1"),
    (dict(R=np.zeros((2, 2))), "positive definite"),
    (dict(R=(0.1, math.nan)), "R2"),
    (dict(Q=(1, 2, 3)), "6"),
    (dict(Q=(0, 0, 0, 0, 0, 0)), "LQR design failed"),
    (dict(tracked_arm=3), "tracked_arm"),
    (dict(tracked_arm=2, schedule_min=0.0, schedule_max=1.0), r"0\.92"),
    (dict(schedule_min=-1.0, schedule_max=2.0), "schedule range"),
    (dict(schedule_min=0.5, schedule_max=0.1), "schedule range"),
    (dict(schedule_points=0), "schedule_points"),
    (dict(schedule_points=1), "schedule_min == schedule_max"),
    (dict(schedule_min=0.2, schedule_max=0.2), "schedule_min < schedule_max"),
])
def test_invalid_design_requests(kwargs, match):
    with pytest.raises(ValueError, match=match):
        GainSchedule(P, **kwargs)


def test_single_fixed_gain():
    sched = GainSchedule(P, 1, schedule_min=0.0, schedule_max=0.0, schedule_points=1)
    np.testing.assert_array_equal(sched.gain(0.7), sched.gains[0])


def test_weight_matrix_accepts_full_matrices():
    np.testing.assert_array_equal(weight_matrix("R", [[0.1, 0.0], [0.0, 0.2]], 2, True),
                                  np.diag([0.1, 0.2]))


def test_upright_gain_equals_hamiltonian_solution(schedules):
    """A second, algorithmically independent Riccati solution: the stable invariant subspace
    of the Hamiltonian matrix (control.lqr and solve_continuous_are share scipy's solver)."""
    A, B = linearize_equilibrium(MODEL, equilibrium_first_arm(0.0, P))
    G = B @ np.linalg.solve(R, B.T)
    H = np.block([[A, -G], [-Q, -A.T]])
    w, V = np.linalg.eig(H)
    stable = V[:, w.real < 0]
    assert stable.shape[1] == 6
    X = np.real(stable[6:] @ np.linalg.inv(stable[:6]))
    residual = A.T @ X + X @ A - X @ G @ X + Q
    assert np.max(np.abs(residual)) <= 1e-8 * np.max(np.abs(X))
    K_ref = np.linalg.solve(R, B.T @ X)
    K = schedules[1].gain(0.0)
    assert np.max(np.abs(K - K_ref)) <= 1e-8 * np.max(np.abs(K_ref))
