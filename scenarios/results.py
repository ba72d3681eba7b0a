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
(:class:`controller.ManifoldReference`) evaluated on the recorded reference inputs; in the
dynamic mode the rows also hold the plan (``theta1_plan .. omega3_plan``, ``tau1_ff``,
``tau2_ff``) and the references are the plan's.

The CSV is written as the run goes (:class:`ResultWriter` is the master's sink), so a failed run
keeps every row it produced; the failure itself is stated in ``metrics.json`` (``"status":
"failed"`` with the message), because the cross-check format has no room for comments.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

__all__ = ["RESULT_COLUMNS", "ERROR_COLUMNS", "ResultWriter", "error_columns", "compute_metrics",
           "write_metrics", "read_result"]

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
         "tau1_ff": "N.m", "tau2_ff": "N.m", "x_error": "m", "v_error": "m/s", "theta2_error": "rad",
         "omega2_error": "rad/s", "theta3_abs_error": "rad", "omega3_abs_error": "rad/s"}


def error_columns(scenario, columns, data) -> np.ndarray:
    """Tracking errors (:data:`ERROR_COLUMNS`) for rows ``data`` with ``columns``."""
    from controller import ManifoldReference

    col = {name: data[:, i] for i, name in enumerate(columns)}
    reference = ManifoldReference(scenario.design_params(), scenario.tracked_arm)
    if "omega2_plan" in col:   # dynamic mode: the references are the plan's
        omega2_ref = col["omega2_plan"]
        omega3_abs_ref = omega2_ref + col["omega3_plan"]
    else:
        ref = reference.ref(col["x_ref"], col["v_ref"], col["arm_ref"], col["arm_rate_ref"])
        omega2_ref = np.asarray(ref.state[4], float)
        omega3_abs_ref = omega2_ref + np.asarray(ref.state[5], float)
    l1 = scenario.plant_params().l1
    return np.column_stack([
        col["x"] - col["x_ref"],
        l1 * col["omega1"] - col["v_ref"],
        col["theta2"] - col["theta2_ref"],
        col["omega2"] - omega2_ref,
        col["theta3_abs"] - col["theta3_abs_ref"],
        col["omega2"] + col["omega3"] - omega3_abs_ref,
    ])


class ResultWriter:
    """Writes ``result.csv`` block by block (the master's ``sink``), flushing every block.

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
        self._file = open(self.path, "w", encoding="ascii", newline="\n")
        names = self.columns + list(ERROR_COLUMNS)
        self._file.write(",".join(f'"{n}"' for n in names) + "\n")
        self._file.flush()

    def write(self, rows):
        rows = np.asarray(rows, float)
        if rows.size == 0:
            return
        full = np.hstack([rows, error_columns(self.scenario, self.columns, rows)])
        # repr precision: the CSV round-trips the doubles exactly.
        np.savetxt(self._file, full, delimiter=",", fmt="%.17g")
        self._file.flush()
        self.rows += len(rows)

    def close(self):
        if not self._file.closed:
            self._file.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def read_result(path):
    """``result.csv`` as a numpy structured array (via ``fmpy.util.read_csv``)."""
    from fmpy.util import read_csv

    return read_csv(str(path))


def _rms(v):
    return float(np.sqrt(np.mean(np.square(v)))) if len(v) else math.nan


def compute_metrics(scenario, columns, data, wall_time, status="ok", message=None,
                    coupling=None, step=None, engine="fmu") -> dict:
    """The ``metrics.json`` content for rows ``data`` (base columns) of ``scenario``.

    For every tracked quantity (wheel position and velocity, both arm angles and rates):
    ``max`` and ``rms`` of |error| over the run, ``final`` = |error| at the last row, and
    ``max_after_end`` = max |error| once every reference is constant (t >= trajectory end).
    Also the peak torques, the wall time and the real-time factor (simulated seconds per
    wall-clock second; > 1 is faster than real time).
    """
    data = np.asarray(data, float)
    col = {name: data[:, i] for i, name in enumerate(columns)}
    errors = error_columns(scenario, columns, data) if len(data) else np.zeros((0, 6))
    t = col["time"] if len(data) else np.zeros(0)
    after = t >= scenario.trajectory_end - 1e-12
    tracking = {}
    for j, name in enumerate(ERROR_COLUMNS):
        e = np.abs(errors[:, j])
        tracking[name[:-6]] = {
            "unit": UNITS[name],
            "max": float(e.max()) if len(e) else math.nan,
            "rms": _rms(e),
            "final": float(e[-1]) if len(e) else math.nan,
            "max_after_end": float(e[after].max()) if after.any() else math.nan,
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
