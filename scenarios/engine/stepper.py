"""One FMU stepped by the caller: the engine's single-FMU driver.

:class:`~scenarios.engine.master.Master` runs a whole system to its stop time; a
:class:`FmuStepper` hands one co-simulation FMU to the caller, who sets its inputs, steps it and
reads its outputs one communication point at a time (a verification loop, a test that saves and
restores FMU states). Both load the FMU with :func:`~scenarios.engine.master.load_fmu` and drive
it with the one :class:`~scenarios.engine.driver.FmuDriver` (instantiation, start values, the
initialisation sequence, the shutdown rule), capturing its log with
:class:`~scenarios.engine.fmu_log.FmuLog`.

Nothing here knows a particular model: the stepper sees variable names.
"""
from __future__ import annotations

from pathlib import Path

from plant.errors import WAcrobotError

from ..input_files import missing_file_reason
from .driver import FmuDriver
from .fmi_binding import binding_for
from .fmu_log import FmuLog
from .master import load_fmu

__all__ = ["FmuStepper", "FmuContractError"]


class FmuContractError(WAcrobotError, ValueError):
    """The FMU does not declare the variables the caller needs (wrong FMU for the job)."""


class FmuStepper:
    """An instantiated, initialised co-simulation FMU with named Real inputs and outputs.

    FMI 2.0 or FMI 3.0 (Float64 inputs and outputs), as its model description says
    (:func:`scenarios.engine.fmi_binding.binding_for`).

    Parameters
    ----------
    fmu_path : path
        The ``.fmu`` file.
    inputs, outputs : sequence of str
        Real inputs set by :meth:`step` and Real outputs read by :meth:`get`, in that order.
    start_values : dict, optional
        Variable name -> value applied before initialisation mode (as the master does), by the
        type the model description declares (Real, Integer/Enumeration, Boolean).
    log : FmuLog, optional
        Receives the FMU's messages (a new one by default); logging is always on.
    instance_name : str
    start_time : float
        Passed to ``fmi2SetupExperiment`` (FMI 3.0: ``fmi3EnterInitializationMode``).
    unzip_dir : path, optional
        An already extracted copy of the FMU (e.g. shared by many instances); by default the
        process-wide extraction of :func:`load_fmu` is used.

    Raises
    ------
    FileNotFoundError
        No such file.
    FmuContractError
        The FMU is not co-simulation, or lacks an input, output or start-value variable
        (one message naming every missing variable).
    fmpy.fmi1.FMICallException
        An FMI call during instantiation or initialisation did not return OK/warning; the
        instance is released as the FMI rules allow (not at all after fmi2Fatal).

    Notes
    -----
    Errors of :meth:`step` and :meth:`get` are fmpy's ``FMICallException`` with the FMI status;
    the FMU's own explanation is in :attr:`log`. :attr:`fmu` is the fmpy object (for calls the
    stepper does not wrap, such as saving and restoring FMU states).
    """

    def __init__(self, fmu_path, inputs, outputs, start_values=None, log=None,
                 instance_name="fmu", start_time=0.0, unzip_dir=None):
        from fmpy import read_model_description

        self.fmu_path = Path(fmu_path)
        if missing_file_reason(self.fmu_path):
            raise FileNotFoundError(f"FMU {self.fmu_path}: {missing_file_reason(self.fmu_path)}")
        try:
            if unzip_dir is None:
                md, unzip_dir = load_fmu(self.fmu_path)
            else:
                md = read_model_description(str(self.fmu_path))
        except ValueError as exc:
            raise FmuContractError(str(exc)) from None
        except Exception as exc:               # not a zip, no modelDescription.xml, bad XML
            raise FmuContractError(f"{self.fmu_path.name} is not a readable FMU: {exc}") from None
        if md.coSimulation is None:
            raise FmuContractError(f"{self.fmu_path.name} is not a co-simulation FMU")
        self.model_description = md
        try:
            self.binding = binding_for(md)   # FMI 2.0 or 3.0, from the model description
        except ValueError as exc:
            raise FmuContractError(f"{self.fmu_path.name}: {exc}") from None
        self.variables = {v.name: v for v in md.modelVariables}
        self.vr = {name: v.valueReference for name, v in self.variables.items()}
        self.input_names, self.output_names = tuple(inputs), tuple(outputs)
        start_values = dict(start_values or {})
        self._check_contract(start_values)
        self.log = FmuLog() if log is None else log
        self.driver = FmuDriver(instance_name, self.binding, md, unzip_dir, self.log)
        self.fmu = self.driver.fmu
        self._in_vrs = [self.vr[n] for n in self.input_names]
        self._out_vrs = [self.vr[n] for n in self.output_names]
        self.driver.instantiate()
        try:
            self.driver.enter_initialization(start_time, None, start_values, self._check)
            self._check(self.binding.EXIT, self.driver.exit_initialization())
        except Exception:
            self.close()
            raise

    def _check(self, call, status):
        """fmpy's FMICallException for discard, error or fatal (the documented errors)."""
        if status > 1:
            from fmpy.fmi1 import FMICallException

            self.driver.fatal = self.driver.fatal or status >= 4
            raise FMICallException(call, status)

    def _check_contract(self, start_values):
        problems = []
        for names, causality in ((self.input_names, "input"), (self.output_names, "output")):
            missing = [n for n in names if n not in self.variables]
            wrong = [n for n in names if n in self.variables
                     and (self.variables[n].causality != causality
                          or self.variables[n].type != self.binding.REAL)]
            if missing:
                problems.append(f"no {causality}s {', '.join(missing)}")
            if wrong:
                problems.append(f"not Real {causality}s: {', '.join(wrong)}")
        unknown = [n for n in start_values if n not in self.variables]
        if unknown:
            problems.append(f"no variables {', '.join(unknown)} to give start values")
        typed = [n for n in start_values if n in self.variables
                 and self.variables[n].type not in self.binding.START_TYPES]
        if typed:
            problems.append(f"start values of {', '.join(typed)} (type "
                            f"{self.variables[typed[0]].type}) are not supported")
        if problems:
            raise FmuContractError(f"{self.fmu_path.name} ({self.model_description.modelName}) "
                                   "does not fit: " + "; ".join(problems))

    def get(self) -> list:
        """The outputs, in the order given at construction."""
        status, values = self.driver.get_reals(self._out_vrs)
        self._check(self.binding.GET_REAL, status)
        return values

    def step(self, t, h, values):
        """Set the inputs to ``values`` (held over the step) and step from ``t`` by ``h``."""
        self._check(self.binding.SET_REAL,
                    self.driver.set_reals(self._in_vrs, [float(v) for v in values]))
        self._check(self.binding.DO_STEP, self.driver.do_step(float(t), float(h)))

    def close(self):
        """Terminate and free the instance, by the engine's one rule
        (:func:`~scenarios.engine.driver.release_instance`: nothing after a fatal status)."""
        name = self.driver.name
        self.driver.release(on_error=lambda call, status: self.log.note(
            name, f"{call} returned status {status}", "error"))

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
