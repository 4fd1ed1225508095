"""x-io x-IMU3 data messages (ASCII and binary), sans-I/O.

Every message ends with ``\\n`` (0x0A). ASCII inertial: ``I,<timestamp µs>,gx,gy,gz,ax,ay,az\\r\\n`` (°/s, g).
Binary: ID + 0x80 (inertial 0xC9), then a little-endian u64 timestamp in µs and float32 values, byte-stuffed so
that the payload holds no 0x0A (``DB DC`` → 0x0A, ``DB DD`` → 0xDB), then 0x0A. Binary messages have no checksum:
they are validated by their exact unstuffed length. Lines ``{…}`` (JSON command replies) and ``^…`` (mux) are
counted as frames and not decoded.
"""
from __future__ import annotations

import math
import struct

from imurig.drivers.decoder import DelimitedDecoder, GapDetector
from imurig.drivers.sample import Sample

TERMINATOR = 0x0A
ESCAPE = 0xDB
ESCAPED_TERMINATOR = 0xDC
ESCAPED_ESCAPE = 0xDD
BINARY_ID_OFFSET = 0x80
MAX_MESSAGE_BYTES = 1024
STANDARD_GRAVITY_M_S2 = 9.80665
US_PER_S = 1e6
RAD_PER_DEG = math.pi / 180.0

ID_INERTIAL = ord("I")
#: number of float32 values after the timestamp, per data message ID (x-IMU3 data_messages)
FLOAT_COUNTS = {
    ord("I"): 6,   # inertial: gyro °/s, accel g
    ord("M"): 3,   # magnetometer a.u.
    ord("Q"): 4,   # quaternion w, x, y, z
    ord("R"): 9,   # rotation matrix
    ord("A"): 3,   # Euler angles deg
    ord("L"): 7,   # linear acceleration: quaternion + accel g
    ord("E"): 7,   # earth acceleration: quaternion + accel g
    ord("H"): 3,   # high-g accelerometer g
    ord("T"): 1,   # temperature °C
    ord("B"): 3,   # battery %, V, charging status
    ord("W"): 2,   # RSSI %, dBm
}
#: data messages that carry text after the timestamp (notification, error, serial accessory)
TEXT_IDS = frozenset(map(ord, "NFS"))
_U64 = struct.Struct("<Q")
_INERTIAL = struct.Struct("<Q6f")


def stuff(data: bytes) -> bytes:
    """Byte-stuff a binary message body so that it holds no 0x0A."""
    return data.replace(b"\xdb", b"\xdb\xdd").replace(b"\n", b"\xdb\xdc")


def unstuff(data: bytes) -> bytes | None:
    """Undo :func:`stuff`; None if an escape byte is followed by anything but 0xDC/0xDD."""
    if ESCAPE not in data:
        return data
    out = bytearray()
    i, n = 0, len(data)
    while i < n:
        j = data.find(b"\xdb", i)
        if j < 0:
            out += data[i:]
            break
        out += data[i:j]
        if j + 1 >= n:
            return None
        nxt = data[j + 1]
        if nxt == ESCAPED_TERMINATOR:
            out.append(TERMINATOR)
        elif nxt == ESCAPED_ESCAPE:
            out.append(ESCAPE)
        else:
            return None
        i = j + 2
    return bytes(out)


def encode_inertial_binary(timestamp_us: int, gyro_dps: tuple[float, float, float],
                           accel_g: tuple[float, float, float]) -> bytes:
    """One binary inertial message (stuffed, terminated)."""
    body = bytes([ID_INERTIAL + BINARY_ID_OFFSET]) + _INERTIAL.pack(timestamp_us, *gyro_dps, *accel_g)
    return stuff(body) + b"\n"


def encode_inertial_ascii(timestamp_us: int, gyro_dps: tuple[float, float, float],
                          accel_g: tuple[float, float, float], digits: int = 9) -> bytes:
    """One ASCII inertial line, values with ``digits`` significant digits (9 keeps float32 exact)."""
    values = ",".join(f"{v:.{digits}g}" for v in (*gyro_dps, *accel_g))
    return f"I,{timestamp_us},{values}\r\n".encode("ascii")


class Ximu3Decoder(DelimitedDecoder):
    """Incremental x-IMU3 decoder: one :class:`Sample` per inertial message, ASCII or binary (mixed is fine).

    Time is the device's µs timestamp (u64, no wrap); a step that is not a plausible sample interval (the clock
    stands still, goes back, or jumps by more than 1.5 typical intervals) sets ``FLAG_GAP_BEFORE``. Gyro °/s →
    rad/s, accel g → m/s² (g = 9.80665 m/s²). Other data messages are counted in ``stats.frames`` (valid by
    length or field count; notification, error and serial-accessory text by their timestamp) without a sample; a segment that is no valid message has its bytes counted as skipped,
    except for an inertial message found at its end (bytes before it skipped). Resynchronisation is automatic at
    the next 0x0A. With no checksum, what is guaranteed: a stream of messages decodes completely however it is
    split into reads, and garbage holding no 0x0A put between messages loses no inertial message unless the
    garbage and the message behind it happen to form another valid message (possible only when the garbage starts
    with a binary ID byte or ``^``); a corrupted payload of the right length is not detectable.
    """

    protocol = "ximu3"
    detect_preference = 40          # no checksum: length or field count
    terminator = TERMINATOR
    max_segment_bytes = MAX_MESSAGE_BYTES

    def __init__(self, sensor_id: str = "imu") -> None:
        super().__init__(sensor_id)
        self._gaps = GapDetector()

    def _segment(self, msg: bytes, n_bytes: int, rx_time_s: float | None, out: list[Sample]) -> None:
        """Decode one terminated segment; if it is no valid message, look for an inertial message at its end
        (garbage before a message ends up in front of it, as there is no start marker)."""
        if not msg or msg == b"\r":
            self.stats.bytes_skipped += n_bytes
            return
        if self._whole(msg, out):
            return
        start = self._inertial_suffix(msg)
        if start > 0 and self._whole(msg[start:], out):
            self.stats.bytes_skipped += start
            return
        self.stats.bytes_skipped += n_bytes

    @staticmethod
    def _inertial_suffix(msg: bytes) -> int:
        """Start of an inertial message (binary or ASCII) that ends the segment, or -1."""
        binary_id = ID_INERTIAL + BINARY_ID_OFFSET
        p = msg.find(binary_id, 1)
        while p >= 0:
            body = unstuff(msg[p:])
            if body is not None and len(body) == _INERTIAL.size + 1:
                return p
            p = msg.find(binary_id, p + 1)
        return msg.rfind(b"I,", 1)

    def _whole(self, msg: bytes, out: list[Sample]) -> bool:
        """Decode ``msg`` as one whole message; False (nothing counted) if it is not one."""
        stats = self.stats
        first = msg[0]
        if first >= BINARY_ID_OFFSET:
            body = unstuff(msg)
            kind = first - BINARY_ID_OFFSET
            if body is not None and kind in TEXT_IDS and len(body) >= 9:
                stats.frames += 1
                return True
            count = FLOAT_COUNTS.get(kind)
            if body is None or count is None or len(body) != 9 + 4 * count:
                return False
            stats.frames += 1
            if first - BINARY_ID_OFFSET == ID_INERTIAL:
                ts, gx, gy, gz, ax, ay, az = _INERTIAL.unpack_from(body, 1)
                out.append(self._sample(ts, (gx, gy, gz), (ax, ay, az)))
            return True
        if first == ord("^") or (first == ord("{") and msg.rstrip(b"\r").endswith(b"}")):
            stats.frames += 1
            return True
        if msg[1:2] != b",":
            return False
        if first in TEXT_IDS:
            parts = msg.split(b",", 2)
            if len(parts) == 3 and parts[1].isdigit():
                stats.frames += 1
                return True
            return False
        count = FLOAT_COUNTS.get(first)
        if count is None:
            return False
        parts = msg.rstrip(b"\r").split(b",")
        try:
            ts = int(parts[1])
            values = [float(p) for p in parts[2:]]
        except ValueError:
            return False
        if len(values) != count or ts < 0 or not all(math.isfinite(v) for v in values):
            return False
        stats.frames += 1
        if first == ID_INERTIAL:
            out.append(self._sample(ts, values[0:3], values[3:6]))
        return True

    def _sample(self, timestamp_us: int, gyro_dps, accel_g) -> Sample:
        t_s = timestamp_us / US_PER_S
        flags = self._gap_flag(self._gaps, t_s)
        k, g = RAD_PER_DEG, STANDARD_GRAVITY_M_S2
        return Sample(
            sensor_id=self.sensor_id, t_s=t_s,
            gyro_rad_s=(gyro_dps[0] * k, gyro_dps[1] * k, gyro_dps[2] * k),
            accel_m_s2=(accel_g[0] * g, accel_g[1] * g, accel_g[2] * g),
            flags=flags,
        )
