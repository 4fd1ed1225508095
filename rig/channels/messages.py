"""ROS 2 messages of a rig, CDR-encoded: ``sensor_msgs/msg/Imu``, ``sensor_msgs/msg/MagneticField`` and
``tf2_msgs/msg/TFMessage``, with the frame tree of the rig file.

What viewers of the field (Foxglove's 3D panel and plots, PlotJuggler, Rerun's MCAP importer, ``ros2 bag``) read
without being told anything about imurig. Pure encoding: values in, bytes out (the channels that carry them and
when are ``imurig.rig.channels.writer``).

**Frames** (:func:`rig_frames`): one fixed frame ``world`` (the reference frame of the IMUs); each body a frame of
its name, child of its parent body's frame (a root body: of ``world``); each sensor a frame of its id, child of its
body, rotated by the mount ``q_body_sensor``; each traced point a frame of its name, child of its body, at the
point. A name that is already taken (pointers without a rig file name the body after its sensor) gets ``_imu``
(sensor) or ``_point`` (point) appended until it is free; a body called ``world`` moves the world to
``rig_world``. Transforms follow tf2: a transform in a message whose ``header.frame_id`` is the parent and
``child_frame_id`` the child is the pose of the child frame in the parent frame (``T_parent_child``).

**CDR**: XCDR1, little endian (encapsulation ``00 01 00 00``), alignment counted from after those 4 bytes, as
``rclcpp`` and ``mcap_ros2`` write it. Each message kind is a template (the frame id strings are constant per
frame) whose values are written a block of messages at a time with numpy (``_FixedLayout``): ~0.7 µs a message in a
block of hundreds. The tests compare the bytes with ``mcap_ros2``'s own serialiser and decode them with its reader.

**Imu covariances** as the message defines them: all zeros = "covariance unknown" (imurig estimates none);
element 0 set to -1 = "no such estimate" (a sample without accelerometer, a sample the estimator dropped or has
not reached yet: then the orientation is the identity, to be disregarded).
"""
from __future__ import annotations

import math
import struct
from dataclasses import dataclass

import numpy as np

from imurig import quat
from imurig.drivers.recording import ChannelSchema
from imurig.rig.model import Rig

WORLD_FRAME = "world"
CDR_HEADER = b"\x00\x01\x00\x00"        # CDR_LE encapsulation, options 0
#: the magnetometer units a Sample may carry, in tesla per unit; "au" (device-normalised) has no tesla value
TESLA_PER_UNIT = {"uT": 1e-6, "gauss": 1e-4, "T": 1.0, "nT": 1e-9, "mT": 1e-3}

_SEP = "=" * 80
_TIME = "int32 sec\nuint32 nanosec\n"
_HEADER = "builtin_interfaces/Time stamp\nstring frame_id\n"
_VECTOR3 = "float64 x\nfloat64 y\nfloat64 z\n"
_QUATERNION = "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n"


def _msgdef(main: str, *deps: tuple[str, str]) -> bytes:
    """A ``ros2msg`` schema as rosbag2 and Foxglove write it: the message, then each dependency after a rule."""
    parts = [main] + [f"{_SEP}\nMSG: {name}\n{text}" for name, text in deps]
    return "".join(p if p.endswith("\n") else p + "\n" for p in parts).encode()


IMU_SCHEMA = ChannelSchema("sensor_msgs/msg/Imu", "ros2msg", _msgdef(
    "std_msgs/Header header\n"
    "geometry_msgs/Quaternion orientation\nfloat64[9] orientation_covariance\n"
    "geometry_msgs/Vector3 angular_velocity\nfloat64[9] angular_velocity_covariance\n"
    "geometry_msgs/Vector3 linear_acceleration\nfloat64[9] linear_acceleration_covariance\n",
    ("std_msgs/Header", _HEADER), ("builtin_interfaces/Time", _TIME), ("geometry_msgs/Quaternion", _QUATERNION),
    ("geometry_msgs/Vector3", _VECTOR3)))
MAGNETIC_FIELD_SCHEMA = ChannelSchema("sensor_msgs/msg/MagneticField", "ros2msg", _msgdef(
    "std_msgs/Header header\ngeometry_msgs/Vector3 magnetic_field\nfloat64[9] magnetic_field_covariance\n",
    ("std_msgs/Header", _HEADER), ("builtin_interfaces/Time", _TIME), ("geometry_msgs/Vector3", _VECTOR3)))
TF_SCHEMA = ChannelSchema("tf2_msgs/msg/TFMessage", "ros2msg", _msgdef(
    "geometry_msgs/TransformStamped[] transforms\n",
    ("geometry_msgs/TransformStamped", "std_msgs/Header header\nstring child_frame_id\n"
                                       "geometry_msgs/Transform transform\n"),
    ("std_msgs/Header", _HEADER), ("builtin_interfaces/Time", _TIME),
    ("geometry_msgs/Transform", "geometry_msgs/Vector3 translation\ngeometry_msgs/Quaternion rotation\n"),
    ("geometry_msgs/Vector3", _VECTOR3), ("geometry_msgs/Quaternion", _QUATERNION)))


@dataclass(frozen=True)
class StaticTransform:
    """A fixed ``T_parent_child``: ``translation_m`` (3,) in the parent frame, ``q_parent_child`` (4,) wxyz."""

    parent: str
    child: str
    translation_m: np.ndarray
    q_parent_child: np.ndarray


@dataclass(frozen=True)
class RigFrames:
    """The frame tree of a rig (see the module docstring): frame ids by body name, sensor id and point name; each
    body's parent frame; the transforms that never change (sensor mounts, points, bodies rigid to their parent);
    and ``moving``: the bodies driven by a sensor, in tree order, whose transforms change with every pose."""

    world: str
    body: dict[str, str]
    parent: dict[str, str]
    sensor: dict[str, str]
    point: dict[str, str]
    static: tuple[StaticTransform, ...]
    moving: tuple[str, ...]


def rig_frames(rig: Rig, world: str = WORLD_FRAME) -> RigFrames:
    """The frame ids and tree of ``rig`` (see the module docstring for the naming rule)."""
    bodies = {b.name: b.name for b in rig.bodies}
    if world in bodies:
        world = "rig_" + world
    taken = {world, *bodies.values()}

    def free(name: str, suffix: str) -> str:
        while name in taken:
            name += suffix
        taken.add(name)
        return name

    sensor = {b.sensor: free(b.sensor, "_imu") for b in rig.bodies if b.sensor is not None}
    point = {p: free(p, "_point") for b in rig.bodies for p in b.points}
    parent = {b.name: bodies[b.parent] if b.parent is not None else world for b in rig.bodies}
    static: list[StaticTransform] = []
    for b in rig.bodies:
        if b.sensor is None:      # rigid to its parent: the lever arm, no rotation
            static.append(StaticTransform(parent[b.name], b.name, np.asarray(b.lever_arm_m, float), quat.IDENTITY))
    for b in rig.bodies:
        if b.sensor is not None:
            static.append(StaticTransform(b.name, sensor[b.sensor], np.zeros(3), np.asarray(b.q_body_sensor, float)))
        for p, xyz in b.points.items():
            static.append(StaticTransform(b.name, point[p], np.asarray(xyz, float), quat.IDENTITY))
    moving = tuple(b.name for b in rig.bodies if b.sensor is not None)
    return RigFrames(world, bodies, parent, sensor, point, tuple(static), moving)


def _cdr_string(text: str, offset: int) -> bytes:
    """A CDR string at ``offset`` (4-aligned): u32 length with the NUL, bytes, NUL."""
    assert offset % 4 == 0
    data = text.encode() + b"\x00"
    return struct.pack("<I", len(data)) + data


def _pad(offset: int, align: int) -> bytes:
    return bytes(-offset % align)


class _Header:
    """A ``std_msgs/Header`` at a 4-aligned offset: stamp, then the frame id (constant) padded so that what
    follows starts at ``align_after``."""

    def __init__(self, frame_id: str, offset: int, align_after: int) -> None:
        text = _cdr_string(frame_id, offset + 8)
        end = offset + 8 + len(text)
        self.block = text + _pad(end, align_after)
        self.size = 8 + len(self.block)


class _FixedLayout:
    """Messages of one fixed layout built many at a time: a template message (its constant bytes, zeros where the
    values go), then each value column written into all rows at its byte offset with numpy. The bytes are those one
    ``struct`` call per message packs (little endian, no padding but the template's own): a third of its cost for a
    block of a few hundred messages (a recording converted), two thirds for a live frame's ~33 of a 1 kHz sensor."""

    def __init__(self, template: bytes) -> None:
        self._template = np.frombuffer(template, dtype=np.uint8)
        self.size = len(template)

    def rows(self, n: int) -> np.ndarray:
        """``n`` copies of the template, (n, size) uint8, to fill."""
        rows = np.empty((n, self.size), dtype=np.uint8)
        rows[:] = self._template
        return rows

    @staticmethod
    def put(rows: np.ndarray, offset: int, dtype: str, values) -> None:
        """Write ``values`` ((n,) or (n, k) of ``dtype``) into every row from byte ``offset`` on."""
        values = np.asarray(values, dtype=dtype).reshape(len(rows), -1)
        width = values.shape[1] * values.dtype.itemsize
        rows[:, offset:offset + width].view(values.dtype)[:] = values

    @staticmethod
    def put_stamps(rows: np.ndarray, offsets, t_ns: np.ndarray) -> None:
        """A ``builtin_interfaces/Time`` (int32 sec, uint32 nanosec) of ``t_ns`` (ns since the epoch) at each byte
        offset of ``offsets`` in every row."""
        if len(t_ns) and (t_ns.min() < -2**31 * 10**9 or t_ns.max() >= 2**31 * 10**9):
            raise OverflowError("a stamp outside ROS 2's int32 seconds")
        sec = t_ns // 1_000_000_000
        nanosec = t_ns - sec * 1_000_000_000
        for offset in offsets:
            stamps = rows[:, offset:offset + 8].view("<i4")        # (nanosec < 10⁹: the same bits as a uint32)
            stamps[:, 0] = sec
            stamps[:, 1] = nanosec

    def split(self, rows: np.ndarray) -> list[bytes]:
        """The rows as one bytes object per message."""
        data, size = rows.tobytes(), self.size
        return [data[i:i + size] for i in range(0, len(data), size)]


def _finite_rows(values, width: int) -> tuple[np.ndarray, np.ndarray | None]:
    """(N, width) float64 of ``values`` (rows, None for a missing one) and which rows are whole and finite (None:
    every row, known from a finite sum at once)."""
    if not isinstance(values, np.ndarray):
        values = [(math.nan,) * width if v is None else v for v in values]
    out = np.asarray(values, dtype=np.float64).reshape(-1, width)
    if math.isfinite(out.sum()):
        return out, None
    return out, np.isfinite(out).all(axis=1)


class ImuEncoder:
    """``sensor_msgs/msg/Imu`` messages of one sensor frame."""

    def __init__(self, frame_id: str) -> None:
        header = _Header(frame_id, 0, 8)
        self._layout = _FixedLayout(struct.pack(f"<4siI{len(header.block)}s37d", CDR_HEADER, 0, 0, header.block,
                                                *(0.0,) * 37))
        self._floats_at = 12 + len(header.block)

    def encode(self, t_ns: int, q_wxyz, gyro_rad_s, accel_m_s2=None) -> bytes:
        """One message: ``t_ns`` stamp (ns since the epoch), orientation ``q_ref_sensor`` (4,) wxyz or None (no
        estimate), angular velocity (3,) rad/s and linear acceleration (3,) m/s² or None, sensor frame."""
        return self.encode_many([t_ns], [q_wxyz], [gyro_rad_s], [accel_m_s2])[0]

    def encode_many(self, t_ns, q_wxyz, gyro_rad_s, accel_m_s2=None) -> list[bytes]:
        """One message per row: stamps ``t_ns`` (N,) ns since the epoch, ``q_ref_sensor`` (N, 4) wxyz (a row that
        is None or not finite: no estimate), angular velocity (N, 3) rad/s, linear acceleration (N, 3) m/s² or None
        (a row that is None or not finite: none), sensor frame. Arrays or lists of rows."""
        t_ns = np.asarray(t_ns, dtype=np.int64).reshape(-1)
        n = len(t_ns)
        rows = self._layout.rows(n)
        self._layout.put_stamps(rows, (4,), t_ns)
        # the 37 float64 after the header, written in place (the template's are zeros): orientation xyzw and its
        # covariance (9), angular velocity and its (9), linear acceleration and its (9)
        floats = rows[:, self._floats_at:self._floats_at + 37 * 8].view("<f8")
        q, q_ok = _finite_rows(q_wxyz, 4)
        floats[:, 0:3] = q[:, 1:4]
        floats[:, 3] = q[:, 0]
        floats[:, 13:16] = np.asarray(gyro_rad_s, dtype=np.float64).reshape(n, 3)
        if q_ok is not None:
            floats[~q_ok, 0:4] = _NO_ORIENTATION_XYZW
            floats[~q_ok, 4] = -1.0
        if accel_m_s2 is None:
            floats[:, 28] = -1.0
        else:
            a, a_ok = _finite_rows(accel_m_s2, 3)
            floats[:, 25:28] = a
            if a_ok is not None:
                floats[~a_ok, 25:28] = 0.0
                floats[~a_ok, 28] = -1.0
        return self._layout.split(rows)


class MagneticFieldEncoder:
    """``sensor_msgs/msg/MagneticField`` messages of one sensor frame (tesla, covariance unknown)."""

    def __init__(self, frame_id: str) -> None:
        header = _Header(frame_id, 0, 8)
        self._layout = _FixedLayout(struct.pack(f"<4siI{len(header.block)}s12d", CDR_HEADER, 0, 0, header.block,
                                                *(0.0,) * 12))
        self._floats_at = 12 + len(header.block)

    def encode(self, t_ns: int, field_t) -> bytes:
        """One message: ``t_ns`` stamp, magnetic field (3,) in T, sensor frame."""
        return self.encode_many([t_ns], [field_t])[0]

    def encode_many(self, t_ns, field_t) -> list[bytes]:
        """One message per row: stamps ``t_ns`` (N,) ns, magnetic field (N, 3) in T, sensor frame."""
        t_ns = np.asarray(t_ns, dtype=np.int64).reshape(-1)
        rows = self._layout.rows(len(t_ns))
        self._layout.put_stamps(rows, (4,), t_ns)
        self._layout.put(rows, self._floats_at, "<f8", np.asarray(field_t, dtype=np.float64).reshape(-1, 3))
        return self._layout.split(rows)


class TfEncoder:
    """``tf2_msgs/msg/TFMessage`` messages holding the same parent/child pairs every time (their layout is fixed:
    a template message, each pair's stamp and transform written at its offset)."""

    def __init__(self, pairs: list[tuple[str, str]]) -> None:
        template, offset = [struct.pack("<4sI", CDR_HEADER, len(pairs))], 4
        self._offsets = []                                  # per pair: its stamp's and its 7 float64's byte offsets
        for parent, child in pairs:
            stamp_at = offset
            offset += 8                                     # stamp
            block = _cdr_string(parent, offset)
            block += _pad(offset + len(block), 4)
            block += _cdr_string(child, offset + len(block))
            block += _pad(offset + len(block), 8)
            offset += len(block)
            template.append(struct.pack(f"<iI{len(block)}s7d", 0, 0, block, *(0.0,) * 7))
            self._offsets.append((stamp_at, 4 + offset))    # (the struct's offsets count the encapsulation too)
            offset += 56                                    # translation, rotation: 7 float64
        self.pairs = list(pairs)
        self._layout = _FixedLayout(b"".join(template))

    def encode(self, t_ns: int, translations_m, q_wxyz) -> bytes:
        """One message at stamp ``t_ns``: per pair, ``translations_m`` (N, 3) and rotations ``q_wxyz`` (N, 4) of
        the child in the parent frame."""
        return self.encode_many([t_ns], [translations_m], [q_wxyz])[0]

    def encode_many(self, t_ns, translations_m, q_wxyz) -> list[bytes]:
        """One message per stamp of ``t_ns`` (K,) ns: translations (K, N, 3) m and rotations (K, N, 4) wxyz of each
        pair's child in its parent frame."""
        t_ns = np.asarray(t_ns, dtype=np.int64).reshape(-1)
        k = len(t_ns)
        translations = np.asarray(translations_m, dtype=np.float64).reshape(k, len(self.pairs), 3)
        rotations = np.asarray(q_wxyz, dtype=np.float64).reshape(k, len(self.pairs), 4)
        rows = self._layout.rows(k)
        self._layout.put_stamps(rows, [stamp_at + 4 for stamp_at, _ in self._offsets], t_ns)
        for i, (_, floats_at) in enumerate(self._offsets):     # translation xyz, rotation xyzw, in place
            floats = rows[:, floats_at:floats_at + 56].view("<f8")
            floats[:, 0:3] = translations[:, i]
            floats[:, 3:6] = rotations[:, i, 1:4]
            floats[:, 6] = rotations[:, i, 0]
        return self._layout.split(rows)


_NO_ORIENTATION_XYZW = np.array([0.0, 0.0, 0.0, 1.0])


def moving_transforms(rig: Rig, frames: RigFrames, q_ref_body: dict[str, np.ndarray]) -> tuple[np.ndarray,
                                                                                               np.ndarray]:
    """Translations (K, N, 3) m and rotations (K, N, 4) of the ``frames.moving`` bodies in their parent frames,
    from each body's orientation ``q_ref_body`` (K, 4): the lever arm and ``q_parent_child = q_ref_parent⁻¹ ⊗
    q_ref_child`` (a root: its orientation in the world), so that composing them down the tree gives the rig's
    ``T_world_body`` (:meth:`imurig.rig.model.Rig.pose`)."""
    bodies = [rig.body(name) for name in frames.moving]
    k = len(next(iter(q_ref_body.values()))) if q_ref_body else 0
    translations = np.empty((k, len(bodies), 3))
    rotations = np.empty((k, len(bodies), 4))
    for i, b in enumerate(bodies):
        translations[:, i] = b.lever_arm_m
        q = q_ref_body[b.name]
        rotations[:, i] = q if b.parent is None else quat.multiply(quat.conjugate(q_ref_body[b.parent]), q)
    return translations, rotations


__all__ = ["IMU_SCHEMA", "MAGNETIC_FIELD_SCHEMA", "TESLA_PER_UNIT", "TF_SCHEMA", "WORLD_FRAME", "ImuEncoder",
           "MagneticFieldEncoder", "RigFrames", "StaticTransform", "TfEncoder", "moving_transforms", "rig_frames"]


# --- the optical reference (rig.channels.reference_channels): a pose per body, the labelled markers ------------

POSE_STAMPED_SCHEMA = ChannelSchema("geometry_msgs/msg/PoseStamped", "ros2msg", _msgdef(
    "std_msgs/Header header\ngeometry_msgs/Pose pose\n",
    ("std_msgs/Header", _HEADER), ("builtin_interfaces/Time", _TIME),
    ("geometry_msgs/Pose", "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n"),
    ("geometry_msgs/Point", _VECTOR3), ("geometry_msgs/Quaternion", _QUATERNION)))
#: ROS 2's visualization_msgs/Marker (its Foxy-to-Galactic fields, no texture or mesh file): what Foxglove's 3D
#: panel draws
MARKER_ARRAY_SCHEMA = ChannelSchema("visualization_msgs/msg/MarkerArray", "ros2msg", _msgdef(
    "visualization_msgs/Marker[] markers\n",
    ("visualization_msgs/Marker",
     "int32 SPHERE=2\nint32 ADD=0\nint32 DELETE=2\n"
     "std_msgs/Header header\nstring ns\nint32 id\nint32 type\nint32 action\ngeometry_msgs/Pose pose\n"
     "geometry_msgs/Vector3 scale\nstd_msgs/ColorRGBA color\nbuiltin_interfaces/Duration lifetime\n"
     "bool frame_locked\ngeometry_msgs/Point[] points\nstd_msgs/ColorRGBA[] colors\nstring text\n"
     "string mesh_resource\nbool mesh_use_embedded_materials\n"),
    ("std_msgs/Header", _HEADER), ("builtin_interfaces/Time", _TIME),
    ("geometry_msgs/Pose", "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n"),
    ("geometry_msgs/Point", _VECTOR3), ("geometry_msgs/Quaternion", _QUATERNION),
    ("geometry_msgs/Vector3", _VECTOR3), ("std_msgs/ColorRGBA", "float32 r\nfloat32 g\nfloat32 b\nfloat32 a\n"),
    ("builtin_interfaces/Duration", "int32 sec\nuint32 nanosec\n")))
MARKER_SPHERE, MARKER_ADD, MARKER_DELETE = 2, 0, 2


class _CdrWriter:
    """A CDR (XCDR1, little endian) message written field by field: alignment counted from after the
    encapsulation header, as ``_FixedLayout``'s templates count it. For messages of varying length (arrays of
    markers), a few a frame."""

    def __init__(self) -> None:
        self.buf = bytearray()

    def put(self, fmt: str, *values, align: int) -> None:
        self.buf += bytes(-len(self.buf) % align)
        self.buf += struct.pack("<" + fmt, *values)

    def string(self, text: str) -> None:
        data = text.encode() + b"\x00"
        self.put("I", len(data), align=4)
        self.buf += data

    def stamp(self, t_ns: int) -> None:
        sec = t_ns // 1_000_000_000
        self.put("iI", sec, t_ns - sec * 1_000_000_000, align=4)

    def message(self) -> bytes:
        return CDR_HEADER + bytes(self.buf)


class PoseStampedEncoder:
    """``geometry_msgs/msg/PoseStamped`` messages in one frame (``frame_id``: the mocap's lab)."""

    def __init__(self, frame_id: str) -> None:
        self.frame_id = frame_id

    def encode(self, t_ns: int, position_m, q_wxyz) -> bytes:
        """One message: stamp ``t_ns`` (ns since the epoch), ``position_m`` (3,), ``q_wxyz`` (4,) [w, x, y, z]."""
        w = _CdrWriter()
        w.stamp(int(t_ns))
        w.string(self.frame_id)
        p, q = np.asarray(position_m, dtype=np.float64), np.asarray(q_wxyz, dtype=np.float64)
        w.put("7d", p[0], p[1], p[2], q[1], q[2], q[3], q[0], align=8)
        return w.message()


class MarkerArrayEncoder:
    """``visualization_msgs/msg/MarkerArray`` of labelled markers: one sphere per marker (``ns`` its name, ``id``
    its index), added where seen and deleted where not (a gap in the 3D view, never a marker at the origin)."""

    def __init__(self, frame_id: str, diameter_m: float = 0.014, rgba=(1.0, 0.55, 0.0, 1.0)) -> None:
        self.frame_id = frame_id
        self.diameter_m = diameter_m
        self.rgba = tuple(float(c) for c in rgba)

    def encode(self, t_ns: int, names, positions_m) -> bytes:
        """One message: stamp ``t_ns``, marker ``names`` (M,), ``positions_m`` (M, 3) (NaN rows: not seen)."""
        positions = np.asarray(positions_m, dtype=np.float64).reshape(-1, 3)
        w = _CdrWriter()
        w.put("I", len(positions), align=4)
        for i, (name, p) in enumerate(zip(names, positions)):
            seen = bool(np.isfinite(p).all())
            w.stamp(int(t_ns))
            w.string(self.frame_id)
            w.string(name)
            w.put("iii", i, MARKER_SPHERE, MARKER_ADD if seen else MARKER_DELETE, align=4)
            x, y, z = p if seen else (0.0, 0.0, 0.0)
            d = self.diameter_m
            w.put("10d", x, y, z, 0.0, 0.0, 0.0, 1.0, d, d, d, align=8)
            w.put("4f", *self.rgba, align=4)
            w.put("iI?", 0, 0, False, align=4)
            w.put("II", 0, 0, align=4)                      # points[], colors[]: none
            w.string("")
            w.string("")
            w.put("?", False, align=1)
        return w.message()


__all__ += ["MARKER_ARRAY_SCHEMA", "POSE_STAMPED_SCHEMA", "MarkerArrayEncoder", "PoseStampedEncoder"]
