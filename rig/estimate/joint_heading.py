"""Joint-constrained heading: the relative heading of two linked bodies held by what their joint allows.

A 6D estimate (gyro + accelerometer: VQF 6D, Fusion without magnetometer) keeps each body's inclination, but its
heading about the vertical drifts on its own, at the rate of the sensor's vertical gyro bias. For a body joined to
its parent, the joint says which relative headings are possible, and that is enough to hold the child's heading to
its parent's: the child's orientation becomes ``Rz(δ) ⊗ q_ref_child`` (a turn by ``δ`` about the reference z axis,
which the 6D estimates share as "up"), with ``δ`` estimated here.

Measurements, each a heading ``φ`` (rad) that would satisfy the joint at one sample, and a weight ``w`` in [0, 1]
(how much that sample says about it):

``hinge``
    The joint axis ``a`` (a unit vector, the same in both body frames, ``hinge_axis``) must be one line in the
    world: ``u = R_parent·a`` and ``v = R_child·a`` coincide after the turn. ``φ`` turns ``v``'s horizontal part
    onto ``u``'s; ``w = |u_h|·|v_h|``: a horizontal axis determines the heading fully, a vertical one not at all
    (Laidig et al. 2017's 1D constraint; qmt's ``headingCorrection`` with ``1d_corr``).
``ball``
    Both sensors see the same acceleration of the joint centre: ``f_s + ω̇×r + ω×(ω×r)`` in each body frame, with
    ``r`` the joint centre from the sensor (the child's joint is its body origin, the parent's the child's
    ``lever_arm_m``; the sensor at ``sensor_position_m``), turned into the world by each body's orientation. Only
    the horizontal parts carry heading (gravity is vertical): at rest, or when the joint centre moves at a steady
    velocity, the joint determines nothing and ``w`` is 0; ``w = min(1, |u_h|·|v_h| / A²)`` with ``A`` =
    :attr:`HeadingFilterParams.ball_full_weight_m_s2`.

The heading itself is a two-state filter per joint, ``δ`` and its drift rate ``ρ`` (a vertical bias difference
drifts the relative heading at a steady rate), with each measurement's noise ``σ_φ / w`` (the noise density
:attr:`HeadingFilterParams.angle_noise_deg_sqrt_s` at the sample rate): :class:`CausalJointHeading` runs the
Kalman filter forward (live and replay: per pose frame, one compiled loop per joint), :func:`offline_joint_heading`
also smooths it backwards (Rauch–Tung–Striebel: every sample uses the whole recording). Its ``σ_δ`` says how well
the heading is known; the rating (the mean weight over the last :attr:`HeadingFilterParams.rating_tau_s`) says how
well the motion determines it right now. A joint's correction is relative to its parent's corrected heading, so a
chain is corrected from its root outwards: ``δ_body = δ_parent + δ_joint``.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass, field

import numpy as np

from imurig import quat

#: the per-body heading sources a rig file may name (``heading = "..."``)
HEADING_MODES = ("joint", "mag", "free")
JOINT_KINDS = ("hinge", "ball", "2dof")

# state vector of one joint's filter (a float64 array, so the compiled loop updates it in place)
_X_DELTA, _X_RATE, _P00, _P01, _P11, _T_LAST, _RATING, _STARTED = range(8)
_STATE_LEN = 8


@dataclass(frozen=True)
class HeadingFilterParams:
    """The joint heading filter's settings (SI inside, units in the names).

    ``angle_noise_deg_sqrt_s``: noise density of one full-weight measurement ``φ`` (the inclination errors of 6D
    estimates and a hinge that is not quite one), deg·√s: at 100 Hz, 2 deg√s is 20° per sample.
    ``drift_rate_noise_dps_sqrt_s``: how fast the drift rate itself may wander (a bias that changes), °/s per √s.
    ``heading_noise_deg_sqrt_s``: a random walk of ``δ`` besides the drift (a strap that slips), deg/√s.
    ``min_weight``: a sample whose weight is below it is not a measurement (the prediction alone runs).
    ``rating_tau_s``: the time constant of the rating (the mean weight), s.
    ``ball_full_weight_m_s2``: the product of the two horizontal joint-centre accelerations at which a ball joint's
    sample has full weight, (m/s²)².
    ``gyro_smoothing_s``: offline, the ball joint's ω̇ is the centred difference of the gyro over this span, s
    (live it is the backward difference over one step).
    """

    angle_noise_deg_sqrt_s: float = 2.0
    drift_rate_noise_dps_sqrt_s: float = 0.002
    heading_noise_deg_sqrt_s: float = 0.05
    min_weight: float = 0.05
    rating_tau_s: float = 2.0
    ball_full_weight_m_s2: float = 4.0
    gyro_smoothing_s: float = 0.02
    #: the drift rate's prior, °/s (1σ): a relative vertical bias of a few tenths of °/s is common in MEMS gyros
    initial_rate_dps: float = 0.5
    #: a two-degree-of-freedom joint's heading starts at 0 with this 1σ, ° (its constraint has two solutions: the
    #: filter keeps to the one near its start, a rig started in its pose)
    constraint_start_deg: float = 20.0


@dataclass(frozen=True)
class HeadingJoint:
    """One constrained joint: ``child`` and ``parent`` body names, ``kind`` (:data:`JOINT_KINDS`), the hinge
    ``axis`` (3,) unit in both body frames, the ball joint's centre from each sensor ``r_parent_m`` and
    ``r_child_m`` (3,) m in each body frame, or a two-degree-of-freedom joint's first ``axis`` (in the parent) and
    ``axis_child`` (the second, in the child)."""

    child: str
    parent: str
    kind: str
    axis: np.ndarray | None = None
    r_parent_m: np.ndarray | None = None
    r_child_m: np.ndarray | None = None
    axis_child: np.ndarray | None = None

    def describe(self) -> str:
        return f"{self.parent}→{self.child} {self.kind}"


# -- measurements ------------------------------------------------------------------------------------------------
def heading_to_align(u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The turn ``φ`` (N,) rad about z that brings the horizontal part of ``v`` (N, 3) onto that of ``u`` (N, 3),
    and the product of the two horizontal lengths (N,) (0 where either is vertical; NaN rows give NaN)."""
    dot = u[:, 0] * v[:, 0] + u[:, 1] * v[:, 1]
    cross = v[:, 0] * u[:, 1] - v[:, 1] * u[:, 0]
    return np.arctan2(cross, dot), np.hypot(dot, cross)


def rotate_axis(q: np.ndarray, a: np.ndarray) -> np.ndarray:
    """One fixed vector ``a`` (3,) turned by each rotation ``q`` (N, 4): ``R(q)·a`` (N, 3), written out by
    components (the general :func:`imurig.quat.rotate` costs most of a live pose frame's joint heading)."""
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    ax, ay, az = float(a[0]), float(a[1]), float(a[2])
    out = np.empty((len(q), 3))
    out[:, 0] = (1 - 2 * (y * y + z * z)) * ax + 2 * (x * y - w * z) * ay + 2 * (x * z + w * y) * az
    out[:, 1] = 2 * (x * y + w * z) * ax + (1 - 2 * (x * x + z * z)) * ay + 2 * (y * z - w * x) * az
    out[:, 2] = 2 * (x * z - w * y) * ax + 2 * (y * z + w * x) * ay + (1 - 2 * (x * x + y * y)) * az
    return out


def hinge_measurements(q_ref_parent: np.ndarray, q_ref_child: np.ndarray,
                       axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A hinge's per-sample heading ``φ`` (N,) rad and weight (N,) in [0, 1] from the two bodies' orientations
    (N, 4) each and the hinge ``axis`` (3,), a unit vector in both body frames (module docstring)."""
    a = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    return heading_to_align(rotate_axis(np.asarray(q_ref_parent, dtype=np.float64), a),
                            rotate_axis(np.asarray(q_ref_child, dtype=np.float64), a))


def perpendicular_constraint(q_ref_parent: np.ndarray, q_ref_child: np.ndarray, axis_parent: np.ndarray,
                             axis_child: np.ndarray) -> np.ndarray:
    """A joint of two degrees of freedom, ``q_parent_child = R(a, α) ⊗ R(b, β)`` (``a`` the first axis, in the
    parent, ``b`` the second, in the child): ``a`` stays perpendicular to ``b`` in the world,
    ``(R_p a)·(Rz(δ) R_c b) = 0``, that is ``C cos δ + S sin δ + D = 0`` with the returned (N, 3) ``C, S, D``."""
    u = rotate_axis(np.asarray(q_ref_parent, dtype=np.float64), np.asarray(axis_parent, dtype=np.float64))
    v = rotate_axis(np.asarray(q_ref_child, dtype=np.float64), np.asarray(axis_child, dtype=np.float64))
    return np.column_stack([u[:, 0] * v[:, 0] + u[:, 1] * v[:, 1], u[:, 1] * v[:, 0] - u[:, 0] * v[:, 1],
                            u[:, 2] * v[:, 2]])


def angular_acceleration(t_s: np.ndarray, gyro_rad_s: np.ndarray, span_s: float, causal: bool) -> np.ndarray:
    """ω̇ (N, 3) rad/s² by differences of the gyro: centred over about ``span_s`` offline; causally the backward
    difference over one step (a longer one lags by half its span, which costs more than its noise)."""
    t = np.asarray(t_s, dtype=np.float64)
    w = np.asarray(gyro_rad_s, dtype=np.float64)
    n = len(t)
    out = np.zeros((n, 3))
    if n < 2:
        return out
    dt = float(np.median(np.diff(t))) if n > 1 else 0.01
    k = 1 if causal or not dt > 0 else max(1, int(round(span_s / dt / 2)))
    idx = np.arange(n)
    lo = np.clip(idx - k, 0, n - 1)
    hi = idx if causal else np.clip(idx + k, 0, n - 1)
    span = t[hi] - t[lo]
    ok = span > 0
    out[ok] = (w[hi[ok]] - w[lo[ok]]) / span[ok, None]
    return out


def joint_centre_specific_force(accel_m_s2: np.ndarray, gyro_rad_s: np.ndarray, gyro_rate_rad_s2: np.ndarray,
                                r_m: np.ndarray) -> np.ndarray:
    """The specific force (N, 3) m/s² at a point ``r_m`` (3,) from the sensor, in the sensor's body frame:
    ``f + ω̇×r + ω×(ω×r)`` (all (N, 3) in that frame)."""
    r = np.asarray(r_m, dtype=np.float64)
    w = np.asarray(gyro_rad_s, dtype=np.float64)
    return accel_m_s2 + np.cross(gyro_rate_rad_s2, r) + np.cross(w, np.cross(w, r))


def ball_measurements(q_ref_parent: np.ndarray, q_ref_child: np.ndarray, f_parent_m_s2: np.ndarray,
                      f_child_m_s2: np.ndarray, full_weight_m_s2: float) -> tuple[np.ndarray, np.ndarray]:
    """A ball joint's heading ``φ`` (N,) rad and weight (N,) in [0, 1] from the bodies' orientations (N, 4) and the
    joint centre's specific force (N, 3) m/s² as each body sees it (:func:`joint_centre_specific_force`)."""
    phi, strength = heading_to_align(quat.rotate(q_ref_parent, f_parent_m_s2), quat.rotate(q_ref_child, f_child_m_s2))
    return phi, np.minimum(1.0, strength / full_weight_m_s2)


# -- the filter ---------------------------------------------------------------------------------------------------
def _wrap(x):
    return x - 2.0 * math.pi * math.floor((x + math.pi) / (2.0 * math.pi))


def _filter_block(st, t, phi, w, lin, p, out_delta, out_sigma, out_rating, store):
    """The forward Kalman filter of one joint over one block (module docstring), in place on ``st``.

    ``p``: angle noise density (rad²·s), drift-rate noise (rad²/s³), heading noise (rad²/s), min weight, rating time
    constant (s), initial rate variance (rad²/s²), a constraint's initial heading variance (rad²). ``store`` (n, 8),
    for the smoother (a (0, 8) array when not wanted): per row the prediction to it (δ, ρ, P00, P01, P11) and the
    filtered ρ, P01, P11 after it. ``lin`` (n, 3): a constraint ``C cos δ + S sin δ + D = 0`` per row instead of the
    headings ``phi`` and weights ``w`` (a (0, 3) array for those): linearised at the predicted heading (an extended
    Kalman filter), its slope the weight; it starts at δ = 0 (a rig started in its pose is near it)."""
    keep = store.shape[0] > 0
    constraint = lin.shape[0] > 0
    for i in range(t.shape[0]):
        ti = t[i]
        if constraint:
            wi = 0.0
            phi_i = math.nan
        else:
            wi = w[i]
            phi_i = phi[i]
        if not (wi == wi):        # NaN: no measurement
            wi = 0.0
        if st[_STARTED] == 0.0 and constraint:
            st[_X_DELTA] = 0.0
            st[_X_RATE] = 0.0
            st[_P00] = p[6]
            st[_P01] = 0.0
            st[_P11] = p[5]
            st[_STARTED] = 1.0
            st[_T_LAST] = ti
            st[_RATING] = 0.0
            if keep:
                store[i, 0] = 0.0
                store[i, 1] = 0.0
                store[i, 2] = st[_P00]
                store[i, 3] = 0.0
                store[i, 4] = st[_P11]
        elif st[_STARTED] == 0.0:
            if wi >= p[3] and phi_i == phi_i:
                st[_X_DELTA] = phi_i
                st[_X_RATE] = 0.0
                st[_P00] = p[0] / (wi * wi) * 100.0       # as if from 0.01 s of data: the next ones refine it
                st[_P01] = 0.0
                st[_P11] = p[5]
                st[_STARTED] = 1.0
                st[_T_LAST] = ti
                if keep:
                    store[i, 0] = st[_X_DELTA]
                    store[i, 1] = 0.0
                    store[i, 2] = st[_P00]
                    store[i, 3] = 0.0
                    store[i, 4] = st[_P11]
            st[_RATING] = wi if st[_STARTED] == 1.0 else 0.0
        else:
            dt = ti - st[_T_LAST]
            if dt < 0.0:
                dt = 0.0
            st[_T_LAST] = ti
            # predict: δ += ρ·dt; P = F P Fᵀ + Q
            x0 = st[_X_DELTA] + st[_X_RATE] * dt
            p00 = st[_P00] + 2.0 * dt * st[_P01] + dt * dt * st[_P11] + p[2] * dt + p[1] * dt * dt * dt / 3.0
            p01 = st[_P01] + dt * st[_P11] + p[1] * dt * dt / 2.0
            p11 = st[_P11] + p[1] * dt
            st[_X_DELTA] = x0
            st[_P00] = p00
            st[_P01] = p01
            st[_P11] = p11
            if keep:
                store[i, 0] = x0
                store[i, 1] = st[_X_RATE]
                store[i, 2] = p00
                store[i, 3] = p01
                store[i, 4] = p11
            if constraint:
                # the heading the linearised constraint asks for, and its slope as the weight
                c = math.cos(x0)
                sn = math.sin(x0)
                h = lin[i, 0] * c + lin[i, 1] * sn + lin[i, 2]
                dh = -lin[i, 0] * sn + lin[i, 1] * c
                if dh == dh and h == h and dh != 0.0:
                    wi = abs(dh)
                    phi_i = x0 - h / dh
            if wi >= p[3] and phi_i == phi_i and dt > 0.0:
                r = p[0] / dt / (wi * wi)
                e = _wrap(phi_i - x0)
                s = p00 + r
                k0 = p00 / s
                k1 = p01 / s
                st[_X_DELTA] = x0 + k0 * e
                st[_X_RATE] = st[_X_RATE] + k1 * e
                st[_P00] = (1.0 - k0) * p00
                st[_P01] = (1.0 - k0) * p01
                st[_P11] = p11 - k1 * p01
            g = 1.0 - math.exp(-dt / p[4]) if p[4] > 0.0 else 1.0
            st[_RATING] = st[_RATING] + g * (wi - st[_RATING])
        out_delta[i] = st[_X_DELTA] if st[_STARTED] == 1.0 else 0.0
        out_sigma[i] = math.sqrt(st[_P00]) if st[_STARTED] == 1.0 else math.pi
        out_rating[i] = st[_RATING]
        if keep:
            store[i, 5] = st[_X_RATE]
            store[i, 6] = st[_P01]
            store[i, 7] = st[_P11]


def _smooth(t, filt_delta, filt_rate, filt_p, pred, out_delta, out_sigma):
    """Rauch–Tung–Striebel backward pass over a forward run (``filt_*``: the filtered state and covariance (n, 3:
    P00, P01, P11) after each row; ``pred`` (n, 5): the prediction to each row), in place on ``out_*``."""
    n = t.shape[0]
    xd = filt_delta[n - 1]
    xr = filt_rate[n - 1]
    s00 = filt_p[n - 1, 0]
    s01 = filt_p[n - 1, 1]
    s11 = filt_p[n - 1, 2]
    out_delta[n - 1] = xd
    out_sigma[n - 1] = math.sqrt(s00)
    for i in range(n - 2, -1, -1):
        dt = t[i + 1] - t[i]
        f00 = filt_p[i, 0]
        f01 = filt_p[i, 1]
        f11 = filt_p[i, 2]
        q00 = pred[i + 1, 2]
        q01 = pred[i + 1, 3]
        q11 = pred[i + 1, 4]
        det = q00 * q11 - q01 * q01
        if not (det > 0.0):
            out_delta[i] = filt_delta[i]
            out_sigma[i] = math.sqrt(f00)
            xd = filt_delta[i]
            xr = filt_rate[i]
            s00, s01, s11 = f00, f01, f11
            continue
        # C = P_f Fᵀ P_pred⁻¹ with F = [[1, dt], [0, 1]]
        a00 = f00 + dt * f01
        a01 = f01
        a10 = f01 + dt * f11
        a11 = f11
        i00 = q11 / det
        i01 = -q01 / det
        i11 = q00 / det
        c00 = a00 * i00 + a01 * i01
        c01 = a00 * i01 + a01 * i11
        c10 = a10 * i00 + a11 * i01
        c11 = a10 * i01 + a11 * i11
        ed = _wrap(xd - pred[i + 1, 0])
        er = xr - pred[i + 1, 1]
        nd = filt_delta[i] + c00 * ed + c01 * er
        nr = filt_rate[i] + c10 * ed + c11 * er
        # P_s = P_f + C (P_s,next − P_pred) Cᵀ
        d00 = s00 - q00
        d01 = s01 - q01
        d11 = s11 - q11
        m00 = c00 * d00 + c01 * d01
        m01 = c00 * d01 + c01 * d11
        m10 = c10 * d00 + c11 * d01
        m11 = c10 * d01 + c11 * d11
        s00 = f00 + m00 * c00 + m01 * c01
        s01 = f01 + m00 * c10 + m01 * c11
        s11 = f11 + m10 * c10 + m11 * c11
        xd = nd
        xr = nr
        out_delta[i] = xd
        out_sigma[i] = math.sqrt(s00) if s00 > 0.0 else 0.0


if os.environ.get("IMURIG_NO_NUMBA", "") not in ("1", "true", "yes"):
    try:
        import numba
    except ImportError:       # a core dependency; without its wheels the same loops run as Python
        numba = None
    if numba is not None:
        _wrap = numba.njit(cache=True, error_model="numpy")(_wrap)
        _filter_block = numba.njit(cache=True, error_model="numpy")(_filter_block)
        _smooth = numba.njit(cache=True, error_model="numpy")(_smooth)


def _kernel_params(p: HeadingFilterParams) -> np.ndarray:
    return np.array([math.radians(p.angle_noise_deg_sqrt_s) ** 2,
                     math.radians(p.drift_rate_noise_dps_sqrt_s) ** 2,
                     math.radians(p.heading_noise_deg_sqrt_s) ** 2,
                     p.min_weight, p.rating_tau_s, math.radians(p.initial_rate_dps) ** 2,
                     math.radians(p.constraint_start_deg) ** 2])


@dataclass
class JointHeadingTrack:
    """One joint's heading over a run: ``delta_rad`` (N,) the child's turn relative to its parent, ``sigma_rad`` (N,)
    its 1σ (π before any measurement), ``rating`` (N,) in [0, 1] (module docstring)."""

    delta_rad: np.ndarray
    sigma_rad: np.ndarray
    rating: np.ndarray


class JointHeadingFilter:
    """The causal filter of one joint: :meth:`update` takes one block of measurements at a time."""

    def __init__(self, params: HeadingFilterParams = HeadingFilterParams()) -> None:
        self.params = params
        self._p = _kernel_params(params)
        self.state = np.zeros(_STATE_LEN)

    @property
    def started(self) -> bool:
        return bool(self.state[_STARTED])

    def update(self, t_s: np.ndarray, phi_rad: np.ndarray, weight: np.ndarray,
               constraint: np.ndarray | None = None) -> JointHeadingTrack:
        """One block: headings ``phi_rad`` (N,) and weights (N,), or a ``constraint`` (N, 3) (``C, S, D``: the joint
        holds ``C cos δ + S sin δ + D = 0``)."""
        n = len(t_s)
        out = JointHeadingTrack(np.empty(n), np.empty(n), np.empty(n))
        if n:
            _filter_block(self.state, np.ascontiguousarray(t_s, dtype=np.float64),
                          np.ascontiguousarray(phi_rad, dtype=np.float64),
                          np.ascontiguousarray(weight, dtype=np.float64), _lin(constraint), self._p,
                          out.delta_rad, out.sigma_rad, out.rating, np.zeros((0, 8)))
        return out


def _lin(constraint: np.ndarray | None) -> np.ndarray:
    return np.zeros((0, 3)) if constraint is None else np.ascontiguousarray(constraint, dtype=np.float64)


def smoothed_heading(t_s: np.ndarray, phi_rad: np.ndarray, weight: np.ndarray,
                     params: HeadingFilterParams = HeadingFilterParams(),
                     constraint: np.ndarray | None = None) -> JointHeadingTrack:
    """One joint's heading over a whole run (N samples): the forward filter, then the backward smoother, so every
    sample's ``δ`` uses the data before and after it. Before the first measurement ``δ`` is the first one's.
    ``constraint``: as for :meth:`JointHeadingFilter.update`."""
    t = np.ascontiguousarray(t_s, dtype=np.float64)
    n = len(t)
    fwd = JointHeadingTrack(np.empty(n), np.empty(n), np.empty(n))
    if n == 0:
        return fwd
    store = np.zeros((n, 8))
    st = np.zeros(_STATE_LEN)
    _filter_block(st, t, np.ascontiguousarray(phi_rad, dtype=np.float64),
                  np.ascontiguousarray(weight, dtype=np.float64), _lin(constraint), _kernel_params(params),
                  fwd.delta_rad, fwd.sigma_rad, fwd.rating, store)
    first = np.flatnonzero(fwd.sigma_rad < math.pi)
    if not len(first):
        return fwd
    k = int(first[0])
    filt_p = np.column_stack([fwd.sigma_rad ** 2, store[:, 6], store[:, 7]])
    out = JointHeadingTrack(fwd.delta_rad.copy(), fwd.sigma_rad.copy(), fwd.rating)
    if n - k >= 2:
        seg = slice(k, n)
        _smooth(t[seg], np.ascontiguousarray(fwd.delta_rad[seg]), np.ascontiguousarray(store[seg, 5]),
                np.ascontiguousarray(filt_p[seg]), np.ascontiguousarray(store[seg, :5]),
                out.delta_rad[seg], out.sigma_rad[seg])
    out.delta_rad[:k] = out.delta_rad[k]
    out.sigma_rad[:k] = out.sigma_rad[k]
    return out


# -- a rig's joints ------------------------------------------------------------------------------------------------
@dataclass
class HeadingPlan:
    """Which bodies' headings are held by their joints: ``joints`` (tree order), every body's ``modes`` (body ->
    one of :data:`HEADING_MODES`), and ``notes``: one line for each thing a user should know (a rig with no joint
    to constrain, a body whose joint cannot hold it and why)."""

    joints: list[HeadingJoint] = field(default_factory=list)
    modes: dict[str, str] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    @property
    def active(self) -> bool:
        return bool(self.joints)

    def needs_motion(self) -> bool:
        """Whether a joint needs the gyro and accelerometer on the pose times (a ball joint)."""
        return any(j.kind == "ball" for j in self.joints)


def tree_deltas(plan: HeadingPlan, bodies: list[str], parents: dict[str, str | None],
                joint_delta: dict[str, np.ndarray], n: int) -> dict[str, np.ndarray]:
    """Each body's total turn (N,) rad: its joint's ``δ`` on top of its parent's total (roots and bodies not held by
    a joint: their parent's total, 0 at a root)."""
    total: dict[str, np.ndarray] = {}
    for b in bodies:
        parent = parents.get(b)
        base = total[parent] if parent is not None and parent in total else np.zeros(n)
        total[b] = base + joint_delta[b] if b in joint_delta else base
    return total


def joint_measurements(j: HeadingJoint, t_s: np.ndarray, q_ref_body: dict[str, np.ndarray],
                       motion: dict[str, tuple[np.ndarray, np.ndarray]] | None, params: HeadingFilterParams,
                       causal: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """The per-sample ``φ``, weight and constraint (None, or (N, 3) for a two-degree-of-freedom joint, whose
    ``φ`` and weight are then unused zeros) of joint ``j`` from the bodies' orientations (N, 4) on one time line,
    and for a ball joint each body's ``(gyro rad/s, accel m/s²)`` (N, 3) each in its body frame on the same
    times."""
    qp, qc = q_ref_body[j.parent], q_ref_body[j.child]
    if j.kind == "hinge":
        return (*hinge_measurements(qp, qc, j.axis), None)
    if j.kind == "2dof":
        zeros = np.zeros(len(t_s))
        return zeros, zeros, perpendicular_constraint(qp, qc, j.axis, j.axis_child)
    span = params.gyro_smoothing_s

    def centre(body, r):
        m = motion[body]           # (gyro, accel) or, live, (gyro, accel, ω̇ across the frames)
        rate = m[2] if len(m) > 2 else angular_acceleration(t_s, m[0], span, causal)
        return joint_centre_specific_force(m[1], m[0], rate, r)

    f_p, f_c = centre(j.parent, j.r_parent_m), centre(j.child, j.r_child_m)
    return (*ball_measurements(qp, qc, f_p, f_c, params.ball_full_weight_m_s2), None)


def offline_joint_heading(plan: HeadingPlan, bodies: list[str], parents: dict[str, str | None], t_s: np.ndarray,
                          q_ref_body: dict[str, np.ndarray],
                          motion: dict[str, tuple[np.ndarray, np.ndarray]] | None = None,
                          params: HeadingFilterParams = HeadingFilterParams()
                          ) -> tuple[dict[str, np.ndarray], dict[str, JointHeadingTrack]]:
    """Each body's total heading turn (N,) rad over a whole run (smoothed) and each joint's track (by child)."""
    tracks = {}
    for j in plan.joints:
        phi, w, lin = joint_measurements(j, t_s, q_ref_body, motion, params, causal=False)
        tracks[j.child] = smoothed_heading(t_s, phi, w, params, lin)
    total = tree_deltas(plan, bodies, parents, {c: tr.delta_rad for c, tr in tracks.items()}, len(t_s))
    return total, tracks


class CausalJointHeading:
    """The causal joint heading of a rig: :meth:`update` takes each pose frame's times and orientations and gives
    each body's turn, from the samples up to then only (live, replay)."""

    def __init__(self, plan: HeadingPlan, bodies: list[str], parents: dict[str, str | None],
                 params: HeadingFilterParams = HeadingFilterParams()) -> None:
        self.plan = plan
        self.bodies = bodies
        self.parents = parents
        self.params = params
        self.filters = {j.child: JointHeadingFilter(params) for j in plan.joints}
        #: each joint's newest (δ rad, σ rad, rating), by child body
        self.latest: dict[str, tuple[float, float, float]] = {}
        # ball joints: per body the previous frame's last time and gyro row, so that the first row of a frame has
        # its backward difference too
        self._tail: dict[str, tuple[float, np.ndarray]] = {}

    def reset(self) -> None:
        """Forget everything (a tare, a seek): the next frame starts each joint from its first measurement."""
        self.filters = {j.child: JointHeadingFilter(self.params) for j in self.plan.joints}
        self.latest = {}
        self._tail = {}

    def update(self, t_s: np.ndarray, q_ref_body: dict[str, np.ndarray],
               motion: dict[str, tuple[np.ndarray, np.ndarray]] | None = None) -> dict[str, np.ndarray]:
        n = len(t_s)
        deltas = {}
        if n and motion is not None and self.plan.needs_motion():
            motion = self._with_tail(np.asarray(t_s, dtype=np.float64), motion)
        for j in self.plan.joints:
            if n:
                phi, w, lin = joint_measurements(j, t_s, q_ref_body, motion, self.params, causal=True)
                tr = self.filters[j.child].update(t_s, phi, w, lin)
                deltas[j.child] = tr.delta_rad
                self.latest[j.child] = (float(tr.delta_rad[-1]), float(tr.sigma_rad[-1]), float(tr.rating[-1]))
            else:
                deltas[j.child] = np.zeros(0)
        return tree_deltas(self.plan, self.bodies, self.parents, deltas, n)

    def _with_tail(self, t: np.ndarray, motion: dict) -> dict:
        """``motion`` with each body's ω̇ taken across the frame boundary: the gyro rows carry a precomputed
        backward difference (``(gyro, accel, gyro_rate)``), the first from the previous frame's last row."""
        out = {}
        for body, (w, f) in motion.items():
            w = np.asarray(w, dtype=np.float64)
            prev = self._tail.get(body)
            tt = t if prev is None else np.concatenate([[prev[0]], t])
            ww = w if prev is None else np.vstack([prev[1], w])
            rate = angular_acceleration(tt, ww, 0.0, causal=True)
            out[body] = (w, f, rate if prev is None else rate[1:])
            self._tail[body] = (float(t[-1]), w[-1].copy())
        return out


def turned(q_ref: np.ndarray, delta_rad: np.ndarray) -> np.ndarray:
    """``Rz(δ) ⊗ q_ref`` (N, 4): each orientation turned by ``δ`` (N,) rad about the reference z axis."""
    half = 0.5 * np.asarray(delta_rad, dtype=np.float64)
    rz = np.zeros((len(half), 4))
    rz[:, 0] = np.cos(half)
    rz[:, 3] = np.sin(half)
    return quat.multiply(rz, q_ref)


def warm_up() -> None:
    """Compile (or load from cache) the filter's loops now, not on the first pose frame."""
    t = np.arange(4, dtype=np.float64) * 0.01
    smoothed_heading(t, np.zeros(4), np.ones(4))
    JointHeadingFilter().update(t, np.zeros(4), np.ones(4))
    JointHeadingFilter().update(t, np.zeros(4), np.zeros(4), np.ones((4, 3)))


__all__ = ["HEADING_MODES", "JOINT_KINDS", "CausalJointHeading", "HeadingFilterParams", "HeadingJoint",
           "HeadingPlan", "JointHeadingFilter", "JointHeadingTrack", "ball_measurements", "hinge_measurements",
           "joint_centre_specific_force", "offline_joint_heading", "smoothed_heading", "tree_deltas", "turned",
           "warm_up"]
