"""Rig files: forward kinematics against scipy-built expectations, mount syntax, and errors naming key and line."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from conftest import DATA
from imurig import quat
from imurig.errors import InputError
from imurig.rig.model import default_rig, load_rig, parse_mount
from imurig.rig.paths import path_length_m, pointer_path

RIGS = DATA / "rigs"


def random_q(n, seed):
    return Rotation.random(n, random_state=seed).as_quat(scalar_first=True)


def test_default_rig_is_a_unit_pointer_along_body_x():
    q = random_q(50, 1)
    paths = default_rig().traced_paths(q)
    assert list(paths) == ["tip"]
    np.testing.assert_allclose(paths["tip"], Rotation.from_quat(q, scalar_first=True).apply([1.0, 0, 0]), atol=1e-14)
    np.testing.assert_allclose(paths["tip"], pointer_path(q), atol=1e-15)
    np.testing.assert_allclose(np.linalg.norm(paths["tip"], axis=1), 1.0, atol=1e-14)
    written = load_rig(RIGS / "pointer.toml").traced_paths(q)
    np.testing.assert_allclose(written["tip"], paths["tip"], atol=1e-15)


def test_arm_forward_kinematics_matches_a_hand_computation():
    rig = load_rig(RIGS / "arm.toml")
    n = 40
    q_upper, q_fore = random_q(n, 2), random_q(n, 3)      # true body orientations q_ref_body
    mount = Rotation.from_euler("z", 90, degrees=True)    # "x->y, y->-x" is +90° about z
    # what the IMUs report: q_ref_sensor = q_ref_body ⊗ q_body_sensor
    q_imu0 = (Rotation.from_quat(q_upper, scalar_first=True) * mount).as_quat(scalar_first=True)
    poses = rig.world_poses({"imu0": q_imu0, "imu1": q_fore})
    r_up = Rotation.from_quat(q_upper, scalar_first=True)
    r_fo = Rotation.from_quat(q_fore, scalar_first=True)
    shoulder = np.array([0, 0, 1.5])
    elbow = shoulder + r_up.apply([0.3, 0, 0])
    wrist = elbow + r_fo.apply([0.25, 0, 0])
    np.testing.assert_allclose(poses["upper_arm"][:, :3, :3], r_up.as_matrix(), atol=1e-13)
    np.testing.assert_allclose(poses["forearm"][:, :3, :3], r_fo.as_matrix(), atol=1e-13)
    np.testing.assert_allclose(poses["forearm"][:, :3, 3], elbow, atol=1e-13)
    np.testing.assert_allclose(poses["hand"][:, :3, :3], r_fo.as_matrix(), atol=1e-13)   # rigid to the forearm
    paths = rig.traced_paths({"imu0": q_imu0, "imu1": q_fore})
    assert set(paths) == {"elbow", "wrist", "thumb", "fingertip"}
    np.testing.assert_allclose(paths["elbow"], elbow, atol=1e-13)
    np.testing.assert_allclose(paths["wrist"], wrist, atol=1e-13)
    np.testing.assert_allclose(paths["thumb"], elbow + r_fo.apply([0.25, 0.03, 0]), atol=1e-13)
    np.testing.assert_allclose(paths["fingertip"], wrist + r_fo.apply([0.18, 0, 0]), atol=1e-13)
    assert np.all(poses["hand"][:, 3] == [0, 0, 0, 1])


def test_a_still_forearm_under_a_turning_upper_arm_keeps_its_world_orientation():
    """q_parent_child comes from both IMUs: turning only the upper arm moves the elbow, not the forearm's frame."""
    rig = load_rig(RIGS / "arm.toml")
    angles = np.linspace(0, np.pi, 30)
    q_upper = quat.from_rotvec(np.column_stack([0 * angles, 0 * angles, angles]))
    q_imu0 = quat.multiply(q_upper, rig.body("upper_arm").q_body_sensor)
    q_fore = np.tile(quat.IDENTITY, (30, 1))
    poses = rig.world_poses({"imu0": q_imu0, "imu1": q_fore})
    np.testing.assert_allclose(poses["forearm"][:, :3, :3], np.tile(np.eye(3), (30, 1, 1)), atol=1e-14)
    elbow = poses["forearm"][:, :3, 3]
    np.testing.assert_allclose(elbow[-1], [-0.3, 0, 1.5], atol=1e-14)
    assert path_length_m(elbow) == pytest.approx(0.3 * np.pi, rel=1e-3)


@pytest.mark.parametrize("text, matrix", [
    ("x->x, y->y, z->z", np.eye(3)),
    ("x->y, y->-x", [[0, -1, 0], [1, 0, 0], [0, 0, 1]]),
    ("x->-y, z->x", [[0, 0, 1], [-1, 0, 0], [0, -1, 0]]),
    ("y->z,z->y, x -> -x", [[-1, 0, 0], [0, 0, 1], [0, 1, 0]]),
])
def test_mount_remaps(text, matrix):
    q = parse_mount(text)
    np.testing.assert_allclose(quat.as_matrix(q), matrix, atol=1e-15)
    # the sensor's S axis points along the body's B axis: R_body_sensor · e_S
    first = text.split(",")[0].replace(" ", "")
    s, b = first.split("->")
    e_s = np.eye(3)["xyz".index(s)]
    e_b = np.eye(3)["xyz".index(b[-1])] * (-1 if b.startswith("-") else 1)
    np.testing.assert_allclose(quat.rotate(q, e_s), e_b, atol=1e-15)


@pytest.mark.parametrize("text, message", [
    ("x->y, y->x, z->z", "left-handed"),
    ("x->y, y->y", "same body axis"),
    ("x->y", "at least two"),
    ("x->w, y->x", "is not S->B"),
    ("x->y, x->z", "mapped twice"),
])
def test_bad_mounts(text, message):
    with pytest.raises(ValueError, match=message):
        parse_mount(text)


def write(tmp_path, text):
    p = tmp_path / "rig.toml"
    p.write_text(text)
    return p


@pytest.mark.parametrize("text, line, message", [
    ('[[body]]\nname = "a"\nsensor = "s"\nlever_arm_m = [0, "x", 0]\n', 4, "'lever_arm_m' must be 3 numbers in m"),
    ('[[body]]\nname = "a"\nsensor = "s"\nlever = [0, 0, 0]\n', 4, "unknown key 'lever'"),
    ('[[body]]\nname = "a"\nsensor = "s"\n\n[[body]]\nname = "b"\nparent = "c"\n', 7, "parent 'c' is not a body"),
    ('[[body]]\nname = "a"\nsensor = "s"\nmount = "x->y, y->x, z->z"\n', 4, "left-handed"),
    ('[[body]]\nname = "a"\nsensor = "s"\n[[body]]\nname = "a"\nsensor = "t"\n', 5, "name used twice"),
    ('[[body]]\nname = "a"\n', 2, "needs key 'sensor'"),
    ('[[body]]\nsensor = "s"\n', 1, "key 'name' is required"),
    ('[[body]]\nname = "a"\nsensor = "s"\nq_body_sensor = [1, 1, 0, 0]\n', 4, "unit quaternion"),
    ('[[body]]\nname = "a"\nsensor = "s"\npoints = { p = [1, 0] }\n', 4, "point 'p' must be 3 numbers"),
    ('[[body]]\nname = "a"\nsensor = "s"\npoints = { p = [1, 0, 0] }\n[[body]]\nname = "b"\nparent = "a"\n'
     'points = { p = [0, 0, 0] }\n', 8, "point name 'p' is already used"),
    ('[[body]]\nname = "a"\nparent = "b"\n[[body]]\nname = "b"\nparent = "a"\n', 3, "cycle"),
    ('colour = "red"\n[[body]]\nname = "a"\nsensor = "s"\n', 1, "unknown key 'colour'"),
    ('name = "empty"\n', 1, "at least one [[body]]"),
])
def test_rig_errors_name_the_line_and_key(tmp_path, text, line, message):
    p = write(tmp_path, text)
    with pytest.raises(InputError) as info:
        load_rig(p)
    assert str(info.value).startswith(f"{p}:{line}: "), str(info.value)
    assert message in str(info.value)


def test_toml_syntax_error_and_missing_file(tmp_path):
    with pytest.raises(InputError, match=r"not valid TOML.*line 2"):
        load_rig(write(tmp_path, '[[body]]\nname = "a\n'))
    with pytest.raises(InputError, match="no such rig file"):
        load_rig(tmp_path / "nope.toml")


def test_world_poses_needs_every_sensor_with_equal_lengths():
    rig = load_rig(RIGS / "arm.toml")
    with pytest.raises(InputError, match="no orientations for sensor.*imu1"):
        rig.world_poses({"imu0": random_q(3, 0)})
    with pytest.raises(InputError, match="differ in length"):
        rig.world_poses({"imu0": random_q(3, 0), "imu1": random_q(4, 0)})
    with pytest.raises(InputError, match="2 sensors"):
        rig.world_poses(random_q(3, 0))
