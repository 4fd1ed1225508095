"""Where a link goes: ``tcp://HOST:PORT``, ``udp://[HOST]:PORT``, ``ble://ADDRESS`` or ``ble://NAME``, parsed once
(:func:`parse_link`) so every command takes the same forms and says the same thing about a wrong one."""
from __future__ import annotations

import re
from dataclasses import dataclass

from imurig.errors import InputError

#: the URL schemes a port may be given as (anything else is a device path)
LINK_SCHEMES = ("tcp", "udp", "ble")
#: a BLE device address (a MAC): six hex pairs
BLE_MAC = re.compile(r"^[0-9A-Fa-f]{2}(:[0-9A-Fa-f]{2}){5}$")


@dataclass(frozen=True)
class LinkAddress:
    """A parsed link URL: ``transport`` (tcp, udp, ble), ``host`` (tcp: required; udp: the address to listen on,
    "" for all), ``port`` (tcp/udp; 0 for ble), ``device`` (ble: a MAC address or a name; "" otherwise) and
    ``url``, the text as given (the source's port name, in events and recordings)."""

    transport: str
    url: str
    host: str = ""
    port: int = 0
    device: str = ""

    @property
    def sensor_id(self) -> str:
        """A default sensor id for a bare ``--port URL``: ``udp9000``, ``tcp9000``, ``ble_C1D2E3F4A5B6`` or the
        BLE name with anything but letters, digits, ``-`` and ``_`` dropped."""
        if self.transport in ("tcp", "udp"):
            return f"{self.transport}{self.port}"
        device = self.device.partition("?")[0]             # ble://NAME?notify=UUID: the options name nothing
        if BLE_MAC.match(device):
            return "ble_" + device.replace(":", "").upper()
        return re.sub(r"[^A-Za-z0-9_-]", "", device) or "ble"


def is_link(port: str) -> bool:
    """True when ``port`` is a link URL (``tcp://``, ``udp://``, ``ble://``), not a device path."""
    scheme, sep, _ = port.partition("://")
    return bool(sep) and scheme.lower() in LINK_SCHEMES


def parse_link(text: str) -> LinkAddress:
    """``text`` (``tcp://HOST:PORT``, ``udp://[HOST]:PORT``, ``ble://ADDRESS|NAME``) -> :class:`LinkAddress`.
    Raises :class:`InputError` naming the text and the form expected."""
    scheme, sep, rest = text.partition("://")
    scheme = scheme.lower()
    if not sep or scheme not in LINK_SCHEMES:
        raise InputError(f"{text!r}: not a link URL; give tcp://HOST:PORT, udp://[HOST]:PORT or "
                         f"ble://ADDRESS|NAME", param="port")
    rest = rest.rstrip("/")
    if scheme == "ble":
        if not rest:
            raise InputError(f"{text!r}: give the BLE device's address or name (ble://C1:D2:E3:F4:A5:B6 or "
                             f"ble://WT901BLE68); 'imurig devices --ble' lists those in range", param="port")
        return LinkAddress("ble", text, device=rest)
    host, colon, port_text = rest.rpartition(":")
    if not colon:
        host, port_text = rest, ""
    host = host.strip("[]")          # udp://[::1]:9000
    if not port_text.isdigit() or not 0 < int(port_text) < 65536:
        form = "tcp://HOST:PORT" if scheme == "tcp" else "udp://[HOST]:PORT"
        raise InputError(f"{text!r}: give a port number 1-65535 ({form})", param="port")
    if scheme == "tcp" and not host:
        raise InputError(f"{text!r}: give the host to connect to (tcp://HOST:PORT)", param="port")
    return LinkAddress(scheme, text, host=host, port=int(port_text))
