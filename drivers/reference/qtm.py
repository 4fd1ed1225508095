"""Qualisys QTM's real-time protocol through Qualisys' own Python client, ``qtm-rt`` (``pip install
imurig[mocap]``): the 6DOF bodies and the labelled 3D markers of every frame QTM streams.

The client is asyncio; it runs on an event loop of its own in a background thread, so the caller (the live view)
never waits on the network. Per connection: the protocol version is set (1.25, ``qtm_rt.connect``), the body and
marker names are read from the parameters XML (``getparameters 6d 3d``), and frames are streamed with components
``6D`` and ``3D``. Each data packet becomes one :class:`~imurig.drivers.reference.base.ReferenceFrame`:

- positions mm -> m; the 6DOF rotation matrix (QTM sends its 9 floats column by column) -> ``q_lab_body``
  [w, x, y, z] in QTM's lab frame (``lab_up`` is the 3D parameters' ``AxisUpwards``, e.g. ``+Z``);
- a body or marker QTM does not see comes as NaN (so it stays NaN: never zeros);
- ``frame_number`` and ``mocap_time_s`` are the packet's frame number and timestamp (µs of the capture clock),
  ``host_time_ns`` is ``time.monotonic_ns()`` when the packet was parsed.

A server that is absent or goes away never raises: ``status.last_error`` says so naming host and port
(``qtm://127.0.0.1:22223: connection refused; retrying every 1 s``) and the connection is retried.
"""
from __future__ import annotations

import asyncio
import logging
import threading
import time
import xml.etree.ElementTree as ET

import numpy as np
from scipy.spatial.transform import Rotation

from imurig.drivers.reference.base import ReferenceAddress, ReferenceFrame
from imurig.drivers.reference.book import BookedReference
from imurig.errors import InputError

#: the RT protocol version asked for (the newest qtm-rt 3.1 speaks)
PROTOCOL_VERSION = "1.25"
COMPONENTS = ["6d", "3d"]


def parse_parameters(xml_text: str | bytes) -> tuple[tuple[str, ...], tuple[str, ...], str]:
    """``(6DOF body names, labelled marker names, axis up)`` from QTM's ``getparameters 6d 3d`` XML.

    Bodies are ``The_6D/Body/Name`` (protocol 1.21 and later) or ``The_6D/Name`` (older); markers
    ``The_3D/Label/Name``; the up axis ``The_3D/AxisUpwards`` (``""`` when absent)."""
    root = ET.fromstring(xml_text)
    bodies: list[str] = []
    for six in root.iter("The_6D"):
        names = [b.findtext("Name", "") for b in six.findall("Body")] or [n.text or "" for n in six.findall("Name")]
        bodies += names
    markers: list[str] = []
    up = ""
    for three in root.iter("The_3D"):
        markers += [label.findtext("Name", "") for label in three.findall("Label")]
        up = up or (three.findtext("AxisUpwards", "") or "").strip()
    return tuple(bodies), tuple(markers), up


def _names(names: tuple[str, ...], n: int, stem: str) -> tuple[str, ...]:
    """``n`` names: the parameters' own, padded when a packet carries more than they listed."""
    return tuple(names[:n]) + tuple(f"{stem}{i + 1}" for i in range(len(names), n))


def frame_from_packet(packet, body_names: tuple[str, ...], marker_names: tuple[str, ...],
                      host_time_ns: int) -> ReferenceFrame:
    """One :class:`ReferenceFrame` of a ``qtm_rt.QRTPacket`` with 6D and/or 3D components (SI units)."""
    six = packet.get_6d()
    bodies = six[1] if six is not None else []
    n_b = len(bodies)
    pos_b = np.full((n_b, 3), np.nan)
    q = np.full((n_b, 4), np.nan)
    if n_b:
        raw = np.array([tuple(p) + tuple(r.matrix) for p, r in bodies], dtype=np.float64)    # (B, 12)
        ok = np.isfinite(raw).all(axis=1)
        pos_b[ok] = raw[ok, :3] * 1e-3
        if ok.any():
            r = raw[ok, 3:].reshape(-1, 3, 3).transpose(0, 2, 1)     # column by column on the wire
            q[ok] = Rotation.from_matrix(r).as_quat(scalar_first=True)
    three = packet.get_3d_markers()
    markers = three[1] if three is not None else []
    pos_m = np.array([tuple(m) for m in markers], dtype=np.float64).reshape(-1, 3) * 1e-3
    pos_m[~np.isfinite(pos_m).all(axis=1)] = np.nan
    return ReferenceFrame(frame_number=int(packet.framenumber), mocap_time_s=packet.timestamp * 1e-6,
                          host_time_ns=host_time_ns, body_names=_names(body_names, n_b, "body"),
                          body_position_m=pos_b, q_lab_body=q,
                          marker_names=_names(marker_names, len(pos_m), "marker"), marker_position_m=pos_m)


class _ConnectErrors(logging.Handler):
    """qtm-rt's ``connect`` logs why it failed and returns None: keep the reason per thread (and keep it off
    stderr, where a retry every second would bury the live view's messages)."""

    def __init__(self) -> None:
        super().__init__(logging.ERROR)
        self.last: dict[int, object] = {}

    def emit(self, record: logging.LogRecord) -> None:
        self.last[record.thread] = record.msg


_CONNECT_ERRORS = _ConnectErrors()
logging.getLogger("qtm_rt").addHandler(_CONNECT_ERRORS)


def _reason(exc: object) -> str:
    if isinstance(exc, ConnectionRefusedError):
        return "connection refused"
    if isinstance(exc, (TimeoutError, asyncio.TimeoutError)):
        return "no answer (timed out)"
    if isinstance(exc, OSError) and exc.strerror:
        return exc.strerror.lower()
    text = str(exc).strip()
    return text or type(exc).__name__


class QtmReference(BookedReference):
    """A QTM RT stream (``qtm://HOST[:PORT]``, port 22223 by default: QTM's little-endian port).

    Parameters
    ----------
    address : a :class:`ReferenceAddress` or its URL.
    retry_s : seconds between connection attempts while the server is absent or gone.
    timeout_s : how long to wait for a connection or a command's answer.
    """

    def __init__(self, address: ReferenceAddress | str, *, retry_s: float = 1.0, timeout_s: float = 2.0):
        super().__init__(address)
        address = self.address
        try:
            import qtm_rt
        except ImportError:
            raise InputError(f"{address.url}: the QTM reference needs Qualisys' client: pip install "
                             f"'imurig[mocap]' (qtm-rt)", param="reference") from None
        self._qtm_rt = qtm_rt
        self.retry_s = retry_s
        self.timeout_s = timeout_s
        self.lab_up = ""
        self._thread: threading.Thread | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop_event: asyncio.Event | None = None
        self._stopping = False
        self._ready = threading.Event()

    # -- ReferenceSource ------------------------------------------------------------------------------------------
    def start(self) -> None:
        if self._thread is not None:
            return
        self._thread = threading.Thread(target=self._run, name=f"qtm {self.where}", daemon=True)
        self._thread.start()
        self._ready.wait(5.0)

    def stop(self) -> None:
        self._stopping = True
        loop, event = self._loop, self._stop_event
        if loop is not None and event is not None and not loop.is_closed():
            try:
                loop.call_soon_threadsafe(event.set)
            except RuntimeError:        # the loop closed in between
                pass
        if self._thread is not None:
            self._thread.join(timeout=3.0)
        self._book.stopped()

    # -- the loop's thread ----------------------------------------------------------------------------------------
    def _run(self) -> None:
        loop = asyncio.new_event_loop()
        self._loop = loop
        try:
            loop.run_until_complete(self._main())
        finally:
            loop.close()

    async def _sleep(self, seconds: float) -> None:
        try:
            await asyncio.wait_for(self._stop_event.wait(), seconds)
        except asyncio.TimeoutError:
            pass

    async def _main(self) -> None:
        self._stop_event = asyncio.Event()
        self._ready.set()
        retry = f"retrying every {self.retry_s:g} s"
        while not self._stopping:
            _CONNECT_ERRORS.last.pop(threading.get_ident(), None)
            lost = asyncio.get_running_loop().create_future()

            def on_disconnect(exc, lost=lost):
                if not lost.done():
                    lost.set_result(exc)

            try:
                conn = await asyncio.wait_for(self._qtm_rt.connect(
                    self.address.host, self.address.port, version=PROTOCOL_VERSION, on_disconnect=on_disconnect,
                    timeout=self.timeout_s), self.timeout_s)
            except asyncio.TimeoutError as exc:
                conn, why = None, exc
            else:
                why = _CONNECT_ERRORS.last.pop(threading.get_ident(), "no QTM RT server answered")
            if conn is None:
                self._book.disconnected(f"{self.where}: {_reason(why)}; {retry}")
                await self._sleep(self.retry_s)
                continue
            try:
                await self._stream(conn, lost)
            except Exception as exc:                        # a command failed or timed out: retry afresh
                self._book.disconnected(f"{self.where}: {_reason(exc)}; {retry}")
                if conn.has_transport():
                    conn.disconnect()
                await self._sleep(self.retry_s)
                continue
            if lost.done():
                exc = lost.result()
                self._book.disconnected(f"{self.where}: connection lost "
                                        f"({_reason(exc) if exc else 'closed by the server'}); {retry}")
                await self._sleep(self.retry_s)

    async def _stream(self, conn, lost: asyncio.Future) -> None:
        xml = await conn.get_parameters(["6d", "3d"])
        bodies, markers, up = parse_parameters(xml)
        self._names, self.lab_up = (bodies, markers), up
        self._book.connected()
        book = self._book

        def on_packet(packet) -> None:
            book.accept(frame_from_packet(packet, bodies, markers, time.monotonic_ns()))

        try:
            await conn.stream_frames(components=COMPONENTS, on_packet=on_packet)
        except asyncio.TimeoutError:
            pass            # no frame within the timeout (no capture running yet): they come when it starts
        stop_wait = asyncio.ensure_future(self._stop_event.wait())
        await asyncio.wait([lost, stop_wait], return_when=asyncio.FIRST_COMPLETED)
        stop_wait.cancel()
        if self._stopping and conn.has_transport():
            try:
                await conn.stream_frames_stop()
                conn._protocol.send_command("ByeBye", callback=False)
            except Exception:           # closing anyway
                pass
            conn.disconnect()
