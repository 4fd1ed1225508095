"""Device clock -> host clock, so that samples of several sensors can be put on one time line.

Each IMU stamps its samples with its own clock (its origin is arbitrary, its rate a little off); the host stamps
each read with its monotonic receive time. A sample can only arrive after it was taken, so
``host_rx - t_device = offset + latency`` with latency ≥ 0: the *lower envelope* of that difference is the clock
offset (plus the smallest latency, the same for every read of a port), and it moves slowly as the clocks drift.

:class:`HostClockMap` follows the envelope while streaming (a minimum that leaks upwards at ``leak_s_per_s``, so
it follows drift either way); :func:`offline_clock_map` takes the minimum per window of a whole recording and
interpolates between the windows. Both are sans-I/O: times in, times out (s).
"""
from __future__ import annotations

import math
from typing import Callable

import numpy as np

#: how fast the live estimate may rise (s per s): 1000 ppm, ten times a cheap crystal's error
LEAK_S_PER_S = 1e-3
#: a jump of the raw difference below the estimate larger than this is a new clock (a device reset), not latency
RESET_JUMP_S = 1.0


class HostClockMap:
    """Streaming estimate of ``offset_s`` with ``t_host ≈ t_device + offset_s`` (s).

    Call :meth:`update` with the device time of the newest sample of each read and that read's host receive time.
    The estimate drops at once to a lower difference, rises at most ``leak_s_per_s`` per second of device time,
    and starts over when the difference moves by more than ``reset_jump_s`` either way (device restarted, clock
    reset after a reconnect). Allocation-free.
    """

    def __init__(self, leak_s_per_s: float = LEAK_S_PER_S, reset_jump_s: float = RESET_JUMP_S) -> None:
        self.leak_s_per_s = leak_s_per_s
        self.reset_jump_s = reset_jump_s
        self.offset_s = math.nan
        self.resets = 0
        self._t_last = math.nan

    def update(self, t_device_s: float, t_host_s: float) -> None:
        raw = t_host_s - t_device_s
        if not math.isfinite(raw):
            return
        if math.isnan(self.offset_s) or abs(raw - self.offset_s) > self.reset_jump_s:
            if not math.isnan(self.offset_s):
                self.resets += 1
            self.offset_s = raw
        else:
            dt = max(0.0, t_device_s - self._t_last)
            self.offset_s = min(self.offset_s + self.leak_s_per_s * dt, raw)
        self._t_last = t_device_s

    def to_host(self, t_device_s):
        """Host time(s) of device time(s) ``t_device_s`` (s; NaN before the first update)."""
        return t_device_s + self.offset_s


def offline_clock_map(t_device_s: np.ndarray, t_host_s: np.ndarray,
                      window_s: float = 10.0) -> Callable[[np.ndarray], np.ndarray]:
    """A function mapping device times to host times (s) from a whole recording's pairs (one per read: the newest
    sample's device time and the read's receive time): the minimum of ``t_host - t_device`` in each ``window_s``
    of device time, linearly interpolated between window centres (held beyond the ends)."""
    t_dev = np.asarray(t_device_s, dtype=np.float64)
    raw = np.asarray(t_host_s, dtype=np.float64) - t_dev
    ok = np.isfinite(raw)
    t_dev, raw = t_dev[ok], raw[ok]
    if not len(t_dev):
        raise ValueError("no (device time, host time) pairs to map the clocks")
    order = np.argsort(t_dev, kind="stable")
    t_dev, raw = t_dev[order], raw[order]
    bins = np.floor((t_dev - t_dev[0]) / window_s).astype(np.int64)
    starts = np.flatnonzero(np.r_[True, bins[1:] != bins[:-1]])
    minima = np.minimum.reduceat(raw, starts)
    ends = np.r_[starts[1:], len(t_dev)] - 1
    centres = 0.5 * (t_dev[starts] + t_dev[ends])

    def to_host(t):
        t = np.asarray(t, dtype=np.float64)
        return t + np.interp(t, centres, minima)

    return to_host
