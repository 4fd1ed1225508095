"""Open a link by its URL: the one place that knows which module serves which transport."""
from __future__ import annotations

from imurig.drivers.links.address import parse_link


def open_link(url: str, timeout_s: float = 2.0):
    """Open the link ``url`` (``tcp://``, ``udp://``, ``ble://``): a :class:`~imurig.drivers.links.base.Link`.
    Raises :class:`~imurig.errors.InputError` naming the address when it cannot be opened."""
    address = parse_link(url)
    if address.transport == "tcp":
        from imurig.drivers.links.sockets import open_tcp

        return open_tcp(address, timeout_s)
    if address.transport == "udp":
        from imurig.drivers.links.sockets import open_udp

        return open_udp(address)
    from imurig.drivers.links.ble import open_ble

    return open_ble(address, timeout_s=max(timeout_s, 10.0))
