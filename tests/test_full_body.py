"""The bundled full-body recording (qmt's 16-IMU example re-encoded as 16 Xsens ports) with its rig file."""
from __future__ import annotations

import numpy as np

from conftest import REPLAY_LOGS
from imurig import quat
from imurig.rig.imu_inputs import load_rig_imus
from imurig.rig.model import load_rig
from imurig.rig.stream import StreamParams, pose_batch

FULL_BODY = REPLAY_LOGS / "full_body_xsens.mcap"
FULL_BODY_RIG = REPLAY_LOGS / "full_body.toml"


def test_full_body_starts_standing_in_its_calibration_pose():
    """The rig file states the standing pose, so the gyro estimator starts each body there: at the first pose every
    body is in it, and a second later (still standing) the head is above the hip and the toes below the knees."""
    rig = load_rig(FULL_BODY_RIG)
    assert len(rig.bodies) == 16 and all(b.pose_given for b in rig.bodies)
    blocks, notes, _ = load_rig_imus(rig, [str(FULL_BODY)])
    assert set(blocks) == set(rig.sensors) and all(len(b) == 7500 for b in blocks.values())
    frame = pose_batch(rig, blocks, StreamParams(), to_host={s: (lambda t: t) for s in blocks})
    for b in rig.bodies:
        assert np.degrees(quat.angle_between_rad(frame.q_ref_body[b.name][0], b.q_ref_body_pose)) < 0.5, b.name
    k = int(np.searchsorted(frame.t_s - frame.t_s[0], 1.0))
    z = {name: p[k, 2] for name, p in frame.points_m.items()}
    hip_z = frame.poses["hip"][k, 2, 3]
    assert z["head_top"] > hip_z + 0.6
    assert z["toe_left"] < z["knee_left"] - 0.3 and z["toe_right"] < z["knee_right"] - 0.3
    assert z["knee_left"] < hip_z - 0.3
