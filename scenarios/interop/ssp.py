"""``wacrobot export-ssp``: a scenario's closed loop as an SSP 1.0 archive.

The archive holds ``SystemStructure.ssd`` and, under ``resources/``, the three FMUs of the loop:

* ``plant`` (WAcrobotPlant): torques in, joint angles and rates out;
* ``controller`` (WAcrobotController): measurements and references in, torques out;
* ``reference`` (WAcrobotReference): the scenario's two LSPB trajectories (wheel position and
  tracked arm angle) as outputs; it replaces the references the fmpy master evaluates itself.

Connections: plant ``theta1..omega3`` -> controller inputs of the same names; reference
``x_ref v_ref arm_ref arm_rate_ref`` and the plan ``theta1_plan .. omega3_plan tau1_ff tau2_ff``
-> controller; controller ``tau1 tau2`` -> plant. In the dynamic mode (``mode = 2`` for the
controller and the reference) the archive's reference FMU is a copy of WAcrobotReference.fmu
with the scenario's plan table ``resources/plan.csv`` inside (the FMU plays it), and the
experiment starts at the plan's start (pre-actuation); in the quasi-static mode the plan outputs
are 0 and the controller ignores them.
Parameter bindings (inline ``ssv:ParameterSet`` per component) carry the scenario's start values:
the plant's parameter overrides and initial state (``<state>_start``), the controller's
overrides and ``tracked_arm``, the reference's LSPB parameters.
``ssd:DefaultExperiment`` carries start and stop time and the communication step in OSP's
annotation (``osp:FixedStepAlgorithm baseStepSize``), which libcosim uses as its step.

libcosim reads the SSD with fixed namespace prefixes (``ssd:``, ``ssc:``, ``ssv:``, ``osp:``), so
the writer uses exactly those. It ignores (with a log warning) parameter values it cannot apply;
``wacrobot cosim-check`` therefore verifies the applied values from the results.
"""
from __future__ import annotations

import math
import os
import sys
import zipfile
from pathlib import Path
from xml.dom import minidom
from xml.etree.ElementTree import Element, SubElement, register_namespace, tostring

from controller.modes import mode_named
from plant import STATE_NAMES

__all__ = ["NAMESPACES", "INSTANCES", "DEFAULT_OUT", "system_structure", "ssd_text",
           "export_ssp", "reference_start_values", "reference_with_plan",
           "component_start_values", "connections"]

NAMESPACES = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
}
for _prefix, _uri in NAMESPACES.items():
    register_namespace(_prefix, _uri)

#: SSP component name -> FMU model identifier.
INSTANCES = {"plant": "WAcrobotPlant", "controller": "WAcrobotController",
             "reference": "WAcrobotReference"}
REFERENCE_NAMES = ("x_ref", "v_ref", "arm_ref", "arm_rate_ref")
#: The plan signals of the dynamic mode (reference outputs -> controller inputs).
PLAN_NAMES = ("theta1_plan", "theta2_plan", "theta3_plan", "omega1_plan", "omega2_plan",
              "omega3_plan", "tau1_ff", "tau2_ff")
#: Name of the plan table inside the reference FMU's resources (its PLAN_FILE).
PLAN_RESOURCE = "resources/plan.csv"
DEFAULT_OUT = Path("build") / "ssp"


def _q(prefix, tag):
    return f"{{{NAMESPACES[prefix]}}}{tag}"


def connections(scenario=None):
    """``(start element, start connector, end element, end connector)`` of the closed loop (of
    ``scenario``: the swing-up mode also connects the plan's gains)."""
    from scenarios.dynamic import PLAN_COLUMNS, plan_input_columns

    plan = PLAN_NAMES + tuple(n for n in (plan_input_columns(scenario) if scenario else ())
                              if n not in PLAN_COLUMNS)
    conns = [("plant", n, "controller", n) for n in STATE_NAMES]
    conns += [("reference", n, "controller", n) for n in REFERENCE_NAMES + plan]
    conns += [("controller", n, "plant", n) for n in ("tau1", "tau2")]
    return conns


def reference_start_values(scenario) -> dict:
    """Parameters of the reference FMU reproducing ``scenario``'s trajectories exactly.

    A trajectory given by its cruise velocity is converted to the blend the LSPB derives from
    it, so the FMU evaluates the same profile as the fmpy master.
    """
    values = {}
    for prefix, trajectory in (("wheel", scenario.wheel), ("arm", scenario.arm)):
        profile = trajectory.lspb()
        values.update({f"{prefix}_start": profile.start, f"{prefix}_end": profile.end,
                       f"{prefix}_t0": profile.t0, f"{prefix}_duration": profile.duration,
                       f"{prefix}_blend": profile.blend})
    mode = mode_named(scenario.mode)
    if mode.plays_plan:
        values["mode"] = mode.value
    return values


def component_start_values(scenario) -> dict:
    """SSP component name -> {FMU variable: value} bound by the archive."""
    return {"plant": scenario.plant_start_values(),
            "controller": scenario.controller_start_values(),
            "reference": reference_start_values(scenario)}


def _read_descriptions(fmu_paths: dict) -> dict:
    from fmpy import read_model_description

    return {name: read_model_description(str(path)) for name, path in fmu_paths.items()}


def _number(value) -> str:
    # repr round-trips a float exactly; libcosim parses it with strtod.
    return repr(float(value))


def _units_used(descriptions) -> dict:
    units = {}
    for md in descriptions.values():
        for unit in md.unitDefinitions:
            units.setdefault(unit.name, unit)
    return units


#: fmpy's variable type -> SSP 1.0 connector / parameter type (FMI 3.0's Float64 and Int32 are
#: SSP's Real and Integer).
_SSP_TYPE = {"Real": "Real", "Float64": "Real", "Integer": "Integer", "Int32": "Integer",
             "Boolean": "Boolean"}


def system_structure(scenario, fmu_paths: dict, sources: dict | None = None) -> Element:
    """The ``ssd:SystemStructureDescription`` element of ``scenario``'s closed loop.

    Parameters
    ----------
    scenario : scenarios.spec.Scenario
    fmu_paths : dict
        SSP component name (see :data:`INSTANCES`) -> FMU file (read for variable types, units).
    sources : dict, optional
        Component name -> ``source`` URI in the SSD (default ``resources/<file name>``).
    """
    descriptions = _read_descriptions(fmu_paths)
    if sources is None:
        sources = {name: f"resources/{Path(path).name}" for name, path in fmu_paths.items()}
    starts = component_start_values(scenario)
    used_connectors: dict = {}
    for a, ac, b, bc in connections(scenario):
        used_connectors.setdefault(a, set()).add(ac)
        used_connectors.setdefault(b, set()).add(bc)

    root = Element(_q("ssd", "SystemStructureDescription"),
                   {"version": "1.0", "name": f"wacrobot-{scenario.name}",
                    "generationTool": EXPORT_COMMAND})
    system = SubElement(root, _q("ssd", "System"),
                        {"name": scenario.name.replace(" ", "_"),
                         "description": scenario.description or scenario.name})
    elements = SubElement(system, _q("ssd", "Elements"))
    for name in INSTANCES:
        component = SubElement(elements, _q("ssd", "Component"), {
            "name": name, "type": "application/x-fmu-sharedlibrary", "source": sources[name]})
        _add_connectors(component, descriptions[name], used_connectors.get(name, ()))
        if starts[name]:
            _add_parameter_bindings(component, scenario, name, descriptions[name], starts[name])
    conns = SubElement(system, _q("ssd", "Connections"))
    for a, ac, b, bc in connections(scenario):
        SubElement(conns, _q("ssd", "Connection"), {
            "startElement": a, "startConnector": ac, "endElement": b, "endConnector": bc})
    _add_units(root, descriptions)
    _add_default_experiment(root, scenario)
    return root


def _add_connectors(component, md, used):
    """The component's inputs and outputs that a connection uses, with type and unit."""
    connectors = SubElement(component, _q("ssd", "Connectors"))
    for v in md.modelVariables:
        if v.causality not in ("input", "output") or v.name not in used:
            continue
        connector = SubElement(connectors, _q("ssd", "Connector"),
                               {"name": v.name, "kind": v.causality})
        kind = _SSP_TYPE.get(v.type, v.type)
        attrib = {"unit": v.unit} if kind == "Real" and v.unit else {}
        SubElement(connector, _q("ssc", kind), attrib)


def _add_parameter_bindings(component, scenario, name, md, values):
    """The component's start values as one SSV parameter set (typed, units on Reals)."""
    variables = {v.name: v for v in md.modelVariables}
    unknown = sorted(set(values) - set(variables))
    if unknown:
        raise ValueError(f"scenario {scenario.name}: {INSTANCES[name]} has no "
                         f"variable(s) {unknown}")
    bindings = SubElement(component, _q("ssd", "ParameterBindings"))
    binding = SubElement(bindings, _q("ssd", "ParameterBinding"))
    holder = SubElement(binding, _q("ssd", "ParameterValues"))
    pset = SubElement(holder, _q("ssv", "ParameterSet"),
                      {"version": "1.0", "name": f"{scenario.name}-{name}"})
    params = SubElement(pset, _q("ssv", "Parameters"))
    for var_name, value in values.items():
        v = variables[var_name]
        p = SubElement(params, _q("ssv", "Parameter"), {"name": var_name})
        kind = _SSP_TYPE.get(v.type, v.type)
        if kind == "Real":
            if not math.isfinite(float(value)):
                raise ValueError(f"{name}.{var_name} = {value} is not finite")
            attrib = {"value": _number(value)}
            if v.unit:
                attrib["unit"] = v.unit
            SubElement(p, _q("ssv", "Real"), attrib)
        elif kind == "Integer":
            if int(value) != value:
                raise ValueError(f"{name}.{var_name} = {value} must be an integer")
            SubElement(p, _q("ssv", "Integer"), {"value": str(int(value))})
        elif kind == "Boolean":
            SubElement(p, _q("ssv", "Boolean"), {"value": "true" if value else "false"})
        else:
            SubElement(p, _q("ssv", "String"), {"value": str(value)})


def _add_units(root, descriptions):
    """Every unit the FMUs use, with its SI base-unit exponents, factor and offset."""
    units = SubElement(root, _q("ssd", "Units"))
    for unit in sorted(_units_used(descriptions).values(), key=lambda u: u.name):
        u = SubElement(units, _q("ssc", "Unit"), {"name": unit.name})
        base = unit.baseUnit
        attrib = {}
        if base is not None:
            for key in ("kg", "m", "s", "A", "K", "mol", "cd", "rad"):
                exp = getattr(base, key, 0)
                if exp:
                    attrib[key] = str(exp)
            if getattr(base, "factor", 1.0) not in (None, 1.0):
                attrib["factor"] = _number(base.factor)
            if getattr(base, "offset", 0.0) not in (None, 0.0):
                attrib["offset"] = _number(base.offset)
        SubElement(u, _q("ssc", "BaseUnit"), attrib)


def _add_default_experiment(root, scenario):
    """Start and stop time, and the step as libcosim's fixed-step algorithm annotation."""
    experiment = SubElement(root, _q("ssd", "DefaultExperiment"), {
        "startTime": _number(scenario.start_time), "stopTime": _number(scenario.stop_time)})
    annotations = SubElement(experiment, _q("ssd", "Annotations"))
    annotation = SubElement(annotations, _q("ssc", "Annotation"),
                            {"type": "com.opensimulationplatform"})
    algorithm = SubElement(annotation, _q("osp", "Algorithm"))
    SubElement(algorithm, _q("osp", "FixedStepAlgorithm"), {"baseStepSize": _number(scenario.step)})


def ssd_text(root: Element) -> bytes:
    """Pretty-printed UTF-8 XML of an SSD element."""
    return minidom.parseString(tostring(root, "utf-8")).toprettyxml(indent="  ", encoding="UTF-8")


def export_ssp(scenario, out=None, fmu_dir=None) -> Path:
    """Write ``scenario``'s closed loop as an SSP archive; return its path.

    Parameters
    ----------
    scenario : Scenario or str
        A loaded scenario, a shipped scenario name or a path to a scenario file.
    out : path, optional
        The ``.ssp`` file (default ``build/ssp/<scenario>.ssp``).
    fmu_dir : path, optional
        Folder with ``WAcrobotPlant.fmu``, ``WAcrobotController.fmu`` and
        ``WAcrobotReference.fmu``; by default they are built fresh (``wacrobot build``).
    """
    from scenarios.dynamic import plan_input_columns, plan_table, prepare
    from scenarios.spec import load_scenario

    if not hasattr(scenario, "references"):
        scenario = load_scenario(scenario)
    scenario, plan = prepare(scenario)
    out = ssp_output(out, scenario.name)
    from scenarios.run_output import scratch_folder

    with scratch_folder("ssp") as tmp:
        if fmu_dir is None:
            from scenarios.packaging.build import build_fmus

            fmu_dir = Path(tmp)
            build_fmus(fmu_dir, names=list(INSTANCES.values()))
        fmu_dir = Path(fmu_dir)
        paths = {name: fmu_dir / f"{model}.fmu" for name, model in INSTANCES.items()}
        missing = [str(p) for p in paths.values() if not p.is_file()]
        if missing:
            raise FileNotFoundError(f"FMU(s) not found: {', '.join(missing)} (run wacrobot build)")
        from scenarios.limits import check_fmu
        for name, model in INSTANCES.items():
            check_fmu(paths[name], model)   # ValueError naming the broken FMU
        if plan is not None:
            paths["reference"] = reference_with_plan(paths["reference"], Path(tmp) / "planned",
                                                     scenario.times(), plan_table(scenario, plan),
                                                     plan_input_columns(scenario))
        root = system_structure(scenario, paths)
        try:
            out.parent.mkdir(parents=True, exist_ok=True)
        except (FileExistsError, NotADirectoryError):
            raise ValueError(f"output {out}: a part of its path is a file, not a folder") from None
        # Written aside and renamed: a failed export never leaves half an archive at ``out``.
        partial = out.with_name(f".{out.name}.partial-{os.getpid()}")
        try:
            with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as archive:
                archive.writestr("SystemStructure.ssd", ssd_text(root))
                for path in paths.values():
                    # FMUs are zip files already; storing them uncompressed costs nothing.
                    archive.write(path, f"resources/{path.name}", compress_type=zipfile.ZIP_STORED)
            partial.replace(out)
        finally:
            partial.unlink(missing_ok=True)
    return out


#: The command whose mark (the ssd's ``generationTool``) an exported archive carries.
EXPORT_COMMAND = "wacrobot export-ssp"


def ssp_output(out, name) -> Path:
    """The archive ``out`` (default ``build/ssp/NAME.ssp``) after the single-file rule
    (:func:`scenarios.run_output.check_output_file`): only an earlier archive of
    ``wacrobot export-ssp`` is replaced (OutputError, before anything is built or written)."""
    from scenarios.run_output import check_output_file

    return check_output_file(DEFAULT_OUT / f"{name}.ssp" if out is None else out,
                             EXPORT_COMMAND)


def reference_with_plan(fmu, folder: Path, times, table, names=PLAN_NAMES) -> Path:
    """A copy of the reference FMU ``fmu`` in ``folder`` with the plan table (columns
    ``names``) as a resource."""
    import io

    import numpy as np

    folder.mkdir(parents=True, exist_ok=True)
    target = folder / Path(fmu).name
    text = io.StringIO()
    text.write(",".join(("time",) + tuple(names)) + "\n")
    # repr precision: the FMU plays exactly the values the fmpy master sets.
    np.savetxt(text, np.column_stack([times, table]), delimiter=",", fmt="%.17g")
    with zipfile.ZipFile(fmu) as source, zipfile.ZipFile(target, "w", zipfile.ZIP_DEFLATED) as out:
        for item in source.infolist():
            if item.filename != PLAN_RESOURCE:
                out.writestr(item, source.read(item.filename))
        out.writestr(PLAN_RESOURCE, text.getvalue())
    return target


def register(subparsers):
    from scenarios.cli import add_mode_options

    p = subparsers.add_parser(
        "export-ssp", help="write a scenario's closed loop as an SSP 1.0 archive",
        description="Write SystemStructure.ssd plus the plant, controller and reference FMUs of "
                    "a scenario into an SSP 1.0 archive that libcosim (and other SSP tools) run.")
    p.add_argument("scenario", help="shipped scenario name or path to a scenario .toml file")
    p.add_argument("-o", "--out", help="output .ssp file (default: build/ssp/<scenario>.ssp)")
    p.add_argument("--fmu-dir", help="use the FMUs in this folder (default: pythonfmu FMUs "
                                     "freshly built in a temporary folder)")
    add_mode_options(p)      # the archive embeds a dynamic mode's plan
    p.add_argument("--native", action="store_true",
                   help="pack the native C FMUs (default folder build/fmu-native, built if "
                        "missing or stale) instead of freshly built pythonfmu FMUs")
    p.set_defaults(func=_cli_export)


def _cli_export(args) -> int:
    from scenarios.dynamic import load_with_mode_and_lead
    from scenarios.run_output import OutputError
    from scenarios.spec import ScenarioError

    try:
        scenario = load_with_mode_and_lead(args.scenario, args.mode, args.lead)
        ssp_output(args.out, scenario.name)     # refused before any FMU is built
        fmu_dir = args.fmu_dir
        if getattr(args, "native", False):
            from scenarios.packaging.native import native_fmu_folder
            fmu_dir = native_fmu_folder(fmu_dir)
        path = export_ssp(scenario, args.out, fmu_dir)
    except (ScenarioError, FileNotFoundError, ValueError, RuntimeError, OutputError) as exc:
        print(f"export-ssp: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"export-ssp: cannot write {args.out}: {exc.strerror}", file=sys.stderr)
        return 2
    print(f"wrote {path}")
    return 0
