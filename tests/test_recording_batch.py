"""The recording writer appends a read's messages in one go (``messages``): the very bytes, index and counts of
appending them one by one (``message``), so a file written either way is the same file."""
from __future__ import annotations

import io

from imurig.drivers.recording.mcap_stream import _McapStream as McapStream
from imurig.drivers.recording import RecordingWriter, read_recording


def _stream() -> McapStream:
    out = McapStream(io.BytesIO(), "test")
    out.channel("/a", "cdr", 0), out.channel("/b", "cdr", 0)
    return out


def test_messages_in_one_go_are_the_messages_one_by_one():
    times = [5_000, 4_000, 9_000, 9_000, 7_000]                 # not in order: the chunk's range is min..max
    datas = [bytes([i]) * (10 + i) for i in range(5)]
    one, many = _stream(), _stream()
    one.message(2, 41, 6_000, b"first")
    many.message(2, 41, 6_000, b"first")
    for k, (t, d) in enumerate(zip(times, datas)):
        pending_one = one.message(1, 42 + k, t, d)
    pending_many = many.messages(1, 42, times, datas)
    assert pending_many == pending_one and many._chunk == one._chunk and many._index == one._index
    assert (many._chunk_start, many._chunk_end) == (one._chunk_start, one._chunk_end) == (4_000, 9_000)
    assert many.channel_counts == one.channel_counts and many.message_count == one.message_count == 6


def test_a_recording_of_many_messages_reads_back_each(tmp_path):
    path = tmp_path / "r.mcap"
    with RecordingWriter(path) as w:
        for k in range(50):
            w.write_raw("ttyUSB0", bytes([k]) * 47 * 8, 1.0 + 0.008 * k)
    rec = read_recording(path)
    assert [d for _, d in rec.raw["ttyUSB0"]] == [bytes([k]) * 47 * 8 for k in range(50)]
    times = [t for t, _ in rec.raw["ttyUSB0"]]
    assert times == sorted(times) and len(set(times)) == 50
