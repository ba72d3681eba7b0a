"""Result integrity and hostile input (issue 9): every misuse has a defined outcome.

Each table row is one misuse: what is done, the FMI status or exit code expected, a fragment of
the message expected, and (for the commands) that nothing else changed on disk. The FMI rows
follow the table in docs/importing.md; the command rows the guarantees in docs/scenarios.md.
"""
from __future__ import annotations

import ctypes
import json
import math
import re

import pytest

from scenarios.engine.fmu_log import FmuLog

OK, DISCARD, FATAL = 0, 2, 4


# -- FMI 2.0 state machine of the pythonfmu FMUs -------------------------------------------------
class Raw:
    """One FMU instance driven through the raw FMI functions (statuses, no exceptions)."""

    def __init__(self, fmu_path, unzip_dir, state):
        from fmpy import read_model_description
        from fmpy.fmi2 import FMU2Slave

        md = read_model_description(str(fmu_path))
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.log = FmuLog()
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=str(unzip_dir),
                             modelIdentifier=md.coSimulation.modelIdentifier, instanceName="raw")
        self.fmu.instantiate(callbacks=self.log.callbacks, loggingOn=True)
        self.c, self.dll = self.fmu.component, self.fmu.dll
        if state in ("initialized", "terminated"):
            self.fmu.setupExperiment(startTime=0.0)
            self.fmu.enterInitializationMode()
            self.fmu.exitInitializationMode()
        if state == "terminated":
            self.fmu.terminate()

    def set_real(self, name, value):
        return self.dll.fmi2SetReal(self.c, (ctypes.c_uint * 1)(self.vr[name]), 1,
                                    (ctypes.c_double * 1)(value))

    def set_integer(self, name, value):
        return self.dll.fmi2SetInteger(self.c, (ctypes.c_uint * 1)(self.vr[name]), 1,
                                       (ctypes.c_int * 1)(value))

    def set_boolean(self, name, value):
        return self.dll.fmi2SetBoolean(self.c, (ctypes.c_uint * 1)(self.vr[name]), 1,
                                       (ctypes.c_int * 1)(value))

    def get_real(self, names):
        return self.fmu.getReal([self.vr[n] for n in names])

    def do_step(self, t, h):
        return self.dll.fmi2DoStep(self.c, t, h, 1)

    def restore(self, blob: bytes):
        """fmi2DeSerializeFMUstate then fmi2SetFMUstate; the two statuses."""
        state = ctypes.c_void_p()
        buffer = ctypes.create_string_buffer(blob, len(blob))
        first = self.dll.fmi2DeSerializeFMUstate(self.c, buffer, len(blob), ctypes.byref(state))
        second = self.dll.fmi2SetFMUstate(self.c, state) if first == OK else None
        return first, second

    def own_state(self) -> dict:
        state = self.fmu.getFMUstate()
        data = json.loads(bytes(self.fmu.serializeFMUstate(state)).decode())
        self.fmu.freeFMUstate(state)
        return data

    def free(self):
        self.fmu.freeInstance()


def _edited_state(change):
    def action(fmu):
        state = fmu.own_state()
        change(state)
        return fmu.restore(json.dumps(state).encode())[1]
    return action


def _pop(key):
    return lambda state: state.pop(key)


def _put(key, value):
    return lambda state: state.__setitem__(key, value)


#: (id, FMU, state before, action(fmu) -> status, expected status, message fragment)
FMI_CASES = [
    ("plant-fixed-parameter-after-init", "WAcrobotPlant", "initialized",
     lambda f: f.set_real("m2", 5.0), FATAL, "m2 is a fixed parameter"),
    ("plant-max-substep-after-init", "WAcrobotPlant", "initialized",
     lambda f: f.set_real("max_substep", 1e-4), FATAL, "max_substep is a fixed parameter"),
    ("plant-boolean-parameter-after-init", "WAcrobotPlant", "initialized",
     lambda f: f.set_boolean("wheel_reaction", 1), FATAL, "wheel_reaction is a fixed parameter"),
    ("plant-set-output", "WAcrobotPlant", "initialized",
     lambda f: f.set_real("theta1", 1.0), FATAL, "theta1 has causality output"),
    ("plant-set-output-before-init", "WAcrobotPlant", "instantiated",
     lambda f: f.set_real("energy", 1.0), FATAL, "energy has causality output"),
    ("plant-set-input-after-terminate", "WAcrobotPlant", "terminated",
     lambda f: f.set_real("tau1", 1.0), FATAL, "after fmi2Terminate"),
    ("plant-step-after-terminate", "WAcrobotPlant", "terminated",
     lambda f: f.do_step(0.0, 1e-3), DISCARD, "doStep called after fmi2Terminate"),
    ("plant-step-before-init", "WAcrobotPlant", "instantiated",
     lambda f: f.do_step(0.0, 1e-3), DISCARD, "before exitInitializationMode"),
    ("plant-huge-step", "WAcrobotPlant", "initialized",
     lambda f: f.do_step(0.0, 1e300), DISCARD, "substeps"),
    ("plant-step-of-101-s", "WAcrobotPlant", "initialized",
     lambda f: f.do_step(0.0, 101.0), DISCARD, "the limit is 100000 per step"),
    ("plant-infinite-step", "WAcrobotPlant", "initialized",
     lambda f: f.do_step(0.0, math.inf), DISCARD, "must be positive"),
    ("plant-state-random-bytes", "WAcrobotPlant", "initialized",
     lambda f: f.restore(b"\x00\xff not json")[1], FATAL, "not a serialised FMU state"),
    ("plant-state-foreign-dict", "WAcrobotPlant", "initialized",
     lambda f: f.restore(json.dumps({"theta1": 1.0}).encode())[1], FATAL,
     "not a serialised state of WAcrobotPlant"),
    ("plant-state-json-list", "WAcrobotPlant", "initialized",
     lambda f: f.restore(b"[1, 2, 3]")[1], FATAL, "not a serialised state"),
    ("plant-state-missing-key", "WAcrobotPlant", "initialized",
     _edited_state(_pop("theta2")), FATAL, "missing ['theta2']"),
    ("plant-state-unknown-key", "WAcrobotPlant", "initialized",
     _edited_state(_put("__class__", 1)), FATAL, "unknown ['__class__']"),
    ("plant-state-string-for-real", "WAcrobotPlant", "initialized",
     _edited_state(_put("theta1", "abc")), FATAL, "theta1 = 'abc' is not a valid Real"),
    ("plant-state-nan-for-real", "WAcrobotPlant", "initialized",
     _edited_state(_put("m1", math.nan)), FATAL, "m1 = nan is not a valid Real"),
    ("plant-state-bad-hidden", "WAcrobotPlant", "initialized",
     _edited_state(_put("_x", ["a"] * 6)), FATAL, "hidden state _x"),
    ("plant-state-other-fmu", "WAcrobotPlant", "initialized",
     _edited_state(_put("_wacrobot_fmu_state", "WAcrobotController")), FATAL,
     "not a serialised state of WAcrobotPlant"),
    ("controller-fixed-integer-after-init", "WAcrobotController", "initialized",
     lambda f: f.set_integer("tracked_arm", 2), FATAL, "tracked_arm is a fixed parameter"),
    ("controller-fixed-real-after-init", "WAcrobotController", "initialized",
     lambda f: f.set_real("Q1", 1.0), FATAL, "Q1 is a fixed parameter"),
    ("controller-set-output", "WAcrobotController", "initialized",
     lambda f: f.set_real("tau1", 1.0), FATAL, "tau1 has causality output"),
    ("controller-set-after-terminate", "WAcrobotController", "terminated",
     lambda f: f.set_real("x_ref", 1.0), FATAL, "after fmi2Terminate"),
    ("controller-step-after-terminate", "WAcrobotController", "terminated",
     lambda f: f.do_step(0.0, 1e-3), DISCARD, "after fmi2Terminate"),
    ("controller-overflowing-input", "WAcrobotController", "initialized",
     lambda f: (f.set_real("theta2", 1e306), f.do_step(0.0, 1e-3))[1], DISCARD,
     "non-finite outputs tau1 = inf"),
    ("controller-state-string-for-integer", "WAcrobotController", "initialized",
     _edited_state(_put("tracked_arm", "1")), FATAL, "tracked_arm = '1' is not a valid Integer"),
    ("controller-state-plant-state", "WAcrobotController", "initialized",
     _edited_state(_put("_wacrobot_fmu_state", "WAcrobotPlant")), FATAL,
     "not a serialised state of WAcrobotController"),
]


@pytest.fixture(scope="module")
def unzipped(fmu_dir, tmp_path_factory):
    from fmpy import extract
    return {name: (fmu_dir / f"{name}.fmu",
                   extract(str(fmu_dir / f"{name}.fmu"),
                           unzipdir=str(tmp_path_factory.mktemp(name))))
            for name in ("WAcrobotPlant", "WAcrobotController")}


@pytest.mark.parametrize("case", FMI_CASES, ids=[c[0] for c in FMI_CASES])
def test_fmi_misuse_returns_its_status_with_a_message(case, unzipped):
    _, fmu_name, state, action, expected, fragment = case
    fmu = Raw(*unzipped[fmu_name], state)
    try:
        status = action(fmu)
        assert status == expected, fmu.log.text()
        assert fragment in fmu.log.text(), fmu.log.text()
        if expected == DISCARD and state == "initialized":
            # A refused step keeps the instance usable: a normal step works afterwards.
            fmu.set_real("tau1" if fmu_name == "WAcrobotPlant" else "theta2", 0.0)
            assert fmu.do_step(0.0, 1e-3) == OK, fmu.log.text()
    finally:
        fmu.free()   # freeing after fmi2Fatal is safe (fmu_src.runtime.base)


def test_a_valid_state_still_restores(unzipped):
    fmu = Raw(*unzipped["WAcrobotPlant"], "initialized")
    try:
        fmu.set_real("tau2", 0.3)
        assert fmu.do_step(0.0, 0.01) == OK
        saved = json.dumps(fmu.own_state()).encode()
        before = fmu.get_real(["theta2", "omega2"])
        assert fmu.do_step(0.01, 0.01) == OK
        assert fmu.get_real(["theta2", "omega2"]) != before
        assert fmu.restore(saved) == (OK, OK)
        assert fmu.get_real(["theta2", "omega2"]) == before
    finally:
        fmu.free()


@pytest.mark.parametrize("tau1", [1e3, 1e50, 1e100, 1e150, 1e154, 1e156, 1e200, 1e300])
def test_an_ok_plant_step_always_has_finite_outputs(tau1, unzipped):
    """Held torques of any size: every OK step has finite outputs, a refused one keeps them."""
    outputs = ["theta1", "theta2", "theta3", "omega1", "omega2", "omega3", "theta3_abs", "x",
               "energy"]
    fmu = Raw(*unzipped["WAcrobotPlant"], "initialized")
    try:
        fmu.set_real("tau1", tau1)
        last = fmu.get_real(outputs)
        for k in range(20):
            status = fmu.do_step(k * 0.05, 0.05)
            now = fmu.get_real(outputs)
            if status == OK:
                assert all(map(math.isfinite, now)), now
            else:
                assert status == DISCARD and now == last
                assert "non-finite" in fmu.log.text()
                break
            last = now
    finally:
        fmu.free()


# -- commands: one clear line, the right exit code, nothing else changed on disk ---------------
SHORT = """
tracked_arm = 1
stop_time = 0.5
[arm]
start = 0.0
end = 0.2
duration = 0.4
blend = 0.1
"""
#: Fails at t = 0.5 s: a 50 ms Jacobi step is far beyond the loop's stable step.
DIVERGING = """
name = "short"
tracked_arm = 1
stop_time = 3.0
step = 0.05
coupling = "jacobi"
[arm]
start = 0.0
end = 0.3
duration = 1.0
blend = 0.3
"""


def snapshot(root):
    """Every file and folder under ``root`` -> (size, mtime_ns) (folders: None)."""
    out = {}
    for path in sorted(root.rglob("*")):
        rel = path.relative_to(root).as_posix()
        out[rel] = None if path.is_dir() else (path.stat().st_size, path.stat().st_mtime_ns)
    return out


def changed(before, after):
    return sorted(k for k in set(before) | set(after)
                  if before.get(k, "gone") != after.get(k, "gone"))


def cli(argv, capsys):
    """``wacrobot ARGV`` in this process: (exit code, stdout, stderr)."""
    from scenarios.cli import main
    try:
        code = main([str(a) for a in argv])
    except SystemExit as exc:   # argparse's usage errors
        code = exc.code
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def cli_capture(argv):
    """``wacrobot ARGV`` in this process, output captured without pytest's capsys (for
    hypothesis, which refuses function-scoped fixtures): (exit code, stdout, stderr)."""
    import contextlib
    import io

    from scenarios.cli import main
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main([str(a) for a in argv])
        except SystemExit as exc:   # argparse's usage errors
            code = exc.code
    return code, out.getvalue(), err.getvalue()


def check_refused_command(setup, expected, fragment, may_change, tmp_path, fmu_dir, capsys,
                          monkeypatch) -> str:
    """One command mistake: exit ``expected``, one stderr line holding ``fragment``, no
    traceback, nothing on disk under ``tmp_path`` changed but ``may_change``; return stderr.

    ``setup(work, fmu_dir)`` prepares the case in ``tmp_path/work`` (the working directory, so
    anything written relative to it shows up) and returns the command's arguments.
    """
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    argv = setup(work, fmu_dir)
    before = snapshot(tmp_path)
    code, out, err = cli(argv, capsys)
    assert code == expected, (out, err)
    assert fragment in err, err
    assert "Traceback" not in err + out
    assert len(err.strip().splitlines()) == 1, err
    assert changed(before, snapshot(tmp_path)) == sorted(may_change)
    return err


def _write(path, text):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8")
    return path


def _scenario(tmp, filename, text=SHORT, **keys):
    extra = "".join(f"{k} = {v}\n" for k, v in keys.items())
    return _write(tmp / filename, extra + text)


def _setup_empty_fmu_dir(tmp, fmu_dir):
    bad = tmp / "fmus"
    bad.mkdir()
    for model in ("WAcrobotPlant", "WAcrobotController"):
        (bad / f"{model}.fmu").write_bytes((fmu_dir / f"{model}.fmu").read_bytes())
    (bad / "WAcrobotPlant.fmu").write_bytes(b"")
    return bad


def _setup_swapped_fmu_dir(tmp, fmu_dir):
    bad = tmp / "fmus"
    bad.mkdir()
    (bad / "WAcrobotPlant.fmu").write_bytes((fmu_dir / "WAcrobotController.fmu").read_bytes())
    (bad / "WAcrobotController.fmu").write_bytes((fmu_dir / "WAcrobotController.fmu").read_bytes())
    return bad


def _ssp_without_plant(tmp, fmu_dir):
    import zipfile
    path = tmp / "noplant.ssp"
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("SystemStructure.ssd", "<x/>")
        for model in ("WAcrobotController", "WAcrobotReference"):
            archive.write(fmu_dir / f"{model}.fmu", f"resources/{model}.fmu")
    return path


def _truncated_ssp(tmp, fmu_dir):
    from scenarios.interop.ssp import export_ssp
    full = export_ssp("wheels", tmp / "full.ssp", fmu_dir)
    data = full.read_bytes()
    full.unlink()
    path = tmp / "truncated.ssp"
    path.write_bytes(data[: len(data) // 2])
    return path


FMUS = "{fmus}"   # replaced by the session's freshly built FMU folder
#: (id, setup(tmp, fmu_dir) -> argv, exit code, stderr fragment, paths that may change)
CLI_CASES = [
    ("name-escapes-out",
     lambda t, f: ["run", _scenario(t, "esc.toml", name='"../../escaped"'), "--out", t / "out",
                   "--fmu-dir", f], 2, "not a valid scenario name", ()),
    ("name-absolute",
     lambda t, f: ["run", _scenario(t, "abs.toml", name='"/tmp/abs"'), "--out", t / "out",
                   "--fmu-dir", f], 2, "not a valid scenario name", ()),
    ("name-from-unsafe-file-name",
     lambda t, f: ["run", _scenario(t, "my run.toml"), "--out", t / "out", "--fmu-dir", f], 2,
     "add a name key", ()),
    ("same-scenario-twice",
     lambda t, f: ["run", "wheels", "wheels", "--out", t / "out", "--fmu-dir", f], 2,
     "given twice", ()),
    ("same-name-two-files",
     lambda t, f: ["run", _scenario(t, "a.toml", name='"x"'), _scenario(t, "b.toml", name='"x"'),
                   "--out", t / "out", "--fmu-dir", f], 2, "given twice", ()),
    ("all-and-names",
     lambda t, f: ["run", "--all", "arm", "--out", t / "out", "--fmu-dir", f], 2, "not both", ()),
    ("out-under-a-file",
     lambda t, f: ["run", "wheels", "--out", _write(t / "plain", "x") / "sub", "--fmu-dir", f],
     2, "is a file", ()),
    ("out-is-a-file",
     lambda t, f: ["run", "wheels", "--out", _write(t / "plain", "x"), "--fmu-dir", f],
     2, "output folder", ()),
    ("stop-time-1e9",
     lambda t, f: ["run", _write(t / "long.toml", "tracked_arm = 1\nstop_time = 1e9\n"),
                   "--out", t / "out", "--fmu-dir", f], 2,
     "1,000,000,000,000 steps, 1,000,000,000,001 rows", ()),
    ("stop-time-1e9-even-with-override",
     lambda t, f: ["run", _write(t / "long.toml", "tracked_arm = 1\nstop_time = 1e9\n"),
                   "--allow-large-run", "--out", t / "out", "--fmu-dir", f], 2,
     "cannot run it", ()),
    ("step-1e-7",
     lambda t, f: ["run", "wheels", "--step", "1e-7", "--out", t / "out", "--fmu-dir", f], 2,
     "--allow-large-run", ()),
    ("start-time-1e15",
     lambda t, f: ["run", _write(t / "late.toml", "tracked_arm = 1\nstart_time = 1e15\n"
                                 "stop_time = 1.000000000000012e15\n"), "--out", t / "out",
                   "--fmu-dir", f], 2, "lost in rounding", ()),
    ("first-arm-beyond-horizontal",
     lambda t, f: ["run", _write(t / "arm2.toml",
                                 "tracked_arm = 1\n[arm]\nstart = 0.0\nend = 2.0\n"),
                   "--out", t / "out", "--fmu-dir", f], 2, "feasible range is |theta2| <= 1.5708",
     ()),
    ("first-arm-1.6",
     lambda t, f: ["run", _write(t / "arm3.toml",
                                 "tracked_arm = 1\n[arm]\nstart = 1.6\nend = 0.0\n"),
                   "--out", t / "out", "--fmu-dir", f], 2, "arm.start", ()),
    ("second-arm-beyond-limit",
     lambda t, f: ["run", _write(t / "arm4.toml",
                                 "tracked_arm = 2\n[arm]\nstart = 0.0\nend = -3.0\n"),
                   "--out", t / "out", "--fmu-dir", f], 2, "|theta3_abs| <= 0.921", ()),
    ("scenario-random-bytes",
     lambda t, f: ["run", _bytes(t / "rand.toml", bytes(range(256)) * 3), "--out", t / "out",
                   "--fmu-dir", f], 2, "not a UTF-8 text file", ()),
    ("scenario-utf16",
     lambda t, f: ["run", _bytes(t / "u16.toml", "tracked_arm = 1\n".encode("utf-16")), "--out",
                   t / "out", "--fmu-dir", f], 2, "not a UTF-8 text file", ()),
    ("empty-plant-fmu",
     lambda t, f: ["run", "wheels", "--out", t / "out", "--fmu-dir", _setup_empty_fmu_dir(t, f)],
     2, "WAcrobotPlant.fmu: the file is empty", ()),
    ("controller-fmu-as-plant",
     lambda t, f: ["run", "wheels", "--out", t / "out", "--fmu-dir", _setup_swapped_fmu_dir(t, f)],
     2, "contains the model 'WAcrobotController', expected 'WAcrobotPlant'", ()),
    ("export-ssp-to-a-folder",
     lambda t, f: ["export-ssp", "wheels", "-o", t, "--fmu-dir", f], 2, "is a folder", ()),
    ("export-ssp-under-a-file",
     lambda t, f: ["export-ssp", "wheels", "-o", _write(t / "plain", "x") / "a.ssp",
                   "--fmu-dir", f], 2, "is a file", ()),
    ("cosim-check-random-ssp",
     lambda t, f: ["cosim-check", "wheels", "--ssp", _bytes(t / "r.ssp", bytes(range(256)))],
     2, "not an SSP archive", ()),
    ("cosim-check-truncated-ssp",
     lambda t, f: ["cosim-check", "wheels", "--ssp", _truncated_ssp(t, f)], 2, "SSP", ()),
    ("cosim-check-ssp-without-plant",
     lambda t, f: ["cosim-check", "wheels", "--ssp", _ssp_without_plant(t, f)], 2,
     "lacks resources/WAcrobotPlant.fmu", ()),
    ("verify-plant-on-controller",
     lambda t, f: ["verify-plant", f / "WAcrobotController.fmu"], 2,
     "not a WAcrobot plant FMU", ()),
    ("verify-plant-empty-file",
     lambda t, f: ["verify-plant", _bytes(t / "e.fmu", b"")], 2, "not a readable FMU", ()),
    ("stability-random-bytes",
     lambda t, f: ["stability", _bytes(t / "rand.toml", b"\xff\xfe\x00")], 2, "not a UTF-8", ()),
]


def _bytes(path, data):
    path.write_bytes(data)
    return path


@pytest.mark.parametrize("case", CLI_CASES, ids=[c[0] for c in CLI_CASES])
def test_command_mistake_is_one_line_with_exit_code(case, tmp_path, fmu_dir, capsys,
                                                    monkeypatch):
    name, setup, expected, fragment, may_change = case
    check_refused_command(setup, expected, fragment, may_change, tmp_path, fmu_dir, capsys,
                          monkeypatch)
    assert not (tmp_path.parent / "escaped").exists()


# -- what is on disk after ok / failed / interrupted -------------------------------------------
def _csv_rows(path):
    with open(path, encoding="ascii") as f:
        return sum(1 for _ in f) - 1   # minus the header


def _run_args(scenario, out, fmu_dir, *extra):
    return ["run", scenario, "--out", out, "--fmu-dir", fmu_dir, "--quiet", "--no-animation",
            *extra]


def test_a_rerun_replaces_the_scenario_folder_whole(tmp_path, fmu_dir, capsys):
    out = tmp_path / "out"
    good = _scenario(tmp_path, "good.toml", name='"short"')
    code, _, err = cli(_run_args(good, out, fmu_dir), capsys)
    assert code == 0, err
    folder = out / "short"
    first = json.loads((folder / "metrics.json").read_text())
    assert first["status"] == "ok" and first["rows"] == 501 == _csv_rows(folder / "result.csv")
    assert (folder / "responses.png").is_file()

    # A re-run that fails before anything runs (a broken FMU) changes nothing at all.
    broken = _setup_empty_fmu_dir(tmp_path, fmu_dir)
    before = snapshot(out)
    code, _, err = cli(_run_args(good, out, broken), capsys)
    assert code == 2 and "the file is empty" in err
    assert changed(before, snapshot(out)) == []

    # A re-run that fails mid-run replaces the folder: its own verdict, its own rows, and no
    # figure of the earlier run.
    diverging = _write(tmp_path / "diverging.toml", DIVERGING)
    code, _, err = cli(_run_args(diverging, out, fmu_dir, "--no-figures"), capsys)
    assert code == 1 and "FAILED short" in err
    second = json.loads((folder / "metrics.json").read_text())
    assert second["status"] == "failed" and "non-finite" in second["message"]
    # The file keeps every row before the refused step, no more: a run stopped at t_stop
    # (0.05 s steps from t = 0) keeps rows t = 0 .. t_stop - 0.05. Where it diverges is chaotic
    # (it moved by one step when the plant's rounding changed at 1e-16), so it is read, not pinned.
    t_stop = float(re.search(r"run stopped at t = ([0-9.]+) s", second["message"]).group(1))
    rows = round(t_stop / 0.05)
    assert 5 <= rows < 61
    assert second["rows"] == _csv_rows(folder / "result.csv") == rows
    assert sorted(p.name for p in folder.iterdir()) == [".wacrobot-folder", "metrics.json",
                                                        "result.csv", "run.log"]
    assert sorted(p.name for p in out.iterdir()) == [".wacrobot-folder", ".wacrobot.lock",
                                                     "index.html", "short", "summary.json",
                                                     "summary.md"]
    from fmpy.util import read_csv
    recorded = read_csv(str(folder / "result.csv"))
    assert len(recorded) == rows and recorded["time"][-1] == pytest.approx(t_stop - 0.05)


def test_a_second_run_into_a_folder_in_use_is_refused(tmp_path, fmu_dir, capsys):
    from scenarios.run_output import OutputLock

    out = tmp_path / "out"
    out.mkdir()
    scenario = _scenario(tmp_path, "s.toml")
    with OutputLock(out):
        before = snapshot(tmp_path)
        code, _, err = cli(_run_args(scenario, out, fmu_dir), capsys)
        assert code == 2 and "in use by another wacrobot run" in err
        assert changed(before, snapshot(tmp_path)) == []


def test_ctrl_c_marks_the_scenario_interrupted_and_stops(tmp_path, fmu_dir, capsys, ctrl_c):
    """A real SIGINT in the middle of a run: exit 130, the rows it had, no later scenario."""
    import threading
    import time

    out = tmp_path / "out"
    sent = threading.Event()

    def interrupt_when_running():
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            staged = list(out.glob(".wheels.partial-*/result.csv"))
            if staged and staged[0].stat().st_size > 50_000:   # a few blocks of rows
                ctrl_c()
                sent.set()
                return
            time.sleep(0.01)

    watcher = threading.Thread(target=interrupt_when_running, daemon=True)
    watcher.start()
    code, _, err = cli(["run", "wheels", "arm", "--out", out, "--fmu-dir", fmu_dir, "--quiet",
                        "--no-figures", "--no-animation"], capsys)
    watcher.join(5)
    assert sent.is_set()
    assert code == 130, err
    metrics = json.loads((out / "wheels" / "metrics.json").read_text())
    assert metrics["status"] == "interrupted"
    assert 1 < metrics["rows"] == _csv_rows(out / "wheels" / "result.csv") < 12001
    assert not (out / "arm").exists()                   # the next scenario never started
    log = (out / "wheels" / "run.log").read_text()
    assert "fatal" not in log.lower()
    assert "interrupted" in err and "Traceback" not in err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"] is True


# -- the known stable step belongs to what a scenario is, not to its name ----------------------
def test_known_stable_step_follows_the_content_not_the_name(tmp_path):
    import tomllib
    from importlib import resources

    from scenarios.runner import known_step_limit
    from scenarios.spec import load_scenario
    from scenarios.stability import KNOWN_STABLE_STEP

    text = resources.files("scenarios").joinpath("wheels.toml").read_text(encoding="utf-8")
    assert "name" not in tomllib.loads(text)
    renamed = load_scenario(_write(tmp_path / "my-copy.toml", text))
    assert renamed.name == "my-copy"
    for coupling, table in KNOWN_STABLE_STEP.items():
        assert known_step_limit(renamed, coupling) == table["wheels"]
    # A user's own wheels.toml with another trajectory inherits nothing.
    other = load_scenario(_write(tmp_path / "own" / "wheels.toml",
                                 text.replace("end = 1.5", "end = 0.7")))
    assert other.name == "wheels" and other.wheel.end == 0.7
    assert all(known_step_limit(other, c) is None for c in KNOWN_STABLE_STEP)


def test_stability_of_an_unstable_loop_says_so():
    import numpy as np

    from scenarios.stability import linear_step_limit

    a, b = np.array([[1.0]]), np.array([[1.0]])
    with pytest.raises(ValueError, match="unstable at every communication step.*real part 1 1/s"):
        linear_step_limit(a, b, np.array([[0.0]]), "gauss-seidel")
