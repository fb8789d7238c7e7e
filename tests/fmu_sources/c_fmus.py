"""Small C test FMUs for the importer, built for FMI 2.0 or 3.0 at test time.

Each model is one C file in this folder (on ``fmi_frame.h``) and a variable table below,
from which :func:`build` writes the modelDescription, compiles the binary with gcc against
the FMI headers fmpy ships, and zips the FMU (Model Exchange and Co-Simulation). Models:

- ``counter``: an Int32 count that steps every ``period`` s by time events;
- ``bouncing_ball``: a state event on the height, units from type definitions only;
- ``stopper``: ``x' = 1`` that asks to terminate at ``stop`` s;
- ``step_events``: ``x' = 1`` whose ``completedIntegratorStep`` asks for an event at each
  integer ``x`` (``n`` counts them) and to terminate at ``stop`` (Model Exchange only);
- ``feedthrough``: every variable type, inputs and parameters, copied to outputs;
- ``stiff``: the stiff lag ``x' = -k (x - sin t)``, ``k = 1e4`` 1/s;
- ``units``: constant outputs in units the FMU defines with ``<BaseUnit>`` (``metre``,
  ``millimetre``, ``degC``, ``m/s2``) and one it does not (``furlong``);
- ``bad_events``: at its time event at 0.5 s, an event iteration that never converges
  (``mode`` 1) or a next event time before the current time (``mode`` 2), Model Exchange
  only;
- ``discarder``: ``x' = 1`` whose Co-Simulation steps are discarded from ``discard_at`` s
  on, without a termination request.
"""

import re
import subprocess
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from xml.sax.saxutils import quoteattr

HERE = Path(__file__).parent


@dataclass(frozen=True)
class Var:
    """One model variable: its FMI 3 type and where the C model keeps it."""

    name: str
    type: str
    vr: int
    causality: str = "local"
    variability: str = "continuous"
    start: object = None
    unit: str | None = None
    declared: str | None = None
    derivative: int | None = None  # vr of the state this is the derivative of
    initial: str | None = None
    fmi3_only: bool = False


@dataclass(frozen=True)
class Model:
    """A test model: its C file, variables, type definitions and event indicators."""

    name: str
    variables: tuple
    types: dict = field(default_factory=dict)  # name -> ("Float64", unit) or ("Enum", items)
    indicators: tuple = ()  # vrs of the event indicator variables (FMI 3)
    step: float = 0.1
    needs_completed_step: bool = False  # FMI 3 (FMI 2 FMUs always need it by default)
    base_units: dict = field(default_factory=dict)  # unit name -> <BaseUnit> attributes


_D = "discrete"
_P = dict(causality="parameter", variability="fixed")

MODELS = {
    "counter": Model("counter", (
        Var("period", "Float64", 0, unit="s", start=1.0, **_P),
        Var("count", "Int32", 100, "output", _D),
    )),
    "bouncing_ball": Model("bouncing_ball", (
        Var("h", "Float64", 0, "output", start=1.0, declared="Position", initial="exact"),
        Var("v", "Float64", 1, "output", start=0.0, declared="Velocity", initial="exact"),
        Var("der(h)", "Float64", 2, declared="Velocity", derivative=0),
        Var("der(v)", "Float64", 3, declared="Acceleration", derivative=1),
        Var("g", "Float64", 4, start=9.81, declared="Acceleration", **_P),
        Var("e", "Float64", 5, start=0.7, unit="1", **_P),
    ), types={"Position": ("Float64", "m"), "Velocity": ("Float64", "m/s"),
              "Acceleration": ("Float64", "m/s2")}, indicators=(0,), step=0.01),
    "stopper": Model("stopper", (
        Var("x", "Float64", 0, "output", start=0.0, unit="s", initial="exact"),
        Var("der(x)", "Float64", 1, unit="1", derivative=0),
        Var("stop", "Float64", 2, unit="s", start=0.55, **_P),
    )),
    "step_events": Model("step_events", (
        Var("x", "Float64", 0, "output", start=0.0, unit="s", initial="exact"),
        Var("der(x)", "Float64", 1, unit="1", derivative=0),
        Var("stop", "Float64", 2, unit="s", start=3.25, **_P),
        Var("n", "Int32", 100, "output", _D),
    ), needs_completed_step=True),
    "stiff": Model("stiff", (
        Var("x", "Float64", 0, "output", start=0.0, unit="m", initial="exact"),
        Var("der(x)", "Float64", 1, unit="m/s", derivative=0),
        Var("k", "Float64", 2, unit="1/s", start=1e4, **_P),
    ), step=1e-3),
    "units": Model("units", (
        Var("length", "Float64", 0, "output", unit="metre"),
        Var("gap", "Float64", 1, "output", unit="millimetre"),
        Var("temperature", "Float64", 2, "output", unit="degC"),
        Var("acceleration", "Float64", 3, "output", unit="m/s2"),
        Var("distance", "Float64", 4, "output", unit="furlong"),
    ), base_units={"metre": {"m": 1}, "millimetre": {"m": 1, "factor": 1e-3},
                   "degC": {"K": 1, "offset": 273.15}, "m/s2": {"m": 1, "s": -2}}),
    "bad_events": Model("bad_events", (
        Var("mode", "Float64", 0, unit="1", start=1.0, **_P),
        Var("iterations", "Int32", 100, "output", _D),
    )),
    "discarder": Model("discarder", (
        Var("x", "Float64", 0, "output", start=0.0, unit="s", initial="exact"),
        Var("der(x)", "Float64", 1, unit="1", derivative=0),
        Var("discard_at", "Float64", 2, unit="s", start=0.35, **_P),
    )),
    "feedthrough": Model("feedthrough", (
        Var("float64_in", "Float64", 0, "input", start=0.0, unit="m"),
        Var("float64_out", "Float64", 1, "output", unit="m"),
        Var("float32_in", "Float32", 2, "input", start=0.0, fmi3_only=True),
        Var("float32_out", "Float32", 3, "output", fmi3_only=True),
        *(Var(f"{t.lower()}_{io}", t, 100 + 2 * k + j, "output" if j else "input", _D,
              start=None if j else 0, fmi3_only=t != "Int32")
          for k, t in enumerate(("Int8", "UInt8", "Int16", "UInt16", "Int32", "UInt32",
                                 "Int64", "UInt64")) for j, io in enumerate(("in", "out"))),
        Var("enum_in", "Enumeration", 116, "input", _D, start=1, declared="Mode"),
        Var("enum_out", "Enumeration", 117, "output", _D, declared="Mode"),
        Var("level", "Enumeration", 118, start=2, declared="Mode", **_P),
        Var("level_out", "Enumeration", 119, "output", _D, declared="Mode"),
        Var("bool_in", "Boolean", 200, "input", _D, start=False),
        Var("bool_out", "Boolean", 201, "output", _D),
        Var("string_in", "String", 300, "input", _D, start=""),
        Var("string_out", "String", 301, "output", _D),
        Var("label", "String", 302, start="", **_P),
        Var("label_out", "String", 303, "output", _D),
    ), types={"Mode": ("Enumeration", (("slow", 1), ("medium", 2), ("fast", 3)))}),
}


def _text(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    return repr(value) if isinstance(value, float) else str(value)


def _types_xml(model: Model, fmi: int) -> str:
    out = []
    for name, (kind, spec) in model.types.items():
        if kind == "Enumeration":
            items = "".join(f'<Item name="{n}" value="{v}"/>' for n, v in spec)
            out.append(f'<EnumerationType name="{name}">{items}</EnumerationType>' if fmi == 3
                       else f'<SimpleType name="{name}"><Enumeration>{items}</Enumeration>'
                            '</SimpleType>')
        else:
            out.append(f'<Float64Type name="{name}" unit="{spec}"/>' if fmi == 3
                       else f'<SimpleType name="{name}"><Real unit="{spec}"/></SimpleType>')
    return f"<TypeDefinitions>{''.join(out)}</TypeDefinitions>" if out else ""


def _attributes(v: Var, index_of: dict, fmi: int) -> tuple[str, str]:
    """(the variable's own attributes, its type element's attributes) as XML text."""
    own = f'name={quoteattr(v.name)} valueReference="{v.vr}" causality="{v.causality}"'
    variability = v.variability if v.type.startswith("Float") or v.variability != \
        "continuous" else "discrete"
    own += f' variability="{variability}"' + (f' initial="{v.initial}"' if v.initial else "")
    typed = ""
    if v.declared:
        typed += f' declaredType="{v.declared}"'
    if v.unit:
        typed += f' unit="{v.unit}"'
    if v.derivative is not None:
        typed += f' derivative="{v.derivative if fmi == 3 else index_of[v.derivative]}"'
    if v.start is not None and v.type != "String":
        typed += f' start="{_text(v.start)}"'
    return own, typed


def _variables_xml(model: Model, fmi: int) -> tuple[str, list]:
    variables = [v for v in model.variables if fmi == 3 or not v.fmi3_only]
    index_of = {v.vr: i + 1 for i, v in enumerate(variables)}
    out = ['<Float64 name="time" valueReference="999" causality="independent" '
           'variability="continuous"/>'] if fmi == 3 else []
    for v in variables:
        own, typed = _attributes(v, index_of, fmi)
        start = (f'<Start value={quoteattr(v.start)}/>' if fmi == 3 else "") \
            if v.type == "String" and v.start is not None else ""
        if fmi == 3:
            out.append(f"<{v.type} {own}{typed}>{start}</{v.type}>")
        else:
            kind = {"Float64": "Real", "Enumeration": "Enumeration", "Boolean": "Boolean",
                    "String": "String"}.get(v.type, "Integer")
            if v.type == "String" and v.start is not None:
                typed += f" start={quoteattr(v.start)}"
            out.append(f"<ScalarVariable {own}><{kind}{typed}/></ScalarVariable>")
    return "".join(out), variables


def _structure_xml(model: Model, variables: list, fmi: int) -> str:
    index_of = {v.vr: i + 1 for i, v in enumerate(variables)}
    outputs = [v.vr for v in variables if v.causality == "output"]
    derivatives = [v.vr for v in variables if v.derivative is not None]
    initial = [v.vr for v in variables if v.causality == "output" and v.initial != "exact"]
    initial += derivatives
    if fmi == 3:
        def rows(tag, vrs):
            return "".join(f'<{tag} valueReference="{vr}"/>' for vr in vrs)
        return (rows("Output", outputs) + rows("ContinuousStateDerivative", derivatives)
                + rows("InitialUnknown", initial) + rows("EventIndicator", model.indicators))

    def unknowns(tag, vrs):
        inner = "".join(f'<Unknown index="{index_of[vr]}"/>' for vr in vrs)
        return f"<{tag}>{inner}</{tag}>" if vrs else ""
    return (unknowns("Outputs", outputs) + unknowns("Derivatives", derivatives)
            + unknowns("InitialUnknowns", initial))


def model_description(model: Model, fmi: int) -> str:
    """The modelDescription.xml of ``model`` for FMI ``fmi`` (2 or 3)."""
    variables_xml, variables = _variables_xml(model, fmi)
    units = sorted({v.unit for v in variables if v.unit}
                   | {s for k, s in model.types.values() if k == "Float64"})
    units_xml = "".join(
        f'<Unit name="{u}">' + "<BaseUnit {}/>".format(" ".join(
            f'{k}="{v!r}"' for k, v in model.base_units[u].items())) + "</Unit>"
        if u in model.base_units else f'<Unit name="{u}"/>' for u in units)
    token = "instantiationToken" if fmi == 3 else "guid"
    n_z = "" if fmi == 3 else f' numberOfEventIndicators="{len(model.indicators)}"'
    needs = ' needsCompletedIntegratorStep="true"' * (fmi == 3 and model.needs_completed_step)
    interfaces = (f'<ModelExchange modelIdentifier="{model.name}"{needs}/>'
                  f'<CoSimulation modelIdentifier="{model.name}" '
                  'canHandleVariableCommunicationStepSize="true"'
                  + (' mightReturnEarlyFromDoStep="true"' if fmi == 3 else "") + "/>")
    return (f'<?xml version="1.0" encoding="UTF-8"?>\n<fmiModelDescription fmiVersion="{fmi}.0" '
            f'modelName="{model.name}" {token}="{{{model.name}-{fmi}}}"{n_z}>{interfaces}'
            f'<UnitDefinitions>{units_xml}</UnitDefinitions>' * bool(units)
            + f'{_types_xml(model, fmi)}<DefaultExperiment startTime="0" stopTime="1" '
            f'stepSize="{model.step!r}"/><ModelVariables>{variables_xml}</ModelVariables>'
            f'<ModelStructure>{_structure_xml(model, variables, fmi)}</ModelStructure>'
            '</fmiModelDescription>\n')


def _stubs(fmi: int, headers: Path) -> str:
    """C stubs returning an error for every FMI function the frame does not define."""
    declared = re.findall(rf"\b(fmi{fmi}\w+)TYPE\b", (headers / f"fmi{fmi}FunctionTypes.h")
                          .read_text())
    frame = (HERE / "fmi_frame.h").read_text()
    defined = set(re.findall(r"\b(fmi[23][A-Z]\w*)\(", frame))
    defined |= {f"fmi{fmi}{op}{name}" for name in re.findall(r"ACCESS\((\w+),", frame)
                for op in ("Get", "Set")}
    lines = []
    for name in sorted(set(declared) - defined):
        lines.append(f"void *{name}() {{ return 0; }}" if "Instantiate" in name
                     else f"int {name}() {{ return 3; }}")
    return "\n".join(lines) + "\n"


def build(name: str, fmi: int, folder: Path, stubs: bool = True) -> Path:
    """Build the FMU of model ``name`` for FMI ``fmi`` in ``folder``; return its path.

    Without ``stubs`` the binary lacks the FMI functions the frame does not define (a
    broken binary for the importer's error tests), and the FMU is named ``*_nostubs``.
    """
    import fmpy

    model = MODELS[name]
    headers = Path(fmpy.__file__).parent / "c-code"
    tag = f"{name}_fmi{fmi}" + ("" if stubs else "_nostubs")
    work = folder / tag
    work.mkdir(parents=True, exist_ok=True)
    (work / "stubs.c").write_text(_stubs(fmi, headers) if stubs else "")
    binary = work / f"{name}.so"
    done = subprocess.run(["gcc", "-shared", "-fPIC", "-std=c99", "-O1",
                           f"-DFMI_VERSION={fmi}", f"-I{headers}", f"-I{HERE}",
                           str(HERE / f"{name}.c"), str(work / "stubs.c"), "-o", str(binary),
                           "-lm"], capture_output=True, text=True)
    if done.returncode:
        raise RuntimeError(f"gcc failed on {name}.c (FMI {fmi}):\n{done.stderr}")
    platform = fmpy.platform if fmi == 2 else fmpy.platform_tuple
    path = folder / f"{tag}.fmu"
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as archive:
        archive.writestr("modelDescription.xml", model_description(model, fmi))
        archive.write(binary, f"binaries/{platform}/{name}.so")
    return path
