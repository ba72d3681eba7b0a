"""pythonfmu slave of the WAcrobot reference source: the scenario's two LSPB trajectories.

It lets engines that only connect FMUs (libcosim from an SSP file, OMSimulator, Simulink) drive
the controller exactly as the fmpy master does, which evaluates the same trajectories itself.

Timing: the outputs hold r(t_start) from initialisation mode on, and after ``doStep(t, h)`` they
hold r(t + h), the value at the END of the step. An engine that transfers outputs after each step
(Jacobi, libcosim's fixed-step algorithm) therefore hands the controller r(t_k) for its step from
t_k, the same reference the fmpy master sets at t_k.
"""
from __future__ import annotations

from pythonfmu import DefaultExperiment

from fmu_src.runtime.base import WAcrobotSlaveBase
from fmu_src.runtime.provenance import record_import_error

try:  # a host without numpy/scipy/control gets a clear message at instantiation
    from controller.trajectory import LSPB
    from plant import __version__ as PLANT_VERSION
except ImportError as exc:
    record_import_error(__name__, exc)
    PLANT_VERSION = "unknown"

#: (prefix, unit of the position, what it is, default start, default end).
TRAJECTORIES = (
    ("wheel", "m", "wheel-centre position x", 0.0, 1.5),
    ("arm", "rad", "tracked arm angle (theta2 for tracked_arm = 1, absolute second-arm angle "
                   "theta3_abs for tracked_arm = 2)", 0.0, 0.0),
)
_RATE_UNITS = {"m": "m/s", "rad": "rad/s"}
#: Output names (the controller's reference inputs) per trajectory: (position, velocity).
OUTPUTS = {"wheel": ("x_ref", "v_ref"), "arm": ("arm_ref", "arm_rate_ref")}


class WAcrobotReference(WAcrobotSlaveBase):
    """Reference source: LSPB trajectories of the wheel position and of the tracked arm."""

    description = ("WAcrobot reference source: linear segments with parabolic blends (LSPB) "
                   "for the wheel position and the tracked arm angle; outputs r(t_start) at "
                   "initialisation and r(t + h) after doStep(t, h)")
    version = PLANT_VERSION
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=12.0, step_size=1e-3)
    output_dependencies = {}

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        for prefix, unit, what, start, end in TRAJECTORIES:
            position, velocity = OUTPUTS[prefix]
            self.declare(position, "output", unit, f"Reference {what}")
            self.declare(velocity, "output", _RATE_UNITS[unit], f"Rate of the reference {what}")
        for prefix, unit, what, start, end in TRAJECTORIES:
            self.declare(f"{prefix}_start", "parameter", unit, f"LSPB of the {what}: start value",
                         start=start)
            self.declare(f"{prefix}_end", "parameter", unit, f"LSPB of the {what}: end value",
                         start=end)
            self.declare(f"{prefix}_t0", "parameter", "s",
                         f"LSPB of the {what}: time the move begins", start=0.0)
            self.declare(f"{prefix}_duration", "parameter", "s",
                         f"LSPB of the {what}: length of the move (> 0)", start=10.0)
            self.declare(f"{prefix}_blend", "parameter", "s",
                         f"LSPB of the {what}: length of each parabolic blend "
                         f"(0 < blend <= duration/2)", start=2.0)
        self._start_time = 0.0
        self._profiles = {}

    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self._start_time = float(start_time)

    def _build(self):
        profiles = {}
        for prefix, *_ in TRAJECTORIES:
            names = [f"{prefix}_{k}" for k in ("start", "end", "t0", "duration", "blend")]
            try:
                profiles[prefix] = LSPB(*(getattr(self, n) for n in names))
            except ValueError as exc:
                raise ValueError(f"{prefix} trajectory ({', '.join(names)}): {exc}") from None
        self._profiles = profiles

    def _publish(self, t):
        for prefix, profile in self._profiles.items():
            position, velocity = OUTPUTS[prefix]
            p, v, _ = profile.evaluate(t)
            setattr(self, position, p)
            setattr(self, velocity, v)

    def initial_outputs(self):
        self._build()
        self._publish(self._start_time)

    def initialize(self):
        self.initial_outputs()

    def step(self, current_time, step_size):
        self._publish(current_time + step_size)
        return True
