"""x-IMU3 against x-io's own parser (the ``ximu3`` package, its file connection): the same bytes decoded by imurig
and by x-io give the same inertial messages, every field equal, in binary and in ASCII, with the other message
kinds a device interleaves. A misreading of the spec shared by imurig's encoder and decoder would fail here."""
from __future__ import annotations

import math
import struct
import threading
import time

import numpy as np
import pytest

ximu3_official = pytest.importorskip("ximu3", reason="x-io's ximu3 package (the test extra) is the reference")

from _decoders_helpers import decode_chunks, fusion_rows  # noqa: E402
from imurig.drivers import ximu3  # noqa: E402

G = ximu3.STANDARD_GRAVITY_M_S2
K = ximu3.RAD_PER_DEG


def _official(path, expected: int, timeout_s: float = 30.0):
    """x-io's parser over a file: its inertial messages ``(timestamp µs, gyro °/s (3), accel g (3))`` and the
    receive errors it reported, once ``expected`` messages came and no more follow."""
    got, errors = [], []
    done = threading.Event()

    def inertial(m):
        got.append((m.timestamp, m.gyroscope_x, m.gyroscope_y, m.gyroscope_z, m.accelerometer_x, m.accelerometer_y,
                    m.accelerometer_z))
        if len(got) >= expected:
            done.set()

    connection = ximu3_official.Connection(ximu3_official.FileConnectionConfig(str(path)))
    connection.add_inertial_callback(inertial)
    connection.add_receive_error_callback(errors.append)
    connection.open()
    try:
        done.wait(timeout_s)
        time.sleep(0.3)                  # nothing more may come
    finally:
        connection.close()
    return got, errors


def _others(k: int, binary: bool) -> bytes:
    """The other messages a device sends between inertial ones: magnetometer, quaternion, temperature, a
    notification, and a JSON command reply."""
    ts = 1_000_000 + 10_000 * k
    if binary:
        return (ximu3.stuff(bytes([ord("M") + 0x80]) + struct.pack("<Q3f", ts, 0.3, -0.1, 0.5)) + b"\n"
                + ximu3.stuff(bytes([ord("Q") + 0x80]) + struct.pack("<Q4f", ts, 1.0, 0.0, 0.0, 0.0)) + b"\n"
                + ximu3.stuff(bytes([ord("T") + 0x80]) + struct.pack("<Qf", ts, 24.5)) + b"\n")
    return (f"M,{ts},0.3000,-0.1000,0.5000\r\nQ,{ts},1.0000,0.0000,0.0000,0.0000\r\nT,{ts},24.500\r\n"
            f"N,{ts},Battery low\r\n").encode() + b'{"ping":null}\r\n'


def _stream(rows: np.ndarray, binary: bool) -> bytes:
    """The Fusion example data as a device sends it: binary messages from imurig's encoder, or ASCII lines with
    four decimals, as the x-IMU3 manual shows them (``I,1431034,0.6714,-0.4578,...``); other messages every 50
    rows."""
    out = bytearray()
    for k, r in enumerate(rows):
        ts = int(round(r[0] * 1e6))
        if binary:
            out += ximu3.encode_inertial_binary(ts, tuple(r[1:4]), tuple(r[4:7]))
        else:
            out += (f"I,{ts}," + ",".join(f"{v:.4f}" for v in r[1:7]) + "\r\n").encode()
        if k % 50 == 49:
            out += _others(k, binary)
    return bytes(out)


@pytest.fixture(scope="module")
def rows() -> np.ndarray:
    return fusion_rows()


@pytest.mark.parametrize("binary", [True, False], ids=["binary", "ascii"])
def test_imurig_and_x_ios_parser_read_the_same_messages(rows, tmp_path, binary):
    """13,514 inertial messages (x-io's Fusion example data) with 1,080 other messages between them: both parsers
    find every inertial message, in order, with the same timestamp and the same six values. Binary: exactly (both
    read the same float32). ASCII: x-io's parser keeps float32, imurig the text's float64, so imurig's values
    rounded to float32 are x-io's exactly."""
    data = _stream(rows, binary)
    path = tmp_path / ("capture.bin" if binary else "capture.txt")
    path.write_bytes(data)
    ours = decode_chunks(ximu3.Ximu3Decoder(), data, cuts=range(0, len(data), 4093))
    theirs, errors = _official(path, len(rows))
    assert errors == [] and len(ours) == len(theirs) == len(rows)
    theirs = np.array(theirs, dtype=np.float64)
    np.testing.assert_array_equal([round(s.t_s * 1e6) for s in ours], theirs[:, 0].astype(np.int64))
    gyro_dps = np.array([s.gyro_rad_s for s in ours]) / K
    accel_g = np.array([s.accel_m_s2 for s in ours]) / G
    if binary:
        np.testing.assert_array_equal(np.array([s.gyro_rad_s for s in ours]), theirs[:, 1:4] * K)
        np.testing.assert_array_equal(np.array([s.accel_m_s2 for s in ours]), theirs[:, 4:7] * G)
    else:
        np.testing.assert_array_equal(gyro_dps.astype(np.float32), theirs[:, 1:4].astype(np.float32))
        np.testing.assert_array_equal(accel_g.astype(np.float32), theirs[:, 4:7].astype(np.float32))
        text = np.array([[float(f"{v:.4f}") for v in r[1:4]] for r in rows])        # what the lines say
        np.testing.assert_allclose(gyro_dps, text, rtol=1e-14, atol=1e-15)
    assert math.isclose(theirs[1, 0] - theirs[0, 0], 10079, abs_tol=1)


def test_noise_and_a_damaged_message(rows, tmp_path):
    """Noise between messages and one message cut short. Neither parser keeps the damaged message. x-io's drops
    each message that noise runs into (with no start marker, noise and message make one bad segment); imurig finds
    the message at the end of the segment and keeps it. Every message x-io keeps, imurig keeps the same."""
    good = [ximu3.encode_inertial_binary(int(round(r[0] * 1e6)), tuple(r[1:4]), tuple(r[4:7])) for r in rows[:400]]
    good[100] = good[100][:17] + b"\n"                          # cut short: its length is wrong
    noisy = set(range(0, 400, 97))                               # noise after these: the next one is hit
    data = b"".join(g + (b"\x00\x13\x37" if k in noisy else b"") for k, g in enumerate(good))
    path = tmp_path / "noisy.bin"
    path.write_bytes(data)
    dec = ximu3.Ximu3Decoder()
    ours = decode_chunks(dec, data, cuts=range(0, len(data), 1000))
    theirs, errors = _official(path, 399 - len(noisy), timeout_s=10.0)
    stamps = [int(round(r[0] * 1e6)) for r in rows[:400]]
    assert [round(s.t_s * 1e6) for s in ours] == [t for k, t in enumerate(stamps) if k != 100]
    assert [t[0] for t in theirs] == [t for k, t in enumerate(stamps) if k != 100 and k - 1 not in noisy]
    assert len(errors) == 1 + len(noisy) and dec.stats.bytes_skipped == 18 + 3 * len(noisy)
    by_stamp = {round(s.t_s * 1e6): s for s in ours}
    np.testing.assert_array_equal(np.array([by_stamp[t[0]].gyro_rad_s for t in theirs]),
                                  np.array([t[1:4] for t in theirs]) * K)
