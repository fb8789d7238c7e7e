"""What a run records and returns: its result, its progress display, and why it failed.

The SimulationResult is made from the recorded columns. The module is shared by the native
runs (:mod:`~itsense_cosim.scenarios.runner`) and the co-simulated one
(:mod:`~itsense_cosim.scenarios.cosim_run`), so that both give the same columns, summary and
failures.
"""

import numpy as np

from .loop import Loop
from .metrics import press_failure, summarise
from .progress import progress_display
from .reconstruction import Reconstruction
from .results import SimulationResult

__all__ = ["MAX_PENETRATION", "progress_bar", "penetration_failure", "make_result",
           "result_from_frame"]

MAX_PENETRATION = 2e-3
"""A penetration beyond this (m) means the tip went through the object: the run stops."""


def progress_bar(loop: Loop, n_periods: int, progress: bool | None):
    """What shows the progress of a loop's run over its control periods.

    Parameters
    ----------
    loop : Loop
        The loop to run: its scenario's name labels the display, its period (s) scales it
        to simulated time.
    n_periods : int
        Number of control periods the run takes.
    progress : bool or None
        None for a tqdm bar when standard error is a terminal, else a line every few seconds
        (:class:`~itsense_cosim.scenarios.progress.ProgressLines`); True for a bar; False
        for nothing.

    Returns
    -------
    tqdm.tqdm or ProgressLines or None
        The display, to be updated by periods done; None with ``progress`` False.
    """
    name = loop.scenario.name
    return progress_display(
        progress, lines={"total": n_periods, "desc": name, "unit": "s simulated",
                         "unit_scale": loop.period},
        bar={"total": n_periods, "unit": "ms", "unit_scale": loop.period * 1e3, "desc": name,
             "leave": False})


def penetration_failure(depth: float) -> str:
    """Why a run stops at a penetration of ``depth`` (m) beyond :data:`MAX_PENETRATION`."""
    return (f"the fingertip penetrated the object by {depth * 1e3:.3g} mm "
            f"(limit {MAX_PENETRATION * 1e3:g} mm): the contact model is no longer valid; "
            "stiffen the contact (plant.contact_stiffness) or lower control.normal_force or "
            "control.approach_speed")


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

    Returns
    -------
    SimulationResult
        The run's time series, units, summary and estimates.
    """
    frame = np.empty((len(loop.columns) + 2, len(data)))
    frame[1:-1] = data.T
    return result_from_frame(loop, frame, wall, tracker, failure, **extra)


def result_from_frame(loop: Loop, frame: np.ndarray, wall: float, tracker: Reconstruction,
                      failure: str, **extra) -> SimulationResult:
    """The SimulationResult of a run recorded column by column (:func:`make_result`'s core).

    This fills ``frame``'s row 0 with the time (s) and row -1 with the true slip speed
    (m/s); the result holds its rows as its columns, without a copy. The summary gets the
    run's metrics (:func:`~itsense_cosim.scenarios.metrics.summarise`) and the estimators'
    (:meth:`~itsense_cosim.scenarios.reconstruction.Reconstruction.summary`); a completed run
    that never pressed fails (:func:`~itsense_cosim.scenarios.metrics.press_failure`).

    Parameters
    ----------
    loop : Loop
        The loop that was run.
    frame : numpy.ndarray, shape (len(loop.columns) + 2, periods)
        The recorded columns in rows 1 to -2, one per entry of ``loop.columns``; rows 0 and
        -1 are overwritten.
    wall : float
        Wall-clock time of the run (s).
    tracker : Reconstruction
        The estimators, already fed with the run's contacts.
    failure : str
        Empty for a completed run, else when and why it stopped.
    **extra
        Further summary entries (e.g. how the plant was run).

    Returns
    -------
    SimulationResult
        The run's time series, units, summary and estimates.
    """
    sc = loop.scenario
    names = [c[0] for c in loop.columns]
    frame[0] = np.arange(frame.shape[1]) * loop.period
    slip = frame[[1 + names.index(f"true_slip_velocity_{a}") for a in "xyz"]]
    np.sqrt(slip[0] ** 2 + slip[1] ** 2 + slip[2] ** 2, out=frame[-1])
    names = ["time", *names, "true_slip_speed"]
    columns = dict(zip(names, frame, strict=True))
    units = {"time": "s", "true_slip_speed": "m/s", **{c[0]: c[2] for c in loop.columns}}
    rolling = sc.get("control.motion") == "roll"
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
    return SimulationResult(columns, units, summary, sc, estimates=tracker.history_columns,
                            failure=failure, estimated_form=tracker.estimated_form())
