"""Tare: the current orientation of every body becomes its rig-file pose (full, or heading only), on the bundled
recordings, checked against the same stream without the tare."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from _view_helpers import replay_stream
from conftest import BUNDLED_LOG, ROOT
from imurig import quat
from imurig.rig.check import metrics
from imurig.rig.model import Body, Rig, load_rig, parse_mount
from imurig.rig.stream import rig_pose

ARM_PAIR = ROOT / "replay_logs" / "arm_pair_xsens.mcap"
ARM_RIG = ROOT / "replay_logs" / "arm_pair.toml"


@dataclass(frozen=True)
class PosedBody(Body):
    """A body with the rig-file calibration pose that issue 12 adds to ``Body`` (``q_ref_body_pose``)."""

    q_ref_body_pose: np.ndarray = None


def _frames_until(stream, t_s: float, step_s: float = 0.5):
    """Frames of a paused replay advanced to ``t_s`` in ``step_s`` steps."""
    out = []
    k = 1
    while k * step_s <= t_s + 1e-9:
        stream.replay.clock.seek(k * step_s)
        out.append(stream.step())
        k += 1
    return out


def _cat(frames, body):
    return np.vstack([f.q_ref_body[body] for f in frames if len(f)])


def _posed_rig() -> tuple[Rig, np.ndarray]:
    """One sensor under a mount, with a pose that is not identity."""
    pose = quat.from_rotvec(np.radians([20.0, -35.0, 110.0]))
    body = PosedBody("stick", None, "ttyUSB0", np.zeros(3), parse_mount("x->y, y->-x"),
                     {"tip": np.array([0.4, 0.0, 0.0])}, q_ref_body_pose=pose)
    return Rig((body,), name="posed"), pose


def test_a_full_tare_puts_the_body_at_its_rig_pose_and_turns_what_follows_rigidly():
    rig, pose = _posed_rig()
    tared, _ = replay_stream(BUNDLED_LOG, rig)
    plain, _ = replay_stream(BUNDLED_LOG, rig)
    assert tared.tare() == {} and tared.tared == ""          # nothing posed yet: nothing to tare
    before = _frames_until(tared, 30.0)
    _frames_until(plain, 30.0)
    turns = tared.tare()
    assert set(turns) == {"ttyUSB0"} and tared.tared == "full"
    c = turns["ttyUSB0"]
    shown = _cat(before, "stick")[-1]
    # The newest orientation shown becomes the pose: C ⊗ q_ref_sensor ⊗ q_body_sensor⁻¹ = pose.
    q_sensor = quat.multiply(shown, rig.bodies[0].q_body_sensor)
    now = quat.multiply(quat.multiply(c, q_sensor), quat.conjugate(rig.bodies[0].q_body_sensor))
    assert np.degrees(quat.angle_between_rad(now, pose)) < 1e-9
    after, plain_after = [], []
    for k in range(31, 61):
        for stream, out in ((tared, after), (plain, plain_after)):
            stream.replay.clock.seek(k * 1.0)
            out.append(stream.step())
    q_tared, q_plain = _cat(after, "stick"), _cat(plain_after, "stick")
    assert len(q_tared) == len(q_plain) > 8000
    # Everything after is the untared motion turned by C in the reference frame, which is a rotation of the
    # reference frame, not of the body: q_body ← C ⊗ q_body.
    np.testing.assert_allclose(quat.canonical(q_tared), quat.canonical(quat.multiply(c, q_plain)), atol=1e-12)
    assert np.degrees(quat.angle_between_rad(q_tared[0], pose)) < 5.0    # one sample after the tare: near the pose
    # The traced point follows the tared body.
    tip = np.vstack([f.points_m["tip"] for f in after if len(f)])
    np.testing.assert_allclose(tip, quat.rotate(q_tared, [0.4, 0.0, 0.0]), atol=1e-12)


def test_a_heading_tare_sets_the_heading_and_keeps_the_inclination():
    rig, pose = _posed_rig()
    stream, _ = replay_stream(BUNDLED_LOG, rig)
    shown = _cat(_frames_until(stream, 40.0), "stick")[-1]
    c = stream.tare(heading_only=True)["ttyUSB0"]
    assert abs(c[1]) < 1e-12 and abs(c[2]) < 1e-12 and stream.tared == "heading"    # a turn about world z only
    now = quat.multiply(c, shown)
    before = metrics.error_angles(shown[None], pose[None])
    after = metrics.error_angles(now[None], pose[None])
    assert np.degrees(before.heading_rad[0]) > 1.0                  # there was a heading to reset
    assert np.degrees(after.heading_rad[0]) < 1e-9                  # the pose's heading now
    assert abs(after.inclination_rad[0] - before.inclination_rad[0]) < 1e-12   # the tilt is the body's own
    # the z turn is the best one: any other turn about z leaves a larger angle to the pose
    for dpsi in (-0.01, 0.01):
        other = quat.multiply(quat.from_axis_angle(np.array([0.0, 0.0, 1.0]), dpsi), now)
        assert quat.angle_between_rad(other, pose) > quat.angle_between_rad(now, pose)


def test_a_heading_tare_after_a_full_one_keeps_its_tilt_and_a_tare_survives_a_seek():
    rig, pose = _posed_rig()
    stream, _ = replay_stream(BUNDLED_LOG, rig)
    frames = _frames_until(stream, 20.0)
    full = stream.tare()["ttyUSB0"]
    again = stream.tare(heading_only=True)["ttyUSB0"]     # the body is at its pose: nothing more to turn
    np.testing.assert_allclose(quat.canonical(again), quat.canonical(full), atol=1e-12)
    stream.replay.clock.seek(25.0)
    ahead = stream.step()
    stream.seek(0.0)                                       # start over: the estimates repeat, the tare stays
    stream.replay.clock.seek(25.0)
    redo = stream.step()
    assert redo.restart and len(redo) > len(ahead)
    n = len(ahead)
    np.testing.assert_allclose(redo.q_ref_body["stick"][-n:], ahead.q_ref_body["stick"], atol=1e-12)
    assert len(frames)


def test_a_rig_without_poses_tares_to_identity():
    assert np.array_equal(rig_pose(Body("b", None, "s", np.zeros(3), quat.IDENTITY)), quat.IDENTITY)
    assert np.array_equal(rig_pose(_posed_rig()[0].bodies[0]), _posed_rig()[1])


def test_a_tare_of_a_rig_puts_every_sensor_body_at_its_pose():
    """The bundled arm pair: both IMU bodies at identity (the rig file gives no pose), the hand rigid to the
    forearm, the traced points where the straight arm puts them."""
    rig = load_rig(ARM_RIG)
    stream, _ = replay_stream(ARM_PAIR, rig, {"ttyUSB0": "ttyUSB0", "ttyUSB1": "ttyUSB1"})
    _frames_until(stream, 20.0)
    turns = stream.tare()
    assert set(turns) == {"ttyUSB0", "ttyUSB1"}
    stream.replay.clock.seek(20.01)
    f = stream.step()
    assert len(f)
    for body in ("upper_arm", "forearm", "hand"):
        assert np.degrees(quat.angle_between_rad(f.q_ref_body[body][0], quat.IDENTITY)) < 3.0
    np.testing.assert_allclose(f.q_ref_body["hand"], f.q_ref_body["forearm"], atol=1e-15)
    straight = np.array([0.3 + 0.25 + 0.15, 0.0, 0.0])
    assert np.linalg.norm(f.points_m["fingertip"][0] - straight) < 0.05


def test_twist_z_is_the_twist_about_z():
    rng = np.random.default_rng(3)
    for q in quat.normalize(rng.normal(size=(50, 4))):
        h = quat.twist_z(q)
        assert abs(np.linalg.norm(h) - 1.0) < 1e-12 and h[1] == h[2] == 0.0
        rest = quat.multiply(quat.conjugate(h), q)         # what is left turns about a horizontal axis
        assert abs(quat.canonical(rest)[3]) < 1e-12
    qs = quat.normalize(rng.normal(size=(7, 3, 4)))           # batches give what one at a time gives
    assert np.allclose(quat.twist_z(qs), np.array([[quat.twist_z(q) for q in row] for row in qs]), atol=0)
    assert np.array_equal(quat.twist_z(np.array([0.0, 1.0, 0.0, 0.0])), quat.IDENTITY)   # a pure tilt: no heading
