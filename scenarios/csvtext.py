"""Blocks of doubles as CSV text, byte for byte what ``numpy.savetxt(fmt="%.17g")`` writes.

``result.csv`` holds every value with 17 significant digits (``%.17g``: the doubles round-trip).
Python formats one double that way in about 0.4 us (a correctly rounded ``dtoa``); a 120 s run
at 1 ms has three million values, and ``savetxt`` row by row cost as much as the simulation.
:func:`format_rows` formats a whole block at once, and formats each distinct value of a column
once per run of equal values: a value whose bits equal the one above it in the same column
(a constant reference, a zero, a state that has settled to a fixed point of the step) reuses the
text above. The comparison is on the bits, so ``-0.0`` and ``0.0`` stay apart and every text is
``'%.17g' % value`` of its own value: the bytes are those of the row-by-row writer.

:func:`decimal_times` writes the times t_k = t0 + k h of a regular grid in exact decimal (from
the integer k), as :func:`scenarios.results.time_texts` defines them, with a table of the
fractional parts instead of decimal arithmetic per row.

:func:`format_rows_bytes` writes the same bytes in C (``csvtext.c``, compiled on first use into
the user's cache, as the master's stepping loop is): 17 digits from long double arithmetic
with an exact ``snprintf`` wherever the rounding could be in doubt, and the time column from
the integers of :func:`time_grid`. Before its first use in a process it is checked against
:func:`format_rows` on a block of awkward values (every magnitude, ties, powers of ten and
their neighbours, signed zeros, NaN, infinities, subnormals); where it is missing or differs,
or with ``WACROBOT_PYTHON_CSV=1``, :func:`format_rows` writes.
"""
from __future__ import annotations

import ctypes
import functools
import os
import sys
from decimal import Decimal
from pathlib import Path
from typing import NamedTuple

import numpy as np

__all__ = ["format_rows", "format_rows_bytes", "decimal_times", "time_grid", "TimeGrid",
           "savetxt_rows", "c_formatter", "PYTHON_VARIABLE"]

#: Set to 1 to format in Python only (the reference the C formatter is checked against).
PYTHON_VARIABLE = "WACROBOT_PYTHON_CSV"
C_SOURCE = Path(__file__).with_name("csvtext.c")
#: Most bytes the C formatter writes per value (24 characters and a comma) and per time text.
_VALUE_BYTES, _TIME_BYTES = 33, 48

#: How every value is written (savetxt's ``fmt``): 17 significant digits round-trip a double.
VALUE_FORMAT = "%.17g"
#: Largest 10^digits for which :func:`decimal_times` tabulates the fractional parts.
_MAX_TABLE = 10 ** 6


def format_rows(block, first=None, previous=None) -> tuple[str, object]:
    """CSV text of a 2-D float block: values joined by ``,``, each row ended by ``\\n``.

    Parameters
    ----------
    block : array_like, shape (n, m)
    first : sequence of str, optional
        Text of an extra first column (n entries), written as given (the exact times).
    previous : object, optional
        The state returned by the previous call for the block just above this one (same
        columns): its last row's values are not formatted again where they repeat.

    Returns
    -------
    text : str
        ``"".join(",".join([*first_k, *("%.17g" % v for v in row)]) + "\\n" ...)``.
    state : object
        Pass as ``previous`` with the next block.
    """
    a = np.ascontiguousarray(block, dtype=np.float64)
    if a.ndim != 2:
        raise ValueError(f"a 2-D block is needed, got shape {a.shape}")
    n, m = a.shape
    if n == 0:
        return "", previous
    if m == 0:
        lines = list(first) if first is not None else [""] * n
        return "\n".join(lines) + "\n", previous
    bits = a.view(np.uint64)
    # changed[i, j]: the value differs (in its bits) from the one above it.
    changed = np.empty((n, m), dtype=bool)
    carried = previous is not None and previous[0].shape == (m,)
    if carried:
        np.not_equal(bits[0], previous[0], out=changed[0])
    else:
        changed[0] = True
    np.not_equal(bits[1:], bits[:-1], out=changed[1:])
    cells = a.astype(object)            # the Python floats that %.17g formats
    fresh = changed                     # cells whose text the row's own % writes
    if not changed.all():
        # A value repeated below itself is formatted once, where its run starts; that cell and
        # the ones below it take the text (%s). Texts: the previous block's last row, then the
        # run starts.
        starts = np.zeros((n, m), dtype=bool)
        np.logical_and(changed[:-1], ~changed[1:], out=starts[:-1])
        start_values = a[starts].tolist()
        texts = np.array((list(previous[1]) if carried else [""] * m)
                         + [VALUE_FORMAT % v for v in start_values], dtype=object)
        # Index into `texts` of the run each cell belongs to (-1: none, the cell is fresh).
        start_rank = np.cumsum(starts.ravel()).reshape(n, m) - 1 + m
        owner = np.where(starts, start_rank, -1)
        owner[0] = np.where(starts[0] | changed[0], owner[0], np.arange(m))   # carried texts
        np.maximum.accumulate(owner, axis=0, out=owner)
        fresh = changed & ~starts
        known = ~fresh
        cells[known] = texts[owner[known]]
    # One format string per pattern of fresh columns (a handful per block).
    if m <= 62:
        keys = (fresh.astype(np.int64) @ (np.int64(1) << np.arange(m, dtype=np.int64))).tolist()
    else:
        keys = [row.tobytes() for row in np.packbits(fresh, axis=1)]
    formats = {}
    for key, row in zip(keys, fresh):
        if key not in formats:
            formats[key] = ",".join([VALUE_FORMAT if c else "%s" for c in row.tolist()])
    rows = cells.tolist()
    if first is None:
        lines = [formats[k] % tuple(r) for k, r in zip(keys, rows)]
    else:
        lines = [f"{t},{formats[k] % tuple(r)}" for t, k, r in zip(first, keys, rows)]
    last = rows[-1]
    last_texts = [v if isinstance(v, str) else VALUE_FORMAT % v for v in last]
    return "\n".join(lines) + "\n", (bits[-1].copy(), last_texts)


def savetxt_rows(block, first=None) -> str:
    """The row-by-row writer :func:`format_rows` replaces, kept as its specification (the
    tests and ``benchmarks/bench_writer.py`` compare both): ``numpy.savetxt`` with
    ``fmt="%.17g"``, the ``first`` texts put before each line."""
    import io

    text = io.StringIO()
    np.savetxt(text, np.asarray(block, dtype=np.float64), delimiter=",", fmt="%.17g")
    if first is None:
        return text.getvalue()
    return "".join(f"{t},{line}\n" for t, line in zip(first, text.getvalue().splitlines()))


class TimeGrid(NamedTuple):
    """t_k = (start + k step) / 10^digits exactly: the integers of :func:`decimal_times`."""

    start: int
    step: int
    digits: int

    def fits_c(self, first, count) -> bool:
        """Can the C formatter write t_k for k = first .. first + count - 1 (and are their
        doubles ``(start + k step) / 10^digits`` exact divisions of exact doubles)?"""
        ends = (self.start + first * self.step, self.start + (first + count) * self.step)
        return self.digits <= 15 and max(abs(e) for e in ends) < 2 ** 53

    def values(self, first, count) -> np.ndarray:
        """The doubles of t_k (only where :meth:`fits_c`: each is then the double nearest to
        the exact decimal, as ``float(text)`` gives it)."""
        k = np.arange(first, first + count, dtype=np.int64)
        return (self.start + k * self.step).astype(np.float64) / float(10 ** self.digits)


def time_grid(start, step) -> TimeGrid:
    """The integers of the decimal values of ``repr(start)`` and ``repr(step)`` on their common
    decimal scale."""
    start_d, step_d = Decimal(repr(float(start))), Decimal(repr(float(step)))
    digits = max(0, -start_d.as_tuple().exponent, -step_d.as_tuple().exponent)
    scale = 10 ** digits
    return TimeGrid(int(start_d * scale), int(step_d * scale), digits)


def decimal_times(start, step, first, count) -> list[str]:
    """Exact decimal text of t_k = start + k step for k = first .. first + count - 1.

    The same texts as :func:`scenarios.results.time_texts` (integer arithmetic on the decimal
    values of ``repr(start)`` and ``repr(step)``; no trailing zeros, no bare point).
    """
    start_i, step_i, digits = time_grid(start, step)
    scale = 10 ** digits
    values = range(start_i + first * step_i, start_i + (first + count) * step_i, step_i) \
        if step_i else [start_i] * count
    if not digits:
        return [str(v) for v in values]
    if scale <= _MAX_TABLE:
        fractions = _fractions(digits)
        out = []
        for value in values:
            if value < 0:
                whole, frac = divmod(-value, scale)
                out.append(f"-{whole}{fractions[frac]}")
            else:
                whole, frac = divmod(value, scale)
                out.append(f"{whole}{fractions[frac]}")
        return out
    out = []
    for value in values:
        sign, value = ("-", -value) if value < 0 else ("", value)
        whole, frac = divmod(value, scale)
        frac_text = f"{frac:0{digits}d}".rstrip("0")
        out.append(f"{sign}{whole}.{frac_text}" if frac_text else f"{sign}{whole}")
    return out


@functools.lru_cache(maxsize=8)
def _fractions(digits) -> tuple:
    """``"." + the digits of f / 10^digits`` without trailing zeros, for every f (``""`` for 0)."""
    return ("",) + tuple(("." + f"{f:0{digits}d}").rstrip("0") for f in range(1, 10 ** digits))


_library = None
_tried = False


def c_formatter():
    """The C formatter (``ctypes.CDLL`` of ``csvtext.c``), or None where Python formats: no C
    compiler, a platform other than Linux/macOS, ``WACROBOT_PYTHON_CSV=1``, or a library whose
    texts differ from Python's on the check block (:func:`_check_block`)."""
    global _library, _tried
    if os.environ.get(PYTHON_VARIABLE, "") in ("1", "true", "yes"):
        return None
    if not _tried:
        _tried = True
        if sys.platform.startswith(("linux", "darwin")):
            from .engine.step_loop import build_library

            path = build_library(C_SOURCE, "csvtext")
            if path is not None:
                try:
                    lib = ctypes.CDLL(str(path))
                    lib.wacrobot_format_rows.restype = ctypes.c_long
                    lib.wacrobot_format_rows.argtypes = [
                        ctypes.c_void_p, ctypes.c_long, ctypes.c_long, ctypes.c_int,
                        ctypes.c_longlong, ctypes.c_longlong, ctypes.c_longlong, ctypes.c_int,
                        ctypes.c_char_p, ctypes.c_long]
                except (OSError, AttributeError):
                    lib = None
                if lib is not None and _c_rows(lib, _check_block()) == \
                        format_rows(_check_block())[0].encode("ascii"):
                    _library = lib
    return _library


def _c_rows(lib, block, grid=None, first=0) -> bytes:
    a = np.ascontiguousarray(block, dtype=np.float64)
    n, m = a.shape
    capacity = n * (m * _VALUE_BYTES + _TIME_BYTES) + 1
    out = ctypes.create_string_buffer(capacity)
    start, step, digits = grid if grid is not None else (0, 0, 0)
    written = lib.wacrobot_format_rows(a.ctypes.data, n, m, int(grid is not None), start, step,
                                       first, digits, out, capacity)
    if written < 0:       # cannot happen: the capacity is the most a row can take
        raise RuntimeError("csvtext.c: output buffer too small")
    return ctypes.string_at(out, written)


def format_rows_bytes(block, grid: TimeGrid | None = None, first=0) -> bytes | None:
    """The bytes of :func:`format_rows` written in C, or None where the C formatter is not
    available (or ``grid`` does not fit it, :meth:`TimeGrid.fits_c`): then call
    :func:`format_rows`.

    Parameters
    ----------
    block : array_like, shape (n, m)
    grid : TimeGrid, optional
        A first column of exact times t_k, k = ``first`` .. ``first`` + n - 1 (the texts of
        :func:`decimal_times`).
    first : int
        Index k of the block's first row on ``grid``.
    """
    lib = c_formatter()
    a = np.ascontiguousarray(block, dtype=np.float64)
    if lib is None or a.ndim != 2 or (grid is not None and not grid.fits_c(first, len(a))):
        return None
    return _c_rows(lib, a, grid, first)


@functools.lru_cache(maxsize=1)
def _check_block() -> np.ndarray:
    """Values where a fast 17-digit formatter could go wrong, 8 columns: every binary exponent,
    powers of ten and their neighbours, exact ties at the 17th digit, rounding to the next power
    of ten, repeats (the text reuse), signed zeros, NaN, infinities, subnormals, the largest."""
    rng = np.random.default_rng(20261218)
    values = [0.0, -0.0, np.inf, -np.inf, np.nan, -np.nan, 5e-324, -2.2250738585072014e-308,
              1.7976931348623157e308, 0.1, 1 / 3, 2 / 3, 1e16, 1e17, 99999999999999999.0,
              9.9999999999999995e-5, 0.5, 0.25, 1.5, 2.5]
    for e in range(-325, 309):
        p = float(f"1e{e}")
        values += [p, np.nextafter(p, 0.0), np.nextafter(p, np.inf), -p]
    values += (rng.integers(1, 2 ** 53, 512) / 2.0 ** rng.integers(0, 80, 512)).tolist()
    values += (rng.integers(1, 2 ** 20, 256) * 10.0 ** rng.integers(0, 22, 256)).tolist()
    values += rng.integers(0, 2 ** 63, 2048, dtype=np.int64).view(np.float64).tolist()
    values += (rng.standard_normal(2048) * 10.0 ** rng.integers(-40, 40, 2048)).tolist()
    values += [values[-1]] * 9 + [-0.0, 0.0] * 4
    values += [0.0] * (-len(values) % 8)
    return np.array(values, dtype=np.float64).reshape(-1, 8)
