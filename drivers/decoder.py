"""What every protocol decoder shares: the incremental interface and its health counters.

Decoders are sans-I/O: ``feed(data, rx_time_s)`` takes the bytes of one read and returns the samples completed by
them; partial frames are kept for the next call. They never block, sleep, read a clock or raise on device garbage:
they count it, slide one byte on and resynchronise.
"""
from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass

from imurig.drivers.sample import FLAG_GAP_BEFORE, FLAG_HOST_TIME, Sample


@dataclass
class DecoderStats:
    """Health of a decoder, as data (the HUD and the CLI print it)."""

    bytes_in: int = 0
    frames: int = 0             # frames/messages that passed their checks
    samples: int = 0            # samples emitted
    checksum_errors: int = 0    # candidate frames whose checksum/CRC failed
    bytes_skipped: int = 0      # bytes dropped while searching for a frame
    gaps: int = 0               # counter jumps or time gaps flagged on emitted samples

    def summary(self) -> str:
        return (f"{self.samples} samples, {self.bytes_in} bytes, {self.frames} frames, "
                f"{self.checksum_errors} checksum errors, {self.bytes_skipped} bytes skipped, {self.gaps} gaps")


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

    def __init_subclass__(cls, **kwargs) -> None:
        super().__init_subclass__(**kwargs)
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

    @abstractmethod
    def feed(self, data: bytes, rx_time_s: float | None = None) -> list[Sample]:
        """Consume ``data`` (bytes of one read, received at host time ``rx_time_s`` in s) and return new samples."""

    def flush(self) -> list[Sample]:
        """End of input: return any sample still held back (the trailing partial frame is counted as skipped)."""
        return []

    def _gap_flag(self, gaps: "GapDetector", t_s: float) -> int:
        """``FLAG_GAP_BEFORE`` (counted in ``stats.gaps``) if ``gaps`` finds samples missing before device time
        ``t_s`` (s), else 0."""
        if gaps.update(t_s):
            self.stats.gaps += 1
            return FLAG_GAP_BEFORE
        return 0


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
