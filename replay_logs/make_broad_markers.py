#!/usr/bin/env python3
"""Make a marker capture (C3D) from a BROAD trial's optical pose, for scoring and replaying the bundled recording
against markers.

BROAD gives the optical rigid body's orientation (``opt_quat``, the IMU frame in ENU) and position (``opt_pos``),
not the markers themselves. This puts four markers on that rigid body (a cluster that is not the IMU's frame: it
is turned by ``CLUSTER_SENSOR_DEG`` from it), in a lab frame turned ``LAB_HEADING_DEG`` about the vertical from ENU,
adds 0.3 mm of noise, keeps every third frame (95.2 Hz) of ``--from``..``--to`` s, and numbers the frames from 0 as a
motion-capture system would: its clock is not the IMU's (the bundled recording's device clock starts 100 s in, so
the two are 125 s apart for the default window). Tracking gaps (NaN in ``opt_quat``) stay gaps.

    python replay_logs/make_broad_markers.py replay_logs/broad/07_undisturbed_fast_rotation_B.hdf5 \\
        replay_logs/broad07_markers.c3d
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import h5py
import numpy as np
from scipy.spatial.transform import Rotation

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from imurig import quat  # noqa: E402

#: the cluster in its own frame (mm): the first three span it, the fourth is off its plane
CLUSTER_MM = np.array([[0.0, 0.0, 0.0], [110.0, 0.0, 0.0], [25.0, 85.0, 0.0], [60.0, 35.0, 55.0]])
NAMES = ("C1", "C2", "C3", "C4")
LAB_HEADING_DEG = 70.0
CLUSTER_SENSOR_DEG = (20.0, -35.0, 50.0)      # rotation vector of q_cluster_sensor, deg
LAB_ORIGIN_MM = np.array([1200.0, -800.0, 950.0])
NOISE_MM = 0.3
EVERY = 3


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("trial", type=Path)
    ap.add_argument("out", type=Path)
    ap.add_argument("--from", dest="t0", type=float, default=25.0, help="first second of the trial (default 25)")
    ap.add_argument("--to", dest="t1", type=float, default=85.0, help="last second (default 85)")
    args = ap.parse_args(argv)
    import ezc3d

    with h5py.File(args.trial, "r") as f:
        rate_hz = float(f.attrs["sampling_rate"])
        q_enu_imu = np.asarray(f["opt_quat"], dtype=np.float64)
        pos_m = np.asarray(f["opt_pos"], dtype=np.float64)
    rows = np.arange(int(np.ceil(args.t0 * rate_hz)), int(np.floor(args.t1 * rate_hz)), EVERY)
    q_lab_enu = Rotation.from_euler("z", LAB_HEADING_DEG, degrees=True).as_quat(scalar_first=True)
    q_cluster_sensor = Rotation.from_rotvec(CLUSTER_SENSOR_DEG, degrees=True).as_quat(scalar_first=True)
    q_lab_cluster = quat.multiply(quat.multiply(q_lab_enu, q_enu_imu[rows]), quat.conjugate(q_cluster_sensor))
    origin_mm = quat.rotate(q_lab_enu, pos_m[rows] * 1e3) + LAB_ORIGIN_MM
    n = len(rows)
    markers = origin_mm[:, None, :] + quat.rotate(q_lab_cluster[:, None, :], np.broadcast_to(CLUSTER_MM, (n, 4, 3)))
    markers += np.random.default_rng(7).normal(0.0, NOISE_MM, markers.shape)
    c = ezc3d.c3d()
    c["parameters"]["POINT"]["RATE"]["value"] = [rate_hz / EVERY]
    c["parameters"]["POINT"]["LABELS"]["value"] = NAMES
    c["parameters"]["POINT"]["UNITS"]["value"] = ["mm"]
    pts = np.ones((4, 4, n))
    pts[:3] = np.transpose(markers, (2, 1, 0))
    c["data"]["points"] = pts
    c.write(str(args.out))
    print(f"{args.out}: {n} frames of {len(NAMES)} markers at {rate_hz / EVERY:.3f} Hz, trial {args.t0:g}-"
          f"{args.t1:g} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
