"""The one call that writes a run's 3-D view."""

from pathlib import Path

from ..errors import ParameterError
from .page import scene_figure, write_page
from .scene import FPS, MAX_CONTACTS, MAX_FRAMES, replay_scene, run_scene

__all__ = ["write_view"]


def write_view(result, path, fps: float = FPS, max_frames: int = MAX_FRAMES,
               max_contacts: int = MAX_CONTACTS) -> Path:
    """Write the standalone HTML page that plays ``result`` in 3-D.

    Parameters
    ----------
    result : SimulationResult or ReplayResult
        A scenario run, planar or spatial (:func:`~.scene.run_scene`), or a replayed log
        (:func:`~.scene.replay_scene`).
    path : str or Path
        The ``.html`` file to write (written to a temporary file and renamed).
    fps : float
        Frames per second of simulated time; the page plays them at that rate, so at the
        simulated speed when the browser keeps up.
    max_frames : int
        The most frames (a longer run gets fewer frames per second).
    max_contacts : int
        The most IT contacts drawn, evenly spread over the run.

    Returns
    -------
    Path
        ``path``.
    """
    # Told apart by what they hold: importing their classes would make the results
    # module, which offers SimulationResult.view(), and this one import each other.
    if hasattr(result, "timeseries"):
        scene = run_scene(result, fps, max_frames, max_contacts)
    elif hasattr(result, "contacts"):
        scene = replay_scene(result, fps, max_frames, max_contacts)
    else:
        raise ParameterError(f"result: expected a SimulationResult or a ReplayResult, got "
                             f"{type(result).__name__}")
    return write_page(scene_figure(scene, fps), path, scene.title)
