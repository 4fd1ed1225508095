"""The real window path under Xvfb: ``show(interactive_update=True)`` and one ``update()`` per frame, fed by a
replay; key presses reach the replay controls."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys

import pytest

from conftest import BUNDLED_LOG, ROOT

CHILD = r"""
import json, sys, time
from drivers.capture import open_capture
from drivers.protocols import make_decoder
from drivers.replay import ReplayClock
from viz.run import bind_replay_keys, run_window
from viz.scene import new_plotter
from viz.sources import ReplaySource
from viz.view import RibbonView, ViewOptions

cap = open_capture(sys.argv[1])
clock = ReplayClock(20.0)
source = ReplaySource(cap, lambda: make_decoder("xsens", sensor_id=cap.port), clock)
plotter = new_plotter(False, (480, 360))
view = RibbonView(plotter, source, ViewOptions(lean=True), clock=clock)
view.add_sensor(cap.port)                   # compile shaders and kernels before the clock runs
bind_replay_keys(view, source)
seen = {}

def on_frame(v):
    n = sum(b.sweep.n_samples for b in v.bodies.values())
    seen.setdefault("first_samples", n)
    if v.frames == 25:                      # press space: the replay pauses
        iren = v.plotter.iren.interactor
        iren.SetKeySym("space")
        iren.InvokeEvent("KeyPressEvent")
        seen["paused_at"] = source.position_s
        seen["paused"] = clock.paused
    seen["last_samples"] = n

clock.seek(0.0)
frames = run_window(view, seconds=4.0, on_frame=on_frame)
seen.update(frames=frames, position=source.position_s, offscreen=bool(plotter.off_screen))
print(json.dumps(seen))
"""


@pytest.fixture
def xvfb():
    if shutil.which("Xvfb") is None:
        pytest.skip("Xvfb is not installed (Debian package xvfb)")
    read, write = os.pipe()
    proc = subprocess.Popen(["Xvfb", "-displayfd", str(write), "-screen", "0", "640x480x24", "-nolisten", "tcp"],
                            pass_fds=(write,), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    os.close(write)
    with os.fdopen(read) as f:
        display = f.readline().strip()
    try:
        yield f":{display}"
    finally:
        proc.terminate()
        proc.wait(timeout=10)


def test_window_streams_the_replay_and_takes_keys(xvfb):
    env = {k: v for k, v in os.environ.items() if k != "VTK_DEFAULT_OPENGL_WINDOW"}
    env.update(DISPLAY=xvfb, PYTHONPATH=str(ROOT))
    proc = subprocess.run([sys.executable, "-c", CHILD, str(BUNDLED_LOG)], capture_output=True, text=True,
                          env=env, cwd=ROOT, timeout=120)
    assert proc.returncode == 0, proc.stderr
    seen = json.loads(proc.stdout.strip().splitlines()[-1])
    assert not seen["offscreen"]
    assert seen["frames"] > 12                              # ≥ 3 frames/s through a real X window, even when busy
    assert seen["last_samples"] > seen["first_samples"]     # the trail grew while the window ran
    assert seen["paused"] and abs(seen["position"] - seen["paused_at"]) < 1e-9   # space paused the replay
