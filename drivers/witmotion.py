"""WitMotion serial protocols (WT901, JY901, HWT901B, WT901BLECL), sans-I/O.

The standard protocol sends 11-byte frames ``55 | TYPE | four int16 LE | SUM`` with ``SUM = sum(bytes 0..9) & 0xFF``;
each type carries one quantity (0x50 time, 0x51 accel, 0x52 gyro, 0x53 angle, 0x54 mag, 0x59 quaternion). A
9-axis sample is therefore spread over several frames with no sequence number: the device sends the enabled types
of one output cycle in increasing type order, so frames are grouped by arrival (see :class:`WitmotionDecoder`).

The BLE variant (WT901BLECL "5.0") sends 20-byte frames ``55 61`` + nine int16 LE (accel, gyro, angle) with no
checksum (see :class:`WitmotionBleDecoder` for what can be guaranteed without one).

0x55 occurs in payloads (any int16 may hold it), so frames are never found by splitting on it: a candidate at
every 0x55 is checked and the scan slides one byte on when a check fails.
"""
from __future__ import annotations

import datetime
import math
import struct

from imurig.drivers.decoder import Decoder, GapDetector, quat_from_ypr_deg
from imurig.drivers.sample import FLAG_HOST_TIME, Sample

HEADER = 0x55
FRAME_BYTES = 11
STANDARD_GRAVITY_M_S2 = 9.80665
ACCEL_FULL_SCALE_G = 16.0
GYRO_FULL_SCALE_DPS = 2000.0
ANGLE_FULL_SCALE_DEG = 180.0
RAW_FULL_SCALE = 32768.0

TYPE_TIME = 0x50
TYPE_ACCEL = 0x51
TYPE_GYRO = 0x52
TYPE_ANGLE = 0x53
TYPE_MAG = 0x54
TYPE_QUATERNION = 0x59
TYPE_REGISTER_REPLY = 0x5F
#: frame types the official resolver accepts (0x55..0x58, 0x5A, 0x5B: port status, pressure, GPS, GPS accuracy…)
VALID_TYPES = frozenset(range(0x50, 0x5C)) | {TYPE_REGISTER_REPLY}

ACCEL_M_S2_PER_LSB = ACCEL_FULL_SCALE_G * STANDARD_GRAVITY_M_S2 / RAW_FULL_SCALE
GYRO_RAD_S_PER_LSB = math.radians(GYRO_FULL_SCALE_DPS) / RAW_FULL_SCALE
ANGLE_DEG_PER_LSB = ANGLE_FULL_SCALE_DEG / RAW_FULL_SCALE
QUAT_PER_LSB = 1.0 / RAW_FULL_SCALE

_EPOCH_ORDINAL = datetime.date(2000, 1, 1).toordinal()
_WORDS = struct.Struct("<4h")
_TIME = struct.Struct("<6BH")


def encode_frame(frame_type: int, payload: bytes) -> bytes:
    """One 11-byte standard frame of ``frame_type`` around an 8-byte ``payload`` (checksum appended)."""
    if len(payload) != 8:
        raise ValueError(f"a WitMotion frame carries 8 payload bytes, got {len(payload)}")
    body = bytes([HEADER, frame_type]) + payload
    return body + bytes([sum(body) & 0xFF])


def encode_words(frame_type: int, words: tuple[int, int, int, int]) -> bytes:
    """One standard frame carrying four int16 raw values."""
    return encode_frame(frame_type, _WORDS.pack(*words))


def encode_time(year: int, month: int, day: int, hour: int, minute: int, second: int, millisecond: int) -> bytes:
    """A 0x50 time frame (``year`` as the full year, 2000..2255)."""
    return encode_frame(TYPE_TIME, _TIME.pack(year - 2000, month, day, hour, minute, second, millisecond))


def device_time_s(payload: bytes | memoryview) -> float | None:
    """Seconds since 2000-01-01 00:00 of a 0x50 payload (YY MM DD hh mm ss ms), or None if it is no valid date."""
    yy, mo, dd, hh, mi, ss, ms = _TIME.unpack(payload)
    if not (1 <= mo <= 12 and 1 <= dd <= 31 and hh < 24 and mi < 60 and ss < 60 and ms < 1000):
        return None
    try:
        days = datetime.date(2000 + yy, mo, dd).toordinal() - _EPOCH_ORDINAL
    except ValueError:
        return None
    return days * 86400.0 + hh * 3600.0 + mi * 60.0 + ss + ms * 1e-3


class WitmotionDecoder(Decoder):
    """Incremental decoder of the 11-byte standard protocol: one :class:`Sample` per gyro (0x52) frame.

    Grouping: the frames of one output cycle arrive in increasing type order (0x50 time, 0x51 accel, 0x52 gyro,
    0x53 angle, 0x54 mag, …, 0x59 quaternion). A cycle ends when a frame's type is not above the previous frame's
    type, or when the frame type that closed the previous cycle arrives (learned, so that a steady stream emits each
    sample as soon as its last frame is in, not one frame later). The sample of a cycle is its gyro frame together
    with the accel, mag, angle and quaternion frames of the same cycle, i.e. the accel sent just before the gyro and
    the angle/mag/quaternion just after it. A cycle without a gyro frame (lost to a bad checksum) gives no sample;
    the quaternion is the 0x59 frame when present, else the one of the 0x53 roll/pitch/yaw angles.

    Time: the 0x50 frame is the module's on-chip clock (1 ms resolution). A cycle with a valid 0x50 frame is
    stamped with it (s since 2000-01-01 of that clock; steps over 1.5 typical intervals set ``FLAG_GAP_BEFORE``);
    otherwise ``FLAG_HOST_TIME`` is set and the sample gets the receive time of the read that completed it,
    which the decoder's host clock turns into times spread at the stream's rate (``drivers.host_clock``), shifted
    by the last seen (device - host) offset once the stream has carried device time, so that both kinds share one
    time base. The magnetometer is in raw LSB (``mag_unit="au"``: the scale is model-specific).
    """

    protocol = "witmotion"
    detect_preference = 30          # an 8-bit sum a frame

    def __init__(self, sensor_id: str = "imu") -> None:
        super().__init__(sensor_id)
        self._buffer = bytearray()
        self._cycle: dict[int, bytes] = {}
        self._last_type = -1
        self._cycle_end_type: int | None = None   # the type that closed the last complete cycle
        self._rx: float | None = None             # receive time of the read being decoded
        self._host_offset_s: float | None = None  # device time - host time, once device time was seen
        self._gaps = GapDetector()
        self.register_replies: list[bytes] = []   # payloads of 0x5F frames (register reads), bounded

    def feed(self, data: bytes, rx_time_s: float | None = None) -> list[Sample]:
        self.stats.bytes_in += len(data)
        self._rx = rx_time_s
        buf = self._buffer
        buf += data
        out: list[Sample] = []
        stats = self.stats
        pos, n = 0, len(buf)
        while True:
            start = buf.find(HEADER, pos)
            if start < 0:
                stats.bytes_skipped += n - pos
                pos = n
                break
            stats.bytes_skipped += start - pos
            pos = start
            if n - pos < FRAME_BYTES:
                break
            frame_type = buf[pos + 1]
            if frame_type not in VALID_TYPES:
                stats.bytes_skipped += 1
                pos += 1
                continue
            if sum(buf[pos:pos + 10]) & 0xFF != buf[pos + 10]:
                stats.checksum_errors += 1
                stats.bytes_skipped += 1
                pos += 1
                continue
            stats.frames += 1
            payload = bytes(buf[pos + 2:pos + 10])
            pos += FRAME_BYTES
            if frame_type == TYPE_REGISTER_REPLY:
                if len(self.register_replies) < 64:
                    self.register_replies.append(payload)
                continue
            if frame_type <= self._last_type:
                self._close_cycle(out)
            self._cycle[frame_type] = payload
            self._last_type = frame_type
            if frame_type == self._cycle_end_type:
                self._close_cycle(out)
        del buf[:pos]
        stats.samples += len(out)
        return out

    def flush(self) -> list[Sample]:
        """End of input: the open cycle's sample (its last frames may be missing), then the held bytes skipped."""
        out: list[Sample] = []
        self._close_cycle(out)
        self.stats.bytes_skipped += len(self._buffer)
        self._buffer.clear()
        self.stats.samples += len(out)
        return out

    def _close_cycle(self, out: list[Sample]) -> None:
        cycle = self._cycle
        if not cycle:
            return
        self._cycle_end_type = self._last_type
        self._last_type = -1
        self._cycle = {}
        gyro = cycle.get(TYPE_GYRO)
        if gyro is None:
            return
        rx = self._rx
        t_s = device_time_s(cycle[TYPE_TIME]) if TYPE_TIME in cycle else None
        if t_s is not None:
            if rx is not None:
                self._host_offset_s = t_s - rx
            flags = self._gap_flag(self._gaps, t_s)
        else:
            flags = FLAG_HOST_TIME
            t_s = float("nan") if rx is None else rx + (self._host_offset_s or 0.0)
        gx, gy, gz, _ = _WORDS.unpack(gyro)
        accel = mag = quat = None
        if TYPE_ACCEL in cycle:
            ax, ay, az, _ = _WORDS.unpack(cycle[TYPE_ACCEL])
            accel = (ax * ACCEL_M_S2_PER_LSB, ay * ACCEL_M_S2_PER_LSB, az * ACCEL_M_S2_PER_LSB)
        if TYPE_MAG in cycle:
            mx, my, mz, _ = _WORDS.unpack(cycle[TYPE_MAG])
            mag = (float(mx), float(my), float(mz))
        if TYPE_QUATERNION in cycle:
            quat = _normalised(tuple(v * QUAT_PER_LSB for v in _WORDS.unpack(cycle[TYPE_QUATERNION])))
        elif TYPE_ANGLE in cycle:
            roll, pitch, yaw, _ = _WORDS.unpack(cycle[TYPE_ANGLE])
            quat = quat_from_ypr_deg(yaw * ANGLE_DEG_PER_LSB, pitch * ANGLE_DEG_PER_LSB, roll * ANGLE_DEG_PER_LSB)
        out.append(Sample(
            sensor_id=self.sensor_id,
            t_s=t_s,
            gyro_rad_s=(gx * GYRO_RAD_S_PER_LSB, gy * GYRO_RAD_S_PER_LSB, gz * GYRO_RAD_S_PER_LSB),
            accel_m_s2=accel,
            mag=mag,
            mag_unit="au" if mag is not None else "",
            quat_wxyz=quat,
            flags=flags,
        ))


def _normalised(q: tuple[float, ...]) -> tuple[float, float, float, float] | None:
    norm = math.sqrt(sum(v * v for v in q))
    if norm < 0.5:            # not a quaternion the device meant (all zero when fusion is off)
        return None
    return (q[0] / norm, q[1] / norm, q[2] / norm, q[3] / norm)


# --- BLE variant -------------------------------------------------------------------------------------------------

BLE_FRAME_BYTES = 20
BLE_TYPE_DATA = 0x61
BLE_TYPE_REGISTER_REPLY = 0x71
_BLE_HEADERS = (bytes([HEADER, BLE_TYPE_DATA]), bytes([HEADER, BLE_TYPE_REGISTER_REPLY]))
_BLE_WORDS = struct.Struct("<9h")


def encode_ble_frame(accel_raw: tuple[int, int, int], gyro_raw: tuple[int, int, int],
                     angle_raw: tuple[int, int, int]) -> bytes:
    """One 20-byte ``55 61`` frame from raw int16 accel, gyro and angle (roll, pitch, yaw) values."""
    return bytes([HEADER, BLE_TYPE_DATA]) + _BLE_WORDS.pack(*accel_raw, *gyro_raw, *angle_raw)


def _holds_header(buf: bytearray, start: int, end: int) -> bool:
    """True if a ``55 61``/``55 71`` pair starts in ``buf[start:end - 1]``."""
    i = buf.find(HEADER, start, end - 1)
    while i >= 0:
        if buf[i + 1] in (BLE_TYPE_DATA, BLE_TYPE_REGISTER_REPLY):
            return True
        i = buf.find(HEADER, i + 1, end - 1)
    return False


class WitmotionBleDecoder(Decoder):
    """Incremental decoder of the 20-byte BLE frames ``55 61`` (one :class:`Sample` each) and ``55 71`` replies.

    There is no checksum, so a frame is accepted on structure only: a ``55 61``/``55 71`` header that directly
    follows the previous accepted frame, or whose 18 payload bytes hold no other header, or that is followed 20 bytes
    later by another header (at the end of input, a last whole frame is accepted too). What this guarantees: a
    stream of back-to-back frames is decoded completely however it is split into reads; garbage between frames that
    does not contain the byte pairs ``55 61``/``55 71`` loses no frame and adds none (except a frame between two
    garbage runs whose own payload holds such a pair, about 1 in 3600 frames). What it cannot guarantee: garbage
    that holds such a pair can yield a false frame (and, if that overlaps the next real frame, lose it); a
    corrupted payload is undetectable. Host receive time only (``FLAG_HOST_TIME``).
    """

    protocol = "witmotion-ble"
    detect_preference = 50          # structure only, no checksum

    def __init__(self, sensor_id: str = "imu") -> None:
        super().__init__(sensor_id)
        self._buffer = bytearray()
        self._locked = False          # the previous frame ended exactly where the buffer now starts
        self._last_rx: float | None = None

    def feed(self, data: bytes, rx_time_s: float | None = None) -> list[Sample]:
        self.stats.bytes_in += len(data)
        self._buffer += data
        self._last_rx = rx_time_s
        out = self._scan(rx_time_s, final=False)
        self.stats.samples += len(out)
        return out

    def flush(self) -> list[Sample]:
        out = self._scan(self._last_rx, final=True)   # the held bytes came with the last read
        self.stats.bytes_skipped += len(self._buffer)
        self._buffer.clear()
        self._locked = False
        self.stats.samples += len(out)
        return out

    def _scan(self, rx_time_s: float | None, final: bool) -> list[Sample]:
        buf = self._buffer
        stats = self.stats
        out: list[Sample] = []
        pos, n = 0, len(buf)
        while True:
            start = buf.find(HEADER, pos)
            if start < 0:
                stats.bytes_skipped += n - pos
                pos = n
                self._locked = False
                break
            if start != pos:
                stats.bytes_skipped += start - pos
                self._locked = False
                pos = start
            if n - pos < 2:
                break
            if bytes(buf[pos:pos + 2]) not in _BLE_HEADERS:
                stats.bytes_skipped += 1
                pos += 1
                self._locked = False
                continue
            if n - pos < BLE_FRAME_BYTES:
                break
            if not self._locked and _holds_header(buf, pos + 1, pos + BLE_FRAME_BYTES):
                # A rival header inside: accept only if another header follows right after the frame.
                if n - pos >= BLE_FRAME_BYTES + 2:
                    if bytes(buf[pos + BLE_FRAME_BYTES:pos + BLE_FRAME_BYTES + 2]) not in _BLE_HEADERS:
                        stats.bytes_skipped += 1
                        pos += 1
                        continue
                elif not (final and n - pos == BLE_FRAME_BYTES):
                    if final:
                        stats.bytes_skipped += 1
                        pos += 1
                        continue
                    break
            frame_type = buf[pos + 1]
            values = _BLE_WORDS.unpack_from(buf, pos + 2)
            pos += BLE_FRAME_BYTES
            self._locked = True
            stats.frames += 1
            if frame_type == BLE_TYPE_DATA:
                out.append(self._sample(values, rx_time_s))
        del buf[:pos]
        return out

    def _sample(self, v: tuple[int, ...], rx_time_s: float | None) -> Sample:
        """Scale one frame's raw values: accel, gyro, then roll, pitch, yaw."""
        k_a, k_g, k_d = ACCEL_M_S2_PER_LSB, GYRO_RAD_S_PER_LSB, ANGLE_DEG_PER_LSB
        return Sample(
            sensor_id=self.sensor_id,
            t_s=float("nan") if rx_time_s is None else rx_time_s,
            gyro_rad_s=(v[3] * k_g, v[4] * k_g, v[5] * k_g),
            accel_m_s2=(v[0] * k_a, v[1] * k_a, v[2] * k_a),
            quat_wxyz=quat_from_ypr_deg(v[8] * k_d, v[7] * k_d, v[6] * k_d),
            flags=FLAG_HOST_TIME,
        )
