"""Which sensor calibration a command applies, applying it to whole blocks, and the line saying what ran.

The calibration itself (the models, the ``[sensor.ID]`` tables) is :mod:`imurig.rig.estimate.sensor_calibration`.
Where it comes from, the same in every command:

- a rig (``--rig RIG.toml``: live, replay, record, integrate, check, export, convert): each sensor's own
  ``[sensor.ID]`` table (``Rig.calibrations``);
- one sensor without a rig (``integrate``, ``check``): ``--calibration RIG.toml`` takes the table of that rig file's
  one calibrated sensor, ``--calibration SENSOR=RIG.toml`` the table of ``SENSOR`` when it has several;
- ``--no-calibration``: none, whatever the rig says (the uncalibrated run ``check`` scores beside the calibrated).

It is applied first, before the bias and every estimator (``rig.stream``, the check, ``integrate``): VQF and
imufusion take calibrated inputs. A gyro calibration corrects the rates; a sensor's own rotation increments
(Xsens DeltaQ, VectorNav DeltaTheta) are left out of a block so corrected, so that the gyro estimator integrates
the corrected rates instead of increments the calibration cannot reach.
"""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Mapping

from imurig.drivers.sample import Sample, SampleBlock
from imurig.errors import InputError
from imurig.rig.estimate.sensor_calibration import SensorCalibration

#: what a sensor without a calibration is called in every output
UNCALIBRATED = "uncalibrated"


def calibrated_block(block: SampleBlock, calibration: SensorCalibration | None) -> SampleBlock:
    """``block`` corrected by ``calibration`` (None, or one correcting nothing: ``block`` itself). When the gyro is
    corrected, device increments are dropped (module docstring). Raises :class:`InputError` when the block's
    magnetometer unit is not the calibration's (one line naming the sensor and both units)."""
    if calibration is None or not calibration.parts:
        return block
    out = calibration.apply_block(block)
    if "gyro" in calibration.parts and (out.delta_q_wxyz is not None or out.delta_theta_rad is not None):
        out = replace(out, delta_q_wxyz=None, delta_theta_rad=None)
    return out


def corrected_samples(samples: list[Sample], corrected: SampleBlock, calibration: SensorCalibration) -> list[Sample]:
    """The gyro-bearing ``samples`` of one read (the rows of ``samples_to_block(samples)``) as ``corrected`` (that
    block after ``calibration``) has them, taken from the block the stream corrected anyway instead of small matrix
    products per sample (on BROAD trial 07 in reads of 17: 7 µs a sample against 17 µs per sample; the block itself
    takes 1 µs). A field a sample lacks stays None."""
    rows = [s for s in samples if s.gyro_rad_s is not None]
    parts = calibration.parts
    cols = {k: v.tolist() for k, part, v in (("gyro_rad_s", "gyro", corrected.gyro_rad_s),
                                              ("accel_m_s2", "accel", corrected.accel_m_s2),
                                              ("mag", "mag", corrected.mag)) if part in parts and v is not None}
    return [replace(s, **{k: tuple(v[i]) for k, v in cols.items() if getattr(s, k) is not None})
            for i, s in enumerate(rows)]


def calibrate_blocks(calibrations: Mapping[str, SensorCalibration], blocks: Mapping[str, SampleBlock]
                     ) -> dict[str, SampleBlock]:
    """Each sensor's block (sensor id -> block) corrected by its calibration, if it has one."""
    return {s: calibrated_block(b, calibrations.get(s)) for s, b in blocks.items()}


def describe(calibration: SensorCalibration | None) -> str:
    """``calibrated mag, gyro`` or ``uncalibrated`` (``SensorCalibration.describe``, None included)."""
    return calibration.describe() if calibration is not None else UNCALIBRATED


def describe_rig(calibrations: Mapping[str, SensorCalibration], sensors) -> str:
    """One phrase for a rig: ``imu0 calibrated mag, imu1 uncalibrated`` (``uncalibrated`` when none is)."""
    if not any(calibrations.get(s) is not None and calibrations[s].parts for s in sensors):
        return UNCALIBRATED
    return "; ".join(f"{s} {describe(calibrations.get(s))}" for s in sensors)


def calibration_from_file(spec: str) -> tuple[SensorCalibration, str]:
    """``--calibration [SENSOR=]RIG.toml`` -> (that sensor's calibration, ``"SENSOR of RIG.toml"``). Without
    ``SENSOR`` the rig file must hold exactly one ``[sensor.ID]`` table. Raises :class:`InputError` naming the file
    and what to give."""
    from imurig.rig.model import load_rig

    sensor, sep, path = spec.rpartition("=")
    if not sep:
        sensor, path = "", spec
    if not path:
        raise InputError(f"--calibration takes RIG.toml or SENSOR=RIG.toml, got {spec!r}", param="calibration")
    if not Path(path).is_file():
        raise InputError(f"--calibration {path}: no such rig file", param="calibration")
    rig = load_rig(path)
    tables = rig.calibrations
    if sensor:
        if sensor not in tables:
            raise InputError(f"--calibration {path}: no [sensor.{sensor}] table (it has: "
                             f"{', '.join(tables) or 'none'})", param="calibration")
    elif len(tables) != 1:
        raise InputError(f"--calibration {path}: {len(tables)} [sensor.ID] tables "
                         f"({', '.join(tables) or 'none'}); say which with --calibration SENSOR={path}"
                         if tables else f"--calibration {path}: no [sensor.ID] table to apply",
                         param="calibration")
    else:
        sensor = next(iter(tables))
    return tables[sensor], f"{sensor} of {path}"


def uncalibrated_rig(rig):
    """``rig`` without its ``[sensor.ID]`` tables (``--no-calibration``; the check's uncalibrated run)."""
    return replace(rig, calibrations={})


__all__ = ["UNCALIBRATED", "calibrate_blocks", "calibrated_block", "calibration_from_file", "corrected_samples",
           "describe",
           "describe_rig", "uncalibrated_rig"]
