"""The live source: a reader thread owns one port, taps the recorder and feeds a decoder.

The port is a serial device, or a link URL (``tcp://HOST:PORT``, ``udp://[HOST]:PORT``, ``ble://ADDRESS``:
:mod:`imurig.drivers.links`). A link is read the same way: each of its chunks (a TCP read, a datagram, a BLE
notification) is one read, recorded verbatim with its receive time and fed to the same decoder; it has no baud,
and "reconnect" opens the same address again with the same back-off.

Modelled on pyserial's ``serial.threaded.ReaderThread``: the thread reads ``read(max(1, in_waiting))`` (never
``readline``), stamps each read with ``time.monotonic()``, writes it verbatim to the recorder (one raw message per
read) and feeds the protocol decoder; samples go into a bounded queue whose overflow is counted (a decoder that reads runs of frames at once, as
the Xsens one does, queues each run as one block: :meth:`SerialSource.drain_block` hands them to the rig stream
without a :class:`Sample` per frame; :meth:`SerialSource.drain` still gives samples). Port errors and
protocol garbage are kept apart: the decoder counts garbage and resynchronises; a port error (unplug) closes the
port, records an event, backs off (0.5 s → 5 s, doubling), finds the device again (same path, or the same USB
serial number) and reopens it, then marks the next sample with ``FLAG_GAP_BEFORE`` and emits a ``gap`` event.

The source contains its failures. A decoder or a ``tap`` that raises is a bug, not an unplug: it ends in one
``error`` event, a status that says what raised (``connected=False``, ``failure`` and ``last_error``), the port
closed and the thread ended, with no reconnect. A recorder that fails (disk full, file removed: the
:class:`~imurig.drivers.recording.RecordingWriter` keeps its first error) only stops the recording: one
``recording_stopped`` event and ``recording_error`` in the status, while the source goes on reading, decoding and
queueing.

Recording can be paused and resumed (:meth:`SerialSource.pause_recording`, :meth:`SerialSource.resume_recording`):
while paused the reads and samples are not written (the source still reads, decodes and queues them), events still
are, and a ``record_paused`` and a ``record_resumed`` event say where the hole in the recording is. The writer knows
nothing of it.

The GUI (or the ``record`` command) calls :meth:`SerialSource.drain` and :meth:`SerialSource.drain_events` once
per frame and reads :attr:`SerialSource.status`, a snapshot
:class:`~imurig.drivers.source_status.SourceStatus`.
"""
from __future__ import annotations

import errno
import functools
import math
import os
import select
import threading
import time
from collections import deque
from dataclasses import dataclass, field, replace

from imurig.drivers.clockmap import HostClockMap
from imurig.drivers.decoder import Decoder
from imurig.drivers.links.address import is_link, parse_link
from imurig.drivers.ports import PortInfo, default_sensor_id, existing_port_names, find_port_by_serial, port_info
from imurig.drivers.protocols import PROTOCOLS, make_decoder
from imurig.drivers.sample import FLAG_GAP_BEFORE, Sample, SampleBlock, SampleParts
from imurig.drivers.source_status import SourceStatus
from imurig.errors import InputError

#: Rates tried by baud auto-detection, most common for IMUs first.
COMMON_BAUDS = (115200, 921600, 460800, 230400, 2000000, 57600, 38400, 19200, 9600)
READ_TIMEOUT_S = 0.05
#: the least time from one read to the next (s). Each read costs the reader thread a wake-up (~60 µs of CPU on a
#: 2-core VM, whatever it holds); a 1 kHz device read as soon as each frame arrives makes 1000 of them a second, a
#: 2 ms gap halves that for ≤ 2 ms more latency. A slower device (≥ 2 ms between frames) is read as before.
READ_INTERVAL_S = 0.002
#: the most one read takes from the port (s: 1.4 s of a 460800-baud line)
READ_MAX_BYTES = 65536
BACKOFF_INITIAL_S = 0.5
BACKOFF_MAX_S = 5.0
STALE_AFTER_S = 1.0
#: After this many bytes with no valid frame at all, the source reports a probable wrong baud rate.
NO_FRAMES_AFTER_BYTES = 4096

DIALOUT_HINT = "add yourself to the dialout group (sudo usermod -aG dialout $USER, then log in again)"


@dataclass(frozen=True)
class SourceEvent:
    """Something that happened to the port: ``kind`` is open, close, error, reconnect, gap, stale, resumed,
    no_frames, overflow, rate_change (a host-clocked stream's rate moved: ``from_hz``, ``to_hz``),
    recording_stopped, record_paused or record_resumed; ``t_s`` is host monotonic time (s); ``fields`` are the details,
    JSON-able (an error from inside the source has ``origin``: decoder, tap or reader)."""

    kind: str
    t_s: float
    text: str
    fields: dict = field(default_factory=dict)


class _Fault(Exception):
    """A decoder, a tap or the reader itself raised inside the source: ``origin`` names which, the text says what
    (the cause is chained). Ends the reader thread; never leaves the source."""

    def __init__(self, origin: str, text: str) -> None:
        super().__init__(text)
        self.origin = origin


def open_error(port: str, exc: Exception, baud: int | None = None) -> InputError:
    """Turn a failure to open ``port`` into an :class:`InputError` that says what to do."""
    code = getattr(exc, "errno", None)
    if code == errno.ENOENT or code == errno.ENODEV or code == errno.ENXIO:
        names = existing_port_names()
        have = ", ".join(names) if names else "none found"
        return InputError(f"{port}: no such serial port (ports on this machine: {have}); "
                          f"check the cable, or run 'imurig devices'")
    if code in (errno.EACCES, errno.EPERM):
        return InputError(f"{port}: permission denied; {DIALOUT_HINT}")
    if code in (errno.EAGAIN, errno.EWOULDBLOCK, errno.EBUSY):
        return InputError(f"{port}: port is busy (another process holds it open); close the other program "
                          f"(check with 'fuser {port}') and try again")
    if code == errno.EINVAL and baud is not None:
        return InputError(f"{port}: the port refused baud {baud}; give a baud it supports", param="baud")
    return InputError(f"{port}: cannot open ({exc})")


@functools.cache
def _serial_class():
    """pyserial's ``Serial``, except that opening a POSIX port keeps what the kernel already holds for it.

    pyserial's ``open()`` ends with ``tcflush(TCIFLUSH)``: bytes the device sent between our ``open()`` and that
    flush (and, after a replug, everything queued since the device came back) would vanish from the stream and
    from the recording without a trace. The decoders resynchronise on any stale partial frame, so keeping those
    bytes costs nothing and loses nothing. ``reset_input_buffer()`` called later still flushes.
    """
    import serial

    base = serial.Serial
    if not hasattr(base, "_reset_input_buffer"):      # not the POSIX implementation: nothing to change
        return base

    class KeepInputSerial(base):
        _opening = False

        def open(self):
            self._opening = True
            try:
                super().open()
            finally:
                self._opening = False

        def _reset_input_buffer(self):
            if not self._opening:
                super()._reset_input_buffer()

    return KeepInputSerial


def _open_serial(port: str, baud: int | None, exclusive: bool, timeout_s: float):
    """The open port: pyserial's for a device path, a :class:`~imurig.drivers.links.base.Link` for a link URL."""
    if is_link(port):
        from imurig.drivers.links.open import open_link

        return open_link(port)
    import serial

    try:
        return _serial_class()(port, baud, timeout=timeout_s, exclusive=exclusive)
    except (serial.SerialException, OSError, ValueError) as exc:
        raise open_error(port, exc, baud) from exc


@dataclass(frozen=True)
class BaudDetection:
    """What :func:`detect_baud` found: the best ``baud`` (None if no rate gave valid frames), its ``protocol``,
    and the valid frames seen at each rate tried."""

    port: str
    baud: int | None
    protocol: str
    frames_by_baud: dict[int, int]
    bytes_by_baud: dict[int, int]
    note: str


def _count_frames(data: bytes, protocol: str | None) -> tuple[str, int, bool]:
    """(protocol, valid frames, clear match) for the newest bytes of ``data``: ``drivers.detect.detect_protocol``
    when the protocol is None/"auto", else the named decoder (a clear match: frames cover at least half of the
    bytes). The newest, because the first read after opening may bring what the port queued before, at the line
    settings it had then (garbage at another rate)."""
    from imurig.drivers.detect import DETECT_MAX_BYTES, detect_protocol

    data = data[-DETECT_MAX_BYTES:]
    if protocol in (None, "auto"):
        found = detect_protocol(data)
        return (found.protocol or ""), int(found.frames), found.protocol is not None
    decoder = make_decoder(protocol)
    decoder.feed(data, 0.0)
    st = decoder.stats
    covered = st.bytes_in - st.bytes_skipped
    return protocol, st.frames, st.frames >= 3 and covered * 2 >= len(data)


def detect_baud(port: str, protocol: str | None = None, rates: tuple[int, ...] = COMMON_BAUDS,
                listen_s: float = 0.3, exclusive: bool = True, min_frames: int = 2) -> BaudDetection:
    """Open ``port`` at each rate in turn, listen ``listen_s`` s, and pick the rate whose bytes hold the most valid
    frames (of ``protocol``, or of any known protocol when None/"auto", via ``drivers.detect``). Stops at the first
    rate with a clear match. Raises :class:`InputError` if the port cannot be opened. The port is closed after
    (:class:`SerialSource` keeps it open instead, with the bytes read: see :func:`_detect_baud`)."""
    found, ser, _ = _detect_baud(port, protocol, rates, listen_s, exclusive, min_frames)
    if ser is not None:
        ser.close()
    return found


def _listen(ser, seconds: float) -> list[tuple[float, bytes]]:
    """The reads of an open port for ``seconds``: ``[(receive time s, bytes)]``, as the reader stamps them."""
    reads: list[tuple[float, bytes]] = []
    end = time.monotonic() + seconds
    if hasattr(ser, "read_chunks"):          # a link: its chunks, with their own receive times
        while (left := end - time.monotonic()) > 0:
            if select.select([ser.fileno()], [], [], min(left, READ_TIMEOUT_S))[0]:
                reads += ser.read_chunks()
        return reads
    while time.monotonic() < end:
        data = ser.read(max(1, ser.in_waiting))
        if data:
            reads.append((time.monotonic(), data))
    return reads


def _detect_baud(port: str, protocol: str | None, rates: tuple[int, ...] = COMMON_BAUDS, listen_s: float = 0.3,
                 exclusive: bool = True, min_frames: int = 2, opened: list | None = None):
    """:func:`detect_baud`, returning also the port still open at the rate found when it was the last one tried
    (else None: the caller opens it again) and the reads made at the rate found (``[(receive time, bytes)]``):
    the first bytes of the recording, not to be thrown away. Port errors while listening propagate."""
    frames_by_baud: dict[int, int] = {}
    bytes_by_baud: dict[int, int] = {}
    protocols: dict[int, str] = {}
    reads_by_baud: dict[int, list[tuple[float, bytes]]] = {}
    ser = None
    for baud in rates:
        if ser is not None:
            ser.close()
        ser = _open_serial(port, baud, exclusive, READ_TIMEOUT_S)
        if opened is not None:
            opened.append(baud)
        try:
            reads = _listen(ser, listen_s)
        except BaseException:
            ser.close()
            raise
        data = b"".join(d for _, d in reads)
        found, frames, clear = _count_frames(data, protocol)
        frames_by_baud[baud], bytes_by_baud[baud], protocols[baud] = frames, len(data), found
        reads_by_baud[baud] = reads
        if clear:
            break
    last = baud
    best = max(frames_by_baud, key=lambda b: frames_by_baud[b])
    if frames_by_baud[best] < min_frames or not protocols[best]:
        ser.close()
        tried = ", ".join(f"{b}: {n} bytes" for b, n in bytes_by_baud.items())
        silent = all(n == 0 for n in bytes_by_baud.values())
        why = "no bytes arrived at any rate (is the device sending? does it need configure?)" if silent else \
            "bytes arrived but held no valid frames at any rate"
        return BaudDetection(port, None, "", frames_by_baud, bytes_by_baud, f"{port}: {why} (tried {tried})"), \
            None, []
    if best != last:
        ser.close()
        ser = None
    return BaudDetection(port, best, protocols[best], frames_by_baud, bytes_by_baud,
                         f"{port}: {frames_by_baud[best]} valid {protocols[best]} frames at {best} baud"), \
        ser, reads_by_baud[best]


def _flagged_first(part):
    """A queued part (a :class:`Sample`, or a :class:`SampleBlock`) with ``FLAG_GAP_BEFORE`` on its first sample."""
    if isinstance(part, SampleBlock):
        flags = part.flags.copy()
        flags[0] |= FLAG_GAP_BEFORE
        return replace(part, flags=flags)
    return replace(part, flags=part.flags | FLAG_GAP_BEFORE)


def _posix_fd(ser) -> int | None:
    """The file descriptor of an open POSIX serial port, or None where ``select`` cannot wait on it."""
    if os.name != "posix":
        return None
    try:
        return ser.fileno()
    except (AttributeError, OSError, ValueError):
        return None


class SerialSource:
    """One serial port read by a thread, decoded live.

    Parameters
    ----------
    port : str
        Device path (``/dev/ttyUSB0``, a udev symlink, a pty).
    baud : int or None or "auto"
        Line rate; None/"auto" runs :func:`detect_baud` in :meth:`start`.
    protocol : str
        A name of ``drivers.protocols.PROTOCOLS``, or "auto": detected from the bytes (``drivers.detect``) while
        trying rates, or in a 0.5 s listen at the given baud.
    sensor_id : str, optional
        Id put on the samples (default: the port's file name).
    recorder : RecordingWriter, optional
        Gets every read verbatim, every event and every sample (JSON copy, if ``record_samples``). When it fails
        (its ``error`` is set, or it raises) the source stops recording, reports it once (a ``recording_stopped``
        event, ``status.recording_error``) and goes on reading.
    queue_size : int
        Bound of the sample queue; on overflow the oldest samples are dropped, counted in ``queue_dropped``, and
        the next sample kept is flagged ``FLAG_GAP_BEFORE``.
    exclusive : bool
        Lock the port (POSIX ``flock``) so a second reader is refused instead of silently stealing bytes.
    reconnect : bool
        Reopen after an unplug (else the source stops and reports the error).
    configure : bool
        Send the protocol's start command after opening (Xsens GoToMeasurement).
    decoder_options : dict, optional
        Keyword options for the decoder.
    read_interval_s : float
        The least time between two reads, s (:data:`READ_INTERVAL_S`; 0: read every byte as it comes).
    tap : callable, optional
        ``tap(samples, rx_time_s)``, called in the reader thread with the samples each read completed (a
        :class:`~imurig.drivers.sample.SampleParts`: ``len``, indexing and iteration as a list of samples, each
        made on demand; ``.block()`` all at once) and that read's host receive time (s, ``time.monotonic``),
        before they are queued. Keep it quick: it runs on the
        reader's time (latency measurements, a per-sample consumer that must not wait for the next frame). A tap
        that raises stops the source (one ``error`` event; ``status.failure`` says so).
    read_loop : ReadLoop, optional
        A :class:`~imurig.drivers.read_loop.ReadLoop` shared by several sources: while the port is open its reads
        are made by the loop's one thread (one wake-up per read interval for all of them, the loop's interval
        instead of ``read_interval_s``); the source's own thread only reconnects. None: the source's thread reads.
    """

    def __init__(self, port: str, baud: int | str | None, protocol: str, *, sensor_id: str | None = None,
                 recorder=None, queue_size: int = 1 << 16, exclusive: bool = True, reconnect: bool = True,
                 configure: bool = False, decoder_options: dict | None = None, record_samples: bool = True,
                 read_timeout_s: float = READ_TIMEOUT_S, read_interval_s: float = READ_INTERVAL_S,
                 stale_after_s: float = STALE_AFTER_S,
                 backoff_initial_s: float = BACKOFF_INITIAL_S, backoff_max_s: float = BACKOFF_MAX_S,
                 tap=None, read_loop=None) -> None:
        self.port = str(port)
        #: the port is a link URL (tcp://, udp://, ble://): no baud, and its chunks come with their receive times
        self.link = parse_link(self.port) if is_link(self.port) else None
        self.baud = None if baud in (None, "auto") or self.link is not None else int(baud)
        self.protocol = protocol
        self.sensor_id = sensor_id or default_sensor_id(self.port)
        self.recorder = recorder      # RecordingWriter locks each write: several sources may share one
        self._recording = recorder is not None     # False once the recorder has failed: nothing more goes to it
        self._record_paused = False                 # reads and samples skip the recorder (events still go)
        self.queue_size = queue_size
        self.exclusive = exclusive
        self.reconnect = reconnect
        self.configure = configure
        self.decoder_options = dict(decoder_options or {})
        self.record_samples = record_samples
        self.tap = tap
        self.read_loop = read_loop
        self._loop_returned = threading.Event()     # set by the loop when it hands the port back (lost, failed)
        self.read_timeout_s = read_timeout_s
        self.read_interval_s = read_interval_s
        self.stale_after_s = stale_after_s
        self.backoff_initial_s = backoff_initial_s
        self.backoff_max_s = backoff_max_s
        self.detection: BaudDetection | None = None
        # the baud is detected (again, after a port lost while detecting); a link has none
        self.baud_auto = self.baud is None and self.link is None
        self._detected = False
        self._kept: tuple = (None, [])      # (port left open by detection, its reads [(receive time, bytes)])
        self.port_identity: PortInfo | None = None
        self.decoder: Decoder | None = None
        self.thread_cpu_s = 0.0           # CPU time of the reader thread, set when it ends

        self._serial = None
        self._fd: int | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._queue: deque = deque()          # Samples and SampleBlocks (runs of frames), oldest first
        self._queued = 0                        # samples in the queue
        self._events: deque[SourceEvent] = deque()
        self._event_log: list[SourceEvent] = []
        self._event_cond = threading.Condition(self._lock)
        self._connected = False
        self._bytes_in = self._reads = self._samples = 0
        self._queue_dropped = self._reconnects = self._gaps = 0
        self._last_error = ""
        self._failure = ""
        self._recording_error = ""
        self._last_rx_s = math.nan
        self._stale = False
        self._gap_pending = False
        #: device clock -> host monotonic clock (s), from each read's newest sample: puts several sensors on one
        #: time line (``clock_map.to_host(sample.t_s)``)
        self.clock_map = HostClockMap()
        self._no_frames_reported = False
        self._bytes_since_open = 0
        self._head_since_open = bytearray()
        self._frames_at_open = 0
        self._rate_times: deque[tuple[float, int]] = deque()
        self._rate_changes_seen = 0

    # -- lifecycle -----------------------------------------------------------------------------------------------
    def start(self) -> "SerialSource":
        """Open the port (in the caller's thread, so a wrong path, permission or busy port raises
        :class:`InputError` here; a link that cannot be opened yet is said in one ``error`` event and tried again
        by the reader thread, unless ``reconnect`` is off) and start the reader thread. A baud or protocol still "auto" is detected first
        (:meth:`detect`); the port detection left open is read on without a reopen, and the bytes detection read
        are recorded and decoded first, with their receive times."""
        self.detect()
        self.decoder = make_decoder(self.protocol, sensor_id=self.sensor_id, **self.decoder_options)
        self._stop_keeping()
        ser, reads = self._kept
        self._kept = (None, [])
        # reopened after other rates were tried: what the port holds now came in at another rate (garbage)
        try:
            self._open(self.port, ser=ser, t_open_s=reads[0][0] if reads else None,
                       flush_input=bool(reads) and ser is None)
        except InputError as exc:
            if self.link is None or not self.reconnect:
                raise
            # A link that does not answer yet (a device still booting, a Wi-Fi not joined): said once, then tried
            # again with the back-off in the reader thread, while the other sensors of the rig run.
            with self._lock:
                self._last_error = str(exc)
            self._event("error", time.monotonic(), f"{exc}; trying again", error="unreachable")
        for rx_time_s, data in reads:
            self._handle(data, rx_time_s)
        if reads and ser is None:      # read at the rate found, then other rates were tried: a hole follows
            self._gap_pending = True
        self._thread = threading.Thread(target=self._run, name=f"serial {self.port}", daemon=True)
        self._thread.start()
        return self

    def detect(self, report=None) -> "SerialSource":
        """Find the baud and/or the protocol given as "auto" (``drivers.detect`` on the bytes; a 0.5 s listen when
        only the protocol is to be found), keeping the port open and the bytes read for :meth:`start`: nothing
        read for detection is lost, and the port is not opened twice. A port that vanishes while being detected
        (after it opened) is waited for, with the reconnect back-off, and detection starts again (``reconnect``;
        ``report(text)`` is told, e.g. to print it). Raises :class:`InputError` when no rate or protocol fits, or
        the port cannot be opened at all. Nothing to do when baud and protocol are given, or after a first call."""
        import serial

        if self._detected or (not self.baud_auto and self.protocol not in (None, "auto")):
            return self
        opened: list = []
        delay = self.backoff_initial_s
        while True:
            try:
                self._detect_once(opened)
                break
            except (serial.SerialException, OSError, InputError) as exc:
                vanished = self.reconnect and opened and not (isinstance(exc, InputError) and
                                                              self._port_present())
                if not vanished:
                    if isinstance(exc, InputError):
                        raise
                    raise InputError(f"{self.port}: lost while detecting its baud and protocol ({exc})") from exc
                text = f"{self.port}: lost while detecting ({exc}); waiting for it to come back"
                self._event("error", time.monotonic(), text, error=type(exc).__name__)
                if report is not None:
                    report(text)
                while not self._stop.wait(delay) and not self._port_present():
                    delay = min(delay * 2, self.backoff_max_s)
                if self._stop.is_set():
                    raise InputError(f"{self.port}: stopped while waiting for the port to come back") from exc
        self._detected = True
        return self

    def _detect_once(self, opened: list) -> None:
        ser, reads = None, []
        if self.baud_auto:
            found, ser, reads = _detect_baud(self.port, self.protocol, exclusive=self.exclusive, opened=opened)
            self.detection = found
            if found.baud is None:
                raise InputError(f"{found.note}; give baud and protocol if you know them", param="baud")
            self.baud = found.baud
            if self.protocol in (None, "auto"):
                self.protocol = found.protocol
            self._event("detected", time.monotonic(), found.note, baud=self.baud, protocol=self.protocol)
        else:
            ser = _open_serial(self.port, self.baud, self.exclusive, self.read_timeout_s)
            opened.append(self.baud)
            try:
                reads = _listen(ser, 0.5)
            except BaseException:
                ser.close()
                raise
            found, _, _ = _count_frames(b"".join(d for _, d in reads), None)
            if not found:
                ser.close()
                if self.link is not None:
                    what = "no bytes" if not reads else f"{sum(len(d) for _, d in reads)} bytes, but no valid frames"
                    raise InputError(f"{self.port}: {what} of any known protocol in 0.5 s; is the device sending "
                                     f"to this address? give the protocol if you know it", param="protocol")
                raise InputError(f"{self.port}: no valid frames of any known protocol at {self.baud} baud; "
                                 f"try baud auto, or give the protocol", param="baud")
            self.protocol = found
        self._kept = (ser, reads)
        #: host time (s) the detection's kept bytes begin at: its event is stamped there, so that it stays before
        #: the open event (stamped at the first kept read) in log time, as it is in the file
        self.detected_at_s = reads[0][0] if reads else time.monotonic()
        if ser is not None:
            self._keep_reading()

    def _keep_reading(self) -> None:
        """Until :meth:`start` takes the port, a thread goes on reading it into the kept reads: what comes between
        detection and the start (a file created, a rig set up, a compile on first use) is kept too, not left to
        overflow the kernel's buffer. A port error ends it; :meth:`start` then finds the port gone and reconnects."""
        ser, reads = self._kept
        done = self._keeper_done = threading.Event()

        def keep() -> None:
            try:
                while not done.is_set():
                    if self.link is not None:
                        reads.extend(_listen(ser, READ_TIMEOUT_S))
                        continue
                    data = ser.read(max(1, ser.in_waiting))
                    if data:
                        reads.append((time.monotonic(), data))
            except Exception:  # noqa: BLE001 - the port went away: start() meets it on its first read
                pass

        self._keeper = threading.Thread(target=keep, name=f"serial {self.port} (detected)", daemon=True)
        self._keeper.start()

    def _stop_keeping(self) -> None:
        keeper = getattr(self, "_keeper", None)
        if keeper is not None:
            self._keeper_done.set()
            keeper.join(timeout=5.0)
            self._keeper = None

    def set_recorder(self, recorder) -> None:
        """Record to ``recorder`` from now on (before :meth:`start`: a source detected before the file existed)."""
        self.recorder = recorder
        self._recording = recorder is not None

    def stop(self) -> None:
        """Stop the thread, join it, flush the decoder and close the port (records a ``close`` event)."""
        self._stop.set()
        self._loop_returned.set()
        self._stop_keeping()
        kept, self._kept = self._kept[0], (None, [])
        if kept is not None:                  # detected, never started: the port detection left open
            kept.close()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        if self.decoder is not None and not self._failure:
            now = time.monotonic()
            try:
                self._put(self._flush_decoder(), now)
            except _Fault as fault:
                self._fail(fault)
        self._check_recorder()
        self._close("stopped")

    def __enter__(self) -> "SerialSource":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    # -- what the GUI thread calls -------------------------------------------------------------------------------
    def drain(self) -> list[Sample]:
        """Every pending sample, oldest first (non-blocking)."""
        return self._take().samples()

    def drain_block(self) -> SampleBlock:
        """Every pending gyro-bearing sample as one :class:`SampleBlock`, oldest first (non-blocking): what
        :func:`~imurig.drivers.sample.samples_to_block` makes of :meth:`drain`, without a :class:`Sample` made per
        frame where the decoder read runs of frames at once. What the rig stream drains."""
        return self._take().block()

    def _take(self) -> SampleParts:
        with self._lock:
            parts = list(self._queue)
            self._queue.clear()
            self._queued = 0
        return SampleParts(parts)

    def drain_events(self) -> list[SourceEvent]:
        """Every pending event, oldest first (non-blocking)."""
        with self._lock:
            out = list(self._events)
            self._events.clear()
        return out

    def wait_for_event(self, kind: str, timeout_s: float, after: int = 0) -> SourceEvent | None:
        """Block until the ``after``-th-or-later event of ``kind`` has happened (counting from 0 since the start);
        return it, or None on timeout. For tests and scripts: events, not sleeps."""
        deadline = time.monotonic() + timeout_s
        with self._event_cond:
            while True:
                seen = [e for e in self._event_log if e.kind == kind]
                if len(seen) > after:
                    return seen[after]
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return None
                self._event_cond.wait(remaining)

    def pause_recording(self) -> bool:
        """Stop writing reads and samples to the recorder (the source goes on reading, decoding and queueing; events
        are still written), with a ``record_paused`` event. False, and nothing done, when there is nothing to pause
        (no recorder, a failed one, or already paused)."""
        if not self._recording or self._record_paused:
            return False
        self._record_paused = True
        self._event("record_paused", time.monotonic(), f"{self.port}: recording paused")
        return True

    def resume_recording(self) -> bool:
        """Write reads and samples again, with a ``record_resumed`` event (False when not paused)."""
        if not self._record_paused:
            return False
        self._record_paused = False
        if self._recording:
            self._event("record_resumed", time.monotonic(), f"{self.port}: recording resumed")
        return True

    @property
    def record_paused(self) -> bool:
        return self._record_paused

    @property
    def events(self) -> list[SourceEvent]:
        """All events since the start (a copy)."""
        with self._lock:
            return list(self._event_log)

    @property
    def status(self) -> SourceStatus:
        stats = self.decoder.stats if self.decoder is not None else None
        with self._lock:
            times = self._rate_times          # (receive time, samples so far)
            rate = (times[-1][1] - times[0][1]) / (times[-1][0] - times[0][0]) \
                if len(times) > 1 and times[-1][0] > times[0][0] else math.nan
            return SourceStatus(
                port=self.port, connected=self._connected, bytes_in=self._bytes_in, reads=self._reads,
                samples=self._samples, queue_dropped=self._queue_dropped, reconnects=self._reconnects,
                gaps=self._gaps + (stats.gaps if stats else 0),
                checksum_errors=stats.checksum_errors if stats else 0,
                bytes_skipped=stats.bytes_skipped if stats else 0, sample_rate_hz=rate,
                last_error=self._last_error, stale=self._stale, baud=self.baud, protocol=self.protocol or "",
                failure=self._failure, recording_error=self._recording_error, record_paused=self._record_paused,
                rate_changes=stats.rate_changes if stats else 0, stopped=self._stop.is_set())

    # -- internals -----------------------------------------------------------------------------------------------
    def _event(self, kind: str, t_s: float, text: str, **fields) -> None:
        event = SourceEvent(kind, t_s, text, fields)
        with self._event_cond:
            self._events.append(event)
            self._event_log.append(event)
            self._event_cond.notify_all()
        if self._recording:
            try:
                self.recorder.write_event(kind, t_s, port=self.port, text=text, **fields)
            except Exception as exc:  # noqa: BLE001 - a failing recorder stops recording, not the source
                self._recorder_raised(exc)

    def _open(self, path: str, ser=None, t_open_s: float | None = None, flush_input: bool = False) -> None:
        if ser is None:
            ser = _open_serial(path, self.baud, self.exclusive, self.read_timeout_s)
            if flush_input:
                ser.reset_input_buffer()
        now = time.monotonic() if t_open_s is None else t_open_s
        identity = port_info(path) if self.link is None else None
        if identity is not None:
            self.port_identity = identity
        self._fd = _posix_fd(ser)     # None: no select (not POSIX), plain read(max(1, in_waiting))
        self._serial = ser
        with self._lock:
            self._connected = True
            self._stale = False
            self._last_rx_s = now
        self._bytes_since_open = 0
        self._head_since_open = bytearray()      # the first bytes since the open, for the no-frames hint
        self._frames_at_open = self.decoder.stats.frames
        if self.link is not None:
            fields = {"protocol": self.protocol, **ser.describe()}
            self._event("open", now, f"opened {path} ({fields['transport']}, {self.protocol})", **fields)
        else:
            fields = {"baud": self.baud, "protocol": self.protocol, "device": path, "parity": "N", "bytesize": 8,
                      "stopbits": 1, "exclusive": self.exclusive, "transport": "serial"}
            if self.port_identity is not None:
                fields.update(self.port_identity.as_event_fields())
            self._event("open", now, f"opened {path} at {self.baud} baud ({self.protocol})", **fields)
        if self.configure:
            command = self._configure_command()
            if command:
                ser.write(command)
                self._event("configure", time.monotonic(), f"sent {self.protocol} start command",
                            command=command.hex())

    def _configure_command(self) -> bytes:
        """The protocol's start command (its decoder class's ``start_command``), empty when it needs none."""
        decoder_class = PROTOCOLS.get(self.protocol)
        return decoder_class.start_command if decoder_class is not None else b""

    def _close(self, reason: str) -> None:
        ser, self._serial = self._serial, None
        if ser is None:
            return
        try:
            ser.close()
        except Exception:  # noqa: BLE001 - a port that just vanished may fail to close; it is gone either way
            pass
        with self._lock:
            self._connected = False
        self._event("close", time.monotonic(), f"closed {self.port} ({reason})", reason=reason)

    def _run(self) -> None:
        import serial

        try:
            while not self._stop.is_set():
                self._check_recorder()
                if self._serial is None:
                    if not self.reconnect or not self._reopen():
                        break
                    continue
                ser, fd = self._serial, self._fd
                if self.read_loop is not None and fd is not None:
                    self._lend_to_loop()
                    if self._failure:          # failed in the loop: no reconnect, as below
                        break
                    continue
                try:
                    # Wait for the first byte without taking it, so that one read takes what arrived together
                    # (read(1) first would split every burst in two). An unplugged port selects readable and
                    # then fails in read(): pyserial's "readiness to read but returned no data".
                    if fd is None:
                        waiting = ser.in_waiting
                        data = ser.read(waiting if waiting > 0 else 1)
                    elif select.select([fd], [], [], self.read_timeout_s)[0]:
                        if self.link is not None:
                            data = self._read_link(ser)
                        else:
                            data = self._read_fd(fd)
                        if data is None:             # readable, yet nothing there after all: wait again
                            continue
                    else:
                        data = b""
                except (serial.SerialException, OSError, ValueError) as exc:
                    self._lost(exc)
                    continue
                now = time.monotonic()
                if data:
                    if self.link is not None:
                        for rx_time_s, chunk in data:
                            self._handle(chunk, rx_time_s)
                    else:
                        self._handle(data, now)
                    pause = self.read_interval_s - (time.monotonic() - now)
                    if pause > 0:
                        time.sleep(pause)          # (an Event wait costs more than the wake-up it saves)
                else:
                    self._check_stale(now)
        except _Fault as fault:
            self._fail(fault)
        except Exception as exc:  # noqa: BLE001 - a bug of the source itself ends the same way, never silently
            fault = _Fault("reader", f"reader thread raised {type(exc).__name__}: {exc}")
            fault.__cause__ = exc
            self._fail(fault)
        finally:
            self.thread_cpu_s = time.thread_time()

    def _lend_to_loop(self) -> None:
        """Let the read loop read the open port until it hands it back (port lost, source failed) or the source
        stops; this thread sleeps meanwhile (no wake-ups)."""
        self._loop_returned.clear()
        if self._stop.is_set():
            return
        self.read_loop.add(self)
        try:
            self._loop_returned.wait()
        finally:
            self.read_loop.remove(self)

    @staticmethod
    def _read_link(link) -> list[tuple[float, bytes]] | None:
        """A link's waiting chunks ``[(receive time s, bytes)]``, None when none was there after all (a select
        that woke for nothing); a lost link raises :class:`~imurig.drivers.links.base.LinkLost`."""
        return link.read_chunks() or None

    @staticmethod
    def _read_fd(fd: int) -> bytes | None:
        """Everything waiting on the (non-blocking) descriptor in one system call: pyserial's read() would select
        again and ask in_waiting first (three system calls and its Python loop, per read, at 1 kHz per sensor).
        None when nothing was there after all; an unplugged port reads empty, which raises as pyserial does."""
        try:
            data = os.read(fd, READ_MAX_BYTES)
        except BlockingIOError:
            return None
        if not data:
            import serial

            raise serial.SerialException("device reports readiness to read but returned no data "
                                         "(device disconnected or multiple access on port?)")
        return data

    def _check_stale(self, now: float) -> None:
        """Report the port stale (once) when it has been silent longer than ``stale_after_s``."""
        if not self._stale and now - self._last_rx_s > self.stale_after_s:
            with self._lock:
                self._stale = True
            self._event("stale", now, f"{self.port}: no data for {now - self._last_rx_s:.1f} s "
                        f"(device stopped sending?)", silent_s=round(now - self._last_rx_s, 3))

    def _loop_read(self, now: float) -> bool:
        """One read of the ready port, in the loop's thread: what this source's own thread does with a read.
        False hands the port back (lost: this source's thread reconnects; failed: it ends)."""
        try:
            try:
                data = None
                if self.link is not None:
                    chunks = self._read_link(self._serial)
                else:
                    chunks = None
                    data = self._read_fd(self._fd)
            except (OSError, ValueError) as exc:        # pyserial's SerialException and LinkLost are OSErrors
                self._lost(exc)
                return False
            if chunks is not None:
                self._check_recorder()
                for rx_time_s, data in chunks:
                    self._handle(data, rx_time_s)
            elif data is not None:                      # a serial port's read (the usual pass): no list of it
                if self._recording and getattr(self.recorder, "error", None) is not None:
                    self._check_recorder()
                self._handle(data, now)
            return True
        except _Fault as fault:
            self._fail(fault)
        except Exception as exc:  # noqa: BLE001 - a bug of this source ends this source, never the loop
            fault = _Fault("reader", f"reader raised {type(exc).__name__}: {exc}")
            fault.__cause__ = exc
            self._fail(fault)
        return False

    def _loop_idle(self, now: float) -> bool:
        """A pass of the loop with nothing to read on this port (it may turn stale); True: keep it."""
        self._check_stale(now)
        return True

    def _handle(self, data: bytes, now: float) -> None:
        if self._recording and not self._record_paused:
            try:
                self.recorder.write_raw(self.port, data, now)
            except Exception as exc:  # noqa: BLE001 - a failing recorder stops recording, not the source
                self._recorder_raised(exc)
        if self._stale:
            silent = now - self._last_rx_s
            with self._lock:
                self._stale = False
            self._event("resumed", now, f"{self.port}: data again after {silent:.1f} s", silent_s=round(silent, 3))
        self._last_rx_s = now
        n_bytes = len(data)
        self._bytes_since_open += n_bytes
        if len(self._head_since_open) < NO_FRAMES_AFTER_BYTES:
            self._head_since_open += data[:NO_FRAMES_AFTER_BYTES - len(self._head_since_open)]
        try:
            samples = self.decoder.feed_parts(data, now)
        except Exception as exc:
            raise _Fault("decoder", f"decoder {self.protocol} raised {type(exc).__name__}: {exc}") from exc
        if samples:
            self._put(samples, now, n_bytes)            # (counts the read under the queue's lock)
        else:
            with self._lock:
                self._bytes_in += n_bytes
                self._reads += 1
        if self._rate_changes_seen < self.decoder.host_clock.change_count:
            self._report_rate_change(now)
        if not self._no_frames_reported and self._bytes_since_open >= NO_FRAMES_AFTER_BYTES and \
                self.decoder.stats.frames == self._frames_at_open:
            self._no_frames_reported = True
            from imurig.drivers.detect import better_protocol

            found = better_protocol(bytes(self._head_since_open), self.protocol)
            if found is not None:       # the advice first: the HUD shows the first 60 characters
                text = (f"{self.port}: no {self.protocol} frames: give protocol {found.protocol} (the bytes look "
                        f"like {found.note}; {self._bytes_since_open} bytes"
                        f"{'' if self.link is not None else f' at {self.baud} baud'})")
            elif self.link is not None:
                text = (f"{self.port}: {self._bytes_since_open} bytes but no valid {self.protocol} frame: another "
                        f"protocol? try protocol auto")
            else:
                text = (f"{self.port}: {self._bytes_since_open} bytes but no valid {self.protocol} frame at "
                        f"{self.baud} baud: wrong baud rate or protocol? try baud auto")
            with self._lock:
                self._last_error = text
            self._event("no_frames", now, text, bytes=self._bytes_since_open)

    def _report_rate_change(self, now: float) -> None:
        """A ``rate_change`` event for each rate change the decoder's host clock saw since the last read."""
        clock = self.decoder.host_clock
        while self._rate_changes_seen < clock.change_count:
            back = clock.change_count - self._rate_changes_seen      # 1: the newest
            self._rate_changes_seen += 1
            if back <= len(clock.changes):
                change = clock.changes[-back]
                self._event("rate_change", now, f"{self.port}: {change.describe()}",
                            from_hz=round(change.from_hz, 2), to_hz=round(change.to_hz, 2))

    def _put(self, samples: SampleParts | list[Sample], now: float, read_bytes: int | None = None) -> None:
        """Queue the samples of one read received at ``now`` (s), and tap them; ``read_bytes``: also count that
        read (its bytes), under the same take of the lock."""
        if not isinstance(samples, SampleParts):
            samples = SampleParts(samples)
        n = len(samples)
        if not n:
            return
        if self._gap_pending:
            self._gap_pending = False
            first = samples[0]
            samples.parts[0] = _flagged_first(samples.parts[0])
            with self._lock:
                self._gaps += 1
            self._event("gap", now, f"{self.port}: samples resume after a reconnect at t = {first.t_s:.6f} s",
                        sample_t_s=first.t_s, counter=first.counter)
        if self._recording and self.record_samples and not self._record_paused:
            try:
                self.recorder.write_decoded_samples(self.sensor_id, samples.samples(), now)
            except Exception as exc:  # noqa: BLE001 - a failing recorder stops recording, not the source
                self._recorder_raised(exc)
        self.clock_map.update(samples.last_t_s(), now)
        fault = None
        if self.tap is not None:
            try:
                self.tap(samples, now)
            except Exception as exc:  # noqa: BLE001 - the samples are good: queue them, then stop the source
                fault = _Fault("tap", f"tap raised {type(exc).__name__}: {exc}")
                fault.__cause__ = exc
        dropped = 0
        with self._lock:
            queue = self._queue
            queue.extend(samples.parts)
            self._queued += n
            while self._queued > self.queue_size:        # the oldest samples go, one part or part of one
                head = queue[0]
                size = len(head) if isinstance(head, SampleBlock) else 1
                excess = self._queued - self.queue_size
                if size > excess:
                    queue[0] = head.rows(excess, None)
                    size = excess
                else:
                    queue.popleft()
                self._queued -= size
                dropped += size
            if dropped:
                queue[0] = _flagged_first(queue[0])
                self._queue_dropped += dropped
                self._gaps += 1
            self._samples += n
            if read_bytes is not None:
                self._bytes_in += read_bytes
                self._reads += 1
            times = self._rate_times
            times.append((now, self._samples))
            while len(times) > 2 and now - times[0][0] > 1.0:
                times.popleft()
        if dropped:
            self._event("overflow", now, f"{self.port}: sample queue full, dropped {dropped} oldest samples "
                        f"(nobody drained it)", dropped=dropped)
        if fault is not None:
            raise fault

    def _lost(self, exc: Exception) -> None:
        now = time.monotonic()
        text = f"{self.port}: {exc}"
        with self._lock:
            self._last_error = text
        self._event("error", now, text, error=type(exc).__name__)
        if self.decoder is not None:
            self._put(self._flush_decoder(), now)   # a partial frame cut by the unplug is counted as skipped
        self._close("port error")
        self._gap_pending = True

    def _flush_decoder(self) -> list[Sample]:
        try:
            return self.decoder.flush()
        except Exception as exc:
            raise _Fault("decoder", f"decoder {self.protocol} raised {type(exc).__name__} in flush: {exc}") \
                from exc

    def _fail(self, fault: _Fault) -> None:
        """A decoder, a tap or the reader itself raised: one error event, a status that says so, the port closed;
        no reconnect (a bug does not go away by reopening the port)."""
        text = f"{self.port}: {fault}"
        with self._lock:
            self._failure = str(fault)
            self._last_error = text
        cause = fault.__cause__
        self._event("error", time.monotonic(), text, origin=fault.origin,
                    error=type(cause).__name__ if cause is not None else "")
        self._close(f"{fault.origin} error")

    def _check_recorder(self) -> None:
        """Report, once, a recorder that has failed (a RecordingWriter keeps its first error in ``error``)."""
        if self._recording and getattr(self.recorder, "error", None) is not None:
            rec = self.recorder
            self._recording_stopped(getattr(rec, "error_text", "") or f"{getattr(rec, 'path', 'recorder')}: "
                                    f"{rec.error}")

    def _recorder_raised(self, exc: Exception) -> None:
        self._recording_stopped(f"{getattr(self.recorder, 'path', 'recorder')}: recorder raised "
                                f"{type(exc).__name__}: {exc}")

    def _recording_stopped(self, reason: str) -> None:
        self._recording = False      # first: the event below cannot go to the failed file
        text = f"recording stopped: {reason}"
        with self._lock:
            self._recording_error = text
            self._last_error = text
        self._event("recording_stopped", time.monotonic(), text, file=str(getattr(self.recorder, "path", "")))

    def _port_present(self) -> bool:
        """The device path exists (a link's address always "exists": opening it says whether it answers)."""
        return self.link is not None or os.path.exists(self.port)

    def _find_device(self) -> str | None:
        """Where the device is now: by its USB serial number when it has one (the path may now belong to another
        device, or the adapter may come back as ttyUSB1), else the same path (a udev symlink, a fixed UART); a
        link: its address."""
        if self.link is not None:
            return self.port
        ident = self.port_identity
        if ident is not None and ident.serial_number:
            return find_port_by_serial(ident.serial_number, ident.vid, ident.pid)
        return self.port if os.path.exists(self.port) else None

    def _reopen(self) -> bool:
        """Back off and retry until the device is back (True) or the source is stopped (False)."""
        delay = self.backoff_initial_s
        attempts = 0
        delays: list[float] = []
        while not self._stop.wait(delay):
            self._check_recorder()
            attempts += 1
            delays.append(delay)
            path = self._find_device()
            if path is not None:
                try:
                    self._open(path)
                except InputError as exc:
                    with self._lock:
                        self._last_error = str(exc)
                else:
                    with self._lock:
                        self._reconnects += 1
                    self._event("reconnect", time.monotonic(), f"{self.port}: reopened {path} after "
                                f"{attempts} attempts", device=path, attempts=attempts,
                                retry_delays_s=[round(d, 3) for d in delays])
                    return True
            delay = min(delay * 2, self.backoff_max_s)
        return False
