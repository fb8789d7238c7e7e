"""Composition of blocks into one block, with the graph checked before anything runs.

The check is :func:`~itsense_cosim.cosim.graph.check_graph`, the master's too.
"""

from dataclasses import replace

import casadi as ca

from .block import Block, Port
from .graph import check_graph, split_ref

__all__ = ["compose"]


def compose(name: str, blocks, connections, external=()) -> Block:
    """One block equivalent to ``blocks`` wired by ``connections``.

    The result's state is the concatenation of the blocks' states (in the given order of
    ``blocks``), its parameters those of the blocks prefixed ``"block."``, its inputs the
    ``external`` inputs (named ``block_port``), and its outputs every output of every block
    (named ``block_port``). ``info["step"]`` is ``(x, inputs..., p) -> (x_next, y)`` with
    ``y`` every output stacked, evaluating each block once.

    Parameters
    ----------
    name : str
        The composed block's name.
    blocks : sequence of Block
        The blocks, with unique names; their order is that of the state and parameters.
    connections : sequence of Connection
        ``source`` an output, ``target`` an input, both ``"block.port"``.
    external : iterable of str
        Inputs ``"block.port"`` left open, which become the composed block's inputs.

    Returns
    -------
    Block

    Raises
    ------
    ParameterError
        When the graph is invalid (:func:`~itsense_cosim.cosim.graph.check_graph`).
    """
    order = check_graph(blocks, connections, external, kind="block")
    xs = {b.name: ca.MX.sym(f"x_{b.name}", b.nx) for b in blocks}
    ps = {b.name: ca.MX.sym(f"p_{b.name}", b.n_params) for b in blocks}
    ext_ports, ext_syms = _external_inputs(blocks, external)
    values, x_next = _one_period(blocks, order, connections, xs, ps, ext_syms)
    args = [ca.vertcat(*xs.values()), *(ext_syms[r] for r in external),
            ca.vertcat(*ps.values())]
    in_names = ["x", *[q.name for q in ext_ports], "p"]
    out_ports = [_flat(b.name, q) for b in blocks for q in b.outputs]
    ys = [values[f"{b.name}.{q.name}"] for b in blocks for q in b.outputs]
    output = ca.Function(f"{name}_output", args, ys, in_names, [q.name for q in out_ports])
    update = ca.Function(f"{name}_update", args, [x_next], in_names, ["x_next"])
    # Both at once: each block's Functions are called once per period, where separate output
    # and update Functions would evaluate every block's outputs twice.
    step = ca.Function(f"{name}_step", args, [x_next, ca.vertcat(*(ca.vec(y) for y in ys))],
                       in_names, ["x_next", "y"])
    states = tuple(_flat(b.name, s) for b in blocks for s in b.states)
    params = tuple(_prefixed(b.name, q) for b in blocks for q in b.parameters)
    return Block(name, tuple(ext_ports), tuple(out_ports), states, params, output, update,
                 feedthrough=bool(external),
                 info={"blocks": [b.name for b in blocks], "step": step})


def _external_inputs(blocks, external) -> tuple[list, dict]:
    """The composed block's input ports for the ``external`` references, and their symbols.

    Each ``"block.port"`` reference becomes a port ``block_port`` with the size, unit,
    description and labels of the block's input, and an MX symbol of that name.
    """
    ports, syms = [], {}
    for ref in external:
        bname, pname = split_ref(ref, "external", "block")
        port = next(b for b in blocks if b.name == bname).port(pname, output=False)
        ports.append(_flat(bname, port))
        syms[ref] = ca.MX.sym(ports[-1].name, port.size)
    return ports, syms


def _one_period(blocks, order, connections, xs, ps, ext_syms) -> tuple[dict, ca.MX]:
    """Every block's outputs and the stacked next state over one period, as MX expressions.

    Parameters
    ----------
    blocks : sequence of Block
        The blocks, in the order of the composed state.
    order : sequence of Block
        The feedthrough evaluation order :func:`~itsense_cosim.cosim.graph.check_graph`
        returns.
    connections : sequence of Connection
        Which output drives each connected input.
    xs, ps : dict of str to MX
        Each block's state and parameter symbols, by block name.
    ext_syms : dict of str to MX
        The symbols of the external inputs, by ``"block.port"``.

    Returns
    -------
    values : dict of str to MX
        Each output by ``"block.port"``.
    x_next : MX
        The blocks' next states, stacked in the order of ``blocks``.
    """
    drivers = {c.target: c.source for c in connections}
    values: dict[str, ca.MX] = {}

    def args_of(b):
        inputs = {}
        for port in b.inputs:
            ref = f"{b.name}.{port.name}"
            inputs[port.name] = ext_syms[ref] if ref in ext_syms else values[drivers[ref]]
        return {"x": xs[b.name], "p": ps[b.name], **inputs}

    def publish(b, outs):
        for port in b.outputs:
            values[f"{b.name}.{port.name}"] = outs[port.name]

    # Blocks without feedthrough publish their outputs first, so a feedthrough block later
    # in the order can read them even when they in turn read its outputs.
    for b in blocks:
        if not b.feedthrough:
            publish(b, b.output.call({"x": xs[b.name], "p": ps[b.name],
                                      **{p.name: ca.MX.zeros(p.size) for p in b.inputs}}))
    x_next = {}
    for b in order:
        if b.feedthrough:
            outs = _merged_step(b).call(args_of(b))
            publish(b, outs)
            x_next[b.name] = outs["x_next"]
    for b in blocks:
        if not b.feedthrough:
            x_next[b.name] = b.update.call(args_of(b))["x_next"]
    return values, ca.vertcat(*(x_next[b.name] for b in blocks))


def _merged_step(block: Block) -> ca.Function:
    """``(x, inputs..., p) -> (outputs..., x_next)`` of a feedthrough block in one Function.

    The output and update of a block read the same arguments and mostly compute the same
    things, so they are inlined together and their common subexpressions merged. Blocks
    with MX Functions are joined in one call without the merge.
    """
    fns = (block.output, block.update)
    names = [block.output.name_in(i) for i in range(block.output.n_in())]
    kind = ca.SX if all(f.is_a("SXFunction") for f in fns) else ca.MX
    args = {n: kind.sym(n, block.output.sparsity_in(i)) for i, n in enumerate(names)}
    results = {**block.output.call(args), **block.update.call(args)}
    out_names = [*block.output.name_out(), "x_next"]
    exprs = [results[n] for n in out_names]
    if kind is ca.SX:
        exprs = ca.cse(exprs)
    return ca.Function(f"{block.name}_step", [args[n] for n in names], exprs, names,
                       out_names)


def _prefixed(block_name, parameter):
    return replace(parameter, name=f"{block_name}.{parameter.name}")


def _flat(block_name, port: Port) -> Port:
    return replace(port, name=f"{block_name}_{port.name}")
