"""Sweep files, sample values, run statuses, the table and the summary (no Dask cluster)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from plant import WAcrobotParameters
from scenarios.sweep.spec import SweepError, load_sweep, sweep_from_dict
from scenarios.sweep.summary import failure_interval, load_table, write_summary
from scenarios.sweep.table import SampleTable, columns_for, read_rows, sort_table
from scenarios.sweep.worker import run_sample

#: A short wheels task (0.2 m in 1.5 s, 2 s run): a run costs ~0.1 s in process.
SHORT = {"stop_time": 2.0, "wheel.end": 0.2, "wheel.duration": 1.5, "wheel.blend": 0.5}


def small(vary=None, **top):
    return {"scenario": "wheels", "samples": 4, "seed": 7, "set": dict(SHORT),
            "vary": vary or {"plant.m3": {"distribution": "uniform", "low": 0.9, "high": 1.1,
                                          "relative": True},
                             "step": {"values": [0.002, 0.004]}}, **top}


def task(sweep, sample, engine="inprocess"):
    from scenarios.sweep.driver import _task
    return _task(sweep, sample, engine)


# -- the file --------------------------------------------------------------------------------------
def test_shipped_mismatch_sweep_loads():
    from scenarios.sweep.cli import _sweep_path

    sweep = load_sweep(_sweep_path("mismatch"))
    assert sweep.grid_size == 6 and sweep.draws == 200 and sweep.size == 1200
    masses = [a for a in sweep.axes if a.key.startswith("plant.")]
    # +-10 % on every mass and inertia of the plant, relative to Table 2
    p = WAcrobotParameters()
    assert {a.key[6:] for a in masses} == {"m1", "m2", "m3", "I1", "I2", "I3"}
    for a in masses:
        assert a.base == getattr(p, a.key[6:])
        assert a.ends() == pytest.approx((0.9 * a.base, 1.1 * a.base))


@pytest.mark.parametrize("change, key, words", [
    ({"vary": {"plant.m9": {"values": [1.0]}}}, "vary.plant.m9", "unknown key"),
    ({"vary": {"wheel.speed": {"values": [1.0]}}}, "vary.wheel.speed", "unknown key"),
    ({"vary": {"tracked_arm": {"values": [1, 2]}}}, "vary.tracked_arm", "cannot be varied"),
    ({"vary": {"plant.m3": {"distribution": "beta", "low": 0.0}}}, "vary.plant.m3.distribution",
     "not one of"),
    ({"vary": {"plant.m3": {"distribution": "uniform", "low": 1.1, "high": 0.9}}},
     "vary.plant.m3", "low < high"),
    ({"vary": {"plant.m3": {"distribution": "normal", "std": -0.1}}}, "vary.plant.m3.std",
     "positive"),
    ({"vary": {"plant.m3": {"distribution": "uniform", "low": 0.9}}}, "vary.plant.m3.high",
     "missing"),
    ({"vary": {"plant.m3": {"distribution": "uniform", "low": 0.9, "high": 1.1, "std": 1}}},
     "vary.plant.m3.std", "not a parameter"),
    ({"vary": {"controller.tau1_max": {"values": [1.0], "relative": True}}},
     "vary.controller.tau1_max.relative", "relative"),
    # infeasible values: a negative mass on the grid, a step that does not divide the run,
    # a uniform range reaching zero mass, an unknown coupling
    ({"vary": {"plant.m3": {"values": [0.5, -0.1]}}}, "vary.plant.m3", "(at plant.m3 = -0.1)"),
    ({"vary": {"step": {"values": [0.001, 0.003]}}}, "vary.step", "whole steps"),
    ({"vary": {"plant.m3": {"distribution": "uniform", "low": -1.0, "high": 1.1,
                            "relative": True}}}, "vary.plant.m3", "m3"),
    ({"vary": {"coupling": {"values": ["jacobi", "newton"]}}}, "vary.coupling", "newton"),
    ({"limits": {"max_y_error": 1.0}}, "limits.max_y_error", "unknown metric"),
    ({"samples": 0}, "samples", ">= 1"),
    ({"colour": 1}, "colour", "unknown key"),
])
def test_bad_sweeps_are_reported_before_anything_runs(change, key, words):
    data = {**small(), **change}
    if not any("distribution" in v for v in data["vary"].values()) and key != "samples":
        del data["samples"]             # a pure grid has no draws
    with pytest.raises(SweepError) as info:
        sweep_from_dict(data, source="bad.toml")
    assert info.value.key == key
    assert words in str(info.value) and "bad.toml" in str(info.value)


def test_missing_file_and_bad_scenario_name():
    with pytest.raises(SweepError, match="no such file"):
        load_sweep("no/such/sweep.toml")
    with pytest.raises(SweepError, match="unknown scenario"):
        sweep_from_dict({**small(), "scenario": "nowhere"})


# -- sample ids ------------------------------------------------------------------------------------
def test_sample_id_alone_determines_the_values():
    a = sweep_from_dict(small())
    # grid axes vary fastest: ids 0, 1 share draw 0 at step 0.002 and 0.004
    v0, v1, v2 = a.values(0), a.values(1), a.values(2)
    assert (v0["step"], v1["step"], v2["step"]) == (0.002, 0.004, 0.002)
    assert v0["plant.m3"] == v1["plant.m3"] != v2["plant.m3"]
    # the draw is SeedSequence(seed, spawn_key=(draw, crc32(key))), independent of the rest:
    import zlib
    rng = np.random.default_rng(np.random.SeedSequence(7, spawn_key=(1, zlib.crc32(b"plant.m3"))))
    assert v2["plant.m3"] == rng.uniform(0.9, 1.1) * WAcrobotParameters().m3
    # more draws, another key added or the keys reordered: the same values for the same key
    b = sweep_from_dict(small(vary={"step": {"values": [0.002, 0.004]},
                                    "plant.I3": {"distribution": "normal", "std": 0.05,
                                                 "relative": True},
                                    "plant.m3": {"distribution": "uniform", "low": 0.9,
                                                 "high": 1.1, "relative": True}}, samples=50))
    assert [b.values(i)["plant.m3"] for i in range(8)] == [a.values(i)["plant.m3"]
                                                           for i in range(8)]
    assert a.with_draws(50).fingerprint == a.fingerprint
    draws = np.array([b.values(2 * i)["plant.m3"] for i in range(50)]) / WAcrobotParameters().m3
    assert draws.min() >= 0.9 and draws.max() <= 1.1 and len(set(draws)) == 50


# -- one run -> one row ----------------------------------------------------------------------------
def test_rows_ok_infeasible_diverged():
    from scenarios.inprocess import run_inprocess

    sweep = sweep_from_dict(small(vary={
        "plant.m3": {"distribution": "normal", "std": 1.0, "relative": True},
        "step": {"values": [0.002, 0.02]}, "coupling": {"values": ["jacobi"]}}, samples=6))
    rows = [run_sample(task(sweep, i)) for i in range(sweep.size)]
    by_status = {r["status"] for r in rows}
    assert by_status <= {"ok", "diverged", "infeasible"}
    for r in rows:
        if r["status"] == "infeasible":       # a negative mass was drawn: nothing ran
            assert r["plant.m3"] <= 0.0 and "m3" in r["message"]
            assert all(math.isnan(r[m]) for m in ("max_x_error", "peak_tau2"))
        elif r["step"] == 0.02:               # 5x the Jacobi limit (3.9 ms): the robot falls
            assert r["status"] == "diverged" and "left" in r["message"]
        else:                                 # the same metrics as the in-process loop gives
            assert r["status"] == "ok", r
            res = run_inprocess(sweep.scenario(r["sample"]))
            x_err = np.abs(res.column("x") - res.column("x_ref")).max()
            assert r["max_x_error"] == pytest.approx(x_err, rel=1e-12)
            assert r["peak_tau2"] == pytest.approx(np.abs(res.column("tau2")).max(), rel=1e-12)
    assert {"ok", "infeasible", "diverged"} <= by_status


def test_fmu_engine_without_fmus_is_an_fmu_error_row():
    from scenarios.sweep import worker

    saved = dict(worker._FMU_PATHS)
    worker._FMU_PATHS.clear()
    try:
        row = run_sample(task(sweep_from_dict(small()), 0, engine="fmu"))
    finally:
        worker._FMU_PATHS.update(saved)
    assert row["status"] == "fmu-error" and "no FMUs" in row["message"]


# -- the table -------------------------------------------------------------------------------------
def test_table_survives_a_cut_line_and_sorts(tmp_path):
    path = tmp_path / "samples.csv"
    cols = columns_for(["plant.m3", "coupling"])
    with SampleTable(path, cols) as table:
        for i in (2, 0, 1):
            table.write({"sample": i, "status": "ok", "plant.m3": 0.1 * i + 1e-17,
                         "coupling": "jacobi", "max_x_error": math.nan, "message": "a, b\nc"})
    with open(path, "a") as f:
        f.write("3,ok,0.5,jac")                 # a hard kill mid-write
    columns, rows = read_rows(path)
    assert columns == cols and [r["sample"] for r in rows] == ["0", "1", "2"]
    assert rows[2]["plant.m3"] == repr(0.2 + 1e-17) and rows[2]["max_x_error"] == ""
    assert rows[0]["message"] == "a, b | c"
    sort_table(path)
    assert path.read_text().splitlines()[1].startswith("0,ok,")
    assert float(rows[1]["plant.m3"]) == 0.1 + 1e-17     # repr round-trips exactly


# -- the summary -----------------------------------------------------------------------------------
def test_failure_interval_is_the_wilson_interval():
    # Wilson score interval by hand: (p + z^2/2n +- z sqrt(p(1-p)/n + z^2/4n^2)) / (1 + z^2/n)
    z = 1.959963984540054
    for k, n in ((0, 20), (3, 40), (40, 40)):
        p = k / n
        centre, half = p + z * z / (2 * n), z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
        rate, low, high = failure_interval(k, n)
        assert rate == p
        assert low == pytest.approx(max(0.0, (centre - half) / (1 + z * z / n)), abs=1e-12)
        assert high == pytest.approx(min(1.0, (centre + half) / (1 + z * z / n)), abs=1e-12)


def test_summary_and_figures(tmp_path):
    sweep = sweep_from_dict(small(vary={
        "plant.m3": {"distribution": "uniform", "low": 0.9, "high": 1.1, "relative": True},
        "step": {"values": [0.002, 0.02]}, "coupling": {"values": ["gauss-seidel", "jacobi"]}},
        samples=2, limits={"max_x_error": 0.05}))
    with SampleTable(tmp_path / "samples.csv", columns_for(sweep.keys)) as table:
        for i in range(sweep.size):
            table.write(run_sample(task(sweep, i)))
    path = write_summary(sweep, tmp_path)
    text = path.read_text()
    rows = load_table(tmp_path / "samples.csv")
    # Jacobi at 20 ms diverges; Gauss-Seidel at 20 ms (limit 11.2 ms) too: 4 of 8 fail
    failed = [r for r in rows if r["status"] != "ok" or r["max_x_error"] > 0.05]
    assert {r["step"] for r in failed} == {0.02} and len(failed) == 4
    assert "**50.0 % [" in text and "(4 of 8)" in text
    assert "| 0.02 | jacobi | 2 | 2 | 2 |" in text
    for name in ("error_histograms.png", "error_vs_keys.png", "pass_fail_map.png"):
        assert (tmp_path / name).stat().st_size > 5000 and f"]({name})" in text


def test_cli_bad_input_is_one_line_and_exit_2(tmp_path, capsys, monkeypatch):
    """Refused before any process starts: no early cluster for a file or an option no sweep
    can run (a cluster costs 1-2 s, and a starting worker could print into the one line)."""
    from scenarios.cli import main
    from scenarios.sweep import driver

    def no_cluster(*args, **kwargs):
        raise AssertionError("a refused sweep started a cluster")

    monkeypatch.setattr(driver, "_EarlyCluster", no_cluster)
    monkeypatch.setattr(driver, "local_cluster", no_cluster)

    bad = tmp_path / "bad.toml"
    bad.write_text('scenario = "wheels"\n[vary]\n"plant.m3" = { values = [-1.0] }\n')
    assert main(["sweep", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "plant.m3" in err and "bad.toml" in err
    assert main(["sweep", str(tmp_path / "none.toml")]) == 2
    assert main(["sweep", "mismatch", "--workers", "0"]) == 2
    assert main(["sweep", "mismatch", "--engine", "inprocess", "--fmi-version", "3"]) == 2
    assert not (tmp_path / "o").exists()


def test_native_engine_gives_the_inprocess_rows(native_fmu_dir, tmp_path):
    """``--engine native``: the native C FMUs through the master, same rows to rounding."""
    from scenarios.sweep.driver import run_serial

    sweep = sweep_from_dict(small(samples=1))
    paths = {n: native_fmu_dir / f"{n}.fmu" for n in ("WAcrobotPlant", "WAcrobotController")}
    run_serial(sweep, tmp_path / "native", engine="native", fmu_paths=paths)
    run_serial(sweep, tmp_path / "inprocess", engine="inprocess")
    _, native = read_rows(tmp_path / "native" / "samples.csv")
    _, inproc = read_rows(tmp_path / "inprocess" / "samples.csv")
    assert [r["status"] for r in native] == ["ok", "ok"]
    for a, b in zip(native, inproc):
        assert a["plant.m3"] == b["plant.m3"] and a["step"] == b["step"]
        for metric in ("max_x_error", "max_theta2_error", "final_x_error", "peak_tau1"):
            assert float(a[metric]) == pytest.approx(float(b[metric]), rel=1e-7)
