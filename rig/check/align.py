"""Aligning an IMU with an optical reference: time offset, sensor-to-cluster rotation, reference-frame rotation.

- **Time offset**: the angular-speed norm is the same in every frame, so ``|ω_imu|`` and ``|ω_ref|`` (both
  low-passed ~10 Hz, zero phase) are cross-correlated (masked Pearson correlation, by FFT) in two passes: a coarse
  one at :data:`COARSE_RATE_HZ` over every lag at which the two recordings overlap (so clocks that differ by
  minutes, a device clock against a capture that starts at frame 0, need no hint), then a fine one at the full
  rate within ±``max_lag_s`` of the coarse peak, refined by a parabola. The offset is the time to ADD to IMU
  timestamps to put them on the reference clock. Optional linear clock drift from the offsets of successive
  windows.
- **Sensor-to-cluster** ``q_cluster_sensor``: body rates satisfy ``ω_cluster ≈ R·ω_sensor``; Wahba's problem
  solved by SVD over moving samples (optionally with a constant gyro bias term).
- **Reference alignment** ``q_ref_imuref``: the constant earth-frame rotation that takes vectors of an
  estimator's reference frame (``imuref``) into the reference's frame (``ref``: the optical or marker frame, or an
  orientation CSV's), ``q_ref ≈ q_ref_imuref ⊗ q_est`` (full rotation, or heading about z only). The check's JSON
  keeps the key ``q_refomc_refimu`` for it (files written before read back alike).

Each fit carries a quality figure and warnings when poorly determined.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import signal
from scipy.spatial.transform import Rotation

from imurig import quat
from imurig.errors import InputError

LOWPASS_HZ = 10.0
MOVING_RATE_RAD_S = 0.3          # a sample is "moving" above this angular speed
MIN_MOVING_SAMPLES = 50
MIN_OVERLAP_S = 5.0
MIN_PEAK_CORRELATION = 0.3      # below this the speeds do not match at any lag: an error, not a guess
COARSE_RATE_HZ = 20.0            # the coarse search's grid: twice the low-pass, so the peak is within a step
#: the coarse search only takes lags at which the recordings overlap by this share of the shorter one: a short
#: overlap at the edge can correlate well by chance
COARSE_MIN_OVERLAP_SHARE = 0.5
ONE_AXIS_RATIO = 0.05            # second/first singular value below this: rotation about one axis only


# --- quaternion helpers on (N, 4) series -------------------------------------------------------------------

def quat_log(q: np.ndarray) -> np.ndarray:
    """Rotation vectors (..., 3), rad, of unit quaternions (..., 4); the short way round (w ≥ 0)."""
    q = np.asarray(q, dtype=np.float64)
    q = np.where(q[..., :1] < 0, -q, q)
    v = q[..., 1:]
    s = np.linalg.norm(v, axis=-1)
    angle = 2.0 * np.arctan2(s, q[..., 0])
    scale = np.where(s > 1e-12, angle / np.where(s > 1e-12, s, 1.0), 2.0)
    return v * scale[..., None]


def interpolate_quat(t_src: np.ndarray, q_src: np.ndarray, t_dst: np.ndarray) -> np.ndarray:
    """Slerp of a quaternion series ``q_src`` (N, 4) at times ``t_src`` to times ``t_dst`` (M,).

    NaN outside ``[t_src[0], t_src[-1]]`` or where either neighbour is NaN.
    """
    t_src = np.asarray(t_src, dtype=np.float64)
    t_dst = np.asarray(t_dst, dtype=np.float64)
    out = np.full((len(t_dst), 4), np.nan)
    inside = (t_dst >= t_src[0]) & (t_dst <= t_src[-1])
    k = np.clip(np.searchsorted(t_src, t_dst[inside], side="right") - 1, 0, len(t_src) - 2)
    q0, q1 = q_src[k], q_src[k + 1]
    s = ((t_dst[inside] - t_src[k]) / (t_src[k + 1] - t_src[k]))[:, None]
    d = quat.multiply(quat.conjugate(q0), q1)
    out[inside] = quat.normalize(quat.multiply(q0, quat.from_rotvec(s * quat_log(d))))
    return out


def body_rate_from_orientation(t_s: np.ndarray, q_ref_body: np.ndarray) -> np.ndarray:
    """Body-frame angular rate (N, 3), rad/s, by central differences on the manifold:
    ``ω_k = log(q_{k-1}* ⊗ q_{k+1}) / (t_{k+1} − t_{k-1})`` (one-sided at the ends). NaN next to gaps."""
    t = np.asarray(t_s, dtype=np.float64)
    q = np.asarray(q_ref_body, dtype=np.float64)
    out = np.full((len(t), 3), np.nan)
    if len(t) < 3:
        return out
    out[1:-1] = quat_log(quat.multiply(quat.conjugate(q[:-2]), q[2:])) / (t[2:] - t[:-2])[:, None]
    out[0] = quat_log(quat.multiply(quat.conjugate(q[0]), q[1])) / (t[1] - t[0])
    out[-1] = quat_log(quat.multiply(quat.conjugate(q[-2]), q[-1])) / (t[-1] - t[-2])
    return out


def lowpass(x: np.ndarray, rate_hz: float, cutoff_hz: float = LOWPASS_HZ) -> np.ndarray:
    """Zero-phase 2nd-order Butterworth low-pass along axis 0; NaN runs are bridged linearly, then put back."""
    x = np.asarray(x, dtype=np.float64)
    if cutoff_hz >= 0.5 * rate_hz or len(x) < 16:
        return x.copy()
    flat = x.reshape(len(x), -1)
    bad = ~np.isfinite(flat)
    filled = flat.copy()
    idx = np.arange(len(x))
    for c in range(flat.shape[1]):
        ok = ~bad[:, c]
        if ok.sum() < 2:
            return np.full_like(x, np.nan)
        filled[bad[:, c], c] = np.interp(idx[bad[:, c]], idx[ok], flat[ok, c])
    sos = signal.butter(2, cutoff_hz, fs=rate_hz, output="sos")
    y = signal.sosfiltfilt(sos, filled, axis=0)
    y[bad] = np.nan
    return y.reshape(x.shape)


def nominal_rate_hz(t_s: np.ndarray) -> float:
    return float(1.0 / np.median(np.diff(t_s)))


# --- time offset -------------------------------------------------------------------------------------------

@dataclass
class TimeOffset:
    """``offset_s``: time to add to IMU timestamps to put them on the reference clock (at the IMU's first
    sample when there is drift); ``drift_ppm``: IMU clock rate error (reference time gained per IMU second, ppm);
    ``peak_correlation``: Pearson correlation of the speed norms at the peak (1 = perfect)."""

    offset_s: float
    peak_correlation: float
    grid_dt_s: float
    lags_s: np.ndarray
    correlation: np.ndarray
    drift_ppm: float = 0.0
    t0_imu_s: float = 0.0
    warnings: list[str] = field(default_factory=list)

    def to_reference_clock(self, t_imu_s: np.ndarray) -> np.ndarray:
        """IMU timestamps (s) mapped onto the reference clock."""
        t = np.asarray(t_imu_s, dtype=np.float64)
        return t + self.offset_s + self.drift_ppm * 1e-6 * (t - self.t0_imu_s)


def _on_grid(t: np.ndarray, x: np.ndarray, grid: np.ndarray, gap_s: float) -> tuple[np.ndarray, np.ndarray]:
    ok = np.isfinite(x)
    t, x = t[ok], x[ok]
    y = np.interp(grid, t, x) if len(t) > 1 else np.zeros_like(grid)
    valid = (grid >= t[0]) & (grid <= t[-1]) if len(t) > 1 else np.zeros(len(grid), dtype=bool)
    k = np.clip(np.searchsorted(t, grid, side="right") - 1, 0, max(len(t) - 2, 0))
    if len(t) > 1:
        valid &= (t[k + 1] - t[k]) <= gap_s
    return np.where(valid, y, 0.0), valid.astype(np.float64)


def _masked_correlation(a: np.ndarray, ma: np.ndarray, b: np.ndarray, mb: np.ndarray,
                        max_lag: int | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pearson correlation of ``a`` (valid where ``ma``) against ``b`` shifted by every lag, over the samples both
    have (by FFT): ``(lags, r, n)``, ``r[k]`` pairing ``a[i + lags[k]]`` with ``b[i]`` over ``n[k]`` common samples
    (``r`` is NaN where the variance is zero). ``max_lag`` keeps ``|lag| <= max_lag`` only."""
    def corr(x, y):
        return signal.correlate(x, y, mode="full", method="fft")

    lags = signal.correlation_lags(len(a), len(b), mode="full")
    keep = slice(None) if max_lag is None else np.abs(lags) <= max_lag
    n = np.rint(corr(ma, mb)[keep])
    sa, sb = corr(a, mb)[keep], corr(ma, b)[keep]
    saa, sbb = corr(a * a, mb)[keep], corr(ma, b * b)[keep]
    sab = corr(a, b)[keep]
    with np.errstate(invalid="ignore", divide="ignore"):
        nn = np.where(n > 0, n, 1.0)
        cov = sab - sa * sb / nn
        var = (saa - sa * sa / nn) * (sbb - sb * sb / nn)
        r = np.where((n > 1) & (var > 0), cov / np.sqrt(np.where(var > 0, var, 1.0)), np.nan)
    return lags[keep], r, n


def _clock_span(t_imu: np.ndarray, t_ref: np.ndarray) -> str:
    return (f"the IMU clock ({t_imu[0]:.6g}–{t_imu[-1]:.6g} s) and the reference clock "
            f"({t_ref[0]:.6g}–{t_ref[-1]:.6g} s)")


def coarse_time_offset(t_imu_s: np.ndarray, speed_imu_rad_s: np.ndarray, t_ref_s: np.ndarray,
                       speed_ref_rad_s: np.ndarray, min_overlap_s: float = MIN_OVERLAP_S,
                       rate_hz: float = COARSE_RATE_HZ) -> tuple[float, float, np.ndarray, np.ndarray]:
    """The lag of the IMU speed norm against the reference's over the whole overlap of the two recordings, at
    ``rate_hz``: each series on a grid of its own (so clocks any distance apart cost nothing more), every lag at
    which they share ``min_overlap_s`` and :data:`COARSE_MIN_OVERLAP_SHARE` of the shorter one's valid samples.

    Returns ``(offset_s, peak_correlation, offsets_s, correlation)``: the time to add to the IMU clock, within
    one grid step (1 / ``rate_hz``), and the correlation at every candidate offset (NaN where not searched).
    Raises :class:`InputError` when no lag leaves that much overlap.
    """
    t_imu = np.asarray(t_imu_s, dtype=np.float64)
    t_ref = np.asarray(t_ref_s, dtype=np.float64)
    dt = 1.0 / rate_hz
    grid_ref = t_ref[0] + dt * np.arange(int(np.floor((t_ref[-1] - t_ref[0]) / dt)) + 1)
    grid_imu = t_imu[0] + dt * np.arange(int(np.floor((t_imu[-1] - t_imu[0]) / dt)) + 1)
    a, ma = _on_grid(t_ref, np.asarray(speed_ref_rad_s, dtype=np.float64), grid_ref,
                     max(2.5 * np.median(np.diff(t_ref)), 1.5 * dt))
    b, mb = _on_grid(t_imu, np.asarray(speed_imu_rad_s, dtype=np.float64), grid_imu,
                     max(2.5 * np.median(np.diff(t_imu)), 1.5 * dt))
    lags, r, n = _masked_correlation(a, ma, b, mb)
    need = max(min_overlap_s / dt, COARSE_MIN_OVERLAP_SHARE * min(ma.sum(), mb.sum()))
    r = np.where(n >= need, r, np.nan)
    offsets = t_ref[0] - t_imu[0] + lags * dt      # IMU grid sample i meets reference grid sample i + lag
    if not np.isfinite(r).any():
        raise InputError(f"{_clock_span(t_imu, t_ref)}: the recordings are too short to overlap by "
                         f"{need * dt:.3g} s at any time offset; record longer, with motion", param="min_overlap_s")
    i = int(np.nanargmax(r))
    return float(offsets[i]), float(r[i]), offsets, r


def estimate_time_offset(t_imu_s: np.ndarray, speed_imu_rad_s: np.ndarray, t_ref_s: np.ndarray,
                         speed_ref_rad_s: np.ndarray, max_lag_s: float = 2.0,
                         min_overlap_s: float = MIN_OVERLAP_S, coarse: bool = True) -> TimeOffset:
    """Lag of the IMU angular-speed norm against the reference's, by masked Pearson correlation.

    Parameters
    ----------
    t_imu_s, speed_imu_rad_s : (N,) IMU times (IMU clock, s) and low-passed ``|ω|`` (rad/s).
    t_ref_s, speed_ref_rad_s : (M,) reference times (reference clock, s) and low-passed ``|ω|`` (NaN in gaps).
    max_lag_s : the fine search looks within ±max_lag_s of the coarse peak (of 0 without ``coarse``).
    coarse : first search the whole overlap of the two recordings at :data:`COARSE_RATE_HZ`
        (:func:`coarse_time_offset`); False: only the fine search, about the clocks as they are.

    Raises InputError when no lag leaves ``min_overlap_s`` of common valid data, or the speeds match nowhere.
    """
    t_imu = np.asarray(t_imu_s, dtype=np.float64)
    t_ref = np.asarray(t_ref_s, dtype=np.float64)
    speed_imu = np.asarray(speed_imu_rad_s, dtype=np.float64)
    speed_ref = np.asarray(speed_ref_rad_s, dtype=np.float64)
    centre = 0.0
    if coarse:
        centre, r_coarse, _, _ = coarse_time_offset(t_imu, speed_imu, t_ref, speed_ref, min_overlap_s)
        if not r_coarse >= MIN_PEAK_CORRELATION:
            raise InputError(f"no time offset found: the IMU and reference angular speeds do not match at any "
                             f"lag over the whole overlap of the recordings (best correlation {r_coarse:.2f}); "
                             f"are they the same motion?", param="max_lag_s")
    found = _fine_time_offset(t_imu + centre, speed_imu, t_ref, speed_ref, max_lag_s, min_overlap_s)
    found.offset_s += centre
    found.lags_s = found.lags_s + centre
    found.t0_imu_s -= centre
    return found


def _fine_time_offset(t_imu: np.ndarray, speed_imu: np.ndarray, t_ref: np.ndarray, speed_ref: np.ndarray,
                      max_lag_s: float, min_overlap_s: float) -> TimeOffset:
    """The search within ±``max_lag_s`` on one grid at the finer of the two rates, refined by a parabola."""
    dt = min(float(np.median(np.diff(t_imu))), float(np.median(np.diff(t_ref))))
    lo = min(t_imu[0], t_ref[0])
    hi = max(t_imu[-1], t_ref[-1])
    if hi - lo > 1e7 * dt:
        raise InputError(f"{_clock_span(t_imu, t_ref)} do not overlap; put them on a common time base")
    grid = lo + dt * np.arange(int(np.floor((hi - lo) / dt)) + 1)
    a, ma = _on_grid(t_ref, speed_ref, grid, 2.5 * np.median(np.diff(t_ref)))
    b, mb = _on_grid(t_imu, speed_imu, grid, 2.5 * np.median(np.diff(t_imu)))
    lags, r, n = _masked_correlation(a, ma, b, mb, int(np.ceil(max_lag_s / dt)))
    enough = n >= min_overlap_s / dt
    if not enough.any():
        raise InputError(f"{_clock_span(t_imu, t_ref)} do not overlap by {min_overlap_s:g} s within "
                         f"±{max_lag_s:g} s of lag; put them on a common time base (or raise max_lag_s)",
                         param="max_lag_s")
    r = np.where(enough & np.isfinite(r), r, -np.inf)
    i = int(np.argmax(r))
    frac = 0.0
    if 0 < i < len(r) - 1 and np.isfinite(r[i - 1]) and np.isfinite(r[i + 1]):
        den = r[i - 1] - 2.0 * r[i] + r[i + 1]
        if den < 0:
            frac = float(np.clip(0.5 * (r[i - 1] - r[i + 1]) / den, -0.5, 0.5))
    offset = (lags[i] + frac) * dt
    if not np.isfinite(r[i]) or r[i] < MIN_PEAK_CORRELATION:
        raise InputError(f"no time offset found within ±{max_lag_s:g} s: the IMU and reference angular speeds do "
                         f"not match at any lag (best correlation {r[i]:.2f}); {_clock_span(t_imu, t_ref)} "
                         f"may differ by more: shift the IMU times by a coarse offset first, or raise max_lag_s",
                         param="max_lag_s")
    warnings = []
    if r[i] < 0.7:
        warnings.append(f"time offset poorly determined: peak correlation {r[i]:.2f} of the angular speeds")
    if abs(lags[i]) >= np.ceil(max_lag_s / dt) - 1:
        warnings.append(f"time offset at the edge of the search range (±{max_lag_s:g} s); raise max_lag_s")
    r_out = np.where(np.isfinite(r), r, np.nan)
    return TimeOffset(float(offset), float(r[i]), dt, lags * dt, r_out, t0_imu_s=float(t_imu[0]),
                      warnings=warnings)


def estimate_time_offset_with_drift(t_imu_s, speed_imu_rad_s, t_ref_s, speed_ref_rad_s, max_lag_s: float = 2.0,
                                    window_s: float = 20.0) -> TimeOffset:
    """As :func:`estimate_time_offset`, plus a linear clock drift fitted to the offsets of ``window_s`` windows."""
    whole = estimate_time_offset(t_imu_s, speed_imu_rad_s, t_ref_s, speed_ref_rad_s, max_lag_s)
    t_imu = np.asarray(t_imu_s, dtype=np.float64)
    starts = np.arange(t_imu[0], t_imu[-1] - window_s + 1e-9, window_s / 2)
    mids, offsets = [], []
    for s in starts:
        sel = (t_imu >= s) & (t_imu < s + window_s)
        try:
            w = estimate_time_offset(t_imu[sel] + whole.offset_s, speed_imu_rad_s[sel], t_ref_s, speed_ref_rad_s,
                                     max_lag_s=0.25, min_overlap_s=0.5 * window_s, coarse=False)
        except InputError:
            continue
        if w.peak_correlation > 0.8:
            mids.append(s + 0.5 * window_s - t_imu[0])
            offsets.append(whole.offset_s + w.offset_s)
    if len(mids) < 3:
        whole.warnings.append("clock drift not estimated: fewer than 3 windows with a clear correlation peak")
        return whole
    # Theil-Sen line: windows that straddle the start or end of the motion can be off by a few ms.
    from scipy.stats import theilslopes

    slope, intercept = theilslopes(offsets, mids)[:2]
    whole.offset_s = float(intercept)
    whole.drift_ppm = float(slope * 1e6)
    return whole


# --- sensor-to-cluster rotation ----------------------------------------------------------------------------

@dataclass
class MountFit:
    """``q_cluster_sensor`` with ``singular_values`` (descending, of ``Σ ω_c ω_sᵀ``, normalised to the first),
    ``residual_rms_rad_s`` of ``ω_c − R(ω_s − b)``, the moving samples used, the gyro bias when fitted."""

    q_cluster_sensor: np.ndarray
    singular_values: np.ndarray
    residual_rms_rad_s: float
    n_samples: int
    bias_rad_s: np.ndarray | None = None
    warnings: list[str] = field(default_factory=list)


def wahba_rotation(b: np.ndarray) -> np.ndarray:
    """The rotation matrix R maximising ``trace(Rᵀ B)`` for ``B = Σ v_target v_sourceᵀ`` (SVD, det fix)."""
    u, _, vt = np.linalg.svd(b)
    d = np.sign(np.linalg.det(u) * np.linalg.det(vt))
    return u @ np.diag([1.0, 1.0, d]) @ vt


def sensor_to_cluster(omega_sensor_rad_s: np.ndarray, omega_cluster_rad_s: np.ndarray,
                      moving: np.ndarray | None = None, with_bias: bool = False) -> MountFit:
    """Fit ``ω_cluster ≈ R·(ω_sensor − b)`` ((N, 3) each, rad/s, at common times) over the moving samples.

    ``moving`` defaults to samples where both speeds exceed :data:`MOVING_RATE_RAD_S`. With ``with_bias`` the
    centred rates give R and ``b = mean(ω_s) − Rᵀ mean(ω_c)``. Raises InputError when there is too little motion.
    """
    ws = np.asarray(omega_sensor_rad_s, dtype=np.float64)
    wc = np.asarray(omega_cluster_rad_s, dtype=np.float64)
    ok = np.isfinite(ws).all(axis=1) & np.isfinite(wc).all(axis=1)
    if moving is None:
        with np.errstate(invalid="ignore"):
            moving = (np.linalg.norm(ws, axis=1) > MOVING_RATE_RAD_S) & (np.linalg.norm(wc, axis=1) > MOVING_RATE_RAD_S)
    use = ok & np.asarray(moving, dtype=bool)
    if use.sum() < MIN_MOVING_SAMPLES:
        raise InputError(f"no motion to align on: {int(use.sum())} samples turn faster than "
                         f"{MOVING_RATE_RAD_S:g} rad/s with both IMU and reference valid (need "
                         f"{MIN_MOVING_SAMPLES}); record the sensor turning about several axes")
    s, c = ws[use], wc[use]
    bias = None
    if with_bias:
        s_mean, c_mean = s.mean(axis=0), c.mean(axis=0)
        r = wahba_rotation((c - c_mean).T @ (s - s_mean))
        bias = s_mean - r.T @ c_mean
        s = s - bias
    else:
        r = wahba_rotation(c.T @ s)
    sv = np.linalg.svd(c.T @ s, compute_uv=False)
    sv = sv / sv[0]
    residual = float(np.sqrt(np.mean(np.sum((c - s @ r.T) ** 2, axis=1))))
    warnings = []
    if sv[1] < ONE_AXIS_RATIO:
        warnings.append(f"sensor-to-cluster rotation poorly determined: the motion turns about one axis only "
                        f"(singular values {sv[0]:.2f}, {sv[1]:.3f}, {sv[2]:.3f}); turn about a second axis")
    q = Rotation.from_matrix(r).as_quat(scalar_first=True)
    return MountFit(q, sv, residual, int(use.sum()), bias, warnings)


# --- reference alignment ------------------------------------------------------------------------------------

@dataclass
class ReferenceAlignment:
    """``q_ref_imuref`` (the estimator's reference frame into the reference's) with ``q_ref ≈ q_ref_imuref ⊗
    q_est``; ``spread_deg``: RMS angle of the
    per-sample rotations about it (a constant offset has none); ``mode``: ``full``, ``heading`` or ``start``."""

    q_ref_imuref: np.ndarray
    spread_deg: float
    n_samples: int
    mode: str
    warnings: list[str] = field(default_factory=list)

    @property
    def angle_deg(self) -> float:
        return float(np.degrees(quat.angle_between_rad(quat.IDENTITY, self.q_ref_imuref)))


def fit_reference_alignment(q_est: np.ndarray, q_ref: np.ndarray, mask: np.ndarray | None = None,
                            heading_only: bool = False) -> ReferenceAlignment:
    """The constant earth-frame rotation ``A`` with ``q_ref ≈ A ⊗ q_est`` over ``mask`` ((N, 4) each).

    Full: the chordal mean rotation of ``q_ref ⊗ q_est⁻¹``; heading only: the circular mean of their angle about z.
    """
    d = quat.multiply(q_ref, quat.conjugate(q_est))
    ok = np.isfinite(d).all(axis=1)
    if mask is not None:
        ok &= np.asarray(mask, dtype=bool)
    if ok.sum() < 1:
        raise InputError("no sample where both the estimate and the reference are valid to align them on")
    d = quat.normalize(d[ok])
    if heading_only:
        psi = 2.0 * np.arctan2(d[:, 3], d[:, 0])
        mean = float(np.arctan2(np.sin(psi).mean(), np.cos(psi).mean()))
        a = np.array([np.cos(mean / 2), 0.0, 0.0, np.sin(mean / 2)])
        resid = np.angle(np.exp(1j * (psi - mean)))
        spread = float(np.degrees(np.sqrt(np.mean(resid ** 2))))
    else:
        a = Rotation.from_quat(d, scalar_first=True).mean().as_quat(scalar_first=True)
        spread = float(np.degrees(np.sqrt(np.mean(quat.angle_between_rad(a, d) ** 2))))
    warnings = []
    if spread > 5.0:
        warnings.append(f"reference alignment poorly determined: the estimate and reference differ by a "
                        f"rotation that varies ({spread:.1f}° RMS about the constant fit)")
    return ReferenceAlignment(a, spread, int(ok.sum()), "heading" if heading_only else "full", warnings)
