"""pythonfmu slave of the WAcrobot reference source: the scenario's two LSPB trajectories.

It lets engines that only connect FMUs (libcosim from an SSP file, OMSimulator, Simulink) drive
the controller exactly as the fmpy master does, which evaluates the same trajectories itself.

Dynamic mode (``mode = 2``): the source also plays a plan of ``controller.planner`` -- the planned
state ``theta1_plan .. omega3_plan`` and the feed-forward torques ``tau1_ff tau2_ff`` -- from the
table :data:`PLAN_FILE` in the FMU's resources folder (``wacrobot export-ssp`` writes a copy of
this FMU with the scenario's table inside, so the plan travels with the SSP and an importer needs
nothing else). The table is CSV with a header line ``time,<the eight plan outputs>`` and rows at
increasing times; between rows it is interpolated linearly, before the first and after the last
row the end rows are held (the plan is at rest there). In mode 1 the plan outputs are 0.

Timing: the outputs hold r(t_start) from initialisation mode on, and after ``doStep(t, h)`` they
hold r(t + h), the value at the END of the step. An engine that transfers outputs after each step
(Jacobi, libcosim's fixed-step algorithm) therefore hands the controller r(t_k) for its step from
t_k, the same reference the fmpy master sets at t_k.
"""
from __future__ import annotations

import math
import os

from pythonfmu import DefaultExperiment

from fmu_src.runtime.base import WAcrobotSlaveBase
from fmu_src.runtime.provenance import record_import_error

try:  # a host without numpy/scipy/control gets a clear message at instantiation
    from controller.modes import DEFAULT_MODE, SWING_UP, mode_valued, reference_mode_description
    from controller.swingup import GAIN_COLUMNS, GAIN_UNITS
    from controller.trajectory import LSPB
    from plant import __version__ as PLANT_VERSION
except ImportError as exc:
    record_import_error(__name__, exc)
    PLANT_VERSION = "unknown"
    GAIN_COLUMNS = GAIN_UNITS = ()   # never used: the instance refuses to start

#: (prefix, unit of the position, what it is, default start, default end).
TRAJECTORIES = (
    ("wheel", "m", "wheel-centre position x", 0.0, 1.5),
    ("arm", "rad", "tracked arm angle (theta2 for tracked_arm = 1, absolute second-arm angle "
                   "theta3_abs for tracked_arm = 2)", 0.0, 0.0),
)
_RATE_UNITS = {"m": "m/s", "rad": "rad/s"}
#: Output names (the controller's reference inputs) per trajectory: (position, velocity).
OUTPUTS = {"wheel": ("x_ref", "v_ref"), "arm": ("arm_ref", "arm_rate_ref")}
#: Plan outputs of the dynamic mode (the controller's plan inputs), in table column order.
PLAN_OUTPUTS = (
    ("theta1_plan", "rad", "Planned wheel rotation angle (mode 2; 0 in mode 1)"),
    ("theta2_plan", "rad", "Planned first-arm angle from the vertical (mode 2; 0 in mode 1)"),
    ("theta3_plan", "rad", "Planned second-arm angle relative to the first arm (mode 2; 0 in "
                           "mode 1)"),
    ("omega1_plan", "rad/s", "Planned wheel angular velocity (mode 2; 0 in mode 1)"),
    ("omega2_plan", "rad/s", "Planned first-arm angular velocity (mode 2; 0 in mode 1)"),
    ("omega3_plan", "rad/s", "Planned second-arm angular velocity relative to the first arm "
                             "(mode 2; 0 in mode 1)"),
    ("tau1_ff", "N.m", "Feed-forward wheel torque of the plan (mode 2; 0 in mode 1)"),
    ("tau2_ff", "N.m", "Feed-forward elbow torque of the plan (mode 2; 0 in mode 1)"),
)
PLAN_NAMES = tuple(p[0] for p in PLAN_OUTPUTS)
#: Gain outputs of the swing-up mode (the controller's gain inputs), after the plan columns.
GAIN_OUTPUTS = tuple(
    (name, unit, f"Time-varying LQR gain from {name[3:]} to tau{name[1]} of the swing-up plan "
                 "(mode 3; 0 otherwise)") for name, unit in zip(GAIN_COLUMNS, GAIN_UNITS))
GAIN_NAMES = tuple(p[0] for p in GAIN_OUTPUTS)
#: The plan table the dynamic mode plays, relative to the FMU's resources folder.
PLAN_FILE = "plan.csv"


def read_plan_table(path, names=None):
    """(times, rows) of a plan table with columns ``time`` and ``names`` (default
    :data:`PLAN_NAMES`); ValueError naming the file and line if malformed."""
    with open(path, encoding="ascii") as f:
        lines = [line.strip() for line in f if line.strip()]
    if not lines:
        raise ValueError(f"plan table {path} is empty")
    header = [h.strip().strip('"') for h in lines[0].split(",")]
    expected = ["time", *(PLAN_NAMES if names is None else names)]
    if header != expected:
        raise ValueError(f"plan table {path}: header must be {','.join(expected)}, got "
                         f"{','.join(header)}")
    times, rows = [], []
    for number, line in enumerate(lines[1:], 2):
        try:
            values = [float(v) for v in line.split(",")]
        except ValueError:
            raise ValueError(f"plan table {path} line {number}: not numbers") from None
        if len(values) != len(expected) or not all(map(math.isfinite, values)):
            raise ValueError(f"plan table {path} line {number}: needs {len(expected)} finite "
                             "numbers")
        if times and not values[0] > times[-1]:
            raise ValueError(f"plan table {path} line {number}: times must increase")
        times.append(values[0])
        rows.append(values[1:])
    return times, rows


class WAcrobotReference(WAcrobotSlaveBase):
    """Reference source: LSPB trajectories of the wheel position and of the tracked arm."""

    description = ("WAcrobot reference source: linear segments with parabolic blends (LSPB) "
                   "for the wheel position and the tracked arm angle, and in mode 2 the planned "
                   "state and feed-forward torques from resources/plan.csv; outputs r(t_start) "
                   "at initialisation and r(t + h) after doStep(t, h)")
    version = PLANT_VERSION
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=12.0, step_size=1e-3)
    output_dependencies = {}

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        for prefix, unit, what, _start, _end in TRAJECTORIES:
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
        # Declared after every older variable so that their value references stay.
        for name, unit, desc in PLAN_OUTPUTS:
            self.declare(name, "output", unit, desc)
        self.declare_integer("mode", "parameter", reference_mode_description(PLAN_FILE),
                             start=DEFAULT_MODE.value)
        for name, unit, desc in GAIN_OUTPUTS:
            self.declare(name, "output", unit, desc)
        self._start_time = 0.0
        self._profiles = {}
        self._plan = None
        self._plan_names = PLAN_NAMES
        self._cursor = 0

    def _build(self):
        profiles = {}
        for prefix, *_ in TRAJECTORIES:
            names = [f"{prefix}_{k}" for k in ("start", "end", "t0", "duration", "blend")]
            try:
                profiles[prefix] = LSPB(*(getattr(self, n) for n in names))
            except ValueError as exc:
                raise ValueError(f"{prefix} trajectory ({', '.join(names)}): {exc}") from None
        self._profiles = profiles
        mode = mode_valued(self.mode)   # ValueError naming the valid modes
        if not mode.plays_plan:
            self._plan = None
        elif self._plan is None or self._plan_names != PLAN_NAMES + (
                GAIN_NAMES if mode is SWING_UP else ()):   # a resource of this FMU: read once
            path = os.path.join(self.resources or "", PLAN_FILE)
            if not os.path.isfile(path):
                raise ValueError(f"mode = {mode.value} needs the plan table {PLAN_FILE} in the "
                                 f"FMU's resources folder ({path}); wacrobot export-ssp writes it")
            self._plan_names = PLAN_NAMES + (GAIN_NAMES if mode is SWING_UP else ())
            self._plan = read_plan_table(path, self._plan_names)
            self._cursor = 0

    def _publish(self, t):
        for prefix, profile in self._profiles.items():
            position, velocity = OUTPUTS[prefix]
            p, v, _ = profile.evaluate(t)
            setattr(self, position, p)
            setattr(self, velocity, v)
        if self._plan is not None:
            for name, value in zip(self._plan_names, self._plan_row(t)):
                setattr(self, name, value)

    def _plan_row(self, t):
        times, rows = self._plan
        if t <= times[0]:
            return rows[0]
        if t >= times[-1]:
            return rows[-1]
        # The steps move forward: resume the search where the last one ended.
        k = self._cursor if times[self._cursor] <= t else 0
        while times[k + 1] <= t:
            k += 1
        self._cursor = k
        if times[k] == t:
            return rows[k]
        f = (t - times[k]) / (times[k + 1] - times[k])
        return [a + f * (b - a) for a, b in zip(rows[k], rows[k + 1])]

    def initial_outputs(self):
        self._build()
        self._publish(self._start_time)

    def initialize(self):
        self.initial_outputs()

    def step(self, current_time, step_size):
        self._publish(current_time + step_size)
        return True

    def _set_fmu_state(self, state):
        super()._set_fmu_state(state)
        # The profiles (and whether a plan plays) follow the restored parameters.
        if self._initialized:
            self._build()
