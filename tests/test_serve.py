"""The live web view: ``imurig live --serve`` streams the standard channels over the Foxglove WebSocket protocol.
A WebSocket client here does what Foxglove does (subscribe to what the server advertises, receive, decode with the
advertised schema) and what it gets is compared with the recording made at the same time."""
from __future__ import annotations

import asyncio
import json
import struct
import threading
import time

import numpy as np
import pytest

pytest.importorskip("foxglove", reason="foxglove-sdk (the serve extra) runs the live web view")
websockets = pytest.importorskip("websockets", reason="websockets (the test extra) is the client")

from _recording_helpers import check_indexed  # noqa: E402
from _ros2_helpers import imu_arrays, ros2_messages, world_poses  # noqa: E402
from _serial_helpers import broad_chunks  # noqa: E402
from _serve_helpers import start_serving_live  # noqa: E402
from conftest import run_cli  # noqa: E402
from imurig.cli.serve import FoxgloveServer, parse_address  # noqa: E402
from imurig.drivers.pty_feeder import PtyFeeder  # noqa: E402
from imurig.drivers.recording import ChannelSchema, read_recording  # noqa: E402
from imurig.drivers.samples_csv import read_samples_csv  # noqa: E402
from imurig.errors import InputError  # noqa: E402
from imurig.rig.channels.messages import IMU_SCHEMA, TF_SCHEMA, ImuEncoder  # noqa: E402
from imurig.rig.model import default_rig  # noqa: E402

#: what Foxglove offers when it opens a connection (the SDK's server takes the first; older ones the second)
SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]


class Client:
    """A Foxglove WebSocket client in a thread of its own: subscribes to every channel the server advertises and
    keeps each message as ``(log_time_ns, payload)`` by topic, with the advertised schemas, until the server
    closes the connection or ``stop()``."""

    def __init__(self, url: str) -> None:
        self.url = url
        self.messages: dict[str, list[tuple[int, bytes]]] = {}
        self.schemas: dict[str, ChannelSchema] = {}
        self.subscribed = threading.Event()
        self.statuses: list[dict] = []
        self.error: BaseException | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        try:
            asyncio.run(self._session())
        except BaseException as exc:  # noqa: BLE001 - reported by the test
            self.error = exc

    async def _session(self) -> None:
        topics: dict[int, str] = {}
        async with websockets.connect(self.url, subprotocols=SUBPROTOCOLS, max_size=None) as ws:
            assert ws.subprotocol in SUBPROTOCOLS
            while not self._stop.is_set():
                try:
                    frame = await asyncio.wait_for(ws.recv(), 0.2)
                except asyncio.TimeoutError:
                    continue
                except websockets.ConnectionClosed:
                    return
                if isinstance(frame, str):
                    msg = json.loads(frame)
                    if msg["op"] == "status":
                        self.statuses.append(msg)
                    if msg["op"] == "advertise":
                        subs = []
                        for ch in msg["channels"]:
                            topics[ch["id"]] = ch["topic"]
                            self.schemas[ch["topic"]] = ChannelSchema(ch["schemaName"], ch["schemaEncoding"],
                                                                      ch["schema"].encode())
                            assert ch["encoding"] == "cdr"
                            subs.append({"id": ch["id"], "channelId": ch["id"]})
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                        self.subscribed.set()
                    continue
                assert frame[0] == 0x01                      # MessageData: subscription, log time, payload
                sub, log_time = struct.unpack_from("<IQ", frame, 1)
                self.messages.setdefault(topics[sub], []).append((log_time, bytes(frame[13:])))

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(10)


def _wait(predicate, timeout_s: float = 10.0) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.02)
    return predicate()


def test_the_server_streams_what_it_is_given_and_sends_tf_static_to_late_subscribers():
    """Messages logged to the server reach a subscribed client in order with their log times, bytes unchanged;
    /tf_static, made before the client came, is sent to it when it subscribes, and repeated (here with every message:
    ``latched_repeat_s=0``), the same bytes and log time each time."""
    from _ros2_helpers import decode

    server = FoxgloveServer("127.0.0.1", 0, latched_repeat_s=0.0)
    try:
        server.write_message("/tf_static", b"\x00\x01\x00\x00\x00\x00\x00\x00", 5, "cdr", TF_SCHEMA)
        imu = ImuEncoder("imu0")
        sent = [(1_000 + k, imu.encode(1_000 + k, (1.0, 0.0, 0.0, 0.0), (0.1 * k, 0.0, 0.0), None))
                for k in range(200)]
        server.write_message("/imu/imu0", sent[0][1], sent[0][0], "cdr", IMU_SCHEMA)
        client = Client(server.url)
        assert client.subscribed.wait(10) and _wait(lambda: server.subscriptions >= 2)
        for t, data in sent[1:]:
            server.write_message("/imu/imu0", data, t, "cdr", IMU_SCHEMA)
        assert _wait(lambda: len(client.messages.get("/imu/imu0", [])) == 199)
        static = client.messages["/tf_static"]
        assert len(static) > 100 and set(static) == {(5, b"\x00\x01\x00\x00\x00\x00\x00\x00")}
        assert client.messages["/imu/imu0"] == sent[1:]
        assert client.schemas["/imu/imu0"] == IMU_SCHEMA
        assert decode(client.schemas["/imu/imu0"], client.messages["/imu/imu0"][-1][1]).angular_velocity.x == \
            pytest.approx(19.9)
    finally:
        server.close()
    client.stop()
    assert client.error is None


def test_serve_addresses_and_a_port_in_use():
    assert parse_address(None) == parse_address("") == ("127.0.0.1", 8765)
    assert parse_address("0.0.0.0:9000") == ("0.0.0.0", 9000) and parse_address(":0") == ("127.0.0.1", 0)
    assert parse_address("[::1]:8766") == ("::1", 8766) and parse_address("localhost") == ("localhost", 8765)
    for bad in ("host:port", "1.2.3.4:70000", "[::1"):
        with pytest.raises(InputError, match="--serve"):
            parse_address(bad)
    first = FoxgloveServer("127.0.0.1", 0)
    try:
        with pytest.raises(InputError, match=rf"--serve 127.0.0.1:{first.port}: cannot listen there"):
            FoxgloveServer("127.0.0.1", first.port)
    finally:
        first.close()


def test_live_serves_the_channels_it_records(tmp_path):
    """``imurig live --serve`` on a fake device: a client subscribed while the view runs receives the standard
    channels, each a run of exactly the messages of the recording made at the same time, and decodes them with
    the advertised schemas. The recording itself: every sample an Imu message equal to ``imurig decode`` of it,
    the TF messages the poses of the Imu orientations to 1e-9, and indexed for mcap's reader."""
    from _ros2_helpers import decode

    link = tmp_path / "ttyIMU"
    feeder = PtyFeeder(broad_chunks(400), speed=1.0, link=link)
    feeder.start()
    out, png = tmp_path / "live.mcap", tmp_path / "live.png"
    proc, url, line = start_serving_live(link, out, png, 5)
    client = None
    try:
        client = Client(url)
        stderr = line + proc.stderr.read()
        proc.wait(60)
    finally:
        if proc.poll() is None:
            proc.kill()
        feeder.close()
        if client is not None:
            client.stop()
    assert proc.returncode == 0, stderr
    assert client.error is None, client.error
    assert not [m for m in client.statuses if m["level"] >= 2], client.statuses    # e.g. "Unknown channel ID"
    rec = read_recording(out)
    for topic in ("/imu/imu", "/tf"):
        served, recorded = client.messages[topic], rec.other[topic]
        assert len(served) > 0.8 * len(recorded) > 500, (topic, len(served), len(recorded))
        start = recorded.index(served[0])
        assert served == recorded[start:start + len(served)], topic        # log times and bytes
        assert client.schemas[topic] == rec.channels[topic].schema
    static = rec.other["/tf_static"]                 # written once; served then, and repeated each second
    assert len(static) == 1 and client.messages.get("/tf_static"), (client.messages.keys(), client.statuses)
    assert set(client.messages["/tf_static"]) == set(static)
    last = decode(client.schemas["/imu/imu"], client.messages["/imu/imu"][-1][1])
    assert last.header.frame_id == "imu" and np.isfinite(last.angular_velocity.x)
    # the live recording: every sample, as imurig decode reads the recording
    messages = ros2_messages(out)
    imu = imu_arrays(messages["/imu/imu"])
    run_cli("decode", str(out), "-o", str(tmp_path / "d.csv"))
    csv = read_samples_csv(tmp_path / "d.csv")
    assert len(imu["t_ns"]) == len(csv) > 1000
    np.testing.assert_array_equal(imu["gyro"], csv.gyro_rad_s)
    np.testing.assert_array_equal(imu["accel"], csv.accel_m_s2)
    known = ~np.isnan(imu["q"][:, 0])
    stamps, world = world_poses(messages["/tf"], messages["/tf_static"])
    np.testing.assert_array_equal(stamps, imu["t_ns"][known])
    rig = default_rig("imu")
    _, poses = rig.pose(imu["q"][known])
    np.testing.assert_allclose(world["body"], poses["body"], atol=1e-9)
    check_indexed(out, rec.messages)
    assert png.exists()
