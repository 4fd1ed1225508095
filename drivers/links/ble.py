"""Bluetooth LE links (``ble://ADDRESS``, ``ble://NAME``, ``ble://ADDRESS?notify=UUID``): a device's notifications
through ``bleak``, each notification one chunk with its host receive time (never joined: the decoder sees exactly
what the device sent, and a recording replays it read for read).

Three layers, so that all but a few lines run without a radio:

- :class:`BleBackend`, the few calls a link needs of a BLE stack: scan, connect (with a disconnected callback),
  start notifications, write, disconnect. :class:`BleakBackend` is the real one (bleak's asyncio API run on one
  event loop in one daemon thread that every link shares); :class:`MemoryBackend` is a stack in memory that tests
  and simulators feed with recorded notification payloads.
- :func:`open_ble` finds the device (by address or advertised name: a scan that stops at the first match), connects,
  and picks the characteristic: the vendor's documented one (:data:`PROFILES`) or the ``?notify=UUID`` given.
- :class:`BleLink`, the :class:`~imurig.drivers.links.base.Link` a live source reads: the notification callback
  (bleak's thread) stamps ``time.monotonic()``, queues the payload and writes a byte to a pipe whose read end is
  :meth:`BleLink.fileno`, so the source's ``select`` wakes as for a serial port.

Which lines only real hardware exercises: the bodies of :class:`BleakBackend`'s coroutines that call bleak —
``_scan`` (``BleakScanner`` with a detection callback), ``_connect`` (``BleakClient.connect`` and its services),
``_start_notify``, ``_write`` (``write_gatt_char``), ``_disconnect`` — and bleak calling the disconnected
callback. Everything above them (choosing the device and the characteristic, every message, :class:`BleLink`) is
tested through :class:`MemoryBackend`, and :class:`BleakBackend`'s reading of bleak's failures (bleak missing, no
D-Bus, no adapter, adapter off, BlueZ not running) with the failure injected into bleak (tests/test_ble_link.py).
"""
from __future__ import annotations

import asyncio
import concurrent.futures
import errno
import os
import re
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Callable, Protocol
from urllib.parse import parse_qsl

from imurig.drivers.links.address import BLE_MAC, LinkAddress, parse_link
from imurig.drivers.links.base import LinkLost
from imurig.errors import InputError

#: how long a scan for a device given by name goes on after the first match, to see another device of the same
#: name (two identical sensors in one rig): opening one of them at random would be worse than asking (s)
NAME_SETTLE_S = 1.5
#: the most notifications one read_chunks takes (the rest wait for the next pass, as for the socket links)
MAX_NOTIFICATIONS_PER_READ = 512
#: time the real backend allows a connected device to answer a start-notify, write or disconnect (s)
GATT_TIMEOUT_S = 10.0

_UUID = re.compile(r"^[0-9a-f]{8}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{12}$")


# --- what the vendors document ------------------------------------------------------------------------------------

@dataclass(frozen=True)
class BleProfile:
    """A device family by its GATT layout: ``markers`` (characteristics whose presence identifies it), the
    characteristic that ``notify``-s the data and the one commands are written to, the imurig ``protocol`` that
    decodes the notifications (None: imurig has no decoder for them), and what it advertises (``services``,
    ``name_prefixes``) for discovery."""

    key: str
    label: str
    protocol: str | None
    notify: str
    write: str | None
    markers: tuple[str, ...]
    services: tuple[str, ...] = ()
    name_prefixes: tuple[str, ...] = ()


#: WitMotion's BLE 5.0 modules (WT901BLECL and kin): service ffe5, notify ffe4 (20-byte ``55 61`` frames, one per
#: notification), write ffe9 (``FF AA`` commands). WitMotion's UUIDs end in ...00805f9a34fb, not the SIG base
#: ...00805f9b34fb, so the 16-bit short forms do not expand to them.
WITMOTION_BLE = BleProfile(
    key="witmotion-ble", label="WitMotion BLE 5.0", protocol="witmotion-ble",
    notify="0000ffe4-0000-1000-8000-00805f9a34fb", write="0000ffe9-0000-1000-8000-00805f9a34fb",
    markers=("0000ffe4-0000-1000-8000-00805f9a34fb",),
    services=("0000ffe5-0000-1000-8000-00805f9a34fb",), name_prefixes=("WT",))
#: Movella (Xsens) DOT: the measurement service 15172000-… (control 15172001, long/medium/short payloads
#: 15172002/3/4) of Movella's "DOT BLE Services Specification". Recognised so that a DOT gets a clear message;
#: imurig has no decoder for its payloads (a DOT also has to be told which payload to send before it notifies).
MOVELLA_DOT = BleProfile(
    key="movella-dot", label="Movella DOT", protocol=None,
    notify="15172004-4947-11e9-8646-d663bd873d93", write="15172001-4947-11e9-8646-d663bd873d93",
    markers=("15172001-4947-11e9-8646-d663bd873d93", "15172002-4947-11e9-8646-d663bd873d93",
             "15172003-4947-11e9-8646-d663bd873d93", "15172004-4947-11e9-8646-d663bd873d93"),
    services=("15171000-4947-11e9-8646-d663bd873d93", "15172000-4947-11e9-8646-d663bd873d93"),
    name_prefixes=("Movella DOT", "Xsens DOT"))
#: every profile, in the order a connected device's characteristics are matched against them
PROFILES = (WITMOTION_BLE, MOVELLA_DOT)


def profile_by_advertisement(name: str, service_uuids) -> BleProfile | None:
    """The profile a device looks like by what it advertises (a service UUID of the profile first, then its name
    prefix), or None."""
    services = {u.lower() for u in service_uuids}
    for profile in PROFILES:
        if services & set(profile.services):
            return profile
    for profile in PROFILES:
        if name and name.startswith(profile.name_prefixes):
            return profile
    return None


# --- the backend interface ----------------------------------------------------------------------------------------

class BleUnavailable(Exception):
    """Bluetooth LE cannot be used on this machine (no bleak, no D-Bus, no adapter, adapter off); the message says
    what to do."""


@dataclass(frozen=True)
class BleDeviceInfo:
    """A device seen advertising: ``address`` (MAC; a UUID on macOS), advertised ``name`` ("" if none), ``rssi``
    (dBm, None if unknown) and the advertised service UUIDs (lower case)."""

    address: str
    name: str = ""
    rssi: int | None = None
    service_uuids: tuple[str, ...] = ()


@dataclass(frozen=True)
class GattCharacteristic:
    """One characteristic of a connected device: ``uuid`` (lower case), ``properties`` (bleak's words: "notify",
    "indicate", "read", "write", "write-without-response", …) and the ``service`` UUID it belongs to."""

    uuid: str
    properties: tuple[str, ...] = ()
    service: str = ""

    @property
    def notifies(self) -> bool:
        return "notify" in self.properties or "indicate" in self.properties


class BleBackend(Protocol):
    """What a :class:`BleLink` needs of a BLE stack. One backend serves one link (one connected device)."""

    def scan(self, timeout_s: float, until: Callable[[BleDeviceInfo], bool] | None = None,
             settle_s: float = 0.0) -> list[BleDeviceInfo]:
        """Every device seen advertising within ``timeout_s``; stops ``settle_s`` after the first device for
        which ``until`` is true. Raises :class:`BleUnavailable`."""

    def connect(self, address: str, timeout_s: float, on_disconnect: Callable[[], None]) -> list[GattCharacteristic]:
        """Connect to the device at ``address`` (seen by the last scan) within ``timeout_s``; returns its
        characteristics. ``on_disconnect()`` is called (from any thread) when the device goes."""

    def start_notify(self, uuid: str, callback: Callable[[bytes], None]) -> None:
        """Call ``callback(payload)`` (from any thread) for every notification of characteristic ``uuid``."""

    def write(self, uuid: str, data: bytes) -> None:
        """Write ``data`` to characteristic ``uuid``."""

    def disconnect(self) -> None:
        """Disconnect (idempotent; never raises)."""


# --- the link -----------------------------------------------------------------------------------------------------

class BleLink:
    """A connected BLE device's notifications as a :class:`~imurig.drivers.links.base.Link` (:func:`open_ble`).

    ``device`` (:class:`BleDeviceInfo`), ``notify_uuid``, ``write_uuid`` (None: nothing to write to), ``profile``
    (:class:`BleProfile` or None) and ``protocol`` (the imurig protocol its notifications are in, or None) say what
    was opened; ``notifications`` counts what arrived."""

    transport = "ble"

    def __init__(self, address: LinkAddress, backend: BleBackend, device: BleDeviceInfo, notify_uuid: str,
                 write_uuid: str | None, profile: BleProfile | None) -> None:
        self.url = address.url
        self.address = address
        self.device = device
        self.notify_uuid = notify_uuid
        self.write_uuid = write_uuid
        self.profile = profile
        self.protocol = profile.protocol if profile is not None else None
        self.notifications = 0
        self._backend = backend
        self._chunks: deque[tuple[float, bytes]] = deque()
        self._lost: str | None = None
        self._closed = False
        self._lock = threading.Lock()        # the pipe is not written once it is closed (its number may be reused)
        self._wake_r, self._wake_w = os.pipe()
        os.set_blocking(self._wake_r, False)
        os.set_blocking(self._wake_w, False)

    # called by the backend, from its thread
    def _on_notification(self, payload: bytes) -> None:
        self._chunks.append((time.monotonic(), bytes(payload)))
        self.notifications += 1
        self._wake()

    def _on_disconnect(self) -> None:
        if self._lost is None:
            self._lost = f"{self._label()} disconnected"
        self._wake()

    def _wake(self) -> None:
        with self._lock:
            if self._closed:
                return
            try:
                os.write(self._wake_w, b"\x01")
            except BlockingIOError:          # the pipe is full: the reader has 64 KiB of wake-ups waiting already
                pass

    def _label(self) -> str:
        return f"{self.device.name} ({self.device.address})" if self.device.name else self.device.address

    # the Link interface
    def fileno(self) -> int:
        return self._wake_r

    def read_chunks(self) -> list[tuple[float, bytes]]:
        if self._closed:                      # its descriptors may belong to another file by now
            raise LinkLost(errno.EBADF, f"{self.url}: the link is closed")
        # The loss is read first: once it is set, every notification from before it is queued (the backend calls
        # back in order), so an empty queue after it means nothing is left to hand over.
        lost = self._lost
        # Drain the wake-ups, then take the queue: a notification that lands in between is taken now and leaves a
        # wake-up behind (one empty read later), never a payload without a wake-up.
        try:
            while os.read(self._wake_r, 4096):
                pass
        except BlockingIOError:
            pass
        except OSError as exc:               # closed under us
            raise LinkLost(exc.errno, f"{self.url}: the link is closed") from exc
        chunks = self._chunks
        out = [chunks.popleft() for _ in range(min(len(chunks), MAX_NOTIFICATIONS_PER_READ))]
        if lost is not None and not out:
            raise LinkLost(errno.ENOTCONN, f"{self.url}: {lost}")
        if chunks or self._lost is not None:  # more to take, or the loss to raise: the reader comes back
            self._wake()
        return out

    def write(self, data: bytes) -> int:
        """Write ``data`` to the device's write characteristic; returns the bytes sent (0 if it has none)."""
        if self.write_uuid is None:
            return 0
        self._backend.write(self.write_uuid, bytes(data))
        return len(data)

    def close(self) -> None:
        with self._lock:
            if self._closed:
                return
            self._closed = True
            os.close(self._wake_r)
            os.close(self._wake_w)
        self._backend.disconnect()

    def describe(self) -> dict:
        return {"transport": "ble", "device": self.device.address, "name": self.device.name,
                "notify": self.notify_uuid, "write": self.write_uuid,
                "profile": self.profile.key if self.profile is not None else None}


# --- opening ------------------------------------------------------------------------------------------------------

def _target_and_options(address: LinkAddress) -> tuple[str, str | None, str | None]:
    """``ble://TARGET[?notify=UUID[&write=UUID]]`` -> (TARGET, notify, write)."""
    target, _, query = address.device.partition("?")
    options = {"notify": None, "write": None}
    for key, value in parse_qsl(query, keep_blank_values=True):
        if key not in options:
            raise InputError(f"{address.url}: unknown option {key!r}; a BLE address takes ?notify=UUID and "
                             f"&write=UUID", param="port")
        value = value.strip().lower()
        if not _UUID.match(value):
            raise InputError(f"{address.url}: {key}={value!r} is not a full 128-bit UUID "
                             f"(0000ffe4-0000-1000-8000-00805f9a34fb); 'imurig devices --ble' or the error of a "
                             f"plain ble://{target} lists the device's characteristics", param="port")
        options[key] = value
    if not target:
        raise InputError(f"{address.url}: give the BLE device's address or name before the '?'", param="port")
    return target, options["notify"], options["write"]


def _seen_list(seen: list[BleDeviceInfo], limit: int = 12) -> str:
    if not seen:
        return "none"
    ordered = sorted(seen, key=lambda d: (d.rssi is None, -(d.rssi or 0)))
    items = [f"{d.name} ({d.address})" if d.name else d.address for d in ordered[:limit]]
    more = f", and {len(seen) - limit} more" if len(seen) > limit else ""
    return ", ".join(items) + more


def _characteristic_list(chars: list[GattCharacteristic], limit: int = 24) -> str:
    if not chars:
        return "none"
    items = [f"{c.uuid} ({', '.join(c.properties) or '-'})" for c in chars[:limit]]
    more = f", and {len(chars) - limit} more" if len(chars) > limit else ""
    return "; ".join(items) + more


def _choose_characteristic(url: str, target: str, label: str, chars: list[GattCharacteristic], notify: str | None,
                           write: str | None) -> tuple[str, str | None, BleProfile | None]:
    by_uuid = {c.uuid: c for c in chars}
    if write is not None and write not in by_uuid:
        raise InputError(f"{url}: {label} has no characteristic {write} to write to; its characteristics: "
                         f"{_characteristic_list(chars)}", param="port")
    if notify is not None:
        if notify not in by_uuid or not by_uuid[notify].notifies:
            raise InputError(f"{url}: {label} has no characteristic {notify} that notifies; its characteristics: "
                             f"{_characteristic_list(chars)}", param="port")
        profile = next((p for p in PROFILES if p.notify == notify), None)
        if write is None and profile is not None and profile.write in by_uuid:
            write = profile.write
        return notify, write, profile
    for profile in PROFILES:
        if not any(m in by_uuid for m in profile.markers):
            continue
        if profile.protocol is None:
            raise InputError(f"{url}: {label} looks like a {profile.label} (it has {profile.markers[0]}), and imurig "
                             f"has no decoder for its notifications; to record them raw anyway, give "
                             f"ble://{target}?notify=UUID", param="port")
        if profile.notify not in by_uuid or not by_uuid[profile.notify].notifies:
            continue
        return profile.notify, write or (profile.write if profile.write in by_uuid else None), profile
    raise InputError(f"{url}: {label} has no characteristic imurig reads ({WITMOTION_BLE.label} notifies on "
                     f"{WITMOTION_BLE.notify}); its characteristics: {_characteristic_list(chars)}; to read one, "
                     f"give ble://{target}?notify=UUID", param="port")


def open_ble(address: LinkAddress | str, timeout_s: float = 10.0, backend: BleBackend | None = None) -> BleLink:
    """Open the BLE device ``address`` (``ble://ADDRESS``, ``ble://NAME``, optionally ``?notify=UUID&write=UUID``)
    within ``timeout_s`` for the scan and again for the connection, through ``backend`` (default: bleak), and start
    its notifications: a :class:`BleLink`.

    Raises :class:`InputError` naming the address, one line each: bleak not installed, Bluetooth unusable (no
    D-Bus, no adapter, adapter off, BlueZ not running), the device not seen (with what was seen), two devices of
    that name, the connection failing, the device without a characteristic imurig reads (with its
    characteristics), a device imurig has no decoder for (which it looks like)."""
    if isinstance(address, str):
        address = parse_link(address)
    url = address.url
    target, notify, write = _target_and_options(address)
    by_address = bool(BLE_MAC.match(target)) or bool(_UUID.match(target.lower()))

    def matches(info: BleDeviceInfo) -> bool:
        return info.address.upper() == target.upper() if by_address else info.name == target

    try:
        if backend is None:
            backend = BleakBackend()
        seen = backend.scan(timeout_s, until=matches, settle_s=0.0 if by_address else NAME_SETTLE_S)
    except BleUnavailable as exc:
        raise InputError(f"{url}: {exc}", param="port") from exc
    except Exception as exc:                 # bleak's errors (another scan in progress), a timeout
        raise InputError(f"{url}: the scan for BLE devices failed ({exc or type(exc).__name__}); try again",
                         param="port") from exc
    found = [d for d in seen if matches(d)]
    if not found:
        what = "with address" if by_address else "named"
        raise InputError(f"{url}: no BLE device {what} {target!r} seen in {timeout_s:g} s (is it on, in range, and "
                         f"not connected to another host such as a phone app?); seen: {_seen_list(seen)}",
                         param="port")
    if len(found) > 1:
        raise InputError(f"{url}: {len(found)} BLE devices are named {target!r} ("
                         f"{', '.join(d.address for d in found)}): give the one to open by its address "
                         f"(ble://{found[0].address})", param="port")
    device = found[0]
    label = f"{device.name} ({device.address})" if device.name else device.address
    opened: list[BleLink] = []              # the disconnected callback is given before the link exists

    def on_disconnect() -> None:
        if opened:
            opened[0]._on_disconnect()

    try:
        chars = backend.connect(device.address, timeout_s, on_disconnect)
    except BleUnavailable as exc:
        raise InputError(f"{url}: {exc}", param="port") from exc
    except Exception as exc:                 # bleak's errors, a timeout, an OSError from the stack
        backend.disconnect()
        raise InputError(f"{url}: could not connect to {label} within {timeout_s:g} s ({exc or type(exc).__name__}); "
                         f"is it in range, and not connected to another host such as a phone app?",
                         param="port") from exc
    try:
        notify_uuid, write_uuid, profile = _choose_characteristic(url, target, label, chars, notify, write)
    except InputError:
        backend.disconnect()
        raise
    link = BleLink(address, backend, device, notify_uuid, write_uuid, profile)
    opened.append(link)
    try:
        backend.start_notify(notify_uuid, link._on_notification)
    except Exception as exc:
        link.close()
        raise InputError(f"{url}: {label} did not start notifications on {notify_uuid} ({exc or type(exc).__name__})",
                         param="port") from exc
    return link


# --- an in-memory stack (tests, simulators) -----------------------------------------------------------------------

@dataclass
class MemoryDevice:
    """A device of :class:`MemoryBackend`: what it advertises and the characteristics it has."""

    address: str
    name: str = ""
    rssi: int | None = -60
    service_uuids: tuple[str, ...] = ()
    characteristics: tuple[GattCharacteristic, ...] = ()


def witmotion_memory_device(address: str = "C1:D2:E3:F4:A5:B6", name: str = "WT901BLE68",
                            rssi: int | None = -58) -> MemoryDevice:
    """A :class:`MemoryDevice` with WitMotion BLE 5.0's GATT layout (service ffe5: notify ffe4, write ffe9)."""
    service = WITMOTION_BLE.services[0]
    return MemoryDevice(address, name, rssi, (service,), (
        GattCharacteristic(WITMOTION_BLE.notify, ("notify",), service),
        GattCharacteristic(WITMOTION_BLE.write, ("write-without-response", "write"), service)))


@dataclass
class MemoryBackend:
    """A BLE stack in memory (:class:`BleBackend`): ``devices`` in range; ``unavailable`` (a message) makes every
    call fail as a machine without Bluetooth does; ``connect_error`` makes connecting fail. The feeding side:
    :meth:`notify` delivers a payload as the device would, :meth:`drop` disconnects from the device's side;
    ``written`` keeps every write."""

    devices: list[MemoryDevice] = field(default_factory=list)
    unavailable: str | None = None
    connect_error: Exception | None = None
    written: list[tuple[str, bytes]] = field(default_factory=list)
    connected: MemoryDevice | None = None
    _callbacks: dict = field(default_factory=dict)
    _on_disconnect: Callable[[], None] | None = None

    def scan(self, timeout_s, until=None, settle_s=0.0):
        if self.unavailable:
            raise BleUnavailable(self.unavailable)
        return [BleDeviceInfo(d.address, d.name, d.rssi, tuple(d.service_uuids)) for d in self.devices]

    def connect(self, address, timeout_s, on_disconnect):
        if self.unavailable:
            raise BleUnavailable(self.unavailable)
        if self.connect_error is not None:
            raise self.connect_error
        self.connected = next(d for d in self.devices if d.address == address)
        self._on_disconnect = on_disconnect
        return list(self.connected.characteristics)

    def start_notify(self, uuid, callback):
        self._callbacks[uuid] = callback

    def write(self, uuid, data):
        if self.connected is None:
            raise OSError(errno.ENOTCONN, "not connected")
        self.written.append((uuid, bytes(data)))

    def disconnect(self):
        self.connected = None
        self._callbacks.clear()

    # the device's side
    def notify(self, payload: bytes, uuid: str | None = None) -> None:
        """Deliver ``payload`` as a notification of ``uuid`` (default: the one notifications were started on)."""
        callback = self._callbacks.get(uuid) if uuid else next(iter(self._callbacks.values()), None)
        if callback is not None:
            callback(bytes(payload))

    def drop(self) -> None:
        """The device goes away (out of range, switched off)."""
        self._callbacks.clear()
        self.connected = None
        if self._on_disconnect is not None:
            self._on_disconnect()


# --- bleak --------------------------------------------------------------------------------------------------------

def bluetooth_unavailable_reason(exc: BaseException) -> str | None:
    """What to tell the user when bleak's ``exc`` means Bluetooth cannot be used on this machine (and what to do),
    or None when it is about the device."""
    from bleak.exc import BleakBluetoothNotAvailableError, BleakDBusError

    if isinstance(exc, BleakBluetoothNotAvailableError):
        reason = getattr(exc.reason, "name", "")
        if reason == "NO_BLUETOOTH":
            return ("no Bluetooth adapter found: plug one in, or enable it ('bluetoothctl list' shows adapters, "
                    "'rfkill list' blocked ones)")
        if reason == "NO_BLE_CENTRAL_ROLE":
            return "the Bluetooth adapter cannot scan for BLE devices (no 'central' role): use a Bluetooth 4.0+ adapter"
        if reason == "POWERED_OFF":
            return ("Bluetooth is off: turn it on ('bluetoothctl power on'; 'rfkill unblock bluetooth' if it is "
                    "blocked)")
        if reason.startswith("DENIED"):
            return (f"access to Bluetooth was denied ({exc.args[0]}): allow this program to use Bluetooth (on Linux "
                    f"run it as a user in the 'bluetooth' group)")
        return f"Bluetooth is not available ({exc.args[0]})"
    if isinstance(exc, BleakDBusError):
        name = exc.dbus_error
        if name.endswith(("ServiceUnknown", "NameHasNoOwner")):
            return "BlueZ is not running (no org.bluez on D-Bus): start it ('sudo systemctl start bluetooth')"
        if name.endswith("NotReady"):
            return "Bluetooth is off: turn it on ('bluetoothctl power on')"
        if name.endswith(("AccessDenied", "NotPermitted", "NotAuthorized")):
            return (f"access to Bluetooth was denied ({name}): run as a user in the 'bluetooth' group, or allow it in "
                    f"the D-Bus policy")
        return None
    if isinstance(exc, (FileNotFoundError, ConnectionRefusedError)):
        return ("no D-Bus system bus to reach BlueZ through: start D-Bus and BlueZ ('sudo systemctl start dbus "
                "bluetooth'); in a container, share the host's /run/dbus")
    if isinstance(exc, PermissionError):
        return "no permission to use the D-Bus system bus (BlueZ): run as a user in the 'bluetooth' group"
    return None


class _LoopThread:
    """One asyncio loop in one daemon thread for every bleak call of the process (bleak is asyncio; the sources
    are threads)."""

    _instance: _LoopThread | None = None
    _guard = threading.Lock()

    @classmethod
    def get(cls) -> _LoopThread:
        with cls._guard:
            if cls._instance is None:
                cls._instance = cls()
            return cls._instance

    def __init__(self) -> None:
        self.loop = asyncio.new_event_loop()
        threading.Thread(target=self.loop.run_forever, name="imurig-ble", daemon=True).start()

    def run(self, coro, timeout_s: float):
        future = asyncio.run_coroutine_threadsafe(coro, self.loop)
        try:
            return future.result(timeout_s)
        except concurrent.futures.TimeoutError:
            future.cancel()
            raise TimeoutError(f"no answer within {timeout_s:g} s") from None


class BleakBackend:
    """:class:`BleBackend` on ``bleak`` (BlueZ over D-Bus on Linux, CoreBluetooth, WinRT). Raises
    :class:`BleUnavailable` when bleak is not installed or Bluetooth cannot be used here."""

    def __init__(self) -> None:
        try:
            import bleak
        except ImportError as exc:
            raise BleUnavailable("the bleak package (Bluetooth LE) is not installed: pip install bleak "
                                 "(or pip install \"imurig[ble]\")") from exc
        self._bleak = bleak
        self._loop = _LoopThread.get()
        self._seen: dict = {}                # address -> bleak's BLEDevice of the last scan (BlueZ connects to it)
        self._client = None

    def _call(self, coro, timeout_s: float):
        try:
            return self._loop.run(coro, timeout_s)
        except Exception as exc:
            reason = bluetooth_unavailable_reason(exc)
            if reason is not None:
                raise BleUnavailable(reason) from exc
            raise

    def scan(self, timeout_s, until=None, settle_s=0.0):
        return self._call(self._scan(timeout_s, until, settle_s), timeout_s + settle_s + GATT_TIMEOUT_S)

    def connect(self, address, timeout_s, on_disconnect):
        return self._call(self._connect(address, timeout_s, on_disconnect), timeout_s + GATT_TIMEOUT_S)

    def start_notify(self, uuid, callback):
        self._call(self._start_notify(uuid, callback), GATT_TIMEOUT_S)

    def write(self, uuid, data):
        self._call(self._write(uuid, data), GATT_TIMEOUT_S)

    def disconnect(self):
        if self._client is None:
            return
        try:
            self._call(self._disconnect(), GATT_TIMEOUT_S)
        except Exception:                    # gone already: nothing left to close
            pass

    # The coroutines below are what only real hardware exercises (module docstring).
    async def _scan(self, timeout_s, until, settle_s):
        seen: dict[str, BleDeviceInfo] = {}
        matched = asyncio.Event()

        def on_advertisement(device, adv) -> None:
            info = BleDeviceInfo(device.address, adv.local_name or device.name or "", adv.rssi,
                                 tuple(u.lower() for u in adv.service_uuids))
            seen[device.address] = info
            self._seen[device.address] = device
            if until is not None and until(info):
                matched.set()

        async with self._bleak.BleakScanner(detection_callback=on_advertisement):
            try:
                await asyncio.wait_for(matched.wait(), timeout_s)
                await asyncio.sleep(settle_s)
            except asyncio.TimeoutError:
                pass
        return list(seen.values())

    async def _connect(self, address, timeout_s, on_disconnect):
        client = self._bleak.BleakClient(self._seen.get(address, address),
                                         disconnected_callback=lambda _client: on_disconnect(), timeout=timeout_s)
        await client.connect()
        self._client = client
        return [GattCharacteristic(c.uuid.lower(), tuple(c.properties), s.uuid.lower())
                for s in client.services for c in s.characteristics]

    async def _start_notify(self, uuid, callback):
        await self._client.start_notify(uuid, lambda _char, data: callback(bytes(data)))

    async def _write(self, uuid, data):
        char = self._client.services.get_characteristic(uuid)
        response = char is None or "write-without-response" not in char.properties
        await self._client.write_gatt_char(uuid, data, response=response)

    async def _disconnect(self):
        client, self._client = self._client, None
        await client.disconnect()
