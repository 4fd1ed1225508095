"""What a link gives the live source: its reads, each with its host receive time, and a descriptor to wait on.

The source (:class:`~imurig.drivers.serial_source.SerialSource`) waits on :meth:`Link.fileno` with ``select``
(alone, or in the shared :class:`~imurig.drivers.read_loop.ReadLoop`), then takes :meth:`Link.read_chunks` and
handles each chunk as one read of a serial port: recorded verbatim with its receive time, then decoded. A link
that is gone raises :class:`LinkLost` from ``read_chunks``; the source then closes it and reconnects with the
serial back-off (opening the same address again).
"""
from __future__ import annotations

from typing import Protocol


class LinkLost(OSError):
    """The link is gone (the peer closed the connection, the BLE device disconnected): the source reconnects."""


class Link(Protocol):
    """An open link (see the module docstring)."""

    #: "tcp", "udp" or "ble"
    transport: str
    #: the address as given (``tcp://127.0.0.1:9000``)
    url: str

    def fileno(self) -> int:
        """A descriptor that selects readable while chunks are waiting (or the link was lost)."""

    def read_chunks(self) -> list[tuple[float, bytes]]:
        """Every chunk waiting, oldest first, without blocking: ``[(host receive time s (time.monotonic), bytes)]``
        (a TCP read, a datagram, a notification); empty when nothing is waiting. Raises :class:`LinkLost`."""

    def write(self, data: bytes) -> int:
        """Send ``data`` to the device (a start command); returns the bytes sent."""

    def close(self) -> None:
        """Close the link (idempotent)."""

    def describe(self) -> dict:
        """JSON-able fields for the source's ``open`` event and the recording: at least ``transport`` and
        ``device`` (the peer: ``127.0.0.1:9000``, a BLE address)."""
