"""What the commands that write the standard channels share: the rig a recording names, the magnetometer units
it knows, the batch posing of its channels, and the channel list a command prints."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from imurig.drivers.recording import Recording
from imurig.drivers.sources import ReplayChannel
from imurig.errors import InputError
from imurig.rig.channels import MessageList, RigChannels, write_batch
from imurig.rig.model import Rig, default_rig, load_rig, pointers_rig, rig_from_text
from imurig.rig.stream import PoseFrame, StreamParams


def rig_metadata(rig_path: str | None) -> dict[str, str]:
    """The metadata keys that carry a rig file into a recording (``rig``: its text, ``rig_path``), so that
    ``imurig convert`` and others find the same frames later; empty without a rig file."""
    if not rig_path:
        return {}
    try:
        return {"rig": Path(rig_path).read_text(encoding="utf-8"), "rig_path": str(rig_path)}
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{rig_path}: cannot read the rig file ({exc})", param="rig") from None


def recording_rig(rec: Recording) -> Rig | None:
    """The rig a recording's metadata carries (``rig``, the rig file's text), or None when it has none. A rig
    text that does not validate raises :class:`InputError` naming the recording and what to do."""
    text = rec.metadata.get("rig")
    if not text:
        return None
    source = f"{rec.path} (metadata rig, from {rec.metadata.get('rig_path', 'the rig file')})"
    try:
        return rig_from_text(text, source)
    except InputError as exc:
        raise InputError(f"{exc}; give the rig with --rig", param="rig") from None


def choose_rig(rig_path: str | None, rec: Recording | None) -> tuple[Rig | None, str | None]:
    """The rig to pose with: the file given, else the recording's own; and how to name it in messages."""
    if rig_path:
        return load_rig(rig_path), rig_path
    rig = recording_rig(rec) if rec is not None else None
    return rig, (f"{rec.path} (its rig)" if rig is not None else None)


def recorded_ports(rec: Recording) -> list[str]:
    """``SENSOR=PORT`` for each sensor a live recording names (metadata ``sensors`` and ``ports``, in order)."""
    sensors = [s for s in rec.metadata.get("sensors", "").split(",") if s]
    ports = [p for p in rec.metadata.get("ports", "").split(",") if p]
    return [f"{s}={p}" for s, p in zip(sensors, ports)] if len(sensors) == len(ports) else []


def mag_units(rec: Recording | None, channels: dict[str, ReplayChannel]) -> dict[str, str]:
    """Sensor id -> magnetometer unit where the recording says what its device's unit really is (metadata
    ``mag_unit:<port>`` or ``mag_unit``), overriding what the decoder reports (Xsens: ``au``)."""
    if rec is None:
        return {}
    meta = rec.metadata
    out = {}
    for sensor, ch in channels.items():
        unit = meta.get(f"mag_unit:{ch.capture.port}") or meta.get("mag_unit")
        if unit:
            out[sensor] = unit
    return out


@dataclass
class Posed:
    """A recording's channels posed in batch: the rig, the decoded channels, the poses and the standard channels'
    messages (in :class:`MessageList` order), and the log time of host time 0 (ns)."""

    rig: Rig
    channels: dict[str, ReplayChannel]
    params: StreamParams
    frame: PoseFrame
    messages: MessageList
    offset_ns: int
    notes: list[str]


def pose_channels(channels: dict[str, ReplayChannel], rig: Rig | None, params: StreamParams, offset_ns: int,
                  units: dict[str, str] | None = None) -> Posed:
    """The standard channels of decoded channels (sensor id -> channel), posed in batch with ``rig`` (default:
    a unit pointer per sensor). ``offset_ns``: the log time (ns) of the channels' host time 0."""
    sensors = list(channels)
    if rig is None:
        rig = default_rig(sensors[0]) if len(sensors) == 1 else pointers_rig(sensors)
    messages = MessageList()
    writer = RigChannels(rig, [messages], units)
    blocks = {s: channels[s].block for s in rig.sensors}
    to_host = {s: channels[s].to_host for s in rig.sensors}
    frame = write_batch(writer, blocks, params, to_host, offset_ns)
    return Posed(rig, channels, params, frame, messages, offset_ns, writer.notes)


def channel_lines(rec: Recording) -> list[str]:
    """The channel list of a recording: topic, schema, encoding and message count, one line each."""
    width = max((len(t) for t in rec.channels), default=0)
    out = []
    for topic, info in rec.channels.items():
        schema = info.schema.name if info.schema is not None else "(no schema)"
        out.append(f"  {topic:<{width}}  {schema} ({info.message_encoding}): {info.messages} messages")
    return out
