"""Generate the open-loop reference traces of the plant (``python tests/reference/generate.py``).

For every case below this writes ``<case>.json`` (the definition ``wacrobot verify-plant``
reads) and ``<case>.csv`` (the trace, FMI cross-check format) into this folder.

Independence: the equations come from :mod:`wacrobot_lagrangian` (sympy, from the geometry and
the energies), not from ``plant/``; the integration is scipy's DOP853 at rtol = atol = 1e-12,
restarted at every communication point with the torques of that point held over the step,
exactly as the FMU sees them.

Compare window: near the upright the motion is chaotic (fastest open-loop pole 17.16 1/s, an
e-fold every 0.058 s), so two correct integrators part after a while. For each case this script
also runs a plain RK4 with the FMU's substep rule (equal substeps <= 1 ms, the FMU default
``max_substep``) on the same independent equations and sets ``window_end`` to the last
communication point (rounded down to 0.05 s) up to which that RK4 trace stays within a tenth of
every signal's tolerance. A correct plant FMU (RK4 at 1 ms) therefore passes with a 10x margin,
while a model error of the size of the tolerance still shows up inside the window.
"""
from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parents[1]))

from wacrobot_lagrangian import LagrangianModel  # noqa: E402

from scenarios.verification.verify_plant import (INPUTS, SIGNALS, STATE_NAMES, Case, TorqueLaw,  # noqa: E402
                                    time_grid, write_trace)

#: Table 2 of the paper (g = 9.81), written out here so the references do not depend on plant/.
TABLE2 = dict(m1=1.22, m2=0.28, m3=0.72, l1=0.05, l2=0.15, l3=0.45, lc2=0.075, lc3=0.225,
              I1=1.53e-3, I2=5.98e-4, I3=1.3138e-2, g=9.81)

RTOL = 1e-12
ATOL = 1e-12
RK4_MAX_SUBSTEP = 1e-3      # the plant FMU's default max_substep
WINDOW_MARGIN = 10.0        # RK4 must stay within tolerance / WINDOW_MARGIN
WINDOW_ROUNDING = 0.05      # s

#: Absolute tolerances. x = l1*theta1, so its tolerance is l1 times the angle tolerance.
TOLERANCES = dict(theta1=1e-6, theta2=1e-6, theta3=1e-6, omega1=1e-5, omega2=1e-5, omega3=1e-5,
                  theta3_abs=1e-6, x=5e-8, energy=1e-6)

# Equilibrium that holds the first arm at 1 rad, from G2 = G3 - S tau = 0 (derived here again:
# m3 lc3 sin(theta3_abs) + (m3 l2 + m2 lc2) sin(theta2) = 0, tau2 = -m3 lc3 g sin(theta3_abs)).
_P = TABLE2
_C = (_P["m3"] * _P["l2"] + _P["m2"] * _P["lc2"]) / (_P["m3"] * _P["lc3"])
_THETA3_ABS_EQ = math.asin(-_C * math.sin(1.0))
_TAU2_EQ = -_P["m3"] * _P["lc3"] * _P["g"] * math.sin(_THETA3_ABS_EQ)

CASES = [
    dict(name="free_fall_small_tilt",
         description="Free fall from a small tilt of the first arm (0.02 rad), no torque",
         initial=dict(theta2_start=0.02), step=1e-3, stop_time=3.0),
    dict(name="sine_near_upright",
         description="Sinusoidal wheel and elbow torques near the upright, 10 ms steps "
                     "(10 RK4 substeps)",
         initial=dict(theta2_start=0.01, theta3_start=-0.02, omega1_start=0.2),
         tau1=dict(amplitude=0.05, frequency=1.5),
         tau2=dict(offset=0.02, amplitude=0.15, frequency=2.0, phase=0.5),
         step=1e-2, stop_time=2.0),
    dict(name="swing_from_hanging",
         description="Free swing from 0.8 rad off the hanging position, 20 ms steps",
         initial=dict(theta2_start=math.pi - 0.8, theta3_start=0.5, omega2_start=0.5),
         step=2e-2, stop_time=5.0),
    dict(name="constant_torques",
         description="Constant wheel and elbow torques from the hanging rest, 2.5 ms steps "
                     "(3 substeps of 0.833 ms)",
         initial=dict(theta2_start=math.pi),
         tau1=dict(offset=0.05), tau2=dict(offset=0.3),
         step=2.5e-3, stop_time=4.0),
    dict(name="hold_equilibrium_1rad",
         description="At the equilibrium theta2 = 1 rad (theta3_abs = -0.7343 rad) held by the "
                     "constant tau2 = +1.0649 N.m: the state must stay put",
         initial=dict(theta2_start=1.0, theta3_start=_THETA3_ABS_EQ - 1.0),
         tau2=dict(offset=_TAU2_EQ),
         step=5e-3, stop_time=2.0),
]


def outputs(model: LagrangianModel, state) -> list:
    """The plant FMU outputs for ``state``, computed from the derived model."""
    return [*state, state[1] + state[2], TABLE2["l1"] * state[0], model.energy(state)]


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
    times = time_grid(case)
    x = np.array(case.initial_state(), float)
    states = [x.copy()]
    for k in range(len(times) - 1):
        tau = case.torques(float(times[k]))
        sol = solve_ivp(lambda t, y: model.rhs(y, tau), (times[k], times[k + 1]), x,
                        method="DOP853", rtol=RTOL, atol=ATOL)
        if not sol.success:
            raise RuntimeError(f"{case.name}: DOP853 failed at t = {times[k]}: {sol.message}")
        x = sol.y[:, -1]
        states.append(x.copy())
    return _trace(model, case, states)


def rk4_trace(model, case) -> dict:
    """Classical RK4 with the FMU's substep rule, on the derived equations."""
    times = time_grid(case)
    n_sub = max(1, math.ceil(case.step / RK4_MAX_SUBSTEP - 1e-9))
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


def choose_window(case, reference, rk4):
    """Last time (rounded down) up to which |RK4 - reference| <= tol/10 for every signal."""
    times = reference["time"]
    bad = np.zeros(len(times), bool)
    for signal, tol in case.tolerances.items():
        bad |= ~(np.abs(rk4[signal] - reference[signal]) <= tol / WINDOW_MARGIN)
    if not bad.any():
        end = float(times[-1])
        note = (f"whole run: RK4 (substeps <= {RK4_MAX_SUBSTEP * 1e3:g} ms) stays within "
                f"tol/{WINDOW_MARGIN:g} of the reference up to the stop time")
    else:
        first_bad = int(np.argmax(bad))
        last_good = float(times[first_bad - 1]) if first_bad > 0 else 0.0
        end = round(math.floor(last_good / WINDOW_ROUNDING + 1e-9) * WINDOW_ROUNDING, 9)
        note = (f"RK4 (substeps <= {RK4_MAX_SUBSTEP * 1e3:g} ms) on the same equations leaves "
                f"tol/{WINDOW_MARGIN:g} at t = {float(times[first_bad]):.4g} s "
                f"(chaos near the upright); window rounded down to {WINDOW_ROUNDING:g} s")
    if end <= 0.0:
        raise RuntimeError(f"{case.name}: no usable compare window")
    return end, note


def rk4_margin(case, reference, rk4):
    """Worst ratio |RK4 - reference| / tol inside the window (<= 1/WINDOW_MARGIN)."""
    inside = reference["time"] <= case.window_end + 1e-9
    return max(float(np.max(np.abs(rk4[s][inside] - reference[s][inside]))) / tol
               for s, tol in case.tolerances.items())


def build_case(spec: dict) -> Case:
    given = spec.get("initial", {})
    initial = {f"{n}_start": float(given.get(f"{n}_start", 0.0)) for n in STATE_NAMES}
    return Case(name=spec["name"], description=spec["description"], initial=initial,
                tau1=TorqueLaw(**spec.get("tau1", {})), tau2=TorqueLaw(**spec.get("tau2", {})),
                step=spec["step"], stop_time=spec["stop_time"], window_end=spec["stop_time"],
                tolerances=dict(TOLERANCES))


def main(names=None) -> int:
    import dataclasses
    import json

    model = LagrangianModel(TABLE2)
    for spec in CASES:
        if names and spec["name"] not in names:
            continue
        case = build_case(spec)
        t0 = time.perf_counter()
        ref = reference_trace(model, case)
        rk4 = rk4_trace(model, case)
        end, note = choose_window(case, ref, rk4)
        case = dataclasses.replace(case, window_end=end, window_note=note)
        write_trace(HERE / case.csv_name, ref)
        d = case.as_dict()
        d["reference_integrator"] = dict(method="scipy solve_ivp DOP853", rtol=RTOL, atol=ATOL,
                                         restart="at every communication point, torques held")
        d["equations"] = "tests/reference/wacrobot_lagrangian.py (sympy, from the energies)"
        (HERE / f"{case.name}.json").write_text(json.dumps(d, indent=2) + "\n")
        print(f"{case.name:<24} window [0, {end:g}] s of {case.stop_time:g} s; "
              f"RK4 worst error/tol {rk4_margin(case, ref, rk4):.2e}; "
              f"{time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
