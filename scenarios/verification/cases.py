"""The reference-case format: what a case applies to the plant and how it is judged.

A case is one JSON file, ``<name>.json``, with its trace ``<name>.csv`` beside it (written by
``wacrobot make-reference``). The format is documented in ``docs/ci.md``; in short:

``name``
    File stem of the case (letters, digits, ``_``, ``-``, ``.``).
``description``
    One line for the reports.
``initial``
    ``theta1_start`` ... ``omega3_start`` [rad, rad/s] (the plant FMU's parameter names); a state
    not given starts at 0.
``tau1``, ``tau2``
    Torque laws ``offset + amplitude * sin(2 pi frequency t + phase)`` [N.m, Hz, rad], sampled
    at every communication point t_k = k*h and held over [t_k, t_k + h), as an FMI importer does.
``step``, ``stop_time``
    Communication step and last communication point [s] (``stop_time`` a whole number of steps).
``window_end``
    The signals are compared over [0, window_end] [s] (see ``make_reference`` for how it is
    chosen; near the upright the motion is chaotic and two correct integrators part).
``tolerances``
    Signal -> largest absolute error allowed (a subset of :data:`SIGNALS`).
``parameters``
    Start values given to the FMU before initialisation: physical parameters (``m1`` ... ``g``),
    ``max_substep``, ``wheel_reaction`` (true/false). Empty means the FMU's own defaults.

Other keys (``window_note``, ``reference_integrator``, ``equations``) record how the trace was
made and are carried along.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

# Imported here, before any FMU runs: a pythonfmu instance prepends its (temporary) resources
# folder to sys.path, and a first import after that would pick the FMU's bundled copy.
import plant
from plant.errors import WAcrobotError

__all__ = ["SIGNALS", "INPUTS", "STATE_NAMES", "INITIAL_NAMES", "PHYSICAL_PARAMETERS",
           "CASE_PARAMETERS", "REFERENCE_DIR", "CaseError", "TorqueLaw", "Case", "load_case",
           "load_cases", "time_grid", "find_reference_dir"]

STATE_NAMES = plant.STATE_NAMES
#: Plant outputs compared against the reference, in CSV column order.
SIGNALS = STATE_NAMES + ("theta3_abs", "x", "energy")
#: Applied torques, recorded in the CSV (the value held over [t_k, t_k + h)).
INPUTS = ("tau1", "tau2")
#: FMU parameter names of the initial state.
INITIAL_NAMES = tuple(f"{n}_start" for n in STATE_NAMES)
#: The physical parameters (Table 2 of the paper), in the plant's order.
PHYSICAL_PARAMETERS = tuple(plant.PARAMETER_NAMES)
#: Every parameter a case may set.
CASE_PARAMETERS = PHYSICAL_PARAMETERS + ("max_substep", "wheel_reaction")
#: The reference cases shipped with the package.
REFERENCE_DIR = Path(__file__).resolve().parent / "reference"

_NAME = re.compile(r"^[A-Za-z0-9_.\-]+$")
_KNOWN_KEYS = {"name", "description", "initial", "tau1", "tau2", "step", "stop_time",
               "window_end", "tolerances", "parameters", "window_note", "reference_integrator",
               "equations"}


class CaseError(WAcrobotError, ValueError):
    """A case definition is malformed; the message names the file and the field."""


def _number(value, what, limit=None, unit="") -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise CaseError(f"{what} must be a number, got {value!r}")
    try:
        value = float(value)
    except OverflowError:
        raise CaseError(f"{what}: the integer is too large for a float") from None
    if not math.isfinite(value):
        raise CaseError(f"{what} must be finite, got {value}")
    if limit is not None and abs(value) > limit:
        raise CaseError(f"{what} = {value:g}{unit} is beyond +-{limit:g}{unit}, the range a "
                        "reference case accepts")
    return value


#: A case has at most this many communication steps (1,000,000 rows, ~100 MB of trace).
MAX_CASE_STEPS = 1_000_000
#: Torque law terms [N.m], frequency [Hz], initial angle [rad] and rate [rad/s] accepted: far
#: beyond the robot's (tens of N.m, a few Hz) yet small enough that no sum, product or sine of
#: them in the integration overflows to inf.
TORQUE_LIMIT, FREQUENCY_LIMIT, ANGLE_LIMIT, RATE_LIMIT = 1e6, 1e4, 1e3, 1e4
_TORQUE_TERMS = {"offset": (TORQUE_LIMIT, " N.m"), "amplitude": (TORQUE_LIMIT, " N.m"),
                 "frequency": (FREQUENCY_LIMIT, " Hz"), "phase": (ANGLE_LIMIT, " rad")}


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

    @classmethod
    def from_dict(cls, d, what) -> TorqueLaw:
        if not isinstance(d, dict):
            raise CaseError(f"{what} must be an object with offset/amplitude/frequency/phase")
        unknown = set(d) - {"offset", "amplitude", "frequency", "phase"}
        if unknown:
            raise CaseError(f"{what} has unknown keys {sorted(unknown)} (known: offset, "
                            "amplitude, frequency, phase)")
        return cls(**{k: _number(v, f"{what}.{k}", *_TORQUE_TERMS[k]) for k, v in d.items()})


@dataclass(frozen=True)
class Case:
    """One open-loop reference case (format: module docstring and ``docs/ci.md``).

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
        FMU start values (names of :data:`CASE_PARAMETERS`); empty means the FMU's defaults.
    window_note : str
        How ``window_end`` was chosen.
    extra : dict
        Provenance keys carried along (``reference_integrator``, ``equations``).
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
    extra: dict = field(default_factory=dict)

    @property
    def csv_name(self) -> str:
        return f"{self.name}.csv"

    @property
    def n_steps(self) -> int:
        return int(round(self.stop_time / self.step))

    def torques(self, t: float) -> tuple:
        return self.tau1(t), self.tau2(t)

    def initial_state(self) -> tuple:
        return tuple(float(self.initial[n]) for n in INITIAL_NAMES)

    def start_values(self) -> dict:
        """What an FMU is given before initialisation: parameters, then the initial state."""
        values = dict(self.parameters)
        values.update(self.initial)
        return values

    def as_dict(self) -> dict:
        d = dict(name=self.name, description=self.description, initial=dict(self.initial),
                 tau1=self.tau1.as_dict(), tau2=self.tau2.as_dict(), step=self.step,
                 stop_time=self.stop_time, window_end=self.window_end,
                 tolerances=dict(self.tolerances), parameters=dict(self.parameters),
                 window_note=self.window_note)
        d.update(self.extra)
        return d

    @classmethod
    def from_dict(cls, d: dict, require_window=True) -> Case:
        """Validate and build a case; ``require_window=False`` for a definition to integrate.

        Without ``window_end`` (allowed only then) the window is the whole run; without
        ``tolerances`` the mapping is empty and the generator fills in its defaults.

        Raises
        ------
        CaseError
            Naming the field.
        """
        _check_keys(d, require_window)
        name = d["name"]
        if not isinstance(name, str) or not _NAME.match(name):
            raise CaseError(f"name {name!r} must be a file stem (letters, digits, _ - .)")
        initial = _initial_state(d.get("initial", {}))
        step, stop = _time_grid(d["step"], d["stop_time"])
        window = _number(d.get("window_end", stop), "window_end")
        if not 0.0 < window <= stop + 1e-12:
            raise CaseError(f"window_end = {window} s must satisfy 0 < window_end <= stop_time "
                            f"= {stop} s")
        tolerances = _tolerances(d.get("tolerances", {}), require_window)
        parameters = _case_parameters(d.get("parameters", {}))
        return cls(name=name, description=str(d.get("description", "")), initial=initial,
                   tau1=TorqueLaw.from_dict(d.get("tau1", {}), "tau1"),
                   tau2=TorqueLaw.from_dict(d.get("tau2", {}), "tau2"),
                   step=step, stop_time=stop, window_end=window, tolerances=tolerances,
                   parameters=parameters, window_note=str(d.get("window_note", "")),
                   extra={k: d[k] for k in ("reference_integrator", "equations") if k in d})


def _check_keys(d, require_window: bool) -> None:
    """A JSON object with known keys only and the required ones (CaseError otherwise)."""
    if not isinstance(d, dict):
        raise CaseError("a case definition must be a JSON object")
    unknown = set(d) - _KNOWN_KEYS
    if unknown:
        raise CaseError(f"unknown keys {sorted(unknown)} "
                        f"(known: {', '.join(sorted(_KNOWN_KEYS))})")
    for key in ("name", "step", "stop_time") + (("window_end", "tolerances")
                                                 if require_window else ()):
        if key not in d:
            raise CaseError(f"missing required key '{key}'")


def _named_object(value, what, shape, known, unknown="has unknown names"):
    """``value`` as a dict whose names are all in ``known``, else CaseError naming the others."""
    if not isinstance(value, dict):
        raise CaseError(f"{what} must be an object {shape}")
    bad = set(value) - set(known)
    if bad:
        raise CaseError(f"{what} {unknown} {sorted(bad)} (known: {', '.join(known)})")
    return value


def _initial_state(given) -> dict:
    """The six ``<state>_start`` values (0 where not given), each within its limit."""
    _named_object(given, "initial", "of theta1_start ... omega3_start", INITIAL_NAMES)
    return {n: _number(given.get(n, 0.0), f"initial.{n}",
                       *((RATE_LIMIT, " rad/s") if n.startswith("omega")
                         else (ANGLE_LIMIT, " rad"))) for n in INITIAL_NAMES}


def _time_grid(step_value, stop_value) -> tuple[float, float]:
    """(step, stop_time) [s]: a positive step and a whole number of steps, at most
    :data:`MAX_CASE_STEPS`."""
    step = _number(step_value, "step")
    stop = _number(stop_value, "stop_time")
    if not step > 0.0:
        raise CaseError(f"step = {step} s must be positive")
    n = stop / step
    if math.isfinite(n) and n > MAX_CASE_STEPS:
        shown = f"{n:,.0f}" if n < 1e15 else f"{n:.3g}"
        raise CaseError(f"stop_time / step = {stop:g} s / {step:g} s = {shown} steps: a "
                        f"reference case has at most {MAX_CASE_STEPS:,} steps (each a row "
                        "of the trace, integrated twice)")
    if not math.isfinite(n):
        raise CaseError(f"stop_time / step = {stop:g} s / {step:g} s is not a number of "
                        "steps (the step is too small)")
    if not n >= 1 or abs(n - round(n)) > 1e-9 * max(1.0, n):
        raise CaseError(f"stop_time = {stop} s is not a whole number (>= 1) of steps of "
                        f"{step} s")
    return step, stop


def _tolerances(tolerances, require_window: bool) -> dict:
    """Signal -> positive absolute error; not empty when the case is compared."""
    _named_object(tolerances, "tolerances", "signal -> absolute error", SIGNALS,
                  unknown="for unknown signals")
    tolerances = {k: _number(v, f"tolerances.{k}") for k, v in tolerances.items()}
    bad_values = [k for k, v in tolerances.items() if not v > 0.0]
    if bad_values:
        raise CaseError(f"tolerances must be positive: {bad_values}")
    if require_window and not tolerances:
        raise CaseError("tolerances is empty: nothing would be compared")
    return tolerances


def _case_parameters(parameters) -> dict:
    """Parameter overrides of :data:`CASE_PARAMETERS`: numbers, ``wheel_reaction`` a bool."""
    _named_object(parameters, "parameters", "name -> value", CASE_PARAMETERS)
    params = {}
    for k, v in parameters.items():
        if k == "wheel_reaction":
            if not isinstance(v, bool):
                raise CaseError(f"parameters.wheel_reaction must be true or false, got {v!r}")
            params[k] = v
        else:
            params[k] = _number(v, f"parameters.{k}")
    return params


def _read_json(path: Path):
    from ..input_files import InputContentError, load_json

    try:
        return load_json(path, "case")
    except OSError as exc:
        raise CaseError(f"{path}: cannot read: {exc.strerror or exc}") from None
    except InputContentError as exc:
        raise CaseError(f"{path}: {exc}") from None


def load_case(path, require_window=True) -> Case:
    """Read one ``<case>.json`` definition (see :meth:`Case.from_dict`)."""
    path = Path(path)
    try:
        return Case.from_dict(_read_json(path), require_window)
    except CaseError as exc:
        raise CaseError(f"{path}: {exc}" if not str(exc).startswith(str(path)) else str(exc)) \
            from None


def load_cases(reference_dir, names=None) -> list:
    """Every case of ``reference_dir`` (``*.json`` with a CSV beside it), sorted by name.

    Parameters
    ----------
    reference_dir : path
    names : iterable of str, optional
        Only these cases (each must exist).

    Raises
    ------
    FileNotFoundError
        No case in the folder, a named case missing, or a case without its CSV.
    CaseError
        A malformed definition.
    """
    reference_dir = Path(reference_dir)
    cases = [load_case(p) for p in sorted(reference_dir.glob("*.json"))]
    if not cases:
        raise FileNotFoundError(f"no reference cases (*.json) in {reference_dir}")
    if names:
        names = list(names)
        known = {c.name for c in cases}
        missing = [n for n in names if n not in known]
        if missing:
            raise FileNotFoundError(f"no case {', '.join(missing)} in {reference_dir} "
                                    f"(have {', '.join(sorted(known))})")
        cases = [c for c in cases if c.name in names]
    for case in cases:
        if not (reference_dir / case.csv_name).is_file():
            raise FileNotFoundError(f"{reference_dir / case.csv_name} is missing (the trace of "
                                    f"case {case.name}; make it with `wacrobot make-reference`)")
    return cases


def time_grid(case: Case) -> np.ndarray:
    """Communication points t_k = k*h, k = 0..N (computed as k*h: no accumulated drift)."""
    return np.arange(case.n_steps + 1) * case.step


def find_reference_dir(explicit=None) -> Path:
    """``explicit`` if given, else the cases shipped with the package.

    Raises
    ------
    FileNotFoundError
        The folder does not exist or holds no ``*.json`` case.
    """
    from ..input_files import missing_folder_reason

    folder = Path(explicit) if explicit is not None else REFERENCE_DIR
    reason = missing_folder_reason(folder)
    if reason:
        raise FileNotFoundError(f"reference folder {folder}: {reason}")
    if not any(folder.glob("*.json")):
        raise FileNotFoundError(f"reference cases not found: no *.json in {folder}")
    return folder
