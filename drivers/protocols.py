"""The protocol registry: names (the ``protocol`` parameter, ``--protocol`` on the command line) -> decoder classes.

A protocol is registered by its decoder class alone (``drivers.decoder.Decoder.__init_subclass__``, from the class
attributes ``protocol``, ``detect_preference`` and ``start_command``): this module only imports every decoder
module, so that :data:`PROTOCOLS` holds them all.
"""
from __future__ import annotations

import inspect

# Imported for their registration: each module's decoder classes add themselves to REGISTRY.
import imurig.drivers.csvline  # noqa: F401
import imurig.drivers.vectornav  # noqa: F401
import imurig.drivers.witmotion  # noqa: F401
import imurig.drivers.xsens  # noqa: F401
import imurig.drivers.ximu3  # noqa: F401
from imurig.drivers.decoder import REGISTRY, Decoder
from imurig.errors import InputError

#: protocol name -> decoder class; the registry itself, so a decoder class defined later is in it too
PROTOCOLS: dict[str, type[Decoder]] = REGISTRY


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
        raise InputError(f"unknown protocol {protocol!r}; expected one of {', '.join(sorted(PROTOCOLS))}",
                         param="protocol") from None
    options = {k: v for k, v in options.items() if v is not None}
    allowed = decoder_options(protocol)
    unknown = [k for k in options if k not in allowed]
    if unknown:
        takes = ", ".join(allowed) or "no options"
        raise InputError(f"{', '.join(unknown)}: not an option of protocol {protocol!r} (it takes {takes})",
                         param=unknown[0])
    return factory(sensor_id=sensor_id, **options)
