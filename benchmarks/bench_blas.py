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
rounds of the best of ``--repeat`` designs; ratios are taken within each round. Results go to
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


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=5, help="alternating as-is/1-thread rounds")
    parser.add_argument("--repeat", type=int, default=3, help="designs per measurement (best)")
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
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
