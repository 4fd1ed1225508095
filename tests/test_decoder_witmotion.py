"""WitMotion: the 11-byte standard protocol (frames encoded from the spec) and the real WT901BLECL BLE frames."""
from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from _decoders_helpers import decode_chunks, fusion_rows, witmotion_cycle
from conftest import DATA
from imurig.drivers import witmotion as wm
from imurig.drivers.sample import FLAG_GAP_BEFORE, FLAG_HOST_TIME

G = 9.80665
BLE_FRAMES = DATA / "witmotion" / "wt901blecl50_ble_0x61_frames.bin"


def test_frame_checksum_is_the_byte_sum():
    frame = wm.encode_words(wm.TYPE_GYRO, (1, -1, 300, 0))
    assert len(frame) == 11 and frame[:2] == b"\x55\x52"
    assert frame[10] == sum(frame[:10]) & 0xFF
    assert frame[2:10] == struct.pack("<4h", 1, -1, 300, 0)


def test_scales_follow_the_datasheet():
    # full-scale raw values: 16 g, 2000 °/s, 180°
    cycle = (wm.encode_words(wm.TYPE_ACCEL, (32767, -32768, 16384, 0))
             + wm.encode_words(wm.TYPE_GYRO, (32767, -32768, 16384, 0))
             + wm.encode_words(wm.TYPE_ANGLE, (0, 0, 16384, 0)))
    (s,) = decode_chunks(wm.WitmotionDecoder(), cycle)
    np.testing.assert_allclose(s.accel_m_s2, np.array([32767 / 32768, -1.0, 0.5]) * 16 * G)
    np.testing.assert_allclose(s.gyro_rad_s, np.radians([2000 * 32767 / 32768, -2000, 1000]))
    # yaw 90°: the quaternion of a pure 90° turn about z
    np.testing.assert_allclose(s.quat_wxyz, [math.cos(math.pi / 4), 0, 0, math.sin(math.pi / 4)], atol=1e-12)


def test_cycles_group_accel_gyro_angle_mag_quat_of_one_output_period():
    rows = fusion_rows(20)
    quat = Rotation.from_euler("ZYX", [30, 10, -5], degrees=True).as_quat(scalar_first=True)
    stream = b"".join(witmotion_cycle(r[1:4], r[4:7], mag_raw=(i, -i, 2 * i), quat=quat) for i, r in enumerate(rows))
    dec = wm.WitmotionDecoder()
    samples = decode_chunks(dec, stream)
    assert len(samples) == 20 and dec.stats.frames == 100 and dec.stats.checksum_errors == 0
    for i, (s, r) in enumerate(zip(samples, rows)):
        np.testing.assert_allclose(np.degrees(s.gyro_rad_s), r[1:4], atol=2000 / 32768)
        np.testing.assert_allclose(np.array(s.accel_m_s2) / G, r[4:7], atol=16 / 32768)
        assert s.mag == (i, -i, 2 * i) and s.mag_unit == "au"     # the mag frame sent after this cycle's gyro
        np.testing.assert_allclose(s.quat_wxyz, quat, atol=1e-4)  # 0x59 preferred to the 0x53 angles
        assert s.flags & FLAG_HOST_TIME


def test_a_steady_stream_emits_each_sample_when_its_cycle_is_complete():
    rows = fusion_rows(5)
    cycles = [witmotion_cycle(r[1:4], r[4:7]) for r in rows]
    dec = wm.WitmotionDecoder()
    # no receive times: the framing alone (the host clock that times such samples is tests/test_host_clock.py's)
    assert dec.feed(cycles[0]) == []                  # the cycle's end is not known yet
    got = [dec.feed(c) for c in cycles[1:]]
    assert [len(g) for g in got] == [2, 1, 1, 1]      # the first closes at the next accel, then at each mag frame
    assert dec.flush() == []


def test_device_time_from_the_0x50_frame():
    rows = fusion_rows(3)
    stream = b"".join(witmotion_cycle(r[1:4], r[4:7], time=(2024, 3, 1, 12, 30, 15, 10 * i))
                      for i, r in enumerate(rows))
    samples = decode_chunks(wm.WitmotionDecoder(), stream, rx_time_s=99.0)
    base = (8826 * 86400 + 12 * 3600 + 30 * 60 + 15)   # 2024-03-01 is day 8826 after 2000-01-01
    assert [s.t_s for s in samples] == pytest.approx([base, base + 0.01, base + 0.02], abs=1e-6)
    assert not any(s.flags & FLAG_HOST_TIME for s in samples)
    # 5 ms steps with one cycle lost: flagged
    stream = b"".join(witmotion_cycle(r[1:4], r[4:7], time=(2024, 3, 1, 12, 30, 15, ms))
                      for r, ms in zip(fusion_rows(5), (0, 5, 10, 20, 25)))
    gaps = [bool(s.flags & FLAG_GAP_BEFORE) for s in decode_chunks(wm.WitmotionDecoder(), stream)]
    assert gaps == [False, False, False, True, False]
    # a cycle whose time frame was lost keeps the device time base through the last offset
    dec = wm.WitmotionDecoder()
    dec.feed(stream, 100.0)
    (late,) = dec.feed(witmotion_cycle(rows[0][1:4], rows[0][4:7]), 100.5) + dec.flush()
    assert late.flags & FLAG_HOST_TIME and late.t_s == pytest.approx(base + 0.02 + 0.5)


def test_bad_checksum_loses_only_its_frame_and_resyncs_by_one_byte():
    rows = fusion_rows(6)
    cycles = [bytearray(witmotion_cycle(r[1:4], r[4:7])) for r in rows]
    cycles[2][11 + 5] ^= 0x40             # corrupt the gyro frame of cycle 2
    dec = wm.WitmotionDecoder()
    samples = decode_chunks(dec, b"".join(cycles), cuts=range(3, 300, 7))
    assert len(samples) == 5 and dec.stats.checksum_errors == 1
    reference = decode_chunks(wm.WitmotionDecoder(), b"".join(witmotion_cycle(r[1:4], r[4:7]) for r in rows))
    assert samples == reference[:2] + reference[3:]


def test_0x55_inside_payloads_is_not_a_frame_start():
    # raw words 0x5555 and 0x5255 put 0x55 and 0x55 0x52 inside the frames: split(b'U') framing would break
    frames = (wm.encode_words(wm.TYPE_ACCEL, (0x5555, 0x5255, 0x5155, 0))
              + wm.encode_words(wm.TYPE_GYRO, (0x5555, 0x5255, 0x5552, 0x5555)))
    dec = wm.WitmotionDecoder()
    (s,) = decode_chunks(dec, b"\x55\x52\x55" + frames)   # and a fake header before them
    assert dec.stats.frames == 2 and dec.stats.bytes_skipped == 3
    np.testing.assert_allclose(s.gyro_rad_s, np.radians(np.array([0x5555, 0x5255, 0x5552]) * 2000 / 32768))


def test_register_replies_are_kept_not_sampled():
    dec = wm.WitmotionDecoder()
    assert decode_chunks(dec, wm.encode_frame(wm.TYPE_REGISTER_REPLY, bytes(range(8)))) == []
    assert dec.register_replies == [bytes(range(8))]


# --- BLE (real WT901BLECL frames) ---------------------------------------------------------------------------------

def test_real_ble_frames_decode_to_a_sensor_at_rest():
    data = BLE_FRAMES.read_bytes()
    dec = wm.WitmotionBleDecoder()
    samples = decode_chunks(dec, data, cuts=range(13, len(data), 13))
    assert len(samples) == 29 and dec.stats.frames == 29 and dec.stats.bytes_skipped == 0
    accel = np.array([s.accel_m_s2 for s in samples])
    gyro = np.array([s.gyro_rad_s for s in samples])
    assert np.linalg.norm(accel, axis=1) == pytest.approx(G, rel=0.03)   # 1 g at rest, within the sensor's bias
    assert not gyro.any()                  # firmware static zeroing: the gyro is exactly 0 at rest
    # The device's roll/pitch agree with the tilt of the gravity it measures (independent of its fusion)
    for s, a in zip(samples, accel):
        yaw, pitch, roll = Rotation.from_quat(s.quat_wxyz, scalar_first=True).as_euler("ZYX", degrees=True)
        assert roll == pytest.approx(math.degrees(math.atan2(a[1], a[2])), abs=0.2)
        assert pitch == pytest.approx(math.degrees(math.atan2(-a[0], math.hypot(a[1], a[2]))), abs=0.2)
        assert yaw == pytest.approx(129.97, abs=0.05)   # raw 0x5C6D = 23661 → 23661/32768·180°


def test_ble_frames_behind_garbage_are_found_and_pairs_in_garbage_are_the_known_limit():
    data = BLE_FRAMES.read_bytes()
    frames = [data[i:i + 20] for i in range(0, len(data), 20)]
    dec = wm.WitmotionBleDecoder()
    samples = decode_chunks(dec, b"\x00\x55\x12" + frames[0] + b"\xff\x55" + b"".join(frames[1:]))
    assert len(samples) == 29 and dec.stats.bytes_skipped == 5
    # garbage holding a header pair can make a false frame: the documented limit of a checksum-less protocol
    dec = wm.WitmotionBleDecoder()
    fake = b"\x55\x61" + bytes(18)
    assert len(decode_chunks(dec, b"".join(frames[:3]) + b"\x01" + fake + b"".join(frames[3:]))) == 30
