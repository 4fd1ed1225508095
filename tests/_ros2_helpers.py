"""Reading the standard channels back with the field's own tools (mcap's reader, mcap_ros2's decoder) and composing
tf2 transforms with scipy, independently of imurig's quaternion and rig code."""
from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

mcap_ros2 = pytest.importorskip("mcap_ros2", reason="mcap-ros2-support (the test extra) reads the ROS 2 channels")

from mcap.reader import make_reader  # noqa: E402
from mcap_ros2._dynamic import generate_dynamic, serialize_dynamic  # noqa: E402
from mcap_ros2.decoder import DecoderFactory  # noqa: E402
from scipy.spatial.transform import Rotation  # noqa: E402

from _recording_helpers import _range  # noqa: E402


def ros2_messages(path: Path, topics=None, window: tuple[float, float] | None = None) -> dict[str, list]:
    """``topic -> [(log_time_ns, decoded message)]`` of the ROS 2 (CDR) channels of an MCAP file (or ``topics``), in
    log-time order, as mcap's indexed reader and mcap_ros2's decoder give them; ``window``: only that share of the
    file's time span."""
    out: dict[str, list] = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        if topics is None:
            topics = [c.topic for c in summary.channels.values() if c.message_encoding == "cdr"]
        kw = {}
        if window is not None:        # a share of the file's time span, read through the index
            t0, t1 = summary.statistics.message_start_time, summary.statistics.message_end_time
            kw = _range(reader.iter_decoded_messages, t0 + int(window[0] * (t1 - t0)),
                        t0 + int(window[1] * (t1 - t0)))
        for schema, channel, message, decoded in reader.iter_decoded_messages(topics=topics, **kw):
            out.setdefault(channel.topic, []).append((message.log_time, decoded))
    return out


@lru_cache(maxsize=None)
def _decoder(schema):
    return generate_dynamic(schema.name, schema.data.decode())[schema.name]


def decode(schema, data: bytes):
    """One CDR message decoded by mcap_ros2 from its ``ros2msg`` schema (an imurig ChannelSchema)."""
    return _decoder(schema)(data)


def serialise(schema, value: dict) -> bytes:
    """mcap_ros2's own CDR serialisation of a message given as nested dicts."""
    return bytes(serialize_dynamic(schema.name, schema.data.decode())[schema.name](value))


def stamp_ns(header) -> int:
    return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec


def imu_arrays(messages) -> dict[str, np.ndarray]:
    """Decoded Imu messages as arrays: stamps (ns), orientation wxyz (NaN where element 0 of its covariance is -1,
    the message's 'no estimate'), gyro, accel (NaN likewise) and the frame ids."""
    imus = [m for _, m in messages]
    q = np.array([[m.orientation.w, m.orientation.x, m.orientation.y, m.orientation.z] for m in imus])
    q[[m.orientation_covariance[0] == -1 for m in imus]] = np.nan
    accel = np.array([[m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z] for m in imus])
    accel[[m.linear_acceleration_covariance[0] == -1 for m in imus]] = np.nan
    return {"t_ns": np.array([stamp_ns(m.header) for m in imus]), "q": q,
            "gyro": np.array([[m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z] for m in imus]),
            "accel": accel, "frame_id": {m.header.frame_id for m in imus},
            "log_ns": np.array([t for t, _ in messages])}


def _matrices(translations: np.ndarray, xyzw: np.ndarray) -> np.ndarray:
    out = np.tile(np.eye(4), (len(translations), 1, 1))
    out[:, :3, :3] = Rotation.from_quat(xyzw).as_matrix()
    out[:, :3, 3] = translations
    return out


def _links(message) -> dict[str, tuple[str, np.ndarray, np.ndarray]]:
    return {ts.child_frame_id: (ts.header.frame_id,
                                [ts.transform.translation.x, ts.transform.translation.y, ts.transform.translation.z],
                                [ts.transform.rotation.x, ts.transform.rotation.y, ts.transform.rotation.z,
                                 ts.transform.rotation.w]) for ts in message.transforms}


def world_poses(tf_messages, static_messages, world: str = "world") -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Stamps (K,) and, per frame, ``T_world_frame`` (K, 4, 4): the ``/tf`` messages (each the same frames, as
    imurig writes them) composed with the static transforms down the tree, as tf2 does it (child pose = parent
    pose · transform), with scipy's rotations."""
    links: dict[str, tuple[str, np.ndarray]] = {}
    k = len(tf_messages)
    for _, msg in static_messages:
        for child, (parent, tr, q) in _links(msg).items():
            links[child] = (parent, np.repeat(_matrices(np.array([tr]), np.array([q])), k, axis=0))
    moving = [_links(msg) for _, msg in tf_messages]
    assert all(m.keys() == moving[0].keys() for m in moving)
    for child in moving[0]:
        parents = {m[child][0] for m in moving}
        assert len(parents) == 1
        links[child] = (parents.pop(), _matrices(np.array([m[child][1] for m in moving]),
                                                 np.array([m[child][2] for m in moving])))
    stamps = np.array([stamp_ns(msg.transforms[0].header) for _, msg in tf_messages])
    poses: dict[str, np.ndarray] = {}

    def pose(frame: str) -> np.ndarray:
        if frame == world:
            return np.tile(np.eye(4), (k, 1, 1))
        if frame not in poses:
            parent, t = links[frame]
            poses[frame] = pose(parent) @ t
        return poses[frame]

    for frame in links:
        pose(frame)
    return stamps, poses
