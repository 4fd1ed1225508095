"""Overlapping Allan deviation of a static sensor's rate samples, and the noise figures a datasheet gives.

The estimator is the overlapping Allan deviation of a rate series ``y`` (rad/s for a gyro, m/s² for an
accelerometer) sampled at ``rate_hz``, computed from its integral ``x`` (``x_0 = 0``, ``x_k = dt Σ_{i<k} (y_i − ȳ)``,
rad or m/s) at every ``τ = m dt``::

    σ²(τ) = Σ_{n=0}^{N−2m} (x_{n+2m} − 2 x_{n+m} + x_n)² / (2 τ² (N + 1 − 2m))

(NIST SP 1065 eq. 11; the same sum and the same ``N + 1`` integral points as allantools' ``oadev`` with
``data_type="freq"``, so the two agree to rounding on the same ``τ`` set).

The figures are the coefficients of the three-term noise model of IEEE Std 952 (annex C)::

    σ²(τ) = N²/τ + (2 ln 2 / π) B² + K² τ / 3

- ``N``: white rate noise, the angle (gyro) or velocity (accelerometer) random walk: the slope −½ line of the
  log-log plot read at τ = 1 s (unit: rad/√s, which is also rad/s/√Hz; m/s/√s for an accelerometer);
- ``B``: bias instability, the flat part of the curve divided by ``√(2 ln 2 / π) = 0.664``
  (a flicker rate noise of two-sided PSD ``B² / (2π f)``); rad/s or m/s²;
- ``K``: rate random walk, the slope +½ line read at τ = 3 s (rad/s/√s; m/s²/√s).

They are fitted to the whole curve (weighted least squares of ``σ²`` with the three terms non-negative, each point
weighted by its equivalent degrees of freedom), not read off one point: read off one point each, the terms bleed
into each other wherever their regions are not decades apart. :class:`AllanAxis` also keeps the graphical readings
a datasheet reader knows (the curve's minimum divided by 0.664, and the τ where it lies) beside the fit.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from imurig.errors import InputError

#: ``√(2 ln 2 / π)``: the flat Allan deviation of a bias instability ``B`` is ``0.664 B``
FLICKER_FACTOR = math.sqrt(2.0 * math.log(2.0) / math.pi)
#: the longest τ by default is the recording's length over this (so at least 8 non-overlapping clusters)
MIN_CLUSTERS = 8
#: a term is resolved where it dominates the model at this many τ values
MIN_DOMINANT = 2
#: fewer τ values than this make no curve to fit three terms to
MIN_TAUS = 4


def octave_m(n_samples: int, max_m: int | None = None) -> np.ndarray:
    """Cluster sizes ``m = 1, 2, 4, …`` (octave-spaced τ = m dt) up to ``max_m`` (default ``n_samples //
    MIN_CLUSTERS``)."""
    top = n_samples // MIN_CLUSTERS if max_m is None else int(max_m)
    if top < 1:
        return np.zeros(0, dtype=np.int64)
    return 2 ** np.arange(int(math.floor(math.log2(top))) + 1, dtype=np.int64)


def overlapping_adev(rate: np.ndarray, rate_hz: float, m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Overlapping Allan deviation (module docstring) of ``rate`` (N,) or (N, k) at ``τ = m / rate_hz``.

    Returns ``(adev, terms)``: ``adev`` (len(m),) or (len(m), k) in the unit of ``rate``, and the number of
    second differences each point sums (``N + 1 − 2m``). Every ``m`` must satisfy ``1 ≤ m ≤ N / 2``."""
    y = np.asarray(rate, dtype=np.float64)
    one = y.ndim == 1
    cols = y.reshape(len(y), -1)
    n = len(cols)
    m = np.asarray(m, dtype=np.int64)
    if len(m) and (m.min() < 1 or 2 * m.max() > n):
        raise ValueError(f"cluster sizes must lie in 1..{n // 2} for {n} samples, got {m.min()}..{m.max()}")
    dt = 1.0 / float(rate_hz)
    k_cols = cols.shape[1]
    out = np.empty((len(m), k_cols))
    terms = n + 1 - 2 * m
    # one row per column, all columns at once (a few numpy calls per τ, whatever the number of axes)
    x = np.zeros((k_cols, n + 1))
    rows = np.ascontiguousarray(cols.T)
    rows -= rows.mean(axis=1, keepdims=True)            # mean removed: the integral keeps its precision
    np.cumsum(rows, axis=1, out=x[:, 1:])
    buf = np.empty((k_cols, n))
    for i, mj in enumerate(m):
        k = int(terms[i])
        d = buf[:, :k]
        np.multiply(x[:, mj:mj + k], -2.0, out=d)       # x_{n+2m} − 2 x_{n+m} + x_n, no temporaries
        d += x[:, 2 * mj:2 * mj + k]
        d += x[:, :k]
        # einsum, not dot: BLAS' threads cost milliseconds per call on a busy machine
        out[i] = np.einsum("ij,ij->i", d, d)
    tau = m * dt
    out = np.sqrt(out / (2.0 * terms[:, None])) * (dt / tau[:, None])
    return (out[:, 0] if one else out), terms


def equivalent_dof(n_samples: int, m: np.ndarray) -> np.ndarray:
    """Equivalent degrees of freedom of the overlapping Allan variance at cluster size ``m`` for white rate noise
    (Howe, Allan, Barnes 1981; NIST SP 1065 table 5), used only to weight the fit."""
    m = np.asarray(m, dtype=np.float64)
    n = float(n_samples)
    edf = (3.0 * (n - 1.0) / (2.0 * m) - 2.0 * (n - 2.0) / n) * 4.0 * m * m / (4.0 * m * m + 5.0)
    return np.maximum(edf, 1.0)


@dataclass(frozen=True)
class AllanAxis:
    """The Allan curve of one axis and its noise figures, SI units (module docstring).

    ``tau_s``, ``adev``: the curve (unit of the rate: rad/s or m/s²). ``white``: N (rad/√s or m/s/√s);
    ``bias_instability``: B (rad/s or m/s²); ``rate_random_walk``: K (rad/s/√s or m/s²/√s); a term the curve does
    not show over its τ range fits as 0. ``adev_min``, ``tau_min_s``: the curve's lowest point (its flat minimum
    divided by :data:`FLICKER_FACTOR` is the graphical bias instability, ``bias_instability_min``)."""

    tau_s: np.ndarray
    adev: np.ndarray
    white: float
    bias_instability: float
    rate_random_walk: float
    adev_min: float
    tau_min_s: float

    @property
    def bias_instability_min(self) -> float:
        return self.adev_min / FLICKER_FACTOR

    def shares(self) -> np.ndarray:
        """(len(tau_s), 3): the share of each term (white, bias instability, rate random walk) in the fitted
        model's variance at each τ of the curve."""
        t = self.tau_s
        parts = np.column_stack([self.white ** 2 / t, np.full_like(t, (FLICKER_FACTOR * self.bias_instability) ** 2),
                                 self.rate_random_walk ** 2 * t / 3.0])
        total = parts.sum(axis=1, keepdims=True)
        return np.divide(parts, total, out=np.zeros_like(parts), where=total > 0)

    @property
    def resolved(self) -> tuple[bool, bool, bool]:
        """Whether the curve shows each term (white, bias instability, rate random walk): it makes at least half
        the model's variance at :data:`MIN_DOMINANT` τ values or more. A term the curve does not show is fitted
        from the others' tails and noise; report it as not resolved over the curve's τ range."""
        return tuple(bool(c) for c in ((self.shares() >= 0.5).sum(axis=0) >= MIN_DOMINANT))

    def model(self, tau_s) -> np.ndarray:
        """The fitted model's Allan deviation at ``tau_s``."""
        t = np.asarray(tau_s, dtype=np.float64)
        return np.sqrt(self.white ** 2 / t + (FLICKER_FACTOR * self.bias_instability) ** 2
                       + self.rate_random_walk ** 2 * t / 3.0)


def fit_noise(tau_s: np.ndarray, adev: np.ndarray, dof: np.ndarray) -> tuple[float, float, float]:
    """``(N, B, K)`` of the three-term model fitted to one axis' curve (weighted, non-negative least squares of
    ``σ²``; the weight of a point is ``√dof / σ²``, the inverse of its relative standard error)."""
    from scipy.optimize import nnls

    t = np.asarray(tau_s, dtype=np.float64)
    var = np.asarray(adev, dtype=np.float64) ** 2
    ok = np.isfinite(var) & (var > 0)
    if ok.sum() < 3:
        return math.nan, math.nan, math.nan
    t, var, w = t[ok], var[ok], np.sqrt(np.asarray(dof, dtype=np.float64)[ok]) / var[ok]
    design = np.column_stack([1.0 / t, np.full_like(t, FLICKER_FACTOR ** 2), t / 3.0])
    coef, _ = nnls(design * w[:, None], var * w)
    return tuple(float(math.sqrt(c)) for c in coef)


def allan_axes(rate: np.ndarray, rate_hz: float, m: np.ndarray | None = None) -> list[AllanAxis]:
    """The curve and figures of every column of ``rate`` (N, k) (a rate series, SI, sensor frame, one static
    stretch without gaps), on octave-spaced τ (:func:`octave_m`) unless ``m`` is given."""
    y = np.asarray(rate, dtype=np.float64).reshape(len(rate), -1)
    m = octave_m(len(y)) if m is None else np.asarray(m, dtype=np.int64)
    if len(m) < MIN_TAUS:
        raise InputError(f"{len(y)} samples give {len(m)} octave τ values; the Allan curve needs at least "
                         f"{MIN_TAUS} (at least {MIN_CLUSTERS * 2 ** (MIN_TAUS - 1)} samples)")
    adev, _ = overlapping_adev(y, rate_hz, m)
    tau = m / float(rate_hz)
    dof = equivalent_dof(len(y), m)
    axes = []
    for j in range(y.shape[1]):
        a = adev[:, j]
        white, bias, rrw = fit_noise(tau, a, dof)
        low = int(np.nanargmin(a)) if np.isfinite(a).any() else 0
        axes.append(AllanAxis(tau_s=tau, adev=a, white=white, bias_instability=bias, rate_random_walk=rrw,
                              adev_min=float(a[low]), tau_min_s=float(tau[low])))
    return axes
