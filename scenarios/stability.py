"""Stability of the sampled closed loop against the communication step h.

The co-simulation is a sampled-data loop: the plant integrates with the torque held over each
communication step (zero-order hold) and the controller samples the state at the communication
points. Two couplings (see :mod:`scenarios.engine.master`):

* Gauss-Seidel: u_k = -K x_k, so x_{k+1} = (Ad - Bd K) x_k;
* Jacobi: the plant receives the previous point's output, u_k = -K x_{k-1}, so with
  z_k = (x_k, u_k):  z_{k+1} = [[Ad, Bd], [-K, 0]] z_k  (one-step delay).

``linear_step_limit`` finds the smallest h at which the spectral radius of that matrix reaches
1, with (Ad, Bd) the exact ZOH discretisation (scipy) of the plant linearised at the upright
equilibrium and K the controller's gain there. ``nonlinear_step_limit`` bisects on h with the
full nonlinear in-process loop of a scenario (the same code path the FMUs run, see
:mod:`scenarios.inprocess`); ``is_stable`` is the verdict on one run. The measured limits of the
shipped scenarios (default models) are in :data:`KNOWN_STABLE_STEP`; the runner passes them to
the master, which warns when a requested step exceeds them. ``wacrobot stability`` prints both.
"""
from __future__ import annotations

import functools
import math
import sys

import numpy as np

__all__ = ["KNOWN_STABLE_STEP", "known_stable_step", "scenario_content_key", "closed_loop_matrix",
           "spectral_radius", "linear_step_limit", "path_linear_step_limit", "stable_at",
           "is_stable", "nonlinear_step_limit", "upright_design"]

#: Largest stable communication step [s] found by :func:`nonlinear_step_limit` (relative
#: resolution 1e-3) for the shipped scenarios with default plant and controller, per coupling.
#: Re-measure with ``wacrobot stability --all`` after changing the controller defaults; a test
#: checks the ``wheels`` entries.
#: For the moving-arm scenarios the entry is the smaller of the linear limit along the path
#: and the nonlinear bisection (whose end-of-run verdict does not see the transient limit cycle
#: at the start of the move, see docs/scenarios.md).
KNOWN_STABLE_STEP: dict = {
    "gauss-seidel": {"wheels": 0.01121, "wheels-arm-1rad": 0.02380, "arm": 0.01121,
                     "wheels-and-arm": 0.01121, "second-arm": 0.01121},
    "jacobi": {"wheels": 0.003921, "wheels-arm-1rad": 0.008283, "arm": 0.003921,
               "wheels-and-arm": 0.003921, "second-arm": 0.003921},
}


#: Scenario fields that do not change what is simulated (or that the limit is a function of).
_NOT_CONTENT = frozenset({"name", "description", "source", "step", "coupling"})


def scenario_content_key(scenario) -> tuple:
    """What a scenario IS for stability: every field except its name, file, description, step
    and coupling (so a key added to scenarios later counts automatically). Two scenarios with
    equal keys have the same step limit."""
    import dataclasses

    key = []
    for f in dataclasses.fields(scenario):
        if f.name in _NOT_CONTENT or not f.compare:   # compare=False: the table as read
            continue
        value = getattr(scenario, f.name)
        key.append((f.name, tuple(sorted(value.items())) if isinstance(value, dict) else value))
    return tuple(key)


@functools.cache
def _known_keys() -> dict:
    """Content key of each shipped scenario in :data:`KNOWN_STABLE_STEP` -> its name."""
    from .spec import load_scenario

    names = {n for table in KNOWN_STABLE_STEP.values() for n in table}
    return {scenario_content_key(load_scenario(n)): n for n in sorted(names)}


def known_stable_step(scenario, coupling):
    """Measured largest stable step of ``scenario`` under ``coupling`` [s], or None.

    Looked up by content (:func:`scenario_content_key`): a renamed copy of a shipped scenario
    gets the shipped limit, a file that only shares a shipped name does not.
    """
    name = _known_keys().get(scenario_content_key(scenario))
    return None if name is None else KNOWN_STABLE_STEP.get(coupling, {}).get(name)


def upright_design(scenario=None, sigma=None):
    """(A, B, K) at the equilibrium of the tracked arm's angle ``sigma`` (default: the start).

    A, B: the plant linearisation (plant parameters of the scenario); K: the controller's
    scheduled gain there (design model of the scenario).
    """
    from plant import (
        WAcrobotModel,
        equilibrium_first_arm,
        equilibrium_second_arm,
        linearize_equilibrium,
    )

    from .inprocess import controller_for
    from .spec import load_scenario

    scenario = load_scenario("wheels") if scenario is None else scenario
    sigma = scenario.arm.start if sigma is None else float(sigma)
    params = scenario.plant_params()
    branch = equilibrium_first_arm if scenario.tracked_arm == 1 else equilibrium_second_arm
    a, b = linearize_equilibrium(WAcrobotModel(params), branch(sigma, params))
    k = np.asarray(controller_for(scenario).schedule.gain(sigma), float)
    return a, b, k


def closed_loop_matrix(a, b, k, h, coupling):
    """Transition matrix of the sampled closed loop at step ``h`` (see module docstring)."""
    from scipy.signal import cont2discrete

    n, m = b.shape
    ad, bd, *_ = cont2discrete((a, b, np.eye(n), np.zeros((n, m))), h, method="zoh")
    if coupling == "gauss-seidel":
        return ad - bd @ k
    if coupling == "jacobi":
        top = np.hstack([ad, bd])
        bottom = np.hstack([-k, np.zeros((m, m))])
        return np.vstack([top, bottom])
    raise ValueError(f"coupling {coupling!r} is not gauss-seidel or jacobi")


def spectral_radius(a, b, k, h, coupling) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(closed_loop_matrix(a, b, k, h, coupling)))))


def linear_step_limit(a, b, k, coupling, h_min=1e-4, h_max=0.2, rtol=1e-6) -> float:
    """Smallest h in [h_min, h_max] where the spectral radius reaches 1 (first crossing).

    A logarithmic scan brackets the first crossing, bisection refines it.
    """
    grid = np.geomspace(h_min, h_max, 400)
    rho = [spectral_radius(a, b, k, h, coupling) for h in grid]
    if rho[0] >= 1.0:
        worst = float(np.max(np.linalg.eigvals(a - b @ k).real))
        if worst >= 0.0:
            raise ValueError(f"the closed loop is unstable at every communication step: even "
                             f"in continuous time A - B K has a pole with real part "
                             f"{worst:.4g} 1/s (check the plant and controller parameters)")
        raise ValueError(f"{coupling}: the sampled closed loop is unstable already at the "
                         f"smallest step examined, h = {h_min} s (continuous-time poles "
                         f"have real parts <= {worst:.4g} 1/s)")
    above = [i for i, r in enumerate(rho) if r >= 1.0]
    if not above:
        return math.inf
    lo, hi = grid[above[0] - 1], grid[above[0]]
    while hi - lo > rtol * lo:
        mid = 0.5 * (lo + hi)
        if spectral_radius(a, b, k, mid, coupling) < 1.0:
            lo = mid
        else:
            hi = mid
    return float(lo)


def path_linear_step_limit(scenario, coupling, points=9) -> float:
    """Smallest linear limit over equilibria along the tracked arm's path (start to end)."""
    sigmas = np.linspace(scenario.arm.start, scenario.arm.end, points if
                         scenario.arm.start != scenario.arm.end else 1)
    return min(linear_step_limit(*upright_design(scenario, sigma), coupling) for sigma in sigmas)


def _tracked_error(result, scenario):
    arm = result.column("theta2") if scenario.tracked_arm == 1 else result.column("theta3_abs")
    return arm - result.column("arm_ref")


def is_stable(result, scenario, decay=0.9, floor=1e-8) -> bool:
    """Verdict on one nonlinear run: finished, bounded, and every deviation decaying at the end.

    Unstable if the run stopped (non-finite state, or an arm angle beyond the in-process
    divergence limit), or if for any of the tracking errors (wheel position, tracked arm),
    the rates omega1..omega3 or the torque deviations (tau1, tau2 - tau2_eq) the largest
    magnitude over the last second of the run exceeds ``floor`` and is not below ``decay``
    times that of the second before. After the trajectory ends the references are constant,
    so a stable loop's deviations decay there; a growing or sustained oscillation fails.

    The torques and rates matter: beyond the Gauss-Seidel limit the loop falls into a
    Nyquist-frequency limit cycle (tau2 alternating +-29 N.m each step) in which the sampled
    angles stay within 1e-6 rad.
    """
    if not result.ok:
        return False
    t = result.column("time")
    last = t > t[-1] - 1.0
    before = (t > t[-1] - 2.0) & ~last
    signals = (_tracked_error(result, scenario), result.column("x") - result.column("x_ref"),
               result.column("omega1"), result.column("omega2"), result.column("omega3"),
               result.column("tau1"), result.column("tau2") - result.column("tau2_eq"))
    for e in signals:
        late, early = np.max(np.abs(e[last])), np.max(np.abs(e[before]))
        if not math.isfinite(late):
            return False
        if late > floor and late >= decay * early:
            return False
    return True


def _run(scenario, h, coupling, divergence_limit=math.pi / 2):
    from .inprocess import run_inprocess

    # Keep the stop time a whole number of steps (the master requires it).
    n = max(1, math.ceil((scenario.stop_time - scenario.start_time) / h - 1e-9))
    stop = scenario.start_time + n * h
    return run_inprocess(scenario, step=h, coupling=coupling, stop_time=stop,
                         divergence_limit=divergence_limit)


def stable_at(scenario, h, coupling) -> bool:
    """Whether the nonlinear in-process loop of ``scenario`` is stable at step ``h``."""
    return is_stable(_run(scenario, h, coupling), scenario)


def nonlinear_step_limit(scenario, coupling, h_low=1e-3, h_high=None, rtol=1e-3) -> float:
    """Largest stable h by bisection on the nonlinear loop, starting from a stable ``h_low``.

    ``h_high`` (default: 1.5 x the linear limit) must be unstable; it is doubled until it is.
    """
    if not stable_at(scenario, h_low, coupling):
        raise ValueError(f"{scenario.name}/{coupling} is not stable at h = {h_low} s")
    if h_high is None:
        a, b, k = upright_design(scenario)
        h_high = 1.5 * linear_step_limit(a, b, k, coupling)
    while stable_at(scenario, h_high, coupling):
        h_low, h_high = h_high, 2.0 * h_high
    while h_high - h_low > rtol * h_low:
        mid = 0.5 * (h_low + h_high)
        if stable_at(scenario, mid, coupling):
            h_low = mid
        else:
            h_high = mid
    return h_low


def register(subparsers):
    from .spec import COUPLINGS

    p = subparsers.add_parser(
        "stability", help="largest stable communication step per coupling (linear and nonlinear)",
        description="Largest stable communication step of a scenario's closed loop: linear "
                    "sampled-data analysis at the starting equilibrium and bisection on the "
                    "nonlinear in-process loop.")
    p.add_argument("scenarios", nargs="*", default=["wheels"], metavar="SCENARIO",
                   help="scenario name or path to a .toml file (default: wheels)")
    p.add_argument("--all", action="store_true", help="every paper scenario")
    p.add_argument("--coupling", choices=COUPLINGS, nargs="+", default=list(COUPLINGS),
                   help="coupling scheme(s) to analyse (default: both)")
    p.set_defaults(func=_cli_stability)


def _cli_stability(args) -> int:
    from .spec import PAPER_SCENARIOS, ScenarioError, load_scenario

    names = PAPER_SCENARIOS if args.all else args.scenarios
    try:
        scenarios = [load_scenario(n) for n in names]
    except ScenarioError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print("| scenario | coupling | linear, start [ms] | linear, min along path [ms] | "
          "nonlinear bisection [ms] |")
    print("|---|---|---|---|---|")
    for s in scenarios:
        a, b, k = upright_design(s)
        for coupling in args.coupling:
            try:
                lin = linear_step_limit(a, b, k, coupling)
                path = path_linear_step_limit(s, coupling)
            except ValueError as exc:
                print(f"error: scenario {s.name}: {exc}", file=sys.stderr)
                return 2
            try:
                nonlin = nonlinear_step_limit(s, coupling)
            except ValueError as exc:   # unstable even at the smallest step tried
                print(f"error: scenario {s.name}: {exc}", file=sys.stderr)
                return 1
            print(f"| {s.name} | {coupling} | {1e3 * lin:.3f} | {1e3 * path:.3f} | "
                  f"{1e3 * nonlin:.3f} |", flush=True)
    return 0
