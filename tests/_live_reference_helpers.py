"""In-process pieces for the live reference's tests: the bundled BROAD trial 07 IMU block and its marker capture
(``replay_logs/broad07_markers.c3d``, starting at the trial's 25 s, i.e. the recording's device time 125 s) as a
:class:`~imurig.drivers.reference.base.ReferenceSource` whose frames arrive on a host clock the test chooses."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from imurig.drivers.reference.base import ReferenceAddress, ReferenceFrame, ReferenceSource, ReferenceStatus

REPLAY_LOGS = Path(__file__).resolve().parents[1] / "replay_logs"
LOG = REPLAY_LOGS / "broad07_xsens.mcap"
C3D = REPLAY_LOGS / "broad07_markers.c3d"
#: the recording's device time of the c3d's first frame (make_broad_markers.py: trial 25 s; device clock 100 s in)
C3D_START_DEVICE_S = 125.0
RIG_TEXT = 'name = "broad07"\n[[body]]\nname = "imu"\nsensor = "imu"\nmarkers = ["C1", "C2", "C3", "C4"]\n'


def imu_block():
    from imurig.drivers.sources import open_replay

    return next(iter(open_replay(str(LOG)).channels.values())).block


def c3d_markers() -> tuple[np.ndarray, np.ndarray, tuple[str, ...]]:
    """``(t_s (N,) from the first frame, positions (N, M, 3) m, names)``; NaN where not seen."""
    import ezc3d

    c = ezc3d.c3d(str(C3D))
    pts = np.asarray(c["data"]["points"][:3], dtype=np.float64).transpose(2, 1, 0) * 1e-3
    rate = float(c["parameters"]["POINT"]["RATE"]["value"][0])
    names = tuple(c["parameters"]["POINT"]["LABELS"]["value"])
    return np.arange(len(pts)) / rate, pts, names


class C3dSource(ReferenceSource):
    """The c3d's frames, handed over by :meth:`release` (the test's clock): ``host_of(t_c3d_s)`` gives each frame's
    host receive time (s). ``hidden``: frame indices not delivered (a stream that stops); ``names``: what the
    'server' says it streams."""

    def __init__(self, host_of, hidden=(), names=None):
        super().__init__(ReferenceAddress("qtm", "test", 1, "qtm://test:1"))
        self.t, self.p, self.marker_names = c3d_markers()
        self.host_of = host_of
        self.hidden = set(hidden)
        self._names = names if names is not None else ((), self.marker_names)
        self.next = 0
        self.pending: list[ReferenceFrame] = []
        self.frames = 0

    def start(self):
        pass

    def stop(self):
        pass

    def release(self, up_to_host_s: float) -> None:
        while self.next < len(self.t) and self.host_of(self.t[self.next]) <= up_to_host_s:
            i = self.next
            self.next += 1
            if i in self.hidden:
                continue
            self.pending.append(ReferenceFrame(i, float(self.t[i]), int(round(self.host_of(self.t[i]) * 1e9)),
                                               marker_names=self.marker_names, marker_position_m=self.p[i]))

    def drain(self):
        out, self.pending = self.pending, []
        self.frames += len(out)
        return out

    @property
    def status(self):
        return ReferenceStatus(self.url, True, self.frames, rate_hz=math.nan)

    @property
    def names(self):
        return self._names
