"""Sweep files: which scenario, which keys vary how, and what counts as a pass.

A sweep file is TOML (see ``docs/robustness.md``)::

    scenario = "wheels"        # a shipped scenario name or a path (relative to this file)
    samples = 200              # Monte Carlo draws of the random keys
    seed = 1
    [set]                      # fixed changes to the scenario (dotted scenario keys)
    stop_time = 12.0
    [vary]
    "plant.m3" = { distribution = "uniform", low = 0.9, high = 1.1, relative = true }
    "plant.I3" = { distribution = "normal", std = 0.05, relative = true }
    "step" = { values = [0.001, 0.002, 0.004] }     # a grid axis: every draw x every value
    "coupling" = { values = ["gauss-seidel", "jacobi"] }
    [limits]                   # a run passes if it is ok and every metric is within its limit
    max_x_error = 0.05

A varied key is a dotted path into the scenario file's tables (``plant.m3``, ``controller.Q2``,
``controller.tau2_max``, ``initial.omega2``, ``wheel.end``, ``step``, ``coupling``, ...): each
sample's scenario is the scenario file's dict with these values put in, validated by
:func:`scenarios.spec.scenario_from_dict`, so the rules are the scenario file's own.

Sample ids. The runs are ``draws x grid`` (``draws = samples`` if any key is random, else 1);
sample ``i`` is draw ``i // grid_size`` at grid point ``i % grid_size`` (the grid axes vary
fastest in file order, the last axis fastest). Draw ``d`` of key ``k`` comes from
``numpy.random.default_rng(SeedSequence(seed, spawn_key=(d, crc32(k))))``: it depends on the seed,
the draw and the key's name only, so a sample's values are the same whatever the number of
workers, the order of completion, the number of samples or the other keys; and every grid point
sees the same draws (common random numbers: grid cells differ only by the grid values).

Before anything runs, :func:`load_sweep` reports (as :class:`SweepError`, naming the key) unknown
keys, bad distributions, and every value the scenario rejects: each grid combination and the ends
of each bounded distribution are validated on the scenario. A random draw that the scenario
rejects (a normal tail giving a negative mass) is a run with status ``infeasible``.
"""
from __future__ import annotations

import copy
import dataclasses
import hashlib
import itertools
import json
import math
import reprlib
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from plant.errors import InputFileError

from ..spec import Scenario, ScenarioError, read_scenario_table, scenario_from_dict, scenario_path

__all__ = ["SweepError", "Axis", "Sweep", "load_sweep", "sweep_from_dict", "METRICS",
           "SWINGUP_METRICS", "metrics_for", "DISTRIBUTIONS", "ENGINES"]

#: How each run is simulated: the pythonfmu FMUs or the native C FMUs through the master, or
#: plant/ and controller/ called directly.
ENGINES = ("fmu", "native", "inprocess")

#: Metric columns of ``samples.csv`` (see :mod:`scenarios.sweep.worker`), all >= 0.
METRICS = ("max_x_error", "max_theta2_error", "max_theta3_abs_error", "final_x_error",
           "final_arm_error", "peak_tau1", "peak_tau2")
#: More metric columns of a swing-up sweep (``[controller] mode = "swing-up"``): the catch and
#: settle times [s] and the issue's success criterion (1 met, 0 missed; see
#: :func:`scenarios.swingup.swingup_check`).
SWINGUP_METRICS = ("catch_time", "settle_time", "swing_up_success")


def metrics_for(scenario_data) -> tuple:
    """The metric columns of a sweep over the scenario table ``scenario_data``."""
    controller = scenario_data.get("controller", {}) if isinstance(scenario_data, dict) else {}
    swing = isinstance(controller, dict) and controller.get("mode") == "swing-up"
    return METRICS + (SWINGUP_METRICS if swing else ())


DISTRIBUTIONS = {
    "uniform": ("low", "high"),
    "normal": ("std",),            # mean: the base value (relative: 1)
    "loguniform": ("low", "high"),
}
_OPTIONAL = {"uniform": (), "normal": ("mean",), "loguniform": ()}
_TOP_KEYS = {"scenario", "samples", "seed", "description", "set", "vary", "limits", "fall_angle"}
#: Controller FMU defaults of keys whose scenario default is not stored in the Scenario.
_NO_BASE = {"controller.schedule_min", "controller.schedule_max", "controller.tau1_max",
            "controller.tau2_max"}
DEFAULT_FALL_ANGLE = math.pi / 2
#: Most runs a sweep may have (draws x grid points): each run is one simulation of about a
#: second, so 1e6 runs are days of a large cluster; the ids of the runs still to do are held in
#: memory, and 1e12 of them would exhaust it before the first run.
MAX_RUNS = 1_000_000
#: Top-level scenario keys that may vary (the others name the task itself).
_VARIABLE_TOP_KEYS = ("step", "stop_time", "coupling")
_FIXED_TOP_KEYS = ("name", "description", "tracked_arm", "start_time")


class SweepError(InputFileError):
    """An invalid sweep file: the message names the file, the key and the reason."""

    kind = "sweep"


@dataclass(frozen=True)
class Axis:
    """One varied key: a grid axis (``values``) or a random quantity (``distribution``).

    For a relative axis, the drawn number (or grid value) multiplies the scenario's own value
    ``base`` of that key; ``value(x)`` is what goes into the scenario.
    """

    key: str
    values: tuple | None = None
    distribution: str | None = None
    parameters: dict = field(default_factory=dict)
    relative: bool = False
    base: object = None

    @property
    def is_grid(self) -> bool:
        return self.values is not None

    def value(self, x):
        return x * self.base if self.relative else x

    def draw(self, seed: int, draw: int) -> float:
        """The draw number ``draw`` of this key (a plain float; relative already applied)."""
        rng = np.random.default_rng(np.random.SeedSequence(
            seed, spawn_key=(draw, zlib.crc32(self.key.encode("utf-8")))))
        p = self.parameters
        if self.distribution == "uniform":
            x = rng.uniform(p["low"], p["high"])
        elif self.distribution == "loguniform":
            x = math.exp(rng.uniform(math.log(p["low"]), math.log(p["high"])))
        else:
            mean = p.get("mean", 1.0 if self.relative else self.base)
            x = rng.normal(mean, p["std"])
        return float(self.value(x))

    def ends(self) -> tuple:
        """Values at the ends of a bounded distribution (checked before a sweep runs)."""
        if self.distribution in ("uniform", "loguniform"):
            return (self.value(self.parameters["low"]), self.value(self.parameters["high"]))
        return ()


@dataclass(frozen=True)
class Sweep:
    """A validated sweep file.

    Attributes
    ----------
    source : str
    scenario_data : dict
        The scenario file's table with the ``[set]`` changes applied.
    scenario_name : str
    axes : tuple of Axis
        In file order.
    draws : int
        Monte Carlo draws (1 when nothing is random).
    seed : int
    limits : dict
        Metric -> largest value that passes.
    fall_angle : float
        A run whose arm (theta2 or theta3_abs) leaves +-fall_angle [rad] has diverged.
    fingerprint : str
        Hash of what every run is given (:meth:`run_settings`: the scenario, ``fall_angle``),
        the varied keys and the seed (not the number of draws): a table with the same
        fingerprint holds the same runs, judged alike, under the same sample ids.
    """

    source: str
    description: str
    scenario_data: dict
    scenario_name: str
    axes: tuple
    draws: int
    seed: int
    limits: dict
    fall_angle: float
    fingerprint: str

    def run_settings(self) -> dict:
        """What every run of the sweep is given besides its sample id and values (the worker's
        task is this plus those): everything that decides a row's values and verdict, so all
        of it is in :attr:`fingerprint` (:func:`sweep_fingerprint`) and a table is never
        resumed under other settings (rows judged by two criteria in one table)."""
        return {"scenario_data": self.scenario_data, "scenario_name": self.scenario_name,
                "fall_angle": self.fall_angle}

    @property
    def metrics(self) -> tuple:
        """The metric columns of this sweep's table (:func:`metrics_for`)."""
        return metrics_for(self.scenario_data)

    def with_draws(self, draws: int) -> Sweep:
        """The same sweep with another number of draws: the first draws are the same runs
        (same sample ids, same values), so a table can be extended with ``--resume``."""
        if isinstance(draws, bool) or not isinstance(draws, int) or draws < 1:
            raise SweepError(self.source, "samples", f"must be an integer >= 1, got {draws!r}")
        if not self.random_axes:
            raise SweepError(self.source, "samples", "no key is random: nothing to draw")
        return _check_size(dataclasses.replace(self, draws=draws))

    @property
    def keys(self) -> tuple:
        return tuple(a.key for a in self.axes)

    @property
    def grid_axes(self) -> tuple:
        return tuple(a for a in self.axes if a.is_grid)

    @property
    def random_axes(self) -> tuple:
        return tuple(a for a in self.axes if not a.is_grid)

    @property
    def grid_size(self) -> int:
        return math.prod(len(a.values) for a in self.grid_axes)

    @property
    def size(self) -> int:
        """Number of runs (sample ids are ``0 .. size - 1``)."""
        return self.draws * self.grid_size

    def values(self, sample: int) -> dict:
        """Key -> value of sample ``sample`` (in file order); depends on the id alone."""
        if not 0 <= sample < self.size:
            raise IndexError(f"sample {sample} outside 0..{self.size - 1}")
        draw, cell = divmod(sample, self.grid_size)
        grid = {}
        for axis in reversed(self.grid_axes):      # the last grid axis varies fastest
            cell, i = divmod(cell, len(axis.values))
            grid[axis.key] = axis.value(axis.values[i])
        return {a.key: grid[a.key] if a.is_grid else a.draw(self.seed, draw) for a in self.axes}

    def scenario_dict(self, values: dict) -> dict:
        """The scenario table with ``values`` (dotted keys) put in."""
        return apply_values(self.scenario_data, values)

    def scenario(self, sample: int) -> Scenario:
        """The validated scenario of a sample (raises ScenarioError if infeasible)."""
        return scenario_from_dict(self.scenario_dict(self.values(sample)),
                                  source=f"{self.source} sample {sample}",
                                  default_name=self.scenario_name)


# -- dotted keys ----------------------------------------------------------------------------------
def apply_values(data: dict, values: dict) -> dict:
    """A deep copy of the scenario table ``data`` with each dotted key set to its value."""
    out = copy.deepcopy(data)
    for dotted, value in values.items():
        *tables, last = dotted.split(".")
        node = out
        for name in tables:
            node = node.setdefault(name, {})
            if not isinstance(node, dict):
                raise ScenarioError("<sweep>", dotted, f"'{name}' is not a table")
        node[last] = value
    return out


def base_value(scenario: Scenario, dotted: str):
    """The value a scenario uses for a dotted key (its file's value or the default), or None."""
    from controller.parameters import CONTROLLER_PARAMETER_DEFAULTS
    from plant import DEFAULT_MAX_SUBSTEP, STATE_NAMES

    if dotted in _NO_BASE:
        return None
    section, _, name = dotted.partition(".")
    if not name:
        return getattr(scenario, section, None)
    if section in ("wheel", "arm"):
        return getattr(getattr(scenario, section), name, None)
    if section == "initial" and name in STATE_NAMES:
        return scenario.initial_state[STATE_NAMES.index(name)]
    if section == "plant":
        if name == "max_substep":
            return scenario.plant_parameters.get(name, DEFAULT_MAX_SUBSTEP)
        return getattr(scenario.plant_params(), name, None)
    if section == "controller":
        p = scenario.controller_parameters
        if name in p:
            return p[name]
        if name in CONTROLLER_PARAMETER_DEFAULTS:   # the controller FMU's own default
            return CONTROLLER_PARAMETER_DEFAULTS[name]
        return getattr(scenario.design_params(), name, None)
    return None


def sweep_fingerprint(sweep: Sweep, vary: dict) -> str:
    """Hash of everything a run is given (:meth:`Sweep.run_settings`), the varied keys as the
    file gives them and the seed; not the number of draws (a table may be extended)."""
    return hashlib.sha256(json.dumps(
        {"run": sweep.run_settings(), "vary": vary, "seed": sweep.seed},
        sort_keys=True, default=repr).encode()).hexdigest()[:16]


# -- loading --------------------------------------------------------------------------------------
def load_sweep(path) -> Sweep:
    """Read and validate a sweep file (see the module docstring). Raises :class:`SweepError`."""
    from ..input_files import InputContentError, load_toml, missing_file_reason

    path = Path(path)
    reason = missing_file_reason(path)
    if reason:
        raise SweepError(path, None, reason)

    try:
        data = load_toml(path, "sweep")
    except InputContentError as exc:
        raise SweepError(path, exc.key, exc.reason) from None
    except OSError as exc:
        raise SweepError(path, None, f"cannot be read: {exc.strerror or exc}") from None
    return sweep_from_dict(data, source=path, base_dir=path.parent)


def sweep_from_dict(data: dict, source="<dict>", base_dir=None) -> Sweep:
    """Validate a parsed sweep table (see :func:`load_sweep`)."""
    for key in data:
        if key not in _TOP_KEYS:
            raise SweepError(source, key, "unknown key; allowed: " + ", ".join(sorted(_TOP_KEYS)))
    if "scenario" not in data or not isinstance(data["scenario"], str):
        raise SweepError(source, "scenario", "missing: a shipped scenario name or a path to a "
                                             "scenario file")
    scenario_data, scenario_name = _scenario_table(source, data["scenario"], base_dir)
    seed = _integer(source, "seed", data.get("seed", 0), minimum=0)
    description = data.get("description", "")
    if not isinstance(description, str):
        raise SweepError(source, "description", f"must be a string, got {description!r}")
    fall_angle = _float(source, "fall_angle", data.get("fall_angle", DEFAULT_FALL_ANGLE))
    if fall_angle <= 0.0:
        raise SweepError(source, "fall_angle", f"must be positive, got {fall_angle}")

    fixed = _table(source, "set", data.get("set", {}))
    if fixed:
        scenario_data = apply_values(scenario_data, fixed)
    base = _scenario(source, "set", scenario_data, scenario_name)

    vary = _table(source, "vary", data.get("vary", {}))
    if not vary:
        raise SweepError(source, "vary", "nothing varies: add at least one key to [vary]")
    axes = tuple(_axis(source, key, spec, base, scenario_data) for key, spec in vary.items())
    random_axes = [a for a in axes if not a.is_grid]
    if random_axes:
        if "samples" not in data:
            raise SweepError(source, "samples", "missing: the number of Monte Carlo draws of "
                             + ", ".join(a.key for a in random_axes))
        draws = _integer(source, "samples", data["samples"], minimum=1)
    else:
        draws = 1
        if "samples" in data:
            raise SweepError(source, "samples", "no key is random (only grid 'values'): "
                                                "remove samples")

    limits = _table(source, "limits", data.get("limits", {}))
    for key, value in limits.items():
        known = metrics_for(scenario_data)
        if key not in known:
            raise SweepError(source, f"limits.{key}", "unknown metric; metrics are "
                             + ", ".join(known))
        limits[key] = _float(source, f"limits.{key}", value)
        if limits[key] < 0.0:
            raise SweepError(source, f"limits.{key}", f"must be >= 0, got {value}")

    sweep = Sweep(source=str(source), description=description, scenario_data=scenario_data,
                  scenario_name=scenario_name, axes=axes, draws=draws, seed=seed, limits=limits,
                  fall_angle=fall_angle, fingerprint="")
    sweep = dataclasses.replace(sweep, fingerprint=sweep_fingerprint(sweep, vary))
    _check_size(sweep)   # before checking every grid point: there may be 1e12 of them
    _check_values(sweep)
    return sweep


def _check_size(sweep) -> Sweep:
    """``sweep`` if it has at most :data:`MAX_RUNS` runs, else :class:`SweepError`."""
    if sweep.size > MAX_RUNS:
        key = "samples" if sweep.draws > 1 else "vary"
        most = MAX_RUNS // sweep.grid_size
        bound = (f"give at most {most:,} samples for the {sweep.grid_size:,} grid points, or "
                 "fewer grid values" if most >= 1 else "give fewer grid values")
        raise SweepError(sweep.source, key, f"{sweep.size:,} runs ({sweep.draws:,} draws x "
                         f"{sweep.grid_size:,} grid points) are more than the {MAX_RUNS:,} a "
                         f"sweep may have: {bound}")
    return sweep


def _scenario_table(source, name, base_dir):
    candidate = Path(name)
    if base_dir is not None and not candidate.is_absolute() and candidate.suffix == ".toml":
        relative = Path(base_dir) / candidate
        if relative.is_file():
            candidate = relative
    try:
        path = scenario_path(candidate if candidate.suffix == ".toml" else name)
        data = read_scenario_table(path)
    except ScenarioError as exc:
        where = f"scenario: {exc.key}" if exc.key else "scenario"
        raise SweepError(source, where, f"{name}: {exc.reason}") from None
    return data, path.stem


def _scenario(source, key, data, name) -> Scenario:
    try:
        return scenario_from_dict(data, source=source, default_name=name)
    except ScenarioError as exc:
        raise SweepError(source, f"{key}: {exc.key}" if exc.key else key, exc.reason) from None


def _axis(source, key, spec, base: Scenario, scenario_data: dict) -> Axis:
    where = f"vary.{key}"
    _check_key(source, key, scenario_data)
    if not isinstance(spec, dict):
        raise SweepError(source, where, "must be a table: { values = [...] } or "
                                        "{ distribution = ..., ... }")
    allowed = {"values", "distribution", "relative", *itertools.chain(*DISTRIBUTIONS.values()),
               "mean"}
    for k in spec:
        if k not in allowed:
            raise SweepError(source, f"{where}.{k}", "unknown key; allowed: "
                             + ", ".join(sorted(allowed)))
    relative = spec.get("relative", False)
    if not isinstance(relative, bool):
        raise SweepError(source, f"{where}.relative", f"must be true or false, got {relative!r}")
    base_val = base_value(base, key)
    if relative:
        if isinstance(base_val, bool) or not isinstance(base_val, (int, float)) \
                or not math.isfinite(base_val) or base_val == 0.0:
            raise SweepError(source, f"{where}.relative", f"'{key}' has no non-zero numeric "
                             "value in the scenario to be relative to; give absolute values")
    if ("values" in spec) == ("distribution" in spec):
        raise SweepError(source, where, "give either values = [...] (a grid axis) or "
                                        "distribution = " + " | ".join(DISTRIBUTIONS))
    if "values" in spec:
        values = spec["values"]
        if not isinstance(values, list) or not values:
            raise SweepError(source, f"{where}.values", "must be a non-empty list")
        if len(set(map(repr, values))) != len(values):
            seen = set()
            repeated = next(v for v in values if repr(v) in seen or seen.add(repr(v)))
            raise SweepError(source, f"{where}.values", f"{repeated!r} is given "
                             f"{sum(repr(v) == repr(repeated) for v in values)} times in the list "
                             f"of {len(values)} values")
        if relative and any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in values):
            raise SweepError(source, f"{where}.values", "relative values must be numbers")
        extra = set(spec) - {"values", "relative"}
        if extra:
            raise SweepError(source, where, f"{', '.join(sorted(extra))} belong to a "
                                            "distribution, not to a values list")
        return Axis(key, values=tuple(values), relative=relative, base=base_val)
    name = spec["distribution"]
    if name not in DISTRIBUTIONS:
        raise SweepError(source, f"{where}.distribution", f"{name!r} is not one of "
                         + ", ".join(DISTRIBUTIONS))
    needed, optional = DISTRIBUTIONS[name], _OPTIONAL[name]
    params = {}
    for k in spec:
        if k in ("distribution", "relative"):
            continue
        if k not in needed and k not in optional:
            raise SweepError(source, f"{where}.{k}", f"not a parameter of {name} (it takes "
                             + ", ".join(needed + optional) + ")")
        params[k] = _float(source, f"{where}.{k}", spec[k])
    for k in needed:
        if k not in params:
            raise SweepError(source, f"{where}.{k}", f"missing parameter of {name}")
    if name in ("uniform", "loguniform") and not params["low"] < params["high"]:
        raise SweepError(source, where, f"needs low < high, got low = {params['low']}, "
                                        f"high = {params['high']}")
    if name == "loguniform" and params["low"] <= 0.0:
        raise SweepError(source, f"{where}.low", f"loguniform needs low > 0, got {params['low']}")
    if name == "normal":
        if params["std"] <= 0.0:
            raise SweepError(source, f"{where}.std", f"must be positive, got {params['std']}")
        if "mean" not in params and not isinstance(base_val, (int, float)) and not relative:
            raise SweepError(source, f"{where}.mean", f"'{key}' has no value in the scenario "
                                                      "to be the mean: give mean")
    if isinstance(base_val, bool) or isinstance(base_val, str):
        raise SweepError(source, where, f"'{key}' is not a number ({base_val!r}); vary it with "
                                        "values = [...]")
    return Axis(key, distribution=name, parameters=params, relative=relative, base=base_val)


def _check_key(source, key, scenario_data: dict):
    """An unknown or unvariable key is reported as such (before its values are looked at)."""
    section, _, name = key.partition(".")
    if not name and key not in _VARIABLE_TOP_KEYS or section in _FIXED_TOP_KEYS:
        raise SweepError(source, f"vary.{key}", "cannot be varied; vary "
                         + ", ".join(_VARIABLE_TOP_KEYS) + " or a dotted key of a table "
                         "(plant.m3, controller.Q2, initial.omega2, wheel.end, ...)")
    try:
        # The scenario checks a table's key names before its values: a probe value suffices.
        scenario_from_dict(apply_values(scenario_data, {key: 1.0}))
    except ScenarioError as exc:
        if exc.reason.startswith("unknown key") or "not a table" in exc.reason:
            raise SweepError(source, f"vary.{key}", exc.reason) from None


def _check_values(sweep: Sweep):
    """Every grid combination, and each bounded distribution's ends, on the scenario."""
    grid = sweep.grid_axes
    combos = itertools.product(*[a.values for a in grid]) if grid else [()]
    for combo in combos:
        values = {a.key: a.value(v) for a, v in zip(grid, combo)}
        _check(sweep, values)
        for axis in sweep.random_axes:
            for end in axis.ends():
                _check(sweep, {**values, axis.key: end})


def _check(sweep, values):
    try:
        scenario_from_dict(sweep.scenario_dict(values), source=sweep.source,
                           default_name=sweep.scenario_name)
    except ScenarioError as exc:
        shown = ", ".join(f"{k} = {reprlib.repr(v)}" for k, v in values.items())
        raise SweepError(sweep.source, _culprit(exc, values), f"{exc.reason} (at {shown})") \
            from None


def _culprit(exc: ScenarioError, values: dict) -> str:
    """The varied key a scenario error is about (``vary`` when it cannot be told)."""
    key = exc.key or ""
    hits = [k for k in values if k == key or key.startswith(k + ".") or k.startswith(key + ".")]
    if not hits and key == "plant/controller":     # a WAcrobotParameters error names the field
        model = [k for k in values if k.split(".")[0] in ("plant", "controller")]
        hits = [k for k in model if k.split(".", 1)[1] in exc.reason] or model
    return f"vary.{hits[0]}" if hits else "vary"


def _table(source, key, value) -> dict:
    if not isinstance(value, dict):
        raise SweepError(source, key, "must be a table")
    return dict(value)


def _integer(source, key, value, minimum):
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise SweepError(source, key, f"must be an integer >= {minimum}, got {reprlib.repr(value)}")
    return int(value)


def _float(source, key, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise SweepError(source, key, f"must be a finite number, got {reprlib.repr(value)}")
    return float(value)
