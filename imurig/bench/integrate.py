"""Benchmark of the gyro integrator against its peers: batch speed, streaming cost, accuracy under coning.

Peers, measured in the same run on the same samples: scipy ``Rotation`` composition (``from_rotvec`` of each
``ω·Δt``, one product per sample), ``ahrs.filters.AngularRate`` (``method='closed'``), ``imufusion.Ahrs`` with
gain 0 after ``skip_startup()`` (per-sample ``update_no_magnetometer`` calls), and ``vqf.VQF.updateBatch`` gyro-only
(accelerometer zero, which vqf skips). All of them hold each rate over the step (zero-order hold).

Accuracy: the closed-form coning oracle ``q(t) = Rz(Ωt) ⊗ Rx(α) ⊗ Rz(−Ωt)``, body rate
``ω(t) = Ω·(−sin α·sin Ωt, sin α·cos Ωt, cos α − 1)``; the figure is the angle between the integrated and the true
orientation after the whole run.

Run ``python -m imurig.bench.integrate [--quick]`` for a table.
"""
from __future__ import annotations

import json
import statistics
import sys
import time
from dataclasses import dataclass

import numpy as np

from rig import quat
from rig.integrate import DEFAULT_RATE_METHOD, StreamingIntegrator, integrate, warm_up

PEERS = ("imurig", "scipy", "ahrs", "imufusion", "vqf")
CONING_CASES = {"1Hz_100Hz": (1.0, 100.0), "1Hz_400Hz": (1.0, 400.0), "10Hz_1kHz": (10.0, 1000.0)}
CONING_HALF_ANGLE_DEG = 10.0
CONING_DURATION_S = 60.0


@dataclass(frozen=True)
class Coning:
    """Samples of the coning oracle: ``t_s`` (N,), body rate ``gyro_rad_s`` (N, 3), truth ``q_true`` (N, 4),
    exact device increments over ``(t_{k-1}, t_k]``: ``delta_theta_rad`` (N, 3) and ``delta_q_wxyz`` (N, 4)
    (row 0 zero / identity)."""

    t_s: np.ndarray
    gyro_rad_s: np.ndarray
    q_true: np.ndarray
    delta_theta_rad: np.ndarray
    delta_q_wxyz: np.ndarray


def coning(freq_hz: float, half_angle_deg: float, rate_hz: float, duration_s: float,
           t0_s: float = 0.0) -> Coning:
    """The closed-form coning motion sampled at ``rate_hz`` for ``duration_s`` (see module docstring)."""
    n = int(round(duration_s * rate_hz)) + 1
    t = t0_s + np.arange(n) / rate_hz
    om = 2.0 * np.pi * freq_hz
    a = np.radians(half_angle_deg)
    gyro = om * np.column_stack([-np.sin(a) * np.sin(om * t), np.sin(a) * np.cos(om * t),
                                 np.full(n, np.cos(a) - 1.0)])

    def rz(angle):
        return np.column_stack([np.cos(angle / 2), np.zeros_like(angle), np.zeros_like(angle), np.sin(angle / 2)])

    rx = np.array([np.cos(a / 2), np.sin(a / 2), 0.0, 0.0])
    q_true = quat.multiply(quat.multiply(rz(om * t), rx), rz(-om * t))
    # ∫ω dt over each interval, in closed form
    theta = np.zeros((n, 3))
    theta[1:, 0] = np.sin(a) * (np.cos(om * t[1:]) - np.cos(om * t[:-1]))
    theta[1:, 1] = np.sin(a) * (np.sin(om * t[1:]) - np.sin(om * t[:-1]))
    theta[1:, 2] = om * (np.cos(a) - 1.0) * np.diff(t)
    dq = np.tile(quat.IDENTITY, (n, 1))
    dq[1:] = quat.multiply(quat.conjugate(q_true[:-1]), q_true[1:])
    return Coning(t, gyro, q_true, theta, dq)


def _timed(fn, repeats: int) -> dict:
    """Median, min and max wall time (s) of ``repeats`` calls of ``fn``."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return {"median_s": statistics.median(times), "min_s": min(times), "max_s": max(times), "runs": repeats}


# Each peer: integrate (t, gyro, q0) -> final q (4,), gyro-only, zero-order hold.

def _imurig(t, w, q0, method=DEFAULT_RATE_METHOD):
    return integrate(t, w, method=method, q0=q0)[0][-1]


def _scipy(t, w, q0):
    from scipy.spatial.transform import Rotation

    steps = Rotation.from_rotvec(w[:-1] * np.diff(t)[:, None])
    r = Rotation.from_quat(q0, scalar_first=True)
    for i in range(len(steps)):
        r = r * steps[i]
    return r.as_quat(scalar_first=True)


def _ahrs(t, w, q0):
    from ahrs.filters import AngularRate

    dt = float(np.median(np.diff(t)))
    # AngularRate integrates row k with ω_k (its Q[k] = f(Q[k-1], gyr[k])); feed it ω_{k-1} on row k so it holds
    # each sample over the step after it, like every other peer here
    gyr = np.vstack([w[:1], w[:-1]])
    f = AngularRate(gyr=gyr, q0=np.asarray(q0), frequency=1.0 / dt, method="closed")
    return f.Q[-1]


def _imufusion(t, w, q0):
    import imufusion

    settings = imufusion.AhrsSettings()
    settings.gain = 0.0                                   # gyro only
    settings.sample_rate = 1.0 / float(np.median(np.diff(t)))
    ahrs = imufusion.Ahrs()
    ahrs.set_settings(settings)
    ahrs.skip_startup()                                   # else yaw is held at zero for its 3 s start-up
    ahrs.set_quaternion(np.asarray(q0, dtype=np.float64))
    dps = np.degrees(w)
    gravity_g = np.array([0.0, 0.0, 1.0])
    for k in range(len(t) - 1):
        ahrs.update_no_magnetometer(dps[k], gravity_g)
    return np.asarray(ahrs.get_quaternion(), dtype=np.float64)


def _vqf(t, w, q0):
    from vqf import VQF

    dt = float(np.median(np.diff(t)))
    v = VQF(dt)
    acc = np.zeros_like(w)
    out = v.updateBatch(np.ascontiguousarray(w[:-1]), np.ascontiguousarray(acc[:-1]))
    return quat.multiply(q0, out["quat6D"][-1])


PEER_FUNCS = {"imurig": _imurig, "scipy": _scipy, "ahrs": _ahrs, "imufusion": _imufusion, "vqf": _vqf}
