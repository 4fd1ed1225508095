"""Accuracy on real data: every bundled BROAD trial, each integration method and the fusion filters, BROAD's RMSEs.

The coning oracle (``cli/bench/integrate.py``) measures an integration scheme on noise-free synthetic motion. Real
gyros add bias and noise, and this table shows what is left of the scheme's lead there. Every estimate gets the
same input: the trial's gyro (and, for vqf and fusion, accelerometer and magnetometer) from the first sample with a
valid optical reference, less the gyro bias of the first rest phase (``rig.estimate.bias.estimate_bias``, as
``imurig check --bias auto`` takes it). Gyro-only integration (``zoh``, ``causal4``, ``centred4``) starts at that sample's
``opt_quat``; vqf and fusion read the magnetometer, so their ENU frame is BROAD's and they are scored as they are.
Scores: BROAD's total, heading and inclination RMSE (degrees) over the trial's ``movement`` samples.

Run ``python -m imurig.cli.bench.accuracy`` for the table.
"""
from __future__ import annotations

import sys
import time

import numpy as np

from imurig.cli.bench._data import bundled_file

TRIALS = ("02_undisturbed_slow_rotation_B", "07_undisturbed_fast_rotation_B", "10_undisturbed_slow_translation_A",
          "24_disturbed_tapping_A", "33_disturbed_attached_magnet_2cm")
GYRO_METHODS = ("zoh", "causal4", "centred4")
FILTERS = ("vqf", "fusion")
SCOPE = ("real BROAD trials (285.7 Hz, hand-moved IMU, optical reference); gyro methods started at the first valid "
         "optical orientation with the first rest phase's bias removed, vqf and fusion 9D in BROAD's ENU frame; "
         "total RMSE over the movement samples, degrees")


def trial_rmse(path) -> dict:
    """``{method: {"total", "heading", "inclination"}}`` for one trial (see the module docstring)."""
    from imurig.drivers.broad import read_broad
    from imurig.rig.check.metrics import broad_rmse_deg
    from imurig.rig.estimate.bias import estimate_bias
    from imurig.rig.estimate.estimators import ESTIMATORS, estimate

    trial = read_broad(path)
    block = trial.block
    k0 = int(np.argmax(np.isfinite(trial.opt_quat).all(axis=1)))
    bias = estimate_bias(block.t_s, block.gyro_rad_s).bias_rad_s
    sub = block.rows(np.arange(k0, len(block)))
    ref, moving = trial.opt_quat[k0:], trial.movement[k0:]
    out = {}
    for method in GYRO_METHODS:
        q = estimate("gyro", sub, q0=trial.opt_quat[k0], bias_rad_s=bias, method=method)
        out[method] = broad_rmse_deg(q, ref, moving)
    for name in FILTERS:
        if name in ESTIMATORS:
            out[name] = broad_rmse_deg(estimate(name, sub, bias_rad_s=bias), ref, moving)
    return out


def run(quick: bool = False) -> dict:
    """``broad_rmse_deg``: ``{trial: {method: total RMSE}}`` (all five trials also with ``quick``: it takes seconds),
    the heading and inclination RMSEs under ``broad_rmse_deg_detail``, and per trial the ratio zoh / centred4
    (``centred4_lead_over_zoh``: what the 4th-order scheme gains on real data)."""
    totals, detail, lead, seconds = {}, {}, {}, {}
    for name in TRIALS:
        t0 = time.perf_counter()
        rmse = trial_rmse(bundled_file(f"replay_logs/broad/{name}.hdf5"))
        seconds[name] = round(time.perf_counter() - t0, 2)
        short = name.split("_", 1)[0]
        totals[short] = {m: round(v["total"], 3) for m, v in rmse.items()}
        detail[short] = {m: {k: round(x, 3) for k, x in v.items()} for m, v in rmse.items()}
        lead[short] = round(rmse["zoh"]["total"] / rmse["centred4"]["total"], 3)
    return {"broad_rmse_deg": totals, "broad_rmse_deg_detail": detail, "centred4_lead_over_zoh": lead,
            "broad_trials": {n.split("_", 1)[0]: n for n in TRIALS}, "broad_scope": SCOPE,
            "broad_seconds_per_trial": seconds}


def _table(r: dict) -> str:
    methods = list(next(iter(r["broad_rmse_deg"].values())))
    lines = ["BROAD total RMSE over movement, degrees (" + r["broad_scope"] + ")",
             f"{'trial':36s}" + "".join(f"{m:>10s}" for m in methods) + f"{'zoh/centred4':>14s}"]
    for short, row in r["broad_rmse_deg"].items():
        lines.append(f"{r['broad_trials'][short]:36s}" + "".join(f"{row[m]:10.2f}" for m in methods)
                     + f"{r['centred4_lead_over_zoh'][short]:14.3f}")
    return "\n".join(lines)


if __name__ == "__main__":
    print(_table(run(quick="--quick" in sys.argv)))
