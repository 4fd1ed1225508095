"""Orientations (and traced points) of a whole input, one row per input sample, as ``imurig integrate`` writes them:
the start orientation, the bias removed from the whole input, the rig posed by the batch pipeline
(:func:`imurig.rig.stream.pose_batch`) and its rows put back on the input's rows (NaN where a sample was dropped
or before the start row)."""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from imurig.drivers.sample import FLAG_GAP_BEFORE, SampleBlock
from imurig.errors import InputError
from imurig.rig.estimate.bias import BiasSpec
from imurig.rig.estimate.integrate import MAX_RATE_RAD_S, RATE_METHODS, IntegrationReport, integrate
from imurig.rig.estimate.sensor_calibration import SensorCalibration
from imurig.rig.stream import SensorSetup, StreamParams, pose_batch


def start_orientation(text: str, trial=None) -> tuple[np.ndarray, int]:
    """``--q0``: ``(q0, start row)``. ``W,X,Y,Z`` a unit quaternion (start row 0), or ``ref``: the first valid
    ``opt_quat`` row of the BROAD ``trial`` (q_ENU_sensor) and its index. :class:`InputError` says what to give."""
    if text.strip() == "ref":
        if trial is None:
            raise InputError("--q0 ref needs a BROAD trial (.hdf5) as input; give --q0 W,X,Y,Z")
        valid = np.flatnonzero(np.isfinite(trial.opt_quat).all(axis=1))
        if not len(valid):
            raise InputError(f"{trial.name}: no valid reference orientation for --q0 ref")
        return trial.opt_quat[valid[0]], int(valid[0])
    try:
        q0 = np.array([float(v) for v in text.split(",")])
    except ValueError:
        q0 = np.zeros(0)
    if len(q0) != 4 or not np.isfinite(q0).all():
        raise InputError(f"--q0 takes a unit quaternion W,X,Y,Z (e.g. 1,0,0,0, the identity) or ref, got {text!r}")
    if not np.isclose(np.linalg.norm(q0), 1.0, atol=1e-6):
        raise InputError(f"--q0 must be a unit quaternion W,X,Y,Z (e.g. 1,0,0,0), got norm "
                         f"{np.linalg.norm(q0):.6g}")
    return q0, 0


@dataclass
class BiasRemoved:
    """An input with its gyro bias removed: ``block`` (rad/s; a rate that is not finite or beyond any sensor's range
    flagged as a gap before it), ``bias_rad_s`` what was subtracted ((3,), or (N, 3) per sample), ``summary`` one
    line saying where the bias came from."""

    block: SampleBlock
    bias_rad_s: np.ndarray
    summary: str


def remove_bias(block: SampleBlock, spec: BiasSpec) -> BiasRemoved:
    """The bias of ``spec`` found over the whole input and subtracted from every sample. A corrupt rate (not finite,
    or beyond :data:`MAX_RATE_RAD_S`) is dropped by every estimator, so the step over it is flagged a gap here (the
    pipeline never integrates across it) and it does not enter the bias (it would poison a rest's mean)."""
    invalid = ~(np.abs(block.gyro_rad_s) <= MAX_RATE_RAD_S).all(axis=1)
    if invalid.any():
        flags = block.flags if len(block.flags) == len(block) else np.zeros(len(block), dtype=np.int64)
        block = replace(block, flags=np.where(invalid, flags | FLAG_GAP_BEFORE, flags))
    bias, summary = spec.resolve(block.t_s, np.where(invalid[:, None], np.nan, block.gyro_rad_s))
    return BiasRemoved(replace(block, gyro_rad_s=block.gyro_rad_s - bias), bias, summary)


@dataclass
class SampleOrientations:
    """One row per input sample: ``q_ref_body`` (N, 4) of the rig's driven body (NaN where none), ``points_m``
    {point: (N, 3) m} or None, and the integrator's ``report`` of gaps and drops (with the mean bias removed)."""

    q_ref_body: np.ndarray
    points_m: dict[str, np.ndarray] | None
    report: IntegrationReport

    @property
    def count(self) -> int:
        """Rows that have an orientation."""
        return int(np.isfinite(self.q_ref_body[:, 0]).sum())


def orient_samples(removed: BiasRemoved, rig, *, estimator: str, method: str | None, q0: np.ndarray,
                   start: int = 0, points: bool = False) -> SampleOrientations:
    """Pose the one-sensor ``rig`` over the bias-free input from row ``start`` (``estimator``; ``method`` the gyro
    integration method or None for the default; ``q0`` the gyro's start orientation there) and put every pose on
    its input row; ``points`` also the traced points (m, in the reference frame). The input is taken as corrected
    already (``integrate`` applies the sensor calibration before the bias): the rig's ``[sensor.ID]`` table is
    not applied again."""
    block = removed.block
    params = StreamParams(estimator=estimator, method=method, bias=BiasSpec("none"))
    sub = block if start == 0 else block.rows(slice(start, None))
    sensor = rig.sensors[0]
    frame = pose_batch(rig, {sensor: sub}, params, {sensor: SensorSetup(q0=q0, calibration=SensorCalibration())})
    rows = start + frame.lead_rows
    driven = next(b.name for b in rig.bodies if b.sensor == sensor)
    q = np.full((len(block), 4), np.nan)
    q[rows] = frame.q_ref_body[driven]
    paths = None
    if points:
        paths = {}
        for name, path in frame.points_m.items():
            paths[name] = np.full((len(block), 3), np.nan)
            paths[name][rows] = path
    theta = sub.delta_theta_rad if method == "deltatheta" and estimator == "gyro" else None
    _, report = integrate(sub.t_s, sub.gyro_rad_s, method=method if method in RATE_METHODS or theta is not None
                          else None, q0=q0, delta_theta_rad=theta)   # the report of gaps and drops
    report.bias_rad_s = tuple(float(b) for b in np.mean(np.reshape(removed.bias_rad_s, (-1, 3)), axis=0))
    return SampleOrientations(q, paths, report)
