"""pythonfmu slave of the WAcrobot tracking controller: a thin adapter around controller/.

Timing (docs/controller.md): the outputs are computed from the current inputs at
exitInitializationMode and at the START of every doStep, and held until the next one. The gain
table is built once, at exitInitializationMode; doStep only evaluates the law.
"""
from __future__ import annotations

import math

from pythonfmu import DefaultExperiment

from fmu_src.runtime.base import WAcrobotSlaveBase
from fmu_src.runtime.provenance import record_import_error

try:  # a host without numpy/scipy/control gets a clear message at instantiation
    from controller import (DEFAULT_POINTS, DEFAULT_Q, DEFAULT_R, DEFAULT_SCHEDULE,
                            TrackingController)
    from plant import STATE_NAMES, STATE_UNITS
    from plant import (PARAMETER_DESCRIPTIONS, PARAMETER_NAMES, PARAMETER_UNITS,
                       InfeasibleEquilibrium, WAcrobotParameters)
    from plant import __version__ as PLANT_VERSION
except ImportError as exc:
    record_import_error(__name__, exc)
    PLANT_VERSION = "unknown"
    STATE_NAMES = STATE_UNITS = ()   # never used: the instance refuses to start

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
                       "second-arm angle theta3_abs if tracked_arm = 2); also the scheduling variable"),
    ("arm_rate_ref", "rad/s", "Rate of the tracked arm angle reference"),
)
INPUT_NAMES = STATE_NAMES + tuple(r[0] for r in REFERENCE_INPUTS)
OUTPUTS = (
    ("tau1", "N.m", "Wheel torque command, u_eq - K (x - x_ref) (held over the step)"),
    ("tau2", "N.m", "Elbow torque command, tau2_eq - K (x - x_ref) (held over the step)"),
    ("theta2_ref", "rad", "First-arm reference angle (tracked, or calculated from the manifold)"),
    ("theta3_abs_ref", "rad", "Absolute second-arm reference angle (calculated from the "
                              "manifold, or tracked)"),
    ("tau2_eq", "N.m", "Feed-forward elbow torque holding the arms at the reference angles"),
)
OUTPUT_NAMES = tuple(o[0] for o in OUTPUTS)
class NonFiniteCommand(ArithmeticError):
    """The control law gave a NaN or infinite output (inputs so large that the product overflows)."""


#: A torque limit at or above this value [N.m] means no limit.
NO_LIMIT = 1e9


class WAcrobotController(WAcrobotSlaveBase):
    """Gain-scheduled LQR tracking controller of the WAcrobot (paper 3.3)."""

    description = ("WAcrobot gain-scheduled LQR tracking controller: manifold references, "
                   "u = u_eq(sigma) - K(sigma)(x - x_ref); outputs computed at the start of "
                   "each doStep from the current inputs and held")
    version = PLANT_VERSION
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=12.0, step_size=1e-3)
    # The torques use every input; the calculated references only the tracked angle.
    output_dependencies = {"tau1": INPUT_NAMES, "tau2": INPUT_NAMES,
                           "theta2_ref": ("arm_ref",), "theta3_abs_ref": ("arm_ref",),
                           "tau2_eq": ("arm_ref",)}

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        for name, unit, desc in zip(STATE_NAMES, STATE_UNITS, _STATE_DESCRIPTIONS):
            self.declare(name, "input", unit, desc)
        for name, unit, desc in REFERENCE_INPUTS:
            self.declare(name, "input", unit, desc)
        for name, unit, desc in OUTPUTS:
            self.declare(name, "output", unit, desc)
        self.declare_integer(
            "tracked_arm", "parameter", "Tracked arm: 1 = first-arm angle theta2 (eq. 14 gives "
            "the second arm), 2 = absolute second-arm angle theta3_abs (eq. 18 gives the first "
            "arm)", start=1)
        defaults = WAcrobotParameters()
        for name in PARAMETER_NAMES:
            self.declare(name, "parameter", PARAMETER_UNITS[name],
                         "Design model: " + PARAMETER_DESCRIPTIONS[name][0].lower()
                         + PARAMETER_DESCRIPTIONS[name][1:], start=getattr(defaults, name))
        for i, (state, w) in enumerate(zip(STATE_NAMES, DEFAULT_Q), 1):
            self.declare(f"Q{i}", "parameter", "1",
                         f"LQR state weight on {state} (diagonal of Q, >= 0; SI units of "
                         f"{state} assumed)", start=w)
        for i, (inp, w) in enumerate(zip(("tau1", "tau2"), DEFAULT_R), 1):
            self.declare(f"R{i}", "parameter", "1",
                         f"LQR input weight on {inp} (diagonal of R, > 0; N.m assumed)", start=w)
        lo1, hi1 = DEFAULT_SCHEDULE[1]
        lo2, hi2 = DEFAULT_SCHEDULE[2]
        auto = (f"; schedule_min = schedule_max = 0 with schedule_points > 1 (the default) "
                f"selects the tracked arm's default range [{lo1:g}, {hi1:g}] rad (arm 1) or "
                f"[{lo2:g}, {hi2:g}] rad (arm 2)")
        self.declare("schedule_min", "parameter", "rad",
                     "Lower end of the gain grid on the tracked angle" + auto, start=0.0)
        self.declare("schedule_max", "parameter", "rad",
                     "Upper end of the gain grid on the tracked angle" + auto, start=0.0)
        self.declare_integer("schedule_points", "parameter",
                             "Number of LQR design points on the uniform gain grid (1 = one "
                             "fixed gain, needs schedule_min = schedule_max)",
                             start=DEFAULT_POINTS)
        self.declare("tau1_max", "parameter", "N.m",
                     f"Wheel torque limit (saturation); {NO_LIMIT:g} or more = no limit",
                     start=NO_LIMIT)
        self.declare("tau2_max", "parameter", "N.m",
                     f"Elbow torque limit (saturation); {NO_LIMIT:g} or more = no limit",
                     start=NO_LIMIT)
        # Declared last so that the value references of the older variables stay as they were.
        self.declare_boolean(
            "wheel_reaction", "parameter", "Design model: wheel-motor reaction (true = the first "
            "arm receives -tau1, the physically complete actuation; false = tau1 acts on the "
            "wheels only, the paper's actuation); sets the input matrix B of every LQR design",
            start=False)
        self._controller = None
        self._controller_key = None

    # -- parameters ----------------------------------------------------------------------------
    def _parameter_key(self):
        names = PARAMETER_NAMES + tuple(f"Q{i}" for i in range(1, 7)) + (
            "R1", "R2", "schedule_min", "schedule_max", "tau1_max", "tau2_max")
        return (self.tracked_arm, self.schedule_points, bool(self.wheel_reaction)) + tuple(
            getattr(self, n) for n in names)

    def _build_controller(self):
        params = WAcrobotParameters(**{name: getattr(self, name) for name in PARAMETER_NAMES},
                                    wheel_reaction=bool(self.wheel_reaction))
        lo, hi, n = self.schedule_min, self.schedule_max, self.schedule_points
        if lo == 0.0 and hi == 0.0 and n > 1:
            lo = hi = None   # the tracked arm's default range
        limits = [math.inf if v >= NO_LIMIT else v for v in (self.tau1_max, self.tau2_max)]
        self._controller = TrackingController(
            params, self.tracked_arm, Q=[getattr(self, f"Q{i}") for i in range(1, 7)],
            R=[self.R1, self.R2], schedule_min=lo, schedule_max=hi, schedule_points=n,
            tau1_max=limits[0], tau2_max=limits[1])
        self._controller_key = self._parameter_key()

    # -- FMI -----------------------------------------------------------------------------------
    def initialize(self):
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
        outputs = self._controller.compute(
            (self.theta1, self.theta2, self.theta3, self.omega1, self.omega2, self.omega3),
            self.x_ref, self.v_ref, self.arm_ref, self.arm_rate_ref)
        if not all(map(math.isfinite, outputs)):
            # Finite but huge inputs (1e306) overflow the gain product: refuse, keep the outputs.
            raise NonFiniteCommand(
                "non-finite outputs " + ", ".join(f"{n} = {v}" for n, v in
                                                  zip(OUTPUT_NAMES, outputs)
                                                  if not math.isfinite(v))
                + " from the inputs " + ", ".join(f"{n} = {getattr(self, n)}"
                                                  for n in INPUT_NAMES))
        (self.tau1, self.tau2, self.theta2_ref, self.theta3_abs_ref, self.tau2_eq) = outputs

    def _set_fmu_state(self, state):
        super()._set_fmu_state(state)
        # A restored state may come from another instance: rebuild the gain table if the
        # parameters it carries differ from the ones the current table was designed for.
        if self._initialized and self._controller_key != self._parameter_key():
            self._build_controller()
