"""Benchmark of the main job: ``wacrobot run --all`` with figures and animations.

Run from the repository root: ``python benchmarks/bench_mainjob.py [--suite] [--update]``.

1. ``wacrobot run --all`` in a fresh process, as a user runs it, once with ``--jobs 2`` (two worker
   processes draw) and once with ``--jobs 0`` (everything in one process, the default), FMUs
   built beforehand (the build is measured apart). Measured: the wall time of the whole command
   from outside (start-up included) and, from ``summary.json``, the five simulations' own
   seconds (the master's run of each scenario) and the seconds per stage. The target of issue
   10 is the ratio command / summed simulations <= 4.
2. One animation (``wheels-and-arm``, 121 frames) drawn again from the run's ``result.csv``,
   median of three (target <= 3 s).
3. With ``--suite``: the test suite (``python -m pytest -q``), as the Quickstart's second
   command runs it.

The machine (CPU, cores, load average before and after) is printed with the numbers: the
machines this project runs on are shared, so the ratios measured in one run are what counts.
``--update`` writes the numbers where the project states them: the Quickstart's timing
sentence and the Results section of ``README.md`` (between ``<!-- bench_mainjob:... -->``
markers; the Results table is the run's ``summary.md``), the figures the README shows
(``docs/figures/``) and the chart ``docs/figures/mainjob_benchmark.png``.
Numbers only; nothing is asserted.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))   # runnable as a script or with -m from the repository root

#: README figures: docs/figures/<target> <- results/<scenario>/<file>
README_FIGURES = {
    "wheels-and-arm_responses.png": ("wheels-and-arm", "responses.png"),
    "wheels-and-arm_snapshots.png": ("wheels-and-arm", "snapshots.png"),
    "wheels-and-arm.gif": ("wheels-and-arm", "animation.gif"),
    "wheels_tracking_errors.png": ("wheels", "tracking_errors.png"),
    "arm_trajectories.png": ("arm", "trajectories.png"),
    "wheels-arm-1rad_snapshots.png": ("wheels-arm-1rad", "snapshots.png"),
}


def machine() -> str:
    """One line: CPU model, cores, Python, OS."""
    model = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return (f"{model}, {os.cpu_count()} cores, Python {platform.python_version()}, "
            f"{platform.system()} {platform.machine()}")


def load() -> float:
    return os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")


def _env():
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + (os.pathsep + env["PYTHONPATH"]
                                     if env.get("PYTHONPATH") else "")
    return env


def run_all(out, fmu_dir, jobs=None) -> dict:
    """``wacrobot run --all`` in a fresh process; the measured seconds."""
    cmd = [sys.executable, "-m", "scenarios.cli", "run", "--all", "--out", str(out),
           "--fmu-dir", str(fmu_dir), "--quiet"]
    if jobs is not None:
        cmd += ["--jobs", str(jobs)]
    t0 = time.perf_counter()
    done = subprocess.run(cmd, cwd=ROOT, env=_env(), capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if done.returncode != 0:
        raise SystemExit(f"wacrobot run failed ({done.returncode}): {done.stderr[-2000:]}")
    summary = json.loads((Path(out) / "summary.json").read_text())
    sims = [m["wall_time"] for m in summary["scenarios"]]
    return {"command": wall, "waited_inside": summary["total_wall_time"],
            "simulations": sum(sims), "per_scenario": sims,
            "stages": summary["stage_seconds"],
            "worker_stages": summary.get("worker_stage_seconds") or {},
            "jobs": summary.get("jobs"), "summary": summary,
            "ratio": wall / sum(sims)}


def time_animation(out, repeat=3) -> float:
    """Median seconds to draw ``wheels-and-arm``'s GIF again from its result.csv."""
    import numpy as np

    from scenarios.animate import write_animation
    from scenarios.results import RESULT_COLUMNS, read_result
    from scenarios.spec import load_scenario

    scenario = load_scenario("wheels-and-arm")
    table = read_result(Path(out) / scenario.name / "result.csv")
    data = np.column_stack([table[c] for c in RESULT_COLUMNS])
    times = []
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(repeat):
            t0 = time.perf_counter()
            write_animation(scenario, list(RESULT_COLUMNS), data, Path(tmp) / "a.gif")
            times.append(time.perf_counter() - t0)
    return statistics.median(times)


def time_suite() -> float:
    t0 = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider"],
                          cwd=ROOT, env=_env(), capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if done.returncode != 0:
        print(done.stdout[-3000:], file=sys.stderr)
        print(done.stderr[-3000:], file=sys.stderr)
        raise SystemExit(f"the test suite failed (exit code {done.returncode})")
    return wall


def chart(runs, target_ratio, path):
    """Stacked bars: where the seconds of each ``run --all`` variant go, and each target."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8, 3.8), dpi=100, layout="constrained")
    ax = fig.add_subplot()
    colors = {"simulation": "tab:blue", "figures": "tab:orange", "animation": "tab:green",
              "waiting for workers": "tab:red", "other": "0.6"}
    for row, (_label, r) in enumerate(runs):
        parts = {"simulation": r["stages"].get("simulate", 0.0),
                 "figures": r["stages"].get("figures", 0.0),
                 "animation": r["stages"].get("animation", 0.0),
                 "waiting for workers": r["stages"].get("waiting", 0.0)}
        parts["other"] = max(r["command"] - sum(parts.values()), 0.0)
        left = 0.0
        for name, seconds in parts.items():
            ax.barh(row, seconds, left=left, height=0.6, color=colors[name], label=name)
            left += seconds
        target = target_ratio * r["simulations"]
        ax.plot([target, target], [row - 0.4, row + 0.4], color="k", linestyle="--",
                linewidth=1.2, label=f"target: {target_ratio:g}x that run's simulations")
        ax.text(max(left, target), row, f"  {r['command']:.0f} s = {r['ratio']:.2f}x its "
                f"simulations ({r['simulations']:.0f} s)", va="center", fontsize=9)
    ax.set_yticks(range(len(runs)), [label for label, _ in runs])
    ax.set_xlabel("seconds of `wacrobot run --all` (figures and animations included)")
    handles, names = ax.get_legend_handles_labels()
    unique = dict(zip(names, handles))
    fig.legend(unique.values(), unique.keys(), fontsize=8, loc="outside lower center", ncols=3)
    ax.set_xlim(0, max(max(r["command"], target_ratio * r["simulations"])
                       for _, r in runs) * 1.6)
    fig.savefig(path)


def _replace_block(text, name, new):
    pattern = re.compile(rf"(<!-- bench_mainjob:{name} -->\n).*?(\n<!-- /bench_mainjob:{name} -->)",
                         re.S)
    if not pattern.search(text):
        raise SystemExit(f"README.md has no <!-- bench_mainjob:{name} --> block")
    return pattern.sub(lambda m: m.group(1) + new + m.group(2), text)


def _summary_table(summary) -> str:
    from scenarios.runner import metrics_table

    return metrics_table(summary["scenarios"])


def update(parallel, serial, animation_s, build_s, suite_s, where, out):
    """Write the measured numbers into README.md and the README's figures into docs/figures."""
    import textwrap

    readme = ROOT / "README.md"
    text = readme.read_text(encoding="utf-8")
    suite = (f"{suite_s / 60:.1f} min on the same machine; " if suite_s is not None else "")
    quick = (
        "The first command installs the project, builds the FMUs into `build/fmu/`, runs "
        "the paper's five scenarios through them and writes results, metrics, figures, "
        "animations and a page to open in a browser (`results/index.html`) to `results/`: "
        f"`wacrobot build` took {build_s:.0f} s and `wacrobot run --all` (its default drawing "
        f"workers) {parallel['command']:.0f} s ({parallel['simulations']:.1f} s of it the five "
        f"simulations) on {where} (the pip "
        "install not counted). The second installs the test extras, checks the house rules "
        "(ruff, mypy) and runs the test suite "
        f"({suite}`.ci/run` runs exactly this command).")
    text = _replace_block(text, "quickstart", textwrap.fill(quick, width=96))
    sims = parallel["per_scenario"]
    rtf = [s["simulated_time"] / w for s, w in zip(parallel["summary"]["scenarios"], sims)]
    measured = (
        f"Measured by `python benchmarks/bench_mainjob.py --update` on {where}: a 12 s "
        f"scenario runs through the FMUs in {min(sims):.2f}-{max(sims):.2f} s "
        f"({min(rtf):.1f}-{max(rtf):.1f}x real time); the whole `wacrobot run "
        f"--all` with figures and animations took {parallel['command']:.1f} s, "
        f"{parallel['ratio']:.1f}x its five simulations, which the worker processes slowed "
        f"down ({parallel['command'] / serial['simulations']:.1f}x the "
        f"{serial['simulations']:.1f} s they took with `--jobs 0`, where the whole command took "
        f"{serial['command']:.1f} s, {serial['ratio']:.1f}x); one animation "
        f"{animation_s:.1f} s. Details in [docs/performance.md](docs/performance.md).")
    results = f"{_summary_table(serial['summary'])}\n\n{textwrap.fill(measured, width=96)}"
    text = _replace_block(text, "results", results)
    readme.write_text(text, encoding="utf-8")
    for target, (scenario, name) in README_FIGURES.items():
        shutil.copyfile(Path(out) / scenario / name, ROOT / "docs" / "figures" / target)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--suite", action="store_true", help="also time the test suite")
    parser.add_argument("--update", action="store_true",
                        help="write the numbers into README.md and the figures into docs/figures")
    args = parser.parse_args(argv)
    from scenarios.packaging.build import build_fmus

    load_before = load()
    with tempfile.TemporaryDirectory(prefix="wacrobot_mainjob_") as tmp:
        tmp = Path(tmp)
        t0 = time.perf_counter()
        build_fmus(tmp / "fmu")
        build_s = time.perf_counter() - t0
        parallel = run_all(tmp / "parallel", tmp / "fmu", jobs=2)
        serial = run_all(tmp / "serial", tmp / "fmu", jobs=0)
        animation_s = time_animation(tmp / "parallel")
        suite_s = time_suite() if args.suite else None
        load_after = load()
        where = (f"{machine()}; load average {load_before:.1f} before, {load_after:.1f} "
                 f"after (shared machine)")
        print(f"machine: {where}\n")
        print("| `wacrobot run --all` | command [s] | five simulations [s] | ratio | "
              "simulate / figures / animation / waiting [s] (this process) | "
              "figures / animation in workers [s] |")
        print("|---|---|---|---|---|---|")
        for label, r in ((f"default ({parallel['jobs']} workers)", parallel),
                         ("`--jobs 0`", serial)):
            st, wk = r["stages"], r["worker_stages"]
            print(f"| {label} | {r['command']:.1f} | {r['simulations']:.1f} | "
                  f"**{r['ratio']:.2f}** | {st.get('simulate', 0):.1f} / "
                  f"{st.get('figures', 0):.1f} / {st.get('animation', 0):.1f} / "
                  f"{st.get('waiting', 0):.1f} | {wk.get('figures', 0):.1f} / "
                  f"{wk.get('animation', 0):.1f} |")
        print(f"\none animation (wheels-and-arm, 121 frames, median of 3): {animation_s:.2f} s")
        print(f"FMU build (all FMUs): {build_s:.1f} s")
        if suite_s is not None:
            print(f"test suite: {suite_s:.1f} s")
        if args.update:
            chart([(f"default ({parallel['jobs']} workers)", parallel), ("--jobs 0", serial)],
                  4.0, ROOT / "docs" / "figures" / "mainjob_benchmark.png")
            update(parallel, serial, animation_s, build_s, suite_s, where, tmp / "parallel")
            print("updated README.md, docs/figures/")
    return 0


if __name__ == "__main__":
    sys.exit(main())
