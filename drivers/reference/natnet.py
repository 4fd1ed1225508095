"""OptiTrack Motive's NatNet stream through the PyPI client ``natnet`` (Tim Schneider's python-natnet-client,
``pip install imurig[mocap]``): its rigid bodies and the markers of its marker sets, unicast.

Why ``natnet`` (0.3.0, 2026-07) over the other PyPI clients: it is maintained, small and typed, parses the data
descriptions and frames by the server's protocol version (2.x to 4.x), runs its own receive threads with event
handlers, and takes the server address, the local address and the command port as arguments (unicast: no
multicast group, so it works on loopback and against a test server on any port). ``new-natnet-client`` 6.x
needs Python 3.12 and its 4.1 release sets the root logger to DEBUG on import; ``natnetsdk`` is OptiTrack's SDK
sample as a package (prints every frame it parses unless edited); ``natnetclient`` (2018) predates NatNet 3.

NatNet in unicast: the client sends ``NAT_CONNECT`` ("Ping") and keep-alives to the server's command port
(1510); the server answers with its server info, sends the model definitions when asked (``NAT_REQUEST_MODELDEF``)
and streams ``NAT_FRAMEOFDATA`` to the client's command socket. UDP has no connection: a stream that has sent no
frame for ``stale_s`` is taken as lost, reported, and connected afresh.

Per frame: ``frame_number`` is the frame prefix's, ``mocap_time_s`` the suffix's ``timestamp`` (s since Motive's
capture start), ``host_time_ns`` ``time.monotonic_ns()`` at parse. Rigid bodies: position (Motive streams metres)
and ``q_lab_body`` (NatNet's x, y, z, w reordered to w, x, y, z), NaN when Motive says the body is not tracked
(``tracking_valid`` false). Markers: each marker set's markers (but Motive's ``all``) named by the model
definitions (``SET:NAME`` when a name is in two sets); a marker streamed as non-finite or exactly (0, 0, 0) is
not seen (NaN). Motive's lab frame is Y up (``lab_up = "+Y"``).
"""
from __future__ import annotations

import socket
import threading
import time

import numpy as np

from imurig.drivers.reference.base import ReferenceAddress, ReferenceFrame
from imurig.drivers.reference.book import BookedReference
from imurig.errors import InputError


#: a server that answers but streams nothing is asked again after this long, s
WAIT_FOR_FRAMES_S = 5.0


def local_address_for(host: str) -> str:
    """The local interface address that reaches ``host`` (the client's socket binds it in unicast)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.connect((host, 9))
            return s.getsockname()[0]
        except OSError:
            return "0.0.0.0"


def description_names(descriptions) -> tuple[dict[int, str], list[tuple[str, tuple[str, ...]]]]:
    """``({rigid body id: name}, [(marker set name, marker names), ...])`` of a ``natnet.DataDescriptions``
    (Motive's ``all`` set, every labelled marker again, left out)."""
    bodies = {d.id_num: d.name or f"body{d.id_num}" for d in descriptions.rigid_bodies}
    sets = [(d.name, tuple(d.marker_names)) for d in descriptions.marker_sets if d.name.lower() != "all"]
    return bodies, sets


def marker_labels(sets: list[tuple[str, tuple[str, ...]]]) -> tuple[str, ...]:
    """The streamed marker names: each name as Motive gives it, ``SET:NAME`` where it is in more than one set."""
    names = [m for _, ms in sets for m in ms]
    return tuple(m if names.count(m) == 1 else f"{s}:{m}" for s, ms in sets for m in ms)


def frame_from_data(data, bodies: dict[int, str], sets: list[tuple[str, tuple[str, ...]]],
                    labels: tuple[str, ...], host_time_ns: int) -> ReferenceFrame:
    """One :class:`ReferenceFrame` of a ``natnet.DataFrame`` (names from the model definitions)."""
    rbs = data.rigid_bodies or ()
    n_b = len(rbs)
    pos_b = np.full((n_b, 3), np.nan)
    q = np.full((n_b, 4), np.nan)
    names_b = []
    for k, rb in enumerate(rbs):
        names_b.append(bodies.get(rb.id_num, f"body{rb.id_num}"))
        if rb.tracking_valid is False:
            continue
        p, r = np.asarray(rb.pos, dtype=np.float64), np.asarray(rb.rot, dtype=np.float64)
        if np.isfinite(p).all() and np.isfinite(r).all() and np.linalg.norm(r) > 0.5:
            pos_b[k] = p
            q[k] = np.array([r[3], r[0], r[1], r[2]]) / np.linalg.norm(r)
    by_set = {ms.model_name: ms.marker_pos_list for ms in (data.marker_sets or ())}
    pos_m = np.full((len(labels), 3), np.nan)
    k = 0
    for name, markers in sets:
        got = by_set.get(name, ())
        for j in range(len(markers)):
            if j < len(got):
                p = np.asarray(got[j], dtype=np.float64)
                if np.isfinite(p).all() and p.any():
                    pos_m[k] = p
            k += 1
    return ReferenceFrame(frame_number=int(data.prefix.frame_number), mocap_time_s=float(data.suffix.timestamp),
                          host_time_ns=host_time_ns, body_names=tuple(names_b), body_position_m=pos_b,
                          q_lab_body=q, marker_names=labels, marker_position_m=pos_m)


class NatNetReference(BookedReference):
    """A Motive NatNet stream (``natnet://HOST[:PORT]``, the command port, 1510 by default), unicast.

    Parameters
    ----------
    address : a :class:`ReferenceAddress` or its URL.
    retry_s : seconds between connection attempts while the server does not answer.
    timeout_s : how long to wait for the server info and the model definitions.
    stale_s : a connected stream without a frame for this long is taken as lost and connected afresh.
    """

    lab_up = "+Y"

    def __init__(self, address: ReferenceAddress | str, *, retry_s: float = 1.0, timeout_s: float = 1.0,
                 stale_s: float = 1.0):
        super().__init__(address)
        address = self.address
        try:
            import natnet
        except ImportError:
            raise InputError(f"{address.url}: the NatNet reference needs the natnet client: pip install "
                             f"'imurig[mocap]' (natnet)", param="reference") from None
        self._natnet = natnet
        self.retry_s, self.timeout_s, self.stale_s = retry_s, timeout_s, stale_s
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._last_frame_ns = 0

    def start(self) -> None:
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name=f"natnet {self.where}", daemon=True)
            self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=3.0)
        self._book.stopped()

    # -- the source's thread --------------------------------------------------------------------------------------
    def _run(self) -> None:
        retry = f"retrying every {self.retry_s:g} s"
        local = local_address_for(self.address.host)
        while not self._stop.is_set():
            client = self._natnet.NatNetClient(server_ip_address=self.address.host, local_ip_address=local,
                                               command_port=self.address.port, use_multicast=False)
            try:
                self._session(client)
            except TimeoutError:
                self._book.disconnected(f"{self.where}: no answer (timed out); {retry}")
            except OSError as exc:
                self._book.disconnected(f"{self.where}: {(exc.strerror or str(exc)).lower()}; {retry}")
            except Exception as exc:            # a packet the client could not parse: report, connect afresh
                self._book.disconnected(f"{self.where}: {type(exc).__name__}: {exc}; {retry}")
            finally:
                try:
                    client.shutdown()
                except OSError:
                    pass
            self._stop.wait(self.retry_s)

    def _session(self, client) -> None:
        described = threading.Event()
        flowing = threading.Event()
        state: dict = {}

        def on_descriptions(descriptions) -> None:
            bodies, sets = description_names(descriptions)
            state.update(bodies=bodies, sets=sets, labels=marker_labels(sets))
            self._names = (tuple(bodies.values()), state["labels"])
            described.set()

        def on_frame(data) -> None:
            now = time.monotonic_ns()
            if not described.is_set():
                return                      # names unknown yet: the model definitions are on their way
            try:
                frame = frame_from_data(data, state["bodies"], state["sets"], state["labels"], now)
            except Exception as exc:        # keep the client's thread alive; say what was wrong
                self._book.error(f"{self.where}: a frame could not be read ({exc})")
                return
            if not flowing.is_set():        # UDP: "connected" is when frames come
                flowing.set()
                self._book.connected()
            self._last_frame_ns = now
            self._book.accept(frame)

        client.on_data_description_received_event.handlers.append(on_descriptions)
        client.on_data_frame_received_event.handlers.append(on_frame)
        client.connect(timeout=self.timeout_s)
        client.run_async()
        client.request_modeldef()
        if not described.wait(self.timeout_s):
            raise TimeoutError
        self._book.error(f"{self.where}: the server answers but streams no frame (no capture running?); waiting")
        self._last_frame_ns = time.monotonic_ns()
        while not self._stop.wait(0.05):
            silent_s = (time.monotonic_ns() - self._last_frame_ns) * 1e-9
            if flowing.is_set() and silent_s > self.stale_s:
                self._book.disconnected(f"{self.where}: no frame for {self.stale_s:g} s; retrying every "
                                        f"{self.retry_s:g} s")
                return
            if not flowing.is_set() and silent_s > WAIT_FOR_FRAMES_S:
                return                  # ask again (a server restarted meanwhile forgot us)
