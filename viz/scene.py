"""The pyvista scene: the sphere of reach, the body frame, swept ribbons, the colour bar, HUD and help.

Only this module and :mod:`viz.view` import pyvista, lazily. Everything here takes numpy arrays.
"""
from __future__ import annotations

import os
import time

import numpy as np

from imurig.errors import InputError
from imurig.viz.colour import hex_rgb
from imurig.viz.offscreen import display_problem, prefer_offscreen
from imurig.viz.ribbon import frame_ribbon_vertices, pointer_tip_path, strip_faces

RIBBON_CMAP = "viridis"
BACKGROUND_TOP = "#f7f9fc"
BACKGROUND_BOTTOM = "#dfe6ee"
AXIS_COLOURS = ("#d62728", "#2ca02c", "#1f5fd6")   # body x, y, z
TEXT_COLOUR = "#1b2733"
FIXED_CAMERA = [(3.1, -3.3, 2.3), (0.0, 0.0, 0.05), (0.0, 0.0, 1.0)]
GRID_COLOUR = "#b9c4d2"          # the sphere of reach's and the floor's lines
AXIS_LINE_COLOUR = "#6e7e96"     # the equator and the world's vertical: a little darker
#: where the world axes drawn through a sphere of reach end (shares of its radius): x, y, z
WORLD_AXIS_ENDS = 1.15 * np.eye(3)
#: a body frame's facets, by how many bodies share the window: (bodies up to, arrow facets around, tip ball around,
#: pole to pole). A software renderer shades every vertex of them every frame: 16 pointers at the first row's
#: 493 vertices each cost ~5 ms of a ~20 ms frame at 1024×768, and with that many bodies each is ~45 px across
#: (the last row: 228 vertices a body). The first row's arrows are pyvista's default; its tip ball is ~8 px across
#: at 800×600 (pyvista's default 30×30 made it 1680 of the body frame's 2022 triangles).
FRAME_DETAIL = ((2, 20, 16, 10), (6, 12, 12, 8), (None, 10, 10, 6))


def frame_detail(n_bodies: int) -> tuple[int, tuple[int, int]]:
    """The arrows' facets and the tip ball's (around, pole to pole) for a window of ``n_bodies`` body frames
    (:data:`FRAME_DETAIL`)."""
    for most, arrow, around, poles in FRAME_DETAIL:
        if most is None or n_bodies <= most:
            return arrow, (around, poles)
    raise AssertionError("FRAME_DETAIL ends with a row for any count")


def ribbon_mesh(t_s: np.ndarray, q_ref_body: np.ndarray, width: float = 0.08):
    """A pyvista PolyData ribbon swept by the unit pointer's tip; point data ``time_s`` for colouring."""
    import pyvista as pv

    centres = pointer_tip_path(q_ref_body)
    vertices = frame_ribbon_vertices(centres, q_ref_body, width).astype(np.float32)
    mesh = pv.PolyData(vertices, faces=strip_faces(len(centres)))
    mesh.point_data["time_s"] = np.repeat(np.asarray(t_s, dtype=np.float32) - np.float32(t_s[0]), 2)
    return mesh


#: multisample anti-aliasing of a window unless told otherwise: off. On a software renderer (Mesa llvmpipe, what a
#: machine without a GPU draws with) 8 samples made the live window's frames 3-10x slower and its latency p99 ~10x;
#: on a GPU a user can ask for it (``--msaa 4``).
DEFAULT_MSAA = 0
#: a window refused by the X server is asked for this many times, this long apart (s)
WINDOW_TRIES = 4
WINDOW_RETRY_S = 0.25


def new_plotter(off_screen: bool, window_size: tuple[int, int] = (1024, 768), title: str = "imurig",
                multi_samples: int = DEFAULT_MSAA):
    """A plotter set up for the view (EGL offscreen when there is no display; ``multi_samples`` MSAA samples in a
    window, always 0 offscreen). A window where there is no display raises :class:`imurig.errors.InputError`
    (``param="off_screen"``) instead of VTK's own failure."""
    prefer_offscreen()
    if not off_screen:
        problem = display_problem()
        if problem:
            raise InputError(f"no display to open a window on ({problem}); render off screen", param="off_screen")
    import pyvista as pv

    # One headlight: software rendering pays per light per fragment (pyvista's default light kit has five, and
    # made the sphere of reach alone cost 33 ms a frame at 800×600 on llvmpipe; one light: 8 ms).
    for attempt in range(1 if off_screen else WINDOW_TRIES):
        plotter = pv.Plotter(off_screen=off_screen, window_size=list(window_size), title=title, lighting="none")
        if off_screen or "EGL" not in plotter.ren_win.GetClassName():
            break
        # The X server answered display_problem() and then refused VTK's connection (seen now and then on a busy
        # machine under Xvfb): VTK fell back to an EGL window, which has no events. Ask again shortly.
        plotter.close()
        if attempt + 1 < WINDOW_TRIES:
            time.sleep(WINDOW_RETRY_S)
    else:
        raise InputError(f"the X server at DISPLAY={os.environ.get('DISPLAY', '')} refused the window {WINDOW_TRIES} "
                         "times (VTK fell back to an offscreen EGL window); try again, or render off screen",
                         param="off_screen")
    plotter.add_light(pv.Light(light_type="headlight", intensity=1.0))
    plotter.ren_win.SetMultiSamples(0 if off_screen else int(multi_samples))   # MSAA costs 3-4x in software
    if not off_screen:
        # VTK's default end of frame (BlitToHardware) also draws its depth buffer into the window's with a
        # full-window shader quad, for GL drawn after VTK's; nothing draws after it here. The colour blit alone
        # saves ~6 ms of CPU a frame on llvmpipe at 800×600 (of ~23), and the window shows the same pixels.
        plotter.ren_win.SetFrameBlitModeToBlitToCurrent()
    return plotter


def round_step(value: float) -> float:
    """The largest of 1, 2, 5 × 10^k that is ≤ ``value`` (> 0)."""
    exponent = np.floor(np.log10(value))
    for mantissa in (5.0, 2.0, 1.0):
        if mantissa * 10.0 ** exponent <= value * (1 + 1e-12):
            return float(mantissa * 10.0 ** exponent)
    return float(10.0 ** exponent)


def format_length(metres: float) -> str:
    """A length for a label: ``0.2 m``, ``5 cm``, ``2 mm``."""
    if metres >= 1.0:
        return f"{metres:g} m"
    if metres >= 0.01:
        return f"{metres * 100:g} cm" if metres < 0.1 else f"{metres:g} m"
    return f"{metres * 1000:g} mm"


def add_floor(plotter, centre, radius: float, cells: int = 8, world_axes: bool = False) -> tuple[float, float]:
    """A square grid on the plane under a rig's reach (z = centre z - radius), ±``radius`` around the centre, in
    round cells (1, 2, 5 × 10^k m, about a quarter of the radius); returns (cell size, half the grid's width) in m,
    the grid reaching a whole cell past the radius. ``world_axes``: the world x and y axes too, darker, from the
    root's foot to the grid's edge (``RigScene`` names them)."""
    c = np.asarray(centre, dtype=np.float64)
    cell = round_step(2.0 * radius / cells)
    half = np.ceil(radius / cell) * cell
    ticks = np.arange(-half, half + 0.5 * cell, cell)
    z = c[2] - radius
    lines = []
    for u in ticks:
        lines.append([[c[0] + u, c[1] - half, z], [c[0] + u, c[1] + half, z]])
        lines.append([[c[0] - half, c[1] + u, z], [c[0] + half, c[1] + u, z]])
    # and the root's vertical: where the rig hangs from, down to the floor; one actor (one draw) for both
    lines.append([c + (0, 0, -radius), c + (0, 0, 0.25 * radius)])
    colours = [GRID_COLOUR] * (len(lines) - 1) + [AXIS_LINE_COLOUR]
    if world_axes:
        foot = c + (0, 0, -radius)
        lines += [[foot, foot + (half, 0, 0)], [foot, foot + (0, half, 0)]]
        colours += [AXIS_LINE_COLOUR] * 2
    _add_lines(plotter, polylines(np.array(lines, dtype=np.float64), colours), "floor_grid")
    return cell, half


def add_reaches(plotter, radii, centres, shell: bool = True, world_axes: bool = False) -> None:
    """Spheres of reach, radius ``radii[i]`` (m) around ``centres[i]`` (m): latitude/longitude lines every 30°, the
    equator and the world z axis a little darker, and (``shell``) the inside faintly shaded (front faces culled, so
    it never hides the ribbon; it fills most of the window, ~8 ms a frame in software rendering at 800×600).
    ``world_axes``: the world x and y axes too, as darker lines through each centre in the equator's plane (ends at
    :data:`WORLD_AXIS_ENDS` of the radius).

    All the lines of all the spheres are one actor (``reach_grid``, colours per line) and the shells another: each
    actor costs a software renderer a draw however little it covers (eight pointers' spheres were 24 actors), and
    each line segment costs it too, so a circle is drawn in :func:`circle_chords` chords."""
    import pyvista as pv

    chords = circle_chords(len(radii))
    phi = np.linspace(0, 2 * np.pi, chords + 1)
    theta = np.linspace(-np.pi / 2, np.pi / 2, chords // 2 + 1)
    unit_lines = []
    for lat_deg in (-60, -30, 30, 60):
        lat = np.radians(lat_deg)
        unit_lines.append(np.stack([np.cos(lat) * np.cos(phi), np.cos(lat) * np.sin(phi),
                                    np.full_like(phi, np.sin(lat))], axis=1))
    for lon_deg in range(0, 180, 30):
        lon = np.radians(lon_deg)
        half = np.stack([np.cos(theta) * np.cos(lon), np.cos(theta) * np.sin(lon), np.sin(theta)], axis=1)
        unit_lines.append(np.vstack([half, -half[::-1] * [1, 1, -1]]))
    equator = np.stack([np.cos(phi), np.sin(phi), np.zeros_like(phi)], axis=1)
    ends = WORLD_AXIS_ENDS if world_axes else WORLD_AXIS_ENDS[2:]          # x, y, z or only z (unit radius)
    axes = [np.array([-end, end]) for end in ends]
    lines, colours, shells = [], [], []
    for radius, centre in zip(radii, centres):
        c = np.asarray(centre, dtype=np.float64)
        lines += [c + radius * line for line in unit_lines] + [c + radius * equator] + [c + radius * a for a in axes]
        colours += [GRID_COLOUR] * len(unit_lines) + [AXIS_LINE_COLOUR] * (1 + len(axes))
        if shell:
            shells.append(pv.Sphere(radius=radius * 1.002, center=c, theta_resolution=72, phi_resolution=36))
    if shells:
        plotter.add_mesh(pv.merge(shells) if len(shells) > 1 else shells[0], color="#e3e9f1", culling="front",
                         ambient=0.55, diffuse=0.45, specular=0.0, smooth_shading=True, name="reach_shell",
                         pickable=False)
    _add_lines(plotter, polylines(lines, colours), "reach_grid")


def _add_lines(plotter, mesh, name: str) -> None:
    """Lines coloured by their cell data ``rgb``, unlit, one pixel wide."""
    plotter.add_mesh(mesh, scalars="rgb", rgb=True, line_width=1, name=name, pickable=False, lighting=False,
                     show_scalar_bar=False)


def circle_chords(n_spheres: int) -> int:
    """Segments of a full circle of a sphere of reach when ``n_spheres`` sit side by side in the window: 6° chords
    for one or two (off the true circle by r·(1 - cos 3°), 0.3 px on a sphere 440 px across), fewer for more, each
    drawn smaller (15° for five or more, 0.5 px off on a sphere ~120 px across)."""
    return 60 if n_spheres <= 2 else 36 if n_spheres <= 4 else 24


def polylines(lines, colours=None) -> "pyvista.PolyData":
    """One PolyData of several polylines (each an (n_i, 3) array of points, m); ``colours`` (one hex colour per
    line) go to cell data ``rgb`` (uint8)."""
    import pyvista as pv

    points = np.concatenate(lines)
    sizes = np.array([len(line) for line in lines])
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    cells = np.concatenate([np.concatenate([[n], np.arange(s, s + n)]) for n, s in zip(sizes, starts)])
    mesh = pv.PolyData(points, lines=cells)
    if colours is not None:
        mesh.cell_data["rgb"] = np.array([np.round(255 * hex_rgb(c)) for c in colours], dtype=np.uint8)
    return mesh


def body_frame_meshes(length: float = 1.0, facets: int = 20):
    """Arrows along body x (the pointer, full length), y and z (shorter), at identity, ``facets`` around; move them
    with ``actor.user_matrix``. Returns (mesh, colour) pairs."""
    import pyvista as pv

    out = []
    for axis, colour, scale in zip(np.eye(3), AXIS_COLOURS, (length, 0.45 * length, 0.45 * length)):
        arrow = pv.Arrow(start=(0, 0, 0), direction=axis, scale=scale, tip_length=0.12 / (scale / length),
                         tip_radius=0.035 / (scale / length), shaft_radius=0.012 / (scale / length),
                         tip_resolution=facets, shaft_resolution=facets)
        out.append((arrow, colour))
    return out


def body_frame_mesh(length: float = 1.0, tip: np.ndarray | None = None, tip_radius: float = 0.035,
                    tip_colour: str = "#111111", n_bodies: int = 1):
    """The arrows of :func:`body_frame_meshes` (and a ball at ``tip``, body coordinates, when given) as one mesh
    with their colours in point data ``rgb``: one actor per body instead of three or four (each actor costs its
    draw call: with a rig of 16 bodies that was 48 of the frame's ~60). ``n_bodies``: how many frames the window
    draws (fewer facets for more: :func:`frame_detail`)."""
    import pyvista as pv

    facets, (around, poles) = frame_detail(n_bodies)
    parts = list(body_frame_meshes(length, facets))
    if tip is not None:
        parts.append((pv.Sphere(radius=tip_radius, center=tuple(np.asarray(tip, dtype=float)), theta_resolution=around,
                                phi_resolution=poles), tip_colour))
    meshes = []
    for mesh, colour in parts:
        mesh = mesh.triangulate()
        mesh.point_data.clear()
        mesh.point_data["rgb"] = np.tile(np.round(255 * hex_rgb(colour)).astype(np.uint8),
                                         (mesh.n_points, 1))
        meshes.append(mesh)
    merged = meshes[0].merge(meshes[1:], merge_points=False)
    return merged.compute_normals(split_vertices=True, feature_angle=40.0)


def pose_matrix(rotation: np.ndarray, origin: np.ndarray | None = None) -> np.ndarray:
    """4×4 homogeneous transform from a 3×3 rotation (columns: body axes in world) and an origin."""
    m = np.eye(4)
    m[:3, :3] = rotation
    if origin is not None:
        m[:3, 3] = origin
    return m


def path_ribbon_mesh(points: np.ndarray, width: float, values: np.ndarray | None = None, closed: bool = False,
                     normal0: np.ndarray | None = None):
    """A ribbon along a position-only path (e.g. a marker trajectory, m) on its parallel-transport frame.

    The cross-section does not spin: vertex pair ``p_i ± (w/2)·n_i`` with ``n_i`` the rotation-minimising normal
    (:func:`viz.ribbon.parallel_transport_frames`; a ``closed`` loop has its holonomy spread along it, so the
    ribbon joins itself). ``values`` (N,) go to point data ``value`` for colouring. Normals are the binormals.
    """
    import pyvista as pv

    from imurig.viz.ribbon import parallel_transport_frames, sweep_faces

    p = np.asarray(points, dtype=np.float64)
    _, n, b = parallel_transport_frames(p, normal0=normal0, closed=closed)
    verts = np.empty((2 * len(p), 3))
    verts[0::2] = p - 0.5 * width * n
    verts[1::2] = p + 0.5 * width * n
    faces = sweep_faces(len(p), 2, closed=False)
    if closed and len(p) > 2:
        last = 2 * (len(p) - 1)
        faces = np.concatenate([faces, [4, last, last + 1, 1, 0]])
    mesh = pv.PolyData(verts.astype(np.float32), faces=faces)
    mesh.point_data["Normals"] = np.repeat(b, 2, axis=0).astype(np.float32)
    mesh.point_data.active_normals_name = "Normals"
    if values is not None:
        mesh.point_data["value"] = np.repeat(np.asarray(values, dtype=np.float32), 2)
    return mesh
