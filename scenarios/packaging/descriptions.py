"""One variable table of a native FMU, rendered for FMI 3.0 (and the FMI 3.0 build description).

The table is read from the FMI 2.0 model description of the same model
(:func:`scenarios.packaging.native.model_description`, itself written from the pythonfmu slave's
declarations plus the native extras), so both versions have exactly the same variables, value
references, units, descriptions, start values, defaults and dependencies: there is nothing to
keep in step by hand. FMI 3.0 adds what it requires: ``Float64``/``Int32``/``Boolean`` elements,
the ``instantiationToken``, the independent variable ``time`` (value reference after the model's
variables, so that every other value reference is the FMI 2.0 one) and a ModelStructure by
value reference. Nothing here goes inside an FMU but the XML it writes.
"""
from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass, field

__all__ = ["Variable", "Unknown", "variable_table", "model_structure", "fmi3_model_description",
           "build_description", "TIME_DESCRIPTION"]

#: FMI 2.0 element -> FMI 3.0 element of a variable's type.
_FMI3_TYPE = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean"}

TIME_DESCRIPTION = "Simulation time (the independent variable)"


@dataclass(frozen=True)
class Variable:
    """One row of the variable table (the version-neutral facts of one FMU variable)."""

    name: str
    value_reference: int
    type: str                   # "Real", "Integer" or "Boolean"
    causality: str
    variability: str
    description: str = ""
    initial: str | None = None
    unit: str | None = None
    start: str | None = None    # as written in the XML ("0", "false", "1.5")
    derivative_of: str | None = None   # name of the state this variable is the derivative of


@dataclass(frozen=True)
class Unknown:
    """One ModelStructure entry: the variable and what it depends on (names; None = all)."""

    name: str
    dependencies: tuple | None = None
    kinds: tuple | None = None


@dataclass
class _Structure:
    outputs: list = field(default_factory=list)
    derivatives: list = field(default_factory=list)
    initial_unknowns: list = field(default_factory=list)


def variable_table(fmi2_root: ET.Element) -> list:
    """The variables of an FMI 2.0 ``fmiModelDescription`` element as :class:`Variable` rows,
    in list (= value-reference) order."""
    elements = list(fmi2_root.find("ModelVariables"))
    names = [sv.get("name") for sv in elements]
    rows = []
    for sv in elements:
        typed = sv[0]
        derivative = typed.get("derivative")
        rows.append(Variable(
            name=sv.get("name"), value_reference=int(sv.get("valueReference")), type=typed.tag,
            causality=sv.get("causality", "local"), variability=sv.get("variability", "continuous"),
            description=sv.get("description", ""), initial=sv.get("initial"),
            unit=typed.get("unit"), start=typed.get("start"),
            derivative_of=names[int(derivative) - 1] if derivative else None))
    return rows


def model_structure(fmi2_root: ET.Element) -> _Structure:
    """The ModelStructure of an FMI 2.0 model description with variables named, not indexed."""
    names = [sv.get("name") for sv in fmi2_root.find("ModelVariables")]
    structure = _Structure()
    node = fmi2_root.find("ModelStructure")
    for tag, target in (("Outputs", structure.outputs), ("Derivatives", structure.derivatives),
                        ("InitialUnknowns", structure.initial_unknowns)):
        group = node.find(tag)
        for unknown in (group if group is not None else ()):
            deps = unknown.get("dependencies")
            kinds = unknown.get("dependenciesKind")
            target.append(Unknown(
                name=names[int(unknown.get("index")) - 1],
                dependencies=None if deps is None else tuple(names[int(i) - 1]
                                                             for i in deps.split()),
                kinds=None if kinds is None else tuple(kinds.split())))
    return structure


def _fmi3_variable(parent: ET.Element, var: Variable, vr_of: dict) -> None:
    attrib = {"name": var.name, "valueReference": str(var.value_reference)}
    if var.description:
        attrib["description"] = var.description
    attrib["causality"] = var.causality
    attrib["variability"] = var.variability
    if var.initial:
        attrib["initial"] = var.initial
    if var.unit:
        attrib["unit"] = var.unit
    if var.start is not None:
        attrib["start"] = var.start
    if var.derivative_of:
        attrib["derivative"] = str(vr_of[var.derivative_of])
    ET.SubElement(parent, _FMI3_TYPE[var.type], attrib)


def _fmi3_unknown(parent: ET.Element, tag: str, unknown: Unknown, vr_of: dict) -> None:
    attrib = {"valueReference": str(vr_of[unknown.name])}
    if unknown.dependencies is not None:
        attrib["dependencies"] = " ".join(str(vr_of[n]) for n in unknown.dependencies)
    if unknown.kinds is not None:
        attrib["dependenciesKind"] = " ".join(unknown.kinds)
    ET.SubElement(parent, tag, attrib)


def fmi3_model_description(fmi2_root: ET.Element, token: str, has_me: bool) -> ET.Element:
    """The FMI 3.0 ``fmiModelDescription`` of the native FMU whose FMI 2.0 description is
    ``fmi2_root``: the same variable table, rendered for FMI 3.0.

    Parameters
    ----------
    fmi2_root : Element
        :func:`scenarios.packaging.native.model_description` of the model.
    token : str
        The ``instantiationToken`` (the binary checks it at instantiation).
    has_me : bool
        Whether the FMU offers Model Exchange beside Co-Simulation.
    """
    table = variable_table(fmi2_root)
    structure = model_structure(fmi2_root)
    name = fmi2_root.find("CoSimulation").get("modelIdentifier")
    time_vr = len(table)   # after the model's variables: the FMI 2.0 value references stay
    if [v.value_reference for v in table] != list(range(time_vr)):
        raise RuntimeError(f"{name}: value references are not 0..{time_vr - 1} in list order")
    vr_of = {v.name: v.value_reference for v in table}
    root = ET.Element("fmiModelDescription", {"fmiVersion": "3.0"})
    for key in ("modelName", "description", "author", "version"):
        if fmi2_root.get(key) is not None:
            root.set(key, fmi2_root.get(key))
    root.set("instantiationToken", token)
    root.set("generationTool", fmi2_root.get("generationTool"))
    root.set("variableNamingConvention", fmi2_root.get("variableNamingConvention", "flat"))
    common = {"modelIdentifier": name, "needsExecutionTool": "false",
              "canBeInstantiatedOnlyOncePerProcess": "false", "canGetAndSetFMUState": "true",
              "canSerializeFMUState": "true"}
    if has_me:
        ET.SubElement(root, "ModelExchange", dict(
            common, providesDirectionalDerivatives="true", providesAdjointDerivatives="false",
            needsCompletedIntegratorStep="false", providesEvaluateDiscreteStates="false"))
    ET.SubElement(root, "CoSimulation", dict(
        common, providesDirectionalDerivatives="false", providesAdjointDerivatives="false",
        canHandleVariableCommunicationStepSize="true", maxOutputDerivativeOrder="0",
        providesIntermediateUpdate="false", mightReturnEarlyFromDoStep="false",
        canReturnEarlyAfterIntermediateUpdate="false", hasEventMode="false",
        providesEvaluateDiscreteStates="false"))
    units = ET.SubElement(root, "UnitDefinitions")
    for unit in fmi2_root.find("UnitDefinitions"):
        units.append(unit)
    if not any(unit.get("name") == "s" for unit in units):   # the unit of `time`
        ET.SubElement(ET.SubElement(units, "Unit", {"name": "s"}), "BaseUnit", {"s": "1"})
    categories = ET.SubElement(root, "LogCategories")
    for category in fmi2_root.find("LogCategories"):
        attrib = dict(category.attrib)
        if "description" in attrib:
            attrib["description"] = attrib["description"].replace("fmi2", "fmi3")
        ET.SubElement(categories, "Category", attrib)
    experiment = fmi2_root.find("DefaultExperiment")
    if experiment is not None:
        ET.SubElement(root, "DefaultExperiment", dict(experiment.attrib))
    variables = ET.SubElement(root, "ModelVariables")
    for var in table:
        _fmi3_variable(variables, var, vr_of)
    ET.SubElement(variables, "Float64", {
        "name": "time", "valueReference": str(time_vr), "description": TIME_DESCRIPTION,
        "causality": "independent", "variability": "continuous", "unit": "s"})
    node = ET.SubElement(root, "ModelStructure")
    for unknown in structure.outputs:
        _fmi3_unknown(node, "Output", unknown, vr_of)
    for unknown in structure.derivatives:
        _fmi3_unknown(node, "ContinuousStateDerivative", unknown, vr_of)
    for unknown in structure.initial_unknowns:
        _fmi3_unknown(node, "InitialUnknown", unknown, vr_of)
    ET.indent(root)
    return root


def build_description(model_identifier: str, c_files) -> ET.Element:
    """``sources/buildDescription.xml`` (FMI 3.0, 2.5.4): the C99 sources of the binary, all in
    ``sources/`` beside their headers, no preprocessor definitions."""
    root = ET.Element("fmiBuildDescription", {"fmiVersion": "3.0"})
    config = ET.SubElement(root, "BuildConfiguration", {"modelIdentifier": model_identifier})
    files = ET.SubElement(config, "SourceFileSet", {"language": "C99"})
    for name in c_files:
        ET.SubElement(files, "SourceFile", {"name": name})
    ET.indent(root)
    return root
