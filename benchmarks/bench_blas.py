"""Design time of the default gain schedule with the BLAS thread pool as is vs one BLAS thread,
on an idle machine and with another core kept busy.

Run from the repository root: ``python benchmarks/bench_blas.py [--rounds 5] [--repeat 3]``.
The default schedule (25 LQR points, ``controller.GainSchedule()``) is designed in this process
alternately

- "as is": with :func:`controller.blas.single_blas_thread` replaced by a no-op, i.e. the BLAS
  libraries keep the thread count they have (OpenBLAS: one per core unless
  ``OPENBLAS_NUM_THREADS`` says otherwise), what every design cost before the limit;
- "1 thread": as the project designs it now (limited to one BLAS thread);

first with nothing started by this script, then with one busy-loop process
(``python -c 'while True: pass'``) that the script starts and kills. Figures are medians over
rounds of the best of ``--repeat`` designs; ratios are taken within each round.

``--fmu-hosts`` adds the user's view: ``exitInitializationMode`` (where the controller FMU
designs its gains) of the pythonfmu controller FMU in fresh fmpy host processes, alternately a
complete host and one without threadpoolctl (hidden by an import hook: the FMU then designs
with BLAS's own thread pool), 5 instances each after a first one. Results go to
docs/performance.md (Controller section) by hand.
"""
from __future__ import annotations

import argparse
import contextlib
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import controller.schedule as schedule  # noqa: E402
from benchmarks.bench_mainjob import machine  # noqa: E402
from controller import GainSchedule, blas_limit_problem  # noqa: E402


def _design_seconds(limited: bool, repeat: int) -> float:
    """Best of ``repeat`` designs of the default schedule [s]."""
    real = schedule.single_blas_thread
    if not limited:
        schedule.single_blas_thread = contextlib.nullcontext
    try:
        best = float("inf")
        for _ in range(repeat):
            t0 = time.perf_counter()
            GainSchedule()
            best = min(best, time.perf_counter() - t0)
        return best
    finally:
        schedule.single_blas_thread = real


def _blas_description() -> str:
    from threadpoolctl import threadpool_info
    libs = [lib for lib in threadpool_info() if lib["user_api"] == "blas"]
    return "; ".join(f"{lib['internal_api']} {lib['version']} ({lib['prefix']}, "
                     f"{lib.get('threading_layer', '?')}, {lib['num_threads']} threads)"
                     for lib in libs) or "no BLAS found by threadpoolctl"


def _measure(label: str, rounds: int, repeat: int) -> dict:
    as_is, one, ratios = [], [], []
    for _ in range(rounds):
        a = _design_seconds(False, repeat)
        b = _design_seconds(True, repeat)
        as_is.append(a)
        one.append(b)
        ratios.append(a / b)
    row = dict(label=label, as_is=statistics.median(as_is), one=statistics.median(one),
               ratio=statistics.median(ratios), ratios=sorted(ratios),
               as_is_range=(min(as_is), max(as_is)), one_range=(min(one), max(one)))
    print(f"  {label:<28} as is {row['as_is'] * 1e3:7.1f} ms "
          f"({row['as_is_range'][0] * 1e3:.0f}-{row['as_is_range'][1] * 1e3:.0f})   "
          f"1 thread {row['one'] * 1e3:6.1f} ms "
          f"({row['one_range'][0] * 1e3:.0f}-{row['one_range'][1] * 1e3:.0f})   "
          f"ratio {row['ratio']:.1f} (rounds {', '.join(f'{r:.1f}' for r in row['ratios'])})",
          flush=True)
    return row


_FMU_HOST = """
import importlib.abc, statistics, sys, time
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
path, host = sys.argv[1], sys.argv[2]
if host == "without threadpoolctl":
    class Missing(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path=None, target=None):
            if name == "threadpoolctl" or name.startswith("threadpoolctl."):
                raise ModuleNotFoundError(f"No module named {name!r}", name=name)
    sys.meta_path.insert(0, Missing())
md = read_model_description(path)
folder = extract(path)
times = []
for k in range(6):
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=folder, instanceName=f"c{k}",
                    modelIdentifier=md.coSimulation.modelIdentifier)
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    t0 = time.perf_counter()
    fmu.exitInitializationMode()
    times.append(time.perf_counter() - t0)
    fmu.terminate()
    fmu.freeInstance()
print(statistics.median(times[1:]))
"""


def _fmu_hosts(rounds: int, busy_loop: bool) -> None:
    """Median exitInitializationMode of the controller FMU per host kind, ``rounds`` hosts each."""
    import tempfile

    from scenarios.packaging.build import build_fmus
    fmu = build_fmus(tempfile.mkdtemp(prefix="wacrobot_bench_blas_"),
                     names=["WAcrobotController"])["WAcrobotController"]
    busy = subprocess.Popen([sys.executable, "-c", "while True: pass"]) if busy_loop else None
    try:
        results = {"complete host": [], "without threadpoolctl": []}
        for _ in range(rounds):
            for host, times in results.items():
                out = subprocess.run([sys.executable, "-c", _FMU_HOST, str(fmu), host],
                                     capture_output=True, text=True, check=True)
                times.append(float(out.stdout.split()[-1]))
    finally:
        if busy:
            busy.kill()
            busy.wait()
    label = "one busy-loop process" if busy_loop else "idle (nothing started)"
    print(f"  controller FMU exitInitializationMode, {label}: " + "; ".join(
        f"{host} {statistics.median(t) * 1e3:.0f} ms "
        f"({', '.join(f'{x * 1e3:.0f}' for x in sorted(t))})" for host, t in results.items()),
        flush=True)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=5, help="alternating as-is/1-thread rounds")
    parser.add_argument("--repeat", type=int, default=3, help="designs per measurement (best)")
    parser.add_argument("--fmu-hosts", action="store_true",
                        help="also time the controller FMU's initialisation in fmpy host "
                             "processes with and without threadpoolctl")
    args = parser.parse_args(argv)
    if args.rounds < 1 or args.repeat < 1:
        parser.error("--rounds and --repeat must be at least 1")

    GainSchedule()                     # imports, caches, threadpoolctl's library scan
    env = {k: os.environ[k] for k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS",
                                      "MKL_NUM_THREADS") if k in os.environ}
    print(f"{machine()}; thread environment: {env or 'none set'}")
    print(f"BLAS: {_blas_description()}")
    print(f"limit problem: {blas_limit_problem() or 'none (the limit applies)'}")
    print(f"load average before: {os.getloadavg()[0]:.2f}")
    _measure("idle (nothing started)", args.rounds, args.repeat)
    busy = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        time.sleep(0.5)
        _measure("one busy-loop process", args.rounds, args.repeat)
    finally:
        busy.kill()
        busy.wait()
    if args.fmu_hosts:
        _fmu_hosts(args.rounds, busy_loop=False)
        _fmu_hosts(args.rounds, busy_loop=True)
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
