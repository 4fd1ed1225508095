"""``imurig live --serve`` read by Foxglove's own WebSocket client: ``@foxglove/ws-protocol``'s ``FoxgloveClient``
under node (it offers the protocol's published name ``foxglove.websocket.v1``), decoding with Foxglove's own ROS 2
CDR reader (``@foxglove/rosmsg`` + ``@foxglove/rosmsg2-serialization``) from the schemas the server advertises, as the
Foxglove app does (tests/clients/foxglove_client.mjs; the node packages are installed by ``npm ci`` in .ci/run).
What it decodes is compared with imurig's own batch pipeline on the recording made at the same time."""
from __future__ import annotations

import json
import shutil
import subprocess
from types import SimpleNamespace

import numpy as np
import pytest

pytest.importorskip("foxglove", reason="foxglove-sdk (the serve extra) runs the live web view")

from _client_helpers import require  # noqa: E402
from _ros2_helpers import world_poses  # noqa: E402
from _serial_helpers import broad_chunks  # noqa: E402
from _serve_helpers import start_serving_live  # noqa: E402
from conftest import ROOT  # noqa: E402
from imurig.drivers.pty_feeder import PtyFeeder  # noqa: E402
from imurig.drivers.recording import read_recording  # noqa: E402
from imurig.drivers.sources import open_replay  # noqa: E402
from imurig.rig.channels.convert import channel_params  # noqa: E402
from imurig.rig.channels.writer import log_times_ns  # noqa: E402
from imurig.rig.model import default_rig  # noqa: E402
from imurig.rig.stream import SensorSetup, block_rate_hz, sensor_batch  # noqa: E402

CLIENTS = ROOT / "tests" / "clients"
SCRIPT = CLIENTS / "foxglove_client.mjs"


def _node_client() -> str:
    node = shutil.which("node")
    require(node is not None, "node is not on PATH (Debian: apt-get install nodejs npm)")
    require((CLIENTS / "node_modules" / "@foxglove" / "ws-protocol").is_dir(),
            "Foxglove's client is not installed: run `npm ci` in tests/clients")
    return node


def _received(path) -> tuple[dict[str, list], dict]:
    """The node client's output: ``topic -> [(log_time_ns, message)]`` (messages as attribute trees, like
    mcap_ros2's) and its summary."""
    by_topic: dict[str, list] = {}
    summary = None
    for line in path.read_text().splitlines():
        row = json.loads(line)
        if "summary" in row:
            summary = row["summary"]
            continue
        message = json.loads(json.dumps(row["message"]), object_hook=lambda d: SimpleNamespace(**d))
        by_topic.setdefault(row["topic"], []).append((int(row["logTime"]), message))
    assert summary is not None, "the client wrote no summary"
    return by_topic, summary


def test_foxglove_client_receives_imu_and_tf_that_decode_to_the_batch_pipeline(tmp_path):
    """``imurig live --serve`` on a fake device replaying the bundled BROAD trial: Foxglove's client connects,
    subscribes to the Imu and TF channels, and every message decodes. The Imu messages it gets are a run of the
    recording's samples with their log times, each sample's gyro and accelerometer those of ``imurig``'s batch
    decode of the recording (exactly) and its orientation the batch estimate's (VQF, live ≡ batch, to 1e-12); the
    ``/tf`` transforms composed with ``/tf_static`` are the rig's poses of those orientations to 1e-9."""
    node = _node_client()
    link = tmp_path / "ttyIMU"
    feeder = PtyFeeder(broad_chunks(300), speed=1.0, link=link)
    out, got = tmp_path / "live.mcap", tmp_path / "received.jsonl"
    proc, url, line = start_serving_live(link, out, tmp_path / "live.png", 6)
    client = None
    try:
        client = subprocess.Popen([node, str(SCRIPT), url, str(got), "60", "/imu/", "/tf"], cwd=CLIENTS,
                                  stderr=subprocess.PIPE, text=True)
        client_said = ""
        while "subscribed" not in client_said:     # the device starts once the client listens (node starts slowly
            said = client.stderr.readline()        # on a loaded machine, and the server keeps no history)
            client_said += said
            if not said:
                break
        feeder.start()
        stderr = line + proc.stderr.read()
        proc.wait(60)
        client_said += client.communicate(timeout=60)[1]     # it ends when the server closes the connection
    finally:
        for p in (proc, client):
            if p is not None and p.poll() is None:
                p.kill()
        feeder.close()
    assert proc.returncode == 0, stderr
    assert client.returncode == 0, client_said
    received, summary = _received(got)
    assert summary["errors"] == [], summary["errors"]
    assert not [s for s in summary["statuses"] if s["level"] >= 2], summary["statuses"]   # 2: error
    assert summary["serverInfo"]["name"] == "imurig"
    schemas = {c["topic"]: (c["encoding"], c["schemaName"], c["schemaEncoding"]) for c in summary["channels"]}
    assert schemas["/imu/imu"] == ("cdr", "sensor_msgs/msg/Imu", "ros2msg")
    assert schemas["/tf"] == schemas["/tf_static"] == ("cdr", "tf2_msgs/msg/TFMessage", "ros2msg")

    # imurig's batch pipeline on the recording made at the same time
    rec = read_recording(out)
    port = next(iter(rec.raw))
    channel = open_replay(out, {"imu": port}).channels["imu"]
    block = channel.block
    rows, kept = sensor_batch(block, channel_params(), SensorSetup(rate_hz=block_rate_hz(block)), "imu")
    q_batch = np.full((len(block), 4), np.nan)
    q_batch[kept] = rows.q_ref_sensor
    batch_ns = log_times_ns(channel.to_host(block.t_s), rec.raw[port][0][0])
    recorded_ns = np.array([t for t, _ in rec.other["/imu/imu"]])        # one Imu message per sample, in order
    assert len(recorded_ns) == len(block) and np.all(np.diff(recorded_ns) > 0)

    imus = received["/imu/imu"]
    assert len(imus) > 0.8 * len(block) > 500, (len(imus), len(block))
    log_ns = np.array([t for t, _ in imus])
    at = np.minimum(np.searchsorted(recorded_ns, log_ns), len(recorded_ns) - 1)      # which samples it got
    np.testing.assert_array_equal(recorded_ns[at], log_ns)
    assert np.all(np.diff(at) == 1), "the client's Imu messages are not a run of the recording's samples"
    got_ns = np.array([m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for _, m in imus])
    np.testing.assert_array_equal(got_ns, log_ns)       # imurig logs each message at its stamp
    # the stamps are the live clock map's (causal: from the receive times so far; 0-0.6 ms later than the batch's
    # here), the batch fits its map to the whole recording: a bound that holds for reads delayed by a loaded machine
    assert np.abs(got_ns - batch_ns[at]).max() < 50e6, np.abs(got_ns - batch_ns[at]).max()
    assert {m.header.frame_id for _, m in imus} == {"imu"}
    gyro = np.array([[m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z] for _, m in imus])
    accel = np.array([[m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z] for _, m in imus])
    q = np.array([[m.orientation.w, m.orientation.x, m.orientation.y, m.orientation.z] for _, m in imus])
    no_estimate = np.array([m.orientation_covariance[0] == -1 for _, m in imus])
    np.testing.assert_array_equal(gyro, block.gyro_rad_s[at])
    np.testing.assert_array_equal(accel, block.accel_m_s2[at])
    assert not no_estimate.any() and np.isfinite(q_batch[at]).all()
    np.testing.assert_allclose(q, q_batch[at], atol=1e-12)
    assert np.ptp(np.degrees(np.arccos(np.clip(np.abs(q[:, 0]), 0, 1))) * 2) > 1.0   # the trial moves: a real test

    # /tf: the rig's poses of the batch orientations at the same stamps
    tf_stamps, world = world_poses(received["/tf"], received["/tf_static"][:1])
    assert len(tf_stamps) > 0.8 * len(block)
    tf_at = np.minimum(np.searchsorted(recorded_ns, tf_stamps), len(recorded_ns) - 1)   # a pose per sample
    np.testing.assert_array_equal(recorded_ns[tf_at], tf_stamps)
    _, poses = default_rig("imu").pose(q_batch[tf_at])
    np.testing.assert_allclose(world["body"], poses["body"], atol=1e-9)
    assert {(t, json.dumps(m, default=vars)) for t, m in received["/tf_static"]} == \
        {(t, json.dumps(m, default=vars)) for t, m in received["/tf_static"][:1]}   # repeats are the same message
