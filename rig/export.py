"""Export of a whole rig recording: per pose frame, every body's orientation, every traced point, every joint angle.

The poses are the rig stream's (``rig.stream.pose_batch``: each sensor's estimator, the others slerped to the lead
sensor's samples on the recording's receive clock). Estimators know their earth frame only up to what they sense:
the gyro integrator starts anywhere, a 6D filter has an arbitrary heading per sensor. A **tare** puts each body in
the rig file's calibration pose (``pose``, :attr:`imurig.rig.model.Body.q_ref_body_pose`) at one instant — the
first window where every sensor rests (``auto``), a given time, or not at all: per sensor the constant earth-frame
rotation ``C = q_ref_body_pose ⊗ q_body_sensor ⊗ q_ref_sensor(t_tare)⁻¹`` (``rig.stream.tare_rotation``, as the
live keys; full for the gyro estimator, its heading part only for a filter whose inclination comes from gravity),
applied to the whole series.

Two formats:

- CSV: ``t`` (s from the first pose), ``BODY_qw, BODY_qx, BODY_qy, BODY_qz`` per body (``q_ref_body``),
  ``POINT_x, POINT_y, POINT_z`` per traced point (m, world frame), ``CHILD_ANGLE_deg`` per joint angle.
- ``.sto``: OpenSim's orientation table (``DataType=Quaternion``, ``DataRate`` the lead sensor's), one column per
  IMU named ``BODY_imu`` holding ``q_ref_sensor`` as ``w,x,y,z`` — what OpenSense's IMU placer and inverse
  kinematics read (``opensim.TimeSeriesTableQuaternion``). Our world frame is z up; OpenSim's is y up, which
  OpenSense's ``sensor_to_opensim_rotations`` (−90° about x) accounts for.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from imurig import quat
from imurig.errors import InputError
from imurig.rig.joints import rig_joint_angles
from imurig.rig.model import Rig

EXPORT_SUFFIXES = (".csv", ".sto")


@dataclass(frozen=True)
class RigExport:
    """What is written: ``t_s`` (K,) s from the first pose, ``q_ref_body`` and ``q_ref_sensor`` per body / sensor
    (K, 4), ``points_m`` per point (K, 3), ``angles_deg`` per child per angle (K,), the lead sensor's ``rate_hz``
    and the tare done (``tare_s``: time from the first pose, None without); ``notes`` what was assumed (bias)."""

    t_s: np.ndarray
    q_ref_body: dict[str, np.ndarray]
    q_ref_sensor: dict[str, np.ndarray]
    points_m: dict[str, np.ndarray]
    angles_deg: dict[str, dict[str, np.ndarray]]
    rate_hz: float
    tare_s: float | None
    notes: tuple[str, ...] = ()


def tare(rig: Rig, q_ref_sensor: dict[str, np.ndarray], k: int, heading: bool) -> dict[str, np.ndarray]:
    """Each sensor's series turned in the earth frame so that its body is in its calibration pose at row ``k``
    (``heading``: about the vertical only), as the live ``t``/``T`` keys do (``rig.stream.tare_rotation``)."""
    from imurig.rig.stream import tare_rotation

    return {b.sensor: quat.multiply(tare_rotation(b, q_ref_sensor[b.sensor][k], heading), q_ref_sensor[b.sensor])
            for b in rig.bodies if b.sensor is not None and b.sensor in q_ref_sensor}


def export_rig(rig: Rig, recording: str | Path, *, ports: dict[str, str] | None = None, protocol: str | None = None,
               estimator: str = "auto", bias: str = "auto", tare_at: str | float | None = "auto") -> RigExport:
    """Pose the rig over a recording with a port per sensor (or one sensor's file) and tare it (see the module
    docstring). ``tare_at``: ``"auto"``, a time in s from the first pose, or None for no tare. The rig file's
    ``[sensor.ID]`` tables correct each sensor's samples first (before the bias, the estimator and the tare's
    rest); the notes say which."""
    from imurig.rig.applied_calibration import calibrate_blocks, describe_rig, uncalibrated_rig
    from imurig.rig.estimate.bias import BiasSpec
    from imurig.rig.estimate.estimators import resolve_estimator
    from imurig.rig.imu_inputs import load_rig_imus
    from imurig.rig.stream import StreamParams, block_rate_hz, pose_batch

    blocks, _, _ = load_rig_imus(rig, [str(recording)], protocol, ports) if len(rig.sensors) > 1 else \
        _one_sensor(rig, recording, protocol, ports)
    missing = [s for s in rig.sensors if s not in blocks]
    if missing:
        raise InputError(f"{recording}: no port for sensor(s) {', '.join(missing)} of the rig", param="port")
    blocks = calibrate_blocks(rig.calibrations, blocks)
    params = StreamParams(estimator=estimator, bias=BiasSpec.parse(bias, offline=True), joint_heading="offline")
    setups, notes = _bias_setups(blocks, bias)
    notes.append(f"sensor calibration: {describe_rig(rig.calibrations, rig.sensors)}")
    identity = (lambda t: t)
    # (the blocks are corrected already: the rig's tables are not applied again)
    frame = pose_batch(uncalibrated_rig(rig), blocks, params, setups, to_host={s: identity for s in blocks})
    t = frame.t_s
    q_sensor = dict(frame.q_ref_sensor)
    tare_s = None
    if tare_at is not None:
        if tare_at == "auto":
            from imurig.rig.mount_calibration import static_window

            try:
                t0 = static_window(blocks)[0] + 0.5
            except InputError:
                t0 = t[0]
        else:
            t0 = t[0] + float(tare_at)
        if not t[0] <= t0 <= t[-1]:
            raise InputError(f"tare at {t0 - t[0]:g} s is outside the recording (0–{t[-1] - t[0]:.3f} s)",
                             param="tare")
        k = int(np.searchsorted(t, t0))
        # a filter's inclination is gravity's: only its heading is tared (the gyro's is tared fully)
        lead = blocks[rig.sensors[0]]
        q_sensor = tare(rig, q_sensor, k, heading=resolve_estimator(estimator, lead.accel_m_s2 is not None) != "gyro")
        tare_s = float(t[k] - t[0])
    q_body, poses = rig.pose(q_sensor)
    points = rig.traced_paths(poses=poses)
    angles = rig_joint_angles(rig, q_body)
    return RigExport(t - t[0], q_body, q_sensor, points, angles, block_rate_hz(blocks[rig.sensors[0]], estimator),
                     tare_s, tuple(notes))


def _bias_setups(blocks: dict, bias: str) -> tuple[dict, list[str]]:
    """With ``auto``, each sensor's first rest phase; a sensor that has none takes its mean rate over the first
    window where every sensor rests, or no bias (a note says which)."""
    from imurig.rig.mount_calibration import static_window
    from imurig.rig.estimate.bias import BiasSpec, estimate_bias
    from imurig.rig.stream import SensorSetup

    if bias != "auto":
        return {}, []
    setups, notes, window = {}, [], None
    for s, b in blocks.items():
        try:
            estimate_bias(b.t_s, b.gyro_rad_s)
            continue                                   # the stream's own "rest" finds it
        except InputError:
            pass
        if window is None:
            try:
                window = static_window(blocks)
            except InputError:
                window = ()
        if window:
            sel = (b.t_s >= window[0]) & (b.t_s <= window[1])
            value = tuple(float(v) for v in np.nanmean(b.gyro_rad_s[sel], axis=0))   # a dropped row: skipped
            setups[s] = SensorSetup(bias=BiasSpec("fixed", value_rad_s=value))
            notes.append(f"sensor {s}: no rest phase of its own; bias = its mean rate over the common rest "
                         f"{window[0]:.2f}–{window[1]:.2f} s")
        else:
            setups[s] = SensorSetup(bias=BiasSpec("none"))
            notes.append(f"sensor {s}: no rest phase; gyro bias not removed")
    return setups, notes


def _one_sensor(rig: Rig, path, protocol, ports):
    from imurig.drivers.inputs import open_samples

    port = (ports or {}).get(rig.sensors[0])
    block = open_samples(path, protocol, port)
    return {rig.sensors[0]: block}, list(block.notes), str(path)


def write_csv(path: str | Path, rig: Rig, data: RigExport) -> None:
    """The CSV described in the module docstring (full float64 precision)."""
    columns, table = ["t"], [data.t_s[:, None]]
    for b in rig.bodies:
        columns += [f"{b.name}_q{c}" for c in "wxyz"]
        table.append(data.q_ref_body[b.name])
    for name, p in data.points_m.items():
        columns += [f"{name}_{c}" for c in "xyz"]
        table.append(p)
    for child, angles in data.angles_deg.items():
        for a, v in angles.items():
            columns.append(f"{child}_{a}_deg")
            table.append(v[:, None])
    with open(path, "w", newline="") as f:
        f.write(",".join(columns) + "\n")
        np.savetxt(f, np.hstack(table), delimiter=",", fmt="%.17g")


def write_sto(path: str | Path, rig: Rig, data: RigExport) -> None:
    """OpenSim's orientation table (``.sto``, ``DataType=Quaternion``): one ``BODY_imu`` column per sensor."""
    bodies = [b for b in rig.bodies if b.sensor is not None]
    with open(path, "w", newline="") as f:
        f.write(f"DataRate={data.rate_hz:.6f}\nDataType=Quaternion\nversion=3\nOpenSimVersion=4.6\nendheader\n")
        f.write("time\t" + "\t".join(f"{b.name}_imu" for b in bodies) + "\n")
        series = [quat.normalize(data.q_ref_sensor[b.sensor]) for b in bodies]
        for k, t in enumerate(data.t_s):
            cells = [",".join(f"{x:.12g}" for x in q[k]) for q in series]
            f.write(f"{t:.9g}\t" + "\t".join(cells) + "\n")


def write_export(path: str | Path, rig: Rig, data: RigExport) -> None:
    """Write by suffix: ``.csv`` or ``.sto``."""
    suffix = Path(path).suffix.lower()
    if suffix == ".csv":
        write_csv(path, rig, data)
    elif suffix == ".sto":
        write_sto(path, rig, data)
    else:
        raise InputError(f"{path}: export writes {' or '.join(EXPORT_SUFFIXES)}", param="output")


def export_frame(rig: Rig, data: RigExport, end_s: float, trail_s: float):
    """The exported poses from ``end_s - trail_s`` to ``end_s`` (s of the export's time) as a
    :class:`imurig.rig.stream.PoseFrame` a view draws: bodies posed, points traced; no speed, no error (NaN)."""
    from imurig.rig.stream import PoseFrame

    sel = (data.t_s >= end_s - trail_s) & (data.t_s <= end_s)
    q_body, poses = rig.pose({s: q[sel] for s, q in data.q_ref_sensor.items()})
    points = rig.traced_paths(poses=poses)
    n = int(sel.sum())
    zeros = {b.name: np.zeros(n) for b in rig.bodies}
    return PoseFrame(t_s=data.t_s[sel], q_ref_body=q_body, poses=poses, points_m=points, speed_rad_s=zeros,
                     error_rad={b: np.full(n, np.nan) for b in zeros},
                     q_ref_sensor={s: q[sel] for s, q in data.q_ref_sensor.items()})


__all__ = ["EXPORT_SUFFIXES", "RigExport", "export_frame", "export_rig", "tare", "write_csv", "write_export",
           "write_sto"]
