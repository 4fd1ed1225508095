"""The pyvista scene: a frame-driven ribbon along the traced path, the body axes, a colour bar."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from viz.offscreen import prefer_offscreen
from viz.ribbon import frame_ribbon_vertices, pointer_tip_path, strip_faces

RIBBON_CMAP = "viridis"


def ribbon_mesh(t_s: np.ndarray, q_ref_body: np.ndarray, width: float = 0.08):
    """A pyvista PolyData ribbon swept by the unit pointer's tip; point data ``time_s`` for colouring."""
    import pyvista as pv

    centres = pointer_tip_path(q_ref_body)
    vertices = frame_ribbon_vertices(centres, q_ref_body, width).astype(np.float32)
    mesh = pv.PolyData(vertices, faces=strip_faces(len(centres)))
    mesh.point_data["time_s"] = np.repeat(np.asarray(t_s, dtype=np.float32) - np.float32(t_s[0]), 2)
    return mesh


def render_orientations(t_s: np.ndarray, q_ref_body: np.ndarray, screenshot: str | Path | None = None,
                        window_size: tuple[int, int] = (1024, 768), title: str = "imurig") -> None:
    """Show (or, with ``screenshot``, render offscreen to a PNG) the ribbon of an orientation series."""
    prefer_offscreen()
    import pyvista as pv

    off_screen = screenshot is not None
    plotter = pv.Plotter(off_screen=off_screen, window_size=window_size, title=title)
    if off_screen:
        plotter.ren_win.SetMultiSamples(0)   # MSAA costs 3-4x in software rendering
    plotter.set_background("white")
    mesh = ribbon_mesh(t_s, q_ref_body)
    plotter.add_mesh(mesh, scalars="time_s", cmap=RIBBON_CMAP, ambient=0.45, diffuse=0.6, specular=0.1,
                     scalar_bar_args={"title": "time (s)", "color": "black", "vertical": True,
                                      "position_x": 0.88, "position_y": 0.2, "height": 0.6})
    plotter.add_mesh(pv.Sphere(radius=0.02), color="grey")
    end = q_ref_body[-1]
    from rig import quat
    for axis, colour in zip(np.eye(3), ("red", "green", "blue")):
        tip = quat.rotate(end, axis) * 0.6
        plotter.add_mesh(pv.Arrow(start=(0, 0, 0), direction=tip, scale=0.6), color=colour)
    plotter.add_axes(color="black")
    plotter.camera_position = [(2.6, -2.6, 2.0), (0, 0, 0), (0, 0, 1)]
    if off_screen:
        plotter.screenshot(str(screenshot))
        plotter.close()
    else:
        plotter.show()
