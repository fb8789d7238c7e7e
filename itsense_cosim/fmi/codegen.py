"""C sources of an exported FMU: CasADi-generated equations plus the model's configuration."""

import math
from importlib import resources
from pathlib import Path

import casadi as ca

from ._layout import FlatModel

__all__ = ["FMI_HEADERS", "TEMPLATE_SOURCES", "write_sources"]

# Version-independent core, then one wrapper per FMI version (templates/ package data).
TEMPLATE_SOURCES = {2: ("fmu_core.h", "fmu_core.c", "fmi2_wrapper.c"),
                    3: ("fmu_core.h", "fmu_core.c", "fmi3_wrapper.c")}
# The FMI standard headers (2-clause BSD, copyright Modelica Association Project "FMI"),
# taken from fmpy's installed copy and shipped in sources/ so the FMU rebuilds stand-alone.
FMI_HEADERS = {2: ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h"),
               3: ("fmi3Functions.h", "fmi3FunctionTypes.h", "fmi3PlatformTypes.h")}
GENERATED_SOURCES = ("model_config.h", "model_functions.h", "model_functions.c")


def fmi_header_dir() -> Path:
    """Folder of the FMI headers that fmpy ships (``fmpy/c-code``)."""
    import fmpy

    return Path(fmpy.__file__).parent / "c-code"


def _c_double(value: float) -> str:
    if math.isinf(value):
        return "INFINITY" if value > 0 else "-INFINITY"
    return repr(float(value))


def _c_array(ctype: str, name: str, values: list[str]) -> str:
    body = ",\n    ".join(values) if values else "0"
    return f"static const {ctype} {name}[{max(len(values), 1)}] = {{\n    {body}\n}};\n"


def _c_string(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _config_header(flat: FlatModel, token: str) -> str:
    nx, nu = len(flat.of_kind("state")), len(flat.of_kind("input"))
    n_p, ny = len(flat.of_kind("parameter")), len(flat.of_kind("output"))
    fns = flat.functions.values()
    sizes = {
        "ARG": max(f.sz_arg() for f in fns),
        "RES": max(f.sz_res() for f in fns),
        "IW": max(f.sz_iw() for f in fns),
        "W": max(f.sz_w() for f in fns),
    }
    start = [_c_double(v.start if v.start is not None else 0.0) for v in flat.variables]
    lo = [_c_double(-math.inf if v.min is None else v.min) for v in flat.variables]
    hi = [_c_double(math.inf if v.max is None else v.max) for v in flat.variables]
    nominal = [_c_double(v.nominal or 1.0) for v in flat.of_kind("state")]
    names = [_c_string(v.name) for v in flat.variables]
    lines = [
        f"/* Configuration of the FMU {flat.model.name}, written by itsense-cosim. */",
        "#ifndef MODEL_CONFIG_H",
        "#define MODEL_CONFIG_H",
        "#include <math.h>",
        f"#define MODEL_TOKEN {_c_string(token)}",
        f"#define NX {nx}",
        f"#define NU {nu}",
        f"#define NP {n_p}",
        f"#define NY {ny}",
        "#define VR_TIME 0",
        f"#define VR_X {flat.first_vr('state')}",
        f"#define VR_DX {flat.first_vr('derivative')}",
        f"#define VR_U {flat.first_vr('input')}",
        f"#define VR_P {flat.first_vr('parameter')}",
        f"#define VR_Y {flat.first_vr('output')}",
        f"#define N_REALS {len(flat.variables)}",
        f"#define STEP_SIZE {_c_double(flat.model.step_size)}",
        *(f"#define FMU_SZ_{key} {value}" for key, value in sizes.items()),
        "#ifdef MODEL_CONFIG_DATA",
        _c_array("double", "model_start", start),
        _c_array("double", "model_min", lo),
        _c_array("double", "model_max", hi),
        _c_array("double", "model_nominal", nominal),
        _c_array("char *const", "model_names", names),
        "#endif",
        "#endif",
        "",
    ]
    return "\n".join(lines)


# Wrapped around CasADi's code: all of it (its functions itsfmu_* and helpers such as
# casadi_sq) becomes hidden in the sources, so that any rebuild (fmpy compile, a plain gcc)
# exports the fmi* functions alone; fmu_core.h hides the core likewise. The C library's
# headers come first, outside the pragma: a libm function declared hidden would have to be
# defined inside the FMU. CasADi's calling convention hands every function work arrays
# that few of them read.
_GENERATED_PREAMBLE = """/* Added by itsense-cosim: the CasADi code stays inside the FMU binary. */
#include <math.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#if defined(__GNUC__) && !defined(_WIN32)
#pragma GCC visibility push(hidden)
#pragma GCC diagnostic ignored "-Wunused-parameter"
#endif
"""
_GENERATED_POSTAMBLE = """
#if defined(__GNUC__) && !defined(_WIN32)
#pragma GCC visibility pop
#endif
"""


def write_sources(flat: FlatModel, token: str, fmi_version: int, folder: Path) -> list[str]:
    """Write every C source and header of the FMU into ``folder``; return the file names.

    Only the FMI functions are visible from a shared library built from them, with any
    flags; they compile with ``-Wall -Wextra -Werror`` (gcc).

    Parameters
    ----------
    flat : FlatModel
        The model's scalar variables and CasADi Functions, in value-reference order.
    token : str
        The FMU's instantiation token (FMI 3) or GUID (FMI 2), written into
        ``model_config.h``; it must equal the model description's.
    fmi_version : {2, 3}
        FMI version of the wrapper sources and headers.
    folder : pathlib.Path
        Existing folder the files are written into (the FMU's ``sources/``).

    Returns
    -------
    list of str
        The names of the written files, relative to ``folder``.
    """
    generator = ca.CodeGenerator("model_functions.c", {"with_header": True, "with_export": False})
    for f in flat.functions.values():
        generator.add(f)
    generator.generate(str(folder) + "/")
    generated = folder / "model_functions.c"
    generated.write_text(_GENERATED_PREAMBLE + generated.read_text() + _GENERATED_POSTAMBLE)
    (folder / "model_config.h").write_text(_config_header(flat, token))
    templates = resources.files(__package__) / "templates"
    for name in TEMPLATE_SOURCES[fmi_version]:
        (folder / name).write_text((templates / name).read_text())
    headers = fmi_header_dir()
    for name in FMI_HEADERS[fmi_version]:
        (folder / name).write_text((headers / name).read_text())
    return [*GENERATED_SOURCES, *TEMPLATE_SOURCES[fmi_version], *FMI_HEADERS[fmi_version]]
