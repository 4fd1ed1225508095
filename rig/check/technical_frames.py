"""Marker-cluster technical frames: the orientation ``q_lab_cluster`` of a rigid marker cluster in every frame.

Three markers p1, p2, p3 (in that order) define the cluster frame: ``i = (p2−p1)/|p2−p1|``,
``k = i × (p3−p1)`` normalised, ``j = k × i``, ``R = [i j k]``, origin p1. With more markers, their cluster
coordinates (in that same frame) are taken once from a calibration window, and each frame is a weighted
least-squares rigid fit (Kabsch/SVD with the determinant fix; Söderkvist & Wedin 1993) of the visible markers.
A marker that is NaN is left out; fewer than three visible is a gap (NaN orientation).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from imurig.errors import InputError

MIN_VISIBLE = 3


@dataclass(frozen=True)
class ClusterFit:
    """Per-frame technical frame. ``q_lab_cluster`` (N, 4) and ``origin_m`` (N, 3) NaN in gaps;
    ``residual_rms_m`` (N,) RMS distance of the visible markers to the fitted geometry; ``n_visible`` (N,)."""

    q_lab_cluster: np.ndarray
    origin_m: np.ndarray
    residual_rms_m: np.ndarray
    n_visible: np.ndarray
    geometry_m: np.ndarray

    @property
    def valid(self) -> np.ndarray:
        return np.isfinite(self.q_lab_cluster[:, 0])


def three_marker_frame(p1: np.ndarray, p2: np.ndarray, p3: np.ndarray) -> np.ndarray:
    """Rotation matrices ``R = [i j k]`` (N, 3, 3) of the frame of three markers ((N, 3) each, any length unit).

    Columns are the cluster axes in lab coordinates, so ``R`` maps cluster-frame vectors into the lab frame.
    NaN where a marker is NaN or the three are collinear.
    """
    i = p2 - p1
    i = i / np.linalg.norm(i, axis=-1, keepdims=True)
    k = np.cross(i, p3 - p1)
    k_norm = np.linalg.norm(k, axis=-1, keepdims=True)
    k = np.where(k_norm > 1e-12, k / np.where(k_norm > 0, k_norm, 1.0), np.nan)
    j = np.cross(k, i)
    return np.stack([i, j, k], axis=-1)


def matrices_to_quat(r: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotation matrices -> (N, 4) ``[w, x, y, z]`` (scipy, robust), NaN rows kept NaN."""
    out = np.full((len(r), 4), np.nan)
    ok = np.isfinite(r).all(axis=(1, 2))
    if ok.any():
        out[ok] = Rotation.from_matrix(r[ok]).as_quat(scalar_first=True)
    return out


def cluster_geometry(positions_m: np.ndarray, frames: np.ndarray | None = None) -> np.ndarray:
    """Cluster coordinates (M, 3) of the markers in the three-marker frame of the first three, in metres.

    The median over ``frames`` (a boolean mask or indices; default: every frame where all markers are visible)
    of each marker expressed in that frame. Raises InputError when no frame has every marker visible.
    """
    p = np.asarray(positions_m, dtype=np.float64)
    all_visible = np.isfinite(p).all(axis=(1, 2))
    use = all_visible if frames is None else (np.zeros(len(p), dtype=bool) | _as_mask(frames, len(p))) & all_visible
    if not use.any():
        raise InputError(f"no frame has all {p.shape[1]} markers visible to take the cluster geometry from; "
                         "give a calibration window where they are")
    q = p[use]
    r = three_marker_frame(q[:, 0], q[:, 1], q[:, 2])
    local = np.einsum("nji,nmj->nmi", r, q - q[:, :1])   # Rᵀ (p_m − p_1)
    return np.median(local, axis=0)


def _as_mask(frames: np.ndarray, n: int) -> np.ndarray:
    frames = np.asarray(frames)
    if frames.dtype == bool:
        return frames
    mask = np.zeros(n, dtype=bool)
    mask[frames] = True
    return mask


def fit_cluster(positions_m: np.ndarray, geometry_m: np.ndarray | None = None) -> ClusterFit:
    """Technical frame of a marker cluster in every frame.

    Parameters
    ----------
    positions_m : (N, M, 3) marker positions in the lab frame, m, NaN where not seen (M ≥ 3).
    geometry_m : (M, 3) marker coordinates in the cluster frame (default: :func:`cluster_geometry`).

    Returns
    -------
    :class:`ClusterFit`: with exactly three markers the direct three-marker frame; with more, the weighted
    Kabsch fit of the visible markers (all frames at once, one batched SVD).
    """
    p = np.asarray(positions_m, dtype=np.float64)
    n, m = p.shape[:2]
    if m < MIN_VISIBLE:
        raise InputError(f"a technical frame needs at least 3 markers, got {m}")
    visible = np.isfinite(p).all(axis=2)
    n_visible = visible.sum(axis=1)
    if geometry_m is None:
        geometry_m = cluster_geometry(p) if m > 3 else _three_geometry(p)
    g = np.asarray(geometry_m, dtype=np.float64)
    if m == 3:
        r = three_marker_frame(p[:, 0], p[:, 1], p[:, 2])
        origin = p[:, 0].copy()
    else:
        w = visible.astype(np.float64)                                   # (N, M)
        wsum = np.maximum(w.sum(axis=1), 1.0)
        p0 = np.where(visible[..., None], p, 0.0)
        c_lab = (p0 * w[..., None]).sum(axis=1) / wsum[:, None]        # (N, 3)
        c_loc = (w[..., None] * g[None]).sum(axis=1) / wsum[:, None]   # (N, 3)
        a = (p0 - c_lab[:, None]) * w[..., None]
        b = g[None] - c_loc[:, None]
        h = np.einsum("nmi,nmj->nij", b, a)                             # Σ b aᵀ (3×3)
        u, _, vt = np.linalg.svd(h)
        d = np.sign(np.linalg.det(np.einsum("nij,njk->nik", u, vt)))
        fix = np.ones((n, 3))
        fix[:, 2] = d
        r = np.einsum("nji,nj,nkj->nik", vt, fix, u)                    # V·diag(1,1,d)·Uᵀ
        origin = c_lab - np.einsum("nij,nj->ni", r, c_loc)
    gap = n_visible < MIN_VISIBLE if m > 3 else ~visible.all(axis=1)
    r[gap] = np.nan
    origin[gap] = np.nan
    fitted = origin[:, None] + np.einsum("nij,mj->nmi", r, g)
    sq = np.where(visible, ((fitted - np.where(visible[..., None], p, 0.0)) ** 2).sum(axis=2), 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        residual = np.sqrt(sq.sum(axis=1) / n_visible)
    residual[gap] = np.nan
    return ClusterFit(matrices_to_quat(r), origin, residual, n_visible, g)


def _three_geometry(p: np.ndarray) -> np.ndarray:
    try:
        return cluster_geometry(p)
    except InputError:
        return np.full((3, 3), np.nan)
