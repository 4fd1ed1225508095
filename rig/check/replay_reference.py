"""The reference a replay measures its error against: whatever ``imurig check`` takes (markers C3D/TRC/CSV, an
orientation CSV, a BROAD trial), put on the replayed sensor's clock and in its frame.

- The clock offset (and drift) and the sensor-to-cluster mount come from a ``check`` output folder
  (``metrics.json``) when one is given, else they are found here by the check's own steps
  (``rig.check.sensor_check.synchronise`` over the whole overlap of the two recordings, ``mount_rotation``). A
  BROAD trial the log was made from keeps its authors' synchronisation (the log's first sample is the trial's
  first row) and needs no mount.
- The gyro estimate starts at the reference's orientation at the first sample where it has one; another estimator
  has its earth frame fitted to the reference's (``rig.check.align.fit_reference_alignment``: heading only against
  BROAD, the whole rotation against a lab frame), or taken from the check folder.
- The error is the total angle, or its heading or inclination part (``rig.check.metrics.error_angles``, in the
  reference's z-up earth frame).
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from imurig import quat
from imurig.errors import InputError

ERROR_KINDS = ("total", "heading", "inclination")


@dataclass
class StreamReference:
    """A reference as the rig stream takes it (``SensorSetup.reference``): ``q_lab_sensor_at(t_rel_s)`` gives the
    sensor's reference orientation (N, 4) in the lab frame at its device time since its first sample (NaN where
    there is none); ``q_lab_estimate`` turns the estimator's frame into the lab's; ``kind`` is one of
    :data:`ERROR_KINDS`; ``lab_up`` the lab's up axis."""

    q_lab_sensor_at: Callable[[np.ndarray], np.ndarray]
    q_lab_estimate: np.ndarray
    kind: str = "total"
    lab_up: str = "z"

    def __call__(self, t_rel_s: np.ndarray) -> np.ndarray:
        """The reference in the estimator's frame."""
        return quat.multiply(quat.conjugate(self.q_lab_estimate), self.q_lab_sensor_at(t_rel_s))

    def error_rad(self, t_rel_s: np.ndarray, q_est: np.ndarray) -> np.ndarray:
        from imurig.rig.check import metrics

        q_ref = self.q_lab_sensor_at(t_rel_s)
        q_lab = quat.multiply(self.q_lab_estimate, q_est)
        e = metrics.error_angles(metrics.to_z_up(q_lab, self.lab_up), metrics.to_z_up(q_ref, self.lab_up))
        return getattr(e, f"{self.kind}_rad")


def broad_reference(path: str, block, params, rate_hz: float):
    """A BROAD trial's ``opt_quat`` as the reference of a replayed sensor: a function of the sensor's device time
    from its first sample (s) -> (N, 4), NaN where the optical tracking was lost or past the end; and the gyro
    estimate's start ``q0``, chosen so that the stream (same estimator, bias and rate, run from identity over the
    samples up to the reference's first valid row) meets the reference there."""
    from imurig.drivers.broad import is_broad, read_broad
    from imurig.rig.stream import SensorSetup, sensor_batch

    if not is_broad(path):
        raise InputError(f"{path}: not a BROAD trial (HDF5 with imu_gyr, opt_quat, ...)", param="reference")
    trial = read_broad(path)
    ref = trial.opt_quat
    valid = np.flatnonzero(np.all(np.isfinite(ref), axis=1))
    if not len(valid):
        raise InputError(f"{path}: opt_quat has no valid row", param="reference")

    def at(t_rel_s: np.ndarray) -> np.ndarray:
        i = np.rint(np.asarray(t_rel_s) * trial.rate_hz).astype(np.int64)
        out = np.full((len(i), 4), np.nan)
        ok = (i >= 0) & (i < len(ref))
        out[ok] = ref[i[ok]]
        return out

    v = int(valid[0])
    if params.estimator != "gyro":
        return at, None                              # the filters find their own orientation (q_ENU_sensor)
    rows, _ = sensor_batch(block.rows(slice(0, v + 1)), params, SensorSetup(rate_hz=rate_hz))
    return at, quat.normalize(quat.multiply(ref[v], quat.conjugate(rows.q_ref_sensor[-1])))


def read_check_folder(folder: str | Path) -> dict:
    """The ``metrics.json`` of an ``imurig check`` output folder (:class:`InputError` naming it if missing)."""
    path = Path(folder) / "metrics.json"
    if not path.is_file():
        raise InputError(f"{folder}: no metrics.json here; give the folder that imurig check -o wrote",
                         param="from_check")
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise InputError(f"{path}: not valid JSON ({exc})", param="from_check") from None


def replay_reference(path: str, block, params, rate_hz: float, *, kind: str = "total", markers=None,
                     marker_unit: str | None = None, lab_up: str = "z", check_folder: str | None = None,
                     say: Callable[[str], None] = lambda text: None):
    """``(q0, StreamReference)`` for the replayed sensor of ``block`` (module docstring): ``q0`` the gyro
    estimate's start (None for the other estimators). ``say`` gets a line on where the alignment came from.
    ``params.estimator`` ``auto`` is the one the sensor resolves to (its accelerometer decides)."""
    from dataclasses import replace

    from imurig.rig.estimate.estimators import resolve_estimator

    params = replace(params, estimator=resolve_estimator(params.estimator, block.accel_m_s2 is not None))
    from imurig.drivers.broad import is_broad
    from imurig.rig.check import align
    from imurig.rig.check.reference import load_reference
    from imurig.rig.check.sensor_check import Motion, mount_rotation, synchronise
    from imurig.rig.estimate.estimators import valid_rows

    if kind not in ERROR_KINDS:
        raise InputError(f"error kind must be one of {', '.join(ERROR_KINDS)}, got {kind!r}", param="colour")
    rows = valid_rows(block.t_s, block.gyro_rad_s)
    if not rows.any():
        raise InputError(f"{path}: the replayed sensor has no valid sample", param="reference")
    t0 = float(block.t_s[np.flatnonzero(rows)[0]])
    checked = read_check_folder(check_folder) if check_folder else None
    if checked is None and is_broad(path):
        at, q0 = broad_reference(path, block, params, rate_hz)
        say(f"reference {path}: the BROAD trial the log was made from (its authors' synchronisation)")
        return q0, _in_estimator_frame(StreamReference(at, quat.IDENTITY.copy(), kind, "z"), block, params, rate_hz,
                                       heading_only=True, given=block.mag is not None)
    ref = load_reference(path, markers, marker_unit)
    if checked is not None:
        offset = float(checked.get("time_offset_s") or 0.0)
        drift = float(checked.get("clock_drift_ppm") or 0.0)
        lab_up = str(checked.get("lab_up") or lab_up)
        given = checked.get("q_cluster_sensor")
        q_cluster_sensor = quat.IDENTITY.copy() if given is None else quat.normalize(np.asarray(given, dtype=float))

        def to_ref(t: np.ndarray) -> np.ndarray:
            return t + offset + drift * 1e-6 * (t - t0)

        say(f"reference {path}: clock offset {offset:.4f} s and mount from {Path(check_folder) / 'metrics.json'}")
    else:
        imu_motion, ref_motion = Motion.of_imu(block), Motion.of_reference(ref)
        clock = synchronise(imu_motion, ref_motion)
        to_ref = clock.to_reference_clock
        mount = mount_rotation(imu_motion, clock, ref_motion, given=ref.given_alignment)
        q_cluster_sensor = mount.q_cluster_sensor
        say(f"reference {path}: clock offset {clock.found.offset_s:.4f} s (correlation "
            f"{clock.found.peak_correlation:.3f}), sensor-to-cluster rotation "
            f"{np.degrees(quat.angle_between_rad(quat.IDENTITY, q_cluster_sensor)):.1f}°, found")
        for w in clock.warnings + mount.warnings:
            say(f"warning: {w}")
    q_ref = quat.multiply(ref.q_lab_body, q_cluster_sensor)
    lab_up = "z" if ref.kind == "broad" else lab_up

    def at(t_rel_s: np.ndarray) -> np.ndarray:
        return align.interpolate_quat(ref.t_s, q_ref, to_ref(t0 + np.asarray(t_rel_s, dtype=np.float64)))

    reference = StreamReference(at, quat.IDENTITY.copy(), kind, lab_up)
    if params.estimator == "gyro":
        return _gyro_start(block, params, rate_hz, at, t0, path), reference
    if checked is not None:
        fitted = (checked.get("estimators") or {}).get(params.estimator, {}).get("alignment", {})
        if fitted.get("q_refomc_refimu") is not None:
            reference.q_lab_estimate = quat.normalize(np.asarray(fitted["q_refomc_refimu"], dtype=np.float64))
            return None, reference
    return None, _in_estimator_frame(reference, block, params, rate_hz, heading_only=ref.kind == "broad",
                                     given=ref.kind == "broad" and block.mag is not None)


def _gyro_start(block, params, rate_hz: float, at, t0: float, path: str) -> np.ndarray:
    """``q0`` so that the gyro stream meets the reference at the first sample where the reference has one."""
    from imurig.rig.stream import SensorSetup, sensor_batch

    q_at_samples = at(block.t_s - t0)
    valid = np.flatnonzero(np.isfinite(q_at_samples).all(axis=1) & np.isfinite(block.t_s))
    if not len(valid):
        raise InputError(f"{path}: no reference orientation during the replayed recording to start from",
                         param="reference")
    v = int(valid[0])
    rows, _ = sensor_batch(block.rows(slice(0, v + 1)), params, SensorSetup(rate_hz=rate_hz))
    return quat.normalize(quat.multiply(q_at_samples[v], quat.conjugate(rows.q_ref_sensor[-1])))


def _in_estimator_frame(reference: StreamReference, block, params, rate_hz: float, *, heading_only: bool,
                        given: bool) -> StreamReference:
    """A filter's earth frame on the reference's: as it is (``given``: BROAD's ENU and an estimator that reads the
    magnetometer), else fitted to the reference over the whole recording (heading only, or the whole rotation)."""
    if params.estimator == "gyro" or given:
        return reference
    from imurig.rig.check import align
    from imurig.rig.stream import SensorSetup, sensor_batch

    rows, _ = sensor_batch(block, params, SensorSetup(rate_hz=rate_hz))
    q_ref = reference.q_lab_sensor_at(rows.t_s - rows.t_s[0])
    fit = align.fit_reference_alignment(rows.q_ref_sensor, q_ref, heading_only=heading_only)
    reference.q_lab_estimate = fit.q_ref_imuref
    return reference
