"""A fake Qualisys QTM speaking the RT protocol over TCP (little endian), replaying a C3D in real time: the labelled
markers as the 3D component and their technical frame as one 6DOF body. For the tests and the bench, not the
product.

The protocol as Qualisys documents it (QTM RT protocol, and Qualisys' client ``qtm_rt``: ``packet.py``,
``receiver.py``, ``protocol.py``): every packet is ``uint32 size`` (header included) + ``uint32 type``
(0 error, 1 command, 2 XML, 3 data, 4 no more data, 6 event) + body; commands and their answers are NUL-terminated
strings. On connect the server says ``QTM RT Interface connected``; the client sets the version (``Version 1.25``
-> ``Version set to 1.25``), may ask ``QTMVersion`` and ``ByteOrder``, reads ``GetParameters 6D 3D`` (an XML
packet), and asks ``StreamFrames AllFrames 6D 3D`` (data packets until ``StreamFrames Stop``; "no more data"
while no capture runs); ``ByeBye`` ends it. A data packet is ``int64 timestamp µs``, ``uint32 frame number``,
``uint32 component count``, then per component ``uint32 size`` (with its 8-byte header) + ``uint32 type``
(1: 3D, 5: 6D) + its data: 3D ``uint32 markers, int16 drop rate, int16 out of sync`` + 3 float32 (mm) per
labelled marker; 6D ``int32 bodies, int16, int16`` + 3 float32 (mm) + 9 float32 rotation matrix (column by
column) per body. Unseen markers and bodies are NaN, as QTM sends them.

In a test: ``with QtmServer(speed=0.5) as server: ... server.url``; as a process:
``python tests/mocap/qtm_server.py --c3d FILE --port 0`` prints ``qtm://127.0.0.1:PORT`` and serves until killed.
"""
from __future__ import annotations

import socket
import struct
import sys
import threading
import time
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))    # run as a script: tests/ holds the package
from mocap.replay import ReplayData, ReplayServer, serve_main  # noqa: E402

HEADER = struct.Struct("<II")
ERROR, COMMAND, XML, DATA, NO_MORE_DATA, EVENT = 0, 1, 2, 3, 4, 6
COMPONENT_3D, COMPONENT_6D = 1, 5
EVENT_CAPTURE_STARTED = 3


def packet(kind: int, body: bytes) -> bytes:
    return HEADER.pack(HEADER.size + len(body), kind) + body


def text_packet(kind: int, text: str) -> bytes:
    return packet(kind, text.encode() + b"\x00")


def parameters_xml(data: ReplayData, version: str = "1.25", up: str = "+Z") -> str:
    labels = "".join(f"<Label><Name>{n}</Name><RGBColor>16711680</RGBColor></Label>" for n in data.marker_names)
    points = "".join(f'<Point X="0" Y="0" Z="0" Virtual="0" PhysicalId="0" Name="{n}"/>' for n in data.marker_names)
    return (f"<QTM_Parameters_Ver_{version}>"
            f"<The_3D><AxisUpwards>{up}</AxisUpwards><Calibration_Time>2026-12-24 00:00:00</Calibration_Time>"
            f"<Labels>{len(data.marker_names)}</Labels>{labels}</The_3D>"
            f"<The_6D><Bodies>1</Bodies><Body><Name>{data.body_name}</Name><Enabled>true</Enabled>"
            f'<Color R="255" G="0" B="0"/><Points>{points}</Points></Body></The_6D>'
            f"</QTM_Parameters_Ver_{version}>")


class QtmWire:
    """The data packets of a replay, built once: per frame the 3D and the 6D component's bytes."""

    def __init__(self, data: ReplayData) -> None:
        self.data = data
        n, m = data.marker_position_m.shape[:2]
        self.markers_f4 = (data.marker_position_m * 1e3).astype("<f4")                  # (N, M, 3) mm, NaN kept
        rot = np.full((n, 3, 3), np.nan)
        ok = np.isfinite(data.q_lab_body).all(axis=1)
        rot[ok] = Rotation.from_quat(data.q_lab_body[ok], scalar_first=True).as_matrix()
        self.body_f4 = np.concatenate([data.body_position_m * 1e3,
                                       rot.transpose(0, 2, 1).reshape(n, 9)], axis=1).astype("<f4")   # (N, 12)

    def data_packet(self, index: int, frame_number: int, mocap_time_s: float, components=("6d", "3d")) -> bytes:
        parts = []
        for c in components:
            if c == "3d":
                payload = struct.pack("<Ihh", self.markers_f4.shape[1], 0, 0) + self.markers_f4[index].tobytes()
                parts.append(HEADER.pack(HEADER.size + len(payload), COMPONENT_3D) + payload)
            elif c == "6d":
                payload = struct.pack("<ihh", 1, 0, 0) + self.body_f4[index].tobytes()
                parts.append(HEADER.pack(HEADER.size + len(payload), COMPONENT_6D) + payload)
        head = struct.pack("<qII", int(round(mocap_time_s * 1e6)), frame_number, len(parts))
        return packet(DATA, head + b"".join(parts))


class _Client:
    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock
        self.lock = threading.Lock()
        self.components: tuple[str, ...] | None = None     # streaming these, when not None
        self.closed = False

    def send(self, data: bytes) -> None:
        with self.lock:
            if not self.closed:
                self.sock.sendall(data)

    def close(self) -> None:
        with self.lock:
            self.closed = True
        try:
            self.sock.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass
        self.sock.close()


class QtmServer(ReplayServer):
    """A fake QTM on ``host:port`` (0: a free port; see :attr:`port`, :attr:`url`). ``schedule`` options are
    :class:`mocap.replay.Schedule`'s (start offset or time, speed, drop_every, swap_every, loop).

    ``pause()``/``resume()`` stop and restart the frames on the open connections (a gap in the frame numbers);
    ``outage(seconds)`` drops every connection and refuses new ones for that long (the client reconnects)."""

    SCHEME = "qtm"

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.wire = QtmWire(self.data)
        self._listener: socket.socket | None = None
        self._clients: list[_Client] = []

    def start(self) -> "QtmServer":
        super().start()
        self._listen(self._want_port)
        self._spawn(self._accept_loop)
        return self

    def _listen(self, port: int) -> None:
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind((self.host, port))
        sock.listen(4)
        sock.settimeout(0.05)
        self.port = sock.getsockname()[1]
        self._listener = sock

    def stop(self) -> None:
        self._stopped.set()
        self._drop_clients()
        self._join()
        if self._listener is not None:
            self._listener.close()

    def outage(self, seconds: float) -> None:
        """Drop every connection and refuse new ones for ``seconds`` (the same port afterwards)."""
        listener, self._listener = self._listener, None
        if listener is not None:
            listener.close()
        self._drop_clients()
        time.sleep(seconds)
        self._listen(self.port)

    def _drop_clients(self) -> None:
        with self._lock:
            clients, self._clients = self._clients, []
        for c in clients:
            c.close()

    def _accept_loop(self) -> None:
        while not self._stopped.is_set():
            listener = self._listener
            if listener is None:
                time.sleep(0.01)
                continue
            try:
                sock, _ = listener.accept()
            except (socket.timeout, OSError):
                continue
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            client = _Client(sock)
            with self._lock:
                self._clients.append(client)
                self.connections += 1
            self._spawn(self._serve, client)
            self._spawn(self._stream, client)

    # -- one client: its commands ---------------------------------------------------------------------------------
    def _serve(self, client: _Client) -> None:
        buffer = b""
        try:
            client.send(text_packet(COMMAND, "QTM RT Interface connected"))
            while not self._stopped.is_set() and not client.closed:
                chunk = client.sock.recv(65536)
                if not chunk:
                    break
                buffer += chunk
                while len(buffer) >= HEADER.size:
                    size, kind = HEADER.unpack_from(buffer)
                    if len(buffer) < size:
                        break
                    body, buffer = buffer[HEADER.size:size], buffer[size:]
                    if kind == COMMAND and not self._command(client, body.rstrip(b"\x00").decode()):
                        return
        except OSError:
            pass
        finally:
            client.close()

    def _command(self, client: _Client, text: str) -> bool:
        words = text.split()
        verb = words[0].lower() if words else ""
        if verb == "version":
            client.send(text_packet(COMMAND, f"Version set to {words[1] if len(words) > 1 else '1.25'}"))
        elif verb == "qtmversion":
            client.send(text_packet(COMMAND, "QTM Version is 2024.2 (imurig tests/mocap/qtm_server.py)"))
        elif verb == "byteorder":
            client.send(text_packet(COMMAND, "Byte order is little endian"))
        elif verb == "getparameters":
            client.send(text_packet(XML, parameters_xml(self.data)))
        elif verb == "getstate":
            started = self.schedule.started(time.monotonic_ns())
            client.send(packet(EVENT, bytes([EVENT_CAPTURE_STARTED if started else 4])))
        elif verb == "streamframes":
            rest = [w.lower() for w in words[1:]]
            if rest[:1] == ["stop"]:
                client.components = None
            else:
                wanted = tuple(c for c in ("6d", "3d") if c in rest[1:])
                if not wanted:
                    client.send(text_packet(ERROR, f"Parse error: no known component in {text!r}"))
                    return True
                if not self.schedule.started(time.monotonic_ns()) or self.schedule.paused:
                    client.send(packet(NO_MORE_DATA, b""))
                client.components = wanted
        elif verb in ("bye", "byebye"):
            client.send(text_packet(COMMAND, "Bye bye"))
            return False
        else:
            client.send(text_packet(ERROR, f"Parse error: {text!r}"))
        return True

    # -- one client: its frames -----------------------------------------------------------------------------------
    def _stream(self, client: _Client) -> None:
        cursor = -1
        while not self._stopped.is_set() and not client.closed:
            now = time.monotonic_ns()
            frames, cursor = self.schedule.take(cursor, now)
            components = client.components
            if components:
                try:
                    for f in frames:
                        client.send(self.wire.data_packet(f.index, f.frame_number, f.mocap_time_s, components))
                        self.sent += 1
                except OSError:
                    client.close()
                    return
            time.sleep(max(self.schedule.wait_s(cursor, time.monotonic_ns()), 0.0005))


def main(argv: list[str] | None = None) -> int:
    return serve_main(QtmServer, "A fake QTM RT server replaying a C3D (tests and bench).", "the 6DOF body's name",
                      argv)


if __name__ == "__main__":
    sys.exit(main())
