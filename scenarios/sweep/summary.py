"""``summary.md`` and the figures of a sweep, from ``samples.csv`` alone.

A run **passes** if its status is ``ok`` and every metric is within the sweep's ``[limits]``;
the failure rate is the share of runs that do not pass, with a 95 % Wilson score interval
(:meth:`scipy.stats.binomtest(...).proportion_ci`). Figures (PNG, next to ``summary.md``):

* ``error_histograms.png``: histograms of the error metrics over the ``ok`` runs;
* ``error_vs_keys.png``: wheel and first-arm errors and the final tracked-arm error against each
  varied key (relative keys as the deviation from the scenario's value in %), failed runs
  marked;
* ``pass_fail_map.png`` (two or more grid axes): share of passing runs per cell of the first two
  grid axes.

The figures and ``summary.md`` are rendered to temporary files and renamed over the previous
ones only when all of them are done (figures first, then ``summary.md``); a failure leaves the
previous summary and figures as they were. A figure this summary does not draw (no rows, fewer
than two grid axes) is removed, so none describes other rows.
"""
from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np

from ..run_output import StagedFiles, inside
from .output import FIGURE_FILES, SAMPLES_FILE, SUMMARY_FILE
from .spec import METRICS, Sweep
from .table import never_ran, read_rows

__all__ = ["load_table", "passes", "failure_interval", "write_summary", "summary_figures",
           "spearman"]

ERROR_METRICS = METRICS[:5]
PERCENTILES = (5, 50, 95, 99)
UNITS = {"catch_time": "s", "settle_time": "s", "swing_up_success": "1",
         "max_x_error": "m", "max_theta2_error": "rad", "max_theta3_abs_error": "rad",
         "final_x_error": "m", "final_arm_error": "rad", "peak_tau1": "N.m", "peak_tau2": "N.m"}


def _parse(text):
    if text == "":
        return math.nan
    if text in ("true", "false"):
        return text == "true"
    try:
        return float(text)
    except ValueError:
        return text


def load_table(path) -> list:
    """Rows of ``samples.csv`` with numbers parsed (missing metric = NaN), sorted by sample."""
    _, rows = read_rows(path)
    out = []
    for row in rows:
        parsed = {k: (v if k in ("status", "message") else _parse(v)) for k, v in row.items()}
        parsed["sample"] = int(row["sample"])
        out.append(parsed)
    return out


def passes(row, limits) -> bool:
    """Status ok and every limited metric within its limit."""
    return row["status"] == "ok" and all(row[m] <= limit for m, limit in limits.items())


#: Two-sided normal quantiles z(0.5 + confidence / 2), as scipy's ``ndtri`` gives them (the
#: standard library's ``NormalDist`` differs in the last bit).
_Z = {0.95: 1.959963984540054}


def failure_interval(failures: int, runs: int, confidence=0.95) -> tuple:
    """``(rate, low, high)``: failure share and its Wilson score interval.

    The formula of ``scipy.stats.binomtest(...).proportion_ci(method="wilson")`` (Newcombe
    1998, no continuity correction), operation for operation, so the numbers are scipy's (a
    test compares them); written out because importing ``scipy.stats`` costs about a second.
    """
    if runs == 0:
        return math.nan, math.nan, math.nan
    from statistics import NormalDist

    z = _Z.get(confidence) or NormalDist().inv_cdf(0.5 + 0.5 * confidence)
    k, n = failures, runs
    p = k / n
    denom = 2 * (n + z ** 2)
    center = (2 * n * p + z ** 2) / denom
    q = 1 - p
    delta = z / denom * math.sqrt(4 * n * p * q + z ** 2)
    low = 0.0 if k == 0 else center - delta
    high = 1.0 if k == n else center + delta
    return failures / runs, float(low), float(high)


def _fmt(x, digits=3):
    if isinstance(x, str):
        return x
    if isinstance(x, bool):
        return "true" if x else "false"
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    return f"{x:.{digits}g}"


def _rate(failures, runs):
    rate, low, high = failure_interval(failures, runs)
    return f"{100 * rate:.1f} % [{100 * low:.1f}, {100 * high:.1f}]"


def _severity(row, limits):
    """How far a run is from passing: status first, then the largest metric/limit ratio."""
    order = {"ok": 0, "missed": 2, "diverged": 2, "fmu-error": 3, "timed-out": 3,
             "worker-lost": 1, "infeasible": 1}
    ratios = [row[m] / lim if lim > 0 else (math.inf if row[m] > 0 else 0.0)
              for m, lim in limits.items()] or [row["max_theta2_error"]]
    ratios = [r for r in ratios if not math.isnan(r)]
    return (order.get(row["status"], 4), max(ratios) if ratios else 0.0)


def write_summary(sweep: Sweep, out, worst=8, figures=True) -> Path:
    """Write ``out/summary.md`` (and the figures) from ``out/samples.csv``; return its path.

    All or nothing: on an exception the previous ``summary.md`` and figures are unchanged.
    ``figures=False`` writes the text alone (for a folder that is thrown away after reading
    it, as :func:`scenarios.run_sweep` does without ``out``).
    """
    out = Path(out).resolve()
    rows = load_table(inside(out, out / SAMPLES_FILE))
    # Runs the sweep ended without (no worker left) have no result: missing, not failed.
    unrun = sum(never_ran(r) for r in rows)
    rows = [r for r in rows if not never_ran(r)]
    limits = sweep.limits
    lines = [f"# Sweep `{Path(sweep.source).name}`: scenario `{sweep.scenario_name}`", ""]
    if sweep.description:
        lines += [sweep.description, ""]
    counts = {s: sum(r["status"] == s for r in rows) for s in
              ("ok", "diverged", "infeasible", "fmu-error", "worker-lost")
              + (("missed",) if "swing_up_success" in sweep.metrics else ())
              + (("timed-out",) if any(r["status"] == "timed-out" for r in rows) else ())}
    lines.append(f"{len(rows)} of {sweep.size} runs in the table ({sweep.draws} draws x "
                 f"{sweep.grid_size} grid points, seed {sweep.seed}); status: "
                 + ", ".join(f"{k} {v}" for k, v in counts.items()) + ".")
    if len(rows) < sweep.size:
        unrun_note = (f"; {unrun} of them are `worker-lost` rows of runs that never ran, no "
                      "worker being left" if unrun else "")
        lines.append(f"**Incomplete**: {sweep.size - len(rows)} runs missing{unrun_note} "
                     "(`wacrobot sweep ... --resume` runs them).")
    lines.append("")
    criterion = "status ok" + "".join(f", {m} <= {v:g} {UNITS[m]}" for m, v in limits.items())
    failed = sum(not passes(r, limits) for r in rows)
    lines += [f"Pass: {criterion}. Failure rate (95 % Wilson interval): "
              f"**{_rate(failed, len(rows))}** ({failed} of {len(rows)}).", ""]
    ok_rows = [r for r in rows if r["status"] == "ok"]
    if limits and ok_rows:
        lines += ["Runs beyond each limit (of the ok runs; a run can break several): "
                  + ", ".join(f"{m} {sum(r[m] > v for r in ok_rows)}" for m, v in limits.items())
                  + ".", ""]

    lines += _grid_table(sweep, rows)
    lines += _metrics_table(sweep, rows)
    lines += _sensitivity(sweep, [r for r in rows if r["status"] == "ok"]) or []
    lines += _worst_runs(sweep, rows, worst)
    path = out / SUMMARY_FILE
    with StagedFiles(out) as staged:
        figures = summary_figures(sweep, rows, out, staged) if figures else []
        if figures:
            lines += ["## Figures", ""] + [f"![{p.stem}]({p.name})" for p in figures] + [""]
        staged.file(path).write_text("\n".join(lines), encoding="utf-8")
    drawn = {p.name for p in figures}
    for name in FIGURE_FILES:
        stale = inside(out, out / name)
        if name not in drawn and stale.is_file():
            stale.unlink()
    return path


def _grid_table(sweep, rows) -> list:
    """The "By grid point" section (no lines for a sweep without grid axes)."""
    grid, limits = sweep.grid_axes, sweep.limits
    lines: list = []
    if grid:
        lines += ["## By grid point", "",
                  "| " + " | ".join(a.key for a in grid) + " | runs | not ok | fail | failure "
                  "rate [95 % CI] | median max_x_error [m] | p95 max_x_error [m] | p95 "
                  "max_theta2_error [rad] | max peak_tau2 [N.m] |",
                  "|" + "---|" * (len(grid) + 8)]
        for combo in itertools.product(*[a.values for a in grid]):
            values = [a.value(v) for a, v in zip(grid, combo)]
            cell = [r for r in rows if all(_same(r[a.key], v) for a, v in zip(grid, values))]
            ok = [r for r in cell if r["status"] == "ok"]
            fails = sum(not passes(r, limits) for r in cell)
            lines.append("| " + " | ".join(_fmt(v) for v in values)
                         + f" | {len(cell)} | {len(cell) - len(ok)} | {fails} | "
                         f"{_rate(fails, len(cell)) if cell else '-'} | "
                         f"{_fmt(_pct(ok, 'max_x_error', 50))} | "
                         f"{_fmt(_pct(ok, 'max_x_error', 95))} "
                         f"| {_fmt(_pct(ok, 'max_theta2_error', 95))} | "
                         f"{_fmt(_pct(ok, 'peak_tau2', 100))} |")
        lines.append("")
    return lines


def _metrics_table(sweep, rows) -> list:
    """Percentiles of every metric of the sweep over the ok runs."""
    ok = [r for r in rows if r["status"] == "ok"]
    lines = [f"## Metrics over the {len(ok)} ok runs", "",
              "| metric | unit | " + " | ".join(f"p{p}" for p in PERCENTILES) + " | max |",
              "|" + "---|" * (len(PERCENTILES) + 3)]
    for m in sweep.metrics:
        lines.append(f"| {m} | {UNITS[m]} | " + " | ".join(_fmt(_pct(ok, m, p))
                                                         for p in PERCENTILES + (100,)) + " |")
    lines.append("")
    return lines


def _worst_runs(sweep, rows, worst) -> list:
    """The ``worst`` runs by severity, with their keys, errors and messages."""
    keys = list(sweep.keys)
    ranked = sorted(rows, key=lambda r: _severity(r, sweep.limits), reverse=True)[:worst]
    lines = [f"## The {len(ranked)} worst runs", "",
              "| sample | status | " + " | ".join(keys) + " | max_x_error [m] | "
              "max_theta2_error [rad] | peak_tau2 [N.m] | message |",
              "|" + "---|" * (len(keys) + 6)]
    for r in ranked:
        lines.append(f"| {r['sample']} | {r['status']} | " + " | ".join(
            _fmt(r[k], 4) for k in keys) + f" | {_fmt(r['max_x_error'])} | "
            f"{_fmt(r['max_theta2_error'])} | {_fmt(r['peak_tau2'])} | "
            f"{r['message'][:100].replace('|', '/')} |")
    lines.append("")
    return lines


def _sensitivity(sweep, ok) -> list:
    """Spearman rank correlation of each metric with each random key over the ok runs (the
    grid points pooled: their draws are the same, so the grid does not bias the ranking)."""
    axes = sweep.random_axes
    if not axes or len(ok) < 5:
        return []
    shown = ("max_x_error", "max_theta2_error", "final_x_error", "final_arm_error", "peak_tau2")
    lines = ["## Sensitivity (Spearman rank correlation over the ok runs)", "",
             "| key | " + " | ".join(shown) + " |", "|" + "---|" * (len(shown) + 1)]
    for axis in axes:
        x = np.array([r[axis.key] for r in ok], float)
        cells = []
        for m in shown:
            y = np.array([r[m] for r in ok], float)
            keep = np.isfinite(x) & np.isfinite(y)
            rho = spearman(x[keep], y[keep]) if keep.sum() > 2 else math.nan
            cells.append("-" if not np.isfinite(rho) else f"{rho:+.2f}")
        lines.append(f"| {axis.key} | " + " | ".join(cells) + " |")
    return lines + [""]


def spearman(x, y) -> float:
    """Spearman's rank correlation of two 1-D samples without NaN: the statistic of
    ``scipy.stats.spearmanr(x, y)`` to the bit (a test compares them), NaN if either is
    constant, written out because importing ``scipy.stats`` costs about a second.

    The ranks (ties averaged) are exact in any order of computation; the correlation is
    ``numpy.corrcoef`` of the ranks laid out as scipy lays them out (two columns).
    """
    a = np.column_stack((np.asarray(x, float), np.asarray(y, float)))
    if len(a) <= 1 or (a[:, 0][0] == a[:, 0]).all() or (a[:, 1][0] == a[:, 1]).all():
        return math.nan
    ranked = np.column_stack([_average_ranks(a[:, k]) for k in range(2)])
    return float(np.corrcoef(ranked, rowvar=False)[1, 0])


def _average_ranks(values) -> np.ndarray:
    """Ranks 1..n, tied values sharing the mean of their ranks (``rankdata``'s average)."""
    order = np.argsort(values, kind="quicksort")
    ordered = values[order]
    first = np.concatenate([[True], ordered[:-1] != ordered[1:]])
    starts = np.flatnonzero(first)
    counts = np.diff(starts, append=len(values))
    tied = np.repeat(starts + 1 + (counts - 1) / 2.0, counts)
    ranks = np.empty(len(values), float)
    ranks[order] = tied
    return ranks


def _same(a, b):
    if isinstance(a, float) and isinstance(b, (int, float)) and not isinstance(b, bool):
        return math.isclose(a, b, rel_tol=1e-12, abs_tol=0.0) or a == b
    return a == b


def _pct(rows, metric, p):
    values = np.array([r[metric] for r in rows], float)
    values = values[np.isfinite(values)]
    return float(np.percentile(values, p)) if len(values) else math.nan


def _axis_values(axis, rows):
    values = [r[axis.key] for r in rows]
    if axis.relative:
        return [100.0 * (v / axis.base - 1.0) for v in values], f"{axis.key}: deviation [%]"
    return values, axis.key


def import_matplotlib_in_background():
    """Start importing matplotlib (Agg) and pyplot in a daemon thread; return the thread.

    A sweep's driver waits while its workers run; the import (0.5-0.7 s, most of what the
    summary's figures cost before drawing) then happens in that wait instead of after the last
    run. :func:`summary_figures` imports the same modules and, if the thread is still at it,
    waits for that import to finish (Python's per-module import lock).
    """
    import threading

    thread = threading.Thread(target=_import_matplotlib, daemon=True,
                              name="wacrobot-import-matplotlib")
    thread.start()
    return thread


def _import_matplotlib():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot  # noqa: F401


def summary_figures(sweep: Sweep, rows, out, staged=None) -> list:
    """The figures described in the module docstring; returns their paths in ``out``.

    With ``staged`` (a :class:`~scenarios.run_output.StagedFiles`) the figures are written to
    its temporary files and appear when its block ends; without, they are replaced together.
    """
    if staged is None:
        with StagedFiles(out) as own:
            return summary_figures(sweep, rows, out, own)
    _import_matplotlib()
    import matplotlib.pyplot as plt

    out = Path(out)
    paths: list = []
    ok = [r for r in rows if r["status"] == "ok"]
    if not rows:
        return paths

    def save(fig, name):
        try:
            fig.savefig(staged.file(out / name), dpi=110, format="png")
        finally:
            plt.close(fig)
        paths.append(out / name)

    save(_error_histograms(plt, sweep, ok), "error_histograms.png")
    save(_errors_against_keys(plt, sweep, rows), "error_vs_keys.png")
    if len(sweep.grid_axes) >= 2:
        save(_pass_fail_map(plt, sweep, rows), "pass_fail_map.png")
    return paths


def _error_histograms(plt, sweep, ok):
    """One log-scale histogram per error metric over the ok runs, limits as dashed lines."""
    fig, axes = plt.subplots(1, len(ERROR_METRICS), figsize=(3.2 * len(ERROR_METRICS), 2.8))
    for ax, m in zip(axes, ERROR_METRICS):
        values = np.array([r[m] for r in ok], float)
        values = values[np.isfinite(values) & (values > 0)]
        if len(values):
            bins = np.geomspace(values.min(), values.max(), 30) if values.max() > \
                1.01 * values.min() else 10
            ax.hist(values, bins=bins, color="tab:blue")
            ax.set_xscale("log")
            _log_ticks(ax.xaxis, values)
            if m in sweep.limits:
                ax.axvline(sweep.limits[m], color="tab:red", ls="--", label="limit")
                ax.legend(fontsize=7)
        ax.set_xlabel(f"{m} [{UNITS[m]}]", fontsize=8)
        ax.tick_params(labelsize=7)
    axes[0].set_ylabel("ok runs")
    fig.suptitle(f"{sweep.scenario_name}: errors of the {len(ok)} ok runs", fontsize=9)
    _fixed_margins(fig, len(ERROR_METRICS), 1, top=0.35, wgap=0.45)
    return fig


def _errors_against_keys(plt, sweep, rows):
    """Three error metrics against every varied key, passing and failing runs apart."""
    shown = ("max_x_error", "max_theta2_error", "final_arm_error")
    fig, axes = plt.subplots(len(shown), len(sweep.axes), squeeze=False,
                             figsize=(3.0 * len(sweep.axes), 2.6 * len(shown)))
    for j, axis in enumerate(sweep.axes):
        for i, m in enumerate(shown):
            ax = axes[i][j]
            for good, style in ((True, dict(s=6, c="tab:blue", label="pass")),
                                (False, dict(s=14, c="tab:red", marker="x", label="fail"))):
                sel = [r for r in rows if passes(r, sweep.limits) == good]
                if not sel:
                    continue
                x, label = _axis_values(axis, sel)
                if axis.is_grid and not axis.relative:
                    categories = [str(v) for v in axis.values]
                    x = [categories.index(str(v) if not isinstance(v, float) else
                                          str(_match(v, axis.values))) for v in x]
                    jitter = np.random.default_rng(0).uniform(-0.15, 0.15, len(x))
                    x = np.array(x, float) + jitter
                    ax.set_xticks(range(len(categories)), categories, fontsize=7)
                    # every category in view (autoscaling to a few jittered points cut the
                    # last one off)
                    ax.set_xlim(-0.5, len(categories) - 0.5)
                y = np.array([r[m] for r in sel], float)
                ax.scatter(x, np.where(np.isfinite(y), y, np.nan), **style)
            ax.set_yscale("log")
            _log_ticks(ax.yaxis, [r[m] for r in rows])
            ax.set_xlabel(_axis_values(axis, rows[:1])[1], fontsize=8)
            if j == 0:
                ax.set_ylabel(f"{m} [{UNITS[m]}]", fontsize=8)
            ax.tick_params(labelsize=7)
    axes[0][0].legend(fontsize=7)
    _fixed_margins(fig, len(sweep.axes), len(shown))
    return fig


def _pass_fail_map(plt, sweep, rows):
    """The share of passing runs over the first two grid axes (pooled over the others)."""
    grid = sweep.grid_axes
    a, b = grid[0], grid[1]
    share = np.full((len(a.values), len(b.values)), np.nan)
    counts = np.zeros_like(share)
    for i, va in enumerate(a.values):
        for k, vb in enumerate(b.values):
            cell = [r for r in rows if _same(r[a.key], a.value(va))
                    and _same(r[b.key], b.value(vb))]
            counts[i, k] = len(cell)
            if cell:
                share[i, k] = np.mean([passes(r, sweep.limits) for r in cell])
    fig, ax = plt.subplots(figsize=(1.4 * len(b.values) + 2.5, 0.8 * len(a.values) + 1.6))
    image = ax.imshow(share, cmap="RdYlGn", vmin=0.0, vmax=1.0, aspect="auto")
    for i, k in itertools.product(range(len(a.values)), range(len(b.values))):
        text = ("-" if np.isnan(share[i, k])
                else f"{100 * share[i, k]:.0f} %\n(n={counts[i, k]:.0f})")
        ax.text(k, i, text, ha="center", va="center", fontsize=8)
    ax.set_xticks(range(len(b.values)), [_fmt(v) for v in b.values])
    ax.set_yticks(range(len(a.values)), [_fmt(v) for v in a.values])
    ax.set_xlabel(b.key)
    ax.set_ylabel(a.key)
    rest = f" (pooled over {', '.join(x.key for x in grid[2:])})" if len(grid) > 2 else ""
    ax.set_title(f"share of runs that pass{rest}", fontsize=9)
    fig.colorbar(image, ax=ax, fraction=0.05)
    fig.tight_layout()
    return fig


#: Mantissas of the log-axis ticks, coarsest first: the first set that puts at least two ticks
#: inside the data's range is used.
_LOG_TICK_MANTISSAS = ((1.0,), (1.0, 3.0), (1.0, 2.0, 5.0), (1.0, 1.5, 2.0, 3.0, 5.0, 7.0),
                       tuple(np.round(np.arange(1.0, 10.0, 0.5), 1)))


def _log_ticks(axis, values):
    """Label a log ``axis`` at a few round values inside the positive finite ``values``, with
    plain numbers and no minor ticks; where no two round values fit inside (the values differ
    by a few per cent), at the smallest and the largest value; values within 0.1 % of each other
    get one tick, the smallest.

    Why not matplotlib's LogLocator: its minor ticks carry mathtext labels when the data span
    less than a decade (they overlapped in the histograms), and the tick objects of the
    error-against-keys grid made up most of a sweep summary's time.
    """
    from matplotlib.ticker import NullLocator

    v = np.asarray(values, float)
    v = v[np.isfinite(v) & (v > 0)]
    if not len(v):
        return
    lo, hi = float(v.min()), float(v.max())
    decades = range(math.floor(math.log10(lo)), math.floor(math.log10(hi)) + 1)
    ticks: list = []
    for mantissas in _LOG_TICK_MANTISSAS:
        ticks = [float(f"{m * 10.0 ** d:.12g}") for d in decades for m in mantissas
                 if lo <= m * 10.0 ** d * (1 + 1e-12) and m * 10.0 ** d <= hi * (1 + 1e-12)]
        if len(ticks) >= 2:
            labels = [f"{t:g}" for t in ticks]
            break
    else:                               # (nearly) one value: its ends, with enough digits
        # (values within 0.1 % of each other are one value: their ends would need ever more
        # digits to tell apart, wider than the margins)
        ticks = [lo, hi] if hi > lo * (1 + 1e-3) else [lo]
        labels = _distinct_labels(ticks)
    if len(ticks) > 6:                  # many decades: every other one
        every = -(-len(ticks) // 6)
        ticks, labels = ticks[::every], labels[::every]
    axis.set_ticks(ticks, labels)
    axis.set_minor_locator(NullLocator())


def _distinct_labels(ticks) -> list:
    """Plain-number labels of ``ticks``, with the fewest digits (from 3) that tell them apart."""
    for digits in range(3, 13):
        labels = [f"{t:.{digits}g}" for t in ticks]
        if len(set(labels)) == len(labels):
            return labels
    return [f"{t:.17g}" for t in ticks]


def _fixed_margins(fig, columns, rows, left=0.75, right=0.15, bottom=0.5, top=0.15,
                   wgap=0.65, hgap=0.55):
    """Place a ``rows`` x ``columns`` grid of axes with margins and gaps given in inches.

    Why not ``tight_layout``: it draws the whole figure once more only to measure its labels
    (about half of a summary's figure time); these figures' labels have known sizes.
    """
    width, height = fig.get_size_inches()
    cell_w = (width - left - right - (columns - 1) * wgap) / columns
    cell_h = (height - top - bottom - (rows - 1) * hgap) / rows
    fig.subplots_adjust(left=left / width, right=1 - right / width, bottom=bottom / height,
                        top=1 - top / height, wspace=wgap / cell_w, hspace=hgap / cell_h)


def _match(value, candidates):
    for c in candidates:
        if _same(value, c):
            return c
    return value
