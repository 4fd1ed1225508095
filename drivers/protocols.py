"""The protocol registry: names on the command line -> decoder classes."""
from __future__ import annotations

from typing import Callable

from drivers.decoder import Decoder
from drivers.xsens import XsensDecoder
from imurig.errors import InputError

PROTOCOLS: dict[str, Callable[..., Decoder]] = {
    "xsens": XsensDecoder,
}


def make_decoder(protocol: str, sensor_id: str = "imu", **options) -> Decoder:
    """A fresh decoder for ``protocol`` (one of :data:`PROTOCOLS`)."""
    try:
        factory = PROTOCOLS[protocol]
    except KeyError:
        raise InputError(f"unknown protocol {protocol!r}; expected one of {', '.join(sorted(PROTOCOLS))}") from None
    return factory(sensor_id=sensor_id, **options)
