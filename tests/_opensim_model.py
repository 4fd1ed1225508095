"""An OpenSim model of a rig file, and OpenSense's IMU workflow (``IMUPlacer``, ``IMUInverseKinematicsTool``) on it.

The model (``rig_model``): one body per rig body, named as in the rig file (OpenSense finds a ``BODY_imu``
column's body by that name); the root joined to ground by a ``BallJoint`` at its ``lever_arm_m`` (world; IMUs give
no translation), a child with ``hinge = true`` by a ``PinJoint`` about ``hinge_axis`` (the pin turns about its
joint frames' z: both frames map z to the axis), one with a sensor and no hinge by a ``BallJoint``, one without a
sensor by a ``WeldJoint``, each at its ``lever_arm_m`` in the parent. The model's default pose (every coordinate
at its default) is the rig file's calibration ``pose``, seen in OpenSim's ground: ``R_x(−90°) · q_ref_body_pose``
(imurig's world is z up, OpenSim's y up) — so that ``IMUPlacer``, which takes the default pose as the calibration
pose, places each IMU where the rig's mount says, given orientations tared to that pose at their first frame.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from imurig import quat
from imurig.rig.joints import hinge_deg
from imurig.rig.model import Rig

#: OpenSense's ``sensor_to_opensim_rotations`` for imurig's export (rad, space-fixed X, Y, Z): imurig's z-up world
#: into OpenSim's y-up ground, −90° about x (as docs/check.md#export-imurig-export says)
SENSOR_TO_OPENSIM = (-np.pi / 2, 0.0, 0.0)
Q_OPENSIM_WORLD = quat.from_rotvec(np.array([SENSOR_TO_OPENSIM[0], 0.0, 0.0]))


def _opensim():
    """``opensim``, quiet: no ``opensim.log`` in the working directory, warnings only (not a line per frame)."""
    import opensim as osim

    osim.Logger.removeFileSink()
    osim.Logger.setLevelString("warn")
    return osim


def _vec3(v):
    osim = _opensim()

    return osim.Vec3(*(float(x) for x in v))


def _xyz_body_fixed(q: np.ndarray):
    """An OpenSim frame orientation (body-fixed X-Y-Z Euler angles, rad) of the unit quaternion ``q``."""
    import warnings

    with warnings.catch_warnings():          # at gimbal lock scipy warns; the angles are still a valid set
        warnings.simplefilter("ignore", UserWarning)
        return _vec3(Rotation.from_quat(q, scalar_first=True).as_euler("XYZ"))


def _z_to(axis: np.ndarray) -> np.ndarray:
    """A rotation taking z onto the unit ``axis`` (the shortest one)."""
    a = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    z = np.array([0.0, 0.0, 1.0])
    c = np.cross(z, a)
    s = np.linalg.norm(c)
    if s < 1e-12:
        return quat.IDENTITY.copy() if a[2] > 0 else quat.from_rotvec(np.array([np.pi, 0.0, 0.0]))
    return quat.from_rotvec(c / s * np.arctan2(s, z @ a))


def rig_model(rig: Rig, path: str | Path) -> dict[str, str]:
    """Write the OpenSim model of ``rig`` (module docstring) to ``path`` (``.osim``); returns, per hinged child, the
    name of its pin's coordinate (``CHILD_flexion``, in the IK's ``.mot``)."""
    osim = _opensim()

    model = osim.Model()
    model.setName(rig.name or "rig")
    bodies, coordinates = {}, {}
    for b in rig.bodies:
        body = osim.Body(b.name, 1.0, osim.Vec3(0), osim.Inertia(0.01, 0.01, 0.01))
        model.addBody(body)
        bodies[b.name] = body
        zero = osim.Vec3(0)
        if b.parent is None:
            # at zero coordinates the body's frame is the ground-side frame: the pose, in OpenSim's ground
            q_ground_pose = quat.multiply(Q_OPENSIM_WORLD, b.q_ref_body_pose)
            lever = quat.rotate(Q_OPENSIM_WORLD, b.lever_arm_m)
            joint = osim.BallJoint(f"{b.name}_ball", model.getGround(), _vec3(lever), _xyz_body_fixed(q_ground_pose),
                                   body, zero, zero)
        else:
            parent = bodies[b.parent]
            # the child's pose relative to its parent's, in the parent's frame
            q_parent_child = quat.multiply(quat.conjugate(rig.body(b.parent).q_ref_body_pose), b.q_ref_body_pose)
            if b.sensor is None:
                joint = osim.WeldJoint(f"{b.name}_weld", parent, _vec3(b.lever_arm_m), zero, body, zero,
                                       _xyz_body_fixed(quat.conjugate(q_parent_child)))
            elif b.hinge:
                r_axis = _xyz_body_fixed(_z_to(b.hinge_axis))
                joint = osim.PinJoint(f"{b.name}_pin", parent, _vec3(b.lever_arm_m), r_axis, body, zero, r_axis)
                coordinate = joint.upd_coordinates(0)
                coordinate.setName(f"{b.name}_flexion")
                # a hinge's pose is a twist about its axis (the rest of it, if any, no pin can hold)
                coordinate.setDefaultValue(float(np.radians(hinge_deg(q_parent_child, b.hinge_axis)[0])))
                coordinates[b.name] = coordinate.getName()
            else:
                joint = osim.BallJoint(f"{b.name}_ball", parent, _vec3(b.lever_arm_m), zero, body, zero,
                                       _xyz_body_fixed(quat.conjugate(q_parent_child)))
        model.addJoint(joint)
    model.finalizeConnections()
    model.printToXML(str(path))
    return coordinates


@dataclass(frozen=True)
class OpenSense:
    """What OpenSense gave: the ``.mot``'s time (s) and coordinates by name (``in_degrees``: its rotations in
    degrees, as its header says), and each IMU frame IMUPlacer put on its body (``q_body_sensor``, by body)."""

    t_s: np.ndarray
    coordinates: dict[str, np.ndarray]
    in_degrees: bool
    placed: dict[str, np.ndarray]


def opensense_ik(model_file: str | Path, sto: str | Path, out_dir: str | Path,
                 time_range_s: tuple[float, float] | None,
                 sensor_to_opensim: tuple[float, float, float] | None = SENSOR_TO_OPENSIM) -> OpenSense:
    """OpenSense's IMU workflow as its examples run it: ``IMUPlacer`` places every ``BODY_imu`` frame on its body
    from the first row of ``sto`` (the model's default pose being the calibration pose), then
    ``IMUInverseKinematicsTool`` solves the placed model over ``time_range_s`` (s; None: placing only) with equal
    weights. ``sensor_to_opensim``: OpenSense's ``sensor_to_opensim_rotations`` (rad; None: none, the file read
    as y up)."""
    osim = _opensim()
    out_dir = Path(out_dir)
    rotations = osim.Vec3(*(sensor_to_opensim or (0.0, 0.0, 0.0)))
    placed_file = out_dir / f"{Path(sto).stem}_placed.osim"
    placer = osim.IMUPlacer()
    placer.set_model_file(str(model_file))
    placer.set_orientation_file_for_calibration(str(sto))
    placer.set_sensor_to_opensim_rotations(rotations)
    placer.set_output_model_file(str(placed_file))
    placer.run(False)
    placed = placed_mounts(placed_file, sto)
    if time_range_s is None:
        return OpenSense(np.zeros(0), {}, True, placed)
    ik = osim.IMUInverseKinematicsTool()
    ik.set_model_file(str(placed_file))
    ik.set_orientations_file(str(sto))
    ik.set_sensor_to_opensim_rotations(rotations)
    ik.set_time_range(0, float(time_range_s[0]))
    ik.set_time_range(1, float(time_range_s[1]))
    ik.set_results_directory(str(out_dir))
    ik.set_report_errors(False)
    mot = out_dir / f"{Path(sto).stem}_ik.mot"
    ik.set_output_motion_file(str(mot))
    ik.run(False)
    table = osim.TimeSeriesTable(str(mot))
    coordinates = {label: table.getDependentColumn(label).to_numpy() for label in table.getColumnLabels()}
    return OpenSense(np.array(table.getIndependentColumn()), coordinates,
                     table.getTableMetaDataAsString("inDegrees") == "yes", placed)


def placed_mounts(placed_model: str | Path, sto: str | Path) -> dict[str, np.ndarray]:
    """Per ``BODY_imu`` column of ``sto``, the IMU frame IMUPlacer put on ``BODY`` (``/bodyset/BODY/BODY_imu``):
    its orientation in the body as ``q_body_sensor`` (4,)."""
    osim = _opensim()
    model = osim.Model(str(placed_model))
    labels = osim.TimeSeriesTableQuaternion(str(sto)).getColumnLabels()
    out = {}
    for label in labels:
        body = label.removesuffix("_imu")
        frame = osim.PhysicalOffsetFrame.safeDownCast(model.getComponent(f"/bodyset/{body}/{label}"))
        xyz = frame.get_orientation()
        out[body] = Rotation.from_euler("XYZ", [xyz.get(k) for k in range(3)]).as_quat(scalar_first=True)
    return out
