"""A native discrete-time block (:class:`~itsense_cosim.cosim.block.Block`) as an FMU.

The block's two Functions become the exporter's (:class:`~itsense_cosim.fmi.ExportableModel`):
``update`` is the Co-Simulation step, one block period per internal step, and ``output`` the
outputs, evaluated by the FMU with its current state and inputs, so a master that sets the
inputs at ``t_k`` and then reads the outputs sees what the block gives at ``t_k`` (its
feedthrough included). A discrete block has no continuous dynamics: Model Exchange holds its
state constant (``der(x) = 0``), so only Co-Simulation reproduces the block.

FMI names: input ports ``force`` of size 3 become ``force[1..3]``, outputs likewise; the
state components keep the block's names under ``state.`` (``state.phase``), which keeps them
apart from outputs of the same name; parameters keep their names.
"""

import casadi as ca
import numpy as np

from ..cosim.block import Block
from ..errors import ParameterError
from ._layout import element_names
from .model import ExportableModel, Variable

__all__ = ["block_exportable", "fmi_names", "STATE_PREFIX"]

STATE_PREFIX = "state."
"""Prefix of a block's state components among the FMU's variables."""


def fmi_names(name: str, size: int) -> list[str]:
    """FMI names of the ``size`` components of port ``name``, as the exporter names them.

    ``name`` itself for a scalar, else ``name[1]`` .. ``name[size]`` (a column vector)."""
    return element_names(name, (size, 1))


def _unit(unit: str) -> str:
    return "" if unit == "1" else unit


def block_exportable(block: Block, period: float, p=None, x0=None,
                     description: str = "") -> ExportableModel:
    """The exporter's model of ``block``, advancing ``period`` per Co-Simulation step.

    Parameters
    ----------
    block : Block
        The discrete-time block; its ``output`` and ``update`` must expand to SX.
    period : float
        The block's period (s): the FMU's internal step, so every communication step is a
        whole multiple of it.
    p : array_like, optional
        Parameter values written as the FMU's start values (the block's defaults if None).
    x0 : array_like, optional
        Initial state written as the states' start values (zeros if None).
    description : str
        One line for the FMU; a default naming the block if empty.

    Returns
    -------
    ExportableModel

    Raises
    ------
    ParameterError
        For a wrong period or vector length.
    """
    if not isinstance(block, Block):
        raise ParameterError(f"block: expected a Block, got {type(block).__name__}")
    if not (isinstance(period, int | float) and np.isfinite(period) and period > 0):
        raise ParameterError(f"period: expected a step > 0 s, got {period!r}")
    p = block.default_parameters() if p is None else np.asarray(p, dtype=float).ravel()
    x0 = np.zeros(block.nx) if x0 is None else np.asarray(x0, dtype=float).ravel()
    if p.size != block.n_params or x0.size != block.nx:
        raise ParameterError(f"block {block.name!r}: expected {block.n_params} parameters and "
                             f"{block.nx} states, got {p.size} and {x0.size}")
    x = ca.SX.sym("x", block.nx)
    u = ca.SX.sym("u", sum(port.size for port in block.inputs))
    par = ca.SX.sym("p", block.n_params)
    split = np.cumsum([0] + [port.size for port in block.inputs]).tolist()
    args = [x, *ca.vertsplit(u, split), par] if block.inputs else [x, par]
    io = ["x", "u", "p"]
    outs = block.output.expand()(*args)
    outs = outs if isinstance(outs, (list, tuple)) else [outs]
    outputs = ca.Function("outputs", [x, u, par], list(outs), io,
                          [port.name for port in block.outputs])
    step = ca.Function("step", [x, u, par], [block.update.expand()(*args)], io, ["x_next"])
    rhs = ca.Function("rhs", [x, u, par], [ca.DM.zeros(block.nx)], io, ["xdot"])
    state_units = [_unit(s.unit) for s in block.states for _ in range(s.size)]
    states = [Variable(STATE_PREFIX + name, unit, float(v), f"{block.name} state {name}")
              for name, unit, v in zip(block.state_names(), state_units, x0, strict=True)]
    inputs = [Variable(name, _unit(port.unit), 0.0, port.description or f"input {port.name}")
              for port in block.inputs for name in fmi_names(port.name, port.size)]
    parameters = [Variable(par_.name, _unit(par_.unit), float(v), par_.description)
                  for par_, v in zip(block.parameters, p, strict=True)]
    output_variables = [Variable(port.name, _unit(port.unit),
                                 description=port.description or f"output {port.name}")
                        for port in block.outputs]
    return ExportableModel(
        name=block.name, rhs=rhs, outputs=outputs, step=step, step_size=float(period),
        states=states, inputs=inputs, parameters=parameters,
        output_variables=output_variables,
        description=description or f"discrete-time block {block.name!r}, period {period:g} s",
    )
