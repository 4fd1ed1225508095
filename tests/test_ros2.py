"""The ROS 2 messages and frame tree of a rig (rig/channels/messages.py) and the recorder that writes them from a
running rig stream (rig/channels/writer.py): bytes as ROS 2's own serialiser writes them, transforms that compose to the
rig's poses, every sample with the orientation its estimator gave it."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from _ros2_helpers import decode, serialise, world_poses
from conftest import ROOT
from imurig import quat
from imurig.drivers.sample import Sample
from imurig.drivers.sources import open_replay
from imurig.rig.channels.messages import (
    IMU_SCHEMA,
    MAGNETIC_FIELD_SCHEMA,
    TF_SCHEMA,
    ImuEncoder,
    MagneticFieldEncoder,
    TfEncoder,
    moving_transforms,
    rig_frames,
)
from imurig.rig.channels.writer import TF_STATIC_TOPIC, TF_TOPIC, MessageList, RigChannels, StreamRecorder
from imurig.rig.model import load_rig, pointers_rig, rig_from_dict
from imurig.rig.stream import RigStream, SensorSetup, StreamParams, block_rate_hz

ARM_PAIR = ROOT / "replay_logs" / "arm_pair_xsens.mcap"
ARM_RIG = ROOT / "replay_logs" / "arm_pair.toml"
T_NS = 1_797_208_023_207_533_949


def _vec(v):
    return {"x": v[0], "y": v[1], "z": v[2]}


def _header(t_ns, frame):
    return {"stamp": {"sec": t_ns // 10**9, "nanosec": t_ns % 10**9}, "frame_id": frame}


@pytest.mark.parametrize("frame", ["a", "ab", "abc", "abcd", "ttyUSB0", "dev/ttyACM12", "é"])
def test_messages_are_the_bytes_ros2s_own_serialiser_writes(frame):
    """Frame ids of every length mod 8 (the padding before the float64 fields moves with it), a known and an
    unknown estimate: byte for byte what mcap_ros2 serialises from the same values, and decoded back the same."""
    q = quat.normalize(np.array([0.3, -0.5, 0.7, 0.1]))
    for q_in, accel, q_cov, a_cov in ((q, (0.1, 9.8, -0.2), 0.0, 0.0), (None, None, -1.0, -1.0)):
        ours = ImuEncoder(frame).encode(T_NS, q_in, (0.01, -0.02, 3.5), accel)
        qv = (0.0, 0.0, 0.0, 1.0) if q_in is None else (q[1], q[2], q[3], q[0])
        theirs = serialise(IMU_SCHEMA, {
            "header": _header(T_NS, frame), "orientation": dict(zip("xyzw", qv)),
            "orientation_covariance": [q_cov] + [0.0] * 8, "angular_velocity": _vec((0.01, -0.02, 3.5)),
            "angular_velocity_covariance": [0.0] * 9, "linear_acceleration": _vec(accel or (0.0, 0.0, 0.0)),
            "linear_acceleration_covariance": [a_cov] + [0.0] * 8})
        assert ours == theirs
        back = decode(IMU_SCHEMA, ours)
        assert back.header.frame_id == frame and back.header.stamp.nanosec == T_NS % 10**9
        assert back.angular_velocity.z == 3.5 and back.orientation_covariance[0] == q_cov
    field = (2.1e-5, -4.0e-6, 4.4e-5)
    ours = MagneticFieldEncoder(frame).encode(T_NS, field)
    assert ours == serialise(MAGNETIC_FIELD_SCHEMA, {"header": _header(T_NS, frame), "magnetic_field": _vec(field),
                                                     "magnetic_field_covariance": [0.0] * 9})
    pairs = [("world", frame), (frame, "x"), ("x", frame + "_imu")]
    translations = np.arange(9.0).reshape(3, 3) * 0.1
    rotations = quat.normalize(np.random.default_rng(1).normal(size=(3, 4)))
    ours = TfEncoder(pairs).encode(T_NS, translations, rotations)
    theirs = serialise(TF_SCHEMA, {"transforms": [
        {"header": _header(T_NS, p), "child_frame_id": c,
         "transform": {"translation": _vec(t), "rotation": dict(zip("xyzw", (r[1], r[2], r[3], r[0])))}}
        for (p, c), t, r in zip(pairs, translations, rotations)]})
    assert ours == theirs


def test_a_block_of_messages_is_the_bytes_ros2s_own_serialiser_writes_for_each_row():
    """Forty rows at once, as a live frame or a conversion writes them: random stamps (across a second's turn),
    orientations with some rows NaN or missing (no estimate), accelerations with some rows NaN or missing (none),
    gyro rates with a NaN (kept as it is); each message is byte for byte what mcap_ros2 serialises from its row."""
    rng = np.random.default_rng(7)
    n, frame = 40, "dev/ttyUSB3"
    t_ns = T_NS + np.sort(rng.integers(0, 3 * 10**9, n))
    q = quat.normalize(rng.normal(size=(n, 4)))
    q[[3, 17]] = np.nan
    q_rows = [None if k == 30 else q[k] for k in range(n)]
    gyro = rng.normal(size=(n, 3))
    gyro[5, 1] = np.nan
    accel = rng.normal(size=(n, 3)) * 9.8
    accel[[8, 9]] = np.nan
    accel_rows = [None if k == 21 else tuple(accel[k]) for k in range(n)]
    ours = ImuEncoder(frame).encode_many(t_ns, q_rows, gyro, accel_rows)
    assert len(ours) == n
    for k in range(n):
        known_q = q_rows[k] is not None and np.isfinite(q_rows[k]).all()
        known_a = accel_rows[k] is not None and np.isfinite(accel_rows[k]).all()
        qk = q_rows[k]
        theirs = serialise(IMU_SCHEMA, {
            "header": _header(int(t_ns[k]), frame),
            "orientation": dict(zip("xyzw", (qk[1], qk[2], qk[3], qk[0]) if known_q else (0.0, 0.0, 0.0, 1.0))),
            "orientation_covariance": [0.0 if known_q else -1.0] + [0.0] * 8, "angular_velocity": _vec(gyro[k]),
            "angular_velocity_covariance": [0.0] * 9,
            "linear_acceleration": _vec(accel_rows[k] if known_a else (0.0, 0.0, 0.0)),
            "linear_acceleration_covariance": [0.0 if known_a else -1.0] + [0.0] * 8})
        assert ours[k] == theirs, k
    no_accel = ImuEncoder(frame).encode_many(t_ns[:2], q[:2], gyro[:2], None)
    assert [decode(IMU_SCHEMA, m).linear_acceleration_covariance[0] for m in no_accel] == [-1.0, -1.0]
    field = rng.normal(size=(n, 3)) * 4e-5
    for k, m in enumerate(MagneticFieldEncoder(frame).encode_many(t_ns, field)):
        assert m == serialise(MAGNETIC_FIELD_SCHEMA, {"header": _header(int(t_ns[k]), frame),
                                                      "magnetic_field": _vec(field[k]),
                                                      "magnetic_field_covariance": [0.0] * 9})
    pairs = [("world", frame), (frame, "x"), ("x", frame + "_imu")]
    translations = rng.normal(size=(n, 3, 3))
    rotations = quat.normalize(rng.normal(size=(n, 3, 4)))
    for k, m in enumerate(TfEncoder(pairs).encode_many(t_ns, translations, rotations)):
        assert m == serialise(TF_SCHEMA, {"transforms": [
            {"header": _header(int(t_ns[k]), p), "child_frame_id": c,
             "transform": {"translation": _vec(t), "rotation": dict(zip("xyzw", (r[1], r[2], r[3], r[0])))}}
            for (p, c), t, r in zip(pairs, translations[k], rotations[k])]}), k


def test_frame_tree_follows_the_rig_file():
    """The arm: bodies under their parents, the hand (no sensor) rigid to the forearm by its lever arm, each
    sensor under its body by its mount, each point under its body at the point. Pointers without a rig file name
    the body after its sensor: the sensor frame moves aside; a body called world moves the world."""
    arm = load_rig(ARM_RIG)
    frames = rig_frames(arm)
    assert frames.parent == {"upper_arm": "world", "forearm": "upper_arm", "hand": "forearm"}
    assert frames.moving == ("upper_arm", "forearm")
    static = {(t.parent, t.child): t for t in frames.static}
    assert set(static) == {("forearm", "hand"), ("upper_arm", "ttyUSB0"), ("forearm", "ttyUSB1"),
                           ("upper_arm", "elbow"), ("forearm", "wrist"), ("hand", "fingertip")}
    np.testing.assert_array_equal(static[("forearm", "hand")].translation_m, [0.25, 0.0, 0.0])
    np.testing.assert_array_equal(static[("hand", "fingertip")].translation_m, [0.15, 0.0, 0.0])
    pointers = rig_frames(pointers_rig(["imu0", "imu1"]))
    assert pointers.body == {"imu0": "imu0", "imu1": "imu1"}
    assert pointers.sensor == {"imu0": "imu0_imu", "imu1": "imu1_imu"} and pointers.point["imu0_tip"] == "imu0_tip"
    odd = rig_from_dict({"body": [{"name": "world", "sensor": "s", "points": {"s": [1.0, 0.0, 0.0]}}]})
    f = rig_frames(odd)
    assert f.world == "rig_world" and f.parent["world"] == "rig_world" and f.sensor["s"] == "s"
    assert f.point["s"] == "s_point"


def test_transforms_compose_to_the_rig_poses():
    """Random orientations of the arm's two sensors: the moving transforms with the static ones, composed down the
    tree by scipy (tf2's rule), are the rig's T_world_body and traced points to 1e-12."""
    arm = load_rig(ARM_RIG)
    rng = np.random.default_rng(7)
    q_sensor = {s: quat.normalize(rng.normal(size=(50, 4))) for s in arm.sensors}
    q_body, poses = arm.pose(q_sensor)
    frames = rig_frames(arm)
    translations, rotations = moving_transforms(arm, frames, q_body)
    data = TfEncoder([(frames.parent[b], b) for b in frames.moving])
    static = TfEncoder([(t.parent, t.child) for t in frames.static]).encode(
        T_NS, [t.translation_m for t in frames.static], [t.q_parent_child for t in frames.static])
    tf = [(0, decode(TF_SCHEMA, data.encode(T_NS + k, translations[k], rotations[k]))) for k in range(50)]
    stamps, world = world_poses(tf, [(0, decode(TF_SCHEMA, static))])
    np.testing.assert_array_equal(stamps, T_NS + np.arange(50))
    for body, pose in poses.items():
        np.testing.assert_allclose(world[body], pose, atol=1e-12)
    for point, xyz in arm.traced_paths(poses=poses).items():
        np.testing.assert_allclose(world[point][:, :3, 3], xyz, atol=1e-12)
    for s in arm.sensors:       # a sensor frame's orientation in the world is its IMU's orientation
        r = world[s][:, :3, :3]
        np.testing.assert_allclose(r, Rotation.from_quat(q_sensor[s], scalar_first=True).as_matrix(), atol=1e-12)


class _Batches:
    """A source that delivers prepared batches of samples, one per drain."""

    def __init__(self, batches: list[list[Sample]]) -> None:
        self.batches = list(batches)
        self.status = None

    def drain(self) -> list[Sample]:
        return self.batches.pop(0) if self.batches else []


def test_stream_recorder_writes_every_sample_with_its_own_orientation():
    """Two sensors of the arm (20 s of the bundled arm log), drained in 50 ms batches, one sample of the forearm's
    repeated (kept: a time equal to its neighbour's is a zero step, not a late sample): every sample becomes one Imu
    message with the orientation the stream's estimator gave it at its own time (the repeat: its neighbour's), and each
    /tf message, composed, is the frame the stream returned,
    to 1e-9 (the stamps are the poses' times on the host clock)."""
    channels = open_replay(ARM_PAIR, {"ttyUSB0": "ttyUSB0", "ttyUSB1": "ttyUSB1"}).channels
    arm = load_rig(ARM_RIG)
    params = StreamParams()
    setups = {s: SensorSetup(rate_hz=block_rate_hz(ch.block)) for s, ch in channels.items()}
    sources, samples = {}, {}
    for s, ch in channels.items():
        block = ch.block.rows(slice(0, 5700))
        host = ch.to_host(block.t_s)
        listed = [Sample(s, float(t), gyro_rad_s=tuple(g), accel_m_s2=tuple(a), mag=tuple(m), mag_unit="au")
                  for t, g, a, m in zip(block.t_s, block.gyro_rad_s, block.accel_m_s2, block.mag)]
        if s == "ttyUSB1":
            listed.insert(3000, listed[2999])                     # a repeated sample
        samples[s] = listed
        hosts = np.insert(host, 3000, host[2999]) if s == "ttyUSB1" else host
        edges = np.searchsorted(hosts, np.arange(hosts[0], hosts[-1] + 0.05, 0.05))
        sources[s] = _Batches([listed[a:b] for a, b in zip(edges[:-1], edges[1:])] + [listed[edges[-1]:]])
    sink = MessageList()
    to_host = {s: ch.to_host for s, ch in channels.items()}
    recorder = StreamRecorder(arm, sources, params, RigChannels(arm, [sink]), 1_700_000_000 * 10**9, setups,
                              to_host)
    twin = RigStream(arm, {s: _Batches(list(src.batches)) for s, src in sources.items()}, params, setups, to_host)
    frames, twin_rows = [], {s: [] for s in arm.sensors}
    while any(src.batches for src in sources.values()):
        frames.append(recorder.step())
        twin.step()
        for s, rows in twin.new_rows.items():
            twin_rows[s].append(rows.q_ref_sensor)
    recorder.close()
    by_topic: dict[str, list] = {}
    for t, topic, data, encoding, schema in sink.messages:
        assert encoding == "cdr"
        by_topic.setdefault(topic, []).append((t, decode(schema, data)))
    for s in arm.sensors:
        imu = by_topic[f"/imu/{s}"]
        assert len(imu) == len(samples[s])
        gyro = np.array([[m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z] for _, m in imu])
        np.testing.assert_array_equal(gyro, [x.gyro_rad_s for x in samples[s]])
        known = np.array([m.orientation_covariance[0] == 0.0 for _, m in imu])
        q = np.array([[m.orientation.w, m.orientation.x, m.orientation.y, m.orientation.z] for _, m in imu])[known]
        np.testing.assert_array_equal(q, np.vstack(twin_rows[s]))     # the very estimate, nothing recomputed
        assert known.all()
        stamps = np.array([t for t, _ in imu])
        steps = np.diff(stamps)
        assert np.all(steps >= 0) and list(np.flatnonzero(steps == 0)) == ([2999] if s == "ttyUSB1" else [])
        if s == "ttyUSB1":
            np.testing.assert_array_equal(q[3000], q[2999])
        assert by_topic.get(f"/mag/{s}") is None                  # "au" has no tesla value
    posed = [f for f in frames if len(f)]
    t = np.concatenate([f.t_s for f in posed])
    stamps, world = world_poses(by_topic[TF_TOPIC], by_topic[TF_STATIC_TOPIC])
    np.testing.assert_array_equal(stamps, np.rint(t * 1e9).astype(np.int64) + 1_700_000_000 * 10**9)
    for body in ("upper_arm", "forearm", "hand"):
        np.testing.assert_allclose(world[body], np.concatenate([f.poses[body] for f in posed]), atol=1e-9)
    for point in ("elbow", "wrist", "fingertip"):
        np.testing.assert_allclose(world[point][:, :3, 3], np.concatenate([f.points_m[point] for f in posed]),
                                   atol=1e-9)
    assert len(stamps) > 5000 and len(by_topic[TF_STATIC_TOPIC]) == 1


def test_magnetometer_in_tesla_only_where_the_unit_has_a_value_in_tesla():
    """µT and gauss become tesla; device-normalised 'au' gets no channel and one note (unless the recording says
    the field's real unit)."""
    rig = pointers_rig(["a", "b", "c"])
    sink = MessageList()
    writer = RigChannels(rig, [sink], mag_units={"c": "uT"})
    gyro, mag, q = np.zeros((2, 3)), np.array([[20.0, -5.0, 40.0], [math.nan, 0.0, 0.0]]), np.full((2, 4), np.nan)
    for sensor, unit in (("a", "uT"), ("b", "au"), ("c", "au")):
        writer.write_samples(sensor, np.array([T_NS, T_NS + 1]), gyro, None, mag, unit, q)
        writer.write_samples(sensor, np.array([T_NS + 2]), gyro[:1], None, mag[:1], unit, q[:1])
    mags = {topic: [decode(schema, data) for _, tp, data, _, schema in sink.messages if tp == topic]
            for topic in ("/mag/a", "/mag/b", "/mag/c")}
    assert len(mags["/mag/a"]) == 2 and not mags["/mag/b"] and len(mags["/mag/c"]) == 2   # the NaN row: none
    f = mags["/mag/a"][0].magnetic_field
    assert (f.x, f.y, f.z) == pytest.approx((20e-6, -5e-6, 40e-6), rel=1e-15)
    assert len(writer.notes) == 1 and "sensor b" in writer.notes[0] and "'au'" in writer.notes[0]
    assert writer.counts["/imu/a"] == 3


def test_samples_given_as_rows_make_the_messages_arrays_make():
    """The live stream hands RigChannels.write_samples the samples' own tuples (None where a sample has no accel or
    field); the messages are byte for byte those of the same values as arrays with NaN rows."""
    rig = pointers_rig(["a"])
    rng = np.random.default_rng(7)
    n = 6
    gyro, accel, mag, q = rng.normal(size=(n, 3)), rng.normal(size=(n, 3)), rng.normal(size=(n, 3)) * 40, \
        rng.normal(size=(n, 4))
    accel[2] = np.nan
    mag[4] = np.nan
    q[1] = np.nan
    t = np.arange(n) + T_NS
    as_arrays, as_rows = MessageList(), MessageList()
    RigChannels(rig, [as_arrays]).write_samples("a", t, gyro, accel, mag, "uT", q)
    RigChannels(rig, [as_rows]).write_samples(
        "a", t, [tuple(g) for g in gyro.tolist()], [None if i == 2 else tuple(a) for i, a in enumerate(accel.tolist())],
        [None if i == 4 else tuple(m) for i, m in enumerate(mag.tolist())], "uT", q)
    assert as_rows.messages == as_arrays.messages
    topics = [m[1] for m in as_rows.messages]
    assert topics.count("/imu/a") == n and topics.count("/mag/a") == n - 1


def test_the_stream_hands_over_each_sample_with_its_own_orientation():
    """RigStream(hand_over=True) gives, per step, the samples it gave orientations with those very rows (a late and
    an invalid sample between them with a NaN row, in the order they came), and ``take_rest`` the ones still
    waiting (the rate being learnt, or dropped after the newest row): no sample caught twice, none matched by time."""
    channels = open_replay(ARM_PAIR, {"ttyUSB0": "ttyUSB0"}).channels
    block = channels["ttyUSB0"].block.rows(slice(0, 400))
    listed = [Sample("ttyUSB0", float(t), gyro_rad_s=tuple(g)) for t, g in zip(block.t_s, block.gyro_rad_s)]
    listed.insert(100, Sample("ttyUSB0", listed[50].t_s, gyro_rad_s=(0.1, 0.0, 0.0)))          # late: dropped
    listed[200] = Sample("ttyUSB0", listed[200].t_s, gyro_rad_s=(math.nan, 0.0, 0.0))         # invalid: dropped
    listed.append(Sample("ttyUSB0", listed[10].t_s, gyro_rad_s=(0.1, 0.0, 0.0)))              # late, at the end
    batches = [listed[i:i + 7] for i in range(0, len(listed), 7)]
    rig = pointers_rig(["ttyUSB0"])
    stream = RigStream(rig, {"ttyUSB0": _Batches(batches)}, StreamParams(), hand_over=True)
    handed, rows = [], []
    for _ in batches:
        stream.step()
        if "ttyUSB0" in stream.new_rows:
            got = stream.new_samples["ttyUSB0"]
            handed += got.samples
            rows.append(got.q_ref_sensor)
            known = ~np.isnan(got.q_ref_sensor[:, 0])
            np.testing.assert_array_equal(got.q_ref_sensor[known], stream.new_rows["ttyUSB0"].q_ref_sensor)
    rest = stream.take_rest()["ttyUSB0"]
    assert [id(s) for s in handed + rest] == [id(s) for s in listed]        # each sample once, in order
    assert rest == [listed[-1]]
    q = np.vstack(rows)
    dropped = list(np.flatnonzero(np.isnan(q[:, 0])))
    assert dropped == [100, 200]
    assert stream.sensors["ttyUSB0"].dropped == 3
