"""A generic fixed-step FMI 2.0 / FMI 3.0 co-simulation master on fmpy.

The master knows FMUs, variable names and connections, nothing about the WAcrobot. It learns
each FMU's FMI version from its model description: the differences (names, types, argument
lists, where the start time goes) are in one binding object per version
(:mod:`scenarios.engine.fmi_binding`), and FMUs of both versions can be mixed in one system. It

* extracts and reads each FMU once per process (:func:`load_fmu`, cached by file and mtime);
* instantiates every FMU with logging on and a logger that records each message with its
  instance, status and category (pythonfmu forwards log messages and fatal tracebacks only when
  logging is on);
* applies start values (parameters) by type and remembers them;
* initialises with the initial outputs propagated to the connected inputs: FMUs whose outputs do
  not depend directly on their inputs (ModelStructure) exit initialisation first, then every
  other FMU receives their outputs and the external inputs at t0 before it exits, and finally
  all connected inputs are set from the initialised outputs, so the first step sees no zeros;
* steps on an integer counter, t_k = t0 + k h (no accumulated drift), with the coupling scheme
  chosen explicitly:

  - ``"jacobi"``: every FMU receives the outputs read at the previous communication point, then
    all step (libcosim's fixed-step algorithm);
  - ``"gauss-seidel"``: FMUs step one after the other in the given order, each receiving the
    freshest outputs of those already stepped;

* checks every FMI status: the first discard/error/fatal stops the run with a
  :class:`FMIStatusError` naming the FMU, the call, the time and the FMU's own log messages; a
  non-finite output stops it with :class:`NonFiniteOutputError`;
* always terminates and frees the instances, except one that returned fatal: the FMI standard
  forbids any further call into it, so it is leaked (:func:`release_instance`, the one rule).

Structure. Building a :class:`Master` reads the FMUs and checks the wiring (:class:`_Wiring`:
a bad name is a :class:`WiringError` there, never a surprise in :meth:`Master.run`) and lays out
the value buffer (:class:`_Layout`). Each :meth:`Master.run` is a :class:`_Run` with its own
instances, buffer, rows and log, in phases: instantiate, initialise, step, shut down.

Rows. Row k holds, at t_k: the outputs of FMUs without direct feedthrough as read at t_k (before
their step), the outputs of FMUs with direct feedthrough as read after their step from t_k (a
sampled controller computes them from its inputs at t_k and holds them), and the inputs as set
for the step from t_k (the torque the plant actually receives). The last row, at t_N, repeats
the held inputs and feedthrough outputs of the last step.

Hot loop. Values travel through one flat numpy array whose slices are handed to the FMI
functions as C addresses. Connections and external inputs are copied as contiguous runs
(slice views, one per run of consecutive indices); the three FMI calls of a step go through
ctypes prototypes bound once per instance that take plain integer addresses (fmpy's own
bindings convert pointer objects on every call, about a third of a microsecond each); the
per-step record is one copy of the buffer into a block that becomes rows every ``chunk`` steps.
Per step and FMU the master thus adds about 2 us to the FMU's own work (see
``benchmarks/bench_native.py``: the native plumbing floor). Where a C compiler is available the
blocks of steps run in C instead (:mod:`scenarios.engine.step_loop`: the same calls and copies
in the same order, bit-identical rows, back in Python after each block and at the first status
other than fmi2OK), which removes that Python cost per step.
"""
from __future__ import annotations

import atexit
import ctypes
import math
import time as _time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from plant.errors import WAcrobotError, WAcrobotWarning

from ..input_files import missing_file_reason
from .driver import FmuDriver, release_instance
from .fmi_binding import FMI_CALL, binding_for
from .fmu_log import STATUS_LABELS as _STATUS
from .fmu_log import FmuLog, LogRecord

__all__ = ["FMUSpec", "Master", "MasterError", "WiringError", "FMIStatusError",
           "NonFiniteOutputError", "RunResult", "LogRecord", "StepLimitWarning", "load_fmu",
           "release_instance", "COUPLINGS"]

COUPLINGS = ("gauss-seidel", "jacobi")

#: The calls of a communication step: set the inputs, step, get the outputs (the numbers are
#: the ``call`` codes the C loop of :mod:`scenarios.engine.step_loop` reports).
SET_INPUTS, DO_STEP, GET_OUTPUTS = 1, 2, 3


def coupling_order(n_instances: int, jacobi: bool) -> list[tuple[int, int]]:
    """The calls of one communication step in order, as ``(instance index, call)``.

    Jacobi: every instance's inputs (all from the previous step's outputs), then every step,
    then every output. Gauss-Seidel: instance by instance, inputs, step, outputs, so an
    instance sees the outputs of the instances before it from this step. The one statement of
    the order: the hot loops (:meth:`_Run._python_loop`, ``step_loop.c``) are it written out,
    and a step the C loop stopped in is finished by walking it (:meth:`_Run._finish_step`).
    """
    calls = (SET_INPUTS, DO_STEP, GET_OUTPUTS)
    if jacobi:
        return [(i, call) for call in calls for i in range(n_instances)]
    return [(i, call) for i in range(n_instances) for call in calls]

_loaded: dict = {}
#: Instances kept between runs by ``Master.run(keep_instances=True)``, reset (fmi2Reset) and
#: ready for fmi2SetupExperiment: (extraction folder, instance name) -> [(FMU2Slave, FmuLog)],
#: the log being the one whose callbacks the instance was created with.
_idle: dict = {}
_MAX_IDLE = 2


def load_fmu(path):
    """Extract and read an FMU once per process; return ``(model_description, unzip_dir)``.

    The cache is keyed by the resolved path, size and modification time, so a rebuilt FMU is
    extracted again. Extracted folders are removed at interpreter exit; those of a process that
    was killed (a sweep worker ended for a hung run, SIGKILL) by the next extraction
    (:func:`scenarios.run_output.scratch_folder`: tempfile's stayed until the next reboot).
    """
    from fmpy import extract, read_model_description

    from ..run_output import scratch_folder

    path = Path(path).resolve()
    if missing_file_reason(path):
        raise FileNotFoundError(f"FMU {path}: {missing_file_reason(path)}")
    stat = path.stat()
    key = (str(path), stat.st_size, stat.st_mtime_ns)
    if key not in _loaded:
        md = read_model_description(str(path))
        if md.coSimulation is None:
            raise ValueError(f"{path.name} is not a co-simulation FMU")
        scratch = scratch_folder("fmu")
        unzip_dir = str(extract(str(path), unzipdir=scratch.__enter__()))
        atexit.register(scratch.__exit__, None, None, None)
        _loaded[key] = (md, unzip_dir)
    return _loaded[key]


@dataclass(frozen=True)
class FMUSpec:
    """One FMU instance of the system: instance name, FMU file and start values by name."""

    name: str
    path: str
    start_values: dict = field(default_factory=dict)


class StepLimitWarning(WAcrobotWarning):
    """The requested communication step exceeds the known stability limit of the coupling."""


class MasterError(WAcrobotError, RuntimeError):
    """A run stopped: which FMU, which call, at what time, and what the FMU said."""

    def __init__(self, instance, call, time, reason, messages=()):
        self.instance, self.call, self.time, self.reason = instance, call, time, reason
        self.messages = list(messages)
        when = "" if time is None else f" at t = {time:.6g} s"
        text = f"{instance}: {call}{when}: {reason}"
        if self.messages:
            text += "\n  FMU log:\n" + "\n".join("    " + m.message.replace("\n", "\n    ")
                                                  for m in self.messages)
        super().__init__(text)


class WiringError(MasterError, ValueError):
    """The system does not fit the FMUs (raised when the :class:`Master` is built)."""

    def __init__(self, instance, reason):
        super().__init__(instance, "wiring", None, reason)


class FMIStatusError(MasterError):
    """An FMI call returned discard, error or fatal."""

    def __init__(self, instance, call, time, status, messages=()):
        self.status = status
        label = _STATUS[status] if 0 <= status < len(_STATUS) else f"illegal status {status}"
        prefix = str(call)[:4] if str(call).startswith(("fmi2", "fmi3")) else "fmi2"
        super().__init__(instance, call, time, f"returned {prefix}{label.capitalize()}",
                         messages)

    @property
    def fatal(self) -> bool:
        return self.status >= 4


class NonFiniteOutputError(MasterError):
    """An FMU produced a NaN or infinite output."""


@dataclass
class RunResult:
    """What a run produced, including a failed one.

    Attributes
    ----------
    columns : list of str
        Column names of ``data`` (``time`` first).
    data : ndarray, shape (rows, len(columns))
        The rows produced (a failed run keeps the rows up to the failure).
    error : MasterError or None
    log : list of LogRecord
        Every message of every FMU, in order.
    start_values : dict
        Instance -> {variable: value} applied before initialisation.
    wall_time : float
        Seconds spent in initialisation and stepping (not loading).
    steps : int
        Communication steps completed.
    """

    columns: list
    data: np.ndarray
    error: MasterError | None
    log: list
    start_values: dict
    wall_time: float
    steps: int
    step_size: float
    coupling: str
    #: Seconds spent in the stepping loop alone (no instantiation or initialisation).
    step_wall_time: float = 0.0

    @property
    def ok(self) -> bool:
        return self.error is None

    def column(self, name) -> np.ndarray:
        return self.data[:, self.columns.index(name)]

    def raise_for_error(self):
        if self.error is not None:
            raise self.error


class _Model:
    """One FMU of the system as read from its model description (no instance yet)."""

    def __init__(self, spec: FMUSpec):
        self.spec = spec
        self.name = spec.name
        self.md, self.unzip_dir = load_fmu(spec.path)
        self.binding = binding_for(self.md)   # FMI 2.0 or 3.0: the only version seam
        self.variables = {v.name: v for v in self.md.modelVariables}
        # Direct feedthrough: some output depends on inputs (missing dependencies = all).
        self.feedthrough = any(u.dependencies is None or len(u.dependencies) > 0
                               for u in self.md.outputs)
        self.inputs: list = []    # Real input names, in buffer order (set by _Layout)
        self.outputs: list = []   # Real output names, in buffer order (set by _Layout)


class _Wiring:
    """The system's names resolved against the model descriptions, checked once.

    Every connection, external input, recorded variable and start value must name an existing
    variable of a known instance with the right causality and type; an input may be driven by
    one source only. A violation is a :class:`WiringError` naming the reference.
    """

    def __init__(self, models: dict, connections, external_inputs, record):
        self.models = models
        self.connections = [tuple(_split(x) for x in c) for c in connections]
        self.external_inputs = [_split(x) for x in external_inputs]
        self.record = [(col, _split(ref)) for col, ref in record]
        drivers: dict = {}
        for src, dst in self.connections:
            self._expect(src, "connection source", ("output",))
            self._expect(dst, "connection destination", ("input",))
            self._drive(drivers, dst, f"{src[0]}.{src[1]}")
        for dst in self.external_inputs:
            self._expect(dst, "external input", ("input",))
            self._drive(drivers, dst, "the caller (external input)")
        for col, key in self.record:
            self._expect(key, f"recorded column '{col}'", ("input", "output"))
        for model in models.values():
            for name in model.spec.start_values:
                v = self._variable(model.name, name, "start value")
                if v.causality not in ("parameter", "input") and v.initial not in ("exact",
                                                                                     "approx"):
                    raise WiringError(model.name, f"start value '{name}' ({v.causality}, "
                                                  "calculated) cannot be set")
                if v.type not in model.binding.START_TYPES:
                    raise WiringError(model.name, f"start value '{name}' has unsupported type "
                                                  f"{v.type}")

    def _variable(self, instance, name, role):
        model = self.models.get(instance)
        if model is None:
            raise WiringError(instance, f"{role} {instance}.{name}: unknown instance "
                                        f"(have {', '.join(self.models)})")
        v = model.variables.get(name)
        if v is None:
            raise WiringError(instance, f"{role} {instance}.{name}: "
                                        f"{Path(model.spec.path).name} has no variable '{name}'")
        return v

    def _expect(self, key, role, causalities):
        v = self._variable(key[0], key[1], role)
        if v.causality not in causalities or v.type != self.models[key[0]].binding.REAL:
            raise WiringError(key[0], f"{role} {key[0]}.{key[1]} is a {v.type} {v.causality}, "
                                      f"not a Real {' or '.join(causalities)}")

    @staticmethod
    def _drive(drivers, dst, source):
        if dst in drivers:
            raise WiringError(dst[0], f"input {dst[0]}.{dst[1]} is driven twice: by "
                                      f"{drivers[dst]} and by {source}")
        drivers[dst] = source


@dataclass(frozen=True)
class _Ports:
    """Where one instance's travelling values come from, as buffer indices (see _Layout)."""

    src_idx: np.ndarray      # connection sources ...
    dst_idx: np.ndarray      # ... and their destinations (this instance's inputs)
    src_owner: list          # the instance that owns each source
    ext_cols: np.ndarray     # external-input columns that drive this instance ...
    ext_idx: np.ndarray      # ... and the inputs they drive


class _Layout:
    """Where every travelling value lives in the one flat buffer, and what moves where.

    Each FMU's Real (FMI 3.0: Float64) inputs then outputs occupy one contiguous slice (handed
    to fmi2SetReal / fmi2GetReal or fmi3SetFloat64 / fmi3GetFloat64 as a pointer). Only the
    inputs the master drives or records and the outputs
    someone uses travel. Per instance: the connection copies (source index -> destination
    index), the external-input columns and their indices. Per row: the columns read before the
    step (outputs of FMUs without feedthrough) and after it (everything else).
    """

    def __init__(self, wiring: _Wiring):
        models = wiring.models
        driven = {d for _, d in wiring.connections} | set(wiring.external_inputs)
        used = {s for s, _ in wiring.connections} | {key for _, key in wiring.record}
        for m in models.values():
            m.inputs = [v.name for v in m.md.modelVariables
                        if v.causality == "input" and v.type == m.binding.REAL
                        and ((m.name, v.name) in driven or (m.name, v.name) in used)]
            m.outputs = [v.name for v in m.md.modelVariables
                         if v.causality == "output" and v.type == m.binding.REAL
                         and (m.name, v.name) in used]
        self.index: dict[tuple[str, str], int] = {}
        for m in models.values():
            for name in m.inputs + m.outputs:
                self.index[(m.name, name)] = len(self.index)
        self.size = len(self.index)
        # Inputs start from their declared (or given) start values.
        self.initial_values = np.zeros(self.size)
        for m in models.values():
            for name in m.inputs:
                start = m.spec.start_values.get(name, m.variables[name].start)
                self.initial_values[self.index[(m.name, name)]] = (
                    float(start) if start is not None else 0.0)
        self.ports = {name: self._ports(m, wiring) for name, m in models.items()}
        pre_cols: list[int] = []
        pre_idx: list[int] = []
        post_cols: list[int] = []
        post_idx: list[int] = []
        for j, (_, key) in enumerate(wiring.record, start=1):
            m = models[key[0]]
            cols, idx = (pre_cols, pre_idx) if key[1] in m.outputs and not m.feedthrough \
                else (post_cols, post_idx)
            cols.append(j)
            idx.append(self.index[key])
        self.pre_cols, self.pre_idx = np.array(pre_cols, int), np.array(pre_idx, int)
        self.post_cols, self.post_idx = np.array(post_cols, int), np.array(post_idx, int)

    def _ports(self, m, wiring) -> _Ports:
        src_idx, dst_idx, src_owner, ext_cols, ext_idx = [], [], [], [], []
        for (src, svar), (dst, dvar) in wiring.connections:
            if dst == m.name:
                src_idx.append(self.index[(src, svar)])
                dst_idx.append(self.index[(dst, dvar)])
                src_owner.append(src)
        for j, key in enumerate(wiring.external_inputs):
            if key[0] == m.name:
                ext_cols.append(j)
                ext_idx.append(self.index[key])
        return _Ports(src_idx=np.array(src_idx, int), dst_idx=np.array(dst_idx, int),
                      src_owner=src_owner, ext_cols=np.array(ext_cols, int),
                      ext_idx=np.array(ext_idx, int))


class _Instance(FmuDriver):
    """One FMU of one run: the engine's driver plus the views of the value buffer it uses."""

    def __init__(self, model: _Model, ports: _Ports, values, ext, index, log, idle=None):
        # A kept instance (reset after an earlier run) or a new one; `log` is where the
        # instance's logger callbacks record (for a kept one, its own log forwards here).
        if idle is not None:
            fmu, own_log = idle
            own_log.forward = log
        else:
            fmu, own_log = None, log
        super().__init__(model.name, model.binding, model.md, model.unzip_dir, own_log, fmu)
        self.model = model
        self.spec = model.spec
        self.variables = model.variables
        self.feedthrough = model.feedthrough
        self.inputs, self.outputs = model.inputs, model.outputs
        self.src_idx, self.dst_idx, self.src_owner = ports.src_idx, ports.dst_idx, ports.src_owner
        self.ext_cols, self.ext_idx = ports.ext_cols, ports.ext_idx
        self.n_in, self.n_out = len(self.inputs), len(self.outputs)
        # The C addresses of this instance's input and output slices of the buffer, and of
        # their value-reference arrays (kept alive here).
        self.in_view = values[0:0]
        self.out_view = values[0:0]
        if self.n_in:
            i0 = index[(self.name, self.inputs[0])]
            self.in_view = values[i0:i0 + self.n_in]
        if self.n_out:
            o0 = index[(self.name, self.outputs[0])]
            self.out_view = values[o0:o0 + self.n_out]
        # Summing a memoryview is the cheapest finiteness test on a few doubles (~0.15 us
        # against ~0.7 us for ndarray.sum).
        self.out_memory = memoryview(self.out_view)
        self.in_vr = (ctypes.c_uint32 * self.n_in)(
            *[self.variables[v].valueReference for v in self.inputs])
        self.out_vr = (ctypes.c_uint32 * self.n_out)(
            *[self.variables[v].valueReference for v in self.outputs])
        # The hot loop's arguments as ready ctypes objects (see fmi_binding.FMI_CALL).
        self.in_vr_arg = ctypes.c_void_p(ctypes.addressof(self.in_vr))
        self.n_in_arg = ctypes.c_size_t(self.n_in)
        self.in_arg = ctypes.c_void_p(self.in_view.ctypes.data)
        self.out_vr_arg = ctypes.c_void_p(ctypes.addressof(self.out_vr))
        self.n_out_arg = ctypes.c_size_t(self.n_out)
        self.out_arg = ctypes.c_void_p(self.out_view.ctypes.data)
        # Connections as (destination view, source view) pairs, one per contiguous run.
        self.connection_runs = [(values[d:d + n], values[s:s + n])
                                for d, s, n in _runs(self.dst_idx, self.src_idx)]
        # External inputs: this instance's columns of the table, and per contiguous run
        # (destination view, column block); row k of the block is the value at t_k.
        self.ext_block = np.ascontiguousarray(ext[:, self.ext_cols])
        self.ext_runs = [(values[d:d + n], self.ext_block[:, s:s + n])
                         for d, s, n in _runs(self.ext_idx, np.arange(self.ext_idx.size))]

    def bind(self, t_arg, h_arg):
        """Look the hot loop's FMI functions up once (after instantiation) and build their
        argument tuples (``t_arg``, ``h_arg``: the loop's c_double time and step, updated in
        place); the binding knows the version's argument lists."""
        dll, binding = self.fmu.dll, self.binding
        # The hot loop's C functions, by address (the C loop of step_loop calls the same).
        self.addresses = binding.hot_addresses(dll)
        self.f_set, self.f_get, self.f_step = (FMI_CALL(self.addresses[k])
                                               for k in ("set", "get", "step"))
        self.set_args = binding.values_args(self.c_arg, self.in_vr_arg, self.n_in_arg,
                                            self.in_arg)
        self.get_args = binding.values_args(self.c_arg, self.out_vr_arg, self.n_out_arg,
                                            self.out_arg)
        self.step_args = binding.step_args(self.c_arg, t_arg, h_arg)


def _runs(dst_idx, src_idx) -> list:
    """``(dst_start, src_start, length)`` of the maximal runs where both indices go up by one."""
    runs: list[list[int]] = []
    for d, s in zip(dst_idx.tolist(), src_idx.tolist()):
        if runs and d == runs[-1][0] + runs[-1][2] and s == runs[-1][1] + runs[-1][2]:
            runs[-1][2] += 1
        else:
            runs.append([d, s, 1])
    return [tuple(r) for r in runs]


class Master:
    """Fixed-step co-simulation of FMUs connected output -> input.

    The FMUs are read and the wiring is checked when the master is built; :meth:`run` can be
    called any number of times, each run with its own instances, buffer and log.

    Parameters
    ----------
    fmus : sequence of FMUSpec
        The instances; for Gauss-Seidel they step in this order.
    connections : sequence of (str, str)
        ``("source_instance.output", "destination_instance.input")`` pairs (Real variables).
    external_inputs : sequence of str
        ``"instance.input"`` names whose values the caller supplies at every communication point
        (see :meth:`run`).
    record : sequence of (str, str)
        ``(column name, "instance.variable")`` to record in the rows; ``time`` comes first.
    step_size, start_time, stop_time : float
    coupling : str
        ``"gauss-seidel"`` or ``"jacobi"``.
    stable_step_limit : float, optional
        Largest stable step the caller knows for this system and coupling; a larger
        ``step_size`` warns (:class:`StepLimitWarning`) and is noted in the log.

    Raises
    ------
    ValueError
        Bad coupling, step or time span.
    WiringError
        (a :class:`MasterError` and a ``ValueError``) an unknown instance or variable, a wrong
        causality or type, an input driven twice, a start value that cannot be set.
    FileNotFoundError
        An FMU file is missing.
    """

    def __init__(self, fmus, connections, external_inputs, record, step_size, stop_time,
                 start_time=0.0, coupling="gauss-seidel", stable_step_limit=None):
        if coupling not in COUPLINGS:
            raise ValueError(f"coupling {coupling!r} is not one of {', '.join(COUPLINGS)}")
        if not (step_size > 0.0 and math.isfinite(step_size)):
            raise ValueError(f"communication step {step_size} s must be positive and finite")
        n = (stop_time - start_time) / step_size
        if not n >= 1 or abs(n - round(n)) > 1e-6 * max(1.0, n):
            raise ValueError(f"step {step_size} s does not divide {start_time}..{stop_time} s "
                             "into whole steps")
        self.fmus = list(fmus)
        names = [f.name for f in self.fmus]
        if len(set(names)) != len(names):
            raise WiringError("master", f"instance names must be unique, got {names}")
        self.step_size = float(step_size)
        self.start_time = float(start_time)
        self.stop_time = float(stop_time)
        self.n_steps = int(round(n))
        self.coupling = coupling
        self.stable_step_limit = stable_step_limit
        self._models = {spec.name: _Model(spec) for spec in self.fmus}
        self._wiring = _Wiring(self._models, connections, external_inputs, record)
        self._layout = _Layout(self._wiring)
        self.connections = self._wiring.connections
        self.external_inputs = self._wiring.external_inputs
        self.record = self._wiring.record

    def run(self, external_values, progress=None, sink=None, chunk=1000,
            keep_instances=False) -> RunResult:
        """Initialise, step to ``stop_time`` and shut down; never raises for a failed run.

        Parameters
        ----------
        external_values : ndarray, shape (n_steps + 1, len(external_inputs))
            Value of every external input at each communication point t_k.
        progress : callable, optional
            ``progress(steps_done)`` called every ``chunk`` steps and after the last.
        sink : object, optional
            With ``write(rows)`` (ndarray) called with each new block of rows as the run goes,
            and once more with the remaining rows when the run ends or fails.
        chunk : int
            Steps per block of rows (default 1000): the rows reach ``sink`` and ``progress`` is
            called once per block.
        keep_instances : bool
            After a run that succeeded, keep the FMU instances (terminated and reset) for the
            next run of the same FMUs in this process, and start from kept ones if there are
            (a sweep's many runs); the results are those of fresh instances.

        Returns
        -------
        RunResult
            ``error`` is set when the run stopped early; ``data`` keeps the rows produced.

        Raises
        ------
        ValueError
            ``external_values`` has the wrong shape or ``chunk`` is not a positive integer
            (nothing was run).
        """
        if isinstance(chunk, bool) or not isinstance(chunk, (int, np.integer)) or chunk < 1:
            raise ValueError(f"chunk must be a positive whole number of steps, got {chunk!r}")
        chunk = int(chunk)
        external_values = np.asarray(external_values, dtype=float)
        expected = (self.n_steps + 1, len(self.external_inputs))
        if external_values.shape != expected:
            raise ValueError(f"external_values has shape {external_values.shape}, "
                             f"expected {expected}")
        return _Run(self, external_values, progress, sink, chunk, keep_instances).execute()


class _Run:
    """The state of one :meth:`Master.run`: instances, value buffer, rows, log and timings."""

    def __init__(self, master: Master, ext, progress, sink, chunk, keep=False):
        self.master = master
        self.layout = master._layout
        self.ext = ext
        self.progress, self.sink, self.chunk = progress, sink, chunk
        self.keep = keep
        self.log = FmuLog()    # see scenarios.engine.fmu_log for why not fmpy's logger proxy
        self.values = self.layout.initial_values.copy()
        columns = ["time"] + [col for col, _ in master.record]
        self.columns = columns
        self.rows = np.full((master.n_steps + 1, len(columns)), np.nan)
        self.instances: list = []
        # The hot loop's time and step, passed by every instance's step arguments.
        self.t_arg, self.h_arg = ctypes.c_double(), ctypes.c_double(master.step_size)
        self.rows_written = 0
        self.t_loop: float | None = None
        self.t_loop_end: float | None = None

    # -- the phases --------------------------------------------------------------------------
    def execute(self) -> RunResult:
        master = self.master
        if master.stable_step_limit is not None and master.step_size > master.stable_step_limit:
            msg = (f"communication step {master.step_size:g} s exceeds the known stable limit "
                   f"{master.stable_step_limit:g} s of {master.coupling} coupling: "
                   "expect divergence")
            warnings.warn(msg, StepLimitWarning, stacklevel=3)
            self.note("master", msg, "warning")
        error = None
        t_wall = _time.perf_counter()
        try:
            for name, model in master._models.items():
                idle = _idle.get((model.unzip_dir, name))
                self.instances.append(_Instance(model, self.layout.ports[name], self.values,
                                                self.ext, self.layout.index, self.log,
                                                idle.pop() if self.keep and idle else None))
            self.instantiate()
            self.initialize()
            done, error = self.step_all()
        except MasterError as exc:   # instantiation or initialisation: no row is complete
            done, error = 0, exc
        finally:
            self.shutdown(keep=self.keep and error is None)
        wall = _time.perf_counter() - t_wall
        n_rows = done + 1 if error is None else done
        data = self.rows[:n_rows]
        if self.sink is not None and n_rows > self.rows_written:
            self.sink.write(data[self.rows_written:])
        start_values = {inst.name: dict(inst.spec.start_values) for inst in self.instances}
        step_wall = (self.t_loop_end - self.t_loop
                     if self.t_loop is not None and self.t_loop_end is not None else 0.0)
        return RunResult(self.columns, data, error, list(self.log.records), start_values, wall,
                         done if error is None else max(n_rows - 1, 0), master.step_size,
                         master.coupling, step_wall)

    def instantiate(self):
        """Instantiate every FMU, set up the experiment, apply start values, enter init."""
        t0, stop = self.master.start_time, self.master.stop_time
        for inst in self.instances:
            since = len(self.log.records)
            try:
                inst.instantiate()      # a kept instance is instantiated (and reset) already
            except Exception as exc:
                raise MasterError(inst.name, inst.binding.INSTANTIATE, t0, str(exc),
                                  self.messages(inst.name, since)) from None
            inst.bind(self.t_arg, self.h_arg)
            start_values = inst.spec.start_values

            def check(call, status, inst=inst, since=since):
                self.check(inst, call, status, t0, since)

            inst.enter_initialization(t0, stop, start_values, check)
            if start_values:
                self.note(inst.name, "start values: " + ", ".join(
                    f"{k}={v!r}" for k, v in start_values.items()))

    def initialize(self):
        """Exit initialisation with the initial outputs propagated to the connected inputs."""
        t0, values = self.master.start_time, self.values
        ready: set[str] = set()
        order = ([i for i in self.instances if not i.feedthrough]
                 + [i for i in self.instances if i.feedthrough])
        for inst in order:
            since = len(self.log.records)
            self.gather_inputs(inst, values, 0, available=ready)
            self.set_inputs(inst, t0, since)
            self.check(inst, inst.binding.EXIT, inst.f_exit(inst.c), t0, since)
            self.get_outputs(inst, t0, since)
            ready.add(inst.name)
        for inst in self.instances:   # propagate initial outputs to every connected input
            since = len(self.log.records)
            self.gather_inputs(inst, values, 0)
            self.set_inputs(inst, t0, since)

    def step_all(self) -> tuple[int, MasterError | None]:
        """Step from t0 to t_N filling the rows (see module doc).

        Returns ``(steps, None)`` after all N steps, or ``(complete rows, error)`` when the run
        stopped (an FMI status, a non-finite output, or an error raised by ``progress``).
        The steps run in blocks of ``chunk`` (in C where :mod:`step_loop` can, else
        :meth:`_python_loop`); after each block the rows are filled, then the FMI 3.0
        terminate flags, ``progress`` and ``sink`` see it (:meth:`_block_done`).
        """
        master = self.master
        n, chunk = master.n_steps, self.chunk
        jacobi = master.coupling == "jacobi"
        history = np.empty((min(chunk, n) + 1, self.layout.size))
        history[0] = self.values
        run_block = self._c_loop(history, jacobi) or self._python_loop(history, jacobi)
        start = filled = 0   # rows[:filled] are final
        self.t_loop = _time.perf_counter()
        try:
            for start in range(0, n, chunk):
                stop = min(start + chunk, n)
                run_block(start, stop)
                self.fill_rows(history, start, stop)
                filled = stop
                history[0] = history[stop - start]
                self._block_done(stop)
            self._last_row(n)
            self.t_loop_end = _time.perf_counter()
        except _StepFailure as failure:
            self.t_loop_end = _time.perf_counter()
            # Rows 0..step-1 are complete; row `step` was not finished.
            if filled < failure.step:
                self.fill_rows(history, start, failure.step)
            return failure.step, failure.error
        return n, None

    def _python_loop(self, history, jacobi):
        """``block(start, stop)``: steps ``start..stop-1`` in Python, the buffer after step j
        into ``history[j - start + 1]``; raises :class:`_StepFailure` at the failing step.

        One loop body walks :func:`coupling_order`, with :meth:`gather_inputs`,
        :meth:`set_inputs`, the step and :meth:`get_outputs` written out in place (a method
        call per FMI call: +0.09 and -0.01 us on a ~1 us fmi2GetReal in two runs of
        benchmarks/bench_hot_loop.py, load 10 on 2 cores, i.e. within the noise; the one body
        against the two written-out ones it replaced: 13.2 / 9.0 against 7.6 / 12.2 us per
        Gauss-Seidel step of the native FMUs in alternating runs, also within the noise). This
        loop runs where the C loop of :mod:`step_loop` does not (no compiler, or disabled).
        """
        master = self.master
        h, t0 = master.step_size, master.start_time
        values, instances = self.values, self.instances
        records, check, non_finite = self.log.records, self.check, self.non_finite
        # What each instance's calls need, unpacked once (attribute lookups cost per step).
        # The argument tuples come from the instance's FMI binding (FMI 2.0 or 3.0).
        plan = [(inst, inst.connection_runs, inst.ext_runs, inst.f_set, inst.n_in, inst.set_args,
                 inst.f_step, inst.step_args, inst.f_get, inst.n_out, inst.get_args,
                 inst.out_memory) for inst in instances]
        t_arg = self.t_arg
        # The step's calls in the coupling's order, each with what it needs.
        steps = [(call, plan[i]) for i, call in coupling_order(len(instances), jacobi)]

        def block(start, stop):
            k = start
            try:
                for k in range(start, stop):
                    t = t0 + k * h
                    t_arg.value = t
                    since = len(records)
                    for call, (inst, conn, ext_runs, f_set, n_in, set_args, f_step, step_args,
                               f_get, n_out, get_args, out_memory) in steps:
                        if call == SET_INPUTS:
                            for dst, src in conn:
                                dst[...] = src
                            for dst, ext_block in ext_runs:
                                dst[...] = ext_block[k]
                            if n_in:
                                status = f_set(*set_args)
                                if status:
                                    check(inst, inst.binding.SET_REAL, status, t, since)
                        elif call == DO_STEP:
                            status = f_step(*step_args)
                            if status:
                                check(inst, inst.binding.DO_STEP, status, t, since)
                        elif n_out:
                            status = f_get(*get_args)
                            if status:
                                check(inst, inst.binding.GET_REAL, status, t + h, since)
                            total = sum(out_memory)
                            if total - total != 0.0:   # NaN or inf (or an overflowing sum)
                                non_finite(inst, t + h)
                    history[k - start + 1] = values
            except MasterError as exc:
                raise _StepFailure(k, exc) from None

        return block

    def _block_done(self, stop):
        """After the rows up to ``stop``: an FMI 3.0 FMU's request to terminate, then
        ``progress`` and ``sink`` (either may stop the run; the rows stay complete)."""
        master = self.master
        for inst in self.instances:
            if inst.binding.terminate_requested(inst.step_args):   # FMI 3.0 only
                raise _StepFailure(stop - 1, MasterError(
                    inst.name, inst.binding.DO_STEP, master.start_time + stop * master.step_size,
                    "the FMU asked to terminate the simulation (terminateSimulation); stopped "
                    "at the end of this block of steps", self.messages(inst.name, 0)))
        if self.progress is not None:
            try:
                self.progress(stop)
            except MasterError as exc:   # e.g. Ctrl-C: rows 0..stop-1 are complete
                raise _StepFailure(stop, exc) from None
        if self.sink is not None:
            self.sink.write(self.rows[self.rows_written:stop])
            self.rows_written = stop

    def _last_row(self, n):
        """Row N at t_N: the held inputs and feedthrough outputs of the last step, with the
        external inputs (references) at t_N; nothing is stepped."""
        layout, row = self.layout, self.rows[n]
        row[0] = self.master.start_time + n * self.master.step_size
        for inst in self.instances:
            for dst, ext_block in inst.ext_runs:
                dst[...] = ext_block[n]
        row[layout.pre_cols] = self.values[layout.pre_idx]
        row[layout.post_cols] = self.values[layout.post_idx]

    def _c_loop(self, history, jacobi):
        """``block(start, stop)`` stepping in C (:mod:`scenarios.engine.step_loop`), or None
        where the Python loop runs (no compiler, disabled, or an instance it cannot drive)."""
        from . import step_loop

        if not step_loop.available():
            return None
        lib = step_loop.load_library()
        instances, values, log = self.instances, self.values, self.log
        base, size = values.ctypes.data, values.itemsize

        def offset(view, origin=base):
            return (view.ctypes.data - origin) // size if view.size else 0

        units = (step_loop.Unit * len(instances))()
        keep: list = [units]
        for unit, inst in zip(units, instances):
            conn = np.array([(offset(d), offset(s_), d.size) for d, s_ in inst.connection_runs],
                            dtype=np.int_).reshape(-1, 3)
            ext_origin = inst.ext_block.ctypes.data
            ext = np.array([(offset(d), offset(b[0], ext_origin) if b.size else 0, d.size)
                            for d, b in inst.ext_runs], dtype=np.int_).reshape(-1, 3)
            keep += [conn, ext]
            unit.component = inst.c
            unit.set_real = inst.addresses["set"]
            unit.do_step = inst.addresses["step"]
            unit.get_real = inst.addresses["get"]
            unit.in_vr, unit.n_in = ctypes.addressof(inst.in_vr), inst.n_in
            unit.in_offset = offset(inst.in_view)
            unit.out_vr, unit.n_out = ctypes.addressof(inst.out_vr), inst.n_out
            unit.out_offset = offset(inst.out_view)
            unit.connections, unit.n_connections = conn.ctypes.data, len(conn)
            unit.externals, unit.n_externals = ext.ctypes.data, len(ext)
            unit.ext_block = ext_origin
            unit.ext_columns = inst.ext_block.shape[1]
            unit.fmi_version = int(inst.binding.version[0])   # which signatures to call
        where = (ctypes.c_long * 5)()
        count = ctypes.c_long(0)
        log.counter = count
        master = self.master
        t0, h, row = master.start_time, master.step_size, history.strides[0]
        loop = lib.wacrobot_step_loop
        n_units, n_values = len(instances), values.size

        def block(start, stop):
            k = start
            while k < stop:
                count.value = len(log.records)
                if not loop(units, n_units, int(jacobi), base, n_values,
                            history.ctypes.data + (k - start) * row, t0, h, k, stop,
                            ctypes.byref(count), where):
                    return
                k = self._finish_step(int(where[0]), where, start, history, jacobi) + 1

        block.keep_alive = keep  # type: ignore[attr-defined]  # what the C side points into
        return block

    def _finish_step(self, k, where, start, history, jacobi) -> int:
        """After the C loop stopped inside step ``k``: report what it met as the Python loop
        does (raises for discard, error, fatal or a non-finite output), and after a warning do
        the rest of step ``k`` here. Returns ``k``."""
        master, values = self.master, self.values
        t = master.start_time + k * master.step_size
        t_after = t + master.step_size
        unit, call, status, since = int(where[1]), int(where[2]), int(where[3]), int(where[4])
        inst = self.instances[unit]
        names = {1: inst.binding.SET_REAL, 2: inst.binding.DO_STEP, 3: inst.binding.GET_REAL}
        try:
            if call == 5:   # an FMI 3.0 step asked to terminate (terminateSimulation)
                raise MasterError(inst.name, inst.binding.DO_STEP, t,
                                  "the FMU asked to terminate the simulation "
                                  "(terminateSimulation)", self.messages(inst.name, since))
            if call == 4:
                self.non_finite(inst, t_after)
            else:
                self.check(inst, names[call], status, t_after if call == 3 else t, since)
                if call == 3 and not all(math.isfinite(v) for v in inst.out_memory):
                    self.non_finite(inst, t_after)
            # The rest of the step, in the coupling's order.
            ops = coupling_order(len(self.instances), jacobi)
            for i, op in ops[ops.index((unit, min(call, 3))) + 1:]:
                other = self.instances[i]
                if op == SET_INPUTS:
                    self.gather_inputs(other, values, k)
                    self.set_inputs(other, t, since)
                elif op == DO_STEP:
                    self.t_arg.value = t
                    status = other.f_step(*other.step_args)
                    if status:
                        self.check(other, other.binding.DO_STEP, status, t, since)
                else:
                    self.get_outputs(other, t_after, since)
        except MasterError as exc:
            raise _StepFailure(k, exc) from None
        history[k - start + 1] = values
        return k

    def fill_rows(self, history, start, stop):
        """Rows ``start..stop-1`` from the buffer copies of their block (see :meth:`step_all`)."""
        layout, h, t0 = self.layout, self.master.step_size, self.master.start_time
        m = stop - start
        block = self.rows[start:stop]
        block[:, 0] = t0 + np.arange(start, stop) * h   # the same t_k = t0 + k h as the loop
        block[:, layout.pre_cols] = history[:m][:, layout.pre_idx]
        block[:, layout.post_cols] = history[1:m + 1][:, layout.post_idx]

    def shutdown(self, keep=False):
        """Terminate and free every instance (see :func:`release_instance` for the rule).

        With ``keep`` (a run that succeeded, ``Master.run(keep_instances=True)``) an instance
        whose fmi2Terminate and fmi2Reset return ok or warning is kept for the next run of the
        same FMU in this process instead (:data:`_idle`), as FMPy's parameter-variation example
        does: no library load, no fmi2Instantiate per run.
        """
        for inst in self.instances:
            if not inst.instantiated:
                continue
            if keep and not inst.fatal and _park(inst):
                continue
            release_instance(inst, lambda call, status, name=inst.name: self.note(
                name, f"{call} returned {_STATUS[min(status, 5)]}", "error"))

    # -- FMI calls with status checks --------------------------------------------------------
    def messages(self, instance, since):
        return self.log.for_instance(instance, since)

    def note(self, instance, message, status="ok"):
        self.log.records.append(LogRecord(instance, status, "master", message))

    def check(self, inst, call, status, t, since=None):
        if status > 1 or status < 0:
            if status >= 4:
                inst.fatal = True
            raise FMIStatusError(inst.name, call, t, status,
                                 self.messages(inst.name, since if since is not None else 0))
        if status == 1:
            self.note(inst.name, f"{call} at t = {t:.6g} s returned "
                                 f"{inst.binding.status_name(1)}", "warning")

    @staticmethod
    def gather_inputs(inst, values, k, available=None):
        if available is None:
            for dst, src in inst.connection_runs:
                dst[...] = src
        else:
            # Initialisation: only from sources that have already exited initialisation.
            for s, d, owner in zip(inst.src_idx, inst.dst_idx, inst.src_owner):
                if owner in available:
                    values[d] = values[s]
        for dst, block in inst.ext_runs:
            dst[...] = block[k]

    def set_inputs(self, inst, t, since=None):
        if inst.n_in:
            status = inst.f_set(*inst.set_args)
            if status:
                self.check(inst, inst.binding.SET_REAL, status, t, since)

    def get_outputs(self, inst, t, since=None):
        if inst.n_out:
            status = inst.f_get(*inst.get_args)
            if status:
                self.check(inst, inst.binding.GET_REAL, status, t, since)
            total = sum(inst.out_memory)
            if total - total != 0.0:   # NaN or inf somewhere (or a sum that overflowed)
                self.non_finite(inst, t)

    def non_finite(self, inst, t):
        """Raise :class:`NonFiniteOutputError` if an output of ``inst`` is NaN or infinite."""
        bad = [f"{name} = {val}" for name, val in zip(inst.outputs, inst.out_view)
               if not math.isfinite(val)]
        if bad:
            raise NonFiniteOutputError(inst.name, inst.binding.GET_REAL, t,
                                       "non-finite output: " + ", ".join(bad),
                                       self.messages(inst.name, 0))


class _StepFailure(WAcrobotError):
    """Inside :meth:`_Run.step_all`: ``error`` stopped the run when ``step`` rows were complete
    (a typed pair, so that no attribute is added to the project's error)."""

    def __init__(self, step: int, error: MasterError):
        super().__init__(step, error)
        self.step, self.error = step, error


def _park(inst) -> bool:
    """Terminate and reset ``inst`` and keep it in :data:`_idle`; False (nothing kept, the
    caller releases it) if a call fails or enough instances of it are kept already."""
    key = (inst.model.unzip_dir, inst.name)
    idle = _idle.setdefault(key, [])
    if len(idle) >= _MAX_IDLE:
        return False
    status = inst.f_term(inst.c)
    if status > 1:      # release_instance reports it and frees, without a second terminate
        inst.f_term = lambda c, status=status: status
        return False
    reset = getattr(inst.fmu.dll, inst.binding.RESET)
    reset.restype = ctypes.c_int
    if reset(ctypes.c_void_p(inst.c)) > 1:
        inst.f_term = lambda c: 0    # terminated already; release_instance only frees it
        return False
    inst.instantiated = False
    if not _idle_cleanup:
        _idle_cleanup.append(atexit.register(_free_idle))
    idle.append((inst.fmu, inst.log))
    inst.log.forward = None
    return True


_idle_cleanup: list = []


def _free_idle():
    """At exit: free the kept instances (reset, so terminate is not needed) and their libraries,
    before the extraction folders are removed."""
    for idle in _idle.values():
        while idle:
            fmu, _ = idle.pop()
            try:
                fmu.freeInstance()
                fmu.freeLibrary()
            except Exception:   # pragma: no cover - exit path, nothing to report to
                pass


def _split(ref):
    if isinstance(ref, tuple):
        return ref
    inst, sep, var = str(ref).partition(".")
    if not sep or not inst or not var:
        raise ValueError(f"'{ref}' is not 'instance.variable'")
    return inst, var
