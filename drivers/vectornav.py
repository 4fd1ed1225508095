"""VectorNav VN-100/200/300 output: ASCII ``$VN…`` messages and binary ``0xFA`` packets, sans-I/O.

ASCII: ``$VN<ID>,f1,…,fn*CC\\r\\n`` where ``CC`` is the 8-bit XOR of the bytes between ``$`` and ``*`` (2 hex
digits) or their CRC-16 (4 hex digits). ``$VNYMR`` (yaw, pitch, roll deg; mag Gauss; accel m/s²; gyro rad/s),
``$VNQMR`` (quaternion x, y, z, w — scalar LAST on the wire; mag, accel, gyro) and ``$VNIMU`` (uncompensated mag,
accel, gyro, temperature °C, pressure kPa) give samples; register replies and errors are kept in ``messages``.

Binary: ``FA | groups u8 | u16 LE field mask per set group | fields (group order, then bit order; LE) | CRC16 BE``.
The CRC is CRC-16-CCITT (poly 0x1021, init 0) over everything after ``FA``; run over the CRC too it gives 0. The
length follows from the masks and :data:`BINARY_FIELD_BYTES` (vnproglib ``Packet::BinaryGroupLengths``).
"""
from __future__ import annotations

import math
import struct
from binascii import crc_hqx

import numpy as np

from imurig import quat

from imurig.drivers.decoder import Decoder, GapDetector, _set, host_time, quat_from_ypr_deg
from imurig.drivers.sample import FLAG_HOST_TIME, Sample

BINARY_SYNC = 0xFA
ASCII_START = ord("$")
MAX_BINARY_BYTES = 600      # vnproglib PacketFinder's cap on a binary candidate
MAX_ASCII_BYTES = 512       # longest ASCII message considered before a candidate is dropped
NS_PER_S = 1e9

# Binary output groups (bit of the groups byte; bit 7 would announce an extension this decoder does not read).
GROUP_COMMON, GROUP_TIME, GROUP_IMU, GROUP_GPS, GROUP_ATTITUDE, GROUP_INS, GROUP_GPS2 = range(7)
N_GROUPS = 7

#: bytes of each field, [group][field bit]; 0 = no such field. vnproglib-1.2 ``Packet::BinaryGroupLengths``
#: (dawonn/vectornav packet.cpp), completed from the VN-300 definitions of newer firmware (Skyward
#: ``VN300Defs.h``, MIT): Time SyncOutCnt (4) and TimeStatus (1), GPS TimeInfo (2) and Dop (28), Attitude Heave
#: (12), and the GPS2 group, laid out as GPS.
BINARY_FIELD_BYTES: tuple[tuple[int, ...], ...] = (
    (8, 8, 8, 12, 16, 12, 24, 12, 12, 24, 20, 28, 2, 4, 8, 0),    # Common
    (8, 8, 8, 2, 8, 8, 8, 4, 4, 1, 0, 0, 0, 0, 0, 0),             # Time
    (2, 12, 12, 12, 4, 4, 16, 12, 12, 12, 12, 2, 40, 0, 0, 0),    # IMU
    (8, 8, 2, 1, 1, 24, 24, 12, 12, 12, 4, 4, 2, 28, 0, 0),       # GPS
    (2, 12, 16, 36, 12, 12, 12, 12, 12, 12, 28, 24, 12, 0, 0, 0), # Attitude
    (2, 24, 24, 12, 12, 12, 12, 12, 12, 4, 4, 68, 64, 0, 0, 0),   # INS
    (8, 8, 2, 1, 1, 24, 24, 12, 12, 12, 4, 4, 2, 28, 0, 0),       # GPS2
)

# (group, bit) of the fields decoded into a Sample.
COMMON_TIME_STARTUP = (GROUP_COMMON, 0)      # u64 ns since power-on
COMMON_YPR = (GROUP_COMMON, 3)               # 3 float32 deg
COMMON_QUATERNION = (GROUP_COMMON, 4)        # 4 float32 x, y, z, w
COMMON_ANGULAR_RATE = (GROUP_COMMON, 5)      # 3 float32 rad/s (compensated)
COMMON_ACCEL = (GROUP_COMMON, 8)             # 3 float32 m/s² (compensated)
COMMON_IMU = (GROUP_COMMON, 9)               # uncompensated accel m/s², gyro rad/s (6 float32)
COMMON_MAG_PRES = (GROUP_COMMON, 10)         # mag Gauss (3), temp °C, pressure kPa
COMMON_DELTA_THETA = (GROUP_COMMON, 11)      # dt s, dtheta deg (3), dvel m/s (3)
TIME_STARTUP = (GROUP_TIME, 0)               # u64 ns
IMU_UNCOMP_MAG = (GROUP_IMU, 1)              # Gauss
IMU_UNCOMP_ACCEL = (GROUP_IMU, 2)            # m/s²
IMU_UNCOMP_GYRO = (GROUP_IMU, 3)             # rad/s
IMU_DELTA_THETA = (GROUP_IMU, 6)             # dt s, dtheta deg (3)
IMU_MAG = (GROUP_IMU, 8)
IMU_ACCEL = (GROUP_IMU, 9)
IMU_ANGULAR_RATE = (GROUP_IMU, 10)
ATT_YPR = (GROUP_ATTITUDE, 1)
ATT_QUATERNION = (GROUP_ATTITUDE, 2)
ATT_DCM = (GROUP_ATTITUDE, 3)                # 9 float32; read row-major it is R_ned_body

_F3 = struct.Struct("<3f")
_F4 = struct.Struct("<4f")
_F6 = struct.Struct("<6f")
_F9 = struct.Struct("<9f")
_U64 = struct.Struct("<Q")

ASCII_SAMPLE_FIELDS = {"VNYMR": 12, "VNQMR": 13, "VNIMU": 11}


def crc16(data: bytes | bytearray | memoryview) -> int:
    """VectorNav CRC-16-CCITT (poly 0x1021, init 0; the XMODEM variant)."""
    return crc_hqx(data, 0)


def checksum8(data: bytes | bytearray | memoryview) -> int:
    """VectorNav/NMEA 8-bit XOR checksum of all bytes (folded as one big integer, not byte by byte)."""
    x = int.from_bytes(data, "little")
    width = len(data)
    while width > 1:
        half = (width + 1) // 2
        x = (x & ((1 << 8 * half) - 1)) ^ (x >> 8 * half)
        width = half
    return x


def ascii_message(body: str, crc: bool = False) -> bytes:
    """``$body*CC\\r\\n`` with the XOR checksum (or the 4-digit CRC16 when ``crc``), for commands and tests."""
    raw = body.encode("ascii")
    check = f"{crc16(raw):04X}" if crc else f"{checksum8(raw):02X}"
    return b"$" + raw + b"*" + check.encode("ascii") + b"\r\n"


def encode_binary(fields: dict[tuple[int, int], bytes]) -> bytes:
    """A binary packet from ``{(group, bit): field bytes}`` (sizes must match :data:`BINARY_FIELD_BYTES`)."""
    groups = 0
    masks = [0] * N_GROUPS
    for (group, bit), data in fields.items():
        if len(data) != BINARY_FIELD_BYTES[group][bit]:
            raise ValueError(f"field {(group, bit)} takes {BINARY_FIELD_BYTES[group][bit]} bytes, got {len(data)}")
        groups |= 1 << group
        masks[group] |= 1 << bit
    header = bytes([groups]) + b"".join(struct.pack("<H", masks[g]) for g in range(N_GROUPS) if groups >> g & 1)
    payload = b"".join(fields[key] for key in sorted(fields))
    body = header + payload
    return bytes([BINARY_SYNC]) + body + struct.pack(">H", crc16(body))


def _layout(header: bytes) -> tuple[int, dict[tuple[int, int], int]] | None:
    """``(total packet bytes, {(group, bit): payload offset from packet start})`` of a binary header, or None."""
    groups = header[0]
    offsets: dict[tuple[int, int], int] = {}
    pos = len(header) + 1
    i = 1
    for group in range(N_GROUPS):
        if not groups >> group & 1:
            continue
        mask = header[i] | header[i + 1] << 8
        i += 2
        if mask == 0 or mask & 0x8000:    # empty group, or an extension word this table does not describe
            return None
        sizes = BINARY_FIELD_BYTES[group]
        for bit in range(15):
            if mask >> bit & 1:
                if sizes[bit] == 0:
                    return None
                offsets[(group, bit)] = pos
                pos += sizes[bit]
    total = pos + 2
    return (total, offsets) if total <= MAX_BINARY_BYTES else None


class VectorNavDecoder(Decoder):
    """Incremental VectorNav decoder for ASCII and binary output, also mixed in one stream.

    Every ``0xFA`` and ``$`` may start a message, so all candidates are tracked at once (as vnproglib's
    PacketFinder does): the message accepted is the valid one (CRC or checksum passed) that ends first, since every
    candidate still waiting for bytes ends later. The bytes before it are counted as skipped; candidates that
    started inside it are dropped. The result does not depend on how the input is split into reads.

    Samples: gyro rad/s, accel m/s², mag Gauss (``mag_unit="gauss"``), all in the sensor body frame; compensated
    fields are preferred to uncompensated ones when both are sent. ``quat_wxyz`` is ``q_ned_body``: from the DCM,
    else YPR, else the quaternion field (scalar moved first). Time: TimeStartup (ns since power-on) when the packet
    has it, with gaps flagged; else the host receive time with ``FLAG_HOST_TIME``. ``DeltaTheta`` (deg on the
    wire) becomes ``delta_theta_rad`` over ``delta_t_s``.
    """

    protocol = "vectornav"
    detect_preference = 20          # CRC16 (binary) or checksum (ASCII)
    MAX_KEPT_MESSAGES = 64

    def __init__(self, sensor_id: str = "imu") -> None:
        super().__init__(sensor_id)
        self._buffer = bytearray()
        self._base = 0                       # stream offset of _buffer[0]
        self._crc_failed: set[int] = set()   # stream offsets of complete candidates whose check failed
        self._layouts: dict[bytes, tuple[int, dict[tuple[int, int], int]] | None] = {}
        self._gaps = GapDetector()
        self.messages: list[str] = []        # non-sample ASCII messages (register replies, errors), bounded
        self._dcms: list[tuple[int, tuple[float, ...]]] = []   # this read's (row in its samples, DCM)
        self._read_samples = 0
        self._last_rx: float | None = None

    def feed(self, data: bytes, rx_time_s: float | None = None) -> list[Sample]:
        self.stats.bytes_in += len(data)
        self._buffer += data
        self._last_rx = rx_time_s
        out = self._scan(rx_time_s)
        self.stats.samples += len(out)
        return out

    def flush(self) -> list[Sample]:
        """End of input: a last ASCII message whose line end is missing is still decoded if its check passes;
        binary candidates still waiting for bytes can no longer complete and are skipped."""
        buf = self._buffer
        out: list[Sample] = []
        s = buf.rfind(b"$VN")
        if s >= 0:
            line = bytes(buf[s:]).rstrip(b"\r")
            if _ascii_ok(line):
                self.stats.frames += 1
                sample = self._ascii_sample(line, self._last_rx)
                if sample is not None:
                    out.append(sample)
                del buf[s:]
        self.stats.bytes_skipped += len(buf)
        self._base += len(buf)
        buf.clear()
        self._crc_failed.clear()
        self.stats.samples += len(out)
        return out

    # -- framing ---------------------------------------------------------------------------------------------------

    def _candidate(self, s: int) -> tuple[str, int]:
        """Judge the candidate starting at buffer index ``s``: ``("valid"|"invalid"|"failed"|"waiting", end
        index)``; "failed": whole, but its CRC or checksum does not match (counted by :meth:`_scan`)."""
        buf = self._buffer
        n = len(buf)
        if self._base + s in self._crc_failed:
            return "invalid", 0
        if buf[s] == BINARY_SYNC:
            if n - s < 2:
                return "waiting", 0
            groups = buf[s + 1]
            if groups == 0 or groups & 0x80:
                return "invalid", 0
            header_len = 1 + 2 * bin(groups).count("1")
            if n - s < 1 + header_len:
                return "waiting", 0
            header = bytes(buf[s + 1:s + 1 + header_len])
            layout = self._layouts.get(header, False)
            if layout is False:
                layout = _layout(header)
                if len(self._layouts) < 256:
                    self._layouts[header] = layout
            if layout is None:
                return "invalid", 0
            end = s + layout[0]
            if end > n:
                return "waiting", 0
            if crc_hqx(memoryview(buf)[s + 1:end], 0):
                return "failed", 0
            return "valid", end
        # ASCII
        if n - s < 3:
            return ("waiting", 0) if buf.startswith(b"$VN"[: n - s], s) else ("invalid", 0)
        if buf[s + 1:s + 3] != b"VN":
            return "invalid", 0
        nl = buf.find(b"\n", s, s + MAX_ASCII_BYTES)
        if nl < 0:
            return ("waiting", 0) if n - s < MAX_ASCII_BYTES else ("invalid", 0)
        line = bytes(buf[s:nl]).rstrip(b"\r")
        if not _ascii_ok(line):
            return "failed", 0
        return "valid", nl + 1

    def _scan(self, rx_time_s: float | None) -> list[Sample]:
        buf = self._buffer
        out: list[Sample] = []
        pos = 0
        while True:
            n = len(buf)
            best_start = best_end = -1
            first_waiting = -1
            failed: list[int] = []
            s = _next_start(buf, pos, n)
            while s >= 0 and (best_end < 0 or s < best_end):
                verdict, end = self._candidate(s)
                if verdict == "valid":
                    if best_end < 0 or end < best_end:
                        best_start, best_end = s, end
                elif verdict == "waiting" and first_waiting < 0:
                    first_waiting = s
                elif verdict == "failed":
                    failed.append(s)
                s = _next_start(buf, s + 1, n)
            # A failed check is a checksum error only where its bytes are skipped: a sync byte inside the payload of
            # the frame that is taken (or of one still arriving) starts no frame, whatever its check says.
            skip_to = best_start if best_end >= 0 else (first_waiting if first_waiting >= 0 else n)
            for f in failed:
                if f < skip_to:
                    self._crc_failed.add(self._base + f)
                    self.stats.checksum_errors += 1
            if best_end < 0:
                keep = skip_to
                self.stats.bytes_skipped += keep - pos
                pos = keep
                break
            self.stats.bytes_skipped += best_start - pos
            self.stats.frames += 1
            self._read_samples = len(out)
            n_dcm = len(self._dcms)
            sample = self._decode(best_start, best_end, rx_time_s)
            if sample is not None:
                out.append(sample)
            else:
                del self._dcms[n_dcm:]
            pos = best_end
        del buf[:pos]
        self._base += pos
        if self._crc_failed:
            base = self._base
            self._crc_failed = {o for o in self._crc_failed if o >= base}
        out = _matrices_to_quats(out, self._dcms)
        self._dcms.clear()
        return out

    # -- decoding --------------------------------------------------------------------------------------------------

    def _decode(self, start: int, end: int, rx_time_s: float | None) -> Sample | None:
        buf = self._buffer
        if buf[start] == BINARY_SYNC:
            groups = buf[start + 1]
            header = bytes(buf[start + 1:start + 2 + 2 * bin(groups).count("1")])
            return self._binary_sample(bytes(buf[start:end]), self._layouts.get(header) or _layout(header),
                                       rx_time_s)
        return self._ascii_sample(bytes(buf[start:end]).rstrip(b"\r\n"), rx_time_s)

    def _binary_sample(self, packet: bytes, layout, rx_time_s: float | None) -> Sample | None:
        fields = layout[1]

        def get(key, fmt):
            off = fields.get(key)
            return None if off is None else fmt.unpack_from(packet, off)

        gyro = get(COMMON_ANGULAR_RATE, _F3) or get(IMU_ANGULAR_RATE, _F3)
        accel = get(COMMON_ACCEL, _F3) or get(IMU_ACCEL, _F3)
        imu = get(COMMON_IMU, _F6)
        if imu is not None:
            accel = accel or imu[:3]
            gyro = gyro or imu[3:]
        gyro = gyro or get(IMU_UNCOMP_GYRO, _F3)
        accel = accel or get(IMU_UNCOMP_ACCEL, _F3)
        mag_pres = get(COMMON_MAG_PRES, _F3)
        mag = mag_pres or get(IMU_MAG, _F3) or get(IMU_UNCOMP_MAG, _F3)
        q_wxyz = None
        dcm = get(ATT_DCM, _F9)
        if dcm is not None:
            self._dcms.append((self._read_samples, dcm))    # converted with the read's others (_scan)
        else:
            ypr = get(ATT_YPR, _F3) or get(COMMON_YPR, _F3)
            if ypr is not None:
                q_wxyz = quat_from_ypr_deg(*ypr)
            else:
                xyzw = get(ATT_QUATERNION, _F4) or get(COMMON_QUATERNION, _F4)
                if xyzw is not None:
                    q_wxyz = _unit((xyzw[3], xyzw[0], xyzw[1], xyzw[2]))
        delta_theta = delta_t = None
        dtheta = get(COMMON_DELTA_THETA, _F4) or get(IMU_DELTA_THETA, _F4)
        if dtheta is not None:
            delta_t = float(dtheta[0])
            delta_theta = tuple(math.radians(v) for v in dtheta[1:])
        if gyro is None and accel is None and mag is None and q_wxyz is None and dcm is None:
            return None
        ns = get(COMMON_TIME_STARTUP, _U64) or get(TIME_STARTUP, _U64)
        if ns is not None:
            t_s = ns[0] / NS_PER_S
            flags = self._gap_flag(self._gaps, t_s)
        else:
            t_s, flags = host_time(rx_time_s)
        return Sample(
            sensor_id=self.sensor_id, t_s=t_s,
            gyro_rad_s=_floats(gyro), accel_m_s2=_floats(accel),
            mag=_floats(mag), mag_unit="gauss" if mag is not None else "",
            quat_wxyz=q_wxyz, delta_theta_rad=delta_theta, delta_t_s=delta_t, flags=flags,
        )

    def _ascii_sample(self, line: bytes, rx_time_s: float | None) -> Sample | None:
        text = line.decode("ascii", "replace")
        body = text[1:text.rindex("*")]
        parts = body.split(",")
        kind = parts[0]
        expected = ASCII_SAMPLE_FIELDS.get(kind)
        if expected is None or len(parts) != expected + 1:
            if len(self.messages) < self.MAX_KEPT_MESSAGES:
                self.messages.append(text)
            return None
        try:
            v = [float(p) for p in parts[1:]]
        except ValueError:
            return None
        t_s = float("nan") if rx_time_s is None else rx_time_s
        if kind == "VNYMR":
            q_wxyz, mag, accel, gyro = quat_from_ypr_deg(v[0], v[1], v[2]), v[3:6], v[6:9], v[9:12]
        elif kind == "VNQMR":
            q_wxyz, mag, accel, gyro = _unit((v[3], v[0], v[1], v[2])), v[4:7], v[7:10], v[10:13]
        else:
            q_wxyz, mag, accel, gyro = None, v[0:3], v[3:6], v[6:9]
        return Sample(sensor_id=self.sensor_id, t_s=t_s, gyro_rad_s=tuple(gyro), accel_m_s2=tuple(accel),
                      mag=tuple(mag), mag_unit="gauss", quat_wxyz=q_wxyz, flags=FLAG_HOST_TIME)


def _next_start(buf: bytearray, pos: int, n: int) -> int:
    """Index of the next ``0xFA`` or ``$`` at or after ``pos``, or -1."""
    a = buf.find(BINARY_SYNC, pos)
    b = buf.find(ASCII_START, pos)
    if a < 0:
        return b
    if b < 0:
        return a
    return a if a < b else b


def _ascii_ok(line: bytes) -> bool:
    """Check an ASCII message (``$`` … ``*CC``, line end stripped) by its XOR checksum or CRC16."""
    star = line.rfind(b"*")
    if star < 0:
        return False
    check = line[star + 1:]
    body = line[1:star]
    if check == b"XX":
        return True
    try:
        value = int(check, 16)
    except ValueError:
        return False
    if len(check) == 2:
        return checksum8(body) == value
    if len(check) == 4:
        return crc16(body) == value
    return False


def _floats(v):
    return None if v is None else (float(v[0]), float(v[1]), float(v[2]))


def _unit(q: tuple[float, float, float, float]) -> tuple[float, float, float, float] | None:
    norm = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if not norm > 0.5:
        return None
    return (q[0] / norm, q[1] / norm, q[2] / norm, q[3] / norm)


def _matrices_to_quats(samples: list[Sample], pending: list[tuple[int, tuple[float, ...]]]) -> list[Sample]:
    """``samples`` with ``samples[i]`` given the orientation ``q_ned_body`` of its DCM (row by row), for every
    ``(i, dcm)`` of ``pending``: one vectorised conversion for the whole read (``w ≥ 0``). A DCM that is not a
    rotation (not finite, determinant not near 1: a sensor not yet aligned sends zeros) gives no orientation, and a
    sample that then carries nothing is left out."""
    if not pending:
        return samples
    rows, dcm = zip(*pending)
    m = np.array(dcm, dtype=np.float64).reshape(-1, 3, 3)
    ok = np.isfinite(m).all(axis=(1, 2))
    ok[ok] = np.abs(np.linalg.det(m[ok]) - 1.0) < 0.5
    q = np.full((len(m), 4), np.nan)
    if ok.any():
        q[ok] = quat.from_matrix(m[ok])
    empty = set()
    for i, good, qi in zip(rows, ok.tolist(), q.tolist()):
        s = samples[i]
        if good:
            _set(s, "quat_wxyz", tuple(qi))     # in place: the read's samples have not left the decoder yet
        elif s.gyro_rad_s is None and s.accel_m_s2 is None and s.mag is None:
            empty.add(i)
    return [s for i, s in enumerate(samples) if i not in empty] if empty else samples
