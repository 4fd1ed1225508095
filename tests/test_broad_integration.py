"""Gyro-only integration and the fusion filters on the five bundled BROAD trials, scored with BROAD's metrics.

Gyro-only starts at the first valid ``opt_quat`` with the bias of the first rest phase. The pinned figures are loose
(a regression such as a sign or frame flip moves them by tens of degrees; float noise does not move them at all).
Measured (total RMSE, degrees): gyro 3.48 / 3.71 / 2.26 / 2.76 / 5.09, vqf 1.38 / 1.76 / 1.80 / 1.55 / 3.75,
fusion 1.37 / 3.41 / 5.36 / 1.87 / 8.23 for trials 02 / 07 / 10 / 24 / 33.
"""
from __future__ import annotations

import functools

import numpy as np
import pytest

from conftest import BROAD
from imurig import quat
from imurig.drivers.broad import read_broad
from imurig.drivers.sample import SampleBlock
from imurig.rig.check.metrics import broad_rmse_deg
from imurig.rig.estimate import estimators as E
from imurig.rig.estimate.bias import estimate_bias

# trial: (gyro total RMSE, vqf, fusion), degrees, as measured (see the module docstring)
MEASURED = {
    "02_undisturbed_slow_rotation_B": (3.48, 1.38, 1.37),
    "07_undisturbed_fast_rotation_B": (3.71, 1.76, 3.41),
    "10_undisturbed_slow_translation_A": (2.26, 1.80, 5.36),
    "24_disturbed_tapping_A": (2.76, 1.55, 1.87),
    "33_disturbed_attached_magnet_2cm": (5.09, 3.75, 8.23),
}


@functools.lru_cache(maxsize=None)
def trial_from_first_reference(name):
    trial = read_broad(BROAD / f"{name}.hdf5")
    b = trial.block
    i0 = int(np.argmax(np.isfinite(trial.opt_quat).all(axis=1)))
    bias = estimate_bias(b.t_s, b.gyro_rad_s)
    sub = SampleBlock(t_s=b.t_s[i0:], gyro_rad_s=b.gyro_rad_s[i0:], accel_m_s2=b.accel_m_s2[i0:],
                      mag=b.mag[i0:], mag_unit="uT")
    return trial, i0, bias, sub


@pytest.mark.parametrize("name", sorted(MEASURED))
def test_gyro_only_on_broad(name):
    trial, i0, bias, sub = trial_from_first_reference(name)
    q = E.estimate("gyro", sub, q0=trial.opt_quat[i0], bias_rad_s=bias.bias_rad_s)
    rmse = broad_rmse_deg(q, trial.opt_quat[i0:], trial.movement[i0:])
    assert rmse["total"] == pytest.approx(MEASURED[name][0], abs=0.5), rmse
    # without the bias from rest, the same data drifts several times worse: the bias really is removed
    q_raw = E.estimate("gyro", sub, q0=trial.opt_quat[i0])
    assert broad_rmse_deg(q_raw, trial.opt_quat[i0:], trial.movement[i0:])["total"] > 2 * rmse["total"]
    # a flipped rate sign (the classic convention slip) is caught at once
    flipped = SampleBlock(t_s=sub.t_s, gyro_rad_s=-sub.gyro_rad_s)
    q_bad = E.estimate("gyro", flipped, q0=trial.opt_quat[i0], bias_rad_s=-bias.bias_rad_s)
    assert broad_rmse_deg(q_bad, trial.opt_quat[i0:], trial.movement[i0:])["total"] > 20


@pytest.mark.parametrize("estimator, column", [("vqf", 1), ("fusion", 2)])
@pytest.mark.parametrize("name", sorted(MEASURED))
def test_fusion_filters_return_q_enu_sensor(name, estimator, column):
    if estimator not in E.ESTIMATORS:
        pytest.skip(f"{estimator} not installed")
    trial, i0, bias, sub = trial_from_first_reference(name)
    q = E.estimate(estimator, sub, bias_rad_s=bias.bias_rad_s)
    rmse = broad_rmse_deg(q, trial.opt_quat[i0:], trial.movement[i0:])
    assert rmse["total"] == pytest.approx(MEASURED[name][column], abs=1.0), rmse
    assert rmse["total"] < 10   # a few degrees: in NWU or NED unconverted it would be ~90° in heading
    # the frame really is ENU: turned 90° about z (reading it as NWU) the heading error is huge
    turned = quat.multiply(quat.from_rotvec([0, 0, np.pi / 2]), q)
    assert broad_rmse_deg(turned, trial.opt_quat[i0:], trial.movement[i0:])["heading"] > 60
