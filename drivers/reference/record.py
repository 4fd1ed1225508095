"""A reference frame as a recording keeps it: one JSON message per mocap frame on ``/reference/frames``
(schema ``imurig.ReferenceFrame``), everything the frame holds, read back into the same
:class:`~imurig.drivers.reference.base.ReferenceFrame`.

The message's ``log_time`` is the host receive time on the recording's clock; the message says the mocap's own
``frame_number`` and ``mocap_time_s`` beside the host monotonic ``host_time_ns``, the source's ``url``, and per
body ``[x, y, z, qw, qx, qy, qz]`` (m; ``null`` where not seen) and per marker ``[x, y, z]`` (``null`` where not
seen). The standard channels beside it (``geometry_msgs/msg/PoseStamped`` per body, a ``MarkerArray``; written by
``imurig.rig.channels.reference_channels``) are what viewers show; this one is what ``imurig check`` reads.
"""
from __future__ import annotations

import json

import numpy as np

from imurig.drivers.reference.base import ReferenceFrame

FRAMES_TOPIC = "/reference/frames"
FRAME_SCHEMA_NAME = "imurig.ReferenceFrame"
FRAME_SCHEMA = {
    "title": FRAME_SCHEMA_NAME,
    "description": "One mocap frame as received: the mocap's frame number and time, the host receive time, the "
                   "streamed bodies (x, y, z m, qw, qx, qy, qz in the mocap's lab frame) and labelled markers "
                   "(x, y, z m); null where not seen.",
    "type": "object",
    "properties": {
        "url": {"type": "string"},
        "frame_number": {"type": "integer"},
        "mocap_time_s": {"type": "number"},
        "host_time_ns": {"type": "integer"},
        "bodies": {"type": "object", "additionalProperties": {"type": ["array", "null"], "items": {"type": "number"}}},
        "markers": {"type": "object", "additionalProperties": {"type": ["array", "null"], "items": {"type": "number"}}},
    },
    "required": ["frame_number", "mocap_time_s", "host_time_ns"],
}


def _row(values) -> list | None:
    values = np.asarray(values, dtype=np.float64)
    return values.tolist() if np.isfinite(values).all() else None


def frame_json(frame: ReferenceFrame, url: str = "") -> bytes:
    """The ``/reference/frames`` message of a frame."""
    bodies = {n: _row(np.concatenate([p, q])) for n, p, q in
              zip(frame.body_names, frame.body_position_m, frame.q_lab_body)}
    markers = {n: _row(p) for n, p in zip(frame.marker_names, frame.marker_position_m)}
    return json.dumps({"url": url, "frame_number": int(frame.frame_number), "mocap_time_s": float(frame.mocap_time_s),
                       "host_time_ns": int(frame.host_time_ns), "bodies": bodies, "markers": markers},
                      separators=(",", ":"), allow_nan=False).encode()


def frame_from_json(data: bytes | str) -> ReferenceFrame:
    """A :class:`ReferenceFrame` of a ``/reference/frames`` message (NaN where it says null)."""
    d = json.loads(data)
    bodies, markers = d.get("bodies") or {}, d.get("markers") or {}
    b = np.array([v if v is not None else [np.nan] * 7 for v in bodies.values()], dtype=np.float64).reshape(-1, 7)
    m = np.array([v if v is not None else [np.nan] * 3 for v in markers.values()], dtype=np.float64).reshape(-1, 3)
    return ReferenceFrame(frame_number=int(d["frame_number"]), mocap_time_s=float(d["mocap_time_s"]),
                          host_time_ns=int(d["host_time_ns"]), body_names=tuple(bodies), body_position_m=b[:, :3],
                          q_lab_body=b[:, 3:], marker_names=tuple(markers), marker_position_m=m)
