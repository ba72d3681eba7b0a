"""The shared pythonfmu base class: declared variables, guarded calls, full FMU state.

Why this exists: pythonfmu turns every Python exception into fmi2Fatal and forwards log
messages only when the importer enabled logging. The base therefore never raises from
``set_real`` or ``do_step``: a non-finite input is logged (status error) and refused, and the
next ``do_step`` returns False, which pythonfmu reports as fmi2Discard, with the state kept.
An invalid parameter set raises at ``exit_initialization_mode`` (fmi2Fatal is the only non-OK
status pythonfmu can return there) with a message naming the parameter.

The FMI 2.0 state machine. pythonfmu 0.7 lets a slave return exactly three things: OK, fmi2Discard
(``do_step`` returning False) and fmi2Fatal (any exception, with its text in the log). A call
the standard forbids in the current state (setting an output, a fixed parameter after
initialisation, anything after terminate; restoring a state that is not one of this FMU's)
therefore raises :class:`IllegalCall`: the call returns fmi2Fatal with a message naming the
variable, and the instance may only be freed. A step that cannot be done (before
initialisation, after terminate, a step needing too many substeps, non-finite results) returns
fmi2Discard with a message and keeps the last good state. docs/importing.md has the table.

Foreign hosts: at instantiation the base refuses to run (a clear message, written to the FMU log
and to stderr) when a dependency of the slave script is missing from the host's interpreter or
when the packages already imported in the shared interpreter differ from the ones bundled in
this FMU (see :mod:`fmu_src.runtime.provenance`). During initialisation mode the outputs follow the
parameters (hook :meth:`initial_outputs`), because engines such as libcosim read outputs and
propagate them to connected inputs before anyone leaves initialisation mode.
"""
from __future__ import annotations

import ctypes
import functools
import math
import operator
import sys
import traceback

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.enums import Fmi2Status

from .exit_guard import guard_library_exit
from .provenance import bundled_code_problems, import_problem
from .variables import DescribedBoolean, DescribedInteger, UnitReal, complete_model_description

try:
    from plant.errors import WAcrobotError
except ImportError:
    # Importing plant.errors runs plant/__init__, which needs numpy. A host without numpy must
    # still load this shim so that the slave reports the missing module at instantiation
    # (provenance.import_problem) instead of pythonfmu's bare findClass failure.
    class WAcrobotError(Exception):  # type: ignore[no-redef]
        """Stand-in root while plant cannot be imported (the instance then refuses to start)."""

__all__ = ["WAcrobotSlaveBase", "IllegalCall", "WAcrobotError"]

#: Marks a serialised FMU state as one of this project's (value: the slave class name).
STATE_MARKER = "_wacrobot_fmu_state"
#: Key of what fmi2DeSerializeFMUstate returns for bytes that are not a state of this FMU.
STATE_REFUSED = "_wacrobot_refused_state"


class IllegalCall(WAcrobotError, ValueError):
    """A call FMI 2.0 forbids in the instance's current state (becomes fmi2Fatal)."""


#: FMU states the importer freed (fmi2FreeFMUstate), kept alive so that a later use of the
#: dangling pointer finds a live object marked freed instead of freed memory (a segfault in
#: pythonfmu's binary). Bounded: only the newest ones are kept (about 5 kB each).
_FREED_STATES: list = []
MAX_FREED_STATES = 1000


class FMUState(dict):
    """An FMU state handed to the importer (a dict, as pythonfmu serialises it).

    pythonfmu's fmi2FreeFMUstate only drops its reference; when that was the last one, the
    finaliser marks the state ``freed`` and resurrects it into :data:`_FREED_STATES`, so that
    fmi2SetFMUstate with the freed pointer is refused with a message (the native FMUs refuse
    it too) instead of reading freed memory.
    """

    freed = False

    def __del__(self):
        try:
            self.freed = True
            _FREED_STATES.append(self)            # resurrected (PEP 442): the memory stays
            if len(_FREED_STATES) > MAX_FREED_STATES:
                del _FREED_STATES[:len(_FREED_STATES) - MAX_FREED_STATES]
        except Exception:                          # interpreter shutdown: nothing to keep
            pass

#: The slave methods pythonfmu's binary calls after construction.
_ENTRY_POINTS = ("setup_experiment", "enter_initialization_mode", "exit_initialization_mode",
                 "do_step", "terminate", "get_real", "get_integer", "get_boolean", "get_string",
                 "set_real", "set_integer", "set_boolean", "set_string", "_get_fmu_state",
                 "_set_fmu_state")

#: pythonfmu versions whose double release after an exception was measured and is compensated by
#: :func:`_survives_pythonfmu_cleanup` (tests/test_interop_hosts.py drives it in a host).
PYTHONFMU_VERIFIED = ("0.7.0",)


def _running_pythonfmu_version() -> str:
    # The pythonfmu that runs this FMU is the host interpreter's, not the one we built with.
    import pythonfmu

    version = getattr(pythonfmu, "__version__", None)
    if version is None:   # pragma: no cover - every pythonfmu release has __version__
        from importlib import metadata
        try:
            version = metadata.version("pythonfmu")
        except metadata.PackageNotFoundError:
            version = "unknown"
    return str(version)


def pythonfmu_version_problem(version: str | None = None) -> str | None:
    """None for a pythonfmu the crash workaround was verified with, else a warning to log.

    Parameters
    ----------
    version : str, optional
        The version to judge (default: the pythonfmu running this code).
    """
    version = _running_pythonfmu_version() if version is None else version
    if version in PYTHONFMU_VERIFIED:
        return None
    return (f"pythonfmu {version} is not a version the WAcrobot FMUs were verified with "
            f"({', '.join(PYTHONFMU_VERIFIED)}): the workaround for pythonfmu 0.7's double "
            "release after an exception is still applied (it leaks a few objects per failing "
            "call if this version no longer releases twice), but freeing an instance after an "
            "error may crash the host if pythonfmu changed otherwise; install pythonfmu=="
            f"{PYTHONFMU_VERIFIED[-1]}")


#: Computed once, where the workaround is installed; logged by every instance.
_PYTHONFMU_PROBLEM = pythonfmu_version_problem()
if _PYTHONFMU_PROBLEM:   # pragma: no cover - the test environment pins a verified version
    print(f"warning: {_PYTHONFMU_PROBLEM}", file=sys.stderr, flush=True)

_py_incref = ctypes.pythonapi.Py_IncRef
_py_incref.argtypes = [ctypes.py_object]
_py_incref.restype = None


def _survives_pythonfmu_cleanup(method):
    """Wrap an entry point so that an exception leaving it cannot corrupt the host's heap.

    When a callback raises, pythonfmu 0.7 (``handle_py_exception``) releases its references to
    the slave instance, its class and its log queue, and ``fmi2FreeInstance`` releases the same
    references a second time. Every host frees instances after errors, so without this the
    class is freed while its module still uses it: we measured segfaults in the garbage
    collector after a fatal exitInitializationMode followed by fmi2FreeInstance. One extra
    reference each, taken as the exception passes, makes the second release harmless.
    """
    @functools.wraps(method)
    def entry(self, *args):
        try:
            return method(self, *args)
        except BaseException as exc:
            hold_references_for_pythonfmu(self, exc)
            raise
    entry._survives_pythonfmu_cleanup = True
    return entry


def hold_references_for_pythonfmu(slave, exc):
    """The extra references of :func:`_survives_pythonfmu_cleanup`, taken once per exception
    (an exception that passes several entry points is released once by pythonfmu)."""
    if not getattr(exc, "_wacrobot_refs_held", False):
        for obj in (slave, type(slave), slave.log_queue):
            _py_incref(obj)
        try:
            exc._wacrobot_refs_held = True
        except AttributeError:   # pragma: no cover - exception without a __dict__
            pass


def _guards_itself(method):
    """Mark an entry point that calls :func:`hold_references_for_pythonfmu` in its own
    ``except`` (the per-step calls: the wrapper's extra Python frame cost ~0.1-0.3 us a call,
    measured, of a ~20 us plant step); :func:`_guard_entry_points` leaves it unwrapped."""
    method._survives_pythonfmu_cleanup = True
    return method


def _guard_entry_points(cls):
    for name in _ENTRY_POINTS:
        method = cls.__dict__.get(name)
        if method is not None and not getattr(method, "_survives_pythonfmu_cleanup", False):
            setattr(cls, name, _survives_pythonfmu_cleanup(method))


def _same_time(a: float, b: float) -> bool:
    """Equal communication times up to rounding (relative 1e-9, absolute 1e-9 s near 0), the
    native layer's rule: a master computing t0 + k h and an FMU adding steps differ by ulps."""
    return abs(a - b) <= 1e-9 * max(1.0, abs(a), abs(b))


class WAcrobotSlaveBase(Fmi2Slave):
    """Base of the WAcrobot slaves; subclasses implement :meth:`initialize` and :meth:`step`.

    Subclass attributes
    -------------------
    output_dependencies : dict
        Output name -> input names with direct feedthrough (see ModelStructure).
    initial_dependencies : dict or None
        Output name -> input names its initial value depends on (None: output_dependencies).
    hidden_state : tuple of str
        Attribute names beyond the registered variables that getFMUstate must save.
    """

    author = "wacrobot project"
    output_dependencies: dict = {}
    initial_dependencies: dict | None = None
    hidden_state: tuple = ()

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        _guard_entry_points(cls)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._initialized = False
        self._terminated = False
        self._in_initialization = False
        self._initial_outputs_stale = True
        self._input_faults: dict = {}
        # Simulation time: fmi2SetupExperiment's start (and optional stop) time, then the end of
        # the last successful step; doStep must start exactly there (FMI 2.0, 4.2.2).
        self._start_time = 0.0
        self._stop_time = None
        self._time = 0.0
        # Per-step fast paths of get_real/set_real: value-reference tuple -> cached accessor.
        self._real_getters: dict = {}
        self._input_setters: dict = {}
        self._output_getter = None
        # Before anything can fail: a host that exits after a refused instantiation needs it too.
        guard_library_exit(self.resources, type(self).__name__)
        self._refuse_foreign_host()
        if _PYTHONFMU_PROBLEM:   # pragma: no cover - see PYTHONFMU_VERIFIED
            self.log(_PYTHONFMU_PROBLEM, Fmi2Status.warning)

    def _refuse_foreign_host(self):
        """Raise (-> instantiation fails) if the host cannot run this FMU's own code."""
        module = type(self).__module__
        problems = []
        if not self.instance_name:
            # FMI 2.0 (2.1.5): the instance name must be non-empty; the native build refuses it.
            problems.append("fmi2Instantiate needs a non-empty instance name")
        missing = import_problem(module, self.resources)
        if missing:
            problems.append(missing)
        else:
            problems.extend(bundled_code_problems(self.resources, module))
        if problems:
            msg = (f"{type(self).__name__} instance '{self.instance_name}' cannot start: "
                   + "; ".join(problems))
            # pythonfmu drops queued log messages when the constructor fails and forwards the
            # exception text only with logging on; stderr reaches the console of any host.
            print(msg, file=sys.stderr, flush=True)
            raise RuntimeError(msg)

    # -- declaring variables -------------------------------------------------------------------
    def declare(self, name, causality, unit, description, start=0.0, variability=None):
        """Create attribute ``name`` = ``start`` and register it as a Real with unit."""
        causality = getattr(Fmi2Causality, causality)
        if variability is None:
            variability = "fixed" if causality == Fmi2Causality.parameter else "continuous"
        setattr(self, name, float(start))
        self.register_variable(UnitReal(name, unit, description, causality=causality,
                                        variability=getattr(Fmi2Variability, variability)))

    def declare_integer(self, name, causality, description, start=0, variability=None):
        """Create attribute ``name`` = ``start`` and register it as an Integer (FMI Integers have
        no unit). Validate its range in :meth:`initialize`."""
        self._declare_unitless(DescribedInteger, int, name, causality, description, start,
                               variability)

    def declare_boolean(self, name, causality, description, start=False, variability=None):
        """Create attribute ``name`` = ``start`` and register it as a Boolean (no unit)."""
        self._declare_unitless(DescribedBoolean, bool, name, causality, description, start,
                               variability)

    def _declare_unitless(self, var_type, convert, name, causality, description, start,
                          variability):
        causality = getattr(Fmi2Causality, causality)
        if variability is None:
            variability = "fixed" if causality == Fmi2Causality.parameter else "discrete"
        setattr(self, name, convert(start))
        self.register_variable(var_type(name, description, causality=causality,
                                        variability=getattr(Fmi2Variability, variability)))

    def to_xml(self, model_options=dict()):  # noqa: B006 - pythonfmu's Fmi2Slave.to_xml signature
        root = super().to_xml(model_options)
        return complete_model_description(root, list(self.vars.values()),
                                          self.output_dependencies, self.initial_dependencies)

    # -- logging -------------------------------------------------------------------------------
    def log(self, msg: str, status=Fmi2Status.ok, category=None, debug=None):
        # pythonfmu hands the message to the host's logger as its printf format string, so a
        # literal '%' must be doubled or a formatting host reads garbage arguments.
        super().log(str(msg).replace("%", "%%"), status, category)

    def log_error(self, msg: str):
        self.log(msg, Fmi2Status.error)

    # -- guarded FMI calls ---------------------------------------------------------------------
    def _accepted(self, vrs, values, finite_only=False):
        """The (references, values) a set call may apply; refused ones are logged as faults.

        Refused: non-finite Reals (the last value is kept). A refusal is remembered until a
        valid value replaces it, so the next doStep returns fmi2Discard and names it. Calls the
        state machine forbids raise :class:`IllegalCall` first (-> fmi2Fatal).
        """
        self._refuse_illegal_set(vrs)
        accepted_vrs, accepted = [], []
        for vr, value in zip(vrs, values):
            var = self.vars[vr]
            if finite_only and not math.isfinite(value):
                msg = f"{var.name} = {value} is not finite; value refused, kept {var.getter()}"
            else:
                self._input_faults.pop(var.name, None)
                accepted_vrs.append(vr)
                accepted.append(value)
                continue
            self._input_faults[var.name] = msg
            self.log_error(msg)
        self._initial_outputs_stale = True
        return accepted_vrs, accepted

    def _fail(self, message):
        """Raise :class:`IllegalCall` with ``message`` (-> fmi2Fatal, the message in its log).

        Not logged first: a message queued while the exception leaves the call makes pythonfmu
        0.7 lose the exception's value, and its fmi2Fatal record then said only "unknown error"
        (measured; docs/importing.md, "pythonfmu upstream"). Raised alone, the record reads
        ``Fatal py exception encountered: [setReal] ...IllegalCall('<message>')``.
        """
        raise IllegalCall(message)

    def _refuse_illegal_set(self, vrs):
        """Raise :class:`IllegalCall` if FMI 2.0 forbids setting any of ``vrs`` now."""
        if self._terminated:
            self._fail(f"{self.instance_name}: set call after fmi2Terminate refused (only "
                       "get calls, fmi2Reset and fmi2FreeInstance are allowed)")
        for vr in vrs:
            var = self.vars.get(vr)
            if var is None:
                self._fail(f"{self.instance_name}: no variable with value reference {vr}")
            if var.causality not in (Fmi2Causality.input, Fmi2Causality.parameter):
                self._fail(f"{self.instance_name}: {var.name} has causality "
                           f"{var.causality.name} and cannot be set (only inputs and parameters)")
            if self._initialized and var.variability == Fmi2Variability.fixed:
                self._fail(f"{self.instance_name}: {var.name} is a fixed parameter and cannot "
                           "change after initialisation; value refused (fmi2Reset first)")

    @_guards_itself
    def set_real(self, vrs, values):
        try:
            # Per-step fast path: finite values for inputs only, after initialisation, before
            # terminate, no pending fault. Same effect as the guarded path below at a fraction
            # of its cost.
            if self._initialized and not self._input_faults and not self._terminated:
                names = self._input_setters.get(tuple(vrs))
                if names is None:
                    names = self._input_setters[tuple(vrs)] = self._input_names_of(vrs)
                if names and all(map(math.isfinite, values)):
                    for name, value in zip(names, values):
                        setattr(self, name, value)
                    return
            super().set_real(*self._accepted(vrs, values, finite_only=True))
        except BaseException as exc:
            hold_references_for_pythonfmu(self, exc)
            raise

    def _input_names_of(self, vrs):
        """Attribute names if every reference is a Real input, else False (-> guarded path)."""
        names = []
        for vr in vrs:
            var = self.vars.get(vr)
            if not (isinstance(var, Real) and var.causality == Fmi2Causality.input):
                return False
            names.append(var.local_name)
        return names

    def set_integer(self, vrs, values):
        super().set_integer(*self._accepted(vrs, values))

    def set_string(self, vrs, values):
        # No String variables: the state machine refuses (after terminate, unknown references)
        # like the other setters; pythonfmu then refuses any reference left (not a String).
        self._refuse_illegal_set(vrs)
        super().set_string(vrs, values)

    def set_boolean(self, vrs, values):
        accepted_vrs, accepted = self._accepted(vrs, values)
        # fmi2Boolean is an int in C; store a real bool so getters and the FMU state (JSON) see
        # True/False, not whatever integer the host passed.
        super().set_boolean(accepted_vrs, [bool(v) for v in accepted])

    @_guards_itself
    def get_real(self, vrs):
        try:
            if self._in_initialization:
                if self._initial_outputs_stale:
                    self._refresh_initial_outputs()
                return super().get_real(vrs)
            # pythonfmu's get_real does an ABC isinstance check and a lambda call per variable;
            # every Real here is a plain float attribute, so read them with one cached
            # attrgetter.
            getter = self._real_getters.get(tuple(vrs))
            if getter is None:
                getter = self._real_getters[tuple(vrs)] = self._real_getter_of(vrs)
            return getter(self) if getter else super().get_real(vrs)
        except BaseException as exc:
            hold_references_for_pythonfmu(self, exc)
            raise

    def _real_getter_of(self, vrs):
        """A callable returning the values as a list (pythonfmu's C side needs a list), or False
        if a reference is not a Real (pythonfmu's own get_real then reports the error)."""
        names = []
        for vr in vrs:
            var = self.vars.get(vr)
            if not isinstance(var, Real):
                return False
            names.append(var.local_name)
        if not names:   # nvr = 0 is a legal call (attrgetter() of nothing raises)
            return lambda obj: []
        if len(names) == 1:
            name = names[0]
            return lambda obj: [getattr(obj, name)]
        many = operator.attrgetter(*names)
        return lambda obj: list(many(obj))

    def _refuse_after_instantiated(self, call):
        """Raise :class:`IllegalCall` unless the instance is still as instantiated (or reset).

        FMI 2.0 allows fmi2SetupExperiment and fmi2EnterInitializationMode only there. pythonfmu
        forwards them in any state, and the slaves would re-initialise silently: the plant
        restarted from its start state with fmi2OK in the middle of a run."""
        if self._in_initialization or self._initialized or self._terminated:
            state = ("initialisation mode" if self._in_initialization else "terminated"
                     if self._terminated else "step mode")
            self._fail(f"{self.instance_name}: {call} is only allowed after fmi2Instantiate or "
                       f"fmi2Reset, not in {state}; refused (nothing changed)")

    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        # pythonfmu passes stop_time = None when stopTimeDefined is false. The tolerance is for
        # variable-step integrators; every slave here steps at fixed internal substeps.
        self._refuse_after_instantiated("fmi2SetupExperiment")
        if not math.isfinite(start_time) or (stop_time is not None and not stop_time >= start_time):
            self._fail(f"{self.instance_name}: fmi2SetupExperiment: start time {start_time} s / "
                       f"stop time {stop_time} s refused (finite, stop >= start)")
        self._start_time = self._time = float(start_time)
        self._stop_time = None if stop_time is None else float(stop_time)

    def enter_initialization_mode(self):
        self._refuse_after_instantiated("fmi2EnterInitializationMode")
        self._in_initialization = True
        self._initial_outputs_stale = True

    def _refresh_initial_outputs(self):
        self._initial_outputs_stale = False
        try:
            self.initial_outputs()
        except Exception as exc:
            # Parameters may be half-set at this point; the real verdict comes at
            # exitInitializationMode, so only note it.
            self.log(f"initial outputs not available yet: {exc}", Fmi2Status.warning)

    def exit_initialization_mode(self):
        if not self._in_initialization:
            self._fail(f"{self.instance_name}: fmi2ExitInitializationMode called outside "
                       "initialisation mode; refused (nothing changed)")
        self._in_initialization = False
        if self._input_faults:
            raise ValueError("; ".join(self._input_faults.values()))
        try:
            self.initialize()
        except Exception as exc:
            # pythonfmu reports this as fmi2Fatal with the exception text in the log.
            raise ValueError(f"{self.instance_name}: invalid parameters: {exc}") from None
        self._initialized = True
        self._time = self._start_time

    def terminate(self):
        self._terminated = True

    @_guards_itself
    def do_step(self, current_time, step_size):
        try:
            if self._terminated:
                self.log_error("doStep called after fmi2Terminate; step refused")
                return False
            if not self._initialized:
                self.log_error("doStep called before exitInitializationMode")
                return False
            if not (step_size > 0.0 and math.isfinite(step_size)):
                self.log_error(f"communication step {step_size} s refused: it must be positive")
                return False
            # Within 1e-9 s the times are the same under _same_time's rule; only a larger gap (or
            # NaN, which fails the comparison) needs the relative test.
            gap = current_time - self._time
            if not -1e-9 <= gap <= 1e-9 and not _same_time(current_time, self._time):
                # FMI 2.0 (4.2.2): the first step starts at startTime, every later one where the
                # last ended; going back needs fmi2SetFMUstate. The native build returns fmi2Error.
                self.log_error(f"fmi2DoStep: communication point {current_time!r} s is not the "
                               f"FMU's time {self._time!r} s (the start time or the end of the "
                               "last step): gaps, overlaps and going back (without "
                               "fmi2SetFMUstate) are refused")
                return False
            end = current_time + step_size
            if self._stop_time is not None and end > self._stop_time \
                    and not _same_time(end, self._stop_time):
                self.log_error(f"fmi2DoStep: the step from {current_time!r} s by {step_size} s "
                               f"ends past the stop time {self._stop_time!r} s given to "
                               "fmi2SetupExperiment; step refused")
                return False
            if self._input_faults:
                self.log_error("step refused: " + "; ".join(self._input_faults.values()))
                return False
            try:
                ok = self.step(current_time, step_size)
            except Exception:
                # Never let an exception reach pythonfmu: it would become fmi2Fatal.
                self.log_error("step failed:\n" + traceback.format_exc())
                return False
            if ok:
                # Safety net of every slave: a step reported OK has finite outputs (each slave
                # checks its own results before committing them; this catches what it missed).
                bad = self._non_finite_outputs()
                if bad:
                    self.log_error(f"step from t = {current_time} s produced non-finite outputs "
                                   f"({', '.join(bad)}); step refused")
                    return False
                self._time = end
            return ok
        except BaseException as exc:
            hold_references_for_pythonfmu(self, exc)
            raise

    def _non_finite_outputs(self):
        """Names and values of Real outputs that are NaN or infinite (empty list if none)."""
        getter = self._output_getter
        if getter is None:
            names = [v.local_name for v in self.vars.values()
                     if isinstance(v, Real) and v.causality == Fmi2Causality.output]
            getter = self._output_getter = (names, operator.attrgetter(*names) if len(names) > 1
                                            else (lambda obj, n=names[0]: (getattr(obj, n),)))
        names, values = getter[0], getter[1](self)
        total = sum(values)
        if total - total == 0.0:   # all finite (cheaper than one isfinite per output)
            return []
        return [f"{n} = {v}" for n, v in zip(names, values) if not math.isfinite(v)]

    # -- FMU state: registered variables plus hidden state ------------------------------------
    # The state machine's flags and the time travel with the state, as in the native layer: a
    # state saved in initialisation mode restores into initialisation mode, and so on.
    _BOOKKEEPING = ("_initialized", "_in_initialization", "_terminated", "_time")
    _STATE_EXTRAS = _BOOKKEEPING + ("_input_faults", STATE_MARKER)

    def _get_fmu_state(self):
        state = super()._get_fmu_state()
        for name in self.hidden_state + self._BOOKKEEPING:
            value = getattr(self, name)
            state[name] = list(value) if isinstance(value, tuple) else value
        state["_input_faults"] = dict(self._input_faults)
        state[STATE_MARKER] = type(self).__name__
        return FMUState(state)

    @classmethod
    def _fmu_state_from_bytes(cls, data):
        # pythonfmu calls this on the class at fmi2DeSerializeFMUstate. It must not raise: an
        # exception there makes pythonfmu release the instance's references with no instance
        # method in the call to take the extra ones (see _survives_pythonfmu_cleanup), and the
        # later fmi2FreeInstance corrupts the heap. Bytes that are not a state of this FMU
        # become a refusal that fmi2SetFMUstate reports (fmi2Fatal with the reason).
        try:
            state = super()._fmu_state_from_bytes(data)
        except (UnicodeDecodeError, ValueError, RecursionError) as exc:
            return FMUState({STATE_REFUSED: f"not a serialised FMU state "
                                            f"({type(exc).__name__}: {exc})"})
        if not isinstance(state, dict) or state.get(STATE_MARKER) != cls.__name__:
            return FMUState({STATE_REFUSED: f"not a serialised state of {cls.__name__}"})
        return FMUState(state)

    def _check_state(self, state):
        """Raise :class:`IllegalCall` unless ``state`` is a complete state of this FMU."""
        if getattr(state, "freed", False):
            self._fail(f"{self.instance_name}: fmi2SetFMUstate: the state was freed by "
                       "fmi2FreeFMUstate and cannot be used again")
        if isinstance(state, dict) and STATE_REFUSED in state:
            self._fail(f"{self.instance_name}: fmi2SetFMUstate refused: {state[STATE_REFUSED]}")
        if not isinstance(state, dict) or state.get(STATE_MARKER) != type(self).__name__:
            self._fail(f"{self.instance_name}: fmi2SetFMUstate: not a state of "
                       f"{type(self).__name__}")
        by_name = {v.name: v for v in self.vars.values()}
        expected = set(by_name) | set(self.hidden_state) | set(self._STATE_EXTRAS)
        missing, extra = sorted(expected - set(state)), sorted(set(state) - expected)
        if missing or extra:
            self._fail(f"{self.instance_name}: fmi2SetFMUstate: not a state of this FMU "
                       f"(missing {missing or 'none'}, unknown {extra or 'none'})")
        for name, value in state.items():
            var = by_name.get(name)
            if var is None:
                continue
            if isinstance(var, Real):
                ok = isinstance(value, (int, float)) and not isinstance(value, bool) \
                    and math.isfinite(value)
            elif isinstance(var, DescribedBoolean):
                ok = isinstance(value, bool)
            elif isinstance(var, DescribedInteger):
                ok = isinstance(value, int) and not isinstance(value, bool)
            else:
                ok = True
            if not ok:
                kind = ("Real" if isinstance(var, Real) else "Boolean"
                        if isinstance(var, DescribedBoolean) else "Integer")
                self._fail(f"{self.instance_name}: fmi2SetFMUstate: {name} = {value!r} is not a "
                           f"valid {kind} value")
        time = state["_time"]
        flags = [state[name] for name in ("_initialized", "_in_initialization", "_terminated")]
        if not all(isinstance(flag, bool) for flag in flags) or not isinstance(
                state["_input_faults"], dict) or isinstance(time, bool) or not isinstance(
                time, (int, float)) or not math.isfinite(time) or (
                state["_in_initialization"] and (state["_initialized"] or state["_terminated"])):
            self._fail(f"{self.instance_name}: fmi2SetFMUstate: malformed bookkeeping entries")
        for name in self.hidden_state:
            self._check_hidden_state(name, state[name])

    def _check_hidden_state(self, name, value):
        """Validate one hidden-state entry; the default accepts lists of finite numbers."""
        values = value if isinstance(value, list) else [value]
        if not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
                   for v in values):
            self._fail(f"{self.instance_name}: fmi2SetFMUstate: hidden state {name} = "
                       f"{value!r} is not a list of finite numbers")

    def _set_fmu_state(self, state):
        self._check_state(state)
        state = dict(state)
        state.pop(STATE_MARKER)
        hidden = {name: state.pop(name) for name in self.hidden_state + self._BOOKKEEPING
                  if name in state}
        faults = state.pop("_input_faults", {})
        super()._set_fmu_state(state)
        for name, value in hidden.items():
            setattr(self, name, tuple(value) if isinstance(value, list) else value)
        self._input_faults = dict(faults)
        self._initial_outputs_stale = True

    # -- to implement --------------------------------------------------------------------------
    def initialize(self):
        """Validate parameters and set up; raise ValueError naming the bad parameter."""

    def initial_outputs(self):
        """Set the outputs from the current parameters and inputs during initialisation mode.

        Called lazily when an importer reads a Real in initialisation mode after something was
        set (FMI 2.0 allows ``fmi2GetReal`` there, and libcosim uses it to propagate initial
        values along connections). The default does nothing (outputs keep their previous
        values); a subclass whose initial outputs are cheap to compute overrides it. Exceptions
        are logged as warnings, not raised.
        """

    def step(self, current_time: float, step_size: float) -> bool:
        raise NotImplementedError


# The entry points the base inherits from Fmi2Slave unchanged get the same protection.
for _name in _ENTRY_POINTS:
    if _name not in WAcrobotSlaveBase.__dict__:
        setattr(WAcrobotSlaveBase, _name, getattr(Fmi2Slave, _name))
_guard_entry_points(WAcrobotSlaveBase)
