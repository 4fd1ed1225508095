"""The live serial path end to end through real pyserial on pty pairs: recorded pace, unplug/replug, the record
and devices commands, baud detection, device configuration."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from _serial_helpers import (FAST_BACKOFF, broad_chunks, recorded_bytes, reference_samples, wait_until,
                             without_gap_flag)
from conftest import ROOT, run_cli
from imurig.drivers.ports import PortInfo, list_ports
from imurig.drivers.pty_feeder import PtyFeeder
from imurig.drivers.recording import RecordingWriter, read_recording
from imurig.drivers.sample import FLAG_GAP_BEFORE
from imurig.drivers.serial_source import SerialSource, detect_baud
from imurig.drivers.xsens import GO_TO_MEASUREMENT


def test_end_to_end_recorded_pace_unplug_replug(tmp_path):
    """A slice of the bundled recording at its recorded pace; the cable is pulled mid-stream and plugged back.
    Every sample that reached the port before and after is delivered, the gap is flagged and reported, and the
    recording holds every byte that arrived, one message per read."""
    chunks = broad_chunks(120)                      # 1.9 s of BROAD trial 07, 16 ms reads
    link = tmp_path / "ttyIMU"
    out = tmp_path / "session.mcap"
    feeder = PtyFeeder(chunks, speed=1.0, link=link)
    with RecordingWriter(out) as writer:
        src = SerialSource(str(link), 115200, "xsens", sensor_id="imu", recorder=writer, **FAST_BACKOFF)
        src.start()
        feeder.start()
        try:
            assert wait_until(lambda: len(feeder.written) >= 40)
            feeder.unplug()
            assert src.wait_for_event("error", 5.0) is not None
            time.sleep(0.1)                          # the cable stays out for a while: the device keeps sending
            feeder.replug()
            assert src.wait_for_event("reconnect", 5.0) is not None
            assert feeder.done.wait(10.0)
            assert wait_until(lambda: src.status.bytes_in == len(feeder.written_bytes()))
        finally:
            src.stop()
            feeder.close()
    got = src.drain()
    segments = feeder.written_segments()
    assert len(segments) == 2 and feeder.dropped_chunks > 0
    expected = reference_samples(segments, "imu")
    assert len(expected) > 0.5 * len(reference_samples([chunks], "imu"))     # most of the stream got through
    assert without_gap_flag(got) == without_gap_flag(expected)
    n_before = len(reference_samples(segments[:1], "imu"))
    assert got[n_before].flags & FLAG_GAP_BEFORE                     # the first sample after the replug
    assert got[n_before].counter > got[n_before - 1].counter + 1      # the device counted on while unplugged
    kinds = [e.kind for e in src.events]
    assert kinds[:2] == ["open", "error"] and "gap" in kinds and kinds[-1] == "close"
    assert src.status.reconnects == 1
    reads = recorded_bytes(out, str(link))
    assert b"".join(reads) == feeder.written_bytes()
    assert len(reads) == src.status.reads
    rec = read_recording(out)
    recorded_events = [e["event"] for _, e in rec.events]
    assert recorded_events == kinds
    assert len(rec.samples["imu"]) == len(got)
    assert [s["counter"] for _, s in rec.samples["imu"]] == [s.counter for s in got]


def test_status_while_streaming_and_rate_estimate():
    """The status snapshot counts reads, bytes and samples, and estimates the arrival rate."""
    feeder = PtyFeeder(broad_chunks(90), speed=1.0)
    with SerialSource(feeder.port_path, 115200, "xsens") as src:
        feeder.start()
        assert feeder.done.wait(10.0)
        assert wait_until(lambda: src.status.bytes_in == len(feeder.written_bytes()))
        status = src.status
        drained = src.drain()
    feeder.close()
    assert status.connected and not status.stale
    assert status.samples == len(drained) == len(reference_samples([feeder.written], "x"))
    assert status.checksum_errors == 0 and status.queue_dropped == 0
    # The bundled recording is paced by its 115200-baud line (≈3 frames every 16 ms), slower than BROAD's 285.7 Hz
    # device clock: the host-side estimate must follow the pace the samples really arrived at over its last ~1 s.
    t_end = feeder.write_times[-1]
    recent = [(t, len(d)) for t, (_, d) in zip(feeder.write_times, feeder.written) if t > t_end - 1.0]
    bytes_per_sample = len(feeder.written_bytes()) / status.samples
    pace_hz = sum(n for _, n in recent[1:]) / bytes_per_sample / (recent[-1][0] - recent[0][0])
    assert status.sample_rate_hz == pytest.approx(pace_hz, rel=0.15)
    assert status.baud == 115200 and status.protocol == "xsens"


def test_configure_sends_go_to_measurement():
    feeder = PtyFeeder([], wait_for_reader=False)
    with SerialSource(feeder.port_path, 115200, "xsens", configure=True) as src:
        assert feeder.read_from_reader(timeout_s=2.0) == GO_TO_MEASUREMENT
        assert "configure" in [e.kind for e in src.events]
    feeder.close()


def test_detect_baud_finds_the_device_rate():
    """The simulated device sends at 460800; at other rates the reader gets UART garbage."""
    feeder = PtyFeeder(broad_chunks(400), device_baud=460800, wait_for_reader=False).start()
    try:
        found = detect_baud(feeder.port_path, "xsens", listen_s=0.25)
    finally:
        feeder.close()
    assert found.baud == 460800 and found.protocol == "xsens"
    assert found.frames_by_baud[115200] == 0 and found.bytes_by_baud[115200] > 0
    assert "460800" in found.note


def test_source_with_auto_baud_decodes_valid_samples():
    feeder = PtyFeeder(broad_chunks(400), device_baud=230400, wait_for_reader=False).start()
    try:
        with SerialSource(feeder.port_path, "auto", "xsens") as src:
            assert wait_until(lambda: src.status.samples > 30)
            samples = src.drain()
            assert src.baud == 230400 and src.events[0].kind == "detected"
    finally:
        feeder.close()
    counters = [s.counter for s in samples]
    assert counters == list(range(counters[0], counters[0] + len(counters)))   # no frame lost once at the rate


def test_source_with_auto_baud_and_auto_protocol():
    """Nothing given but the port: the rate and the protocol are both found from the bytes (drivers.detect)."""
    feeder = PtyFeeder(broad_chunks(400), device_baud=921600, wait_for_reader=False).start()
    try:
        with SerialSource(feeder.port_path, "auto", "auto") as src:
            assert wait_until(lambda: src.status.samples > 30)
            assert (src.baud, src.protocol) == (921600, "xsens")
            assert src.detection.frames_by_baud[115200] == 0
    finally:
        feeder.close()


def test_record_command_two_ports_in_one_file(tmp_path):
    feeders = [PtyFeeder(broad_chunks(200, start=500 * i), speed=2.0, link=tmp_path / f"ttyIMU{i}")
               for i in range(2)]
    for f in feeders:
        f.start()
    out = tmp_path / "two.mcap"
    try:
        proc = run_cli("record", "--port", feeders[0].port_path, "--port", feeders[1].port_path, "--baud", "115200",
                       "--protocol", "xsens", "-o", str(out), "--duration", "1.5", "--quiet")
    finally:
        for f in feeders:
            f.close()
    rec = read_recording(out)
    assert not rec.truncated and set(rec.samples) == {"ttyIMU0", "ttyIMU1"}
    for i, f in enumerate(feeders):
        raw = b"".join(d for _, d in rec.raw[f.port_path.strip("/")])
        assert raw and raw in f.written_bytes()
        counters = [s["counter"] for _, s in rec.samples[f"ttyIMU{i}"]]
        assert counters == list(range(counters[0], counters[0] + len(counters)))
    opens = [e["port"] for _, e in rec.events if e["event"] == "open"]
    assert sorted(opens) == sorted(f.port_path for f in feeders)
    assert proc.stderr.count("recording closed (duration)") == 1


def _record_cmd(*args):
    env = dict(os.environ)
    return [sys.executable, "-m", "imurig.cli", "record", *args], env


def test_record_command_ctrl_c_closes_the_file(tmp_path):
    """`imurig record` runs until Ctrl-C (SIGINT), then closes the file with its footer and exits 130; the recording
    holds every byte, the open event with baud and protocol, the samples and the metadata. (tests/test_stop_signals.py
    does this with SIGINT inherited as ignored, at random moments, under load.)"""
    link = tmp_path / "ttyIMU"
    feeder = PtyFeeder(broad_chunks(400), speed=2.0, link=link)    # starts sending once the port is opened
    feeder.start()
    out = tmp_path / "r.mcap"
    cmd, env = _record_cmd("--port", str(link), "--baud", "115200", "--protocol", "xsens", "-o", str(out))
    proc = subprocess.Popen(cmd, env=env, cwd=ROOT, stderr=subprocess.PIPE, text=True)
    try:
        assert wait_until(lambda: len(feeder.written) >= 100, timeout_s=15)
        proc.send_signal(signal.SIGINT)
        _, stderr = proc.communicate(timeout=15)
    finally:
        if proc.poll() is None:
            proc.kill()
        feeder.close()
    assert proc.returncode == 130, stderr             # 128 + SIGINT: the file is closed, as for SIGTERM (143)
    assert "recording closed (SIGINT)" in stderr
    rec = read_recording(out)
    assert not rec.truncated
    opened = rec.events[0][1]
    assert opened["event"] == "open" and opened["baud"] == 115200 and opened["protocol"] == "xsens"
    assert rec.events[-1][1]["event"] == "close"
    assert rec.metadata["command_line"].startswith("imurig record --port")
    assert rec.metadata["imurig_version"] and rec.metadata["host"]
    raw = b"".join(d for _, d in rec.raw[str(link).strip("/")])
    sent = feeder.written_bytes()
    # pyserial flushes the input queue when it opens the port, so a few bytes sent just before may never arrive;
    # from the first read on, the recording is an unbroken run of what was sent.
    assert len(raw) >= len(b"".join(d for _, d in feeder.written[:50])) and raw in sent
    decoded = reference_samples([[(0.0, raw)]], "ttyIMU")
    counters = [s["counter"] for _, s in rec.samples["ttyIMU"]]
    assert counters == [s.counter for s in decoded]
    assert counters == list(range(counters[0], counters[0] + len(counters)))


def test_record_command_duration_auto_and_unplug_without_reconnect(tmp_path):
    """--baud auto reports what it found; with --no-reconnect a lost port ends the recording with exit 1 and a
    one-line message, and the file is still closed properly."""
    link = tmp_path / "ttyIMU"
    feeder = PtyFeeder(broad_chunks(600), speed=1.0, link=link, wait_for_reader=False, device_baud=115200)
    feeder.start()
    out = tmp_path / "r.mcap"
    cmd, env = _record_cmd("--port", str(link), "-o", str(out), "--no-reconnect", "--duration", "30")
    proc = subprocess.Popen(cmd, env=env, cwd=ROOT, stderr=subprocess.PIPE, text=True)
    try:
        assert wait_until(lambda: out.exists() and out.stat().st_size > 5000, timeout_s=15)
        feeder.unplug()
        _, stderr = proc.communicate(timeout=15)
    finally:
        if proc.poll() is None:
            proc.kill()
        feeder.close()
    assert proc.returncode == 1, stderr
    assert "valid xsens frames at 115200 baud" in stderr
    last = stderr.strip().splitlines()[-1]
    assert last.startswith("imurig record: error:") and "--no-reconnect" in last
    rec = read_recording(out)
    assert not rec.truncated
    kinds = [e["event"] for _, e in rec.events]
    assert kinds[:2] == ["detected", "open"] and kinds[-2:] == ["error", "close"]
    assert not rec.notes, rec.notes          # the detected event is in log-time order: no "chunks swapped?" note
    assert rec.events[0][1]["baud"] == 115200 and rec.events[0][1]["frames_by_baud"]["115200"] > 0


def test_record_command_wrong_baud_suggests_the_right_one(tmp_path):
    """Recorded at 115200 from a 460800 device: the bytes are kept, the wrong rate is reported while recording,
    and at the end the command tries the other rates and names the one that works."""
    feeder = PtyFeeder(broad_chunks(600), speed=1.0, device_baud=460800, wait_for_reader=False)
    feeder.start()
    out = tmp_path / "r.mcap"
    try:
        proc = run_cli("record", "--port", feeder.port_path, "--baud", "115200", "--protocol", "xsens",
                       "-o", str(out), "--duration", "1.5")
    finally:
        feeder.close()
    assert "wrong baud rate or protocol? try baud auto" in proc.stderr
    assert "no valid xsens frame at 115200 baud, but" in proc.stderr and "use --baud 460800" in proc.stderr
    rec = read_recording(out)
    assert sum(len(d) for _, d in rec.raw[feeder.port_path.strip("/")]) > 4096 and not rec.samples


@pytest.mark.parametrize("args, message", [
    (("--port", "/dev/ttyNOPE0", "--baud", "115200", "--protocol", "xsens"), "/dev/ttyNOPE0: no such serial port"),
    (("--port", "/dev/ttyNOPE0"), "/dev/ttyNOPE0: no such serial port"),
    (("--port", "/dev/ttyNOPE0", "--baud", "fast"), "--baud takes a positive rate"),
])
def test_record_command_user_errors(tmp_path, args, message):
    proc = run_cli("record", *args, "-o", str(tmp_path / "x.mcap"), check=False)
    assert proc.returncode == 1
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0] and "Traceback" not in proc.stderr


def test_record_command_keeps_an_existing_recording(tmp_path):
    out = tmp_path / "session.mcap"
    out.write_bytes(b"an earlier session")
    proc = run_cli("record", "--port", "/dev/ttyNOPE0", "-o", str(out), check=False)
    assert proc.returncode == 1 and "already exists; give another -o, or --overwrite" in proc.stderr
    assert out.read_bytes() == b"an earlier session"


def test_devices_command_lists_what_pyserial_sees():
    proc = run_cli("devices", "--json")
    listed = [json.loads(line) for line in proc.stdout.splitlines()]
    assert [p["device"] for p in listed] == [p.device for p in list_ports()]
    table = run_cli("devices")
    if listed:
        assert table.stdout.splitlines()[0].split()[:3] == ["device", "usb", "id"]


def test_port_info_usb_id_format():
    info = PortInfo("/dev/ttyUSB0", vid=0x0403, pid=0x6001, serial_number="A10K5Q3B")
    assert info.usb_id == "0403:6001"
    assert info.as_event_fields() == {"usb_id": "0403:6001", "serial_number": "A10K5Q3B"}
    assert PortInfo("/dev/ttyS0").usb_id == ""


def test_bytes_queued_before_open_are_kept():
    """pyserial flushes the port's input queue when it opens it; the source must not: bytes the device sent before
    (or while) the port was opened are data that arrived, and belong in the stream and the recording."""
    frames = b"".join(d for _, d in broad_chunks(40))
    feeder = PtyFeeder([], wait_for_reader=False)
    try:
        os.write(feeder._master, frames)                 # queued in the kernel before anyone opens the slave
        src = SerialSource(feeder.port_path, 115200, "xsens", sensor_id="imu").start()
        try:
            assert wait_until(lambda: src.status.bytes_in == len(frames), timeout_s=5.0), src.status
        finally:
            src.stop()
        got = src.drain()
        assert got == reference_samples([[(0.0, frames)]], "imu")
        assert len(got) > 100
    finally:
        feeder.close()


def test_a_forked_child_holding_the_slave_for_a_moment_is_not_a_reader():
    """A child forked to start the reader (``subprocess`` does this) holds a copy of every descriptor, the slave's
    too, until it closes them: the feeder must not take that moment for a reader that opened the port (a test
    started its feed ~2 s early that way). A real open of the slave is one, and stays one."""
    feeder = PtyFeeder([], speed=0)
    try:
        pid = os.fork()
        if pid == 0:                      # the child: hold the copies 10 ms, then go (no Python clean-up)
            time.sleep(0.01)
            os._exit(0)
        try:
            assert not feeder.reader_attached(recheck_s=0.2)     # (a long second look: robust on a busy machine)
        finally:
            os.waitpid(pid, 0)
        fd = os.open(feeder.port_path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        try:
            assert feeder.reader_attached()
        finally:
            os.close(fd)
        assert not feeder.reader_attached()
    finally:
        feeder.close()
