"""A replay serves each channel's rows from its one decode (``DecodedReplaySource``): at every moment of the replay
clock, after seeks back and forth, the rows and the source's status are those of feeding each chunk to a fresh live
decoder as the clock passes it (``ReplaySource``), on real captures of four protocols: a bundled Xsens recording,
Xsens packets of every kind, a VectorNav binary log, WitMotion BLE frames (host-clocked)."""
from __future__ import annotations

import numpy as np
import pytest

from conftest import DATA, ROOT
from imurig.drivers.decoded_replay import DecodedReplaySource
from imurig.drivers.protocols import make_decoder
from imurig.drivers.replay import ReplayClock
from imurig.drivers.sample import samples_to_block
from imurig.drivers.sources import ReplaySource, open_replay

CAPTURES = [(ROOT / "replay_logs" / "broad07_xsens.mcap", None),
            (DATA / "xsens" / "all_packets_concatenated.bin", "xsens"),
            (DATA / "vectornav" / "vn100_binary_packets_F00294.bin", "vectornav"),
            (DATA / "witmotion" / "wt901blecl50_ble_0x61_frames.bin", "witmotion-ble")]
COLUMNS = ("t_s", "gyro_rad_s", "accel_m_s2", "mag", "flags", "counter", "quat_wxyz", "delta_theta_rad")


def _same_rows(got, want_samples) -> int:
    """The decoded source's block against the live decoder's samples of the same span; returns the rows."""
    want = samples_to_block(want_samples)
    assert len(got) == len(want)
    if not len(want):
        return 0
    for name in COLUMNS:
        a, b = getattr(got, name), getattr(want, name)
        if b is None:                       # the span had none of it: the whole capture's column is NaN there
            assert a is None or (np.issubdtype(a.dtype, np.floating) and np.isnan(a).all()), name
        else:
            np.testing.assert_array_equal(a, b, err_msg=name)
    assert got.sensor_id == want.sensor_id
    return len(want)


@pytest.mark.parametrize("path, protocol", CAPTURES, ids=[p.name for p, _ in CAPTURES])
def test_the_decoded_rows_and_counters_are_the_live_decoders_at_every_moment(path, protocol):
    replay = open_replay(path, protocol=protocol, clock=ReplayClock(1.0, paused=True))
    (sensor, channel), = replay.channels.items()
    decoded = replay.sources[sensor]
    assert isinstance(decoded, DecodedReplaySource)
    live_clock = ReplayClock(1.0, paused=True)
    live = ReplaySource(channel.capture, lambda: make_decoder(channel.protocol, sensor_id=sensor), live_clock)
    duration = decoded.duration_s
    assert duration == live.duration_s > 0
    # forward in uneven steps, back to a third, on past the end (the flush)
    times = [*np.linspace(0.0, 0.6 * duration, 7)[1:], 0.33 * duration, *np.linspace(0.4, 1.2, 5) * duration]
    rows = 0
    for k, t in enumerate(times):
        if k and t < times[k - 1]:
            decoded.seek(t)
            live.seek(t)
        else:
            replay.clock.seek(t)
            live_clock.seek(t)
        rows += _same_rows(decoded.drain_block(), live.drain())
        assert decoded.status == live.status, t
        assert decoded.finished == live.finished
    assert decoded.finished and rows > 0 and decoded.status.samples > 0
    assert decoded.drain_block().rows(0, 0) is not None and len(decoded.drain_block()) == 0   # nothing twice
