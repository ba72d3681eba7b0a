"""``wacrobot export-closed-loop``: the controlled robot as one co-simulation FMU.

The native reference source, controller and plant FMUs of a scenario (and the small
wheel-errors FMU) go into one FMU made with FMPy's container (``fmpy.container_fmu``: a Rust
binary for linux64, win64 and darwin64 that steps FMI 2.0/3.0 co-simulation FMUs inside one
FMU; it transfers the connections after each internal step of all parts, and reads an output
from its part when the host reads it). The parts are wired as
``wacrobot export-ssp`` wires them (:func:`scenarios.interop.ssp.connections`, one home for the
three-FMU loop), with the scenario's start values (:func:`scenarios.interop.ssp.
component_start_values`) and, in the dynamic mode, the plan inside the reference FMU
(:func:`scenarios.interop.ssp.reference_with_plan`).

Interface (one variable table, :func:`interface`):

* outputs: the ``result.csv`` columns the master records, from the same part variables
  (:func:`scenarios.runner.recorded_signals`): the plant states, ``x``, ``theta3_abs``,
  ``energy``, the references, the calculated references, the torques (read at the plant's inputs:
  the torque applied over the next step), ``tau2_eq``; in the dynamic mode the plan too; and
  the tracking errors (:data:`scenarios.results.ERROR_COLUMNS`): the arms' from the controller,
  which computes them with its calculated references, the wheel's from a fourth part,
  ``WAcrobotWheelErrors`` (:data:`ERRORS_PART`; direct feedthrough of the plant's ``x``,
  ``omega1`` and the reference's ``x_ref``, ``v_ref``, so that they are those of t_k), which
  shares ``plant.l1`` with the plant;
* parameters: the trajectories ``wheel_*`` and ``arm_*`` (reference), ``tracked_arm``
  (controller), the plant's start state ``theta1_start .. omega3_start``, the plant's physical
  parameters as ``plant.<name>`` and the controller's design parameters as ``controller.<name>``
  (the ``[plant]`` and ``[controller]`` tables of a scenario file), each with the part's unit
  and description and the scenario's value as start value. In the dynamic mode everything the
  embedded plan was computed from is a constant (only ``plant.*`` stays tunable).

Coupling: the container steps Jacobi with a fixed internal step (the scenario's, or ``--step``):
all parts step from t_k on the values transferred after the previous step, so the controller's
torque reaches the plant one step late, exactly as ``wacrobot run --coupling jacobi``.

FMPy's container has traps, measured with FMPy 0.3.32 (:data:`PROVEN_FMPY`) and guarded by
``tests/test_closed_loop_fmu.py``:

* the connections' variable types must be FMI 3.0 names (``Float64``, ``Int32``) even between
  FMI 2.0 parts, or the container fails to instantiate ("unknown variant `Real`");
* the container gives variable i of its list the value reference i + 1 (0 is ``time``), so the
  model description must list ``time`` first and the rest in the list's order, or outputs and
  parameters come out silently swapped (:func:`container_configuration` builds both from one
  list);
* ``parallelDoStep=True`` aborts the whole host process;
* ``create_container_fmu`` deletes its work folder first (and fails if it does not exist): it
  only ever gets a fresh private temporary folder here;
* a communication step must be a whole multiple of the internal step: any other ``doStep``
  returns an error ("must be an even multiple of fixedStepSize").
"""
from __future__ import annotations

import copy
import hashlib
import sys
import uuid
from dataclasses import dataclass
from pathlib import Path

from plant.errors import WAcrobotError

__all__ = ["DEFAULT_OUT", "PROVEN_FMPY", "FMI_VERSIONS", "ClosedLoopError", "Signal",
           "interface", "container_configuration", "export_closed_loop", "register"]

DEFAULT_OUT = Path("build") / "closed-loop"
#: FMPy versions in which the container traps above were measured (pyproject pins this range).
PROVEN_FMPY = ("0.3.32",)
FMI_VERSIONS = ("2", "3")
MODEL_NAME = "WAcrobotClosedLoop"
#: Parameters that keep their part's name (the task and the start state); every other
#: parameter is named ``<part>.<name>``.
_TASK_PARAMETERS = {"controller": ("tracked_arm",)}
#: The fourth part, beside the three of :data:`scenarios.interop.ssp.INSTANCES`: the wheel's
#: tracking errors (x_error, v_error need the plant's wheel and the reference; the arms' errors
#: come from the controller). Its wires, and the parameter it shares with the plant.
ERRORS_PART, ERRORS_MODEL = "errors", "WAcrobotWheelErrors"
_ERRORS_WIRES = (("plant", "x", ERRORS_PART, "x"), ("plant", "omega1", ERRORS_PART, "omega1"),
                 ("reference", "x_ref", ERRORS_PART, "x_ref"),
                 ("reference", "v_ref", ERRORS_PART, "v_ref"))
_SHARED_PARAMETERS = {("plant", "l1"): ((ERRORS_PART, "l1"),)}
#: FMI 2.0 type -> FMI 3.0 type (the container's configuration speaks FMI 3.0 only).
_FMI3_TYPES = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean", "String": "String"}
#: FMI 3.0 type -> FMI 2.0 type (a Signal's type is the FMI 2.0 name, whatever the parts are).
_FMI2_TYPES = {"Float64": "Real", "Int32": "Integer"}


class ClosedLoopError(WAcrobotError, ValueError):
    """The closed loop cannot be exported (bad input: a pythonfmu part, a bad step ...)."""


@dataclass(frozen=True)
class Signal:
    """One variable of the closed-loop FMU and the part variables it maps to.

    ``causality`` is ``output``, ``parameter`` or ``local`` (a constant of the export);
    ``targets`` are ``(part, variable)`` pairs, the first one is read for outputs.
    """
    name: str
    causality: str
    targets: tuple
    start: object = None
    unit: str | None = None
    description: str = ""
    type: str = "Real"


def _is_task_parameter(part, name) -> bool:
    if part == "reference":
        return True
    if part == "plant" and name.endswith("_start"):
        return True
    return name in _TASK_PARAMETERS.get(part, ())


def interface(scenario, descriptions) -> list:
    """The closed-loop FMU's variables (after ``time``), in value-reference order.

    Parameters
    ----------
    scenario : scenarios.spec.Scenario
        Already prepared (:func:`scenarios.dynamic.prepare`).
    descriptions : dict
        Part name (``plant``, ``controller``, ``reference``, :data:`ERRORS_PART`) -> fmpy model
        description.
    """
    from scenarios.interop.ssp import component_start_values
    from scenarios.results import ERROR_COLUMNS
    from scenarios.runner import recorded_signals

    variables = {part: {v.name: v for v in md.modelVariables}
                 for part, md in descriptions.items()}
    signals = []
    for column, key in recorded_signals(scenario):
        part, name = key.split(".", 1)
        v = variables[part][name]
        signals.append(Signal(column, "output", ((part, name),), unit=v.unit,
                              description=v.description or column,
                              type=_FMI2_TYPES.get(v.type, v.type)))
    for column in ERROR_COLUMNS:
        # The arms' errors come from the controller (with its calculated references), the
        # wheel's from the errors part.
        part = next(p for p in ("controller", ERRORS_PART) if column in variables.get(p, {}))
        v = variables[part][column]
        signals.append(Signal(column, "output", ((part, column),), unit=v.unit,
                              description=v.description, type="Real"))
    starts = component_start_values(scenario)
    dynamic = scenario.mode == "dynamic"
    modes = [(part, "mode") for part in ("controller", "reference")
             if "mode" in starts.get(part, {})]
    parameters = [(part, v) for part in ("reference", "controller", "plant")
                  for v in descriptions[part].modelVariables
                  if v.causality == "parameter" and v.name != "mode"]

    def reading_order(part_variable):
        """The task (trajectories, tracked arm), the start state, the plant, the controller
        (a stable sort keeps each part's own order within a group)."""
        part, v = part_variable
        if part == "reference" or v.name in _TASK_PARAMETERS.get(part, ()):
            return 0
        if _is_task_parameter(part, v.name):
            return 1
        return 2 if part == "plant" else 3

    parameters.sort(key=reading_order)
    for part, v in parameters:
        task = _is_task_parameter(part, v.name)
        name = v.name if task else f"{part}.{v.name}"
        start = starts.get(part, {}).get(v.name, v.start)
        fixed = dynamic and (task or part != "plant")
        description = v.description or v.name
        if not task:
            description = (f"Controller design model: {description[len('Design model: '):]}"
                           if description.startswith("Design model: ")
                           else f"{part.capitalize()}: {description}")
        if fixed:
            description += (" (a constant of this export: the embedded plan was computed from "
                            "it; export again to change it)")
        shared = tuple(t for t in _SHARED_PARAMETERS.get((part, v.name), ())
                       if t[0] in descriptions)
        if shared:
            description += " (also sets the wheel errors' v_error = l1 omega1 - v_ref)"
        targets = ((part, v.name),) + shared
        signals.append(Signal(name, "local" if fixed else "parameter", targets,
                              start=start, unit=v.unit, description=description,
                              type=_FMI2_TYPES.get(v.type, v.type)))
    if modes:
        value = starts[modes[0][0]]["mode"]
        signals.append(Signal("mode", "local", tuple(modes), start=value, type="Integer",
                              description="Controller mode of this export (1 quasi-static, "
                                          "2 dynamic with the embedded plan), a constant"))
    names = [s.name for s in signals]
    duplicates = sorted({n for n in names if names.count(n) > 1})
    if duplicates:
        raise ClosedLoopError(f"closed-loop interface: names used twice: {duplicates}")
    return signals


def _literal(value, type_name) -> str:
    if type_name == "Boolean":
        return "true" if value in (True, "true", 1, "1") else "false"
    if type_name == "Integer":
        return str(int(value))
    return repr(float(value))


def container_configuration(scenario, parts: dict, fmi_version: str = "2", step=None):
    """The ``fmpy.container_fmu`` configuration of ``scenario``'s closed loop.

    Parameters
    ----------
    scenario : scenarios.spec.Scenario
        Already prepared (:func:`scenarios.dynamic.prepare`).
    parts : dict
        Part name (``plant``, ``controller``, ``reference``, :data:`ERRORS_PART`) -> FMU path
        (the reference one carrying the plan in the dynamic mode).
    fmi_version : {"2", "3"}
        FMI version of the closed-loop FMU.
    step : float, optional
        The container's fixed internal step (default the scenario's).

    Returns
    -------
    (fmpy.container_fmu.config.Configuration, list of Signal)
    """
    from fmpy import read_model_description
    from fmpy.container_fmu.config import Component, Configuration, Connection
    from fmpy.model_description import (
        CoSimulation,
        DefaultExperiment,
        ModelDescription,
        Unknown,
    )

    from scenarios.interop.ssp import connections

    step = float(step or scenario.step)
    descriptions = {p: read_model_description(str(path)) for p, path in parts.items()}
    components = {p: Component(name=p, filename=Path(path), modelDescription=descriptions[p])
                  for p, path in parts.items()}
    part_vars = {p: {v.name: v for v in md.modelVariables} for p, md in descriptions.items()}

    def fmi3_typed(part, name):
        # Trap: the container reads connection types as FMI 3.0 names, for every part.
        v = copy.copy(part_vars[part][name])
        v.type = _FMI3_TYPES[v.type] if v.type in _FMI3_TYPES else v.type
        return v

    wires = [Connection(components[a], [fmi3_typed(a, ac)], components[b], [fmi3_typed(b, bc)])
             for a, ac, b, bc in connections(scenario) + list(_ERRORS_WIRES)]
    signals = interface(scenario, descriptions)
    three = str(fmi_version) == "3"

    def type_name(t):
        return _FMI3_TYPES.get(t, t) if three else t

    model_variables, mappings = _container_variables(signals, type_name, components, part_vars)
    units = _used_units(descriptions, signals)
    token = _instantiation_token(fmi_version, step, descriptions, model_variables)
    outputs = [v for v in model_variables if v.causality == "output"]
    md = ModelDescription(
        fmiVersion="3.0" if three else "2.0", modelName=MODEL_NAME, instantiationToken=token,
        description=(f"WAcrobot closed loop of scenario {scenario.name} ({scenario.mode}): "
                     "reference source, gain-scheduled LQR controller and plant (native FMUs) "
                     f"in FMPy's container, Jacobi coupling, fixed internal step {step:g} s "
                     "(communication steps must be whole multiples of it)"),
        author="wacrobot", version=_version(), generationTool=f"wacrobot export-closed-loop "
        f"(fmpy {_fmpy_version()} container_fmu)", variableNamingConvention="structured",
        defaultExperiment=DefaultExperiment(startTime=repr(float(scenario.start_time)),
                                            stopTime=repr(float(scenario.stop_time)),
                                            stepSize=repr(step)),
        coSimulation=CoSimulation(modelIdentifier="container_fmu", fixedInternalStepSize=step),
        unitDefinitions=units,
        modelVariables=model_variables)
    md.outputs = [Unknown(variable=v, dependencies=[]) for v in outputs]
    md.initialUnknowns = [Unknown(variable=v) for v in outputs]
    config = Configuration(parallelDoStep=False,   # trap: True aborts the host process
                           modelDescription=md, components=list(components.values()),
                           connections=wires, variableMappings=mappings)
    return config, signals


def _container_variables(signals, type_name, components, part_vars):
    """The closed loop's model variables (``time`` first, then one per signal) and the
    container's mapping of each to the part variables it stands for.

    ``type_name`` maps a signal's FMI 2.0 type to the closed loop's FMI version's.
    """
    from fmpy.model_description import ModelVariable

    time = ModelVariable(name="time", type=type_name("Real"), causality="independent",
                         variability="continuous", unit="s", description="Simulation time")
    model_variables, mappings = [time], {}
    for s in signals:
        if s.causality == "output":
            attrs = dict(causality="output", variability="continuous", initial="calculated")
        elif s.causality == "parameter":
            attrs = dict(causality="parameter", variability="fixed", initial="exact",
                         start=_literal(s.start, s.type))
        else:
            attrs = dict(causality="local", variability="constant", initial="exact",
                         start=_literal(s.start, s.type))
        v = ModelVariable(name=s.name, type=type_name(s.type), description=s.description,
                          unit=s.unit if s.type == "Real" else None, **attrs)
        model_variables.append(v)
        mappings[v] = [(components[p], part_vars[p][n]) for p, n in s.targets]
    return model_variables, mappings


def _used_units(descriptions, signals) -> list:
    """The parts' unit definitions of the units the signals (and ``time``) use, by name."""
    units = {}
    for md in descriptions.values():
        for unit in md.unitDefinitions:
            units.setdefault(unit.name, unit)
    used = {s.unit for s in signals if s.unit} | {"s"}
    return [units[u] for u in sorted(units) if u in used]


def _instantiation_token(fmi_version, step, descriptions, model_variables) -> str:
    """A GUID that changes with the FMI version, the step, the parts and every start value."""
    digest = hashlib.sha256(f"{fmi_version} {step!r}".encode())
    for p in sorted(descriptions):
        digest.update(descriptions[p].guid.encode())
    for v in model_variables:
        digest.update(f"{v.name}={v.start}".encode())
    return "{" + str(uuid.UUID(bytes=digest.digest()[:16], version=5)) + "}"


def _fmpy_version() -> str:
    import fmpy
    return fmpy.__version__


def _version() -> str:
    from plant import __version__
    return __version__


def _check_part(path, model):
    """The part's model description; pythonfmu FMUs are refused (one line)."""
    from scenarios.limits import check_fmu

    try:
        md = check_fmu(path, model)
    except ValueError as exc:
        raise ClosedLoopError(str(exc)) from None
    if (md.generationTool or "").startswith("PythonFMU"):
        raise ClosedLoopError(
            f"FMU {path}: made by {md.generationTool}, which runs in the host's Python; a "
            "closed-loop FMU must load in hosts without Python: use the native FMUs "
            "(wacrobot build --native)")
    return md


def export_closed_loop(scenario, out=None, fmu_dir=None, fmi_version="2", step=None,
                       quiet=True) -> Path:
    """Write ``scenario``'s closed loop as one co-simulation FMU; return its path.

    Parameters
    ----------
    scenario : Scenario or str
        A loaded scenario, a shipped scenario name or a path to a scenario file.
    out : path, optional
        The ``.fmu`` to write (default ``build/closed-loop/<scenario>.fmu``); written aside and
        renamed, so a failed export leaves no half file.
    fmu_dir : path, optional
        Folder of the native ``WAcrobotPlant``, ``WAcrobotController`` and
        ``WAcrobotReference`` FMUs of that FMI version, built there if missing or older than
        their sources (as ``wacrobot run --native`` does; default ``build/fmu-native``, for FMI
        3.0 ``build/fmu-native-fmi3``).
    fmi_version : {"2", "3"}
        FMI version of the closed-loop FMU and of its native parts.
    step : float, optional
        Fixed internal step [s] (default the scenario's); the scenario's run interval must be
        a whole number of it.

    Raises
    ------
    ClosedLoopError
        Bad input: a pythonfmu or broken part, a step that does not divide the run, an FMI
        version without parts, an output path that is a folder.
    """
    from scenarios.dynamic import plan_input_columns, plan_table, prepare
    from scenarios.interop.ssp import INSTANCES, reference_with_plan
    from scenarios.packaging.native import ensure_native_fmus
    from scenarios.spec import load_scenario

    fmi_version = str(fmi_version)
    if fmi_version not in FMI_VERSIONS:
        raise ClosedLoopError(f"--fmi-version {fmi_version}: use 2 or 3")
    if not hasattr(scenario, "references"):
        scenario = load_scenario(scenario)
    # A refused step names --step and its bound (ScenarioError, as the CLI reports it).
    scenario = scenario.with_overrides(step=step, options={"step": "--step"})
    scenario, plan = prepare(scenario)
    _warn_above_the_stable_step(scenario)
    if out is not None and not str(out).strip():
        raise ClosedLoopError("--out '': an empty name is not a file; give the .fmu to write")
    out = Path(out) if out is not None else DEFAULT_OUT / f"{scenario.name}.fmu"
    _check_replaceable(out, scenario.name)
    instances = {**INSTANCES, ERRORS_PART: ERRORS_MODEL}
    paths = ensure_native_fmus(fmu_dir, names=tuple(instances.values()), quiet=quiet,
                               fmi_version=int(fmi_version))
    parts = {part: paths[model] for part, model in instances.items()}
    for part, model in instances.items():
        _check_part(parts[part], model)
    from fmpy.container_fmu.cli import create_container_fmu

    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        raise ClosedLoopError(f"output {out}: a part of its path is a file, not a folder") from None
    # Trap: create_container_fmu deletes its work folder first; it gets a private one, on the
    # output's file system so that its final rename cannot cross devices, that the next export
    # to this output removes if this process is killed outright.
    from scenarios.run_output import ScratchFolder

    with ScratchFolder(out) as tmp:
        if plan is not None:
            parts["reference"] = reference_with_plan(parts["reference"], tmp / "planned",
                                                     scenario.times(), plan_table(scenario, plan),
                                                     plan_input_columns(scenario))
        config, _ = container_configuration(scenario, parts, fmi_version, scenario.step)
        partial = tmp / f"{out.name}.partial"
        work = tmp / "container"
        work.mkdir()   # it must exist: create_container_fmu starts with rmtree
        create_container_fmu(config, work, partial)
        _repack(partial, tmp / out.name)
        (tmp / out.name).replace(out)
    return out


def _warn_above_the_stable_step(scenario) -> None:
    """The container couples Jacobi: a step above the scenario's known stable Jacobi step warns
    (:class:`scenarios.engine.master.StepLimitWarning`), as ``wacrobot run`` does."""
    import warnings

    from scenarios.engine.master import StepLimitWarning
    from scenarios.runner import known_step_limit

    limit = known_step_limit(scenario, "jacobi")
    if limit is not None and scenario.step > limit:
        warnings.warn(f"internal step {scenario.step:g} s exceeds the known stable limit "
                      f"{limit:g} s of Jacobi coupling (the container's) for this scenario: "
                      "the closed-loop FMU will diverge", StepLimitWarning, stacklevel=3)


def _check_replaceable(out: Path, name: str) -> None:
    """Refuse an output that is a folder, or a file other than an earlier closed-loop FMU of
    this command (a user's file is never overwritten)."""
    import os

    if out.is_dir():
        raise ClosedLoopError(f"output {out} is a folder: give the .fmu file to write "
                              f"(e.g. {out / (name + '.fmu')})")
    if not os.path.lexists(out):
        return
    tool = ""
    if out.is_file() and not out.is_symlink():
        try:
            from fmpy import read_model_description
            tool = read_model_description(str(out), validate=False).generationTool or ""
        except Exception:   # not an FMU at all: fmpy raises many kinds
            tool = ""
    if not tool.startswith("wacrobot export-closed-loop"):
        raise ClosedLoopError(f"output {out} exists and is not a closed-loop FMU written by "
                              "wacrobot export-closed-loop: not overwritten; remove it or give "
                              "another --out")


def _repack(container, target) -> None:
    """Copy the container FMU without the empty ``Container.zip`` that ``create_container_fmu``
    archives into itself (it zips its work folder while writing the archive there)."""
    import zipfile

    with zipfile.ZipFile(container) as source, \
            zipfile.ZipFile(target, "w", zipfile.ZIP_DEFLATED) as fmu:
        for item in source.infolist():
            if item.filename != "Container.zip":
                fmu.writestr(item, source.read(item.filename))


def _check_fmpy() -> None:
    """One warning line on stderr when fmpy is not a version the container was proven with."""
    version = _fmpy_version()
    if version not in PROVEN_FMPY:
        print(f"warning: fmpy {version}: the closed-loop export is proven with fmpy "
              f"{', '.join(PROVEN_FMPY)} (docs/importing.md); check the result", file=sys.stderr)


def register(subparsers):
    from controller.modes import DYNAMIC, QUASI_STATIC
    from scenarios.cli import add_mode_options

    p = subparsers.add_parser(
        "export-closed-loop", help="write a scenario's controlled robot as one FMU",
        description="Write the native reference, controller and plant FMUs of a scenario, wired "
                    "as the master wires them, into one co-simulation FMU (FMPy's container, "
                    "Jacobi coupling, fixed internal step): outputs named as the result.csv "
                    "columns, parameters for the task, the start state and both models.")
    p.add_argument("scenario", help="shipped scenario name or path to a scenario .toml file")
    p.add_argument("--out", "-o", help="output .fmu (default: build/closed-loop/<scenario>.fmu)")
    p.add_argument("--fmu-dir", help="folder of the native FMUs, built there if missing or "
                                     "stale (default: build/fmu-native, or "
                                     "build/fmu-native-fmi3 with --fmi-version 3)")
    p.add_argument("--fmi-version", choices=FMI_VERSIONS, default="2",
                   help="FMI version of the closed-loop FMU and its native parts "
                        "(default: %(default)s)")
    p.add_argument("--step", type=float, default=None,
                   help="fixed internal step [s] (default: the scenario's, 1 ms); a host's "
                        "communication step must be a whole multiple of it")
    # The FMU embeds a dynamic mode's plan; the swing-up's time-varying gains it cannot hold.
    add_mode_options(p, modes=(QUASI_STATIC.name, DYNAMIC.name))
    p.set_defaults(func=_cli_export)


def _cli_export(args) -> int:
    import warnings

    from scenarios.dynamic import load_with_mode_and_lead
    from scenarios.engine.master import StepLimitWarning
    from scenarios.packaging.native import CompilerMissing
    from scenarios.run_output import OutputError
    from scenarios.spec import ScenarioError

    _check_fmpy()
    try:
        scenario = load_with_mode_and_lead(args.scenario, args.mode, args.lead)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", StepLimitWarning)
            path = export_closed_loop(scenario, args.out, args.fmu_dir, args.fmi_version,
                                      args.step, quiet=False)
        for warning in caught:
            print(f"warning: {warning.message}", file=sys.stderr)
    except (ScenarioError, ClosedLoopError, OutputError, CompilerMissing) as exc:
        print(f"export-closed-loop: {exc}", file=sys.stderr)
        return 2
    except RuntimeError as exc:   # a native build that failed (the compiler's message)
        print(f"export-closed-loop: could not build the native FMUs: "
              f"{str(exc).splitlines()[0]}", file=sys.stderr)
        return 1
    except OSError as exc:
        print(f"export-closed-loop: cannot write {args.out or 'the FMU'}: "
              f"{exc.strerror or exc}", file=sys.stderr)
        return 2
    print(f"wrote {path}")
    return 0
