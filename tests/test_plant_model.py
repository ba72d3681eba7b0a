"""plant/ against an independent first-principles derivation; energy; parameters; linearisation."""
from __future__ import annotations

import math

import numpy as np
import pytest

from plant import (
    ParameterError,
    WAcrobotModel,
    WAcrobotParameters,
    advance,
    equilibrium_first_arm,
    equilibrium_second_arm,
    linearize_equilibrium,
)
from scenarios.verification.lagrangian import LagrangianModel, derive

RNG_SEED = 20240607


def random_parameters(rng) -> WAcrobotParameters:
    """A valid, non-Table-2 parameter set (centres of mass anywhere on their arm)."""
    l2, l3 = rng.uniform(0.05, 0.5, 2)
    return WAcrobotParameters(
        m1=rng.uniform(0.2, 3), m2=rng.uniform(0.05, 1), m3=rng.uniform(0.05, 1),
        l1=rng.uniform(0.02, 0.2), l2=l2, l3=l3, lc2=l2 * rng.uniform(0.05, 1),
        lc3=l3 * rng.uniform(0.05, 1), I1=rng.uniform(1e-4, 1e-2), I2=rng.uniform(1e-5, 1e-2),
        I3=rng.uniform(1e-5, 3e-2), g=rng.uniform(0, 12))


def random_states(rng, n):
    q = rng.uniform(-2 * math.pi, 2 * math.pi, (n, 3))
    dq = rng.uniform(-10, 10, (n, 3))
    return q, dq


@pytest.fixture(scope="module")
def symbolic():
    return derive()


# -- the independent derivation -----------------------------------------------------------------
@pytest.mark.parametrize("wheel_reaction", [False, True])
def test_matrices_match_the_lagrangian_derivation(symbolic, wheel_reaction):
    rng = np.random.default_rng(RNG_SEED + wheel_reaction)
    for trial in range(8):
        params = (WAcrobotParameters() if trial == 0 else random_parameters(rng)).replace(
            wheel_reaction=wheel_reaction)
        model = WAcrobotModel(params)
        ref = LagrangianModel(params.as_dict(), wheel_reaction=wheel_reaction)
        qs, dqs = random_states(rng, 25)
        for q, dq in zip(qs, dqs):
            M, H, G, S = ref.matrices(q, dq)
            np.testing.assert_allclose(model.mass_matrix(q), M, rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(model.coriolis_vector(q, dq), H, rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(model.gravity_vector(q), G, rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(model.input_matrix(), S, rtol=0, atol=0)
            tau = rng.uniform(-2, 2, 2)
            x = np.concatenate([q, dq])
            np.testing.assert_allclose(model.state_derivative(x, tau), ref.rhs(x, tau),
                                       rtol=1e-10, atol=1e-10)
            assert model.energy(*x) == pytest.approx(ref.energy(x), rel=1e-12, abs=1e-12)


@pytest.mark.parametrize("wheel_reaction", [False, True])
def test_fast_derivatives_solve_the_accessor_matrices(wheel_reaction):
    """The hot path's cofactor solve gives M^-1 (S tau - H - G) of the accessors above."""
    rng = np.random.default_rng(RNG_SEED)
    for _trial in range(5):
        model = WAcrobotModel(random_parameters(rng).replace(wheel_reaction=wheel_reaction))
        for _ in range(200):
            args = rng.uniform(-6, 6, 8)
            q, dq, tau = args[:3], args[3:6], args[6:]
            forces = (model.input_matrix() @ tau - model.coriolis_vector(q, dq)
                      - model.gravity_vector(q))
            expected = np.linalg.solve(model.mass_matrix(q), forces)
            np.testing.assert_allclose(model.derivatives(*args), [*dq, *expected],
                                       rtol=1e-11, atol=1e-11)


def test_gravity_jacobian_is_the_derivative_of_gravity():
    """The dual-number Jacobian against central differences of G (an independent path)."""
    rng = np.random.default_rng(RNG_SEED + 7)
    model = WAcrobotModel(random_parameters(rng))
    h = 1e-6
    for q in rng.uniform(-3, 3, (20, 3)):
        numeric = np.column_stack([
            (model.gravity_vector(q + h * e) - model.gravity_vector(q - h * e)) / (2 * h)
            for e in np.eye(3)])
        np.testing.assert_allclose(model.gravity_jacobian(q), numeric, rtol=1e-7, atol=1e-8)


def test_derivation_contains_the_second_arm_inertia_in_M23(symbolic):
    """The printed eq. 8 M23 = m3 lc3 (lc3 + l2 cos theta3) omits I3; the energy puts it there."""
    import sympy as sp
    p = symbolic["params"]
    printed_m23 = p["m3"] * p["lc3"] * (p["lc3"] + p["l2"] * sp.cos(symbolic["q"][2]))
    assert sp.simplify(symbolic["M"][1, 2] - printed_m23 - p["I3"]) == 0
    # The rest of eq. 8 and eqs. 9-10 agree with the derivation.
    q2, q3 = symbolic["q"][1], symbolic["q"][2]
    m1, m2, m3, l1, l2, lc2, lc3 = (p[n] for n in ("m1", "m2", "m3", "l1", "l2", "lc2", "lc3"))
    I1, I2, I3, g = (p[n] for n in ("I1", "I2", "I3", "g"))
    printed = {
        (0, 0): (m1 + m2 + m3) * l1 ** 2 + I1,
        (0, 1): l1 * (lc3 * m3 * sp.cos(q2 + q3) + sp.cos(q2) * (m2 * lc2 + m3 * l2)),
        (0, 2): m3 * l1 * lc3 * sp.cos(q2 + q3),
        (1, 1): m2 * lc2 ** 2 + m3 * (lc3 ** 2 + l2 ** 2) + I2 + I3
        + 2 * m3 * l2 * lc3 * sp.cos(q3),
        (2, 2): m3 * lc3 ** 2 + I3,
    }
    for (i, j), expr in printed.items():
        assert sp.simplify(symbolic["M"][i, j] - expr) == 0, (i, j)
    G2 = -(m3 * lc3 * sp.sin(q2 + q3) + (m3 * l2 + m2 * lc2) * sp.sin(q2)) * g
    assert sp.simplify(symbolic["G"][1] - G2) == 0


class PrintedPaperModel(WAcrobotModel):
    """The model as printed (eq. 8 M23 without I3): kept only to document the slip."""

    def _mass_terms(self, m, t2, t3):
        m11, m12, m13, m22, m23, m33 = super()._mass_terms(m, t2, t3)
        return m11, m12, m13, m22, m23 - self.params.I3, m33


def test_printed_m23_slip_changes_the_dynamics_a_lot():
    correct, printed = WAcrobotModel(), PrintedPaperModel()
    upright = equilibrium_first_arm(0.0)
    poles = np.sort(np.linalg.eigvals(linearize_equilibrium(correct, upright)[0]).real)
    printed_poles = np.sort(np.linalg.eigvals(linearize_equilibrium(printed, upright)[0]).real)
    # Fastest open-loop pole at the upright: 17.16 1/s correct, 6.42 1/s as printed.
    assert poles[-1] == pytest.approx(17.158, abs=1e-3)
    assert printed_poles[-1] == pytest.approx(6.421, abs=1e-3)
    # Elbow torque step from the upright: after 0.2 s the two models disagree by far more than
    # any tolerance of the reference comparison.
    xa = xb = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    for _ in range(200):
        xa = advance(correct.derivatives, xa, 0.0, 0.05, 1e-3)
        xb = advance(printed.derivatives, xb, 0.0, 0.05, 1e-3)
    assert abs(xa[2] - xb[2]) > 1e-2


def test_fastest_upright_pole_is_about_17_per_second():
    a, _ = linearize_equilibrium(WAcrobotModel(), equilibrium_first_arm(0.0))
    eig = np.sort(np.linalg.eigvals(a).real)
    np.testing.assert_allclose(eig, [-17.1581, -5.6033, 0, 0, 5.6033, 17.1581], atol=1e-4)
    assert 1 / eig[-1] == pytest.approx(0.0583, abs=1e-4)   # e-fold time [s]


# -- energy -------------------------------------------------------------------------------------
@pytest.mark.parametrize("wheel_reaction", [False, True])
def test_energy_is_conserved_without_torque(wheel_reaction):
    """Energy drift is RK4 truncation only: tiny, and 16x smaller at half the substep."""
    model = WAcrobotModel(WAcrobotParameters(wheel_reaction=wheel_reaction))

    def drift(max_substep):
        x = (0.2, 2.5, -1.0, 3.0, 2.0, -4.0)       # large motions, speeds up to ~10 rad/s
        e0 = model.energy(*x)
        worst = 0.0
        for _ in range(400):                        # 2 s
            x = advance(model.derivatives, x, 0.0, 0.0, 5e-3, max_substep)
            worst = max(worst, abs(model.energy(*x) - e0))
        return worst

    coarse, fine = drift(1e-3), drift(5e-4)
    assert coarse < 1e-7                            # J, for a total of 0.27 J
    assert fine < coarse / 10


@pytest.mark.parametrize("wheel_reaction", [False, True])
def test_energy_rate_equals_input_power(wheel_reaction):
    """dE/dt along the flow (central difference) equals the actuators' power."""
    model = WAcrobotModel(WAcrobotParameters(wheel_reaction=wheel_reaction))
    rng = np.random.default_rng(RNG_SEED)
    eps = 1e-6
    for _ in range(50):
        x = rng.uniform(-3, 3, 6)
        tau1, tau2 = rng.uniform(-1, 1, 2)
        f = np.array(model.derivatives(*x, tau1, tau2))
        rate = (model.energy(*(x + eps * f)) - model.energy(*(x - eps * f))) / (2 * eps)
        power = model.input_power(*x[3:], tau1, tau2)
        assert rate == pytest.approx(power, abs=1e-6 * (1 + abs(power)))


def test_energy_balance_over_a_trajectory():
    """E(T) - E(0) = integral of input power with the torques held."""
    model = WAcrobotModel()
    x = (0.0, 0.3, -0.2, 0.0, 0.0, 0.0)
    e0, work, h = model.energy(*x), 0.0, 1e-4
    for k in range(5000):
        tau1, tau2 = 0.02 * math.sin(k * h * 7), 0.2
        x_new = advance(model.derivatives, x, tau1, tau2, h)
        work += 0.5 * h * (model.input_power(*x[3:], tau1, tau2)
                           + model.input_power(*x_new[3:], tau1, tau2))
        x = x_new
    assert model.energy(*x) - e0 == pytest.approx(work, abs=1e-7)


def test_wheel_reaction_changes_only_the_first_arm_force():
    plain = WAcrobotModel()
    reacting = WAcrobotModel(WAcrobotParameters(wheel_reaction=True))
    np.testing.assert_array_equal(reacting.input_matrix(), [[1, 0], [-1, 0], [0, 1]])
    np.testing.assert_array_equal(plain.input_matrix(), [[1, 0], [0, 0], [0, 1]])
    x = (0.0, 0.1, 0.2, 0.0, 0.0, 0.0)
    assert plain.derivatives(*x, 0.0, 0.3) == reacting.derivatives(*x, 0.0, 0.3)
    assert plain.derivatives(*x, 0.5, 0.3) != reacting.derivatives(*x, 0.5, 0.3)


# -- parameters ---------------------------------------------------------------------------------
def test_table2_defaults():
    p = WAcrobotParameters()
    assert p.as_dict() == dict(m1=1.22, m2=0.28, m3=0.72, l1=0.05, l2=0.15, l3=0.45, lc2=0.075,
                               lc3=0.225, I1=1.53e-3, I2=5.98e-4, I3=1.3138e-2, g=9.81)
    assert p.wheel_reaction is False


POSITIVE = ("m1", "m2", "m3", "l1", "l2", "l3", "lc2", "lc3", "I1", "I2", "I3")


@pytest.mark.parametrize("name", POSITIVE)
@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, math.inf])
def test_invalid_value_is_named(name, bad):
    with pytest.raises(ParameterError) as info:
        WAcrobotParameters().replace(**{name: bad})
    message = str(info.value)
    assert name in message and str(bad) in message


@pytest.mark.parametrize("bad", [-9.81, math.nan, math.inf])
def test_invalid_gravity_is_named(bad):
    with pytest.raises(ParameterError, match=r"\bg\b"):
        WAcrobotParameters(g=bad)


@pytest.mark.parametrize("changes, match", [
    (dict(lc2=0.16), r"lc2 = 0.16 m must not exceed l2 = 0.15"),
    (dict(lc3=0.5), r"lc3 = 0.5 m must not exceed l3 = 0.45"),
    (dict(m1="heavy"), r"m1 must be a number"),
    (dict(m1=True), r"m1 must be a number"),
    (dict(mass=1.0), r"unknown parameter.*mass"),
])
def test_inconsistent_parameters_are_named(changes, match):
    with pytest.raises(ParameterError, match=match):
        WAcrobotParameters().replace(**changes)


def test_centre_of_mass_at_the_arm_end_is_allowed():
    p = WAcrobotParameters(lc2=0.15, lc3=0.45)
    assert p.lc2 == p.l2 and p.lc3 == p.l3


# -- linearisation ------------------------------------------------------------------------------
def _numerical_jacobians(model, x0, u0, eps=1e-6):
    def f(x, u):
        return np.array(model.derivatives(*x, *u))
    a = np.column_stack([(f(x0 + eps * e, u0) - f(x0 - eps * e, u0)) / (2 * eps)
                         for e in np.eye(6)])
    b = np.column_stack([(f(x0, u0 + eps * e) - f(x0, u0 - eps * e)) / (2 * eps)
                         for e in np.eye(2)])
    return a, b


@pytest.mark.parametrize("wheel_reaction", [False, True])
@pytest.mark.parametrize("branch, value", [(1, 0.0), (1, 1.0), (1, -0.7), (1, 1.4),
                                           (2, 0.5), (2, -0.9)])
def test_linearisation_matches_finite_differences(wheel_reaction, branch, value):
    model = WAcrobotModel(WAcrobotParameters(wheel_reaction=wheel_reaction))
    eq = equilibrium_first_arm(value) if branch == 1 else equilibrium_second_arm(value)
    x0 = np.array(eq.state(theta1=0.7))
    u0 = np.array([eq.tau1, eq.tau2])
    assert np.max(np.abs(model.derivatives(*x0, *u0))) < 1e-12     # it is an equilibrium
    a, b = linearize_equilibrium(model, eq)
    a_num, b_num = _numerical_jacobians(model, x0, u0)
    np.testing.assert_allclose(a, a_num, rtol=1e-7, atol=1e-6)
    np.testing.assert_allclose(b, b_num, rtol=1e-7, atol=1e-6)


def test_lqr_designed_on_the_printed_model_destabilises_the_correct_plant():
    """The paper's Q, R on the printed model's linearisation; closed loop on the correct one."""
    from scipy.linalg import solve_continuous_are

    q, r = np.diag([10.0, 100, 100, 0, 0, 0]), np.diag([0.1, 0.1])
    for theta2, expected in ((0.0, 0.183), (1.0, 9.890)):
        eq = equilibrium_first_arm(theta2)
        a, b = linearize_equilibrium(WAcrobotModel(), eq)
        ap, bp = linearize_equilibrium(PrintedPaperModel(), eq)
        k = np.linalg.solve(r, bp.T @ solve_continuous_are(ap, bp, q, r))
        assert np.linalg.eigvals(ap - bp @ k).real.max() < 0                   # fine on paper
        assert np.linalg.eigvals(a - b @ k).real.max() == pytest.approx(expected, abs=1e-3)


def test_parameter_table_is_the_one_source():
    from plant import PARAMETER_DEFAULTS, PARAMETER_UNITS, PARAMETERS

    defaults = WAcrobotParameters()
    assert tuple(p.name for p in PARAMETERS) == ("m1", "m2", "m3", "l1", "l2", "l3", "lc2",
                                                 "lc3", "I1", "I2", "I3", "g")
    # Table 2 of the paper, independently of the table
    assert (defaults.m1, defaults.m3, defaults.lc3, defaults.I3) == (1.22, 0.72, 0.225, 1.3138e-2)
    for p in PARAMETERS:
        assert getattr(defaults, p.name) == PARAMETER_DEFAULTS[p.name] == p.default
        assert f"{p.name} : float" in WAcrobotParameters.__doc__
        assert f"[{PARAMETER_UNITS[p.name]}]" in WAcrobotParameters.__doc__
    assert WAcrobotParameters(g=0.0).g == 0.0          # zero gravity is allowed, zero mass not
    with pytest.raises(ParameterError, match="m2 = 0.0 kg must be positive"):
        WAcrobotParameters(m2=0)


def test_from_values_reads_the_model_names_only():
    from types import SimpleNamespace

    values = {"m1": 2.0, "wheel_reaction": True, "Q1": 5.0, "tau1": 0.3}
    for source in (values, SimpleNamespace(**values)):
        p = WAcrobotParameters.from_values(source)
        assert p == WAcrobotParameters(m1=2.0, wheel_reaction=True)
    with pytest.raises(ParameterError, match="lc2"):
        WAcrobotParameters.from_values({"l2": 0.05})


def test_parameters_pickle_and_compare():
    import pickle

    p = WAcrobotParameters(m2=0.3)
    assert pickle.loads(pickle.dumps(p)) == p and hash(p) == hash(WAcrobotParameters(m2=0.3))
