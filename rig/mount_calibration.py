"""Sensor-to-segment calibration without markers: the mounts ``q_body_sensor`` of a rig from its IMUs alone.

Two sources of information, used together where both are there:

- **A static pose** whose segment orientations the rig file states (``pose = [w, x, y, z]`` per body, the
  N-pose/T-pose ``q_ref_body_pose``; identity by default). At rest each accelerometer measures the upward specific
  force, so the sensor's up axis ``u_s`` (the mean accelerometer direction over the window) must map onto the body's
  up axis in that pose, ``u_b = q_ref_body_pose⁻¹ ⊗ z``. Gravity fixes two of the mount's three degrees of freedom;
  the rotation about the vertical needs a second direction.
- **A hinge** (``hinge = true`` on the child): the joint axis in both sensor frames from the two gyros alone
  (Seel, Raisch, Schauer, *IMU-based joint angle measurement for gait analysis*, Sensors 14, 2014): a rigid hinge
  lets the two segments' rates differ only along the axis, so ``|ω₁ × j₁| = |ω₂ × j₂|`` at every instant. The two
  unit axes (spherical coordinates, four unknowns) minimise the squared residuals (``scipy.optimize.least_squares``
  from the best few of a coarse grid of axis pairs). Olsson, Kok, Seel, Halvorsen, *Robust plug-and-play joint
  axis estimation using inertial sensors*, Sensors 20, 2020, add an accelerometer term (used when both sensors
  have one); ``qmt.jointAxisEstHingeOlsson`` is compared with this in the tests. The axis maps onto the rig's
  ``hinge_axis`` in both bodies' frames; its sign (which the constraint cannot tell) is the one closest to the
  mount the rig file had.

A body with both: the mount that maps the hinge axis exactly and the up axis as closely as it can (TRIAD, the
axis first: it is the better determined in motion). With one: the smallest change of the rig file's mount that
satisfies it. With neither: the rig file's mount, kept. Every change is reported in degrees.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from imurig import quat
from imurig.drivers.sample import SampleBlock
from imurig.errors import InputError
from imurig.rig.model import Rig

#: a sample is at rest below this angular speed (rad/s) and within this share of 1 g
REST_RATE_RAD_S = 0.15
REST_ACCEL_SHARE = 0.1
GRAVITY_M_S2 = 9.81
MIN_STATIC_S = 1.0
#: hinge fit: samples where either segment turns faster than this (rad/s), at most this many (evenly thinned)
HINGE_MIN_RATE_RAD_S = 0.5
HINGE_MAX_SAMPLES = 6000
#: a hinge axis and the static up axis must make the rig file's angle to within this (deg) to be used together
CONSISTENT_DEG = 15.0
#: Olsson et al.'s weight ratio of the gyro to the accelerometer residual (their default)
OLSSON_W0 = 50.0


@dataclass(frozen=True)
class HingeFit:
    """Joint axis of a hinge in the parent's and the child's sensor frames (unit (3,) each), the RMS of the gyro
    constraint residual (rad/s), the samples used, and whether the accelerometers were used (the signs agree)."""

    j_parent: np.ndarray
    j_child: np.ndarray
    residual_rad_s: float
    n_samples: int
    with_accel: bool = False


def _axis(phi: float, theta: float) -> np.ndarray:
    return np.array([np.cos(phi) * np.cos(theta), np.cos(phi) * np.sin(theta), np.sin(phi)])


def _spherical(v: np.ndarray) -> tuple[float, float]:
    v = v / np.linalg.norm(v)
    return float(np.arcsin(np.clip(v[2], -1, 1))), float(np.arctan2(v[1], v[0]))


def hinge_axes(gyro_parent_rad_s: np.ndarray, gyro_child_rad_s: np.ndarray, accel_parent_m_s2: np.ndarray | None = None,
               accel_child_m_s2: np.ndarray | None = None, gyro_weight_ratio: float = OLSSON_W0) -> HingeFit:
    """The hinge axis in both sensor frames from the two sensors at common times ((N, 3) each; rates in rad/s, bias
    removed): least squares of the gyro residual ``|ω₁ × j₁| − |ω₂ × j₂|`` (Seel et al. 2014) and, with both
    accelerometers, Olsson et al.'s (2020) ``a₁·j₁ − a₂·j₂`` (a sensor near the joint feels the same acceleration
    along its axis), weighted ``√w0`` and ``1/√w0`` (``w0 = gyro_weight_ratio``, their default 50). Gyro alone
    leaves each axis' sign open; with accelerometers the two signs agree (the same physical axis), up to a common
    flip (see :func:`calibrate`). Raises :class:`InputError` when the joint barely moves."""
    from scipy.optimize import least_squares

    w1 = np.asarray(gyro_parent_rad_s, dtype=np.float64)
    w2 = np.asarray(gyro_child_rad_s, dtype=np.float64)
    use_acc = accel_parent_m_s2 is not None and accel_child_m_s2 is not None
    ok = np.isfinite(w1).all(axis=1) & np.isfinite(w2).all(axis=1)
    if use_acc:
        a1 = np.asarray(accel_parent_m_s2, dtype=np.float64)
        a2 = np.asarray(accel_child_m_s2, dtype=np.float64)
        ok &= np.isfinite(a1).all(axis=1) & np.isfinite(a2).all(axis=1)
    ok &= (np.linalg.norm(w1, axis=1) > HINGE_MIN_RATE_RAD_S) | (np.linalg.norm(w2, axis=1) > HINGE_MIN_RATE_RAD_S)
    idx = np.flatnonzero(ok)
    if len(idx) < 100:
        raise InputError(f"too little motion to find a hinge axis: {len(idx)} samples turn faster than "
                         f"{HINGE_MIN_RATE_RAD_S:g} rad/s (need 100); flex and extend the joint a few times")
    if len(idx) > HINGE_MAX_SAMPLES:
        idx = idx[np.linspace(0, len(idx) - 1, HINGE_MAX_SAMPLES).astype(int)]
    a, b = w1[idx], w2[idx]
    wg, wa = np.sqrt(gyro_weight_ratio), 1.0 / np.sqrt(gyro_weight_ratio)
    if use_acc:
        aa, ab = a1[idx], a2[idx]

    def residual(x):
        j1, j2 = _axis(x[0], x[1]), _axis(x[2], x[3])
        e = np.linalg.norm(np.cross(a, j1), axis=1) - np.linalg.norm(np.cross(b, j2), axis=1)
        if not use_acc:
            return e
        return np.concatenate([wg * e, wa * (aa @ j1 - ab @ j2)])

    # The cost has local minima: score a coarse grid of axis pairs (13 directions of a half sphere for the parent;
    # both signs for the child when the accelerometers tie the signs), then refine the best few.
    dirs = np.array([v for v in np.array(np.meshgrid([-1, 0, 1], [-1, 0, 1], [-1, 0, 1])).reshape(3, -1).T
                     if np.any(v) and tuple(v) > tuple(-v)], dtype=np.float64)
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    child_dirs = np.vstack([dirs, -dirs]) if use_acc else dirs
    n1 = np.linalg.norm(np.cross(a[:, None, :], dirs[None]), axis=2)            # (N, 13)
    n2 = np.linalg.norm(np.cross(b[:, None, :], child_dirs[None]), axis=2)      # (N, 13 or 26)
    cost = wg ** 2 * ((n1[:, :, None] - n2[:, None, :]) ** 2).sum(axis=0)
    if use_acc:
        cost = cost + wa ** 2 * (((aa @ dirs.T)[:, :, None] - (ab @ child_dirs.T)[:, None, :]) ** 2).sum(axis=0)
    best = None
    for flat in np.argsort(cost, axis=None)[:4]:
        i, k = np.unravel_index(flat, cost.shape)
        x0 = np.array([*_spherical(dirs[i] + 1e-3), *_spherical(child_dirs[k] + 1e-3)])
        fit = least_squares(residual, x0, method="lm", xtol=1e-12, ftol=1e-12)
        if best is None or fit.cost < best.cost:
            best = fit
    j1, j2 = _axis(best.x[0], best.x[1]), _axis(best.x[2], best.x[3])
    gyro_res = np.linalg.norm(np.cross(a, j1), axis=1) - np.linalg.norm(np.cross(b, j2), axis=1)
    return HingeFit(j1, j2, float(np.sqrt(np.mean(gyro_res ** 2))), len(idx), use_acc)


def static_window(blocks: dict[str, SampleBlock], min_s: float = MIN_STATIC_S) -> tuple[float, float]:
    """The first window of at least ``min_s`` s (on the blocks' common time line) where every sensor rests: gyro
    below :data:`REST_RATE_RAD_S` and accelerometer within :data:`REST_ACCEL_SHARE` of 1 g. InputError if none."""
    lead = next(iter(blocks.values()))
    t = lead.t_s
    rest = np.ones(len(t), dtype=bool)
    for s, b in blocks.items():
        if b.accel_m_s2 is None:
            raise InputError(f"sensor {s}: no accelerometer; a static-pose calibration needs it", param="imu")
        still = (np.linalg.norm(b.gyro_rad_s, axis=1) < REST_RATE_RAD_S) & \
            (np.abs(np.linalg.norm(b.accel_m_s2, axis=1) / GRAVITY_M_S2 - 1.0) < REST_ACCEL_SHARE)
        rest &= np.interp(t, b.t_s, still.astype(np.float64), left=0.0, right=0.0) > 0.999
    start = None
    for k in range(len(t)):
        if rest[k]:
            start = t[k] if start is None else start
            if t[k] - start >= min_s:
                end = k
                while end + 1 < len(t) and rest[end + 1]:
                    end += 1
                return float(start), float(t[end])
        else:
            start = None
    raise InputError(f"no static pose: no {min_s:g} s where every sensor rests (gyro < {REST_RATE_RAD_S:g} rad/s, "
                     f"|accel| within {REST_ACCEL_SHARE:.0%} of 1 g); record the rig standing still in its "
                     f"calibration pose, or give the window (static)", param="static_s")


#: a static window the user names: at least this share of each sensor's samples in it must be still
MIN_STILL_SHARE = 0.9


def _check_still(block: SampleBlock, window: tuple[float, float], sensor: str) -> None:
    """Raise :class:`InputError` naming the window and the sensor when the sensor moves in ``window`` (s): fewer
    than :data:`MIN_STILL_SHARE` of its samples there are still (gyro below :data:`REST_RATE_RAD_S`, accelerometer
    within :data:`REST_ACCEL_SHARE` of 1 g). A moving "static" pose gives mounts off by the motion's tilt."""
    sel = (block.t_s >= window[0]) & (block.t_s <= window[1])
    if sel.sum() < 2 or block.accel_m_s2 is None:
        return            # said by the caller (no accelerometer samples in the window)
    g, a = block.gyro_rad_s[sel], block.accel_m_s2[sel]
    rate = np.linalg.norm(g, axis=1)
    tilt = np.abs(np.linalg.norm(a, axis=1) / GRAVITY_M_S2 - 1.0)
    still = float(((rate < REST_RATE_RAD_S) & (tilt < REST_ACCEL_SHARE)).mean())
    if still < MIN_STILL_SHARE:
        raise InputError(f"static window {window[0]:g}-{window[1]:g} s: sensor {sensor} moves there (only "
                         f"{still:.0%} of its samples are still: |ω| < {REST_RATE_RAD_S:g} rad/s and |accel| within "
                         f"{REST_ACCEL_SHARE:.0%} of 1 g; max |ω| {np.nanmax(rate):.3g} rad/s); give a window where "
                         f"the rig stands still, or none to find one", param="static_s")


def _shortest(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation taking unit ``a`` onto unit ``b``."""
    a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
    c = float(np.dot(a, b))
    if c < -1 + 1e-12:                       # opposite: turn half way about any perpendicular
        p = np.cross(a, [1.0, 0.0, 0.0])
        p = p if np.linalg.norm(p) > 1e-6 else np.cross(a, [0.0, 1.0, 0.0])
        return np.array([0.0, *(p / np.linalg.norm(p))])
    q = np.array([1.0 + c, *np.cross(a, b)])
    return q / np.linalg.norm(q)


def _triad(s1: np.ndarray, s2: np.ndarray, b1: np.ndarray, b2: np.ndarray) -> np.ndarray:
    """``q_body_sensor`` mapping sensor ``s1`` exactly onto body ``b1`` and ``s2`` as closely as can be onto
    ``b2``."""
    def frame(x, y):
        x = x / np.linalg.norm(x)
        z = np.cross(x, y)
        z /= np.linalg.norm(z)
        return np.column_stack([x, np.cross(z, x), z])

    return quat.from_matrix(frame(b1, b2) @ frame(s1, s2).T)


@dataclass(frozen=True)
class BodyCalibration:
    """What :func:`calibrate` did for one body: ``method`` (``static``, ``hinge``, ``static+hinge``, ``kept``), the
    new mount, its change from the rig file's (deg), and the evidence (``up_sensor`` the static up axis in the
    sensor frame, ``hinge_axis_sensor`` the hinge axis in it, ``hinge_joint`` the child naming the hinge)."""

    body: str
    sensor: str
    method: str
    q_body_sensor: np.ndarray
    change_deg: float
    up_sensor: np.ndarray | None = None
    hinge_axis_sensor: np.ndarray | None = None
    hinge_joint: str | None = None


@dataclass(frozen=True)
class Calibration:
    """The rig with the calibrated mounts, what was done per body, each hinge fit (by child body), the static
    window used (s on the IMU time line, or None) and the warnings."""

    rig: Rig
    bodies: dict[str, BodyCalibration]
    hinges: dict[str, HingeFit]
    static_window_s: tuple[float, float] | None
    warnings: tuple[str, ...] = ()

    def as_dict(self) -> dict:
        return {"static_window_s": self.static_window_s,
                "bodies": {b: {"sensor": c.sensor, "method": c.method, "q_body_sensor": c.q_body_sensor,
                               "change_deg": c.change_deg, "up_sensor": c.up_sensor,
                               "hinge_axis_sensor": c.hinge_axis_sensor, "hinge_joint": c.hinge_joint}
                           for b, c in self.bodies.items()},
                "hinges": {child: {"j_parent_sensor": h.j_parent, "j_child_sensor": h.j_child,
                                   "residual_rad_s": h.residual_rad_s, "samples": h.n_samples}
                           for child, h in self.hinges.items()},
                "warnings": list(self.warnings)}


def _on(t_dst: np.ndarray, v: np.ndarray, t_src: np.ndarray) -> np.ndarray:
    """Vectors ``v`` (N, 3) at ``t_src`` linearly interpolated to ``t_dst`` (NaN outside)."""
    return np.column_stack([np.interp(t_dst, t_src, v[:, k], left=np.nan, right=np.nan) for k in range(3)])


def calibrate(rig: Rig, blocks: dict[str, SampleBlock], *, static: bool = True,
              static_s: tuple[float, float] | None = None, hinges: bool = True,
              bias_rad_s: dict[str, np.ndarray] | None = None) -> Calibration:
    """Calibrate the mounts of ``rig`` from its sensors' samples (``blocks``: sensor id -> block, all on one time
    line, s) — see the module docstring.

    ``static``: use a static pose (``static_s`` its window, default the first where every sensor rests);
    ``hinges``: fit every ``hinge = true`` joint whose two bodies have sensors. ``bias_rad_s``: gyro bias per sensor,
    subtracted before the hinge fit (default: the mean rate over the static window, else none).
    """
    warnings: list[str] = []
    window = None
    if static:
        window = tuple(static_s) if static_s is not None else static_window({s: blocks[s] for s in rig.sensors
                                                                            if s in blocks})
        if static_s is not None:
            for s in rig.sensors:
                if s in blocks:
                    _check_still(blocks[s], window, s)
    bias = dict(bias_rad_s or {})
    up: dict[str, np.ndarray] = {}
    for b in rig.bodies:
        if b.sensor is None or b.sensor not in blocks:
            continue
        blk = blocks[b.sensor]
        if window is not None:
            sel = (blk.t_s >= window[0]) & (blk.t_s <= window[1])
            if sel.sum() < 2 or blk.accel_m_s2 is None:
                raise InputError(f"sensor {b.sensor}: no accelerometer samples in the static window "
                                 f"{window[0]:.3f}–{window[1]:.3f} s", param="static_s")
            a = np.nanmean(blk.accel_m_s2[sel], axis=0)
            up[b.sensor] = a / np.linalg.norm(a)
            bias.setdefault(b.sensor, np.nanmean(blk.gyro_rad_s[sel], axis=0))
    fits: dict[str, HingeFit] = {}
    axis_of: dict[str, tuple[np.ndarray, np.ndarray, str]] = {}     # sensor -> (axis in sensor, in body, joint)
    if hinges:
        for child in rig.bodies:
            if not child.hinge:
                continue
            parent = rig.body(child.parent)
            if parent.sensor is None or child.sensor is None or parent.sensor not in blocks \
                    or child.sensor not in blocks:
                warnings.append(f"hinge {parent.name}–{child.name}: both bodies need a sensor of their own; skipped")
                continue
            bp, bc = blocks[parent.sensor], blocks[child.sensor]
            wp = bp.gyro_rad_s - bias.get(parent.sensor, np.zeros(3))
            wc = _on(bp.t_s, bc.gyro_rad_s, bc.t_s) - bias.get(child.sensor, np.zeros(3))
            with_acc = bp.accel_m_s2 is not None and bc.accel_m_s2 is not None
            try:
                fit = hinge_axes(wp, wc, bp.accel_m_s2 if with_acc else None,
                                 _on(bp.t_s, bc.accel_m_s2, bc.t_s) if with_acc else None)
            except InputError as exc:
                warnings.append(f"hinge {parent.name}–{child.name}: {exc}")
                continue
            # the sign the constraint cannot tell: the one the rig file's mounts are closest to (with the
            # accelerometers both axes flip together: they are one physical axis)
            agree_p = np.dot(quat.rotate(parent.q_body_sensor, fit.j_parent), child.hinge_axis)
            agree_c = np.dot(quat.rotate(child.q_body_sensor, fit.j_child), child.hinge_axis)
            if fit.with_accel:
                flip = -1.0 if agree_p + agree_c < 0 else 1.0
                jp, jc = flip * fit.j_parent, flip * fit.j_child
            else:
                jp = fit.j_parent if agree_p >= 0 else -fit.j_parent
                jc = fit.j_child if agree_c >= 0 else -fit.j_child
            fits[child.name] = HingeFit(jp, jc, fit.residual_rad_s, fit.n_samples, fit.with_accel)
            for body, j in ((parent, jp), (child, jc)):
                if body.sensor in axis_of:
                    warnings.append(f"body {body.name!r} is in two hinges; the axis of {axis_of[body.sensor][2]!r} "
                                    f"is used")
                    continue
                axis_of[body.sensor] = (j, child.hinge_axis, child.name)
    out_bodies, report = [], {}
    for b in rig.bodies:
        if b.sensor is None or b.sensor not in blocks:
            out_bodies.append(b)
            continue
        prior = b.q_body_sensor
        u_b = quat.rotate(quat.conjugate(b.q_ref_body_pose), np.array([0.0, 0.0, 1.0]))
        has_up, has_axis = b.sensor in up, b.sensor in axis_of
        if has_up and has_axis:
            j_s, j_b, joint = axis_of[b.sensor]
            seen = np.degrees(np.arccos(np.clip(np.dot(j_s, up[b.sensor]), -1, 1)))
            wanted = np.degrees(np.arccos(np.clip(np.dot(j_b, u_b), -1, 1)))
            if abs(seen - wanted) > CONSISTENT_DEG:
                warnings.append(f"body {b.name!r}: the hinge axis found at joint {joint!r} is {seen:.0f}° from the "
                                f"sensor's up axis in the static pose, where the rig file has {wanted:.0f}° (the "
                                f"motion did not determine it: flex the joint through its range, with the other "
                                f"segment still); the static pose alone is used for this body")
                q, method = quat.multiply(_shortest(quat.rotate(prior, up[b.sensor]), u_b), prior), "static"
            elif abs(np.dot(j_b, u_b)) > 0.95:
                warnings.append(f"body {b.name!r}: its hinge axis is vertical in the calibration pose; the static "
                                f"pose adds nothing to it, the hinge alone is used")
                q = quat.multiply(_shortest(quat.rotate(prior, j_s), j_b), prior)
                method = "hinge"
            else:
                q, method = _triad(j_s, up[b.sensor], j_b, u_b), "static+hinge"
        elif has_axis:
            j_s, j_b, joint = axis_of[b.sensor]
            q, method = quat.multiply(_shortest(quat.rotate(prior, j_s), j_b), prior), "hinge"
        elif has_up:
            q, method, joint = quat.multiply(_shortest(quat.rotate(prior, up[b.sensor]), u_b), prior), "static", None
        else:
            q, method, joint = prior, "kept", None
        q = quat.normalize(q)
        change = float(np.degrees(quat.angle_between_rad(q, prior)))
        report[b.name] = BodyCalibration(b.name, b.sensor, method, q, change, up.get(b.sensor),
                                         axis_of[b.sensor][0] if has_axis else None, joint)
        out_bodies.append(replace(b, q_body_sensor=q))
    return Calibration(Rig(tuple(out_bodies), name=rig.name), report, fits, window, tuple(warnings))


def axis_angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    """The angle (deg) between two axes, sign-free (an axis and its opposite are the same hinge)."""
    a, b = np.asarray(a) / np.linalg.norm(a), np.asarray(b) / np.linalg.norm(b)
    return float(np.degrees(np.arccos(np.clip(abs(np.dot(a, b)), 0.0, 1.0))))


__all__ = ["BodyCalibration", "Calibration", "HingeFit", "axis_angle_deg", "calibrate", "hinge_axes",
           "static_window"]
