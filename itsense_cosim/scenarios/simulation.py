"""Running a scenario by name, file or value: load it, build its loop, run it.

The loop runs natively or with its plant as an FMU (``simulation.plant``).
"""

from .loop import build_loop
from .results import SimulationResult
from .runner import run_loop
from .scenario import Scenario, load_scenario

__all__ = ["simulate"]


def simulate(scenario, progress: bool | None = None, **overrides) -> SimulationResult:
    """Run a scenario.

    Parameters
    ----------
    scenario : str, Path or Scenario
        A scenario file, the name of a built-in scenario, or a loaded scenario.
    progress : bool, optional
        Show a progress bar (True) or nothing (False); by default a bar when standard error
        is a terminal, else a line every few seconds
        (:class:`~itsense_cosim.scenarios.progress.ProgressLines`).
    **overrides
        Scenario keys to change, dotted (``**{"object.radius": 0.025}``) or with double
        underscores (``object__radius=0.025``).

    Returns
    -------
    SimulationResult
        With ``failure`` empty when the run completed.

    Raises
    ------
    ScenarioError
        For an invalid scenario or override.
    SimulationError
        When the simulation fails; its ``partial`` holds the SimulationResult so far.
    """
    changes = {k.replace("__", "."): v for k, v in overrides.items()}
    if isinstance(scenario, Scenario):
        sc = scenario.with_overrides(changes) if changes else scenario
    else:
        sc = load_scenario(scenario, changes)
    loop = build_loop(sc)
    if sc.values["simulation"]["plant"] == "fmu":
        # The FMU export and the master load only for a run that uses them.
        from .cosim_run import run_cosim

        return run_cosim(loop, progress=progress)
    return run_loop(loop, progress=progress)
