"""Sweeps on a real dask.distributed LocalCluster (one cluster for the module, 1 then 2 workers):
the table does not depend on the number of workers or the completion order, a killed worker
costs a retry or a ``worker-lost`` row but never a row, and an interrupted sweep resumed equals
an uninterrupted one."""
from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import pytest

from scenarios.sweep.driver import run_serial, run_sweep
from scenarios.sweep.spec import sweep_from_dict
from scenarios.sweep.table import read_rows

distributed = pytest.importorskip("distributed")   # a runtime dependency: present in CI


def _register_this_module_by_value():
    """Functions of this module run on workers, which cannot import the tests folder."""
    import sys

    import cloudpickle

    cloudpickle.register_pickle_by_value(sys.modules[__name__])


_register_this_module_by_value()


def extracted_fmus():
    """On a worker: the FMU files its master extracted (scenarios.engine.master's cache)."""
    from scenarios.engine import master

    return sorted(key[0] for key in master._loaded)

SHORT = {"stop_time": 2.0, "wheel.end": 0.2, "wheel.duration": 1.5, "wheel.blend": 0.5}


def sweep(samples=3):
    return sweep_from_dict({
        "scenario": "wheels", "samples": samples, "seed": 3, "set": dict(SHORT),
        "vary": {"plant.m3": {"distribution": "uniform", "low": 0.9, "high": 1.1,
                              "relative": True},
                 "controller.Q2": {"distribution": "uniform", "low": 50.0, "high": 150.0},
                 "step": {"values": [0.002, 0.004]},
                 "coupling": {"values": ["gauss-seidel", "jacobi"]}}}, source="small.toml")


@pytest.fixture(scope="module")
def fmu_paths(fmu_dir):
    return {n: fmu_dir / f"{n}.fmu" for n in ("WAcrobotPlant", "WAcrobotController")}


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The same sweep in a plain loop in the test process (no Dask), in-process engine."""
    folder = tmp_path_factory.mktemp("serial")
    run_serial(sweep(), folder, engine="inprocess")
    return (folder / "samples.csv").read_text()


def test_one_and_two_workers_give_the_same_table(cluster, fmu_paths, reference, tmp_path):
    cl, client = cluster
    s = sweep()
    one = run_sweep(s, tmp_path / "one", fmu_paths=fmu_paths, client=client, progress=False)
    assert one.workers == 1 and one.counts == {"ok": s.size}
    cl.scale(2)
    client.wait_for_workers(2, timeout=120)
    two = run_sweep(s, tmp_path / "two", fmu_paths=fmu_paths, client=client, progress=False)
    assert two.workers == 2 and two.counts == {"ok": s.size}
    text = (tmp_path / "one" / "samples.csv").read_text()
    assert text == (tmp_path / "two" / "samples.csv").read_text()
    # The FMUs went as bytes: each worker extracted its own copy of each FMU once, for all runs.
    extracted = client.run(extracted_fmus)
    assert len(extracted) == 2
    for files in extracted.values():
        assert [Path(f).name for f in files] == ["WAcrobotController.fmu", "WAcrobotPlant.fmu"]
        assert not any(f.startswith(str(fmu_paths["WAcrobotPlant"].parent)) for f in files)
    # Every row holds its sample's values; the FMU runs equal those of the plain in-process
    # loop (a second implementation of the same closed loop, no Dask) to rounding.
    _, rows = read_rows(tmp_path / "two" / "samples.csv")
    _, inproc = read_rows_text(reference)
    assert [int(r["sample"]) for r in rows] == list(range(s.size))
    for row, other in zip(rows, inproc):
        values = s.values(int(row["sample"]))
        assert float(row["plant.m3"]) == values["plant.m3"]
        assert row["coupling"] == values["coupling"]
        for metric in ("max_x_error", "max_theta2_error", "peak_tau2"):
            assert float(row[metric]) == pytest.approx(float(other[metric]), rel=1e-7)


def read_rows_text(text):
    import tempfile

    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "samples.csv"
        path.write_text(text)
        return read_rows(path)


def test_killed_worker_costs_a_retry_not_a_row(cluster, reference, tmp_path):
    _, client = cluster
    client.wait_for_workers(2, timeout=120)
    killed = []

    def kill_a_busy_worker(row):
        if killed:
            return
        busy = [w for w, keys in client.processing().items() if keys]
        pids = client.run(os.getpid, workers=busy[:1])
        for pid in pids.values():
            os.kill(pid, signal.SIGKILL)
            killed.append(pid)

    s = sweep()
    outcome = run_sweep(s, tmp_path, engine="inprocess", client=client, progress=False,
                        on_row=kill_a_busy_worker)
    assert killed and outcome.ran == s.size
    _, rows = read_rows(tmp_path / "samples.csv")
    _, expected = read_rows_text(reference)
    assert [int(r["sample"]) for r in rows] == list(range(s.size))
    # The killed worker held only the run it executed: that run alone was blamed, once, and
    # its retry gives the same row as an undisturbed run; every run is ok.
    assert rows == expected


def test_interrupted_sweep_resumed_equals_uninterrupted(cluster, reference, tmp_path):
    _, client = cluster
    s = sweep()
    finished = []

    def ctrl_c_after_three(row):
        finished.append(row["sample"])
        if len(finished) == 3:
            raise KeyboardInterrupt

    first = run_sweep(s, tmp_path, engine="inprocess", client=client, progress=False,
                      on_row=ctrl_c_after_three)
    assert first.interrupted
    _, rows = read_rows(tmp_path / "samples.csv")
    assert sorted(finished) == [int(r["sample"]) for r in rows]       # a valid, sorted table
    assert (tmp_path / "samples.csv").read_text().endswith("\n")
    with pytest.raises(RuntimeError, match="--resume"):
        run_sweep(s, tmp_path, engine="inprocess", client=client, progress=False)
    # resumed through the scheduler's address, as `--scheduler tcp://...` connects
    second = run_sweep(s, tmp_path, engine="inprocess", scheduler=client.scheduler.address,
                       progress=False, resume=True)
    assert second.skipped == 3 and second.ran == s.size - 3 and not second.interrupted
    assert (tmp_path / "samples.csv").read_text() == reference
    # more draws extend the same table: the first draws are the same runs
    third = run_sweep(s.with_draws(4), tmp_path, engine="inprocess", client=client,
                      progress=False, resume=True)
    assert third.skipped == s.size and third.ran == s.grid_size
    assert (tmp_path / "samples.csv").read_text().startswith(reference)


def segfault_on_sample_one(task):
    """The per-sample function with a run that crashes its worker like a segfaulting FMU."""
    import ctypes

    from scenarios.sweep.worker import run_sample

    if task["sample"] == 1:
        ctypes.string_at(0)            # SIGSEGV: the worker process dies
    return run_sample(task)


def test_a_run_that_always_kills_its_worker_is_worker_lost(cluster, reference, tmp_path):
    _, client = cluster
    _only_the_killer_is_lost(client, reference, tmp_path, segfault_on_sample_one, killer=1)


def _only_the_killer_is_lost(client, reference, tmp_path, run_function, killer):
    """A sweep of 4 runs (1 draw x 4 grid points) whose sample ``killer`` kills its worker every
    time: that row is `worker-lost` after two deaths, the others are the usual rows."""
    s = sweep(samples=1)
    outcome = run_sweep(s, tmp_path, engine="inprocess", client=client, progress=False,
                        run_function=run_function)
    assert outcome.counts == {"ok": s.size - 1, "worker-lost": 1}
    _, rows = read_rows(tmp_path / "samples.csv")
    _, expected = read_rows_text(reference)
    assert [r["status"] for r in rows] == ["worker-lost" if i == killer else "ok"
                                           for i in range(4)]
    assert "died during this run 2 times" in rows[killer]["message"]
    assert rows[killer]["plant.m3"] == expected[killer]["plant.m3"]
    assert rows[killer]["max_x_error"] == ""
    for i in set(range(4)) - {killer}:  # the sweep went on: the other rows are the usual ones
        assert rows[i] == expected[i]


def slow_runs_and_a_quick_first(task):
    """The per-sample function: sample 0 ends after 0.2 s, every other run takes 1 s more."""
    import time

    from scenarios.sweep.worker import run_sample

    time.sleep(0.2 if task["sample"] == 0 else 1.0)
    return run_sample(task)


def _two_workers(cl, client):
    cl.scale(2)
    client.wait_for_workers(2, timeout=120)


def test_no_worker_holds_more_runs_than_it_has_threads(cluster, reference, tmp_path):
    """A worker's death is counted against every run assigned to it (the scheduler's
    allowed-failures), so a run waiting on a worker beside the one it executes could be lost
    for another's crash. Before, a sweep smaller than about twice the cluster's threads (and
    the end of a larger one) had every run assigned at once: here 4 runs on 2 workers, 2 each.
    The driver now keeps one run per thread in flight: when sample 0 ends (0.2 s, the others
    take 1.2 s) the other worker still holds one run, not two."""
    cl, client = cluster
    _two_workers(cl, client)
    held = []

    def count_runs_per_worker(row):
        threads = client.nthreads()
        held.extend((len(keys), threads[w]) for w, keys in client.processing().items())

    s = sweep(samples=1)
    outcome = run_sweep(s, tmp_path, engine="inprocess", client=client, progress=False,
                        run_function=slow_runs_and_a_quick_first, on_row=count_runs_per_worker)
    assert outcome.counts == {"ok": s.size} and outcome.workers == 2
    assert held and all(runs <= threads for runs, threads in held), held
    assert max(runs for runs, _ in held) == 1          # both workers were busy at some point
    # the first draw of the reference sweep: the same runs, the same rows
    assert reference.startswith((tmp_path / "samples.csv").read_text())


def segfault_on_sample_zero_others_slow(task):
    """Sample 0 crashes its worker at once, every time; the other runs take 0.5 s more."""
    import ctypes
    import time

    from scenarios.sweep.worker import run_sample

    if task["sample"] == 0:
        ctypes.string_at(0)            # SIGSEGV: the worker process dies
    time.sleep(0.5)
    return run_sample(task)


def test_runs_beside_a_run_that_kills_its_worker_are_not_blamed(cluster, reference, tmp_path):
    """The run that kills its worker twice is `worker-lost`; every other run is `ok`, its row
    the usual one. Before, the 4 runs were on the 2 workers at once: the run waiting behind
    sample 0 was blamed for the first death, went with sample 0 to the other worker (its nanny
    restarts the dead one in about 1.4 s) and waited behind it again: blamed twice, lost."""
    cl, client = cluster
    _two_workers(cl, client)
    _only_the_killer_is_lost(client, reference, tmp_path, segfault_on_sample_zero_others_slow,
                             killer=0)


def _alive(pid) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


def sample_two_never_returns(task):
    """The per-sample function with a run that hangs (an FMU that never returns)."""
    import time

    from scenarios.sweep.worker import run_sample

    if task["sample"] == 2:
        time.sleep(3600)
    return run_sample(task)


def test_a_hung_run_is_timed_out_and_its_worker_restarted(native_fmu_dir, tmp_path):
    """Before, a run that never returned (its worker alive) held the sweep forever. Now a run
    past its time bound (here ``run_timeout`` 3 s; a native run takes ~0.1 s) gets a
    `timed-out` row, its worker's process is ended for its nanny to restart it (the sleeping
    thread cannot be stopped otherwise) and the sweep goes on: the other rows are those of an
    undisturbed sweep."""
    from distributed import Client

    from scenarios.sweep.driver import local_cluster

    # A cluster of its own: the module's has had workers killed by the tests before, and
    # whether a nanny replaces a killed worker within a bound is Dask's affair (under load it
    # sometimes did not: "Only 1/2 workers arrived after 120 s", CI-like full runs).
    cl = local_cluster(2)
    client = Client(cl)
    try:
        _hung_run_is_timed_out(client, native_fmu_dir, tmp_path)
    finally:
        client.close()
        cl.close()


def _hung_run_is_timed_out(client, native_fmu_dir, tmp_path):
    from scenarios.sweep.driver import run_time_bound, scenario_timing

    client.wait_for_workers(2, timeout=120)
    native = {n: native_fmu_dir / f"{n}.fmu" for n in ("WAcrobotPlant", "WAcrobotController")}
    s = sweep(samples=1)
    run_sweep(s, tmp_path / "undisturbed", engine="native", fmu_paths=native, client=client,
              progress=False)
    _, expected = read_rows(tmp_path / "undisturbed" / "samples.csv")
    before = set(client.run(os.getpid).values())
    outcome = run_sweep(s, tmp_path / "hung", engine="native", fmu_paths=native, client=client,
                        progress=False, run_function=sample_two_never_returns, run_timeout=3.0)
    assert outcome.counts == {"ok": s.size - 1, "timed-out": 1} and not outcome.no_workers
    _, rows = read_rows(tmp_path / "hung" / "samples.csv")
    assert [r["status"] for r in rows] == ["ok", "ok", "timed-out", "ok"]
    assert rows[2]["message"] == ("did not finish within 3 s (its time bound; --run-timeout); "
                                  "its worker was restarted")
    assert rows[2]["plant.m3"] == expected[2]["plant.m3"] and rows[2]["max_x_error"] == ""
    for i in (0, 1, 3):
        assert rows[i] == expected[i]
    # The hung worker's process was ended (the driver's part; its nanny then starts a new
    # one), the other one kept.
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and all(_alive(pid) for pid in before):
        time.sleep(0.1)
    assert sorted(_alive(pid) for pid in before) == [False, True]
    # Without run_timeout, a run's bound is 60 s + 2 ms per step (stop_time / step).
    timing = scenario_timing(s)
    assert timing == (SHORT["stop_time"], 0.001)       # the wheels scenario's 1 ms step
    assert run_time_bound(timing, {"step": 0.004}) == pytest.approx(60.0 + 0.002 * 500)
    assert run_time_bound(timing, {"step": 0.004}, run_timeout=7) == 7.0


def test_ctrl_c_while_the_local_cluster_starts_stops_the_sweep_and_closes_it(monkeypatch,
                                                                             tmp_path, ctrl_c):
    # A LocalCluster interrupted half-built cannot be closed (distributed's atexit hook then
    # prints an AssertionError traceback); the driver holds Ctrl-C until it exists.
    import scenarios.sweep.driver as driver

    started = []
    real_local_cluster = driver.local_cluster

    def interrupted_local_cluster(n_workers=None, **kwargs):
        ctrl_c()                       # Ctrl-C arrives while the cluster starts
        cluster = real_local_cluster(n_workers, **kwargs)
        started.append(cluster)
        return cluster

    monkeypatch.setattr(driver, "local_cluster", interrupted_local_cluster)
    outcome = run_sweep(sweep(samples=1), tmp_path, engine="inprocess", workers=1,
                        progress=False)
    assert outcome.interrupted and outcome.ran == 0
    assert len(started) == 1 and started[0].status.name == "closed"
    assert read_rows(tmp_path / "samples.csv")[1] == []


def test_a_ctrl_c_dropped_in_a_gc_callback_still_stops_the_sweep(cluster, tmp_path, capfd):
    """A KeyboardInterrupt raised inside a gc callback (distributed's scheduler, in the driver's
    process, hooks one into every collection), a ``__del__`` or a weakref callback is dropped by
    Python ("Exception ignored in ..."): the sweep went on as if Ctrl-C had not been pressed.
    SweepInterrupt keeps the request and the driver stops at its next check."""
    import gc

    from scenarios.sweep.driver import SweepInterrupt

    _, client = cluster
    finished, went_on = [], []

    def ctrl_c_inside_a_gc_callback(phase, info):
        gc.callbacks.remove(ctrl_c_inside_a_gc_callback)
        os.kill(os.getpid(), signal.SIGINT)
        for _ in range(100):           # the handler runs here, inside the callback
            pass

    def on_row(row):
        finished.append(row["sample"])
        if len(finished) == 1:
            gc.callbacks.append(ctrl_c_inside_a_gc_callback)
            gc.collect()
            went_on.append(True)       # the KeyboardInterrupt did not come out of gc.collect

    with SweepInterrupt() as interrupt:
        outcome = run_sweep(sweep(), tmp_path, engine="inprocess", client=client,
                            progress=False, on_row=on_row)
    assert went_on == [True] and interrupt.requested
    assert outcome.interrupted and outcome.ran == 1 < sweep().size
    assert [int(r["sample"]) for r in read_rows(tmp_path / "samples.csv")[1]] == finished
    assert "KeyboardInterrupt" not in capfd.readouterr().err     # no "Exception ignored"
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler   # restored
