"""One rule for every command that writes a folder (scenarios/run_output.py, FolderRules).

A command replaces only what a marker it wrote proves to be its own earlier result; a user's
file or folder, a folder of another command, or a name that collides with a result file is
refused before anything is written: exit 2, one line, nothing on disk changed. Each case below
is an instance of one of the classes of issue 21 (data loss through an output name, names that
collide with result files, commands writing into each other's folders).
"""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from scenarios.run_output import MARKER_NAME, OutputError, check_name, write_marker
from tests.test_integrity import SHORT, _write, check_refused_command, cli


def _scenario(tmp, name, filename="case.toml"):
    return _write(tmp / filename, f'name = "{name}"\n' + SHORT)


def _user_folder(tmp, name, inside="out"):
    """A folder of the user's, with a file in it, at ``tmp/inside/name``."""
    base = tmp / inside if inside else tmp
    _write(base / name / "thesis.txt", "years of work")
    return base


def _made_by(tmp, command, name="out", files=("summary.md", "summary.json")):
    """``tmp/name`` as ``command`` leaves it (its marker and some of its files)."""
    folder = tmp / name
    folder.mkdir(parents=True, exist_ok=True)
    write_marker(folder, command)
    for file in files:
        _write(folder / file, f"{file} of {command}")
    return folder


def _legacy_sweep(tmp):
    folder = tmp / "out"
    _write(folder / "sweep.json", json.dumps({"fingerprint": "x", "engine": "inprocess"}))
    _write(folder / "summary.md", "a sweep's summary")
    return folder


def _run(scenario, out):
    return ["run", scenario, "--out", out, "--quiet", "--no-figures", "--no-animation"]


def _case(tmp, name, filename):
    return _write(tmp / filename, json.dumps({"name": name, "step": 0.01, "stop_time": 0.1}))


def _old_fmus(tmp, tool):
    """``tmp/fmus`` with both FMUs as zips whose modelDescription names ``tool``, dated 1970
    (older than any source: a run would rebuild them)."""
    import os
    import zipfile

    folder = tmp / "fmus"
    folder.mkdir()
    for model in ("WAcrobotPlant", "WAcrobotController"):
        path = folder / f"{model}.fmu"
        with zipfile.ZipFile(path, "w") as archive:
            archive.writestr("modelDescription.xml", f'<?xml version="1.0"?>\n'
                             f'<fmiModelDescription generationTool="{tool}" '
                             f'modelName="{model}"/>')
        os.utime(path, (0, 0))
    return folder


#: (id, setup(tmp, fmu_dir) -> argv, exit code, stderr fragment)
CASES = [
    # --fmu-dir: a user's FMUs older than the sources were replaced by fresh pythonfmu builds
    ("run-fmu-dir-of-another-tools-fmus",
     lambda t, f: _run("wheels", t / "out") + ["--fmu-dir", _old_fmus(t, "OpenModelica")], 2,
     "is not an FMU a wacrobot build made: it is not replaced by a fresh pythonfmu build"),
    ("run-fmu-dir-of-native-fmus",
     lambda t, f: _run("wheels", t / "out") + ["--fmu-dir", _old_fmus(
         t, "wacrobot native build (scenarios/packaging/native.py, C99)")], 2,
     "is a native wacrobot build (add --native to run it)"),
    ("run-native-fmu-dir-of-another-tools-fmus",
     lambda t, f: _run("wheels", t / "out") + ["--native", "--fmu-dir",
                                               _old_fmus(t, "Dymola")], 2,
     "it is not replaced by a fresh native build"),
    # class 1: a scenario named like a folder in --out replaced it (the thesis was gone)
    ("run-scenario-named-like-a-user-folder",
     lambda t, f: _run(_scenario(t, "Documents"), _user_folder(t, "Documents")) + [
         "--fmu-dir", f], 2, "is not an earlier result of wacrobot run (no .wacrobot-folder)"),
    ("run-out-dot-scenario-named-build",
     lambda t, f: _run(_scenario(t, "build"), _user_folder(t, "build", inside="")) + [
         "--fmu-dir", f], 2, "build exists and is not an earlier result of wacrobot run"),
    ("run-scenario-named-like-a-user-file",
     lambda t, f: _run(_scenario(t, "notes"), _write(t / "out" / "notes", "x").parent) + [
         "--fmu-dir", f], 2, "is not a folder wacrobot run wrote"),
    ("run-scenario-named-like-another-commands-folder",
     lambda t, f: _run(_scenario(t, "short"), _made_by(t / "out", "wacrobot compare-modes",
                                                     "short").parent) + ["--fmu-dir", f], 2,
     "it holds results of wacrobot compare-modes"),
    ("run-into-a-folder-with-a-users-summary",
     lambda t, f: _run(_scenario(t, "short"), _write(t / "out" / "summary.md", "mine").parent)
     + ["--fmu-dir", f], 2, "summary.md exists and was not written by wacrobot run"),
    # class 2: names that collide with the result files (or any file-like name)
    ("scenario-named-index-html",
     lambda t, f: _run(_scenario(t, "index.html"), t / "out") + ["--fmu-dir", f], 2,
     "'index.html' is not a valid scenario name"),
    ("scenario-named-summary-json",
     lambda t, f: _run(_scenario(t, "summary.json"), t / "out") + ["--fmu-dir", f], 2,
     "'summary.json' is not a valid scenario name"),
    ("scenario-named-like-a-file",
     lambda t, f: _run(_scenario(t, "notes.txt"), t / "out") + ["--fmu-dir", f], 2,
     "is not a valid scenario name"),
    ("scenario-named-a-windows-device",
     lambda t, f: _run(_scenario(t, "nul"), t / "out") + ["--fmu-dir", f], 2, "reserved"),
    # class 3: commands writing into each other's folders
    ("compare-modes-into-a-run-folder",
     lambda t, f: ["compare-modes", _scenario(t, "short"), "--out", _made_by(t, "wacrobot run"),
                   "--fmu-dir", f, "--no-figures"], 2,
     "holds the results of wacrobot run (.wacrobot-folder), not of wacrobot compare-modes"),
    ("compare-modes-into-a-sweep-folder",
     lambda t, f: ["compare-modes", _scenario(t, "short"), "--out", _legacy_sweep(t),
                   "--fmu-dir", f, "--no-figures"], 2, "holds the results of wacrobot sweep"),
    ("compare-modes-into-a-users-folder",
     lambda t, f: ["compare-modes", _scenario(t, "short"), "--out",
                   _write(t / "out" / "summary.json", "{}").parent, "--fmu-dir", f], 2,
     "summary.json exists and was not written by wacrobot compare-modes"),
    ("run-into-a-compare-modes-folder",
     lambda t, f: _run(_scenario(t, "short"), _made_by(t, "wacrobot compare-modes"))
     + ["--fmu-dir", f], 2, "holds the results of wacrobot compare-modes"),
    ("sweep-into-a-compare-modes-folder",
     lambda t, f: ["sweep", "mismatch", "--samples", "1", "--engine", "inprocess", "--out",
                   _made_by(t, "wacrobot compare-modes", files=("other.png",)), "--quiet"], 2,
     "holds the results of wacrobot compare-modes"),
    ("make-reference-into-a-run-folder",
     lambda t, f: ["make-reference", _case(t, "c", "c.json"), "-o", _made_by(t, "wacrobot run")],
     2, "holds the results of wacrobot run"),
    ("make-reference-over-its-own-definition",
     lambda t, f: ["make-reference", _case(t, "c", "c.json"), "-o", t], 2,
     "c.json exists and was not written by wacrobot make-reference"),
    ("make-reference-two-cases-one-name",
     lambda t, f: ["make-reference", _case(t, "c", "a.json"), _case(t, "c", "b.json"), "-o",
                   t / "out"], 2, "case 'c' is also defined by"),
    ("export-cross-check-into-a-run-folder",
     lambda t, f: ["export-cross-check", _made_by(t, "wacrobot run"), "--fmu",
                   f / "WAcrobotPlant.fmu"], 2,
     "holds the results of wacrobot run: the cross-check models are not written into it"),
    ("export-cross-check-into-a-sweep-folder",
     lambda t, f: ["export-cross-check", _legacy_sweep(t), "--fmu", f / "WAcrobotPlant.fmu"],
     2, "holds the results of wacrobot sweep"),
    ("make-reference-of-a-folder",
     lambda t, f: ["make-reference", _user_folder(t, "c.json", inside="") / "c.json", "-o",
                   t / "out"], 2,
     "is a folder, not a file"),
    # --out '' was the current folder
    ("run-out-empty", lambda t, f: _run("wheels", "") + ["--fmu-dir", f], 2, "an empty name"),
    ("compare-modes-out-empty",
     lambda t, f: ["compare-modes", "wheels", "--out", "", "--fmu-dir", f], 2, "an empty name"),
    ("sweep-out-empty",
     lambda t, f: ["sweep", "mismatch", "--samples", "1", "--engine", "inprocess", "--out", "",
                   "--quiet"], 2, "an empty name"),
    ("make-reference-out-empty",
     lambda t, f: ["make-reference", _case(t, "c", "c.json"), "-o", ""], 2, "an empty name"),
]


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_a_folder_that_is_not_the_commands_own_is_refused(case, tmp_path, fmu_dir, capsys,
                                                           monkeypatch):
    name, setup, expected, fragment = case
    check_refused_command(setup, expected, fragment, (), tmp_path, fmu_dir, capsys, monkeypatch)
    assert not list(tmp_path.rglob(".*.partial-*"))


def test_a_run_replaces_its_own_scenario_folder_and_adopts_a_fresh_folder(tmp_path, fmu_dir,
                                                                          capsys):
    """The rule lets the ordinary cases through: a folder the user made for the results (with
    other things in it) is adopted, and a second run replaces its own scenario folder."""
    out = tmp_path / "out"
    _write(out / "notes.txt", "the user's")
    scenario = _scenario(tmp_path, "short")
    for _ in range(2):
        code, _, err = cli(_run(scenario, out) + ["--fmu-dir", fmu_dir], capsys)
        assert code == 0, err
    assert json.loads((out / MARKER_NAME).read_text())["command"] == "wacrobot run"
    assert json.loads((out / "short" / MARKER_NAME).read_text())["command"] == "wacrobot run"
    assert (out / "notes.txt").read_text() == "the user's"


@pytest.mark.parametrize("name", ["wheels", "second-arm", "theta-0.5", "run_2", "A1"])
def test_plain_names_are_scenario_names(name):
    assert check_name(name) == name


@pytest.mark.parametrize("name", ["index.html", "Summary.MD", "samples.csv", "sweep.json", "a.b",
                                  "1.", ".hidden", "..", "a/b", "CON", "lpt1", "", "x" * 65,
                                  "é", "a b"])
def test_names_that_are_not_plain_folder_names_are_refused(name):
    with pytest.raises(ValueError, match="not a valid scenario name"):
        check_name(name)


def test_drawings_a_stopped_run_did_not_collect_are_discarded_whole(tmp_path):
    """Ctrl-C while the worker processes drew left an ``ok`` folder with some figures: now a
    worker draws into a hidden staging folder, the files move in together when collected, and
    a drawing not collected is removed whole, the scenario's metrics.json saying why."""
    from scenarios.inprocess import run_inprocess
    from scenarios.progress import RunProgress
    from scenarios.render import Renderer
    from scenarios.results import write_metrics
    from scenarios.spec import load_scenario

    scenario = load_scenario(_scenario(tmp_path, "short"))
    result = run_inprocess(scenario)
    folder = tmp_path / "out" / "short"
    folder.mkdir(parents=True)
    metrics = {"scenario": "short", "status": "ok"}
    with Renderer(RunProgress(quiet=True), jobs=1) as renderer:
        renderer.submit(scenario, result.columns, result.data, folder, metrics,
                        figures=True, animation=False,
                        write=lambda m: write_metrics(folder / "metrics.json", m))
        staging = list((tmp_path / "out").glob(".short.partial-render-*"))
        assert len(staging) == 1
    # left the block without finish(): the drawing was not collected
    assert sorted(p.name for p in folder.iterdir()) == ["metrics.json"]
    assert "not drawn: the command was stopped" in json.loads(
        (folder / "metrics.json").read_text())["render_error"]
    assert not staging[0].exists()

    metrics = {"scenario": "short", "status": "ok"}
    with Renderer(RunProgress(quiet=True), jobs=1) as renderer:       # collected: all in
        renderer.submit(scenario, result.columns, result.data, folder, metrics,
                        figures=True, animation=False)
        renderer.finish()
    from scenarios.figures import FIGURE_NAMES
    assert len(metrics["figures"]) == len(FIGURE_NAMES)
    assert all(Path(p).parent == folder and Path(p).is_file() for p in metrics["figures"])
    assert not list((tmp_path / "out").glob(".short.partial-render-*"))


# -- the single-file rule (scenarios.run_output.check_output_file) -------------------------------
def _zip(path, members):
    import zipfile

    path.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(path, "w") as archive:
        for name, text in members.items():
            archive.writestr(name, text)
    return path


def _png(path, software):
    """A real PNG whose Software text is ``software`` (None: matplotlib's own)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path.parent.mkdir(parents=True, exist_ok=True)
    fig = plt.figure(figsize=(1, 1))
    fig.savefig(path, format="png", metadata={"Software": software} if software else None)
    plt.close(fig)
    return path


def _link(path, target):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.symlink_to(target)
    return path


def _verify(f, *options):
    return ["verify-plant", f / "WAcrobotPlant.fmu", *options]


#: (id, setup(tmp, fmu_dir) -> argv, stderr fragment): every command that writes one file (or
#: FMU files into a folder) refuses, before anything runs, to replace a file it did not write.
FILE_CASES = [
    ("verify-json-over-a-users-json",
     lambda t, f: _verify(f, "--json", _write(t / "results.json", '{"mine": 1}')),
     "--json", "exists and is not written by wacrobot verify-plant"),
    ("verify-junit-over-another-tools-report",
     lambda t, f: _verify(f, "--junit-xml", _write(
         t / "junit.xml", '<?xml version="1.0"?>\n<testsuites name="pytest" tests="3"/>')),
     "--junit-xml", "exists and is not written by wacrobot verify-plant"),
    ("verify-junit-over-a-users-text",
     lambda t, f: _verify(f, "--junit-xml", _write(t / "README.md", "# my notes")),
     "--junit-xml", "is not written by wacrobot verify-plant: nothing replaced"),
    ("verify-json-and-junit-one-file",
     lambda t, f: _verify(f, "--junit-xml", t / "report", "--json", t / "report"),
     "--junit-xml", "and --json name the same file"),
    ("verify-json-a-link",
     lambda t, f: _verify(f, "--json", _link(t / "r.json", _write(t / "elsewhere.txt", "x"))),
     "--json", "is a link: nothing replaced"),
    ("export-ssp-over-a-users-zip",
     lambda t, f: ["export-ssp", "wheels", "-o", _zip(t / "thesis.ssp", {"ch1.tex": "x"}),
                   "--fmu-dir", f], "--out", "exists and is not written by wacrobot export-ssp"),
    ("export-ssp-over-another-tools-ssp",
     lambda t, f: ["export-ssp", "arm", "-o", _zip(t / "plant.ssp", {
         "SystemStructure.ssd": '<ssd:SystemStructureDescription generationTool="Dymola"/>'}),
                   "--fmu-dir", f], "--out", "exists and is not written by wacrobot export-ssp"),
    ("export-ssp-under-a-file",
     lambda t, f: ["export-ssp", "wheels", "-o", _write(t / "plain", "x") / "a.ssp",
                   "--fmu-dir", f], "--out", "is a file, not a folder"),
    ("export-ssp-over-a-wacrobot-fmu",
     lambda t, f: ["export-ssp", "wheels", "-o", _zip(t / "WAcrobotPlant.ssp", {
         "resources/wacrobot_fingerprint.json": "{}"}), "--fmu-dir", f], "--out",
     "exists and is written by wacrobot build"),
    ("export-closed-loop-over-a-users-file",
     lambda t, f: ["export-closed-loop", "second-arm", "--out", _write(t / "model.fmu", "x")],
     "", "exists and is not a closed-loop FMU written by wacrobot export-closed-loop"),
    ("build-over-another-tools-fmu",
     lambda t, f: ["build", "--out", _zip(t / "fmus" / "WAcrobotController.fmu", {
         "modelDescription.xml": '<fmiModelDescription generationTool="OpenModelica"/>'}).parent],
     "--out", "WAcrobotController.fmu exists and is not written by wacrobot build"),
    ("build-native-over-a-users-file",
     lambda t, f: ["build", "--native", "--out", _write(t / "n" / "WAcrobotPlant.fmu",
                                                        "mine").parent],
     "--out", "WAcrobotPlant.fmu exists and is not written by wacrobot build"),
    ("build-out-a-file",
     lambda t, f: ["build", "--out", _write(t / "fmus.txt", "x")], "--out", "a file, not a folder"),
    ("manifold-over-a-users-png",
     lambda t, f: ["manifold", "--out", _png(t / "holiday.png", None)], "--out",
     "exists and is not written by wacrobot manifold"),
    ("manifold-into-a-folder-over-a-users-png",
     lambda t, f: ["manifold", "--out", _png(t / "figs" / "manifold.png", "GIMP 2.10").parent],
     "--out", "manifold.png exists and is not written by wacrobot manifold"),
]


@pytest.mark.parametrize("case", FILE_CASES, ids=[c[0] for c in FILE_CASES])
def test_a_file_that_is_not_the_commands_own_is_refused(case, tmp_path, fmu_dir, capsys,
                                                         monkeypatch):
    name, setup, option, fragment = case
    err = check_refused_command(setup, 2, fragment, (), tmp_path, fmu_dir, capsys, monkeypatch)
    assert option in err


def test_each_command_replaces_its_own_file(tmp_path, fmu_dir, capsys):
    """The rule lets a command's own earlier file through, and the mark proves it."""
    from scenarios.run_output import file_owner

    figure = tmp_path / "m.png"
    for _ in range(2):
        code, _, err = cli(["manifold", "--out", figure], capsys)
        assert code == 0, err
    assert file_owner(figure) == "wacrobot manifold"
    # The FMUs of a wacrobot build (pythonfmu), any flavour, count as its own: build may replace
    from scenarios.packaging.build import check_build_out

    check_build_out(fmu_dir, ("WAcrobotPlant", "WAcrobotController"))
    assert file_owner(fmu_dir / "WAcrobotPlant.fmu") == "wacrobot build"
    assert file_owner(_write(tmp_path / "a.json", '{"written_by": "wacrobot verify-plant"}'))\
        == "wacrobot verify-plant"
    assert file_owner(_write(tmp_path / "c.json", '{"by": "wacrobot verify-plant"}')) is None


def test_verify_plant_replaces_its_own_reports(tmp_path, fmu_dir, capsys):
    from scenarios.run_output import file_owner

    junit, report = tmp_path / "junit.xml", tmp_path / "report.json"
    for _ in range(2):
        code, _, err = cli(_verify(fmu_dir, "--junit-xml", junit, "--json", report), capsys)
        assert code == 0, err
    assert file_owner(junit) == file_owner(report) == "wacrobot verify-plant"
    assert json.loads(report.read_text())["passed"] is True
    assert not list(tmp_path.glob(".*.tmp-*"))


def test_export_ssp_replaces_its_own_archive(tmp_path, fmu_dir, capsys):
    from scenarios.run_output import file_owner

    archive = tmp_path / "w.ssp"
    for _ in range(2):
        code, _, err = cli(["export-ssp", "wheels", "-o", archive, "--fmu-dir", fmu_dir], capsys)
        assert code == 0, err
    assert file_owner(archive) == "wacrobot export-ssp"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["w.ssp"]


# -- staging folders (.NAME.partial-PID): every way out of a run removes them -----------------
def _partials(root):
    return sorted(p.name for p in Path(root).rglob(".*.partial-*")) + sorted(
        p.name for p in Path(root).rglob(".*.old-*"))


def _previous_run(out, name="short"):
    """``out/name`` as an earlier ``wacrobot run`` left it (marker, one result file)."""
    folder = _made_by(out, "wacrobot run", name, files=("result.csv",))
    write_marker(out, "wacrobot run")
    return folder


def _fail_on(exc, when):
    """An ``os.replace`` that raises ``exc`` for the call ``when(src, dst)`` picks."""
    import os

    real = os.replace

    def replace(src, dst):
        if when(Path(src), Path(dst)):
            raise exc
        return real(src, dst)
    return replace


def _refused_before(out, monkeypatch):
    _user_folder(out.parent, "short", inside=out.name)
    return OutputError


def _marker_fails(out, monkeypatch):
    import scenarios.run_output as run_output

    def no_space(folder, command):
        raise OSError(28, "No space left on device")
    monkeypatch.setattr(run_output, "write_marker", no_space)
    return OSError


#: (id, prepare(out, monkeypatch) -> expected exception, before or at StagedFolder())
BEFORE_STAGING = [
    ("refused-before-staging", _refused_before),
    ("marker-write-fails-after-mkdir", _marker_fails),
]


@pytest.mark.parametrize("case", BEFORE_STAGING, ids=[c[0] for c in BEFORE_STAGING])
def test_a_staging_folder_that_cannot_start_leaves_nothing(case, tmp_path, monkeypatch):
    from scenarios.run_output import StagedFolder

    out = tmp_path / "out"
    out.mkdir()
    expected = case[1](out, monkeypatch)
    before = sorted(p.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("*"))
    with pytest.raises(expected):
        StagedFolder(out, "short")
    assert sorted(p.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("*")) == before


#: (id, exception raised by os.replace, which rename fails, what OUT/short holds afterwards)
AT_COMMIT = [
    ("refused-at-commit-a-user-folder-appeared", None, None, "years of work"),
    ("disk-full-on-the-first-rename", OSError(28, "No space left on device"),
     lambda src, dst: dst.name.startswith(".short.old-"), "result.csv of wacrobot run"),
    ("disk-full-on-the-second-rename", OSError(28, "No space left on device"),
     lambda src, dst: src.name.startswith(".short.partial-"), "result.csv of wacrobot run"),
    ("ctrl-c-between-the-two-renames", KeyboardInterrupt(),
     lambda src, dst: src.name.startswith(".short.partial-"), "result.csv of wacrobot run"),
]


@pytest.mark.parametrize("case", AT_COMMIT, ids=[c[0] for c in AT_COMMIT])
def test_a_commit_that_fails_keeps_the_previous_folder_and_no_staging(case, tmp_path,
                                                                     monkeypatch):
    import os

    from scenarios.run_output import StagedFolder

    name, exc, when, kept = case
    out = tmp_path / "out"
    out.mkdir()
    if exc is None:
        staged = StagedFolder(out, "short")
        _user_folder(tmp_path, "short")            # appears while the run runs
        expected = OutputError
        keep = out / "short" / "thesis.txt"
    else:
        _previous_run(out)
        staged = StagedFolder(out, "short")
        monkeypatch.setattr(os, "replace", _fail_on(exc, when))
        expected = type(exc)
        keep = out / "short" / "result.csv"
    staged.file("result.csv").write_text("the new run")
    with pytest.raises(expected):
        staged.commit()
    monkeypatch.undo()
    assert keep.read_text() == kept
    assert _partials(tmp_path) == []


@pytest.mark.parametrize("raised, status", [(RuntimeError("a bug"), "failed"),
                                            (KeyboardInterrupt(), "interrupted")])
@pytest.mark.parametrize("metrics_write_fails", [False, True])
def test_a_run_stopped_by_an_exception_leaves_no_staging(tmp_path, monkeypatch, raised, status,
                                                         metrics_write_fails):
    """A run that raises (a bug, a second Ctrl-C) ends as a ``failed``/``interrupted`` folder,
    also when even its metrics.json cannot be written; never as a staging folder."""
    import scenarios.runner as runner
    from scenarios.spec import load_scenario

    out = tmp_path / "out"
    out.mkdir()

    def stop(*args, **kwargs):
        raise raised
    monkeypatch.setattr(runner, "_run_into", stop)
    if metrics_write_fails:
        def no_space(path, metrics):
            raise OSError(28, "No space left on device")
        monkeypatch.setattr(runner, "write_metrics", no_space)
    with pytest.raises((type(raised), OSError)):
        runner.run_and_save(load_scenario(_scenario(tmp_path, "short")), out, fmu_paths={},
                            show_progress=False)
    assert _partials(tmp_path) == []
    if not metrics_write_fails:
        assert json.loads((out / "short" / "metrics.json").read_text())["status"] == status


def test_a_drawing_that_cannot_be_submitted_leaves_no_staging(tmp_path):
    from scenarios.progress import RunProgress
    from scenarios.render import Renderer

    class BrokenPool:
        def submit(self, *args):
            raise RuntimeError("the pool is broken")

        def shutdown(self, *args, **kwargs):
            pass

    folder = tmp_path / "out" / "short"
    folder.mkdir(parents=True)
    renderer = Renderer(RunProgress(quiet=True), jobs=0)
    renderer._pool = BrokenPool()
    with pytest.raises(RuntimeError, match="broken"):
        renderer.submit(None, (), None, folder, {}, figures=True, animation=False)
    assert _partials(tmp_path) == []


def test_work_a_killed_command_left_goes_with_the_next_one_of_its_kind(tmp_path, monkeypatch):
    """The staging rule where no lock holds the folder (a single output's folder, the system's
    temporary folder): ``.NAME.partial-PID-N`` folders and ``.NAME.tmp-PID`` files of a process
    that has ended are removed by the next command writing NAME; a live process's, another
    NAME's and the user's files stay. tempfile's folders of a SIGKILLed command stayed."""
    import subprocess
    import sys
    import tempfile

    from scenarios.run_output import StagedFiles, scratch_folder

    ended = subprocess.Popen([sys.executable, "-c", "pass"])
    ended.wait()
    alive = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
        dead, live = ended.pid, alive.pid
        for name in (f".wacrobot_ssp.partial-{dead}-3", f".wacrobot_ssp.partial-{live}-1",
                     f".wacrobot_cosim.partial-{dead}-1", "wacrobot_ssp_user"):
            (tmp_path / name).mkdir()
            (tmp_path / name / "WAcrobotPlant.fmu").write_bytes(b"x")
        for name in (f".m.png.tmp-{dead}", f".m.png.tmp-{live}", f".n.png.tmp-{dead}"):
            (tmp_path / name).write_bytes(b"half a png")
        with scratch_folder("ssp") as work:
            assert work.parent == tmp_path and work.name.startswith(".wacrobot_ssp.partial-")
            assert work.stat().st_mode & 0o777 == 0o700
        with StagedFiles() as staged:
            staged.file(tmp_path / "m.png").write_bytes(b"png")
    finally:
        alive.kill()
        alive.wait()
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([
        f".wacrobot_ssp.partial-{live}-1", f".wacrobot_cosim.partial-{dead}-1",
        "wacrobot_ssp_user", f".m.png.tmp-{live}", f".n.png.tmp-{dead}", "m.png"])


def test_the_sweep_spawn_wrapper_of_a_killed_driver_goes_with_the_next_sweep(tmp_path):
    """A sweep driver's SIGINT-ignoring spawn wrapper lives for the process (its nanny spawns
    replacement workers any time): removed at a normal exit, and after a SIGKILL by the next
    driver that makes one. It was a tempfile folder only an exit handler removed (61 of them had
    piled up in /tmp in one day of killed test sweeps)."""
    import os
    import signal
    import subprocess
    import sys

    script = ("import os, signal, sys, tempfile\n"
              "tempfile.tempdir = sys.argv[1]\n"
              "from scenarios.sweep.driver import _spawn_ignoring_sigint\n"
              "import multiprocessing.spawn as spawn\n"
              "_spawn_ignoring_sigint()\n"
              "print(os.fsdecode(spawn.get_executable()), flush=True)\n"
              "if sys.argv[2] == 'kill':\n"
              "    os.kill(os.getpid(), signal.SIGKILL)\n")
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1]))

    def driver(how):
        done = subprocess.run([sys.executable, "-c", script, str(tmp_path), how], env=env,
                              capture_output=True, text=True, timeout=120)
        return done.returncode, Path(done.stdout.strip())

    code, killed_wrapper = driver("kill")
    assert code == -signal.SIGKILL and killed_wrapper.is_file()       # left behind
    assert killed_wrapper.parent.name.startswith(".wacrobot_sweep_spawn.partial-")
    code, wrapper = driver("exit")
    assert code == 0 and wrapper.parent != killed_wrapper.parent
    assert list(tmp_path.iterdir()) == []          # the killed one's and its own: both gone


def test_fmus_a_killed_process_extracted_go_with_the_next_extraction(tmp_path, native_fmu_dir):
    """The master extracts each FMU once per process (load_fmu) and removes it at exit; a
    process ended outright (a sweep worker ended for a hung run, SIGKILL) left its extracted
    FMUs in /tmp for good (tempfile, about 1 MB each: two per timed-out pythonfmu run). The
    next extraction now removes those whose process has ended."""
    import os
    import signal
    import subprocess
    import sys

    plant = native_fmu_dir / "WAcrobotPlant.fmu"
    script = ("import os, signal, sys, tempfile\n"
              "tempfile.tempdir = sys.argv[1]\n"
              "from scenarios.engine.master import load_fmu\n"
              "print(load_fmu(sys.argv[2])[1], flush=True)\n"
              "if sys.argv[3] == 'kill':\n"
              "    os.kill(os.getpid(), signal.SIGKILL)\n")
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1]))

    def process(how):
        done = subprocess.run([sys.executable, "-c", script, str(tmp_path), str(plant), how],
                              env=env, capture_output=True, text=True, timeout=120)
        return done.returncode, Path(done.stdout.strip())

    code, killed = process("kill")
    assert code == -signal.SIGKILL and (killed / "modelDescription.xml").is_file()
    assert killed.name.startswith(".wacrobot_fmu.partial-")
    code, own = process("exit")
    assert code == 0 and own != killed
    assert list(tmp_path.iterdir()) == []          # the killed one's and its own: both gone
