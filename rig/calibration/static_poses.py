"""Rest phases of any recording, grouped into distinct static poses; the 6-position procedure.

A *rest phase* is a run of at least ``min_rest_s`` where, over every window of that length, each gyro axis'
standard deviation is below ``max_gyro_std_rad_s``, the mean ``|ω|`` is below ``max_rate_rad_s`` (room for an
uncalibrated gyro's bias) and each accelerometer axis' standard deviation is below ``max_accel_std_m_s2``. Nothing
here assumes the accelerometer is calibrated: its magnitude is not tested, only that it is steady. ``trim_s`` is cut
off both ends of a phase (the settling after a motion stops and before it starts).

A *pose* is one or more rest phases whose mean specific-force directions lie within ``pose_tolerance_deg`` of each
other (the sensor put back in the same orientation counts once). At rest the accelerometer reads the specific
force, which points *up*: a pose where the sensor's +z axis points up reads about ``[0, 0, +g]``.

The 6-position procedure (Ferraris et al. 1995, the one ``imucal`` implements): rest the sensor in turn with each of
its axes pointing up and then down (``+x``, ``-x``, ``+y``, ``-y``, ``+z``, ``-z``; the order does not matter), a few
seconds each, on a level surface or against a square jig, moving it between the poses. :func:`six_positions` finds
the poses in the recording by the axis nearest to the measured up direction (within ``face_tolerance_deg``) and says
which faces are missing.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from imurig.drivers.sample import SampleBlock
from imurig.errors import InputError
from imurig.rig.estimate.bias import window_mean_norm, window_spread

MIN_REST_S = 2.0
MAX_GYRO_STD_RAD_S = 0.02      # per-axis spread at rest (≈ 1.1 °/s; BROAD's sensor: 0.002)
MAX_RATE_RAD_S = 0.1           # mean |ω| at rest, bias included (≈ 5.7 °/s)
MAX_ACCEL_STD_M_S2 = 0.25      # per-axis spread at rest (BROAD's sensor: 0.07)
TRIM_S = 0.25
POSE_TOLERANCE_DEG = 10.0
FACE_TOLERANCE_DEG = 20.0

#: the six faces of the 6-position procedure: name -> the up direction in sensor axes
FACES = {"+x": np.array([1.0, 0.0, 0.0]), "-x": np.array([-1.0, 0.0, 0.0]),
         "+y": np.array([0.0, 1.0, 0.0]), "-y": np.array([0.0, -1.0, 0.0]),
         "+z": np.array([0.0, 0.0, 1.0]), "-z": np.array([0.0, 0.0, -1.0])}


@dataclass(frozen=True)
class RestPhase:
    """Rows ``[start, stop)`` of a block where the sensor rests (after trimming), with its means and spreads:
    accelerometer m/s², gyro rad/s, sensor frame."""

    start: int
    stop: int
    t_start_s: float
    t_end_s: float
    accel_mean_m_s2: np.ndarray
    accel_std_m_s2: np.ndarray
    gyro_mean_rad_s: np.ndarray
    gyro_std_rad_s: np.ndarray

    @property
    def samples(self) -> int:
        return self.stop - self.start

    @property
    def up(self) -> np.ndarray:
        """Unit up direction in sensor axes (the mean specific force's direction)."""
        return self.accel_mean_m_s2 / np.linalg.norm(self.accel_mean_m_s2)


@dataclass(frozen=True)
class Pose:
    """One distinct static orientation: the rest phases in it, their sample-weighted mean specific force (m/s²,
    sensor frame) and gyro rate (rad/s), and the face (``+z`` …) nearest to its up direction with the angle to it."""

    phases: tuple[RestPhase, ...]
    accel_mean_m_s2: np.ndarray
    gyro_mean_rad_s: np.ndarray
    face: str
    face_angle_deg: float

    @property
    def samples(self) -> int:
        return sum(p.samples for p in self.phases)

    @property
    def up(self) -> np.ndarray:
        return self.accel_mean_m_s2 / np.linalg.norm(self.accel_mean_m_s2)

    def label(self) -> str:
        """``+z (2.1°) 12.0-42.1 s`` : the nearest face, the angle to it, and the times of its phases."""
        times = ", ".join(f"{p.t_start_s:.1f}-{p.t_end_s:.1f} s" for p in self.phases)
        return f"{self.face} up ({self.face_angle_deg:.1f}° off) {times}"


def nearest_face(up: np.ndarray) -> tuple[str, float]:
    """The face whose axis is nearest to the unit vector ``up``, and the angle to it (deg)."""
    names = list(FACES)
    cos = np.array([FACES[n] @ up for n in names])
    k = int(np.argmax(cos))
    return names[k], float(np.degrees(np.arccos(np.clip(cos[k], -1.0, 1.0))))


def find_rest_phases(block: SampleBlock, *, min_rest_s: float = MIN_REST_S,
                     max_gyro_std_rad_s: float = MAX_GYRO_STD_RAD_S, max_rate_rad_s: float = MAX_RATE_RAD_S,
                     max_accel_std_m_s2: float = MAX_ACCEL_STD_M_S2, trim_s: float = TRIM_S,
                     require_accel: bool = True) -> list[RestPhase]:
    """Every rest phase of ``block`` (module docstring), in time order. Raises :class:`InputError` when the block
    has no accelerometer and ``require_accel`` (without one, rest is found from the gyro alone and the phases'
    accelerometer means are NaN)."""
    if block.accel_m_s2 is None and require_accel:
        raise InputError(f"sensor {block.sensor_id or '?'}: no accelerometer in its samples; static poses need one",
                         param="imu")
    t = np.asarray(block.t_s, dtype=np.float64)
    if len(t) < 3:
        return []
    dt = float(np.median(np.diff(t)))
    n = max(3, int(np.ceil(min_rest_s / dt)) + 1)
    if len(t) < n:
        return []
    g = np.asarray(block.gyro_rad_s, dtype=np.float64)
    a = (np.asarray(block.accel_m_s2, dtype=np.float64) if block.accel_m_s2 is not None
         else np.zeros_like(g))
    finite = np.isfinite(g).all(axis=1) & np.isfinite(a).all(axis=1)
    g = np.where(finite[:, None], g, 1e6)            # a non-finite row is never rest
    a = np.where(finite[:, None], a, 0.0)           # (its gyro row already fails the rate test)
    still = (window_mean_norm(g, n) < max_rate_rad_s) & (window_spread(g, n) < max_gyro_std_rad_s) \
        & (window_spread(a, n) < max_accel_std_m_s2)
    still &= (t[n - 1:] - t[:len(t) - n + 1]) <= (n - 1) * dt * 1.5     # no clock gap inside a window
    # rows covered by a still window
    cover = np.zeros(len(t) + 1, dtype=np.int64)
    starts = np.flatnonzero(still)
    np.add.at(cover, starts, 1)
    np.add.at(cover, starts + n, -1)
    rest = np.cumsum(cover[:-1]) > 0
    edges = np.flatnonzero(np.diff(np.concatenate([[0], rest.astype(np.int8), [0]])))
    trim = round(trim_s / dt)
    phases = []
    for s, e in zip(edges[::2], edges[1::2]):
        s, e = int(s) + trim, int(e) - trim
        if e - s < 3:
            continue
        ga, aa = g[s:e], a[s:e]
        acc_mean = aa.mean(axis=0) if block.accel_m_s2 is not None else np.full(3, np.nan)
        phases.append(RestPhase(s, e, float(t[s]), float(t[e - 1]), acc_mean, aa.std(axis=0),
                                ga.mean(axis=0), ga.std(axis=0)))
    return phases


def group_poses(phases: list[RestPhase], pose_tolerance_deg: float = POSE_TOLERANCE_DEG) -> list[Pose]:
    """Rest phases grouped into distinct poses (module docstring), in the order each pose first occurs."""
    groups: list[list[RestPhase]] = []
    cos_tol = np.cos(np.radians(pose_tolerance_deg))
    for p in phases:
        for grp in groups:
            if float(grp[0].up @ p.up) > cos_tol:
                grp.append(p)
                break
        else:
            groups.append([p])
    poses = []
    for grp in groups:
        w = np.array([p.samples for p in grp], dtype=np.float64)
        acc = np.average([p.accel_mean_m_s2 for p in grp], axis=0, weights=w)
        gyr = np.average([p.gyro_mean_rad_s for p in grp], axis=0, weights=w)
        face, angle = nearest_face(acc / np.linalg.norm(acc))
        poses.append(Pose(tuple(grp), acc, gyr, face, angle))
    return poses


def static_poses(block: SampleBlock, *, source: str = "", pose_tolerance_deg: float = POSE_TOLERANCE_DEG,
                 **rest) -> list[Pose]:
    """The distinct static poses of ``block`` (:func:`find_rest_phases` then :func:`group_poses`). Raises
    :class:`InputError` naming ``source`` when the sensor never rests (a "static" recording that moves)."""
    phases = find_rest_phases(block, **rest)
    if not phases:
        raise no_rest_error(source or block.sensor_id, **rest)
    return group_poses(phases, pose_tolerance_deg)


def no_rest_error(source: str, **rest) -> InputError:
    """The one error for a recording without a rest phase (a "static" recording that moves), with the thresholds
    (``rest``: those given to :func:`find_rest_phases`)."""
    limits = {"min_rest_s": MIN_REST_S, "max_gyro_std_rad_s": MAX_GYRO_STD_RAD_S,
              "max_accel_std_m_s2": MAX_ACCEL_STD_M_S2, **rest}
    return InputError(f"{source}: the sensor moves throughout, no rest of {limits['min_rest_s']:g} s (gyro spread "
                      f"< {limits['max_gyro_std_rad_s']:g} rad/s, accelerometer spread < "
                      f"{limits['max_accel_std_m_s2']:g} m/s²); record it lying still in each pose", param="imu")


def missing_faces(poses: list[Pose], face_tolerance_deg: float = FACE_TOLERANCE_DEG) -> list[str]:
    """The faces of :data:`FACES` that no pose is within ``face_tolerance_deg`` of."""
    have = {p.face for p in poses if p.face_angle_deg <= face_tolerance_deg}
    return [f for f in FACES if f not in have]


def six_positions(poses: list[Pose], *, source: str = "",
                  face_tolerance_deg: float = FACE_TOLERANCE_DEG) -> dict[str, Pose]:
    """The 6-position procedure's poses by face (``+x`` … ``-z``): the pose nearest to each face, within
    ``face_tolerance_deg``. Raises :class:`InputError` naming the missing faces."""
    missing = missing_faces(poses, face_tolerance_deg)
    if missing:
        found = ", ".join(p.label() for p in poses) or "none"
        raise InputError(f"{source}: the 6-position procedure needs the sensor at rest with each axis up and down; "
                         f"missing {', '.join(m + ' up' for m in missing)} (within {face_tolerance_deg:g}°; found "
                         f"{len(poses)} pose(s): {found})", param="imu")
    out = {}
    for face in FACES:
        near = [p for p in poses if p.face == face and p.face_angle_deg <= face_tolerance_deg]
        out[face] = min(near, key=lambda p: p.face_angle_deg)
    return out
