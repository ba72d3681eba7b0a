"""The master's C stepping loop (scenarios/engine/step_loop) equals its Python loop exactly.

Each case runs the same system twice, with the Python loop (``WACROBOT_PYTHON_LOOP=1``, the
reference) and with the C loop, and compares rows bit for bit, the log record by record and
the error text. Statuses other than fmi2OK are injected into a real FMU's fmi2DoStep / fmi2SetReal
(a ctypes wrapper around the FMU's own function), so the C loop's stop-and-report path is
exercised at a known step.
"""
from __future__ import annotations

import ctypes

import numpy as np
import pytest

from scenarios.engine import master as master_module
from scenarios.engine import step_loop
from scenarios.engine.fmi_binding import FMI_CALL
from scenarios.runner import CONTROLLER, PLANT, run_scenario_fmu
from scenarios.spec import COUPLINGS, PAPER_SCENARIOS, load_scenario

pytestmark = pytest.mark.skipif(not step_loop.available(),
                                reason="no C compiler: the master runs its Python loop only")

STOP_TIME = 1.5
_DO_STEP = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_double, ctypes.c_double,
                            ctypes.c_int)
_SET_REAL = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_size_t,
                             ctypes.c_void_p)


@pytest.fixture(scope="module")
def flavours(fmu_dir, native_fmu_dir):
    return {"pythonfmu": {n: fmu_dir / f"{n}.fmu" for n in (PLANT, CONTROLLER)},
            "native": {n: native_fmu_dir / f"{n}.fmu" for n in (PLANT, CONTROLLER)}}


def _both_loops(monkeypatch, run):
    monkeypatch.setenv(step_loop.DISABLE_VARIABLE, "1")
    python = run()
    monkeypatch.setenv(step_loop.DISABLE_VARIABLE, "0")
    c = run()
    return python, c


def _assert_same(python, c):
    assert np.array_equal(python.data, c.data, equal_nan=True)
    assert [str(r) for r in python.log] == [str(r) for r in c.log]
    assert str(python.error) == str(c.error)
    assert python.steps == c.steps


@pytest.mark.parametrize("coupling", COUPLINGS)
@pytest.mark.parametrize("name", PAPER_SCENARIOS)
@pytest.mark.parametrize("flavour", ["native", "pythonfmu"])
def test_c_loop_rows_and_log_equal_the_python_loop(flavours, monkeypatch, flavour, name,
                                                   coupling):
    scenario = load_scenario(name).with_overrides(stop_time=STOP_TIME)
    python, c = _both_loops(monkeypatch, lambda: run_scenario_fmu(
        scenario, flavours[flavour], coupling=coupling))
    assert python.ok and c.ok
    _assert_same(python, c)
    assert np.max(np.abs(c.column("theta1"))) > 1e-4      # the loop did move the robot


@pytest.mark.parametrize("flavour", ["native", "pythonfmu"])
def test_a_diverging_run_stops_at_the_same_step_with_the_same_error(flavours, monkeypatch,
                                                                    flavour):
    scenario = load_scenario("wheels-and-arm").with_overrides(step=0.02)
    with pytest.warns(UserWarning):
        python, c = _both_loops(monkeypatch,
                                lambda: run_scenario_fmu(scenario, flavours[flavour]))
    assert not python.ok and python.steps > 0
    _assert_same(python, c)


def _inject(monkeypatch, instance, call, status, at_time):
    """Make ``instance``'s fmi2DoStep (call "step") or fmi2SetReal ("set") return ``status``
    (after doing its work) at the communication point ``at_time``; other calls are untouched."""
    original_bind = master_module._Instance.bind
    kept = []

    def bind(self, *args):
        original_bind(self, *args)
        if self.name != instance:
            return
        if call == "step":
            real = _DO_STEP(self.addresses["step"])

            def fake(c, t, h, flag):
                done = real(c, t, h, flag)
                return done or (status if abs(t - at_time) < 0.5 * h else 0)
            wrapper = _DO_STEP(fake)
        else:
            real = _SET_REAL(self.addresses["set"])
            calls = []

            def fake(c, vr, n, values):
                done = real(c, vr, n, values)
                calls.append(None)
                # SetReal is called once at initialisation and once per step.
                return done or (status if len(calls) == round(at_time / 1e-3) + 2 else 0)
            wrapper = _SET_REAL(fake)
        kept.append(wrapper)
        self.addresses[call] = ctypes.cast(wrapper, ctypes.c_void_p).value
        setattr(self, f"f_{call}", FMI_CALL(self.addresses[call]))

    monkeypatch.setattr(master_module._Instance, "bind", bind)
    return kept


@pytest.mark.parametrize("coupling", COUPLINGS)
@pytest.mark.parametrize("instance, call", [("plant", "step"), ("controller", "step"),
                                            ("controller", "set"), ("plant", "set")])
def test_a_warning_is_noted_and_the_step_finished_as_in_the_python_loop(
        flavours, monkeypatch, coupling, instance, call):
    _inject(monkeypatch, instance, call, 1, at_time=0.25)
    scenario = load_scenario("wheels").with_overrides(stop_time=0.5)
    python, c = _both_loops(monkeypatch, lambda: run_scenario_fmu(
        scenario, flavours["native"], coupling=coupling, chunk=100))
    assert python.ok and c.ok
    warned = [r for r in c.log if "returned fmi2Warning" in r.message]
    assert len(warned) == 1 and warned[0].instance == instance
    _assert_same(python, c)


@pytest.mark.parametrize("coupling", COUPLINGS)
@pytest.mark.parametrize("status, label", [(2, "Discard"), (3, "Error")])
def test_a_refused_step_stops_both_loops_at_the_same_row(flavours, monkeypatch, coupling,
                                                         status, label):
    _inject(monkeypatch, "plant", "step", status, at_time=0.25)
    scenario = load_scenario("wheels").with_overrides(stop_time=0.5)
    python, c = _both_loops(monkeypatch, lambda: run_scenario_fmu(
        scenario, flavours["native"], coupling=coupling, chunk=100))
    assert not c.ok and f"fmi2{label}" in str(c.error) and "t = 0.25 s" in str(c.error)
    assert len(c.data) == 250          # rows t = 0 .. 0.249 are complete
    _assert_same(python, c)
