"""Paced replay: the same samples as a direct decode, in order, at the recorded times scaled by speed; seek."""
from __future__ import annotations

import bisect
import math
import time

import pytest

from _recording_helpers import PORT, bundled_chunks, write_with_sizes
from conftest import DATA
from imurig.drivers.capture import decode_capture, open_capture
from imurig.drivers.protocols import make_decoder
from imurig.drivers.replay import Replayer, ReplayClock


@pytest.fixture(scope="module")
def capture(tmp_path_factory):
    """≈6 s of real reads (16 ms apart) as a recording."""
    path = tmp_path_factory.mktemp("replay") / "six_seconds.mcap"
    write_with_sizes(path, bundled_chunks()[:380])
    return open_capture(path)


def _factory():
    return make_decoder("xsens", sensor_id=PORT)


def _per_chunk(capture):
    """Samples completed by each chunk, decoding directly (the reference)."""
    decoder = _factory()
    per_chunk = [decoder.feed(data, t) for t, data in capture.chunks]
    return per_chunk, decoder.flush()


def test_as_fast_as_possible_equals_direct_decode(capture):
    replayer = Replayer(capture, _factory)
    clock = ReplayClock(speed=math.inf)
    got = replayer.samples_until(clock.now())
    assert got == decode_capture(capture, _factory()) and len(got) > 1000
    assert replayer.finished and replayer.samples_until(math.inf) == []
    assert replayer.stats.checksum_errors == 0 and replayer.stats.samples == len(got)


def test_paced_replay_delivers_samples_at_recorded_times_scaled_by_speed(capture):
    speed = 25.0
    per_chunk, tail = _per_chunk(capture)
    times = [t for t, _ in capture.chunks]
    replayer = Replayer(capture, _factory)
    clock = ReplayClock(speed=speed)
    wall0 = time.monotonic()
    delivered, first_seen_wall = [], {}
    deadline = wall0 + replayer.duration_s / speed + 5.0
    while not replayer.finished:
        now = clock.now()
        before = replayer.chunks_fed
        delivered.extend(replayer.samples_until(now))
        # exactly the chunks received by `now` have been fed, never one more
        assert replayer.chunks_fed == bisect.bisect_right(times, now)
        wall = time.monotonic() - wall0
        for i in range(before, replayer.chunks_fed):
            first_seen_wall[i] = wall
        assert time.monotonic() < deadline
        time.sleep(0.002)                       # a frame
    assert delivered == [s for chunk in per_chunk for s in chunk] + tail
    lateness = [first_seen_wall[i] - times[i] / speed for i in range(len(times))]
    assert min(lateness) >= -1e-3, "a chunk came before its time"
    assert sorted(lateness)[len(lateness) // 2] < 0.01 and max(lateness) < 0.1


def test_seek_gives_the_samples_of_decoding_from_the_start(capture):
    per_chunk, tail = _per_chunk(capture)
    times = [t for t, _ in capture.chunks]
    replayer = Replayer(capture, _factory)
    replayer.samples_until(4.0)
    for t in (2.5, 0.0, 5.0, 1.0, times[100], -1.0):        # backward, forward, on a chunk, before the start
        k = bisect.bisect_right(times, t)
        assert replayer.seek(t) == [s for chunk in per_chunk[:k] for s in chunk]
        assert replayer.chunks_fed == k
        rest = replayer.samples_until(math.inf)
        assert rest == [s for chunk in per_chunk[k:] for s in chunk] + tail


def test_frame_budget_spreads_the_work(capture):
    replayer = Replayer(capture, _factory)
    got = []
    calls = 0
    while not replayer.finished:
        got.extend(replayer.samples_until(math.inf, max_chunks=50))
        calls += 1
    assert calls == math.ceil(len(capture.chunks) / 50) and got == decode_capture(capture, _factory())


def test_plain_byte_capture_replays_with_synthetic_times(tmp_path):
    raw = tmp_path / "resync.bin"
    raw.write_bytes((DATA / "xsens" / "resync_test_garbage_prefix.bin").read_bytes())
    cap = open_capture(raw)
    assert cap.synthetic_times and len(cap.chunks) >= 1
    replayer = Replayer(cap, _factory)
    assert replayer.samples_until(replayer.duration_s) == decode_capture(cap, _factory())
    assert replayer.stats.frames == 18          # the 18 valid Xbus messages behind the garbage prefix


def test_clock_speed_pause_resume_seek():
    wall = [100.0]
    clock = ReplayClock(speed=2.0, time_source=lambda: wall[0])
    assert clock.now() == 0.0
    wall[0] += 1.5
    assert clock.now() == 3.0
    clock.pause()
    wall[0] += 10.0
    assert clock.paused and clock.now() == 3.0
    clock.resume()
    wall[0] += 0.5
    assert clock.now() == 4.0
    clock.set_speed(0.5)
    wall[0] += 2.0
    assert clock.now() == 5.0
    clock.seek(1.0)
    assert clock.now() == 1.0
    wall[0] += 4.0
    assert clock.now() == 3.0
    clock.pause()
    clock.seek(7.0)
    wall[0] += 1.0
    assert clock.now() == 7.0
    assert ReplayClock(speed=math.inf).now() == math.inf
    with pytest.raises(ValueError, match="speed must be > 0"):
        ReplayClock(speed=0)


@pytest.fixture(scope="module")
def long_capture(tmp_path_factory):
    """≈50 s of real reads: several decoder checkpoints."""
    path = tmp_path_factory.mktemp("replay") / "fifty_seconds.mcap"
    write_with_sizes(path, bundled_chunks()[:3100])
    return open_capture(path)


def test_seek_back_uses_the_cache_and_a_checkpoint(long_capture):
    from imurig.drivers.replay import CHECKPOINT_EVERY_CHUNKS

    per_chunk, tail = _per_chunk(long_capture)
    times = [t for t, _ in long_capture.chunks]
    replayer = Replayer(long_capture, _factory)
    replayer.samples_until(math.inf)
    for t in (31.7, 3.0, times[2048], times[2047], 49.0, 0.0, math.inf, 20.0):
        k = bisect.bisect_right(times, t)
        expected = [s for chunk in per_chunk[:k] for s in chunk] + (tail if math.isinf(t) else [])
        assert replayer.seek(t) == expected
        assert replayer.last_seek_chunks_decoded < CHECKPOINT_EVERY_CHUNKS
        assert replayer.stats == _stats_after(long_capture, k, flushed=math.isinf(t))
        rest = replayer.samples_until(math.inf)
        assert rest == ([s for chunk in per_chunk[k:] for s in chunk] + tail if not math.isinf(t) else [])


def _stats_after(capture, k, flushed):
    decoder = _factory()
    for t, data in capture.chunks[:k]:
        decoder.feed(data, t)
    if flushed:
        decoder.flush()
    return decoder.stats


class _Uncopyable:
    """A decoder that holds a lock (cannot be deep-copied): seeks must fall back to decoding from the start."""

    def __init__(self):
        import threading

        self.inner, self.lock = _factory(), threading.Lock()
        self.stats = self.inner.stats

    def feed(self, data, rx_time_s=None):
        return self.inner.feed(data, rx_time_s)

    def flush(self):
        return self.inner.flush()


@pytest.mark.parametrize("make, cache", [(_Uncopyable, 500_000), (_factory, 1000), (_factory, 0)])
def test_seek_falls_back_to_decoding_from_the_start(long_capture, make, cache):
    per_chunk, tail = _per_chunk(long_capture)
    times = [t for t, _ in long_capture.chunks]
    replayer = Replayer(long_capture, make, cache_samples=cache)
    replayer.samples_until(40.0)
    for t in (35.0, 12.0):
        k = bisect.bisect_right(times, t)
        assert replayer.seek(t) == [s for chunk in per_chunk[:k] for s in chunk]
        assert replayer.last_seek_chunks_decoded == k
    assert replayer.samples_until(math.inf) == [s for chunk in per_chunk[k:] for s in chunk] + tail
