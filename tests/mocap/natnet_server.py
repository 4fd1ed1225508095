"""A fake OptiTrack Motive speaking NatNet 4.1 over UDP, unicast, replaying a C3D in real time: the markers as one
marker set and their technical frame as one rigid body (both named ``broad07``, markers C1..C4). For the tests and
the bench, not the product.

The packets as OptiTrack's NatNet SDK sample (``NatNetClient.py``) and the ``natnet`` client unpack them: every
message is ``uint16 id`` + ``uint16 size`` (of what follows) + body, little endian. Ids: 0 connect ("Ping"),
1 server info, 2 request, 3 response, 4 request model definitions, 5 model definitions, 7 frame of data,
9 disconnect, 10 keep-alive. The server answers a connect from the client's command socket with its server info
(``char[256]`` application name, ``uint8[4]`` server version, ``uint8[4]`` NatNet version) and, from then on,
streams frames to that socket while its keep-alives come (unicast). Model definitions (4.1): ``uint32`` count,
then per data set ``uint32 type`` + ``uint32 size`` + body: a marker set (type 0: name, count, names) and a rigid
body (type 1: name, id, parent id, offset ``3 float32``, its markers: count, positions, active labels, names).
A frame (4.1): frame number; marker sets (count, size, then name + count + xyz float32 each); unlabelled markers;
rigid bodies (id, xyz, qx qy qz qw, mean error, ``uint16`` params, bit 0: tracked); skeletons; assets; labelled
markers (id = model << 16 | marker, xyz, size, params, residual); force plates; devices; then the suffix:
timecode, sub-timecode, ``float64`` timestamp (s), three ``uint64`` high-resolution stamps, the precision
timestamp (``uint32`` s, ``uint32`` fraction), ``uint16`` params. Positions are metres, as Motive streams them.

In a test: ``with NatNetServer() as server: ... server.url``; as a process:
``python tests/mocap/natnet_server.py --c3d FILE --port 0`` prints ``natnet://127.0.0.1:PORT``.
"""
from __future__ import annotations

import socket
import struct
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))    # run as a script: tests/ holds the package
from mocap.replay import ReplayData, ReplayServer, serve_main  # noqa: E402

CONNECT, SERVER_INFO, REQUEST, RESPONSE, REQUEST_MODELDEF, MODELDEF = 0, 1, 2, 3, 4, 5
FRAME_OF_DATA, DISCONNECT, KEEPALIVE = 7, 9, 10
VERSION = (4, 1, 0, 0)
BODY_ID = 1
#: a client is forgotten when it sent nothing (keep-alives) for this long, s
CLIENT_TIMEOUT_S = 3.0


def message(kind: int, body: bytes) -> bytes:
    return struct.pack("<HH", kind, len(body)) + body


def _cstr(text: str) -> bytes:
    return text.encode() + b"\x00"


def server_info(name: str = "Motive (imurig tests/mocap/natnet_server.py)") -> bytes:
    return message(SERVER_INFO, name.encode()[:255].ljust(256, b"\x00") + bytes((3, 1, 0, 0)) + bytes(VERSION))


def model_definitions(data: ReplayData, offsets_m: np.ndarray) -> bytes:
    marker_set = _cstr(data.body_name) + struct.pack("<I", len(data.marker_names)) + b"".join(
        _cstr(n) for n in data.marker_names)
    m = len(data.marker_names)
    rigid = (_cstr(data.body_name) + struct.pack("<Ii3f", BODY_ID, -1, 0.0, 0.0, 0.0) + struct.pack("<I", m)
             + offsets_m.astype("<f4").tobytes() + struct.pack(f"<{m}I", *range(m))
             + b"".join(_cstr(n) for n in data.marker_names))
    sets = [(0, marker_set), (1, rigid)]
    return message(MODELDEF, struct.pack("<I", len(sets)) + b"".join(struct.pack("<II", t, len(b)) + b
                                                                   for t, b in sets))


class NatNetWire:
    """The frames of a replay: per frame the bytes between the frame number and the suffix, built once."""

    def __init__(self, data: ReplayData) -> None:
        self.data = data
        n, m = data.marker_position_m.shape[:2]
        self.markers_f4 = data.marker_position_m.astype("<f4")                         # (N, M, 3) m, NaN kept
        ok = np.isfinite(data.q_lab_body).all(axis=1) & np.isfinite(data.body_position_m).all(axis=1)
        self.tracked = ok
        xyzw = np.where(ok[:, None], data.q_lab_body[:, [1, 2, 3, 0]], 0.0)
        self.body_f4 = np.concatenate([np.where(ok[:, None], data.body_position_m, 0.0), xyzw],
                                      axis=1).astype("<f4")                            # (N, 7)
        self.name = _cstr(data.body_name)

    def frame(self, index: int, frame_number: int, mocap_time_s: float) -> bytes:
        m = self.markers_f4.shape[1]
        marker_set = self.name + struct.pack("<I", m) + self.markers_f4[index].tobytes()
        rigid = (struct.pack("<I", BODY_ID) + self.body_f4[index].tobytes()
                 + struct.pack("<fH", 0.0002, 1 if self.tracked[index] else 0))
        labelled = b"".join(struct.pack("<I", (BODY_ID << 16) | (k + 1)) + self.markers_f4[index, k].tobytes()
                            + struct.pack("<fHf", 0.014, 0, 0.0) for k in range(m))

        def block(count: int, body: bytes) -> bytes:
            return struct.pack("<II", count, len(body)) + body

        ticks = int(mocap_time_s * 1e7)
        body = (struct.pack("<I", frame_number) + block(1, marker_set) + block(0, b"") + block(1, rigid)
                + block(0, b"") + block(0, b"") + block(m, labelled) + block(0, b"") + block(0, b"")
                + struct.pack("<IId3qIIH", 0, 0, mocap_time_s, ticks, ticks, ticks, int(mocap_time_s),
                              int((mocap_time_s % 1) * 2**32) & 0xFFFFFFFF, 0))
        return message(FRAME_OF_DATA, body)


class NatNetServer(ReplayServer):
    """A fake Motive on UDP ``host:port`` (0: a free port; :attr:`port`, :attr:`url`). ``schedule`` options are
    :class:`mocap.replay.Schedule`'s. ``pause()``/``resume()`` stop and restart the frames; ``outage(seconds)``
    closes the socket and forgets the clients for that long (the client connects afresh)."""

    SCHEME = "natnet"

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.wire = NatNetWire(self.data)
        from imurig.rig.check.technical_frames import fit_cluster

        self._offsets = fit_cluster(self.data.marker_position_m).geometry_m
        self._sock: socket.socket | None = None
        self._clients: dict[tuple, float] = {}

    def start(self) -> "NatNetServer":
        super().start()
        self._open(self._want_port)
        self._spawn(self._receive)
        self._spawn(self._stream)
        return self

    def _open(self, port: int) -> None:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind((self.host, port))
        sock.settimeout(0.05)
        self.port = sock.getsockname()[1]
        self._sock = sock

    def stop(self) -> None:
        self._join()
        if self._sock is not None:
            self._sock.close()

    def outage(self, seconds: float) -> None:
        sock, self._sock = self._sock, None
        with self._lock:
            self._clients.clear()
        if sock is not None:
            time.sleep(0.1)             # the threads let go of it
            sock.close()
        time.sleep(seconds)
        self._open(self.port)

    def _send(self, data: bytes, addr) -> None:
        sock = self._sock
        if sock is not None:
            try:
                sock.sendto(data, addr)
            except OSError:
                pass

    def _receive(self) -> None:
        while not self._stopped.is_set():
            sock = self._sock
            if sock is None:
                time.sleep(0.01)
                continue
            try:
                data, addr = sock.recvfrom(65536)
            except (socket.timeout, OSError):
                continue
            if len(data) < 4:
                continue
            kind, _ = struct.unpack_from("<HH", data)
            now = time.monotonic()
            if kind == CONNECT:
                with self._lock:
                    self._clients[addr] = now
                    self.connections += 1
                self._send(server_info(), addr)
            elif kind == KEEPALIVE:
                with self._lock:
                    if addr in self._clients:
                        self._clients[addr] = now
            elif kind == REQUEST_MODELDEF:
                self._send(model_definitions(self.data, self._offsets), addr)
            elif kind == REQUEST:
                self._send(message(RESPONSE, struct.pack("<i", 0)), addr)
            elif kind == DISCONNECT:
                with self._lock:
                    self._clients.pop(addr, None)

    def _stream(self) -> None:
        cursor = -1
        while not self._stopped.is_set():
            now = time.monotonic_ns()
            frames, cursor = self.schedule.take(cursor, now)
            with self._lock:
                alive = time.monotonic() - CLIENT_TIMEOUT_S
                for addr in [a for a, t in self._clients.items() if t < alive]:
                    del self._clients[addr]
                clients = list(self._clients)
            for f in frames:
                packet = self.wire.frame(f.index, f.frame_number, f.mocap_time_s)
                for addr in clients:
                    self._send(packet, addr)
                self.sent += 1
            time.sleep(max(self.schedule.wait_s(cursor, time.monotonic_ns()), 0.0005))


def main(argv: list[str] | None = None) -> int:
    return serve_main(NatNetServer, "A fake Motive NatNet server replaying a C3D (tests and bench).",
                      "the rigid body's (and marker set's) name", argv)


if __name__ == "__main__":
    sys.exit(main())
