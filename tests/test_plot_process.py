"""Plots drawn by the forked PlotProcess: the same files as drawn in process, and every
failure of the child or its grandchild made up by the level above.

The reference is :meth:`SimulationResult.save_plots` in this process: matplotlib's output
is deterministic, so the forked processes' PNGs must be the same bytes.
"""

import copy
import os

import pytest

from itsense_cosim import simulate
from itsense_cosim.scenarios import plot_process
from itsense_cosim.scenarios.plot_process import PlotProcess
from itsense_cosim.scenarios.results import PLOTS

pytestmark = pytest.mark.skipif(not hasattr(os, "fork"), reason="PlotProcess needs fork")


@pytest.fixture(scope="module")
def run():
    return simulate("cylinder_38mm", duration=1.5, progress=False)


@pytest.fixture(scope="module")
def reference(run, tmp_path_factory):
    """``{plot name: PNG bytes}`` drawn in this process."""
    written = run.save_plots(tmp_path_factory.mktemp("reference"))
    assert list(written) == list(PLOTS)
    return {name: path.read_bytes() for name, path in written.items()}


def _drawn(written, out, reference):
    assert written == {name: out / f"{name}.png" for name in PLOTS}
    for name, path in written.items():
        assert path.read_bytes() == reference[name], name
    assert not list(out.glob(".*"))  # no temporary file left behind


def _draw(plotter, result, out):
    return plotter.collect() if plotter.send(result, out) else None


def test_the_process_draws_the_plots_drawn_here(run, reference, tmp_path):
    with PlotProcess() as plotter:
        _drawn(_draw(plotter, run, tmp_path), tmp_path, reference)
        # One result per process.
        assert not plotter.send(run, tmp_path) and plotter.collect() is None


def test_a_failed_grandchild_is_made_up_by_the_child(run, reference, tmp_path, monkeypatch):
    def fail(fd, written):
        raise RuntimeError("grandchild fails")

    monkeypatch.setattr(plot_process, "_send", fail)  # only the grandchild sends its plots
    with PlotProcess() as plotter:
        _drawn(_draw(plotter, run, tmp_path), tmp_path, reference)


def test_a_failed_fork_leaves_the_plots_to_the_level_above(run, reference, tmp_path,
                                                           monkeypatch):
    """No grandchild: the child draws every plot; no child: the caller is told."""
    forks = []
    real = os.fork

    def fork_once():
        if forks:
            raise BlockingIOError("Resource temporarily unavailable")
        forks.append(1)
        return real()

    monkeypatch.setattr(os, "fork", fork_once)
    with PlotProcess() as plotter:
        _drawn(_draw(plotter, run, tmp_path), tmp_path, reference)
    with PlotProcess() as plotter:
        assert plotter._pid is None and not plotter.send(run, tmp_path)


def test_a_failed_child_leaves_the_plots_to_the_caller(run, tmp_path, monkeypatch):
    def fail(result, out):
        raise RuntimeError("child fails")

    monkeypatch.setattr(plot_process, "_draw_halves", fail)
    with PlotProcess() as plotter:
        assert plotter.send(run, tmp_path) and plotter.collect() is None
    assert not list(tmp_path.iterdir())


def test_an_unpicklable_result_is_left_to_the_caller(run, tmp_path):
    bad = copy.copy(run)
    bad.callback = lambda: None  # a lambda does not pickle
    with PlotProcess() as plotter:
        assert not plotter.send(bad, tmp_path) and plotter.collect() is None
    assert not list(tmp_path.iterdir())


def test_a_process_handed_nothing_ends_with_its_context():
    with PlotProcess() as plotter:
        pid = plotter._pid
    with pytest.raises(ChildProcessError):  # reaped: no such child any more
        os.waitpid(pid, os.WNOHANG)


@pytest.mark.parametrize("missing", ["fork", "second CPU"])
def test_without_fork_or_a_second_cpu_there_is_no_process(run, tmp_path, monkeypatch,
                                                           missing):
    if missing == "fork":
        monkeypatch.delattr(os, "fork")
    else:
        monkeypatch.setattr(plot_process, "_usable_cpus", lambda: 1)
    with PlotProcess() as plotter:
        assert not plotter.send(run, tmp_path) and plotter.collect() is None
