"""Wrench logs as CSV files, read and written.

A log has a ``time`` column, ``fx fy fz tx ty tz`` and optionally a sensor pose
``px py pz qw qx qy qz`` (the sensor origin in the world and the world-from-sensor
rotation as a unit quaternion).

Units come from the header, ``fx [N]`` or ``tz (N mm)``, or from the reader's arguments for
columns whose header has none; every value is converted to SI. A row with an empty,
non-numeric or non-finite value (or a zero quaternion) cannot be used: it is counted under
its reason in :attr:`WrenchLog.skipped` and left out, never silently. Anything else wrong
with the file (a missing column, time not increasing, a unit of the wrong dimension) raises
:class:`~itsense_cosim.errors.ParameterError` with one line naming the file, the column or
line, and what was expected.
"""

import re
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import ParameterError
from ..files import atomic_write
from ..units import parse_unit
from .wrench_log import WrenchLog, quaternion_from_rotation, rotation_from_quaternion

__all__ = ["read_wrench_csv", "write_wrench_csv", "WRENCH_COLUMNS", "POSE_COLUMNS",
           "SKIP_NON_FINITE", "SKIP_ZERO_QUATERNION"]

WRENCH_COLUMNS = ("time", "fx", "fy", "fz", "tx", "ty", "tz")
POSE_COLUMNS = ("px", "py", "pz", "qw", "qx", "qy", "qz")
SKIP_NON_FINITE = "empty, non-numeric or non-finite value"
SKIP_ZERO_QUATERNION = "zero pose quaternion"

# Column -> (kind of its unit, the SI unit it must reduce to).
_KINDS = {"time": ("time", "s"), "fx": ("force", "N"), "fy": ("force", "N"),
          "fz": ("force", "N"), "tx": ("torque", "N m"), "ty": ("torque", "N m"),
          "tz": ("torque", "N m"), "px": ("length", "m"), "py": ("length", "m"),
          "pz": ("length", "m"), "qw": ("quaternion", "1"), "qx": ("quaternion", "1"),
          "qy": ("quaternion", "1"), "qz": ("quaternion", "1")}
# Each number parsed to the nearest double, so a written log reads back bit for bit: the
# default of pandas 3, which deprecates asking; pandas 2's default may miss by an ulp.
_EXACT_FLOATS = {} if int(pd.__version__.split(".")[0]) >= 3 else {"float_precision":
                                                                    "round_trip"}
_HEADER = re.compile(r"^\s*([A-Za-z_][A-Za-z0-9_]*)\s*(?:[\[(]\s*([^\])]*?)\s*[\])])?\s*$")


def read_wrench_csv(path, time_unit: str | None = None, force_unit: str | None = None,
                    torque_unit: str | None = None, length_unit: str | None = None
                    ) -> WrenchLog:
    """Read a CSV wrench log.

    Parameters
    ----------
    path : str or Path
        The CSV file; its first line is the header.
    time_unit, force_unit, torque_unit, length_unit : str, optional
        Units of the time, force, torque and pose position columns whose header gives none
        (``"s"``, ``"N"``, ``"N mm"``, ``"mm"`` ...). A column without a unit in either
        place is an error: a Nano17 log in N mm read as N m would be wrong by 1000.

    Returns
    -------
    WrenchLog
        In SI units; rows that cannot be used counted in ``skipped``.

    Raises
    ------
    ParameterError
        For a missing file or column, a unit missing or of the wrong dimension, a line with
        the wrong number of fields, or times that do not increase.
    """
    path = Path(path)
    frame = _read_frame(path)
    given = {"time": time_unit, "force": force_unit, "torque": torque_unit,
             "length": length_unit, "quaternion": "1"}
    columns = _parse_header(path, list(frame.columns), given)
    wanted = list(WRENCH_COLUMNS) + (list(POSE_COLUMNS) if "qw" in columns else [])
    values = np.column_stack([pd.to_numeric(frame[columns[name][0]], errors="coerce")
                              .to_numpy(dtype=float) * columns[name][1] for name in wanted])
    usable = np.all(np.isfinite(values), axis=1)
    skipped = {SKIP_NON_FINITE: int(np.count_nonzero(~usable))}
    origin = rotation = None
    if "qw" in columns:
        norm = np.linalg.norm(values[:, 10:14], axis=1)
        zero = usable & ~(norm > 0)
        skipped[SKIP_ZERO_QUATERNION] = int(np.count_nonzero(zero))
        usable &= ~zero
    rows = values[usable]
    if not len(rows):
        raise ParameterError(f"{path}: no usable rows ({_counts(skipped)})")
    _check_time(path, rows[:, 0], np.flatnonzero(usable) + 2)
    if "qw" in columns:
        quaternion = rows[:, 10:14] / np.linalg.norm(rows[:, 10:14], axis=1)[:, None]
        origin, rotation = rows[:, 7:10], rotation_from_quaternion(quaternion)
    return WrenchLog(rows[:, 0], rows[:, 1:4], rows[:, 4:7], origin, rotation, str(path),
                     {k: v for k, v in skipped.items() if v})


def write_wrench_csv(log: WrenchLog, path) -> None:
    """Write ``log`` to the CSV file ``path`` as a wrench log in SI units.

    The columns are ``time [s]``, the force (N) and torque (N m) and, if the log has a
    pose, ``px py pz`` (m) and ``qw qx qy qz``. Each value is written as the shortest
    decimal that reads back as the same double (``0.05``, not ``0.050000000000000003``), so
    the file reads back exactly; it is written to a temporary file renamed once complete.
    """
    cols = {"time [s]": log.time}
    for short, values, unit in (("f", log.force, "N"), ("t", log.torque, "N m")):
        cols.update({f"{short}{a} [{unit}]": values[:, i] for i, a in enumerate("xyz")})
    if log.has_pose:
        cols.update({f"p{a} [m]": log.origin[:, i] for i, a in enumerate("xyz")})
        cols.update(dict(zip(("qw", "qx", "qy", "qz"),
                             quaternion_from_rotation(log.rotation).T, strict=True)))
    frame = pd.DataFrame(cols)
    atomic_write(Path(path), lambda p: frame.to_csv(p, index=False))


def _read_frame(path: Path) -> pd.DataFrame:
    """The file's cells: numbers where a whole column parses, strings elsewhere.

    Blank lines are kept as empty rows, so that data row ``i`` is line ``i + 2``."""
    if not path.is_file():
        raise ParameterError(f"{path}: no such file")
    try:
        # pandas' C parser reads numeric columns as float64 (an empty cell as NaN), several
        # times faster than reading strings and converting them.
        return pd.read_csv(path, skip_blank_lines=False, skipinitialspace=True,
                           low_memory=False, **_EXACT_FLOATS)
    except pd.errors.EmptyDataError:
        raise ParameterError(f"{path}: empty file, expected a header line "
                             f"{','.join(WRENCH_COLUMNS)}") from None
    except pd.errors.ParserError as exc:
        # pandas says e.g. "Error tokenizing data. C error: Expected 7 fields in line 5, saw 8"
        detail = str(exc).strip().splitlines()[-1].split("error: ")[-1]
        raise ParameterError(f"{path}: {detail}") from None


def _parse_header(path: Path, header: list, given: dict) -> dict:
    """Column name -> (header label, factor to SI), for the columns the log has."""
    found = {}
    for label in header:
        match = _HEADER.match(str(label))
        name = match.group(1).lower() if match else str(label).strip().lower()
        if name in _KINDS:
            if name in found:
                raise ParameterError(f"{path}: column {name}: appears twice in the header")
            found[name] = (label, match.group(2) if match else None)
    missing = [c for c in WRENCH_COLUMNS if c not in found]
    pose = [c for c in POSE_COLUMNS if c in found]
    if missing:
        raise ParameterError(f"{path}: missing column{'s' if len(missing) > 1 else ''} "
                             f"{', '.join(missing)}; expected a header with "
                             f"{', '.join(WRENCH_COLUMNS)}, e.g. 'fx [N]'")
    if pose and len(pose) != len(POSE_COLUMNS):
        absent = [c for c in POSE_COLUMNS if c not in found]
        raise ParameterError(f"{path}: pose columns {', '.join(absent)} missing: a pose "
                             f"needs all of {', '.join(POSE_COLUMNS)}")
    return {name: (label, _factor(path, name, unit, given)) for name, (label, unit)
            in found.items()}


def _factor(path: Path, name: str, unit: str | None, given: dict) -> float:
    """The factor from column ``name``'s unit to SI."""
    kind, si = _KINDS[name]
    if not unit:
        unit = given[kind]
    if unit is None:
        raise ParameterError(f"{path}: column {name}: no unit in the header (write "
                             f"'{name} [{si}]') and no {kind} unit given (--{kind}-unit)")
    factor, exponents = parse_unit(unit, f"{path}: column {name}")
    if exponents != parse_unit(si)[1]:
        raise ParameterError(f"{path}: column {name}: unit {unit!r} is not a {kind} unit "
                             f"(expected a unit of {si})")
    return factor


def _check_time(path: Path, time: np.ndarray, lines: np.ndarray) -> None:
    """Raise for the first sample whose time does not exceed the one before it."""
    bad = np.flatnonzero(~(np.diff(time) > 0))
    if bad.size:
        i = int(bad[0]) + 1
        now, before = float(time[i]), float(time[i - 1])
        raise ParameterError(f"{path}: column time: expected increasing times, line "
                             f"{int(lines[i])} has {now!r} s after {before!r} s on line "
                             f"{int(lines[i - 1])}")


def _counts(skipped: dict) -> str:
    """``"3 rows: empty, ...; 1 row: zero pose quaternion"``."""
    return "; ".join(f"{n} row{'s' if n != 1 else ''}: {why}" for why, n in skipped.items()
                     if n) or "the file has a header only"
