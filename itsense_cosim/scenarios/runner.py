"""Running a built loop natively: the compiled period function stepped a chunk at a time.

The runner advances a loop (:class:`~itsense_cosim.scenarios.loop.Loop`) a chunk of periods
per call (written as C by :mod:`~itsense_cosim.compiled.lanes`, one lane, compiled once per
model and cached), hands the estimators their states between chunks for their records and
solves, and stops with the time and the reason at the first non-finite or physically
impossible state, keeping what it had computed. :func:`run_lanes` steps many loops of one
structure together, in the SIMD lanes of one compiled call
(:mod:`~itsense_cosim.compiled.lanes`), as a sweep does.
"""

import sys
import time

import numpy as np
from threadpoolctl import ThreadpoolController

from ..compiled.lanes import Lanes
from ..errors import ParameterError, SimulationError
from .exploration import exploration_strategy
from .loop import Loop
from .reconstruction import Reconstruction
from .recording import MAX_PENETRATION, penetration_failure, progress_bar, result_from_frame
from .results import SimulationResult
from .stepping import sensor_noise

__all__ = ["run_loop", "run_lanes"]


_CONTROLLER = [None, 0]
"""The BLAS libraries' controller and the count of modules loaded when it found them."""


def _one_blas_thread():
    """The estimators' and batch fits' products on one BLAS thread.

    Their matrices are tall and thin (contacts by a few parameters): split over the cores
    they gain nothing, and while another process holds a core the waiting threads spin.
    Finding the loaded libraries takes a millisecond, so it is done again only once more
    modules (which may have brought another BLAS) are loaded."""
    if _CONTROLLER[0] is None or _CONTROLLER[1] != len(sys.modules):
        _CONTROLLER[:] = ThreadpoolController(), len(sys.modules)
    return _CONTROLLER[0].limit(limits=1, user_api="blas")


def run_loop(loop: Loop, progress: bool | None = None) -> SimulationResult:
    """Step the built ``loop`` through its scenario's duration and record the run.

    ``progress`` shows a progress display as :func:`~.progress.progress_display` chooses
    (True: a bar; None: a bar on a terminal, else a line every few seconds; False: none).
    Returns the run's :class:`~.results.SimulationResult`.
    """
    with _one_blas_thread():
        run = _Run(loop, progress, loop.x0)
        run.through()
        return run.finish()


def run_lanes(loops, progress: bool | None = None) -> list:
    """Step built loops of one structure together, in the lanes of one compiled call.

    :data:`~itsense_cosim.compiled.lanes.LANES` loops at a time share a call
    (:class:`~itsense_cosim.compiled.lanes.Lanes`). Each loop is recorded, estimated and
    summarised as :func:`run_loop` does, from its ``lane_x0``; the lanes compute the same
    operations except the transcendental functions (see :mod:`~itsense_cosim.compiled.lanes`),
    so a result equals :func:`run_loop` from that state to round-off on an ideal sensor and
    statistically on a quantising one. With DOPRI5 ``lane_x0`` turns the integrator's memory
    off (see :func:`~itsense_cosim.plant.integrators.integrator_states`): the two then differ
    by the integration error.

    Parameters
    ----------
    loops : iterable of Loop
        Built loops of one structure (finger, object kind, rate, scheme).
    progress : bool or None
        Each loop's progress display, as in :func:`run_loop`.

    Returns
    -------
    list
        Per loop, in order, its SimulationResult or, for a failed simulation, the
        SimulationError (whose ``partial`` holds what was computed).

    Raises
    ------
    ParameterError
        When the loops differ in structure (finger, object kind, rate, scheme) or in the
        periods per chunk.
    """
    loops = list(loops)
    if not loops:
        return []
    first = loops[0]
    for loop in loops[1:]:
        if loop.block is not first.block:
            raise ParameterError(f"loops: {loop.scenario.name!r} and {first.scenario.name!r} "
                                 "differ in structure (finger, object kind, rate or scheme); "
                                 "run_lanes steps loops of one structure")
    with _one_blas_thread():
        return _lanes_outcomes(loops, first.lanes(estimators=True), progress)


def _lanes_outcomes(loops, lanes: Lanes, progress) -> list:
    outcomes = []
    for start in range(0, len(loops), lanes.lanes):
        runs = [_Run(loop, progress, loop.lane_x0)
                for loop in loops[start:start + lanes.lanes]]
        if len({run.periods for run in runs}) > 1:
            raise ParameterError("loops: their exploration strategies advance chunks of "
                                 "different lengths; run_lanes needs one")
        started = time.perf_counter()
        while any(run.running for run in runs):
            # A finished or failed run's lane keeps a running one's values: its own state
            # may be non-finite, which sends the vector math to its slow scalar path.
            live = next(run for run in runs if run.running)
            use = [run if run.running else live for run in runs]
            use += [live] * (lanes.lanes - len(use))
            inputs = [run.inputs() for run in use]
            x_end, ys, finite = lanes.final(np.column_stack([x for x, _ in inputs]),
                                            np.stack([run.next_noise() for run in use],
                                                     axis=-1),
                                            np.column_stack([p for _, p in inputs]))
            # Each lane's outputs made contiguous once: picked lane by lane, the strided
            # views cost more than the lanes' arithmetic.
            ys = ys.transpose(2, 0, 1).copy()
            for k, run in enumerate(runs):
                if run.running:
                    run.take(ys[k], x_end[:, k], finite[:, k])
        # Each run's share of the batch's time: what one run costs on lanes.
        share = (time.perf_counter() - started) / len(runs)
        for run in runs:
            try:
                outcomes.append(run.finish(share))
            except SimulationError as exc:
                outcomes.append(exc)
    return outcomes


class _Run:
    """One loop's run in progress from state ``x0``.

    What :func:`run_loop` and :func:`run_lanes` share.

    ``take(ys, x_end, finite)`` consumes a chunk: outputs at the start of each period
    ``(periods, ny)``, the state after the chunk and whether each period's was finite;
    ``finish()`` returns the SimulationResult or raises the SimulationError of a failed run.
    """

    def __init__(self, loop: Loop, progress, x0: np.ndarray):
        self.loop = loop
        self.n_periods = int(round(loop.scenario.values["duration"] / loop.period))
        self.tracker = Reconstruction.for_loop(loop)
        self.strategy = exploration_strategy(loop, self.tracker)
        self.periods = self.strategy.chunk_periods
        self.noise = sensor_noise(loop, self.n_periods)
        # The time series' columns as rows (see result_from_frame), filled chunk by chunk.
        self.frame = np.empty((len(loop.columns) + 2, self.n_periods))
        self.rows = np.array([c[1] for c in loop.columns])
        self.penetration = next(i for i, c in enumerate(loop.columns) if c[0] == "penetration")
        self.bar = progress_bar(loop, self.n_periods, progress)
        self.x, self.p = x0, loop.p
        self.failure = ""
        self.done = 0
        self.started = time.perf_counter()

    @property
    def running(self) -> bool:
        return self.done < self.n_periods and not self.failure

    def next_noise(self) -> np.ndarray:
        """The sensor noise of the next chunk, ``(periods, 6)``."""
        return self.noise[self.done:self.done + self.periods]

    def inputs(self) -> tuple[np.ndarray, np.ndarray]:
        """The state and parameters the next chunk starts from.

        The estimators' stage's
        (:meth:`~itsense_cosim.scenarios.loop_estimators.EstimatorStage.seed`) follow the
        loop's.
        """
        s, c = self.loop.stage.seed(self.tracker)
        return np.concatenate([self.x, s]), np.concatenate([self.p, c])

    def through(self) -> None:
        """Advance to the end, or to the failure, chunk by chunk on one lane."""
        lanes = self.loop.lanes(1, estimators=True)
        while self.running:
            x, p = self.inputs()
            x_end, ys, finite = lanes.final(x[:, None], self.next_noise()[:, :, None],
                                            p[:, None])
            self.take(ys[:, :, 0], x_end[:, 0], finite[:, 0])

    def take(self, ys: np.ndarray, x_end: np.ndarray, finite: np.ndarray) -> None:
        loop, done = self.loop, self.done
        take = min(self.periods, self.n_periods - done)
        block = ys[:take, self.rows]
        bad = _first_bad(block, finite[:take], self.penetration)
        if bad is not None:
            k, reason = bad
            self.frame[1:-1, done:done + k] = block[:k].T
            self.done += k
            self.failure = f"stopped at t = {self.done * loop.period:.6g} s: {reason}"
            return
        self.frame[1:-1, done:done + take] = block.T
        self.tracker.update(block, loop.columns, (done + np.arange(take)) * loop.period,
                            loop.stage.states(ys[:take]))
        self.p = self.strategy.steer(self.p, block)
        # After the run's last period the chunk may go on (a chunk is whole): the state
        # after it is then not used. The estimators' states are handed to the loop anew.
        self.x = x_end[:loop.x0.size].copy()
        self.done += take
        if self.bar is not None:
            self.bar.update(take)

    def finish(self, wall: float | None = None) -> SimulationResult:
        """The result, with ``wall`` (s) as the run's wall time (default: since it began)."""
        wall = time.perf_counter() - self.started if wall is None else wall
        if self.bar is not None:
            self.bar.close()
        result = result_from_frame(self.loop, self.frame[:, :self.done], wall, self.tracker,
                                   self.failure, **self.strategy.summary())
        if self.failure:
            raise SimulationError(self.failure.split(": ", 1)[1],
                                  time=self.done * self.loop.period, partial=result)
        if result.failure:
            raise SimulationError(result.failure, time=self.done * self.loop.period,
                                  partial=result)
        return result


def _first_bad(block, finite_states, penetration: int):
    """``(index, reason)`` of the first period whose outputs or next state are unusable.

    ``block`` holds the outputs, one row per period, the penetration in column
    ``penetration``; ``finite_states`` tells per period whether the next state is finite.
    """
    finite = np.isfinite(block).all(axis=1) & finite_states
    deep = block[:, penetration] > MAX_PENETRATION
    bad = ~finite | deep
    if not bad.any():
        return None
    k = int(np.argmax(bad))
    if not finite[k]:
        return k, ("the state became non-finite (integration diverged; with stiff contact or "
                   "friction parameters use simulation.scheme = 'ros2' or a smaller "
                   "simulation.plant_step)")
    return k, penetration_failure(block[k, penetration])
