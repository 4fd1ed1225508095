"""Live alignment of one sensor to its optical reference: the mount (sensor -> cluster), the world (the estimator's
earth frame -> the mocap lab) and what is left of the clock offset between the two host-clock time lines, and the
error of each new orientation against the reference (``imurig live --reference``).

The mount comes from a previous ``imurig check`` (``--from-check``: its ``q_cluster_sensor``) or is estimated
online from the motion seen so far by the check's own steps (:func:`imurig.rig.check.align.sensor_to_cluster` on
the two angular velocities, :func:`imurig.rig.check.align.fit_reference_alignment` for the world) and refitted
every :data:`REFIT_S` s on the growing buffer. The sensor's angular velocity is the estimate's own
(differentiated orientations: the gyro with the bias removed), so the stream needs no second copy of its samples.
A ``tare`` sets the world from the newest pair and keeps it.
"""
from __future__ import annotations

import math
from collections import deque
from typing import Callable

import numpy as np

from imurig import quat
from imurig.errors import InputError
from imurig.rig.check import align, metrics

#: seconds between refits of an online alignment
REFIT_S = 2.0
#: seconds of motion before the first online fit
FIRST_FIT_S = 3.0
#: seconds of IMU history kept for the fits
KEEP_S = 60.0
#: the world is refitted over this many newest seconds (a filter's heading drifts)
WORLD_S = 20.0
#: the clock offset between the two host-clock time lines is searched within ±this (s)
MAX_LAG_S = 0.25


class LiveAlignment:
    """One sensor's alignment to its :class:`~imurig.rig.check.reference_stream.BodyTrack`, and its error.

    Used as the stream's ``SensorSetup.reference``: :meth:`error_rad` takes the sensor's device times since its
    first sample and the new orientations ``q_est`` (N, 4); ``to_host`` maps device times (s) to host times (s)
    and ``t_first`` gives the sensor's first device time (both known once the stream runs: :meth:`bind`).
    ``kind``: total, heading or inclination; ``lab_up`` the mocap's up axis.
    """

    def __init__(self, track, kind: str = "total", lab_up: str = "z", q_cluster_sensor=None,
                 source: str = "online") -> None:
        self.track = track
        self.kind = kind
        self.lab_up = lab_up
        self.mount_source = source if q_cluster_sensor is not None else "online"
        self.q_cluster_sensor = None if q_cluster_sensor is None else quat.normalize(np.asarray(q_cluster_sensor,
                                                                                                dtype=float))
        self.q_lab_estimate: np.ndarray | None = None
        self.world_source = ""
        self.offset_s = 0.0                # added to the IMU's host times to meet the reference's
        self.mount_sigma_deg = math.nan
        self.world_spread_deg = math.nan
        self.motion_s = 0.0
        self.warnings: list[str] = []
        self.to_host: Callable[[np.ndarray], np.ndarray] | None = None
        self.t_first: Callable[[], float | None] = lambda: None
        self._t: deque = deque()
        self._q: deque = deque()
        self._next_fit = -math.inf
        self.last_error_rad = math.nan

    def bind(self, to_host: Callable[[np.ndarray], np.ndarray], t_first: Callable[[], float | None]) -> None:
        self.to_host, self.t_first = to_host, t_first

    @property
    def ready(self) -> bool:
        return self.q_cluster_sensor is not None and self.q_lab_estimate is not None

    # ------------------------------------------------------------------ the stream's reference
    def host_times(self, t_rel_s: np.ndarray) -> np.ndarray:
        t0 = self.t_first()
        if self.to_host is None or t0 is None:
            return np.full(len(t_rel_s), np.nan)
        return np.asarray(self.to_host(np.asarray(t_rel_s, dtype=np.float64) + t0), dtype=np.float64)

    def q_lab_sensor_at(self, t_host_s: np.ndarray) -> np.ndarray:
        """The sensor's reference orientation in the lab (N, 4) at IMU host times (NaN without a mount)."""
        if self.q_cluster_sensor is None:
            return np.full((len(t_host_s), 4), np.nan)
        return quat.multiply(self.track.q_at(np.asarray(t_host_s) + self.offset_s), self.q_cluster_sensor)

    def __call__(self, t_rel_s: np.ndarray) -> np.ndarray:
        """The reference in the estimator's frame (NaN until aligned)."""
        q = self.q_lab_sensor_at(self.host_times(t_rel_s))
        if self.q_lab_estimate is None:
            return np.full_like(q, np.nan)
        return quat.multiply(quat.conjugate(self.q_lab_estimate), q)

    def error_rad(self, t_rel_s: np.ndarray, q_est: np.ndarray) -> np.ndarray:
        """The error (N,) rad of new orientations ``q_est`` (the estimator's frame) against the reference; NaN
        where the reference has no frame or before an alignment is known. Keeps the pair for the fits."""
        t_host = self.host_times(t_rel_s)
        t0 = self.t_first()
        self._t.extend((np.asarray(t_rel_s, dtype=np.float64) + (t0 if t0 is not None else math.nan)).tolist())
        self._q.extend(np.asarray(q_est, dtype=np.float64))
        while self._t and self._t[-1] - self._t[0] > KEEP_S:
            self._t.popleft()
            self._q.popleft()
        if not self.ready:
            return np.full(len(q_est), np.nan)
        q_ref = self.q_lab_sensor_at(t_host)
        q_lab = quat.multiply(self.q_lab_estimate, q_est)
        e = metrics.error_angles(metrics.to_z_up(q_lab, self.lab_up), metrics.to_z_up(q_ref, self.lab_up))
        err = getattr(e, f"{self.kind}_rad")
        finite = np.isfinite(err)
        if finite.any():
            self.last_error_rad = float(err[finite][-1])
        return err

    # ------------------------------------------------------------------ fits
    def history(self) -> tuple[np.ndarray, np.ndarray]:
        """The kept IMU times on the host clock (N,) s (the device times through the current clock map, so that
        the time line stays as even as the device's) and orientations (N, 4)."""
        t_dev = np.asarray(self._t, dtype=np.float64)
        t = np.asarray(self.to_host(t_dev), dtype=np.float64) if self.to_host is not None else t_dev
        return t, np.asarray(self._q, dtype=np.float64).reshape(-1, 4)

    def maybe_refit(self) -> bool:
        """Refit what is online (mount, world, clock offset) once :data:`REFIT_S` s of IMU time have passed since
        the last fit; True when it did."""
        if not self._t or not self._t[-1] >= self._next_fit or (self.world_source == "tare"
                                                                 and self.mount_source != "online"):
            return False                   # (device time: the history is made into arrays only when due)
        t_ref, q_ref = self.track.arrays()
        if len(t_ref) < 16 or len(self._t) < 32:
            return False
        self._next_fit = self._t[-1] + REFIT_S
        t_imu, q_est = self.history()
        try:
            self.fit(t_imu, q_est, t_ref, q_ref)
        except InputError as exc:          # too little motion yet: try again at the next refit
            self.warnings = [str(exc)]
            return False
        return True

    def fit(self, t_imu: np.ndarray, q_est: np.ndarray, t_ref: np.ndarray, q_ref: np.ndarray) -> None:
        """One fit over the given history (host times, s): clock offset, mount (when online), world."""
        ok = np.isfinite(t_imu) & np.isfinite(q_est).all(axis=1)
        t_imu, q_est = t_imu[ok], q_est[ok]
        rate_imu = align.nominal_rate_hz(t_imu)
        w_s = align.lowpass(align.body_rate_from_orientation(t_imu, q_est), rate_imu)
        w_c = align.lowpass(align.body_rate_from_orientation(t_ref, q_ref), 1.0 / self.track.period_s)
        speed_s, speed_c = np.linalg.norm(w_s, axis=1), np.linalg.norm(w_c, axis=1)
        with np.errstate(invalid="ignore"):
            self.motion_s = float(np.count_nonzero(speed_s > align.MOVING_RATE_RAD_S) / rate_imu)
        moving = self.motion_s >= FIRST_FIT_S
        if self.mount_source == "online" and not moving:
            raise InputError(f"{self.motion_s:.1f} s of motion so far; the mount needs {FIRST_FIT_S:g} s")
        if moving:                         # the clock offset needs the motion too; a given mount does not
            try:
                found = align.estimate_time_offset(t_imu, speed_s, t_ref, speed_c, max_lag_s=MAX_LAG_S,
                                                   min_overlap_s=FIRST_FIT_S, coarse=False)
                self.offset_s = float(found.offset_s)
            except InputError:
                pass                       # keep the last offset
        t_on_ref = t_imu + self.offset_s
        w_c_at = np.column_stack([_interp_gapped(t_ref, w_c[:, i], t_on_ref, self.track.period_s)
                                  for i in range(3)])
        if self.mount_source == "online":
            mount = align.sensor_to_cluster(w_s, w_c_at)
            self.q_cluster_sensor = mount.q_cluster_sensor
            self.mount_sigma_deg = _mount_sigma_deg(w_s, mount, rate_imu)
            self.warnings = list(mount.warnings)
        if self.world_source != "tare":
            recent = t_imu >= t_imu[-1] - WORLD_S
            q_ref_sensor = self.q_lab_sensor_at(t_imu[recent])
            fit = align.fit_reference_alignment(q_est[recent], q_ref_sensor)
            self.q_lab_estimate = fit.q_ref_imuref
            self.world_spread_deg = fit.spread_deg
            self.world_source = "fit"

    def tare(self) -> str:
        """The world from the newest pair of estimate and reference (heading and inclination): the IMU world
        turned onto the mocap's now. Kept until the next tare (online refits leave it)."""
        if self.q_cluster_sensor is None:
            return "tare: no mount yet (move the sensor about several axes)"
        t_imu, q_est = self.history()
        if not len(t_imu):
            return "tare: no IMU sample yet"
        q_ref = self.q_lab_sensor_at(t_imu[-1:])
        if not np.isfinite(q_ref).all():
            return "tare: the reference does not see this body now"
        self.q_lab_estimate = quat.normalize(quat.multiply(q_ref[0], quat.conjugate(q_est[-1])))
        self.world_source, self.world_spread_deg = "tare", math.nan
        return "tare: the IMU world turned onto the mocap's"

    def describe(self) -> str:
        """The HUD's words on the alignment: where the mount and world come from and how well determined."""
        if self.q_cluster_sensor is None:
            return f"mount: online, {self.motion_s:.1f} s of motion (needs {FIRST_FIT_S:g} s)"
        if self.mount_source == "online":
            mount = f"mount: online, {self.motion_s:.1f} s of motion, ±{self.mount_sigma_deg:.2f}°"
        else:
            mount = f"mount: {self.mount_source}"
        if self.world_source == "tare":
            world = "world: tare"
        elif self.q_lab_estimate is not None:
            world = f"world: fit ±{self.world_spread_deg:.1f}°"
        else:
            world = "world: -"
        return f"{mount}; {world}; offset {self.offset_s * 1e3:+.0f} ms"


def _interp_gapped(t_src: np.ndarray, x: np.ndarray, t_dst: np.ndarray, period_s: float) -> np.ndarray:
    """Linear interpolation, NaN outside the source, next to NaN and across gaps of more than 2.5 periods."""
    out = np.interp(t_dst, t_src, x, left=np.nan, right=np.nan)
    k = np.clip(np.searchsorted(t_src, t_dst, side="right") - 1, 0, len(t_src) - 2)
    bad = (~np.isfinite(x[k])) | (~np.isfinite(x[k + 1])) | ((t_src[k + 1] - t_src[k]) > 2.5 * period_s)
    out[bad] = np.nan
    return out


def _mount_sigma_deg(w_s: np.ndarray, mount, rate_hz: float) -> float:
    """A formal 1-σ of the mount angle (deg): the fit's residual over the information of the turning about the
    least-excited axis, with the samples counted at the low-pass's bandwidth (they are not independent beyond)."""
    ok = np.isfinite(w_s).all(axis=1)
    w = w_s[ok]
    if not len(w) or mount.n_samples < 2:
        return math.nan
    info = (np.sum(w * w, axis=1)[:, None, None] * np.eye(3) - w[:, :, None] * w[:, None, :]).mean(axis=0)
    lam = float(np.linalg.eigvalsh(info)[0])
    n_eff = mount.n_samples * min(1.0, 2.0 * align.LOWPASS_HZ / rate_hz)
    if lam <= 0 or n_eff <= 0:
        return math.nan
    return float(np.degrees(mount.residual_rms_rad_s / math.sqrt(lam * n_eff)))
