"""The real window path under Xvfb: ``show(interactive_update=True)`` and one ``update()`` per frame, fed by a
replay; key presses reach the replay controls."""
from __future__ import annotations

import json
import struct
import subprocess
import sys

import numpy as np
import pytest

from _xvfb_helpers import NO_X_CONNECTION, window_env, xvfb  # noqa: F401 (the fixture)
from conftest import BUNDLED_LOG, ROOT

#: a child's replay window: argv[1] the log, replayed at SPEED × real time, in a SIZE window
REPLAY_WINDOW = r"""
import json, sys, time
import numpy as np
from imurig.drivers.replay import ReplayClock
from imurig.drivers.sources import open_replay
from imurig.rig.model import default_rig
from imurig.rig.stream import RigStream
from imurig.viz.run import bind_replay_keys, run_window
from imurig.viz.scene import new_plotter
from imurig.viz.view import RibbonView, ViewOptions

clock = ReplayClock(SPEED)
replay = open_replay(sys.argv[1], clock=clock)
rig = default_rig(next(iter(replay.channels)))
stream = RigStream(rig, replay.sources, replay=replay)
plotter = new_plotter(False, SIZE)
plotter.ren_win.SetPosition(0, 0)
view = RibbonView(plotter, rig, ViewOptions(lean=True), frames=stream.step, playback=stream)
"""

CHILD = REPLAY_WINDOW.replace("SPEED", "20.0").replace("SIZE", "(480, 360)") + r"""
bind_replay_keys(view, stream)
seen = {}

def on_frame(v):
    n = v.rig_scene.n_samples
    seen.setdefault("first_samples", n)
    if v.frames_drawn == 25:                      # press space: the replay pauses
        iren = v.plotter.iren.interactor
        iren.SetKeySym("space")
        iren.InvokeEvent("KeyPressEvent")
        seen["paused_at"] = stream.position_s
        seen["paused"] = clock.paused
    seen["last_samples"] = n

clock.seek(0.0)
frames = run_window(view, seconds=4.0, on_frame=on_frame)
seen.update(frames=frames, position=stream.position_s, offscreen=bool(plotter.off_screen))
print(json.dumps(seen))
"""


def _window_child(script: str, xvfb) -> dict:
    """Run a replay-window ``script`` in a child on the Xvfb ``xvfb`` and return the JSON of its last line."""
    for _ in range(2):           # a loaded machine now and then refuses a connection: VTK falls back offscreen
        proc = subprocess.run([sys.executable, "-c", script, str(BUNDLED_LOG)], capture_output=True, text=True,
                              env=window_env(xvfb), cwd=ROOT, timeout=120)
        if NO_X_CONNECTION not in proc.stderr:
            break
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_window_streams_the_replay_and_takes_keys(xvfb):
    seen = _window_child(CHILD, xvfb)
    assert not seen["offscreen"]
    assert seen["frames"] > 12                              # ≥ 3 frames/s through a real X window, even when busy
    assert seen["last_samples"] > seen["first_samples"]     # the trail grew while the window ran
    assert seen["paused"] and abs(seen["position"] - seen["paused_at"]) < 1e-9   # space paused the replay


def test_a_window_the_x_server_refuses_is_asked_again_then_named(xvfb):
    """When VTK cannot get its X window it silently gives an EGL one, which has no events (pyvista then fails in
    the first update). new_plotter asks again a few times and then says which display refused, as one InputError.
    Forced here by VTK_DEFAULT_OPENGL_WINDOW=vtkEGLRenderWindow on a display that works."""
    env = window_env(xvfb)
    env["VTK_DEFAULT_OPENGL_WINDOW"] = "vtkEGLRenderWindow"
    code = ("from imurig.viz.scene import new_plotter\n"
            "try:\n    new_plotter(False, (320, 240))\n"
            "except Exception as exc:\n    print(type(exc).__name__, exc.param, exc)\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=ROOT,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == (f"InputError off_screen the X server at DISPLAY={xvfb} refused the window 4 times "
                                   "(VTK fell back to an offscreen EGL window); try again, or render off screen")
    # and the same display gives a real X window when nothing forces EGL
    code = "from imurig.viz.scene import new_plotter\nprint(new_plotter(False, (320, 240)).ren_win.GetClassName())\n"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=window_env(xvfb),
                          cwd=ROOT, timeout=120)
    assert proc.stdout.strip().splitlines()[-1] == "vtkXOpenGLRenderWindow", proc.stderr


SHOWN_CHILD = REPLAY_WINDOW.replace("SPEED", "4.0").replace("SIZE", "(320, 240)") + r"""
plotter.show(interactive_update=True, auto_close=False)
clock.seek(0.0)
for k in range(3):
    for _ in range(20):
        view.step()
        plotter.update(1, force_redraw=True)
    time.sleep(0.3)                     # the X server has drawn the last frame's image
    np.save(f"{sys.argv[2]}/shot{k}.npy", plotter.screenshot(return_img=True))
    with open(f"{sys.argv[3]}/Xvfb_screen0", "rb") as f, open(f"{sys.argv[2]}/screen{k}.xwd", "wb") as g:
        g.write(f.read())
print(plotter.ren_win.GetFrameBlitMode())
"""


def _xwd_rgb(path) -> np.ndarray:
    """The (h, w, 3) RGB pixels of Xvfb's screen file (XWD, 32 bits a pixel, BGRX in memory)."""
    data = path.read_bytes()
    header_size, = struct.unpack(">I", data[:4])
    width, height = struct.unpack(">II", data[16:24])
    bytes_per_line, = struct.unpack(">I", data[48:52])
    colours, = struct.unpack(">I", data[76:80])
    start = header_size + colours * 12
    pixels = np.frombuffer(data[start:start + bytes_per_line * height], np.uint8).reshape(height, bytes_per_line)
    return pixels[:, :width * 4].reshape(height, width, 4)[:, :, 2::-1]


def test_the_window_shows_the_frames_vtk_drew(tmp_path):
    """new_plotter's windows end each frame with a colour blit alone (no depth copy into the window): what the X
    server shows must be VTK's picture, pixel for pixel, frame after frame of a moving replay."""
    from imurig.cli.bench._window import NoWindow, private_xvfb

    screens = tmp_path / "fb"
    screens.mkdir()
    try:
        with private_xvfb("640x480x24", framebuffer_dir=str(screens)) as display:
            proc = subprocess.run([sys.executable, "-c", SHOWN_CHILD, str(BUNDLED_LOG), str(tmp_path), str(screens)],
                                  capture_output=True, text=True, env=window_env(display), cwd=ROOT, timeout=120)
    except NoWindow as exc:
        pytest.skip(str(exc))
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().splitlines()[-1] == "1"           # vtkOpenGLRenderWindow.BlitToCurrent
    previous = None
    for k in range(3):
        shot = np.load(tmp_path / f"shot{k}.npy")
        shown = _xwd_rgb(tmp_path / f"screen{k}.xwd")[:shot.shape[0], :shot.shape[1]]
        assert shot.shape == (240, 320, 3)
        assert np.array_equal(shown, shot), f"frame set {k}: {np.mean(shown != shot):.1%} of the values differ"
        assert shot.std() > 10                                   # a picture, not a blank window
        if previous is not None:
            assert not np.array_equal(shot, previous)            # the trail moved between the checks
        previous = shot


#: a paused replay in the default (full) scene: the loop runs, nothing the view draws changes
IDLE_WINDOW = REPLAY_WINDOW.replace("SPEED", "1.0").replace("SIZE", "(480, 360)").replace(
    "ViewOptions(lean=True)", "ViewOptions(trail_s=6.0, hud_interval_s=60.0)") + r"""
clock.seek(0.0)
clock.pause()
turns = []
rendered = []
plotter.render_window.AddObserver("EndEvent", lambda *_: rendered.append(time.monotonic()))
frames = run_window(view, seconds=2.0, on_frame=lambda v: turns.append(1))
print(json.dumps({"turns": len(turns), "rendered": len(rendered), "frames": frames,
                  "offscreen": bool(plotter.off_screen)}))
"""


def test_the_window_loop_does_not_render_when_nothing_changed(xvfb):
    """A paused replay (and a live window between samples) only handles events: each frame a software renderer
    draws costs ~10 ms of CPU that the readers and the next frame need."""
    seen = _window_child(IDLE_WINDOW, xvfb)
    assert not seen["offscreen"]
    assert seen["turns"] > 20                      # the loop kept turning (events handled) ...
    assert seen["rendered"] <= 4                   # ... but rendered only the first frames (HUD every 60 s)
    assert seen["frames"] <= seen["rendered"]
