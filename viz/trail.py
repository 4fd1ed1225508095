"""A swept cross-section (ribbon or tube) that grows sample by sample at a flat frame cost.

Two pyvista meshes share one colour map:

- ``recent``: the last samples at full resolution, in a fixed-capacity float32 buffer whose topology never
  changes (unwritten rings sit collapsed on the newest one, so their quads have no area). A frame writes only the
  rings that arrived (``mesh.points[a:b] = x`` marks the array modified) and the collapsed tail.
- ``frozen``: everything older, decimated where the curve is smooth, appended in chunks to float32 buffers grown
  by doubling. When it passes its ring budget it is thinned by two, so the drawn size stays bounded however long the
  trail gets (the finer, the shorter the trail).

The numpy side works without VTK (``meshes=False``), which the geometry tests and the benchmark use.
"""
from __future__ import annotations

import numpy as np

from viz.ribbon import sweep_faces

DEFAULT_TURN_TOL_RAD = np.radians(3.0)   # keep a sample when tangent + frame have turned this much since the last
DEFAULT_MAX_STEP = 0.03                  # … or the path has run this far (units of the centres)


def decimate_indices(centres: np.ndarray, frames: np.ndarray, turn_tol_rad: float = DEFAULT_TURN_TOL_RAD,
                     max_step: float = DEFAULT_MAX_STEP) -> np.ndarray:
    """Indices of the samples to keep from a chunk: first, last, and wherever the path bends or twists.

    ``centres`` (N, 3); ``frames`` (N, 3, 3) rotation matrices. The cumulative turning (tangent direction change
    plus frame rotation angle, rad) and arc length are cut into steps of ``turn_tol_rad`` and ``max_step``; the
    first sample of each step is kept, so straight, steady runs keep few samples and fast twists keep them all.
    """
    n = len(centres)
    if n <= 2:
        return np.arange(n)
    d = np.diff(centres, axis=0)
    length = np.linalg.norm(d, axis=1)
    t = d / np.maximum(length, 1e-300)[:, None]
    cos_turn = np.clip(np.sum(t[1:] * t[:-1], axis=1), -1.0, 1.0)
    turn = np.concatenate([[0.0], np.arccos(cos_turn)])
    turn[length < 1e-12] = 0.0
    trace = np.einsum("nij,nij->n", frames[1:], frames[:-1])
    twist = np.arccos(np.clip(0.5 * (trace - 1.0), -1.0, 1.0))
    cum_turn = np.concatenate([[0.0], np.cumsum(turn + twist)])
    cum_len = np.concatenate([[0.0], np.cumsum(length)])
    key = np.floor(cum_turn / turn_tol_rad) + np.floor(cum_len / max_step) * (n + 1)
    keep = np.flatnonzero(np.diff(key) != 0) + 1
    return np.unique(np.concatenate([[0], keep, [n - 1]]))


class StreamingSweep:
    """A ribbon (open profile) or tube (closed profile) swept along a growing path.

    Parameters
    ----------
    profile : (M, 3) cross-section points in frame coordinates (see :func:`viz.ribbon.ribbon_profile`,
        :func:`viz.ribbon.tube_profile`).
    closed : the profile is a loop (tube).
    normals_profile : (M, 3) unit normals in frame coordinates (tubes); None: a ribbon, whose normal is
        ``tangent × across`` computed as rings arrive.
    recent_capacity : rings kept at full resolution (the newest); half of them are frozen at a time.
    frozen_budget : rings the frozen part may hold before it is thinned by two.
    meshes : build the pyvista meshes (False: numpy only).
    """

    def __init__(self, profile: np.ndarray, closed: bool = False, normals_profile: np.ndarray | None = None,
                 recent_capacity: int = 2048, frozen_budget: int = 6000, turn_tol_rad: float = DEFAULT_TURN_TOL_RAD,
                 max_step: float = DEFAULT_MAX_STEP, meshes: bool = True):
        self.profile = np.asarray(profile, dtype=np.float64)
        self.ring = len(self.profile)
        self.closed = closed
        self.normals_profile = None if normals_profile is None else np.asarray(normals_profile, dtype=np.float64)
        self.capacity = int(recent_capacity)
        self.frozen_budget = int(frozen_budget)
        self.turn_tol_rad = turn_tol_rad
        self.max_step = max_step
        m, c = self.ring, self.capacity
        # Per-sample history of the recent window (float64, for decimation) and its float32 vertex buffers.
        self._centres = np.zeros((c, 3))
        self._frames = np.zeros((c, 3, 3))
        self._values = np.zeros(c)
        self._last_normal = np.array([0.0, 0.0, 1.0])
        self.n_recent = 0
        self.n_samples = 0
        self._points = np.zeros((c * m, 3), dtype=np.float32)
        self._normals = np.zeros((c * m, 3), dtype=np.float32)
        self._scalars = np.zeros(c * m, dtype=np.float32)
        # Frozen part: grown by doubling.
        self._fcap = 0
        self.n_frozen = 0
        self._fpoints = np.zeros((0, 3), dtype=np.float32)
        self._fnormals = np.zeros((0, 3), dtype=np.float32)
        self._fscalars = np.zeros(0, dtype=np.float32)
        self.freezes = 0
        self.thinnings = 0
        self.recent = self.frozen = None
        if meshes:
            self._build_meshes()

    # ----------------------------------------------------------------- VTK side
    def _build_meshes(self) -> None:
        import pyvista as pv

        self.recent = pv.PolyData(self._points.copy(), faces=sweep_faces(self.capacity, self.ring, self.closed))
        self.recent.point_data["value"] = self._scalars.copy()
        self.recent.point_data["Normals"] = self._normals.copy()
        self.recent.point_data.active_normals_name = "Normals"
        self.recent.point_data.active_scalars_name = "value"
        self.frozen = pv.PolyData()
        self._set_frozen(*self._empty_frozen())

    def _empty_frozen(self):
        m = self.ring
        return (np.zeros((m, 3), dtype=np.float32), np.tile(np.float32([0, 0, 1]), (m, 1)),
                np.zeros(m, dtype=np.float32), 1)

    def _push_recent(self, a: int, b: int) -> None:
        """Send rings a..b-1 and the collapsed tail of the recent buffer to its mesh."""
        if self.recent is None:
            return
        m = self.ring
        self.recent.points[a * m:] = self._points[a * m:]
        self.recent.point_data["Normals"][a * m:] = self._normals[a * m:]
        self.recent.point_data["value"][a * m:] = self._scalars[a * m:]

    def _push_frozen(self) -> None:
        if self.frozen is None:
            return
        self._set_frozen(self._fpoints[:self.n_frozen * self.ring], self._fnormals[:self.n_frozen * self.ring],
                         self._fscalars[:self.n_frozen * self.ring], self.n_frozen)

    def _set_frozen(self, points: np.ndarray, normals: np.ndarray, scalars: np.ndarray, n_rings: int) -> None:
        """Swap new arrays into the frozen mesh (shallow: it wraps views of the doubling buffers); the faces are
        rebuilt here, once per freeze, never per frame."""
        import pyvista as pv

        mesh = pv.PolyData(points, faces=sweep_faces(n_rings, self.ring, self.closed) if n_rings >= 2 else None)
        mesh.point_data["value"] = scalars
        mesh.point_data["Normals"] = normals
        mesh.point_data.active_normals_name = "Normals"
        mesh.point_data.active_scalars_name = "value"
        self.frozen.ShallowCopy(mesh)

    # --------------------------------------------------------------- numpy side
    def _ring_normals(self, start: int, stop: int) -> np.ndarray:
        frames = self._frames[start:stop]
        if self.normals_profile is not None:
            return np.einsum("nij,mj->nmi", frames, self.normals_profile)
        lo = max(start - 1, 0)
        c = self._centres[lo:stop]
        t = np.diff(c, axis=0)
        if start == 0:
            t = np.vstack([t[:1] if len(t) else np.zeros((1, 3)), t])
        across = np.einsum("nij,j->ni", frames, self.profile[-1] - self.profile[0])
        n = np.cross(t, across)
        norm = np.linalg.norm(n, axis=1)
        ok = norm > 1e-12
        idx = np.maximum.accumulate(np.where(ok, np.arange(len(ok)), -1))
        out = np.empty_like(n)
        out[idx >= 0] = n[idx[idx >= 0]] / norm[idx[idx >= 0]][:, None]
        out[idx < 0] = self._last_normal
        self._last_normal = out[-1]
        return np.repeat(out[:, None, :], self.ring, axis=1)

    def _write_recent(self, start: int, centres: np.ndarray, frames: np.ndarray, values: np.ndarray) -> None:
        k, m = len(centres), self.ring
        stop = start + k
        self._centres[start:stop] = centres
        self._frames[start:stop] = frames
        self._values[start:stop] = values
        verts = centres[:, None, :] + np.einsum("nij,mj->nmi", frames, self.profile)
        self._points[start * m:stop * m] = verts.reshape(-1, 3)
        self._normals[start * m:stop * m] = self._ring_normals(start, stop).reshape(-1, 3)
        self._scalars[start * m:stop * m] = np.repeat(values, m)
        # Collapse the unwritten tail onto the newest ring (zero-area quads).
        self._points[stop * m:] = np.tile(self._points[(stop - 1) * m:stop * m], (self.capacity - stop, 1))
        self._normals[stop * m:] = self._normals[(stop - 1) * m]
        self._scalars[stop * m:] = self._scalars[stop * m - 1]

    def append(self, centres: np.ndarray, frames: np.ndarray, values: np.ndarray) -> None:
        """Add samples: ``centres`` (K, 3) path points, ``frames`` (K, 3, 3) rotation matrices (columns: frame axes
        in world coordinates), ``values`` (K,) the colour scalar. Any K; large blocks are frozen as they go."""
        centres = np.asarray(centres, dtype=np.float64).reshape(-1, 3)
        frames = np.asarray(frames, dtype=np.float64).reshape(-1, 3, 3)
        values = np.asarray(values, dtype=np.float64).reshape(-1)
        first_dirty = self.n_recent
        i = 0
        while i < len(centres):
            room = self.capacity - self.n_recent
            if room == 0:
                self._freeze()
                first_dirty = 0
                continue
            k = min(room, len(centres) - i)
            self._write_recent(self.n_recent, centres[i:i + k], frames[i:i + k], values[i:i + k])
            self.n_recent += k
            self.n_samples += k
            i += k
        if len(centres):
            self._push_recent(first_dirty, self.n_recent)

    def _freeze(self) -> None:
        """Move the older half of the recent window, decimated, to the frozen part; keep one ring of overlap."""
        half = self.capacity // 2
        keep = decimate_indices(self._centres[:half], self._frames[:half], self.turn_tol_rad, self.max_step)
        m = self.ring
        if self.n_frozen:
            keep = keep[1:]   # ring 0 is the last frozen ring (the overlap)
        rows = (keep[:, None] * m + np.arange(m)).ravel()
        self._append_frozen(self._points[rows], self._normals[rows], self._scalars[rows])
        # Shift: ring half-1 stays as the first recent ring, so the two meshes join.
        rest = self.n_recent - (half - 1)
        for arr in (self._centres, self._frames, self._values):
            arr[:rest] = arr[half - 1:self.n_recent]
        for arr in (self._points, self._normals, self._scalars):
            arr[:rest * m] = arr[(half - 1) * m:self.n_recent * m]
        self.n_recent = rest
        self.freezes += 1
        if self.n_frozen > self.frozen_budget:
            self._thin_frozen()
        self._push_frozen()

    def _append_frozen(self, points: np.ndarray, normals: np.ndarray, scalars: np.ndarray) -> None:
        m = self.ring
        need = self.n_frozen + len(points) // m
        if need > self._fcap:
            cap = max(1024, self._fcap)
            while cap < need:
                cap *= 2
            for name in ("_fpoints", "_fnormals", "_fscalars"):
                old = getattr(self, name)
                new = np.zeros((cap * m,) + old.shape[1:], dtype=np.float32)
                new[:self.n_frozen * m] = old[:self.n_frozen * m]
                setattr(self, name, new)
            self._fcap = cap
        a, b = self.n_frozen * m, need * m
        self._fpoints[a:b] = points
        self._fnormals[a:b] = normals
        self._fscalars[a:b] = scalars
        self.n_frozen = need

    def _thin_frozen(self) -> None:
        """Drop every other ring of the frozen part, keeping its first and last (the join with the recent part)."""
        n, m = self.n_frozen, self.ring
        keep = np.unique(np.concatenate([np.arange(0, n, 2), [n - 1]]))
        rows = (keep[:, None] * m + np.arange(m)).ravel()
        for name in ("_fpoints", "_fnormals", "_fscalars"):
            arr = getattr(self, name)
            arr[:len(rows)] = arr[rows]
        self.n_frozen = len(keep)
        self.thinnings += 1

    # ------------------------------------------------------------------ queries
    @property
    def drawn_rings(self) -> int:
        """Rings the renderer draws (frozen + recent)."""
        return self.n_frozen + self.n_recent

    def recent_vertices(self) -> np.ndarray:
        """(n_recent·M, 3) float32 vertices of the full-resolution part (a copy)."""
        return self._points[:self.n_recent * self.ring].copy()

    def frozen_vertices(self) -> np.ndarray:
        """(n_frozen·M, 3) float32 vertices of the decimated part (a copy)."""
        return self._fpoints[:self.n_frozen * self.ring].copy()

    def clear(self) -> None:
        """Forget the whole trail (seek)."""
        self.n_recent = self.n_frozen = self.n_samples = 0
        self._points[:] = 0.0
        self._scalars[:] = 0.0
        if self.recent is not None:
            self._push_recent(0, 0)
            self._set_frozen(*self._empty_frozen())
