"""A run's plots drawn by a forked process that imports matplotlib while the run goes on.

The four plots of ``itsense-cosim run`` took about as long as the run itself: 0.4 s to
import matplotlib, 0.6 s to draw and encode them, on one core. :class:`PlotProcess` forks
before the simulation; the child imports matplotlib and renders a small figure (loading the
fonts) while the parent simulates, then, handed the result, draws two plots while a
grandchild forked from it, matplotlib already imported, draws the other two: the import
overlaps the run and the drawing uses both cores.

A failure anywhere falls back a level: the child draws what its grandchild did not, and
:meth:`PlotProcess.collect` returns None when the child failed, for the caller to draw the
plots itself. Without ``os.fork`` (Windows) or a second CPU there is no process, ``send``
returns False and ``collect`` None.
"""

import json
import os
import pickle
import sys
import warnings
from pathlib import Path

from .results import PLOTS

__all__ = ["PlotProcess"]

# The child draws the first half, its grandchild the second: about 0.3 s each (the
# contacts plot takes the longest).
_HALVES = (("contacts", "normal_force"), ("slip_speed", "estimates"))


class PlotProcess:
    """A forked process, started now, that waits to draw a result's plots.

    Use it as a context manager around the run, so that the process ends if the run never
    hands it a result.
    """

    def __init__(self):
        self._pid = self._job = self._reply = None
        self._sent = False
        if not hasattr(os, "fork") or _usable_cpus() < 2:  # one core gains nothing
            return
        job_read, job_write = os.pipe()
        reply_read, reply_write = os.pipe()
        pid = _fork()
        if pid == 0:
            os.close(job_write)
            os.close(reply_read)
            _child(lambda: _serve(job_read, reply_write))
        os.close(job_read)
        os.close(reply_write)
        if pid is None:
            os.close(job_write)
            os.close(reply_read)
            return
        self._pid, self._job, self._reply = pid, job_write, reply_read

    def send(self, result, out_dir) -> bool:
        """Hand ``result`` to the process, which draws its plots in ``out_dir`` meanwhile.

        Parameters
        ----------
        result : SimulationResult
            The run whose plots to draw (sent to the process pickled).
        out_dir : path-like
            The run's folder.

        Returns
        -------
        bool
            Whether the process has it: False without a process, for a result that does not
            pickle or a process that died.
        """
        if self._job is None:
            return False
        job, self._job = os.fdopen(self._job, "wb"), None
        try:
            with job:
                pickle.dump((result, str(out_dir)), job, protocol=pickle.HIGHEST_PROTOCOL)
        except Exception:  # noqa: BLE001 (unpicklable result, dead child: the caller draws)
            return False
        self._sent = True
        return True

    def collect(self) -> dict | None:
        """Wait for the plots of the result handed over by :meth:`send`.

        Returns
        -------
        dict or None
            Plot name -> PNG path, as :meth:`SimulationResult.save_plots` returns it; None
            when the process did not draw them all (or had no result), for the caller to.
        """
        if not self._sent:
            self.close()
            return None
        reply, self._reply, self._sent = os.fdopen(self._reply, "rb"), None, False
        with reply:
            data = reply.read()
        if self._wait() != 0 or not data:
            return None
        return {name: Path(path) for name, path in json.loads(data).items()}

    def close(self) -> None:
        """End the process if it was never handed a result (idempotent)."""
        for fd in (self._job, self._reply):
            if fd is not None:
                os.close(fd)  # the child reads the end of the job: it leaves
        self._job = self._reply = None
        self._sent = False
        self._wait()

    def __enter__(self):
        """The process itself."""
        return self

    def __exit__(self, *exc):
        """End the process (:meth:`close`)."""
        self.close()

    def _wait(self) -> int | None:
        """Reap the process once; its exit code (None when there was none to reap)."""
        pid, self._pid = self._pid, None
        return None if pid is None else os.waitstatus_to_exitcode(os.waitpid(pid, 0)[1])


def _usable_cpus() -> int:
    """The CPUs this process may run on."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


def _fork() -> int | None:
    """``os.fork()``, None when it fails (out of processes or memory)."""
    # Unflushed output would be printed by both processes.
    sys.stdout.flush()
    sys.stderr.flush()
    with warnings.catch_warnings():
        # Python 3.12+ warns of forking with threads: the only other one is numpy's
        # OpenBLAS worker, idle, which OpenBLAS shuts down before a fork (pthread_atfork).
        warnings.simplefilter("ignore", DeprecationWarning)
        try:
            return os.fork()
        except OSError:
            return None


def _child(work) -> None:
    """Run ``work()`` in a forked process and leave: exit code 0 if it returned, else 1.

    ``os._exit``, so that the parent's atexit handlers and buffered files are not run or
    flushed a second time.
    """
    code = 1
    try:
        work()
        code = 0
    finally:
        os._exit(code)


def _serve(job_read: int, reply_write: int) -> None:
    """The child: import matplotlib, wait for the result, draw its plots, say which."""
    _warm_up()
    with os.fdopen(job_read, "rb") as job:
        data = job.read()
    if not data:  # closed without a result: nothing to draw
        return
    result, out = pickle.loads(data)
    written = _draw_halves(result, Path(out))
    with os.fdopen(reply_write, "w") as reply:
        json.dump({name: str(path) for name, path in written.items()}, reply)


def _warm_up() -> None:
    """Import matplotlib's figure and Agg canvas and render text once, loading the fonts."""
    from io import BytesIO

    from matplotlib.figure import Figure

    fig = Figure(figsize=(1, 1))
    ax = fig.add_subplot()
    ax.plot([0, 1], label="warm-up")
    ax.set_title("warm-up", fontsize=9)
    ax.legend(fontsize=8)
    fig.savefig(BytesIO(), dpi=20, format="png")


def _draw_halves(result, out: Path) -> dict:
    """Draw the first half of the plots here and the second in a forked grandchild, or
    here too when the grandchild fails."""
    read, write = os.pipe()
    pid = _fork()
    if pid == 0:
        os.close(read)
        _child(lambda: _send(write, result.save_plots(out, _HALVES[1])))
    os.close(write)
    written = result.save_plots(out, _HALVES[0])
    with os.fdopen(read, "rb") as reply:
        second = reply.read()
    if pid is not None and os.waitstatus_to_exitcode(os.waitpid(pid, 0)[1]) == 0 and second:
        written.update({name: Path(path) for name, path in json.loads(second).items()})
    else:
        written.update(result.save_plots(out, _HALVES[1]))
    return {name: written[name] for name in PLOTS if name in written}


def _send(fd: int, written: dict) -> None:
    with os.fdopen(fd, "w") as reply:
        json.dump({name: str(path) for name, path in written.items()}, reply)
