"""viz.run.StepAhead: the stream's step run on a thread of its own while the window renders (many sensors), against
the same stream stepped in the frame, on the bundled recording."""
from __future__ import annotations

import sys
import threading

import numpy as np
import pytest

from conftest import BUNDLED_LOG
from imurig.drivers.replay import ReplayClock
from imurig.drivers.sources import open_replay
from imurig.rig.model import default_rig
from imurig.rig.stream import RigStream
from imurig.viz.run import STEP_AHEAD_SWITCH_S, StepAhead

TIMES_S = np.arange(0.5, 12.0, 0.35)       # where each frame's clock stands (s of the replay)


def _replay_stream():
    clock = ReplayClock(1.0, paused=True)
    replay = open_replay(str(BUNDLED_LOG), clock=clock)
    rig = default_rig(next(iter(replay.channels)))
    return clock, RigStream(rig, replay.sources, replay=replay)


def _poses(frames) -> tuple[np.ndarray, np.ndarray]:
    frames = [f for f in frames if len(f)]
    body = next(iter(frames[0].q_ref_body))
    return np.concatenate([f.t_s for f in frames]), np.vstack([f.q_ref_body[body] for f in frames])


def test_frames_posed_ahead_are_the_frames_posed_in_the_frame():
    clock_a, inline = _replay_stream()
    clock_b, stream = _replay_stream()
    threads = set()

    def step():
        threads.add(threading.get_ident())
        return stream.step()

    ahead = StepAhead(step, ahead_from_s=-1.0, ahead_until_s=-2.0)   # ahead from the first step on
    got, want = [], []
    switch_s = sys.getswitchinterval()
    try:
        for t in TIMES_S:
            clock_a.seek(t)
            want.append(inline.step())
            clock_b.seek(t)
            if not ahead.ahead:
                got.append(ahead())          # the first frame: posed here, which measures the step
                continue
            ahead.start()                    # (where the window would render)
            assert sys.getswitchinterval() == min(switch_s, STEP_AHEAD_SWITCH_S)
            got.append(ahead())
    finally:
        ahead.close()
    assert sys.getswitchinterval() == switch_s
    assert ahead.steps_ahead == len(TIMES_S) - 1
    assert len(threads) == 2 and threading.get_ident() in threads
    t_want, q_want = _poses(want)
    t_got, q_got = _poses(got)
    assert len(t_want) > 1000
    np.testing.assert_array_equal(t_got, t_want)
    np.testing.assert_array_equal(q_got, q_want)


def test_a_cheap_step_stays_in_the_frame_and_a_dear_one_goes_ahead():
    clock, stream = _replay_stream()
    ahead = StepAhead(stream.step, ahead_from_s=1.0, ahead_until_s=0.5)   # no real step costs 1 s
    try:
        for t in TIMES_S[:6]:
            clock.seek(t)
            ahead.start()
            ahead()
        assert not ahead.ahead and ahead.steps_ahead == 0 and 0.0 < ahead.cost_s < 1.0
        ahead.ahead_from_s, ahead.ahead_until_s = ahead.cost_s / 100, ahead.cost_s / 200
        clock.seek(TIMES_S[6])
        ahead()                              # measured again, now dear: ahead from the next render on
        assert ahead.ahead
        clock.seek(TIMES_S[7])
        ahead.start()
        assert len(ahead()) > 0 and ahead.steps_ahead == 1
        ahead.ahead_from_s, ahead.ahead_until_s = 1.0, 0.5
        for t in TIMES_S[8:30]:              # cheap again: back in the frame once the smoothed cost falls
            clock.seek(t)
            ahead.start()
            ahead()
        assert not ahead.ahead
    finally:
        ahead.close()


def test_an_error_in_the_step_ahead_comes_out_of_the_next_frame_and_keys_wait_for_the_step():
    clock, stream = _replay_stream()
    release = threading.Event()
    calls = []

    def step():
        calls.append(threading.get_ident())
        if len(calls) == 2:
            release.wait(5.0)
            raise ValueError("ttyUSB0: the stream failed")
        return stream.step()

    ahead = StepAhead(step, ahead_from_s=-1.0, ahead_until_s=-2.0)
    try:
        clock.seek(2.0)
        ahead()
        ahead.start()                        # the second step runs ahead and fails once released
        order = []
        tare = ahead.guarded(lambda: order.append("tare") or "tared")
        threading.Timer(0.2, lambda: (order.append("released"), release.set())).start()
        assert tare() == "tared"
        assert order == ["released", "tare"]  # the key waited for the step under way
        with pytest.raises(ValueError, match="ttyUSB0"):
            ahead()
        clock.seek(3.0)
        assert len(ahead()) > 0              # and the stream goes on
    finally:
        ahead.close()
    assert not ahead._thread.is_alive()
