"""pythonfmu slave of the WAcrobot tracking controller: a thin adapter around controller/.

Timing (docs/controller.md): the outputs are computed from the current inputs at
exitInitializationMode and at the START of every doStep, and held until the next one. The gain
table is built once, at exitInitializationMode; doStep only evaluates the law.
"""
from __future__ import annotations

import math

from pythonfmu import DefaultExperiment
from pythonfmu.enums import Fmi2Status

from fmu_src.runtime.base import WAcrobotError, WAcrobotSlaveBase
from fmu_src.runtime.provenance import record_import_error

try:  # a host without numpy/scipy/control gets a clear message at instantiation
    # The gain design (at initialisation) needs python-control, which `controller` imports
    # only when a design runs: import it here so that a host without it is told at once.
    import control  # noqa: F401

    from controller import (
        CONTROLLER_PARAMETER_NAMES,
        CONTROLLER_PARAMETERS,
        TrackingController,
        arm_tracking_errors,
        blas_limit_problem,
    )
    from controller.modes import (
        DEFAULT_MODE,
        DYNAMIC,
        SWING_UP,
        controller_mode_description,
        mode_valued,
    )
    from controller.swingup import GAIN_COLUMNS, GAIN_UNITS
    from plant import PARAMETER_NAMES, PARAMETERS, STATE_NAMES, STATE_UNITS, InfeasibleEquilibrium
    from plant import __version__ as PLANT_VERSION
except ImportError as exc:
    record_import_error(__name__, exc)
    PLANT_VERSION = "unknown"
    STATE_NAMES = STATE_UNITS = GAIN_COLUMNS = GAIN_UNITS = ()   # never used: refused start

_STATE_DESCRIPTIONS = (
    "Measured wheel rotation angle (plant output theta1)",
    "Measured first-arm angle from the vertical (plant output theta2)",
    "Measured second-arm angle relative to the first arm (plant output theta3)",
    "Measured wheel angular velocity (plant output omega1)",
    "Measured first-arm angular velocity (plant output omega2)",
    "Measured second-arm angular velocity relative to the first arm (plant output omega3)",
)
REFERENCE_INPUTS = (
    ("x_ref", "m", "Wheel-centre position reference"),
    ("v_ref", "m/s", "Wheel-centre velocity reference"),
    ("arm_ref", "rad", "Tracked arm angle reference (theta2 if tracked_arm = 1, absolute "
                       "second-arm angle theta3_abs if tracked_arm = 2); also the scheduling "
                       "variable"),
    ("arm_rate_ref", "rad/s", "Rate of the tracked arm angle reference"),
)
#: Inputs of the dynamic mode (mode = 2): the planned state and the feed-forward torques of
#: controller.planner (the reference source FMU plays them). Declared after every older variable.
PLAN_INPUTS = (
    ("theta1_plan", "rad", "Planned wheel rotation angle (dynamic mode)"),
    ("theta2_plan", "rad", "Planned first-arm angle from the vertical (dynamic mode)"),
    ("theta3_plan", "rad", "Planned second-arm angle relative to the first arm (dynamic mode)"),
    ("omega1_plan", "rad/s", "Planned wheel angular velocity (dynamic mode)"),
    ("omega2_plan", "rad/s", "Planned first-arm angular velocity (dynamic mode)"),
    ("omega3_plan", "rad/s", "Planned second-arm angular velocity relative to the first arm "
                             "(dynamic mode)"),
    ("tau1_ff", "N.m", "Feed-forward wheel torque of the plan (dynamic mode)"),
    ("tau2_ff", "N.m", "Feed-forward elbow torque of the plan (dynamic mode)"),
)
#: Inputs of the swing-up mode (mode = 3) besides PLAN_INPUTS: the plan's time-varying LQR gain
#: (controller.swingup; the reference source plays it). Declared after every older variable.
GAIN_INPUTS = tuple(
    (name, unit, f"Swing-up plan: time-varying LQR gain from {name[3:]} to tau{name[1]} "
                 "(swing-up mode)") for name, unit in zip(GAIN_COLUMNS, GAIN_UNITS))
INPUT_NAMES = STATE_NAMES + tuple(r[0] for r in REFERENCE_INPUTS) + tuple(
    r[0] for r in PLAN_INPUTS) + tuple(r[0] for r in GAIN_INPUTS)
OUTPUTS = (
    ("tau1", "N.m", "Wheel torque command, u_eq - K (x - x_ref) (mode 1) or "
                    "tau1_ff - K (x - x_plan) (mode 2), held over the step"),
    ("tau2", "N.m", "Elbow torque command, tau2_eq - K (x - x_ref) (mode 1) or "
                    "tau2_ff - K (x - x_plan) (mode 2), held over the step"),
    ("theta2_ref", "rad", "First-arm reference angle (tracked, or calculated from the manifold; "
                          "the planned angle in mode 2)"),
    ("theta3_abs_ref", "rad", "Absolute second-arm reference angle (calculated from the "
                              "manifold, or tracked; the planned angle in mode 2)"),
    ("tau2_eq", "N.m", "Feed-forward elbow torque holding the arms at the reference angles"),
)
OUTPUT_NAMES = tuple(o[0] for o in OUTPUTS)
#: The arms' tracking errors, as result.csv defines them (scenarios/results.py), from the inputs
#: the outputs above are computed from (so that they come out of a Jacobi container exact, one
#: step late like theta2_ref). Declared after every older variable.
ERROR_OUTPUTS = (
    ("theta2_error", "rad", "Tracking error of the first arm, theta2 - theta2_ref (computed "
                            "with the outputs, from the inputs at the start of the step)"),
    ("omega2_error", "rad/s", "Tracking error of the first arm's rate, omega2 - omega2_ref "
                              "(manifold rate reference; the planned rate in modes 2 and 3)"),
    ("theta3_abs_error", "rad", "Tracking error of the second arm's absolute angle, "
                                "(theta2 + theta3) - theta3_abs_ref"),
    ("omega3_abs_error", "rad/s", "Tracking error of the second arm's absolute rate, "
                                  "(omega2 + omega3) - omega3_abs_ref (manifold rate "
                                  "reference; the planned rate in modes 2 and 3)"),
)
#: The inputs of one swing-up plan row (controller.swingup.SwingUpPlan.row), in row order.
_SWINGUP_ROW = tuple(r[0] for r in PLAN_INPUTS) + tuple(r[0] for r in GAIN_INPUTS)


#: Designed controllers by parameter key (see _build_controller), oldest first.
_DESIGNS: dict = {}
_MAX_DESIGNS = 4


class NonFiniteCommand(WAcrobotError, ArithmeticError):
    """The control law gave a NaN or infinite output (inputs so large that the product
    overflows)."""


class WAcrobotController(WAcrobotSlaveBase):
    """Gain-scheduled LQR tracking controller of the WAcrobot (paper 3.3)."""

    description = ("WAcrobot gain-scheduled LQR tracking controller: manifold references, "
                   "u = u_eq(sigma) - K(sigma)(x - x_ref); outputs computed at the start of "
                   "each doStep from the current inputs and held")
    version = PLANT_VERSION
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=12.0, step_size=1e-3)
    # The torques use every input; the calculated references only the tracked angle.
    output_dependencies = {"tau1": INPUT_NAMES, "tau2": INPUT_NAMES,
                           "theta2_ref": ("arm_ref", "theta2_plan"),
                           "theta3_abs_ref": ("arm_ref", "theta2_plan", "theta3_plan"),
                           "tau2_eq": ("arm_ref",),
                           "caught": STATE_NAMES + ("x_ref",),
                           "theta2_error": ("theta2", "arm_ref", "theta2_plan"),
                           "omega2_error": ("omega2", "arm_ref", "arm_rate_ref", "omega2_plan"),
                           "theta3_abs_error": ("theta2", "theta3", "arm_ref", "theta2_plan",
                                                "theta3_plan"),
                           "omega3_abs_error": ("omega2", "omega3", "arm_ref", "arm_rate_ref",
                                                "omega2_plan", "omega3_plan")}

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        for name, unit, desc in zip(STATE_NAMES, STATE_UNITS, _STATE_DESCRIPTIONS):
            self.declare(name, "input", unit, desc)
        for name, unit, desc in REFERENCE_INPUTS:
            self.declare(name, "input", unit, desc)
        for name, unit, desc in OUTPUTS:
            self.declare(name, "output", unit, desc)
        # controller.CONTROLLER_PARAMETERS, with the design model's physical parameters after
        # tracked_arm (the declaration order is the value references).
        tracked_arm, *weights_and_limits = CONTROLLER_PARAMETERS
        self._declare_controller_parameter(tracked_arm)
        for p in PARAMETERS:
            self.declare(p.name, "parameter", p.unit, "Design model: "
                         + p.description[0].lower() + p.description[1:], start=p.default)
        for spec in weights_and_limits:
            self._declare_controller_parameter(spec)
        # Declared last so that the value references of the older variables stay as they were.
        self.declare_boolean(
            "wheel_reaction", "parameter", "Design model: wheel-motor reaction (true = the first "
            "arm receives -tau1, the physically complete actuation; false = tau1 acts on the "
            "wheels only, the paper's actuation); sets the input matrix B of every LQR design",
            start=False)
        for name, unit, desc in PLAN_INPUTS:
            self.declare(name, "input", unit, desc)
        self.declare_integer("mode", "parameter", controller_mode_description(),
                             start=DEFAULT_MODE.value)
        for name, unit, desc in GAIN_INPUTS:
            self.declare(name, "input", unit, desc)
        self.declare("caught", "output", "1",
                     "Swing-up mode: 1 while the upright LQR holds the robot (caught; engaged and "
                     "released with hysteresis), 0 while the plan is tracked; 0 in the other "
                     "modes")
        for name, unit, desc in ERROR_OUTPUTS:
            self.declare(name, "output", unit, desc)
        self._controller = None
        self._controller_key = None
        self._blas_problem_logged = False

    # -- parameters ----------------------------------------------------------------------------
    def _declare_controller_parameter(self, spec):
        if spec.kind == "Integer":
            self.declare_integer(spec.name, "parameter", spec.description, start=spec.default)
        else:
            self.declare(spec.name, "parameter", spec.unit, spec.description, start=spec.default)

    def _parameter_key(self):
        return tuple(getattr(self, n) for n in
                     PARAMETER_NAMES + ("wheel_reaction",) + CONTROLLER_PARAMETER_NAMES)

    def _build_controller(self):
        # The parameter rules (default range, no-limit value) live in from_parameters alone.
        # A design is kept per process by its parameters (a TrackingController holds no run
        # state): a sweep's runs, each a reset or new instance, redesign only when the design
        # inputs change (25 Riccati solves, 50-90 ms).
        key = self._parameter_key()
        controller = _DESIGNS.get(key)
        if controller is None:
            controller = TrackingController.from_parameters(self)
            while len(_DESIGNS) >= _MAX_DESIGNS:
                _DESIGNS.pop(next(iter(_DESIGNS)))
            _DESIGNS[key] = controller
        self._controller = controller
        self._controller_key = key
        problem = blas_limit_problem()
        if problem and not self._blas_problem_logged:
            # The host's Python may lack threadpoolctl (requirements.txt lists it): the design
            # still works, only slower; say so once per instance.
            self._blas_problem_logged = True
            self.log(f"{problem} (the Python packages this FMU uses are listed in "
                     f"{self.resources}/requirements.txt)", Fmi2Status.warning)

    # -- FMI -----------------------------------------------------------------------------------
    def initialize(self):
        mode_valued(self.mode)   # ValueError naming the valid modes
        if self._controller_key != self._parameter_key():
            self._build_controller()

    def initial_outputs(self):
        # In initialisation mode an engine (libcosim) may read the torques to hand them to the
        # plant before anyone exits initialisation: compute them from the current parameters and
        # inputs. The gain table is rebuilt only when a parameter changed since the last build.
        self.initialize()
        self._update_outputs()

    def exit_initialization_mode(self):
        super().exit_initialization_mode()   # validates parameters, builds the gain table
        try:
            self._update_outputs()
        except (InfeasibleEquilibrium, NonFiniteCommand) as exc:
            self._initialized = False
            raise ValueError(f"{self.instance_name}: initial reference refused: {exc}") from None

    def step(self, current_time, step_size):
        try:
            self._update_outputs()
        except (InfeasibleEquilibrium, NonFiniteCommand) as exc:
            self.log_error(f"t = {current_time:.9g} s: reference refused, outputs kept: {exc}")
            return False
        return True

    def _update_outputs(self):
        state = (self.theta1, self.theta2, self.theta3, self.omega1, self.omega2, self.omega3)
        if self.mode == SWING_UP.value:
            *outputs, caught = self._controller.compute_swingup(
                state, tuple(getattr(self, n) for n in _SWINGUP_ROW), self.x_ref,
                self.caught > 0.5)
            self._check_finite(outputs)
            (self.tau1, self.tau2, self.theta2_ref, self.theta3_abs_ref, self.tau2_eq) = outputs
            self.caught = 1.0 if caught else 0.0
            self._update_errors(state, (self.omega2_plan, self.omega3_plan))
            return
        if self.mode == DYNAMIC.value:
            outputs = self._controller.compute_dynamic(
                state, (self.theta1_plan, self.theta2_plan, self.theta3_plan, self.omega1_plan,
                        self.omega2_plan, self.omega3_plan), self.tau1_ff, self.tau2_ff,
                self.arm_ref)
            rates = (self.omega2_plan, self.omega3_plan)
        else:
            outputs = self._controller.compute(
                state, self.x_ref, self.v_ref, self.arm_ref, self.arm_rate_ref)
            reference = self._controller.reference.scalar(self.x_ref, self.v_ref, self.arm_ref,
                                                          self.arm_rate_ref)[0]
            rates = (reference[4], reference[5])
        self._check_finite(outputs)
        (self.tau1, self.tau2, self.theta2_ref, self.theta3_abs_ref, self.tau2_eq) = outputs
        self._update_errors(state, rates)

    def _update_errors(self, state, rates):
        """The tracking-error outputs from ``state``, the reference outputs just computed and
        ``rates`` = (omega2_ref, omega3_ref relative) (:func:`controller.arm_tracking_errors`)."""
        (self.theta2_error, self.omega2_error, self.theta3_abs_error,
         self.omega3_abs_error) = arm_tracking_errors(state, self.theta2_ref,
                                                      self.theta3_abs_ref, *rates)

    def _check_finite(self, outputs):
        if not all(map(math.isfinite, outputs)):
            # Finite but huge inputs (1e306) overflow the gain product: refuse, keep the outputs.
            raise NonFiniteCommand(
                "non-finite outputs " + ", ".join(f"{n} = {v}" for n, v in
                                                  zip(OUTPUT_NAMES, outputs)
                                                  if not math.isfinite(v))
                + " from the inputs " + ", ".join(f"{n} = {getattr(self, n)}"
                                                  for n in INPUT_NAMES))

    def _set_fmu_state(self, state):
        super()._set_fmu_state(state)
        # A restored state may come from another instance: rebuild the gain table if the
        # parameters it carries differ from the ones the current table was designed for.
        if self._initialized and self._controller_key != self._parameter_key():
            self._build_controller()
