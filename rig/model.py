"""The rig model: a tree of bodies, each driven by one IMU, with lever arms, sensor mounts and points of interest.

A rig file is TOML (read with ``tomllib``)::

    name = "arm"                        # optional

    [[body]]
    name = "upper_arm"                  # required, unique
    sensor = "imu0"                     # sensor id (Sample.sensor_id); optional on a child (rigid to its parent)
    lever_arm_m = [0.0, 0.0, 0.0]       # joint position in the parent's body frame, m (root: in the world)
    mount = "x->y, y->-x"               # axis remap sensor->body, or q_body_sensor = [w, x, y, z]
    points = { elbow = [0.3, 0.0, 0.0] }   # m, in this body's frame; names unique over the rig
    markers = ["UA1", "UA2", "UA3"]     # optional: its marker cluster in a C3D/TRC/CSV reference (3 or more)
    pose = [1.0, 0.0, 0.0, 0.0]         # optional: q_ref_body in the static calibration pose (N-/T-pose)
    sensor_position_m = [0.1, 0.0, 0.02]   # optional: where the sensor sits in this body's frame, m

    [[body]]
    name = "forearm"
    parent = "upper_arm"
    sensor = "imu1"
    lever_arm_m = [0.3, 0.0, 0.0]
    points = { wrist = [0.25, 0.0, 0.0] }
    reference = "FA"                    # or: quaternion columns FA_qw, FA_qx, FA_qy, FA_qz of a reference CSV
    angles = "zxy"                      # joint angles of this body relative to its parent: intrinsic Cardan
    #                                     ("zx": two degrees of freedom, the third angle held at 0)
    # hinge = true                      # ... or one flexion angle about hinge_axis (default [0, 0, 1])
    heading = "joint"                   # optional: what holds its heading: "joint", "mag" or "free"

Mount remap syntax: comma-separated terms ``S->B`` where ``S`` is a sensor axis ``x``, ``y`` or ``z`` and ``B`` a
body axis with an optional sign (``x``, ``-x``, ``+y`` …): "the sensor's S axis points along the body's B axis",
i.e. ``R_body_sensor · e_S = ±e_B``. Give two or three terms; a missing third follows from right-handedness. The
axes must form a right-handed frame (a mirror is refused). ``q_body_sensor`` is the same mount as a unit
quaternion (scalar first). With neither, the sensor frame is the body frame.

Poses: each sensor gives ``q_ref_sensor``; body orientation ``q_ref_body = q_ref_sensor ⊗ q_body_sensor⁻¹``. Walking
the tree as a matrix stack, ``T_world_child = T_world_parent · T_parent_joint · R(q_parent_child)`` with
``T_parent_joint`` the translation by the child's lever arm and ``q_parent_child = q_ref_parent⁻¹ ⊗ q_ref_child``
(both IMU orientations are relative to the same reference). A root body's joint is at ``lever_arm_m`` in the world.

The check of a rig (``rig.check.rig_check``) reads each body's reference: ``markers`` (a cluster in a marker file; the
technical frame from the first three, all of them in the fit) or ``reference`` (the quaternion columns
``NAME_qw … NAME_qz`` of a reference CSV). Joint angles (``rig.joints``) of a child relative to its parent:
``angles`` an intrinsic Cardan sequence of three distinct axes (ISB style, e.g. ``"zxy"``: flexion about z first),
or ``hinge = true``: one angle about ``hinge_axis`` (a unit vector, the same in both bodies' frames; default z).
``pose`` is the body's orientation in the rig's static calibration pose (``Body.q_ref_body_pose``), which
``imurig calibrate`` and a tare read.

Heading (``heading``, :mod:`imurig.rig.estimate.joint_heading`): with a 6D estimator (no magnetometer) each
sensor's heading drifts on its own; ``"joint"`` holds a child's heading to its parent's by the joint (a hinge whose
``hinge_axis`` the file gives, or a ball joint when both bodies give ``sensor_position_m``), ``"mag"`` takes it from
the sensor's magnetometer (9D), ``"free"`` leaves the sensor's own. Without the key: ``"joint"`` where the joint
can hold it, else the sensor's magnetometer when it streams one, else its own.

Limits (:data:`LIMITS`, docs/rig.md): a rig is at most 1 MB of UTF-8 TOML, :data:`MAX_BODIES` bodies,
:data:`MAX_POINTS` points, :data:`MAX_MARKERS` markers a body, lengths within ±:data:`MAX_LENGTH_M` m; beyond
them a file is refused in one line (no real rig comes near; the poses it would ask for take gigabytes).
"""
from __future__ import annotations

import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from imurig import quat
from imurig.errors import InputError
from imurig.rig.estimate.joint_heading import HEADING_MODES
from imurig.rig.estimate.sensor_calibration import SensorCalibration, calibration_from_table
from imurig.rig.paths import pose_matrices, transform_point, translation

BODY_KEYS = ("name", "parent", "sensor", "lever_arm_m", "mount", "q_body_sensor", "points", "markers", "reference",
             "angles", "hinge", "hinge_axis", "pose", "heading", "sensor_position_m")
TOP_KEYS = ("name", "description", "body", "sensor")
_AXES = {"x": 0, "y": 1, "z": 2}

# Limits no real rig reaches (a full-body suit has 16-23 bodies, a rig file a few kB): beyond them a file is a
# mistake or an attack, and the poses it asks for would take gigabytes (every body is an (N, 4, 4) pose series).
MAX_RIG_BYTES = 1_000_000          # the rig file's text
MAX_BODIES = 256
MAX_POINTS = 1024                  # points of interest over the whole rig
MAX_MARKERS = 64                   # markers of one body's cluster
MAX_LENGTH_M = 1000.0              # |lever arm| and |point| components, m
LIMITS = (f"at most {MAX_RIG_BYTES / 1e6:g} MB of text, {MAX_BODIES} bodies, {MAX_POINTS} points, "
          f"{MAX_MARKERS} markers a body, lengths within ±{MAX_LENGTH_M:g} m")
_TERM = re.compile(r"^\s*([xyz])\s*->\s*([+-]?)\s*([xyz])\s*$")


@dataclass(frozen=True)
class Body:
    """One rigid body: ``lever_arm_m`` (3,) joint in the parent frame, ``q_body_sensor`` (4,) the mount,
    ``points`` name -> (3,) m in this body's frame. ``sensor`` None = rigidly attached to the parent.

    The rest is optional: ``markers`` (its cluster's marker names, the first three define the cluster frame) or
    ``reference`` (the name of its quaternion columns in a reference CSV); ``angles`` (an intrinsic Cardan sequence
    like ``"zxy"``) or ``hinge`` with ``hinge_axis`` (3,) unit, for the joint to its parent; ``q_ref_body_pose``
    (4,) the body's orientation in the static calibration pose (identity by default; ``pose_given`` when the rig
    file states it: the gyro estimator of its sensor then starts with the body in that pose); ``heading`` and
    ``sensor_position_m`` for the joint heading (module docstring)."""

    name: str
    parent: str | None
    sensor: str | None
    lever_arm_m: np.ndarray
    q_body_sensor: np.ndarray
    points: dict[str, np.ndarray] = field(default_factory=dict)
    markers: tuple[str, ...] | None = None
    reference: str | None = None
    angles: str | None = None
    hinge: bool = False
    hinge_axis: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))
    q_ref_body_pose: np.ndarray = field(default_factory=lambda: quat.IDENTITY.copy())
    pose_given: bool = False
    #: whether the rig file gives ``hinge_axis`` (a joint heading needs a known axis, not the default)
    hinge_axis_given: bool = False
    #: the rig file's ``heading`` (one of :data:`imurig.rig.estimate.joint_heading.HEADING_MODES`), None: not given
    heading: str | None = None
    #: where the sensor sits in the body frame (3,) m, None: not given (a ball joint's heading needs it)
    sensor_position_m: np.ndarray | None = None

    @property
    def has_angles(self) -> bool:
        """Whether the joint to the parent has an angle convention (``angles`` or ``hinge``)."""
        return self.parent is not None and (self.angles is not None or self.hinge)


@dataclass(frozen=True)
class Rig:
    """Bodies in tree order (every parent before its children)."""

    bodies: tuple[Body, ...]
    name: str = ""
    #: sensor id -> its intrinsic calibration (``[sensor.ID]`` tables of the rig file; a sensor without one is
    #: not in it): :mod:`imurig.rig.estimate.sensor_calibration`
    calibrations: dict[str, SensorCalibration] = field(default_factory=dict)

    @property
    def sensors(self) -> tuple[str, ...]:
        """Sensor ids of the bodies that have one, in tree order."""
        return tuple(b.sensor for b in self.bodies if b.sensor is not None)

    def body(self, name: str) -> Body:
        """The body called ``name`` (KeyError if none)."""
        for b in self.bodies:
            if b.name == name:
                return b
        raise KeyError(name)

    def _orientations(self, q_ref_sensor) -> dict[str, np.ndarray]:
        if not isinstance(q_ref_sensor, dict):
            if len(self.sensors) != 1:
                raise InputError(f"rig {self.name!r} has {len(self.sensors)} sensors; give one orientation series "
                                 f"per sensor id ({', '.join(self.sensors)})")
            q_ref_sensor = {self.sensors[0]: q_ref_sensor}
        missing = [s for s in self.sensors if s not in q_ref_sensor]
        if missing:
            raise InputError(f"rig {self.name!r}: no orientations for sensor(s) {', '.join(missing)}; "
                             f"got {', '.join(map(str, q_ref_sensor)) or 'none'}")
        series = {s: np.asarray(q_ref_sensor[s], dtype=np.float64).reshape(-1, 4) for s in self.sensors}
        lengths = {s: len(q) for s, q in series.items()}
        if len(set(lengths.values())) > 1:
            raise InputError(f"rig {self.name!r}: orientation series differ in length {lengths}; resample them to "
                             f"common times first")
        return series

    def world_poses(self, q_ref_sensor: dict[str, np.ndarray] | np.ndarray) -> dict[str, np.ndarray]:
        """Per body, ``T_world_body`` (N, 4, 4) from ``q_ref_sensor`` (N, 4) per sensor id (or one array when the
        rig has one sensor). The reference frame of the IMUs is the world frame here."""
        return self.pose(q_ref_sensor)[1]

    def pose(self, q_ref_sensor: dict[str, np.ndarray] | np.ndarray) -> tuple[dict[str, np.ndarray],
                                                                              dict[str, np.ndarray]]:
        """Per body, its orientation ``q_ref_body`` (N, 4) and its pose ``T_world_body`` (N, 4, 4) (see
        :meth:`world_poses`)."""
        series = self._orientations(q_ref_sensor)
        n = len(next(iter(series.values()))) if series else 0
        bodies = self.bodies
        if not bodies:
            return {}, {}
        # every body at once (a live frame poses a few rows of many bodies: one numpy call per stage, not one per
        # body), each row with the same arithmetic as body by body: q_ref_body = q_ref_sensor ⊗ q_body_sensor*;
        # T_world_body = T_world_parent · translation(lever arm) · pose(q_parent_child), down the tree by depth
        index = {b.name: i for i, b in enumerate(bodies)}
        sensed = [i for i, b in enumerate(bodies) if b.sensor is not None]
        mounts = quat.conjugate(np.stack([bodies[i].q_body_sensor for i in sensed]))[:, None, :] if sensed else None
        if len(sensed) == len(bodies):          # every body has its sensor (a pointers rig): no copy into place
            q_all = quat.multiply(np.stack([series[b.sensor] for b in bodies]), mounts)
        else:
            q_all = np.empty((len(bodies), n, 4))
            if sensed:
                q_all[sensed] = quat.multiply(np.stack([series[bodies[i].sensor] for i in sensed]), mounts)
            for i, b in enumerate(bodies):
                if b.sensor is None:
                    q_all[i] = q_all[index[b.parent]] if b.parent is not None else quat.IDENTITY
        children = [i for i, b in enumerate(bodies) if b.parent is not None]
        if children:
            rot = q_all.copy()                  # roots: q_ref_body; children: q_parent_child
            parents = [index[bodies[i].parent] for i in children]
            rot[children] = quat.multiply(quat.conjugate(q_all[parents]), q_all[children])
        else:
            rot = q_all
        mats = pose_matrices(rot.reshape(-1, 4)).reshape(len(bodies), n, 4, 4)
        depth: list[int] = []
        for b in bodies:
            depth.append(0 if b.parent is None else depth[index[b.parent]] + 1)
        roots = [i for i, k in enumerate(depth) if k == 0]
        levers = np.stack([np.asarray(b.lever_arm_m, dtype=np.float64).reshape(3) for b in bodies])
        shifts = (np.stack([translation(lever) for lever in levers])[:, None] if len(roots) < len(bodies)
                  else None)                                                             # (B, 1, 4, 4)
        out = mats                  # each level's poses written over its matrices, parents before children
        for d in range(max(depth) + 1):
            at = roots if d == 0 else [i for i, k in enumerate(depth) if k == d]
            if d > 0:
                up = [index[bodies[i].parent] for i in at]
                out[at] = out[up] @ shifts[at] @ mats[at]
            elif np.isfinite(mats if len(roots) == len(bodies) else mats[roots]).all():
                # translation(lever) · [R 0; 0 1] is [R lever; 0 1], written in place: the product's exact value
                # but for the sign of a zero (a non-finite matrix takes the product, whose NaN spreads as before)
                if len(roots) == len(bodies):
                    out[:, :, :3, 3] = levers[:, None, :]
                else:
                    out[roots, :, :3, 3] = levers[roots][:, None, :]
            else:
                out[roots] = np.stack([translation(levers[i]) for i in roots])[:, None] @ mats[roots]
        return ({b.name: q_all[i] for i, b in enumerate(bodies)}, {b.name: out[i] for i, b in enumerate(bodies)})

    def traced_paths(self, q_ref_sensor: dict[str, np.ndarray] | np.ndarray | None = None, *,
                     poses: dict[str, np.ndarray] | None = None) -> dict[str, np.ndarray]:
        """World positions (N, 3) m of every point of interest, by point name (from orientations or poses)."""
        if poses is None:
            if q_ref_sensor is None:
                raise ValueError("traced_paths needs q_ref_sensor or poses")
            poses = self.world_poses(q_ref_sensor)
        return {name: transform_point(poses[b.name], p) for b in self.bodies for name, p in b.points.items()}


def default_rig(sensor_id: str = "imu") -> Rig:
    """One body driven by one sensor (frames equal), one point ``tip`` at body x = 1 m: a unit pointer."""
    return Rig((Body("body", None, sensor_id, np.zeros(3), quat.IDENTITY.copy(),
                     {"tip": np.array([1.0, 0.0, 0.0])}),), name="default")


def pointers_rig(sensor_ids) -> Rig:
    """One unit pointer per sensor, all pivoting at the origin: body ``SENSOR`` with point ``SENSOR_tip`` at body x
    = 1 m (several sensors seen side by side when there is no rig file)."""
    return Rig(tuple(Body(s, None, s, np.zeros(3), quat.IDENTITY.copy(), {f"{s}_tip": np.array([1.0, 0.0, 0.0])})
                     for s in sensor_ids), name="pointers")


def parse_mount(text: str) -> np.ndarray:
    """``q_body_sensor`` of an axis remap like ``"x->-y, y->x"`` (see the module docstring); ValueError if bad."""
    terms = [t for t in text.split(",") if t.strip()]
    columns: dict[int, np.ndarray] = {}
    for term in terms:
        m = _TERM.match(term)
        if not m:
            raise ValueError(f"term {term.strip()!r} is not S->B (S in x,y,z; B in x,y,z with optional sign)")
        s, sign, b = _AXES[m.group(1)], -1.0 if m.group(2) == "-" else 1.0, _AXES[m.group(3)]
        if s in columns:
            raise ValueError(f"sensor axis {m.group(1)} is mapped twice")
        columns[s] = sign * np.eye(3)[b]
    if len(columns) < 2:
        raise ValueError("give at least two terms, e.g. \"x->y, y->-x\"")
    if len(columns) == 2:
        missing = ({0, 1, 2} - set(columns)).pop()
        i, j = (missing + 1) % 3, (missing + 2) % 3
        columns[missing] = np.cross(columns[i], columns[j])
    r = np.column_stack([columns[0], columns[1], columns[2]])
    det = np.linalg.det(r)
    if not np.isclose(det, 1.0):
        raise ValueError("the body axes are repeated or form a left-handed (mirrored) frame"
                         if np.isclose(det, -1.0) else "two sensor axes map onto the same body axis")
    return quat.from_matrix(r)


class _Lines:
    """Line numbers of keys in the TOML text (tomllib gives none): ``[[body]]`` tables in order, keys in them."""

    def __init__(self, text: str) -> None:
        self.lines = text.splitlines()
        self.tables: list[int] = [i for i, line in enumerate(self.lines) if re.match(r"^\s*\[\[\s*body\s*\]\]", line)]

    def body(self, index: int, key: str | None = None) -> int:
        if index >= len(self.tables):   # inline array of tables: fall back to the key anywhere
            return self.top(key or "body")
        start = self.tables[index]
        end = next((i for i in range(start + 1, len(self.lines)) if re.match(r"^\s*\[", self.lines[i])),
                   len(self.lines))
        if key is not None:
            for i in range(start + 1, end):
                if re.match(rf"^\s*{re.escape(key)}\s*=", self.lines[i]):
                    return i + 1
        return start + 1

    def sensor_table(self, sensor_id: str) -> int:
        """The line of the ``[sensor.ID]`` header (1 when not found, e.g. an inline table)."""
        for i, line in enumerate(self.lines):
            if re.match(rf"^\s*\[\s*sensor\s*\.\s*\"?{re.escape(sensor_id)}\"?\s*\]", line):
                return i + 1
        return 1

    def top(self, key: str) -> int:
        for i, line in enumerate(self.lines):
            if re.match(rf"^\s*{re.escape(key)}\s*=", line) or re.match(rf"^\s*\[\[?\s*{re.escape(key)}", line):
                return i + 1
        return 1


def _vector(value, n: int, limit: float = np.inf) -> np.ndarray | None:
    """``n`` finite numbers within ±``limit`` as an array, else None."""
    if not isinstance(value, list) or len(value) != n:
        return None
    if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
        return None
    arr = np.array(value, dtype=np.float64)
    return arr if np.isfinite(arr).all() and (np.abs(arr) <= limit).all() else None


def _reference_keys(b: dict, i: int, where: str, lines: "_Lines", fail) -> dict:
    """The optional keys of a body table: reference (markers/reference), joint angles (angles/hinge), pose."""
    out: dict = {}
    if "markers" in b and "reference" in b:
        fail(lines.body(i, "reference"), f"{where}: give either 'markers' or 'reference', not both")
    if "markers" in b:
        m = b["markers"]
        if (not isinstance(m, list) or not 3 <= len(m) <= MAX_MARKERS or not all(isinstance(x, str) and x for x in m)
                or len(set(m)) != len(m)):
            shown = repr(m) if len(repr(m)) <= 80 else repr(m)[:77] + "..."
            fail(lines.body(i, "markers"), f"{where}: key 'markers' must be 3 to {MAX_MARKERS} distinct marker "
                                           f"names, e.g. [\"A1\", \"A2\", \"A3\"], got {shown}")
        out["markers"] = tuple(m)
    if "reference" in b:
        if not isinstance(b["reference"], str) or not re.fullmatch(r"[A-Za-z0-9_.-]+", b["reference"]):
            fail(lines.body(i, "reference"), f"{where}: key 'reference' must be the name of its quaternion columns "
                                             f"(NAME_qw, NAME_qx, NAME_qy, NAME_qz), got {b['reference']!r}")
        out["reference"] = b["reference"]
    if ("angles" in b or "hinge" in b or "hinge_axis" in b) and b.get("parent") is None:
        key = next(k for k in ("angles", "hinge", "hinge_axis") if k in b)
        fail(lines.body(i, key), f"{where}: key {key!r} describes the joint to a parent; a root body has none")
    if "angles" in b and b.get("hinge"):
        fail(lines.body(i, "hinge"), f"{where}: give either 'angles' or 'hinge = true', not both")
    if "angles" in b:
        seq = b["angles"]
        if (not isinstance(seq, str) or len(seq) not in (2, 3) or set(seq.lower()) - set("xyz")
                or len(set(seq.lower())) != len(seq)):
            fail(lines.body(i, "angles"), f"{where}: key 'angles' must be an intrinsic Cardan sequence of three "
                                          f"distinct axes, e.g. \"zxy\", or two for a joint of two degrees of "
                                          f"freedom, e.g. \"zx\", got {seq!r}")
        out["angles"] = seq.lower()
    if "hinge" in b:
        if not isinstance(b["hinge"], bool):
            fail(lines.body(i, "hinge"), f"{where}: key 'hinge' must be true or false, got {b['hinge']!r}")
        out["hinge"] = b["hinge"]
    if "hinge_axis" in b:
        axis = _vector(b["hinge_axis"], 3, MAX_LENGTH_M)    # 1e300 would overflow the norm
        if axis is None or np.linalg.norm(axis) < 1e-9:
            fail(lines.body(i, "hinge_axis"), f"{where}: key 'hinge_axis' must be 3 numbers (a direction in the "
                                              f"body frame), e.g. [0, 0, 1], got {b['hinge_axis']!r}")
        out["hinge_axis"] = axis / np.linalg.norm(axis)
        out["hinge_axis_given"] = True
    if "heading" in b:
        if b["heading"] not in HEADING_MODES:
            fail(lines.body(i, "heading"), f"{where}: key 'heading' must be one of "
                                           f"{', '.join(repr(m) for m in HEADING_MODES)}, got {_shown(b['heading'])}")
        if b["heading"] == "joint" and b.get("parent") is None:
            fail(lines.body(i, "heading"), f"{where}: heading = \"joint\" holds a body to its parent; a root body "
                                           f"has none (give \"mag\" or \"free\")")
        out["heading"] = b["heading"]
    if "sensor_position_m" in b:
        pos = _vector(b["sensor_position_m"], 3, MAX_LENGTH_M)
        if pos is None:
            fail(lines.body(i, "sensor_position_m"), f"{where}: key 'sensor_position_m' must be 3 numbers in m "
                                                     f"within ±{MAX_LENGTH_M:g} m (where the sensor sits in the "
                                                     f"body frame), got {_shown(b['sensor_position_m'])}")
        if b.get("sensor") is None:
            fail(lines.body(i, "sensor_position_m"), f"{where}: key 'sensor_position_m' places the body's sensor; "
                                                     f"this body has no 'sensor'")
        out["sensor_position_m"] = pos
    if "pose" in b:
        q = _vector(b["pose"], 4)
        if q is None or not np.isclose(np.linalg.norm(q), 1.0, atol=1e-3):
            fail(lines.body(i, "pose"), f"{where}: key 'pose' must be a unit quaternion [w, x, y, z] (the body's "
                                        f"orientation in the calibration pose), got {b['pose']!r}")
        out["q_ref_body_pose"] = quat.normalize(q)
        out["pose_given"] = True
    return out


def load_rig(path: str | Path) -> Rig:
    """Read and validate a rig TOML file; :class:`InputError` names the file, line, key and what is expected."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such rig file")
    try:
        size = path.stat().st_size
        if size > MAX_RIG_BYTES:
            raise InputError(f"{path}: rig file of {size} bytes; a rig file is at most {MAX_RIG_BYTES} bytes "
                             f"({LIMITS})")
        raw = path.read_bytes()
    except OSError as exc:
        raise InputError(f"{path}: cannot read the rig file ({exc.strerror or exc})") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InputError(f"{path}: not a text (UTF-8) rig file (byte {exc.start} cannot be decoded); a rig file "
                         f"is TOML, see docs/rig.md") from None
    return rig_from_text(text, str(path))


def rig_from_text(text: str, source: str = "<rig>") -> Rig:
    """Parse and validate the TOML text of a rig (a file's, or the one a recording's metadata carries);
    :class:`InputError` names ``source`` and what is wrong, also for text beyond the limits (:data:`LIMITS`)."""
    if len(text) > MAX_RIG_BYTES:
        raise InputError(f"{source}: rig text of {len(text)} characters; a rig file is at most {MAX_RIG_BYTES} "
                         f"bytes ({LIMITS})")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{source}: not valid TOML: {exc}") from None
    except RecursionError:
        # tomllib parses nested arrays and tables by recursion: thousands of levels exhaust the stack
        raise InputError(f"{source}: arrays or tables nested too deeply to be a rig file (a rig nests at most "
                         f"three levels; see docs/rig.md)") from None
    return rig_from_dict(data, text, source)


def rig_from_dict(data: dict, text: str = "", source: str = "<rig>") -> Rig:
    """Validate parsed TOML (``text`` is only used for line numbers in the errors)."""
    lines = _Lines(text)

    def fail(line: int, message: str):
        raise InputError(f"{source}:{line}: {message}")

    for key in data:
        if key not in TOP_KEYS:
            fail(lines.top(key), f"unknown key {key!r}; expected {', '.join(TOP_KEYS)}")
    raw = data.get("body")
    if not isinstance(raw, list) or not raw or not all(isinstance(b, dict) for b in raw):
        fail(lines.top("body"), "expected at least one [[body]] table with name, sensor, lever_arm_m, points")
    if len(raw) > MAX_BODIES:
        fail(lines.top("body"), f"{len(raw)} bodies; a rig has at most {MAX_BODIES} ({LIMITS})")
    for key in ("name", "description"):
        if key in data and not isinstance(data[key], str):
            fail(lines.top(key), f"top-level key {key!r} must be a string, e.g. {key} = \"arm\", "
                                 f"got {data[key]!r}")
    bodies: list[Body] = []
    names: dict[str, int] = {}
    sensors: dict[str, str] = {}
    point_owner: dict[str, str] = {}
    for i, b in enumerate(raw):
        where = f"body[{i}]"
        for key in b:
            if key not in BODY_KEYS:
                fail(lines.body(i, key), f"{where}: unknown key {key!r}; expected one of {', '.join(BODY_KEYS)}")
        name = b.get("name")
        if not isinstance(name, str) or not name:
            fail(lines.body(i, "name"), f"{where}: key 'name' is required, a non-empty string")
        where = f"body {name!r}"
        if name in names:
            fail(lines.body(i, "name"), f"{where}: name used twice (first in body[{names[name]}])")
        names[name] = i
        parent = b.get("parent")
        if parent is not None and not isinstance(parent, str):
            fail(lines.body(i, "parent"), f"{where}: key 'parent' must be the name of another body")
        sensor = b.get("sensor")
        if sensor is not None:
            if not isinstance(sensor, str) or not sensor:
                fail(lines.body(i, "sensor"), f"{where}: key 'sensor' must be a sensor id string, e.g. \"imu0\"")
            if sensor in sensors:
                fail(lines.body(i, "sensor"), f"{where}: sensor {sensor!r} already drives body {sensors[sensor]!r}")
            sensors[sensor] = name
        elif parent is None:
            fail(lines.body(i, "name"), f"{where}: a root body (no 'parent') needs key 'sensor'")
        lever = _vector(b.get("lever_arm_m", [0.0, 0.0, 0.0]), 3, MAX_LENGTH_M)
        if lever is None:
            fail(lines.body(i, "lever_arm_m"), f"{where}: key 'lever_arm_m' must be 3 numbers in m within "
                                               f"±{MAX_LENGTH_M:g} m, e.g. [0.3, 0.0, 0.0], "
                                               f"got {_shown(b.get('lever_arm_m'))}")
        if "mount" in b and "q_body_sensor" in b:
            fail(lines.body(i, "q_body_sensor"), f"{where}: give either 'mount' or 'q_body_sensor', not both")
        q_bs = quat.IDENTITY.copy()
        if "mount" in b:
            if not isinstance(b["mount"], str):
                fail(lines.body(i, "mount"), f"{where}: key 'mount' must be a string like \"x->-y, y->x\"")
            try:
                q_bs = parse_mount(b["mount"])
            except ValueError as exc:
                fail(lines.body(i, "mount"), f"{where}: key 'mount' {b['mount']!r}: {exc}")
        if "q_body_sensor" in b:
            q = _vector(b["q_body_sensor"], 4)
            if q is None or not np.isclose(np.linalg.norm(q), 1.0, atol=1e-6):
                fail(lines.body(i, "q_body_sensor"), f"{where}: key 'q_body_sensor' must be a unit quaternion "
                                                     f"[w, x, y, z], got {b['q_body_sensor']!r}")
            q_bs = quat.normalize(q)
        points_raw = b.get("points", {})
        if not isinstance(points_raw, dict):
            fail(lines.body(i, "points"), f"{where}: key 'points' must be a table name = [x, y, z] in m")
        points = {}
        if len(point_owner) + len(points_raw) > MAX_POINTS:
            fail(lines.body(i, "points"), f"{where}: {len(point_owner) + len(points_raw)} points so far; a rig has "
                                          f"at most {MAX_POINTS} ({LIMITS})")
        for pname, value in points_raw.items():
            p = _vector(value, 3, MAX_LENGTH_M)
            if p is None:
                fail(lines.body(i, "points"), f"{where}: point {pname!r} must be 3 numbers in m within "
                                              f"±{MAX_LENGTH_M:g} m, got {_shown(value)}")
            if pname in point_owner:
                fail(lines.body(i, "points"), f"{where}: point name {pname!r} is already used by body "
                                              f"{point_owner[pname]!r}")
            point_owner[pname] = name
            points[pname] = p
        extra = _reference_keys(b, i, where, lines, fail)
        bodies.append(Body(name, parent, sensor, lever, q_bs, points, **extra))
    # the tree: parents exist, no cycles; order parents first
    by_name = {b.name: b for b in bodies}
    for i, b in enumerate(bodies):
        if b.parent is not None and b.parent not in by_name:
            fail(lines.body(i, "parent"), f"body {b.name!r}: parent {b.parent!r} is not a body of this rig "
                                          f"({', '.join(by_name)})")
    # parents first, level by level in file order (roots, then their children, ...), as a stable sort by depth:
    # each body's depth found once by walking up to a body of known depth (linear in the number of bodies). A walk
    # that comes back to a body on its own path is a cycle of parents.
    depth: dict[str, int] = {}
    for b in bodies:
        path: list[str] = []
        on_path: set[str] = set()
        name = b.name
        while name not in depth:
            if name in on_path:
                fail(lines.body(names[name], "parent"), f"body {name!r}: the parents form a cycle; a rig is a tree")
            path.append(name)
            on_path.add(name)
            parent = by_name[name].parent
            if parent is None:
                depth[name] = 0
                path.pop()
                break
            name = parent
        for level, child in enumerate(reversed(path), start=depth[name] + 1):
            depth[child] = level
    ordered = sorted(bodies, key=lambda b: depth[b.name])
    calibrations = {}
    tables = data.get("sensor", {})
    if not isinstance(tables, dict):
        fail(lines.top("sensor"), "'sensor' must hold one [sensor.ID] table per calibrated sensor")
    for sensor_id, table in tables.items():
        if sensor_id not in sensors:
            fail(lines.sensor_table(sensor_id), f"[sensor.{sensor_id}]: no body has sensor {sensor_id!r} (the rig's sensors: "
                                      f"{', '.join(sensors) or 'none'})")
        try:
            calibrations[sensor_id] = calibration_from_table(table, f"[sensor.{sensor_id}]")
        except InputError as exc:
            fail(lines.sensor_table(sensor_id), str(exc))
    return Rig(tuple(ordered), name=data.get("name", ""), calibrations=calibrations)


def _shown(value) -> str:
    """``repr(value)``, cut to 80 characters for a message."""
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return repr(float(value))


def dump_rig(rig: Rig, header: str = "") -> str:
    """The TOML text of ``rig`` (every key it holds, mounts as ``q_body_sensor``), which :func:`load_rig` reads
    back to the same rig; ``header`` lines go first as comments."""
    out = [f"# {line}" if line else "#" for line in header.splitlines()]
    if rig.name:
        out.append(f"name = {_toml_value(rig.name)}")
    for b in rig.bodies:
        out += ["", "[[body]]", f"name = {_toml_value(b.name)}"]
        if b.parent is not None:
            out.append(f"parent = {_toml_value(b.parent)}")
        if b.sensor is not None:
            out.append(f"sensor = {_toml_value(b.sensor)}")
        out.append(f"lever_arm_m = {_toml_value(b.lever_arm_m)}")
        if b.sensor is not None:
            out.append(f"q_body_sensor = {_toml_value(quat.normalize(b.q_body_sensor))}")
        if b.points:
            out.append("points = { " + ", ".join(f"{_toml_value(k) if not re.fullmatch(r'[A-Za-z0-9_-]+', k) else k}"
                                                 f" = {_toml_value(v)}" for k, v in b.points.items()) + " }")
        if b.markers is not None:
            out.append(f"markers = {_toml_value(list(b.markers))}")
        if b.reference is not None:
            out.append(f"reference = {_toml_value(b.reference)}")
        if b.angles is not None:
            out.append(f"angles = {_toml_value(b.angles)}")
        if b.hinge:
            out.append("hinge = true")
            out.append(f"hinge_axis = {_toml_value(b.hinge_axis)}")
        if b.pose_given or not np.allclose(b.q_ref_body_pose, quat.IDENTITY):
            out.append(f"pose = {_toml_value(b.q_ref_body_pose)}")
        if b.heading is not None:
            out.append(f"heading = {_toml_value(b.heading)}")
        if b.sensor_position_m is not None:
            out.append(f"sensor_position_m = {_toml_value(b.sensor_position_m)}")
    for sensor_id, calibration in rig.calibrations.items():
        table = calibration.to_table()
        if table:
            key = sensor_id if re.fullmatch(r"[A-Za-z0-9_-]+", sensor_id) else _toml_value(sensor_id)
            out += ["", f"[sensor.{key}]"] + [f"{k} = {_toml_value(v)}" for k, v in table.items()]
    return "\n".join(out) + "\n"
