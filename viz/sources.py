"""Sample sources the view can drain once per frame: anything with ``drain() -> list[Sample]`` and ``status``.

Live, that is ``drivers.serial_source.SerialSource``. For replay this module has :class:`ReplaySource`: the
capture's chunks go through the same decoder as live (decoded up front, each sample tagged with the receive time
of the chunk it came in) and are released as a :class:`ReplayClock` passes those receive times, so replay paces,
pauses and seeks like a port would deliver.
"""
from __future__ import annotations

import bisect
import time
from dataclasses import dataclass
from typing import Callable, Protocol

from drivers.capture import Capture
from drivers.decoder import Decoder
from drivers.sample import Sample


@dataclass
class SourceStatus:
    """Health of a source as the HUD prints it (the fields of the serial source's status)."""

    port: str = ""
    connected: bool = False
    bytes_in: int = 0
    samples: int = 0
    queue_dropped: int = 0
    reconnects: int = 0
    gaps: int = 0
    checksum_errors: int = 0
    bytes_skipped: int = 0
    sample_rate_hz: float = float("nan")
    last_error: str = ""


class SampleSource(Protocol):
    """What the view needs: a non-blocking ``drain()`` called once per frame on the GUI thread, and ``status``."""

    status: object

    def drain(self) -> list[Sample]: ...


class ReplayClock:
    """Replay position in s (from the capture's start), running at ``speed`` × real time; pause, resume, seek.

    ``time_fn`` is the wall clock (monotonic s); a test or a movie passes its own.
    """

    def __init__(self, speed: float = 1.0, time_fn: Callable[[], float] = time.monotonic):
        self._time_fn = time_fn
        self.speed = float(speed)
        self._base = 0.0
        self._wall0 = time_fn()
        self.paused = False

    def now(self) -> float:
        """Replay position, s."""
        if self.paused:
            return self._base
        return self._base + self.speed * (self._time_fn() - self._wall0)

    def _rebase(self) -> None:
        self._base = self.now()
        self._wall0 = self._time_fn()

    def set_speed(self, speed: float) -> None:
        self._rebase()
        self.speed = float(speed)

    def pause(self) -> None:
        self._rebase()
        self.paused = True

    def resume(self) -> None:
        self._wall0 = self._time_fn()
        self.paused = False

    def toggle(self) -> None:
        self.resume() if self.paused else self.pause()

    def seek(self, t_s: float) -> None:
        self._base = float(t_s)
        self._wall0 = self._time_fn()


class ReplaySource:
    """Releases a capture's decoded samples as the clock passes the receive times of their chunks.

    Parameters
    ----------
    capture : the byte chunks (``drivers.capture.open_capture``).
    decoder : a fresh decoder for the capture's protocol.
    clock : the replay clock (default: real time, speed 1).
    """

    def __init__(self, capture: Capture, decoder: Decoder, clock: ReplayClock | None = None):
        self.clock = clock or ReplayClock()
        self._rx: list[float] = []           # per sample: receive time of its chunk, s from the start
        self._samples: list[Sample] = []
        self._health: list[tuple[int, int, int]] = []   # per sample: cumulative (bytes_in, checksum, skipped)
        for rx_time_s, data in capture.chunks:
            new = decoder.feed(data, rx_time_s)
            self._add(new, rx_time_s, decoder)
        last = capture.chunks[-1][0] if capture.chunks else 0.0
        self._add(decoder.flush(), last, decoder)
        self.decoder_stats = decoder.stats
        self.duration_s = max(last, self._rx[-1] if self._rx else 0.0)
        self._next = 0
        self.status = SourceStatus(port=capture.port, connected=True)

    def _add(self, new: list[Sample], rx_time_s: float, decoder: Decoder) -> None:
        st = decoder.stats
        health = (st.bytes_in, st.checksum_errors, st.bytes_skipped)
        self._samples.extend(new)
        self._rx.extend([rx_time_s] * len(new))
        self._health.extend([health] * len(new))

    @property
    def position_s(self) -> float:
        """The clock's position clamped to the capture, s."""
        return min(max(self.clock.now(), 0.0), self.duration_s)

    @property
    def finished(self) -> bool:
        return self._next >= len(self._samples)

    def drain(self) -> list[Sample]:
        """Samples whose chunk arrived since the last call (non-blocking)."""
        stop = bisect.bisect_right(self._rx, self.clock.now())
        out = self._samples[self._next:stop]
        if stop > self._next:
            self._next = stop
            b, c, s = self._health[stop - 1]
            self.status.bytes_in, self.status.checksum_errors, self.status.bytes_skipped = b, c, s
            self.status.samples = stop
        return out

    def seek(self, t_s: float) -> None:
        """Jump to ``t_s`` (s from the start): the next drain returns everything up to it, from the beginning.

        The view clears its trail on seek and integrates from the start again, so a seek backwards is exact.
        """
        self.clock.seek(min(max(t_s, 0.0), self.duration_s))
        self._next = 0
        self.status.samples = 0
