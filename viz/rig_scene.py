"""A rig in the view: every point of interest sweeps its own ribbon (or tube), every body shows its frame, bones
join the joints, labels name the points and the bodies. It draws pose frames (``imurig.rig.stream.PoseFrame``);
it poses nothing itself.

Three layouts, by what the rig is:

- the one-sensor *pointer* (``imurig.rig.model.default_rig``: one body, one point on its x axis) is the classic
  view: body axes as long as the pointer, a ball at its tip, inside its sphere of reach;
- *pointers* (``pointers_rig``: several root bodies, each a pointer): the same, one sphere per sensor; pointers
  that share a pivot are drawn side by side (a display offset, across the fixed camera's view: the poses are not
  changed, only where they are drawn);
- any other rig: no sphere (it means nothing for a rig), a floor grid under the rig's reach with its cell size
  written at a corner, bones, and body frames a third of the rig's reach long.

With ``paths`` containing ``parallel``, each traced point also sweeps its position path as a parallel-transport
ribbon (``viz.ribbon.StreamingTransport``; a still's closed path gets the closed-loop correction), drawn beside the
frame-driven one, a little farther from its body's joint: it starts across the same way, and the angle between the
two is the body's twist that the path alone does not explain.
"""
from __future__ import annotations

import numpy as np

from imurig.viz import scene
from imurig.viz.colour import hex_rgb, point_colour
from imurig.viz.ribbon import (StreamingTransport, frames_to_matrices, is_closed_path, parallel_transport_frames,
                               ribbon_profile, tube_profile)
from imurig.viz.trail import DEFAULT_MAX_STEP, StreamingSweep

#: how much farther from its body's joint the parallel-transport ribbon is drawn than the point itself
PATH_OFFSET = 0.08
PATH_COLOUR = "#9aa7b8"


def rig_reach(rig) -> tuple[np.ndarray, float]:
    """Centre (the first root's joint, m) and radius (the farthest point of interest or joint along its chain)."""
    reach = _tree_reach(rig)
    root = rig.bodies[0]
    return np.asarray(root.lever_arm_m, dtype=np.float64), max(reach[root.name], 1e-3)


def _tree_reach(rig) -> dict[str, float]:
    """For each root body: how far (m) its tree reaches from its joint; the other bodies' entries are the distance
    of their joint from their root's."""
    base: dict[str, float] = {}
    root_of: dict[str, str] = {}
    out: dict[str, float] = {}
    for b in rig.bodies:
        if b.parent is None:
            base[b.name], root_of[b.name] = 0.0, b.name
        else:
            base[b.name] = base[b.parent] + float(np.linalg.norm(b.lever_arm_m))
            root_of[b.name] = root_of[b.parent]
        far = max([base[b.name], *(base[b.name] + float(np.linalg.norm(p)) for p in b.points.values())])
        r = root_of[b.name]
        out[r] = max(out.get(r, 0.0), far)
    return out


def is_pointer(rig) -> bool:
    """One body with one point, on its x axis, pivoting at the origin: the pointer view."""
    return len(rig.bodies) == 1 and _pointer_body(rig.bodies[0]) and bool(np.allclose(rig.bodies[0].lever_arm_m, 0))


def is_pointers(rig) -> bool:
    """Every body a root with one point on its x axis (pointers_rig): one sphere of reach each."""
    return all(b.parent is None and _pointer_body(b) for b in rig.bodies)


def _pointer_body(b) -> bool:
    if len(b.points) != 1:
        return False
    p = next(iter(b.points.values()))
    return bool(p[0] > 0 and np.allclose(p[1:], 0.0))


#: pointers drawn side by side stand this many reaches apart
POINTER_SPACING = 2.6


def display_offsets(rig) -> dict[str, np.ndarray]:
    """Where each body is drawn relative to where it is posed (m): pointers that share a pivot side by side along
    the fixed camera's horizontal, :data:`POINTER_SPACING` reaches apart; nothing moved otherwise."""
    zero = {b.name: np.zeros(3) for b in rig.bodies}
    if not is_pointers(rig) or len(rig.bodies) < 2:
        return zero
    pivots = np.array([b.lever_arm_m for b in rig.bodies], dtype=np.float64)
    if np.ptp(pivots, axis=0).max() > 1e-9:
        return zero
    eye = np.asarray(scene.FIXED_CAMERA[0], dtype=np.float64)
    right = np.cross([0.0, 0.0, 1.0], eye)          # the screen's right, looking from eye at the centre
    right /= np.linalg.norm(right)
    reach = max(_tree_reach(rig).values())
    n = len(rig.bodies)
    return {b.name: (i - 0.5 * (n - 1)) * POINTER_SPACING * reach * right for i, b in enumerate(rig.bodies)}


def scene_extent(rig, offsets: dict[str, np.ndarray] | None = None) -> tuple[np.ndarray, float, float]:
    """``(centre, radius, reach)``: the sphere (m) that holds everything the rig can reach, drawn with ``offsets``
    (the camera frames it), and the reach of one of its trees (ribbon widths and axes are shares of it)."""
    trees = _tree_reach(rig)
    roots = [b for b in rig.bodies if b.parent is None]
    offsets = offsets or {}
    joints = np.array([np.asarray(b.lever_arm_m, dtype=np.float64) + offsets.get(b.name, 0.0) for b in roots])
    centre = 0.5 * (joints.min(axis=0) + joints.max(axis=0))
    radius = max(float(np.linalg.norm(j - centre)) + trees[b.name] for j, b in zip(joints, roots))
    return centre, max(radius, 1e-3), max(max(trees.values()), 1e-3)


#: a trail's share of the scene's frozen budget is at most that of one of this many trails (one trail: half of it)
BUDGET_SHARES = 2


def frozen_share(frozen_budget: int, n_trails: int) -> int:
    """Each trail's share of a scene's ``frozen_budget`` (decimated rings) among ``n_trails``. Why shared: a software
    renderer pays for every vertex every frame, so eight pointers drew 8× one pointer's old trail; at 8 pointers ×
    1 kHz with a 6 s window, a share of 750 rings instead of 3000 each (540 drawn instead of ~1200) took 2–7 ms off
    a 27–35 ms frame, with no difference to see at that size."""
    return max(1, int(frozen_budget) // max(BUDGET_SHARES, int(n_trails)))


#: past DRAW_SPACING_FROM trails, each trail's recent mesh draws a ring every n_trails × DRAW_SPACING_S_PER_TRAIL s
#: at most (StreamingSweep.draw_spacing_s): 16 trails at 1 kHz every fourth ring, 8 every second, 100 Hz all
DRAW_SPACING_FROM = 4
DRAW_SPACING_S_PER_TRAIL = 0.00025


def draw_spacing_s(n_trails: int, still: bool = False) -> float:
    """The shortest time between two drawn rings of a recent mesh in a scene of ``n_trails`` (0: every ring; a
    still draws every ring). Why: the software renderer shades every vertex every frame, and 16 trails of up to
    1024 rings a ring a millisecond were ~5 ms of a ~20 ms render at 1024×768, each trail in a sphere ~45 px across
    where four rings of a millisecond fall within a pixel. The buffer and the frozen part keep every sample."""
    return 0.0 if still or n_trails <= DRAW_SPACING_FROM else DRAW_SPACING_S_PER_TRAIL * n_trails


class RigScene:
    """Ribbons of a rig's traced points and the frames of its bodies, in a plotter.

    ``style`` are the ``add_mesh`` keywords of the trails; each trail is painted by ``paint[point]`` (a
    ``viz.colour.Painter``, set by the view), the parallel-transport ones by ``path_paint``. ``frozen_budget``: the
    decimated rings all trails draw together before their older parts are thinned, in equal shares, none larger
    than that of :data:`BUDGET_SHARES` trails (:func:`frozen_share`). ``width`` (ribbon) and
    ``tube_radius`` (with ``tube``) are shares of the rig's reach (the pointer's length). ``labels``: name each
    point and body in the scene. ``paths``: ``frame`` (the frame-driven ribbons) and/or ``parallel``. ``still``: the
    first block drawn is a whole path (a screenshot), so a closed one gets the closed-loop correction.
    """

    def __init__(self, plotter, rig, style: dict, recent_capacity: int, frozen_budget: int, *,
                 width: float = 0.06, tube: bool = False, tube_radius: float = 0.03, lean: bool = False,
                 paint: dict | None = None, path_paint=None, labels: bool = True,
                 paths: tuple[str, ...] = ("frame",), still: bool = False):
        import pyvista as pv

        self.rig = rig
        self.plotter = plotter
        self.pointer = is_pointer(rig)
        self.pointers = is_pointers(rig)
        self.offsets = display_offsets(rig)
        self.centre, self.radius, self.reach = scene_extent(rig, self.offsets)
        self.still = still
        self.closed_paths: set[str] = set()      # points whose (still) path closed: the loop correction was applied
        self.sweeps: dict[str, StreamingSweep] = {}
        self.path_sweeps: dict[str, StreamingSweep] = {}
        self.transports: dict[str, StreamingTransport] = {}
        self.actors = []                         # the trails' actors: frozen parts, recent parts
        self._trails: _Trails | None = None
        self.point_body: dict[str, tuple[str, np.ndarray]] = {}
        self.point_colours: dict[str, np.ndarray] = {}
        paint = paint or {}
        r = self.reach
        n_trails = sum(len(b.points) for b in rig.bodies) * sum(kind in paths for kind in ("frame", "parallel"))
        frozen_budget = frozen_share(frozen_budget, n_trails)
        self.draw_spacing_s = draw_spacing_s(n_trails, still)
        k = 0
        for b in rig.bodies:
            for name, p in b.points.items():
                self.point_body[name] = (b.name, np.asarray(p, dtype=np.float64))
                self.point_colours[name] = point_colour(k)
                k += 1
                if "frame" in paths:
                    self.sweeps[name] = self._sweep(tube, width, tube_radius, recent_capacity, frozen_budget)
                    if name in paint:
                        self.sweeps[name].paint = paint[name]
                    self._add_sweep(f"rig_{name}", self.sweeps[name], style, lean)
                if "parallel" in paths:
                    sweep = self._sweep(False, 0.4 * width, tube_radius, recent_capacity, frozen_budget)
                    if path_paint is not None:
                        sweep.paint = path_paint
                    self.path_sweeps[name] = sweep
                    self._add_sweep(f"path_{name}", sweep, style, lean)
        axis_length = r if self.pointers else 0.35 * r
        # a pointer's tip ball is part of its body's frame
        self.frames = _BodyFrames({b.name: scene.body_frame_mesh(
            axis_length, tip=next(iter(b.points.values())) if self.pointers and b.points else None,
            tip_radius=0.035 * r, n_bodies=len(rig.bodies)) for b in rig.bodies})
        self.frames.actor = plotter.add_mesh(self.frames.mesh, scalars="rgb", rgb=True, ambient=0.3, specular=0.4,
                                             name="rig_frames", show_scalar_bar=False)
        self.frames.actor.mapper.SetInputData(self.frames.mesh)
        self.frames.move({b.name: scene.pose_matrix(np.eye(3), b.lever_arm_m + self.offsets[b.name])
                          for b in rig.bodies})
        # Bones: parent joint -> joint for every body, and body joint -> each of its points of interest.
        self._segments = [] if self.pointers else [(b.parent, b.name, None) for b in rig.bodies]
        if not self.pointers:
            self._segments += [(b.name, b.name, p) for b in rig.bodies for p in b.points.values()]
        n_seg = max(1, len(self._segments))
        self.bones = pv.PolyData(np.zeros((2 * n_seg, 3), dtype=np.float32),
                                 lines=np.concatenate([[2, 2 * i, 2 * i + 1] for i in range(n_seg)]))
        if self._segments:
            plotter.add_mesh(self.bones, color="#3a4656", line_width=4, name="rig_bones", lighting=False)
        self.labels = _Labels(plotter, self._label_texts()) if labels else None
        # where a body's name goes, in its frame: halfway to its first point, or to its first child's joint
        self._bone_middle = {}
        for b in rig.bodies:
            ends = [np.asarray(c.lever_arm_m, dtype=np.float64) for c in rig.bodies if c.parent == b.name]
            ends += [np.asarray(p, dtype=np.float64) for p in b.points.values()]
            self._bone_middle[b.name] = 0.5 * ends[0] if ends else np.zeros(3)
        self.newest: dict[str, np.ndarray] = {}       # body -> newest T_world_body

    # ------------------------------------------------------------------ set-up
    def _sweep(self, tube, width, tube_radius, recent_capacity, frozen_budget) -> StreamingSweep:
        r = self.reach
        if tube:
            profile = tube_profile(tube_radius * r, sides=10)
            return StreamingSweep(profile, closed=True, normals_profile=profile / (tube_radius * r),
                                  recent_capacity=recent_capacity, frozen_budget=frozen_budget,
                                  draw_spacing_s=self.draw_spacing_s)
        return StreamingSweep(ribbon_profile(width * r), recent_capacity=recent_capacity, frozen_budget=frozen_budget,
                              max_step=DEFAULT_MAX_STEP * r, draw_spacing_s=self.draw_spacing_s)

    def _add_sweep(self, name: str, sweep: StreamingSweep, style: dict, lean: bool) -> None:
        if self._trails is None:
            self._trails = _Trails(self.plotter, sweep, style, lean)
            self.actors.extend(self._trails.actors)
        else:
            self._trails.add(sweep)

    def _label_texts(self) -> dict[str, str]:
        """key -> text: ``point:NAME`` at each traced point, ``body:NAME`` at each body's joint (with its sensor in
        brackets when the two names differ). A pointer's tip is named by its sensor (its body and point names are
        made up), a rig's by the point's name."""
        out = {}
        if self.pointers:
            for name, (body, _) in self.point_body.items():
                out[f"point:{name}"] = self.rig.body(body).sensor or body
            return out
        for name in self.point_body:
            out[f"point:{name}"] = name
        for b in self.rig.bodies:
            out[f"body:{b.name}"] = b.name + (f" ({b.sensor})" if b.sensor and b.sensor != b.name else "")
        return out

    def add_surroundings(self, shell: bool, world_axes: bool = False) -> bool:
        """Spheres of reach for pointers (one per pivot; ``shell``: shaded inside), else a floor grid under the rig
        with its cell size written at a corner. ``world_axes`` (needs labels): the world's x, y and z axes drawn
        into the scene and named ``x``, ``y``, ``z`` at their ends (through the first sphere's centre, or from the
        root's foot on the floor), in place of a corner marker (a renderer of its own, ~1 ms a frame in software
        rendering). Returns whether the world axes were drawn."""
        world_axes = world_axes and self.labels is not None
        if self.pointers:
            bodies = self.rig.bodies
            radii = [float(np.linalg.norm(next(iter(b.points.values())))) for b in bodies]
            centres = [np.asarray(b.lever_arm_m, dtype=np.float64) + self.offsets[b.name] for b in bodies]
            scene.add_reaches(self.plotter, radii, centres, shell=shell, world_axes=world_axes)
            origin = centres[0]
            ends = origin + radii[0] * scene.WORLD_AXIS_ENDS
        else:
            cell, half = scene.add_floor(self.plotter, self.centre, self.radius, world_axes=world_axes)
            if self.labels is not None:
                corner = self.centre + np.array([self.radius, -self.radius, -self.radius])
                self.labels.add("floor", f"grid {scene.format_length(cell)}", corner, size_scale=0.85)
            origin = self.centre - (0.0, 0.0, self.radius)               # the root's foot
            ends = origin + np.diag([half, half, 1.25 * self.radius])    # z: the top of the root's vertical
        if world_axes:
            for axis, end in zip("xyz", ends):                           # a name just beyond each end
                self.labels.add(f"world:{axis}", axis, origin + 1.07 * (end - origin), size_scale=1.15)
        return world_axes

    # ------------------------------------------------------------------ update
    @property
    def n_samples(self) -> int:
        """Samples appended to the first point's trail."""
        first = next(iter(self.sweeps.values()), None) or next(iter(self.path_sweeps.values()), None)
        return first.n_samples if first is not None else 0

    def all_sweeps(self) -> list[StreamingSweep]:
        return [*self.sweeps.values(), *self.path_sweeps.values()]

    def draw(self, poses: dict[str, np.ndarray], points_m: dict[str, np.ndarray],
             values: dict[str, np.ndarray], times: np.ndarray | None = None) -> None:
        """Append K new poses: ``poses`` body -> ``T_world_body`` (K, 4, 4), ``points_m`` point -> (K, 3) m,
        ``values`` body -> colour scalars (K,) and ``times`` (K,) s; move the body frames, bones and labels to the
        newest pose."""
        if any(o.any() for o in self.offsets.values()):
            poses, points_m = self._displaced(poses, points_m)
        for name, (body, _) in self.point_body.items():
            t = poses[body]
            if name in self.sweeps:
                self.sweeps[name].append(points_m[name], t[:, :3, :3], values[body], times)
            if name in self.path_sweeps:
                self._draw_path(name, points_m[name], t, values[body], times)
        for b in self.rig.bodies:
            self.newest[b.name] = poses[b.name][-1]
        self.frames.move(self.newest)
        if self.labels is not None:
            self._move_labels(poses, points_m)
        if not self._segments:
            return
        bones = np.zeros((2 * len(self._segments), 3))
        for i, (start, end, point) in enumerate(self._segments):
            m = poses[end][-1]
            bones[2 * i] = poses[start][-1][:3, 3] if start is not None else m[:3, 3]
            bones[2 * i + 1] = m[:3, 3] if point is None else m[:3, :3] @ point + m[:3, 3]
        self.bones.points = bones.astype(np.float32)

    def _displaced(self, poses, points_m):
        """Poses and points where they are drawn (:func:`display_offsets`)."""
        moved = {}
        for b, m in poses.items():
            m = m.copy()
            m[:, :3, 3] += self.offsets[b]
            moved[b] = m
        return moved, {n: p + self.offsets[self.point_body[n][0]] for n, p in points_m.items()}

    def _draw_path(self, name: str, points: np.ndarray, poses: np.ndarray, values: np.ndarray,
                   times: np.ndarray | None) -> None:
        """The parallel-transport ribbon of a point's path, displaced away from its body's joint by
        :data:`PATH_OFFSET` of its distance (so that it lies beside the frame-driven ribbon)."""
        sweep = self.path_sweeps[name]
        times = np.zeros(len(points)) if times is None else np.asarray(times, dtype=np.float64)
        across0 = poses[0][:3, 1]                      # start across the way the frame-driven ribbon does
        if name not in self.transports:
            self.transports[name] = StreamingTransport(normal0=across0)
            if self.still and len(points) > 2:         # a whole path at once: the batch form, closed if it is
                closed = is_closed_path(points)
                t, n, b = parallel_transport_frames(points, normal0=across0, closed=closed)
                if closed:
                    self.closed_paths.add(name)
                self.transports[name].continue_from(points[-1], t[-1], n[-1])
                self._append_path(sweep, points, poses, frames_to_matrices(t, n, b), values, times)
                return
        done, frames = self.transports[name].push(points)
        if len(done):
            # the points completed are the newest ones but the last (each frame comes one point late)
            k0 = len(points) - 1 - len(done)
            keep = np.arange(len(done)) + k0
            joints = np.where(keep[:, None] >= 0, poses[np.maximum(keep, 0)][:, :3, 3], poses[0][:3, 3])
            self._append_path(sweep, done, None, frames, values[np.maximum(keep, 0)], times[np.maximum(keep, 0)],
                              joints)

    @staticmethod
    def _append_path(sweep, points, poses, frames, values, times, joints=None) -> None:
        if joints is None:
            joints = poses[:, :3, 3]
        centres = points + PATH_OFFSET * (points - joints)
        sweep.append(centres, frames, values, times)

    def _move_labels(self, poses, points_m) -> None:
        """Points named where they are (a little up and right on the screen), bodies halfway along their bone."""
        for name in self.point_body:
            self.labels.move(f"point:{name}", points_m[name][-1])
        if not self.pointers:
            for b in self.rig.bodies:
                m = poses[b.name][-1]
                self.labels.move(f"body:{b.name}", m[:3, :3] @ self._bone_middle[b.name] + m[:3, 3])

    def vertices(self) -> np.ndarray:
        out = [s.frozen_vertices() for s in self.all_sweeps()] + [s.recent_vertices() for s in self.all_sweeps()]
        out = [v for v in out if len(v)]
        return np.vstack(out) if out else np.zeros((0, 3), dtype=np.float32)

    def clear(self) -> None:
        for s in self.all_sweeps():
            s.clear()
        self.transports.clear()


class _Labels:
    """Names at points of the scene, drawn over it (2D text anchored at a world position: never hidden by the
    trails or the spheres)."""

    def __init__(self, plotter, texts: dict[str, str], font_size: int = 13) -> None:
        self.plotter = plotter
        self.font_size = font_size
        self.actors: dict[str, object] = {}
        self.anchors: dict[str, object] = {}
        self.scales: dict[str, float] = {}
        for key, text in texts.items():
            self.add(key, text, np.zeros(3))

    def add(self, key: str, text: str, position, size_scale: float = 1.0) -> None:
        import vtk

        anchor = vtk.vtkCoordinate()           # the world point; the text sits a few pixels off it
        anchor.SetCoordinateSystemToWorld()
        anchor.SetValue(*map(float, position))
        actor = vtk.vtkTextActor()
        actor.SetInput(text)
        prop = actor.GetTextProperty()
        prop.SetFontSize(max(7, int(round(self.font_size * size_scale))))
        prop.SetColor(*hex_rgb(scene.TEXT_COLOUR))
        prop.SetBackgroundColor(1.0, 1.0, 1.0)
        prop.SetBackgroundOpacity(0.7)
        point = key.startswith("point:")
        if not point:                          # a body's name: centred on its bone, plain italic
            prop.SetJustificationToCentered()
            prop.SetVerticalJustificationToCentered()
            prop.SetItalic(True)
            prop.SetBackgroundOpacity(0.0)
            size_scale *= 0.9
            prop.SetFontSize(max(7, int(round(self.font_size * size_scale))))
        coordinate = actor.GetPositionCoordinate()
        coordinate.SetCoordinateSystemToDisplay()
        coordinate.SetReferenceCoordinate(anchor)
        coordinate.SetValue(8.0, 6.0) if point else coordinate.SetValue(0.0, 0.0)
        actor.PickableOff()
        self.plotter.renderer.AddViewProp(actor)
        self.actors[key] = actor
        self.anchors[key] = anchor
        self.scales[key] = size_scale

    def move(self, key: str, position) -> None:
        self.anchors[key].SetValue(*map(float, position))

    def set_font_size(self, size: int) -> None:
        self.font_size = size
        for key, actor in self.actors.items():
            actor.GetTextProperty().SetFontSize(max(7, int(round(size * self.scales[key]))))

    def text(self, key: str) -> str:
        return self.actors[key].GetInput()


class _Trails:
    """Every trail's frozen part in one actor and every recent part in another (a ``vtkCompositePolyDataMapper``
    each, one block per trail), where one actor per mesh made 16 for 8 pointers: a software renderer spends
    ~0.5 ms a frame on each actor however small, and the merged draw of 16 synthetic trails took 33 against
    47 ms of CPU a frame at 1024×768 (37 against 63 with half of them changing each frame).

    A composite mapper draws its blocks' new data but keeps the bounds it computed (what the renderer clips the
    view to) until its input, the block set, is modified. So before each render the block set of trails whose
    meshes changed (``StreamingSweep.recent_changed`` / ``frozen_changed``) is marked modified: the recent one
    with new samples each frame, the frozen one only at a freeze, trim or repaint."""

    def __init__(self, plotter, first: StreamingSweep, style: dict, lean: bool) -> None:
        import vtk

        self.sweeps: list[StreamingSweep] = []
        self.blocks = {"frozen": vtk.vtkMultiBlockDataSet(), "recent": vtk.vtkMultiBlockDataSet()}
        self.actors = [self._actor(plotter, kind, mesh, style, lean)
                       for kind, mesh in (("frozen", first.frozen), ("recent", first.recent))]
        self.add(first)
        plotter.renderer.AddObserver("StartEvent", self._before_render)

    def _actor(self, plotter, kind: str, mesh, style: dict, lean: bool):
        import vtk

        a = plotter.add_mesh(mesh, name=f"trails_{kind}", **style)     # pyvista sets the look and colouring ...
        colouring = a.mapper
        mapper = vtk.vtkCompositePolyDataMapper()                       # ... drawn by one mapper of every trail
        mapper.SetInputDataObject(self.blocks[kind])
        mapper.SetLookupTable(colouring.GetLookupTable())
        mapper.SetScalarVisibility(colouring.GetScalarVisibility())
        mapper.SetScalarMode(colouring.GetScalarMode())
        mapper.SetColorMode(colouring.GetColorMode())
        mapper.SelectColorArray(colouring.GetArrayName())
        mapper.SetScalarRange(colouring.GetScalarRange())
        mapper.SetInterpolateScalarsBeforeMapping(colouring.GetInterpolateScalarsBeforeMapping())
        a.SetMapper(mapper)
        # Gouraud shading with the trail's own normals (the design's frames, not normals VTK would pick)
        a.prop.interpolation = "gouraud"
        a.prop.backface_culling = False
        if lean:
            a.prop.lighting = False
        return a

    def add(self, sweep: StreamingSweep) -> None:
        for kind, mesh in (("frozen", sweep.frozen), ("recent", sweep.recent)):
            blocks = self.blocks[kind]
            blocks.SetBlock(blocks.GetNumberOfBlocks(), mesh)
            blocks.Modified()
        self.sweeps.append(sweep)

    def _before_render(self, *_) -> None:
        recent = frozen = False
        for sweep in self.sweeps:
            recent |= sweep.recent_changed
            frozen |= sweep.frozen_changed
            sweep.recent_changed = sweep.frozen_changed = False
        if recent:
            self.blocks["recent"].Modified()
        if frozen:
            self.blocks["frozen"].Modified()


class _BodyFrames:
    """The frames of every body as one mesh, moved on the CPU: ``meshes`` body -> its frame mesh in body coordinates
    (:func:`imurig.viz.scene.body_frame_mesh`, with ``rgb`` and ``Normals``). One actor instead of one per body: a
    software renderer spends ~0.6 ms a frame on each actor, however small (8 pointers: 5 ms of a 25 ms frame), and
    moving a few thousand points with numpy costs ~0.1 ms."""

    def __init__(self, meshes: dict) -> None:
        import pyvista as pv

        self.slices: dict[str, slice] = {}
        points, normals, rgb, faces = [], [], [], []
        start = 0
        for name, mesh in meshes.items():
            n = mesh.n_points
            self.slices[name] = slice(start, start + n)
            points.append(np.asarray(mesh.points, dtype=np.float64))
            normals.append(np.asarray(mesh.point_data["Normals"], dtype=np.float64))
            rgb.append(np.asarray(mesh.point_data["rgb"]))
            cells = mesh.faces.reshape(-1, 4)                 # triangles: (3, i, j, k)
            faces.append(cells + np.array([0, start, start, start]))
            start += n
        self.body_points = np.concatenate(points)
        self.body_normals = np.concatenate(normals)
        self.mesh = pv.PolyData(self.body_points.copy(), faces=np.concatenate(faces).ravel())
        self.mesh.point_data["rgb"] = np.concatenate(rgb)
        self.mesh.point_data["Normals"] = self.body_normals.copy()
        self.mesh.point_data.active_normals_name = "Normals"
        from vtkmodules.util.numpy_support import vtk_to_numpy

        # numpy views of the mesh's own arrays, taken once (pyvista's accessors wrap them anew on every call)
        self._points = vtk_to_numpy(self.mesh.GetPoints().GetData())
        self._normals = vtk_to_numpy(self.mesh.GetPointData().GetNormals())
        self.actor = None

    def move(self, poses: dict) -> None:
        """Put each body's frame at its pose: ``poses`` body -> ``T_world_body`` (4, 4), m."""
        points, normals = self._points, self._normals
        for name, m in poses.items():
            sl = self.slices[name]
            rotation = m[:3, :3]
            points[sl] = self.body_points[sl] @ rotation.T + m[:3, 3]
            normals[sl] = self.body_normals[sl] @ rotation.T
        self.mesh.GetPoints().Modified()
        self.mesh.GetPointData().GetNormals().Modified()
