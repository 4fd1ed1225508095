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
from drivers.ports import PortInfo, list_ports
from drivers.pty_feeder import PtyFeeder
from drivers.recording import RecordingWriter, read_recording
from drivers.sample import FLAG_GAP_BEFORE
from drivers.serial_source import SerialSource, detect_baud
from drivers.xsens import GO_TO_MEASUREMENT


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
    assert len(expected) > 300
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
    # device clock: the host-side estimate must follow the pace the samples really arrived at.
    pace_hz = status.samples / (feeder.written[-1][0] - feeder.written[0][0])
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


def _record_cmd(*args):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return [sys.executable, "-m", "imurig", "record", *args], env


def test_record_command_ctrl_c_closes_the_file(tmp_path):
    """`imurig record` runs until Ctrl-C (SIGINT), then closes the file with its footer; the recording holds every
    byte, the open event with baud and protocol, the samples and the metadata."""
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
    assert proc.returncode == 0, stderr
    assert "recording closed (Ctrl-C)" in stderr
    rec = read_recording(out)
    assert not rec.truncated
    opened = rec.events[0][1]
    assert opened["event"] == "open" and opened["baud"] == 115200 and opened["protocol"] == "xsens"
    assert rec.events[-1][1]["event"] == "close"
    assert rec.metadata["command_line"].startswith("imurig record --port")
    assert rec.metadata["imurig_version"] and rec.metadata["host"]
    raw = b"".join(d for _, d in rec.raw[str(link).strip("/")])
    sent = feeder.written_bytes()
    assert len(raw) >= len(b"".join(d for _, d in feeder.written[:100])) and sent.startswith(raw)
    decoded = reference_samples([[(0.0, raw)]], "ttyIMU")
    assert [s["counter"] for _, s in rec.samples["ttyIMU"]] == [s.counter for s in decoded]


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
    assert [e["event"] for _, e in rec.events][-2:] == ["error", "close"]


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
