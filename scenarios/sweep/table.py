"""``samples.csv``: one row per run, appended as runs finish, sorted by sample id at the end.

Columns: ``sample``, ``status``, one column per varied key (named exactly as in the sweep file,
holding the value the run used), the metrics (:data:`scenarios.sweep.spec.METRICS`) and
``message`` (why a run is not ``ok``). Floats are written with ``repr`` (they round-trip
exactly), a missing metric is an empty cell, Booleans are ``true``/``false``.

Each row is one ``write`` + ``flush``, so an interrupted sweep leaves every finished row on disk;
:func:`read_rows` ignores a last line cut off mid-write (no newline: a hard kill). Any other
damage (a line with the wrong number of cells, a sample id that is not a whole number or that
appears twice) is refused by ``read_rows(path, strict=True)``, which a resumed sweep uses;
the lenient reading keeps the first row of an id and skips damaged lines.
"""
from __future__ import annotations

import csv
import io
import math
from pathlib import Path

from plant.errors import WAcrobotError

from ..run_output import StagedFiles
from .spec import METRICS

__all__ = ["columns_for", "SampleTable", "read_rows", "sort_table", "format_value", "TableError"]


class TableError(WAcrobotError, ValueError):
    """A ``samples.csv`` line that no sweep writes (the message names the line)."""


def columns_for(keys, metrics=METRICS) -> list:
    """Column names of a sweep varying ``keys`` with the metric columns ``metrics``."""
    return ["sample", "status", *keys, *metrics, "message"]


def format_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return "" if math.isnan(value) else repr(value)
    return " | ".join(str(value).splitlines())


class SampleTable:
    """Appends rows to ``samples.csv`` (creating it with its header when new or empty)."""

    def __init__(self, path, columns):
        self.path = Path(path)
        self.columns = list(columns)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fresh = not self.path.is_file() or self.path.stat().st_size == 0
        self._file = open(self.path, "a", encoding="utf-8", newline="")
        if fresh:
            self._write_line(self.columns)

    def _write_line(self, cells):
        buffer = io.StringIO()
        csv.writer(buffer, lineterminator="\n").writerow(cells)
        self._file.write(buffer.getvalue())    # one write per row
        self._file.flush()

    def write(self, row: dict):
        self._write_line([format_value(row.get(c, "")) for c in self.columns])

    def close(self):
        if not self._file.closed:
            self._file.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def read_rows(path, strict=False) -> tuple:
    """``(columns, rows)`` of a ``samples.csv``; rows are dicts of strings sorted by sample.

    A last line without its newline (cut off mid-write) is dropped. Other damage: with
    ``strict`` a :class:`TableError`; without, a damaged line or a repeated sample id is
    skipped (the first row of an id is kept).
    """
    path = Path(path)
    if not path.is_file():
        return [], []
    data = path.read_bytes()
    if data and not data.endswith(b"\n"):      # cut off mid-write (maybe mid-character)
        data = data[:data.rfind(b"\n") + 1]
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        if strict:
            line = data.count(b"\n", 0, exc.start) + 1
            raise TableError(f"line {line} is not UTF-8 text (byte {exc.start}: "
                             f"{exc.reason})") from None
        text = data.decode("utf-8", "replace")   # the damaged line is skipped below
    reader = _lines(csv.reader(io.StringIO(text)), strict)
    columns = next(reader, (0, []))[1]
    if strict and columns and "sample" not in columns:
        raise TableError("the header has no 'sample' column")
    if "sample" not in columns:
        return columns, []
    rows, seen = [], {}
    for line, cells in reader:
        if len(cells) != len(columns):
            if strict:
                raise TableError(f"line {line} has {len(cells)} cells, the header "
                                 f"{len(columns)}")
            continue
        row = dict(zip(columns, cells))
        try:
            sample = int(row["sample"])
        except ValueError:
            if strict:
                raise TableError(f"line {line}: sample id {row['sample']!r} is not a whole "
                                 "number") from None
            continue
        if sample in seen:
            if strict:
                raise TableError(f"sample {sample} is in the table twice (lines {seen[sample]} "
                                 f"and {line})")
            continue
        seen[sample] = line
        rows.append(row)
    rows.sort(key=lambda r: int(r["sample"]))
    return columns, rows


#: The start of the message of a run that never got a result because the sweep's cluster had
#: no worker left (scenarios.sweep.driver.WORKER_WAIT): ``--resume`` runs such rows again, and
#: the summary counts them as missing, not as failed (a ``worker-lost`` row of a run that
#: killed its worker twice is a result, kept).
NO_WORKER_MESSAGE = "no worker left to run it"


def never_ran(row) -> bool:
    """A row written when the sweep ended for want of a worker (:data:`NO_WORKER_MESSAGE`)."""
    return row["status"] == "worker-lost" and row["message"].startswith(NO_WORKER_MESSAGE)


def _lines(reader, strict):
    """``(line number, cells)`` of a csv reader; a line the csv module refuses (a cell beyond
    its field limit, a NUL byte) is a TableError when ``strict``, else skipped."""
    while True:
        try:
            cells = next(reader)
        except StopIteration:
            return
        except csv.Error as exc:
            if strict:
                raise TableError(f"line {reader.line_num} is not a CSV row ({exc})") from None
            continue
        yield reader.line_num, cells


def sort_table(path, keep=None):
    """Rewrite ``samples.csv`` sorted by sample id (atomically: a temporary file, then rename);
    with ``keep``, only the rows for which ``keep(row)`` is true."""
    path = Path(path)
    columns, rows = read_rows(path)
    if not columns:
        return
    if keep is not None:
        rows = [row for row in rows if keep(row)]
    with StagedFiles() as staged, open(staged.file(path), "w", encoding="utf-8",
                                       newline="") as f:
        writer = csv.writer(f, lineterminator="\n")
        writer.writerow(columns)
        for row in rows:
            writer.writerow([row[c] for c in columns])
