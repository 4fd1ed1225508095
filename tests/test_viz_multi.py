"""Several sensors replayed together: their device clocks are put on the recording's receive clock and the rig is
posed at matching times.

The two-port recording is made from the bundled BROAD trial 07 log: port ttyA is the log as recorded; port ttyB
carries the same Xsens messages with the device clock 100 s ahead (SampleTimeFine re-stamped, checksums fixed)
and every read arriving 0-40 ms late (random, in order: host scheduling and USB transfer jitter). Both IMUs feel
the same rotation, so on the rig ``two_imus.toml`` (body b fixed to body a) a correct replay keeps b's
orientation equal to a's. Posing by device time, or by arrival, would not: in this fast trial 20 ms is a large
rotation. (A latency that is *constant* per port cannot be told from a clock offset by receive times alone; the
clock map aligns the ports' fastest reads.)
"""
from __future__ import annotations

import numpy as np
import pytest

from _xsens_restamp import restamp_chunks
from conftest import BUNDLED_LOG, ROOT
from drivers.capture import channel_protocols, open_captures
from drivers.protocols import make_decoder
from drivers.recording import RecordingWriter, read_recording
from drivers.replay import ReplayClock
from rig import quat
from rig.integrate import integrate
from rig.model import load_rig

TWO_IMUS = ROOT / "tests" / "data" / "rigs" / "two_imus.toml"
CLOCK_AHEAD_TICKS = 1_000_000          # 100 s of SampleTimeFine (10 kHz)
LATE_MAX_S = 0.040


@pytest.fixture(scope="module")
def two_port_log(tmp_path_factory):
    path = tmp_path_factory.mktemp("multi") / "pair.mcap"
    chunks = open_captures(BUNDLED_LOG)[0].chunks[:8000]          # 128 s of the trial, in motion
    t0 = 1000.0
    delay = np.random.default_rng(3).uniform(0.0, LATE_MAX_S, len(chunks))
    t_late = np.maximum.accumulate(np.array([t for t, _ in chunks]) + delay)     # a port delivers in order
    with RecordingWriter(path, metadata={"protocol": "xsens,xsens", "ports": "ttyA,ttyB"}) as writer:
        writer.write_event("open", t0, port="ttyA", protocol="xsens", baud=460800)
        writer.write_event("open", t0, port="ttyB", protocol="xsens", baud=460800)
        for (t, data), late, t_b in zip(chunks, restamp_chunks(chunks, CLOCK_AHEAD_TICKS), t_late):
            writer.write_raw("ttyA", data, t0 + t)
            writer.write_raw("ttyB", late, t0 + t_b)
    return path


def _recorded_poses(view):
    """Wrap the rig scene's drawing: every pose it draws, per body."""
    drawn = {}
    scene = view.rig_scene
    original = scene._draw

    def spy(poses, values):
        for name, p in poses.items():
            drawn.setdefault(name, []).append(p)
        original(poses, values)

    scene._draw = spy
    return drawn


POSED_FROM_S, POSED_TO_S = 40.0, 60.0     # the fastest part of the trial


def test_the_test_log_would_show_a_wrong_replay(two_port_log):
    """The recording is hard enough: both ports decode whole, the clocks differ by 100 s, and 20 ms (the mean
    extra delay of ttyB) of this trial's motion is a large rotation where the next test poses the rig."""
    caps = open_captures(two_port_log)
    assert [c.port for c in caps] == ["ttyA", "ttyB"]
    assert channel_protocols(read_recording(two_port_log)) == {"ttyA": "xsens", "ttyB": "xsens"}
    dec_a, dec = make_decoder("xsens"), make_decoder("xsens")
    a = [s for _, d in caps[0].chunks for s in dec_a.feed(d, 0.0)]
    b = [s for _, d in caps[1].chunks for s in dec.feed(d, 0.0)]
    assert dec.stats.checksum_errors == 0 and len(a) == len(b) > 30000
    assert b[0].t_s - a[0].t_s == pytest.approx(100.0)
    t = np.array([s.t_s for s in a])
    q, _ = integrate(t, np.array([s.gyro_rad_s for s in a]))
    lag = int(round(0.5 * LATE_MAX_S * 285.714))
    turn_deg = np.degrees(quat.angle_between_rad(q[:-lag], q[lag:]))
    window = (t[:-lag] - t[0] >= POSED_FROM_S) & (t[:-lag] - t[0] < POSED_TO_S)
    assert np.median(turn_deg[window]) > 3.0


def test_rig_of_two_sensors_is_posed_at_matching_times(two_port_log):
    from viz.scene import new_plotter
    from viz.sources import MultiReplaySource
    from viz.view import RibbonView, ViewOptions

    caps = open_captures(two_port_log)
    rig = load_rig(TWO_IMUS)
    clock = ReplayClock(1.0, paused=True)
    source = MultiReplaySource({sensor: (cap, lambda s=sensor: make_decoder("xsens", sensor_id=s))
                                for sensor, cap in zip(("imu0", "imu1"), caps)}, clock)
    # ttyB's device clock maps onto the receive clock 100 s back: one time line for both.
    t_b = 150.0
    assert source.host_time("imu1", t_b + 100.0) - source.host_time("imu0", t_b) == pytest.approx(0.0, abs=2e-3)
    plotter = new_plotter(True, (320, 240))
    try:
        view = RibbonView(plotter, source, ViewOptions(rig=rig, frozen_budget=1_000_000), clock=clock)
        view.add_sensor("imu0")
        view.add_sensor("imu1")
        clock.seek(POSED_FROM_S)
        view.step()
        drawn = _recorded_poses(view)
        for k in range(1, 41):                   # 40 frames of 0.5 s: the lead is posed as the other catches up
            clock.seek(POSED_FROM_S + k * 0.5)
            view.step()
        a, b = np.concatenate(drawn["a"]), np.concatenate(drawn["b"])
        posed = len(a)
        assert posed > 0.95 * 20 * 285.7          # nearly every lead sample of the 20 s is posed, once
        q_a, q_b = quat.from_matrix(a[:, :3, :3]), quat.from_matrix(b[:, :3, :3])
        mismatch_deg = np.degrees(quat.angle_between_rad(q_a, q_b))
        # What is left is the clock map's error (~1 ms: ttyB's fastest reads in each 10 s window are ~1 ms slower
        # than ttyA's) times this trial's speed; 20 ms off would give a median of more than 3 degrees.
        assert np.median(mismatch_deg) < 1.0 and np.percentile(mismatch_deg, 99) < 2.0
        assert view.rig_scene.held_poses == 0
        # The tip stays on the line through the middle point (b rigid on a), 0.55 m from the origin.
        tips = np.einsum("nij,j->ni", b[:, :3, :3], np.array([0.25, 0.0, 0.0])) + b[:, :3, 3]
        assert np.allclose(np.linalg.norm(tips, axis=1), 0.55, atol=0.3 * np.radians(2.0))
        hud = view.hud_text()
        assert "ttyA" in hud and "ttyB" in hud and "imu0" in hud and "imu1" in hud
    finally:
        plotter.close()


def test_a_silent_sensor_does_not_stall_the_rig(two_port_log):
    """Only the lead's port: after MAX_LAG_S the rig is posed with the other sensor held (counted)."""
    from viz.rig_scene import MAX_LAG_S
    from viz.scene import new_plotter
    from viz.sources import MultiReplaySource
    from viz.view import RibbonView, ViewOptions

    caps = open_captures(two_port_log, ["ttyA"])
    clock = ReplayClock(1.0, paused=True)
    source = MultiReplaySource({"imu0": (caps[0], lambda: make_decoder("xsens", sensor_id="imu0"))}, clock)
    plotter = new_plotter(True, (320, 240))
    try:
        view = RibbonView(plotter, source, ViewOptions(rig=load_rig(TWO_IMUS)), clock=clock)
        drawn = _recorded_poses(view)
        for k in range(1, 11):
            clock.seek(k * 0.5)
            view.step()
        posed = sum(len(p) for p in drawn.get("a", []))
        assert posed > (5.0 - MAX_LAG_S - 0.6) * 285.7
        assert view.rig_scene.held_poses == posed
    finally:
        plotter.close()


def test_replay_command_with_a_two_sensor_rig(cli, tmp_path, two_port_log):
    from PIL import Image

    png = tmp_path / "pair.png"
    proc = cli("replay", str(two_port_log), "--rig", str(TWO_IMUS), "--port", "imu0=ttyA", "--port", "imu1=ttyB",
               "--screenshot", str(png), "--at", "30", "--size", "480x360")
    assert "imu0 = ttyA (xsens)" in proc.stderr and "imu1 = ttyB (xsens)" in proc.stderr
    img = np.asarray(Image.open(png).convert("RGB")).astype(int)
    saturation = (img.max(axis=-1) - img.min(axis=-1)) / np.maximum(img.max(axis=-1), 1)
    assert (saturation[:, :400] > 0.35).mean() > 0.01


@pytest.mark.parametrize("args, message", [
    (["--rig", str(TWO_IMUS)], "no port for sensor(s) imu0, imu1"),
    (["--rig", str(TWO_IMUS), "--port", "imu0=ttyA", "--port", "imu9=ttyB"], "imu9 is not a sensor of"),
    (["--rig", str(TWO_IMUS), "--port", "imu0=ttyA", "--port", "imu1=ttyC"], "no port 'ttyC'"),
    (["--port", "ttyA", "--port", "ttyB", "--reference", "x.hdf5"], "--reference and --colour error take"),
])
def test_replay_command_several_ports_user_errors(cli, tmp_path, two_port_log, args, message):
    proc = cli("replay", str(two_port_log), *args, "--screenshot", str(tmp_path / "x.png"), check=False)
    assert proc.returncode == 1
    assert message in proc.stderr and "Traceback" not in proc.stderr


ARM_PAIR = ROOT / "replay_logs" / "arm_pair_xsens.mcap"
ARM_RIG = ROOT / "replay_logs" / "arm_pair.toml"


def test_bundled_arm_pair_poses_each_body_from_its_own_sensor_at_the_same_moment():
    """The bundled two-port log (BROAD trials 02 and 07 as two IMUs, device clocks 370 s apart, latency timers
    5.3 ms out of phase): the forearm's pose at each upper-arm sample is the forearm IMU's orientation at that
    moment (sample i of both trials was taken at the same time), integrated offline from the same bytes."""
    from viz.scene import new_plotter
    from viz.sources import MultiReplaySource
    from viz.view import RibbonView, ViewOptions

    caps = open_captures(ARM_PAIR)
    assert [c.port for c in caps] == ["ttyUSB0", "ttyUSB1"]
    offline = {}
    for cap in caps:
        dec = make_decoder("xsens")
        samples = [s for _, d in cap.chunks for s in dec.feed(d, 0.0)]
        t = np.array([s.t_s for s in samples])
        q, _ = integrate(t, np.array([s.gyro_rad_s for s in samples]), method="causal4")
        offline[cap.port] = (t, q)
    assert offline["ttyUSB1"][0][0] - offline["ttyUSB0"][0][0] == pytest.approx(370.0)
    clock = ReplayClock(1.0, paused=True)
    source = MultiReplaySource({c.port: (c, lambda p=c.port: make_decoder("xsens", sensor_id=p)) for c in caps},
                               clock)
    plotter = new_plotter(True, (320, 240))
    try:
        view = RibbonView(plotter, source, ViewOptions(rig=load_rig(ARM_RIG), frozen_budget=1_000_000),
                          clock=clock)
        drawn = _recorded_poses(view)
        for k in range(1, 121):
            clock.seek(k * 0.25)
            view.step()
    finally:
        plotter.close()
    upper = quat.from_matrix(np.concatenate(drawn["upper_arm"])[:, :3, :3])
    fore = quat.from_matrix(np.concatenate(drawn["forearm"])[:, :3, :3])
    n = len(upper)
    assert n > 0.95 * 30 * 285.7
    # Lead samples are posed in order from the first: sample i of each trial.
    assert np.degrees(quat.angle_between_rad(upper, offline["ttyUSB0"][1][:n])).max() < 1e-6
    err_deg = np.degrees(quat.angle_between_rad(fore, offline["ttyUSB1"][1][:n]))
    assert np.median(err_deg) < 0.5 and np.percentile(err_deg, 99) < 2.0
    elbow_deg = np.degrees(quat.angle_between_rad(upper, fore))
    assert elbow_deg.max() > 30.0                # the two bodies really move apart: a rigid rig would not pass


def test_replay_command_matches_rig_sensors_to_port_names(cli, tmp_path):
    png = tmp_path / "arm.png"
    proc = cli("replay", str(ARM_PAIR), "--rig", str(ARM_RIG), "--screenshot", str(png), "--size", "320x240")
    assert "ttyUSB0 (xsens): 17142 samples" in proc.stderr and "ttyUSB1 (xsens): 17142 samples" in proc.stderr
    assert png.stat().st_size > 10_000
