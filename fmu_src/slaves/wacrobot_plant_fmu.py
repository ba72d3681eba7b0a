"""pythonfmu slave of the WAcrobot plant: a thin adapter around plant/ (no physics here)."""
from __future__ import annotations

import math

from pythonfmu import DefaultExperiment

from fmu_src.runtime.base import WAcrobotSlaveBase
from fmu_src.runtime.provenance import record_import_error

try:  # a host without numpy gets a clear message at instantiation (see fmu_src.runtime.provenance)
    from plant import (
        DEFAULT_MAX_SUBSTEP,
        MAX_SUBSTEP_LIMIT,
        PARAMETERS,
        STATE_NAMES,
        STATE_UNITS,
        TooManySubsteps,
        WAcrobotModel,
        WAcrobotParameters,
        advance,
        check_max_substep,
    )
    from plant import __version__ as PLANT_VERSION
except ImportError as exc:
    record_import_error(__name__, exc)
    PLANT_VERSION = "unknown"
    STATE_NAMES = STATE_UNITS = ()   # never used: the instance refuses to start

_STATE_DESCRIPTIONS = (
    "Wheel rotation angle (continuous, not wrapped)",
    "First-arm angle from the vertical (continuous, not wrapped)",
    "Second-arm angle relative to the first arm (continuous, not wrapped)",
    "Wheel angular velocity",
    "First-arm angular velocity",
    "Second-arm angular velocity relative to the first arm",
)


class WAcrobotPlant(WAcrobotSlaveBase):
    """WAcrobot plant: torques in, joint angles, rates and energy out."""

    description = ("WAcrobot (wheeled Acrobot) plant: Euler-Lagrange dynamics, RK4 with "
                   "substeps <= max_substep, torques held over each communication step")
    version = PLANT_VERSION
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=5.0, step_size=1e-3)
    # Outputs are states: no direct feedthrough from tau1, tau2.
    output_dependencies = {}
    hidden_state = ("_x",)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.declare("tau1", "input", "N.m", "Wheel motor torque (held over the step)")
        self.declare("tau2", "input", "N.m",
                     "Elbow motor torque on the second arm (held over the step)")
        for name, unit, desc in zip(STATE_NAMES, STATE_UNITS, _STATE_DESCRIPTIONS):
            self.declare(name, "output", unit, desc)
        self.declare("theta3_abs", "output", "rad",
                     "Second-arm angle from the vertical, theta2 + theta3")
        self.declare("x", "output", "m", "Wheel-centre position, l1*theta1")
        self.declare("energy", "output", "J", "Total mechanical energy T + V (paper eq. 3 datum)")
        for p in PARAMETERS:
            self.declare(p.name, "parameter", p.unit, p.description, start=p.default)
        for name, unit, desc in zip(STATE_NAMES, STATE_UNITS, _STATE_DESCRIPTIONS):
            self.declare(f"{name}_start", "parameter", unit,
                         f"Initial value: {desc[0].lower()}{desc[1:]}")
        self.declare("max_substep", "parameter", "s",
                     f"Longest internal RK4 substep, 0 < max_substep <= {MAX_SUBSTEP_LIMIT:g} s",
                     start=DEFAULT_MAX_SUBSTEP)
        self.declare_boolean(
            "wheel_reaction", "parameter", "Wheel-motor reaction: true = the motor's stator is "
            "fixed to the first arm, which receives -tau1 (physically complete actuation); "
            "false = tau1 acts on the wheels only (the paper's actuation)", start=False)
        self._model = WAcrobotModel(WAcrobotParameters())
        self._x = (0.0,) * 6
        self._publish()

    def _parameters(self):
        return WAcrobotParameters.from_values(self)

    def initialize(self):
        params = self._parameters()
        check_max_substep(self.max_substep)
        self._model = WAcrobotModel(params)
        self._x = tuple(getattr(self, f"{n}_start") for n in STATE_NAMES)
        self._publish()

    def initial_outputs(self):
        # In initialisation mode the outputs already show the initial state, so an engine that
        # propagates initial values (libcosim) hands the controller the right measurement.
        self.initialize()

    def step(self, current_time, step_size):
        try:
            x = advance(self._model.derivatives, self._x, self.tau1, self.tau2, step_size,
                        self.max_substep)
        except TooManySubsteps as exc:
            # Refused before any work (doStep(t, 1e300) would otherwise plan ~1e303 substeps).
            self.log_error(f"step from t = {current_time} s refused: {exc}")
            return False
        except (ArithmeticError, ValueError):
            # math.cos(inf) raises ValueError, a singular solve ZeroDivisionError: both mean
            # the state ran away inside the step.
            x = (math.nan,)
        energy = self._model.energy(*x) if all(map(math.isfinite, x)) else math.nan
        if not math.isfinite(energy):
            # A finite but huge state (a held tau1 = 1e3 N.m) can still overflow the energy:
            # an OK step always has finite outputs.
            self.log_error(f"state or energy became non-finite during the step from t = "
                           f"{current_time} s (tau1 = {self.tau1} N.m, tau2 = {self.tau2} N.m); "
                           "step refused, last good state kept")
            return False
        self._x = x
        self._publish(energy)      # computed once: the check above needed it already
        return True

    # -- FMU state ---------------------------------------------------------------------------
    def _set_fmu_state(self, state):
        super()._set_fmu_state(state)
        # The parameters are part of the saved state; the model must follow them.
        if self._initialized:
            self._model = WAcrobotModel(self._parameters())
        self._publish()

    def _publish(self, energy=None):
        x = self._x
        self.theta1, self.theta2, self.theta3, self.omega1, self.omega2, self.omega3 = x
        self.theta3_abs = x[1] + x[2]
        self.x = self._model.params.l1 * x[0]
        self.energy = self._model.energy(*x) if energy is None else energy
