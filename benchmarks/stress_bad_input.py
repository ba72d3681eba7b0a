"""Stress: the bad-input cases many times, each run in a fresh process, hunting aborts at exit.

Not part of CI. Issue 9 saw, once, a script of step-size cases abort at process exit with
``corrupted double-linked list`` four runs in a row and never again in 50 reruns: heap damage
that shows only when the interpreter (and pythonfmu's C++ side) is torn down. Each run here is a
new Python process that drives one family of bad calls through the FMUs and exits normally; the
parent records its exit code (a negative one is a signal: -6 SIGABRT, -11 SIGSEGV) and any
glibc heap message on stderr.

Families (``--kind``):

* ``fmi``: every row of ``tests/test_integrity.py::FMI_CASES`` (fatal set calls, refused states,
  huge steps, calls after terminate), each on its own instance, freed afterwards;
* ``steps``: a plant and a controller instance stepped with good and bad communication steps
  (1 ms, 20 ms, 0.5 s, 101 s, 1e300, inf, nan, 0, -1 ms) and huge held torques;
* ``master``: the fmpy master on the closed loop at steps from 1 ms to 50 ms (Jacobi and
  Gauss-Seidel; the large ones fail with a discard), the way the original script did.

Run from the repository root::

    python benchmarks/stress_bad_input.py --runs 50 [--kind fmi steps master] [--fmu-dir DIR]

(without ``--fmu-dir`` the FMUs are built into a temporary folder first). Results go to
docs/importing.md by hand.
"""
from __future__ import annotations

import argparse
import collections
import importlib.util
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

HEAP_MESSAGES = ("corrupted", "double free", "free():", "malloc():", "Segmentation fault",
                 "Aborted", "munmap_chunk", "realloc():")
KINDS = ("fmi", "steps", "master")


def _integrity_tests():
    spec = importlib.util.spec_from_file_location("test_integrity",
                                                  ROOT / "tests" / "test_integrity.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def worker_fmi(fmu_dir: Path) -> int:
    from fmpy import extract

    tests = _integrity_tests()
    unzipped = {}
    for name in ("WAcrobotPlant", "WAcrobotController"):
        path = fmu_dir / f"{name}.fmu"
        unzipped[name] = (path, extract(str(path)))
    done = 0
    for _, fmu_name, state, action, expected, _fragment in tests.FMI_CASES:
        fmu = tests.Raw(*unzipped[fmu_name], state)
        try:
            status = action(fmu)
            if status != expected:
                print(f"unexpected status {status} (expected {expected})", file=sys.stderr)
                return 3
            done += 1
        finally:
            fmu.free()
    print(f"{done} cases")
    return 0


def worker_steps(fmu_dir: Path) -> int:
    from fmpy import extract

    tests = _integrity_tests()
    plant = tests.Raw(fmu_dir / "WAcrobotPlant.fmu",
                      extract(str(fmu_dir / "WAcrobotPlant.fmu")), "initialized")
    controller = tests.Raw(fmu_dir / "WAcrobotController.fmu",
                           extract(str(fmu_dir / "WAcrobotController.fmu")), "initialized")
    statuses = collections.Counter()
    # Each FMU's own time: a refused step does not advance it, and a doStep that does not
    # start there is refused (FMI 2.0), which would hide the bad steps behind that refusal.
    t = {"plant": 0.0, "controller": 0.0}
    for h in (1e-3, 0.02, 0.5, 101.0, 1e300, math.inf, math.nan, 0.0, -1e-3):
        for tau1 in (0.0, 1e3, 1e160, 1e306):
            plant.set_real("tau1", tau1)
            controller.set_real("theta2", tau1)
            for name, fmu in (("plant", plant), ("controller", controller)):
                status = fmu.do_step(t[name], h)
                statuses[status] += 1
                if status == 0:
                    t[name] += h
    plant.free()
    controller.free()
    print(dict(statuses))
    return 0


def worker_master(fmu_dir: Path) -> int:
    from scenarios.runner import CONTROLLER, PLANT, run_scenario_fmu
    from scenarios.spec import load_scenario

    paths = {PLANT: fmu_dir / f"{PLANT}.fmu", CONTROLLER: fmu_dir / f"{CONTROLLER}.fmu"}
    base = load_scenario("wheels").with_overrides(stop_time=2.0)
    outcomes = []
    for coupling in ("jacobi", "gauss-seidel"):
        for h in (1e-3, 4e-3, 1e-2, 2e-2, 5e-2):
            result = run_scenario_fmu(base, paths, coupling=coupling, step=h)
            outcomes.append("ok" if result.ok else "failed")
    print(collections.Counter(outcomes))
    return 0


WORKERS = {"fmi": worker_fmi, "steps": worker_steps, "master": worker_master}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=20, help="processes per kind")
    parser.add_argument("--kind", nargs="+", choices=KINDS, default=list(KINDS))
    parser.add_argument("--fmu-dir", help="FMUs to use (default: build them into a temp dir)")
    parser.add_argument("--worker", choices=KINDS, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)

    if args.worker:
        return WORKERS[args.worker](Path(args.fmu_dir))

    with tempfile.TemporaryDirectory(prefix="wacrobot_stress_") as tmp:
        fmu_dir = Path(args.fmu_dir) if args.fmu_dir else Path(tmp)
        if not args.fmu_dir:
            from scenarios.packaging.build import build_fmus
            build_fmus(fmu_dir)
        env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
        print("| kind | runs | exit 0 | other exit codes | signals | heap messages | s/run |")
        print("|---|---|---|---|---|---|---|")
        bad = 0
        for kind in args.kind:
            codes = collections.Counter()
            heap = collections.Counter()
            t0 = time.perf_counter()
            for _ in range(args.runs):
                proc = subprocess.run([sys.executable, __file__, "--worker", kind,
                                       "--fmu-dir", str(fmu_dir)], env=env, cwd=ROOT,
                                      capture_output=True, text=True, timeout=600)
                codes[proc.returncode] += 1
                for text in HEAP_MESSAGES:
                    if text in proc.stderr:
                        heap[text] += 1
                if proc.returncode != 0:
                    bad += 1
                    tail = proc.stderr.strip().splitlines()[-3:]
                    print(f"  {kind}: exit {proc.returncode}: {' | '.join(tail)}",
                          file=sys.stderr)
            per_run = (time.perf_counter() - t0) / args.runs
            others = {c: n for c, n in codes.items() if c > 0}
            signals = {c: n for c, n in codes.items() if c < 0}
            print(f"| {kind} | {args.runs} | {codes.get(0, 0)} | {others or '-'} | "
                  f"{signals or '-'} | {dict(heap) or '-'} | {per_run:.1f} |", flush=True)
        print(f"machine: {os.cpu_count()} cores, shared with other sessions; python "
              f"{sys.version.split()[0]}")
        return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
