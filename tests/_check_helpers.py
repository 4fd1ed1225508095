"""Synthetic marker captures made from a real BROAD trial, for the alignment and check tests.

A cluster of rigid markers is carried by the trial's optical orientation, with a known lab frame (``q_omc_enu``),
a known sensor-to-cluster mount (``q_cluster_sensor``), marker noise, dropouts and a known time shift.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from conftest import BROAD
from imurig import quat
from imurig.drivers.broad import read_broad

TRIAL07 = BROAD / "07_undisturbed_fast_rotation_B.hdf5"

# Cluster coordinates (m): p1 at the origin, p2 on x, p3 in the xy plane (so the first three define the frame).
GEOMETRY_M = np.array([[0.0, 0.0, 0.0], [0.12, 0.0, 0.0], [0.03, 0.09, 0.0], [0.05, 0.04, 0.06],
                       [0.10, 0.07, 0.02]])
MARKER_NAMES = ("M1", "M2", "M3", "M4", "M5")


def rot(rotvec_deg) -> np.ndarray:
    return Rotation.from_rotvec(np.radians(rotvec_deg)).as_quat(scalar_first=True)


@dataclass
class Synthetic:
    t_ref_s: np.ndarray          # marker clock
    positions_m: np.ndarray      # (N, M, 3)
    t_imu_s: np.ndarray          # IMU clock
    gyro_rad_s: np.ndarray
    accel_m_s2: np.ndarray
    q_enu_sensor: np.ndarray     # the trial's optical reference at the same samples
    movement: np.ndarray
    shift_s: float
    q_omc_enu: np.ndarray
    q_cluster_sensor: np.ndarray


def make_synthetic(t0_s: float = 25.0, t1_s: float = 75.0, shift_s: float = 0.8373,
                   q_omc_enu=None, q_cluster_sensor=None, noise_m: float = 0.0005, dropout: float = 0.03,
                   seed: int = 6, trial: Path = TRIAL07) -> Synthetic:
    """Markers on the reference clock (the trial's own times), the IMU on a clock ``shift_s`` behind it."""
    q_omc_enu = rot([0, 0, 70]) if q_omc_enu is None else q_omc_enu
    q_cluster_sensor = rot([20, -35, 50]) if q_cluster_sensor is None else q_cluster_sensor
    tr = read_broad(trial)
    sel = (tr.t_s >= t0_s) & (tr.t_s < t1_s)
    q_enu_sensor = tr.opt_quat[sel]
    q_omc_cluster = quat.multiply(quat.multiply(q_omc_enu, q_enu_sensor), quat.conjugate(q_cluster_sensor))
    origin = quat.rotate(q_omc_enu, tr.opt_pos[sel]) + np.array([1.0, 2.0, 0.5])
    n = len(q_omc_cluster)
    pos = origin[:, None, :] + quat.rotate(q_omc_cluster[:, None, :], np.broadcast_to(GEOMETRY_M, (n, 5, 3)))
    rng = np.random.default_rng(seed)
    pos = pos + rng.normal(0.0, noise_m, pos.shape)
    drop = rng.random((n, 5)) < dropout
    pos[drop] = np.nan
    pos[n // 3:n // 3 + 40, 1:4] = np.nan       # a gap: only two markers visible for 40 frames
    t = tr.t_s[sel]
    return Synthetic(t, pos, t - shift_s, tr.block.gyro_rad_s[sel], tr.block.accel_m_s2[sel], q_enu_sensor,
                     tr.movement[sel], shift_s, q_omc_enu, q_cluster_sensor)


def write_c3d(path: Path, t_s: np.ndarray, positions_m: np.ndarray, names=MARKER_NAMES) -> None:
    """Write markers to a C3D file with ezc3d, in mm; frame times are ``first_frame / rate``."""
    import ezc3d

    rate_hz = 1.0 / np.median(np.diff(t_s))
    c = ezc3d.c3d()
    c["parameters"]["POINT"]["RATE"]["value"] = [rate_hz]
    c["parameters"]["POINT"]["LABELS"]["value"] = tuple(names)
    c["parameters"]["POINT"]["UNITS"]["value"] = ["mm"]
    pts = np.ones((4, positions_m.shape[1], positions_m.shape[0]))
    pts[:3] = np.transpose(positions_m * 1e3, (2, 1, 0))
    c["data"]["points"] = pts
    c.write(str(path))
    first = round(t_s[0] * rate_hz)
    if first:
        # ezc3d numbers frames from 0 on write; put the capture's first frame in the header.
        d = ezc3d.c3d(str(path))
        d["header"]["points"]["first_frame"] = first
        d.write(str(path))


def write_samples_csv(path: Path, t_s: np.ndarray, gyro: np.ndarray, accel: np.ndarray | None = None) -> None:
    cols = [t_s[:, None], gyro] + ([accel] if accel is not None else [])
    header = "t,gx,gy,gz" + (",ax,ay,az" if accel is not None else "")
    np.savetxt(path, np.hstack(cols), delimiter=",", header=header, comments="", fmt="%.17g")
