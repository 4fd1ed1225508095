"""The still backdrop (gradient, shell and grid of the sphere of reach, colour bar, title, the corner's axes) is
drawn once and copied into the frames after: the picture is the one drawn in full every frame, and a camera move
or a new window size draws it again."""
from __future__ import annotations

import numpy as np

from imurig.viz.offscreen import prefer_offscreen


def _view(size=(480, 360)):
    prefer_offscreen()
    from imurig.rig.model import default_rig
    from imurig.viz.scene import new_plotter
    from imurig.viz.view import RibbonView, ViewOptions

    plotter = new_plotter(True, size)
    return RibbonView(plotter, default_rig("imu"), ViewOptions(trail_s=6.0))


def _image(view, cache: bool) -> np.ndarray:
    view.backdrop.cache = cache
    return view.image().astype(int)


def test_the_kept_backdrop_gives_the_picture_drawn_in_full():
    view = _view()
    try:
        assert view.plotter.renderer.GetLayer() == 1 and view.backdrop.renderer.GetLayer() == 0
        held = view.backdrop.renderer.GetViewProps()
        for still in (view._bar, view._title, view.actor("reach_grid")):
            assert held.IsItemPresent(still) and not view.plotter.renderer.GetViewProps().IsItemPresent(still)
        _image(view, True)                     # (the title moves once its extent is known: after its first draw)
        first = _image(view, True)
        redraws = view.backdrop.redraws
        for _ in range(3):
            again = _image(view, True)
        assert view.backdrop.redraws == redraws                 # copied, not drawn, while nothing moved
        assert np.array_equal(again, first)
        full = _image(view, False)                               # every frame drawn in full
        assert np.array_equal(full, first)
        # the shell and the gradient are in it: the corner's colour is the gradient's, the sphere's middle darker
        h, w, _ = first.shape
        assert abs(first[2, 2] - first[h - 3, 2]).sum() > 10     # top and bottom of the gradient differ
        assert first[h // 2, w // 2].sum() < first[2, 2].sum()   # the shell inside the sphere
        # the corner's axes (drawn in the backdrop, over the gradient): coloured pixels where they are
        x0, y0, x1, y1 = view.plotter.renderer.axes_widget.GetViewport()
        corner = first[int(h * (1 - y1)):int(h * (1 - y0)), int(w * x0):int(w * x1)]
        assert (np.ptp(corner, axis=2) > 80).sum() > 20
    finally:
        view.plotter.close()


def test_a_camera_move_draws_the_backdrop_again():
    view = _view()
    try:
        before = _image(view, True)
        redraws = view.backdrop.redraws
        view.plotter.camera.azimuth += 25.0
        moved = _image(view, True)
        assert view.backdrop.redraws == redraws + 1
        assert np.array_equal(moved, _image(view, False))
        assert not np.array_equal(moved, before)
    finally:
        view.plotter.close()


def test_lean_has_no_backdrop():
    prefer_offscreen()
    from imurig.rig.model import default_rig
    from imurig.viz.scene import new_plotter
    from imurig.viz.view import RibbonView, ViewOptions

    plotter = new_plotter(True, (320, 240))
    try:
        assert RibbonView(plotter, default_rig("imu"), ViewOptions(lean=True)).backdrop is None
    finally:
        plotter.close()
