"""How well magnetometer samples cover what a hard- and soft-iron fit needs, and whether the field was steady.

A fit of ``m = S (m_raw - h)`` (:mod:`imurig.rig.calibration.magnetometer`) needs the field seen from every side:
the directions of ``m_raw - h`` (with the fit's ``h``; the raw field's own direction before there is a fit) fill
the sphere. Two histograms of those directions, in the sensor frame:

- :data:`SECTORS`: the 26 directions a user can be told about (the 6 axes ``+x`` … ``-z``, the 12 edges ``+x+y``
  …, the 8 corners ``+x+y+z`` …); a sample belongs to its nearest one; a sector is covered with
  :data:`MIN_SECTOR_SAMPLES` samples;
- :data:`CELLS` cells of an even (Fibonacci) lattice: the score, the fraction of cells hit (as MotionCal's
  "gaps", the other way round).

The fit's residual and the spread of the corrected field's norm say whether the field was one field: near iron,
a magnet or a moving vehicle, the norm wanders and no calibration can make it constant.

:func:`check_coverage` turns a :class:`Coverage` into the one-line refusal (too little coverage, naming the
missing directions; a disturbed field, naming the spread) or nothing.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from imurig.errors import InputError
from imurig.rig.calibration.magnetometer import MagFit, fibonacci_sphere

_SIGNS = (1, 0, -1)
#: the 26 named sector directions, in the sensor frame: (name, unit vector)
SECTORS: tuple[tuple[str, np.ndarray], ...] = tuple(
    ("".join(f"{'+' if c > 0 else '-'}{a}" for a, c in zip("xyz", v) if c), np.array(v, float) / np.linalg.norm(v))
    for v in ((x, y, z) for x in _SIGNS for y in _SIGNS for z in _SIGNS) if any(v))
SECTOR_NAMES = tuple(name for name, _ in SECTORS)
_SECTOR_DIRS = np.stack([d for _, d in SECTORS])
#: cells of the coverage score
CELLS = 100
CELL_DIRECTIONS = fibonacci_sphere(CELLS)
#: samples that make a sector or a cell count as seen
MIN_SECTOR_SAMPLES = 5
MIN_CELL_SAMPLES = 3
#: the least score for a calibration to be written, and the most one-sidedness: the norm of the mean direction of
#: the cells seen (0 for the whole sphere or any symmetric part of it, 0.5 for one hemisphere)
MIN_SCORE = 0.35
MAX_ONE_SIDED = 0.4
AXES = ("+x", "-x", "+y", "-y", "+z", "-z")
#: a fit is taken as one only when its field norm is within this factor of the raw samples' median norm and its
#: hard iron within this many times that norm (a cloud too thin to fit makes a huge far-away "ellipsoid")
PLAUSIBLE_FACTOR = 3.0
#: the most spread of the corrected field's norm (RMS, relative) a steady field shows
MAX_NORM_SPREAD = 0.03


@dataclass(frozen=True)
class Coverage:
    """What the samples cover. ``sector_counts`` (26,) samples per :data:`SECTORS` entry; ``cell_counts`` (100,);
    ``score`` the fraction of cells seen (0-1); ``missing`` the names of the sectors not seen; ``residual`` (in
    ``mag_unit``) and ``norm_spread`` (relative) of the fit, NaN without one; ``n_samples`` counted."""

    sector_counts: np.ndarray
    cell_counts: np.ndarray
    score: float
    missing: tuple[str, ...]
    residual: float
    norm_spread: float
    n_samples: int
    mag_unit: str = ""
    #: norm of the mean direction of the cells seen (see :data:`MAX_ONE_SIDED`)
    one_sided: float = 0.0
    #: the spread is the raw field's (no fit could be made)
    raw_spread: bool = False

    @property
    def missing_axes(self) -> tuple[str, ...]:
        """The axis directions (``+x`` … ``-z``) not seen."""
        return tuple(a for a in AXES if a in self.missing)

    def summary(self) -> str:
        """One line for the HUD and the report: score, missing directions, residual and norm spread."""
        miss = ", ".join(self.missing) if self.missing else "none"
        if self.raw_spread:
            fit = f"; no fit, raw norm spread {100 * self.norm_spread:.1f} %"
        elif np.isfinite(self.residual):
            fit = f"; fit residual {self.residual:.2f} {self.mag_unit}, norm spread {100 * self.norm_spread:.1f} %"
        else:
            fit = "; no fit yet"
        return f"coverage {100 * self.score:.0f} % ({self.n_samples} samples); missing: {miss}{fit}"

    def as_dict(self) -> dict:
        return {"score": self.score, "missing": list(self.missing), "residual": self.residual,
                "norm_spread": self.norm_spread, "n_samples": self.n_samples,
                "sectors": dict(zip(SECTOR_NAMES, self.sector_counts.tolist()))}


def field_directions(mag: np.ndarray, fit: MagFit | None = None) -> np.ndarray:
    """Unit directions (N, 3) of the field in the sensor frame: ``S (m_raw - h)`` with a fit, else ``m_raw``
    itself (NaN and zero rows dropped)."""
    mag = np.asarray(mag, dtype=np.float64)
    mag = mag[np.isfinite(mag).all(axis=1)]
    u = fit.apply(mag) if fit is not None else mag
    n = np.linalg.norm(u, axis=1)
    return u[n > 0] / n[n > 0, None]


def coverage_of(mag: np.ndarray, fit: MagFit | None = None, mag_unit: str = "") -> Coverage:
    """The coverage of raw samples ``mag`` (N, 3), judged with ``fit`` (see :func:`field_directions`)."""
    u = field_directions(mag, fit)
    sectors = np.bincount(np.argmax(u @ _SECTOR_DIRS.T, axis=1), minlength=len(SECTORS)) if len(u) else \
        np.zeros(len(SECTORS), np.int64)
    cells = np.bincount(np.argmax(u @ CELL_DIRECTIONS.T, axis=1), minlength=CELLS) if len(u) else \
        np.zeros(CELLS, np.int64)
    missing = tuple(name for name, c in zip(SECTOR_NAMES, sectors) if c < MIN_SECTOR_SAMPLES)
    seen = cells >= MIN_CELL_SAMPLES
    one_sided = float(np.linalg.norm(CELL_DIRECTIONS[seen].mean(axis=0))) if seen.any() else 1.0
    if fit is not None:
        residual, spread = fit.residual, fit.norm_spread
    else:                                   # no fit: how much the raw norm spreads (NaN with no samples)
        norms = np.linalg.norm(np.asarray(mag, float)[np.isfinite(mag).all(axis=1)], axis=1)
        residual = float(np.std(norms)) if len(norms) else float("nan")
        spread = residual / float(np.mean(norms)) if len(norms) else float("nan")
    return Coverage(sector_counts=sectors, cell_counts=cells, score=float(np.mean(seen)), missing=missing,
                    residual=residual, norm_spread=spread, n_samples=len(u),
                    mag_unit=mag_unit or (fit.mag_unit if fit is not None else ""), one_sided=one_sided,
                    raw_spread=fit is None)


def plausible(fit: MagFit, mag: np.ndarray) -> bool:
    """Whether ``fit`` is a real ellipsoid of these samples, not a far-away sheet (:data:`PLAUSIBLE_FACTOR`)."""
    mag = np.asarray(mag, dtype=np.float64)
    raw = float(np.median(np.linalg.norm(mag[np.isfinite(mag).all(axis=1)], axis=1)))
    return (raw > 0 and 1.0 / PLAUSIBLE_FACTOR < fit.field_norm / raw < PLAUSIBLE_FACTOR
            and float(np.linalg.norm(fit.hard_iron)) < PLAUSIBLE_FACTOR * raw
            and float(np.linalg.cond(fit.soft_iron)) < PLAUSIBLE_FACTOR)


def assess(mag: np.ndarray, mag_unit: str, *, where: str = "magnetometer", **fit_options) -> tuple[MagFit | None,
                                                                                                  Coverage]:
    """Fit (``fit_options`` go to :func:`~imurig.rig.calibration.magnetometer.fit_magnetometer`) and judge the
    coverage: ``(fit, coverage)``, the fit None when the samples allow none (too few, no ellipsoid, an
    implausible one: :func:`plausible`); the coverage is then judged on the raw field's directions."""
    from imurig.rig.calibration.magnetometer import fit_magnetometer

    try:
        fit = fit_magnetometer(mag, mag_unit, where=where, **fit_options)
    except InputError:
        fit = None
    if fit is not None and not plausible(fit, mag):
        fit = None
    return fit, coverage_of(mag, fit, mag_unit)


def check_coverage(cov: Coverage, where: str = "magnetometer") -> None:
    """Raise :class:`InputError` (one line, starting with ``where``) when a calibration from these samples must
    not be written: too little coverage (names the missing directions) or a disturbed field (the norm spread)."""
    if cov.n_samples == 0:
        raise InputError(f"{where}: no magnetometer samples; nothing written")
    if cov.score < MIN_SCORE or cov.one_sided > MAX_ONE_SIDED:
        raise InputError(f"{where}: too little coverage to calibrate ({100 * cov.score:.0f} % of directions seen, "
                         f"need {100 * MIN_SCORE:.0f} % on every side); missing: {', '.join(cov.missing)} (sensor "
                         f"axes); turn the sensor so that these point along the field; nothing written")
    if cov.raw_spread or not np.isfinite(cov.norm_spread) or cov.norm_spread > MAX_NORM_SPREAD:
        after = "no ellipsoid fits the samples" if cov.raw_spread else "after the fit"
        raise InputError(f"{where}: the field was disturbed: its norm spreads {100 * cov.norm_spread:.1f} % "
                         f"(RMS {cov.residual:.2f} {cov.mag_unit}; {after}), more than {100 * MAX_NORM_SPREAD:.0f} "
                         f"%; calibrate away from iron, magnets and electronics; nothing written")
