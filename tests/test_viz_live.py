"""`imurig live` end to end without hardware: recorded Xsens bytes written to a pty at their recorded pace, the
command reading the other end, recording while it shows, and saving the last frame."""
from __future__ import annotations

import numpy as np

from _serial_helpers import broad_chunks, recorded_bytes
from drivers.pty_feeder import PtyFeeder
from drivers.xsens import XsensDecoder


def test_live_records_every_byte_and_draws_the_ribbon(cli, tmp_path):
    from PIL import Image

    link = tmp_path / "ttyIMU"
    chunks = broad_chunks(500, start=3000)          # 8 s of BROAD trial 07 in motion, sent at 8x: done well
    feeder = PtyFeeder(chunks, speed=8.0, link=link).start()   # done within the 3.5 s run
    out, png = tmp_path / "live.mcap", tmp_path / "live.png"
    try:
        proc = cli("live", "--port", str(link), "--baud", "115200", "--protocol", "xsens", "-o", str(out),
                   "--screenshot", str(png), "--duration", "3.5", "--size", "640x480",
                   "--rig", "tests/data/rigs/pointer.toml", timeout=120)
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
    from drivers.serial_source import SerialSource
    from viz.scene import new_plotter
    from viz.view import RibbonView, ViewOptions

    link = tmp_path / "ttyIMU"
    feeder = PtyFeeder(broad_chunks(200, start=3000), speed=2.0, link=link)
    src = SerialSource(str(link), 115200, "xsens", sensor_id="imu", **FAST_BACKOFF)
    plotter = new_plotter(True, (320, 240))
    view = RibbonView(plotter, src, ViewOptions(lean=True))
    def frames_until(condition):
        """Run view frames (drain + update) until ``condition()`` holds."""
        return wait_until(lambda: (view.step(), condition())[1])

    try:
        src.start()
        feeder.start()
        assert frames_until(lambda: "imu" in view.bodies and view.bodies["imu"].track.samples > 50)
        assert "DISCONNECTED" not in view.hud_text() and "imu:" in view.hud_text()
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
