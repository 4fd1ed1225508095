"""The live reference and its online alignment, in process (no server, no window): the bundled BROAD trial 07
samples through the rig stream's sensor stage against ``replay_logs/broad07_markers.c3d`` handed over on a host
clock the test sets (tests/_live_reference_helpers.py). The c3d's cluster is turned (20, -35, 50)° (rotation
vector) from the IMU (replay_logs/make_broad_markers.py): the online mount must find it."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from _live_reference_helpers import C3D_START_DEVICE_S, C3dSource, imu_block
from imurig import quat
from imurig.errors import InputError
from imurig.rig.check.live_alignment import LiveAlignment
from imurig.rig.check.reference_stream import BodyTrack, ReferenceStream
from imurig.rig.stream import SensorSetup, SensorStream, StreamParams

H = 5000.0                       # the host clock's value at the c3d's first frame
TRUE_MOUNT = Rotation.from_rotvec([20.0, -35.0, 50.0], degrees=True).as_quat(scalar_first=True)
MARKERS = ("C1", "C2", "C3", "C4")


@pytest.fixture(scope="module")
def block():
    return imu_block()


def run(block, t0_c3d: float, t1_c3d: float, *, source=None, mount=None, latency_s: float = 0.002,
        every: int = 15, on_step=None):
    """Push the samples of c3d times [t0, t1) ``every`` at a time, the reference released up to each push's
    newest sample; returns (c3d times of the rows, errors deg, alignment, reference stream)."""
    src = source or C3dSource(lambda t: t + H + latency_s)
    track = BodyTrack("imu", MARKERS)
    rs = ReferenceStream(src, {"imu": track})
    live = LiveAlignment(track, q_cluster_sensor=mount, source="from test" if mount is not None else "online")
    ss = SensorStream("imu", StreamParams(estimator="vqf"), SensorSetup(reference=live))
    live.bind(lambda t: np.asarray(t) - C3D_START_DEVICE_S + H, lambda: ss.t_first_s)
    i0, i1 = np.searchsorted(block.t_s, [t0_c3d + C3D_START_DEVICE_S, t1_c3d + C3D_START_DEVICE_S])
    ts, errs = [], []
    for a in range(i0, i1, every):
        sub = block.rows(slice(a, min(a + every, i1)))
        src.release(sub.t_s[-1] - C3D_START_DEVICE_S + H + latency_s + 1e-3)
        rs.update()
        live.maybe_refit()
        rows = ss.push(sub)
        ts.append(rows.t_s - C3D_START_DEVICE_S)
        errs.append(np.degrees(rows.error_rad))
        if on_step is not None:
            on_step(live, rows)
    return np.concatenate(ts), np.concatenate(errs), live, rs


def test_online_mount_finds_the_cluster_and_the_error_follows(block):
    t, e, live, _ = run(block, 23.0, 33.0)
    assert live.mount_source == "online" and live.q_cluster_sensor is not None
    off_deg = math.degrees(quat.angle_between_rad(live.q_cluster_sensor, TRUE_MOUNT))
    # this trial turns mostly about one axis: 10 s fix the mount to about a degree, and the HUD's ± says so
    assert math.isfinite(live.mount_sigma_deg) and live.mount_sigma_deg < 4.0
    assert off_deg < min(2.5, 4.0 * live.mount_sigma_deg), (off_deg, live.mount_sigma_deg)
    assert np.isnan(e[t < 24.0]).all()                    # no mount yet: gaps, never zero
    late = e[t > 28.0]
    assert np.isfinite(late).mean() > 0.99
    assert np.nanmedian(late) < 3.0, np.nanmedian(late)
    assert "mount: online" in live.describe() and "world: fit" in live.describe()


def test_a_mount_from_a_check_gives_the_error_before_the_motion_would(block):
    t, e, live, _ = run(block, 23.0, 27.0, mount=TRUE_MOUNT)
    assert live.describe().startswith("mount: from test")
    assert np.isfinite(e[(t > 26.0)]).mean() > 0.99          # once the world is fitted on 3 s of motion
    assert np.nanmedian(e[t > 26.0]) < 4.0


def test_a_stream_that_stops_and_resumes_is_a_gap_then_error_again(block):
    fps = 95.238
    hidden = range(int(26.0 * fps), int(27.0 * fps))      # 1 s of the c3d never delivered
    src = C3dSource(lambda t: t + H + 0.002, hidden=hidden)
    t, e, live, rs = run(block, 23.0, 30.0, source=src, mount=TRUE_MOUNT)
    inside = (t > 26.05) & (t < 26.95)
    assert inside.sum() > 200 and np.isnan(e[inside]).all()
    after = (t > 27.1)
    assert np.isfinite(e[after]).mean() > 0.99 and np.nanmedian(e[after]) < 3.0
    before = (t > 25.5) & (t < 25.95)
    assert np.isfinite(e[before]).all()


def test_frames_out_of_order_are_dropped_not_drawn_backwards(block):
    class Swapping(C3dSource):
        def drain(self):
            out = super().drain()
            for k in range(0, len(out) - 1, 2):          # every pair arrives reversed
                out[k], out[k + 1] = out[k + 1], out[k]
            return out

    src = Swapping(lambda t: t + H + 0.002)
    t, e, live, rs = run(block, 23.0, 28.0, source=src, mount=TRUE_MOUNT)
    assert rs.late > 50                                    # the older of each pair: dropped and counted
    tt, _ = live.track.arrays()
    assert (np.diff(tt) > 0).all()
    assert np.isfinite(e[t > 26.5]).mean() > 0.9 and np.nanmedian(e[t > 26.5]) < 3.0


def test_a_server_slower_than_the_imus_is_interpolated_at_its_own_rate(block):
    every_fourth = [i for i in range(6000) if i % 4]         # 24 Hz instead of 95
    src = C3dSource(lambda t: t + H + 0.002, hidden=every_fourth)
    t, e, live, rs = run(block, 23.0, 28.0, source=src, mount=TRUE_MOUNT)
    assert live.track.period_s == pytest.approx(4 / 95.238, rel=0.05)
    assert np.isfinite(e[t > 26.5]).mean() > 0.95
    assert np.nanmedian(e[t > 26.5]) < 5.0


def test_a_body_name_that_is_not_streamed_lists_the_streamed_names():
    src = C3dSource(lambda t: t + H, names=(("broad07",), ("C1", "C2", "C3", "C4")))
    rs = ReferenceStream(src, {"arm": BodyTrack("arm", ("UA1", "UA2", "UA3"))})
    with pytest.raises(InputError) as err:
        rs.update()
    text = str(err.value)
    assert "'arm'" in text and "UA1" in text and "C1, C2, C3, C4" in text and "broad07" in text
    assert "\n" not in text


def test_tare_turns_the_imu_world_onto_the_mocap_now(block):
    said = []

    def tare_once(live, rows):
        if not said and live.q_cluster_sensor is not None and len(rows.t_s) and rows.t_s[-1] > 25.5 + 125.0:
            live.q_lab_estimate = quat.from_rotvec(np.radians([0.0, 0.0, 40.0]))     # a world 40° off
            said.append(live.tare())

    t, e, live, _ = run(block, 23.0, 27.0, mount=TRUE_MOUNT, on_step=tare_once)
    assert said and "turned onto" in said[0]
    assert live.world_source == "tare" and "world: tare" in live.describe()
    assert np.nanmedian(e[t > 26.0]) < 5.0


def test_an_absent_server_is_one_line_naming_it_and_the_frames_go_on(tmp_path):
    """The live session's reference against a port nobody listens on: one line naming host and port (not one a
    frame), and the IMU stream's frames keep coming (update never blocks)."""
    import socket
    import time

    from imurig.cli.sessions.live_reference import LiveReferenceSession
    from imurig.rig.model import load_rig

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    said = []
    rig = load_rig(str(Path(__file__).parent / "data" / "rigs" / "broad07_markers.toml"))
    session = LiveReferenceSession(f"qtm://127.0.0.1:{port}", rig, say=said.append)
    steps = []
    frame = session.frames(lambda: steps.append(time.monotonic()))
    session.start()
    try:
        t_end = time.monotonic() + 2.5
        while time.monotonic() < t_end:
            frame()
            time.sleep(1 / 60)
    finally:
        session.stop()
    assert len(steps) > 60                                   # ~150 frames in 2.5 s: none held up
    assert max(np.diff(steps)) < 0.5
    lines = [x for x in said if f"127.0.0.1:{port}" in x]
    assert len(lines) == 1 and "the IMU view goes on" in lines[0], said
    assert "not connected" in session.hud().splitlines()[0]


def test_hud_and_a_mark_that_lands_in_both_streams_record(tmp_path):
    """The session's HUD lines with a reference, and the m key's mark: in the recording's /events with the IMU
    side's host time and the newest mocap frame's number and times, beside the reference's own frames."""
    import time

    from imurig.cli.sessions.live import RecordingKeys
    from imurig.cli.sessions.live_reference import LiveReferenceSession
    from imurig.drivers.recording import RecordingWriter, read_recording
    from imurig.rig.check.recorded_reference import recorded_frames
    from imurig.rig.model import load_rig

    rig = load_rig(str(Path(__file__).parent / "data" / "rigs" / "broad07_markers.toml"))
    h0 = time.monotonic()
    src = C3dSource(lambda t: t + h0)
    session = LiveReferenceSession(src.url, rig, source=src, say=lambda text: None)
    out = tmp_path / "rec.mcap"
    writer = RecordingWriter(out)
    session.start(writer, writer.clock_offset_ns)
    keys = RecordingKeys(writer, [], out)
    keys.reference = session
    src.release(h0 + 2.0)                           # 2 s of frames
    session.update()
    answer = keys.mark()
    session.stop()
    writer.close()
    hud = session.hud().splitlines()
    assert hud[0].startswith(f"ref {src.url}:") and "0 dropped, 0 out of order" in hud[0]
    assert "imu: occluded 0%" in hud[1] and "mount: online" in hud[1]
    assert answer == "mark 1 written"
    rec = read_recording(out)
    marks = [e for _, e in rec.events if e.get("event") == "mark"]
    assert len(marks) == 1
    newest = recorded_frames(rec)[-1][1]
    assert marks[0]["reference_frame"] == newest.frame_number == src.next - 1
    assert marks[0]["reference_mocap_time_s"] == pytest.approx(newest.mocap_time_s)
    assert marks[0]["reference"] == src.url and marks[0]["host_time_ns"] > 0


def test_from_check_reads_the_mount_of_a_check_folder(tmp_path):
    import json

    from imurig.cli.sessions.live_reference import LiveReferenceSession
    from imurig.rig.model import load_rig

    rig = load_rig(str(Path(__file__).parent / "data" / "rigs" / "broad07_markers.toml"))
    src = C3dSource(lambda t: t + H)
    (tmp_path / "metrics.json").write_text(json.dumps({"q_cluster_sensor": TRUE_MOUNT.tolist()}))
    session = LiveReferenceSession(src.url, rig, source=src, check_folder=str(tmp_path), say=lambda text: None)
    a = session.alignments["imu"]
    assert a.mount_source == f"from {tmp_path}" and np.allclose(a.q_cluster_sensor, TRUE_MOUNT)
    (tmp_path / "metrics.json").write_text(json.dumps({"time_offset_s": 0.1}))
    with pytest.raises(InputError, match="no q_cluster_sensor"):
        LiveReferenceSession(src.url, rig, source=src, check_folder=str(tmp_path), say=lambda text: None)


@pytest.mark.parametrize("kind", ["qtm"])        # "natnet" too passes (7.5 s); ref's source tests cover its pause
def test_a_real_protocol_stream_that_stops_and_resumes(kind):
    """The fake server (tests/mocap/) pauses 1.5 s and resumes: the HUD says how long nothing came, the body's
    buffer has a hole there (its error a gap), and frames come again; what is said on stderr is kept for the
    report."""
    import sys
    import time

    pytest.importorskip("qtm_rt" if kind == "qtm" else "natnet")
    sys.path.insert(0, str(Path(__file__).parent))
    from imurig.cli.sessions.live_reference import LiveReferenceSession
    from imurig.rig.model import load_rig

    if kind == "qtm":
        from mocap.qtm_server import QtmServer as Server
    else:
        from mocap.natnet_server import NatNetServer as Server
    rig = load_rig(str(Path(__file__).parent / "data" / "rigs" / "broad07_markers.toml"))
    server = Server().start()
    said, huds = [], []
    session = LiveReferenceSession(server.url, rig, say=said.append)
    frame = session.frames(lambda: None)
    session.start()

    def run_for(seconds):
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end:
            frame()
            huds.append(session.hud().splitlines()[0])
            time.sleep(1 / 60)

    try:
        run_for(1.0)
        before = session.stream.frames
        server.schedule.pause()
        run_for(1.4)
        paused_hud = huds[-1]
        server.schedule.resume()
        run_for(1.2)
    finally:
        session.stop()
        server.stop()
    print(said, paused_hud)
    assert before > 30
    assert "no frame for 1" in paused_hud                    # QTM: connected and silent; NatNet (UDP): lost
    t, _ = session.alignments["imu"].track.arrays()
    assert np.diff(t).max() > 1.2                            # the hole: no frame made up
    assert session.stream.frames > before + 30               # and frames again
    assert "no frame for" not in huds[-1]
