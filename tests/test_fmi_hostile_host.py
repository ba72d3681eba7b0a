"""The six FMUs under a hostile or sloppy FMI 2.0 host, and the three native FMI 3.0 FMUs under
an FMI 3.0 one (the same misuse plus FMI 3.0's own calls, each case in a fresh process:
tests/fmi3_host.py): cases that are in no issue.

Each row drives one fresh instance through raw FMI calls and states what FMI 2.0 (or our
docs/importing.md) requires: the status of every call, a fragment of the message, and that the
instance is still usable afterwards where the standard lets the host go on. Both flavours run
every row that applies to them; where pythonfmu 0.7 cannot return fmi2Error, the row gives the
status documented in docs/importing.md (fmi2Discard for a refused doStep, fmi2Fatal for a
refused set call).

Sources: FMI 2.0.5 specification, 4.2.2 (``fmi2DoStep``: "At the first call to fmiDoStep after
fmi2ExitInitializationMode was called currentCommunicationPoint must be equal to startTime";
the slave integrates from tc_i to tc_i + hc_i; redoing a step needs fmi2SetFMUState), 2.1.6
(``fmi2SetupExperiment``: "if the environment tries to compute past stopTime the FMU has to
return fmi2Status = fmi2Error"), 2.1.5 (non-empty instance name; log categories are those of
<LogCategories>), 2.1.7 (nvr = 0 is a call like any other); the modelica/Reference-FMUs refuse
a mismatching communication point and a step past the stop time with fmi2Error.
"""
from __future__ import annotations

import ctypes
import json
import math
import struct

import pytest

from scenarios.engine.fmu_log import FmuLog

OK, WARNING, DISCARD, ERROR, FATAL = 0, 1, 2, 3, 4
MODELS = ("WAcrobotPlant", "WAcrobotController", "WAcrobotReference")
H = 1e-3

#: A refused doStep: fmi2Error in the native layer, fmi2Discard in pythonfmu (which has no
#: fmi2Error for doStep, docs/importing.md).
STEP_REFUSED = {"native": ERROR, "pythonfmu": DISCARD}


class Host:
    """One instance of a model, driven with raw FMI calls (statuses, no exceptions)."""

    def __init__(self, fmu_path, unzip_dir, name="host", kind="cs"):
        from fmpy import read_model_description
        from fmpy.fmi2 import FMU2Model, FMU2Slave

        md = read_model_description(str(fmu_path))
        self.md = md
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.outputs = [v.name for v in md.modelVariables if v.causality == "output"]
        self.log = FmuLog()
        cls = FMU2Slave if kind == "cs" else FMU2Model
        self.fmu = cls(guid=md.guid, unzipDirectory=str(unzip_dir), instanceName=name,
                       modelIdentifier=(md.coSimulation or md.modelExchange).modelIdentifier)
        self.fmu.instantiate(callbacks=self.log.callbacks, loggingOn=True)
        self.c, self.dll = self.fmu.component, self.fmu.dll

    # -- the calls, each returning its FMI status ----------------------------------------------
    def setup(self, start=0.0, stop=None):
        return self.dll.fmi2SetupExperiment(self.c, 0, 0.0, start, stop is not None,
                                            0.0 if stop is None else stop)

    def init(self, start=0.0, stop=None):
        statuses = (self.setup(start, stop), self.dll.fmi2EnterInitializationMode(self.c),
                    self.dll.fmi2ExitInitializationMode(self.c))
        assert statuses == (OK, OK, OK), self.log.text()
        return self

    def step(self, t, h=H, no_set_prior=True):
        return self.dll.fmi2DoStep(self.c, t, h, 1 if no_set_prior else 0)

    def outputs_now(self):
        refs = [self.vr[n] for n in self.outputs]
        values = (ctypes.c_double * len(refs))()
        assert self.dll.fmi2GetReal(self.c, (ctypes.c_uint * len(refs))(*refs), len(refs),
                                    values) == OK, self.log.text()
        return list(values)

    def get_state(self):
        state = ctypes.c_void_p()
        assert self.dll.fmi2GetFMUstate(self.c, ctypes.byref(state)) == OK, self.log.text()
        return state

    def serialize(self) -> bytes:
        state = self.get_state()
        size = ctypes.c_size_t()
        assert self.dll.fmi2SerializedFMUstateSize(self.c, state, ctypes.byref(size)) == OK
        buffer = ctypes.create_string_buffer(size.value)
        assert self.dll.fmi2SerializeFMUstate(self.c, state, buffer, size.value) == OK
        assert self.dll.fmi2FreeFMUstate(self.c, ctypes.byref(state)) == OK
        return bytes(buffer.raw)

    def restore(self, blob: bytes):
        """(status of fmi2DeSerializeFMUstate, status of fmi2SetFMUstate or None)."""
        state = ctypes.c_void_p()
        buffer = ctypes.create_string_buffer(blob, len(blob))
        first = self.dll.fmi2DeSerializeFMUstate(self.c, buffer, len(blob), ctypes.byref(state))
        return first, (self.dll.fmi2SetFMUstate(self.c, state) if first == OK else None)

    def free(self):
        self.fmu.freeInstance()


@pytest.fixture(scope="module")
def unzipped(fmu_dir, native_fmu_dir, tmp_path_factory):
    from fmpy import extract
    found = {}
    for flavour, folder in (("pythonfmu", fmu_dir), ("native", native_fmu_dir)):
        for model in MODELS:
            path = folder / f"{model}.fmu"
            found[flavour, model] = (path, extract(str(path), unzipdir=str(
                tmp_path_factory.mktemp(f"{flavour}_{model}"))))
    return found


# -- communication points and the stop time -------------------------------------------------------
def _first_step_not_at_start(host, flavour):
    host.init()
    return [(host.step(5.0), STEP_REFUSED[flavour]), (host.step(0.0), OK)]


def _gap(host, flavour):
    host.init()
    return [(host.step(0.0), OK), (host.step(0.5), STEP_REFUSED[flavour]), (host.step(H), OK)]


def _going_back_without_set_state(host, flavour):
    host.init()
    return [(host.step(0.0), OK), (host.step(H), OK), (host.step(0.0), STEP_REFUSED[flavour]),
            (host.step(2 * H), OK)]


def _repeating_a_step_announced_as_redoable(host, flavour):
    # noSetFMUStatePriorToCurrentPoint = false only permits a later fmi2SetFMUstate; it does
    # not let the host redo the step without one.
    host.init()
    return [(host.step(0.0, no_set_prior=False), OK),
            (host.step(0.0, no_set_prior=False), STEP_REFUSED[flavour]),
            (host.step(H, no_set_prior=False), OK)]


def _start_time_3(host, flavour):
    host.init(start=3.0)
    return [(host.step(0.0), STEP_REFUSED[flavour]), (host.step(3.0), OK),
            (host.step(3.0 + H), OK)]


def _accumulated_master_time(host, flavour):
    # A master computing t = t0 + k h (ours, fmpy's) and an FMU adding steps differ by ulps.
    host.init(start=0.1)
    return [(host.step(0.1 + k * 0.1, 0.1), OK) for k in range(30)]


def _past_stop_time(host, flavour):
    host.init(start=0.0, stop=1.0)
    return [(host.step(0.0, 0.995), OK), (host.step(0.995, 0.01), STEP_REFUSED[flavour]),
            (host.step(0.995, 0.005), OK)]   # ending exactly at the stop time is allowed


def _set_state_then_redo(host, flavour):
    # The legal way back: fmi2SetFMUstate restores the time with everything else.
    host.init()
    assert host.step(0.0) == OK
    saved = host.get_state()
    statuses = [(host.step(H), OK), (host.dll.fmi2SetFMUstate(host.c, saved), OK),
                (host.step(H), OK), (host.step(3 * H), STEP_REFUSED[flavour])]
    host.dll.fmi2FreeFMUstate(host.c, ctypes.byref(saved))
    return statuses


def _serialized_state_carries_its_time(host, flavour):
    host.init()
    assert host.step(0.0) == OK and host.step(H) == OK
    blob = host.serialize()
    assert host.step(2 * H) == OK
    return [(host.restore(blob), (OK, OK)), (host.step(3 * H), STEP_REFUSED[flavour]),
            (host.step(2 * H), OK)]


# -- the initialisation calls outside their state -------------------------------------------------
def _again_mid_run(call):
    """setupExperiment / enter / exitInitializationMode in step mode: FMI 2.0 forbids them; the
    pythonfmu plant once re-initialised silently (back to its start state, fmi2OK)."""
    def action(host, flavour):
        host.init()
        assert host.step(0.0, 0.01) == OK
        before = host.outputs_now()
        status = {"setup": lambda: host.setup(5.0),
                  "enter": lambda: host.dll.fmi2EnterInitializationMode(host.c),
                  "exit": lambda: host.dll.fmi2ExitInitializationMode(host.c)}[call]()
        if flavour == "pythonfmu":   # fmi2Fatal: the host may only free the instance now
            return [(status, FATAL)]
        return [(status, ERROR), (host.outputs_now() == before, True), (host.step(0.01), OK)]
    return action


def _bad_experiment(start, stop):
    def action(host, flavour):
        return [(host.setup(start, stop), {"native": ERROR, "pythonfmu": FATAL}[flavour])]
    return action


_NOT_IN_STEP_MODE = {"native": "is not allowed in state step mode",
                     "pythonfmu": "is only allowed after fmi2Instantiate or fmi2Reset"}


def _state_saved_in_initialisation_mode(host, flavour):
    # The state carries the state machine: restored, the instance is in initialisation mode
    # again and leaves it as usual (the pythonfmu flags once stayed those of the later state).
    host.setup()
    host.dll.fmi2EnterInitializationMode(host.c)
    saved = host.get_state()
    statuses = [(host.dll.fmi2ExitInitializationMode(host.c), OK), (host.step(0.0), OK),
                (host.dll.fmi2SetFMUstate(host.c, saved), OK),
                (host.dll.fmi2ExitInitializationMode(host.c), OK), (host.step(0.0), OK)]
    host.dll.fmi2FreeFMUstate(host.c, ctypes.byref(saved))
    return statuses


# -- getters and setters ------------------------------------------------------------------------
_GETTERS = ("fmi2GetReal", "fmi2GetInteger", "fmi2GetBoolean", "fmi2GetString")
_SETTERS = ("fmi2SetReal", "fmi2SetInteger", "fmi2SetBoolean", "fmi2SetString")


def _no_values(host, flavour):
    # nvr = 0 with NULL arrays is legal in initialisation and step mode (native: every call of
    # the state's mask; pythonfmu: getReal's fast path once failed here with fmi2Fatal).
    host.setup()
    host.dll.fmi2EnterInitializationMode(host.c)
    statuses = [(getattr(host.dll, f)(host.c, None, 0, None), OK) for f in _GETTERS + _SETTERS]
    host.dll.fmi2ExitInitializationMode(host.c)
    statuses += [(getattr(host.dll, f)(host.c, None, 0, None), OK) for f in _GETTERS + _SETTERS]
    return statuses + [(host.step(0.0), OK)]


def _set_string_after_terminate(host, flavour):
    host.init()
    host.dll.fmi2Terminate(host.c)
    status = host.dll.fmi2SetString(host.c, None, 0, None)
    return [(status, {"native": ERROR, "pythonfmu": FATAL}[flavour])]


# -- documented differences between the flavours (docs/importing.md, the misuse table) -----------
def _documented(call, native, pythonfmu):
    """One call whose status docs/importing.md gives per flavour (pythonfmu's limits)."""
    def action(host, flavour):
        first_real = next(v.valueReference for v in host.md.modelVariables if v.type == "Real")
        calls = {
            "terminate-twice": lambda: (host.init(), host.dll.fmi2Terminate(host.c),
                                        host.dll.fmi2Terminate(host.c))[-1],
            "get-before-init": lambda: host.dll.fmi2GetReal(
                host.c, (ctypes.c_uint * 1)(first_real), 1, (ctypes.c_double * 1)()),
            "unknown-value-reference": lambda: (host.init(), host.dll.fmi2GetReal(
                host.c, (ctypes.c_uint * 1)(99999), 1, (ctypes.c_double * 1)()))[-1],
            "getBoolean-on-a-real": lambda: (host.init(), host.dll.fmi2GetBoolean(
                host.c, (ctypes.c_uint * 1)(first_real), 1, (ctypes.c_int * 1)()))[-1],
            "unknown-log-category": lambda: host.dll.fmi2SetDebugLogging(
                host.c, 1, 1, (ctypes.c_char_p * 1)(b"logEverything")),
        }
        return [(calls[call](), {"native": native, "pythonfmu": pythonfmu}[flavour])]
    return action


def _said_why(host, status):
    """``status`` if the call it came from logged an error of its own, else ("silent", it)."""
    said = len(host.log.errors()) > host.errors_seen
    host.errors_seen = len(host.log.errors())
    return status if said else ("silent", status)


def _null_arrays(host, flavour):
    """(native) NULL where the standard wants an array (nvr > 0) or a pointer to write to:
    fmi2Error, each with its own message; NULL with nvr = 0 is a call like any other."""
    host.init()
    host.errors_seen = len(host.log.errors())
    dll, c = host.dll, host.c
    one = (ctypes.c_uint * 1)(next(v.valueReference for v in host.md.modelVariables
                                   if v.causality == "parameter" and v.type == "Real"))
    state = host.get_state()
    blob = ctypes.create_string_buffer(64)
    results = [(_said_why(host, dll.fmi2GetReal(c, one, 1, None)), ERROR),
               (_said_why(host, dll.fmi2SetReal(c, one, 1, None)), ERROR),
               (_said_why(host, dll.fmi2GetInteger(c, None, 1, (ctypes.c_int * 1)())), ERROR),
               (_said_why(host, dll.fmi2SerializedFMUstateSize(c, state, None)), ERROR),
               (_said_why(host, dll.fmi2DeSerializeFMUstate(c, blob, 64, None)), ERROR),
               (_said_why(host, dll.fmi2SetFMUstate(c, None)), ERROR),
               (dll.fmi2GetReal(c, None, 0, None), OK), (host.step(0.0), OK)]
    dll.fmi2FreeFMUstate(c, ctypes.byref(state))
    return results


def _invalid_parameter_named_by_the_call(host, flavour):
    """(native) A parameter the model refuses: the message names the call that refused it
    (fmi2ExitInitializationMode), not only the instance."""
    assert host.setup() == OK and host.dll.fmi2EnterInitializationMode(host.c) == OK
    if "m1" in host.vr:   # plant, controller: a mass must be positive
        assert host.dll.fmi2SetReal(host.c, (ctypes.c_uint * 1)(host.vr["m1"]), 1,
                                    (ctypes.c_double * 1)(-1.0)) == OK
    else:                 # reference: no such mode
        assert host.dll.fmi2SetInteger(host.c, (ctypes.c_uint * 1)(host.vr["mode"]), 1,
                                       (ctypes.c_int * 1)(99)) == OK
    return [(host.dll.fmi2ExitInitializationMode(host.c), ERROR)]


#: (id, action(host, flavour) -> [(status, expected)], message fragment or None, flavours)
CASES = [
    ("first-step-not-at-start-time", _first_step_not_at_start, "is not the FMU's time", None),
    ("gap-between-steps", _gap, "is not the FMU's time 0.001", None),
    ("going-back-without-setFMUstate", _going_back_without_set_state, "going back", None),
    ("redo-without-setFMUstate", _repeating_a_step_announced_as_redoable,
     "is not the FMU's time", None),
    ("start-time-3-s", _start_time_3, "is not the FMU's time 3", None),
    ("master-time-t0-plus-k-h", _accumulated_master_time, None, None),
    ("step-past-stop-time", _past_stop_time, "past the stop time 1", None),
    ("setFMUstate-then-redo", _set_state_then_redo, "is not the FMU's time", None),
    ("state-saved-in-initialisation-mode", _state_saved_in_initialisation_mode, None, None),
    ("serialized-state-carries-its-time", _serialized_state_carries_its_time,
     "is not the FMU's time 0.002", None),
    ("setupExperiment-mid-run", _again_mid_run("setup"), _NOT_IN_STEP_MODE, None),
    ("enterInitializationMode-mid-run", _again_mid_run("enter"), _NOT_IN_STEP_MODE, None),
    ("exitInitializationMode-mid-run", _again_mid_run("exit"),
     {"native": "is not allowed in state step mode",
      "pythonfmu": "called outside initialisation mode"}, None),
    ("stop-time-before-start-time", _bad_experiment(1.0, 0.5), "stop >= start", None),
    ("start-time-nan", _bad_experiment(math.nan, None), "stop >= start", None),
    ("nvr-0-getters-and-setters", _no_values, None, None),
    ("terminate-twice", _documented("terminate-twice", ERROR, OK), None, None),
    ("get-before-initialisation", _documented("get-before-init", ERROR, OK), None, None),
    ("unknown-value-reference", _documented("unknown-value-reference", ERROR, FATAL),
     {"native": "unknown value reference 99999", "pythonfmu": "99999"}, None),
    ("getBoolean-on-a-real", _documented("getBoolean-on-a-real", ERROR, FATAL),
     {"native": "is not of type Boolean (it is a Real)",
      "pythonfmu": "is not of type Boolean"}, None),
    ("unknown-log-category", _documented("unknown-log-category", ERROR, OK),
     {"native": "unknown log category", "pythonfmu": None}, None),
    ("setString-after-terminate", _set_string_after_terminate, None, None),
    ("null-arrays-and-pointers", _null_arrays, "value array is NULL for 1 value references",
     "native"),
    ("invalid-parameter-named-by-the-call", _invalid_parameter_named_by_the_call,
     "fmi2ExitInitializationMode: invalid parameters", "native"),
]

PARAMS = [pytest.param(case, flavour, model, id=f"{case[0]}-{flavour}-{model}")
          for case in CASES for flavour in ("native", "pythonfmu") if case[3] in (None, flavour)
          for model in MODELS]


@pytest.mark.parametrize("case, flavour, model", PARAMS)
def test_hostile_call_sequence_gets_the_standard_answer(case, flavour, model, unzipped):
    _, action, fragment, _ = case
    host = Host(*unzipped[flavour, model])
    try:
        results = action(host, flavour)
        got = [status for status, _ in results]
        assert got == [expected for _, expected in results], host.log.text()
        if isinstance(fragment, dict):
            fragment = fragment[flavour]
        if fragment:
            assert fragment in host.log.text(), host.log.text()
        else:
            assert not host.log.errors() or FATAL in got or ERROR in got, host.log.text()
    finally:
        host.free()


@pytest.mark.parametrize("flavour", ("native", "pythonfmu"))
def test_refused_step_changes_nothing(flavour, unzipped):
    """A refused gap leaves outputs and time as they were: the next correct step equals the
    step of an instance that never saw the bad call."""
    bad, good = (Host(*unzipped[flavour, "WAcrobotReference"], name=n) for n in ("bad", "good"))
    try:
        for host in (bad, good):
            host.init()
            assert host.step(0.0, 0.5) == OK
        before = bad.outputs_now()
        assert bad.step(2.0, 0.5) == STEP_REFUSED[flavour]
        assert bad.outputs_now() == before
        assert bad.step(0.5, 0.5) == OK and good.step(0.5, 0.5) == OK
        assert bad.outputs_now() == good.outputs_now()
        # x_ref of the default LSPB (0 -> 1.5 m over 10 s, 2 s blends) at t = 1 s, by hand:
        # a = 1.5 / (2 * 8) m/s2 in the blend, x = a t^2 / 2.
        assert bad.outputs_now()[0] == pytest.approx(1.5 / 16 / 2, abs=1e-15)
    finally:
        bad.free()
        good.free()


@pytest.mark.parametrize("flavour", ("native", "pythonfmu"))
@pytest.mark.parametrize("model", MODELS)
def test_empty_instance_name_is_refused(flavour, model, unzipped):
    """FMI 2.0 2.1.5: the instance name must be non-empty. Both flavours refuse it (NULL)."""
    from fmpy.fmi2 import FMU2Slave
    path, unzip_dir = unzipped[flavour, model]
    host = Host(path, unzip_dir, name="probe")   # for the model description only
    host.free()
    log = FmuLog()
    fmu = FMU2Slave(guid=host.md.guid, unzipDirectory=str(unzip_dir), instanceName="",
                    modelIdentifier=model)
    with pytest.raises(Exception, match="Failed to instantiate"):
        fmu.instantiate(callbacks=log.callbacks, loggingOn=True)
    assert "instance name" in log.text(), log.text()


# -- native only: tampered FMU states, log categories, Model Exchange before initialisation ------
#: Byte offsets in a native FMU state (fmi_layer.c StateHeader): machine state, then the times;
#: the Real values start after the 128-byte header, 8 bytes per value reference.
_STATE_FIELD, _TIME_FIELD, _VALUES = 96, 112, 128


def _patched(blob, offset, fmt, value):
    return blob[:offset] + struct.pack(fmt, value) + blob[offset + struct.calcsize(fmt):]


@pytest.mark.parametrize("model, parameter, fragment", [
    ("WAcrobotPlant", "m1", "m1 = -1 kg must be positive"),
    ("WAcrobotController", "m1", "m1 = -1 kg must be positive"),
    ("WAcrobotReference", "wheel_duration", "LSPB duration = -1 s must be positive")])
def test_native_state_with_an_invalid_parameter_is_refused_and_changes_nothing(
        model, parameter, fragment, unzipped):
    host = Host(*unzipped["native", model]).init()
    try:
        assert host.step(0.0) == OK
        blob = host.serialize()
        offset = _VALUES + 8 * host.vr[parameter]
        assert struct.unpack_from("d", blob, offset)[0] > 0.0
        before = host.outputs_now()
        assert host.restore(_patched(blob, offset, "d", -1.0)) == (OK, ERROR)
        assert fragment in host.log.text(), host.log.text()
        assert host.outputs_now() == before
        assert host.step(H) == OK          # still at t = 1 ms, still stepping
    finally:
        host.free()


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("field, fmt, value, fragment", [
    (_STATE_FIELD, "I", 1 << 2, "inconsistent"),       # step mode, but never initialised
    (_TIME_FIELD, "d", math.nan, "malformed bookkeeping"),
    (_TIME_FIELD + 8, "d", math.inf, "malformed bookkeeping"),
])
def test_native_state_with_tampered_bookkeeping_is_refused(model, field, fmt, value, fragment,
                                                           unzipped):
    host = Host(*unzipped["native", model])
    try:
        blob = host.serialize()              # instantiated, not initialised
        assert host.restore(_patched(blob, field, fmt, value)) == (ERROR, None)
        assert fragment in host.log.text(), host.log.text()
        assert host.restore(blob) == (OK, OK)
    finally:
        host.free()


def test_native_plant_state_whose_model_data_disagree_is_refused(unzipped):
    host = Host(*unzipped["native", "WAcrobotPlant"])
    try:
        blob = host.serialize()               # instantiated: the model data block is all zeros
        tampered = _patched(_patched(blob, _STATE_FIELD, "I", 1 << 2), _STATE_FIELD + 4, "i", 1)
        assert host.restore(tampered) == (OK, ERROR)
        assert "do not match" in host.log.text(), host.log.text()
    finally:
        host.free()


@pytest.mark.parametrize("model", MODELS)
def test_native_debug_logging_refuses_unknown_categories(model, unzipped):
    host = Host(*unzipped["native", model])
    try:
        known = (ctypes.c_char_p * 2)(b"logAll", b"logStatusError")
        assert host.dll.fmi2SetDebugLogging(host.c, 1, 2, known) == OK
        unknown = (ctypes.c_char_p * 2)(b"logAll", b"logEverything")
        assert host.dll.fmi2SetDebugLogging(host.c, 1, 2, unknown) == ERROR
        assert 'unknown log category "logEverything"' in host.log.text()
        assert host.dll.fmi2SetDebugLogging(host.c, 1, 1, None) == ERROR
        assert host.dll.fmi2SetDebugLogging(host.c, 0, 0, None) == OK
    finally:
        host.free()


def test_native_me_directional_derivative_needs_initialisation(unzipped):
    """Before a successful fmi2ExitInitializationMode the model has no parameters in use: the
    call once returned fmi2OK with NaN."""
    from fmpy.fmi1 import FMICallException
    path, unzip_dir = unzipped["native", "WAcrobotPlant"]
    host = Host(path, unzip_dir, kind="me")
    unknown, known = [host.vr["der(omega2)"]], [host.vr["theta2"]]
    try:
        host.setup()
        host.fmu.enterInitializationMode()
        with pytest.raises(FMICallException) as info:
            host.fmu.getDirectionalDerivative(unknown, known, [1.0])
        assert info.value.status == ERROR
        host.fmu.setReal([host.vr["m2"]], [-1.0])
        with pytest.raises(FMICallException):
            host.fmu.exitInitializationMode()              # -> error state
        with pytest.raises(FMICallException) as info:
            host.fmu.getDirectionalDerivative(unknown, known, [1.0])
        assert info.value.status == ERROR
        assert "parameters not validated yet" in host.log.text()
        host.fmu.reset()
        host.init()
        (value,) = host.fmu.getDirectionalDerivative(unknown, known, [1.0])
        assert math.isfinite(value) and value != 0.0       # gravity: d omega2' / d theta2
    finally:
        host.free()


def test_pythonfmu_state_carries_its_time(unzipped):
    """The pythonfmu state (JSON) holds the simulation time like the native one."""
    host = Host(*unzipped["pythonfmu", "WAcrobotPlant"]).init(start=0.25)
    try:
        assert host.step(0.25) == OK
        assert json.loads(host.serialize())["_time"] == 0.25 + H
    finally:
        host.free()


@pytest.mark.parametrize("flavour", ("native", "pythonfmu"))
@pytest.mark.parametrize("model, parameter, driven", [("WAcrobotPlant", "m3", "tau2"),
                                                      ("WAcrobotController", "R2", "theta2")])
def test_two_instances_in_one_process_stay_independent(flavour, model, parameter, driven,
                                                       unzipped):
    """Interleaved calls on two instances of one FMU with different parameters: each gives
    exactly the trace of an instance run alone (no shared state in the binary or the slave)."""
    def run(hosts):
        for k in range(20):
            for host in hosts:
                host.dll.fmi2SetReal(host.c, (ctypes.c_uint * 1)(host.vr[driven]), 1,
                                     (ctypes.c_double * 1)(0.05 * math.sin(k)))
                assert host.step(k * 0.01, 0.01) == OK, host.log.text()
        return [host.outputs_now() for host in hosts]

    def opened(name, value):
        host = Host(*unzipped[flavour, model], name=name)
        host.setup()
        host.dll.fmi2EnterInitializationMode(host.c)
        host.dll.fmi2SetReal(host.c, (ctypes.c_uint * 1)(host.vr[parameter]), 1,
                             (ctypes.c_double * 1)(value))
        assert host.dll.fmi2ExitInitializationMode(host.c) == OK, host.log.text()
        return host

    first, second = opened("first", 0.72), opened("second", 1.5)
    alone_first, alone_second = opened("alone1", 0.72), opened("alone2", 1.5)
    try:
        together = run([first, second])
        assert together == run([alone_first]) + run([alone_second])
        assert together[0] != together[1]
    finally:
        for host in (first, second, alone_first, alone_second):
            host.free()


def test_native_me_plant_refuses_wrong_sizes_and_answers_the_event_calls(unzipped):
    """Model Exchange calls with wrong array lengths are fmi2Error (nothing read past the
    arrays), the event interface of a model without events answers 'nothing happens'."""
    from fmpy.fmi2 import fmi2EventInfo
    path, unzip_dir = unzipped["native", "WAcrobotPlant"]
    host = Host(path, unzip_dir, kind="me")
    d, c = host.dll, ctypes.c_void_p(host.c)
    seven = (ctypes.c_double * 7)(0.0, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0)
    try:
        host.init()
        info = fmi2EventInfo()
        assert d.fmi2NewDiscreteStates(c, ctypes.byref(info)) == OK
        assert (info.newDiscreteStatesNeeded, info.terminateSimulation,
                info.nextEventTimeDefined) == (0, 0, 0)
        assert d.fmi2EnterContinuousTimeMode(c) == OK
        assert d.fmi2SetContinuousStates(c, seven, 5) == ERROR
        assert d.fmi2SetContinuousStates(c, seven, 7) == ERROR
        assert "5 states given, the model has 6" in host.log.text()
        assert d.fmi2SetContinuousStates(c, seven, 6) == OK
        derivatives = (ctypes.c_double * 7)()
        assert d.fmi2GetDerivatives(c, derivatives, 5) == ERROR
        assert d.fmi2GetDerivatives(c, derivatives, 6) == OK
        assert derivatives[:3] == [0.0, 0.0, 0.0] and derivatives[4] > 0.0   # at rest, tilted
        assert d.fmi2GetEventIndicators(c, None, 0) == OK
        assert d.fmi2GetEventIndicators(c, derivatives, 1) == ERROR
        d.fmi2SetTime.argtypes = [ctypes.c_void_p, ctypes.c_double]
        assert d.fmi2SetTime(c, math.nan) == ERROR
        assert d.fmi2SetTime(c, -1.0) == OK          # integrators step back after a rejection
        enter, stop = ctypes.c_int(7), ctypes.c_int(7)
        assert d.fmi2CompletedIntegratorStep(c, 1, ctypes.byref(enter), ctypes.byref(stop)) == OK
        assert (enter.value, stop.value) == (0, 0)
    finally:
        host.free()


@pytest.mark.parametrize("flavour", ("native", "pythonfmu"))
@pytest.mark.parametrize("model", MODELS)
def test_reset_restores_the_start_values(flavour, model, unzipped):
    """FMI 2.0 2.1.6: after fmi2Reset 'all variables have their default values': a parameter
    set before the first run is back at its start value and the second run equals the run of
    a fresh instance."""
    used = Host(*unzipped[flavour, model], name="used")
    fresh = Host(*unzipped[flavour, model], name="fresh")
    parameter = next(v for v in used.md.modelVariables
                     if v.causality == "parameter" and v.type == "Real" and float(v.start) > 0)
    ref = (ctypes.c_uint * 1)(parameter.valueReference)
    try:
        used.setup()
        used.dll.fmi2EnterInitializationMode(used.c)
        used.dll.fmi2SetReal(used.c, ref, 1, (ctypes.c_double * 1)(float(parameter.start) * 1.1))
        used.dll.fmi2ExitInitializationMode(used.c)
        for k in range(5):
            assert used.step(k * 0.01, 0.01) == OK
        assert used.dll.fmi2Reset(used.c) == OK
        for host in (used, fresh):
            host.init()
            for k in range(5):
                assert host.step(k * 0.01, 0.01) == OK
        value = (ctypes.c_double * 1)()
        assert used.dll.fmi2GetReal(used.c, ref, 1, value) == OK
        assert value[0] == float(parameter.start)
        assert used.outputs_now() == fresh.outputs_now()
    finally:
        used.free()
        fresh.free()


@pytest.mark.parametrize("flavour", ("native", "pythonfmu"))
def test_fmu_state_pointer_of_another_model_is_refused(flavour, unzipped):
    """A state pointer of the plant handed to a controller instance (both of one flavour, one
    process): refused, the controller is unchanged (native: fmi2Error; pythonfmu: fmi2Fatal)."""
    plant = Host(*unzipped[flavour, "WAcrobotPlant"], name="plant").init()
    controller = Host(*unzipped[flavour, "WAcrobotController"], name="controller").init()
    try:
        state = plant.get_state()
        status = controller.dll.fmi2SetFMUstate(controller.c, state)
        assert status == {"native": ERROR, "pythonfmu": FATAL}[flavour]
        assert ("another model" if flavour == "native" else "not a state of WAcrobotController") \
            in controller.log.text(), controller.log.text()
        plant.dll.fmi2FreeFMUstate(plant.c, ctypes.byref(state))
        if flavour == "native":
            assert controller.step(0.0) == OK
    finally:
        plant.free()
        controller.free()


# -- FMI 3.0: the same misuse, and FMI 3.0's own calls, each in a fresh process ----------------
def _fmi3_host_module():
    import importlib.util
    from pathlib import Path
    path = Path(__file__).with_name("fmi3_host.py")
    spec = importlib.util.spec_from_file_location("fmi3_host", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


FMI3_HOST = _fmi3_host_module()
FMI3_PARAMS = [pytest.param(case, model, id=f"fmi3-{case}-{model}")
               for case, (_, _, models) in FMI3_HOST.CASES.items()
               for model in (models or MODELS)]


@pytest.fixture(scope="module")
def fmi3_unzipped(native_fmi3_fmu_dir, tmp_path_factory):
    from fmpy import extract, read_model_description
    found = {}
    for model in MODELS:
        path = native_fmi3_fmu_dir / f"{model}.fmu"
        unzip = extract(str(path), unzipdir=str(tmp_path_factory.mktemp(f"fmi3_{model}")))
        found[model] = (f"{unzip}/binaries/x86_64-linux/{model}.so",
                        read_model_description(str(path)).guid, f"{unzip}/resources")
    return found


@pytest.mark.parametrize("case, model", FMI3_PARAMS)
def test_fmi3_hostile_call_gets_a_defined_status_and_a_message(case, model, fmi3_unzipped):
    """Every FMI 3.0 case in its own process (a crash of the FMU cannot hide behind another
    case): each call's status (or value) is the one expected, never a crash, and the FMU said
    why (the fragment is in one of its log messages)."""
    import subprocess
    import sys
    binary, token, resources = fmi3_unzipped[model]
    proc = subprocess.run([sys.executable, str(FMI3_HOST.__file__), case, binary, token,
                           resources], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, (proc.returncode, proc.stderr[-2000:])
    result = json.loads(proc.stdout)
    for i, (got, expected) in enumerate(result["checks"]):
        assert got == expected, (i, got, expected, result["log"])
    statuses = [got for got, _ in result["checks"] if isinstance(got, int)]
    if any(s >= ERROR for s in statuses) or result["fragment"]:
        refusals = [m for status, m in result["log"] if status >= DISCARD]
        assert refusals, result["log"]                   # every refusal is explained
    if result["fragment"]:
        assert any(result["fragment"] in m for _, m in result["log"]), result["log"]
