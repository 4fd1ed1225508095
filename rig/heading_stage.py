"""The heading stage of the rig pipeline: 6D estimates started in the rig's pose heading, and joint-held headings.

Between the estimators and the posing (:mod:`imurig.rig.stream`), on each sensor's ``q_ref_sensor`` at the pose
times:

1. **Start heading**: a 6D estimate's heading is arbitrary at its start (VQF 6D, Fusion without magnetometer: "up"
   is known, north is not). Where the rig file states a body's calibration ``pose`` (the recording starts in it, as
   the gyro estimator assumes), its sensor's reference frame is turned about z once, at its first orientation, so
   that the body starts with the pose's heading (a heading tare: its inclination stays the estimator's).
2. **Joint heading** (:mod:`imurig.rig.estimate.joint_heading`, the plan of :mod:`imurig.rig.heading_plan`): each
   joint-held child turned by ``δ`` about z, causally per pose frame (live, replay) or smoothed over the whole
   run (``offline``: integrate, export, convert).

A ball joint needs each body's gyro and accelerometer on the pose times: interpolated from the blocks offline, and
live from the rows the sensors' streams keep them on (``SensorStream.keep_motion``, set for the sensors of ball
joints only).
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from imurig import quat
from imurig.rig.estimate.estimators import resolve_estimator
from imurig.rig.estimate.joint_heading import (
    CausalJointHeading,
    HeadingFilterParams,
    HeadingPlan,
    offline_joint_heading,
    turned,
)
from imurig.rig.heading_plan import INCLINATION_ESTIMATORS, heading_plan, uses_mag
from imurig.rig.model import Rig

#: what ``StreamParams.joint_heading`` may say
JOINT_HEADING_MODES = ("causal", "offline", "off")


def start_heading_turn(body, q_ref_sensor_first: np.ndarray) -> np.ndarray:
    """The turn about z (4,) of a sensor's reference frame that gives ``body`` its pose's heading at the sensor's
    first orientation ``q_ref_sensor_first`` (4,): ``twist_z(pose ⊗ q_body_sensor ⊗ q_first⁻¹)``."""
    turn = quat.multiply(quat.multiply(body.q_ref_body_pose, body.q_body_sensor), quat.conjugate(q_ref_sensor_first))
    return quat.twist_z(turn)


class HeadingStage:
    """One rig's heading stage (module docstring), built from the rig and the estimator every sensor runs
    (``"auto"``: the one it resolves to with an accelerometer); :meth:`settle` is told what each actually runs once
    all have started. ``mode``: one of :data:`JOINT_HEADING_MODES`. ``notes``: what a user should know, once."""

    def __init__(self, rig: Rig, estimator: str, mode: str = "causal",
                 params: HeadingFilterParams = HeadingFilterParams()) -> None:
        if mode not in JOINT_HEADING_MODES:
            raise ValueError(f"joint heading mode {mode!r}: expected one of {', '.join(JOINT_HEADING_MODES)}")
        self.rig = rig
        self.mode = mode
        self.params = params
        names = {s: resolve_estimator(estimator, True) for s in rig.sensors}
        plan = heading_plan(rig, names) if mode != "off" and len(rig.sensors) > 1 else HeadingPlan()
        self.notes = list(plan.notes)
        self.plan = plan
        #: after :meth:`apply_offline`: each joint's track (by child body)
        self.tracks: dict = {}
        #: per sensor, its body's turn (rad) at the newest row :meth:`apply_causal` turned (for what is handed on
        #: between pose frames: the standard channels' orientations)
        self.latest_turns: dict[str, float] = {}
        self._parents = {b.name: b.parent for b in rig.bodies}
        self._bodies = [b.name for b in rig.bodies]
        self._by_sensor = {b.sensor: b for b in rig.bodies if b.sensor is not None}
        self._settled = False
        self._tracker: CausalJointHeading | None = None

    @property
    def use_mag(self) -> dict[str, bool]:
        """Per sensor, whether its estimator is fed the magnetometer (:func:`imurig.rig.heading_plan.uses_mag`)."""
        return uses_mag(self.plan, self.rig)

    def settle(self, running: dict[str, str]) -> None:
        """Drop the joints whose sensors turned out not to keep the inclination (``running``: sensor -> the
        estimator each runs, e.g. ``gyro`` for a sensor without an accelerometer), with a note."""
        if self._settled:
            return
        self._settled = True
        keep, dropped = [], []
        for j in self.plan.joints:
            ps, cs = self.rig.body(j.parent).sensor, self.rig.body(j.child).sensor
            if running.get(ps) in INCLINATION_ESTIMATORS and running.get(cs) in INCLINATION_ESTIMATORS:
                keep.append(j)
            else:
                dropped.append(j)
        for j in dropped:
            who = [s for s in (self.rig.body(j.parent).sensor, self.rig.body(j.child).sensor)
                   if running.get(s) not in INCLINATION_ESTIMATORS]
            self.notes.append(f"body {j.child}: its joint does not hold its heading: {', '.join(who)} "
                              f"run{'s' if len(who) == 1 else ''} {running.get(who[0])} (no accelerometer?)")
        if dropped:
            self.plan = replace(self.plan, joints=keep,
                                modes={b: ("free" if any(j.child == b for j in dropped) else m)
                                       for b, m in self.plan.modes.items()})
        if self.mode == "causal" and self.plan.joints:
            self._tracker = CausalJointHeading(self.plan, self._bodies, self._parents, self.params)

    def start_turn(self, sensor: str, estimator: str, q_first: np.ndarray, fed_mag: bool) -> np.ndarray | None:
        """The start-heading turn of ``sensor`` (item 1 of the module docstring) when it applies: a body whose pose
        the rig gives, a 6D estimator (not the gyro, which starts in the pose itself; not a 9D one, whose heading
        is the magnetometer's); None otherwise."""
        body = self._by_sensor.get(sensor)
        if body is None or not body.pose_given or estimator not in INCLINATION_ESTIMATORS or fed_mag:
            return None
        return start_heading_turn(body, q_first)

    def reset(self) -> None:
        """A tare or a seek: the joint filters start over from the next frame."""
        if self._tracker is not None:
            self._tracker.reset()
        self.latest_turns = {}

    def _bodies_of(self, q_ref_sensor: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        bodies = [b for b in self.rig.bodies if b.sensor is not None and b.sensor in q_ref_sensor]
        series = [np.asarray(q_ref_sensor[b.sensor], dtype=np.float64) for b in bodies]
        if len({q.shape for q in series}) != 1:           # (never in a pose frame: one length for all)
            return {b.name: quat.multiply(q, quat.conjugate(b.q_body_sensor)) for b, q in zip(bodies, series)}
        # every body in one call: row by row the same product as one call each
        q = quat.multiply(np.stack(series), quat.conjugate(np.stack([b.q_body_sensor for b in bodies]))[:, None])
        return {b.name: q[i] for i, b in enumerate(bodies)}

    def _turn(self, q_ref_sensor: dict[str, np.ndarray], total: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        out = dict(q_ref_sensor)
        todo = []
        for s, body in self._by_sensor.items():
            d = total.get(body.name)
            if s in out and d is not None and len(d) and np.any(d != 0.0):
                todo.append((s, d))
                self.latest_turns[s] = float(d[-1])
        if len({len(out[s]) for s, _ in todo}) == 1:         # every turned sensor in one call, row by row the same
            n = len(out[todo[0][0]])
            both = turned(np.concatenate([out[s] for s, _ in todo]), np.concatenate([d for _, d in todo]))
            for i, (s, _) in enumerate(todo):
                out[s] = both[i * n:(i + 1) * n]
        else:
            for s, d in todo:
                out[s] = turned(out[s], d)
        return out

    def apply_causal(self, t_s: np.ndarray, q_ref_sensor: dict[str, np.ndarray],
                     motion: dict[str, tuple[np.ndarray, np.ndarray]] | None = None) -> dict[str, np.ndarray]:
        """Each sensor's orientations of one pose frame (times ``t_s`` (N,) s on the rig's line) with the joint
        heading applied (unchanged when no joint holds one); ``motion`` per body its gyro (rad/s) and accelerometer
        (m/s²) (N, 3) in its body frame, for ball joints."""
        if self._tracker is None or not len(t_s):
            return q_ref_sensor
        total = self._tracker.update(np.asarray(t_s, dtype=np.float64), self._bodies_of(q_ref_sensor), motion)
        return self._turn(q_ref_sensor, total)

    def apply_offline(self, t_s: np.ndarray, q_ref_sensor: dict[str, np.ndarray],
                      motion: dict[str, tuple[np.ndarray, np.ndarray]] | None = None) -> dict[str, np.ndarray]:
        """The whole run's orientations with the smoothed joint heading (``motion``: per body, gyro rad/s and
        accel m/s² (N, 3) in its body frame on ``t_s``, for ball joints)."""
        if not self.plan.joints or not len(t_s):
            return q_ref_sensor
        total, self.tracks = offline_joint_heading(self.plan, self._bodies, self._parents,
                                                   np.asarray(t_s, dtype=np.float64),
                                                   self._bodies_of(q_ref_sensor), motion, self.params)
        return self._turn(q_ref_sensor, total)

    def body_status(self) -> dict[str, str]:
        """Per joint-held body, a few words for the HUD: ``hinge to thigh 0.82 ±1.3°`` (the joint, its rating now
        and its heading's 1σ); bodies whose heading is their sensor's are not in it."""
        latest = self._tracker.latest if self._tracker is not None else {}
        out = {}
        for j in self.plan.joints:
            words = f"{j.kind} to {j.parent}"
            if j.child in latest:
                _, sigma, rating = latest[j.child]
                words += f" {rating:.2f} ±{np.degrees(sigma):.1f}°"
            out[j.child] = words
        return out


__all__ = ["HeadingStage", "JOINT_HEADING_MODES", "start_heading_turn"]
