"""Offscreen renders of the bundled replay through the real view: not blank, the ribbon's colours where its
samples project, pictures that change as the replay advances, and the HUD's figures."""
from __future__ import annotations

import colorsys

import numpy as np
import pytest

from _view_helpers import replay_view as make_replay_view
from conftest import BUNDLED_LOG
from imurig.drivers.capture import open_capture
from imurig.drivers.protocols import make_decoder

SIZE = (480, 360)


@pytest.fixture
def replay_view():
    from imurig.viz.scene import new_plotter

    made = []

    def make(rig=None, setups=None, **options):
        plotter = new_plotter(True, SIZE)
        made.append(plotter)
        return make_replay_view(plotter, BUNDLED_LOG, rig=rig, setups=setups, frozen_budget=1_000_000, **options)

    yield make
    for p in made:
        p.close()


def trail(view):
    """The one traced point's sweep of a pointer view."""
    return next(iter(view.rig_scene.sweeps.values()))


def frame_at(view, stream, t_s):
    stream.seek(t_s)
    view.step()
    view.plotter.camera_position = [(0.6, -4.4, 1.9), (0, 0, 0), (0, 0, 1)]
    return view.image().astype(int)


def saturated(img):
    return (img.max(axis=-1) - img.min(axis=-1)) / np.maximum(img.max(axis=-1), 1) > 0.35


def test_frames_are_not_blank_and_change_as_the_replay_advances(replay_view):
    view, source = replay_view()
    scene = np.s_[:, : int(0.85 * SIZE[0])]                   # left of the colour bar
    empty = view.image().astype(int)[scene]
    early = frame_at(view, source, 40.0)[scene]
    late = frame_at(view, source, 183.0)[scene]
    assert saturated(empty).mean() < 0.01    # greys (and the small world-axes widget) before any sample
    assert saturated(early).mean() > saturated(empty).mean() + 0.01
    assert saturated(late).mean() > saturated(early).mean() + 0.04
    changed = np.any(np.abs(late - early) > 30, axis=-1)
    assert changed.mean() > 0.05


def display_coords(plotter, points):
    import vtk

    c = vtk.vtkCoordinate()
    c.SetCoordinateSystemToWorld()
    out = []
    for p in points:
        c.SetValue(*map(float, p))
        out.append(c.GetComputedDoubleDisplayValue(plotter.renderer))
    return np.array(out)


def hue_deg(rgb):
    return np.array([colorsys.rgb_to_hsv(*(np.asarray(c) / 255.0))[0] * 360.0 for c in rgb])


def test_ribbon_shows_its_colour_map_where_its_samples_are(replay_view):
    """Project ring centres of the trail into the image (rings spread evenly over the trail's time): the pixel there
    has the hue of the colour map at that ring's time (old rings purple-blue, new ones green-yellow), for most rings
    (some are hidden by others)."""
    view, source = replay_view()
    img = frame_at(view, source, 120.0)
    sweep = trail(view)
    verts = np.vstack([sweep.frozen_vertices(), sweep.recent_vertices()]).astype(float)
    values = np.concatenate([np.asarray(sweep.frozen.point_data["value"]),
                             np.asarray(sweep.recent.point_data["value"])])[0::2]
    centres = 0.5 * (verts[0::2] + verts[1::2])
    # 400 rings evenly spread in time (the values are the rings' times): the decimation draws a still stretch with
    # few rings and a fast one with many, so rings picked evenly by index would be mostly the fast stretches'
    assert np.all(np.diff(values) >= 0)
    pick = np.minimum(np.searchsorted(values, np.linspace(values[0], values[-1], 400)), len(values) - 1)
    xy = display_coords(view.plotter, centres[pick])
    lo, hi = view._lut.scalar_range
    h, w = img.shape[:2]
    col = np.clip(np.round(xy[:, 0]).astype(int), 0, w - 1)
    row = np.clip(h - 1 - np.round(xy[:, 1]).astype(int), 0, h - 1)
    pixels = img[row, col]
    expected = 255 * np.array([np.asarray(view._lut.map_value(float(v)))[:3] for v in values[pick]])
    visible = saturated(pixels[None])[0]
    assert visible.mean() > 0.5

    def match(colours):
        d = np.abs((hue_deg(pixels[visible]) - hue_deg(colours[visible]) + 180) % 360 - 180)
        return np.mean(d < 25)

    # Most rings show their own colour; far fewer would if the map ran the other way (time reversed).
    reversed_map = 255 * np.array([np.asarray(view._lut.map_value(float(hi - v)))[:3] for v in values[pick]])
    assert match(expected) > 0.5 and match(expected) > 2 * match(reversed_map), (match(expected), match(reversed_map))
    # And the map spans purple to yellow-green over the picture: both ends are drawn.
    assert hue_deg(expected[:20]).mean() > 200 and hue_deg(expected[-20:]).mean() < 140


def test_hud_reports_rate_health_and_time(replay_view):
    view, stream = replay_view()
    stream.seek(100.0)
    view.step()
    hud = view.hud_text()
    assert "285.7 Hz" in hud                                      # BROAD 07 runs at 285.714 Hz
    assert "checksum errors 0" in hud and "gaps 0" in hud and "paused" in hud
    assert "replay   100.0 / 183.8 s" in hud


def test_hud_tells_invalid_samples_from_late_ones(replay_view):
    """The stream counts an invalid sample (an impossible rate, dropped as a gap) among its dropped ones; the HUD
    shows it apart, so a corrupt sensor is not read as a slow one."""
    from dataclasses import replace

    view, stream = replay_view()
    stream.seek(50.0)
    view.step()
    st = view.status[0]
    view.status = (replace(st, dropped=st.dropped + 3, invalid=2),)
    hud = view.hud_text()
    late = st.dropped + 1
    assert (f"late/dropped {late} " in hud or f"late {late} " in hud) and "invalid 2" in hud, hud
    view.status = (st,)
    assert "invalid" not in view.hud_text()


def test_colour_by_angular_speed_writes_degrees_per_second(replay_view):
    from imurig.drivers.capture import decode_capture

    view, stream = replay_view(colour="speed")
    stream.seek(30.0)
    view.step()
    sweep = trail(view)
    n = sweep.n_samples
    cap = open_capture(BUNDLED_LOG)
    gyro = np.array([s.gyro_rad_s for s in decode_capture(cap, make_decoder("xsens"))][:n])
    newest = np.asarray(sweep.recent.point_data["value"])[0:2 * sweep.n_recent:2]
    np.testing.assert_allclose(newest, np.degrees(np.linalg.norm(gyro[n - sweep.n_recent:], axis=1)), rtol=1e-5)


def test_reference_error_matches_the_batch_integrator_against_broad(replay_view):
    """With the BROAD trial the log was made from as reference, the stream starts at its first orientation and
    its error (HUD and colour) is the angle between the batch causal4 orientation and ``opt_quat``."""
    from _view_helpers import PARAMS
    from conftest import BROAD
    from imurig import quat
    from imurig.rig.check.replay_reference import broad_reference
    from imurig.drivers.broad import read_broad
    from imurig.drivers.capture import decode_capture
    from imurig.drivers.sample import samples_to_block
    from imurig.rig.estimate.integrate import integrate
    from imurig.rig.stream import SensorSetup, block_rate_hz

    trial_path = BROAD / "07_undisturbed_fast_rotation_B.hdf5"
    cap = open_capture(BUNDLED_LOG)
    block = samples_to_block(decode_capture(cap, make_decoder("xsens")))
    rate = block_rate_hz(block)
    reference, q0 = broad_reference(str(trial_path), block, PARAMS, rate)
    view, stream = replay_view(setups={"ttyUSB0": SensorSetup(q0=q0, rate_hz=rate, reference=reference)},
                               colour="error")
    stream.seek(90.0)
    view.step()
    st = view.status[0]
    n = st.samples
    q, _ = integrate(block.t_s[:n], block.gyro_rad_s[:n], method="causal4", q0=q0, nominal_dt_s=1 / rate)
    opt = read_broad(trial_path).opt_quat[:n]
    err_deg = np.degrees(quat.angle_between_rad(opt, q))
    last = np.flatnonzero(np.isfinite(err_deg))[-1]
    assert abs(st.error_deg - err_deg[last]) < 1e-6
    assert f"error {err_deg[last]:6.2f} deg" in view.hud_text()
    first = np.flatnonzero(np.isfinite(err_deg))[0]           # tracking starts 2.8 s in, at rest
    assert err_deg[first] < 1e-6                               # … where the stream meets the reference
    assert 5.0 < err_deg[last] < 90.0                          # gyro-only drift after ~58 s of fast motion
    drawn = np.asarray(trail(view).recent.point_data["value"])[0:2 * trail(view).n_recent:2]
    np.testing.assert_allclose(drawn, err_deg[n - trail(view).n_recent:], atol=1e-4)


def test_replay_movie_frames_follow_the_replay(cli, tmp_path):
    """``--movie`` frame k shows log time k·speed/fps: 0, 30, 60, 90 s here, and the trail grows frame by frame."""
    import imageio.v2 as imageio

    gif = tmp_path / "r.gif"
    proc = cli("replay", str(BUNDLED_LOG), "--movie", str(gif), "--speed", "150", "--fps", "5", "--length", "90",
               "--size", "320x240", "--lean")
    assert "(4 frames: replay 0.0–90.0 s)" in proc.stderr
    frames = [np.asarray(f)[..., :3].astype(int) for f in imageio.mimread(gif)]
    assert len(frames) == 4 and frames[0].shape == (240, 320, 3)
    scene = np.s_[:, :270]
    ribbon = [saturated(f[scene]).mean() for f in frames]
    assert ribbon[2] > ribbon[0] + 0.005 and ribbon[3] > ribbon[2]    # (the first 27 s are at rest)


def test_rig_points_sweep_their_traced_paths(replay_view):
    """With a one-sensor rig (lever arm, mount, a rigid child body) every point of interest sweeps a ribbon whose
    centre line is ``Rig.traced_paths`` of the batch orientations, sample by sample."""
    from conftest import DATA
    from imurig.drivers.capture import decode_capture
    from imurig.drivers.sample import samples_to_block
    from imurig.rig.estimate.integrate import integrate
    from imurig.rig.model import load_rig

    rig = load_rig(DATA / "viz" / "stick.toml")
    view, stream = replay_view(rig=rig)
    stream.seek(80.0)
    view.step()
    n = view.status[0].samples
    block = samples_to_block(decode_capture(open_capture(BUNDLED_LOG), make_decoder("xsens")))
    q, _ = integrate(block.t_s[:n], block.gyro_rad_s[:n], method="causal4")
    paths = rig.traced_paths(q)
    assert set(view.rig_scene.sweeps) == {"tip", "blade_end"}
    for name, sweep in view.rig_scene.sweeps.items():
        v = sweep.recent_vertices().astype(float)
        centres = 0.5 * (v[0::2] + v[1::2])
        np.testing.assert_allclose(centres, paths[name][-sweep.n_recent:], atol=2e-6)
    np.testing.assert_allclose(np.linalg.norm(paths["blade_end"] - [0, 0, 0.5], axis=1), np.hypot(0.6, 0.1),
                               rtol=1e-9)
    img = view.image()
    assert saturated(img[:, :400].astype(int)).mean() > 0.02


def test_streaming_colour_range_grows_through_round_values(replay_view):
    """While streaming, the time colour range covers every drawn value, steps through 1, 2, 5 × 10^k (each change
    re-maps the trail and re-rasterises the bar's labels) and its labels fall on round steps."""
    from imurig.rig.model import default_rig
    from imurig.rig.stream import RigStream, SensorSetup
    from imurig.viz.scene import new_plotter
    from imurig.viz.view import RibbonView, round_ceiling

    cap = open_capture(BUNDLED_LOG)
    decoder = make_decoder("xsens", sensor_id=cap.port)
    samples = [s for _, data in cap.chunks[:2000] for s in decoder.feed(data, 0.0)]
    assert len(samples) > 5000                              # ~20 s at the trial's 286 Hz

    class FivePerFrame:                                     # ~60 frames a second
        status = None
        i = 0

        def drain(self):
            self.i += 5
            return samples[self.i - 5:self.i]

    rig = default_rig("imu")
    stream = RigStream(rig, {"imu": FivePerFrame()}, setups={"imu": SensorSetup(rate_hz=1 / 0.0035)})
    plotter = new_plotter(True, SIZE)
    view = RibbonView(plotter, rig, frames=stream.step)
    tops = []
    for k in range(0, len(samples), 5):
        view.step()
        top = view._lut.scalar_range[1]
        drawn = samples[min(k + 5, len(samples)) - 1].t_s - samples[0].t_s
        assert top >= drawn
        if not tops or top != tops[-1]:
            tops.append(top)
    assert all(top == round_ceiling(top) for top in tops)
    assert len(tops) <= 3 * 5                               # from ms to ~20 s: under five decades
    assert tops[-1] < 2.5 * (samples[-1].t_s - samples[0].t_s)
    bar = view._bar
    n_labels, fmt = bar.GetNumberOfLabels(), bar.GetLabelFormat()
    steps = [fmt % (tops[-1] * i / (n_labels - 1)) for i in range(n_labels)]
    assert len(set(steps)) == n_labels and steps[-1] == fmt % tops[-1]
    assert all(float(a) == pytest.approx(i * float(steps[1])) for i, a in enumerate(steps))
    # a restarted drawing (seek back, tare) starts the map again: its colours span the new trail, not the old one
    view.clear()
    assert view._lut.scalar_range[1] < 0.01
    assert all(p.hi == view._lut.scalar_range[1] for p in view.painters.values())
    plotter.close()
