"""The plant's Model Exchange interface against the reference traces (fmpy's CVode integrates).

The reference cases hold the torques over each communication step, as the co-simulation plant
does. Here the host integrates: at each communication point the torques are set, CVode is
re-initialised (the right-hand side jumps there) and integrates to the next point at the
tolerance given. The same cases, compare windows and tolerances as ``wacrobot verify-plant``.
"""
from __future__ import annotations

import shutil
import time as _time
from pathlib import Path

from plant.errors import WAcrobotError

from ..engine.fmu_log import FmuLog
from ..input_files import missing_file_reason
from .cases import INPUTS, SIGNALS, find_reference_dir, load_cases
from .compare import CaseResult, Verification, compare
from .plants import simulate
from .traces import read_reference

__all__ = ["MePlant", "DEFAULT_RTOL", "run_case_me", "verify_fmu_me", "NoModelExchange"]


class NoModelExchange(WAcrobotError, ValueError):
    """The FMU has no Model Exchange interface."""

#: CVode relative tolerance (absolute tolerance: the same times the unit nominals).
DEFAULT_RTOL = 1e-12


class _NoInput:
    """fmpy's CVode wrapper calls ``input.apply`` only from root functions (there are none)."""

    def apply(self, t):
        pass


class MePlant:
    """The plant FMU's Model Exchange interface, driven like :class:`FmuPlant` (step by step).

    Parameters
    ----------
    fmu_path : path
        An FMU with a ``<ModelExchange>`` element (the native plant).
    parameters, initial : dict, optional
        Start values (parameters, ``*_start``).
    rtol : float
        CVode relative tolerance.
    """

    def __init__(self, fmu_path, parameters=None, initial=None, log=None, rtol=DEFAULT_RTOL):
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Model
        from fmpy.fmi3 import FMU3Model
        from fmpy.sundials import CVodeSolver

        from ..engine.fmi_binding import binding_for

        md = read_model_description(str(fmu_path))
        if md.modelExchange is None:
            raise NoModelExchange(f"{fmu_path} has no Model Exchange interface (a pythonfmu FMU is "
                             "co-simulation only; build the native plant: wacrobot build --native)")
        self.log = FmuLog() if log is None else log
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        from ..run_output import scratch_folder

        # A scratch folder: one a killed verify-plant left is removed by the next.
        self._dir = extract(str(fmu_path), unzipdir=str(scratch_folder("me").__enter__()))
        # FMI 2.0 or 3.0, from the model description: the calls that differ are chosen here.
        self.binding = binding = binding_for(md)
        fmi3 = binding.version.startswith("3")
        self.fmu = (FMU3Model if fmi3 else FMU2Model)(
            guid=md.guid, unzipDirectory=self._dir,
            modelIdentifier=md.modelExchange.modelIdentifier, instanceName="plant_me")
        binding.instantiate(self.fmu, self.log, "plant_me")
        self._open = True
        values = dict(parameters or {})
        values.update(initial or {})
        variables = {v.name: v for v in md.modelVariables}
        try:
            # The engine's order: set up (FMI 2.0), start values by type, enter (FMI 3.0: with
            # the start time).
            dll, c = self.fmu.dll, self.fmu.component
            status = binding.setup(dll, c, 0.0, None)
            if status is not None:
                self._check(binding.SETUP, status)
            for name, value in values.items():
                self._check(*binding.set_start(dll, c, variables[name], value))
            self._check(binding.ENTER, binding.enter_initialization(dll, c, 0.0, None))
            self.fmu.exitInitializationMode()
            (self.fmu.updateDiscreteStates if fmi3 else self.fmu.newDiscreteStates)()
            self.fmu.enterContinuousTimeMode()
        except Exception:
            self.close()
            raise
        self.nx = md.numberOfContinuousStates
        self._solver = CVodeSolver(
            nx=self.nx, nz=0, get_x=self.fmu.getContinuousStates,
            set_x=self.fmu.setContinuousStates,
            get_dx=self.fmu.getContinuousStateDerivatives if fmi3 else self.fmu.getDerivatives,
            get_z=self.fmu.getEventIndicators,
            get_nominals=self.fmu.getNominalsOfContinuousStates, set_time=self.fmu.setTime,
            input=_NoInput(), startTime=0.0, maxStep=1e-2, relativeTolerance=rtol,
            maxNumSteps=100000)
        self._get_reals = self.fmu.getFloat64 if fmi3 else self.fmu.getReal
        self._set_reals = self.fmu.setFloat64 if fmi3 else self.fmu.setReal
        self._out_vrs = [self.vr[n] for n in SIGNALS]
        self._in_vrs = [self.vr[n] for n in INPUTS]

    def _check(self, call, status):
        if status > 1:
            from fmpy.fmi1 import FMICallException
            raise FMICallException(function=call, status=status)

    def outputs(self) -> list:
        return self._get_reals(self._out_vrs)

    def step(self, t, h, tau1, tau2):
        """Hold (tau1, tau2) and integrate from t to t + h."""
        self.fmu.setTime(t)
        self._set_reals(self._in_vrs, [tau1, tau2])
        self._solver.reset(t)   # the right-hand side jumps with the torques
        t_end = t + h
        reached = t
        while reached < t_end - 1e-12 * max(1.0, abs(t_end)):
            _, _, reached = self._solver.step(reached, t_end)
        self.fmu.setTime(t_end)
        self.fmu.completedIntegratorStep()

    def close(self):
        if getattr(self, "_open", False):
            self._open = False
            try:
                self.fmu.terminate()
            except Exception:   # already in an error state: free anyway
                pass
            self.fmu.freeInstance()
        shutil.rmtree(getattr(self, "_dir", ""), ignore_errors=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def run_case_me(fmu_path, case, reference_dir, rtol=DEFAULT_RTOL, echo=None) -> CaseResult:
    """Run ``case`` through the Model Exchange interface up to its window and compare."""
    reference = read_reference(case, reference_dir)
    log = FmuLog(echo=echo)
    t0 = _time.perf_counter()
    try:
        with MePlant(fmu_path, case.parameters, case.initial, log=log, rtol=rtol) as fmu:
            trace = simulate(fmu, case, until=case.window_end)
    except NoModelExchange:
        raise
    except Exception as exc:   # an FMI call or CVode failed: a failed case, not a traceback
        detail = "; ".join(log.errors())
        return CaseResult(case, error=f"{type(exc).__name__}: {exc}"
                          + (f": {detail}" if detail else ""),
                          wall_time=_time.perf_counter() - t0)
    return CaseResult(case, compare(case, reference, trace), wall_time=_time.perf_counter() - t0)


def verify_fmu_me(fmu_path, reference_dir=None, cases=None, echo=None,
                  rtol=DEFAULT_RTOL) -> Verification:
    """:func:`scenarios.verification.compare.verify_fmu` through Model Exchange + CVode.

    Raises
    ------
    NoModelExchange
        The FMU is co-simulation only (e.g. a pythonfmu FMU).
    FileNotFoundError, CaseError, TraceError
        As ``verify_fmu``.
    """
    from fmpy import read_model_description

    fmu_path = Path(fmu_path)
    if missing_file_reason(fmu_path):
        raise FileNotFoundError(f"plant FMU {fmu_path}: {missing_file_reason(fmu_path)}")
    if read_model_description(str(fmu_path)).modelExchange is None:
        raise NoModelExchange(f"{fmu_path} has no Model Exchange interface (a pythonfmu FMU is "
                              "co-simulation only; build the native plant: wacrobot build "
                              "--native)")
    reference_dir = find_reference_dir(reference_dir)
    selected = load_cases(reference_dir, cases)
    for case in selected:
        read_reference(case, reference_dir)
    results = [run_case_me(fmu_path, case, reference_dir, rtol, echo=echo) for case in selected]
    return Verification(fmu_path, reference_dir, results)
