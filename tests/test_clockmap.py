"""Device clock -> host clock maps, on the bundled log's real read pattern (16 ms reads of a 460800-baud line),
with the device clock running fast or slow by 100 ppm, and restarted."""
from __future__ import annotations

import numpy as np
import pytest

from conftest import BUNDLED_LOG
from imurig.drivers.capture import clock_pairs, open_capture
from imurig.drivers.clockmap import HostClockMap, offline_clock_map
from imurig.drivers.protocols import make_decoder


@pytest.fixture(scope="module")
def read_pairs():
    """(device time of each read's newest sample, the read's receive time), s, for the whole bundled log."""
    return clock_pairs(open_capture(BUNDLED_LOG), make_decoder("xsens"))


@pytest.mark.parametrize("ppm", [-100.0, 0.0, 100.0])
def test_both_maps_follow_a_drifting_clock(read_pairs, ppm):
    t_dev, t_host = read_pairs
    device = 5000.0 + (t_dev - t_dev[0]) * (1 + ppm * 1e-6)     # a clock of its own, fast or slow
    truth_s = t_dev - t_dev[0] + (t_host - (t_dev - t_dev[0])).min()   # when each sample was taken + fastest delivery
    live = HostClockMap()
    est = np.empty(len(device))
    for i, (d, h) in enumerate(zip(device, t_host)):
        live.update(d, h)
        est[i] = live.to_host(d)
    settled = slice(len(device) // 10, None)
    assert np.abs(est - truth_s)[settled].max() < 3e-3
    assert live.resets == 0
    offline = offline_clock_map(device, t_host)(device)
    assert np.abs(offline - truth_s).max() < 3e-3
    # Without the map, device times are 5000 s off and drift by up to 18 ms over the log.
    assert np.abs(device - truth_s).min() > 1000


def test_live_map_starts_over_when_the_device_restarts(read_pairs):
    t_dev, t_host = read_pairs
    half = len(t_dev) // 2
    device = t_dev.copy()
    device[half:] -= device[half] - 0.5           # powered off and on: its clock starts again from 0.5 s
    live = HostClockMap()
    for d, h in zip(device, t_host):
        live.update(d, h)
    assert live.resets == 1
    assert live.to_host(device[-1]) == pytest.approx(t_host[-1], abs=20e-3)
