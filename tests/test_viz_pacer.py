"""The live loop's frame pacing: a frame when data arrive, capped, and never stalled when no data come."""
from __future__ import annotations

import threading
import time

from imurig.viz.run import FramePacer


def test_wakes_when_data_arrive_not_on_a_fixed_grid():
    pacer = FramePacer(max_fps=120, idle_fps=1)      # idle frame only after 1 s: a wake must come from data
    pacer.wait()                                       # first frame
    time.sleep(0.05)
    threading.Timer(0.1, pacer.notify).start()
    t0 = time.monotonic()
    pacer.wait()
    waited = time.monotonic() - t0
    assert 0.08 < waited < 0.6, waited


def test_caps_the_frame_rate_and_keeps_an_idle_rate():
    pacer = FramePacer(max_fps=20, idle_fps=5)
    pacer.wait()
    pacer.notify()                                     # data already waiting: still not before 1/20 s
    t0 = time.monotonic()
    pacer.wait()
    assert time.monotonic() - t0 > 0.04
    t0 = time.monotonic()
    pacer.wait()                                       # no data: an idle frame after about 1/5 s
    assert 0.15 < time.monotonic() - t0 < 1.0
