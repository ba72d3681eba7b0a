"""Result files as users read them: time text, units, settling metrics, reference rates."""
from __future__ import annotations

import numpy as np
import pytest

from scenarios.inprocess import run_inprocess
from scenarios.results import (ERROR_COLUMNS, RESULT_COLUMNS, ResultWriter, compute_metrics,
                               error_columns, time_texts)
from scenarios.spec import load_scenario


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    """Wheels and first arm moving for 2.5 s, then 2.5 s of settling."""
    path = tmp_path_factory.mktemp("scenario") / "short.toml"
    path.write_text("tracked_arm = 1\nstop_time = 5.0\n[wheel]\nstart = 0.0\nend = 0.3\n"
                    "duration = 2.5\nblend = 0.5\n[arm]\nstart = 0.0\nend = 0.2\n"
                    "duration = 2.5\nblend = 0.5\n")
    scenario = load_scenario(str(path))
    assert scenario.trajectory_end == pytest.approx(2.5)
    return scenario, run_inprocess(scenario)


def test_time_text_is_the_step_multiple_as_written():
    assert time_texts(0.0, 0.001, 0, 4) == ["0", "0.001", "0.002", "0.003"]
    assert time_texts(0.0, 0.001, 11999, 2) == ["11.999", "12"]
    assert time_texts(0.5, 0.0025, 1, 2) == ["0.5025", "0.505"]
    assert time_texts(-0.2, 0.1, 0, 4) == ["-0.2", "-0.1", "0", "0.1"]
    # 1000 steps of 1 ms accumulated in floating point drift; the text does not
    assert float(time_texts(0.0, 0.001, 1000, 1)[0]) == 1.0


def test_csv_time_text_and_values_round_trip(short_run, tmp_path):
    from fmpy.util import read_csv

    scenario, run = short_run
    path = tmp_path / "result.csv"
    with ResultWriter(path, scenario) as writer:
        writer.write(run.data[:1234])           # two blocks, as the master writes them
        writer.write(run.data[1234:])
    lines = path.read_text().splitlines()
    assert [line.split(",")[0] for line in lines[1:5]] == ["0", "0.001", "0.002", "0.003"]
    assert lines[-1].split(",")[0] == "5"
    assert max(len(line.split(",")[0]) for line in lines[1:]) <= len("4.999")
    table = read_csv(str(path))
    # every simulated value is written exactly (17 digits); time differs by at most 1 ulp
    for i, name in enumerate(RESULT_COLUMNS[1:], start=1):
        assert np.array_equal(table[name], run.data[:, i]), name
    assert np.allclose(table["time"], run.data[:, 0], rtol=1e-15, atol=0)
    errors = error_columns(scenario, run.columns, run.data)
    assert np.array_equal(table["x_error"], errors[:, 0])


def test_metrics_name_every_column_unit(short_run, plant_fmu):
    from fmpy import read_model_description

    scenario, run = short_run
    m = compute_metrics(scenario, run.columns, run.data, run.wall_time)
    units = m["column_units"]
    assert list(units) == list(RESULT_COLUMNS) + list(ERROR_COLUMNS)
    # independent source: the plant FMU's model description
    md = read_model_description(str(plant_fmu))
    declared = {v.name: (v.declaredType.unit if v.declaredType is not None else v.unit)
                for v in md.modelVariables}
    for name in ("x", "theta1", "theta2", "theta3", "omega1", "omega2", "omega3",
                 "theta3_abs", "energy", "tau1", "tau2"):
        assert units[name] == declared[name].replace("N·m", "N.m"), name
    assert units["time"] == "s" and units["x_error"] == "m" and units["v_error"] == "m/s"


def test_settling_excludes_the_end_instant(short_run):
    scenario, run = short_run
    data = run.data.copy()
    t = data[:, 0]
    end = scenario.trajectory_end
    i_end = int(np.argmin(np.abs(t - end)))
    x = run.columns.index("x")
    data[i_end, x] += 50.0              # a spike exactly at the end instant
    m = compute_metrics(scenario, run.columns, data, run.wall_time)["tracking_error"]["x"]
    e = np.abs(error_columns(scenario, run.columns, data)[:, 0])
    assert m["max"] == pytest.approx(e[i_end])
    assert m["max_strictly_after_end"] == pytest.approx(e[i_end + 1:].max())
    assert m["max_strictly_after_end"] < 0.01 * m["max"]
    # the spike lasts one row and the real errors are far below 2 % of it (1 m)
    assert m["settling_time_after_end"] == pytest.approx(scenario.step, abs=1e-12)


def test_settling_time_means_staying_in_the_band(short_run):
    scenario, run = short_run
    m = compute_metrics(scenario, run.columns, run.data, run.wall_time)["tracking_error"]
    t = run.column("time")
    e = np.abs(error_columns(scenario, run.columns, run.data))
    for j, name in enumerate(("x", "v", "theta2", "omega2", "theta3_abs", "omega3_abs")):
        settle, band = m[name]["settling_time_after_end"], 0.02 * e[:, j].max()
        assert 0.0 < settle < t[-1] - scenario.trajectory_end, name
        settled = t >= scenario.trajectory_end + settle - 1e-9
        assert e[settled, j].max() <= band, name
        just_before = t > scenario.trajectory_end + settle - scenario.step - 1e-9
        assert e[just_before & ~settled, j].max() > band, name


def test_velocity_panels_show_the_arm_rate_references(short_run):
    from scenarios.figures import responses_figure

    scenario, run = short_run
    fig = responses_figure(scenario, run.columns, run.data)
    t = run.column("time")
    for label, angle_ref in (("omega2", run.column("theta2_ref")),
                             ("omega3_abs", run.column("theta3_abs_ref"))):
        ax = next(a for a in fig.axes if a.get_ylabel().endswith(f"{label} [rad/s]"))
        ref = next(line for line in ax.get_lines() if line.get_label() == f"{label}_ref")
        # independent: the numerical derivative of the angle reference
        rate = np.gradient(angle_ref, t)
        inner = slice(5, -5)
        assert np.allclose(ref.get_ydata()[inner], rate[inner], atol=2e-3), label
        assert np.ptp(ref.get_ydata()) > 0.05
