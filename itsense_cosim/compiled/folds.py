"""A step folded over a stack of blocks in compiled code, giving the state after each block.

Given a stack of blocks (the estimators' contacts, a sensor's samples), the step is folded
over them in order in compiled code, since numpy's per-call overhead would dominate
thousands of short steps; the states after every block come from the same one call. A
stack is cut into calls of :data:`_FOLD` blocks, the last padded with blocks of zeros that
the step must leave the state unchanged by.
"""

import functools
import hashlib
from pathlib import Path

import casadi as ca
import numpy as np

from .codegen import BufferedCall, compiled_from, function_key

__all__ = ["blank_blocks", "compiled_fold", "fold_states"]

_FOLD = 512
"""Blocks per compiled call; a shorter stack is padded with blocks marked inactive, which
costs less than the overhead of more calls."""

_SHORT = 16
"""Blocks per compiled call for the last few of a stack (``QuadricEstimator.update`` gives
one), so that a single contact is not padded to :data:`_FOLD`."""

_BUILDER = hashlib.sha256(Path(__file__).read_bytes()).hexdigest()
"""A digest of this module, which builds the folds: part of their libraries' keys."""


def fold_states(fold, state: np.ndarray, blocks: np.ndarray, constants,
                count: int | None = None) -> np.ndarray:
    """The states of a compiled fold (:func:`compiled_fold`) over ``blocks`` in order.

    Parameters
    ----------
    fold : callable
        From :func:`compiled_fold`; a block of zeros must leave the state as it is (its
        entry that marks a block active is 0): the last call's blocks are padded with them.
    state : numpy.ndarray
        The state before the first block.
    blocks : numpy.ndarray
        Shape ``(N, width)``: one block a row, its per-block inputs one after the other.
    constants : numpy.ndarray
        The step's other inputs, the same for every block, one after the other.
    count : int, optional
        How many of the rows of ``blocks`` are blocks, when it already holds the padding
        (:func:`blank_blocks`); all by default.

    Returns
    -------
    numpy.ndarray
        Shape ``(state size, N + 1)``: column ``k`` is the state after the first ``k``
        blocks.
    """
    state = np.asarray(state, dtype=float)
    if count is None:
        count = len(blocks)
        padded = blank_blocks(count, blocks.shape[1])
        padded[:count] = blocks
        blocks = padded
    states = np.empty((state.size, count + 1))
    states[:, 0] = state
    for start in range(0, count, _FOLD):
        size = min(count - start, _FOLD)
        width = _SHORT if size <= _SHORT else _FOLD
        states[:, start + 1:start + size + 1] = fold(width)(
            states[:, start], blocks[start:start + width].T, constants)[0][:, :size]
    return states


def blank_blocks(count: int, width: int) -> np.ndarray:
    """Zeros for ``count`` blocks of ``width`` entries and the padding after them.

    The padding of :func:`fold_states` makes up a whole number of compiled calls; one block
    a row.
    """
    return np.zeros((-(-count // _FOLD) * _FOLD, width))


def compiled_fold(step: ca.Function, blocks: int):
    """``step`` folded over :data:`_FOLD` or :data:`_SHORT` blocks, compiled on first use.

    Parameters
    ----------
    step : casadi.Function
        Inputs: the state, ``blocks`` inputs that change from block to block, then inputs
        that do not (constants); output: the state after the block.
    blocks : int
        How many of its inputs change from block to block.

    Returns
    -------
    callable
        Of the number of blocks per call, the compiled fold (a :class:`BufferedCall`):
        inputs the state, the blocks (one column each, its per-block inputs one after the
        other) and the constants (one after the other); output the state after each block,
        one column each.
    """
    sizes = [step.numel_in(i) for i in range(1, step.n_in())]
    # The folds of both widths share the step's digest, and a fold whose library is cached
    # is neither built nor serialised: its C is a function of the step, the widths and
    # this module, which builds it.
    step_key = functools.cache(lambda: function_key(step, "casadi codegen", _BUILDER, blocks))

    def build(width):
        state = ca.MX.sym("state", step.sparsity_in(0))
        stacked = ca.MX.sym("blocks", sum(sizes[:blocks]), width)
        constants = ca.MX.sym("constants", sum(sizes[blocks:]))
        each = ca.vertsplit(constants, np.cumsum([0, *sizes[blocks:]]).tolist())
        states = step.mapaccum(f"{step.name()}_each", width)(
            state, *ca.vertsplit(stacked, np.cumsum([0, *sizes[:blocks]]).tolist()),
            *(ca.repmat(constant, 1, width) for constant in each))
        return ca.Function(f"{step.name()}_fold{width}", [state, stacked, constants], [states])

    @functools.cache
    def fold(width):
        return BufferedCall(compiled_from(f"{step.name()}_fold{width}",
                                          f"{step_key()} fold {width}",
                                          functools.partial(build, width)))

    return fold
