"""A hostile FMI 3.0 host in plain ctypes: one misuse case per process.

``python tests/fmi3_host.py CASE BINARY TOKEN RESOURCES`` instantiates the FMU of BINARY (its
instantiation token TOKEN, resources folder RESOURCES), runs CASE and prints one JSON object:
``checks`` (pairs [got, expected] of FMI statuses or values), ``log`` (the FMU's messages as
[status, text]) and ``fragment`` (text one of the messages must contain, or null). A crash of
the FMU shows as a dead process; tests/test_fmi_hostile_host.py runs every case in a fresh one.
Only ctypes and the standard library: nothing of fmpy or the project is loaded beside the FMU.
"""
from __future__ import annotations

import ctypes
import json
import math
import struct
import sys
import xml.etree.ElementTree as ET
from ctypes import POINTER, c_bool, c_char_p, c_double, c_int, c_int32, c_size_t, c_uint32, c_void_p
from pathlib import Path

OK, WARNING, DISCARD, ERROR, FATAL = 0, 1, 2, 3, 4
H = 1e-3
LOGGER = ctypes.CFUNCTYPE(None, c_void_p, c_int, c_char_p, c_char_p)

_VR = POINTER(c_uint32)
_PROTOTYPES = {
    "fmi3InstantiateCoSimulation": (c_void_p, [c_char_p, c_char_p, c_char_p, c_bool, c_bool,
                                               c_bool, c_bool, _VR, c_size_t, c_void_p, LOGGER,
                                               c_void_p]),
    "fmi3InstantiateModelExchange": (c_void_p, [c_char_p, c_char_p, c_char_p, c_bool, c_bool,
                                                c_void_p, LOGGER]),
    "fmi3InstantiateScheduledExecution": (c_void_p, [c_char_p, c_char_p, c_char_p, c_bool,
                                                     c_bool, c_void_p, LOGGER, c_void_p,
                                                     c_void_p, c_void_p]),
    "fmi3FreeInstance": (None, [c_void_p]),
    "fmi3EnterInitializationMode": (c_int, [c_void_p, c_bool, c_double, c_double, c_bool,
                                            c_double]),
    "fmi3DoStep": (c_int, [c_void_p, c_double, c_double, c_bool, POINTER(c_bool),
                           POINTER(c_bool), POINTER(c_bool), POINTER(c_double)]),
    "fmi3GetFloat64": (c_int, [c_void_p, _VR, c_size_t, POINTER(c_double), c_size_t]),
    "fmi3SetFloat64": (c_int, [c_void_p, _VR, c_size_t, POINTER(c_double), c_size_t]),
    "fmi3GetBoolean": (c_int, [c_void_p, _VR, c_size_t, POINTER(c_bool), c_size_t]),
    "fmi3SetDebugLogging": (c_int, [c_void_p, c_bool, c_size_t, POINTER(c_char_p)]),
    "fmi3SetTime": (c_int, [c_void_p, c_double]),
}


class Host:
    """One FMI 3.0 instance driven with raw calls (statuses, never exceptions)."""

    def __init__(self, binary, token, resources, kind="cs", name="host", event_mode=False,
                 early_return=False, required=()):
        self.dll = ctypes.CDLL(str(binary))
        self.log = []
        self.logger = LOGGER(lambda env, status, category, message: self.log.append(
            [status, (message or b"").decode("utf-8", "replace")]))
        self.token, self.resources = token, resources
        self.md = ET.parse(Path(resources).parent / "modelDescription.xml").getroot()
        self.vr = {v.get("name"): int(v.get("valueReference")) for v in
                   self.md.find("ModelVariables")}
        self.variables = {v.get("name"): v for v in self.md.find("ModelVariables")}
        if kind == "cs":
            req = (c_uint32 * max(len(required), 1))(*required)
            self.c = self.f("fmi3InstantiateCoSimulation")(
                name.encode(), token.encode(), resources.encode(), False, True, event_mode,
                early_return, req, len(required), None, self.logger, None)
        else:
            self.c = self.f("fmi3InstantiateModelExchange")(
                name.encode(), token.encode(), resources.encode(), False, True, None,
                self.logger)

    def f(self, name):
        """The exported function ``name`` (with its prototype where the call needs one)."""
        function = getattr(self.dll, name)
        restype, argtypes = _PROTOTYPES.get(name, (c_int, None))
        function.restype = restype
        if argtypes is not None:
            function.argtypes = argtypes
        return function

    def call(self, name, *args):
        """``name(instance, *args)``; without a prototype every argument must be a ctypes
        object of the C type (a bare Python int would be passed as a 32-bit int)."""
        return self.f(name)(c_void_p(self.c), *args)

    # -- the calls of a run ---------------------------------------------------------------------
    def enter(self, start=0.0, stop=None):
        return self.call("fmi3EnterInitializationMode", False, 0.0, start, stop is not None,
                         0.0 if stop is None else stop)

    def init(self, start=0.0, stop=None):
        statuses = (self.enter(start, stop), self.call("fmi3ExitInitializationMode"))
        assert statuses == (OK, OK), self.log
        return self

    def step(self, t, h=H):
        self.flags = [c_bool(), c_bool(), c_bool()]   # event handling, terminate, early return
        self.last = c_double()
        status = self.call("fmi3DoStep", t, h, True, *map(ctypes.byref, self.flags),
                           ctypes.byref(self.last))
        self.flags = [f.value for f in self.flags]
        return status

    def get(self, names, n_values=None):
        vrs = (c_uint32 * len(names))(*[self.vr[n] for n in names])
        out = (c_double * max(len(names), n_values or 0))()
        status = self.call("fmi3GetFloat64", vrs, len(names), out,
                           len(names) if n_values is None else n_values)
        return status, list(out)[:len(names)]

    def set(self, names, values):
        vrs = (c_uint32 * len(names))(*[self.vr[n] for n in names])
        return self.call("fmi3SetFloat64", vrs, len(names), (c_double * len(values))(*values),
                         len(values))

    def names(self, causality, element="Float64", variability=None):
        return [n for n, v in self.variables.items() if v.get("causality") == causality
                and v.tag == element and (variability is None
                                          or v.get("variability") == variability)]

    def outputs(self):
        return self.get(self.names("output"))[1]

    def serialize(self) -> bytes:
        state = c_void_p()
        assert self.call("fmi3GetFMUState", ctypes.byref(state)) == OK, self.log
        size = c_size_t()
        assert self.call("fmi3SerializedFMUStateSize", state, ctypes.byref(size)) == OK
        buffer = ctypes.create_string_buffer(size.value)
        assert self.call("fmi3SerializeFMUState", state, buffer, size) == OK
        assert self.call("fmi3FreeFMUState", ctypes.byref(state)) == OK
        return bytes(buffer.raw)

    def restore(self, blob: bytes):
        state = c_void_p()
        buffer = ctypes.create_string_buffer(blob, len(blob))
        first = self.call("fmi3DeserializeFMUState", buffer, c_size_t(len(blob)),
                          ctypes.byref(state))
        return first, (self.call("fmi3SetFMUState", state) if first == OK else None)


# -- the cases: each returns ([[got, expected], ...], fragment or None) --------------------------
def _steps_not_at_the_fmus_time(host):
    host.init()
    return [[host.step(5.0), ERROR], [host.step(0.0), OK], [host.step(0.5), ERROR],
            [host.step(H), OK], [host.step(0.0), ERROR], [host.step(2 * H), OK]], \
        "is not the FMU's time"


def _start_time_3(host):
    host.init(start=3.0)
    return [[host.step(0.0), ERROR], [host.step(3.0), OK], [host.step(3.0 + H), OK]], \
        "is not the FMU's time 3"


def _past_stop_time(host):
    host.init(start=0.0, stop=1.0)
    return [[host.step(0.0, 0.995), OK], [host.step(0.995, 0.01), ERROR],
            [host.step(0.995, 0.005), OK]], "past the stop time 1"


def _set_state_then_redo(host):
    host.init()
    assert host.step(0.0) == OK
    saved = c_void_p()
    assert host.call("fmi3GetFMUState", ctypes.byref(saved)) == OK
    checks = [[host.step(H), OK], [host.call("fmi3SetFMUState", saved), OK],
              [host.step(H), OK], [host.step(3 * H), ERROR]]
    host.call("fmi3FreeFMUState", ctypes.byref(saved))
    return checks, "is not the FMU's time"


def _tampered_states(host):
    host.init()
    assert host.step(0.0) == OK and host.step(H) == OK
    blob = host.serialize()
    parameter = host.names("parameter")[0]
    offset = 128 + 8 * host.vr[parameter]       # fmi_layer.c StateHeader, then the Reals
    nan = blob[:offset] + struct.pack("<d", math.nan) + blob[offset + 8:]
    other = bytearray(blob)
    other[8] ^= 0x01                            # one character of the GUID
    return [[host.restore(blob[:-8])[0], ERROR], [host.restore(b"X" + blob[1:])[0], ERROR],
            [host.restore(nan)[0], ERROR], [host.restore(bytes(other))[0], ERROR],
            [host.step(2 * H), OK], [host.restore(blob), [OK, OK]], [host.step(2 * H), OK]], \
        "holds an invalid value"


def _initialisation_calls_mid_run(host):
    host.init()
    assert host.step(0.0, 0.01) == OK
    before = host.outputs()
    return [[host.enter(5.0), ERROR], [host.call("fmi3ExitInitializationMode"), ERROR],
            [host.outputs() == before, True], [host.step(0.01), OK]], \
        "is not allowed in state step mode"


def _bad_experiment(host):
    return [[host.enter(1.0, 0.5), ERROR], [host.enter(math.nan), ERROR], [host.enter(), OK]], \
        "stop >= start"


def _no_values(host):
    checks = []
    for phase in ("initialisation", "step"):
        if phase == "initialisation":
            assert host.enter() == OK
        else:
            assert host.call("fmi3ExitInitializationMode") == OK
        for kind in ("Float64", "Float32", "Int8", "UInt8", "Int16", "UInt16", "Int32",
                     "UInt32", "Int64", "UInt64", "Boolean", "String"):
            for verb in ("Get", "Set"):
                checks.append([getattr(host.dll, f"fmi3{verb}{kind}")(
                    c_void_p(host.c), None, c_size_t(0), None, c_size_t(0)), OK])
    return checks + [[host.step(0.0), OK]], None


def _value_misuse(host):
    """Unknown value reference, wrong type, nValues != nvr, a Boolean get on a Float64."""
    host.init()
    first = host.names("output")[0]
    bad = (c_uint32 * 1)(99999)
    checks = [[host.call("fmi3GetFloat64", bad, 1, (c_double * 1)(), 1), ERROR],
              [host.get([first], n_values=2)[0], ERROR],
              [host.call("fmi3GetBoolean", (c_uint32 * 1)(host.vr[first]), 1, (c_bool * 1)(),
                         1), ERROR],
              [host.step(0.0), OK]]
    return checks, "unknown value reference 99999"


def _not_settable(host):
    """An output, a fixed parameter after initialisation, the independent variable time."""
    host.init()
    output = host.names("output")[0]
    fixed = host.names("parameter", variability="fixed")[0]
    before = host.get([fixed])[1]
    checks = [[host.set([output], [1.0]), ERROR], [host.set([fixed], [before[0] + 1.0]), ERROR],
              [host.get([fixed])[1] == before, True], [host.set(["time"], [1.0]), ERROR],
              [host.step(0.0), OK], [host.get(["time"]), [OK, [H]]]]
    return checks, "fixed parameter"


def _non_finite_input(host):
    """NaN into an input (refused, the next step discarded until it is set again); a model
    without inputs (the reference source) gets it into a parameter (refused, value kept)."""
    inputs = host.names("input")
    if not inputs:
        parameter = host.names("parameter")[0]
        assert host.enter() == OK
        before = host.get([parameter])[1]
        return [[host.set([parameter], [math.inf]), ERROR], [host.get([parameter])[1], before],
                [host.call("fmi3ExitInitializationMode"), OK], [host.step(0.0), OK]], \
            "not finite"
    host.init()
    checks = [[host.set([inputs[0]], [math.nan]), ERROR], [host.step(0.0), DISCARD]]
    checks += [[host.set([inputs[0]], [0.0]), OK], [host.step(0.0), OK]]
    return checks, "not finite"


def _absurd_steps(host):
    host.init()
    return [[host.step(0.0, -1e-3), DISCARD], [host.step(0.0, 0.0), DISCARD],
            [host.step(0.0, math.nan), DISCARD], [host.step(0.0, math.inf), DISCARD],
            [host.step(0.0, 1e9), DISCARD], [host.step(math.nan, H), DISCARD],
            [host.step(0.0, H), OK]], "refused"


def _after_terminate(host):
    host.init()
    assert host.step(0.0) == OK
    checks = [[host.call("fmi3Terminate"), OK], [host.call("fmi3Terminate"), ERROR],
              [host.step(H), ERROR], [host.set(host.names("parameter")[:1], [1.0]), ERROR],
              [host.get(host.names("output")[:1])[0], OK], [host.call("fmi3Reset"), OK],
              [host.init() is host, True], [host.step(0.0), OK]]
    return checks, "is not allowed in state terminated"


def _before_initialisation(host):
    return [[host.step(0.0), ERROR], [host.get(host.names("output")[:1])[0], ERROR],
            [host.call("fmi3ExitInitializationMode"), ERROR]], \
        "is not allowed in state instantiated"


def _unknown_log_category(host):
    return [[host.call("fmi3SetDebugLogging", True, 1, (c_char_p * 1)(b"logEverything")),
             ERROR], [host.call("fmi3SetDebugLogging", True, 1, (c_char_p * 1)(b"logAll")),
                      OK]], "unknown log category"


# -- FMI 3.0 only ---------------------------------------------------------------------------------
def _event_mode_in_co_simulation(host):
    host.init()
    return [[host.call("fmi3EnterEventMode"), ERROR], [host.call("fmi3EnterStepMode"), ERROR],
            [host.call("fmi3UpdateDiscreteStates", None, None, None, None, None, None), ERROR],
            [host.call("fmi3EvaluateDiscreteStates"), ERROR], [host.step(0.0), OK]], \
        "Event Mode is not supported"


def _early_return_allowed_never_happens(host):
    host.init()
    checks = []
    for k in range(3):
        checks += [[host.step(k * H), OK], [list(host.flags), [False, False, False]],
                   [host.last.value, (k + 1) * H]]
    return checks, None


def _unsupported_functions(host):
    """Clocks, Scheduled Execution, Configuration Mode, adjoints, run-time dependencies,
    output derivatives: fmi3Error with a line saying why; the instance goes on."""
    host.init()
    vr = (c_uint32 * 1)(0)
    n = c_size_t()
    one = c_size_t(1)
    checks = [[host.call("fmi3GetClock", vr, one, (c_bool * 1)()), ERROR],
              [host.call("fmi3SetClock", vr, one, (c_bool * 1)()), ERROR],
              [host.call("fmi3GetIntervalDecimal", vr, one, (c_double * 1)(), (c_int * 1)()),
               ERROR],
              [host.call("fmi3SetIntervalDecimal", vr, one, (c_double * 1)()), ERROR],
              [host.call("fmi3ActivateModelPartition", c_uint32(0), c_double(0.0)), ERROR],
              [host.call("fmi3EnterConfigurationMode"), ERROR],
              [host.call("fmi3GetNumberOfVariableDependencies", c_uint32(0), ctypes.byref(n)),
               ERROR],
              [host.call("fmi3GetAdjointDerivative", vr, one, vr, one, (c_double * 1)(1.0), one,
                         (c_double * 1)(), one), ERROR],
              [host.call("fmi3GetDirectionalDerivative", vr, one, vr, one, (c_double * 1)(1.0),
                         one, (c_double * 1)(), one), ERROR],
              [host.call("fmi3GetOutputDerivatives", vr, one, (c_int32 * 1)(1),
                         (c_double * 1)(), one), ERROR],
              [host.call("fmi3GetContinuousStateDerivatives", (c_double * 6)(), c_size_t(6)),
               ERROR],
              [host.step(0.0), OK]]
    supported_lines = [m for s, m in host.log if "is not supported by" in m]
    checks.append([len(supported_lines) >= 7, True])
    return checks, "it has no clocks"


def _refused_instantiation(kind):
    """Instantiations the FMU cannot honour: NULL and a line naming the reason."""
    def case(binary, token, resources):
        if kind == "event-mode":
            host = Host(binary, token, resources, event_mode=True)
            fragment = "Event Mode is not supported"
        elif kind == "intermediate-variables":
            host = Host(binary, token, resources, required=(0,))
            fragment = "intermediate variables cannot be required"
        elif kind == "wrong-token":
            host = Host(binary, "{00000000-1111-2222-3333-444444444444}", resources)
            fragment = token
        elif kind == "empty-name":
            host = Host(binary, token, resources, name="")
            fragment = "missing instance name"
        else:   # scheduled execution
            host = Host.__new__(Host)
            host.dll, host.log = ctypes.CDLL(str(binary)), []
            host.logger = LOGGER(lambda env, status, category, message: host.log.append(
                [status, message.decode()]))
            host.c = host.f("fmi3InstantiateScheduledExecution")(
                b"se", token.encode(), resources.encode(), False, True, None, host.logger,
                None, None, None)
            fragment = "Scheduled Execution is not supported"
        checks = [[host.c is None, True]]
        host.dll.fmi3FreeInstance(None)            # NULL: nothing happens, no crash
        return host, checks, fragment
    return case


def _model_exchange_misuse(host):
    """(plant) ME: calls outside their mode and CS calls on an ME instance are refused; the
    ME event iteration answers as an FMU without events."""
    flags = (c_bool * 6)()
    nx = c_size_t()
    six = c_size_t(6)
    checks = [[host.call("fmi3GetNumberOfContinuousStates", ctypes.byref(nx)), OK],
              [nx.value, 6],
              [host.call("fmi3GetContinuousStateDerivatives", (c_double * 6)(), six), ERROR]]
    assert host.enter() == OK
    checks += [[host.call("fmi3ExitInitializationMode"), OK],
               [host.call("fmi3UpdateDiscreteStates", *[ctypes.byref(flags, i) for i in range(5)],
                          ctypes.byref(c_double())), OK], [list(flags), [False] * 6],
               [host.call("fmi3SetContinuousStates", (c_double * 6)(), six), ERROR],
               [host.call("fmi3EnterContinuousTimeMode"), OK],
               [host.call("fmi3SetContinuousStates", (c_double * 5)(), c_size_t(5)), ERROR],
               [host.call("fmi3SetContinuousStates", (c_double * 6)(*[math.nan] * 6), six),
                ERROR],
               [host.f("fmi3SetTime")(host.c, math.inf), ERROR],
               [host.step(0.0), ERROR],
               [host.call("fmi3GetContinuousStateDerivatives", (c_double * 6)(), six), OK]]
    return checks, "a Co-Simulation call on a Model Exchange instance"


def _said_why(host, status):
    """``status`` if the call it came from logged an error of its own, else ("silent", it)."""
    errors = sum(1 for level, _ in host.log if level >= ERROR)
    said, host.seen = errors > host.seen, errors
    return status if said else ["silent", status]


def _null_arrays_and_pointers(host):
    """NULL where FMI 3.0 wants an array (n > 0) or a pointer to write to: fmi3Error, each
    with its own message; NULL with n = 0 is a call like any other; the instance goes on."""
    host.init()
    host.seen = sum(1 for level, _ in host.log if level >= ERROR)
    one = (c_uint32 * 1)(host.vr[host.names("parameter")[0]])
    state = c_void_p()
    assert host.call("fmi3GetFMUState", ctypes.byref(state)) == OK
    raw = {name: getattr(host.dll, name) for name in ("fmi3GetFloat64", "fmi3SetFloat64",
                                                       "fmi3GetBoolean")}
    for function in raw.values():
        function.argtypes, function.restype = None, c_int
    c = c_void_p(host.c)
    checks = [[_said_why(host, raw["fmi3GetFloat64"](c, one, c_size_t(1), None, c_size_t(1))),
               ERROR],
              [_said_why(host, raw["fmi3SetFloat64"](c, one, c_size_t(1), None, c_size_t(1))),
               ERROR],
              [_said_why(host, raw["fmi3GetBoolean"](c, None, c_size_t(1), None, c_size_t(1))),
               ERROR],
              [_said_why(host, host.call("fmi3SerializedFMUStateSize", state, None)), ERROR],
              [_said_why(host, host.call("fmi3SerializeFMUState", state, None, c_size_t(9))),
               ERROR],
              [_said_why(host, host.call("fmi3DeserializeFMUState",
                                         ctypes.create_string_buffer(64), c_size_t(64), None)),
               ERROR],
              [_said_why(host, host.call("fmi3SetFMUState", None)), ERROR],
              [host.call("fmi3FreeFMUState", None), OK],
              [raw["fmi3GetFloat64"](c, None, c_size_t(0), None, c_size_t(0)), OK],
              [host.call("fmi3FreeFMUState", ctypes.byref(state)), OK], [host.step(0.0), OK]]
    return checks, "value array is NULL for 1 value references"


def _types_and_counts_in_fmi3_words(host):
    """A getter of the wrong type names both FMI 3.0 types; a type the model has none of
    checks its counts too; a duplicated value reference is read twice."""
    host.init()
    output = host.names("output")[0]
    vr = (c_uint32 * 2)(host.vr[output], host.vr[output])
    twice = (c_double * 2)()
    checks = [[host.call("fmi3GetInt32", vr, c_size_t(1), (c_int32 * 1)(), c_size_t(1)), ERROR],
              [host.call("fmi3GetFloat32", None, c_size_t(0), None, c_size_t(1)), ERROR],
              [host.call("fmi3GetFloat64", vr, c_size_t(2), twice, c_size_t(2)), OK],
              [twice[0] == twice[1] == host.get([output])[1][0], True]]
    return checks, f"fmi3GetInt32: {output} is not of type Int32 (it is a Float64)"


def _make_invalid(host):
    """Set a parameter the model refuses at fmi3ExitInitializationMode."""
    if "m1" in host.vr:   # plant, controller: a mass must be positive
        return host.set(["m1"], [-1.0])
    return host.call("fmi3SetInt32", (c_uint32 * 1)(host.vr["mode"]), c_size_t(1),
                     (c_int32 * 1)(99), c_size_t(1))   # reference: no such mode


def _reset_in_every_state(binary, token, resources):
    """fmi3Reset in every state (also after a failed initialisation), then a run equal to a
    fresh instance's, value for value."""
    def run(host):
        host.init()
        rows = []
        for k in range(20):
            assert host.step(k * H) == OK, host.log
            rows.append(host.outputs())
        return rows

    fresh = Host(binary, token, resources, name="fresh")
    expected = run(fresh)
    host = Host(binary, token, resources)
    checks = []
    for state in ("instantiated", "initialization", "step", "terminated", "error"):
        if state != "instantiated":
            assert host.enter(start=0.5) == OK
        if state == "error":
            assert _make_invalid(host) == OK
            checks.append([host.call("fmi3ExitInitializationMode"), ERROR])
        elif state in ("step", "terminated"):
            assert host.call("fmi3ExitInitializationMode") == OK and host.step(0.5) == OK
            if state == "terminated":
                assert host.call("fmi3Terminate") == OK
        checks += [[host.call("fmi3Reset"), OK], [run(host) == expected, True],
                   [host.call("fmi3Reset"), OK]]
    fresh.dll.fmi3FreeInstance(c_void_p(fresh.c))
    return host, checks, "fmi3ExitInitializationMode: invalid parameters"


def _model_exchange_null_and_overflow(host):
    """(plant) ME: NULL arrays and count pointers are refused with a message; a seed or a
    state so large that a result overflows gives fmi3Error, never OK with inf or NaN."""
    six = c_size_t(6)
    one = c_size_t(1)
    host.seen = sum(1 for level, _ in host.log if level >= ERROR)
    checks = [[_said_why(host, host.call("fmi3GetNumberOfContinuousStates", None)), ERROR],
              [_said_why(host, host.call("fmi3GetNumberOfEventIndicators", None)), ERROR]]
    host.init()
    host.seen = sum(1 for level, _ in host.log if level >= ERROR)
    unknown = (c_uint32 * 1)(host.vr["der(omega2)"])
    known = (c_uint32 * 1)(host.vr["tau1"])
    sensitivity = (c_double * 1)()
    checks += [[_said_why(host, host.call("fmi3GetContinuousStates", None, six)), ERROR],
               [_said_why(host, host.call("fmi3GetDirectionalDerivative", unknown, one, known,
                                          one, None, one, sensitivity, one)), ERROR],
               [_said_why(host, host.call("fmi3GetDirectionalDerivative", unknown, one, known,
                                          one, (c_double * 1)(1e308), one, sensitivity, one)),
                ERROR],
               [host.call("fmi3GetDirectionalDerivative", unknown, one, known, one,
                          (c_double * 1)(1.0), one, sensitivity, one), OK],
               [math.isfinite(sensitivity[0]) and sensitivity[0] != 0.0, True],
               [host.call("fmi3EnterContinuousTimeMode"), OK],
               [host.call("fmi3SetContinuousStates", (c_double * 6)(*[1e300] * 6), six), OK],
               [_said_why(host, host.get(["energy"])[0]), ERROR]]
    return checks, "is not finite"


def _no_resource_location(binary, token, resources):
    """(reference) The plan-playing mode with no resource location given at instantiation:
    refused at fmi3ExitInitializationMode with the reason (not a read of /plan.csv)."""
    host = Host(binary, token, resources)
    host.dll.fmi3FreeInstance(c_void_p(host.c))
    host.c = host.f("fmi3InstantiateCoSimulation")(
        b"host", token.encode(), None, False, True, False, False, None, 0, None, host.logger,
        None)
    assert host.enter() == OK
    mode = (c_uint32 * 1)(host.vr["mode"])
    checks = [[host.call("fmi3SetInt32", mode, c_size_t(1), (c_int32 * 1)(2), c_size_t(1)), OK],
              [host.call("fmi3ExitInitializationMode"), ERROR], [host.call("fmi3Reset"), OK],
              [host.init() is host, True], [host.step(0.0), OK]]
    return host, checks, "the host gave no resource location"


#: case id -> (action, FMU interface, models it applies to: None = all three)
CASES = {
    "steps-not-at-the-fmus-time": (_steps_not_at_the_fmus_time, "cs", None),
    "start-time-3-s": (_start_time_3, "cs", None),
    "step-past-stop-time": (_past_stop_time, "cs", None),
    "setFMUState-then-redo": (_set_state_then_redo, "cs", None),
    "tampered-serialised-states": (_tampered_states, "cs", None),
    "initialisation-calls-mid-run": (_initialisation_calls_mid_run, "cs", None),
    "bad-start-and-stop-times": (_bad_experiment, "cs", None),
    "nvr-0-getters-and-setters": (_no_values, "cs", None),
    "unknown-vr-wrong-type-wrong-count": (_value_misuse, "cs", None),
    "outputs-fixed-parameters-time-not-settable": (_not_settable, "cs", None),
    "non-finite-input": (_non_finite_input, "cs", None),
    "absurd-step-sizes": (_absurd_steps, "cs", None),
    "calls-after-terminate": (_after_terminate, "cs", None),
    "calls-before-initialisation": (_before_initialisation, "cs", None),
    "unknown-log-category": (_unknown_log_category, "cs", None),
    "event-mode-calls-in-co-simulation": (_event_mode_in_co_simulation, "cs", None),
    "early-return-allowed-never-happens": (_early_return_allowed_never_happens, "cs-early", None),
    "unsupported-functions": (_unsupported_functions, "cs", None),
    "instantiate-with-event-mode": (_refused_instantiation("event-mode"), "raw", None),
    "instantiate-requiring-intermediate-variables": (
        _refused_instantiation("intermediate-variables"), "raw", None),
    "instantiate-scheduled-execution": (_refused_instantiation("scheduled"), "raw", None),
    "instantiate-with-a-wrong-token": (_refused_instantiation("wrong-token"), "raw", None),
    "instantiate-with-an-empty-name": (_refused_instantiation("empty-name"), "raw", None),
    "model-exchange-misuse": (_model_exchange_misuse, "me", ("WAcrobotPlant",)),
    "null-arrays-and-pointers": (_null_arrays_and_pointers, "cs", None),
    "types-and-counts-in-fmi3-words": (_types_and_counts_in_fmi3_words, "cs", None),
    "reset-in-every-state-equals-a-fresh-run": (_reset_in_every_state, "raw", None),
    "model-exchange-null-and-overflow": (_model_exchange_null_and_overflow, "me",
                                         ("WAcrobotPlant",)),
    "no-resource-location": (_no_resource_location, "raw", ("WAcrobotReference",)),
}


def main(argv) -> int:
    case, binary, token, resources = argv
    action, kind, _ = CASES[case]
    if kind == "raw":
        host, checks, fragment = action(binary, token, resources)
    else:
        host = Host(binary, token, resources, kind="me" if kind == "me" else "cs",
                    early_return=kind == "cs-early")
        if host.c is None:
            raise SystemExit(f"instantiation failed: {host.log}")
        checks, fragment = action(host)
        host.dll.fmi3FreeInstance(c_void_p(host.c))
    print(json.dumps({"checks": checks, "log": host.log, "fragment": fragment}))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
