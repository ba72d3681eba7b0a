"""Plant cost per call: dynamics, in-process RK4 step, plant FMU step vs the FMI plumbing floor.

Run from the repository root:
``python benchmarks/bench_plant.py [--fmu build/fmu/WAcrobotPlant.fmu]`` (without ``--fmu``
the plant FMU is built into a temporary folder first). Target: the plant FMU step (setReal
tau1, tau2 + doStep 1 ms + getReal of the 9 outputs) costs at most 2x the same call sequence
on a trivial pythonfmu FMU. Results go to docs/performance.md by hand.
"""
from __future__ import annotations

import argparse
import platform
import statistics
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.common import format_seconds, plumbing_floor, time_call, time_fmu_steps  # noqa: E402
from plant import WAcrobotModel, advance  # noqa: E402

OUTPUTS = ("theta1", "theta2", "theta3", "omega1", "omega2", "omega3", "theta3_abs", "x", "energy")
INPUTS = ("tau1", "tau2")
STEP = 1e-3


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fmu", help="plant FMU to time (default: build one into a temp dir)")
    parser.add_argument("--repeat", type=int, default=5, help="batches per measurement")
    parser.add_argument("--rounds", type=int, default=3, help="alternating plant/floor rounds")
    args = parser.parse_args(argv)

    model = WAcrobotModel()
    x = (0.1, 0.2, -0.3, 0.4, -0.5, 0.6)
    derivatives = model.derivatives
    t_dyn = time_call(lambda: derivatives(*x, 0.01, 0.2), number=20000, repeat=args.repeat)
    t_rk4 = time_call(lambda: advance(derivatives, x, 0.01, 0.2, STEP), number=5000,
                      repeat=args.repeat)

    from benchmarks.common import trivial_fmu
    trivial_fmu()      # build the floor FMU first (see benchmarks/common.py)
    if args.fmu:
        fmu = Path(args.fmu)
    else:
        from scenarios.packaging.build import build_fmus
        fmu = build_fmus(tempfile.mkdtemp(prefix="wacrobot_bench_plant_"),
                         names=["WAcrobotPlant"])["WAcrobotPlant"]
    start = dict(theta2_start=0.2, theta3_start=-0.3)
    # Alternate plant and floor rounds so that a change of machine load hits both alike.
    plant_times, floor_times = [], []
    for _ in range(args.rounds):
        plant_times.append(time_fmu_steps(fmu, INPUTS, OUTPUTS, step=STEP,
                                          input_values=[0.0, 0.0], start_values=start,
                                          repeat=args.repeat))
        floor_times.append(plumbing_floor(len(INPUTS), len(OUTPUTS), step=STEP,
                                          repeat=args.repeat))
    t_fmu, t_floor = statistics.median(plant_times), statistics.median(floor_times)
    ratios = sorted(p / f for p, f in zip(plant_times, floor_times))

    print(f"python {platform.python_version()} on {platform.machine()} "
          f"({platform.processor() or 'cpu'}); step {STEP * 1e3:g} ms")
    rows = [
        ("dynamics evaluation (derivatives)", t_dyn),
        ("in-process RK4 step (advance, 1 ms = 4 evaluations)", t_rk4),
        ("plant FMU step (setReal 2 + doStep + getReal 9)", t_fmu),
        ("trivial FMU, same call sequence (plumbing floor)", t_floor),
    ]
    for label, t in rows:
        print(f"  {label:<55} {format_seconds(t):>10}")
    ratio = t_fmu / t_floor
    print(f"  plant FMU step / floor = {ratio:.2f} (target <= 2; per round "
          f"{', '.join(f'{r:.2f}' for r in ratios)}); "
          f"plant work inside the step = {format_seconds(t_fmu - t_floor)} "
          f"(RK4 alone {format_seconds(t_rk4)})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
