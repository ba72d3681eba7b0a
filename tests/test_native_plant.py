"""The native plant and reference FMUs: same numbers as plant/ and the pythonfmu FMUs, the
reference traces through CS and ME, the FMI 2.0 state machine and every misuse, FMU state."""
from __future__ import annotations

import ctypes
import math

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException

from plant import STATE_NAMES, WAcrobotModel, WAcrobotParameters, advance
from scenarios.engine.fmu_log import FmuLog

FMI_OK, FMI_WARNING, FMI_DISCARD, FMI_ERROR = 0, 1, 2, 3
OUTPUTS = STATE_NAMES + ("theta3_abs", "x", "energy")


class Native:
    """One native instance driven with raw fmpy calls (statuses visible)."""

    def __init__(self, fmu_path, unzip, kind="cs", name="n"):
        from fmpy import read_model_description
        from fmpy.fmi2 import FMU2Model, FMU2Slave
        self.md = read_model_description(str(fmu_path))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.log = FmuLog()
        cls = FMU2Slave if kind == "cs" else FMU2Model
        self.fmu = cls(guid=self.md.guid, unzipDirectory=str(unzip),
                       modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
        # Logging OFF: warnings and errors must reach the logger anyway.
        self.fmu.instantiate(callbacks=self.log.callbacks, loggingOn=False)

    def init(self, reals=None, booleans=None, integers=None):
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        for setter, values in ((self.fmu.setReal, reals), (self.fmu.setBoolean, booleans),
                               (self.fmu.setInteger, integers)):
            if values:
                setter([self.vr[k] for k in values], list(values.values()))
        self.fmu.exitInitializationMode()
        return self

    def get(self, names=OUTPUTS):
        return self.fmu.getReal([self.vr[n] for n in names])

    def status(self, call, *args):
        """FMI status of a call (fmpy raises for statuses above warning)."""
        try:
            getattr(self.fmu, call)(*args)
        except FMICallException as exc:
            return exc.status
        return FMI_OK

    def close(self):
        self.fmu.freeInstance()


@pytest.fixture(scope="module")
def plant_dir(native_fmu_dir, tmp_path_factory):
    from fmpy import extract
    fmu = native_fmu_dir / "WAcrobotPlant.fmu"
    return fmu, extract(str(fmu), unzipdir=str(tmp_path_factory.mktemp("native_plant")))


@pytest.fixture
def plant_cs(plant_dir):
    opened = []

    def factory(**kw):
        inst = Native(*plant_dir, name=f"plant{len(opened)}")
        opened.append(inst)
        return inst
    yield factory
    for inst in opened:
        inst.close()


START = {"theta2_start": 0.3, "theta3_start": -0.2, "omega1_start": 0.5}


@pytest.mark.parametrize("reaction", [False, True])
@pytest.mark.parametrize("h, max_substep", [(1e-3, 1e-3), (2.5e-3, 1e-3), (0.01, 4e-3)])
def test_cs_matches_plant_advance(plant_cs, reaction, h, max_substep):
    """Same RK4 substeps as plant/integrate.py: agreement to rounding over 2 s of motion."""
    params = WAcrobotParameters(m2=0.35, lc3=0.2, wheel_reaction=reaction)
    reals = {**START, "m2": 0.35, "lc3": 0.2, "max_substep": max_substep}
    fmu = plant_cs().init(reals, booleans={"wheel_reaction": reaction})
    model = WAcrobotModel(params)
    state = (0.0, 0.3, -0.2, 0.5, 0.0, 0.0)
    rng = np.random.default_rng(1)
    for k in range(int(round(2.0 / h))):
        tau = rng.uniform(-0.2, 0.2, 2)
        fmu.fmu.setReal([fmu.vr["tau1"], fmu.vr["tau2"]], list(tau))
        fmu.fmu.doStep(k * h, h)
        state = advance(model.derivatives, state, tau[0], tau[1], h, max_substep)
    got = fmu.get()
    expected = list(state) + [state[1] + state[2], params.l1 * state[0], model.energy(*state)]
    np.testing.assert_allclose(got, expected, rtol=1e-10, atol=1e-11)


def test_verify_plant_passes_cs_and_me(native_fmu_dir, capsys):
    """``wacrobot verify-plant`` on the native plant, through co-simulation and through Model
    Exchange integrated by fmpy's CVode (rtol 1e-12): every reference case passes."""
    from scenarios.cli import main
    fmu = str(native_fmu_dir / "WAcrobotPlant.fmu")
    assert main(["verify-plant", fmu]) == 0
    assert "45/45 checks passed" in capsys.readouterr().out
    assert main(["verify-plant", "--model-exchange", fmu]) == 0
    out = capsys.readouterr().out
    assert "Model Exchange" in out or "45/45 checks passed" in out


def test_model_exchange_on_pythonfmu_is_bad_input(plant_fmu, capsys):
    from scenarios.cli import main
    assert main(["verify-plant", "--model-exchange", str(plant_fmu)]) == 2
    assert "no Model Exchange" in capsys.readouterr().err


def test_me_derivatives_and_directional_derivatives(plant_dir):
    """fmi2GetDerivatives = plant.derivatives; fmi2GetDirectionalDerivative = the Jacobian
    (checked by central differences of plant)."""
    me = Native(*plant_dir, kind="me", name="me")
    try:
        me.init({**START, "tau1": 0.1, "tau2": -0.3}, booleans={"wheel_reaction": True})
        me.fmu.enterContinuousTimeMode()
        x = [0.1, 0.4, -0.7, 1.0, -2.0, 0.5]
        me.fmu.setContinuousStates((ctypes.c_double * 6)(*x), 6)
        dx = (ctypes.c_double * 6)()
        me.fmu.getDerivatives(dx, 6)
        model = WAcrobotModel(WAcrobotParameters(wheel_reaction=True))
        np.testing.assert_allclose(list(dx), model.derivatives(*x, 0.1, -0.3), rtol=1e-13)
        assert me.get(["der(omega2)"])[0] == pytest.approx(dx[4], rel=1e-15)
        knowns = list(STATE_NAMES) + ["tau1", "tau2"]
        unknowns = [f"der({n})" for n in STATE_NAMES] + ["theta3_abs", "x", "energy"]
        z = np.array(x + [0.1, -0.3])
        jac = np.array([me.fmu.getDirectionalDerivative(
            [me.vr[u] for u in unknowns], [me.vr[k]], [1.0]) for k in knowns]).T

        def f(v):
            d = model.derivatives(*v)
            return np.array(list(d) + [v[1] + v[2], 0.05 * v[0], model.energy(*v[:6])])
        eps = 1e-6
        num = np.column_stack([(f(z + eps * e) - f(z - eps * e)) / (2 * eps) for e in np.eye(8)])
        np.testing.assert_allclose(jac, num, rtol=1e-6, atol=1e-6)
        with pytest.raises(FMICallException):
            me.fmu.getDirectionalDerivative([me.vr["m1"]], [me.vr["tau1"]], [1.0])
        assert any("not an unknown" in m for m in me.log.errors())
    finally:
        me.close()


# -- misuse: the FMI 2.0 state machine and bad values -------------------------------------------
def test_wrong_state_calls_return_error_and_change_nothing(plant_cs):
    fmu = plant_cs()
    assert fmu.status("doStep", 0.0, 1e-3) == FMI_ERROR          # before initialisation
    assert fmu.status("exitInitializationMode") == FMI_ERROR     # not in init mode
    fmu.init(START)
    before = fmu.get()
    assert fmu.status("enterInitializationMode") == FMI_ERROR
    assert fmu.status("setupExperiment") == FMI_ERROR
    fmu.fmu.terminate()
    assert fmu.status("doStep", 0.0, 1e-3) == FMI_ERROR          # after terminate
    assert fmu.status("setReal", [fmu.vr["tau1"]], [0.1]) == FMI_ERROR
    assert fmu.get() == before                                   # get allowed after terminate
    messages = " ".join(fmu.log.errors())
    for call in ("fmi2DoStep", "fmi2ExitInitializationMode", "fmi2EnterInitializationMode",
                 "fmi2SetReal"):
        assert call in messages, call
    assert "terminated" in messages and "instantiated" in messages
    fmu.fmu.reset()                                              # reset: back to instantiated
    fmu.init(START)
    fmu.fmu.doStep(0.0, 1e-3)


def test_set_output_or_fixed_parameter_after_init_is_refused(plant_cs):
    fmu = plant_cs().init(START)
    before = fmu.get()
    assert fmu.status("setReal", [fmu.vr["theta2"]], [1.0]) == FMI_ERROR
    assert fmu.status("setReal", [fmu.vr["m2"]], [5.0]) == FMI_ERROR
    assert fmu.status("setBoolean", [fmu.vr["wheel_reaction"]], [True]) == FMI_ERROR
    assert fmu.status("setReal", [9999], [1.0]) == FMI_ERROR
    assert fmu.status("setReal", [fmu.vr["wheel_reaction"]], [1.0]) == FMI_ERROR   # wrong type
    errors = fmu.log.errors()
    assert any("theta2 is an output" in m for m in errors)
    assert any("m2 is a fixed parameter" in m for m in errors)
    assert any("wheel_reaction is a fixed parameter" in m for m in errors)
    assert any("unknown value reference 9999" in m for m in errors)
    assert any("is not of type Real (it is a Boolean)" in m for m in errors)
    assert fmu.get() == before and fmu.get(["m2"]) == [0.28]
    fmu.fmu.doStep(0.0, 1e-3)                                    # still usable


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_input_is_refused_and_the_next_step_discarded(plant_cs, bad):
    fmu = plant_cs().init(START)
    fmu.fmu.setReal([fmu.vr["tau1"], fmu.vr["tau2"]], [0.01, 0.05])
    fmu.fmu.doStep(0.0, 1e-3)
    before = fmu.get()
    assert fmu.status("setReal", [fmu.vr["tau2"]], [bad]) == FMI_ERROR
    assert fmu.get(["tau2"]) == [0.05]                           # kept
    assert fmu.status("doStep", 1e-3, 1e-3) == FMI_DISCARD       # would use a stale input
    assert fmu.get() == before
    assert any("tau2" in m and "not finite" in m for m in fmu.log.errors())
    fmu.fmu.setReal([fmu.vr["tau2"]], [0.05])                    # a finite value clears it
    fmu.fmu.doStep(1e-3, 1e-3)
    assert fmu.get() != before


@pytest.mark.parametrize("h", [0.0, -1e-3, math.nan, math.inf, 1e300, 200.0])
def test_bad_communication_step_is_discarded_with_a_message(plant_cs, h):
    fmu = plant_cs().init(START)
    before = fmu.get()
    assert fmu.status("doStep", 0.0, h) == FMI_DISCARD
    assert fmu.get() == before
    text = " ".join(fmu.log.errors())
    assert "refused" in text and ("positive" in text or "substeps" in text
                                  or "longer than" in text), text
    fmu.fmu.doStep(0.0, 1e-3)


def test_runaway_state_is_discarded_and_last_good_state_kept(plant_cs):
    fmu = plant_cs().init(START)
    fmu.fmu.doStep(0.0, 0.01)
    before = fmu.get()
    fmu.fmu.setReal([fmu.vr["tau2"]], [1e300])
    assert fmu.status("doStep", 0.01, 0.01) == FMI_DISCARD
    assert fmu.get() == before
    assert any("non-finite" in m and "last good state kept" in m for m in fmu.log.errors())


@pytest.mark.parametrize("reals, names", [
    (dict(m2=-1.0), ("m2", "-1", "positive")),
    (dict(lc2=0.2), ("lc2", "l2")),
    (dict(lc3=0.5), ("lc3", "l3")),
    (dict(g=-9.81), ("g", ">= 0")),
    (dict(I3=0.0), ("I3",)),
    (dict(max_substep=0.0), ("max_substep",)),
    (dict(max_substep=0.02), ("max_substep",)),
])
def test_invalid_parameters_fail_initialisation_naming_them(plant_cs, reals, names):
    fmu = plant_cs()
    with pytest.raises(FMICallException) as info:
        fmu.init(reals)
    assert info.value.status == FMI_ERROR
    text = " ".join(fmu.log.errors())
    assert "invalid parameters" in text and all(n in text for n in names), text
    assert fmu.status("doStep", 0.0, 1e-3) == FMI_ERROR          # error state
    fmu.fmu.reset()                                              # reset recovers
    fmu.init(START)
    fmu.fmu.doStep(0.0, 1e-3)


def test_non_finite_parameter_is_refused_at_the_set(plant_cs):
    fmu = plant_cs()
    fmu.fmu.setupExperiment(startTime=0.0)
    fmu.fmu.enterInitializationMode()
    assert fmu.status("setReal", [fmu.vr["g"]], [math.nan]) == FMI_ERROR
    assert any("g = nan is not finite" in m for m in fmu.log.errors())
    fmu.fmu.exitInitializationMode()                             # g kept at 9.81
    assert fmu.get(["g"]) == [9.81]


def test_initial_outputs_follow_parameters_in_initialisation_mode(plant_cs):
    fmu = plant_cs()
    fmu.fmu.setupExperiment(startTime=0.0)
    fmu.fmu.enterInitializationMode()
    fmu.fmu.setReal([fmu.vr["theta2_start"], fmu.vr["theta3_start"]], [0.5, -0.1])
    assert fmu.get(["theta2", "theta3_abs"]) == pytest.approx([0.5, 0.4], abs=1e-15)


# -- FMU state ----------------------------------------------------------------------------------
def test_fmu_state_round_trip_and_refusals(plant_cs, native_fmu_dir, tmp_path):
    fmu = plant_cs().init(START)
    for k in range(10):
        fmu.fmu.setReal([fmu.vr["tau1"], fmu.vr["tau2"]], [0.02, 0.1])
        fmu.fmu.doStep(k * 0.01, 0.01)
    saved = fmu.fmu.getFMUstate()
    blob = fmu.fmu.serializeFMUstate(saved)

    def run():
        rows = []
        for k in range(10, 30):
            fmu.fmu.setReal([fmu.vr["tau1"], fmu.vr["tau2"]], [0.02 * math.sin(k), 0.1])
            fmu.fmu.doStep(k * 0.01, 0.01)
            rows.append(fmu.get())
        return rows
    first = run()
    fmu.fmu.setFMUstate(saved)
    second = run()
    restored = fmu.fmu.deSerializeFMUstate(blob)
    fmu.fmu.setFMUstate(restored)
    third = run()
    assert first == second == third
    # Into a fresh instance (different parameters there: the state carries its own).
    other = plant_cs().init({"m2": 0.5})
    state = other.fmu.deSerializeFMUstate(blob)
    other.fmu.setFMUstate(state)
    assert run_on(other) == run_on_copy(fmu, blob)
    fmu.fmu.freeFMUstate(saved)
    # Refused: truncated, corrupted magic, another model's state.
    for bad, why in ((blob[:-8], "size"), (b"X" + bytes(blob[1:]), "magic"),
                     (_reference_state(native_fmu_dir, tmp_path), "another model")):
        with pytest.raises(FMICallException):
            other.fmu.deSerializeFMUstate(bad)
        assert any(why in m for m in other.log.errors()), (why, other.log.errors())
    other.fmu.doStep(0.15, 0.01)     # the refusals changed nothing (the time is still 0.15 s)


def run_on(inst):
    rows = []
    for k in range(10, 15):
        inst.fmu.setReal([inst.vr["tau1"], inst.vr["tau2"]], [0.01, 0.0])
        inst.fmu.doStep(k * 0.01, 0.01)
        rows.append(inst.get())
    return rows


def run_on_copy(inst, blob):
    inst.fmu.setFMUstate(inst.fmu.deSerializeFMUstate(blob))
    return run_on(inst)


def _reference_state(native_fmu_dir, tmp_path):
    from fmpy import extract
    fmu = native_fmu_dir / "WAcrobotReference.fmu"
    ref = Native(fmu, extract(str(fmu), unzipdir=str(tmp_path / "ref")), name="ref").init()
    try:
        return bytes(ref.fmu.serializeFMUstate(ref.fmu.getFMUstate()))
    finally:
        ref.close()


# -- reference source -----------------------------------------------------------------------------
def test_reference_source_matches_lspb_and_the_pythonfmu_reference(native_fmu_dir, fmu_dir):
    from fmpy import simulate_fmu
    start = dict(wheel_end=2.0, wheel_t0=1.0, wheel_duration=6.0, wheel_blend=1.5,
                 arm_start=0.2, arm_end=-0.8, arm_duration=8.0, arm_blend=4.0)
    runs = [simulate_fmu(str(d / "WAcrobotReference.fmu"), stop_time=12.0, step_size=1e-2,
                         output_interval=1e-2, start_values=start)
            for d in (native_fmu_dir, fmu_dir)]
    for name in ("x_ref", "v_ref", "arm_ref", "arm_rate_ref", "theta1_plan", "tau2_ff"):
        np.testing.assert_allclose(runs[0][name], runs[1][name], rtol=0, atol=1e-15)
    from controller.trajectory import LSPB
    lspb = LSPB(0.0, 2.0, 1.0, 6.0, 1.5)
    np.testing.assert_allclose(runs[0]["x_ref"], lspb.evaluate(runs[0]["time"])[0], atol=1e-15)


@pytest.mark.parametrize("start, words", [
    (dict(wheel_blend=6.0), ("wheel trajectory", "blend", "half the duration")),
    (dict(arm_duration=-1.0), ("arm trajectory", "duration", "positive")),
    (dict(mode=4), ("mode = 4",)),
    (dict(mode=3), ("mode = 3 needs the plan table", "plan.csv")),
    (dict(mode=2), ("plan table", "plan.csv")),
])
def test_reference_source_refuses_bad_parameters(native_fmu_dir, tmp_path, start, words):
    from fmpy import extract
    fmu = native_fmu_dir / "WAcrobotReference.fmu"
    ref = Native(fmu, extract(str(fmu), unzipdir=str(tmp_path)), name="ref")
    try:
        ints = {k: v for k, v in start.items() if k == "mode"}
        reals = {k: v for k, v in start.items() if k != "mode"}
        with pytest.raises(FMICallException):
            ref.init(reals, integers=ints)
        text = " ".join(ref.log.errors())
        assert all(w in text for w in words), text
    finally:
        ref.close()
