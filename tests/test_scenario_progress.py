"""What ``wacrobot run`` prints while it works (scenarios.progress) and the GIF it writes."""
from __future__ import annotations

import io
import re

import numpy as np
import pytest

from scenarios.progress import RunProgress


def test_stage_lines_times_and_totals():
    out = io.StringIO()
    progress = RunProgress(stream=out, started=0.0, bar_delay=60.0)
    times = {}
    with progress.stage("simulate", "demo", total=4, times=times) as stage:
        for done in range(1, 5):
            stage.update(done)
        stage.note("4 steps")
    with progress.stage("figures", "demo", times=times):
        pass
    lines = out.getvalue().splitlines()
    assert re.fullmatch(r"  simulate +\d+\.\d\d s  4 steps", lines[0]), lines[0]
    assert lines[1].strip().startswith("figures")
    assert set(times) == {"simulate", "figures"}
    assert progress.stage_totals == pytest.approx(times)
    totals = progress.totals("run: ")
    # started=0.0 is long ago on perf_counter's clock: everything else is "other"
    assert totals["waited"] == pytest.approx(totals["other"] + sum(times.values()), rel=1e-6)
    last = out.getvalue().splitlines()[-1]
    assert last.startswith("run: ") and "simulation " in last and "figures " in last


def test_quiet_prints_nothing(capsys):
    out = io.StringIO()
    progress = RunProgress(quiet=True, stream=out)
    with progress.stage("simulate", "demo", total=3) as stage:
        stage.update(3)
    progress.heading("never shown")
    progress.totals()
    captured = capsys.readouterr()
    assert out.getvalue() == "" and captured.out == "" and captured.err == ""
    assert "simulate" in progress.stage_totals


def test_animation_frames_move_and_text_is_drawn(tmp_path):
    from PIL import Image

    from scenarios.animate import write_animation
    from scenarios.inprocess import run_inprocess
    from scenarios.spec import load_scenario

    scenario = load_scenario("wheels-and-arm").with_overrides(stop_time=2.0)
    run = run_inprocess(scenario)
    calls = []
    path = write_animation(scenario, run.columns, run.data, tmp_path / "a.gif", fps=10,
                           progress=lambda done, total: calls.append((done, total)))
    assert calls[-1] == (21, 21) and len(calls) == 21     # t = 0, 0.1, ..., 2.0 s
    gif = Image.open(path)
    assert gif.n_frames == 21
    assert gif.height >= 300                    # 10 pt text at 100 dpi: ~14 px glyphs
    gif.seek(0)
    first = np.asarray(gif.convert("RGB"), dtype=int)
    gif.seek(20)
    last = np.asarray(gif.convert("RGB"), dtype=int)
    changed = np.any(first != last, axis=2)
    rows = np.flatnonzero(changed.any(axis=1))
    # the status text (top band) and the robot (below) both changed between the frames
    assert rows.min() < 0.12 * gif.height and rows.max() > 0.5 * gif.height
