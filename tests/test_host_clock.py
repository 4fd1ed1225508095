"""Host-clocked sensors keep every sample: the host clock spreads a read's samples at the stream's rate.

Sans-I/O first (the clock on receive times paced like a pty's reads: many samples a read, a backlog, a stall, a
rate change), then real pacing: real motion (the x-io Fusion rows) as WitMotion, WitMotion BLE and VectorNav ASCII
bytes written to a pty in 10 ms chunks, read by the serial source into a recording, decoded again offline and
integrated by ``imurig integrate``.
"""
from __future__ import annotations

import csv
import math
import time

import numpy as np
import pytest

from _decoders_helpers import _raw16, fusion_rows, witmotion_cycle
from _serial_helpers import wait_until
from conftest import run_cli
from imurig.drivers import vectornav, witmotion
from imurig.drivers.host_clock import HostClock
from imurig.drivers.inputs import open_samples
from imurig.drivers.protocols import make_decoder
from imurig.drivers.pty_feeder import PtyFeeder
from imurig.drivers.recording import RecordingWriter, read_recording
from imurig.drivers.sample import FLAG_GAP_BEFORE, FLAG_HOST_TIME
from imurig.drivers.serial_source import SerialSource
from imurig.rig.estimate.bias import BiasSpec
from imurig.rig.stream import SensorStream, StreamParams

# -- the clock alone ------------------------------------------------------------------------------------------------

def _paced_reads(true_t: np.ndarray, read_every_s: float, latency_s, pauses=()):
    """(receive time, indices) of the reads a host makes every ``read_every_s`` of samples taken at ``true_t``:
    a read takes every sample taken by its time and arrives ``latency_s(i)`` later; ``pauses`` are (from, to) host
    time spans without reads (what was taken meanwhile comes in the next read, a backlog)."""
    reads, idx, m = [], 0, 1
    while idx < len(true_t):
        r = m * read_every_s + 1e-9
        m += 1
        if any(a <= r < b for a, b in pauses):
            continue
        j = int(np.searchsorted(true_t, r, side="right"))
        if j > idx:
            reads.append((r + latency_s(len(reads)), list(range(idx, j))))
        idx = max(idx, j)
    return reads


def _run_clock(reads):
    clock = HostClock()
    out = []
    for rx, items in reads:
        got = clock.stamp(rx, items)
        for item, t, _ in got:
            assert t <= rx + 1e-12, "a sample placed after its read arrived"
        out += got
    out += clock.flush()
    return clock, [o[0] for o in out], np.array([o[1] for o in out]), [o[2] for o in out]


@pytest.fixture
def jitter():
    rng = np.random.default_rng(24)
    return lambda i: 0.001 + abs(rng.normal(0.0, 0.002))


def test_many_samples_a_read_are_spread_at_the_rate_without_the_jitter(jitter):
    true_t = np.arange(1200) * 0.005                     # 200 Hz, read every 10 ms, 1-7 ms latency
    reads = _paced_reads(true_t, 0.010, jitter)
    clock, order, t, gaps = _run_clock(reads)
    assert order == list(range(1200)) and not any(gaps)
    steps = np.diff(t)
    assert steps.min() > 0.0035 and steps.max() < 0.0055         # the reads arrive ±2 ms, 40 % of a step
    assert clock.rate_hz == pytest.approx(200.0, rel=0.01) and clock.change_count == 0
    # the old times: every sample of a read at its receive time, half of them repeats, 7 ms of scatter
    old = np.concatenate([[rx] * len(items) for rx, items in reads])
    assert np.count_nonzero(np.diff(old) <= 0) > 500 and np.ptp(old - true_t) > 0.006
    assert np.ptp(t - true_t) < 0.003                             # about one offset (the least latency)


def test_a_backlog_is_spread_back_and_a_stall_is_a_gap(jitter):
    true_t = np.arange(1200) * 0.005
    true_t[700:] += 0.6                                 # the device stops for 0.6 s (a stall)
    reads = _paced_reads(true_t, 0.010, jitter, pauses=[(2.0, 2.3)])      # the host stops reading for 0.3 s
    assert max(len(items) for _, items in reads) >= 60                    # the backlog: one read of 0.3 s
    clock, order, t, gaps = _run_clock(reads)
    assert order == list(range(1200))
    assert [i for i, g in enumerate(gaps) if g] == [700] and clock.stalls == 1
    steps = np.diff(t)
    assert steps[699] > 0.5                             # the stall stays a hole, its samples are not spread over it
    others = np.delete(steps, 699)
    assert others.min() > 0.003 and others.max() < 0.007          # the backlog at the rate, not at once
    assert np.ptp(np.delete(t - true_t, np.s_[690:710])) < 0.004


def test_a_rate_change_is_followed_and_counted(jitter):
    true_t = np.concatenate([np.arange(600) * 0.005, 3.0 + np.arange(600) * 0.010])    # 200 Hz, then 100 Hz
    clock, order, t, gaps = _run_clock(_paced_reads(true_t, 0.010, jitter))
    assert order == list(range(1200)) and np.diff(t).min() > 0
    assert clock.change_count == 1 and clock.rate_hz == pytest.approx(100.0, rel=0.02)
    (change,) = clock.changes
    assert change.from_hz > 130 and change.to_hz < 130 and 3.0 < change.t_s < 4.0
    steps = np.diff(t[-300:])
    assert steps.min() > 0.0085 and steps.max() < 0.0115          # settled at the new rate


def test_decoders_time_host_clocked_samples_and_replay_gives_the_same_times(jitter):
    """The decoder base class runs the clock for every host-clocked protocol; fed the same reads (times shifted
    by any origin, as a recording stores them) it gives the same times."""
    rows = fusion_rows(400)
    cycles = [witmotion_cycle(r[1:4], r[4:7]) for r in rows]
    true_t = np.arange(400) * 0.005
    reads = _paced_reads(true_t, 0.010, jitter)

    def decode(origin):
        dec = make_decoder("witmotion")
        out = []
        for rx, items in reads:
            out += dec.feed(b"".join(cycles[i] for i in items), origin + rx)
        return out + dec.flush(), dec

    live, dec = decode(5000.0)
    offline, _ = decode(0.0)
    assert len(live) == 400 and all(s.flags & FLAG_HOST_TIME for s in live)
    t = np.array([s.t_s for s in live])
    assert np.diff(t).min() > 0.0035
    np.testing.assert_allclose(t - 5000.0, [s.t_s for s in offline], atol=1e-9)
    assert dec.host_clock.rate_hz == pytest.approx(200.0, rel=0.02)


# -- real pacing through a pty ------------------------------------------------------------------------------------

def _frames(protocol: str, n: int) -> list[bytes]:
    """One sample's bytes each, real motion (the Fusion rows)."""
    rows = fusion_rows(n)
    if protocol == "witmotion":
        return [witmotion_cycle(r[1:4], r[4:7], mag_raw=(100, -50, 300)) for r in rows]
    if protocol == "witmotion-ble":
        return [witmotion.encode_ble_frame(tuple(_raw16(a, 16.0) for a in r[4:7]),
                                           tuple(_raw16(g, 2000.0) for g in r[1:4]), (100, -200, 3000))
                for r in rows]
    out = []
    for i, r in enumerate(rows):                         # VectorNav ASCII $VNYMR: ypr, mag, accel, gyro
        gyro = [math.radians(g) for g in r[1:4]]
        accel = [a * 9.80665 for a in r[4:7]]
        values = [10.0 * i % 360 - 180, 1.5, -2.5, 0.2, 0.0, 0.4, *accel, *gyro]
        out.append(vectornav.ascii_message("VNYMR," + ",".join(f"{v:+.6f}" for v in values)))
    return out


def _chunks(frames: list[bytes], rate_hz: float, chunk_s: float, stall=None) -> list[tuple[float, bytes]]:
    """The frames as a device at ``rate_hz`` sends them, written every ``chunk_s``; ``stall`` = (sample index,
    seconds): the device stops sending before that sample for that long."""
    t = np.arange(len(frames)) / rate_hz
    if stall is not None:
        t[stall[0]:] += stall[1]
    slots = np.floor(t / chunk_s).astype(int)
    return [((s + 1) * chunk_s, b"".join(frames[i] for i in np.flatnonzero(slots == s)))
            for s in np.unique(slots)]


def _record(tmp_path, protocol, rate_hz, seconds, stall=None):
    n = int(rate_hz * seconds)
    frames = _frames(protocol, n)
    feeder = PtyFeeder(_chunks(frames, rate_hz, 0.010, stall))
    out = tmp_path / f"{protocol}.mcap"
    writer = RecordingWriter(out, metadata={"ports": feeder.port_path, "protocol": protocol, "baud": "115200"})
    src = SerialSource(feeder.port_path, 115200, protocol, sensor_id="imu", recorder=writer)
    stream = SensorStream("imu", StreamParams(method="zoh", bias=BiasSpec("none")))
    live, rates = [], []
    try:
        src.start()
        feeder.start()
        deadline = time.monotonic() + seconds + 20.0
        while time.monotonic() < deadline and not (feeder.done.is_set() and src.status.samples >= n):
            got = src.drain()
            live += got
            stream.push(got)
            if not feeder.done.is_set() and src.status.samples > rate_hz:     # a second in: what a HUD shows
                rates.append(src.status.sample_rate_hz)
            time.sleep(0.02)
        src.stop()
        got = src.drain()
        live += got
        stream.push(got)
    finally:
        feeder.close()
        writer.close()
    assert sum(len(d) for _, d in feeder.written) == sum(len(f) for f in frames)     # every frame reached the pty
    return n, out, live, stream, rates, src


def _integrated_rows(cli_path):
    with open(cli_path) as f:
        rows = list(csv.reader(line for line in f if not line.startswith("#")))
    body = rows[1:]
    q = np.array([[float(v) for v in r[1:5]] for r in body])
    return len(body), int(np.count_nonzero(~np.isfinite(q).all(axis=1)))


def test_witmotion_200hz_in_10ms_chunks_keeps_every_sample_live_recorded_and_integrated(tmp_path):
    """The issue's case: 200 Hz WitMotion written in 10 ms chunks. Every sample sent is decoded live, kept by the
    stream (none late), recorded, decoded again offline with the same times, and integrated without a NaN row;
    the source's rate and the stream's read 200 Hz."""
    n, path, live, stream, rates, src = _record(tmp_path, "witmotion", 200.0, 3.0)
    assert len(live) == n
    t = np.array([s.t_s for s in live])
    assert np.diff(t).min() > 0
    assert stream.dropped == 0 and stream.samples == n
    assert stream.status().rate_hz == pytest.approx(200.0, rel=0.05)      # (over the whole run, start to end)
    assert np.median(rates) == pytest.approx(200.0, rel=0.03)
    assert src.decoder.host_clock.rate_hz == pytest.approx(200.0, rel=0.03)
    # the recording: decoded samples as live, and the raw reads decode offline to the same times
    assert len(read_recording(path).samples["imu"]) == n
    block = open_samples(path)
    assert len(block) == n
    np.testing.assert_allclose(block.t_s - block.t_s[0], t - t[0], atol=2e-6)
    out = tmp_path / "q.csv"
    run_cli("integrate", str(path), "-o", str(out))
    rows, nan_rows = _integrated_rows(out)
    assert rows == n and nan_rows == 0


@pytest.mark.parametrize("protocol, rate_hz", [("witmotion", 100.0), ("witmotion-ble", 200.0),
                                               ("vectornav", 200.0)])
def test_other_host_clocked_streams_keep_every_sample(tmp_path, protocol, rate_hz):
    n, path, live, stream, rates, src = _record(tmp_path, protocol, rate_hz, 2.0)
    assert len(live) == n and stream.dropped == 0
    assert np.diff([s.t_s for s in live]).min() > 0
    assert stream.status().rate_hz == pytest.approx(rate_hz, rel=0.03)
    block = open_samples(path)
    assert len(block) == n and np.diff(block.t_s).min() > 0


def test_a_stall_on_the_pty_is_one_gap_and_loses_nothing(tmp_path):
    n, path, live, stream, rates, src = _record(tmp_path, "witmotion", 200.0, 2.0, stall=(200, 0.5))
    assert len(live) == n and stream.dropped == 0
    t = np.array([s.t_s for s in live])
    gaps = [i for i, s in enumerate(live) if s.flags & FLAG_GAP_BEFORE]
    assert 200 in gaps and len(gaps) <= 2 and t[200] - t[199] > 0.45      # (a loaded machine may add one)
    steps = np.diff(t)
    assert np.delete(steps, [g - 1 for g in gaps]).max() < 0.02             # the rest at the rate
    assert len(open_samples(path)) == n


def test_a_rate_change_on_the_pty_is_an_event_and_in_the_status(tmp_path):
    """200 Hz for 1.5 s, then 100 Hz: one ``rate_change`` event (recorded too), the count in the status line, and
    every sample kept with its times following the new rate."""
    frames = _frames("witmotion", 450)
    t = np.concatenate([np.arange(300) / 200.0, 1.5 + np.arange(150) / 100.0])
    slots = np.floor(t / 0.010).astype(int)
    chunks = [((s + 1) * 0.010, b"".join(frames[i] for i in np.flatnonzero(slots == s))) for s in np.unique(slots)]
    feeder = PtyFeeder(chunks)
    src = SerialSource(feeder.port_path, 115200, "witmotion", sensor_id="imu")
    try:
        src.start()
        feeder.start()
        assert wait_until(lambda: feeder.done.is_set() and src.status.samples >= 450, timeout_s=20.0)
        src.stop()
    finally:
        feeder.close()
    samples = src.drain()
    assert len(samples) == 450 and np.diff([s.t_s for s in samples]).min() > 0
    changes = [e for e in src.events if e.kind == "rate_change"]
    assert len(changes) == 1 and changes[0].fields["from_hz"] > 130 > changes[0].fields["to_hz"], changes
    assert src.status.rate_changes == 1 and "1 rate changes" in src.status.summary()
    steps = np.diff([s.t_s for s in samples[-60:]])
    assert 0.008 < steps.min() and steps.max() < 0.012
