"""Orientation error metrics as BROAD defines them (Laidig et al. 2021).

``q_err = q_est ⊗ q_ref⁻¹`` in the earth frame (z up): total angle ``2·acos|w|``, heading ``2·atan(|z/w|)``,
inclination ``2·acos(√(w² + z²))``. RMSE over the scored samples (NaN skipped), in degrees.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rig import quat


@dataclass(frozen=True)
class ErrorAngles:
    """Per-sample error angles (rad), NaN where either orientation is missing."""

    total_rad: np.ndarray
    heading_rad: np.ndarray
    inclination_rad: np.ndarray


def error_angles(q_est: np.ndarray, q_ref: np.ndarray) -> ErrorAngles:
    """Error angles of ``q_est`` against ``q_ref`` ((N, 4) each, ``q_earth_body``)."""
    q_err = quat.multiply(q_est, quat.conjugate(q_ref))
    q_err = q_err / np.linalg.norm(q_err, axis=-1, keepdims=True)
    w = np.abs(q_err[..., 0])
    z = q_err[..., 3]
    total = 2.0 * np.arccos(np.clip(w, -1.0, 1.0))
    heading = 2.0 * np.arctan(np.abs(z / w))
    inclination = 2.0 * np.arccos(np.clip(np.sqrt(w * w + z * z), -1.0, 1.0))
    return ErrorAngles(total, heading, inclination)


def rmse_deg(angle_rad: np.ndarray, mask: np.ndarray | None = None) -> float:
    """RMSE in degrees over ``mask`` (all samples by default), NaN samples skipped."""
    a = np.asarray(angle_rad, dtype=np.float64)
    if mask is not None:
        a = a[np.asarray(mask, dtype=bool)]
    a = a[np.isfinite(a)]
    if a.size == 0:
        return float("nan")
    return float(np.degrees(np.sqrt(np.mean(a * a))))


def broad_rmse_deg(q_est: np.ndarray, q_ref: np.ndarray, movement: np.ndarray) -> dict[str, float]:
    """BROAD's three RMSEs (degrees) over the movement samples: ``{"total", "heading", "inclination"}``."""
    e = error_angles(q_est, q_ref)
    return {"total": rmse_deg(e.total_rad, movement), "heading": rmse_deg(e.heading_rad, movement),
            "inclination": rmse_deg(e.inclination_rad, movement)}
