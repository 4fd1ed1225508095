"""A fake serial device for tests and benchmarks: a pty pair fed with recorded chunks at their recorded times.

The reader opens :attr:`PtyFeeder.port_path` exactly as it would open ``/dev/ttyUSB0`` (real pyserial, real
termios, real ``read()``), while a thread writes the chunks to the master end. :meth:`PtyFeeder.unplug` closes the
master, which makes pyserial raise ``SerialException: device reports readiness to read but returned no data``, like
a pulled USB cable; :meth:`PtyFeeder.replug` opens a new pair. A new pty gets a new ``/dev/pts/N``, so give the
feeder a ``link`` path: it is kept pointing at the current slave (removed while unplugged), like a udev symlink.

The device clock keeps running while unplugged: chunks scheduled during an outage are dropped (a real IMU does not
wait), and :attr:`PtyFeeder.written` lists exactly what reached the port. With ``device_baud`` set, the feeder
looks at the baud rate the reader has set on the line and, when it differs, writes what a UART at that rate would
have received instead (see :func:`uart_resample`), so wrong-baud handling and baud detection can be tested.
"""
from __future__ import annotations

import errno
import fcntl
import os
import struct
import termios
import threading
import time
import tty
from pathlib import Path

import numpy as np

#: termios speed constants -> baud, for the rates a reader may set
_SPEEDS = {getattr(termios, f"B{b}"): b for b in (1200, 2400, 4800, 9600, 19200, 38400, 57600, 115200, 230400,
                                                  460800, 500000, 576000, 921600, 1000000, 1152000, 1500000,
                                                  2000000, 3000000, 4000000) if hasattr(termios, f"B{b}")}


def uart_resample(data: bytes, tx_baud: int, rx_baud: int) -> bytes:
    """The bytes a UART receiving at ``rx_baud`` makes of ``data`` sent back to back at ``tx_baud`` (8N1).

    The line idles high; each byte is a low start bit, 8 data bits LSB first and a high stop bit. The receiver
    waits for a falling edge, samples the middle of each of its own bit times and keeps the byte even on a framing
    error (as Linux does by default). Equal rates return ``data`` unchanged.
    """
    if tx_baud == rx_baud or not data:
        return bytes(data)
    frames = np.frombuffer(bytes(data), dtype=np.uint8)
    bits = np.ones((len(frames), 10), dtype=np.uint8)
    bits[:, 0] = 0
    bits[:, 1:9] = (frames[:, None] >> np.arange(8)) & 1
    line = bits.ravel()
    n_bits = len(line)
    duration = n_bits / tx_baud
    # Falling edges of the line, as times; the receiver can only start a frame at one after its last frame ended.
    level = np.concatenate(([1], line))
    edges = np.flatnonzero((level[:-1] == 1) & (level[1:] == 0)) / tx_baud
    out = bytearray()
    t_free = 0.0
    for t_edge in edges:
        if t_edge < t_free:
            continue
        sample_t = t_edge + (np.arange(1, 10) + 0.5) / rx_baud
        if sample_t[-1] >= duration:
            break
        sampled = line[(sample_t * tx_baud).astype(np.int64)]
        out.append(int(np.dot(sampled[:8], 1 << np.arange(8))))
        t_free = sample_t[-1]           # stop bit sampled: look for the next start bit from here
    return bytes(out)


class PtyFeeder:
    """Write ``chunks`` (``[(t_s, bytes)]``, times from the start) to a pty at ``speed`` × their recorded pace.

    Parameters
    ----------
    chunks : list of (float, bytes)
        Receive time in s from the start of the stream, and the bytes of one write.
    speed : float
        Pace factor (2.0 = twice as fast); ``0`` writes everything as fast as the port takes it.
    link : str or Path, optional
        A symlink kept pointing at the current slave device (a stable path across :meth:`replug`).
    wait_for_reader : bool
        Start the clock (and restart it after a replug) only once another file descriptor has the slave open, plus
        ``settle_s``: plain pyserial flushes the input queue when it opens a port, so bytes written before would be
        lost (imurig's own source keeps them).
    device_baud : int, optional
        The baud the simulated device sends at; reads at another rate get :func:`uart_resample`'s garbage.
    keep_written : bool
        Keep every written chunk in :attr:`written` (tests); False counts :attr:`bytes_written` only (soaks).
    start_at_s : float, optional
        ``time.monotonic()`` at which the first chunk is due (instead of when the thread starts): several feeders
        given the same value play devices that sample on one clock (with ``wait_for_reader=False``).
    """

    def __init__(self, chunks: list[tuple[float, bytes]], speed: float = 1.0, *, link: str | Path | None = None,
                 wait_for_reader: bool = True, settle_s: float = 0.1, device_baud: int | None = None,
                 keep_written: bool = True, start_at_s: float | None = None) -> None:
        self.chunks = list(chunks)
        self.speed = speed
        self.link = Path(link) if link is not None else None
        self.wait_for_reader = wait_for_reader
        self.settle_s = settle_s
        self.device_baud = device_baud
        self.keep_written = keep_written                 # False: count bytes only (long soaks)
        self.start_at_s = start_at_s
        self.bytes_written = 0
        self.written: list[tuple[float, bytes]] = []   # (scheduled t_s, bytes that reached the port)
        self.written_plug: list[int] = []                # which plug-in (1, 2, ...) each written chunk went to
        self.write_times: list[float] = []               # time.monotonic() of each write in ``written``
        self.dropped_chunks = 0                          # scheduled while unplugged
        self.overrun_bytes = 0                           # the port's queue was full (nobody reading)
        self.plug_count = 0
        self._lock = threading.Lock()
        self._plugged = threading.Event()
        self._stop = threading.Event()
        self.done = threading.Event()
        self._thread: threading.Thread | None = None
        self._master = self._slave = -1
        self.slave_name = ""
        self._open_pair()

    # -- the pty pair --------------------------------------------------------------------------------------------
    def _open_pair(self) -> None:
        master, slave = os.openpty()
        tty.setraw(slave)
        tty.setraw(master)
        flags = fcntl.fcntl(master, fcntl.F_GETFL)
        fcntl.fcntl(master, fcntl.F_SETFL, flags | os.O_NONBLOCK)
        self._master, self._slave = master, slave
        self.slave_name = os.ttyname(slave)
        if self.link is not None:
            tmp = self.link.with_name(self.link.name + ".new")
            if tmp.is_symlink() or tmp.exists():
                tmp.unlink()
            os.symlink(self.slave_name, tmp)
            os.replace(tmp, self.link)
        self.plug_count += 1
        self._plugged.set()

    @property
    def port_path(self) -> str:
        """The path a reader opens: the link if there is one, else the slave device."""
        return str(self.link) if self.link is not None else self.slave_name

    def unplug(self, drain_timeout_s: float = 1.0) -> None:
        """Pull the cable: wait (up to ``drain_timeout_s``) for the reader to take what was written, then close the
        master (the reader's next read fails) and remove the link."""
        with self._lock:
            if not self._plugged.is_set():
                return
            # The kernel moves written bytes to the reader's queue a moment later (the tty flip buffer), so the
            # queue must stay empty for a while before the reader has surely taken everything.
            deadline = time.monotonic() + drain_timeout_s
            empty_since = None
            while time.monotonic() < deadline:
                if self._input_queued() > 0:
                    empty_since = None
                elif empty_since is None:
                    empty_since = time.monotonic()
                elif time.monotonic() - empty_since > 0.03:
                    break
                time.sleep(0.002)
            self._plugged.clear()
            if self.link is not None and self.link.is_symlink():
                self.link.unlink()
            os.close(self._master)
            os.close(self._slave)
            self._master = self._slave = -1

    @property
    def plugged(self) -> bool:
        """True while the device is plugged in (False from :meth:`unplug` to :meth:`replug`)."""
        return self._plugged.is_set()

    def replug(self) -> None:
        """Plug a device in again: a new pty pair, the link pointed at it; writing resumes once a reader opens it."""
        with self._lock:
            if not self._plugged.is_set():
                self._open_pair()

    def _input_queued(self) -> int:
        """Bytes written to the master that the reader has not read yet."""
        buf = fcntl.ioctl(self._slave, termios.TIOCINQ, b"\0\0\0\0")
        return struct.unpack("i", buf)[0]

    def reader_attached(self, recheck_s: float = 0.02) -> bool:
        """True if a file descriptor other than the feeder's own has the slave open (this process or any other), and
        still has it ``recheck_s`` later. Why the second look: a child this process forks (``subprocess``, to start
        the reader) holds copies of every descriptor, the slave's too, until it closes them before its ``exec``; a
        scan in that moment found the copy, and a test started its feed ~2 s before the real reader opened the
        port."""
        found = self._slave_holders()
        if not found or recheck_s <= 0:
            return bool(found)
        time.sleep(recheck_s)
        return bool(found & self._slave_holders())

    def _slave_holders(self) -> set[str]:
        """``/proc/PID/fd/N`` paths, other than the feeder's own, that have the slave open."""
        name = self.slave_name
        own = f"/proc/{os.getpid()}/fd/{self._slave}"
        out = set()
        for pid in (p for p in os.listdir("/proc") if p.isdigit()):
            try:
                fds = os.listdir(f"/proc/{pid}/fd")
            except OSError:
                continue
            for fd in fds:
                path = f"/proc/{pid}/fd/{fd}"
                try:
                    if path != own and os.readlink(path) == name:
                        out.add(path)
                except OSError:
                    continue
        return out

    def line_baud(self) -> int | None:
        """The baud rate the reader has set on the line (termios is shared by both ends of the tty)."""
        try:
            return _SPEEDS.get(termios.tcgetattr(self._slave)[4])
        except (termios.error, OSError):
            return None

    # -- the writer thread -----------------------------------------------------------------------------------------
    def start(self) -> "PtyFeeder":
        self._thread = threading.Thread(target=self._run, name=f"pty-feeder {self.port_path}", daemon=True)
        self._thread.start()
        return self

    def _wait_reader(self) -> None:
        while not self._stop.is_set():
            if self._plugged.is_set() and self.reader_attached():
                # A child this process is forking holds a copy of the slave until it execs: only a reader still
                # there after the settle time counts (else the device would start for a command still starting).
                if self._stop.wait(self.settle_s) or self.reader_attached():
                    return
            self._stop.wait(0.005)

    def _run(self) -> None:
        try:
            if self.wait_for_reader:
                self._wait_reader()
            t0 = time.monotonic() if self.start_at_s is None else self.start_at_s
            first_t = self.chunks[0][0] if self.chunks else 0.0
            plug_seen = self.plug_count
            resumed_at = t0
            for t_s, data in self.chunks:
                if self._stop.is_set():
                    return
                due = t0 + (t_s - first_t) / self.speed if self.speed > 0 else t0
                if self.speed > 0:
                    delay = due - time.monotonic()
                    if delay > 0 and self._stop.wait(delay):
                        return
                with self._lock:
                    plugged = self._plugged.is_set()
                    fresh = plugged and self.plug_count != plug_seen
                if fresh and self.wait_for_reader:
                    self._wait_reader()       # a new device: its clock went on while nobody had it open
                    plug_seen = self.plug_count
                    resumed_at = time.monotonic()
                with self._lock:
                    if not self._plugged.is_set() or (self.speed > 0 and due < resumed_at):
                        self.dropped_chunks += 1   # sent while unplugged, or before the port was reopened
                        continue
                    self._write(t_s, data)
        finally:
            self.done.set()

    def _write(self, t_s: float, data: bytes) -> None:
        if self.device_baud is not None:
            line = self.line_baud()
            if line is not None and line != self.device_baud:
                data = uart_resample(data, self.device_baud, line)
        view = memoryview(data)
        sent = 0
        deadline = time.monotonic() + 0.5
        while sent < len(view):
            try:
                sent += os.write(self._master, view[sent:])
            except BlockingIOError:
                if time.monotonic() > deadline:    # nobody is reading: the rest is an overrun
                    break
                time.sleep(0.0005)
            except OSError as exc:
                if exc.errno in (errno.EIO, errno.EBADF):
                    break
                raise
        if sent < len(view):
            self.overrun_bytes += len(view) - sent
        self.bytes_written += sent
        if sent and self.keep_written:
            self.written.append((t_s, bytes(view[:sent])))
            self.written_plug.append(self.plug_count)
            self.write_times.append(time.monotonic())

    def write(self, data: bytes) -> None:
        """Write ``data`` now (from the caller's thread), as the device would; recorded in :attr:`written`."""
        with self._lock:
            if not self._plugged.is_set():
                raise RuntimeError("write() while unplugged")
            self._write(time.monotonic(), data)

    def read_from_reader(self, timeout_s: float = 1.0, size: int = 4096) -> bytes:
        """What the reader wrote to the port (configuration commands), waiting up to ``timeout_s`` for the first
        byte."""
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                return os.read(self._master, size)
            except BlockingIOError:
                if time.monotonic() > deadline:
                    return b""
                time.sleep(0.002)

    def written_segments(self) -> list[list[tuple[float, bytes]]]:
        """:attr:`written`, split by plug-in: what each connection of the reader could have seen."""
        out: dict[int, list[tuple[float, bytes]]] = {}
        for chunk, plug in zip(self.written, self.written_plug):
            out.setdefault(plug, []).append(chunk)
        return [out[k] for k in sorted(out)]

    def written_bytes(self) -> bytes:
        """Everything that reached the port, in order."""
        return b"".join(d for _, d in self.written)

    def close(self) -> None:
        """Stop writing and close the pty (and remove the link)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        with self._lock:
            if self._plugged.is_set():
                self._plugged.clear()
                os.close(self._master)
                os.close(self._slave)
            if self.link is not None and self.link.is_symlink():
                self.link.unlink()

    def __enter__(self) -> "PtyFeeder":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# -- simulated 1 kHz sensors in a separate process (bench and soak) -----------------------------------------------

class SimulatedXsens:
    """Xsens MTData2 frames as an MTi sends them at ``rate_hz``: PacketCounter, SampleTimeFine, RateOfTurn and
    Acceleration (float32). The rates and forces are BROAD trial 07's (real motion), looped, re-stamped on the
    simulated clock; the counter wraps at 2^16 like the device's."""

    def __init__(self, rate_hz: float, gyro_rad_s: np.ndarray, accel_m_s2: np.ndarray) -> None:
        from imurig.drivers.xsens import (XDI_ACCELERATION, XDI_PACKET_COUNTER, XDI_RATE_OF_TURN, XDI_SAMPLE_TIME_FINE,
                                   encode_mtdata2)

        self.rate_hz = rate_hz
        self.ticks_per_sample = round(10_000 / rate_hz)
        self._encode = encode_mtdata2
        self._xdi = (XDI_PACKET_COUNTER, XDI_SAMPLE_TIME_FINE, XDI_RATE_OF_TURN, XDI_ACCELERATION)
        self._gyro = [struct.pack(">3f", *g) for g in gyro_rad_s]
        self._accel = [struct.pack(">3f", *a) for a in accel_m_s2]
        self.sent = 0

    def frames(self, n: int) -> bytes:
        """The next ``n`` frames, concatenated."""
        out = bytearray()
        xc, xt, xg, xa = self._xdi
        for _ in range(n):
            k = self.sent
            i = k % len(self._gyro)
            out += self._encode([(xc, struct.pack(">H", k & 0xFFFF)),
                                 (xt, struct.pack(">I", (k * self.ticks_per_sample) & 0xFFFFFFFF)),
                                 (xg, self._gyro[i]), (xa, self._accel[i])])
            self.sent += 1
        return bytes(out)


def _broad_motion(path: str) -> tuple[np.ndarray, np.ndarray]:
    from imurig.drivers.capture import decode_capture, open_capture
    from imurig.drivers.xsens import XsensDecoder

    samples = decode_capture(open_capture(path), XsensDecoder())[:20000]
    return (np.array([s.gyro_rad_s for s in samples]), np.array([s.accel_m_s2 for s in samples]))


def feed_sensors_process(conn, n_sensors: int, rate_hz: float, seconds: float, write_period_s: float,
                         motion_log: str, transport: str = "pty") -> None:
    """Body of the feeder process: make ``n_sensors`` ptys (``transport`` "udp": UDP senders to loopback ports,
    one datagram per write), send their paths (URLs) on ``conn``, wait for ``("go", t0)`` (``t0`` from
    ``time.monotonic``, one clock for every process: frame k is due at ``t0 + (k + 1) / rate_hz``), write each
    sensor's frames every ``write_period_s`` for ``seconds``, send per-sensor counts (frames sent, bytes overrun),
    and keep the ptys open until ``"close"`` so the reader can take the last bytes."""
    gyro, accel = _broad_motion(motion_log)
    if transport == "udp":
        from imurig.drivers.link_feeder import UdpWriter

        feeders = [UdpWriter() for _ in range(n_sensors)]
    else:
        feeders = [PtyFeeder([], wait_for_reader=False, keep_written=False) for _ in range(n_sensors)]
    sims = [SimulatedXsens(rate_hz, np.roll(gyro, 1000 * i, axis=0), accel) for i in range(n_sensors)]
    # Every frame is made before the start, so that the devices' side costs the shared CPUs only its writes (real
    # devices encode on their own processors): one bytes object per sensor, frames FRAME_BYTES apart.
    n_frames = int(seconds * rate_hz) + 1
    streams = [sim.frames(n_frames) for sim in sims]
    frame_bytes = len(streams[0]) // n_frames
    assert all(len(b) == n_frames * frame_bytes for b in streams), "the simulated frames are not all one length"
    sent = [0] * n_sensors
    conn.send([f.port_path for f in feeders])
    go, t0 = conn.recv()          # ("go", start time): time.monotonic is one clock for every process
    assert go == "go"
    cpu0 = time.process_time()
    end = t0 + seconds
    while True:
        now = time.monotonic()
        due = min(int((min(now, end) - t0) * rate_hz), n_frames)
        for i, feeder in enumerate(feeders):
            if due > sent[i]:
                feeder.write(streams[i][sent[i] * frame_bytes:due * frame_bytes])
                sent[i] = due
        if now >= end:
            break
        time.sleep(max(0.0, write_period_s - (time.monotonic() - now)))
    conn.send({"t0": t0, "sent": sent, "overrun_bytes": [f.overrun_bytes for f in feeders],
               "feeder_cpu_s": time.process_time() - cpu0, "seconds": time.monotonic() - t0})
    conn.recv()
    for f in feeders:
        f.close()
