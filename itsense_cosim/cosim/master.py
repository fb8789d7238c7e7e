"""A fixed-step co-simulation master over units: native blocks and FMUs behind one interface.

A :class:`Unit` has named input and output ports (:class:`~itsense_cosim.cosim.block.Port`:
size, unit), parameters and a state it keeps itself, and advances by communication steps
with its inputs held. :class:`BlockUnit` adapts a native :class:`Block`;
:class:`~itsense_cosim.cosim.fmu_unit.FMUUnit` wraps an FMI 2 or 3 FMU. Connections are
``Connection("unit.port", "unit.port")`` as for :func:`~itsense_cosim.cosim.compose.compose`,
checked by :func:`check_connections` (existence, causality, size, unit, every input driven
once, no algebraic loop: :func:`~itsense_cosim.cosim.graph.check_graph`, as for a
composition) before anything runs.

Each macro step ``H`` of :class:`Master` does, at ``t_k = k H``:

1. resolve the outputs at ``t_k``: set the inputs of the feedthrough units from their
   drivers in the graph's order, then those of the other units, so every input holds its
   driver's output at ``t_k`` (the semantics of
   :func:`~itsense_cosim.cosim.compose.compose`), and record;
2. advance: ``"jacobi"`` steps every unit with those inputs; ``"gauss-seidel"`` steps the
   units one after the other in the given order, each reading the outputs its drivers
   have after their own step (a driver later in the order is still at ``t_k``).

``"jacobi-lagged"`` is what masters without feedthrough resolution compute (libcosim's and
ecos' fixed-step algorithms): the outputs are resolved at the start time only; after each
step every connection carries the output its source has right after stepping, a
feedthrough unit's evaluated with its previous inputs, so each feedthrough unit on a path
delays it by one macro step.

Multi-rate: a unit whose ``step_size`` is ``H / n`` takes ``n`` steps of it per macro step
with its inputs held (e.g. plant substeps within the controller period).

A unit that asks to stop (an FMU's termination request) sets ``terminated_at``; the run
then ends after that macro step with one last row at the earliest such time, and the
frame's ``attrs["terminated"]`` maps each stopped unit to its time.

Ports may be typed (:class:`~itsense_cosim.cosim.fmu_variables.TypedPort`: integers,
Booleans, strings, enumerations): a connection joins ports of one type, and enumerations
with the same items; native ports are Float64. Records keep each port's type.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from ..errors import ParameterError, SimulationError
from .block import Block, Port, find_port
from .fmu_variables import port_dtype
from .graph import Connection, check_graph, split_ref

if TYPE_CHECKING:  # imported where a run builds its frame (_frame)
    import pandas as pd

__all__ = ["ALGORITHMS", "BlockUnit", "Master", "Unit", "check_connections"]

ALGORITHMS = ("jacobi", "gauss-seidel", "jacobi-lagged")


class Unit(ABC):
    """What the master needs from a co-simulation unit.

    Subclasses implement :meth:`setup`, :meth:`set_input`, :meth:`get_output` and
    :meth:`do_step`, and set the attributes below.

    Attributes
    ----------
    name : str
        Unique within a co-simulation.
    inputs, outputs : tuple of Port
        Its signals with sizes and units.
    parameters : tuple
        Parameter descriptions (``name``, ``unit``, ``default``).
    feedthrough : bool
        Whether an output depends on an input at the same instant.
    step_size : float or None
        Communication step (s) it is advanced by; None takes the master's step.
    terminated_at : float or None
        The time (s) the unit stopped at when it asked to terminate; None while it runs.
    """

    name: str
    inputs: tuple = ()
    outputs: tuple = ()
    parameters: tuple = ()
    feedthrough: bool = True
    step_size: float | None = None
    terminated_at: float | None = None

    def port(self, name: str, *, output: bool = True) -> Port:
        """The output port ``name``, or the input port with ``output`` False.

        Raises ParameterError naming the ports there are when there is none.
        """
        return find_port(self.outputs if output else self.inputs, name, f"unit {self.name!r}",
                         "output" if output else "input")

    @abstractmethod
    def setup(self, start_time: float) -> None:
        """(Re)start at ``start_time`` (s) from the initial state and parameters."""

    @abstractmethod
    def set_input(self, name: str, value: np.ndarray) -> None:
        """Hold input port ``name`` at ``value`` from now on."""

    @abstractmethod
    def get_output(self, name: str) -> np.ndarray:
        """Current value of output port ``name`` (with the current inputs)."""

    @abstractmethod
    def do_step(self, time: float, step: float) -> None:
        """Advance from ``time`` by ``step`` (s) with the inputs held."""

    def close(self) -> None:
        """Release resources (instances, extracted files); by default there are none."""
        return


class BlockUnit(Unit):
    """A native discrete-time :class:`Block` as a unit advancing one ``period`` per step.

    Parameters
    ----------
    block : Block
        The block; its name is the unit's name.
    period : float
        The block's period (s): its ``update`` advances exactly this much.
    p : array_like, optional
        Parameter vector (the block's defaults if None).
    x0 : array_like, optional
        Initial state (zeros if None).
    """

    def __init__(self, block: Block, period: float, p=None, x0=None):
        if not isinstance(block, Block):
            raise ParameterError(f"block: expected a Block, got {type(block).__name__}")
        if not (isinstance(period, int | float) and math.isfinite(period) and period > 0):
            raise ParameterError(f"period: expected a step > 0 s, got {period!r}")
        self.block = block
        self.name = block.name
        self.inputs, self.outputs = block.inputs, block.outputs
        self.parameters = block.parameters
        self.feedthrough = block.feedthrough
        self.step_size = float(period)
        self.p = _vector(f"unit {self.name!r}: p", block.default_parameters() if p is None
                         else p, block.n_params)
        self.x0 = _vector(f"unit {self.name!r}: x0", np.zeros(block.nx) if x0 is None else x0,
                          block.nx)
        self.setup(0.0)

    def setup(self, start_time: float) -> None:
        self.x = self.x0.copy()
        self.u = {p.name: np.zeros(p.size) for p in self.inputs}
        self._outputs = None

    def set_input(self, name: str, value) -> None:
        port = self.port(name, output=False)
        self.u[name] = _vector(f"unit {self.name!r}: input {name}", value, port.size)
        self._outputs = None

    def get_output(self, name: str) -> np.ndarray:
        self.port(name)
        if self._outputs is None:
            res = self.block.output.call(self._args())
            self._outputs = {k: np.asarray(v, dtype=float).ravel() for k, v in res.items()}
        return self._outputs[name]

    def do_step(self, time: float, step: float) -> None:
        if abs(step - self.step_size) > 1e-9 * self.step_size:
            raise ParameterError(f"unit {self.name!r}: a block advances by its period "
                                 f"{self.step_size:g} s, not {step:g} s")
        self.x = np.asarray(self.block.update.call(self._args())["x_next"], dtype=float).ravel()
        self._outputs = None

    def _args(self) -> dict:
        return {"x": ca.DM(self.x), "p": ca.DM(self.p),
                **{k: ca.DM(v) for k, v in self.u.items()}}


def _vector(what: str, value, size: int) -> np.ndarray:
    arr = np.asarray(value, dtype=float).reshape(-1)
    if arr.size != size:
        raise ParameterError(f"{what}: expected {size} values, got {arr.size}")
    if not np.all(np.isfinite(arr)):
        raise ParameterError(f"{what}: expected finite values, got {arr}")
    return arr


def check_connections(units, connections, external=()) -> list:
    """Check the co-simulation graph and return the units in feedthrough order.

    Parameters
    ----------
    units : sequence of Unit
        The units, with unique names.
    connections : sequence of Connection
        ``source`` an output, ``target`` an input, both ``"unit.port"``.
    external : iterable of str
        Inputs ``"unit.port"`` the caller drives instead of a connection.

    Raises
    ------
    ParameterError
        Listing every problem: unknown units or ports, wrong causality, size or unit
        mismatches, inputs driven twice or not at all, algebraic loops; then type
        mismatches (see the module docstring).
    """
    units = list(units)
    for u in units:
        if not isinstance(u, Unit):
            raise ParameterError(f"units: expected Unit objects, got {type(u).__name__}")
    for c in connections:
        if not isinstance(c, Connection):
            raise ParameterError(f"connections: expected Connection objects, got {c!r}")
    order = check_graph(units, connections, tuple(external), kind="unit")
    by_name = {u.name: u for u in units}
    problems = []
    for c in connections:
        (su, sp), (tu, tp) = split_ref(c.source, "source"), split_ref(c.target, "target")
        src, dst = by_name[su].port(sp), by_name[tu].port(tp, output=False)
        kinds = [getattr(p, "type", "Float64") for p in (src, dst)]
        if kinds[0] != kinds[1]:
            problems.append(f"{c.source} -> {c.target}: types {kinds[0]} and {kinds[1]} "
                            "differ")
        elif getattr(src, "items", ()) != getattr(dst, "items", ()):
            problems.append(f"{c.source} -> {c.target}: enumerations differ ({src.items} "
                            f"and {dst.items})")
    if problems:
        raise ParameterError("co-simulation graph: " + "; ".join(problems))
    return order


class Master:
    """Fixed-step co-simulation of connected units.

    Parameters
    ----------
    units : sequence of Unit
        In the order Gauss-Seidel steps them.
    connections : sequence of Connection
        See :func:`check_connections`.
    step : float
        Macro (communication) step ``H`` (s); every unit's ``step_size`` must divide it.
    external : dict, optional
        ``{"unit.port": value}`` for inputs no unit drives: an array held constant, or a
        callable ``f(t) -> array`` evaluated at each macro step.
    algorithm : {"jacobi", "gauss-seidel", "jacobi-lagged"}
        See the module docstring.
    """

    def __init__(self, units, connections, step: float, external=None,
                 algorithm: str = "jacobi"):
        if algorithm not in ALGORITHMS:
            raise ParameterError(f"algorithm: expected one of {ALGORITHMS}, got {algorithm!r}")
        if not (isinstance(step, int | float) and math.isfinite(step) and step > 0):
            raise ParameterError(f"step: expected a macro step > 0 s, got {step!r}")
        self.units = list(units)
        self.connections = list(connections)
        self.external = dict(external or {})
        self.step = float(step)
        self.algorithm = algorithm
        self.order = check_connections(self.units, self.connections, self.external)
        self.substeps = {}
        for u in self.units:
            h = self.step if u.step_size is None else u.step_size
            n = round(self.step / h)
            if n < 1 or abs(n * h - self.step) > 1e-9 * self.step:
                raise ParameterError(f"unit {u.name!r}: its step {h:g} s does not divide the "
                                     f"master step {self.step:g} s")
            self.substeps[u.name] = (n, self.step / n)
        self._drivers = {}
        for c in self.connections:
            self._drivers.setdefault(split_ref(c.target, "target")[0], []).append(
                (split_ref(c.target, "target")[1], *split_ref(c.source, "source")))
        self._by_name = {u.name: u for u in self.units}
        # Feedthrough units in graph order (their drivers are fed before them), then the
        # others, whose outputs do not depend on their inputs: every input then holds its
        # driver's output at the same instant.
        self._resolution = ([u for u in self.order if u.feedthrough]
                            + [u for u in self.order if not u.feedthrough])

    def _feed(self, unit: Unit, t: float) -> None:
        for port, src_unit, src_port in self._drivers.get(unit.name, []):
            unit.set_input(port, self._by_name[src_unit].get_output(src_port))
        for ref, value in self.external.items():
            name, port = split_ref(ref, "external")
            if name == unit.name:
                unit.set_input(port, value(t) if callable(value) else value)

    def _advance(self, unit: Unit, t: float) -> None:
        n, h = self.substeps[unit.name]
        for i in range(n):
            unit.do_step(t + i * h, h)
            if unit.terminated_at is not None:
                return

    def run(self, n_steps: int, record=None, start_time: float = 0.0) -> pd.DataFrame:
        """Restart every unit and run ``n_steps`` macro steps.

        Parameters
        ----------
        n_steps : int
            Number of macro steps.
        record : iterable of str, optional
            Output ports ``"unit.port"`` to record; every output of every unit if None.
        start_time : float
            Time (s) of the first macro step.

        Returns
        -------
        pandas.DataFrame
            One row per macro step, at its start: ``time`` (s), then one column per port
            component, named ``<unit>_<component>`` (e.g. ``plant_force_sensor_1``), of
            its port's type; ``attrs["units"]`` maps every column to its unit. When a
            unit terminates, a last row at its stop time and ``attrs["terminated"]``.

        Raises
        ------
        SimulationError
            When a unit fails or an output becomes non-finite; ``partial`` holds the
            records so far.
        """
        n = int(n_steps)
        if n < 1 or n != n_steps:
            raise ParameterError(f"n_steps: expected an integer >= 1, got {n_steps!r}")
        refs = ([f"{u.name}.{p.name}" for u in self.units for p in u.outputs] if record is None
                else list(record))
        ports = []
        for ref in refs:
            name, port = split_ref(ref, "record")
            if name not in self._by_name:
                raise ParameterError(f"record {ref!r}: no unit {name!r}")
            ports.append((self._by_name[name], self._by_name[name].port(port)))
        columns = ["time"] + [f"{u.name}_{c}" for u, p in ports for c in p.component_names()]
        units = {"time": "s"} | {f"{u.name}_{c}": p.unit for u, p in ports
                                 for c in p.component_names()}
        dtypes = [np.dtype(float)] + [port_dtype(p) for _, p in ports for _ in range(p.size)]
        rows, stopped, t = [], {}, start_time
        try:
            for u in self.units:
                u.setup(start_time)
                if u.terminated_at is not None:
                    raise SimulationError(f"unit {u.name!r} asked to terminate during its "
                                          "initialization", time=start_time)
            lagged = self.algorithm == "jacobi-lagged"
            for k in range(n):
                t = start_time + k * self.step
                rows.append(self._record(t, ports, columns, resolve=not (lagged and k)))
                for u in self.units:
                    if self.algorithm == "gauss-seidel":
                        self._feed(u, t)
                    self._advance(u, t)
                if lagged:
                    self._transfer(t + self.step)
                stopped = {u.name: u.terminated_at for u in self.units
                           if u.terminated_at is not None}
                if stopped:
                    # A unit asked to stop: one last row at the earliest stop, then the end.
                    rows.append(self._record(min(stopped.values()), ports, columns))
                    break
        except SimulationError as exc:
            exc.partial = _frame(rows, columns, units, dtypes)
            raise
        except Exception as exc:
            raise SimulationError(f"{type(exc).__name__}: {exc}", time=t,
                                  partial=_frame(rows, columns, units, dtypes)) from exc
        frame = _frame(rows, columns, units, dtypes)
        if stopped:
            frame.attrs["terminated"] = stopped
        return frame

    def _transfer(self, t: float) -> None:
        """Set every input at once to its source's present output (``"jacobi-lagged"``):
        all outputs are read before any input changes."""
        values = [(unit, port, self._by_name[src].get_output(src_port))
                  for unit in self.units
                  for port, src, src_port in self._drivers.get(unit.name, [])]
        for unit, port, value in values:
            unit.set_input(port, value)
        for ref, value in self.external.items():
            name, port = split_ref(ref, "external")
            self._by_name[name].set_input(port, value(t) if callable(value) else value)

    def _record(self, t: float, ports, columns, resolve: bool = True):
        """Resolve the outputs at ``t`` (see the module docstring; unless ``resolve`` is
        False) and return the row.

        An array when every port is float (the common case, kept fast), else a list of
        Python values of the ports' types.
        """
        if resolve:
            for u in self._resolution:
                self._feed(u, t)
        values = [np.asarray(u.get_output(p.name)) for u, p in ports]
        if all(v.dtype.kind == "f" for v in values):
            row = np.concatenate([[t], *values])
            finite = np.isfinite(row)
        else:
            # Only floats can be non-finite; integers, Booleans and strings are left out.
            finite = np.concatenate([[math.isfinite(t)]] + [
                np.isfinite(v) if v.dtype.kind == "f" else np.ones(v.size, bool)
                for v in values])
            row = [t]
            for value in values:
                row.extend(value.tolist())
        if not finite.all():
            bad = [c for c, ok in zip(columns, finite, strict=True) if not ok]
            raise SimulationError(f"non-finite outputs {bad[:5]}", time=t)
        return row

    def close(self) -> None:
        """Close every unit."""
        for u in self.units:
            u.close()


def _frame(rows, columns, units, dtypes) -> pd.DataFrame:
    import pandas as pd  # here: a composed loop imports this module, not a master run

    if all(d == np.dtype(float) for d in dtypes):
        frame = pd.DataFrame(np.array(rows, dtype=float).reshape(len(rows), len(columns)),
                             columns=columns)
    else:
        table = np.array(rows, dtype=object).reshape(len(rows), len(columns))
        frame = pd.DataFrame({c: table[:, i].astype(d) for i, (c, d) in
                              enumerate(zip(columns, dtypes, strict=True))}, columns=columns)
    frame.attrs["units"] = units
    return frame
