"""One sweep run -> one row; what a Dask worker holds (the FMUs, received as bytes).

A run's status is one of :data:`STATUSES`:

``ok``
    the run reached its stop time and no arm left +-``fall_angle`` (metrics over the whole run);
``diverged``
    the state became non-finite (the plant FMU refuses such a step with a log message; the
    in-process loop stops) or an arm (theta2 or theta3_abs) left +-``fall_angle``: the robot
    fell (metrics over the rows produced);
``infeasible``
    the scenario rejects the sample's values (e.g. a normal draw giving a negative mass, or a
    trajectory leaving the equilibrium manifold of the drawn plant): nothing ran;
``fmu-error``
    any other failure of a run (an FMU returned error/fatal, a Python exception): the message
    says what;
``missed``
    a swing-up run (``[controller] mode = "swing-up"``) that ran to its stop time but missed the
    swing-up criterion (:func:`scenarios.swingup.swingup_check`; the message says how). A
    swing-up starts hanging, so it has no ``fall_angle`` check;
``worker-lost``
    the worker process died during the run twice (set by the driver, never here);
``timed-out``
    the run did not finish within its time bound (a hung FMU or deadlock; set by the driver,
    which restarts its worker: :func:`scenarios.sweep.driver.run_time_bound`).
"""
from __future__ import annotations

import hashlib
import math
import os
import traceback
from pathlib import Path

import numpy as np

from .spec import SWINGUP_METRICS, metrics_for

__all__ = ["STATUSES", "run_sample", "FmuBytesPlugin", "use_fmus", "metrics_row", "exit_soon"]

STATUSES = ("ok", "diverged", "infeasible", "fmu-error", "missed", "worker-lost", "timed-out")

#: FMU name -> path of the FMU file this process runs (set by the plugin or :func:`use_fmus`).
_FMU_PATHS: dict = {}


def use_fmus(paths: dict):
    """Run the FMU engine with these FMU files in this process (the serial path, no Dask)."""
    _FMU_PATHS.clear()
    _FMU_PATHS.update({name: str(p) for name, p in paths.items()})


try:
    from distributed.diagnostics.plugin import WorkerPlugin as _WorkerPlugin
except ImportError:      # dask is a runtime dependency; keep the serial path importable anyway
    _WorkerPlugin = object


class FmuBytesPlugin(_WorkerPlugin):
    """Ships the FMU files as bytes to every worker, also to workers that join or restart.

    ``setup`` writes each FMU once into the worker's local directory (no shared file system is
    assumed); the master's :func:`scenarios.engine.master.load_fmu` then extracts each FMU once
    per worker process and reuses the extraction for every run.

    Parameters
    ----------
    fmus : dict
        FMU name (``WAcrobotPlant``, ...) -> the bytes of the ``.fmu`` file.
    """

    def __init__(self, fmus: dict):
        self.fmus = dict(fmus)
        digest = hashlib.sha256(b"".join(self.fmus[k] for k in sorted(self.fmus))).hexdigest()
        self.digest = digest[:16]
        self.name = f"wacrobot-fmus-{self.digest}"

    def setup(self, worker):
        folder = Path(worker.local_directory) / self.name
        folder.mkdir(parents=True, exist_ok=True)
        paths = {}
        for name, data in self.fmus.items():
            path = folder / f"{name}.fmu"
            if not path.is_file() or path.stat().st_size != len(data):
                tmp = path.with_suffix(f".tmp{os.getpid()}")
                tmp.write_bytes(data)
                os.replace(tmp, path)
            paths[name] = path
        use_fmus(paths)


def metrics_row(scenario, columns, data) -> dict:
    """The seven metric columns of ``samples.csv`` for rows ``data`` of a run."""
    from ..results import compute_metrics

    m = compute_metrics(scenario, columns, data, wall_time=0.0)
    e = m["tracking_error"]
    return {"max_x_error": e["x"]["max"], "max_theta2_error": e["theta2"]["max"],
            "max_theta3_abs_error": e["theta3_abs"]["max"], "final_x_error": e["x"]["final"],
            "final_arm_error": e[scenario.arm_name]["final"],
            "peak_tau1": m["peak_torque"]["tau1"], "peak_tau2": m["peak_torque"]["tau2"]}


def swingup_row(scenario, columns, data) -> dict:
    """The swing-up columns (:data:`SWINGUP_METRICS`) of a run and why it missed, if it did."""
    from ..swingup import swingup_metrics

    m = swingup_metrics(scenario, columns, data)
    nan = math.nan
    return {"catch_time": nan if m["catch_time"] is None else m["catch_time"],
            "settle_time": nan if m["settle_time"] is None else m["settle_time"],
            "swing_up_success": 1.0 if m["success"] else 0.0, "failures": m["failures"]}


def _fell(columns, data, limit) -> bool:
    if not len(data):
        return False
    theta2 = data[:, columns.index("theta2")]
    theta3_abs = data[:, columns.index("theta3_abs")]
    return bool(np.max(np.abs(theta2)) > limit or np.max(np.abs(theta3_abs)) > limit)


def run_sample(task: dict) -> dict:
    """Run one sample and return its row; never raises (a failure is a status).

    BLAS runs single-threaded during the whole run, wherever it runs (a Dask worker's nanny sets
    ``OPENBLAS_NUM_THREADS=1``; a plain process may not): one thread per run is the sweep's
    parallelism. The controller design limits itself anyway (:mod:`controller.blas`, whose
    limit this is: one mechanism, re-entrant).

    Parameters
    ----------
    task : dict
        ``sample`` (id), ``values`` (dotted key -> value), ``scenario_data`` (the sweep's
        scenario table), ``scenario_name``, ``source``, ``engine`` (``fmu`` | ``inprocess``),
        ``fall_angle`` [rad].
    """
    from controller.blas import single_blas_thread

    with single_blas_thread():
        return _run_sample(task)


def _run_sample(task: dict) -> dict:
    from ..spec import ScenarioError, scenario_from_dict
    from .spec import apply_values

    row = {"sample": task["sample"], **task["values"],
           **{m: math.nan for m in metrics_for(task["scenario_data"])}, "message": ""}
    try:
        scenario = scenario_from_dict(apply_values(task["scenario_data"], task["values"]),
                                      source=f"{task['source']} sample {task['sample']}",
                                      default_name=task["scenario_name"])
    except ScenarioError as exc:
        return {**row, "status": "infeasible", "message": f"{exc.key}: {exc.reason}"}
    try:
        if task["engine"] == "inprocess":
            columns, data, message, diverged = _run_inprocess(scenario, task["fall_angle"])
        else:
            columns, data, message, diverged = _run_fmu(scenario)
        swing = scenario.mode == "swing-up"   # starts hanging: no fall check, its own verdict
        if message is None and not swing and _fell(columns, data, task["fall_angle"]):
            message, diverged = f"an arm left +-{task['fall_angle']:.4g} rad", True
        status = "ok" if message is None else ("diverged" if diverged else "fmu-error")
        if len(data):
            row.update(metrics_row(scenario, columns, data))
        if swing and len(data):
            verdict = swingup_row(scenario, columns, data)
            row.update({k: verdict[k] for k in SWINGUP_METRICS})
            if status == "ok" and not verdict["swing_up_success"]:
                status, message = "missed", "; ".join(verdict["failures"])
        return {**row, "status": status, "message": message or ""}
    except Exception as exc:       # a row with the reason, never a lost row
        where = traceback.extract_tb(exc.__traceback__)[-1]
        return {**row, "status": "fmu-error",
                "message": f"{type(exc).__name__}: {exc} ({Path(where.filename).name}:"
                           f"{where.lineno})"}


def _run_fmu(scenario):
    import warnings

    from ..engine.master import NonFiniteOutputError
    from ..runner import run_scenario_fmu

    if not _FMU_PATHS:
        raise RuntimeError("no FMUs on this worker (FmuBytesPlugin not registered)")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")        # step-limit warnings: the sweep measures that
        # The worker keeps its FMU instances between runs (reset, not re-instantiated).
        result = run_scenario_fmu(scenario, _FMU_PATHS, keep_instances=True)
    if result.error is None:
        return result.columns, result.data, None, False
    text = str(result.error)
    diverged = isinstance(result.error, NonFiniteOutputError) or "non-finite" in text
    first_line = text.splitlines()[0]
    detail = [m.message.splitlines()[0] for m in result.error.messages][:1]
    return result.columns, result.data, "; ".join([first_line] + detail), diverged


def _run_inprocess(scenario, fall_angle):
    from ..inprocess import run_inprocess

    # A swing-up starts hanging: no fall limit (its verdict is swingup_check's).
    limit = None if scenario.mode == "swing-up" else fall_angle
    result = run_inprocess(scenario, divergence_limit=limit)
    return result.columns, result.data, result.error, result.error is not None


def dask_setup(worker):
    """Dask preload hook of the local cluster's workers: ignore SIGINT.

    A SIGINT sent to the whole process group (Ctrl-C in a terminal, ``kill -INT -PGID`` of a
    sweep started in the background) reached every worker: each printed a KeyboardInterrupt
    traceback and died, and in the background (where the driver ignores SIGINT) the lost
    workers were not replaced and the driver waited forever. Only the driver decides: with a
    real Ctrl-C it stops the sweep (exit 130) and closes the cluster, which ends the workers;
    started with SIGINT ignored it goes on, and so do they.
    """
    import signal
    import threading

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)


def exit_soon(delay=0.2) -> int:
    """On a worker: end this process ``delay`` s from now, once the reply to the driver is
    sent, and return its process id (the driver ends a worker whose run hung: a nanny then
    starts a new one, as after a crash)."""
    import threading

    threading.Timer(delay, os._exit, args=(1,)).start()
    return os.getpid()
