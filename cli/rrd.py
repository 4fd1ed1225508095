"""A posed recording as a Rerun file (``.rrd``, rerun-sdk): what ``imurig convert REC -o OUT.rrd`` writes.

Entity paths follow the rig's tree, so that Rerun composes the transforms as the rig does: ``world/<root>``,
``world/<root>/<child>``, ... each with its ``Transform3D`` over time (the lever arm and the rotation in the
parent's frame; a body rigid to its parent once, static), and under each body its sensor (the mount, static) and
its traced points (static, a point drawn at each). Beside the tree, in the world frame:

- ``world/paths/<point>/<k>``: each traced point's path as line strips, in pieces of :data:`PIECE` poses logged at
  their last pose's time, so the path grows with the timeline;
- ``world/ribbons/<point>/<k>``: the frame-driven ribbon (``viz.ribbon``: the body's y axis across the path, as
  the view draws it) as meshes, coloured by time, in the same pieces;
- ``plots/<sensor>/gyro/x|y|z`` (rad/s) at every sample, ``plots/<body>/speed_rad_s`` and, where a reference gave
  one, ``plots/<body>/error_deg`` at every pose.

Time is the ``time`` timeline: the recording's own time stamps (ns since the Unix epoch) of the standard channels
(Rerun's own ``log_time`` says when the file was written). Rerun stores transforms in float32: read back, they agree
with imurig's poses to about 1e-7.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from imurig.errors import InputError
from imurig.rig.channels.messages import moving_transforms, rig_frames
from imurig.rig.channels.writer import log_times_ns
from imurig.viz.ribbon import frame_ribbon_vertices
from imurig.viz.rig_scene import rig_reach

#: the timeline of the recording's own time stamps (Rerun keeps its own ``log_time``: when the SDK logged)
TIMELINE = "time"
#: poses per path and ribbon piece (a piece is one entity, drawn from its last pose's time on)
PIECE = 2048
#: ribbon width as a share of the rig's reach, as the view draws it
RIBBON_WIDTH = 0.09
#: colours of the time gradient along a ribbon (viridis' ends and middle), RGB
_GRADIENT = np.array([[68, 1, 84], [33, 145, 140], [253, 231, 37]], dtype=np.float64)


def _xyzw(q_wxyz: np.ndarray) -> np.ndarray:
    return np.asarray(q_wxyz, dtype=np.float64)[..., [1, 2, 3, 0]]


def _colours(u: np.ndarray) -> np.ndarray:
    """RGBA (N, 4) uint8 along the gradient for ``u`` in [0, 1]."""
    x = np.clip(u, 0.0, 1.0) * (len(_GRADIENT) - 1)
    i = np.minimum(x.astype(np.int64), len(_GRADIENT) - 2)
    f = (x - i)[:, None]
    rgb = _GRADIENT[i] * (1 - f) + _GRADIENT[i + 1] * f
    return np.column_stack([rgb, np.full(len(u), 255.0)]).astype(np.uint8)


def entity_paths(rig) -> dict[str, str]:
    """Body name -> its entity path (``world/<root>/.../<body>``)."""
    out: dict[str, str] = {}
    for b in rig.bodies:
        out[b.name] = f"{out[b.parent] if b.parent is not None else 'world'}/{b.name}"
    return out


def write_rrd(path: str | Path, posed) -> str:
    """Write ``posed`` (:class:`imurig.rig.channels.recording_rig.Posed`) to ``path``; returns a one-line summary."""
    try:
        import rerun as rr
    except ImportError:
        raise InputError("writing .rrd needs rerun-sdk: pip install rerun-sdk (or imurig[all])") from None

    rig, frame = posed.rig, posed.frame
    frames = rig_frames(rig)
    lead = rig.sensors[0]
    host = frame.t_s if len(rig.sensors) > 1 else posed.channels[lead].to_host(frame.t_s)
    t_ns = log_times_ns(host, posed.offset_ns)
    times = rr.TimeColumn(TIMELINE, timestamp=t_ns.astype("datetime64[ns]"))
    paths = entity_paths(rig)
    rec = rr.RecordingStream("imurig")
    rec.save(str(path))
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    centre, reach = rig_reach(rig)
    axis = 0.35 * reach
    translations, rotations = moving_transforms(rig, frames, frame.q_ref_body)
    for i, name in enumerate(frames.moving):
        rec.send_columns(paths[name], indexes=[times], columns=rr.Transform3D.columns(
            translation=translations[:, i], quaternion=_xyzw(rotations[:, i])))
        rec.log(paths[name], rr.TransformAxes3D(axis), static=True)
    for b in rig.bodies:
        if b.sensor is None:
            rec.log(paths[b.name], rr.Transform3D(translation=b.lever_arm_m), rr.TransformAxes3D(axis), static=True)
        if b.sensor is not None:
            rec.log(f"{paths[b.name]}/{frames.sensor[b.sensor]}",
                    rr.Transform3D(quaternion=_xyzw(b.q_body_sensor)), static=True)
        for p, xyz in b.points.items():
            rec.log(f"{paths[b.name]}/{frames.point[p]}", rr.Transform3D(translation=xyz),
                    rr.Points3D([[0.0, 0.0, 0.0]], radii=0.01 * reach), static=True)
    n_pieces = 0
    u = (t_ns - t_ns[0]) / max(1, int(t_ns[-1] - t_ns[0])) if len(t_ns) else np.zeros(0)
    owner = {p: b.name for b in rig.bodies for p in b.points}
    for p, xyz in frame.points_m.items():
        q = frame.q_ref_body[owner[p]]
        for start in range(0, max(len(xyz) - 1, 0), PIECE):
            stop = min(start + PIECE + 1, len(xyz))      # pieces share their end pose: no gap between them
            rec.set_time(TIMELINE, timestamp=np.datetime64(int(t_ns[stop - 1]), "ns"))
            rec.log(f"world/paths/{frames.point[p]}/{n_pieces}", rr.LineStrips3D([xyz[start:stop]]))
            vertices = frame_ribbon_vertices(xyz[start:stop], q[start:stop], RIBBON_WIDTH * reach)
            k = np.arange(stop - start - 1)
            triangles = np.concatenate([np.column_stack([2 * k, 2 * k + 1, 2 * k + 2]),
                                        np.column_stack([2 * k + 1, 2 * k + 3, 2 * k + 2])])
            rec.log(f"world/ribbons/{frames.point[p]}/{n_pieces}", rr.Mesh3D(
                vertex_positions=vertices, triangle_indices=triangles,
                vertex_colors=np.repeat(_colours(u[start:stop]), 2, axis=0)))
            n_pieces += 1
    rec.reset_time()
    for sensor, ch in posed.channels.items():
        if sensor not in rig.sensors:
            continue
        block = ch.block
        sample_t = rr.TimeColumn(TIMELINE, timestamp=log_times_ns(ch.to_host(block.t_s), posed.offset_ns)
                                 .astype("datetime64[ns]"))
        for k, axis_name in enumerate("xyz"):
            rec.send_columns(f"plots/{sensor}/gyro/{axis_name}", indexes=[sample_t],
                             columns=rr.Scalars.columns(scalars=block.gyro_rad_s[:, k]))
    for body, speed in frame.speed_rad_s.items():
        rec.send_columns(f"plots/{body}/speed_rad_s", indexes=[times], columns=rr.Scalars.columns(scalars=speed))
        err = np.degrees(frame.error_rad[body])
        if np.isfinite(err).any():
            ok = np.isfinite(err)
            rec.send_columns(f"plots/{body}/error_deg",
                             indexes=[rr.TimeColumn(TIMELINE, timestamp=t_ns[ok].astype("datetime64[ns]"))],
                             columns=rr.Scalars.columns(scalars=err[ok]))
    rec.flush()
    rec.disconnect()
    return (f"{len(frame)} poses of {len(rig.bodies)} bodies, {len(frame.points_m)} traced paths in {n_pieces} "
            f"pieces, {len(rig.sensors)} sensors' rates")
