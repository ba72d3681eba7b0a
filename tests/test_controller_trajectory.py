"""LSPB: continuity, end values, symmetry, area under the velocity, errors."""
import math

import numpy as np
import pytest

from controller import LSPB


@pytest.fixture
def wheels():
    return LSPB(0.0, 1.5, t0=0.0, duration=10.0, blend=2.0)


def test_closed_form_values(wheels):
    # V = D / (T - b) = 1.5 / 8, a = V / b; independent of the implementation's branches.
    v, a = 1.5 / 8.0, 1.5 / 8.0 / 2.0
    assert wheels.evaluate(1.0) == pytest.approx((0.5 * a * 1.0, a * 1.0, a), abs=1e-15)
    assert wheels.evaluate(5.0) == pytest.approx((0.75, v, 0.0), abs=1e-15)
    assert wheels.evaluate(9.0) == pytest.approx((1.5 - 0.5 * a, a, -a), abs=1e-15)


def test_end_values_and_hold(wheels):
    assert wheels.evaluate(-1.0) == (0.0, 0.0, 0.0)
    assert wheels.evaluate(0.0) == (0.0, 0.0, 0.0)
    assert wheels.evaluate(10.0) == (1.5, 0.0, 0.0)
    assert wheels.evaluate(12.0) == (1.5, 0.0, 0.0)


@pytest.mark.parametrize("boundary", [0.0, 2.0, 8.0, 10.0])
def test_position_and_velocity_continuous_at_blend_boundaries(wheels, boundary):
    eps = 1e-9
    before, after = wheels.evaluate(boundary - eps), wheels.evaluate(boundary + eps)
    assert after[0] == pytest.approx(before[0], abs=1e-9)
    assert after[1] == pytest.approx(before[1], abs=1e-9)


def test_symmetric_profile(wheels):
    t = np.linspace(0.0, 10.0, 1001)
    pos, vel, acc = wheels.evaluate(t)
    pos_m, vel_m, acc_m = wheels.evaluate(10.0 - t)
    np.testing.assert_allclose(pos + pos_m, 1.5, atol=1e-14)   # point symmetry of x(t)
    np.testing.assert_allclose(vel, vel_m, atol=1e-14)
    np.testing.assert_allclose(acc, -acc_m, atol=1e-14)


def test_area_under_velocity_is_distance(wheels):
    t = np.linspace(-1.0, 11.0, 120001)
    _, vel, _ = wheels.evaluate(t)
    assert np.trapezoid(vel, t) == pytest.approx(1.5, rel=1e-8)
    # and the acceleration integrates to the velocity
    _, _, acc = wheels.evaluate(t)
    assert np.trapezoid(acc, t) == pytest.approx(0.0, abs=1e-6)


def test_array_matches_scalar():
    p = LSPB(0.2, -0.6, t0=1.0, duration=5.0, blend=1.5)
    t = np.linspace(0.0, 7.0, 141)
    arrays = p.evaluate(t)
    for j, tj in enumerate(t):
        assert tuple(a[j] for a in arrays) == pytest.approx(p.evaluate(float(tj)), abs=1e-15)


def test_velocity_is_derivative_of_position():
    p = LSPB(1.0, 0.8, t0=0.5, duration=4.0, blend=1.0)
    t = np.linspace(0.0, 5.0, 50001)
    pos, vel, _ = p.evaluate(t)
    np.testing.assert_allclose(np.gradient(pos, t), vel, atol=2e-4)


def test_from_velocity():
    p = LSPB.from_velocity(0.0, 1.5, 0.0, 10.0, 1.5 / 8.0)
    assert p.blend == pytest.approx(2.0, rel=1e-12)
    down = LSPB.from_velocity(1.0, 0.0, 0.0, 4.0, 0.5)    # sign taken from the distance
    assert down.blend == pytest.approx(2.0) and down.evaluate(4.0)[0] == 0.0
    assert LSPB.from_velocity(0.3, 0.3, 0.0, 2.0, 7.0).evaluate(1.0) == (0.3, 0.0, 0.0)


def test_triangular_profile_allowed():
    p = LSPB(0.0, 1.0, duration=2.0, blend=1.0)
    assert p.evaluate(1.0) == pytest.approx((0.5, 1.0, 0.0))


@pytest.mark.parametrize("kwargs, match", [
    (dict(blend=6.0), "half the duration"),
    (dict(duration=-1.0), "duration"),
    (dict(duration=0.0), "duration"),
    (dict(blend=0.0), "blend"),
    (dict(end=math.nan), "end"),
    (dict(start=math.inf), "start"),
    (dict(t0=math.nan), "t0"),
])
def test_inconsistent_requests_raise(kwargs, match):
    args = dict(start=0.0, end=1.5, t0=0.0, duration=10.0, blend=2.0)
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        LSPB(**args)


@pytest.mark.parametrize("velocity", [0.1, 0.15, 0.31, math.nan])
def test_from_velocity_rejects_impossible_speed(velocity):
    with pytest.raises(ValueError):
        LSPB.from_velocity(0.0, 1.5, 0.0, 10.0, velocity)   # valid: (0.15, 0.3]
