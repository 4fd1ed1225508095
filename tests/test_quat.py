"""Quaternion helpers against scipy's Rotation (scalar first), with the product order made explicit."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.transform import Rotation

from imurig import quat


@pytest.fixture
def rots():
    return Rotation.random(200, random_state=7)


def test_multiply_is_scipy_composition_in_the_same_order(rots):
    a, b = rots[:100], rots[100:]
    # scipy: (a * b).apply(v) == a.apply(b.apply(v)); Hamilton a ⊗ b is the same rotation
    ours = quat.multiply(quat.from_scipy(a), quat.from_scipy(b))
    theirs = (a * b).as_quat(scalar_first=True)
    np.testing.assert_allclose(quat.canonical(ours), quat.canonical(theirs), atol=1e-14)
    swapped = quat.canonical(quat.multiply(quat.from_scipy(b), quat.from_scipy(a)))
    assert np.abs(swapped - quat.canonical(theirs)).max() > 0.1   # order matters, and is not silently flipped


def test_rotate_and_matrix_match_scipy(rots):
    v = np.random.default_rng(1).normal(size=(200, 3))
    q = quat.from_scipy(rots)
    np.testing.assert_allclose(quat.rotate(q, v), rots.apply(v), atol=1e-13)
    np.testing.assert_allclose(quat.as_matrix(q), rots.as_matrix(), atol=1e-14)
    np.testing.assert_allclose(quat.from_matrix(rots.as_matrix()), quat.canonical(q), atol=1e-13)
    # q_ab maps b-vectors into a: rotate(q_ab, v_b) == q ⊗ (0, v) ⊗ q*
    pure = np.concatenate([np.zeros((200, 1)), v], axis=1)
    sandwich = quat.multiply(quat.multiply(q, pure), quat.conjugate(q))
    np.testing.assert_allclose(sandwich[:, 1:], quat.rotate(q, v), atol=1e-13)


def test_exp_log_against_scipy_including_tiny_and_large_angles():
    rng = np.random.default_rng(2)
    axes = rng.normal(size=(6, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.array([0.0, 1e-12, 1e-6, 5e-5, 0.3, 3.1])
    phi = axes * angles[:, None]
    q = quat.from_rotvec(phi)
    np.testing.assert_allclose(q, Rotation.from_rotvec(phi).as_quat(scalar_first=True), atol=1e-16, rtol=1e-15)
    np.testing.assert_allclose(quat.as_rotvec(q), phi, atol=1e-16, rtol=1e-13)
    np.testing.assert_allclose(quat.as_rotvec(-q), phi, atol=1e-16, rtol=1e-13)   # -q is the same rotation
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-16)


def test_slerp_matches_scipy_slerp():
    from scipy.spatial.transform import Slerp

    key = Rotation.from_quat([[1, 0, 0, 0], [0.2, 0.5, -0.3, 0.78]], scalar_first=True)
    u = np.linspace(0, 1, 11)
    theirs = Slerp([0, 1], key)(u).as_quat(scalar_first=True)
    ours = quat.slerp(quat.from_scipy(key[0]), quat.from_scipy(key[1]), u)
    np.testing.assert_allclose(quat.canonical(ours), quat.canonical(theirs), atol=1e-12)


def test_angle_between_is_robust_near_zero():
    p = quat.from_rotvec([0.1, 0.2, 0.3])
    q = quat.multiply(p, quat.from_rotvec([1e-9, 0, 0]))
    assert quat.angle_between_rad(p, q) == pytest.approx(1e-9, rel=1e-6)
    assert quat.angle_between_rad(p, -p) == pytest.approx(0.0, abs=1e-15)

rotvecs = arrays(np.float64, 3, elements=st.floats(-1.8, 1.8, allow_nan=False))


@settings(max_examples=200, deadline=None)
@given(rotvecs, rotvecs, rotvecs)
def test_exp_log_roundtrip_and_product_laws(a, b, c):
    qa, qb, qc = quat.from_rotvec(a), quat.from_rotvec(b), quat.from_rotvec(c)
    np.testing.assert_allclose(quat.as_rotvec(qa), a, atol=1e-12)
    left = quat.multiply(quat.multiply(qa, qb), qc)
    right = quat.multiply(qa, quat.multiply(qb, qc))
    np.testing.assert_allclose(left, right, atol=1e-14)
    np.testing.assert_allclose(quat.multiply(qa, quat.conjugate(qa)), quat.IDENTITY, atol=1e-15)
    v = c * 3.0
    np.testing.assert_allclose(np.linalg.norm(quat.rotate(qa, v)), np.linalg.norm(v), atol=1e-13)
    # rotating by p ⊗ q is rotating by q first, then by p
    np.testing.assert_allclose(quat.rotate(quat.multiply(qa, qb), v), quat.rotate(qa, quat.rotate(qb, v)),
                               atol=1e-13)
