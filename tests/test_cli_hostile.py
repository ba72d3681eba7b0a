"""Hostile and careless command lines, found by an outside-in audit of every ``wacrobot`` command.

Each case is a mistake that once escaped the project's rules (a traceback, a usage block, a
fork bomb, a run that started and failed as fmi2Fatal, a file written before the refusal): it
must now be one line on stderr with exit code 2 (bad input) or 1 (a failed analysis), and
nothing on disk may change, inside the working folder or out of it. All of them are refused
before any FMU runs, so the file takes seconds.
"""
from __future__ import annotations

import pytest

# SHORT: quasi-static, 0.5 s, a small first-arm move, valid except for the key a case adds
from tests.test_integrity import SHORT, _write, check_refused_command, cli

#: The first arm to 1.4 rad in 0.1 s: the loop diverges at any step (quasi-static).
TOO_FAST = """tracked_arm = 1
stop_time = 0.3
[arm]
start = 0.0
end = 1.4
duration = 0.1
blend = 0.05
"""


def _toml(tmp, text, section="", **keys):
    """A scenario file: ``SHORT`` plus ``keys`` (in ``[section]`` if given)."""
    extra = (f"[{section}]\n" if section else "") + "".join(f"{k} = {v}\n" for k, v in keys.items())
    body = SHORT + extra if section else extra + SHORT
    return _write(tmp / "case.toml", body)


def _run(*argv):
    return lambda t, f: ["run", *[a(t) if callable(a) else a for a in argv], "--out", t / "out",
                         "--fmu-dir", f, "--quiet", "--no-figures", "--no-animation"]


def _cross_check(*argv):
    return lambda t, f: ["export-cross-check", t / "xc", "--fmu", f / "WAcrobotPlant.fmu", *argv]


def _a_file(t):
    return _write(t / "plain.txt", "not a folder")


#: (id, setup(tmp, fmu_dir) -> argv, exit code, stderr fragment)
CASES = [
    # A step longer than the run passed the whole-steps test (12 / 1e300 rounds to 0 steps) and
    # the master raised a traceback after the scenario folder had been started.
    ("step-longer-than-run", _run("wheels", "--step", "1e300"), 2, "longer than the run"),
    ("step-1e8", _run("wheels", "--step", "1e8"), 2, "longer than the run"),
    ("step-in-file-longer-than-run", lambda t, f: _run(_toml(t, "", step=5.0))(t, f), 2,
     "key 'step': 5 s is longer than the run"),
    # --jobs 1000000 started processes until the machine ran out of memory.
    ("jobs-million", _run("wheels", "--jobs", "1000000"), 2, "more than"),
    ("sweep-workers-100000",
     lambda t, f: ["sweep", "mismatch", "--samples", "1", "--workers", "100000", "--engine",
                   "inprocess", "--out", t / "sw", "--quiet"], 2, "more than"),
    # --samples 1e12 was killed by the kernel (out of memory) after writing sweep.json.
    ("sweep-samples-1e12",
     lambda t, f: ["sweep", "mismatch", "--samples", str(10 ** 12), "--workers", "1", "--engine",
                   "inprocess", "--out", t / "sw", "--quiet"], 2,
     "are more than the 1,000,000 a sweep may have"),
    # ... and named the sweep file's key 'samples' the user did not give, without the bound.
    ("sweep-samples-names-the-option-and-its-bound",
     lambda t, f: ["sweep", "mismatch", "--samples", "166667", "--workers", "1", "--engine",
                   "inprocess", "--out", t / "sw", "--quiet"], 2,
     "option --samples: 1,000,002 runs (166,667 draws x 6 grid points) are more than the "
     "1,000,000 a sweep may have: give at most 166,666 samples for the 6 grid points"),
    # A malformed scheduler address was a ValueError traceback after sweep.json was written.
    ("sweep-scheduler-no-port",
     lambda t, f: ["sweep", "mismatch", "--samples", "1", "--scheduler", "notanaddress",
                   "--engine", "inprocess", "--out", t / "sw", "--quiet"], 2,
     "not a Dask scheduler address"),
    ("sweep-scheduler-unknown-scheme",
     lambda t, f: ["sweep", "mismatch", "--samples", "1", "--scheduler", "foo://h:1",
                   "--engine", "inprocess", "--out", t / "sw", "--quiet"], 2, "unknown scheme"),
    # A grid of 2000 repeated values was echoed whole in the message.
    ("sweep-grid-repeated-2000",
     lambda t, f: ["sweep", _write(t / "rep.toml", 'scenario = "wheels"\n[vary]\n"step" = '
                                   '{ values = [' + ", ".join(["0.001"] * 2000) + "] }\n"),
                   "--engine", "inprocess", "--out", t / "sw"], 2,
     "0.001 is given 2000 times in the list of 2000 values"),
    # Grids multiply: 1200 x 1200 values are 1.44e6 runs.
    ("sweep-grid-product-too-large",
     lambda t, f: ["sweep", _write(t / "big.toml", 'scenario = "wheels"\n[vary]\n' + "".join(
         f'"controller.Q{i}" = {{ values = [' + ", ".join(str(float(v)) for v in range(1, 1201))
         + "] }\n" for i in (1, 2))), "--engine", "inprocess", "--out", t / "sw"], 2,
     "1,440,000 runs (1 draws x 1,440,000 grid points) are more than the 1,000,000"),
    # Invalid controller parameters reached the FMU: fmi2Fatal at initialisation, exit 1,
    # a multi-line traceback-like log and a results folder for a run that never was.
    ("controller-Q-negative", lambda t, f: _run(_toml(t, "", section="controller", Q1=-10.0))(t, f),
     2, "key 'controller': Q1 = -10 must be non-negative"),
    ("controller-R-zero", lambda t, f: _run(_toml(t, "", section="controller", R2=0.0))(t, f),
     2, "key 'controller': R2 = 0 must be positive"),
    ("controller-schedule-points-huge",
     lambda t, f: _run(_toml(t, "", section="controller", schedule_points=10 ** 8))(t, f), 2,
     "schedule_points = 100000000 must be an integer in 1..2001"),
    ("controller-schedule-reversed",
     lambda t, f: _run(_toml(t, "", section="controller", schedule_min=1.0,
                             schedule_max=-1.0))(t, f), 2, "schedule range [1, -1] rad"),
    ("controller-schedule-beyond-manifold",
     lambda t, f: _run(_toml(t, "", section="controller", schedule_min=-2.0,
                             schedule_max=2.0))(t, f), 2, "the feasible range of theta2"),
    ("controller-tau-limit-zero",
     lambda t, f: _run(_toml(t, "", section="controller", tau2_max=0.0))(t, f), 2,
     "tau2_max = 0.0 N.m must be positive"),
    # The key was 'plant/controller' for either table.
    ("plant-mass-negative", lambda t, f: _run(_toml(t, "", section="plant", m1=-1.0))(t, f), 2,
     "key 'plant': parameter m1 = -1.0 kg must be positive"),
    ("design-mass-zero", lambda t, f: _run(_toml(t, "", section="controller", m3=0.0))(t, f), 2,
     "key 'controller': parameter m3 = 0.0 kg must be positive"),
    # A start so fast that the plant's energy overflows: the run started and failed at t = 0.
    ("initial-rate-1e300", lambda t, f: _run(_toml(t, "", section="initial", omega1=1e300))(t, f),
     2, "key 'initial': the starting state has no finite energy (inf J)"),
    # A 100 000-element array was echoed whole: a 500 kB "line".
    ("huge-array-value",
     lambda t, f: _run(_write(t / "arr.toml", "tracked_arm = 1\nstop_time = ["
                              + ", ".join(["1.0"] * 100_000) + "]\n"))(t, f), 2,
     "must be a number, got [1.0, 1.0, 1.0, 1.0, 1.0, 1.0, ...]"),
    # --fmu-dir naming a file: "could not build the FMUs: [Errno 17] File exists", exit 1.
    ("run-fmu-dir-is-a-file", lambda t, f: ["run", "wheels", "--out", t / "out", "--fmu-dir",
                                            _a_file(t), "--quiet"], 2, "--fmu-dir"),
    ("compare-modes-fmu-dir-is-a-file",
     lambda t, f: ["compare-modes", "wheels", "--out", t / "m", "--fmu-dir", _a_file(t)], 2,
     "a file of that name"),
    ("compare-modes-controller-as-plant",
     lambda t, f: ["compare-modes", "wheels", "--out", t / "m", "--fmu-dir",
                   _swapped(t, f)], 2, "expected 'WAcrobotPlant'"),
    # --native with a folder of pythonfmu FMUs ran them, and the results said nothing.
    ("run-native-given-pythonfmu-fmus",
     lambda t, f: _run("wheels", "--native")(t, _copied(t, f)), 2,
     "made by PythonFMU 0.7.0, not a native C FMU"),
    ("sweep-fmu-dir-is-a-file",
     lambda t, f: ["sweep", "mismatch", "--samples", "1", "--workers", "1", "--fmu-dir",
                   _a_file(t), "--out", t / "sw", "--quiet"], 2, "--fmu-dir"),
    # A report path that is a folder was found out only after every case had run.
    ("verify-plant-junit-into-a-folder",
     lambda t, f: ["verify-plant", f / "WAcrobotPlant.fmu", "--junit-xml", t], 2,
     "is a folder; give the report's file name"),
    ("verify-plant-json-into-a-folder",
     lambda t, f: ["verify-plant", f / "WAcrobotPlant.fmu", "--json", t], 2, "is a folder"),
    # A negative or NaN tolerance made every signal FAIL (exit 1) instead of a usage error.
    ("cosim-tolerance-negative", lambda t, f: ["cosim-check", "wheels", "--tolerance", "-1"], 2,
     "argument --tolerance: must be a finite number >= 0"),
    ("cosim-tolerance-nan", lambda t, f: ["cosim-check", "wheels", "--tolerance", "nan"], 2,
     "argument --tolerance"),
    # manifold: C = inf was a ParameterError traceback; its other errors went to stdout.
    ("manifold-C-inf", lambda t, f: ["manifold", "--C", "inf", "--out", t / "m.png"], 2,
     "finite and positive"),
    ("manifold-C-negative", lambda t, f: ["manifold", "--C", "-1", "--out", t / "m.png"], 2,
     "finite and positive"),
    # manifold: C = 1e308 drew a vertical line for a curve (a second arm whose centre of mass
    # was 2e-309 m from the elbow).
    ("manifold-C-1e308", lambda t, f: ["manifold", "--C", "1e308", "--out", t / "m.png"], 2,
     "--C 1e+308: each C must be from 0.01746 to 57.29 (sin 1 deg to 1/sin 1 deg)"),
    ("manifold-C-1e-308", lambda t, f: ["manifold", "--C", "0.5", "1e-308", "--out",
                                        t / "m.png"], 2, "--C 1e-308: each C must be from"),
    ("manifold-C-just-above", lambda t, f: ["manifold", "--C", "57.3", "--out", t / "m.png"],
     2, "lc3 = 0.179 m / C, over 10.2 m or under 3.2 mm"),
    ("manifold-C-eleven-values",
     lambda t, f: ["manifold", "--C", *[str(c) for c in range(1, 12)], "--out", t / "m.png"], 2,
     "--C: 11 values are more than the 10 one figure tells apart (its colours)"),
    ("manifold-out-not-png", lambda t, f: ["manifold", "--out", t / "m.txt"], 2, "PNG file"),
    # argparse printed its usage block (7 lines) before the one line that matters.
    ("usage-step-not-a-number", _run("wheels", "--step", "abc"), 2,
     "argument --step: invalid float value: 'abc'"),
    ("usage-unknown-option", lambda t, f: ["run", "wheels", "--stepp", "0.001"], 2,
     "unrecognized arguments"),
    ("usage-unknown-command", lambda t, f: ["runn", "wheels"], 2, "invalid choice"),
    ("usage-jobs-negative", _run("wheels", "--jobs", "-1"), 2, "must be >= 0"),
    # A refusal named a value the user did not give (a derived step, the file's 'step' key):
    # now the option the user gave, with its bound in seconds.
    ("cosim-stop-time-1e308", lambda t, f: ["cosim-check", "wheels", "--stop-time", "1e308"], 2,
     "option --stop-time: 1e+308 s is too late for the step 0.001 s: times near it resolve only "
     "1.99584e+292 s and the step would be lost in rounding (it must be <= 8.58993e+09 s)"),
    ("cosim-stop-time-before-one-step",
     lambda t, f: ["cosim-check", "wheels", "--stop-time", "1e-300"], 2,
     "option --stop-time: 1e-300 s ends the run before its first step of 0.001 s (it must be "
     ">= 0.001 s)"),
    ("cosim-stop-time-between-steps",
     lambda t, f: ["cosim-check", "wheels", "--stop-time", "12.0005"], 2,
     "option --stop-time: 12.0005 s is not a whole number of steps of 0.001 s after start_time = "
     "0.0 s (the nearest are 12 s and 12.001 s)"),
    ("cosim-stop-time-1e7", lambda t, f: ["cosim-check", "wheels", "--stop-time", "1e7"], 2,
     "cosim-check: --stop-time 1e+07 s: scenario wheels: 10,000,000,000 steps"),
    ("cosim-stop-time-1e7-bound", lambda t, f: ["cosim-check", "wheels", "--stop-time", "1e7"],
     2, "(or give --stop-time at most 1000 s at the step 0.001 s)"),
    ("run-step-too-fine-for-the-size-limit", _run("wheels", "--step", "1e-8"), 2,
     "error: --step 1e-08 s: scenario wheels: 1,200,000,000 steps"),
    ("run-step-too-fine-bound", _run("wheels", "--step", "1e-8"), 2,
     "(or give --step at least 1.2e-05 s for the run 0..12 s)"),
    ("run-step-1e300-bound", _run("wheels", "--step", "1e300"), 2,
     "option --step: 1e+300 s is longer than the run 0.0..12.0 s (it must be <= 12 s)"),
    ("closed-loop-step-1e-300",
     lambda t, f: ["export-closed-loop", "wheels", "--step", "1e-300", "--out", t / "c.fmu"], 2,
     "option --step: times near 12 s resolve only 1.77636e-15 s: the step 1e-300 s would be "
     "lost in rounding (it must be >= 1.77636e-12 s)"),
    ("cross-check-stop-time-1e7",
     _cross_check("--stop-time", "1e7"), 2,
     "--stop-time 1e+07 s: give a time > 0 s and at most 1000 s (1,000,000 of the FMU's "
     "0.001 s steps"),
    # 1000 runner steps of 16777.216 s were accepted: at the ~0.2 s of CPU per simulated second
    # the reference took here (16.4 s in 9.3 s, 5 s in 7.0 s), weeks of integration.
    ("cross-check-stop-time-1000-runner-steps-of-4.7-h",
     _cross_check("--stop-time", "16777.216"), 2, "at most 1000 s"),
    ("cross-check-stop-time-between-runner-steps",
     _cross_check("--stop-time", "2.0005"), 2,
     "--stop-time 2.0005 s is not a whole number of the steps fmpy's cross-check runner takes "
     "for it, 0.004 s (the FMU's 0.001 s doubled until at most 1000 steps): give 2 s or 2.004 s"),
    ("cross-check-step-size-1e300",
     _cross_check("--step-size", "1e300"), 2,
     "--step-size 1e+300 s is longer than the FMU's default stop time 5 s (it must be <= 5 s)"),
    ("cross-check-step-size-1e-300",
     _cross_check("--step-size", "1e-300"), 2, "at most 1,000,000 (it must be >= 5e-06 s)"),
]


def _swapped(tmp, fmu_dir):
    bad = tmp / "fmus"
    bad.mkdir()
    data = (fmu_dir / "WAcrobotController.fmu").read_bytes()
    (bad / "WAcrobotPlant.fmu").write_bytes(data)
    (bad / "WAcrobotController.fmu").write_bytes(data)
    return bad


def _copied(tmp, fmu_dir):
    """A copy of the session's FMUs (newer than every source: nothing rebuilds over them)."""
    import shutil

    copy = tmp / "copied-fmus"
    shutil.copytree(fmu_dir, copy)
    return copy




@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_hostile_input_is_one_line_and_changes_nothing(case, tmp_path, fmu_dir, capsys,
                                                       monkeypatch):
    name, setup, expected, fragment = case
    err = check_refused_command(setup, expected, fragment, (), tmp_path, fmu_dir, capsys,
                                monkeypatch)
    assert len(err) < 600, err


def test_process_limit_follows_the_cores(monkeypatch):
    """The one rule for --jobs and --workers: at most PROCESSES_PER_CORE per usable core."""
    from scenarios import limits

    monkeypatch.setattr(limits, "usable_cores", lambda: 3)
    assert limits.check_process_count("--jobs", 12) == 12
    with pytest.raises(ValueError, match=r"--jobs 13 is more than 12 local processes \(4 per "
                                         r"core, 3 cores here\)"):
        limits.check_process_count("--jobs", 13)


def test_controller_checks_are_the_fmu_rules_without_the_design():
    """check_parameters refuses what from_parameters refuses, and accepts what it accepts."""
    from controller import TrackingController

    good = {"tracked_arm": 2, "Q1": 5.0, "schedule_points": 1, "schedule_min": 0.1,
            "schedule_max": 0.1, "tau1_max": 2.0}
    TrackingController.check_parameters(good)
    assert TrackingController.from_parameters(good).schedule.grid.tolist() == [0.1]
    for bad in ({"Q3": float("nan")}, {"R1": -1.0}, {"schedule_points": 0},
                {"tracked_arm": 3}, {"tau1_max": float("nan")},
                {"schedule_points": 1, "schedule_min": 0.0, "schedule_max": 0.5}):
        with pytest.raises(ValueError) as checked:
            TrackingController.check_parameters(bad)
        with pytest.raises(ValueError) as built:
            TrackingController.from_parameters(bad)
        assert str(checked.value) == str(built.value)


def test_stability_of_a_diverging_task_is_one_line(tmp_path, capsys, monkeypatch):
    """A task unstable even at 1 ms was a ValueError traceback from the bisection; now exit 1
    (the analysis ran and failed) with one line. The linear analysis along the path (tens of
    seconds on a busy machine, not what is tested) is replaced by a constant."""
    from scenarios import stability

    monkeypatch.setattr(stability, "path_linear_step_limit", lambda s, coupling: 0.004)
    code, out, err = cli(["stability", _write(tmp_path / "fast.toml", TOO_FAST), "--coupling",
                           "jacobi"], capsys)
    assert code == 1, (out, err)
    assert err.strip() == "error: scenario fast: fast/jacobi is not stable at h = 0.001 s"
    assert "Traceback" not in out


#: Float options whose value has no physical unit.
DIMENSIONLESS = {("manifold", "--C")}


def test_every_option_states_its_default_and_unit():
    """--help of every command: each optional option with a value says its default, each
    number its unit in brackets (a flag's default, off, needs no words)."""
    import argparse

    from scenarios.cli import build_parser

    commands = next(a for a in build_parser()._actions
                    if isinstance(a, argparse._SubParsersAction)).choices
    silent, unitless = [], []
    for command, parser in commands.items():
        for action in parser._actions:
            if not action.option_strings or action.nargs == 0:   # positionals, flags, --help
                continue
            option = action.option_strings[-1]
            if not action.required and "default" not in (action.help or ""):
                silent.append(f"{command} {option}")
            numeric = action.type is float or getattr(action.type, "__name__", "").endswith(
                "_number")
            if numeric and (command, option) not in DIMENSIONLESS and "[" not in action.help:
                unitless.append(f"{command} {option}")
    assert silent == [] and unitless == [], (silent, unitless)
    assert len(commands) >= 11


def test_compare_modes_stops_between_blocks_on_ctrl_c(tmp_path, fmu_paths):
    """Ctrl-C in compare-modes reached the FMU as a KeyboardInterrupt inside fmi2DoStep
    (fmi2Fatal, exit 1); now the flag stops the run between blocks and nothing is written."""
    from scenarios.modes import compare_modes
    from scenarios.spec import load_scenario

    class CtrlCPressed:
        requested = True

    task = load_scenario(_write(tmp_path / "task.toml", SHORT.replace("stop_time = 0.5",
                                                                       "stop_time = 2.5")))
    with pytest.raises(KeyboardInterrupt):
        compare_modes([task], fmu_paths, tmp_path / "modes", figures=False,
                      interrupt=CtrlCPressed())
    assert sorted(p.name for p in (tmp_path / "modes").iterdir()) == [".wacrobot-folder",
                                                                      ".wacrobot.lock"]


def test_a_failed_compare_modes_keeps_the_previous_comparison_whole(tmp_path, fmu_paths):
    """compare-modes wrote each figure as it went: a task failing after the first left new
    figures beside the previous summary. Now everything is staged and replaced together."""
    from scenarios.modes import compare_modes
    from scenarios.spec import load_scenario

    task = load_scenario(_write(tmp_path / "task.toml", SHORT))
    out = tmp_path / "modes"
    compare_modes([task], fmu_paths, out)
    names = sorted(p.name for p in out.iterdir())
    assert names == [".wacrobot-folder", ".wacrobot.lock", "summary.json", "summary.md",
                     "task_modes.png"]
    before = {n: (out / n).read_bytes() for n in names if n != ".wacrobot.lock"}
    too_fast = load_scenario(_write(tmp_path / "fast.toml", TOO_FAST))
    with pytest.raises(RuntimeError, match="failed"):
        compare_modes([task, too_fast], fmu_paths, out)
    assert sorted(p.name for p in out.iterdir()) == names          # no temporary file left
    assert {n: (out / n).read_bytes() for n in before} == before    # byte for byte


def test_compare_modes_refuses_a_folder_in_use(tmp_path, fmu_paths):
    from scenarios.modes import compare_modes
    from scenarios.run_output import OutputError, OutputLock
    from scenarios.spec import load_scenario

    task = load_scenario(_write(tmp_path / "task.toml", SHORT))
    (tmp_path / "modes").mkdir()
    with OutputLock(tmp_path / "modes", command="wacrobot run"):
        with pytest.raises(OutputError, match="in use by another wacrobot run"):
            compare_modes([task], fmu_paths, tmp_path / "modes", figures=False)


def test_ctrl_c_while_the_commands_load_is_one_line_and_exit_130(monkeypatch, capsys):
    import scenarios.cli as cli

    def interrupted():
        raise KeyboardInterrupt      # as when Ctrl-C lands while numpy/scipy still import

    monkeypatch.setattr(cli, "build_parser", interrupted)
    assert cli.main(["run", "wheels"]) == 130
    err = capsys.readouterr().err
    assert err == "wacrobot: interrupted\n"


def _subcommands():
    import argparse

    from scenarios.cli import build_parser

    return next(a for a in build_parser()._actions
                if isinstance(a, argparse._SubParsersAction)).choices


def test_mode_and_lead_are_one_option_pair_in_every_command():
    """--mode and --lead were written four times with four help texts ("the planner's" in
    three, "chosen from the zero dynamics" in one, the 36-time-constant bound in none): one
    helper now adds them, so every command that takes them says the same thing."""
    from scenarios.cli import LEAD_HELP, MODE_HELP

    found = {}
    for command, parser in _subcommands().items():
        options = {o: a for a in parser._actions for o in a.option_strings}
        if "--lead" in options or "--mode" in options:
            mode, lead = options["--mode"], options["--lead"]
            found[command] = (mode.help, mode.default, lead.help, lead.type, lead.metavar)
            assert set(mode.choices) <= {"quasi-static", "dynamic", "swing-up"}
            assert "dynamic" in mode.choices, command
    assert sorted(found) == ["cosim-check", "export-closed-loop", "export-ssp", "run"]
    assert set(found.values()) == {(MODE_HELP, None, LEAD_HELP.format(most=36), float,
                                    "SECONDS")}
    assert "at most 36 time constants of the task's unstable zero" in LEAD_HELP.format(most=36)


def test_one_check_of_mode_and_lead_refuses_before_anything_is_built():
    """check_mode_and_lead: --lead in a mode that ignores it, and a lead beyond 36 time
    constants of the unstable zero (36 / 4.64 1/s = 7.76 s upright), both refused by the
    check every command calls, naming controller.lead; a lead within the bound passes."""
    from scenarios.dynamic import load_with_mode_and_lead
    from scenarios.spec import ScenarioError

    with pytest.raises(ScenarioError, match=r"key 'controller.lead': --lead 2 s is the "
                                            r"pre-actuation of a planned motion, but arm runs "
                                            r"in mode quasi-static, which plays no plan"):
        load_with_mode_and_lead("arm", None, 2.0)
    with pytest.raises(ScenarioError, match=r"whose plan starts at the scenario's start"):
        load_with_mode_and_lead("arm", "swing-up", 2.0)
    with pytest.raises(ScenarioError, match=r"key 'controller.lead': dynamic mode refused: "
                                            r"lead = 7.8 s is longer than 36 time constants"):
        load_with_mode_and_lead("arm", "dynamic", 7.8)
    assert load_with_mode_and_lead("arm", "dynamic", 7.7).lead == 7.7


def test_the_latest_stop_time_a_step_resolves_is_the_one_the_message_states():
    """latest_time(h): 1000 ulps of it are still <= h, of the next float no longer (the rule of
    the check); a stop time at the bound the message shows loads, just past it is refused and
    blames --stop-time, the option the user gave, not the file's step."""
    import math

    from scenarios.spec import ScenarioError, latest_time, load_scenario

    for step in (1e-3, 0.25, 3.0, 1e-9):
        last = latest_time(step)
        assert 1000.0 * math.ulp(last) <= step < 1000.0 * math.ulp(math.nextafter(last, math.inf))
    wheels = load_scenario("wheels")
    assert wheels.with_overrides(stop_time=8.58993e9).stop_time == 8.58993e9
    with pytest.raises(ScenarioError, match=r"option --stop-time: 8.6e\+09 s is too late for the "
                                            r"step 0.001 s.*must be <= 8.58993e\+09 s"):
        wheels.with_overrides(stop_time=8.6e9, options={"stop_time": "--stop-time"})
    with pytest.raises(ScenarioError, match=r"key 'stop_time': 8.6e\+09 s is too late"):
        wheels.with_overrides(stop_time=8.6e9)       # the API's key when no option is named


def test_the_range_of_C_is_where_each_branch_spans_a_degree():
    """C_MAX: the first-arm branch exists for |theta2| <= 1 degree only; C_MIN: the second-arm
    branch for |theta3_abs| <= 1 degree (plant's existence condition, not the command's); the
    bounds the message shows are accepted, a value just outside is refused, the figure draws
    at both ends and ten values (Table 2's added) give eleven curves per panel."""
    import math

    from plant import first_arm_limit, second_arm_limit
    from scenarios.manifold import C_MAX, C_MIN, check_c_values, manifold_figure, params_with_C

    assert math.degrees(first_arm_limit(params_with_C(C_MAX))) == pytest.approx(1.0, rel=1e-9)
    assert math.degrees(second_arm_limit(params_with_C(C_MIN))) == pytest.approx(1.0, rel=1e-9)
    assert check_c_values([57.29, 0.01746, 57.29]) == [0.01746, 57.29]
    for outside in (57.3, 0.01745, 1e308, 1e-308):
        with pytest.raises(ValueError, match="each C must be from 0.01746 to 57.29"):
            check_c_values([outside])
    left, right = manifold_figure([0.01746, 57.29, *range(1, 9)]).axes
    assert len(left.lines) - 2 == len(right.lines) - 2 == 11       # minus the two axis lines
