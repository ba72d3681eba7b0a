"""``wacrobot run``: the paper's scenarios through the plant and controller FMUs.

For each scenario, in its own folder under ``--out``: ``result.csv``, ``metrics.json``,
``run.log`` (every FMU message and the start values applied), the paper-style figures, an
animated GIF and a superimposed-snapshot PNG. The FMUs are built into ``build/fmu`` first if
they are missing or older than the sources.

This module wires the scenario to the generic :class:`scenarios.engine.master.Master`: which FMU
variable connects to which, which inputs carry the references, what is recorded. The WAcrobot
knowledge stays here and in ``plant/``/``controller/``, not in the master.
"""
from __future__ import annotations

import json
import sys
import warnings
from datetime import UTC
from pathlib import Path

import numpy as np

from .dynamic import (
    output_columns,
    plan_input_columns,
    plan_metrics,
    plan_table,
    prepare,
)
from .engine.master import FMUSpec, Master, MasterError, StepLimitWarning
from .limits import OVERRIDE_FLAG, RunTooLarge
from .results import RESULT_COLUMNS, ResultWriter, _json_safe, compute_metrics, write_metrics
from .run_output import (
    EXIT_INTERRUPTED,
    InterruptFlag,
    OutputError,
    OutputLock,
    StagedFolder,
    run_rules,
    write_text_atomic,
)
from .spec import COUPLINGS, PAPER_SCENARIOS, STATE_NAMES, ScenarioError

__all__ = ["ensure_fmus", "scenario_master", "recorded_signals", "run_scenario_fmu",
           "run_and_save", "main_run",
           "PLANT", "CONTROLLER", "DEFAULT_OUT", "DEFAULT_FMU_DIR"]

PLANT, CONTROLLER = "WAcrobotPlant", "WAcrobotController"
DEFAULT_OUT = Path("results")
DEFAULT_FMU_DIR = Path("build") / "fmu"
#: Packages whose sources go into the FMUs (a newer source file triggers a rebuild).
_SOURCE_PACKAGES = ("plant", "controller", "fmu_src")
REFERENCE_INPUTS = ("x_ref", "v_ref", "arm_ref", "arm_rate_ref")

#: Result column -> "instance.variable" it is recorded from. The torques are recorded at the
#: plant's inputs: the values actually applied over each step (Jacobi delays them one step).
RECORD = {
    "x": "plant.x", **{n: f"plant.{n}" for n in STATE_NAMES},
    "theta3_abs": "plant.theta3_abs", "energy": "plant.energy",
    **{n: f"controller.{n}" for n in REFERENCE_INPUTS},
    "theta2_ref": "controller.theta2_ref", "theta3_abs_ref": "controller.theta3_abs_ref",
    "tau1": "plant.tau1", "tau2": "plant.tau2", "tau2_eq": "controller.tau2_eq",
}
CONNECTIONS = ([(f"plant.{n}", f"controller.{n}") for n in STATE_NAMES]
               + [("controller.tau1", "plant.tau1"), ("controller.tau2", "plant.tau2")])


# -- FMUs -----------------------------------------------------------------------------------------
def _newest_source_mtime() -> float:
    newest = 0.0
    for name in _SOURCE_PACKAGES:
        package = Path(__import__(name).__file__).resolve().parent
        for f in package.rglob("*.py"):
            newest = max(newest, f.stat().st_mtime)
    return newest


def ensure_fmus(fmu_dir=DEFAULT_FMU_DIR, names=(PLANT, CONTROLLER), quiet=False) -> dict:
    """Paths of the FMUs in ``fmu_dir``, (re)built first if missing or older than the sources.

    Raises
    ------
    scenarios.run_output.OutputError
        If a build is needed and ``fmu_dir`` is not a folder that can be written (bad input).
    """
    from scenarios.packaging import check_rebuildable, stale_fmus
    from scenarios.packaging.build import build_fmus

    fmu_dir = Path(fmu_dir)
    newest = _newest_source_mtime()
    stale = stale_fmus(fmu_dir, names, newest)
    if stale:
        from .run_output import prepare_output_folder
        check_rebuildable(fmu_dir, stale, "pythonfmu")   # never over a user's own FMU
        prepare_output_folder(fmu_dir)   # a file, an unwritable place: OutputError, one line
        if not quiet:
            print(f"building {', '.join(stale)} into {fmu_dir} ...", flush=True)
        build_fmus(fmu_dir, names=stale)
    missing = [n for n in names if not (fmu_dir / f"{n}.fmu").is_file()]
    if missing:
        raise FileNotFoundError(f"FMU build produced no {', '.join(missing)} in {fmu_dir}")
    return {n: fmu_dir / f"{n}.fmu" for n in names}


# -- the closed loop ------------------------------------------------------------------------------
def known_step_limit(scenario, coupling):
    """Largest stable step measured for this scenario (by content, not name) and coupling, or
    None if not known."""
    from .stability import known_stable_step

    return known_stable_step(scenario, coupling)


def result_columns(scenario) -> tuple:
    """Columns the run records: :data:`RESULT_COLUMNS`, plus the plan in the dynamic mode (and
    its gains and the ``caught`` output in the swing-up mode)."""
    return RESULT_COLUMNS + plan_input_columns(scenario) + output_columns(scenario)


def recorded_signals(scenario) -> list:
    """``(column, "instance.variable")`` of every recorded column after ``time``: what the
    master records and what the closed-loop FMU outputs (one home for both)."""
    return [(col, RECORD.get(col, f"controller.{col}")) for col in result_columns(scenario)[1:]]


def scenario_master(scenario, fmu_paths, coupling=None, step=None) -> Master:
    """The :class:`Master` of ``scenario``: controller then plant (the Gauss-Seidel order).

    In the dynamic mode the plan (:data:`PLAN_COLUMNS`) is an external input of the controller
    after the references; ``scenario`` must already start at the plan's start
    (:func:`scenarios.dynamic.prepare`).
    """
    coupling = coupling or scenario.coupling
    step = step or scenario.step
    fmus = [FMUSpec("controller", str(fmu_paths[CONTROLLER]), scenario.controller_start_values()),
            FMUSpec("plant", str(fmu_paths[PLANT]), scenario.plant_start_values())]
    external = REFERENCE_INPUTS + plan_input_columns(scenario)
    return Master(fmus, CONNECTIONS, [f"controller.{n}" for n in external],
                  recorded_signals(scenario),
                  step_size=step, start_time=scenario.start_time, stop_time=scenario.stop_time,
                  coupling=coupling, stable_step_limit=known_step_limit(scenario, coupling))


def reference_table(scenario, step=None) -> np.ndarray:
    """References at every communication point, columns as :data:`REFERENCE_INPUTS` (and, in
    the dynamic mode, the plan's :data:`PLAN_COLUMNS` after them)."""
    s = scenario.with_overrides(step=step)
    s, plan = prepare(s)
    refs = s.references(s.times())
    table = np.column_stack([np.asarray(refs[n], float) for n in REFERENCE_INPUTS])
    return table if plan is None else np.hstack([table, plan_table(s, plan)])


def run_scenario_fmu(scenario, fmu_paths, coupling=None, step=None, sink=None, progress=None,
                     chunk=1000, keep_instances=False):
    """Run ``scenario`` through the FMUs; returns the :class:`scenarios.engine.master.RunResult`.

    In the dynamic mode the run starts at the plan's start (see :func:`scenarios.dynamic.prepare`).
    ``keep_instances``: reuse reset FMU instances between runs in this process (a sweep; see
    :meth:`scenarios.engine.master.Master.run`).
    """
    s, _ = prepare(scenario.with_overrides(step=step, coupling=coupling))
    master = scenario_master(s, fmu_paths)
    return master.run(reference_table(s), progress=progress, sink=sink, chunk=chunk,
                      keep_instances=keep_instances)


# -- one scenario to its folder -----------------------------------------------------------------
class RunInterrupted(MasterError):
    """The user pressed Ctrl-C: the run stopped between two blocks of steps."""


def run_and_save(scenario, out_dir, fmu_paths, coupling=None, step=None, figures=True,
                 animation=True, show_progress=True, progress=None, interrupt=None,
                 rows_out=None) -> dict:
    """Run one scenario through the FMUs and write its folder; return the metrics dict.

    ``progress`` (a :class:`scenarios.progress.RunProgress`) reports the stages as they happen;
    without it, one is made that is silent unless ``show_progress``. The seconds of each stage
    are in ``metrics["stage_seconds"]``.

    The folder ``out_dir/<name>`` is written aside and replaces the previous one whole when the
    run ends, whatever its status (``ok``, ``failed`` or ``interrupted``; see
    :mod:`scenarios.run_output`). ``interrupt`` (an :class:`InterruptFlag`) stops the run
    between blocks of steps when set. ``rows_out`` (a dict), if given, receives the scenario
    as run and the run's ``columns`` and ``data`` (for drawing them elsewhere).
    """
    from .progress import RunProgress

    if progress is None:
        progress = RunProgress(quiet=not show_progress)
    s = scenario.with_overrides(step=step, coupling=coupling)
    original_start = s.start_time
    s, plan = prepare(s)
    staged = StagedFolder(out_dir, s.name)
    try:
        return _run_into(staged, s, plan, original_start, fmu_paths, figures, animation,
                         progress, interrupt, rows_out)
    except BaseException as exc:
        # Whatever stopped us (a second Ctrl-C, a bug), the folder says so instead of staying
        # half-written or keeping an older verdict.
        status = "interrupted" if isinstance(exc, KeyboardInterrupt) else "failed"
        stub = {"scenario": s.name, "status": status,
                "message": f"{type(exc).__name__}: {exc}"}
        try:
            previous = json.loads(staged.file("metrics.json").read_text(encoding="utf-8"))
            stub = {**previous, **stub}
        except (OSError, ValueError):
            pass
        write_metrics(staged.file("metrics.json"), stub)
        raise
    finally:
        staged.commit()


def _run_into(staged, s, plan, original_start, fmu_paths, figures, animation, progress,
              interrupt, rows_out=None):
    """The body of :func:`run_and_save`, writing into the staging folder."""
    def stopped():
        return interrupt is not None and interrupt.requested

    stage_seconds = {}
    with progress.stage("simulate", s.name, total=s.n_steps, unit="step",
                        times=stage_seconds) as stage:
        def step_progress(done):
            stage.update(done)
            if stopped() and done < s.n_steps:
                # Raised from the progress callback: the master keeps rows 0..done-1.
                raise RunInterrupted("master", "Ctrl-C", s.start_time + done * s.step,
                                     "interrupted by the user")

        with ResultWriter(staged.file("result.csv"), s, result_columns(s)) as writer, \
                warnings.catch_warnings(record=True) as w:
            warnings.simplefilter("always", StepLimitWarning)
            result = run_scenario_fmu(s, fmu_paths, sink=writer, progress=step_progress)
        for warning in w:
            print(f"warning: {s.name}: {warning.message}", file=sys.stderr)
        plan_info = None if plan is None else plan_metrics(s, plan, original_start)
        log = log_lines(s, result, plan_info)
        staged.file("run.log").write_text("\n".join(log) + "\n", encoding="utf-8")
        metrics = run_metrics(s, result, fmu_paths, plan_info)
        metrics["rows"] = writer.rows
        write_metrics(staged.file("metrics.json"), metrics)
        stage.note(f"{result.steps} steps in {result.wall_time:.2f} s of simulation "
                   f"({metrics['real_time_factor']:.1f}x real time)")
        if result.ok:
            e = metrics["tracking_error"]
            stage.note(f"max |x err| {e['x']['max']:.4g} m, max |{s.arm_name} err| "
                       f"{e[s.arm_name]['max']:.4g} rad")
    if rows_out is not None:
        rows_out.update(scenario=s, columns=result.columns, data=result.data, log=log)
    if len(result.data) > 1 and not stopped():
        if figures:
            from .figures import figure_names, scenario_figures
            with progress.stage("figures", s.name, total=len(figure_names(result.columns)),
                                unit="figure",
                                times=stage_seconds) as stage:
                paths = scenario_figures(s, result.columns, result.data, staged.path,
                                         progress=stage.update)
                metrics["figures"] = [str(staged.final_path(p)) for p in paths]
                stage.note(", ".join(p.name for p in paths))
        if animation and not stopped():
            from .animate import animate_scenario
            with progress.stage("animation", s.name, unit="frame",
                                times=stage_seconds) as stage:
                paths = animate_scenario(s, result.columns, result.data, staged.path,
                                         progress=stage.update)
                metrics["animation"] = [str(staged.final_path(p)) for p in paths]
                stage.note(", ".join(p.name for p in paths))
    metrics["stage_seconds"] = stage_seconds
    write_metrics(staged.file("metrics.json"), metrics)
    return metrics


def run_metrics(scenario, result, fmu_paths, plan_info=None) -> dict:
    """What ``metrics.json`` holds after the simulation of ``scenario`` (as run: prepared)
    gave ``result`` (a :class:`scenarios.engine.master.RunResult`); figures, animation and
    stage times are added when they are made."""
    if result.ok:
        status, message = "ok", None
    else:
        status = "interrupted" if isinstance(result.error, RunInterrupted) else "failed"
        message = (f"run {'interrupted' if status == 'interrupted' else 'stopped'} at "
                   f"t = {result.error.time:.6g} s after {result.steps} steps; result.csv "
                   f"keeps the {len(result.data)} rows produced: {result.error}")
    metrics = compute_metrics(scenario, result.columns, result.data, result.wall_time,
                              status=status, message=message, coupling=result.coupling,
                              step=result.step_size)
    metrics["rows"] = len(result.data)
    metrics["mode"] = scenario.mode
    if plan_info is not None:
        metrics["plan"] = plan_info
    if output_columns(scenario) and len(result.data):   # the swing-up: catch, settle, success
        from .swingup import swingup_metrics
        metrics["swing_up"] = swingup_metrics(scenario, result.columns, result.data)
    metrics["fmus"] = {name: str(path) for name, path in fmu_paths.items()}
    metrics["per_step_us"] = 1e6 * result.wall_time / max(result.steps, 1)
    return metrics


def log_lines(scenario, result, plan_info=None) -> list:
    """The lines of ``run.log``: the settings, the start values applied, every FMU message
    and the failure, if any."""
    lines = [f"scenario {scenario.name} ({scenario.source})",
             f"controller mode {scenario.mode}",
             f"coupling {result.coupling}, step {result.step_size:g} s, "
             f"{result.steps} steps, wall time {result.wall_time:.3f} s"]
    if plan_info is not None:
        lines.append(plan_info["note"])
        lines.append("plan: " + json.dumps({k: v for k, v in plan_info.items() if k != "note"}))
    for inst, values in result.start_values.items():
        lines.append(f"start values of {inst}: " + json.dumps(values))
    lines += [str(r) for r in result.log]
    if result.error is not None:
        lines.append(f"FAILED: {result.error}")
    return lines


# -- the command ----------------------------------------------------------------------------------
def metrics_table(rows) -> str:
    """Markdown table of the main metrics of several scenarios (``summary.md``).

    Errors are absolute, simulated minus reference; ``final`` is at the stop time;
    ``simulation [s]`` is the master's run (instantiation to shutdown, figures excluded) and
    ``x real time`` the simulated seconds per second of it.
    """
    head = ("| scenario | status | max x err [m] | max theta2 err [rad] | max theta3_abs err "
            "[rad] | final x err [m] | final tracked-arm err [rad] | peak tau1 [N.m] | "
            "peak tau2 [N.m] | simulation [s] | x real time |")
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for m in rows:
        e = m["tracking_error"]
        arm = "theta2" if m["tracked_arm"] == 1 else "theta3_abs"
        lines.append(
            f"| {m['scenario']} | {m['status']} | {e['x']['max']:.4g} | {e['theta2']['max']:.4g} "
            f"| {e['theta3_abs']['max']:.4g} | {e['x']['final']:.2e} | {e[arm]['final']:.2e} "
            f"| {m['peak_torque']['tau1']:.3g} | {m['peak_torque']['tau2']:.3g} "
            f"| {m['wall_time']:.2f} | {m['real_time_factor']:.1f} |")
    return "\n".join(lines)


def main_run(args) -> int:
    """``wacrobot run``: the options through :mod:`scenarios.api` (the checks, the FMUs, the
    folder; :func:`write_runs` the runs), then progress and printing."""
    from . import api

    if args.all and args.scenarios:
        print("wacrobot run: give scenario names or files, or --all, not both", file=sys.stderr)
        return 2
    names = list(PAPER_SCENARIOS) if args.all else list(args.scenarios)
    if not names:
        print("wacrobot run: give scenario names or files, or --all", file=sys.stderr)
        return 2
    try:
        scenarios = api.scenarios_to_run(
            names, step=args.step, coupling=args.coupling, mode=args.mode, lead=args.lead,
            allow_large_run=getattr(args, "allow_large_run", False),
            options={"step": "--step"} if args.step is not None else None)
    except (ScenarioError, RunTooLarge) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    from .progress import RunProgress

    progress = RunProgress(quiet=args.quiet, started=getattr(args, "started", None))
    native = getattr(args, "native", False)
    fmi_version = getattr(args, "fmi_version", None)
    if fmi_version is not None and not native:
        print("error: --fmi-version chooses the FMI version of the native FMUs: use it with "
              "--native (the pythonfmu FMUs are FMI 2.0 only)", file=sys.stderr)
        return 2
    try:
        # The command's FMUs are under build/ in the working folder (the API's: a user cache).
        fmu_paths = api.ensure_scenario_fmus(
            native, fmi_version, fmu_dir=args.fmu_dir or default_fmu_dir(
                native, fmi_version or 2), quiet=args.quiet)
    except api.FmuFolderError as exc:
        print(f"error: --fmu-dir: {exc}", file=sys.stderr)
        return 2
    except api.FmuBuildError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    try:
        api.check_scenario_fmus(fmu_paths, native, fmi_version)
        out, rules = api.run_folder(args.out, scenarios)
    except (ValueError, OutputError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    failed = 0

    def report(s, metrics, held):
        nonlocal failed
        if metrics["status"] == "interrupted":
            print(f"INTERRUPTED {s.name}: {metrics['message'].splitlines()[0]}",
                  file=sys.stderr)
        elif metrics["status"] != "ok":
            failed += 1
            print(f"FAILED {s.name}: {metrics['message']}", file=sys.stderr)
        else:
            progress.heading(f"  -> {out / s.name}")

    draw = not (args.no_figures and args.no_animation)
    jobs = (default_jobs() if args.jobs is None else args.jobs) if draw else 0
    try:
        batch = write_runs(scenarios, out, fmu_paths, progress, jobs=jobs,
                           figures=not args.no_figures, animation=not args.no_animation,
                           on_result=report, rules=rules)
    except OutputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("wacrobot run: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    print(batch.table)
    if batch.interrupted:
        print("wacrobot run: interrupted; later scenarios were not run", file=sys.stderr)
        return EXIT_INTERRUPTED
    return 1 if failed else 0


class RunBatch:
    """What :func:`write_runs` did: the metrics of each scenario run (``rows``), the
    ``summary.md`` table, whether Ctrl-C stopped it, and the page ``index.html``."""

    def __init__(self, rows, table, interrupted, page):
        self.rows, self.table, self.interrupted, self.page = rows, table, interrupted, page


def write_runs(scenarios, out, fmu_paths, progress, jobs=0, figures=True, animation=True,
               on_result=None, rules=None) -> RunBatch:
    """Run ``scenarios`` one by one into the prepared folder ``out``, as ``wacrobot run`` does.

    Holds ``out`` (:class:`OutputLock`, checking and marking it by ``rules``, default
    :func:`run_rules` of the scenarios' names) meanwhile; writes each scenario's folder
    (:func:`run_and_save`), then ``summary.md``, ``summary.json`` and ``index.html``.
    ``jobs`` worker processes draw the figures and animations while the next scenario
    simulates (0: drawn in this process). ``on_result(scenario, metrics, held)`` is called
    after each simulation (``held``: the scenario as run, its ``columns``, ``data`` and
    ``log`` lines). Ctrl-C stops between scenarios (``interrupted``); a second one raises
    KeyboardInterrupt.

    Raises
    ------
    OutputError
        ``out`` is held by another command or cannot be written.
    """
    from .render import Renderer

    jobs = jobs if (figures or animation) else 0
    rows = []
    rules = rules or run_rules([s.name for s in scenarios])
    with OutputLock(out, rules=rules), InterruptFlag() as interrupt, \
            Renderer(progress, jobs) as renderer:    # workers start before any FMU does
        for number, s in enumerate(scenarios, start=1):
            if interrupt.requested:
                break
            progress.heading(f"{s.name} ({number}/{len(scenarios)}): {s.description}")
            held = {}
            metrics = run_and_save(s, out, fmu_paths, figures=figures and not jobs,
                                   animation=animation and not jobs, progress=progress,
                                   interrupt=interrupt, rows_out=held)
            if (jobs and metrics["status"] != "interrupted"
                    and len(held.get("data", ())) > 1):
                folder = out / s.name
                renderer.submit(held["scenario"], held["columns"], held["data"], folder,
                                metrics, figures=figures, animation=animation,
                                write=lambda m, f=folder: write_metrics(f / "metrics.json", m))
            renderer.poll()
            rows.append(metrics)
            if on_result is not None:
                on_result(s, metrics, held)
        if not interrupt.requested:
            renderer.finish()
        interrupted = interrupt.requested
        table = metrics_table(rows)
        write_text_atomic(out / "summary.md", table + "\n")
        totals = progress.totals(f"{len(rows)} scenario{'s' if len(rows) != 1 else ''}: ")
        write_text_atomic(out / "summary.json", json.dumps(_json_safe(
            {"scenarios": rows, "interrupted": interrupted,
             "total_wall_time": totals["waited"], "stage_seconds": totals["stages"],
             "worker_stage_seconds": totals["background"], "jobs": jobs}),
            indent=2, allow_nan=False) + "\n")
        from .report import write_index
        page = write_index(out, rows, table, _run_settings(rows, fmu_paths, totals, jobs,
                                                           figures, animation))
        progress.heading(f"results page: {page}")
    return RunBatch(rows, table, interrupted, page)


def default_fmu_dir(native=False, fmi_version=2) -> Path:
    """Where ``wacrobot run`` and ``sweep`` build the FMUs without ``--fmu-dir``:
    ``build/fmu`` or, for the native ones, ``build/fmu-native`` (``build/fmu-native-fmi3``
    for FMI 3.0), in the working folder."""
    if native:
        from scenarios.packaging.native import DEFAULT_NATIVE_OUTS
        return DEFAULT_NATIVE_OUTS[fmi_version]
    return DEFAULT_FMU_DIR


def default_jobs() -> int:
    """Drawing workers when ``--jobs`` is not given: one per core, at most two.

    Measured on 2 idle cores (docs/performance.md): ``run --all`` took 14.0 s with two workers
    and 21.3 s drawing in-process; on cores that other work keeps busy the workers slow the
    simulations instead, hence ``--jobs 0``.
    """
    import os
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return max(1, min(2, cores or 1))


def _run_settings(rows, fmu_paths, totals, jobs, figures, animation) -> dict:
    """What the results page states about the run (label -> text)."""
    import platform
    from datetime import datetime

    from .cli import package_version

    def distinct(key, fmt=str):
        return ", ".join(sorted({fmt(m[key]) for m in rows if m.get(key) is not None})) or "-"

    stages = ", ".join(f"{'simulation' if k == 'simulate' else k} {v:.1f} s"
                       for k, v in totals["stages"].items())
    return {
        "scenarios": ", ".join(m["scenario"] for m in rows),
        "coupling": distinct("coupling"),
        "communication step [s]": distinct("step", lambda v: f"{v:g}"),
        "simulated time per scenario [s]": distinct("simulated_time", lambda v: f"{v:g}"),
        "figures": "yes" if figures else "no",
        "animations": "yes" if animation else "no",
        "FMUs": ", ".join(str(p) for p in fmu_paths.values()),
        "waited [s]": f"{totals['waited']:.1f} ({stages}; other {totals['other']:.1f} s)",
        "drawn by": (f"{jobs} worker processes, while the next scenario simulated ("
                     + ", ".join(f"{k} {v:.1f} s" for k, v in totals["background"].items())
                     + ")") if jobs else "this process, after each simulation",
        "finished (UTC)": datetime.now(UTC).strftime("%Y-%m-%d %H:%M:%S"),
        "software": f"wacrobot {package_version()}, Python {platform.python_version()}, "
                    f"{platform.system()} {platform.machine()}",
    }


def _non_negative_int(text):
    import argparse

    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {value}")
    from .limits import check_process_count
    try:
        return check_process_count("--jobs", value)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def register(subparsers):
    from .cli import add_mode_options

    p = subparsers.add_parser(
        "run", help="run scenarios through the plant and controller FMUs",
        description="Run scenarios (shipped names or .toml files) through the FMUs; write "
                    "result.csv, metrics.json, run.log, figures and an animation per scenario, "
                    "and summary.md, summary.json and the page index.html over all of them.")
    p.add_argument("scenarios", nargs="*", metavar="SCENARIO",
                   help=f"scenario name ({', '.join(PAPER_SCENARIOS)}) or path to a .toml file")
    p.add_argument("--all", action="store_true", help="run every paper scenario")
    p.add_argument("--out", default=str(DEFAULT_OUT), help="output folder (default: %(default)s)")
    p.add_argument("--step", type=float, default=None,
                   help="communication step [s] (default: the scenario's, 1 ms)")
    p.add_argument("--coupling", choices=COUPLINGS, default=None,
                   help="coupling scheme (default: the scenario's, gauss-seidel)")
    add_mode_options(p)
    p.add_argument("--fmu-dir", default=None,
                   help=f"where the FMUs are (built there if missing or stale; default: "
                        f"{DEFAULT_FMU_DIR}, or build/fmu-native with --native, "
                        "build/fmu-native-fmi3 with --native --fmi-version 3)")
    p.add_argument("--native", action="store_true",
                   help="use the native C FMUs (wacrobot build --native) instead of pythonfmu's")
    p.add_argument("--fmi-version", type=int, choices=(2, 3), default=None,
                   help="with --native: the FMI version of the native FMUs (default 2; 3 uses "
                        "build/fmu-native-fmi3, built there if missing or stale)")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.add_argument("--no-animation", action="store_true", help="skip the GIF and snapshot PNG")
    p.add_argument("--jobs", type=_non_negative_int, default=None, metavar="N",
                   help="worker processes drawing figures and animations while the next "
                        "scenario simulates (default: one per core, at most 2; 0 draws in this "
                        "process after each simulation, faster on a machine whose cores are "
                        "busy; see docs/performance.md)")
    p.add_argument("--quiet", action="store_true",
                   help="no stage lines, bars or totals (only the summary table and errors)")
    p.add_argument(OVERRIDE_FLAG, dest="allow_large_run", action="store_true",
                   help="run scenarios above the size limit of 1e6 steps (docs/scenarios.md)")
    p.set_defaults(func=main_run)
