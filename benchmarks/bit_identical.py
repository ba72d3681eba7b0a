"""Byte-for-byte check of ``result.csv`` files before and after a refactoring.

A refactoring that must not change numbers (see issue 22) is checked in two steps::

    python benchmarks/bit_identical.py run BEFORE_DIR     # with the old code
    python benchmarks/bit_identical.py run AFTER_DIR      # with the new code
    python benchmarks/bit_identical.py compare BEFORE_DIR AFTER_DIR

``run`` writes every paper scenario in both FMU flavours (pythonfmu, native C) and both
couplings (Gauss-Seidel, Jacobi) to ``DIR/<flavour>-<coupling>/<scenario>/result.csv``, with
freshly built FMUs (``DIR/fmu``, ``DIR/fmu-native``) so that a stale cached FMU cannot hide a
change; ``--mode dynamic`` adds the dynamic-mode runs. ``compare`` compares every
``result.csv`` under the first folder with the same relative path under the second, byte for
byte, prints the first differing line of each differing file and exits 1 on any difference or
missing file (0 when all are identical); ``--size`` adds the largest difference of the numbers.
"""
from __future__ import annotations

import argparse
import io
import subprocess
import sys
from pathlib import Path

FLAVOURS = ("pythonfmu", "native")
COUPLINGS = ("gauss-seidel", "jacobi")


def run_matrix(out: Path, modes: list[str]) -> int:
    """Run ``wacrobot run --all`` for every flavour x coupling (x mode) into ``out``."""
    status = 0
    for flavour in FLAVOURS:
        fmu_dir = out / ("fmu-native" if flavour == "native" else "fmu")
        native = ["--native"] if flavour == "native" else []
        for coupling in COUPLINGS:
            for mode in modes:
                suffix = "" if mode == "quasi-static" else f"-{mode}"
                folder = out / f"{flavour}-{coupling}{suffix}"
                cmd = ["wacrobot", "run", "--all", "--quiet", "--no-figures", "--no-animation",
                       "--jobs", "0", "--coupling", coupling, "--mode", mode, *native,
                       "--fmu-dir", str(fmu_dir), "--out", str(folder)]
                print(" ".join(cmd), flush=True)
                status |= subprocess.call(cmd, stdout=subprocess.DEVNULL)
    return status


def first_difference(a: bytes, b: bytes) -> str:
    """The first line where ``a`` and ``b`` differ, as 'line N: <a> | <b>'."""
    la, lb = a.splitlines(), b.splitlines()
    for i, (x, y) in enumerate(zip(la, lb), start=1):
        if x != y:
            return f"line {i}: {x[:120]!r} | {y[:120]!r}"
    return f"line {min(len(la), len(lb)) + 1}: one file ends ({len(la)} vs {len(lb)} lines)"


def largest_difference(a: bytes, b: bytes) -> str:
    """Largest absolute difference over the numeric cells of two CSV files of the same shape."""
    import numpy as np

    arrays = [np.genfromtxt(io.BytesIO(x), delimiter=",", skip_header=1) for x in (a, b)]
    if arrays[0].shape != arrays[1].shape:
        return f"shapes {arrays[0].shape} vs {arrays[1].shape}"
    diff = np.abs(arrays[0] - arrays[1])
    # Relative to each column's largest magnitude (a cell near zero says nothing).
    scale = np.maximum(np.nanmax(np.abs(arrays[0]), axis=0), 1e-300)
    row, col = np.unravel_index(np.nanargmax(diff), diff.shape)
    header = a.splitlines()[0].decode().split(",")
    return (f"max |difference| {diff[row, col]:.3g} (column {header[col]}, row {row + 1}; "
            f"largest relative to its column {np.nanmax(diff / scale):.3g})")


def compare(before: Path, after: Path, report_size: bool = False) -> int:
    """Compare every result.csv under ``before`` with its twin under ``after``; 0 if all equal."""
    files = sorted(p.relative_to(before) for p in before.rglob("result.csv"))
    if not files:
        print(f"no result.csv under {before}", file=sys.stderr)
        return 1
    bad = 0
    for rel in files:
        twin = after / rel
        if not twin.is_file():
            print(f"MISSING  {rel}")
            bad += 1
            continue
        a, b = (before / rel).read_bytes(), twin.read_bytes()
        if a != b:
            size = f"\n         {largest_difference(a, b)}" if report_size else ""
            print(f"DIFFERS  {rel}  {first_difference(a, b)}{size}")
            bad += 1
    print(f"{len(files) - bad} of {len(files)} result.csv byte-identical")
    return 1 if bad else 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run the scenario matrix into a folder")
    run.add_argument("out", type=Path)
    run.add_argument("--mode", action="append", choices=("quasi-static", "dynamic"),
                     help="controller mode(s) (default: quasi-static; repeat for both)")
    cmp_ = sub.add_parser("compare", help="compare two folders' result.csv byte for byte")
    cmp_.add_argument("before", type=Path)
    cmp_.add_argument("after", type=Path)
    cmp_.add_argument("--size", action="store_true",
                      help="for a differing file, also the largest difference of its numbers")
    args = parser.parse_args(argv)
    if args.command == "run":
        return run_matrix(args.out, args.mode or ["quasi-static"])
    return compare(args.before, args.after, args.size)


if __name__ == "__main__":
    sys.exit(main())
