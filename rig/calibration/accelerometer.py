"""Accelerometer bias, scale and misalignment from static poses: ``a = M (a_raw - b)``.

At rest a calibrated accelerometer reads the specific force, of magnitude ``g`` (the local gravity, m/s²) in
every orientation. Two fits, by what is known of the poses (:mod:`imurig.rig.calibration.static_poses` finds them):

- **gravity norm** (any orientations, e.g. the rest phases of any recording): find ``M`` and ``b`` so that
  ``|M (a_k - b)| = g`` for every pose mean ``a_k``. The orientations are unknown, so ``M`` is determined only up to
  a rotation; the fit takes the *symmetric* ``M`` (9 parameters: 3 scales, 3 misalignments, 3 biases; the
  calibrated frame is the one nearest to the sensor's own, no axis privileged). It needs at least 9 distinct poses
  spread over the sphere; with 6 to 8 poses that cover each axis up and down it fits bias and per-axis scale only
  (``M`` diagonal, 6 parameters).
- **six positions** (Ferraris et al. 1995, as in ``imucal``'s ``FerrarisCalibration``): the sensor rested with each
  axis up and down against a square jig, so the up direction ``u_f`` of every pose is known in the jig's frame:
  ``a_raw_f = M⁻¹ g u_f + b`` is linear in ``M⁻¹`` and ``b`` (12 parameters, full ``M``: scale, misalignment and
  the sensor-to-jig rotation). It assumes the poses really are square to the jig: a pose tilted by ε adds about ε
  to the misalignment, where the gravity-norm fit is not affected.

The residual of a fit (``|M (a_k - b)| - g`` per pose, m/s²) says how consistent the poses are; a large one means a
pose that was not at rest or a gravity value that is wrong.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from imurig.errors import InputError
from imurig.rig.calibration.static_poses import FACES, Pose, missing_faces
from imurig.rig.estimate.sensor_calibration import SensorCalibration

STANDARD_GRAVITY_M_S2 = 9.80665
MIN_POSES_FULL = 9           # symmetric M + b: 9 parameters
MIN_POSES_SCALE = 6          # diagonal M + b: 6 parameters, each axis up and down
#: a pose whose norm residual exceeds this after the fit is reported (it was probably not at rest)
RESIDUAL_WARN_M_S2 = 0.05
#: a bias standard error beyond this is reported (the poses cover too little of the sphere)
BIAS_STD_WARN_M_S2 = 0.01


@dataclass(frozen=True)
class AccelFit:
    """A fitted accelerometer calibration: ``a = matrix (a_raw - bias_m_s2)``.

    ``method``: ``"gravity-norm symmetric"``, ``"gravity-norm diagonal"`` or ``"six-position"``;
    ``residuals_m_s2`` (K,): ``|M (a_k - b)| - g`` per pose; ``poses``: the poses used; ``bias_std_m_s2`` (3,):
    the bias' standard error from the fit's residuals and Jacobian (NaN with no redundant pose)."""

    bias_m_s2: np.ndarray
    matrix: np.ndarray
    gravity_m_s2: float
    method: str
    residuals_m_s2: np.ndarray
    poses: tuple[Pose, ...] = ()
    warnings: tuple[str, ...] = field(default=())
    bias_std_m_s2: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))

    @property
    def scale(self) -> np.ndarray:
        """Per-axis scale (the diagonal of ``matrix``: calibrated per raw unit)."""
        return np.diag(self.matrix).copy()

    @property
    def residual_rms_m_s2(self) -> float:
        return float(np.sqrt(np.mean(self.residuals_m_s2 ** 2)))

    def calibration(self, base: SensorCalibration | None = None) -> SensorCalibration:
        """``base`` (or an empty calibration) with its accelerometer part replaced by this fit."""
        from dataclasses import replace

        return replace(base or SensorCalibration(), accel_bias_m_s2=self.bias_m_s2.copy(),
                       accel_matrix=self.matrix.copy())

    def summary(self) -> str:
        b = ", ".join(f"{x:+.4f}" for x in self.bias_m_s2)
        s = ", ".join(f"{x:.5f}" for x in self.scale)
        off = self.matrix - np.diag(self.scale)
        return (f"accelerometer ({self.method}, {len(self.residuals_m_s2)} poses, g = {self.gravity_m_s2:.5f} m/s²): "
                f"bias [{b}] m/s², scale [{s}], misalignment up to {np.abs(off).max():.2e}, "
                f"residual rms {self.residual_rms_m_s2:.4f} m/s², " + (
                    f"bias ± {np.max(self.bias_std_m_s2):.4f} m/s²" if np.isfinite(self.bias_std_m_s2).all()
                    else "no redundant pose: the bias' error is not known"))

    def as_dict(self) -> dict:
        return {"method": self.method, "gravity_m_s2": self.gravity_m_s2, "bias_m_s2": self.bias_m_s2.tolist(),
                "matrix": self.matrix.tolist(), "residuals_m_s2": self.residuals_m_s2.tolist(),
                "bias_std_m_s2": self.bias_std_m_s2.tolist(),
                "poses": [p.label() for p in self.poses], "warnings": list(self.warnings)}


def _symmetric(p: np.ndarray) -> np.ndarray:
    return np.array([[p[0], p[3], p[4]], [p[3], p[1], p[5]], [p[4], p[5], p[2]]])


def fit_gravity_norm(accel_means_m_s2: np.ndarray, gravity_m_s2: float = STANDARD_GRAVITY_M_S2, *,
                     model: str = "symmetric") -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(M, b, residuals, bias standard error)`` with ``|M (a_k - b)| = g`` in the least-squares sense over the pose means
    ``accel_means_m_s2`` (K, 3) m/s². ``model``: ``"symmetric"`` (9 parameters) or ``"diagonal"`` (6).
    Raises :class:`InputError` when the poses do not determine the parameters (too few, or all alike)."""
    from scipy.optimize import least_squares

    a = np.asarray(accel_means_m_s2, dtype=np.float64)
    n_m = 6 if model == "symmetric" else 3
    s0 = gravity_m_s2 / float(np.median(np.linalg.norm(a, axis=1)))

    def unpack(x):
        m = _symmetric(x[:6]) if model == "symmetric" else np.diag(x[:3])
        return m, x[n_m:]

    def residual(x):
        m, b = unpack(x)
        return np.linalg.norm((a - b) @ m.T, axis=1) - gravity_m_s2

    x0 = np.concatenate([[s0, s0, s0], np.zeros(n_m - 3), np.zeros(3)])
    fit = least_squares(residual, x0, method="lm", xtol=1e-14, ftol=1e-14, gtol=1e-14)
    sv = np.linalg.svd(fit.jac, compute_uv=False)
    if len(a) < len(x0) or sv[-1] < 1e-6 * sv[0]:
        raise InputError(f"the {len(a)} poses do not determine the accelerometer's {len(x0)} parameters "
                         f"({model} model): rest it in more, different orientations", param="imu")
    m, b = unpack(fit.x)
    res = residual(fit.x)
    dof = len(a) - len(x0)
    cov = np.linalg.inv(fit.jac.T @ fit.jac) * (res @ res / dof if dof > 0 else np.nan)
    return m, b, res, np.sqrt(np.diag(cov)[n_m:])


def fit_six_position(faces: dict[str, Pose], gravity_m_s2: float = STANDARD_GRAVITY_M_S2
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(M, b, residuals, bias standard error)`` from the six poses by face (``+x`` … ``-z``, their up directions taken as exact):
    linear least squares of ``a_raw_f = M⁻¹ g u_f + b`` (Ferraris et al. 1995)."""
    names = [f for f in FACES if f in faces]
    x = np.array([[*(gravity_m_s2 * FACES[f]), 1.0] for f in names])          # (6, 4)
    y = np.array([faces[f].accel_mean_m_s2 for f in names])                    # (6, 3)
    w, *_ = np.linalg.lstsq(x, y, rcond=None)                                  # y = x @ w, w = [C^T; b^T]
    c, b = w[:3].T, w[3]
    m = np.linalg.inv(c)
    res = np.linalg.norm((y - b) @ m.T, axis=1) - gravity_m_s2
    fit_res = y - x @ w                                                        # per axis, 6 - 4 = 2 redundant
    bias_std = np.sqrt(np.linalg.inv(x.T @ x)[3, 3] * np.sum(fit_res ** 2, axis=0) / (len(x) - 4))
    return m, b, res, bias_std


def fit_accelerometer(poses: list[Pose], gravity_m_s2: float = STANDARD_GRAVITY_M_S2, *, method: str = "auto",
                      source: str = "") -> AccelFit:
    """The accelerometer calibration from distinct static poses (module docstring).

    ``method``: ``"auto"`` (gravity norm: symmetric with ≥ 9 poses, diagonal with 6–8 that cover each axis up
    and down), ``"symmetric"``, ``"diagonal"`` or ``"six-position"`` (needs each face; see
    :func:`imurig.rig.calibration.static_poses.six_positions`). Raises :class:`InputError`, naming ``source``
    and the missing faces, when the poses are too few."""
    from imurig.rig.calibration.static_poses import six_positions

    where = f"{source}: " if source else ""
    found = ", ".join(p.label() for p in poses) or "none"
    if method == "six-position":
        faces = six_positions(poses, source=source)
        m, b, res, bias_std = fit_six_position(faces, gravity_m_s2)
        used = tuple(faces.values())
        name = "six-position"
    else:
        missing = missing_faces(poses)
        if method == "auto":
            if len(poses) >= MIN_POSES_FULL:
                method = "symmetric"
            elif len(poses) >= MIN_POSES_SCALE and not missing:
                method = "diagonal"
            else:
                need = (f"missing {', '.join(f + ' up' for f in missing)}; " if missing else "")
                raise InputError(f"{where}too few distinct static poses: {len(poses)} ({found}); {need}bias and scale "
                                 f"need at least {MIN_POSES_SCALE} with each axis up and down, the misalignment "
                                 f"too at least {MIN_POSES_FULL} in different orientations", param="imu")
        need = MIN_POSES_FULL if method == "symmetric" else MIN_POSES_SCALE
        if len(poses) < need:
            raise InputError(f"{where}too few distinct static poses for the {method} model: {len(poses)} of at "
                             f"least {need} ({found})", param="imu")
        m, b, res, bias_std = fit_gravity_norm(np.array([p.accel_mean_m_s2 for p in poses]), gravity_m_s2, model=method)
        used = tuple(poses)
        name = f"gravity-norm {method}"
    warnings = tuple(f"pose {p.label()}: |a| off g by {r:+.3f} m/s² after the fit (not at rest?)"
                     for p, r in zip(used, res) if abs(r) > RESIDUAL_WARN_M_S2)
    if np.nanmax(bias_std, initial=0.0) > BIAS_STD_WARN_M_S2:
        warnings += (f"the poses determine the bias only to ± {np.nanmax(bias_std):.3f} m/s²: rest it in more, "
                     f"different orientations (faces missing: {', '.join(missing_faces(list(used))) or 'none'})",)
    return AccelFit(b, m, float(gravity_m_s2), name, res, used, warnings, bias_std)
