"""The paper's scenarios through the two FMUs: cross-check with the in-process loop (1e-9),
the tracking bounds of issue 4, the written results, and the CLI.

Each (scenario, coupling) runs through the FMUs once per session (``fmu_runs``, in conftest.py);
every test reads from that.
"""
from __future__ import annotations

import json

import numpy as np
import pytest

from scenarios.inprocess import run_inprocess
from scenarios.results import ERROR_COLUMNS, RESULT_COLUMNS, compute_metrics
from scenarios.spec import PAPER_SCENARIOS, load_scenario

COUPLINGS = ("gauss-seidel", "jacobi")


@pytest.mark.parametrize("coupling", COUPLINGS)
@pytest.mark.parametrize("name", PAPER_SCENARIOS)
def test_fmu_run_equals_in_process_loop(fmu_runs, name, coupling):
    scenario, fmu = fmu_runs[name, coupling]
    assert fmu.ok, fmu.error
    assert fmu.columns == list(RESULT_COLUMNS)
    inproc = run_inprocess(scenario, coupling=coupling)
    assert inproc.ok
    assert fmu.data.shape == inproc.data.shape == (12001, len(RESULT_COLUMNS))
    diff = np.abs(fmu.data - inproc.data).max(axis=0)
    worst = int(np.argmax(diff))
    assert diff.max() <= 1e-9, f"{RESULT_COLUMNS[worst]} differs by {diff.max():.3g}"


def _metrics(fmu_runs, name, coupling="gauss-seidel"):
    scenario, run = fmu_runs[name, coupling]
    assert run.ok, run.error
    return scenario, compute_metrics(scenario, run.columns, run.data, run.wall_time)


@pytest.mark.parametrize("name", ["wheels", "wheels-arm-1rad", "wheels-and-arm"])
def test_wheel_tasks_track_within_the_bounds(fmu_runs, name):
    _, m = _metrics(fmu_runs, name)
    e = m["tracking_error"]
    assert e["x"]["max"] <= 0.015
    assert e["theta2"]["max"] <= 0.02


def test_arm_task_tracks_within_the_bound(fmu_runs):
    _, m = _metrics(fmu_runs, "arm")
    assert m["tracking_error"]["theta2"]["max"] <= 0.002


@pytest.mark.parametrize("name", PAPER_SCENARIOS)
def test_final_errors_after_the_trajectory_ends(fmu_runs, name):
    scenario, m = _metrics(fmu_runs, name)
    e = m["tracking_error"]
    for quantity in ("x", "theta2", "theta3_abs"):
        assert e[quantity]["final"] <= 1e-3, quantity
    # and the tracked quantities themselves (not only the controller's references) arrived
    _, run = fmu_runs[name, "gauss-seidel"]
    assert run.column("x")[-1] == pytest.approx(scenario.wheel.end, abs=1e-3)
    arm = run.column(scenario.arm_name)[-1]
    assert arm == pytest.approx(scenario.arm.end, abs=1e-3)


def test_calculated_trajectory_follows_the_manifold(fmu_runs):
    # arm task: the second arm's calculated reference is eq. 14 at theta2_ref (Table 2 values)
    _, run = fmu_runs["arm", "gauss-seidel"]
    c = (0.72 * 0.15 + 0.28 * 0.075) / (0.72 * 0.225)
    theta2_ref = run.column("theta2_ref")
    assert np.allclose(run.column("theta3_abs_ref"), np.arcsin(-c * np.sin(theta2_ref)),
                       atol=1e-12)
    tau2_eq = (0.72 * 0.15 + 0.28 * 0.075) * 9.81 * np.sin(theta2_ref)
    assert np.allclose(run.column("tau2_eq"), tau2_eq, atol=1e-12)


def test_jacobi_delays_the_torque_by_one_step(fmu_runs):
    _, gs = fmu_runs["wheels", "gauss-seidel"]
    _, jac = fmu_runs["wheels", "jacobi"]
    # the first two applied torques are both u_init = controller(y0, r(t0)) under Jacobi
    assert jac.column("tau1")[0] == jac.column("tau1")[1] == gs.column("tau1")[0]


def test_run_and_save_writes_readable_results(fmu_paths, tmp_path):
    from fmpy.util import read_csv

    from scenarios.runner import run_and_save

    path = tmp_path / "short.toml"
    path.write_text('tracked_arm = 1\nstop_time = 1.5\n[wheel]\nstart = 0.0\nend = 0.1\n'
                    'duration = 1.0\nblend = 0.3\n[arm]\nstart = 0.0\nend = 0.1\nduration = 1.0\n'
                    'blend = 0.3\n')
    scenario = load_scenario(str(path))
    metrics = run_and_save(scenario, tmp_path / "out", fmu_paths, show_progress=False)
    folder = tmp_path / "out" / "short"
    table = read_csv(folder / "result.csv")
    assert list(table.dtype.names) == list(RESULT_COLUMNS) + list(ERROR_COLUMNS)
    assert len(table) == 1501
    assert table["x"][-1] == pytest.approx(0.1, abs=1e-2)   # 0.5 s after a fast move
    assert np.allclose(table["x_error"], table["x"] - table["x_ref"])
    saved = json.loads((folder / "metrics.json").read_text())
    assert saved["status"] == "ok" and saved["rows"] == 1501
    assert saved["tracking_error"]["x"]["max"] == pytest.approx(
        metrics["tracking_error"]["x"]["max"])
    assert saved["real_time_factor"] > 0 and saved["peak_torque"]["tau2"] > 0
    for name in ("responses.png", "tracking_errors.png", "trajectories.png", "snapshots.png",
                 "animation.gif", "run.log"):
        assert (folder / name).stat().st_size > 0, name
    assert "start values of plant" in (folder / "run.log").read_text()


def test_cli_reports_an_invalid_scenario_file(tmp_path, capsys):
    from scenarios.cli import main

    path = tmp_path / "broken.toml"
    path.write_text('tracked_arm = 1\n[wheel]\nstart = 0.0\nend = 1.0\nblend = 7.0\n')
    assert main(["run", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "wheel.blend" in err and "half the duration" in err


def test_cli_runs_a_user_scenario(fmu_dir, tmp_path, capsys):
    from scenarios.cli import main

    path = tmp_path / "tiny.toml"
    path.write_text('tracked_arm = 2\nstop_time = 0.5\n[arm]\nstart = 0.0\nend = 0.05\n'
                    'duration = 0.4\nblend = 0.1\n')
    code = main(["run", str(path), "--out", str(tmp_path / "out"), "--fmu-dir", str(fmu_dir),
                 "--no-figures", "--no-animation", "--quiet", "--coupling", "jacobi"])
    assert code == 0
    saved = json.loads((tmp_path / "out" / "tiny" / "metrics.json").read_text())
    assert saved["coupling"] == "jacobi" and saved["status"] == "ok"
    assert "| tiny | ok |" in capsys.readouterr().out
