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
"""
from __future__ import annotations

import functools
from decimal import Decimal

import numpy as np

__all__ = ["format_rows", "decimal_times", "savetxt_rows"]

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


def decimal_times(start, step, first, count) -> list[str]:
    """Exact decimal text of t_k = start + k step for k = first .. first + count - 1.

    The same texts as :func:`scenarios.results.time_texts` (integer arithmetic on the decimal
    values of ``repr(start)`` and ``repr(step)``; no trailing zeros, no bare point).
    """
    start_d, step_d = Decimal(repr(float(start))), Decimal(repr(float(step)))
    digits = max(0, -start_d.as_tuple().exponent, -step_d.as_tuple().exponent)
    scale = 10 ** digits
    start_i, step_i = int(start_d * scale), int(step_d * scale)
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
