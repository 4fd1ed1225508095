"""VectorNav: 99 real VN-100 binary packets, the vendor library's ASCII and binary examples, and encoded packets."""
from __future__ import annotations

import functools
import operator
import struct

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scipy.spatial.transform import Rotation

from _decoders_helpers import VN_PACKET_BYTES, VN_PACKETS, decode_chunks, vn_binary_packet
from conftest import DATA
from imurig.drivers import vectornav as vn
from imurig.drivers.sample import FLAG_GAP_BEFORE, FLAG_HOST_TIME

VN = DATA / "vectornav"


def raw_fields(packet: bytes) -> dict[str, np.ndarray]:
    """Fields of a ``FA 14 3E 00 3A 00`` packet read straight from the bytes (IMU then Attitude group, bit order)."""
    f = np.array(struct.unpack("<29f", packet[6:122]), dtype=np.float64)
    return {"mag": f[0:3], "accel": f[3:6], "gyro": f[6:9], "temp": f[9:10], "pres": f[10:11], "ypr": f[11:14],
            "dcm": f[14:23].reshape(3, 3), "mag_ned": f[23:26], "accel_ned": f[26:29]}


def logger_stream() -> tuple[bytes, list[bytes]]:
    """The real packets as the SD logger wrote them: end-of-line markers, NMEA sentences and notes in between."""
    data = VN_PACKETS.read_bytes()
    packets = [data[i:i + VN_PACKET_BYTES] for i in range(0, len(data), VN_PACKET_BYTES)]
    out = b""
    for i, p in enumerate(packets):
        out += p + b"\x0a\x0d"
        if i % 10 == 0:
            out += b"$GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,*47\r\n"
        if i % 25 == 0:
            out += b"# marker: new file, battery 3.91 V\r\n" + bytes([0xFA, 0x14, 0x3E])   # and a cut header
    return out, packets


@given(st.binary(max_size=300))
@settings(max_examples=60, deadline=None, derandomize=True)
def test_xor_checksum_equals_the_bytewise_xor(data):
    assert vn.checksum8(data) == functools.reduce(operator.xor, data, 0)


def test_size_table_gives_the_real_packet_length():
    layout = vn._layout(bytes.fromhex("143e003a00"))
    assert layout is not None and layout[0] == VN_PACKET_BYTES
    assert vn.crc16(b"123456789") == 0x31C3            # CRC-16/XMODEM check value
    assert vn.crc16(VN_PACKETS.read_bytes()[1:VN_PACKET_BYTES]) == 0   # CRC over packet and CRC gives 0


def test_all_99_real_packets_are_found_between_logger_traffic():
    stream, packets = logger_stream()
    dec = vn.VectorNavDecoder()
    samples = decode_chunks(dec, stream, cuts=range(17, len(stream), 61))
    assert len(packets) == 99 and len(samples) == 99
    assert dec.stats.frames == 99 and dec.stats.checksum_errors == 0
    assert dec.stats.bytes_skipped == len(stream) - 99 * VN_PACKET_BYTES
    for s, p in zip(samples, packets):
        f = raw_fields(p)
        assert s.flags & FLAG_HOST_TIME and s.mag_unit == "gauss"
        np.testing.assert_allclose(s.gyro_rad_s, f["gyro"])
        np.testing.assert_allclose(s.accel_m_s2, f["accel"])
        np.testing.assert_allclose(s.mag, f["mag"])


def test_real_packets_are_physically_consistent():
    data = VN_PACKETS.read_bytes()
    samples = decode_chunks(vn.VectorNavDecoder(), data)
    for s, i in zip(samples, range(0, len(data), VN_PACKET_BYTES)):
        f = raw_fields(data[i:i + VN_PACKET_BYTES])
        dcm = f["dcm"]
        np.testing.assert_allclose(dcm @ dcm.T, np.eye(3), atol=1e-5)              # orthonormal
        assert np.linalg.det(dcm) == pytest.approx(1.0, abs=1e-5)
        r_ypr = Rotation.from_euler("ZYX", f["ypr"], degrees=True).as_matrix()
        np.testing.assert_allclose(dcm, r_ypr, atol=1e-5)                         # DCM (rows) = R_ned_body of YPR
        np.testing.assert_allclose(dcm @ f["accel"], f["accel_ned"], atol=2e-3)   # body accel rotated into NED
        assert np.linalg.norm(f["accel"]) == pytest.approx(9.8, abs=0.15)        # at rest: gravity only
        assert np.linalg.norm(s.gyro_rad_s) < 0.02                               # at rest: no rotation
        assert 0.2 < np.linalg.norm(s.mag) < 0.7                                 # Earth's field, Gauss
        assert 90 < f["pres"][0] < 110 and -40 < f["temp"][0] < 60               # kPa, °C
        q = Rotation.from_quat(s.quat_wxyz, scalar_first=True)
        np.testing.assert_allclose(q.as_matrix(), r_ypr, atol=1e-5)               # the sample's q_ned_body


def test_vendor_ascii_example():
    text = (VN / "vnproglib_example_ascii.txt").read_bytes()
    dec = vn.VectorNavDecoder()
    samples = decode_chunks(dec, text, rx_time_s=2.5)
    assert len(samples) == 1 and dec.stats.frames == 6 and dec.stats.checksum_errors == 0
    s = samples[0]
    # $VNYMR,+100.949,-007.330,+000.715,-00.0049,-00.2449,+00.5397,-01.258,-00.100,-09.701,
    #        -00.000018,+00.001122,-00.000551*69
    assert s.t_s == 2.5 and s.flags & FLAG_HOST_TIME
    assert s.mag == pytest.approx((-0.0049, -0.2449, 0.5397)) and s.mag_unit == "gauss"
    assert s.accel_m_s2 == pytest.approx((-1.258, -0.100, -9.701))
    assert s.gyro_rad_s == pytest.approx((-0.000018, 0.001122, -0.000551))
    expected = Rotation.from_euler("ZYX", [100.949, -7.330, 0.715], degrees=True).as_quat(scalar_first=True)
    np.testing.assert_allclose(s.quat_wxyz, expected, atol=1e-12)
    assert dec.messages[0] == "$VNRRG,01,VN-200T-CR*31" and dec.messages[-1] == "$VNERR,12*72"


def test_vendor_binary_example_time_startup_and_ypr():
    dec = vn.VectorNavDecoder()
    (s,) = decode_chunks(dec, (VN / "vnproglib_example_binary_timestartup_ypr.bin").read_bytes())
    assert s.t_s == pytest.approx(43.000006, abs=1e-9) and not s.flags & FLAG_HOST_TIME
    yaw, pitch, roll = Rotation.from_quat(s.quat_wxyz, scalar_first=True).as_euler("ZYX", degrees=True)
    assert (yaw, pitch, roll) == pytest.approx((43.01, -11.46, -69.61), abs=0.01)


def test_vnqmr_quaternion_is_scalar_last_on_the_wire():
    q = Rotation.from_euler("ZYX", [40, -20, 10], degrees=True)
    w, x, y, z = q.as_quat(scalar_first=True)          # written to the wire scalar last, as VectorNav sends it
    line = vn.ascii_message(f"VNQMR,{x:+.6f},{y:+.6f},{z:+.6f},{w:+.6f},+0.2,+0.0,+0.4,+0.1,-0.2,-9.8,+0.01,+0.02,"
                            "+0.03")
    (s,) = decode_chunks(vn.VectorNavDecoder(), line)
    np.testing.assert_allclose(s.quat_wxyz, q.as_quat(scalar_first=True), atol=1e-6)
    assert s.gyro_rad_s == pytest.approx((0.01, 0.02, 0.03)) and s.accel_m_s2 == pytest.approx((0.1, -0.2, -9.8))


def test_vnimu_and_crc16_ascii_and_bad_checks():
    body = "VNIMU,+0.1,-0.2,+0.3,+0.04,-0.05,-9.81,+0.001,-0.002,+0.003,+25.1,+101.3"
    good_crc = vn.ascii_message(body, crc=True)
    assert good_crc.endswith(f"*{vn.crc16(body.encode()):04X}\r\n".encode())
    bad = bytearray(vn.ascii_message(body))
    bad[10] ^= 0x01
    dec = vn.VectorNavDecoder()
    samples = decode_chunks(dec, bytes(bad) + good_crc)
    assert len(samples) == 1 and dec.stats.checksum_errors == 1
    s = samples[0]
    assert s.mag == pytest.approx((0.1, -0.2, 0.3)) and s.gyro_rad_s == pytest.approx((0.001, -0.002, 0.003))
    assert s.quat_wxyz is None


def test_every_field_of_the_size_table_frames_correctly():
    assert len(vn.BINARY_FIELD_BYTES) == 7 and vn.BINARY_FIELD_BYTES[vn.GROUP_GPS2] == vn.BINARY_FIELD_BYTES[3]
    rng = np.random.default_rng(7)
    for group, sizes in enumerate(vn.BINARY_FIELD_BYTES):
        fields = {(group, bit): rng.bytes(size) for bit, size in enumerate(sizes) if size}
        packet = vn.encode_binary(fields)
        assert len(packet) == 1 + 1 + 2 + sum(sizes) + 2 <= vn.MAX_BINARY_BYTES
        dec = vn.VectorNavDecoder()
        decode_chunks(dec, b"\x00" + packet + packet, cuts=range(5, 500, 50))
        assert dec.stats.frames == 2 and dec.stats.bytes_skipped == 1, group


def test_time_startup_is_device_time_and_gaps_are_flagged():
    times_ns = [1_000_000_000 + 10_000_000 * k for k in (0, 1, 2, 3, 5, 6)]   # sample 4 missing
    samples = decode_chunks(vn.VectorNavDecoder(), b"".join(vn_binary_packet(t) for t in times_ns))
    assert [s.t_s for s in samples] == pytest.approx([t / 1e9 for t in times_ns])
    assert [bool(s.flags & FLAG_GAP_BEFORE) for s in samples] == [False] * 4 + [True, False]
    assert not any(s.flags & FLAG_HOST_TIME for s in samples)
    assert samples[0].gyro_rad_s == pytest.approx((0.01, -0.02, 0.03))


def test_a_false_long_header_does_not_hold_back_a_real_packet():
    # 0xFA, all six groups, every field set: a candidate far longer than what follows
    false_header = bytes([0xFA, 0x3F]) + b"\xff\x7f" * 6
    real = vn_binary_packet(2_000_000_000)
    dec = vn.VectorNavDecoder()
    got = dec.feed(false_header[:2] + b"\xff\x07" + real, 0.0)   # Common mask 0x07ff: a 180-byte candidate
    assert len(got) == 1 and got[0].t_s == pytest.approx(2.0)    # emitted at once, not after 180 bytes
    assert dec.stats.bytes_skipped == 4
    assert vn._layout(false_header[1:]) is None                   # bit 15 unset but sizes beyond the 600-byte cap


def test_a_last_ascii_line_without_its_line_end_is_kept():
    line = (VN / "vnproglib_example_ascii.txt").read_bytes().split(b"\r\n")[0]
    assert not line.endswith(b"\n")
    dec = vn.VectorNavDecoder()
    assert dec.feed(b"\xfa\x01" + line, 3.0) == []
    (s,) = dec.flush()
    assert s.t_s == 3.0 and dec.stats.frames == 1 and dec.stats.bytes_skipped == 2


def test_a_sync_byte_inside_a_packet_is_no_checksum_error_at_any_read_boundary():
    """Packets of real motion (TimeStartup, quaternion, rates, accel, mag/pressure, DeltaTheta) hold 0xFA bytes in
    their payload that parse as a header; cut into two reads anywhere, the decoder used to CRC-check such a start
    while its packet was still arriving and count a checksum error (on 24437 of 24479 cut points). Skipped bytes
    are what counts, so whole packets give none, wherever the read boundary falls."""
    from imurig.drivers.vectornav import VectorNavDecoder
    from test_recording_live import _vectornav_stream

    data = _vectornav_stream(240)
    for k in range(1, len(data), 97):
        dec = VectorNavDecoder()
        n = len(dec.feed(data[:k])) + len(dec.feed(data[k:])) + len(dec.flush())
        assert (n, dec.stats.checksum_errors, dec.stats.bytes_skipped) == (240, 0, 0), k
    # a packet really damaged is still one checksum error, and the packets after it still come
    bad = bytearray(data)
    bad[102 * 5 + 40] ^= 0x55
    dec = VectorNavDecoder()
    got = dec.feed(bytes(bad[:3000])) + dec.feed(bytes(bad[3000:])) + dec.flush()
    assert dec.stats.checksum_errors == 1 and len(got) == 239
