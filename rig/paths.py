"""Traced paths: world positions over time of points fixed in moving bodies, from 4×4 homogeneous poses.

A pose ``T_world_body`` (4×4) maps body coordinates (m) to world coordinates: ``p_world = T · [p_body, 1]``.
"""
from __future__ import annotations

import numpy as np

from imurig import quat


def pose_matrices(q_world_body: np.ndarray, origin_m: np.ndarray | None = None) -> np.ndarray:
    """(N, 4, 4) homogeneous transforms of orientations ``q`` (N, 4) and body origins (N, 3) m (default 0)."""
    q = np.asarray(q_world_body, dtype=np.float64).reshape(-1, 4)
    out = np.zeros((len(q), 4, 4))
    out[:, :3, :3] = quat.as_matrix(q)
    if origin_m is not None:
        out[:, :3, 3] = np.asarray(origin_m, dtype=np.float64).reshape(-1, 3)
    out[:, 3, 3] = 1.0
    return out


def translation(offset_m: np.ndarray) -> np.ndarray:
    """The 4×4 transform that translates by ``offset_m`` (3,) m."""
    t = np.eye(4)
    t[:3, 3] = offset_m
    return t


def transform_point(poses: np.ndarray, p_body_m: np.ndarray) -> np.ndarray:
    """World positions (N, 3) m of the body-fixed point ``p_body_m`` (3,) m under ``poses`` (N, 4, 4)."""
    p = np.asarray(p_body_m, dtype=np.float64).reshape(3)
    return poses[:, :3, :3] @ p + poses[:, :3, 3]


def pointer_path(q_world_body: np.ndarray, length_m: float = 1.0) -> np.ndarray:
    """Path (N, 3) m of the tip of a pointer of ``length_m`` along the body x axis, pivoting at the origin."""
    return quat.rotate(np.asarray(q_world_body, dtype=np.float64), np.array([length_m, 0.0, 0.0]))


def path_length_m(path_m: np.ndarray) -> float:
    """Arc length (m) of a path (N, 3), NaN rows skipped."""
    p = np.asarray(path_m, dtype=np.float64)
    p = p[np.isfinite(p).all(axis=1)]
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum()) if len(p) > 1 else 0.0
