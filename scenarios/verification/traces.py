"""Traces in the CSV format of the FMI cross-check: ``"time"`` first, every name quoted.

A trace is a mapping name -> 1-D float array, ``time`` included. Values are written with
``repr`` (17 significant digits), so a trace read back is bit-identical.
"""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from plant.errors import WAcrobotError

from .cases import INPUTS, SIGNALS

__all__ = ["TraceError", "read_trace", "read_reference", "write_trace"]


class TraceError(WAcrobotError, ValueError):
    """A trace file is malformed; the message names the file and the line."""


def write_trace(path, trace: dict, columns=SIGNALS + INPUTS, stride=1):
    """Write ``trace`` (name -> array, incl. ``time``) with quoted names, ``time`` first.

    Parameters
    ----------
    path : path
    trace : dict
    columns : sequence of str
        The columns after ``time``, in order.
    stride : int
        Write every ``stride``-th row (the last row is always written).
    """
    names = ("time",) + tuple(columns)
    rows = np.column_stack([np.asarray(trace[n], float) for n in names])
    keep = list(range(0, len(rows), stride))
    if keep and keep[-1] != len(rows) - 1:
        keep.append(len(rows) - 1)
    with open(path, "w", newline="") as f:
        f.write(",".join(f'"{n}"' for n in names) + "\n")
        for i in keep:
            f.write(",".join(repr(float(v)) for v in rows[i]) + "\n")


def read_trace(path) -> dict:
    """Read a cross-check CSV into name -> float array.

    Raises
    ------
    TraceError
        Too large, not UTF-8 text, no header, first column not ``time``, a short row, a
        non-number, a non-finite value, or times out of order (naming file and line).
    OSError
        The file cannot be read.
    """
    import io

    from ..input_files import InputContentError, read_text

    path = Path(path)
    try:
        text = read_text(path, "trace", max_bytes=MAX_TRACE_BYTES)
    except InputContentError as exc:
        raise TraceError(f"{path}: {exc}") from None
    reader = csv.reader(io.StringIO(text, newline=""))
    try:
        names = next(reader, None)
        if not names or names[0] != "time":
            raise TraceError(f"{path}: first column must be \"time\", got {(names or [''])[:1]}")
        if len(set(names)) != len(names):
            raise TraceError(f"{path}:1: a column is named twice")
        data, last = [], None
        for row in reader:
            line = reader.line_num
            if not row:
                continue
            if len(row) != len(names):
                raise TraceError(f"{path}:{line}: {len(row)} values for {len(names)} columns")
            try:
                values = [float(v) for v in row]
            except ValueError:
                raise TraceError(f"{path}:{line}: not a number in {row[:8]}") from None
            bad = [n for n, v in zip(names, values) if not np.isfinite(v)]
            if bad:
                value = values[names.index(bad[0])]
                raise TraceError(f"{path}:{line}: non-finite {bad[0]} = {value}: a reference "
                                 "holds finite values only")
            if last is not None and not values[0] >= last:   # equal: a held input's step
                raise TraceError(f"{path}:{line}: time {values[0]!r} is before the row before "
                                 f"({last!r}): the rows are not sorted by time")
            last = values[0]
            data.append(values)
    except csv.Error as exc:
        raise TraceError(f"{path}:{reader.line_num}: not CSV: {exc}") from None
    data = np.array(data, float).reshape(-1, len(names))
    return {n: data[:, i] for i, n in enumerate(names)}


#: A reference trace of 1,000,000 rows x 10 columns is about 200 MB; larger is no reference.
MAX_TRACE_BYTES = 512 * 1024 * 1024


def read_reference(case, reference_dir) -> dict:
    """The trace of ``case`` in ``reference_dir``, proven to cover the case's window.

    Raises
    ------
    TraceError
        :func:`read_trace`'s reasons, a toleranced signal missing, or rows that are not the
        communication points ``k * step`` from 0 to ``window_end`` (a trace cut short, or of
        another step), naming the file and the first row at fault.
    """
    path = Path(reference_dir) / case.csv_name
    trace = read_trace(path)
    missing = [s for s in case.tolerances if s not in trace]
    if missing:
        raise TraceError(f"{path}: no column {missing[0]!r}, which case {case.name} compares")
    t = trace["time"]
    n = int(round(case.window_end / case.step)) + 1
    grid = np.arange(n) * case.step
    have = int(np.sum(t <= case.window_end + 1e-9))
    if have < n:
        end = f"{t[-1]:g} s" if len(t) else "no row"
        raise TraceError(f"{path}: covers {have} of the {n} communication points of the window "
                         f"[0, {case.window_end:g}] s that {case.name}.json declares (last time "
                         f"{end}): the trace is cut short or not this case's")
    off = np.flatnonzero(np.abs(t[:n] - grid) > 1e-9 * max(1.0, case.window_end))
    if off.size:
        k = int(off[0])
        raise TraceError(f"{path}:{k + 2}: time {float(t[k])!r} is not the communication point "
                         f"{float(grid[k])!r} (step {case.step:g} s of {case.name}.json)")
    return trace
