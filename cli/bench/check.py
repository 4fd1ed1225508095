"""Benchmark of the accuracy-check pipeline against straightforward peers, measured in the same run.

- Technical frames: our batched weighted Kabsch fit (one stacked SVD for all frames) against scipy
  ``Rotation.align_vectors`` called frame by frame, on 5-marker clusters with 0.5 mm noise.
- Time offset: our masked Pearson correlation over every lag by FFT against a loop of ``np.corrcoef`` per lag,
  on the angular-speed norms of BROAD trial 07 (±0.5 s of lag).
- BROAD error angles: ours (quaternion components) against scipy ``Rotation`` (products and magnitudes).
- The whole ``check`` of BROAD trial 07 against itself (no ribbon picture).

imurig and each peer are timed round by round (interleaved); figures are medians with min and max.
Run ``python -m imurig.cli.bench.check [--quick] [--json]`` for a table.
"""
from __future__ import annotations

import json
import statistics
import sys
import time

import numpy as np
from scipy.spatial.transform import Rotation

from imurig.cli.bench._data import bundled_file
from imurig.cli.bench._timing import timed as _timed

TRIAL07 = bundled_file("replay_logs/broad/07_undisturbed_fast_rotation_B.hdf5")




def _timed_pair(ours, peer, repeats: int, peer_repeats: int | None = None) -> tuple[dict, dict]:
    """Time ``ours`` and ``peer`` round by round (interleaved), so that load from other jobs falls on both alike."""
    a, b = [], []
    for i in range(repeats):
        t0 = time.perf_counter()
        ours()
        a.append(time.perf_counter() - t0)
        if peer_repeats is None or i < peer_repeats:
            t0 = time.perf_counter()
            peer()
            b.append(time.perf_counter() - t0)

    def stats(times):
        return {"median_s": statistics.median(times), "min_s": min(times), "max_s": max(times), "runs": len(times)}

    return stats(a), stats(b)


def _clusters(n: int, seed: int = 0) -> np.ndarray:
    geometry = np.array([[0, 0, 0], [0.12, 0, 0], [0.03, 0.09, 0], [0.05, 0.04, 0.06], [0.10, 0.07, 0.02]])
    r = Rotation.random(n, random_state=seed).as_matrix()
    rng = np.random.default_rng(seed)
    return np.einsum("nij,mj->nmi", r, geometry) + rng.normal(0, 5e-4, (n, 5, 3)), geometry


def bench_frames(quick: bool) -> dict:
    from imurig.rig.check.technical_frames import fit_cluster

    n, n_peer = (20000, 1000) if quick else (100000, 5000)
    p, g = _clusters(n)

    def peer():
        gc = g - g.mean(axis=0)
        for k in range(n_peer):
            Rotation.align_vectors(p[k] - p[k].mean(axis=0), gc)

    ours, scipy_ = _timed_pair(lambda: fit_cluster(p, g), peer, 3 if quick else 5)
    ours_rate = n / ours["median_s"]
    peer_rate = n_peer / scipy_["median_s"]
    return {"frames": n, "imurig_frames_per_s": ours_rate, "imurig": ours,
            "peer_frames": n_peer, "scipy_align_vectors_frames_per_s": peer_rate, "scipy_align_vectors": scipy_,
            "speedup": ours_rate / peer_rate}


def _speeds():
    from imurig.drivers.broad import read_broad
    from imurig.rig.check import align

    tr = read_broad(TRIAL07)
    s_ref = np.linalg.norm(align.lowpass(align.body_rate_from_orientation(tr.t_s, tr.opt_quat), tr.rate_hz), axis=1)
    s_imu = np.linalg.norm(align.lowpass(tr.block.gyro_rad_s, tr.rate_hz), axis=1)
    return tr, s_imu, s_ref


def bench_time_offset(quick: bool) -> dict:
    from imurig.rig.check import align

    tr, s_imu, s_ref = _speeds()
    max_lag_s = 0.5
    found = align.estimate_time_offset(tr.t_s, s_imu, tr.t_s, s_ref, max_lag_s=max_lag_s).offset_s
    lags = np.arange(-int(max_lag_s * tr.rate_hz), int(max_lag_s * tr.rate_hz) + 1)
    ok_ref = np.isfinite(s_ref)

    def peer():
        best, best_lag = -2.0, 0
        for lag in lags:      # reference sample k against IMU sample k - lag
            a = s_ref[max(lag, 0):len(s_ref) + min(lag, 0)]
            b = s_imu[max(-lag, 0):len(s_imu) - max(lag, 0)]
            m = ok_ref[max(lag, 0):len(s_ref) + min(lag, 0)]
            r = np.corrcoef(a[m], b[m])[0, 1]
            if r > best:
                best, best_lag = r, lag
        return best_lag

    ours, loop = _timed_pair(lambda: align.estimate_time_offset(tr.t_s, s_imu, tr.t_s, s_ref, max_lag_s=max_lag_s),
                             peer, 3 if quick else 5, 1 if quick else 3)
    peer_lag_s = peer() / tr.rate_hz
    return {"samples": len(tr.t_s), "lags": len(lags), "imurig": ours, "corrcoef_loop": loop,
            "speedup": loop["median_s"] / ours["median_s"], "imurig_offset_s": found,
            "corrcoef_loop_offset_s": peer_lag_s}


def bench_metrics(quick: bool) -> dict:
    from imurig.rig.check import metrics

    n = 200000 if quick else 1000000
    q_ref = Rotation.random(n, random_state=1).as_quat(scalar_first=True)
    q_est = (Rotation.from_rotvec(np.random.default_rng(1).normal(0, 0.1, (n, 3)))
             * Rotation.from_quat(q_ref, scalar_first=True)).as_quat(scalar_first=True)
    def peer():
        r = Rotation.from_quat(q_est, scalar_first=True) * Rotation.from_quat(q_ref, scalar_first=True).inv()
        z = r.apply([0.0, 0.0, 1.0])
        return r.magnitude(), np.arccos(np.clip(z[:, 2], -1, 1))

    ours, scipy_ = _timed_pair(lambda: metrics.error_angles(q_est, q_ref), peer, 5)
    return {"samples": n, "imurig": ours, "scipy_rotation": scipy_,
            "speedup": scipy_["median_s"] / ours["median_s"]}


def bench_check(quick: bool) -> dict:
    from imurig.rig.check.sensor_check import CheckParams, check_one

    params = CheckParams(estimators=("gyro",))
    check_one(TRIAL07, TRIAL07, params)          # warm-up: compiled kernels, file cache
    whole = _timed(lambda: check_one(TRIAL07, TRIAL07, params), 1 if quick else 3)
    return {"trial": TRIAL07.stem, "samples": 52518, "check_one": whole}


def run(quick: bool = False) -> dict:
    """Figures of the check pipeline and its peers (JSON-able). Headlines, each ``{"imurig": x, <peer>: y}``:
    ``check_frames_per_s`` (faster is better), ``check_time_offset_ms`` and ``check_error_angles_ms`` (medians,
    smaller is better); the details under ``check_technical_frames``, ``check_time_offset``,
    ``check_error_angles`` and ``check_trial07``."""
    f, o, e = bench_frames(quick), bench_time_offset(quick), bench_metrics(quick)
    return {
        "check_frames_per_s": {"imurig": f["imurig_frames_per_s"],
                               "scipy_align_vectors": f["scipy_align_vectors_frames_per_s"]},
        "check_time_offset_ms": {"imurig": o["imurig"]["median_s"] * 1e3,
                                 "corrcoef_loop": o["corrcoef_loop"]["median_s"] * 1e3},
        "check_error_angles_ms": {"imurig": e["imurig"]["median_s"] * 1e3,
                                  "scipy_rotation": e["scipy_rotation"]["median_s"] * 1e3},
        "check_technical_frames": f, "check_time_offset": o, "check_error_angles": e,
        "check_trial07": bench_check(quick),
    }


def main(argv: list[str]) -> int:
    res = run(quick="--quick" in argv)
    f, o, e, c = (res["check_technical_frames"], res["check_time_offset"], res["check_error_angles"],
                  res["check_trial07"])
    rows = [
        ("technical frames (5 markers)", f"{f['imurig_frames_per_s']:,.0f} frames/s",
         f"scipy align_vectors loop {f['scipy_align_vectors_frames_per_s']:,.0f} frames/s", f"{f['speedup']:.0f}x"),
        (f"time offset ({o['samples']} samples, {o['lags']} lags)", f"{o['imurig']['median_s'] * 1e3:.1f} ms",
         f"corrcoef loop {o['corrcoef_loop']['median_s'] * 1e3:.0f} ms", f"{o['speedup']:.0f}x"),
        (f"error angles ({e['samples']:,} samples)", f"{e['imurig']['median_s'] * 1e3:.1f} ms",
         f"scipy Rotation {e['scipy_rotation']['median_s'] * 1e3:.1f} ms", f"{e['speedup']:.1f}x"),
        ("check_one BROAD 07 (gyro, no picture)", f"{c['check_one']['median_s']:.2f} s", "", ""),
    ]
    for r in rows:
        print(f"{r[0]:<42} {r[1]:>20}   {r[2]:<40} {r[3]:>6}")
    print(f"offsets found: ours {o['imurig_offset_s'] * 1e3:.2f} ms, corrcoef loop {o['corrcoef_loop_offset_s'] * 1e3:.2f} ms "
          "(integer lags)")
    if "--json" in argv:
        print(json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
