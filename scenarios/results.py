"""Scenario results: ``result.csv`` (FMI cross-check format) and ``metrics.json``.

``result.csv`` has one header line of quoted names and one row per communication point, as
``fmpy.util.read_csv`` reads it. The columns are named after the FMU variables they come from
(:data:`RESULT_COLUMNS`), followed by the tracking errors (:data:`ERROR_COLUMNS`):

=====================  ======  ============================================================
column                 unit    meaning
=====================  ======  ============================================================
``x_error``            m       x - x_ref (wheel-centre position)
``v_error``            m/s     l1 omega1 - v_ref (wheel-centre velocity)
``theta2_error``       rad     theta2 - theta2_ref (first arm; tracked or calculated)
``omega2_error``       rad/s   omega2 - omega2_ref
``theta3_abs_error``   rad     theta3_abs - theta3_abs_ref (second arm, absolute)
``omega3_abs_error``   rad/s   (omega2 + omega3) - omega3_abs_ref
=====================  ======  ============================================================

The reference rates of the arms come from the controller's manifold reference
(:class:`controller.ManifoldReference`) evaluated on the recorded reference inputs
(:func:`reference_rates`); in the dynamic mode the rows also hold the plan (``theta1_plan ..
omega3_plan``, ``tau1_ff``, ``tau2_ff``) and the references are the plan's. ``time`` is written
from the integer step index (t_k = t0 + k h in decimal, e.g. ``0.003``); every other value with
17 significant digits, so that the doubles round-trip exactly. The unit of every column is in
``metrics.json`` (``column_units``).

The CSV is written as the run goes (:class:`ResultWriter` is the master's sink), so a failed run
keeps every row it produced; the failure itself is stated in ``metrics.json`` (``"status":
"failed"`` with the message), because the cross-check format has no room for comments.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from controller.swingup import GAIN_COLUMNS, GAIN_UNITS

from .csvtext import decimal_times, format_rows, format_rows_bytes, time_grid

__all__ = ["RESULT_COLUMNS", "ERROR_COLUMNS", "UNITS", "ResultWriter", "reference_rates",
           "error_columns", "time_texts", "compute_metrics", "write_metrics", "read_result",
           "result_array"]

#: Columns recorded from the FMUs (and by the in-process loop), in file order.
RESULT_COLUMNS = ("time", "x", "theta1", "theta2", "theta3", "omega1", "omega2", "omega3",
                  "theta3_abs", "energy", "x_ref", "v_ref", "arm_ref", "arm_rate_ref",
                  "theta2_ref", "theta3_abs_ref", "tau1", "tau2", "tau2_eq")
ERROR_COLUMNS = ("x_error", "v_error", "theta2_error", "omega2_error", "theta3_abs_error",
                 "omega3_abs_error")
UNITS = {"time": "s", "x": "m", "theta1": "rad", "theta2": "rad", "theta3": "rad",
         "omega1": "rad/s", "omega2": "rad/s", "omega3": "rad/s", "theta3_abs": "rad",
         "energy": "J", "x_ref": "m", "v_ref": "m/s", "arm_ref": "rad", "arm_rate_ref": "rad/s",
         "theta2_ref": "rad", "theta3_abs_ref": "rad", "tau1": "N.m", "tau2": "N.m",
         "tau2_eq": "N.m", "theta1_plan": "rad", "theta2_plan": "rad", "theta3_plan": "rad",
         "omega1_plan": "rad/s", "omega2_plan": "rad/s", "omega3_plan": "rad/s",
         "tau1_ff": "N.m", "tau2_ff": "N.m", "x_error": "m", "v_error": "m/s",
         "theta2_error": "rad", "omega2_error": "rad/s", "theta3_abs_error": "rad",
         "omega3_abs_error": "rad/s", "caught": "1", **dict(zip(GAIN_COLUMNS, GAIN_UNITS))}


def reference_rates(scenario, columns, data) -> dict:
    """Reference rates of the arms at every row: ``omega2_ref`` and ``omega3_abs_ref`` [rad/s].

    They come from the controller's manifold reference (:class:`controller.ManifoldReference`)
    evaluated on the recorded reference inputs, as the controller computes them; in the dynamic
    mode they are the plan's rates.
    """
    from controller import ManifoldReference

    col = {name: data[:, i] for i, name in enumerate(columns)}
    if "omega2_plan" in col:   # dynamic mode: the references are the plan's
        omega2_ref = col["omega2_plan"]
        return {"omega2_ref": omega2_ref, "omega3_abs_ref": omega2_ref + col["omega3_plan"]}
    reference = ManifoldReference(scenario.design_params(), scenario.tracked_arm)
    ref = reference.ref(col["x_ref"], col["v_ref"], col["arm_ref"], col["arm_rate_ref"])
    omega2_ref = np.asarray(ref.state[4], float)
    return {"omega2_ref": omega2_ref,
            "omega3_abs_ref": omega2_ref + np.asarray(ref.state[5], float)}


def error_columns(scenario, columns, data) -> np.ndarray:
    """Tracking errors (:data:`ERROR_COLUMNS`) for rows ``data`` with ``columns``."""
    col = {name: data[:, i] for i, name in enumerate(columns)}
    rates = reference_rates(scenario, columns, data)
    l1 = scenario.plant_params().l1
    return np.column_stack([
        col["x"] - col["x_ref"],
        l1 * col["omega1"] - col["v_ref"],
        col["theta2"] - col["theta2_ref"],
        col["omega2"] - rates["omega2_ref"],
        col["theta3_abs"] - col["theta3_abs_ref"],
        col["omega2"] + col["omega3"] - rates["omega3_abs_ref"],
    ])


def time_texts(start, step, first, count) -> list:
    """``time`` as written in ``result.csv`` for rows ``first .. first + count - 1``.

    Row k is at t_k = start + k step, formatted from the integer k in decimal arithmetic on the
    step as written (``repr``), so that the file says ``0.003``, never
    ``0.0030000000000000001``: exact, and the shortest such text
    (:func:`scenarios.csvtext.decimal_times`).
    """
    return decimal_times(start, step, first, count)


class ResultWriter:
    """Writes ``result.csv`` block by block (the master's ``sink``), flushing every block.

    Each block is formatted at once, not row by row: the bytes of ``numpy.savetxt(fmt="%.17g")``
    with the exact time texts, written in C where a compiler exists
    (:func:`scenarios.csvtext.format_rows_bytes`), else by :func:`scenarios.csvtext.format_rows`
    (each value formatted once per run of equal values in its column).

    Parameters
    ----------
    path : path-like
    scenario : Scenario
        For the error columns.
    columns : sequence of str
        Names of the columns of the rows passed to :meth:`write` (:data:`RESULT_COLUMNS`).
    """

    def __init__(self, path, scenario, columns=RESULT_COLUMNS):
        self.path = Path(path)
        self.scenario = scenario
        self.columns = list(columns)
        self.rows = 0
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, "wb")
        names = self.columns + list(ERROR_COLUMNS)
        self._file.write((",".join(f'"{n}"' for n in names) + "\n").encode("ascii"))
        self._grid = time_grid(scenario.start_time, scenario.step)
        self._file.flush()
        self._previous = None       # the last block's last row, for format_rows

    def write(self, rows):
        rows = np.asarray(rows, float)
        if rows.size == 0:
            return
        full = np.hstack([rows, error_columns(self.scenario, self.columns, rows)])
        grid, n = self._grid, len(rows)
        if grid.fits_c(self.rows, n):
            times = None
            grid_values = grid.values(self.rows, n)      # float(text) of each time text
        else:
            times = time_texts(self.scenario.start_time, self.scenario.step, self.rows, n)
            grid_values = np.array(times, float)
        on_grid = self.columns[0] == "time" and np.allclose(
            grid_values, rows[:, 0], rtol=0.0, atol=1e-9 * self.scenario.step)
        # 17 significant digits: the CSV round-trips the doubles exactly. Off the regular grid
        # of communication points the time column is written as it is.
        text = None
        if not on_grid:
            text = format_rows_bytes(full)
        elif times is None:
            text = format_rows_bytes(full[:, 1:], grid, self.rows)
        if text is not None:
            self._previous = None      # format_rows's state is stale after a block in C
        elif not on_grid:
            text, self._previous = format_rows(full, previous=self._previous)
        else:
            if times is None:
                times = time_texts(self.scenario.start_time, self.scenario.step, self.rows, n)
            text, self._previous = format_rows(full[:, 1:], first=times,
                                               previous=self._previous)
        if isinstance(text, str):
            text = text.encode("ascii")
        self._file.write(text)
        self._file.flush()
        self.rows += len(rows)

    def close(self):
        if not self._file.closed:
            self._file.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def result_array(scenario, columns, rows) -> np.ndarray:
    """The rows of a run as ``result.csv`` holds them, as a numpy structured array.

    Parameters
    ----------
    scenario : Scenario
        The scenario as run (for the error columns and the time grid).
    columns : sequence of str
        Names of the columns of ``rows`` (``time`` first, as the master records them).
    rows : array_like, shape (n, len(columns))

    Returns
    -------
    numpy.ndarray
        One float64 field per ``result.csv`` column, in file order (``columns``, then
        :data:`ERROR_COLUMNS`); the values are those the file holds: the errors computed as
        :class:`ResultWriter` computes them, and ``time`` the decimal t_k it writes (on the grid
        of communication points; a row off the grid keeps its recorded time).
    """
    rows = np.asarray(rows, float).reshape(-1, len(columns))
    full = np.hstack([rows, error_columns(scenario, columns, rows)]) if len(rows) else \
        np.zeros((0, len(columns) + len(ERROR_COLUMNS)))
    names = list(columns) + list(ERROR_COLUMNS)
    if len(rows) and names[0] == "time":
        times = np.array(time_texts(scenario.start_time, scenario.step, 0, len(rows)), float)
        if np.allclose(times, rows[:, 0], rtol=0.0, atol=1e-9 * scenario.step):
            full[:, 0] = times
    out = np.empty(len(full), dtype=[(n, np.float64) for n in names])
    for i, name in enumerate(names):
        out[name] = full[:, i]
    return out


def read_result(path):
    """``result.csv`` as a numpy structured array (via ``fmpy.util.read_csv``)."""
    from fmpy.util import read_csv

    return read_csv(str(path))


def _rms(v):
    return float(np.sqrt(np.mean(np.square(v)))) if len(v) else math.nan


def _settling_time(t, e, end, half_step):
    """Seconds after ``end`` until ``e`` stays <= 2 % of ``max(e)`` (NaN if it never does)."""
    if not len(e) or t[-1] <= end + half_step:
        return math.nan
    band = 0.02 * float(e.max())
    outside = np.flatnonzero((e > band) & (t > end - half_step))
    if not len(outside):
        return 0.0
    last = outside[-1]
    if last == len(e) - 1:
        return math.nan
    return max(float(t[last + 1] - end), 0.0)


def compute_metrics(scenario, columns, data, wall_time, status="ok", message=None,
                    coupling=None, step=None, engine="fmu") -> dict:
    """The ``metrics.json`` content for rows ``data`` (base columns) of ``scenario``.

    For every tracked quantity (wheel position and velocity, both arm angles and rates):
    ``max`` and ``rms`` of |error| over the run, ``final`` = |error| at the last row, and
    ``max_strictly_after_end`` = max |error| over the rows strictly after the trajectories end
    (t > trajectory_end: the instant they end, often the peak, is excluded) and
    ``settling_time_after_end`` = seconds from the trajectory end until |error| stays within 2 %
    of its run maximum (0 if it already is at the end; null if it never settles).
    Also the peak torques, the wall time, the real-time factor (simulated seconds per
    wall-clock second; > 1 is faster than real time) and ``column_units``: the unit of every
    ``result.csv`` column, in file order.
    """
    data = np.asarray(data, float)
    col = {name: data[:, i] for i, name in enumerate(columns)}
    errors = error_columns(scenario, columns, data) if len(data) else np.zeros((0, 6))
    t = col["time"] if len(data) else np.zeros(0)
    half_step = 0.5 * (step or scenario.step)
    after = t > scenario.trajectory_end + half_step
    tracking = {}
    for j, name in enumerate(ERROR_COLUMNS):
        e = np.abs(errors[:, j])
        tracking[name[:-6]] = {
            "unit": UNITS[name],
            "max": float(e.max()) if len(e) else math.nan,
            "rms": _rms(e),
            "final": float(e[-1]) if len(e) else math.nan,
            "max_strictly_after_end": float(e[after].max()) if after.any() else math.nan,
            "settling_time_after_end": _settling_time(t, e, scenario.trajectory_end, half_step),
        }
    simulated = float(t[-1] - t[0]) if len(t) > 1 else 0.0
    metrics = {
        "scenario": scenario.name,
        "description": scenario.description,
        "status": status,
        "message": message,
        "engine": engine,
        "coupling": coupling or scenario.coupling,
        "step": step or scenario.step,
        "tracked_arm": scenario.tracked_arm,
        "tracked": ["x", scenario.arm_name],
        "rows": int(len(data)),
        "simulated_time": simulated,
        "trajectory_end": scenario.trajectory_end,
        "tracking_error": tracking,
        "peak_torque": {
            "tau1": float(np.abs(col["tau1"]).max()) if len(data) else math.nan,
            "tau2": float(np.abs(col["tau2"]).max()) if len(data) else math.nan,
            "unit": "N.m",
        },
        "wall_time": float(wall_time),
        "real_time_factor": simulated / wall_time if wall_time > 0 else math.nan,
        "column_units": {name: UNITS[name] for name in (*columns, *ERROR_COLUMNS)},
    }
    return metrics


def write_metrics(path, metrics):
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(_json_safe(metrics), indent=2, allow_nan=False) + "\n",
                    encoding="utf-8")


def _json_safe(value):
    """NaN and infinities are not JSON: they become null."""
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    return value
