"""``wacrobot export-closed-loop``: the native reference, controller and plant in one FMU (FMPy's
container). It validates, equals our master's Jacobi run, takes its parameters, runs in a plain
C host with no Python, and the container's measured traps stay guarded."""
from __future__ import annotations

import json
import shutil
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest
import test_native_c_host as native_c_host

from plant import STATE_NAMES

#: Equality with the master's Jacobi run (the issue's bound; measured ~1e-13).
TOLERANCE = 1e-9


def _simulate(fmu, **kwargs):
    from fmpy import read_model_description, simulate_fmu

    step = float(read_model_description(str(fmu)).defaultExperiment.stepSize)
    return simulate_fmu(str(fmu), output_interval=kwargs.pop("output_interval", step), **kwargs)


def _export_and_run(scenario, native_fmu_dir, folder):
    """(closed-loop FMU, its fmpy result, the master's Jacobi run) of ``scenario``."""
    from scenarios.packaging.closed_loop import export_closed_loop
    from scenarios.runner import CONTROLLER, PLANT, run_scenario_fmu

    fmu = export_closed_loop(scenario, folder / f"{scenario.name}.fmu", native_fmu_dir)
    master = run_scenario_fmu(scenario, {PLANT: native_fmu_dir / f"{PLANT}.fmu",
                                         CONTROLLER: native_fmu_dir / f"{CONTROLLER}.fmu"},
                              coupling="jacobi")
    assert master.ok, master.error
    return fmu, _simulate(fmu), master


@pytest.fixture(scope="module")
def wheels(native_fmu_dir, tmp_path_factory):
    """(scenario, closed-loop FMU, its fmpy result, the master's Jacobi run) of
    `wheels-and-arm`: every signal moves (wheels, tracked arm, calculated second arm)."""
    from scenarios.spec import load_scenario

    scenario = load_scenario("wheels-and-arm")
    return (scenario, *_export_and_run(scenario, native_fmu_dir,
                                       tmp_path_factory.mktemp("cl")))


def _max_differences(result, master):
    """Largest |closed loop - master| per recorded column, rows aligned as libcosim's samples
    (:func:`scenarios.interop.cosim_check.compare_with_master`): the container is Jacobi like
    libcosim, reading every output after the step. The plant's and reference's values are at
    t_k in both; the torques are the plant's inputs (the master's last row holds those of the
    last step); the controller's calculated references and tau2_eq in row k + 1 are those it
    computed from the inputs at t_k (the master's row k). The plan is sampled like the states."""
    from scenarios.interop.cosim_check import compare_with_master

    samples = {name: np.asarray(result[name]) for name in result.dtype.names}
    diffs = compare_with_master(samples, master.columns, master.data)
    for name in set(master.columns) - set(diffs) - {"time"}:
        diffs[name] = float(np.max(np.abs(samples[name] - master.column(name))))
    return diffs


def _error_differences(scenario, result, master):
    """Largest |closed loop - master| per tracking-error column of ``result.csv``. The master
    computes them from its rows (:func:`scenarios.results.error_columns`). The closed loop's
    wheel errors come from the errors part (direct feedthrough of the plant's and reference's
    values at t_k): rows aligned like the states. Its arm errors come from the controller with
    its calculated references: row k + 1 of the closed loop is the master's row k (as for
    theta2_ref)."""
    from scenarios.dynamic import prepare
    from scenarios.results import ERROR_COLUMNS, error_columns

    expected = error_columns(prepare(scenario)[0], master.columns, master.data)
    diffs = {}
    for j, name in enumerate(ERROR_COLUMNS):
        ours = np.asarray(result[name])
        if name in ARM_ERRORS:
            ours, theirs = ours[1:], expected[:-1, j]
        else:
            theirs = expected[:, j]
        diffs[name] = float(np.max(np.abs(ours - theirs)))
    return diffs


#: The arms' tracking errors (computed by the controller, one row late in the closed loop).
ARM_ERRORS = ("theta2_error", "omega2_error", "theta3_abs_error", "omega3_abs_error")


def test_closed_loop_fmu_validates(wheels):
    from fmpy.validation import validate_fmu

    _, fmu, _, _ = wheels
    assert validate_fmu(str(fmu)) == []


def test_closed_loop_equals_master_jacobi_in_every_signal(wheels):
    from scenarios.runner import result_columns

    scenario, _, result, master = wheels
    assert set(result_columns(scenario)) <= set(result.dtype.names)
    assert np.array_equal(result["time"], master.column("time"))
    diffs = _max_differences(result, master)
    assert set(diffs) == set(result_columns(scenario)[1:])
    assert max(diffs.values()) <= TOLERANCE, diffs
    # Not trivially equal: the wheels moved 1.6 m, the arm 0.8 rad, the torques were not zero.
    assert result["x"][-1] == pytest.approx(1.6, abs=1e-3)
    assert result["theta2"][-1] == pytest.approx(0.8, abs=1e-3)
    assert np.ptp(result["theta3_abs_ref"]) > 0.1 and np.max(np.abs(result["tau1"])) > 1e-3


def test_closed_loop_tracking_errors_equal_the_master_jacobi_error_columns(wheels):
    """Every tracking error of result.csv is an output, equal to the error column the master
    writes (measured ~1e-13): the wheel's at the same row, the arms' one row late like the
    calculated references. Not trivially zero: the wheels lag their 1.6 m move by up to ~2 cm,
    the arm its 0.8 rad move by up to ~0.03 rad."""
    from scenarios.results import ERROR_COLUMNS

    scenario, _, result, master = wheels
    assert set(ERROR_COLUMNS) <= set(result.dtype.names)
    diffs = _error_differences(scenario, result, master)
    assert max(diffs.values()) <= TOLERANCE, diffs
    assert np.ptp(result["x_error"]) > 1e-2 and np.ptp(result["v_error"]) > 1e-2
    assert np.ptp(result["theta2_error"]) > 1e-2 and np.ptp(result["omega3_abs_error"]) > 0.1
    # x_error is x - x_ref of the same row, bit for bit (both read at t_k from their parts).
    assert np.array_equal(result["x_error"], result["x"] - result["x_ref"])


def test_dynamic_mode_carries_its_plan(native_fmu_dir, tmp_path):
    """The dynamic mode's plan travels in the reference part: the closed loop starts at the
    plan's start (pre-actuation) and equals the master's Jacobi run, plan columns included."""
    from fmpy import read_model_description

    from scenarios.dynamic import PLAN_COLUMNS, prepare
    from scenarios.spec import load_scenario

    scenario = load_scenario("wheels-and-arm").with_overrides(mode="dynamic")
    fmu, result, master = _export_and_run(scenario, native_fmu_dir, tmp_path)
    start = prepare(scenario)[0].start_time
    assert start < 0 and result["time"][0] == start
    diffs = _max_differences(result, master)
    assert set(PLAN_COLUMNS) <= set(diffs)
    assert max(diffs.values()) <= TOLERANCE, diffs
    assert np.ptp(result["tau1_ff"]) > 1e-3
    errors = _error_differences(scenario, result, master)   # the plan's rates as references
    assert max(errors.values()) <= TOLERANCE, errors
    md = read_model_description(str(fmu))
    variables = {v.name: v for v in md.modelVariables}
    assert int(variables["mode"].start) == 2 and variables["mode"].variability == "constant"
    # What the plan was computed from is a constant; the plant's parameters stay tunable.
    assert variables["wheel_end"].variability == "constant"
    assert variables["plant.m1"].causality == "parameter"


def test_swing_up_carries_its_plan_and_gains(native_fmu_dir, tmp_path):
    """The swing-up plan travels with its time-varying gain columns, and they are wired to the
    controller: the closed loop equals the master's Jacobi run, gains included (without the
    gains connected the controller plays the plan open loop and the arms spin away)."""
    from scenarios.dynamic import plan_input_columns
    from scenarios.spec import load_scenario

    scenario = load_scenario("swing-up").with_overrides(stop_time=4.0)
    gains = [name for name in plan_input_columns(scenario) if name.startswith("K")]
    assert len(gains) == 12     # K (2 x 6) along the plan
    fmu, result, master = _export_and_run(scenario, native_fmu_dir, tmp_path)
    diffs = _max_differences(result, master)
    # The catch latch is computed by the controller like its calculated references: row k + 1
    # of the closed loop is the master's row k (see _max_differences).
    caught = np.asarray(result["caught"])
    assert np.array_equal(caught[1:], master.column("caught")[:-1]) and caught[-1] == 1
    del diffs["caught"]
    assert max(diffs.values()) <= TOLERANCE, {k: v for k, v in diffs.items() if v > TOLERANCE}
    errors = _error_differences(scenario, result, master)   # upright held once caught
    assert max(errors.values()) <= TOLERANCE, errors
    # It swung up: from hanging (theta2 near pi) to near upright within the 4 s.
    assert abs(result["theta2"][0]) > 2.5 and abs(result["theta2"][-1]) < 0.1


def test_interface_has_units_descriptions_and_the_scenario_values(wheels):
    from fmpy import read_model_description

    from scenarios.interop.ssp import component_start_values

    scenario, fmu, _, _ = wheels
    md = read_model_description(str(fmu))
    variables = {v.name: v for v in md.modelVariables}
    assert [v.name for v in md.modelVariables][0] == "time"
    for v in md.modelVariables:
        assert v.description, v.name
        if v.type == "Real" and v.name != "time":
            assert v.unit, v.name
    starts = component_start_values(scenario)
    for name, value in starts["reference"].items():
        assert float(variables[name].start) == pytest.approx(value, abs=0), name
    assert int(variables["tracked_arm"].start) == scenario.tracked_arm
    for n, value in zip(STATE_NAMES, scenario.initial_state):
        assert float(variables[f"{n}_start"].start) == float(value)
    assert {"plant.m1", "controller.m1", "controller.Q1", "plant.wheel_reaction"} <= set(variables)
    assert float(md.defaultExperiment.stepSize) == scenario.step
    assert float(md.defaultExperiment.stopTime) == scenario.stop_time


#: The parameter the tests set on the closed loop: the wheels go to 0.8 m instead of 1.6 m.
WHEEL_END = 0.8


@pytest.fixture(scope="module")
def wheel_end_run(wheels):
    """fmpy's run of the FMI 2.0 closed loop with wheel_end = WHEEL_END."""
    return _simulate(wheels[1], start_values={"wheel_end": WHEEL_END})


@pytest.fixture(scope="module")
def wheels_fmi3(wheels, native_fmi3_fmu_dir, tmp_path_factory):
    """The FMI 3.0 closed loop of the same scenario (FMI 3.0 native parts)."""
    from scenarios.packaging.closed_loop import export_closed_loop

    return export_closed_loop(wheels[0], tmp_path_factory.mktemp("cl3") / "fmi3.fmu",
                              native_fmi3_fmu_dir, fmi_version=3)


def test_a_parameter_set_on_the_closed_loop_takes_effect(wheel_end_run):
    """wheel_end = 0.8 m instead of 1.6 m: the wheels stop at 0.8 m (the container hands the
    parameter to the reference part, the controller tracks it)."""
    assert wheel_end_run["x_ref"][-1] == pytest.approx(WHEEL_END, abs=1e-12)
    assert wheel_end_run["x"][-1] == pytest.approx(WHEEL_END, abs=1e-3)


def test_plant_l1_set_on_the_closed_loop_reaches_the_plant_and_the_wheel_errors(wheels):
    """plant.l1 is one parameter of the closed loop mapped to the plant and to the errors part:
    x = l1 theta1 and v_error = l1 omega1 - v_ref with the value set (0.06 m, not 0.05 m)."""
    l1 = 0.06
    run = _simulate(wheels[1], start_values={"plant.l1": l1}, stop_time=2.0)
    assert np.array_equal(run["x"], l1 * run["theta1"])
    assert np.array_equal(run["v_error"], l1 * run["omega1"] - run["v_ref"])
    assert np.max(np.abs(run["v_error"] - (0.05 * run["omega1"] - run["v_ref"]))) > 1e-3


#: The plain C host of the native tests, compiled once per module.
c_host = native_c_host.host


def _host_config(fmu, folder, platform="linux64"):
    """The C host's configuration for the closed-loop ``fmu`` (its binary of ``platform``):
    wheel_end = WHEEL_END set as a start value, the states, x and tracking errors (the wheel's
    from the direct-feedthrough part) recorded at every point into
    ``folder``/trajectory.csv. Returns (config path, trajectory path, recorded names)."""
    from fmpy import extract, read_model_description

    from scenarios.packaging.platforms import PLATFORMS, binary_folder

    md = read_model_description(str(fmu))
    unzip = Path(extract(str(fmu), unzipdir=str(folder / "fmu")))
    binary = (unzip / "binaries" / binary_folder(platform, md.fmiVersion)
              / f"container_fmu{PLATFORMS[platform].suffix}")
    resources = unzip / "resources"
    if md.fmiVersion.startswith("2"):
        line = (f"fmu {native_c_host.host_path(binary, platform)} container_fmu {md.guid} "
                f"{native_c_host.host_uri(resources, platform)}")
    else:   # FMI 3.0 takes the resource folder as a path, with its trailing separator
        separator = "\\" if platform == "win64" else "/"
        line = (f"fmu3 {native_c_host.host_path(binary, platform)} container_fmu {md.guid} "
                f"{native_c_host.host_path(resources, platform)}{separator}")
    by_name = {v.name: v for v in md.modelVariables}
    names = STATE_NAMES + ("x", "x_ref", "x_error", "v_error", "theta2_error", "omega3_abs_error")
    trajectory = folder / "trajectory.csv"
    lines = [line, f"start 0 R {by_name['wheel_end'].valueReference} {WHEEL_END!r}"]
    lines += [f"record 0 {by_name[n].valueReference} {n}" for n in names]
    lines += [f"experiment {md.defaultExperiment.startTime} {md.defaultExperiment.stopTime} "
              f"{md.defaultExperiment.stepSize}",
              f"trajectory {native_c_host.host_path(trajectory, platform)}"]
    config = folder / "closed_loop.cfg"
    config.write_text("\n".join(lines) + "\n")
    return config, trajectory, names


def _check_trajectory(trajectory, names, expected):
    """Every row of the host's trajectory equals fmpy's run to TOLERANCE."""
    rows = np.loadtxt(trajectory, delimiter=",", skiprows=1)
    header = trajectory.read_text().splitlines()[0].split(",")
    assert header == ["time", *names]
    assert rows.shape == (len(expected), len(names) + 1)
    assert np.allclose(rows[:, 0], expected["time"], rtol=0, atol=1e-12)
    for j, name in enumerate(names, start=1):
        assert np.max(np.abs(rows[:, j] - expected[name])) <= TOLERANCE, name
    assert rows[-1, header.index("x")] == pytest.approx(WHEEL_END, abs=1e-3)


@pytest.mark.parametrize("fmi_version", [2, 3])
def test_c_host_runs_the_closed_loop_without_python(wheels, wheels_fmi3, wheel_end_run, c_host,
                                                     tmp_path, fmi_version):
    """The plain C host of the native tests loads the one FMU (the container, and through it the
    three native parts) with an empty environment, sets wheel_end on it, and gives fmpy's run
    at every communication point; no Python is mapped into the process."""
    fmu = wheels[1] if fmi_version == 2 else wheels_fmi3
    config, trajectory, names = _host_config(fmu, tmp_path)
    proc = subprocess.run([str(c_host), str(config)], capture_output=True, text=True,
                          timeout=120, env={})
    assert proc.returncode == 0, proc.stderr
    assert "libpython_mapped 0" in proc.stdout
    _check_trajectory(trajectory, names, wheel_end_run)


def test_libcosim_loads_and_runs_the_closed_loop(wheels):
    """libcosim (libcosimpy) takes the one FMU as its only slave and ends 2 s where fmpy's run
    is at 2 s. (Its FMI Library logs "Start attribute is required" for the `time` variable,
    which the FMI 2.0 standard forbids a start; it loads and runs regardless.)"""
    from fmpy import read_model_description
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    _, fmu, result, _ = wheels
    log_output_level(CosimLogLevel.WARNING)
    vr = {v.name: v.valueReference for v in read_model_description(str(fmu)).modelVariables}
    execution = CosimExecution.from_step_size(step_size=1_000_000)   # ns
    slave = execution.add_local_slave(local_slave=CosimLocalSlave(fmu_path=str(fmu),
                                                                   instance_name="robot"))
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    assert execution.simulate_until(target_time=2_000_000_000)
    names = STATE_NAMES + ("x", "x_ref", "theta3_abs_ref", "tau1")
    values = observer.last_real_values(slave_index=slave,
                                       variable_references=[vr[n] for n in names])
    row = int(np.flatnonzero(result["time"] == 2.0)[0])
    for name, value in zip(names, values):
        assert value == pytest.approx(result[name][row], abs=TOLERANCE), name
    assert result["x"][row] > 0.1


@pytest.mark.parametrize("fmi_version", [2, 3])
def test_windows_binaries_run_the_closed_loop_under_wine(wheels, wheels_fmi3, wheel_end_run, wine,
                                                         tmp_path, fmi_version):
    """The container's Windows DLL (from fmpy) and the parts' Windows DLLs, FMI 2.0 and 3.0,
    driven by the C host cross-compiled with mingw-w64 under Wine, give the Linux run at every
    point, tracking errors included (msvcrt's libm may differ from glibc's in the last bits;
    measured 3.1e-13). Two Wine-only needs, both outside the FMU: the
    stand-in bcryptprimitives.dll beside the host (tests/c_host/bcryptprimitives_standin.c)
    and a Windows file URI (file:///Z:/...) for the container's resources."""
    from scenarios.packaging.native import fmi_header_dir
    from scenarios.packaging.platforms import CompilerMissing, find_compiler

    try:
        compiler = find_compiler("win64")
    except CompilerMissing as exc:
        pytest.skip(str(exc))
    c_sources = Path(__file__).parent / "c_host"
    exe = tmp_path / "wacrobot_host.exe"
    subprocess.run([compiler, "-std=c99", "-O2", f"-I{fmi_header_dir()}",
                    str(c_sources / "wacrobot_host.c"), "-o", str(exe), "-static"],
                   check=True, capture_output=True, text=True)
    subprocess.run([compiler, "-shared", "-O2", str(c_sources / "bcryptprimitives_standin.c"),
                    "-o", str(tmp_path / "bcryptprimitives.dll"), "-ladvapi32"],
                   check=True, capture_output=True, text=True)
    fmu = wheels[1] if fmi_version == 2 else wheels_fmi3
    config, trajectory, names = _host_config(fmu, tmp_path, platform="win64")
    proc = wine.run(exe, native_c_host.host_path(config, "win64"), timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    _check_trajectory(trajectory, names, wheel_end_run)


def test_fmi3_variant_equals_the_fmi2_variant(wheels, wheels_fmi3, wheel_end_run):
    """The FMI 3.0 closed loop (FMI 3.0 container of the FMI 3.0 native parts) validates and
    gives the FMI 2.0 one's run bit for bit, parameters set on it included."""
    from fmpy import read_model_description
    from fmpy.validation import validate_fmu

    md = read_model_description(str(wheels_fmi3))
    assert md.fmiVersion == "3.0" and validate_fmu(str(wheels_fmi3)) == []
    assert {v.type for v in md.modelVariables} == {"Float64", "Int32", "Boolean"}
    config, _ = _container_files(wheels_fmi3)
    assert {c["fmiMajorVersion"] for c in config["components"]} == {"3"}
    run3 = _simulate(wheels_fmi3, start_values={"wheel_end": WHEEL_END})
    assert run3.dtype.names == wheel_end_run.dtype.names
    for name in run3.dtype.names:
        assert np.array_equal(run3[name], wheel_end_run[name]), name
    changed = {"tracked_arm": 2, "plant.wheel_reaction": True, "controller.schedule_points": 5}
    short2, short3 = (_simulate(f, start_values=changed, stop_time=1.0)
                      for f in (wheels[1], wheels_fmi3))
    for name in short3.dtype.names:
        assert np.array_equal(short2[name], short3[name]), name


def test_closed_loop_carries_every_binary_of_its_parts(wheels, native_fmu_dir):
    """The container's own binaries (from fmpy) and, inside each part, every binary the native
    part FMU has (its win64 DLL when mingw-w64 built one)."""
    _, fmu, _, _ = wheels
    with zipfile.ZipFile(fmu) as z:
        names = set(z.namelist())
    assert {"binaries/linux64/container_fmu.so", "binaries/win64/container_fmu.dll"} <= names
    for model in ("WAcrobotPlant", "WAcrobotController", "WAcrobotReference",
                  "WAcrobotWheelErrors"):
        with zipfile.ZipFile(native_fmu_dir / f"{model}.fmu") as part:
            binaries = [n for n in part.namelist() if n.startswith("binaries/")
                        and not n.endswith("/")]
        assert binaries and {f"resources/{model}/{n}" for n in binaries} <= names, model


# -- the container's traps (docs/importing.md, scenarios/packaging/closed_loop.py) --------------
def _container_files(fmu):
    with zipfile.ZipFile(fmu) as z:
        return json.loads(z.read("resources/container.json")), z.namelist()


def test_container_configuration_avoids_the_measured_traps(wheels, tmp_path):
    from fmpy import extract, read_model_description

    _, fmu, _, _ = wheels
    config, names = _container_files(fmu)
    # FMI 3.0 type names, also between FMI 2.0 parts ("Real" fails to instantiate).
    assert {c["variableType"] for c in config["connections"]} <= {"Float64", "Int32", "Boolean"}
    assert {v["variableType"] for v in config["variables"]} <= {"Float64", "Int32", "Boolean"}
    # parallelDoStep=True aborts the host process (fmpy 0.3.32).
    assert config["parallelDoStep"] is False
    # The container gives its variable i the value reference i + 1 (0 is time): the model
    # description must map the same name to the same part variable, or values come out of the
    # wrong part variable silently.
    md = read_model_description(str(fmu))
    assert md.modelVariables[0].name == "time" and md.modelVariables[0].valueReference == 0
    unzip = Path(extract(str(fmu), unzipdir=str(tmp_path / "u")))
    part_names = [{v.valueReference: v.name for v in read_model_description(
        str(unzip / "resources" / c["path"] / "modelDescription.xml")).modelVariables}
        for c in config["components"]]
    assert len(config["variables"]) == len(md.modelVariables) - 1
    for v in md.modelVariables[1:]:
        entry = config["variables"][v.valueReference - 1]
        for component, vr in entry["mappings"]:
            assert part_names[component][vr] == v.name.split(".")[-1], v.name
    assert "Container.zip" not in names   # fmpy archives its own empty zip; we drop it


def test_communication_step_must_be_a_whole_multiple_of_the_internal_step(wheels):
    """1.5 internal steps per communication step: the container's doStep returns an error."""
    from fmpy.fmi1 import FMICallException

    _, fmu, _, _ = wheels
    with pytest.raises(FMICallException, match="fmi2DoStep failed"):
        _simulate(fmu, output_interval=1.5e-3, stop_time=0.01)


def test_two_internal_steps_per_communication_step_give_every_other_row(wheels):
    _, fmu, result, _ = wheels
    coarse = _simulate(fmu, output_interval=2e-3, stop_time=1.0)
    assert np.allclose(coarse["theta2"], result["theta2"][:1001:2], atol=0, rtol=0)


def test_fmpy_is_the_proven_version_and_pyproject_pins_it():
    import tomllib

    import fmpy

    from scenarios.packaging.closed_loop import PROVEN_FMPY

    assert fmpy.__version__ in PROVEN_FMPY
    pyproject = Path(__file__).resolve().parents[1] / "pyproject.toml"
    deps = tomllib.loads(pyproject.read_text(encoding="utf-8"))["project"]["dependencies"]
    assert [d for d in deps if d.startswith("fmpy")] == [f"fmpy=={v}" for v in PROVEN_FMPY]


def test_an_unproven_fmpy_is_named_in_a_warning(monkeypatch, capsys):
    import fmpy

    from scenarios.packaging.closed_loop import _check_fmpy

    _check_fmpy()
    assert capsys.readouterr().err == ""
    monkeypatch.setattr(fmpy, "__version__", "0.4.0")
    _check_fmpy()
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "fmpy 0.4.0" in err[0] and "0.3.32" in err[0], err


# -- the command ----------------------------------------------------------------------------------
def test_pythonfmu_parts_are_refused_in_one_line(fmu_dir, tmp_path, capsys):
    from scenarios.cli import main

    parts = tmp_path / "pythonfmu"
    parts.mkdir()
    for model in ("WAcrobotPlant", "WAcrobotController", "WAcrobotReference"):
        shutil.copy(fmu_dir / f"{model}.fmu", parts / f"{model}.fmu")   # newer than the sources
    out = tmp_path / "out" / "loop.fmu"
    code = main(["export-closed-loop", "wheels", "--fmu-dir", str(parts), "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1 and "hosts without Python" in err[0] and "PythonFMU" in err[0], err
    assert not out.exists()


def test_export_keeps_the_other_files_of_the_output_folder(native_fmu_dir, tmp_path, capsys):
    """create_container_fmu empties its work folder: the user's folder must never be it."""
    from scenarios.cli import main

    keep = tmp_path / "notes.txt"
    keep.write_text("mine")
    code = main(["export-closed-loop", "arm", "--fmu-dir", str(native_fmu_dir), "--out",
                 str(tmp_path / "arm.fmu")])
    assert code == 0, capsys.readouterr().err
    assert keep.read_text() == "mine"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["arm.fmu", "notes.txt"]


def test_an_existing_file_is_replaced_only_if_it_is_an_earlier_closed_loop(
        native_fmu_dir, tmp_path, capsys):
    from scenarios.cli import main

    mine = tmp_path / "thesis.fmu"
    mine.write_text("years of work")
    args = ["export-closed-loop", "arm", "--fmu-dir", str(native_fmu_dir), "--out"]
    assert main(args + [str(mine)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not overwritten" in err[0], err
    assert mine.read_text() == "years of work"
    ours = tmp_path / "arm.fmu"
    assert main(args + [str(ours)]) == 0 and main(args + [str(ours)]) == 0   # replaced
    assert zipfile.is_zipfile(ours)


def test_a_step_above_the_stable_jacobi_step_warns(native_fmu_dir, tmp_path, capsys):
    """wheels: stable Jacobi steps end at 3.92 ms (docs/scenarios.md); 5 ms is exported with
    one warning line, 2 ms without."""
    from scenarios.cli import main

    args = ["export-closed-loop", "wheels", "--fmu-dir", str(native_fmu_dir), "--out"]
    assert main(args + [str(tmp_path / "fast.fmu"), "--step", "0.005"]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("warning:") and "diverge" in err[0], err
    assert main(args + [str(tmp_path / "fine.fmu"), "--step", "0.002"]) == 0
    assert capsys.readouterr().err == ""


@pytest.mark.parametrize("args, words", [
    (["--out", "{tmp}"], "is a folder"),
    (["--out", ""], "empty name"),
    (["--out", "{tmp}/plain/x.fmu"], "is a file, not a folder"),
    (["--step", "0.0007"], "step"),
    (["--fmi-version", "4"], "invalid choice"),
])
def test_bad_input_is_one_line_and_exit_2(native_fmu_dir, tmp_path, capsys, args, words):
    from scenarios.cli import main

    (tmp_path / "plain").write_text("a file where a folder is expected")
    args = [a.replace("{tmp}", str(tmp_path)) for a in args]
    try:
        code = main(["export-closed-loop", "wheels", "--fmu-dir", str(native_fmu_dir), *args])
    except SystemExit as exc:   # argparse's own usage errors
        code = exc.code
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and words in err[0], err


def test_importing_doc_closed_loop_table_is_up_to_date(wheels, fmu_dir):
    """docs/importing.md's interface table of the closed-loop FMU is generated from it."""
    from scenarios.packaging.doc_tables import CLOSED_LOOP_SCENARIO, update_doc

    scenario, fmu, _, _ = wheels
    assert scenario.name == CLOSED_LOOP_SCENARIO
    assert update_doc(fmu_dir, check=True, closed_loop=fmu) == [], \
        "stale variable tables in docs/importing.md: run `python -m scenarios.packaging.doc_tables`"


# -- the traps themselves, measured on a container built against our rules ----------------------
#: Builds a `wheels` container (native parts in sys.argv[1]) with one rule broken (sys.argv[2])
#: and runs 10 steps in fmpy; in a subprocess because a broken rule can abort the process.
_TRAP_SCRIPT = r"""
import sys, tempfile
from pathlib import Path
from fmpy import simulate_fmu
from fmpy.container_fmu.cli import create_container_fmu
from scenarios.packaging.closed_loop import container_configuration
from scenarios.spec import load_scenario

parts = {p: Path(sys.argv[1]) / f"WAcrobot{p.capitalize()}.fmu"
         for p in ("plant", "controller", "reference")}
parts["errors"] = Path(sys.argv[1]) / "WAcrobotWheelErrors.fmu"
config, _ = container_configuration(load_scenario("wheels"), parts)
if sys.argv[2] == "parallel":
    config.parallelDoStep = True
elif sys.argv[2] == "fmi2-types":
    for wire in config.connections:
        for v in wire.startConnectors + wire.endConnectors:
            v.type = "Real"
elif sys.argv[2] == "order":   # the model description lists x and theta1 the other way round
    variables = config.modelDescription.modelVariables
    i, j = [k for k, v in enumerate(variables) if v.name in ("x", "theta1")]
    variables[i], variables[j] = variables[j], variables[i]
work = Path(tempfile.mkdtemp())
create_container_fmu(config, work, work.parent / (work.name + ".fmu"))
result = simulate_fmu(str(work.parent / (work.name + ".fmu")), output_interval=1e-3,
                      stop_time=0.01, start_values={"wheel_t0": -5.0})
print("x", result["x"][-1], "theta1", result["theta1"][-1])
"""


def _broken_rule(native_fmu_dir, rule):
    import os
    import sys

    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    return subprocess.run([sys.executable, "-c", _TRAP_SCRIPT, str(native_fmu_dir), rule],
                          capture_output=True, text=True, timeout=120, env=env)


def test_trap_parallel_do_step_aborts_the_host_process(native_fmu_dir):
    proc = _broken_rule(native_fmu_dir, "parallel")
    assert proc.returncode < 0 or proc.returncode == 134, proc.stdout   # SIGABRT
    assert "panicked" in proc.stderr and "x " not in proc.stdout


def test_trap_fmi2_type_names_in_connections_fail_to_instantiate(native_fmu_dir):
    """The container reads "Real" as an unknown variant of its type enumeration (logged only
    with debug logging) and returns no instance."""
    proc = _broken_rule(native_fmu_dir, "fmi2-types")
    assert proc.returncode != 0 and "x " not in proc.stdout
    assert "Failed to instantiate" in proc.stderr, proc.stderr[-2000:]


def test_trap_variable_order_swaps_outputs_silently(native_fmu_dir):
    """Listed out of the container's order, `x` reads the plant's theta1 and vice versa, and
    nothing fails (theta1 = x / l1 with l1 = 0.05 m: "x" comes out 20 times too large).
    wheel_t0 = -5 s: the wheels are already moving in these 10 steps."""
    right, swapped = (_broken_rule(native_fmu_dir, rule) for rule in ("none", "order"))
    assert right.returncode == 0 and swapped.returncode == 0, swapped.stderr[-2000:]
    _, x, _, theta1 = right.stdout.split()
    _, x_swapped, _, theta1_swapped = swapped.stdout.split()
    assert abs(float(x)) > 1e-3 and float(theta1) == pytest.approx(float(x) / 0.05, rel=1e-12)
    assert (float(x_swapped), float(theta1_swapped)) == (float(theta1), float(x))


def test_a_killed_export_leaves_work_the_next_export_removes(native_fmu_dir, tmp_path):
    """SIGKILL of export-closed-loop mid-export left its temporary folder beside the output
    for good. Its work folder is now ``.NAME.partial-PID-N``: the next export to that output
    removes it once PID has ended (the rule of the run folders' staging), and keeps a live
    process's one."""
    import os
    import signal
    import sys
    import time

    from scenarios.packaging.closed_loop import export_closed_loop

    out = tmp_path / "killed.fmu"
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    child = subprocess.Popen(
        [sys.executable, "-m", "scenarios.cli", "export-closed-loop", "wheels", "--out",
         str(out), "--fmu-dir", str(native_fmu_dir)], env=env, cwd=tmp_path,
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    work = tmp_path / f".killed.fmu.partial-{child.pid}-1"
    deadline = time.monotonic() + 120
    while child.poll() is None and not work.is_dir() and time.monotonic() < deadline:
        time.sleep(0.01)
    assert child.poll() is None, "the export ended before it could be killed"
    os.kill(child.pid, signal.SIGKILL)
    child.wait()
    assert work.is_dir() and not out.exists()             # what a killed export leaves
    alive = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        live_work = tmp_path / f".killed.fmu.partial-{alive.pid}-1"
        live_work.mkdir()
        export_closed_loop("wheels", out, native_fmu_dir)
        assert sorted(p.name for p in tmp_path.iterdir()) == [live_work.name, "killed.fmu"]
    finally:
        alive.kill()
        alive.wait()
    export_closed_loop("wheels", out, native_fmu_dir)     # now that process has ended too
    assert sorted(p.name for p in tmp_path.iterdir()) == ["killed.fmu"]
