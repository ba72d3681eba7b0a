"""The WAcrobot parameter object: Table 2 of the paper as defaults, units, validation.

Every physical parameter is written once, in :data:`PARAMETERS` (name, unit, default, bounds,
description). The :class:`WAcrobotParameters` fields, their validation and docstring, the
``PARAMETER_*`` lookups, the FMU parameter declarations of both slaves and the variable tables
of docs/importing.md (generated from the FMUs) all come from it.
"""
from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import TYPE_CHECKING, NamedTuple

from .errors import WAcrobotError

__all__ = ["WAcrobotParameters", "ParameterError", "ParameterSpec", "PARAMETERS",
           "PARAMETER_NAMES", "PARAMETER_UNITS", "PARAMETER_DESCRIPTIONS", "PARAMETER_DEFAULTS"]


class ParameterError(WAcrobotError, ValueError):
    """A physical parameter is out of its valid range; the message names it and its value."""


#: The messages of :meth:`ParameterSpec.check`, written once: ``codegen`` turns them into the
#: printf formats of the native FMUs' checks (``{value}`` and ``{limit}`` become numbers).
NOT_FINITE_MESSAGE = "parameter {name} = {value} is not finite"
BOUND_MESSAGE = "parameter {name} = {value} {unit} must be {bound}"
AT_MOST_MESSAGE = "parameter {name} = {value} {unit} must not exceed {other} = {limit} {unit}"


class ParameterSpec(NamedTuple):
    """One physical parameter: the single source of its name, unit, default and bounds.

    Attributes
    ----------
    name, unit : str
        FMU variable name and SI unit (FMI unit syntax).
    default : float
        Table 2 of the paper (``g``: 9.81, which Table 2 omits).
    description : str
        One line, as in the FMU's model description.
    zero_allowed : bool
        False: the value must be > 0; True: >= 0.
    at_most : str or None
        Name of a parameter the value must not exceed (a centre of mass lies on its arm).
    """

    name: str
    unit: str
    default: float
    description: str
    zero_allowed: bool = False
    at_most: str | None = None

    def check(self, value, values) -> float:
        """``value`` as a float, or :class:`ParameterError` naming the parameter and the bound.

        ``values`` maps the names checked before this one to their values (for ``at_most``).
        """
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParameterError(f"parameter {self.name} must be a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise ParameterError(NOT_FINITE_MESSAGE.format(name=self.name, value=value))
        if value < 0.0 or (value == 0.0 and not self.zero_allowed):
            raise ParameterError(BOUND_MESSAGE.format(name=self.name, value=value, unit=self.unit,
                                                      bound=self.lower_bound))
        if self.at_most is not None and value > values[self.at_most]:
            raise ParameterError(AT_MOST_MESSAGE.format(
                name=self.name, value=value, unit=self.unit, other=self.at_most,
                limit=values[self.at_most]))
        return value

    @property
    def lower_bound(self) -> str:
        """The lower bound in words, as the messages say it: ``">= 0"`` or ``"positive"``."""
        return ">= 0" if self.zero_allowed else "positive"

    @property
    def bounds(self) -> str:
        """The valid range in words (for docstrings)."""
        text = ">= 0" if self.zero_allowed else "> 0"
        return text + (f", <= {self.at_most}" if self.at_most else "")


#: The physical parameters, in FMU declaration order (do not reorder: value references).
PARAMETERS = (
    ParameterSpec("m1", "kg", 1.22, "Mass of the two wheels together"),
    ParameterSpec("m2", "kg", 0.28, "Mass of the first (passive) arm"),
    ParameterSpec("m3", "kg", 0.72, "Mass of the second (actuated) arm"),
    ParameterSpec("l1", "m", 0.05, "Wheel radius"),
    ParameterSpec("l2", "m", 0.15, "Length of the first arm (joint to joint)"),
    ParameterSpec("l3", "m", 0.45, "Length of the second arm"),
    ParameterSpec("lc2", "m", 0.075,
                  "Distance from the wheel axle to the first arm's centre of mass", at_most="l2"),
    ParameterSpec("lc3", "m", 0.225,
                  "Distance from the elbow joint to the second arm's centre of mass",
                  at_most="l3"),
    ParameterSpec("I1", "kg.m2", 1.53e-3, "Moment of inertia of the wheels about the axle"),
    ParameterSpec("I2", "kg.m2", 5.98e-4,
                  "Moment of inertia of the first arm about its centre of mass"),
    ParameterSpec("I3", "kg.m2", 1.3138e-2,
                  "Moment of inertia of the second arm about its centre of mass"),
    ParameterSpec("g", "m/s2", 9.81, "Gravitational acceleration", zero_allowed=True),
)

PARAMETER_NAMES = tuple(p.name for p in PARAMETERS)
#: Unit of every physical parameter (SI).
PARAMETER_UNITS = {p.name: p.unit for p in PARAMETERS}
#: One-line description of every physical parameter.
PARAMETER_DESCRIPTIONS = {p.name: p.description for p in PARAMETERS}
#: Default (Table 2) of every physical parameter.
PARAMETER_DEFAULTS = {p.name: p.default for p in PARAMETERS}

#: Not a physical parameter but part of the model: the actuation option (an FMU Boolean).
_OPTIONS = ("wheel_reaction",)


class _ParametersMethods:
    """Validation and helpers of :class:`WAcrobotParameters` (its fields come from the table)."""

    __slots__ = ()
    wheel_reaction: bool

    if TYPE_CHECKING:
        # The fields are made from PARAMETERS below; for the type checker every one is a float.
        def __init__(self, **values: float | bool) -> None: ...

        def __getattr__(self, name: str) -> float: ...

    def __post_init__(self):
        checked: dict = {}
        for spec in PARAMETERS:
            checked[spec.name] = spec.check(getattr(self, spec.name), checked)
            object.__setattr__(self, spec.name, checked[spec.name])
        object.__setattr__(self, "wheel_reaction", bool(self.wheel_reaction))

    @classmethod
    def from_values(cls, values) -> WAcrobotParameters:
        """The model of a set of FMU variable values: the one builder for both FMUs and scenarios.

        Parameters
        ----------
        values : mapping or object
            Values by name (a mapping, or an object with those attributes such as an FMU
            slave). :data:`PARAMETER_NAMES` and ``wheel_reaction`` are read, any other name is
            ignored, a missing one takes its default.

        Raises
        ------
        ParameterError
            For an invalid value.
        """
        if isinstance(values, Mapping):
            present = {n: values[n] for n in PARAMETER_NAMES + _OPTIONS if n in values}
        else:
            present = {n: getattr(values, n) for n in PARAMETER_NAMES + _OPTIONS
                       if hasattr(values, n)}
        return cls(**present)

    def replace(self, **changes) -> WAcrobotParameters:
        """A copy with some values changed (validated again).

        Raises
        ------
        ParameterError
            For an unknown name or an invalid value.
        """
        unknown = set(changes) - set(PARAMETER_NAMES) - set(_OPTIONS)
        if unknown:
            raise ParameterError(
                f"unknown parameter(s) {sorted(unknown)}; known: {', '.join(PARAMETER_NAMES)}"
                ", wheel_reaction")
        return dataclasses.replace(self, **changes)  # type: ignore[type-var]

    def as_dict(self) -> dict:
        """The physical parameters (not the actuation option) as a name -> value dict."""
        return {name: getattr(self, name) for name in PARAMETER_NAMES}


def _docstring() -> str:
    lines = ["Physical parameters of the WAcrobot (paper Table 2 as defaults, SI units).", "",
             "Generated from :data:`plant.params.PARAMETERS`.", "",
             "Parameters", "----------"]
    for p in PARAMETERS:
        lines += [f"{p.name} : float", f"    {p.description} [{p.unit}]; default {p.default:g}, "
                                       f"valid {p.bounds}."]
    lines += ["wheel_reaction : bool",
              "    False (the paper): ``tau1`` acts on the wheels only. True: the wheel motor's",
              "    stator is fixed to the first arm, so the arm receives the reaction ``-tau1``",
              "    (the physically complete actuation).", "",
              "Notes", "-----",
              "Table 2 gives no g; 9.81 m/s2 reproduces the paper's |tau2| = 1.065 N.m at",
              "theta2 = 1 rad (the angle theta3_abs = -0.7343 rad does not depend on g).", "",
              "Raises", "------", "ParameterError",
              "    If a value is not a finite number or is out of its valid range (the message",
              "    names the parameter, its value and the bound)."]
    return "\n".join(lines)


if TYPE_CHECKING:
    WAcrobotParameters = _ParametersMethods
else:
    WAcrobotParameters = dataclasses.make_dataclass(
        "WAcrobotParameters",
        [(p.name, float, p.default) for p in PARAMETERS] + [("wheel_reaction", bool, False)],
        bases=(_ParametersMethods,), frozen=True)
    WAcrobotParameters.__module__ = __name__   # for pickling and the docs
    WAcrobotParameters.__doc__ = _docstring()
