"""Where sweep points run: this process, local worker processes, or a Dask cluster.

Each executor takes the base scenario and the points, and yields ``(point, row)`` pairs as
points finish, in whatever order they finish. The task, :func:`run_points`, runs a batch of
up to :data:`~itsense_cosim.compiled.lanes.LANES` points, those of one loop structure together
in the SIMD lanes of one compiled call (:func:`~itsense_cosim.scenarios.runner.run_lanes`),
and turns every outcome into a row, so one bad point never stops a sweep; an
executor-level failure (a worker process that died) becomes an ``error`` row for each point
of its batch.

A row is what :func:`~itsense_cosim.scenarios.runner.simulate` reports for its point, up to
the lanes' transcendental functions (:mod:`~itsense_cosim.compiled.lanes`): equal to round-off
on an ideal sensor, statistically equal with a quantising one. It does not depend on which
points share its batch, so a resumed sweep gives the rows an uninterrupted one gives.

Worker processes are started with ``forkserver`` (``spawn`` where it is missing) rather
than ``fork``: forking a process that has loaded CasADi and its compiled libraries is not
safe, while a fresh interpreter costs each worker its start-up, once.
"""

import json
import math
import multiprocessing
import os
import socket
import threading
import time
import warnings
from concurrent.futures import ProcessPoolExecutor, as_completed
from contextlib import contextmanager
from datetime import UTC, datetime

from ..compiled.lanes import LANES
from ..errors import ITSenseError, ParameterError, SimulationError
from ..scenarios.loop import build_loop
from ..scenarios.runner import run_lanes
from ..scenarios.scenario import ScenarioNote
from ..scenarios.simulation import simulate

__all__ = ["run_points", "error_row", "batches", "EXECUTORS", "execute"]

EXECUTORS = ("local", "dask", "serial")

# Summary entries that the row already holds under its own columns.
_NOT_METRICS = ("completed", "failure", "scenario")

# CasADi's symbolic layer is not thread-safe (reference counts, the compile cache), and a Dask
# worker on a cluster runs as many tasks at once as it has threads: a process simulates one
# batch at a time; parallelism comes from processes.
_ONE_BATCH_AT_A_TIME = threading.Lock()


def batches(points, workers: int) -> list:
    """Split ``points`` into consecutive batches of at most :data:`LANES` points.

    There is at least one batch per worker while there are points enough, so that a short
    sweep still fills every worker.

    Parameters
    ----------
    points : sequence of Point
        The points, in order.
    workers : int
        Number of workers that will run the batches (values below 1 count as 1).

    Returns
    -------
    list of sequence of Point
        The batches, in the points' order, all of one size but the last.
    """
    size = max(1, min(LANES, math.ceil(len(points) / max(workers, 1))))
    return [points[i:i + size] for i in range(0, len(points), size)]


def run_points(scenario, points) -> list:
    """Simulate a batch of points and return their rows, in order.

    It never raises for a point: a failed simulation, a refused value or an unexpected
    exception becomes that point's row.

    Parameters
    ----------
    scenario : Scenario
        The base scenario.
    points : sequence of Point
        Their overrides are applied to ``scenario``.

    Returns
    -------
    list of dict
        Per point: ``id``, ``index``, ``status`` (see
        :data:`~itsense_cosim.sweep.store.STATUSES`), ``reason``, ``stopped_at_s``
        (simulated time of a failed simulation, else NaN), ``elapsed_s`` (its share of the
        batch's wall time, model builds included), ``worker``, ``finished_at``, the varied
        values, ``overrides`` (JSON) and the summary metrics.
    """
    with _ONE_BATCH_AT_A_TIME:
        started = time.perf_counter()
        outcomes = _simulated(scenario, points)
        share = (time.perf_counter() - started) / max(len(points), 1)
        return [_row(point, *outcome, share) for point, outcome in zip(points, outcomes,
                                                                        strict=True)]


def _simulated(scenario, points) -> list:
    """``(status, reason, stopped_at, summary)`` per point."""
    outcomes, groups = [None] * len(points), {}
    for k, point in enumerate(points):
        try:
            with warnings.catch_warnings():
                # The sweep's plan has said which points move their object.
                warnings.simplefilter("ignore", ScenarioNote)
                sc = scenario.with_overrides(point.overrides)
            if sc.values["simulation"]["plant"] == "fmu":
                outcomes[k] = _outcome_of(lambda sc=sc: simulate(sc, progress=False))
            else:
                loop = build_loop(sc)
                groups.setdefault(id(loop.block), []).append((k, loop))
        except Exception as exc:  # noqa: BLE001 - a sweep records any failure of a point
            outcomes[k] = _outcome_of(exc)
    for members in groups.values():
        try:
            results = run_lanes([loop for _, loop in members], progress=False)
        except Exception as exc:  # noqa: BLE001 - the batch's points fail together
            results = [exc] * len(members)
        for (k, _), result in zip(members, results, strict=True):
            outcomes[k] = _outcome_of(result)
    return outcomes


def _outcome_of(result):
    """A simulation's outcome from its result, its exception, or a callable giving either."""
    if callable(result):
        try:
            result = result()
        except Exception as exc:  # noqa: BLE001 - recorded in the row below
            result = exc
    if isinstance(result, SimulationError):
        summary = result.partial.summary if result.partial is not None else {}
        return "failed", result.reason, result.time, summary
    if isinstance(result, ITSenseError):
        # Raised on purpose about this point's values (a posture inside the object, say):
        # as deterministic as a failed simulation.
        return "failed", f"{type(result).__name__}: {result}", float("nan"), {}
    if isinstance(result, Exception):
        return "error", f"{type(result).__name__}: {result}", float("nan"), {}
    return "ok", "", float("nan"), result.summary


def error_row(point, reason: str) -> dict:
    """The ``error`` row of a ``point`` that could not be run at all (its worker was lost).

    ``reason`` (str) says why, in the row's ``reason`` column; its times are NaN and it
    holds no metrics.

    Returns
    -------
    dict
        The row, with the columns of :func:`run_points`'s rows but the metrics.
    """
    return _row(point, "error", reason, float("nan"), {}, float("nan"))


def _row(point, status, reason, stopped_at, summary, elapsed) -> dict:
    row = {"id": point.id, "index": point.index, "status": status, "reason": reason,
           "stopped_at_s": float(stopped_at), "elapsed_s": float(elapsed),
           "worker": f"{socket.gethostname()}:{os.getpid()}",
           "finished_at": datetime.now(UTC).isoformat(timespec="milliseconds")}
    row.update({key: list(v) if isinstance(v, tuple) else v for key, v in point.values.items()})
    row["overrides"] = json.dumps(point.overrides, sort_keys=True, default=str)
    for key, value in summary.items():
        if key in _NOT_METRICS:
            continue
        # One level of nesting (a metric per estimator method) becomes dotted columns.
        items = value.items() if isinstance(value, dict) else ((None, value),)
        for sub, v in items:
            if isinstance(v, (bool, int, float, str)):
                row[key if sub is None else f"{key}.{sub}"] = v
    return row


@contextmanager
def execute(scenario, points, executor="local", scheduler=None, max_workers=None):
    """Run ``points``; a context manager yielding an iterator of ``(point, row)``.

    Parameters
    ----------
    scenario : Scenario
        The base scenario.
    points : sequence of Point
        The points to run.
    executor : {"local", "dask", "serial"}
        ``local``: a pool of ``max_workers`` processes on this machine; ``dask``: a
        ``dask.distributed`` cluster (a ``LocalCluster`` of ``max_workers`` processes, or the
        scheduler at ``scheduler``); ``serial``: one after another in this process.
    scheduler : str, optional
        Address of a running Dask scheduler (``tcp://host:8786``); only with ``dask``.
    max_workers : int, optional
        Worker processes to start (default: the number of cores).

    Yields
    ------
    iterator of (Point, dict)
        Each point with its row (:func:`run_points`), as the points finish.

    Raises
    ------
    ParameterError
        If ``executor`` is unknown, ``scheduler`` is given without ``dask``, or
        ``max_workers`` is not an integer >= 1.

    Notes
    -----
    Leaving the context early (an interruption) cancels the batches not started yet
    (:func:`batches`); an exception there (KeyboardInterrupt, the CLI's SIGTERM) also ends
    the local worker processes at once, losing the batches they were running.
    """
    if executor not in EXECUTORS:
        raise ParameterError(f"executor: expected one of {', '.join(EXECUTORS)}, "
                             f"got {executor!r}")
    if scheduler is not None and executor != "dask":
        raise ParameterError(f"scheduler: only used with executor='dask', got {executor!r}")
    if max_workers is not None and (isinstance(max_workers, bool)
                                    or not isinstance(max_workers, int) or max_workers < 1):
        raise ParameterError(f"max_workers: expected an integer >= 1, got {max_workers!r}")
    workers = min(max_workers or os.cpu_count() or 1, max(len(points), 1))
    groups = batches(list(points), 1 if executor == "serial" else workers)
    if executor == "serial":
        yield ((point, row) for batch in groups
               for point, row in zip(batch, run_points(scenario, batch), strict=True))
    elif executor == "local":
        with _local(scenario, groups, workers) as results:
            yield results
    else:
        with _dask(scenario, groups, scheduler, workers) as results:
            yield results


@contextmanager
def _local(scenario, groups, workers):
    method = "forkserver" if "forkserver" in multiprocessing.get_all_start_methods() \
        else "spawn"
    with _one_thread_per_worker():
        pool = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context(method))
        futures = {pool.submit(run_points, scenario, batch): batch for batch in groups}
        try:
            yield (pair for future in as_completed(futures)
                   for pair in _outcome(future, futures[future]))
        except BaseException:
            # Interrupted (Ctrl-C, SIGTERM): the batches running are not waited for; Ctrl-C
            # reaches the workers too, a SIGTERM of this process does not.
            _end_workers(pool)
            raise
        finally:
            pool.shutdown(wait=True, cancel_futures=True)


def _end_workers(pool: ProcessPoolExecutor) -> None:
    """Terminate the pool's worker processes, losing their batches (a resume runs them again).

    ``shutdown`` then reaps them. ProcessPoolExecutor has no public way to stop a running
    task, hence its ``_processes``.
    """
    for process in list((getattr(pool, "_processes", None) or {}).values()):
        if process.is_alive():
            process.terminate()


_THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


@contextmanager
def _one_thread_per_worker():
    """Worker processes started meanwhile run their numerical libraries on one thread (unless
    the user set these variables): one process per core already fills the machine, and
    OpenBLAS threads on the estimators' small matrices made two workers 40 % slower each.
    Dask's nanny sets the same for its workers."""
    added = [name for name in _THREAD_VARIABLES if name not in os.environ]
    os.environ.update({name: "1" for name in added})
    try:
        yield
    finally:
        for name in added:
            os.environ.pop(name, None)


@contextmanager
def _dask(scenario, groups, scheduler, workers):
    try:
        from dask.distributed import Client, LocalCluster
        from dask.distributed import as_completed as dask_completed
    except ImportError as exc:
        raise ParameterError("executor='dask' needs dask.distributed: "
                             "pip install 'dask[distributed]'") from exc
    cluster = None
    if scheduler is None:
        # One single-threaded process per worker: CasADi Functions are not shared between
        # threads here, and the runs are CPU bound.
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                               dashboard_address=None)
        client = Client(cluster)
    else:
        client = Client(scheduler)
    try:
        futures = {client.submit(run_points, scenario, batch, pure=False,
                                 key=f"itsense-points-{batch[0].id}-{time.time_ns()}"): batch
                   for batch in groups}
        try:
            yield (pair for future in dask_completed(futures)
                   for pair in _outcome(future, futures[future]))
        finally:
            client.cancel(list(futures))
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def _outcome(future, batch):
    """``(point, row)`` of each point of a finished batch."""
    try:
        return list(zip(batch, future.result(), strict=True))
    except Exception as exc:  # noqa: BLE001 - a lost worker is recorded, the sweep goes on
        reason = f"worker lost: {type(exc).__name__}: {exc}"
        return [(point, error_row(point, reason)) for point in batch]
