"""Progress of long runs and sweeps: a tqdm bar on a terminal, else a line every few seconds.

A log (a file, ``nohup``, CI) gets no bar, whose carriage returns would fill it, but one
line per :data:`PROGRESS_SECONDS` (how far, how long so far, about how long to go), so that
a long job shows it is alive; a job shorter than that prints nothing.
"""

import sys
import time

__all__ = ["PROGRESS_SECONDS", "ProgressLines", "progress_display"]

PROGRESS_SECONDS = 5.0
"""Seconds between two progress lines on a standard error that is not a terminal."""


class ProgressLines:
    """For a log, tqdm's ``update``, ``set_postfix`` and ``close``: a line every few seconds.

    Runs and sweeps use this part of tqdm's interface; a line is written at most every
    ``every`` seconds, when a step is counted.

    Parameters
    ----------
    total : int
        Steps to do (control periods, points).
    desc : str
        What progresses (the scenario or sweep name), first on the line.
    unit : str
        What a step counts once scaled, e.g. ``"s simulated"`` or ``"points"``.
    unit_scale : float
        One step in ``unit`` (the control period, s, for a run; 1 for a sweep).
    initial : int
        Steps already done (a resumed sweep's finished points); not counted in the rate.
    every : float, optional
        Seconds between lines (default :data:`PROGRESS_SECONDS`).
    file : file object, optional
        Where lines go (default: standard error at the time of writing).
    clock : callable
        Seconds, monotonic (for tests).
    """

    def __init__(self, total: int, desc: str, unit: str, unit_scale: float = 1.0,
                 initial: int = 0, every: float | None = None, file=None,
                 clock=time.monotonic):
        self.total, self.desc, self.unit, self.scale = total, desc, unit, unit_scale
        self.n = self._initial = initial
        self.every = PROGRESS_SECONDS if every is None else every
        self.file, self.clock = file, clock
        self.postfix = {}
        self._start = self._last = clock()

    def update(self, n: int = 1) -> None:
        """Count ``n`` more steps done; write a line when ``every`` seconds have passed."""
        self.n += n
        now = self.clock()
        if now - self._last >= self.every:
            self._last = now
            print(self.line(now), file=self.file or sys.stderr, flush=True)

    def set_postfix(self, refresh: bool = False, **values) -> None:
        """Show ``values`` after the count, e.g. ``failed=2``, from the next line on.

        ``refresh``, tqdm's, is accepted and unused: lines are written only by :meth:`update`.
        """
        self.postfix.update(values)

    def close(self) -> None:
        """Nothing to clear: the lines stay in the log."""

    def line(self, now: float) -> str:
        """The progress line at time ``now`` (s, of :attr:`clock`).

        ``desc: done of total unit (percent; postfix), elapsed, about remaining left``.
        """
        elapsed = now - self._start
        done = self.n - self._initial
        share = f"{100 * self.n / self.total:.0f} %" if self.total else "-"
        extra = "".join(f"; {value} {key}" for key, value in self.postfix.items())
        left = ""
        if 0 < done and self.n < self.total:
            left = f", about {_duration(elapsed / done * (self.total - self.n))} left"
        return (f"{self.desc}: {self.n * self.scale:.4g} of {self.total * self.scale:.4g} "
                f"{self.unit} ({share}{extra}), {_duration(elapsed)} elapsed{left}")


def _duration(seconds: float) -> str:
    """``42 s``, ``3 min 20 s`` or ``2 h 05 min``."""
    seconds = round(seconds)
    if seconds < 60:
        return f"{seconds} s"
    if seconds < 3600:
        return f"{seconds // 60} min {seconds % 60:02d} s"
    return f"{seconds // 3600} h {seconds % 3600 // 60:02d} min"


def progress_display(progress, lines: dict, bar: dict):
    """What shows a job's progress: a tqdm bar, :class:`ProgressLines` or nothing (None).

    Parameters
    ----------
    progress : bool or None
        True for a bar; None for a bar if standard error is a terminal, else lines; False
        for nothing.
    lines : dict
        Keyword arguments of :class:`ProgressLines`.
    bar : dict
        Keyword arguments of ``tqdm.tqdm``.
    """
    if progress is False:
        return None
    if progress is None and not sys.stderr.isatty():
        return ProgressLines(**lines)
    from tqdm import tqdm

    return tqdm(**bar)
