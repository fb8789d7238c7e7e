"""Summary metrics of a run, computed from its time series."""

from collections.abc import Mapping

import numpy as np
import pandas as pd

__all__ = ["summarise", "STICK_SPEED_RATIO"]

STICK_SPEED_RATIO = 0.1
"""The tip counts as sticking while its true slip speed is below this fraction of the
commanded tangential speed."""


def summarise(ts: pd.DataFrame | Mapping, normal_force: float,
              tangential_speed: float | None, wall_time: float) -> dict:
    """Scalar metrics of a run.

    Parameters
    ----------
    ts : DataFrame or mapping
        The run's time series (``time`` (s), ``phase``, ``true_normal_force`` (N),
        ``true_slip_speed`` (m/s) ...), or its columns by name as arrays.
    normal_force : float
        Desired normal force f_d (N).
    tangential_speed : float or None
        Commanded exploration speed (m/s); None for a rolling exploration, which commands no
        slip, so that the stick metrics are NaN.
    wall_time : float
        Wall-clock time the run took (s).

    Returns
    -------
    dict
        ``normal_force_rms_error_N`` and ``normal_force_max_error_N`` against f_d during
        exploration, ``stick_fraction`` (fraction of exploration time with the true slip speed
        below ``STICK_SPEED_RATIO`` times the commanded speed), ``slip_speed_cv`` (standard
        deviation over mean of the true slip speed during exploration), ``sim_time_s``,
        ``wall_time_s``, ``real_time_factor``, ``exploration_time_s``; the force and slip
        metrics are NaN (``null`` in JSON) when the run never reached exploration.
    """
    time = np.asarray(ts["time"])
    exploring = np.asarray(ts["phase"]) >= 2
    sim_time = float(time[-1]) if len(time) else 0.0
    period = float(np.median(np.diff(time))) if len(time) > 1 else 0.0
    summary = {
        "sim_time_s": sim_time,
        "wall_time_s": float(wall_time),
        "real_time_factor": sim_time / wall_time if wall_time > 0 else float("inf"),
        "exploration_time_s": float(exploring.sum() * period),
    }
    nan = float("nan")
    threshold = nan if tangential_speed is None else STICK_SPEED_RATIO * tangential_speed
    summary["stick_speed_threshold_m_per_s"] = threshold
    if exploring.any():
        err = np.asarray(ts["true_normal_force"])[exploring] - normal_force
        speed = np.asarray(ts["true_slip_speed"])[exploring]
        mean = float(np.mean(speed))
        summary.update(
            normal_force_rms_error_N=float(np.sqrt(np.mean(err**2))),
            normal_force_max_error_N=float(np.max(np.abs(err))),
            stick_fraction=nan if tangential_speed is None else float(np.mean(speed < threshold)),
            slip_speed_mean_m_per_s=mean,
            slip_speed_cv=float(np.std(speed) / mean) if mean > 0 else nan,
        )
    else:
        summary.update(normal_force_rms_error_N=nan, normal_force_max_error_N=nan,
                       stick_fraction=nan, slip_speed_mean_m_per_s=nan, slip_speed_cv=nan)
    return summary
