"""A scenario's closed loop as an SSP archive (System Structure and Parameterization 1.0).

The archive (``.ssp``, a zip) holds:

- ``SystemStructure.ssd``: one Component per FMU with its Connectors (inputs, outputs and
  the parameters the parameter set binds), typed ``ssc:Real`` with their unit; the loop's
  connections component by component (:data:`~itsense_cosim.scenarios.loop.CONNECTIONS`,
  ``plant.force_sensor[1] -> sensor.force_true[1]`` ...); the units with their SI base-unit
  exponents; the scenario's duration as the DefaultExperiment;
- ``resources/plant.fmu``, ``resources/sensor.fmu``, ``resources/controller.fmu``: FMI 2
  (or 3) Co-Simulation FMUs built by :func:`~itsense_cosim.fmi.export_fmu`, the plant from
  :func:`~itsense_cosim.fmi.plant_fmu.plant_exportable` (the scenario's scheme and plant
  step), the sensor and controller from their native blocks
  (:func:`~itsense_cosim.fmi.block_fmu.block_exportable`, one control period per step);
- ``resources/plant.ssv``, ``sensor.ssv``, ``controller.ssv``: the scenario's value of every
  parameter of each FMU (SI, with its unit), bound to its component by a ParameterBinding.

The FMUs' parameters start at their blocks' defaults, so the parameter set is what makes the
system the scenario's; their states start at the scenario's initial state (the finger at rest
at ``finger.initial_joint_angles``), which is not a parameter. The sensor's ``noise`` inputs
are left unconnected at 0: the archive runs the ideal-noise sensor (quantisation, filter,
latency and bias as the scenario sets them). The online surface estimators are not part of
the archive: they do not act on the loop (native runs feed them after the run too).
"""

import tempfile
import xml.etree.ElementTree as ET
from dataclasses import replace
from pathlib import Path

import numpy as np

from ..errors import ParameterError
from ..scenarios.loop import CONNECTIONS, build_loop
from ._layout import element_names
from .block_fmu import block_exportable
from .export import export_fmu, write_archive
from .plant_fmu import plant_exportable
from .units import base_unit_attributes

__all__ = ["SSD_NAME", "export_ssp", "parameter_values", "ssp_components",
           "ssv_name", "system_structure"]

SSD_NAME = "SystemStructure.ssd"
"""The system structure's file name in the archive, fixed by the standard."""

_NS = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
       "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
       "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues"}
for _prefix, _uri in _NS.items():
    ET.register_namespace(_prefix, _uri)


def _tag(qualified: str) -> str:
    prefix, name = qualified.split(":")
    return f"{{{_NS[prefix]}}}{name}"


def ssv_name(component: str) -> str:
    """The file name of the parameter set of ``component`` in the archive."""
    return f"resources/{component}.ssv"


def ssp_components(loop) -> list:
    """The loop's units as ``(name, ExportableModel, parameter values)``.

    Parameters
    ----------
    loop : Loop
        A built scenario loop (:func:`~itsense_cosim.scenarios.loop.build_loop`).

    Returns
    -------
    list of (str, ExportableModel, dict)
        Plant, sensor and controller; each model's parameters at their defaults and its
        states at the loop's initial state; the dict maps each parameter's FMI name to
        the scenario's value (SI).
    """
    sim = loop.scenario.values["simulation"]
    split_p = np.cumsum([b.n_params for b in loop.blocks])[:-1]
    split_x = np.cumsum([b.nx for b in loop.blocks])[:-1]
    ps, xs = np.split(loop.p, split_p), np.split(loop.x0, split_x)
    plant_block, *others = loop.blocks
    q0 = loop.scenario.values["finger"]["initial_joint_angles"]
    plant = plant_exportable(loop.model, sim["scheme"], sim["plant_step"], q0=q0)
    plant = replace(plant, name=plant_block.name, states=[
        replace(v, start=float(x)) for v, x in zip(plant.states, xs[0], strict=True)])
    models = [plant] + [block_exportable(b, loop.period, x0=x) for b, x in
                        zip(others, xs[1:], strict=True)]
    return [(m.name, m, {v.name: float(value) for v, value in
                         zip(m.parameters, p, strict=True)})
            for m, p in zip(models, ps, strict=True)]


def _unit_element(parent, unit: str, units: dict) -> None:
    """Give ``parent`` (an ``ssc:Real``) the ``unit`` attribute and note the unit, unless it
    is dimensionless or has no integer base-unit exponents (which SSP cannot declare)."""
    attributes = base_unit_attributes(unit) if unit not in ("", "1") else None
    if attributes is not None:
        parent.set("unit", unit)
        units[unit] = attributes


def _connectors(model, bound, units: dict):
    """The ``ssd:Connectors`` of one component: its inputs, outputs and bound parameters."""
    connectors = ET.Element(_tag("ssd:Connectors"))
    groups = [("input", [(v.name, v.unit) for v in model.inputs])]
    groups.append(("output", [(name, v.unit) for v, names in
                              zip(model.output_variables, _output_names(model), strict=True)
                              for name in names]))
    groups.append(("parameter", [(v.name, v.unit) for v in model.parameters
                                 if v.name in bound]))
    for kind, variables in groups:
        for name, unit in variables:
            connector = ET.SubElement(connectors, _tag("ssd:Connector"), name=name, kind=kind)
            _unit_element(ET.SubElement(connector, _tag("ssc:Real")), unit, units)
    return connectors


def _output_names(model) -> list[list[str]]:
    """FMI names of each output's elements, as the exporter names them."""
    f = model.outputs
    return [element_names(v.name, f.size_out(i))
            for i, v in enumerate(model.output_variables)]


def _connections(loop_connections, elements: dict):
    """``ssd:Connections`` of the loop, one per scalar component; ``elements`` maps
    ``(component, port)`` to its FMI variables' names."""
    connections = ET.Element(_tag("ssd:Connections"))
    for c in loop_connections:
        (su, sp), (tu, tp) = c.source.split("."), c.target.split(".")
        for a, b in zip(elements[(su, sp)], elements[(tu, tp)], strict=True):
            ET.SubElement(connections, _tag("ssd:Connection"), startElement=su,
                          startConnector=a, endElement=tu, endConnector=b)
    return connections


def _units_element(tag: str, units: dict):
    element = ET.Element(_tag(tag))
    for name in sorted(units):
        unit = ET.SubElement(element, _tag("ssc:Unit"), name=name)
        ET.SubElement(unit, _tag("ssc:BaseUnit"), units[name])
    return element


def system_structure(name: str, components, connections, stop_time: float,
                     description: str = "") -> str:
    """The text of ``SystemStructure.ssd``.

    Parameters
    ----------
    name : str
        The system's name (the scenario's).
    components : list of (str, ExportableModel, dict)
        As :func:`ssp_components` gives; each becomes ``resources/<name>.fmu``, its bound
        parameters the keys of the dict.
    connections : sequence of Connection
        Port to port, ``"unit.port"``; split into one connection per scalar component.
    stop_time : float
        DefaultExperiment stop time (s).
    description : str
        The system's description.

    Returns
    -------
    str
        The XML document.
    """
    root = ET.Element(_tag("ssd:SystemStructureDescription"), version="1.0", name=name)
    system = ET.SubElement(root, _tag("ssd:System"), name=name, description=description)
    members = ET.SubElement(system, _tag("ssd:Elements"))
    units, elements = {}, {}
    for comp, model, values in components:
        element = ET.SubElement(members, _tag("ssd:Component"), name=comp,
                                type="application/x-fmu-sharedlibrary",
                                source=f"resources/{comp}.fmu")
        element.append(_connectors(model, values, units))
        bindings = ET.SubElement(element, _tag("ssd:ParameterBindings"))
        ET.SubElement(bindings, _tag("ssd:ParameterBinding"), source=ssv_name(comp))
        elements.update({(comp, v.name): names for v, names in
                         zip(model.output_variables, _output_names(model), strict=True)})
        for v in model.inputs:
            elements.setdefault((comp, v.name.partition("[")[0]), []).append(v.name)
    system.append(_connections(connections, elements))
    root.append(_units_element("ssd:Units", units))
    ET.SubElement(root, _tag("ssd:DefaultExperiment"), startTime="0",
                  stopTime=repr(float(stop_time)))
    ET.indent(root)
    return ET.tostring(root, encoding="unicode", xml_declaration=True) + "\n"


def parameter_values(name: str, model, values: dict) -> str:
    """The text of one component's parameter set.

    Parameters
    ----------
    name : str
        The set's name.
    model : ExportableModel
        The component's model, for the parameters' units.
    values : dict
        Parameter FMI name -> value (SI).

    Returns
    -------
    str
        The XML document; each parameter with its SI unit where SSP can declare it.
    """
    root = ET.Element(_tag("ssv:ParameterSet"), version="1.0", name=name)
    parameters = ET.SubElement(root, _tag("ssv:Parameters"))
    units = {}
    unit_of = {v.name: v.unit for v in model.parameters}
    for par, value in values.items():
        entry = ET.SubElement(parameters, _tag("ssv:Parameter"), name=par)
        _unit_element(ET.SubElement(entry, _tag("ssv:Real"), value=repr(value)),
                      unit_of[par], units)
    if units:
        root.append(_units_element("ssv:Units", units))
    ET.indent(root)
    return ET.tostring(root, encoding="unicode", xml_declaration=True) + "\n"


def export_ssp(scenario, path, fmi_version: int = 2) -> Path:
    """Write ``scenario``'s closed loop as an SSP archive (see the module docstring).

    Parameters
    ----------
    scenario : Scenario
        A loaded scenario (:func:`~itsense_cosim.scenarios.scenario.load_scenario`), its
        plant native (``simulation.plant = "native"``) or an exported FMU.
    path : str or Path
        Target ``.ssp`` file, or an existing folder to write ``<scenario name>.ssp`` into.
        Written to a temporary file beside it and renamed.
    fmi_version : {2, 3}
        FMI version of the FMUs. libcosim reads FMI 2 only.

    Returns
    -------
    Path
        The written archive.

    Raises
    ------
    ParameterError
        For a bad target or FMI version, or a model the exporter refuses.
    FMUExportError
        When an FMU does not compile.
    """
    if fmi_version not in (2, 3):
        raise ParameterError(f"fmi_version: expected 2 or 3, got {fmi_version!r}")
    target = Path(path)
    if target.is_dir():
        target = target / f"{scenario.values['name']}.ssp"
    if target.suffix != ".ssp" or not target.parent.is_dir():
        raise ParameterError(f"out: expected an existing folder or a .ssp file in one, got "
                             f"{str(path)!r}")
    loop = build_loop(scenario)
    components = ssp_components(loop)
    name = scenario.values["name"]
    with tempfile.TemporaryDirectory(prefix="itsense-ssp-") as tmp:
        root = Path(tmp)
        (root / "resources").mkdir()
        for comp, model, values in components:
            export_fmu(model, root / "resources" / f"{comp}.fmu", fmi_version=fmi_version,
                       stop_time=scenario.values["duration"], default_step=loop.period)
            (root / ssv_name(comp)).write_text(parameter_values(name, model,
                                                                values))
        (root / SSD_NAME).write_text(system_structure(
            name, components, CONNECTIONS, scenario.values["duration"],
            scenario.values.get("description", "")))
        return write_archive(root, target)

