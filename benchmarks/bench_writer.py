"""``result.csv`` writer: the block writer against ``numpy.savetxt`` row by row, same rows.

Run from the repository root: ``python benchmarks/bench_writer.py [--rounds 5]``.

The rows are those of real runs (the in-process loop, the same columns the FMU runs record):
``wheels`` (12 s at 1 ms, 12 001 rows) and the same task run for 120 s (120 001 rows: the
robot settles after the trajectory and most columns then repeat). Each round writes the rows
in blocks of 1000 (as the master hands them to its sink) to a file in a temporary folder, with
:class:`scenarios.results.ResultWriter` as it writes (the C formatter where a compiler exists),
with the same writer formatting in Python (``WACROBOT_PYTHON_CSV=1``) and with the row-by-row
writer it replaced (:func:`scenarios.csvtext.savetxt_rows` with the same time texts),
alternately; medians over the rounds. The files are compared byte for byte. Numbers only;
nothing is asserted.
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

BLOCK = 1000


def _rows(stop_time):
    from scenarios.inprocess import run_inprocess
    from scenarios.spec import load_scenario

    scenario = load_scenario("wheels").with_overrides(stop_time=stop_time)
    run = run_inprocess(scenario)
    return scenario, run.columns, run.data


def _write_blocks(path, scenario, columns, data):
    from scenarios.results import ResultWriter

    with ResultWriter(path, scenario, columns) as writer:
        for lo in range(0, len(data), BLOCK):
            writer.write(data[lo:lo + BLOCK])


def _write_savetxt(path, scenario, columns, data):
    """The writer before block formatting: savetxt per block, the time texts put in front."""
    import numpy as np

    from scenarios.csvtext import savetxt_rows
    from scenarios.results import ERROR_COLUMNS, error_columns, time_texts

    with open(path, "w", encoding="ascii", newline="\n") as f:
        f.write(",".join(f'"{n}"' for n in list(columns) + list(ERROR_COLUMNS)) + "\n")
        for lo in range(0, len(data), BLOCK):
            rows = data[lo:lo + BLOCK]
            full = np.hstack([rows, error_columns(scenario, columns, rows)])
            times = time_texts(scenario.start_time, scenario.step, lo, len(rows))
            f.write(savetxt_rows(full[:, 1:], first=times))
            f.flush()


def measure(rounds=5, stop_times=(12.0, 120.0)) -> list[dict]:
    """Per case: rows, values, medians [s] of the writers (``block``: as the writer writes;
    ``python_block``: its Python formatter; ``savetxt``), ratios, identical bytes."""
    from scenarios.csvtext import PYTHON_VARIABLE, c_formatter

    results = []
    with tempfile.TemporaryDirectory() as tmp:
        for stop in stop_times:
            scenario, columns, data = _rows(stop)
            a, b = Path(tmp) / "block.csv", Path(tmp) / "savetxt.csv"
            c = Path(tmp) / "python-block.csv"
            t_block, t_python, t_savetxt = [], [], []
            for _ in range(rounds):
                t = time.perf_counter()
                _write_blocks(a, scenario, columns, data)
                t_block.append(time.perf_counter() - t)
                os.environ[PYTHON_VARIABLE] = "1"
                try:
                    t = time.perf_counter()
                    _write_blocks(c, scenario, columns, data)
                    t_python.append(time.perf_counter() - t)
                finally:
                    del os.environ[PYTHON_VARIABLE]
                t = time.perf_counter()
                _write_savetxt(b, scenario, columns, data)
                t_savetxt.append(time.perf_counter() - t)
            block, savetxt = statistics.median(t_block), statistics.median(t_savetxt)
            python = statistics.median(t_python)
            results.append({"case": f"wheels {stop:g} s", "rows": len(data),
                            "values": data.shape[0] * (data.shape[1] + 6),
                            "megabytes": a.stat().st_size / 1e6, "block": block,
                            "python_block": python, "savetxt": savetxt,
                            "ratio": savetxt / block, "python_ratio": savetxt / python,
                            "c_in_use": c_formatter() is not None,
                            "identical": a.read_bytes() == b.read_bytes() == c.read_bytes()})
    return results


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=5)
    args = parser.parse_args(argv)
    print(f"load average before: {', '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print("| rows | file [MB] | savetxt [s] | block writer, Python [s] | block writer [s] "
          "| savetxt / block | C in use | bytes identical |")
    print("|---|---|---|---|---|---|---|---|")
    for r in measure(args.rounds):
        print(f"| {r['case']}: {r['rows']} | {r['megabytes']:.1f} | {r['savetxt']:.3f} | "
              f"{r['python_block']:.3f} | {r['block']:.3f} | **{r['ratio']:.1f}x** | "
              f"{r['c_in_use']} | {r['identical']} |")
    print(f"load average after: {', '.join(f'{x:.2f}' for x in os.getloadavg())}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
