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
from imurig.bench._timing import timed as _timed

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




def _timed_interleaved(fns: dict, repeats: int) -> dict:
    """Like :func:`_timed` for several functions, run in turn in each round, so that load from other processes
    falls on all of them alike."""
    times: dict = {name: [] for name in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t0)
    return {name: {"median_s": statistics.median(ts), "min_s": min(ts), "max_s": max(ts), "runs": repeats,
                   "times_s": ts} for name, ts in times.items()}


def _round_ratios(timings: dict, ours: str) -> dict:
    """Median over rounds of ``time(peer) / time(ours)`` from :func:`_timed_interleaved` (robust to load that
    changes between rounds)."""
    mine = timings[ours]["times_s"]
    return {name: statistics.median(p / m for p, m in zip(t["times_s"], mine))
            for name, t in timings.items() if name != ours}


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


def _random_motion(n: int, rate_hz: float = 1000.0, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """``n`` samples of a smooth random body rate (rad/s) at ``rate_hz``: what speed runs on."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / rate_hz
    w = np.column_stack([np.sin(t * f + p) for f, p in zip(rng.uniform(1, 5, 3), rng.uniform(0, 6, 3))])
    return t, w


def _streaming_us(n: int, repeats: int) -> dict:
    """µs per sample of one-sample updates: ours (causal4, zoh) and the peers that have a per-sample call, in
    interleaved rounds (a slow phase of the shared machine falls on all of them alike); ``imurig_speedup_per_round``
    is the median over rounds of each peer's time over causal4's."""
    t, w = _random_motion(n)
    tl, wl = t.tolist(), w.tolist()
    fns = {}
    for method in ("causal4", "zoh"):
        def ours(method=method):
            s = StreamingIntegrator(method=method, nominal_dt_s=1e-3)
            for i in range(n):
                s.update(tl[i], wl[i])
        fns[f"imurig_{method}"] = ours
    try:
        import imufusion

        dps = np.degrees(w)
        g = np.array([0.0, 0.0, 1.0])

        def fusion():
            settings = imufusion.AhrsSettings()
            settings.gain = 0.0
            settings.sample_rate = 1000.0
            a = imufusion.Ahrs()
            a.set_settings(settings)
            a.skip_startup()
            for i in range(n):
                a.update_no_magnetometer(dps[i], g)
                a.get_quaternion()
        fns["imufusion"] = fusion
    except ImportError:
        pass
    try:
        from vqf import VQF

        acc = np.zeros((n, 3))

        def vqf_update():
            v = VQF(1e-3)
            for i in range(n):
                v.update(w[i], acc[i])
                v.getQuat6D()
        fns["vqf"] = vqf_update
    except ImportError:
        pass
    timings = _timed_interleaved(fns, repeats)
    out = {name: _per_sample(timing, n) for name, timing in timings.items()}
    out["imurig_speedup_per_round"] = {k: round(v, 3) for k, v in _round_ratios(timings, "imurig_causal4").items()}
    return out


def _per_sample(timing: dict, n: int) -> dict:
    return {"median_us": timing["median_s"] / n * 1e6, "min_us": timing["min_s"] / n * 1e6,
            "max_us": timing["max_s"] / n * 1e6, "runs": timing["runs"], "samples": n}


def _rate(timing: dict, n: int) -> dict:
    return {"median": n / timing["median_s"], "min": n / timing["max_s"], "max": n / timing["min_s"],
            "runs": timing["runs"], "samples": n}


def run(quick: bool = False) -> dict:
    """Measure everything; returns JSON-able figures (rates in samples/s: median with min and max of the runs).

    ``integrate_samples_per_s`` compares imurig's default offline method with the peers; scipy and ahrs, which
    loop in Python at tens of thousands of samples/s, are timed on fewer samples (their ``samples`` field).
    """
    from rig.integrate import have_numba

    warm_up()   # compile or load the numba kernels now, so first-call JIT time is not counted
    available = {}
    for name in PEERS:
        try:
            PEER_FUNCS[name](np.arange(4) * 1e-3, np.zeros((4, 3)), quat.IDENTITY)
            available[name] = True
        except ImportError:
            available[name] = False
    sizes = [10**6] if quick else [10**6, 10**7]
    slow_n = 20_000 if quick else 100_000
    repeats = 3 if quick else 7
    result: dict = {"numba": have_numba(), "quick": quick, "default_method": DEFAULT_RATE_METHOD}
    # batch speed: the fast ones interleaved round by round on the same 1e6 samples; the Python loops on fewer
    t, w = _random_motion(sizes[0])
    fast = [name for name in ("imurig", "vqf") if available[name]]
    timings = _timed_interleaved({name: (lambda name=name: PEER_FUNCS[name](t, w, quat.IDENTITY))
                                  for name in fast}, repeats)
    speed = {name: _rate(timings[name], sizes[0]) for name in fast}
    result["imurig_speedup_per_round"] = _round_ratios(timings, "imurig") if "vqf" in timings else {}
    if available["imufusion"]:   # a Python loop of per-sample calls: timed on its own, after the compiled ones
        speed["imufusion"] = _rate(_timed(lambda: PEER_FUNCS["imufusion"](t, w, quat.IDENTITY), 3), sizes[0])
    for name in ("scipy", "ahrs"):
        if available[name]:
            speed[name] = _rate(_timed(lambda: PEER_FUNCS[name](t[:slow_n], w[:slow_n], quat.IDENTITY),
                                       1 if quick else 2), slow_n)
    result["integrate_samples_per_s"] = {k: speed[k]["median"] for k in PEERS if k in speed}
    result["integrate_samples_per_s_detail"] = {k: speed[k] for k in PEERS if k in speed}
    per_method: dict = {}
    for n in sizes:
        tn, wn = (t, w) if n == sizes[0] else _random_motion(n)
        fns = {method: (lambda method=method: integrate(tn, wn, method=method))
               for method in ("zoh", "causal4", "centred4")}
        if available["vqf"]:
            fns["vqf"] = lambda: PEER_FUNCS["vqf"](tn, wn, quat.IDENTITY)
        timings_n = _timed_interleaved(fns, repeats)
        for name, timing in timings_n.items():
            per_method.setdefault(name, {})[str(n)] = _rate(timing, n)
        if "vqf" in timings_n:
            result.setdefault("centred4_speedup_vs_vqf_per_round", {})[str(n)] = \
                _round_ratios({k: timings_n[k] for k in ("centred4", "vqf")}, "centred4")["vqf"]
        del tn, wn, fns
    result["batch_samples_per_s_by_size"] = per_method
    # accuracy on the coning oracle
    errors: dict = {}
    for case, (freq_hz, rate_hz) in CONING_CASES.items():
        c = coning(freq_hz, CONING_HALF_ANGLE_DEG, rate_hz, CONING_DURATION_S)
        row = {}
        for name in PEERS:
            if available[name]:
                q = PEER_FUNCS[name](c.t_s, c.gyro_rad_s, c.q_true[0])
                row[name] = float(np.degrees(quat.angle_between_rad(q, c.q_true[-1])))
        for method in ("zoh", "causal4", "centred4"):
            row[f"imurig_{method}"] = float(np.degrees(quat.angle_between_rad(
                _imurig(c.t_s, c.gyro_rad_s, c.q_true[0], method), c.q_true[-1])))
        q, _ = integrate(c.t_s, None, delta_theta_rad=c.delta_theta_rad, q0=c.q_true[0])
        row["imurig_deltatheta"] = float(np.degrees(quat.angle_between_rad(q[-1], c.q_true[-1])))
        q, _ = integrate(c.t_s, None, delta_q_wxyz=c.delta_q_wxyz, q0=c.q_true[0])
        row["imurig_deltaq"] = float(np.degrees(quat.angle_between_rad(q[-1], c.q_true[-1])))
        errors[case] = row
    result["coning_final_error_deg"] = {k: v for k, v in errors["1Hz_100Hz"].items() if k in PEERS}
    result["coning_final_error_deg_10Hz_1kHz"] = {k: v for k, v in errors["10Hz_1kHz"].items() if k in PEERS}
    result["coning_final_error_deg_by_case"] = errors
    result["streaming_us_per_sample"] = _streaming_us(20_000 if quick else 100_000, 3 if quick else 7)
    return result


def _table(r: dict) -> str:
    lines = [f"imurig integrator benchmark (numba: {r['numba']}, default offline method: {r['default_method']})",
             "", "batch, samples/s (median of runs; min-max) — imurig = default method"]
    ours = r["integrate_samples_per_s"].get("imurig", float("nan"))
    for name, d in r["integrate_samples_per_s_detail"].items():
        lines.append(f"  {name:10s} {d['median'] / 1e6:9.3f} M/s  ({d['min'] / 1e6:.3f}-{d['max'] / 1e6:.3f}) "
                     f"on {d['samples']:.0e} samples; imurig/{name} = {ours / d['median']:.2f}")
    lines.append("  imurig speed-up, median over rounds of time(peer)/time(imurig): " + ", ".join(
        f"{k} {v:.2f}×" for k, v in r.get("imurig_speedup_per_round", {}).items()))
    lines.append("")
    lines.append("batch by size, M samples/s")
    for method, by_n in r["batch_samples_per_s_by_size"].items():
        lines.append(f"  {method:10s} " + "  ".join(f"{n}: {d['median'] / 1e6:.2f} ({d['min'] / 1e6:.2f}-"
                                                    f"{d['max'] / 1e6:.2f})" for n, d in by_n.items()))
    lines.append("  centred4 speed-up over vqf per round (median): " + ", ".join(
        f"{n}: {v:.2f}×" for n, v in r.get("centred4_speedup_vs_vqf_per_round", {}).items()))
    lines.append("")
    lines.append(f"coning final error after {CONING_DURATION_S:.0f} s, {CONING_HALF_ANGLE_DEG:.0f}° half-cone, degrees")
    cases = list(r["coning_final_error_deg_by_case"])
    lines.append("  " + " " * 18 + "".join(f"{c:>14s}" for c in cases))
    names = list(r["coning_final_error_deg_by_case"][cases[0]])
    for name in names:
        lines.append(f"  {name:18s}" + "".join(f"{r['coning_final_error_deg_by_case'][c][name]:14.3g}"
                                               for c in cases))
    lines.append("")
    lines.append("streaming, µs per sample (median; min-max)")
    for name, d in r["streaming_us_per_sample"].items():
        if "median_us" in d:
            lines.append(f"  {name:16s} {d['median_us']:7.2f}  ({d['min_us']:.2f}-{d['max_us']:.2f})")
    lines.append("  peers' time / causal4's, per round: " + ", ".join(
        f"{k} {v:.2f}×" for k, v in r["streaming_us_per_sample"].get("imurig_speedup_per_round", {}).items()))
    return "\n".join(lines)


if __name__ == "__main__":
    figures = run(quick="--quick" in sys.argv)
    if "--json" in sys.argv:
        print(json.dumps(figures, indent=1))
    else:
        print(_table(figures))
