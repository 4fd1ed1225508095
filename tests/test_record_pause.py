"""Pausing and resuming a live recording at the source (the ``r`` key): the reads while paused are not written,
the samples still reach the view, and two events say where the hole in the recording is."""
from __future__ import annotations

from _serial_helpers import broad_chunks, wait_until
from imurig.drivers.pty_feeder import PtyFeeder
from imurig.drivers.recording import RecordingWriter, read_recording
from imurig.drivers.serial_source import SerialSource
from imurig.drivers.xsens import XsensDecoder


def test_a_paused_recording_skips_the_reads_and_says_where(tmp_path):
    feeder = PtyFeeder(broad_chunks(300, start=3000), speed=2.0)
    out = tmp_path / "paused.mcap"
    writer = RecordingWriter(out)
    src = SerialSource(feeder.port_path, 115200, "xsens", sensor_id="imu", recorder=writer).start()
    assert not src.resume_recording()                           # not paused: nothing to resume
    feeder.start()
    got = []
    try:
        assert wait_until(lambda: (got.extend(src.drain()), len(got) > 100)[1])
        assert src.pause_recording() and src.status.record_paused
        assert not src.pause_recording()                        # already paused
        at_pause = len(got)
        assert wait_until(lambda: (got.extend(src.drain()), len(got) > at_pause + 200)[1])   # the view goes on
        assert src.resume_recording() and not src.status.record_paused
        assert feeder.done.wait(15.0)
        assert wait_until(lambda: src.status.bytes_in == len(feeder.written_bytes()))
    finally:
        src.stop()
        feeder.close()
        writer.close()
    got.extend(src.drain())
    rec = read_recording(out)
    kinds = [e["event"] for _, e in rec.events]
    assert kinds.count("record_paused") == 1 and kinds.count("record_resumed") == 1
    paused_ns = next(t for t, e in rec.events if e["event"] == "record_paused")
    resumed_ns = next(t for t, e in rec.events if e["event"] == "record_resumed")
    assert resumed_ns > paused_ns
    reads = rec.raw[feeder.port_path.strip("/")]
    assert not any(paused_ns < t < resumed_ns for t, _ in reads)          # the hole
    assert any(t < paused_ns for t, _ in reads) and any(t > resumed_ns for t, _ in reads)
    # Everything read was decoded and queued; what was recorded is all of it less the hole, and decodes to the
    # samples of the recorded reads (the JSON copies skip the hole too).
    written = feeder.written_bytes()
    recorded = b"".join(d for _, d in reads)
    assert len(got) == len(XsensDecoder().feed(written, 0.0)) and len(recorded) < len(written) - 5000
    assert len(rec.samples["imu"]) < len(got) - 200
    samples_in_hole = [t for t, _ in rec.samples["imu"] if paused_ns < t < resumed_ns]
    assert not samples_in_hole
