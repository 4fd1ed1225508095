"""`imurig live` end to end without hardware: recorded Xsens bytes written to a pty at their recorded pace, the
command reading the other end, recording while it shows, and saving the last frame."""
from __future__ import annotations

import threading
import time

import numpy as np

from _serial_helpers import broad_chunks, recorded_bytes, wait_until
from imurig.drivers.pty_feeder import PtyFeeder
from imurig.drivers.recording import read_recording
from imurig.drivers.sources import open_replay
from imurig.drivers.xsens import XsensDecoder


def test_live_records_every_byte_and_draws_the_ribbon(cli, tmp_path):
    from PIL import Image

    link = tmp_path / "ttyIMU"
    chunks = broad_chunks(500, start=3000)          # 8 s of BROAD trial 07 in motion, sent at 8x: done well
    feeder = PtyFeeder(chunks, speed=8.0, link=link).start()   # done within the 3.5 s run
    out, png = tmp_path / "live.mcap", tmp_path / "live.png"
    try:
        proc = cli("live", "--port", str(link), "--baud", "115200", "--protocol", "xsens", "-o", str(out),
                   "--screenshot", str(png), "--duration", "3.5", "--size", "640x480",
                   "--rig", "tests/data/rigs/pointer.toml", "--estimator", "vqf", timeout=120)
        assert feeder.done.wait(10.0)
    finally:
        feeder.close()
    recorded = b"".join(recorded_bytes(out, str(link)))
    written = feeder.written_bytes()
    # Every byte that reached the port is recorded, in order (the source keeps what was queued while it opened).
    assert recorded == written
    decoder = XsensDecoder(sensor_id="ttyIMU")
    expected = decoder.feed(recorded, 0.0) + decoder.flush()
    assert len(expected) > 1000
    assert f"{len(expected)} samples" in proc.stderr
    assert f"{decoder.stats.checksum_errors} checksum errors" in proc.stderr
    assert f"imu: {len(expected)} samples posed by vqf" in proc.stderr         # any estimator runs live
    # No JSON copy of each sample (issue 29): the raw reads hold them, and a replay of the file decodes them all
    rec = read_recording(out)
    assert not rec.samples and len(rec.other["/imu/imu"]) == len(expected)      # the standard channel has each
    replayed = open_replay(out).channels["ttyIMU"].block
    assert np.array_equal(replayed.t_s, [s.t_s for s in expected])
    assert np.array_equal(replayed.gyro_rad_s, [s.gyro_rad_s for s in expected])
    img = np.asarray(Image.open(png).convert("RGB")).astype(int)
    assert img.shape == (480, 640, 3)
    saturation = (img.max(axis=-1) - img.min(axis=-1)) / np.maximum(img.max(axis=-1), 1)
    assert (saturation[:, :540] > 0.35).mean() > 0.01     # the ribbon, left of the colour bar


def test_live_user_errors_are_one_line(cli, tmp_path):
    proc = cli("live", "--port", str(tmp_path / "nope"), "--baud", "115200", "--protocol", "xsens",
               "--no-record", "--screenshot", str(tmp_path / "x.png"), "--duration", "1", check=False)
    assert proc.returncode == 1 and "nope" in proc.stderr and "Traceback" not in proc.stderr
    proc = cli("live", "--port", "/dev/null", "--screenshot", str(tmp_path / "x.png"), check=False)
    assert proc.returncode == 1 and "--screenshot needs --duration" in proc.stderr


def test_hud_shows_the_port_health_live(tmp_path):
    """The view drains a live SerialSource; pulling the cable shows DISCONNECTED, plugging back clears it, and the
    counts the HUD prints are the source's."""
    from _serial_helpers import FAST_BACKOFF, wait_until
    from imurig.drivers.serial_source import SerialSource
    from imurig.rig.model import default_rig
    from imurig.rig.stream import RigStream
    from imurig.viz.scene import new_plotter
    from imurig.viz.view import RibbonView, ViewOptions

    link = tmp_path / "ttyIMU"
    feeder = PtyFeeder(broad_chunks(200, start=3000), speed=2.0, link=link)
    src = SerialSource(str(link), 115200, "xsens", sensor_id="imu", **FAST_BACKOFF)
    plotter = new_plotter(True, (320, 240))
    rig = default_rig("imu")
    view = RibbonView(plotter, rig, ViewOptions(lean=True), frames=RigStream(rig, {"imu": src}).step)
    def frames_until(condition):
        """Run view frames (drain + update) until ``condition()`` holds."""
        return wait_until(lambda: (view.step(), condition())[1])

    try:
        src.start()
        feeder.start()
        assert frames_until(lambda: view.status and view.status[0].samples > 50)
        assert "DISCONNECTED" not in view.hud_text() and "imu (" in view.hud_text()
        feeder.unplug()
        assert frames_until(lambda: not src.status.connected)
        assert "DISCONNECTED" in view.hud_text()
        feeder.replug()
        assert frames_until(lambda: src.status.connected and src.status.reconnects == 1)
        hud = view.hud_text()
        assert "DISCONNECTED" not in hud and "reconnects 1" in hud
        assert f"checksum errors {src.status.checksum_errors}" in hud
    finally:
        src.stop()
        feeder.close()
        plotter.close()


def test_live_rig_of_two_ports_records_both_and_poses_them_together(cli, tmp_path):
    """Two ptys, one per IMU of ``two_imus.toml`` (the second's device clock 100 s ahead), read by one
    ``imurig live``: both byte streams recorded whole, the ribbons drawn, and the recording replays the rig with
    the two sensors on one time line (b stays aligned with a: both feel the same motion)."""
    from PIL import Image

    from _view_helpers import replay_stream
    from _xsens_restamp import restamp_chunks
    from imurig import quat
    from imurig.drivers.capture import open_captures
    from imurig.rig.model import load_rig

    rig_path = "tests/data/rigs/two_imus.toml"
    chunks = broad_chunks(160, start=3000)                    # 2.6 s of BROAD trial 07 in motion, real pace
    late = [(t, d) for (t, _), d in zip(chunks, restamp_chunks(chunks, 1_000_000))]
    link_a, link_b = tmp_path / "ttyA", tmp_path / "ttyB"
    # Both IMUs feel the motion at the same moment: both streams on one schedule, once both ports are open.
    feeders = [PtyFeeder(chunks, speed=1.0, link=link_a, wait_for_reader=False),
               PtyFeeder(late, speed=1.0, link=link_b, wait_for_reader=False)]

    def start_together():
        wait_until(lambda: all(f.reader_attached() for f in feeders), timeout_s=60.0)
        start_at_s = time.monotonic() + 0.3
        for f in feeders:
            f.start_at_s = start_at_s
            f.start()

    starter = threading.Thread(target=start_together, daemon=True)
    starter.start()
    out, png = tmp_path / "pair.mcap", tmp_path / "pair.png"
    try:
        proc = cli("live", "--port", f"imu0={link_a}", "--port", f"imu1={link_b}", "--baud", "115200",
                   "--protocol", "xsens", "--rig", rig_path, "-o", str(out), "--screenshot", str(png),
                   "--duration", "4.5", "--size", "480x360", timeout=120)
        assert all(f.done.wait(10.0) for f in feeders)
    finally:
        for f in feeders:
            f.close()
    assert proc.stderr.count("imurig live: ") >= 3
    for link, feeder in ((link_a, feeders[0]), (link_b, feeders[1])):
        assert b"".join(recorded_bytes(out, str(link))) == feeder.written_bytes()
    img = np.asarray(Image.open(png).convert("RGB")).astype(int)
    saturation = (img.max(axis=-1) - img.min(axis=-1)) / np.maximum(img.max(axis=-1), 1)
    assert (saturation[:, :400] > 0.35).mean() > 0.005

    caps = open_captures(out, [str(link_a).strip("/"), str(link_b).strip("/")])
    # The clock map is as good as each port's fastest reads: the reader must have read as the bytes came (a reader
    # starved of CPU for seconds reads the backlog in a few large reads, and no map can align those).
    assert all(len(c.chunks) > 0.5 * len(chunks) for c in caps), [len(c.chunks) for c in caps]
    stream, replay = replay_stream(out, load_rig(rig_path), {"imu0": str(link_a).strip("/"),
                                                             "imu1": str(link_b).strip("/")})
    frames = []
    for k in range(1, 30):
        replay.clock.seek(k * 0.1)
        frames.append(stream.step())
    a = np.vstack([f.q_ref_body["a"] for f in frames])
    b = np.vstack([f.q_ref_body["b"] for f in frames])
    assert len(a) > 400
    mismatch_deg = np.degrees(quat.angle_between_rad(a, b))
    assert np.median(mismatch_deg) < 1.5
