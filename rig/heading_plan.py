"""Which bodies of a rig keep their heading by their joint, by their magnetometer, or not at all.

The rig file's ``heading`` key (:class:`imurig.rig.model.Body`) says it per body; without it a body is held by its
joint where the joint can hold it, else by its sensor's magnetometer when that streams one. A joint can hold a
heading when both bodies have their own sensor running an estimator that keeps the inclination (a 6D one: the
heading measurements of :mod:`imurig.rig.estimate.joint_heading` assume every body's "up" is the true vertical) and:

- a hinge whose axis the rig file gives (``hinge_axis``, or the one ``imurig calibrate`` fitted and wrote),
- any joint whose two bodies give ``sensor_position_m`` (a ball joint: the joint centre's acceleration), or
- a joint of two degrees of freedom (``angles = "zx"``: its first axis, in the parent, stays perpendicular to its
  second, in the child).

A body asked for ``heading = "joint"`` whose joint cannot hold it is an error that says what to add; one that did
not ask gets a note, once.
"""
from __future__ import annotations

import numpy as np

from imurig.errors import InputError
from imurig.rig.estimate.joint_heading import HeadingJoint, HeadingPlan
from imurig.rig.model import Body, Rig

#: estimators whose heading a joint can hold (they keep the inclination from the accelerometer)
INCLINATION_ESTIMATORS = ("vqf", "fusion")


def _constraint(rig: Rig, body: Body) -> tuple[HeadingJoint | None, str]:
    """The joint constraint of ``body`` to its parent, or None and why not (a phrase saying what to add)."""
    parent = rig.body(body.parent)
    if body.hinge and body.hinge_axis_given:
        return HeadingJoint(body.name, parent.name, "hinge", axis=np.asarray(body.hinge_axis, dtype=np.float64)), ""
    if body.sensor_position_m is not None and parent.sensor_position_m is not None:
        # the joint centre: the child's body origin; in the parent's body frame, the child's lever arm
        return HeadingJoint(body.name, parent.name, "ball",
                            r_parent_m=np.asarray(body.lever_arm_m, dtype=np.float64) - parent.sensor_position_m,
                            r_child_m=-np.asarray(body.sensor_position_m, dtype=np.float64)), ""
    if body.angles is not None and len(body.angles) == 2:
        # two degrees of freedom, R(a, α) R(b, β): the first axis (parent) stays perpendicular to the second (child)
        axes = np.eye(3)
        return HeadingJoint(body.name, parent.name, "2dof", axis=axes["xyz".index(body.angles[0])],
                            axis_child=axes["xyz".index(body.angles[1])]), ""
    if body.hinge:
        return None, ("its hinge axis is not known: give hinge_axis in the rig file, or run imurig calibrate (it "
                      "fits the axis from the motion and writes it)")
    return None, ("a joint that is not a hinge holds the heading through its centre's acceleration: give "
                  "sensor_position_m for both bodies")


def heading_plan(rig: Rig, estimators: dict[str, str]) -> HeadingPlan:
    """The heading plan of ``rig`` when each sensor runs ``estimators[sensor]`` (its resolved name): the joints
    that hold a heading, each body's mode, and the notes. :class:`InputError` for a body that asks for
    ``heading = "joint"`` where its joint cannot hold it (naming the body and what to add)."""
    plan = HeadingPlan()
    unheld: dict[str, list[str]] = {}       # why -> the bodies whose joint cannot hold the heading for it
    for body in rig.bodies:
        asked = body.heading
        if body.sensor is None:
            plan.modes[body.name] = "rigid"
            continue
        keeps_up = estimators.get(body.sensor) in INCLINATION_ESTIMATORS
        if asked in ("mag", "free"):
            plan.modes[body.name] = asked
            continue
        parent = rig.body(body.parent) if body.parent is not None else None
        why = ""
        joint = None
        if parent is None:
            why = "a root body"
        elif parent.sensor is None:
            why = f"its parent {parent.name} has no sensor of its own"
        elif not keeps_up or estimators.get(parent.sensor) not in INCLINATION_ESTIMATORS:
            runs = next(estimators.get(b.sensor, "gyro") for b in (body, parent)
                        if estimators.get(b.sensor) not in INCLINATION_ESTIMATORS)
            why = (f"the estimator {runs} does not keep the inclination (a joint heading needs vqf or fusion, and "
                   f"an accelerometer)")
        else:
            joint, why = _constraint(rig, body)
        if joint is not None:
            plan.joints.append(joint)
            plan.modes[body.name] = "joint"
            continue
        if asked == "joint":
            raise InputError(f"rig {rig.name or ''}: body {body.name!r} asks for heading = \"joint\", but {why}",
                             param="heading")
        plan.modes[body.name] = "mag"          # its sensor's magnetometer when it streams one, else its own
        if parent is not None and parent.sensor is not None and (body.hinge or body.angles is not None
                                                                    or body.sensor_position_m is not None):
            unheld.setdefault(why, []).append(body.name)
    for why, names in unheld.items():       # one line per reason, naming the bodies
        plan.notes.append(f"heading not held by the joint of {', '.join(names)}: {why}")
    if not plan.joints and len(rig.sensors) > 1 and not plan.notes:
        has_joint = any(b.parent is not None for b in rig.bodies)
        plan.notes.append(f"rig {rig.name or ''}: "
                          + ("no joint between bodies with sensors of their own" if has_joint else "no joints")
                          + " to hold the headings: each body's heading is its own sensor's")
    return plan


def uses_mag(plan: HeadingPlan, rig: Rig) -> dict[str, bool]:
    """Per sensor, whether its estimator is fed the magnetometer: a body whose heading is ``mag``, or that the plan
    does not name (a rig of one sensor); a joint-held or ``free`` one is 6D, so that a disturbed magnetometer cannot
    pull it."""
    return {b.sensor: plan.modes.get(b.name, "mag") == "mag" for b in rig.bodies if b.sensor is not None}


__all__ = ["INCLINATION_ESTIMATORS", "heading_plan", "uses_mag"]
