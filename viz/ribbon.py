"""Ribbon geometry from numpy arrays (no VTK here).

A frame-driven ribbon has, at each centre point ``c_i``, the vertex pair ``c_i ± (w/2)·R(q_i)·e_w`` where ``e_w``
is a body axis across the path: its twist is the body's roll about the path.
"""
from __future__ import annotations

import numpy as np

from rig import quat

BODY_X = np.array([1.0, 0.0, 0.0])
BODY_Y = np.array([0.0, 1.0, 0.0])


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


def strip_faces(n_pairs: int) -> np.ndarray:
    """VTK face array of the quads joining consecutive vertex pairs of an interleaved ribbon."""
    if n_pairs < 2:
        return np.zeros(0, dtype=np.int64)
    i = np.arange(n_pairs - 1) * 2
    quads = np.stack([np.full_like(i, 4), i, i + 1, i + 3, i + 2], axis=1)
    return quads.ravel()
