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
import time

import pytest

from _serial_helpers import (FAST_BACKOFF, broad_chunks, recorded_bytes, reference_samples, wait_until,
                             without_gap_flag)
from conftest import DATA, ROOT
from imurig.drivers.pty_feeder import PtyFeeder, uart_resample
from imurig.drivers.read_loop import ReadLoop
from imurig.drivers.recording import RecordingWriter, read_recording
from imurig.drivers.sample import FLAG_GAP_BEFORE
from imurig.drivers.serial_source import SerialSource, open_error
from imurig.drivers.xsens import XsensDecoder
from imurig.errors import InputError

XSENS = DATA / "xsens"


@pytest.fixture(autouse=True, params=["own thread", "read loop"])
def reader(request, monkeypatch):
    """Every fault here is injected twice: with each source reading its port in its own thread, and with the reads
    made by one shared :class:`ReadLoop` (what ``live`` and ``record`` use)."""
    if request.param == "own thread":
        yield None
        return
    loop = ReadLoop()
    init = SerialSource.__init__
    made = []

    def with_loop(self, *args, **kwargs):
        kwargs.setdefault("read_loop", loop)
        init(self, *args, **kwargs)
        made.append(self)

    monkeypatch.setattr(SerialSource, "__init__", with_loop)
    yield loop
    loop.close()
    if any(src.status.reads for src in made):       # the reads were the loop's, not the sources' own threads
        assert loop.passes > 0 and loop.thread_cpu_s > 0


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
    feeder = PtyFeeder(broad_chunks(400), speed=2.0, link=link)
    with RecordingWriter(out) as writer:
        src = SerialSource(str(link), 115200, "xsens", sensor_id="imu", recorder=writer, **FAST_BACKOFF).start()
        feeder.start()
        try:
            for cycle in range(5):
                before = len(feeder.written)
                assert wait_until(lambda: len(feeder.written) >= before + 10)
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
    out = tmp_path / "r.mcap"
    with RecordingWriter(out) as writer:
        src = SerialSource(feeder.port_path, 115200, "xsens", sensor_id="imu", recorder=writer).start()
        feeder.start()
        try:
            assert feeder.done.wait(5.0)
            assert wait_until(lambda: src.status.bytes_in == len(stream))
            assert src.running and src.status.connected
        finally:
            src.stop()
            feeder.close()
    assert b"".join(recorded_bytes(out, feeder.port_path)) == bytes(stream)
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


def test_wrong_baud_is_reported_and_the_source_keeps_running(tmp_path):
    """The device sends at 460800; read at 115200 the line gives garbage: no sample, a no_frames event that
    suggests baud auto, the source stays up, and the garbage is recorded as it came."""
    feeder = PtyFeeder(broad_chunks(300), speed=4.0, device_baud=460800)
    out = tmp_path / "r.mcap"
    with RecordingWriter(out) as writer:
        src = SerialSource(feeder.port_path, 115200, "xsens", recorder=writer).start()
        feeder.start()
        try:
            event = src.wait_for_event("no_frames", 10.0)
            assert event is not None and "try baud auto" in event.text and "115200" in event.text
            assert src.running and src.status.samples == 0 and src.status.bytes_in >= 4096
            assert "wrong baud" in src.status.last_error
        finally:
            src.stop()
            feeder.close()
    recorded = b"".join(recorded_bytes(out, feeder.port_path))
    assert len(recorded) == src.status.bytes_in and recorded in feeder.written_bytes()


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
                              env=dict(os.environ), timeout=30)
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


def _take_pty_node(path: str, timeout_s: float = 5.0) -> tuple[int, int]:
    """A new pty (master, slave) on the node ``path``: a new pty gets the lowest free pts number, and the old
    device's number is free only once its last descriptor is closed (the source may still hold it just after the
    unplug), so ask again until it is."""
    deadline = time.monotonic() + timeout_s
    while True:
        master, slave = os.openpty()
        if os.ttyname(slave) == path:
            return master, slave
        os.close(master)
        os.close(slave)
        if time.monotonic() > deadline:
            raise AssertionError(f"{path} was not freed within {timeout_s} s of the unplug")
        time.sleep(0.02)


def test_reconnect_finds_the_device_by_usb_serial_number_on_a_new_path(monkeypatch):
    """A USB adapter comes back as another device node, and its old node now belongs to something else: the source
    follows the USB serial number, not the path. The USB enumeration is the only simulated layer (a pty has no USB
    descriptor): ``serial.tools.list_ports.comports`` reports the current pty with the adapter's identity."""
    from serial.tools import list_ports, list_ports_common

    feeder = PtyFeeder(broad_chunks(300), speed=2.0)
    first_path = feeder.slave_name

    def comports(include_links=False):
        ours = list_ports_common.ListPortInfo(feeder.slave_name, skip_link_detection=True)
        ours.vid, ours.pid, ours.serial_number, ours.description = 0x0403, 0x6001, "FT9XK2QA", "FT232R USB UART"
        # an unplugged adapter is not enumerated, whatever holds its old node meanwhile
        return [ours] if feeder.plugged and os.path.exists(feeder.slave_name) else []

    monkeypatch.setattr(list_ports, "comports", comports)
    src = SerialSource(first_path, 115200, "xsens", sensor_id="imu", **FAST_BACKOFF).start()
    assert src.port_identity.serial_number == "FT9XK2QA"
    opened = src.events[0].fields
    assert opened["usb_id"] == "0403:6001" and opened["serial_number"] == "FT9XK2QA"
    feeder.start()
    blocker = None
    try:
        assert wait_until(lambda: len(feeder.written) >= 20)
        feeder.unplug()
        assert src.wait_for_event("error", 5.0) is not None
        assert wait_until(lambda: not os.path.exists(first_path) or not src.status.connected)
        blocker = _take_pty_node(first_path)    # another device takes the old node name
        feeder.replug()
        assert feeder.slave_name != first_path
        reconnect = src.wait_for_event("reconnect", 5.0)
        assert reconnect is not None and reconnect.fields["device"] == feeder.slave_name
        assert feeder.done.wait(15.0)
        assert wait_until(lambda: src.status.bytes_in == len(feeder.written_bytes()))
    finally:
        src.stop()
        feeder.close()
        if blocker:
            os.close(blocker[0])
            os.close(blocker[1])
    got = src.drain()
    assert without_gap_flag(got) == without_gap_flag(reference_samples(feeder.written_segments(), "imu"))


def test_backoff_doubles_up_to_its_cap_and_stop_ends_the_wait(tmp_path):
    """The cable stays out for a while: retries wait 0.04, 0.08, 0.16, 0.16 … s (doubling, capped), the port is
    reopened once it is back; a second outage that never ends does not keep stop() waiting."""
    link = tmp_path / "ttyIMU"
    feeder = PtyFeeder(broad_chunks(400), speed=1.0, link=link)
    src = SerialSource(str(link), 115200, "xsens", backoff_initial_s=0.04, backoff_max_s=0.16).start()
    feeder.start()
    try:
        assert wait_until(lambda: src.status.samples > 0)
        feeder.unplug()
        assert src.wait_for_event("error", 5.0) is not None
        time.sleep(0.8)                       # the outage: a few retries find nothing
        feeder.replug()
        reconnect = src.wait_for_event("reconnect", 5.0)
        assert reconnect is not None
        delays = reconnect.fields["retry_delays_s"]
        assert len(delays) >= 5 and delays[:4] == [0.04, 0.08, 0.16, 0.16] and set(delays[2:]) == {0.16}
        assert wait_until(lambda: src.wait_for_event("gap", 0.01) is not None)
        feeder.unplug()                       # and now for good
        assert src.wait_for_event("error", 5.0, after=1) is not None
        t = time.monotonic()
        src.stop()
        assert time.monotonic() - t < 1.0
    finally:
        src.stop()
        feeder.close()
    kinds = [e.kind for e in src.events]
    assert kinds.count("reconnect") == 1 and kinds[-1] == "close" and not src.status.connected


# -- failures inside the source: a tap or a decoder that raises is a bug, contained, never a reconnect loop ----------

def _one_error_then_closed(src, feeder, error) -> None:
    """What every contained failure ends in: one error event, then the port closed and the thread ended, for good."""
    assert error is not None
    assert wait_until(lambda: not src.running, timeout_s=2.0)
    status = src.status
    assert not status.connected and status.last_error == error.text
    assert not feeder.reader_attached()                  # the port is really closed, not only marked so
    kinds = [e.kind for e in src.events]
    assert kinds.count("error") == 1 and "reconnect" not in kinds and kinds[-1] == "close"


def test_a_raising_tap_ends_in_one_error_event_and_a_truthful_status(tmp_path):
    """The tap raises on its 5th call. The samples of that read are still queued, then the source stops: one error
    event naming the tap (recorded too), connected=False, the port closed, no reconnect although reconnect is on."""
    calls = []

    def tap(samples, rx_time_s):
        calls.append(len(samples))
        if len(calls) == 5:
            raise ValueError("tap bug on its 5th call")

    feeder = PtyFeeder(broad_chunks(200), speed=2.0)
    out = tmp_path / "r.mcap"
    with RecordingWriter(out) as writer:
        src = SerialSource(feeder.port_path, 115200, "xsens", sensor_id="imu", recorder=writer, tap=tap,
                           **FAST_BACKOFF).start()
        feeder.start()
        try:
            error = src.wait_for_event("error", 10.0)
            _one_error_then_closed(src, feeder, error)
        finally:
            src.stop()
            feeder.close()
    assert error.text == f"{feeder.port_path}: tap raised ValueError: tap bug on its 5th call"
    assert error.fields == {"origin": "tap", "error": "ValueError"}
    assert src.status.failure == "tap raised ValueError: tap bug on its 5th call"
    assert "stopped (tap raised ValueError" in src.status.summary()
    assert len(calls) == 5
    got = src.drain()
    assert len(got) == sum(calls) and got == reference_samples([feeder.written], "imu")[:len(got)]
    assert [e["event"] for _, e in read_recording(out).events] == [e.kind for e in src.events]
    assert [e.kind for e in src.events].count("error") == 1      # stop() after the failure added none


class _BuggyXsensDecoder(XsensDecoder):
    """The Xsens decoder with a bug: its ``fail_on``-th feed raises, or (``fail_on="flush"``) its flush does."""

    def __init__(self, sensor_id: str = "imu", fail_on=None) -> None:
        super().__init__(sensor_id)
        self.fail_on = fail_on
        self.feeds = 0

    def feed(self, data, rx_time_s=None):
        self.feeds += 1
        if self.feeds == self.fail_on:
            raise ValueError(f"bad length field in read {self.feeds}")
        return super().feed(data, rx_time_s)

    def flush(self):
        if self.fail_on == "flush":
            raise ValueError("bad state at the end")
        return super().flush()


@pytest.mark.parametrize("fail_on", [3, "flush"])
def test_a_raising_decoder_ends_in_one_error_event_and_a_truthful_status(monkeypatch, fail_on):
    """A decoder that raises in its 3rd feed (in the reader thread), or in the flush of stop() (in the caller's
    thread): one error event naming the decoder, connected=False, the port closed, and stop() returns normally."""
    import imurig.drivers.serial_source as serial_source

    monkeypatch.setattr(serial_source, "make_decoder",
                        lambda protocol, **options: _BuggyXsensDecoder(fail_on=fail_on, **options))
    feeder = PtyFeeder(broad_chunks(200), speed=2.0)
    src = SerialSource(feeder.port_path, 115200, "xsens", sensor_id="imu", **FAST_BACKOFF).start()
    feeder.start()
    try:
        if fail_on == "flush":
            assert wait_until(lambda: src.status.samples > 10)
            src.stop()                                      # raises nothing
        error = src.wait_for_event("error", 10.0)
        _one_error_then_closed(src, feeder, error)
    finally:
        src.stop()
        feeder.close()
    if fail_on == "flush":
        what = "decoder xsens raised ValueError in flush: bad state at the end"
    else:
        what = "decoder xsens raised ValueError: bad length field in read 3"
        assert src.decoder.feeds == 3                       # nothing more was fed once it had raised
    assert error.text == f"{feeder.port_path}: {what}" and src.status.failure == what
    assert error.fields == {"origin": "decoder", "error": "ValueError"}


def test_one_read_loop_for_two_ports_keeps_their_faults_apart(tmp_path, reader):
    """Two ports on one ReadLoop. The first is unplugged and plugged back, the second's tap raises on its 5th call.
    The first reconnects and delivers every sample that reached its port, the second fails alone with its one error
    event, and the loop goes on reading the first throughout."""
    loop = reader or ReadLoop()
    link = tmp_path / "ttyA"
    first = PtyFeeder(broad_chunks(120), speed=1.0, link=link)
    second = PtyFeeder(broad_chunks(200), speed=2.0)
    calls = []

    def tap(samples, rx_time_s):
        calls.append(len(samples))
        if len(calls) == 5:
            raise ValueError("tap bug")

    a = SerialSource(str(link), 115200, "xsens", sensor_id="a", read_loop=loop, **FAST_BACKOFF).start()
    b = SerialSource(second.port_path, 115200, "xsens", sensor_id="b", read_loop=loop, tap=tap).start()
    first.start()
    second.start()
    try:
        assert b.wait_for_event("error", 10.0) is not None
        assert wait_until(lambda: len(first.written) >= 40)
        first.unplug()
        assert a.wait_for_event("error", 5.0) is not None
        first.replug()
        assert a.wait_for_event("reconnect", 5.0) is not None
        assert first.done.wait(20.0)
        assert wait_until(lambda: a.status.bytes_in == len(first.written_bytes()))
        assert loop.members == 1                      # a is read by the loop again; b has left it for good
    finally:
        a.stop()
        b.stop()
        first.close()
        second.close()
        if reader is None:
            loop.close()
    expected = reference_samples(first.written_segments(), "a")
    assert len(expected) > 100 and without_gap_flag(a.drain()) == without_gap_flag(expected)
    assert b.status.failure == "tap raised ValueError: tap bug" and not b.status.connected
    assert [e.kind for e in b.events].count("error") == 1 and b.status.reconnects == 0
    assert a.status.reconnects == 1 and a.status.failure == ""
