"""Links: the transports under a live source that is not a serial port (TCP, UDP, Bluetooth LE).

A source's port is a device path (``/dev/ttyUSB0``: pyserial) or a URL: ``tcp://HOST:PORT`` (a client that
reconnects with the serial back-off), ``udp://[HOST]:PORT`` (listens; every datagram is one read) or
``ble://ADDRESS`` / ``ble://NAME`` (notifications through ``bleak``; every notification is one read).
:func:`~imurig.drivers.links.address.parse_link` says which; a link (:class:`~imurig.drivers.links.base.Link`)
hands the source its reads with their host receive times, and the source records and decodes them exactly as it
does a serial port's, so a recording replays with the same decoder whatever carried its bytes.
"""
