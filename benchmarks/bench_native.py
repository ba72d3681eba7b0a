"""Benchmark of the native FMUs: one scenario step through our master, native vs pythonfmu, and
native vs its plumbing floor.

Run from the repository root: ``python benchmarks/bench_native.py [SCENARIO] [--repeat N]``
(default ``wheels-and-arm``, Gauss-Seidel, 1 ms steps, 12 s).

In one process, alternating, ``--repeat`` times each (median reported):

1. the scenario through the pythonfmu plant and controller (``wacrobot build``);
2. the same scenario through the native plant and controller (``wacrobot build --native``);
3. for scale, the pythonfmu plumbing floor of ``bench_scenario.py`` (two trivial pythonfmu FMUs);
4. the native plumbing floor: the same master and wiring on two native FMUs of exactly the same
   shape (the plant's and controller's variable tables, the same FMI layer) whose doStep does
   nothing (``benchmarks/native_floor``). What remains is fmpy's ctypes call cost plus our
   master's bookkeeping; no native loop driven from Python can be cheaper.

Per-step cost = the master's stepping-loop wall time / steps (no instantiation). The targets of
issue 8: native >= 5x cheaper than pythonfmu, <= 1.5x its floor. Numbers only, nothing asserted.
"""
from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))   # runnable as a script from the repository root

from benchmarks.common import trivial_fmu  # noqa: E402,F401  (imports pythonfmu.builder first)

FLOOR = ROOT / "benchmarks" / "native_floor"


def build_all(folder: Path) -> dict:
    """pythonfmu, native and native-floor FMU paths (model identifier -> path) per flavour."""
    from scenarios.packaging.build import build_fmus
    from scenarios.packaging.native import build_native_fmu
    from scenarios.runner import CONTROLLER, PLANT

    names = (PLANT, CONTROLLER)
    python = build_fmus(folder / "python", names=list(names))
    native = {n: build_native_fmu(n, folder / "native") for n in names}
    floor = {
        PLANT: build_native_fmu(PLANT, folder / "floor",
                                model_files=[FLOOR / "floor_plant.c", FLOOR / "floor_model.inc"]),
        CONTROLLER: build_native_fmu(CONTROLLER, folder / "floor", model_files=[
            FLOOR / "floor_controller.c", FLOOR / "floor_model.inc"]),
    }
    return {"pythonfmu": python, "native": native, "native floor": floor}


def step_cost(scenario, paths, coupling):
    """(per-step seconds of the stepping loop, whole run wall seconds incl. instantiation)."""
    from scenarios.runner import run_scenario_fmu

    run = run_scenario_fmu(scenario, paths, coupling=coupling)
    if run.error and "floor" not in str(paths):
        run.raise_for_error()
    return run.step_wall_time / run.steps, run.wall_time


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenario", nargs="?", default="wheels-and-arm")
    parser.add_argument("--coupling", default="gauss-seidel", choices=("gauss-seidel", "jacobi"))
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args(argv)

    from scenarios.spec import load_scenario

    scenario = load_scenario(args.scenario)
    with tempfile.TemporaryDirectory(prefix="wacrobot_bench_native_") as tmp:
        flavours = build_all(Path(tmp))
        from benchmarks.bench_scenario import floor_step_cost
        per_step = {k: [] for k in flavours}
        wall = {k: [] for k in flavours}
        per_step["pythonfmu floor"], wall["pythonfmu floor"] = [], []
        for _ in range(args.repeat):
            for name, paths in flavours.items():
                s, w = step_cost(scenario, paths, args.coupling)
                per_step[name].append(s)
                wall[name].append(w)
            # For scale: the pythonfmu plumbing floor (two trivial pythonfmu FMUs, bench_scenario).
            per_step["pythonfmu floor"].append(floor_step_cost(scenario, args.coupling))
            wall["pythonfmu floor"].append(float("nan"))
    med = {k: statistics.median(v) for k, v in per_step.items()}
    med_wall = {k: statistics.median(v) for k, v in wall.items()}
    steps = scenario.n_steps
    print(f"scenario {scenario.name}, {args.coupling}, h = {scenario.step:g} s, "
          f"{scenario.stop_time:g} s ({steps} steps), median of {args.repeat} alternating runs "
          "(machine shared: absolute times are noisy, ratios within one run are the figure)\n")
    print("| loop | per step [us] | 12 s scenario: stepping [s] | whole run [s] | ratio |")
    print("|---|---|---|---|---|")
    for name in per_step:
        ratio = ("1 (floor)" if name == "native floor" else
                 f"{med[name] / med['native floor']:.2f}x the native floor")
        print(f"| {name} | {med[name] * 1e6:.1f} | {med[name] * steps:.3f} | "
              f"{med_wall[name]:.3f} | {ratio} |")
    speedup = med["pythonfmu"] / med["native"]
    over_floor = med["native"] / med["native floor"]
    print(f"\nnative is {speedup:.1f}x cheaper per step than pythonfmu (target >= 5x); "
          f"native / its plumbing floor = {over_floor:.2f} (target <= 1.5)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
