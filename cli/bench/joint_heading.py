"""Joint-constrained heading on a known truth and against its peer, qmt's ``headingCorrection``; the full-body offsets.

(a) Accuracy on the known-truth chain of :mod:`imurig.cli.bench.joint_chain` (BROAD trial 07's real motion as the
parent, a child through a hinge or a ball joint, both sensors simulated from the kinematics with real BROAD noise
and bias), :data:`CHAIN_S` s at :data:`RATE_HZ`. Each sensor's 6D orientation is VQF's (``vqf.VQF(Ts).updateBatch
(gyr, acc)["quat6D"]``, default settings); the body's is ``q_ref_sensor ⊗ q_body_sensor⁻¹``, its heading tared to
the truth over the first second (what a static pose at the start gives; each 6D estimate has a heading of its own).
Then:

- ``6d``: those orientations alone;
- ``offline``: the child turned by imurig's smoothed joint heading (``offline_joint_heading``, the whole run);
- ``causal``: the child turned by imurig's causal one (``CausalJointHeading.update``, as live and replay run it,
  per pose frame of :data:`FRAME_SAMPLES` samples).

The error measure: the relative orientation ``q_rel = q_parent⁻¹ ⊗ q_child``'s error ``q̂_rel ⊗ q_rel⁻¹``, expressed
in the world by the true parent orientation (``= D_parent⁻¹ ⊗ D_child`` with ``D = q̂_body ⊗ q_body⁻¹``), split into
its twist about the world vertical (``relative heading error``, RMS over the whole run, after the first
:data:`SETTLE_S` s for the causal filter's start) and the rest (its swing: the relative inclination error, for
scale). Joint angles: the hinge flexion (``imurig.rig.joints.hinge_deg``) or the ball's ``"zxy"`` Cardan angles
(``cardan_deg``), RMSE against the truth.

(b) The same 6D body orientations (hinge: the axis is the same vector in both body frames) and body-frame gyros
through ``qmt.headingCorrection`` (``joint=axis``, 1D, default settings: 8-s backward windows once a second, its
``euler_1d`` constraint; and with ``alignment="center"``, its offline use), accuracy by the same measure, and wall
time per second of data of the heading-correction step alone (VQF excluded, both tools from the same arrays):
imurig's offline smoother (measurements, filter and smoother, the corrected orientations) against qmt, :data:`ROUNDS` rounds with the order alternating, each tool's
worst round.

(c) The causal filter's cost per pose frame: ``CausalJointHeading.update`` for one hinge joint (measurements and
filter) and the bare ``JointHeadingFilter.update``, µs per frame of ``N = rate/60`` samples, in a loop.

(d) The full-body recording (qmt's 16-IMU example, bundled as ``replay_logs/full_body_xsens.mcap``, 75 s; rig
``replay_logs/full_body.toml``): the heading offsets found automatically against those qmt's example tuned by hand
(:data:`HAND_TUNED_DEG`, from the recording's source; ``q_seg = Rz(offset) ⊗ q_imu ⊗ q_segment2sensor`` with
``q_imu`` qmt's ``oriEstIMU`` 6D estimate, params :data:`QMT_ORI_PARAMS`). From the same estimates and mounts:
(i) each hinge joint's relative offset child − parent by the smoothed joint heading (its median over the
recording), against the difference of the two hand-tuned offsets; (ii) each segment's offset that puts it at the
rig file's standing-pose heading relative to the hip over the first 4 s (the recording starts standing), against
the hand-tuned one minus the hip's. Differences wrapped to ±180°.

Run ``python -m imurig.cli.bench.joint_heading [--quick]`` for markdown tables.
"""
from __future__ import annotations

import math
import sys
import time

import numpy as np

from imurig import quat
from imurig.cli.bench.joint_chain import Chain, make_chain

RATE_HZ = 200.0          # a rate qmt's headingCorrection accepts (its 5-Hz data rate must divide it)
CHAIN_S = 600.0
QUICK_CHAIN_S = 60.0
FRAME_SAMPLES = 10       # the causal filter's block (a pose frame; live at 60 Hz takes rate/60 samples)
SETTLE_S = 5.0
TARE_S = 1.0
ROUNDS = 3
COST_FRAMES = 3000
#: qmt's full-body example's 6D estimator settings (the hand-tuned offsets apply to its estimates)
QMT_ORI_PARAMS = {"Ts": 0.01, "tauAcc": 1.0, "zeta": 0.0, "accRating": 1.0}


# -- 6D and the error measure ---------------------------------------------------------------------------------------
def vqf_body(chain: Chain) -> dict[str, np.ndarray]:
    """Each body's VQF 6D orientation ``q_ref_sensor ⊗ q_body_sensor⁻¹``, heading tared to the truth over the first
    :data:`TARE_S` s (module docstring)."""
    from vqf import VQF

    out = {}
    n_tare = max(1, int(TARE_S * chain.rate_hz))
    for name, b in chain.blocks.items():
        q6 = VQF(1.0 / chain.rate_hz).updateBatch(np.ascontiguousarray(b.gyro_rad_s),
                                                  np.ascontiguousarray(b.accel_m_s2))["quat6D"]
        q_body = quat.multiply(q6, quat.conjugate(chain.q_body_sensor[name]))
        d = quat.multiply(chain.q_ref_body[name][:n_tare], quat.conjugate(q_body[:n_tare]))
        psi = 2.0 * np.arctan2(d[:, 3], d[:, 0])
        tare = math.atan2(np.mean(np.sin(psi)), np.mean(np.cos(psi)))
        out[name] = quat.multiply(quat.from_axis_angle(np.array([0.0, 0.0, 1.0]), tare), q_body)
    return out


def _wrap_deg(x: np.ndarray) -> np.ndarray:
    return (np.asarray(x) + 180.0) % 360.0 - 180.0


def relative_errors_deg(chain: Chain, q_parent: np.ndarray, q_child: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The relative heading error (N,) and relative inclination error (N,), degrees (module docstring)."""
    d_p = quat.multiply(q_parent, quat.conjugate(chain.q_ref_body["parent"]))
    d_c = quat.multiply(q_child, quat.conjugate(chain.q_ref_body["child"]))
    e = quat.multiply(quat.conjugate(d_p), d_c)
    heading = np.degrees(2.0 * np.arctan2(e[:, 3], e[:, 0]))
    twist = quat.twist_z(e)
    swing = quat.multiply(e, quat.conjugate(twist))
    return _wrap_deg(heading), np.degrees(quat.angle_between_rad(swing, quat.IDENTITY))


def joint_angle_errors_deg(chain: Chain, q_parent: np.ndarray, q_child: np.ndarray) -> np.ndarray:
    """Joint angle errors (N,) hinge or (N, 3) ball ``"zxy"``, degrees, wrapped."""
    from imurig.rig.joints import cardan_deg, hinge_deg, joint_rotation

    est = joint_rotation(q_parent, q_child)
    true = chain.q_parent_child
    if chain.kind == "hinge":
        return _wrap_deg(hinge_deg(est, chain.axis) - hinge_deg(true, chain.axis))
    return _wrap_deg(cardan_deg(est, "zxy") - cardan_deg(true, "zxy"))


def _rms(x: np.ndarray, mask: np.ndarray | None = None) -> float:
    x = np.asarray(x)
    if mask is not None:
        x = x[mask]
    return float(np.sqrt(np.nanmean(x ** 2)))


# -- qmt's oriEstIMU, 6D ----------------------------------------------------------------------------------------------
def _ori_est_imu_loop(gyr, acc, rate_hz, tau_acc, acc_rating, out):
    """qmt's ``oriEstIMU`` (``qmt/cpp/oriestimu_src/CsgOriEstIMU.cpp``, MIT, Laidig/Seel) without magnetometer and
    without bias estimation (``zeta = 0``), sample by sample: gyro prediction ``q ⊗ exp(ω/f)``, then the
    accelerometer correction about ``acc × g_imu`` by ``k·angle`` with the gain of ``τ = min(count/2f, tauAcc)``
    rated by ``1 / (1 + accRating·max|‖a‖ − 9.81|)`` over the last 10 samples; start ``[0.5, 0.5, 0.5, 0.5]``."""
    q0, q1, q2, q3 = 0.5, 0.5, 0.5, 0.5
    window = np.zeros(10)
    count = 0
    for i in range(gyr.shape[0]):
        tau = min((count + 1) / rate_hz / 2.0, tau_acc)
        gain = 1.0 - 1.4 * tau * rate_hz / (1.4 * tau * rate_hz + 1.0)
        ax, ay, az = acc[i, 0], acc[i, 1], acc[i, 2]
        anorm = math.sqrt(ax * ax + ay * ay + az * az)
        rating = 1.0
        if acc_rating > 0.0:
            window[:-1] = window[1:]
            window[-1] = abs(anorm - 9.81)
            rating = 1.0 / (1.0 + window.max() * acc_rating)
        gx, gy, gz = gyr[i, 0], gyr[i, 1], gyr[i, 2]
        gnorm = math.sqrt(gx * gx + gy * gy + gz * gz)
        if gnorm > 0.0:
            half = gnorm / (2.0 * rate_hz)
            c = math.cos(half)
            sn = math.sin(half) / gnorm
            d1, d2, d3 = sn * gx, sn * gy, sn * gz
            q0, q1, q2, q3 = (q0 * c - q1 * d1 - q2 * d2 - q3 * d3, q0 * d1 + q1 * c + q2 * d3 - q3 * d2,
                              q0 * d2 - q1 * d3 + q2 * c + q3 * d1, q0 * d3 + q1 * d2 - q2 * d1 + q3 * c)
        if anorm > 0.0:
            count += 1
            # world z in the IMU frame: the third row of R(q)
            ux = 2.0 * (q1 * q3 - q0 * q2)
            uy = 2.0 * (q2 * q3 + q0 * q1)
            uz = 1.0 - 2.0 * (q1 * q1 + q2 * q2)
            cosang = (ax * ux + ay * uy + az * uz) / anorm
            if -1.0 < cosang < 1.0:
                half = gain * rating * math.acos(cosang) / 2.0
                cx, cy, cz = ay * uz - az * uy, az * ux - ax * uz, ax * uy - ay * ux
                cn = math.sqrt(cx * cx + cy * cy + cz * cz)
                if cn > 0.0:
                    c = math.cos(half)
                    sn = math.sin(half) / cn
                    d1, d2, d3 = sn * cx, sn * cy, sn * cz
                    q0, q1, q2, q3 = (q0 * c - q1 * d1 - q2 * d2 - q3 * d3, q0 * d1 + q1 * c + q2 * d3 - q3 * d2,
                                      q0 * d2 - q1 * d3 + q2 * c + q3 * d1, q0 * d3 + q1 * d2 - q2 * d1 + q3 * c)
        n = math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
        q0, q1, q2, q3 = q0 / n, q1 / n, q2 / n, q3 / n
        if q0 < 0.0:
            q0, q1, q2, q3 = -q0, -q1, -q2, -q3
        out[i, 0], out[i, 1], out[i, 2], out[i, 3] = q0, q1, q2, q3


try:
    import numba

    _ori_est_imu_loop = numba.njit(cache=True)(_ori_est_imu_loop)
except ImportError:       # a core dependency; without it the loop runs as Python
    pass


def ori_est_imu_6d(gyr: np.ndarray, acc: np.ndarray, params: dict | None = None) -> np.ndarray:
    """``q_E_imu`` (N, 4) of qmt's ``oriEstIMU`` in 6D with ``params`` (``Ts`` s, ``tauAcc`` s, ``accRating``;
    ``zeta`` must be 0) from gyro rad/s and accelerometer m/s² (N, 3), by :func:`_ori_est_imu_loop`: qmt 0.2's own
    compiled module is built against numpy 1 and does not load beside numpy 2 (on the bundled full-body recording
    the port agrees with qmt's C++ compiled on its own to 1e-14)."""
    p = dict(QMT_ORI_PARAMS if params is None else params)
    if p.get("zeta", 0) != 0:
        raise ValueError("ori_est_imu_6d: only zeta = 0 (no bias estimation) is ported")
    gyr = np.ascontiguousarray(gyr, dtype=np.float64)
    acc = np.ascontiguousarray(acc, dtype=np.float64)
    out = np.empty((len(gyr), 4))
    _ori_est_imu_loop(gyr, acc, 1.0 / p["Ts"], float(p.get("tauAcc", 1.0)), float(p.get("accRating", 1.0)), out)
    return out


# -- imurig's joint heading -----------------------------------------------------------------------------------------
def _plan(chain: Chain):
    from imurig.rig.estimate.joint_heading import HeadingJoint, HeadingPlan

    if chain.kind == "hinge":
        joint = HeadingJoint("child", "parent", "hinge", axis=chain.axis)
    else:
        joint = HeadingJoint("child", "parent", "ball", r_parent_m=chain.r_joint_m["parent"],
                             r_child_m=chain.r_joint_m["child"])
    return HeadingPlan(joints=[joint], modes={"parent": "free", "child": "joint"})


def body_motion(chain: Chain) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Each body's (gyro rad/s, accel m/s²) turned from the sensor into the body frame by the known mount."""
    return {name: (quat.rotate(chain.q_body_sensor[name], b.gyro_rad_s),
                   quat.rotate(chain.q_body_sensor[name], b.accel_m_s2)) for name, b in chain.blocks.items()}


def imurig_offline(chain: Chain, q6: dict[str, np.ndarray], motion) -> np.ndarray:
    """The child's orientation (N, 4) turned by the smoothed joint heading."""
    from imurig.rig.estimate.joint_heading import offline_joint_heading, turned

    total, _ = offline_joint_heading(_plan(chain), ["parent", "child"], {"parent": None, "child": "parent"},
                                     chain.t_s, q6, motion)
    return turned(q6["child"], total["child"])


def imurig_causal(chain: Chain, q6: dict[str, np.ndarray], motion, frame: int = FRAME_SAMPLES) -> np.ndarray:
    """The child's orientation (N, 4) turned by the causal joint heading, fed one pose frame of ``frame`` samples
    at a time."""
    from imurig.rig.estimate.joint_heading import CausalJointHeading, turned

    causal = CausalJointHeading(_plan(chain), ["parent", "child"], {"parent": None, "child": "parent"})
    n = len(chain.t_s)
    delta = np.empty(n)
    for i in range(0, n, frame):
        s = slice(i, min(n, i + frame))
        m = {k: (w[s], f[s]) for k, (w, f) in motion.items()} if motion is not None else None
        delta[s] = causal.update(chain.t_s[s], {k: q[s] for k, q in q6.items()}, m)["child"]
    return turned(q6["child"], delta)


def qmt_hinge(chain: Chain, q6: dict[str, np.ndarray], motion, alignment: str | None = None) -> np.ndarray:
    """The child's orientation (N, 4) corrected by ``qmt.headingCorrection`` (1D, default settings; ``alignment``
    ``"center"``: its windows centred on each estimate, the offline use)."""
    import qmt

    settings = None if alignment is None else {"alignment": alignment}
    out = qmt.headingCorrection(motion["parent"][0], motion["child"][0], q6["parent"], q6["child"], chain.t_s,
                                chain.axis, None, estSettings=settings)
    return np.asarray(out[0], dtype=np.float64)


def chain_figures(chain: Chain, with_qmt: bool, rounds: int) -> dict:
    """(a) and (b) on one chain (module docstring)."""
    from imurig.rig.estimate.joint_heading import warm_up

    warm_up()
    q6 = vqf_body(chain)
    motion = body_motion(chain)
    settle = chain.t_s >= chain.t_s[0] + SETTLE_S
    results = {"6d": q6["child"], "offline": imurig_offline(chain, q6, motion),
               "causal": imurig_causal(chain, q6, motion)}
    tools = {"imurig": lambda: imurig_offline(chain, q6, motion)}
    if with_qmt and chain.kind == "hinge":
        tools["qmt"] = lambda: qmt_hinge(chain, q6, motion)
        tools["qmt_center"] = lambda: qmt_hinge(chain, q6, motion, "center")
    walls: dict[str, list[float]] = {k: [] for k in tools}
    order = list(tools)
    for k in range(rounds):
        for name in (order if k % 2 == 0 else order[::-1]):
            t0 = time.perf_counter()
            q = tools[name]()
            walls[name].append(time.perf_counter() - t0)
            if name != "imurig":
                results[name] = q
    duration = float(chain.t_s[-1] - chain.t_s[0] + 1.0 / chain.rate_hz)
    out: dict = {"duration_s": round(duration, 3), "rate_hz": chain.rate_hz}
    for name, qc in results.items():
        head, incl = relative_errors_deg(chain, q6["parent"], qc)
        ang = joint_angle_errors_deg(chain, q6["parent"], qc)
        row = {"rel_heading_rms_deg": round(_rms(head, settle), 3),
               "rel_heading_p95_deg": round(float(np.percentile(np.abs(head[settle]), 95)), 3),
               "rel_heading_final_deg": round(float(abs(head[-1])), 3),
               "rel_inclination_rms_deg": round(_rms(incl, settle), 3)}
        if chain.kind == "hinge":
            row["flexion_rmse_deg"] = round(_rms(ang, settle), 3)
        else:
            row["cardan_zxy_rmse_deg"] = [round(_rms(ang[:, i], settle), 3) for i in range(3)]
        out[name] = row
    for name, w in walls.items():
        target = out["offline" if name == "imurig" else name]
        target["wall_s_runs"] = [round(x, 4) for x in w]
        target["ms_per_s_of_data"] = round(max(w) / duration * 1e3, 4)
    if "qmt" in out and "ms_per_s_of_data" in out["offline"]:
        # against the faster of qmt's two runs (backward and centred windows)
        fastest = min(out[k]["ms_per_s_of_data"] for k in ("qmt", "qmt_center") if k in out)
        out["imurig_speedup_vs_qmt"] = round(fastest / out["offline"]["ms_per_s_of_data"], 1)
    return out


# -- (c) the causal cost per pose frame -----------------------------------------------------------------------------
def causal_cost(chain: Chain, frames: int = COST_FRAMES) -> dict:
    """µs per pose frame of ``N = rate/60`` samples: ``CausalJointHeading.update`` (one hinge: measurements and
    filter) and the bare ``JointHeadingFilter.update`` (the best of three loops of ``frames`` frames)."""
    from imurig.rig.estimate.joint_heading import (CausalJointHeading, JointHeadingFilter, hinge_measurements,
                                                   warm_up)

    warm_up()
    n = max(1, round(chain.rate_hz / 60.0))
    q6 = vqf_body(chain)
    total = min(frames * n, len(chain.t_s) - n)
    frames = total // n
    phi, w = hinge_measurements(q6["parent"], q6["child"], chain.axis)
    best_full, best_bare = math.inf, math.inf
    plan = _plan(chain)
    slices = [slice(i * n, (i + 1) * n) for i in range(frames)]
    qs = [{k: q[s] for k, q in q6.items()} for s in slices]
    ts = [chain.t_s[s] for s in slices]
    for _ in range(3):
        causal = CausalJointHeading(plan, ["parent", "child"], {"parent": None, "child": "parent"})
        t0 = time.perf_counter()
        for t, q in zip(ts, qs):
            causal.update(t, q)
        best_full = min(best_full, (time.perf_counter() - t0) / frames)
        filt = JointHeadingFilter()
        t0 = time.perf_counter()
        for s, t in zip(slices, ts):
            filt.update(t, phi[s], w[s])
        best_bare = min(best_bare, (time.perf_counter() - t0) / frames)
    return {"samples_per_frame": n, "frames": frames, "joint_us_per_frame": round(best_full * 1e6, 2),
            "filter_only_us_per_frame": round(best_bare * 1e6, 2)}


# -- (d) the full-body recording --------------------------------------------------------------------------------
#: the heading offsets (degrees about the vertical) qmt's full-body example tuned by hand for its recording (the
#: source of replay_logs/full_body_xsens.mcap: github dlaidig/qmt, examples/, commit 0fa8d32), for 6D oriEstIMU
#: estimates with :data:`QMT_ORI_PARAMS` and the mounts of replay_logs/full_body.toml
HAND_TUNED_DEG = {"hip": 0.0, "lower_back": -30.0, "upper_back": 15.0, "head": -45.0, "upper_arm_left": -89.5,
                  "forearm_left": -95.0, "hand_left": -85.0, "upper_arm_right": 60.0, "forearm_right": 80.0,
                  "hand_right": 54.0, "upper_leg_left": -140.0, "lower_leg_left": 105.0, "foot_left": -150.0,
                  "upper_leg_right": 80.0, "lower_leg_right": -155.0, "foot_right": -150.0}
#: an environment variable naming qmt's whole 100-s full_body_example_data.mat (the bundled recording is its first 75
#: s, re-encoded): the full run reads it when it is set and the file is there
FULL_BODY_MAT_ENV = "IMURIG_BENCH_FULL_BODY_MAT"
STANDING_S = 4.0


def full_body_imus(prefer_mat: bool = False):
    """``(rig, {sensor: (gyro, accel)}, rate_hz, source)`` of the full-body recording: the bundled 75-s
    ``replay_logs/full_body_xsens.mcap`` decoded by imurig (or, with ``prefer_mat`` and the MATLAB file it was made
    from named by :data:`FULL_BODY_MAT_ENV`, its whole 100 s)."""
    import os
    from pathlib import Path

    from imurig.cli.bench._data import bundled_file
    from imurig.rig.model import load_rig

    rig = load_rig(bundled_file("replay_logs/full_body.toml"))
    mat = os.environ.get(FULL_BODY_MAT_ENV, "")
    if prefer_mat and mat and Path(mat).is_file():
        import scipy.io

        d = scipy.io.loadmat(mat, squeeze_me=True, struct_as_record=False)
        imus = {b.sensor: (np.asarray(d[b.sensor].gyr, dtype=np.float64),
                           np.asarray(d[b.sensor].acc, dtype=np.float64)) for b in rig.bodies}
        return rig, imus, 100.0, "qmt's full_body_example_data.mat (100 s)"
    from imurig.rig.imu_inputs import load_rig_imus

    blocks, _, _ = load_rig_imus(rig, [str(bundled_file("replay_logs/full_body_xsens.mcap"))])
    rate = 1.0 / float(np.median(np.diff(blocks[rig.bodies[0].sensor].t_s)))
    n = min(len(b) for b in blocks.values())      # the ports carry the same sample grid (one device each)
    imus = {s: (b.gyro_rad_s[:n], b.accel_m_s2[:n]) for s, b in blocks.items()}
    return rig, imus, round(rate, 6), f"replay_logs/full_body_xsens.mcap ({n / rate:.0f} s)"


def _circular_mean_deg(angle_rad: np.ndarray) -> float:
    return math.degrees(math.atan2(float(np.mean(np.sin(angle_rad))), float(np.mean(np.cos(angle_rad)))))


def _misalignment_deg(q_parent: np.ndarray, q_child: np.ndarray, axis: np.ndarray, turn_rad) -> float:
    """RMS angle (°) between the hinge ``axis`` of the parent and of the child turned by ``turn_rad``, in the world."""
    from imurig.rig.estimate.joint_heading import turned

    u = quat.rotate(q_parent, axis)
    v = quat.rotate(turned(q_child, np.broadcast_to(turn_rad, (len(q_child),))), axis)
    return _rms(np.degrees(np.arccos(np.clip(np.sum(u * v, axis=1), -1.0, 1.0))))


def full_body_offsets(prefer_mat: bool = False, with_qmt: bool = True) -> dict:
    """(d) of the module docstring: per hinge joint and per segment, hand-tuned and automatic offsets."""
    from imurig.rig.estimate.joint_heading import hinge_measurements, smoothed_heading, warm_up

    warm_up()
    rig, imus, rate, source = full_body_imus(prefer_mat)
    by_name = {b.name: b for b in rig.bodies}
    q_seg = {}
    for b in rig.bodies:
        gyr, acc = imus[b.sensor]
        q_seg[b.name] = quat.multiply(ori_est_imu_6d(gyr, acc, QMT_ORI_PARAMS), quat.conjugate(b.q_body_sensor))
    n = len(next(iter(q_seg.values())))
    t = np.arange(n) / rate
    hinges = {}
    for b in rig.bodies:
        if not (b.hinge and b.parent):
            continue
        axis = np.asarray(b.hinge_axis, dtype=np.float64)
        phi, w = hinge_measurements(q_seg[b.parent], q_seg[b.name], axis)
        t0 = time.perf_counter()
        delta = smoothed_heading(t, phi, w).delta_rad
        wall = time.perf_counter() - t0
        hand = float(_wrap_deg(HAND_TUNED_DEG[b.name] - HAND_TUNED_DEG[b.parent]))
        auto = float(_wrap_deg(math.degrees(float(np.median(np.unwrap(delta))))))

        row = {"parent": b.parent, "hand_tuned_deg": round(hand, 2), "automatic_deg": round(auto, 2),
               "difference_deg": round(float(_wrap_deg(auto - hand)), 2),
               "automatic_range_deg": [round(float(x), 1) for x in _wrap_deg(np.degrees(np.percentile(
                   np.unwrap(delta), [5, 95])))],
               "axis_misalignment_rms_deg": {
                   "hand_tuned": round(_misalignment_deg(q_seg[b.parent], q_seg[b.name], axis, math.radians(hand)), 2),
                   "automatic": round(_misalignment_deg(q_seg[b.parent], q_seg[b.name], axis, delta), 2)},
               "imurig_wall_s": round(wall, 4)}
        if with_qmt:
            import qmt

            motion = [quat.rotate(by_name[x].q_body_sensor, imus[by_name[x].sensor][0]) for x in (b.parent, b.name)]
            t0 = time.perf_counter()
            out = qmt.headingCorrection(motion[0], motion[1], q_seg[b.parent], q_seg[b.name], t, axis, None,
                                        estSettings={"alignment": "center"})
            row["qmt_wall_s"] = round(time.perf_counter() - t0, 4)
            row["qmt_1d_deg"] = round(float(_wrap_deg(math.degrees(float(np.median(np.unwrap(out[2])))))), 2)
        hinges[b.name] = row
    stand = t < STANDING_S

    def to_pose(name):
        e = quat.multiply(np.asarray(by_name[name].q_ref_body_pose), quat.conjugate(q_seg[name][stand]))
        return 2.0 * np.arctan2(e[:, 3], e[:, 0])

    hip = to_pose(rig.bodies[0].name)
    segments = {}
    for b in rig.bodies:
        auto = _circular_mean_deg(to_pose(b.name) - hip)
        hand = HAND_TUNED_DEG[b.name] - HAND_TUNED_DEG[rig.bodies[0].name]
        segments[b.name] = {"hand_tuned_deg": round(hand, 2), "automatic_deg": round(float(_wrap_deg(auto)), 2),
                            "difference_deg": round(float(_wrap_deg(auto - hand)), 2)}
    return {"scope": f"{source}, 6D by qmt's oriEstIMU {QMT_ORI_PARAMS} (ported), the rig file's mounts; hinges: "
                     f"the smoothed joint heading's median over the recording (child − parent), qmt's 1D "
                     f"headingCorrection (centred windows) beside it; segments: the offset to the rig file's standing "
                     f"pose heading relative to the hip over the first {STANDING_S:g} s",
            "hinges": hinges, "segments": segments}


def run(quick: bool = False) -> dict:
    """The ``joint_heading`` part of ``imurig bench`` (module docstring)."""
    try:
        import qmt  # noqa: F401
        have_qmt = True
    except ImportError:
        have_qmt = False
    duration = QUICK_CHAIN_S if quick else CHAIN_S
    rounds = 1 if quick else ROUNDS
    hinge = make_chain("hinge", duration, RATE_HZ)
    ball = make_chain("ball", duration, RATE_HZ)
    out = {
        "scope": f"offline, synthetic from real motion (BROAD trial 07 as the parent, {duration:g} s at "
                 f"{RATE_HZ:g} Hz, real BROAD noise and bias), the heading-correction step only (both tools from "
                 f"the same VQF 6D body orientations and body-frame gyros; VQF not timed), relative heading error "
                 f"RMS between the two bodies; qmt headingCorrection 1D with default settings (backward windows); "
                 f"wall time the worst of {rounds} round(s), order alternating",
        "hinge": chain_figures(hinge, have_qmt, rounds),
        "ball": chain_figures(ball, False, 1),
        "noise": hinge.noise,
        "causal_cost": {"scope": "causal joint heading per pose frame (N = rate/60 samples) for one hinge joint, "
                                 "in a loop", **causal_cost(hinge)},
        "full_body": full_body_offsets(prefer_mat=not quick, with_qmt=have_qmt)}
    if not have_qmt:
        out["note"] = "qmt not installed (pip install qmt): imurig only"
    return {"joint_heading": out}


def markdown_text(r: dict) -> str:
    """The tables of this part (markdown) from its result ``r`` (``run``'s, or a bench JSON's)."""
    a = r["joint_heading"]
    lines = [f"Scope: {a['scope']}.", "",
             "| chain | estimate | rel. heading RMS ° | p95 ° | rel. inclination RMS ° | joint angle RMSE ° | "
             "ms per s of data |", "|---|---|---|---|---|---|---|"]
    for kind in ("hinge", "ball"):
        f = a[kind]
        for name in ("6d", "offline", "causal", "qmt", "qmt_center"):
            if name not in f:
                continue
            row = f[name]
            ang = row.get("flexion_rmse_deg", row.get("cardan_zxy_rmse_deg"))
            lines.append(f"| {kind} {f['duration_s']:g} s | {name} | {row['rel_heading_rms_deg']:.3f} | "
                         f"{row['rel_heading_p95_deg']:.3f} | {row['rel_inclination_rms_deg']:.3f} | {ang} | "
                         f"{row.get('ms_per_s_of_data', '')} |")
    if "imurig_speedup_vs_qmt" in a["hinge"]:
        lines.append(f"\nimurig offline is {a['hinge']['imurig_speedup_vs_qmt']}× faster than qmt per second of "
                     f"data (worst rounds; against the faster of qmt's two runs).")
    c = a["causal_cost"]
    lines.append(f"\nCausal cost per pose frame of {c['samples_per_frame']} samples: {c['joint_us_per_frame']} µs "
                 f"(CausalJointHeading.update, one hinge), {c['filter_only_us_per_frame']} µs (filter only).")
    fb = a.get("full_body")
    if fb:
        lines += ["", f"Full body: {fb['scope']}.", "",
                  "| hinge (child − parent) | hand-tuned ° | automatic ° | difference ° | automatic 5–95 % ° | "
                  "qmt 1D ° | axis misalignment RMS ° hand / auto |", "|---|---|---|---|---|---|---|"]
        for seg, row in fb["hinges"].items():
            m = row["axis_misalignment_rms_deg"]
            lines.append(f"| {seg} − {row['parent']} | {row['hand_tuned_deg']:.1f} | {row['automatic_deg']:.1f} | "
                         f"{row['difference_deg']:+.1f} | {row['automatic_range_deg']} | {row.get('qmt_1d_deg', '')} | "
                         f"{m['hand_tuned']:.1f} / {m['automatic']:.1f} |")
        lines += ["", "| segment (relative to the hip) | hand-tuned ° | automatic (standing pose) ° | difference ° |",
                  "|---|---|---|---|"]
        for seg, row in fb["segments"].items():
            lines.append(f"| {seg} | {row['hand_tuned_deg']:.1f} | {row['automatic_deg']:.1f} | "
                         f"{row['difference_deg']:+.1f} |")
    return "\n".join(lines) + "\n"


def main() -> int:
    print(markdown_text(run(quick="--quick" in sys.argv)), end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
