"""A generic fixed-step FMI 2.0 co-simulation master on fmpy.

The master knows FMUs, variable names and connections, nothing about the WAcrobot. It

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
* always terminates and frees the instances (terminate is skipped for an instance that returned
  fatal: the FMI standard forbids further calls into it).

Rows. Row k holds, at t_k: the outputs of FMUs without direct feedthrough as read at t_k (before
their step), the outputs of FMUs with direct feedthrough as read after their step from t_k (a
sampled controller computes them from its inputs at t_k and holds them), and the inputs as set
for the step from t_k (the torque the plant actually receives). The last row, at t_N, repeats
the held inputs and feedthrough outputs of the last step.

Hot loop. Values travel through one flat numpy array whose slices are handed to the FMI
functions as C pointers; connections are fancy-index copies; the ctypes functions are called
directly with status checks, so the master adds only a few microseconds per step to the FMUs.
"""
from __future__ import annotations

import atexit
import ctypes
import math
import shutil
import time as _time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .fmu_log import STATUS_LABELS as _STATUS
from .fmu_log import FmuLog, LogRecord

__all__ = ["FMUSpec", "Master", "MasterError", "FMIStatusError", "NonFiniteOutputError",
           "RunResult", "LogRecord", "StepLimitWarning", "load_fmu", "COUPLINGS"]

COUPLINGS = ("gauss-seidel", "jacobi")

_loaded: dict = {}


def load_fmu(path):
    """Extract and read an FMU once per process; return ``(model_description, unzip_dir)``.

    The cache is keyed by the resolved path, size and modification time, so a rebuilt FMU is
    extracted again. Extracted folders are removed at interpreter exit.
    """
    from fmpy import extract, read_model_description

    path = Path(path).resolve()
    if not path.is_file():
        raise FileNotFoundError(f"FMU not found: {path}")
    stat = path.stat()
    key = (str(path), stat.st_size, stat.st_mtime_ns)
    if key not in _loaded:
        md = read_model_description(str(path))
        if md.coSimulation is None:
            raise ValueError(f"{path.name} is not a co-simulation FMU")
        unzip_dir = extract(str(path))
        atexit.register(shutil.rmtree, unzip_dir, True)
        _loaded[key] = (md, unzip_dir)
    return _loaded[key]


@dataclass(frozen=True)
class FMUSpec:
    """One FMU instance of the system: instance name, FMU file and start values by name."""

    name: str
    path: str
    start_values: dict = field(default_factory=dict)


class StepLimitWarning(UserWarning):
    """The requested communication step exceeds the known stability limit of the coupling."""


class MasterError(RuntimeError):
    """A run stopped: which FMU, which call, at what time, and what the FMU said."""

    def __init__(self, instance, call, time, reason, messages=()):
        self.instance, self.call, self.time, self.reason = instance, call, time, reason
        self.messages = list(messages)
        text = f"{instance}: {call} at t = {time:.6g} s: {reason}"
        if self.messages:
            text += "\n  FMU log:\n" + "\n".join("    " + m.message.replace("\n", "\n    ")
                                                  for m in self.messages)
        super().__init__(text)


class FMIStatusError(MasterError):
    """An FMI call returned discard, error or fatal."""

    def __init__(self, instance, call, time, status, messages=()):
        self.status = status
        label = _STATUS[status] if 0 <= status < len(_STATUS) else f"illegal status {status}"
        super().__init__(instance, call, time, f"returned fmi2{label.capitalize()}", messages)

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


class _Instance:
    """One instantiated FMU with its value references and buffers."""

    def __init__(self, spec: FMUSpec, logger_callbacks):
        from fmpy.fmi2 import FMU2Slave

        self.spec = spec
        self.name = spec.name
        self.md, unzip_dir = load_fmu(spec.path)
        self.variables = {v.name: v for v in self.md.modelVariables}
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=unzip_dir,
                             modelIdentifier=self.md.coSimulation.modelIdentifier,
                             instanceName=spec.name)
        self.callbacks = logger_callbacks
        self.instantiated = False
        self.fatal = False
        # Direct feedthrough: some output depends on inputs (missing dependencies = all).
        self.feedthrough = any(u.dependencies is None or len(u.dependencies) > 0
                               for u in self.md.outputs)
        self.inputs: list = []    # Real input names, in buffer order
        self.outputs: list = []   # Real output names, in buffer order

    def variable(self, name):
        try:
            return self.variables[name]
        except KeyError:
            raise KeyError(f"{self.name} ({Path(self.spec.path).name}) has no variable "
                           f"'{name}'") from None


class Master:
    """Fixed-step co-simulation of FMUs connected output -> input.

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
            raise ValueError(f"instance names must be unique, got {names}")
        self.connections = [tuple(_split(x) for x in c) for c in connections]
        self.external_inputs = [_split(x) for x in external_inputs]
        self.record = [(col, _split(ref)) for col, ref in record]
        self.step_size = float(step_size)
        self.start_time = float(start_time)
        self.stop_time = float(stop_time)
        self.n_steps = int(round(n))
        self.coupling = coupling
        self.stable_step_limit = stable_step_limit
        self.log: list = []

    # -- logging ---------------------------------------------------------------------------------
    def _make_callbacks(self):
        # One FmuLog per run; its records are this master's log (see scenarios.engine.fmu_log for why
        # fmpy's native logger proxy is not used).
        fmu_log = FmuLog()
        fmu_log.records = self.log
        return fmu_log.callbacks

    def _messages(self, instance, since):
        return [r for r in self.log[since:] if r.instance == instance]

    def _note(self, instance, message, status="ok"):
        self.log.append(LogRecord(instance, status, "master", message))

    # -- the run ---------------------------------------------------------------------------------
    def run(self, external_values, progress=None, sink=None, chunk=1000) -> RunResult:
        """Initialise, step to ``stop_time`` and shut down; never raises for a failed run.

        Parameters
        ----------
        external_values : ndarray, shape (n_steps + 1, len(external_inputs))
            Value of every external input at each communication point t_k.
        progress : callable, optional
            ``progress(steps_done)`` called every ``chunk`` steps.
        sink : object, optional
            With ``write(rows)`` (ndarray) called with each new block of rows as the run goes,
            and once more with the remaining rows when the run ends or fails.

        Returns
        -------
        RunResult
            ``error`` is set when the run stopped early; ``data`` keeps the rows produced.
        """
        external_values = np.asarray(external_values, dtype=float)
        expected = (self.n_steps + 1, len(self.external_inputs))
        if external_values.shape != expected:
            raise ValueError(f"external_values has shape {external_values.shape}, "
                             f"expected {expected}")
        if self.stable_step_limit is not None and self.step_size > self.stable_step_limit:
            msg = (f"communication step {self.step_size:g} s exceeds the known stable limit "
                   f"{self.stable_step_limit:g} s of {self.coupling} coupling: expect divergence")
            warnings.warn(msg, StepLimitWarning, stacklevel=2)
            self._note("master", msg, "warning")

        columns = ["time"] + [col for col, _ in self.record]
        rows = np.full((self.n_steps + 1, len(columns)), np.nan)
        instances: list = []
        error = None
        done = 0
        written = 0
        t_wall = _time.perf_counter()
        self._t_loop = self._t_loop_end = None
        try:
            callbacks = self._make_callbacks()
            for spec in self.fmus:
                instances.append(_Instance(spec, callbacks))
            done = self._simulate(instances, external_values, rows, progress, sink, chunk)
        except MasterError as exc:
            error = exc
            done = getattr(exc, "rows_done", done)
        finally:
            self._shutdown(instances)
        wall = _time.perf_counter() - t_wall
        n_rows = done + 1 if error is None else getattr(error, "rows_done", 0)
        data = rows[:n_rows]
        if sink is not None:
            written = getattr(self, "_rows_written", 0)
            if n_rows > written:
                sink.write(data[written:])
        start_values = {inst.name: dict(inst.spec.start_values) for inst in instances}
        step_wall = (self._t_loop_end - self._t_loop
                     if self._t_loop is not None and self._t_loop_end is not None else 0.0)
        return RunResult(columns, data, error, list(self.log), start_values, wall,
                         done if error is None else max(n_rows - 1, 0), self.step_size,
                         self.coupling, step_wall)

    def _simulate(self, instances, ext, rows, progress, sink, chunk):
        by_name = {inst.name: inst for inst in instances}
        h, t0, n = self.step_size, self.start_time, self.n_steps
        self._rows_written = 0

        def resolve(inst_name, var_name):
            if inst_name not in by_name:
                raise ValueError(f"unknown instance '{inst_name}' (have {', '.join(by_name)})")
            inst = by_name[inst_name]
            return inst, inst.variable(var_name)

        # -- buffers: every FMU's Real inputs then outputs, in one flat array --------------------
        for (src, svar), (dst, dvar) in self.connections:
            s_inst, s_v = resolve(src, svar)
            d_inst, d_v = resolve(dst, dvar)
            if s_v.causality != "output":
                raise ValueError(f"connection source {src}.{svar} is not an output")
            if d_v.causality != "input":
                raise ValueError(f"connection destination {dst}.{dvar} is not an input")
        # Only the inputs the master drives and the outputs someone uses travel each step.
        driven = {d for _, d in self.connections} | set(self.external_inputs)
        used = {s for s, _ in self.connections} | {key for _, key in self.record}
        for inst in instances:
            inst.inputs = [v.name for v in inst.md.modelVariables
                           if v.causality == "input" and v.type == "Real"
                           and ((inst.name, v.name) in driven or (inst.name, v.name) in used)]
            inst.outputs = [v.name for v in inst.md.modelVariables
                            if v.causality == "output" and v.type == "Real"
                            and (inst.name, v.name) in used]
        offset = 0
        index = {}
        for inst in instances:
            for name in inst.inputs + inst.outputs:
                index[(inst.name, name)] = offset
                offset += 1
        values = np.zeros(offset)
        for inst in instances:   # inputs start from their declared (or given) start values
            for name in inst.inputs:
                v = inst.variables[name]
                start = inst.spec.start_values.get(name, v.start)
                values[index[(inst.name, name)]] = float(start) if start is not None else 0.0
        c_double_p = ctypes.POINTER(ctypes.c_double)
        for inst in instances:
            i0 = index[(inst.name, inst.inputs[0])] if inst.inputs else None
            o0 = index[(inst.name, inst.outputs[0])] if inst.outputs else None
            inst.in_view = values[i0:i0 + len(inst.inputs)] if inst.inputs else None
            inst.out_view = values[o0:o0 + len(inst.outputs)] if inst.outputs else None
            inst.in_ptr = inst.in_view.ctypes.data_as(c_double_p) if inst.inputs else None
            inst.out_ptr = inst.out_view.ctypes.data_as(c_double_p) if inst.outputs else None
            inst.in_vr = (ctypes.c_uint * len(inst.inputs))(
                *[inst.variables[v].valueReference for v in inst.inputs])
            inst.out_vr = (ctypes.c_uint * len(inst.outputs))(
                *[inst.variables[v].valueReference for v in inst.outputs])
            inst.n_in, inst.n_out = len(inst.inputs), len(inst.outputs)
            src_idx, dst_idx, ext_cols, ext_idx = [], [], [], []
            inst.src_owner = []
            for (src, svar), (dst, dvar) in self.connections:
                if dst == inst.name:
                    src_idx.append(index[(src, svar)])
                    dst_idx.append(index[(dst, dvar)])
                    inst.src_owner.append(src)
            for j, (dst, dvar) in enumerate(self.external_inputs):
                if dst == inst.name:
                    resolve(dst, dvar)
                    if (dst, dvar) not in index:
                        raise ValueError(f"external input {dst}.{dvar} is not a Real input")
                    ext_cols.append(j)
                    ext_idx.append(index[(dst, dvar)])
            inst.src_idx, inst.dst_idx = np.array(src_idx, int), np.array(dst_idx, int)
            inst.ext_cols, inst.ext_idx = np.array(ext_cols, int), np.array(ext_idx, int)
        for _, (iname, vname) in self.record:
            resolve(iname, vname)
            if (iname, vname) not in index:
                raise ValueError(f"recorded {iname}.{vname} is not a Real input or output")
        # Pre-step columns: outputs of FMUs without feedthrough; post-step: everything else.
        pre_cols, pre_idx, post_cols, post_idx = [], [], [], []
        for j, (_, key) in enumerate(self.record, start=1):
            inst = by_name[key[0]]
            if key[1] in inst.outputs and not inst.feedthrough:
                pre_cols.append(j), pre_idx.append(index[key])
            else:
                post_cols.append(j), post_idx.append(index[key])
        pre_cols, pre_idx = np.array(pre_cols, int), np.array(pre_idx, int)
        post_cols, post_idx = np.array(post_cols, int), np.array(post_idx, int)

        # -- instantiate, start values, initialisation ------------------------------------------
        t = t0
        for inst in instances:
            since = len(self.log)
            try:
                inst.fmu.instantiate(callbacks=inst.callbacks, loggingOn=True)
            except Exception as exc:
                raise MasterError(inst.name, "fmi2Instantiate", t, str(exc),
                                  self._messages(inst.name, since)) from None
            inst.instantiated = True
            self._bind(inst)
            self._check(inst, "fmi2SetupExperiment",
                        inst.f_setup(inst.c, 0, 0.0, t0, 1, self.stop_time), t, since)
            for name, value in inst.spec.start_values.items():
                self._set_start(inst, name, value, t)
            if inst.spec.start_values:
                self._note(inst.name, "start values: " + ", ".join(
                    f"{k}={v!r}" for k, v in inst.spec.start_values.items()))
            self._check(inst, "fmi2EnterInitializationMode", inst.f_enter(inst.c), t, since)

        ready = set()
        order = [i for i in instances if not i.feedthrough] + [i for i in instances if i.feedthrough]
        for inst in order:
            since = len(self.log)
            self._gather_inputs(inst, values, ext, 0, available=ready)
            self._set_inputs(inst, t, since)
            self._check(inst, "fmi2ExitInitializationMode", inst.f_exit(inst.c), t, since)
            self._get_outputs(inst, t, since)
            ready.add(inst.name)
        for inst in instances:   # propagate initial outputs to every connected input
            since = len(self.log)
            self._gather_inputs(inst, values, ext, 0)
            self._set_inputs(inst, t, since)

        # -- stepping ---------------------------------------------------------------------------
        jacobi = self.coupling == "jacobi"
        k = 0
        self._t_loop = _time.perf_counter()
        try:
            for k in range(n):
                t = t0 + k * h
                row = rows[k]
                row[0] = t
                row[pre_cols] = values[pre_idx]
                if jacobi:
                    for inst in instances:
                        self._gather_inputs(inst, values, ext, k)
                        self._set_inputs(inst, t)
                    for inst in instances:
                        self._do_step(inst, t, h)
                    for inst in instances:
                        self._get_outputs(inst, t + h)
                else:
                    for inst in instances:
                        self._gather_inputs(inst, values, ext, k)
                        self._set_inputs(inst, t)
                        self._do_step(inst, t, h)
                        self._get_outputs(inst, t + h)
                row[post_cols] = values[post_idx]
                if (k + 1) % chunk == 0:
                    if progress is not None:
                        progress(k + 1)
                    if sink is not None:
                        sink.write(rows[self._rows_written:k + 1])
                        self._rows_written = k + 1
            k = n
            row = rows[n]
            row[0] = t0 + n * h
            for inst in instances:   # the references at t_N are known; nothing is stepped
                if inst.ext_idx.size:
                    values[inst.ext_idx] = ext[n, inst.ext_cols]
            row[pre_cols] = values[pre_idx]
            row[post_cols] = values[post_idx]
            self._t_loop_end = _time.perf_counter()
            if progress is not None and n % chunk:
                progress(n)
        except MasterError as exc:
            self._t_loop_end = _time.perf_counter()
            # Rows 0..k-1 are complete; row k was not finished.
            exc.rows_done = k
            raise
        return n

    # -- FMI calls with status checks -----------------------------------------------------------
    def _bind(self, inst):
        fmu = inst.fmu
        inst.c = fmu.component
        inst.f_setup = fmu.dll.fmi2SetupExperiment
        inst.f_enter = fmu.dll.fmi2EnterInitializationMode
        inst.f_exit = fmu.dll.fmi2ExitInitializationMode
        inst.f_set = fmu.dll.fmi2SetReal
        inst.f_get = fmu.dll.fmi2GetReal
        inst.f_step = fmu.dll.fmi2DoStep
        inst.f_term = fmu.dll.fmi2Terminate
        inst.f_free = fmu.dll.fmi2FreeInstance

    def _check(self, inst, call, status, t, since=None):
        if status > 1 or status < 0:
            if status >= 4:
                inst.fatal = True
            raise FMIStatusError(inst.name, call, t, status,
                                 self._messages(inst.name, since if since is not None else 0))
        if status == 1:
            self._note(inst.name, f"{call} at t = {t:.6g} s returned fmi2Warning", "warning")

    def _set_start(self, inst, name, value, t):
        v = inst.variable(name)
        if v.causality not in ("parameter", "input") and v.initial not in ("exact", "approx"):
            raise MasterError(inst.name, "set start value", t,
                              f"'{name}' ({v.causality}) cannot be given a start value")
        vr = (ctypes.c_uint * 1)(v.valueReference)
        since = len(self.log)
        if v.type == "Real":
            status = inst.fmu.dll.fmi2SetReal(inst.c, vr, 1, (ctypes.c_double * 1)(float(value)))
            call = "fmi2SetReal"
        elif v.type in ("Integer", "Enumeration"):
            status = inst.fmu.dll.fmi2SetInteger(inst.c, vr, 1, (ctypes.c_int * 1)(int(value)))
            call = "fmi2SetInteger"
        elif v.type == "Boolean":
            status = inst.fmu.dll.fmi2SetBoolean(inst.c, vr, 1, (ctypes.c_int * 1)(int(bool(value))))
            call = "fmi2SetBoolean"
        else:
            raise MasterError(inst.name, "set start value", t, f"'{name}' has unsupported type {v.type}")
        self._check(inst, f"{call}({name}={value!r})", status, t, since)

    @staticmethod
    def _gather_inputs(inst, values, ext, k, available=None):
        if available is None:
            if inst.src_idx.size:
                values[inst.dst_idx] = values[inst.src_idx]
        else:
            # Initialisation: only from sources that have already exited initialisation.
            for s, d, owner in zip(inst.src_idx, inst.dst_idx, inst.src_owner):
                if owner in available:
                    values[d] = values[s]
        if inst.ext_idx.size:
            values[inst.ext_idx] = ext[k, inst.ext_cols]

    def _set_inputs(self, inst, t, since=None):
        if inst.n_in:
            status = inst.f_set(inst.c, inst.in_vr, inst.n_in, inst.in_ptr)
            if status:
                self._check(inst, "fmi2SetReal", status, t, since)

    def _get_outputs(self, inst, t, since=None):
        if inst.n_out:
            status = inst.f_get(inst.c, inst.out_vr, inst.n_out, inst.out_ptr)
            if status:
                self._check(inst, "fmi2GetReal", status, t, since)
            total = float(inst.out_view.sum())
            if total - total != 0.0:   # NaN or inf somewhere (cheaper than isfinite().all())
                bad = [f"{name} = {val}" for name, val in zip(inst.outputs, inst.out_view)
                       if not math.isfinite(val)]
                if bad:
                    raise NonFiniteOutputError(inst.name, "fmi2GetReal", t,
                                               "non-finite output: " + ", ".join(bad),
                                               self._messages(inst.name, 0))

    def _do_step(self, inst, t, h):
        since = len(self.log)
        status = inst.f_step(inst.c, t, h, 1)
        if status:
            self._check(inst, "fmi2DoStep", status, t, since)

    def _shutdown(self, instances):
        for inst in instances:
            if not inst.instantiated:
                continue
            try:
                if not inst.fatal:
                    status = inst.f_term(inst.c)
                    if status > 1:
                        self._note(inst.name, f"fmi2Terminate returned {_STATUS[min(status, 5)]}",
                                   "error")
            finally:
                inst.f_free(inst.c)
                inst.instantiated = False
                try:
                    inst.fmu.freeLibrary()
                except Exception:   # pragma: no cover
                    pass


def _split(ref):
    if isinstance(ref, tuple):
        return ref
    inst, sep, var = str(ref).partition(".")
    if not sep or not inst or not var:
        raise ValueError(f"'{ref}' is not 'instance.variable'")
    return inst, var
