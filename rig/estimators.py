"""Orientation estimators behind one interface: our gyro integrator, and (when installed) vqf and imufusion.

``estimate(name, block, q0, bias_rad_s)`` returns ``q_ref_body`` (N, 4) at every sample of the block, NaN rows where
a sample was dropped. All of them return the same frame, ``q_ENU_sensor`` for the fusion filters:

``gyro``
    :func:`rig.integrate.integrate` from ``q0``: ``deltaq`` when the block has device increments (Xsens DeltaQ)
    on every row after the first, else ``centred4`` (the reference is whatever
    ``q0`` is relative to). No gravity or heading correction: it drifts with the bias left in the data.
``vqf``
    Laidig & Seel's VQF (``vqf`` package): gyro rad/s, accel m/s², mag in any unit (it normalises), one fixed
    sample time (the median step). With mag, ``quat9D`` is already ``q_ENU_sensor`` (earth x east, y north, z
    up, heading from magnetic north; checked against BROAD's ``opt_quat``). Without mag, ``quat6D``: z up, heading
    arbitrary. ``q0`` is not used (vqf finds its orientation from gravity and the field).
``fusion``
    x-io's Fusion AHRS (``imufusion``): gyro °/s, accel g, mag in any unit; run with ``CONVENTION_ENU`` so its
    quaternion is ``q_ENU_sensor`` (its default NWU would need a +90° turn about z). Its float32 state is cast to
    float64. ``q0`` is not used.

:data:`ESTIMATORS` lists the names available here (``gyro`` always).
"""
from __future__ import annotations

import importlib.util
from dataclasses import dataclass

import numpy as np

from drivers.sample import FLAG_GAP_BEFORE, SampleBlock
from imurig.errors import InputError
from rig import quat
from rig.integrate import DEFAULT_STREAMING_METHOD, StreamingIntegrator, integrate, nominal_step_s

STANDARD_GRAVITY_M_S2 = 9.80665
ALL_ESTIMATORS = ("gyro", "vqf", "fusion")
_PACKAGE = {"vqf": "vqf", "fusion": "imufusion"}
ESTIMATORS = tuple(n for n in ALL_ESTIMATORS if n == "gyro" or importlib.util.find_spec(_PACKAGE[n]) is not None)


@dataclass(frozen=True)
class FusionParams:
    """Settings passed to imufusion (its own units): gain, rejection thresholds in degrees, timeout in s."""

    gain: float = 0.5
    gyroscope_range_dps: float = 2000.0
    acceleration_rejection_deg: float = 10.0
    magnetic_rejection_deg: float = 10.0
    rejection_timeout_s: float = 5.0


def _check(name: str) -> None:
    if name not in ALL_ESTIMATORS:
        raise InputError(f"unknown estimator {name!r}; expected one of {', '.join(ALL_ESTIMATORS)}")
    if name not in ESTIMATORS:
        raise InputError(f"estimator {name!r} needs the {_PACKAGE[name]} package: pip install {_PACKAGE[name]}")


def _valid_rows(block: SampleBlock, need_accel: bool, name: str) -> tuple[np.ndarray, float]:
    if need_accel and block.accel_m_s2 is None:
        raise InputError(f"estimator {name!r} needs accelerometer columns ax,ay,az (m/s²); use --estimator gyro")
    ok = np.isfinite(block.t_s) & np.isfinite(block.gyro_rad_s).all(axis=1)
    if need_accel:
        ok &= np.isfinite(block.accel_m_s2).all(axis=1)
    if len(block) > 1:
        prior = np.maximum.accumulate(np.where(ok, block.t_s, -np.inf))
        ok[1:] &= block.t_s[1:] > prior[:-1]
    rows = np.flatnonzero(ok)
    if len(rows) < 2:
        raise InputError(f"estimator {name!r}: fewer than 2 valid samples")
    return rows, nominal_step_s(np.diff(block.t_s[rows]))


def _mag_rows(block: SampleBlock, rows: np.ndarray) -> np.ndarray | None:
    if block.mag is None:
        return None
    mag = block.mag[rows]
    return mag if np.isfinite(mag).all() else None


def estimate(name: str, block: SampleBlock, q0: np.ndarray = quat.IDENTITY,
             bias_rad_s: np.ndarray | None = None, *, method: str | None = None,
             fusion: FusionParams = FusionParams()) -> np.ndarray:
    """Orientation (N, 4) at every sample of ``block`` by estimator ``name`` (see the module docstring).

    ``bias_rad_s`` (3,) is subtracted from the gyro first (all estimators). ``method`` picks the gyro integration
    method. Rows of dropped samples (non-finite, repeated or out-of-order time) are NaN.
    """
    _check(name)
    out = np.full((len(block), 4), np.nan)
    bias = np.zeros(3) if bias_rad_s is None else np.asarray(bias_rad_s, dtype=np.float64).reshape(3)
    if name == "gyro":
        gap = (block.flags & FLAG_GAP_BEFORE) != 0 if len(block.flags) == len(block) else None
        dq = block.delta_q_wxyz
        if method is None and dq is not None and len(dq) > 1 and np.isfinite(dq[1:]).all():
            method = "deltaq"   # the device's own increments compose exactly: the most accurate there is
        if method == "deltaq" and dq is not None and not np.isfinite(dq[0]).all():
            dq = np.vstack([quat.IDENTITY, dq[1:]])   # row 0's increment is never used
        q, report = integrate(block.t_s, block.gyro_rad_s, method=method, q0=q0, bias_rad_s=bias,
                              gap_before=gap, delta_q_wxyz=dq if method == "deltaq" else None)
        out[report.kept_indices] = q
        return out
    rows, dt = _valid_rows(block, True, name)
    gyr = np.ascontiguousarray(block.gyro_rad_s[rows] - bias)
    acc = np.ascontiguousarray(block.accel_m_s2[rows])
    mag = _mag_rows(block, rows)
    if name == "vqf":
        from vqf import VQF

        v = VQF(dt)
        if mag is None:
            out[rows] = v.updateBatch(gyr, acc)["quat6D"]
        else:
            out[rows] = v.updateBatch(gyr, acc, np.ascontiguousarray(mag))["quat9D"]
        return out
    ahrs = _fusion_ahrs(1.0 / dt, fusion)
    dps = np.degrees(gyr)
    acc_g = acc / STANDARD_GRAVITY_M_S2
    q = np.empty((len(rows), 4))
    for i in range(len(rows)):
        if mag is None:
            ahrs.update_no_magnetometer(dps[i], acc_g[i])
        else:
            ahrs.update(dps[i], acc_g[i], mag[i])
        q[i] = ahrs.get_quaternion()
    out[rows] = quat.normalize(q)
    return out


def _fusion_ahrs(rate_hz: float, p: FusionParams):
    import imufusion

    s = imufusion.AhrsSettings()
    s.convention = imufusion.CONVENTION_ENU
    s.gain = p.gain
    s.gyroscope_range = p.gyroscope_range_dps
    s.acceleration_rejection = p.acceleration_rejection_deg
    s.magnetic_rejection = p.magnetic_rejection_deg
    s.rejection_timeout = int(round(p.rejection_timeout_s * rate_hz))
    s.sample_rate = rate_hz
    ahrs = imufusion.Ahrs()
    ahrs.set_settings(s)
    return ahrs


class StreamingEstimator:
    """The live twin of :func:`estimate`: one sample at a time, ``update(t_s, gyro, accel, mag) -> q (4,)``.

    ``gyro`` runs :class:`rig.integrate.StreamingIntegrator` (causal method); ``vqf`` and ``fusion`` need
    ``rate_hz`` (their fixed sample rate) and the accelerometer of every sample (mag optional).
    The returned array is owned by the estimator (copy it to keep it).
    """

    def __init__(self, name: str = "gyro", *, rate_hz: float | None = None, q0: np.ndarray = quat.IDENTITY,
                 bias_rad_s: np.ndarray | None = None, method: str = DEFAULT_STREAMING_METHOD,
                 fusion: FusionParams = FusionParams()) -> None:
        _check(name)
        self.name = name
        self._bias = np.zeros(3) if bias_rad_s is None else np.asarray(bias_rad_s, dtype=np.float64).reshape(3)
        self._q = np.array(quat.IDENTITY)
        self._gyr = np.zeros(3)
        self._acc = np.zeros(3)
        self._mag = np.zeros(3)
        if name == "gyro":
            self._integrator = StreamingIntegrator(method=method, q0=q0, bias_rad_s=self._bias,
                                                   nominal_dt_s=None if rate_hz is None else 1.0 / rate_hz)
            return
        if rate_hz is None:
            raise InputError(f"streaming estimator {name!r} needs the sample rate (rate_hz)")
        if name == "vqf":
            from vqf import VQF

            self._vqf = VQF(1.0 / rate_hz)
        else:
            self._ahrs = _fusion_ahrs(rate_hz, fusion)

    def update(self, t_s: float, gyro_rad_s, accel_m_s2=None, mag=None) -> np.ndarray:
        """One sample (s; rad/s, m/s², mag in any unit, sensor frame); returns the current ``q`` (4,)."""
        if self.name == "gyro":
            return self._integrator.update(t_s, gyro_rad_s)
        if accel_m_s2 is None:
            raise InputError(f"estimator {self.name!r} needs the accelerometer of every sample")
        g, a, m = self._gyr, self._acc, self._mag
        g[0] = gyro_rad_s[0] - self._bias[0]
        g[1] = gyro_rad_s[1] - self._bias[1]
        g[2] = gyro_rad_s[2] - self._bias[2]
        a[:] = accel_m_s2
        if mag is not None:
            m[:] = mag
        if self.name == "vqf":
            if mag is None:
                self._vqf.update(g, a)
                self._q[:] = self._vqf.getQuat6D()
            else:
                self._vqf.update(g, a, m)
                self._q[:] = self._vqf.getQuat9D()
            return self._q
        if mag is None:
            self._ahrs.update_no_magnetometer(np.degrees(g), a / STANDARD_GRAVITY_M_S2)
        else:
            self._ahrs.update(np.degrees(g), a / STANDARD_GRAVITY_M_S2, m)
        self._q[:] = self._ahrs.get_quaternion()
        self._q /= np.sqrt(self._q @ self._q)
        return self._q
