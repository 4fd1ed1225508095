"""Protocol detection on the real captures and encoded streams, and ``imurig decode --protocol auto``."""
from __future__ import annotations

import random

import pytest

from _decoders_helpers import (FUSION_CSV, VN_PACKETS, csv_stream, vectornav_stream, witmotion_ble_stream,
                               witmotion_stream, ximu3_stream)
from conftest import BUNDLED_LOG, DATA
from imurig.drivers.detect import detect_protocol

CASES = {
    "xsens": DATA / "xsens" / "resync_test_garbage_prefix.bin",
    "vectornav": VN_PACKETS,
    "witmotion-ble": DATA / "witmotion" / "wt901blecl50_ble_0x61_frames.bin",
    "csv": FUSION_CSV,
}


@pytest.mark.parametrize("protocol", sorted(CASES))
def test_real_captures_are_recognised(protocol):
    found = detect_protocol(CASES[protocol].read_bytes()[:4096])
    assert found.protocol == protocol and found.frames >= 3
    assert found.note.startswith(protocol)


def test_encoded_streams_are_recognised_from_a_cut_start():
    for protocol, data in [("witmotion", witmotion_stream(80)), ("ximu3", ximu3_stream(80)),
                           ("ximu3", ximu3_stream(80, binary=False)), ("witmotion-ble", witmotion_ble_stream(80))]:
        found = detect_protocol(data[7:2007])
        assert found.protocol == protocol, (protocol, found)


def test_vendor_ascii_and_csv_notes():
    found = detect_protocol((DATA / "vectornav" / "vnproglib_example_ascii.txt").read_bytes())
    assert found.protocol == "vectornav" and found.frames == 6
    assert "10 numbers a line" in detect_protocol(FUSION_CSV.read_bytes()[:4096]).note


def test_noise_matches_nothing_and_says_what_was_tried():
    for seed in range(5):
        found = detect_protocol(random.Random(seed).randbytes(4096))
        assert found.protocol is None and found.frames == 0
        assert "tried: xsens" in found.note and "csv" in found.note
    assert detect_protocol(b"").protocol is None


def test_decode_auto_prints_what_it_found(cli, tmp_path):
    out = tmp_path / "s.csv"
    proc = cli("decode", str(VN_PACKETS), "--protocol", "auto", "-o", str(out))
    assert "detected vectornav" in proc.stderr and "99 gyro samples written (vectornav)" in proc.stderr
    assert len(out.read_text().splitlines()) == 100
    proc = cli("decode", str(BUNDLED_LOG), "--protocol", "auto", "-o", str(out), "--overwrite")
    assert "detected xsens" in proc.stderr


def test_wrong_protocol_suggests_the_detected_one(cli, tmp_path):
    proc = cli("decode", str(VN_PACKETS), "--protocol", "witmotion", check=False)
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    assert "no witmotion samples found" in proc.stderr and "try --protocol vectornav" in proc.stderr
    noise = tmp_path / "noise.bin"
    noise.write_bytes(random.Random(3).randbytes(3000))
    proc = cli("decode", str(noise), "--protocol", "auto", check=False)
    assert proc.returncode == 1 and "could not tell the protocol" in proc.stderr and "tried:" in proc.stderr


def test_auto_csv_with_the_wrong_column_count_asks_for_columns(cli):
    proc = cli("decode", str(FUSION_CSV), "--protocol", "auto", check=False)
    assert "detected csv" in proc.stderr
    assert proc.returncode == 1 and "10 numbers a line" in proc.stderr and "give --columns" in proc.stderr


@pytest.mark.parametrize("protocol, make, rows", [
    ("witmotion", lambda: witmotion_stream(40), 40),
    ("witmotion-ble", lambda: witmotion_ble_stream(40), 40),
    ("vectornav", lambda: vectornav_stream(40), 60),
    ("ximu3", lambda: ximu3_stream(40) + ximu3_stream(40, binary=False), 80),
    ("csv", lambda: csv_stream(40), 40),
    ("xsens", lambda: (DATA / "xsens" / "all_packets_concatenated.bin").read_bytes(), 2),
])
def test_decode_cli_every_protocol(cli, tmp_path, protocol, make, rows):
    capture = tmp_path / f"{protocol}.bin"
    capture.write_bytes(make())
    out = tmp_path / "s.csv"
    proc = cli("decode", str(capture), "--protocol", protocol, "-o", str(out))
    lines = out.read_text().splitlines()
    assert lines[0].startswith("t,gx,gy,gz")
    # xsens: of the capture's MTData2 messages only mdata2_full and mdata2_shake_clipping carry RateOfTurn
    assert len(lines) - 1 == rows and f"{rows} gyro samples written ({protocol})" in proc.stderr
