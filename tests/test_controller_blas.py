"""The controller design under one BLAS thread (controller/blas.py): same gains to the last
bit, the limit really holds during the design and is restored after it, and a host without
threadpoolctl still gets a working controller (and one log line saying why it is slower)."""
from __future__ import annotations

import ast
import subprocess
import sys
import textwrap
import threading

import numpy as np
import pytest
from threadpoolctl import threadpool_info, threadpool_limits

import controller.blas as blas
import controller.schedule as schedule
from controller import (
    DEFAULT_Q,
    DEFAULT_R,
    GainSchedule,
    TrackingController,
    blas_limit_problem,
    design_lqr,
    single_blas_thread,
    weight_matrix,
)
from plant import WAcrobotModel, WAcrobotParameters


def _blas_threads() -> list:
    """Thread count of every BLAS library loaded in this process (numpy's and scipy's)."""
    return [lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"]


@pytest.fixture
def restored_blas_module(monkeypatch):
    """controller.blas with a fresh state (no cached threadpoolctl view, no problem noted);
    monkeypatch puts the module's state back after the test."""
    for name, value in (("_controller", None), ("_problem", None), ("_users", 0),
                        ("_limiter", None)):
        monkeypatch.setattr(blas, name, value)
    return blas


@pytest.mark.parametrize("arm", [1, 2])
def test_gains_with_one_blas_thread_equal_multithreaded_ones_to_the_last_bit(arm):
    limited = GainSchedule(tracked_arm=arm)     # designs under single_blas_thread()
    model = WAcrobotModel(WAcrobotParameters())
    q, r = weight_matrix("Q", DEFAULT_Q, 6, False), weight_matrix("R", DEFAULT_R, 2, True)
    with threadpool_limits(limits=2, user_api="blas"):
        # A multi-threaded reference, or the comparison would prove nothing.
        assert min(_blas_threads()) >= 2
        reference = [design_lqr(model, arm, s, q, r) for s in limited.grid]
    for j, (K, poles, margin) in enumerate(reference):
        assert np.array_equal(limited.gains[j], K), f"grid point {j}: gains differ"
        assert np.array_equal(limited.poles[j], poles), f"grid point {j}: poles differ"
        assert limited.margins[j] == margin
    assert len(reference) == 25


def test_the_design_runs_on_one_blas_thread_and_the_host_setting_comes_back(monkeypatch):
    seen = []

    def recording(*args):
        seen.append(_blas_threads())
        return design_lqr(*args)

    monkeypatch.setattr(schedule, "design_lqr", recording)
    with threadpool_limits(limits=2, user_api="blas"):
        before = _blas_threads()
        assert min(before) >= 2
        TrackingController(schedule_points=5)
        assert _blas_threads() == before
    assert len(seen) == 5
    assert all(threads and set(threads) == {1} for threads in seen), seen
    assert blas_limit_problem() is None


def test_nested_users_share_one_limit(restored_blas_module):
    with threadpool_limits(limits=2, user_api="blas"):
        with single_blas_thread():
            with single_blas_thread():
                assert set(_blas_threads()) == {1}
            assert set(_blas_threads()) == {1}    # the inner exit does not lift it
        assert set(_blas_threads()) == {2}
    assert blas._users == 0 and blas._limiter is None


class _FakeLibrary:
    user_api, prefix = "blas", "fake_openblas"

    def __init__(self):
        self.num_threads = 4


class _FakeController:
    """Records what controller.blas asks threadpoolctl to do (OpenBLAS itself only honours
    thread-count changes from worker threads until the main thread set one, see
    controller/blas.py, so the sharing rule is checked on a stand-in)."""

    def __init__(self):
        self.lib_controllers = [_FakeLibrary()]
        self.calls = []

    def limit(self, limits, user_api):
        self.calls.append(("limit", threading.current_thread().name))
        library, original = self.lib_controllers[0], self.lib_controllers[0].num_threads
        library.num_threads = limits
        controller = self

        class Limiter:
            def restore_original_limits(self):
                controller.calls.append(("restore", threading.current_thread().name))
                library.num_threads = original
        return Limiter()


def test_concurrent_threads_share_one_limit_set_first_and_restored_last(
        restored_blas_module, monkeypatch):
    fake = _FakeController()
    monkeypatch.setattr(blas, "_controller", fake)
    a_entered, b_entered, a_may_leave, a_left, b_may_leave = (threading.Event()
                                                               for _ in range(5))
    observed = {}

    def thread_a():
        with single_blas_thread():
            a_entered.set()
            a_may_leave.wait(10)
        a_left.set()

    def thread_b():
        a_entered.wait(10)
        with single_blas_thread():
            b_entered.set()
            a_left.wait(10)
            observed["after A left"] = fake.lib_controllers[0].num_threads
            b_may_leave.wait(10)

    threads = [threading.Thread(target=thread_a, name="A"),
               threading.Thread(target=thread_b, name="B")]
    for t in threads:
        t.start()
    try:
        assert b_entered.wait(10)
        a_may_leave.set()
        assert a_left.wait(10)
        b_may_leave.set()
    finally:
        a_may_leave.set()
        b_may_leave.set()
        for t in threads:
            t.join(10)
    assert observed["after A left"] == 1                # A leaving did not lift B's limit
    assert fake.calls == [("limit", "A"), ("restore", "B")]
    assert fake.lib_controllers[0].num_threads == 4     # the host's setting is back
    assert blas._users == 0 and blas_limit_problem() is None


def test_a_library_that_ignores_the_limit_is_reported(restored_blas_module, monkeypatch):
    fake = _FakeController()
    fake.limit = lambda limits, user_api: type("L", (), {
        "restore_original_limits": lambda self: None})()     # the count stays at 4
    monkeypatch.setattr(blas, "_controller", fake)
    schedule_ = GainSchedule(schedule_points=3)
    assert schedule_.gains.shape == (3, 2, 6)
    problem = blas_limit_problem()
    assert problem and "fake_openblas ignored the limit" in problem
    with monkeypatch.context() as m:
        m.setattr(blas, "_controller", _FakeController())
        GainSchedule(schedule_points=3)
        assert blas_limit_problem() is None              # the latest design was limited


def test_without_threadpoolctl_the_design_works_and_says_why_it_is_slower(
        restored_blas_module, monkeypatch):
    reference = GainSchedule(schedule_points=5)
    monkeypatch.setattr(blas, "_controller", None)             # forget threadpoolctl's view
    monkeypatch.setitem(sys.modules, "threadpoolctl", None)    # import fails: ImportError
    with threadpool_limits(limits=2, user_api="blas"):        # (imported at module top)
        unlimited = GainSchedule(schedule_points=5)
    assert np.array_equal(unlimited.gains, reference.gains)
    problem = blas_limit_problem()
    assert problem and "threadpoolctl is not installed" in problem
    assert "\n" not in problem
    assert blas._users == 0


_HOST = textwrap.dedent("""
    import importlib.abc, sys
    from fmpy import extract, read_model_description, calloc, free
    from fmpy.fmi2 import (FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE,
                           fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE)
    path, sabotage = sys.argv[1], sys.argv[2] == "no-threadpoolctl"
    md = read_model_description(path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(path),
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="ctrl")
    if sabotage:   # a host Python without threadpoolctl
        class Missing(importlib.abc.MetaPathFinder):
            def find_spec(self, name, path=None, target=None):
                if name == "threadpoolctl" or name.startswith("threadpoolctl."):
                    raise ModuleNotFoundError(f"No module named {name!r}", name=name)
        sys.meta_path.insert(0, Missing())
        assert "threadpoolctl" not in sys.modules
    messages = []
    def logger(env, name, status, category, message):
        messages.append(message.decode())
    cb = fmi2CallbackFunctions()
    cb.logger = fmi2CallbackLoggerTYPE(logger)
    cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    fmu.instantiate(loggingOn=True, callbacks=cb)
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    inputs = [vr[n] for n in ("theta2", "arm_ref", "x_ref")]
    fmu.setReal(inputs, [0.31, 0.3, 0.1])
    fmu.setInteger([vr["schedule_points"]], [5])
    fmu.getReal([vr["tau1"]])              # initial outputs: the first design
    fmu.setInteger([vr["schedule_points"]], [7])
    fmu.exitInitializationMode()           # a parameter changed: the second design
    fmu.doStep(0.0, 1e-3)
    print("TAU:", repr(fmu.getReal([vr["tau1"], vr["tau2"]])))
    fmu.terminate()
    fmu.freeInstance()
    print("LOG:", " | ".join(messages))
""")


@pytest.mark.parametrize("host", ["no-threadpoolctl", "complete"])
def test_controller_fmu_in_a_host_without_threadpoolctl_runs_and_logs_it_once(fmu_dir, host):
    run = subprocess.run([sys.executable, "-c", _HOST, str(fmu_dir / "WAcrobotController.fmu"),
                          host], capture_output=True, text=True, timeout=180)
    assert run.returncode == 0, run.stdout + run.stderr
    tau = ast.literal_eval(run.stdout.split("TAU:", 1)[1].split("\n", 1)[0])
    expected = TrackingController(schedule_points=7).compute(
        (0.0, 0.31, 0.0, 0.0, 0.0, 0.0), 0.1, 0.0, 0.3, 0.0)[:2]
    assert tau == list(expected)     # same gains, same torques, to the last bit
    log = run.stdout.split("LOG:", 1)[1]
    if host == "complete":
        assert "threadpoolctl" not in log
    else:
        assert log.count("threadpoolctl is not installed") == 1, log
        assert "requirements.txt" in log
