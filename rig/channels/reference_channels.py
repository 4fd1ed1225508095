"""The optical reference in a recording, beside the IMUs on the same clock: what a session drains from a
:class:`~imurig.drivers.reference.base.ReferenceSource` written to the same sinks as the standard channels.

Channels (every message's ``log_time`` is the frame's host receive time on the recording's clock,
``host_time_ns + log_offset_ns``, a :class:`~imurig.drivers.recording.RecordingWriter`'s ``clock_offset_ns``;
stamps are the same):

- ``/reference/frames`` (JSON, ``imurig.ReferenceFrame``, :mod:`imurig.drivers.reference.record`): one message
  per mocap frame with everything it held: the mocap's ``frame_number`` and ``mocap_time_s``, the host
  ``host_time_ns``, each body's pose and each marker's position (``null`` where not seen). What ``imurig check``
  reads; nothing of a frame is only elsewhere.
- ``/reference/body/<NAME>`` (``geometry_msgs/msg/PoseStamped``, frame ``mocap``): each streamed 6DOF body, in
  the frames it is seen (an occluded frame has no message: a gap, never a zero pose).
- ``/reference/markers`` (``visualization_msgs/msg/MarkerArray``, frame ``mocap``): every labelled marker a sphere
  (``ns`` its name), deleted in a frame where it is not seen.

A topic name keeps a streamed name's letters, digits and ``_-.``; anything else becomes ``_``.
"""
from __future__ import annotations

import json
import re
from typing import Sequence

from imurig.drivers.recording import ChannelSchema
from imurig.drivers.reference.base import ReferenceFrame
from imurig.drivers.reference.record import FRAME_SCHEMA, FRAME_SCHEMA_NAME, FRAMES_TOPIC, frame_json
from imurig.rig.channels.messages import (MARKER_ARRAY_SCHEMA, POSE_STAMPED_SCHEMA, MarkerArrayEncoder,
                                          PoseStampedEncoder)
from imurig.rig.channels.writer import CDR, MessageSink, write_to_sinks

MOCAP_FRAME = "mocap"
BODY_TOPIC_PREFIX = "/reference/body/"
MARKERS_TOPIC = "/reference/markers"
FRAME_CHANNEL_SCHEMA = ChannelSchema(FRAME_SCHEMA_NAME, "jsonschema", json.dumps(FRAME_SCHEMA).encode())


def topic_name(name: str) -> str:
    """A streamed name as a piece of a topic."""
    return re.sub(r"[^A-Za-z0-9_.-]", "_", name) or "_"


def body_topic(name: str) -> str:
    return BODY_TOPIC_PREFIX + topic_name(name)


class ReferenceRecorder:
    """Writes drained reference frames to ``sinks`` (a recording, the live web view, a ``MessageList``).

    ``log_offset_ns``: host monotonic ns -> log time (the recording's ``clock_offset_ns``); ``url``: the source,
    written into each frame's message. :attr:`counts` counts the messages per topic."""

    def __init__(self, sinks: Sequence[MessageSink], log_offset_ns: int, url: str = "",
                 frame_id: str = MOCAP_FRAME) -> None:
        self.sinks = list(sinks)
        self.log_offset_ns = int(log_offset_ns)
        self.url = url
        self._pose = PoseStampedEncoder(frame_id)
        self._markers = MarkerArrayEncoder(frame_id)
        self.counts: dict[str, int] = {}

    def log_time_ns(self, frame: ReferenceFrame) -> int:
        return int(frame.host_time_ns) + self.log_offset_ns

    def write(self, frames: Sequence[ReferenceFrame]) -> int:
        """The messages of ``frames`` (oldest first); returns how many were written to each sink."""
        out: dict[str, tuple[list[bytes], list[int], str, ChannelSchema]] = {}

        def add(topic: str, data: bytes, t_ns: int, encoding: str, schema: ChannelSchema) -> None:
            out.setdefault(topic, ([], [], encoding, schema))
            out[topic][0].append(data)
            out[topic][1].append(t_ns)

        for f in frames:
            t = self.log_time_ns(f)
            add(FRAMES_TOPIC, frame_json(f, self.url), t, "json", FRAME_CHANNEL_SCHEMA)
            for name, p, q in zip(f.body_names, f.body_position_m, f.q_lab_body):
                if (p == p).all() and (q == q).all():                 # seen (no NaN)
                    add(body_topic(name), self._pose.encode(t, p, q), t, CDR, POSE_STAMPED_SCHEMA)
            if f.marker_names:
                add(MARKERS_TOPIC, self._markers.encode(t, f.marker_names, f.marker_position_m), t, CDR,
                    MARKER_ARRAY_SCHEMA)
        n = 0
        for topic, (datas, times, encoding, schema) in out.items():
            write_to_sinks(self.sinks, topic, datas, times, encoding, schema)
            self.counts[topic] = self.counts.get(topic, 0) + len(datas)
            n += len(datas)
        return n
