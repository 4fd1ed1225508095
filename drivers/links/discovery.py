"""Finding the IMUs imurig can open without a cable, with the ``--port`` URL for each: Bluetooth LE devices in range
(:func:`scan_ble`, which protocol each looks like by its advertised services or name) and x-IMU3s announcing
themselves on the network (:func:`listen_ximu3`). :func:`discover` runs both at once for ``imurig devices``.

x-IMU3's network announcement (x-io's x-IMU3 User Manual, "Network announcement message"): the device broadcasts,
once a second, one JSON object on UDP port 10000: ``name``, ``sn`` (serial number; ``serial`` in early manuals),
``ip``, ``port`` (its TCP server), ``send`` (the UDP port it sends its data to), ``receive`` (the UDP port it
takes commands on), ``rssi`` (Wi-Fi %, -1 in AP mode), ``battery`` (%), ``status`` (charging status), ``sync``.
So the device is opened as ``tcp://IP:PORT``, or by listening with ``udp://:SEND``.
"""
from __future__ import annotations

import errno
import ipaddress
import json
import select
import socket
import threading
import time
from dataclasses import dataclass, field

from imurig.drivers.links.ble import BleakBackend, BleBackend, BleProfile, BleUnavailable, profile_by_advertisement
from imurig.errors import InputError

#: the UDP port x-IMU3s broadcast their announcements on
XIMU3_ANNOUNCE_PORT = 10000
#: x-io's charging status numbers
CHARGING_STATUS = {0: "not connected", 1: "charging", 2: "charged", 3: "charging on hold"}


# --- Bluetooth LE -------------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class BleSighting:
    """A BLE device seen advertising: ``name``, ``address``, ``rssi`` (dBm or None), ``profile`` (what it looks like,
    :class:`~imurig.drivers.links.ble.BleProfile`, or None) and ``url``, the ``--port`` that opens it."""

    name: str
    address: str
    rssi: int | None
    profile: BleProfile | None

    @property
    def url(self) -> str:
        return f"ble://{self.address}"

    @property
    def readable(self) -> bool:
        """True when imurig has a decoder for what the device sends."""
        return self.profile is not None and self.profile.protocol is not None

    def as_json(self) -> dict:
        return {"kind": "ble", "name": self.name, "address": self.address, "rssi": self.rssi,
                "looks_like": self.profile.key if self.profile else None,
                "protocol": self.profile.protocol if self.profile else None,
                "port": self.url if self.readable else None}


def scan_ble(timeout_s: float = 4.0, backend: BleBackend | None = None) -> list[BleSighting]:
    """Every BLE device seen advertising within ``timeout_s``, the ones imurig reads first, then by signal strength.
    Raises :class:`InputError` when Bluetooth cannot be used here (bleak missing, no D-Bus, no adapter, adapter off:
    the message says what to do)."""
    try:
        if backend is None:
            backend = BleakBackend()
        seen = backend.scan(timeout_s)
    except BleUnavailable as exc:
        raise InputError(f"Bluetooth LE: {exc}") from exc
    except Exception as exc:                 # bleak's errors (another scan in progress), a timeout
        raise InputError(f"Bluetooth LE: the scan failed ({exc or type(exc).__name__}); try again") from exc
    finally:
        if backend is not None:
            backend.disconnect()
    out = [BleSighting(d.name, d.address, d.rssi, profile_by_advertisement(d.name, d.service_uuids)) for d in seen]
    return sorted(out, key=lambda s: (not s.readable, s.profile is None, -(s.rssi if s.rssi is not None else -999),
                                      s.address))


# --- x-IMU3 network announcements ---------------------------------------------------------------------------------

@dataclass(frozen=True)
class Ximu3Announcement:
    """One x-IMU3 on the network, from its announcement (module docstring): ``rssi`` and ``battery`` in % (-1 when
    not given), ``charging_status`` x-io's number, ``sender`` the address the datagram came from."""

    name: str
    serial_number: str
    ip: str
    tcp_port: int
    udp_send: int
    udp_receive: int
    rssi: int = -1
    battery: int = -1
    charging_status: int = -1
    sender: str = ""

    @property
    def tcp_url(self) -> str:
        """``tcp://IP:PORT`` of its TCP server, or "" when it announces none."""
        return f"tcp://{self.ip}:{self.tcp_port}" if self.tcp_port else ""

    @property
    def udp_url(self) -> str:
        """``udp://:SEND``, where imurig listens for its UDP stream, or "" when it announces none."""
        return f"udp://:{self.udp_send}" if self.udp_send else ""

    @property
    def charging(self) -> str:
        return CHARGING_STATUS.get(self.charging_status, "")

    def as_json(self) -> dict:
        return {"kind": "x-imu3", "name": self.name, "serial_number": self.serial_number, "ip": self.ip,
                "tcp_port": self.tcp_port, "udp_send": self.udp_send, "udp_receive": self.udp_receive,
                "rssi": self.rssi, "battery": self.battery, "charging_status": self.charging_status,
                "tcp": self.tcp_url or None, "udp": self.udp_url or None}


def _int(value, default: int) -> int:
    return int(value) if isinstance(value, (int, float)) and not isinstance(value, bool) else default


def _port(value) -> int:
    port = _int(value, 0)
    return port if 0 < port < 65536 else 0


def parse_ximu3_announcement(data: bytes, sender: str = "") -> Ximu3Announcement | None:
    """An x-IMU3 network announcement (one datagram) -> :class:`Ximu3Announcement`, or None for a datagram that is
    not one (not a JSON object, or without any of ``ip``, ``port``, ``send``). A missing or invalid ``ip`` is
    taken from ``sender``."""
    try:
        obj = json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, ValueError):
        return None
    if not isinstance(obj, dict) or not any(k in obj for k in ("ip", "port", "send")):
        return None
    ip = obj.get("ip")
    try:
        ip = str(ipaddress.IPv4Address(ip)) if isinstance(ip, str) else ""
    except ValueError:
        ip = ""
    serial = obj.get("sn", obj.get("serial", ""))
    return Ximu3Announcement(
        name=str(obj.get("name", "")), serial_number=str(serial), ip=ip or sender, tcp_port=_port(obj.get("port")),
        udp_send=_port(obj.get("send")), udp_receive=_port(obj.get("receive")), rssi=_int(obj.get("rssi"), -1),
        battery=_int(obj.get("battery"), -1), charging_status=_int(obj.get("status"), -1), sender=sender)


@dataclass
class Ximu3Listen:
    """What :func:`listen_ximu3` heard: ``devices`` (one per device, its newest announcement), ``ignored`` (other
    datagrams on the port), ``port`` and ``duration_s``."""

    devices: list[Ximu3Announcement] = field(default_factory=list)
    ignored: int = 0
    port: int = XIMU3_ANNOUNCE_PORT
    duration_s: float = 0.0


def listen_ximu3(duration_s: float = 4.0, port: int = XIMU3_ANNOUNCE_PORT, host: str = "") -> Ximu3Listen:
    """Listen ``duration_s`` on UDP ``port`` (every interface, broadcasts included) for x-IMU3 announcements.
    The socket is bound with SO_REUSEADDR, so x-io's own software may listen at the same time. Raises
    :class:`InputError` when the port cannot be listened on."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind((host, port))
    except OSError as exc:
        sock.close()
        if exc.errno == errno.EADDRINUSE:
            raise InputError(f"x-IMU3 discovery: UDP port {port} is in use by a program that does not share it: "
                             f"close it and try again", param="announce_port") from exc
        raise InputError(f"x-IMU3 discovery: cannot listen on UDP port {port} ({exc.strerror or exc})",
                         param="announce_port") from exc
    result = Ximu3Listen(port=port, duration_s=duration_s)
    latest: dict[tuple, Ximu3Announcement] = {}
    deadline = time.monotonic() + duration_s
    try:
        while (left := deadline - time.monotonic()) > 0:
            if not select.select([sock], [], [], left)[0]:
                continue
            data, (sender, _) = sock.recvfrom(65536)
            found = parse_ximu3_announcement(data, sender)
            if found is None:
                result.ignored += 1
                continue
            # the same device announces every second: keep its newest (rssi, battery change), as x-io's API does
            latest[(found.serial_number, found.ip, found.tcp_port, found.udp_send, found.udp_receive)] = found
    finally:
        sock.close()
    result.devices = sorted(latest.values(), key=lambda d: (d.name, d.ip, d.serial_number))
    return result


# --- both ---------------------------------------------------------------------------------------------------------

@dataclass
class Discovery:
    """What :func:`discover` found: BLE ``ble`` (or ``ble_error``, one line), x-IMU3 announcements ``network``
    (or ``network_error``); None for what was not asked."""

    ble: list[BleSighting] | None = None
    ble_error: str | None = None
    network: Ximu3Listen | None = None
    network_error: str | None = None


def discover(ble: bool = True, network: bool = True, seconds: float = 4.0,
             announce_port: int = XIMU3_ANNOUNCE_PORT, ble_backend: BleBackend | None = None) -> Discovery:
    """Scan BLE and listen for x-IMU3 announcements for ``seconds``, both at once; a part that cannot run (no
    Bluetooth here, the port taken) leaves its one-line reason in the result and does not stop the other."""
    out = Discovery()

    def listen() -> None:
        try:
            out.network = listen_ximu3(seconds, announce_port)
        except InputError as exc:
            out.network_error = str(exc)

    listener = threading.Thread(target=listen, name="imurig-discovery", daemon=True) if network else None
    if listener is not None:
        listener.start()
    if ble:
        try:
            out.ble = scan_ble(seconds, ble_backend)
        except InputError as exc:
            out.ble_error = str(exc)
    if listener is not None:
        listener.join()
    return out
