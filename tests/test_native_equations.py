"""The generated C equations (fmu_src/native/generated) against plant/ and against regeneration."""
from __future__ import annotations

import ctypes

import numpy as np
import pytest

from plant import (
    PARAMETER_NAMES,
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
from scenarios.packaging import codegen
from scenarios.packaging.native import compile_shared_library

N_STATES = 1000
REL = 1e-12

_D = ctypes.POINTER(ctypes.c_double)


@pytest.fixture(scope="module")
def eqlib(request, tmp_path_factory):
    src = codegen.OUT_DIR / codegen.SOURCE_NAME
    cache = getattr(request.config, "cache", None)
    cache = cache.mkdir("wacrobot-native") if cache else None
    so = compile_shared_library([src], tmp_path_factory.mktemp("eq") / "libwaceq.so",
                                cache_dir=cache, extra_flags=("-fvisibility=default",))
    lib = ctypes.CDLL(str(so))
    for name in ("wac_energy", "wac_parameter_C", "wac_first_arm_slope", "wac_second_arm_slope",
                 "wac_first_arm_limit", "wac_second_arm_limit", "wac_theta3_abs",
                 "wac_position"):
        getattr(lib, name).restype = ctypes.c_double
    lib.wac_first_arm_slope.argtypes = [_D, ctypes.c_double]
    lib.wac_second_arm_slope.argtypes = [_D, ctypes.c_double]
    lib.wac_equilibrium_first_arm.argtypes = [_D, ctypes.c_double, _D]
    lib.wac_equilibrium_second_arm.argtypes = [_D, ctypes.c_double, _D]
    return lib


def _arr(values):
    return (ctypes.c_double * len(values))(*values)


def _random_parameters(rng):
    """Table 2 scaled by factors in [0.5, 2] (centres of mass kept on their arms)."""
    base = WAcrobotParameters()
    values = {n: getattr(base, n) * rng.uniform(0.5, 2.0) for n in PARAMETER_NAMES}
    values["lc2"] = min(values["lc2"], values["l2"])
    values["lc3"] = min(values["lc3"], values["l3"])
    return WAcrobotParameters(**values, wheel_reaction=bool(rng.integers(2)))


def _cases(seed=8):
    rng = np.random.default_rng(seed)
    for k in range(N_STATES):
        params = WAcrobotParameters(wheel_reaction=bool(k % 2)) if k < 200 \
            else _random_parameters(rng)
        x = np.concatenate([rng.uniform(-np.pi, np.pi, 3), rng.uniform(-10, 10, 3)])
        u = rng.uniform(-5, 5, 2)
        yield params, x, u


def _close(actual, expected, scale):
    """|actual - expected| <= REL * max(|expected|, scale of the vector)."""
    actual, expected = np.asarray(actual), np.asarray(expected)
    tol = REL * np.maximum(np.abs(expected), scale)
    return np.all(np.abs(actual - expected) <= tol), np.max(np.abs(actual - expected) / tol)


def test_generated_files_are_up_to_date():
    """Regenerating from plant/ gives the committed files byte for byte."""
    assert codegen.stale_files() == []


def test_derivatives_energy_gravity_match_plant(eqlib):
    worst = 0.0
    for params, x, u in _cases():
        model = WAcrobotModel(params)
        p = _arr([getattr(params, n) for n in PARAMETER_NAMES])
        out = (ctypes.c_double * 6)()
        eqlib.wac_derivatives(p, int(params.wheel_reaction), _arr(x), _arr(u), out)
        expected = model.derivatives(*x, *u)
        ok, ratio = _close(list(out), expected, np.max(np.abs(expected)))
        worst = max(worst, ratio)
        assert ok, (params, x, u, list(out), expected)
        energy = eqlib.wac_energy(p, _arr(x))
        assert energy == pytest.approx(model.energy(*x), rel=REL)
        g = (ctypes.c_double * 3)()
        eqlib.wac_gravity(p, _arr(x[:3]), g)
        np.testing.assert_allclose(list(g), model.gravity_vector(x[:3]), rtol=REL, atol=1e-14)
        dg = (ctypes.c_double * 9)()
        eqlib.wac_gravity_jacobian(p, _arr(x[:3]), dg)
        np.testing.assert_allclose(np.reshape(list(dg), (3, 3)), model.gravity_jacobian(x[:3]),
                                   rtol=REL, atol=1e-14)
        de = (ctypes.c_double * 6)()
        eqlib.wac_energy_gradient(p, _arr(x), de)
        h = 1e-6
        numeric = [(model.energy(*(x + h * e)) - model.energy(*(x - h * e))) / (2 * h)
                   for e in np.eye(6)]
        np.testing.assert_allclose(list(de), numeric, rtol=1e-6, atol=1e-6)
        assert eqlib.wac_theta3_abs(_arr(x)) == x[1] + x[2]
        assert eqlib.wac_position(p, _arr(x)) == params.l1 * x[0]
    assert worst <= 1.0


def test_jacobians_match_central_differences_and_linearisation(eqlib):
    """A, B against complex-free central differences of plant (1e-6) and, at equilibria,
    against plant.linearize_equilibrium (1e-12)."""
    from plant import linearize_equilibrium
    for k, (params, x, u) in enumerate(_cases(seed=3)):
        if k >= 200:
            break
        model = WAcrobotModel(params)
        p = _arr([getattr(params, n) for n in PARAMETER_NAMES])
        A, B = (ctypes.c_double * 36)(), (ctypes.c_double * 12)()
        eqlib.wac_jacobians(p, int(params.wheel_reaction), _arr(x), _arr(u), A, B)
        z = np.concatenate([x, u])
        h = 1e-6
        num = np.empty((6, 8))
        for j in range(8):
            dz = np.zeros(8)
            dz[j] = h
            num[:, j] = (np.array(model.derivatives(*(z + dz))) -
                         np.array(model.derivatives(*(z - dz)))) / (2 * h)
        jac = np.hstack([np.reshape(list(A), (6, 6)), np.reshape(list(B), (6, 2))])
        np.testing.assert_allclose(jac, num, rtol=1e-6, atol=1e-6 * np.max(np.abs(num)))
    for reaction in (False, True):
        params = WAcrobotParameters(wheel_reaction=reaction)
        model = WAcrobotModel(params)
        p = _arr([getattr(params, n) for n in PARAMETER_NAMES])
        for theta2 in np.linspace(-1.2, 1.2, 25):
            eq = equilibrium_first_arm(theta2, params)
            A, B = (ctypes.c_double * 36)(), (ctypes.c_double * 12)()
            eqlib.wac_jacobians(p, int(reaction), _arr(eq.state()), _arr([0.0, eq.tau2]), A, B)
            a, b = linearize_equilibrium(model, eq)
            np.testing.assert_allclose(np.reshape(list(A), (6, 6)), a, rtol=REL, atol=1e-12)
            np.testing.assert_allclose(np.reshape(list(B), (6, 2)), b, rtol=REL, atol=1e-12)


def test_equilibrium_manifold_matches_plant(eqlib):
    rng = np.random.default_rng(5)
    for k in range(200):
        params = WAcrobotParameters() if k < 50 else _random_parameters(rng)
        p = _arr([getattr(params, n) for n in PARAMETER_NAMES])
        assert eqlib.wac_parameter_C(p) == pytest.approx(parameter_C(params), rel=REL)
        first, second = ctypes.c_double(), ctypes.c_double()
        eqlib.wac_manifold_moments(p, ctypes.byref(first), ctypes.byref(second))
        # Bit for bit: the controller divides them near the infinite-slope branch edge.
        assert first.value / second.value == parameter_C(params)
        assert first.value == params.m3 * params.l2 + params.m2 * params.lc2
        assert second.value == params.m3 * params.lc3
        assert eqlib.wac_first_arm_limit(p) == pytest.approx(first_arm_limit(params), rel=REL)
        assert eqlib.wac_second_arm_limit(p) == pytest.approx(second_arm_limit(params), rel=REL)
        for branch, plant_eq, slope, c_eq, c_slope in (
                ("first", equilibrium_first_arm, first_arm_slope, eqlib.wac_equilibrium_first_arm,
                 eqlib.wac_first_arm_slope),
                ("second", equilibrium_second_arm, second_arm_slope,
                 eqlib.wac_equilibrium_second_arm, eqlib.wac_second_arm_slope)):
            angle = rng.uniform(-1.5, 1.5)
            out = _arr([7.0] * 5)
            status = c_eq(p, angle, out)
            try:
                eq = plant_eq(angle, params)
            except InfeasibleEquilibrium:
                assert status == -1 and list(out) == [7.0] * 5, (branch, angle)
                continue
            assert status == 0
            np.testing.assert_allclose(list(out), [eq.theta2, eq.theta3, eq.theta3_abs, eq.tau1,
                                                   eq.tau2], rtol=REL, atol=1e-14)
            assert c_slope(p, angle) == pytest.approx(float(slope(angle, params)), rel=REL)


def test_check_reports_stale_generated_file(tmp_path, capsys):
    """``codegen --check`` fails (exit 1) on a file that no longer matches plant/."""
    codegen.write(tmp_path)
    assert codegen.main(["--check", "--out", str(tmp_path)]) == 0
    source = tmp_path / codegen.SOURCE_NAME
    source.write_text(source.read_text().replace("sin(", "cos(", 1))
    assert codegen.main(["--check", "--out", str(tmp_path)]) == 1
    assert "stale" in capsys.readouterr().err
