"""What makes the scene legible, on the bundled logs (offscreen): the trails' time window and fading, a colour,
label and legend entry per traced point, a scene scaled to the rig, text that fits small windows, and the
parallel-transport path ribbons (streamed as the batch form, closed loops corrected)."""
from __future__ import annotations

import numpy as np
import pytest

from _view_helpers import replay_view
from conftest import BUNDLED_LOG, ROOT
from imurig import quat
from imurig.rig.model import load_rig
from imurig.viz import colour
from imurig.viz.trail import TRIM_MIN_RINGS

ARM_PAIR = ROOT / "replay_logs" / "arm_pair_xsens.mcap"
ARM_RIG = ROOT / "replay_logs" / "arm_pair.toml"


@pytest.fixture
def plotters():
    from imurig.viz.scene import new_plotter

    made = []

    def make(size=(480, 360)):
        made.append(new_plotter(True, size))
        return made[-1]

    yield make
    for p in made:
        p.close()


def _ring_times_and_rgb(sweep):
    """(times, rgb) of the rings drawn with area: the frozen part, and the recent rings past the collapsed ones."""
    m = sweep.ring
    t = np.concatenate([sweep._ftimes[:sweep.n_frozen], sweep._times[sweep._collapsed:sweep.n_recent]])
    rgb = np.concatenate([sweep._frgb[:sweep.n_frozen * m:m], sweep._rgb[sweep._collapsed * m:sweep.n_recent * m:m]])
    return t, rgb


def test_a_windowed_view_ages_its_trails_and_rewrites_its_hud_in_frames_of_their_own(plotters):
    """With a trail window, a refresh fades the trails (and moves the colour bar) in one frame and rewrites the HUD's
    text in the next: each costs a software renderer a few ms, and one frame paying both set the live window's
    worst latencies. The HUD still follows every refresh, one frame later, saying the newest time."""
    view, stream = replay_view(plotters(), BUNDLED_LOG, trail_s=5.0)
    view.options.hud_interval_s = 0.0
    done = []
    age, hud = view._age_trails, view._update_hud
    view._age_trails = lambda: (done.append(("age", view.frames_drawn)), age())[1]
    view._update_hud = lambda: (done.append(("hud", view.frames_drawn)), hud())[1]
    for k in range(1, 41):
        stream.replay.clock.seek(0.25 * k)
        view.step()
    frames = [frame for _, frame in done]
    assert len(frames) == len(set(frames)), done                     # never both in one frame
    kinds = [kind for kind, _ in done]
    assert kinds.count("age") >= 19 and kinds.count("hud") >= 19
    assert all(b == "hud" and f2 == f1 + 1 for (a, f1), (b, f2) in zip(done, done[1:]) if a == "age")
    assert done[-1][0] == "hud" and f"t = {view._t_last - view._t_zero:8.2f} s" in view._hud.GetInput()


def test_the_trails_keep_a_time_window_and_fade_out(plotters):
    """Streamed frame by frame to 60 s with a 5 s window: nothing older than the window shows its own colour
    (at most a few frozen rings wait, fully faded, for the next cut), the newest ring has the top of the map, and
    the colour fades with age towards the background; the still drawn at once shows the same window."""
    window = 5.0
    view, stream = replay_view(plotters(), BUNDLED_LOG, trail_s=window)
    view.options.hud_interval_s = 0.0
    for k in range(1, 301):
        stream.replay.clock.seek(0.2 * k)
        view.step()
    view.image()
    sweep = next(iter(view.rig_scene.sweeps.values()))
    painter = next(iter(view.painters.values()))
    now = view._t_last - view._t_zero
    t, rgb = _ring_times_and_rgb(sweep)
    stale = t < now - window
    assert stale.sum() < TRIM_MIN_RINGS
    faded = painter(np.array([0.0]), np.array([now - window]))[0]
    assert np.all(np.abs(rgb[stale].astype(int) - faded) <= 1)
    top = (np.asarray(painter.table[-1]) * 255 + 0.5).astype(np.uint8)
    np.testing.assert_array_equal(rgb[-1], top)
    assert view._lut.scalar_range == pytest.approx((now - window, now))      # time colours cover the window
    # fading: the distance to the background grows with age (within the window, by ring, non-increasing colour)
    bg = np.asarray(colour.FADE_TO) * 255
    fresh = ~stale
    dist = np.linalg.norm(rgb[fresh].astype(float) - bg, axis=1)
    assert dist[-1] > 3 * dist[0]
    # A still of the same moment draws the same window (from the whole history at once).
    still, still_stream = replay_view(plotters(), BUNDLED_LOG, trail_s=window)
    still_stream.seek(60.0)
    still.step()
    still.image()
    t_still, _ = _ring_times_and_rgb(next(iter(still.rig_scene.sweeps.values())))
    assert t_still.min() >= now - window - 1e-9 and abs(t_still.max() - t.max()) < 1e-9


def test_the_colour_bar_of_a_time_window_stays_still_as_the_window_moves(plotters):
    """Coloured by time in a 5 s window, the bar shows -5 to 0 s ("0 = now") and is not touched as the window moves
    on (a bar whose range moves is rasterised again each time: ~3 ms of a software-rendered frame), while the
    trails' colours follow the window."""
    window = 5.0
    view, stream = replay_view(plotters(), BUNDLED_LOG, trail_s=window)
    view.options.hud_interval_s = 0.0
    bar = view._bar
    assert bar.GetLookupTable().GetRange() == pytest.approx((-window, 0.0)) and "0 = now" in bar.GetTitle()
    stream.replay.clock.seek(1.0)
    view.step()
    view.image()
    built, lo_before = bar.GetMTime(), view._lut.scalar_range[0]
    for k in range(1, 60):
        stream.replay.clock.seek(1.0 + 0.2 * k)
        view.step()
    view.image()
    assert bar.GetMTime() == built and bar.GetLookupTable().GetRange() == pytest.approx((-window, 0.0))
    now = view._t_last - view._t_zero
    assert view._lut.scalar_range == pytest.approx((now - window, now)) and view._lut.scalar_range[0] > lo_before


def test_a_rig_has_a_colour_label_and_legend_entry_per_point(plotters):
    rig = load_rig(ARM_RIG)
    view, stream = replay_view(plotters((800, 600)), ARM_PAIR, rig=rig,
                               channels={"ttyUSB0": "ttyUSB0", "ttyUSB1": "ttyUSB1"}, trail_s=8.0)
    stream.seek(40.0)
    view.step()
    view.image()
    assert view.options.colour == "point"
    colours = {}
    for name, sweep in view.rig_scene.sweeps.items():
        _, rgb = _ring_times_and_rgb(sweep)
        colours[name] = tuple(rgb[-1])                              # the newest ring: the point's own colour
        np.testing.assert_array_equal(rgb[-1], (view.rig_scene.point_colours[name] * 255 + 0.5).astype(np.uint8))
    assert len(set(colours.values())) == 3
    assert view._legend.names.GetInput().split("\n") == ["elbow", "wrist", "fingertip"]     # what it draws
    from vtk.util.numpy_support import vtk_to_numpy
    swatches = vtk_to_numpy(view._legend.swatches.GetMapper().GetInput().GetCellData().GetScalars())
    np.testing.assert_array_equal(swatches[1:, :3], [(view.rig_scene.point_colours[n] * 255 + 0.5).astype(np.uint8)
                                                     for n in ("elbow", "wrist", "fingertip")])
    labels = view.rig_scene.labels
    assert {labels.text(k) for k in labels.actors} >= {"elbow", "wrist", "fingertip", "upper_arm (ttyUSB0)",
                                                        "forearm (ttyUSB1)", "hand", "grid 0.1 m"}
    f = view.last_frame
    for name in ("elbow", "wrist", "fingertip"):                    # each point's name sits at its newest position
        np.testing.assert_allclose(labels.anchors[f"point:{name}"].GetValue(), f.points_m[name][-1], atol=1e-9)
    # a scene scaled to the rig: no sphere of reach, a floor grid in round cells under the arm's reach
    named = [*view.plotter.actors, *view.backdrop.named]
    assert view.actor("floor_grid") is not None and not any(k.startswith("reach_") for k in named)
    assert view.rig_scene.radius == pytest.approx(0.7)


def test_pointers_sit_side_by_side_in_spheres_of_their_own(plotters):
    view, stream = replay_view(plotters((800, 600)), ARM_PAIR)
    scene = view.rig_scene
    assert scene.pointers and not scene.pointer and view.options.colour == "point"
    a, b = (scene.offsets[s] for s in ("ttyUSB0", "ttyUSB1"))
    assert np.linalg.norm(a - b) == pytest.approx(2.6)
    # both spheres' lines in one actor (one draw, not one per pointer or per kind): every point of it on one of
    # the two spheres or on its vertical axis (the world z line, ±1.15 radius), the same count for each
    grid = view.actor("reach_grid").mapper.dataset.points
    by_sphere = []
    for s in ("ttyUSB0", "ttyUSB1"):
        d = grid - (scene.rig.body(s).lever_arm_m + scene.offsets[s])
        on_sphere = np.abs(np.linalg.norm(d, axis=1) - 1.0) < 1e-9
        on_axis = (np.linalg.norm(d[:, :2], axis=1) < 1e-9) & np.isclose(np.abs(d[:, 2]), 1.15)
        assert on_axis.sum() == 2
        by_sphere.append(on_sphere | on_axis)
    assert np.all(by_sphere[0] | by_sphere[1]) and by_sphere[0].sum() == by_sphere[1].sum() > 100
    rgb = view.actor("reach_grid").mapper.dataset.cell_data["rgb"]
    assert len({tuple(c) for c in rgb}) == 2                        # grid lines, and the darker equator + axis
    assert not any(k.startswith(("reach_equator", "world_z")) or k.startswith("reach_grid") and k != "reach_grid"
                   for k in view.plotter.actors)
    stream.seek(30.0)
    view.step()
    f = view.last_frame
    for s, off in scene.offsets.items():                            # drawn displaced; posed as the stream says
        sweep = scene.sweeps[f"{s}_tip"]
        v = sweep.recent_vertices()[-2:].astype(float)
        np.testing.assert_allclose(0.5 * (v[0] + v[1]), f.points_m[f"{s}_tip"][-1] + off, atol=1e-5)
    # both bodies' frames in one mesh (one actor): each tip ball (the black points) sits on its drawn tip
    frames = view.plotter.actors["rig_frames"].mapper.GetInput()
    points = np.asarray(frames.GetPoints().GetData())
    black = np.all(np.asarray(frames.GetPointData().GetArray("rgb")) == 17, axis=1)
    for s, off in scene.offsets.items():
        ball = black & (np.arange(len(points)) >= scene.frames.slices[s].start) & \
            (np.arange(len(points)) < scene.frames.slices[s].stop)
        assert ball.sum() > 20
        np.testing.assert_allclose(points[ball].mean(axis=0), f.points_m[f"{s}_tip"][-1] + off, atol=2e-3)
    assert not any(k.startswith("rig_frame_") for k in view.plotter.actors)
    assert {scene.labels.text(k) for k in scene.labels.actors} == {"ttyUSB0", "ttyUSB1"}


@pytest.mark.parametrize("size", [(480, 360), (1024, 768)])
def test_the_text_fits_the_window(plotters, size):
    """The title and the HUD never overlap (at 480×360 the HUD moves under the title), and each sensor has one
    block that names it once."""
    from imurig.viz.view import _extent

    rig = load_rig(ARM_RIG)
    view, stream = replay_view(plotters(size), ARM_PAIR, rig=rig, channels={"ttyUSB0": "ttyUSB0", "ttyUSB1": "ttyUSB1"})
    stream.seek(20.0)
    view.step()
    view.image()
    ren = view.plotter.renderer

    def box(actor):
        x, y = actor.GetPosition()
        w, h = _extent(actor, ren)
        return x, y, x + w, y + h

    t, hud = box(view._title), box(view._hud)
    assert t[2] <= size[0] and hud[2] <= size[0] and hud[0] >= 0 and hud[1] >= 0
    apart = t[2] < hud[0] or hud[3] <= t[1]
    assert apart, (t, hud)
    if size[0] >= 1000:
        assert hud[3] > t[1]                                        # room enough: side by side
    text = view.hud_text()
    for sensor in ("ttyUSB0", "ttyUSB1"):
        assert text.count(sensor) == 1


def test_a_rig_of_many_sensors_gets_a_line_each_and_keeps_the_window(plotters):
    """The bundled 16-IMU recording at 12 s: one HUD line per sensor (its rate, its samples, and what is wrong or
    ok) under the estimator named once, instead of 16 blocks of three lines that filled the window's height; the
    upper arms, which have had no rest yet, say so. The HUD fits the 1024x768 window with room below it, and a body
    whose sensor has its name is not labelled "hip (hip)"."""
    from imurig.viz.view import HUD_BLOCKS_UP_TO, _extent

    rig = load_rig(ROOT / "replay_logs" / "full_body.toml")
    assert len(rig.sensors) > HUD_BLOCKS_UP_TO
    from imurig.rig.stream import StreamParams

    view, stream = replay_view(plotters((1024, 768)), ROOT / "replay_logs" / "full_body_xsens.mcap", rig=rig,
                               params=StreamParams(method="causal4"))      # bias auto, as imurig replay runs
    stream.seek(12.0)
    view.step()
    view.image()
    lines = view.hud_text().splitlines()
    assert lines[0] == "16 sensors: gyro causal4"
    by_sensor = {s: [ln for ln in lines if ln.split(":")[0] == s] for s in rig.sensors}
    assert all(len(found) == 1 for found in by_sensor.values()), by_sensor
    for s, (line,) in by_sensor.items():
        assert "100.0 Hz" in line and (line.endswith("  ok") or "bias: searching for rest" in line), line
    searching = {s for s, (line,) in by_sensor.items() if "searching" in line}
    biases = {st.sensor_id: st.bias for st in view.status}
    assert searching == {s for s, b in biases.items() if "searching" in b} == {"upper_arm_left", "upper_arm_right"}
    assert len(lines) <= len(rig.sensors) + 4
    x, y = view._hud.GetPosition()
    w, h = _extent(view._hud, view.plotter.renderer)
    assert y > 0.6 * 768 and y + h <= 768 and x + w <= 1024
    assert view.rig_scene.labels.text("body:hip") == "hip"
    assert view.rig_scene.labels.text("body:upper_arm_left") == "upper_arm_left"


def test_the_trails_of_a_rig_share_one_frozen_budget(plotters):
    """The bundled 16-IMU recording streamed to 60 s with its whole trail kept: each trail may hold its share of the
    scene's frozen rings (ViewOptions.frozen_budget, 6000: 750 each for its 8 traced points) and is thinned to it, so
    the scene draws no more old trail than two trails would; one pointer's trail keeps 3000 of its own."""
    from imurig.viz.rig_scene import frozen_share
    from imurig.viz.view import ViewOptions

    budget = ViewOptions().frozen_budget
    rig = load_rig(ROOT / "replay_logs" / "full_body.toml")
    view, stream = replay_view(plotters((640, 480)), ROOT / "replay_logs" / "full_body_xsens.mcap", rig=rig)
    sweeps = view.rig_scene.all_sweeps()
    share = budget // len(sweeps)
    assert len(sweeps) == sum(len(b.points) for b in rig.bodies) == 8
    for k in range(1, 121):
        stream.replay.clock.seek(0.5 * k)
        view.step()
    assert all(s.n_frozen <= share for s in sweeps), [s.n_frozen for s in sweeps]
    assert sum(s.thinnings for s in sweeps) > 0                # the rule was what held them
    assert sum(s.n_frozen for s in sweeps) <= budget
    assert frozen_share(budget, 8) == share and all(s.frozen_budget == share for s in sweeps)
    one, _ = replay_view(plotters(), BUNDLED_LOG)
    assert [s.frozen_budget for s in one.rig_scene.all_sweeps()] == [budget // 2]


def test_the_path_ribbon_streams_as_the_batch_form():
    """``StreamingTransport`` in read-sized blocks gives the frames of ``parallel_transport_frames`` of the whole
    path, at every point but the last (one late), on the bundled log's real tip path."""
    from imurig.drivers.capture import decode_capture, open_capture
    from imurig.drivers.protocols import make_decoder
    from imurig.drivers.sample import samples_to_block
    from imurig.rig.estimate.integrate import integrate
    from imurig.viz.ribbon import StreamingTransport, parallel_transport_frames

    block = samples_to_block(decode_capture(open_capture(BUNDLED_LOG), make_decoder("xsens")))
    q, _ = integrate(block.t_s[15000:21000], block.gyro_rad_s[15000:21000], method="causal4")
    path = quat.rotate(q, [1.0, 0.0, 0.0])
    across = quat.rotate(q, [0.0, 1.0, 0.0])
    n0 = across[0]
    t, n, _ = parallel_transport_frames(path, normal0=n0)
    tr = StreamingTransport(normal0=n0)
    rng = np.random.default_rng(4)
    edges = np.unique(np.r_[0, 1, 2, 5, np.sort(rng.integers(6, len(path), 200)), len(path)])
    done, frames = [], []
    for a, b in zip(edges[:-1], edges[1:]):
        p, f = tr.push(path[a:b])
        done.append(p)
        frames.append(f)
    done, frames = np.vstack(done), np.vstack(frames)
    assert len(done) == len(path) - 1
    np.testing.assert_array_equal(done, path[:-1])
    np.testing.assert_allclose(frames[:, :, 0], t[:-1], atol=1e-12)
    np.testing.assert_allclose(frames[:, :, 1], n[:-1], atol=1e-9)
    # the normal really is transported: it turns with the path, not with the body (the frame ribbon's across,
    # seen across the path); the two start together
    seen = across[:-1] - np.sum(across[:-1] * frames[:, :, 0], axis=1, keepdims=True) * frames[:, :, 0]
    seen /= np.linalg.norm(seen, axis=1, keepdims=True)
    twist = np.degrees(np.arccos(np.clip(np.sum(seen * frames[:, :, 1], axis=1), -1, 1)))
    assert twist[0] < 1e-6 and twist.max() > 20.0


def test_a_closed_path_ribbon_closes_in_a_still(plotters):
    """An arm whose upper body turns once about z while the lower one turns three times about its joint's y axis:
    the tip goes once round a closed loop (a (1, 3) curve on a torus; a pointer's tip cannot show this, every
    closed curve on a sphere has no holonomy). In a still the parallel-transport ribbon gets the loop correction
    and joins itself, which the plain transport does not (35° apart), and it is drawn beside the frame-driven
    ribbon, farther from the lower body's joint by PATH_OFFSET of the tip's lever."""
    from imurig.rig.model import Body, Rig
    from imurig.rig.stream import PoseFrame
    from imurig.viz.ribbon import parallel_transport_frames
    from imurig.viz.rig_scene import PATH_OFFSET
    from imurig.viz.view import RibbonView, ViewOptions

    u = np.linspace(0.0, 2 * np.pi, 2401)[:-1]
    q_a = quat.from_axis_angle(np.array([0.0, 0.0, 1.0]), u)
    q_b = quat.multiply(q_a, quat.from_axis_angle(np.array([0.0, 1.0, 0.0]), 3 * u))
    rig = Rig((Body("upper", None, "a", np.zeros(3), quat.IDENTITY.copy(), {}),
               Body("lower", "upper", "b", np.array([0.3, 0.0, 0.0]), quat.IDENTITY.copy(),
                    {"tip": np.array([0.25, 0.0, 0.0])})), name="torus")
    q_body, poses = rig.pose({"a": q_a, "b": q_b})
    t = u / (2 * np.pi) * 10.0
    zero, nan = np.zeros(len(t)), np.full(len(t), np.nan)
    frame = PoseFrame(t, q_body, poses, rig.traced_paths(poses=poses), {"upper": zero, "lower": zero},
                      {"upper": nan, "lower": nan}, {"a": q_a, "b": q_b})
    tip = frame.points_m["tip"]
    view = RibbonView(plotters(), rig, ViewOptions(paths=("frame", "parallel"), still=True, frozen_budget=10 ** 6))
    view.draw(frame)
    view.image()
    assert view.rig_scene.closed_paths == {"tip"}
    sweep = view.rig_scene.path_sweeps["tip"]
    n = sweep.n_recent                                              # the full-resolution part, ring by ring
    v = sweep.recent_vertices().astype(float)
    centres, across = 0.5 * (v[0::2] + v[1::2]), v[1::2] - v[0::2]
    joint = poses["lower"][:, :3, 3]
    np.testing.assert_allclose(centres, (tip + PATH_OFFSET * (tip - joint))[-n:], atol=1e-5)
    _, n_fixed, _ = parallel_transport_frames(tip, normal0=poses["lower"][0][:3, 1], closed=True)
    _, n_open, _ = parallel_transport_frames(tip, normal0=poses["lower"][0][:3, 1], closed=True,
                                             correct_holonomy=False)
    np.testing.assert_allclose(across / np.linalg.norm(across, axis=1, keepdims=True), n_fixed[-n:], atol=1e-5)
    assert np.degrees(np.arccos(np.clip(n_fixed[0] @ n_fixed[-1], -1, 1))) < 0.5      # it joins itself
    assert np.degrees(np.arccos(np.clip(n_open[0] @ n_open[-1], -1, 1))) > 30.0      # it would not


def _one_actor_per_mesh(view):
    """The trails drawn the old way, one plain actor per mesh with the merged actors' look, and the merged actors
    hidden: a reference picture for them."""
    import vtk

    merged = view.rig_scene.actors
    plain = []
    sweeps = view.rig_scene.all_sweeps()
    for mesh, like in [(s.frozen, merged[0]) for s in sweeps] + [(s.recent, merged[1]) for s in sweeps]:
        mapper = vtk.vtkPolyDataMapper()
        mapper.SetInputData(mesh)
        m = like.GetMapper()
        mapper.SetLookupTable(m.GetLookupTable())
        mapper.SetScalarMode(m.GetScalarMode())
        mapper.SetColorMode(m.GetColorMode())
        mapper.SelectColorArray(m.GetArrayName())
        mapper.SetScalarVisibility(m.GetScalarVisibility())
        actor = vtk.vtkActor()
        actor.SetMapper(mapper)
        actor.SetProperty(like.GetProperty())
        actor.SetVisibility(False)
        view.plotter.renderer.AddActor(actor)
        plain.append(actor)
    return plain


def _picture(view, plain, merged: bool | None) -> np.ndarray:
    """The view with the merged trails (True), the plain ones (False) or no trail (None)."""
    for a in view.rig_scene.actors:
        a.SetVisibility(merged is True)
    for a in plain:
        a.SetVisibility(merged is False)
    view.plotter.ren_win.Render()         # (pyvista's render() does nothing in a plotter never shown)
    return view.plotter.screenshot(return_img=True).copy()


def test_all_trails_are_two_actors_that_draw_what_one_per_mesh_draws(plotters):
    """Every trail's frozen part is one actor and every recent part another (a composite mapper, a block per
    trail), not two actors per trail. They must show every change of their meshes: streaming (recent part),
    freezing (frozen part), a seek back (cleared and redrawn). Each time the picture equals the one drawn with a
    plain actor per mesh, and it moved since the last check. Fast rotation (BROAD 07), each pointer's ribbon and
    its parallel-transport path: two trails. The actors' bounds (what the renderer clips the view to) follow."""
    view, stream = replay_view(plotters((640, 480)), BUNDLED_LOG, lean=True, paths=("frame", "parallel"))
    trail_actors = [k for k in view.plotter.actors if k.startswith(("trails_", "rig_", "path_"))]
    assert sorted(trail_actors) == ["rig_frames", "trails_frozen", "trails_recent"]
    assert all(a.GetMapper().IsA("vtkCompositePolyDataMapper") for a in view.rig_scene.actors)
    sweeps = view.rig_scene.all_sweeps()
    plain = _one_actor_per_mesh(view)
    assert len(sweeps) == 2 and len(plain) == 4
    previous = None
    freezes = 0
    for target in (70.0, 100.0, 130.0, 80.0):
        stream.seek(target)
        view.step()
        view.plotter.ren_win.Render()
        # the renderer clips the view to the actors' bounds: they follow the trails (checked before any change of
        # visibility, which would make VTK compute them again anyway)
        for actor, part in zip(view.rig_scene.actors, ("frozen", "recent")):
            points = np.vstack([np.asarray(getattr(s, part).points) for s in sweeps])
            expected = np.ravel([points.min(axis=0), points.max(axis=0)], order="F")
            np.testing.assert_allclose(actor.GetBounds(), expected, atol=1e-6)
        merged, reference = _picture(view, plain, True), _picture(view, plain, False)
        hidden = _picture(view, plain, None)                  # no trail at all
        trail = np.any(merged != hidden, axis=2)
        assert trail.mean() > 0.005                           # the trails cover > 0.5 % of the window ...
        # ... and the two ways draw the same picture: the composite mapper's shader rounds ~2 % of the trail's
        # pixels one level (of 255) the other way; beyond that, a few edge pixels at most
        off = np.abs(merged.astype(int) - reference).max(axis=2)
        assert (off > 0).sum() <= 0.05 * trail.sum()
        assert (off > 2).sum() <= max(5, 0.001 * trail.sum()), f"at {target} s: {(off > 2).sum()} pixels"
        if previous is not None:
            assert not np.array_equal(merged, previous)
        previous = merged
        _picture(view, plain, True)                           # as the view draws
        freezes = max(freezes, max(s.freezes for s in sweeps))
    assert freezes > 0                                  # the frozen part was written (and shown) on the way


@pytest.mark.parametrize("kind", ["pointer", "rig"])
def test_lean_draws_the_world_axes_into_the_scene_instead_of_a_corner_marker(plotters, kind):
    """``--lean``: no corner marker (its own renderer); the world's x, y, z are lines of the scene's one line actor,
    each named where it ends, and the names sit in the picture on the side each axis points to. The full view keeps
    the corner marker and draws no world x or y line."""
    import vtk

    kwargs = dict(rig=load_rig(ARM_RIG), channels={"ttyUSB0": "ttyUSB0", "ttyUSB1": "ttyUSB1"}) if kind == "rig" \
        else {}
    log = ARM_PAIR if kind == "rig" else BUNDLED_LOG
    lean, _ = replay_view(plotters((800, 600)), log, lean=True, **kwargs)
    full, _ = replay_view(plotters((800, 600)), log, **kwargs)
    lean.image()
    assert lean._axes is None and full._axes is not None
    unnamed, _ = replay_view(plotters((480, 360)), log, lean=True, labels=False, **kwargs)
    assert unnamed._axes is not None                                # nothing to name the axes with: the marker stays
    assert lean.plotter.render_window.GetRenderers().GetNumberOfItems() < \
        full.plotter.render_window.GetRenderers().GetNumberOfItems()
    labels = lean.rig_scene.labels
    assert [labels.text(f"world:{a}") for a in "xyz"] == ["x", "y", "z"]
    assert not any(k.startswith("world:") for k in full.rig_scene.labels.actors)
    name = "reach_grid" if kind == "pointer" else "floor_grid"
    lines = lean.actor(name).mapper.dataset
    full_lines = full.actor(name).mapper.dataset
    assert lines.n_cells == full_lines.n_cells + 2                  # + the world x and y lines, one draw still
    # each name sits a little beyond its axis' end, on that axis
    pts = np.asarray(lines.points)
    origin = lean.rig_scene.centre - ([0.0, 0.0, lean.rig_scene.radius] if kind == "rig" else 0.0)
    renderer = lean.plotter.renderer
    to_display = vtk.vtkCoordinate()
    to_display.SetCoordinateSystemToWorld()

    def on_screen(p):
        to_display.SetValue(*map(float, p))
        return np.array(to_display.GetComputedDoubleDisplayValue(renderer))

    o = on_screen(origin)
    for k, axis in enumerate("xyz"):
        anchor = np.array(labels.anchors[f"world:{axis}"].GetValue())
        direction = anchor - origin
        assert np.linalg.norm(np.cross(direction, np.eye(3)[k])) < 1e-9 and direction[k] > 0
        ends = pts[np.linalg.norm(np.cross(pts - origin, np.eye(3)[k]), axis=1) < 1e-9]
        assert (ends - origin)[:, k].max() < direction[k]           # beyond the line's far end, not on it
        # on screen, from the origin's projection, towards where the axis points (the camera is the default one)
        step = on_screen(origin + 0.1 * np.eye(3)[k]) - o
        assert np.dot(on_screen(anchor) - o, step) > 0
