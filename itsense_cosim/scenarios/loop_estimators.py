"""The online estimators inside the compiled period function.

After the controller, each period's IT contact goes through what
:meth:`Reconstruction.update <itsense_cosim.scenarios.reconstruction.Reconstruction.update>`
does to the contacts of a chunk, operation for operation: taken when valid and pressing,
moved out by the pad's penetration, averaged over runs of ``estimator.average``, checked
(finite, a normal with a direction), its normal made unit with its tangent basis, and then
each method's per-contact step (:func:`~itsense_cosim.estimation.contacts.contact_step`: the
spacing rule, the rows, the run sums and the step), a run of sums starting at the first
contact of a chunk and after every ``estimator.record_every`` contacts fed. The steps'
states are written out every period after the loop's own outputs; the estimators read them
at their contacts (:func:`~itsense_cosim.estimation.update_together`'s ``states``), make
their records, running sums and solves from them as from their own fold, and hand the loop
its starting state again before each chunk (:meth:`EstimatorStage.seed`), so that a run
equals feeding the estimators after each chunk to round-off. An estimator with nothing to
continue from (no frame before its first contact, ``"rls"`` before its start from the
batch solution) folds that chunk itself; so do the runs with the plant as an FMU, after
the run. The methods share their frame, and all but ``"bias_compensated"`` their last
point and run sums, computed once.
"""

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..cosim.block import output_rows
from ..estimation.contacts import contact_step
from ..estimation.methods import METHOD_TABLE

__all__ = ["EstimatorStage", "estimator_stage", "with_estimators"]

_FRAME = range(2, 7)
"""The inputs of :func:`~itsense_cosim.estimation.contacts.contact_step` that hold the frame
(centre, scale, row weights, spacing): the same for every method of a run."""


def _head(dim: int, average: int) -> int:
    """States of the stage before the methods': the open run of the means (when contacts
    are averaged), the contacts fed modulo ``record_every`` and whether the next contact
    starts a run of sums."""
    return (2 * dim + 1 if average > 1 else 0) + 2


def _tangents(unit, dim):
    """The tangent basis of :func:`~itsense_cosim.geometry.quadric.tangent_bases`, row
    after row as a block of :func:`~itsense_cosim.estimation.contacts.contact_step` holds it,
    in the same operations."""
    if dim == 2:
        return ca.vertcat(-unit[1], unit[0])

    def cross(a, b):
        return ca.vertcat(a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                          a[0] * b[1] - a[1] * b[0])

    size = [ca.fabs(unit[i]) for i in range(3)]
    # numpy's argmin: the first of the smallest
    first = ca.logic_and(size[0] <= size[1], size[0] <= size[2])
    second = ca.logic_and(ca.logic_not(first), size[1] <= size[2])
    axis = [ca.DM(np.eye(3)[:, k]) for k in range(3)]
    t1 = ca.if_else(first, cross(unit, axis[0]),
                    ca.if_else(second, cross(unit, axis[1]), cross(unit, axis[2])))
    t1 = t1 / ca.sqrt(t1[0] * t1[0] + t1[1] * t1[1] + t1[2] * t1[2])
    t2 = cross(unit, t1)
    return ca.vertcat(*(ca.vertcat(t1[i], t2[i]) for i in range(3)))


@dataclass(frozen=True)
class EstimatorStage:
    """The estimators of a loop's structure inside its period function.

    Attributes
    ----------
    dim, shape, methods, corrected, average
        What it was built for (see :func:`estimator_stage`).
    step : casadi.Function
        ``(s, y, c) -> s_next``: the estimators' state after a period from the loop's
        outputs ``y`` at its start and the constants ``c``.
    sizes, n_constants : dict
        Per method, the size of its step's state and of its constants after the frame's.
    frame : int
        Size of the frame's constants (centre, scale, row weights, spacing), which the
        methods share.
    shared : int
        The leading states (last point kept, whether it was, the run's sums) the methods
        other than ``"bias_compensated"`` share, computed once.
    """

    dim: int
    shape: str
    methods: tuple
    corrected: bool
    average: int
    step: ca.Function
    sizes: dict
    n_constants: dict
    frame: int
    shared: int

    @property
    def head(self) -> int:
        """States before the methods' (:func:`_head`)."""
        return _head(self.dim, self.average)

    @property
    def nx(self) -> int:
        return self.head + sum(self.sizes.values())

    def states(self, rows: np.ndarray) -> np.ndarray:
        """The methods' step states in ``rows`` (one per period, the stage's states after
        the loop's outputs), one after the other: ``(periods, total size)``, as
        :meth:`~itsense_cosim.scenarios.reconstruction.Reconstruction.update` takes them."""
        return rows[:, rows.shape[1] - self.nx + self.head:]

    def seed(self, tracker) -> tuple[np.ndarray, np.ndarray]:
        """``(s, c)``: the stage's state and constants before the next chunk of
        ``tracker``'s run (a :class:`~itsense_cosim.scenarios.reconstruction.Reconstruction`),
        from which its steps continue as the estimators' own fold would. An estimator
        without its frame yet, or whose step waits for its start (``"rls"``), computes
        its chunk itself (its states here are not read)."""
        state = [*tracker.open_means(), [tracker.fed % tracker.record_every, 1.0]]
        constants = [[float(tracker.record_every)]]
        if self.corrected:
            constants.append([tracker.contact_stiffness])
        n, frame, steps, shared = self.frame, None, [], None
        for method in self.methods:
            est = tracker.estimators[method]
            start, ready = est.loop_start()
            state.append(start)
            if not METHOD_TABLE[method].compensated:  # the part the stage shares
                common = start[:self.shared]
                if shared is not None and not np.array_equal(common, shared):
                    raise RuntimeError(f"estimator {method!r}: its last point or sums differ "
                                       "from the run's other estimators'")
                shared = common
            if not ready:  # any finite constants: its states are not read
                steps += [[0.0], np.ones(self.n_constants[method])]
                continue
            own = est._fold_constants()
            # The estimators of a run set their frames from the same first contact.
            if frame is not None and not np.array_equal(own[:n], frame):
                raise RuntimeError(f"estimator {method!r}: its frame differs from the "
                                   "run's other estimators'")
            frame = own[:n]
            steps += [[1.0], own[n:]]
        frame = np.ones(n) if frame is None else frame
        return np.concatenate(state), np.concatenate([*constants, frame, *steps])


def estimator_stage(block, dim: int, shape: str, methods: tuple, corrected: bool,
                    average: int) -> EstimatorStage:
    """The stage for the composed loop ``block`` (its outputs are read by name).

    Parameters
    ----------
    dim : int
        2 for a planar exploration, 3 for a spatial one.
    shape : str
        The estimators' shape.
    methods : tuple of str
        The methods, in the order of their states.
    corrected : bool
        Whether a contact is moved out by the pad's penetration (the stiffness is the
        constant after ``record_every``).
    average : int
        Consecutive contacts averaged into one update.
    """
    y = ca.SX.sym("y", block.output.nnz_out())

    def rows(name, size=1):
        at = output_rows(block, name).start
        return y[at:at + size]

    steps = {m: contact_step(dim, shape, m) for m in methods}
    sizes = {m: step.numel_in(0) for m, step in steps.items()}
    # One frame for all methods: the rows are then computed once for all.
    frame_sizes = [steps[methods[0]].numel_in(i) for i in _FRAME]
    n_constants = {m: sum(step.numel_in(i) for i in range(_FRAME.stop, step.n_in()))
                   for m, step in steps.items()}
    head = _head(dim, average)
    s = ca.SX.sym("s", head + sum(sizes.values()))
    c = ca.SX.sym("c", 1 + corrected + sum(frame_sizes)
                  + sum(1 + n for n in n_constants.values()))
    point, unit, candidate, start, heads = _candidate(rows, s, c, dim, corrected, average)
    at_c = 1 + corrected
    frame = ca.vertsplit(c[at_c:at_c + sum(frame_sizes)], np.cumsum([0, *frame_sizes]).tolist())
    nexts, at_s, at_c = [], head, at_c + sum(frame_sizes)
    tangents = _tangents(unit, dim)
    # "lsq"'s state is just that: the last point, whether it was kept, the run's sums.
    shared, common = None, contact_step(dim, shape, "lsq").numel_in(0)
    for method, step in steps.items():
        block_in = ca.vertcat(point, unit, tangents, start, c[at_c], candidate)
        cut = np.cumsum([at_c + 1]
                        + [step.numel_in(i) for i in range(_FRAME.stop, step.n_in())])
        own = s[at_s:at_s + sizes[method]]
        if not METHOD_TABLE[method].compensated:
            # The last point kept and the run's sums are the same for these methods (one
            # spacing rule, one frame, the same contacts; seed checks it): taken from the
            # first, they are computed once for all.
            shared = own[:common] if shared is None else shared
            own = ca.vertcat(shared, own[common:])
        nexts.append(step(own, block_in, *frame,
                          *(c[a:b] for a, b in zip(cut[:-1], cut[1:], strict=True))))
        at_s, at_c = at_s + sizes[method], cut[-1]
    fn = ca.Function("estimators_step", [s, y, c], [ca.cse(ca.vertcat(*heads, *nexts))],
                     ["s", "y", "c"], ["s_next"])
    return EstimatorStage(dim, shape, tuple(methods), corrected, average, fn, sizes,
                          n_constants, sum(frame_sizes), common)


def _candidate(rows, s, c, dim, corrected, average):
    """The period's contact as the estimators take it, from the loop's outputs (``rows``),
    the stage's state ``s`` and constants ``c``: ``(point, unit normal, candidate, start,
    heads)``, with ``heads`` the next states before the methods' (:func:`_head`)."""
    head = _head(dim, average)
    record_every = c[0]
    fed = ca.logic_and(rows("controller_contact_valid") > 0.5, rows("controller_phase") >= 1)
    point = rows("controller_sensed_contact_point", dim)
    normal = -rows("controller_sensed_normal", dim)
    if corrected:
        depth = ca.fmax(rows("controller_sensed_normal_force"), 0.0) / c[1]
        point = point + depth ** (2.0 / 3.0) * normal
    # A period without a contact leaves every sum as it is, and its values may be anything.
    point = ca.if_else(fed, point, ca.DM.zeros(dim))
    normal = ca.if_else(fed, normal, ca.DM.zeros(dim))
    heads = []
    if average > 1:
        sums = s[:2 * dim] + ca.vertcat(point, normal)
        count = s[2 * dim] + fed
        given = ca.logic_and(fed, count == average)
        point, normal = sums[:dim] / average, sums[dim:] / average
        heads += [ca.if_else(given, ca.DM.zeros(2 * dim), ca.if_else(fed, sums, s[:2 * dim])),
                  ca.if_else(given, 0.0, count)]
    else:
        given = fed
    fed_count, starts = s[head - 2], s[head - 1]
    size = ca.sqrt(ca.sumsqr(normal))
    finite = ca.logic_and(ca.fabs(ca.sum1(point)) < ca.inf, ca.fabs(ca.sum1(normal)) < ca.inf)
    candidate = ca.logic_and(given, ca.logic_and(finite, size >= 1e-12))
    point = ca.if_else(candidate, point, ca.DM.zeros(dim))
    unit = ca.if_else(candidate, normal / size, ca.DM.eye(dim)[:, 0])
    start = ca.logic_and(candidate, starts > 0.5)
    counted = fed_count + given
    wrapped = counted == record_every
    heads += [ca.if_else(wrapped, 0.0, counted),
              ca.if_else(wrapped, 1.0, ca.if_else(candidate, 0.0, starts))]
    return point, unit, candidate, start, heads


def with_estimators(step: ca.Function, stage: EstimatorStage) -> ca.Function:
    """The loop's period function ``step`` with ``stage`` after it: state and parameters
    extended by the stage's (``s``, ``c``), its outputs by the stage's state after the
    period."""
    # Separate symbols joined, so that the loop's own call stays one structured call for
    # the C writer (a split of one symbol would expand the whole period to SX).
    x, s = ca.MX.sym("x", step.numel_in(0)), ca.MX.sym("s", stage.nx)
    p, c = ca.MX.sym("p", step.numel_in(2)), ca.MX.sym("c", stage.step.numel_in(2))
    noise = ca.MX.sym(step.name_in(1), step.sparsity_in(1))
    x_next, y = step(x, noise, p)
    s_next = stage.step(s, y, c)
    return ca.Function("loop_step", [ca.vertcat(x, s), noise, ca.vertcat(p, c)],
                       [ca.vertcat(x_next, s_next), ca.vertcat(y, s_next)],
                       ["x", step.name_in(1), "p"], ["x_next", "y"])
