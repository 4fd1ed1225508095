"""The shared reader thread (drivers/read_loop.py) with many ports: its pass interval grows with the ports it reads,
and nothing is lost for it."""
from __future__ import annotations

import time

from _serial_helpers import broad_chunks, reference_samples, wait_until
from imurig.drivers.pty_feeder import PtyFeeder
from imurig.drivers.read_loop import LOOP_INTERVAL_S, PORTS_PER_INTERVAL, ReadLoop
from imurig.drivers.serial_source import SerialSource


def test_the_pass_interval_grows_by_one_interval_per_started_two_ports():
    loop = ReadLoop()
    try:
        assert PORTS_PER_INTERVAL == 2          # (4 before issue 29: reads of 8 frames at 8 ports, read as runs)
        assert [loop.pass_interval_s(n) for n in (0, 1, 2, 3, 8, 9, 16)] == [
            LOOP_INTERVAL_S, LOOP_INTERVAL_S, LOOP_INTERVAL_S, 2 * LOOP_INTERVAL_S, 4 * LOOP_INTERVAL_S,
            5 * LOOP_INTERVAL_S, 8 * LOOP_INTERVAL_S]
    finally:
        loop.close()


def test_eight_ports_are_read_every_8_ms_and_every_sample_arrives():
    """Eight ports on one loop, each written every 1 ms (BROAD trial 07's recorded reads, 3 frames each, at 16× their
    pace: 3 kHz of frames per port). While it reads all eight the loop passes over them at most every 8 ms (2 ms
    for 1–2 ports), which a 2 ms interval would have done four times as often; each port's samples all arrive, in
    order, as an offline decode of what reached it."""
    loop = ReadLoop()
    feeders = [PtyFeeder(broad_chunks(1500, start=100 * i), speed=16.0) for i in range(8)]
    sources = [SerialSource(f.port_path, 921600, "xsens", sensor_id=f"s{i}", read_loop=loop)
               for i, f in enumerate(feeders)]
    try:
        for src in sources:
            src.start()
        assert wait_until(lambda: loop.members == 8)
        for f in feeders:
            f.start()
        assert wait_until(lambda: all(src.status.reads > 0 for src in sources))
        passes0, t0 = loop.passes, time.monotonic()
        assert wait_until(lambda: all(f.done.is_set() for f in feeders), timeout_s=30.0)
        passes_per_s = (loop.passes - passes0) / (time.monotonic() - t0)
        assert wait_until(lambda: all(src.status.bytes_in == len(f.written_bytes())
                                      for src, f in zip(sources, feeders)))
    finally:
        for src in sources:
            src.stop()
        for f in feeders:
            f.close()
        loop.close()
    assert 0 < passes_per_s <= 1.2 / (4 * LOOP_INTERVAL_S), passes_per_s
    for i, (src, f) in enumerate(zip(sources, feeders)):
        expected = reference_samples([f.written], f"s{i}")
        assert len(expected) > 4000 and src.drain() == expected


def test_a_link_in_the_loop_that_reads_nothing_after_a_wake_up_goes_on():
    """A link's read may find nothing although its descriptor woke the loop (a BLE link leaves a wake-up behind a
    notification it already handed over): that pass reads nothing, and the source goes on (no failure)."""
    from imurig.drivers.link_feeder import free_udp_port
    from imurig.drivers.protocols import make_decoder

    src = SerialSource(f"udp://127.0.0.1:{free_udp_port()}", None, "xsens", sensor_id="imu")
    src.decoder = make_decoder("xsens", sensor_id="imu")
    src._open(src.port)
    try:
        assert src._loop_read(time.monotonic()) is True        # nothing was sent: an empty read
        assert src.status.failure == "" and src.status.connected
    finally:
        src._close("test")
