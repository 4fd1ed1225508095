"""What every optical reference source is: its address (``qtm://HOST[:PORT]``, ``natnet://HOST[:PORT]``), the frames
it yields and its health, and how a URL opens the module of its protocol.

Frames are taken whole (one :class:`ReferenceFrame` per mocap frame, a handful of bodies and markers each, at
100–360 Hz), and drained by the consumer once per view frame: work per read, not per marker.
"""
from __future__ import annotations

import importlib
import math
import re
from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np

from imurig.errors import InputError

#: scheme -> (module under imurig.drivers.reference, class name, default port): one line for a third protocol
SCHEMES: dict[str, tuple[str, str, int]] = {
    "qtm": ("qtm", "QtmReference", 22223),         # QTM RT protocol's little-endian TCP port
    "natnet": ("natnet", "NatNetReference", 1510),  # Motive's command port (data: 1511)
}


@dataclass(frozen=True)
class ReferenceAddress:
    """A parsed reference URL: ``scheme`` (a key of :data:`SCHEMES`), ``host``, ``port`` (the protocol's default
    when not given) and ``url`` as given (the name in events, HUD and recordings)."""

    scheme: str
    host: str
    port: int
    url: str


def parse_reference_url(url: str) -> ReferenceAddress:
    """``qtm://HOST[:PORT]`` or ``natnet://HOST[:PORT]`` -> :class:`ReferenceAddress`; anything else is an
    :class:`~imurig.errors.InputError` that shows the forms."""
    m = re.fullmatch(r"([a-z0-9]+)://(\[[^\]]+\]|[^:/\[\]]+)(?::(\d{1,5}))?/?", url.strip())
    forms = ", ".join(f"{s}://HOST[:PORT]" for s in SCHEMES)
    if m is None or m.group(1) not in SCHEMES:
        raise InputError(f"--reference {url!r}: not a reference stream; give one of {forms} "
                         f"(or a reference file to `imurig check`)", param="reference")
    scheme, host, port = m.group(1), m.group(2).strip("[]"), m.group(3)
    port_n = SCHEMES[scheme][2] if port is None else int(port)
    if not 0 < port_n < 65536:
        raise InputError(f"--reference {url!r}: port {port_n} is not 1..65535", param="reference")
    return ReferenceAddress(scheme, host, port_n, url.strip())


@dataclass
class ReferenceFrame:
    """One mocap frame as received. Positions in metres and orientations ``q_lab_body`` [w, x, y, z] in the mocap's
    lab frame (the mocap's own axes; ``lab_up`` on the source says which is up); NaN rows where a body or marker is
    not seen in this frame (occluded, or not tracked), never zeros.

    - ``frame_number``: the mocap's own frame counter (gaps in it are dropped frames);
    - ``mocap_time_s``: the mocap's own timestamp of the frame (its capture clock, s);
    - ``host_time_ns``: host monotonic receive time (``time.monotonic_ns()``) of the packet;
    - ``body_names`` (B,), ``body_position_m`` (B, 3), ``q_lab_body`` (B, 4): the streamed rigid bodies (6DOF);
    - ``marker_names`` (M,), ``marker_position_m`` (M, 3): the labelled markers (3D).
    """

    frame_number: int
    mocap_time_s: float
    host_time_ns: int
    body_names: tuple[str, ...] = ()
    body_position_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    q_lab_body: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    marker_names: tuple[str, ...] = ()
    marker_position_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))


@dataclass(frozen=True)
class ReferenceStatus:
    """A reference source's health, for the HUD and the session's summary: ``connected``; ``frames`` received;
    ``dropped`` (gaps in the frame numbers), ``out_of_order`` (frames older than one already received: dropped, not
    delivered); ``rate_hz`` over the last ~1 s; ``latency_ms`` (median of the last ~1 s of host receive time minus the
    mocap time mapped onto the host clock by its minimum: the transport latency's variable part); ``last_error``
    (e.g. "qtm://10.0.0.5:22223: connection refused; retrying"); ``stopped`` once closed."""

    url: str = ""
    connected: bool = False
    frames: int = 0
    dropped: int = 0
    out_of_order: int = 0
    reconnects: int = 0
    rate_hz: float = math.nan
    latency_ms: float = math.nan
    last_error: str = ""
    stopped: bool = False

    def summary(self) -> str:
        state = "connected" if self.connected else ("closed" if self.stopped else "not connected")
        rate = "-" if math.isnan(self.rate_hz) else f"{self.rate_hz:.0f} Hz"
        text = (f"{self.url} {state}: {self.frames} frames ({rate}), {self.dropped} dropped, "
                f"{self.out_of_order} out of order, {self.reconnects} reconnects")
        return text + (f"; {self.last_error}" if self.last_error else "")


class ReferenceSource(ABC):
    """A mocap stream read on a thread of its own. ``start()`` returns at once: a server that is absent or goes
    away is reported in ``status.last_error`` (naming host and port) and retried, so the IMU view keeps running.
    ``drain()`` hands over the frames received since the last call, in frame-number order."""

    def __init__(self, address: ReferenceAddress):
        self.address = address

    @property
    def url(self) -> str:
        return self.address.url

    @abstractmethod
    def start(self) -> None:
        """Connect (in the background) and start receiving frames."""

    @abstractmethod
    def stop(self) -> None:
        """Stop receiving and close the connection; idempotent."""

    @abstractmethod
    def drain(self) -> list[ReferenceFrame]:
        """The frames received since the last call (oldest first)."""

    @property
    @abstractmethod
    def status(self) -> ReferenceStatus:
        """A snapshot of the source's health."""

    @property
    def names(self) -> tuple[tuple[str, ...], tuple[str, ...]]:
        """``(body names, marker names)`` the server streams, once known (empty before the first connection)."""
        return (), ()


def open_reference(url: str, **options) -> ReferenceSource:
    """The source for a reference URL (not yet started); ``options`` go to the protocol's class."""
    address = parse_reference_url(url)
    module, cls, _ = SCHEMES[address.scheme]
    return getattr(importlib.import_module(f"imurig.drivers.reference.{module}"), cls)(address, **options)
