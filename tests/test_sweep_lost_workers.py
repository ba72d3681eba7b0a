"""A sweep whose cluster loses every worker and gets none back ends (issue 21, class 8).

Before, a Dask worker that died and was not replaced made the driver wait forever (10 minutes
seen). Now, once the cluster has had no worker for ``worker_wait`` seconds, the runs without a
result get ``worker-lost`` rows, the table is sorted and complete, ``wacrobot sweep`` exits 1
in one line, and ``--resume`` runs exactly those rows again once workers are back.

The worker is killed with SIGKILL while its nanny is told not to restart it
(``Nanny.close_gracefully``: the nanny's own "do not replace the worker" state, used when a
cluster shuts down), so nothing replaces it: deterministic, no timing race. The expected rows
come from the same sweep run in a plain loop in this process (no Dask).
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading

import pytest

from scenarios.sweep.driver import NO_WORKER_MESSAGE, run_serial, run_sweep
from scenarios.sweep.spec import sweep_from_dict
from scenarios.sweep.table import read_rows

distributed = pytest.importorskip("distributed")

#: Longest time [s] a sweep of this module may take before the test calls it a hang.
HANG = 240.0
SWEEP = {"scenario": "wheels",
         "set": {"stop_time": 1.0, "wheel.end": 0.2, "wheel.duration": 0.8, "wheel.blend": 0.3},
         "vary": {"plant.m3": {"values": [0.45, 0.5, 0.55]}, "step": {"values": [0.002, 0.004]}}}
#: The same sweep as a file (for the command).
SWEEP_TOML = """scenario = "wheels"
[set]
stop_time = 1.0
"wheel.end" = 0.2
"wheel.duration" = 0.8
"wheel.blend" = 0.3
[vary]
"plant.m3" = { values = [0.45, 0.5, 0.55] }
step = { values = [0.002, 0.004] }
"""
KILLED_SAMPLE = 2


def _register_this_module_by_value():
    """Functions of this module run on workers, which cannot import the tests folder."""
    import cloudpickle

    cloudpickle.register_pickle_by_value(sys.modules[__name__])


_register_this_module_by_value()


def kill_own_worker_on_sample_two(task):
    """The per-sample function: sample 2 SIGKILLs the worker process running it."""
    from scenarios.sweep.worker import run_sample

    if task["sample"] == KILLED_SAMPLE:
        os.kill(os.getpid(), signal.SIGKILL)
    return run_sample(task)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    folder = tmp_path_factory.mktemp("serial")
    run_serial(sweep_from_dict(SWEEP, source="lost.toml"), folder, engine="inprocess")
    return read_rows(folder / "samples.csv")[1], (folder / "samples.csv").read_text()


def _within(seconds, function, *args, **kwargs):
    """``function(*args, **kwargs)`` in a thread; fail (not hang) if it does not return."""
    result = {}

    def call():
        try:
            result["value"] = function(*args, **kwargs)
        except BaseException as exc:       # re-raised in the test's thread
            result["error"] = exc

    thread = threading.Thread(target=call, daemon=True)
    thread.start()
    thread.join(seconds)
    if thread.is_alive():
        pytest.fail(f"the sweep still waits after {seconds:g} s: the lost worker hangs it")
    if "error" in result:
        raise result["error"]
    return result["value"]


def _no_worker(cluster, client):
    """Close the cluster's workers (a scheduler whose workers are all gone)."""
    import time

    cluster.scale(0)
    deadline = time.monotonic() + 120
    while client.scheduler_info(n_workers=-1)["workers"] or cluster.workers:
        assert time.monotonic() < deadline, "the workers did not close"
        time.sleep(0.05)


def _one_fresh_worker(cluster, client):
    _no_worker(cluster, client)
    cluster.scale(1)
    client.wait_for_workers(1, timeout=120)


def _never_replaced(cluster, client):
    """Make sure the cluster has one worker, whose nanny will not replace it when it dies."""
    import time

    from distributed.core import Status

    if len(cluster.workers) != 1 or any(n.status != Status.running
                                        for n in cluster.workers.values()):
        _one_fresh_worker(cluster, client)
    deadline = time.monotonic() + 120
    # The worker registers before the cluster lists its nanny and before the nanny's start
    # ends (which sets it running): told earlier, the nanny would forget it.
    while len(cluster.workers) != 1 or any(n.status != Status.running
                                           for n in cluster.workers.values()):
        assert time.monotonic() < deadline, "the nanny did not start"
        time.sleep(0.02)
    for nanny in cluster.workers.values():
        nanny.close_gracefully(reason="test: a lost worker that is never replaced")


def test_a_killed_worker_never_replaced_ends_the_sweep_with_worker_lost_rows(cluster,
                                                                             reference,
                                                                             tmp_path):
    cl, client = cluster
    _never_replaced(cl, client)
    s = sweep_from_dict(SWEEP, source="lost.toml")
    outcome = _within(HANG, run_sweep, s, tmp_path, engine="inprocess", client=client,
                      progress=False, run_function=kill_own_worker_on_sample_two,
                      worker_wait=1.0)
    assert outcome.no_workers and not outcome.interrupted
    assert not client.scheduler_info(n_workers=-1)["workers"]        # really never replaced
    expected, _ = reference
    _, rows = read_rows(tmp_path / "samples.csv")
    assert [int(r["sample"]) for r in rows] == list(range(s.size))   # every sample, sorted
    assert outcome.ran == s.size and sum(outcome.counts.values()) == s.size
    lost = [r for r in rows if r["status"] == "worker-lost"]
    assert rows[KILLED_SAMPLE] in lost
    # A run is either the usual row or lost: a run that finished just before the kill can
    # lose its result with the worker (the scheduler would compute it again), so which of
    # samples 0 and 1 kept their row depends on timing; sample 2 and later never had one.
    assert all(r["status"] == "worker-lost" for r in rows[KILLED_SAMPLE:])
    for row, good in zip(rows, expected):
        if row["status"] == "ok":
            assert row == good
            continue
        assert row["status"] == "worker-lost" and row["message"].startswith(NO_WORKER_MESSAGE)
        assert "no worker for 1 s" in row["message"] and "--resume" in row["message"]
        assert row["plant.m3"] == good["plant.m3"] and row["step"] == good["step"]
        assert row["max_x_error"] == "" and row["peak_tau1"] == ""
    assert outcome.counts.get("ok", 0) == s.size - len(lost)
    assert outcome.counts["worker-lost"] == len(lost)

    # Resumed once a worker is back: exactly the lost rows run again, the table is the
    # uninterrupted sweep's byte for byte.
    _one_fresh_worker(cl, client)
    again = _within(HANG, run_sweep, s, tmp_path, engine="inprocess", client=client,
                    progress=False, resume=True)
    assert again.skipped == s.size - len(lost) and again.ran == len(lost)
    assert not again.no_workers and again.counts == {"ok": len(lost)}
    assert (tmp_path / "samples.csv").read_text() == reference[1]


def _cli(*args, timeout=HANG):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    return subprocess.run([sys.executable, "-m", "scenarios.cli", *args], env=env, text=True,
                          capture_output=True, timeout=timeout)


def test_the_command_exits_1_in_one_line_and_resume_finishes_the_sweep(cluster, reference,
                                                                       tmp_path):
    cl, client = cluster
    _no_worker(cl, client)
    file = tmp_path / "lost.toml"
    file.write_text(SWEEP_TOML)
    out = tmp_path / "out"
    where = ["--scheduler", client.scheduler.address, "--engine", "inprocess", "--quiet"]
    ended = _cli("sweep", str(file), "--out", str(out), "--worker-wait", "5", *where)
    assert ended.returncode == 1, ended.stderr
    assert ended.stderr.count("\n") == 1 and "Traceback" not in ended.stderr
    assert "no worker for 5 s" in ended.stderr and "--resume" in ended.stderr
    _, rows = read_rows(out / "samples.csv")
    assert [r["status"] for r in rows] == ["worker-lost"] * len(rows) and len(rows) == 6
    assert all(r["message"].startswith(NO_WORKER_MESSAGE) for r in rows)
    # the summary counts them as missing (never ran), not as failed runs
    summary = (out / "summary.md").read_text()
    assert "0 of 6 runs in the table" in summary
    assert "**Incomplete**: 6 runs missing; 6 of them are `worker-lost` rows" in summary

    _one_fresh_worker(cl, client)
    resumed = _cli("sweep", str(file), "--out", str(out), "--resume", *where)
    assert resumed.returncode == 0, resumed.stderr
    assert (out / "samples.csv").read_text() == reference[1]
    summary = (out / "summary.md").read_text()
    assert "6 of 6 runs in the table" in summary and "ok 6," in summary
    assert "worker-lost 0" in summary and "Incomplete" not in summary


@pytest.mark.parametrize("wait", [0, 4.9, 86401, float("nan"), float("inf"), -1, True, "60"])
def test_worker_wait_out_of_bounds_is_refused(wait):
    from scenarios.api import ArgumentError, check_worker_wait

    with pytest.raises(ArgumentError, match=r"give 5 to 86400 seconds \(how long"):
        check_worker_wait(wait)


@pytest.mark.parametrize("option, value, message", [
    ("--worker-wait", "1", "--worker-wait 1.0: give 5 to 86400 seconds"),
    ("--run-timeout", "0", "--run-timeout 0.0: give 1 to 604800 seconds")])
def test_a_seconds_option_out_of_bounds_is_one_line_nothing_written(tmp_path, option, value,
                                                                      message):
    out = tmp_path / "out"
    done = _cli("sweep", "mismatch", "--out", str(out), "--engine", "inprocess",
                option, value, timeout=120)
    assert done.returncode == 2 and done.stderr.count("\n") == 1, done.stderr
    assert message in done.stderr
    assert not out.exists()


#: A sweep of 12 quick runs (2 draws x the 6 grid points): runs are still to do when the
#: scheduler is killed after the first row.
DRAWN_TOML = (SWEEP_TOML.replace('scenario = "wheels"', 'scenario = "wheels"\nsamples = 2')
              + '"controller.Q2" = { distribution = "uniform", low = 50.0, high = 150.0 }\n')
DRAWN_RUNS = 12


def _start(*args, **kwargs):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    return subprocess.Popen([sys.executable, "-m", *args], env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, **kwargs)


def test_a_scheduler_lost_mid_sweep_ends_it_in_one_line_and_resume_finishes(cluster,
                                                                            tmp_path):
    """A remote `dask scheduler` that stops mid-sweep: before, the runs the client had in
    flight became `fmu-error` rows (a verdict: --resume kept them) and the others waited for
    the no-worker bound. Now every run without a result is a `worker-lost` row of a run that
    never ran, the command exits 1 in one line at once, and --resume (here on another
    scheduler) finishes the table as an uninterrupted sweep would."""
    import time

    from scenarios.sweep.spec import load_sweep

    file = tmp_path / "drawn.toml"
    file.write_text(DRAWN_TOML)
    expected = tmp_path / "serial"
    run_serial(load_sweep(file), expected, engine="inprocess")
    address_file = tmp_path / "scheduler.json"
    scheduler = _start("distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port", "0",
                       "--no-dashboard", "--scheduler-file", str(address_file))
    worker = None
    try:
        deadline = time.monotonic() + HANG
        while not address_file.exists():
            assert time.monotonic() < deadline and scheduler.poll() is None
            time.sleep(0.1)
        address = __import__("json").loads(address_file.read_text())["address"]
        worker = _start("distributed.cli.dask_worker", address, "--nthreads", "1",
                        "--no-nanny", "--no-dashboard")
        out = tmp_path / "out"
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
        sweep = subprocess.Popen([sys.executable, "-m", "scenarios.cli", "sweep", str(file),
                                  "--out", str(out), "--engine", "inprocess", "--quiet",
                                  "--scheduler", address], env=env, text=True,
                                 stderr=subprocess.PIPE)
        table = out / "samples.csv"
        while not (table.exists() and table.read_text().count("\n") >= 2):   # a row
            assert time.monotonic() < deadline and sweep.poll() is None
            time.sleep(0.02)
        scheduler.kill()
        stderr = sweep.communicate(timeout=HANG)[1]
    finally:
        for process in (worker, scheduler):
            if process is not None:
                process.kill()
                process.wait()
    assert sweep.returncode == 1, stderr
    assert stderr.count("\n") == 1 and "Traceback" not in stderr, stderr
    assert f"lost the connection to the Dask scheduler {address}" in stderr
    assert "--resume" in stderr
    _, rows = read_rows(table)
    _, good = read_rows(expected / "samples.csv")
    assert [int(r["sample"]) for r in rows] == list(range(DRAWN_RUNS))
    lost = [r for r in rows if r["status"] != "ok"]
    assert 0 < len(lost) < DRAWN_RUNS
    for row in lost:
        assert row["status"] == "worker-lost"
        assert row["message"] == (f"{NO_WORKER_MESSAGE}: the connection to the Dask scheduler "
                                  "was lost; rerun with --resume")
    for row, other in zip(rows, good):
        if row["status"] == "ok":
            assert row == other

    # resumed (on the module's cluster): exactly the lost runs run, the table is whole
    _one_fresh_worker(*cluster)
    resumed = _within(HANG, run_sweep, load_sweep(file), out, engine="inprocess",
                      client=cluster[1], progress=False, resume=True)
    assert resumed.ran == len(lost) and resumed.counts == {"ok": len(lost)}
    assert table.read_text() == (expected / "samples.csv").read_text()


@pytest.mark.parametrize("timeout", [0, 0.5, 604801, float("nan"), float("inf"), -3, True, "9"])
def test_run_timeout_out_of_bounds_is_refused(timeout):
    from scenarios.api import ArgumentError, check_run_timeout

    with pytest.raises(ArgumentError, match=r"give 1 to 604800 seconds \(how long one run"):
        check_run_timeout(timeout)


def test_run_timeout_bounds_are_accepted():
    from scenarios.api import check_run_timeout

    assert check_run_timeout(None) is None           # each run's own bound
    assert check_run_timeout(1) == 1.0 and check_run_timeout(604800) == 604800.0

