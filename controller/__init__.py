"""WAcrobot tracking controller: LSPB trajectories, manifold references, LQR gain schedule.

Builds on ``plant`` (equilibrium manifold, exact linearisation); see docs/controller.md.
"""
from .blas import blas_limit_problem, single_blas_thread
from .law import ControlOutput, TrackingController, arm_tracking_errors
from .modes import (
    CONTROLLER_MODES,
    DEFAULT_MODE,
    MODE_VALUES,
    MODES,
    ControllerMode,
    invalid_mode_message,
    mode_named,
    mode_valued,
)
from .parameters import (
    CONTROLLER_PARAMETER_DEFAULTS,
    CONTROLLER_PARAMETER_NAMES,
    CONTROLLER_PARAMETERS,
    INTEGER_CONTROLLER_PARAMETERS,
    NO_LIMIT,
    ControllerParameterSpec,
)
from .reference import TRACKED_ARMS, ManifoldReference, Reference, check_tracked_arm
from .schedule import (
    DEFAULT_POINTS,
    DEFAULT_Q,
    DEFAULT_R,
    DEFAULT_SCHEDULE,
    MAX_POINTS,
    STABILISABILITY_TOL,
    GainSchedule,
    design_lqr,
    stabilisability_margin,
    survey_manifold,
    weight_matrix,
)
from .trajectory import LSPB

__all__ = [
    "LSPB", "ManifoldReference", "Reference", "TRACKED_ARMS", "check_tracked_arm",
    "GainSchedule", "DEFAULT_Q", "DEFAULT_R", "DEFAULT_SCHEDULE", "DEFAULT_POINTS", "MAX_POINTS",
    "STABILISABILITY_TOL", "weight_matrix", "stabilisability_margin", "design_lqr",
    "survey_manifold", "ControlOutput", "TrackingController", "NO_LIMIT",
    "CONTROLLER_PARAMETER_NAMES", "CONTROLLER_PARAMETERS", "CONTROLLER_PARAMETER_DEFAULTS",
    "INTEGER_CONTROLLER_PARAMETERS", "ControllerParameterSpec", "MODES", "MODE_VALUES",
    "DEFAULT_MODE", "CONTROLLER_MODES",
    "ControllerMode", "mode_named", "mode_valued", "invalid_mode_message", "single_blas_thread",
    "blas_limit_problem", "arm_tracking_errors",
]
