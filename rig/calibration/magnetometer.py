"""Magnetometer hard- and soft-iron calibration: an ellipsoid fit to raw field samples.

The model (the one of :mod:`imurig.rig.estimate.sensor_calibration`, and x-io Fusion's
``FusionCalibrationMagnetic``): ``m = S (m_raw - h)``. ``h`` (3,) is the hard-iron offset in the samples' unit
(``mag_unit``: µT for BROAD); ``S`` (3, 3) the soft-iron matrix, unitless. Far from disturbances the earth's field
has one norm, so the raw samples of a sensor turned in every direction lie on the ellipsoid
``(m_raw - h)^T S^T S (m_raw - h) = B^2``; the fit finds it.

What a fit can and cannot know, and how this one decides:

- the ellipsoid fixes ``S^T S`` only: ``R S`` fits as well for any rotation ``R``. The symmetric ``S`` (the
  positive-definite square root, ``shape="symmetric"``, the default) is the one that rotates nothing;
  ``shape="full"`` adds the rotation that keeps the angle between the field and gravity constant (the field's dip
  is the same wherever the sensor points), from the accelerometer samples of the same recording. Measured on
  BROAD (tests/test_calibration_mag.py) it finds a secret rotation exactly, but on BROAD's own sensor it finds
  4-9° that make vqf's heading worse (indoors the dip varies over the room and with the motion's accelerations),
  so it is an option for open-air calibrations, not the default;
- the overall scale is free too: ``S`` is scaled to ``det S = 1`` (the corrected field keeps the geometric mean of
  the ellipsoid's radii, in the samples' unit), or to ``field_norm`` when the local field is given.

The fit: an algebraic least-squares quadric (linear, one solve) as the start, then a geometric refinement of
``|S (m_raw - h)| - 1`` over ``h`` and the six entries of a symmetric ``S`` (scipy ``least_squares``), on samples
thinned to at most :data:`MAX_FIT_SAMPLES` spread evenly over the recording; then the same again on one mean point
per direction cell (:data:`FIT_CELLS`), so that every direction weighs the same. Without that second step the
directions a sensor dwelt in pull the ellipsoid: on BROAD 07 (fast rotations, one-sided) the hard iron came out
4 µT off that of trial 02 (the same sensor) and vqf's heading 7.5° worse; with it the two agree within 0.2 µT.
"""
from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np

from imurig.errors import InputError
from imurig.rig.estimate.sensor_calibration import SensorCalibration

#: samples the fit uses at most (evenly spread over the input); more add time, not accuracy
MAX_FIT_SAMPLES = 6000
#: the fewest samples a fit needs (nine unknowns, well over-determined)
MIN_FIT_SAMPLES = 50
#: direction cells of the weighted fit (one mean point each), and the fewest filled ones it needs
FIT_CELLS = 300
MIN_FIT_CELLS = 30
SHAPES = ("symmetric", "full")
#: function evaluations the geometric refinement may take (a real ellipsoid needs under 10)
MAX_NFEV = 100


@dataclass(frozen=True)
class MagFit:
    """A fitted magnetometer calibration ``m = S (m_raw - h)``.

    ``hard_iron`` (3,) and ``field_norm`` in ``mag_unit``; ``soft_iron`` (3, 3) unitless; ``residual`` the RMS of
    ``|m| - field_norm`` over the samples used, in ``mag_unit``; ``norm_spread`` the same relative to
    ``field_norm`` (0.01 = 1 %); ``raw_norm_spread`` the spread of ``|m_raw|`` relative to its mean (before);
    ``n_samples`` used; ``shape`` "symmetric" or "full"."""

    hard_iron: np.ndarray
    soft_iron: np.ndarray
    field_norm: float
    residual: float
    norm_spread: float
    raw_norm_spread: float
    n_samples: int
    mag_unit: str
    shape: str = "symmetric"

    def apply(self, mag: np.ndarray) -> np.ndarray:
        """``S (m_raw - h)`` row by row: (N, 3) or (3,) in ``mag_unit``."""
        return (np.asarray(mag, dtype=np.float64) - self.hard_iron) @ self.soft_iron.T

    def calibration(self) -> SensorCalibration:
        """The magnetometer part of a sensor's calibration (the rig file's ``[sensor.ID]`` table)."""
        return SensorCalibration(mag_unit=self.mag_unit, mag_hard_iron=self.hard_iron.copy(),
                                 mag_soft_iron=self.soft_iron.copy())

    def as_dict(self) -> dict:
        return {"model": "m = S (m_raw - h)", "mag_unit": self.mag_unit, "shape": self.shape,
                "hard_iron": self.hard_iron.tolist(), "soft_iron": self.soft_iron.tolist(),
                "field_norm": self.field_norm, "residual": self.residual, "norm_spread": self.norm_spread,
                "raw_norm_spread": self.raw_norm_spread, "n_samples": self.n_samples}


def _thin(rows: np.ndarray, limit: int) -> np.ndarray:
    if len(rows) <= limit:
        return rows
    return rows[np.linspace(0, len(rows) - 1, limit).round().astype(np.int64)]


def _algebraic(m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centre and quadratic form ``Q`` (``(m-h)^T Q (m-h) = 1``) of the least-squares quadric through ``m``."""
    x, y, z = m.T
    d = np.column_stack([x * x, y * y, z * z, 2 * x * y, 2 * x * z, 2 * y * z, 2 * x, 2 * y, 2 * z])
    p = np.linalg.lstsq(d, np.ones(len(m)), rcond=None)[0]
    a = np.array([[p[0], p[3], p[4]], [p[3], p[1], p[5]], [p[4], p[5], p[2]]])
    centre = -np.linalg.solve(a, p[6:9])
    k = 1.0 + centre @ a @ centre
    return centre, a / k


def _sym_sqrt(q: np.ndarray) -> np.ndarray:
    w, v = np.linalg.eigh(q)
    if np.any(w <= 0):
        return None
    return (v * np.sqrt(w)) @ v.T


def _unpack(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    s = np.array([[p[3], p[4], p[5]], [p[4], p[6], p[7]], [p[5], p[7], p[8]]])
    return p[:3], s


def fibonacci_sphere(n: int) -> np.ndarray:
    """``n`` unit vectors (n, 3) spread evenly over the sphere (a Fibonacci lattice): the cells of a direction
    histogram (each direction belongs to its nearest lattice point)."""
    i = np.arange(n) + 0.5
    polar = np.arccos(1.0 - 2.0 * i / n)
    azimuth = np.pi * (1.0 + 5.0 ** 0.5) * i
    return np.column_stack([np.cos(azimuth) * np.sin(polar), np.sin(azimuth) * np.sin(polar), np.cos(polar)])


def _fit_ellipsoid(m: np.ndarray, where: str) -> tuple[np.ndarray, np.ndarray]:
    """``(h, S)`` with ``|S (m - h)| = 1`` on the least-squares ellipsoid through ``m`` (N, 3), ``S`` symmetric
    positive definite. Raises :class:`InputError` when the points lie on no ellipsoid."""
    from scipy.optimize import least_squares

    scale = float(np.median(np.linalg.norm(m - m.mean(axis=0), axis=1))) or 1.0
    mn = (m - m.mean(axis=0)) / scale                 # conditioned: unit-size cloud about the origin
    with np.errstate(all="ignore"):
        try:
            centre, q = _algebraic(mn)
            s0 = _sym_sqrt(q)
        except np.linalg.LinAlgError:
            s0 = None
    if s0 is None or not np.all(np.isfinite(s0)):
        raise InputError(f"{where}: the magnetometer samples do not lie on an ellipsoid (turned about one axis "
                         f"only, or no field); turn the sensor in every direction")
    p0 = np.concatenate([centre, s0[[0, 0, 0, 1, 1, 2], [0, 1, 2, 1, 2, 2]]])

    def resid(p):
        h, s = _unpack(p)
        return np.linalg.norm((mn - h) @ s, axis=1) - 1.0    # s symmetric: (mn - h) @ s == ((mn - h) @ s.T)

    # A real ellipsoid converges in a few steps from the algebraic start; a thin sheet of samples (a sensor hardly
    # turned) walks off towards a huge far-away one for seconds: stop it and say so.
    sol = least_squares(resid, p0, method="lm", x_scale="jac", max_nfev=MAX_NFEV)
    if sol.status <= 0:
        raise InputError(f"{where}: no ellipsoid fits the magnetometer samples (the fit does not converge); turn "
                         f"the sensor in every direction")
    h_n, s_n = _unpack(sol.x)
    hard = m.mean(axis=0) + scale * h_n
    soft = s_n / scale
    if not np.all(np.isfinite(soft)) or np.any(np.linalg.eigvalsh(soft) <= 0):
        raise InputError(f"{where}: the magnetometer samples do not lie on an ellipsoid; turn the sensor in every "
                         f"direction")
    return hard, soft


def fit_magnetometer(mag: np.ndarray, mag_unit: str = "uT", *, shape: str = "symmetric",
                     field_norm: float | None = None, accel_m_s2: np.ndarray | None = None,
                     where: str = "magnetometer") -> MagFit:
    """Fit ``m = S (m_raw - h)`` to raw samples ``mag`` (N, 3) in ``mag_unit``, sensor frame (NaN rows skipped).

    ``shape`` "symmetric" (default) or "full" (needs ``accel_m_s2`` (N, 3) m/s², the same rows: see the module
    docstring); ``field_norm`` the local field's norm in ``mag_unit`` to scale ``S`` to (default ``det S = 1``).
    ``where`` starts the error, raised as :class:`InputError` when there are too few samples or they do not lie
    on an ellipsoid (all in one plane, a field that is no field). Coverage and field disturbance are judged by
    :mod:`imurig.rig.calibration.coverage`, not here.
    """
    if shape not in SHAPES:
        raise InputError(f"{where}: unknown soft-iron shape {shape!r}; expected one of {', '.join(SHAPES)}")
    mag = np.asarray(mag, dtype=np.float64)
    ok = np.isfinite(mag).all(axis=1)
    if shape == "full":
        if accel_m_s2 is None:
            raise InputError(f"{where}: a full soft-iron matrix needs the accelerometer samples (the field's dip "
                             f"fixes the rotation); give shape='symmetric' for a sensor without them")
        accel_m_s2 = np.asarray(accel_m_s2, dtype=np.float64)
        ok &= np.isfinite(accel_m_s2).all(axis=1)
    rows = _thin(np.flatnonzero(ok), MAX_FIT_SAMPLES)
    if len(rows) < MIN_FIT_SAMPLES:
        raise InputError(f"{where}: {len(rows)} magnetometer samples; a fit needs at least {MIN_FIT_SAMPLES} "
                         f"(turn the sensor for a while in every direction)")
    m = mag[rows]
    hard, soft = _fit_ellipsoid(m, where)
    # Again on one mean point per direction cell: every direction weighs the same, so the directions the sensor
    # dwelt in (and the field's small changes over the room where it dwelt) do not pull the ellipsoid their way.
    u = (m - hard) @ soft.T
    cell = np.argmax(u @ fibonacci_sphere(FIT_CELLS).T, axis=1)
    counts = np.bincount(cell, minlength=FIT_CELLS)
    if np.count_nonzero(counts) >= MIN_FIT_CELLS:
        means = np.stack([np.bincount(cell, weights=m[:, k], minlength=FIT_CELLS) for k in range(3)], axis=1)
        hard, soft = _fit_ellipsoid(means[counts > 0] / counts[counts > 0, None], where)
    if shape == "full":
        soft = _dip_rotation(m, accel_m_s2[rows], hard, soft) @ soft
    target = float(field_norm) if field_norm else float(np.linalg.det(soft)) ** (-1.0 / 3.0)
    soft = soft * target
    norms = np.linalg.norm((m - hard) @ soft.T, axis=1)
    raw = np.linalg.norm(m, axis=1)
    residual = float(np.sqrt(np.mean((norms - target) ** 2)))
    return MagFit(hard_iron=hard, soft_iron=soft, field_norm=target, residual=residual,
                  norm_spread=residual / target, raw_norm_spread=float(np.std(raw) / np.mean(raw)),
                  n_samples=len(rows), mag_unit=mag_unit, shape=shape)


def _dip_rotation(m: np.ndarray, acc: np.ndarray, hard: np.ndarray, soft: np.ndarray) -> np.ndarray:
    """The rotation ``R`` (small, found by least squares) that makes the angle between ``R soft (m - hard)`` and
    the accelerometer's direction the most constant: the misalignment of the magnetometer to the accelerometer."""
    from scipy.optimize import least_squares
    from scipy.spatial.transform import Rotation

    u = (m - hard) @ soft.T
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    g = acc / np.linalg.norm(acc, axis=1, keepdims=True)

    def resid(rv):
        c = np.einsum("ij,ij->i", u @ Rotation.from_rotvec(rv).as_matrix().T, g)
        return c - c.mean()

    rv = least_squares(resid, np.zeros(3)).x
    return Rotation.from_rotvec(rv).as_matrix()


def fusion_c(fit: MagFit) -> str:
    """x-io Fusion's C constants for ``FusionCalibrationMagnetic(m, softIronMatrix, hardIronOffset)`` (the same
    model, ``S (m_raw - h)``; Fusion's matrix is row-major)."""
    s = fit.soft_iron
    rows = ",\n    ".join(", ".join(f"{v:.7g}f" for v in row) for row in s)
    h = ", ".join(f"{v:.7g}f" for v in fit.hard_iron)
    return (f"// imurig calibrate --mag: m = S (m_raw - h), h in {fit.mag_unit}\n"
            f"const FusionMatrix softIronMatrix = {{\n    {rows}\n}};\n"
            f"const FusionVector hardIronOffset = {{{h}}};\n")


def fusion_json(fit: MagFit) -> str:
    """The same as :func:`fusion_c` as JSON: ``{"softIronMatrix": [[...] x3], "hardIronOffset": [...]}``."""
    return json.dumps({"softIronMatrix": fit.soft_iron.tolist(), "hardIronOffset": fit.hard_iron.tolist(),
                       "mag_unit": fit.mag_unit, "model": "m = S (m_raw - h)"}, indent=2)
