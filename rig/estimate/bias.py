"""Gyroscope bias: from a rest phase found in the data, from a rest window the user names, given, or none.

A sample window of at least ``min_rest_s`` is *rest* when the mean of ``|ω|`` over it is below
``max_rate_rad_s`` and every axis' standard deviation is below ``max_std_rad_s``. The first rest phase is the
first run of overlapping rest windows; the bias is the mean rate over it (rad/s, sensor frame).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from imurig.errors import InputError

MIN_REST_S = 1.0
MAX_REST_RATE_RAD_S = 0.1     # mean |ω| at rest (≈ 5.7 °/s: room for a poor MEMS bias)
MAX_REST_STD_RAD_S = 0.02     # per-axis spread at rest (≈ 1.1 °/s)
#: a rest window the user names may exceed the rest thresholds by this factor (a noisier sensor than the
#: automatic search expects); beyond it the sensor moves there and its mean rate is no bias
WINDOW_MARGIN = 2.0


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


def window_spread(x: np.ndarray, n: int) -> np.ndarray:
    """Max per-axis standard deviation over every window of ``n`` consecutive rows of ``x`` (N, k), by prefix
    sums: (N - n + 1,)."""
    c1 = np.concatenate([np.zeros((1, x.shape[1])), np.cumsum(x, axis=0)])
    c2 = np.concatenate([np.zeros((1, x.shape[1])), np.cumsum(x * x, axis=0)])
    mean = (c1[n:] - c1[:-n]) / n
    var = (c2[n:] - c2[:-n]) / n - mean * mean
    return np.sqrt(np.maximum(var, 0.0)).max(axis=1)


def window_mean_norm(x: np.ndarray, n: int) -> np.ndarray:
    """Mean row norm over every window of ``n`` consecutive rows of ``x`` (N, k), by prefix sums: (N - n + 1,)."""
    c_norm = np.concatenate([[0.0], np.cumsum(np.linalg.norm(x, axis=1))])
    return (c_norm[n:] - c_norm[:-n]) / n


def _window_stats(gyro: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Mean |ω| and max per-axis std over every window of ``n`` consecutive rows."""
    return window_mean_norm(gyro, n), window_spread(gyro, n)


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
    """Bias = mean rate over ``t0_s ≤ t ≤ t1_s`` (a rest the user knows of).

    Raises :class:`InputError` naming the window when it holds fewer than 2 samples, or when the sensor moves in
    it: mean ``|ω|`` or an axis' spread beyond :data:`WINDOW_MARGIN` times the rest thresholds (the mean rate of a
    motion is no bias: it would tilt every later orientation)."""
    t = np.asarray(t_s, dtype=np.float64)
    rows = np.flatnonzero((t >= t0_s) & (t <= t1_s))
    if len(rows) < 2:
        raise InputError(f"rest window {t0_s}-{t1_s} s holds {len(rows)} samples; the data spans "
                         f"{t[0]:.3f}-{t[-1]:.3f} s", param="bias")
    found = _from_rows(t_s, gyro_rad_s, int(rows[0]), int(rows[-1]) + 1, source="window")
    g = np.asarray(gyro_rad_s, dtype=np.float64)[rows]
    g = g[np.isfinite(g).all(axis=1)]
    mean_rate = float(np.linalg.norm(g, axis=1).mean()) if len(g) else float("nan")
    spread = max(found.std_rad_s)
    if not (mean_rate <= WINDOW_MARGIN * MAX_REST_RATE_RAD_S and spread <= WINDOW_MARGIN * MAX_REST_STD_RAD_S):
        raise InputError(f"rest window {t0_s:g}-{t1_s:g} s: the sensor moves there (mean |ω| {mean_rate:.3g} rad/s, "
                         f"spread {spread:.3g} rad/s; at rest below {WINDOW_MARGIN * MAX_REST_RATE_RAD_S:g} and "
                         f"{WINDOW_MARGIN * MAX_REST_STD_RAD_S:g}); give a window where it is still, or auto to "
                         f"find one", param="bias")
    return found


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


# ----------------------------------------------------------------------------------------------------------------
# Online (causal) bias: found from rest as the samples come, for live and replay.

#: length of the windows the online tracker judges rest by (s): the same criterion as :func:`find_rest`
REST_WINDOW_S = MIN_REST_S
#: a window counts only if its samples span at least this share of it (a gap inside makes it no evidence)
MIN_WINDOW_SPAN = 0.75
#: what :meth:`OnlineBias.describe` says (and a sensor's status shows) before its first rest
SEARCHING = "auto: searching for rest"
#: changes of the online bias smaller than this (rad/s, ≈ 0.06 °/s) are not reported as new
REPORT_CHANGE_RAD_S = 1e-3


@dataclass(frozen=True)
class BiasChange:
    """The online bias moved: from sample time ``t_s`` on it is ``bias_rad_s``, the mean rate over the rest phase
    ``rest_start_s``–``rest_end_s`` (``samples`` samples)."""

    t_s: float
    bias_rad_s: tuple[float, float, float]
    rest_start_s: float
    rest_end_s: float
    samples: int

    def summary(self) -> str:
        b = ", ".join(f"{x:+.4f}" for x in self.bias_rad_s)
        return (f"bias [{b}] rad/s from rest at device time {self.rest_start_s:.2f}-{self.rest_end_s:.2f} s "
                f"({self.samples} samples)")


class OnlineBias:
    """Gyro bias found from rest while streaming: causal, so live and replay can use it (and its batch twin is the
    same object fed the whole block at once: :func:`online_bias`).

    Time is cut into windows of ``window_s`` from the first sample. When a window closes (the first sample of a later
    window arrives), it is *rest* if its samples span ≥ ``MIN_WINDOW_SPAN`` of it, their mean ``|ω|`` is below
    ``max_rate_rad_s`` and every axis' spread below ``max_std_rad_s`` (the criterion of :func:`find_rest`). Rest
    windows in a row form a rest phase; while it lasts, the bias is the mean rate over it so far, and it is held
    when the sensor moves again. Before the first rest the bias is zero (``found`` False). Each sample is corrected
    by the bias known when it arrived. Significant changes are listed in :attr:`changes`. Rates rad/s, sensor frame.
    """

    def __init__(self, window_s: float = REST_WINDOW_S, max_rate_rad_s: float = MAX_REST_RATE_RAD_S,
                 max_std_rad_s: float = MAX_REST_STD_RAD_S) -> None:
        self.window_s = window_s
        self.max_rate_rad_s = max_rate_rad_s
        self.max_std_rad_s = max_std_rad_s
        self.bias_rad_s = np.zeros(3)
        self.found = False
        self.changes: list[BiasChange] = []
        self._origin: float | None = None
        self._bin: int | None = None
        self._acc = np.zeros(9)        # n, sum|ω|, Σω (3), Σω² (3), then t of the window's first and last sample
        self._t_span = [0.0, 0.0]
        self._run = np.zeros(7)        # n, Σω (3), then the rest phase's start and end times and its last window
        self._run_window: int | None = None
        self._reported = np.full(3, np.nan)
        self._words: tuple[np.ndarray, str] | None = None     # (the bias it describes, describe()'s words)

    def update(self, t_s: np.ndarray, gyro_rad_s: np.ndarray) -> np.ndarray:
        """Bias (n, 3) rad/s for each of ``n`` kept samples (times increasing, s; raw rates rad/s)."""
        t = np.asarray(t_s, dtype=np.float64)
        g = np.asarray(gyro_rad_s, dtype=np.float64).reshape(-1, 3)
        out = np.empty((len(t), 3))
        if not len(t):
            return out
        if self._origin is None:
            self._origin = float(t[0])
        first = math.floor((float(t[0]) - self._origin) / self.window_s)
        last = math.floor((float(t[-1]) - self._origin) / self.window_s)
        if first == last:                # the usual read: inside one window (times increase)
            bins, starts, ends = (first,), [0], [len(t)]
        else:
            bins = np.floor((t - self._origin) / self.window_s).astype(np.int64)
            cuts = (np.flatnonzero(bins[1:] != bins[:-1]) + 1).tolist()
            starts, ends = [0, *cuts], [*cuts, len(t)]
        norms = np.sqrt(np.einsum("ij,ij->i", g, g))
        for a, b in zip(starts, ends):
            k = int(bins[a])
            if self._bin is not None and k != self._bin:
                self._close(float(t[a]))
            if self._bin != k:
                self._bin = k
                self._acc[:] = 0.0
                self._t_span[0] = float(t[a])
            out[a:b] = self.bias_rad_s
            seg = g[a:b]
            acc = self._acc
            acc[0] += b - a
            acc[1] += norms[a:b].sum()
            acc[2:5] += seg.sum(axis=0)
            acc[5:8] += (seg * seg).sum(axis=0)
            self._t_span[1] = float(t[b - 1])
        return out

    def _close(self, t_next_s: float) -> None:
        """The current window is complete: extend or end the rest phase, and move the bias."""
        n = self._acc[0]
        span = self._t_span[1] - self._t_span[0]
        rest = False
        if n >= 2 and span >= MIN_WINDOW_SPAN * self.window_s:
            mean = self._acc[2:5] / n
            std = np.sqrt(np.maximum(self._acc[5:8] / n - mean * mean, 0.0))
            rest = self._acc[1] / n < self.max_rate_rad_s and std.max() < self.max_std_rad_s
        if not rest:
            self._run_window = None
            return
        run = self._run
        if self._run_window is None or self._bin != self._run_window + 1:
            run[:] = 0.0
            run[4] = self._t_span[0]
        run[0] += n
        run[1:4] += self._acc[2:5]
        run[5] = self._t_span[1]
        self._run_window = self._bin
        self.bias_rad_s = run[1:4] / run[0]
        self.found = True
        if not np.all(np.abs(self.bias_rad_s - self._reported) <= REPORT_CHANGE_RAD_S):
            self._reported = self.bias_rad_s.copy()
            self.changes.append(BiasChange(t_next_s, tuple(float(x) for x in self.bias_rad_s), float(run[4]),
                                           float(run[5]), int(run[0])))

    def describe(self) -> str:
        """The bias state for a HUD: searching (:data:`SEARCHING`), or the value and the rest it came from."""
        if not self.found:
            return SEARCHING
        if self._words is None or self._words[0] is not self.bias_rad_s:     # said once per bias (a HUD asks often)
            b = " ".join(f"{x:+.4f}" for x in self.bias_rad_s)
            self._words = (self.bias_rad_s, f"auto [{b}] rad/s")
        return self._words[1]


def online_bias(t_s: np.ndarray, gyro_rad_s: np.ndarray, **kwargs) -> tuple[np.ndarray, OnlineBias]:
    """The batch twin of :class:`OnlineBias`: the bias (N, 3) rad/s each kept sample gets when streamed, and the
    tracker (its :attr:`OnlineBias.changes`)."""
    tracker = OnlineBias(**kwargs)
    return tracker.update(t_s, gyro_rad_s), tracker


@dataclass(frozen=True)
class BiasSpec:
    """How a pipeline removes gyro bias: ``none``; ``fixed`` (``value_rad_s``, sensor frame); ``auto`` (online from
    rest, :class:`OnlineBias`: causal, what live and replay do); ``rest`` (the first rest phase of the whole data,
    applied from the start: offline only, it looks ahead); ``window`` (the mean over ``window_s`` = (t0, t1) s)."""

    kind: str = "none"
    value_rad_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    window_s: tuple[float, float] | None = None

    KINDS = ("none", "fixed", "auto", "rest", "window")

    @classmethod
    def parse(cls, spec: str, offline: bool) -> "BiasSpec":
        """``none``, ``auto``, ``online``, ``X,Y,Z`` (rad/s) or ``rest:T0,T1`` (s). ``auto`` is the best the caller
        can do: offline (``offline=True``) the first rest phase of the whole data, else online from rest."""
        text = spec.strip()
        if text == "none":
            return cls("none")
        if text == "online" or (text == "auto" and not offline):
            return cls("auto")
        if text == "auto":
            return cls("rest")
        try:
            if text.startswith("rest:"):
                t0, t1 = (float(v) for v in text[5:].split(","))
                if not offline:
                    raise ValueError
                return cls("window", window_s=(t0, t1))
            values = tuple(float(v) for v in text.split(","))
        except ValueError:
            values = ()
        if len(values) != 3 or not all(np.isfinite(values)):
            offline_forms = ", rest:T0,T1 in s" if offline else ""
            raise InputError(f"bias takes none, auto, online, X,Y,Z in rad/s (e.g. 0.01,0,-0.02){offline_forms}; "
                             f"got {spec!r}", param="bias")
        return cls("fixed", value_rad_s=values)

    def resolve(self, t_s: np.ndarray, gyro_rad_s: np.ndarray) -> tuple[np.ndarray, str]:
        """For a whole block: the bias (3,) or, for ``auto``, (N, 3) per kept sample, and a one-line summary."""
        if self.kind == "none":
            return np.zeros(3), "bias none"
        if self.kind == "fixed":
            return np.array(self.value_rad_s), BiasEstimate(np.array(self.value_rad_s), "given").summary()
        if self.kind == "auto":
            series, tracker = online_bias(t_s, gyro_rad_s)
            first = tracker.changes[0].summary() if tracker.changes else "no rest found (bias 0)"
            return series, f"bias online: {first}" + (f", then {len(tracker.changes) - 1} updates"
                                                        if len(tracker.changes) > 1 else "")
        found = (estimate_bias(t_s, gyro_rad_s) if self.kind == "rest" else
                 bias_from_window(t_s, gyro_rad_s, *self.window_s))
        return found.bias_rad_s, found.summary()
