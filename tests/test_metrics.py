"""BROAD error metrics against a direct, independent computation with scipy Rotation, on the five real trials."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from conftest import BROAD
from imurig.drivers.broad import read_broad
from imurig.rig.check import metrics
from imurig.rig.estimate.estimators import estimate

TRIALS = sorted(BROAD.glob("*.hdf5"))


def scipy_error_angles(q_est: np.ndarray, q_ref: np.ndarray):
    """Total angle, heading (twist about earth z) and inclination (tilt of earth z) of R_est·R_ref⁻¹,
    from rotation matrices and rotation vectors (not from quaternion components)."""
    ok = np.isfinite(q_est).all(axis=1) & np.isfinite(q_ref).all(axis=1)
    out = np.full((3, len(q_est)), np.nan)
    r_err = Rotation.from_quat(q_est[ok], scalar_first=True) * Rotation.from_quat(q_ref[ok], scalar_first=True).inv()
    total = r_err.magnitude()
    z = np.array([0.0, 0.0, 1.0])
    z_rot = r_err.apply(z)
    inclination = np.arccos(np.clip(z_rot @ z, -1.0, 1.0))
    # Swing: the shortest rotation taking z to R_err·z; what is left (swing⁻¹·R_err) is the twist about z.
    axis = np.cross(z, z_rot)
    norm = np.linalg.norm(axis, axis=1, keepdims=True)
    swing = Rotation.from_rotvec(np.where(norm > 1e-15, axis / np.where(norm > 0, norm, 1), 0) * inclination[:, None])
    heading = (swing.inv() * r_err).magnitude()
    out[:, ok] = total, heading, inclination
    return out


def _gyro_estimate(tr):
    k0 = int(np.flatnonzero(np.isfinite(tr.opt_quat).all(axis=1))[0])
    q = np.full_like(tr.opt_quat, np.nan)
    q[k0:] = estimate("gyro", tr.block.rows(k0), q0=tr.opt_quat[k0])
    return q


@pytest.mark.parametrize("path", TRIALS, ids=lambda p: p.stem[:2])
def test_broad_metrics_match_scipy(path):
    tr = read_broad(path)
    q_est = _gyro_estimate(tr)
    e = metrics.error_angles(q_est, tr.opt_quat)
    ref = scipy_error_angles(q_est, tr.opt_quat)
    ok = np.isfinite(ref[0])
    assert ok.mean() > 0.9
    np.testing.assert_allclose(e.total_rad[ok], ref[0, ok], atol=1e-9)
    np.testing.assert_allclose(e.heading_rad[ok], ref[1, ok], atol=1e-9)
    np.testing.assert_allclose(e.inclination_rad[ok], ref[2, ok], atol=1e-9)
    assert np.isnan(e.total_rad[~ok]).all()
    rmse = metrics.broad_rmse_deg(q_est, tr.opt_quat, tr.movement)
    scored = tr.movement & ok
    for key, row in zip(("total", "heading", "inclination"), ref):
        direct = np.degrees(np.sqrt(np.mean(row[scored] ** 2)))
        assert rmse[key] == pytest.approx(direct, rel=1e-6)
    # An uncorrected gyro integration drifts: the error is far from zero but below a half turn.
    assert 0.5 < rmse["total"] < 90


def test_error_angles_of_pure_heading_and_pure_tilt():
    q_ref = Rotation.random(200, random_state=1).as_quat(scalar_first=True)
    for axis, key in (([0, 0, 1], "heading"), ([1, 0, 0], "inclination")):
        err = Rotation.from_rotvec(np.radians(7.0) * np.array(axis, float))
        q_est = (err * Rotation.from_quat(q_ref, scalar_first=True)).as_quat(scalar_first=True)
        e = metrics.error_angles(q_est, q_ref)
        np.testing.assert_allclose(np.degrees(e.total_rad), 7.0, atol=1e-9)
        np.testing.assert_allclose(np.degrees(getattr(e, f"{key}_rad")), 7.0, atol=1e-9)
        other = "inclination" if key == "heading" else "heading"
        np.testing.assert_allclose(np.degrees(getattr(e, f"{other}_rad")), 0.0, atol=1e-9)


def test_drift_rate_and_summary_of_a_linear_error():
    t = np.arange(0, 120, 0.01)
    q_ref = np.tile([1.0, 0, 0, 0], (len(t), 1))
    angle = np.radians(0.5 / 60.0) * t + np.radians(1.0)      # 1° plus 0.5°/min about z
    q_est = np.column_stack([np.cos(angle / 2), 0 * t, 0 * t, np.sin(angle / 2)])
    e = metrics.error_angles(q_est, q_ref)
    s = metrics.summarise(t, e, np.ones(len(t), bool))
    assert s.drift_deg_per_min == pytest.approx(0.5, rel=1e-6)
    assert s.max_total_deg == pytest.approx(2.0 - 0.5 / 60 * 0.01, rel=1e-6)
    assert s.rmse_inclination_deg == pytest.approx(0.0, abs=1e-6)
    assert s.samples_scored == len(t)


def test_movement_mask_dilates_the_moving_samples():
    t = np.arange(0, 20, 0.01)
    speed = np.where((t > 5) & (t < 8), 1.0, 0.0)
    speed[(t > 6) & (t < 6.5)] = 0.0                  # a short pause inside the movement
    mask = metrics.movement_mask(t, speed, threshold_rad_s=0.2, dilate_s=1.0)
    assert mask[(t > 4.05) & (t < 8.95)].all()
    assert not mask[(t < 3.95) | (t > 9.05)].any()


@pytest.mark.parametrize("up", ["x", "y"])
def test_a_lab_with_another_up_axis_is_turned_to_z_up(up):
    axis = {"x": [1.0, 0, 0], "y": [0, 1.0, 0]}[up]
    q = metrics.to_z_up(np.array([[1.0, 0, 0, 0]]), up)
    np.testing.assert_allclose(Rotation.from_quat(q, scalar_first=True).apply(axis), [[0, 0, 1]], atol=1e-15)
    # A turn about the lab's up axis is a pure heading error once turned.
    q_ref = Rotation.random(50, random_state=8)
    err = Rotation.from_rotvec(np.radians(5.0) * np.array(axis))
    q_est = (err * q_ref).as_quat(scalar_first=True)
    e = metrics.error_angles(metrics.to_z_up(q_est, up), metrics.to_z_up(q_ref.as_quat(scalar_first=True), up))
    np.testing.assert_allclose(np.degrees(e.heading_rad), 5.0, atol=1e-9)
    np.testing.assert_allclose(np.degrees(e.inclination_rad), 0.0, atol=1e-9)
