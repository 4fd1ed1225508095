"""MCAP recordings: the exact bytes of every ``read()``, with receive times, events and metadata.

One file per session (see ``docs/recording.md`` in shared): raw bytes on ``/raw/<port>`` (one message per read,
never coalesced), events on ``/events`` (JSON), decoded samples on ``/samples/<sensor>`` (JSON, a convenience copy)
and one ``imurig`` metadata record. Written unchunked and flushed at least every ``flush_interval_s`` so that a
killed process loses at most the last fraction of a second; a file cut short reads back to its last whole message.
"""
from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

from imurig.errors import InputError

RAW_TOPIC_PREFIX = "/raw/"
SAMPLES_TOPIC_PREFIX = "/samples/"
EVENTS_TOPIC = "/events"
METADATA_NAME = "imurig"
MCAP_MAGIC = b"\x89MCAP0\r\n"

_SAMPLE_SCHEMA = {
    "type": "object",
    "properties": {
        "t_s": {"type": "number", "description": "device time (s) or host time when flags has bit 2"},
        "gyro_rad_s": {"type": "array", "items": {"type": "number"}},
        "accel_m_s2": {"type": "array", "items": {"type": "number"}},
        "mag": {"type": "array", "items": {"type": "number"}},
        "counter": {"type": "integer"},
        "flags": {"type": "integer"},
    },
}


class RecordingWriter:
    """Write a session to MCAP. Times passed in are host monotonic seconds (``time.monotonic()``).

    The monotonic clock is mapped to wall time once, at start, so ``log_time`` is comparable across files yet never
    jumps with NTP adjustments.
    """

    def __init__(self, path: str | Path, metadata: dict[str, str] | None = None, flush_interval_s: float = 0.1):
        from mcap.writer import CompressionType, Writer

        self.path = Path(path)
        self._file: BinaryIO = open(self.path, "wb")
        self._writer = Writer(self._file, use_chunking=False, compression=CompressionType.NONE)
        self._writer.start(profile="", library="imurig")
        self._wall_minus_mono_ns = time.time_ns() - time.monotonic_ns()
        self._channels: dict[str, int] = {}
        self._sequence = 0
        self._flush_interval_s = flush_interval_s
        self._last_flush = time.monotonic()
        self._raw_schema = 0  # schemaless: octet stream
        self._json_schema = self._writer.register_schema("imurig.Event", "jsonschema", b"{}")
        self._sample_schema = self._writer.register_schema(
            "imurig.Sample", "jsonschema", json.dumps(_SAMPLE_SCHEMA).encode())
        if metadata:
            self._writer.add_metadata(METADATA_NAME, {k: str(v) for k, v in metadata.items()})
        self._closed = False

    def _channel(self, topic: str, encoding: str, schema_id: int) -> int:
        if topic not in self._channels:
            self._channels[topic] = self._writer.register_channel(topic, encoding, schema_id)
        return self._channels[topic]

    def log_time_ns(self, rx_time_s: float) -> int:
        """Map a host monotonic time (s) to the file's ``log_time`` (ns since the Unix epoch)."""
        return int(round(rx_time_s * 1e9)) + self._wall_minus_mono_ns

    def write_raw(self, port: str, data: bytes, rx_time_s: float) -> None:
        """Record the bytes of one ``read()`` from ``port``, verbatim."""
        channel = self._channel(RAW_TOPIC_PREFIX + port.strip("/"), "application/octet-stream", self._raw_schema)
        self._add(channel, self.log_time_ns(rx_time_s), bytes(data))

    def write_raw_log_time(self, port: str, data: bytes, log_time_ns: int) -> None:
        """Record raw bytes with an explicit ``log_time`` (ns), e.g. when converting an existing capture."""
        channel = self._channel(RAW_TOPIC_PREFIX + port.strip("/"), "application/octet-stream", self._raw_schema)
        self._add(channel, log_time_ns, bytes(data))

    def write_event(self, kind: str, rx_time_s: float | None = None, **fields) -> None:
        """Record an event (open, close, error, reconnect, baud change, mark) as JSON."""
        t = time.monotonic() if rx_time_s is None else rx_time_s
        channel = self._channel(EVENTS_TOPIC, "json", self._json_schema)
        self._add(channel, self.log_time_ns(t), json.dumps({"event": kind, **fields}).encode())

    def write_sample(self, sensor_id: str, sample_json: dict, rx_time_s: float) -> None:
        """Record a decoded sample (convenience copy; the raw channel is the truth)."""
        channel = self._channel(SAMPLES_TOPIC_PREFIX + sensor_id, "json", self._sample_schema)
        self._add(channel, self.log_time_ns(rx_time_s), json.dumps(sample_json).encode())

    def _add(self, channel: int, log_time_ns: int, data: bytes) -> None:
        self._writer.add_message(channel, log_time=log_time_ns, data=data, publish_time=log_time_ns,
                                 sequence=self._sequence)
        self._sequence += 1
        now = time.monotonic()
        if now - self._last_flush >= self._flush_interval_s:
            self._file.flush()
            self._last_flush = now

    def flush(self) -> None:
        self._file.flush()

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._writer.finish()
            self._file.close()

    def __enter__(self) -> "RecordingWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


@dataclass
class Recording:
    """What a recording holds, read back. Times are ``log_time`` in ns."""

    path: Path
    raw: dict[str, list[tuple[int, bytes]]] = field(default_factory=dict)    # port -> [(log_time_ns, bytes)]
    events: list[tuple[int, dict]] = field(default_factory=list)
    samples: dict[str, list[tuple[int, dict]]] = field(default_factory=dict)
    metadata: dict[str, str] = field(default_factory=dict)
    messages: int = 0
    truncated: bool = False            # the file ended mid-record or without its footer
    truncation_reason: str = ""

    def describe(self) -> str:
        ports = ", ".join(f"{p}: {len(c)} reads" for p, c in self.raw.items()) or "no raw channel"
        cut = f"; file was cut short ({self.truncation_reason}), recovered {self.messages} whole messages" \
            if self.truncated else ""
        return f"{self.path}: {self.messages} messages ({ports}){cut}"


def is_mcap(path: str | Path) -> bool:
    """True if the file starts with the MCAP magic."""
    with open(path, "rb") as f:
        return f.read(len(MCAP_MAGIC)) == MCAP_MAGIC


def read_recording(path: str | Path) -> Recording:
    """Read every whole message of an MCAP recording, tolerating a file that was cut short.

    Raises :class:`InputError` if the file is missing or is not MCAP.
    """
    from mcap.records import Channel, DataEnd, Footer, Message, Metadata
    from mcap.stream_reader import StreamReader

    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such recording")
    if not is_mcap(path):
        raise InputError(f"{path}: not an MCAP recording (no MCAP magic); for a plain byte capture give "
                         f"--protocol and the raw file")
    out = Recording(path=path)
    channels: dict[int, str] = {}
    saw_footer = False
    with open(path, "rb") as f:
        reader = StreamReader(f, record_size_limit=1 << 28)
        try:
            for record in reader.records:
                if isinstance(record, Channel):
                    channels[record.id] = record.topic
                elif isinstance(record, Message):
                    topic = channels.get(record.channel_id, "")
                    out.messages += 1
                    if topic.startswith(RAW_TOPIC_PREFIX):
                        out.raw.setdefault(topic[len(RAW_TOPIC_PREFIX):], []).append((record.log_time, record.data))
                    elif topic == EVENTS_TOPIC:
                        out.events.append((record.log_time, _json_or_raw(record.data)))
                    elif topic.startswith(SAMPLES_TOPIC_PREFIX):
                        out.samples.setdefault(topic[len(SAMPLES_TOPIC_PREFIX):], []).append(
                            (record.log_time, _json_or_raw(record.data)))
                elif isinstance(record, Metadata) and record.name == METADATA_NAME:
                    out.metadata.update(record.metadata)
                elif isinstance(record, (Footer, DataEnd)):
                    saw_footer = True
        except Exception as exc:  # the end of a cut file: keep what was read  # noqa: BLE001
            out.truncated = True
            out.truncation_reason = f"{type(exc).__name__}: {exc}"
    if not saw_footer and not out.truncated:
        out.truncated = True
        out.truncation_reason = "no footer"
    return out


def _json_or_raw(data: bytes) -> dict:
    try:
        return json.loads(data)
    except (ValueError, UnicodeDecodeError):
        return {"raw": data.hex()}
