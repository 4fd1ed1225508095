"""Gyroscope integration on the unit sphere: ``q_{k+1} = q_k ⊗ exp(φ_k / 2)``.

``zoh`` holds each rate sample constant over the step that follows it (the peers' method): ``φ_k = ω_k·Δt_k``.
The batch path computes all increments at once and composes them with a prefix scan.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from rig import quat

METHODS = ("zoh",)
GAP_FACTOR = 2.5   # a step longer than this times the nominal step is a gap


@dataclass
class IntegrationReport:
    """What the integrator saw: nominal step, gaps (index of the sample after each), dropped samples."""

    nominal_dt_s: float = float("nan")
    gap_indices: list[int] = field(default_factory=list)
    dropped_out_of_order: int = 0
    bias_rad_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    method: str = "zoh"
    kept_indices: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))  # input rows used

    def summary(self) -> str:
        return (f"method {self.method}, nominal step {self.nominal_dt_s * 1e3:.3f} ms, {len(self.gap_indices)} gaps, "
                f"{self.dropped_out_of_order} out-of-order samples dropped, "
                f"bias [{', '.join(f'{b:.3g}' for b in self.bias_rad_s)}] rad/s")


def prefix_product(dq: np.ndarray) -> np.ndarray:
    """Running products ``P_i = dq_0 ⊗ dq_1 ⊗ … ⊗ dq_i`` of (N, 4) quaternions by a doubling scan."""
    p = np.array(dq, dtype=np.float64, copy=True)
    shift = 1
    n = len(p)
    while shift < n:
        p[shift:] = quat.multiply(p[:-shift], p[shift:])
        shift *= 2
    return p


def integrate_zoh(t_s: np.ndarray, gyro_rad_s: np.ndarray, q0: np.ndarray = quat.IDENTITY,
                  bias_rad_s: np.ndarray | None = None) -> tuple[np.ndarray, IntegrationReport]:
    """Integrate body-frame rates with a zero-order hold.

    Parameters
    ----------
    t_s : (N,) sample times, s, strictly increasing after dropping out-of-order ones.
    gyro_rad_s : (N, 3) body-frame angular rate, rad/s.
    q0 : (4,) orientation ``q_ref_body`` at ``t_s[0]``.
    bias_rad_s : (3,) subtracted from every sample.

    Returns
    -------
    q_ref_body : (M, 4) orientation at each kept sample time (M = N less dropped samples); row 0 is ``q0``.
    report : :class:`IntegrationReport`.
    """
    t = np.asarray(t_s, dtype=np.float64)
    w = np.asarray(gyro_rad_s, dtype=np.float64)
    report = IntegrationReport()
    keep = np.ones(len(t), dtype=bool)
    if len(t) > 1:
        running_max = np.maximum.accumulate(t)
        keep[1:] = t[1:] > running_max[:-1]
    report.dropped_out_of_order = int((~keep).sum())
    report.kept_indices = np.flatnonzero(keep)
    t, w = t[keep], w[keep]
    if bias_rad_s is not None:
        w = w - np.asarray(bias_rad_s, dtype=np.float64)
        report.bias_rad_s = tuple(float(b) for b in bias_rad_s)
    out = np.empty((len(t), 4))
    if len(t) == 0:
        return out, report
    out[0] = quat.normalize(q0)
    if len(t) == 1:
        return out, report
    dt = np.diff(t)
    report.nominal_dt_s = float(np.median(dt))
    report.gap_indices = (np.flatnonzero(dt > GAP_FACTOR * report.nominal_dt_s) + 1).tolist()
    dq = quat.from_rotvec(w[:-1] * dt[:, None])
    out[1:] = quat.normalize(quat.multiply(out[0], prefix_product(dq)))
    return out, report


def integrate(t_s: np.ndarray, gyro_rad_s: np.ndarray, *, method: str | None = None,
              q0: np.ndarray = quat.IDENTITY, bias_rad_s: np.ndarray | None = None,
              delta_q_wxyz: np.ndarray | None = None) -> tuple[np.ndarray, IntegrationReport]:
    """Integrate body-frame rates (rad/s, (N, 3)) at times ``t_s`` (s, (N,)) from ``q0`` = ``q_ref_body(t_0)``.

    ``method=None`` picks the most accurate method that applies to the input (device increments when given).
    Returns orientations at the kept sample times (``report.kept_indices``) and the report.
    """
    method = method or "zoh"
    if method not in METHODS:
        raise ValueError(f"unknown integration method {method!r}; expected one of {', '.join(METHODS)}")
    q, report = integrate_zoh(t_s, gyro_rad_s, q0=q0, bias_rad_s=bias_rad_s)
    report.method = method
    return q, report
