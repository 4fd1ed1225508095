"""A known-truth hinge: BROAD trial 07's real IMU on a thigh, and a shank hinged to it about a secret axis.

The parent's orientation is the trial's optical orientation (``opt_quat``), its gyro and accelerometer the trial's
own. The child turns about the hinge axis ``h`` (the same in both body frames) by a flexion profile that is zero
during the trial's initial rest (the static pose) and swings up to 70° in the movement; its gyro is exact plus
noise, its accelerometer gravity in its frame (the sensor near the joint). Both sensors sit in their bodies at
secret mounts.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from _check_helpers import rot
from conftest import BROAD
from imurig import quat
from imurig.drivers.broad import read_broad
from imurig.drivers.sample import SampleBlock

HINGE_AXIS = np.array([0.0, 0.0, 1.0])
MOUNT_PARENT = rot([15, -40, 70])          # q_body_sensor, secret
MOUNT_CHILD = rot([-80, 20, 10])


@dataclass
class HingeTruth:
    blocks: dict[str, SampleBlock]
    q_body_sensor: dict[str, np.ndarray]
    pose: np.ndarray                        # both bodies' orientation in the static pose (θ = 0)
    j_sensor: dict[str, np.ndarray]         # the hinge axis in each sensor frame


def make_hinge_truth(seed: int = 3, t0_s: float = 5.0, t1_s: float = 80.0, real_parent: bool = True) -> HingeTruth:
    """``real_parent``: the parent's IMU is the trial's own (gyro and accelerometer); else exact rates from the
    optical orientation plus noise, and gravity (so that the IMUs agree with the truth to the noise)."""
    tr = read_broad(BROAD / "07_undisturbed_fast_rotation_B.hdf5")
    sel = (tr.t_s >= t0_s) & (tr.t_s < t1_s)
    t = tr.t_s[sel]
    q = tr.opt_quat[sel]
    ok = np.isfinite(q).all(axis=1)
    q = Slerp(t[ok], Rotation.from_quat(q[ok], scalar_first=True))(np.clip(t, t[ok][0], t[ok][-1]))
    q_ref_sensor_p = q.as_quat(scalar_first=True)
    q_ref_body_p = quat.multiply(q_ref_sensor_p, quat.conjugate(MOUNT_PARENT))
    rng = np.random.default_rng(seed)
    move = np.clip((t - 30.0) / 3.0, 0.0, 1.0)               # flexion starts at 30 s, after the rest
    theta = move * np.radians(35.0) * (1.0 - np.cos(2 * np.pi * 0.6 * (t - 30.0))) \
        + move * np.radians(8.0) * np.sin(2 * np.pi * 1.7 * (t - 30.0) + 1.0)
    dtheta = np.gradient(theta, t)
    q_pc = quat.from_rotvec(theta[:, None] * HINGE_AXIS)
    q_ref_body_c = quat.multiply(q_ref_body_p, q_pc)
    q_ref_sensor_c = quat.multiply(q_ref_body_c, MOUNT_CHILD)
    if real_parent:
        w_p, acc_p = tr.block.gyro_rad_s[sel], tr.block.accel_m_s2[sel]
    else:
        from _rig_truth import _body_rates

        w_p = _body_rates(t, q_ref_sensor_p) + rng.normal(0, 0.005, (len(t), 3))
        acc_p = quat.rotate(quat.conjugate(q_ref_sensor_p), np.array([0.0, 0.0, 9.81]))
    w_body_p = quat.rotate(MOUNT_PARENT, w_p)
    w_body_c = quat.rotate(quat.conjugate(q_pc), w_body_p) + dtheta[:, None] * HINGE_AXIS
    w_c = quat.rotate(quat.conjugate(MOUNT_CHILD), w_body_c) + rng.normal(0, 0.005, (len(t), 3))
    acc_c = quat.rotate(quat.conjugate(q_ref_sensor_c), np.array([0.0, 0.0, 9.81])) + rng.normal(0, 0.02, (len(t), 3))
    blocks = {"thigh": SampleBlock(t_s=t, gyro_rad_s=w_p, accel_m_s2=acc_p),
              "shank": SampleBlock(t_s=t, gyro_rad_s=w_c, accel_m_s2=acc_c)}
    rest = t < 25.0
    pose = quat.normalize(np.mean(q_ref_body_p[rest] * np.sign(q_ref_body_p[rest] @ q_ref_body_p[0])[:, None],
                                  axis=0))
    return HingeTruth(blocks, {"thigh": MOUNT_PARENT, "shank": MOUNT_CHILD}, pose,
                      {"thigh": quat.rotate(quat.conjugate(MOUNT_PARENT), HINGE_AXIS),
                       "shank": quat.rotate(quat.conjugate(MOUNT_CHILD), HINGE_AXIS)})


def rig_text(truth: HingeTruth, prior_parent: np.ndarray, prior_child: np.ndarray) -> str:
    pose = ", ".join(f"{x:.12f}" for x in truth.pose)

    def q(v):
        return ", ".join(f"{x:.12f}" for x in v)
    return f"""name = "leg"

[[body]]
name = "thigh"
sensor = "thigh"
q_body_sensor = [{q(prior_parent)}]
pose = [{pose}]
points = {{ knee = [0.0, -0.4, 0.0] }}

[[body]]
name = "shank"
parent = "thigh"
sensor = "shank"
lever_arm_m = [0.0, -0.4, 0.0]
q_body_sensor = [{q(prior_child)}]
hinge = true
pose = [{pose}]
"""
