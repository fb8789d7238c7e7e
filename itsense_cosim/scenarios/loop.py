"""A scenario's closed loop, built: its blocks composed into one control-period function.

A built loop holds that function, its parameter vector and initial state, and the columns a
run records. The plant, the force/torque sensor and the hybrid controller are native blocks
composed into one CasADi Function per control period, the online estimators' per-contact
steps after them (:mod:`~itsense_cosim.scenarios.loop_estimators`). Every number of a
scenario is a run-time parameter (:mod:`~itsense_cosim.scenarios.loop_parameters`), so the
blocks and their compiled chunks (:mod:`~itsense_cosim.compiled.lanes`) are built once per
structure and shared by its loops. :mod:`~itsense_cosim.scenarios.runner` steps a built loop.
"""

import functools
from dataclasses import dataclass, field

import numpy as np

from ..compiled.lanes import LANES, Lanes, StepOutline
from ..compiled.structures import stored
from ..control.hybrid import HybridController, build_hybrid_controller
from ..cosim import Block, Connection, compose
from ..errors import ParameterError, ScenarioError
from ..plant.block import plant_block
from ..plant.finger import MAX_START_PENETRATION, build_finger
from ..plant.integrators import integrator_states
from ..plant.urdf import FINGERS, scenario_chain
from ..sensing.sensor_block import sensor_block, sensor_initial_state, sensor_parameters
from .exploration import check_motion
from .loop_estimators import STAGE_INPUTS, estimator_stage
from .loop_parameters import controller_vector, place_below_fingertip, plant_overrides, sensor_from
from .reconstruction import estimated_methods
from .scenario import Scenario, scenario_folder

__all__ = ["Loop", "build_loop", "CONNECTIONS", "ESTIMATOR_CONNECTIONS", "columns_for",
           "forget_structures"]

CONNECTIONS = (
    Connection("plant.force_sensor", "sensor.force_true"),
    Connection("plant.torque_sensor", "sensor.torque_true"),
    Connection("sensor.force", "controller.force"),
    Connection("sensor.torque", "controller.torque"),
    Connection("plant.theta", "controller.theta"),
    Connection("controller.tau", "plant.tau"),
)

ESTIMATOR_CONNECTIONS = tuple(Connection(f"controller.{port.name}", f"estimators.{port.name}")
                              for port in STAGE_INPUTS)
"""The estimator block's inputs (:mod:`~itsense_cosim.scenarios.loop_estimators`), wired to
the controller's IT contact after :data:`CONNECTIONS`."""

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
        The initial state in SIMD lanes (:func:`~.runner.run_lanes`): ``x0`` with the plant
        integrator's states at their ``lane_start``
        (:func:`~itsense_cosim.plant.integrators.integrator_states`).
    period : float
        Control period (s).
    columns : list of (str, int, str)
        Recorded column name, row in the stacked outputs, unit (:func:`columns_for`).
    stage : EstimatorStage
        The scenario's online estimators as a block after the controller
        (:func:`~itsense_cosim.scenarios.loop_estimators.estimator_stage`); runs step the
        blocks composed with it (:meth:`lanes` with ``estimators``).
    """

    def __init__(self, scenario: Scenario):
        self.scenario = scenario
        v = scenario.values
        self.period = 1.0 / v["control"]["rate"]
        chain = _chain(v["finger"], scenario.source)
        self.model = build_finger(chain, tip=v["finger"]["tip"], obj=v["object"]["kind"])
        q0 = np.asarray(v["finger"]["initial_joint_angles"], dtype=float)
        self.p_plant = self.model.param_vector(**plant_overrides(scenario))
        if v["object"]["placement"] == "below_fingertip":
            self.p_plant = place_below_fingertip(self.model, self.p_plant, q0, scenario)
        x0_plant = _initial_plant_state(self.model, q0, self.p_plant, scenario)

        check_motion(scenario, self.model.chain)
        shape = (chain, v["finger"]["tip"], v["object"]["kind"], self.period,
                 v["simulation"]["plant_step"], v["simulation"]["scheme"],
                 v["sensor"]["max_latency"])
        built = _structure(*shape)
        self._shape, self._built = shape, built
        self.blocks, self.controller = built.blocks, built.controller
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
        self.columns = columns_for(built.outputs)
        self.noise_std = 1.0 if v["sensor"]["noise"] else 0.0
        self._lanes = built.lanes
        est = v["estimator"]
        self._stage_key = (2 if self.model.chain.is_planar else 3, est["shape"],
                           estimated_methods(scenario), est["penetration_correction"])
        if self._stage_key not in built.stages:
            built.stages[self._stage_key] = _stage(shape, self._stage_key)
        self.stage = built.stages[self._stage_key]

    @property
    def block(self) -> Block:
        """Plant, sensor and controller composed (see the class's attributes)."""
        return self._built.block

    def advance(self, x0, noise, p):
        """Run ``noise.shape[1]`` control periods in one compiled call (one lane of :meth:`lanes`).

        Parameters
        ----------
        x0 : numpy.ndarray, shape (nx,)
            State at the start of the first period (SI units, the layout of :attr:`x0`).
        noise : numpy.ndarray, shape (6, periods)
            Standard-normal sensor noise samples, one column per period (the sensor scales them).
        p : numpy.ndarray, shape (np,)
            Parameter vector (SI units, the layout of :attr:`p`).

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
        """Run the periods of :meth:`advance`, keeping only the last state and a finiteness flag.

        What a run needs of the states: the last one, and whether each period's was finite
        (:meth:`Lanes.final <itsense_cosim.compiled.lanes.Lanes.final>`).

        Parameters
        ----------
        x0 : numpy.ndarray, shape (nx,)
            State at the start of the first period (SI units, the layout of :attr:`x0`).
        noise : numpy.ndarray, shape (6, periods)
            Standard-normal sensor noise samples, one column per period.
        p : numpy.ndarray, shape (np,)
            Parameter vector (SI units, the layout of :attr:`p`).

        Returns
        -------
        x_end : numpy.ndarray, shape (nx,)
            State after the last period.
        ys : numpy.ndarray, shape (ny, periods)
            Outputs at the start of each period.
        finite : numpy.ndarray of bool, shape (periods,)
            Whether each period's state is finite.
        """
        x_end, ys, finite = self.lanes(1).final(np.asarray(x0, dtype=float)[:, None],
                                                np.asarray(noise, dtype=float).T[:, :, None],
                                                np.asarray(p, dtype=float)[:, None])
        return x_end[:, 0], ys[:, :, 0].T, finite[:, 0]

    def lanes(self, count: int = LANES, estimators: bool = False) -> Lanes:
        """The loop's control period, compiled for ``count`` loops of its structure at once.

        It is compiled on first use and shared by every loop of the structure. With
        ``estimators``, the loop's blocks are composed with the :attr:`stage`'s after them
        (state, parameters and outputs extended by the stage's), as runs use it.

        Parameters
        ----------
        count : int
            Number of loops stepped side by side (SIMD lanes).
        estimators : bool
            Whether the online estimators' stage runs after the controller.

        Returns
        -------
        Lanes
            The compiled period function for ``count`` lanes.
        """
        stage = self._stage_key if estimators else None
        if (count, stage) not in self._lanes:
            # The step's outline is kept in the cache folder: with its library there too, a
            # process loads the library without composing the step or serialising it.
            self._lanes[count, stage] = Lanes.outlined(
                _run_outline(self._shape, stage), functools.partial(_run_step, self._shape, stage),
                count)
        return self._lanes[count, stage]


def _chain(finger: dict, source: str):
    """The chain of a scenario's validated ``[finger]`` (:func:`scenario_chain`), a
    registered one built once per process and factory: a chain is never changed, and
    building one is a noticeable part of every warm run."""
    if not finger["urdf"]:
        return _registered_chain(finger["chain"], FINGERS.get(finger["chain"]))
    return scenario_chain(finger, scenario_folder(source))


@functools.cache
def _registered_chain(name: str, factory):
    """The chain ``name`` of :data:`~itsense_cosim.plant.urdf.FINGERS`, as ``factory``
    (its entry there) builds it: an entry registered anew is built anew."""
    return scenario_chain({"chain": name})


def _initial_plant_state(model, q0, p_plant, scenario: Scenario):
    """The plant at rest at ``q0``; a tip starting inside the object is a mistake of the
    scenario's keys (ScenarioError naming them), not of the plant's parameters."""
    try:
        return model.initial_state(q0, p_plant)
    except ParameterError:
        pen = float(model.penetration(q0, p_plant))
        if not pen > MAX_START_PENETRATION:
            raise
        raise ScenarioError(
            f"{scenario.source}: object: the fingertip starts {pen * 1e3:.3g} mm inside the "
            f"object at finger.initial_joint_angles (at most {MAX_START_PENETRATION * 1e3:g} "
            "mm); move it with object.position, set object.placement = \"below_fingertip\" "
            "(object.gap from the tip), or change finger.initial_joint_angles") from None


@dataclass(frozen=True)
class _Structure:
    """What a loop's numbers do not change: its blocks, their composition and the compiled
    chunks, shared by every loop of the same structure in a process.

    ``shape`` is the arguments of :func:`_structure` and ``outputs`` the composition's
    output ports, which is all a run needs of the composition when its library is cached:
    :attr:`block` itself is loaded or composed on first use.
    """

    shape: tuple
    blocks: tuple
    controller: HybridController
    outputs: tuple
    lanes: dict = field(default_factory=dict)
    stages: dict = field(default_factory=dict)
    steps: dict = field(default_factory=dict)

    @functools.cached_property
    def block(self) -> Block:
        """The blocks composed; external input ``sensor.noise``."""
        return _composed(self.shape)

    def __getstate__(self):
        """What the cache folder keeps: no composition (its Functions are most of the
        structure's and kept apart, :func:`_composed`), nothing compiled in this process."""
        state = {name: value for name, value in vars(self).items() if name != "block"}
        state.update(lanes={}, stages={}, steps={})
        return state


@functools.lru_cache(maxsize=8)
@stored("loop")
def _structure(chain, tip, obj, period, plant_step, scheme, max_latency) -> _Structure:
    """The blocks of a loop; every number of a scenario (plant, sensor and controller
    parameters, the controller's model of the finger included) is a run-time parameter, so
    a sweep builds and compiles this once per finger, object kind, rate and scheme, and a
    later process loads it from the cache folder (:mod:`~itsense_cosim.compiled.structures`)."""
    model = build_finger(chain, tip=tip, obj=obj)
    plant = plant_block(model, period, plant_step, scheme)
    sensor = sensor_block(period, max_latency)
    controller = build_hybrid_controller(model, period)
    blocks = (plant, sensor, controller.block)
    block = _composition(blocks)
    built = _Structure((chain, tip, obj, period, plant_step, scheme, max_latency), blocks,
                       controller, block.outputs)
    vars(built)["block"] = block  # composed already: the cached property keeps it
    return built


def _composition(blocks) -> Block:
    """Plant, sensor and controller ``blocks`` composed into the loop."""
    return compose("loop", blocks, CONNECTIONS, external=["sensor.noise"])


@stored("loop_block")
def _composed(shape) -> Block:
    """The composition of the loop of ``shape`` (the arguments of :func:`_structure`)."""
    return _composition(_structure(*shape).blocks)


@stored("estimator_stage")
def _stage(shape, stage_key):
    """The estimator stage of key ``stage_key`` after the loop of ``shape`` (the arguments
    of :func:`_structure`), kept in the cache folder as the loop is."""
    return estimator_stage(_structure(*shape).block, *stage_key)


def _run_step(shape, stage_key):
    """The period step of the loop of ``shape`` (the arguments of :func:`_structure`), with
    the estimator stage of ``stage_key`` after its blocks unless that is None."""
    built = _structure(*shape)
    if stage_key not in built.steps:
        if stage_key is None:
            built.steps[stage_key] = built.block.info["step"]
        else:
            stage = built.stages.get(stage_key) or _stage(shape, stage_key)
            built.steps[stage_key] = compose(
                "loop", (*built.blocks, stage.block), CONNECTIONS + ESTIMATOR_CONNECTIONS,
                external=["sensor.noise"]).info["step"]
    return built.steps[stage_key]


@stored("run_outline")
def _run_outline(shape, stage_key) -> StepOutline:
    """The outline of :func:`_run_step` (what its compiled lanes need of it when cached)."""
    return StepOutline.of(_run_step(shape, stage_key))


def forget_structures() -> None:
    """Drop the blocks and compiled chunks this process keeps for the loops it has built.

    The compiled libraries and the stored structures
    (:mod:`~itsense_cosim.compiled.structures`) stay in the cache folder: the next loop loads
    its blocks from there, or builds them when the folder does not hold them.
    """
    _structure.cache_clear()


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
    """The closed loop of ``scenario`` (its blocks are built once per structure in a process)."""
    return Loop(scenario)
