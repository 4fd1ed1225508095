"""A recording's rig: the rig it carries (or the file given), which of its ports drives each rig sensor, the
magnetometer units it knows, and its channels posed in batch with the standard channels' messages (:class:`Posed`)."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

from imurig.drivers.ports import default_sensor_id, sensor_ports
from imurig.drivers.recording import Recording
from imurig.drivers.sources import ReplayChannel
from imurig.errors import InputError
from imurig.rig.channels.writer import MessageList, RigChannels, write_batch
from imurig.rig.model import Rig, default_rig, load_rig, pointers_rig, rig_from_text
from imurig.rig.stream import PoseFrame, StreamParams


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


def recording_sensor_ports(rec: Recording) -> dict[str, str]:
    """{sensor id: raw channel} of the sensors a live recording names (metadata ``sensors`` and ``ports``, as
    ``imurig live``/``record`` write them), each port resolved to the recording's raw channel; a named port the
    recording holds no bytes of is left out."""
    from imurig.drivers.capture import find_channel

    out = {}
    for item in recorded_ports(rec):
        sensor, _, port = item.partition("=")
        try:
            out[sensor] = find_channel(rec, port, rec.path)
        except InputError:
            continue
    return out


def rig_channels(rec: Recording, rig: Rig, given: dict[str, str], rig_path: str | None) -> dict[str, str]:
    """{rig sensor id: raw channel} of a recording for every sensor of ``rig``, in the rig's order: the ``--port
    SENSOR=PORT`` given (a rig of one sensor takes one bare port), else the port the recording itself names for the
    sensor (metadata of ``imurig live``/``record``), else the port named like the sensor. Raises
    :class:`InputError` naming the sensors without a port and the ports (and sensors) the recording has."""
    from imurig.drivers.capture import find_channel

    sensors = list(rig.sensors)
    if len(sensors) == 1 and len(given) == 1:
        given = {sensors[0]: next(iter(given.values()))}
    unknown = [s for s in given if s not in sensors]
    if unknown:
        raise InputError(f"--port: {', '.join(unknown)} is not a sensor of {rig_path} (its sensors: "
                         f"{', '.join(sensors)}); write SENSOR=PORT")
    out = {s: find_channel(rec, port, rec.path) for s, port in given.items()}
    if len(set(out.values())) != len(out):
        raise InputError("--port: the same port drives two sensors")
    names = sorted(rec.raw)        # (a recording lists its ports in the order their first reads came)
    recorded = recording_sensor_ports(rec)
    by_name = {default_sensor_id(n): n for n in names}
    for sensor in sensors:
        for port in (recorded.get(sensor), by_name.get(sensor)):
            if sensor not in out and port is not None and port not in out.values():
                out[sensor] = port
    if len(sensors) == 1 and not out and len(names) == 1:
        out[sensors[0]] = names[0]                 # one sensor, one port: nothing to choose
    missing = [s for s in sensors if s not in out]
    if missing:
        free = [n for n in names if n not in out.values()] or names
        named = f" (recorded as sensors {', '.join(f'{s}={p}' for s, p in recorded.items())})" if recorded else ""
        example = " ".join(f"--port {s}={p}" for s, p in zip(missing, free))
        raise InputError(f"{rec.path}: the recording has no port for sensor{'s' if len(missing) > 1 else ''} "
                         f"{', '.join(missing)} of {rig_path}; its ports: {', '.join(names)}{named}; say which port "
                         f"drives {'each' if len(missing) > 1 else 'it'}, e.g. {example}")
    return {s: out[s] for s in sensors}


def sensor_channels(log: str | Path, ports: Sequence[str], rig: Rig | None, rig_path: str | None,
                    rec: Recording | None = None) -> dict[str, str | None] | None:
    """Sensor id -> raw channel to replay of the recording or capture ``log`` (one channel: ``{sensor: port or
    None}``), or None for every port of the recording, each its own sensor: what ``imurig replay`` replays for the
    ``--port`` values ``ports`` and the rig. Several channels replay together for several ports or a rig with
    several sensors. A rig's sensors take the ``SENSOR=PORT`` given, else the port a live recording names for them
    (its metadata), else the port named like them (:func:`rig_channels`). ``rec``: the recording already read (else
    it is read when the answer needs it). Raises :class:`InputError` saying how to map what is missing."""
    from imurig.drivers.capture import find_channel
    from imurig.drivers.recording import is_mcap, read_recording

    sensors = rig.sensors if rig is not None else ()
    given = sensor_ports(ports)                        # checked as everywhere
    if len(sensors) == 1 and len(given) > 1:
        raise InputError(f"{rig_path}: the rig has one sensor ({sensors[0]}); give one --port, or a rig with a "
                         f"sensor per port")
    if not sensors and len(given) <= 1:
        return dict(given) or None                     # None: the recording's ports, each its own sensor
    if rec is None and not (Path(log).is_file() and is_mcap(log)):
        if len(sensors) > 1 or len(given) > 1:
            raise InputError(f"{log}: a raw byte capture holds one port; several sensors need an .mcap recording")
        return {sensors[0]: next(iter(given.values()), None)}
    if len(sensors) == 1 and given:
        return {sensors[0]: next(iter(given.values()))}
    if rec is None:
        rec = read_recording(log, keep_decoded=False)
    if not sensors:
        given = {sensor: find_channel(rec, port, str(log)) for sensor, port in given.items()}
        if len(set(given.values())) != len(given):
            raise InputError("--port: the same port drives two sensors")
        return given
    if not rec.raw:                                    # open_replay says what the file lacks
        return {s: None for s in sensors} if len(sensors) == 1 else {s: s for s in sensors}
    return rig_channels(rec, rig, given, rig_path)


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
