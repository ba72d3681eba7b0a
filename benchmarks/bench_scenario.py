"""Benchmark of a full scenario: FMU co-simulation vs the plumbing floor and vs python-control.

Run from the repository root: ``python benchmarks/bench_scenario.py [SCENARIO]`` (default
``wheels-and-arm``).

1. Per-step cost of the scenario through the plant and controller FMUs with our master
   (``Master.run``, stepping loop only: no instantiation), against the same master driving two
   trivial pythonfmu FMUs (``benchmarks/trivial_fmu.py``: do nothing) wired the same way (6
   state outputs -> 6 inputs, 4 external references, 2 torques back; every Real input set and
   every Real output read each step, 16 of each on the trivial FMU, so the floor is if anything
   high). Same run, alternating, median of several repetitions.
2. The in-process loop (``scenarios.inprocess``), for scale.
3. The same closed loop in python-control: ``control.nlsys`` plant (``plant`` dynamics), the
   gain-scheduled controller from ``control.create_statefbk_iosystem(..., gainsched_indices=)``
   with our LQR family, references and feed-forward from ``controller``, simulated with
   ``control.input_output_response`` (solve_ivp RK45, rtol 1e-6 / atol 1e-9) on the 1 ms grid.
   Its trace is compared with ours (continuous vs 1 ms sampled control, so a small difference
   is expected and reported).

Numbers only; nothing is asserted. Results go to stdout as a markdown table.
"""
from __future__ import annotations

import statistics
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))   # runnable as a script or with -m from the repository root

from benchmarks.common import trivial_fmu  # noqa: E402,F401  (imports pythonfmu.builder first)


def _fmu_paths():
    from scenarios.runner import ensure_fmus

    return ensure_fmus(Path(tempfile.mkdtemp(prefix="wacrobot_bench_fmu_")), quiet=True)


def scenario_step_cost(scenario, paths, coupling):
    from scenarios.runner import run_scenario_fmu

    run = run_scenario_fmu(scenario, paths, coupling=coupling)
    run.raise_for_error()
    return run.step_wall_time / run.steps, run.wall_time


def floor_step_cost(scenario, coupling):
    """The same master, two trivial FMUs with the scenario's wiring."""
    from scenarios.engine.master import FMUSpec, Master

    path = str(trivial_fmu())
    connections = ([(f"plant.y{i}", f"controller.u{i}") for i in range(6)]
                   + [("controller.y0", "plant.u0"), ("controller.y1", "plant.u1")])
    record = ([(f"p{i}", f"plant.y{i}") for i in range(9)]
              + [(f"r{i}", f"controller.u{6 + i}") for i in range(4)]
              + [(f"c{i}", f"controller.y{2 + i}") for i in range(3)]
              + [("tau1", "plant.u0"), ("tau2", "plant.u1")])
    master = Master([FMUSpec("controller", path), FMUSpec("plant", path)], connections,
                    [f"controller.u{6 + i}" for i in range(4)], record,
                    step_size=scenario.step, stop_time=scenario.stop_time, coupling=coupling)
    run = master.run(np.zeros((scenario.n_steps + 1, 4)))
    run.raise_for_error()
    return run.step_wall_time / run.steps


def python_control_run(scenario):
    """Wall time and trace of the closed loop in python-control (see module docstring)."""
    import control

    from plant import WAcrobotModel
    from scenarios.inprocess import controller_for

    model = WAcrobotModel(scenario.plant_params())
    ctrl = controller_for(scenario)
    sched = ctrl.schedule

    def updfcn(t, x, u, params):
        return model.state_derivative(x, u)

    plant_sys = control.nlsys(updfcn, None, inputs=2, states=6, outputs=6, name="plant")
    gains, points = list(sched.gains), list(sched.grid)
    tracked_index = 1 if scenario.tracked_arm == 1 else None
    if tracked_index is None:
        raise NotImplementedError("python-control comparison schedules on xd[1] (first arm)")
    _, closed = control.create_statefbk_iosystem(plant_sys, (gains, points),
                                                 gainsched_indices=[tracked_index])
    t = scenario.times()
    refs = scenario.references(t)
    ref = ctrl.reference_state(refs["x_ref"], refs["v_ref"], refs["arm_ref"],
                               refs["arm_rate_ref"])
    xd = np.vstack([np.asarray(v, float) * np.ones_like(t) for v in ref.state])
    ud = np.vstack([np.zeros_like(t), np.asarray(ref.tau2_eq, float) * np.ones_like(t)])
    u = np.vstack([xd, ud])
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        resp = control.input_output_response(
            closed, t, u, X0=np.asarray(scenario.initial_state, float),
            solve_ivp_method="RK45", solve_ivp_kwargs=dict(rtol=1e-6, atol=1e-9))
    wall = time.perf_counter() - t0
    return wall, np.asarray(resp.states)


def main(argv=None):
    import argparse

    from scenarios.inprocess import run_inprocess
    from scenarios.spec import load_scenario

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenario", nargs="?", default="wheels-and-arm",
                        help="shipped scenario name or .toml path (default: %(default)s)")
    scenario = load_scenario(parser.parse_args(argv).scenario)
    paths = _fmu_paths()
    repeat = 3
    rows = []
    for coupling in ("gauss-seidel", "jacobi"):
        full, floor, totals = [], [], []
        for _ in range(repeat):   # alternate so both see the same machine load
            per_step, total = scenario_step_cost(scenario, paths, coupling)
            full.append(per_step)
            totals.append(total)
            floor.append(floor_step_cost(scenario, coupling))
        f, fl = statistics.median(full), statistics.median(floor)
        rows.append((coupling, f, fl, statistics.median(totals)))
    inproc = min(run_inprocess(scenario).wall_time for _ in range(repeat))
    print(f"scenario {scenario.name}: {scenario.n_steps} steps of {scenario.step * 1e3:g} ms")
    print()
    print("| coupling | scenario step [us] | two trivial FMUs [us] | ratio | full run wall [s] |")
    print("|---|---|---|---|---|")
    for coupling, f, fl, total in rows:
        print(f"| {coupling} | {f * 1e6:.1f} | {fl * 1e6:.1f} | {f / fl:.2f} | {total:.2f} |")
    print()
    print(f"in-process loop (plant/ + controller/, no FMUs): {inproc:.3f} s "
          f"({inproc / scenario.n_steps * 1e6:.1f} us/step)")
    if scenario.tracked_arm == 1:
        pc_wall, pc_states = python_control_run(scenario)
        ours = run_inprocess(scenario)
        theta = [ours.column(n) for n in ("theta1", "theta2", "theta3")]
        diff = max(float(np.max(np.abs(pc_states[i] - theta[i]))) for i in range(3))
        fmu_total = rows[0][3]
        print(f"python-control (nlsys + create_statefbk_iosystem gain schedule, "
              f"input_output_response RK45 rtol 1e-6): {pc_wall:.2f} s; "
              f"FMU co-simulation (Gauss-Seidel, whole run incl. start-up) {fmu_total:.2f} s "
              f"-> {pc_wall / fmu_total:.1f}x faster; max angle difference "
              f"{diff:.2e} rad (continuous vs 1 ms sampled control)")


if __name__ == "__main__":
    main()
