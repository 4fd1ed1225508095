"""The rig file's bodies mapped onto what a reference stream names: ``markers = [...]`` onto labelled markers,
``reference = "NAME"`` onto a 6DOF body; a name that is not streamed is an error listing the names that are."""
from __future__ import annotations

import time

import numpy as np
import pytest

from imurig.drivers.reference import base
from imurig.drivers.reference.mapping import map_bodies
from imurig.errors import InputError
from imurig.rig.model import rig_from_text
from mocap.qtm_server import QtmServer

RIG = """
[[body]]
name = "cluster"
sensor = "imu"
markers = ["c1", "C2", "Sub:C3"]

[[body]]
name = "board"
parent = "cluster"
sensor = "imu2"
reference = "broad07"
"""


def _streamed_names():
    with QtmServer() as server:
        source = base.open_reference(server.url)
        source.start()
        try:
            end = time.monotonic() + 5
            while not source.names[0] and time.monotonic() < end:
                time.sleep(0.02)
            frames = []
            while not frames and time.monotonic() < end:
                frames = source.drain()
                time.sleep(0.02)
            return source.names, frames[-1]
        finally:
            source.stop()


def test_rig_bodies_map_onto_the_streamed_markers_and_body():
    (bodies, markers), frame = _streamed_names()
    rig = rig_from_text(RIG.replace("Sub:C3", "C3"))
    mapping = map_bodies(rig.bodies, bodies, markers, "qtm://x")
    assert mapping["cluster"].kind == "markers" and mapping["cluster"].names == ("C1", "C2", "C3")
    assert mapping["board"].kind == "body" and mapping["board"].names == ("broad07",)
    assert np.array_equal(mapping["cluster"].markers_of(frame), frame.marker_position_m[:3])
    pos, q = mapping["board"].pose_of(frame)
    assert np.array_equal(pos, frame.body_position_m[0]) and np.array_equal(q, frame.q_lab_body[0])


def test_a_body_or_marker_not_streamed_lists_what_is():
    streamed = (("broad07",), ("C1", "C2", "C3", "C4"))
    rig = rig_from_text(RIG.replace('reference = "broad07"', 'reference = "forearm"').replace("Sub:C3", "C3"))
    with pytest.raises(InputError) as err:
        map_bodies(rig.bodies, *streamed, "qtm://127.0.0.1:22223")
    assert str(err.value) == ("qtm://127.0.0.1:22223: body 'board': reference = 'forearm' is not a streamed 6DOF "
                              "body; the stream has 6DOF bodies broad07 and labelled markers C1, C2, C3, C4")
    rig = rig_from_text(RIG.replace("Sub:C3", "C9"))
    with pytest.raises(InputError, match=r"body 'cluster': marker\(s\) C9 not streamed; the stream has 6DOF "
                                         r"bodies broad07 and labelled markers C1, C2, C3, C4"):
        map_bodies(rig.bodies, *streamed, "qtm://127.0.0.1:22223")
    rig = rig_from_text('[[body]]\nname = "a"\nsensor = "imu"\n')
    with pytest.raises(InputError, match="no rig body names its reference"):
        map_bodies(rig.bodies, *streamed)
