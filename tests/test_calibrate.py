"""Sensor-to-segment calibration: a known-truth hinge, the rig file it writes, and qmt's Olsson estimate on the
knees and elbows of the bundled full-body recording."""
from __future__ import annotations

import time

import numpy as np
import pytest

from _check_helpers import rot
from _hinge_truth import make_hinge_truth, rig_text
from conftest import REPLAY_LOGS
from imurig import quat
from imurig.rig.mount_calibration import axis_angle_deg, calibrate, hinge_axes
from imurig.rig.model import dump_rig, load_rig, rig_from_dict

FULL_BODY = REPLAY_LOGS / "full_body_xsens.mcap"
FULL_BODY_RIG = REPLAY_LOGS / "full_body.toml"
KNEES_ELBOWS = ("lower_leg_left", "lower_leg_right", "forearm_left", "forearm_right")


@pytest.fixture(scope="module")
def hinge():
    return make_hinge_truth()


def test_hinge_axes_recover_a_known_axis_within_a_degree(hinge):
    wp, wc = hinge.blocks["thigh"].gyro_rad_s, hinge.blocks["shank"].gyro_rad_s
    gyro_only = hinge_axes(wp, wc)
    with_acc = hinge_axes(wp, wc, hinge.blocks["thigh"].accel_m_s2, hinge.blocks["shank"].accel_m_s2)
    for fit in (gyro_only, with_acc):
        assert axis_angle_deg(fit.j_parent, hinge.j_sensor["thigh"]) < 1.0
        assert axis_angle_deg(fit.j_child, hinge.j_sensor["shank"]) < 1.0
        assert fit.residual_rad_s < 0.05                  # an exact hinge: the constraint holds to the noise
    # with the accelerometers both axes point the same physical way
    assert with_acc.with_accel
    world_p = quat.rotate(hinge.q_body_sensor["thigh"], with_acc.j_parent)
    world_c = quat.rotate(hinge.q_body_sensor["shank"], with_acc.j_child)
    assert np.dot(world_p, world_c) > 0.999


def test_calibrate_static_pose_and_hinge_write_a_rig_that_loads(hinge, tmp_path):
    """From priors 25-40° off, the static pose (the trial's rest) and the hinge recover both mounts within 1°."""
    prior_p = quat.multiply(rot([20, -10, 25]), hinge.q_body_sensor["thigh"])
    prior_c = quat.multiply(rot([-15, 30, 5]), hinge.q_body_sensor["shank"])
    text = rig_text(hinge, prior_p, prior_c)
    src = tmp_path / "leg.toml"
    src.write_text(text)
    rig = load_rig(src)
    assert np.allclose(rig.body("thigh").q_ref_body_pose, hinge.pose)
    cal = calibrate(rig, hinge.blocks)
    assert cal.static_window_s[0] < 6.0 and 10.0 < cal.static_window_s[1] < 31.0     # the trial's initial rest
    assert not cal.warnings
    for body in ("thigh", "shank"):
        c = cal.bodies[body]
        assert c.method == "static+hinge"
        err = np.degrees(quat.angle_between_rad(c.q_body_sensor, hinge.q_body_sensor[body]))
        assert err < 1.0, (body, err)
        assert c.change_deg > 20.0
        assert axis_angle_deg(c.hinge_axis_sensor, hinge.j_sensor[body]) < 1.0
    out = tmp_path / "calibrated.toml"
    out.write_text(dump_rig(cal.rig, "calibrated by a test"))
    again = load_rig(out)                          # what live, replay and check take
    for b, c in zip(again.bodies, cal.rig.bodies):
        assert b.name == c.name and b.hinge == c.hinge and np.allclose(b.q_body_sensor, c.q_body_sensor, atol=1e-12)
        assert np.allclose(b.q_ref_body_pose, c.q_ref_body_pose) and b.points.keys() == c.points.keys()
    # the static pose alone fixes inclination only: the heading about the vertical stays the prior's
    static = calibrate(rig, hinge.blocks, hinges=False).bodies["thigh"]
    assert static.method == "static"
    up = quat.rotate(quat.conjugate(hinge.pose), [0.0, 0.0, 1.0])
    assert np.degrees(np.arccos(np.clip(np.dot(quat.rotate(static.q_body_sensor, static.up_sensor), up), -1, 1))) < 1e-5


def test_dump_rig_round_trips_the_bundled_full_body_rig():
    rig = load_rig(FULL_BODY_RIG)
    import tomllib

    again = rig_from_dict(tomllib.loads(dump_rig(rig)))
    assert [b.name for b in again.bodies] == [b.name for b in rig.bodies]
    for a, b in zip(again.bodies, rig.bodies):
        assert (a.parent, a.sensor, a.angles, a.hinge) == (b.parent, b.sensor, b.angles, b.hinge)
        assert np.allclose(a.q_body_sensor, b.q_body_sensor) and np.allclose(a.lever_arm_m, b.lever_arm_m)


def test_knees_and_elbows_agree_with_qmt_olsson():
    """The same data, the same cost family: imurig's axes against ``qmt.jointAxisEstHingeOlsson`` (default
    settings) on the bundled full-body recording, within 2° each; both times printed."""
    qmt = pytest.importorskip("qmt", reason="qmt (extra 'peers') is needed for the comparison")
    from imurig.rig.imu_inputs import load_rig_imus

    rig = load_rig(FULL_BODY_RIG)
    blocks, _, _ = load_rig_imus(rig, [str(FULL_BODY)])
    for child in KNEES_ELBOWS:
        parent = rig.body(child).parent
        bp, bc = blocks[parent], blocks[child]

        def on(v):
            return np.column_stack([np.interp(bp.t_s, bc.t_s, v[:, k]) for k in range(3)])

        t0 = time.perf_counter()
        ours = hinge_axes(bp.gyro_rad_s, on(bc.gyro_rad_s), bp.accel_m_s2, on(bc.accel_m_s2))
        t_ours = time.perf_counter() - t0
        t0 = time.perf_counter()
        j1, j2 = qmt.jointAxisEstHingeOlsson(bp.accel_m_s2, on(bc.accel_m_s2), bp.gyro_rad_s, on(bc.gyro_rad_s),
                                             estSettings={"quiet": True, "x0": np.zeros((4, 1))})
        t_qmt = time.perf_counter() - t0
        d_parent, d_child = axis_angle_deg(ours.j_parent, j1.ravel()), axis_angle_deg(ours.j_child, j2.ravel())
        print(f"{parent}/{child}: imurig vs qmt {d_parent:.2f}° (parent), {d_child:.2f}° (child); "
              f"imurig {t_ours:.2f} s, qmt {t_qmt:.2f} s")
        assert d_parent < 2.0 and d_child < 2.0, (child, d_parent, d_child)
