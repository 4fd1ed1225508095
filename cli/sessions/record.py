"""The recording session (``imurig record``): serial sources recorded to an .mcap file (the raw reads, events and
samples by the sources' reader threads; the standard channels by a :class:`~imurig.rig.channels.writer.StreamRecorder`
stepped here) until ``--duration``, a signal, a lost port or a failed recording, with a progress line on stderr."""
from __future__ import annotations

import math
import sys
import time

from imurig.cli.sessions.sources import close_sources, detect_sources, record_detections
from imurig.cli.signals import StopSignals
from imurig.drivers.read_loop import ReadLoop
from imurig.drivers.recording import RecordingWriter, recording_metadata, rig_metadata
from imurig.drivers.serial_source import SerialSource, detect_baud
from imurig.errors import ImurigError, InputError
from imurig.rig.channels.writer import RigChannels, StreamRecorder
from imurig.rig.model import default_rig, pointers_rig

PROGRESS_INTERVAL_S = 0.5      # on a terminal (rewritten in place); 2 s to a log file


def _progress(sources: list[SerialSource], elapsed_s: float) -> str:
    parts = []
    for src in sources:
        st = src.status
        rate = "-" if math.isnan(st.sample_rate_hz) else f"{st.sample_rate_hz:.0f}"
        state = "" if st.connected and not st.stale else (" STALE" if st.connected else " DISCONNECTED")
        errors = st.checksum_errors + st.queue_dropped
        parts.append(f"{src.sensor_id}: {st.samples} samples {rate} Hz, {errors} errors, {st.gaps} gaps{state}")
    return f"{elapsed_s:6.1f} s  " + "; ".join(parts)


def run_record(args, stops: StopSignals, *, out, baud: int | None, ports: dict[str, str], rig, params) -> int:
    """Run ``imurig record`` once its options are checked (``args``; ``out`` the recording, ``baud`` None to detect
    it, ``ports`` {sensor id: port}, ``rig`` the rig file's rig or None, ``params`` the standard channels' stream
    settings): open and detect the ports, record until the end, say every source's summary; returns the exit
    status (raises :class:`InputError` / :class:`ImurigError` for a failed recording or a lost port)."""
    read_loop = ReadLoop()       # one reader thread for every port: one wake-up per read interval, not one per port
    by_sensor = {sensor: SerialSource(port, baud, args.protocol, sensor_id=sensor, reconnect=not args.no_reconnect,
                                      configure=args.configure, read_loop=read_loop)
                 for sensor, port in ports.items()}
    detect_sources(by_sensor, read_loop, "record")
    found = [(src.port, src.baud, src.protocol) for src in by_sensor.values()]
    metadata = recording_metadata(found, sensors=",".join(by_sensor), host_info=not args.no_host_info,
                                  **rig_metadata(args.rig))
    stops.defer()       # the file is about to exist: a signal now only stops the loop, which closes it
    try:
        writer = RecordingWriter(out, metadata=metadata)
    except OSError as exc:
        close_sources(by_sensor, read_loop)
        raise InputError(f"{out}: cannot write the recording ({exc.strerror})") from exc
    recorder = writer
    record_detections(recorder, by_sensor)
    sources: list[SerialSource] = []
    stopped_by = "duration"
    status = 0
    interactive = sys.stderr.isatty()
    if rig is None:
        rig = default_rig(next(iter(by_sensor))) if len(by_sensor) == 1 else pointers_rig(list(by_sensor))
    elif len(rig.sensors) == 1:
        by_sensor = {rig.sensors[0]: next(iter(by_sensor.values()))}
    channels = StreamRecorder(rig, by_sensor, params, RigChannels(rig, [writer]), writer.clock_offset_ns)
    finished = False
    try:
        for src in by_sensor.values():
            if stops.stopped:
                break
            src.start()
            sources.append(src)
        t0 = time.monotonic()
        interval = PROGRESS_INTERVAL_S if interactive else 2.0
        next_progress = t0 + interval
        while not stops.stopped:
            time.sleep(0.05)
            now = time.monotonic()
            channels.step()             # the raw bytes and samples are recorded by the reader threads
            for src in sources:
                for event in src.drain_events():
                    if event.kind in ("error", "reconnect", "stale", "resumed", "no_frames", "overflow",
                                      "rate_change"):
                        _clear_line(interactive)
                        print(f"imurig record: {event.text}", file=sys.stderr)
            if not args.quiet and now >= next_progress:
                next_progress = now + interval
                line = _progress(sources, now - t0)
                print(("\r" + line + "\x1b[K") if interactive else line, end="" if interactive else "\n",
                      file=sys.stderr, flush=True)
            if args.duration is not None and now - t0 >= args.duration:
                break
            if writer.error is not None or any(s.status.recording_error for s in sources):
                status = 1                          # recording is this command's only job
                break
            if any(not s.running for s in sources):
                stopped_by = "port lost"
                status = 1
                break
        finished = True
    finally:
        for src in by_sensor.values():
            src.stop()                  # (one never started closes the port its detection left open)
        read_loop.close()
        if finished and len(sources) == len(by_sensor):   # what came last, and what waits for an orientation
            channels.step()
            channels.close()
        writer.close()
        if not (finished and status == 0) and not any(src.status.bytes_in for src in sources):
            _discard_empty(out)        # a failed start: an empty file would only block the retry
    stops.defer(False)     # the file is closed: a second Ctrl-C may cut the rest short
    if stops.stopped:
        stopped_by = stops.name
    _clear_line(interactive and not args.quiet)
    for src in sources:
        print(f"imurig record: {src.status.summary()}", file=sys.stderr)
    failed = [s.status.recording_error for s in sources if s.status.recording_error]
    if writer.error is not None or failed:
        raise InputError(f"recording stopped: {writer.error_text}" if writer.error is not None else failed[0])
    if rig is not None:
        from imurig.rig.applied_calibration import describe_rig

        print(f"imurig record: standard channels: {describe_rig(rig.calibrations, rig.sensors)}", file=sys.stderr)
    print(f"imurig record: {out}: recording closed ({stopped_by})", file=sys.stderr)
    if stops.name != "SIGTERM":                       # a scheduler stopping us does not wait for a baud search
        for src in sources:
            _suggest_baud(src)
    if stops.stopped:
        return stops.exit_status
    if status:
        ended = [s for s in sources if not s.running and s.status.last_error]
        text = "; ".join(s.status.last_error for s in ended)
        if any(s.status.failure for s in ended):
            raise ImurigError(f"{text} (recording kept in {out}, with the bytes that made it fail: please report "
                              f"it)")
        raise InputError(f"{text} (recording kept in {out}; drop --no-reconnect to reopen the port on its own)")
    return 0


def _discard_empty(out) -> None:
    """Remove a recording that holds no byte of any port (only its metadata and the events of a failed start);
    the error that ended the start is the one line said."""
    try:
        out.unlink()
    except OSError:
        pass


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


def _clear_line(interactive: bool) -> None:
    if interactive:
        print("\r\x1b[K", end="", file=sys.stderr)
