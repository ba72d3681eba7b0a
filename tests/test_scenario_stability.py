"""Coupling stability: the linear sampled-data limit, the nonlinear bisection, and the FMUs."""
from __future__ import annotations

import math

import numpy as np
import pytest

from scenarios.spec import load_scenario
from scenarios.stability import (
    KNOWN_STABLE_STEP,
    closed_loop_matrix,
    is_stable,
    linear_step_limit,
    nonlinear_step_limit,
    spectral_radius,
    upright_design,
)


@pytest.fixture(scope="module")
def wheels():
    return load_scenario("wheels")


@pytest.fixture(scope="module")
def design(wheels):
    return upright_design(wheels)


def test_small_step_approaches_the_continuous_closed_loop(design):
    a, b, k = design
    h = 1e-5
    # eigenvalues of Ad - Bd K ~ exp(h * eig(A - B K)) for small h
    discrete = np.sort_complex(np.linalg.eigvals(closed_loop_matrix(a, b, k, h, "gauss-seidel")))
    continuous = np.sort_complex(np.exp(h * np.linalg.eigvals(a - b @ k)))
    assert np.allclose(discrete, continuous, atol=1e-8)
    # the Jacobi matrix adds the delayed-input states: 8 eigenvalues, all stable at small h
    jac = closed_loop_matrix(a, b, k, h, "jacobi")
    assert jac.shape == (8, 8) and spectral_radius(a, b, k, h, "jacobi") < 1.0


def test_delay_shrinks_the_stable_step(design):
    a, b, k = design
    gs = linear_step_limit(a, b, k, "gauss-seidel")
    jac = linear_step_limit(a, b, k, "jacobi")
    assert 1e-3 < jac < gs / 2
    assert spectral_radius(a, b, k, 0.99 * gs, "gauss-seidel") < 1.0
    assert spectral_radius(a, b, k, 1.01 * gs, "gauss-seidel") > 1.0


@pytest.mark.parametrize("coupling", ["gauss-seidel", "jacobi"])
def test_nonlinear_limit_matches_the_linear_one_and_the_stored_value(wheels, design, coupling):
    lin = linear_step_limit(*design, coupling)
    nonlin = nonlinear_step_limit(wheels, coupling, rtol=2e-3)
    # near the upright point the loop is nearly linear: the limits agree to ~0.5 %
    assert nonlin == pytest.approx(lin, rel=5e-3)
    assert KNOWN_STABLE_STEP[coupling]["wheels"] == pytest.approx(min(lin, nonlin), rel=5e-3)


@pytest.mark.parametrize("coupling", ["gauss-seidel", "jacobi"])
def test_fmus_confirm_the_limits(fmu_dir, wheels, coupling):
    import warnings

    from scenarios.runner import CONTROLLER, PLANT, run_scenario_fmu

    paths = {PLANT: fmu_dir / f"{PLANT}.fmu", CONTROLLER: fmu_dir / f"{CONTROLLER}.fmu"}
    limit = KNOWN_STABLE_STEP[coupling]["wheels"]
    verdicts = []
    for factor in (0.98, 1.02):
        h = factor * limit
        stop = math.ceil(12.0 / h) * h
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            run = run_scenario_fmu(wheels.with_overrides(step=h, stop_time=stop), paths,
                                   coupling=coupling)
        verdicts.append(is_stable(run, wheels))
    assert verdicts == [True, False]
