"""Calibration files: the TOML ``itsense-cosim calibrate`` writes, read back for a replay.

``[sensor]`` ``bias_force`` (N) and ``bias_torque`` (N m), the scenario keys of those
names; ``[fingertip_load]`` ``mass`` (kg), ``center_of_mass`` (m, sensor frame) and
``gravity`` (m/s^2, world frame); ``[fingertip]`` ``tip`` (a spec as ``--tip`` takes it).
Every table and key is optional; a replay subtracts the bias from every sample, and the
gravity load where the log gives the sensor's orientation.
"""

import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import ParameterError
from .gravity import STANDARD_GRAVITY, GravityCalibration
from .tip_calibration import TipCalibration
from .tip_spec import parse_tip

__all__ = ["Calibration", "read_calibration", "as_calibration"]

_KEYS = {"sensor": {"bias_force": 3, "bias_torque": 3},
         "fingertip_load": {"mass": 1, "center_of_mass": 3, "gravity": 3},
         "fingertip": {"tip": 0}}


@dataclass(frozen=True)
class Calibration:
    """What a replay subtracts from each wrench, and the fingertip if calibrated."""

    bias_force: np.ndarray
    bias_torque: np.ndarray
    mass: float = 0.0
    center_of_mass: np.ndarray = field(default_factory=lambda: np.zeros(3))
    gravity: np.ndarray = field(default_factory=lambda: np.asarray(STANDARD_GRAVITY))
    tip: str | None = None
    source: str = "<calibration>"

    def load(self, count: int, rotation=None) -> tuple[np.ndarray, np.ndarray]:
        """The wrenches to subtract from ``count`` samples: forces (N) and torques (N m).

        The bias, and with world-from-sensor ``rotation`` (N, 3, 3) the gravity load."""
        force = np.tile(self.bias_force, (count, 1))
        torque = np.tile(self.bias_torque, (count, 1))
        if rotation is not None and self.mass:
            g_s = np.einsum("nji,j->ni", rotation, self.gravity)
            force = force + self.mass * g_s
            torque = torque + np.cross(self.mass * self.center_of_mass, g_s)
        return force, torque


def read_calibration(path) -> Calibration:
    """The calibration in TOML file ``path``.

    Raises
    ------
    ParameterError
        Naming the file and the table or key that is wrong.
    """
    path = Path(path)
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ParameterError(f"{path}: cannot read the calibration ({exc.strerror})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError(f"{path}: not TOML ({exc})") from None
    values = {}
    for table, content in raw.items():
        if table not in _KEYS or not isinstance(content, dict):
            raise ParameterError(f"{path}: unknown table [{table}]; expected "
                                 f"{', '.join(f'[{t}]' for t in _KEYS)}")
        for key, value in content.items():
            if key not in _KEYS[table]:
                raise ParameterError(f"{path}: {table}.{key}: unknown key; expected "
                                     f"{', '.join(_KEYS[table])}")
            values[key] = _value(path, f"{table}.{key}", value, _KEYS[table][key])
    if "tip" in values:
        parse_tip(values["tip"], f"{path}: fingertip.tip")
    return Calibration(source=str(path), **{"bias_force": np.zeros(3),
                                            "bias_torque": np.zeros(3), **values})


def as_calibration(value) -> Calibration:
    """The Calibration that ``value`` is or holds.

    ``value`` is a :class:`Calibration` (returned as is), a calibration file's path (read
    with :func:`read_calibration`), or a fit's result: a ``GravityCalibration`` (its biases
    and fingertip load) or a ``TipCalibration`` (its tip, no bias).
    """
    if isinstance(value, Calibration):
        return value
    if isinstance(value, GravityCalibration):
        return Calibration(value.bias_force, value.bias_torque, value.mass,
                           value.center_of_mass, value.gravity, source="gravity calibration")
    if isinstance(value, TipCalibration):
        return Calibration(np.zeros(3), np.zeros(3), tip=value.spec, source="tip calibration")
    if isinstance(value, (str, Path)):
        return read_calibration(value)
    raise ParameterError(f"calibration: expected a calibration file or a calibration, got "
                         f"{type(value).__name__}")


def _value(path, where, value, size):
    """A key's value: a string (size 0), a number (1) or a 3-vector of finite numbers."""
    if size == 0:
        if not isinstance(value, str):
            raise ParameterError(f"{path}: {where}: expected a string, got {value!r}")
        return value
    numbers = value if size > 1 else [value]
    ok = (isinstance(numbers, list) and len(numbers) == size
          and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in numbers))
    if not ok or not np.all(np.isfinite(numbers)):
        what = "a number" if size == 1 else f"a list of {size} numbers"
        raise ParameterError(f"{path}: {where}: expected {what}, got {value!r}")
    return float(numbers[0]) if size == 1 else np.asarray(numbers, dtype=float)
