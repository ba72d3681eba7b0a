"""Paper-style figures of a scenario run (matplotlib, Agg, PNG).

* ``responses.png`` -- positions and velocities of the wheels and both arms, and both torques
  (paper Figs. 3, 8, 12);
* ``tracking_errors.png`` -- position and velocity tracking errors of the wheels and arms
  (Figs. 4, 7, 13);
* ``trajectories.png`` -- desired (tracked) and calculated (manifold) references with the
  measured response, and the feed-forward torque tau2_eq with the applied tau2 (Figs. 6, 10).

The second arm is plotted as an absolute angle from the vertical, as the paper does. The
figures use :class:`matplotlib.figure.Figure` directly, so they never touch a GUI backend.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.ticker import ScalarFormatter

__all__ = ["FIGURE_NAMES", "figure_names", "scenario_figures", "responses_figure",
           "errors_figure", "trajectories_figure"]

_REF_STYLE = dict(color="0.15", linestyle="--", linewidth=1.2)
_COLORS = {"wheel": "tab:blue", "arm1": "tab:orange", "arm2": "tab:green", "tau1": "tab:purple",
           "tau2": "tab:red"}


def _figure(rows, cols, height):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, height), dpi=110, layout="constrained")
    axes = fig.subplots(rows, cols, sharex=True, squeeze=False)
    for ax in axes.flat:
        ax.grid(True, alpha=0.3)
    return fig, axes


def _columns(columns, data):
    return {name: data[:, i] for i, name in enumerate(columns)}


def _mark_end(axes, scenario):
    for ax in np.ravel(axes):
        ax.axvline(scenario.trajectory_end, color="0.6", linewidth=0.8, linestyle=":")
    for ax in np.ravel(axes)[-axes.shape[1]:]:
        ax.set_xlabel("time t [s]")


def responses_figure(scenario, columns, data):
    """Positions, velocities and torques (Figs. 3, 8, 12), each with its reference."""
    from .results import reference_rates

    c = _columns(columns, data)
    rates = reference_rates(scenario, columns, data)
    t = c["time"]
    l1 = scenario.plant_params().l1
    fig, ax = _figure(4, 2, 10)
    ax[0, 0].plot(t, c["x"], color=_COLORS["wheel"], label="x")
    ax[0, 0].plot(t, c["x_ref"], label="x_ref", **_REF_STYLE)
    ax[0, 0].set_ylabel("wheel position x [m]")
    ax[0, 1].plot(t, l1 * c["omega1"], color=_COLORS["wheel"], label="v = l1 omega1")
    ax[0, 1].plot(t, c["v_ref"], label="v_ref", **_REF_STYLE)
    ax[0, 1].set_ylabel("wheel velocity v [m/s]")
    ax[1, 0].plot(t, c["theta2"], color=_COLORS["arm1"], label="theta2")
    ax[1, 0].plot(t, c["theta2_ref"], label="theta2_ref", **_REF_STYLE)
    ax[1, 0].set_ylabel("first arm theta2 [rad]")
    ax[1, 1].plot(t, c["omega2"], color=_COLORS["arm1"], label="omega2")
    ax[1, 1].plot(t, rates["omega2_ref"], label="omega2_ref", **_REF_STYLE)
    ax[1, 1].set_ylabel("first arm omega2 [rad/s]")
    ax[2, 0].plot(t, c["theta3_abs"], color=_COLORS["arm2"], label="theta3_abs")
    ax[2, 0].plot(t, c["theta3_abs_ref"], label="theta3_abs_ref", **_REF_STYLE)
    ax[2, 0].set_ylabel("second arm theta3_abs [rad]")
    ax[2, 1].plot(t, c["omega2"] + c["omega3"], color=_COLORS["arm2"],
                  label="omega3_abs = omega2 + omega3")
    ax[2, 1].plot(t, rates["omega3_abs_ref"], label="omega3_abs_ref", **_REF_STYLE)
    ax[2, 1].set_ylabel("second arm omega3_abs [rad/s]")
    ax[3, 0].plot(t, c["tau1"], color=_COLORS["tau1"])
    ax[3, 0].set_ylabel("wheel torque tau1 [N.m]")
    ax[3, 1].plot(t, c["tau2"], color=_COLORS["tau2"])
    ax[3, 1].set_ylabel("elbow torque tau2 [N.m]")
    for a in ax.flat:
        a.yaxis.set_major_formatter(_formatter())
    for a in ax[:3].flat:
        a.legend(loc="best", fontsize=8)
    _mark_end(ax, scenario)
    fig.suptitle(f"{scenario.name}: positions, velocities and torques (second arm absolute)")
    return fig


def errors_figure(scenario, columns, data):
    """Tracking errors of positions and velocities (Figs. 4, 7, 13)."""
    from .results import error_columns

    e = error_columns(scenario, columns, data)
    t = data[:, list(columns).index("time")]
    fig, ax = _figure(3, 2, 8)
    specs = [("x - x_ref [m]", "v - v_ref [m/s]", "wheel"),
             ("theta2 error [rad]", "omega2 error [rad/s]", "arm1"),
             ("theta3_abs error [rad]", "omega3_abs error [rad/s]", "arm2")]
    for i, (pos_label, vel_label, key) in enumerate(specs):
        ax[i, 0].plot(t, e[:, 2 * i], color=_COLORS[key])
        ax[i, 0].set_ylabel(pos_label)
        ax[i, 1].plot(t, e[:, 2 * i + 1], color=_COLORS[key])
        ax[i, 1].set_ylabel(vel_label)
    for a in ax.flat:
        a.axhline(0.0, color="0.5", linewidth=0.6)
        a.yaxis.set_major_formatter(_formatter())
    _mark_end(ax, scenario)
    tracked = "first arm" if scenario.tracked_arm == 1 else "second arm (absolute)"
    fig.suptitle(f"{scenario.name}: tracking errors (tracked: wheels and {tracked})")
    return fig


def trajectories_figure(scenario, columns, data):
    """Desired and calculated trajectories with the time-varying torque (Figs. 6, 10)."""
    c = _columns(columns, data)
    t = c["time"]
    first_tracked = scenario.tracked_arm == 1
    fig, ax = _figure(4, 1, 10)
    ax = ax[:, 0]
    ax[0].plot(t, c["x"], color=_COLORS["wheel"], label="x (simulated)")
    ax[0].plot(t, c["x_ref"], label="x_ref (desired)", **_REF_STYLE)
    ax[0].set_ylabel("wheel position [m]")
    ax[1].plot(t, c["theta2"], color=_COLORS["arm1"], label="theta2 (simulated)")
    ax[1].plot(t, c["theta2_ref"], label="theta2_ref " + ("(desired)" if first_tracked
                                                         else "(calculated, eq. 18)"), **_REF_STYLE)
    ax[1].set_ylabel("first arm [rad]")
    ax[2].plot(t, c["theta3_abs"], color=_COLORS["arm2"], label="theta3_abs (simulated)")
    ax[2].plot(t, c["theta3_abs_ref"], label="theta3_abs_ref " + (
        "(calculated, eq. 14)" if first_tracked else "(desired)"), **_REF_STYLE)
    ax[2].set_ylabel("second arm, absolute [rad]")
    ax[3].plot(t, c["tau2"], color=_COLORS["tau2"], label="tau2 (applied)", alpha=0.8)
    ax[3].plot(t, c["tau2_eq"], label="tau2_eq (calculated, eq. " + ("13)" if first_tracked
                                                                       else "17)"), **_REF_STYLE)
    ax[3].set_ylabel("elbow torque [N.m]")
    for a in ax:
        a.legend(loc="best", fontsize=8)
        a.yaxis.set_major_formatter(_formatter())
    ax[-1].set_xlabel("time t [s]")
    for a in ax:
        a.axvline(scenario.trajectory_end, color="0.6", linewidth=0.8, linestyle=":")
    fig.suptitle(f"{scenario.name}: desired and calculated trajectories")
    return fig


def _formatter():
    f = PlainTickFormatter(useMathText=True)
    f.set_powerlimits((-3, 4))
    return f


_MATH_PREFIX, _MATH_SUFFIX = "$\\mathdefault{", "}$"


class PlainTickFormatter(ScalarFormatter):
    """:class:`~matplotlib.ticker.ScalarFormatter` with a mathtext offset label (x10^-3) but
    plain-text tick labels.

    With ``useMathText`` every tick label is a ``$\\mathdefault{...}$`` string: it renders in
    the same font as plain text but goes through the mathtext parser first, which was about
    half the time of saving a figure. The labels look the same without it.
    """

    def __call__(self, x, pos=None):
        label = super().__call__(x, pos)
        if label.startswith(_MATH_PREFIX) and label.endswith(_MATH_SUFFIX):
            return label[len(_MATH_PREFIX):-len(_MATH_SUFFIX)]
        return label


#: The files :func:`scenario_figures` writes, in order.
FIGURE_NAMES = ("responses.png", "tracking_errors.png", "trajectories.png")


def figure_names(columns) -> tuple:
    """The PNGs :func:`scenario_figures` writes for rows with ``columns``: :data:`FIGURE_NAMES`,
    and for a swing-up run (a ``caught`` column) also ``swing_up.png``."""
    if "caught" in columns:
        from .swingup import SWINGUP_FIGURE
        return FIGURE_NAMES + (SWINGUP_FIGURE,)
    return FIGURE_NAMES


def scenario_figures(scenario, columns, data, out_dir, progress=None) -> list:
    """Write the PNGs (:func:`figure_names`) into ``out_dir``; return their paths.

    ``progress(done, total)`` is called after each figure.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    names = figure_names(columns)
    makers = (responses_figure, errors_figure, trajectories_figure)
    if "caught" in columns:   # the swing-up mode: the arms turning over, the catch marked
        from .swingup import swingup_figure
        makers += (swingup_figure,)
    for name, make in zip(names, makers):
        fig = make(scenario, columns, data)
        path = out_dir / name
        fig.savefig(path)
        paths.append(path)
        if progress is not None:
            progress(len(paths), len(names))
    return paths
