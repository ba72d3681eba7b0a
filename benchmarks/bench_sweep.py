"""Benchmark of ``wacrobot sweep``: runs per second on Dask (1 and 2 workers) vs a plain loop.

Run from the repository root:
``python benchmarks/bench_sweep.py [--samples 4] [--engine fmu|native|inprocess]``.

The runs are the first ``--samples`` draws of the shipped ``mismatch`` sweep (wheels-and-arm,
12 s, steps 1/2/4 ms x both couplings: 6 runs per draw), so the per-run cost is that of a real
sweep. Measured in one process, in rounds that alternate so that load changes hit all alike:

* **plain loop**: :func:`scenarios.sweep.driver.run_serial`, the same per-sample function in a
  loop in this process (BLAS single-threaded, as on a Dask worker);
* **Dask, 1 worker** and **Dask, 2 workers**: :func:`scenarios.sweep.driver.run_sweep` on a
  LocalCluster started once per size (start-up timed apart, and every worker warmed up with one
  run, so both sides pay FMU extraction and imports before the clock starts).

Wall times on a shared machine measure the share of the CPU the runs got as much as the runs;
so the benchmark also counts CPU seconds: the driver process (with the LocalCluster's scheduler,
which runs in it) plus every worker process (``psutil`` on each worker). From the 1-worker CPU
per run (Dask's per-run overhead included) it estimates a 100 000-run sweep on a 64-worker
cluster: CPU per run x 100 000 / 64, plus the measured start-up; it assumes dedicated cores as
fast as these and the scheduler not the bottleneck (Dask's scheduler handles a few thousand
tasks per second; these runs take about a second each).

Numbers only; nothing is asserted.
"""
from __future__ import annotations

import argparse
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))   # runnable as a script or with -m from the repository root


def _sweep(samples):
    from scenarios.sweep.cli import _sweep_path
    from scenarios.sweep.spec import load_sweep

    return load_sweep(_sweep_path("mismatch")).with_draws(samples)


def _worker_cpu():
    """On a worker: CPU seconds (user + system) of its process so far."""
    import psutil

    t = psutil.Process().cpu_times()
    return t.user + t.system


def _fresh(folder: Path) -> Path:
    shutil.rmtree(folder, ignore_errors=True)
    return folder


def _fmu_paths(engine: str, work: Path):
    """The FMUs of ``engine`` built into ``work`` (None for the in-process engine)."""
    from scenarios.runner import ensure_fmus

    if engine == "fmu":
        return ensure_fmus(work / "fmu", quiet=True)
    if engine == "native":
        from scenarios.packaging.native import ensure_native_fmus
        return ensure_native_fmus(work / "fmu-native", names=("WAcrobotPlant",
                                                              "WAcrobotController"), quiet=True)
    return None


def _start_clusters(warm, work: Path, engine: str, paths) -> dict:
    """workers -> (cluster, client, start-up seconds) for 1 and 2 workers, each worker warm."""
    from distributed import Client

    from scenarios.sweep.driver import local_cluster, run_sweep

    clusters = {}
    for workers in (1, 2):
        t0 = time.perf_counter()
        cluster = local_cluster(workers)
        client = Client(cluster)
        client.wait_for_workers(workers)
        started = time.perf_counter() - t0
        # warm every worker: one run each, pinned by running as many runs as workers
        run_sweep(warm.with_draws(1), _fresh(work / "warm"), engine=engine,
                  fmu_paths=paths, client=client, progress=False)
        clusters[workers] = (cluster, client, started)
    return clusters


def _timed_rounds(sweep, work: Path, engine: str, paths, clusters: dict, rounds: int):
    """Alternating rounds of the plain loop and each cluster: (wall times, CPU times) by how."""
    from scenarios.sweep.driver import run_serial, run_sweep

    n = sweep.size
    times: dict = {"loop": [], 1: [], 2: []}
    cpu: dict = {"loop": [], 1: [], 2: []}     # CPU seconds of driver (+ scheduler) + workers
    for r in range(rounds):
        t, c = time.perf_counter(), time.process_time()
        run_serial(sweep, _fresh(work / "loop"), engine=engine, fmu_paths=paths)
        times["loop"].append(time.perf_counter() - t)
        cpu["loop"].append(time.process_time() - c)
        for workers, (_, client, _) in clusters.items():
            before = sum(client.run(_worker_cpu).values())
            t, c = time.perf_counter(), time.process_time()
            out = run_sweep(sweep, _fresh(work / f"dask{workers}"), engine=engine,
                            fmu_paths=paths, client=client, progress=False)
            times[workers].append(time.perf_counter() - t)
            cpu[workers].append(time.process_time() - c
                                + sum(client.run(_worker_cpu).values()) - before)
            assert out.ran == n, out
        print(f"round {r + 1}: wall (CPU) loop {times['loop'][-1]:.1f} s "
              f"({cpu['loop'][-1]:.1f} s), 1 worker {times[1][-1]:.1f} s ({cpu[1][-1]:.1f} s), "
              f"2 workers {times[2][-1]:.1f} s ({cpu[2][-1]:.1f} s) "
              f"(load {os.getloadavg()[0]:.1f})", flush=True)
    return times, cpu


def _report(n: int, times: dict, cpu: dict, startup: dict, same: bool) -> None:
    """Print the table, the Dask overhead and the 100 000-run estimate."""
    loop, one, two = (statistics.median(times[k]) for k in ("loop", 1, 2))
    cloop, cone, ctwo = (statistics.median(cpu[k]) for k in ("loop", 1, 2))
    print()
    print("| how | wall for the runs [s] | runs/s | wall per run [s] | CPU per run [s] "
          "| runs/s vs plain loop |")
    print("|---|---|---|---|---|---|")
    print(f"| plain loop, one process | {loop:.1f} | {n / loop:.2f} | {loop / n:.3f} "
          f"| {cloop / n:.3f} | 1.00 |")
    for k, t, c in ((1, one, cone), (2, two, ctwo)):
        print(f"| Dask LocalCluster, {k} worker{'s' if k > 1 else ''} (start-up "
              f"{startup[k]:.1f} s apart) | {t:.1f} | {n / t:.2f} | {t / n:.3f} "
              f"| {c / n:.3f} | {loop / t:.2f} |")
    print()
    print(f"Dask overhead per run: wall (1 worker - loop) {1e3 * (one - loop) / n:+.0f} ms, "
          f"CPU (driver + scheduler + workers, 1 worker - loop) {1e3 * (cone - cloop) / n:+.0f} "
          f"ms ({100 * (cone - cloop) / cloop:+.1f} %); 2-worker speed-up over 1 worker: "
          f"{one / two:.2f}; tables identical (loop vs 2 workers): {same}")
    per_run = cone / n      # on a dedicated core a run's wall time is its CPU time
    big = 100_000 * per_run / 64 + startup[1]
    print(f"Estimate, 100 000 such runs on 64 dedicated single-thread workers: "
          f"{100_000 * per_run / 3600:.1f} CPU-hours / 64 + start-up = {big:.0f} s "
          f"= {big / 3600:.2f} h (per run {per_run:.3f} s of CPU, Dask included)")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=4,
                        help="draws of the mismatch sweep (6 runs each; default %(default)s)")
    parser.add_argument("--engine", choices=("fmu", "native", "inprocess"), default="fmu")
    parser.add_argument("--rounds", type=int, default=2, help="alternating rounds")
    args = parser.parse_args(argv)

    from scenarios.sweep.driver import run_serial

    work = Path(tempfile.mkdtemp(prefix="wacrobot_bench_sweep_"))
    paths = _fmu_paths(args.engine, work)
    sweep = _sweep(args.samples)
    warm = _sweep(1).with_draws(1)
    n = sweep.size
    print(f"{n} runs ({args.samples} draws of mismatch x 6 grid points), engine {args.engine}, "
          f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}", flush=True)

    run_serial(warm, _fresh(work / "warm"), engine=args.engine, fmu_paths=paths)
    clusters = _start_clusters(warm, work, args.engine, paths)
    times, cpu = _timed_rounds(sweep, work, args.engine, paths, clusters, args.rounds)
    same = ((work / "loop" / "samples.csv").read_text()
            == (work / "dask2" / "samples.csv").read_text())
    for cluster, client, _ in clusters.values():
        client.close()
        cluster.close()
    _report(n, times, cpu, {k: started for k, (_, _, started) in clusters.items()}, same)
    shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
