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

from dataclasses import replace

import numpy as np
import pytest

from _xsens_restamp import restamp_chunks
from conftest import BUNDLED_LOG, ROOT
from imurig import quat
from imurig.drivers.capture import open_captures
from imurig.drivers.protocols import make_decoder
from imurig.drivers.recording import RecordingWriter, read_recording
from imurig.drivers.replay import ReplayClock
from imurig.rig.estimate.integrate import integrate
from imurig.rig.model import load_rig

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


POSED_FROM_S, POSED_TO_S = 40.0, 60.0     # the fastest part of the trial


def test_the_test_log_would_show_a_wrong_replay(two_port_log):
    """The recording is hard enough: both ports decode whole, the clocks differ by 100 s, and 20 ms (the mean
    extra delay of ttyB) of this trial's motion is a large rotation where the next test poses the rig."""
    caps = open_captures(two_port_log)
    assert [c.port for c in caps] == ["ttyA", "ttyB"]
    rec = read_recording(two_port_log)
    assert rec.protocol_for("ttyA") == rec.protocol_for("ttyB") == "xsens"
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
    from _view_helpers import replay_view
    from imurig.viz.scene import new_plotter

    rig = load_rig(TWO_IMUS)
    plotter = new_plotter(True, (320, 240))
    try:
        view, stream = replay_view(plotter, two_port_log, rig=rig, channels={"imu0": "ttyA", "imu1": "ttyB"},
                                   frozen_budget=1_000_000)
        # ttyB's device clock maps onto the receive clock 100 s back: one time line for both.
        t_b = 150.0
        assert stream.to_host["imu1"](t_b + 100.0) - stream.to_host["imu0"](t_b) == pytest.approx(0.0, abs=2e-3)
        stream.seek(POSED_FROM_S)
        view.step()
        frames = []
        for k in range(1, 41):                   # 40 frames of 0.5 s: the lead is posed as the other catches up
            stream.clock.seek(POSED_FROM_S + k * 0.5)
            frame = stream.step()
            view.draw(frame)
            frames.append(frame)
        a = np.vstack([f.q_ref_body["a"] for f in frames])
        b = np.vstack([f.q_ref_body["b"] for f in frames])
        assert len(a) > 0.95 * 20 * 285.7          # nearly every lead sample of the 20 s is posed, once
        mismatch_deg = np.degrees(quat.angle_between_rad(a, b))
        # What is left is the clock map's error (~1 ms: ttyB's fastest reads in each 10 s window are ~1 ms slower
        # than ttyA's) times this trial's speed; 20 ms off would give a median of more than 3 degrees.
        assert np.median(mismatch_deg) < 1.0 and np.percentile(mismatch_deg, 99) < 2.0
        assert stream.held_poses == 0
        # The tip stays on the line through the middle point (b rigid on a), 0.55 m from the origin.
        tips = np.vstack([f.points_m["tip"] for f in frames])
        assert np.allclose(np.linalg.norm(tips, axis=1), 0.55, atol=0.3 * np.radians(2.0))
        hud = view.hud_text()
        assert "imu0 (ttyA)" in hud and "imu1 (ttyB)" in hud and hud.count("checksum errors 0") == 2
        assert frames[-1].lead == "imu0" and "was silent" not in hud
        # a frame posed at the other sensor's times (the lead handed over: test_stream) says so
        view.draw(replace(frames[-1], t_s=frames[-1].t_s[:0], lead="imu1"))
        assert "posed at imu1's sample times: imu0 was silent" in view.hud_text()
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
    (["--rig", str(TWO_IMUS)], "no port for sensors imu0, imu1"),
    (["--rig", str(TWO_IMUS), "--port", "imu0=ttyA", "--port", "imu9=ttyB"], "imu9 is not a sensor of"),
    (["--rig", str(TWO_IMUS), "--port", "imu0=ttyA", "--port", "imu1=ttyC"], "no port 'ttyC'"),
    (["--port", "ttyA", "--port", "ttyB", "--reference", str(ROOT / "replay_logs" / "broad" /
                                                              "07_undisturbed_fast_rotation_B.hdf5")],
     "--reference and --colour error take"),
])
def test_replay_command_several_ports_user_errors(cli, tmp_path, two_port_log, args, message):
    proc = cli("replay", str(two_port_log), *args, "--screenshot", str(tmp_path / "x.png"), check=False)
    assert proc.returncode == 1
    assert message in proc.stderr and "Traceback" not in proc.stderr


ARM_PAIR = ROOT / "replay_logs" / "arm_pair_xsens.mcap"
ARM_RIG = ROOT / "replay_logs" / "arm_pair.toml"


def test_replay_command_matches_rig_sensors_to_port_names(cli, tmp_path):
    png = tmp_path / "arm.png"
    proc = cli("replay", str(ARM_PAIR), "--rig", str(ARM_RIG), "--screenshot", str(png), "--size", "320x240")
    assert "ttyUSB0 (xsens): 17142 samples" in proc.stderr and "ttyUSB1 (xsens): 17142 samples" in proc.stderr
    assert png.stat().st_size > 10_000
