"""Joints of a rig: the relative rotation parent → child and its angles.

A joint is a child body and its parent. Its rotation is ``q_parent_child = q_ref_parent⁻¹ ⊗ q_ref_child`` (the
child's frame in the parent's): a common rotation of both bodies' reference frame cancels, so whatever an IMU
estimate gets wrong in the heading of the whole rig does not reach it. Its angles, in degrees, follow the child's
convention in the rig file (:class:`imurig.rig.model.Body`):

- ``angles = "zxy"``: the intrinsic Cardan sequence of ``q_parent_child`` (ISB style: the first angle about the
  parent-fixed z axis, e.g. flexion, then about the moved x, then y), keys ``"z"``, ``"x"``, ``"y"``; two axes
  (``"zx"``) for a joint of two degrees of freedom, keys ``"z"``, ``"x"``;
- ``hinge = true``: one angle, key ``"flexion"``, the twist of ``q_parent_child`` about the hinge axis (the same
  unit vector in both frames, ``hinge_axis``): ``2·atan2(v·a, w)`` of ``q = (w, v)`` (swing–twist), exact for a
  pure hinge and the best one-angle summary of a joint that is nearly one.

Angle differences (an IMU against a reference) are wrapped to (−180°, 180°].
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from imurig import quat
from imurig.rig.model import Body, Rig

HINGE_KEY = "flexion"


@dataclass(frozen=True)
class Joint:
    """A child body and its parent, with the child's angle convention (``angles`` or ``hinge``/``hinge_axis``)."""

    child: str
    parent: str
    angles: str | None = None
    hinge_axis: np.ndarray | None = None

    @property
    def angle_names(self) -> tuple[str, ...]:
        if self.angles is not None:
            return tuple(self.angles)
        return (HINGE_KEY,) if self.hinge_axis is not None else ()

    @classmethod
    def of(cls, body: Body) -> "Joint":
        return cls(body.name, body.parent, body.angles, body.hinge_axis if body.hinge else None)


def rig_joints(rig: Rig, measured: set[str] | None = None) -> list[Joint]:
    """Every joint of ``rig`` (a body with a parent), in tree order; with ``measured``, only those whose parent and
    child are both in it (the bodies that have an orientation of their own)."""
    return [Joint.of(b) for b in rig.bodies if b.parent is not None
            and (measured is None or (b.name in measured and b.parent in measured))]


def joint_rotation(q_ref_parent: np.ndarray, q_ref_child: np.ndarray) -> np.ndarray:
    """``q_parent_child`` (N, 4) from the two bodies' orientations (N, 4) in one reference frame."""
    return quat.multiply(quat.conjugate(q_ref_parent), q_ref_child)


def cardan_deg(q_parent_child: np.ndarray, sequence: str) -> np.ndarray:
    """Intrinsic Cardan angles (N, 3), degrees, of ``q_parent_child`` in ``sequence`` (three distinct axes, e.g.
    ``"zxy"``); NaN rows stay NaN. The middle angle is in [−90°, 90°]; near ±90° the other two are not determined
    (gimbal lock), as for any Cardan sequence. Two axes (a joint of two degrees of freedom, e.g. ``"zx"``): the
    first two angles (N, 2) of the sequence completed by the third axis, whose angle the joint holds at 0."""
    if len(sequence) == 2:
        third = next(a for a in "xyz" if a not in sequence.lower())
        return cardan_deg(q_parent_child, sequence + third)[:, :2]
    q = np.asarray(q_parent_child, dtype=np.float64).reshape(-1, 4)
    out = np.full((len(q), 3), np.nan)
    ok = np.isfinite(q).all(axis=1)
    if ok.any():
        import warnings

        with warnings.catch_warnings():       # scipy warns at gimbal lock; the angles are still a valid set
            warnings.simplefilter("ignore", UserWarning)
            out[ok] = Rotation.from_quat(q[ok], scalar_first=True).as_euler(sequence.upper(), degrees=True)
    return out


def hinge_deg(q_parent_child: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """The twist angle (N,), degrees in (−180°, 180°], of ``q_parent_child`` about the unit ``axis`` (3,)."""
    q = np.asarray(q_parent_child, dtype=np.float64).reshape(-1, 4)
    a = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    return np.degrees(wrap_rad(2.0 * np.arctan2(q[:, 1:] @ a, q[:, 0])))


def wrap_rad(angle: np.ndarray) -> np.ndarray:
    """Angles wrapped to (−π, π]."""
    return -(np.mod(-np.asarray(angle) + np.pi, 2.0 * np.pi) - np.pi)


def wrap_deg(angle: np.ndarray) -> np.ndarray:
    """Angles wrapped to (−180°, 180°]."""
    return np.degrees(wrap_rad(np.radians(angle)))


def joint_angles(joint: Joint, q_parent_child: np.ndarray) -> dict[str, np.ndarray]:
    """The joint's angles by name (each (N,), degrees) from ``q_parent_child`` (N, 4); empty without a convention."""
    if joint.angles is not None:
        a = cardan_deg(q_parent_child, joint.angles)
        return {name: a[:, k] for k, name in enumerate(joint.angles)}
    if joint.hinge_axis is not None:
        return {HINGE_KEY: hinge_deg(q_parent_child, joint.hinge_axis)}
    return {}


def rig_joint_angles(rig: Rig, q_ref_body: dict[str, np.ndarray]) -> dict[str, dict[str, np.ndarray]]:
    """Per child body with an angle convention, its angles (degrees) from the bodies' orientations (N, 4) each."""
    out = {}
    for j in rig_joints(rig, set(q_ref_body)):
        if j.angle_names:
            out[j.child] = joint_angles(j, joint_rotation(q_ref_body[j.parent], q_ref_body[j.child]))
    return out


def rotation_error_deg(q_est: np.ndarray, q_ref: np.ndarray) -> np.ndarray:
    """The angle (N,), degrees, of ``q_est ⊗ q_ref⁻¹`` (NaN where either is NaN)."""
    with np.errstate(invalid="ignore"):
        return np.degrees(quat.angle_between_rad(q_est, q_ref))


def rms(x: np.ndarray, mask: np.ndarray | None = None) -> float:
    """Root mean square over the finite values (in ``mask``); NaN when there is none."""
    x = np.asarray(x, dtype=np.float64)
    ok = np.isfinite(x) if mask is None else np.isfinite(x) & np.asarray(mask, dtype=bool)
    return float(np.sqrt(np.mean(x[ok] ** 2))) if ok.any() else float("nan")
