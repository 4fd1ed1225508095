"""A sensor's intrinsic calibration, and applying it to samples: the one model every command uses.

The models, written once (raw values as the decoder gives them, corrected ones as the estimators take them):

- magnetometer: ``m = S (m_raw - h)``: ``h`` the hard-iron offset (3,) in the samples' magnetometer unit
  (``mag_unit``, µT for BROAD), ``S`` the soft-iron matrix (3, 3), unitless (symmetric from an ellipsoid fit, or
  full); x-io Fusion's ``FusionCalibrationMagnetic(m, softIronMatrix, hardIronOffset)`` is this same model;
- accelerometer: ``a = M (a_raw - b)``: ``b`` (3,) m/s², ``M`` (3, 3) scale and misalignment;
- gyroscope: ``w = G (w_raw - b)``: ``b`` (3,) rad/s, ``G`` (3, 3).

A missing part is the identity (no offset, unit matrix). In a rig file, one ``[sensor.ID]`` table per sensor::

    [sensor.imu0]
    mag_unit = "uT"                           # the unit mag_hard_iron is in (must match the samples')
    mag_hard_iron = [12.5, -3.0, 40.2]
    mag_soft_iron = [[1.02, 0.01, 0.0], [0.01, 0.98, 0.0], [0.0, 0.0, 1.0]]
    accel_bias_m_s2 = [0.05, -0.02, 0.1]
    accel_matrix = [[1.001, 0.0, 0.0], [0.0, 0.999, 0.0], [0.0, 0.0, 1.0]]
    gyro_bias_rad_s = [0.001, 0.0, -0.002]
    gyro_matrix = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]

:func:`calibration_from_table` reads such a table (errors name the key and say the form), :meth:`to_table` writes
it back; :meth:`SensorCalibration.apply_block` corrects a :class:`~imurig.drivers.sample.SampleBlock` (batch, and
the live stream's per-read block; the samples of a read are then taken from that block:
:func:`imurig.rig.applied_calibration.corrected_samples`).
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from imurig.drivers.sample import SampleBlock
from imurig.errors import InputError

#: the keys of a ``[sensor.ID]`` table
CALIBRATION_KEYS = ("mag_unit", "mag_hard_iron", "mag_soft_iron", "accel_bias_m_s2", "accel_matrix",
                    "gyro_bias_rad_s", "gyro_matrix")


@dataclass(frozen=True)
class SensorCalibration:
    """One sensor's calibration (module docstring); None for a part that is not calibrated."""

    mag_unit: str = ""
    mag_hard_iron: np.ndarray | None = None
    mag_soft_iron: np.ndarray | None = None
    accel_bias_m_s2: np.ndarray | None = None
    accel_matrix: np.ndarray | None = None
    gyro_bias_rad_s: np.ndarray | None = None
    gyro_matrix: np.ndarray | None = None

    @property
    def parts(self) -> tuple[str, ...]:
        """Which sensors it corrects: a subset of ("mag", "accel", "gyro"), in that order."""
        return tuple(p for p, keys in (("mag", ("mag_hard_iron", "mag_soft_iron")),
                                       ("accel", ("accel_bias_m_s2", "accel_matrix")),
                                       ("gyro", ("gyro_bias_rad_s", "gyro_matrix")))
                     if any(getattr(self, k) is not None for k in keys))

    def describe(self) -> str:
        """One short line for the HUD and reports: ``calibrated mag, accel`` or ``uncalibrated``."""
        return f"calibrated {', '.join(self.parts)}" if self.parts else "uncalibrated"

    def apply_block(self, block: SampleBlock) -> SampleBlock:
        """``block`` corrected (new arrays; the input is not changed). Raises :class:`InputError` when the
        block's magnetometer unit is not the calibration's."""
        gyro = _corrected(block.gyro_rad_s, self.gyro_bias_rad_s, self.gyro_matrix)
        accel = _corrected(block.accel_m_s2, self.accel_bias_m_s2, self.accel_matrix)
        mag = block.mag
        if mag is not None and (self.mag_hard_iron is not None or self.mag_soft_iron is not None):
            self._check_unit(block.mag_unit, block.sensor_id)
            mag = _corrected(mag, self.mag_hard_iron, self.mag_soft_iron)
        return replace(block, gyro_rad_s=gyro, accel_m_s2=accel, mag=mag)

    def _check_unit(self, unit: str, sensor_id: str) -> None:
        if self.mag_unit and unit and unit != self.mag_unit:
            raise InputError(f"sensor {sensor_id}: its magnetometer calibration is in {self.mag_unit} but the "
                             f"samples are in {unit}; calibrate again from this device's own data",
                             param="mag_unit")

    def to_table(self) -> dict:
        """The ``[sensor.ID]`` table (plain lists and strings, TOML-ready), parts that are None left out."""
        out: dict = {}
        if self.mag_unit and (self.mag_hard_iron is not None or self.mag_soft_iron is not None):
            out["mag_unit"] = self.mag_unit
        for key in CALIBRATION_KEYS[1:]:
            value = getattr(self, key)
            if value is not None:
                out[key] = np.asarray(value, dtype=float).tolist()
        return out


def _corrected(values: np.ndarray | None, offset: np.ndarray | None, matrix: np.ndarray | None):
    """``matrix @ (values - offset)`` row by row (values (N, 3) or (3,)); None stays None."""
    if values is None or (offset is None and matrix is None):
        return values
    out = values - offset if offset is not None else values
    return out @ matrix.T if matrix is not None else out


def calibration_from_table(table: dict, where: str) -> SensorCalibration:
    """A ``[sensor.ID]`` table (parsed TOML) -> :class:`SensorCalibration`; ``where`` (``rig.toml: sensor imu0``)
    starts every error, which names the key and the form it takes."""
    if not isinstance(table, dict):
        raise InputError(f"{where}: expected a table of {', '.join(CALIBRATION_KEYS)}")
    unknown = [k for k in table if k not in CALIBRATION_KEYS]
    if unknown:
        raise InputError(f"{where}: unknown key {unknown[0]!r}; expected one of {', '.join(CALIBRATION_KEYS)}")
    values: dict = {}
    for key in CALIBRATION_KEYS[1:]:
        if key not in table:
            continue
        shape = (3, 3) if key.endswith(("matrix", "soft_iron")) else (3,)
        try:
            arr = np.asarray(table[key], dtype=float)
        except (TypeError, ValueError):
            arr = None
        if arr is None or arr.shape != shape or not np.all(np.isfinite(arr)):
            form = "3 rows of 3 numbers" if shape == (3, 3) else "3 numbers"
            raise InputError(f"{where}: key {key!r} must be {form}, got {table[key]!r}")
        if shape == (3, 3) and abs(np.linalg.det(arr)) < 1e-6:
            raise InputError(f"{where}: key {key!r} is singular (determinant {np.linalg.det(arr):.3g}); a "
                             f"calibration matrix must be invertible")
        values[key] = arr
    unit = table.get("mag_unit", "")
    if not isinstance(unit, str):
        raise InputError(f"{where}: key 'mag_unit' must be a string such as \"uT\", got {unit!r}")
    return SensorCalibration(mag_unit=unit, **values)
