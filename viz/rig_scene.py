"""A rig in the view: every point of interest sweeps its own ribbon, every body shows its frame, bones join the
joints.

Poses come from ``rig.model.Rig.world_poses``. A rig with one sensor is posed sample by sample (the ribbons have
the sensor's full rate); with several sensors, whose samples arrive at their own times, the rig is posed once per
frame from each sensor's newest orientation (the ribbons have the frame rate).
"""
from __future__ import annotations

import numpy as np

from viz import scene
from viz.ribbon import ribbon_profile
from viz.trail import StreamingSweep


def rig_reach(rig) -> tuple[np.ndarray, float]:
    """Centre (the first root's joint, m) and radius (the farthest point of interest or joint along its chain)."""
    reach: dict[str, float] = {}
    radius = 0.0
    for b in rig.bodies:
        base = 0.0 if b.parent is None else reach[b.parent] + float(np.linalg.norm(b.lever_arm_m))
        reach[b.name] = base
        radius = max(radius, base, *(base + float(np.linalg.norm(p)) for p in b.points.values()))
    return np.asarray(rig.bodies[0].lever_arm_m, dtype=np.float64), max(radius, 1e-3)


class RigScene:
    """Ribbons of a rig's traced points and the frames of its bodies, in a plotter.

    ``style`` are the ``add_mesh`` keywords of the trails (the view's colour map); ``lut`` the shared lookup
    table. Ribbon width and axis length scale with the rig's reach.
    """

    def __init__(self, plotter, rig, lut, style: dict, recent_capacity: int, frozen_budget: int):
        import pyvista as pv

        self.rig = rig
        self.plotter = plotter
        self.centre, self.radius = rig_reach(rig)
        self.single = len(rig.sensors) == 1
        self.newest: dict[str, np.ndarray] = {}
        width = 0.06 * self.radius
        self.sweeps: dict[str, StreamingSweep] = {}
        self.actors = []
        self.point_body: dict[str, tuple[str, np.ndarray]] = {}
        for b in rig.bodies:
            for name, p in b.points.items():
                sweep = StreamingSweep(ribbon_profile(width), recent_capacity=recent_capacity,
                                       frozen_budget=frozen_budget, max_step=0.03 * self.radius)
                self.sweeps[name] = sweep
                self.point_body[name] = (b.name, np.asarray(p, dtype=np.float64))
                for i, mesh in enumerate((sweep.frozen, sweep.recent)):
                    a = plotter.add_mesh(mesh, name=f"rig_{name}_{i}", **style)
                    a.mapper.lookup_table = lut
                    a.prop.backface_culling = False
                    self.actors.append(a)
        self.body_actors: dict[str, list] = {}
        for b in rig.bodies:
            self.body_actors[b.name] = [
                plotter.add_mesh(mesh, color=colour, ambient=0.3, name=f"rig_axis_{b.name}_{k}")
                for k, (mesh, colour) in enumerate(scene.body_frame_meshes(0.35 * self.radius))]
        # Bones: parent joint -> joint for every body, and body joint -> each of its points of interest.
        self._segments = [(b.parent, b.name, None) for b in rig.bodies]
        self._segments += [(b.name, b.name, p) for b in rig.bodies for p in b.points.values()]
        k = len(self._segments)
        self.bones = pv.PolyData(np.zeros((2 * k, 3), dtype=np.float32),
                                 lines=np.concatenate([[2, 2 * i, 2 * i + 1] for i in range(k)]))
        plotter.add_mesh(self.bones, color="#3a4656", line_width=4, name="rig_bones", lighting=False)

    def sensor_key(self, sensor_id: str) -> str | None:
        """The rig's sensor a sample's sensor id drives (any id, for a one-sensor rig), or None."""
        if self.single:
            return self.rig.sensors[0]
        return sensor_id if sensor_id in self.rig.sensors else None

    def append(self, sensor_id: str, q_ref_sensor: np.ndarray, values: np.ndarray) -> None:
        """New orientations (K, 4) of one sensor with their colour values (K,)."""
        key = self.sensor_key(sensor_id)
        if key is None or not len(q_ref_sensor):
            return
        self.newest[key] = q_ref_sensor[-1]
        if self.single:
            self._draw(self.rig.world_poses(q_ref_sensor), values)

    def end_frame(self, value: float) -> None:
        """Several sensors: pose the rig once from each sensor's newest orientation (when all have one)."""
        if self.single or len(self.newest) < len(self.rig.sensors):
            return
        self._draw(self.rig.world_poses({s: q[None] for s, q in self.newest.items()}), np.array([value]))

    def _draw(self, poses: dict[str, np.ndarray], values: np.ndarray) -> None:
        for name, (body, p) in self.point_body.items():
            t = poses[body]
            centres = t[:, :3, :3] @ p + t[:, :3, 3]
            self.sweeps[name].append(centres, t[:, :3, :3], values)
        for b in self.rig.bodies:
            for a in self.body_actors[b.name]:
                a.user_matrix = poses[b.name][-1]
        bones = np.zeros((2 * len(self._segments), 3))
        for i, (start, end, point) in enumerate(self._segments):
            m = poses[end][-1]
            bones[2 * i] = poses[start][-1][:3, 3] if start is not None else m[:3, 3]
            bones[2 * i + 1] = m[:3, 3] if point is None else m[:3, :3] @ point + m[:3, 3]
        self.bones.points = bones.astype(np.float32)

    def vertices(self) -> np.ndarray:
        out = [s.frozen_vertices() for s in self.sweeps.values()] + [s.recent_vertices() for s in self.sweeps.values()]
        out = [v for v in out if len(v)]
        return np.vstack(out) if out else np.zeros((0, 3), dtype=np.float32)

    def clear(self) -> None:
        self.newest.clear()
        for s in self.sweeps.values():
            s.clear()
