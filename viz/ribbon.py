"""Ribbon and tube geometry from numpy arrays (no VTK here).

A frame-driven ribbon has, at each centre point ``c_i``, the vertex pair ``c_i ± (w/2)·R(q_i)·e_w`` where ``e_w``
is a body axis across the path: its twist is the body's roll about the path. A position-only path (markers) gets a
parallel-transport (rotation-minimising) frame instead of Frenet's, which flips at inflection points and is
undefined on straight runs (Hanson, *Quaternion Frenet Frames*; Bishop 1975).
"""
from __future__ import annotations

import numpy as np

from imurig import quat
from imurig.rig.estimate.integrate import prefix_product

BODY_X = np.array([1.0, 0.0, 0.0])
BODY_Y = np.array([0.0, 1.0, 0.0])
BODY_Z = np.array([0.0, 0.0, 1.0])


def pointer_tip_path(q_ref_body: np.ndarray, pointer_body: np.ndarray = BODY_X) -> np.ndarray:
    """World positions (N, 3) of a point fixed in the body (default: the tip of a unit pointer along body x)."""
    return quat.rotate(q_ref_body, np.broadcast_to(pointer_body, (len(q_ref_body), 3)))


def frame_ribbon_vertices(centres: np.ndarray, q_ref_body: np.ndarray, width: float,
                          across_body: np.ndarray = BODY_Y) -> np.ndarray:
    """Vertices (2N, 3) of a frame-driven ribbon, interleaved ``[left_0, right_0, left_1, right_1, …]``.

    ``centres`` (N, 3) world positions, ``q_ref_body`` (N, 4) body orientations, ``width`` in the units of
    ``centres``, ``across_body`` the body axis that spans the ribbon.
    """
    half = 0.5 * width * quat.rotate(q_ref_body, np.broadcast_to(across_body, (len(q_ref_body), 3)))
    out = np.empty((2 * len(centres), 3))
    out[0::2] = centres - half
    out[1::2] = centres + half
    return out


def profile_vertices(centres: np.ndarray, frames: np.ndarray, profile: np.ndarray) -> np.ndarray:
    """Vertices (N·M, 3) of a swept cross-section: ``c_i + F_i · p_j`` for each of the M profile points.

    ``centres`` (N, 3) world positions; ``frames`` (N, 3, 3) rotation matrices whose columns are the frame axes in
    world coordinates (body frame: ``R(q_ref_body)``); ``profile`` (M, 3) cross-section points in frame
    coordinates. Rows are grouped per sample: ``[v_00 … v_0(M-1), v_10 …]``.
    """
    out = centres[:, None, :] + np.einsum("nij,mj->nmi", frames, profile)
    return out.reshape(-1, 3)


def ribbon_profile(width: float, across: np.ndarray = BODY_Y) -> np.ndarray:
    """The two cross-section points ``∓(w/2)·e_w`` of a ribbon (frame coordinates)."""
    a = np.asarray(across, dtype=np.float64)
    return np.stack([-0.5 * width * a, 0.5 * width * a])


def tube_profile(radius: float, sides: int = 12, axes: tuple[np.ndarray, np.ndarray] = (BODY_Y, BODY_Z)) -> np.ndarray:
    """``sides`` points of a circle of ``radius`` in the plane of two frame axes (default body y, z)."""
    phi = 2.0 * np.pi * np.arange(sides) / sides
    u, v = (np.asarray(a, dtype=np.float64) for a in axes)
    return radius * (np.cos(phi)[:, None] * u + np.sin(phi)[:, None] * v)


def tube_normals(frames: np.ndarray, profile: np.ndarray) -> np.ndarray:
    """Outward unit normals (N·M, 3) of a tube swept with :func:`profile_vertices` (from the frames, not VTK)."""
    unit = profile / np.linalg.norm(profile, axis=1, keepdims=True)
    return np.einsum("nij,mj->nmi", frames, unit).reshape(-1, 3)


def sweep_faces(n_rings: int, ring: int, closed: bool, first_vertex: int = 0) -> np.ndarray:
    """VTK face array of the quads joining consecutive rings of ``ring`` vertices (rows grouped per sample).

    ``closed``: the cross-section is a loop (tube), else an open polyline (ribbon: ``ring=2`` gives one quad per
    step). ``first_vertex`` offsets every index.
    """
    if n_rings < 2:
        return np.zeros(0, dtype=np.int64)
    segs = ring if closed else ring - 1
    i = np.arange(n_rings - 1)[:, None] * ring + first_vertex
    j = np.arange(segs)[None, :]
    a = i + j
    b = i + (j + 1) % ring
    quads = np.stack([np.full_like(a, 4), a, b, b + ring, a + ring], axis=-1)
    return quads.reshape(-1).astype(np.int64)


def strip_faces(n_pairs: int) -> np.ndarray:
    """VTK face array of the quads joining consecutive vertex pairs of an interleaved ribbon."""
    return sweep_faces(n_pairs, 2, closed=False)


def path_tangents(points: np.ndarray, closed: bool = False) -> np.ndarray:
    """Unit tangents (N, 3) of a polyline by central differences (one-sided at open ends).

    Where the path stands still (repeated points) the last defined tangent is carried forward, and the first
    defined one backward; a path that never moves gets world x.
    """
    p = np.asarray(points, dtype=np.float64)
    n = len(p)
    if closed:
        d = np.roll(p, -1, axis=0) - np.roll(p, 1, axis=0)
    else:
        d = np.empty_like(p)
        if n == 1:
            d[:] = 0.0
        else:
            d[1:-1] = p[2:] - p[:-2]
            d[0] = p[1] - p[0]
            d[-1] = p[-1] - p[-2]
    norm = np.linalg.norm(d, axis=1)
    scale = np.max(np.linalg.norm(p - p.mean(axis=0), axis=1)) if n else 0.0
    ok = norm > 1e-12 * max(scale, 1e-300)
    if not ok.any():
        return np.tile(BODY_X, (n, 1))
    idx = np.where(ok, np.arange(n), -1)
    idx = np.maximum.accumulate(idx)
    idx[idx < 0] = np.flatnonzero(ok)[0]
    t = d[idx] / norm[idx][:, None]
    return t


def minimal_rotations(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Quaternions (N, 4) of the smallest rotation taking unit vectors ``a`` to ``b`` (rows), ``q ⊗ a ⊗ q* = b``.

    Antiparallel pairs (a cusp) turn by π about an axis perpendicular to ``a``.
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    q = np.concatenate([(1.0 + np.sum(a * b, axis=1))[:, None], np.cross(a, b)], axis=1)
    norm = np.linalg.norm(q, axis=1)
    bad = norm < 1e-9
    if bad.any():
        helper = np.where(np.abs(a[bad, :1]) < 0.9, BODY_X, BODY_Y)
        axis = np.cross(a[bad], helper)
        axis /= np.linalg.norm(axis, axis=1, keepdims=True)
        q[bad] = np.concatenate([np.zeros((bad.sum(), 1)), axis], axis=1)
        norm[bad] = 1.0
    return q / norm[:, None]


def _perpendicular(t: np.ndarray) -> np.ndarray:
    helper = BODY_Z if abs(t[2]) < 0.9 else BODY_X
    n = np.cross(helper, t)
    return n / np.linalg.norm(n)


def parallel_transport_frames(points: np.ndarray, normal0: np.ndarray | None = None, closed: bool = False,
                              correct_holonomy: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rotation-minimising frames along a position-only path (e.g. a marker trajectory).

    Each normal is the previous one turned by the minimal rotation taking ``t_{i-1}`` to ``t_i`` (the discrete
    form of Hanson's parallel-transport quaternion equation), computed for all steps at once and composed by a
    prefix product. A ``closed`` path (the last point joins the first) has its holonomy measured — the angle
    between the frame transported once round the loop and the first — and taken out evenly along arc length, so
    the frame closes.

    Parameters
    ----------
    points : (N, 3) positions, any length unit.
    normal0 : (3,) first normal (projected perpendicular to the first tangent); default: any perpendicular.
    closed : the path is a loop (its tangents wrap round).
    correct_holonomy : for a closed path, spread the closing angle along it (False: leave it all in the
        closing step, to measure it).

    Returns
    -------
    tangents, normals, binormals : three (N, 3) arrays of unit vectors, right-handed ``t × n = b``.
    """
    p = np.asarray(points, dtype=np.float64)
    t = path_tangents(p, closed=closed)
    normals = transport_normals(t, first_normal(t[0], normal0))
    if closed and correct_holonomy and len(p) > 2:
        wrap = minimal_rotations(t[-1:], t[:1])[0]
        back = quat.rotate(wrap, normals[-1])
        n0 = normals[0]
        holonomy = np.arctan2(np.dot(np.cross(n0, back), t[0]), np.dot(n0, back))
        seg = np.linalg.norm(np.diff(np.vstack([p, p[:1]]), axis=0), axis=1)
        s = np.concatenate([[0.0], np.cumsum(seg)[:-1]])
        normals = rotate_about(normals, t, -holonomy * s / seg.sum())
    normals -= np.sum(normals * t, axis=1, keepdims=True) * t
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    return t, normals, np.cross(t, normals)


def first_normal(t0: np.ndarray, normal0: np.ndarray | None = None) -> np.ndarray:
    """The first normal of a transported frame: ``normal0`` made perpendicular to the unit tangent ``t0`` (default:
    any perpendicular)."""
    n0 = _perpendicular(t0) if normal0 is None else np.asarray(normal0, dtype=np.float64)
    n0 = n0 - np.dot(n0, t0) * t0
    norm = np.linalg.norm(n0)
    return n0 / norm if norm > 1e-12 else _perpendicular(t0)


def transport_normals(tangents: np.ndarray, n0: np.ndarray, t_before: np.ndarray | None = None) -> np.ndarray:
    """Normals (N, 3) carried along unit ``tangents`` (N, 3) by the minimal rotation between consecutive ones (the
    discrete parallel transport), all steps at once and composed by a prefix product.

    ``n0`` is the normal at ``tangents[0]``; or, with ``t_before`` (the tangent before the block, of a longer path
    drawn in pieces), the normal there, carried to ``tangents[0]`` by the first step.
    """
    t = np.asarray(tangents, dtype=np.float64)
    if t_before is not None:
        t = np.vstack([t_before, t])
    steps = minimal_rotations(t[:-1], t[1:])
    q = np.empty((len(t), 4))
    q[0] = quat.IDENTITY
    if len(t) > 1:
        # n_k = m_{k-1} ⊗ … ⊗ m_0 applied to n_0: new steps multiply on the left, so scan the conjugates.
        q[1:] = quat.normalize(quat.conjugate(prefix_product(quat.conjugate(steps))))
    normals = quat.rotate(q, np.broadcast_to(n0, (len(t), 3)))
    return normals[1:] if t_before is not None else normals


class StreamingTransport:
    """Parallel-transport frames of a path that grows, block by block: the streaming twin of
    :func:`parallel_transport_frames` on an open path (equal to it, to rounding, at every point but the last).

    A point's tangent is the central difference of its neighbours, so its frame comes once the next point is known:
    :meth:`push` returns the points completed so far (one late) with their frames. Where the path stands still the
    last tangent is carried on; points before the first defined tangent wait for it (the batch fills them back
    with it). ``normal0``: the first normal, as in the batch form.
    """

    def __init__(self, normal0: np.ndarray | None = None) -> None:
        self.normal0 = normal0
        self._prev: np.ndarray | None = None      # the point before the waiting ones (central differences)
        self._waiting = np.zeros((0, 3))          # points whose tangent needs the next point (or a defined one)
        self._t: np.ndarray | None = None         # the last tangent, and its normal
        self._n: np.ndarray | None = None

    def continue_from(self, point: np.ndarray, tangent: np.ndarray, normal: np.ndarray) -> None:
        """Go on after a path drawn otherwise (the batch form): its last point, tangent and normal."""
        self._prev = np.asarray(point, dtype=np.float64)
        self._waiting = np.zeros((0, 3))
        self._t, self._n = np.asarray(tangent, dtype=np.float64), np.asarray(normal, dtype=np.float64)

    def push(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Add points (K, 3); returns ``(points, frames)`` completed by them: (J, 3) and (J, 3, 3) with columns
        ``[t, n, b]`` (:func:`frames_to_matrices`)."""
        p = np.vstack([self._waiting, np.asarray(points, dtype=np.float64).reshape(-1, 3)])
        ext = p if self._prev is None else np.vstack([self._prev[None], p])
        off = 0 if self._prev is None else 1
        done = len(p) - 1                           # every point with a next one
        if done <= 0:
            self._waiting = p
            return np.zeros((0, 3)), np.zeros((0, 3, 3))
        idx = np.arange(done) + off
        lower = np.maximum(idx - 1, 0)              # the path's first point: one-sided
        d = ext[idx + 1] - ext[lower]
        norm = np.linalg.norm(d, axis=1)
        ok = norm > 1e-15
        t = np.empty_like(d)
        t[ok] = d[ok] / norm[ok][:, None]
        last = np.maximum.accumulate(np.where(ok, np.arange(done), -1))
        have = last >= 0
        t[have] = t[last[have]]
        if self._t is not None:
            t[~have] = self._t
            have[:] = True
        elif not have.any():                        # nothing defined yet: keep waiting
            self._waiting = p
            return np.zeros((0, 3)), np.zeros((0, 3, 3))
        else:
            t[~have] = t[np.flatnonzero(have)[0]]   # filled back, as the batch does
        if self._n is None:
            n = transport_normals(t, first_normal(t[0], self.normal0))
        else:
            n = transport_normals(t, self._n, t_before=self._t)
        n -= np.sum(n * t, axis=1, keepdims=True) * t
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        self._t, self._n = t[-1], n[-1]
        self._prev = p[done - 1]
        self._waiting = p[done:]
        return p[:done], frames_to_matrices(t, n, np.cross(t, n))


def is_closed_path(points: np.ndarray, tolerance: float = 0.02) -> bool:
    """True when a path (N, 3) ends where it starts: within ``tolerance`` of its extent (the largest distance of
    a point from the mean), and at least 16 points long."""
    p = np.asarray(points, dtype=np.float64)
    if len(p) < 16:
        return False
    extent = float(np.max(np.linalg.norm(p - p.mean(axis=0), axis=1)))
    return extent > 0 and float(np.linalg.norm(p[-1] - p[0])) <= tolerance * extent


def rotate_about(v: np.ndarray, axis: np.ndarray, angle_rad: np.ndarray) -> np.ndarray:
    """Rodrigues: rotate vectors ``v`` (N, 3) about unit ``axis`` (N, 3) by ``angle_rad`` (N,), right-handed."""
    c = np.cos(angle_rad)[:, None]
    s = np.sin(angle_rad)[:, None]
    k = np.asarray(axis, dtype=np.float64)
    return v * c + np.cross(k, v) * s + k * np.sum(k * v, axis=1, keepdims=True) * (1.0 - c)


def frames_to_matrices(tangents: np.ndarray, normals: np.ndarray, binormals: np.ndarray) -> np.ndarray:
    """(N, 3, 3) frames with columns ``[t, n, b]`` (frame x along the path, y the normal, z the binormal)."""
    return np.stack([tangents, normals, binormals], axis=-1)


def ribbon_normals(vertices: np.ndarray) -> np.ndarray:
    """Unit surface normals (2N, 3) of an interleaved ribbon: ``tangent × across`` at each pair.

    Where that is undefined (the path runs along its width, or stands still) the previous normal is kept.
    """
    left, right = vertices[0::2], vertices[1::2]
    centre = 0.5 * (left + right)
    across = right - left
    t = path_tangents(centre) if len(centre) > 1 else np.tile(BODY_X, (len(centre), 1))
    n = np.cross(t, across)
    norm = np.linalg.norm(n, axis=1)
    ok = norm > 1e-9 * max(float(np.max(np.linalg.norm(across, axis=1), initial=0.0)), 1e-300)
    if not ok.any():
        n = np.tile(BODY_Z, (len(centre), 1))
    else:
        idx = np.maximum.accumulate(np.where(ok, np.arange(len(ok)), -1))
        idx[idx < 0] = np.flatnonzero(ok)[0]
        n = n[idx] / norm[idx][:, None]
    return np.repeat(n, 2, axis=0)
