"""Parameter sweeps: grid or random designs over scenario keys, run locally or on Dask.

Each point's summary metrics are one row of a resumable Parquet table.
"""

from .executors import EXECUTORS, execute, run_points
from .run import FLUSH_SECONDS, run_sweep
from .spec import Point, SweepPlan, SweepSpec, load_sweep, point_id, sweep_from_dict
from .store import FINISHED, STATUSES, ResultStore, read_results

__all__ = ["run_sweep", "load_sweep", "sweep_from_dict", "SweepSpec", "SweepPlan", "Point",
           "point_id", "read_results", "ResultStore", "execute", "run_points", "EXECUTORS",
           "STATUSES", "FINISHED", "FLUSH_SECONDS"]
