"""Shared by the decoder tests: feeding helpers and wire streams built from real data with the drivers' encoders."""
from __future__ import annotations

import math
import struct

import numpy as np

from conftest import DATA
from imurig.drivers import vectornav, witmotion, ximu3
from imurig.drivers.decoder import Decoder

FUSION_CSV = DATA / "ximu3" / "fusion_sensor_data.csv"
VN_PACKETS = DATA / "vectornav" / "vn100_binary_packets_F00294.bin"
VN_PACKET_BYTES = 124


def decode_chunks(decoder: Decoder, data: bytes, cuts=(), rx_time_s: float = 0.0):
    """Feed ``data`` split at the sorted positions ``cuts``, then flush; all samples in order."""
    samples = []
    edges = [0, *sorted(c for c in cuts if 0 < c < len(data)), len(data)]
    for a, b in zip(edges[:-1], edges[1:]):
        samples += decoder.feed(data[a:b], rx_time_s)
    samples += decoder.flush()
    return samples


def fusion_rows(n: int | None = None) -> np.ndarray:
    """Rows of the x-io Fusion example: time s, gyro °/s (3), accel g (3), mag µT (3)."""
    rows = np.loadtxt(FUSION_CSV, delimiter=",", skiprows=1, max_rows=n)
    return rows


def _raw16(value: float, full_scale: float) -> int:
    return int(max(-32768, min(32767, round(value / full_scale * 32768.0))))


def witmotion_cycle(gyro_dps, accel_g, angle_deg=(0.0, 0.0, 0.0), mag_raw=(0, 0, 0), quat=None, time=None) -> bytes:
    """The frames of one WitMotion output cycle, in the device's order (0x50 … 0x54, 0x59)."""
    out = b""
    if time is not None:
        out += witmotion.encode_time(*time)
    out += witmotion.encode_words(witmotion.TYPE_ACCEL, (*(_raw16(a, 16.0) for a in accel_g), 2500))
    out += witmotion.encode_words(witmotion.TYPE_GYRO, (*(_raw16(g, 2000.0) for g in gyro_dps), 0))
    out += witmotion.encode_words(witmotion.TYPE_ANGLE, (*(_raw16(a, 180.0) for a in angle_deg), 0))
    out += witmotion.encode_words(witmotion.TYPE_MAG, (*mag_raw, 2500))
    if quat is not None:
        out += witmotion.encode_words(witmotion.TYPE_QUATERNION, tuple(_raw16(q, 1.0) for q in quat))
    return out


def witmotion_stream(n: int = 60) -> bytes:
    rows = fusion_rows(n)
    return b"".join(witmotion_cycle(r[1:4], r[4:7], mag_raw=tuple(int(m * 10) for m in r[7:10])) for r in rows)


def witmotion_ble_stream(n: int = 60) -> bytes:
    rows = fusion_rows(n)
    return b"".join(witmotion.encode_ble_frame(tuple(_raw16(a, 16.0) for a in r[4:7]),
                                               tuple(_raw16(g, 2000.0) for g in r[1:4]), (100, -200, 3000))
                    for r in rows)


def ximu3_stream(n: int = 60, binary: bool = True) -> bytes:
    rows = fusion_rows(n)
    enc = ximu3.encode_inertial_binary if binary else ximu3.encode_inertial_ascii
    return b"".join(enc(int(round(r[0] * 1e6)), tuple(r[1:4]), tuple(r[4:7])) for r in rows)


def csv_stream(n: int = 60) -> bytes:
    """Arduino-style lines ``t,gx,gy,gz,ax,ay,az`` (s, °/s, g) from the Fusion rows."""
    rows = fusion_rows(n)
    return b"".join((",".join(f"{v:.6g}" for v in r[:7]) + "\r\n").encode() for r in rows)


def vectornav_stream(n: int = 40) -> bytes:
    """Real VN-100 packets and ASCII $VNYMR/$VNQMR lines made from the Fusion rows, interleaved."""
    packets = VN_PACKETS.read_bytes()
    rows = fusion_rows(n)
    out = b""
    for i, r in enumerate(rows):
        if i % 2 == 0 and (i // 2 + 1) * VN_PACKET_BYTES <= len(packets):
            out += packets[(i // 2) * VN_PACKET_BYTES:(i // 2 + 1) * VN_PACKET_BYTES]
        gyro = [math.radians(g) for g in r[1:4]]
        accel = [a * 9.80665 for a in r[4:7]]
        mag = [m / 100.0 for m in r[7:10]]
        values = [10.0 * i % 360 - 180, 1.5, -2.5, *mag, *accel, *gyro]
        out += vectornav.ascii_message("VNYMR," + ",".join(f"{v:+.6f}" for v in values), crc=bool(i % 3 == 0))
    return out


def vn_binary_packet(time_startup_ns: int | None, gyro=(0.01, -0.02, 0.03), accel=(0.0, 0.0, -9.81)) -> bytes:
    """A binary packet with Common TimeStartup (optional), AngularRate and Accel."""
    fields = {vectornav.COMMON_ANGULAR_RATE: struct.pack("<3f", *gyro),
              vectornav.COMMON_ACCEL: struct.pack("<3f", *accel)}
    if time_startup_ns is not None:
        fields[vectornav.COMMON_TIME_STARTUP] = struct.pack("<Q", time_startup_ns)
    return vectornav.encode_binary(fields)
