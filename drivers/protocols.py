"""The protocol registry: names on the command line -> decoder classes."""
from __future__ import annotations

import inspect
from typing import Callable

from drivers.csvline import CsvLineDecoder
from drivers.decoder import Decoder
from drivers.vectornav import VectorNavDecoder
from drivers.witmotion import WitmotionBleDecoder, WitmotionDecoder
from drivers.xsens import XsensDecoder
from drivers.ximu3 import Ximu3Decoder
from imurig.errors import InputError

PROTOCOLS: dict[str, Callable[..., Decoder]] = {
    "xsens": XsensDecoder,
    "witmotion": WitmotionDecoder,
    "witmotion-ble": WitmotionBleDecoder,
    "vectornav": VectorNavDecoder,
    "ximu3": Ximu3Decoder,
    "csv": CsvLineDecoder,
}


def decoder_options(protocol: str) -> list[str]:
    """The keyword options a protocol's decoder takes besides ``sensor_id`` (e.g. ``columns`` for csv)."""
    params = inspect.signature(PROTOCOLS[protocol]).parameters
    return [name for name in params if name != "sensor_id"]


def make_decoder(protocol: str, sensor_id: str = "imu", **options) -> Decoder:
    """A fresh decoder for ``protocol`` (one of :data:`PROTOCOLS`).

    ``options`` are protocol-specific (see :func:`decoder_options`); options given as None are left at their
    defaults, and an option the protocol does not take raises :class:`InputError` naming it.
    """
    try:
        factory = PROTOCOLS[protocol]
    except KeyError:
        raise InputError(f"unknown protocol {protocol!r}; expected one of {', '.join(sorted(PROTOCOLS))}") from None
    options = {k: v for k, v in options.items() if v is not None}
    allowed = decoder_options(protocol)
    unknown = [k for k in options if k not in allowed]
    if unknown:
        names = ", ".join("--" + k.replace("_", "-") for k in unknown)
        takes = ", ".join("--" + k.replace("_", "-") for k in allowed) or "no options"
        raise InputError(f"{names}: not an option of protocol {protocol!r} (it takes {takes})")
    return factory(sensor_id=sensor_id, **options)
