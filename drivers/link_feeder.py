"""Fake network devices for tests and benchmarks: recorded chunks sent over loopback TCP or UDP at their times.

:class:`TcpDeviceServer` is a device's TCP server (x-IMU3, an ESP32 bridge): it listens on loopback, and each client
that connects gets the chunks from the start, at their recorded pace; :meth:`TcpDeviceServer.drop` closes the
connection in progress, as a device that reboots or leaves the Wi-Fi does, and the next client starts again.
:class:`UdpDeviceSender` is a device streaming datagrams at a host's port: each chunk one datagram, with datagrams
to lose or to swap with the next (Wi-Fi loss and reordering). Both keep what they sent, for the tests to compare.
"""
from __future__ import annotations

import socket
import threading
import time


class TcpDeviceServer:
    """A TCP server on ``127.0.0.1`` (``port`` 0: any free port, :attr:`port` says which) that sends ``chunks``
    (``[(t s, bytes)]``, times from the first) to each client at ``speed`` times their pace. ``drop_after_chunks``:
    close each connection after that many chunks (None: send all, then keep the connection open)."""

    def __init__(self, chunks: list[tuple[float, bytes]], speed: float = 1.0, port: int = 0,
                 drop_after_chunks: int | None = None) -> None:
        self.chunks = list(chunks)
        self.speed = float(speed)
        self.drop_after_chunks = drop_after_chunks
        self._server = socket.create_server(("127.0.0.1", port))
        self.port = self._server.getsockname()[1]
        self.url = f"tcp://127.0.0.1:{self.port}"
        self.connections = 0
        #: what each connection sent: one list of chunks per connection
        self.sent: list[list[bytes]] = []
        self._client: socket.socket | None = None
        self._closed = threading.Event()
        self._thread = threading.Thread(target=self._serve, name="tcp device", daemon=True)
        self._thread.start()

    def _serve(self) -> None:
        self._server.settimeout(0.05)           # (a close() from another thread does not wake accept())
        while not self._closed.is_set():
            try:
                client, _ = self._server.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            client.settimeout(None)
            self._client = client
            self.connections += 1
            sent: list[bytes] = []
            self.sent.append(sent)
            t0 = time.monotonic()
            first = self.chunks[0][0] if self.chunks else 0.0
            try:
                for i, (t_s, data) in enumerate(self.chunks):
                    if self.drop_after_chunks is not None and i >= self.drop_after_chunks:
                        break
                    wait = t0 + (t_s - first) / self.speed - time.monotonic()
                    if wait > 0 and self._closed.wait(wait):
                        return
                    client.sendall(data)
                    sent.append(data)
                if self.drop_after_chunks is None:
                    self._closed.wait()
            except OSError:
                pass
            finally:
                self._client = None
                client.close()

    def drop(self) -> None:
        """Close the connection in progress (the reader sees the peer close it)."""
        client = self._client
        if client is not None:
            try:
                client.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass

    def close(self) -> None:
        self._closed.set()
        self.drop()
        self._server.close()
        self._thread.join(timeout=5.0)

    def __enter__(self) -> "TcpDeviceServer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class UdpDeviceSender:
    """Sends ``chunks`` (``[(t s, bytes)]``) as datagrams to ``127.0.0.1:port`` at ``speed`` times their pace, in
    a thread started by :meth:`start`. ``lose``: indices of chunks never sent; ``swap``: indices ``i`` whose chunk
    goes after chunk ``i + 1``. :attr:`sent` holds the datagrams in the order they went."""

    def __init__(self, chunks: list[tuple[float, bytes]], port: int, speed: float = 1.0, lose: set[int] = frozenset(),
                 swap: set[int] = frozenset(), host: str = "127.0.0.1") -> None:
        order = list(range(len(chunks)))
        for i in sorted(swap):
            if i + 1 < len(order):
                order[i], order[i + 1] = order[i + 1], order[i]
        self.plan = [(chunks[min(k, j)][0], chunks[j][1]) for k, j in enumerate(order) if j not in lose]
        self.target = (host, port)
        self.speed = float(speed)
        self.sent: list[bytes] = []
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="udp device", daemon=True)

    def start(self) -> "UdpDeviceSender":
        self._thread.start()
        return self

    def _run(self) -> None:
        t0 = time.monotonic()
        first = self.plan[0][0] if self.plan else 0.0
        for t_s, data in self.plan:
            wait = t0 + (t_s - first) / self.speed - time.monotonic()
            if wait > 0 and self._stop.wait(wait):
                return
            self._sock.sendto(data, self.target)
            self.sent.append(data)

    def wait(self, timeout_s: float = 30.0) -> None:
        """Until every datagram went."""
        self._thread.join(timeout=timeout_s)

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5.0)
        self._sock.close()

    def __enter__(self) -> "UdpDeviceSender":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class UdpWriter:
    """A UDP device that writes what it is given, one datagram per :meth:`write`, to a free loopback port
    (:attr:`port_path` is its ``udp://127.0.0.1:PORT``: the reader listens there); the face of a
    :class:`~imurig.drivers.pty_feeder.PtyFeeder` that the bench's feeder process uses. A send the kernel refuses
    (nobody listens yet, a full buffer) counts its bytes in :attr:`overrun_bytes`."""

    def __init__(self) -> None:
        self.port = free_udp_port()
        self.port_path = f"udp://127.0.0.1:{self.port}"
        self.overrun_bytes = 0
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    def write(self, data: bytes) -> None:
        try:
            self._sock.sendto(data, ("127.0.0.1", self.port))
        except OSError:
            self.overrun_bytes += len(data)

    def close(self) -> None:
        self._sock.close()


def free_udp_port() -> int:
    """A UDP port on loopback nobody listens on now (for a test to hand to a listener)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]
