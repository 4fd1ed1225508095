"""``imurig convert`` as one library call: a recording, a raw byte capture or either's poses from one file to
another (samples CSV, a recording with the standard channels, a clean copy of a cut or damaged recording, Rerun).

What the command says goes through ``say`` (one line each, in order); :func:`convert_file` returns the channel
list of a recording it wrote, to print as it is.
"""
from __future__ import annotations

from pathlib import Path
from typing import Callable, Sequence

from imurig.drivers.capture import SYNTHETIC_BAUD, SYNTHETIC_CHUNK_BYTES, Capture, decode_capture, open_capture
from imurig.drivers.inputs import capture_protocol
from imurig.drivers.protocols import make_decoder
from imurig.drivers.recording import Recording, channel_lines, is_mcap, read_recording, rig_metadata, session_metadata
from imurig.drivers.recording.rewrite import capture_entries, write_entries
from imurig.drivers.recording.rewrite import write_recording as write_copy
from imurig.drivers.samples_csv import write_samples_csv
from imurig.errors import InputError
from imurig.rig.applied_calibration import describe_rig
from imurig.rig.channels.recording_rig import (
    Posed,
    choose_rig,
    mag_units,
    pose_channels,
    recorded_ports,
    sensor_channels,
)
from imurig.rig.channels.writer import is_standard_topic
from imurig.rig.estimate.estimators import AUTO_ESTIMATOR, resolve_estimator
from imurig.rig.stream import StreamParams

DEFAULT_ESTIMATOR = "auto"          # as imurig live runs it
DEFAULT_BIAS = "auto"

def channel_params(estimator: str | None = None, bias: str | None = None) -> StreamParams:
    """The stream settings of the standard channels: live's defaults (what a replay of the recording would show),
    ``estimator`` (default :data:`DEFAULT_ESTIMATOR`) and ``bias`` (default :data:`DEFAULT_BIAS`, found online)."""
    return StreamParams.from_options(estimator or DEFAULT_ESTIMATOR, bias or DEFAULT_BIAS)


def pose_recording(rec: Recording, params: StreamParams, rig_path: str | None = None, ports: Sequence[str] = (),
                   protocol: str | None = None) -> Posed:
    """A recording's channels decoded and posed: the rig file given, else the one it carries, else a pointer per
    port; its sensors matched to the ports as ``imurig replay`` matches them
    (:func:`~imurig.rig.channels.recording_rig.sensor_channels`;
    ``ports``: ``SENSOR=PORT``; default the sensors a live recording names)."""
    from imurig.drivers.sources import open_replay

    rig, rig_name = choose_rig(rig_path, rec)
    ports = list(ports) or (recorded_ports(rec) if rig is not None and len(rig.sensors) > 1 else [])
    mapping = sensor_channels(rec.path, ports, rig, rig_name, rec=rec)
    channels = open_replay(rec.path, mapping, protocol).channels
    offset_ns = min(rec.raw[ch.capture.port][0][0] for ch in channels.values())
    return pose_channels(channels, rig, params, offset_ns, mag_units(rec, channels))


def pose_capture(path: str, capture: Capture, protocol: str, params: StreamParams,
                 rig_path: str | None = None) -> Posed:
    """A raw capture's samples posed (its one port drives the rig's one sensor, or a pointer); log times from the
    file's modification time."""
    from imurig.drivers.sources import decode_channels

    rig, _ = choose_rig(rig_path, None)
    sensor = rig.sensors[0] if rig is not None and len(rig.sensors) == 1 else capture.port
    if rig is not None and len(rig.sensors) > 1:
        raise InputError(f"{rig_path}: a raw byte capture holds one port; the rig has {len(rig.sensors)} sensors",
                         param="rig")
    channels = decode_channels(path, {sensor: capture}, protocol)
    return pose_channels(channels, rig, params, Path(path).stat().st_mtime_ns)


class _Convert:
    """One conversion's options and its voice (``say``)."""

    def __init__(self, input: str, out: Path, say: Callable[[str], None], protocol: str | None,
                 ports: Sequence[str], baud: int, chunk_bytes: int, rig_path: str | None, estimator: str | None,
                 bias: str | None) -> None:
        self.input, self.out, self.say = input, out, say
        self.protocol, self.ports, self.baud, self.chunk_bytes = protocol, list(ports), baud, chunk_bytes
        self.rig_path, self.estimator, self.bias = rig_path, estimator, bias

    @property
    def asked_for_channels(self) -> bool:
        """True when the standard channels are asked to be computed anew (a rig, an estimator or a bias given)."""
        return bool(self.rig_path or self.estimator or self.bias)

    def params(self) -> StreamParams:
        return channel_params(self.estimator, self.bias)

    def pose_recording(self, rec: Recording) -> Posed:
        return pose_recording(rec, self.params(), self.rig_path, self.ports, self.protocol)

    def pose_capture(self, capture: Capture, protocol: str) -> Posed:
        return pose_capture(self.input, capture, protocol, self.params(), self.rig_path)

    def try_to_pose(self, pose, done: str) -> Posed | None:
        """``pose()``, or None when the data cannot be posed (no protocol named, too few samples): the file is then
        ``done`` without the standard channels, and says so. When asked for them, the error stands."""
        try:
            return pose()
        except InputError as exc:
            if self.asked_for_channels:
                raise
            self.say(f"{self.input}: {done} without standard channels: {exc}")
            return None

    def channels_meta(self, posed: Posed, meta: dict) -> None:
        name = posed.params.estimator
        if name == AUTO_ESTIMATOR:        # say what ran: the one each sensor resolved to
            ran = sorted({resolve_estimator(name, posed.channels[s].block.accel_m_s2 is not None)
                          for s in posed.rig.sensors if s in posed.channels})
            name = f"auto ({', '.join(ran)})"
        meta["standard_channels"] = (f"estimator {name}, bias {self.bias or DEFAULT_BIAS}, rig "
                                     f"{self.rig_path or posed.rig.name or 'default'}, "
                                     f"{describe_rig(posed.rig.calibrations, posed.rig.sensors)}")
        self.say(f"{self.input}: standard channels by {meta['standard_channels']}")
        meta.update(rig_metadata(self.rig_path))

    def to_csv(self, capture: Capture) -> None:
        protocol, detected = capture_protocol(capture, self.protocol)
        if detected:
            self.say(detected)
        decoder = make_decoder(protocol, sensor_id=capture.port)
        samples = decode_capture(capture, decoder)
        if self.out.parent and not self.out.parent.exists():
            raise InputError(f"{self.out}: folder {self.out.parent} does not exist")
        with open(self.out, "w", newline="") as f:
            rows = write_samples_csv(f, samples)
        self.say(f"{self.input}: {rows} gyro samples written to {self.out}; {decoder.stats.summary()}")

    def capture_recording(self, capture: Capture, protocol: str) -> list[str]:
        """A raw capture as a recording: reads with synthetic times, the decoded samples at their read's time, and
        the standard channels."""
        start_ns = Path(self.input).stat().st_mtime_ns
        meta = session_metadata(protocol=protocol, port=capture.port, source=str(self.input), synthetic_times="true",
                                synthetic_baud=self.baud, synthetic_chunk_bytes=self.chunk_bytes)
        posed = self.try_to_pose(lambda: self.pose_capture(capture, protocol), "written")
        if posed is not None:
            self.channels_meta(posed, meta)
        decoder = make_decoder(protocol, sensor_id=capture.port)
        opened = {"event": "open", "port": capture.port, "protocol": protocol, "baud": self.baud,
                  "device": f"raw capture {Path(self.input).name} (synthetic receive times)"}
        entries, n_samples = capture_entries(capture.chunks, capture.port, decoder, start_ns, opened)
        write_entries(self.out, meta, entries, posed.messages.messages if posed is not None else [])
        for note in posed.notes if posed is not None else ():
            self.say(note)
        self.say(f"{self.input}: {len(capture.chunks)} reads, {capture.n_bytes} bytes and {n_samples} decoded samples "
                 f"written to {self.out} (synthetic receive times at {self.baud} baud); {decoder.stats.summary()}")
        return self.channel_list()

    def copy_recording(self, rec: Recording) -> list[str]:
        """Everything a recording holds (raw reads of every port, events, samples, other channels, metadata) into a
        clean indexed file, with the standard channels computed when it has none or when asked."""
        meta = dict(rec.metadata)
        meta["converted_from"] = str(self.input)
        if rec.truncated:
            meta["converted_from_cut_file"] = rec.truncation_reason
        if rec.holes:          # what the copy lacks, in the copy itself
            meta["converted_from_damaged_file"] = "; ".join(h.describe(rec.first_log_time_ns) for h in rec.holes)
        has_standard = any(is_standard_topic(t) for t in rec.channels)
        posed = None
        if self.asked_for_channels or not has_standard:
            posed = self.try_to_pose(lambda: self.pose_recording(rec), "copied")
        if posed is not None:
            self.channels_meta(posed, meta)
            for note in posed.notes:
                self.say(note)
        n = write_recording(self.out, rec, meta, posed)
        what = "copied" if posed is None else "written, with the standard channels"
        lost = ""
        if rec.lost_messages:
            holes = sum(h.kind == "data" for h in rec.holes)
            parts = [f"{holes} hole{'s' * (holes > 1)}"] if holes else []
            if rec.truncated and not rec.truncation_reason.startswith("summary section"):
                parts.append("the cut end")
            lost = f"; not a whole copy: the messages of {' and '.join(parts)} of {self.input} are lost (above)"
        elif rec.damaged:
            lost = f"; {self.input} is damaged (above), no message lost"
        self.say(f"{self.input}: {n} messages {what}, to {self.out}{lost}")
        return self.channel_list()

    def channel_list(self) -> list[str]:
        """Says the written recording's size and channel count; returns its channel list."""
        rec = read_recording(self.out)
        self.say(f"{self.out}: {len(rec.channels)} channels, {self.out.stat().st_size} bytes")
        return channel_lines(rec)

    def rrd(self, posed: Posed, write_rrd: Callable[[Path, Posed], str]) -> None:
        summary = write_rrd(self.out, posed)
        for note in posed.notes:
            self.say(note)
        self.say(f"{self.input}: {summary} written to {self.out}")


def write_recording(out: Path, rec: Recording, meta: dict, posed: Posed | None = None) -> int:
    """Everything ``rec`` holds, with ``meta`` as its metadata and, given ``posed``, its standard channels in place
    of any it had, written to ``out`` in log-time order; returns the number of messages."""
    if posed is None:
        return write_copy(out, rec, meta)
    return write_copy(out, rec, meta, posed.messages.messages, is_standard_topic)


def convert_file(input: str, out: Path, *, say: Callable[[str], None], protocol: str | None = None,
                 ports: Sequence[str] = (), baud: int = SYNTHETIC_BAUD, chunk_bytes: int = SYNTHETIC_CHUNK_BYTES,
                 rig_path: str | None = None, estimator: str | None = None, bias: str | None = None,
                 write_rrd: Callable[[Path, Posed], str] | None = None) -> list[str]:
    """Convert ``input`` (an .mcap recording or a raw byte capture) to ``out`` by its suffix: ``.csv`` the decoded
    samples, ``.mcap`` a recording with the standard channels (a capture with synthetic receive times at ``baud``,
    ``chunk_bytes`` a read; a recording copied clean and indexed, its standard channels computed when it has none
    or when ``rig_path``, ``estimator`` or ``bias`` asks), ``.rrd`` the poses by ``write_rrd(out, posed)`` (returns
    a summary). ``ports``: ``--port`` values (``[SENSOR=]PORT``).
    Every message goes to ``say``; returns the channel list of a recording written (empty otherwise)."""
    conv = _Convert(input, out, say, protocol, ports, baud, chunk_bytes, rig_path, estimator, bias)
    kind = out.suffix.lower()
    if kind == ".csv" or not (Path(input).is_file() and is_mcap(input)):
        if len(conv.ports) > 1:
            raise InputError(f"--port: {kind} output from {input} takes one port, got {len(conv.ports)}")
        capture = open_capture(input, port=conv.ports[0] if conv.ports else None, baud=baud, chunk_bytes=chunk_bytes)
        for note in capture.notes:
            say(note)
        if kind == ".csv":
            conv.to_csv(capture)
            return []
        protocol, detected = capture_protocol(capture, protocol)
        if detected:
            say(detected)
        if kind == ".mcap":
            return conv.capture_recording(capture, protocol)
        conv.rrd(conv.pose_capture(capture, protocol), write_rrd)
        return []
    rec = read_recording(input)
    if rec.messages == 0 and rec.damaged:
        raise InputError(f"{input}: the recording is damaged and no message could be recovered: "
                         f"{rec.damage_text()}; nothing written")
    for line in rec.report_lines():
        say(line)
    if kind == ".mcap":
        return conv.copy_recording(rec)
    conv.rrd(conv.pose_recording(rec), write_rrd)
    return []
