"""The streaming trail and the replay source, against the batch results on real data."""
from __future__ import annotations

import numpy as np
import pytest

from conftest import BUNDLED_LOG
from imurig.drivers.capture import decode_capture, open_capture
from imurig.drivers.protocols import make_decoder
from imurig.drivers.replay import ReplayClock
from imurig.drivers.sample import samples_to_block
from imurig.drivers.sources import ReplaySource
from imurig.quat import as_matrix as quat_to_matrices
from imurig.rig.estimate.integrate import integrate_zoh
from imurig.viz.colour import Painter, cmap_table
from imurig.viz.ribbon import frame_ribbon_vertices, pointer_tip_path, ribbon_profile, sweep_faces
from imurig.viz.trail import StreamingSweep, decimate_indices


@pytest.fixture(scope="module")
def broad07():
    """The bundled recording decoded and integrated in one batch: (t, gyro, q)."""
    cap = open_capture(BUNDLED_LOG)
    block = samples_to_block(decode_capture(cap, make_decoder("xsens", sensor_id=cap.port)))
    q, _ = integrate_zoh(block.t_s, block.gyro_rad_s)
    return block.t_s, block.gyro_rad_s, q


def ribbon_inputs(q):
    return pointer_tip_path(q), quat_to_matrices(q)


@pytest.mark.parametrize("block", [1, 7, 500, 5000])
def test_trail_recent_part_is_the_newest_samples_at_full_resolution(broad07, block):
    _, _, q = broad07
    q = q[10000:16000]
    c, f = ribbon_inputs(q)
    sweep = StreamingSweep(ribbon_profile(0.08), recent_capacity=1024, frozen_budget=100000, meshes=False)
    for a in range(0, len(q), block):
        sweep.append(c[a:a + block], f[a:a + block], np.arange(a, min(a + block, len(q)), dtype=float))
    assert sweep.n_samples == len(q)
    n = sweep.n_recent
    expected = frame_ribbon_vertices(c[-n:], q[-n:], 0.08).astype(np.float32)
    np.testing.assert_allclose(sweep.recent_vertices(), expected, atol=1e-6)
    # The frozen part ends on the ring the recent part starts with (the two meshes join), and starts at sample 0.
    frozen = sweep.frozen_vertices()
    np.testing.assert_array_equal(frozen[-2:], sweep.recent_vertices()[:2])
    np.testing.assert_allclose(frozen[:2], frame_ribbon_vertices(c[:1], q[:1], 0.08), atol=1e-6)
    assert sweep.freezes == (len(q) - 1024) // 511 + 1


def test_decimation_keeps_twists_and_thins_steady_runs():
    n = 1000
    s = np.linspace(0, 1, n)
    centres = np.stack([s, 0 * s, 0 * s], axis=1)                         # straight 1 m run
    steady = np.tile(np.eye(3), (n, 1, 1))
    keep = decimate_indices(centres, steady, max_step=0.05)
    assert keep[0] == 0 and keep[-1] == n - 1 and 20 <= len(keep) <= 23   # one sample per 5 cm
    roll = np.linspace(0, 8 * np.pi, n)                                   # four turns of roll on the same run
    c, sn = np.cos(roll), np.sin(roll)
    rolling = np.zeros((n, 3, 3))
    rolling[:, 0, 0] = 1
    rolling[:, 1, 1], rolling[:, 1, 2], rolling[:, 2, 1], rolling[:, 2, 2] = c, -sn, sn, c
    keep_roll = decimate_indices(centres, rolling, turn_tol_rad=np.radians(3), max_step=0.05)
    assert len(keep_roll) > 8 * 180 / 3 * 0.95                            # ≥ one sample per 3° of roll


def _polyline_error(centres, frames, keep):
    """(largest distance of a dropped sample from the kept polyline, largest rotation between consecutive kept
    frames in rad)."""
    dist = 0.0
    for a, b in zip(keep[:-1], keep[1:]):
        if b - a > 1:
            p, u = centres[a + 1:b] - centres[a], centres[b] - centres[a]
            s = np.clip(p @ u / max(u @ u, 1e-300), 0.0, 1.0)
            dist = max(dist, float(np.max(np.linalg.norm(p - s[:, None] * u, axis=1))))
    trace = np.einsum("nij,nij->n", frames[keep[1:]], frames[keep[:-1]])
    return dist, float(np.max(np.arccos(np.clip(0.5 * (trace - 1.0), -1.0, 1.0))))


def test_decimation_drops_a_still_sensors_noise_and_keeps_real_motion_within_a_pixel(broad07):
    """Real data (the bundled recording's 285.7 Hz Xsens gyro, integrated): in its still stretches the tip moves by
    noise only, and nearly all of it goes; over the whole trial no dropped sample is a pixel off the kept path on a
    sphere of reach 440 px across (an 800×600 window's), no two kept frames are more than the tolerance (plus one
    sample's turn) apart, and fewer than 3/4 of the samples are kept."""
    t, gyro, q = broad07
    c, f = ribbon_inputs(q)
    speed = np.linalg.norm(gyro, axis=1)
    still = speed < np.radians(2.0)                                     # a sensor at rest: only noise and bias
    runs = np.flatnonzero(np.diff(np.concatenate([[0], still.astype(int), [0]])))
    starts, stops = runs[0::2], runs[1::2]
    longest = int(np.argmax(stops - starts))
    a, b = starts[longest], stops[longest]
    assert b - a >= 200                                                 # seconds of rest, not a pause
    kept_still = decimate_indices(c[a:b], f[a:b])
    assert len(kept_still) <= 0.1 * (b - a)
    per_sample = float(np.max(speed)) * float(np.max(np.diff(t)))
    kept = 0
    for start in range(0, len(q) - 512, 512):                           # the chunks a freeze decimates
        keep = decimate_indices(c[start:start + 512], f[start:start + 512])
        dist, turn = _polyline_error(c[start:start + 512], f[start:start + 512], keep)
        assert dist < 1.0 / 220.0 and turn <= np.radians(3.0) + per_sample
        kept += len(keep)
    assert kept < 0.75 * (len(q) - 512)


def test_trail_stays_bounded_however_long(broad07):
    _, _, q = broad07
    c, f = ribbon_inputs(q)
    sweep = StreamingSweep(ribbon_profile(0.08), recent_capacity=2048, frozen_budget=6000, meshes=False)
    for _ in range(4):                                                    # 210k samples of fast rotation
        for a in range(0, len(q), 4096):
            sweep.append(c[a:a + 4096], f[a:a + 4096], np.zeros(len(c[a:a + 4096])))
    assert sweep.n_samples == 4 * len(q)
    assert sweep.thinnings > 0 and sweep.drawn_rings <= 6000 + 2048


def test_trail_meshes_see_every_write(broad07):
    """The VTK arrays are what the renderer draws: they must hold the appended rings and be marked modified."""
    _, _, q = broad07
    c, f = ribbon_inputs(q[20000:23000])
    sweep = StreamingSweep(ribbon_profile(0.08), recent_capacity=1024, frozen_budget=100000)
    sweep.append(c[:100], f[:100], np.arange(100.0))
    before = sweep.recent.GetPoints().GetData().GetMTime()
    sweep.append(c[100:110], f[100:110], np.arange(100.0, 110.0))
    assert sweep.recent.GetPoints().GetData().GetMTime() > before
    # the mesh holds the written rings and the quads joining them, nothing of the unwritten capacity
    np.testing.assert_array_equal(np.asarray(sweep.recent.points), sweep.recent_vertices())
    np.testing.assert_array_equal(sweep.recent.faces, sweep_faces(110, 2, closed=False))
    assert len(sweep.recent.point_data["rgb"]) == len(sweep.recent.point_data["Normals"]) == 220
    sweep.append(c[110:], f[110:], np.arange(110.0, 3000.0))
    assert sweep.recent.n_points == 2 * sweep.n_recent and sweep.recent.n_cells == sweep.n_recent - 1
    np.testing.assert_array_equal(np.asarray(sweep.recent.points), sweep.recent_vertices())
    assert sweep.frozen.n_points == 2 * sweep.n_frozen and sweep.frozen.n_cells == sweep.n_frozen - 1
    np.testing.assert_array_equal(np.asarray(sweep.frozen.points), sweep.frozen_vertices())
    np.testing.assert_array_equal(np.asarray(sweep.frozen.point_data["value"])[-2:], [sweep._values[0]] * 2)
    # one ring written (after a clear): two held, the second on the first (one quad of no area); the arrays keep
    # their buffers, so the views written into are still the mesh's
    sweep.clear()
    sweep.append(c[:1], f[:1], [7.0])
    pts = np.asarray(sweep.recent.points)
    assert sweep.recent.n_cells == 1 and len(pts) == 4
    np.testing.assert_array_equal(pts[2:], pts[:2])
    sweep.append(c[1:900], f[1:900], np.arange(1.0, 900.0))
    np.testing.assert_array_equal(np.asarray(sweep.recent.points), sweep.recent_vertices())
    np.testing.assert_array_equal(np.asarray(sweep.recent.point_data["value"])[::2], sweep._values[:900])


def test_replay_source_releases_samples_at_their_receive_times():
    cap = open_capture(BUNDLED_LOG)
    now = [0.0]
    clock = ReplayClock(speed=2.0, time_source=lambda: now[0])
    src = ReplaySource(cap, lambda: make_decoder("xsens", sensor_id=cap.port), clock)
    all_samples = decode_capture(cap, make_decoder("xsens", sensor_id=cap.port))
    got = []
    for wall in np.arange(0.0, src.duration_s / 2 + 1.0, 0.5):
        now[0] = wall
        new = src.drain()
        assert all(s.t_s >= got[-1].t_s for s in new[:1]) if got else True
        got.extend(new)
    assert got == all_samples and src.finished and src.position_s == src.duration_s
    assert src.status.samples == len(all_samples) and src.status.checksum_errors == 0
    src.seek(10.0)
    again = src.drain()
    assert again == all_samples[:len(again)] and 0 < len(again) < len(all_samples)
    clock.pause()
    now[0] += 100.0
    assert src.drain() == []


@pytest.mark.parametrize("tube", [False, True])
def test_trail_is_painted_once_per_ring_with_the_colours_of_every_vertex(broad07, tube):
    """The paint (a colour map over a moving range, faded by age) is asked once per ring, not once per vertex (every
    vertex of a ring has its value and time: a ribbon's two, a tube's ten), on appends and on a repaint of the whole
    trail; the colours drawn are those the paint gives every vertex."""
    from imurig.viz.colour import Painter, cmap_table
    from imurig.viz.ribbon import tube_profile

    _, _, q = broad07
    c, f = ribbon_inputs(q[20000:23000])
    painter = Painter(cmap_table("viridis"), window_s=1.5)
    asked = []

    def paint(values, times):
        asked.append(len(values))
        return painter(values, times)

    profile = tube_profile(0.05, sides=10) if tube else ribbon_profile(0.08)
    sweep = StreamingSweep(profile, closed=tube, normals_profile=profile / 0.05 if tube else None,
                           recent_capacity=512, frozen_budget=100000, paint=paint)
    times = np.arange(len(c)) / 285.7
    values = np.sin(times)
    for a in range(0, len(c), 97):
        sweep.append(c[a:a + 97], f[a:a + 97], values[a:a + 97], times[a:a + 97])
    painter.lo, painter.hi, painter.now = -0.5, 0.8, float(times[-1])
    asked.clear()
    sweep.repaint()
    assert sum(asked) == sweep.n_frozen + sweep.n_recent              # rings, not vertices
    m = sweep.ring
    for rgb, scalars, ring_times in ((sweep._frgb[:sweep.n_frozen * m], sweep._fscalars[:sweep.n_frozen * m],
                                      sweep._ftimes[:sweep.n_frozen]),
                                     (sweep._rgb[:sweep.n_recent * m], sweep._scalars[:sweep.n_recent * m],
                                      sweep._times[:sweep.n_recent])):
        np.testing.assert_array_equal(rgb, painter(scalars, np.repeat(ring_times, m)))
    np.testing.assert_array_equal(np.asarray(sweep.frozen.point_data["rgb"]), sweep._frgb[:sweep.n_frozen * m])
    np.testing.assert_array_equal(np.asarray(sweep.recent.point_data["rgb"])[:sweep.n_recent * m],
                                  sweep._rgb[:sweep.n_recent * m])


@pytest.mark.parametrize("block", [7, 33])
def test_a_strided_recent_mesh_draws_every_kth_ring_and_the_newest_and_keeps_every_sample(broad07, block):
    """A scene of many trails draws every stride-th recent ring (rig_scene.draw_spacing_s); the buffer, the frozen part
    and the colours stay those of the sweep that draws every ring. The recording's 285.7 Hz and 10.5 ms: every third."""
    t, _, q = broad07
    t, q = t[20000:24000] - t[20000], q[20000:24000]
    c, f = ribbon_inputs(q)
    paint = Painter(cmap_table("viridis"), window_s=6.0)
    paint.lo, paint.hi = 0.0, float(t[-1])
    every = StreamingSweep(ribbon_profile(0.08), recent_capacity=512, frozen_budget=100000, paint=paint)
    strided = StreamingSweep(ribbon_profile(0.08), recent_capacity=512, frozen_budget=100000, paint=paint,
                             draw_spacing_s=0.0105)
    checked = 0
    for a in range(0, len(q), block):
        for s in (every, strided):
            s.append(c[a:a + block], f[a:a + block], t[a:a + block], t[a:a + block])
        if a > 2000 and a % (5 * block) == 0:          # the window moves on: cut, faded, repainted
            paint.now = float(t[a])
            for s in (every, strided):
                s.trim_before(paint.now - 1.0)
                s.repaint()
        n = strided.n_recent
        if n < 16:
            continue
        assert strided.stride == 3 and every.stride == 1
        rings = np.unique(np.r_[np.arange(0, n, 3), n - 1])
        rows = (rings[:, None] * 2 + np.arange(2)).ravel()
        np.testing.assert_array_equal(np.asarray(strided.recent.points), strided.recent_vertices()[rows])
        np.testing.assert_array_equal(np.asarray(strided.recent.points), np.asarray(every.recent.points)[rows])
        np.testing.assert_array_equal(np.asarray(strided.recent.point_data["rgb"]),
                                      np.asarray(every.recent.point_data["rgb"])[rows])
        np.testing.assert_array_equal(np.asarray(strided.recent.point_data["Normals"]),
                                      np.asarray(every.recent.point_data["Normals"])[rows])
        assert strided.recent.n_cells == len(rings) - 1
        checked += 1
    assert checked > 50 and strided.freezes == every.freezes > 5
    np.testing.assert_array_equal(strided.frozen_vertices(), every.frozen_vertices())
    np.testing.assert_array_equal(np.asarray(strided.frozen.point_data["rgb"]),
                                  np.asarray(every.frozen.point_data["rgb"]))
    # a rate whose samples are farther apart than the spacing draws every ring
    slow = StreamingSweep(ribbon_profile(0.08), recent_capacity=512, frozen_budget=100000, draw_spacing_s=0.002)
    slow.append(c[:100], f[:100], t[:100], t[:100])
    assert slow.stride == 1 and slow.recent.n_points == 200
