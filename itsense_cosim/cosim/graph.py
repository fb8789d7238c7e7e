"""The co-simulation graph: connections between ports and the one check of them.

Composed blocks (:func:`~itsense_cosim.cosim.compose.compose`) and the master's units
(:func:`~itsense_cosim.cosim.master.check_connections`) are checked by the same rules
before anything runs: every node and port exists with the right causality, every input is
driven exactly once (by a connection or as an external input), the two ends of a connection
have the same size and unit (:func:`~itsense_cosim.units.same_unit`), and no algebraic loop
runs through nodes with direct feedthrough. A node is anything with ``name``, ``inputs``,
``outputs`` (tuples of :class:`~itsense_cosim.cosim.block.Port`), ``feedthrough`` and,
optionally, ``parameters``.
"""

from dataclasses import dataclass

from ..errors import ParameterError
from ..units import same_unit

__all__ = ["Connection", "check_graph", "graph_problems", "split_ref"]

_GRAPH_NAMES = {"block": "block graph", "unit": "co-simulation graph"}


@dataclass(frozen=True)
class Connection:
    """``target`` input ``"node.port"`` is driven by ``source`` output ``"node.port"``."""

    source: str
    target: str


def split_ref(ref: str, what: str, kind: str = "unit") -> tuple[str, str]:
    """Split a reference ``"node.port"`` into its two names.

    Parameters
    ----------
    ref : str
        The reference, ``"node.port"``.
    what : str
        What the reference is, for the error message (``"external"``, ``"connection"``).
    kind : str
        What the nodes are called in the error message (``"unit"`` or ``"block"``).

    Raises
    ------
    ParameterError
        When ``ref`` is not two non-empty names joined by a dot.
    """
    node, sep, port = ref.partition(".")
    if not sep or not node or not port:
        raise ParameterError(f"{what} {ref!r}: expected '{kind}.port'")
    return node, port


def _find(node, port: str, want_output: bool, ref: str, kind: str):
    """The port, or None and the reason it cannot be used that way."""
    own = {p.name: p for p in (node.outputs if want_output else node.inputs)}
    if port in own:
        return own[port], ""
    other = {p.name for p in (node.inputs if want_output else node.outputs)}
    params = {p.name for p in getattr(node, "parameters", ())}
    have, need = ("input", "output") if want_output else ("output", "input")
    if port in other:
        return None, f"{ref} is an {have}, not an {need} (causality)"
    if port in params:
        return None, f"{ref} is a parameter, not an {need}: set it on the {kind}"
    known = ", ".join(sorted(own)) or "none"
    return None, f"{kind} {node.name!r} has no {need} {port!r} ({need}s: {known})"


def _external_problems(by_name, external, kind: str) -> list[str]:
    """The problems of the external inputs: malformed, unknown or not an input."""
    problems = []
    for ref in external:
        try:
            name, port = split_ref(ref, "external input", kind)
        except ParameterError as exc:
            problems.append(str(exc))
            continue
        if name not in by_name:
            problems.append(f"external input {ref}: no {kind} {name!r}")
            continue
        found, why = _find(by_name[name], port, False, ref, kind)
        if found is None:
            problems.append(f"external input {ref}: {why}")
    return problems


def _connection_problems(by_name, c, kind: str) -> tuple[list[str], bool]:
    """The problems of connection ``c``, and whether both of its ports exist."""
    label = f"connection {c.source} -> {c.target}"
    try:
        sn, sp = split_ref(c.source, "source", kind)
        tn, tp = split_ref(c.target, "target", kind)
    except ParameterError as exc:
        return [f"{label}: {exc}"], False
    missing = [n for n in (sn, tn) if n not in by_name]
    if missing:
        return [f"{label}: no {kind} {missing[0]!r} ({kind}s: {', '.join(by_name)})"], False
    src, why_s = _find(by_name[sn], sp, True, c.source, kind)
    dst, why_t = _find(by_name[tn], tp, False, c.target, kind)
    problems = [f"{label}: {why}" for why in (why_s, why_t) if why]
    if src is None or dst is None:
        return problems, False
    if src.size != dst.size:
        problems.append(f"{label}: sizes {src.size} and {dst.size} differ")
    if not same_unit(src.unit, dst.unit):
        problems.append(f"{label}: units {src.unit!r} and {dst.unit!r} differ")
    return problems, True


def _feedthrough_order(nodes, by_name, drivers: dict) -> list[str]:
    """Names of ``nodes`` in evaluation order; those on an algebraic loop are left out.

    Kahn's algorithm over feedthrough edges: a node's outputs are ready once every node
    feeding one of its inputs directly has produced its outputs.
    """
    deps = {n.name: set() for n in nodes}
    for target, source in drivers.items():
        tn, sn = target.partition(".")[0], source.partition(".")[0]
        if by_name[tn].feedthrough and by_name[sn].feedthrough:
            deps[tn].add(sn)
    order, ready = [], [n.name for n in nodes if not deps[n.name]]
    while ready:
        name = ready.pop(0)
        order.append(name)
        for other, d in deps.items():
            if name in d:
                d.discard(name)
                if not d and other not in order and other not in ready:
                    ready.append(other)
    return order


def _analyse(nodes, connections, external, kind: str):
    """``(problems, by_name, drivers)`` of the graph, without the algebraic-loop check."""
    problems, by_name = [], {}
    for n in nodes:
        if n.name in by_name:
            problems.append(f"two {kind}s are named {n.name!r}")
        by_name[n.name] = n
    problems += _external_problems(by_name, external, kind)
    driven, drivers = set(external), {}
    for c in connections:
        found, usable = _connection_problems(by_name, c, kind)
        problems += found
        if not usable:
            continue
        if c.target in driven:
            problems.append(f"input {c.target} is driven twice")
        driven.add(c.target)
        drivers[c.target] = c.source
    problems += [f"input {n.name}.{p.name} is not connected" for n in nodes for p in n.inputs
                 if f"{n.name}.{p.name}" not in driven]
    return problems, by_name, drivers


def _examine(nodes, connections, external, kind: str) -> tuple[list[str], list]:
    """The graph's problems and, if there are none, its nodes in evaluation order."""
    nodes = list(nodes)
    problems, by_name, drivers = _analyse(nodes, connections, tuple(external), kind)
    if problems:
        return problems, []
    order = _feedthrough_order(nodes, by_name, drivers)
    if len(order) != len(nodes):
        loop = sorted(n.name for n in nodes if n.name not in order)
        return [f"algebraic loop through {', '.join(loop)}"], []
    return [], [by_name[name] for name in order]


def graph_problems(nodes, connections, external=(), kind: str = "block") -> list[str]:
    """Every problem of the graph of ``nodes`` wired by ``connections``.

    Parameters
    ----------
    nodes : sequence
        Blocks or units (see the module docstring), with unique names.
    connections : sequence of Connection
        ``source`` an output, ``target`` an input, both ``"node.port"``.
    external : iterable of str
        Inputs ``"node.port"`` the caller drives instead of a connection.
    kind : {"block", "unit"}
        What the nodes are called in the messages.

    Returns
    -------
    list of str
        One line per problem: unknown nodes or ports, wrong causality, size or unit
        mismatches, inputs driven twice or not at all; if there is none of those, an
        algebraic loop. Empty for a valid graph.
    """
    return _examine(nodes, connections, external, kind)[0]


def check_graph(nodes, connections, external=(), kind: str = "block") -> list:
    """Return ``nodes`` in evaluation order after checking their graph.

    Parameters
    ----------
    nodes, connections, external, kind
        As for :func:`graph_problems`.

    Returns
    -------
    list
        The nodes, each feedthrough node after the feedthrough nodes that drive it.

    Raises
    ------
    ParameterError
        Listing every problem :func:`graph_problems` finds.
    """
    problems, order = _examine(nodes, connections, external, kind)
    if problems:
        raise ParameterError(f"invalid {_GRAPH_NAMES.get(kind, kind + ' graph')}:\n  "
                             + "\n  ".join(problems))
    return order
