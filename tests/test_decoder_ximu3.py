"""x-IMU3: the x-io Fusion example data encoded to both wire forms and decoded back."""
from __future__ import annotations

import math
import struct

import numpy as np
import pytest

from _decoders_helpers import decode_chunks, fusion_rows
from imurig.drivers import ximu3
from imurig.drivers.sample import FLAG_GAP_BEFORE, FLAG_HOST_TIME

G = 9.80665


@pytest.fixture(scope="module")
def rows() -> np.ndarray:
    return fusion_rows()


def _encode(rows: np.ndarray, binary: bool) -> bytes:
    enc = ximu3.encode_inertial_binary if binary else ximu3.encode_inertial_ascii
    return b"".join(enc(int(round(r[0] * 1e6)), tuple(r[1:4]), tuple(r[4:7])) for r in rows)


@pytest.mark.parametrize("binary", [True, False], ids=["binary", "ascii"])
def test_fusion_data_round_trips_to_float32_precision(rows, binary):
    stream = _encode(rows, binary)
    dec = ximu3.Ximu3Decoder()
    samples = decode_chunks(dec, stream, cuts=range(0, len(stream), 4093))
    assert len(samples) == len(rows) == 13514
    assert dec.stats.frames == len(rows) and dec.stats.bytes_skipped == 0 and dec.stats.checksum_errors == 0
    t = np.array([s.t_s for s in samples])
    gyro = np.degrees(np.array([s.gyro_rad_s for s in samples]))
    accel = np.array([s.accel_m_s2 for s in samples]) / G
    np.testing.assert_allclose(t, np.round(rows[:, 0] * 1e6) / 1e6, atol=1e-12)
    np.testing.assert_allclose(gyro, rows[:, 1:4].astype(np.float32), rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(accel, rows[:, 4:7].astype(np.float32), rtol=1e-6, atol=1e-7)
    assert not any(s.flags & FLAG_HOST_TIME for s in samples)
    # the recording's own gaps (two samples missing, 30 ms steps) are the flagged ones
    dt = np.diff(rows[:, 0])
    expected = set(np.flatnonzero(dt > 1.5 * np.median(dt)) + 1)
    assert len(expected) == 10
    assert {i for i, s in enumerate(samples) if s.flags & FLAG_GAP_BEFORE} == expected
    assert dec.stats.gaps == 10


def test_byte_stuffing_of_0x0a_and_0xdb():
    # floats whose bytes hold 0x0A and 0xDB, and a timestamp too
    values = struct.unpack("<6f", bytes.fromhex("0a0a0a3f" "dbdbdb3f" "0adb0a3f" "db00003f" "dbdd0a3f" "dc0adb3f"))
    ts = 0x0A0ADB0A
    msg = ximu3.encode_inertial_binary(ts, values[:3], values[3:])
    assert msg.count(b"\n") == 1 and msg.endswith(b"\n")
    assert ximu3.unstuff(msg[:-1]) == bytes([0xC9]) + struct.pack("<Q6f", ts, *values)
    (s,) = decode_chunks(ximu3.Ximu3Decoder(), msg)
    assert s.t_s == ts / 1e6
    np.testing.assert_allclose(np.degrees(s.gyro_rad_s), values[:3], rtol=1e-12)
    np.testing.assert_allclose(np.array(s.accel_m_s2) / G, values[3:], rtol=1e-12)


def test_exact_length_other_messages_and_json_replies():
    good = ximu3.encode_inertial_binary(1000, (1.0, 2.0, 3.0), (0.0, 0.0, 1.0))
    truncated = good[:20] + b"\n"
    mag = bytes([ord("M") + 0x80]) + struct.pack("<Q3f", 1500, 0.1, 0.2, 0.3) + b"\n"
    json = b'{"ping":null}\r\n'
    ascii_temp = b"T,2000,25.5\r\n"
    bad_ascii = b"I,3000,1.0,2.0,3.0,0.0,0.0\r\n"            # one value short
    notes = b"N,4000,Battery low, 10%\r\n" + bytes([ord("F") + 0x80]) + struct.pack("<Q", 5000) + b"SD error\n"
    dec = ximu3.Ximu3Decoder()
    samples = decode_chunks(dec, truncated + mag + json + ascii_temp + bad_ascii + notes + good)
    assert len(samples) == 1 and samples[0].gyro_rad_s == pytest.approx(tuple(math.radians(v) for v in (1, 2, 3)))
    assert dec.stats.frames == 6                           # M, JSON, T, N, F and the inertial message
    assert dec.stats.bytes_skipped == len(truncated) + len(bad_ascii)


def test_garbage_before_a_message_is_cut_off_at_the_start_of_the_message():
    good = ximu3.encode_inertial_binary(1000, (1.0, 2.0, 3.0), (0.0, 0.0, 1.0))
    line = ximu3.encode_inertial_ascii(2000, (4.0, 5.0, 6.0), (0.0, 1.0, 0.0))
    dec = ximu3.Ximu3Decoder()
    samples = decode_chunks(dec, b"\x01\x02\xc9\x03" + good + b"#noise I, xx" + line)
    assert [s.t_s for s in samples] == [0.001, 0.002]
    assert dec.stats.bytes_skipped == 4 + 12


def test_a_last_message_without_its_terminator_is_kept():
    msg = ximu3.encode_inertial_ascii(7000, (1.0, 2.0, 3.0), (0.0, 0.0, 1.0))
    dec = ximu3.Ximu3Decoder()
    samples = decode_chunks(dec, msg + msg[:-2], rx_time_s=0.0)
    assert [s.t_s for s in samples] == [0.007, 0.007]
    dec = ximu3.Ximu3Decoder()
    assert len(decode_chunks(dec, msg + msg[:12])) == 1 and dec.stats.bytes_skipped == 12   # cut short
