"""A live optical reference on the host clock: each rig body's mocap orientation, buffered as the frames come,
from which every IMU sample's reference is interpolated (``imurig live --reference``).

Time: a frame's time is the mocap's own capture time put on the host monotonic clock by the lower envelope of
``host receive - mocap time`` (:class:`~imurig.drivers.clockmap.HostClockMap`, the map every serial port's device
clock goes through). The receive time itself jitters with the network and the server's batching (a frame received
late would be taken for a later pose); the mocap clock is even, and its envelope-mapped time is "capture time plus
the smallest transport latency": the same construction as the IMU samples' host times, so the two meet on one
clock up to the difference of the two smallest latencies (which the alignment's clock offset takes up).

Gaps: where the body has no frame (occluded, a dropped frame, nothing yet) the reference is NaN, so the error is a
gap in the ribbon, never zero. An IMU sample newer than the newest frame is given that frame for up to
:data:`HOLD_PERIODS` mocap frame periods (the frame of the same instant may still be on its way), then NaN.

Bodies map by the rig file: ``markers = [...]`` -> labelled markers, the cluster frame from the first three
(:func:`imurig.rig.check.technical_frames.three_marker_frame`, as ``imurig check`` builds it); ``reference =
"NAME"`` -> a streamed 6DOF body.
"""
from __future__ import annotations

import math
from collections import deque

import numpy as np

from imurig import quat
from imurig.drivers.clockmap import HostClockMap
from imurig.errors import InputError
from imurig.rig.check.technical_frames import matrices_to_quat, three_marker_frame

#: a frame is held for an IMU sample newer than it for this many mocap frame periods
HOLD_PERIODS = 2.0
#: two frames further apart than this many periods have a gap between them (dropped frames): no interpolation
GAP_PERIODS = 2.5
#: seconds of reference kept per body
KEEP_S = 120.0
#: the occlusion rate is counted over the last this many frames
OCCLUSION_WINDOW = 100


class BodyTrack:
    """One rig body's reference: which streamed names it reads, and its buffer of mocap times (s) and orientations
    ``q_lab_cluster`` (mocap lab frame; NaN where not seen). ``offset_s`` puts the mocap times on the host clock
    (the stream's current estimate, applied to the whole buffer: a better estimate of one constant, so that a
    new minimum of the receive delay does not tear the time line)."""

    def __init__(self, body: str, markers: tuple[str, ...] | None = None, reference: str | None = None) -> None:
        if (markers is None) == (reference is None):
            raise InputError(f"body {body}: give markers or a reference body name to follow", param="rig")
        self.body = body
        self.markers = tuple(markers) if markers is not None else None
        self.reference = reference
        self._t = np.zeros(1024)                 # mocap times (s), the first ``_n`` rows used
        self._q = np.zeros((1024, 4))
        self._n = 0
        self._arrays: tuple[np.ndarray, np.ndarray] | None = None
        self.seen = deque(maxlen=OCCLUSION_WINDOW)
        self.period_s = math.nan
        self.offset_s = 0.0
        self._index: tuple[tuple, list[int]] | None = None

    @property
    def name(self) -> str:                  # what drivers.reference.mapping reads of a body
        return self.body

    def orientations(self, frames) -> np.ndarray:
        """``q_lab_cluster`` (K, 4) of this body in each of ``frames``
        (:class:`~imurig.drivers.reference.base.ReferenceFrame`; NaN where not seen or not streamed), at once."""
        out = np.full((len(frames), 4), np.nan)
        if not len(frames):
            return out
        if self.markers is not None:
            p = np.full((len(frames), 3, 3), np.nan)
            for k, frame in enumerate(frames):
                names = frame.marker_names
                if self._index is None or self._index[0] != names:
                    self._index = (names, [names.index(m) if m in names else -1 for m in self.markers[:3]])
                idx = self._index[1]
                if min(idx) >= 0:
                    p[k] = np.asarray(frame.marker_position_m, dtype=np.float64)[idx]
            return matrices_to_quat(three_marker_frame(p[:, 0], p[:, 1], p[:, 2]))
        for k, frame in enumerate(frames):
            names = frame.body_names
            if self.reference in names:
                q = np.asarray(frame.q_lab_body, dtype=np.float64)[names.index(self.reference)]
                if np.isfinite(q).all():
                    out[k] = q / np.linalg.norm(q)
        return out

    def orientation(self, frame) -> np.ndarray:
        """``q_lab_cluster`` (4,) of this body in one frame."""
        return self.orientations([frame])[0]

    def set_offset(self, offset_s: float) -> None:
        if offset_s != self.offset_s:
            self.offset_s = float(offset_s)
            self._arrays = None

    def add(self, t_mocap_s, q_lab_cluster) -> None:
        """Append frames: mocap times (K,) s and ``q_lab_cluster`` (K, 4) (one frame: a scalar and (4,)). A frame
        not newer than the newest is out of order and not buffered."""
        t = np.atleast_1d(np.asarray(t_mocap_s, dtype=np.float64))
        q = np.asarray(q_lab_cluster, dtype=np.float64).reshape(-1, 4).copy()
        last = self._t[self._n - 1] if self._n else -math.inf
        newer = t > np.maximum.accumulate(np.r_[last, t[:-1]])
        t, q = t[newer], q[newer]
        if not len(t):
            return
        prev = self._q[self._n - 1] if self._n else None
        for k in range(len(q)):                  # one hemisphere: slerp and rates take the short way
            if np.isfinite(q[k]).all():
                if prev is not None and np.dot(prev, q[k]) < 0:
                    q[k] = -q[k]
                prev = q[k]
        if self._n + len(t) > len(self._t):
            keep = int(np.searchsorted(self._t[:self._n], t[-1] - KEEP_S))     # drop what is older than KEEP_S
            self._t[:self._n - keep] = self._t[keep:self._n]
            self._q[:self._n - keep] = self._q[keep:self._n]
            self._n -= keep
            if self._n + len(t) > len(self._t):
                cap = 2 * (self._n + len(t))
                self._t = np.resize(self._t, cap)
                self._q = np.resize(self._q, (cap, 4))
        self._t[self._n:self._n + len(t)] = t
        self._q[self._n:self._n + len(t)] = q
        self._n += len(t)
        self.seen.extend(np.isfinite(q).all(axis=1).tolist())
        self._arrays = None
        if self._n > 8 and (self._n % 64 < len(t) or math.isnan(self.period_s)):
            self.period_s = float(np.median(np.diff(self._t[max(0, self._n - 64):self._n])))

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """``(t_s (N,) host clock, q_lab_cluster (N, 4))`` of the buffer."""
        if self._arrays is None:
            self._arrays = (self._t[:self._n] + self.offset_s, self._q[:self._n])
        return self._arrays

    @property
    def occluded(self) -> float:
        """The fraction of the last :data:`OCCLUSION_WINDOW` frames without this body (NaN before any)."""
        return 1.0 - sum(self.seen) / len(self.seen) if self.seen else math.nan

    def q_at(self, t_host_s: np.ndarray) -> np.ndarray:
        """``q_lab_cluster`` (M, 4) at host times (M,) s: slerp between the two frames about each time, the newest
        held for :data:`HOLD_PERIODS` periods; NaN where a neighbour is NaN, across a gap of more than
        :data:`GAP_PERIODS` periods, before the first frame and past the hold."""
        t_dst = np.asarray(t_host_s, dtype=np.float64)
        out = np.full((len(t_dst), 4), np.nan)
        t, q = self.arrays()
        if len(t) < 2 or not math.isfinite(self.period_s):
            return out
        hold = HOLD_PERIODS * self.period_s
        k = np.searchsorted(t, t_dst, side="right") - 1           # the frame at or before each time
        held = (k == len(t) - 1) & (t_dst - t[-1] <= hold)
        out[held] = q[-1]
        inside = (k >= 0) & (k < len(t) - 1)
        if inside.any():
            ki = k[inside]
            t0, t1 = t[ki], t[ki + 1]
            ok = (t1 - t0) <= GAP_PERIODS * self.period_s
            s = ((t_dst[inside] - t0) / (t1 - t0))[:, None]
            q0, q1 = q[ki], q[ki + 1]
            d = quat.normalize(quat.multiply(quat.conjugate(q0), q1))
            w = np.clip(d[:, :1], -1.0, 1.0)
            v = d[:, 1:]
            half = np.arctan2(np.linalg.norm(v, axis=1, keepdims=True), w)       # half angle
            with np.errstate(invalid="ignore", divide="ignore"):
                axis = np.where(half > 1e-12, v / np.sin(half), 0.0)
            step = np.hstack([np.cos(s * half), axis * np.sin(s * half)])
            qi = quat.multiply(q0, step)
            qi[~ok] = np.nan
            out[inside] = qi
        return out


class ReferenceStream:
    """A :class:`~imurig.drivers.reference.base.ReferenceSource` drained into one :class:`BodyTrack` per rig body
    that has a reference (``tracks``: body name -> track). :meth:`update` is called once per view frame."""

    def __init__(self, source, tracks: dict[str, BodyTrack]) -> None:
        self.source = source
        self.tracks = tracks
        self.clock = HostClockMap()
        self.latest = None                 # the newest frame drained
        self.frames = 0
        self.late = 0                      # frames not newer than the newest (dropped here too)
        self._checked = False
        self._last_mocap = -math.inf

    @classmethod
    def for_rig(cls, source, rig) -> "ReferenceStream":
        """Tracks for every body of ``rig`` with ``markers`` or ``reference``; an :class:`InputError` when none."""
        tracks = {b.name: BodyTrack(b.name, b.markers, b.reference) for b in rig.bodies
                  if b.markers is not None or b.reference is not None}
        if not tracks:
            raise InputError(f"--reference {source.url}: the rig file names no body's reference; give a body "
                             f"markers = [\"A\", \"B\", \"C\"] (labelled markers) or reference = \"NAME\" (a streamed "
                             f"rigid body)", param="rig")
        return cls(source, tracks)

    def check_names(self) -> None:
        """Once the server has said what it streams: each track reads the streamed names its rig body maps to
        (:func:`imurig.drivers.reference.mapping.map_bodies`: exact, behind a ``Subject:`` prefix, or ignoring
        case); an :class:`InputError` naming the body and listing the streamed names when one is not streamed."""
        if self._checked:
            return
        bodies, markers = self.source.names
        if not bodies and not markers:
            return
        from imurig.drivers.reference.mapping import map_bodies

        self._checked = True
        mapped = map_bodies(self.tracks.values(), tuple(bodies), tuple(markers), self.source.url)
        for name, m in mapped.items():
            track = self.tracks[name]
            if m.kind == "markers":
                track.markers = m.names
            else:
                track.reference = m.names[0]
            track._index = None

    def update(self) -> list:
        """Drain the source into the tracks; returns every frame drained (for a recording: the late ones too)."""
        frames = self.source.drain()
        if frames or not self._checked:
            self.check_names()
        taken = []
        for frame in frames:
            if frame.mocap_time_s <= self._last_mocap:
                self.late += 1
                continue
            self._last_mocap = frame.mocap_time_s
            self.clock.update(frame.mocap_time_s, frame.host_time_ns * 1e-9)
            taken.append(frame)
        n = len(taken)
        if n:
            self.latest = taken[-1]
            t = np.array([f.mocap_time_s for f in taken])
            for track in self.tracks.values():
                track.add(t, track.orientations(taken))
        self.frames += n
        if n:
            for track in self.tracks.values():
                track.set_offset(self.clock.offset_s)
        return frames
