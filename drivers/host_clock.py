"""Sample times for a sensor without a clock of its own: the receive times of its reads, spread at its rate.

A host-clocked protocol (WitMotion, VectorNav ASCII, a csv line without a time column) says nothing of when a
sample was taken; all the host knows is when each read arrived (``rx_s``, monotonic) and how many samples it
completed (``k``). Giving all ``k`` the read's receive time makes repeats that a stream must drop, and the reads'
jitter becomes the samples' time steps. :class:`HostClock` instead models the device as sampling at a steady
period and places each read's samples on it:

- **Rate**: samples counted over receive time in a sliding window (:data:`WINDOW_S`), the same figure a serial
  source shows as its rate. Until the window is long enough to know it (:data:`MIN_SPAN_S`, three reads), reads
  of more than one sample are held back and placed once it is; a read of one sample is passed on at its receive
  time.
- **Phase**: a sample cannot arrive before it was taken, so the ``k`` times of a read end at or before its
  receive time. The samples continue the previous read's at the period; when that runs past the receive time they
  are pressed into the room left (the clock was ahead); when it falls behind, the phase may rise by
  :data:`LEAK` of the elapsed time towards the arrivals (the lower envelope of the receive times, which the
  jitter above it never moves).
- **Stall**: a read after a silence much longer than its samples take (:data:`STALL_S`, :data:`STALL_FACTOR`)
  starts a new run ending at its receive time, its first sample marked as a gap (``gap_before``), and the rate
  window restarts: samples are never spread over the silence. A backlog (many samples after a pause, as many as
  the pause held) is no stall: its samples are spread back at the rate.
- **Rate change**: when the rate of the last :data:`SHORT_S` differs from the window's by more than
  :data:`CHANGE_TOLERANCE` for :data:`CHANGE_HOLD_S`, the window restarts from the recent reads and a
  :class:`RateChange` is recorded (``changes``, ``change_count``).

Sans-I/O and deterministic: times in, times out (s). Only differences of receive times are used, so a recording's
reads (times from its first read) get the times the live reads got, shifted by the same origin.
"""
from __future__ import annotations

import bisect
import math
from collections import deque
from dataclasses import dataclass

#: receive-time window of the rate estimate (s)
WINDOW_S = 2.0
#: the rate is known once the window spans this (s) over at least three reads
MIN_SPAN_S = 0.1
#: a read after more silence than this (s) and than STALL_FACTOR times its samples' duration is after a stall
STALL_S = 0.1
STALL_FACTOR = 4.0
#: how fast the phase may rise towards later arrivals (s per s): follows a rate estimate a little low
LEAK = 0.01
#: every ENVELOPE_S (s) the phase also rises by the least lag of its reads' arrivals behind it (all arrived
#: later than their times said: the times are behind), spread over the next ENVELOPE_S
ENVELOPE_S = 0.25
#: rate-change detection: the rate of the last SHORT_S (s) off the window's by this fraction for CHANGE_HOLD_S (s)
SHORT_S = 0.4
CHANGE_TOLERANCE = 0.2
CHANGE_HOLD_S = 0.15
#: the most samples held back while the rate is unknown; then they are passed on at their receive times
MAX_HELD = 4096
#: rate changes kept in ``changes`` (``change_count`` counts them all)
MAX_CHANGES = 64


@dataclass(frozen=True)
class RateChange:
    """The sample rate changed at receive time ``t_s`` (s) from ``from_hz`` to about ``to_hz`` (Hz)."""

    t_s: float
    from_hz: float
    to_hz: float

    def describe(self) -> str:
        return f"sample rate changed from {self.from_hz:.1f} Hz to {self.to_hz:.1f} Hz"


class HostClock:
    """Sample times (s) for the reads of one host-clocked stream (see the module docstring).

    :meth:`stamp` takes a read's receive time and its samples (opaque items) and returns ``(item, t_s,
    gap_before)`` for every item it can place now, oldest first (items held while the rate is unknown come out
    later, in order); :meth:`flush` places whatever is held (end of input, port lost) and makes the next read start
    a new run. ``rate_hz`` is the estimate (NaN until known), ``stalls`` counts the stalls seen.
    """

    def __init__(self) -> None:
        # the rate window: receive time of each read and the samples counted up to it, from index _head on
        self._wt: list[float] = []
        self._wn: list[int] = []
        self._head = 0
        self._count = 0
        self._period_s = math.nan
        self._t_last = math.nan          # time given to the newest sample placed
        self._rx_last = math.nan         # receive time of the newest read
        self._restart = True             # the next read starts a run (first read, after a flush)
        self._held: list[tuple[float, list]] = []
        self._n_held = 0
        self._off_since = math.nan       # receive time since when the short rate is off the window's
        self._lag_min = math.inf         # least (receive time - newest time placed) of the reads since _lag_since
        self._lag_since = math.nan
        self._catch_up = 0.0             # how far (s) the phase is known to be behind, still to rise
        self.stalls = 0
        self.change_count = 0
        self.changes: deque[RateChange] = deque(maxlen=MAX_CHANGES)

    @property
    def last_rx_s(self) -> float | None:
        """Receive time (s) of the newest read that held samples (None before the first)."""
        return None if math.isnan(self._rx_last) else self._rx_last

    @property
    def rate_hz(self) -> float:
        return 1.0 / self._period_s if self._period_s > 0 else math.nan

    # -- public ------------------------------------------------------------------------------------------------
    def stamp(self, rx_s: float, items: list) -> list[tuple[object, float, bool]]:
        """Place the ``items`` (samples) of one read received at ``rx_s`` (s)."""
        k = len(items)
        if not k:
            return []
        if not math.isfinite(rx_s):
            return [(item, rx_s, False) for item in items]
        stall = self._is_stall(rx_s, k)
        if stall:
            self.stalls += 1
            self._clear_window()
        if rx_s < self._rx_last:            # receive times went back (another clock): a new run
            self._clear_window()
            stall = True
        self._rx_last = rx_s
        self._count += k
        self._wt.append(rx_s)
        self._wn.append(self._count)
        self._measure(rx_s)
        if not self._period_s > 0:
            if not self._held and k == 1:
                return self._emit_at_rx(rx_s, items, stall)
            self._held.append((rx_s, items))
            self._n_held += k
            if self._n_held > MAX_HELD:
                return self._release(passthrough=True)
            return []
        out = self._release() if self._held else []
        out += self._place(rx_s, items, stall or self._restart)
        return out

    def flush(self) -> list[tuple[object, float, bool]]:
        """Place every held item (with the rate as far as it is known) and start a new run at the next read."""
        if self._held and not self._period_s > 0:
            span, n = self._window_rate(-math.inf)
            if span > 0 and n > 0:
                self._period_s = span / n
        out = self._release(passthrough=not self._period_s > 0)
        self._restart = True
        return out

    # -- internals ---------------------------------------------------------------------------------------------
    def _is_stall(self, rx_s: float, k: int) -> bool:
        if not (self._period_s > 0 and math.isfinite(self._rx_last)):
            return False
        silent = rx_s - self._rx_last
        return silent > STALL_S and silent > STALL_FACTOR * k * self._period_s

    def _clear_window(self) -> None:
        self._wt.clear()
        self._wn.clear()
        self._head = 0

    def _window_rate(self, since: float) -> tuple[float, float]:
        """(receive-time span s, samples in it) from ``since`` (s) to the newest read. The count at ``since`` is
        interpolated between the reads around it, so that a backlog after a pause counts as spread over the pause
        (not all at its read); before the window's first read, the span starts there."""
        wt, wn, head = self._wt, self._wn, self._head
        j = bisect.bisect_right(wt, since, lo=head)
        if j <= head:
            t0, n0 = wt[head], float(wn[head])
        else:
            i = j - 1
            t0 = since
            n0 = float(wn[i]) if j >= len(wt) or wt[j] <= wt[i] else \
                wn[i] + (wn[j] - wn[i]) * (since - wt[i]) / (wt[j] - wt[i])
        return wt[-1] - t0, wn[-1] - n0

    def _measure(self, rx_s: float) -> None:
        """Trim the window, update the period, and watch for a rate change."""
        wt = self._wt
        head = self._head
        while len(wt) - head > 2 and rx_s - wt[head + 1] >= WINDOW_S:
            head += 1
        if head > 1024 and head * 2 > len(wt):         # drop the trimmed reads now and then (amortised)
            del wt[:head], self._wn[:head]
            head = 0
        self._head = head
        span, n = self._window_rate(-math.inf)
        if len(wt) - head < 3 or span < MIN_SPAN_S or n <= 0:
            return
        period = span / n
        known = self._period_s > 0
        self._period_s = period
        if not known or span < SHORT_S + CHANGE_HOLD_S:
            return
        short_span, short_n = self._window_rate(rx_s - SHORT_S)
        if short_n <= 0:
            return
        short_period = short_span / short_n
        if abs(short_period / period - 1.0) <= CHANGE_TOLERANCE:
            self._off_since = math.nan
            return
        if math.isnan(self._off_since):
            self._off_since = rx_s
            return
        if rx_s - self._off_since >= CHANGE_HOLD_S:
            change = RateChange(rx_s, 1.0 / period, 1.0 / short_period)
            self.changes.append(change)
            self.change_count += 1
            self._off_since = math.nan
            # the window starts again from the recent reads, at their rate
            self._head = max(self._head, bisect.bisect_left(wt, rx_s - SHORT_S, lo=self._head) - 1)
            self._period_s = short_period

    def _watch_lag(self, rx_s: float, lag_s: float, new_run: bool) -> None:
        """Keep the least lag of the reads of each ENVELOPE_S; at its end, what the phase may catch up."""
        if new_run or math.isnan(self._lag_since):
            self._lag_since, self._lag_min, self._catch_up = rx_s, lag_s, 0.0
            return
        self._lag_min = min(self._lag_min, lag_s)
        if rx_s - self._lag_since >= ENVELOPE_S:
            self._catch_up = max(0.0, self._lag_min)
            self._lag_since, self._lag_min = rx_s, math.inf

    def _emit_at_rx(self, rx_s: float, items: list, gap: bool) -> list[tuple[object, float, bool]]:
        t = rx_s if not (rx_s < self._t_last) else self._t_last
        self._t_last = t
        self._restart = False
        return [(item, t, gap and i == 0) for i, item in enumerate(items)]

    def _release(self, passthrough: bool = False) -> list[tuple[object, float, bool]]:
        held, self._held, self._n_held = self._held, [], 0
        out: list[tuple[object, float, bool]] = []
        for rx_s, items in held:
            out += self._emit_at_rx(rx_s, items, False) if passthrough else self._place(rx_s, items, self._restart)
        return out

    def _place(self, rx_s: float, items: list, new_run: bool) -> list[tuple[object, float, bool]]:
        """The times of one read's ``items`` at the known period, ending at or before ``rx_s``."""
        k, period, t_last = len(items), self._period_s, self._t_last
        gap = new_run and not math.isnan(t_last)
        if new_run or math.isnan(t_last):
            end = rx_s
            start = end - (k - 1) * period
            if not math.isnan(t_last) and not start > t_last:     # no room after the previous sample
                start = t_last + (end - t_last) / k
            step = (end - start) / (k - 1) if k > 1 else 0.0
            times = [start + i * step for i in range(k)]
        else:
            duration = k * period
            rise = LEAK * duration
            if self._catch_up > 0.0:
                part = self._catch_up * min(1.0, duration / ENVELOPE_S)
                self._catch_up -= part
                rise += part
            end = min(rx_s, t_last + duration + rise)
            if end < t_last:
                end = t_last                   # receive times with no room left: equal times, never earlier ones
            step = (end - t_last) / k
            times = [t_last + (i + 1) * step for i in range(k)]
        self._t_last = times[-1]
        self._restart = False
        self._watch_lag(rx_s, rx_s - times[-1], new_run)
        return [(item, t, gap and i == 0) for i, (item, t) in enumerate(zip(items, times))]
