"""The finger plant as an FMU: its CasADi Functions and metadata in the exporter's shape.

Every name, unit, start value and range comes from the plant (:mod:`itsense_cosim.plant`):

- states: ``model.state_names`` (``q1 q2 dq1 dq2 theta1 theta2 dtheta1 dtheta2 z1`` for the
  planar finger), starting at rest at the posture ``q0`` (:meth:`FingerModel.initial_state`);
- inputs: the actuator torques ``tau[1] .. tau[n]`` (N m; the plant's ``tau_1 .. tau_n``),
  starting at the holding torque of ``q0`` so that an unconnected FMU stays put; optionally
  the object pose (see :data:`POSE_PARAMETERS`);
- parameters: every entry of ``model.parameter_set`` with its unit, default and range;
- outputs: every output of ``model.outputs``, vectors as ``force_sensor[1..3]``, the 3 x 3
  ``sensor_rotation`` column by column as ``sensor_rotation[i,j]``.

Co-Simulation advances with one of the native plant's schemes, each internal step one substep
of the plant block (:func:`~itsense_cosim.plant.integrators.plant_period`), so an FMU and the
native plant block agree to rounding at the same step. The default (:data:`CS_SCHEME` at
:data:`CS_STEP`) is error-controlled: DOPRI5 bisects a step where its error estimate asks.
The scheme's own states (:func:`~itsense_cosim.plant.integrators.integrator_states`: DOPRI5's
start depth ``dopri5_depth``, dimensionless) follow the model's; Model Exchange leaves them
at their start value.
"""

import math
from pathlib import Path

import casadi as ca
import numpy as np

from ..errors import ParameterError
from ..plant.chain import Chain
from ..plant.finger import FingerModel, build_finger
from ..plant.integrators import integrator_states, plant_period
from .export import export_fmu
from .model import ExportableModel, Variable

__all__ = ["CS_SCHEME", "CS_STEP", "POSE_PARAMETERS", "export_plant_fmu", "plant_exportable",
           "plant_fmu_name"]

CS_SCHEME = "dopri5"
"""Co-Simulation scheme of the FMU by default: DOPRI5, error-controlled, which follows the
contact chatter that ROS2's damping smooths away and stays finite on stiffer contacts
(``tests/test_fmi_cs_accuracy.py``; figures in ``fmus/README.md``)."""

CS_STEP = 1e-4
"""Internal Co-Simulation step (s) of the FMU by default, shorter than DOPRI5's recommended
5e-4 s for accuracy; every communication step that is a whole multiple of it is valid."""

POSE_PARAMETERS = ("object_x", "object_y", "object_z", "object_yaw", "object_pitch",
                   "object_roll")
"""Object pose parameters that ``pose_inputs=True`` turns into FMU inputs. The contact model
treats the pose as quasi-static: the object's own velocity does not enter the contact
damping or the slip velocity, so a moving object should move slowly against the tip."""

# Bristle deflections are of order mu F / sigma0, about 1e-4 m: a nominal that scale keeps an
# importer's error control from ignoring them next to angles of order 1 rad.
_BRISTLE_NOMINAL = 1e-4


def plant_fmu_name(model: FingerModel) -> str:
    """The FMU's model name (and model identifier), unique to the kind of ``model``.

    ``finger_<tip>_<object>`` for the planar finger, ``finger_spatial_<tip>_<object>`` for
    the spatial three-joint one and ``finger_<n>joint_<tip>_<object>`` for other spatial
    fingers of ``n`` joints."""
    chain = model.chain
    kind = ("finger" if chain.is_planar else "finger_spatial" if chain.n_joints == 3
            else f"finger_{chain.n_joints}joint")
    return f"{kind}_{model.tip}_{model.obj}"


def _lower(par) -> float | None:
    if not math.isfinite(par.lower):
        return None
    # FMI ranges are closed: an open lower bound (a mass > 0) becomes the next double.
    return par.lower if par.lower_inclusive else math.nextafter(par.lower, math.inf)


def _upper(par) -> float | None:
    return par.upper if math.isfinite(par.upper) else None


def _signals(kind, nx, model, pose, kept, index):
    """The FMU's ``nx`` states, inputs and parameters as symbols of ``kind`` (SX or MX).

    With them, the plant's torques and parameter vector rebuilt from those symbols (the
    pose inputs in place).
    """
    x = kind.sym("x", nx)
    u = kind.sym("u", model.nu + len(pose))
    p = kind.sym("p", len(kept))
    full = [None] * len(index)
    for i, par in enumerate(kept):
        full[index[par.name]] = p[i]
    for i, par in enumerate(pose):
        full[index[par.name]] = u[model.nu + i]
    return x, u, p, u[:model.nu], ca.vertcat(*full)


def plant_exportable(model: FingerModel, scheme: str = CS_SCHEME, step: float = CS_STEP,
                     q0=None, pose_inputs: bool = False) -> ExportableModel:
    """The finger plant in the shape :func:`~itsense_cosim.fmi.export_fmu` expects.

    Parameters
    ----------
    model : FingerModel
        The finger and object (:func:`~itsense_cosim.plant.build_finger`).
    scheme : str
        Co-Simulation integration scheme of
        :func:`~itsense_cosim.plant.integrators.plant_period` (:data:`CS_SCHEME`: DOPRI5,
        error-controlled).
    step : float
        Internal Co-Simulation step (s); communication steps are whole multiples of it
        (:data:`CS_STEP`).
    q0 : array_like, optional
        Starting link angles (rad); the chain's nominal posture
        (:attr:`FingerModel.nominal_q`, ``NOMINAL_Q`` for the planar finger) if None.
        Sets the state start values (at rest) and the torque inputs' start values (the
        holding torque), both at the default parameters.
    pose_inputs : bool
        Make the object pose (:data:`POSE_PARAMETERS` present in the model) inputs instead
        of parameters, so a master can move the object during a run.

    Returns
    -------
    ExportableModel

    Raises
    ------
    ParameterError
        For a bad scheme, step or posture (e.g. the tip starting inside the object).
    """
    if not isinstance(model, FingerModel):
        raise ParameterError(f"model: expected a FingerModel, got {type(model).__name__}")
    pose = [par for par in model.parameters if pose_inputs and par.name in POSE_PARAMETERS]
    kept = [par for par in model.parameters if par not in pose]
    memory = integrator_states(scheme)
    states, inputs = _state_and_input_variables(model, q0, pose, memory)
    rhs, outputs, step_fn = _functions(model, scheme, step, pose, kept, memory)
    return ExportableModel(
        name=plant_fmu_name(model), rhs=rhs, outputs=outputs, step=step_fn,
        step_size=float(step), states=states, inputs=inputs,
        parameters=[_ranged_variable(par) for par in kept],
        output_variables=[Variable(name, unit, description=f"plant output {name}")
                          for name, unit in zip(model.output_names, model.output_units,
                                                strict=True)],
        description=(f"{model.n_joints}-joint finger with a {model.tip} fingertip on a "
                     f"{model.obj}, {model.friction} friction; CS scheme {scheme}, "
                     f"step {step:g} s"),
    )


def _functions(model, scheme, step, pose, kept, memory):
    """The FMU's ``rhs``, ``outputs`` and Co-Simulation ``step`` Functions of ``(x, u, p)``.

    ``x`` is the model's state followed by the scheme's ``memory`` states (constant in
    Model Exchange), ``u`` the torques followed by the ``pose`` inputs, ``p`` the ``kept``
    parameters; ``step`` advances one internal step of ``step`` seconds with ``scheme``.
    """
    index = {par.name: i for i, par in enumerate(model.parameters)}
    nx = model.nx + len(memory)
    x, u, p, tau, p_plant = _signals(ca.SX, nx, model, pose, kept, index)
    io = ["x", "u", "p"]
    rhs = ca.Function("rhs", [x, u, p], [ca.vertcat(model.rhs(x[:model.nx], tau, p_plant),
                                                    ca.DM.zeros(len(memory)))], io, ["xdot"])
    outs = model.outputs(x[:model.nx], tau, p_plant)
    outs = outs if isinstance(outs, (list, tuple)) else [outs]
    outputs = ca.Function("outputs", [x, u, p], list(outs), io, list(model.output_names))
    plant_step = plant_period(model, scheme, step, 1)
    # DOPRI5's bisections are branches: called on SX, every branch would be expanded.
    kind = ca.SX if plant_step.is_a("SXFunction") else ca.MX
    xs, us, ps, tau_s, p_plant_s = _signals(kind, nx, model, pose, kept, index)
    step_fn = ca.Function("step", [xs, us, ps], [plant_step(xs, tau_s, p_plant_s)], io,
                          ["x_next"])
    return rhs, outputs, step_fn


def _state_and_input_variables(model, q0, pose, memory):
    """The FMU's state and input variables, starting at rest at ``q0`` (rad) held there.

    ``q0`` None is the chain's nominal posture; the start values are at the default
    parameters. The states are the model's, then the scheme's ``memory``; the inputs the
    torques, then the ``pose`` parameters.
    """
    p_default = model.p_default()
    q_start = np.asarray(model.nominal_q if q0 is None else q0, dtype=float)
    x0 = model.initial_state(q_start, p_default)
    hold = model.holding_torque(q_start, p_default)
    bristles = {f"z{i}" for i in range(1, 4)}
    states = [Variable(name, unit, float(x0[i]), f"state {name}",
                       nominal=_BRISTLE_NOMINAL if name in bristles else None)
              for i, (name, unit) in enumerate(zip(model.state_names, model.state_units,
                                                   strict=True))]
    states += [Variable(s.name, s.unit, s.start, s.description) for s in memory]
    # tau_1 .. tau_n become the FMI vector tau[1] .. tau[n], which importers (and
    # FMUUnit) read as one port like the outputs force_sensor[1..3].
    base = model.input_names[0].rstrip("0123456789").rstrip("_")
    inputs = [Variable(f"{base}[{i + 1}]", unit, float(hold[i]),
                       f"actuator torque of joint {i + 1}")
              for i, unit in enumerate(model.input_units)]
    return states, inputs + [_ranged_variable(par) for par in pose]


def _ranged_variable(par) -> Variable:
    """The FMU variable of plant parameter ``par``, with its unit, default and range."""
    return Variable(par.name, par.unit, par.default, par.description, min=_lower(par),
                    max=_upper(par))


def export_plant_fmu(path, fmi_version: int = 2, tip: str = "sphere", obj: str = "cylinder",
                     friction: str = "elastoplastic", scheme: str = CS_SCHEME,
                     step: float = CS_STEP, q0=None, pose_inputs: bool = False,
                     stop_time: float = 1.0, default_step: float | None = None,
                     chain: Chain | None = None) -> Path:
    """Build the finger plant FMU (Model Exchange and Co-Simulation, with C sources).

    Parameters
    ----------
    path : str or Path
        Target ``.fmu`` file, or an existing folder to write the FMU into, named after
        :func:`plant_fmu_name` and the FMI version (``finger_sphere_cylinder_fmi3.fmu``) so
        that the two versions exported to one folder do not overwrite each other.
    fmi_version : {2, 3}
        FMI standard version.
    tip, obj, friction : str
        Passed to :func:`~itsense_cosim.plant.build_finger`.
    scheme, step, q0, pose_inputs
        See :func:`plant_exportable`.
    stop_time : float
        DefaultExperiment stop time (s).
    default_step : float, optional
        DefaultExperiment communication step (s), a whole multiple of ``step`` (``step`` if
        None).
    chain : Chain, optional
        Finger description passed to :func:`~itsense_cosim.plant.build_finger` (the planar
        two-link finger if None), e.g. :func:`~itsense_cosim.plant.spatial_three_joint`.

    Returns
    -------
    Path
        The written FMU.
    """
    model = build_finger(chain, tip=tip, obj=obj, friction=friction)
    exportable = plant_exportable(model, scheme, step, q0, pose_inputs)
    if Path(path).is_dir():
        path = Path(path) / f"{exportable.name}_fmi{fmi_version}.fmu"
    return export_fmu(exportable, path, fmi_version=fmi_version, stop_time=stop_time,
                      default_step=default_step)
