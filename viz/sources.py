"""Sample sources the view can drain once per frame: anything with ``drain() -> list[Sample]`` and ``status``.

Live, that is ``drivers.serial_source.SerialSource``. For replay, :class:`ReplaySource` puts the same face on
``drivers.replay.Replayer`` (the capture's chunks through the live decoder, released as a
``drivers.replay.ReplayClock`` passes their receive times), so the view loop cannot tell a replay from a port.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Protocol

from drivers.capture import Capture
from drivers.decoder import Decoder
from drivers.replay import ReplayClock, Replayer
from drivers.sample import Sample


@dataclass
class ReplayStatus:
    """A replay's health, with the field names of ``drivers.serial_source.SourceStatus`` that the HUD prints."""

    port: str = ""
    connected: bool = True
    bytes_in: int = 0
    samples: int = 0
    queue_dropped: int = 0
    reconnects: int = 0
    gaps: int = 0
    checksum_errors: int = 0
    bytes_skipped: int = 0
    last_error: str = ""


class SampleSource(Protocol):
    """What the view needs: a non-blocking ``drain()`` called once per frame on the GUI thread, and ``status``."""

    status: object

    def drain(self) -> list[Sample]: ...


class ReplaySource:
    """A recording as a source: :meth:`drain` returns what arrived by the clock's log time.

    Parameters
    ----------
    capture : the byte chunks (``drivers.capture.open_capture``).
    decoder_factory : returns a fresh decoder for the capture's protocol (called again on seek).
    clock : the replay clock (default: real time, speed 1).
    """

    def __init__(self, capture: Capture, decoder_factory: Callable[[], Decoder], clock: ReplayClock | None = None):
        self.clock = clock or ReplayClock()
        self.replayer = Replayer(capture, decoder_factory)
        self.duration_s = self.replayer.duration_s
        self._pending: list[Sample] = []
        self.status = ReplayStatus(port=capture.port)

    @property
    def position_s(self) -> float:
        """The clock's log time clamped to the capture, s."""
        now = self.clock.now()
        return self.duration_s if math.isinf(now) else min(max(now, 0.0), self.duration_s)

    @property
    def finished(self) -> bool:
        return self.replayer.finished

    def drain(self) -> list[Sample]:
        """Samples whose chunk arrived since the last call (non-blocking)."""
        out = self._pending + self.replayer.samples_until(self.clock.now())
        self._pending = []
        st, dec = self.status, self.replayer.stats
        st.bytes_in, st.samples, st.gaps = dec.bytes_in, dec.samples, dec.gaps
        st.checksum_errors, st.bytes_skipped = dec.checksum_errors, dec.bytes_skipped
        return out

    def seek(self, t_s: float) -> None:
        """Jump to log time ``t_s`` (s): the next drain returns everything from the start up to it (the view
        clears its trail and integrates the whole history again, so backward seeks are exact)."""
        t = min(max(t_s, 0.0), self.duration_s)
        self.clock.seek(t)
        self._pending = self.replayer.seek(t)
