"""The optical reference streams against fake servers that speak the vendors' protocols (tests/mocap), replaying
replay_logs/broad07_markers.c3d in real time, with the vendors' own clients on imurig's side: frames, names, the
pose of the body, and what the status says when the server is absent, stops, resumes, drops, reorders or is slow.
"""
from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from imurig import quat
from imurig.drivers.reference import base
from imurig.rig.check.markers import read_c3d
from imurig.rig.check.technical_frames import fit_cluster
from mocap.natnet_server import NatNetServer
from mocap.qtm_server import QtmServer
from mocap.replay import C3D

SERVERS = {"qtm": QtmServer, "natnet": NatNetServer}


def _wait(cond, timeout_s: float = 5.0) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.02)
    return False


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(params=sorted(SERVERS))
def scheme(request):
    return request.param


def _stream(scheme: str, seconds: float, **server_options):
    """Run a server and a client for ``seconds`` of frames; return (server, frames, status)."""
    with SERVERS[scheme](**server_options) as server:
        source = base.open_reference(server.url)
        source.start()
        try:
            assert _wait(lambda: source.status.frames > 0), source.status.summary()
            time.sleep(seconds)
            frames = source.drain()
            status = source.status
        finally:
            source.stop()
    return server, source, frames, status


def test_frames_are_the_c3d_markers_and_their_technical_frame(scheme):
    server, source, frames, status = _stream(scheme, 1.5)
    c3d = read_c3d(C3D)
    fit = fit_cluster(c3d.positions_m)
    assert source.names == (("broad07",), c3d.names)
    assert status.connected and status.dropped == 0 and status.out_of_order == 0, status.summary()
    assert 60 < status.rate_hz < 130, status.summary()          # 95.24 Hz, on a loaded machine
    assert len(frames) >= 90
    numbers = np.array([f.frame_number for f in frames])
    assert (np.diff(numbers) == 1).all()
    i = numbers - 1
    assert np.allclose([f.mocap_time_s for f in frames], c3d.t_s[i], atol=1e-6)
    markers = np.stack([f.marker_position_m for f in frames])
    assert np.allclose(markers, c3d.positions_m[i], atol=1e-6)          # float32 mm on the wire
    assert all(f.marker_names == c3d.names and f.body_names == ("broad07",) for f in frames)
    pos = np.stack([f.body_position_m[0] for f in frames])
    q = np.stack([f.q_lab_body[0] for f in frames])
    assert np.allclose(pos, fit.origin_m[i], atol=1e-5)
    assert np.degrees(quat.angle_between_rad(fit.q_lab_cluster[i], q)).max() < 0.01
    host = np.array([f.host_time_ns for f in frames])
    assert (np.diff(host) >= 0).all() and 0 <= status.latency_ms < 50


def test_absent_server_is_reported_and_start_and_stop_are_quick(scheme):
    port = _free_port()
    source = base.open_reference(f"{scheme}://127.0.0.1:{port}")
    t0 = time.monotonic()
    source.start()
    assert time.monotonic() - t0 < 1.0
    assert _wait(lambda: source.status.last_error, 3.0)
    status = source.status
    assert not status.connected and status.frames == 0
    assert status.last_error.startswith(f"{scheme}://127.0.0.1:{port}: "), status.last_error
    assert "retrying every 1 s" in status.last_error
    t0 = time.monotonic()
    source.stop()
    assert time.monotonic() - t0 < 1.5
    assert source.status.stopped


def test_a_server_that_goes_away_and_comes_back_is_reconnected(scheme):
    with SERVERS[scheme]() as server:
        source = base.open_reference(server.url)
        source.start()
        try:
            assert _wait(lambda: source.status.frames > 20)
            seen = []
            outage = threading.Thread(target=server.outage, args=(1.0,))
            outage.start()
            assert _wait(lambda: not source.status.connected, 3.0)
            seen.append(source.status.last_error)
            outage.join()
            before = source.status.frames
            assert _wait(lambda: source.status.frames > before + 20, 5.0), source.status.summary()
            status = source.status
        finally:
            source.stop()
    assert status.connected and status.reconnects >= 1, status.summary()
    assert f"{scheme}://127.0.0.1:{server.port}: " in seen[0] and "retrying" in seen[0], seen


def test_a_paused_stream_resumes_with_a_gap(scheme):
    with SERVERS[scheme]() as server:
        source = base.open_reference(server.url)
        source.start()
        try:
            assert _wait(lambda: source.status.frames > 20)
            server.pause()
            time.sleep(0.5)
            server.resume()
            before = source.status.frames
            assert _wait(lambda: source.status.frames > before + 20)
            frames = source.drain()
            status = source.status
        finally:
            source.stop()
    numbers = np.array([f.frame_number for f in frames])
    assert (np.diff(numbers) > 0).all()
    assert status.dropped >= 30 and status.dropped == int((np.diff(numbers) - 1).sum()), status.summary()
    assert status.reconnects == 0


def test_frames_out_of_order_are_counted_not_delivered(scheme):
    _, _, frames, status = _stream(scheme, 1.5, swap_every=10)
    numbers = np.array([f.frame_number for f in frames])
    assert (np.diff(numbers) > 0).all()
    assert status.out_of_order >= 10, status.summary()
    # each pair sent in reverse: the later one taken, the earlier one received late (not delivered, not dropped)
    assert status.dropped == 0, status.summary()
    assert len(frames) + status.out_of_order == numbers[-1] - numbers[0] + 1 or \
        len(frames) + status.out_of_order == numbers[-1] - numbers[0] + 2     # the first one late, its pair taken


def test_dropped_frames_and_a_slower_server(scheme):
    _, _, frames, status = _stream(scheme, 1.5, speed=0.5, drop_every=4)
    assert 25 < status.rate_hz < 45, status.summary()        # 95.24 Hz / 2 × 3/4 = 35.7 Hz
    numbers = np.array([f.frame_number for f in frames])
    assert set(np.diff(numbers)) <= {1, 2}
    assert status.dropped == int((np.diff(numbers) - 1).sum())
    assert status.dropped >= len(frames) // 4


def test_a_server_that_starts_streaming_late_is_waited_for(scheme):
    with SERVERS[scheme](start_delay_s=1.0) as server:
        source = base.open_reference(server.url)
        source.start()
        try:
            time.sleep(0.5)
            early = source.status
            assert _wait(lambda: source.status.frames > 20, 5.0), source.status.summary()
            status = source.status
        finally:
            source.stop()
    assert early.frames == 0 and status.reconnects == 0 and status.dropped == 0, status.summary()
