"""pythonfmu slave of the WAcrobot wheel tracking errors: x - x_ref and l1 omega1 - v_ref.

The closed-loop FMU (``wacrobot export-closed-loop``) outputs the tracking errors of
``result.csv``; a container can only forward part variables, and no other part sees both the
plant's wheel and the reference: this part computes the two wheel errors from the plant's
outputs ``x`` and ``omega1`` and the reference source's ``x_ref`` and ``v_ref``, with the
plant's wheel radius ``l1``. (The arms' errors come from the controller, with the references
it calculates.)

Timing: direct feedthrough. The outputs are functions of the current inputs and ``l1``, whenever
they are read (FMI 2.0's continuous outputs of a co-simulation slave); doStep changes nothing.
In a container that transfers values after each step the errors read at t_k are those of the
plant and reference values at t_k, as ``result.csv`` has them.
"""
from __future__ import annotations

from pythonfmu import DefaultExperiment

from fmu_src.runtime.base import WAcrobotSlaveBase
from fmu_src.runtime.provenance import record_import_error

try:  # a host without numpy gets a clear message at instantiation
    from plant import PARAMETERS
    from plant import __version__ as PLANT_VERSION
except ImportError as exc:
    record_import_error(__name__, exc)
    PLANT_VERSION = "unknown"
    PARAMETERS = ()   # never used: the instance refuses to start

INPUTS = (
    ("x", "m", "Measured wheel-centre position (plant output x)"),
    ("omega1", "rad/s", "Measured wheel angular velocity (plant output omega1)"),
    ("x_ref", "m", "Wheel-centre position reference"),
    ("v_ref", "m/s", "Wheel-centre velocity reference"),
)
OUTPUTS = (
    ("x_error", "m", "Tracking error of the wheel-centre position, x - x_ref"),
    ("v_error", "m/s", "Tracking error of the wheel-centre velocity, l1 omega1 - v_ref"),
)


def wheel_tracking_errors(x, omega1, x_ref, v_ref, l1):
    """(x_error, v_error) as ``result.csv`` defines them (``scenarios/results.py``)."""
    return x - x_ref, l1 * omega1 - v_ref


class WAcrobotWheelErrors(WAcrobotSlaveBase):
    """The wheel's tracking errors from the plant's outputs and the references."""

    description = ("WAcrobot wheel tracking errors: x_error = x - x_ref, v_error = l1 omega1 - "
                   "v_ref from the plant's outputs and the references (direct feedthrough)")
    version = PLANT_VERSION
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=12.0, step_size=1e-3)
    output_dependencies = {"x_error": ("x", "x_ref"), "v_error": ("omega1", "v_ref")}

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        for name, unit, desc in INPUTS:
            self.declare(name, "input", unit, desc)
        self._l1 = next(p for p in PARAMETERS if p.name == "l1") if PARAMETERS else None
        self.declare("l1", "parameter", "m", "Wheel radius of the plant (the wheel-centre "
                     "velocity is l1 omega1)", start=self._l1.default if self._l1 else 0.05)
        for name, unit, desc in OUTPUTS:
            self.declare(name, "output", unit, desc)

    def _update_outputs(self):
        self.x_error, self.v_error = wheel_tracking_errors(self.x, self.omega1, self.x_ref,
                                                           self.v_ref, self.l1)

    def set_real(self, vrs, values):
        # Direct feedthrough: the outputs follow every set (cheaper than on every read).
        super().set_real(vrs, values)
        self._update_outputs()

    def initialize(self):
        self._l1.check(self.l1, {})   # plant.ParameterSpec: finite and positive
        self._update_outputs()

    def initial_outputs(self):
        self._update_outputs()

    def step(self, current_time, step_size):
        return True
