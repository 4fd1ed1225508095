"""`imurig record` with --baud/--protocol auto keeps the bytes it detected on: the port detection opened is read on
(no reopen), the detection reads are recorded with their receive times and decoded; a port that vanishes while
being detected is waited for; and the messages around it (one line when nothing arrives, "closed" at the end of
--duration, the protocol the bytes look like)."""
from __future__ import annotations

import subprocess
import sys
import threading

from _serial_helpers import FAST_BACKOFF, broad_chunks, wait_until
from conftest import ROOT
from imurig.drivers.pty_feeder import PtyFeeder
from imurig.drivers.recording import read_recording
from imurig.drivers.serial_source import SerialSource
from imurig.drivers.xsens import XsensDecoder


def _record(*args, timeout=60):
    return subprocess.Popen([sys.executable, "-m", "imurig.cli", "record", *args], cwd=ROOT,
                            stderr=subprocess.PIPE, text=True)


def _run_on_fed_port(tmp_path, command: list[str], out, timeout_s: float):
    """Run ``imurig COMMAND`` (with ``{port}`` in it) on a pty fed Xsens at its recorded pace from the moment the
    port is opened; check that the recording ``out`` holds every byte sent, from the first, in one open, and that
    every frame decodes (no gap, no checksum error from a cut frame). Returns ``(recording, stderr)``."""
    link = tmp_path / "ttyIMU"
    feeder = PtyFeeder(broad_chunks(300), link=link, settle_s=0.0)     # starts when the port is opened
    feeder.start()
    proc = subprocess.Popen([sys.executable, "-m", "imurig.cli", *[a.format(port=link) for a in command]], cwd=ROOT,
                            stderr=subprocess.PIPE, text=True)
    try:
        _, stderr = proc.communicate(timeout=timeout_s)
    finally:
        if proc.poll() is None:
            proc.kill()
        feeder.close()
    assert proc.returncode == 0, stderr
    rec = read_recording(out)
    raw = b"".join(d for _, d in rec.raw[str(link).strip("/")])
    assert len(raw) > 20000 and feeder.written_bytes().startswith(raw)      # nothing before the first read lost
    kinds = [e["event"] for _, e in rec.events]
    assert kinds.count("open") == 1 and "gap" not in kinds and "detected" in kinds, kinds
    dec = XsensDecoder()
    expected = dec.feed(raw, 0.0) + dec.flush()
    if command[0] == "live":        # imurig live records no JSON copy of each sample (issue 29): the raw reads do
        assert not rec.samples
        counters = [s.counter for s in expected]
    else:
        counters = [s["counter"] for _, s in rec.samples["ttyIMU"]]
        assert counters == [s.counter for s in expected]
    assert counters == list(range(counters[0], counters[-1] + 1))
    assert dec.stats.checksum_errors == 0 and dec.stats.gaps == 0
    assert stderr.count("valid xsens frames at 115200 baud") == 1, stderr
    return rec, stderr


def test_auto_detection_keeps_every_byte_from_the_first_and_opens_once(tmp_path):
    """`imurig record` with --baud/--protocol auto: the recording's bytes are everything sent, from the first byte,
    in one open; every frame decodes."""
    out = tmp_path / "r.mcap"
    _, stderr = _run_on_fed_port(tmp_path, ["record", "--port", "{port}", "-o", str(out), "--duration", "2.5",
                                            "--quiet"], out, timeout_s=60)
    summary = [line for line in stderr.splitlines() if " samples (" in line]
    assert "0 checksum errors" in summary[0] and "0 gaps" in summary[0]
    assert " closed: " in summary[0] and "disconnected" not in stderr       # a normal end of --duration


def test_a_port_that_vanishes_while_detected_is_waited_for(tmp_path):
    """The cable is pulled during the 0.5 s protocol detection and plugged back 0.6 s later: record says so,
    waits, detects again and records (it used to exit)."""
    link = tmp_path / "ttyIMU"
    feeder = PtyFeeder(broad_chunks(400), link=link, settle_s=0.0)
    feeder.start()
    out = tmp_path / "r.mcap"
    proc = _record("--port", str(link), "--baud", "115200", "-o", str(out), "--duration", "2", "--quiet")

    def pull_and_replug():
        if wait_until(lambda: len(feeder.written) >= 3, timeout_s=30):
            feeder.unplug()
            threading.Event().wait(0.6)
            feeder.replug()

    puller = threading.Thread(target=pull_and_replug, daemon=True)
    puller.start()
    try:
        _, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
        puller.join()
        feeder.close()
    assert proc.returncode == 0, stderr
    assert "lost while detecting" in stderr and "waiting for it to come back" in stderr
    rec = read_recording(out)
    assert rec.metadata["protocol"] == "xsens" and len(rec.samples["ttyIMU"]) > 50


def test_no_bytes_is_said_once(tmp_path):
    feeder = PtyFeeder([], wait_for_reader=False)
    try:
        proc = _record("--port", feeder.port_path, "-o", str(tmp_path / "r.mcap"), "--quiet")
        _, stderr = proc.communicate(timeout=60)
    finally:
        feeder.close()
    assert proc.returncode == 1
    assert stderr.count("no bytes arrived at any rate") == 1, stderr
    assert not (tmp_path / "r.mcap").exists()


def test_wrong_protocol_live_suggests_the_one_the_bytes_look_like():
    """Xsens bytes read as WitMotion: the no-frames message names xsens, as ``imurig decode`` does."""
    feeder = PtyFeeder(broad_chunks(200), wait_for_reader=True, settle_s=0.0)
    src = SerialSource(feeder.port_path, 115200, "witmotion", sensor_id="imu", **FAST_BACKOFF)
    try:
        src.start()
        feeder.start()
        event = src.wait_for_event("no_frames", 20.0)
    finally:
        src.stop()
        feeder.close()
    assert event is not None
    assert "the bytes look like xsens" in event.text, event.text
    assert "give protocol xsens" in src.status.last_error[:60]          # what the HUD shows of it


def test_live_auto_detection_keeps_every_byte_and_opens_once(tmp_path):
    """`imurig live` detects as record does: the recording of an offscreen live run holds every byte sent from the
    first, in one open, and every frame decodes (it used to detect, close, and reopen the port: a hole at the
    start, and a frame cut at the reopen)."""
    out = tmp_path / "live.mcap"
    _run_on_fed_port(tmp_path, ["live", "--port", "{port}", "-o", str(out), "--screenshot",
                                str(tmp_path / "live.png"), "--duration", "2.5"], out, timeout_s=120)
