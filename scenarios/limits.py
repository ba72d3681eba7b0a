"""Size and time of a run, estimated before anything runs; absurd requests are refused.

A run keeps every row in memory (the figures, the animation and the metrics need the whole
trace) and streams them to ``result.csv`` as it goes. :func:`estimate` gives steps, rows,
memory, CSV size and wall time from the scenario alone; :func:`check_run_size` refuses a run
above :data:`MAX_STEPS` (``--allow-large-run`` overrides) and, always, one whose result buffer
would not fit in the machine's memory.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass

from plant.errors import WAcrobotError

__all__ = ["RunEstimate", "RunTooLarge", "estimate", "check_run_size", "check_fmu", "check_ssp",
           "check_process_count", "usable_cores", "MAX_STEPS", "PROCESSES_PER_CORE",
           "STEP_US", "CSV_BYTES_PER_VALUE", "OVERRIDE_FLAG"]

#: Most communication steps a run may take without ``--allow-large-run``: 1e6 is 1000 s at the
#: default 1 ms, about 200 MB of rows in memory, 0.5 GB of CSV and one to two minutes.
MAX_STEPS = 1_000_000
#: The flag that lifts :data:`MAX_STEPS`.
OVERRIDE_FLAG = "--allow-large-run"
#: Wall time per communication step through the two FMUs [us] used for the estimate: the
#: measured ~50-60 us (README) rounded up for a shared, slower machine.
STEP_US = 80.0
#: Bytes per value in result.csv (%.17g plus a comma).
CSV_BYTES_PER_VALUE = 23
#: Most local worker processes per core a command may start (``run --jobs``, ``sweep
#: --workers``): more only share the same cores, and each costs a Python process (~100 MB with
#: the FMUs); a mistyped 1000000 would otherwise start processes until the machine runs out
#: of memory.
PROCESSES_PER_CORE = 4


class RunTooLarge(WAcrobotError, ValueError):
    """A run refused before it started; the message has the numbers and the override."""


@dataclass(frozen=True)
class RunEstimate:
    """What a run needs, from its timing alone."""

    steps: int
    rows: int
    columns: int
    memory_bytes: int
    csv_bytes: int
    seconds: float

    def describe(self) -> str:
        return (f"{self.steps:,} steps, {self.rows:,} rows x {self.columns} columns: "
                f"~{_size(self.memory_bytes)} in memory, ~{_size(self.csv_bytes)} of CSV, "
                f"~{_duration(self.seconds)}")


def estimate(scenario, columns=None) -> RunEstimate:
    """Steps, rows, memory [bytes], CSV size [bytes] and wall time [s] of ``scenario``."""
    from .results import ERROR_COLUMNS, RESULT_COLUMNS

    steps = int(round((scenario.stop_time - scenario.start_time) / scenario.step))
    rows = steps + 1
    recorded = len(RESULT_COLUMNS) if columns is None else int(columns)
    csv_columns = recorded + len(ERROR_COLUMNS)
    # The master's rows, the reference table (4 columns) and the time vector, in doubles.
    memory = rows * (recorded + 4 + 1) * 8
    return RunEstimate(steps, rows, csv_columns, memory, rows * csv_columns * CSV_BYTES_PER_VALUE,
                       steps * STEP_US * 1e-6)


def check_run_size(scenario, allow_large=False, options=None) -> RunEstimate:
    """Refuse ``scenario`` if it is too large to run; return its estimate otherwise.

    Parameters
    ----------
    scenario : Scenario
    allow_large : bool
        Lift :data:`MAX_STEPS` (``--allow-large-run``).
    options : dict, optional
        The command-line option that gave the step or the stop time (``{"stop_time":
        "--stop-time"}``): the message then starts with that option and its value and states
        its bound, not only the number of steps the user did not give.

    Raises
    ------
    RunTooLarge
        Above :data:`MAX_STEPS` steps unless ``allow_large``; always when the rows would not
        fit in the available memory. The message states the largest stop time at this step
        and the smallest step for this stop time (or the one of the given option).
    """
    est = estimate(scenario)
    what = f"scenario {scenario.name}: {est.describe()}"
    options = options or {}
    if "stop_time" in options:
        what = f"{options['stop_time']} {scenario.stop_time:g} s: {what}"
    elif "step" in options:
        what = f"{options['step']} {scenario.step:g} s: {what}"
    if est.steps > MAX_STEPS and not allow_large:
        raise RunTooLarge(f"{what}; more than {MAX_STEPS:,} steps needs {OVERRIDE_FLAG} "
                          f"(or give {_within(scenario, MAX_STEPS, options)})")
    available = _available_memory()
    if available is not None and est.memory_bytes > 0.8 * available:
        steps = max(1, int(0.8 * available / (est.memory_bytes / est.rows)) - 1)
        raise RunTooLarge(f"{what}; only ~{_size(available)} of memory is available, even "
                          f"{OVERRIDE_FLAG} cannot run it: give "
                          f"{_within(scenario, steps, options)}")
    return est


def _within(scenario, steps: int, options: dict) -> str:
    """The stop time and step bounds of a run of at most ``steps`` steps, in words, for the
    given option only when there is one."""
    start, stop, step = scenario.start_time, scenario.stop_time, scenario.step
    latest = f"at most {shown_bound(start + steps * step):g} s at the step {step:g} s"
    finest = (f"at least {shown_bound((stop - start) / steps, up=True):g} s for the run "
              f"{start:g}..{stop:g} s")
    if "stop_time" in options:
        return f"{options['stop_time']} {latest}"
    if "step" in options:
        return f"{options['step']} {finest}"
    return f"a stop_time {latest} or a step {finest}"


def shown_bound(value: float, up: bool = False, digits: int = 6) -> float:
    """``value`` rounded to ``digits`` significant digits towards the inside of its bound (down
    for an upper bound, ``up`` for a lower one), so that the bound a message shows holds."""
    if not (math.isfinite(value) and value != 0.0):
        return value
    scale = 10.0 ** (math.floor(math.log10(abs(value))) - digits + 1)
    return (math.ceil if up else math.floor)(value / scale) * scale


def _available_memory():
    """Bytes of memory available to a new allocation (Linux: MemAvailable), or None."""
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def _size(n) -> str:
    for unit in ("B", "kB", "MB", "GB", "TB", "PB"):
        if n < 1000 or unit == "PB":
            return f"{n:.3g} {unit}"
        n /= 1000.0
    return f"{n:.3g} PB"   # pragma: no cover


def _duration(seconds) -> str:
    if seconds < 120:
        return f"{seconds:.3g} s"
    if seconds < 7200:
        return f"{seconds / 60:.3g} min"
    hours = seconds / 3600
    return f"{hours:.3g} h" if hours < 48 or not math.isfinite(hours) else f"{hours / 24:.3g} days"


def usable_cores() -> int:
    """Cores this process may run on (its CPU affinity where the OS has one), at least 1."""
    if hasattr(os, "sched_getaffinity"):
        return max(1, len(os.sched_getaffinity(0)))
    return max(1, os.cpu_count() or 1)


def check_process_count(option, count) -> int:
    """``count`` if a command may start that many local worker processes, else ValueError.

    Parameters
    ----------
    option : str
        The option that asked for them (``--jobs``), named in the message.
    count : int
        Processes asked for; at most :data:`PROCESSES_PER_CORE` per usable core.
    """
    cores = usable_cores()
    most = PROCESSES_PER_CORE * cores
    if count > most:
        raise ValueError(f"{option} {count} is more than {most} local processes "
                         f"({PROCESSES_PER_CORE} per core, {cores} core"
                         f"{'s' if cores != 1 else ''} here)")
    return count


def check_fmu(path, model_name, required=(), native=False, fmi_version=None):
    """Prove that ``path`` is a readable co-simulation FMU of ``model_name`` before use.

    ``native=True`` also requires a native C FMU, not one made by pythonfmu (``--native`` must
    not run the Python FMUs of a folder under the native name). ``fmi_version`` (2 or 3), if
    given, requires that FMI version (``--fmi-version 3`` must not run FMI 2.0 FMUs of a folder
    given with ``--fmu-dir``, nor the reverse).

    Raises
    ------
    ValueError
        Naming the file and what is wrong with it (missing, empty, not a zip archive, no or an
        unreadable modelDescription.xml, another model, no co-simulation interface, missing
        variables).
    """
    import zipfile
    from pathlib import Path

    from .input_files import missing_file_reason

    path = Path(path)
    reason = missing_file_reason(path)
    if reason:
        raise ValueError(f"FMU {path}: {reason}")
    if path.stat().st_size == 0:
        raise ValueError(f"FMU {path}: the file is empty (rebuild it with `wacrobot build`)")
    if not zipfile.is_zipfile(path):
        raise ValueError(f"FMU {path}: not an FMU (not a zip archive)")
    try:
        from fmpy import read_model_description
        md = read_model_description(str(path))
    except Exception as exc:   # fmpy raises many kinds for broken archives
        raise ValueError(f"FMU {path}: unreadable modelDescription.xml "
                         f"({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''})"
                         ) from None
    if md.modelName != model_name:
        raise ValueError(f"FMU {path}: contains the model {md.modelName!r}, expected "
                         f"{model_name!r}")
    if md.coSimulation is None:
        raise ValueError(f"FMU {path}: has no co-simulation interface")
    tool = md.generationTool or ""
    if native and tool.startswith("PythonFMU"):
        raise ValueError(f"FMU {path}: made by {tool}, not a native C FMU (build those with "
                         "`wacrobot build --native`)")
    if fmi_version is not None and not str(md.fmiVersion).startswith(str(fmi_version)):
        raise ValueError(f"FMU {path}: is an FMI {md.fmiVersion} FMU, --fmi-version "
                         f"{fmi_version} asks for FMI {fmi_version}.0 (build those with "
                         f"`wacrobot build --native --fmi-version {fmi_version}`)")
    names = {v.name for v in md.modelVariables}
    missing = [n for n in required if n not in names]
    if missing:
        raise ValueError(f"FMU {path}: lacks the variables {', '.join(missing)}")
    check_pythonfmu_contents(path)
    return md


def check_pythonfmu_contents(path):
    """Prove a pythonfmu FMU holds what its binary will import, before anything loads it.

    pythonfmu's binary imports the module ``resources/slavemodule.txt`` names; when that file
    (or code it imports from the FMU) is missing, the import fails inside the binary and the
    host process dies (SIGSEGV, no message). So: the named module must be in ``resources/``, and
    for a wacrobot build every file its build fingerprint lists must be there with the digest
    recorded at build time. Other FMUs (native, other tools) pass.

    Raises
    ------
    ValueError
        Naming the FMU and the missing or changed file.
    """
    import hashlib
    import json
    import zipfile

    with zipfile.ZipFile(path) as archive:
        names = set(archive.namelist())
        if "resources/slavemodule.txt" not in names:
            return
        module = archive.read("resources/slavemodule.txt").decode("utf-8", "replace").strip()
        if not module.isidentifier():
            raise ValueError(f"FMU {path}: resources/slavemodule.txt names no Python module "
                             f"({module[:40]!r}): pythonfmu could not load it")
        if f"resources/{module}.py" not in names:
            raise ValueError(f"FMU {path}: a pythonfmu FMU without its slave module "
                             f"resources/{module}.py (loading it would crash the process); "
                             "rebuild it with `wacrobot build`")
        if "resources/wacrobot_fingerprint.json" not in names:
            return
        try:
            record = json.loads(archive.read("resources/wacrobot_fingerprint.json"))
            expected = {f"resources/{record['script']['module']}.py": record["script"]["sha256"]}
            for package, manifest in record["packages"].items():
                for relative, digest in manifest.items():
                    expected[f"resources/{package}/{relative}"] = digest
        except (ValueError, KeyError, TypeError, AttributeError):
            raise ValueError(f"FMU {path}: resources/wacrobot_fingerprint.json is damaged; "
                             "rebuild the FMU with `wacrobot build`") from None
        for member, digest in sorted(expected.items()):
            if member not in names:
                raise ValueError(f"FMU {path}: lacks {member}, which its build bundled "
                                 "(loading it would crash the process); rebuild it with "
                                 "`wacrobot build`")
            if hashlib.sha256(archive.read(member)).hexdigest() != digest:
                raise ValueError(f"FMU {path}: {member} differs from the file its build "
                                 "bundled (edited inside the FMU); rebuild it with "
                                 "`wacrobot build`")


def check_ssp(path, models):
    """Prove that ``path`` is an SSP archive with ``SystemStructure.ssd`` and every FMU of
    ``models`` (model names, stored as ``resources/<model>.fmu``) before use.

    Raises
    ------
    ValueError
        Naming the archive and what is missing or broken (the broken FMU by name).
    """
    import zipfile
    from pathlib import Path

    from .input_files import missing_file_reason
    from .run_output import scratch_folder

    path = Path(path)
    reason = missing_file_reason(path)
    if reason:
        raise ValueError(f"SSP {path}: {reason}")
    if not zipfile.is_zipfile(path):
        raise ValueError(f"SSP {path}: not an SSP archive (not a zip file)")
    try:
        with zipfile.ZipFile(path) as archive:
            names = set(archive.namelist())
            if "SystemStructure.ssd" not in names:
                raise ValueError(f"SSP {path}: no SystemStructure.ssd")
            missing = [m for m in models if f"resources/{m}.fmu" not in names]
            if missing:
                raise ValueError(f"SSP {path}: lacks resources/{missing[0]}.fmu"
                                 + (f" (and {len(missing) - 1} more)" if len(missing) > 1 else ""))
            with scratch_folder("sspcheck") as tmp:
                for model in models:
                    target = tmp / f"{model}.fmu"
                    target.write_bytes(archive.read(f"resources/{model}.fmu"))
                    try:
                        check_fmu(target, model)
                    except ValueError as exc:
                        raise ValueError(f"SSP {path}: resources/{model}.fmu is broken: "
                                         f"{str(exc).split(': ', 1)[-1]}") from None
            bad = archive.testzip()
            if bad is not None:
                raise ValueError(f"SSP {path}: member {bad} is corrupt (CRC mismatch)")
    except (zipfile.BadZipFile, EOFError, OSError) as exc:
        raise ValueError(f"SSP {path}: damaged archive ({exc})") from None
