"""The WAcrobot parameter object: Table 2 of the paper as defaults, units, validation."""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

__all__ = ["WAcrobotParameters", "ParameterError", "PARAMETER_NAMES", "PARAMETER_UNITS",
           "PARAMETER_DESCRIPTIONS"]


class ParameterError(ValueError):
    """A physical parameter is out of its valid range; the message names it and its value."""


#: Unit of every physical parameter (SI).
PARAMETER_UNITS = {
    "m1": "kg", "m2": "kg", "m3": "kg",
    "l1": "m", "l2": "m", "l3": "m", "lc2": "m", "lc3": "m",
    "I1": "kg.m2", "I2": "kg.m2", "I3": "kg.m2",
    "g": "m/s2",
}

#: One-line description of every physical parameter.
PARAMETER_DESCRIPTIONS = {
    "m1": "Mass of the two wheels together",
    "m2": "Mass of the first (passive) arm",
    "m3": "Mass of the second (actuated) arm",
    "l1": "Wheel radius",
    "l2": "Length of the first arm (joint to joint)",
    "l3": "Length of the second arm",
    "lc2": "Distance from the wheel axle to the first arm's centre of mass",
    "lc3": "Distance from the elbow joint to the second arm's centre of mass",
    "I1": "Moment of inertia of the wheels about the axle",
    "I2": "Moment of inertia of the first arm about its centre of mass",
    "I3": "Moment of inertia of the second arm about its centre of mass",
    "g": "Gravitational acceleration",
}

PARAMETER_NAMES = tuple(PARAMETER_UNITS)


@dataclass(frozen=True)
class WAcrobotParameters:
    """Physical parameters of the WAcrobot (paper Table 2 as defaults, SI units).

    Parameters
    ----------
    m1, m2, m3 : float
        Masses of the wheels, first arm and second arm [kg].
    l1 : float
        Wheel radius [m].
    l2, l3 : float
        Arm lengths [m].
    lc2, lc3 : float
        Joint-to-centre-of-mass distances of the arms [m]; ``lc2 <= l2``, ``lc3 <= l3``.
    I1, I2, I3 : float
        Moments of inertia about the centres of mass [kg.m2] (``I1``: both wheels about the axle).
    g : float
        Gravitational acceleration [m/s2]. Table 2 gives none; 9.81 reproduces the paper's
        |tau2| = 1.065 N.m at theta2 = 1 rad (the angle theta3_abs = -0.7343 rad does not
        depend on g).
    wheel_reaction : bool
        False (the paper): ``tau1`` acts on the wheels only. True: the wheel motor's stator is
        fixed to the first arm, so the arm receives the reaction ``-tau1`` (the physically
        complete actuation).

    Raises
    ------
    ParameterError
        If a mass, length or inertia is not positive and finite, ``g`` is negative or not finite,
        or a centre of mass lies beyond its arm.
    """

    m1: float = 1.22
    m2: float = 0.28
    m3: float = 0.72
    l1: float = 0.05
    l2: float = 0.15
    l3: float = 0.45
    lc2: float = 0.075
    lc3: float = 0.225
    I1: float = 1.53e-3
    I2: float = 5.98e-4
    I3: float = 1.3138e-2
    g: float = 9.81
    wheel_reaction: bool = False

    def __post_init__(self):
        for name in PARAMETER_NAMES:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ParameterError(f"parameter {name} must be a number, got {value!r}")
            value = float(value)
            object.__setattr__(self, name, value)
            if not math.isfinite(value):
                raise ParameterError(f"parameter {name} = {value} is not finite")
            if name == "g":
                if value < 0.0:
                    raise ParameterError(f"parameter g = {value} m/s2 must be >= 0")
            elif value <= 0.0:
                raise ParameterError(
                    f"parameter {name} = {value} {PARAMETER_UNITS[name]} must be positive")
        if self.lc2 > self.l2:
            raise ParameterError(
                f"parameter lc2 = {self.lc2} m must not exceed l2 = {self.l2} m")
        if self.lc3 > self.l3:
            raise ParameterError(
                f"parameter lc3 = {self.lc3} m must not exceed l3 = {self.l3} m")
        object.__setattr__(self, "wheel_reaction", bool(self.wheel_reaction))

    def replace(self, **changes) -> "WAcrobotParameters":
        """A copy with some values changed (validated again).

        Raises
        ------
        ParameterError
            For an unknown name or an invalid value.
        """
        unknown = set(changes) - set(PARAMETER_NAMES) - {"wheel_reaction"}
        if unknown:
            raise ParameterError(
                f"unknown parameter(s) {sorted(unknown)}; known: {', '.join(PARAMETER_NAMES)}"
                ", wheel_reaction")
        return dataclasses.replace(self, **changes)

    def as_dict(self) -> dict:
        """The physical parameters (not the actuation option) as a name -> value dict."""
        return {name: getattr(self, name) for name in PARAMETER_NAMES}
