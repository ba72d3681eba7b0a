"""The controller's parameters: one table of names, kinds, units, defaults and descriptions.

:data:`CONTROLLER_PARAMETERS` is to the controller what :data:`plant.PARAMETERS` is to the
plant. The controller FMU declares its parameters from it (both flavours: the native FMU's
variable table is generated from the pythonfmu slave), :meth:`TrackingController.from_parameters`
takes its defaults from it, and a scenario's ``[controller]`` keys and a sweep's controller
axes are checked against it. The design model's physical parameters and ``wheel_reaction``
are not here: they are the plant's table again. The rules (valid ranges) live with the code
that applies them (:class:`controller.GainSchedule`, :class:`controller.TrackingController`).
"""
from __future__ import annotations

from typing import NamedTuple

from plant import STATE_NAMES

from .schedule import DEFAULT_POINTS, DEFAULT_Q, DEFAULT_R, DEFAULT_SCHEDULE

__all__ = ["ControllerParameterSpec", "CONTROLLER_PARAMETERS", "CONTROLLER_PARAMETER_NAMES",
           "CONTROLLER_PARAMETER_DEFAULTS", "INTEGER_CONTROLLER_PARAMETERS", "NO_LIMIT"]

#: A torque limit at or above this value [N.m] means no limit (an FMU parameter cannot be inf).
NO_LIMIT = 1e9


class ControllerParameterSpec(NamedTuple):
    """One controller parameter, as the controller FMU declares it.

    Attributes
    ----------
    name : str
        FMU variable name (and scenario ``[controller]`` key, except ``tracked_arm``, which a
        scenario sets at the top level).
    kind : str
        ``"Real"`` or ``"Integer"``.
    unit : str
        Unit (FMI syntax; ``"1"`` dimensionless, ``""`` for an Integer).
    default : float or int
    description : str
    """

    name: str
    kind: str
    unit: str
    default: float
    description: str


_AUTO_RANGE = (f"; schedule_min = schedule_max = 0 with schedule_points > 1 (the default) "
               f"selects the tracked arm's default range [{DEFAULT_SCHEDULE[1][0]:g}, "
               f"{DEFAULT_SCHEDULE[1][1]:g}] rad (arm 1) or [{DEFAULT_SCHEDULE[2][0]:g}, "
               f"{DEFAULT_SCHEDULE[2][1]:g}] rad (arm 2)")

#: The controller's own parameters, in FMU declaration order (the design model's physical
#: parameters are declared between ``tracked_arm`` and ``Q1``; do not reorder: value references).
CONTROLLER_PARAMETERS = (
    ControllerParameterSpec(
        "tracked_arm", "Integer", "", 1,
        "Tracked arm: 1 = first-arm angle theta2 (eq. 14 gives the second arm), 2 = absolute "
        "second-arm angle theta3_abs (eq. 18 gives the first arm)"),
    *(ControllerParameterSpec(
        f"Q{i}", "Real", "1", weight,
        f"LQR state weight on {state} (diagonal of Q, >= 0; SI units of {state} assumed)")
      for i, (state, weight) in enumerate(zip(STATE_NAMES, DEFAULT_Q), 1)),
    *(ControllerParameterSpec(
        f"R{i}", "Real", "1", weight,
        f"LQR input weight on {torque} (diagonal of R, > 0; N.m assumed)")
      for i, (torque, weight) in enumerate(zip(("tau1", "tau2"), DEFAULT_R), 1)),
    ControllerParameterSpec("schedule_min", "Real", "rad", 0.0,
                            "Lower end of the gain grid on the tracked angle" + _AUTO_RANGE),
    ControllerParameterSpec("schedule_max", "Real", "rad", 0.0,
                            "Upper end of the gain grid on the tracked angle" + _AUTO_RANGE),
    ControllerParameterSpec("schedule_points", "Integer", "", DEFAULT_POINTS,
                            "Number of LQR design points on the uniform gain grid (1 = one "
                            "fixed gain, needs schedule_min = schedule_max)"),
    ControllerParameterSpec("tau1_max", "Real", "N.m", NO_LIMIT,
                            f"Wheel torque limit (saturation); {NO_LIMIT:g} or more = no limit"),
    ControllerParameterSpec("tau2_max", "Real", "N.m", NO_LIMIT,
                            f"Elbow torque limit (saturation); {NO_LIMIT:g} or more = no limit"),
)

CONTROLLER_PARAMETER_NAMES = tuple(p.name for p in CONTROLLER_PARAMETERS)
#: Default of every controller parameter (the FMU's start values).
CONTROLLER_PARAMETER_DEFAULTS = {p.name: p.default for p in CONTROLLER_PARAMETERS}
#: The parameters that are FMU Integers (a scenario must give whole numbers).
INTEGER_CONTROLLER_PARAMETERS = frozenset(p.name for p in CONTROLLER_PARAMETERS
                                          if p.kind == "Integer")
