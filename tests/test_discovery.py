"""``imurig devices --network`` / ``--ble`` and drivers/links/discovery.py: x-IMU3 announcements over loopback UDP
(on a port of the test's own, not x-io's 10000), the same datagram read by x-io's own parser (the ximu3 package),
BLE sightings through the in-memory backend, and --ble on a machine where Bluetooth cannot be used."""
from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import threading
import time

import pytest

from conftest import ROOT, run_cli
from imurig.drivers.links import ble
from imurig.drivers.links.ble import MemoryBackend, MemoryDevice, witmotion_memory_device
from imurig.drivers.links.discovery import discover, listen_ximu3, parse_ximu3_announcement, scan_ble
from imurig.errors import InputError

# The example of x-io's x-IMU3 User Manual (v1.7, "Network announcement message"), as the device sends it
ANNOUNCEMENT = {"sync": 0, "name": "x-IMU3", "sn": "01234567", "ip": "192.168.1.1", "port": 7000, "send": 8000,
                "receive": 9000, "rssi": 100, "battery": 100, "status": 2}


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Announcer:
    """An x-IMU3 (and a stray sender) on loopback: the announcement and a datagram that is not one, every 50 ms."""

    def __init__(self, port: int, messages: list[bytes]) -> None:
        self.port, self.messages = port, messages
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            while not self._stop.wait(0.05):
                for m in self.messages:
                    s.sendto(m, ("127.0.0.1", self.port))

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()


def test_an_announcement_over_loopback_is_listed_with_its_urls():
    port = free_udp_port()
    later = dict(ANNOUNCEMENT, rssi=80, battery=99, status=1)       # the same device a moment later
    messages = [json.dumps(ANNOUNCEMENT).encode(), b"not an announcement", json.dumps(later).encode()]
    with Announcer(port, messages):
        table = run_cli("devices", "--network", "--seconds", "0.6", "--announce-port", str(port))
        listed = run_cli("devices", "--network", "--json", "--seconds", "0.6", "--announce-port", str(port))
    lines = table.stdout.splitlines()
    assert lines[0].split()[:3] == ["x-IMU3", "serial", "number"]
    assert len(lines) == 2, table.stdout                            # one device, however often it announced
    assert lines[1].split()[:3] == ["x-IMU3", "01234567", "192.168.1.1"]
    assert lines[1].endswith("--port tcp://192.168.1.1:7000  --port udp://:8000")
    (obj,) = [json.loads(line) for line in listed.stdout.splitlines()]
    assert obj["tcp"] == "tcp://192.168.1.1:7000" and obj["udp"] == "udp://:8000"
    assert (obj["kind"], obj["serial_number"], obj["udp_receive"]) == ("x-imu3", "01234567", 9000)
    assert obj["rssi"] in (100, 80) and table.stderr == listed.stderr == ""


def test_nothing_announced_says_so_in_one_line():
    port = free_udp_port()
    with Announcer(port, [b"\x00\x01 not json"]):
        proc = run_cli("devices", "--network", "--seconds", "0.5", "--announce-port", str(port))
    assert proc.returncode == 0 and proc.stdout == ""
    (line,) = proc.stderr.splitlines()
    assert line.startswith(f"imurig devices: no x-IMU3 announced itself on UDP port {port} in 0.5 s (")
    assert "other datagram" in line and "ignored" in line


def test_a_port_taken_by_a_program_that_does_not_share_it():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("", 0))
        port = taken.getsockname()[1]
        with pytest.raises(InputError, match=rf"^x-IMU3 discovery: UDP port {port} is in use by a program that does "
                                             rf"not share it: close it and try again$"):
            listen_ximu3(0.2, port)


def test_the_fields_read_as_x_ios_own_parser_reads_them():
    """The same datagram through x-io's NetworkAnnouncement (the ximu3 package, listening on x-io's port 10000) and
    through parse_ximu3_announcement."""
    ximu3 = pytest.importorskip("ximu3")
    message = dict(ANNOUNCEMENT, name="Rig arm", sn="65A1-2B3C-4D5E-6F70", ip="10.0.0.7", port=7001, send=8001,
                   receive=9001, rssi=-1, battery=42, status=1)
    data = json.dumps(message, separators=(",", ":")).encode()
    try:
        listener = ximu3.NetworkAnnouncement()
    except Exception as exc:                                       # port 10000 taken on this machine
        pytest.skip(f"x-io's listener cannot start: {exc}")
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        theirs = []
        for _ in range(20):
            s.sendto(data, ("127.0.0.1", 10000))
            time.sleep(0.05)
            theirs = [m for m in listener.get_messages() if m.serial_number == message["sn"]]
            if theirs:
                break
    del listener                                                   # x-io's thread lets the port go
    if not theirs:
        pytest.skip("x-io's listener heard nothing on 127.0.0.1:10000 (another program holds the port)")
    t = theirs[0]
    ours = parse_ximu3_announcement(data, "127.0.0.1")
    assert (ours.name, ours.serial_number, ours.ip, ours.tcp_port, ours.udp_send, ours.udp_receive, ours.rssi,
            ours.battery) == (t.device_name, t.serial_number, t.ip_address, t.tcp_port, t.udp_send, t.udp_receive,
                              t.rssi, t.battery)
    # x-io opens UDP by sending to the device's receive port and listening on its send port: imurig listens there
    assert ours.udp_url == f"udp://:{t.udp_send}" and ours.tcp_url == f"tcp://{t.ip_address}:{t.tcp_port}"


def test_announcement_parsing_edges():
    old = dict(ANNOUNCEMENT)
    old["serial"] = old.pop("sn")                                   # the key of x-io's early manuals (v0.11)
    assert parse_ximu3_announcement(json.dumps(old).encode()).serial_number == "01234567"
    no_ip = {k: v for k, v in ANNOUNCEMENT.items() if k != "ip"}
    assert parse_ximu3_announcement(json.dumps(no_ip).encode(), "192.168.4.1").tcp_url == "tcp://192.168.4.1:7000"
    for junk in (b"", b"\xff\xfe", b"[1, 2]", b'{"ping": null}', b"A,1000,0.1,0.2,0.3\r\n"):
        assert parse_ximu3_announcement(junk) is None


def test_ble_sightings_say_what_each_looks_like_and_how_to_open_it():
    dot = MemoryDevice("D4:22:CD:00:A6:83", "Movella DOT", -70, (ble.MOVELLA_DOT.services[0],))
    keyboard = MemoryDevice("11:22:33:44:55:66", "Keyboard K380", -40)
    unnamed_wt = MemoryDevice("E3:A5:E2:DC:32:56", "", -90, (ble.WITMOTION_BLE.services[0],))   # by its service
    backend = MemoryBackend([keyboard, dot, witmotion_memory_device(), unnamed_wt])
    seen = scan_ble(0.1, backend)
    assert [(s.address, s.profile.key if s.profile else None, s.readable) for s in seen] == [
        ("C1:D2:E3:F4:A5:B6", "witmotion-ble", True), ("E3:A5:E2:DC:32:56", "witmotion-ble", True),
        ("D4:22:CD:00:A6:83", "movella-dot", False), ("11:22:33:44:55:66", None, False)]
    assert seen[0].url == "ble://C1:D2:E3:F4:A5:B6"
    assert seen[0].as_json() == {"kind": "ble", "name": "WT901BLE68", "address": "C1:D2:E3:F4:A5:B6", "rssi": -58,
                                 "looks_like": "witmotion-ble", "protocol": "witmotion-ble",
                                 "port": "ble://C1:D2:E3:F4:A5:B6"}
    assert seen[2].as_json()["port"] is None
    # the URL it prints opens the device
    link = ble.open_ble(seen[0].url, backend=backend)
    assert link.protocol == "witmotion-ble"
    link.close()
    found = discover(ble=True, network=False, ble_backend=MemoryBackend(unavailable="Bluetooth is off"))
    assert found.ble is None and found.ble_error == "Bluetooth LE: Bluetooth is off" and found.network is None


def test_devices_ble_table_lists_the_imus_and_all_lists_the_rest(monkeypatch):
    from imurig.drivers.links import discovery

    dot = MemoryDevice("D4:22:CD:00:A6:83", "Movella DOT", -70, (ble.MOVELLA_DOT.services[0],))
    keyboard = MemoryDevice("11:22:33:44:55:66", "Keyboard K380", -40)
    monkeypatch.setattr(discovery, "BleakBackend", lambda: MemoryBackend([keyboard, dot, witmotion_memory_device()]))
    table = run_cli("devices", "--ble", "--seconds", "0.1")
    assert table.stdout.splitlines() == [
        "name         address            rssi     looks like         open with",
        "WT901BLE68   C1:D2:E3:F4:A5:B6  -58 dBm  WitMotion BLE 5.0  --port ble://C1:D2:E3:F4:A5:B6",
        "Movella DOT  D4:22:CD:00:A6:83  -70 dBm  Movella DOT        no decoder in imurig"]
    assert table.stderr == ""
    every = run_cli("devices", "--ble", "--all", "--json", "--seconds", "0.1")
    assert [json.loads(line)["address"] for line in every.stdout.splitlines()] == [
        "C1:D2:E3:F4:A5:B6", "D4:22:CD:00:A6:83", "11:22:33:44:55:66"]
    monkeypatch.setattr(discovery, "BleakBackend", lambda: MemoryBackend([keyboard]))
    none = run_cli("devices", "--ble", "--seconds", "0.1")
    assert none.returncode == 0 and none.stdout == ""
    assert none.stderr.startswith("imurig devices: no BLE device imurig can read seen in 0.1 s (1 other device "
                                  "seen; --all lists them)")


@pytest.mark.skipif(sys.platform != "linux", reason="bleak reaches BlueZ over D-Bus only on Linux")
def test_ble_where_bluetooth_cannot_be_used_prints_one_line_and_exits_0():
    """--ble on a machine without a D-Bus to reach BlueZ through (the system bus address pointed at nothing, so
    the real bleak backend fails the same way on any Linux machine): one line on stderr, nothing on stdout, exit 0
    (an inventory of what this machine has, as 'no serial ports found' is)."""
    env = dict(os.environ, DBUS_SYSTEM_BUS_ADDRESS="unix:path=/nonexistent/imurig-test/system_bus_socket")
    proc = subprocess.run([sys.executable, "-m", "imurig.cli", "devices", "--ble", "--seconds", "0.5"], cwd=ROOT,
                          env=env, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0 and proc.stdout == ""
    (line,) = proc.stderr.splitlines()
    assert line.startswith("imurig devices: Bluetooth LE: no D-Bus system bus to reach BlueZ through: start D-Bus")
