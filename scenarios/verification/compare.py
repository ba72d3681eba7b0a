"""Run a plant FMU through reference cases and compare its trace with the reference traces.

Each toleranced signal is compared as the largest absolute error over the case's window
[0, window_end] against its tolerance; the applied torques must be the reference's (same law,
same sampling), or the comparison would judge the wrong experiment.
"""
from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..engine.fmu_log import FmuLog
from ..engine.stepper import FmuContractError
from ..input_files import missing_file_reason
from .cases import INPUTS, Case, find_reference_dir, load_cases
from .plants import FmuPlant, check_host_can_run, simulate
from .traces import read_reference

__all__ = ["ComparisonRow", "CaseResult", "Verification", "compare", "run_case", "verify_fmu"]


@dataclass(frozen=True)
class ComparisonRow:
    """One signal of one case: its largest error, where it occurred, and the verdict."""

    case: str
    signal: str
    max_error: float
    tolerance: float
    window_end: float
    passed: bool
    note: str = ""
    #: Time of the largest error [s] (NaN when no error could be computed).
    time: float = math.nan

    @property
    def ratio(self) -> float:
        """max_error / tolerance (inf for a missing or non-finite signal)."""
        return self.max_error / self.tolerance if self.tolerance > 0 else math.inf


@dataclass
class CaseResult:
    """The outcome of one case: its rows, or the FMU error that stopped it."""

    case: Case
    rows: list = field(default_factory=list)
    #: What stopped the FMU (status and its own log messages), or "".
    error: str = ""
    wall_time: float = 0.0

    @property
    def passed(self) -> bool:
        return not self.error and all(r.passed for r in self.rows)

    @property
    def failed_rows(self) -> list:
        """Failing rows, worst (largest error/tolerance) first."""
        return sorted((r for r in self.rows if not r.passed), key=lambda r: -r.ratio)


@dataclass
class Verification:
    """Every case run on one FMU."""

    fmu: Path
    reference_dir: Path
    results: list

    @property
    def passed(self) -> bool:
        return all(r.passed for r in self.results)

    @property
    def rows(self) -> list:
        return [row for r in self.results for row in r.rows]


def compare(case: Case, reference: dict, trace: dict) -> list:
    """Largest absolute error of every toleranced signal over [0, window_end].

    Both traces must share the communication grid; a missing or non-finite value fails.
    """
    t_ref = np.asarray(reference["time"])
    inside = t_ref <= case.window_end + 1e-9
    n = int(inside.sum())
    rows = []
    for signal, tol in case.tolerances.items():
        note, at = "", math.nan
        got = np.asarray(trace.get(signal, []), float)
        if signal not in reference:
            err, note = math.inf, "signal missing from the reference trace"
        elif len(got) < n or len(trace.get("time", [])) < n:
            err, note = math.inf, f"trace ends early ({len(got)} of {n} points)"
        elif not np.allclose(np.asarray(trace["time"])[:n], t_ref[:n], rtol=0, atol=1e-9):
            err, note = math.inf, "time grids differ"
        else:
            diff = np.abs(got[:n] - np.asarray(reference[signal])[:n])
            finite = np.isfinite(diff)
            if finite.all():
                k = int(np.argmax(diff))
                err, at = float(diff[k]), float(t_ref[k])
            else:
                k = int(np.argmin(finite))
                err, at, note = math.inf, float(t_ref[k]), "non-finite value"
        rows.append(ComparisonRow(case.name, signal, err, tol, case.window_end,
                                  bool(err <= tol), note, at))
    for name in INPUTS:
        got = np.asarray(trace.get(name, []), float)
        ok = (name in reference and len(got) >= n
              and np.allclose(got[:n], reference[name][:n], rtol=0, atol=1e-12))
        if not ok:
            rows.append(ComparisonRow(case.name, name, math.inf, 0.0, case.window_end, False,
                                      "applied torques differ from the reference"))
    return rows


def run_case(fmu_path, case: Case, reference_dir, echo=None, unzip_dir=None) -> CaseResult:
    """Run ``case`` on the plant FMU up to its window and compare.

    An FMI error of the FMU ends the case with :attr:`CaseResult.error` set (the FMU's own log
    messages included). A wrong FMU (missing contract variable) raises
    :class:`~scenarios.engine.stepper.FmuContractError`: that is bad input, not a failed case.
    """
    from fmpy.fmi1 import FMICallException

    reference = read_reference(case, reference_dir)
    log = FmuLog(echo=echo)
    t0 = _time.perf_counter()
    try:
        with FmuPlant(fmu_path, case.parameters, case.initial, log=log,
                      unzip_dir=unzip_dir) as fmu:
            trace = simulate(fmu, case, until=case.window_end)
    except FmuContractError:
        raise
    except (FMICallException, Exception) as exc:   # fmpy raises a bare Exception on instantiate
        detail = "; ".join(log.errors())
        return CaseResult(case, error=f"{exc}" + (f": {detail}" if detail else ""),
                          wall_time=_time.perf_counter() - t0)
    return CaseResult(case, compare(case, reference, trace), wall_time=_time.perf_counter() - t0)


def verify_fmu(fmu_path, reference_dir=None, cases=None, echo=None) -> Verification:
    """Run every reference case (or the named ``cases``) on the plant FMU.

    Parameters
    ----------
    fmu_path : path
    reference_dir : path, optional
        Default: the cases shipped with the package.
    cases : iterable of str, optional
        Case names to run (default: all).
    echo : file, optional
        Where FMU messages of status warning and above are printed as they arrive.

    Raises
    ------
    FileNotFoundError
        The FMU, the folder, a named case or a trace is missing.
    scenarios.verification.cases.CaseError, scenarios.verification.traces.TraceError
        A malformed case or trace.
    scenarios.engine.stepper.FmuContractError
        Not a plant FMU, a case sets a parameter the FMU lacks, or a pythonfmu FMU bundles code
        other than this process runs (:func:`~scenarios.verification.plants.check_host_can_run`).
    """
    fmu_path = Path(fmu_path)
    if missing_file_reason(fmu_path):
        raise FileNotFoundError(f"plant FMU {fmu_path}: {missing_file_reason(fmu_path)}")
    reference_dir = find_reference_dir(reference_dir)
    selected = load_cases(reference_dir, cases)
    for case in selected:             # a bad trace is bad input: found before anything runs
        read_reference(case, reference_dir)
    check_host_can_run(fmu_path)
    results = [run_case(fmu_path, case, reference_dir, echo=echo) for case in selected]
    return Verification(fmu_path, reference_dir, results)
