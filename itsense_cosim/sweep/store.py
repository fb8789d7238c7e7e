"""The sweep's results table, written incrementally so an interrupted sweep loses nothing.

Finished points are appended as Parquet part files in ``DIR/points/``, each written to a
temporary name and renamed, so a part is either complete or absent. Reading concatenates
the parts in the order they were written and keeps one row per point id, which makes a
point that was run twice (an interrupted batch run again) appear once.
``DIR/results.parquet`` and ``DIR/results.csv`` are the consolidated table of one design.
"""

import json
import os
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from ..files import atomic_write

__all__ = ["ResultStore", "read_results", "STATUSES", "FINISHED"]

STATUSES = ("ok", "failed", "error")
"""``ok``: the run completed; ``failed``: the simulation stopped (diverged, penetrated) and
the row holds its reason, time and the metrics up to then, or the package refused the
point's values (a ParameterError, with its message); ``error``: anything else went wrong
(an unexpected exception, a lost worker), and the point is run again on resume."""

FINISHED = ("ok", "failed")
"""Statuses of points a resumed sweep does not run again (the simulation is
deterministic, so running a failed point again would fail again)."""


class ResultStore:
    """The part files of one sweep output folder.

    Parameters
    ----------
    out_dir : str or Path
        The sweep output folder; created when missing.
    """

    def __init__(self, out_dir):
        self.out_dir = Path(out_dir)
        self.points_dir = self.out_dir / "points"
        self.points_dir.mkdir(parents=True, exist_ok=True)
        self._written = 0

    def append(self, rows: list[dict]) -> Path | None:
        """Write ``rows`` (one dict per finished point) as a new part file."""
        if not rows:
            return None
        # The name orders parts by the time they were written; pid and a counter keep two
        # writers, or two parts within one clock tick, apart.
        self._written += 1
        name = f"part-{time.time_ns():020d}-{os.getpid()}-{self._written:06d}.parquet"
        path = self.points_dir / name
        table = pa.Table.from_pandas(pd.DataFrame(rows), preserve_index=False)
        atomic_write(path, lambda p: pq.write_table(table, p))
        return path

    def parts(self) -> list[Path]:
        """The part files in ``DIR/points/``, in the order they were written.

        Returns
        -------
        list of pathlib.Path
            The part files' paths; their names sort by the time they were written.
        """
        return sorted(self.points_dir.glob("part-*.parquet"))

    def read(self, columns=None) -> pd.DataFrame:
        """Every stored row, one per point id (see :func:`read_results`).

        Parameters
        ----------
        columns : list of str, optional
            The columns to read (they must include ``id`` and ``status``); all by default.

        Returns
        -------
        pandas.DataFrame
            One row per point id; only ``id`` and ``status``, empty, without part files.
        """
        parts = self.parts()
        if not parts:
            return pd.DataFrame(columns=["id", "status"])
        tables = [pq.read_table(p, columns=columns) for p in parts]
        # Parts written by different batches can differ in columns (a batch of errors has
        # no metrics) or in type (a column that was all null): permissive promotion unifies.
        frame = pa.concat_tables(tables, promote_options="permissive").to_pandas()
        return _latest(frame)

    def finished_ids(self) -> set:
        """Ids of points whose stored row is ``ok`` or ``failed``."""
        frame = self.read(columns=["id", "status"])
        return set(frame.loc[frame["status"].isin(FINISHED), "id"])

    def consolidate(self, ids: list) -> pd.DataFrame:
        """Write ``results.parquet`` and ``results.csv`` with the rows of ``ids``, in order.

        Points not run yet are absent; rows of ids outside ``ids`` (points of an earlier
        design written to the same folder) stay in the part files but not in the table.
        """
        frame = self.read()
        order = {pid: i for i, pid in enumerate(ids)}
        frame = frame[frame["id"].isin(order)].copy()
        frame["index"] = frame["id"].map(order)
        frame = frame.sort_values("index", kind="stable").reset_index(drop=True)
        table = pa.Table.from_pandas(frame, preserve_index=False)
        atomic_write(self.out_dir / "results.parquet", lambda p: pq.write_table(table, p))
        csv = _for_csv(frame)
        atomic_write(self.out_dir / "results.csv",
                     lambda p: csv.to_csv(p, index=False, float_format="%.9g"))
        return frame


def read_results(out_dir) -> pd.DataFrame:
    """Every row stored in a sweep folder's part files, one per point id.

    A point stored more than once keeps its latest ``ok`` or ``failed`` row, or its latest
    ``error`` row when it never finished.

    Parameters
    ----------
    out_dir : str or Path
        The sweep output folder (``DIR``); its ``points/`` folder is made when missing.

    Returns
    -------
    pandas.DataFrame
        One row per point id, ordered by the points' ``index`` when the rows have one.
    """
    return ResultStore(out_dir).read()


def _latest(frame: pd.DataFrame) -> pd.DataFrame:
    finished = frame["status"].isin(FINISHED).to_numpy()
    order = np.argsort(finished, kind="stable")  # errors first, write order kept
    frame = frame.iloc[order].drop_duplicates("id", keep="last")
    if "index" in frame:
        frame = frame.sort_values("index", kind="stable")
    return frame.reset_index(drop=True)


def _for_csv(frame: pd.DataFrame) -> pd.DataFrame:
    """Vector columns as JSON lists, which a CSV reader can parse back."""
    out = frame.copy()
    for col in out.columns:
        if out[col].dtype == object and out[col].map(_is_sequence).any():
            out[col] = out[col].map(lambda v: json.dumps(list(v)) if _is_sequence(v) else v)
    return out


def _is_sequence(value) -> bool:
    return isinstance(value, (list, tuple, np.ndarray))
