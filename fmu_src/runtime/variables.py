"""Unit-aware FMI variables and the model-description pieces pythonfmu 0.7 does not write.

pythonfmu writes no units, no UnitDefinitions and a ModelStructure without dependencies or
InitialUnknowns; :class:`UnitReal` and :func:`complete_model_description` add them, so both
FMUs pass ``fmpy validate`` and importers see which outputs feed through from inputs.
"""
from __future__ import annotations

from xml.etree.ElementTree import Element, SubElement

from pythonfmu import Boolean, Integer, Real

__all__ = ["UNIT_DEFINITIONS", "UnitReal", "DescribedInteger", "DescribedBoolean",
           "complete_model_description"]

#: SI base-unit exponents of every unit the FMUs use (FMI 2.0 <BaseUnit> attributes).
UNIT_DEFINITIONS = {
    "1": {},
    "s": {"s": 1},
    "m": {"m": 1},
    "kg": {"kg": 1},
    "rad": {"rad": 1},
    "m/s": {"m": 1, "s": -1},
    "m/s2": {"m": 1, "s": -2},
    "rad/s": {"rad": 1, "s": -1},
    "kg.m2": {"kg": 1, "m": 2},
    "N.m": {"kg": 1, "m": 2, "s": -2},
    "J": {"kg": 1, "m": 2, "s": -2},
    "N.m/rad": {"kg": 1, "m": 2, "s": -2, "rad": -1},
    "N.m.s/rad": {"kg": 1, "m": 2, "s": -1, "rad": -1},
}


class UnitReal(Real):
    """A pythonfmu ``Real`` that also writes its ``unit`` (one of :data:`UNIT_DEFINITIONS`)."""

    def __init__(self, name: str, unit: str, description: str, **kwargs):
        if unit not in UNIT_DEFINITIONS:
            raise ValueError(f"variable {name}: unit {unit!r} has no UnitDefinition")
        if not description:
            raise ValueError(f"variable {name} needs a description")
        super().__init__(name, description=description, **kwargs)
        self.unit = unit

    def to_xml(self) -> Element:
        node = super().to_xml()
        node.find("Real").set("unit", self.unit)
        return node


class DescribedInteger(Integer):
    """A pythonfmu ``Integer`` that requires a description (FMI 2.0 Integers carry no unit)."""

    def __init__(self, name: str, description: str, **kwargs):
        if not description:
            raise ValueError(f"variable {name} needs a description")
        super().__init__(name, description=description, **kwargs)


class DescribedBoolean(Boolean):
    """A pythonfmu ``Boolean`` that requires a description (FMI 2.0 Booleans carry no unit)."""

    def __init__(self, name: str, description: str, **kwargs):
        if not description:
            raise ValueError(f"variable {name} needs a description")
        super().__init__(name, description=description, **kwargs)


def _unit_definitions(used_units) -> Element:
    node = Element("UnitDefinitions")
    for unit in sorted(used_units):
        unit_node = SubElement(node, "Unit", {"name": unit})
        SubElement(unit_node, "BaseUnit", {k: str(v) for k, v in UNIT_DEFINITIONS[unit].items()})
    return node


def complete_model_description(root: Element, variables, output_dependencies,
                               initial_dependencies=None) -> Element:
    """Add UnitDefinitions and a complete ModelStructure to pythonfmu's model description.

    Parameters
    ----------
    root : Element
        ``fmiModelDescription`` as ``Fmi2Slave.to_xml`` returns it.
    variables : sequence of ScalarVariable
        The registered variables in value-reference order (index = value reference + 1).
    output_dependencies : dict
        Output name -> names of the inputs it depends on directly (empty: no feedthrough).
        A co-simulation output that is computed inside ``doStep`` and held has no direct
        dependency: setting the input does not change it until the next step.
    initial_dependencies : dict, optional
        Output name -> names of the inputs its initial value (at exitInitializationMode)
        depends on; defaults to ``output_dependencies``. Parameters are always added.

    Notes
    -----
    InitialUnknowns list their dependencies explicitly: every parameter plus the output's
    feedthrough inputs. Omitting the attribute would mean "depends on all knowns", inputs
    included, and an importer that analyses the initialisation (OMSimulator does) would then see
    an algebraic loop plant -> controller -> plant that does not exist.
    """
    used = {v.unit for v in variables if isinstance(v, UnitReal)}
    children = list(root)
    position = next(i for i, c in enumerate(children) if c.tag == "CoSimulation") + 1
    root.insert(position, _unit_definitions(used))

    index = {v.name: i + 1 for i, v in enumerate(variables)}
    if initial_dependencies is None:
        initial_dependencies = output_dependencies
    unknown = {n for table in (output_dependencies, initial_dependencies)
               for deps in table.values() for n in deps} - set(index)
    if unknown:
        raise ValueError(f"output_dependencies name unknown variables {sorted(unknown)}")
    parameters = [index[v.name] for v in variables
                  if v.causality is not None and v.causality.name == "parameter"]
    structure = root.find("ModelStructure")
    for child in list(structure):
        structure.remove(child)
    outputs = [v for v in variables if v.causality is not None and v.causality.name == "output"]
    if outputs:
        out_node = SubElement(structure, "Outputs")
        init_node = Element("InitialUnknowns")
        for v in outputs:
            deps = " ".join(str(index[n]) for n in output_dependencies.get(v.name, ()))
            attrib = {"index": str(index[v.name]), "dependencies": deps}
            if deps:
                attrib["dependenciesKind"] = " ".join("dependent" for _ in deps.split())
            SubElement(out_node, "Unknown", attrib)
            initial = sorted(set(parameters)
                             | {index[n] for n in initial_dependencies.get(v.name, ())})
            init_attrib = {"index": str(index[v.name]),
                           "dependencies": " ".join(map(str, initial))}
            if initial:
                init_attrib["dependenciesKind"] = " ".join("dependent" for _ in initial)
            SubElement(init_node, "Unknown", init_attrib)
        structure.append(init_node)
    return root
