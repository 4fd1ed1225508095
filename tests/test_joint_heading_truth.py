"""Joint heading on a known truth (the chain of ``cli/bench/joint_chain.py``: BROAD trial 07's real motion as the
parent, a hinge or ball child, real BROAD noise and bias) and on the bundled full-body recording.

The error measure is the bench's (``cli/bench/joint_heading.py``): the relative orientation's error, expressed in the
world by the true parent orientation, its twist about the vertical; VQF 6D per sensor, tared to the truth over the
first second.
"""
from __future__ import annotations

import numpy as np
import pytest

from imurig import quat
from imurig.cli.bench import joint_heading as jh
from imurig.cli.bench.joint_chain import GRAVITY_M_S2, make_chain, time_warp
from imurig.rig.estimate.integrate import integrate

pytest.importorskip("vqf")


def _errors(chain, frame: int = jh.FRAME_SAMPLES) -> dict[str, float]:
    """Relative heading error RMS (°) after the first 5 s: 6D alone, offline and causal joint heading."""
    q6 = jh.vqf_body(chain)
    motion = jh.body_motion(chain)
    settle = chain.t_s >= jh.SETTLE_S
    child = {"6d": q6["child"], "offline": jh.imurig_offline(chain, q6, motion),
             "causal": jh.imurig_causal(chain, q6, motion, frame)}
    return {k: jh._rms(jh.relative_errors_deg(chain, q6["parent"], q)[0], settle) for k, q in child.items()}


# -- the chain is physically consistent ----------------------------------------------------------------------------
@pytest.mark.parametrize("kind", ["hinge", "ball"])
def test_chain_gyro_integrates_to_its_true_orientation(kind):
    """140 s (one forward pass and a turn of the loop): each sensor's exact gyro, integrated from its first true
    orientation, stays on its true orientation (max error 0.1°; the integrator's own error at 100 Hz and up to
    22 rad/s is 0.04°). A rate in the wrong frame, a missing ``τ̇`` factor or a joint rate left out is off by
    degrees within a second."""
    chain = make_chain(kind, 140.0, 100.0, noise=False)
    assert chain.t_s[-1] > 130.0
    for name, block in chain.blocks.items():
        q, _ = integrate(chain.t_s, block.gyro_rad_s, q0=chain.q_ref_sensor[name][0])
        err = np.degrees(quat.angle_between_rad(q, chain.q_ref_sensor[name]))
        assert err.max() < 0.1, (kind, name, err.max())


@pytest.mark.parametrize("kind", ["hinge", "ball"])
def test_chain_accelerometer_is_the_specific_force_of_its_true_positions(kind):
    """At 1 kHz the exact accelerometer equals ``R_sensorᵀ (p̈ + g)`` with ``p̈`` the central second difference of
    the sensor's true world position: RMS within 0.02 m/s² of a dynamic part of tens of m/s² (the difference's own
    truncation error); any lever-arm term left out would be metres per second squared."""
    chain = make_chain(kind, 10.0, 1000.0, noise=False)
    h = 1.0 / chain.rate_hz
    for name, block in chain.blocks.items():
        p = chain.p_sensor_m[name]
        acc = (p[2:] - 2.0 * p[1:-1] + p[:-2]) / h ** 2
        f = quat.rotate(quat.conjugate(chain.q_ref_sensor[name][1:-1]), acc + np.array([0.0, 0.0, GRAVITY_M_S2]))
        diff = np.linalg.norm(f - block.accel_m_s2[1:-1], axis=1)
        dynamic = np.linalg.norm(block.accel_m_s2 - quat.rotate(quat.conjugate(chain.q_ref_sensor[name]),
                                                                np.array([0.0, 0.0, GRAVITY_M_S2])), axis=1)
        assert np.sqrt(np.mean(diff ** 2)) < 0.02, (kind, name, np.sqrt(np.mean(diff ** 2)))
        assert np.sqrt(np.mean(dynamic ** 2)) > 3.0, (kind, name)


def test_chain_joint_holds_and_noise_is_the_rests():
    """The child's joint holds (the hinge axis is one line in the world, its flexion the known one, up to ~70°);
    the noisy chain differs from the exact one by the BROAD rests' bias and σ; the same seed gives the same data."""
    from imurig.rig.joints import hinge_deg

    clean = make_chain("hinge", 20.0, 200.0, noise=False)
    noisy = make_chain("hinge", 20.0, 200.0, seed=5)
    again = make_chain("hinge", 20.0, 200.0, seed=5)
    u = quat.rotate(clean.q_ref_body["parent"], clean.axis)
    v = quat.rotate(clean.q_ref_body["child"], clean.axis)
    assert np.abs(u - v).max() < 1e-9
    assert np.abs(hinge_deg(clean.q_parent_child, clean.axis) - np.degrees(clean.angles_rad)).max() < 1e-6
    assert np.degrees(make_chain("hinge", 600.0, 20.0, noise=False).angles_rad).max() > 65.0
    for name in ("parent", "child"):
        d = noisy.blocks[name].gyro_rad_s - clean.blocks[name].gyro_rad_s
        n = noisy.noise[name]
        assert np.allclose(np.degrees(d.mean(axis=0)), n["gyro_bias_dps"], atol=0.01)
        assert np.allclose(np.degrees(d.std(axis=0)), n["gyro_sigma_dps"], rtol=0.05)
        assert np.array_equal(noisy.blocks[name].accel_m_s2, again.blocks[name].accel_m_s2)
    assert noisy.noise["parent"]["gyro_bias_dps"] != noisy.noise["child"]["gyro_bias_dps"]
    assert abs(time_warp(np.array([0.0]), 22.0, 148.0)[0][0] - 22.0) < 1e-9


# -- joint heading against 6D alone -------------------------------------------------------------------------------
def test_hinge_chain_120_s_joint_heading_holds_the_relative_heading():
    """120 s at 200 Hz: offline joint heading below 2° RMS and at least 5× below 6D alone; the causal one (pose
    frames of 10 samples) below 2° (over 2 minutes 6D alone drifts only ~3.5°: the 5× of the causal filter is
    checked over 10 minutes below)."""
    e = _errors(make_chain("hinge", 120.0, 200.0))
    assert e["offline"] < 2.0 and e["causal"] < 2.0, e
    assert e["6d"] > 5.0 * e["offline"], e
    assert e["6d"] > 1.5 * e["causal"], e


def test_hinge_chain_10_min_causal_and_offline_5x_below_6d():
    """The issue's figure: 10 min (at 100 Hz, to keep the test short), offline and causal both below 2° RMS and at
    least 5× below 6D alone."""
    e = _errors(make_chain("hinge", 600.0, 100.0))
    assert e["offline"] < 2.0 and e["causal"] < 2.0, e
    assert e["6d"] > 5.0 * e["offline"] and e["6d"] > 5.0 * e["causal"], e


def test_ball_chain_joint_heading_beats_6d_clearly():
    """Ball joint (lever arms known), 10 min at 100 Hz: offline at least 5× below 6D alone and under 1°, causal at
    least 3× below."""
    e = _errors(make_chain("ball", 600.0, 100.0))
    assert e["offline"] < 1.0 and e["6d"] > 5.0 * e["offline"], e
    assert e["6d"] > 3.0 * e["causal"], e


# -- the full-body recording ----------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def full_body():
    return jh.full_body_offsets(prefer_mat=False, with_qmt=False)


def test_full_body_knee_offsets_agree_with_the_hand_tuned(full_body):
    """The knees' relative heading offsets (child − parent) found by the joint heading from the bundled 75 s agree
    with qmt's hand-tuned ones within 15°: each hand-tuned offset is rounded to 5° (±5° on a difference of two), and
    the 6D estimates (no bias estimation) drift over the recording, so the automatic offset itself spans up to 10°
    (its 5–95 % range); measured 13.2° (left) and 4.1° (right)."""
    hinges = full_body["hinges"]
    assert set(hinges) == {"forearm_left", "forearm_right", "lower_leg_left", "lower_leg_right"}
    for knee in ("lower_leg_left", "lower_leg_right"):
        assert abs(hinges[knee]["difference_deg"]) < 15.0, hinges[knee]


def test_full_body_automatic_offsets_hold_every_hinge_better_than_the_hand_tuned(full_body):
    """At all four hinges the automatic offset makes the two segments' hinge axes (z) closer in the world than the
    hand-tuned one (RMS angle between them over the recording). The elbows' automatic offsets differ from the
    hand-tuned by 27–30°, and even they leave ~30° between the axes: with these mounts the elbow is not a hinge about
    z (forearm rotation), so there the hand-tuned offsets are not a reference either."""
    for name, row in full_body["hinges"].items():
        m = row["axis_misalignment_rms_deg"]
        assert m["automatic"] < m["hand_tuned"], (name, m)
    for knee in ("lower_leg_left", "lower_leg_right"):
        assert full_body["hinges"][knee]["axis_misalignment_rms_deg"]["automatic"] < 13.0


def test_full_body_standing_pose_offsets_agree_with_the_hand_tuned(full_body):
    """Each segment's offset to the rig file's standing pose heading relative to the hip (first 4 s) agrees with the
    hand-tuned one within 15° (the rounding and drift of the knee test; measured: at most 12.3°), the arms included:
    the rig file has them hanging with the palms to the thighs (before, facing forward, they were 78–94° off)."""
    assert len(full_body["segments"]) == 16
    for name, seg in full_body["segments"].items():
        assert abs(seg["difference_deg"]) < 15.0, (name, seg)
