"""Hostile files and values, issue 21 classes 4 and 5: every loader checks before use.

Each row is another instance of a class the audit found (a traceback on a hostile file, a run
that passed the load check and failed later, a reference that passed without covering its
window): it must be one line on stderr with exit 2, nothing on disk changed. The checks are in
scenarios/input_files.py (size, encoding, nesting, integers), the loaders, and the reference
reader (scenarios/verification/traces.py, read_reference).
"""
from __future__ import annotations

import math
import re
import shutil
from pathlib import Path

import pytest

from tests.test_integrity import SHORT, _write, check_refused_command, cli

REFERENCE = None


def _bytes(path, data):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data)
    return path


def _run(path_of):
    return lambda t, f: ["run", path_of(t), "--out", t / "out", "--fmu-dir", f, "--quiet",
                         "--no-figures", "--no-animation"]


def _scenario(text):
    return lambda t: _write(t / "case.toml", text)


def _text_or_bytes(path, content):
    return _bytes(path, content) if isinstance(content, bytes) else _write(path, content)


def _sweep(text, scenario_bytes=None):
    def setup(t, f):
        if scenario_bytes is not None:
            _bytes(t / "named.toml", scenario_bytes)
        return ["sweep", _text_or_bytes(t / "sw.toml", text), "--engine", "inprocess", "--out",
                t / "sw", "--quiet"]
    return setup


def _case(text):
    return lambda t, f: ["make-reference", _text_or_bytes(t / "c.json", text), "-o", t / "ref"]


def _arm(end, mode, tracked_arm=1):
    return _scenario(f'tracked_arm = {tracked_arm}\nstop_time = 1.5\n[controller]\nmode = '
                     f'"{mode}"\n[arm]\nstart = 0.0\nend = {end!r}\nduration = 1.0\n'
                     'blend = 0.3\n')


def _references(edit):
    """A copy of the shipped references with ``edit(csv_lines) -> lines`` applied to one."""
    def setup(t, f):
        from scenarios.verification.cases import REFERENCE_DIR
        ref = t / "ref"
        shutil.copytree(REFERENCE_DIR, ref)
        path = ref / "constant_torques.csv"
        lines = path.read_text().splitlines()
        path.write_text("\n".join(edit(lines)) + "\n")
        return ["verify-plant", f / "WAcrobotPlant.fmu", "--reference-dir", ref, "--case",
                "constant_torques"]
    return setup


def _swap_rows(lines):
    lines[10], lines[11] = lines[11], lines[10]
    return lines


def _nan_row(lines):
    cells = lines[20].split(",")
    cells[1] = "nan"
    lines[20] = ",".join(cells)
    return lines


def _shift_time(lines):
    cells = lines[5].split(",")
    cells[0] = "0.0100001"
    lines[5] = ",".join(cells)
    return lines


DEEP_TOML = "tracked_arm = 1\nx = " + "[" * 2000 + "]" * 2000 + "\n"
LIMIT = math.pi / 2

#: (id, setup(tmp, fmu_dir) -> argv, exit code, stderr fragment)
CASES = [
    # nesting: RecursionError inside the parser
    ("scenario-nested-2000-deep", _run(_scenario(DEEP_TOML)), 2, "nested too deeply"),
    ("scenario-nested-40-tables",
     _run(_scenario("tracked_arm = 1\n" + "[" + ".".join(["a"] * 40) + "]\nb = 1\n")), 2,
     "nested more than 32 levels deep"),
    ("sweep-nested-deep", _sweep('scenario = "wheels"\nx = ' + "[" * 3000 + "]" * 3000 + "\n"),
     2, "nested too deeply"),
    ("case-nested-deep", _case('{"name": "c", "x": ' + "[" * 5000 + "]" * 5000 + "}"), 2,
     "nested too deeply"),
    # integers no float holds: OverflowError where the value was used
    ("stop-time-10-339", _run(_scenario(f"tracked_arm = 1\nstop_time = {10 ** 339}\n")), 2,
     "key 'stop_time': the integer of 340 digits is beyond the 64-bit range"),
    ("plant-parameter-10-400",
     _run(_scenario(f"tracked_arm = 1\n[plant]\nm1 = {10 ** 400}\n")), 2, "key 'plant.m1'"),
    ("controller-weight-10-30-integer",
     _run(_scenario(f"tracked_arm = 1\n[controller]\nQ1 = {10 ** 30}\n")), 2, "controller.Q1"),
    ("sweep-value-10-340",
     _sweep(f'scenario = "wheels"\n[vary]\n"plant.m1" = {{ values = [{10 ** 340}] }}\n'), 2,
     "beyond the 64-bit range"),
    ("case-integer-10-400", _case('{"name": "c", "step": 0.01, "stop_time": 1' + "0" * 400
                                  + "}"), 2, "c.json"),
    ("case-float-1e400", _case('{"name": "c", "step": 0.01, "stop_time": 1e400}'), 2,
     "beyond the range of a float"),
    ("case-nan-literal", _case('{"name": "c", "step": NaN, "stop_time": 1}'), 2,
     "NaN is not a number JSON allows"),
    # encodings
    ("sweep-latin-1", _sweep('scenario = "wheels"\ndescription = "caf\u00e9"\n'.encode(
        "latin-1")), 2, "not a UTF-8 text file (byte 38"),
    ("sweep-names-a-latin-1-scenario",
     _sweep('scenario = "named.toml"\n[vary]\n"step" = { values = [0.001] }\n',
            scenario_bytes="tracked_arm = 1\ndescription = 'caf\u00e9'\n".encode("latin-1")),
     2, "key 'scenario': named.toml: not a UTF-8 text file"),
    ("scenario-utf-16-with-bom",
     _run(lambda t: _bytes(t / "u.toml", "tracked_arm = 1\n".encode("utf-16"))), 2,
     "it is UTF-16 (byte order mark ff fe)"),
    ("case-latin-1", _case('{"name": "caf\u00e9"}'.encode("latin-1")), 2,
     "c.json: not a UTF-8 text file"),
    ("scenario-nul-bytes", _run(lambda t: _bytes(t / "n.toml", b"tracked_arm = 1\n\x00\n")), 2,
     "NUL byte"),
    # sizes that were allocations (745 GiB for stop_time = 1e9)
    ("make-reference-stop-time-1e9",
     _case('{"name": "c", "step": 0.01, "stop_time": 1e9}'), 2,
     "100,000,000,000 steps: a reference case has at most 1,000,000 steps"),
    ("make-reference-step-1e-300", _case('{"name": "c", "step": 1e-300, "stop_time": 1}'), 2,
     "1e+300 steps"),
    ("make-reference-offset-1e308",
     _case('{"name": "c", "step": 0.01, "stop_time": 1, "tau1": {"offset": 1e308}}'), 2,
     "tau1.offset = 1e+308 N.m is beyond +-1e+06 N.m"),
    ("make-reference-rate-1e300",
     _case('{"name": "c", "step": 0.01, "stop_time": 1, "initial": {"omega2_start": 1e300}}'),
     2, "initial.omega2_start"),
    # the load check and the run agree at the manifold's limit (one ulp either side)
    ("dynamic-at-the-limit", _run(_arm(LIMIT, "dynamic")), 2, "dynamic mode refused"),
    ("dynamic-one-ulp-below", _run(_arm(math.nextafter(LIMIT, 0), "dynamic")), 2,
     "dynamic mode refused"),
    ("quasi-static-one-ulp-above", _run(_arm(math.nextafter(LIMIT, 4), "quasi-static")), 2,
     "key 'arm.end': infeasible trajectory"),
    ("quasi-static-1e-12-above", _run(_arm(LIMIT + 1e-12, "quasi-static")), 2,
     "the feasible range is |theta2| <= 1.5707963267948966 rad"),
    # controller values that passed the load check and failed as fmi2Fatal
    ("controller-Q-1e308", _run(_scenario("tracked_arm = 1\n[controller]\nQ1 = 1e308\n")), 2,
     "key 'controller': LQR design failed"),
    ("controller-R-1e-300", _run(_scenario("tracked_arm = 1\n[controller]\nR1 = 1e-300\n")), 2,
     "key 'controller': LQR design failed"),
    ("design-without-gravity",
     _run(_scenario("tracked_arm = 1\n[controller]\ng = 0.0\n")), 2, "not stabilisable"),
    ("stability-without-gravity",
     lambda t, f: ["stability", _write(t / "g.toml", "tracked_arm = 1\n[controller]\ng = 0.0\n"
                                       "[plant]\ng = 0.0\n")], 2, "not stabilisable"),
    # options whose refusal named the wrong key, or that were silently ignored
    ("step-1e-300-blames-the-step",
     lambda t, f: ["run", "wheels", "--step", "1e-300", "--out", t / "out", "--fmu-dir", f], 2,
     "option --step: times near 12 s"),
    ("lead-in-the-quasi-static-mode",
     lambda t, f: ["run", "wheels", "--lead", "0.5", "--out", t / "out", "--fmu-dir", f], 2,
     "which plays no plan: add --mode dynamic"),
    # numeric options: bounded for a reason the message states, never ignored in a mode
    ("lead-beyond-double-precision",
     lambda t, f: ["run", "arm", "--mode", "dynamic", "--lead", "250", "--out", t / "out",
                   "--fmu-dir", f], 2,
     "key 'controller.lead': dynamic mode refused: lead = 250 s is longer than 36 time "
     "constants of the task's unstable zero (36 / 4.64 1/s = 7.76 s)"),
    ("lead-1e300-in-a-users-dynamic-file",
     lambda t, f: ["export-ssp", _write(t / "dyn.toml", "tracked_arm = 1\nstop_time = 6.0\n"
                                        "[arm]\nstart = 0.0\nend = 0.4\nt0 = 0.5\n"
                                        "duration = 5.0\nblend = 1.0\n"
                                        "[controller]\nmode = \"dynamic\"\n"),
                   "--lead", "1e300", "-o", t / "x.ssp", "--fmu-dir", f], 2,
     "cannot change the plan, only lengthen the run"),
    ("lead-in-the-swing-up-mode",
     lambda t, f: ["run", "swing-up", "--lead", "1.5", "--out", t / "out", "--fmu-dir", f], 2,
     "runs in mode swing-up, whose plan starts at the scenario's start (no pre-actuation)"),
    ("lead-ignored-by-export-closed-loop",
     lambda t, f: ["export-closed-loop", "second-arm", "--lead", "2.5", "--out", t / "c.fmu"],
     2, "which plays no plan: add --mode dynamic or drop --lead"),
    ("lead-ignored-by-export-ssp",
     lambda t, f: ["export-ssp", "wheels-and-arm", "--lead", "0.7", "-o", t / "w.ssp",
                   "--fmu-dir", f], 2, "which plays no plan: add --mode dynamic or drop --lead"),
    ("lead-ignored-by-cosim-check",
     lambda t, f: ["cosim-check", "wheels-arm-1rad", "--lead", "3", "--fmu-dir", f], 2,
     "which plays no plan: add --mode dynamic or drop --lead"),
    ("cosim-check-stop-time-without-a-size-bound",
     lambda t, f: ["cosim-check", "second-arm", "--stop-time", "2e5", "--fmu-dir", f], 2,
     "200,000,000 steps"),
    ("scheduler-inproc",
     lambda t, f: ["sweep", "mismatch", "--samples", "1", "--scheduler", "inproc://x",
                   "--engine", "inprocess", "--out", t / "sw", "--quiet"], 2,
     "inproc:// scheduler lives inside one process"),
    ("scheduler-unreachable",
     lambda t, f: ["sweep", "mismatch", "--samples", "1", "--scheduler", "tcp://127.0.0.1:9",
                   "--engine", "inprocess", "--out", t / "sw", "--quiet"], 2, "cannot reach"),
    # references that do not cover their window, or hold non-finite or unsorted rows (class 4)
    ("reference-cut-to-half", _references(lambda lines: lines[: len(lines) // 2]), 2,
     "constant_torques.csv: covers 800 of the 1601 communication points of the window [0, 4] s"),
    ("reference-unsorted-rows", _references(_swap_rows), 2,
     "constant_torques.csv:12: time"),
    ("reference-non-finite-row", _references(_nan_row), 2,
     "constant_torques.csv:21: non-finite"),
    ("reference-of-another-grid", _references(_shift_time), 2,
     "constant_torques.csv:6: time 0.0100001 is not the communication point 0.01"),
    ("reference-latin-1-byte", lambda t, f: _latin_reference(t, f), 2,
     "constant_torques.csv: not a UTF-8 text file"),
]



def _latin_reference(t, f):
    argv = _references(lambda lines: lines)(t, f)
    path = t / "ref" / "constant_torques.csv"
    path.write_bytes(path.read_bytes() + b"\xff\xfe\n")
    return argv


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_a_hostile_file_is_one_line_and_changes_nothing(case, tmp_path, fmu_dir, capsys,
                                                        monkeypatch):
    name, setup, expected, fragment = case
    check_refused_command(setup, expected, fragment, (), tmp_path, fmu_dir, capsys, monkeypatch)


def test_a_utf8_byte_order_mark_is_accepted(tmp_path):
    from scenarios.spec import load_scenario

    path = _bytes(tmp_path / "bom.toml", b"\xef\xbb\xbf" + SHORT.encode())
    assert load_scenario(path).stop_time == 0.5


def test_the_limit_itself_runs_in_the_quasi_static_mode(tmp_path):
    """At the manifold's limit the load check passes in the paper's mode (the run at the limit
    is tested end to end in the audit; here the load only, cheap)."""
    from scenarios.spec import load_scenario

    s = load_scenario(_arm(LIMIT, "quasi-static")(tmp_path))
    assert s.arm.end == LIMIT


def test_a_damaged_sweep_table_is_refused_on_resume(tmp_path, capsys):
    """``ff fe`` appended to samples.csv (a UnicodeDecodeError traceback): the cut-off last line
    is dropped as after a hard kill; inside the table it is a damaged line, exit 2."""
    out = tmp_path / "sw"
    argv = ["sweep", "mismatch", "--samples", "1", "--engine", "inprocess", "--out", out,
            "--quiet", "--workers", "1"]
    code, _, err = cli(argv, capsys)
    assert code in (0, 1), err
    table = out / "samples.csv"
    data = table.read_bytes()
    table.write_bytes(data + b"\xff\xfe")        # no newline: a cut-off line, dropped
    code, _, err = cli(argv + ["--resume"], capsys)
    assert code in (0, 1) and "Traceback" not in err, err
    table.write_bytes(data + b"\xff\xfe\n")      # a whole damaged line
    code, _, err = cli(argv + ["--resume"], capsys)
    assert code == 2, err
    assert "is not UTF-8 text" in err and len(err.strip().splitlines()) == 1, err


def test_an_unexpected_error_is_one_line_naming_the_command_and_input(tmp_path, capsys,
                                                                      monkeypatch):
    """Whatever still escapes a command: one line, exit 1, the input named; --debug (anywhere
    before --) adds the traceback."""
    import scenarios.stability as stability

    def broken(args):
        raise ZeroDivisionError("a bug\nover two lines")

    monkeypatch.setattr(stability, "_cli_stability", broken)
    scenario = _write(tmp_path / "s.toml", SHORT)
    code, out, err = cli(["stability", scenario], capsys)
    assert code == 1
    assert err.count("\n") == 1 and "Traceback" not in err
    assert err.startswith(f"wacrobot stability: unexpected error (input: {scenario}): "
                          "ZeroDivisionError: a bug over two lines"), err
    code, out, err = cli(["stability", scenario, "--debug"], capsys)
    assert code == 1 and "Traceback (most recent call last)" in err
    assert err.strip().splitlines()[-1].startswith("wacrobot stability: unexpected error")


# -- FMUs that crashed the host (issue 21, class 6): a fresh process per case ---------------------
def _without(source, target, drop):
    """A copy of FMU ``source`` at ``target`` without the members ``drop`` (a list)."""
    import zipfile

    with zipfile.ZipFile(source) as old, zipfile.ZipFile(target, "w") as new:
        for item in old.infolist():
            if item.filename not in drop:
                new.writestr(item, old.read(item.filename))
    return target


def _broken_fmu_dir(t, f, drop):
    folder = t / "fmus"
    folder.mkdir()
    _without(f / "WAcrobotPlant.fmu", folder / "WAcrobotPlant.fmu", drop)
    shutil.copy(f / "WAcrobotController.fmu", folder / "WAcrobotController.fmu")
    return folder


NO_SLAVE = ["resources/wacrobot_plant_fmu.py"]
NO_DYNAMICS = ["resources/plant/dynamics.py"]

CRASH_CASES = [
    ("run-plant-without-its-slave-module",
     lambda t, f: ["run", "wheels", "--out", t / "out", "--quiet", "--no-figures",
                   "--no-animation", "--fmu-dir", _broken_fmu_dir(t, f, NO_SLAVE)],
     "without its slave module resources/wacrobot_plant_fmu.py"),
    ("run-plant-without-a-bundled-module",
     lambda t, f: ["run", "wheels", "--out", t / "out", "--quiet", "--no-figures",
                   "--no-animation", "--fmu-dir", _broken_fmu_dir(t, f, NO_DYNAMICS)],
     "lacks resources/plant/dynamics.py"),
    ("verify-plant-without-its-slave-module",
     lambda t, f: ["verify-plant", _without(f / "WAcrobotPlant.fmu", t / "p.fmu", NO_SLAVE)],
     "without its slave module"),
    ("cosim-check-ssp-with-a-plant-without-its-slave-module",
     lambda t, f: ["cosim-check", "wheels", "--ssp", _ssp_of(t, f, NO_SLAVE)],
     "without its slave module"),
]


def _ssp_of(t, f, drop):
    import zipfile

    from scenarios.interop.ssp import export_ssp

    full = export_ssp("wheels", t / "full.ssp", f)
    path = t / "broken.ssp"
    with zipfile.ZipFile(full) as old, zipfile.ZipFile(path, "w") as new:
        for item in old.infolist():
            data = old.read(item.filename)
            if item.filename == "resources/WAcrobotPlant.fmu":
                (t / "in.fmu").write_bytes(data)
                data = _without(t / "in.fmu", t / "out.fmu", drop).read_bytes()
            new.writestr(item, data)
    full.unlink()
    for name in ("in.fmu", "out.fmu"):
        (t / name).unlink()
    return path


@pytest.mark.parametrize("case", CRASH_CASES, ids=[c[0] for c in CRASH_CASES])
def test_an_fmu_that_would_crash_the_host_is_refused_in_one_line(case, tmp_path, fmu_dir):
    """In a fresh process (the defect was a SIGSEGV): exit 2, one line, nothing written."""
    import os
    import subprocess
    import sys

    from tests.test_integrity import changed, snapshot

    name, setup, fragment = case
    work = tmp_path / "work"
    work.mkdir()
    argv = [str(a) for a in setup(work, fmu_dir)]
    before = snapshot(tmp_path)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    proc = subprocess.run([sys.executable, "-m", "scenarios.cli", *argv], cwd=work, env=env,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    assert fragment in proc.stderr and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert "Traceback" not in proc.stderr + proc.stdout
    assert changed(before, snapshot(tmp_path)) == []


FREED_STATE_HOST = r"""
import ctypes, sys, tempfile
from fmpy import extract
from tests.test_integrity import Raw

fmu = sys.argv[1]
unzip = extract(fmu, tempfile.mkdtemp())
host = Raw(fmu, unzip, "initialized")
state = host.fmu.getFMUstate()
host.fmu.freeFMUstate(state)
import gc; gc.collect()
status = host.dll.fmi2SetFMUstate(host.c, state)
print("status", status)
print("log", " | ".join(host.log.errors()))
host.free()
"""


@pytest.mark.parametrize("model", ["WAcrobotPlant", "WAcrobotController"])
def test_set_fmu_state_with_a_freed_state_is_refused_not_a_crash(model, tmp_path, fmu_dir):
    """fmi2SetFMUstate of a state already freed segfaulted the pythonfmu flavour (the native one
    refuses it). A fresh host process: the call returns an error status with a message (fatal:
    the only failure pythonfmu can return there) and the host ends normally."""
    import os
    import subprocess
    import sys

    script = tmp_path / "host.py"
    script.write_text(FREED_STATE_HOST)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    proc = subprocess.run([sys.executable, str(script), str(fmu_dir / f"{model}.fmu")],
                          cwd=Path(__file__).resolve().parents[1], env=env,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, (proc.returncode, proc.stderr[-2000:])
    assert "status 4" in proc.stdout, proc.stdout
    assert "the state was freed by fmi2FreeFMUstate" in proc.stdout, proc.stdout


# -- an input path that exists but is the wrong kind --------------------------------------------
# Reported as what it is, never as "no such file" (the user would hunt for a typo).
def _folder(work, name="inputs"):
    (work / name).mkdir()
    return work / name


@pytest.mark.parametrize("setup, fragment", [
    (lambda w, f: ["run", _folder(w, "a.toml"), "--no-figures"], "is a folder, not a file"),
    (lambda w, f: ["run", "/dev/null", "--no-figures"], "is not a regular file"),
    (lambda w, f: ["sweep", _folder(w)], "is a folder, not a file"),
    (lambda w, f: ["sweep", "/dev/null"], "is not a regular file"),
    (lambda w, f: ["verify-plant", _folder(w, "plant.fmu")], "is a folder, not a file"),
    (lambda w, f: ["verify-plant", f / "WAcrobotPlant.fmu", "--reference",
                   _write(w / "cases.json", "{}")], "is a file, not a folder"),
    (lambda w, f: ["cosim-check", "wheels", "--ssp", _folder(w, "x.ssp")],
     "is a folder, not a file"),
], ids=["scenario-folder", "scenario-device", "sweep-folder", "sweep-device", "fmu-folder",
        "reference-file", "ssp-folder"])
def test_an_input_of_the_wrong_kind_is_named_as_such(setup, fragment, tmp_path, fmu_dir, capsys,
                                                     monkeypatch):
    check_refused_command(setup, 2, fragment, [], tmp_path, fmu_dir, capsys, monkeypatch)


#: Damaged lines a sweep table can hold (written by hand, a disk error): (id, line, message).
DAMAGED_TABLE_LINES = [
    ("a-cell-beyond-the-csv-field-limit", "1,ok," + "x" * 200_000,
     "line 3 is not a CSV row (field larger than field limit"),
    ("a-header-size-cell-in-the-status", "1," + "o" * 131_073 + ",",
     "line 3 is not a CSV row (field larger than field limit"),
]


@pytest.mark.parametrize("case", DAMAGED_TABLE_LINES, ids=[c[0] for c in DAMAGED_TABLE_LINES])
def test_a_damaged_table_line_is_refused_strictly_and_skipped_otherwise(case, tmp_path):
    """On --resume a damaged line is bad input naming the line (it was an 'unexpected error'
    for a cell beyond csv's limit); read leniently (sorting after a run, the summary) only that
    line is skipped, never the rows after it."""
    from scenarios.sweep.table import TableError, read_rows

    _, line, message = case
    table = _write(tmp_path / "samples.csv",
                   f"sample,status,message\n0,ok,\n{line}\n2,ok,\n")
    with pytest.raises(TableError, match=re.escape(message)):
        read_rows(table, strict=True)
    _, rows = read_rows(table)
    assert [r["sample"] for r in rows] == ["0", "2"]
