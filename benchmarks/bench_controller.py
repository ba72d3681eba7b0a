"""Controller cost per call: the law in-process, the gain-table design, and the controller FMU
step against the FMI plumbing floor.

Run from the repository root: ``python benchmarks/bench_controller.py [--fmu
build/fmu/WAcrobotController.fmu]`` (without ``--fmu`` the controller FMU is built into a
temporary folder first). Target: the controller FMU step (setReal of the 10 inputs + doStep 1 ms
+ getReal of the 5 outputs) costs at most 1.5x the same call sequence on the trivial pythonfmu
FMU. Results go to docs/performance.md by hand.
"""
from __future__ import annotations

import argparse
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.common import format_seconds, plumbing_floor, time_call, time_fmu_steps  # noqa: E402
from controller import TrackingController  # noqa: E402

INPUTS = ("theta1", "theta2", "theta3", "omega1", "omega2", "omega3",
          "x_ref", "v_ref", "arm_ref", "arm_rate_ref")
OUTPUTS = ("tau1", "tau2", "theta2_ref", "theta3_abs_ref", "tau2_eq")
#: A mid-manoeuvre operating point: arm at 0.4 rad, small tracking errors.
VALUES = (20.0, 0.41, -0.70, 2.0, 0.05, -0.04, 1.0, 0.1, 0.4, 0.08)
STEP = 1e-3


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fmu", help="controller FMU to time (default: build one into a temp dir)")
    parser.add_argument("--repeat", type=int, default=5, help="batches per measurement")
    parser.add_argument("--rounds", type=int, default=3,
                        help="alternating controller/floor rounds")
    args = parser.parse_args(argv)

    t0 = time.perf_counter()
    TrackingController()                      # first design: includes lazy imports (scipy)
    t_first = time.perf_counter() - t0
    t0 = time.perf_counter()
    ctrl = TrackingController()
    t_design = time.perf_counter() - t0
    state, refs = VALUES[:6], VALUES[6:]
    compute, output = ctrl.compute, ctrl.output
    t_compute = time_call(lambda: compute(state, *refs), number=20000, repeat=args.repeat)
    t_output = time_call(lambda: output(state, *refs), number=20000, repeat=args.repeat)

    from benchmarks.common import trivial_fmu
    trivial_fmu()      # build the floor FMU before any FMU runs (see benchmarks/common.py)
    if args.fmu:
        fmu = Path(args.fmu)
    else:
        from scenarios.packaging.build import build_fmus
        fmu = build_fmus(tempfile.mkdtemp(prefix="wacrobot_bench_ctrl_"),
                         names=["WAcrobotController"])["WAcrobotController"]
    # Alternate controller and floor rounds so that a change of machine load hits both alike.
    fmu_times, floor_times = [], []
    for _ in range(args.rounds):
        fmu_times.append(time_fmu_steps(fmu, INPUTS, OUTPUTS, step=STEP, input_values=VALUES,
                                        repeat=args.repeat))
        floor_times.append(plumbing_floor(len(INPUTS), len(OUTPUTS), step=STEP,
                                          repeat=args.repeat))
    t_fmu, t_floor = statistics.median(fmu_times), statistics.median(floor_times)
    ratios = sorted(c / f for c, f in zip(fmu_times, floor_times))

    print(f"python {platform.python_version()} on {platform.machine()} "
          f"({platform.processor() or 'cpu'}); step {STEP * 1e3:g} ms")
    rows = [
        ("first gain table design in a process (with lazy imports)", t_first),
        ("gain table design (25 LQR points, once per initialisation)", t_design),
        ("control law on floats (TrackingController.compute)", t_compute),
        ("control law with namedtuple (TrackingController.output)", t_output),
        ("controller FMU step (setReal 10 + doStep + getReal 5)", t_fmu),
        ("trivial FMU, same call sequence (plumbing floor)", t_floor),
    ]
    for label, t in rows:
        print(f"  {label:<60} {format_seconds(t):>10}")
    print(f"  controller FMU step / floor = {t_fmu / t_floor:.2f} (target <= 1.5; per round "
          f"{', '.join(f'{r:.2f}' for r in ratios)}); "
          f"controller work inside the step = {format_seconds(t_fmu - t_floor)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
