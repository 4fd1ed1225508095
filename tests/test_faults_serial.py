"""Fault injection through the real pyserial path (pty pairs): unplug/replug cycles, garbage bursts, a device
that stops sending, a wrong baud rate, frames split at every position, a busy port, permission denied, a missing
port, and a sample queue nobody drains. The source keeps running or stops with a clear message; every valid
sample is kept; every gap is reported; the recording holds every byte that arrived."""
from __future__ import annotations

import errno
import os
import random
import subprocess
import sys

import pytest

from _serial_helpers import (FAST_BACKOFF, broad_chunks, recorded_bytes, reference_samples, wait_until,
                             without_gap_flag)
from conftest import DATA, ROOT
from drivers.pty_feeder import PtyFeeder, uart_resample
from drivers.recording import RecordingWriter
from drivers.sample import FLAG_GAP_BEFORE
from drivers.serial_source import SerialSource, open_error
from drivers.xsens import XsensDecoder
from imurig.errors import InputError

XSENS = DATA / "xsens"


def _frames(n: int) -> list[bytes]:
    """``n`` whole Xbus messages cut from the bundled recording's bytes (real MTData2 as the device sends it)."""
    stream = b"".join(d for _, d in broad_chunks(n // 2 + 4))
    start = stream.index(b"\xfa\xff\x36")
    out, pos = [], start
    while len(out) < n:
        length = stream[pos + 3]
        out.append(stream[pos:pos + 4 + length + 1])
        pos += 4 + length + 1
    assert all(sum(f[1:]) & 0xFF == 0 for f in out)
    return out


def test_repeated_unplug_replug(tmp_path):
    """Five unplug/replug cycles at the recorded pace: five reconnects, five flagged gaps, every sample that reached
    the port delivered, every byte in the recording."""
    link = tmp_path / "ttyIMU"
    out = tmp_path / "r.mcap"
    feeder = PtyFeeder(broad_chunks(150), speed=2.0, link=link)
    with RecordingWriter(out) as writer:
        src = SerialSource(str(link), 115200, "xsens", sensor_id="imu", recorder=writer, **FAST_BACKOFF).start()
        feeder.start()
        try:
            for cycle in range(5):
                assert wait_until(lambda: len(feeder.written) >= 10 * (cycle + 1))
                feeder.unplug()
                assert src.wait_for_event("error", 5.0, after=cycle) is not None
                feeder.replug()
                assert src.wait_for_event("reconnect", 5.0, after=cycle) is not None
            assert feeder.done.wait(15.0)
            assert wait_until(lambda: src.status.bytes_in == len(feeder.written_bytes()))
        finally:
            src.stop()
            feeder.close()
    got = src.drain()
    segments = feeder.written_segments()
    assert len(segments) == 6
    assert without_gap_flag(got) == without_gap_flag(reference_samples(segments, "imu"))
    starts = [e.fields["counter"] for e in src.events if e.kind == "gap"]
    assert len(starts) == 5 and src.status.reconnects == 5
    flagged = [s.counter for s in got if s.flags & FLAG_GAP_BEFORE]
    assert set(starts) <= set(flagged)
    assert b"".join(recorded_bytes(out, str(link))) == feeder.written_bytes()


def test_garbage_bursts_keep_every_valid_sample(tmp_path):
    """Random bursts (no preamble byte in them, so they cannot hide a frame) and the real fake-header/truncated
    garbage of the Xsens test capture, between real frames: every valid frame is decoded, the garbage counted."""
    rng = random.Random(7)
    frames = _frames(60)
    resync = (XSENS / "resync_test_garbage_prefix.bin").read_bytes()
    stream = bytearray()
    clean = bytearray()
    for i, frame in enumerate(frames):
        if i % 6 == 3:
            stream += bytes(b for b in rng.randbytes(rng.randint(1, 300)) if b != 0xFA)
        stream += frame
        clean += frame
    stream += resync
    feeder = PtyFeeder([(0.0, bytes(stream[i:i + 97])) for i in range(0, len(stream), 97)], speed=0)
    src = SerialSource(feeder.port_path, 115200, "xsens", sensor_id="imu").start()
    feeder.start()
    try:
        assert feeder.done.wait(5.0)
        assert wait_until(lambda: src.status.bytes_in == len(stream))
        assert src.running and src.status.connected
    finally:
        src.stop()
        feeder.close()
    got = src.drain()
    expected = reference_samples([[(0.0, bytes(clean))]], "imu")
    offline = XsensDecoder()
    offline.feed(resync, 0.0)
    resync_samples = offline.stats.samples
    assert len(got) == len(expected) + resync_samples
    assert got[:len(expected)] == expected
    status = src.status
    assert status.bytes_skipped > 0 and status.checksum_errors > 0
    assert src.decoder.stats.frames == len(frames) + 18    # the resync capture holds 18 valid messages


def test_device_that_stops_sending_is_reported_stale():
    feeder = PtyFeeder([], wait_for_reader=False)
    frames = _frames(20)
    src = SerialSource(feeder.port_path, 115200, "xsens", stale_after_s=0.3).start()
    try:
        feeder.write(b"".join(frames[:10]))
        assert wait_until(lambda: src.status.samples == 10)
        stale = src.wait_for_event("stale", 3.0)
        assert stale is not None and "no data" in stale.text
        assert src.status.stale and src.status.connected and src.running
        feeder.write(b"".join(frames[10:]))
        assert src.wait_for_event("resumed", 3.0) is not None
        assert wait_until(lambda: src.status.samples == 20)
        assert not src.status.stale
    finally:
        src.stop()
        feeder.close()
    assert [s.counter for s in src.drain()] == [s.counter for s in reference_samples([[(0, b"".join(frames))]], "x")]


def test_wrong_baud_is_reported_and_the_source_keeps_running():
    """The device sends at 460800; read at 115200 the line gives garbage: no sample, a no_frames event that
    suggests --baud auto, and the source stays up."""
    feeder = PtyFeeder(broad_chunks(300), speed=4.0, device_baud=460800)
    src = SerialSource(feeder.port_path, 115200, "xsens").start()
    feeder.start()
    try:
        event = src.wait_for_event("no_frames", 10.0)
        assert event is not None and "--baud auto" in event.text and "115200" in event.text
        assert src.running and src.status.samples == 0 and src.status.bytes_in >= 4096
        assert "wrong baud" in src.status.last_error
    finally:
        src.stop()
        feeder.close()


def test_uart_resample_models_a_receiver():
    data = bytes(range(256)) * 2
    assert uart_resample(data, 115200, 115200) == data
    # A receiver at a rate 1 % off still reads every byte right (the mid-bit sample stays inside the bit).
    assert uart_resample(data, 115200, 116352) == data
    slow = uart_resample(data, 460800, 115200)       # 4x too slow: about one byte for every 4 sent
    assert 0.15 * len(data) < len(slow) < 0.35 * len(data)
    fast = uart_resample(b"\x00", 115200, 230400)    # a long low run read fast: a 0x00 byte, then 0x00 again...
    assert fast[:1] == b"\x00"


def test_split_at_every_position_through_the_port(tmp_path):
    """Three real frames, split into two writes at every byte position; the reader is made to see each part as its
    own read. Every sample comes out whole and in order, and the recording keeps the reads exactly as split."""
    frames = _frames(3)
    block = b"".join(frames)
    out = tmp_path / "r.mcap"
    feeder = PtyFeeder([], wait_for_reader=False)
    with RecordingWriter(out) as writer:
        src = SerialSource(feeder.port_path, 115200, "xsens", sensor_id="imu", recorder=writer).start()
        try:
            expected_bytes = 0
            parts = []
            for k in range(1, len(block)):
                for part in (block[:k], block[k:]):
                    feeder.write(part)
                    expected_bytes += len(part)
                    parts.append(part)
                    assert wait_until(lambda: src.status.bytes_in == expected_bytes, timeout_s=5)
        finally:
            src.stop()
            feeder.close()
    got = src.drain()
    one = reference_samples([[(0.0, block)]], "imu")
    # The same three frames again and again: the device clock steps back at each repeat, which the decoder flags.
    assert without_gap_flag(got) == without_gap_flag(one * (len(block) - 1))
    assert [bool(s.flags & FLAG_GAP_BEFORE) for s in got[3::3]] == [True] * (len(block) - 2)
    assert src.status.checksum_errors == 0 and src.status.bytes_skipped == 0
    assert recorded_bytes(out, feeder.port_path) == parts


def test_busy_port_held_by_another_process():
    feeder = PtyFeeder([], wait_for_reader=False)
    holder = subprocess.Popen(
        [sys.executable, "-c", "import serial, sys; p = serial.Serial(sys.argv[1], 115200, exclusive=True); "
                               "print('held', flush=True); sys.stdin.read()", feeder.port_path],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(InputError, match="port is busy.*another process holds it"):
            SerialSource(feeder.port_path, 115200, "xsens").start()
    finally:
        holder.communicate("", timeout=10)
        feeder.close()


def test_missing_port_lists_the_ports_that_exist():
    with pytest.raises(InputError, match=r"/dev/ttyIMU_NOPE: no such serial port \(ports on this machine: "):
        SerialSource("/dev/ttyIMU_NOPE", 115200, "xsens").start()


def test_permission_denied_names_the_dialout_group():
    """chmod 000 on the pty. Root may open anything, so as root the child process drops to 'nobody' after its
    imports and before the open: the real EACCES from the kernel goes through pyserial into the message."""
    feeder = PtyFeeder([], wait_for_reader=False)
    path = feeder.slave_name
    os.chmod(path, 0)
    code = ("import os, sys, serial, serial.tools.list_ports\nfrom drivers.serial_source import SerialSource\n"
            "if os.geteuid() == 0:\n"
            "    try:\n        os.setgid(65534); os.setuid(65534)\n"
            "    except OSError:\n        print('NOSETUID'); sys.exit()\n"
            "try:\n    SerialSource(sys.argv[1], 115200, 'xsens').start()\n"
            "except Exception as exc:\n    print(type(exc).__name__, exc)\n")
    try:
        proc = subprocess.run([sys.executable, "-c", code, path], capture_output=True, text=True, cwd=ROOT,
                              env=dict(os.environ, PYTHONPATH=str(ROOT)), timeout=30)
    finally:
        feeder.close()
    if proc.stdout.startswith("NOSETUID"):
        pytest.skip("running as root without CAP_SETUID: the errno path is covered by test_open_error_messages")
    assert proc.stdout.startswith("InputError"), proc.stdout + proc.stderr
    assert f"{path}: permission denied" in proc.stdout and "sudo usermod -aG dialout $USER" in proc.stdout


@pytest.mark.parametrize("code, words", [
    (errno.EACCES, "permission denied"), (errno.EBUSY, "port is busy"), (errno.ENOENT, "no such serial port")])
def test_open_error_messages_by_errno(code, words):
    import serial

    message = str(open_error("/dev/ttyUSB7", serial.SerialException(code, "could not open port")))
    assert message.startswith("/dev/ttyUSB7: ") and words in message


def test_queue_overflow_is_counted_and_flagged():
    """Nobody drains a 10-sample queue: the oldest are dropped, counted, reported, and the first kept sample says
    samples are missing before it."""
    frames = _frames(50)
    feeder = PtyFeeder([], wait_for_reader=False)
    src = SerialSource(feeder.port_path, 115200, "xsens", queue_size=10).start()
    try:
        feeder.write(b"".join(frames))
        assert wait_until(lambda: src.status.samples == 50)
        assert src.wait_for_event("overflow", 2.0) is not None
    finally:
        src.stop()
        feeder.close()
    kept = src.drain()
    assert len(kept) == 10 and src.status.queue_dropped == 40
    assert kept[0].flags & FLAG_GAP_BEFORE
    assert [s.counter for s in kept] == [s.counter for s in reference_samples([[(0, b"".join(frames))]], "x")][-10:]
