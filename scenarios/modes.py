"""``wacrobot compare-modes``: each task in the quasi-static (paper) and the dynamic mode.

For every scenario, both modes run through the FMUs (same coupling and step); written to
``--out`` (default ``results/modes``):

* ``<scenario>_modes.png``: |wheel-position error| and |tracked-arm error| of both modes on one
  log axis each, over the whole run (the dynamic one starts ``lead`` seconds early);
* ``summary.md`` (the README table) and ``summary.json``: per mode the maximum and final
  errors, the untracked arm's excursion from the manifold posture, the peak torques and the
  lead used.

The "untracked arm's excursion" is max |measured untracked-arm angle - the manifold's
calculated angle at the tracked reference|: 0 for a robot that stays on the equilibrium
manifold; the dynamic plan leaves it on purpose (that lean is what accelerates the robot).
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from controller.modes import DYNAMIC, QUASI_STATIC, TRACKING_MODES

__all__ = ["compare_modes", "mode_row", "format_modes_table", "modes_figure", "DEFAULT_OUT"]

DEFAULT_OUT = Path("results") / "modes"
#: The modes compared: those that track the LSPB tasks (controller/modes.py).
MODE_NAMES = TRACKING_MODES
_STYLE = {QUASI_STATIC.name: dict(color="tab:red", linewidth=1.2),
          DYNAMIC.name: dict(color="tab:blue", linewidth=1.2)}


def mode_row(scenario, run) -> dict:
    """Metrics of one run for the comparison table (see the module docstring)."""
    from controller import ManifoldReference

    from .dynamic import scenario_plan
    from .results import compute_metrics

    metrics = compute_metrics(scenario, run.columns, run.data, run.wall_time,
                              status="ok" if run.ok else "failed", coupling=run.coupling,
                              step=run.step_size)
    col = {name: run.data[:, i] for i, name in enumerate(run.columns)}
    ref = ManifoldReference(scenario.design_params(), scenario.tracked_arm).ref(
        col["x_ref"], col["v_ref"], col["arm_ref"], col["arm_rate_ref"])
    if scenario.tracked_arm == 1:
        untracked, manifold, name = col["theta3_abs"], ref.theta3_abs_ref, "theta3_abs"
    else:
        untracked, manifold, name = col["theta2"], ref.theta2_ref, "theta2"
    e = metrics["tracking_error"]
    arm = scenario.arm_name
    return {"scenario": scenario.name, "mode": scenario.mode, "status": metrics["status"],
            "tracked_arm": arm, "untracked_arm": name,
            "max_x_error": e["x"]["max"], "max_arm_error": e[arm]["max"],
            "final_x_error": e["x"]["final"], "final_arm_error": e[arm]["final"],
            "untracked_excursion": float(np.max(np.abs(untracked - manifold))),
            "peak_tau1": metrics["peak_torque"]["tau1"],
            "peak_tau2": metrics["peak_torque"]["tau2"],
            "lead": scenario_plan(scenario).lead if scenario.mode == DYNAMIC.name else 0.0,
            "run_start": float(run.data[0, 0]), "coupling": run.coupling, "step": run.step_size}


def format_modes_table(rows) -> str:
    """Markdown table: one line per scenario and mode, plus the dynamic/quasi-static ratios."""
    head = ("| scenario | mode | max x error [m] | max tracked-arm error [rad] | final x / arm "
            "error | untracked-arm excursion [rad] | peak tau1 / tau2 [N.m] | lead [s] |")
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    by_name = {}
    for r in rows:
        by_name.setdefault(r["scenario"], {})[r["mode"]] = r
        lines.append(
            f"| `{r['scenario']}` | {r['mode']} | {r['max_x_error']:.3g} | "
            f"{r['max_arm_error']:.3g} ({r['tracked_arm']}) | {r['final_x_error']:.1e} / "
            f"{r['final_arm_error']:.1e} | {r['untracked_excursion']:.3g} "
            f"({r['untracked_arm']}) | {r['peak_tau1']:.3g} / {r['peak_tau2']:.3g} | "
            f"{r['lead']:g} |")
    ratios = ["", "| scenario | dynamic / quasi-static: max x error | max tracked-arm error | "
              "peak tau1 | peak tau2 |", "|---|---|---|---|---|"]
    for name, modes in by_name.items():
        if set(modes) == set(MODE_NAMES):
            q, d = modes[QUASI_STATIC.name], modes[DYNAMIC.name]
            ratios.append(f"| `{name}` | {d['max_x_error'] / q['max_x_error']:.2g} | "
                          f"{d['max_arm_error'] / q['max_arm_error']:.2g} | "
                          f"{d['peak_tau1'] / q['peak_tau1']:.2g} | "
                          f"{d['peak_tau2'] / q['peak_tau2']:.2g} |")
    return "\n".join(lines + (ratios if len(ratios) > 3 else []))


def modes_figure(runs, path) -> Path:
    """Both modes' |x error| and |tracked-arm error| of one scenario, log scale.

    ``runs``: mode -> (scenario, RunResult).
    """
    from matplotlib.figure import Figure

    from .results import ERROR_COLUMNS, error_columns

    fig = Figure(figsize=(10, 6), dpi=110, layout="constrained")
    axes = fig.subplots(2, 1, sharex=True)
    name = None
    for mode, (scenario, run) in runs.items():
        name, arm = scenario.name, scenario.arm_name
        errors = error_columns(scenario, run.columns, run.data)
        t = run.data[:, 0]
        for ax, column in zip(axes, ("x_error", f"{arm}_error")):
            value = np.abs(errors[:, ERROR_COLUMNS.index(column)])
            ax.semilogy(t, np.maximum(value, 1e-12), label=mode, **_STYLE[mode])
    axes[0].set_ylabel("|x - x_ref| [m]")
    axes[1].set_ylabel(f"|{arm} error| [rad]")
    axes[1].set_xlabel("time t [s]")
    for ax in axes:
        ax.grid(True, which="both", alpha=0.3)
        ax.axvline(0.0, color="0.6", linewidth=0.8, linestyle=":")
        ax.legend(loc="lower right")
    fig.suptitle(f"{name}: tracking errors, quasi-static (paper) vs dynamic (planned motion "
                 "with pre-actuation and feed-forward)")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, format="png")   # the path may be a staged temporary name
    return path


def modes_rules(scenarios):
    """What ``compare-modes`` writes in its folder (:class:`scenarios.run_output.FolderRules`):
    both summaries and one figure per scenario; a folder another command made is refused."""
    from .run_output import FolderRules

    return FolderRules("wacrobot compare-modes", names=("summary.md", "summary.json") + tuple(
        f"{s.name}_modes.png" for s in scenarios))


def compare_modes(scenarios, fmu_paths, out=DEFAULT_OUT, coupling=None, figures=True,
                  interrupt=None) -> list:
    """Run every scenario in both modes; write the figures and summaries; return the rows.

    ``interrupt`` (a :class:`scenarios.run_output.InterruptFlag`) stops the current run between
    blocks of steps when set (never inside an FMU call, which pythonfmu turns into fmi2Fatal);
    then KeyboardInterrupt is raised.

    The folder is held with :class:`scenarios.run_output.OutputLock` and every file is staged:
    the figures and both summaries replace the previous ones together at the end, so a failed
    or interrupted comparison leaves the previous one whole (never new figures beside an old
    summary).

    Raises
    ------
    scenarios.run_output.OutputError
        ``out`` is not a writable folder, or another command is using it.
    """
    from .dynamic import prepare
    from .run_output import OutputLock, StagedFiles, prepare_output_folder
    from .runner import RunInterrupted, run_scenario_fmu

    def stop_when_asked(done):
        if interrupt is not None and interrupt.requested:
            raise RunInterrupted("master", "Ctrl-C", None, "interrupted by the user")

    rules = modes_rules(scenarios)
    out = prepare_output_folder(out, rules)
    rows = []
    with OutputLock(out, command=rules.command, rules=rules), StagedFiles(out) as staged:
        for base in scenarios:
            runs = {}
            for mode in MODE_NAMES:
                s, _ = prepare(base.with_overrides(mode=mode, coupling=coupling))
                run = run_scenario_fmu(s, fmu_paths, progress=stop_when_asked)
                if isinstance(run.error, RunInterrupted):
                    raise KeyboardInterrupt
                if not run.ok:
                    raise RuntimeError(f"{s.name} ({mode}) failed: {run.error}")
                runs[mode] = (s, run)
                rows.append(mode_row(s, run))
            if figures:
                modes_figure(runs, staged.file(out / f"{base.name}_modes.png"))
        if interrupt is not None and interrupt.requested:   # pressed while drawing
            raise KeyboardInterrupt
        table = format_modes_table(rows)
        staged.file(out / "summary.md").write_text(table + "\n", encoding="utf-8")
        staged.file(out / "summary.json").write_text(json.dumps({"rows": rows}, indent=2) + "\n",
                                                     encoding="utf-8")
    return rows


def register(subparsers):
    from .spec import COUPLINGS, PAPER_SCENARIOS

    p = subparsers.add_parser(
        "compare-modes", help="run scenarios in the quasi-static and the dynamic mode, compare",
        description="Run each scenario through the FMUs in both controller modes; write "
                    "<scenario>_modes.png (both error traces), summary.md and summary.json.")
    p.add_argument("scenarios", nargs="*", metavar="SCENARIO",
                   help=f"scenario name ({', '.join(PAPER_SCENARIOS)}) or .toml file")
    p.add_argument("--all", action="store_true",
                   help="the paper's four tasks (wheels, wheels-arm-1rad, arm, wheels-and-arm)")
    p.add_argument("--out", default=str(DEFAULT_OUT), help="output folder (default: %(default)s)")
    p.add_argument("--coupling", choices=COUPLINGS, default=None,
                   help="coupling scheme (default: the scenario's, gauss-seidel)")
    p.add_argument("--fmu-dir", default=None, help="FMU folder (default: build/fmu, built if "
                                                   "missing or stale)")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.set_defaults(func=_cli)


def _cli(args) -> int:
    from .runner import DEFAULT_FMU_DIR, ensure_fmus
    from .spec import ScenarioError, load_scenario

    names = ["wheels", "wheels-arm-1rad", "arm", "wheels-and-arm"] if args.all \
        else list(args.scenarios)
    if not names:
        print("wacrobot compare-modes: give scenario names or files, or --all", file=sys.stderr)
        return 2
    try:
        from .dynamic import prepare

        scenarios = [load_scenario(n) for n in names]
        for s in scenarios:
            prepare(s.with_overrides(mode=DYNAMIC.name))
    except ScenarioError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    from .limits import check_fmu
    from .run_output import OutputError, check_out_argument
    try:
        modes_rules(scenarios).check(check_out_argument(args.out))   # before any build or run
        fmu_paths = ensure_fmus(args.fmu_dir or DEFAULT_FMU_DIR)
        for name, path in fmu_paths.items():
            check_fmu(path, name)
    except (OutputError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    from .run_output import InterruptFlag
    try:
        with InterruptFlag() as interrupt:
            rows = compare_modes(scenarios, fmu_paths, args.out, args.coupling,
                                 figures=not args.no_figures, interrupt=interrupt)
    except OutputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except RuntimeError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print(format_modes_table(rows))
    return 0
