"""Orientation error metrics as BROAD defines them (Laidig et al. 2021).

``q_err = q_est ⊗ q_ref⁻¹`` in the earth frame (z up): total angle ``2·acos|w|``, heading ``2·atan(|z/w|)``,
inclination ``2·acos(√(w² + z²))`` (evaluated with atan2 for precision near zero). RMSE over the scored samples
(NaN skipped), in degrees.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from imurig import quat


@dataclass(frozen=True)
class ErrorAngles:
    """Per-sample error angles (rad), NaN where either orientation is missing."""

    total_rad: np.ndarray
    heading_rad: np.ndarray
    inclination_rad: np.ndarray


def error_angles(q_est: np.ndarray, q_ref: np.ndarray) -> ErrorAngles:
    """Error angles of ``q_est`` against ``q_ref`` ((N, 4) each, ``q_earth_body``)."""
    q_err = quat.multiply(q_est, quat.conjugate(q_ref))
    q_err = quat.normalize(q_err)          # NaN where a zero quaternion came in, without a numpy warning
    w = np.abs(q_err[..., 0])
    x, y, z = q_err[..., 1], q_err[..., 2], q_err[..., 3]
    # The same angles as 2·acos|w|, 2·atan|z/w|, 2·acos√(w²+z²), written with atan2 so that they keep full
    # precision near zero (acos of a number close to 1 loses half the digits).
    total = 2.0 * np.arctan2(np.sqrt(x * x + y * y + z * z), w)
    heading = 2.0 * np.arctan2(np.abs(z), w)
    inclination = 2.0 * np.arctan2(np.sqrt(x * x + y * y), np.sqrt(w * w + z * z))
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


MOVING_RATE_RAD_S = 0.2     # movement mask: angular speed above this ...
MOVEMENT_DILATE_S = 1.0     # ... dilated by this much on each side


def movement_mask(t_s: np.ndarray, rate_rad_s: np.ndarray, threshold_rad_s: float = MOVING_RATE_RAD_S,
                  dilate_s: float = MOVEMENT_DILATE_S) -> np.ndarray:
    """Movement samples from the data when the reference has no mask: ``|ω|`` ((N, 3) rad/s, or (N,) speeds)
    above ``threshold_rad_s``, dilated by ``dilate_s`` on each side (so short pauses inside a movement count)."""
    t = np.asarray(t_s, dtype=np.float64)
    w = np.asarray(rate_rad_s, dtype=np.float64)
    speed = np.linalg.norm(w, axis=1) if w.ndim == 2 else w
    with np.errstate(invalid="ignore"):
        moving = speed > threshold_rad_s
    if not moving.any():
        return moving
    idx = np.flatnonzero(moving)
    # Dilate: a sample is in the mask if a moving sample lies within dilate_s of it.
    nxt = np.searchsorted(t[idx], t, side="left")
    after = np.where(nxt < len(idx), t[idx[np.minimum(nxt, len(idx) - 1)]] - t, np.inf)
    before = np.where(nxt > 0, t - t[idx[np.maximum(nxt - 1, 0)]], np.inf)
    return np.minimum(after, before) <= dilate_s


@dataclass(frozen=True)
class ErrorSummary:
    """What one estimate scores against the reference (degrees, deg/min, counts)."""

    rmse_total_deg: float
    rmse_heading_deg: float
    rmse_inclination_deg: float
    max_total_deg: float
    drift_deg_per_min: float
    samples_scored: int

    def as_dict(self) -> dict[str, float | int]:
        return dict(self.__dict__)


def drift_deg_per_min(t_s: np.ndarray, total_rad: np.ndarray, mask: np.ndarray | None = None) -> float:
    """Drift rate: slope (deg/min) of the least-squares line through the total error over time."""
    t = np.asarray(t_s, dtype=np.float64)
    e = np.asarray(total_rad, dtype=np.float64)
    ok = np.isfinite(e) & np.isfinite(t)
    if mask is not None:
        ok &= np.asarray(mask, dtype=bool)
    if ok.sum() < 2 or np.ptp(t[ok]) == 0:
        return float("nan")
    slope_rad_s = np.polyfit(t[ok] - t[ok].mean(), e[ok], 1)[0]
    return float(np.degrees(slope_rad_s) * 60.0)


def summarise(t_s: np.ndarray, errors: ErrorAngles, mask: np.ndarray) -> ErrorSummary:
    """RMSEs, max total error and drift rate over the scored samples (``mask`` and finite)."""
    mask = np.asarray(mask, dtype=bool) & np.isfinite(errors.total_rad)
    total = errors.total_rad[mask]
    return ErrorSummary(
        rmse_total_deg=rmse_deg(errors.total_rad, mask),
        rmse_heading_deg=rmse_deg(errors.heading_rad, mask),
        rmse_inclination_deg=rmse_deg(errors.inclination_rad, mask),
        max_total_deg=float(np.degrees(total.max())) if total.size else float("nan"),
        drift_deg_per_min=drift_deg_per_min(t_s, errors.total_rad, mask),
        samples_scored=int(mask.sum()),
    )


#: ``q_zup_lab`` for a lab frame whose up axis is x, y or z: rotates the lab's up axis onto z (a quarter turn).
_UP = {"z": np.array([1.0, 0.0, 0.0, 0.0]),
       "y": np.array([np.sqrt(0.5), np.sqrt(0.5), 0.0, 0.0]),      # +90° about x: y -> z
       "x": np.array([np.sqrt(0.5), 0.0, -np.sqrt(0.5), 0.0])}     # −90° about y: x -> z


def to_z_up(q_lab_body: np.ndarray, up_axis: str = "z") -> np.ndarray:
    """Orientations (N, 4) re-expressed in a z-up earth frame, ``q_zup_lab ⊗ q_lab_body``, for a lab whose up axis
    is ``up_axis`` (``x``, ``y`` or ``z``), so that heading and inclination mean what BROAD defines."""
    if up_axis not in _UP:
        raise ValueError(f"up axis must be one of x, y, z, got {up_axis!r}")
    return quat.multiply(_UP[up_axis], q_lab_body)
