"""The finger plant as a discrete-time block advancing one control period."""

import casadi as ca

from ..cosim.block import Block, Port
from ..errors import ParameterError
from .integrators import integrator_states, plant_period

__all__ = ["plant_block"]

_LABELS = {3: ("x", "y", "z")}


def plant_block(model, period: float, plant_step: float, scheme: str = "ros2") -> Block:
    """The plant integrated over one control period with the torques held.

    Parameters
    ----------
    model : FingerModel
        The finger and object.
    period : float
        Control period (s); a whole multiple of ``plant_step``.
    plant_step : float
        Integration step (s).
    scheme : str
        Scheme of :func:`~itsense_cosim.plant.integrators.fixed_step`.

    Notes
    -----
    Input ``tau`` (actuator torques, N m). Outputs: every output of ``model.outputs`` at the
    start of the period (a 3 x 3 output is flattened column by column); they depend on the
    state only, so the block has no direct feedthrough. The state is the model's followed by
    the scheme's own (:func:`~itsense_cosim.plant.integrators.integrator_states`).
    """
    n_sub = round(period / plant_step)
    if n_sub < 1 or abs(n_sub * plant_step - period) > 1e-9 * period:
        raise ParameterError(f"simulation.plant_step: expected a whole fraction of the control "
                             f"period {period:g} s, got {plant_step:g} s")
    advance = plant_period(model, scheme, period / n_sub, n_sub)
    memory = integrator_states(scheme)
    nx = model.nx + len(memory)
    x = ca.SX.sym("x", nx)
    tau = ca.SX.sym("tau", model.nu)
    p = ca.SX.sym("p", model.np)
    outs = model.outputs(x[:model.nx], tau, p)
    if not isinstance(outs, (list, tuple)):
        outs = [outs]
    flat = [ca.vec(o) for o in outs]
    names = ["x", "tau", "p"]
    output = ca.Function("plant_output", [x, tau, p], flat, names, list(model.output_names))
    xm, taum, pm = ca.MX.sym("x", nx), ca.MX.sym("tau", model.nu), ca.MX.sym("p", model.np)
    update = ca.Function("plant_update", [xm, taum, pm], [advance(xm, taum, pm)], names,
                         ["x_next"])
    out_ports = tuple(Port(name, f.numel(), unit, labels=_LABELS.get(f.numel(), ()))
                      for name, f, unit in zip(model.output_names, flat, model.output_units,
                                               strict=True))
    joints = tuple(str(i + 1) for i in range(model.nu))
    states = tuple(Port(name, 1, unit) for name, unit in zip(model.state_names,
                                                             model.state_units, strict=True))
    states += tuple(Port(s.name, 1, s.unit, s.description) for s in memory)
    return Block(
        name="plant",
        inputs=(Port("tau", model.nu, "N m", "actuator torques", joints),),
        outputs=out_ports,
        states=states,
        parameters=tuple(model.parameters),
        output=output,
        update=update,
        feedthrough=False,
        info={"substeps": n_sub, "scheme": scheme, "plant_step": period / n_sub},
    )
