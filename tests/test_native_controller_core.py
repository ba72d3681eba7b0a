"""The native controller's C core (fmu_src/native/controller) against the Python controller.

The core is compiled here into a shared library with the system C compiler and called through
ctypes: the gain schedule against ``control.lqr`` (via ``controller.GainSchedule``) at every
grid point, the references against ``controller.ManifoldReference``, the law against
``controller.TrackingController`` at random states, and every parameter refusal.
"""
from __future__ import annotations

import ctypes
import math
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from controller import ManifoldReference, TrackingController
from plant import PARAMETER_NAMES, WAcrobotParameters

ROOT = Path(__file__).resolve().parents[1]
CORE_DIR = ROOT / "fmu_src" / "native" / "controller"
GENERATED_DIR = ROOT / "fmu_src" / "native" / "generated"

pytestmark = pytest.mark.skipif(shutil.which("cc") is None and shutil.which("gcc") is None,
                                reason="no C compiler")

_D6, _D12, _D2 = ctypes.c_double * 6, ctypes.c_double * 12, ctypes.c_double * 2
MESSAGE = 1024   # WAC_CTRL_MESSAGE


class Params(ctypes.Structure):
    """ctypes mirror of wac_ctrl_params (controller_core.h)."""

    _fields_ = [("design", _D12), ("wheel_reaction", ctypes.c_int),
                ("tracked_arm", ctypes.c_int), ("Q", _D6), ("R", _D2),
                ("schedule_min", ctypes.c_double), ("schedule_max", ctypes.c_double),
                ("schedule_points", ctypes.c_int), ("tau1_max", ctypes.c_double),
                ("tau2_max", ctypes.c_double)]


@pytest.fixture(scope="module")
def core(tmp_path_factory):
    out = tmp_path_factory.mktemp("native_controller") / "libwac_controller_core.so"
    compiler = shutil.which("cc") or shutil.which("gcc")
    cmd = [compiler, "-std=c99", "-O2", "-ffp-contract=off", "-Wall", "-Wextra", "-Werror",
           "-fPIC", "-shared",
           f"-I{CORE_DIR}", f"-I{GENERATED_DIR}", str(CORE_DIR / "controller_core.c"),
           str(CORE_DIR / "care.c"), str(GENERATED_DIR / "wacrobot_equations.c"), "-o",
           str(out), "-lm"]
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    lib = ctypes.CDLL(str(out))
    lib.wac_ctrl_create.restype = ctypes.c_void_p
    lib.wac_ctrl_destroy.argtypes = [ctypes.c_void_p]
    lib.wac_ctrl_default_params.argtypes = [ctypes.POINTER(Params)]
    lib.wac_ctrl_design.argtypes = [ctypes.c_void_p, ctypes.POINTER(Params), ctypes.c_char_p,
                                    ctypes.c_size_t]
    lib.wac_ctrl_table.argtypes = [ctypes.c_void_p, ctypes.POINTER(ctypes.POINTER(ctypes.c_double)),
                                   ctypes.POINTER(ctypes.POINTER(ctypes.c_double))]
    lib.wac_ctrl_output.argtypes = [ctypes.c_void_p, ctypes.POINTER(ctypes.c_double),
                                    ctypes.POINTER(ctypes.c_double),
                                    ctypes.POINTER(ctypes.c_double), ctypes.c_char_p,
                                    ctypes.c_size_t]
    lib.wac_ctrl_output_dynamic.argtypes = [
        ctypes.c_void_p, ctypes.POINTER(ctypes.c_double), ctypes.POINTER(ctypes.c_double),
        ctypes.POINTER(ctypes.c_double), ctypes.c_double, ctypes.POINTER(ctypes.c_double),
        ctypes.c_char_p, ctypes.c_size_t]
    lib.wac_ctrl_reference.argtypes = [ctypes.c_void_p] + [ctypes.c_double] * 4 + [
        ctypes.POINTER(ctypes.c_double), ctypes.POINTER(ctypes.c_double), ctypes.c_char_p,
        ctypes.c_size_t]
    return lib


class NativeController:
    """One wac_ctrl of the compiled core, designed from keyword parameters (FMU names)."""

    def __init__(self, lib, **kw):
        self.lib = lib
        self.handle = lib.wac_ctrl_create()
        p = Params()
        lib.wac_ctrl_default_params(ctypes.byref(p))
        design = kw.pop("params", WAcrobotParameters())
        p.design[:] = [getattr(design, n) for n in PARAMETER_NAMES]
        p.wheel_reaction = int(design.wheel_reaction)
        for key, value in kw.items():
            if key in ("Q", "R"):
                getattr(p, key)[:] = value
            else:
                setattr(p, key, value)
        msg = ctypes.create_string_buffer(MESSAGE)
        self.status = lib.wac_ctrl_design(self.handle, ctypes.byref(p), msg, MESSAGE)
        self.message = msg.value.decode()

    def table(self):
        grid = ctypes.POINTER(ctypes.c_double)()
        gains = ctypes.POINTER(ctypes.c_double)()
        n = self.lib.wac_ctrl_table(self.handle, ctypes.byref(grid), ctypes.byref(gains))
        return (np.ctypeslib.as_array(grid, (n,)).copy(),
                np.ctypeslib.as_array(gains, (n * 12,)).copy().reshape(n, 2, 6))

    def output(self, state, refs):
        out = (ctypes.c_double * 5)()
        msg = ctypes.create_string_buffer(MESSAGE)
        status = self.lib.wac_ctrl_output(self.handle, _D6(*state),
                                          (ctypes.c_double * 4)(*refs), out, msg, MESSAGE)
        return status, tuple(out), msg.value.decode()

    def output_dynamic(self, state, plan, u_ff, arm_ref):
        out = (ctypes.c_double * 5)()
        msg = ctypes.create_string_buffer(MESSAGE)
        status = self.lib.wac_ctrl_output_dynamic(self.handle, _D6(*state), _D6(*plan),
                                                  _D2(*u_ff), arm_ref, out, msg, MESSAGE)
        return status, tuple(out), msg.value.decode()

    def reference(self, *refs):
        state, ref = _D6(), (ctypes.c_double * 3)()
        msg = ctypes.create_string_buffer(MESSAGE)
        status = self.lib.wac_ctrl_reference(self.handle, *refs, state, ref, msg, MESSAGE)
        return status, tuple(state) + tuple(ref), msg.value.decode()

    def __del__(self):
        self.lib.wac_ctrl_destroy(self.handle)


#: Parameter sets: Table 2, the reaction actuation, a heavier/longer arm, C > 1 (first arm
#: limited to arcsin(1/C)), and a light robot on the Moon.
DESIGNS = {
    "table2": WAcrobotParameters(),
    "wheel_reaction": WAcrobotParameters(wheel_reaction=True),
    "heavy_arm": WAcrobotParameters(m3=1.1, l3=0.5, lc3=0.22, I3=2.5e-2, m1=2.0, l1=0.08),
    "C_above_1": WAcrobotParameters(lc3=0.12, I3=6e-3),
    "moon_reaction": WAcrobotParameters(g=1.62, m1=0.6, I1=8e-4, wheel_reaction=True),
}
#: Dyadic lengths and masses: every product and sum in C is exact, so C (0.75) is bit-identical
#: however it is computed, and the second-arm branch edge arcsin(C) can be compared exactly.
DYADIC = WAcrobotParameters(m2=0.5, m3=0.5, l2=0.25, lc2=0.125, lc3=0.5, l3=0.5)
WEIGHTS = {
    "paper": dict(Q=(10.0, 100.0, 100.0, 0.0, 0.0, 0.0), R=(0.1, 0.1)),
    "other": dict(Q=(1.0, 50.0, 20.0, 0.5, 0.1, 0.2), R=(1.0, 0.05)),
}


_PYTHON_CONTROLLERS: dict = {}


def python_controller(params=None, **kw):
    """TrackingController(params, **kw), built once per argument set (its LQR design through
    control.lqr is the slow part of these tests)."""
    params = WAcrobotParameters() if params is None else params
    kw = dict(dict(tracked_arm=1, tau1_max=math.inf, tau2_max=math.inf) | WEIGHTS["paper"], **kw)
    kw = {k: (tuple(map(float, v)) if isinstance(v, (list, tuple)) else v)
          for k, v in kw.items()}
    key = (params, tuple(sorted(kw.items())))
    if key not in _PYTHON_CONTROLLERS:
        _PYTHON_CONTROLLERS[key] = TrackingController(params, **kw)
    return _PYTHON_CONTROLLERS[key]


def python_kwargs(kw):
    """The FMU's schedule parameters as TrackingController/GainSchedule arguments."""
    kw = dict(kw)
    lo, hi, n = kw.pop("schedule_min", 0.0), kw.pop("schedule_max", 0.0), kw.pop(
        "schedule_points", 25)
    if lo == 0.0 and hi == 0.0 and n > 1:
        lo = hi = None
    return dict(kw, schedule_min=lo, schedule_max=hi, schedule_points=n)


def relative_gain_error(native, python):
    """Largest entry error of K relative to the largest |K| entry, per grid point."""
    scale = np.max(np.abs(python), axis=(1, 2))
    return np.max(np.abs(native - python), axis=(1, 2)) / scale


@pytest.mark.parametrize("design", DESIGNS)
@pytest.mark.parametrize("tracked_arm", (1, 2))
def test_gains_match_control_lqr_at_every_grid_point(core, design, tracked_arm):
    weights = WEIGHTS["paper" if design in ("table2", "C_above_1") else "other"]
    params = DESIGNS[design]
    # C > 1: the first arm's branch ends at arcsin(1/C) = 0.7335 rad
    grid_range = dict(schedule_min=-0.7, schedule_max=0.7) if (
        design == "C_above_1" and tracked_arm == 1) else {}
    native = NativeController(core, params=params, tracked_arm=tracked_arm, **weights,
                              **grid_range)
    assert native.status == 0, native.message
    grid, gains = native.table()
    python = python_controller(params, **python_kwargs(dict(
        tracked_arm=tracked_arm, **weights, **grid_range))).schedule
    np.testing.assert_array_equal(grid, python.grid)
    assert gains.shape == python.gains.shape == (25, 2, 6)
    assert np.max(relative_gain_error(gains, python.gains)) <= 1e-9


@pytest.mark.parametrize("kw", [
    dict(schedule_min=0.35, schedule_max=0.35, schedule_points=1),        # one fixed gain
    dict(schedule_min=0.0, schedule_max=0.0, schedule_points=1),          # fixed, upright
    dict(schedule_min=-0.3, schedule_max=1.5, schedule_points=7),
    dict(schedule_min=-0.9, schedule_max=0.9, schedule_points=4, tracked_arm=2),
    dict(schedule_min=0.0, schedule_max=0.5, schedule_points=2, **WEIGHTS["other"]),
])
def test_custom_grids_match_control_lqr(core, kw):
    native = NativeController(core, **kw)
    assert native.status == 0, native.message
    grid, gains = native.table()
    python = python_controller(**python_kwargs(kw)).schedule
    np.testing.assert_array_equal(grid, python.grid)
    assert np.max(relative_gain_error(gains, python.gains)) <= 1e-9


@pytest.mark.parametrize("design", ("table2", "C_above_1", "moon_reaction", "dyadic"))
@pytest.mark.parametrize("tracked_arm", (1, 2))
def test_references_and_tau2_eq_match_manifold_reference(core, design, tracked_arm):
    params = DYADIC if design == "dyadic" else DESIGNS[design]
    native = NativeController(core, params=params, tracked_arm=tracked_arm,
                              schedule_min=0.0, schedule_max=0.0, schedule_points=1)
    assert native.status == 0, native.message
    python = ManifoldReference(params, tracked_arm)
    rng = np.random.default_rng(8)
    arms = list(rng.uniform(-python.limit, python.limit, 300)) + [0.0, python.limit,
                                                                 -python.limit]
    for arm in arms:
        x, v, rate = rng.uniform(-2, 2), rng.uniform(-1, 1), rng.uniform(-3, 3)
        if abs(arm) == python.limit and tracked_arm == 2:
            rate = 0.0   # at the branch edge only a resting reference is an equilibrium
        state, theta2, theta3_abs, tau2 = python.scalar(x, v, arm, rate)
        status, values, msg = native.reference(x, v, arm, rate)
        assert status == 0, msg
        expected = np.array(state + (theta2, theta3_abs, tau2))
        # C is bit for bit Python's, so even the second-arm branch edge (where theta2 =
        # arcsin(-sin(theta3_abs) / C) has an infinite slope) agrees to rounding.
        np.testing.assert_allclose(values, expected, rtol=1e-13, atol=1e-13)


@pytest.mark.parametrize("tracked_arm", (1, 2))
def test_infeasible_references_are_refused_with_pythons_message(core, tracked_arm):
    params = DESIGNS["C_above_1"] if tracked_arm == 1 else DESIGNS["table2"]
    native = NativeController(core, params=params, tracked_arm=tracked_arm,
                              schedule_min=0.0, schedule_max=0.0, schedule_points=1)
    python = ManifoldReference(params, tracked_arm)
    assert python.limit < math.pi / 2   # a real existence limit
    for arm in (python.limit * (1 + 1e-12), -1.3, float("nan")):
        status, _, msg = native.reference(0.0, 0.0, arm, 0.0)
        with pytest.raises(ValueError) as exc:
            python.scalar(0.0, 0.0, arm, 0.0)
        assert status == 3
        assert msg == str(exc.value)
    if tracked_arm == 2:   # at the edge, a moving reference has an unbounded first-arm rate
        status, _, msg = native.reference(0.0, 0.0, python.limit, 0.1)
        with pytest.raises(ValueError) as exc:
            python.scalar(0.0, 0.0, python.limit, 0.1)
        assert status == 3 and msg == str(exc.value)


@pytest.mark.parametrize("case", [
    dict(),
    dict(tracked_arm=2),
    dict(params=DESIGNS["wheel_reaction"], **WEIGHTS["other"], tau1_max=0.05, tau2_max=0.4),
    dict(params=DESIGNS["heavy_arm"], tracked_arm=2, tau2_max=0.3,
         schedule_min=-0.5, schedule_max=0.7, schedule_points=5),
    dict(schedule_min=0.2, schedule_max=0.2, schedule_points=1, tau1_max=1e9),
])
def test_control_law_matches_tracking_controller_at_random_states(core, case):
    native = NativeController(core, **case)
    assert native.status == 0, native.message
    py = python_kwargs(case)
    py = {k: (math.inf if k.endswith("_max") and k.startswith("tau") and v >= 1e9 else v)
          for k, v in py.items()}
    python = python_controller(**py)
    limit = python.reference.limit
    rng = np.random.default_rng(2026)
    clipped = 0
    for _ in range(400):
        # arm_ref also beyond the grid (clamped gains) but inside the manifold
        arm = rng.uniform(-1.0, 1.0) * min(limit, 1.5)
        refs = (rng.uniform(-2, 2), rng.uniform(-1, 1), arm, rng.uniform(-2, 2))
        state = tuple(rng.normal(0.0, [20.0, 0.3, 0.3, 5.0, 1.0, 1.0]))
        expected = python.compute(state, *refs)
        status, out, msg = native.output(state, refs)
        assert status == 0, msg
        scale = max(1.0, max(abs(v) for v in expected))
        assert max(abs(a - b) for a, b in zip(out, expected)) <= 1e-10 * scale
        clipped += any(abs(abs(t) - m) == 0.0 for t, m in zip(out[:2], (python.tau1_max,
                                                                        python.tau2_max)))
    if math.isfinite(python.tau1_max) or math.isfinite(python.tau2_max):
        assert clipped > 10   # the saturation was exercised, not just present


@pytest.mark.parametrize("case", [dict(), dict(tracked_arm=2, tau1_max=0.05, tau2_max=0.4)])
def test_dynamic_law_is_feed_forward_minus_scheduled_gain_times_plan_error(core, case):
    # mode 2 of the controller FMU: u = u_ff - K(arm_ref) (x - x_plan), the planned arm angles
    # as references, tau2_eq of the manifold at arm_ref; expectation from the Python schedule
    native = NativeController(core, **case)
    py = {k: (math.inf if k.startswith("tau") and v >= 1e9 else v) for k, v in case.items()}
    python = python_controller(**python_kwargs(py))
    rng = np.random.default_rng(13)
    clipped = 0
    for _ in range(200):
        arm = rng.uniform(-1.0, 1.0) * min(python.reference.limit, 1.5)
        state = rng.normal(0.0, [20.0, 0.3, 0.3, 5.0, 1.0, 1.0])
        plan = state + rng.normal(0.0, [0.5, 0.05, 0.05, 0.2, 0.1, 0.1])
        u_ff = rng.normal(0.0, 0.5, 2)
        tau = u_ff - python.schedule.gain(arm) @ (state - plan)
        tau = np.clip(tau, [-python.tau1_max, -python.tau2_max], [python.tau1_max,
                                                                   python.tau2_max])
        expected = (*tau, plan[1], plan[1] + plan[2],
                    python.reference.scalar(0.0, 0.0, arm, 0.0)[3])
        status, out, msg = native.output_dynamic(state, plan, u_ff, arm)
        assert status == 0, msg
        assert out == pytest.approx(expected, rel=1e-10, abs=1e-10)
        if hasattr(python, "compute_dynamic"):   # the pythonfmu controller's own law
            assert out == pytest.approx(python.compute_dynamic(state, plan, *u_ff, arm),
                                        rel=1e-10, abs=1e-10)
        clipped += bool(case) and abs(out[0]) == python.tau1_max
    assert clipped > 10 if case else clipped == 0
    status, _, msg = native.output_dynamic((0,) * 6, (0,) * 6, (0, 0), 2.0)
    assert status == 3 and msg.startswith("no equilibrium for ")


@pytest.mark.parametrize("limits", ({}, dict(tau1_max=0.5, tau2_max=2.0)))
def test_overflowing_inputs_are_refused_or_saturated_as_in_python(core, limits):
    # K e with |e| = 1e306 overflows; inf - inf is nan. Python refuses non-finite outputs (the
    # FMU), and its saturation max(-m, min(m, nan)) gives +m: the native law does the same.
    native = NativeController(core, **limits)
    py = {k: (math.inf if v >= 1e9 else v) for k, v in limits.items()}
    python = python_controller(**python_kwargs(py))
    for state in ((1e308, -1e308, 0, 0, 0, 0), (1e306, 1e306, 1e306, 0, 0, 0),
                  (0, 0, 0, -1e306, 0, 0), (1e306, -1e306, 0, 0, 0, 0)):
        refs = (0.0, 0.0, 0.2, 0.0)
        expected = python.compute(state, *refs)
        status, out, msg = native.output(state, refs)
        if all(map(math.isfinite, expected)):
            assert status == 0
            assert out == pytest.approx(expected, rel=1e-10, abs=0.0)
        else:
            assert status == 5
            bad = [n for n, v in zip(("tau1", "tau2"), expected) if not math.isfinite(v)]
            assert msg.startswith(f"non-finite outputs {bad[0]} = ")
            assert f"from the inputs theta1 = {state[0]!r}" in msg
            assert msg.endswith("arm_ref = 0.2, arm_rate_ref = 0")
    # -inf + inf = nan in tau1: refused without limits, +tau1_max with them (Python's min/max)
    status, out, _ = native.output((1e308, -1e308, 0, 0, 0, 0), (0.0, 0.0, 0.2, 0.0))
    assert (status, out[0]) == (0, 0.5) if limits else status == 5


def test_out_of_range_reference_leaves_outputs_untouched(core):
    native = NativeController(core, tracked_arm=2)
    out = (ctypes.c_double * 5)(*range(5))
    msg = ctypes.create_string_buffer(MESSAGE)
    status = core.wac_ctrl_output(native.handle, _D6(), (ctypes.c_double * 4)(0, 0, 1.0, 0),
                                  out, msg, MESSAGE)
    assert status == 3 and "theta3_abs = 1 rad" in msg.value.decode()
    assert list(out) == [0.0, 1.0, 2.0, 3.0, 4.0]


INVALID = [
    # (FMU parameters, the name the message must contain)
    (dict(params=dict(m1=-1.0)), "m1"),
    (dict(params=dict(l2=0.0)), "l2"),
    (dict(params=dict(I3=-2e-3)), "I3"),
    (dict(params=dict(g=-9.81)), "g"),
    (dict(params=dict(lc2=0.2)), "lc2"),
    (dict(params=dict(lc3=0.5)), "lc3"),
    (dict(params=dict(m2=float("nan"))), "m2"),
    (dict(params=dict(l1=float("inf"))), "l1"),
    (dict(tau1_max=0.0), "tau1_max"),
    (dict(tau2_max=-1.0), "tau2_max"),
    (dict(tau2_max=float("nan")), "tau2_max"),
    (dict(tracked_arm=0), "tracked_arm"),
    (dict(tracked_arm=3), "tracked_arm"),
    (dict(Q=(10, 100, -1, 0, 0, 0)), "Q3"),
    (dict(Q=(10, 100, 100, 0, 0, float("inf"))), "Q6"),
    (dict(R=(0.1, 0.0)), "R2"),
    (dict(R=(-0.1, 0.1)), "R1"),
    (dict(schedule_points=0), "schedule_points"),
    (dict(schedule_points=2002), "schedule_points"),
    (dict(schedule_points=-3, schedule_min=0.1, schedule_max=0.2), "schedule_points"),
    (dict(schedule_min=float("nan"), schedule_max=0.5), "schedule_min"),
    (dict(schedule_min=-0.5, schedule_max=float("inf")), "schedule_max"),
    (dict(schedule_min=-1.0, schedule_max=1.0, tracked_arm=2), "schedule_max"),
    (dict(schedule_min=0.5, schedule_max=0.2, schedule_points=5), "schedule_min"),
    (dict(schedule_min=0.1, schedule_max=0.2, schedule_points=1), "schedule_points = 1"),
    (dict(schedule_min=0.3, schedule_max=0.3, schedule_points=4), "schedule_points = 4"),
    (dict(schedule_min=-1.6, schedule_max=0.0, schedule_points=3), "schedule_min"),
]


@pytest.mark.parametrize("kw,name", INVALID, ids=[n for _, n in INVALID])
def test_every_invalid_parameter_is_refused_naming_it(core, kw, name):
    kw = dict(kw)
    changes = kw.pop("params", {})
    # the pythonfmu controller refuses the same set (its message names the same parameter)
    with pytest.raises(ValueError) as exc:
        params = WAcrobotParameters().replace(**changes)
        py = python_kwargs(kw)
        py = {k: (math.inf if k.startswith("tau") and v >= 1e9 else v) for k, v in py.items()}
        TrackingController(params, **py)
    assert name in str(exc.value)
    p = Params()
    core.wac_ctrl_default_params(ctypes.byref(p))
    design = WAcrobotParameters().as_dict() | changes
    p.design[:] = [design[n] for n in PARAMETER_NAMES]
    for key, value in kw.items():
        if key in ("Q", "R"):
            getattr(p, key)[:] = value
        else:
            setattr(p, key, value)
    handle = core.wac_ctrl_create()
    try:
        msg = ctypes.create_string_buffer(MESSAGE)
        assert core.wac_ctrl_design(handle, ctypes.byref(p), msg, MESSAGE) == 1
        assert name in msg.value.decode(), msg.value.decode()
        assert core.wac_ctrl_table(handle, None, None) == 0
    finally:
        core.wac_ctrl_destroy(handle)


@pytest.mark.parametrize("kw,point", [
    # g = 0: no gravity, three double integrators and two inputs: not stabilisable anywhere
    (dict(params=WAcrobotParameters(g=0.0)), "theta2 = -1.2 rad (grid point 1 of 25)"),
    # wheel angle unweighted: its integrator mode is unseen by Q, no stabilising solution
    (dict(Q=(0.0, 100.0, 100.0, 0.0, 0.0, 0.0), schedule_min=0.4, schedule_max=0.4,
          schedule_points=1), "theta2 = 0.4 rad (grid point 1 of 1)"),
])
def test_failed_design_names_the_grid_point(core, kw, point):
    native = NativeController(core, **kw)
    assert native.status == 2
    assert point in native.message, native.message
    with pytest.raises(ValueError):   # the Python controller refuses the same design
        py = python_kwargs({k: v for k, v in kw.items() if k != "params"})
        TrackingController(kw.get("params"), **py)


def test_failed_redesign_keeps_the_previous_table(core):
    native = NativeController(core)
    grid, gains = native.table()
    p = Params()
    core.wac_ctrl_default_params(ctypes.byref(p))
    p.R[1] = -1.0
    msg = ctypes.create_string_buffer(MESSAGE)
    assert core.wac_ctrl_design(native.handle, ctypes.byref(p), msg, MESSAGE) == 1
    grid2, gains2 = native.table()
    np.testing.assert_array_equal(gains2, gains)
    assert native.output((0.0,) * 6, (0.0, 0.0, 0.3, 0.0))[0] == 0
