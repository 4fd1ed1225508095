"""A known-truth two-body chain from real motion: BROAD trial 07 as the parent, a child through a hinge or ball joint.

The parent body's orientation is the optical orientation of BROAD trial 07 (``replay_logs/broad/
07_undisturbed_fast_rotation_B.hdf5``, ``q_ENU_body``): its NaN gaps filled by slerp, then low-passed (zero-phase
Butterworth, :data:`SMOOTH_HZ`, on the sign-continuous quaternion components, renormalised; the trial's gyro has
99.7 % of its power below 10 Hz) and sampled at :data:`KNOT_HZ` as the knots of a C² rotation spline
(``scipy.spatial.transform.RotationSpline``), whose body-frame rate and its derivative are exact. The parent's origin
is the trial's optical position, low-passed alike, through a cubic spline. The trial's window
:data:`WINDOW_S` (a few seconds of its rests at either end, the movement between) is played forward and backward
to the requested duration on a smooth time warp ``τ(t)`` (a rounded triangle wave: speed 1 but for a turn of about
a second in the rests, where the playback speed passes through zero), so the orientation and its derivatives are
continuous at each turn: ``ω(t) = ω(τ)·τ̇``, ``ω̇(t) = ω̇(τ)·τ̇² + ω(τ)·τ̈``.

The child hangs on the parent at the joint centre ``joint_m`` (parent body frame; the child body's origin), either a
hinge about ``axis`` (the same unit vector in both body frames) with flexion :func:`hinge_angle` (a swing up to
about 70°), or a ball joint with intrinsic Cardan angles ``"zxy"`` (:func:`ball_angles`). Each sensor sits at a known
position in its body (``sensor_m``) and mount ``q_body_sensor``. Its gyro is its body's rate turned into the sensor
frame; its accelerometer the specific force at the sensor, ``R_sensorᵀ (a_sensor + g)`` with ``g = 9.81 m/s²``
along world +z and ``a_sensor`` the origin's acceleration plus the lever-arm terms ``ω̇×r + ω×(ω×r)``.

Sensor noise and bias are real: each sensor's white-noise σ and constant bias (gyro and accelerometer, per axis)
are those of a BROAD rest (``movement == False`` from the first sample to the first movement): the parent's trial
07's (0–26.5 s), the child's trial 10's (0–36.8 s, ``10_undisturbed_slow_translation_A``: another recording, another
bias). The gyro bias is the rest's mean rate; the accelerometer bias the rest's mean minus gravity turned into the
sensor by the rest's mean optical orientation; σ the standard deviation about the mean, scaled by
``√(rate / 285.7 Hz)`` so that the noise density is the rest's at any chain rate. Deterministic given a seed.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from imurig import quat
from imurig.cli.bench._data import bundled_file
from imurig.drivers.sample import SampleBlock

GRAVITY_M_S2 = 9.81
PARENT_TRIAL = "07_undisturbed_fast_rotation_B"
#: (trial, sensor) whose first rest gives each sensor's noise and bias
NOISE_TRIALS = {"parent": "07_undisturbed_fast_rotation_B", "child": "10_undisturbed_slow_translation_A"}
#: the part of trial 07 that is looped, s (its movement is 26.5–144.2 s, rests before and after)
WINDOW_S = (22.0, 148.0)
SMOOTH_HZ = 10.0
KNOT_HZ = 100.0
#: the rounded triangle wave's corner: 1 − k of ``arcsin(k sin x)`` (about a second of turn)
TURN_EPS = 1e-4

HINGE_AXIS = np.array([0.15, -0.1, 1.0]) / np.linalg.norm([0.15, -0.1, 1.0])   # both body frames
# Lever arms of a hand-sized chain: trial 07 is a box spun by hand at up to 22 rad/s, so a thigh-sized chain would
# put 20 g on the child's accelerometer; these keep both sensors' specific force within the real trial's range.
JOINT_M = np.array([0.015, -0.12, 0.01])           # the joint centre in the parent body frame
PARENT_SENSOR_M = np.array([0.02, -0.03, 0.015])   # the parent sensor in the parent body frame
CHILD_SENSOR_M = np.array([0.02, -0.08, 0.025])    # the child sensor in the child body frame (origin: joint centre)
MOUNTS_DEG = {"parent": (15.0, -40.0, 70.0), "child": (-80.0, 20.0, 10.0)}    # q_body_sensor, rotation vectors


@dataclass
class Chain:
    """A known-truth chain (module docstring). ``blocks``: ``"parent"``/``"child"`` sensor samples (sensor frame);
    ``q_ref_body``/``q_ref_sensor`` (N, 4) truths; ``q_body_sensor`` (4,) mounts; ``angles_rad`` (N,) hinge
    flexion or (N, 3) ball ``"zxy"`` Cardan angles; ``axis`` (3,) (hinge) both body frames; ``joint_m`` the joint
    centre (parent body frame), ``sensor_m`` each sensor's position in its body frame; ``r_joint_m`` the joint
    centre from each sensor in its body frame (as ``joint_heading.HeadingJoint`` takes it); ``p_sensor_m`` (N, 3)
    each sensor's world position; ``noise`` the σ and bias applied (sensor frame)."""

    kind: str
    rate_hz: float
    t_s: np.ndarray
    blocks: dict[str, SampleBlock]
    q_ref_body: dict[str, np.ndarray]
    q_ref_sensor: dict[str, np.ndarray]
    q_body_sensor: dict[str, np.ndarray]
    angles_rad: np.ndarray
    axis: np.ndarray | None
    joint_m: np.ndarray
    sensor_m: dict[str, np.ndarray]
    r_joint_m: dict[str, np.ndarray]
    p_sensor_m: dict[str, np.ndarray]
    noise: dict[str, dict] = field(default_factory=dict)

    @property
    def q_parent_child(self) -> np.ndarray:
        return quat.multiply(quat.conjugate(self.q_ref_body["parent"]), self.q_ref_body["child"])


# -- the parent's real motion --------------------------------------------------------------------------------------
@lru_cache(maxsize=1)
def _parent_splines():
    """The rotation spline and position spline of trial 07's smoothed optical motion over :data:`WINDOW_S`."""
    from scipy.interpolate import CubicSpline
    from scipy.signal import butter, filtfilt
    from scipy.spatial.transform import Rotation, RotationSpline, Slerp

    from imurig.drivers.broad import read_broad

    tr = read_broad(bundled_file(f"replay_logs/broad/{PARENT_TRIAL}.hdf5"))
    t = tr.t_s
    q = tr.opt_quat
    ok = np.isfinite(q).all(axis=1)
    q = Slerp(t[ok], Rotation.from_quat(q[ok], scalar_first=True))(np.clip(t, t[ok][0], t[ok][-1]))
    q = q.as_quat(scalar_first=True)
    q = _sign_continuous(q)
    b, a = butter(2, SMOOTH_HZ / (tr.rate_hz / 2))
    q = quat.normalize(filtfilt(b, a, q, axis=0))
    pos = tr.opt_pos.copy()
    for k in range(3):
        good = np.isfinite(pos[:, k])
        pos[:, k] = np.interp(t, t[good], pos[good, k])
    pos = filtfilt(b, a, pos, axis=0)
    tk = np.arange(WINDOW_S[0], WINDOW_S[1] + 0.5 / KNOT_HZ, 1.0 / KNOT_HZ)
    idx = np.clip(np.searchsorted(t, tk), 1, len(t) - 1)
    u = (tk - t[idx - 1]) / (t[idx] - t[idx - 1])
    qk = quat.slerp(q[idx - 1], q[idx], u)
    pk = pos[idx - 1] + (pos[idx] - pos[idx - 1]) * u[:, None]
    return RotationSpline(tk, Rotation.from_quat(qk, scalar_first=True)), CubicSpline(tk, pk, axis=0), tk


def _sign_continuous(q: np.ndarray) -> np.ndarray:
    """``q`` (N, 4) with each row's sign flipped to follow the previous one (for filtering the components)."""
    flip = np.sum(q[1:] * q[:-1], axis=1) < 0
    sign = np.concatenate([[1.0], np.where(np.cumsum(flip) % 2 == 1, -1.0, 1.0)])
    return q * sign[:, None]


def time_warp(t_s: np.ndarray, lo_s: float, hi_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``τ(t)`` in [lo, hi], ``τ̇`` and ``τ̈``: a rounded triangle wave starting at ``lo``, speed 1 at mid-range,
    ``τ = c + A·arcsin(k·sin x)/arcsin(k)`` with ``x = ω t − π/2`` (C∞; the turns last about a second)."""
    k = 1.0 - TURN_EPS
    amp = 0.5 * (hi_s - lo_s)
    centre = 0.5 * (hi_s + lo_s)
    norm = np.arcsin(k)
    omega = norm / (amp * k)                      # speed 1 at x = 0
    x = omega * np.asarray(t_s, dtype=np.float64) - 0.5 * np.pi
    s, c = np.sin(x), np.cos(x)
    root = np.sqrt(1.0 - (k * s) ** 2)
    tau = centre + amp * np.arcsin(k * s) / norm
    dtau = amp / norm * omega * k * c / root
    ddtau = -amp / norm * omega ** 2 * k * (1.0 - k * k) * s / root ** 3
    return np.clip(tau, lo_s, hi_s), dtau, ddtau


def parent_motion(t_s: np.ndarray):
    """The parent body's ``q_ref_body`` (N, 4), body rate ω (N, 3) rad/s, ω̇ (N, 3) rad/s² (body frame), origin
    position (N, 3) m and its acceleration (N, 3) m/s² (world), on ``t_s`` (module docstring)."""
    rot, pos, tk = _parent_splines()
    tau, dtau, ddtau = time_warp(t_s, tk[0], tk[-1])
    q = rot(tau).as_quat(scalar_first=True)
    w_tau, a_tau = rot(tau, 1), rot(tau, 2)
    w = w_tau * dtau[:, None]
    a = a_tau * (dtau ** 2)[:, None] + w_tau * ddtau[:, None]
    p = pos(tau)
    acc = pos(tau, 2) * (dtau ** 2)[:, None] + pos(tau, 1) * ddtau[:, None]
    return q, w, a, p, acc


# -- the joint ----------------------------------------------------------------------------------------------------
def _sines(t: np.ndarray, offset: float, terms) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``offset + Σ A sin(2π f t + φ)`` (rad), with its first and second derivatives; ``terms``: (A rad, f Hz, φ)."""
    x = np.full(len(t), offset)
    dx = np.zeros(len(t))
    ddx = np.zeros(len(t))
    for amp, f, ph in terms:
        w = 2.0 * np.pi * f
        x = x + amp * np.sin(w * t + ph)
        dx = dx + amp * w * np.cos(w * t + ph)
        ddx = ddx - amp * w * w * np.sin(w * t + ph)
    return x, dx, ddx


def hinge_angle(t_s: np.ndarray):
    """The hinge flexion (rad), its rate and acceleration: a swing between about −6° and 72°."""
    d = np.radians
    return _sines(t_s, d(33.0), ((d(28.0), 0.47, -0.5 * np.pi), (d(7.0), 1.21, 1.0), (d(4.0), 0.071, 0.3)))


def ball_angles(t_s: np.ndarray):
    """The ball joint's intrinsic ``"zxy"`` Cardan angles (N, 3) rad, rates and accelerations."""
    d = np.radians
    parts = (_sines(t_s, d(25.0), ((d(30.0), 0.41, 0.0), (d(6.0), 1.13, 0.7))),
             _sines(t_s, d(5.0), ((d(15.0), 0.23, 0.5), (d(4.0), 0.87, 2.0))),
             _sines(t_s, d(-5.0), ((d(20.0), 0.31, 1.2), (d(5.0), 0.67, -1.0))))
    return tuple(np.column_stack([p[i] for p in parts]) for i in range(3))


def _about(axis: np.ndarray, theta, dtheta, ddtheta):
    """A rotation about a fixed unit ``axis`` by ``theta`` (N,): ``(q, ω, ω̇)`` (body frame)."""
    e = np.asarray(axis, dtype=np.float64)
    return quat.from_axis_angle(np.broadcast_to(e, (len(theta), 3)), theta), dtheta[:, None] * e, ddtheta[:, None] * e


def compose(a, b):
    """``(q, ω, ω̇)`` of ``q_a ⊗ q_b`` from each factor's orientation, body rate and its derivative (body frames):
    ``ω = R_bᵀ ω_a + ω_b``, ``ω̇ = R_bᵀ ω̇_a + (R_bᵀ ω_a) × ω_b + ω̇_b``."""
    qa, wa, aa = a
    qb, wb, ab = b
    inv = quat.conjugate(qb)
    wa_b = quat.rotate(inv, wa)
    return quat.multiply(qa, qb), wa_b + wb, quat.rotate(inv, aa) + np.cross(wa_b, wb) + ab


def _point_accel(acc_origin, q, w, dw, r):
    """World acceleration (N, 3) of the point ``r`` (3,) body frame of a body with origin acceleration ``acc_origin``
    (world), orientation ``q``, body rate ``w`` and ``dw`` (body frame)."""
    return acc_origin + quat.rotate(q, np.cross(dw, r) + np.cross(w, np.cross(w, r)))


# -- the sensors --------------------------------------------------------------------------------------------------
@lru_cache(maxsize=4)
def rest_noise(trial: str) -> dict:
    """The first rest of a bundled BROAD trial: per axis gyro/accel bias and σ (sensor frame, at the trial's rate),
    and the rate (module docstring)."""
    from imurig.drivers.broad import read_broad

    tr = read_broad(bundled_file(f"replay_logs/broad/{trial}.hdf5"))
    end = int(np.flatnonzero(tr.movement)[0])
    g = tr.block.gyro_rad_s[:end]
    a = tr.block.accel_m_s2[:end]
    q = tr.opt_quat[:end]
    q = q[np.isfinite(q).all(axis=1)]
    q_mean = quat.normalize(np.mean(q * np.sign(q @ q[0])[:, None], axis=0))
    a_bias = a.mean(axis=0) - quat.rotate(quat.conjugate(q_mean), np.array([0.0, 0.0, GRAVITY_M_S2]))
    return {"trial": trial, "rest_s": [0.0, round(end / tr.rate_hz, 3)], "rate_hz": tr.rate_hz,
            "gyro_bias_rad_s": g.mean(axis=0), "gyro_sigma_rad_s": g.std(axis=0),
            "accel_bias_m_s2": a_bias, "accel_sigma_m_s2": a.std(axis=0)}


def make_chain(kind: str = "hinge", duration_s: float = 600.0, rate_hz: float = 200.0, seed: int = 28,
               noise: bool = True) -> Chain:
    """A known-truth chain (module docstring), ``kind`` ``"hinge"``, ``"ball"`` or ``"2dof"`` (the ball's first two
    angles, ``"zx"``), ``duration_s`` at ``rate_hz``.
    ``noise=False``: the exact gyro and accelerometer (no noise, no bias)."""
    if kind not in ("hinge", "ball", "2dof"):
        raise ValueError(f"kind must be 'hinge', 'ball' or '2dof', not {kind!r}")
    n = round(duration_s * rate_hz)
    t = np.arange(n) / rate_hz
    q_p, w_p, dw_p, p_origin, a_origin = parent_motion(t)
    if kind == "hinge":
        angles = hinge_angle(t)
        rel = _about(HINGE_AXIS, *angles)
        axis = HINGE_AXIS.copy()
    elif kind == "2dof":        # the ball joint's first two angles, "zx": its third held at 0
        th, dth, ddth = (a[:, :2] for a in ball_angles(t))
        rel = compose(_about([0.0, 0.0, 1.0], th[:, 0], dth[:, 0], ddth[:, 0]),
                      _about([1.0, 0.0, 0.0], th[:, 1], dth[:, 1], ddth[:, 1]))
        angles = (th,)
        axis = None
    else:
        th, dth, ddth = ball_angles(t)
        rel = compose(compose(_about([0.0, 0.0, 1.0], th[:, 0], dth[:, 0], ddth[:, 0]),
                              _about([1.0, 0.0, 0.0], th[:, 1], dth[:, 1], ddth[:, 1])),
                      _about([0.0, 1.0, 0.0], th[:, 2], dth[:, 2], ddth[:, 2]))
        angles = (th,)
        axis = None
    q_c, w_c, dw_c = compose((q_p, w_p, dw_p), rel)
    a_joint = _point_accel(a_origin, q_p, w_p, dw_p, JOINT_M)
    p_joint = p_origin + quat.rotate(q_p, JOINT_M)
    up = np.array([0.0, 0.0, GRAVITY_M_S2])
    rng = np.random.default_rng(seed)
    bodies = {"parent": (q_p, w_p, dw_p, a_origin, p_origin, PARENT_SENSOR_M),
              "child": (q_c, w_c, dw_c, a_joint, p_joint, CHILD_SENSOR_M)}
    blocks, q_ref_sensor, mounts, p_sensor, applied = {}, {}, {}, {}, {}
    for name, (q, w, dw, acc_o, p_o, r) in bodies.items():
        mount = quat.from_rotvec(np.radians(MOUNTS_DEG[name]))
        mounts[name] = mount
        q_ref_sensor[name] = quat.multiply(q, mount)
        p_sensor[name] = p_o + quat.rotate(q, r)
        f_body = quat.rotate(quat.conjugate(q), _point_accel(acc_o, q, w, dw, r) + up)
        gyro = quat.rotate(quat.conjugate(mount), w)
        accel = quat.rotate(quat.conjugate(mount), f_body)
        if noise:
            rest = rest_noise(NOISE_TRIALS[name])
            scale = np.sqrt(rate_hz / rest["rate_hz"])
            gyro = gyro + rest["gyro_bias_rad_s"] + rng.normal(0.0, 1.0, (n, 3)) * rest["gyro_sigma_rad_s"] * scale
            accel = accel + rest["accel_bias_m_s2"] + rng.normal(0.0, 1.0, (n, 3)) * rest["accel_sigma_m_s2"] * scale
            applied[name] = {"trial": rest["trial"], "rest_s": rest["rest_s"],
                             "gyro_bias_dps": np.degrees(rest["gyro_bias_rad_s"]).round(4).tolist(),
                             "gyro_sigma_dps": np.degrees(rest["gyro_sigma_rad_s"] * scale).round(4).tolist(),
                             "accel_bias_m_s2": rest["accel_bias_m_s2"].round(4).tolist(),
                             "accel_sigma_m_s2": (rest["accel_sigma_m_s2"] * scale).round(4).tolist()}
        blocks[name] = SampleBlock(t_s=t, gyro_rad_s=gyro, accel_m_s2=accel, sensor_id=name)
    return Chain(kind=kind, rate_hz=rate_hz, t_s=t, blocks=blocks, q_ref_body={"parent": q_p, "child": q_c},
                 q_ref_sensor=q_ref_sensor, q_body_sensor=mounts, angles_rad=angles[0], axis=axis,
                 joint_m=JOINT_M.copy(), sensor_m={"parent": PARENT_SENSOR_M.copy(), "child": CHILD_SENSOR_M.copy()},
                 r_joint_m={"parent": JOINT_M - PARENT_SENSOR_M, "child": -CHILD_SENSOR_M},
                 p_sensor_m=p_sensor, noise=applied)


__all__ = ["Chain", "compose", "make_chain", "parent_motion", "rest_noise", "time_warp"]
