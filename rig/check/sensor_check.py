"""The accuracy check: how far an IMU's orientation is from a reference, as BROAD scores it.

IMU samples (any file ``drivers.inputs.open_samples`` reads) and a reference (``rig.check.reference``) go through four
steps, each a function of its own so that a check of a rig of several IMUs can run them per sensor and per body:

1. :func:`synchronise`: the time offset (and optionally the clock drift) from the angular-speed norms, which are
   the same in every frame (``rig.check.align``);
2. :func:`mount_rotation`: the sensor-to-cluster rotation ``q_cluster_sensor`` (Wahba, over the moving samples);
3. :func:`run_estimators`: each estimator started at the reference (gyro-only) or aligned to it (the others);
4. :func:`score`: the BROAD error angles (total, heading, inclination) over the movement samples.

:func:`check_one` runs them for one IMU against one reference, driven by a :class:`CheckParams`, and returns a
:class:`CheckResult`: the metrics (``metrics.json``) and the arrays a report draws.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable

import numpy as np

from imurig import quat
from imurig.drivers.sample import SampleBlock
from imurig.errors import InputError
from imurig.rig.applied_calibration import calibrated_block, describe
from imurig.rig.check import align, metrics
from imurig.rig.check.reference import Reference, load_reference, read_estimate
from imurig.rig.estimate.sensor_calibration import SensorCalibration

#: what :func:`check_one` tells its ``progress`` callback, in order
CHECK_STEPS = ("inputs read", "time offset", "sensor-to-cluster rotation", "estimators", "metrics")
LAB_UP_AXES = ("x", "y", "z")
#: a reference that overlaps less than this share of the IMU's time is a warning (a cut or short capture), not
#: only a note: the score speaks for that part alone
MIN_COVERAGE = 0.25
#: at or above this share the reference is taken to cover the IMU's time (a BROAD trial lacks a few s at its ends)
FULL_COVERAGE = 0.9


def reference_coverage(t_imu_on_ref_s: np.ndarray, t_ref_s: np.ndarray, valid_ref: np.ndarray) -> dict:
    """How much of the IMU's time the reference covers, both on the reference clock (s): the spans of the IMU
    and of the reference's valid rows, their overlap, and ``fraction`` = overlap / the IMU's span."""
    t_imu = np.asarray(t_imu_on_ref_s, dtype=np.float64)
    t_imu = t_imu[np.isfinite(t_imu)]
    t_ref = np.asarray(t_ref_s, dtype=np.float64)[np.asarray(valid_ref, dtype=bool)]
    imu = (float(t_imu.min()), float(t_imu.max())) if len(t_imu) else (np.nan, np.nan)
    ref = (float(t_ref.min()), float(t_ref.max())) if len(t_ref) else (np.nan, np.nan)
    overlap = max(0.0, min(imu[1], ref[1]) - max(imu[0], ref[0])) if len(t_imu) and len(t_ref) else 0.0
    span = imu[1] - imu[0]
    return {"imu_span_s": imu, "reference_span_s": ref, "overlap_s": overlap,
            "fraction": overlap / span if span > 0 else 0.0}


def coverage_line(c: dict, ref_path) -> str:
    """One line on :func:`reference_coverage`'s result."""
    imu_s = c["imu_span_s"][1] - c["imu_span_s"][0]
    return (f"{ref_path}: the reference covers {c['overlap_s']:.1f} s of the IMU's {imu_s:.1f} s "
            f"({c['fraction']:.0%}; reference {c['reference_span_s'][0]:.2f}-{c['reference_span_s'][1]:.2f} s, IMU "
            f"{c['imu_span_s'][0]:.2f}-{c['imu_span_s'][1]:.2f} s on the reference clock): only that part is scored")


@dataclass(frozen=True)
class CheckParams:
    """The settings of a check. Every field has a default; a wrong value raises :class:`InputError` naming the
    field (``param``) when the parameters are made, before any file is read.

    protocol, port : of the IMU input (``drivers.inputs.open_samples``): the wire protocol of a raw capture (or
        one that overrides a recording's; ``auto`` detects it), the raw channel of a recording with several ports.
    markers : the cluster's markers in order; the first three define the cluster frame (default: all).
    marker_unit : ``m`` or ``mm``, for a marker CSV or TRC that does not say (default m).
    static_s : ``(t0, t1)`` s on the reference clock to take the cluster geometry from (default: every frame where
        all the markers are visible).
    lab_up : the up axis of the marker lab frame, for heading and inclination (a BROAD reference is ENU: z).
    estimators : names of ``rig.estimate.estimators.ESTIMATORS`` to score side by side (default: every one the input can
        feed: the gyro-only ones always, the others when there is an accelerometer).
    estimate_path : an orientation CSV (``t,qw,qx,qy,qz`` on the IMU clock) to score instead of estimating.
    bias : gyro bias subtracted before estimating: ``auto`` (first rest phase; none, with a warning, if there is
        no rest), ``none``, ``X,Y,Z`` rad/s or ``rest:T0,T1`` s (``rig.estimate.bias.resolve_bias``).
    max_lag_s : the fine clock search looks within ±max_lag_s (s) of the best match of a coarse search over the
        whole overlap of the two recordings (``rig.check.align.estimate_time_offset``).
    time_offset_s : an offset (s) added to the IMU times before the search; only a hint, since the coarse search
        finds offsets of any size; the offset reported includes it.
    drift : also fit a linear clock drift.
    gyro_bias_term : fit a constant gyro bias together with the sensor-to-cluster rotation.
    calibration : the IMU's sensor calibration (``rig.estimate.sensor_calibration.SensorCalibration``), applied to
        its samples before everything else (None: none); ``calibration_source`` says where it came from.
    compare_uncalibrated : with a calibration, also score the raw samples and put both side by side in the
        metrics (``calibration.before_after``, ``rig.check.calibration_effect``).
    rig_calibration : a rig check applies the rig file's ``[sensor.ID]`` tables (False: none, ``--no-calibration``).
    joint_heading : a rig check holds each joint-held body's heading to its parent's for the estimators that keep
        the inclination (``rig.check.joint_heading_check``; False: each sensor's own, ``--no-joint-heading``).
    """

    protocol: str | None = None
    port: str | None = None
    markers: tuple[str, ...] | None = None
    marker_unit: str | None = None
    static_s: tuple[float, float] | None = None
    lab_up: str = "z"
    estimators: tuple[str, ...] | None = None
    estimate_path: Path | None = None
    bias: str = "auto"
    max_lag_s: float = 2.0
    time_offset_s: float = 0.0
    drift: bool = False
    gyro_bias_term: bool = False
    calibration: SensorCalibration | None = None
    calibration_source: str = ""
    compare_uncalibrated: bool = True
    rig_calibration: bool = True
    joint_heading: bool = True

    def __post_init__(self) -> None:
        from imurig.rig.check.markers import UNIT_SCALE_TO_M
        from imurig.rig.estimate.estimators import ESTIMATORS

        for name in ("markers", "estimators", "static_s"):      # lists from a caller: keep the value immutable
            value = getattr(self, name)
            if value is not None and not isinstance(value, tuple):
                object.__setattr__(self, name, tuple(value))
        if self.estimate_path is not None and not isinstance(self.estimate_path, Path):
            object.__setattr__(self, "estimate_path", Path(self.estimate_path))
        if not self.max_lag_s > 0:
            raise InputError(f"max_lag_s must be > 0 s, got {self.max_lag_s}", param="max_lag_s")
        if self.lab_up not in LAB_UP_AXES:
            raise InputError(f"lab_up must be one of {', '.join(LAB_UP_AXES)}, got {self.lab_up!r}", param="lab_up")
        if self.marker_unit is not None and self.marker_unit not in UNIT_SCALE_TO_M:
            raise InputError(f"marker_unit must be one of {', '.join(UNIT_SCALE_TO_M)}, got {self.marker_unit!r}",
                             param="marker_unit")
        if self.static_s is not None and (len(self.static_s) != 2 or not self.static_s[0] <= self.static_s[1]):
            raise InputError(f"static_s must be a window (t0, t1) with t0 ≤ t1, got {self.static_s}",
                             param="static_s")
        unknown = [n for n in self.estimators or () if n not in ESTIMATORS]
        if unknown:
            raise InputError(f"estimators {', '.join(unknown)} not available; choose from {', '.join(ESTIMATORS)}",
                             param="estimators")


# --- motion: what the time offset and the mount are found from ------------------------------------------------

@dataclass(frozen=True)
class Motion:
    """One stream's angular rate as the alignment sees it: ``t_s`` (N,) on its own clock, the low-passed body rate
    ``rate_rad_s`` (N, 3) in its own frame (the sensor's, or the reference body's) and its norm ``speed_rad_s``."""

    t_s: np.ndarray
    rate_rad_s: np.ndarray
    speed_rad_s: np.ndarray

    @classmethod
    def of_rates(cls, t_s: np.ndarray, rate_rad_s: np.ndarray) -> "Motion":
        lp = align.lowpass(rate_rad_s, align.nominal_rate_hz(t_s))
        return cls(t_s, lp, np.linalg.norm(lp, axis=1))

    @classmethod
    def of_imu(cls, block: SampleBlock) -> "Motion":
        return cls.of_rates(block.t_s, block.gyro_rad_s)

    @classmethod
    def of_reference(cls, ref: Reference) -> "Motion":
        return cls.of_rates(ref.t_s, align.body_rate_from_orientation(ref.t_s, ref.q_lab_body))

    def require_turning(self, what: str) -> None:
        """Raise :class:`InputError` unless the stream turns enough to align on (``what`` names it)."""
        with np.errstate(invalid="ignore"):
            n_moving = int((self.speed_rad_s > align.MOVING_RATE_RAD_S).sum())
        if n_moving < align.MIN_MOVING_SAMPLES:
            raise InputError(f"no motion to align on: the {what} turns faster than {align.MOVING_RATE_RAD_S:g} "
                             f"rad/s in only {n_moving} samples; record the sensor turning about several axes")


# --- step 1: the clocks ----------------------------------------------------------------------------------------

@dataclass(frozen=True)
class ClockSync:
    """The IMU clock on the reference clock. ``found``: what the search measured (None when it could not, on a
    reference whose authors synchronised it); ``kept_given``: their time base is kept, and ``found`` only
    reported. ``t_imu_on_ref_s``: the IMU times on the reference clock."""

    found: align.TimeOffset | None
    kept_given: bool
    t_imu_on_ref_s: np.ndarray

    def to_reference_clock(self, t_imu_s: np.ndarray) -> np.ndarray:
        """IMU-clock times (s) on the reference clock."""
        return np.asarray(t_imu_s, dtype=np.float64) if self.kept_given else self.found.to_reference_clock(t_imu_s)

    @property
    def warnings(self) -> list[str]:
        return [] if self.kept_given else list(self.found.warnings)

    def as_metrics(self) -> dict:
        found = self.found
        return {"time_offset_s": 0.0 if self.kept_given else found.offset_s,
                "clock_drift_ppm": 0.0 if self.kept_given else found.drift_ppm,
                "time_offset_measured_s": found.offset_s if found else None,
                "time_sync_correlation": found.peak_correlation if found else None}


def synchronise(imu: Motion, ref: Motion, *, max_lag_s: float = 2.0, time_offset_s: float = 0.0,
                drift: bool = False, keep_given: bool = False) -> ClockSync:
    """Find the time to add to the IMU clock to put it on the reference clock (``rig.check.align``).

    ``time_offset_s`` (a hint) is added to the IMU times before the search (coarse over the whole overlap, then
    ±``max_lag_s`` about its peak); with ``drift``, a linear clock
    drift is fitted too. ``keep_given``: the reference's authors synchronised it with this IMU (a BROAD trial
    against itself): its time base is kept and what the search finds is only reported (None if it finds nothing).
    Raises :class:`InputError` when either stream barely turns, or no offset matches (``param="time_offset_s"``,
    the hint that helps when the clocks differ by more than the search).
    """
    if not keep_given:
        imu.require_turning("IMU")
        ref.require_turning("reference")
    find = align.estimate_time_offset_with_drift if drift else align.estimate_time_offset
    try:
        found = find(imu.t_s + time_offset_s, imu.speed_rad_s, ref.t_s, ref.speed_rad_s, max_lag_s=max_lag_s)
    except InputError as exc:
        if not keep_given:
            raise InputError(f"{exc} (time_offset_s, added to the IMU times)", param="time_offset_s") from None
        found = None     # the given time base is used anyway; nothing to measure against
    if found is not None:
        # the hint is part of the offset, reported on the IMU's own clock: the offset, the candidate lags (the
        # sync plot and rig_clock read them) and the drift's origin, all here
        found.offset_s += time_offset_s
        found.lags_s = found.lags_s + time_offset_s
        found.t0_imu_s -= time_offset_s
    t_on_ref = imu.t_s.copy() if keep_given else found.to_reference_clock(imu.t_s)
    return ClockSync(found, keep_given, t_on_ref)


# --- step 2: the sensor in the reference body -------------------------------------------------------------------

@dataclass(frozen=True)
class Mount:
    """``q_cluster_sensor``: the IMU in the reference body's frame; ``fit`` None when given (the reference is the
    IMU itself)."""

    q_cluster_sensor: np.ndarray
    fit: align.MountFit | None = None

    @property
    def warnings(self) -> list[str]:
        return list(self.fit.warnings) if self.fit else []

    def as_metrics(self) -> dict:
        out: dict = {"mount_given": self.fit is None}
        if self.fit is not None:
            out["mount_singular_values"] = self.fit.singular_values
            out["mount_residual_deg_s"] = float(np.degrees(self.fit.residual_rms_rad_s))
            out["mount_samples"] = self.fit.n_samples
            if self.fit.bias_rad_s is not None:
                out["mount_gyro_bias_rad_s"] = self.fit.bias_rad_s
        out["q_cluster_sensor"] = self.q_cluster_sensor
        out["misalignment_deg"] = float(np.degrees(quat.angle_between_rad(quat.IDENTITY, self.q_cluster_sensor)))
        return out


def mount_rotation(imu: Motion, clock: ClockSync, ref: Motion, *, given: bool = False,
                   with_bias: bool = False) -> Mount:
    """Solve ``ω_ref ≈ R·ω_imu`` (Wahba, over the moving samples, the IMU rates put on the reference times) for
    ``q_cluster_sensor``; identity when ``given``. ``with_bias`` fits a constant gyro bias too."""
    if given:
        return Mount(quat.IDENTITY.copy())
    omega_imu_on_ref = _interp_vectors(clock.t_imu_on_ref_s, imu.rate_rad_s, ref.t_s)
    fit = align.sensor_to_cluster(omega_imu_on_ref, ref.rate_rad_s, with_bias=with_bias)
    return Mount(fit.q_cluster_sensor, fit)


def _interp_vectors(t_src: np.ndarray, v: np.ndarray, t_dst: np.ndarray) -> np.ndarray:
    out = np.full((len(t_dst), v.shape[1]), np.nan)
    inside = (t_dst >= t_src[0]) & (t_dst <= t_src[-1])
    for c in range(v.shape[1]):
        out[inside, c] = np.interp(t_dst[inside], t_src, v[:, c])
    return out


# --- step 3: the estimates, in the reference's frame --------------------------------------------------------------

@dataclass(frozen=True)
class Target:
    """What an estimate is aligned to and scored against: ``q_lab_sensor`` (N, 4), the reference orientation of
    the sensor (``q_lab_body ⊗ q_cluster_sensor``) at ``t_s`` (the reference times), ``mask`` (N,) the movement
    samples where it is valid, and ``fit_mode``: how an estimator's earth frame is matched to the lab's (``given``
    for a BROAD reference and an estimator that reads the magnetometer, ``heading`` for one that does not, ``full``
    for a lab frame). ``label`` names it in messages (the reference file)."""

    t_s: np.ndarray
    q_lab_sensor: np.ndarray
    mask: np.ndarray
    fit_mode: str
    label: str = "the reference"


def default_estimators(block: SampleBlock, label: str = "the IMU") -> tuple[list[str], list[str]]:
    """(every estimator the block can feed, warnings): the gyro-only ones always, the others with an accelerometer.
    ``label`` names the IMU in the warning (its file)."""
    from imurig.rig.estimate.estimators import ESTIMATORS, estimator_class

    names = [n for n in ESTIMATORS if not estimator_class(n).needs_accel or block.accel_m_s2 is not None]
    warnings = []
    if len(names) < len(ESTIMATORS):
        warnings.append(f"{label}: no accelerometer columns, so only {', '.join(names)} ran")
    return names, warnings


def gyro_bias(block: SampleBlock, spec: str = "auto"):
    """``(rig.estimate.bias.BiasEstimate, warnings)`` for the ``bias`` parameter (see :class:`CheckParams`): ``auto``
    with no rest phase is a warning and no bias, any other spec that does not fit the data an error
    (``param="bias"``)."""
    from imurig.rig.estimate.bias import BiasEstimate, resolve_bias

    try:
        return resolve_bias(spec, block.t_s, block.gyro_rad_s, option="bias"), []
    except InputError as exc:
        if spec != "auto":
            raise InputError(str(exc), param="bias") from None
        return BiasEstimate(np.zeros(3), "none"), [f"gyro bias not removed: {exc}"]


def run_estimators(block: SampleBlock, names: list[str], clock: ClockSync, target: Target,
                   bias_rad_s: np.ndarray, raw: dict[str, np.ndarray] | None = None
                   ) -> tuple[dict[str, np.ndarray], dict[str, dict], list[str]]:
    """Each estimator's ``q_lab_sensor`` at the target times, with its alignment and the warnings.

    A gyro-only estimator starts at the target's orientation at the first IMU sample where it is valid (no frame
    to fit); the others are fitted to it as ``target.fit_mode`` says (``rig.check.align.fit_reference_alignment``).
    ``raw``: an estimator's own orientations (N, 4) at the block's rows, already computed (a rig check's joint
    heading), used instead of running it. Returns ``(series, alignments, warnings)``.
    """
    from imurig.rig.estimate.estimators import estimate, estimator_class

    series: dict[str, np.ndarray] = {}
    alignments: dict[str, dict] = {}
    warnings: list[str] = []
    q_target_at_imu = align.interpolate_quat(target.t_s, target.q_lab_sensor, clock.t_imu_on_ref_s)
    for name in names:
        if not estimator_class(name).needs_accel:     # no gravity, no frame to fit: it starts at the target
            first = np.flatnonzero(np.isfinite(q_target_at_imu).all(axis=1))
            if len(first) == 0:
                raise InputError(f"{target.label}: no reference orientation during the IMU recording to start "
                                 f"from")
            k0 = int(first[0])
            q_est = np.full((len(block), 4), np.nan)
            q_est[k0:] = estimate(name, block.rows(k0), q0=q_target_at_imu[k0], bias_rad_s=bias_rad_s)
            alignments[name] = {"mode": "start", "q_refomc_refimu": quat.IDENTITY, "angle_deg": 0.0,
                                "start_time_s": float(clock.t_imu_on_ref_s[k0])}
        else:
            q_raw = raw[name] if raw is not None and name in raw else estimate(name, block, bias_rad_s=bias_rad_s)
            if target.fit_mode == "given":
                q_est = q_raw
                alignments[name] = {"mode": "given", "q_refomc_refimu": quat.IDENTITY, "angle_deg": 0.0}
            else:
                q_est, alignments[name], fit_warnings = _fit(clock.t_imu_on_ref_s, q_raw, target,
                                                             heading_only=target.fit_mode == "heading")
                warnings += [f"{name}: {w}" for w in fit_warnings]
        series[name] = align.interpolate_quat(clock.t_imu_on_ref_s, q_est, target.t_s)
    return series, alignments, warnings


def given_estimate(path: Path, clock: ClockSync, target: Target,
                   heading_only: bool) -> tuple[dict[str, np.ndarray], dict[str, dict], list[str]]:
    """An orientation series from a file (IMU clock), fitted to the target as :func:`run_estimators` does."""
    t_e, q_e = read_estimate(path)
    t_on_ref = clock.to_reference_clock(t_e)
    q_fitted, alignment, warnings = _fit(t_on_ref, q_e, target, heading_only)
    return ({path.stem: align.interpolate_quat(t_on_ref, q_fitted, target.t_s)}, {path.stem: alignment},
            list(warnings))


def _fit(t_on_ref_s: np.ndarray, q_est: np.ndarray, target: Target, heading_only: bool):
    fit = align.fit_reference_alignment(align.interpolate_quat(t_on_ref_s, q_est, target.t_s), target.q_lab_sensor,
                                        target.mask, heading_only=heading_only)
    alignment = {"mode": fit.mode, "q_refomc_refimu": fit.q_ref_imuref, "angle_deg": fit.angle_deg,
                 "spread_deg": fit.spread_deg}
    return quat.multiply(fit.q_ref_imuref, q_est), alignment, fit.warnings


# --- step 4: the score ------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Scores:
    """Per estimate: the BROAD summary (``metrics.ErrorSummary`` as a dict, plus its alignment) in ``per_estimate``
    and the error angles in degrees (``total``, ``heading``, ``inclination``, (N,) at the reference times) in
    ``errors_deg``; ``scored`` (N,) the samples the first estimate was scored on."""

    per_estimate: dict[str, dict]
    errors_deg: dict[str, dict[str, np.ndarray]]
    scored: np.ndarray | None


def score(t_s: np.ndarray, series: dict[str, np.ndarray], alignments: dict[str, dict], q_lab_sensor: np.ndarray,
          movement: np.ndarray, lab_up: str = "z") -> Scores:
    """BROAD error metrics of each estimate ``series[name]`` (N, 4) against ``q_lab_sensor`` (N, 4) at ``t_s``,
    over ``movement``, in a z-up earth frame (the lab's up axis is ``lab_up``)."""
    per: dict[str, dict] = {}
    errors_deg: dict[str, dict[str, np.ndarray]] = {}
    scored = None
    q_ref_up = metrics.to_z_up(q_lab_sensor, lab_up)
    for name, q_est in series.items():
        e = metrics.error_angles(metrics.to_z_up(q_est, lab_up), q_ref_up)
        per[name] = {**metrics.summarise(t_s, e, movement).as_dict(), "alignment": alignments[name]}
        errors_deg[name] = {"total": np.degrees(e.total_rad), "heading": np.degrees(e.heading_rad),
                            "inclination": np.degrees(e.inclination_rad)}
        scored = movement & np.isfinite(e.total_rad) if scored is None else scored
    return Scores(per, errors_deg, scored)


# --- the calibration, scored before and after ---------------------------------------------------------------------

def calibration_metrics(calibrations: dict, source: str, after: dict, before: Callable[[], dict] | None) -> dict:
    """``metrics["calibration"]``: what corrected each sensor (``applied``: sensor -> ``describe()``), where it
    came from, and when any sensor is calibrated and ``before`` is given (it runs the same check uncalibrated), the
    side-by-side table (``before_after``, :func:`imurig.rig.check.calibration_effect.before_after`). An uncalibrated
    run that fails (its raw samples too far off to align, say) is said in ``uncalibrated_error`` and a warning."""
    from imurig.rig.check.calibration_effect import before_after

    applied = {s: describe(c) for s, c in calibrations.items()}
    out: dict = {"applied": applied, "source": source}
    if before is None or not any(c is not None and c.parts for c in calibrations.values()):
        return out
    try:
        out["before_after"] = before_after(before(), after, applied)
    except InputError as exc:
        out["uncalibrated_error"] = str(exc)
        after["warnings"].append(f"the uncalibrated check (for the before/after table) failed: {exc}")
    return out


# --- the whole check --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class CheckResult:
    """What :func:`check_one` found. ``metrics``: the JSON-able summary (``metrics.json``); the arrays are for a
    report: ``t_ref_s`` (M,) reference times, ``errors_deg[name][total|heading|inclination]`` (M,),
    ``scored`` (M,) bool, ``series[name]`` (M, 4) each estimate ``q_lab_sensor``, ``sync`` the time-offset search
    (lags and correlation; None if not measured), ``speed_ref_rad_s`` (M,) and ``speed_imu_rad_s`` (N,) the
    low-passed angular speeds, ``t_imu_on_ref_s`` (N,) the IMU times on the reference clock. ``notes``: what the
    IMU loader said (decoder health, a cut recording)."""

    metrics: dict
    t_ref_s: np.ndarray
    errors_deg: dict[str, dict[str, np.ndarray]]
    scored: np.ndarray
    series: dict[str, np.ndarray]
    sync: align.TimeOffset | None
    speed_ref_rad_s: np.ndarray
    speed_imu_rad_s: np.ndarray
    t_imu_on_ref_s: np.ndarray
    notes: tuple[str, ...] = field(default_factory=tuple)

    @property
    def warnings(self) -> list[str]:
        return self.metrics["warnings"]


def check_one(imu_path: str | Path, ref_path: str | Path, params: CheckParams | None = None,
              progress: Callable[[str], None] | None = None) -> CheckResult:
    """Score the IMU of ``imu_path`` against the reference of ``ref_path`` (see the module docstring).

    ``progress(step)`` is called after each of :data:`CHECK_STEPS`. Raises :class:`InputError` for inputs that
    cannot be checked (naming the file or the parameter); what is only doubtful becomes a warning in the metrics.
    """
    from imurig.drivers.inputs import open_samples
    from imurig.drivers.samples_csv import check_csv_seconds

    def step(what: str) -> None:
        if progress is not None:
            progress(what)

    params = CheckParams() if params is None else params
    imu_path, ref_path = Path(imu_path), Path(ref_path)
    block = open_samples(imu_path, params.protocol, params.port)
    check_csv_seconds(imu_path, block.t_s)
    block = calibrated_block(block, params.calibration)     # before everything: every step sees corrected samples
    ref = load_reference(ref_path, params.markers, params.marker_unit, params.static_s)
    step(CHECK_STEPS[0])
    warnings: list[str] = list(ref.notes)
    imu_motion, ref_motion = Motion.of_imu(block), Motion.of_reference(ref)
    same_file = ref.given_alignment and imu_path.resolve() == ref.path.resolve()
    clock = synchronise(imu_motion, ref_motion, max_lag_s=params.max_lag_s, time_offset_s=params.time_offset_s,
                        drift=params.drift, keep_given=same_file)
    warnings += clock.warnings
    out: dict = {"imu": str(imu_path), "reference": str(ref_path), "reference_kind": ref.kind, **clock.as_metrics()}
    step(CHECK_STEPS[1])

    mount = mount_rotation(imu_motion, clock, ref_motion, given=ref.given_alignment, with_bias=params.gyro_bias_term)
    warnings += mount.warnings
    out.update(mount.as_metrics())
    step(CHECK_STEPS[2])

    q_ref = quat.multiply(ref.q_lab_body, mount.q_cluster_sensor)          # q_lab_sensor at the reference times
    valid_ref = np.isfinite(q_ref).all(axis=1)
    movement = ref.movement if ref.movement is not None else metrics.movement_mask(ref.t_s, ref_motion.rate_rad_s)
    out["movement_mask"] = "reference file" if ref.movement is not None else \
        f"|ω| > {metrics.MOVING_RATE_RAD_S} rad/s dilated {metrics.MOVEMENT_DILATE_S} s"
    out["reference_gap_fraction"] = float(1.0 - valid_ref.mean())
    coverage = reference_coverage(clock.t_imu_on_ref_s, ref.t_s, valid_ref)
    out["reference_coverage"] = coverage
    # said whenever part of the IMU's time has no reference (nothing to say when it all has)
    notes = (*block.notes, coverage_line(coverage, ref_path)) if coverage["fraction"] < FULL_COVERAGE else block.notes
    if coverage["fraction"] < MIN_COVERAGE:
        warnings.append(f"only {coverage['fraction']:.0%} of the IMU's time has a reference (a cut or short "
                        f"capture?); the scores speak for that part alone")
    if ref.marker_residual_m is not None:
        res = ref.marker_residual_m[np.isfinite(ref.marker_residual_m)]
        out["marker_residual_rms_mm"] = {"median": float(np.median(res) * 1e3), "max": float(res.max() * 1e3)}

    names = list(params.estimators or ())
    if not names:
        names, more = default_estimators(block, str(imu_path))
        warnings += more
    bias, more = gyro_bias(block, params.bias)
    warnings += more
    out["gyro_bias_rad_s"] = bias.bias_rad_s
    out["gyro_bias_source"] = bias.summary()
    # With a BROAD reference (ENU, heading from magnetic north) an estimator that reads the magnetometer is
    # scored as it is; one without has an arbitrary heading, fitted. A lab frame is unknown: fit the rotation.
    has_mag = block.mag is not None and np.isfinite(block.mag).all()
    fit_mode = ("given" if has_mag else "heading") if ref.kind == "broad" else "full"
    target = Target(ref.t_s, q_ref, movement & valid_ref, fit_mode, str(ref_path))
    if params.estimate_path is not None:
        series, alignments, more = given_estimate(params.estimate_path, clock, target,
                                                  heading_only=ref.kind == "broad")
    else:
        series, alignments, more = run_estimators(block, names, clock, target, bias.bias_rad_s)
    warnings += more
    step(CHECK_STEPS[3])

    up = "z" if ref.kind == "broad" else params.lab_up
    scores = score(ref.t_s, series, alignments, q_ref, movement, up)
    out["lab_up"] = up
    primary = next(iter(scores.per_estimate))
    best = scores.per_estimate[primary]
    out["estimator"] = primary
    for k in ("rmse_total_deg", "rmse_heading_deg", "rmse_inclination_deg", "drift_deg_per_min", "samples_scored"):
        out[k] = best[k]
    out["max_error_deg"] = best["max_total_deg"]
    out["q_refomc_refimu"] = best["alignment"]["q_refomc_refimu"]
    out["estimators"] = scores.per_estimate
    out["warnings"] = warnings
    if out["samples_scored"] == 0:
        raise InputError(f"{imu_path} against {ref_path}: no sample to score (the IMU and the reference do not "
                         f"overlap in movement)")
    out["calibration"] = calibration_metrics(
        {block.sensor_id or imu_path.stem: params.calibration}, params.calibration_source, out,
        lambda: check_one(imu_path, ref_path, replace(params, calibration=None, calibration_source="")).metrics
        if params.compare_uncalibrated else None)
    step(CHECK_STEPS[4])
    return CheckResult(out, ref.t_s, scores.errors_deg, scores.scored, series, clock.found, ref_motion.speed_rad_s,
                       imu_motion.speed_rad_s, clock.t_imu_on_ref_s, notes)
