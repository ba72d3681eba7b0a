"""Figures, the manifold plot and the robot drawing (content checks, not pixels)."""
from __future__ import annotations

import math
import re

import numpy as np
import pytest

from plant import WAcrobotParameters, parameter_C
from scenarios.animate import robot_geometry, snapshot_figure
from scenarios.figures import errors_figure, responses_figure, scenario_figures, trajectories_figure
from scenarios.inprocess import run_inprocess
from scenarios.manifold import manifold_figure, params_with_C
from scenarios.spec import load_scenario


@pytest.fixture(scope="module")
def short_run():
    scenario = load_scenario("wheels-and-arm").with_overrides(stop_time=2.0)
    return scenario, run_inprocess(scenario)


def test_params_with_C_hits_the_target():
    for c in (0.25, 0.7963, 1.0, 2.0):
        p = params_with_C(c)
        assert parameter_C(p) == pytest.approx(c, rel=1e-12)
        assert p.lc3 <= p.l3


def test_manifold_curves_satisfy_eq14_and_eq18():
    fig = manifold_figure((0.5, 1.25))
    left, right = fig.axes
    for line in left.get_lines():
        label = line.get_label()
        if not label.startswith("C ="):
            continue
        c = float(re.match(r"C = ([0-9.]+)", label).group(1))
        theta2, theta3_abs = line.get_xdata(), line.get_ydata()
        assert np.allclose(np.sin(theta3_abs), -c * np.sin(theta2), atol=1e-12)
        if c > 1.0:   # the first-arm range shrinks to arcsin(1/C)
            assert np.max(np.abs(theta2)) == pytest.approx(math.asin(1.0 / c))
    labels = [line.get_label() for line in right.get_lines()]
    assert any("Table 2" in label for label in labels)
    assert "[rad]" in left.get_xlabel() and "[rad]" in left.get_ylabel()


def test_robot_geometry_upright_and_leaning():
    p = WAcrobotParameters()
    g = robot_geometry(p, np.array([0.3]), np.array([0.0]), np.array([0.0]), np.array([0.0]))
    assert g["tip"][1][0] == pytest.approx(p.l1 + p.l2 + p.l3)
    assert g["tip"][0][0] == pytest.approx(0.3)
    g = robot_geometry(p, np.array([0.0]), np.array([0.0]), np.array([math.pi / 2]),
                       np.array([math.pi / 2]))
    # both arms horizontal towards +x
    assert g["tip"][0][0] == pytest.approx(p.l2 + p.l3)
    assert g["tip"][1][0] == pytest.approx(p.l1)


def test_figures_have_units_on_every_axis(short_run, tmp_path):
    scenario, run = short_run
    for make in (responses_figure, errors_figure, trajectories_figure):
        fig = make(scenario, run.columns, run.data)
        for ax in fig.axes:
            assert re.search(r"\[[^\]]+\]", ax.get_ylabel()), ax.get_ylabel()
    paths = scenario_figures(scenario, run.columns, run.data, tmp_path)
    assert [p.name for p in paths] == ["responses.png", "tracking_errors.png", "trajectories.png"]
    assert all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in paths)


def test_second_arm_is_plotted_absolute(short_run):
    scenario, run = short_run
    fig = responses_figure(scenario, run.columns, run.data)
    ax = next(a for a in fig.axes if "theta3_abs" in a.get_ylabel())
    line = ax.get_lines()[0]
    assert np.allclose(line.get_ydata(), run.column("theta2") + run.column("theta3"))


def test_snapshot_figure_draws_a_pose_per_second(short_run):
    scenario, run = short_run
    fig = snapshot_figure(scenario, run.columns, run.data, snapshot_every=0.5)
    ax = fig.axes[0]
    assert len(ax.patches) == 5            # wheels at t = 0, 0.5, 1, 1.5, 2 s
    assert ax.get_xlabel() == "x [m]"


def test_manifold_command_accepts_a_folder_or_a_png_path(tmp_path):
    from scenarios.cli import main

    assert main(["manifold", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "manifold.png").stat().st_size > 10_000
    assert main(["manifold", "--out", str(tmp_path / "new" / "fig2.png")]) == 0
    assert (tmp_path / "new" / "fig2.png").is_file()
    assert main(["manifold", "--out", str(tmp_path / "fig.pdf")]) == 2
