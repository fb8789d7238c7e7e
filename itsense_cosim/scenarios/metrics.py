"""Summary metrics of a run, computed from its time series."""

from collections.abc import Mapping

import numpy as np

from .butterworth import filtfilt, highpass_sections, padding

__all__ = ["summarise", "press_failure", "STICK_SPEED_RATIO", "SETTLE_AFTER_CONTACT",
           "RINGING_CUTOFF", "PRESS_TOLERANCE", "NO_CONTACT_AFTER"]

STICK_SPEED_RATIO = 0.1
"""The tip counts as sticking while its true slip speed is below this fraction of the
commanded tangential speed."""

SETTLE_AFTER_CONTACT = 0.5
"""The force error is measured from this long (s) after the first valid IT contact to the
end of the run: the impact of the approach and the first press are over by then."""

RINGING_CUTOFF = 40.0
"""Force error content above this frequency (Hz) counts as ringing: the exploration's own
force changes (posture, stick-slip breakaways at the commanded speed) lie below it, the
finger's elastic and contact modes above."""

PRESS_TOLERANCE = 0.2
"""A run presses when its true normal force comes within this fraction of f_d once in
contact; one that never does has failed (:func:`press_failure`)."""

NO_CONTACT_AFTER = 1.0
"""A run with no contact after this long (s) has failed: its approach started further than
``approach_speed`` times this from the object (5 mm by default), which is misplaced."""


def summarise(ts: Mapping, normal_force: float,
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
        ``normal_force_rms_error_N``, ``normal_force_max_error_N`` and
        ``normal_force_ringing_N`` (N), the RMS, largest and above-``RINGING_CUTOFF`` RMS of
        the true normal force's error against f_d from ``SETTLE_AFTER_CONTACT`` after the
        first valid IT contact (``contact_valid``) to the end; ``stick_fraction``
        (fraction of exploration time with the true slip speed below
        ``STICK_SPEED_RATIO`` times the commanded speed), ``slip_speed_cv`` (standard
        deviation over mean of the true slip speed during exploration), ``sim_time_s``,
        ``wall_time_s``, ``real_time_factor``, ``exploration_time_s``; the force metrics
        are NaN (``null`` in JSON) without a valid contact, the slip metrics when the run
        never reached exploration.
    """
    time = np.asarray(ts["time"])
    exploring = np.asarray(ts["phase"]) == 2
    sim_time = float(time[-1]) if len(time) else 0.0
    period = _median(np.diff(time)) if len(time) > 1 else 0.0
    summary = {
        "sim_time_s": sim_time,
        "wall_time_s": float(wall_time),
        "real_time_factor": sim_time / wall_time if wall_time > 0 else float("inf"),
        "exploration_time_s": float(exploring.sum() * period),
    }
    nan = float("nan")
    threshold = nan if tangential_speed is None else STICK_SPEED_RATIO * tangential_speed
    summary["stick_speed_threshold_m_per_s"] = threshold
    summary.update(_force_errors(ts, time, normal_force, period))
    if exploring.any():
        speed = np.asarray(ts["true_slip_speed"])[exploring]
        mean = float(np.mean(speed))
        summary.update(
            stick_fraction=nan if tangential_speed is None else float(np.mean(speed < threshold)),
            slip_speed_mean_m_per_s=mean,
            slip_speed_cv=float(np.std(speed) / mean) if mean > 0 else nan,
        )
    else:
        summary.update(stick_fraction=nan, slip_speed_mean_m_per_s=nan, slip_speed_cv=nan)
    return summary


def _median(values: np.ndarray) -> float:
    """``np.median(values)`` to the bit, without the slow import of numpy.ma that its NaN
    check makes on first use."""
    ordered = np.sort(values)
    half = len(ordered) // 2
    return float(ordered[half] if len(ordered) % 2 else (ordered[half - 1] + ordered[half]) / 2)


def _force_errors(ts, time, normal_force: float, period: float) -> dict:
    """The force error metrics over the window from :data:`SETTLE_AFTER_CONTACT` after the
    first valid IT contact to the end (NaN when the window is empty)."""
    valid = np.asarray(ts["contact_valid"]) > 0
    nan = float("nan")
    out = dict(normal_force_rms_error_N=nan, normal_force_max_error_N=nan,
               normal_force_ringing_N=nan)
    if not valid.any():
        return out
    window = time >= time[int(np.argmax(valid))] + SETTLE_AFTER_CONTACT - period / 2
    err = np.asarray(ts["true_normal_force"])[window] - normal_force
    if err.size == 0:
        return out
    out.update(normal_force_rms_error_N=float(np.sqrt(np.mean(err**2))),
               normal_force_max_error_N=float(np.max(np.abs(err))))
    # A 4th-order Butterworth high-pass run forward and back: no phase lag to shift the
    # ringing against the window, and a gain of 1 / (1 + (cutoff / f)^8), -6 dB at the
    # cutoff.
    if RINGING_CUTOFF < 0.5 / period:
        sections = highpass_sections(4, RINGING_CUTOFF, 1.0 / period)
        if err.size > padding(sections):
            out["normal_force_ringing_N"] = float(np.sqrt(np.mean(filtfilt(sections, err)
                                                                  ** 2)))
    return out


def press_failure(ts, normal_force: float, torque_limit: float, n_joints: int) -> str:
    """Why a run never pressed, or ``""`` when it did.

    A run presses when its true normal force comes within :data:`PRESS_TOLERANCE` of the
    desired normal force at some time in contact (pressing or exploring). A run is too short
    to judge when it ended within :data:`SETTLE_AFTER_CONTACT` of its first contact, or
    without contact before :data:`NO_CONTACT_AFTER`. The reason names what stopped it:
    commanded torques at the torque limit on some joints, no contact at all, or a press
    phase that never ended.

    Parameters
    ----------
    ts : DataFrame or mapping
        The run's time series (``time`` (s), ``phase``, ``true_normal_force`` (N) and the
        commanded torques ``tau_1`` ... (N m)), or its columns by name as arrays.
    normal_force : float
        Desired normal force f_d (N).
    torque_limit : float
        The controller's joint torque limit (N m).
    n_joints : int
        Number of the finger's joints, whose torques ``tau_<i>`` are checked.

    Returns
    -------
    str
        The reason, naming the scenario keys to change, or ``""`` when the run pressed or is
        too short to judge.
    """
    time = np.asarray(ts["time"])
    phase = np.asarray(ts["phase"])
    force = np.asarray(ts["true_normal_force"])
    exploring, pressing = phase >= 2, phase >= 1
    # Within the tolerance while still pressing counts too: the run ended before the press
    # phase's dwell did, a short run rather than a failed one.
    if np.any(np.abs(force[pressing] - normal_force) <= PRESS_TOLERANCE * normal_force):
        return ""
    in_contact = time[-1] - time[int(np.argmax(pressing))] if pressing.any() else 0.0
    if not exploring.any() and (in_contact < SETTLE_AFTER_CONTACT if pressing.any()
                                else time[-1] < NO_CONTACT_AFTER):
        return ""  # too short to tell
    tau = np.abs(np.column_stack([np.asarray(ts[f"tau_{i}"]) for i in range(1, n_joints + 1)]))
    saturated = [i + 1 for i in range(n_joints)
                 if pressing.any() and np.mean(tau[pressing, i] >= 0.999 * torque_limit) > 0.5]
    where = ("during exploration" if exploring.any() else
             "while pressing (exploration never began)" if pressing.any() else
             "(the approach never touched the object)")
    reason = (f"the true normal force never came within {PRESS_TOLERANCE:.0%} of "
              f"control.normal_force = {normal_force:g} N {where}; largest "
              f"{float(force.max(initial=0.0)):.3g} N")
    if saturated:
        joints = ", ".join(str(j) for j in saturated)
        reason += (f"; joint {joints} torque at control.torque_limit = {torque_limit:g} N m "
                   "for most of the press: lower control.normal_force or raise "
                   "control.torque_limit")
    return reason
