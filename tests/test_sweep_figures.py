"""The sweep summary's figures: log-axis ticks chosen by hand and margins set in inches.

Both replace matplotlib machinery that cost most of a sweep summary's time (LogLocator's minor
ticks, ``tight_layout``'s extra draw); these tests hold what that machinery guaranteed: round
tick values inside the data, and every label inside the figure without overlapping a
neighbour's.
"""
from __future__ import annotations

import itertools
import math

import matplotlib
import numpy as np
import pytest

matplotlib.use("Agg")

from matplotlib.figure import Figure  # noqa: E402
from matplotlib.ticker import NullLocator  # noqa: E402

from scenarios.sweep import summary  # noqa: E402
from scenarios.sweep.spec import sweep_from_dict  # noqa: E402


def _ticks_for(values):
    fig = Figure()
    ax = fig.add_subplot()
    ax.set_yscale("log")
    ax.plot(np.arange(len(values)), values, ".")
    summary._log_ticks(ax.yaxis, values)
    return ax, [float(t) for t in ax.get_yticks()], [t.get_text() for t in ax.get_yticklabels()]


@pytest.mark.parametrize("values, expected", [
    # less than a decade: the first mantissa set with two ticks inside is 1, 1.5, 2, 3, 5, 7
    ((0.0093, 0.0121, 0.0178), [0.01, 0.015]),
    ((0.0138, 0.0312), [0.015, 0.02, 0.03]),
    # about one decade: 1 and 3, or 1, 2, 5 where 1 and 3 leave one tick
    ((0.0091, 0.027, 0.061), [0.01, 0.03]),
    ((0.0015, 0.0062), [0.002, 0.005]),
    # three decades and more: powers of ten only (1e-5 lies below the smallest value)
    ((1.2e-5, 3e-4, 0.0121), [0.0001, 0.001, 0.01]),
    ((1.0, 10.0, 1000.0), [1.0, 10.0, 100.0, 1000.0]),
])
def test_log_ticks_are_round_values_inside_the_data(values, expected):
    ax, ticks, labels = _ticks_for(values)
    assert ticks == pytest.approx(expected, rel=1e-12)
    assert labels == [f"{t:g}" for t in expected]       # plain numbers, no mathtext
    assert isinstance(ax.yaxis.get_minor_locator(), NullLocator)


def test_log_ticks_over_many_decades_are_at_most_six():
    values = [10.0 ** k for k in range(-12, 4)]         # 16 decades
    _, ticks, _ = _ticks_for(values)
    assert 2 <= len(ticks) <= 6
    assert all(1e-12 * (1 - 1e-9) <= t <= 1e3 * (1 + 1e-9) for t in ticks)
    exponents = [math.log10(t) for t in ticks]
    assert exponents == pytest.approx([round(e) for e in exponents])   # powers of ten
    steps = np.diff(exponents)
    assert np.allclose(steps, steps[0])                                # evenly spread


@pytest.mark.parametrize("values, expected, labels", [
    ((0.02, 0.02, 0.02), [0.02], ["0.02"]),                          # one value
    ((0.0090605, 0.0090652), [0.0090605], ["0.00906"]),               # within 0.1 %
    ((0.0090605, 0.0091052), [0.0090605, 0.0091052], ["0.00906", "0.00911"]),
    ((0.0090605, 0.0090752), [0.0090605, 0.0090752], ["0.00906", "0.00908"]),
    ((1.0, 1.0015), [1.0, 1.0015], ["1", "1.002"]),                  # 4 digits needed
])
def test_log_ticks_without_two_round_values_inside_mark_the_ends(values, expected, labels):
    """Values a few per cent apart: ticks at the smallest and largest value, labelled with the
    fewest digits that tell them apart; within 0.1 % one tick. Before, matplotlib's own minor
    labels (mathtext, 9.0605x10^-3 ...) overlapped there."""
    ax, ticks, shown = _ticks_for(values)
    assert ticks == pytest.approx(expected, rel=1e-12)
    assert shown == labels
    assert "$" not in "".join(shown)                                  # plain numbers
    assert isinstance(ax.yaxis.get_minor_locator(), NullLocator)


@pytest.mark.parametrize("values", [(math.nan, -1.0, 0.0), ()])
def test_log_ticks_leave_an_axis_without_positive_values_alone(values):
    """No value a log axis can show: nothing to label, matplotlib's own ticks stay."""
    fig = Figure()
    ax = fig.add_subplot()
    ax.set_yscale("log")
    before = type(ax.yaxis.get_major_locator())
    summary._log_ticks(ax.yaxis, values)
    assert type(ax.yaxis.get_major_locator()) is before
    assert not isinstance(ax.yaxis.get_minor_locator(), NullLocator)


def _sweep(keys):
    vary = {f"plant.{k}": {"distribution": "uniform", "low": 0.9, "high": 1.1, "relative": True}
            for k in keys}
    return sweep_from_dict({"scenario": "wheels", "samples": 4, "seed": 1, "vary": vary,
                            "limits": {"max_x_error": 0.012}})


def _rows(sweep, n=40):
    rng = np.random.default_rng(3)
    rows = []
    for i in range(n):
        row = {"sample": i, "status": "ok" if i % 7 else "diverged", "message": ""}
        row.update({k: float(rng.uniform(0.9, 1.1)) * 1.0 for k in sweep.keys})
        for m in summary.ERROR_METRICS + ("final_arm_error",):
            row[m] = float(10.0 ** rng.uniform(-5, -1.5))
        rows.append(row)
    for axis in sweep.axes:              # relative keys are stored as values, not factors
        for row in rows:
            row[axis.key] *= axis.base
    return rows


def _label_boxes(fig):
    """Per axes: the box of the axes with its tick labels and axis labels, in pixels."""
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    return [ax.get_tightbbox(renderer) for ax in fig.axes]


@pytest.mark.parametrize("keys", [("m3",), ("m1", "m2", "m3", "I1", "I2", "I3")])
def test_fixed_margins_keep_every_label_inside_and_apart(keys):
    """What tight_layout guaranteed, checked on the drawn figures: each axes' labels lie inside
    the figure and the label boxes of neighbouring axes do not overlap."""
    import matplotlib.pyplot as plt

    sweep = _sweep(keys)
    rows = _rows(sweep)
    ok = [r for r in rows if r["status"] == "ok"]
    for fig in (summary._error_histograms(plt, sweep, ok),
                summary._errors_against_keys(plt, sweep, rows)):
        try:
            page = fig.bbox
            boxes = _label_boxes(fig)
            for box in boxes:
                assert page.x0 - 0.5 <= box.x0 and box.x1 <= page.x1 + 0.5
                assert page.y0 - 0.5 <= box.y0 and box.y1 <= page.y1 + 0.5
            for a, b in itertools.combinations(boxes, 2):
                overlap_x = min(a.x1, b.x1) - max(a.x0, b.x0)
                overlap_y = min(a.y1, b.y1) - max(a.y0, b.y0)
                assert overlap_x <= 0.5 or overlap_y <= 0.5
        finally:
            plt.close(fig)


def test_every_grid_category_is_in_view():
    """A grid key drawn as categories keeps all of them in view: autoscaling to a few jittered
    points cut the last category (and its tick label) off."""
    import matplotlib.pyplot as plt

    sweep = sweep_from_dict({"scenario": "wheels", "vary": {
        "step": {"values": [0.001, 0.002, 0.004]}}})
    rows = [{"sample": i, "status": "ok", "message": "", "step": step,
             **{m: 0.01 * (1 + i) for m in summary.ERROR_METRICS + ("final_arm_error",)}}
            for i, step in enumerate((0.001, 0.002))]       # no run of the last category
    fig = summary._errors_against_keys(plt, sweep, rows)
    try:
        fig.canvas.draw()
        for ax in fig.axes:
            low, high = ax.get_xlim()
            assert (low, high) == (-0.5, 2.5)
            shown = [t.get_text() for t in ax.get_xticklabels()
                     if low <= t.get_position()[0] <= high]
            assert shown == ["0.001", "0.002", "0.004"]
    finally:
        plt.close(fig)
