"""The front door of ``--serve``: a TCP relay that lets clients of the older name of the Foxglove WebSocket protocol
in.

foxglove-sdk's server (0.30) accepts only the subprotocol ``foxglove.sdk.v1`` and answers HTTP 400 to a client that
offers only ``foxglove.websocket.v1``, the name the protocol was published under (foxglove/ws-protocol) and the one
Lichtblick and Foxglove releases before the SDK offer. Foxglove says the two are the same protocol under two names,
so the relay renames it in the opening handshake and passes every byte after it unchanged: the request's
``Sec-WebSocket-Protocol: foxglove.websocket.v1`` goes on as ``foxglove.sdk.v1``, the server's answer comes back as
``foxglove.websocket.v1`` (the handshake's accept key does not depend on the subprotocol). A client that offers
``foxglove.sdk.v1`` is passed through as it is.

The SDK's server listens on a free loopback port; the relay listens where ``--serve`` says.
"""
from __future__ import annotations

import socket
import threading

SDK_SUBPROTOCOL = "foxglove.sdk.v1"
LEGACY_SUBPROTOCOL = "foxglove.websocket.v1"
#: an opening handshake longer than this, or slower than HANDSHAKE_TIMEOUT_S, is not a WebSocket client's
MAX_HEAD_BYTES = 64 * 1024
HANDSHAKE_TIMEOUT_S = 10.0
_HEADER = b"sec-websocket-protocol"


def rename_offer(head: bytes) -> tuple[bytes, bool]:
    """An HTTP request head (up to, not including, its blank line) with an offer of only the legacy subprotocol
    renamed to the SDK's, and whether it was renamed. Any other request comes back unchanged."""
    lines = head.split(b"\r\n")
    found, offered = [], []
    for i, line in enumerate(lines[1:], 1):
        name, sep, value = line.partition(b":")
        if sep and name.strip().lower() == _HEADER:
            found.append(i)
            offered += [v.strip() for v in value.decode("latin-1").split(",") if v.strip()]
    if SDK_SUBPROTOCOL in offered or LEGACY_SUBPROTOCOL not in offered:
        return head, False
    lines[found[0]] = b"Sec-WebSocket-Protocol: " + SDK_SUBPROTOCOL.encode()
    return b"\r\n".join(line for i, line in enumerate(lines) if i not in found[1:]), True


def rename_answer(head: bytes) -> bytes:
    """The server's response head with the SDK subprotocol it chose renamed back to the legacy one."""
    lines = head.split(b"\r\n")
    for i, line in enumerate(lines[1:], 1):
        name, sep, value = line.partition(b":")
        if sep and name.strip().lower() == _HEADER and value.strip() == SDK_SUBPROTOCOL.encode():
            lines[i] = b"Sec-WebSocket-Protocol: " + LEGACY_SUBPROTOCOL.encode()
    return b"\r\n".join(lines)


def _read_head(sock: socket.socket) -> tuple[bytes, bytes] | None:
    """(head without its blank line, the bytes read after it), or None if the peer closed or sent no head."""
    data = b""
    while b"\r\n\r\n" not in data:
        if len(data) > MAX_HEAD_BYTES:
            return None
        chunk = sock.recv(4096)
        if not chunk:
            return None
        data += chunk
    head, _, rest = data.partition(b"\r\n\r\n")
    return head, rest


def _pipe(src: socket.socket, dst: socket.socket) -> None:
    """Copy ``src`` to ``dst`` until either end closes, then close both (the other direction's pipe ends too)."""
    try:
        while chunk := src.recv(65536):
            dst.sendall(chunk)
    except OSError:
        pass
    finally:
        for s in (src, dst):
            try:
                s.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            s.close()


class SubprotocolFront:
    """Listens at ``host:port`` (port 0: a free one, see :attr:`port`) and relays each connection to the server at
    ``backend`` (a loopback ``(host, port)``), renaming the legacy subprotocol in the handshake. Raises
    :class:`OSError` when it cannot listen there."""

    def __init__(self, host: str, port: int, backend: tuple[str, int]) -> None:
        family = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE)[0][0]
        self._listener = socket.create_server((host, port), family=family)
        self._listener.settimeout(0.2)            # accept() wakes to see close()
        self.port = self._listener.getsockname()[1]
        self.backend = backend
        self.renamed = 0                          # connections let in under the legacy name
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, name="serve-front", daemon=True)
        self._thread.start()

    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                client, _ = self._listener.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            threading.Thread(target=self._relay, args=(client,), name="serve-relay", daemon=True).start()

    def _relay(self, client: socket.socket) -> None:
        server = None
        try:
            client.settimeout(HANDSHAKE_TIMEOUT_S)
            got = _read_head(client)
            if got is None:
                client.close()
                return
            head, rest = got
            head, renamed = rename_offer(head)
            server = socket.create_connection(self.backend, timeout=HANDSHAKE_TIMEOUT_S)
            server.sendall(head + b"\r\n\r\n" + rest)
            answer = _read_head(server)
            if answer is None:
                raise OSError("the server closed during the handshake")
            head, rest = answer
            if renamed:
                head = rename_answer(head)
                self.renamed += 1
            client.sendall(head + b"\r\n\r\n" + rest)
            client.settimeout(None)
            server.settimeout(None)
        except OSError:
            for s in (client, server):
                if s is not None:
                    s.close()
            return
        threading.Thread(target=_pipe, args=(server, client), name="serve-relay-out", daemon=True).start()
        _pipe(client, server)

    def close(self) -> None:
        """Stop accepting (relayed connections end when the server closes them)."""
        self._stop.set()
        self._listener.close()
        self._thread.join(2.0)
