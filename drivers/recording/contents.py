"""What a recording holds, read back: its raw reads, events, samples, other channels and metadata, and what was
damaged or cut (:class:`Recording`, :class:`Hole`, :class:`ChannelInfo`)."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from imurig.drivers.recording.codec import ChannelSchema


@dataclass
class ChannelInfo:
    """One channel of a recording as read back: its message encoding, its schema (None: schemaless) and how many
    of its messages were recovered."""

    topic: str
    message_encoding: str
    schema: ChannelSchema | None
    messages: int = 0


@dataclass
class Hole:
    """A span of a recording that could not be read and was skipped: bytes ``[start_byte, end_byte)``, why
    (``reason``, naming the first damaged record and its byte) and how many damaged records it spans. ``kind`` is
    ``"data"`` (messages were lost: those logged from ``lost_first_ns`` to ``lost_last_ns`` when the summary's
    chunk index says so, else somewhere after ``before_ns``, the last message read before it) or ``"metadata"``
    (the metadata record: no message lost)."""

    start_byte: int
    end_byte: int
    reason: str
    kind: str = "data"
    records: int = 1
    before_ns: int | None = None
    after_ns: int | None = None
    lost_first_ns: int | None = None
    lost_last_ns: int | None = None

    def describe(self, origin_ns: int | None) -> str:
        """One line; times in s from ``origin_ns`` (the recording's first message)."""
        where = f"bytes {self.start_byte}-{self.end_byte}"
        if self.kind == "metadata":
            return (f"the metadata record at {where} is damaged ({self.reason}): the recording's metadata (imurig "
                    f"version, host, command line, protocol, ports, rig) is lost; no message is lost with it")

        def s(t):
            return "?" if t is None or origin_ns is None else f"{(t - origin_ns) * 1e-9:.3f} s"

        records = f"{self.records} damaged records, the first: " if self.records > 1 else ""
        if self.lost_first_ns is not None:
            when = f"the messages logged from {s(self.lost_first_ns)} to {s(self.lost_last_ns)} are lost"
        else:
            when = f"the messages logged between {s(self.before_ns)} and {s(self.after_ns)} are lost"
        return f"hole at {where} skipped ({records}{self.reason}): {when}"


@dataclass
class Recording:
    """What a recording holds, read back. Times are ``log_time`` in ns.

    ``truncated`` is True when the file did not end with its footer: cut short (a crash) or damaged from some
    byte on to its end (``truncation_reason`` says which and where). Everything before that point is in the
    lists; ``recovered_bytes`` of ``file_bytes`` were read as whole records. ``holes`` are the damaged spans
    skipped inside the file, each with what it lost (:class:`Hole`); everything around them is in the lists.
    """

    path: Path
    raw: dict[str, list[tuple[int, bytes]]] = field(default_factory=dict)    # port -> [(log_time_ns, bytes)]
    events: list[tuple[int, dict]] = field(default_factory=list)
    samples: dict[str, list[tuple[int, dict]]] = field(default_factory=dict)
    metadata: dict[str, str] = field(default_factory=dict)
    messages: int = 0
    truncated: bool = False            # the file ended mid-record, without its footer, or turned into garbage
    truncation_reason: str = ""
    file_bytes: int = 0
    recovered_bytes: int = 0           # bytes from the start up to the end of the last whole record
    first_log_time_ns: int | None = None
    last_log_time_ns: int | None = None
    other_messages: int = 0            # messages on the other channels (ROS 2, ...): in ``other`` when kept
    other: dict[str, list[tuple[int, bytes]]] = field(default_factory=dict)   # topic -> [(log_time_ns, bytes)]
    channels: dict[str, ChannelInfo] = field(default_factory=dict)            # topic -> what it is, how many
    notes: list[str] = field(default_factory=list)
    holes: list[Hole] = field(default_factory=list)

    @property
    def damaged(self) -> bool:
        """True when anything was skipped: a hole, or a cut or damaged end."""
        return self.truncated or bool(self.holes)

    @property
    def lost_messages(self) -> bool:
        """True when messages may be missing: a hole of data, or a cut that is not only in the summary."""
        return any(h.kind == "data" for h in self.holes) or (
            self.truncated and not self.truncation_reason.startswith("summary section"))

    def damage_lines(self) -> list[str]:
        """One line per hole (``"<file>: hole at bytes A-B skipped (why): the messages logged from .. to .. are
        lost"``), for the commands to print."""
        return [f"{self.path}: {h.describe(self.first_log_time_ns)}" for h in self.holes]

    def report_lines(self) -> list[str]:
        """What a command says about a damaged or unusual file: :meth:`describe`, then a line per hole; empty for a
        sound file."""
        if not (self.damaged or self.notes):
            return []
        return [self.describe(), *self.damage_lines()]

    def damage_text(self) -> str:
        """Where the file is damaged, in one line (the cut, else the first hole), for an error that ends a read."""
        parts = []
        if self.holes:
            h = self.holes[0]
            first = f"{h.records} damaged records, the first: " if h.records > 1 else ""
            more = f" and {len(self.holes) - 1} more holes" if len(self.holes) > 1 else ""
            parts.append(f"damaged at bytes {h.start_byte}-{h.end_byte} ({first}{h.reason}){more}")
        if self.truncated:
            at = max([self.recovered_bytes] + [h.end_byte for h in self.holes])
            parts.append(f"damaged from byte {at} on: {self.truncation_reason}")
        return "; ".join(parts) or "not damaged"

    @property
    def span_s(self) -> float:
        """Log time from the first to the last recovered message, s."""
        if self.first_log_time_ns is None or self.last_log_time_ns is None:
            return 0.0
        return (self.last_log_time_ns - self.first_log_time_ns) * 1e-9

    def protocol_for(self, port: str) -> str | None:
        """The wire protocol of ``port`` (a raw channel, with or without its leading ``/``), or None when the
        recording does not say. The one place that reads it, in this order: the ``protocol`` of the port's last
        open event; the metadata's ``protocol:<port>``; its comma-separated ``protocol`` matched by position with
        ``ports`` (or ``port``); a ``protocol`` that names one protocol for every port."""
        key = port.strip("/")
        for _, event in reversed(self.events):
            if isinstance(event, dict) and event.get("event") == "open" \
                    and str(event.get("port", key)).strip("/") == key \
                    and isinstance(event.get("protocol"), str) and event["protocol"]:
                return event["protocol"]
        meta = self.metadata
        if meta.get(f"protocol:{key}"):
            return meta[f"protocol:{key}"]
        protocols = [p.strip() for p in meta.get("protocol", "").split(",")]
        ports = [p.strip().strip("/") for p in (meta.get("ports") or meta.get("port") or "").split(",")]
        if len(protocols) > 1 and len(protocols) == len(ports) and key in ports:
            return protocols[ports.index(key)] or None
        named = {p for p in protocols if p}
        return named.pop() if len(named) == 1 else None   # "xsens,xsens" is xsens; two names and no match: unknown

    def describe(self) -> str:
        """One line: messages per port and, for a damaged file, what was cut and how much was recovered."""
        ports = ", ".join(f"{p}: {len(c)} reads" for p, c in self.raw.items()) or "no raw channel"
        text = f"{self.path}: {self.messages} messages ({ports}), {self.span_s:.3f} s"
        if self.truncated:
            text += (f"; file was cut short ({self.truncation_reason}); recovered {self.messages} whole messages, "
                     f"{self.recovered_bytes} of {self.file_bytes} bytes, {self.span_s:.3f} s of data")
        if self.holes:
            lost = sum(1 for h in self.holes if h.kind == "data")
            n = len(self.holes)
            text += (f"; {n} damaged span{'s' * (n > 1)} skipped, {lost} with messages lost (one line each below), "
                     f"everything else read")
        for note in self.notes:
            text += f"; {note}"
        return text


def channel_lines(rec: Recording) -> list[str]:
    """The channel list of a recording: topic, schema, encoding and message count, one line each."""
    width = max((len(t) for t in rec.channels), default=0)
    out = []
    for topic, info in rec.channels.items():
        schema = info.schema.name if info.schema is not None else "(no schema)"
        out.append(f"  {topic:<{width}}  {schema} ({info.message_encoding}): {info.messages} messages")
    return out
