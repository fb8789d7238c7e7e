"""The controller's robust gains: the envelope's acceptance, and the search that met it.

The nominal design (``design/pid_design.ipynb``, first part) is ``pidtune`` on the composed
loop linearised pressed at rest; along a run, sliding, its loops cross 0 dB near the
elastic modes (85-95 Hz) with little margin, and the sensor's quantisation makes them ring.
The robust gains come from a coordinate search of the acceptance over simulated envelope
points (:func:`coordinate_search`): each gain in turn multiplied and divided by a step (2,
then sqrt 2, then 2^(1/4)), a change kept when it lowers the number of failing points or
their total excess. It starts from :data:`START`, the nominal design with the rate and
derivative filter at 0.6 ms, which the margin analysis calls for. The defaults of
:func:`~itsense_cosim.control.hybrid.controller_parameters` are :data:`ROBUST`, its result
on 32 points from seed 3, rounded to three digits::

    python -m itsense_cosim.design.robust --points 32 --seed 3

with two changes then made on the margin map (:mod:`~itsense_cosim.design.margin_map`),
which the search's acceptance cannot see. ``position_tf`` is 0.2 ms. And of the search's
0.021 N m s/rad of joint damping, 0.015 moved into the plant's motor drivers
(``actuator{i}_damping``), which act without the control period's delay, and 0.01 stays in
the controller: at 1 kHz the damping's own loop, crossing over at 45-100 Hz while sliding,
and the stiff joints' 210-280 Hz elastic modes got its rates a period late. All of it in the
drivers rings the friction-compensated slides.

Above 1 N (``position_schedule_force``) the position law's proportional gain grows with
f_d, a schedule the search keeps fixed: without it the uncompensated breakaways at 2.4-3 N
threw the tip off the contact.
"""

import argparse
import math
from dataclasses import dataclass

import numpy as np

from ..control.hybrid import controller_parameters
from ..errors import SimulationError
from ..scenarios.simulation import simulate
from .envelope import BASE_SCENARIO, envelope_points

__all__ = ["NOMINAL", "NOMINAL_ACTUATORS", "NOMINAL_DESIGN_OVERRIDES", "START", "ROBUST",
           "SEARCH_SPACE", "Acceptance", "acceptance", "envelope_score", "coordinate_search",
           "RINGING_LIMIT", "RMS_LIMIT_COMPENSATED", "RMS_LIMIT_UNCOMPENSATED"]

RINGING_LIMIT = 0.02
"""Largest ``normal_force_ringing_N`` as a fraction of f_d at any envelope point."""
RMS_LIMIT_COMPENSATED = 0.05
"""Largest ``normal_force_rms_error_N`` / f_d with friction compensation."""
RMS_LIMIT_UNCOMPENSATED = 0.08
"""The same without: stick-slip's breakaways legitimately jolt the normal force."""

NOMINAL = {"force_kp": 0.122, "force_ki": 30.5, "position_kp": 0.422, "position_ki": 6.54,
           "position_kd": 0.00681, "position_tf": 0.003, "joint_damping": 0.05,
           "frame_filter": 0.01, "compensation_filter": 0.006}
"""The nominal design: pidtune at the pressed equilibrium (the notebook's first part)."""

NOMINAL_ACTUATORS = {"plant.actuator1_damping": 0.0, "plant.actuator2_damping": 0.0}
"""The planar finger's actuators as the nominal design had them: without the motor drivers'
damping, all of it the controller's (``joint_damping``)."""

NOMINAL_DESIGN_OVERRIDES = {**{f"control.{k}": v for k, v in NOMINAL.items()},
                            "plant.friction_v_s": 0.001, **NOMINAL_ACTUATORS}
"""The design scenario as the nominal design was made on it: the nominal gains, the
default Stribeck velocity (the stick-slip scenarios have used 2 mm/s since) and
:data:`NOMINAL_ACTUATORS`."""

START = {"force_kp": 0.0725, "force_ki": 30.5, "position_kp": 0.597, "position_ki": 15.55,
         "position_kd": 0.003405, "position_tf": 0.00059, "joint_damping": 0.021,
         "frame_filter": 0.0336, "compensation_filter": 0.0143}
"""Where the search for :data:`ROBUST` starts."""

ROBUST = {p.name: p.default for p in controller_parameters() if p.name in NOMINAL}
"""The robust design, the controller's defaults (:func:`coordinate_search`, rounded)."""

SEARCH_SPACE = {"joint_damping": (0.002, 0.2), "position_tf": (0.0002, 0.01),
                "position_kd": (1e-4, 0.05), "position_kp": (0.05, 5.0),
                "position_ki": (0.5, 50.0), "force_kp": (0.005, 1.0),
                "force_ki": (3.0, 200.0), "frame_filter": (0.002, 0.05),
                "compensation_filter": (0.002, 0.05)}
"""Bounds of each searched controller parameter, in its unit."""


@dataclass(frozen=True)
class Acceptance:
    """One run against the envelope's acceptance.

    Attributes
    ----------
    rms, ringing : float
        ``normal_force_rms_error_N`` and ``normal_force_ringing_N`` over f_d (inf when the
        run has none).
    rms_limit : float
        The RMS limit of the run's compensation setting.
    failure : str
        Why the run stopped, or ``""``.
    """

    rms: float
    ringing: float
    rms_limit: float
    failure: str

    @property
    def ok(self) -> bool:
        """True when the run completed within both limits."""
        return not self.failure and self.rms <= self.rms_limit and self.ringing <= RINGING_LIMIT

    @property
    def excess(self) -> float:
        """How far past the limits (0 when within), capped at 5 per limit, 2 for a failure."""
        return (min(5.0, max(0.0, self.rms / self.rms_limit - 1))
                + min(5.0, max(0.0, self.ringing / RINGING_LIMIT - 1)) + 2.0 * bool(self.failure))


def acceptance(point: dict, gains: dict | None = None, progress: bool = False) -> Acceptance:
    """Run the envelope's base scenario at one point with the controller's gains and judge it.

    Parameters
    ----------
    point : dict
        The envelope point, ``--set`` overrides of
        :data:`~itsense_cosim.design.envelope.BASE_SCENARIO` (SI units).
    gains : dict, optional
        Controller gains by their ``[control]`` key names (the controller's units); the
        scenario's if None.
    progress : bool
        Show a progress bar while simulating.

    Returns
    -------
    Acceptance
        The run's errors against the limits.
    """
    overrides = {**point, **{f"control.{k}": v for k, v in (gains or {}).items()}}
    try:
        summary, failure = simulate(BASE_SCENARIO, progress=progress, **overrides).summary, ""
    except SimulationError as exc:
        summary = exc.partial.summary if exc.partial is not None else {}
        failure = exc.reason
    fd = float(point.get("control.normal_force", 1.0))

    def ratio(key):
        value = summary.get(key)
        return value / fd if value is not None and math.isfinite(value) else math.inf

    limit = (RMS_LIMIT_COMPENSATED if point.get("control.friction_compensation")
             else RMS_LIMIT_UNCOMPENSATED)
    return Acceptance(ratio("normal_force_rms_error_N"), ratio("normal_force_ringing_N"),
                      limit, failure)


def envelope_score(gains: dict, points: list) -> tuple[int, float]:
    """``(failing points, total excess)`` of ``gains`` over ``points``: lower is better."""
    judged = [acceptance(point, gains) for point in points]
    return sum(not a.ok for a in judged), float(sum(a.excess for a in judged))


def coordinate_search(start: dict, points: list, space: dict = SEARCH_SPACE,
                      sweeps: int = 3, step: float = 2.0, log=None) -> dict:
    """The gains a coordinate search of :func:`envelope_score` reaches from ``start``.

    A local search: each pass moves each parameter one step at most (the first factor that
    improves the score), so ``sweeps`` passes reach at most ``step^2`` from the start.

    Parameters
    ----------
    start : dict
        Controller parameter -> value; every key of ``space`` must be in it.
    points : list of dict
        Envelope points (:func:`~itsense_cosim.design.envelope.envelope_points`).
    space : dict
        Parameter -> (low, high) bounds.
    sweeps, step : int, float
        Passes over the parameters; the factor tried first, its square root each pass.
    log : callable, optional
        Called with a line for each improvement.
    """
    best, score = dict(start), envelope_score(start, points)
    for _ in range(sweeps):
        for name, (low, high) in space.items():
            for factor in (step, 1.0 / step):
                trial = {**best, name: float(np.clip(best[name] * factor, low, high))}
                if trial[name] == best[name]:
                    continue
                trial_score = envelope_score(trial, points)
                if trial_score < score:
                    best, score = trial, trial_score
                    if log is not None:
                        log(f"{score[0]} failing, excess {score[1]:.3f}: {name} = "
                            f"{trial[name]:.4g}")
                    break
        step = math.sqrt(step)
    return best


def main(argv=None) -> int:
    """Rerun the search that gave :data:`ROBUST` and print its result."""
    parser = argparse.ArgumentParser(prog="python -m itsense_cosim.design.robust",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=32, help="envelope points (default 32)")
    parser.add_argument("--seed", type=int, default=3, help="their seed (default 3)")
    args = parser.parse_args(argv)
    gains = coordinate_search(START, envelope_points(args.points, args.seed), log=print)
    print({k: float(f"{v:.3g}") for k, v in gains.items()})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
