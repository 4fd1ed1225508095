"""Ribbon, tube and parallel-transport geometry (numpy only, no rendering)."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imurig import quat
from imurig.viz.ribbon import (
    frame_ribbon_vertices,
    minimal_rotations,
    parallel_transport_frames,
    path_tangents,
    pointer_tip_path,
    profile_vertices,
    ribbon_normals,
    sweep_faces,
    tube_normals,
    tube_profile,
)


def coning(n: int = 2000, alpha_deg: float = 30.0, omega: float = 2.0, t_end: float = 10.0):
    """q(t) = Rz(Ωt) ⊗ Rx(α) ⊗ Rz(−Ωt): the body's x axis sweeps a cone."""
    t = np.linspace(0.0, t_end, n)
    a = np.radians(alpha_deg)
    rz = np.stack([np.cos(omega * t / 2), 0 * t, 0 * t, np.sin(omega * t / 2)], axis=1)
    rx = np.array([np.cos(a / 2), np.sin(a / 2), 0.0, 0.0])
    return t, quat.multiply(quat.multiply(rz, rx), quat.conjugate(rz))


def test_frame_ribbon_width_is_constant_and_across_is_body_y():
    _, q = coning()
    c = pointer_tip_path(q)
    v = frame_ribbon_vertices(c, q, 0.08)
    across = v[1::2] - v[0::2]
    np.testing.assert_allclose(np.linalg.norm(across, axis=1), 0.08, rtol=1e-12)
    body_y = Rotation.from_quat(q, scalar_first=True).apply([0.0, 1.0, 0.0])
    np.testing.assert_allclose(across / 0.08, body_y, atol=1e-12)
    np.testing.assert_allclose(0.5 * (v[0::2] + v[1::2]), c, atol=1e-12)


def test_frame_ribbon_twist_equals_the_body_roll():
    """A body flying round a circle nose first (body x along the path) while rolling about its x axis: the
    ribbon's across vector (body y) turns against the rotation-minimising frame of the path by exactly the roll."""
    n = 3000
    t = np.linspace(0.0, 6.0, n)
    yaw = 0.9 * t
    roll = 0.6 * np.sin(1.3 * t) + 0.4 * t
    q = Rotation.from_euler("ZX", np.stack([yaw, roll], axis=1)).as_quat(scalar_first=True)
    centres = np.stack([np.sin(yaw), -np.cos(yaw), np.zeros(n)], axis=1)   # tangent (cos yaw, sin yaw, 0) = body x
    v = frame_ribbon_vertices(centres, q, 0.1)
    across = (v[1::2] - v[0::2]) / 0.1
    tangents, normals, binormals = parallel_transport_frames(centres, normal0=across[0])
    twist = np.arctan2(np.sum(across * binormals, axis=1), np.sum(across * normals, axis=1))
    np.testing.assert_allclose(np.unwrap(twist), roll - roll[0], atol=1e-5)


def test_tube_ring_is_a_circle_round_the_centre_with_frame_normals():
    _, q = coning(500)
    c = pointer_tip_path(q)
    frames = quat.as_matrix(q)
    prof = tube_profile(0.03, sides=8)
    v = profile_vertices(c, frames, prof).reshape(len(c), 8, 3)
    np.testing.assert_allclose(np.linalg.norm(v - c[:, None], axis=2), 0.03, rtol=1e-12)
    nrm = tube_normals(frames, prof).reshape(len(c), 8, 3)
    np.testing.assert_allclose(nrm * 0.03, v - c[:, None], atol=1e-12)
    body_x = frames[:, :, 0]
    np.testing.assert_allclose(np.einsum("nmi,ni->nm", nrm, body_x), 0.0, atol=1e-12)   # ring ⟂ body x


def test_sweep_faces_close_the_tube_and_join_consecutive_rings():
    f = sweep_faces(3, 4, closed=True).reshape(-1, 5)
    assert len(f) == 2 * 4 and np.all(f[:, 0] == 4)
    assert [0, 1, 5, 4] in f[:, 1:].tolist() and [3, 0, 4, 7] in f[:, 1:].tolist()
    r = sweep_faces(4, 2, closed=False).reshape(-1, 5)
    assert r[:, 1:].tolist() == [[0, 1, 3, 2], [2, 3, 5, 4], [4, 5, 7, 6]]


def double_reflection(points: np.ndarray, tangents: np.ndarray, r0: np.ndarray) -> np.ndarray:
    """Wang, Jüttler, Zheng, Liu 2008, written out as a plain loop: an independent rotation-minimising frame."""
    r = [r0]
    for i in range(len(points) - 1):
        v1 = points[i + 1] - points[i]
        c1 = v1 @ v1
        r_l = r[-1] - (2 / c1) * (v1 @ r[-1]) * v1
        t_l = tangents[i] - (2 / c1) * (v1 @ tangents[i]) * v1
        v2 = tangents[i + 1] - t_l
        c2 = v2 @ v2
        r.append(r_l - (2 / c2) * (v2 @ r_l) * v2 if c2 > 1e-300 else r_l)
    return np.array(r)


def helix(n: int = 800):
    s = np.linspace(0, 4 * np.pi, n)
    return np.stack([np.cos(s), np.sin(s), 0.3 * s], axis=1)


def test_parallel_transport_matches_double_reflection_and_is_orthonormal():
    p = helix()
    t, n, b = parallel_transport_frames(p, normal0=np.array([0.0, 0.0, 1.0]))
    np.testing.assert_allclose(np.sum(n * t, axis=1), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.cross(t, n), b, atol=1e-12)
    r = double_reflection(p, t, n[0])
    np.testing.assert_allclose(n, r, atol=2e-4)


def test_parallel_transport_does_not_flip_at_an_inflection_or_on_a_straight_run():
    """A planar S curve with a straight middle: Frenet's normal flips at the inflection and is undefined on the
    straight part; the transported normal stays the plane's normal throughout."""
    x = np.linspace(-3, 3, 1201)
    y = np.where(np.abs(x) < 1, 0.0, np.sign(x) * (np.abs(x) - 1) ** 3)   # straight for |x| < 1, inflection at 0
    p = np.stack([x, y, np.zeros_like(x)], axis=1)
    t, n, b = parallel_transport_frames(p, normal0=np.array([0.0, 0.0, 1.0]))
    assert np.all(np.isfinite(n))
    np.testing.assert_allclose(n, np.tile([0.0, 0.0, 1.0], (len(x), 1)), atol=1e-12)
    # … whereas Frenet's principal normal (from the second difference) flips sign across the S.
    acc = np.gradient(np.gradient(p, axis=0), axis=0)
    frenet_side = np.sign(acc[:, 1])
    assert frenet_side[100] == -frenet_side[-100]


def test_parallel_transport_survives_repeated_points_and_a_cusp():
    p = helix(200)
    p = np.insert(p, [50, 50, 50], p[50], axis=0)           # the marker stands still for three frames
    p = np.vstack([p, p[-1] - (p[-5:] - p[-1])[::-1][1:]])   # and comes back the way it went
    t, n, _ = parallel_transport_frames(p)
    assert np.all(np.isfinite(n)) and np.all(np.isfinite(t))
    np.testing.assert_allclose(np.sum(n * t, axis=1), 0.0, atol=1e-9)


@pytest.mark.parametrize("n", [60, 400, 3000])
def test_closed_loop_frame_closes_after_correction(n):
    """A trefoil knot: transported once round, the frame comes back turned (holonomy); after the correction
    every step turns about its tangent at the same rate per unit length, the closing step included, so the
    frame carried across the closing step lands on the first frame."""
    s = np.linspace(0, 2 * np.pi, n, endpoint=False)
    p = np.stack([np.sin(s) + 2 * np.sin(2 * s), np.cos(s) - 2 * np.cos(2 * s), -np.sin(3 * s)], axis=1)

    def step_twists(t, nrm):
        tt, nn = np.vstack([t, t[:1]]), np.vstack([nrm, nrm[:1]])
        moved = quat.rotate(minimal_rotations(tt[:-1], tt[1:]), nn[:-1])
        return np.arctan2(np.sum(np.cross(moved, nn[1:]) * tt[1:], axis=1), np.sum(moved * nn[1:], axis=1))

    seg = np.linalg.norm(np.diff(np.vstack([p, p[:1]]), axis=0), axis=1)
    t_c, n_c, _ = parallel_transport_frames(p, closed=True)
    # Without the correction all the holonomy sits in the closing step, and it is not small.
    _, n_raw, _ = parallel_transport_frames(p, normal0=n_c[0], closed=True, correct_holonomy=False)
    raw = step_twists(t_c, n_raw)
    np.testing.assert_allclose(raw[:-1], 0.0, atol=1e-9)
    assert abs(raw[-1]) > 0.1
    tw = step_twists(t_c, n_c)
    rate = tw / seg
    np.testing.assert_allclose(rate, rate.mean(), atol=1e-9)
    np.testing.assert_allclose(np.angle(np.exp(1j * tw.sum())), raw[-1], atol=1e-9)
    # Carried across the closing step with that rate, the last frame is the first to 1e-9.
    last = quat.rotate(minimal_rotations(t_c[-1:], t_c[:1])[0], n_c[-1])
    c, sn = np.cos(rate.mean() * seg[-1]), np.sin(rate.mean() * seg[-1])
    closed = last * c + np.cross(t_c[0], last) * sn
    np.testing.assert_allclose(closed, n_c[0], atol=1e-9)


def test_ribbon_normals_are_perpendicular_to_the_ribbon():
    _, q = coning(800)
    c = pointer_tip_path(q)
    v = frame_ribbon_vertices(c, q, 0.08)
    nrm = ribbon_normals(v)
    across = v[1::2] - v[0::2]
    np.testing.assert_allclose(np.sum(nrm[0::2] * across, axis=1), 0.0, atol=1e-12)
    tangent = path_tangents(c)
    np.testing.assert_allclose(np.sum(nrm[0::2] * tangent, axis=1), 0.0, atol=1e-9)


def test_path_ribbon_mesh_on_a_closed_marker_loop():
    from imurig.viz.scene import path_ribbon_mesh

    s = np.linspace(0, 2 * np.pi, 300, endpoint=False)
    p = np.stack([np.sin(s) + 2 * np.sin(2 * s), np.cos(s) - 2 * np.cos(2 * s), -np.sin(3 * s)], axis=1)
    mesh = path_ribbon_mesh(p, 0.2, values=s, closed=True)
    v = np.asarray(mesh.points, dtype=float)
    np.testing.assert_allclose(np.linalg.norm(v[1::2] - v[0::2], axis=1), 0.2, rtol=1e-5)   # float32 vertices
    np.testing.assert_allclose(0.5 * (v[0::2] + v[1::2]), p, atol=1e-6)
    assert mesh.n_cells == 300                                  # the loop is closed by a last quad
    across = v[1::2] - v[0::2]
    t = path_tangents(p, closed=True)
    np.testing.assert_allclose(np.sum(across * t, axis=1), 0.0, atol=1e-6)
    # Neighbouring cross-sections never flip (the closing quad included).
    a = across / np.linalg.norm(across, axis=1, keepdims=True)
    assert np.min(np.sum(a * np.roll(a, -1, axis=0), axis=1)) > 0.9
