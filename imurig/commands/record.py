"""``imurig record``: record serial ports to an .mcap file (raw bytes with receive times, events, samples)."""
from __future__ import annotations

import math
import signal
import sys
import time
from pathlib import Path

from drivers.protocols import PROTOCOLS
from drivers.recording import RecordingWriter
from drivers.serial_source import SerialSource, detect_baud
from imurig.commands._common import parse_baud, port_settings, recording_metadata
from imurig.errors import InputError

PROGRESS_INTERVAL_S = 0.5      # on a terminal (rewritten in place); 2 s to a log file


def add_parser(sub) -> None:
    p = sub.add_parser(
        "record", help="record a serial port to an .mcap file (raw bytes with receive times)",
        description="Record serial ports to an .mcap file: the bytes of every read() verbatim with its receive "
                    "time, events (open with port, baud, USB ids and protocol; close; error; reconnect; gap), the "
                    "decoded samples as a JSON convenience copy, and metadata (imurig version, host, command "
                    "line). Ctrl-C stops and closes the file cleanly. After an unplug the port is found again "
                    "(same path or same USB serial number) and reopened unless --no-reconnect.")
    p.add_argument("--port", action="append", required=True, metavar="PORT",
                   help="serial device (/dev/ttyUSB0, a udev symlink); repeat for several sensors")
    p.add_argument("--baud", default="auto", help="line rate, or 'auto' to try the common rates (default auto)")
    p.add_argument("--protocol", default="auto", choices=["auto", *sorted(PROTOCOLS)],
                   help="wire protocol (default auto: detected from the bytes)")
    p.add_argument("-o", "--output", required=True, metavar="F.mcap", help="recording to write")
    p.add_argument("--duration", type=float, metavar="S", help="stop after S seconds (default: until Ctrl-C)")
    p.add_argument("--no-reconnect", action="store_true", help="stop when a port is lost instead of reopening")
    p.add_argument("--configure", action="store_true",
                   help="send the protocol's start command after opening (Xsens GoToMeasurement)")
    p.add_argument("--overwrite", action="store_true", help="replace F.mcap if it exists")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.set_defaults(run=run)




def _progress(sources: list[SerialSource], elapsed_s: float) -> str:
    parts = []
    for src in sources:
        st = src.status
        rate = "-" if math.isnan(st.sample_rate_hz) else f"{st.sample_rate_hz:.0f}"
        state = "" if st.connected and not st.stale else (" STALE" if st.connected else " DISCONNECTED")
        errors = st.checksum_errors + st.queue_dropped
        parts.append(f"{src.sensor_id}: {st.samples} samples {rate} Hz, {errors} errors, {st.gaps} gaps{state}")
    return f"{elapsed_s:6.1f} s  " + "; ".join(parts)


def run(args) -> int:
    out = Path(args.output)
    if not out.parent.exists():
        raise InputError(f"{out}: folder {out.parent} does not exist")
    if out.is_dir():
        raise InputError(f"{out}: is a folder; give a file name such as {out / 'session.mcap'}")
    if out.exists() and not args.overwrite:
        raise InputError(f"{out}: already exists; give another -o, or --overwrite to replace it")
    if args.duration is not None and args.duration <= 0:
        raise InputError(f"--duration takes a positive number of seconds, got {args.duration}")
    baud = parse_baud(args.baud)
    if len(set(args.port)) != len(args.port):
        raise InputError("--port: the same port is given twice")

    settings, detections = port_settings(args.port, baud, args.protocol, "record")   # [(port, baud, protocol)]
    metadata = recording_metadata(settings)
    try:
        writer = RecordingWriter(out, metadata=metadata)
    except OSError as exc:
        raise InputError(f"{out}: cannot write the recording ({exc.strerror})") from exc
    recorder = writer
    for found in detections:
        recorder.write_event("detected", port=found.port, text=found.note, baud=found.baud, protocol=found.protocol,
                             frames_by_baud={str(b): n for b, n in found.frames_by_baud.items()})
    sources: list[SerialSource] = []
    stopped_by = "duration"
    status = 0
    previous_term = signal.signal(signal.SIGTERM, _raise_interrupt)
    try:
        for port, port_baud, protocol in settings:
            src = SerialSource(port, port_baud, protocol, recorder=recorder, reconnect=not args.no_reconnect,
                               configure=args.configure)
            src.start()
            sources.append(src)
        t0 = time.monotonic()
        interactive = sys.stderr.isatty()
        interval = PROGRESS_INTERVAL_S if interactive else 2.0
        next_progress = t0 + interval
        try:
            while True:
                time.sleep(0.05)
                now = time.monotonic()
                for src in sources:
                    src.drain()             # samples are recorded by the reader threads
                    for event in src.drain_events():
                        if event.kind in ("error", "reconnect", "stale", "resumed", "no_frames", "overflow"):
                            _clear_line(interactive)
                            print(f"imurig record: {event.text}", file=sys.stderr)
                if not args.quiet and now >= next_progress:
                    next_progress = now + interval
                    line = _progress(sources, now - t0)
                    print(("\r" + line + "\x1b[K") if interactive else line, end="" if interactive else "\n",
                          file=sys.stderr, flush=True)
                if args.duration is not None and now - t0 >= args.duration:
                    break
                dead = [s for s in sources if not s.running]
                if dead:
                    stopped_by = "port lost"
                    status = 1
                    break
        except KeyboardInterrupt:
            stopped_by = "Ctrl-C"
        _clear_line(interactive and not args.quiet)
    finally:
        for src in sources:
            src.stop()
        writer.close()
        signal.signal(signal.SIGTERM, previous_term)
    for src in sources:
        print(f"imurig record: {src.status.summary()}", file=sys.stderr)
    print(f"imurig record: {out}: recording closed ({stopped_by})", file=sys.stderr)
    for src in sources:
        _suggest_baud(src)
    if status:
        lost = "; ".join(s.status.last_error for s in sources if not s.running and s.status.last_error)
        raise InputError(f"{lost} (recording kept in {out}; drop --no-reconnect to reopen the port on its own)")
    return 0


def _suggest_baud(src: SerialSource) -> None:
    """Bytes came but never a valid frame: try the other rates now that the port is free, and say what works."""
    st = src.status
    if st.samples or not st.bytes_in:
        return
    try:
        found = detect_baud(src.port, src.protocol)
    except InputError:
        return                                      # the port has gone: nothing more to learn
    if found.baud is not None and found.baud != src.baud:
        print(f"imurig record: {src.port}: no valid {src.protocol} frame at {src.baud} baud, but {found.note}: "
              f"use --baud {found.baud}", file=sys.stderr)
    else:
        print(f"imurig record: {src.port}: no valid {src.protocol} frame at {src.baud} baud; {found.note}",
              file=sys.stderr)


def _raise_interrupt(signum, frame) -> None:
    raise KeyboardInterrupt


def _clear_line(interactive: bool) -> None:
    if interactive:
        print("\r\x1b[K", end="", file=sys.stderr)
