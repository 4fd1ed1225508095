"""What the fake mocap servers replay and when: a C3D's labelled markers and the 6DOF body of their technical
frame (``imurig.rig.check.technical_frames``), frame by frame on a real-time schedule with the faults a test asks
for (start offset or a scheduled start, slower than real time, dropped frames, pairs sent out of order, a pause).

Test and bench code, not the product's.
"""
from __future__ import annotations

import abc
import argparse
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from imurig.rig.check.markers import read_c3d
from imurig.rig.check.technical_frames import fit_cluster

REPO = Path(__file__).resolve().parents[2]
C3D = REPO / "replay_logs" / "broad07_markers.c3d"
BODY = "broad07"


@dataclass(frozen=True)
class ReplayData:
    """``t_s`` (N,) the capture's own times; ``marker_names`` (M,), ``marker_position_m`` (N, M, 3);
    one body ``body_name``: ``body_position_m`` (N, 3) and ``q_lab_body`` (N, 4), NaN where not fitted."""

    t_s: np.ndarray
    marker_names: tuple[str, ...]
    marker_position_m: np.ndarray
    body_name: str
    body_position_m: np.ndarray
    q_lab_body: np.ndarray

    @property
    def dt_s(self) -> float:
        return float(np.median(np.diff(self.t_s)))


def load_replay(c3d: str | Path = C3D, body: str = BODY) -> ReplayData:
    """The C3D's markers and the technical frame of all of them as the body ``body``."""
    data = read_c3d(c3d)
    fit = fit_cluster(data.positions_m)
    return ReplayData(data.t_s, data.names, data.positions_m, body, fit.origin_m, fit.q_lab_cluster)


@dataclass(frozen=True)
class Due:
    """One frame to send: ``index`` into the data, its ``frame_number`` (from 1) and ``mocap_time_s``."""

    index: int
    frame_number: int
    mocap_time_s: float


class Schedule:
    """When each frame is due, on ``time.monotonic_ns()``.

    Parameters
    ----------
    start_offset_s : replay from the first frame at or after this capture time (s).
    start_at_ns : monotonic time (ns) the first replayed frame is due (default: now + ``start_delay_s``); before
        it the server streams nothing (a capture not started).
    speed : frames are sent at ``speed`` × real time (0.5: half the rate; their mocap times are unchanged).
    drop_every : every ``drop_every``-th frame is never sent (a gap in the frame numbers); 0: none.
    swap_every : every ``swap_every`` frames, a pair is sent in reverse order; 0: none.
    loop : start over at the end (frame numbers and times go on increasing); else the replay ends.
    """

    def __init__(self, data: ReplayData, *, start_offset_s: float = 0.0, start_at_ns: int | None = None,
                 start_delay_s: float = 0.0, speed: float = 1.0, drop_every: int = 0, swap_every: int = 0,
                 loop: bool = False) -> None:
        self.data = data
        self.first = int(np.searchsorted(data.t_s, start_offset_s - 1e-9))
        self.t0_ns = start_at_ns if start_at_ns is not None else time.monotonic_ns() + int(start_delay_s * 1e9)
        self.speed = speed
        self.drop_every = drop_every
        self.swap_every = swap_every
        self.loop = loop
        self._n = len(data.t_s) - self.first
        self._period_s = float(data.t_s[-1] - data.t_s[self.first]) + data.dt_s
        self._lock = threading.Lock()
        self._paused_at: int | None = None

    def pause(self) -> None:
        """Stop sending: the frames due while paused are skipped (a gap when it resumes)."""
        with self._lock:
            self._paused_at = self._paused_at or time.monotonic_ns()

    def resume(self) -> None:
        with self._lock:
            self._paused_at = None

    @property
    def paused(self) -> bool:
        return self._paused_at is not None

    def started(self, now_ns: int) -> bool:
        return now_ns >= self.t0_ns

    def position(self, now_ns: int) -> int:
        """How many frames are due by ``now_ns`` (``-1`` before the start); at most all of them when not looping."""
        if now_ns < self.t0_ns:
            return -1
        elapsed_s = (now_ns - self.t0_ns) * 1e-9 * self.speed
        whole, rest = divmod(elapsed_s, self._period_s)
        j = int(whole) * self._n + int(np.searchsorted(self.data.t_s[self.first:] - self.data.t_s[self.first],
                                                      rest + 1e-9, side="right"))
        return j if self.loop else min(j, self._n)

    @property
    def ended(self) -> bool:
        return not self.loop and self.position(time.monotonic_ns()) >= self._n

    def due_time_ns(self, j: int) -> int:
        whole, k = divmod(j, self._n)
        t = whole * self._period_s + float(self.data.t_s[self.first + k] - self.data.t_s[self.first])
        return self.t0_ns + int(t / self.speed * 1e9)

    def frame(self, j: int) -> Due:
        whole, k = divmod(j, self._n)
        i = self.first + k
        return Due(i, self.first + j + 1, float(self.data.t_s[i]) + whole * self._period_s)

    def take(self, cursor: int, now_ns: int) -> tuple[list[Due], int]:
        """The frames to send now from ``cursor`` (the next position of this client; -1: just connected) and the
        new cursor. A client that connects gets the frames from then on; paused: skipped."""
        due = self.position(now_ns)
        if due < 0:
            return [], cursor
        if cursor < 0:
            cursor = max(due - 1, 0)
        if self.paused:
            return [], due
        js = [j for j in range(cursor, due) if not (self.drop_every and j % self.drop_every == self.drop_every - 1)]
        if self.swap_every:
            last = js[-1] if js else None
            if last is not None and last % self.swap_every == self.swap_every - 2:
                js, due = js[:-1], last            # hold the first of a pair until its partner is due
            for a in range(len(js) - 1):
                if js[a] % self.swap_every == self.swap_every - 2 and js[a + 1] == js[a] + 1:
                    js[a], js[a + 1] = js[a + 1], js[a]
        return [self.frame(j) for j in js], due

    def wait_s(self, cursor: int, now_ns: int) -> float:
        """Seconds until the frame after ``cursor`` is due (capped for responsiveness)."""
        if now_ns < self.t0_ns:
            return min((self.t0_ns - now_ns) * 1e-9, 0.05)
        return max(0.0, min((self.due_time_ns(max(cursor, 0)) - now_ns) * 1e-9, 0.05))


def add_schedule_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--start-offset", type=float, default=0.0, help="replay from this capture time, s")
    parser.add_argument("--start-delay", type=float, default=0.0, help="stream nothing for this long, s")
    parser.add_argument("--start-at-ns", type=int, default=None, help="monotonic ns the first frame is due")
    parser.add_argument("--speed", type=float, default=1.0, help="× real time (0.5: half the rate)")
    parser.add_argument("--drop-every", type=int, default=0, help="never send every N-th frame")
    parser.add_argument("--swap-every", type=int, default=0, help="send a pair out of order every N frames")
    parser.add_argument("--loop", action="store_true", help="start over at the end")


def schedule_options(args: argparse.Namespace) -> dict:
    return dict(start_offset_s=args.start_offset, start_delay_s=args.start_delay, start_at_ns=args.start_at_ns,
                speed=args.speed, drop_every=args.drop_every, swap_every=args.swap_every, loop=args.loop)


class ReplayServer(abc.ABC):
    """What both fake servers share: the C3D's replay (``data``) on a :class:`Schedule` made at :meth:`start`, the
    host and port (0: a free one, :attr:`port` once open), their URL (``SCHEME://host:port``), pause and resume, a
    context manager and the threads to join. A subclass sets ``SCHEME`` and ``start`` opens its socket and threads
    after calling ``super().start()``."""

    SCHEME = ""

    def __init__(self, c3d: str | Path = C3D, *, host: str = "127.0.0.1", port: int = 0, body: str = BODY,
                 data: ReplayData | None = None, **schedule) -> None:
        self.data = data if data is not None else load_replay(c3d, body)
        self.host = host
        self._want_port = port
        self._schedule_options = schedule
        self.schedule: Schedule | None = None
        self.port = 0
        self._lock = threading.Lock()
        self._stopped = threading.Event()
        self._threads: list[threading.Thread] = []
        self.connections = 0
        self.sent = 0

    @property
    def url(self) -> str:
        return f"{self.SCHEME}://{self.host}:{self.port}"

    def start(self):
        self.schedule = Schedule(self.data, **self._schedule_options)
        return self

    def _spawn(self, target, *args) -> None:
        t = threading.Thread(target=target, args=args, daemon=True)
        t.start()
        self._threads.append(t)

    def _join(self) -> None:
        self._stopped.set()
        for t in self._threads:
            t.join(timeout=2.0)

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    @abc.abstractmethod
    def stop(self) -> None:
        """End the threads and close the sockets (each server closes its own)."""

    def pause(self) -> None:
        self.schedule.pause()

    def resume(self) -> None:
        self.schedule.resume()


def serve_main(server_cls, description: str, body_help: str, argv: list[str] | None = None) -> int:
    """A fake server as a process: options (the C3D, host, port, body name, :class:`Schedule`'s), its URL printed
    on the first line, served until interrupted or killed."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--c3d", default=str(C3D))
    parser.add_argument("--host", default="127.0.0.1")
    parser.add_argument("--port", type=int, default=0, help="0: a free port (printed)")
    parser.add_argument("--body", default=BODY, help=body_help)
    add_schedule_options(parser)
    args = parser.parse_args(argv)
    server = server_cls(args.c3d, host=args.host, port=args.port, body=args.body, **schedule_options(args)).start()
    print(server.url, flush=True)
    try:
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        pass
    finally:
        server.stop()
    return 0
