"""Gyroscope bias: from a rest phase found in the data, from a rest window the user names, given, or none.

A sample window of at least ``min_rest_s`` is *rest* when the mean of ``|ω|`` over it is below
``max_rate_rad_s`` and every axis' standard deviation is below ``max_std_rad_s``. The first rest phase is the
first run of overlapping rest windows; the bias is the mean rate over it (rad/s, sensor frame).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from imurig.errors import InputError

MIN_REST_S = 1.0
MAX_REST_RATE_RAD_S = 0.1     # mean |ω| at rest (≈ 5.7 °/s: room for a poor MEMS bias)
MAX_REST_STD_RAD_S = 0.02     # per-axis spread at rest (≈ 1.1 °/s)


@dataclass(frozen=True)
class BiasEstimate:
    """A gyro bias and where it came from. ``source``: ``"rest"`` (found), ``"window"`` (user window),
    ``"given"``, ``"none"``. ``t_start_s``/``t_end_s``/``samples``/``std_rad_s`` describe the rest used."""

    bias_rad_s: np.ndarray
    source: str
    t_start_s: float = float("nan")
    t_end_s: float = float("nan")
    samples: int = 0
    std_rad_s: tuple[float, float, float] = (float("nan"),) * 3

    def summary(self) -> str:
        b = ", ".join(f"{x:.4g}" for x in self.bias_rad_s)
        if self.source in ("rest", "window"):
            return (f"bias [{b}] rad/s from {'rest' if self.source == 'rest' else 'the given window'} "
                    f"{self.t_start_s:.3f}-{self.t_end_s:.3f} s ({self.samples} samples, "
                    f"spread {max(self.std_rad_s):.3g} rad/s)")
        return f"bias [{b}] rad/s ({self.source})"


def _window_stats(gyro: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Mean |ω| and max per-axis std over every window of ``n`` consecutive rows (prefix sums)."""
    norm = np.linalg.norm(gyro, axis=1)
    c_norm = np.concatenate([[0.0], np.cumsum(norm)])
    c1 = np.concatenate([np.zeros((1, 3)), np.cumsum(gyro, axis=0)])
    c2 = np.concatenate([np.zeros((1, 3)), np.cumsum(gyro * gyro, axis=0)])
    mean_norm = (c_norm[n:] - c_norm[:-n]) / n
    mean = (c1[n:] - c1[:-n]) / n
    var = (c2[n:] - c2[:-n]) / n - mean * mean
    return mean_norm, np.sqrt(np.maximum(var, 0.0)).max(axis=1)


def find_rest(t_s: np.ndarray, gyro_rad_s: np.ndarray, *, min_rest_s: float = MIN_REST_S,
              max_rate_rad_s: float = MAX_REST_RATE_RAD_S,
              max_std_rad_s: float = MAX_REST_STD_RAD_S) -> tuple[int, int] | None:
    """Rows ``[start, stop)`` of the first rest phase (≥ ``min_rest_s``), or None when there is none."""
    t = np.asarray(t_s, dtype=np.float64)
    g = np.asarray(gyro_rad_s, dtype=np.float64)
    if len(t) < 2:
        return None
    dt = float(np.median(np.diff(t)))
    n = max(2, int(np.ceil(min_rest_s / dt)) + 1)
    if len(t) < n:
        return None
    finite = np.isfinite(g).all(axis=1)
    g = np.where(finite[:, None], g, 1e6)   # a non-finite row is never rest
    mean_norm, spread = _window_stats(g, n)
    rest = (mean_norm < max_rate_rad_s) & (spread < max_std_rad_s)
    # the window must really span min_rest_s of clock (no gap inside)
    rest &= (t[n - 1:] - t[:len(t) - n + 1]) <= (n - 1) * dt * 1.5
    hits = np.flatnonzero(rest)
    if not len(hits):
        return None
    first = int(hits[0])
    breaks = np.flatnonzero(np.diff(hits) > 1)
    last = int(hits[breaks[0]]) if len(breaks) else int(hits[-1])
    return first, last + n


def estimate_bias(t_s: np.ndarray, gyro_rad_s: np.ndarray, **thresholds) -> BiasEstimate:
    """Bias (rad/s, sensor frame) = mean rate over the first rest phase (see :func:`find_rest`).

    Raises :class:`InputError` when the data has no rest of ``min_rest_s``, saying how to give the bias instead.
    """
    found = find_rest(t_s, gyro_rad_s, **thresholds)
    if found is None:
        limits = {"min_rest_s": MIN_REST_S, "max_rate_rad_s": MAX_REST_RATE_RAD_S,
                  "max_std_rad_s": MAX_REST_STD_RAD_S, **thresholds}
        raise InputError(f"no rest phase of {limits['min_rest_s']} s found (mean |ω| < "
                         f"{limits['max_rate_rad_s']} rad/s and spread < {limits['max_std_rad_s']} rad/s); "
                         f"give the bias as X,Y,Z in rad/s, a rest window rest:T0,T1 in s, or none")
    return _from_rows(t_s, gyro_rad_s, *found, source="rest")


def bias_from_window(t_s: np.ndarray, gyro_rad_s: np.ndarray, t0_s: float, t1_s: float) -> BiasEstimate:
    """Bias = mean rate over ``t0_s ≤ t ≤ t1_s`` (a rest the user knows of)."""
    t = np.asarray(t_s, dtype=np.float64)
    rows = np.flatnonzero((t >= t0_s) & (t <= t1_s))
    if len(rows) < 2:
        raise InputError(f"rest window {t0_s}-{t1_s} s holds {len(rows)} samples; the data spans "
                         f"{t[0]:.3f}-{t[-1]:.3f} s")
    return _from_rows(t_s, gyro_rad_s, int(rows[0]), int(rows[-1]) + 1, source="window")


def _from_rows(t_s, gyro_rad_s, start: int, stop: int, source: str) -> BiasEstimate:
    g = np.asarray(gyro_rad_s, dtype=np.float64)[start:stop]
    g = g[np.isfinite(g).all(axis=1)]
    t = np.asarray(t_s, dtype=np.float64)
    return BiasEstimate(bias_rad_s=g.mean(axis=0), source=source, t_start_s=float(t[start]),
                        t_end_s=float(t[stop - 1]), samples=len(g),
                        std_rad_s=tuple(float(s) for s in g.std(axis=0)))


def resolve_bias(spec: str, t_s: np.ndarray, gyro_rad_s: np.ndarray, option: str = "--bias") -> BiasEstimate:
    """Parse a bias option: ``auto`` (first rest phase), ``none``, ``X,Y,Z`` (rad/s) or ``rest:T0,T1`` (s)."""
    spec = spec.strip()
    if spec == "none":
        return BiasEstimate(np.zeros(3), "none")
    if spec == "auto":
        return estimate_bias(t_s, gyro_rad_s)
    try:
        if spec.startswith("rest:"):
            t0, t1 = (float(v) for v in spec[5:].split(","))
            return bias_from_window(t_s, gyro_rad_s, t0, t1)
        values = [float(v) for v in spec.split(",")]
    except ValueError:
        values = []
    if len(values) != 3:
        raise InputError(f"{option} takes auto, none, X,Y,Z in rad/s (e.g. 0.01,0,-0.02) or rest:T0,T1 in s, "
                         f"got {spec!r}")
    return BiasEstimate(np.array(values), "given")
