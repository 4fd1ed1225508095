"""Gyroscope bias, and scale and misalignment from known rotations: ``w = G (w_raw - b)``.

- **Bias** ``b`` (rad/s, sensor frame): the sample-weighted mean rate over the rest phases
  (:func:`imurig.rig.calibration.static_poses.find_rest_phases`). The spread of the per-phase means says how much
  the bias wanders over the recording (temperature, turn-on drift); it is reported, not hidden.
- **Scale and misalignment** ``G`` (3, 3) need rotations whose size is known, since a rate's scale cannot be seen at
  rest. Two sources:

  * *a reference orientation* (an optical system, a turntable): for intervals ``[t0, t1]`` the rotation
    ``q_b0_b1`` of the body between them is known; the gyro, integrated with ``G``, must reproduce it (3
    constraints per interval, full ``G``);
  * *the accelerometer-aligned poses*: between two consecutive static poses the gyro, integrated, must carry the
    second pose's up direction onto the first's (2 constraints per move: a rotation about the vertical is not seen
    by gravity). A 6-position procedure whose moves turn about every axis determines ``G``; rest phases that all
    face one way (turns about the vertical only) do not, and the fit says so.

  Both integrate ``exp(½ G (w_raw - b) dt)`` sample by sample (body-frame increments, right-multiplied), and fit
  ``G`` by nonlinear least squares on the rotation-vector (or direction) residuals; the bias is held at its
  rest-phase value.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from itertools import pairwise

import numpy as np

from imurig import quat
from imurig.drivers.sample import SampleBlock
from imurig.errors import InputError
from imurig.rig.calibration.static_poses import RestPhase
from imurig.rig.estimate.sensor_calibration import SensorCalibration


@dataclass(frozen=True)
class GyroFit:
    """A fitted gyroscope calibration: ``w = matrix (w_raw - bias_rad_s)``; ``matrix`` None when only the bias
    was fitted. ``phase_biases_rad_s`` (P, 3): each rest phase's mean rate; ``residual_rms_rad``: rms of the
    rotation residuals of the scale fit (rad), NaN without one."""

    bias_rad_s: np.ndarray
    matrix: np.ndarray | None
    phase_biases_rad_s: np.ndarray
    samples: int
    method: str = "rest"
    residual_rms_rad: float = float("nan")
    intervals: int = 0
    warnings: tuple[str, ...] = field(default=())

    @property
    def drift_rad_s(self) -> float:
        """Largest distance of a rest phase's mean rate from the overall bias (rad/s)."""
        if len(self.phase_biases_rad_s) < 2:
            return 0.0
        return float(np.linalg.norm(self.phase_biases_rad_s - self.bias_rad_s, axis=1).max())

    def calibration(self, base: SensorCalibration | None = None) -> SensorCalibration:
        """``base`` (or an empty calibration) with its gyroscope part replaced by this fit."""
        from dataclasses import replace

        return replace(base or SensorCalibration(), gyro_bias_rad_s=self.bias_rad_s.copy(),
                       gyro_matrix=None if self.matrix is None else self.matrix.copy())

    def summary(self) -> str:
        b = ", ".join(f"{x:+.5f}" for x in self.bias_rad_s)
        out = (f"gyroscope bias [{b}] rad/s from {len(self.phase_biases_rad_s)} rest phase(s) ({self.samples} "
               f"samples; phases within {self.drift_rad_s:.2e} rad/s of it)")
        if self.matrix is not None:
            s = ", ".join(f"{x:.5f}" for x in np.diag(self.matrix))
            out += (f"; scale [{s}], misalignment up to {np.abs(self.matrix - np.diag(np.diag(self.matrix))).max():.2e}"
                    f" from {self.intervals} {self.method} (residual rms {np.degrees(self.residual_rms_rad):.3f}°)")
        return out

    def as_dict(self) -> dict:
        return {"bias_rad_s": self.bias_rad_s.tolist(), "matrix": None if self.matrix is None else
                self.matrix.tolist(), "phase_biases_rad_s": self.phase_biases_rad_s.tolist(),
                "drift_rad_s": self.drift_rad_s, "samples": self.samples, "method": self.method,
                "residual_rms_rad": self.residual_rms_rad, "intervals": self.intervals,
                "warnings": list(self.warnings)}


def gyro_bias(phases: list[RestPhase], *, source: str = "") -> GyroFit:
    """The bias from rest phases (module docstring). Raises :class:`InputError` when there is none."""
    if not phases:
        raise InputError(f"{source or 'the recording'}: no rest phase for the gyroscope bias; record the sensor "
                         f"lying still", param="imu")
    w = np.array([p.samples for p in phases], dtype=np.float64)
    means = np.array([p.gyro_mean_rad_s for p in phases])
    return GyroFit(np.average(means, axis=0, weights=w), None, means, int(w.sum()))


def _integrate(gyro_rad_s: np.ndarray, dt_s: np.ndarray) -> np.ndarray:
    """``dq_1 ⊗ dq_2 ⊗ … ⊗ dq_L`` per row of ``gyro_rad_s`` (W, L, 3) with ``dt_s`` (W, L): the body rotation over
    each interval, by pairwise products (log2 L vectorised steps, same order as a sequential integration)."""
    q = quat.from_rotvec(gyro_rad_s * dt_s[..., None])
    while q.shape[1] > 1:
        if q.shape[1] % 2:
            pad = np.zeros((q.shape[0], 1, 4))
            pad[..., 0] = 1.0
            q = np.concatenate([q, pad], axis=1)
        q = quat.multiply(q[:, 0::2], q[:, 1::2])
    return q[:, 0]


def _windows(block: SampleBlock, rows: list[tuple[int, int]]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Raw rates (W, L, 3), intervals (W, L) s and a validity mask (W, L) of each ``[r0, r1)`` (padded to the
    longest; the rate of row i covers ``t[i-1]..t[i]``)."""
    t = np.asarray(block.t_s, dtype=np.float64)
    g = np.asarray(block.gyro_rad_s, dtype=np.float64)
    length = max(r1 - r0 for r0, r1 in rows)
    w = np.zeros((len(rows), length, 3))
    dt = np.zeros((len(rows), length))
    for k, (r0, r1) in enumerate(rows):
        idx = np.arange(r0 + 1, r1)
        w[k, :len(idx)] = g[idx]
        dt[k, :len(idx)] = t[idx] - t[idx - 1]
    return w, dt, dt > 0


def fit_gyro_matrix(block: SampleBlock, bias_rad_s: np.ndarray, rows: list[tuple[int, int]], *,
                    q_known: np.ndarray | None = None, up_pairs: np.ndarray | None = None,
                    source: str = "") -> tuple[np.ndarray, float]:
    """``(G, residual rms rad)`` from intervals ``rows`` (``[r0, r1)`` each) of ``block`` whose rotation is known:
    ``q_known`` (W, 4) the body rotation ``q_b0_b1`` over each, or ``up_pairs`` (W, 2, 3) the unit up directions at
    its start and end (each in the body frame of then). Raises :class:`InputError` when the intervals do not
    determine ``G`` (e.g. turns about one axis only)."""
    from scipy.optimize import least_squares

    w_raw, dt, _ = _windows(block, rows)
    w0 = w_raw - bias_rad_s                  # padding rows have dt 0: identity increments

    def residual(x):
        q = _integrate(w0 @ x.reshape(3, 3).T, dt)
        if q_known is not None:
            return quat.as_rotvec(quat.multiply(quat.conjugate(q_known), q)).ravel()
        up1_in_b0 = quat.rotate(q, up_pairs[:, 1])
        return np.cross(up_pairs[:, 0], up1_in_b0).ravel()

    refused = InputError(f"{source or 'the recording'}: its {len(rows)} known rotation(s) do not determine the "
                         f"gyroscope's scale and misalignment (they turn about too few axes); turn it about every "
                         f"axis between rest poses, e.g. the 6-position procedure", param="imu")
    if (3 if q_known is not None else 2) * len(rows) < 9:
        raise refused
    fit = least_squares(residual, np.eye(3).ravel(), method="lm", xtol=1e-12, ftol=1e-12)
    sv = np.linalg.svd(fit.jac, compute_uv=False)
    if sv[-1] < 1e-3 * sv[0]:
        raise refused
    r = residual(fit.x).reshape(len(rows), -1)
    return fit.x.reshape(3, 3), float(np.sqrt(np.mean(np.sum(r * r, axis=1))))


def fit_gyroscope(block: SampleBlock, phases: list[RestPhase], *, poses_scale: bool = False,
                  q_reference: np.ndarray | None = None, interval_s: float = 2.0,
                  accel: SensorCalibration | None = None, source: str = "") -> GyroFit:
    """Bias from the rest phases; with ``q_reference`` ((N, 4) ``q_ref_body`` on the block's rows, NaN where
    unknown) also ``G`` from the reference's rotations over consecutive intervals of ``interval_s``; with
    ``poses_scale`` ``G`` from the moves between consecutive rest phases (their accelerometer up directions,
    corrected by ``accel``'s accelerometer part when given: an uncalibrated accelerometer's up is off by its
    misalignment and bias, and the gyro's ``G`` then maps into the calibrated accelerometer's frame)."""
    fit = gyro_bias(phases, source=source)
    if q_reference is not None:
        t = np.asarray(block.t_s, dtype=np.float64)
        dt = float(np.median(np.diff(t)))
        step = max(2, round(interval_s / dt))
        starts = np.arange(0, len(t) - step, step)
        ok = np.isfinite(q_reference[starts]).all(axis=1) & np.isfinite(q_reference[starts + step - 1]).all(axis=1)
        rows = [(int(s), int(s) + step) for s in starts[ok]]
        if len(rows) < 3:
            raise InputError(f"{source or 'the recording'}: fewer than 3 intervals of {interval_s:g} s with the "
                             f"reference orientation at both ends", param="reference")
        q0 = q_reference[[r0 for r0, _ in rows]]
        q1 = q_reference[[r1 - 1 for _, r1 in rows]]
        q_known = quat.multiply(quat.conjugate(q0), q1)
        g, res = fit_gyro_matrix(block, fit.bias_rad_s, rows, q_known=q_known, source=source)
        from dataclasses import replace

        return replace(fit, matrix=g, method="reference intervals", residual_rms_rad=res, intervals=len(rows))
    if poses_scale:
        if len(phases) < 2:
            raise InputError(f"{source or 'the recording'}: the gyroscope's scale from the poses needs moves "
                             f"between at least 2 rest phases; found {len(phases)}", param="imu")
        rows = [(a.stop - 1, b.start + 1) for a, b in pairwise(phases)]
        means = np.array([[a.accel_mean_m_s2, b.accel_mean_m_s2] for a, b in pairwise(phases)])
        if accel is not None and accel.accel_bias_m_s2 is not None:
            means = means - accel.accel_bias_m_s2
        if accel is not None and accel.accel_matrix is not None:
            means = means @ accel.accel_matrix.T
        ups = means / np.linalg.norm(means, axis=2, keepdims=True)
        g, res = fit_gyro_matrix(block, fit.bias_rad_s, rows, up_pairs=ups, source=source)
        from dataclasses import replace

        return replace(fit, matrix=g, method="moves between poses", residual_rms_rad=res, intervals=len(rows))
    return fit
