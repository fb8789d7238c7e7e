"""What the FMU exporter needs from a model: CasADi Functions plus per-variable metadata."""

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass

import casadi as ca

from ..errors import ParameterError
from ..units import parse_unit

__all__ = ["ExportableModel", "Variable"]

_IDENTIFIER = r"[A-Za-z_][A-Za-z0-9_]*"
_PART = rf"{_IDENTIFIER}(\[[0-9]+(,[0-9]+)*\])?"
# FMI "structured" naming convention, without quoted names and der(): enough for a model.
_STRUCTURED_NAME = re.compile(rf"^{_PART}(\.{_PART})*$")
_C_IDENTIFIER = re.compile(rf"^{_IDENTIFIER}$")


@dataclass(frozen=True)
class Variable:
    """Metadata of one state, input, parameter or output.

    Parameters
    ----------
    name : str
        FMI name in the structured naming convention, e.g. ``"q"``, ``"arm.q[2]"``. For an
        output of the ``outputs`` Function it must equal that output's name; its elements
        become ``name`` (1x1), ``name[i]`` (column vector) or ``name[i,j]`` (matrix), 1-based.
    unit : str
        SI unit, e.g. ``"m"``, ``"N.m"`` or ``"N m"``, ``"rad/s"``; ``""`` for dimensionless.
    start : float
        Start value (states, inputs) or default value (parameters); ignored for outputs.
    description : str
        One line for the FMI ``description`` attribute.
    min, max : float, optional
        Allowed range, for parameters and inputs only; the FMU refuses values outside it.
    nominal : float, optional
        Nominal magnitude of a state, for the importer's error control (default 1).
    """

    name: str
    unit: str = ""
    start: float = 0.0
    description: str = ""
    min: float | None = None
    max: float | None = None
    nominal: float | None = None

    def check(self, role: str, *, ranged: bool, nominal: bool) -> None:
        """Raise ParameterError unless this variable is valid in its role.

        Parameters
        ----------
        role : str
            Where the variable sits, e.g. ``"parameters[2]"``, named in the error.
        ranged : bool
            Whether ``min`` and ``max`` are allowed (parameters and inputs); the start
            value must then lie within them.
        nominal : bool
            Whether a ``nominal`` value is allowed (states).
        """
        if not isinstance(self.name, str) or not _STRUCTURED_NAME.match(self.name):
            raise ParameterError(
                f"{role}.name: expected an FMI structured name such as 'q' or 'arm.q[1]', "
                f"got {self.name!r}"
            )
        parse_unit(self.unit, f"{role}.unit")
        if not math.isfinite(self.start):
            raise ParameterError(f"{role}.start: expected a finite number, got {self.start!r}")
        if not ranged and (self.min is not None or self.max is not None):
            raise ParameterError(f"{role}: min/max are only allowed for parameters and inputs")
        lo = -math.inf if self.min is None else self.min
        hi = math.inf if self.max is None else self.max
        if math.isnan(lo) or math.isnan(hi) or lo > hi:
            raise ParameterError(f"{role}: expected min <= max, got [{self.min}, {self.max}]")
        if ranged and not lo <= self.start <= hi:
            raise ParameterError(
                f"{role}.start: {self.start!r} is outside [{self.min}, {self.max}]"
            )
        if self.nominal is not None and (
            not nominal or not math.isfinite(self.nominal) or self.nominal <= 0
        ):
            raise ParameterError(f"{role}.nominal: only for states, and a finite value > 0")


@dataclass(frozen=True)
class ExportableModel:
    """A model in the shape the FMU exporter expects.

    Parameters
    ----------
    name : str
        Model name; also the FMI ``modelIdentifier`` and the shared library's name, so a
        C identifier.
    rhs : casadi.Function
        ``rhs(x, u, p) -> xdot``, the continuous-time dynamics (Model Exchange).
    outputs : casadi.Function
        ``outputs(x, u, p) -> (y1, y2, ...)``, named outputs of any dense or sparse shape.
    step : casadi.Function
        ``step(x, u, p) -> x_next``, one step of ``step_size`` of the integration scheme
        (Co-Simulation).
    step_size : float
        Step (s) that ``step`` advances; a Co-Simulation communication step must be a whole
        multiple of it.
    states, inputs, parameters : sequence of Variable
        One per element of ``x``, ``u``, ``p``, in order.
    output_variables : sequence of Variable
        One per output of ``outputs``, in order, named as the Function names them.
    description : str
        One line for the FMU.
    version : str
        Model version written into the FMU.
    """

    name: str
    rhs: ca.Function
    outputs: ca.Function
    step: ca.Function
    step_size: float
    states: Sequence[Variable]
    inputs: Sequence[Variable]
    parameters: Sequence[Variable]
    output_variables: Sequence[Variable]
    description: str = ""
    version: str = "1.0"

    def check(self) -> None:
        """Raise ParameterError naming the first inconsistency between Functions and metadata."""
        if not isinstance(self.name, str) or not _C_IDENTIFIER.match(self.name):
            raise ParameterError(f"name: expected a C identifier, got {self.name!r}")
        if not (isinstance(self.step_size, int | float) and math.isfinite(self.step_size)
                and self.step_size > 0):
            raise ParameterError(f"step_size: expected a value > 0 (s), got {self.step_size!r}")
        sizes = (len(self.states), len(self.inputs), len(self.parameters))
        for fname in ("rhs", "outputs", "step"):
            _check_signature(fname, getattr(self, fname), sizes)
        for fname in ("rhs", "step"):
            f = getattr(self, fname)
            if f.n_out() != 1 or f.size_out(0) != (sizes[0], 1):
                raise ParameterError(
                    f"{fname}: expected one output of shape ({sizes[0]}, 1), got "
                    f"{[f.size_out(i) for i in range(f.n_out())]}"
                )
        names = self.outputs.name_out()
        given = [v.name for v in self.output_variables]
        if names != given:
            raise ParameterError(
                f"output_variables: expected one Variable per output of `outputs`, named "
                f"{names}, got {given}"
            )
        groups = (
            ("states", self.states, False, True),
            ("inputs", self.inputs, True, False),
            ("parameters", self.parameters, True, False),
            ("output_variables", self.output_variables, False, False),
        )
        for role, variables, ranged, nominal in groups:
            for i, var in enumerate(variables):
                if not isinstance(var, Variable):
                    raise ParameterError(f"{role}[{i}]: expected a Variable, got {var!r}")
                var.check(f"{role}[{i}]", ranged=ranged, nominal=nominal)


def _check_signature(fname: str, f, sizes: tuple[int, int, int]) -> None:
    if not isinstance(f, ca.Function):
        raise ParameterError(f"{fname}: expected a casadi.Function, got {type(f).__name__}")
    got = [f.size_in(i) for i in range(f.n_in())]
    want = [(n, 1) for n in sizes]
    if got != want:
        raise ParameterError(
            f"{fname}: expected inputs (x, u, p) of shapes {want} (from the metadata), got {got}"
        )
    if f.has_free():
        raise ParameterError(f"{fname}: has free symbols {f.get_free()}")
