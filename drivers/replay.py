"""Paced replay of a recording or a raw capture through the live decoders, driven by the caller's loop.

No threads and no sleeping: a GUI loop asks once per frame for what has arrived by now in log time::

    replayer = Replayer(open_capture("session.mcap"), lambda: make_decoder("xsens"))
    clock = ReplayClock(speed=1.0)
    while not replayer.finished:
        for sample in replayer.samples_until(clock.now()):
            ...                        # integrate, draw
        # ... render a frame, handle keys: clock.pause(), clock.resume(), clock.seek(t) + replayer.seek(t)

Log time is seconds from the capture's first read (``Capture.chunks`` times). Each chunk is fed to the decoder
exactly as recorded (never coalesced), with its receive time, so a replay gives the very samples a live session
gave.
"""
from __future__ import annotations

import bisect
import copy
import math
import time
from typing import Callable

from imurig.drivers.capture import Capture
from imurig.drivers.decoder import Decoder, DecoderStats
from imurig.drivers.sample import Sample


#: Decoder state is saved every this many chunks (about 8 s of 16 ms reads) so that a seek decodes at most that.
CHECKPOINT_EVERY_CHUNKS = 512
#: Samples kept for seeking back without decoding again (≈0.5 KB each); past this, seeks re-decode from the start.
MAX_CACHED_SAMPLES = 500_000


class Replayer:
    """Feed the chunks of ``capture`` received up to a log time through a decoder from ``decoder_factory``.

    Parameters
    ----------
    capture : Capture
        The chunks ``(rx_time_s, bytes)``, times in s from the first read.
    decoder_factory : callable
        Returns a fresh decoder; called again by :meth:`seek` when no saved state can serve.
    cache_samples : int
        How many decoded samples to keep for :meth:`seek` (0: none; every seek then re-decodes from the start).
    """

    def __init__(self, capture: Capture, decoder_factory: Callable[[], Decoder],
                 cache_samples: int = MAX_CACHED_SAMPLES) -> None:
        self.capture = capture
        self._factory = decoder_factory
        self._times = [t for t, _ in capture.chunks]
        self.duration_s = self._times[-1] if self._times else 0.0
        self._cache_limit = cache_samples
        self._history: list[Sample] | None = [] if cache_samples > 0 else None
        self._ends: list[int] = []                   # len(history) after chunk i, for the chunks cached so far
        self._checkpoints: dict[int, Decoder] = {}   # chunk index -> copy of the decoder before that chunk
        self.last_seek_chunks_decoded = 0            # work done by the last seek (chunks fed)
        self._restart()

    def _restart(self) -> None:
        self.decoder = self._factory()
        self._next = 0            # index of the next chunk to feed
        self._flushed = False

    @property
    def position_s(self) -> float:
        """Receive time of the last chunk fed (s), or -inf before the first."""
        return self._times[self._next - 1] if self._next else -math.inf

    @property
    def chunks_fed(self) -> int:
        return self._next

    @property
    def finished(self) -> bool:
        """Every chunk has been fed and the decoder flushed."""
        return self._flushed

    @property
    def stats(self) -> DecoderStats:
        return self.decoder.stats

    def samples_until(self, t_s: float, max_chunks: int | None = None) -> list[Sample]:
        """Decode the chunks received at log time ≤ ``t_s`` (s) not yet fed, in order; return their samples.

        At or past the end (``t_s >= duration_s``, e.g. ``math.inf``) the decoder is flushed once. ``max_chunks``
        bounds the work of one call (a frame budget when replaying as fast as possible); the rest comes next call.
        """
        stop = bisect.bisect_right(self._times, t_s)
        if max_chunks is not None:
            stop = min(stop, self._next + max(0, max_chunks))
        out: list[Sample] = []
        feed = self.decoder.feed
        chunks = self.capture.chunks
        for i in range(self._next, stop):
            if i % CHECKPOINT_EVERY_CHUNKS == 0 and i not in self._checkpoints and self._history is not None:
                self._save_checkpoint(i)
            rx_time_s, data = chunks[i]
            new = feed(data, rx_time_s)
            out.extend(new)
            if self._history is not None and i == len(self._ends):
                self._remember(new)
        self._next = max(self._next, stop)
        if self._next == len(chunks) and t_s >= self.duration_s and not self._flushed:
            out.extend(self.decoder.flush())
            self._flushed = True
        return out

    def _save_checkpoint(self, i: int) -> None:
        try:
            self._checkpoints[i] = copy.deepcopy(self.decoder)
        except Exception:  # noqa: BLE001 - a decoder that cannot be copied: seeks re-decode instead
            self._checkpoints.clear()
            self._history = None

    def _remember(self, new: list[Sample]) -> None:
        history = self._history
        if len(history) + len(new) > self._cache_limit:
            self._history = None          # too long to keep: seeks re-decode from the start
            self._ends.clear()
            self._checkpoints.clear()
            return
        history.extend(new)
        self._ends.append(len(history))

    def seek(self, t_s: float) -> list[Sample]:
        """Go to log time ``t_s``: return every sample of the chunks received up to it, as decoding from the start
        would give them, and continue from there.

        The result equals a restart of the decoder and a decode from the start to ``t_s`` (the caller rebuilds its
        state from it: the integrator needs the whole history). Where that part was decoded before, the samples
        come from the cache and the decoder state from the last checkpoint before ``t_s``, so a seek decodes at
        most :data:`CHECKPOINT_EVERY_CHUNKS` chunks; otherwise it decodes from the start.
        """
        k = bisect.bisect_right(self._times, t_s)
        at_end = k == len(self._times) and t_s >= self.duration_s
        base = max((c for c in self._checkpoints if c <= k), default=None)
        if self._history is not None and base is not None and k <= len(self._ends):
            try:
                decoder = copy.deepcopy(self._checkpoints[base])
            except Exception:  # noqa: BLE001
                decoder = None
            if decoder is not None:
                self.decoder = decoder
                for rx_time_s, data in self.capture.chunks[base:k]:
                    decoder.feed(data, rx_time_s)          # these samples are in the cache
                self.last_seek_chunks_decoded = k - base
                self._next, self._flushed = k, False
                out = self._history[:self._ends[k - 1]] if k else []
                if at_end:
                    out += decoder.flush()
                    self._flushed = True
                return out
        self._restart()
        out = self.samples_until(t_s)
        self.last_seek_chunks_decoded = self._next
        return out


class ReplayClock:
    """Log time for a replay: real time × ``speed`` from ``start_s``, with pause, resume and seek.

    ``speed=math.inf`` replays as fast as possible (:meth:`now` is inf while running). ``time_source`` is the
    monotonic clock (s), injectable for tests.
    """

    def __init__(self, speed: float = 1.0, start_s: float = 0.0, paused: bool = False,
                 time_source: Callable[[], float] = time.monotonic) -> None:
        if not speed > 0:
            raise ValueError(f"speed must be > 0, got {speed}")
        self._source = time_source
        self._speed = float(speed)
        self._base_log_s = float(start_s)
        self._base_wall_s = time_source()
        self._paused = paused

    @property
    def speed(self) -> float:
        return self._speed

    @property
    def paused(self) -> bool:
        return self._paused

    def now(self) -> float:
        """Current log time (s)."""
        if self._paused:
            return self._base_log_s
        if math.isinf(self._speed):
            return math.inf
        return self._base_log_s + (self._source() - self._base_wall_s) * self._speed

    def _rebase(self, log_s: float) -> None:
        self._base_log_s = log_s
        self._base_wall_s = self._source()

    def pause(self) -> None:
        """Freeze log time where it is (no-op when paused; at speed inf it freezes at the last seek)."""
        if not self._paused:
            if not math.isinf(self._speed):
                self._rebase(self.now())
            self._paused = True

    def resume(self) -> None:
        """Run on from the frozen log time."""
        if self._paused:
            self._rebase(self._base_log_s)
            self._paused = False

    def seek(self, t_s: float) -> None:
        """Jump to log time ``t_s`` (paused or running)."""
        self._rebase(float(t_s))

    def set_speed(self, speed: float) -> None:
        """Change speed without a jump in log time."""
        if not speed > 0:
            raise ValueError(f"speed must be > 0, got {speed}")
        if not self._paused and not math.isinf(self._speed):
            self._rebase(self.now())
        self._speed = float(speed)
