"""The plants a case drives: the plant FMU (through the engine's stepper) or the model in-process.

Both offer ``outputs()`` (the :data:`~scenarios.verification.cases.SIGNALS`, in order) and
``step(t, h, tau1, tau2)``, so :func:`simulate` and the comparison run identically on either;
this is how a test runs a deliberately altered model through the very code ``verify-plant`` uses.
"""
from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np

import plant

from ..engine.stepper import FmuContractError, FmuStepper
from .cases import INPUTS, SIGNALS, Case, time_grid

__all__ = ["FmuPlant", "ModelPlant", "simulate", "HostMismatchError", "check_host_can_run"]


class HostMismatchError(FmuContractError):
    """A pythonfmu FMU bundles code that differs from the code this process already runs."""


def check_host_can_run(fmu_path):
    """Refuse, before instantiation, a pythonfmu FMU this process cannot run faithfully.

    Every pythonfmu FMU runs in the host's interpreter and shares its ``sys.modules``: if this
    process already imported ``plant`` (the ``wacrobot`` command does) and the FMU bundles a
    different ``plant``, the FMU would run the host's copy; its instantiation refuses that
    (:mod:`fmu_src.runtime.provenance`). This check says so up front, as bad input. FMUs without
    a build fingerprint (native builds, other tools) pass.

    Raises
    ------
    HostMismatchError
        Naming the differing packages and what to do.
    """
    from fmu_src.runtime.provenance import bundled_code_problems

    from ..engine.master import load_fmu
    from ..limits import check_pythonfmu_contents

    try:
        check_pythonfmu_contents(fmu_path)   # a missing slave module crashes the host
    except (OSError, zipfile.BadZipFile):
        pass                                 # FmuStepper reports an unreadable FMU
    try:
        _, unzip_dir = load_fmu(fmu_path)
    except FileNotFoundError:
        raise
    except Exception:
        return                       # FmuStepper reports an unreadable FMU with its reason
    resources = Path(unzip_dir) / "resources"
    slave = resources / "slavemodule.txt"
    module = slave.read_text(encoding="utf-8").strip() if slave.is_file() else ""
    problems = bundled_code_problems(resources, module)
    if problems:
        raise HostMismatchError(
            f"{Path(fmu_path).name} bundles code that differs from this wacrobot installation "
            f"({'; '.join(problems)}); a pythonfmu FMU shares the host's interpreter, so verify "
            "it with the wacrobot that built it (pip install that version)")


class FmuPlant(FmuStepper):
    """A plant FMU with the WAcrobot plant contract: inputs ``tau1, tau2``, the SIGNALS out.

    Parameters
    ----------
    fmu_path : path
    parameters, initial : dict, optional
        Start values (FMU names); ``initial`` is applied after ``parameters``.
    log, instance_name, unzip_dir
        As for :class:`~scenarios.engine.stepper.FmuStepper`.

    Raises
    ------
    scenarios.engine.stepper.FmuContractError
        The FMU lacks a contract variable (e.g. the controller FMU was given).
    """

    def __init__(self, fmu_path, parameters=None, initial=None, log=None,
                 instance_name="plant", unzip_dir=None):
        values = dict(parameters or {})
        values.update(initial or {})
        try:
            super().__init__(fmu_path, INPUTS, SIGNALS, values, log=log,
                             instance_name=instance_name, unzip_dir=unzip_dir)
        except FmuContractError as exc:
            raise FmuContractError(f"not a WAcrobot plant FMU (Real inputs tau1, tau2; outputs "
                                   f"{', '.join(SIGNALS)}): {exc}") from None

    def outputs(self) -> list:
        return self.get()

    def step(self, t, h, tau1, tau2):
        super().step(t, h, (tau1, tau2))


class ModelPlant:
    """The same interface in-process: ``plant.advance`` on a :class:`plant.WAcrobotModel`."""

    def __init__(self, model, initial_state, max_substep=None):
        self.model = model
        self._advance = plant.advance
        self.max_substep = plant.DEFAULT_MAX_SUBSTEP if max_substep is None else max_substep
        self.x = tuple(float(v) for v in initial_state)

    def outputs(self) -> list:
        x = self.x
        return [*x, x[1] + x[2], self.model.params.l1 * x[0], self.model.energy(*x)]

    def step(self, t, h, tau1, tau2):
        self.x = self._advance(self.model.derivatives, self.x, tau1, tau2, h, self.max_substep)

    def close(self):
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def simulate(driven, case: Case, until=None) -> dict:
    """Drive ``driven`` (FmuPlant or ModelPlant) through ``case``; name -> array incl. time.

    The torques are evaluated at each communication point and held over the step, as in the
    reference. Simulation stops after ``until`` [s] (default: the case's stop time). An FMI
    error propagates; the rows produced so far are lost with it (the caller reports the error).
    """
    times = time_grid(case)
    if until is not None:
        times = times[times <= until + 0.5 * case.step]
    rows, taus = [], []
    for k, t in enumerate(times):
        rows.append(driven.outputs())
        taus.append(case.torques(float(t)))
        if k + 1 < len(times):
            driven.step(float(t), float(times[k + 1] - t), *taus[-1])
    out = {"time": times}
    data = np.array(rows, float).reshape(len(times), len(SIGNALS))
    for i, n in enumerate(SIGNALS):
        out[n] = data[:, i]
    taus = np.array(taus, float).reshape(len(times), len(INPUTS))
    for i, n in enumerate(INPUTS):
        out[n] = taus[:, i]
    return out
