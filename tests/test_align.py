"""Time offset, sensor-to-cluster rotation and reference alignment, on the real BROAD trials."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from conftest import BROAD
from imurig import quat
from imurig.drivers.broad import read_broad
from imurig.errors import InputError
from imurig.rig.check import align

TRIALS = sorted(BROAD.glob("*.hdf5"))


def _speeds(tr, sel=slice(None)):
    t = tr.t_s[sel]
    w_ref = align.lowpass(align.body_rate_from_orientation(t, tr.opt_quat[sel]), tr.rate_hz)
    w_imu = align.lowpass(tr.block.gyro_rad_s[sel], tr.rate_hz)
    return t, w_imu, w_ref


@pytest.mark.parametrize("path", TRIALS, ids=lambda p: p.stem[:2])
def test_time_offset_on_broad_and_a_known_shift(path):
    tr = read_broad(path)
    t, w_imu, w_ref = _speeds(tr)
    s_imu, s_ref = np.linalg.norm(w_imu, axis=1), np.linalg.norm(w_ref, axis=1)
    unshifted = align.estimate_time_offset(t, s_imu, t, s_ref)
    # docs/check.md: on these already-synchronised trials the gyro comes out ~4.2 ms late.
    assert -5.0e-3 < unshifted.offset_s < -3.5e-3
    assert unshifted.peak_correlation > 0.99
    shift = 0.61803
    shifted = align.estimate_time_offset(t - shift, s_imu, t, s_ref)
    residual = shifted.offset_s - unshifted.offset_s - shift
    assert abs(residual) < 0.1 / tr.rate_hz          # a tenth of a sample


def test_body_rate_from_orientation_matches_the_gyro():
    tr = read_broad(BROAD / "07_undisturbed_fast_rotation_B.hdf5")
    sel = slice(10000, 20000)
    t, w_imu, w_ref = _speeds(tr, sel)
    ok = np.isfinite(w_ref).all(axis=1)
    # Both are body-frame rates of the same sensor: per component they agree to a few % of the motion.
    rms = np.sqrt(np.mean((w_imu[ok] - w_ref[ok]) ** 2))
    assert rms < 0.1 * np.sqrt(np.mean(w_imu[ok] ** 2))


def test_body_rate_of_a_constant_rotation_is_exact():
    t = np.arange(0, 2, 0.01)
    omega = np.array([0.3, -1.1, 0.7])
    q = quat.multiply(Rotation.random(random_state=2).as_quat(scalar_first=True), quat.from_rotvec(t[:, None] * omega))
    np.testing.assert_allclose(align.body_rate_from_orientation(t, q), np.broadcast_to(omega, (len(t), 3)), atol=1e-12)


def test_clock_drift_is_recovered():
    tr = read_broad(BROAD / "07_undisturbed_fast_rotation_B.hdf5")
    t, w_imu, w_ref = _speeds(tr)
    s_imu, s_ref = np.linalg.norm(w_imu, axis=1), np.linalg.norm(w_ref, axis=1)
    drift_ppm, shift = 300.0, 0.25
    t_imu = (t - shift) / (1 + drift_ppm * 1e-6)      # the IMU clock runs 300 ppm slow
    base = align.estimate_time_offset(t, s_imu, t, s_ref).offset_s
    fit = align.estimate_time_offset_with_drift(t_imu, s_imu, t, s_ref)
    assert fit.drift_ppm == pytest.approx(drift_ppm, abs=20.0)
    mapped = fit.to_reference_clock(t_imu)
    assert np.max(np.abs(mapped - (t + base))) < 1.0 / tr.rate_hz


def test_clocks_minutes_apart_need_no_hint():
    """The coarse pass searches every lag at which the recordings overlap: an IMU clock 371 s (or 1e5 s) ahead of
    the reference is found as exactly as the unshifted one, where the fine search alone (±2 s) finds nothing."""
    tr = read_broad(BROAD / "07_undisturbed_fast_rotation_B.hdf5")
    t, w_imu, w_ref = _speeds(tr)
    s_imu, s_ref = np.linalg.norm(w_imu, axis=1), np.linalg.norm(w_ref, axis=1)
    own = align.estimate_time_offset(t, s_imu, t, s_ref).offset_s
    for shift in (371.2345, -100.0, 1e5):
        found = align.estimate_time_offset(t + shift, s_imu, t, s_ref)
        assert abs(found.offset_s - (own - shift)) < 0.1 / tr.rate_hz      # a tenth of a sample
        assert found.peak_correlation > 0.99 and not found.warnings
        assert found.lags_s.min() <= found.offset_s <= found.lags_s.max()   # candidate offsets, on the IMU's clock
    # Only a part of the IMU log: a 40 s piece from the middle, on a clock that starts at 0 (a capture's frame 0).
    piece = (t >= 90.0) & (t < 130.0)
    found = align.estimate_time_offset(t[piece] - 90.0, s_imu[piece], t, s_ref)
    assert abs(found.offset_s - (own + 90.0)) < 0.1 / tr.rate_hz
    with pytest.raises(InputError, match="do not overlap"):
        align.estimate_time_offset(t + 371.2345, s_imu, t, s_ref, coarse=False)


def test_recordings_too_short_to_overlap():
    t = np.arange(0, 3, 0.01)
    s = np.abs(np.sin(t))
    with pytest.raises(InputError, match="too short to overlap"):
        align.estimate_time_offset(t + 100.0, s, t, s)


def test_wahba_recovers_a_mount_from_real_rates():
    tr = read_broad(BROAD / "02_undisturbed_slow_rotation_B.hdf5")
    w = tr.block.gyro_rad_s
    q_cs = Rotation.from_rotvec(np.radians([10, 80, -30])).as_quat(scalar_first=True)
    w_cluster = quat.rotate(q_cs, w) + np.random.default_rng(0).normal(0, 0.02, w.shape)
    fit = align.sensor_to_cluster(w, w_cluster)
    assert np.degrees(quat.angle_between_rad(fit.q_cluster_sensor, q_cs)) < 0.1
    assert fit.warnings == []
    bias = np.array([0.02, -0.01, 0.015])
    fit_b = align.sensor_to_cluster(w + bias, w_cluster, with_bias=True)
    np.testing.assert_allclose(fit_b.bias_rad_s, bias, atol=2e-3)
    assert np.degrees(quat.angle_between_rad(fit_b.q_cluster_sensor, q_cs)) < 0.2


def test_wahba_warns_about_one_axis_and_refuses_no_motion():
    t = np.arange(0, 20, 0.01)
    w = np.column_stack([0 * t, 0 * t, 2.0 * np.sin(t)])       # turning about z only
    fit = align.sensor_to_cluster(w, w + np.random.default_rng(1).normal(0, 0.01, w.shape))
    assert any("one axis" in m for m in fit.warnings)
    with pytest.raises(InputError, match="no motion to align on"):
        align.sensor_to_cluster(0.01 * w, 0.01 * w)


def test_reference_alignment_full_and_heading():
    q_est = Rotation.random(500, random_state=5).as_quat(scalar_first=True)
    a_true = Rotation.from_rotvec(np.radians([5, -3, 120])).as_quat(scalar_first=True)
    q_ref = quat.multiply(a_true, q_est)
    fit = align.fit_reference_alignment(q_est, q_ref)
    assert np.degrees(quat.angle_between_rad(fit.q_ref_imuref, a_true)) < 1e-9 and fit.spread_deg < 1e-6
    heading = Rotation.from_rotvec([0, 0, np.radians(-150)]).as_quat(scalar_first=True)
    fit_h = align.fit_reference_alignment(q_est, quat.multiply(heading, q_est), heading_only=True)
    assert np.degrees(quat.angle_between_rad(fit_h.q_ref_imuref, heading)) < 1e-9
    noisy = quat.multiply(Rotation.random(500, random_state=6).as_quat(scalar_first=True), q_est)
    assert align.fit_reference_alignment(q_est, noisy).warnings


def test_interpolate_quat_is_slerp():
    q0 = Rotation.random(random_state=7)
    omega = np.array([0.0, 2.0, 1.0])
    t = np.arange(0, 1.0001, 0.1)
    q = (q0 * Rotation.from_rotvec(t[:, None] * omega)).as_quat(scalar_first=True)
    t_mid = np.array([-0.05, 0.05, 0.55, 1.05])
    out = align.interpolate_quat(t, q, t_mid)
    expect = (q0 * Rotation.from_rotvec(t_mid[1:3, None] * omega)).as_quat(scalar_first=True)
    assert np.isnan(out[[0, 3]]).all()
    assert np.degrees(quat.angle_between_rad(out[1:3], expect)).max() < 1e-9
