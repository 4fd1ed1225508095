"""A swept cross-section (ribbon or tube) that grows sample by sample at a flat frame cost.

Two pyvista meshes share one colour map:

- ``recent``: the last samples at full resolution, in a fixed-capacity float32 buffer. Its mesh holds the written
  rings only: its VTK arrays and quads are allocated for the whole capacity once and their counts set to the rings
  written, so a frame copies in only the rings that arrived and the renderer shades no unwritten ones. With a
  ``draw_spacing_s`` (a scene of many trails, each small on screen) the mesh holds every ``stride``-th ring of the
  buffer and the newest, the stride learned from the sample rate (1 kHz and 4 ms: every fourth); the buffer, and
  so the frozen part, stays at full resolution.
- ``frozen``: everything older, decimated where the curve is smooth, appended in chunks to float32 buffers grown
  by doubling. When it passes its ring budget it is thinned by two, so the drawn size stays bounded however long the
  trail gets (the finer, the shorter the trail).

Every ring keeps its sample time and every vertex its colour value; the colours drawn are RGB bytes that a
``paint(values, times)`` function (the view's: a colour map, a point's own colour, older parts faded) makes for the
rings as they arrive and, through :meth:`StreamingSweep.repaint`, for the whole trail when the colour range moves or
the trail ages. :meth:`StreamingSweep.trim_before` keeps a time window: older recent rings collapse onto the oldest
kept one (no area, nothing drawn) and older frozen rings are cut off, in steps, so the cut costs a rebuild of the
frozen faces only now and then.

The numpy side works without VTK (``meshes=False``), which the geometry tests and the benchmark use.
"""
from __future__ import annotations

import numpy as np

from imurig.viz.ribbon import sweep_faces

DEFAULT_TURN_TOL_RAD = np.radians(3.0)   # keep a sample when tangent + frame have turned this much since the last
DEFAULT_MAX_STEP = 0.03                  # … or the path has run this far (units of the centres)
BEND_CHORD = 0.125                       # bends are measured on chords of this share of max_step (or longer)
#: frozen rings older than the window are cut off once this many (or this share of the frozen part) are stale;
#: they are faded to the background by then
TRIM_MIN_RINGS = 64
TRIM_MIN_SHARE = 0.05
STRIDE_SAMPLES = 16                       # the sample period that sets the drawn stride is taken over this many
GREY = np.array([150, 150, 150], dtype=np.uint8)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross products of (N, 3) arrays: ``np.cross``'s arithmetic without its axis handling (~2x faster at
    the tens of rows a trail takes each frame)."""
    out = np.empty_like(a)
    out[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    out[:, 1] = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    out[:, 2] = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return out


def grey_paint(values: np.ndarray, times: np.ndarray) -> np.ndarray:
    """The paint of a sweep nobody colours: mid grey."""
    return np.broadcast_to(GREY, (len(values), 3))


def decimate_indices(centres: np.ndarray, frames: np.ndarray, turn_tol_rad: float = DEFAULT_TURN_TOL_RAD,
                     max_step: float = DEFAULT_MAX_STEP) -> np.ndarray:
    """Indices of the samples to keep from a chunk: first, last, and wherever the path bends or twists.

    ``centres`` (N, 3); ``frames`` (N, 3, 3) rotation matrices. The cumulative turning (tangent direction change
    plus frame rotation angle, rad) and arc length are cut into steps of ``turn_tol_rad`` and ``max_step``; the
    first sample of each step is kept, so straight, steady runs keep few samples and fast twists keep them all.

    The tangent is taken along chords of at least :data:`BEND_CHORD` × ``max_step`` of arc (one sample's step when
    that is longer): a sensor at rest moves its tip by noise, whose sample-to-sample direction swings widely, and
    summing those swings kept ~90 % of a real capture's still seconds (the bundled 285.7 Hz recording; every kept
    ring is drawn, every frame). A bend inside so short a chord is a fraction of a pixel off the path.
    """
    n = len(centres)
    if n <= 2:
        return np.arange(n)
    d = np.diff(centres, axis=0)
    length = np.linalg.norm(d, axis=1)
    cum_len = np.concatenate([[0.0], np.cumsum(length)])
    # the first sample of each bin of arc length: the ends of the chords the bends are measured on
    bins = np.floor(cum_len / (BEND_CHORD * max_step))
    ends = np.flatnonzero(np.diff(bins, prepend=-1.0) != 0)
    if ends[-1] != n - 1:
        ends = np.append(ends, n - 1)
    chord = np.diff(centres[ends], axis=0)
    chord_len = np.linalg.norm(chord, axis=1)
    t = chord / np.maximum(chord_len, 1e-300)[:, None]
    bend = np.concatenate([[0.0], np.arccos(np.clip(np.sum(t[1:] * t[:-1], axis=1), -1.0, 1.0))])
    degenerate = chord_len < 1e-12           # a chord with no direction (the last, short one; a closed loop)
    bend[degenerate] = 0.0
    bend[1:][degenerate[:-1]] = 0.0
    turn = np.zeros(n - 1)
    turn[ends[:-1]] = bend                     # a chord's bend counts at its first step
    trace = np.einsum("nij,nij->n", frames[1:], frames[:-1])
    twist = np.arccos(np.clip(0.5 * (trace - 1.0), -1.0, 1.0))
    cum_turn = np.concatenate([[0.0], np.cumsum(turn + twist)])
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
    paint : ``paint(values (N,), times (N,)) -> (N, 3)`` uint8 RGB of vertices from their colour values and sample
        times (default :func:`grey_paint`); the meshes carry it as point data ``rgb`` and the values as ``value``.
    draw_spacing_s : the recent mesh draws a ring every this many seconds of samples at most (every ``stride``-th
        ring, ``stride`` = this over the sample period, learned from the first :data:`STRIDE_SAMPLES` samples), and
        the newest; 0: every ring.
    """

    def __init__(self, profile: np.ndarray, closed: bool = False, normals_profile: np.ndarray | None = None,
                 recent_capacity: int = 2048, frozen_budget: int = 6000, turn_tol_rad: float = DEFAULT_TURN_TOL_RAD,
                 max_step: float = DEFAULT_MAX_STEP, meshes: bool = True, paint=grey_paint,
                 draw_spacing_s: float = 0.0):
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
        self._times = np.zeros(c)
        self._last_normal = np.array([0.0, 0.0, 1.0])
        self.n_recent = 0
        self.n_samples = 0
        self._points = np.zeros((c * m, 3), dtype=np.float32)
        self._normals = np.zeros((c * m, 3), dtype=np.float32)
        self._scalars = np.zeros(c * m, dtype=np.float32)
        self._rgb = np.zeros((c * m, 3), dtype=np.uint8)
        self.paint = paint
        self.draw_spacing_s = float(draw_spacing_s)
        self.stride = 1               # the recent mesh holds every stride-th ring and the newest
        self._stride_known = self.draw_spacing_s <= 0.0
        self.cut_s = -np.inf          # rings before this time are out of the window (trim_before)
        self._collapsed = 0           # leading recent rings older than cut_s, collapsed onto _collapse_target
        self._collapse_target = -1
        # Frozen part: grown by doubling.
        self._fcap = 0
        self.n_frozen = 0
        self._fpoints = np.zeros((0, 3), dtype=np.float32)
        self._fnormals = np.zeros((0, 3), dtype=np.float32)
        self._fscalars = np.zeros(0, dtype=np.float32)
        self._frgb = np.zeros((0, 3), dtype=np.uint8)
        self._ftimes = np.zeros(0)    # per frozen ring
        self.freezes = 0
        self.thinnings = 0
        self.recent = self.frozen = None
        # set when a mesh's data change: whoever draws several trails as one actor (RigScene) tells VTK then
        self.recent_changed = self.frozen_changed = False
        if meshes:
            self._build_meshes()

    # ----------------------------------------------------------------- VTK side
    def _build_meshes(self) -> None:
        import pyvista as pv

        self.recent = pv.PolyData(self._points.copy(), faces=sweep_faces(self.capacity, self.ring, self.closed))
        self.recent.point_data["value"] = self._scalars.copy()
        self.recent.point_data["rgb"] = self._rgb.copy()
        self.recent.point_data["Normals"] = self._normals.copy()
        self.recent.point_data.active_normals_name = "Normals"
        self.recent.point_data.active_scalars_name = "rgb"
        # numpy views of the recent mesh's own VTK arrays, taken once: pyvista's accessors wrap them anew on every
        # call (~10 % of a frame's step with 8 trails)
        from vtkmodules.util.numpy_support import vtk_to_numpy

        data = self.recent.GetPointData()
        self._recent_arrays = [self.recent.GetPoints().GetData(), data.GetArray("Normals"), data.GetArray("value"),
                               data.GetArray("rgb")]
        self._recent_views = [vtk_to_numpy(a) for a in self._recent_arrays]
        polys = self.recent.GetPolys()
        self._recent_cells = (polys, polys.GetOffsetsArray(), polys.GetConnectivityArray())
        self.frozen = pv.PolyData()
        self._corners = np.zeros(0, dtype=np.int64)
        self._set_frozen(*self._empty_frozen())

    def _empty_frozen(self):
        m = self.ring
        return (np.zeros((m, 3), dtype=np.float32), np.tile(np.float32([0, 0, 1]), (m, 1)),
                np.zeros(m, dtype=np.float32), np.zeros((m, 3), dtype=np.uint8), 1)

    def _push_recent(self, a: int, b: int) -> None:
        """Send rings a..b-1 of the recent buffer to its mesh, which then holds rings 0..b-1 and the quads joining
        them. Why counts and not a fixed topology with the unwritten rings collapsed: the software renderer shades
        every vertex it is given, and the collapsed quarter to half of 1024 rings a trail was ~2 ms of a 16-trail
        frame. The counts only shrink and grow within the arrays' allocation (VTK reallocates when asked for
        more, or for none): two rings at least, ring 0 twice while only one is written (:meth:`_drawn_rows`)."""
        if self.recent is None:
            return
        m = self.ring
        first, held, rows = self._drawn_rows(a, b)
        for view, array, source in zip(self._recent_views, self._recent_arrays,
                                       (self._points, self._normals, self._scalars, self._rgb)):
            view[first * m:held * m] = source[rows]
            array.SetNumberOfTuples(held * m)
            array.Modified()
        polys, offsets, corners = self._recent_cells
        quads = (held - 1) * (m if self.closed else m - 1)
        offsets.SetNumberOfTuples(quads + 1)
        corners.SetNumberOfTuples(4 * quads)
        offsets.Modified()
        corners.Modified()
        polys.Modified()
        self.recent.Modified()
        self.recent_changed = True

    def _drawn_rows(self, a: int, b: int) -> tuple[int, int, slice | np.ndarray]:
        """``(first, held, rows)`` once rings a..b-1 of the recent buffer changed (b: the rings written): the mesh
        holds ``held`` rings, and its rings ``first``.. are the buffer's vertex ``rows`` (every :attr:`stride`-th
        ring and the newest; two rings at least)."""
        m, k = self.ring, self.stride
        if k == 1 and b >= 2:
            return a, b, slice(a * m, b * m)
        first = a // k
        rings = np.arange(first * k, b, k)
        if not len(rings) or rings[-1] != b - 1:
            rings = np.append(rings, max(b - 1, 0))
        if first + len(rings) < 2:
            rings = np.append(rings, rings[-1])
        return first, first + len(rings), (rings[:, None] * m + np.arange(m)).ravel()

    def _learn_stride(self) -> bool:
        """Set :attr:`stride` from the sample period once :data:`STRIDE_SAMPLES` samples are in; True when it
        changed (the mesh is then rewritten)."""
        n = self.n_recent
        if n < STRIDE_SAMPLES:
            return False
        self._stride_known = True
        period = (self._times[n - 1] - self._times[n - STRIDE_SAMPLES]) / (STRIDE_SAMPLES - 1)
        stride = max(1, int(round(self.draw_spacing_s / period))) if period > 0 else 1
        changed, self.stride = stride != self.stride, stride
        return changed

    def _push_frozen(self) -> None:
        if self.frozen is None:
            return
        if self.n_frozen == 0:
            self._set_frozen(*self._empty_frozen())
            return
        k = self.n_frozen * self.ring
        self._set_frozen(self._fpoints[:k], self._fnormals[:k], self._fscalars[:k], self._frgb[:k], self.n_frozen)

    def _set_frozen(self, points: np.ndarray, normals: np.ndarray, scalars: np.ndarray, rgb: np.ndarray,
                    n_rings: int) -> None:
        """Swap new arrays into the frozen mesh (shallow: VTK arrays over views of the doubling buffers, kept alive
        in ``_frozen_arrays``); the faces are rebuilt here, once per freeze or trim, never per frame. Plain VTK,
        not a pyvista mesh copied in: building that was ~0.25 ms of Python a freeze, and 16 trails at 1 kHz freeze
        about once a frame between them (half of the draw's time in the 16-sensor live window)."""
        from vtkmodules.util.numpy_support import numpy_to_vtk, numpy_to_vtkIdTypeArray
        from vtkmodules.vtkCommonCore import vtkPoints
        from vtkmodules.vtkCommonDataModel import vtkCellArray

        arrays = [np.ascontiguousarray(a) for a in (points, normals, scalars, rgb)]   # (views: no copies)
        mesh = self.frozen
        vertices = vtkPoints()
        vertices.SetData(numpy_to_vtk(arrays[0], deep=False))
        mesh.SetPoints(vertices)
        quads = vtkCellArray()
        corners = np.zeros(0, dtype=np.int64)
        if n_rings >= 2:
            corners = self._frozen_corners(n_rings)
            quads.SetData(4, numpy_to_vtkIdTypeArray(corners, deep=False))
        mesh.SetPolys(quads)
        data = mesh.GetPointData()
        for name, values in zip(("Normals", "value", "rgb"), arrays[1:]):
            array = numpy_to_vtk(values, deep=False)
            array.SetName(name)
            data.AddArray(array)                  # (replaces the array of that name)
        data.SetActiveNormals("Normals")
        data.SetActiveScalars("rgb")
        self._frozen_arrays = arrays + [corners]
        mesh.Modified()
        self.frozen_changed = True

    def _frozen_corners(self, n_rings: int) -> np.ndarray:
        """The quads' corner indices (4 a quad, flat) joining rings 0..n_rings-1: a prefix of those of more rings,
        so one array, regrown by doubling, serves every freeze and trim."""
        per_ring = 4 * (self.ring if self.closed else self.ring - 1)
        if len(self._corners) < (n_rings - 1) * per_ring:
            grown = max(2 * (len(self._corners) // per_ring + 1), n_rings)
            self._corners = np.ascontiguousarray(
                sweep_faces(grown, self.ring, self.closed).reshape(-1, 5)[:, 1:]).reshape(-1)
        return self._corners[:(n_rings - 1) * per_ring]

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
        n = _cross(t, across)
        norm = np.sqrt(np.einsum("ni,ni->n", n, n))
        ok = norm > 1e-12
        out = np.empty_like(n)
        if ok.all():                      # (the usual case: every ring has a direction of its own)
            np.divide(n, norm[:, None], out=out)
        else:
            idx = np.maximum.accumulate(np.where(ok, np.arange(len(ok)), -1))
            out[idx >= 0] = n[idx[idx >= 0]] / norm[idx[idx >= 0]][:, None]
            out[idx < 0] = self._last_normal
        self._last_normal = out[-1]
        return np.repeat(out[:, None, :], self.ring, axis=1)

    def _write_recent(self, start: int, centres: np.ndarray, frames: np.ndarray, values: np.ndarray,
                      times: np.ndarray) -> None:
        k, m = len(centres), self.ring
        stop = start + k
        self._centres[start:stop] = centres
        self._frames[start:stop] = frames
        self._values[start:stop] = values
        self._times[start:stop] = times
        verts = centres[:, None, :] + np.einsum("nij,mj->nmi", frames, self.profile)
        self._points[start * m:stop * m] = verts.reshape(-1, 3)
        self._normals[start * m:stop * m] = self._ring_normals(start, stop).reshape(-1, 3)
        self._scalars[start * m:stop * m] = np.repeat(values, m)
        self._paint_rings(self._rgb[start * m:stop * m], self._scalars[start * m:stop * m], times)

    def append(self, centres: np.ndarray, frames: np.ndarray, values: np.ndarray,
               times: np.ndarray | None = None) -> None:
        """Add samples: ``centres`` (K, 3) path points, ``frames`` (K, 3, 3) rotation matrices (columns: frame axes
        in world coordinates), ``values`` (K,) the colour scalar, ``times`` (K,) their sample times (s; default 0,
        for a sweep with no time window). Any K; large blocks are frozen as they go."""
        centres = np.asarray(centres, dtype=np.float64).reshape(-1, 3)
        frames = np.asarray(frames, dtype=np.float64).reshape(-1, 3, 3)
        values = np.asarray(values, dtype=np.float64).reshape(-1)
        times = np.zeros(len(values)) if times is None else np.asarray(times, dtype=np.float64).reshape(-1)
        first_dirty = self.n_recent
        i = 0
        while i < len(centres):
            room = self.capacity - self.n_recent
            if room == 0:
                self._freeze()
                first_dirty = 0
                continue
            k = min(room, len(centres) - i)
            self._write_recent(self.n_recent, centres[i:i + k], frames[i:i + k], values[i:i + k], times[i:i + k])
            self.n_recent += k
            self.n_samples += k
            i += k
        if len(centres):
            if not self._stride_known and self._learn_stride():
                first_dirty = 0
            self._push_recent(first_dirty, self.n_recent)

    def _freeze(self) -> None:
        """Move the older half of the recent window, decimated, to the frozen part; keep one ring of overlap."""
        half = self.capacity // 2
        keep = decimate_indices(self._centres[:half], self._frames[:half], self.turn_tol_rad, self.max_step)
        m = self.ring
        if self.n_frozen:
            keep = keep[1:]   # ring 0 is the last frozen ring (the overlap)
        keep = keep[self._times[keep] >= self.cut_s]     # rings already out of the window are not kept
        rows = (keep[:, None] * m + np.arange(m)).ravel()
        self._append_frozen(self._points[rows], self._normals[rows], self._scalars[rows], self._rgb[rows],
                            self._times[keep])
        # Shift: ring half-1 stays as the first recent ring, so the two meshes join.
        rest = self.n_recent - (half - 1)
        for arr in (self._centres, self._frames, self._values, self._times):
            arr[:rest] = arr[half - 1:self.n_recent]
        for arr in (self._points, self._normals, self._scalars, self._rgb):
            arr[:rest * m] = arr[(half - 1) * m:self.n_recent * m]
        self.n_recent = rest
        self._collapsed = max(0, self._collapsed - (half - 1))
        self._collapse_target = max(-1, self._collapse_target - (half - 1))
        self.freezes += 1
        if self.n_frozen > self.frozen_budget:
            self._thin_frozen()
        self._push_frozen()

    def _append_frozen(self, points: np.ndarray, normals: np.ndarray, scalars: np.ndarray, rgb: np.ndarray,
                       times: np.ndarray) -> None:
        m = self.ring
        need = self.n_frozen + len(points) // m
        if need > self._fcap:
            cap = max(1024, self._fcap)
            while cap < need:
                cap *= 2
            for name in ("_fpoints", "_fnormals", "_fscalars", "_frgb"):
                old = getattr(self, name)
                new = np.zeros((cap * m,) + old.shape[1:], dtype=old.dtype)
                new[:self.n_frozen * m] = old[:self.n_frozen * m]
                setattr(self, name, new)
            ftimes = np.zeros(cap)
            ftimes[:self.n_frozen] = self._ftimes[:self.n_frozen]
            self._ftimes = ftimes
            self._fcap = cap
        a, b = self.n_frozen * m, need * m
        self._fpoints[a:b] = points
        self._fnormals[a:b] = normals
        self._fscalars[a:b] = scalars
        self._frgb[a:b] = rgb
        self._ftimes[self.n_frozen:need] = times
        self.n_frozen = need

    def _keep_frozen_rings(self, keep: np.ndarray) -> None:
        """Keep only the frozen rings ``keep`` (ascending indices), in place."""
        m = self.ring
        rows = (keep[:, None] * m + np.arange(m)).ravel()
        for name in ("_fpoints", "_fnormals", "_fscalars", "_frgb"):
            arr = getattr(self, name)
            arr[:len(rows)] = arr[rows]
        self._ftimes[:len(keep)] = self._ftimes[keep]
        self.n_frozen = len(keep)

    def _thin_frozen(self) -> None:
        """Drop every other ring of the frozen part, keeping its first and last (the join with the recent part)."""
        n = self.n_frozen
        self._keep_frozen_rings(np.unique(np.concatenate([np.arange(0, n, 2), [n - 1]])))
        self.thinnings += 1

    # ----------------------------------------------------------- colour, window
    def repaint(self) -> None:
        """Paint every drawn vertex again with :attr:`paint` (the colour range moved, or the trail aged)."""
        m = self.ring
        if self.n_frozen:
            k = self.n_frozen * m
            self._paint_rings(self._frgb[:k], self._fscalars[:k], self._ftimes[:self.n_frozen])
        if self.n_recent:
            k = self.n_recent * m
            self._paint_rings(self._rgb[:k], self._scalars[:k], self._times[:self.n_recent])
        if self.recent is not None:
            _, held, rows = self._drawn_rows(0, self.n_recent)
            self._recent_views[3][:held * m] = self._rgb[rows]
            self._recent_arrays[3].Modified()
            self.recent_changed = True
            if self.n_frozen:
                # the frozen mesh's colours are a view of _frgb (_set_frozen), painted above: only say so
                self.frozen.GetPointData().GetArray("rgb").Modified()
                self.frozen_changed = True

    def _paint_rings(self, rgb: np.ndarray, scalars: np.ndarray, times: np.ndarray) -> None:
        """Paint ``rgb`` (R·M, 3), the vertices of R rings, from their ``scalars`` (R·M,) and ring ``times`` (R,):
        once per ring, every vertex of a ring having its value and time (the paint is per vertex, so this is the
        picture painting every vertex gave, for 1/M of the work: half of it for a ribbon)."""
        m = self.ring
        rgb.reshape(-1, m, 3)[:] = self.paint(scalars[::m], times)[:, None, :]

    def trim_before(self, t_s: float) -> None:
        """Keep a time window: rings whose time is before ``t_s`` are not drawn (recent ones collapse onto the
        oldest ring kept; frozen ones are cut off once :data:`TRIM_MIN_RINGS` or :data:`TRIM_MIN_SHARE` of them are
        stale, or all are)."""
        self.cut_s = max(self.cut_s, float(t_s))
        n = self.n_frozen
        if n:
            stale = int(np.searchsorted(self._ftimes[:n], self.cut_s, side="left"))
            if stale == n or stale >= min(TRIM_MIN_RINGS, max(1, int(TRIM_MIN_SHARE * n))):
                self._keep_frozen_rings(np.arange(stale, n))
                self._push_frozen()
        if self.n_recent:
            old = int(np.searchsorted(self._times[:self.n_recent], self.cut_s, side="left"))
            target = min(old, self.n_recent - 1)
            if old and (old, target) != (self._collapsed, self._collapse_target):
                self._collapsed, self._collapse_target = old, target
                self._push_recent(self._collapse_recent(), self.n_recent)

    def _collapse_recent(self) -> int:
        """Put the recent rings out of the window (the first ``_collapsed``) onto the oldest ring in it, or, when
        none is, onto the newest: their quads have no area. Returns the first ring written."""
        m, n = self.ring, self.n_recent
        c = min(self._collapsed, n)
        if c == 0:
            return n
        target = c if c < n else n - 1
        self._points[:c * m] = np.tile(self._points[target * m:(target + 1) * m], (c, 1))
        return 0

    # ------------------------------------------------------------------ queries
    @property
    def drawn_rings(self) -> int:
        """Rings the renderer draws (frozen + recent)."""
        return self.n_frozen + self.n_recent

    def ring_centres_and_times(self) -> tuple[np.ndarray, np.ndarray]:
        """The drawn rings' centres (R, 3) and sample times (R,) s, oldest first (frozen, then recent)."""
        m = self.ring
        frozen = self._fpoints[:self.n_frozen * m].reshape(-1, m, 3).mean(axis=1)
        recent = self._points[:self.n_recent * m].reshape(-1, m, 3).mean(axis=1)
        c = self._collapsed
        return (np.vstack([frozen, recent[c:]]).astype(np.float64),
                np.concatenate([self._ftimes[:self.n_frozen], self._times[c:self.n_recent]]))

    def recent_vertices(self) -> np.ndarray:
        """(n_recent·M, 3) float32 vertices of the full-resolution part (a copy)."""
        return self._points[:self.n_recent * self.ring].copy()

    def frozen_vertices(self) -> np.ndarray:
        """(n_frozen·M, 3) float32 vertices of the decimated part (a copy)."""
        return self._fpoints[:self.n_frozen * self.ring].copy()

    def clear(self) -> None:
        """Forget the whole trail (seek, tare)."""
        self.n_recent = self.n_frozen = self.n_samples = 0
        self._collapsed, self._collapse_target = 0, -1
        self.cut_s = -np.inf
        self._points[:] = 0.0
        self._scalars[:] = 0.0
        self._rgb[:] = 0
        if self.recent is not None:
            self._push_recent(0, 0)
            self._set_frozen(*self._empty_frozen())
