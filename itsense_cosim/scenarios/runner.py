"""Running a scenario: build the blocks, compose them, step the loop, summarise.

The plant, the force/torque sensor and the hybrid controller are native blocks composed
into one CasADi Function per control period, the online estimators' per-contact steps after
them (:mod:`~itsense_cosim.scenarios.loop_estimators`). The runner advances it a chunk of
periods per call (written as C by :mod:`~itsense_cosim.compiled.lanes`, one lane, compiled
once per model and cached), hands the estimators their states between chunks for their
records and solves, and stops with the time and the reason at the first
non-finite or physically impossible state, keeping what it had computed. :func:`run_lanes`
steps many loops of one structure together, in the SIMD lanes of one compiled call
(:mod:`~itsense_cosim.compiled.lanes`), as a sweep does. With ``simulation.plant = "fmu"`` the
plant runs as an FMU under the co-simulation master instead
(:mod:`~itsense_cosim.scenarios.cosim_run`), recorded and summarised the same way.
"""

import functools
import sys
import time
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from threadpoolctl import threadpool_limits

from ..compiled.lanes import LANES, Lanes
from ..control.hybrid import (
    MODEL_PREFIX,
    HybridController,
    build_hybrid_controller,
    sensor_frame_tip,
)
from ..cosim import Block, Connection, compose
from ..errors import ParameterError, ScenarioError, SimulationError
from ..plant.block import plant_block
from ..plant.chain import CHAINS
from ..plant.finger import build_finger
from ..plant.integrators import integrator_states
from ..sensing.sensor_block import sensor_block, sensor_initial_state, sensor_parameters
from ..sensing.sensor_model import ForceTorqueSensor
from .exploration import check_motion, exploration_strategy
from .loop_estimators import estimator_stage, with_estimators
from .metrics import press_failure, summarise
from .reconstruction import Reconstruction, estimated_methods
from .results import SimulationResult
from .scenario import Scenario, load_scenario
from .spec import CONTROL_KEYS, CONTROL_SWITCHES, MOTIONS, OBJECT_KEYS, SENSOR_DERIVED

__all__ = ["simulate", "build_loop", "run_loop", "run_lanes", "Loop", "CHUNK_PERIODS",
           "MAX_PENETRATION", "CONNECTIONS", "columns_for", "sensor_noise", "progress_bar",
           "penetration_failure", "make_result", "forget_structures", "model_errors"]

CHUNK_PERIODS = 1000
"""Control periods advanced per call of the compiled loop (1 s at 1 kHz)."""

MAX_PENETRATION = 2e-3
"""A penetration beyond this (m) means the tip went through the object: the run stops."""

CONNECTIONS = (
    Connection("plant.force_sensor", "sensor.force_true"),
    Connection("plant.torque_sensor", "sensor.torque_true"),
    Connection("sensor.force", "controller.force"),
    Connection("sensor.torque", "controller.torque"),
    Connection("plant.theta", "controller.theta"),
    Connection("controller.tau", "plant.tau"),
)

# Plant outputs recorded under another name: "true_" marks ground truth the controller never
# sees. The sensor rotation is not recorded (its columns would add nine series of little use).
_PLANT_COLUMNS = {"force_sensor": "true_force", "torque_sensor": "true_torque",
                  "contact_point": "true_contact_point", "contact_normal": "true_contact_normal",
                  "normal_force": "true_normal_force", "friction_force": "true_friction_force",
                  "slip_velocity": "true_slip_velocity", "in_contact": "true_in_contact",
                  "sensor_rotation": None}
_SENSOR_COLUMNS = {"force": "measured_force", "torque": "measured_torque"}


class Loop:
    """The composed closed loop of a scenario, ready to run.

    Attributes
    ----------
    block : Block
        Plant, sensor and controller composed; external input ``sensor_noise``.
    blocks : tuple of Block
        The plant, sensor and controller blocks it composes, in that order.
    p : numpy.ndarray
        Its parameter vector (plant, sensor, then controller).
    x0 : numpy.ndarray
        The initial state.
    lane_x0 : numpy.ndarray
        The initial state in SIMD lanes (:func:`run_lanes`): ``x0`` with the plant
        integrator's states at their ``lane_start``
        (:func:`~itsense_cosim.plant.integrators.integrator_states`).
    period : float
        Control period (s).
    columns : list of (str, int, int, str)
        Recorded column name, output index, component, unit.
    stage : EstimatorStage
        The scenario's online estimators in the period function, after ``block``
        (:func:`~itsense_cosim.scenarios.loop_estimators.estimator_stage`); runs step the
        two together (:meth:`lanes` with ``estimators``).
    """

    def __init__(self, scenario: Scenario):
        self.scenario = scenario
        v = scenario.values
        self.period = 1.0 / v["control"]["rate"]
        self.model = build_finger(CHAINS[v["finger"]["chain"]](), tip=v["finger"]["tip"],
                                  obj=v["object"]["kind"])
        q0 = np.asarray(v["finger"]["initial_joint_angles"], dtype=float)
        self.p_plant = self.model.param_vector(**plant_overrides(scenario))
        if v["object"]["placement"] == "below_fingertip":
            self.p_plant = place_below_fingertip(self.model, self.p_plant, q0, scenario)
        x0_plant = self.model.initial_state(q0, self.p_plant)

        check_motion(scenario, self.model.chain)
        built = _structure(self.model, self.period, v["simulation"]["plant_step"],
                           v["simulation"]["scheme"], v["sensor"]["max_latency"])
        self.blocks, self.block, self.controller = built.blocks, built.block, built.controller
        _, sensor, ctrl = self.blocks
        p_sensor = sensor_parameters(sensor, sensor_from(scenario), v["sensor"]["latency"])
        p_ctrl = controller_vector(scenario, ctrl, self.model, self.p_plant)
        self.p = np.concatenate([self.p_plant, p_sensor, p_ctrl])
        theta0 = x0_plant[2 * self.model.n_joints:3 * self.model.n_joints]
        hold = self.model.holding_torque(q0, self.p_plant)
        memory = integrator_states(v["simulation"]["scheme"])
        rest = [sensor_initial_state(sensor, p_sensor), self.controller.x0(theta0, hold, p_ctrl)]
        self.x0 = np.concatenate([x0_plant, [s.start for s in memory], *rest])
        self.lane_x0 = np.concatenate([x0_plant, [s.lane_start for s in memory], *rest])
        self.columns = columns_for(self.block.outputs)
        self.noise_std = 1.0 if v["sensor"]["noise"] else 0.0
        self._lanes = built.lanes
        est = v["estimator"]
        self._stage_key = (2 if self.model.chain.is_planar else 3, est["shape"],
                           estimated_methods(scenario), est["penetration_correction"],
                           est["average"])
        if self._stage_key not in built.stages:
            built.stages[self._stage_key] = estimator_stage(self.block, *self._stage_key)
        self.stage = built.stages[self._stage_key]

    def advance(self, x0, noise, p):
        """``noise.shape[1]`` control periods from state ``x0`` with parameters ``p``, in one
        compiled call (one lane of :meth:`lanes`).

        Parameters
        ----------
        x0 : numpy.ndarray, shape (nx,)
        noise : numpy.ndarray, shape (6, periods)
            Standardised sensor noise per period.
        p : numpy.ndarray, shape (np,)

        Returns
        -------
        xs, ys : numpy.ndarray
            States after each period and outputs at its start, ``(nx, periods)`` and
            ``(ny, periods)``.
        """
        xs, ys = self.lanes(1)(np.asarray(x0, dtype=float)[:, None],
                               np.asarray(noise, dtype=float).T[:, :, None],
                               np.asarray(p, dtype=float)[:, None])
        return xs[:, :, 0].T, ys[:, :, 0].T

    def advance_to_end(self, x0, noise, p):
        """As :meth:`advance`, keeping of the states the last only and whether each period's
        was finite (:meth:`Lanes.final <itsense_cosim.compiled.lanes.Lanes.final>`): what a run
        needs of them.

        Returns
        -------
        x_end : numpy.ndarray, shape (nx,)
        ys : numpy.ndarray, shape (ny, periods)
        finite : numpy.ndarray of bool, shape (periods,)
        """
        x_end, ys, finite = self.lanes(1).final(np.asarray(x0, dtype=float)[:, None],
                                                np.asarray(noise, dtype=float).T[:, :, None],
                                                np.asarray(p, dtype=float)[:, None])
        return x_end[:, 0], ys[:, :, 0].T, finite[:, 0]

    def lanes(self, count: int = LANES, estimators: bool = False) -> Lanes:
        """The loop's control period for ``count`` loops of its structure at once
        (compiled on first use and shared by every loop of the structure); with
        ``estimators``, with its :attr:`stage` after it
        (:func:`~itsense_cosim.scenarios.loop_estimators.with_estimators`), as runs use it."""
        key = (count, self._stage_key if estimators else None)
        if key not in self._lanes:
            step = self.block.info["step"]
            self._lanes[key] = Lanes(with_estimators(step, self.stage) if estimators else step,
                                     count)
        return self._lanes[key]


@dataclass(frozen=True)
class _Structure:
    """What a loop's numbers do not change: its blocks, their composition and the compiled
    chunks, shared by every loop of the same structure in a process."""

    blocks: tuple
    block: Block
    controller: HybridController
    lanes: dict = field(default_factory=dict)
    stages: dict = field(default_factory=dict)


@functools.lru_cache(maxsize=8)
def _structure(model, period, plant_step, scheme, max_latency) -> _Structure:
    """The blocks of a loop; every number of a scenario (plant, sensor and controller
    parameters, the controller's model of the finger included) is a run-time parameter, so
    a sweep builds and compiles this once per finger, object kind, rate and scheme."""
    plant = plant_block(model, period, plant_step, scheme)
    sensor = sensor_block(period, max_latency)
    controller = build_hybrid_controller(model, period)
    blocks = (plant, sensor, controller.block)
    return _Structure(blocks, compose("loop", blocks, CONNECTIONS, external=["sensor.noise"]),
                      controller)


def forget_structures() -> None:
    """Drop the blocks and compiled chunks this process keeps for the loops it has built
    (the compiled libraries stay in the cache folder): the next loop builds anew."""
    _structure.cache_clear()


def plant_overrides(scenario: Scenario) -> dict:
    """Plant parameter values the scenario sets: ``[plant]`` by name and ``[object]``."""
    v = scenario.values
    out = dict(v["plant"])
    for key, names in OBJECT_KEYS.items():
        if key in v["object"]:
            value = v["object"][key]
            values = value if isinstance(value, tuple) else (value,)
            out.update(zip(names, values, strict=True))
    return out


def place_below_fingertip(model, p, q0, scenario: Scenario) -> np.ndarray:
    """``p`` with the object moved so that its surface lies ``object.gap`` from the fingertip
    along the approach direction, at the starting posture ``q0``: a cylinder's axis or a
    sphere's centre one radius further on, a plane through that point facing the tip."""
    v = scenario.values
    kind = v["object"]["kind"]
    where = f"{scenario.source}: object.placement"
    if kind not in ("cylinder", "sphere", "plane"):
        raise ScenarioError(f"{where}: 'below_fingertip' places cylinders, spheres and planes, "
                            f"not a {kind}")
    approach = np.asarray(v["control"]["approach_direction"], dtype=float)
    if np.linalg.norm(approach) == 0:
        raise ScenarioError(f"{scenario.source}: control.approach_direction: expected a "
                            "non-zero direction")
    approach = approach / np.linalg.norm(approach)
    origin = np.asarray(model.point_jacobian(q0, np.zeros(3), p)[0]).ravel()
    rot = np.column_stack([np.asarray(model.point_jacobian(q0, e, p)[0]).ravel() - origin
                           for e in np.eye(3)])
    tip = controller_tip(model, p)
    touch = origin + rot @ np.asarray(tip.support_point(rot.T @ approach)).ravel()
    surface = touch + v["object"]["gap"] * approach
    centre = surface + (v["object"]["radius"] if kind != "plane" else 0.0) * approach
    values = model.parameter_set.as_dict(p)
    values.update(object_x=centre[0], object_y=centre[1], object_z=centre[2])
    return model.parameter_set.vector(values)


def controller_vector(scenario: Scenario, ctrl, model, p_plant) -> np.ndarray:
    """The controller's parameter vector: the ``[control]`` table, and its model of the
    finger (``model_*``): the plant's parameters ``p_plant`` of ``model`` with the
    ``[model_error]`` table's errors (:func:`model_errors`)."""
    c = dict(scenario.values["control"])
    c.pop("rate")
    for key, names in CONTROL_KEYS.items():
        c.update(zip(names, c.pop(key), strict=True))
    for name in CONTROL_SWITCHES:
        c[name] = float(c[name])
    c["motion"] = float(MOTIONS.index(c["motion"]))
    sensor = scenario.values["sensor"]
    c.update({name: sensor[key] if sensor["noise"] else 0.0
              for name, key in SENSOR_DERIVED.items()})
    for name, value in model_errors(scenario, model.parameter_set.as_dict(p_plant)).items():
        c[f"{MODEL_PREFIX}{name}"] = value
    return np.array([float(c[par.name]) for par in ctrl.parameters])


def model_errors(scenario: Scenario, values: dict) -> dict:
    """The plant parameters ``values`` (by name) as the controller models them, with the
    ``[model_error]`` table's errors: link lengths and joint stiffnesses scaled by one plus
    their relative error, the fingertip radius (each semi-axis) moved by its error."""
    err = scenario.values["model_error"]
    out = dict(values)
    for name, value in values.items():
        if name.startswith("link") and name.endswith("_length"):
            out[name] = value * (1.0 + err["link_lengths"])
        elif name.startswith("joint") and name.endswith("_stiffness"):
            out[name] = value * (1.0 + err["joint_stiffness"])
        elif name == "tip_radius" or name.startswith("tip_semi_axis_"):
            out[name] = value + err["tip_radius"]
            if not out[name] > 0:
                raise ScenarioError(f"{scenario.source}: model_error.tip_radius: expected an "
                                    f"error leaving the modelled {name} > 0, got "
                                    f"{err['tip_radius']:g} m on {value:g} m")
    return out


def sensor_from(scenario: Scenario) -> ForceTorqueSensor:
    """The sensor model of the ``[sensor]`` table (without noise and quantisation when
    ``noise = false``; its bias, drift and calibration errors either way)."""
    s = scenario.values["sensor"]
    errors = dict(force_bias=s["bias_force"], torque_bias=s["bias_torque"],
                  force_drift=s["bias_drift"], scale_error=s["scale_error"],
                  crosstalk=s["crosstalk"])
    if not s["noise"]:
        return ForceTorqueSensor.ideal(bandwidth=s["bandwidth"], **errors)
    return ForceTorqueSensor(force_noise=s["force_noise"], torque_noise=s["torque_noise"],
                             force_resolution=s["force_resolution"],
                             torque_resolution=s["torque_resolution"],
                             bandwidth=s["bandwidth"], **errors)


def controller_tip(model, p):
    """The fingertip surface in the sensor frame, as the IT sensing assumes it, for the
    plant parameters ``p``."""
    return sensor_frame_tip(model, model.parameter_set.as_dict(p).__getitem__)


def columns_for(ports) -> list:
    """The recorded columns of output ports named ``<block>_<port>`` (``plant_q``).

    Parameters
    ----------
    ports : sequence of Port
        Output ports in the order their values are stacked.

    Returns
    -------
    list of (str, int, str)
        Column name (plant outputs renamed, e.g. ``true_force_x``), row in the stacked
        values, unit; ports that are not recorded have no column.
    """
    cols, row = [], 0
    for port in ports:
        owner, _, name = port.name.partition("_")
        if owner == "plant":
            renamed = _PLANT_COLUMNS.get(name, name)
        elif owner == "sensor":
            renamed = _SENSOR_COLUMNS.get(name, name)
        else:
            renamed = name
        if renamed is not None:
            labels = port.labels or tuple(str(i + 1) for i in range(port.size))
            for i in range(port.size):
                col = renamed if port.size == 1 else f"{renamed}_{labels[i]}"
                cols.append((col, row + i, port.unit))
        row += port.size
    return cols


def build_loop(scenario: Scenario) -> Loop:
    """The closed loop of ``scenario`` (built once per scenario within a process)."""
    return Loop(scenario)


def simulate(scenario, progress: bool | None = None, **overrides) -> SimulationResult:
    """Run a scenario.

    Parameters
    ----------
    scenario : str, Path or Scenario
        A scenario file, the name of a built-in scenario, or a loaded scenario.
    progress : bool, optional
        Show a progress bar; by default only when standard error is a terminal.
    **overrides
        Scenario keys to change, dotted (``**{"object.radius": 0.025}``) or with double
        underscores (``object__radius=0.025``).

    Returns
    -------
    SimulationResult
        With ``failure`` empty when the run completed.

    Raises
    ------
    ScenarioError
        For an invalid scenario or override.
    SimulationError
        When the simulation fails; its ``partial`` holds the SimulationResult so far.
    """
    changes = {k.replace("__", "."): v for k, v in overrides.items()}
    if isinstance(scenario, Scenario):
        sc = scenario.with_overrides(changes) if changes else scenario
    else:
        sc = load_scenario(scenario, changes)
    loop = build_loop(sc)
    if sc.values["simulation"]["plant"] == "fmu":
        from .cosim_run import run_cosim  # it builds on this module

        return run_cosim(loop, progress=progress)
    return run_loop(loop, progress=progress)


def _one_blas_thread():
    """The estimators' and batch fits' products on one BLAS thread. Their matrices are tall
    and thin (10 000 contacts by 4 parameters); OpenBLAS splits them over the cores, which
    saves nothing, and when another process holds the other core its threads wait for it
    and spin: the normal matrix of 20 000 rows then took 7.7 ms instead of 0.14 ms, and a
    ``cylinder_38mm`` run 109 ms instead of 79 (the same on an idle machine)."""
    return threadpool_limits(limits=1, user_api="blas")


def run_loop(loop: Loop, progress: bool | None = None) -> SimulationResult:
    """Step a built loop through its scenario's duration."""
    with _one_blas_thread():
        run = _Run(loop, progress, loop.x0)
        run.through()
        return run.finish()


def run_lanes(loops, progress: bool | None = None) -> list:
    """Step built loops of one structure together, :data:`~itsense_cosim.compiled.lanes.LANES`
    at a time in the lanes of one compiled call (:class:`~itsense_cosim.compiled.lanes.Lanes`).

    Each loop is recorded, estimated and summarised as :func:`run_loop` does, from its
    ``lane_x0``; the lanes compute the same operations except the transcendental functions
    (see :mod:`~itsense_cosim.compiled.lanes`), so a result equals :func:`run_loop` from that
    state to round-off on an ideal sensor and statistically on a quantising one. With DOPRI5
    ``lane_x0`` turns the integrator's memory off (see
    :func:`~itsense_cosim.plant.integrators.integrator_states`): the two differ by the
    integration error, 1e-5 of the normal force on ``cylinder_38mm``.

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
    """One loop's run in progress from state ``x0``: what :func:`run_loop` and
    :func:`run_lanes` share.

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
        # The time series' columns as rows (see _result), filled chunk by chunk.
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
        """The state and parameters the next chunk starts from, the estimators' stage's
        (:meth:`~itsense_cosim.scenarios.loop_estimators.EstimatorStage.seed`) after the
        loop's."""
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
        result = _result(self.loop, self.frame[:, :self.done], wall, self.tracker, self.failure,
                         **self.strategy.summary())
        if self.failure:
            raise SimulationError(self.failure.split(": ", 1)[1],
                                  time=self.done * self.loop.period, partial=result)
        if result.failure:
            raise SimulationError(result.failure, time=self.done * self.loop.period,
                                  partial=result)
        return result


def sensor_noise(loop: Loop, n_periods: int) -> np.ndarray:
    """The sensor's standardised noise, one row of 6 per control period from the scenario's
    seed (zeros for an ideal sensor), padded to whole chunks: every run of a scenario, native
    or co-simulated, draws the same sequence."""
    shape = (n_periods + CHUNK_PERIODS, 6)
    if not loop.noise_std:
        return np.zeros(shape)  # drawn and scaled by 0, 2 % of a 10 s run's loop
    rng = np.random.default_rng(loop.scenario.values["sensor"]["seed"])
    return loop.noise_std * rng.standard_normal(shape)


def progress_bar(loop: Loop, n_periods: int, progress: bool | None):
    """A tqdm bar over ``n_periods`` control periods, or None when not shown (by default
    only when standard error is a terminal)."""
    show = sys.stderr.isatty() if progress is None else progress
    if not show:
        return None
    from tqdm import tqdm

    return tqdm(total=n_periods, unit="ms", unit_scale=loop.period * 1e3,
                desc=loop.scenario.name, leave=False)


def penetration_failure(depth: float) -> str:
    """Why a run stops at a penetration of ``depth`` (m) beyond :data:`MAX_PENETRATION`."""
    return (f"the fingertip penetrated the object by {depth * 1e3:.3g} mm "
            f"(limit {MAX_PENETRATION * 1e3:g} mm): the contact model is no longer valid")


def _first_bad(block, finite_states, penetration: int):
    """(index, reason) of the first period whose outputs ``block`` (one row per period) or
    next state (finite or not, per period in ``finite_states``) are unusable; the
    penetration is column ``penetration`` of ``block``."""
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


def make_result(loop: Loop, data: np.ndarray, wall: float, tracker: Reconstruction,
                failure: str, **extra) -> SimulationResult:
    """The SimulationResult of a run.

    Parameters
    ----------
    loop : Loop
        The loop that was run.
    data : numpy.ndarray
        One row per control period, one column per entry of ``loop.columns``.
    wall : float
        Wall-clock time of the run (s).
    tracker : Reconstruction
        The estimators, already fed with the run's contacts.
    failure : str
        Empty for a completed run, else when and why it stopped.
    **extra
        Further summary entries (e.g. how the plant was run).
    """
    frame = np.empty((len(loop.columns) + 2, len(data)))
    frame[1:-1] = data.T
    return _result(loop, frame, wall, tracker, failure, **extra)


def _result(loop: Loop, frame: np.ndarray, wall: float, tracker: Reconstruction,
            failure: str, **extra) -> SimulationResult:
    """:func:`make_result` of a run recorded column by column: ``frame`` has shape
    ``(len(loop.columns) + 2, periods)``, the recorded columns in rows 1 to -2; this fills
    row 0 with the time (s) and row -1 with the true slip speed (m/s), and the time series
    holds its rows as its columns, without a copy (pandas keeps a frame's columns as rows of
    one array)."""
    sc = loop.scenario
    names = [c[0] for c in loop.columns]
    frame[0] = np.arange(frame.shape[1]) * loop.period
    slip = frame[[1 + names.index(f"true_slip_velocity_{a}") for a in "xyz"]]
    np.sqrt(slip[0] ** 2 + slip[1] ** 2 + slip[2] ** 2, out=frame[-1])
    names = ["time", *names, "true_slip_speed"]
    ts = pd.DataFrame(frame.T, columns=names, copy=False)
    units = {"time": "s", "true_slip_speed": "m/s", **{c[0]: c[2] for c in loop.columns}}
    rolling = sc.get("control.motion") == "roll"
    # The frame's rows by name: a column of the DataFrame costs a hundred times as much.
    columns = dict(zip(names, frame, strict=True))
    summary = summarise(columns, sc.get("control.normal_force"),
                        None if rolling else sc.get("control.tangential_speed"),
                        wall)
    summary.update(tracker.summary())
    summary["scenario"] = sc.name
    values = loop.model.parameter_set.as_dict(loop.p_plant)
    # Where the object really is (object.placement may have moved it), for the plots.
    summary["object_position_m"] = [values.get(f"object_{a}") for a in "xyz"]
    summary["finger_joints"] = loop.model.n_joints
    if not failure:
        failure = press_failure(columns, sc.get("control.normal_force"),
                                sc.get("control.torque_limit"), loop.model.n_joints)
    summary["completed"] = not failure
    if failure:
        summary["failure"] = failure
    summary.update(extra)
    return SimulationResult(ts, units, summary, sc, estimates=tracker.history(),
                            failure=failure)
