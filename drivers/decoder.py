"""What every protocol decoder shares: the incremental interface and its health counters.

Decoders are sans-I/O: ``feed(data, rx_time_s)`` takes the bytes of one read and returns the samples completed by
them; partial frames are kept for the next call. They never block, sleep, read a clock or raise on device garbage:
they count it, slide one byte on and resynchronise.

Host-clocked samples (``FLAG_HOST_TIME``: the protocol, or this message, has no device time) are stamped by the
decoder with their read's receive time; the base class then gives them their times on the decoder's
:class:`~imurig.drivers.host_clock.HostClock` (spread at the stream's rate, ending at or before the receive time),
for every decoder, in every caller: live, replay and the offline decode of a recording all run this same code on
the same receive times. While the rate is still unknown (the first ~0.1 s) reads of several samples are held back
and come out of a later ``feed`` or ``flush``.
"""
from __future__ import annotations

import functools
import math
from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from imurig.drivers.host_clock import HostClock
from imurig.drivers.sample import FLAG_GAP_BEFORE, FLAG_HOST_TIME, Sample, SampleParts


@dataclass
class DecoderStats:
    """Health of a decoder, as data (the HUD and the CLI print it)."""

    bytes_in: int = 0
    frames: int = 0             # frames/messages that passed their checks
    samples: int = 0            # samples emitted
    checksum_errors: int = 0    # candidate frames whose checksum/CRC failed
    bytes_skipped: int = 0      # bytes dropped while searching for a frame
    gaps: int = 0               # counter jumps or time gaps flagged on emitted samples (host clock: stalls)
    rate_changes: int = 0       # host-clocked streams: rate changes the host clock saw

    def summary(self) -> str:
        text = (f"{self.samples} samples, {self.bytes_in} bytes, {self.frames} frames, "
                f"{self.checksum_errors} checksum errors, {self.bytes_skipped} bytes skipped, {self.gaps} gaps")
        return text + (f", {self.rate_changes} rate changes" if self.rate_changes else "")


#: Every protocol, by name: each concrete decoder class that sets ``protocol`` adds itself when it is defined
#: (:meth:`Decoder.__init_subclass__`). ``drivers.protocols.PROTOCOLS`` is this dict, with every module imported.
REGISTRY: dict[str, type["Decoder"]] = {}

#: ``detect_preference`` of a decoder that does not say: after every protocol that does.
LAST_PREFERENCE = 1000


class Decoder(ABC):
    """Base class: subclasses implement :meth:`feed` (and :meth:`flush` if they hold a pending sample).

    A subclass that sets ``protocol`` in its own body is a protocol: it is registered under that name (in
    :data:`REGISTRY`), and what the rest of imurig needs to know of it are these class attributes, read nowhere
    else: the name, its rank in detection and the bytes that start it.
    """

    #: protocol name, as the ``protocol`` parameter and the command line take it
    protocol: str = ""
    #: rank on equal coverage in ``drivers.detect`` (lower wins): the strongest frame check first
    detect_preference: int = LAST_PREFERENCE
    #: bytes a serial source sends after opening the port to make the device stream (empty: none needed)
    start_command: bytes = b""

    _feeding = False                # inside feed/flush: a subclass's feed calling its parent's is timed once
    _last_feed_rx_s: float | None = None    # receive time of the newest read fed

    def __init_subclass__(cls, **kwargs) -> None:
        super().__init_subclass__(**kwargs)
        for method, wrap in (("feed", _timed_feed), ("flush", _timed_flush)):
            own = cls.__dict__.get(method)
            if own is not None and not getattr(own, "_host_timed", False):
                setattr(cls, method, wrap(own))
        name = cls.__dict__.get("protocol")
        if not name:
            return                  # a shared base (DelimitedDecoder) or a subclass that keeps its parent's name
        known = REGISTRY.get(name)
        if known is not None and (known.__module__, known.__qualname__) != (cls.__module__, cls.__qualname__):
            raise TypeError(f"protocol {name!r} is already registered by {known.__module__}.{known.__qualname__}; "
                            f"{cls.__module__}.{cls.__qualname__} needs another name")
        REGISTRY[name] = cls        # the same class defined again (a module reload) replaces itself

    def __init__(self, sensor_id: str = "imu") -> None:
        self.sensor_id = sensor_id
        self.stats = DecoderStats()
        #: the times of this stream's host-clocked samples (its ``rate_hz``, ``changes``, ``stalls``)
        self.host_clock = HostClock()

    @abstractmethod
    def feed(self, data: bytes, rx_time_s: float | None = None) -> list[Sample]:
        """Consume ``data`` (bytes of one read, received at host time ``rx_time_s`` in s) and return new samples."""

    def flush(self) -> list[Sample]:
        """End of input: return any sample still held back (the trailing partial frame is counted as skipped)."""
        return []

    def feed_parts(self, data: bytes, rx_time_s: float | None = None) -> "SampleParts":
        """:meth:`feed`, its samples as :class:`~imurig.drivers.sample.SampleParts`: a decoder that decodes runs of
        frames at once (Xsens) hands them over as blocks, with no :class:`Sample` made per frame; the same samples
        as :meth:`feed` would give, in order."""
        return SampleParts(self.feed(data, rx_time_s))

    def _gap_flag(self, gaps: "GapDetector", t_s: float) -> int:
        """``FLAG_GAP_BEFORE`` (counted in ``stats.gaps``) if ``gaps`` finds samples missing before device time
        ``t_s`` (s), else 0."""
        if gaps.update(t_s):
            self.stats.gaps += 1
            return FLAG_GAP_BEFORE
        return 0

    def _host_timed(self, out: list[Sample], rx_time_s: float | None, flushing: bool) -> list[Sample]:
        """``out`` (one read's samples, or a flush's) with the host-clocked ones on the host clock.

        A read whose samples all carry ``FLAG_HOST_TIME`` goes through :attr:`host_clock`; each sample keeps its
        own shift from the receive time (WitMotion's device offset, once a stream has carried device time). A read
        that mixes device and host times (a WitMotion cycle whose time frame was lost) keeps the decoder's times,
        as does a read without a receive time."""
        clock = self.host_clock
        timed_here = bool(out) and rx_time_s is not None and all(s.flags & FLAG_HOST_TIME for s in out)
        if timed_here:
            for sample in out:       # keep each one's shift from the receive time (in place: not yet handed out)
                _set(sample, "t_s", sample.t_s - rx_time_s)
        placed = clock.stamp(rx_time_s, out) if timed_here else []
        if flushing:
            placed += clock.flush()          # what it held came before these (stamp kept them in order)
        if timed_here:
            return self._retimed(placed)
        return self._retimed(placed) + out if placed else out

    def _retimed(self, placed) -> list[Sample]:
        """The placed samples with their times (placed time + own shift) and a stall's gap flag, in place: a
        sample is a frozen value once it leaves the decoder, and these have not left it yet."""
        out = []
        for sample, t_s, gap in placed:
            _set(sample, "t_s", t_s + sample.t_s)
            if gap:
                _set(sample, "flags", sample.flags | FLAG_GAP_BEFORE)
                self.stats.gaps += 1
            out.append(sample)
        self.stats.rate_changes = self.host_clock.change_count
        return out


_set = object.__setattr__       # (a frozen dataclass's own __init__ sets its fields this way)


def _timed_feed(feed):
    """``feed`` with its host-clocked samples put on the decoder's host clock (see :meth:`Decoder._host_timed`)."""

    @functools.wraps(feed)
    def timed(self, data: bytes, rx_time_s: float | None = None) -> list[Sample]:
        if self._feeding:
            return feed(self, data, rx_time_s)
        self._feeding = True
        self._last_feed_rx_s = rx_time_s
        try:
            out = feed(self, data, rx_time_s)
        finally:
            self._feeding = False
        return self._host_timed(out, rx_time_s, flushing=False)

    timed._host_timed = True
    return timed


def _timed_flush(flush):
    """``flush`` that also places what the host clock still holds (before the flush's own samples)."""

    @functools.wraps(flush)
    def timed(self) -> list[Sample]:
        if self._feeding:
            return flush(self)
        self._feeding = True
        try:
            out = flush(self)
        finally:
            self._feeding = False
        # the flush's own samples came with the last read: its receive time
        return self._host_timed(out, self._last_feed_rx_s, flushing=True)

    timed._host_timed = True
    return timed


Decoder.flush = _timed_flush(Decoder.flush)     # a decoder without a flush of its own still releases the clock's


class DelimitedDecoder(Decoder):
    """Base for protocols framed by a terminator byte (text lines, x-IMU3 messages): splits the stream at
    ``terminator``, keeps the unterminated tail (at most ``max_segment_bytes``; older bytes are skipped, since only
    the last ones before a terminator can hold a message) and hands each segment to :meth:`_segment`."""

    terminator: int = 0x0A
    max_segment_bytes: int = 1024

    def __init__(self, sensor_id: str = "imu") -> None:
        super().__init__(sensor_id)
        self._buffer = bytearray()
        self._last_rx: float | None = None

    def feed(self, data: bytes, rx_time_s: float | None = None) -> list[Sample]:
        self.stats.bytes_in += len(data)
        buf = self._buffer
        buf += data
        self._last_rx = rx_time_s
        out: list[Sample] = []
        pos = 0
        limit = self.max_segment_bytes
        while True:
            end = buf.find(self.terminator, pos)
            if end < 0:
                excess = len(buf) - pos - limit
                if excess > 0:
                    self.stats.bytes_skipped += excess
                    pos += excess
                break
            start = max(pos, end - limit)
            self.stats.bytes_skipped += start - pos
            self._segment(bytes(buf[start:end]), end + 1 - start, rx_time_s, out)
            pos = end + 1
        del buf[:pos]
        self.stats.samples += len(out)
        return out

    def flush(self) -> list[Sample]:
        """End of input: a last segment without its terminator is decoded too (a file need not end with one)."""
        out: list[Sample] = []
        if self._buffer:
            self._segment(bytes(self._buffer), len(self._buffer), self._last_rx, out)
            self._buffer.clear()
        self.stats.samples += len(out)
        return out

    @abstractmethod
    def _segment(self, segment: bytes, n_bytes: int, rx_time_s: float | None, out: list[Sample]) -> None:
        """Decode one segment (terminator excluded; ``n_bytes`` counts it) and append its sample(s) to ``out``,
        or count the bytes as skipped."""


def host_time(rx_time_s: float | None) -> tuple[float, int]:
    """``(t_s, flags)`` of a sample with no device clock: the host receive time (NaN when the caller gave none)
    and ``FLAG_HOST_TIME``."""
    return (float("nan") if rx_time_s is None else rx_time_s), FLAG_HOST_TIME


class Unwrapper:
    """Unwraps a device count modulo ``modulus`` (u16 packet counters, u32 tick clocks).

    A forward step of less than half the range is progress (across a wrap too). A zero or backward step (device
    reset, reordered input) keeps the wrap count and is reported to the caller, never hidden.
    """

    __slots__ = ("modulus", "_last_raw", "_wraps")

    def __init__(self, modulus: int) -> None:
        self.modulus = modulus
        self._last_raw: int | None = None
        self._wraps = 0

    def update(self, raw: int) -> tuple[int, int | None]:
        """Return ``(unwrapped value, forward step)``; the step is None for the first value and for a zero or
        backward step."""
        last = self._last_raw
        self._last_raw = raw
        if last is None:
            return raw, None
        step = (raw - last) % self.modulus
        if 0 < step < self.modulus // 2:
            if raw < last:
                self._wraps += 1
            return raw + self._wraps * self.modulus, step
        return raw + self._wraps * self.modulus, None


#: runs up to this long are unwrapped value by value (:func:`unwrap_many`)
SMALL_RUN = 16


def unwrap_many(unwrapper: Unwrapper, raw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:meth:`Unwrapper.update` for each of ``raw`` (N,) in turn, at once: ``(unwrapped values (N,) int64, steps
    (N,) int64)`` with step 0 where ``update`` gives None (the first value ever, a zero or backward step); the
    unwrapper ends as after the N updates."""
    if len(raw) <= SMALL_RUN:        # a live read's few: a numpy call costs more than these updates
        values, steps = [], []
        update = unwrapper.update
        for r in raw.tolist():
            value, step = update(r)
            values.append(value)
            steps.append(step or 0)
        return np.array(values, dtype=np.int64), np.array(steps, dtype=np.int64)
    raw = np.asarray(raw, dtype=np.int64)
    modulus = unwrapper.modulus
    last = unwrapper._last_raw
    prev = np.empty_like(raw)
    prev[1:] = raw[:-1]
    prev[0] = raw[0] if last is None else last
    step = (raw - prev) % modulus
    forward = (step > 0) & (step < modulus // 2)
    if last is None:
        forward[0] = False
    wraps = unwrapper._wraps + np.cumsum(forward & (raw < prev))
    unwrapper._last_raw = int(raw[-1])
    unwrapper._wraps = int(wraps[-1])
    return raw + wraps * modulus, np.where(forward, step, 0)


def unwrap_run(unwrapper: Unwrapper, raw: np.ndarray, forward: bool = False,
               dtype=np.int64) -> tuple[np.ndarray, np.ndarray | None]:
    """:func:`unwrap_many` for the values of one read, its usual case checked in C (the values as one list against
    one ``range``: a few calls whatever their number, no Python step per value): ``(unwrapped values (N,) int64,
    steps)``, where ``steps`` is None when every step, from the value before the run on, is the usual one and none
    wraps (a counter: 1; ``forward``, a clock: one constant step, ``0 < step < modulus / 2``), and else
    :func:`unwrap_many`'s steps (0 where :meth:`Unwrapper.update` gives None). The unwrapper ends as after the N
    updates. ``dtype`` np.float64 gives the values as floats (exact below 2^53: a clock to be scaled to seconds,
    without numpy's slower integer-by-float division)."""
    values = raw.tolist()
    last = unwrapper._last_raw
    n = len(values)
    if last is not None and n > 1:
        first, final = values[0], values[-1]
        if forward:
            step, half = values[1] - first, unwrapper.modulus // 2
            usual = 0 < step and 0 < first - last < half and final - first < half and \
                values == list(range(first, final + 1, step))
        else:
            usual = first - last == 1 and values == list(range(first, first + n))
        if usual:
            unwrapper._last_raw = final
            wraps = unwrapper._wraps
            out = raw.astype(dtype)
            return (out + wraps * unwrapper.modulus if wraps else out), None
    values, steps = unwrap_many(unwrapper, np.asarray(raw, dtype=np.int64))
    return (values if dtype is np.int64 else values.astype(dtype)), steps


class GapDetector:
    """Flags device-clock steps that are not plausible sample intervals.

    A step is a gap when the clock stands still or goes back, or when it exceeds ``factor`` times the typical
    interval (a running mean of the steps that were not flagged), so one lost sample (a double step) is flagged.
    Meant for device clocks, whose steps jitter little; times in s.
    """

    __slots__ = ("factor", "_last_t", "_typical_s")

    def __init__(self, factor: float = 1.5) -> None:
        self.factor = factor
        self._last_t: float | None = None
        self._typical_s: float | None = None

    def update(self, t_s: float) -> bool:
        """Feed the next sample time; True if samples are missing before it (or the clock went wrong)."""
        last = self._last_t
        self._last_t = t_s
        if last is None or t_s != t_s:
            return False
        dt = t_s - last
        if not dt > 0.0:
            return True
        typical = self._typical_s
        if typical is None:
            self._typical_s = dt
            return False
        if dt > self.factor * typical:
            return True
        self._typical_s = typical + 0.05 * (dt - typical)   # follows slow rate changes, not single gaps
        return False


def quat_from_ypr_deg(yaw_deg: float, pitch_deg: float, roll_deg: float) -> tuple[float, float, float, float]:
    """Unit quaternion ``[w, x, y, z]`` of the z-y'-x'' (yaw, pitch, roll) Euler angles in degrees.

    ``q_ref_body = Rz(yaw) ⊗ Ry(pitch) ⊗ Rx(roll)``, the aerospace convention of VectorNav YPR and WitMotion
    angle frames (same as scipy ``Rotation.from_euler("ZYX", [yaw, pitch, roll], degrees=True)``).
    """
    hy, hp, hr = (math.radians(a) * 0.5 for a in (yaw_deg, pitch_deg, roll_deg))
    cy, sy, cp, sp, cr, sr = math.cos(hy), math.sin(hy), math.cos(hp), math.sin(hp), math.cos(hr), math.sin(hr)
    return (cy * cp * cr + sy * sp * sr,
            cy * cp * sr - sy * sp * cr,
            cy * sp * cr + sy * cp * sr,
            sy * cp * cr - cy * sp * sr)
