"""``wacrobot make-reference CASE.json -o DIR``: integrate a case with the independent model.

For a case definition (initial state, torque laws, step, stop time, parameters; see
:mod:`scenarios.verification.cases`) this writes ``DIR/<name>.json`` (the complete case that
``verify-plant`` reads) and ``DIR/<name>.csv`` (the trace, FMI cross-check CSV format).

Independence: the equations come from :mod:`scenarios.verification.lagrangian` (sympy, from the
geometry and the energies), not from ``plant/``; the parameter defaults (Table 2) are written
out here again. ``plant`` is used only to validate the parameter values (one home for the
rules). The integration is scipy's DOP853 at rtol = atol = 1e-12, restarted at every
communication point with the torques of that point held over the step, exactly as the FMU sees
them. sympy is an optional dependency: ``pip install "wacrobot[reference]"``.

Compare window: near the upright the motion is chaotic (fastest open-loop pole 17.16 1/s, an
e-fold every 0.058 s), so two correct integrators part after a while. For each case this also
runs a plain RK4 with the FMU's substep rule (equal substeps <= ``max_substep``, default 1 ms)
on the same independent equations and sets ``window_end`` to the last communication point
(rounded down to 0.05 s) up to which that RK4 trace stays within a tenth of every signal's
tolerance. A correct plant FMU (RK4) therefore passes with a 10x margin, while a model error of
the size of the tolerance still shows up inside the window. A ``window_end`` given in the
definition caps the computed one.
"""
from __future__ import annotations

import dataclasses
import json
import math
import time
from pathlib import Path

import numpy as np

from plant.errors import WAcrobotError

from .cases import (
    INPUTS,
    PHYSICAL_PARAMETERS,
    SIGNALS,
    Case,
    CaseError,
    _read_json,
    load_case,
    time_grid,
)
from .traces import write_trace

__all__ = ["TABLE2", "TOLERANCES", "RTOL", "ATOL", "ReferenceUnavailable", "lagrangian_model",
           "reference_trace", "rk4_trace", "choose_window", "rk4_margin", "make_reference",
           "prepare_case"]

#: Table 2 of the paper (g = 9.81), written out here so the references do not depend on plant/.
TABLE2 = dict(m1=1.22, m2=0.28, m3=0.72, l1=0.05, l2=0.15, l3=0.45, lc2=0.075, lc3=0.225,
              I1=1.53e-3, I2=5.98e-4, I3=1.3138e-2, g=9.81)

RTOL = 1e-12
ATOL = 1e-12
RK4_MAX_SUBSTEP = 1e-3      # the plant FMU's default max_substep
WINDOW_MARGIN = 10.0        # RK4 must stay within tolerance / WINDOW_MARGIN
WINDOW_ROUNDING = 0.05      # s
ANGLE_TOLERANCE = 1e-6      # rad

#: Default absolute tolerances. x = l1*theta1, so its tolerance is l1 times the angle tolerance
#: (:func:`prepare_case` scales it with the case's l1).
TOLERANCES = dict(theta1=1e-6, theta2=1e-6, theta3=1e-6, omega1=1e-5, omega2=1e-5, omega3=1e-5,
                  theta3_abs=1e-6, x=5e-8, energy=1e-6)

EQUATIONS = "scenarios/verification/lagrangian.py (sympy, from the energies)"


class ReferenceUnavailable(WAcrobotError, RuntimeError):
    """sympy (the independent derivation) is not installed."""


def _lagrangian():
    try:
        from . import lagrangian
    except ModuleNotFoundError as exc:
        if exc.name == "sympy":
            raise ReferenceUnavailable(
                "making references needs sympy (the independent derivation of the equations): "
                "pip install \"wacrobot[reference]\"") from None
        raise
    return lagrangian


def case_parameters(case: Case) -> dict:
    """Table 2 with the case's physical parameters applied (validated by plant's rules)."""
    import plant

    params = dict(TABLE2)
    params.update({k: v for k, v in case.parameters.items() if k in PHYSICAL_PARAMETERS})
    try:
        plant.WAcrobotParameters(**params)
    except ValueError as exc:
        raise CaseError(f"case {case.name}: {exc}") from None
    return params


def lagrangian_model(case: Case):
    """The independent model with the case's parameters and actuation."""
    return _lagrangian().LagrangianModel(case_parameters(case),
                                         wheel_reaction=bool(case.parameters.get("wheel_reaction",
                                                                                 False)))


def _max_substep(case: Case) -> float:
    import plant

    h = float(case.parameters.get("max_substep", RK4_MAX_SUBSTEP))
    if not 0.0 < h <= plant.MAX_SUBSTEP_LIMIT:
        raise CaseError(f"case {case.name}: max_substep = {h} s must satisfy 0 < max_substep "
                        f"<= {plant.MAX_SUBSTEP_LIMIT:g} s")
    return h


def outputs(model, state) -> list:
    """The plant FMU outputs for ``state``, computed from the derived model."""
    l1 = model.p[list(_lagrangian().PARAMETER_SYMBOLS).index("l1")]
    return [*state, state[1] + state[2], l1 * state[0], model.energy(state)]


def _trace(model, case, states):
    times = time_grid(case)
    rows = np.array([outputs(model, s) for s in states])
    taus = np.array([case.torques(float(t)) for t in times])
    out = {"time": times}
    out.update({n: rows[:, i] for i, n in enumerate(SIGNALS)})
    out.update({n: taus[:, i] for i, n in enumerate(INPUTS)})
    return out


def reference_trace(model, case) -> dict:
    """DOP853 step by step, torques sampled at t_k and held over [t_k, t_k+1]."""
    from scipy.integrate import solve_ivp

    times = time_grid(case)
    x = np.array(case.initial_state(), float)
    states = [x.copy()]
    for k in range(len(times) - 1):
        tau = case.torques(float(times[k]))
        sol = solve_ivp(lambda t, y, tau=tau: model.rhs(y, tau), (times[k], times[k + 1]), x,
                        method="DOP853", rtol=RTOL, atol=ATOL)
        if not sol.success or not np.all(np.isfinite(sol.y[:, -1])):
            raise RuntimeError(f"{case.name}: DOP853 failed at t = {times[k]}: {sol.message}")
        x = sol.y[:, -1]
        states.append(x.copy())
    return _trace(model, case, states)


def rk4_trace(model, case, max_substep=RK4_MAX_SUBSTEP) -> dict:
    """Classical RK4 with the FMU's substep rule, on the derived equations."""
    times = time_grid(case)
    n_sub = max(1, math.ceil(case.step / max_substep - 1e-9))
    x = np.array(case.initial_state(), float)
    states = [x.copy()]
    for k in range(len(times) - 1):
        tau = case.torques(float(times[k]))
        h = (times[k + 1] - times[k]) / n_sub
        for _ in range(n_sub):
            k1 = model.rhs(x, tau)
            k2 = model.rhs(x + 0.5 * h * k1, tau)
            k3 = model.rhs(x + 0.5 * h * k2, tau)
            k4 = model.rhs(x + h * k3, tau)
            x = x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        states.append(x.copy())
    return _trace(model, case, states)


def choose_window(case, reference, rk4, max_substep=RK4_MAX_SUBSTEP):
    """Last time (rounded down) up to which |RK4 - reference| <= tol/10 for every signal."""
    times = reference["time"]
    bad = np.zeros(len(times), bool)
    for signal, tol in case.tolerances.items():
        bad |= ~(np.abs(rk4[signal] - reference[signal]) <= tol / WINDOW_MARGIN)
    if not bad.any():
        end = float(times[-1])
        note = (f"whole run: RK4 (substeps <= {max_substep * 1e3:g} ms) stays within "
                f"tol/{WINDOW_MARGIN:g} of the reference up to the stop time")
    else:
        first_bad = int(np.argmax(bad))
        last_good = float(times[first_bad - 1]) if first_bad > 0 else 0.0
        end = round(math.floor(last_good / WINDOW_ROUNDING + 1e-9) * WINDOW_ROUNDING, 9)
        note = (f"RK4 (substeps <= {max_substep * 1e3:g} ms) on the same equations leaves "
                f"tol/{WINDOW_MARGIN:g} at t = {float(times[first_bad]):.4g} s "
                f"(chaos near the upright); window rounded down to {WINDOW_ROUNDING:g} s")
    if end <= 0.0:
        raise RuntimeError(f"{case.name}: no usable compare window (RK4 leaves tol/"
                           f"{WINDOW_MARGIN:g} before {WINDOW_ROUNDING:g} s: loosen the "
                           "tolerances or shorten the step)")
    return end, note


def rk4_margin(case, reference, rk4):
    """Worst ratio |RK4 - reference| / tol inside the window (<= 1/WINDOW_MARGIN)."""
    inside = reference["time"] <= case.window_end + 1e-9
    return max(float(np.max(np.abs(rk4[s][inside] - reference[s][inside]))) / tol
               for s, tol in case.tolerances.items())


def prepare_case(definition: dict) -> tuple:
    """Validate a definition and fill in the default tolerances; return (case, window cap).

    The cap is the ``window_end`` the definition gives, or None.
    """
    case = Case.from_dict(definition, require_window=False)
    cap = case.window_end if "window_end" in definition else None
    if not case.tolerances:
        tolerances = dict(TOLERANCES)
        l1 = case_parameters(case)["l1"]
        tolerances["x"] = float(f"{l1 * ANGLE_TOLERANCE:.6g}")
        case = dataclasses.replace(case, tolerances=tolerances)
    return case, cap


def make_reference(definition, out_dir, echo=None) -> Case:
    """Integrate one case definition and write ``<name>.json`` and ``<name>.csv`` to ``out_dir``.

    Parameters
    ----------
    definition : path or dict
        A case definition (``window_end`` and ``tolerances`` optional).
    out_dir : path
        Created if needed.
    echo : file, optional
        Where a one-line summary is printed.

    Returns
    -------
    Case
        The case as written.

    Raises
    ------
    CaseError
        A malformed definition or invalid parameter value.
    ReferenceUnavailable
        sympy is missing.
    RuntimeError
        The reference integration failed or no compare window is usable.
    """
    if not isinstance(definition, dict):
        path = Path(definition)
        load_case(path, require_window=False)           # the error names the file
        definition = _read_json(path)
    case, cap = prepare_case(definition)
    max_substep = _max_substep(case)
    model = lagrangian_model(case)
    t0 = time.perf_counter()
    ref = reference_trace(model, case)
    rk4 = rk4_trace(model, case, max_substep)
    end, note = choose_window(case, ref, rk4, max_substep)
    if cap is not None and cap < end:
        end, note = cap, f"given in the case definition (the RK4 rule allows {end:g} s)"
    case = dataclasses.replace(case, window_end=end, window_note=note, extra=dict(
        reference_integrator=dict(method="scipy solve_ivp DOP853", rtol=RTOL, atol=ATOL,
                                  restart="at every communication point, torques held"),
        equations=EQUATIONS))
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    write_trace(out_dir / case.csv_name, ref)
    (out_dir / f"{case.name}.json").write_text(json.dumps(case.as_dict(), indent=2) + "\n",
                                                encoding="utf-8")
    if echo is not None:
        print(f"{case.name:<24} window [0, {end:g}] s of {case.stop_time:g} s; "
              f"RK4 worst error/tol {rk4_margin(case, ref, rk4):.2e}; "
              f"{time.perf_counter() - t0:.1f} s -> {out_dir / case.csv_name}", file=echo)
    return case

