"""The Xsens decoder against real MTi-300 messages and the vendor tool's decodes (mtmanager_packets.md)."""
from __future__ import annotations

import re

import numpy as np
import pytest

from conftest import DATA
from imurig.drivers.sample import FLAG_SATURATED
from imurig.drivers.xsens import XsensDecoder, build_message, checksum_ok, parse_mtdata2, XDI_PACKET_COUNTER

XSENS = DATA / "xsens"


def vendor_payloads() -> list[bytes]:
    """The MTData2 payloads ('Raw Data' hex) of the packet examples in the vendor notes."""
    text = (XSENS / "mtmanager_packets.md").read_text()
    return [bytes.fromhex(h) for h in re.findall(r"## Raw Data\s*```\s*([0-9A-F ]+?)\s*```", text)]


def vendor_decodes() -> list[dict[str, tuple[float, ...]]]:
    """Parse every 'Decoded Info' block of MTData2 packets in the vendor notes into {item: values}."""
    text = (XSENS / "mtmanager_packets.md").read_text()
    out = []
    for block in re.findall(r"## Decoded Info\s*```\s*(\{.*?\})\s*```", text, flags=re.S):
        items = {}
        for name, body in re.findall(r"\((\w+)[^,]*, \d+ bytes, ([^()]*(?:\([^()]*\))?)\)", block):
            if ":" in body:
                nums = re.findall(r":\s*(-?\d+(?:\.\d+)?)", body)
            else:
                nums = re.findall(r"^\s*(-?\d+(?:\.\d+)?)\s*$", body)
            items[name] = tuple(float(v) for v in nums)
        out.append(items)
    return out


def decode_file(name: str, chunk: int | None = None):
    data = (XSENS / name).read_bytes()
    dec = XsensDecoder()
    samples = []
    step = chunk or len(data)
    for i in range(0, len(data), step):
        samples += dec.feed(data[i:i + step], rx_time_s=0.0)
    samples += dec.flush()
    return dec, samples


def test_vendor_notes_parse():
    decodes = vendor_decodes()
    assert len(decodes) == 6
    assert decodes[0]["PacketCounter"] == (42581.0,)


def test_all_messages_match_vendor_decodes():
    dec, samples = decode_file("all_packets_concatenated.bin")
    assert dec.stats.frames == 16 and dec.stats.checksum_errors == 0 and dec.stats.bytes_skipped == 0
    assert len(samples) == 9
    # The notes' six examples: three are in the capture, all six are in the notes as payload hex.
    payloads = vendor_payloads()
    assert len(payloads) == 6
    notes_stream = b"".join(build_message(0x36, p) for p in payloads)
    in_capture = {s.counter for s in samples}
    samples = [s for s in samples] + [s for s in XsensDecoder().feed(notes_stream) if s.counter not in in_capture]
    by_counter = {s.counter: s for s in samples}
    matched = 0
    for vendor in vendor_decodes():
        counter = int(vendor["PacketCounter"][0])
        if counter not in by_counter:
            continue
        s = by_counter[counter]
        matched += 1
        assert s.t_s == pytest.approx(vendor["SampleTimeFine"][0] / 10_000.0)
        np.testing.assert_allclose(s.quat_wxyz, vendor["Quaternion"], atol=1e-8)
        if "RateOfTurn" in vendor:
            np.testing.assert_allclose(s.gyro_rad_s, vendor["RateOfTurn"], atol=1e-8)
            np.testing.assert_allclose(s.accel_m_s2, vendor["Acceleration"], atol=1e-7)
            np.testing.assert_allclose(s.delta_q_wxyz, vendor["DeltaQ"], atol=1e-8)
        if "MagneticField" in vendor:
            np.testing.assert_allclose(s.mag, vendor["MagneticField"], atol=1e-8)
            assert s.mag_unit == "au"
    assert matched == 6


def test_shake_packet_is_flagged_saturated():
    _, samples = decode_file("mdata2_shake_clipping.bin")
    (s,) = samples
    np.testing.assert_allclose(s.gyro_rad_s, (4.16570139, -10.33340263, -4.51734877), atol=1e-7)
    assert s.flags & FLAG_SATURATED


def test_number_formats_agree():
    """The same orientation sent as float32, FP12.20, FP16.32 and float64 rotation matrices decodes alike."""
    tolerance = {"float": 1e-6, "fp1220": 1e-5, "fp1632": 1e-6, "double": 1e-6}
    quats = []
    for kind, tol in tolerance.items():
        msg = (XSENS / f"mdata2_rotmatrix_{kind}.bin").read_bytes()
        (matrix9,) = [v for k, v in parse_mtdata2(msg[4:-1]).items.items() if k == 0x2020]
        m = np.array(matrix9).reshape(3, 3)
        # A misread format gives garbage; a right one gives a rotation matrix to the format's precision.
        np.testing.assert_allclose(m @ m.T, np.eye(3), atol=10 * tol)
        assert np.linalg.det(m) == pytest.approx(1.0, abs=10 * tol)
        quats.append(decode_file(f"mdata2_rotmatrix_{kind}.bin")[1][0].quat_wxyz)
    # Recorded moments apart while the unit sat nearly still: within a few degrees of each other.
    for q in quats[1:]:
        angle = 2 * np.degrees(np.arccos(min(1.0, abs(float(np.dot(q, quats[0]))))))
        assert angle < 3.0


def test_resync_file_finds_the_18_valid_messages():
    dec, samples = decode_file("resync_test_garbage_prefix.bin")
    assert dec.stats.frames == 18
    assert len(samples) == 9
    assert dec.stats.bytes_skipped > 0


@pytest.mark.parametrize("chunk", [1, 2, 3, 7, 64])
def test_any_chunking_gives_the_same_samples(chunk):
    _, whole = decode_file("all_packets_concatenated.bin")
    _, split = decode_file("all_packets_concatenated.bin", chunk=chunk)
    assert split == whole


def test_checksum_and_builder_roundtrip():
    msg = build_message(0x36, bytes.fromhex("10200201 02")[:5])
    assert checksum_ok(msg)
    assert parse_mtdata2(msg[4:-1]).items[XDI_PACKET_COUNTER] == 0x0102
    corrupt = bytearray(msg)
    corrupt[5] ^= 0xFF
    dec = XsensDecoder()
    assert dec.feed(bytes(corrupt)) == [] and dec.stats.checksum_errors == 1


def test_extended_length_message():
    payload = b"".join(bytes.fromhex("8020 0c") + bytes(12) for _ in range(25))  # 375 bytes > 254
    msg = build_message(0x36, payload)
    assert msg[3] == 0xFF
    dec = XsensDecoder()
    samples = dec.feed(msg)
    assert len(samples) == 1 and samples[0].gyro_rad_s == (0.0, 0.0, 0.0)


def test_size_zero_real_item_takes_the_fast_path_like_the_item_parse():
    """A real-valued item of size 0 is an empty tuple, not a scalar: the fast path must not misread it."""
    from struct import pack

    from imurig.drivers import xsens

    payload = pack(">HB", xsens.XDI_RATE_OF_TURN, 0) + pack(">HBH", XDI_PACKET_COUNTER, 2, 7)
    expected = xsens._parse_items(payload)
    assert expected.items == {xsens.XDI_RATE_OF_TURN: (), XDI_PACKET_COUNTER: 7}
    for _ in range(2):                          # the layout as first built, then as cached
        got = parse_mtdata2(payload)
        assert got.items == expected.items and got.malformed == expected.malformed
    samples = XsensDecoder().feed(build_message(0x36, payload))
    assert len(samples) == 1 and samples[0].gyro_rad_s is None and samples[0].counter == 7
