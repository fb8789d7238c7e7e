"""Where a run's finger and object are, from the plant's own symbolic descriptions.

The links, the fingertip's shape and the object's surface of a scenario. The link
polylines and the sensor's rotation are
:func:`~itsense_cosim.plant.chain.chain_expressions` frozen into one CasADi Function of
the joint angles. The object is the plant's
:func:`~itsense_cosim.plant.contact.object_surface`, whose implicit function is a quadratic
in the position: its Hessian, gradient and value at the origin give the ``(A, b, c)`` form
the views draw.
"""

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..plant.chain import chain_expressions, chain_parameters
from ..plant.contact import object_parameters, object_surface, tip_parameters
from ..plant.parameters import ParameterSet
from ..plant.urdf import scenario_chain
from ..scenarios.loop_parameters import plant_overrides
from ..scenarios.scenario import scenario_folder

__all__ = ["FingerPoses", "finger_poses"]


@dataclass(frozen=True)
class FingerPoses:
    """A scenario's finger and object, ready to place at any joint angles.

    Attributes
    ----------
    kinematics : casadi.Function
        ``kinematics(q) -> (points, rotation)``: the base, every joint and the sensor origin
        as the columns of ``points`` (m, base frame), and the world-from-sensor rotation.
    tip_semi_axes : numpy.ndarray
        The fingertip's semi-axes (m) along the sensor axes (three equal ones for a sphere).
    object_form : tuple
        The object ``(A, b, c)`` with ``r^T A r + 2 b^T r + c = 0`` (r in m, base frame);
        ``A`` is zero for a plane.
    planar : bool
        True for a finger moving in the base x-y plane (it explores a conic there).
    """

    kinematics: ca.Function
    tip_semi_axes: np.ndarray
    object_form: tuple
    planar: bool

    def place(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The link points and sensor rotations at joint angles ``q``.

        Parameters
        ----------
        q : numpy.ndarray
            Joint angles (rad), shape ``(frames, joints)``.

        Returns
        -------
        points : numpy.ndarray
            Shape ``(frames, joints + 1, 3)`` (m): the joints, base first, then the sensor
            origin.
        rotations : numpy.ndarray
            Shape ``(frames, 3, 3)``, world from sensor.
        """
        q = np.asarray(q, dtype=float)
        frames = len(q)
        points, rot = self.kinematics.map(frames)(q.T)
        points = np.asarray(points).reshape(3, frames, -1).transpose(1, 2, 0)
        # Mapped matrices come side by side, 3 x (3 frames).
        rotations = np.asarray(rot).reshape(3, frames, 3).transpose(1, 0, 2)
        return points, rotations


def finger_poses(scenario, summary: dict) -> FingerPoses:
    """The :class:`FingerPoses` of ``scenario`` as its run had them.

    Parameters
    ----------
    scenario : Scenario
        The scenario that was run (its ``[finger]``, ``[plant]`` and ``[object]`` tables).
    summary : dict
        The run's summary; its ``object_position_m`` is where ``object.placement`` put the
        object.

    Returns
    -------
    FingerPoses
    """
    v = scenario.values
    chain = scenario_chain(v["finger"], scenario_folder(scenario.source))
    tip, kind = v["finger"]["tip"], v["object"]["kind"]
    params = ParameterSet(chain_parameters(chain) + tip_parameters(tip)
                          + object_parameters(kind))
    given = plant_overrides(scenario)
    placed = summary.get("object_position_m") or ()
    given.update({f"object_{a}": x for a, x in zip("xyz", placed, strict=False)
                  if x is not None})
    p = params.vector({k: x for k, x in given.items() if k in params})
    values = params.as_dict(p)
    q = ca.SX.sym("q", chain.n_joints)
    ce = chain_expressions(chain, params, q, ca.SX.zeros(chain.n_joints), ca.SX.zeros(3, 1))
    fixed = [ca.substitute(e, params.symbols(), ca.DM(p)) for e in
             (ca.horzcat(*ce.joint_positions, ce.sensor_origin), ce.sensor_rotation)]
    kinematics = ca.Function("kinematics", [q], fixed, ["q"], ["points", "rotation"])
    semi = (np.full(3, values["tip_radius"]) if tip == "sphere"
            else np.array([values[f"tip_semi_axis_{a}"] for a in "xyz"]))
    return FingerPoses(kinematics, semi, _object_form(kind, params, p), chain.is_planar)


def _object_form(kind: str, params: ParameterSet, p: np.ndarray) -> tuple:
    """The object of ``kind`` with parameter vector ``p`` as ``(A, b, c)`` (m)."""
    r = ca.SX.sym("r", 3)
    s = object_surface(kind, params.symbol).implicit(r)
    hessian, gradient = ca.hessian(s, r)
    at_origin = [ca.substitute(e, r, ca.DM.zeros(3)) for e in (0.5 * hessian, 0.5 * gradient, s)]
    a, b, c = ca.Function("form", [params.symbols()], at_origin)(p)
    return np.asarray(a), np.asarray(b).ravel(), float(c)
