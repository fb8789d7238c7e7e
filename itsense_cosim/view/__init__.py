"""3-D views of runs: a standalone HTML page that plays a run in a browser, offline.

``write_view(result, "run.html")`` draws a scenario run: the finger's links and fingertip,
the object, the IT contact centroids as they accumulate, the online surface estimate as it
converges and the sensed force vector, with a play button and a time slider. A replayed log
shows its contacts and a fit of those so far. plotly draws it; the page embeds plotly.js
(about 4.8 MB) and needs no server or network.
"""

from .scene import FPS, MAX_CONTACTS, MAX_FRAMES, Scene, replay_scene, run_scene
from .view_file import write_view

__all__ = ["write_view", "run_scene", "replay_scene", "Scene", "FPS", "MAX_FRAMES",
           "MAX_CONTACTS"]
