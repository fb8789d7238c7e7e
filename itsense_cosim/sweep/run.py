"""Running a sweep: plan and validate every point, skip the finished ones, store the rest."""

import math
import time
from pathlib import Path

import pandas as pd

from .._checks import positive
from ..scenarios.progress import progress_display
from .executors import execute
from .plot import save_sweep_map, save_sweep_plot
from .spec import SweepSpec, load_sweep, sweep_from_dict
from .store import ResultStore

__all__ = ["run_sweep", "FLUSH_SECONDS"]

FLUSH_SECONDS = 5.0
"""Finished rows are written as one part file at most this often (s), the first at once: a
crash loses at most this much finished work, which a resume runs again."""


def run_sweep(sweep, out_dir, executor: str = "local", scheduler: str | None = None,
              progress=None, max_workers: int | None = None,
              flush_seconds: float = FLUSH_SECONDS) -> pd.DataFrame:
    """Run every point of a sweep not already finished in ``out_dir``.

    Parameters
    ----------
    sweep : str, Path, dict or SweepSpec
        A sweep file, its tables as a dict (relative scenario paths are then resolved
        against the working directory), or a parsed sweep.
    out_dir : str or Path
        Output folder: ``points/`` (part files, written as points finish),
        ``results.parquet`` and ``results.csv`` (the consolidated table, written at the end),
        and ``plot.png`` / ``map.png`` when the sweep has a ``[plot]`` / ``[map]`` table.
        Running again with the same folder resumes: points already ``ok`` or ``failed``
        there are not run again.
    executor : {"local", "dask", "serial"}
        Local worker processes, a ``dask.distributed`` cluster, or this process.
    scheduler : str, optional
        Address of a running Dask scheduler; without it ``dask`` starts a ``LocalCluster``.
    progress : bool or callable, optional
        Show a progress bar (True) or nothing (False), or call ``progress(row, done,
        total)`` after each finished point instead; by default a bar when standard error is
        a terminal, else a line every few seconds
        (:class:`~itsense_cosim.scenarios.progress.ProgressLines`).
    max_workers : int, optional
        Worker processes (default: the number of cores).
    flush_seconds : float
        Finished rows are written at most this often (s); 0 writes every point at once.

    Returns
    -------
    pandas.DataFrame
        One row per finished point in design order: ``id``, ``index``, ``status``,
        ``reason``, ``stopped_at_s``, the varied keys (SI), ``overrides`` and the summary
        metrics of :func:`itsense_cosim.scenarios.runner.simulate`. Its ``attrs`` count the
        points taken from ``out_dir`` as an earlier run left them (``resumed``) and the
        finished rows there of points outside this sweep (``set_aside``: another design,
        scenario file or version of itsense-cosim), which stay in the part files.

    Raises
    ------
    ScenarioError
        The sweep file or a point's overrides are invalid (raised before anything runs).

    Notes
    -----
    The ``local`` and ``dask`` workers are fresh interpreters that import the main module,
    so a script calling this must do so under ``if __name__ == "__main__":`` (otherwise
    every point is recorded as an ``error``). Workers of a remote Dask cluster need
    itsense-cosim installed; the scenario travels with each task, so they need no files.
    """
    flush_seconds = positive("flush_seconds", flush_seconds, allow_zero=True)
    spec = _spec(sweep)
    plan = spec.plan()
    store = ResultStore(out_dir)
    finished = store.finished_ids()
    pending = [point for point in plan.points if point.id not in finished]
    planned = {point.id for point in plan.points}
    report, close = _reporter(progress, Path(spec.source).stem, len(plan.points),
                              len(plan.points) - len(pending))
    buffer = []
    try:
        if pending:
            with execute(plan.scenario, pending, executor, scheduler, max_workers) as results:
                _store_as_finished(results, store, buffer, flush_seconds, report)
    finally:
        # Also on an interruption: whatever finished is kept for the resume.
        store.append(buffer)
        close()
    frame = store.consolidate([point.id for point in plan.points])
    frame.attrs["resumed"] = len(plan.points) - len(pending)
    frame.attrs["set_aside"] = len(finished - planned)
    if spec.plot:
        save_sweep_plot(frame, spec.plot, Path(out_dir) / "plot.png")
    if spec.map:
        save_sweep_map(frame, spec.map, Path(out_dir) / "map.png")
    return frame


def _store_as_finished(results, store: ResultStore, buffer: list, flush_seconds: float,
                       report) -> None:
    """Collect the rows of ``results`` in ``buffer`` and ``report`` each; write ``buffer`` to
    ``store`` at most every ``flush_seconds``, the first rows at once (the table then shows
    that the sweep has started)."""
    last_flush = -math.inf
    for _point, row in results:
        buffer.append(row)
        if time.monotonic() - last_flush >= flush_seconds:
            store.append(buffer)
            buffer.clear()
            last_flush = time.monotonic()
        report(row)


def _reporter(progress, name: str, total: int, done: int):
    """``(report, close)``: ``report(row)`` after each finished point tells ``progress`` (a
    callable, or a display of :func:`~itsense_cosim.scenarios.progress.progress_display`)."""
    count = {"done": done, "failed": 0}
    bar = None if callable(progress) else progress_display(
        progress, lines={"total": total, "desc": name, "unit": "points", "initial": done},
        bar={"total": total, "initial": done, "unit": "point", "desc": name})

    def report(row):
        count["done"] += 1
        count["failed"] += row["status"] != "ok"
        if callable(progress):
            progress(row, count["done"], total)
        elif bar is not None:
            bar.set_postfix(failed=count["failed"], refresh=False)
            bar.update(1)

    return report, (bar.close if bar is not None else lambda: None)


def _spec(sweep) -> SweepSpec:
    if isinstance(sweep, SweepSpec):
        return sweep
    if isinstance(sweep, dict):
        return sweep_from_dict(sweep, base_dir=Path.cwd())
    return load_sweep(sweep)
