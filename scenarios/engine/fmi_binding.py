"""What differs between FMI 2.0 and FMI 3.0 Co-Simulation for our hosts, behind one seam.

The engine's drivers (:class:`scenarios.engine.master.Master`, :class:`scenarios.engine.stepper
.FmuStepper`) are written once; the FMI version of an FMU, read from its model description,
picks a binding object (:func:`binding_for`) that knows that version's function names, types,
argument lists and call sequence. Nothing else in the engine tests the version.

The hot-loop calls go through raw ctypes prototypes taking ready ctypes arguments (see
:data:`FMI_CALL`): a binding builds each call's argument tuple once per instance, so a step is
``f_step(*step_args)`` whatever the version (FMI 3.0's extra arguments, the number of values and
the step's output flags, are in the tuple).
"""
from __future__ import annotations

import ctypes

__all__ = ["FmiBinding", "Fmi2Binding", "Fmi3Binding", "binding_for", "FMI_CALL",
           "address_of"]

#: The hot loop's FMI functions: an int status, no declared argument types, so every argument is
#: passed as a ready ctypes object of the C type with no conversion per call (fmpy's bindings
#: convert on each call: ~0.2 us of the ~0.6 us a call costs).
FMI_CALL = ctypes.CFUNCTYPE(ctypes.c_int)


def address_of(function) -> int:
    """The C address of a ctypes function of a loaded library."""
    address = ctypes.cast(function, ctypes.c_void_p).value
    if address is None:   # pragma: no cover - a loaded function is never NULL
        raise ValueError("NULL function pointer")
    return address


class FmiBinding:
    """One FMI version's Co-Simulation API as our hosts use it (see the subclasses)."""

    #: ``fmiVersion`` prefix of the model descriptions this binding drives.
    version = ""
    #: Call names, as messages and errors name them.
    INSTANTIATE = SET_REAL = GET_REAL = DO_STEP = SETUP = ENTER = EXIT = TERMINATE = ""
    FREE = RESET = ""
    #: fmpy's type name of a Real (FMI 2.0) / Float64 (FMI 3.0) variable.
    REAL = ""
    #: Variable types a start value may have.
    START_TYPES: tuple = ()

    def status_name(self, status: int) -> str:
        """``fmi2Error``, ``fmi3Discard``, ...: the status as this version spells it."""
        labels = ("OK", "Warning", "Discard", "Error", "Fatal", "Pending")
        label = labels[status] if 0 <= status < len(labels) else f"<illegal status {status}>"
        return f"fmi{self.version[0]}{label}"

    def slave(self, md, unzip_dir, instance_name):
        """The fmpy object of one Co-Simulation instance (not instantiated yet)."""
        raise NotImplementedError

    def instantiate(self, fmu, log, instance_name) -> None:
        """Instantiate with logging on, messages into ``log`` (an :class:`FmuLog`); raises
        if the FMU returns NULL."""
        raise NotImplementedError

    def setup(self, dll, c, start_time, stop_time):
        """The call before the start values (FMI 2.0: fmi2SetupExperiment): its status, or
        None if the version has none."""
        raise NotImplementedError

    def enter_initialization(self, dll, c, start_time, stop_time) -> int:
        raise NotImplementedError

    def hot_addresses(self, dll) -> dict:
        """The C addresses of the hot loop's calls: ``{"set", "get", "step"}`` -> int (for
        :data:`FMI_CALL` prototypes and the C loop of :mod:`scenarios.engine.step_loop`)."""
        return {key: address_of(getattr(dll, name)) for key, name in
                (("set", self.SET_REAL), ("get", self.GET_REAL), ("step", self.DO_STEP))}

    def values_args(self, c, vr_arg, n_arg, values_arg) -> tuple:
        """The argument tuple of a set/get of ``n`` Reals (``vr_arg``, ``values_arg``: c_void_p
        addresses; ``n_arg``: c_size_t)."""
        raise NotImplementedError

    def step_args(self, c, t_arg, h_arg) -> tuple:
        """The argument tuple of a step from ``t_arg`` by ``h_arg`` (c_double objects updated in
        place by the loop)."""
        raise NotImplementedError

    def terminate_requested(self, step_args) -> bool:
        """Whether the last step with ``step_args`` asked the master to stop (FMI 3.0's
        terminateSimulation); FMI 2.0 has no such flag."""
        return False

    def set_start(self, dll, c, variable, value) -> tuple:
        """Set one start value by its declared type; return ``(call name, status)``."""
        raise NotImplementedError


class Fmi2Binding(FmiBinding):
    """FMI 2.0 Co-Simulation."""

    version = "2.0"
    INSTANTIATE, SET_REAL, GET_REAL, DO_STEP = ("fmi2Instantiate", "fmi2SetReal", "fmi2GetReal",
                                                "fmi2DoStep")
    SETUP, ENTER, EXIT, TERMINATE = ("fmi2SetupExperiment", "fmi2EnterInitializationMode",
                                     "fmi2ExitInitializationMode", "fmi2Terminate")
    FREE, RESET = "fmi2FreeInstance", "fmi2Reset"
    REAL = "Real"
    START_TYPES = ("Real", "Integer", "Enumeration", "Boolean")

    def slave(self, md, unzip_dir, instance_name):
        from fmpy.fmi2 import FMU2Slave
        return FMU2Slave(guid=md.guid, unzipDirectory=str(unzip_dir),
                         modelIdentifier=md.coSimulation.modelIdentifier,
                         instanceName=instance_name)

    def instantiate(self, fmu, log, instance_name) -> None:
        fmu.instantiate(callbacks=log.callbacks, loggingOn=True)

    def setup(self, dll, c, start_time, stop_time):
        return dll.fmi2SetupExperiment(c, 0, ctypes.c_double(0.0), ctypes.c_double(start_time),
                                       int(stop_time is not None),
                                       ctypes.c_double(stop_time or 0.0))

    def enter_initialization(self, dll, c, start_time, stop_time) -> int:
        return dll.fmi2EnterInitializationMode(c)

    def values_args(self, c, vr_arg, n_arg, values_arg) -> tuple:
        # fmi2SetReal / fmi2GetReal(component, const fmi2ValueReference vr[], size_t nvr, v[])
        return (c, vr_arg, n_arg, values_arg)

    def step_args(self, c, t_arg, h_arg) -> tuple:
        # fmi2DoStep(component, currentCommunicationPoint, communicationStepSize,
        #            noSetFMUStatePriorToCurrentPoint)
        return (c, t_arg, h_arg, ctypes.c_int(1))

    def set_start(self, dll, c, variable, value) -> tuple:
        vr = (ctypes.c_uint * 1)(variable.valueReference)
        if variable.type == "Real":
            return "fmi2SetReal", dll.fmi2SetReal(c, vr, 1, (ctypes.c_double * 1)(float(value)))
        if variable.type in ("Integer", "Enumeration"):
            return "fmi2SetInteger", dll.fmi2SetInteger(c, vr, 1, (ctypes.c_int * 1)(int(value)))
        return "fmi2SetBoolean", dll.fmi2SetBoolean(c, vr, 1,
                                                    (ctypes.c_int * 1)(int(bool(value))))


class Fmi3Binding(FmiBinding):
    """FMI 3.0 Co-Simulation without Event Mode, early return or intermediate update."""

    version = "3.0"
    INSTANTIATE, SET_REAL, GET_REAL, DO_STEP = ("fmi3InstantiateCoSimulation", "fmi3SetFloat64",
                                                "fmi3GetFloat64", "fmi3DoStep")
    SETUP, ENTER, EXIT, TERMINATE = ("fmi3EnterInitializationMode",
                                     "fmi3EnterInitializationMode",
                                     "fmi3ExitInitializationMode", "fmi3Terminate")
    FREE, RESET = "fmi3FreeInstance", "fmi3Reset"
    REAL = "Float64"
    START_TYPES = ("Float64", "Int32", "Enumeration", "Boolean")

    def slave(self, md, unzip_dir, instance_name):
        from fmpy.fmi3 import FMU3Slave
        return FMU3Slave(guid=md.guid, unzipDirectory=str(unzip_dir),
                         modelIdentifier=md.coSimulation.modelIdentifier,
                         instanceName=instance_name)

    def instantiate(self, fmu, log, instance_name) -> None:
        fmu.instantiate(loggingOn=True, logMessage=log.fmi3_callback(instance_name))

    def setup(self, dll, c, start_time, stop_time):
        return None   # the start and stop times come with fmi3EnterInitializationMode

    def enter_initialization(self, dll, c, start_time, stop_time) -> int:
        return dll.fmi3EnterInitializationMode(c, ctypes.c_bool(False), ctypes.c_double(0.0),
                                               ctypes.c_double(start_time),
                                               ctypes.c_bool(stop_time is not None),
                                               ctypes.c_double(stop_time or 0.0))

    def values_args(self, c, vr_arg, n_arg, values_arg) -> tuple:
        # fmi3SetFloat64 / fmi3GetFloat64(instance, const fmi3ValueReference vr[], size_t nvr,
        #                                 fmi3Float64 values[], size_t nValues)
        return (c, vr_arg, n_arg, values_arg, n_arg)

    def step_args(self, c, t_arg, h_arg) -> tuple:
        # fmi3DoStep(instance, currentCommunicationPoint, communicationStepSize,
        #            noSetFMUStatePriorToCurrentPoint, *eventHandlingNeeded,
        #            *terminateSimulation, *earlyReturn, *lastSuccessfulTime)
        flags = (ctypes.c_bool * 3)()
        last = ctypes.c_double()
        base = ctypes.addressof(flags)
        args = _StepArgs((c, t_arg, h_arg, ctypes.c_bool(True), ctypes.c_void_p(base),
                          ctypes.c_void_p(base + 1), ctypes.c_void_p(base + 2),
                          ctypes.c_void_p(ctypes.addressof(last))))
        args.outputs = (flags, last)   # the step's output buffers live as long as the args
        return args

    def terminate_requested(self, step_args) -> bool:
        return bool(step_args.outputs[0][1])

    def set_start(self, dll, c, variable, value) -> tuple:
        vr = (ctypes.c_uint32 * 1)(variable.valueReference)
        if variable.type == "Float64":
            return "fmi3SetFloat64", dll.fmi3SetFloat64(c, vr, ctypes.c_size_t(1),
                                                        (ctypes.c_double * 1)(float(value)),
                                                        ctypes.c_size_t(1))
        if variable.type == "Int32":
            return "fmi3SetInt32", dll.fmi3SetInt32(c, vr, ctypes.c_size_t(1),
                                                    (ctypes.c_int32 * 1)(int(value)),
                                                    ctypes.c_size_t(1))
        if variable.type == "Enumeration":
            return "fmi3SetInt64", dll.fmi3SetInt64(c, vr, ctypes.c_size_t(1),
                                                    (ctypes.c_int64 * 1)(int(value)),
                                                    ctypes.c_size_t(1))
        return "fmi3SetBoolean", dll.fmi3SetBoolean(c, vr, ctypes.c_size_t(1),
                                                    (ctypes.c_bool * 1)(bool(value)),
                                                    ctypes.c_size_t(1))


class _StepArgs(tuple):
    """A step's argument tuple that also holds the buffers its pointers point into."""

    outputs: tuple = ()


_BINDINGS = {"2": Fmi2Binding, "3": Fmi3Binding}


def binding_for(md) -> FmiBinding:
    """The binding of the FMU whose fmpy model description is ``md`` (by ``fmiVersion``).

    Raises
    ------
    ValueError
        One line for an FMI version the engine does not drive (FMI 1.0).
    """
    version = str(md.fmiVersion)
    cls = _BINDINGS.get(version[:1])
    if cls is None:
        raise ValueError(f"FMI {version} FMUs are not supported (FMI 2.0 and 3.0 are)")
    return cls()
