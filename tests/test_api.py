"""The Python API (scenarios.run_scenario / load_scenario / run_sweep) against the commands.

The expectations are independent of the API: ``wacrobot run``'s own ``result.csv`` read with the
csv module, a scenario FILE holding the ``[plant]`` table an override gives, the folders on disk
before and after, fmpy's plotting and pandas taking the arrays as they are.
"""
from __future__ import annotations

import csv
import doctest
import importlib
import json
import os
from pathlib import Path

import numpy as np
import pytest

import scenarios
from scenarios.api import CACHE_ENV
from scenarios.cli import main

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")

ROOT = Path(__file__).resolve().parents[1]


def tree(folder) -> dict:
    """Relative path -> (size, mtime_ns) of every file below ``folder`` (empty if absent)."""
    folder = Path(folder)
    if not folder.exists():
        return {}
    return {str(p.relative_to(folder)): (p.stat().st_size, p.stat().st_mtime_ns)
            for p in folder.rglob("*") if p.is_file()}


def read_csv_file(path):
    """``result.csv`` parsed with the csv module: header names, float rows (no numpy/fmpy)."""
    with open(path, newline="", encoding="ascii") as f:
        rows = list(csv.reader(f))
    return rows[0], np.array([[float(v) for v in row] for row in rows[1:]])


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    """The API's FMU cache (WACROBOT_CACHE_DIR) for this module: built once, by the first
    call that needs it."""
    folder = tmp_path_factory.mktemp("api-cache")
    saved = os.environ.get(CACHE_ENV)
    os.environ[CACHE_ENV] = str(folder)
    yield folder
    if saved is None:
        os.environ.pop(CACHE_ENV, None)
    else:
        os.environ[CACHE_ENV] = saved


@pytest.fixture(scope="module")
def default_run(cache, tmp_path_factory):
    """``run_scenario("wheels", native=True)`` with nothing else given, called from an empty
    working folder; returns (result, working folder, checkout build tree before)."""
    work = tmp_path_factory.mktemp("api-work")
    before = tree(ROOT / "build")
    cwd = os.getcwd()
    os.chdir(work)
    try:
        result = scenarios.run_scenario("wheels", native=True)
    finally:
        os.chdir(cwd)
    return result, work, before


@pytest.fixture(scope="module")
def cli_run(default_run, tmp_path_factory):
    """``wacrobot run wheels --native`` (same FMUs, no drawings): its output folder."""
    out = tmp_path_factory.mktemp("cli") / "results"
    fmu_dir = scenarios.fmu_cache_dir(native=True)
    assert main(["run", "wheels", "--native", "--fmu-dir", str(fmu_dir), "--out", str(out),
                 "--no-figures", "--no-animation", "--quiet"]) == 0
    return out


def test_run_scenario_equals_the_commands_result_csv(default_run, cli_run):
    """Same columns in the same order and every value equal to the last digit the file has
    (17 significant digits round-trip a double: equal doubles)."""
    result = default_run[0]
    names, values = read_csv_file(cli_run / "wheels" / "result.csv")
    assert list(result.data.dtype.names) == names
    assert names[0] == "time" and len(result.data) == len(values) == 12001
    for i, name in enumerate(names):
        assert np.array_equal(result.data[name], values[:, i]), name
    assert result.status == "ok" and result.ok and result.message is None
    # metrics.json: the same numbers (wall times aside) and the same unit of every column.
    written = json.loads((cli_run / "wheels" / "metrics.json").read_text())
    for key in ("tracking_error", "peak_torque", "rows", "simulated_time", "column_units",
                "status", "mode", "coupling", "step"):
        assert result.metrics[key] == written[key], key
    assert result.units == written["column_units"]
    assert result.units["x"] == "m" and result.units["tau2"] == "N.m"
    # run.log: the same lines but the wall time of the third.
    log = (cli_run / "wheels" / "run.log").read_text().splitlines()
    assert len(result.log) == len(log)
    assert [line for i, line in enumerate(result.log) if i != 2] == [
        line for i, line in enumerate(log) if i != 2]


def test_nothing_is_written_without_out(default_run, cache):
    """The working folder stays empty and the checkout's build folders unchanged: the FMUs
    were built into the user cache (WACROBOT_CACHE_DIR here), and only there."""
    result, work, before = default_run
    assert list(work.iterdir()) == []
    assert tree(ROOT / "build") == before
    assert result.folder is None
    built = sorted(p.name for p in scenarios.fmu_cache_dir(native=True).iterdir()
                   if p.suffix == ".fmu")
    assert built == ["WAcrobotController.fmu", "WAcrobotPlant.fmu"]
    assert scenarios.fmu_cache_dir(native=True).is_relative_to(cache)
    assert {Path(p).parent for p in result.metrics["fmus"].values()} == {
        scenarios.fmu_cache_dir(native=True)}


def test_out_writes_what_the_command_writes(default_run, cli_run, tmp_path):
    result = scenarios.run_scenario("wheels", native=True, out=tmp_path / "api",
                                    figures=False, animation=False)
    assert result.folder == (tmp_path / "api" / "wheels").resolve()
    assert sorted(tree(tmp_path / "api")) == sorted(tree(cli_run))
    assert ((tmp_path / "api" / "wheels" / "result.csv").read_bytes()
            == (cli_run / "wheels" / "result.csv").read_bytes())
    assert np.array_equal(result.data, default_run[0].data)
    written = json.loads((tmp_path / "api" / "wheels" / "metrics.json").read_text())
    assert written["tracking_error"] == result.metrics["tracking_error"]


def test_plant_override_equals_the_plant_table_in_a_file(default_run, tmp_path):
    """``plant={"m3": 0.75}`` is the scenario whose file holds ``[plant] m3 = 0.75`` (and
    ``initial`` the ``[initial]`` table): equal results, different from the paper's plant."""
    text = (ROOT / "scenarios" / "wheels.toml").read_text()
    path = tmp_path / "wheels.toml"
    path.write_text(text + "\n[plant]\nm3 = 0.75\n\n[initial]\nomega2 = 0.05\n")
    from_file = scenarios.run_scenario(path, native=True)
    overridden = scenarios.run_scenario("wheels", native=True, plant={"m3": 0.75},
                                        initial={"omega2": 0.05})
    assert np.array_equal(overridden.data, from_file.data)
    assert overridden.data["omega2"][0] == 0.05
    assert '"m3": 0.75' in next(
        line for line in overridden.log if line.startswith("start values of plant"))
    paper = default_run[0].data
    assert not np.array_equal(overridden.data["tau2"], paper["tau2"])
    only_mass = scenarios.run_scenario("wheels", native=True, plant={"m3": 0.75})
    assert only_mass.data["omega2"][0] == 0.0
    assert np.max(np.abs(only_mass.data["tau2"] - paper["tau2"])) > 1e-6


def test_plot_result_and_pandas_take_the_data(default_run, monkeypatch):
    """``fmpy.util.plot_result`` draws the array as it is (FMPy 0.3.32 draws with plotly: the
    figure it would show is captured, its curves are the columns against ``time``), and
    ``pandas.DataFrame`` makes one column per field."""
    import pandas
    import plotly.graph_objects as go
    from fmpy.util import plot_result

    data = default_run[0].data
    shown = []
    monkeypatch.setattr(go.Figure, "show", lambda figure, *a, **k: shown.append(figure))
    plot_result(data, names=["x", "theta2", "tau1"])
    (figure,) = shown
    curves = {trace.name: trace for trace in figure.data}
    assert set(curves) == {"x", "theta2", "tau1"}
    for name, trace in curves.items():
        assert np.array_equal(np.asarray(trace.x), data["time"])
        assert np.array_equal(np.asarray(trace.y), data[name])
    # Without names FMPy takes the first 19 fields, one subplot each, more than its fixed
    # subplot spacing allows (17): plotly refuses. That is FMPy's limit, not the array's.
    with pytest.raises(ValueError, match="spacing"):
        plot_result(data)
    frame = pandas.DataFrame(data)
    assert list(frame.columns) == list(data.dtype.names)
    assert frame["x"].iloc[-1] == data["x"][-1]


@pytest.mark.parametrize("case", ["unknown scenario", "bad plant key", "out is a file",
                                  "fmu dir is a file", "too large"])
def test_bad_input_raises_the_commands_error_and_message(case, tmp_path, capsys, cache):
    """The error the command reports, with the message it prints after ``error:``."""
    from scenarios.limits import RunTooLarge
    from scenarios.run_output import OutputError
    from scenarios.spec import ScenarioError

    a_file = tmp_path / "a-file"
    a_file.write_text("x")
    native = str(scenarios.fmu_cache_dir(native=True))
    kwargs, argv, error, prefix = {
        "unknown scenario": ({}, ["no-such-scenario"], ScenarioError, "error: "),
        "bad plant key": ({"plant": {"m9": 1.0}}, None, ScenarioError, "error: "),
        "out is a file": ({"out": a_file, "fmu_dir": native},
                          ["wheels", "--out", str(a_file), "--fmu-dir", native], OutputError,
                          "error: "),
        "fmu dir is a file": ({"fmu_dir": a_file / "sub"},
                              ["wheels", "--fmu-dir", str(a_file / "sub")], OutputError,
                              "error: --fmu-dir: "),
        "too large": ({"step": 1e-5}, ["wheels", "--step", "1e-5"], RunTooLarge, "error: "),
    }[case]
    scenario = argv[0] if argv else "wheels"
    with pytest.raises(error) as raised:
        scenarios.run_scenario(scenario, native=True, **kwargs)
    message = str(raised.value)
    assert "\n" not in message and "Traceback" not in message
    if argv is None:   # no option for it: the scenario file with that table says the same
        assert "key 'plant.m9': unknown key" in message
        return
    capsys.readouterr()
    assert main(["run", *argv, "--native", "--quiet", "--out", str(tmp_path / "o")]
                if "--out" not in argv else ["run", *argv, "--native", "--quiet"]) == 2
    if case == "too large":
        # The API names both bounds; the command the option the user gave, and its bound.
        assert message.endswith("(or give a stop_time at most 10 s at the step 1e-05 s or a "
                                "step at least 1.2e-05 s for the run 0..12 s)")
        message = "--step 1e-05 s: " + message.replace(
            "a stop_time at most 10 s at the step 1e-05 s or a step", "--step")
    assert capsys.readouterr().err.strip().splitlines() == [prefix + message]


def test_fmi_version_3_runs_the_fmi3_fmus_and_bad_versions_are_refused(cache):
    """``fmi_version=3`` builds and runs the native FMI 3.0 FMUs (their own cache folder):
    the same numbers as the FMI 2.0 ones; 3 without ``native`` and 4 are refused."""
    from scenarios.api import ArgumentError

    fmi3 = scenarios.run_scenario("wheels", native=True, fmi_version=3, stop_time=2.0)
    assert {Path(p).parent.name for p in fmi3.metrics["fmus"].values()} == {"native-fmi3"}
    fmi2 = scenarios.run_scenario("wheels", native=True, stop_time=2.0)
    assert np.array_equal(fmi3.data, fmi2.data) and len(fmi3.data) == 2001
    with pytest.raises(ArgumentError, match="the pythonfmu FMUs are FMI 2.0 only"):
        scenarios.run_scenario("wheels", fmi_version=3)
    with pytest.raises(ArgumentError, match="fmi_version 4: the native FMUs are built for FMI"):
        scenarios.run_scenario("wheels", native=True, fmi_version=4)


def test_run_sweep_out_writes_what_the_command_writes_and_resumes(cache, tmp_path):
    """``run_sweep(FILE, out=A)`` and ``wacrobot sweep FILE --out B``: the same files, the same
    table byte for byte and the same summary; the returned table is the file's."""
    path = tmp_path / "m3.toml"
    path.write_text('scenario = "wheels"\n[set]\nstop_time = 1.0\n'
                    '[vary]\n"plant.m3" = { values = [0.5, 0.75] }\n')
    fmu_dir = scenarios.fmu_cache_dir(native=True)
    result = scenarios.run_sweep(path, engine="native", workers=1, fmu_dir=fmu_dir,
                                 out=tmp_path / "api")
    assert main(["sweep", str(path), "--engine", "native", "--workers", "1", "--fmu-dir",
                 str(fmu_dir), "--out", str(tmp_path / "cli"), "--quiet"]) == 0
    assert sorted(tree(tmp_path / "api")) == sorted(tree(tmp_path / "cli"))
    assert {p.name for p in (tmp_path / "api").iterdir()} >= {
        "samples.csv", "sweep.json", "summary.md", "error_histograms.png"}
    for name in ("samples.csv", "summary.md"):
        assert (tmp_path / "api" / name).read_bytes() == (tmp_path / "cli" / name).read_bytes()
    names, rows = read_samples(tmp_path / "cli" / "samples.csv")
    assert list(result.table.dtype.names) == names
    assert result.table["plant.m3"].tolist() == [0.5, 0.75] == [
        float(r[names.index("plant.m3")]) for r in rows]
    assert result.table["max_x_error"].tolist() == [float(r[names.index("max_x_error")])
                                                    for r in rows]
    assert result.table["status"].tolist() == ["ok", "ok"]
    assert result.summary == (tmp_path / "cli" / "summary.md").read_text()
    again = scenarios.run_sweep(path, engine="native", fmu_dir=fmu_dir, out=tmp_path / "api",
                                resume=True)
    assert (again.ran, again.skipped) == (0, 2)
    assert np.array_equal(again.table, result.table)


def read_samples(path):
    with open(path, newline="", encoding="utf-8") as f:
        rows = list(csv.reader(f))
    return rows[0], rows[1:]


@pytest.mark.parametrize("module", ["scenarios.api", "scenarios.spec"])
def test_docstring_examples(module, cache, tmp_path, monkeypatch):
    """The Examples of the API's docstrings run as written, from an empty working folder that
    they leave empty."""
    monkeypatch.chdir(tmp_path)
    outcome = doctest.testmod(importlib.import_module(module),
                              optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert outcome.attempted > 0 and outcome.failed == 0
    assert list(tmp_path.iterdir()) == []


def test_import_scenarios_is_light():
    """``import scenarios`` loads neither the numerical nor the plotting stack."""
    import subprocess
    import sys

    code = ("import sys, scenarios; heavy = [m for m in ('numpy', 'matplotlib', 'control', "
            "'dask', 'fmpy') if m in sys.modules]; print(heavy, scenarios.run_scenario.__name__)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, env={**os.environ, "PYTHONPATH": str(ROOT)}).stdout
    assert out.split() == ["[]", "run_scenario"]


NOTEBOOK = ROOT / "docs" / "examples" / "api.ipynb"


def test_example_notebook_is_stored_without_outputs():
    import nbformat

    notebook = nbformat.read(NOTEBOOK, as_version=4)
    code = [c for c in notebook.cells if c.cell_type == "code"]
    assert code and all(c.outputs == [] and c.execution_count is None for c in code)


def test_example_notebook_runs_clean(cache, tmp_path):
    """Every cell runs without an error in a fresh kernel started in an empty folder, which
    stays empty; the printed results are those of the API called here."""
    import nbformat
    from nbclient import NotebookClient

    notebook = nbformat.read(NOTEBOOK, as_version=4)
    NotebookClient(notebook, timeout=300, kernel_name="python3",
                   resources={"metadata": {"path": str(tmp_path)}}).execute()
    assert list(tmp_path.iterdir()) == []
    outputs = [o for c in notebook.cells if c.cell_type == "code" for o in c.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    text = "".join(o.get("text", "") + o.get("data", {}).get("text/plain", "")
                   for o in outputs)
    assert "RunResult(scenario='wheels', status='ok', rows=12001, columns=25)" in text
    assert text.count(": ok, max |theta2 error|") == 3
    assert any("image/png" in o.get("data", {}) for o in outputs)      # the plot was drawn
