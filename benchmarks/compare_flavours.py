"""All paper scenarios, both couplings, 12 s: native FMUs vs pythonfmu FMUs through our master.

Run from the repository root: ``python benchmarks/compare_flavours.py`` (builds both flavours
into a temporary folder). Prints, per scenario and coupling, the largest absolute difference
over the angles, rates and torques, and the wall time of each run. Exit code 1 if any
difference exceeds 1e-9 (issue 8's bar). CI checks the first 2 s of each
(tests/test_native_scenarios.py); this is the whole runs.
"""
from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.common import trivial_fmu  # noqa: E402,F401  (imports pythonfmu.builder first)

COMPARED = ("theta1", "theta2", "theta3", "omega1", "omega2", "omega3", "tau1", "tau2")
TOLERANCE = 1e-9


def main() -> int:
    from scenarios.packaging.build import build_fmus
    from scenarios.packaging.native import build_native_fmu
    from scenarios.runner import CONTROLLER, PLANT, run_scenario_fmu
    from scenarios.spec import COUPLINGS, PAPER_SCENARIOS, load_scenario

    worst_all = 0.0
    with tempfile.TemporaryDirectory(prefix="wacrobot_flavours_") as tmp:
        python = build_fmus(Path(tmp) / "python", names=[PLANT, CONTROLLER])
        native = {n: build_native_fmu(n, Path(tmp) / "native") for n in (PLANT, CONTROLLER)}
        print("| scenario | coupling | steps | max abs diff (angles, rates, torques) | "
              "pythonfmu [s] | native [s] |\n|---|---|---|---|---|---|")
        for name in PAPER_SCENARIOS:
            for coupling in COUPLINGS:
                s = load_scenario(name)
                t0 = time.perf_counter()
                a = run_scenario_fmu(s, python, coupling=coupling)
                t1 = time.perf_counter()
                b = run_scenario_fmu(s, native, coupling=coupling)
                t2 = time.perf_counter()
                a.raise_for_error()
                b.raise_for_error()
                worst = max(float(np.max(np.abs(a.column(k) - b.column(k)))) for k in COMPARED)
                worst_all = max(worst_all, worst)
                print(f"| {name} | {coupling} | {a.steps} | {worst:.3g} | {t1 - t0:.2f} | "
                      f"{t2 - t1:.2f} |", flush=True)
    print(f"\nlargest difference {worst_all:.3g} (bar {TOLERANCE:g}): "
          + ("PASS" if worst_all <= TOLERANCE else "FAIL"))
    return 0 if worst_all <= TOLERANCE else 1


if __name__ == "__main__":
    sys.exit(main())
