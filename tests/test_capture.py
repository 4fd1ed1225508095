"""Byte inputs: recordings with one or several ports, plain captures with synthetic times, and their errors."""
from __future__ import annotations

from dataclasses import replace

import pytest

from _recording_helpers import PORT, bundled_chunks
from conftest import DATA
from imurig.drivers.capture import SYNTHETIC_BAUD, decode_capture, open_capture
from imurig.drivers.protocols import make_decoder
from imurig.drivers.recording import RecordingWriter
from imurig.drivers.sample import FLAG_HOST_TIME
from imurig.errors import InputError


def _two_ports(path):
    chunks = bundled_chunks()[:50]
    with RecordingWriter(path, flush_thread=False) as w:
        for t, data in chunks:
            w.write_raw("ttyUSB0", data, 10.0 + t)
            w.write_raw("ttyUSB1", data[::-1], 10.0 + t + 0.001)
            w.flush()                       # a chunk per pair of reads, as a live recording flushes every 0.1 s
    return chunks


def test_recording_port_choice(tmp_path):
    path = tmp_path / "two.mcap"
    chunks = _two_ports(path)
    with pytest.raises(InputError, match=r"several ports \(ttyUSB0, ttyUSB1\); choose one as port") as info:
        open_capture(path)
    assert info.value.param == "port"
    with pytest.raises(InputError, match="no port 'ttyACM0' in the recording; it has ttyUSB0, ttyUSB1") as info:
        open_capture(path, port="ttyACM0")
    assert info.value.param == "port"
    cap = open_capture(path, port="ttyUSB1")
    assert cap.port == "ttyUSB1" and not cap.synthetic_times and cap.notes == []
    assert [d for _, d in cap.chunks] == [d[::-1] for _, d in chunks]
    assert cap.chunks[0][0] == 0.0                                   # times from the port's first read
    assert abs(cap.chunks[-1][0] - (chunks[-1][0] - chunks[0][0])) < 1e-6


def test_recording_without_raw_channel(tmp_path):
    path = tmp_path / "events.mcap"
    with RecordingWriter(path, flush_thread=False) as w:
        w.write_event("mark", 1.0)
    with pytest.raises(InputError, match=r"no raw byte channel"):
        open_capture(path)


def test_plain_capture_synthetic_times(tmp_path):
    raw = (DATA / "xsens" / "all_packets_concatenated.bin").read_bytes()
    path = tmp_path / "cap.bin"
    path.write_bytes(raw)
    cap = open_capture(path, chunk_bytes=100, baud=SYNTHETIC_BAUD)
    assert cap.synthetic_times and cap.port == "cap" and cap.n_bytes == len(raw)
    assert [t for t, _ in cap.chunks] == [i * 100 * 10 / SYNTHETIC_BAUD for i in range(len(cap.chunks))]
    assert b"".join(d for _, d in cap.chunks) == raw
    # chunking does not change what the decoder finds (it must survive any split), only host receive times
    def device_part(samples):
        return [replace(s, t_s=0.0) if s.flags & FLAG_HOST_TIME else s for s in samples]

    whole = decode_capture(open_capture(path, chunk_bytes=len(raw)), make_decoder("xsens", sensor_id="cap"))
    split = decode_capture(cap, make_decoder("xsens", sensor_id="cap"))
    assert device_part(split) == device_part(whole) and len(whole) == 9
    assert [s.t_s for s in split if s.flags & FLAG_HOST_TIME] != [s.t_s for s in whole if s.flags & FLAG_HOST_TIME]
    assert open_capture(path, port="imu0").port == "imu0"


def test_capture_errors_name_the_file(tmp_path):
    (tmp_path / "empty.bin").write_bytes(b"")
    with pytest.raises(InputError, match="empty.bin: file is empty"):
        open_capture(tmp_path / "empty.bin")
    with pytest.raises(InputError, match="nope.bin: no such file"):
        open_capture(tmp_path / "nope.bin")
    with pytest.raises(InputError, match="must be > 0"):
        open_capture(tmp_path / "empty.bin", chunk_bytes=0)


def test_cut_recording_carries_a_note(tmp_path):
    path = tmp_path / "one.mcap"
    _two_ports(path)
    data = path.read_bytes()
    (tmp_path / "cut.mcap").write_bytes(data[:len(data) // 2])
    cap = open_capture(tmp_path / "cut.mcap", port=PORT)
    assert cap.recording.truncated and len(cap.notes) == 1 and "cut short" in cap.notes[0]
