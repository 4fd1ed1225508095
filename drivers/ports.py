"""Serial ports on this machine, with their USB identity (``serial.tools.list_ports``).

A USB serial adapter gets a new ``/dev/ttyUSBn`` each time it is plugged in; its USB serial number does not change,
so that is how a source finds its device again after an unplug (or through a udev symlink whose path is stable).
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Sequence

from imurig.errors import InputError


@dataclass(frozen=True)
class PortInfo:
    """One serial port. USB fields are None for ports that are not USB (built-in UARTs, ptys)."""

    device: str
    description: str = ""
    hwid: str = ""
    vid: int | None = None
    pid: int | None = None
    serial_number: str | None = None
    manufacturer: str | None = None
    product: str | None = None
    location: str | None = None

    @property
    def usb_id(self) -> str:
        """``"VID:PID"`` in hex (``"0403:6001"``), or ``""`` for a port that is not USB."""
        if self.vid is None or self.pid is None:
            return ""
        return f"{self.vid:04x}:{self.pid:04x}"

    def as_event_fields(self) -> dict:
        """The identity of the port as JSON-able fields for an ``open`` event (only the known ones)."""
        out = {"usb_id": self.usb_id, "serial_number": self.serial_number, "manufacturer": self.manufacturer,
               "product": self.product, "description": self.description}
        return {k: v for k, v in out.items() if v not in (None, "", "n/a")}


def _known(text: str | None) -> str:
    return "" if text in (None, "n/a") else text


def _from_pyserial(info) -> PortInfo:
    return PortInfo(device=info.device, description=_known(info.description), hwid=_known(info.hwid),
                    vid=info.vid, pid=info.pid, serial_number=info.serial_number,
                    manufacturer=info.manufacturer, product=info.product, location=info.location)


def list_ports(include_links: bool = True) -> list[PortInfo]:
    """Every serial port pyserial can see, sorted by device path (symlinks such as udev names included)."""
    from serial.tools import list_ports as lp

    return sorted((_from_pyserial(p) for p in lp.comports(include_links=include_links)), key=lambda p: p.device)


def port_info(path: str) -> PortInfo | None:
    """The :class:`PortInfo` of ``path`` (a device or a symlink to one), or None if pyserial does not list it."""
    real = os.path.realpath(path)
    for info in list_ports():
        if info.device == path or os.path.realpath(info.device) == real:
            return info
    return None


def find_port_by_serial(serial_number: str, vid: int | None = None, pid: int | None = None) -> str | None:
    """The device path of the USB port with this serial number (and VID/PID when given), or None."""
    for info in list_ports(include_links=False):
        if info.serial_number == serial_number and (vid is None or info.vid == vid) and \
                (pid is None or info.pid == pid):
            return info.device
    return None


def existing_port_names() -> list[str]:
    """Device paths of the ports that exist now (for 'no such port' messages)."""
    return [p.device for p in list_ports()]


def default_sensor_id(port: str) -> str:
    """The sensor id of a port given without one: a device path's file name (``/dev/ttyUSB0`` -> ``ttyUSB0``), a
    link URL's transport and port (``udp://:9000`` -> ``udp9000``) or BLE address or name."""
    from imurig.drivers.links.address import is_link, parse_link

    if is_link(port):
        return parse_link(port).sensor_id
    return port.strip("/").rsplit("/", 1)[-1]


def sensor_ports(items: Sequence[str]) -> dict[str, str]:
    """``--port`` values ``PORT`` or ``SENSOR=PORT`` -> {sensor id: port}, in order. A port is a device path or a
    link URL (``tcp://HOST:PORT``, ``udp://[HOST]:PORT``, ``ble://ADDRESS|NAME``: :mod:`imurig.drivers.links`).
    A bare port's sensor id is its file name (``/dev/ttyUSB0`` -> ``ttyUSB0``), a bare link's its transport and
    port (``udp://:9000`` -> ``udp9000``) or BLE address or name. A link URL that does not parse raises here."""
    from imurig.drivers.links.address import is_link, parse_link

    out: dict[str, str] = {}
    for item in items:
        sensor, sep, port = item.partition("=")
        if not sep:
            sensor, port = default_sensor_id(item), item
        elif is_link(port):
            parse_link(port)
        if not sensor or not port:
            raise InputError(f"--port {item!r}: give PORT or SENSOR=PORT")
        if sensor in out:
            raise InputError(f"--port: sensor {sensor!r} is given twice")
        out[sensor] = port
    if len(set(out.values())) != len(out):
        raise InputError("--port: the same port is given twice")
    return out
