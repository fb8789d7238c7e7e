"""The online estimators as a block of the compiled loop, after the controller.

Each period the block takes the controller's IT contact through the estimators' front end
(:func:`~itsense_cosim.estimation.front_end.contact_front_end`: taken when valid and
pressing, corrected, averaged, checked, with its tangent basis and the record rule), then
each method's per-contact step (:func:`~itsense_cosim.estimation.contacts.contact_step`:
the spacing rule, the rows, the run sums and the step). Its output is its state after the
period, which the loop records after its own outputs; the estimators read it at their
contacts (:func:`~itsense_cosim.estimation.update_together`'s ``states``) and make their
records, running sums and solves from it as from their own fold. Before each chunk the
loop is handed the front end's and the estimators' state again (:meth:`EstimatorStage.seed`),
so that a run equals feeding the estimators after each chunk to round-off. An estimator
with nothing to continue from (no frame before its first contact, ``"rls"`` before its
start from the batch solution) folds that chunk itself; so do the runs with the plant as
an FMU, after the run. The methods share their frame, and all but ``"bias_compensated"``
their last point and run sums, computed once.
"""

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..cosim.block import Block, Port, output_rows
from ..estimation.contacts import contact_step
from ..estimation.front_end import contact_front_end, front_size
from ..estimation.methods import METHOD_TABLE
from ..plant.parameters import Parameter

__all__ = ["EstimatorStage", "estimator_stage", "STAGE_INPUTS"]

_FRAME = range(2, 7)
"""The inputs of :func:`~itsense_cosim.estimation.contacts.contact_step` that hold the frame
(centre, scale, row weights, spacing): the same for every method of a run."""

STAGE_INPUTS = (
    Port("contact_valid", 1, "1", "1 when IT sensing reports a valid contact"),
    Port("phase", 1, "1", "the controller's phase: contacts count from 1 (press) on"),
    Port("sensed_contact_point", 3, "m", "IT contact centroid in the base frame"),
    Port("sensed_normal", 3, "1", "IT fingertip normal in the base frame"),
    Port("sensed_normal_force", 1, "N", "normal force from IT sensing"),
)
"""The estimator block's inputs, the controller's outputs of the same names (a planar
exploration reads the first two components of the vectors)."""


@dataclass(frozen=True)
class EstimatorStage:
    """The estimators of a loop's structure as a block of its period function.

    Attributes
    ----------
    dim, shape, methods, corrected
        What it was built for (see :func:`estimator_stage`).
    block : Block
        ``estimators``: inputs :data:`STAGE_INPUTS`, its state the front end's and the
        methods' step states, its parameters the constants :meth:`seed` gives, its output
        ``states`` the state after the period.
    step : casadi.Function
        ``(s, y, c) -> s_next``: the block's update from the composed loop's outputs ``y``
        (read by name), to step the estimators on recorded outputs.
    sizes, n_constants : dict
        Per method, the size of its step's state and of its constants after the frame's.
    frame : int
        Size of the frame's constants (centre, scale, row weights, spacing), which the
        methods share.
    """

    dim: int
    shape: str
    methods: tuple
    corrected: bool
    block: Block
    step: ca.Function
    sizes: dict
    n_constants: dict
    frame: int

    @property
    def head(self) -> int:
        """Size of the states before the methods': the front end's.

        See :func:`~itsense_cosim.estimation.front_end.front_size`.
        """
        return front_size(self.dim)

    @property
    def nx(self) -> int:
        """Size of the stage's state."""
        return self.block.nx

    def states(self, rows: np.ndarray) -> np.ndarray:
        """The methods' step states in the outputs of a loop with the stage.

        Parameters
        ----------
        rows : numpy.ndarray
            One row per period, the stage's state after the loop's own outputs.

        Returns
        -------
        numpy.ndarray
            ``(periods, total size)``, the methods' states one after the other, as
            :meth:`~itsense_cosim.scenarios.reconstruction.Reconstruction.update` takes them.
        """
        return rows[:, rows.shape[1] - self.nx + self.head:]

    def seed(self, tracker) -> tuple[np.ndarray, np.ndarray]:
        """The stage's state and constants before the next chunk of a run.

        Parameters
        ----------
        tracker : Reconstruction
            The run's estimators
            (:class:`~itsense_cosim.scenarios.reconstruction.Reconstruction`).

        Returns
        -------
        s, c : numpy.ndarray
            The state from which the block continues as the estimators' own fold would, and
            its parameters. An estimator without its frame yet, or whose step waits for its
            start (``"rls"``), computes its chunk itself: its states here are not read, and
            its constants are any finite values. The frame is the first ready estimator's:
            every estimator of a run sets its frame from the same first contact.
        """
        state, steps, frame = [tracker.front.state], [], None
        for method in self.methods:
            est = tracker.estimators[method]
            start, ready = est.loop_start()
            state.append(start)
            if not ready:
                steps += [[0.0], np.ones(self.n_constants[method])]
                continue
            own = est.fold_constants()
            frame = own[:self.frame] if frame is None else frame
            steps += [[1.0], own[self.frame:]]
        frame = np.ones(self.frame) if frame is None else frame
        return (np.concatenate(state),
                np.concatenate([tracker.front.constants, frame, *steps]))


def _parameters(dim, corrected, steps) -> tuple:
    """The block's parameters: the front end's constants, the frame's, then per method
    whether it is stepped here and its step's constants."""
    free = dict(lower=-math.inf, upper=math.inf)
    pars = [Parameter("record_every", "1", 1.0, **free, description="contacts per record"),
            Parameter("average", "1", 1.0, **free, description="contacts per mean")]
    if corrected:
        pars.append(Parameter("contact_stiffness", "N/m^1.5", 1.0, **free,
                              description="pad stiffness of the penetration correction"))
    pars += [Parameter(f"center_{a}", "m", 1.0, **free, description="frame centre")
             for a in "xyz"[:dim]]
    pars += [Parameter("length_scale", "m", 1.0, **free, description="frame unit length"),
             Parameter("w_point", "1", 1.0, **free, description="point row weight"),
             Parameter("w_normal", "1", 1.0, **free, description="tangent row weight"),
             Parameter("min_spacing_squared", "m^2", 1.0, **free,
                       description="squared spacing of the spacing rule")]
    for method, step in steps.items():
        pars.append(Parameter(f"{method}.stepped", "1", 1.0, **free,
                              description="1 when the block steps this method"))
        for i in range(_FRAME.stop, step.n_in()):
            size = step.numel_in(i)
            pars += [Parameter(f"{method}.{step.name_in(i)}" + (f"_{k}" if size > 1 else ""),
                               "1", 1.0, **free, description="step constant")
                     for k in range(size)]
    return tuple(pars)


def estimator_stage(block, dim: int, shape: str, methods: tuple,
                    corrected: bool) -> EstimatorStage:
    """The estimator stage of the composed loop ``block`` (its outputs are read by name).

    Parameters
    ----------
    block : Block
        The composed loop (plant, sensor, controller) whose outputs :attr:`~EstimatorStage.step`
        reads.
    dim : int
        2 for a planar exploration, 3 for a spatial one.
    shape : str
        The estimators' shape.
    methods : tuple of str
        The methods, in the order of their states.
    corrected : bool
        Whether a contact is moved out by the pad's penetration.

    Returns
    -------
    EstimatorStage
    """
    steps = {m: contact_step(dim, shape, m) for m in methods}
    sizes = {m: step.numel_in(0) for m, step in steps.items()}
    n_constants = {m: sum(step.numel_in(i) for i in range(_FRAME.stop, step.n_in()))
                   for m, step in steps.items()}
    params = _parameters(dim, corrected, steps)
    x = ca.SX.sym("x", front_size(dim) + sum(sizes.values()))
    signals = [ca.SX.sym(port.name, port.size) for port in STAGE_INPUTS]
    p = ca.SX.sym("p", len(params))
    x_next = ca.cse(_stage_update(x, signals, p, dim, corrected, shape, steps))
    names = ["x", *(port.name for port in STAGE_INPUTS), "p"]
    states = (Port("front", front_size(dim), "1", "the estimators' front end"),
              *(Port(m, size, "1", f"the step state of {m!r}") for m, size in sizes.items()))
    stage = Block("estimators", STAGE_INPUTS,
                  (Port("states", x.numel(), "1", "the state after the period"),),
                  states, params,
                  ca.Function("estimators_output", [x, *signals, p], [x_next], names,
                              ["states"]),
                  ca.Function("estimators_update", [x, *signals, p], [x_next], names,
                              ["x_next"]))
    frame = sum(steps[methods[0]].numel_in(i) for i in _FRAME)
    return EstimatorStage(dim, shape, tuple(methods), corrected, stage,
                          _recorded_step(block, stage), sizes, n_constants, frame)


def _stage_update(x, signals, p, dim, corrected, shape, steps):
    """The stage's state after a period: the front end, then each method's step.

    The methods share the frame; and all but ``"bias_compensated"`` the leading part of
    their states, the last point kept, whether it was, and the run's sums (one spacing rule,
    one frame, the same contacts): taken from the first of them, it is computed once.
    """
    front = contact_front_end(dim, corrected)
    head, at_p = front_size(dim), front.numel_in(front.n_in() - 1)
    valid, phase, point, normal, force = signals
    out = front(x[:head], valid, phase, point[:dim], normal[:dim], force, p[:at_p])
    s_next, contact, start, candidate = out[0], out[5], out[6], out[7]
    frame_sizes = [next(iter(steps.values())).numel_in(i) for i in _FRAME]
    frame = ca.vertsplit(p[at_p:at_p + sum(frame_sizes)], np.cumsum([0, *frame_sizes]).tolist())
    at_p += sum(frame_sizes)
    # "lsq"'s state is just the shared part.
    nexts, at_x, shared, common = [s_next], head, None, contact_step(dim, shape, "lsq").numel_in(0)
    for method, step in steps.items():
        cut = np.cumsum([at_p + 1]
                        + [step.numel_in(i) for i in range(_FRAME.stop, step.n_in())])
        own = x[at_x:at_x + step.numel_in(0)]
        if not METHOD_TABLE[method].compensated:
            shared = own[:common] if shared is None else shared
            own = ca.vertcat(shared, own[common:])
        nexts.append(step(own, ca.vertcat(contact, start, p[at_p], candidate), *frame,
                          *(p[a:b] for a, b in zip(cut[:-1], cut[1:], strict=True))))
        at_x, at_p = at_x + step.numel_in(0), cut[-1]
    return ca.vertcat(*nexts)


def _recorded_step(loop_block, stage: Block) -> ca.Function:
    """``(s, y, c) -> s_next``: ``stage``'s update from the outputs ``y`` of ``loop_block``,
    each input read from the controller's output of its name."""
    s, c = ca.SX.sym("s", stage.nx), ca.SX.sym("c", stage.n_params)
    y = ca.SX.sym("y", loop_block.output.nnz_out())
    inputs = {port.name: y[output_rows(loop_block, f"controller_{port.name}")]
              for port in stage.inputs}
    s_next = stage.update.call({"x": s, "p": c, **inputs})["x_next"]
    return ca.Function("estimators_step", [s, y, c], [s_next], ["s", "y", "c"], ["s_next"])
