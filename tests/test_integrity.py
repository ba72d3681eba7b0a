"""Result integrity and hostile input (issue 9): every misuse has a defined outcome.

Each table row is one misuse: what is done, the FMI status or exit code expected, a fragment of
the message expected, and (for the commands) that nothing else changed on disk. The FMI rows
follow the table in docs/importing.md; the command rows the guarantees in docs/scenarios.md.
"""
from __future__ import annotations

import ctypes
import json
import math

import pytest

from scenarios.engine.fmu_log import FmuLog

OK, DISCARD, FATAL = 0, 2, 4


# -- FMI 2.0 state machine of the pythonfmu FMUs -------------------------------------------------
class Raw:
    """One FMU instance driven through the raw FMI functions (statuses, no exceptions)."""

    def __init__(self, fmu_path, unzip_dir, state):
        from fmpy import read_model_description
        from fmpy.fmi2 import FMU2Slave

        md = read_model_description(str(fmu_path))
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.log = FmuLog()
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=str(unzip_dir),
                             modelIdentifier=md.coSimulation.modelIdentifier, instanceName="raw")
        self.fmu.instantiate(callbacks=self.log.callbacks, loggingOn=True)
        self.c, self.dll = self.fmu.component, self.fmu.dll
        if state in ("initialized", "terminated"):
            self.fmu.setupExperiment(startTime=0.0)
            self.fmu.enterInitializationMode()
            self.fmu.exitInitializationMode()
        if state == "terminated":
            self.fmu.terminate()

    def set_real(self, name, value):
        return self.dll.fmi2SetReal(self.c, (ctypes.c_uint * 1)(self.vr[name]), 1,
                                    (ctypes.c_double * 1)(value))

    def set_integer(self, name, value):
        return self.dll.fmi2SetInteger(self.c, (ctypes.c_uint * 1)(self.vr[name]), 1,
                                       (ctypes.c_int * 1)(value))

    def set_boolean(self, name, value):
        return self.dll.fmi2SetBoolean(self.c, (ctypes.c_uint * 1)(self.vr[name]), 1,
                                       (ctypes.c_int * 1)(value))

    def get_real(self, names):
        return self.fmu.getReal([self.vr[n] for n in names])

    def do_step(self, t, h):
        return self.dll.fmi2DoStep(self.c, t, h, 1)

    def restore(self, blob: bytes):
        """fmi2DeSerializeFMUstate then fmi2SetFMUstate; the two statuses."""
        state = ctypes.c_void_p()
        buffer = ctypes.create_string_buffer(blob, len(blob))
        first = self.dll.fmi2DeSerializeFMUstate(self.c, buffer, len(blob), ctypes.byref(state))
        second = self.dll.fmi2SetFMUstate(self.c, state) if first == OK else None
        return first, second

    def own_state(self) -> dict:
        state = self.fmu.getFMUstate()
        data = json.loads(bytes(self.fmu.serializeFMUstate(state)).decode())
        self.fmu.freeFMUstate(state)
        return data

    def free(self):
        self.fmu.freeInstance()


def _edited_state(change):
    def action(fmu):
        state = fmu.own_state()
        change(state)
        return fmu.restore(json.dumps(state).encode())[1]
    return action


def _pop(key):
    return lambda state: state.pop(key)


def _put(key, value):
    return lambda state: state.__setitem__(key, value)


#: (id, FMU, state before, action(fmu) -> status, expected status, message fragment)
FMI_CASES = [
    ("plant-fixed-parameter-after-init", "WAcrobotPlant", "initialized",
     lambda f: f.set_real("m2", 5.0), FATAL, "m2 is a fixed parameter"),
    ("plant-max-substep-after-init", "WAcrobotPlant", "initialized",
     lambda f: f.set_real("max_substep", 1e-4), FATAL, "max_substep is a fixed parameter"),
    ("plant-boolean-parameter-after-init", "WAcrobotPlant", "initialized",
     lambda f: f.set_boolean("wheel_reaction", 1), FATAL, "wheel_reaction is a fixed parameter"),
    ("plant-set-output", "WAcrobotPlant", "initialized",
     lambda f: f.set_real("theta1", 1.0), FATAL, "theta1 has causality output"),
    ("plant-set-output-before-init", "WAcrobotPlant", "instantiated",
     lambda f: f.set_real("energy", 1.0), FATAL, "energy has causality output"),
    ("plant-set-input-after-terminate", "WAcrobotPlant", "terminated",
     lambda f: f.set_real("tau1", 1.0), FATAL, "after fmi2Terminate"),
    ("plant-step-after-terminate", "WAcrobotPlant", "terminated",
     lambda f: f.do_step(0.0, 1e-3), DISCARD, "doStep called after fmi2Terminate"),
    ("plant-step-before-init", "WAcrobotPlant", "instantiated",
     lambda f: f.do_step(0.0, 1e-3), DISCARD, "before exitInitializationMode"),
    ("plant-huge-step", "WAcrobotPlant", "initialized",
     lambda f: f.do_step(0.0, 1e300), DISCARD, "substeps"),
    ("plant-step-of-101-s", "WAcrobotPlant", "initialized",
     lambda f: f.do_step(0.0, 101.0), DISCARD, "the limit is 100000 per step"),
    ("plant-infinite-step", "WAcrobotPlant", "initialized",
     lambda f: f.do_step(0.0, math.inf), DISCARD, "must be positive"),
    ("plant-state-random-bytes", "WAcrobotPlant", "initialized",
     lambda f: f.restore(b"\x00\xff not json")[1], FATAL, "not a serialised FMU state"),
    ("plant-state-foreign-dict", "WAcrobotPlant", "initialized",
     lambda f: f.restore(json.dumps({"theta1": 1.0}).encode())[1], FATAL,
     "not a serialised state of WAcrobotPlant"),
    ("plant-state-json-list", "WAcrobotPlant", "initialized",
     lambda f: f.restore(b"[1, 2, 3]")[1], FATAL, "not a serialised state"),
    ("plant-state-missing-key", "WAcrobotPlant", "initialized",
     _edited_state(_pop("theta2")), FATAL, "missing ['theta2']"),
    ("plant-state-unknown-key", "WAcrobotPlant", "initialized",
     _edited_state(_put("__class__", 1)), FATAL, "unknown ['__class__']"),
    ("plant-state-string-for-real", "WAcrobotPlant", "initialized",
     _edited_state(_put("theta1", "abc")), FATAL, "theta1 = 'abc' is not a valid Real"),
    ("plant-state-nan-for-real", "WAcrobotPlant", "initialized",
     _edited_state(_put("m1", math.nan)), FATAL, "m1 = nan is not a valid Real"),
    ("plant-state-bad-hidden", "WAcrobotPlant", "initialized",
     _edited_state(_put("_x", ["a"] * 6)), FATAL, "hidden state _x"),
    ("plant-state-other-fmu", "WAcrobotPlant", "initialized",
     _edited_state(_put("_wacrobot_fmu_state", "WAcrobotController")), FATAL,
     "not a serialised state of WAcrobotPlant"),
    ("controller-fixed-integer-after-init", "WAcrobotController", "initialized",
     lambda f: f.set_integer("tracked_arm", 2), FATAL, "tracked_arm is a fixed parameter"),
    ("controller-fixed-real-after-init", "WAcrobotController", "initialized",
     lambda f: f.set_real("Q1", 1.0), FATAL, "Q1 is a fixed parameter"),
    ("controller-set-output", "WAcrobotController", "initialized",
     lambda f: f.set_real("tau1", 1.0), FATAL, "tau1 has causality output"),
    ("controller-set-after-terminate", "WAcrobotController", "terminated",
     lambda f: f.set_real("x_ref", 1.0), FATAL, "after fmi2Terminate"),
    ("controller-step-after-terminate", "WAcrobotController", "terminated",
     lambda f: f.do_step(0.0, 1e-3), DISCARD, "after fmi2Terminate"),
    ("controller-overflowing-input", "WAcrobotController", "initialized",
     lambda f: (f.set_real("theta2", 1e306), f.do_step(0.0, 1e-3))[1], DISCARD,
     "non-finite outputs tau1 = inf"),
    ("controller-state-string-for-integer", "WAcrobotController", "initialized",
     _edited_state(_put("tracked_arm", "1")), FATAL, "tracked_arm = '1' is not a valid Integer"),
    ("controller-state-plant-state", "WAcrobotController", "initialized",
     _edited_state(_put("_wacrobot_fmu_state", "WAcrobotPlant")), FATAL,
     "not a serialised state of WAcrobotController"),
]


@pytest.fixture(scope="module")
def unzipped(fmu_dir, tmp_path_factory):
    from fmpy import extract
    return {name: (fmu_dir / f"{name}.fmu",
                   extract(str(fmu_dir / f"{name}.fmu"),
                           unzipdir=str(tmp_path_factory.mktemp(name))))
            for name in ("WAcrobotPlant", "WAcrobotController")}


@pytest.mark.parametrize("case", FMI_CASES, ids=[c[0] for c in FMI_CASES])
def test_fmi_misuse_returns_its_status_with_a_message(case, unzipped):
    _, fmu_name, state, action, expected, fragment = case
    fmu = Raw(*unzipped[fmu_name], state)
    try:
        status = action(fmu)
        assert status == expected, fmu.log.text()
        assert fragment in fmu.log.text(), fmu.log.text()
        if expected == DISCARD and state == "initialized":
            # A refused step keeps the instance usable: a normal step works afterwards.
            fmu.set_real("tau1" if fmu_name == "WAcrobotPlant" else "theta2", 0.0)
            assert fmu.do_step(0.0, 1e-3) == OK, fmu.log.text()
    finally:
        fmu.free()   # freeing after fmi2Fatal is safe (fmu_src.runtime.base)


def test_a_valid_state_still_restores(unzipped):
    fmu = Raw(*unzipped["WAcrobotPlant"], "initialized")
    try:
        fmu.set_real("tau2", 0.3)
        assert fmu.do_step(0.0, 0.01) == OK
        saved = json.dumps(fmu.own_state()).encode()
        before = fmu.get_real(["theta2", "omega2"])
        assert fmu.do_step(0.01, 0.01) == OK
        assert fmu.get_real(["theta2", "omega2"]) != before
        assert fmu.restore(saved) == (OK, OK)
        assert fmu.get_real(["theta2", "omega2"]) == before
    finally:
        fmu.free()


@pytest.mark.parametrize("tau1", [1e3, 1e50, 1e100, 1e150, 1e154, 1e156, 1e200, 1e300])
def test_an_ok_plant_step_always_has_finite_outputs(tau1, unzipped):
    """Held torques of any size: every OK step has finite outputs, a refused one keeps them."""
    outputs = ["theta1", "theta2", "theta3", "omega1", "omega2", "omega3", "theta3_abs", "x",
               "energy"]
    fmu = Raw(*unzipped["WAcrobotPlant"], "initialized")
    try:
        fmu.set_real("tau1", tau1)
        last = fmu.get_real(outputs)
        for k in range(20):
            status = fmu.do_step(k * 0.05, 0.05)
            now = fmu.get_real(outputs)
            if status == OK:
                assert all(map(math.isfinite, now)), now
            else:
                assert status == DISCARD and now == last
                assert "non-finite" in fmu.log.text()
                break
            last = now
    finally:
        fmu.free()
