"""The bookkeeping every reference source shares: the frames waiting to be drained, and the health figures of
:class:`~imurig.drivers.reference.base.ReferenceStatus` (rate, dropped and out-of-order frames, latency, errors,
reconnects), kept by the receiving thread and read by the consumer's under one lock.

Sans-I/O: a protocol module hands each received frame to :meth:`FrameBook.accept` and says what happened to the
connection (:meth:`connected`, :meth:`disconnected`, :meth:`error`); the consumer calls :meth:`drain` and reads
:meth:`status`.
"""
from __future__ import annotations

import math
import threading
import time
from collections import deque

import numpy as np

from imurig.drivers.reference.base import (ReferenceAddress, ReferenceFrame, ReferenceSource, ReferenceStatus,
                                           parse_reference_url)

#: the window of the rate and the latency, s
WINDOW_S = 1.0
#: frames kept for a consumer that does not drain (a minute at 360 Hz): beyond, the oldest go
MAX_PENDING = 21600
#: frame numbers of the most recent gaps remembered, so that one arriving late is not also counted as dropped
MAX_MISSING = 4096


class FrameBook:
    """Frames and health of one source (thread-safe). ``url`` names the source in the status."""

    def __init__(self, url: str, clock_ns=time.monotonic_ns) -> None:
        self.url = url
        self._clock_ns = clock_ns
        self._lock = threading.Lock()
        self._pending: deque[ReferenceFrame] = deque(maxlen=MAX_PENDING)
        self._recent: deque[tuple[int, float]] = deque()    # (host ns, host s − mocap s) of the last WINDOW_S
        self._last_frame: int | None = None
        self._missing: set[int] = set()                     # frame numbers of recent gaps, not yet arrived
        self._missing_order: deque[int] = deque()
        self._min_delay_s = math.inf                        # the running minimum of host s − mocap s
        self._connected = False
        self._stopped = False
        self._ever_connected = False
        self.frames = 0
        self.dropped = 0
        self.out_of_order = 0
        self.reconnects = 0
        self.last_error = ""

    # -- the receiving thread -------------------------------------------------------------------------------------
    def connected(self) -> None:
        """A connection is up (again): frame numbers and the mocap clock may start afresh (a new capture)."""
        with self._lock:
            if self._ever_connected:
                self.reconnects += 1
            self._ever_connected = True
            self._connected = True
            self._last_frame = None
            self._missing.clear()
            self._missing_order.clear()
            self._min_delay_s = math.inf
            self.last_error = ""

    def disconnected(self, reason: str) -> None:
        """The connection went away (``reason``: one line naming host and port)."""
        with self._lock:
            self._connected = False
            self.last_error = reason

    def error(self, reason: str) -> None:
        """Say what is wrong (one line naming host and port) without changing the connection state."""
        with self._lock:
            self.last_error = reason

    def accept(self, frame: ReferenceFrame) -> bool:
        """Take a received frame: False (counted as out of order, not kept) when it is not newer than the newest
        one taken; a gap in the frame numbers counts as dropped frames, less those of it that arrive late (out of
        order: received, though not delivered)."""
        with self._lock:
            last, number = self._last_frame, frame.frame_number
            if last is not None and number <= last:
                self.out_of_order += 1
                if number in self._missing:
                    self._missing.discard(number)
                    self.dropped -= 1
                return False
            if last is not None and number > last + 1:
                self.dropped += number - last - 1
                for n in range(max(last + 1, number - MAX_MISSING), number):
                    self._missing.add(n)
                    self._missing_order.append(n)
                while len(self._missing_order) > MAX_MISSING:
                    self._missing.discard(self._missing_order.popleft())
            self._last_frame = number
            self.frames += 1
            self._pending.append(frame)
            delay_s = frame.host_time_ns * 1e-9 - frame.mocap_time_s
            if math.isfinite(delay_s):
                self._min_delay_s = min(self._min_delay_s, delay_s)
            self._recent.append((frame.host_time_ns, delay_s))
            self._trim(frame.host_time_ns)
            return True

    def stopped(self) -> None:
        with self._lock:
            self._stopped = True
            self._connected = False

    # -- the consumer ---------------------------------------------------------------------------------------------
    def drain(self) -> list[ReferenceFrame]:
        with self._lock:
            out = list(self._pending)
            self._pending.clear()
        return out

    def status(self) -> ReferenceStatus:
        now = self._clock_ns()
        with self._lock:
            self._trim(now)
            recent = list(self._recent)
            rate = math.nan if not self._ever_connected else 0.0
            latency = math.nan
            if len(recent) >= 2:
                span_s = (recent[-1][0] - recent[0][0]) * 1e-9
                # a window not yet full (just connected) is measured over what it holds
                rate = (len(recent) - 1) / span_s if span_s > 0 else math.nan
            if recent and math.isfinite(self._min_delay_s):
                delays = np.array([d for _, d in recent])
                delays = delays[np.isfinite(delays)]
                if len(delays):
                    latency = float(np.median(delays) - self._min_delay_s) * 1e3
            return ReferenceStatus(url=self.url, connected=self._connected, frames=self.frames,
                                   dropped=self.dropped, out_of_order=self.out_of_order,
                                   reconnects=self.reconnects, rate_hz=rate, latency_ms=latency,
                                   last_error=self.last_error, stopped=self._stopped)

    def _trim(self, now_ns: int) -> None:
        horizon = now_ns - int(WINDOW_S * 1e9)
        while self._recent and self._recent[0][0] <= horizon:
            self._recent.popleft()


class BookedReference(ReferenceSource):
    """A source whose receiving thread keeps its frames and health in a :class:`FrameBook` (``_book``) and the
    streamed names in ``_names``: what every protocol module shares of the interface (drain, status, names, its
    host and port as ``where``). ``address`` is a :class:`ReferenceAddress` or its URL."""

    def __init__(self, address: ReferenceAddress | str):
        super().__init__(parse_reference_url(address) if isinstance(address, str) else address)
        self._book = FrameBook(self.address.url)
        self._names: tuple[tuple[str, ...], tuple[str, ...]] = ((), ())

    @property
    def where(self) -> str:
        """``scheme://host:port``, the port given or the default (what a status line names)."""
        return f"{self.address.scheme}://{self.address.host}:{self.address.port}"

    def drain(self) -> list[ReferenceFrame]:
        return self._book.drain()

    @property
    def status(self) -> ReferenceStatus:
        return self._book.status()

    @property
    def names(self) -> tuple[tuple[str, ...], tuple[str, ...]]:
        return self._names
