"""The engine's one FMU driver: one co-simulation instance through its FMI binding.

:class:`FmuDriver` owns the lifecycle every host of this project follows, written once:
create the fmpy object, instantiate with logging into an :class:`~scenarios.engine.fmu_log.
FmuLog`, then (:meth:`FmuDriver.enter_initialization`) set up the experiment, apply the start
values by their declared types and enter initialisation mode, in that order; exit
initialisation; set and get Reals and step; and release by the one shutdown rule
(:func:`release_instance`: nothing after a fatal status). The system master
(:class:`~scenarios.engine.master.Master`, whose ``_Instance`` is a driver with the value
buffer's views) and the one-FMU :class:`~scenarios.engine.stepper.FmuStepper` both use it; the
FMI version is the binding's business (:mod:`scenarios.engine.fmi_binding`).

Every call returns the FMI status; the caller decides what a bad status is (the master raises
:class:`~scenarios.engine.master.FMIStatusError` with the FMU's messages, the stepper fmpy's
``FMICallException``): the ``check(call, status)`` callback of :meth:`enter_initialization`.
"""
from __future__ import annotations

import ctypes
from collections.abc import Callable

from .fmi_binding import FMI_CALL

__all__ = ["FmuDriver", "release_instance"]


class FmuDriver:
    """One instance of a co-simulation FMU, driven through its FMI binding.

    Parameters
    ----------
    name : str
        Instance name.
    binding : scenarios.engine.fmi_binding.FmiBinding
        The FMU's FMI version.
    md : fmpy model description
    unzip_dir : path
        The extracted FMU.
    log : FmuLog
        Receives the instance's messages.
    fmu : fmpy slave, optional
        An instance kept from an earlier run (instantiated and reset already); by default a
        new one is created (not instantiated yet).

    Attributes
    ----------
    instantiated, fatal : bool
        Whether the instance exists, and whether it returned a fatal status (after which no
        call may go into it, not even a free).
    c : int
        The component (``fmi2Component`` / ``fmi3Instance``) after :meth:`instantiate`.
    """

    def __init__(self, name, binding, md, unzip_dir, log, fmu=None):
        self.name, self.binding = name, binding
        self.variables = {v.name: v for v in md.modelVariables}
        self.log = log
        self.reused = fmu is not None
        self.fmu = fmu if fmu is not None else binding.slave(md, unzip_dir, name)
        self.instantiated = self.reused
        self.fatal = False
        self.c = 0
        if self.reused:
            self._bind()

    def instantiate(self) -> None:
        """Instantiate (a kept instance is instantiated already); raises if the FMU returns
        NULL (fmpy's exception, with the FMU's messages in the log)."""
        if not self.reused:
            self.binding.instantiate(self.fmu, self.log, self.name)
            self.instantiated = True
            self._bind()

    def _bind(self) -> None:
        dll, binding = self.fmu.dll, self.binding
        self.c = self.fmu.component
        self.c_arg = ctypes.c_void_p(self.c)
        self.f_exit = getattr(dll, binding.EXIT)
        self.f_term = getattr(dll, binding.TERMINATE)
        self.f_free = getattr(dll, binding.FREE)
        # Set, get and step through raw prototypes (no argtypes): the binding's argument tuples
        # are ready ctypes objects, which fmpy's prototypes (e.g. fmi3DoStep's bool pointers)
        # would refuse.
        addresses = binding.hot_addresses(dll)
        self.f_set, self.f_get, self.f_step = (FMI_CALL(addresses[k])
                                               for k in ("set", "get", "step"))

    def enter_initialization(self, start_time: float, stop_time: float | None,
                             start_values: dict, check: Callable[[str, int], None]) -> None:
        """Set up the experiment, apply ``start_values`` (name -> value, by the declared type)
        and enter initialisation mode: the one order of every host here.

        ``check(call, status)`` is called after each call (it raises for a bad status).
        """
        dll, binding = self.fmu.dll, self.binding
        status = binding.setup(dll, self.c, start_time, stop_time)
        if status is not None:
            check(binding.SETUP, status)
        for name, value in start_values.items():
            call, status = binding.set_start(dll, self.c, self.variables[name], value)
            check(f"{call}({name}={value!r})", status)
        check(binding.ENTER, binding.enter_initialization(dll, self.c, start_time, stop_time))

    def exit_initialization(self) -> int:
        return self.f_exit(self.c)

    def set_reals(self, vrs, values) -> int:
        """Set Reals (Float64) ``values`` at value references ``vrs``; the status."""
        n = len(vrs)
        return self.f_set(
            *self.binding.values_args(self.c_arg, (ctypes.c_uint32 * n)(*vrs), ctypes.c_size_t(n),
                                      (ctypes.c_double * n)(*values)))

    def get_reals(self, vrs) -> tuple[int, list]:
        """``(status, values)`` of the Reals (Float64) at value references ``vrs``."""
        n = len(vrs)
        out = (ctypes.c_double * n)()
        status = self.f_get(
            *self.binding.values_args(self.c_arg, (ctypes.c_uint32 * n)(*vrs), ctypes.c_size_t(n),
                                      out))
        return status, list(out)

    def do_step(self, t: float, h: float) -> int:
        """One communication step from ``t`` by ``h``; the status."""
        args = self.binding.step_args(self.c_arg, ctypes.c_double(t), ctypes.c_double(h))
        return self.f_step(*args)

    def release(self, on_error=None) -> None:
        """Terminate and free by the one rule (:func:`release_instance`)."""
        release_instance(self, on_error)


def release_instance(inst, on_error=None):
    """Terminate and free an :class:`FmuDriver`, unless it returned a fatal status.

    The one rule for every host in this project: after fmi2Fatal / fmi3Fatal the FMI standard
    forbids any further call into the instance, the free included, and unloading its library
    under it is no safer, so such an instance is leaked on purpose (its logger callbacks are kept
    alive by :mod:`scenarios.engine.fmu_log`). Otherwise terminate, free and the library unload
    always happen, even when terminate fails.

    Parameters
    ----------
    inst : FmuDriver
    on_error : callable, optional
        ``on_error(call, status)`` for a terminate that returned discard or worse.
    """
    if not inst.instantiated:
        return
    if inst.fatal:
        inst.instantiated = False
        return
    try:
        status = inst.f_term(inst.c)
        if status > 1 and on_error is not None:
            on_error(inst.binding.TERMINATE, status)
    finally:
        inst.f_free(inst.c)
        inst.instantiated = False
        try:
            inst.fmu.freeLibrary()
        except Exception:   # pragma: no cover
            pass
