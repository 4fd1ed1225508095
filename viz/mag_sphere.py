"""The live view of a magnetometer calibration: the measured field directions on a unit sphere, the direction
cells seen and not yet seen, and the coverage score in the HUD, so the user knows where to turn and when to stop.

It takes plain arrays (the session computes the coverage: ``imurig.rig.calibration.coverage``): directions in the
sensor frame (sensor x, y, z drawn red, green, blue), cell centres with a seen flag, and the HUD lines.
"""
from __future__ import annotations

import numpy as np

from imurig.viz import scene

#: directions drawn at most (evenly spread over the history; the cells count every sample)
MAX_POINTS = 4000
SEEN_COLOUR = "#2ca02c"
MISSING_COLOUR = "#d62728"
POINT_COLOUR = "#1f5fd6"


class MagSphereView:
    """A plotter with the sphere, the direction cloud, the cells and a HUD; :meth:`update` redraws."""

    def __init__(self, plotter, cell_dirs: np.ndarray, title: str = "imurig calibrate --mag") -> None:
        import pyvista as pv

        self.plotter = plotter
        self.quit_requested = False
        pl = plotter
        pl.set_background(scene.BACKGROUND_BOTTOM, top=scene.BACKGROUND_TOP)
        pl.add_mesh(pv.Sphere(radius=1.0, theta_resolution=36, phi_resolution=18), color="#ffffff", opacity=0.2,
                    name="sphere")
        for axis, colour in zip(np.eye(3), scene.AXIS_COLOURS):
            pl.add_mesh(pv.Line(-1.2 * axis, 1.2 * axis), color=colour, line_width=2)
        for axis, name in zip(np.eye(3), "xyz"):
            pl.add_point_labels(np.array([1.3 * axis]), [f"+{name}"], font_size=14, text_color=scene.TEXT_COLOUR,
                                shape=None, show_points=False, always_visible=True)
        self._cells = pv.PolyData(1.04 * np.asarray(cell_dirs, dtype=np.float64))
        self._cells.point_data["seen"] = np.zeros(len(cell_dirs), dtype=np.uint8)
        pl.add_mesh(self._cells, scalars="seen", cmap=[MISSING_COLOUR, SEEN_COLOUR], clim=(0, 1),
                    point_size=14, render_points_as_spheres=True, show_scalar_bar=False, name="cells")
        self._hud = pl.add_text(title, position="upper_left", font_size=11, color=scene.TEXT_COLOUR, name="hud")
        pl.add_text("green: directions seen   red: still missing   q / Ctrl-C: stop and write", position="lower_left",
                    font_size=9, color=scene.TEXT_COLOUR, name="help")
        pl.camera_position = [(3.2, -3.0, 2.4), (0.0, 0.0, 0.0), (0.0, 0.0, 1.0)]
        if pl.iren is not None:
            pl.add_key_event("q", self.request_quit)

    def request_quit(self) -> None:
        self.quit_requested = True

    def update(self, directions: np.ndarray, seen: np.ndarray, hud: str) -> None:
        """Show ``directions`` (N, 3) unit vectors (at most :data:`MAX_POINTS` of them), ``seen`` (cells,) bool, and
        the HUD text (lines)."""
        import pyvista as pv

        d = np.asarray(directions, dtype=np.float64)
        if len(d) > MAX_POINTS:     # spread over the whole history (the newest is the last one kept)
            d = d[np.linspace(0, len(d) - 1, MAX_POINTS).round().astype(np.int64)]
        if len(d):         # a new mesh under the same name: the number of points changes
            self.plotter.add_mesh(pv.PolyData(d), color=POINT_COLOUR, point_size=4, name="points",
                                  render_points_as_spheres=True, reset_camera=False)
        self._cells.point_data["seen"] = np.asarray(seen, dtype=np.uint8)
        self._hud.SetText(2, hud)          # upper left of a corner annotation

    def step(self) -> int:
        return 0


def new_view(cell_dirs: np.ndarray, off_screen: bool, window_size: tuple[int, int] = (900, 700)) -> MagSphereView:
    """A :class:`MagSphereView` in a new window (or offscreen)."""
    return MagSphereView(scene.new_plotter(off_screen, window_size, title="imurig calibrate --mag"), cell_dirs)
