"""One FMU stepped by the caller: the engine's single-FMU driver.

:class:`~scenarios.engine.master.Master` runs a whole system to its stop time; a
:class:`FmuStepper` hands one co-simulation FMU to the caller, who sets its inputs, steps it and
reads its outputs one communication point at a time (a verification loop, a test that saves and
restores FMU states). Both load the FMU with :func:`~scenarios.engine.master.load_fmu`, capture
its log with :class:`~scenarios.engine.fmu_log.FmuLog` and follow the same shutdown rule.

Nothing here knows a particular model: the stepper sees variable names.
"""
from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

from plant.errors import WAcrobotError

from .fmi_binding import binding_for
from .fmu_log import FmuLog
from .master import load_fmu, release_instance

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
        Variable name -> value applied in initialisation mode, by the type the model description
        declares (Real, Integer/Enumeration, Boolean).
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
    the FMU's own explanation is in :attr:`log`.
    """

    def __init__(self, fmu_path, inputs, outputs, start_values=None, log=None,
                 instance_name="fmu", start_time=0.0, unzip_dir=None):
        from fmpy import read_model_description

        self.fmu_path = Path(fmu_path)
        if not self.fmu_path.is_file():
            raise FileNotFoundError(f"FMU not found: {self.fmu_path}")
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
        self.fmu = self.binding.slave(md, unzip_dir, instance_name)
        self._in_vrs = [self.vr[n] for n in self.input_names]
        self._out_vrs = [self.vr[n] for n in self.output_names]
        self._fatal = False
        self._instantiated = False
        self.binding.instantiate(self.fmu, self.log, instance_name)
        self._instantiated = True
        try:
            self.binding.enter_initialization_mode(self.fmu, start_time)
            for name, value in start_values.items():
                self.binding.set_value(self.fmu, self.variables[name], value)
            self.fmu.exitInitializationMode()
        except Exception as exc:
            self._fatal = getattr(exc, "status", 4) >= 4
            self.close()
            raise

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
        if problems:
            raise FmuContractError(f"{self.fmu_path.name} ({self.model_description.modelName}) "
                                   "does not fit: " + "; ".join(problems))

    def get(self) -> list:
        """The outputs, in the order given at construction."""
        return self.binding.get_reals(self.fmu, self._out_vrs)

    def step(self, t, h, values):
        """Set the inputs to ``values`` (held over the step) and step from ``t`` by ``h``."""
        from fmpy.fmi1 import FMICallException

        self.binding.set_reals(self.fmu, self._in_vrs, [float(v) for v in values])
        try:
            self.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)
        except FMICallException as exc:
            self._fatal = exc.status >= 4     # fmi2Fatal / fmi3Fatal
            raise

    def close(self):
        """Terminate and free the instance, by the engine's one rule
        (:func:`~scenarios.engine.master.release_instance`: nothing after fmi2Fatal)."""
        if not self._instantiated:
            return
        fmu = self.fmu
        handle = SimpleNamespace(instantiated=True, fatal=self._fatal, c=fmu.component,
                                 f_term=getattr(fmu.dll, self.binding.TERMINATE),
                                 f_free=getattr(fmu.dll, self.binding.FREE), fmu=fmu,
                                 binding=self.binding)
        self._instantiated = False
        release_instance(handle, on_error=lambda call, status: self.log.note(
            fmu.instanceName, f"{call} returned status {status}", "error"))

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
