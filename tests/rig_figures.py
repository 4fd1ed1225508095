"""The figures of docs/check.md for the rig check, calibration and export, printed (a script, not a test).

    python tests/rig_figures.py
"""
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _check_helpers import rot  # noqa: E402
from _hinge_truth import make_hinge_truth, rig_text  # noqa: E402
from _rig_truth import make_rig_truth  # noqa: E402
from imurig import quat  # noqa: E402
from imurig.rig.mount_calibration import axis_angle_deg, calibrate, hinge_axes  # noqa: E402
from imurig.rig.check.rig_check import check_rig  # noqa: E402
from imurig.rig.check.sensor_check import CheckParams  # noqa: E402
from imurig.rig.imu_inputs import load_rig_imus  # noqa: E402
from imurig.rig.model import load_rig  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
TMP = Path(tempfile.mkdtemp(prefix="rig_figures_"))


def angle_deg(a, b) -> float:
    return float(np.degrees(quat.angle_between_rad(a, b)))


def items(truth) -> list[str]:
    return [f"{s}={p}" for s, p in truth.imu_paths.items()]


# the known-truth rig
shifted, unshifted = make_rig_truth(TMP / "shifted"), make_rig_truth(TMP / "unshifted", shift_s=0.0)
rig = load_rig(shifted.rig_path)
t0 = time.perf_counter()
m = check_rig(rig, items(shifted), shifted.markers_path, CheckParams()).metrics
print(f"rig check (3 bodies, gyro vqf fusion): {time.perf_counter() - t0:.2f} s")
m0 = check_rig(rig, items(unshifted), unshifted.markers_path, CheckParams(estimators=("gyro",))).metrics
residual = m["time_offset_s"] - shifted.shift_s - m0["time_offset_s"]
print(f"offset {m['time_offset_s'] * 1e3:.3f} ms, unshifted {m0['time_offset_s'] * 1e3:.3f} ms, "
      f"shift {shifted.shift_s * 1e3:.1f} ms, residual {residual * 1e3:.4f} ms")
for b, x in m["bodies"].items():
    errors = " ".join(f"{n} {e['rmse_total_deg']:.2f}/{e['rmse_heading_deg']:.2f}/{e['rmse_inclination_deg']:.2f}"
                      for n, e in x["estimators"].items())
    print(f"{b}: mount error {angle_deg(x['q_cluster_sensor'], shifted.q_cluster_sensor[x['sensor']]):.3f}°, "
          f"offset {x['time_offset_s'] * 1e3:.2f} ms, RMSE total/heading/inclination {errors}")
for n, e in m["estimators"].items():
    print(n, "joints", {c: (round(j["rmse_deg"], 2), {k: round(v, 2) for k, v in j["angle_rmse_deg"].items()})
                        for c, j in e["joints"].items()})

# the known-truth hinge
h = make_hinge_truth()
wp, wc = h.blocks["thigh"].gyro_rad_s, h.blocks["shank"].gyro_rad_s
for acc in (False, True):
    f = hinge_axes(wp, wc, h.blocks["thigh"].accel_m_s2 if acc else None, h.blocks["shank"].accel_m_s2 if acc else None)
    print(f"hinge axis error ({'gyro + accelerometer' if acc else 'gyro'}): "
          f"{axis_angle_deg(f.j_parent, h.j_sensor['thigh']):.3f}° / "
          f"{axis_angle_deg(f.j_child, h.j_sensor['shank']):.3f}°")
(TMP / "leg.toml").write_text(rig_text(h, quat.multiply(rot([20, -10, 25]), h.q_body_sensor["thigh"]),
                                       quat.multiply(rot([-15, 30, 5]), h.q_body_sensor["shank"])))
cal = calibrate(load_rig(TMP / "leg.toml"), h.blocks)
for b, c in cal.bodies.items():
    print(f"calibrated mount {b} ({c.method}): error {angle_deg(c.q_body_sensor, h.q_body_sensor[b]):.3f}°, "
          f"changed {c.change_deg:.1f}° from the prior")

# qmt's Olsson estimate on the knees and elbows of the bundled full-body recording
import qmt  # noqa: E402

body = load_rig(ROOT / "replay_logs" / "full_body.toml")
blocks, _, _ = load_rig_imus(body, [str(ROOT / "replay_logs" / "full_body_xsens.mcap")])
for child in ("lower_leg_left", "lower_leg_right", "forearm_left", "forearm_right"):
    bp, bc = blocks[body.body(child).parent], blocks[child]

    def on(v):
        return np.column_stack([np.interp(bp.t_s, bc.t_s, v[:, k]) for k in range(3)])

    t0 = time.perf_counter()
    ours = hinge_axes(bp.gyro_rad_s, on(bc.gyro_rad_s), bp.accel_m_s2, on(bc.accel_m_s2))
    t1 = time.perf_counter()
    j1, j2 = qmt.jointAxisEstHingeOlsson(bp.accel_m_s2, on(bc.accel_m_s2), bp.gyro_rad_s, on(bc.gyro_rad_s),
                                         estSettings={"quiet": True, "x0": np.zeros((4, 1))})
    t2 = time.perf_counter()
    print(f"{child}: imurig vs qmt {axis_angle_deg(ours.j_parent, j1.ravel()):.2f}° / "
          f"{axis_angle_deg(ours.j_child, j2.ravel()):.2f}°; imurig {t1 - t0:.2f} s, qmt {t2 - t1:.2f} s")
