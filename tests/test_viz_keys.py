"""The window's keys, sent to the real window under Xvfb the way a keyboard sends them (xdotool), each checked by
its effect: in a replay window t, T, f, h, +, space and q; in ``imurig live`` itself m, r and q (the marks and the
hole are read back from the recording)."""
from __future__ import annotations

import json
import sys
import time

import numpy as np

from _serial_helpers import broad_chunks
from _xvfb_helpers import find_window, keyboard, press, start_window_child, xvfb  # noqa: F401 (the fixtures)
from conftest import BUNDLED_LOG, ROOT
from imurig import quat
from imurig.drivers.pty_feeder import PtyFeeder
from imurig.drivers.recording import read_recording
from imurig.rig.check import metrics

CHILD = r"""
import json, sys
import numpy as np
from imurig.drivers.replay import ReplayClock
from imurig.drivers.sources import open_replay
from imurig.rig.model import default_rig
from imurig.rig.stream import RigStream
from imurig.viz.run import bind_replay_keys, run_window
from imurig.viz.scene import new_plotter
from imurig.viz.view import RibbonView, ViewOptions

clock = ReplayClock(2.0)
replay = open_replay(sys.argv[1], clock=clock)
rig = default_rig(next(iter(replay.channels)))
stream = RigStream(rig, replay.sources, replay=replay)
title = "imurig keys test"
plotter = new_plotter(False, (480, 360), title=title)
view = RibbonView(plotter, rig, ViewOptions(lean=True, trail_s=6.0, title=title), frames=stream.step,
                  playback=stream)
bind_replay_keys(view, stream)
seen = {"tares": [], "follow_cameras": [], "help": [], "speed": [], "paused": [], "messages": []}
last = {"rotations": {}, "samples": 0, "await": None}

def on_frame(v):
    if v.frames_drawn == 15:
        print("ready", flush=True)
    rotations = {s: r.tolist() for s, r in stream.tare_rotations.items()}
    if rotations != last["rotations"]:
        last["rotations"] = rotations
        seen["tares"].append({"kind": stream.tared, "rotation": rotations, "before": last["samples"]})
        last["await"] = seen["tares"][-1]
    f = v.last_frame
    if last["await"] is not None and f is not None and len(f):
        last["await"]["first_pose"] = f.q_ref_body["body"][0].tolist()
        last["await"]["samples_after"] = v.rig_scene.n_samples
        last["await"] = None
    last["samples"] = v.rig_scene.n_samples
    if v.options.follow:
        seen["follow_cameras"].append([list(map(float, p)) for p in v.plotter.camera_position][0])
    seen["help"].append(v._help.GetInput())
    seen["speed"].append(clock.speed)
    seen["paused"].append(clock.paused)
    seen["messages"].append(v._say.GetInput())

clock.seek(0.0)
frames = run_window(view, seconds=90.0, on_frame=on_frame)
seen.update(frames=frames, quit=view.quit_requested)
print(json.dumps(seen), flush=True)
"""


def test_replay_window_keys(keyboard):
    xvfb = keyboard
    proc = start_window_child([sys.executable, "-c", CHILD, str(BUNDLED_LOG)], xvfb, ready="ready", cwd=ROOT)
    try:
        window = find_window(xvfb, "imurig keys test")
        time.sleep(1.0)                                  # some motion drawn before the first tare
        started = time.monotonic()
        press(xvfb, window, "t", "shift+t", "f", "h", "plus", "space", "q")
        out, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 0, err
    seen = json.loads(out.strip().splitlines()[-1])
    assert seen["quit"] and time.monotonic() - started < 60            # q ended the loop, long before 90 s
    full, heading = seen["tares"]
    # t: the body is at its rig pose (identity here) from the next pose on, and the trails start again
    assert full["kind"] == "full" and full["samples_after"] < full["before"]
    assert np.degrees(quat.angle_between_rad(np.array(full["first_pose"]), quat.IDENTITY)) < 10.0
    # T: a turn about world z only, after which the heading is the pose's (the tilt is the body's own)
    turn = np.array(heading["rotation"]["ttyUSB0"])
    assert heading["kind"] == "heading"
    q_heading_only = quat.multiply(turn, quat.conjugate(np.array(full["rotation"]["ttyUSB0"])))
    assert np.abs(quat.canonical(q_heading_only)[1:3]).max() < 1e-9
    first = np.array(heading["first_pose"])[None]
    assert np.degrees(metrics.error_angles(first, quat.IDENTITY[None]).heading_rad[0]) < 10.0
    # f: the camera follows the pointer (it moves from frame to frame); h: the help lists the keys
    cameras = np.array(seen["follow_cameras"])
    assert len(cameras) > 3 and np.ptp(cameras, axis=0).max() > 1e-3
    assert any("tare" in text and "quit" in text for text in seen["help"])
    # +: twice the speed (pyvista's own "+", the line width, does not run); space: paused
    assert 4.0 in seen["speed"] and seen["paused"][-1]
    assert any(m.startswith("tare:") for m in seen["messages"]) and "paused" in seen["messages"]


def test_live_window_keys_mark_and_pause_the_recording(keyboard, tmp_path):
    xvfb = keyboard
    link = tmp_path / "ttyIMU"
    feeder = PtyFeeder(broad_chunks(1500, start=3000), speed=1.0, link=link).start()      # 24 s of motion
    out = tmp_path / "live.mcap"
    proc = start_window_child([sys.executable, "-m", "imurig.cli", "live", "--port", str(link), "--baud", "115200",
                               "--protocol", "xsens", "-o", str(out), "--overwrite", "--duration", "90", "--size", "480x360",
                               "--lean"], xvfb, cwd=ROOT)
    try:
        window = find_window(xvfb, "imurig live", proc=proc)
        time.sleep(1.5)
        started = time.monotonic()
        press(xvfb, window, "m", "r")
        time.sleep(1.5)                                  # ~90 reads not recorded
        press(xvfb, window, "r", "m", "t", "q")
        _, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
        feeder.close()
    assert proc.returncode == 0, err
    assert time.monotonic() - started < 60                               # q, not the 90 s duration
    for line in ("mark 1 at", "recording paused", "recording resumed", "mark 2 at", "recording closed (q)"):
        assert line in err, err
    assert "Traceback" not in err
    rec = read_recording(out)
    assert not rec.truncated
    marks = [e for _, e in rec.events if e["event"] == "mark"]
    assert [m["number"] for m in marks] == [1, 2]
    t_paused = [t for t, e in rec.events if e["event"] == "record_paused"]
    t_resumed = [t for t, e in rec.events if e["event"] == "record_resumed"]
    assert len(t_paused) == len(t_resumed) == 1 and t_resumed[0] - t_paused[0] > 1.0e9
    reads = [t for t, _ in rec.raw[str(link).strip("/")]]
    assert not any(t_paused[0] < t < t_resumed[0] for t in reads)      # the hole where recording was paused
    assert sum(t < t_paused[0] for t in reads) > 10 and sum(t > t_resumed[0] for t in reads) > 10
    mark_times = [t for t, e in rec.events if e["event"] == "mark"]
    assert mark_times[0] < t_paused[0] < t_resumed[0] < mark_times[1]


def test_a_bound_key_is_taken_from_pyvista_and_vtk():
    """Offscreen, the same interactor events a window gets: once bound, VTK's own r (reset camera; live binds r)
    and pyvista's own + (line width; replay binds +) do nothing but ours, while a key left unbound (w: wireframe)
    keeps VTK's meaning. Unbound, r does reset the camera (so the check can fail)."""
    from _view_helpers import replay_view
    from imurig.rig.model import default_rig
    from imurig.viz.run import bind_live_keys, bind_replay_keys
    from imurig.viz.scene import new_plotter
    from imurig.viz.view import RibbonView, ViewOptions

    def char(plotter, key):
        iren = plotter.iren.interactor
        iren.SetKeySym(key)
        iren.SetKeyCode(key[0] if len(key) == 1 else "\0")
        iren.InvokeEvent("KeyPressEvent")
        iren.InvokeEvent("CharEvent")

    far = [(30.0, -2.0, 4.0), (0.5, 0.5, 0.0), (0.0, 0.0, 1.0)]
    for bound in (False, True):
        plotter = new_plotter(True, (320, 240))
        view = RibbonView(plotter, default_rig("imu"), ViewOptions(lean=True))
        if bound:
            bind_live_keys(view, stream=None)
            assert len(plotter.iren._key_press_event_callbacks["r"]) == 1
        plotter.camera_position = far
        char(plotter, "r")
        moved = np.abs(np.array(plotter.camera_position[0]) - far[0]).max() > 1e-6
        assert moved != bound                      # unbound: VTK reset the camera; bound: only ours ran
        if bound:
            assert view._say.GetInput().startswith("not recording")
            char(plotter, "w")
            assert view.rig_scene.actors[0].prop.GetRepresentationAsString() == "Wireframe"
        plotter.close()
    plotter = new_plotter(True, (320, 240))
    view, stream = replay_view(plotter, BUNDLED_LOG, lean=True)
    bind_replay_keys(view, stream)
    width = view.rig_scene.actors[0].prop.line_width
    char(plotter, "plus")
    assert view.rig_scene.actors[0].prop.line_width == width and stream.clock.speed == 2.0
    assert view._say.GetInput() == "speed x2"
    plotter.close()
