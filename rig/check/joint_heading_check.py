"""The joint heading of a rig check: each estimator's orientations with the joint-held bodies' headings held.

For each estimator that keeps the inclination (:data:`imurig.rig.heading_plan.INCLINATION_ESTIMATORS`) and a rig
whose plan (:func:`imurig.rig.heading_plan.heading_plan`) has joints, every sensor's own estimate (in its own
earth frame, z up) is put on the reference's time line, the smoothed joint heading
(:func:`imurig.rig.estimate.joint_heading.offline_joint_heading`) is found there from the rig file's mounts and
joints, and each joint-held sensor's estimate is turned by it at its own sample times, before the check fits and
scores it as any estimate. So the check scores what ``imurig export`` and a replay show.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from imurig import quat
from imurig.rig.check import align
from imurig.rig.estimate.estimators import estimate
from imurig.rig.estimate.joint_heading import offline_joint_heading, turned
from imurig.rig.heading_plan import INCLINATION_ESTIMATORS, heading_plan
from imurig.rig.model import Rig


@dataclass
class JointHeadingRun:
    """``raw``: per estimator, per sensor, its orientations (N, 4) at its block's rows (a joint-held one's 6D and
    turned by its joint heading, the others' as the check runs them);
    ``joints``: per joint-held body, what held it (the joint, the mean rating, the final 1σ); ``notes``."""

    raw: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)
    joints: dict[str, dict] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)


def joint_headed_estimates(rig: Rig, blocks: dict, clocks: dict, names: list[str],
                           bias_rad_s: dict[str, np.ndarray], t_ref_s: np.ndarray) -> JointHeadingRun:
    """The joint-headed estimates of ``names`` (module docstring). ``clocks``: per sensor its
    :class:`~imurig.rig.check.align.ClockSync`-like object with ``t_imu_on_ref_s`` (each block row's time on the
    reference clock, s); ``bias_rad_s`` per sensor (3,); ``t_ref_s`` the reference times (s)."""
    run = JointHeadingRun()
    sensors = [b.sensor for b in rig.bodies if b.sensor is not None and b.sensor in blocks and b.sensor in clocks]
    for name in names:
        if name not in INCLINATION_ESTIMATORS:
            continue
        plan = heading_plan(rig, {s: name for s in sensors})
        plan.joints = [j for j in plan.joints if rig.body(j.parent).sensor in sensors
                       and rig.body(j.child).sensor in sensors]
        if not plan.joints:
            run.notes += [n for n in plan.notes if n not in run.notes]
            continue
        held = {rig.body(j.child).sensor for j in plan.joints}
        # a joint-held body's estimate is 6D (a magnetometer would pull its heading); the others' as the check runs
        own = {s: estimate(name, replace(blocks[s], mag=None) if s in held else blocks[s],
                           bias_rad_s=bias_rad_s.get(s)) for s in sensors}
        q_body = {b.name: quat.multiply(align.interpolate_quat(clocks[b.sensor].t_imu_on_ref_s, own[b.sensor],
                                                               t_ref_s), quat.conjugate(b.q_body_sensor))
                  for b in rig.bodies if b.sensor in own}
        motion = None
        if plan.needs_motion():
            motion = {b.name: tuple(quat.rotate(b.q_body_sensor, _on(clocks[b.sensor].t_imu_on_ref_s, a, t_ref_s))
                                    for a in (blocks[b.sensor].gyro_rad_s, blocks[b.sensor].accel_m_s2))
                      for b in rig.bodies if b.sensor in own and blocks[b.sensor].accel_m_s2 is not None}
        total, tracks = offline_joint_heading(plan, [b.name for b in rig.bodies],
                                              {b.name: b.parent for b in rig.bodies}, t_ref_s, q_body, motion)
        run.raw[name] = dict(own)        # every sensor's estimate, so that the check does not run it again
        for b in rig.bodies:
            d = total.get(b.name)
            if b.sensor not in held or d is None or not np.isfinite(d).any():
                continue
            ok = np.isfinite(d)
            run.raw[name][b.sensor] = turned(own[b.sensor], np.interp(clocks[b.sensor].t_imu_on_ref_s,
                                                                      t_ref_s[ok], d[ok]))
        for j in plan.joints:
            tr = tracks[j.child]
            run.joints.setdefault(j.child, {})[name] = {
                "joint": f"{j.kind} to {j.parent}", "rating_mean": float(np.nanmean(tr.rating)),
                "sigma_end_deg": float(np.degrees(tr.sigma_rad[-1])),
                "turn_deg": {"start": float(np.degrees(tr.delta_rad[0])),
                             "end": float(np.degrees(tr.delta_rad[-1]))}}
        run.notes += [n for n in plan.notes if n not in run.notes]
    return run


def _on(t_src: np.ndarray, a: np.ndarray, t: np.ndarray) -> np.ndarray:
    return np.column_stack([np.interp(t, t_src, a[:, k]) for k in range(3)])


__all__ = ["JointHeadingRun", "joint_headed_estimates"]
