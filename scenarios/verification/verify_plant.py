"""``wacrobot verify-plant [FMU]``: run the plant FMU through the reference cases and compare.

The reference cases live in ``tests/reference/`` (``<case>.json`` definition + ``<case>.csv``
trace in the FMI cross-check CSV format), produced by ``tests/reference/generate.py`` with an
independent sympy-derived model integrated by scipy's DOP853 at rtol = 1e-12. This module owns
the case schema, the torque laws, the CSV format and the comparison, so the generator, this
command and the tests share one implementation.

A case applies the torques exactly as an FMI importer does: evaluated at each communication
point t_k = k*h and held over [t_k, t_k + h). Each signal is compared, as the max absolute
error over the case's compare window [0, window_end], against its tolerance. Why a window: near
the upright the motion is chaotic (fastest open-loop pole ~17 1/s), so any two correct
integrators part after a while; ``window_end`` is where a correct RK4 integrator stops being
within a tenth of the tolerance (see ``tests/reference/generate.py`` and docs/model.md).
"""
from __future__ import annotations

import csv
import json
import math
import shutil
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

# Imported here, before any FMU runs: a pythonfmu instance prepends its (temporary) resources
# folder to sys.path, and a first import after that would pick the FMU's bundled copy.
import plant

from ..engine.fmu_log import FmuLog

__all__ = ["SIGNALS", "INPUTS", "STATE_NAMES", "Case", "TorqueLaw", "load_cases", "load_case",
           "time_grid", "FmuPlant", "ModelPlant", "simulate", "compare",
           "read_trace", "write_trace", "verify", "find_reference_dir", "ComparisonRow",
           "DEFAULT_FMU"]

STATE_NAMES = plant.STATE_NAMES
#: Plant outputs compared against the reference, in CSV column order.
SIGNALS = STATE_NAMES + ("theta3_abs", "x", "energy")
#: Applied torques, recorded in the CSV (the value held over [t_k, t_k + h)).
INPUTS = ("tau1", "tau2")
DEFAULT_FMU = Path("build") / "fmu" / "WAcrobotPlant.fmu"
_SOURCE_TREE = Path(__file__).resolve().parents[2]


# -- case definitions ---------------------------------------------------------------------------
@dataclass(frozen=True)
class TorqueLaw:
    """tau(t) = offset + amplitude * sin(2 pi frequency t + phase), one per actuator [N.m]."""

    offset: float = 0.0
    amplitude: float = 0.0
    frequency: float = 0.0
    phase: float = 0.0

    def __call__(self, t: float) -> float:
        if self.amplitude == 0.0:
            return self.offset
        return self.offset + self.amplitude * math.sin(2.0 * math.pi * self.frequency * t
                                                       + self.phase)

    def as_dict(self) -> dict:
        return dict(offset=self.offset, amplitude=self.amplitude, frequency=self.frequency,
                    phase=self.phase)


@dataclass(frozen=True)
class Case:
    """One open-loop reference case (see ``tests/reference/*.json``).

    Attributes
    ----------
    name : str
    description : str
    initial : dict
        ``theta1_start`` ... ``omega3_start`` (FMU parameter names) [rad, rad/s].
    tau1, tau2 : TorqueLaw
        Torque laws, sampled at the communication points and held.
    step : float
        Communication step [s].
    stop_time : float
        Last communication point [s] (a multiple of ``step``).
    window_end : float
        Signals are compared over [0, window_end] [s].
    tolerances : dict
        Signal -> max absolute error allowed.
    parameters : dict
        Plant parameter overrides (FMU names); empty means Table 2.
    window_note : str
        How ``window_end`` was chosen.
    """

    name: str
    description: str
    initial: dict
    tau1: TorqueLaw
    tau2: TorqueLaw
    step: float
    stop_time: float
    window_end: float
    tolerances: dict
    parameters: dict = field(default_factory=dict)
    window_note: str = ""

    @property
    def csv_name(self) -> str:
        return f"{self.name}.csv"

    def torques(self, t: float) -> tuple:
        return self.tau1(t), self.tau2(t)

    def initial_state(self) -> tuple:
        return tuple(float(self.initial[f"{n}_start"]) for n in STATE_NAMES)

    def as_dict(self) -> dict:
        return dict(name=self.name, description=self.description, initial=dict(self.initial),
                    tau1=self.tau1.as_dict(), tau2=self.tau2.as_dict(), step=self.step,
                    stop_time=self.stop_time, window_end=self.window_end,
                    tolerances=dict(self.tolerances), parameters=dict(self.parameters),
                    window_note=self.window_note)

    @classmethod
    def from_dict(cls, d: dict) -> "Case":
        try:
            case = cls(name=d["name"], description=d.get("description", ""),
                       initial={f"{n}_start": float(d["initial"].get(f"{n}_start", 0.0))
                                for n in STATE_NAMES},
                       tau1=TorqueLaw(**d.get("tau1", {})), tau2=TorqueLaw(**d.get("tau2", {})),
                       step=float(d["step"]), stop_time=float(d["stop_time"]),
                       window_end=float(d["window_end"]),
                       tolerances={k: float(v) for k, v in d["tolerances"].items()},
                       parameters={k: float(v) for k, v in d.get("parameters", {}).items()},
                       window_note=d.get("window_note", ""))
        except (KeyError, TypeError) as exc:
            raise ValueError(f"case definition is missing or has a bad field: {exc}") from None
        if not case.step > 0.0:
            raise ValueError(f"case {case.name}: step = {case.step} s must be positive")
        unknown = set(case.tolerances) - set(SIGNALS)
        if unknown:
            raise ValueError(f"case {case.name}: tolerances for unknown signals {sorted(unknown)}")
        return case


def load_case(path) -> Case:
    """Read one ``<case>.json`` definition."""
    path = Path(path)
    try:
        return Case.from_dict(json.loads(path.read_text()))
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None


def load_cases(reference_dir) -> list:
    """Every case of ``reference_dir`` (``*.json`` with a CSV beside it), sorted by name."""
    reference_dir = Path(reference_dir)
    cases = [load_case(p) for p in sorted(reference_dir.glob("*.json"))]
    if not cases:
        raise FileNotFoundError(f"no reference cases (*.json) in {reference_dir}")
    return cases


def time_grid(case: Case) -> np.ndarray:
    """Communication points t_k = k*h, k = 0..N (computed as k*h: no accumulated drift)."""
    n = int(round(case.stop_time / case.step))
    return np.arange(n + 1) * case.step


def find_reference_dir(explicit=None) -> Path:
    """``explicit``, else ``tests/reference`` under the cwd, else under the source tree.

    Raises
    ------
    FileNotFoundError
        With the places looked at.
    """
    candidates = [Path(explicit)] if explicit else [Path.cwd() / "tests" / "reference",
                                                    _SOURCE_TREE / "tests" / "reference"]
    for c in candidates:
        if c.is_dir() and any(c.glob("*.json")):
            return c
    raise FileNotFoundError(
        "reference cases not found; looked in " + ", ".join(str(c) for c in candidates)
        + " (run from a source checkout or pass --reference-dir)")


# -- CSV in the FMI cross-check format ----------------------------------------------------------
def write_trace(path, trace: dict, columns=SIGNALS + INPUTS):
    """Write ``trace`` (name -> array, incl. ``time``) with quoted names, ``time`` first."""
    names = ("time",) + tuple(columns)
    rows = np.column_stack([np.asarray(trace[n], float) for n in names])
    with open(path, "w", newline="") as f:
        f.write(",".join(f'"{n}"' for n in names) + "\n")
        for row in rows:
            f.write(",".join(repr(float(v)) for v in row) + "\n")


def read_trace(path) -> dict:
    """Read a cross-check CSV into name -> float array."""
    with open(path, newline="") as f:
        reader = csv.reader(f)
        names = next(reader)
        data = np.array([[float(v) for v in row] for row in reader if row])
    if not names or names[0] != "time":
        raise ValueError(f"{path}: first column must be \"time\", got {names[:1]}")
    return {n: data[:, i] for i, n in enumerate(names)}


# -- plants to drive ----------------------------------------------------------------------------
class FmuPlant:
    """The plant FMU driven through fmpy (logging on, messages captured by :class:`FmuLog`).

    Use as a context manager; :meth:`close` terminates and frees the instance (skipped after a
    fatal status, as FMI requires).
    """

    def __init__(self, fmu_path, parameters=None, initial=None, log=None,
                 instance_name="plant", unzip_dir=None):
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave

        self.fmu_path = Path(fmu_path)
        if not self.fmu_path.is_file():
            raise FileNotFoundError(f"plant FMU not found: {self.fmu_path} "
                                    "(build it with `wacrobot build`)")
        self.log = FmuLog() if log is None else log
        md = read_model_description(str(self.fmu_path))
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        missing = [n for n in SIGNALS + INPUTS if n not in self.vr]
        if missing:
            raise ValueError(f"{self.fmu_path} lacks the contract variables {missing}")
        # A caller running many instances passes one extraction folder (and removes it).
        self._owns_dir = unzip_dir is None
        self._dir = str(unzip_dir) if unzip_dir is not None else extract(
            str(self.fmu_path), unzipdir=tempfile.mkdtemp(prefix="wacrobot_"))
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=self._dir,
                             modelIdentifier=md.coSimulation.modelIdentifier,
                             instanceName=instance_name)
        self._fatal = False
        self._instantiated = False
        self.fmu.instantiate(callbacks=self.log.callbacks, loggingOn=True)
        self._instantiated = True
        self._out_vrs = [self.vr[n] for n in SIGNALS]
        self._in_vrs = [self.vr[n] for n in INPUTS]
        values = dict(parameters or {})
        values.update(initial or {})
        try:
            self.fmu.setupExperiment(startTime=0.0)
            self.fmu.enterInitializationMode()
            # Python bools (the wheel_reaction option) are FMI Booleans; everything else Real.
            flags = {k: v for k, v in values.items() if isinstance(v, bool)}
            reals = {k: v for k, v in values.items() if k not in flags}
            if flags:
                self.fmu.setBoolean([self.vr[k] for k in flags], list(flags.values()))
            if reals:
                self.fmu.setReal([self.vr[k] for k in reals], [float(v) for v in reals.values()])
            self.fmu.exitInitializationMode()
        except Exception:
            self._fatal = True
            self.close()
            raise

    def outputs(self) -> list:
        return self.fmu.getReal(self._out_vrs)

    def step(self, t, h, tau1, tau2):
        from fmpy.fmi1 import FMICallException

        self.fmu.setReal(self._in_vrs, [tau1, tau2])
        try:
            self.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)
        except FMICallException as exc:
            self._fatal = exc.status >= 4     # fmi2Fatal
            raise

    def close(self):
        if self._instantiated:
            # After fmi2Fatal FMI forbids calling into the instance (and unloading the library
            # under it is no safer): it is leaked on purpose.
            if not self._fatal:
                try:
                    self.fmu.terminate()
                    self.fmu.freeInstance()
                except Exception:
                    pass
            self._instantiated = False
        if self._owns_dir:
            shutil.rmtree(self._dir, ignore_errors=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class ModelPlant:
    """The same interface in-process: ``plant.advance`` on a :class:`plant.WAcrobotModel`.

    This is how a test runs a deliberately altered model through the very comparison code that
    ``verify-plant`` uses.
    """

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
    reference. Simulation stops after ``until`` [s] (default: the case's stop time).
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
    data = np.array(rows, float)
    for i, n in enumerate(SIGNALS):
        out[n] = data[:, i]
    taus = np.array(taus, float)
    out["tau1"], out["tau2"] = taus[:, 0], taus[:, 1]
    return out


# -- comparison ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class ComparisonRow:
    case: str
    signal: str
    max_error: float
    tolerance: float
    window_end: float
    passed: bool
    note: str = ""


def compare(case: Case, reference: dict, trace: dict) -> list:
    """Max absolute error of every toleranced signal over [0, window_end].

    Both traces must share the communication grid; a missing or non-finite value fails.
    """
    t_ref = np.asarray(reference["time"])
    inside = t_ref <= case.window_end + 1e-9
    n = int(inside.sum())
    rows = []
    for signal, tol in case.tolerances.items():
        note = ""
        got = np.asarray(trace.get(signal, []), float)
        if len(got) < n or len(trace.get("time", [])) < n:
            err, note = math.inf, f"trace ends early ({len(got)} of {n} points)"
        elif not np.allclose(np.asarray(trace["time"])[:n], t_ref[:n], rtol=0, atol=1e-9):
            err, note = math.inf, "time grids differ"
        else:
            diff = np.abs(got[:n] - np.asarray(reference[signal])[:n])
            err = float(np.max(diff)) if np.all(np.isfinite(diff)) else math.inf
        rows.append(ComparisonRow(case.name, signal, err, tol, case.window_end,
                                  bool(err <= tol), note))
    # The inputs must be the ones the reference applied (same torque law, same sampling).
    for name in INPUTS:
        got = np.asarray(trace.get(name, []), float)
        ok = len(got) >= n and np.allclose(got[:n], reference[name][:n], rtol=0, atol=1e-12)
        if not ok:
            rows.append(ComparisonRow(case.name, name, math.inf, 0.0, case.window_end, False,
                                      "applied torques differ from the reference"))
    return rows


def run_case_fmu(fmu_path, case: Case, reference_dir, echo=None, unzip_dir=None):
    """Run ``case`` on the FMU and compare; return (rows, FmuLog)."""
    from fmpy.fmi1 import FMICallException

    reference = read_trace(Path(reference_dir) / case.csv_name)
    log = FmuLog(echo=echo)
    try:
        with FmuPlant(fmu_path, case.parameters, case.initial, log=log,
                      unzip_dir=unzip_dir) as fmu:
            trace = simulate(fmu, case, until=case.window_end)
    except FMICallException as exc:
        detail = "; ".join(log.errors()) or str(exc)
        return [ComparisonRow(case.name, "(fmu)", math.inf, 0.0, case.window_end, False,
                              f"{exc}: {detail}")], log
    return compare(case, reference, trace), log


def format_table(rows) -> str:
    header = f"{'case':<22} {'signal':<11} {'max error':>11} {'tolerance':>10} {'window [s]':>10}  result"
    lines = [header, "-" * len(header)]
    for r in rows:
        lines.append(f"{r.case:<22} {r.signal:<11} {r.max_error:>11.3e} {r.tolerance:>10.1e} "
                     f"{r.window_end:>10.3f}  {'pass' if r.passed else 'FAIL'}"
                     + (f"  ({r.note})" if r.note else ""))
    return "\n".join(lines)


def verify(fmu_path=DEFAULT_FMU, reference_dir=None, out=None) -> bool:
    """Run every reference case on the FMU, print the table to ``out``; True if all pass.

    FMU log messages of status warning and above are printed to ``out`` as they arrive.
    """
    out = sys.stdout if out is None else out
    reference_dir = find_reference_dir(reference_dir)
    cases = load_cases(reference_dir)
    from fmpy import extract

    rows = []
    unzip_dir = extract(str(fmu_path), unzipdir=tempfile.mkdtemp(prefix="wacrobot_verify_"))
    try:
        for case in cases:
            case_rows, _ = run_case_fmu(fmu_path, case, reference_dir, echo=out,
                                        unzip_dir=unzip_dir)
            rows.extend(case_rows)
    finally:
        shutil.rmtree(unzip_dir, ignore_errors=True)
    print(f"plant FMU: {fmu_path}\nreference: {reference_dir} ({len(cases)} cases)", file=out)
    print(format_table(rows), file=out)
    failed = [r for r in rows if not r.passed]
    print(f"{len(rows) - len(failed)}/{len(rows)} checks passed"
          + ("" if not failed else f"; FAILED: {sorted({r.case for r in failed})}"), file=out)
    return not failed


def register(subparsers):
    p = subparsers.add_parser(
        "verify-plant", help="compare the plant FMU with the reference traces",
        description="Run the plant FMU through every reference case of tests/reference with "
                    "fmpy and print the max error per signal against its tolerance. Exit code "
                    "1 if any check fails, 2 if the FMU or the references are missing.")
    p.add_argument("fmu", nargs="?", default=str(DEFAULT_FMU),
                   help="plant FMU (default: %(default)s)")
    p.add_argument("--reference-dir", default=None,
                   help="folder of <case>.json + <case>.csv (default: tests/reference under the "
                        "current directory, else under the source tree)")
    p.set_defaults(func=_cli_verify)


def _cli_verify(args) -> int:
    if not Path(args.fmu).is_file():
        print(f"error: plant FMU not found: {args.fmu} (run `wacrobot build` first)",
              file=sys.stderr)
        return 2
    from scenarios.limits import check_fmu
    try:
        check_fmu(args.fmu, "WAcrobotPlant", SIGNALS + INPUTS)
        ok = verify(args.fmu, args.reference_dir)
    except (FileNotFoundError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0 if ok else 1
