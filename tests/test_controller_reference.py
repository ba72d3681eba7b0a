"""Manifold references: equilibrium condition, chain-rule rates, both branches, errors."""
import math

import numpy as np
import pytest

from controller import ManifoldReference
from plant import InfeasibleEquilibrium, WAcrobotModel, WAcrobotParameters

P = WAcrobotParameters()
MODEL = WAcrobotModel(P)
S = MODEL.input_matrix()


@pytest.mark.parametrize("arm, angles", [(1, np.linspace(-1.5, 1.5, 31)),
                                         (2, np.linspace(-0.92, 0.92, 31))])
def test_reference_is_an_equilibrium(arm, angles):
    ref = ManifoldReference(P, arm)
    for a in angles:
        r = ref.ref(0.3, 0.0, float(a), 0.0)
        q = (r.state[0], r.state[1], r.state[2])
        residual = MODEL.gravity_vector(q) - S @ np.array([0.0, r.tau2_eq])
        assert np.max(np.abs(residual)) <= 1e-12
        # and the full dynamics are at rest there with u_eq
        xdot = MODEL.derivatives(*r.state[:3], 0.0, 0.0, 0.0, 0.0, r.tau2_eq)
        assert max(abs(v) for v in xdot) <= 1e-11


def test_paper_point_theta2_one_rad():
    r = ManifoldReference(P, 1).ref(0.0, 0.0, 1.0, 0.0)
    assert r.theta3_abs_ref == pytest.approx(-0.73429, abs=1e-5)
    assert r.tau2_eq == pytest.approx(1.0649, abs=1e-4)
    assert r.state[2] == pytest.approx(-0.73429 - 1.0, abs=1e-5)   # relative theta3


def test_wheel_reference_scaled_by_radius():
    r = ManifoldReference(P, 1).ref(1.5, 0.2, 0.0, 0.0)
    assert r.state[0] == pytest.approx(1.5 / P.l1) and r.state[3] == pytest.approx(0.2 / P.l1)


@pytest.mark.parametrize("arm, angle", [(1, 0.7), (1, -1.2), (2, 0.5), (2, -0.85)])
def test_rates_by_chain_rule_match_finite_differences(arm, angle):
    ref = ManifoldReference(P, arm)
    rate, h = 0.37, 1e-6
    r = ref.ref(0.0, 0.0, angle, rate)
    plus, minus = ref.ref(0.0, 0.0, angle + h, 0.0), ref.ref(0.0, 0.0, angle - h, 0.0)
    for j in (1, 2):   # theta2 and relative theta3: d/dt = d/d sigma * rate
        fd = (plus.state[j] - minus.state[j]) / (2 * h) * rate
        assert r.state[3 + j] == pytest.approx(fd, rel=1e-7, abs=1e-9)
    tracked_rate = r.state[4] if arm == 1 else r.state[4] + r.state[5]
    assert tracked_rate == pytest.approx(rate, abs=1e-15)


@pytest.mark.parametrize("arm", [1, 2])
def test_array_path_equals_scalar_path(arm):
    ref = ManifoldReference(P, arm)
    a = np.linspace(-0.8, 0.8, 17)
    rate = np.linspace(-0.3, 0.3, 17)
    arr = ref.ref(np.linspace(0, 1, 17), 0.1, a, rate)
    for j in range(17):
        s = ref.ref(float(np.linspace(0, 1, 17)[j]), 0.1, float(a[j]), float(rate[j]))
        np.testing.assert_allclose([v[j] for v in arr.state], s.state, rtol=1e-14, atol=1e-15)
        assert arr.tau2_eq[j] == pytest.approx(s.tau2_eq, rel=1e-14, abs=1e-15)
        assert arr.theta3_abs_ref[j] == pytest.approx(s.theta3_abs_ref, rel=1e-14, abs=1e-15)
        assert arr.sigma[j] == s.sigma


def test_second_branch_infeasible_names_range():
    with pytest.raises(InfeasibleEquilibrium, match=r"theta3_abs.*0\.92114"):
        ManifoldReference(P, 2).ref(0.0, 0.0, 1.0, 0.0)
    with pytest.raises(InfeasibleEquilibrium, match="feasible range"):
        ManifoldReference(P, 2).ref(0.0, 0.0, np.array([0.1, -1.0]), 0.0)


def test_first_branch_infeasible_when_C_above_one():
    heavy_first = P.replace(m2=2.0)   # C = (0.72*0.15 + 2*0.075)/(0.72*0.225) = 1.59
    ref = ManifoldReference(heavy_first, 1)
    assert ref.limit == pytest.approx(math.asin(1 / 1.5925925925925926))
    with pytest.raises(InfeasibleEquilibrium, match="theta2"):
        ref.ref(0.0, 0.0, 0.8, 0.0)


def test_edge_of_second_branch_needs_zero_rate():
    ref = ManifoldReference(P, 2)
    edge = ref.limit
    r = ref.ref(0.0, 0.0, edge, 0.0)
    assert r.theta2_ref == pytest.approx(-math.pi / 2, abs=1e-7)
    with pytest.raises(InfeasibleEquilibrium, match="unbounded"):
        ref.ref(0.0, 0.0, edge, 0.1)


def test_invalid_tracked_arm():
    for bad in (0, 3, True, "1"):
        with pytest.raises(ValueError, match="tracked_arm"):
            ManifoldReference(P, bad)


@pytest.mark.parametrize("bad", [1.6, -2.0, math.nan])
def test_first_arm_beyond_horizontal_is_refused(bad):
    ref = ManifoldReference(P, 1)
    with pytest.raises(InfeasibleEquilibrium, match=r"theta2.*1\.5708"):
        ref.ref(0.0, 0.0, bad, 0.0)
    with pytest.raises(InfeasibleEquilibrium, match="feasible range"):
        ref.ref(0.0, 0.0, np.array([0.0, bad]), 0.0)
