"""The engine steps FMI 3.0 Co-Simulation FMUs: the closed loop through the FMI 3.0 native FMUs
equals the FMI 2.0 native loop to 1e-12 in every column (the same model code behind both
shims), through ``wacrobot run``, the runner and the sweep; the version comes from the model
description; refusals are one line."""
from __future__ import annotations

import csv

import numpy as np
import pytest

from scenarios.runner import CONTROLLER, PLANT, run_scenario_fmu
from scenarios.spec import COUPLINGS, load_scenario


def _paths(folder):
    return {n: folder / f"{n}.fmu" for n in (PLANT, CONTROLLER)}


def _csv(path):
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    return rows[0], np.array(rows[1:], dtype=float)


def test_wacrobot_run_fmi3_equals_fmi2_in_every_result_column(native_fmu_dir,
                                                               native_fmi3_fmu_dir, tmp_path,
                                                               capsys):
    """The whole 12 s wheels-and-arm scenario, through the CLI."""
    from scenarios.cli import main
    common = ["run", "wheels-and-arm", "--native", "--no-figures", "--no-animation", "--quiet"]
    assert main(common + ["--fmu-dir", str(native_fmu_dir), "--out", str(tmp_path / "2")]) == 0
    assert main(common + ["--fmi-version", "3", "--fmu-dir", str(native_fmi3_fmu_dir),
                          "--out", str(tmp_path / "3")]) == 0
    capsys.readouterr()
    head2, data2 = _csv(tmp_path / "2" / "wheels-and-arm" / "result.csv")
    head3, data3 = _csv(tmp_path / "3" / "wheels-and-arm" / "result.csv")
    assert head3 == head2 and data3.shape == data2.shape == (12001, len(head2))
    for j, column in enumerate(head2):
        np.testing.assert_allclose(data3[:, j], data2[:, j], rtol=0, atol=1e-12,
                                   err_msg=column)
    assert np.max(np.abs(data2[:, head2.index("theta1")])) > 1e-2     # the loop moved


@pytest.mark.parametrize("coupling", COUPLINGS)
def test_fmi3_loop_equals_fmi2_loop_both_couplings(native_fmu_dir, native_fmi3_fmu_dir,
                                                   coupling):
    scenario = load_scenario("second-arm").with_overrides(stop_time=2.0)
    a = run_scenario_fmu(scenario, _paths(native_fmu_dir), coupling=coupling)
    b = run_scenario_fmu(scenario, _paths(native_fmi3_fmu_dir), coupling=coupling)
    assert a.ok and b.ok, (a.error, b.error)
    assert a.columns == b.columns and a.steps == b.steps == 2000
    np.testing.assert_allclose(b.data, a.data, rtol=0, atol=1e-12)


def test_fmi2_and_fmi3_fmus_mix_in_one_loop(native_fmu_dir, native_fmi3_fmu_dir):
    """An FMI 3.0 controller with an FMI 2.0 plant: each FMU gets its own version's calls."""
    scenario = load_scenario("wheels").with_overrides(stop_time=1.0)
    mixed = {PLANT: native_fmu_dir / f"{PLANT}.fmu",
             CONTROLLER: native_fmi3_fmu_dir / f"{CONTROLLER}.fmu"}
    a = run_scenario_fmu(scenario, _paths(native_fmu_dir))
    b = run_scenario_fmu(scenario, mixed)
    assert b.ok, b.error
    np.testing.assert_allclose(b.data, a.data, rtol=0, atol=1e-12)


def test_the_master_names_fmi3_calls_in_its_errors(native_fmi3_fmu_dir):
    """A refused FMI 3.0 call is reported with FMI 3.0's names and statuses."""
    from scenarios.engine.master import FMIStatusError, FMUSpec, Master
    master = Master([FMUSpec("plant", str(native_fmi3_fmu_dir / f"{PLANT}.fmu"),
                             {"m2": -1.0})], [], ["plant.tau1"], [("theta2", "plant.theta2")],
                    step_size=1e-3, stop_time=0.01)
    result = master.run(np.zeros((11, 1)))
    assert isinstance(result.error, FMIStatusError)
    assert result.error.call == "fmi3ExitInitializationMode"
    assert "fmi3Error" in str(result.error) and "m2" in str(result.error)


def test_sweep_native_engine_runs_fmi3(native_fmu_dir, native_fmi3_fmu_dir, tmp_path):
    from scenarios.sweep.driver import run_serial
    from scenarios.sweep.spec import sweep_from_dict
    from scenarios.sweep.table import read_rows
    # Three draws of the plant: the worker's FMI 3.0 instances are reset between runs, the
    # controller keeping its design (fmi3Reset, as fmi2Reset: the shared layer).
    sweep = sweep_from_dict({"scenario": "wheels", "samples": 3, "seed": 7,
                             "set": {"stop_time": 2.0, "wheel.end": 0.2, "wheel.duration": 1.5,
                                     "wheel.blend": 0.5},
                             "vary": {"plant.m3": {"distribution": "uniform", "low": 0.9,
                                                   "high": 1.1, "relative": True}}})
    rows = {}
    for version, folder in ((2, native_fmu_dir), (3, native_fmi3_fmu_dir)):
        run_serial(sweep, tmp_path / str(version), engine="native", fmu_paths=_paths(folder))
        _, rows[version] = read_rows(tmp_path / str(version) / "samples.csv")
    assert [r["status"] for r in rows[3]] == ["ok"] * 3
    for fmi3_row, fmi2_row in zip(rows[3], rows[2]):
        for metric in ("max_x_error", "max_theta2_error", "final_x_error", "peak_tau1"):
            assert float(fmi3_row[metric]) == pytest.approx(float(fmi2_row[metric]),
                                                            rel=1e-12), metric


@pytest.mark.parametrize("argv, fragment", [
    (["run", "wheels", "--fmi-version", "3"], "--native"),
    (["sweep", "mismatch", "--fmi-version", "3"], "--engine native"),
    (["cosim-check", "wheels", "--native", "--fmi-version", "3"], "FMI 3.0"),
])
def test_fmi_version_misuse_is_one_line(argv, fragment, tmp_path, capsys, monkeypatch):
    from scenarios.cli import main
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and fragment in err, err
    assert "Traceback" not in err and not list(tmp_path.iterdir())


def test_fmi2_folder_given_for_fmi3_is_refused(native_fmu_dir, tmp_path, capsys):
    from scenarios.cli import main
    assert main(["run", "wheels", "--native", "--fmi-version", "3", "--fmu-dir",
                 str(native_fmu_dir), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "FMI 2.0" in err and "--fmi-version 3" in err
    assert not (tmp_path / "out").exists()


def test_cosim_check_refuses_fmi3_fmus_given_by_folder(native_fmi3_fmu_dir, capsys):
    """libcosim (libcosimpy 0.0.6) cannot load FMI 3.0: said in one line, before running."""
    from scenarios.cli import main
    assert main(["cosim-check", "wheels", "--fmu-dir", str(native_fmi3_fmu_dir),
                 "--stop-time", "0.1"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "cannot load FMI 3.0" in err, err


@pytest.mark.parametrize("coupling", COUPLINGS)
def test_fmi3_c_loop_equals_the_python_loop_bit_for_bit(native_fmi3_fmu_dir, coupling,
                                                        monkeypatch):
    """The master's C step loop drives FMI 3.0 units with FMI 3.0's signatures: the same rows
    and log as its Python loop (WACROBOT_PYTHON_LOOP=1)."""
    from scenarios.engine import step_loop
    if not step_loop.available():
        pytest.fail("no C compiler for the master's step loop")
    scenario = load_scenario("wheels-and-arm").with_overrides(stop_time=2.0)
    runs = []
    for disabled in ("1", "0"):
        monkeypatch.setenv(step_loop.DISABLE_VARIABLE, disabled)
        runs.append(run_scenario_fmu(scenario, _paths(native_fmi3_fmu_dir), coupling=coupling))
    python, c = runs
    assert python.ok and c.ok, (python.error, c.error)
    assert np.array_equal(python.data, c.data)
    assert [str(r) for r in python.log] == [str(r) for r in c.log]
