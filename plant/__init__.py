"""WAcrobot plant: parameters, equations of motion, equilibrium manifold, linearisation.

Physics lives here and only here; the FMU adapters, the controller and the tests call it.
"""
from .dynamics import STATE_NAMES, STATE_UNITS, WAcrobotModel
from .equilibrium import (
    Equilibrium,
    InfeasibleEquilibrium,
    equilibrium_first_arm,
    equilibrium_second_arm,
    first_arm_limit,
    first_arm_slope,
    gravity_moments,
    infeasible,
    parameter_C,
    second_arm_limit,
    second_arm_slope,
)
from .errors import InputFileError, WAcrobotError, WAcrobotWarning
from .integrate import (
    DEFAULT_MAX_SUBSTEP,
    MAX_SUBSTEP_LIMIT,
    MAX_SUBSTEPS,
    TooManySubsteps,
    advance,
    check_max_substep,
    rk4_step,
    substep_count,
)
from .linearize import linearize_equilibrium
from .params import (
    PARAMETER_DEFAULTS,
    PARAMETER_DESCRIPTIONS,
    PARAMETER_NAMES,
    PARAMETER_UNITS,
    PARAMETERS,
    ParameterError,
    ParameterSpec,
    WAcrobotParameters,
)

#: The project's version, written only here (pyproject.toml and the FMUs read it).
__version__ = "0.1.0"

__all__ = [
    "WAcrobotError", "WAcrobotWarning", "InputFileError", "WAcrobotParameters", "ParameterError",
    "ParameterSpec", "PARAMETERS", "PARAMETER_NAMES", "PARAMETER_UNITS", "PARAMETER_DESCRIPTIONS",
    "PARAMETER_DEFAULTS", "WAcrobotModel",
    "STATE_NAMES", "STATE_UNITS", "Equilibrium", "InfeasibleEquilibrium", "gravity_moments",
    "infeasible", "parameter_C", "first_arm_limit", "second_arm_limit", "equilibrium_first_arm",
    "equilibrium_second_arm", "first_arm_slope", "second_arm_slope", "advance", "rk4_step",
    "substep_count", "DEFAULT_MAX_SUBSTEP", "MAX_SUBSTEP_LIMIT", "MAX_SUBSTEPS", "TooManySubsteps",
    "check_max_substep", "linearize_equilibrium",
]
