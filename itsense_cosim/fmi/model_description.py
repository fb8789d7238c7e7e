"""modelDescription.xml (FMI 2.0 and 3.0) and buildDescription.xml (FMI 3.0) of an export.

Choices documented for importers: states are local continuous variables with
``initial="exact"``; inputs are continuous inputs; parameters have ``variability="fixed"``
(settable until the end of Initialization Mode, which keeps a rollback-able FMU state
independent of parameter changes); outputs are continuous outputs computed from
(x, u, p). There are no event indicators and no discrete states.
"""

import xml.etree.ElementTree as ET

from .._version import __version__
from ._layout import FlatModel, ScalarVariable
from .units import base_unit_attributes

__all__ = ["build_description", "model_description"]

LOG_CATEGORY = ("logStatusError",
                "Errors: illegal call sequences, unknown value references, out-of-range or "
                "non-finite values, failed evaluations")


def _num(value: float) -> str:
    return repr(float(value))


def _unit_definitions(flat: FlatModel) -> ET.Element:
    definitions = ET.Element("UnitDefinitions")
    for unit in sorted({v.unit for v in flat.variables if v.unit}):
        element = ET.SubElement(definitions, "Unit", name=unit)
        base = base_unit_attributes(unit)
        if base is not None:
            ET.SubElement(element, "BaseUnit", base)
    return definitions


def _causality(v: ScalarVariable) -> dict[str, str]:
    return {
        "time": {"causality": "independent", "variability": "continuous"},
        "state": {"causality": "local", "variability": "continuous", "initial": "exact"},
        "derivative": {"causality": "local", "variability": "continuous"},
        "input": {"causality": "input", "variability": "continuous"},
        "parameter": {"causality": "parameter", "variability": "fixed", "initial": "exact"},
        "output": {"causality": "output", "variability": "continuous"},
    }[v.kind]


def _value_attributes(v: ScalarVariable, fmi_version: int) -> dict[str, str]:
    attrs = {}
    if v.unit:
        attrs["unit"] = v.unit
    if v.min is not None:
        attrs["min"] = _num(v.min)
    if v.max is not None:
        attrs["max"] = _num(v.max)
    if v.nominal is not None:
        attrs["nominal"] = _num(v.nominal)
    if v.kind in ("state", "input", "parameter"):
        attrs["start"] = _num(v.start)
    if v.kind == "derivative":
        # FMI 2 refers to the state by its 1-based index, FMI 3 by value reference; index =
        # value reference + 1 because variables are listed in value-reference order.
        attrs["derivative"] = str(v.state_vr + 1 if fmi_version == 2 else v.state_vr)
    return attrs


def _interfaces(flat: FlatModel, fmi_version: int, sources: list[str]) -> list[ET.Element]:
    model_id = flat.model.name
    if fmi_version == 2:
        common = {"modelIdentifier": model_id, "canNotUseMemoryManagementFunctions": "true",
                  "canGetAndSetFMUstate": "true", "canSerializeFMUstate": "true",
                  "providesDirectionalDerivative": "true"}
        me = ET.Element("ModelExchange", common, completedIntegratorStepNotNeeded="true")
        cs = ET.Element("CoSimulation", common, canHandleVariableCommunicationStepSize="true")
        for element in (me, cs):
            files = ET.SubElement(element, "SourceFiles")
            for name in sources:
                if name.endswith(".c"):
                    ET.SubElement(files, "File", name=name)
        return [me, cs]
    common = {"modelIdentifier": model_id, "canGetAndSetFMUState": "true",
              "canSerializeFMUState": "true", "providesDirectionalDerivatives": "true"}
    me = ET.Element("ModelExchange", common, needsCompletedIntegratorStep="false")
    cs = ET.Element("CoSimulation", common, canHandleVariableCommunicationStepSize="true",
                    fixedInternalStepSize=_num(flat.model.step_size), hasEventMode="false")
    return [me, cs]


def _model_variables(flat: FlatModel, fmi_version: int) -> ET.Element:
    variables = ET.Element("ModelVariables")
    for v in flat.variables:
        head = {"name": v.name, "valueReference": str(v.vr)}
        if v.description:
            head["description"] = v.description
        head.update(_causality(v))
        if fmi_version == 2:
            scalar = ET.SubElement(variables, "ScalarVariable", head)
            ET.SubElement(scalar, "Real", _value_attributes(v, 2))
        else:
            ET.SubElement(variables, "Float64", head | _value_attributes(v, 3))
    return variables


def _model_structure(flat: FlatModel, fmi_version: int) -> ET.Element:
    structure = ET.Element("ModelStructure")
    outputs, derivatives = flat.of_kind("output"), flat.of_kind("derivative")
    initial = sorted(outputs + derivatives, key=lambda v: v.vr)
    if fmi_version == 2:
        def unknown(parent, v, with_deps=True):
            attrs = {"index": str(v.vr + 1)}
            if with_deps:
                attrs["dependencies"] = " ".join(str(d + 1) for d in v.dependencies)
            ET.SubElement(parent, "Unknown", attrs)

        for tag, group in (("Outputs", outputs), ("Derivatives", derivatives)):
            if group:
                parent = ET.SubElement(structure, tag)
                for v in group:
                    unknown(parent, v)
        if initial:
            parent = ET.SubElement(structure, "InitialUnknowns")
            for v in initial:
                unknown(parent, v, with_deps=False)
        return structure
    for tag, group in (("Output", outputs), ("ContinuousStateDerivative", derivatives)):
        for v in group:
            ET.SubElement(structure, tag, valueReference=str(v.vr),
                          dependencies=" ".join(str(d) for d in v.dependencies))
    for v in initial:
        ET.SubElement(structure, "InitialUnknown", valueReference=str(v.vr))
    return structure


def model_description(flat: FlatModel, fmi_version: int, token: str, sources: list[str],
                      stop_time: float, default_step: float) -> str:
    """The modelDescription.xml text.

    Parameters
    ----------
    flat : FlatModel
        The flattened model.
    fmi_version : {2, 3}
        FMI version.
    token : str
        GUID (FMI 2) or instantiation token (FMI 3), ``{8-4-4-4-12}``.
    sources : list of str
        Files in ``sources/`` (FMI 2 lists the ``.c`` files in ``SourceFiles``).
    stop_time, default_step : float
        DefaultExperiment stop time and communication step (s).
    """
    model = flat.model
    root = ET.Element("fmiModelDescription", {
        "fmiVersion": "2.0" if fmi_version == 2 else "3.0",
        "modelName": model.name,
        ("guid" if fmi_version == 2 else "instantiationToken"): token,
        "description": model.description,
        "version": model.version,
        "generationTool": f"itsense-cosim {__version__}",
        "variableNamingConvention": "structured",
    })
    if fmi_version == 2:
        root.set("numberOfEventIndicators", "0")
    root.extend(_interfaces(flat, fmi_version, sources))
    units = _unit_definitions(flat)
    if len(units):
        root.append(units)
    categories = ET.SubElement(root, "LogCategories")
    ET.SubElement(categories, "Category", name=LOG_CATEGORY[0], description=LOG_CATEGORY[1])
    ET.SubElement(root, "DefaultExperiment", startTime="0.0", stopTime=_num(stop_time),
                  stepSize=_num(default_step))
    root.append(_model_variables(flat, fmi_version))
    root.append(_model_structure(flat, fmi_version))
    ET.indent(root)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode")


def build_description(model_identifier: str, sources: list[str]) -> str:
    """The FMI 3 ``sources/buildDescription.xml`` text of ``model_identifier``.

    It lists every ``.c`` file of ``sources`` (file names), as C99, linked with ``m``.
    """
    root = ET.Element("fmiBuildDescription", fmiVersion="3.0")
    config = ET.SubElement(root, "BuildConfiguration", modelIdentifier=model_identifier)
    files = ET.SubElement(config, "SourceFileSet", language="C99")
    for name in sources:
        if name.endswith(".c"):
            ET.SubElement(files, "SourceFile", name=name)
    ET.SubElement(config, "Library", name="m")
    ET.indent(root)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode")
