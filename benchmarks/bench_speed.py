"""Every speed figure of issue 25 in one command, as ratios and against the C host floor.

Run from the repository root: ``python benchmarks/bench_speed.py [--repeat 5] [--sweeps 1]``
(``--quick``: fewer repetitions, no sweep). It builds both FMU flavours and the C host of
``tests/c_host`` into a temporary folder, then measures, each as the median of ``--repeat``
runs, alternating where two things are compared so that a change of load hits both alike:

1. **cold run**: ``wacrobot run wheels --native --no-figures --no-animation`` in a fresh
   process (``python -m scenarios.cli``; the interpreter's start included, bytecode cached as
   after an install), against the C host running the same 12 s loop (its whole process:
   loading the three native FMUs, the controller design, 12 000 steps);
2. **120 s scenario through the CLI**: the same command on ``wheels`` run for 120 s, pythonfmu
   FMUs against native ones (``result.csv`` of 49 MB included);
3. **200-run sweep**: ``wacrobot sweep`` of ``wheels-and-arm`` (12 s at 1 ms) with +-10 % on
   the six masses and inertias, ``--engine native --workers 2``, the whole command (cluster
   start-up, runs, summary and figures);
4. **pythonfmu plant step / plumbing floor**: setReal(tau1, tau2) + doStep(1 ms) + getReal of
   the 9 outputs on the plant FMU against the same calls on ``trivial_fmu.py``
   (:mod:`benchmarks.common`), alternating rounds;
5. **native stepping loop / C host**: the master's stepping loop (``step_wall_time / steps``)
   on ``wheels`` with the native FMUs, stepping in C (:mod:`scenarios.engine.step_loop`) and in
   Python (``WACROBOT_PYTHON_LOOP=1``), against the C host's time per step (its 12 s run minus
   a one-step run, over 12 000 steps);
6. **result.csv writer**: the block writer (its C formatter, and its Python formatter)
   against ``numpy.savetxt`` on the same rows (``bench_writer.py``).

The load average is printed before and after: on a shared machine only the ratios mean much.
Numbers only; nothing is asserted.
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))      # the C host's configuration writer

PLANT, CONTROLLER = "WAcrobotPlant", "WAcrobotController"
SWEEP = """\
description = "bench_speed: +-10 % on masses and inertias"
scenario = "wheels-and-arm"
samples = 200
seed = 1

[vary]
"plant.m1" = { distribution = "uniform", low = 0.9, high = 1.1, relative = true }
"plant.m2" = { distribution = "uniform", low = 0.9, high = 1.1, relative = true }
"plant.m3" = { distribution = "uniform", low = 0.9, high = 1.1, relative = true }
"plant.I1" = { distribution = "uniform", low = 0.9, high = 1.1, relative = true }
"plant.I2" = { distribution = "uniform", low = 0.9, high = 1.1, relative = true }
"plant.I3" = { distribution = "uniform", low = 0.9, high = 1.1, relative = true }
"""


def _load() -> str:
    return ", ".join(f"{x:.2f}" for x in os.getloadavg())


def _environment() -> dict:
    """A user's environment: this checkout first on the path, bytecode cached."""
    env = dict(os.environ)
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT)] + [p for p in
                                                       env.get("PYTHONPATH", "").split(os.pathsep)
                                                       if p])
    return env


def _wall(cmd, env=None, cwd=None) -> float:
    t = time.perf_counter()
    subprocess.run(cmd, check=True, env=env, cwd=cwd, stdout=subprocess.DEVNULL,
                   stderr=subprocess.DEVNULL)
    return time.perf_counter() - t


class Setup:
    """FMUs of both flavours, the C host and its configurations, in ``tmp``."""

    def __init__(self, tmp: Path):
        from test_native_c_host import HOST_SOURCE, write_config

        from scenarios.packaging.build import build_fmus
        from scenarios.packaging.native import build_native_fmus, find_compiler, fmi_header_dir
        from scenarios.spec import load_scenario

        self.tmp = tmp
        self.native = tmp / "fmu-native"
        self.python = tmp / "fmu"
        build_native_fmus(self.native)
        build_fmus(self.python, names=[PLANT, CONTROLLER])
        self.host = tmp / "wacrobot_host"
        subprocess.run([find_compiler(), "-std=c99", "-O2", f"-I{fmi_header_dir()}",
                        str(HOST_SOURCE), "-o", str(self.host), "-ldl"], check=True)
        wheels = load_scenario("wheels")
        self.steps = wheels.n_steps
        self.host_full, self.host_one = tmp / "host-12s.cfg", tmp / "host-1step.cfg"
        write_config(self.host_full, self.native, wheels, tmp / "unzip-full")
        write_config(self.host_one, self.native, wheels, tmp / "unzip-one",
                     stop_time=wheels.step)
        self.long = tmp / "wheels-120s.toml"
        text = (ROOT / "scenarios" / "wheels.toml").read_text()
        self.long.write_text(text.replace("stop_time = 12.0", "stop_time = 120.0"))
        self.sweep = tmp / "masses.toml"
        self.sweep.write_text(SWEEP)
        self.env = _environment()

    def cli(self, *args):
        return [sys.executable, "-m", "scenarios.cli", *args]

    def paths(self, native=True) -> dict:
        folder = self.native if native else self.python
        return {n: folder / f"{n}.fmu" for n in (PLANT, CONTROLLER)}


def cold_run(s: Setup, repeat: int) -> dict:
    cmd = s.cli("run", "wheels", "--native", "--fmu-dir", str(s.native), "--no-figures",
                "--no-animation", "--quiet", "--out", str(s.tmp / "cold"))
    _wall(cmd, s.env, s.tmp)            # bytecode written, files in the page cache
    runs, hosts = [], []
    for _ in range(repeat):
        runs.append(_wall(cmd, s.env, s.tmp))
        hosts.append(_wall([str(s.host), str(s.host_full)]))
    run, host = statistics.median(runs), statistics.median(hosts)
    return {"run": run, "host": host, "ratio": run / host}


def long_scenario(s: Setup, repeat: int) -> dict:
    native, python = [], []
    for i in range(repeat):
        for flavour, times in (("native", native), ("pythonfmu", python)):
            args = ["run", str(s.long), "--no-figures", "--no-animation", "--quiet", "--out",
                    str(s.tmp / f"long-{flavour}")]
            args += (["--native", "--fmu-dir", str(s.native)] if flavour == "native"
                     else ["--fmu-dir", str(s.python)])
            if i == 0 and flavour == "native":
                _wall(s.cli(*args), s.env, s.tmp)        # warm-up
            times.append(_wall(s.cli(*args), s.env, s.tmp))
    n, p = statistics.median(native), statistics.median(python)
    return {"native": n, "pythonfmu": p, "ratio": p / n}


def sweep(s: Setup, repeat: int) -> dict:
    import shutil

    times = []
    for i in range(repeat):
        out = s.tmp / f"sweep-{i}"
        shutil.rmtree(out, ignore_errors=True)
        times.append(_wall(s.cli("sweep", str(s.sweep), "--engine", "native", "--workers", "2",
                                 "--fmu-dir", str(s.native), "--quiet", "--out", str(out)),
                           s.env, s.tmp))
    return {"wall": statistics.median(times), "runs": times}


def plant_floor(rounds: int) -> dict:
    from benchmarks.common import plumbing_floor, time_fmu_steps, trivial_fmu
    from scenarios.packaging.build import build_fmus

    trivial_fmu()          # built before any FMU is instantiated (see benchmarks/common.py)
    fmu = build_fmus(tempfile.mkdtemp(prefix="wacrobot_bench_speed_"),
                     names=[PLANT])[PLANT]
    outputs = ("theta1", "theta2", "theta3", "omega1", "omega2", "omega3", "theta3_abs", "x",
               "energy")
    plant, floor = [], []
    for _ in range(rounds):
        plant.append(time_fmu_steps(fmu, ("tau1", "tau2"), outputs, input_values=[0.0, 0.0],
                                    start_values={"theta2_start": 0.2, "theta3_start": -0.3},
                                    repeat=5))
        floor.append(plumbing_floor(2, len(outputs), repeat=5))
    ratios = [p / f for p, f in zip(plant, floor)]
    return {"plant": statistics.median(plant), "floor": statistics.median(floor),
            "ratio": statistics.median(ratios), "rounds": ratios}


def native_loop(s: Setup, repeat: int) -> dict:
    from scenarios.engine import step_loop
    from scenarios.runner import run_scenario_fmu
    from scenarios.spec import load_scenario

    wheels = load_scenario("wheels")
    c_loop, py_loop, host = [], [], []
    for _ in range(repeat):
        for flag, times in (("0", c_loop), ("1", py_loop)):
            os.environ[step_loop.DISABLE_VARIABLE] = flag
            result = run_scenario_fmu(wheels, s.paths(native=True))
            times.append(result.step_wall_time / result.steps)
        full = _wall([str(s.host), str(s.host_full)])
        one = _wall([str(s.host), str(s.host_one)])
        host.append(max(full - one, 1e-9) / s.steps)
    os.environ.pop(step_loop.DISABLE_VARIABLE, None)
    c, p, h = (statistics.median(x) for x in (c_loop, py_loop, host))
    return {"c_loop": c, "python_loop": p, "host": h, "ratio": c / h,
            "python_ratio": p / h, "c_in_use": step_loop.available()}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5, help="runs per median (default 5)")
    parser.add_argument("--sweeps", type=int, default=1, help="sweep commands (default 1)")
    parser.add_argument("--quick", action="store_true", help="3 runs per median, no sweep")
    args = parser.parse_args(argv)
    repeat = 3 if args.quick else args.repeat
    import platform

    print(f"load average before: {_load()}; Python {platform.python_version()}, "
          f"{os.cpu_count()} cores, {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}")
    with tempfile.TemporaryDirectory(prefix="wacrobot_bench_speed_") as tmp:
        s = Setup(Path(tmp))
        rows = []
        r = cold_run(s, repeat)
        rows.append(("cold `run wheels --native --no-figures --no-animation`",
                     f"{r['run']:.2f} s (C host, same loop, whole process: {r['host']:.3f} s; "
                     f"{r['ratio']:.0f}x)", "<= 1.0 s", r["run"] <= 1.0))
        r = long_scenario(s, max(2, repeat // 2))
        rows.append(("120 s scenario through the CLI: pythonfmu / native",
                     f"{r['ratio']:.1f}x ({r['pythonfmu']:.2f} s / {r['native']:.2f} s)",
                     ">= 5x", r["ratio"] >= 5.0))
        if not args.quick and args.sweeps > 0:
            r = sweep(s, args.sweeps)
            rows.append(("200-run native sweep, 2 workers, whole command",
                         f"{r['wall']:.1f} s (runs: {', '.join(f'{t:.1f}' for t in r['runs'])})",
                         "<= 6 s", r["wall"] <= 6.0))
        r = native_loop(s, repeat)
        rows.append(("native stepping loop (master) / C host per step",
                     f"{r['ratio']:.1f}x ({r['c_loop'] * 1e6:.2f} us vs {r['host'] * 1e6:.2f} "
                     f"us; Python loop {r['python_loop'] * 1e6:.2f} us = "
                     f"{r['python_ratio']:.1f}x; C loop in use: {r['c_in_use']})",
                     "<= 5x", r["ratio"] <= 5.0))
        r = plant_floor(3)
        rows.append(("pythonfmu plant step / plumbing floor",
                     f"{r['ratio']:.2f} ({r['plant'] * 1e6:.1f} us / {r['floor'] * 1e6:.1f} us; "
                     f"rounds {', '.join(f'{x:.2f}' for x in r['rounds'])})", "<= 1.8",
                     r["ratio"] <= 1.8))
        from benchmarks.bench_writer import measure
        for w in measure(rounds=repeat):
            rows.append((f"result.csv, {w['case']} ({w['megabytes']:.0f} MB): savetxt / block "
                         "writer", f"{w['ratio']:.1f}x ({w['savetxt']:.2f} s / {w['block']:.2f} "
                         f"s; C formatter in use: {w['c_in_use']}; in Python "
                         f"{w['python_block']:.2f} s = {w['python_ratio']:.1f}x; bytes "
                         f"identical: {w['identical']})", "faster, same bytes",
                         w["identical"] and w["ratio"] > 1.0))
    print("| figure | measured | target | met |")
    print("|---|---|---|---|")
    for name, value, target, met in rows:
        print(f"| {name} | {value} | {target} | {'yes' if met else 'no'} |")
    print(f"load average after: {_load()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
