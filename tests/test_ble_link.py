"""The BLE link (drivers/links/ble.py) without a radio: the real WT901BLECL capture cut into its 20-byte notifications
through the in-memory backend, the link's wake-ups and loss, every bad-input message, and bleak's own failure paths
(bleak missing, no D-Bus, no adapter, adapter off) injected into the real bleak backend."""
from __future__ import annotations

import dataclasses
import select
import sys
import threading
import time

import pytest

from conftest import DATA
from imurig.drivers.links import ble
from imurig.drivers.links.base import LinkLost
from imurig.drivers.links.ble import (MemoryBackend, MemoryDevice, GattCharacteristic, open_ble,
                                      witmotion_memory_device)
from imurig.drivers.links.open import open_link
from imurig.drivers.protocols import make_decoder
from imurig.errors import InputError

CAPTURE = DATA / "witmotion" / "wt901blecl50_ble_0x61_frames.bin"
MAC = "C1:D2:E3:F4:A5:B6"


def notifications() -> list[bytes]:
    """The capture as the device sent it: one 20-byte 55 61 frame per notification."""
    data = CAPTURE.read_bytes()
    assert len(data) % 20 == 0 and all(data[i:i + 2] == b"\x55\x61" for i in range(0, len(data), 20))
    return [data[i:i + 20] for i in range(0, len(data), 20)]


def readable(link, timeout_s: float = 0.0) -> bool:
    return bool(select.select([link], [], [], timeout_s)[0])


def values(samples):
    """What a sample says, less its time (host receive times differ between a stream and its notifications)."""
    return [dataclasses.replace(s, t_s=0.0) for s in samples]


def test_notifications_decode_to_the_same_samples_as_the_serial_stream():
    payloads = notifications()
    backend = MemoryBackend([witmotion_memory_device()])
    link = open_ble("ble://WT901BLE68", backend=backend)
    try:
        assert link.protocol == "witmotion-ble" and not readable(link)
        got: list[tuple[float, bytes]] = []

        def device():                         # the device notifies from another thread, as bleak's loop does
            for p in payloads:
                backend.notify(p)
                time.sleep(0.002)

        feeder = threading.Thread(target=device)
        feeder.start()
        deadline = time.monotonic() + 5.0
        while len(got) < len(payloads) and time.monotonic() < deadline:
            if readable(link, 0.5):
                got += link.read_chunks()
        feeder.join()
        assert not readable(link) or link.read_chunks() == []
    finally:
        link.close()
    # each notification is one chunk, as sent, in order, stamped on the host's monotonic clock
    assert [c for _, c in got] == payloads
    times = [t for t, _ in got]
    assert times == sorted(times) and times[-1] <= time.monotonic()
    assert link.notifications == len(payloads)

    ble_decoder = make_decoder("witmotion-ble", sensor_id="imu")
    from_ble = [s for t, c in got for s in ble_decoder.feed(c, t)] + ble_decoder.flush()
    serial_decoder = make_decoder("witmotion-ble", sensor_id="imu")
    from_serial = serial_decoder.feed(CAPTURE.read_bytes(), 0.0) + serial_decoder.flush()
    assert len(from_ble) == len(from_serial) == 29
    assert values(from_ble) == values(from_serial)
    assert [s.t_s for s in from_ble] == times     # each sample carries its notification's receive time
    assert ble_decoder.stats.bytes_skipped == 0


def test_a_disconnect_hands_over_what_arrived_then_raises_link_lost():
    payloads = notifications()[:3]
    backend = MemoryBackend([witmotion_memory_device()])
    link = open_ble(f"ble://{MAC.lower()}", backend=backend)     # an address matches whatever its case
    for p in payloads:
        backend.notify(p)
    backend.drop()
    assert readable(link)
    assert [c for _, c in link.read_chunks()] == payloads
    assert readable(link)                      # the loss still wakes the reader
    with pytest.raises(LinkLost, match=r"WT901BLE68 \(C1:D2:E3:F4:A5:B6\) disconnected"):
        link.read_chunks()
    link.close()
    link.close()                               # idempotent
    with pytest.raises(LinkLost):
        link.read_chunks()


def test_opened_through_open_link_with_its_description_and_writes(monkeypatch):
    backend = MemoryBackend([witmotion_memory_device()])
    link = ble.open_ble(f"ble://{MAC}", backend=backend)
    assert link.transport == "ble" and link.url == f"ble://{MAC}"
    assert link.describe() == {"transport": "ble", "device": MAC, "name": "WT901BLE68",
                               "notify": ble.WITMOTION_BLE.notify, "write": ble.WITMOTION_BLE.write,
                               "profile": "witmotion-ble"}
    unlock = bytes([0xFF, 0xAA, 0x69, 0x88, 0xB5])
    assert link.write(unlock) == 5
    assert backend.written == [(ble.WITMOTION_BLE.write, unlock)]
    link.close()
    assert backend.connected is None
    # open_link's own path reaches open_ble (and bleak: with no D-Bus to reach, one line at once on any machine)
    monkeypatch.setenv("DBUS_SYSTEM_BUS_ADDRESS", "unix:path=/nonexistent/imurig-test/system_bus_socket")
    with pytest.raises(InputError, match=r"^ble://NoSuchDevice42: "):
        open_link("ble://NoSuchDevice42", timeout_s=0.5)


def test_notify_option_reads_another_characteristic():
    service = "6e400001-b5a3-f393-e0a9-e50e24dcca9e"            # a Nordic UART: an ESP32 printing CSV lines
    tx, rx = "6e400003-b5a3-f393-e0a9-e50e24dcca9e", "6e400002-b5a3-f393-e0a9-e50e24dcca9e"
    dev = MemoryDevice("AA:BB:CC:DD:EE:FF", "esp32-imu", -70, (service,),
                       (GattCharacteristic(tx, ("notify",), service), GattCharacteristic(rx, ("write",), service)))
    backend = MemoryBackend([dev])
    link = open_ble(f"ble://esp32-imu?notify={tx.upper()}&write={rx}", backend=backend)
    backend.notify(b"1,2,3\n")
    assert [c for _, c in link.read_chunks()] == [b"1,2,3\n"]
    assert link.profile is None and link.protocol is None and link.write_uuid == rx
    link.close()


def bad(url: str, backend: MemoryBackend) -> str:
    with pytest.raises(InputError) as info:
        open_ble(url, timeout_s=3.0, backend=backend)
    message = str(info.value)
    assert "\n" not in message and message.startswith(f"{url}: ")
    return message


def test_a_device_not_seen_lists_what_was():
    backend = MemoryBackend([witmotion_memory_device(), MemoryDevice("11:22:33:44:55:66", "Keyboard K380", -80)])
    message = bad("ble://WT901BLE99", backend)
    assert "no BLE device named 'WT901BLE99' seen in 3 s" in message
    assert message.endswith("seen: WT901BLE68 (C1:D2:E3:F4:A5:B6), Keyboard K380 (11:22:33:44:55:66)")
    assert "no BLE device with address '00:11:22:33:44:55' seen" in bad("ble://00:11:22:33:44:55", backend)
    assert bad("ble://X", MemoryBackend()).endswith("seen: none")


def test_two_devices_of_one_name_ask_for_the_address():
    backend = MemoryBackend([witmotion_memory_device(), witmotion_memory_device("D1:D2:E3:F4:A5:B7")])
    message = bad("ble://WT901BLE68", backend)
    assert "2 BLE devices are named 'WT901BLE68' (C1:D2:E3:F4:A5:B6, D1:D2:E3:F4:A5:B7)" in message
    assert backend.connected is None


def test_a_device_without_the_characteristic_lists_its_characteristics():
    hr = "00002a37-0000-1000-8000-00805f9b34fb"
    hr_service = "0000180d-0000-1000-8000-00805f9b34fb"
    dev = MemoryDevice(MAC, "HRM", -50, (), (GattCharacteristic(hr, ("notify",), hr_service),))
    backend = MemoryBackend([dev])
    message = bad("ble://HRM", backend)
    assert "HRM (C1:D2:E3:F4:A5:B6) has no characteristic imurig reads" in message
    assert f"its characteristics: {hr} (notify)" in message and "give ble://HRM?notify=UUID" in message
    assert backend.connected is None                 # disconnected again
    assert f"has no characteristic {ble.WITMOTION_BLE.notify} that notifies" in bad(
        f"ble://HRM?notify={ble.WITMOTION_BLE.notify}", backend)


def test_a_movella_dot_is_recognised_and_refused():
    m = ble.MOVELLA_DOT
    dev = MemoryDevice("D4:22:CD:00:A6:83", "Movella DOT", -60, m.services,
                       tuple(GattCharacteristic(u, ("notify", "read"), m.services[1]) for u in m.markers))
    message = bad("ble://D4:22:CD:00:A6:83", MemoryBackend([dev]))
    assert "looks like a Movella DOT (it has 15172001-4947-11e9-8646-d663bd873d93)" in message
    assert "imurig has no decoder for its notifications" in message


def test_bad_options_connection_failure_and_no_bluetooth():
    wt = [witmotion_memory_device()]
    assert "unknown option 'rate'" in bad(f"ble://{MAC}?rate=100", MemoryBackend(wt))
    assert "notify='ffe4' is not a full 128-bit UUID" in bad(f"ble://{MAC}?notify=ffe4", MemoryBackend(wt))
    message = bad("ble://WT901BLE68", MemoryBackend(wt, connect_error=TimeoutError("no answer within 3 s")))
    assert "could not connect to WT901BLE68 (C1:D2:E3:F4:A5:B6) within 3 s (no answer within 3 s)" in message
    assert bad("ble://WT901BLE68", MemoryBackend(wt, unavailable="Bluetooth is off")) == \
        "ble://WT901BLE68: Bluetooth is off"


# --- the real bleak backend, with its failures injected ---------------------------------------------------------

def test_bleak_not_installed(monkeypatch):
    monkeypatch.setitem(sys.modules, "bleak", None)          # import bleak -> ImportError
    from imurig.drivers.links.discovery import scan_ble

    missing = (r"the bleak package \(Bluetooth LE\) is not installed: pip install bleak "
               r"\(or pip install \"imurig\[ble\]\"\)$")
    with pytest.raises(InputError, match=r"^ble://WT901BLE68: " + missing):
        open_ble("ble://WT901BLE68", timeout_s=1.0)
    with pytest.raises(InputError, match=r"^Bluetooth LE: " + missing):      # imurig devices --ble
        scan_ble(0.5)


def test_no_dbus_system_bus(monkeypatch):
    """bleak's BlueZ backend reaching for a D-Bus that is not there (a container, a machine without BlueZ): real
    bleak and dbus-fast code, the bus address pointed at nothing."""
    pytest.importorskip("bleak")
    if sys.platform != "linux":
        pytest.skip("bleak talks D-Bus only on Linux")
    monkeypatch.setenv("DBUS_SYSTEM_BUS_ADDRESS", "unix:path=/nonexistent/imurig-test/system_bus_socket")
    with pytest.raises(InputError, match=r"^ble://WT901BLE68: no D-Bus system bus to reach BlueZ through: start "
                                         r"D-Bus and BlueZ"):
        open_ble("ble://WT901BLE68", timeout_s=1.0)


def _failing_scanner(exc):
    class Scanner:
        def __init__(self, *args, **kwargs):
            pass

        async def __aenter__(self):
            raise exc

        async def __aexit__(self, *args):
            return False

    return Scanner


@pytest.mark.parametrize("reason, expected", [
    ("NO_BLUETOOTH", "no Bluetooth adapter found: plug one in"),
    ("POWERED_OFF", "Bluetooth is off: turn it on ('bluetoothctl power on'"),
    ("NO_BLE_CENTRAL_ROLE", "the Bluetooth adapter cannot scan for BLE devices"),
    ("DENIED_BY_SYSTEM", "access to Bluetooth was denied (policy): allow this program"),
])
def test_no_adapter_or_adapter_off(monkeypatch, reason, expected):
    bleak = pytest.importorskip("bleak")
    from bleak.exc import BleakBluetoothNotAvailableError, BleakBluetoothNotAvailableReason

    exc = BleakBluetoothNotAvailableError("policy", BleakBluetoothNotAvailableReason[reason])
    monkeypatch.setattr(bleak, "BleakScanner", _failing_scanner(exc))
    with pytest.raises(InputError) as info:
        open_ble("ble://WT901BLE68", timeout_s=1.0)
    assert str(info.value).startswith(f"ble://WT901BLE68: {expected}")


def test_bluez_not_running(monkeypatch):
    bleak = pytest.importorskip("bleak")
    from bleak.exc import BleakDBusError

    exc = BleakDBusError("org.freedesktop.DBus.Error.ServiceUnknown", ["The name org.bluez was not provided"])
    monkeypatch.setattr(bleak, "BleakScanner", _failing_scanner(exc))
    with pytest.raises(InputError, match=r"^ble://WT901BLE68: BlueZ is not running \(no org.bluez on D-Bus\): start "
                                         r"it \('sudo systemctl start bluetooth'\)$"):
        open_ble("ble://WT901BLE68", timeout_s=1.0)


def test_a_scan_that_fails_for_another_reason(monkeypatch):
    """A BlueZ error that is not about this machine's Bluetooth (another program scanning): one line, no
    traceback, for open_ble and for 'imurig devices --ble' alike."""
    bleak = pytest.importorskip("bleak")
    from bleak.exc import BleakDBusError

    from imurig.drivers.links.discovery import scan_ble

    exc = BleakDBusError("org.bluez.Error.InProgress", ["Operation already in progress"])
    monkeypatch.setattr(bleak, "BleakScanner", _failing_scanner(exc))
    with pytest.raises(InputError, match=r"^ble://WT901BLE68: the scan for BLE devices failed \(.*InProgress.*\); "
                                         r"try again$"):
        open_ble("ble://WT901BLE68", timeout_s=1.0)
    with pytest.raises(InputError, match=r"^Bluetooth LE: the scan failed \(.*InProgress.*\); try again$"):
        scan_ble(0.5)


def test_reopening_after_a_loss_through_open_link(monkeypatch):
    """What the live source does after LinkLost: open the same URL again (open_link -> open_ble with its default
    backend, here the in-memory stack in bleak's place); notifications reach the new link only."""
    backend = MemoryBackend([witmotion_memory_device()])
    monkeypatch.setattr(ble, "BleakBackend", lambda: backend)
    payloads = notifications()
    first = open_link("ble://WT901BLE68")
    backend.notify(payloads[0])
    backend.drop()
    assert [c for _, c in first.read_chunks()] == payloads[:1]
    with pytest.raises(LinkLost):
        first.read_chunks()
    first.close()
    second = open_link("ble://WT901BLE68")
    backend.notify(payloads[1])
    assert readable(second, 1.0) and [c for _, c in second.read_chunks()] == payloads[1:2]
    assert first.notifications == 1 and second.notifications == 1
    second.close()


def test_a_flood_is_handed_over_in_bounded_reads_without_losing_a_notification():
    """More notifications than one read takes (a reader that fell behind): the rest wait for the next pass, and the
    descriptor stays readable until they are taken, the loss after them included."""
    backend = MemoryBackend([witmotion_memory_device()])
    link = open_ble("ble://WT901BLE68", backend=backend)
    n = ble.MAX_NOTIFICATIONS_PER_READ + 100
    payloads = [p for _ in range(n // 29 + 1) for p in notifications()][:n]
    for p in payloads:
        backend.notify(p)
    backend.drop()
    reads = []
    while True:
        assert readable(link)
        try:
            reads.append(link.read_chunks())
        except LinkLost:
            break
    assert [len(r) for r in reads] == [ble.MAX_NOTIFICATIONS_PER_READ, 100]
    assert [c for r in reads for _, c in r] == payloads
    link.close()


def test_a_live_source_on_a_ble_port_records_each_notification_and_reconnects(monkeypatch, tmp_path):
    """``SerialSource("ble://NAME")`` as ``imurig live`` and ``record`` open it (bleak's place taken by the in-memory
    stack): every notification one raw read of the recording, the samples those of the capture decoded as one
    serial stream, and a disconnect reconnected with the gap flagged."""
    from _serial_helpers import FAST_BACKOFF, wait_until
    from imurig.drivers.recording import RecordingWriter, read_recording
    from imurig.drivers.sample import FLAG_GAP_BEFORE
    from imurig.drivers.serial_source import SerialSource

    backend = MemoryBackend([witmotion_memory_device()])
    monkeypatch.setattr(ble, "BleakBackend", lambda: backend)
    payloads = notifications()
    out = tmp_path / "ble.mcap"
    with RecordingWriter(out) as writer:
        src = SerialSource("ble://WT901BLE68", None, "witmotion-ble", recorder=writer, **FAST_BACKOFF).start()
        assert src.sensor_id == "WT901BLE68"
        for p in payloads[:20]:
            backend.notify(p)
        assert wait_until(lambda: src.status.reads == 20, 5.0)
        backend.drop()
        assert src.wait_for_event("reconnect", 5.0) is not None
        for p in payloads[20:]:
            backend.notify(p)
        assert wait_until(lambda: src.status.reads == len(payloads), 5.0)
        got = src.drain()
        src.stop()
        got += src.drain()
    decoder = make_decoder("witmotion-ble", sensor_id="WT901BLE68")
    serial = decoder.feed(CAPTURE.read_bytes(), 0.0) + decoder.flush()
    unflagged = [dataclasses.replace(s, flags=s.flags & ~FLAG_GAP_BEFORE) for s in got]
    assert values(unflagged) == values(serial) and len(got) == len(payloads)
    assert [i for i, s in enumerate(got) if s.flags & FLAG_GAP_BEFORE] == [20]
    rec = read_recording(out)
    assert [d for _, d in rec.raw["ble://WT901BLE68"]] == payloads
    opened = [e for _, e in rec.events if e.get("event") == "open"]
    assert len(opened) == 2 and opened[0]["transport"] == "ble" and opened[0]["device"] == "C1:D2:E3:F4:A5:B6"
