"""Scenario files: read, validate and evaluate a tracking task written as TOML.

A scenario file is small and declarative (see ``docs/scenarios.md`` for the full key table)::

    description = "Wheels 0 -> 1.5 m, arms upright (paper 3.4.1)"
    tracked_arm = 1          # 1: first-arm angle theta2, 2: absolute second-arm angle
    step = 0.001             # communication step [s]
    stop_time = 12.0         # [s]

    [wheel]                  # LSPB of the wheel position x [m]
    start = 0.0
    end = 1.5
    duration = 10.0          # defaults: t0 = 0, duration = 10 s, blend = 2 s
    blend = 2.0

    [arm]                    # LSPB of the tracked arm angle [rad]
    start = 0.0
    end = 0.0

    [initial]                # optional: replaces values of the starting equilibrium
    # omega2 = 0.1

    [plant]                  # optional overrides, keyed by plant FMU variable names
    # wheel_reaction = true  # Booleans are TOML true/false (the first arm receives -tau1)
    [controller]             # optional overrides, keyed by controller FMU variable names
    # mode = "dynamic"       # "quasi-static" (default, the paper's) or "dynamic" (planned
    # lead = 1.8             # motion + feed-forward); lead [s]: pre-actuation (default: planner)

The run starts on the equilibrium of the manifold at the references' initial values (wheel at
``wheel.start``, tracked arm at ``arm.start``, the other arm where the plant's equilibrium
manifold puts it); any state named in ``[initial]`` replaces that value (theta3 is RELATIVE to
the first arm, as everywhere in the plant).

Every error is a :class:`ScenarioError` naming the file, the key and the reason.
"""
from __future__ import annotations

import copy
import dataclasses
import functools
import math
import sys
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

from controller.modes import DEFAULT_MODE as _DEFAULT_MODE
from controller.modes import MODE_VALUES
from controller.parameters import CONTROLLER_PARAMETER_NAMES, INTEGER_CONTROLLER_PARAMETERS
from plant import (
    PARAMETER_NAMES,
    STATE_NAMES,
    InfeasibleEquilibrium,
    ParameterError,
    WAcrobotParameters,
    check_max_substep,
    equilibrium_first_arm,
    equilibrium_second_arm,
)
from plant.equilibrium import first_arm_limit, infeasible, parameter_C, second_arm_limit
from plant.errors import InputFileError

from .engine.master import COUPLINGS
from .limits import shown_bound
from .run_output import check_name

__all__ = ["MODES", "Scenario", "ScenarioError", "Trajectory", "load_scenario", "scenario_names",
           "scenario_path", "PAPER_SCENARIOS", "STATE_NAMES", "COUPLINGS"]

#: The scenarios shipped with the package, in the paper's order.
PAPER_SCENARIOS = ("wheels", "wheels-arm-1rad", "arm", "wheels-and-arm", "second-arm")

#: Defaults documented in docs/scenarios.md (the paper gives no timing).
DEFAULT_STEP = 1e-3
DEFAULT_STOP_TIME = 12.0
DEFAULT_T0 = 0.0
DEFAULT_DURATION = 10.0
DEFAULT_BLEND = 2.0
DEFAULT_COUPLING = "gauss-seidel"

_TOP_KEYS = {"name", "description", "tracked_arm", "step", "stop_time", "start_time", "coupling",
             "wheel", "arm", "initial", "plant", "controller"}
_TRAJECTORY_KEYS = {"start", "end", "t0", "duration", "blend", "velocity"}
#: Boolean FMU parameters of both FMUs (the actuation of the plant / of the design model).
_BOOLEAN_KEYS = {"wheel_reaction"}
#: Keys of both sections that select the model itself (physical parameters and actuation).
MODEL_KEYS = frozenset(PARAMETER_NAMES) | _BOOLEAN_KEYS
_PLANT_KEYS = set(MODEL_KEYS) | {"max_substep"}
#: The controller FMU's parameters (controller.CONTROLLER_PARAMETERS) a ``[controller]`` table
#: may set: all but ``tracked_arm``, which is a top-level key of the scenario.
_CONTROLLER_KEYS = set(MODEL_KEYS) | (set(CONTROLLER_PARAMETER_NAMES) - {"tracked_arm"})
_INTEGER_CONTROLLER_KEYS = set(INTEGER_CONTROLLER_PARAMETERS) - {"tracked_arm"}
#: Controller modes (scenario key ``[controller] mode``) -> the controller FMU's Integer ``mode``
#: (the enumeration is :data:`controller.modes.CONTROLLER_MODES`).
MODES = MODE_VALUES
DEFAULT_MODE = _DEFAULT_MODE.name
#: Keys of ``[controller]`` that are scenario settings, not FMU variables.
_CONTROLLER_SETTINGS = {"mode", "lead"}


class ScenarioError(InputFileError):
    """An invalid scenario: the message names the file, the key and the reason."""

    kind = "scenario"


@dataclass(frozen=True)
class Trajectory:
    """The LSPB request of one tracked quantity, as written in the file."""

    start: float
    end: float
    t0: float = DEFAULT_T0
    duration: float = DEFAULT_DURATION
    blend: float | None = DEFAULT_BLEND
    velocity: float | None = None

    def lspb(self):
        """The :class:`controller.trajectory.LSPB` profile (raises ValueError if inconsistent)."""
        from controller.trajectory import LSPB

        if self.velocity is not None:
            return LSPB.from_velocity(self.start, self.end, self.t0, self.duration, self.velocity)
        return LSPB(self.start, self.end, t0=self.t0, duration=self.duration, blend=self.blend)

    @property
    def end_time(self) -> float:
        return self.t0 + self.duration


@dataclass(frozen=True)
class Scenario:
    """A validated tracking task.

    Attributes
    ----------
    name, description : str
    source : str
        File the scenario came from.
    tracked_arm : int
        1 = first-arm angle theta2 is tracked, 2 = absolute second-arm angle theta3_abs.
    wheel, arm : Trajectory
        Wheel position x [m] and tracked-arm angle [rad] requests.
    initial_state : tuple of 6 float
        (theta1, theta2, theta3 relative, omega1, omega2, omega3) at ``start_time``.
    step, start_time, stop_time : float
        Communication step and run interval [s].
    coupling : str
        Default coupling scheme, ``"gauss-seidel"`` or ``"jacobi"``.
    plant_parameters, controller_parameters : dict
        Overrides keyed by FMU variable names (``tracked_arm`` is added to the controller's).
    """

    name: str
    description: str
    source: str
    tracked_arm: int
    wheel: Trajectory
    arm: Trajectory
    initial_state: tuple
    step: float = DEFAULT_STEP
    start_time: float = 0.0
    stop_time: float = DEFAULT_STOP_TIME
    coupling: str = DEFAULT_COUPLING
    plant_parameters: dict = field(default_factory=dict)
    controller_parameters: dict = field(default_factory=dict)
    #: Controller mode, a key of :data:`MODES`; ``lead`` [s] is the dynamic mode's pre-actuation
    #: (None: the planner's default from the zero dynamics).
    mode: str = DEFAULT_MODE
    lead: float | None = None
    #: The scenario table as read (TOML keys and tables, before validation; None for a Scenario
    #: built field by field): :meth:`with_overrides` merges ``plant``, ``controller`` and
    #: ``initial`` into it and validates the whole again, as a file holding them would be.
    table: dict | None = field(default=None, compare=False, repr=False)

    def __post_init__(self):
        # Built once; LSPB objects are immutable in use.
        object.__setattr__(self, "_wheel_lspb", self.wheel.lspb())
        object.__setattr__(self, "_arm_lspb", self.arm.lspb())

    # -- derived quantities ------------------------------------------------------------------
    @property
    def n_steps(self) -> int:
        """Number of communication steps (validated to be an integer number of ``step``)."""
        return int(round((self.stop_time - self.start_time) / self.step))

    @property
    def trajectory_end(self) -> float:
        """Time [s] after which every reference is constant."""
        return max(self.wheel.end_time, self.arm.end_time)

    @property
    def arm_name(self) -> str:
        """Name of the tracked arm quantity: ``theta2`` or ``theta3_abs``."""
        return "theta2" if self.tracked_arm == 1 else "theta3_abs"

    def times(self) -> np.ndarray:
        """Communication points t_k = t0 + k h, k = 0..n_steps (no accumulated drift)."""
        return self.start_time + self.step * np.arange(self.n_steps + 1)

    def references(self, t):
        """Reference inputs of the controller at time(s) ``t``.

        Returns
        -------
        dict
            ``x_ref`` [m], ``v_ref`` [m/s], ``arm_ref`` [rad], ``arm_rate_ref`` [rad/s]; floats for
            a float ``t``, arrays for an array.
        """
        x, v, _ = self._wheel_lspb.evaluate(t)
        a, w, _ = self._arm_lspb.evaluate(t)
        return {"x_ref": x, "v_ref": v, "arm_ref": a, "arm_rate_ref": w}

    def plant_start_values(self) -> dict:
        """Plant FMU start values: parameter overrides and ``<state>_start`` from the initial
        state."""
        values = dict(self.plant_parameters)
        values.update({f"{n}_start": float(v) for n, v in zip(STATE_NAMES, self.initial_state)})
        return values

    def controller_start_values(self) -> dict:
        values = dict(self.controller_parameters)
        values["tracked_arm"] = int(self.tracked_arm)
        if self.mode != DEFAULT_MODE:
            values["mode"] = MODES[self.mode]
        return values

    def plant_params(self) -> WAcrobotParameters:
        """Physical parameters and actuation of the simulated plant (Table 2, the paper's
        actuation, with the overrides)."""
        return _model_parameters(self.plant_parameters)

    def design_params(self) -> WAcrobotParameters:
        """Parameters and actuation of the controller's design model (Table 2, the paper's
        actuation, with its overrides)."""
        return _model_parameters(self.controller_parameters)

    def uses_default_models(self) -> bool:
        """True when neither plant nor controller parameters are overridden."""
        return not self.plant_parameters and not self.controller_parameters

    def with_overrides(self, step=None, coupling=None, stop_time=None, mode=None,
                       lead=None, plant=None, controller=None, initial=None,
                       options=None) -> Scenario:
        """A copy with some settings changed, validated again.

        Parameters
        ----------
        step, stop_time : float, optional
            Communication step and stop time [s] (the file's ``step`` and ``stop_time``).
        coupling : {"gauss-seidel", "jacobi"}, optional
        mode : {"quasi-static", "dynamic"}, optional
            Controller mode (the file's ``[controller] mode``).
        lead : float, optional
            Dynamic mode's pre-actuation time [s] (``[controller] lead``).
        plant, controller, initial : dict, optional
            Keys merged into the file's ``[plant]``, ``[controller]`` and ``[initial]`` tables
            (FMU variable names, state names). The result is the scenario a file holding the
            merged tables gives: the same checks, and the starting equilibrium computed again
            for the plant's new parameters. Needs :attr:`table` (every loaded scenario has it).
        options : dict, optional
            The command-line option that gave a setting (``{"stop_time": "--stop-time"}``): a
            refusal of that setting names the option (``option --stop-time: ...``) instead of
            the file's key, whose value the user did not give.

        Returns
        -------
        Scenario
            ``self`` unchanged when nothing is given.

        Raises
        ------
        ScenarioError
            The one-line message a file with these values gets, naming the key (for example
            ``plant.m3``), or the option of ``options``. A step and a stop time that do not fit
            together blame the one that was given, with its bound.

        Examples
        --------
        >>> from scenarios import load_scenario
        >>> wheels = load_scenario("wheels")
        >>> heavier = wheels.with_overrides(plant={"m3": 0.75}, stop_time=4.0)
        >>> heavier.plant_parameters, heavier.stop_time, heavier.n_steps
        ({'m3': 0.75}, 4.0, 4000)
        >>> wheels.plant_parameters        # the original is unchanged
        {}
        """
        try:
            return self._overridden(step, coupling, stop_time, mode, lead, plant, controller,
                                    initial)
        except ScenarioError as exc:
            if options and exc.key in options:
                raise ScenarioError(exc.source, options[exc.key], exc.reason) from None
            raise

    def _overridden(self, step, coupling, stop_time, mode, lead, plant, controller,
                    initial) -> Scenario:
        changes = {}
        if mode is not None:
            changes["mode"] = _mode(self.source, "controller.mode", mode)
        if lead is not None:
            changes["lead"] = _lead(self.source, "controller.lead", lead)
        if step is not None:
            changes["step"] = _positive(self.source, "step", step)
        if stop_time is not None:
            changes["stop_time"] = _number(self.source, "stop_time", stop_time)
        if coupling is not None:
            changes["coupling"] = _coupling(self.source, "coupling", coupling)
        tables = {k: v for k, v in (("plant", plant), ("controller", controller),
                                    ("initial", initial)) if v is not None}
        if tables:
            return self._with_tables(changes, tables)
        if not changes:
            return self
        new = dataclasses.replace(self, **changes)
        if new.table is not None:
            object.__setattr__(new, "table", _table_with_settings(new.table, changes))
        _check_timing(new, given=frozenset(changes) & {"step", "stop_time"})
        return new

    def _with_tables(self, changes, tables) -> Scenario:
        """:meth:`with_overrides` of ``[plant]``/``[controller]``/``[initial]`` keys: the
        merged table validated again by :func:`scenario_from_dict`."""
        if self.table is None:
            raise ScenarioError(self.source, None, "built field by field, without its file's "
                                "table: plant, controller and initial overrides need a scenario "
                                "from load_scenario or scenario_from_dict")
        data = _table_with_settings(self.table, changes)
        for section, values in tables.items():
            if not isinstance(values, dict):
                raise ScenarioError(self.source, section,
                                    f"must be a dict of key = value, got {_shown(values)}")
            merged = data.get(section, {})
            merged = dict(merged) if isinstance(merged, dict) else {}
            merged.update(values)
            data[section] = merged
        return scenario_from_dict(data, source=self.source, default_name=self.name)


def _table_with_settings(table, changes) -> dict:
    """A copy of a scenario table with the :meth:`Scenario.with_overrides` settings written in
    (``mode`` and ``lead`` go to ``[controller]``)."""
    data = copy.deepcopy(table)
    for key, value in changes.items():
        if key in _CONTROLLER_SETTINGS:
            controller = data.get("controller", {})
            data["controller"] = {**(controller if isinstance(controller, dict) else {}),
                                  key: value}
        else:
            data[key] = value
    return data


# -- loading ------------------------------------------------------------------------------------
def scenario_names() -> tuple:
    """Names of the scenario files shipped in the package (the paper's first)."""
    shipped = sorted(p.name[:-5] for p in resources.files(__package__).iterdir()
                     if p.name.endswith(".toml"))
    return tuple(n for n in PAPER_SCENARIOS if n in shipped) + tuple(
        n for n in shipped if n not in PAPER_SCENARIOS)


def scenario_path(name_or_path) -> Path:
    """Path of a shipped scenario by name, or of a file given by path."""
    text = str(name_or_path)
    candidate = Path(text)
    if candidate.suffix == ".toml" or candidate.exists():
        from .input_files import missing_file_reason

        reason = missing_file_reason(candidate)
        if reason:
            raise ScenarioError(text, None, reason)
        return candidate
    shipped = Path(str(resources.files(__package__).joinpath(f"{text}.toml")))
    if not shipped.is_file():
        raise ScenarioError(text, None, "unknown scenario; shipped scenarios are "
                            + ", ".join(scenario_names()) + " (or give a path to a .toml file)")
    return shipped


def load_scenario(name_or_path) -> Scenario:
    """Read and validate a scenario by shipped name (``"wheels"``) or by path to a TOML file.

    Raises
    ------
    ScenarioError
        Naming the key and the reason: unknown key, missing value, wrong type, non-finite or
        out-of-range number, inconsistent LSPB timing, or a trajectory that leaves the
        equilibrium manifold.
    """
    path = scenario_path(name_or_path)
    return scenario_from_dict(read_scenario_table(path), source=path, default_name=path.stem)


def read_scenario_table(path) -> dict:
    """The parsed TOML of scenario file ``path``, its size, encoding, nesting and integers
    checked (:mod:`scenarios.input_files`); else :class:`ScenarioError` naming the file."""
    from .input_files import InputContentError, load_toml

    try:
        return load_toml(path, "scenario")
    except InputContentError as exc:
        raise ScenarioError(path, exc.key, exc.reason) from None
    except OSError as exc:
        raise ScenarioError(path, None, f"cannot be read: {exc.strerror or exc}") from None


@functools.lru_cache(maxsize=256)
def _design_gains(controller_items: tuple, tracked_arm: int):
    """Design the controller of these parameters once (ValueError if the LQR design fails)."""
    import warnings

    from controller import TrackingController

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)   # scipy's casts of a failing design
        TrackingController.from_parameters({**dict(controller_items), "tracked_arm": tracked_arm})


def scenario_from_dict(data: dict, source="<dict>", default_name="scenario") -> Scenario:
    """Validate a parsed scenario table (see :func:`load_scenario`)."""
    _unknown(source, "", data, _TOP_KEYS)
    name = _scenario_name(source, data, default_name)
    description = _string(source, "description", data.get("description", ""))
    tracked_arm = _tracked_arm(source, data)
    step = _positive(source, "step", data.get("step", DEFAULT_STEP))
    start_time = _number(source, "start_time", data.get("start_time", 0.0))
    stop_time = _number(source, "stop_time", data.get("stop_time", DEFAULT_STOP_TIME))
    coupling = _coupling(source, "coupling", data.get("coupling", DEFAULT_COUPLING))
    plant_parameters, plant_p = _plant_section(source, data)
    controller_parameters, design_p, mode, lead = _controller_section(source, data, tracked_arm)
    wheel = _trajectory(source, "wheel", data.get("wheel", {"start": 0.0, "end": 0.0}),
                        start_time)
    arm = _trajectory(source, "arm", data.get("arm", {"start": 0.0, "end": 0.0}), start_time)
    _check_on_manifold(source, tracked_arm, arm, design_p, plant_p)
    state = _initial_state(source, data, tracked_arm, wheel, arm, plant_p)
    scenario = Scenario(name=name, description=description, source=str(source),
                        tracked_arm=tracked_arm, wheel=wheel, arm=arm,
                        initial_state=tuple(state[n] for n in STATE_NAMES), step=step,
                        start_time=start_time, stop_time=stop_time, coupling=coupling,
                        plant_parameters=plant_parameters,
                        controller_parameters=controller_parameters, mode=mode, lead=lead,
                        table=copy.deepcopy(data))
    _check_timing(scenario)
    return scenario


def _scenario_name(source, data, default_name) -> str:
    name = _string(source, "name", data.get("name", default_name))
    try:
        check_name(name)
    except ValueError as exc:
        hint = "" if "name" in data else " (it comes from the file name: add a name key)"
        raise ScenarioError(source, "name", f"{exc}{hint}") from None
    return name


def _tracked_arm(source, data) -> int:
    if "tracked_arm" not in data:
        raise ScenarioError(source, "tracked_arm", "missing value: 1 (first arm theta2) or 2 "
                            "(absolute second-arm angle theta3_abs)")
    tracked_arm = data["tracked_arm"]
    if isinstance(tracked_arm, bool) or tracked_arm not in (1, 2):
        raise ScenarioError(source, "tracked_arm", f"{_shown(tracked_arm)} is not 1 (first arm "
                            "theta2) or 2 (absolute second-arm angle theta3_abs)")
    return int(tracked_arm)


def _plant_section(source, data):
    """``[plant]``: the overrides and the plant's parameters (max_substep checked first)."""
    plant_parameters = _overrides(source, "plant", data.get("plant", {}), _PLANT_KEYS, set())
    if "max_substep" in plant_parameters:
        try:
            check_max_substep(plant_parameters["max_substep"])
        except ParameterError as exc:
            raise ScenarioError(source, "plant.max_substep", str(exc)) from None
    try:
        return plant_parameters, _model_parameters(plant_parameters)
    except ParameterError as exc:
        raise ScenarioError(source, "plant", str(exc)) from None


def _controller_section(source, data, tracked_arm):
    """``[controller]``: the FMU parameters, the design model, the mode and the lead, with the
    controller FMU's own rules applied (a bad value is refused here, not as an fmi2Fatal)."""
    controller_table = data.get("controller", {})
    settings = {}
    if isinstance(controller_table, dict):
        settings = {k: controller_table[k] for k in _CONTROLLER_SETTINGS if k in controller_table}
        controller_table = {k: v for k, v in controller_table.items()
                            if k not in _CONTROLLER_SETTINGS}
    controller_parameters = _overrides(source, "controller", controller_table,
                                       _CONTROLLER_KEYS | _CONTROLLER_SETTINGS,
                                       _INTEGER_CONTROLLER_KEYS)
    mode = _mode(source, "controller.mode", settings.get("mode", DEFAULT_MODE))
    lead = _lead(source, "controller.lead", settings["lead"]) if "lead" in settings else None
    try:
        design_p = _model_parameters(controller_parameters)
        # The controller FMU's own rules (weights, schedule, torque limits), applied here so
        # that a bad value is refused before any FMU starts instead of as an fmi2Fatal.
        from controller import TrackingController
        TrackingController.check_parameters({**controller_parameters,
                                             "tracked_arm": tracked_arm})
        if controller_parameters:
            # The gains themselves, designed as the controller FMU will (a weight of 1e308 or
            # 1e-300, a design model without gravity: the Riccati equation has no solution):
            # refused here, not as an fmi2Fatal at the FMU's start. Cached per parameter set.
            _design_gains(tuple(sorted(controller_parameters.items())), tracked_arm)
    except ValueError as exc:   # ParameterError is one
        raise ScenarioError(source, "controller", str(exc)) from None
    return controller_parameters, design_p, mode, lead


def _check_on_manifold(source, tracked_arm, arm, design_p, plant_p):
    """The tracked arm must stay on the manifold of both the design model (the controller
    computes its references there) and the plant (the starting equilibrium). An LSPB is
    monotonic between its end values, so checking both ends covers the whole path."""
    branch = equilibrium_first_arm if tracked_arm == 1 else equilibrium_second_arm
    limit_of = first_arm_limit if tracked_arm == 1 else second_arm_limit
    for which, params in (("controller design model", design_p), ("plant", plant_p)):
        for end in ("start", "end"):
            try:
                # At load the limit is exact: the 1e-12 slack of the runtime check only absorbs
                # rounding inside the run, and a file one ulp beyond the limit would pass here
                # and be refused by the controller mid-run.
                value, limit = getattr(arm, end), limit_of(params)
                if not abs(value) <= limit:
                    raise infeasible("theta2" if tracked_arm == 1 else "theta3_abs", value,
                                     limit, parameter_C(params))
                branch(value, params)
            except InfeasibleEquilibrium as exc:
                raise ScenarioError(source, f"arm.{end}",
                                    f"infeasible trajectory for the {which}: {exc}") from None


def _initial_state(source, data, tracked_arm, wheel, arm, plant_p) -> dict:
    """The starting state: the plant's equilibrium at the trajectories' starts, with the
    ``[initial]`` values in its place; refused if its energy is not finite."""
    branch = equilibrium_first_arm if tracked_arm == 1 else equilibrium_second_arm
    eq = branch(arm.start, plant_p)
    state = dict(zip(STATE_NAMES, eq.state(wheel.start / plant_p.l1)))
    initial = data.get("initial", {})
    if not isinstance(initial, dict):
        raise ScenarioError(source, "initial", "must be a table of state values")
    _unknown(source, "initial", initial, set(STATE_NAMES))
    for key, value in initial.items():
        state[key] = _number(source, f"initial.{key}", value)
    state = {k: float(v) + 0.0 for k, v in state.items()}   # no -0.0 in files
    from plant import WAcrobotModel
    energy = WAcrobotModel(plant_p).energy(*(state[n] for n in STATE_NAMES))
    if not math.isfinite(energy):
        # The plant FMU would refuse its own initial outputs (a failed run, not a run).
        raise ScenarioError(source, "initial", f"the starting state has no finite energy "
                            f"({energy} J): its values are too large")
    return state


def _model_parameters(overrides) -> WAcrobotParameters:
    return WAcrobotParameters.from_values(overrides)


# -- validation helpers -------------------------------------------------------------------------
def _shown(value) -> str:
    """``repr(value)`` shortened (a few items of a list, the start of a long string): a message
    stays one readable line whatever the file holds."""
    import reprlib

    return reprlib.repr(value)


def _unknown(source, prefix, table, allowed):
    for key in table:
        if key not in allowed:
            dotted = f"{prefix}.{key}" if prefix else key
            raise ScenarioError(source, dotted,
                                "unknown key; allowed here: " + ", ".join(sorted(allowed)))


def _string(source, key, value):
    if not isinstance(value, str):
        raise ScenarioError(source, key, f"must be a string, got {_shown(value)}")
    return value


def _number(source, key, value):
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ScenarioError(source, key, f"must be a number, got {_shown(value)}")
    value = float(value)
    if not math.isfinite(value):
        raise ScenarioError(source, key, f"must be finite, got {value}")
    return value


def _positive(source, key, value):
    value = _number(source, key, value)
    if value <= 0.0:
        raise ScenarioError(source, key, f"must be positive, got {value}")
    return value


def _coupling(source, key, value):
    if value not in COUPLINGS:
        raise ScenarioError(source, key, f"{_shown(value)} is not one of {', '.join(COUPLINGS)}")
    return value


def _mode(source, key, value):
    if value not in MODES:
        raise ScenarioError(source, key, f"{_shown(value)} is not one of "
                            + ", ".join(f'"{m}"' for m in MODES))
    return value


def _lead(source, key, value):
    value = _number(source, key, value)
    if value < 0.0:
        raise ScenarioError(source, key, f"must be >= 0 s (the pre-actuation time), got {value}")
    return value


def _overrides(source, section, table, allowed, integers):
    if not isinstance(table, dict):
        raise ScenarioError(source, section, "must be a table of FMU variable = value")
    _unknown(source, section, table, allowed)
    out = {}
    for key, value in table.items():
        if key in _BOOLEAN_KEYS:
            if not isinstance(value, bool):
                raise ScenarioError(source, f"{section}.{key}",
                                    f"must be true or false, got {_shown(value)}")
            out[key] = value
        elif key in integers:
            # 1 is a fixed gain (GainSchedule); it then needs schedule_min = schedule_max.
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ScenarioError(source, f"{section}.{key}",
                                    f"must be an integer >= 1, got {_shown(value)}")
            out[key] = int(value)
        else:
            out[key] = _number(source, f"{section}.{key}", value)
    return out


def _trajectory(source, section, table, start_time):
    if not isinstance(table, dict):
        raise ScenarioError(source, section, "must be a table with start, end and timing")
    _unknown(source, section, table, _TRAJECTORY_KEYS)
    for key in ("start", "end"):
        if key not in table:
            raise ScenarioError(source, f"{section}.{key}", "missing value")
    values = {key: _number(source, f"{section}.{key}", table[key]) for key in table}
    values.setdefault("t0", start_time)
    values.setdefault("duration", DEFAULT_DURATION)
    if values["duration"] <= 0.0:
        raise ScenarioError(source, f"{section}.duration",
                            f"must be positive, got {values['duration']}")
    if "velocity" in values:
        if "blend" in values:
            raise ScenarioError(source, f"{section}.velocity",
                                "give either blend or velocity, not both")
        values["blend"] = None
    else:
        values.setdefault("blend", DEFAULT_BLEND)
    trajectory = Trajectory(**values)
    try:
        trajectory.lspb()
    except ValueError as exc:
        key = "velocity" if trajectory.velocity is not None else "blend"
        raise ScenarioError(source, f"{section}.{key}",
                            f"inconsistent LSPB timing: {exc}") from None
    return trajectory


def latest_time(step: float) -> float:
    """The largest time [s] at which a step of ``step`` s is still 1000 ulps or more (the rule
    of :func:`_check_timing`): runs at later times would lose the step in rounding."""
    exponent = math.floor(math.log2(step / 1000.0)) + 52     # ulp(t) = 2**(exponent - 52)
    return math.nextafter(2.0 ** (exponent + 1), 0.0) if exponent < 1023 else sys.float_info.max


def _check_timing(s: Scenario, given=frozenset()):
    """Refuse a step and stop time that do not make a run of whole, distinct steps.

    ``given`` holds the one of ``step`` and ``stop_time`` the caller overrode (an option): when
    exactly one was, it is at fault and the message states its bound; otherwise the file's
    values are judged as a whole.
    """
    if s.stop_time <= s.start_time:
        raise ScenarioError(s.source, "stop_time",
                            f"must be after start_time = {s.start_time} s, got {s.stop_time}")
    blame = next(iter(given)) if len(given) == 1 else None
    # Times t_k = t0 + k h must stay distinct and accurate: h at least 1000 ulps of the largest
    # time (start_time = 1e15 has a 0.125 s ulp and would lose a 1 ms step silently).
    largest = max(abs(s.start_time), abs(s.stop_time))
    resolution = 1000.0 * math.ulp(largest)
    if s.step < resolution:
        if blame == "stop_time" and abs(s.stop_time) >= abs(s.start_time):
            raise ScenarioError(s.source, "stop_time", (
                f"{s.stop_time:g} s is too late for the step {s.step:g} s: times near it "
                f"resolve only {resolution / 1000.0:g} s and the step would be lost in "
                f"rounding (it must be <= {shown_bound(latest_time(s.step)):g} s)"))
        # The step is at fault when it is too fine even for a run starting at 0 s.
        own = blame == "step" or s.step < 1000.0 * math.ulp(s.stop_time - s.start_time)
        raise ScenarioError(s.source, "step" if own else "start_time"
                            if 2 * abs(s.start_time) >= abs(s.stop_time)
                            else "stop_time", f"times near {largest:g} s "
                            f"resolve only {resolution / 1000.0:g} s: the step {s.step:g} s "
                            f"would be lost in rounding (it must be >= {resolution:g} s)")
    n = (s.stop_time - s.start_time) / s.step
    if round(n) < 1:   # would pass the divisibility test below
        if blame == "stop_time":
            raise ScenarioError(s.source, "stop_time", (
                f"{s.stop_time:g} s ends the run before its first step of {s.step:g} s "
                f"(it must be >= {s.start_time + s.step:g} s)"))
        raise ScenarioError(s.source, "step", f"{s.step:g} s is longer than the run "
                            f"{s.start_time}..{s.stop_time} s (it must be <= "
                            f"{s.stop_time - s.start_time:g} s)")
    if abs(n - round(n)) > 1e-6 * max(1.0, n):
        if blame == "stop_time":
            below = s.start_time + math.floor(n) * s.step
            raise ScenarioError(s.source, "stop_time", (
                f"{s.stop_time} s is not a whole number of steps of {s.step:g} s after "
                f"start_time = {s.start_time} s (the nearest are {below:.12g} s and "
                f"{below + s.step:.12g} s)"))
        run = s.stop_time - s.start_time
        fewer, more = math.floor(n), math.ceil(n)
        raise ScenarioError(s.source, "step", f"{s.step} s does not divide the run "
                            f"{s.start_time}..{s.stop_time} s into whole steps (the nearest "
                            f"steps that do are {run / more:.12g} s and {run / fewer:.12g} s)")
