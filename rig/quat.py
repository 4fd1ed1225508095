"""Unit quaternions as numpy arrays ``[w, x, y, z]`` (Hamilton product), vectorised over leading axes.

``q_ab`` maps frame-b vectors into frame a: ``v_a = q_ab ⊗ v_b ⊗ q_ab*``. Functions take ``(4,)`` or ``(..., 4)``.
"""
from __future__ import annotations

import numpy as np

IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])


def multiply(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton product ``p ⊗ q`` (broadcasting over leading axes)."""
    p = np.asarray(p, dtype=np.float64)
    q = np.asarray(q, dtype=np.float64)
    pw, px, py, pz = np.moveaxis(p, -1, 0)
    qw, qx, qy, qz = np.moveaxis(q, -1, 0)
    return np.stack([
        pw * qw - px * qx - py * qy - pz * qz,
        pw * qx + px * qw + py * qz - pz * qy,
        pw * qy - px * qz + py * qw + pz * qx,
        pw * qz + px * qy - py * qx + pz * qw,
    ], axis=-1)


def conjugate(q: np.ndarray) -> np.ndarray:
    """``q*`` (the inverse of a unit quaternion)."""
    q = np.asarray(q, dtype=np.float64)
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def normalize(q: np.ndarray) -> np.ndarray:
    """``q / |q|``."""
    q = np.asarray(q, dtype=np.float64)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def from_rotvec(phi_rad: np.ndarray) -> np.ndarray:
    """``exp(φ/2)``: the unit quaternion of rotation vector ``φ`` (rad, (..., 3)), exact for small |φ| too."""
    phi = np.asarray(phi_rad, dtype=np.float64)
    angle = np.linalg.norm(phi, axis=-1)
    half = 0.5 * angle
    # sin(|φ|/2)/|φ|, with its Taylor series below 1e-4 rad (error < 1e-18 there).
    small = angle < 1e-4
    safe = np.where(small, 1.0, angle)
    scale = np.where(small, 0.5 - angle * angle / 48.0, np.sin(half) / safe)
    return np.concatenate([np.cos(half)[..., None], phi * scale[..., None]], axis=-1)


def rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``q ⊗ (0, v) ⊗ q*`` for unit ``q`` ((..., 4)) and vectors ``v`` ((..., 3))."""
    q = np.asarray(q, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    w = q[..., :1]
    u = q[..., 1:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def angle_between_rad(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Rotation angle (rad, in [0, π]) of ``p* ⊗ q``, robust near 0 (uses atan2, not acos)."""
    d = multiply(conjugate(p), q)
    return 2.0 * np.arctan2(np.linalg.norm(d[..., 1:], axis=-1), np.abs(d[..., 0]))
