"""The live web view: a Foxglove WebSocket server (foxglove-sdk) that streams the standard channels as they are
made, so that Foxglove (the web app or the desktop app, ``Open connection`` -> ``Foxglove WebSocket`` ->
``ws://HOST:PORT``; Lichtblick and older Foxglove releases, which offer the protocol's older name
``foxglove.websocket.v1``, connect too: see :mod:`imurig.cli.serve_front`) on another machine shows the rig's transforms
in its 3D panel and the IMU messages in its plots.

A sink of :mod:`imurig.rig.channels.writer` (``write_message``): each topic becomes a channel of the server with its
ROS 2 schema, each message is logged with its log time. ``/tf_static`` is sent when it is made, again to a client
that subscribes later (the server keeps no history of its own), and again every :data:`LATCHED_REPEAT_S`: the
server's queue to a slow client drops its oldest messages when full, and a static transform lost that way would
never come back.
"""
from __future__ import annotations

import ipaddress
import threading
import time

from imurig.errors import InputError

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765
#: topics whose last message is sent again to every client that subscribes (what tf2 calls latched)
LATCHED = ("/tf_static",)
#: seconds between repeats of the latched messages (same bytes and log time; viewers take a repeat as the same)
LATCHED_REPEAT_S = 1.0


def parse_address(text: str | None) -> tuple[str, int]:
    """``HOST:PORT``, ``HOST``, ``:PORT`` or ``[IPv6]:PORT`` (None: localhost, port 8765); port 0 picks a free one."""
    if not text:
        return DEFAULT_HOST, DEFAULT_PORT
    host, port = text, str(DEFAULT_PORT)
    if text.startswith("["):
        close = text.find("]")
        if close < 0 or text[close + 1:close + 2] not in ("", ":"):
            raise InputError(f"--serve {text!r}: write [IPv6]:PORT, e.g. [::1]:8765")
        host, port = text[1:close], text[close + 2:] or port
    elif text.count(":") == 1:
        host, port = text.split(":")
    host = host or DEFAULT_HOST
    if not port.isdigit() or int(port) > 65535:
        raise InputError(f"--serve {text!r}: the port must be a number 0-65535 (0: any free port), e.g. "
                         f"{DEFAULT_HOST}:{DEFAULT_PORT}")
    return host, int(port)


def is_loopback(host: str) -> bool:
    """True for an address only this machine reaches (127.x, ::1, localhost)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class FoxgloveServer:
    """A Foxglove WebSocket server at ``host:port`` (port 0: a free one, see :attr:`port`) fed as a sink.

    Raises :class:`InputError` naming the address when it cannot listen there (in use, not this machine's),
    and when foxglove-sdk is not installed.
    """

    def __init__(self, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT, name: str = "imurig",
                 latched_repeat_s: float = LATCHED_REPEAT_S) -> None:
        try:
            import foxglove
        except ImportError:
            raise InputError("--serve needs foxglove-sdk: pip install foxglove-sdk (or imurig[all])") from None
        self._foxglove = foxglove
        self._context = foxglove.Context()
        self._channels: dict[str, object] = {}
        self._latched: dict[str, tuple[bytes, int]] = {}
        self._lock = threading.Lock()
        self._latched_sent_s = time.monotonic()
        self.latched_repeat_s = latched_repeat_s
        self.host = host
        self.subscriptions = 0
        # The SDK's server on a free loopback port, behind a relay at the address asked for that also lets in
        # clients of the protocol's older name (foxglove.websocket.v1: Lichtblick, Foxglove before the SDK).
        from imurig.cli.serve_front import SubprotocolFront

        try:
            self._server = foxglove.start_server(name=name, host="127.0.0.1", port=0, context=self._context,
                                                 server_listener=_listener(self))
        except Exception as exc:  # noqa: BLE001 - the SDK's own error type for a socket it cannot bind
            raise InputError(f"--serve {host}:{port}: cannot start the server ({exc})") from None
        try:
            self._front = SubprotocolFront(host, port, ("127.0.0.1", self._server.port))
        except OSError as exc:
            self._server.stop()
            raise InputError(f"--serve {host}:{port}: cannot listen there ({exc.strerror or exc})") from None
        self.port = self._front.port

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"ws://{host}:{self.port}"

    def declare(self, topics) -> None:
        """Make the channels of ``topics`` (``(topic, message_encoding, schema)``) before any client connects.

        A channel made while a client is connected is advertised to it at once, and foxglove-sdk (0.30) may handle
        that client's subscription before it has noted the channel as advertised: it answers "Unknown channel ID"
        and the client gets nothing on that topic (seen here under load on ``/tf_static``). Channels that exist when
        a client connects are advertised before its messages are read."""
        with self._lock:
            for topic, message_encoding, schema in topics:
                self._channel(topic, message_encoding, schema)

    def _channel(self, topic: str, message_encoding: str, schema):
        """``topic``'s channel, made the first time (call with the lock held)."""
        channel = self._channels.get(topic)
        if channel is None:
            fg = self._foxglove
            fg_schema = None if schema is None else fg.Schema(name=schema.name, encoding=schema.encoding,
                                                               data=schema.data)
            channel = self._channels[topic] = fg.Channel(topic, schema=fg_schema, message_encoding=message_encoding,
                                                         context=self._context)
        return channel

    def write_message(self, topic: str, data: bytes, log_time_ns: int, message_encoding: str, schema=None) -> None:
        """Log one message on ``topic`` (its channel is made with ``schema`` the first time)."""
        with self._lock:
            channel = self._channel(topic, message_encoding, schema)
            if topic in LATCHED:
                self._latched[topic] = (data, int(log_time_ns))
            now = time.monotonic()
            repeat = [(self._channels[t], m) for t, m in self._latched.items() if t != topic] \
                if now - self._latched_sent_s >= self.latched_repeat_s else []   # (not the one sent just now)
            if repeat:
                self._latched_sent_s = now
        channel.log(data, log_time=int(log_time_ns))
        for latched_channel, (latched_data, latched_ns) in repeat:
            latched_channel.log(latched_data, log_time=latched_ns)

    def _subscribed(self, topic: str) -> None:
        with self._lock:
            self.subscriptions += 1
            latched = self._latched.get(topic)
            channel = self._channels.get(topic)
        if latched is not None and channel is not None:
            channel.log(latched[0], log_time=latched[1])

    def close(self) -> None:
        """Stop serving (clients see the connection close)."""
        self._front.close()
        self._server.stop()


def _listener(server: FoxgloveServer):
    """The server's callbacks: a subscription re-sends a latched topic (the SDK's protocol class does the rest)."""
    from foxglove.websocket import ServerListener

    class Listener(ServerListener):
        def on_subscribe(self, client, channel) -> None:
            server._subscribed(channel.topic)

    return Listener()
