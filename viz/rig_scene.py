"""A rig in the view: every point of interest sweeps its own ribbon, every body shows its frame, bones join the
joints.

Poses come from ``rig.model.Rig.world_poses``. A rig with one sensor is posed sample by sample. With several
sensors, each sample comes with its time on the host clock (``drivers.clockmap``: every device has its own clock),
and the rig is posed at every sample of its first sensor (the *lead*): the other sensors' orientations are
slerped to that time. A lead sample is posed once every other sensor has a sample at or after it; a sensor that
lags more than :data:`MAX_LAG_S` behind the lead (stopped, unplugged, not started) is held at its newest
orientation (identity before its first sample), so the view never stalls on one lost sensor; those poses are
counted in ``held_poses``.
"""
from __future__ import annotations

import numpy as np

from rig import quat
from viz import scene
from viz.ribbon import ribbon_profile
from viz.trail import StreamingSweep

#: longest wait (s, host clock) for a sensor's samples before the lead's are posed with its newest orientation
MAX_LAG_S = 0.5


class _Pending:
    """One sensor's orientations not yet posed (times on the host clock, s)."""

    def __init__(self) -> None:
        self.t = np.zeros(0)
        self.q = np.zeros((0, 4))
        self.values = np.zeros(0)
        self.last_t = -np.inf

    def add(self, t: np.ndarray, q: np.ndarray, values: np.ndarray) -> None:
        # The live clock map may step back a little as it learns the offset: keep the time line monotonic.
        t = np.maximum.accumulate(np.maximum(t, self.last_t))
        self.last_t = float(t[-1])
        self.t = np.concatenate([self.t, t])
        self.q = np.concatenate([self.q, q])
        self.values = np.concatenate([self.values, values])

    def keep_from(self, k: int) -> None:
        self.t, self.q, self.values = self.t[k:], self.q[k:], self.values[k:]

    def at(self, t: np.ndarray) -> np.ndarray:
        """Orientations (M, 4) slerped to times ``t``, held at the ends."""
        if len(self.t) == 1:
            return np.repeat(self.q, len(t), axis=0)
        t = np.clip(t, self.t[0], self.t[-1])
        k = np.clip(np.searchsorted(self.t, t, side="right") - 1, 0, len(self.t) - 2)
        dt = self.t[k + 1] - self.t[k]
        u = np.where(dt > 0, (t - self.t[k]) / np.where(dt > 0, dt, 1.0), 1.0)
        return quat.slerp(self.q[k], self.q[k + 1], u)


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
        self.lead = rig.sensors[0]
        self.pending = {s: _Pending() for s in rig.sensors}
        self.held_poses = 0        # lead samples posed with a lagging sensor held at its newest orientation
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

    def append(self, sensor_id: str, q_ref_sensor: np.ndarray, values: np.ndarray,
               t_host_s: np.ndarray | None = None) -> None:
        """New orientations (K, 4) of one sensor with their colour values (K,); a rig with several sensors also
        needs their times on the host clock ``t_host_s`` (K,) s and is drawn by :meth:`end_frame`."""
        key = self.sensor_key(sensor_id)
        if key is None or not len(q_ref_sensor):
            return
        self.newest[key] = q_ref_sensor[-1]
        if self.single:
            self._draw(self.rig.world_poses(q_ref_sensor), values)
            return
        if t_host_s is None:
            raise ValueError("a rig with several sensors needs each sample's host time")
        self.pending[key].add(np.asarray(t_host_s, dtype=np.float64), q_ref_sensor, values)

    def end_frame(self) -> None:
        """Several sensors: pose the rig at every lead sample the others cover (see the module docstring)."""
        if self.single:
            return
        lead = self.pending[self.lead]
        others = [s for s in self.rig.sensors if s != self.lead]
        if not len(lead.t):
            return
        limit = lead.t[-1] - MAX_LAG_S
        covered = min((self.pending[s].t[-1] if len(self.pending[s].t) else -np.inf) for s in others)
        n = int(np.searchsorted(lead.t, max(covered, limit), side="right"))
        if n == 0:
            return
        t = lead.t[:n]
        series = {self.lead: lead.q[:n]}
        for s in others:
            p = self.pending[s]
            if len(p.t):
                series[s] = p.at(t)
                self.held_poses += int(np.count_nonzero(t > p.t[-1]))
            else:                 # nothing from it yet (or ever): its newest orientation, identity before any
                q_hold = self.newest.get(s, np.array([1.0, 0.0, 0.0, 0.0]))
                series[s] = np.repeat(q_hold[None], n, axis=0)
                self.held_poses += n
        self._draw(self.rig.world_poses(series), lead.values[:n])
        lead.keep_from(n)
        for s in others:     # keep the last orientation at or before the newest posed time, for the next slerp
            p = self.pending[s]
            if len(p.t):
                p.keep_from(max(0, int(np.searchsorted(p.t, t[-1], side="right")) - 1))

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
        self.pending = {s: _Pending() for s in self.rig.sensors}
        self.held_poses = 0
        for s in self.sweeps.values():
            s.clear()
