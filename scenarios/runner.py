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
from pathlib import Path

import numpy as np

from .engine.master import FMUSpec, Master, StepLimitWarning
from .results import RESULT_COLUMNS, ResultWriter, compute_metrics, write_metrics
from .dynamic import PLAN_COLUMNS, plan_metrics, plan_table, prepare
from .spec import COUPLINGS, MODES, PAPER_SCENARIOS, STATE_NAMES, ScenarioError, load_scenario

__all__ = ["ensure_fmus", "scenario_master", "run_scenario_fmu", "run_and_save", "main_run",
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
    """Paths of the FMUs in ``fmu_dir``, (re)built first if missing or older than the sources."""
    from scenarios.packaging.build import build_fmus

    fmu_dir = Path(fmu_dir)
    newest = _newest_source_mtime()
    stale = [n for n in names if not (fmu_dir / f"{n}.fmu").is_file()
             or (fmu_dir / f"{n}.fmu").stat().st_mtime < newest]
    if stale:
        if not quiet:
            print(f"building {', '.join(stale)} into {fmu_dir} ...", flush=True)
        build_fmus(fmu_dir, names=stale)
    missing = [n for n in names if not (fmu_dir / f"{n}.fmu").is_file()]
    if missing:
        raise FileNotFoundError(f"FMU build produced no {', '.join(missing)} in {fmu_dir}")
    return {n: fmu_dir / f"{n}.fmu" for n in names}


# -- the closed loop ------------------------------------------------------------------------------
def known_step_limit(scenario, coupling):
    """Largest stable step measured for this scenario and coupling, or None if not known."""
    from .stability import KNOWN_STABLE_STEP

    if not scenario.uses_default_models():
        return None
    return KNOWN_STABLE_STEP.get(coupling, {}).get(scenario.name)


def result_columns(scenario) -> tuple:
    """Columns the run records: :data:`RESULT_COLUMNS`, plus the plan in the dynamic mode."""
    return RESULT_COLUMNS + (PLAN_COLUMNS if scenario.mode == "dynamic" else ())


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
    columns = result_columns(scenario)
    record = [(col, RECORD.get(col, f"controller.{col}")) for col in columns[1:]]
    external = REFERENCE_INPUTS + columns[len(RESULT_COLUMNS):]
    return Master(fmus, CONNECTIONS, [f"controller.{n}" for n in external], record,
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
                     chunk=1000):
    """Run ``scenario`` through the FMUs; returns the :class:`scenarios.engine.master.RunResult`.

    In the dynamic mode the run starts at the plan's start (see :func:`scenarios.dynamic.prepare`).
    """
    s, _ = prepare(scenario.with_overrides(step=step, coupling=coupling))
    master = scenario_master(s, fmu_paths)
    return master.run(reference_table(s), progress=progress, sink=sink, chunk=chunk)


# -- one scenario to its folder -----------------------------------------------------------------
def run_and_save(scenario, out_dir, fmu_paths, coupling=None, step=None, figures=True,
                 animation=True, show_progress=True, progress=None) -> dict:
    """Run one scenario through the FMUs and write its folder; return the metrics dict.

    ``progress`` (a :class:`scenarios.progress.RunProgress`) reports the stages as they happen;
    without it, one is made that is silent unless ``show_progress``. The seconds of each stage
    are in ``metrics["stage_seconds"]``.
    """
    from .progress import RunProgress

    if progress is None:
        progress = RunProgress(quiet=not show_progress)
    s = scenario.with_overrides(step=step, coupling=coupling)
    original_start = s.start_time
    s, plan = prepare(s)
    out = Path(out_dir) / s.name
    out.mkdir(parents=True, exist_ok=True)
    stage_seconds = {}
    with progress.stage("simulate", s.name, total=s.n_steps, unit="step",
                        times=stage_seconds) as stage:
        with ResultWriter(out / "result.csv", s, result_columns(s)) as writer, \
                warnings.catch_warnings(record=True) as w:
            warnings.simplefilter("always", StepLimitWarning)
            result = run_scenario_fmu(s, fmu_paths, sink=writer, progress=stage.update)
        for warning in w:
            print(f"warning: {s.name}: {warning.message}", file=sys.stderr)
        plan_info = None if plan is None else plan_metrics(s, plan, original_start)
        _write_log(out / "run.log", s, result, plan_info)
        status = "ok" if result.ok else "failed"
        message = None if result.ok else (
            f"run stopped at t = {result.error.time:.6g} s after {result.steps} steps; "
            f"result.csv keeps the {len(result.data)} rows produced: {result.error}")
        metrics = compute_metrics(s, result.columns, result.data, result.wall_time,
                                  status=status, message=message, coupling=result.coupling,
                                  step=result.step_size)
        metrics["mode"] = s.mode
        if plan_info is not None:
            metrics["plan"] = plan_info
        metrics["fmus"] = {name: str(path) for name, path in fmu_paths.items()}
        metrics["per_step_us"] = 1e6 * result.wall_time / max(result.steps, 1)
        write_metrics(out / "metrics.json", metrics)
        stage.note(f"{result.steps} steps in {result.wall_time:.2f} s of simulation "
                   f"({metrics['real_time_factor']:.1f}x real time)")
        if result.ok:
            e = metrics["tracking_error"]
            stage.note(f"max |x err| {e['x']['max']:.4g} m, max |{s.arm_name} err| "
                       f"{e[s.arm_name]['max']:.4g} rad")
    if len(result.data) > 1:
        if figures:
            from .figures import FIGURE_NAMES, scenario_figures
            with progress.stage("figures", s.name, total=len(FIGURE_NAMES), unit="figure",
                                times=stage_seconds) as stage:
                paths = scenario_figures(s, result.columns, result.data, out,
                                         progress=stage.update)
                metrics["figures"] = [str(p) for p in paths]
                stage.note(", ".join(p.name for p in paths))
        if animation:
            from .animate import animate_scenario
            with progress.stage("animation", s.name, unit="frame",
                                times=stage_seconds) as stage:
                paths = animate_scenario(s, result.columns, result.data, out,
                                         progress=stage.update)
                metrics["animation"] = [str(p) for p in paths]
                stage.note(", ".join(p.name for p in paths))
    metrics["stage_seconds"] = stage_seconds
    write_metrics(out / "metrics.json", metrics)
    return metrics


def _write_log(path, scenario, result, plan_info=None):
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
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")


# -- the command ----------------------------------------------------------------------------------
def metrics_table(rows) -> str:
    """Markdown table of the main metrics of several scenarios."""
    head = ("| scenario | status | max x err [m] | max theta2 err [rad] | max theta3_abs err "
            "[rad] | final x err [m] | final arm err [rad] | peak tau1 [N.m] | peak tau2 [N.m] "
            "| wall [s] | RT factor |")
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
    names = list(PAPER_SCENARIOS) if args.all else list(args.scenarios)
    if not names:
        print("wacrobot run: give scenario names or files, or --all", file=sys.stderr)
        return 2
    try:
        scenarios = [load_scenario(n) for n in names]
        scenarios = [s.with_overrides(step=args.step, coupling=args.coupling, mode=args.mode,
                                      lead=args.lead) for s in scenarios]
        for s in scenarios:   # a dynamic task without a feasible plan is refused before any run
            prepare(s)
    except ScenarioError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    from .progress import RunProgress

    progress = RunProgress(quiet=args.quiet, started=getattr(args, "started", None))
    try:
        if getattr(args, "native", False):
            from scenarios.packaging.native import DEFAULT_NATIVE_OUT, ensure_native_fmus
            fmu_paths = ensure_native_fmus(args.fmu_dir or DEFAULT_NATIVE_OUT,
                                           names=(PLANT, CONTROLLER), quiet=args.quiet)
        else:
            fmu_paths = ensure_fmus(args.fmu_dir or DEFAULT_FMU_DIR, quiet=args.quiet)
    except Exception as exc:
        print(f"error: could not build the FMUs: {exc}", file=sys.stderr)
        return 1
    out = Path(args.out)
    rows, failed = [], 0
    for number, s in enumerate(scenarios, start=1):
        progress.heading(f"{s.name} ({number}/{len(scenarios)}): {s.description}")
        metrics = run_and_save(s, out, fmu_paths, figures=not args.no_figures,
                               animation=not args.no_animation, progress=progress)
        rows.append(metrics)
        if metrics["status"] != "ok":
            failed += 1
            print(f"FAILED {s.name}: {metrics['message']}", file=sys.stderr)
        else:
            progress.heading(f"  -> {out / s.name}")
    table = metrics_table(rows)
    (out / "summary.md").write_text(table + "\n", encoding="utf-8")
    print(table)
    totals = progress.totals(f"{len(rows)} scenario{'s' if len(rows) != 1 else ''}: ")
    write_metrics(out / "summary.json", {"scenarios": rows, "total_wall_time": totals["waited"],
                                         "stage_seconds": totals["stages"]})
    return 1 if failed else 0


def register(subparsers):
    p = subparsers.add_parser(
        "run", help="run scenarios through the plant and controller FMUs",
        description="Run scenarios (shipped names or .toml files) through the FMUs; write "
                    "result.csv, metrics.json, figures and an animation per scenario.")
    p.add_argument("scenarios", nargs="*", metavar="SCENARIO",
                   help=f"scenario name ({', '.join(PAPER_SCENARIOS)}) or path to a .toml file")
    p.add_argument("--all", action="store_true", help="run every paper scenario")
    p.add_argument("--out", default=str(DEFAULT_OUT), help="output folder (default: %(default)s)")
    p.add_argument("--step", type=float, default=None,
                   help="communication step [s] (default: the scenario's, 1 ms)")
    p.add_argument("--coupling", choices=COUPLINGS, default=None,
                   help="coupling scheme (default: the scenario's, gauss-seidel)")
    p.add_argument("--mode", choices=tuple(MODES), default=None,
                   help="controller mode (default: the scenario's, quasi-static = the paper's); "
                        "dynamic tracks a planned motion with feed-forward torques")
    p.add_argument("--lead", type=float, default=None, metavar="SECONDS",
                   help="dynamic mode: pre-actuation time before the earliest trajectory start "
                        "(default: chosen by the planner from the zero dynamics)")
    p.add_argument("--fmu-dir", default=None,
                   help=f"where the FMUs are (built there if missing or stale; default: "
                        f"{DEFAULT_FMU_DIR}, or build/fmu-native with --native)")
    p.add_argument("--native", action="store_true",
                   help="use the native C FMUs (wacrobot build --native) instead of pythonfmu's")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.add_argument("--no-animation", action="store_true", help="skip the GIF and snapshot PNG")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=main_run)
