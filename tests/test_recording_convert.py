"""``imurig convert``: recording -> samples CSV, raw capture -> recording, cut recording -> clean copy."""
from __future__ import annotations

import numpy as np
import pytest

from _recording_helpers import PORT, bundled_chunks, write_with_sizes
from conftest import DATA
from imurig.drivers.capture import SYNTHETIC_BAUD, SYNTHETIC_CHUNK_BYTES, decode_capture, open_capture
from imurig.drivers.protocols import make_decoder
from imurig.drivers.recording import read_recording, sample_from_json
from imurig.drivers.samples_csv import read_samples_csv
from imurig.drivers.sample import samples_to_block


@pytest.fixture
def short_recording(tmp_path):
    path = tmp_path / "short.mcap"
    sizes = write_with_sizes(path, bundled_chunks()[:400])
    return path, sizes


def test_recording_to_csv_uses_the_protocol_it_names(cli, short_recording, tmp_path):
    path, _ = short_recording
    out = tmp_path / "s.csv"
    proc = cli("convert", str(path), "-o", str(out))
    direct = samples_to_block(decode_capture(open_capture(path), make_decoder("xsens", sensor_id=PORT)))
    assert f"{len(direct)} gyro samples written" in proc.stderr and "0 checksum errors" in proc.stderr
    block = read_samples_csv(out)
    np.testing.assert_array_equal(block.t_s, direct.t_s)
    np.testing.assert_array_equal(block.gyro_rad_s, direct.gyro_rad_s)
    np.testing.assert_array_equal(block.accel_m_s2, direct.accel_m_s2)
    np.testing.assert_array_equal(block.mag, direct.mag)


def test_raw_capture_to_recording_and_back(cli, tmp_path):
    raw = b"".join(d for _, d in bundled_chunks()[:300])
    capture = tmp_path / "sd_card.bin"
    capture.write_bytes(raw)
    out = tmp_path / "sd_card.mcap"
    proc = cli("convert", str(capture), "--protocol", "xsens", "-o", str(out))
    assert "synthetic receive times" in proc.stderr
    rec = read_recording(out)
    assert not rec.truncated and list(rec.raw) == ["sd_card"]
    reads = rec.raw["sd_card"]
    assert b"".join(d for _, d in reads) == raw
    assert {len(d) for _, d in reads[:-1]} == {SYNTHETIC_CHUNK_BYTES}
    steps_s = np.diff([t for t, _ in reads]) * 1e-9
    np.testing.assert_allclose(steps_s, SYNTHETIC_CHUNK_BYTES * 10 / SYNTHETIC_BAUD, atol=1e-9)
    assert rec.metadata["synthetic_times"] == "true" and rec.protocol_for("sd_card") == "xsens"
    assert [e["event"] for _, e in rec.events] == ["open", "close"]
    direct = decode_capture(open_capture(capture), make_decoder("xsens", sensor_id="sd_card"))
    assert [sample_from_json("sd_card", j) for _, j in rec.samples["sd_card"]] == direct
    # and the recording converts back to the same samples as decoding the capture directly
    csv_path = tmp_path / "back.csv"
    cli("convert", str(out), "-o", str(csv_path))
    np.testing.assert_array_equal(read_samples_csv(csv_path).gyro_rad_s, samples_to_block(direct).gyro_rad_s)


def test_a_host_clocked_capture_of_a_few_reads_becomes_a_recording_with_its_channels(cli, tmp_path):
    """A WitMotion BLE capture (no device clock) of three synthetic reads: every sample comes out of the decoder's
    host clock at the flush, so no read pairs a device time with a receive time; its samples are on the receive
    clock already, and convert writes the recording with its standard channels (it raised a TypeError)."""
    capture = DATA / "witmotion" / "wt901blecl50_ble_0x61_frames.bin"
    out = tmp_path / "ble.mcap"
    proc = cli("convert", str(capture), "--protocol", "auto", "-o", str(out))
    assert proc.returncode == 0, proc.stderr
    rec = read_recording(out)
    direct = decode_capture(open_capture(capture), make_decoder("witmotion-ble", sensor_id=capture.stem))
    assert [sample_from_json(capture.stem, j) for _, j in rec.samples[capture.stem]] == direct
    assert rec.channels[f"/imu/{capture.stem}"].messages == len(direct)


def test_baud_paces_synthetic_times(cli, tmp_path):
    capture = tmp_path / "c.bin"
    capture.write_bytes((DATA / "xsens" / "all_packets_concatenated.bin").read_bytes())
    out = tmp_path / "c.mcap"
    cli("convert", str(capture), "--protocol", "xsens", "--baud", "921600", "--chunk-bytes", "32",
        "-o", str(out))
    reads = read_recording(out).raw["c"]
    np.testing.assert_allclose(np.diff([t for t, _ in reads]) * 1e-9, 32 * 10 / 921600, atol=1e-9)


def test_cut_recording_to_clean_copy(cli, short_recording, tmp_path):
    path, sizes = short_recording
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[:sizes[249] + 50])
    clean = tmp_path / "clean.mcap"
    proc = cli("convert", str(cut), "-o", str(clean))
    assert "cut short" in proc.stderr and "recovered 250 whole messages" in proc.stderr
    rec = read_recording(clean)
    assert not rec.truncated and len(rec.raw[PORT]) == 250
    assert rec.raw[PORT] == read_recording(cut).raw[PORT]
    assert "ended mid-record" in rec.metadata["converted_from_cut_file"]
    assert rec.metadata["protocol"] == "xsens"


@pytest.mark.parametrize("args, message", [
    (("convert", "{capture}", "-o", "{tmp}/x.mcap"),
     ("error: --protocol: ", "which protocol? the capture has no metadata; give protocol")),
    (("convert", "{capture}", "--protocol", "xsens", "-o", "{tmp}/x.txt"), "output must end with .csv"),
    (("convert", "{tmp}/nope.mcap", "-o", "{tmp}/x.csv"), "nope.mcap: no such file"),
    (("convert", "{capture}", "--protocol", "xsens", "-o", "{tmp}/no/dir.csv"), "does not exist"),
    (("convert", "{capture}", "--protocol", "xsens", "--baud", "0", "-o", "{tmp}/x.mcap"), "error: --baud: baud must be > 0"),
])
def test_user_errors_are_one_line(cli, tmp_path, args, message):
    capture = tmp_path / "c.bin"
    capture.write_bytes(b"\xfa\xff\x36\x00\xcb")
    argv = [a.format(capture=capture, tmp=tmp_path) for a in args]
    proc = cli(*argv, check=False)
    messages = (message,) if isinstance(message, str) else message
    assert proc.returncode == 1 and all(m in proc.stderr for m in messages) and "Traceback" not in proc.stderr
