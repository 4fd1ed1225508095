"""The ``r`` key of ``imurig live`` pauses everything written to the recording: the raw reads and samples (at the
source) and the standard channels (``/imu/<sensor>``, ``/tf``; ``rig.channels.writer.PausableSink``); the events saying
paused / resumed stay. Before, /imu and /tf went on being written through the pause (1515 messages in 5.6 s).

Two ways: through the objects the key handler calls (``live_stream``, ``RecordingKeys``, a ``SerialSource`` on a
pty: fast, no window), and by pressing ``r`` in a real ``imurig live`` window under Xvfb."""
from __future__ import annotations

import sys
import time

from _serial_helpers import broad_chunks, wait_until
from _xvfb_helpers import find_window, keyboard, press, start_window_child, xvfb  # noqa: F401 (the fixtures)
from conftest import ROOT
from imurig.cli.sessions.live import RecordingKeys, file_sink, live_stream
from imurig.drivers.pty_feeder import PtyFeeder
from imurig.drivers.read_loop import ReadLoop
from imurig.drivers.recording import RecordingWriter, read_recording
from imurig.drivers.serial_source import SerialSource
from imurig.rig.estimate.bias import BiasSpec
from imurig.rig.model import default_rig
from imurig.rig.stream import StreamParams


def _hole(rec, port: str) -> dict[str, tuple[int, int, int]]:
    """Per written channel (the raw reads, the samples, /imu, /tf): messages (before, inside, after) the pause."""
    (t_paused,) = [t for t, e in rec.events if e["event"] == "record_paused"]
    (t_resumed,) = [t for t, e in rec.events if e["event"] == "record_resumed"]
    assert t_resumed - t_paused > 1.0e9
    times = {"raw": [t for t, _ in rec.raw[port]]}
    if rec.samples:           # a SerialSource's JSON copy (imurig live writes none: issue 29)
        times["samples"] = [t for t, _ in next(iter(rec.samples.values()))]
    standard = [t for t in rec.other if t.startswith("/imu/")] + ["/tf"]
    assert len(standard) == 2, list(rec.other)
    times.update({topic: [t for t, _ in rec.other[topic]] for topic in standard})
    return {name: (sum(x < t_paused for x in ts), sum(t_paused <= x < t_resumed for x in ts),
                   sum(x >= t_resumed for x in ts)) for name, ts in times.items()}


def _assert_everything_paused(counts: dict) -> None:
    for name, (before, inside, after) in counts.items():
        assert inside == 0, f"{name}: {inside} messages written while paused ({counts})"
        assert before > 10 and after > 10, counts


def test_the_pause_key_pauses_the_standard_channels_too(tmp_path):
    feeder = PtyFeeder(broad_chunks(600, start=3000), speed=1.0)              # 10 s of motion at 100 reads/s
    out = tmp_path / "live.mcap"
    writer = RecordingWriter(out)
    read_loop = ReadLoop()
    src = SerialSource(feeder.port_path, 115200, "xsens", sensor_id="imu", recorder=writer, read_loop=read_loop)
    rig = default_rig("imu")
    stream, frames, recorder = live_stream(rig, {"imu": src}, StreamParams(bias=BiasSpec("none")), writer)
    keys = RecordingKeys(writer, [src], out, file_sink(recorder))
    src.start()
    feeder.start()

    def run_for(seconds: float) -> None:               # the window's frames, at ~30 a second
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            frames()
            time.sleep(0.03)

    try:
        assert wait_until(lambda: (frames(), src.status.samples > 100)[1], timeout_s=30)
        run_for(1.0)
        assert keys.toggle_pause() == "recording paused (r resumes)" and keys.status().startswith("REC PAUSED")
        run_for(2.0)
        assert keys.toggle_pause() == "recording resumed"
        run_for(1.5)
    finally:
        src.stop()
        read_loop.close()
        recorder.step()
        recorder.close()
        writer.close()
        feeder.close()
    counts = _hole(read_recording(out), feeder.port_path.strip("/"))
    _assert_everything_paused(counts)
    assert file_sink(recorder).dropped > 100            # ~200 samples and their poses in 2 s at 100 Hz


def test_r_in_a_live_window_pauses_every_channel_of_the_file(keyboard, tmp_path):
    xvfb = keyboard
    link = tmp_path / "ttyIMU"
    feeder = PtyFeeder(broad_chunks(1500, start=3000), speed=1.0, link=link).start()      # 15 s of motion
    out = tmp_path / "live.mcap"
    proc = start_window_child([sys.executable, "-m", "imurig.cli", "live", "--port", str(link), "--baud", "115200",
                               "--protocol", "xsens", "-o", str(out), "--duration", "90", "--size", "480x360",
                               "--lean"], xvfb, cwd=ROOT)
    try:
        window = find_window(xvfb, "imurig live", proc=proc)
        time.sleep(1.5)
        press(xvfb, window, "r")
        time.sleep(2.0)
        press(xvfb, window, "r")
        time.sleep(1.5)
        press(xvfb, window, "q")
        _, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
        feeder.close()
    assert proc.returncode == 0, err
    assert "recording paused" in err and "recording resumed" in err and "Traceback" not in err, err
    _assert_everything_paused(_hole(read_recording(out), str(link).strip("/")))
