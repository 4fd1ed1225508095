"""The reference recorded into the session's MCAP: frames streamed by the QTM client from the fake server, written
by ReferenceRecorder through a RecordingWriter, read back with mcap's own reader and mcap_ros2's decoder (the
standard channels) and with imurig's reader (the frame channel, which holds everything)."""
from __future__ import annotations

import json
import time

import numpy as np
import pytest

from _ros2_helpers import decode, ros2_messages, serialise, stamp_ns
from imurig.drivers.recording import RecordingWriter, read_recording
from imurig.drivers.reference import base
from imurig.drivers.reference.record import FRAMES_TOPIC, frame_from_json
from imurig.rig.channels.messages import MARKER_ARRAY_SCHEMA, POSE_STAMPED_SCHEMA, PoseStampedEncoder
from imurig.rig.channels.reference_channels import MARKERS_TOPIC, ReferenceRecorder, body_topic
from mocap.qtm_server import QtmServer


def _frames(seconds: float = 1.0):
    with QtmServer() as server:
        source = base.open_reference(server.url)
        source.start()
        try:
            end = time.monotonic() + 5
            while source.status.frames < 5 and time.monotonic() < end:
                time.sleep(0.02)
            time.sleep(seconds)
            return server.url, source.drain()
        finally:
            source.stop()


def test_recorded_reference_reads_back_with_the_fields_tools(tmp_path):
    url, frames = _frames()
    assert len(frames) > 50
    frames[3].marker_position_m[1] = np.nan                    # an occluded marker and body in one frame
    frames[3].body_position_m[0] = np.nan
    frames[3].q_lab_body[0] = np.nan
    path = tmp_path / "rec.mcap"
    writer = RecordingWriter(path)
    recorder = ReferenceRecorder([writer], writer.clock_offset_ns, url)
    recorder.write(frames[:20])
    recorder.write(frames[20:])
    writer.close()
    offset = writer.clock_offset_ns

    ros = ros2_messages(path)
    poses = ros[body_topic("broad07")]
    seen = [f for f in frames if np.isfinite(f.q_lab_body[0]).all()]
    assert len(poses) == len(frames) - 1 == len(seen)
    for (log_ns, msg), f in zip(poses, seen):
        assert log_ns == stamp_ns(msg.header) == f.host_time_ns + offset
        assert msg.header.frame_id == "mocap"
        p, o = msg.pose.position, msg.pose.orientation
        assert np.array_equal([p.x, p.y, p.z], f.body_position_m[0])
        assert np.array_equal([o.w, o.x, o.y, o.z], f.q_lab_body[0])
    arrays = ros[MARKERS_TOPIC]
    assert len(arrays) == len(frames)
    for (log_ns, msg), f in zip(arrays, frames):
        assert log_ns == f.host_time_ns + offset
        assert [m.ns for m in msg.markers] == list(f.marker_names) == ["C1", "C2", "C3", "C4"]
        for m, p in zip(msg.markers, f.marker_position_m):
            if np.isfinite(p).all():
                assert m.action == 0 and np.array_equal([m.pose.position.x, m.pose.position.y, m.pose.position.z], p)
            else:
                assert m.action == 2                            # deleted: a gap, not a marker at the origin
    assert sum(m.action == 2 for _, msg in arrays for m in msg.markers) == 1

    rec = read_recording(path)
    stored = rec.other[FRAMES_TOPIC]
    assert len(stored) == len(frames)
    for (log_ns, data), f in zip(stored, frames):
        back = frame_from_json(data)
        assert log_ns == f.host_time_ns + offset and json.loads(data)["url"] == url
        assert (back.frame_number, back.mocap_time_s, back.host_time_ns) == (f.frame_number, f.mocap_time_s,
                                                                           f.host_time_ns)
        assert back.body_names == f.body_names and back.marker_names == f.marker_names
        np.testing.assert_array_equal(back.marker_position_m, f.marker_position_m)
        np.testing.assert_array_equal(back.body_position_m, f.body_position_m)
        np.testing.assert_array_equal(back.q_lab_body, f.q_lab_body)


@pytest.mark.parametrize("stamp_ns_", [0, 1_766_000_000_123_456_789])
def test_pose_and_marker_bytes_are_mcap_ros2s_own(stamp_ns_):
    sec, nsec = divmod(stamp_ns_, 1_000_000_000)
    data = PoseStampedEncoder("mocap").encode(stamp_ns_, [1.0, -2.0, 0.5], [0.5, 0.5, -0.5, 0.5])
    ref = serialise(POSE_STAMPED_SCHEMA, {"header": {"stamp": {"sec": sec, "nanosec": nsec}, "frame_id": "mocap"},
                                          "pose": {"position": {"x": 1.0, "y": -2.0, "z": 0.5},
                                                   "orientation": {"x": 0.5, "y": -0.5, "z": 0.5, "w": 0.5}}})
    assert data == ref
    from imurig.rig.channels.messages import MarkerArrayEncoder

    data = MarkerArrayEncoder("mocap").encode(stamp_ns_, ["C1", "Sub:C22"], [[1.0, 2.0, 3.0], [np.nan] * 3])
    msg = decode(MARKER_ARRAY_SCHEMA, data)
    assert [(m.ns, m.id, m.type, m.action) for m in msg.markers] == [("C1", 0, 2, 0), ("Sub:C22", 1, 2, 2)]
    assert stamp_ns(msg.markers[1].header) == stamp_ns_ and msg.markers[0].scale.x == 0.014
