"""One reader thread for several serial ports: the ports of a rig read together, one wake-up per read interval.

A :class:`~imurig.drivers.serial_source.SerialSource` given a ``read_loop`` hands its open port to the loop: the
loop's thread waits on every member's descriptor in one ``select``, reads each that is ready and runs the same
per-read code as a source's own thread (record the read verbatim, decode, queue, tap), then sleeps out the read
interval. Why: a thread that blocks and wakes costs ~40 µs of CPU on a small VM whatever it then does, and each
wake-up also takes the GIL from whoever holds it (the GUI thread drawing). Eight 1 kHz sensors read each by its own
thread every 2 ms make 4000 such wake-ups a second; one loop makes 250 (its interval grows with the ports it
reads, :data:`PORTS_PER_INTERVAL`).

What stays with each source: opening, reconnecting after an unplug (its own thread, which sleeps while the loop
has the port), stopping, and its failures (a source whose decoder or tap raises is failed alone; the others go on).
A port without a POSIX descriptor is read by its own thread as before.
"""
from __future__ import annotations

import os
import select
import threading
import time

#: the least time from one pass over the ports to the next (s): the same as one source's own reads
#: (``serial_source.READ_INTERVAL_S``), for up to PORTS_PER_INTERVAL ports
LOOP_INTERVAL_S = 0.002
#: each further PORTS_PER_INTERVAL ports add LOOP_INTERVAL_S to the pass interval (8 ports: 8 ms, 16: 16 ms). Why: a
#: read costs the same Python (select, read, record, queue) whether it holds one frame or eight, every port is read
#: each pass, and a decoder that reads the frames of a read at once (Xsens: numpy over the read) costs about the
#: same for one frame or eight; eight 1 kHz ports read every 2 ms spent 37 µs of the shared interpreter lock per sample, every 4 ms 29
#: (measured: the capacity bench at 8 sensors), for 1 ms more latency on average; every 8 ms: issue 29's figures.
#: A rig of one or two ports keeps 2 ms (the latency of one sensor: ``cli/bench/view.py``).
PORTS_PER_INTERVAL = 2
#: how long one select waits before the loop checks for silent ports (s)
LOOP_TIMEOUT_S = 0.05


class ReadLoop:
    """The shared reader thread (module docstring). Sources join with :meth:`add` and leave with :meth:`remove`
    (both called by the source); the thread starts with the first member and ends at :meth:`close`."""

    def __init__(self, interval_s: float = LOOP_INTERVAL_S, timeout_s: float = LOOP_TIMEOUT_S) -> None:
        self.interval_s = float(interval_s)
        self.timeout_s = float(timeout_s)
        self.thread_cpu_s = 0.0          # CPU time of the loop's thread (s), set when it ends
        self.passes = 0
        self._members: dict[int, object] = {}     # descriptor -> source
        self._lock = threading.Lock()             # held while a pass serves the members: remove() waits for it
        self._wake_r, self._wake_w = os.pipe()    # add/remove/close interrupt the select
        os.set_blocking(self._wake_r, False)
        self._closed = False
        self._thread: threading.Thread | None = None

    def add(self, source) -> None:
        """Take ``source``'s open port (its ``_fd``) into the loop; the loop hands it back through
        ``source._loop_returned`` when the port is lost or the source fails."""
        with self._lock:
            if self._closed:
                raise RuntimeError("read loop is closed")
            self._members[source._fd] = source
            if self._thread is None:
                self._thread = threading.Thread(target=self._run, name="serial read loop", daemon=True)
                self._thread.start()
        self._wake()

    def remove(self, source) -> None:
        """Stop reading ``source`` (after the pass in progress, if any)."""
        with self._lock:
            for fd, member in list(self._members.items()):
                if member is source:
                    del self._members[fd]
        self._wake()

    def pass_interval_s(self, ports: int) -> float:
        """The least time from one pass to the next (s) while the loop serves ``ports`` ports: ``interval_s`` per
        started :data:`PORTS_PER_INTERVAL` of them."""
        return self.interval_s * max(1, -(-ports // PORTS_PER_INTERVAL))

    @property
    def members(self) -> int:
        with self._lock:
            return len(self._members)

    def close(self) -> None:
        """End the thread (the members' sources are stopped by their owners first)."""
        with self._lock:
            self._closed = True
            thread = self._thread
        self._wake()
        if thread is not None:
            thread.join(timeout=5.0)
        for fd in (self._wake_r, self._wake_w):
            try:
                os.close(fd)
            except OSError:
                pass
        self._wake_r = self._wake_w = -1

    def __enter__(self) -> "ReadLoop":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _wake(self) -> None:
        try:
            os.write(self._wake_w, b"x")
        except (OSError, ValueError):     # closed, or the pipe is full: the select wakes anyway
            pass

    def _run(self) -> None:
        try:
            while True:
                with self._lock:
                    if self._closed:
                        return
                    members = dict(self._members)
                fds = [*members, self._wake_r]
                try:
                    ready = set(select.select(fds, [], [], self.timeout_s if members else None)[0])
                except (OSError, ValueError):      # a descriptor closed meanwhile: its source has left; look again
                    time.sleep(self.interval_s)
                    continue
                now = time.monotonic()
                if self._wake_r in ready:
                    try:
                        os.read(self._wake_r, 4096)
                    except OSError:
                        pass
                with self._lock:
                    for fd, source in members.items():
                        if self._members.get(fd) is not source:
                            continue              # removed meanwhile
                        keep = source._loop_read(now) if fd in ready else source._loop_idle(now)
                        if not keep:
                            del self._members[fd]
                            source._loop_returned.set()
                self.passes += 1
                pause = self.pass_interval_s(len(members)) - (time.monotonic() - now)
                if pause > 0 and members:
                    time.sleep(pause)
        finally:
            self.thread_cpu_s = time.thread_time()
