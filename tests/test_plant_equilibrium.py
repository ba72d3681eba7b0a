"""The equilibrium manifold (paper eqs. 11-20) against G(q_eq) = S tau_eq and Table 2 numbers."""
from __future__ import annotations

import math

import numpy as np
import pytest

from plant import (
    InfeasibleEquilibrium,
    WAcrobotModel,
    WAcrobotParameters,
    equilibrium_first_arm,
    equilibrium_second_arm,
    first_arm_limit,
    first_arm_slope,
    parameter_C,
    second_arm_limit,
    second_arm_slope,
)

TABLE2 = WAcrobotParameters()
#: Table 2 with a heavier first arm: C = (0.72*0.15 + 2.0*0.075)/(0.72*0.225) = 1.593 > 1.
HEAVY_FIRST_ARM = TABLE2.replace(m2=2.0)


def test_parameter_C_for_table2_is_0_7963_not_the_printed_0_763():
    assert parameter_C(TABLE2) == pytest.approx((0.72 * 0.15 + 0.28 * 0.075) / (0.72 * 0.225))
    assert round(parameter_C(TABLE2), 4) == 0.7963


def test_first_arm_at_one_radian():
    """Paper section 3.4.1: theta2 = 1 rad. theta3 = -0.7343 is the ABSOLUTE angle and
    tau2 = +1.0649 N.m (the paper prints -1.065)."""
    eq = equilibrium_first_arm(1.0, TABLE2)
    assert round(eq.theta3_abs, 4) == -0.7343
    assert round(eq.theta3, 4) == -1.7343               # relative to the first arm
    assert round(eq.tau2, 4) == 1.0649
    assert eq.tau1 == 0.0
    # With the printed C = 0.763 eq. 14 would give -0.6972 rad instead, so the printed -0.7343
    # confirms C = 0.7963.
    assert round(math.asin(-0.763 * math.sin(1.0)), 4) == -0.6972


def _gravity_balance_residual(params, eq):
    model = WAcrobotModel(params)
    q = (0.3, eq.theta2, eq.theta3)
    return model.gravity_vector(q) - model.input_matrix() @ np.array([eq.tau1, eq.tau2])


@pytest.mark.parametrize("wheel_reaction", [False, True])
def test_both_branches_balance_gravity(wheel_reaction):
    params = TABLE2.replace(wheel_reaction=wheel_reaction)
    model = WAcrobotModel(params)
    for theta2 in np.linspace(-1.5, 1.5, 31):
        eq = equilibrium_first_arm(theta2, params)
        assert eq.theta2 == theta2
        assert np.max(np.abs(_gravity_balance_residual(params, eq))) < 1e-13
        assert np.max(np.abs(model.derivatives(*eq.state(), eq.tau1, eq.tau2))) < 1e-12
    limit = second_arm_limit(params)
    for theta3_abs in np.linspace(-limit, limit, 31):
        eq = equilibrium_second_arm(theta3_abs, params)
        assert eq.theta3_abs == pytest.approx(theta3_abs, abs=1e-15)
        assert np.max(np.abs(_gravity_balance_residual(params, eq))) < 1e-13


def test_branches_are_inverse_of_each_other():
    theta2 = np.linspace(-1.2, 1.2, 25)
    first = equilibrium_first_arm(theta2)
    second = equilibrium_second_arm(first.theta3_abs)
    np.testing.assert_allclose(second.theta2, theta2, atol=1e-12)
    np.testing.assert_allclose(second.tau2, first.tau2, atol=1e-12)
    assert first.theta3.shape == theta2.shape and np.all(first.tau1 == 0)


def test_second_branch_is_limited_for_table2():
    """Eq. 19 (C^-1 <= 1) fails for Table 2, so the second-arm branch exists only for
    |theta3_abs| <= arcsin(C) = 0.9211 rad, where the first arm reaches the horizontal."""
    limit = second_arm_limit(TABLE2)
    assert limit == pytest.approx(math.asin(parameter_C(TABLE2)))
    assert round(limit, 4) == 0.9211
    edge = equilibrium_second_arm(limit)
    assert edge.theta2 == pytest.approx(-math.pi / 2, abs=1e-6)
    with pytest.raises(InfeasibleEquilibrium) as info:
        equilibrium_second_arm(1.0)
    message = str(info.value)
    assert "theta3_abs = 1 rad" in message and "0.921148" in message and "C = 0.796296" in message
    with pytest.raises(InfeasibleEquilibrium):
        equilibrium_second_arm(np.array([0.0, 0.5, -0.95]))


def test_first_branch_covers_every_angle_for_table2():
    assert first_arm_limit(TABLE2) == pytest.approx(math.pi / 2)
    eq = equilibrium_first_arm(math.pi / 2)
    assert eq.theta3_abs == pytest.approx(-math.asin(parameter_C()))


def test_infeasible_first_branch_states_the_range():
    c = parameter_C(HEAVY_FIRST_ARM)
    assert c == pytest.approx(1.5926, abs=1e-4)
    limit = first_arm_limit(HEAVY_FIRST_ARM)
    assert limit == pytest.approx(math.asin(1 / c))
    with pytest.raises(InfeasibleEquilibrium) as info:
        equilibrium_first_arm(1.0, HEAVY_FIRST_ARM)
    message = str(info.value)
    assert "theta2 = 1 rad" in message and f"{limit:.6g}" in message and "C = 1.59259" in message
    # Inside the range it works, and with C > 1 the second branch covers every angle.
    eq = equilibrium_first_arm(0.9 * limit, HEAVY_FIRST_ARM)
    assert np.max(np.abs(_gravity_balance_residual(HEAVY_FIRST_ARM, eq))) < 1e-13
    assert second_arm_limit(HEAVY_FIRST_ARM) == pytest.approx(math.pi / 2)
    equilibrium_second_arm(1.5, HEAVY_FIRST_ARM)


def test_slopes_match_finite_differences():
    eps = 1e-6
    for theta2 in (-1.0, 0.0, 0.4, 1.3):
        numeric = (equilibrium_first_arm(theta2 + eps).theta3_abs
                   - equilibrium_first_arm(theta2 - eps).theta3_abs) / (2 * eps)
        assert first_arm_slope(theta2) == pytest.approx(numeric, rel=1e-7)
    for theta3_abs in (-0.8, 0.0, 0.5):
        numeric = (equilibrium_second_arm(theta3_abs + eps).theta2
                   - equilibrium_second_arm(theta3_abs - eps).theta2) / (2 * eps)
        assert second_arm_slope(theta3_abs) == pytest.approx(numeric, rel=1e-7)
