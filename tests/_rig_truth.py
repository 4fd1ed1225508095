"""Known-truth rigs for the rig check: a chain of three bodies posed from BROAD's real optical orientations.

Each body is carried by one BROAD trial's optical orientation (``opt_quat``, the IMU frame in ENU) over the same
50 s: the pelvis by trial 07 (fast rotation), the thigh by trial 02 (slow rotation), the shank by trial 24 (tapping).
Its IMU is that trial's real IMU (``gyro="real"``: the gyro and accelerometer BROAD recorded) or an exact one
(``gyro="truth"``: body rates from the optical orientation, gaps filled by slerp). Secret per body: the rotation
of the marker cluster to the IMU (``q_cluster_sensor``), the lab frame (ENU turned 70° about z), the IMU clock
(``shift_s`` behind the markers), marker noise, dropouts, a gap, and labels with a subject prefix. The rig file
names the markers without the prefix, as a user would.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from _check_helpers import rot, write_c3d, write_samples_csv
from conftest import BROAD
from imurig import quat
from imurig.drivers.broad import read_broad

TRIALS = {"pelvis": "07_undisturbed_fast_rotation_B.hdf5", "thigh": "02_undisturbed_slow_rotation_B.hdf5",
          "shank": "24_disturbed_tapping_A.hdf5"}
SENSORS = {"pelvis": "imu_p", "thigh": "imu_t", "shank": "imu_s"}
PARENTS = {"pelvis": None, "thigh": "pelvis", "shank": "thigh"}
#: secret: the IMU in each marker cluster (rotation vectors, degrees)
MOUNTS_DEG = {"pelvis": [20, -35, 50], "thigh": [-60, 10, 25], "shank": [5, 80, -30]}
#: what the rig file says of each sensor in its anatomical body frame (used for the joint angles only)
BODY_MOUNTS = {"pelvis": "x->y, y->-x", "thigh": "x->x, y->y", "shank": "x->-x, y->-y"}
GEOMETRY_M = {
    "pelvis": np.array([[0.0, 0.0, 0.0], [0.14, 0.0, 0.0], [0.02, 0.10, 0.0], [0.07, 0.05, 0.05]]),
    "thigh": np.array([[0.0, 0.0, 0.0], [0.12, 0.0, 0.0], [0.03, 0.09, 0.0], [0.05, 0.04, 0.06],
                       [0.10, 0.07, 0.02]]),
    "shank": np.array([[0.0, 0.0, 0.0], [0.10, 0.0, 0.0], [0.04, 0.08, 0.0]]),
}
ORIGINS_M = {"pelvis": [1.0, 2.0, 1.0], "thigh": [1.2, 2.0, 0.6], "shank": [1.3, 2.1, 0.2]}
PREFIX = "Subj:"
Q_OMC_ENU = rot([0, 0, 70])


def marker_names(body: str) -> list[str]:
    return [f"{body[0].upper()}{k + 1}" for k in range(len(GEOMETRY_M[body]))]


@dataclass
class RigTruth:
    rig_path: Path
    markers_path: Path
    imu_paths: dict[str, Path]            # sensor -> samples CSV
    t_ref_s: np.ndarray                   # marker clock
    t_imu_s: np.ndarray                   # IMU clock (t_ref_s - shift_s)
    shift_s: float
    q_cluster_sensor: dict[str, np.ndarray]  # by sensor
    q_lab_sensor: dict[str, np.ndarray]      # by sensor, at t_ref_s (truth)
    q_body_sensor: dict[str, np.ndarray]     # by sensor (the rig file's)
    trial_delay_s: float                  # what the gyro of a BROAD trial lags its optics (measured, see the tests)


def _fill(t: np.ndarray, q: np.ndarray) -> np.ndarray:
    ok = np.isfinite(q).all(axis=1)
    if ok.all():
        return q
    s = Slerp(t[ok], Rotation.from_quat(q[ok], scalar_first=True))
    return s(np.clip(t, t[ok][0], t[ok][-1])).as_quat(scalar_first=True)


def _body_rates(t: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Exact-enough body-frame rates of a sampled orientation: central rotation differences (scipy)."""
    r = Rotation.from_quat(q, scalar_first=True)
    w = np.zeros((len(t), 3))
    w[1:-1] = (r[:-2].inv() * r[2:]).as_rotvec() / (t[2:] - t[:-2])[:, None]
    w[0], w[-1] = w[1], w[-2]
    return w


def make_rig_truth(tmp: Path, gyro: str = "real", noise_m: float = 0.0005, dropout: float = 0.03,
                   shift_s: float = 0.6131, t0_s: float = 25.0, t1_s: float = 75.0, seed: int = 12,
                   hinge_shank: bool = True) -> RigTruth:
    tmp.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    t_ref = None
    positions, names = [], []
    imu_paths, q_cs, q_ls, q_bs = {}, {}, {}, {}
    from imurig.rig.model import parse_mount

    for body, trial in TRIALS.items():
        tr = read_broad(BROAD / trial)
        sel = np.flatnonzero(tr.t_s >= t0_s)[:int(round((t1_s - t0_s) * tr.rate_hz))]
        t = tr.t_s[sel] - tr.t_s[sel][0] + t0_s          # every body on the same marker frames
        t_ref = t if t_ref is None else t_ref
        q_enu_sensor = _fill(t, tr.opt_quat[sel])
        s = SENSORS[body]
        q_cs[s] = rot(MOUNTS_DEG[body])
        q_ls[s] = quat.multiply(Q_OMC_ENU, q_enu_sensor)
        q_bs[s] = parse_mount(BODY_MOUNTS[body])
        q_lab_cluster = quat.multiply(q_ls[s], quat.conjugate(q_cs[s]))
        g = GEOMETRY_M[body]
        origin = quat.rotate(Q_OMC_ENU, tr.opt_pos[sel] - np.nanmean(tr.opt_pos[sel], axis=0)) * 0.3 + ORIGINS_M[body]
        origin = np.where(np.isfinite(origin), origin, np.asarray(ORIGINS_M[body]))
        n = len(t)
        pos = origin[:, None, :] + quat.rotate(q_lab_cluster[:, None, :], np.broadcast_to(g, (n, len(g), 3)))
        pos = pos + rng.normal(0.0, noise_m, pos.shape)
        drop = rng.random(pos.shape[:2]) < dropout
        if len(g) == 3:
            drop[:] = rng.random(pos.shape[:2]) < dropout / 10      # a 3-marker cluster loses its frame often
        pos[drop] = np.nan
        positions.append(pos)
        names += [PREFIX + m for m in marker_names(body)]
        if gyro == "real":
            w, acc = tr.block.gyro_rad_s[sel], tr.block.accel_m_s2[sel]
        else:
            w, acc = _body_rates(t, q_enu_sensor), None
        imu_paths[s] = tmp / f"{s}.csv"
        write_samples_csv(imu_paths[s], t - shift_s, w, acc)
    pos = np.concatenate(positions, axis=1)
    pos[len(t_ref) // 3:len(t_ref) // 3 + 40, :4] = np.nan       # the pelvis cluster hidden for 40 frames
    markers_path = tmp / "capture.c3d"
    write_c3d(markers_path, t_ref, pos, names)
    lines = ['name = "leg"']
    for body in TRIALS:
        lines += ["", "[[body]]", f'name = "{body}"']
        if PARENTS[body]:
            lines.append(f'parent = "{PARENTS[body]}"')
        lines += [f'sensor = "{SENSORS[body]}"', "lever_arm_m = [0.0, 0.0, -0.4]", f'mount = "{BODY_MOUNTS[body]}"',
                  "markers = [" + ", ".join(f'"{m}"' for m in marker_names(body)) + "]"]
        if body == "thigh":
            lines.append('angles = "zxy"')
        if body == "shank":
            lines.append("hinge = true" if hinge_shank else 'angles = "zyx"')
    rig_path = tmp / "leg.toml"
    rig_path.write_text("\n".join(lines) + "\n")
    return RigTruth(rig_path, markers_path, imu_paths, t_ref, t_ref - shift_s, shift_s, q_cs, q_ls, q_bs, -0.00416)
