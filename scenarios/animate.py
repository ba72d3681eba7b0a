"""Animation and superimposed snapshots of the WAcrobot moving along the ground.

Geometry (plant convention: positive angles lean the arms towards +x, theta3 relative):
the wheel of radius l1 rolls on the ground y = 0 with its centre at (x, l1); the first arm goes
from the wheel centre to the elbow at (x + l2 sin theta2, l1 + l2 cos theta2); the second arm
from the elbow over l3 at the absolute angle theta3_abs = theta2 + theta3. A spoke turns with
the wheel angle theta1 (rolling to +x turns it clockwise).

``animation.gif`` is written with matplotlib's PillowWriter (always available: Pillow is a
dependency); ``snapshots.png`` superimposes the robot every ``snapshot_every`` seconds, older
poses fainter, like the paper's Figs. 5, 9 and 14.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["robot_geometry", "animate_scenario", "snapshot_figure", "write_animation"]


def robot_geometry(params, x, theta1, theta2, theta3_abs):
    """Points of the robot drawing (arrays of the inputs' shape).

    Returns
    -------
    dict
        ``centre`` (x, y), ``elbow`` (x, y), ``tip`` (x, y), ``spoke`` end (x, y) [m].
    """
    l1, l2, l3 = params.l1, params.l2, params.l3
    cx, cy = np.asarray(x, float), np.full_like(np.asarray(x, float), l1)
    ex, ey = cx + l2 * np.sin(theta2), cy + l2 * np.cos(theta2)
    tx, ty = ex + l3 * np.sin(theta3_abs), ey + l3 * np.cos(theta3_abs)
    sx, sy = cx + l1 * np.sin(theta1), cy + l1 * np.cos(theta1)
    return {"centre": (cx, cy), "elbow": (ex, ey), "tip": (tx, ty), "spoke": (sx, sy)}


def _columns(columns, data):
    return {name: data[:, i] for i, name in enumerate(columns)}


def _axes_limits(params, geometry):
    xs = np.concatenate([geometry[k][0].ravel() for k in ("centre", "elbow", "tip")])
    margin = params.l1 + 0.1
    reach = params.l1 + params.l2 + params.l3
    return (float(xs.min()) - margin, float(xs.max()) + margin), (-0.03, reach + 0.08)


def _new_figure(xlim, ylim, height=3.6, dpi=90):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    width = min(12.0, max(5.0, height * (xlim[1] - xlim[0]) / (ylim[1] - ylim[0]) + 0.8))
    fig = Figure(figsize=(width, height), dpi=dpi, layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    ax.set_xlim(*xlim)
    ax.set_ylim(*ylim)
    ax.set_aspect("equal")
    ax.axhline(0.0, color="0.3", linewidth=1.5)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("height [m]")
    return fig, ax


def _draw_pose(ax, params, g, i, alpha=1.0, reference=None):
    from matplotlib.patches import Circle

    cx, cy = g["centre"][0][i], g["centre"][1][i]
    artists = [ax.add_patch(Circle((cx, cy), params.l1, fill=False, color="tab:blue",
                                   linewidth=1.5, alpha=alpha))]
    artists += ax.plot([cx, g["spoke"][0][i]], [cy, g["spoke"][1][i]], color="tab:blue",
                       linewidth=1, alpha=alpha)
    artists += ax.plot([cx, g["elbow"][0][i]], [cy, g["elbow"][1][i]], color="tab:orange",
                       linewidth=3, alpha=alpha, solid_capstyle="round")
    artists += ax.plot([g["elbow"][0][i], g["tip"][0][i]], [g["elbow"][1][i], g["tip"][1][i]],
                       color="tab:green", linewidth=3, alpha=alpha, solid_capstyle="round")
    artists += ax.plot([g["elbow"][0][i]], [g["elbow"][1][i]], "o", color="k", markersize=3,
                       alpha=alpha)
    return artists


def _geometry_of(scenario, columns, data):
    c = _columns(columns, data)
    params = scenario.plant_params()
    g = robot_geometry(params, c["x"], c["theta1"], c["theta2"], c["theta3_abs"])
    return c, params, g


def snapshot_figure(scenario, columns, data, snapshot_every=1.0):
    """Superimposed snapshots of the robot (Figs. 5, 9, 14)."""
    c, params, g = _geometry_of(scenario, columns, data)
    xlim, ylim = _axes_limits(params, g)
    fig, ax = _new_figure(xlim, ylim)
    t = c["time"]
    times = np.arange(t[0], t[-1] + 1e-9, snapshot_every)
    idx = np.unique(np.searchsorted(t, times - 1e-9).clip(0, len(t) - 1))
    for n, i in enumerate(idx):
        alpha = 0.2 + 0.8 * (n + 1) / len(idx)
        _draw_pose(ax, params, g, i, alpha=alpha)
    ax.plot(g["tip"][0], g["tip"][1], color="tab:green", linewidth=0.6, alpha=0.5,
            label="second-arm tip path")
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title(f"{scenario.name}: snapshots every {snapshot_every:g} s "
                 f"(t = {t[0]:g} .. {t[-1]:g} s, later poses darker)", fontsize=10)
    return fig


def write_animation(scenario, columns, data, path, fps=10, speed=1.0):
    """Write an animated GIF of the run (``speed`` simulated seconds per wall second).

    The artists are created once and only their data change per frame, and the layout is
    fixed before the first frame: a frame then costs a few milliseconds to draw.
    """
    from matplotlib.animation import PillowWriter
    from matplotlib.patches import Circle

    c, params, g = _geometry_of(scenario, columns, data)
    xlim, ylim = _axes_limits(params, g)
    fig, ax = _new_figure(xlim, ylim, height=3.0, dpi=72)
    t = c["time"]
    frame_times = np.arange(t[0], t[-1] + 1e-9, speed / fps)
    frames = np.unique(np.searchsorted(t, frame_times - 1e-9).clip(0, len(t) - 1))
    ax.plot(c["x_ref"], np.zeros_like(t), color="0.5", linewidth=4, alpha=0.3,
            label="x_ref path")
    marker, = ax.plot([], [], "v", color="k", markersize=7, label="x_ref")
    wheel = ax.add_patch(Circle((0.0, params.l1), params.l1, fill=False, color="tab:blue",
                                linewidth=1.5))
    spoke, = ax.plot([], [], color="tab:blue", linewidth=1)
    arm1, = ax.plot([], [], color="tab:orange", linewidth=3, solid_capstyle="round",
                    label="first arm")
    arm2, = ax.plot([], [], color="tab:green", linewidth=3, solid_capstyle="round",
                    label="second arm")
    elbow, = ax.plot([], [], "o", color="k", markersize=3)
    title = ax.set_title(" ", fontsize=9)
    ax.legend(loc="upper right", fontsize=7)
    fig.canvas.draw()
    fig.set_layout_engine("none")   # freeze the constrained layout computed above

    def update(i):
        cx, cy = g["centre"][0][i], g["centre"][1][i]
        ex, ey = g["elbow"][0][i], g["elbow"][1][i]
        wheel.set_center((cx, cy))
        spoke.set_data([cx, g["spoke"][0][i]], [cy, g["spoke"][1][i]])
        arm1.set_data([cx, ex], [cy, ey])
        arm2.set_data([ex, g["tip"][0][i]], [ey, g["tip"][1][i]])
        elbow.set_data([ex], [ey])
        marker.set_data([c["x_ref"][i]], [0.02])
        title.set_text(f"{scenario.name}   t = {t[i]:5.2f} s   x = {c['x'][i]:.3f} m   "
                       f"theta2 = {c['theta2'][i]:.3f} rad   theta3_abs = "
                       f"{c['theta3_abs'][i]:.3f} rad")
        return wheel, spoke, arm1, arm2, elbow, marker, title

    # Driving the writer directly (rather than FuncAnimation.save) draws each frame once.
    writer = PillowWriter(fps=fps)
    with writer.saving(fig, str(path), dpi=fig.dpi):
        for i in frames:
            update(i)
            writer.grab_frame()
    return Path(path)


def animate_scenario(scenario, columns, data, out_dir, fps=10) -> list:
    """Write ``animation.gif`` and ``snapshots.png`` into ``out_dir``; return their paths."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    snap = out_dir / "snapshots.png"
    snapshot_figure(scenario, columns, data).savefig(snap)
    gif = write_animation(scenario, columns, data, out_dir / "animation.gif", fps=fps)
    return [gif, snap]
