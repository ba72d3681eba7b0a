"""The swing-up mode of a scenario: its plan, and the checker of a swing-up run.

In ``mode = "swing-up"`` the controller tracks a plan of :mod:`controller.swingup` made before
the run on the controller's design model from the scenario's initial state to the upright at the
wheel reference's end position (``[wheel] end``), with the time-varying LQR gains of that plan,
and catches with its upright LQR. The plan starts at the scenario's start. A scenario whose
torque limits are not finite, or for which no plan exists, is refused with a
:class:`scenarios.spec.ScenarioError` before anything runs.

:func:`swingup_check` is the issue's success criterion, applied to the recorded rows alone
(it does not read the controller's ``caught`` output): by ``settle_by`` seconds and to the end
|wrap(theta2)|, |theta3| < 0.01 rad and every rate < 0.1 rad/s; |x| <= 1 m throughout; peak
torques within the limits.

Physics note: the model has no floor. The hanging arms pass below the wheel axle (the ground
is l1 = 0.05 m below it): a robot on a raised rail or at the edge of a platform, or a
model-only study. The checker reports the lowest elbow and tip heights.
"""
from __future__ import annotations

import math

import numpy as np

from controller import NO_LIMIT
from controller.modes import SWING_UP
from controller.swingup import GAIN_COLUMNS, GAIN_UNITS, SwingUpError, plan_swingup

from .spec import ScenarioError

__all__ = ["GAIN_COLUMNS", "GAIN_UNITS", "OUTPUT_COLUMNS", "SETTLE_BY", "ANGLE_TOL", "RATE_TOL",
           "X_LIMIT", "SWINGUP_FIGURE", "scenario_swingup_plan", "swingup_check",
           "swingup_metrics", "swingup_figure"]

#: The figure a swing-up run adds to scenarios.figures.FIGURE_NAMES.
SWINGUP_FIGURE = "swing_up.png"
#: Controller outputs a swing-up run records besides the base columns.
OUTPUT_COLUMNS = ("caught",)
#: The success criterion (issue 23).
SETTLE_BY = 17.0
ANGLE_TOL = 0.01
RATE_TOL = 0.1
X_LIMIT = 1.0

_cache: dict = {}


def _limits(scenario):
    values = []
    for name in ("tau1_max", "tau2_max"):
        value = float(scenario.controller_parameters.get(name, NO_LIMIT))
        if value >= NO_LIMIT:
            raise ScenarioError(scenario.source, f"controller.{name}",
                                "the swing-up mode needs a finite torque limit (the plan uses "
                                "80 % of it)")
        values.append(value)
    return tuple(values)


def _weights(scenario):
    from controller import DEFAULT_Q, DEFAULT_R

    c = scenario.controller_parameters
    return (tuple(float(c.get(f"Q{i}", DEFAULT_Q[i - 1])) for i in range(1, 7)),
            tuple(float(c.get(f"R{i}", DEFAULT_R[i - 1])) for i in range(1, 3)))


def scenario_swingup_plan(scenario):
    """The :class:`controller.swingup.SwingUpPlan` of ``scenario`` (computed once per task).

    Raises
    ------
    ScenarioError
        If the torque limits are not finite or no plan exists.
    """
    params = scenario.design_params()
    limits = _limits(scenario)
    Q, R = _weights(scenario)
    key = (tuple(scenario.initial_state), repr(params), scenario.wheel.end, limits, Q, R,
           scenario.start_time, scenario.step)
    if key not in _cache:
        try:
            _cache[key] = plan_swingup(scenario.initial_state, params, scenario.wheel.end,
                                       limits, Q, R, t_begin=scenario.start_time,
                                       step=scenario.step)
        except SwingUpError as exc:
            raise ScenarioError(scenario.source, "controller.mode",
                                f"{SWING_UP.name} mode refused: {exc}") from None
    return _cache[key]


def swingup_check(columns, data, tau_max, l1=0.05, l2=0.15, l3=0.45,
                  settle_by=SETTLE_BY) -> dict:
    """The swing-up criterion on recorded rows (columns ``time``, ``x``, the state, torques).

    Returns
    -------
    dict
        ``success`` (bool) and why not (``failures``), ``settle_time`` [s] (first time after
        which the upright tolerances hold to the end; None if they never do), ``catch_time``
        [s] (first row with ``caught`` = 1, if recorded), ``max_abs_x`` [m], ``peak_tau1`` /
        ``peak_tau2`` [N.m], ``min_elbow_height`` / ``min_tip_height`` [m above the wheel
        axle; the ground is at -l1], ``peak_rates`` [rad/s] of omega1..omega3 and
        ``final_errors``.
    """
    data = np.asarray(data, float)
    col = {name: data[:, i] for i, name in enumerate(columns)}
    t = col["time"]
    t2, t3 = col["theta2"], col["theta3"]
    e2 = np.abs((t2 + math.pi) % (2 * math.pi) - math.pi)
    e3 = np.abs((t3 + math.pi) % (2 * math.pi) - math.pi)
    rates = np.abs(np.column_stack([col["omega1"], col["omega2"], col["omega3"]]))
    inside = (e2 < ANGLE_TOL) & (e3 < ANGLE_TOL) & np.all(rates < RATE_TOL, axis=1)
    outside = np.flatnonzero(~inside)
    if not len(outside):
        settle = float(t[0])
    elif outside[-1] == len(t) - 1:
        settle = None
    else:
        settle = float(t[outside[-1] + 1])
    catch = None
    if "caught" in col:
        hits = np.flatnonzero(col["caught"] > 0.5)
        catch = float(t[hits[0]]) if len(hits) else None
    elbow = l2 * np.cos(t2)
    tip = elbow + l3 * np.cos(t2 + t3)
    peak = (float(np.max(np.abs(col["tau1"]))), float(np.max(np.abs(col["tau2"]))))
    max_x = float(np.max(np.abs(col["x"])))
    failures = []
    if settle is None or settle > settle_by:
        failures.append(f"not settled by {settle_by:g} s (settle_time {settle})")
    if t[-1] < settle_by:
        failures.append(f"run ends at {t[-1]:g} s, before {settle_by:g} s")
    if max_x > X_LIMIT:
        failures.append(f"|x| reached {max_x:.3g} m > {X_LIMIT:g} m")
    for name, value, limit in zip(("tau1", "tau2"), peak, tau_max):
        if value > limit * (1 + 1e-12):
            failures.append(f"peak |{name}| {value:.4g} N.m > {limit:g} N.m")
    return {"success": not failures, "failures": failures, "settle_time": settle,
            "catch_time": catch, "max_abs_x": max_x, "peak_tau1": peak[0], "peak_tau2": peak[1],
            "min_elbow_height": float(elbow.min()), "min_tip_height": float(tip.min()),
            "ground_height": -l1,
            "peak_rates": [float(v) for v in rates.max(axis=0)],
            "final_errors": {"theta2": float(e2[-1]), "theta3": float(e3[-1]),
                             "rates": float(rates[-1].max())}}


def swingup_metrics(scenario, columns, data) -> dict:
    """The ``swing_up`` block of metrics.json: :func:`swingup_check` with the plant's lengths
    and the controller's limits, and the physics note."""
    p = scenario.plant_params()
    check = swingup_check(columns, data, _limits(scenario), p.l1, p.l2, p.l3)
    check["note"] = ("the model has no floor: heights are above the wheel axle, the ground is "
                     f"at {-p.l1:g} m; arms below it need a raised rail or a platform edge")
    return check



def swingup_figure(scenario, columns, data):
    """``swing_up.png``: the arms turning over (poses every 0.1 s up to half a second after the
    catch, the catch pose marked), the arm angles and the torques with the catch and the
    settling marked and the torque limits drawn."""
    from matplotlib.figure import Figure

    from .animate import robot_geometry

    data = np.asarray(data, float)
    c = {name: data[:, i] for i, name in enumerate(columns)}
    p = scenario.plant_params()
    limits = _limits(scenario)
    check = swingup_check(columns, data, limits, p.l1, p.l2, p.l3)
    t = c["time"]
    catch = check["catch_time"]
    g = robot_geometry(p, c["x"], c["theta1"], c["theta2"], c["theta3_abs"])
    fig = Figure(figsize=(10, 9), dpi=110, layout="constrained")
    top, middle, bottom = fig.subplots(3, 1, height_ratios=[1.4, 1, 1])
    shown_to = (catch if catch is not None else t[-1]) + 0.5
    idx = np.flatnonzero(np.isclose((t - t[0]) / 0.1, np.round((t - t[0]) / 0.1), atol=1e-6)
                         & (t <= shown_to + 1e-9))
    for n, i in enumerate(idx):
        alpha = 0.15 + 0.75 * (n + 1) / len(idx)
        cx, cy = g["centre"][0][i], g["centre"][1][i]
        ex, ey = g["elbow"][0][i], g["elbow"][1][i]
        top.plot([cx, ex], [cy, ey], color="tab:orange", alpha=alpha, linewidth=2)
        top.plot([ex, g["tip"][0][i]], [ey, g["tip"][1][i]], color="tab:green", alpha=alpha,
                 linewidth=2)
    if catch is not None:
        k = int(np.searchsorted(t, catch - 1e-9))
        top.plot([g["centre"][0][k], g["elbow"][0][k], g["tip"][0][k]],
                 [g["centre"][1][k], g["elbow"][1][k], g["tip"][1][k]], color="tab:red",
                 linewidth=3, label=f"catch, t = {catch:.3f} s")
    top.plot(g["tip"][0][t <= shown_to], g["tip"][1][t <= shown_to], color="tab:green",
             linewidth=0.6, alpha=0.6, label="second-arm tip path")
    top.axhline(0.0, color="0.3", linewidth=1.5, linestyle="--",
                label="ground (the model has no floor)")
    top.set_aspect("equal")
    top.set_xlabel("x [m]")
    top.set_ylabel("height [m]")
    top.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=8)
    top.set_title(f"{scenario.name}: the arms turning over, poses every 0.1 s to "
                  f"{shown_to:.1f} s (later darker)", fontsize=10)
    middle.plot(t, c["theta2"], color="tab:orange", label="theta2")
    middle.plot(t, c["theta3"], color="tab:green", label="theta3 (relative)")
    for k in range(-2, 3):   # the uprights (multiples of 2 pi) and the pendent angles
        middle.axhline(k * math.pi, color="0.5", linewidth=0.6,
                       linestyle="-" if k % 2 == 0 else ":")
    middle.set_ylabel("angle [rad] (upright: 0, 2 pi)")
    bottom.plot(t, c["tau1"], color="tab:purple", label="tau1")
    bottom.plot(t, c["tau2"], color="tab:red", label="tau2")
    for limit, color in zip(limits, ("tab:purple", "tab:red")):
        for sign in (-1, 1):
            bottom.axhline(sign * limit, color=color, linestyle=":", linewidth=1)
    bottom.set_ylabel("torque [N.m] (limits dotted)")
    bottom.set_xlabel("time [s]")
    for ax in (middle, bottom):
        if catch is not None:
            ax.axvline(catch, color="tab:red", linewidth=1, label="catch")
        if check["settle_time"] is not None:
            ax.axvline(check["settle_time"], color="0.3", linestyle="--", linewidth=1,
                       label="settled (0.01 rad, 0.1 rad/s)")
        ax.set_xlim(t[0], min(t[-1], max(shown_to + 3.0, (check["settle_time"] or 0) + 1.0)))
        ax.legend(loc="upper right", fontsize=8)
        ax.grid(True, alpha=0.3)
    return fig
