"""Traces in the CSV format of the FMI cross-check: ``"time"`` first, every name quoted.

A trace is a mapping name -> 1-D float array, ``time`` included. Values are written with
``repr`` (17 significant digits), so a trace read back is bit-identical.
"""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from .cases import INPUTS, SIGNALS
from plant.errors import WAcrobotError

__all__ = ["TraceError", "read_trace", "write_trace"]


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
        No header, first column not ``time``, a short row or a non-number.
    """
    path = Path(path)
    with open(path, newline="") as f:
        reader = csv.reader(f)
        names = next(reader, None)
        if not names or names[0] != "time":
            raise TraceError(f"{path}: first column must be \"time\", got {(names or [''])[:1]}")
        data = []
        for line, row in enumerate(reader, start=2):
            if not row:
                continue
            if len(row) != len(names):
                raise TraceError(f"{path}:{line}: {len(row)} values for {len(names)} columns")
            try:
                data.append([float(v) for v in row])
            except ValueError:
                raise TraceError(f"{path}:{line}: not a number in {row}") from None
    data = np.array(data, float).reshape(-1, len(names))
    return {n: data[:, i] for i, n in enumerate(names)}
