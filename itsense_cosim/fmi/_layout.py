"""The exported model flattened to scalar FMI variables and four code-generated Functions.

Value references: 0 is time; then the states, their derivatives, the inputs, the parameters
and the flattened outputs, each a contiguous block in that order. The C core relies on this
order (the VR_* macros that codegen.py writes into model_config.h).
"""

from dataclasses import dataclass

import casadi as ca

from ..errors import ParameterError
from .model import ExportableModel
from .units import derivative_unit

__all__ = ["FlatModel", "ScalarVariable", "element_names", "flatten"]


@dataclass(frozen=True)
class ScalarVariable:
    """One scalar FMI variable; ``kind`` is time, state, derivative, input, parameter, output.

    ``dependencies`` lists the value references of the states and inputs a derivative or
    output depends on (structurally, from the CasADi Jacobian sparsity).
    """

    vr: int
    name: str
    kind: str
    unit: str = ""
    start: float | None = None
    description: str = ""
    min: float | None = None
    max: float | None = None
    nominal: float | None = None
    state_vr: int | None = None
    dependencies: tuple[int, ...] = ()


@dataclass(frozen=True)
class FlatModel:
    """Scalar variables (index = value reference) and the SX Functions the C code calls.

    ``functions`` maps the C symbol to a Function with inputs (x, u, p) (``itsfmu_jvp`` also
    takes the direction (dx, du, dp) stacked) and one dense output: ``itsfmu_rhs`` gives
    xdot, ``itsfmu_outputs`` the stacked outputs, ``itsfmu_step`` x_next, ``itsfmu_jvp`` the
    directional derivative of (xdot, y).
    """

    model: ExportableModel
    variables: tuple[ScalarVariable, ...]
    functions: dict

    def of_kind(self, kind: str) -> list[ScalarVariable]:
        """The variables of ``kind`` (``"state"``, ``"input"`` ...), in value-reference order."""
        return [v for v in self.variables if v.kind == kind]

    def first_vr(self, kind: str) -> int:
        """Value reference where the block of ``kind`` starts (even when it is empty)."""
        order = ("time", "state", "derivative", "input", "parameter", "output")
        return sum(len(self.of_kind(k)) for k in order[: order.index(kind)])


def _as_sx(name: str, f: ca.Function) -> ca.Function:
    if f.is_a("SXFunction"):
        return f
    try:
        return f.expand()
    except RuntimeError as exc:
        raise ParameterError(
            f"{name}: cannot be expanded to an SX Function for code generation ({exc})"
        ) from exc


def element_names(name: str, shape: tuple[int, int]) -> list[str]:
    """The FMI names of a variable's scalar elements, column-major as ``casadi.vec`` orders them.

    Parameters
    ----------
    name : str
        The variable's name.
    shape : tuple of int
        Its ``(rows, columns)``.

    Returns
    -------
    list of str
        ``name`` for a scalar, ``name[i]`` for a column, ``name[i,j]`` for a matrix; 1-based.
    """
    rows, cols = shape
    if shape == (1, 1):
        return [name]
    if cols == 1:
        return [f"{name}[{i + 1}]" for i in range(rows)]
    return [f"{name}[{i + 1},{j + 1}]" for j in range(cols) for i in range(rows)]


def _dependencies(expr: ca.SX, known: ca.SX, known_vrs: list[int]) -> list[tuple[int, ...]]:
    sparsity = ca.jacobian(expr, known).sparsity()
    rows = [[] for _ in range(expr.numel())]
    for r, c in zip(*sparsity.get_triplet(), strict=True):
        rows[r].append(known_vrs[c])
    return [tuple(sorted(deps)) for deps in rows]


def flatten(model: ExportableModel) -> FlatModel:
    """Check ``model`` and flatten it; raises ParameterError on any inconsistency."""
    model.check()
    rhs, out = (_as_sx(n, getattr(model, n)) for n in ("rhs", "outputs"))
    nx, nu, n_p = len(model.states), len(model.inputs), len(model.parameters)
    x, u, p = ca.SX.sym("x", nx), ca.SX.sym("u", nu), ca.SX.sym("p", n_p)
    xdot = ca.densify(rhs(x, u, p))
    ys = out.call([x, u, p])
    y = ca.vertcat(*[ca.vec(ca.densify(yi)) for yi in ys]) if ys else ca.SX(0, 1)
    # A step with branches (DOPRI5's bisections) stays MX: expanded, it would compute every
    # branch. CasADi's code generation writes either kind.
    kind = ca.SX if model.step.is_a("SXFunction") else ca.MX
    xs, us, ps = kind.sym("x", nx), kind.sym("u", nu), kind.sym("p", n_p)
    step_fn = ca.Function("itsfmu_step", [xs, us, ps], [ca.densify(model.step(xs, us, ps))])
    z = ca.vertcat(x, u, p)
    dz = ca.SX.sym("dz", z.numel())
    jvp = ca.densify(ca.jtimes(ca.vertcat(xdot, y), z, dz))
    functions = {
        "itsfmu_rhs": ca.Function("itsfmu_rhs", [x, u, p], [xdot]),
        "itsfmu_outputs": ca.Function("itsfmu_outputs", [x, u, p], [y]),
        "itsfmu_step": step_fn,
        "itsfmu_jvp": ca.Function("itsfmu_jvp", [x, u, p, dz], [jvp]),
    }

    vr_x, vr_u = 1, 1 + 2 * nx
    known_vrs = [vr_x + i for i in range(nx)] + [vr_u + i for i in range(nu)]
    xu = ca.vertcat(x, u)
    xdot_deps = _dependencies(xdot, xu, known_vrs)
    y_deps = _dependencies(y, xu, known_vrs)

    variables = [ScalarVariable(0, "time", "time", unit="s", description="Simulation time")]
    for s in model.states:
        variables.append(ScalarVariable(
            len(variables), s.name, "state", s.unit, s.start, s.description, nominal=s.nominal
        ))
    for i, s in enumerate(model.states):
        variables.append(ScalarVariable(
            len(variables), f"der({s.name})", "derivative", derivative_unit(s.unit),
            description=f"Time derivative of {s.name}", state_vr=vr_x + i,
            dependencies=xdot_deps[i],
        ))
    for kind, group in (("input", model.inputs), ("parameter", model.parameters)):
        for v in group:
            variables.append(ScalarVariable(
                len(variables), v.name, kind, v.unit, v.start, v.description, v.min, v.max
            ))
    k = 0
    for meta, yi in zip(model.output_variables, ys, strict=True):
        for element in element_names(meta.name, yi.shape):
            variables.append(ScalarVariable(
                len(variables), element, "output", meta.unit, description=meta.description,
                dependencies=y_deps[k],
            ))
            k += 1
    names = [v.name for v in variables]
    duplicates = sorted({n for n in names if names.count(n) > 1})
    if duplicates:
        raise ParameterError(f"model: variable names must be unique, repeated: {duplicates}")
    return FlatModel(model, tuple(variables), functions)
