"""The Python API: run a scenario or a sweep from Python and get the results back.

The functions here are what ``wacrobot run`` and ``wacrobot sweep`` do, as calls that return
their results instead of only writing files, in the manner of ``fmpy.simulate_fmu``:

* :func:`load_scenario`: a shipped name, a ``.toml`` path or a :class:`~scenarios.spec.Scenario`
  -> the validated :class:`~scenarios.spec.Scenario` (change it with
  :meth:`~scenarios.spec.Scenario.with_overrides`);
* :func:`run_scenario`: one closed-loop run through the plant and controller FMUs -> a
  :class:`RunResult` whose :attr:`RunResult.data` is ``result.csv`` as a numpy structured array;
* :func:`run_sweep`: a robustness sweep on Dask -> a :class:`SweepResult` whose
  :attr:`SweepResult.table` is ``samples.csv`` as a structured array.

Nothing is written unless ``out`` is given; then exactly what the command writes for it (the
same folder rules, lock and files). The FMUs are built if missing or older than the sources,
as the commands do, but not into the working folder: without ``fmu_dir`` they go to a cache
folder of the user (:func:`fmu_cache_dir`), while the commands use ``build/fmu`` and
``build/fmu-native`` under the working folder.

Bad input raises the error the command reports, with the same one-line message (the command
prints ``error: <message>``): :class:`~scenarios.spec.ScenarioError` (scenario files, keys and
overrides), :class:`~scenarios.limits.RunTooLarge`, :class:`~scenarios.run_output.OutputError`
(an output or FMU folder that cannot be used; the command prefixes ``--fmu-dir:`` to the
latter), :class:`~scenarios.sweep.spec.SweepError` and :class:`ArgumentError` for an
argument that has no file equivalent (``fmi_version``, ``workers``, ``scheduler``, ``engine``);
all derive from :class:`plant.errors.WAcrobotError`.

``import scenarios`` does not import this module (the package exports its names lazily), and
this module imports only the error classes at import time: the simulation stack is loaded by
the first call.
"""
from __future__ import annotations

import dataclasses
import hashlib
import os
from dataclasses import dataclass, field
from pathlib import Path

from plant.errors import WAcrobotError

from .run_output import OutputError

__all__ = [
    "CACHE_ENV",
    "ArgumentError",
    "FmuBuildError",
    "FmuFolderError",
    "RunResult",
    "SummaryError",
    "SweepResult",
    "fmu_cache_dir",
    "load_scenario",
    "load_sweep",
    "run_scenario",
    "run_sweep",
]

#: Environment variable naming the cache folder of the FMUs the API builds (default:
#: ``$XDG_CACHE_HOME/wacrobot``, else ``~/.cache/wacrobot``).
CACHE_ENV = "WACROBOT_CACHE_DIR"
#: FMI versions the native scenario FMUs are built for (the pythonfmu ones: 2.0 only).
FMI_VERSIONS = (2, 3)


class ArgumentError(WAcrobotError, ValueError):
    """An argument without a scenario-file equivalent is invalid (``fmi_version``,
    ``engine``, ``workers``, ``scheduler``); the message is the one line the command prints."""


class FmuBuildError(WAcrobotError, RuntimeError):
    """The FMUs were missing or stale and could not be built (no C compiler, a failed
    pythonfmu build ...): ``could not build the FMUs: <why>``; the commands exit 1."""


class FmuFolderError(OutputError):
    """The FMU folder (``fmu_dir``) cannot hold the FMUs: a file, not writable; the commands
    print the message after ``error: --fmu-dir:`` and exit 2."""


class SummaryError(WAcrobotError, RuntimeError):
    """The sweep ran but its summary could not be written; ``samples.csv`` holds the runs.

    ``interrupted`` is True when Ctrl-C stopped the summary or the sweep before it."""

    def __init__(self, message, interrupted=False):
        super().__init__(message)
        self.interrupted = interrupted


# -- results --------------------------------------------------------------------------------------
@dataclass(frozen=True, repr=False)
class RunResult:
    """The result of :func:`run_scenario`: what ``wacrobot run`` writes for one scenario.

    Attributes
    ----------
    scenario : Scenario
        The scenario as run (overrides applied; in the dynamic mode it starts at the plan's
        start, before the scenario's own ``start_time``).
    data : numpy.ndarray
        ``result.csv`` as a structured array: one float64 field per column, ``time`` first,
        the values the file holds to the last digit. ``pandas.DataFrame(result.data)`` and
        ``fmpy.util.plot_result(result.data)`` take it as it is.
    metrics : dict
        What ``metrics.json`` holds: ``status``, ``tracking_error``, ``peak_torque``,
        ``column_units``, ``wall_time`` ...
    log : list of str
        The lines of ``run.log``: settings, start values, every FMU message, the failure.
    folder : pathlib.Path or None
        The scenario's folder when ``out`` was given, else None.
    """

    scenario: object
    data: object
    metrics: dict
    log: list
    folder: Path | None = None

    @property
    def status(self) -> str:
        """``"ok"``, ``"failed"`` (an FMU or the master stopped the run; :attr:`data` keeps
        the rows produced) or ``"interrupted"`` (Ctrl-C)."""
        return self.metrics["status"]

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    @property
    def message(self) -> str | None:
        """Why the run is not ``ok`` (None if it is)."""
        return self.metrics.get("message")

    @property
    def columns(self) -> tuple:
        """Column names of :attr:`data`, in ``result.csv`` order."""
        return self.data.dtype.names

    @property
    def units(self) -> dict:
        """Column -> unit (``"m"``, ``"rad"``, ``"N.m"`` ...), as ``metrics.json`` states."""
        return dict(self.metrics["column_units"])

    def __repr__(self):
        where = f", folder={str(self.folder)!r}" if self.folder is not None else ""
        return (f"RunResult(scenario={self.scenario.name!r}, status={self.status!r}, "
                f"rows={len(self.data)}, columns={len(self.columns)}{where})")


@dataclass(frozen=True, repr=False)
class SweepResult:
    """The result of :func:`run_sweep`: what ``wacrobot sweep`` writes.

    Attributes
    ----------
    sweep : Sweep
        The sweep as run (``samples`` applied).
    table : numpy.ndarray
        ``samples.csv`` as a structured array sorted by sample id: ``sample`` (int64),
        ``status`` (str), one field per varied key (float64, or bool for a Boolean key), the
        metrics (float64, NaN where a run has none) and ``message`` (str).
    summary : str
        The text of ``summary.md``: counts, failure rate, percentiles, worst runs.
    counts : dict
        Status -> runs of this call (not those kept by ``resume``).
    ran, skipped : int
        Runs made by this call, and runs already in the table (``resume``).
    wall_time : float
        Seconds of the runs.
    interrupted : bool
        Ctrl-C stopped the sweep; :attr:`table` holds the runs that finished.
    no_workers : bool
        The sweep ended early: its cluster had no worker for ``worker_wait`` seconds (or its
        scheduler was lost), and the runs without a result are ``worker-lost`` rows
        (``resume`` runs them again).
    scheduler_lost : bool
        The sweep ended early because the connection to the Dask scheduler was lost (a
        ``scheduler`` that stopped or became unreachable); ``no_workers`` is True too.
    folder : pathlib.Path or None
        The sweep's folder when ``out`` was given, else None.
    """

    sweep: object
    table: object
    summary: str
    counts: dict = field(default_factory=dict)
    ran: int = 0
    skipped: int = 0
    wall_time: float = 0.0
    interrupted: bool = False
    folder: Path | None = None
    no_workers: bool = False
    scheduler_lost: bool = False

    @property
    def complete(self) -> bool:
        """Every sample of the sweep is in :attr:`table`."""
        return len(self.table) >= self.sweep.size

    def __repr__(self):
        counts = ", ".join(f"{k} {v}" for k, v in sorted(self.counts.items()))
        where = f", folder={str(self.folder)!r}" if self.folder is not None else ""
        return (f"SweepResult(runs={len(self.table)} of {self.sweep.size}, "
                f"counts={{{counts}}}{where})")


# -- scenarios ------------------------------------------------------------------------------------
def load_scenario(scenario):
    """The validated scenario: a shipped name, a path to a ``.toml`` file, or a Scenario.

    Parameters
    ----------
    scenario : str, path-like or Scenario
        ``"wheels"``, ``"arm"`` ... (``scenarios.spec.scenario_names()``), a scenario file
        (``docs/scenarios.md`` lists its keys), or a Scenario (returned as it is).

    Returns
    -------
    Scenario
        Change it with :meth:`~scenarios.spec.Scenario.with_overrides` (step, coupling, stop
        time, mode, lead, and keys of the ``[plant]``, ``[controller]`` and ``[initial]``
        tables).

    Raises
    ------
    ScenarioError
        An unknown name, a missing or invalid file, naming the key and the reason (the message
        ``wacrobot run`` prints after ``error:``).

    Examples
    --------
    >>> import scenarios
    >>> wheels = scenarios.load_scenario("wheels")
    >>> wheels.name, wheels.tracked_arm, wheels.step, wheels.stop_time
    ('wheels', 1, 0.001, 12.0)
    >>> wheels.wheel.start, wheels.wheel.end
    (0.0, 1.5)
    >>> wheels.with_overrides(plant={"m3": 0.75}).plant_parameters
    {'m3': 0.75}
    >>> scenarios.load_scenario("no-such-scenario")
    Traceback (most recent call last):
    ...
    scenarios.spec.ScenarioError: scenario no-such-scenario: file: unknown scenario; ...
    """
    from .spec import Scenario
    from .spec import load_scenario as load

    if isinstance(scenario, Scenario):
        return scenario
    if not isinstance(scenario, (str, os.PathLike)):
        from .spec import ScenarioError
        raise ScenarioError(repr(scenario), None, "not a scenario: give a shipped name, a path "
                            "to a .toml file or a Scenario")
    return load(scenario)


def scenarios_to_run(scenarios, *, step=None, coupling=None, stop_time=None, mode=None,
                     lead=None, plant=None, controller=None, initial=None,
                     allow_large_run=False, options=None) -> list:
    """The scenarios of a run with their overrides, checked as ``wacrobot run`` checks them
    before any run: each loaded (:func:`load_scenario`) and overridden, ``lead`` only for a
    mode that plays a plan, a dynamic task needs a feasible plan, no two share a name (they
    would write the same folder), each within the size limit. :func:`run_scenario` and
    ``wacrobot run`` both call this. ``options`` maps ``step``/``stop_time`` to the
    command-line option that gave it, for the messages (``{"step": "--step"}``).

    Raises
    ------
    ScenarioError, RunTooLarge
    """
    from .dynamic import check_mode_and_lead, prepare
    from .limits import check_run_size
    from .spec import ScenarioError

    loaded = [load_scenario(item) for item in scenarios]
    loaded = [s.with_overrides(step=step, coupling=coupling, stop_time=stop_time, mode=mode,
                               lead=lead, plant=plant, controller=controller, initial=initial,
                               options=options)
              for s in loaded]
    for s in loaded:
        check_mode_and_lead(s, lead)
    for s in loaded:
        prepare(s)
    seen = {}
    for s in loaded:
        if s.name in seen:
            raise ScenarioError(s.source, "name", f"scenario '{s.name}' is given twice (also "
                                f"{seen[s.name]}): both would write the folder {s.name}")
        seen[s.name] = s.source
    for s in loaded:
        check_run_size(s, allow_large=allow_large_run, options=options)
    return loaded


# -- FMUs -----------------------------------------------------------------------------------------
def fmu_cache_dir(native=False, fmi_version=2) -> Path:
    """Folder where the API builds the FMUs when no ``fmu_dir`` is given.

    ``$WACROBOT_CACHE_DIR`` (:data:`CACHE_ENV`), else ``$XDG_CACHE_HOME/wacrobot``, else
    ``~/.cache/wacrobot``; below it one folder per version and checkout of the project (two
    checkouts never share FMUs built from different sources), then ``pythonfmu``, ``native``
    or ``native-fmi3``. An FMU there is rebuilt when a source file is newer, as in
    ``build/fmu``.

    Examples
    --------
    >>> from scenarios import fmu_cache_dir
    >>> fmu_cache_dir(native=True).name
    'native'
    """
    import plant

    root = os.environ.get(CACHE_ENV)
    if not root:
        xdg = os.environ.get("XDG_CACHE_HOME")
        root = Path(xdg) / "wacrobot" if xdg else Path.home() / ".cache" / "wacrobot"
    checkout = Path(plant.__file__).resolve().parents[1]
    key = hashlib.sha256(str(checkout).encode("utf-8")).hexdigest()[:12]
    flavour = ("native" if fmi_version == 2 else f"native-fmi{fmi_version}") if native \
        else "pythonfmu"
    return Path(root) / f"fmu-{plant.__version__}-{key}" / flavour


def ensure_scenario_fmus(native=False, fmi_version=2, fmu_dir=None, quiet=True) -> dict:
    """Paths of the plant and controller FMUs in ``fmu_dir`` (default :func:`fmu_cache_dir`),
    built first if missing or older than the sources.

    Raises
    ------
    ArgumentError
        ``fmi_version`` is not 2 or 3, or 3 without ``native``.
    FmuFolderError
        ``fmu_dir`` cannot hold them (a file, not writable, FMUs of the other FMI version or
        not made by wacrobot); an OutputError, that the commands print after
        ``error: --fmu-dir:``.
    FmuBuildError
        The build failed (no C compiler for the native FMUs, ...).
    """
    from .runner import CONTROLLER, PLANT, ensure_fmus

    checked = _fmi_version(native, fmi_version)
    folder = Path(fmu_dir) if fmu_dir is not None else fmu_cache_dir(native, checked)
    try:
        if native:
            from .packaging.native import ensure_native_fmus
            # None: the version of the FMUs already in the folder, else 2.
            return ensure_native_fmus(folder, names=(PLANT, CONTROLLER), quiet=quiet,
                                      fmi_version=fmi_version)
        return ensure_fmus(folder, quiet=quiet)
    except (OutputError, ValueError) as exc:  # ValueError: FMUs of the other FMI version
        raise FmuFolderError(str(exc)) from None
    except Exception as exc:
        raise FmuBuildError(f"could not build the FMUs: {exc}") from exc


def _fmi_version(native, fmi_version) -> int:
    """The FMI version to build: ``fmi_version`` checked (None: 2)."""
    if fmi_version is None:
        return 2
    if isinstance(fmi_version, bool) or fmi_version not in FMI_VERSIONS:
        raise ArgumentError(f"fmi_version {fmi_version!r}: the native FMUs are built for FMI "
                            + " and ".join(f"{v}.0" for v in FMI_VERSIONS) + " (give "
                            + " or ".join(str(v) for v in FMI_VERSIONS) + ")")
    if fmi_version != 2 and not native:
        raise ArgumentError(f"fmi_version {fmi_version}: the pythonfmu FMUs are FMI 2.0 only; "
                            f"FMI {fmi_version}.0 is for the native FMUs (native=True)")
    return fmi_version


def check_scenario_fmus(fmu_paths, native=False, fmi_version=None):
    """Refuse FMUs that are not the plant and controller a run needs, or not of FMI
    ``fmi_version`` when given (ValueError, the one-line message of
    :func:`scenarios.limits.check_fmu`)."""
    from .limits import check_fmu

    for name, path in fmu_paths.items():
        check_fmu(path, name, native=native, fmi_version=fmi_version)


def _fmu_paths(native, fmi_version, fmu_dir, quiet=True) -> dict:
    paths = ensure_scenario_fmus(native, fmi_version, fmu_dir, quiet)
    check_scenario_fmus(paths, native, fmi_version)
    return paths


def run_folder(out, scenarios):
    """``(folder, rules)``: ``out`` prepared for ``wacrobot run`` of ``scenarios`` (created,
    writable, not another command's; :func:`scenarios.run_output.prepare_run_folder`) and the
    folder rules its lock applies. Raises OutputError."""
    from .run_output import prepare_run_folder, run_rules

    rules = run_rules([s.name for s in scenarios])
    return prepare_run_folder(out, rules=rules), rules


# -- one scenario ---------------------------------------------------------------------------------
def run_scenario(scenario, *, native=False, fmi_version=2, mode=None, lead=None, step=None,
                 coupling=None, stop_time=None, plant=None, controller=None, initial=None,
                 fmu_dir=None, out=None, figures=True, animation=True, progress=False,
                 allow_large_run=False) -> RunResult:
    """Run a scenario through the plant and controller FMUs and return its result.

    The run of ``wacrobot run SCENARIO [options]``, from Python. The keyword arguments have
    the names and meanings of the command's options and of the scenario file's keys.

    Parameters
    ----------
    scenario : str, path-like or Scenario
        A shipped name (``"wheels"``), a path to a ``.toml`` file or a Scenario
        (:func:`load_scenario`).
    native : bool
        Use the native C FMUs (``--native``, built with the C compiler) instead of the
        pythonfmu ones: the same results (``tests/test_native_scenarios.py``), about 6 times
        less time per step (``docs/performance.md``).
    fmi_version : {2, 3} or None
        FMI version of the FMUs: 2 (FMI 2.0), or 3 (FMI 3.0, native FMUs only;
        ``--fmi-version``). None: the version of the native FMUs already in ``fmu_dir``,
        else 2 (the command without ``--fmi-version``).
    mode : {"quasi-static", "dynamic"}, optional
        Controller mode (``--mode``, ``[controller] mode``); default: the scenario's.
    lead : float, optional
        Dynamic mode: pre-actuation time [s] (``--lead``, ``[controller] lead``).
    step : float, optional
        Communication step [s] (``--step``, ``step``); default: the scenario's, 1 ms.
    coupling : {"gauss-seidel", "jacobi"}, optional
        Coupling scheme (``--coupling``, ``coupling``).
    stop_time : float, optional
        Stop time [s] (``stop_time``); default: the scenario's.
    plant, controller, initial : dict, optional
        Keys merged into the scenario's ``[plant]``, ``[controller]`` and ``[initial]`` tables,
        e.g. ``plant={"m3": 0.75}``: the result is that of a file holding the merged tables
        (same validation, starting equilibrium computed for the new plant).
    fmu_dir : path-like, optional
        Folder of the FMUs (``--fmu-dir``), built there if missing or older than the sources.
        Default: :func:`fmu_cache_dir` (not ``build/fmu`` in the working folder, which is the
        command's default).
    out : path-like, optional
        Output folder (``--out``): if given, writes what ``wacrobot run SCENARIO --out OUT``
        writes (``OUT/<name>/`` with ``result.csv``, ``metrics.json``, ``run.log``, figures
        and animation; ``OUT/summary.md``, ``summary.json``, ``index.html``), under the same
        lock and folder rules. Default: nothing is written.
    figures, animation : bool
        With ``out``: draw the PNG figures / the GIF and snapshot (``--no-figures``,
        ``--no-animation`` when False). Ignored without ``out``.
    progress : bool
        Print the command's stage lines and bars (default: silent).
    allow_large_run : bool
        Run a scenario above the size limit of 1e6 steps (``--allow-large-run``).

    Returns
    -------
    RunResult
        ``.data`` (``result.csv`` as a structured array), ``.metrics`` (``metrics.json``),
        ``.status``, ``.log`` (``run.log`` lines). A run that an FMU or the master stops is
        returned, not raised: ``status == "failed"``, ``message`` says why and ``data`` keeps
        the rows produced, as the command keeps them.

    Raises
    ------
    ScenarioError
        Invalid scenario or override (the message names the key, e.g. ``plant.m3``).
    RunTooLarge
        More than 1e6 steps without ``allow_large_run``.
    OutputError
        ``out`` or ``fmu_dir`` cannot be used (a file, not writable, held by another command).
    ArgumentError
        ``fmi_version`` is not one the FMUs are built for (3 needs ``native=True``).
    FmuBuildError
        The FMUs were missing or stale and could not be built.

    See Also
    --------
    load_scenario, run_sweep

    Examples
    --------
    >>> import scenarios
    >>> result = scenarios.run_scenario("wheels", native=True, stop_time=2.0)
    >>> result.status, len(result.data), result.data.dtype.names[:3]
    ('ok', 2001, ('time', 'x', 'theta1'))
    >>> float(result.data["time"][-1]), result.units["x"], result.units["tau1"]
    (2.0, 'm', 'N.m')
    >>> round(result.metrics["tracking_error"]["x"]["max"], 4)    # [m]
    0.0091

    A heavier second arm, as ``[plant] m3 = 0.75`` in the file:

    >>> heavier = scenarios.run_scenario("wheels", native=True, stop_time=2.0,
    ...                                  plant={"m3": 0.75})
    >>> bool(heavier.data["tau2"][-1] != result.data["tau2"][-1])
    True
    >>> scenarios.run_scenario("wheels", plant={"m3": -1.0})
    Traceback (most recent call last):
    ...
    scenarios.spec.ScenarioError: scenario ...wheels.toml: key 'plant': parameter m3 = -1.0 kg ...
    """
    (s,) = scenarios_to_run([scenario], step=step, coupling=coupling, stop_time=stop_time,
                            mode=mode, lead=lead, plant=plant, controller=controller,
                            initial=initial, allow_large_run=allow_large_run)
    fmu_paths = _fmu_paths(native, fmi_version, fmu_dir, quiet=not progress)
    if out is not None:
        return _run_into_folder(s, out, fmu_paths, figures, animation, progress)
    return _run_in_memory(s, fmu_paths, progress)


def _run_in_memory(s, fmu_paths, progress) -> RunResult:
    """The simulation of :func:`run_and_save` without its files."""
    from .dynamic import plan_metrics, prepare
    from .progress import RunProgress
    from .results import result_array
    from .runner import log_lines, run_metrics, run_scenario_fmu

    original_start = s.start_time
    s, plan = prepare(s)
    stage_seconds = {}
    with RunProgress(quiet=not progress).stage("simulate", s.name, total=s.n_steps,
                                               unit="step", times=stage_seconds) as stage:
        result = run_scenario_fmu(s, fmu_paths, progress=stage.update)
    plan_info = None if plan is None else plan_metrics(s, plan, original_start)
    metrics = run_metrics(s, result, fmu_paths, plan_info)
    metrics["stage_seconds"] = stage_seconds
    return RunResult(s, result_array(s, result.columns, result.data), metrics,
                     log_lines(s, result, plan_info))


def _run_into_folder(s, out, fmu_paths, figures, animation, progress) -> RunResult:
    """``wacrobot run`` of one scenario into ``out`` (drawing in this process)."""
    from .progress import RunProgress
    from .results import result_array
    from .runner import write_runs

    folder, rules = run_folder(out, [s])
    held = {}
    batch = write_runs([s], folder, fmu_paths, RunProgress(quiet=not progress), jobs=0,
                       figures=figures, animation=animation,
                       on_result=lambda scenario, metrics, rows: held.update(rows), rules=rules)
    if not batch.rows:      # Ctrl-C before the run started
        raise KeyboardInterrupt
    run = held.get("scenario", s)
    data = result_array(run, held.get("columns", ()), held.get("data", ()))
    return RunResult(run, data, batch.rows[0], held.get("log", []), folder / s.name)


# -- sweeps ---------------------------------------------------------------------------------------
def load_sweep(sweep, samples=None):
    """The validated sweep: a shipped name (``"mismatch"``), a path to a ``.toml`` file, the
    table of a sweep file as a dict, or a Sweep; ``samples`` replaces its number of Monte Carlo
    draws (``--samples``).

    Raises
    ------
    SweepError
        Naming the file (``<dict>`` for a dict), the key and the reason.

    Examples
    --------
    >>> import scenarios
    >>> scenarios.load_sweep("mismatch").size     # 200 draws x 3 steps x 2 couplings
    1200
    >>> sweep = scenarios.load_sweep({
    ...     "scenario": "wheels",
    ...     "set": {"stop_time": 2.0},
    ...     "vary": {"plant.m3": {"values": [0.5, 0.75]}}})
    >>> sweep.scenario_name, sweep.size, sweep.keys
    ('wheels', 2, ('plant.m3',))
    >>> sweep.values(1)
    {'plant.m3': 0.75}
    """
    from .sweep.cli import _sweep_path
    from .sweep.spec import Sweep, SweepError, sweep_from_dict
    from .sweep.spec import load_sweep as load

    if isinstance(sweep, dict):
        sweep = sweep_from_dict(sweep)
    elif not isinstance(sweep, Sweep):
        if not isinstance(sweep, (str, os.PathLike)):
            raise SweepError(repr(sweep), None, "not a sweep: give a shipped name, a path to a "
                             ".toml file, a dict or a Sweep")
        sweep = load(_sweep_path(sweep))
    return sweep.with_draws(samples) if samples is not None else sweep


def _check_cluster(workers, scheduler):
    """``--workers`` / ``--scheduler`` as ``wacrobot sweep`` checks them (ArgumentError)."""
    from .limits import check_process_count

    if workers is not None and scheduler is not None:
        raise ArgumentError("give workers or scheduler, not both")
    if workers is not None:
        if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
            raise ArgumentError(f"--workers must be >= 1, got {workers}")
        try:
            check_process_count("--workers", workers)
        except ValueError as exc:
            raise ArgumentError(f"{exc}; a larger cluster is reached with --scheduler") from None
    if scheduler is not None:
        from .sweep.cli import _check_scheduler_address, _check_scheduler_reachable
        try:
            _check_scheduler_address(scheduler)
        except ValueError as exc:
            raise ArgumentError(f"--scheduler {scheduler!r} is not a Dask scheduler address "
                                f"({exc}); give e.g. tcp://10.0.0.5:8786") from None
        try:
            _check_scheduler_reachable(scheduler)
        except ValueError as exc:
            raise ArgumentError(f"--scheduler {scheduler}: {exc}") from None


def run_sweep(sweep, *, engine="fmu", workers=None, scheduler=None, samples=None, resume=False,
              fmu_dir=None, fmi_version=2, out=None, progress=False,
              worker_wait=None, run_timeout=None) -> SweepResult:
    """Run a robustness sweep on Dask and return its table and summary.

    The sweep of ``wacrobot sweep FILE [options]``, from Python, with its guarantees: every
    input checked before anything is written, the output folder locked, rows written as runs
    finish, a run whose worker dies retried once, Ctrl-C keeping the finished runs.

    Parameters
    ----------
    sweep : str, path-like, dict or Sweep
        A shipped sweep name (``"mismatch"``), a sweep file, a sweep file's table as a dict
        or a Sweep (:func:`load_sweep`).
    engine : {"fmu", "native", "inprocess"}
        ``fmu``: the pythonfmu FMUs; ``native``: the native C FMUs; ``inprocess``: plant/ and
        controller/ called directly (``--engine``).
    workers : int, optional
        Local cluster of this many single-threaded worker processes (``--workers``; default:
        one per core).
    scheduler : str, optional
        Address of a running Dask scheduler, e.g. ``"tcp://10.0.0.5:8786"`` (``--scheduler``).
    samples : int, optional
        Monte Carlo draws instead of the file's ``samples`` (``--samples``).
    resume : bool
        With ``out``: keep the rows of ``out/samples.csv`` and run only the missing ones.
    fmu_dir : path-like, optional
        Folder of the FMUs, built there if missing or stale (default: :func:`fmu_cache_dir`).
    fmi_version : {2, 3} or None
        FMI version of the FMUs (3: ``engine="native"`` only; ``--fmi-version``); None as in
        :func:`run_scenario`.
    out : path-like, optional
        Output folder: if given, writes what ``wacrobot sweep FILE --out OUT`` writes
        (``samples.csv``, ``sweep.json``, ``summary.md`` and the figures). Default: the sweep
        runs in a temporary folder that is removed before returning (the working folder is
        not touched); the table and the summary text (without the figures) are returned.
    progress : bool
        A progress bar over the sweep on stderr.
    worker_wait : float, optional
        Seconds to wait while the cluster has no worker before the sweep ends with
        ``worker-lost`` rows for the runs without a result (``--worker-wait``; default
        :data:`scenarios.sweep.driver.WORKER_WAIT`, 60 s).
    run_timeout : float, optional
        Seconds any run may take before its row says ``timed-out`` and its worker is
        restarted (``--run-timeout``; 1 to 604800). Default: each run's own bound, 60 s plus
        2 ms per communication step of its scenario
        (:func:`scenarios.sweep.driver.run_time_bound`).

    Returns
    -------
    SweepResult
        ``.table`` (``samples.csv`` as a structured array), ``.summary`` (``summary.md``),
        ``.counts``, ``.interrupted`` ...

    Raises
    ------
    SweepError
        Invalid sweep file or ``samples``.
    SweepStateError, OutputError
        ``out`` holds another sweep's table, or is held by another command, or cannot be
        written; nothing in it has changed then. Also ``fmu_dir`` that cannot be used.
    FmuBuildError
        The FMUs were missing or stale and could not be built.
    SummaryError
        The runs are in ``samples.csv`` but the summary could not be written.
    ArgumentError
        Invalid ``engine``, ``workers``, ``scheduler`` or ``worker_wait``.
    OSError, TimeoutError
        The scheduler cannot be reached.

    Examples
    --------
    A grid of two second-arm masses on the native FMUs, in a local cluster of one worker:

    >>> import scenarios
    >>> result = scenarios.run_sweep({
    ...     "scenario": "wheels",
    ...     "set": {"stop_time": 2.0},
    ...     "vary": {"plant.m3": {"values": [0.5, 0.75]}}}, engine="native", workers=1)
    >>> result.counts
    {'ok': 2}
    >>> result.table.dtype.names[:3], len(result.table)
    (('sample', 'status', 'plant.m3'), 2)
    >>> result.table["plant.m3"].tolist(), result.table["status"].tolist()
    ([0.5, 0.75], ['ok', 'ok'])
    >>> print(result.summary.splitlines()[2])
    2 of 2 runs in the table (1 draws x 2 grid points, seed 0); status: ok 2, ...
    """
    from .run_output import scratch_folder
    from .sweep.output import check_folder, model_fingerprints, sweep_output

    sweep = load_sweep(sweep, samples)
    check_sweep_arguments(engine, workers, scheduler, fmu_dir)
    worker_wait = check_worker_wait(worker_wait)
    run_timeout = check_run_timeout(run_timeout)
    if engine != "inprocess":
        _fmi_version(engine == "native", fmi_version)
    # The FMUs first (built if missing or stale): their models are part of what --resume
    # checks, before anything in ``out`` is written.
    fmu_paths = None if engine == "inprocess" else _fmu_paths(
        engine == "native", fmi_version, fmu_dir, quiet=not progress)
    cluster = (workers, scheduler, worker_wait, run_timeout)
    if out is None:
        with scratch_folder("sweep") as scratch:
            result = _sweep_into(sweep, scratch / "sweep", (engine, fmu_paths), cluster,
                                 False, progress, figures=False)
        return dataclasses.replace(result, folder=None)
    # Refused at once, before anything is written, if the folder is held or does not fit.
    models = model_fingerprints(engine, fmu_paths)
    with sweep_output(out, check=lambda folder: check_folder(sweep, folder, engine, resume,
                                                             models)) as folder:
        return _sweep_into(sweep, folder, (engine, fmu_paths), cluster, resume, progress)


#: Bounds of ``--worker-wait`` [s]. Below 5 s a worker that its nanny is replacing (about
#: 1.4 s, measured) could be taken for lost; above a day the sweep has in effect no bound.
WORKER_WAIT_RANGE = (5.0, 86400.0)


def check_worker_wait(worker_wait) -> float:
    """``worker_wait`` (``--worker-wait``) as seconds, default
    :data:`scenarios.sweep.driver.WORKER_WAIT`; ArgumentError outside :data:`WORKER_WAIT_RANGE`."""
    from .sweep.driver import WORKER_WAIT

    if worker_wait is None:
        return WORKER_WAIT
    low = WORKER_WAIT_RANGE[0]
    return _seconds_in(worker_wait, "--worker-wait", WORKER_WAIT_RANGE,
                       f"how long a sweep whose cluster has no worker waits for one: below "
                       f"{low:g} s a worker being replaced (~1.4 s) could be taken for lost, "
                       "above a day there is no bound")


def _seconds_in(value, option, bounds, why) -> float:
    """``value`` as seconds if it is a number within ``bounds`` (NaN is not), else
    ArgumentError naming ``option``, the bounds and ``why`` the option exists."""
    low, high = bounds
    if isinstance(value, bool) or not isinstance(value, (int, float)) \
            or not low <= value <= high:
        raise ArgumentError(f"{option} {value!r}: give {low:g} to {high:g} seconds ({why})")
    return float(value)


#: Bounds of ``--run-timeout`` [s]: a second to a week.
RUN_TIMEOUT_RANGE = (1.0, 604800.0)


def check_run_timeout(run_timeout):
    """``run_timeout`` (``--run-timeout``) as seconds, or None (each run's own bound);
    ArgumentError outside :data:`RUN_TIMEOUT_RANGE`."""
    if run_timeout is None:
        return None
    return _seconds_in(run_timeout, "--run-timeout", RUN_TIMEOUT_RANGE,
                       "how long one run may take before it is timed out and its worker "
                       "restarted; without it each run's bound is 60 s + 2 ms per step of its "
                       "scenario")


def check_sweep_arguments(engine, workers, scheduler, fmu_dir):
    """The arguments of :func:`run_sweep` (and options of ``wacrobot sweep``) that no file
    holds, checked before anything is written or connected.

    Raises
    ------
    ArgumentError
        Unknown engine; ``workers`` not >= 1 or above the machine's limit; a ``scheduler``
        that is not a Dask address; both given.
    OutputError
        ``fmu_dir`` is a file.
    """
    from .sweep.spec import ENGINES

    if engine not in ENGINES:
        raise ArgumentError(f"engine {engine!r} is not one of {', '.join(ENGINES)}")
    _check_cluster(workers, scheduler)
    if fmu_dir is not None and Path(fmu_dir).exists() and not Path(fmu_dir).is_dir():
        raise OutputError(f"--fmu-dir {fmu_dir}: a file, not a folder")


def _sweep_into(sweep, folder, fmus, cluster, resume, progress, figures=True):
    """The sweep and its summary in ``folder`` (checked and held by the caller, or new);
    ``fmus`` is ``(engine, fmu_paths)``, ``cluster`` ``(workers, scheduler, worker_wait,
    run_timeout)``."""
    from .sweep.driver import run_sweep as drive
    from .sweep.output import SAMPLES_FILE, SUMMARY_FILE
    from .sweep.summary import import_matplotlib_in_background, write_summary

    engine, fmu_paths = fmus
    workers, scheduler, worker_wait, run_timeout = cluster
    if progress:
        where = scheduler or f"a local cluster of {workers or 'one worker per core'}"
        print(f"sweep {sweep.source}: {sweep.size} runs ({sweep.draws} draws x "
              f"{sweep.grid_size} grid points), engine {engine}, on {where} -> {folder}",
              flush=True)
    if figures:
        import_matplotlib_in_background()      # while the workers run
    outcome = drive(sweep, folder, engine=engine, fmu_paths=fmu_paths, workers=workers,
                    scheduler=scheduler, resume=resume, progress=progress, lock=False,
                    worker_wait=worker_wait, run_timeout=run_timeout)
    had_summary = (folder / SUMMARY_FILE).is_file()
    try:
        summary = write_summary(sweep, folder, figures=figures)
    except (Exception, KeyboardInterrupt) as exc:
        interrupted = isinstance(exc, KeyboardInterrupt)
        why = "interrupted" if interrupted else f"{type(exc).__name__}: {exc}".splitlines()[0]
        kept = (f"{folder / SUMMARY_FILE} and the figures are the previous ones" if had_summary
                else f"no {SUMMARY_FILE} was written")
        raise SummaryError(f"could not write the summary ({why}); {kept}; "
                           f"{folder / SAMPLES_FILE} holds the runs (--resume writes the summary "
                           "again)", interrupted=interrupted or outcome.interrupted) from None
    return SweepResult(sweep, sample_array(folder / SAMPLES_FILE),
                       Path(summary).read_text(encoding="utf-8"), dict(outcome.counts),
                       outcome.ran, outcome.skipped, outcome.wall_time, outcome.interrupted,
                       Path(folder), outcome.no_workers, outcome.scheduler_lost)


def sample_array(path):
    """``samples.csv`` as a numpy structured array (see :attr:`SweepResult.table`)."""
    import numpy as np

    from .sweep.summary import load_table
    from .sweep.table import read_rows

    columns, _ = read_rows(path)
    rows = load_table(path)
    fields = []
    for name in columns:
        values = [r[name] for r in rows]
        if name == "sample":
            fields.append((name, np.int64))
        elif name in ("status", "message") or any(isinstance(v, str) for v in values):
            width = max([len(str(v)) for v in values] + [1])
            fields.append((name, f"U{width}"))
        elif values and all(isinstance(v, bool) for v in values):
            fields.append((name, np.bool_))
        else:
            fields.append((name, np.float64))
    table = np.empty(len(rows), dtype=fields)
    for name in columns:
        table[name] = [r[name] for r in rows]
    return table
