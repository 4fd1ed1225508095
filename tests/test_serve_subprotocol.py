"""``--serve`` lets in clients that offer only ``foxglove.websocket.v1``, the name the Foxglove WebSocket protocol
was published under and the one Lichtblick and Foxglove releases before the SDK offer (foxglove-sdk's own server
answers them HTTP 400). A client here offers only that name, as they do, and receives what the server is given."""
from __future__ import annotations

import asyncio
import json
import struct
import threading
import time

import pytest

pytest.importorskip("foxglove", reason="foxglove-sdk (the serve extra) runs the live web view")
websockets = pytest.importorskip("websockets", reason="websockets (the test extra) is the client")

from imurig.cli.serve import FoxgloveServer  # noqa: E402
from imurig.cli.serve_front import rename_answer, rename_offer  # noqa: E402
from imurig.rig.channels.messages import IMU_SCHEMA, ImuEncoder  # noqa: E402

LEGACY = "foxglove.websocket.v1"


def _session(url: str, subprotocols: list[str], want: int, out: dict) -> None:
    """Connect offering ``subprotocols``, subscribe to every advertised channel, keep ``want`` messages."""
    async def run() -> None:
        async with websockets.connect(url, subprotocols=subprotocols, max_size=None) as ws:
            out["subprotocol"] = ws.subprotocol
            topics, got = {}, []
            while len(got) < want:
                frame = await asyncio.wait_for(ws.recv(), 20)
                if isinstance(frame, str):
                    msg = json.loads(frame)
                    out.setdefault("ops", []).append(msg["op"])
                    if msg["op"] == "advertise":
                        topics.update({ch["id"]: ch["topic"] for ch in msg["channels"]})
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                            {"id": ch["id"], "channelId": ch["id"]} for ch in msg["channels"]]}))
                        out["subscribed"].set()
                    continue
                sub, log_time = struct.unpack_from("<IQ", frame, 1)
                got.append((topics[sub], log_time, bytes(frame[13:])))
            out["messages"] = got

    try:
        asyncio.run(run())
    except BaseException as exc:  # noqa: BLE001 - reported by the test
        out["error"] = exc


@pytest.mark.parametrize("subprotocols", [[LEGACY], ["foxglove.sdk.v1"], ["foxglove.sdk.v1", LEGACY]])
def test_a_client_offering_only_the_legacy_name_connects_and_receives(subprotocols):
    """Offering only foxglove.websocket.v1 (Lichtblick): the handshake succeeds under that name, the server's
    greeting and channels come, and the messages arrive with their bytes and log times. The SDK's own name, alone
    or beside the old one, still gets the SDK's name."""
    server = FoxgloveServer("127.0.0.1", 0)
    imu = ImuEncoder("imu0")
    sent = [("/imu/imu0", 1_000 + k, imu.encode(1_000 + k, (1.0, 0.0, 0.0, 0.0), (0.1 * k, 0.0, 0.0), None))
            for k in range(50)]
    out = {"subscribed": threading.Event()}
    try:
        server.declare([("/imu/imu0", "cdr", IMU_SCHEMA)])
        client = threading.Thread(target=_session, args=(server.url, subprotocols, len(sent), out), daemon=True)
        client.start()
        assert out["subscribed"].wait(20), out
        end = time.monotonic() + 10
        while server.subscriptions < 1 and time.monotonic() < end:
            time.sleep(0.02)
        for topic, t, data in sent:
            server.write_message(topic, data, t, "cdr", IMU_SCHEMA)
        client.join(30)
    finally:
        server.close()
    assert "error" not in out, out.get("error")
    assert out["subprotocol"] == (LEGACY if subprotocols == [LEGACY] else "foxglove.sdk.v1")
    assert out["ops"][:2] == ["serverInfo", "advertise"]
    assert out["messages"] == sent


def test_a_client_offering_another_protocol_is_still_refused():
    """Only the legacy name is renamed: a client that offers neither name gets the SDK server's refusal."""
    server = FoxgloveServer("127.0.0.1", 0)
    try:
        async def run():
            async with websockets.connect(server.url, subprotocols=["chat.v2"]):
                pass
        with pytest.raises(websockets.InvalidStatus, match="400"):
            asyncio.run(run())
    finally:
        server.close()


def test_the_handshake_renaming():
    """The offer is renamed only when it holds the legacy name and not the SDK's (header lines of any case, one
    or several); the answer's SDK name goes back as the legacy one; everything else is kept byte for byte."""
    head = (b"GET / HTTP/1.1\r\nHost: x\r\nsec-websocket-protocol: foxglove.websocket.v1\r\n"
            b"Sec-WebSocket-Key: abc")
    renamed, did = rename_offer(head)
    assert did and renamed == head.replace(b"sec-websocket-protocol: foxglove.websocket.v1",
                                           b"Sec-WebSocket-Protocol: foxglove.sdk.v1")
    split = b"GET / HTTP/1.1\r\nSec-WebSocket-Protocol: x.v1\r\nSec-WebSocket-Protocol: foxglove.websocket.v1"
    assert rename_offer(split) == (b"GET / HTTP/1.1\r\nSec-WebSocket-Protocol: foxglove.sdk.v1", True)
    for kept in (b"GET / HTTP/1.1\r\nSec-WebSocket-Protocol: foxglove.sdk.v1, foxglove.websocket.v1",
                 b"GET / HTTP/1.1\r\nSec-WebSocket-Protocol: chat", b"GET / HTTP/1.1\r\nHost: x"):
        assert rename_offer(kept) == (kept, False)
    answer = b"HTTP/1.1 101 Switching Protocols\r\nsec-websocket-protocol: foxglove.sdk.v1\r\nupgrade: websocket"
    assert rename_answer(answer) == answer.replace(b"sec-websocket-protocol: foxglove.sdk.v1",
                                                   b"Sec-WebSocket-Protocol: foxglove.websocket.v1")
