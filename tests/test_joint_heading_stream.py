"""The joint heading in the rig pipeline: the rig file's keys, the plan, live ≡ batch, and what it fixes.

The known truth is tests/_hinge_truth.py: BROAD trial 07's real IMU on a thigh and a shank hinged to it (its gyro
and accelerometer simulated from the kinematics), each at a secret mount; here the rig file gives the true mounts
and the hinge axis, as a calibrated rig would.
"""
from __future__ import annotations

import numpy as np
import pytest

from _hinge_truth import HINGE_AXIS, make_hinge_truth
from imurig import quat
from imurig.errors import InputError
from imurig.rig.estimate.bias import BiasSpec
from imurig.rig.heading_plan import heading_plan
from imurig.rig.joints import joint_rotation, rig_joint_angles
from imurig.rig.model import dump_rig, rig_from_text
from imurig.rig.stream import RigStream, SensorSetup, StreamParams, pose_batch


def _q(v) -> str:
    return ", ".join(f"{x:.12f}" for x in v)


def _rig_text(truth, *, hinge_axis: bool = True, heading: str | None = None, pose: bool = True,
              pose_q: np.ndarray | None = None) -> str:
    axis = f"hinge_axis = [{_q(HINGE_AXIS)}]\n" if hinge_axis else ""
    head = f'heading = "{heading}"\n' if heading else ""
    pose_line = f"pose = [{_q(truth.pose if pose_q is None else pose_q)}]\n" if pose else ""
    return (f'name = "leg"\n\n[[body]]\nname = "thigh"\nsensor = "thigh"\n'
            f"q_body_sensor = [{_q(truth.q_body_sensor['thigh'])}]\n{pose_line}"
            f'\n[[body]]\nname = "shank"\nparent = "thigh"\nsensor = "shank"\nlever_arm_m = [0.0, -0.4, 0.0]\n'
            f"q_body_sensor = [{_q(truth.q_body_sensor['shank'])}]\nhinge = true\n{axis}{head}{pose_line}")


@pytest.fixture(scope="module")
def truth():
    return make_hinge_truth()


class _BlockSource:
    """A stand-in source: each drain gives the next ``chunk`` rows of a block (a read of a live port)."""

    status = None

    def __init__(self, block, chunk: int) -> None:
        self.block, self.chunk, self.at = block, chunk, 0

    def drain(self):
        rows = self.block.rows(slice(self.at, self.at + self.chunk))
        self.at += self.chunk
        return rows


def _true_relative(truth) -> np.ndarray:
    """``q_thigh_shank`` (N, 4) of the truth, from the sensors' orientations the generator used."""
    b = truth.blocks
    # the generator's flexion: rebuild it from the noise-free relation of the two truths is not possible from the
    # blocks alone, so it is recomputed as make_hinge_truth does
    t = b["thigh"].t_s
    move = np.clip((t - 30.0) / 3.0, 0.0, 1.0)
    theta = move * np.radians(35.0) * (1.0 - np.cos(2 * np.pi * 0.6 * (t - 30.0))) \
        + move * np.radians(8.0) * np.sin(2 * np.pi * 1.7 * (t - 30.0) + 1.0)
    return quat.from_rotvec(theta[:, None] * HINGE_AXIS)


def _relative_error_deg(frame_q_body, truth) -> np.ndarray:
    rel = joint_rotation(frame_q_body["thigh"], frame_q_body["shank"])
    n = len(rel)
    return np.degrees(quat.angle_between_rad(rel, _true_relative(truth)[:n]))


def test_the_rig_file_says_what_holds_each_heading_and_bad_keys_name_the_fix(tmp_path, truth):
    rig = rig_from_text(_rig_text(truth, heading="joint"))
    assert rig.body("shank").heading == "joint" and rig.body("shank").hinge_axis_given
    again = rig_from_text(dump_rig(rig))
    assert again.body("shank").heading == "joint" and again.body("shank").hinge_axis_given
    plan = heading_plan(rig, {"thigh": "vqf", "shank": "vqf"})
    assert [(j.child, j.parent, j.kind) for j in plan.joints] == [("shank", "thigh", "hinge")]
    # the gyro keeps no inclination: no joint heading, and a note that says why
    plan = heading_plan(rig_from_text(_rig_text(truth)), {"thigh": "gyro", "shank": "gyro"})
    assert not plan.joints and any("vqf or fusion" in n for n in plan.notes)
    # a hinge whose axis the file does not give cannot hold it: asked for, that is an error naming the fix
    with pytest.raises(InputError, match="hinge_axis.*imurig calibrate"):
        heading_plan(rig_from_text(_rig_text(truth, hinge_axis=False, heading="joint")),
                     {"thigh": "vqf", "shank": "vqf"})
    plan = heading_plan(rig_from_text(_rig_text(truth, hinge_axis=False)), {"thigh": "vqf", "shank": "vqf"})
    assert not plan.joints and any("shank" in n and "hinge_axis" in n for n in plan.notes)
    with pytest.raises(InputError, match="heading.*must be one of"):
        rig_from_text(_rig_text(truth, heading="compass"))
    with pytest.raises(InputError, match="root body"):
        rig_from_text(_rig_text(truth).replace('sensor = "thigh"\n', 'sensor = "thigh"\nheading = "joint"\n', 1))
    # a rig of bodies side by side: nothing to hold, said once
    two = rig_from_text('[[body]]\nname = "a"\nsensor = "a"\n\n[[body]]\nname = "b"\nsensor = "b"\n')
    plan = heading_plan(two, {"a": "vqf", "b": "vqf"})
    assert not plan.joints and len(plan.notes) == 1 and "no joints" in plan.notes[0]
    ball = rig_from_text(_rig_text(truth, hinge_axis=False).replace("hinge = true\n", 'angles = "zxy"\n')
                         .replace('sensor = "thigh"\n', 'sensor = "thigh"\nsensor_position_m = [0.05, -0.1, 0.0]\n')
                         .replace('sensor = "shank"\n', 'sensor = "shank"\nsensor_position_m = [0.0, -0.2, 0.05]\n'))
    (j,) = heading_plan(ball, {"thigh": "vqf", "shank": "vqf"}).joints
    assert j.kind == "ball"
    np.testing.assert_allclose(j.r_parent_m, [-0.05, -0.3, 0.0])      # lever arm − the thigh sensor's place
    np.testing.assert_allclose(j.r_child_m, [0.0, 0.2, -0.05])


def test_live_joint_heading_equals_the_batch_and_holds_the_knee(truth):
    """Read by read (about 4 reads a pose frame's worth), the stream gives the batch's poses to 1e-9 with the
    causal joint heading on; it keeps the knee's relative orientation closer to the truth than 6D alone, and the
    smoothed (offline) one closer still on average."""
    rig = rig_from_text(_rig_text(truth))
    blocks = truth.blocks
    rate = 1.0 / np.median(np.diff(blocks["thigh"].t_s))
    setups = {s: SensorSetup(rate_hz=rate) for s in blocks}
    identity = {s: (lambda t: t) for s in blocks}
    params = StreamParams(estimator="vqf", bias=BiasSpec("none"))
    stream = RigStream(rig, {s: _BlockSource(b, 37) for s, b in blocks.items()}, params, setups, to_host=identity)
    assert [j.child for j in stream.heading.plan.joints] == ["shank"]
    frames = [stream.step() for _ in range(len(blocks["thigh"]) // 37 + 3)]
    live = {b: np.vstack([f.q_ref_body[b] for f in frames if len(f)]) for b in ("thigh", "shank")}
    batch = pose_batch(rig, blocks, params, setups, identity)
    n = len(live["thigh"])
    assert n > 0.99 * len(blocks["thigh"])
    for b in live:
        assert np.degrees(quat.angle_between_rad(live[b], batch.q_ref_body[b][:n])).max() < 1e-6
    assert "hinge to thigh" in next(st.heading for st in frames[-1].status if st.sensor_id == "shank")
    off = pose_batch(rig, blocks, StreamParams(estimator="vqf", bias=BiasSpec("none"), joint_heading="off"),
                     setups, identity)
    offline = pose_batch(rig, blocks, StreamParams(estimator="vqf", bias=BiasSpec("none"),
                                                   joint_heading="offline"), setups, identity)
    moving = blocks["thigh"].t_s > 35.0
    err = {k: _relative_error_deg(f.q_ref_body, truth)[moving] for k, f in
           (("6D", off), ("causal", batch), ("offline", offline))}
    rms = {k: float(np.sqrt(np.mean(e ** 2))) for k, e in err.items()}
    assert rms["causal"] < 0.5 * rms["6D"], rms
    assert rms["offline"] < rms["causal"], rms


def test_a_6d_estimate_starts_in_its_pose_heading(truth):
    """VQF 6D's heading at its start is arbitrary; a body whose pose the rig file states starts in the pose's
    heading (a turn about z only: the inclination stays the estimator's)."""
    blocks = truth.blocks
    rate = 1.0 / np.median(np.diff(blocks["thigh"].t_s))
    setups = {s: SensorSetup(rate_hz=rate) for s in blocks}
    identity = {s: (lambda t: t) for s in blocks}
    params = StreamParams(estimator="vqf", bias=BiasSpec("none"), joint_heading="off")
    # the rig's world: the lab's turned by 60° about the vertical (VQF's own start is near the lab's here)
    pose = quat.multiply(quat.from_axis_angle([0.0, 0.0, 1.0], np.radians(60.0)), truth.pose)
    posed = pose_batch(rig_from_text(_rig_text(truth, pose_q=pose)), blocks, params, setups, identity)
    free = pose_batch(rig_from_text(_rig_text(truth, pose=False)), blocks, params, setups, identity)
    for b in ("thigh", "shank"):
        d = quat.twist_z(quat.multiply(posed.q_ref_body[b][0], quat.conjugate(pose)))
        assert abs(np.degrees(2 * np.arctan2(d[3], d[0]))) < 1.0, b
        # the same inclination as without the pose: the turn is about the vertical only
        up = quat.rotate(quat.conjugate(posed.q_ref_body[b]), [0.0, 0.0, 1.0])
        np.testing.assert_allclose(up, quat.rotate(quat.conjugate(free.q_ref_body[b]), [0.0, 0.0, 1.0]), atol=1e-9)
        d = quat.twist_z(quat.multiply(free.q_ref_body[b][0], quat.conjugate(pose)))
        assert abs(np.degrees(2 * np.arctan2(d[3], d[0]))) > 10.0     # without the pose, VQF's own start heading


def test_rig_check_holds_the_knee_heading_and_says_so(tmp_path, truth):
    """``imurig check --rig`` on the hinge truth with a reference CSV of both bodies: with the joint heading (the
    default) VQF's knee error against the reference is smaller than each sensor's own 6D heading gives, and the
    metrics say which joint held it and how well the motion rated it."""
    from _check_helpers import write_samples_csv

    from imurig.rig.check.rig_check import check_rig
    from imurig.rig.check.sensor_check import CheckParams

    items = []
    for s, b in truth.blocks.items():
        path = tmp_path / f"{s}.csv"
        write_samples_csv(path, b.t_s, b.gyro_rad_s, b.accel_m_s2)
        items.append(f"{s}={path}")
    t = truth.blocks["thigh"].t_s
    q_thigh = quat.multiply(_sensor_truth(truth), quat.conjugate(truth.q_body_sensor["thigh"]))
    q_shank = quat.multiply(q_thigh, _true_relative(truth))
    cols = ["t"] + [f"{n}_q{c}" for n in ("THIGH", "SHANK") for c in "wxyz"]
    ref = tmp_path / "ref.csv"
    np.savetxt(ref, np.hstack([t[:, None], q_thigh, q_shank]), delimiter=",", header=",".join(cols), comments="",
               fmt="%.12g")
    text = _rig_text(truth).replace('sensor = "thigh"\n', 'sensor = "thigh"\nreference = "THIGH"\n') \
        .replace('sensor = "shank"\n', 'sensor = "shank"\nreference = "SHANK"\n')
    rig_path = tmp_path / "leg.toml"
    rig_path.write_text(text)
    rig = rig_from_text(text)
    held = check_rig(rig, items, ref, CheckParams(estimators=("vqf",))).metrics
    own = check_rig(rig, items, ref, CheckParams(estimators=("vqf",), joint_heading=False)).metrics
    assert held["joints"]["shank"]["heading"]["vqf"]["joint"] == "hinge to thigh"
    assert held["joints"]["shank"]["heading"]["vqf"]["rating_mean"] > 0.3
    assert own["joints"]["shank"]["heading"] == {}
    assert held["joints"]["shank"]["rmse_deg"] < 0.7 * own["joints"]["shank"]["rmse_deg"], \
        (held["joints"]["shank"]["rmse_deg"], own["joints"]["shank"]["rmse_deg"])


def _sensor_truth(truth) -> np.ndarray:
    """The thigh sensor's true ``q_ref_sensor`` (N, 4): the trial's optical orientation, as _hinge_truth fills it."""
    from scipy.spatial.transform import Rotation, Slerp

    from conftest import BROAD
    from imurig.drivers.broad import read_broad

    tr = read_broad(BROAD / "07_undisturbed_fast_rotation_B.hdf5")
    t = truth.blocks["thigh"].t_s
    sel = (tr.t_s >= t[0] - 1e-9) & (tr.t_s <= t[-1] + 1e-9)
    q = tr.opt_quat[sel]
    ok = np.isfinite(q).all(axis=1)
    return Slerp(tr.t_s[sel][ok], Rotation.from_quat(q[ok], scalar_first=True))(
        np.clip(t, tr.t_s[sel][ok][0], tr.t_s[sel][ok][-1])).as_quat(scalar_first=True)


def test_a_ball_joint_holds_the_heading_live_as_in_the_batch():
    """A ball joint (the rig file gives both sensors' positions) on the bench's known-truth chain (BROAD trial 07's
    motion, 120 s at 100 Hz, real noise and bias): read by read the stream gives the batch's poses with the causal
    joint heading (the joint centre's accelerations from the gyro and accelerometer each row carries), and it holds
    the relative heading to the truth within 2° RMS (measured 1.1°; offline 0.45°), where 6D alone is off by the
    sensors' arbitrary start headings."""
    from imurig.cli.bench.joint_chain import make_chain

    chain = make_chain("ball", duration_s=120.0, rate_hz=100.0)
    rig = rig_from_text(_chain_rig(chain, {b: f"sensor_position_m = [{_q(chain.sensor_m[b])}]" for b in chain.blocks},
                                   'angles = "zxy"'))
    blocks = chain.blocks
    setups = {s: SensorSetup(rate_hz=chain.rate_hz) for s in blocks}
    identity = {s: (lambda t: t) for s in blocks}
    params = StreamParams(estimator="vqf", bias=BiasSpec("none"))
    stream = RigStream(rig, {s: _BlockSource(b, 7) for s, b in blocks.items()}, params, setups, to_host=identity)
    assert [(j.child, j.kind) for j in stream.heading.plan.joints] == [("child", "ball")]
    frames = [stream.step() for _ in range(len(blocks["parent"]) // 7 + 3)]
    live = np.vstack([f.q_ref_body["child"] for f in frames if len(f)])
    batch = pose_batch(rig, blocks, params, setups, identity)
    assert len(live) > 0.99 * len(blocks["parent"])
    assert np.degrees(quat.angle_between_rad(live, batch.q_ref_body["child"][:len(live)])).max() < 1e-6
    off = pose_batch(rig, blocks, StreamParams(estimator="vqf", bias=BiasSpec("none"), joint_heading="off"),
                     setups, identity)

    rms_live, rms_6d = _rel_heading_rms(chain, batch), _rel_heading_rms(chain, off)
    # 6D alone keeps each sensor's arbitrary start heading (23° apart here); the joint finds the relative one
    assert rms_live < 2.0 and rms_live < 0.5 * rms_6d, (rms_live, rms_6d)


def test_a_sensor_without_an_accelerometer_runs_the_gyro_and_its_joint_says_why(truth):
    """``auto`` gives a sensor without an accelerometer the gyro (it keeps no inclination): its joint cannot hold
    the heading, the stream says so once in its notes, and the rig is still posed."""
    from dataclasses import replace

    blocks = dict(truth.blocks)
    blocks["shank"] = replace(blocks["shank"], accel_m_s2=None)
    rig = rig_from_text(_rig_text(truth))
    rate = 1.0 / np.median(np.diff(blocks["thigh"].t_s))
    stream = RigStream(rig, {s: _BlockSource(b, 50) for s, b in blocks.items()},
                       StreamParams(estimator="auto", bias=BiasSpec("none")),
                       {s: SensorSetup(rate_hz=rate) for s in blocks}, to_host={s: (lambda t: t) for s in blocks})
    assert [j.child for j in stream.heading.plan.joints] == ["shank"]        # planned: both could have one
    frames = [stream.step() for _ in range(40)]
    assert sum(len(f) for f in frames) > 1500
    assert stream.sensors["shank"].cls.name == "gyro" and stream.sensors["thigh"].cls.name == "vqf"
    assert not stream.heading.plan.joints
    (note,) = [n for n in stream.heading.notes if "shank" in n]
    assert "gyro" in note and "accelerometer" in note
    assert next(st.heading for st in frames[-1].status if st.sensor_id == "shank") == ""


def test_a_joint_of_two_degrees_of_freedom_holds_the_heading():
    """``angles = "zx"`` (the bench chain's child turns about the parent's z, then its own x; no third angle): its
    first axis stays perpendicular to its second, which holds the heading without positions or a hinge. Started in
    its pose (the rig file's), read by read it equals the batch, and over 120 s the causal heading is far closer
    to the truth than 6D alone, the smoothed one closer still (measured 4.1°, 1.6°, 0.85° RMS)."""
    from imurig.cli.bench.joint_chain import make_chain

    chain = make_chain("2dof", duration_s=120.0, rate_hz=100.0)
    rig = rig_from_text(_chain_rig(chain, {b: f"pose = [{_q(chain.q_ref_body[b][0])}]" for b in chain.blocks},
                                   'angles = "zx"'))
    assert rig.body("child").angles == "zx"
    blocks = chain.blocks
    setups = {s: SensorSetup(rate_hz=chain.rate_hz) for s in blocks}
    identity = {s: (lambda t: t) for s in blocks}
    params = StreamParams(estimator="vqf", bias=BiasSpec("none"))
    stream = RigStream(rig, {s: _BlockSource(b, 5) for s, b in blocks.items()}, params, setups, to_host=identity)
    assert [(j.child, j.kind) for j in stream.heading.plan.joints] == [("child", "2dof")]
    frames = [stream.step() for _ in range(len(blocks["parent"]) // 5 + 3)]
    live = np.vstack([f.q_ref_body["child"] for f in frames if len(f)])
    batch = pose_batch(rig, blocks, params, setups, identity)
    assert np.degrees(quat.angle_between_rad(live, batch.q_ref_body["child"][:len(live)])).max() < 1e-6

    rms = {k: _rel_heading_rms(chain, pose_batch(rig, blocks, StreamParams(estimator="vqf", bias=BiasSpec("none"),
                                                                          joint_heading=k), setups, identity))
           for k in ("off", "offline")}
    rms["causal"] = _rel_heading_rms(chain, batch)
    assert rms["causal"] < 0.5 * rms["off"] and rms["offline"] < 0.7 * rms["causal"], rms
    angles = rig_joint_angles(rig, batch.q_ref_body)["child"]
    assert set(angles) == {"z", "x"}


def _chain_rig(chain, extra: dict[str, str], joint: str) -> str:
    """The rig text of a bench chain (``parent``, ``child`` at the chain's mounts and joint centre): ``extra`` one
    more line per body, ``joint`` the child's joint line."""
    def body(name: str, parent: str = "") -> str:
        head = f'parent = "{parent}"\nlever_arm_m = [{_q(chain.joint_m)}]\n' if parent else ""
        return (f'[[body]]\nname = "{name}"\n{head}sensor = "{name}"\n'
                f'q_body_sensor = [{_q(chain.q_body_sensor[name])}]\n{extra[name]}\n')
    return body("parent") + "\n" + body("child", "parent") + joint + "\n"


def _rel_heading_rms(chain, frame) -> float:
    """RMS (°) after the first 20 s of the relative heading error: the twist about the vertical of the relative
    orientation's error, put into the world by the true parent."""
    est = joint_rotation(frame.q_ref_body["parent"], frame.q_ref_body["child"])
    d = quat.multiply(quat.multiply(chain.q_ref_body["parent"], quat.multiply(est, quat.conjugate(
        chain.q_parent_child))), quat.conjugate(chain.q_ref_body["parent"]))
    tz = quat.twist_z(d)
    err = np.degrees(2 * np.arctan2(tz[:, 3], tz[:, 0]))
    return float(np.sqrt(np.mean(err[chain.t_s > 20.0] ** 2)))
