"""``imurig live --reference`` end to end: the command on a pty replaying the bundled BROAD trial 07 recording
(``replay_logs/broad07_xsens.mcap``) against the fake QTM and NatNet servers (``tests/mocap/``) replaying its
markers (``replay_logs/broad07_markers.c3d``), lined up in time, offscreen with a screenshot; and a server that is
absent.

Lining up: the recording's read ``k`` is at ``0.016 k`` s with device time ≈ that + 100 s, and the c3d's frame 0 is
the trial's 25 s = device 125 s (replay_logs/make_broad_markers.py). The test waits for ``imurig live`` to open the
port, then starts the pty replay of reads from ``START`` and the server's replay from c3d time ``0.016 START - 25``
at the same monotonic instant ``T`` (both clocks are the host's CLOCK_MONOTONIC): the same moment of the trial
then reaches both at the same host time, up to the transports' latencies.
"""
from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from _serial_helpers import _bundled_reads, broad_chunks, wait_until
from imurig.drivers.pty_feeder import PtyFeeder

pytest.importorskip("qtm_rt")
sys.path.insert(0, str(Path(__file__).resolve().parent))
from mocap.replay import Schedule  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
RIG = ROOT / "tests" / "data" / "rigs" / "broad07_markers.toml"
START = 3000                    # read 3000: 48 s into the recording, the trial turning fast about several axes
N_QTM = 700                     # 11.2 s of it


def _server(kind: str):
    if kind == "qtm":
        from mocap.qtm_server import QtmServer

        return QtmServer(start_delay_s=3600.0).start()        # streams nothing until the test schedules it
    from mocap.natnet_server import NatNetServer

    return NatNetServer(start_delay_s=3600.0).start()


def run_live_against(kind: str, tmp_path: Path, n_reads: int, duration_s: float, *extra: str):
    """``imurig live`` on a pty replaying ``n_reads`` reads from ``START`` at their pace, with ``--reference``
    the fake ``kind`` server replaying the c3d from the same moment of the trial; returns (process, out, png)."""
    chunks = broad_chunks(n_reads, start=START)
    c3d_start_s = _bundled_reads()[START][0] + 100.0 - 125.0
    link = tmp_path / "ttyIMU"
    out, png = tmp_path / "live.mcap", tmp_path / "live.png"
    server = _server(kind)
    feeder = None
    try:
        cmd = [sys.executable, "-m", "imurig.cli", "live", "--port", f"imu={link}", "--baud", "115200",
               "--protocol", "xsens", "--rig", str(RIG), "--reference", server.url, "-o", str(out),
               "--screenshot", str(png), "--duration", str(duration_s), "--size", "800x600", *extra]
        feeder = PtyFeeder(chunks, speed=1.0, link=link, wait_for_reader=False, start_at_s=1e12)
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path)
        assert wait_until(lambda: feeder.reader_attached() or proc.poll() is not None, 60.0)
        t = time.monotonic() + 0.3
        server.schedule = Schedule(server.data, start_offset_s=c3d_start_s, start_at_ns=int(t * 1e9))
        feeder.start_at_s = t
        feeder.start()
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        if feeder is not None:
            feeder.close()
        server.stop()
    return subprocess.CompletedProcess(cmd, proc.returncode, stdout, stderr), out, png


def _ribbon_error_colours(png: Path) -> float:
    """The share of the picture in the error map's colours (viridis-like: saturated, not the grey scene)."""
    from PIL import Image

    img = np.asarray(Image.open(png).convert("RGB")).astype(int)
    sat = (img.max(axis=-1) - img.min(axis=-1)) / np.maximum(img.max(axis=-1), 1)
    return float((sat[:, :680] > 0.35).mean())


def _kappa_s(start: int, n: int) -> float:
    """The replayed reads' own stamp: min over them of (read time - (newest sample's device time - 100 s)). The
    live IMU clock map (its lower envelope) carries it, the fake server's schedule does not."""
    from imurig.drivers.xsens import XsensDecoder

    decoder = XsensDecoder(sensor_id="imu")
    out = []
    for t, data in _bundled_reads()[:start + n]:
        got = decoder.feed(data, 0.0)
        if got:
            out.append(t - (got[-1].t_s - 100.0))
    return float(min(out[start:]))


@pytest.fixture(scope="module")
def qtm_session(tmp_path_factory):
    """One live session against the fake QTM (11 s of the trial) with the offline check of the two bundled files
    run beside it, then ``imurig check`` of the session's recording."""
    tmp = tmp_path_factory.mktemp("live_qtm")
    offline = subprocess.Popen([sys.executable, "-m", "imurig.cli", "check", str(ROOT / "replay_logs" /
                                "broad07_xsens.mcap"), "--reference", str(ROOT / "replay_logs" / "broad07_markers.c3d"),
                                "-o", str(tmp / "offline")], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                               text=True)
    proc, out, png = run_live_against("qtm", tmp, N_QTM, 12.0)
    assert offline.wait(timeout=180) == 0, offline.stderr.read()
    checked = subprocess.run([sys.executable, "-m", "imurig.cli", "check", str(out), "-o", str(tmp / "checked")],
                             capture_output=True, text=True, timeout=180)
    return proc, out, png, tmp, checked


def test_live_qtm_shows_the_error_ribbon_and_records_the_reference(qtm_session):
    proc, out, png = qtm_session[:3]
    assert proc.returncode == 0, proc.stderr
    err = proc.stderr
    assert "frames" in err and "0 dropped" in err, err
    line = next(x for x in err.splitlines() if " against imu: " in x)
    assert "mount: online" in line and "q_cluster_sensor [" in line, line
    assert _ribbon_error_colours(png) > 0.01
    from mcap.reader import make_reader

    with open(out, "rb") as f:
        summary = make_reader(f).get_summary()
    counts = {c.topic: summary.statistics.channel_message_counts.get(c.id, 0) for c in summary.channels.values()}
    assert counts.get("/reference/frames", 0) > 800 and counts.get("/imu/imu", 0) > 2500, counts


def test_check_of_the_live_recording_agrees_with_the_offline_check(qtm_session):
    """Mount within 0.2°, clock offset within 5 ms of the offline check of the two files, once the replays'
    known schedule is taken out: the offline offset is c3d time - device time (-125 s and what the check finds);
    on the recording the reference is on the device clock through the IMU's receive-clock map, which carries the
    replayed reads' stamp kappa, and the server's first frame is the first c3d frame at or after the start it was
    given (up to one frame, 10.5 ms, later), sent at the start instant."""
    from imurig import quat
    from mocap.replay import load_replay

    _, _, _, tmp, checked = qtm_session
    assert checked.returncode == 0, checked.stderr
    offline = json.loads((tmp / "offline" / "metrics.json").read_text())
    c3d_t = load_replay().t_s
    c3d_start_s = _bundled_reads()[START][0] + 100.0 - 125.0
    first_s = float(c3d_t[np.searchsorted(c3d_t, c3d_start_s - 1e-9)])
    expected_s = offline["time_offset_s"] + 125.0 - _kappa_s(START, N_QTM) - (first_s - c3d_start_s)

    def against_offline(folder: str) -> tuple[float, float]:
        live = json.loads((tmp / folder / "metrics.json").read_text())
        mount = np.degrees(quat.angle_between_rad(np.asarray(live["q_cluster_sensor"]),
                                                  np.asarray(offline["q_cluster_sensor"])))
        return float(mount), (live["time_offset_s"] - expected_s) * 1e3

    mount_deg, offset_ms = against_offline("checked")
    print(f"mount {mount_deg:.3f} deg, offset {offset_ms:+.2f} ms from the offline check")
    assert mount_deg < 0.2, mount_deg
    assert abs(offset_ms) < 5.0, offset_ms


def test_live_natnet_shows_the_error_ribbon(tmp_path):
    proc, out, png = run_live_against("natnet", tmp_path, 330, 6.0)
    assert proc.returncode == 0, proc.stderr
    assert "natnet://" in proc.stderr and " against imu: " in proc.stderr
    line = next(x for x in proc.stderr.splitlines() if " against imu: " in x)
    assert "mount: online" in line and "no mount" not in line, line
    assert _ribbon_error_colours(png) > 0.01
