"""Orientation estimators behind one registry: each class has a streaming form and a batch form that agree.

Every estimator gives ``q_ref_sensor`` (N, 4) at every sample it keeps. ``Estimator.batch(block, ...)`` runs a whole
:class:`~imurig.drivers.sample.SampleBlock` at once (NaN rows where a sample was dropped); an instance's
:meth:`Estimator.update` takes the rows of one read at a time (live, replay) and gives the same orientations to
1e-12 when started alike (same ``q0``, sample rate and method). The registry :data:`ESTIMATOR_CLASSES` is filled by
the subclasses themselves (their ``name``); :data:`ESTIMATORS` lists the names usable here (``gyro`` always).

``gyro``
    The gyro integrator (:mod:`imurig.rig.estimate.integrate`) from ``q0``: ``deltaq`` when the samples carry device
    increments (Xsens DeltaQ), else the rate methods (batch default ``centred4``, one sample of look-ahead;
    streaming default ``causal4``). No gravity or heading correction: it drifts with the bias left in the data.
``vqf``
    Laidig & Seel's VQF (``vqf`` package): gyro rad/s, accel m/s², mag in any unit (it normalises), one fixed
    sample time. With mag (finite in the first kept sample), ``quat9D`` is ``q_ENU_sensor`` (earth x east, y north,
    z up, heading from magnetic north; checked against BROAD's ``opt_quat``); a later sample without mag is an
    update without it. Without mag, ``quat6D``: z up, heading arbitrary. ``q0`` is not used.
``fusion``
    x-io's Fusion AHRS (``imufusion``): gyro °/s, accel g, mag in any unit; run with ``CONVENTION_ENU`` so its
    quaternion is ``q_ENU_sensor`` (its default NWU would need a +90° turn about z). Its float32 state is cast to
    float64. ``q0`` is not used.

Which samples are kept is decided once, by :func:`valid_rows`, for both forms: a finite time not earlier than any
earlier kept one, a finite gyro within :data:`imurig.rig.estimate.integrate.MAX_RATE_RAD_S`, and (for the filters) a
finite accelerometer. A time equal to the previous one (a clock coarser than the rate, a resend) is kept: the gyro
estimator integrates nothing over the zero step and gives the row its neighbour's orientation; the filters, which
take no times, update on it as on any sample. Bias is subtracted by the caller's pipeline (``bias_rad_s`` here: one
(3,) value or one row per sample).

Calibrated inputs: every estimator takes samples already corrected by the sensor's intrinsic calibration
(:class:`imurig.rig.estimate.sensor_calibration.SensorCalibration`, the rig file's ``[sensor.ID]`` table: hard and
soft iron, accelerometer and gyro bias and matrix), applied by the caller's pipeline (``rig.stream``, the check,
``integrate``) before the bias; VQF's own bias estimation then only tracks what is left. None corrects a
magnetometer here: a 9D estimate is only as good as the calibration it is fed.
"""
from __future__ import annotations

import abc
import importlib.util
import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from imurig import quat
from imurig.drivers.sample import FLAG_GAP_BEFORE, SampleBlock
from imurig.errors import InputError
from imurig.rig.estimate.integrate import (
    DEFAULT_STREAMING_METHOD,
    MAX_RATE_RAD_S,
    RATE_METHODS,
    STREAMING_METHODS,
    StreamingIntegrator,
    compose_increments,
    integrate,
    nominal_step_s,
)

STANDARD_GRAVITY_M_S2 = 9.80665

#: name -> estimator class, filled by :meth:`Estimator.__init_subclass__` in definition order
ESTIMATOR_CLASSES: dict[str, type["Estimator"]] = {}


@dataclass(frozen=True)
class FusionParams:
    """Settings passed to imufusion (its own units): gain, rejection thresholds in degrees, timeout in s."""

    gain: float = 0.5
    gyroscope_range_dps: float = 2000.0
    acceleration_rejection_deg: float = 10.0
    magnetic_rejection_deg: float = 10.0
    rejection_timeout_s: float = 5.0


def usable_rows(t_s: np.ndarray, gyro_rad_s: np.ndarray, accel_m_s2: np.ndarray | None = None) -> np.ndarray:
    """(N,) bool: the rows that are measurements at all, whatever their order: time finite, gyro finite and within
    :data:`imurig.rig.estimate.integrate.MAX_RATE_RAD_S` (beyond it a value is corrupt, not a rate), and ``accel_m_s2``
    finite when given. A row that is not is an invalid sample: dropped, and a gap before the next kept one."""
    t = np.asarray(t_s, dtype=np.float64)
    # the usual read, whole: a finite sum has no NaN or inf in it, and a NaN max fails the bound (a fast path, the
    # same result; anything else is judged row by row)
    if (len(t) and math.isfinite(t.sum()) and np.abs(gyro_rad_s).max() <= MAX_RATE_RAD_S
            and (accel_m_s2 is None or math.isfinite(np.asarray(accel_m_s2).sum()))):
        return np.ones(len(t), dtype=bool)
    ok = np.isfinite(t) & (np.abs(gyro_rad_s) <= MAX_RATE_RAD_S).all(axis=1)
    if accel_m_s2 is not None:
        ok &= np.isfinite(accel_m_s2).all(axis=1)
    return ok


def valid_rows(t_s: np.ndarray, gyro_rad_s: np.ndarray, accel_m_s2: np.ndarray | None = None,
               last_t_s: float = -math.inf, usable: np.ndarray | None = None) -> np.ndarray:
    """(N,) bool: the rows an estimator keeps: :func:`usable_rows` (or ``usable``, when the caller has it) whose time
    is not earlier than any earlier kept row's (nor than ``last_t_s``, the newest time kept before these rows). A
    time equal to the newest kept one is kept: two samples given one time are both data, never late."""
    t = np.asarray(t_s, dtype=np.float64)
    ok = usable_rows(t, gyro_rad_s, accel_m_s2) if usable is None else usable
    if len(t) and t[0] >= last_t_s and ok.all() and (len(t) < 2 or (t[1:] >= t[:-1]).all()):
        return ok.copy()                     # in order, every row usable: all kept (a fast path, the same result)
    if len(t):
        prior = np.maximum.accumulate(np.concatenate([[last_t_s], np.where(ok, t, -math.inf)]))
        ok = ok & (t >= prior[:-1])          # a new array: the caller's ``usable`` is left as it was
    return ok


class Estimator(abc.ABC):
    """Base of the registry. Subclasses set ``name`` (registers them), ``needs_accel`` and ``package`` (the Python
    package they need, "" for none), and implement :meth:`update`; :meth:`batch` loops it unless overridden.

    An instance is one sensor's running estimate at a fixed nominal sample rate ``rate_hz``.
    """

    name: ClassVar[str] = ""
    needs_accel: ClassVar[bool] = False
    package: ClassVar[str] = ""

    def __init_subclass__(cls, **kwargs) -> None:
        super().__init_subclass__(**kwargs)
        if cls.name:
            ESTIMATOR_CLASSES[cls.name] = cls

    def __init__(self, rate_hz: float, *, q0: np.ndarray = quat.IDENTITY, method: str | None = None,
                 fusion: FusionParams = FusionParams()) -> None:
        if not rate_hz > 0:
            raise InputError(f"estimator {self.name!r}: the sample rate must be > 0 Hz, got {rate_hz}",
                             param="rate_hz")
        self.rate_hz = float(rate_hz)
        self.q0 = quat.normalize(np.asarray(q0, dtype=np.float64).reshape(4))

    @classmethod
    def available(cls) -> bool:
        return not cls.package or importlib.util.find_spec(cls.package) is not None

    def describe(self) -> str:
        """A few words for the HUD (the name and the mode)."""
        return self.name

    def new_segment(self) -> None:
        """The sensor's clock restarted (a reconnect; the next row is flagged as a gap): the next row's time need not
        be later than the last one's. The filters take no times: nothing to do."""

    @abc.abstractmethod
    def update(self, t_s: np.ndarray, gyro_rad_s: np.ndarray, accel_m_s2: np.ndarray | None = None,
               mag: np.ndarray | None = None, gap_before: np.ndarray | None = None,
               delta_q_wxyz: np.ndarray | None = None) -> np.ndarray:
        """Take ``n`` kept rows (see :func:`valid_rows`; bias already removed): times (n,) s, gyro (n, 3) rad/s,
        accel (n, 3) m/s², mag (n, 3) any unit, all in the sensor frame; ``gap_before`` (n,) bool;
        ``delta_q_wxyz`` (n, 4) device increments. Returns ``q_ref_sensor`` (n, 4) after each row (a new array)."""

    @classmethod
    def batch(cls, block: SampleBlock, *, q0: np.ndarray = quat.IDENTITY, bias_rad_s: np.ndarray | None = None,
              method: str | None = None, rate_hz: float | None = None,
              fusion: FusionParams = FusionParams()) -> np.ndarray:
        """Orientation (N, 4) at every row of ``block``; NaN rows where a sample was dropped. ``bias_rad_s`` (3,)
        or (N, 3) rad/s is subtracted from the gyro first; ``rate_hz`` defaults to the median step's."""
        rows, rate = _kept(cls, block, rate_hz)
        est = cls(rate, q0=q0, method=method, fusion=fusion)
        out = np.full((len(block), 4), np.nan)
        out[rows] = est.update(*_rows(block, rows, bias_rad_s))
        return out


def _kept(cls, block: SampleBlock, rate_hz: float | None) -> tuple[np.ndarray, float]:
    if cls.needs_accel and block.accel_m_s2 is None:
        raise InputError(f"estimator {cls.name!r} needs accelerometer columns ax,ay,az (m/s²); use the gyro "
                         f"estimator", param="estimator")
    rows = np.flatnonzero(valid_rows(block.t_s, block.gyro_rad_s, block.accel_m_s2 if cls.needs_accel else None))
    if len(rows) < 2:
        raise InputError(f"estimator {cls.name!r}: fewer than 2 valid samples")
    rate = rate_hz if rate_hz is not None else 1.0 / nominal_step_s(np.diff(block.t_s[rows]))
    return rows, rate


def _rows(block: SampleBlock, rows: np.ndarray, bias_rad_s) -> tuple:
    """The kept rows as :meth:`Estimator.update` takes them, bias removed."""
    gyro = block.gyro_rad_s[rows]
    if bias_rad_s is not None:
        bias = np.asarray(bias_rad_s, dtype=np.float64)
        gyro = gyro - (bias[rows] if bias.ndim == 2 else bias.reshape(3))
    gap = ((block.flags & FLAG_GAP_BEFORE) != 0)[rows] if len(block.flags) == len(block) else None

    def cut(a):
        return None if a is None else a[rows]

    return block.t_s[rows], gyro, cut(block.accel_m_s2), cut(block.mag), gap, cut(block.delta_q_wxyz)


class GyroEstimator(Estimator):
    """Gyro integration (see the module docstring); ``method`` one of :data:`imurig.rig.estimate.integrate.METHODS`."""

    name = "gyro"

    def __init__(self, rate_hz: float, *, q0: np.ndarray = quat.IDENTITY, method: str | None = None,
                 fusion: FusionParams = FusionParams()) -> None:
        super().__init__(rate_hz, q0=q0)
        if method is not None and method not in (*STREAMING_METHODS, "deltaq"):
            raise InputError(f"method {method!r} is not causal: live and replay take "
                             f"{', '.join((*STREAMING_METHODS, 'deltaq'))}", param="method")
        # None: decided by the first increment that is used (the session's second row, as the batch form decides
        # on rows 1..): deltaq when the rows from there on carry increments, else causal4
        self.method = method
        self._integrator: StreamingIntegrator | None = None
        self._q = self.q0.copy()
        self._started = False
        self._first: tuple | None = None      # the session's first row while the method is still undecided
        self._last_t = math.nan               # deltaq: the newest row's time (a row at it is a zero step)

    def describe(self) -> str:
        return f"gyro {self.method or DEFAULT_STREAMING_METHOD}"

    def new_segment(self) -> None:
        """The device clock restarted (a reconnect): the next row starts a new segment, orientation held."""
        self._last_t = math.nan
        if self._integrator is not None:
            self._integrator.new_segment()

    def update(self, t_s, gyro_rad_s, accel_m_s2=None, mag=None, gap_before=None, delta_q_wxyz=None):
        n = len(t_s)
        if self.method is None and n:
            if self._first is None and n == 1:
                # Row 0's increment is never used: wait for the next row to decide; row 0 shows q0 either way.
                self._first = (np.asarray(t_s, dtype=np.float64), np.asarray(gyro_rad_s, dtype=np.float64),
                               None if gap_before is None else np.asarray(gap_before, dtype=bool))
                return np.tile(self.q0, (1, 1))
            used = slice(0 if self._first is not None else 1, None)
            has_dq = delta_q_wxyz is not None and bool(np.isfinite(delta_q_wxyz[used]).all())
            self.method = "deltaq" if has_dq else DEFAULT_STREAMING_METHOD
            if self._first is not None:
                first, self._first = self._first, None
                if self.method == "deltaq":
                    self._started = True      # the held first row was shown at q0
                    self._last_t = float(first[0][-1])
                else:
                    t0, w0, g0 = first
                    gap = None
                    if g0 is not None or gap_before is not None:
                        gap = np.concatenate([np.zeros(1, bool) if g0 is None else g0,
                                              np.zeros(n, bool) if gap_before is None else gap_before])
                    self._integrator = StreamingIntegrator(self.method, q0=self.q0,
                                                           nominal_dt_s=1.0 / self.rate_hz)
                    return self._integrator.update_block(np.concatenate([t0, t_s]),
                                                         np.vstack([w0, gyro_rad_s]), gap)[1:]
        if self.method == "deltaq":
            return self._compose(delta_q_wxyz, n, t_s)
        if self._integrator is None:
            self._integrator = StreamingIntegrator(self.method, q0=self.q0, nominal_dt_s=1.0 / self.rate_hz)
        return self._integrator.update_block(t_s, gyro_rad_s, gap_before)

    def _compose(self, dq, n: int, t_s=None) -> np.ndarray:
        """Device increments: ``q_k = q_{k-1} ⊗ Δq_k``, the first row ever at ``q0`` (its increment predates it).
        A row without an increment (a later read that lacks DeltaQ) is a gap: the orientation is held there and the
        next increment composes onto it, as the batch ``deltaq`` method does with the rows it drops. A row at the
        previous row's time (a zero step: a resend) composes nothing, as in the batch."""
        if dq is None and not self._started:
            raise InputError("method 'deltaq' needs device increments on the samples (Xsens DeltaQ)",
                             param="method")
        steps = np.tile(quat.IDENTITY, (n + 1, 1))
        if dq is not None and n:
            ok = np.isfinite(dq).all(axis=1)
            if t_s is not None:
                t = np.asarray(t_s, dtype=np.float64)
                ok &= t != np.concatenate([[self._last_t], t[:-1]])
            steps[1:][ok] = quat.normalize(dq[ok])
        if t_s is not None and n:
            self._last_t = float(t_s[-1])
        if not self._started and n:
            steps[1] = quat.IDENTITY          # the first sample's orientation is q0
            self._started = True
        out = compose_increments(self._q, steps)
        self._q = out[-1].copy()
        return out[1:]

    @classmethod
    def batch(cls, block, *, q0=quat.IDENTITY, bias_rad_s=None, method=None, rate_hz=None,
              fusion=FusionParams()):
        gap = (block.flags & FLAG_GAP_BEFORE) != 0 if len(block.flags) == len(block) else None
        dq = block.delta_q_wxyz
        if method is None and dq is not None and len(dq) > 1 and np.isfinite(dq[1:]).all():
            method = "deltaq"   # the device's own increments compose exactly: the most accurate there is
        if method == "deltaq" and dq is not None and not np.isfinite(dq[0]).all():
            dq = np.vstack([quat.IDENTITY, dq[1:]])   # row 0's increment is never used
        theta = block.delta_theta_rad if method == "deltatheta" else None
        if method == "deltatheta":
            if theta is None or len(theta) > 1 and not np.isfinite(theta[1:]).all():
                raise InputError(f"{block.sensor_id or 'sensor'}: method 'deltatheta' needs the device's angle "
                                 f"increments on every sample (VectorNav DeltaTheta)", param="method")
            theta = np.vstack([np.zeros((1, 3)), theta[1:]])   # row 0's increment is never used
        gyro = block.gyro_rad_s
        bias = None if bias_rad_s is None else np.asarray(bias_rad_s, dtype=np.float64)
        if bias is not None and bias.ndim == 2:
            gyro, bias = gyro - bias, None
        q, report = integrate(block.t_s, gyro, method=method, q0=q0, bias_rad_s=bias, gap_before=gap,
                              delta_q_wxyz=dq if method == "deltaq" else None, delta_theta_rad=theta,
                              nominal_dt_s=None if rate_hz is None else 1.0 / rate_hz)
        out = np.full((len(block), 4), np.nan)
        out[report.kept_indices] = q
        return out


class VqfEstimator(Estimator):
    """VQF (see the module docstring): its own C++ update, one block of rows per call."""

    name = "vqf"
    needs_accel = True
    package = "vqf"

    def __init__(self, rate_hz: float, *, q0: np.ndarray = quat.IDENTITY, method: str | None = None,
                 fusion: FusionParams = FusionParams()) -> None:
        super().__init__(rate_hz, q0=q0)
        from vqf import VQF

        # VQF gets calibrated inputs: the samples it is fed are corrected by the sensor's calibration already
        # (hard/soft iron, accel and gyro bias and matrix; module docstring), so it runs with its defaults.
        self._vqf = VQF(1.0 / self.rate_hz)
        self._nine_d: bool | None = None     # decided by the first row

    def describe(self) -> str:
        return "vqf" if self._nine_d is None else f"vqf {'9D' if self._nine_d else '6D'}"

    def update(self, t_s, gyro_rad_s, accel_m_s2=None, mag=None, gap_before=None, delta_q_wxyz=None):
        n = len(t_s)
        if not n:
            return np.zeros((0, 4))
        has_mag = np.zeros(n, dtype=bool) if mag is None else np.isfinite(mag).all(axis=1)
        if self._nine_d is None:
            self._nine_d = bool(has_mag[0])
        gyr = np.ascontiguousarray(gyro_rad_s, dtype=np.float64)
        acc = np.ascontiguousarray(accel_m_s2, dtype=np.float64)
        key = "quat9D" if self._nine_d else "quat6D"
        if not self._nine_d:      # 6D: the whole read in one call (the live path: no run splitting per read)
            return np.array(self._vqf.updateBatch(gyr, acc)[key], dtype=np.float64, copy=True).reshape(n, 4)
        out = np.empty((n, 4))
        # Runs of rows with and without mag: one updateBatch call each (it loops VQF.update in C++).
        edges = np.flatnonzero(np.diff(has_mag.astype(np.int8))) + 1
        for a, b in zip([0, *edges.tolist()], [*edges.tolist(), n]):
            if has_mag[a]:
                res = self._vqf.updateBatch(gyr[a:b], acc[a:b], np.ascontiguousarray(mag[a:b], dtype=np.float64))
            else:
                res = self._vqf.updateBatch(gyr[a:b], acc[a:b])
            out[a:b] = res[key]
        return out


class FusionEstimator(Estimator):
    """x-io Fusion (see the module docstring), one sample per call into imufusion."""

    name = "fusion"
    needs_accel = True
    package = "imufusion"

    def __init__(self, rate_hz: float, *, q0: np.ndarray = quat.IDENTITY, method: str | None = None,
                 fusion: FusionParams = FusionParams()) -> None:
        super().__init__(rate_hz, q0=q0)
        self._ahrs = _fusion_ahrs(self.rate_hz, fusion)

    def update(self, t_s, gyro_rad_s, accel_m_s2=None, mag=None, gap_before=None, delta_q_wxyz=None):
        n = len(t_s)
        dps = np.degrees(gyro_rad_s)
        acc_g = np.asarray(accel_m_s2) / STANDARD_GRAVITY_M_S2
        has_mag = np.zeros(n, dtype=bool) if mag is None else np.isfinite(mag).all(axis=1)
        out = np.empty((n, 4))
        ahrs = self._ahrs
        for i in range(n):
            if has_mag[i]:
                ahrs.update(dps[i], acc_g[i], mag[i])
            else:
                ahrs.update_no_magnetometer(dps[i], acc_g[i])
            out[i] = ahrs.get_quaternion()
        return quat.normalize(out)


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


ALL_ESTIMATORS = tuple(ESTIMATOR_CLASSES)
ESTIMATORS = tuple(n for n, c in ESTIMATOR_CLASSES.items() if c.available())

#: the estimator name that lets each sensor take the best it can run (:func:`resolve_estimator`)
AUTO_ESTIMATOR = "auto"
#: what ``auto`` prefers for a sensor with an accelerometer, best first: VQF keeps the inclination and estimates
#: the gyro bias at rest and in motion (the most accurate on the bundled BROAD trials), Fusion keeps the inclination
AUTO_ORDER = ("vqf", "fusion")


def resolve_estimator(name: str, has_accel: bool) -> str:
    """The estimator a sensor runs for ``name``: ``name`` itself, or for :data:`AUTO_ESTIMATOR` the first of
    :data:`AUTO_ORDER` that is installed when the sensor streams an accelerometer, else ``gyro``."""
    if name != AUTO_ESTIMATOR:
        return name
    if has_accel:
        for candidate in AUTO_ORDER:
            if ESTIMATOR_CLASSES[candidate].available():
                return candidate
    return "gyro"


def estimator_class(name: str, has_accel: bool = True) -> type[Estimator]:
    """The registered class of ``name`` (``auto``: :func:`resolve_estimator` with ``has_accel``); :class:`InputError`
    names the choices or the package to install."""
    cls = ESTIMATOR_CLASSES.get(resolve_estimator(name, has_accel))
    if cls is None:
        raise InputError(f"unknown estimator {name!r}; expected one of {', '.join(ALL_ESTIMATORS)} or "
                         f"{AUTO_ESTIMATOR}",
                         param="estimator")
    if not cls.available():
        raise InputError(f"estimator {name!r} needs the {cls.package} package: pip install {cls.package}",
                         param="estimator")
    return cls


def preload_estimator(name: str) -> None:
    """Import the package estimator ``name`` runs on (``auto``: what a sensor with an accelerometer resolves to)
    now, so that the first :meth:`Estimator.update` of a stream does not wait for it (a live frame stalled on an
    import); nothing for an unknown name or a package not installed (:func:`estimator_class` says so)."""
    cls = ESTIMATOR_CLASSES.get(resolve_estimator(name, True))
    if cls is not None and cls.package and cls.available():
        importlib.import_module(cls.package)


def estimate(name: str, block: SampleBlock, q0: np.ndarray = quat.IDENTITY,
             bias_rad_s: np.ndarray | None = None, *, method: str | None = None, rate_hz: float | None = None,
             fusion: FusionParams = FusionParams()) -> np.ndarray:
    """Orientation (N, 4) at every sample of ``block`` by estimator ``name``: its batch form (module docstring).

    ``bias_rad_s`` (3,) or (N, 3) is subtracted from the gyro first (all estimators). ``method`` picks the gyro
    integration method. Rows of dropped samples (invalid, or out-of-order time) are NaN; a row whose time equals
    the previous one's is kept (see :func:`valid_rows`).
    """
    return estimator_class(name).batch(block, q0=q0, bias_rad_s=bias_rad_s, method=method, rate_hz=rate_hz,
                                       fusion=fusion)


def new_estimator(name: str, rate_hz: float, *, q0: np.ndarray = quat.IDENTITY, method: str | None = None,
                  fusion: FusionParams = FusionParams()) -> Estimator:
    """A streaming instance of estimator ``name`` at ``rate_hz`` (see :meth:`Estimator.update`)."""
    return estimator_class(name)(rate_hz, q0=q0, method=method, fusion=fusion)


__all__ = ["ALL_ESTIMATORS", "AUTO_ESTIMATOR", "AUTO_ORDER", "ESTIMATORS", "ESTIMATOR_CLASSES", "Estimator", "FusionParams", "estimate",
           "estimator_class", "new_estimator", "preload_estimator", "resolve_estimator", "usable_rows", "valid_rows", "RATE_METHODS"]
