"""The view's text in small windows, the time and title of an export picture, and movies that start at a time.

- The HUD fits the window at 800x600, 640x480 and below: four sensors on ``/dev/serial/by-id`` ports (names of 70
  characters, as Linux gives them), the keys' help shown, a live recording line and a replay slider band. Made
  from the bundled BROAD trial 07 reads, the same bytes on four ports.
- ``export --screenshot --at T`` says ``t = T`` (the pose at T), titled by the recording's file name.
- ``replay --movie --at T --length S``: the movie starts at T, records S s of replay, and every frame says it plays.
"""
from __future__ import annotations

import numpy as np
import pytest

from conftest import BUNDLED_LOG, REPLAY_LOGS
from imurig.drivers.capture import open_captures
from imurig.drivers.recording import RecordingWriter

BY_ID = [f"dev/serial/by-id/usb-Xsens_Xsens_USB-serial_converter_DB4FE1A{k}-if00-port0" for k in range(4)]
STATUS = "recording /home/someone/experiments/2026-12-23/imurig-live-20261223-154400.mcap  12.3 MB"


@pytest.fixture(scope="module")
def four_ports(tmp_path_factory):
    path = tmp_path_factory.mktemp("fit") / "four.mcap"
    chunks = open_captures(BUNDLED_LOG)[0].chunks[:1500]              # 24 s of the trial
    with RecordingWriter(path, metadata={"protocol": ",".join(["xsens"] * 4), "ports": ",".join(BY_ID)}) as w:
        for t, data in chunks:
            for k, port in enumerate(BY_ID):
                w.write_raw(port, data, 1000.0 + t + 0.001 * k)
    return path


def _box(actor, renderer) -> tuple[float, float, float, float]:
    from imurig.viz.view import _extent

    x, y = actor.GetPosition()
    w, h = _extent(actor, renderer)
    return x, y, x + w, y + h


def _apart(a, b) -> bool:
    return a[2] <= b[0] or b[2] <= a[0] or a[3] <= b[1] or b[3] <= a[1]


@pytest.mark.parametrize("size", [(1024, 768), (800, 600), (640, 480), (480, 360), (320, 240)])
def test_the_hud_fits_the_window(four_ports, tmp_path, size):
    """At every size the HUD lies inside the window and clear of the title, the help and the legend; it shows
    every line whole where they fit (1024x768 down to 640x480) and, smaller, keeps its time lines and cuts long
    lines in the middle. (Before: at 480x360 it began 58 px left of the window, the names and times cut off.)"""
    from PIL import Image

    from _view_helpers import replay_view
    from imurig.viz import keys
    from imurig.viz.scene import new_plotter

    plotter = new_plotter(True, size, "imurig live")
    try:
        view, stream = replay_view(plotter, four_ports, channels={f"imu{k}": p for k, p in enumerate(BY_ID)},
                                   title="imurig replay four.mcap")
        view.bottom_band = 0.13                                     # a replay window's slider
        view.set_help(keys.help_text("live"))
        view.toggle_help()
        view.status_line = lambda: STATUS
        stream.seek(20.0)
        stream.clock.pause()
        view.step()
        png = tmp_path / f"hud_{size[0]}x{size[1]}.png"
        view.save_screenshot(png)
        r = plotter.renderer
        w, h = size
        hud, title, help_box = _box(view._hud, r), _box(view._title, r), _box(view._help, r)
        for box in (hud, title, help_box):
            assert box[0] >= 0 and box[1] >= 0 and box[2] <= w and box[3] <= h, (box, size)
        assert _apart(hud, title) and _apart(hud, help_box), (hud, title, help_box)
        legend = view._legend.box                                   # x, y, width, height (px)
        assert hud[1] >= view._legend.top and legend[1] >= 0 and legend[0] + legend[2] <= w
        assert _apart(hud, (legend[0], legend[1], legend[0] + legend[2], legend[1] + legend[3]))
        shown, full = view._hud.GetInput(), view.hud_text()
        assert "t =" in shown and "replay" in shown and "imu0 (dev/serial/by-id/" in shown
        if w >= 640:
            assert shown == full                                    # nothing cut where it fits
        else:
            assert shown != full and "..." in shown and shown.endswith("12.3 MB")  # a long line's middle cut
            assert "imu3" in shown or "more lines: a larger window shows them" in shown
        img = np.asarray(Image.open(png).convert("RGB")).astype(int)
        assert img.shape[:2] == (h, w)
        ink = img[int(h - hud[3]):int(h - hud[1]), int(hud[0]):int(hud[2])].sum(axis=-1) < 450   # text
        assert ink.mean() > 0.03                                    # the HUD is drawn where it was placed
    finally:
        plotter.close()


def test_fit_lines_cuts_the_middle_and_keeps_the_time_lines():
    from imurig.viz.view import fit_lines

    lines = [f"sensor{k}: 100.0 Hz  3001 samples" for k in range(10)] + ["t =   29.99 s  paused", "replay 30.0 / 75.0 s"]
    assert fit_lines(lines, 80, 20, 10) == lines
    cut = fit_lines(lines, 80, 6, 10)
    assert cut == lines[:3] + ["... 7 more lines: a larger window shows them"] + lines[-2:]
    long = "recording /home/someone/experiments/2026-12-23/imurig-live-20261223-154400.mcap  12.3 MB"
    short, = fit_lines([long], 40, 1, 0)
    assert len(short) == 40 and short.startswith("recording /home") and short.endswith("12.3 MB")


def test_export_screenshot_shows_the_time_asked_for_and_the_file_name(tmp_path, monkeypatch):
    """The poses at --at 40 s of the bundled arm pair: the HUD says t = 40.00 s (was the seconds since the drawn
    window began: 4.00), the title the recording's file name (was the path as given)."""
    from imurig.cli.commands import export
    from imurig.rig.export import export_rig
    from imurig.rig.model import load_rig
    from imurig.viz import view as view_module

    rig = load_rig(REPLAY_LOGS / "arm_pair.toml")
    log = REPLAY_LOGS / "arm_pair_xsens.mcap"
    data = export_rig(rig, log)
    seen = {}

    class Watched(view_module.RibbonView):
        def save_screenshot(self, path):
            super().save_screenshot(path)
            seen["hud"], seen["title"] = self._hud.GetInput(), self._title.GetInput()

    monkeypatch.setattr(view_module, "RibbonView", Watched)           # what draw_export draws with
    export.draw_export(rig, data, tmp_path / "x.png", 40.0, 4.0, export.export_title(str(log)))
    assert "t =    40.00 s" in seen["hud"], seen["hud"]
    assert seen["title"] == "imurig export arm_pair_xsens.mcap"
    assert (tmp_path / "x.png").stat().st_size > 1000


def test_a_movie_starts_at_a_time_and_plays(tmp_path):
    """``--at 60 --length 90`` at x150, 5 fps: frames at replay 60, 90, 120 and 150 s, the first already holding
    the trail up to 60 s; every frame's HUD says x150, none says paused (was: every frame "paused", and a movie
    always began at 0)."""
    import imageio.v2 as imageio

    from _view_helpers import replay_view
    from imurig.viz.run import movie_span, write_movie
    from imurig.viz.scene import new_plotter

    plotter = new_plotter(True, (320, 240), "m")
    huds = []
    try:
        view, stream = replay_view(plotter, BUNDLED_LOG, lean=True)
        start, end = movie_span(stream.duration_s, 60.0, 90.0)
        assert (start, end) == (60.0, 150.0)
        gif = tmp_path / "m.gif"
        n = write_movie(view, stream, gif, 150.0, fps=5, start_s=start, end_s=end,
                        progress=lambda done, total: huds.append((view._hud.GetInput(), stream.position_s)))
    finally:
        plotter.close()
    assert n == 4 and len(imageio.mimread(gif)) == 4
    assert [round(p, 1) for _, p in huds] == [60.0, 90.0, 120.0, 150.0]
    assert all("x150" in text and "paused" not in text for text, _ in huds), huds
    assert "t =    60.00 s" in huds[0][0] or "t =    59.99 s" in huds[0][0], huds[0][0]
    with pytest.raises(Exception, match="outside the replay"):
        movie_span(stream.duration_s, stream.duration_s + 1.0, None)


def test_replay_movie_says_what_it_records(cli, tmp_path):
    gif = tmp_path / "r.gif"
    proc = cli("replay", str(BUNDLED_LOG), "--movie", str(gif), "--speed", "150", "--fps", "5", "--at", "60",
               "--length", "90", "--size", "160x120", "--lean")
    assert "replay 60.0–150.0 s (90.0 s of log at x150: 4 frames, 0.8 s at 5 fps)" in proc.stderr
    assert "wrote" in proc.stderr and "(4 frames: replay 60.0–150.0 s)" in proc.stderr
    bad = cli("replay", str(BUNDLED_LOG), "--screenshot", str(tmp_path / "x.png"), "--length", "5", check=False)
    assert bad.returncode == 1 and "--length" in bad.stderr and "--movie" in bad.stderr
