"""The check of a whole rig: several IMUs against a reference that measures each body (motion capture).

What a lab with a rig and an optical system asks: how far off is each segment, and each joint? The rig file says
which reference measures each body (``markers = [...]``, a cluster in a C3D/TRC/CSV marker file, or ``reference =
"NAME"``, the ``NAME_qw … NAME_qz`` columns of a reference CSV) and, per joint, its angle convention. The IMUs are
one recording with a port per sensor (each device clock put on the recording's receive clock, as a replay does) or
one file per sensor. The steps are those of the one-sensor check (``rig.check.sensor_check``), per sensor and per body:

1. **One clock offset for the rig.** Each sensor's angular-speed norm is correlated with its body's reference
   (:func:`imurig.rig.check.sensor_check.synchronise`); the correlation curves of all sensors, put on one lag grid, are
   averaged over the lags every sensor's search covers (where one sensor's window ends, the others alone do not
   decide) and the rig's offset is their peak (parabola-refined): one badly moving sensor cannot pull it, and a
   sensor whose own peak is elsewhere is found anyway. Each sensor's offset is then refined to the peak of its own
   curve within :data:`REFINE_WINDOW_S` of the rig's (USB adapters add their own latency), reported, and used.
2. **Each sensor-to-cluster rotation** ``q_cluster_sensor`` (Wahba over the moving samples).
3. **Estimators** per sensor, side by side (gyro-only ones started at the reference; the others fitted to the lab
   frame), or a given orientation series per sensor.
4. **Each body's errors** (the BROAD metrics, as the one-sensor check) and **each joint's**: the rotation error of
   ``q_parent_child`` (IMU against reference, ``rmse_deg``), which a common rotation of both bodies' frames does not
   change (heading-free by construction), and the RMSE of each joint angle (``rig.joints``), both over the samples
   where either body moves. The joint's anatomical frames are the rig file's: a body's orientation is
   ``q_lab_sensor ⊗ q_body_sensor⁻¹`` for the IMU and ``q_lab_cluster ⊗ q_cluster_sensor ⊗ q_body_sensor⁻¹`` for the
   reference, so the angles are those of the rig's segments, and the rotation error does not depend on the mounts.

:func:`check_rig` returns a :class:`RigCheckResult` (the metrics for ``metrics.json`` and the arrays a report draws).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from imurig import quat
from imurig.errors import InputError
from imurig.rig.applied_calibration import calibrate_blocks, uncalibrated_rig
from imurig.rig.check import align, metrics
from imurig.rig.check.reference import Reference
from imurig.rig.check.sensor_check import (
    FULL_COVERAGE,
    MIN_COVERAGE,
    CheckParams,
    ClockSync,
    Motion,
    Target,
    calibration_metrics,
    coverage_line,
    default_estimators,
    given_estimate,
    gyro_bias,
    mount_rotation,
    reference_coverage,
    run_estimators,
    score,
    synchronise,
)
from imurig.rig.imu_inputs import load_rig_imus
from imurig.rig.check.joint_heading_check import JointHeadingRun, joint_headed_estimates
from imurig.rig.joints import joint_angles, joint_rotation, rig_joints, rms, rotation_error_deg, wrap_deg
from imurig.rig.model import Rig

#: a sensor's own offset is its correlation peak within this window around the rig's (s)
REFINE_WINDOW_S = 0.05
#: what :func:`check_rig` tells its ``progress`` callback, in order (the per-sensor steps once per sensor)
RIG_STEPS = ("inputs read", "rig clock offset", "per sensor: mount and estimators", "joints")


# --- references ---------------------------------------------------------------------------------------------

def rig_references(rig: Rig, ref_path: str | Path, marker_unit: str | None = None,
                   static_s: tuple[float, float] | None = None) -> tuple[dict[str, Reference], list[str]]:
    """Each body's reference from one file, as the rig file names it: ``({body: Reference}, warnings)``.

    ``markers`` bodies need a marker file (C3D/TRC/CSV), ``reference`` bodies a reference CSV with ``t`` and
    ``NAME_qw … NAME_qz``. A body with a sensor but neither key is left out with a warning; no body with a reference
    is an error naming the keys to add.
    """
    from imurig.rig.check.markers import is_marker_csv, read_markers
    from imurig.rig.check.reference import marker_reference, read_orientation_table

    ref_path = Path(ref_path)
    if not ref_path.is_file():
        raise InputError(f"{ref_path}: no such reference file", param="reference")
    if ref_path.suffix.lower() == ".mcap":                   # the reference a session recorded beside the IMUs
        from imurig.rig.check.recorded_reference import has_recorded_reference, recorded_rig_references

        if not has_recorded_reference(ref_path):
            raise InputError(f"{ref_path}: this recording holds no reference frames (/reference/frames); give a "
                             f"reference file", param="reference")
        return recorded_rig_references(rig, ref_path, static_s)
    with_markers = [b for b in rig.bodies if b.markers is not None]
    with_columns = [b for b in rig.bodies if b.reference is not None]
    warnings = [f"body {b.name!r} (sensor {b.sensor}) has no reference in the rig file (markers = [...] or "
                f"reference = \"NAME\"): not scored" for b in rig.bodies
                if b.sensor is not None and b.markers is None and b.reference is None]
    if not with_markers and not with_columns:
        raise InputError(f"rig {rig.name!r}: no body names its reference; add markers = [\"A1\", \"A2\", \"A3\"] "
                         f"(a cluster in {ref_path.name}) or reference = \"NAME\" (columns NAME_qw..NAME_qz) to the "
                         f"bodies to score", param="rig")
    suffix = ref_path.suffix.lower()
    is_markers = suffix in (".c3d", ".trc") or (suffix == ".csv" and is_marker_csv(ref_path))
    out: dict[str, Reference] = {}
    if with_markers:
        if not is_markers:
            raise InputError(f"{ref_path}: bodies {', '.join(b.name for b in with_markers)} name markers, but this is "
                             f"not a marker file (C3D, TRC, or CSV t,<name>_x,<name>_y,<name>_z,...)",
                             param="reference")
        data = read_markers(ref_path, marker_unit)
        missing = {b.name: [m for m in b.markers if data.index(m) is None] for b in with_markers}
        missing = {k: v for k, v in missing.items() if v}
        if missing:
            said = "; ".join(f"body {k!r}: {', '.join(v)}" for k, v in missing.items())
            raise InputError(f"{ref_path}: marker(s) not in the file: {said}. The file has {', '.join(data.names)}",
                             param="reference")
        for b in with_markers:
            out[b.name] = marker_reference(data.select(b.markers), ref_path, static_s, label=f"body {b.name!r}")
            warnings += list(out[b.name].notes)
    if with_columns:
        if is_markers:
            raise InputError(f"{ref_path}: bodies {', '.join(b.name for b in with_columns)} name quaternion columns "
                             f"(reference = ...), but this is a marker file", param="reference")
        t, table = read_orientation_table(ref_path)
        for b in with_columns:
            if b.reference not in table:
                raise InputError(f"{ref_path}: no columns {b.reference}_qw, {b.reference}_qx, {b.reference}_qy, "
                                 f"{b.reference}_qz for body {b.name!r}; the file has "
                                 f"{', '.join(table) or 'no quaternion columns'}", param="reference")
            out[b.name] = Reference("orientation", ref_path, t, table[b.reference])
    return out, warnings


# --- step 1: one clock for the rig ---------------------------------------------------------------------------

@dataclass(frozen=True)
class RigClock:
    """The rig's time offset ``offset_s`` (to add to the IMU time line) with ``correlation`` the mean correlation
    at its peak, and each sensor's own refined offset ``per_sensor_s`` and :class:`ClockSync` ``clocks``."""

    offset_s: float
    correlation: float
    per_sensor_s: dict[str, float]
    clocks: dict[str, ClockSync]
    warnings: tuple[str, ...] = ()


def _peak(lags: np.ndarray, r: np.ndarray, keep: np.ndarray | None = None) -> tuple[float, float]:
    """(lag, value) of the highest finite point of ``r(lags)`` (within ``keep``), parabola-refined."""
    score_ = np.where(np.isfinite(r) & (True if keep is None else keep), r, -np.inf)
    i = int(np.argmax(score_))
    if not np.isfinite(score_[i]):
        return float("nan"), float("nan")
    frac = 0.0
    if 0 < i < len(r) - 1 and np.isfinite(score_[i - 1]) and np.isfinite(score_[i + 1]):
        den = score_[i - 1] - 2.0 * score_[i] + score_[i + 1]
        if den < 0:
            frac = float(np.clip(0.5 * (score_[i - 1] - score_[i + 1]) / den, -0.5, 0.5))
    step = lags[1] - lags[0] if len(lags) > 1 else 0.0
    return float(lags[i] + frac * step), float(score_[i])


def rig_clock(syncs: dict[str, ClockSync], imu_t: dict[str, np.ndarray], drift: bool = False) -> RigClock:
    """Combine each sensor's clock search into the rig's offset and refine each sensor's within
    :data:`REFINE_WINDOW_S` of it (see the module docstring). ``imu_t``: each sensor's IMU times. Each search's
    :class:`~imurig.rig.check.align.TimeOffset` already holds any ``time_offset_s`` hint (offset and lags alike, see
    :func:`imurig.rig.check.sensor_check.synchronise`). The rig's curve is the mean of the sensors' curves at the lags
    every sensor's search covers; :class:`InputError` names the sensors when there is no such lag."""
    warnings: list[str] = []
    found = {s: c.found for s, c in syncs.items()}
    if drift:       # each sensor has its own line; the rig's offset is their median, for the report
        per = {s: f.offset_s for s, f in found.items()}
        return RigClock(float(np.median(list(per.values()))), float(np.mean([f.peak_correlation for f in
                                                                              found.values()])), per, dict(syncs))
    step = min(f.grid_dt_s for f in found.values())
    lo = min(f.lags_s[0] for f in found.values())
    hi = max(f.lags_s[-1] for f in found.values())
    grid = lo + step * np.arange(int(round((hi - lo) / step)) + 1)
    stack = np.vstack([np.interp(grid, f.lags_s, np.where(np.isfinite(f.correlation), f.correlation, -1.0),
                                 left=np.nan, right=np.nan) for f in found.values()])
    common = np.isfinite(stack).all(axis=0)     # where one sensor's window ends, the others alone must not decide
    if not common.any():
        spans = ", ".join(f"{s} [{f.lags_s[0]:+.3f}, {f.lags_s[-1]:+.3f}] s" for s, f in found.items())
        raise InputError(f"the clock searches of sensors {', '.join(found)} share no candidate offset ({spans}); "
                         f"give time_offset_s or a larger max_lag_s", param="time_offset_s")
    mean = stack.mean(axis=0)                  # NaN wherever a sensor's search has no value
    lag, r = _peak(grid, mean)
    offset = lag
    per: dict[str, float] = {}
    clocks: dict[str, ClockSync] = {}
    for s, f in found.items():
        own, r_own = _peak(f.lags_s, f.correlation, np.abs(f.lags_s - lag) <= REFINE_WINDOW_S)
        if not np.isfinite(own):
            warnings.append(f"sensor {s}: no correlation peak within {REFINE_WINDOW_S * 1e3:g} ms of the rig's "
                            f"offset; the rig's is used")
            own = lag
        elif abs(f.offset_s - own) > 2 * f.grid_dt_s:
            warnings.append(f"sensor {s}: its own best offset ({f.offset_s * 1e3:.1f} ms) is not the rig's "
                            f"({offset * 1e3:.1f} ms); the peak near the rig's is used ({own * 1e3:.1f} ms)")
        t_off = align.TimeOffset(own, r_own, f.grid_dt_s, f.lags_s, f.correlation,
                                 t0_imu_s=f.t0_imu_s, warnings=list(f.warnings))
        per[s] = t_off.offset_s
        clocks[s] = ClockSync(t_off, False, t_off.to_reference_clock(imu_t[s]))
    return RigClock(float(offset), float(r), per, clocks, tuple(warnings))


# --- the whole check -----------------------------------------------------------------------------------------

@dataclass(frozen=True)
class BodyArrays:
    """One scored body: ``errors_deg[estimator][total|heading|inclination]`` (M,), ``scored`` (M,) bool,
    ``series[estimator]`` (M, 4) the IMU's ``q_lab_sensor``, ``q_ref_sensor`` (M, 4) the reference's, ``movement``."""

    sensor: str
    errors_deg: dict[str, dict[str, np.ndarray]]
    scored: np.ndarray
    series: dict[str, np.ndarray]
    q_ref_sensor: np.ndarray
    movement: np.ndarray


@dataclass(frozen=True)
class JointArrays:
    """One scored joint: ``error_deg[estimator]`` (M,) the rotation error, ``angles_imu[estimator][name]`` and
    ``angles_ref[name]`` (M,) degrees, ``mask`` (M,) the samples scored."""

    parent: str
    error_deg: dict[str, np.ndarray]
    angles_imu: dict[str, dict[str, np.ndarray]]
    angles_ref: dict[str, np.ndarray]
    mask: np.ndarray


@dataclass(frozen=True)
class RigCheckResult:
    """What :func:`check_rig` found: ``metrics`` (``metrics.json``), ``t_ref_s`` (M,) the reference times, the
    arrays per body and per joint, and the IMU loader's ``notes``."""

    metrics: dict
    t_ref_s: np.ndarray
    bodies: dict[str, BodyArrays]
    joints: dict[str, JointArrays]
    notes: tuple[str, ...] = ()

    @property
    def warnings(self) -> list[str]:
        return self.metrics["warnings"]


def _pooled(per_body: dict[str, dict]) -> dict:
    """Rig-wide figures of one estimator: RMSEs pooled over the bodies (weighted by their scored samples), the
    largest error, the mean drift."""
    n = np.array([b["samples_scored"] for b in per_body.values()], dtype=np.float64)
    out: dict = {"samples_scored": int(n.sum())}
    for k in ("rmse_total_deg", "rmse_heading_deg", "rmse_inclination_deg"):
        v = np.array([b[k] for b in per_body.values()], dtype=np.float64)
        ok = np.isfinite(v) & (n > 0)
        out[k] = float(np.sqrt(np.sum(n[ok] * v[ok] ** 2) / n[ok].sum())) if ok.any() else float("nan")
    out["max_total_deg"] = float(np.nanmax([b["max_total_deg"] for b in per_body.values()]))
    out["drift_deg_per_min"] = float(np.nanmean([b["drift_deg_per_min"] for b in per_body.values()]))
    return out


def check_rig(rig: Rig, imu_items: list[str] | tuple[str, ...], ref_path: str | Path,
              params: CheckParams | None = None, *, ports: dict[str, str] | None = None,
              estimates: dict[str, str | Path] | None = None, rig_path: str | Path | None = None,
              progress: Callable[[str], None] | None = None) -> RigCheckResult:
    """Check every body and joint of ``rig`` (see the module docstring).

    Parameters
    ----------
    rig : the rig, each scored body naming its reference (``markers`` or ``reference``).
    imu_items : one recording with a port per sensor, or ``SENSOR=PATH`` items (:func:`load_rig_imus`).
    ref_path : the reference file: markers (C3D/TRC/CSV) or a reference CSV ``t, NAME_qw..NAME_qz``.
    params : as for the one-sensor check (``markers``, ``port`` and ``estimate_path`` are not used: the rig file
        names each body's markers, ``ports`` each sensor's port and ``estimates`` each sensor's orientation CSV).
    estimates : sensor id -> orientation CSV (``t,qw,qx,qy,qz`` on that sensor's IMU time line) to score instead
        of estimating (every scored sensor needs one).
    progress : called with each step's name.

    The rig file's ``[sensor.ID]`` tables (``rig.calibrations``) correct each sensor's samples first; with any,
    the same check runs on the raw samples too and the metrics hold both side by side (``calibration``,
    ``rig.check.calibration_effect``; ``params.compare_uncalibrated``).
    """
    def step(what: str) -> None:
        if progress is not None:
            progress(what)

    params = CheckParams() if params is None else params
    if not params.rig_calibration:
        rig = uncalibrated_rig(rig)
    blocks, notes, imu_label = load_rig_imus(rig, imu_items, params.protocol, ports)
    blocks = calibrate_blocks(rig.calibrations, blocks)       # the rig file's [sensor.ID] tables, before all
    refs, warnings = rig_references(rig, ref_path, params.marker_unit, params.static_s)
    pairs = [(b.name, b.sensor) for b in rig.bodies if b.sensor is not None and b.name in refs and b.sensor in blocks]
    if not pairs:
        raise InputError(f"rig {rig.name!r}: no body has both an IMU input and a reference (sensors given: "
                         f"{', '.join(blocks) or 'none'}; bodies with a reference: {', '.join(refs)})", param="imu")
    warnings += [f"body {b!r}: reference given but no IMU input for sensor {s}" for b, s in
                 ((b.name, b.sensor) for b in rig.bodies if b.name in refs) if s not in blocks]
    if estimates is not None:
        missing = [s for _, s in pairs if s not in estimates]
        if missing:
            raise InputError(f"estimates: no orientation file for sensor(s) {', '.join(missing)}", param="estimates")
    t_ref = refs[pairs[0][0]].t_s
    for b, _ in pairs:
        if len(refs[b].t_s) != len(t_ref) or not np.allclose(refs[b].t_s, t_ref):
            raise InputError(f"{ref_path}: body {b!r} has other reference times than {pairs[0][0]!r}; a rig's "
                             f"reference is one file on one clock", param="reference")
    step(RIG_STEPS[0])

    imu_motion = {s: Motion.of_imu(blocks[s]) for _, s in pairs}
    ref_motion = {b: Motion.of_reference(refs[b]) for b, _ in pairs}
    syncs = {}
    for b, s in pairs:
        try:
            syncs[s] = synchronise(imu_motion[s], ref_motion[b], max_lag_s=params.max_lag_s,
                                   time_offset_s=params.time_offset_s, drift=params.drift)
        except InputError as exc:
            raise InputError(f"sensor {s} (body {b!r}): {exc}", param=exc.param) from None
    clock = rig_clock(syncs, {s: blocks[s].t_s for _, s in pairs}, drift=params.drift)
    warnings += list(clock.warnings)
    step(RIG_STEPS[1])

    names = list(params.estimators or ())
    if estimates is not None:
        names = ["given"]
    elif not names:
        lists = [default_estimators(blocks[s], f"sensor {s}") for _, s in pairs]
        names = [n for n in lists[0][0] if all(n in got for got, _ in lists)]
        warnings += sorted({w for _, more in lists for w in more})
    biases = {s: gyro_bias(blocks[s], params.bias) for s in blocks}
    held = JointHeadingRun()
    if params.joint_heading and estimates is None:
        held = joint_headed_estimates(rig, blocks, clock.clocks, names,
                                      {s: bias.bias_rad_s for s, (bias, _) in biases.items()}, t_ref)
        notes += held.notes
    bodies_out: dict[str, dict] = {}
    per_est: dict[str, dict[str, dict]] = {n: {} for n in names}
    arrays: dict[str, BodyArrays] = {}
    for b, s in pairs:
        ref, c = refs[b], clock.clocks[s]
        warnings += [f"sensor {s}: {w}" for w in c.warnings]
        try:
            mount = mount_rotation(imu_motion[s], c, ref_motion[b], with_bias=params.gyro_bias_term)
        except InputError as exc:
            raise InputError(f"sensor {s} (body {b!r}): {exc}", param=exc.param) from None
        warnings += [f"sensor {s}: {w}" for w in mount.warnings]
        q_ref = quat.multiply(ref.q_lab_body, mount.q_cluster_sensor)
        valid = np.isfinite(q_ref).all(axis=1)
        coverage = reference_coverage(c.t_imu_on_ref_s, ref.t_s, valid)
        if coverage["fraction"] < FULL_COVERAGE:       # as check says it of one IMU: only that part is scored
            notes.append(f"sensor {s}: {coverage_line(coverage, f'{ref_path} (body {b})')}")
        if coverage["fraction"] < MIN_COVERAGE:
            warnings.append(f"sensor {s}: only {coverage['fraction']:.0%} of its time has a reference (a cut or "
                            f"short capture?); its scores speak for that part alone")
        movement = metrics.movement_mask(ref.t_s, ref_motion[b].rate_rad_s) & valid
        target = Target(ref.t_s, q_ref, movement, "full", f"{ref_path} (body {b})")
        bias, more = biases[s]
        warnings += [f"sensor {s}: {w}" for w in more]
        if estimates is not None:
            series, alignments, more = given_estimate(Path(estimates[s]), c, target, heading_only=False)
            series = {"given": next(iter(series.values()))}
            alignments = {"given": next(iter(alignments.values()))}
        else:
            series, alignments, more = run_estimators(blocks[s], names, c, target, bias.bias_rad_s,
                                                      {n: r[s] for n, r in held.raw.items() if s in r})
        warnings += [f"sensor {s}: {w}" for w in more]
        scores = score(ref.t_s, series, alignments, q_ref, movement, params.lab_up)
        primary = scores.per_estimate[names[0]]
        out = {"sensor": s, "time_offset_s": clock.per_sensor_s[s],
               "time_sync_correlation": c.found.peak_correlation, **mount.as_metrics(),
               **{k: primary[k] for k in ("rmse_total_deg", "rmse_heading_deg", "rmse_inclination_deg",
                                          "max_total_deg", "drift_deg_per_min", "samples_scored")},
               "gyro_bias_rad_s": bias.bias_rad_s, "gyro_bias_source": bias.summary(),
               "reference_gap_fraction": float(1.0 - valid.mean()), "reference_coverage": coverage,
               "estimators": scores.per_estimate}
        if ref.marker_residual_m is not None:
            res = ref.marker_residual_m[np.isfinite(ref.marker_residual_m)]
            out["marker_residual_rms_mm"] = {"median": float(np.median(res) * 1e3), "max": float(res.max() * 1e3)}
        bodies_out[b] = out
        for n in names:
            per_est[n][b] = scores.per_estimate[n]
        arrays[b] = BodyArrays(s, scores.errors_deg, scores.scored, series, q_ref, movement)
        step(f"{RIG_STEPS[2]}: {s}")

    joints_out: dict[str, dict] = {}
    joint_est: dict[str, dict[str, dict]] = {n: {} for n in names}
    joint_arrays: dict[str, JointArrays] = {}
    for j in rig_joints(rig, set(arrays)):
        pa, ch = arrays[j.parent], arrays[j.child]
        q_bs_p, q_bs_c = rig.body(j.parent).q_body_sensor, rig.body(j.child).q_body_sensor
        body_ref_p = quat.multiply(pa.q_ref_sensor, quat.conjugate(q_bs_p))
        body_ref_c = quat.multiply(ch.q_ref_sensor, quat.conjugate(q_bs_c))
        rel_ref = joint_rotation(body_ref_p, body_ref_c)
        angles_ref = joint_angles(j, rel_ref)
        mask = (pa.movement | ch.movement) & np.isfinite(rel_ref).all(axis=1)
        errs, angles_imu = {}, {}
        for n in names:
            rel = joint_rotation(quat.multiply(pa.series[n], quat.conjugate(q_bs_p)),
                                 quat.multiply(ch.series[n], quat.conjugate(q_bs_c)))
            errs[n] = rotation_error_deg(rel, rel_ref)
            angles_imu[n] = joint_angles(j, rel)
            ok = mask & np.isfinite(errs[n])
            joint_est[n][j.child] = {
                "parent": j.parent, "rmse_deg": rms(errs[n], ok),
                "max_deg": float(np.max(errs[n][ok])) if ok.any() else float("nan"),
                "angle_rmse_deg": {a: rms(wrap_deg(angles_imu[n][a] - angles_ref[a]), ok) for a in angles_ref},
                "samples_scored": int(ok.sum())}
        joints_out[j.child] = {**joint_est[names[0]][j.child],
                               "angles": j.angles or ("hinge" if j.hinge_axis is not None else None),
                               "heading": held.joints.get(j.child, {})}
        joint_arrays[j.child] = JointArrays(j.parent, errs, angles_imu, angles_ref, mask)
    step(RIG_STEPS[3])

    estimators_out = {n: {**_pooled(per_est[n]), "bodies": per_est[n], "joints": joint_est[n]} for n in names}
    m: dict = {"rig": str(rig_path) if rig_path else rig.name, "imu": imu_label, "reference": str(ref_path),
               "reference_kind": refs[pairs[0][0]].kind, "time_offset_s": clock.offset_s,
               "time_sync_correlation": clock.correlation, "estimator": names[0],
               **{k: estimators_out[names[0]][k] for k in ("rmse_total_deg", "rmse_heading_deg",
                                                           "rmse_inclination_deg", "max_total_deg",
                                                           "drift_deg_per_min", "samples_scored")},
               "bodies": bodies_out, "joints": joints_out, "estimators": estimators_out, "lab_up": params.lab_up,
               "movement_mask": f"|ω_ref| > {metrics.MOVING_RATE_RAD_S} rad/s dilated {metrics.MOVEMENT_DILATE_S} s",
               "warnings": warnings}
    if m["samples_scored"] == 0:
        raise InputError(f"{imu_label} against {ref_path}: no sample to score (the IMUs and the reference do not "
                         f"overlap in movement)")
    m["calibration"] = calibration_metrics(
        {s: rig.calibrations.get(s) for s in rig.sensors}, str(rig_path or rig.name), m,
        (lambda: check_rig(uncalibrated_rig(rig), imu_items, ref_path, params, ports=ports, estimates=estimates,
                           rig_path=rig_path).metrics) if params.compare_uncalibrated else None)
    return RigCheckResult(m, t_ref, arrays, joint_arrays, tuple(notes))


__all__ = ["BodyArrays", "JointArrays", "REFINE_WINDOW_S", "RIG_STEPS", "RigCheckResult", "RigClock", "check_rig",
           "rig_clock", "rig_references"]
