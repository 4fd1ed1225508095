"""``imurig convert INPUT -o OUTPUT``: recordings, raw byte captures, samples CSV and Rerun files from one another.

- ``F.mcap -o F.csv``: the decoded samples of a recording (decoded from its raw channel with the protocol the
  recording names; ``--protocol`` overrides), as samples CSV.
- ``CAPTURE.bin --protocol P -o F.mcap``: a plain raw capture as a recording, with synthetic receive times (a
  ``--baud`` line, ``--chunk-bytes`` a read), the decoded samples and the standard channels.
- ``F.mcap -o G.mcap``: a clean, indexed copy of everything a recording holds, with the standard channels (ROS 2
  Imu, MagneticField, TF; ``imurig.rig.channels.writer``) added when it has none or when ``--rig``, ``--estimator`` or
  ``--bias`` asks for them anew; repairs a cut file; of a damaged one, everything but its holes (said on stderr and
  in the copy's metadata ``converted_from_damaged_file``).
- ``F.mcap -o F.rrd`` (or a raw capture): the rig's poses, traced paths, ribbons and rates for Rerun.
- ``CAPTURE.bin --protocol P -o F.csv``: the same as ``imurig decode``.
"""
from __future__ import annotations

import sys
from pathlib import Path

from imurig.cli.commands._common import add_overwrite_option, check_output, open_output
from imurig.drivers.capture import SYNTHETIC_BAUD, SYNTHETIC_CHUNK_BYTES, Capture, decode_capture, open_capture
from imurig.drivers.inputs import AUTO, capture_protocol
from imurig.drivers.protocols import PROTOCOLS, make_decoder
from imurig.drivers.recording import (
    Recording,
    RecordingWriter,
    is_mcap,
    read_recording,
    sample_to_json,
    session_metadata,
)
from imurig.drivers.samples_csv import write_samples_csv
from imurig.errors import InputError
from imurig.rig.estimate.estimators import ALL_ESTIMATORS

OUTPUT_KINDS = (".csv", ".mcap", ".rrd")
DEFAULT_ESTIMATOR = "gyro"
DEFAULT_BIAS = "auto"


def add_parser(sub) -> None:
    p = sub.add_parser("convert", help="convert recordings (.mcap), raw byte captures, samples CSV and Rerun files",
                       description="Convert an .mcap recording to a samples CSV (t,gx,gy,gz[,ax,ay,az,mx,my,mz], "
                                   "SI units), a raw byte capture to an .mcap recording with synthetic receive "
                                   "times, a (possibly cut) recording to a clean indexed copy, or either to a Rerun "
                                   "file (.rrd). An .mcap written here holds the standard channels: per sensor a "
                                   "ROS 2 sensor_msgs/Imu (with imurig's orientation) and MagneticField, and tf2 "
                                   "transforms of every body and traced point, frames named after the rig file. A "
                                   "cut recording is reported and everything before the cut is converted; a "
                                   "damaged one is reported hole by hole (bytes, the log times lost) and "
                                   "everything else is converted, into a copy that says what it lacks.")
    p.add_argument("input", metavar="INPUT", help=".mcap recording or raw byte capture")
    p.add_argument("-o", "--output", required=True, metavar="OUTPUT", help="output file: .csv, .mcap or .rrd")
    add_overwrite_option(p, "OUTPUT")
    p.add_argument("--protocol", choices=[*sorted(PROTOCOLS), AUTO],
                   help="wire protocol of the bytes (default: the one the recording names; a raw capture needs it); "
                        "auto: guess it from the first bytes")
    p.add_argument("--port", action="append", metavar="[SENSOR=]PORT",
                   help="raw channel of a recording with several ports (for .csv, one); for the standard channels "
                        "of a rig, SENSOR=PORT says which rig sensor a port drives (repeat); the port name of a "
                        "capture")
    p.add_argument("--baud", type=int, default=SYNTHETIC_BAUD,
                   help=f"line speed that paces a raw capture's synthetic receive times (default {SYNTHETIC_BAUD})")
    p.add_argument("--chunk-bytes", type=int, default=SYNTHETIC_CHUNK_BYTES,
                   help=f"bytes per synthetic read of a raw capture (default {SYNTHETIC_CHUNK_BYTES})")
    p.add_argument("--rig", metavar="RIG.toml",
                   help="rig file for the standard channels and .rrd (default: the rig the recording carries, "
                        "else a unit pointer per sensor); frame ids and the transform tree follow it")
    p.add_argument("--estimator", choices=ALL_ESTIMATORS,
                   help=f"orientation estimator of the standard channels (default {DEFAULT_ESTIMATOR}); giving it "
                        f"recomputes a recording's standard channels")
    p.add_argument("--bias", metavar="SPEC",
                   help=f"gyro bias for the standard channels: auto (default: found from rest as live does), none, "
                        f"or X,Y,Z in rad/s; giving it recomputes a recording's standard channels")
    p.set_defaults(run=run)


def _say(text: str) -> None:
    print(f"imurig convert: {text}", file=sys.stderr)


def run(args) -> int:
    out = check_output(args.output, "-o", example="out.csv", overwrite=args.overwrite, inputs=[args.input, args.rig])
    kind = out.suffix.lower()
    if kind not in OUTPUT_KINDS:
        raise InputError(f"-o {args.output}: output must end with .csv (samples), .mcap (recording) or .rrd (Rerun)")
    ports = args.port or []
    if kind == ".csv" or not (Path(args.input).is_file() and is_mcap(args.input)):
        if len(ports) > 1:
            raise InputError(f"--port: {kind} output from {args.input} takes one port, got {len(ports)}")
        capture = open_capture(args.input, port=ports[0] if ports else None, baud=args.baud,
                               chunk_bytes=args.chunk_bytes)
        for note in capture.notes:
            _say(note)
        if kind == ".csv":
            return _to_csv(args, capture, out)
        protocol, detected = capture_protocol(capture, args.protocol)
        if detected:
            _say(detected)
        if kind == ".mcap":
            _write_capture_recording(args, capture, protocol, out)
        else:
            _write_rrd(args, _pose_capture(args, capture, protocol), out)
        return 0
    rec = read_recording(args.input)
    if rec.messages == 0 and rec.damaged:
        raise InputError(f"{args.input}: the recording is damaged and no message could be recovered: "
                         f"{rec.damage_text()}; nothing written")
    for line in rec.report_lines():
        _say(line)
    if kind == ".mcap":
        return _copy_recording(args, rec, out)
    _write_rrd(args, _pose_recording(args, rec), out)
    return 0


def _to_csv(args, capture: Capture, out: Path) -> int:
    protocol, detected = capture_protocol(capture, args.protocol)
    if detected:
        _say(detected)
    decoder = make_decoder(protocol, sensor_id=capture.port)
    samples = decode_capture(capture, decoder)
    with open_output(str(out)) as f:
        rows = write_samples_csv(f, samples)
    _say(f"{args.input}: {rows} gyro samples written to {out}; {decoder.stats.summary()}")
    return 0


def _asked_for_channels(args) -> bool:
    """True when the command line asks for the standard channels to be computed anew."""
    return bool(args.rig or args.estimator or args.bias)


def _params(args):
    from types import SimpleNamespace

    from imurig.cli.commands.replay import stream_params

    # live's defaults: what a replay of the recording would show
    return stream_params(SimpleNamespace(estimator=args.estimator or DEFAULT_ESTIMATOR,
                                         bias=args.bias or DEFAULT_BIAS), offline=False)


def _pose_recording(args, rec: Recording):
    return pose_recording(rec, _params(args), args.rig, args.port or [], args.protocol)


def pose_recording(rec: Recording, params, rig_path: str | None = None, ports: list[str] = (),
                   protocol: str | None = None):
    """A recording's channels decoded and posed (:class:`imurig.cli.commands._channels.Posed`): the rig file given,
    else the one it carries, else a pointer per port; its sensors matched to the ports as ``imurig replay``
    matches them (``ports``: ``SENSOR=PORT``; default the sensors a live recording names)."""
    from imurig.cli.commands._channels import choose_rig, mag_units, pose_channels, recorded_ports
    from imurig.cli.commands.replay import sensor_channels
    from imurig.drivers.sources import open_replay

    rig, rig_name = choose_rig(rig_path, rec)
    ports = list(ports) or (recorded_ports(rec) if rig is not None and len(rig.sensors) > 1 else [])
    mapping = sensor_channels(str(rec.path), ports, rig, rig_name)
    channels = open_replay(rec.path, mapping, protocol).channels
    offset_ns = min(rec.raw[ch.capture.port][0][0] for ch in channels.values())
    return pose_channels(channels, rig, params, offset_ns, mag_units(rec, channels))


def _pose_capture(args, capture: Capture, protocol: str):
    from imurig.cli.commands._channels import choose_rig, pose_channels
    from imurig.drivers.sources import decode_channels

    rig, _ = choose_rig(args.rig, None)
    sensor = rig.sensors[0] if rig is not None and len(rig.sensors) == 1 else capture.port
    if rig is not None and len(rig.sensors) > 1:
        raise InputError(f"{args.rig}: a raw byte capture holds one port; the rig has {len(rig.sensors)} sensors",
                         param="rig")
    channels = decode_channels(args.input, {sensor: capture}, protocol)
    return pose_channels(channels, rig, _params(args), Path(args.input).stat().st_mtime_ns)


def _try_to_pose(args, pose, done: str):
    """``pose()``, or None when the data cannot be posed (no protocol named, too few samples): the file is then
    ``done`` without the standard channels, and says so. When the command line asked for them, the error stands."""
    try:
        return pose()
    except InputError as exc:
        if _asked_for_channels(args):
            raise
        _say(f"{args.input}: {done} without standard channels: {exc}")
        return None


def _channels_meta(args, posed, meta: dict) -> None:
    from imurig.cli.commands._channels import rig_metadata

    meta["standard_channels"] = (f"estimator {posed.params.estimator}, bias {args.bias or DEFAULT_BIAS}, rig "
                                 f"{args.rig or posed.rig.name or 'default'}")
    meta.update(rig_metadata(args.rig))


def _write_capture_recording(args, capture: Capture, protocol: str, out: Path) -> None:
    """A raw capture as a recording: chunks with synthetic times, the decoded samples at their chunk's time, and
    the standard channels."""
    start_ns = Path(args.input).stat().st_mtime_ns
    meta = session_metadata(protocol=protocol, port=capture.port, source=str(args.input), synthetic_times="true",
                            synthetic_baud=args.baud, synthetic_chunk_bytes=args.chunk_bytes)
    posed = _try_to_pose(args, lambda: _pose_capture(args, capture, protocol), "written")
    if posed is not None:
        _channels_meta(args, posed, meta)
    decoder = make_decoder(protocol, sensor_id=capture.port)
    entries = [(start_ns, 1, "event", {"event": "open", "port": capture.port, "protocol": protocol,
                                       "baud": args.baud,
                                       "device": f"raw capture {Path(args.input).name} (synthetic receive times)"})]
    log_ns = start_ns
    n_samples = 0
    for t, data in capture.chunks:
        log_ns = start_ns + int(round(t * 1e9))
        entries.append((log_ns, 0, "raw", (capture.port, data)))
        for s in decoder.feed(data, t):
            entries.append((log_ns, 2, "sample", (s.sensor_id, sample_to_json(s))))
            n_samples += 1
    for s in decoder.flush():
        entries.append((log_ns, 2, "sample", (s.sensor_id, sample_to_json(s))))
        n_samples += 1
    entries.append((log_ns, 1, "event", {"event": "close", "port": capture.port}))
    _write_entries(out, meta, entries, posed.messages.messages if posed is not None else [])
    for note in posed.notes if posed is not None else ():
        _say(note)
    _say(f"{args.input}: {len(capture.chunks)} reads, {capture.n_bytes} bytes and {n_samples} decoded samples "
         f"written to {out} (synthetic receive times at {args.baud} baud); {decoder.stats.summary()}")
    _say_channels(out)


def _copy_recording(args, rec: Recording, out: Path) -> int:
    """Everything a recording holds (raw reads of every port, events, samples, other channels, metadata) into a
    clean indexed file, with the standard channels computed when it has none or when asked."""
    from imurig.rig.channels.writer import is_standard_topic

    meta = dict(rec.metadata)
    meta["converted_from"] = str(args.input)
    if rec.truncated:
        meta["converted_from_cut_file"] = rec.truncation_reason
    if rec.holes:          # what the copy lacks, in the copy itself
        meta["converted_from_damaged_file"] = "; ".join(h.describe(rec.first_log_time_ns) for h in rec.holes)
    has_standard = any(is_standard_topic(t) for t in rec.channels)
    posed = None
    if _asked_for_channels(args) or not has_standard:
        posed = _try_to_pose(args, lambda: _pose_recording(args, rec), "copied")
    if posed is not None:
        _channels_meta(args, posed, meta)
        for note in posed.notes:
            _say(note)
    n = write_recording(out, rec, meta, posed)
    what = "copied" if posed is None else "written, with the standard channels"
    lost = ""
    if rec.lost_messages:
        holes = sum(h.kind == "data" for h in rec.holes)
        parts = [f"{holes} hole{'s' * (holes > 1)}"] if holes else []
        if rec.truncated and not rec.truncation_reason.startswith("summary section"):
            parts.append("the cut end")
        lost = f"; not a whole copy: the messages of {' and '.join(parts)} of {args.input} are lost (above)"
    elif rec.damaged:
        lost = f"; {args.input} is damaged (above), no message lost"
    _say(f"{args.input}: {n} messages {what}, to {out}{lost}")
    _say_channels(out)
    return 0


def write_recording(out: Path, rec: Recording, meta: dict, posed=None) -> int:
    """Everything ``rec`` holds, with ``meta`` as its metadata and, given ``posed``, its standard channels in place
    of any it had, written to ``out`` in log-time order; returns the number of messages."""
    from imurig.rig.channels.writer import is_standard_topic

    entries = [(t, 0, "raw", (port, data)) for port, reads in rec.raw.items() for t, data in reads]
    entries += [(t, 1, "event", ev) for t, ev in rec.events]
    entries += [(t, 2, "sample", (sensor, obj)) for sensor, objs in rec.samples.items() for t, obj in objs]
    for topic, messages in rec.other.items():
        if posed is not None and is_standard_topic(topic):
            continue                                   # computed anew
        info = rec.channels[topic]
        entries += [(t, 3, "other", (topic, data, info.message_encoding, info.schema)) for t, data in messages]
    return _write_entries(out, meta, entries, posed.messages.messages if posed is not None else [])


def _write_entries(out: Path, meta: dict, entries: list, computed: list) -> int:
    """Write the copied entries ``(log_time_ns, order, kind, payload)`` and the computed messages (a
    :class:`MessageList`'s) merged in log-time order, so that the chunks cover short, disjoint time ranges."""
    entries = entries + [(t, 4, "other", (topic, data, encoding, schema))
                         for t, topic, data, encoding, schema in computed]
    entries.sort(key=lambda e: (e[0], e[1]))
    with RecordingWriter(out, metadata=meta, flush_thread=False, flush_interval_s=float("inf")) as w:
        for t, _, what, payload in entries:
            if what == "raw":
                w.write_raw_log_time(payload[0], payload[1], t)
            elif what == "event":
                w.write_event_object(payload, t)
            elif what == "sample":
                w.write_sample_log_time(payload[0], payload[1], t)
            else:
                topic, data, encoding, schema = payload
                w.write_message(topic, data, t, encoding, schema)
    if w.error is not None:
        raise InputError(f"cannot write the recording: {w.error_text}") from w.error
    return len(entries)


def _say_channels(out: Path) -> None:
    from imurig.cli.commands._channels import channel_lines

    rec = read_recording(out)
    _say(f"{out}: {len(rec.channels)} channels, {out.stat().st_size} bytes")
    for line in channel_lines(rec):
        print(line, file=sys.stderr)


def _write_rrd(args, posed, out: Path) -> None:
    from imurig.cli.rrd import write_rrd

    try:
        summary = write_rrd(out, posed)
    except RuntimeError as exc:          # Rerun's file writer says only that its thread stopped: tell why
        import errno
        import shutil

        if shutil.disk_usage(out.parent).free < 1 << 20:
            raise OSError(errno.ENOSPC, "No space left on device", str(out)) from exc
        raise InputError(f"cannot write {out}: {exc}") from exc
    for note in posed.notes:
        _say(note)
    _say(f"{args.input}: {summary} written to {out}")

