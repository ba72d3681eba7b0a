"""``wacrobot export-cross-check DIR``: plant FMUs in the layout of the FMI cross-check repository.

For every plant FMU given and every FMI type it supports (``cs``, ``me``), this writes::

    DIR/fmus/<2.0|3.0>/<cs|me>/<platform>/<tool>/<tool version>/<Model>/   (each platform)
        <Model>.fmu        the FMU as given
        <Model>_in.csv     the torques tau1, tau2 at every communication point
        <Model>_ref.csv    the plant outputs, integrated with the independent reference model
        <Model>_ref.opt    StartTime, StopTime, StepSize, RelTol
        ReadMe.md          what the experiment is and how the reference was made

The experiment is what the FMU's own defaults and the input file define: no start value is
changed (a cross-check importer sets none), so the reference is integrated from the initial state
and parameters the model description declares; the torques are smooth laws sampled at every
communication point and written as a step function (:func:`write_held_inputs`), so every kind of
importer applies the held values the reference used. The reference comes from
:mod:`scenarios.verification.make_reference` (sympy-derived equations, DOP853 at 1e-12, the
torques held over each step as a co-simulation FMU sees them).

``fmpy.cross_check.validate_vendor_repo.validate_repo`` checks such a folder and
``python -m fmpy.cross_check --simulate --fmus_dir DIR`` runs it. An FMI 3.0 FMU goes under
``fmus/3.0/`` with FMI 3.0's platform folders (``x86_64-linux``, ``x86_64-windows``); fmpy
0.3.32's repository tools skip ``3.0`` (they know 1.0 and 2.0), its per-model validator
``validate_test_fmu`` checks such a folder all the same.
"""
from __future__ import annotations

import json
import math
import re
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..engine.stepper import FmuContractError
from ..input_files import missing_file_reason
from .cases import CASE_PARAMETERS, INITIAL_NAMES, INPUTS, SIGNALS, TorqueLaw
from .traces import write_trace

__all__ = ["DEFAULT_TAU1", "DEFAULT_TAU2", "DEFAULT_STEP", "ExportedModel", "plant_defaults",
           "runner_step", "export_cross_check"]

#: The torques of the exported experiment (smooth, zero at t = 0) [N.m, Hz].
DEFAULT_TAU1 = TorqueLaw(amplitude=0.02, frequency=0.5)
DEFAULT_TAU2 = TorqueLaw(amplitude=0.1, frequency=1.0)
#: Communication step [s] when the FMU declares no DefaultExperiment stepSize.
DEFAULT_STEP = 1e-2
#: The cross-check asks for at most this many samples; fmpy's runner doubles the step to get there.
MAX_SAMPLES = 1000
#: Relative tolerance for a model-exchange importer's integrator. The run from the upright is
#: chaotic (an e-fold every 0.06 s): fmpy's CVode at 1e-6 leaves the cross-check band, at 1e-8
#: it stays inside; 1e-10 leaves a margin.
REL_TOL = 1e-10
FMI_TYPES = ("cs", "me")
#: The binary platforms of the cross-check layout (FMI 2.0 folder names) an FMU can be exported
#: for: each one the FMU carries a binary for gets its own folder.
CROSS_CHECK_PLATFORMS = ("linux64", "win64", "darwin64")
#: The same platforms' folder names in FMI 3.0 (its platform tuples).
FMI3_PLATFORM_FOLDERS = {"linux64": "x86_64-linux", "win64": "x86_64-windows",
                         "darwin64": "x86_64-darwin"}
_SAFE = re.compile(r"[^A-Za-z0-9_.\-]+")


@dataclass(frozen=True)
class ExportedModel:
    """One exported model folder."""

    fmu: Path
    fmi_type: str
    folder: Path


def _read(fmu):
    from fmpy import read_model_description

    fmu = Path(fmu)
    if missing_file_reason(fmu):
        raise FileNotFoundError(f"FMU {fmu}: {missing_file_reason(fmu)}")
    try:
        md = read_model_description(str(fmu))
    except Exception as exc:
        raise FmuContractError(f"{fmu.name} is not a readable FMU: {exc}") from None
    if md.fmiVersion not in ("2.0", "3.0"):
        raise FmuContractError(f"{fmu.name} is FMI {md.fmiVersion}; the export is for FMI 2.0 "
                               "and 3.0")
    return md


def _platform_folder(md, platform: str) -> str:
    """The cross-check platform folder of ``platform`` (FMI 2.0 name) for this FMU's version."""
    return FMI3_PLATFORM_FOLDERS[platform] if md.fmiVersion == "3.0" else platform


def plant_defaults(md) -> dict:
    """The FMU's own start values of the initial state and of the case parameters.

    Raises
    ------
    FmuContractError
        Not a plant FMU (a contract input, output or initial-state parameter is missing).
    """
    variables = {v.name: v for v in md.modelVariables}
    missing = [n for n in INPUTS if getattr(variables.get(n), "causality", None) != "input"]
    missing += [n for n in SIGNALS if getattr(variables.get(n), "causality", None) != "output"]
    missing += [n for n in INITIAL_NAMES if n not in variables]
    if missing:
        raise FmuContractError(f"{md.modelName} is not a WAcrobot plant FMU: it lacks "
                               f"{', '.join(missing)}")
    values = {}
    for name in INITIAL_NAMES + CASE_PARAMETERS:
        v = variables.get(name)
        if v is None or v.start is None:
            continue
        if v.type == "Boolean":
            values[name] = str(v.start).lower() in ("true", "1")
        else:
            values[name] = float(v.start)
    return values


def runner_step(md, start_time, stop_time) -> float:
    """The communication step a cross-check runner uses for this FMU and run.

    ``python -m fmpy.cross_check`` simulates a co-simulation FMU with ``fmpy.simulate_fmu``,
    whose step is the DefaultExperiment ``stepSize`` doubled until the run has at most
    :data:`MAX_SAMPLES` steps (``_ref.opt``'s StepSize is used for model exchange only). The
    reference is integrated on exactly that grid, so runner and reference do the same experiment.
    """
    h = _default_step(md)
    while (stop_time - start_time) / h > MAX_SAMPLES:
        h *= 2
    return h


def _tool(md, tool, tool_version):
    """Tool and version folder names: from ``generationTool`` ("PythonFMU 0.7.0"), else
    ``wacrobot`` and the model's version."""
    generated = (md.generationTool or "").split()
    name = tool or (generated[0] if generated else "wacrobot")
    if tool_version is None:
        if len(generated) > 1 and generated[1][:1].isdigit():
            tool_version = generated[1]
        else:
            tool_version = md.version or "unknown"
    return _SAFE.sub("_", name), _SAFE.sub("_", str(tool_version))


def write_held_inputs(path, trace):
    """The torques as a step function: each value from its communication point to the next.

    Each inner communication point t_k appears twice, with the value held up to it and the
    value from it on (the cross-check CSV's way to write a discontinuity), so an importer that
    interpolates the file linearly, a co-simulation FMU and a model-exchange integrator (an
    input event at every t_k) all apply exactly the held torques the reference used.
    """
    times = np.asarray(trace["time"], float)
    values = np.column_stack([np.asarray(trace[n], float) for n in INPUTS])
    with open(path, "w", newline="") as f:
        f.write(",".join(f'"{n}"' for n in ("time",) + INPUTS) + "\n")
        for k, t in enumerate(times):
            if 0 < k:
                f.write(",".join(repr(float(v)) for v in (t, *values[k - 1])) + "\n")
            if k < len(times) - 1 or k == 0:
                f.write(",".join(repr(float(v)) for v in (t, *values[k])) + "\n")


def _readme(model, fmi_type, case, md, tool, version) -> str:
    applied = ("held over each communication step (each inner point is listed twice, before "
               "and after the jump)")
    params = ", ".join(f"{k} = {v!r}" for k, v in case.parameters.items())
    initial = ", ".join(f"{k} = {v!r}" for k, v in case.initial.items())
    tau1, tau2 = (f"{s.offset:g} + {s.amplitude:g} sin(2 pi {s.frequency:g} t + {s.phase:g}) N.m"
                  for s in (case.tau1, case.tau2))
    return f"""# {model} ({fmi_type.upper()}, FMI {md.fmiVersion})

{md.description or md.modelName}

Exported by `wacrobot export-cross-check` (generation tool: {tool} {version}).

## Experiment

Start time 0 s, stop time {case.stop_time:g} s, communication step {case.step:g} s
(see `{model}_ref.opt`; the step is the FMU's DefaultExperiment step doubled until the run
has at most {MAX_SAMPLES} steps, which is the step fmpy's cross-check runner uses). No start
value is changed: the FMU's defaults apply ({initial}; {params}).

Inputs (`{model}_in.csv`, {applied}):

- `tau1` = {tau1}
- `tau2` = {tau2}

## Reference

`{model}_ref.csv` holds the outputs {', '.join(SIGNALS)} at every communication point,
integrated with an independent model (equations derived with sympy from the geometry and
the energies, not from the FMU's code) by scipy's DOP853 at rtol = atol = 1e-12, restarted at
every communication point with the torques of that point held over the step.
"""


def _has_binary(names, identifier: str, platform: str) -> bool:
    """Does an FMU with the archive members ``names`` carry ``identifier``'s binary for
    ``platform``?"""
    return any(n.startswith(f"binaries/{platform}/{identifier}.") for n in names)


def _requested_platforms(fmi_types, platforms, platform) -> tuple:
    """The platforms asked for (maybe none); ValueError on an unknown FMI type or platform."""
    unknown = set(fmi_types) - set(FMI_TYPES)
    if unknown:
        raise ValueError(f"unknown FMI type(s) {sorted(unknown)}; known: cs, me")
    requested = tuple(platforms or ()) + ((platform,) if platform else ())
    unknown = set(requested) - set(CROSS_CHECK_PLATFORMS)
    if unknown:
        raise ValueError(f"unknown platform(s) {sorted(unknown)}; known: "
                         f"{', '.join(CROSS_CHECK_PLATFORMS)}")
    return requested


def _default_step(md) -> float:
    """The FMU's DefaultExperiment ``stepSize`` [s], else :data:`DEFAULT_STEP`."""
    experiment = md.defaultExperiment
    return (float(experiment.stepSize) if experiment is not None and experiment.stepSize
            else DEFAULT_STEP)


def _experiment_grid(md, step_size, stop_time) -> tuple[float, float]:
    """(step, stop time) [s] of the experiment, or a ValueError naming the option the user gave
    (``--step-size``, ``--stop-time``) and its bound in seconds.

    The stop time is at most :data:`~.cases.MAX_CASE_STEPS` of the FMU's own steps (the
    reference is integrated at least that finely, twice) and, without ``--step-size``, a whole
    number of the steps fmpy's cross-check runner takes for it (:func:`runner_step`): a stop
    time far beyond the FMU's step made the runner's step grow to hours, and the refusal named
    only that step.
    """
    from .cases import MAX_CASE_STEPS

    own = _default_step(md)
    stop = stop_time
    if stop is None:
        stop = (float(md.defaultExperiment.stopTime) if md.defaultExperiment is not None
                and md.defaultExperiment.stopTime is not None else 5.0)
        stop_words = f"the FMU's default stop time {stop:g} s"
    else:
        stop = float(stop)
        stop_words = f"--stop-time {stop:g} s"
        longest = MAX_CASE_STEPS * own
        if not (math.isfinite(stop) and 0.0 < stop <= longest):
            raise ValueError(
                f"--stop-time {stop:g} s: give a time > 0 s and at most {longest:g} s "
                f"({MAX_CASE_STEPS:,} of the FMU's {own:g} s steps; the reference is "
                "integrated at least that finely)")
    if step_size is None:
        step = runner_step(md, 0.0, stop)
        n = stop / step
        if abs(n - round(n)) > 1e-9 * max(1.0, n) or round(n) < 1:
            below = math.floor(n + 1e-9) * step
            nearest = (f"{below:.12g} s or {below + step:.12g} s" if below > 0.0
                       else f"{step:.12g} s")
            raise ValueError(
                f"--stop-time {stop:g} s is not a whole number of the steps fmpy's cross-check "
                f"runner takes for it, {step:g} s (the FMU's {own:g} s doubled until at most "
                f"{MAX_SAMPLES} steps): give {nearest}, or a --step-size that divides it")
        return step, stop
    step = float(step_size)
    if not (math.isfinite(step) and step > 0.0):
        raise ValueError(f"--step-size {step:g} s: give a step > 0 s")
    if step > stop:
        raise ValueError(f"--step-size {step:g} s is longer than {stop_words} "
                         f"(it must be <= {stop:g} s)")
    n = stop / step
    if n > MAX_CASE_STEPS:
        shown = f"{n:,.0f}" if n < 1e15 else f"{n:.3g}"
        raise ValueError(f"--step-size {step:g} s makes {shown} steps of {stop_words}: at "
                         f"most {MAX_CASE_STEPS:,} (it must be >= {stop / MAX_CASE_STEPS:g} s)")
    if abs(n - round(n)) > 1e-9 * max(1.0, n):
        raise ValueError(f"--step-size {step:g} s does not divide {stop_words} into whole "
                         "steps")
    return step, stop


def _experiment(model: str, md, step_size, stop_time, tau1: TorqueLaw, tau2: TorqueLaw) -> dict:
    """The case definition of ``model``'s experiment: its defaults, the torques, the grid."""
    defaults = plant_defaults(md)
    step, stop = _experiment_grid(md, step_size, stop_time)
    return dict(name=model, description=f"cross-check experiment of {model}",
                initial={k: v for k, v in defaults.items() if k in INITIAL_NAMES},
                parameters={k: v for k, v in defaults.items() if k not in INITIAL_NAMES},
                tau1=tau1.as_dict(), tau2=tau2.as_dict(), step=step, stop_time=stop)


def _export_targets(fmu: Path, md, fmi_types, requested: tuple):
    """The FMI types the FMU offers of ``fmi_types`` and the platforms to write them for.

    Without ``requested`` platforms: every one the FMU carries all wanted binaries for, else
    this machine's. FmuContractError if the FMU offers none of the types or lacks a binary.
    """
    import zipfile

    import fmpy

    with zipfile.ZipFile(fmu) as z:
        names = z.namelist()
    interfaces = {"cs": md.coSimulation, "me": md.modelExchange}
    wanted = [t for t in fmi_types if interfaces[t] is not None]
    if not wanted:
        raise FmuContractError(f"{fmu.name} offers none of the FMI types "
                               f"{', '.join(fmi_types)}")
    targets = requested or tuple(
        p for p in CROSS_CHECK_PLATFORMS
        if all(_has_binary(names, interfaces[t].modelIdentifier, _platform_folder(md, p))
               for t in wanted))
    if not targets:   # no binary at all: name this machine's platform
        targets = (fmpy.platform,)
    for fmi_type in wanted:
        for platform in targets:
            if not _has_binary(names, interfaces[fmi_type].modelIdentifier,
                               _platform_folder(md, platform)):
                raise FmuContractError(
                    f"{fmu.name} has no {platform} binary for "
                    f"{interfaces[fmi_type].modelIdentifier} ({fmi_type})")
    return wanted, targets


@dataclass(frozen=True)
class _PendingModel:
    """A model folder to write: the FMU, its interface, its experiment and reference trace."""

    fmu: Path
    fmi_type: str
    folder: Path
    model: str
    case: object
    md: object
    tool_name: str
    version: str
    reference: object


def _check_folders(pending: list[_PendingModel]) -> None:
    """Every folder once, and each new or written by this command earlier (its marker)."""
    from ..run_output import check_own_folder

    folders = [item.folder for item in pending]
    for folder in folders:
        if folders.count(folder) > 1:
            raise ValueError(f"two FMUs would be exported to {folder}: give one FMU per "
                             "model, tool and version")
        check_own_folder(folder, EXPORT_COMMAND)


def _write_model(item: _PendingModel) -> ExportedModel:
    """Write one model folder: marker, FMU, reference, held inputs, options, ReadMe."""
    from ..run_output import write_marker

    folder, model, case = item.folder, item.model, item.case
    folder.mkdir(parents=True, exist_ok=True)
    write_marker(folder, EXPORT_COMMAND)
    shutil.copyfile(item.fmu, folder / f"{model}.fmu")
    write_trace(folder / f"{model}_ref.csv", item.reference, columns=SIGNALS)
    write_held_inputs(folder / f"{model}_in.csv", item.reference)
    (folder / f"{model}_ref.opt").write_text(
        f"StartTime,0.0\nStopTime,{case.stop_time!r}\nStepSize,{case.step!r}\n"
        f"RelTol,{REL_TOL!r}\n", encoding="utf-8")
    (folder / "ReadMe.md").write_text(_readme(model, item.fmi_type, case, item.md,
                                              item.tool_name, item.version), encoding="utf-8")
    return ExportedModel(item.fmu, item.fmi_type, folder)


def export_cross_check(out_dir, fmus, fmi_types=FMI_TYPES, tool=None, tool_version=None,
                       step_size=None, stop_time=None, tau1=DEFAULT_TAU1,
                       tau2=DEFAULT_TAU2, platform=None, platforms=None) -> list:
    """Write ``fmus`` in the cross-check layout below ``out_dir``; return what was exported.

    Parameters
    ----------
    out_dir : path
        The repository root (``fmus/2.0/...`` is created below it).
    fmus : sequence of path
        Plant FMUs (any build: Python, native; CS, ME or both).
    fmi_types : sequence of {"cs", "me"}
        Which interfaces to export, where the FMU has them.
    tool, tool_version : str, optional
        Folder names; default: the FMU's ``generationTool`` (name, version).
    step_size : float, optional
        Communication step of the experiment [s]; default: :func:`runner_step` (what fmpy's
        cross-check runner will use; another step makes the runner's experiment differ).
    stop_time : float, optional
        Default: the FMU's DefaultExperiment stop time, else 5 s.
    tau1, tau2 : TorqueLaw
        The input torques.
    platforms : sequence of str, optional
        The platform folders to write (of :data:`CROSS_CHECK_PLATFORMS`), each needing the
        FMU's binary for it. Default: every one the FMU carries a binary for (a native FMU
        built with mingw-w64: ``linux64`` and ``win64``), the same files in each.
    platform : str, optional
        One platform (the older form of ``platforms``).

    Returns
    -------
    list of ExportedModel

    Raises
    ------
    FileNotFoundError, FmuContractError, ValueError
        A missing or unreadable FMU, not a plant FMU, no binary for the platform, or an
        experiment that does not divide into whole steps.
    """
    from .make_reference import lagrangian_model, prepare_case, reference_trace

    requested = _requested_platforms(fmi_types, platforms, platform)
    out_dir = _check_root(out_dir)
    pending: list[_PendingModel] = []
    references: dict = {}
    for fmu in fmus:
        fmu = Path(fmu)
        md = _read(fmu)
        model = _SAFE.sub("_", fmu.stem)
        definition = _experiment(model, md, step_size, stop_time, tau1, tau2)
        case, _ = prepare_case(definition)
        wanted, targets = _export_targets(fmu, md, fmi_types, requested)
        # FMUs with the same defaults share the experiment: integrate it once.
        key = json.dumps(dict(definition, name=""), sort_keys=True)
        if key not in references:
            references[key] = reference_trace(lagrangian_model(case), case)
        tool_name, version = _tool(md, tool, tool_version)
        for fmi_type, target in ((t, p) for t in wanted for p in targets):
            folder = (out_dir / "fmus" / md.fmiVersion / fmi_type / _platform_folder(md, target)
                      / tool_name / version / model)
            pending.append(_PendingModel(fmu, fmi_type, folder, model, case, md, tool_name,
                                         version, references[key]))
    # Only a model folder this command wrote earlier (its marker proves it) is replaced; all are
    # checked before the first is written, so a refusal leaves DIR as it was.
    _check_folders(pending)
    return [_write_model(item) for item in pending]


#: The command the marker of an exported model folder names.
EXPORT_COMMAND = "wacrobot export-cross-check"


def _check_root(out_dir) -> Path:
    """The repository root ``out_dir``: any folder of the user's (a clone of the cross-check
    repository), but not a folder another wacrobot command made (a run's, a sweep's: the
    models would be mixed into its results) and not a file (OutputError, before anything is
    computed or written)."""
    from ..run_output import OutputError, check_out_argument, folder_owner

    out_dir = check_out_argument(out_dir, "DIR")
    if out_dir.exists() and not out_dir.is_dir():
        raise OutputError(f"{out_dir}: a file, not a folder; give the repository root")
    owner = folder_owner(out_dir) if out_dir.is_dir() else None
    if owner is not None and owner != EXPORT_COMMAND:
        raise OutputError(f"{out_dir} holds the results of {owner}: the cross-check models "
                          "are not written into it; give the repository root")
    return out_dir

