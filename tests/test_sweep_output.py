"""The integrity of a sweep's output folder (scenarios/sweep/output.py, docs/robustness.md).

Every refusal is checked with real files on disk: one line on stderr, exit 2, and every file
under the test's folder (also outside --out) byte-identical afterwards. The folders are made
with the sweep's own writers (state file, SampleTable) and metrics that need no simulation;
only the Ctrl-C test runs a (two-sample, in-process) sweep on a one-worker Dask cluster.
"""
from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from scenarios.run_output import OutputLock, write_marker
from scenarios.sweep.output import model_fingerprints, write_state
from scenarios.sweep.output import sweep_state as _state
from scenarios.sweep.spec import METRICS, load_sweep
from scenarios.sweep.table import SampleTable, columns_for, read_rows

SWEEP = """\
scenario = "wheels"
samples = {samples}
seed = {seed}
[set]
stop_time = 0.5
"wheel.end" = 0.1
"wheel.duration" = 0.3
"wheel.blend" = 0.1
[vary]
"plant.m3" = {{ distribution = "uniform", low = 0.9, high = 1.1, relative = true }}
"step" = {{ values = [0.002, 0.004] }}
"""
ROOT = Path(__file__).resolve().parents[1]


def sweep_file(folder, samples=2, seed=3, name="tiny.toml"):
    path = Path(folder) / name
    path.write_text(SWEEP.format(samples=samples, seed=seed), encoding="utf-8")
    return path


def fake_row(sweep, sample, status="ok"):
    """The row the sweep writes for ``sample``, with made-up (but plausible) metrics."""
    metrics = {m: 0.001 * (sample + 1) * (k + 1) for k, m in enumerate(METRICS)}
    return {"sample": sample, "status": status, **sweep.values(sample), **metrics,
            "message": ""}


def sweep_folder(out, sweep, samples, engine="inprocess"):
    """A folder as ``wacrobot sweep`` leaves it after running ``samples`` (ids)."""
    out.mkdir(parents=True, exist_ok=True)
    (out / ".wacrobot.lock").write_text("4242 wacrobot sweep\n")    # the last sweep's
    write_marker(out, "wacrobot sweep")
    write_state(out, _state(sweep, engine, model_fingerprints(engine)))
    with SampleTable(out / "samples.csv", columns_for(sweep.keys)) as table:
        for sample in samples:
            table.write(fake_row(sweep, sample))
    return out


@pytest.fixture
def no_figures(monkeypatch):
    """Summaries without figures, for tests about the folder rather than the summary (drawing
    them costs about a second per summary)."""
    from scenarios.sweep import summary

    monkeypatch.setattr(summary, "summary_figures", lambda sweep, rows, out, staged=None: [])


def snapshot(root):
    """Every path under ``root`` -> its bytes (files), its target (links) or 'folder'."""
    out = {}
    for path in sorted(Path(root).rglob("*")):
        key = path.relative_to(root).as_posix()
        if path.is_symlink():
            out[key] = ("link", os.readlink(path))
        elif path.is_dir():
            out[key] = "folder"
        else:
            out[key] = path.read_bytes()
    return out


def cli(argv, capsys):
    from scenarios.cli import main

    code = main([str(a) for a in argv])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def sweep_cli(file, out, *extra):
    return ["sweep", file, "--out", out, "--engine", "inprocess", "--workers", "1", "--quiet",
            *extra]


def assert_one_line_refusal(code, err, *fragments):
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("wacrobot sweep: error: "), err
    for fragment in fragments:
        assert fragment in lines[0], (fragment, lines[0])


# -- one command per folder --------------------------------------------------------------------
def hold(out, command):
    """Another process holding ``out`` as ``command`` does; returns it once it holds the lock."""
    holder = subprocess.Popen(
        [sys.executable, "-c", textwrap.dedent(f"""
            import sys, time
            from scenarios.run_output import OutputLock
            with OutputLock({str(out)!r}, command={command!r}):
                print("held", flush=True)
                sys.stdin.read()
        """)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
        env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert holder.stdout.readline().strip() == "held"
    return holder


def release(holder):
    holder.stdin.close()
    assert holder.wait(30) == 0


@pytest.mark.parametrize("holder_command", ["wacrobot sweep", "wacrobot run"])
def test_a_sweep_into_a_folder_held_by_another_command_is_refused(tmp_path, capsys,
                                                                   holder_command):
    file = sweep_file(tmp_path)
    sweep = load_sweep(file)
    out = sweep_folder(tmp_path / "out", sweep, [0, 2])
    holder = hold(out, holder_command)
    try:
        before = snapshot(tmp_path)
        code, _, err = cli(sweep_cli(file, out, "--resume"), capsys)
        assert_one_line_refusal(code, err, str(out), f"in use by another {holder_command} "
                                                     f"(pid {holder.pid})")
        assert snapshot(tmp_path) == before
    finally:
        release(holder)


def test_a_run_into_a_folder_held_by_a_sweep_is_refused(tmp_path, capsys, fmu_dir):
    """A sweep that has just taken its new folder (no sweep.json yet, which a run refuses)."""
    out = tmp_path / "out"
    out.mkdir()
    holder = hold(out, "wacrobot sweep")
    try:
        before = snapshot(tmp_path)
        code, _, err = cli(["run", "wheels", "--out", out, "--fmu-dir", fmu_dir, "--quiet"],
                           capsys)
        assert code == 2
        assert f"{out} is in use by another wacrobot sweep (pid {holder.pid})" in err
        assert snapshot(tmp_path) == before
    finally:
        release(holder)


def test_a_run_into_a_sweep_folder_is_refused(tmp_path, capsys, fmu_dir):
    """The other way round: a run's summary.md would replace the sweep's."""
    file = sweep_file(tmp_path)
    out = sweep_folder(tmp_path / "out", load_sweep(file), [0, 1])
    (out / "summary.md").write_text("the sweep's summary\n")
    before = snapshot(tmp_path)
    code, _, err = cli(["run", "wheels", "--out", out, "--fmu-dir", fmu_dir, "--quiet"], capsys)
    assert code == 2
    assert err.strip() == (f"error: output folder {out} holds a wacrobot sweep (sweep.json), "
                           "not run results: give another --out")
    assert snapshot(tmp_path) == before


def test_the_python_api_takes_the_same_lock(tmp_path):
    from scenarios.run_output import OutputError
    from scenarios.sweep.driver import run_serial, run_sweep

    sweep = load_sweep(sweep_file(tmp_path))
    out = sweep_folder(tmp_path / "out", sweep, [0])
    with OutputLock(out, command="wacrobot run"):
        before = snapshot(tmp_path)
        for run in (run_serial, run_sweep):
            with pytest.raises(OutputError, match=f"in use by another wacrobot run "
                                                  f"\\(pid {os.getpid()}\\)"):
                run(sweep, out, engine="inprocess", resume=True)
        assert snapshot(tmp_path) == before


def test_a_lock_left_by_a_dead_process_is_taken_over(tmp_path, capsys, no_figures):
    file = sweep_file(tmp_path)
    sweep = load_sweep(file)
    out = sweep_folder(tmp_path / "out", sweep, range(sweep.size))   # complete: no cluster
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True)
    (out / ".wacrobot.lock").write_text(f"{dead.stdout.strip()} wacrobot sweep\n")
    (out / ".summary.md.tmp-999999").write_text("half a summary of a killed sweep")
    code, _, err = cli(sweep_cli(file, out, "--resume"), capsys)
    assert code == 0, err
    assert (out / ".wacrobot.lock").read_text() == f"{os.getpid()} wacrobot sweep\n"
    assert "4 of 4 runs in the table" in (out / "summary.md").read_text()
    assert not list(out.glob(".*.tmp-*"))          # the killed sweep's temporary file is gone
    with OutputLock(out):                          # and the lock was released at the end
        pass


# -- only a sweep's folder, only this sweep's rows ---------------------------------------------
def _duplicate_line(out, sweep):
    lines = (out / "samples.csv").read_text().splitlines(keepends=True)
    (out / "samples.csv").write_text("".join(lines + [lines[1]]))


def _damaged_middle_line(out, sweep):
    lines = (out / "samples.csv").read_text().splitlines(keepends=True)
    lines[1] = lines[1].replace(",", ";", 3)
    (out / "samples.csv").write_text("".join(lines))


def _other_axes_header(out, sweep):
    text = (out / "samples.csv").read_text().replace("plant.m3", "plant.m2")
    (out / "samples.csv").write_text(text)


def _rows_of_another_seed(out, sweep):
    other = load_sweep(sweep_file(out.parent, seed=4, name="other.toml"))
    (out / "samples.csv").unlink()
    with SampleTable(out / "samples.csv", columns_for(other.keys)) as table:
        table.write(fake_row(other, 1))


def _unknown_status(out, sweep):
    text = (out / "samples.csv").read_text()
    (out / "samples.csv").write_text(text.replace("\n1,ok,", "\n1,great,"))


def _state_not_json(out, sweep):
    (out / "sweep.json").write_text('{"fingerprint": "abc", ')


def _state_of_another_sweep(out, sweep):
    other = load_sweep(sweep_file(out.parent, seed=4, name="other.toml"))
    write_state(out, _state(other, "inprocess"))


def _state_of_other_models(out, sweep):
    """The table was made by other code (plant or controller changed since, or other FMUs)."""
    write_state(out, _state(sweep, "inprocess", {"plant+controller sources": "0" * 64}))


def _table_link_out_of_out(out, sweep):
    outside = out.parent / "elsewhere.csv"
    (out / "samples.csv").rename(outside)
    (out / "samples.csv").symlink_to(outside)


def _summary_link_out_of_out(out, sweep):
    (out.parent / "notes.md").write_text("the user's notes\n")
    (out / "summary.md").symlink_to(out.parent / "notes.md")


def _summary_is_a_folder(out, sweep):
    (out / "summary.md").mkdir()


TABLE_REFUSALS = {
    "beyond-size": (None, ["--samples", "1"], ["holds sample 3, beyond this sweep's 2 runs",
                                               "--samples 2"]),
    "duplicate-id": (_duplicate_line, [], ["sample 0 is in the table twice (lines 2 and 5)"]),
    "damaged-line": (_damaged_middle_line, [], ["line 2 has"]),
    "other-axes": (_other_axes_header, [], ["columns plant.m2 instead of plant.m3",
                                            "another sweep's table"]),
    "other-rows": (_rows_of_another_seed, [], ["sample 1 has plant.m3 =",
                                               "made by another sweep"]),
    "unknown-status": (_unknown_status, [], ["status 'great'"]),
    "state-not-json": (_state_not_json, [], ["sweep.json is not a sweep's state file"]),
    "state-of-another-sweep": (_state_of_another_sweep, [], ["made by a different sweep "
                                                             "(fingerprint"]),
    "state-of-other-models": (_state_of_other_models, [], [
        "was made with other models (plant+controller sources differ", "two models"]),
    "table-link-outside": (_table_link_out_of_out, [], ["outside the output folder"]),
    "summary-link-outside": (_summary_link_out_of_out, [], ["outside the output folder"]),
    "summary-is-a-folder": (_summary_is_a_folder, [], ["summary.md is not a file"]),
}


@pytest.mark.parametrize("case", sorted(TABLE_REFUSALS))
def test_a_table_or_state_that_is_not_this_sweeps_is_refused_on_resume(tmp_path, capsys, case):
    damage, extra, fragments = TABLE_REFUSALS[case]
    file = sweep_file(tmp_path)
    sweep = load_sweep(file)
    out = sweep_folder(tmp_path / "out", sweep, [0, 1, 3])
    if damage is not None:
        damage(out, sweep)
    before = snapshot(tmp_path)
    code, _, err = cli(sweep_cli(file, out, "--resume", *extra), capsys)
    assert_one_line_refusal(code, err, *fragments)
    assert snapshot(tmp_path) == before


def _a_file(tmp_path):
    path = tmp_path / "results.txt"
    path.write_text("not a folder\n")
    return path, ["is a file, not a folder"]


def _a_run_result(tmp_path):
    out = tmp_path / "run-out"
    (out / "wheels").mkdir(parents=True)
    (out / "wheels" / "metrics.json").write_text('{"status": "ok"}\n')
    (out / "summary.json").write_text('{"scenarios": [], "interrupted": false}\n')
    (out / "summary.md").write_text("| scenario |\n")
    (out / ".wacrobot.lock").write_text("12 wacrobot run\n")
    return out, ["holds a wacrobot run result (summary.json, wheels/)", "not a sweep"]


def _a_scenario_folder_only(tmp_path):
    out = tmp_path / "run-out"
    (out / "arm").mkdir(parents=True)
    (out / "arm" / "result.csv").write_text("time,x\n0,0\n")
    return out, ["holds a wacrobot run result (arm/)"]


def _someone_elses_summary(tmp_path):
    out = tmp_path / "notes"
    out.mkdir()
    (out / "summary.md").write_text("my own summary\n")
    (out / "samples.csv").write_text("a,b\n1,2\n")
    return out, ["holds samples.csv, summary.md but no sweep.json", "not a folder a sweep made"]


FOLDER_REFUSALS = {"a-file": _a_file, "a-run-result": _a_run_result,
                   "a-scenario-folder": _a_scenario_folder_only,
                   "no-state-file": _someone_elses_summary}


@pytest.mark.parametrize("resume", [False, True])
@pytest.mark.parametrize("case", sorted(FOLDER_REFUSALS))
def test_an_out_that_is_not_a_sweep_folder_is_refused(tmp_path, capsys, case, resume):
    file = sweep_file(tmp_path)
    out, fragments = FOLDER_REFUSALS[case](tmp_path)
    before = snapshot(tmp_path)
    code, _, err = cli(sweep_cli(file, out, *(["--resume"] if resume else [])), capsys)
    assert_one_line_refusal(code, err, str(out), *fragments)
    assert snapshot(tmp_path) == before


def test_rows_without_resume_are_refused_and_kept(tmp_path, capsys):
    file = sweep_file(tmp_path)
    out = sweep_folder(tmp_path / "out", load_sweep(file), [0, 1])
    before = snapshot(tmp_path)
    code, _, err = cli(sweep_cli(file, out), capsys)
    assert_one_line_refusal(code, err, "already holds 2 rows: add --resume")
    assert snapshot(tmp_path) == before


def test_a_line_cut_by_a_hard_kill_is_dropped_on_resume(tmp_path, capsys, no_figures):
    """The one damage that is not refused: the last line without its newline."""
    file = sweep_file(tmp_path)
    sweep = load_sweep(file)
    out = sweep_folder(tmp_path / "out", sweep, range(sweep.size))
    complete = (out / "samples.csv").read_text()
    with open(out / "samples.csv", "a") as f:
        f.write("2,ok,0.99,0.0")                       # sample 2 again, cut mid-write
    code, _, err = cli(sweep_cli(file, out, "--resume"), capsys)
    assert code == 0, err
    assert (out / "samples.csv").read_text() == complete


# -- summary.md and the figures: replaced together, or not at all ------------------------------
def test_the_summary_and_figures_are_replaced_together(tmp_path, monkeypatch):
    """While the new figures are drawn, the previous summary and figures are what is on disk;
    at the end all are new. A figure this summary does not draw is removed."""
    from matplotlib.figure import Figure

    from scenarios.sweep.summary import write_summary

    sweep = load_sweep(sweep_file(tmp_path))
    out = sweep_folder(tmp_path / "out", sweep, [0, 1])
    names = ["error_histograms.png", "error_vs_keys.png", "summary.md"]
    for name in names + ["pass_fail_map.png"]:     # as an earlier summary left them
        (out / name).write_bytes(f"{name} of an earlier summary".encode())
    previous = snapshot(out)
    with SampleTable(out / "samples.csv", columns_for(sweep.keys)) as table:
        table.write(fake_row(sweep, 2, status="diverged"))
        table.write(fake_row(sweep, 3))
    seen_while_drawing = []
    original = Figure.savefig

    def savefig(self, fname, *args, **kwargs):
        seen_while_drawing.append({n: (out / n).read_bytes() == previous[n] for n in names})
        return original(self, fname, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", savefig)
    write_summary(sweep, out)
    assert seen_while_drawing == [dict.fromkeys(names, True)] * 2
    now = snapshot(out)
    assert all(now[n] != previous[n] for n in names)
    assert "4 of 4 runs in the table" in (out / "summary.md").read_text()
    assert "pass_fail_map.png" not in now          # one grid axis: no map
    assert sorted(now) == sorted([".wacrobot-folder", ".wacrobot.lock", "sweep.json",
                                  "samples.csv", *names])


def test_a_failing_summary_keeps_the_previous_one_and_says_so(tmp_path, capsys, monkeypatch):
    from matplotlib.figure import Figure

    file = sweep_file(tmp_path)
    sweep = load_sweep(file)
    out = sweep_folder(tmp_path / "out", sweep, range(sweep.size))
    for name in ("summary.md", "error_histograms.png", "error_vs_keys.png"):
        (out / name).write_bytes(f"{name} of 2 of 4 runs".encode())
    before = snapshot(tmp_path)
    calls = []
    original = Figure.savefig

    def savefig(self, *args, **kwargs):     # the first figure is written, the second fails
        calls.append(1)
        if len(calls) == 2:
            raise OSError(28, "No space left on device")
        return original(self, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", savefig)
    code, _, err = cli(sweep_cli(file, out, "--resume"), capsys)
    assert code == 1 and len(calls) == 2
    assert len(err.strip().splitlines()) == 1, err
    assert "could not write the summary (OSError: [Errno 28] No space left on device)" in err
    assert "summary.md and the figures are the previous ones" in err
    after = snapshot(tmp_path)
    assert after.pop("out/.wacrobot.lock") == f"{os.getpid()} wacrobot sweep\n".encode()
    before.pop("out/.wacrobot.lock")
    assert after == before                      # the old summary; no temporary file left


# -- Ctrl-C ------------------------------------------------------------------------------------
def test_ctrl_c_exits_130_releases_the_lock_and_sums_up_the_rows_present(tmp_path, capsys,
                                                                          monkeypatch,
                                                                          no_figures, ctrl_c):
    """A real SIGINT in the driver after the first finished run (of 4, one worker)."""
    from scenarios.sweep import driver

    file = sweep_file(tmp_path)
    out = tmp_path / "out"
    original = driver._record

    def record_then_interrupt(table, row, outcome, on_row):
        original(table, row, outcome, on_row)
        if outcome.ran == 1:
            ctrl_c()

    monkeypatch.setattr(driver, "_record", record_then_interrupt)
    code, _, err = cli(sweep_cli(file, out), capsys)
    assert code == 130, err
    assert "interrupted: 1 runs finished this time" in err and "Traceback" not in err
    _, rows = read_rows(out / "samples.csv")
    assert len(rows) == 1
    summary = (out / "summary.md").read_text()
    assert "1 of 4 runs in the table" in summary and "**Incomplete**: 3 runs missing" in summary
    with OutputLock(out):                       # released: this process can take it again
        pass
    assert not list(out.glob(".*.tmp-*"))


def test_ctrl_c_while_the_summary_is_drawn_keeps_the_previous_one(tmp_path, capsys,
                                                                   monkeypatch):
    from scenarios.sweep import summary

    file = sweep_file(tmp_path)
    sweep = load_sweep(file)
    out = sweep_folder(tmp_path / "out", sweep, range(sweep.size))
    before = snapshot(tmp_path)

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(summary, "summary_figures", interrupted)
    code, _, err = cli(sweep_cli(file, out, "--resume"), capsys)
    assert code == 130
    assert err.strip().splitlines() == [
        f"wacrobot sweep: error: could not write the summary (interrupted); no summary.md was "
        f"written; {out / 'samples.csv'} holds the runs (--resume writes the summary again)"]
    after = snapshot(tmp_path)
    after.pop("out/.wacrobot.lock"), before.pop("out/.wacrobot.lock")
    assert after == before
    with OutputLock(out):
        pass


# -- the fingerprint covers everything a run is given (issue 21, class 4) --------------------------
def test_everything_a_run_is_given_is_in_the_fingerprint(tmp_path):
    """The worker's task is Sweep.run_settings() plus the sample's own keys; changing any
    setting (derived from the code, not a list of names here) changes the fingerprint."""
    import dataclasses

    from scenarios.sweep.driver import TASK_OWN_KEYS, _task
    from scenarios.sweep.spec import sweep_fingerprint

    sweep = load_sweep(sweep_file(tmp_path))
    task = _task(sweep, 0, "inprocess")
    assert set(task) - set(TASK_OWN_KEYS) == set(sweep.run_settings())
    vary = {a.key: {"values": list(a.values)} if a.is_grid else dict(a.parameters)
            for a in sweep.axes}
    base = sweep_fingerprint(sweep, vary)
    for key, value in sweep.run_settings().items():
        other = ({**value, "stop_time": 123.0} if isinstance(value, dict)
                 else value + 0.1 if isinstance(value, float) else f"{value}-renamed")
        changed_sweep = dataclasses.replace(sweep, **{key: other})
        assert sweep_fingerprint(changed_sweep, vary) != base, key


def test_resume_after_adding_fall_angle_is_refused(tmp_path):
    """The audit's instance: fall_angle added to the sweep file, then --resume: rows judged by
    two criteria in one table. Now the fingerprint differs and the resume is refused."""
    from scenarios.sweep.output import SweepStateError, check_folder

    file = sweep_file(tmp_path)
    sweep = load_sweep(file)
    out = sweep_folder(tmp_path / "out", sweep, [0])
    before = snapshot(tmp_path / "out")
    file.write_text("fall_angle = 0.5\n" + file.read_text(encoding="utf-8"), encoding="utf-8")
    changed = load_sweep(file)
    assert changed.fall_angle == 0.5 and changed.keys == sweep.keys
    with pytest.raises(SweepStateError, match="made by a different sweep \\(fingerprint"):
        check_folder(changed, out, "inprocess", resume=True)
    assert check_folder(sweep, out, "inprocess", resume=True)      # the same file still resumes
    assert snapshot(tmp_path / "out") == before
