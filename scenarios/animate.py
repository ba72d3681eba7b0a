"""Animation and superimposed snapshots of the WAcrobot moving along the ground.

Geometry (plant convention: positive angles lean the arms towards +x, theta3 relative):
the wheel of radius l1 rolls on the ground y = 0 with its centre at (x, l1); the first arm goes
from the wheel centre to the elbow at (x + l2 sin theta2, l1 + l2 cos theta2); the second arm
from the elbow over l3 at the absolute angle theta3_abs = theta2 + theta3. A spoke turns with
the wheel angle theta1 (rolling to +x turns it clockwise).

``animation.gif`` is rendered by blitting the moving parts over a static background and
written by Pillow (a dependency); ``snapshots.png`` superimposes the robot every
``snapshot_every`` seconds, older poses fainter, like the paper's Figs. 5, 9 and 14.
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
    ys = np.concatenate([geometry[k][1].ravel() for k in ("elbow", "tip")])
    margin = params.l1 + 0.1
    reach = params.l1 + params.l2 + params.l3
    # Arms that hang below the ground (a swing-up: the model has no floor) stay in view.
    bottom = min(-0.03, float(ys.min()) - 0.05)
    return (float(xs.min()) - margin, float(xs.max()) + margin), (bottom, reach + 0.08)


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


def _frame_indices(t, fps, speed):
    """Row index of each frame: one every ``speed / fps`` simulated seconds."""
    frame_times = np.arange(t[0], t[-1] + 1e-9, speed / fps)
    return np.unique(np.searchsorted(t, frame_times - 1e-9).clip(0, len(t) - 1))


def _status_text(scenario, c, i):
    phase = ""
    if "caught" in c:   # the swing-up mode: mark the catch
        phase = "    CAUGHT (upright LQR)" if c["caught"][i] > 0.5 else "    swinging up (plan)  "
    return (f"{scenario.name}    t = {c['time'][i]:5.2f} s{phase}\n"
            f"x = {c['x'][i]:6.3f} m    theta2 = {c['theta2'][i]:6.3f} rad    "
            f"theta3_abs = {c['theta3_abs'][i]:6.3f} rad")


def _pil_font(properties, size_px):
    """The FreeType font matplotlib uses for ``properties``, for Pillow at ``size_px``."""
    from matplotlib.font_manager import findfont
    from PIL import ImageFont

    return ImageFont.truetype(findfont(properties), size=max(1, round(size_px)))


def write_animation(scenario, columns, data, path, fps=10, speed=1.0, progress=None):
    """Write an animated GIF of the run (``speed`` simulated seconds per wall second).

    The static parts (axes, ground, reference path, legend) are rendered once into a
    background buffer; per frame only the robot and the status text are drawn over a copy of
    it (blitting), the Agg buffer is quantised to one palette shared by all frames and Pillow
    writes the GIF. A frame costs a few milliseconds instead of a full figure draw.

    Parameters
    ----------
    scenario : Scenario
    columns : sequence of str
        Column names of ``data``.
    data : ndarray
        Result rows (at least ``time``, ``x``, ``theta1``, ``theta2``, ``theta3_abs``,
        ``x_ref``).
    path : path-like
        The GIF to write.
    fps : float
        Frames per second of the GIF.
    speed : float
        Simulated seconds per second of the GIF.
    progress : callable, optional
        ``progress(done, total)`` after each frame.

    Returns
    -------
    pathlib.Path
    """
    from PIL import Image, ImageDraw

    c, params, g = _geometry_of(scenario, columns, data)
    xlim, ylim = _axes_limits(params, g)
    # 10-11 pt at 100 dpi: 14-15 px glyphs, readable at the GIF's own size.
    fig, ax = _new_figure(xlim, ylim, height=3.6, dpi=100)
    frames = _frame_indices(c["time"], fps, speed)
    moving = _robot_artists(ax, c, params)
    marker, wheel, spoke, arm1, arm2, elbow = moving
    text_origin, font, line_gap = _frozen_status_layout(fig, ax, _status_text(
        scenario, c, int(frames[-1])))
    canvas = fig.canvas
    background = canvas.copy_from_bbox(fig.bbox)
    size = (int(fig.bbox.width), int(fig.bbox.height))

    def render(i):
        cx, cy = g["centre"][0][i], g["centre"][1][i]
        ex, ey = g["elbow"][0][i], g["elbow"][1][i]
        wheel.set_center((cx, cy))
        spoke.set_data([cx, g["spoke"][0][i]], [cy, g["spoke"][1][i]])
        arm1.set_data([cx, ex], [cy, ey])
        arm2.set_data([ex, g["tip"][0][i]], [ey, g["tip"][1][i]])
        elbow.set_data([ex], [ey])
        marker.set_data([c["x_ref"][i]], [0.02])
        canvas.restore_region(background)
        for artist in moving:
            fig.draw_artist(artist)
        image = Image.frombuffer("RGBA", size, canvas.buffer_rgba(), "raw", "RGBA", 0,
                                 1).convert("RGB")
        ImageDraw.Draw(image).multiline_text(text_origin, _status_text(scenario, c, i),
                                             fill=(0, 0, 0), font=font, spacing=line_gap)
        return image

    return _save_gif(Path(path), frames, render, fps, progress)


def _robot_artists(ax, c, params):
    """The reference path (static) and the animated artists: x_ref marker, wheel, spoke, both
    arms and the elbow; with the legend."""
    from matplotlib.patches import Circle

    ax.plot(c["x_ref"], np.zeros_like(c["time"]), color="0.5", linewidth=4, alpha=0.3,
            label="x_ref path")
    marker, = ax.plot([], [], "v", color="k", markersize=8, label="x_ref", animated=True)
    wheel = ax.add_patch(Circle((0.0, params.l1), params.l1, fill=False, color="tab:blue",
                                linewidth=1.5, animated=True))
    spoke, = ax.plot([], [], color="tab:blue", linewidth=1, animated=True)
    arm1, = ax.plot([], [], color="tab:orange", linewidth=3, solid_capstyle="round",
                    label="first arm", animated=True)
    arm2, = ax.plot([], [], color="tab:green", linewidth=3, solid_capstyle="round",
                    label="second arm", animated=True)
    elbow, = ax.plot([], [], "o", color="k", markersize=4, animated=True)
    ax.legend(loc="upper right", fontsize=9)
    return marker, wheel, spoke, arm1, arm2, elbow


def _frozen_status_layout(fig, ax, longest_status):
    """Lay the figure out once with the longest status text in the title's place, then freeze
    it and draw the background without the animated artists (and without the title).

    The status text itself is drawn per frame by Pillow in the same font (FreeType both),
    because matplotlib's text layout would cost more than the rest of a frame. Returns where
    and in which font: ``(text origin in pixels, Pillow font, line gap)``.
    """
    font_pt = 10
    title = ax.set_title(longest_status, fontsize=font_pt, family="monospace", loc="left")
    canvas = fig.canvas
    canvas.draw()
    fig.set_layout_engine("none")
    box = title.get_window_extent()
    text_origin = (box.x0, fig.bbox.height - box.y1)
    font = _pil_font(title.get_fontproperties(), font_pt * fig.dpi / 72.0)
    line_gap = round(0.2 * font_pt * fig.dpi / 72.0)      # matplotlib's linespacing 1.2
    title.set_visible(False)
    canvas.draw()                       # the background without the animated artists
    return text_origin, font, line_gap


def _save_gif(path, frames, render, fps, progress):
    """Render every frame, quantise it to one palette and write the GIF."""
    from PIL import Image

    first = render(int(frames[0]))
    # One adaptive palette from the background plus a pose serves every frame: the colours
    # never change, only positions. No dithering: flat colours stay flat.
    palette = first.quantize(colors=255, method=Image.Quantize.MEDIANCUT)
    images = [palette]
    if progress is not None:
        progress(1, len(frames))
    for n, i in enumerate(frames[1:], start=2):
        images.append(render(int(i)).quantize(palette=palette, dither=Image.Dither.NONE))
        if progress is not None:
            progress(n, len(frames))
    images[0].save(path, save_all=True, append_images=images[1:],
                   duration=round(1000 / fps), loop=0, optimize=False)
    return path


def animate_scenario(scenario, columns, data, out_dir, fps=10, progress=None) -> list:
    """Write ``animation.gif`` and ``snapshots.png`` into ``out_dir``; return their paths.

    ``progress(done, total)`` counts the GIF's frames.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    snap = out_dir / "snapshots.png"
    snapshot_figure(scenario, columns, data).savefig(snap)
    gif = write_animation(scenario, columns, data, out_dir / "animation.gif", fps=fps,
                          progress=progress)
    return [gif, snap]
