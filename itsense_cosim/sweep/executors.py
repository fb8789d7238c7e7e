"""Where sweep points run: this process, local worker processes, or a Dask cluster.

Each executor takes the base scenario and the points, and yields ``(point, row)`` pairs as
points finish, in whatever order they finish. The task, :func:`run_point`, turns every
outcome into a row, so one bad point never stops a sweep; an executor-level failure (a
worker process that died) becomes an ``error`` row too.

Worker processes are started with ``forkserver`` (``spawn`` where it is missing) rather
than ``fork``: forking a process that has loaded CasADi and its compiled libraries is not
safe, while a fresh interpreter per worker costs about a second once.
"""

import json
import multiprocessing
import os
import socket
import threading
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from contextlib import contextmanager
from datetime import UTC, datetime

from ..errors import ITSenseError, ParameterError, SimulationError
from ..scenarios.runner import simulate

__all__ = ["run_point", "error_row", "EXECUTORS", "execute"]

EXECUTORS = ("local", "dask", "serial")

# Summary entries that the row already holds under its own columns.
_NOT_METRICS = ("completed", "failure", "scenario")

# CasADi's symbolic layer is not thread-safe (reference counts, the compile cache), and a Dask
# worker on a cluster runs as many tasks at once as it has threads: a process simulates one
# point at a time; parallelism comes from processes.
_ONE_POINT_AT_A_TIME = threading.Lock()


def run_point(scenario, point) -> dict:
    """Simulate one point and return its row; never raises for a failed simulation.

    Parameters
    ----------
    scenario : Scenario
        The base scenario.
    point : Point
        Its overrides are applied to ``scenario``.

    Returns
    -------
    dict
        ``id``, ``index``, ``status`` (see :data:`~itsense_cosim.sweep.store.STATUSES`),
        ``reason``, ``stopped_at_s`` (simulated time of a failed simulation, else NaN),
        ``elapsed_s`` (wall time of the point including the model build), ``worker``,
        ``finished_at``, the varied values, ``overrides`` (JSON) and the summary metrics.
    """
    with _ONE_POINT_AT_A_TIME:
        return _simulated_row(scenario, point)


def _simulated_row(scenario, point) -> dict:
    started = time.perf_counter()
    try:
        result = simulate(scenario.with_overrides(point.overrides), progress=False)
    except SimulationError as exc:
        summary = exc.partial.summary if exc.partial is not None else {}
        return _row(point, "failed", exc.reason, exc.time, summary, started)
    except ITSenseError as exc:
        # Raised on purpose about this point's values (a posture inside the object, say):
        # as deterministic as a failed simulation.
        return _row(point, "failed", f"{type(exc).__name__}: {exc}", float("nan"), {},
                    started)
    except Exception as exc:  # noqa: BLE001 - a sweep records any failure of a point, goes on
        return _row(point, "error", f"{type(exc).__name__}: {exc}", float("nan"), {}, started)
    return _row(point, "ok", "", float("nan"), result.summary, started)


def error_row(point, reason: str) -> dict:
    """The row of a point that could not be run at all (its worker was lost)."""
    return _row(point, "error", reason, float("nan"), {}, time.perf_counter())


def _row(point, status, reason, stopped_at, summary, started) -> dict:
    row = {"id": point.id, "index": point.index, "status": status, "reason": reason,
           "stopped_at_s": float(stopped_at), "elapsed_s": time.perf_counter() - started,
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

    Leaving the context early (an interruption) cancels the points not started yet.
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
    if executor == "serial":
        yield ((point, run_point(scenario, point)) for point in points)
    elif executor == "local":
        with _local(scenario, points, workers) as results:
            yield results
    else:
        with _dask(scenario, points, scheduler, workers) as results:
            yield results


@contextmanager
def _local(scenario, points, workers):
    method = "forkserver" if "forkserver" in multiprocessing.get_all_start_methods() \
        else "spawn"
    with _one_thread_per_worker():
        pool = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context(method))
        futures = {pool.submit(run_point, scenario, point): point for point in points}
        try:
            yield (_outcome(future, futures[future]) for future in as_completed(futures))
        finally:
            pool.shutdown(wait=True, cancel_futures=True)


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
def _dask(scenario, points, scheduler, workers):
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
        futures = {client.submit(run_point, scenario, point, pure=False,
                                 key=f"itsense-point-{point.id}-{time.time_ns()}"): point
                   for point in points}
        try:
            yield (_outcome(future, futures[future]) for future in dask_completed(futures))
        finally:
            client.cancel(list(futures))
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def _outcome(future, point):
    try:
        return point, future.result()
    except Exception as exc:  # noqa: BLE001 - a lost worker is recorded, the sweep goes on
        return point, error_row(point, f"worker lost: {type(exc).__name__}: {exc}")
