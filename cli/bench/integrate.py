"""Benchmark of the gyro integrator against its peers: batch speed, streaming cost, accuracy under coning.

Peers, measured in the same run on the same samples: scipy ``Rotation`` composition (``from_rotvec`` of each
``ω·Δt``, one product per sample), ``ahrs.filters.AngularRate`` (``method='closed'``), ``imufusion.Ahrs`` with
gain 0 after ``skip_startup()`` (per-sample ``update_no_magnetometer`` calls), and ``vqf.VQF.updateBatch`` gyro-only
(accelerometer zero, which vqf skips). All of them hold each rate over the step (zero-order hold).

Accuracy: the closed-form coning oracle ``q(t) = Rz(Ωt) ⊗ Rx(α) ⊗ Rz(−Ωt)``, body rate
``ω(t) = Ω·(−sin α·sin Ωt, sin α·cos Ωt, cos α − 1)``; the figure is the angle between the integrated and the true
orientation after the whole run.

Run ``python -m imurig.cli.bench.integrate [--quick]`` for a table.
"""
from __future__ import annotations

import json
import statistics
import sys
import time
from dataclasses import dataclass

import numpy as np

from imurig import quat
from imurig.cli.bench._timing import timed as _timed
from imurig.rig.estimate.integrate import (
    DEFAULT_RATE_METHOD,
    DEFAULT_STREAMING_METHOD,
    StreamingIntegrator,
    integrate,
    warm_up,
)

PEERS = ("imurig", "scipy", "ahrs", "imufusion", "vqf")
CONING_CASES = {"1Hz_100Hz": (1.0, 100.0), "1Hz_400Hz": (1.0, 400.0), "10Hz_1kHz": (10.0, 1000.0)}
CONING_HALF_ANGLE_DEG = 10.0
CONING_DURATION_S = 60.0
CONING_SCOPE = ("noise-free synthetic coning, final error after 60 s; imurig = centred4 (offline, one sample of "
                "look-ahead), imurig_live = causal4 (live); every peer is causal zero-order hold. It measures the "
                "integration scheme alone: on real data the error is set by gyro bias and noise (broad_rmse_deg)")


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


def _per_sample_contenders(t: np.ndarray, w: np.ndarray) -> dict:
    """One function per contender that takes the n samples one at a time and gets the orientation after each.

    Fair by construction: every contender indexes numpy rows inside the timed loop (``t[i]``, ``w[i]``; vqf and
    imufusion take no lists), in the unit it takes (imufusion °/s, converted before the timer as a device driver
    would deliver it), and reads the orientation after every sample in its cheapest way (imurig's ``update``
    returns it; vqf ``getQuat6D()``, imufusion ``get_quaternion()``)."""
    n = len(t)
    fns = {}
    for method in ("causal4", "zoh"):
        def ours(method=method):
            s = StreamingIntegrator(method=method, nominal_dt_s=1e-3)
            for i in range(n):
                s.update(t[i], w[i])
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

        def vqf_update(params=None):
            v = VQF(1e-3, **(params or {}))
            for i in range(n):
                v.update(w[i], acc[i])
                v.getQuat6D()
        fns["vqf"] = vqf_update
        fns["vqf_no_bias"] = lambda: vqf_update(VQF_NO_BIAS)
    except ImportError:
        pass
    return fns


def _streaming_us(n: int, repeats: int) -> dict:
    """µs per sample of one-sample updates (see :func:`_per_sample_contenders`), in interleaved rounds (a slow
    phase of the shared machine falls on all of them alike); ``imurig_speedup_per_round`` is the median over rounds
    of each peer's time over causal4's (> 1: imurig's live update is faster)."""
    t, w = _random_motion(n)
    timings = _timed_interleaved(_per_sample_contenders(t, w), repeats)
    out = {name: _per_sample(timing, n) for name, timing in timings.items()}
    out["imurig_speedup_per_round"] = {k: round(v, 3) for k, v in _round_ratios(timings, "imurig_causal4").items()}
    out["input"] = "numpy rows indexed inside the timer, for every contender"
    out["work"] = {k: v for k, v in CONTENDER_WORK.items() if k in timings}
    return out


BLOCK_SIZES = (1, 4, 16, 64)
#: vqf with its rest and motion bias estimation off: the same work as imurig's bare causal4 (vqf's defaults also
#: estimate a gyro bias, which imurig's integrator alone does not)
VQF_NO_BIAS = {"restBiasEstEnabled": False, "motionBiasEstEnabled": False}
#: what each per-sample and per-block contender does, for the JSON beside its figures
CONTENDER_WORK = {
    "imurig_causal4": "imurig StreamingIntegrator causal4, no bias estimation",
    "imurig_zoh": "imurig StreamingIntegrator zoh, no bias estimation",
    "vqf": "vqf.VQF defaults: 6D with rest and motion gyro bias estimation (accelerometer zero: its update skipped)",
    "vqf_no_bias": "vqf.VQF with restBiasEstEnabled and motionBiasEstEnabled off: the same work as imurig causal4",
    "imufusion": "imufusion.Ahrs gain 0 after skip_startup (gyro integration only)",
}


def _block_us(n: int, repeats: int) -> dict:
    """µs per sample when the samples come in blocks of 1-64 (what one serial read holds, and what the live
    stream calls per read): imurig ``StreamingIntegrator.update_block`` (causal4) against ``vqf.updateBatch``
    (``quat6D`` of every row), each block a slice of the same numpy arrays. imufusion has no block call (its
    per-sample figure is above)."""
    t, w = _random_motion(n)
    try:
        from vqf import VQF
    except ImportError:
        VQF = None
    acc = np.zeros((n, 3))
    out: dict = {}
    for size in BLOCK_SIZES:
        starts = range(0, n, size)

        def ours(size=size, starts=starts):
            s = StreamingIntegrator(method="causal4", nominal_dt_s=1e-3)
            for a in starts:
                s.update_block(t[a:a + size], w[a:a + size])
        fns = {"imurig_causal4": ours}
        if VQF is not None:
            def vqf_batch(size=size, starts=starts, params=None):
                v = VQF(1e-3, **(params or {}))
                for a in starts:
                    v.updateBatch(w[a:a + size], acc[a:a + size])["quat6D"]
            fns["vqf"] = vqf_batch
            fns["vqf_no_bias"] = lambda vqf_batch=vqf_batch: vqf_batch(params=VQF_NO_BIAS)
        timings = _timed_interleaved(fns, repeats)
        row = {name: round(timing["median_s"] / n * 1e6, 4) for name, timing in timings.items()}
        if "vqf" in timings:
            ratios = _round_ratios(timings, "imurig_causal4")
            row["imurig_speedup_per_round"] = round(ratios["vqf"], 3)
            row["imurig_speedup_per_round_vs_vqf_no_bias"] = round(ratios["vqf_no_bias"], 3)
        out[str(size)] = row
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
    from imurig.rig.estimate.integrate import have_numba

    warm_up()   # compile or load the numba kernels now, so first-call JIT time is not counted
    available = {}
    for name in PEERS:
        try:
            PEER_FUNCS[name](np.arange(4) * 1e-3, np.zeros((4, 3)), quat.IDENTITY)
            available[name] = True
        except ImportError:
            available[name] = False
    compiled = have_numba()
    # Without numba (a platform with no wheels, or IMURIG_NO_NUMBA=1) the numpy path runs ~20x slower: the same
    # figures on smaller sizes, so that the bench still finishes in minutes.
    sizes = [10**6] if quick or not compiled else [10**6, 10**7]
    slow_n = 20_000 if quick else 100_000
    repeats = 3 if quick or not compiled else 7
    stream_n = (20_000 if quick else 100_000) if compiled else 10_000
    result: dict = {"numba": compiled, "kernels": "numba" if compiled else "numpy (no numba)", "quick": quick,
                    "default_method": DEFAULT_RATE_METHOD, "default_live_method": DEFAULT_STREAMING_METHOD}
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
    # imurig = the default offline method (centred4, one sample of look-ahead); imurig_live = causal4, what live
    # and replay run; the peers are all causal zero-order hold. Noise-free synthetic coning: the scheme's own error.
    headline = ("imurig", "imurig_live", *PEERS[1:])
    for case, key in (("1Hz_100Hz", "coning_final_error_deg"), ("10Hz_1kHz", "coning_final_error_deg_10Hz_1kHz")):
        row = dict(errors[case], imurig_live=errors[case]["imurig_causal4"])
        result[key] = {k: row[k] for k in headline if k in row}
    result["coning_final_error_deg_by_case"] = errors
    result["coning_scope"] = CONING_SCOPE
    result["streaming_us_per_sample"] = _streaming_us(stream_n, repeats)
    result["streaming_block_us_per_sample"] = _block_us(stream_n, repeats)
    return result


def _table(r: dict) -> str:
    lines = [f"imurig integrator benchmark (kernels: {r['kernels']}, default offline method: {r['default_method']}, "
             f"live: {r['default_live_method']})",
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
    lines.append(f"coning final error after {CONING_DURATION_S:.0f} s, {CONING_HALF_ANGLE_DEG:.0f}° half-cone, "
                 f"degrees")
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
    lines.append("")
    lines.append("blocks of one read, µs per sample (median): block size: imurig causal4 / vqf updateBatch")
    for size, row in r["streaming_block_us_per_sample"].items():
        lines.append(f"  {size:>3}: {row['imurig_causal4']:.3f} / {row.get('vqf', float('nan')):.3f}"
                     + (f"  ({row['imurig_speedup_per_round']:.2f}× per round)" if "imurig_speedup_per_round" in row
                        else ""))
    return "\n".join(lines)


if __name__ == "__main__":
    figures = run(quick="--quick" in sys.argv)
    if "--json" in sys.argv:
        print(json.dumps(figures, indent=1))
    else:
        print(_table(figures))
