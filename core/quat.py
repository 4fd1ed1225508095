"""Unit quaternions as numpy arrays ``[w, x, y, z]`` (Hamilton product), vectorised over leading axes.

``q_ab`` maps frame-b vectors into frame a: ``v_a = q_ab ⊗ v_b ⊗ q_ab*``. Functions take ``(4,)`` or ``(..., 4)``
and return the same leading shape. Conversions to and from scipy's ``Rotation`` always use ``scalar_first=True``.
"""
from __future__ import annotations

import numpy as np

IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])
SMALL_ANGLE_RAD = 1e-4   # below this |φ|, exp/log use their Taylor series (truncation < 1e-18)


def multiply(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton product ``p ⊗ q`` (broadcasting over leading axes)."""
    p = np.asarray(p, dtype=np.float64)
    q = np.asarray(q, dtype=np.float64)
    # components by plain indexing into one preallocated output: the live path calls this on a few rows at a time,
    # where moveaxis/stack cost more than the arithmetic
    pw, px, py, pz = p[..., 0], p[..., 1], p[..., 2], p[..., 3]
    qw, qx, qy, qz = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    # the shape of the result: one of the operands' in the usual cases (broadcast_shapes costs more than the rest)
    if p.shape == q.shape or q.shape == (4,):
        shape = p.shape
    elif p.shape == (4,):
        shape = q.shape
    else:
        shape = np.broadcast_shapes(p.shape, q.shape)
    out = np.empty(shape)
    out[..., 0] = pw * qw - px * qx - py * qy - pz * qz
    out[..., 1] = pw * qx + px * qw + py * qz - pz * qy
    out[..., 2] = pw * qy - px * qz + py * qw + pz * qx
    out[..., 3] = pw * qz + px * qy - py * qx + pz * qw
    return out


def conjugate(q: np.ndarray) -> np.ndarray:
    """``q*`` (the inverse of a unit quaternion)."""
    q = np.asarray(q, dtype=np.float64)
    return q * np.array([1.0, -1.0, -1.0, -1.0])


inverse = conjugate


def normalize(q: np.ndarray) -> np.ndarray:
    """``q / |q|``; NaN where ``|q|`` is zero or not finite (no rotation: a gap, never a numpy warning)."""
    q = np.asarray(q, dtype=np.float64)
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    ok = (norm > 0.0) & np.isfinite(norm)
    if ok.all():
        return q / norm
    return np.where(ok, q / np.where(ok, norm, 1.0), np.nan)


def canonical(q: np.ndarray) -> np.ndarray:
    """The same rotation with ``w ≥ 0`` (``q`` and ``-q`` are one rotation)."""
    q = np.asarray(q, dtype=np.float64)
    return np.where(q[..., :1] < 0.0, -q, q)


def from_rotvec(phi_rad: np.ndarray) -> np.ndarray:
    """``exp(φ/2)``: the unit quaternion of rotation vector ``φ`` (rad, (..., 3)), exact for small |φ| too."""
    phi = np.asarray(phi_rad, dtype=np.float64)
    angle = np.linalg.norm(phi, axis=-1)
    half = 0.5 * angle
    # sin(|φ|/2)/|φ|, with its Taylor series below SMALL_ANGLE_RAD (error < 1e-18 there).
    small = angle < SMALL_ANGLE_RAD
    safe = np.where(small, 1.0, angle)
    scale = np.where(small, 0.5 - angle * angle / 48.0, np.sin(half) / safe)
    return np.concatenate([np.cos(half)[..., None], phi * scale[..., None]], axis=-1)


exp = from_rotvec


def as_rotvec(q: np.ndarray) -> np.ndarray:
    """``2·log(q)``: rotation vector (rad, (..., 3)) of unit ``q``, angle in [0, π] (``q`` and ``-q`` agree).

    Uses ``atan2`` (robust near 0 and π) and the series ``2/w·(1 + s²/(3w²))`` for tiny vector parts.
    """
    q = canonical(q)
    w = q[..., 0]
    v = q[..., 1:]
    s = np.linalg.norm(v, axis=-1)
    angle = 2.0 * np.arctan2(s, w)
    small = s < 0.5 * SMALL_ANGLE_RAD
    safe_s = np.where(small, 1.0, s)
    safe_w = np.where(small, w, 1.0)
    scale = np.where(small, 2.0 / safe_w * (1.0 - s * s / (3.0 * safe_w * safe_w)), angle / safe_s)
    return v * scale[..., None]


log = as_rotvec


def rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``q ⊗ (0, v) ⊗ q*`` for unit ``q`` ((..., 4)) and vectors ``v`` ((..., 3))."""
    q = np.asarray(q, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    w = q[..., :1]
    u = q[..., 1:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def as_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of unit ``q``: ``R @ v == rotate(q, v)``."""
    q = normalize(q)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    out = np.empty(q.shape[:-1] + (3, 3))
    out[..., 0, 0] = 1 - 2 * (y * y + z * z)
    out[..., 0, 1] = 2 * (x * y - w * z)
    out[..., 0, 2] = 2 * (x * z + w * y)
    out[..., 1, 0] = 2 * (x * y + w * z)
    out[..., 1, 1] = 1 - 2 * (x * x + z * z)
    out[..., 1, 2] = 2 * (y * z - w * x)
    out[..., 2, 0] = 2 * (x * z - w * y)
    out[..., 2, 1] = 2 * (y * z + w * x)
    out[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return out


def from_matrix(r: np.ndarray, canonical_sign: bool = True) -> np.ndarray:
    """Unit quaternions (..., 4) of rotation matrices (..., 3, 3), by Shepperd's method (the trace, else the
    largest diagonal element, so no branch divides by a small number), normalised: a matrix a little off
    orthonormal, such as a float32 one off the wire, gives the unit quaternion of its rotation part to the input's
    precision. ``canonical_sign``: ``w ≥ 0`` (default); False gives scipy's sign (the component scipy's
    ``Rotation.from_matrix`` builds from, the largest of the trace and the diagonal, positive: what the Xsens
    decoder has always emitted). Vectorised: the decoders convert a whole read's matrices in one call (scipy's own
    conversion costs ~15 µs a matrix here)."""
    r = np.asarray(r, dtype=np.float64)
    m00, m01, m02 = r[..., 0, 0], r[..., 0, 1], r[..., 0, 2]
    m10, m11, m12 = r[..., 1, 0], r[..., 1, 1], r[..., 1, 2]
    m20, m21, m22 = r[..., 2, 0], r[..., 2, 1], r[..., 2, 2]
    trace = m00 + m11 + m22
    on_trace = trace > 0.0
    on_x = ~on_trace & (m00 > m11) & (m00 > m22)
    on_y = ~on_trace & ~on_x & (m11 > m22)
    on_z = ~(on_trace | on_x | on_y)
    q = np.empty(r.shape[:-2] + (4,))
    # (rows, the component built from the big term, the term, the other three components' numerators)
    branches = ((on_trace, 0, trace + 1.0, lambda: (m21 - m12, m02 - m20, m10 - m01)),
                (on_x, 1, 1.0 + m00 - m11 - m22, lambda: (m21 - m12, m01 + m10, m02 + m20)),
                (on_y, 2, 1.0 + m11 - m00 - m22, lambda: (m02 - m20, m01 + m10, m12 + m21)),
                (on_z, 3, 1.0 + m22 - m00 - m11, lambda: (m10 - m01, m02 + m20, m12 + m21)))
    for rows, k, big, numerators in branches:
        if not rows.any():
            continue
        s = 2.0 * np.sqrt(big[rows] if k == 0 else np.maximum(big[rows], 1e-12))
        q[rows, k] = 0.25 * s
        for i, num in zip((i for i in range(4) if i != k), numerators()):
            q[rows, i] = num[rows] / s
    q0, q1, q2, q3 = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    q = q / np.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)[..., None]
    if canonical_sign:
        return np.where(q[..., :1] < 0.0, -q, q)
    # scipy's choice: the largest of m00, m11, m22 and the trace (in that order on ties) is built positive
    choice = np.argmax(np.stack([m00, m11, m22, trace], axis=-1), axis=-1)
    built = np.take_along_axis(q, ((choice + 1) % 4)[..., None], axis=-1)
    return np.where(built < 0.0, -q, q)


def to_scipy(q: np.ndarray):
    """scipy ``Rotation`` of ``q`` (scalar first)."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_quat(np.asarray(q, dtype=np.float64), scalar_first=True)


def from_scipy(rotation) -> np.ndarray:
    """``[w, x, y, z]`` of a scipy ``Rotation`` (one (4,) or many (N, 4))."""
    return rotation.as_quat(scalar_first=True)


def slerp(p: np.ndarray, q: np.ndarray, u: np.ndarray | float) -> np.ndarray:
    """Spherical interpolation ``p ⊗ exp(u·log(p* ⊗ q))`` along the shorter arc; ``u`` in [0, 1] broadcasts."""
    p = np.asarray(p, dtype=np.float64)
    d = as_rotvec(multiply(conjugate(p), q))
    u = np.asarray(u, dtype=np.float64)
    return multiply(p, from_rotvec(d * u[..., None]))


def angle_between_rad(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Rotation angle (rad, in [0, π]) of ``p* ⊗ q``, robust near 0 (uses atan2, not acos)."""
    d = multiply(conjugate(p), q)
    return 2.0 * np.arctan2(np.linalg.norm(d[..., 1:], axis=-1), np.abs(d[..., 0]))


def from_axis_angle(axis: np.ndarray, angle_rad: np.ndarray | float) -> np.ndarray:
    """Rotation by ``angle_rad`` about ``axis`` ((..., 3), normalised here)."""
    axis = np.asarray(axis, dtype=np.float64)
    norm = np.linalg.norm(axis, axis=-1, keepdims=True)
    axis = np.where(norm > 0.0, axis / np.where(norm > 0.0, norm, 1.0), np.nan)   # no axis: NaN, no warning
    return from_rotvec(axis * np.asarray(angle_rad, dtype=np.float64)[..., None])


def twist_z(q: np.ndarray) -> np.ndarray:
    """The rotation about the z axis closest to ``q`` (..., 4): its swing–twist twist about z,
    ``(cos ψ/2, 0, 0, sin ψ/2)`` with ``ψ = 2·atan2(q_z, q_w)`` (a heading); identity where ``q`` has none."""
    q = np.asarray(q, dtype=np.float64)
    out = np.zeros(q.shape)
    n = np.hypot(q[..., 0], q[..., 3])
    ok = n > 1e-12
    out[..., 0] = np.where(ok, q[..., 0] / np.where(ok, n, 1.0), 1.0)
    out[..., 3] = np.where(ok, q[..., 3] / np.where(ok, n, 1.0), 0.0)
    return out
