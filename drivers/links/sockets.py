"""TCP and UDP links (:class:`~imurig.drivers.links.base.Link`): a TCP client (x-IMU3's TCP server, a Wi-Fi IMU, an
ESP32 printing CSV lines) and a UDP listener (x-IMU3's UDP stream, WitMotion Wi-Fi). Non-blocking sockets, read
when ``select`` says so: a TCP read is one chunk of the byte stream, a datagram is one chunk (never joined: a lost
datagram is a hole the decoder resynchronises over, and the device counter, where the protocol has one, counts it).
"""
from __future__ import annotations

import errno
import socket
import time

from imurig.drivers.links.address import LinkAddress
from imurig.drivers.links.base import LinkLost
from imurig.errors import InputError

#: the most one read takes from a TCP socket, and the largest datagram (bytes)
READ_MAX_BYTES = 65536
#: the most datagrams one read_chunks takes (the rest wait for the next pass, so that one flooded socket cannot
#: starve the other ports of a shared read loop)
MAX_DATAGRAMS_PER_READ = 512
#: the kernel's receive buffer asked for (bytes): 1 s of a 1 kHz stream of 200-byte datagrams, with room
RECEIVE_BUFFER_BYTES = 1 << 20


class _SocketLink:
    """What the two socket links share: the address, the socket, its descriptor and closing it."""

    def __init__(self, address: LinkAddress, sock: socket.socket) -> None:
        self.url = address.url
        self.address = address
        self._sock = sock

    def fileno(self) -> int:
        return self._sock.fileno()

    def close(self) -> None:
        try:
            self._sock.close()
        except OSError:
            pass


class TcpLink(_SocketLink):
    """A TCP client connected to ``address`` (:func:`open_tcp`)."""

    transport = "tcp"

    def __init__(self, address: LinkAddress, sock: socket.socket) -> None:
        super().__init__(address, sock)
        self._peer = f"{address.host}:{address.port}"

    def read_chunks(self) -> list[tuple[float, bytes]]:
        try:
            data = self._sock.recv(READ_MAX_BYTES)
        except (BlockingIOError, InterruptedError):
            return []
        except OSError as exc:            # reset by the peer, or the socket was closed under us
            raise LinkLost(f"connection to {self._peer} lost ({exc.strerror or exc})") from exc
        if not data:
            raise LinkLost(f"{self._peer} closed the connection")
        return [(time.monotonic(), data)]

    def write(self, data: bytes) -> int:
        self._sock.sendall(data)
        return len(data)

    def describe(self) -> dict:
        return {"transport": "tcp", "device": self._peer}


class UdpLink(_SocketLink):
    """A UDP socket listening on ``address`` (:func:`open_udp`); every datagram is one chunk."""

    transport = "udp"

    def __init__(self, address: LinkAddress, sock: socket.socket) -> None:
        super().__init__(address, sock)
        self.sender: tuple | None = None     # the address of the newest datagram (where write() answers)
        self.datagrams = 0

    def read_chunks(self) -> list[tuple[float, bytes]]:
        out = []
        recv = self._sock.recvfrom
        for _ in range(MAX_DATAGRAMS_PER_READ):
            try:
                data, sender = recv(READ_MAX_BYTES)
            except (BlockingIOError, InterruptedError):
                break
            except ConnectionRefusedError:   # an ICMP reply to an earlier write(): not a loss of the listener
                continue
            except OSError as exc:
                raise LinkLost(f"udp listener on port {self.address.port} failed ({exc})") from exc
            self.sender = sender
            out.append((time.monotonic(), data))
        self.datagrams += len(out)
        return out

    def write(self, data: bytes) -> int:
        """Send ``data`` to the device that sent the newest datagram (nothing before one arrived: returns 0)."""
        if self.sender is None:
            return 0
        return self._sock.sendto(data, self.sender)

    def describe(self) -> dict:
        return {"transport": "udp", "device": f"{self.address.host or '*'}:{self.address.port}"}


def open_tcp(address: LinkAddress, timeout_s: float = 2.0) -> TcpLink:
    """Connect to ``address`` (tcp) within ``timeout_s``; raises :class:`InputError` that names the host and port
    and says what to check (refused, no answer, unknown host)."""
    where = f"{address.url}"
    try:
        sock = socket.create_connection((address.host, address.port), timeout=timeout_s)
    except socket.gaierror as exc:
        raise InputError(f"{where}: unknown host {address.host!r} ({exc.strerror}); give an IP address or a name "
                         f"this machine resolves", param="port") from exc
    except ConnectionRefusedError as exc:
        raise InputError(f"{where}: connection refused: nothing listens on port {address.port} at {address.host} "
                         f"(is the device on, and its TCP server enabled on that port?)", param="port") from exc
    except (socket.timeout, TimeoutError) as exc:
        raise InputError(f"{where}: no answer from {address.host} within {timeout_s:g} s (is the device on this "
                         f"network? check its address)", param="port") from exc
    except OSError as exc:
        raise InputError(f"{where}: cannot connect to {address.host}:{address.port} ({exc.strerror or exc})",
                         param="port") from exc
    sock.setblocking(False)
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    return TcpLink(address, sock)


def open_udp(address: LinkAddress) -> UdpLink:
    """Listen on ``address`` (udp: ``host`` "" for every interface); raises :class:`InputError` for a port in use or
    an address this machine does not have."""
    family = socket.AF_INET6 if ":" in address.host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_DGRAM)
    try:
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER_BYTES)
        except OSError:
            pass
        sock.bind((address.host, address.port))
    except OSError as exc:
        sock.close()
        if exc.errno == errno.EADDRINUSE:
            raise InputError(f"{address.url}: UDP port {address.port} is in use (another program, or another "
                             f"imurig, listens on it): close it or give another port", param="port") from exc
        if exc.errno in (errno.EADDRNOTAVAIL, errno.EAFNOSUPPORT):
            raise InputError(f"{address.url}: {address.host} is not an address of this machine; give one of its "
                             f"addresses, or udp://:{address.port} for all", param="port") from exc
        if exc.errno == errno.EACCES:
            raise InputError(f"{address.url}: port {address.port} needs root; give a port above 1023",
                             param="port") from exc
        raise InputError(f"{address.url}: cannot listen ({exc.strerror or exc})", param="port") from exc
    sock.setblocking(False)
    return UdpLink(address, sock)
