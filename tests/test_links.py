"""Sources over TCP and UDP (``drivers/links``): the same decoders, recordings and replay as a serial port, tested
over loopback against the simulated devices of ``drivers/link_feeder.py`` (real frames of each binary protocol),
with the network's own faults: lost and reordered datagrams, a device that drops the connection, a host that does
not answer, a port in use, a device that sends another protocol."""
from __future__ import annotations

import socket
import threading
from dataclasses import replace

import numpy as np
import pytest

from _decoders_helpers import vectornav_stream, witmotion_ble_stream, witmotion_stream, ximu3_stream
from _serial_helpers import FAST_BACKOFF, broad_chunks, wait_until
from imurig.drivers.link_feeder import TcpDeviceServer, UdpDeviceSender, free_udp_port
from imurig.drivers.links.address import parse_link
from imurig.drivers.ports import sensor_ports
from imurig.drivers.protocols import make_decoder
from imurig.drivers.pty_feeder import PtyFeeder, SimulatedXsens
from imurig.drivers.recording import RecordingWriter, read_recording
from imurig.drivers.sample import FLAG_GAP_BEFORE, FLAG_HOST_TIME
from imurig.drivers.serial_source import SerialSource
from imurig.drivers.sources import open_replay
from imurig.errors import InputError


def _cut(data: bytes, size: int, dt_s: float = 0.002) -> list[tuple[float, bytes]]:
    return [(i / size * dt_s, data[i:i + size]) for i in range(0, len(data), size)]


#: protocol -> chunks of real frames (Xsens: reads of the bundled BROAD recording; the others as their tests make
#: them from x-io's Fusion sample data, VectorNav with real VN-100 packets among them)
STREAMS = {
    "xsens": lambda: broad_chunks(60),
    "vectornav": lambda: _cut(vectornav_stream(40), 97),
    "witmotion": lambda: _cut(witmotion_stream(60), 55),
    "witmotion-ble": lambda: _cut(witmotion_ble_stream(60), 20),
    "ximu3": lambda: _cut(ximu3_stream(60), 61),
}


def _offline(protocol: str, chunks, sensor_id: str) -> list:
    decoder = make_decoder(protocol, sensor_id=sensor_id)
    out = [s for _, data in chunks for s in decoder.feed(data, 0.0)]
    return out + decoder.flush()


def _comparable(samples) -> list:
    """Samples with the host receive time left out where the protocol has no device clock (it differs by path)."""
    return [replace(s, t_s=0.0) if s.flags & FLAG_HOST_TIME else s for s in samples]


def _read_all(src: SerialSource, chunks, timeout_s: float = 10.0) -> list:
    """Every sample ``src`` decodes until the bytes of ``chunks`` have all arrived (or ``timeout_s``), then stop
    (which flushes the decoder: a host-clocked protocol's last sample waits for the next frame)."""
    total = sum(len(d) for _, d in chunks)
    wait_until(lambda: src.status.bytes_in >= total, timeout_s)
    src.stop()
    return src.drain()


@pytest.mark.parametrize("protocol", sorted(STREAMS))
def test_tcp_udp_and_a_serial_port_decode_the_same_samples_from_the_same_bytes(protocol):
    chunks = STREAMS[protocol]()
    expected = _offline(protocol, chunks, "imu")
    assert len(expected) >= 20
    with PtyFeeder(chunks, speed=4.0) as feeder:
        src = SerialSource(feeder.port_path, 115200, protocol, sensor_id="imu", reconnect=False).start()
        feeder.start()
        by_serial = _read_all(src, chunks)
    with TcpDeviceServer(chunks, speed=4.0) as server:
        src = SerialSource(server.url, None, protocol, sensor_id="imu", reconnect=False).start()
        by_tcp = _read_all(src, chunks)
    port = free_udp_port()
    src = SerialSource(f"udp://127.0.0.1:{port}", None, protocol, sensor_id="imu").start()
    with UdpDeviceSender(chunks, port, speed=4.0).start() as device:
        device.wait()
        by_udp = _read_all(src, chunks)
    assert src.status.reads == len(chunks)          # one read per datagram, never two joined
    for path, got in (("serial", by_serial), ("tcp", by_tcp), ("udp", by_udp)):
        assert _comparable(got) == _comparable(expected), path


def test_a_udp_source_records_each_datagram_and_the_recording_replays_the_same_samples(tmp_path):
    chunks = broad_chunks(50)
    port = free_udp_port()
    url = f"udp://:{port}"
    out = tmp_path / "udp.mcap"
    from imurig.drivers.recording import recording_metadata

    with RecordingWriter(out, metadata=recording_metadata([(url, None, "xsens")], sensors="imu")) as writer:
        src = SerialSource(url, None, "xsens", sensor_id="imu", recorder=writer).start()
        with UdpDeviceSender(chunks, port, speed=4.0).start() as device:
            device.wait()
            live = _read_all(src, chunks)
    rec = read_recording(out)
    assert rec.metadata["transport"] == "udp" and rec.metadata["baud"] == ""
    assert [d for _, d in rec.raw[url]] == [d for _, d in chunks]
    opened = [e for _, e in rec.events if e.get("event") == "open"]
    assert opened and opened[0]["transport"] == "udp" and opened[0]["device"] == f"*:{port}"
    replay = open_replay(out)
    assert list(replay.sources) == [f"udp{port}"]           # a port's sensor id: the link's, not ":PORT"
    replay.seek(replay.duration_s)                          # every datagram received, the decoder flushed
    replayed = replay.sources[f"udp{port}"].drain_block()
    np.testing.assert_array_equal(replayed.gyro_rad_s, [s.gyro_rad_s for s in live])
    np.testing.assert_array_equal(replayed.t_s, [s.t_s for s in live])


def _xsens_datagrams(n: int) -> list[tuple[float, bytes]]:
    """``n`` Xsens frames of BROAD trial 07's motion, one per datagram, 1 ms apart (as a UDP device sends them)."""
    samples = _offline("xsens", broad_chunks(n // 3 + 10), "imu")[:n]
    sim = SimulatedXsens(1000.0, np.array([s.gyro_rad_s for s in samples]), np.array([s.accel_m_s2 for s in samples]))
    return [(k * 0.001, sim.frames(1)) for k in range(n)]


def test_lost_and_reordered_datagrams_are_counted_as_gaps_by_the_device_counter():
    chunks = _xsens_datagrams(120)
    expected = _offline("xsens", chunks, "imu")
    assert len(expected) == 120
    port = free_udp_port()
    src = SerialSource(f"udp://127.0.0.1:{port}", None, "xsens", sensor_id="imu").start()
    lose, swap = {10, 11, 30}, {45}
    with UdpDeviceSender(chunks, port, speed=4.0, lose=lose, swap=swap).start() as device:
        device.wait()
        got = _read_all(src, [(0, d) for d in device.sent])
    assert [s.counter for s in got] == [s.counter for s in _offline("xsens", device.plan, "imu")]
    assert {s.counter for s in got} == set(range(120)) - lose
    assert src.status.gaps >= 3              # two holes, and the swap jumps back then forward
    flagged = [s.counter for s in got if s.flags & FLAG_GAP_BEFORE]
    assert 12 in flagged and 31 in flagged, flagged


def test_a_tcp_device_that_drops_the_connection_is_reconnected_and_the_gap_flagged():
    chunks = broad_chunks(40)
    with TcpDeviceServer(chunks, speed=8.0, drop_after_chunks=20) as server:
        src = SerialSource(server.url, None, "xsens", sensor_id="imu", **FAST_BACKOFF).start()
        assert src.wait_for_event("reconnect", 5.0) is not None
        got = _read_all(src, 2 * chunks[:20])
    kinds = [e.kind for e in src.events]
    assert kinds.index("error") < kinds.index("close") < kinds.index("reconnect")
    lost = next(e for e in src.events if e.kind == "error")
    assert "closed the connection" in lost.text and server.url in lost.text
    assert server.connections >= 2 and src.status.reconnects >= 1
    assert any(s.flags & FLAG_GAP_BEFORE for s in got[1:])


def test_a_host_that_does_not_answer_names_the_address():
    """Without reconnect (``record --no-reconnect``) the start fails with the line; with it, see below."""
    port = free_udp_port()             # a port nobody listens on, over TCP too (refused at once)
    with pytest.raises(InputError, match=rf"tcp://127.0.0.1:{port}: connection refused.*is the device on"):
        SerialSource(f"tcp://127.0.0.1:{port}", None, "xsens", reconnect=False).start()
    with pytest.raises(InputError, match="unknown host 'no-such-imu.invalid'"):
        SerialSource("tcp://no-such-imu.invalid:9000", None, "xsens", reconnect=False).start()


def test_a_udp_port_in_use_says_so():
    port = free_udp_port()
    first = SerialSource(f"udp://:{port}", None, "xsens").start()
    try:
        with pytest.raises(InputError, match=rf"udp://:{port}: UDP port {port} is in use"):
            SerialSource(f"udp://:{port}", None, "xsens", reconnect=False).start()
    finally:
        first.stop()
    with pytest.raises(InputError, match=r"10.9.9.9 is not an address of this machine.*udp://:9000 for all"):
        SerialSource("udp://10.9.9.9:9000", None, "xsens", reconnect=False).start()


def test_a_device_that_sends_another_protocol_is_named():
    chunks = _cut(vectornav_stream(40) * 3, 97)
    with TcpDeviceServer(chunks, speed=8.0) as server:
        src = SerialSource(server.url, None, "xsens", reconnect=False).start()
        event = src.wait_for_event("no_frames", 5.0)
        src.stop()
    assert event is not None and "give protocol vectornav" in event.text and "baud" not in event.text


def test_protocol_auto_over_tcp_detects_it_and_keeps_the_bytes_it_listened_to():
    chunks = broad_chunks(60)
    expected = _offline("xsens", chunks, "imu")
    with TcpDeviceServer(chunks, speed=2.0) as server:
        src = SerialSource(server.url, None, "auto", sensor_id="imu", reconnect=False)
        src.detect()
        assert src.protocol == "xsens"
        src.start()
        got = _read_all(src, chunks)
    assert [s.counter for s in got] == [s.counter for s in expected]


@pytest.mark.parametrize("text, message", [
    ("tcp://:9000", "give the host"), ("tcp://host", "give a port number"), ("udp://:70000", "1-65535"),
    ("ble://", "address or name"),
])
def test_a_wrong_link_url_says_the_form(text, message):
    with pytest.raises(InputError, match=message):
        parse_link(text)


def test_link_urls_name_their_sensors_and_mix_with_serial_ports():
    assert sensor_ports(["udp://:9000", "tcp://10.0.0.5:7000", "/dev/ttyUSB0", "arm=ble://C1:D2:E3:F4:A5:B6"]) \
        == {"udp9000": "udp://:9000", "tcp7000": "tcp://10.0.0.5:7000", "ttyUSB0": "/dev/ttyUSB0",
            "arm": "ble://C1:D2:E3:F4:A5:B6"}
    assert parse_link("ble://C1:D2:E3:F4:A5:B6").sensor_id == "ble_C1D2E3F4A5B6"
    assert parse_link("ble://WT901BLE68?notify=0000ffe4-0000-1000-8000-00805f9a34fb").sensor_id == "WT901BLE68"
    with pytest.raises(InputError, match="give a port number"):
        sensor_ports(["imu=udp://:x"])


def _listening(port: int) -> bool:
    """Someone listens on UDP ``port`` of loopback (binding it ourselves fails)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return True
    return False


def test_live_rig_of_a_tcp_and_a_udp_sensor_records_both_and_replays_them(cli, tmp_path):
    """``imurig live`` as a user runs it, with one sensor behind a TCP server and one sending UDP datagrams: both
    recorded read by read, the rig drawn, and the recording replays both sensors' samples."""
    from imurig.drivers.capture import open_captures

    chunks = broad_chunks(120, start=3000)                    # 1.9 s of BROAD trial 07 in motion
    port = free_udp_port()
    out, png = tmp_path / "links.mcap", tmp_path / "links.png"

    with TcpDeviceServer(chunks) as server:
        sender = UdpDeviceSender(chunks, port)
        starter = threading.Thread(target=lambda: wait_until(lambda: _listening(port), 60.0) and sender.start(),
                                   daemon=True)
        starter.start()
        try:
            proc = cli("live", "--port", f"imu0={server.url}", "--port", f"imu1=udp://127.0.0.1:{port}",
                       "--protocol", "xsens", "--rig", "tests/data/rigs/two_imus.toml", "-o", str(out),
                       "--screenshot", str(png), "--duration", "3.5", "--size", "480x360", timeout=120)
            sender.wait()
        finally:
            sender.close()
        sent_tcp = b"".join(server.sent[0])
    assert f"imurig live: {server.url} " in proc.stderr and f"imurig live: udp://127.0.0.1:{port} " in proc.stderr
    rec = read_recording(out)
    assert rec.metadata["transport"] == "tcp,udp" and rec.metadata["sensors"] == "imu0,imu1"
    assert b"".join(d for _, d in rec.raw[server.url]) == sent_tcp
    assert [d for _, d in rec.raw[f"udp://127.0.0.1:{port}"]] == sender.sent     # each datagram one read
    assert png.stat().st_size > 10_000
    caps = {c.port: c for c in open_captures(out)}
    for url, sent in ((server.url, server.sent[0]), (f"udp://127.0.0.1:{port}", sender.sent)):
        expected = _offline("xsens", [(0, d) for d in sent], "x")
        replayed = _offline("xsens", caps[url].chunks, "x")
        assert [s.counter for s in replayed] == [s.counter for s in expected] and len(expected) > 300


def test_a_tcp_device_not_there_at_the_start_is_said_once_and_joined_when_it_comes():
    port = free_udp_port()
    src = SerialSource(f"tcp://127.0.0.1:{port}", None, "xsens", sensor_id="imu", **FAST_BACKOFF).start()
    try:
        first = src.wait_for_event("error", 1.0)
        assert first is not None and "connection refused" in first.text and "trying again" in first.text
        assert not src.status.connected and src.running
        chunks = broad_chunks(30)
        with TcpDeviceServer(chunks, port=port):
            assert src.wait_for_event("reconnect", 5.0) is not None
            assert wait_until(lambda: src.status.bytes_in >= sum(len(d) for _, d in chunks), 5.0)
            assert [e.kind for e in src.events].count("error") == 1       # one line, not one per attempt
    finally:
        src.stop()
    assert src.status.samples == len(_offline("xsens", chunks, "imu"))
