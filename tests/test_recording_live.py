"""Live recordings: what a SerialSource writes while it reads a port (a pty fed by the fake device).

Every sample field goes through the one sample <-> JSON mapping of ``drivers.recording`` and back unchanged,
including the rotation increments (Xsens DeltaQ, VectorNav DeltaTheta over delta_t_s). A recording that fails
(disk full, the file removed or closed underneath, a recorder that raises) stops with one event and a one-line
status, while the samples keep coming."""
from __future__ import annotations

import json
import os
import re
import struct
import subprocess
import sys
import threading

import numpy as np
import pytest

from _recording_helpers import FILE_FAILURES, fail_file
from _serial_helpers import broad_chunks, reference_samples, wait_until
from conftest import ROOT
from imurig import quat
from imurig.drivers import vectornav as vn
from imurig.drivers.protocols import make_decoder
from imurig.drivers.pty_feeder import PtyFeeder
from imurig.drivers.recording import RecordingWriter, read_recording, sample_from_json, sample_to_json
from imurig.drivers.serial_source import SerialSource
from imurig.drivers.xsens import (
    XDI_ACCELERATION,
    XDI_DELTA_Q,
    XDI_MAGNETIC_FIELD,
    XDI_PACKET_COUNTER,
    XDI_QUATERNION,
    XDI_RATE_OF_TURN,
    XDI_SAMPLE_TIME_FINE,
    encode_mtdata2,
)


def _real_motion(n: int):
    """``n`` samples of BROAD trial 07 (the bundled recording, decoded): device ticks, counters, gyro, accel, mag,
    and the rotation increment and orientation the gyro gives over each sample interval."""
    decoded = reference_samples([broad_chunks(n // 3 + 10)], "x")[:n]
    assert len(decoded) == n
    t_s = np.array([s.t_s for s in decoded])
    gyro = np.array([s.gyro_rad_s for s in decoded])
    dt_s = np.diff(t_s, prepend=t_s[0] - np.median(np.diff(t_s)))
    dq = quat.from_rotvec(gyro * dt_s[:, None])
    q = np.empty_like(dq)
    q_prev = np.array([1.0, 0.0, 0.0, 0.0])
    for k in range(n):
        q_prev = q[k] = quat.normalize(quat.multiply(q_prev, dq[k]))
    return decoded, t_s, dt_s, gyro, dq, q


def _xsens_stream(n: int) -> bytes:
    """MTData2 as an MTi configured for increments sends it: counter, SampleTimeFine, orientation, DeltaQ, accel,
    rate of turn, magnetic field (float32, big-endian)."""
    decoded, t_s, _, gyro, dq, q = _real_motion(n)
    out = bytearray()
    for k, s in enumerate(decoded):
        out += encode_mtdata2([
            (XDI_PACKET_COUNTER, struct.pack(">H", s.counter & 0xFFFF)),
            (XDI_SAMPLE_TIME_FINE, struct.pack(">I", round(t_s[k] * 10_000) & 0xFFFFFFFF)),
            (XDI_QUATERNION, struct.pack(">4f", *q[k])),
            (XDI_DELTA_Q, struct.pack(">4f", *dq[k])),
            (XDI_ACCELERATION, struct.pack(">3f", *s.accel_m_s2)),
            (XDI_RATE_OF_TURN, struct.pack(">3f", *gyro[k])),
            (XDI_MAGNETIC_FIELD, struct.pack(">3f", *s.mag)),
        ])
    return bytes(out)


def _vectornav_stream(n: int) -> bytes:
    """VectorNav binary packets: TimeStartup, quaternion, angular rate, accel, mag/pressure and DeltaTheta (dt s,
    angle increment in degrees, velocity increment), little-endian."""
    decoded, t_s, dt_s, gyro, _, q = _real_motion(n)
    out = bytearray()
    for k, s in enumerate(decoded):
        w, x, y, z = q[k]
        out += vn.encode_binary({
            vn.COMMON_TIME_STARTUP: struct.pack("<Q", round(t_s[k] * 1e9)),
            vn.COMMON_QUATERNION: struct.pack("<4f", x, y, z, w),
            vn.COMMON_ANGULAR_RATE: struct.pack("<3f", *gyro[k]),
            vn.COMMON_ACCEL: struct.pack("<3f", *s.accel_m_s2),
            vn.COMMON_MAG_PRES: struct.pack("<5f", *(np.array(s.mag) * 0.5), 24.5, 101.3),
            vn.COMMON_DELTA_THETA: struct.pack("<7f", dt_s[k], *np.degrees(gyro[k] * dt_s[k]),
                                               *(np.array(s.accel_m_s2) * dt_s[k])),
        })
    return bytes(out)


@pytest.mark.parametrize("protocol, stream, increment", [
    ("xsens", _xsens_stream, "delta_q_wxyz"), ("vectornav", _vectornav_stream, "delta_theta_rad")])
def test_live_recording_keeps_every_sample_field(tmp_path, protocol, stream, increment):
    """A SerialSource recording its samples (``record_samples=True``) from real bytes through a pty: each decoded
    sample survives sample_to_json -> JSON text -> sample_from_json unchanged, and the ``/samples/<sensor>`` channel
    read back is exactly the samples the source delivered: rotation increments and delta_t_s included."""
    data = stream(240)
    chunks = [(0.004 * i, data[pos:pos + 150]) for i, pos in enumerate(range(0, len(data), 150))]
    feeder = PtyFeeder(chunks, speed=1.0)
    out = tmp_path / "live.mcap"
    with RecordingWriter(out) as writer:
        src = SerialSource(feeder.port_path, 115200, protocol, sensor_id="imu", recorder=writer,
                           record_samples=True).start()
        feeder.start()
        try:
            assert feeder.done.wait(10.0)
            assert wait_until(lambda: src.status.bytes_in == len(data))
        finally:
            src.stop()
            feeder.close()
    got = src.drain()
    offline = make_decoder(protocol, sensor_id="imu")
    assert got == offline.feed(data, 0.0) + offline.flush()
    assert len(got) == 240 and src.status.checksum_errors == 0
    for name in ("gyro_rad_s", "accel_m_s2", "mag", "quat_wxyz", increment):
        assert all(getattr(s, name) is not None for s in got), name
    if protocol == "vectornav":
        assert all(s.delta_t_s is not None and s.delta_t_s > 0 for s in got)
    for s in got:
        assert sample_from_json("imu", json.loads(json.dumps(sample_to_json(s)))) == s
    recorded = read_recording(out).samples["imu"]
    assert [sample_from_json("imu", obj) for _, obj in recorded] == got


REASONS = {"disk full": "No space left on device", "removed": "the file was removed while recording",
           "closed": "the file was closed while recording"}


@pytest.mark.parametrize("how", [*FILE_FAILURES, "recorder raises"])
def test_a_failed_recording_stops_with_one_event_while_the_samples_keep_coming(tmp_path, monkeypatch, how):
    """Mid-stream the file fails under the writer (or the recorder itself raises). The source reports it once
    (a recording_stopped event, recording_error and last_error in one line), stays connected and running, and
    every sample that reached the port is still decoded and queued, well after the failure."""
    feeder = PtyFeeder(broad_chunks(240), speed=3.0)
    out = tmp_path / "r.mcap"
    writer = RecordingWriter(out)
    src = SerialSource(feeder.port_path, 115200, "xsens", sensor_id="imu", recorder=writer).start()
    feeder.start()
    try:
        assert wait_until(lambda: src.status.samples > 30)
        if how == "recorder raises":
            def broken(*args, **kwargs):
                raise RuntimeError("recorder bug")
            monkeypatch.setattr(writer, "write_decoded_samples", broken)
        else:
            fail_file(writer, how)
        stopped = src.wait_for_event("recording_stopped", 5.0)
        assert stopped is not None
        at_failure = src.status.samples
        assert wait_until(lambda: src.status.samples > at_failure + 100)      # the data go on
        status = src.status
        assert status.connected and src.running and status.failure == ""
        assert feeder.done.wait(10.0)
        assert wait_until(lambda: src.status.bytes_in == len(feeder.written_bytes()))
    finally:
        src.stop()
        feeder.close()
        writer.close()                                   # raises nothing
    reason = "recorder raised RuntimeError: recorder bug" if how == "recorder raises" else REASONS[how]
    assert stopped.text == f"recording stopped: {out}: {reason}"
    assert status.recording_error == status.last_error == stopped.text
    assert status.summary().endswith("; " + stopped.text)
    assert [e.kind for e in src.events].count("recording_stopped") == 1
    assert src.drain() == reference_samples([feeder.written], "imu")
    if how == "recorder raises":                         # the writer itself is fine: its file is closed properly
        assert not read_recording(out).truncated
    elif out.exists():
        assert read_recording(out).truncated


def test_sources_sharing_a_failed_writer_each_report_it_once(tmp_path):
    """Two ports, one writer; the disk fills: each source reports the one failure once, and both go on."""
    feeders = [PtyFeeder(broad_chunks(240, start=300 * i), speed=3.0) for i in range(2)]
    out = tmp_path / "two.mcap"
    with RecordingWriter(out) as writer:
        sources = [SerialSource(f.port_path, 115200, "xsens", sensor_id=f"imu{i}", recorder=writer).start()
                   for i, f in enumerate(feeders)]
        for f in feeders:
            f.start()
        try:
            assert wait_until(lambda: all(s.status.samples > 30 for s in sources))
            fail_file(writer, "disk full")
            assert all(s.wait_for_event("recording_stopped", 5.0) is not None for s in sources)
            at_failure = [s.status.samples for s in sources]
            assert wait_until(lambda: all(s.status.samples > n + 100 for s, n in zip(sources, at_failure)))
        finally:
            for s in sources:
                s.stop()
            for f in feeders:
                f.close()
    expected = f"recording stopped: {out}: No space left on device"
    for s in sources:
        assert [e.text for e in s.events if e.kind == "recording_stopped"] == [expected]
        assert s.status.recording_error == expected and s.status.failure == ""


# -- the commands: record exits on a failed recording (its only job), live goes on showing -------------------------

#: run the command with a file size limit (RLIMIT_FSIZE): past it the kernel answers EFBIG, as a full disk ENOSPC
SIZE_LIMITED = ("import os, resource, sys; resource.setrlimit(resource.RLIMIT_FSIZE, (int(sys.argv[1]),) * 2); "
                "os.execv(sys.argv[2], sys.argv[2:])")


def test_record_command_stops_with_one_line_when_its_recording_fails(tmp_path):
    """The file reaches the size limit 64 KiB in (the kernel refuses the write, EFBIG): imurig record stops at
    once, exit 1, its last line the one that says why; the file reads back, cut short, up to the limit."""
    link = tmp_path / "ttyIMU"
    feeder = PtyFeeder(broad_chunks(600), speed=1.0, link=link)
    feeder.start()
    out = tmp_path / "r.mcap"
    cmd = [sys.executable, "-c", SIZE_LIMITED, str(64 * 1024), sys.executable, "-m", "imurig.cli", "record",
           "--port", str(link), "--baud", "115200", "--protocol", "xsens", "-o", str(out), "--duration", "30"]
    try:
        proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=60)
    finally:
        feeder.close()
    assert proc.returncode == 1, proc.stderr
    last = proc.stderr.strip().splitlines()[-1]
    assert last == f"imurig record: error: recording stopped: {out}: File too large", proc.stderr
    assert "Traceback" not in proc.stderr
    rec = read_recording(out)
    assert rec.truncated and rec.raw and out.stat().st_size <= 64 * 1024


def test_live_command_says_its_recording_stopped_and_the_view_goes_on(tmp_path):
    """The recording is removed while ``imurig live`` shows the port: one line says so, the view goes on to the
    end of --duration (the samples keep coming, the screenshot is taken) and the command exits 0."""
    link = tmp_path / "ttyIMU"
    feeder = PtyFeeder(broad_chunks(600), speed=1.0, link=link)
    feeder.start()
    out, png = tmp_path / "live.mcap", tmp_path / "x.png"
    cmd = [sys.executable, "-m", "imurig.cli", "live", "--port", str(link), "--baud", "115200", "--protocol",
           "xsens", "-o", str(out), "--lean", "--size", "320x240", "--duration", "4", "--screenshot", str(png)]
    sent_at_removal = []

    def remove_once_recording():
        if wait_until(lambda: out.exists() and out.stat().st_size > 4096, timeout_s=60):
            sent_at_removal.append(len(feeder.written))
            os.remove(out)

    remover = threading.Thread(target=remove_once_recording, daemon=True)
    remover.start()
    try:
        proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=60)
    finally:
        feeder.close()
    remover.join()
    stderr = proc.stderr
    assert proc.returncode == 0 and sent_at_removal, stderr
    said = [line for line in stderr.splitlines() if "recording stopped:" in line]
    assert said[0] == f"imurig live: recording stopped: {out}: the file was removed while recording; the view goes on"
    assert png.exists() and f"imurig live: {out}: recording stopped early (" in stderr
    samples = int(re.search(r"(?:disconnected|closed): (\d+) samples", stderr).group(1))
    per_chunk = len(reference_samples([feeder.written], "x")) / len(feeder.written)
    assert samples > per_chunk * (sent_at_removal[0] + 60)       # a second and more of samples after the removal
