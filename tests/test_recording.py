"""MCAP recordings: round trip, what other MCAP readers see, files cut short or damaged, threads, flushing."""
from __future__ import annotations

import errno
import json
import math
import os
import random
import struct
import threading
import time
import tracemalloc

import pytest
from hypothesis import given, settings, strategies as st

from _recording_helpers import (FILE_FAILURES, ONE_MESSAGE_INDEX, PORT, bundled_chunks, check_indexed,
                                check_json_schema, fail_file, write_with_sizes)
from conftest import BUNDLED_LOG
from imurig.drivers.protocols import make_decoder
from imurig.drivers.recording import (EVENT_SCHEMA, MCAP_MAGIC, SAMPLE_SCHEMA, RecordingWriter, is_mcap, read_recording,
                               read_recording_bytes, sample_from_json, sample_json_bytes, sample_to_json,
                               session_metadata)
from imurig.errors import InputError


@pytest.fixture
def small_recording(tmp_path):
    """60 real reads (≈1 s of BROAD trial 07 as Xsens bytes) with flush-after-each sizes."""
    chunks = bundled_chunks()[:60]
    path = tmp_path / "small.mcap"
    sizes = write_with_sizes(path, chunks)
    return path, chunks, sizes


def test_round_trip_raw_events_samples_metadata(tmp_path):
    chunks = bundled_chunks()[:200]
    decoder = make_decoder("xsens", sensor_id=PORT)
    path = tmp_path / "rt.mcap"
    rig = tmp_path / "rig.toml"
    rig.write_text('[body.stylus]\nsensor = "ttyUSB0"\n')
    meta = session_metadata(protocol="xsens", port=PORT, rig_path=rig, argv=["imurig", "record", "/dev/ttyUSB0"])
    decoded = []
    with RecordingWriter(path, metadata=meta) as w:
        w.write_event("open", 500.0, port=PORT, baud=115200, protocol="xsens")
        for t, data in chunks:
            w.write_raw(PORT, data, 500.0 + t)
            for s in decoder.feed(data, t):
                w.write_decoded(s, 500.0 + t)
                decoded.append(s)
        w.write_event("close", 500.0 + chunks[-1][0], port=PORT)
        mapping_ns = w.log_time_ns(500.0)
    rec = read_recording(path)
    assert not rec.truncated and rec.truncation_reason == ""
    assert [d for _, d in rec.raw[PORT]] == [d for _, d in chunks]          # verbatim, never coalesced
    times_s = [(t - mapping_ns) * 1e-9 for t, _ in rec.raw[PORT]]
    assert max(abs(a - b) for a, (b, _) in zip(times_s, chunks)) < 1e-6
    assert [e["event"] for _, e in rec.events] == ["open", "close"] and rec.events[0][1]["baud"] == 115200
    assert rec.protocol_for(PORT) == "xsens"
    assert rec.metadata["rig"] == rig.read_text() and rec.metadata["command_line"] == "imurig record /dev/ttyUSB0"
    assert {"imurig_version", "host", "started_utc"} <= set(rec.metadata)
    assert len(decoded) > 500
    assert [sample_from_json(PORT, j) for _, j in rec.samples[PORT]] == decoded   # float64 JSON: exact
    assert rec.messages == len(chunks) + 2 + len(decoded)
    assert rec.recovered_bytes == rec.file_bytes == os.path.getsize(path)


def test_mcap_library_reads_it_back_with_json_schemas(tmp_path):
    """mcap's own seeking reader (which uses the summary) sees the same messages; the JSON channels carry
    JSON Schemas that the messages satisfy, as Foxglove/PlotJuggler expect of the json profile."""
    from mcap.reader import make_reader

    chunks = bundled_chunks()[:100]
    decoder = make_decoder("xsens", sensor_id="imu0")
    path = tmp_path / "m.mcap"
    with RecordingWriter(path, metadata={"protocol": "xsens"}) as w:
        w.write_event("open", 1.0, port=PORT, protocol="xsens", baud=115200)
        for t, data in chunks:
            w.write_raw(PORT, data, 1.0 + t)
            for s in decoder.feed(data, t):
                w.write_decoded(s, 1.0 + t)
        w.write_event("mark", 2.0, message="user mark")
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary.statistics.message_count == read_recording(path).messages
        seen = {"raw": 0, "sample": 0, "event": 0}
        for schema, channel, message in reader.iter_messages():
            if channel.topic == f"/raw/{PORT}":
                assert channel.message_encoding == "application/octet-stream" and schema is None
                seen["raw"] += 1
                continue
            assert channel.message_encoding == "json" and schema.encoding == "jsonschema"
            body = json.loads(message.data)
            check_json_schema(body, json.loads(schema.data), channel.topic)
            seen["sample" if channel.topic == "/samples/imu0" else "event"] += 1
        assert seen["raw"] == 100 and seen["event"] == 2 and seen["sample"] > 250
        assert [m.metadata["protocol"] for m in reader.iter_metadata()] == ["xsens"]
        assert sum(summary.statistics.channel_message_counts.values()) == summary.statistics.message_count
        # compressed with zstd, but a chunk too small to shrink (an event alone) is stored as it is
        assert {"zstd"} <= {c.compression for c in summary.chunk_indexes} <= {"zstd", ""}
    check_indexed(path, read_recording(path).messages)              # time-ranged reads through the index
    # mcap's stream reader walks every record to the footer, checking the structure
    from mcap.records import Footer
    from mcap.stream_reader import StreamReader

    with open(path, "rb") as f:
        records = list(StreamReader(f, validate_crcs=True).records)
    assert isinstance(records[-1], Footer)
    # the summary CRC covers the summary section and the footer up to the CRC field (MCAP spec)
    data = path.read_bytes()
    footer_at = len(data) - len(MCAP_MAGIC) - (1 + 8 + 20)
    summary_start, _, crc = struct.unpack_from("<QQI", data, footer_at + 9)
    assert data[footer_at] == 0x02 and summary_start == records[-1].summary_start
    import zlib

    assert zlib.crc32(data[summary_start:footer_at + 9 + 16]) == crc
    assert json.loads(json.dumps(SAMPLE_SCHEMA))["properties"]["gyro_rad_s"]["maxItems"] == 3
    check_json_schema({"event": "open"}, EVENT_SCHEMA)


def test_bundled_log_reads_complete():
    rec = read_recording(BUNDLED_LOG)
    assert not rec.truncated and len(rec.raw[PORT]) == 11489 and rec.protocol_for(PORT) == "xsens"
    assert 180 < rec.span_s < 300


def test_every_cut_recovers_every_whole_message(small_recording):
    """A file cut at any byte reads back to exactly the messages whose chunks ended before the cut (a chunk is
    whole without the message index behind it)."""
    path, chunks, sizes = small_recording
    full = path.read_bytes()
    data_end = sizes[-1]
    ends = [s - ONE_MESSAGE_INDEX for s in sizes]
    cuts = sorted(set(range(len(MCAP_MAGIC), data_end + 1, 7)) | {s + d for s in sizes + ends for d in (-1, 0, 1)})
    for cut in cuts:
        rec = read_recording_bytes(full[:cut])
        expected = sum(1 for s in ends if s <= cut)
        got = rec.raw.get(PORT, [])
        assert len(got) == expected, cut
        assert [d for _, d in got] == [d for _, d in chunks[:expected]]
        assert rec.truncated and rec.recovered_bytes <= cut
        assert "cut short" in rec.describe() and f"recovered {rec.messages} whole messages" in rec.describe()
    # Past the data, a cut inside the summary keeps every message and says only the summary is damaged.
    for cut in range(data_end + 1, len(full), 5):
        rec = read_recording_bytes(full[:cut])
        assert len(rec.raw[PORT]) == len(chunks)
    assert not read_recording_bytes(full).truncated


def test_cut_file_on_disk_says_how_much_was_recovered(small_recording, tmp_path):
    path, chunks, sizes = small_recording
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[:sizes[39] + 20])
    rec = read_recording(cut)
    assert rec.truncated and len(rec.raw[PORT]) == 40
    assert "ended mid-record" in rec.truncation_reason
    text = rec.describe()
    assert f"recovered 40 whole messages, {sizes[39]} of {sizes[39] + 20} bytes" in text
    assert f"{chunks[39][0] - chunks[0][0]:.3f} s of data" in text


@pytest.mark.parametrize("tail", ["random", "zeros", "ones", "magic-and-records"])
def test_garbage_body_reads_up_to_the_garbage(small_recording, tail):
    """A sound header and a body that turns into garbage at some byte: every message before is kept, nothing
    after it is invented, and the reading stops with a reason."""
    path, chunks, sizes = small_recording
    full = path.read_bytes()
    rnd = random.Random(tail)
    for trial in range(40):
        at = rnd.randrange(sizes[0], sizes[-1])
        junk = {"random": lambda n: rnd.randbytes(n), "zeros": lambda n: bytes(n), "ones": lambda n: b"\xff" * n,
                "magic-and-records": lambda n: (MCAP_MAGIC + full[at - 200:at]) * (n // 208 + 1)}[tail](5000)
        rec = read_recording_bytes(full[:at] + junk)
        whole_before = sum(1 for s in sizes if s <= at)
        got = [d for _, d in rec.raw.get(PORT, [])]
        assert rec.truncated and rec.truncation_reason
        assert got[:whole_before] == [d for _, d in chunks[:whole_before]]
        # garbage can only ever look like a message by chance; it never adds more than a few
        assert len(got) <= whole_before + 1 or tail == "magic-and-records", (trial, at)


def test_corrupt_length_field_allocates_nothing_big(small_recording, tmp_path):
    path, chunks, sizes = small_recording
    full = bytearray(path.read_bytes())
    at = sizes[29]                         # the record after message 30 (the next chunk): overwrite its u64 length
    assert full[at] == 0x06
    for length in (2 ** 63, 2 ** 40, 2 ** 31, len(full)):
        full[at + 1:at + 9] = struct.pack("<Q", length)
        bad = tmp_path / "bad.mcap"
        bad.write_bytes(full)
        tracemalloc.start()
        rec = read_recording(bad)
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        # the damaged chunk is skipped (the summary's chunk index finds the next one): every other read is kept
        assert [d for _, d in rec.raw[PORT]] == [d for _, d in chunks[:30] + chunks[31:]]
        assert not rec.truncated and len(rec.holes) == 1 and "declares" in rec.holes[0].reason
        assert rec.holes[0].start_byte == at
        assert peak < 4 * len(full) + (1 << 20), peak
    # a huge string length inside a record (a Channel's topic) is bounded by its record
    topic = f"/raw/{PORT}".encode()
    head = bytes(full[:sizes[0]])
    assert head.count(struct.pack("<I", len(topic)) + topic) == 1
    rec = read_recording_bytes(head.replace(struct.pack("<I", len(topic)) + topic, b"\xff\xff\xff\x7f" + topic))
    assert rec.messages == 0 and "declares 2147483647 bytes" in rec.holes[0].reason
    assert "Channel record is lost" in rec.describe()


def test_message_on_undefined_channel_is_garbage(small_recording):
    """A message record at the top level of a chunked file (where only an unchunked writer puts one), on a channel
    never defined, after 10 reads: a hole of its own; the reads on either side are kept."""
    path, chunks, sizes = small_recording
    full = path.read_bytes()
    stray = struct.pack("<BQHIQQ", 0x05, 22 + 4, 777, 0, 1, 1) + b"data"
    rec = read_recording_bytes(full[:sizes[9]] + stray + full[sizes[9]:])
    assert [d for _, d in rec.raw[PORT]] == [d for _, d in chunks]
    assert len(rec.holes) == 1 and f"Message record at byte {sizes[9]} outside any chunk" in rec.holes[0].reason
    assert (rec.holes[0].start_byte, rec.holes[0].end_byte) == (sizes[9], sizes[9] + len(stray))


def test_chunked_file_from_another_writer(tmp_path):
    """A chunked (uncompressed) MCAP as other tools write it reads the same."""
    from mcap.writer import CompressionType, Writer

    chunks = bundled_chunks()[:300]
    path = tmp_path / "chunked.mcap"
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=4096, compression=CompressionType.NONE)
        w.start()
        ch = w.register_channel(f"/raw/{PORT}", "application/octet-stream", 0)
        w.add_metadata("imurig", {"protocol": "xsens"})
        for i, (t, data) in enumerate(chunks):
            w.add_message(ch, log_time=int(t * 1e9), data=data, publish_time=0, sequence=i)
        w.finish()
    rec = read_recording(path)
    assert not rec.truncated and [d for _, d in rec.raw[PORT]] == [d for _, d in chunks]
    assert rec.metadata["protocol"] == "xsens"
    # a damaged chunk (CRC) is skipped: every read outside its time range is kept, and the hole says which
    whole = rec.raw[PORT]
    data = bytearray(path.read_bytes())
    i = data.find(chunks[100][1])
    data[i + 3] ^= 0xFF
    rec = read_recording_bytes(bytes(data))
    (hole,) = rec.holes
    assert not rec.truncated and "CRC" in hole.reason and hole.start_byte < i < hole.end_byte
    assert rec.raw[PORT] == [(t, d) for t, d in whole if not hole.lost_first_ns <= t <= hole.lost_last_ns]
    assert 0 < len(whole) - len(rec.raw[PORT]) < 30


def test_not_mcap_missing_and_empty_files_are_input_errors(tmp_path):
    (tmp_path / "empty.mcap").write_bytes(b"")
    (tmp_path / "text.mcap").write_text("t,gx,gy,gz\n")
    for name, message in (("empty.mcap", "not an MCAP"), ("text.mcap", "not an MCAP"), ("nope.mcap", "no such")):
        with pytest.raises(InputError, match=message):
            read_recording(tmp_path / name)
    assert not is_mcap(tmp_path / "text.mcap")
    (tmp_path / "magic.mcap").write_bytes(MCAP_MAGIC)
    rec = read_recording(tmp_path / "magic.mcap")
    assert rec.truncated and rec.messages == 0


def test_two_threads_write_without_damage(tmp_path):
    """The serial reader thread writes raw bytes while another thread writes events."""
    path = tmp_path / "threads.mcap"
    n = 3000
    go = threading.Event()
    with RecordingWriter(path) as w:
        def raw():
            go.wait()
            for i in range(n):
                w.write_raw(PORT, i.to_bytes(4, "little") * 3, 10.0 + i * 1e-3)

        def events():
            go.wait()
            for i in range(n):
                w.write_event("mark", 10.0 + i * 1e-3, index=i)

        threads = [threading.Thread(target=raw), threading.Thread(target=events)]
        for t in threads:
            t.start()
        go.set()
        for t in threads:
            t.join()
    rec = read_recording(path)
    assert not rec.truncated and rec.messages == 2 * n
    assert [d for _, d in rec.raw[PORT]] == [i.to_bytes(4, "little") * 3 for i in range(n)]
    assert [e["index"] for _, e in rec.events] == list(range(n))


def test_flushed_within_100ms_even_when_nothing_more_arrives(tmp_path):
    path = tmp_path / "idle.mcap"
    w = RecordingWriter(path, flush_interval_s=0.1)
    try:
        w.write_raw(PORT, b"\xfa\xff\x36", 1.0)       # a small write stays in the file buffer...
        written = time.monotonic()
        while read_recording(path).messages < 1:     # ...until the timer thread flushes it
            assert time.monotonic() - written < 1.0, "never flushed"
            time.sleep(0.005)
        assert time.monotonic() - written < 0.25
    finally:
        w.close()
    assert w.dropped_after_close == 0
    w.write_raw(PORT, b"late", 2.0)
    assert w.dropped_after_close == 1 and read_recording(path).messages == 1


REASONS = {"disk full": "No space left on device", "removed": "the file was removed while recording",
           "closed": "the file was closed while recording"}


@pytest.mark.parametrize("how", FILE_FAILURES)
def test_a_failing_file_is_kept_as_the_writers_error_never_raised(tmp_path, how):
    """The file fails after 20 flushed reads. One more read is all it takes: left in the buffer, the flush thread
    (nothing else writes) meets the failure (a closed file object fails that write itself) and keeps it in
    ``error``; every later write and close() return quietly, the writes counted; a file still there reads back,
    cut short, with every read flushed before the failure."""
    path = tmp_path / "r.mcap"
    chunks = bundled_chunks()[:21]
    w = RecordingWriter(path, flush_interval_s=0.05)
    for t, data in chunks[:20]:
        w.write_raw(PORT, data, 1000.0 + t)
    w.flush()
    fail_file(w, how)
    w.write_raw(PORT, chunks[20][1], 1001.0)
    deadline = time.monotonic() + 2.0
    while w.error is None:
        assert time.monotonic() < deadline, "the flush thread never met the failure"
        time.sleep(0.005)
    assert w.error_text == f"{path}: {REASONS[how]}"
    assert isinstance(w.error, FileNotFoundError if how == "removed" else ValueError if how == "closed" else OSError)
    for t, data in chunks[:10]:
        w.write_raw(PORT, data, 1002.0 + t)
    w.write_event("mark", 1003.0, text="after the failure")
    w.flush()
    w.close()
    assert w.dropped_after_error == 11 and w.messages == 21      # the 21st went into the chunk the flush lost
    if how == "removed":
        assert not path.exists()
        return
    rec = read_recording(path)
    assert rec.truncated and [d for _, d in rec.raw[PORT]][:20] == [d for _, d in chunks[:20]]


def test_disk_full_inside_a_write_is_kept_not_raised(tmp_path):
    """A read larger than the chunk size closes its chunk inside write_raw, straight to the kernel, which answers
    ENOSPC there."""
    path = tmp_path / "r.mcap"
    with RecordingWriter(path, flush_thread=False, chunk_bytes=32 * 1024) as w:
        w.write_raw(PORT, b"\xfa" * 100, 1000.0)
        w.flush()
        fail_file(w, "disk full")
        w.write_raw(PORT, random.Random(1).randbytes(64 * 1024), 1000.1)     # incompressible: 64 KiB to write
        assert w.error_text == f"{path}: No space left on device" and w.error.errno == errno.ENOSPC
        w.write_raw(PORT, b"\xfa", 1000.2)
    assert w.dropped_after_error == 1
    rec = read_recording(path)
    assert rec.truncated and rec.raw[PORT][0][1] == b"\xfa" * 100


def test_sample_json_round_trip_keeps_every_field():
    from imurig.drivers.sample import FLAG_GAP_BEFORE, Sample

    s = Sample("imu", 1.25, gyro_rad_s=(0.1, -0.2, 0.3), accel_m_s2=(0.0, 0.0, 9.81), mag=(20.0, 1.0, -40.0),
               mag_unit="uT", quat_wxyz=(1.0, 0.0, 0.0, 0.0), delta_q_wxyz=(1.0, 1e-4, 0.0, 0.0),
               delta_theta_rad=(1e-3, 0.0, 0.0), delta_t_s=0.01, counter=70000, flags=FLAG_GAP_BEFORE)
    obj = json.loads(json.dumps(sample_to_json(s)))
    check_json_schema(obj, SAMPLE_SCHEMA)
    assert sample_from_json("imu", obj) == s
    assert sample_from_json("imu", {"gyro_rad_s": [1, 2, 3]}) is None


def test_nan_in_a_sample_is_written_as_json_null(tmp_path):
    import math

    from imurig.drivers.sample import Sample

    path = tmp_path / "nan.mcap"
    with RecordingWriter(path) as w:
        w.write_decoded(Sample("imu", 0.5, gyro_rad_s=(0.1, math.nan, math.inf)), 1.0)
    (_, obj), = read_recording(path).samples["imu"]
    assert obj["gyro_rad_s"] == [0.1, None, None]
    check_json_schema(obj, SAMPLE_SCHEMA)
    back = sample_from_json("imu", obj)
    assert back.gyro_rad_s[0] == 0.1 and math.isnan(back.gyro_rad_s[1]) and math.isnan(back.gyro_rad_s[2])


_FLOATS = st.floats(allow_nan=True, allow_infinity=True) | st.integers(-3, 3) | st.sampled_from([0.0, -0.0, 1e-300])


def _vectors(n):
    return st.none() | st.tuples(*[_FLOATS] * n)


@settings(max_examples=300, deadline=None, derandomize=True)
@given(t_s=_FLOATS, gyro=_vectors(3), accel=_vectors(3), mag=_vectors(3), unit=st.sampled_from(["", "uT", "é\"x"]),
       quat=_vectors(4), delta_q=_vectors(4), delta_theta=_vectors(3), delta_t=st.none() | _FLOATS,
       counter=st.none() | st.integers(-1, 1 << 40), flags=st.integers(0, 255))
def test_a_samples_message_is_the_text_json_writes(t_s, gyro, accel, mag, unit, quat, delta_q, delta_theta, delta_t,
                                                    counter, flags):
    """The fast text of a sample (what the live readers record) is byte for byte what Python's json module writes
    for its JSON object, non-finite values as null: for every field present or not, ints where floats go too."""
    from imurig.drivers.sample import Sample

    s = Sample("imu", t_s, gyro_rad_s=gyro, accel_m_s2=accel, mag=mag, mag_unit=unit if mag is not None else "",
               quat_wxyz=quat, delta_q_wxyz=delta_q, delta_theta_rad=delta_theta, delta_t_s=delta_t, counter=counter,
               flags=flags)

    def null(v):
        return None if isinstance(v, float) and not math.isfinite(v) else v

    obj = {k: [null(x) for x in v] if isinstance(v, list) else null(v) for k, v in sample_to_json(s).items()}
    assert sample_json_bytes(s) == json.dumps(obj, allow_nan=False).encode()


def test_a_reads_samples_written_at_once_are_what_one_call_each_writes(tmp_path):
    """write_decoded_samples (one lock for a read's samples) and write_sample per sample make the same messages:
    real samples (the bundled log decoded), the same payload bytes, log times (from the first) and order, read back
    by the official mcap reader."""
    from mcap.reader import make_reader

    decoder = make_decoder("xsens", sensor_id="imu")
    reads = [(t, decoder.feed(data, t)) for t, data in bundled_chunks()[:300]]
    assert sum(len(samples) for _, samples in reads) > 250
    paths = tmp_path / "batch.mcap", tmp_path / "each.mcap"
    with RecordingWriter(paths[0]) as batch, RecordingWriter(paths[1]) as each:
        for t, samples in reads:
            batch.write_decoded_samples("imu", samples, 1000.0 + t)
            for sample in samples:
                each.write_sample("imu", sample_to_json(sample), 1000.0 + t)
    messages = []
    for path in paths:
        with open(path, "rb") as f:
            read = [(ch.topic, m.log_time, m.sequence, m.data)
                    for _, ch, m in make_reader(f).iter_messages(log_time_order=False)]
        # log times from each file's first message: each writer has its own wall-clock offset
        messages.append([(topic, t - read[0][1], seq, data) for topic, t, seq, data in read])
    assert messages[0] == messages[1] and len(messages[0]) == sum(len(samples) for _, samples in reads)


def test_unreadable_rig_file_names_it(tmp_path):
    with pytest.raises(InputError, match="nope.toml: cannot read the rig file"):
        session_metadata(rig_path=tmp_path / "nope.toml")


def test_protocol_of_each_port(tmp_path):
    path = tmp_path / "ports.mcap"
    meta = {"ports": "/dev/ttyUSB0,/dev/ttyUSB1", "protocol": "xsens,witmotion"}
    with RecordingWriter(path, metadata=meta, flush_thread=False) as w:
        w.write_raw("/dev/ttyUSB0", b"a", 1.0)
        w.write_raw("/dev/ttyUSB1", b"b", 1.0)
        w.write_raw("/dev/ttyUSB2", b"c", 1.0)
        w.write_event("open", 1.0, port="/dev/ttyUSB2", protocol="vectornav")
    rec = read_recording(path)
    assert sorted(rec.raw) == ["dev/ttyUSB0", "dev/ttyUSB1", "dev/ttyUSB2"]
    assert [rec.protocol_for(p) for p in sorted(rec.raw)] == ["xsens", "witmotion", "vectornav"]
    assert rec.protocol_for("/dev/ttyUSB1") == "witmotion"          # a port as the user writes it
    from imurig.drivers.capture import channel_protocols

    assert channel_protocols(rec) == {"dev/ttyUSB0": "xsens", "dev/ttyUSB1": "witmotion", "dev/ttyUSB2": "vectornav"}


@pytest.mark.parametrize("meta, expected", [
    ({"protocol": "xsens"}, {"a": "xsens", "b": "xsens"}),                   # one protocol for every port
    ({"protocol": "xsens,xsens", "ports": "a"}, {"a": "xsens", "b": "xsens"}),   # the same name twice is one
    ({"protocol": "xsens,witmotion", "port": "b,a"}, {"a": "witmotion", "b": "xsens"}),
    ({"protocol": "xsens,witmotion", "ports": "c,d"}, {"a": None, "b": None}),   # two names, no match: unknown
    ({"protocol:b": "csv", "protocol": "xsens"}, {"a": "xsens", "b": "csv"}),
    ({}, {"a": None, "b": None}),
])
def test_protocol_from_the_metadata(tmp_path, meta, expected):
    path = tmp_path / "m.mcap"
    with RecordingWriter(path, metadata=meta, flush_thread=False) as w:
        w.write_raw("a", b"1", 1.0)
        w.write_raw("b", b"2", 1.0)
    rec = read_recording(path)
    assert {p: rec.protocol_for(p) for p in rec.raw} == expected


def test_events_do_not_force_a_chunk_each_without_the_flush_thread(tmp_path):
    """A conversion (no flush thread, no flush interval) writes 500 events into a few chunks, not one chunk each."""
    from mcap.reader import make_reader

    path = tmp_path / "events.mcap"
    with RecordingWriter(path, flush_thread=False, flush_interval_s=float("inf")) as w:
        for i in range(500):
            w.write_event_log_time("mark", 1_000_000_000 + i * 1000, index=i)
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary.statistics.message_count == 500
    assert 1 <= len(summary.chunk_indexes) <= 2
    rec = read_recording(path)
    assert not rec.truncated and [e["index"] for _, e in rec.events] == list(range(500))


def test_an_event_is_with_the_os_when_write_event_returns(tmp_path):
    """With the flush thread, an event is on its way to the disk when write_event returns, even when the flush
    interval is long (the thread is woken for it), and raw reads written before it go with it."""
    path = tmp_path / "live.mcap"
    w = RecordingWriter(path, flush_interval_s=30.0)
    try:
        for k in range(5):
            w.write_raw(PORT, b"\xfa\xff\x36" * (k + 1), 1.0 + k)
            w.write_event("mark", 1.0 + k, index=k)
            rec = read_recording(path)
            assert [e["index"] for _, e in rec.events] == list(range(k + 1))
            assert len(rec.raw[PORT]) == k + 1
    finally:
        w.close()
    assert len(read_recording(path).events) == 5


def test_a_replay_read_keeps_the_raw_reads_and_events_only():
    """``keep_decoded=False`` (replay, decode) gives the same raw reads and events as a full read, and counts the
    decoded copies without keeping them."""
    full = read_recording(BUNDLED_LOG)
    lean = read_recording(BUNDLED_LOG, keep_decoded=False)
    assert lean.raw == full.raw and lean.events == full.events
    assert not lean.other and not lean.samples and full.other
    kept = sum(len(v) for v in full.other.values()) + sum(len(v) for v in full.samples.values())
    assert lean.other_messages == kept
