"""The sweep driver on dask.distributed: hand every missing sample to the workers, one run per
worker thread at a time, and write rows as they finish.

* Cluster: by default a :class:`distributed.LocalCluster` with one single-threaded worker
  process per core (:func:`local_cluster`); or any running Dask scheduler by address (see
  ``docs/robustness.md`` for ``dask scheduler`` / ``dask worker``).
* FMUs travel as bytes in a worker plugin (:class:`scenarios.sweep.worker.FmuBytesPlugin`), so
  workers need no shared file system, and a restarted worker gets them again.
* A worker that dies during a run (an FMU that segfaults, a killed process) costs the run one
  retry on another worker (the scheduler's ``distributed.scheduler.allowed-failures``, set to 1
  for the local cluster); if it dies again the row says ``worker-lost`` and the sweep goes on.
  The scheduler counts a death against every run assigned to the dead worker, so the driver
  never has more runs in flight than the cluster has running worker threads and submits the
  next as one finishes (:class:`_Dispatcher`): a worker holds only the run it executes, and no
  other run is blamed for the death (whatever the scheduler's settings, for any sweep size).
* A run past its time bound (:func:`run_time_bound`; ``run_timeout``) is ``timed-out`` and its
  worker restarted; a lost scheduler ends the sweep (``scheduler_lost``) with ``worker-lost``
  rows of runs that never ran, like a cluster left without workers (``worker_wait``).
* Rows are appended to ``samples.csv`` as runs finish and the file is sorted by sample id at the
  end, also after Ctrl-C; ``resume=True`` runs only the sample ids the table lacks, after
  proving the table is this sweep's (:mod:`.output`).
* The output folder is locked for the sweep (:func:`.output.sweep_output`), unless the caller
  holds it (``lock=False``, as ``wacrobot sweep`` does for the sweep and its summary).
"""
from __future__ import annotations

import asyncio
import math
import os
import queue
import sys
import threading
import time
import uuid
from collections import deque
from contextlib import contextmanager, nullcontext
from dataclasses import dataclass, field
from pathlib import Path

from plant.errors import WAcrobotError

from ..run_output import inside
from .output import (
    SAMPLES_FILE,
    STATE_FILE,
    SweepStateError,
    check_folder,
    model_fingerprints,
    open_sweep_folder,
    sweep_output,
    sweep_state,
    write_state,
)
from .spec import ENGINES, Sweep, metrics_for
from .table import NO_WORKER_MESSAGE, SampleTable, columns_for, never_ran, sort_table
from .worker import FmuBytesPlugin, exit_soon, run_sample

__all__ = ["run_sweep", "local_cluster", "SweepOutcome", "SweepStateError", "ENGINES",
           "SAMPLES_FILE", "STATE_FILE", "SweepInterrupt", "raise_if_interrupted"]
#: One retry after a worker death, then the run is lost (distributed's default is 3).
ALLOWED_FAILURES = 1
#: Scheduler settings of the local cluster (see docs/robustness.md for a remote one). That a
#: worker's death is blamed on the run it executes alone needs no setting: the driver keeps
#: one run per worker thread in flight (:class:`_Dispatcher`).
SCHEDULER_CONFIG = {"distributed.scheduler.allowed-failures": ALLOWED_FAILURES}
#: Seconds a sweep waits while its cluster has no worker at all (every worker lost and none
#: replaced, or a scheduler that no worker joined) before it ends: the runs it has no result for
#: get ``worker-lost`` rows (:data:`NO_WORKER_MESSAGE`) and ``wacrobot sweep`` exits 1. A nanny
#: replaces a killed worker in about 1.4 s (measured on 2 busy cores), so the bound ends only a
#: sweep whose workers are really gone, never one whose worker is being replaced
#: (``wacrobot sweep --worker-wait``).
WORKER_WAIT = 60.0
#: How often the driver asks the scheduler how many workers it has while no run finishes.
WORKER_POLL = 1.0
#: A run's time bound [s] (``wacrobot sweep --run-timeout`` gives one for every run instead):
#: RUN_TIME_BASE plus RUN_TIME_PER_STEP per communication step of its scenario (stop_time /
#: step). A run past its bound is hung (an FMU that never returns, a deadlock): its row says
#: ``timed-out`` and its worker is restarted. 2 ms per step is about 50 times a pythonfmu run's
#: cost per step (41 us measured, docs/performance.md) and 1000 times a native run's: only a
#: run that has stopped advancing reaches it; 60 s covers start-up on a loaded machine.
RUN_TIME_BASE = 60.0
RUN_TIME_PER_STEP = 0.002
#: Seconds the driver waits for the scheduler to see a hung run's worker go (:func:`_restart`).
RESTART_TIMEOUT = 60.0
#: How often [s] the driver asks the scheduler how many threads its running workers have: the
#: runs in flight follow that count (:class:`_Dispatcher`); 0.25 s costs < 1 % of a core.
THREAD_LOOK = 0.25


@dataclass
class SweepOutcome:
    """What :func:`run_sweep` did."""

    out: Path
    total: int
    ran: int
    skipped: int
    counts: dict = field(default_factory=dict)
    wall_time: float = 0.0
    interrupted: bool = False
    workers: int = 0
    #: The sweep ended early because its cluster had no worker for ``worker_wait`` seconds
    #: (or its scheduler was lost); the runs it had no result for are ``worker-lost`` rows
    #: (:data:`NO_WORKER_MESSAGE`).
    no_workers: bool = False
    #: The sweep ended early because the client lost its connection to the scheduler (a
    #: remote scheduler that stopped or became unreachable); ``no_workers`` is True too.
    scheduler_lost: bool = False

    @property
    def complete(self) -> bool:
        return not self.interrupted and sum(self.counts.values()) + self.skipped >= self.total


def local_cluster(n_workers=None, **kwargs):
    """A LocalCluster of single-threaded worker processes (default: one per core) whose
    scheduler gives a run one retry after a worker death (:data:`SCHEDULER_CONFIG`)."""
    import logging

    import dask
    from distributed import LocalCluster

    n_workers = n_workers or os.cpu_count() or 1
    kwargs.setdefault("preload", [WORKER_PRELOAD])
    _spawn_ignoring_sigint()
    with dask.config.set(SCHEDULER_CONFIG):
        return LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True,
                            dashboard_address=":0", silence_logs=logging.ERROR, **kwargs)


def _spawn_ignoring_sigint():
    """From now on, processes that multiprocessing spawns in this process start with SIGINT
    ignored (idempotent; POSIX only).

    The spawn executable becomes a two-line ``/bin/sh`` wrapper (``trap '' INT; exec python``):
    an ignored signal survives exec, and Python then installs no handler, so a Dask worker
    (also one the nanny starts to replace a lost one) ignores SIGINT from its first instruction,
    even while it still imports. Why: a SIGINT sent to the process group (Ctrl-C, or ``kill -INT
    -PGID`` of a sweep started in the background) killed workers with KeyboardInterrupt
    tracebacks, and in the background the lost workers were not replaced and the driver
    waited forever. The driver alone decides (Ctrl-C: exit 130; ignored: the sweep goes on).
    It stays set for the process (a cluster may outlive the sweep that started it, and the
    nanny spawns replacements at any time); the wrapper is removed when the process exits (or,
    after a SIGKILL, by the next sweep process).
    """
    import atexit
    import multiprocessing.spawn as spawn
    import shlex

    from ..run_output import scratch_folder

    if os.name != "posix" or not Path("/bin/sh").exists():
        return
    current = os.fsdecode(spawn.get_executable())
    if Path(current).name == SPAWN_WRAPPER:
        return
    # For the process's lifetime: removed at its exit, or (after a SIGKILL) by the next
    # process that makes one (tempfile's folders of killed sweeps piled up in /tmp).
    scratch = scratch_folder("sweep_spawn")
    folder = scratch.__enter__()
    atexit.register(scratch.__exit__, None, None, None)
    wrapper = folder / SPAWN_WRAPPER
    wrapper.write_text(f"#!/bin/sh\ntrap '' INT\nexec {shlex.quote(current)} \"$@\"\n",
                       encoding="utf-8")
    wrapper.chmod(0o755)
    spawn.set_executable(str(wrapper))


#: The file name of :func:`_spawn_ignoring_sigint`'s wrapper.
SPAWN_WRAPPER = "python-ignoring-sigint"


#: Loaded by every worker process of the local cluster, also one the nanny starts to replace a
#: lost worker (:func:`scenarios.sweep.worker.dask_setup`): the worker ignores SIGINT.
WORKER_PRELOAD = "scenarios.sweep.worker"


class SweepInterrupt:
    """Ctrl-C of a sweep command (a ``with`` block in the main thread): a KeyboardInterrupt
    that cannot be lost.

    Python raises KeyboardInterrupt wherever the main thread happens to run Python code when
    SIGINT arrives. In a sweep that is often distributed's code: its scheduler lives in the
    driver's process and hooks a gc callback (``GCDiagnosis._gc_callback``) into every
    collection; a KeyboardInterrupt raised inside a gc callback, a ``__del__`` or a weakref
    callback is printed as "Exception ignored in ..." and dropped, and the sweep went on as if
    nothing had been pressed. Here the handler records the request before it raises, the
    driver checks the record at its safe points (:func:`raise_if_interrupted`: after each
    finished run, while it waits, when its runs are done) and ``wacrobot sweep`` once more at
    its end, so a dropped KeyboardInterrupt stops the sweep at the next check (exit 130); the
    "Exception ignored" report of a dropped KeyboardInterrupt is not printed.

    Started with SIGINT ignored (in the background: ``&``, nohup, CI) nothing changes: the
    shell asked for no Ctrl-C.
    """

    def __init__(self):
        self.requested = False
        self.active = False
        self._previous = None
        self._hook = None

    def _handler(self, signum, frame):
        self.requested = True
        raise KeyboardInterrupt

    def _unraisable(self, unraisable):
        if isinstance(unraisable.exc_value, KeyboardInterrupt) and self.requested:
            return                 # dropped where it was raised; the driver acts on the record
        self._hook(unraisable)

    def __enter__(self):
        import signal

        if threading.current_thread() is not threading.main_thread() or \
                signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
            return self
        self._previous = signal.signal(signal.SIGINT, self._handler)
        self._hook, sys.unraisablehook = sys.unraisablehook, self._unraisable
        self.active = True
        _interrupts.append(self)
        return self

    def __exit__(self, *exc):
        import signal

        if self.active:
            self.active = False
            _interrupts.remove(self)
            signal.signal(signal.SIGINT, self._previous)
            sys.unraisablehook = self._hook
        return False


#: The active :class:`SweepInterrupt` blocks, innermost last.
_interrupts: list = []


def interrupt_requested() -> bool:
    """Has Ctrl-C been pressed during an active :class:`SweepInterrupt` block?"""
    return any(i.requested for i in _interrupts)


def raise_if_interrupted():
    """Raise KeyboardInterrupt if Ctrl-C was pressed in a :class:`SweepInterrupt` block (also
    when the KeyboardInterrupt it raised was dropped where it landed)."""
    if interrupt_requested():
        raise KeyboardInterrupt


#: Local clusters being started ahead of their sweep (:func:`cluster_starting`), by size.
_early_clusters: dict = {}


class _EarlyCluster:
    """A LocalCluster and its Client started in a background thread, workers warmed up."""

    def __init__(self, workers):
        self.cluster = self.client = self.error = self.closing = None
        self.taken = False
        self.thread = threading.Thread(target=self._start, args=(workers,), daemon=True,
                                       name="wacrobot-sweep-cluster-start")
        self.thread.start()

    def _start(self, workers):
        try:
            from distributed import Client

            self.cluster = local_cluster(workers)
            self.client = Client(self.cluster)
            # Each worker imports what a run needs now, not during its first run.
            self.client.run(_warm_up)
        except Exception as exc:       # reported when the sweep takes the cluster
            self.error = exc

    def take(self):
        """``(cluster, client)`` once started; the caller closes them. Raises what the start
        raised (the cluster, if it exists, is closed first)."""
        self.thread.join()
        if self.error is not None:
            self.close()
            raise self.error
        self.taken = True
        return self.cluster, self.client

    def close_later(self):
        """Close the cluster in a background thread (the sweep that took it is done);
        :meth:`close` waits for it."""
        self.closing = threading.Thread(target=self._close, name="wacrobot-sweep-cluster-close")
        self.closing.start()

    def _close(self):
        for part in (self.client, self.cluster):
            if part is not None:
                try:
                    part.close()
                # asyncio.CancelledError is no Exception: in this thread it would print a
                # traceback at the end of a sweep whose cluster closes while it is torn down
                except (Exception, asyncio.CancelledError):  # pragma: no cover
                    pass

    def close(self):
        """Wait for the start (and a background close) to end; close what the start made
        unless a sweep took it (that sweep closes it, or :meth:`close_later` did)."""
        self.thread.join()
        if self.closing is not None:
            self.closing.join()
        if not self.taken:
            self.taken = True
            self._close()


def _warm_up():
    """On a worker: import the modules a run uses (numpy, fmpy, the engine, the runner)."""
    import fmpy.fmi2  # noqa: F401

    from .. import runner  # noqa: F401
    from ..engine import master, step_loop  # noqa: F401

    step_loop.load_library()


@contextmanager
def cluster_starting(workers=None, scheduler=None, start=True):
    """Start the local cluster that :func:`run_sweep` (``workers``, no ``scheduler``) will
    use, in the background, while the caller checks the sweep file, the folder and the FMUs;
    :func:`run_sweep` takes it when it gets there. A cluster no sweep took (an input error,
    nothing left to run) is closed when the block ends. With ``scheduler`` or ``start`` False
    nothing is started.
    """
    if not start or scheduler is not None or workers in _early_clusters:
        yield
        return
    from ..run_output import InterruptFlag

    early = _early_clusters[workers] = _EarlyCluster(workers)
    try:
        yield
    finally:
        if _early_clusters.get(workers) is early:
            del _early_clusters[workers]
        # A cluster interrupted half-closed cannot be closed again (distributed's atexit hook
        # then fails with a traceback): a Ctrl-C now waits for the close (it follows the
        # interrupt the command already reports, or the end of its work).
        with InterruptFlag():
            early.close()


def prepare_out(sweep: Sweep, out, engine: str, resume: bool, fmu_paths=None) -> set:
    """Check or create the (locked) output folder; return the sample ids already in its table.

    Everything is checked before anything is written: a refusal (:class:`SweepStateError`,
    :class:`~scenarios.run_output.OutputError`) leaves the folder as it was. ``sweep.json``
    records the models that compute the rows (:func:`.output.model_fingerprints`); a resume
    with other models is refused.
    """
    out = open_sweep_folder(out)
    models = model_fingerprints(engine, fmu_paths)
    rows = check_folder(sweep, out, engine, resume, models)
    table = inside(out, out / SAMPLES_FILE)
    write_state(out, sweep_state(sweep, engine, models))
    # Runs a sweep ended without, for want of a worker, run again: they have no verdict.
    rows = [r for r in rows if not never_ran(r)]
    if rows:
        # drop a line cut off by a hard kill (and the runs to do again) before appending
        sort_table(table, keep=lambda row: not never_ran(row))
    elif table.exists():
        table.unlink()             # a header without rows
    return {int(r["sample"]) for r in rows}


def _locked(sweep, out, engine, resume, lock, fmu_paths=None):
    """The output folder, held for this sweep when ``lock`` (checked before anything is
    written), else only opened."""
    if not lock:
        return nullcontext(open_sweep_folder(out))
    models = model_fingerprints(engine, fmu_paths)
    return sweep_output(out, check=lambda folder: check_folder(sweep, folder, engine, resume,
                                                               models))


#: What a task holds besides :meth:`Sweep.run_settings` (which the fingerprint covers): the
#: sample's id and values (checked row by row on --resume), the file (for messages) and the
#: engine (in sweep.json, checked on --resume).
TASK_OWN_KEYS = ("sample", "values", "source", "engine")


def _task(sweep: Sweep, sample: int, engine: str) -> dict:
    return {**sweep.run_settings(), "sample": sample, "values": sweep.values(sample),
            "source": sweep.source, "engine": engine}


def scenario_timing(sweep: Sweep) -> tuple:
    """``(stop_time, step)`` [s] of the sweep's scenario before a sample's values."""
    stop_time, step = sweep.scenario_data.get("stop_time"), sweep.scenario_data.get("step")
    if stop_time is None or step is None:       # the scenario's defaults
        from ..spec import scenario_from_dict

        base = scenario_from_dict(sweep.scenario_data, default_name=sweep.scenario_name)
        stop_time, step = base.stop_time, base.step
    return stop_time, step


def run_time_bound(timing: tuple, values: dict, run_timeout=None) -> float:
    """Seconds a run with ``values`` may take (:data:`RUN_TIME_BASE`), ``timing`` being
    :func:`scenario_timing`; a ``run_timeout`` is the bound of every run."""
    if run_timeout is not None:
        return float(run_timeout)
    stop_time, step = timing
    try:
        steps = float(values.get("stop_time", stop_time)) / float(values.get("step", step))
    except (TypeError, ValueError, ZeroDivisionError):
        steps = 0.0                # infeasible values: the run ends at once
    if not math.isfinite(steps) or steps < 0:
        steps = 0.0
    return RUN_TIME_BASE + RUN_TIME_PER_STEP * steps


def _lost_row(task, reason) -> dict:
    metrics = metrics_for(task["scenario_data"])
    return {"sample": task["sample"], **task["values"], **{m: math.nan for m in metrics},
            "status": "worker-lost", "message": reason}


def run_serial(sweep: Sweep, out, engine="fmu", fmu_paths=None, resume=False,
               on_row=None) -> SweepOutcome:
    """The same sweep in a plain loop in this process (no Dask): the benchmark's baseline."""
    from .worker import use_fmus

    if engine != "inprocess":
        use_fmus(fmu_paths)
    with _locked(sweep, out, engine, resume, lock=True, fmu_paths=fmu_paths) as out:
        done = prepare_out(sweep, out, engine, resume, fmu_paths)
        missing = [i for i in range(sweep.size) if i not in done]
        outcome = SweepOutcome(out, sweep.size, 0, len(done), workers=0)
        t0 = time.perf_counter()
        try:
            with SampleTable(out / SAMPLES_FILE, columns_for(sweep.keys, sweep.metrics)) as table:
                for sample in missing:
                    row = run_sample(_task(sweep, sample, engine))
                    _record(table, row, outcome, on_row)
        finally:
            sort_table(out / SAMPLES_FILE)
        outcome.wall_time = time.perf_counter() - t0
    return outcome


def _record(table, row, outcome, on_row):
    table.write(row)
    outcome.ran += 1
    outcome.counts[row["status"]] = outcome.counts.get(row["status"], 0) + 1
    if on_row is not None:
        on_row(row)
    raise_if_interrupted()        # a Ctrl-C whose KeyboardInterrupt was dropped (SweepInterrupt)


def run_sweep(sweep: Sweep, out, engine="fmu", fmu_paths=None, workers=None, scheduler=None,
              client=None, resume=False, progress=True, on_row=None,
              run_function=run_sample, lock=True, worker_wait=WORKER_WAIT,
              run_timeout=None) -> SweepOutcome:
    """Run every sample of ``sweep`` missing from ``out/samples.csv`` on a Dask cluster.

    Parameters
    ----------
    sweep : Sweep
    out : path-like
        Output folder: ``samples.csv`` and ``sweep.json`` (which sweep made the table).
    engine : {"fmu", "native", "inprocess"}
        ``fmu`` / ``native``: the plant and controller FMUs ``fmu_paths`` (pythonfmu or native
        C) through the master, as ``wacrobot run [--native]``; ``inprocess``:
        :func:`scenarios.inprocess.run_inprocess` (no FMUs).
    fmu_paths : dict, optional
        FMU name -> ``.fmu`` path, required for the FMU engines; sent to workers as bytes.
    workers : int, optional
        Size of the LocalCluster started when neither ``scheduler`` nor ``client`` is given
        (default: one per core).
    scheduler : str, optional
        Address of a running Dask scheduler (``tcp://host:8786``).
    client : distributed.Client, optional
        Use this client (its cluster stays up).
    resume : bool
        Keep the rows already in ``out/samples.csv`` and run only the missing sample ids.
    progress : bool
        A tqdm progress bar over the whole sweep on stderr.
    on_row : callable, optional
        ``on_row(row)`` after each row is written (in the driver's process).
    run_function : callable
        The per-sample function executed on the workers (default
        :func:`scenarios.sweep.worker.run_sample`).
    lock : bool
        Hold ``out`` for the sweep (:func:`scenarios.sweep.output.sweep_output`); False when
        the caller already holds it.
    worker_wait : float
        Seconds to wait while the cluster has no worker (:data:`WORKER_WAIT`); then every run
        without a result gets a ``worker-lost`` row and the sweep ends (``no_workers``).
    run_timeout : float, optional
        Seconds any run may take; default: each run's own bound, from its scenario's
        duration and step (:func:`run_time_bound`). A run past it gets a ``timed-out`` row
        and its worker process is ended, for its nanny to start a new one (:func:`_restart`;
        a worker without a nanny is gone).

    Returns
    -------
    SweepOutcome
        ``interrupted`` is True after Ctrl-C; the table then holds every finished run, sorted.
        ``no_workers`` is True when the sweep ended because no worker was left.

    Raises
    ------
    SweepStateError, scenarios.run_output.OutputError
        ``out`` cannot hold this sweep (see :mod:`scenarios.sweep.output`) or another command
        holds it; nothing in ``out`` has changed then.
    """
    if engine not in ENGINES:
        raise ValueError(f"engine {engine!r} is not one of {', '.join(ENGINES)}")
    if engine != "inprocess" and not fmu_paths:
        raise ValueError(f"the {engine} engine needs fmu_paths")
    with _locked(sweep, out, engine, resume, lock, fmu_paths) as out:
        return _run_sweep(sweep, out, engine, fmu_paths, workers, scheduler, client, resume,
                          progress, on_row, run_function, worker_wait, run_timeout)


def _workers(client) -> dict:
    """The scheduler's workers: address -> identity (``nthreads``, ``status``, ...)."""
    if _takes_n_workers(client):
        return client.scheduler_info(n_workers=-1)["workers"]
    return client.scheduler_info()["workers"]


def _worker_count(client) -> int:
    return len(_workers(client))


class _WorkerWatch:
    """What the scheduler has: how many workers and how many threads that take runs now, and
    for how long it has had no worker at all (:func:`_collect`)."""

    def __init__(self, client, worker_wait):
        self.client = client
        self.worker_wait = worker_wait
        self.since = None      # when the cluster was first seen without a worker
        self.checked = -math.inf
        self.threads = 0       # threads of the running workers, at the last look
        self.gave_up = False
        self.scheduler_lost = False

    def lose_scheduler(self):
        """The client lost its connection to the scheduler: the sweep ends."""
        self.scheduler_lost = self.gave_up = True
        self.threads = 0

    def connected(self) -> bool:
        """Is the client still connected to its scheduler? (``Client.status``: "connecting"
        while it tries to reconnect, then "closed")."""
        return getattr(self.client, "status", "running") not in ("connecting", "closing",
                                                                 "closed")

    def look(self) -> int:
        """Ask the scheduler now; return the threads of its running workers (a paused or
        closing worker takes no run; 0 if the scheduler cannot answer)."""
        now = time.monotonic()
        self.checked = now
        if not self.connected():
            self.lose_scheduler()
            return 0
        try:
            workers = list(_workers(self.client).values())
        except Exception:            # the scheduler cannot answer: no worker we can reach
            workers = []
        self.threads = sum(int(w.get("nthreads", 1)) for w in workers
                           if str(w.get("status", "running")).endswith("running"))
        if workers:
            self.since = None
        elif self.since is None:
            self.since = now
        elif now - self.since >= self.worker_wait:
            self.gave_up = True
        return self.threads

    def progress(self):
        """A run finished: workers are there."""
        self.since = None

    def given_up(self) -> bool:
        """True once the cluster has had no worker for ``worker_wait`` s (asks the scheduler
        at most every :data:`WORKER_POLL` s)."""
        if not self.gave_up and time.monotonic() - self.checked >= WORKER_POLL:
            self.look()
        return self.gave_up


class _NoWorkerLeft(WAcrobotError):
    """The watch gave up while the driver waited for a result."""


#: The reason of a Dask future the client cancelled because it lost its scheduler.
CONNECTION_LOST = "scheduler-connection-lost"


class _Dispatcher:
    """Hands the runs to the cluster, never more at once than it has running worker threads.

    Why: when a worker process dies, the scheduler counts the death against every task
    assigned to that worker, the one it was executing and the ones merely waiting there
    (``distributed.scheduler.allowed-failures``), so runs beside the one that killed it could
    end ``worker-lost`` without having crashed anything. Dask's own queuing
    (``worker-saturation``) keeps tasks on the scheduler only while their group is larger than
    about twice the cluster's threads: a small sweep, and the end of a large one, had several
    runs on one worker. Here at most one run per thread is in flight; the next is submitted as
    soon as one finishes (from the client's callback thread, before the driver fetches the
    result: the worker is idle only for the round trip), and the thread count follows the
    workers as they come and go (:meth:`set_threads`, from the scheduler, whatever its
    settings). The scheduler sends a run to an idle worker when there is one.
    """

    def __init__(self, client, run_function, tasks: dict):
        self.client = client
        self.run_function = run_function
        self.tasks = tasks
        self.waiting = deque(tasks)        # keys not yet submitted, in sample order
        self.unrecorded: dict = {}         # key -> Future: submitted, no row yet
        self.running: set = set()          # keys submitted and not finished
        self.to_release: list = []         # futures whose rows are written
        self.threads = 0
        self.held = 0                      # threads of workers being restarted (a hung run)
        self.submitted_at: dict = {}       # key -> time.monotonic() of its submission
        self.restarts: list = []           # threads restarting the workers of hung runs
        self.finished: queue.SimpleQueue = queue.SimpleQueue()
        self.lock = threading.Lock()       # the driver's and the callback thread's

    def set_threads(self, threads: int):
        """The cluster has ``threads`` running worker threads: submit up to that many."""
        with self.lock:
            self.threads = threads
            self._top_up()

    def _top_up(self):
        while self.waiting and len(self.running) < self.threads - self.held:
            key = self.waiting.popleft()
            future = self.client.submit(self.run_function, self.tasks[key], key=key, pure=False)
            self.unrecorded[key] = future
            self.submitted_at[key] = time.monotonic()
            self.running.add(key)
            future.add_done_callback(self._finished)

    def overdue(self, bounds: dict) -> list:
        """Keys of runs still running longer than their bound (``bounds``: key -> s)."""
        now = time.monotonic()
        with self.lock:
            return [k for k in self.running if now - self.submitted_at[k] > bounds[k]]

    def hold(self, threads: int):
        """``threads`` (> 0) more of the cluster's threads take no run (a worker being
        restarted); ``threads`` < 0: they take runs again."""
        with self.lock:
            self.held = max(0, self.held + threads)
            self._top_up()

    def drop(self, key):
        """A run in flight that gets its row now (it timed out): it is no longer running, and
        the driver takes no result of it."""
        with self.lock:
            self.running.discard(key)
        future = self.unrecorded[key]
        self.recorded(future)
        return future

    def _finished(self, future):
        """In the client's callback thread: a run finished (ok, erred or cancelled)."""
        try:
            with self.lock:
                self.running.discard(future.key)
                self._top_up()
        except Exception:   # a client closing under a sweep that ended: the driver knows
            pass            # (distributed would print the error with a traceback)
        finally:
            self.finished.put(future)

    def next_finished(self, timeout: float):
        """A future that finished and has no row yet, or None after ``timeout`` s."""
        try:
            future = self.finished.get(timeout=timeout)
        except queue.Empty:
            return None
        return future if future.key in self.unrecorded else None

    def recorded(self, future):
        """The future's row is written: the cluster may forget it (:meth:`release`)."""
        del self.unrecorded[future.key]
        self.to_release.append(future)

    def release(self):
        """Let the cluster forget the recorded runs, a batch at a time: a message from the
        client delays its next one by up to 10 ms (distributed batches them), and a submission
        should not wait behind a release."""
        for future in self.to_release:
            future.release()
        self.to_release.clear()

    def busy(self) -> bool:
        """Are there runs without a row?"""
        return bool(self.unrecorded or self.waiting)

    def cancel(self) -> list:
        """Submit no more; cancel the runs without a row (the sweep ends, or was stopped).
        Return their keys and those never submitted, in sample order."""
        with self.lock:          # the callback thread submits nothing from now on
            unfinished = sorted([*self.unrecorded, *self.waiting],
                                key=lambda k: self.tasks[k]["sample"])
            self.waiting.clear()
            self.threads = 0
        if self.unrecorded:
            try:
                self.client.cancel(list(self.unrecorded.values()))
            except Exception:
                pass
        self.unrecorded.clear()
        try:
            self.release()
        except Exception:
            pass
        return unfinished


def _result(future, watch: _WorkerWatch):
    """``future.result()``, which waits if the result was lost with its worker after the run
    finished (the scheduler computes it again): :class:`_NoWorkerLeft` if no worker is left
    to do so within the watch's bound."""
    while True:
        # A lost result makes the future pending again: wait for it here, where the watch
        # can give up, rather than in a gather that times out (and logs it).
        while future.status == "pending":
            if watch.given_up():
                raise _NoWorkerLeft
            raise_if_interrupted()
            time.sleep(0.05)
        try:
            return future.result(timeout=WORKER_POLL)
        except TimeoutError:
            if watch.given_up():
                raise _NoWorkerLeft from None


def _run_sweep(sweep, out, engine, fmu_paths, workers, scheduler, client, resume, progress,
               on_row, run_function, worker_wait=WORKER_WAIT, run_timeout=None) -> SweepOutcome:
    from distributed import Client

    done = prepare_out(sweep, out, engine, resume, fmu_paths)
    table_path = inside(out, out / SAMPLES_FILE)
    missing = [i for i in range(sweep.size) if i not in done]
    outcome = SweepOutcome(out, sweep.size, 0, len(done))
    if not missing:
        return outcome

    owned = _OwnedCluster()
    bar = None
    dispatcher = None
    t0 = time.perf_counter()
    try:
        if client is None:
            if scheduler is None:
                client = owned.start(workers)
            else:
                owned.client = client = Client(scheduler, timeout="30s")
        if engine != "inprocess":
            plugin = FmuBytesPlugin({name: Path(p).read_bytes() for name, p in fmu_paths.items()})
            client.register_plugin(plugin, name=plugin.name)
        outcome.workers = _worker_count(client)
        tasks = {f"wacrobot-sweep-{uuid.uuid4().hex[:8]}-{i}": _task(sweep, i, engine)
                 for i in missing}
        dispatcher = _Dispatcher(client, run_function, tasks)
        timing = scenario_timing(sweep)
        bounds = {key: run_time_bound(timing, task["values"], run_timeout)
                  for key, task in tasks.items()}
        if progress:
            from tqdm import tqdm
            bar = tqdm(total=sweep.size, initial=len(done), desc="sweep", unit="run",
                       file=sys.stderr, mininterval=0.5, smoothing=0.05)
        with SampleTable(table_path, columns_for(sweep.keys, sweep.metrics)) as table:
            _collect(dispatcher, _WorkerWatch(client, worker_wait), table, outcome, on_row,
                     bar, bounds)
        raise_if_interrupted()
    except KeyboardInterrupt:
        outcome.interrupted = True
    finally:
        if dispatcher is not None:
            dispatcher.cancel()      # however the sweep ends, nothing more is submitted
            for restart in dispatcher.restarts:    # hung runs' workers: back before the close
                restart.join(RESTART_TIMEOUT)
        if bar is not None:
            bar.close()
        sort_table(table_path)
        outcome.wall_time = time.perf_counter() - t0
        # A client closed while it tries to reconnect to a lost scheduler logs the end of its
        # attempts as an error with a traceback; the sweep says it in one line.
        with _quiet_logs("distributed.client") if outcome.scheduler_lost else nullcontext():
            owned.close()
    return outcome


@contextmanager
def _quiet_logs(*names):
    """The loggers ``names`` log nothing in the block."""
    import logging

    loggers = [logging.getLogger(name) for name in names]
    levels = [logger.level for logger in loggers]
    for logger in loggers:
        logger.setLevel(logging.CRITICAL + 1)
    try:
        yield
    finally:
        for logger, level in zip(loggers, levels):
            logger.setLevel(level)


def _collect(dispatcher: _Dispatcher, watch: _WorkerWatch, table, outcome, on_row, bar,
             bounds: dict):
    """Hand the runs to the cluster (:class:`_Dispatcher`) and write each run's row as it
    finishes; a run past its time bound (``bounds``: key -> s) gets a ``timed-out`` row
    (:func:`_time_out`); if the cluster has no worker for ``watch.worker_wait`` s, the runs
    without a result get ``worker-lost`` rows (:func:`_end_without_workers`)."""
    from concurrent.futures import CancelledError

    from distributed.scheduler import KilledWorker

    dispatcher.set_threads(watch.look())
    while dispatcher.busy():
        future = dispatcher.next_finished(timeout=0.05)
        if time.monotonic() - watch.checked >= THREAD_LOOK:
            dispatcher.set_threads(watch.look())   # workers that came or went
            dispatcher.release()
        for key in dispatcher.overdue(bounds):
            _time_out(dispatcher, key, bounds, table, outcome, on_row, bar)
        if future is None:
            if watch.given_up():
                break
            raise_if_interrupted()   # a dropped Ctrl-C (SweepInterrupt), while no run ends
            continue
        watch.progress()
        task = dispatcher.tasks[future.key]
        try:
            # Waits if the result was lost with its worker after finishing (the scheduler
            # then computes it again: same sample, same row).
            row = _result(future, watch)
        except _NoWorkerLeft:
            break
        except KilledWorker:
            row = _lost_row(task, f"the worker died during this run "
                                  f"{ALLOWED_FAILURES + 1} times")
        except CancelledError as exc:    # not by the driver: it collects no more after that
            if getattr(exc, "reason", None) == CONNECTION_LOST or not watch.connected():
                watch.lose_scheduler()   # every run without a row is lost with it
                break
            # cancelled by another client of the scheduler: no verdict, --resume runs it
            row = _lost_row(task, f"{NO_WORKER_MESSAGE}: the cluster cancelled it "
                                  f"({getattr(exc, 'reason', exc)}); rerun with --resume")
        except Exception as exc:     # run_sample never raises: an infrastructure error
            row = {**_lost_row(task, ""), "status": "fmu-error",
                   "message": f"{type(exc).__name__}: {exc}"}
        dispatcher.recorded(future)
        _record(table, row, outcome, on_row)
        if bar is not None:
            bar.update(1)
    if watch.scheduler_lost:
        outcome.scheduler_lost = True
        _end_without_workers(dispatcher, f"{NO_WORKER_MESSAGE}: the connection to the Dask "
                             "scheduler was lost; rerun with --resume", table, outcome, on_row)
    elif watch.gave_up:
        _end_without_workers(dispatcher, f"{NO_WORKER_MESSAGE}: the cluster had no worker for "
                             f"{watch.worker_wait:g} s (all lost, none replaced); rerun with "
                             "--resume", table, outcome, on_row)


def _time_out(dispatcher: _Dispatcher, key, bounds, table, outcome, on_row, bar):
    """A run past its bound: a ``timed-out`` row; the run is cancelled and the worker running
    it restarted in the background (its thread cannot be stopped otherwise), that worker's
    threads taking no run meanwhile."""
    client = dispatcher.client
    try:
        holders = [w for w, keys in client.processing().items() if key in keys]
    except Exception:                # the scheduler cannot answer: the watch sees to that
        holders = []
    if not holders:                  # on no worker now (finishing, retried): look in 1 s
        dispatcher.submitted_at[key] = time.monotonic() - bounds[key] + 1.0
        return
    dispatcher.hold(len(holders))
    future = dispatcher.drop(key)
    try:
        client.cancel([future])
    except Exception:
        pass
    restart = threading.Thread(target=_restart, args=(dispatcher, holders), daemon=True,
                               name="wacrobot-sweep-restart")
    restart.start()
    dispatcher.restarts.append(restart)
    row = {**_lost_row(dispatcher.tasks[key], ""), "status": "timed-out",
           "message": f"did not finish within {bounds[key]:g} s (its time bound; "
                      "--run-timeout); its worker was restarted"}
    _record(table, row, outcome, on_row)
    if bar is not None:
        bar.update(1)


def _restart(dispatcher: _Dispatcher, workers: list):
    """In a thread: end the processes of ``workers``, whose hung thread cannot be stopped
    otherwise; each worker's nanny starts a new one, as after a crash (a worker without a
    nanny is gone). Their threads take runs again once the scheduler has seen them go.

    :func:`.worker.exit_soon` runs on the worker's event loop (``Client.run``), free while
    the hung run holds the worker's thread, and ends the process just after its reply (a
    process ending before it replied makes the scheduler log an error). Not
    ``Client.restart_workers``: it asks the worker to close
    first, which a hung thread delays, and the nanny then sometimes closed itself instead of
    starting a new worker (seen under load): the worker was lost for good.
    """
    client = dispatcher.client
    try:
        client.run(exit_soon, workers=workers)
    except Exception:                # the worker ended before it answered
        pass
    deadline = time.monotonic() + RESTART_TIMEOUT
    try:
        while time.monotonic() < deadline and set(workers) & set(_workers(client)):
            time.sleep(0.1)
    except Exception:                # a closing client: the sweep has ended
        pass
    finally:
        try:
            dispatcher.hold(-len(workers))
        except Exception:
            pass


def _end_without_workers(dispatcher: _Dispatcher, reason, table, outcome, on_row):
    """The cluster has had no worker for ``worker_wait`` s, or its scheduler is lost: cancel the
    runs without a result and give each a ``worker-lost`` row saying ``reason`` (it starts with
    :data:`NO_WORKER_MESSAGE`: ``--resume`` runs them again)."""
    for key in dispatcher.cancel():
        _record(table, _lost_row(dispatcher.tasks[key], reason), outcome, on_row)
    outcome.no_workers = True


class _OwnedCluster:
    """What a sweep started and closes: its client, its local cluster (or the early one).

    Each attribute is set as soon as what it names exists, so that :meth:`close` closes
    exactly that, whichever step was interrupted.
    """

    def __init__(self):
        self.cluster = None
        self.client = None
        self.early = None

    def start(self, workers):
        """A client of a local cluster of ``workers``: the one started early, else a new one.

        A LocalCluster interrupted half-built cannot be closed (distributed's atexit hook then
        fails with a traceback): Ctrl-C waits until it exists (~1-2 s) and then stops the sweep
        (KeyboardInterrupt), the caller closing the cluster. Its workers ignore SIGINT
        (:func:`local_cluster`).
        """
        from distributed import Client

        from ..run_output import InterruptFlag

        with InterruptFlag() as starting:
            self.early = _early_clusters.pop(workers, None)   # one sweep takes it
            if self.early is not None:     # started while the command checked its inputs
                self.cluster, self.client = self.early.take()
            else:
                self.cluster = local_cluster(workers)
            self.client = self.client or Client(self.cluster)
        if starting.requested:
            raise KeyboardInterrupt
        return self.client

    def close(self):
        """Close the client and cluster; the early cluster is closed in the background."""
        if self.early is not None and self.early.taken:
            self.early.close_later()     # while the caller writes the summary (cluster_starting)
        else:
            if self.client is not None:
                self.client.close()
            if self.cluster is not None:
                self.cluster.close()


def _takes_n_workers(client) -> bool:
    import inspect

    return "n_workers" in inspect.signature(client.scheduler_info).parameters
