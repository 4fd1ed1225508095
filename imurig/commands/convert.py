"""``imurig convert INPUT -o OUTPUT``: recordings, raw byte captures and samples CSV into one another.

- ``F.mcap -o F.csv``: the decoded samples of a recording (decoded from its raw channel with the protocol the
  recording names; ``--protocol`` overrides), as samples CSV.
- ``CAPTURE.bin --protocol P -o F.mcap``: a plain raw capture as a recording, with synthetic receive times (a
  ``--baud`` line, ``--chunk-bytes`` a read) and the decoded samples as a convenience copy.
- ``F.mcap -o G.mcap``: a clean copy (footer, summary) of everything a recording holds; repairs a cut file.
- ``CAPTURE.bin --protocol P -o F.csv``: the same as ``imurig decode``.
"""
from __future__ import annotations

import sys
from pathlib import Path

from drivers.capture import SYNTHETIC_BAUD, SYNTHETIC_CHUNK_BYTES, Capture, decode_capture, open_capture
from drivers.protocols import PROTOCOLS, make_decoder
from drivers.recording import (RecordingWriter, read_recording, sample_to_json, session_metadata)
from drivers.samples_csv import write_samples_csv
from imurig.commands._common import open_output
from imurig.errors import InputError

OUTPUT_KINDS = (".csv", ".mcap")


def add_parser(sub) -> None:
    p = sub.add_parser("convert", help="convert recordings (.mcap), raw byte captures and samples CSV",
                       description="Convert an .mcap recording to a samples CSV (t,gx,gy,gz[,ax,ay,az,mx,my,mz], "
                                   "SI units), a raw byte capture to an .mcap recording with synthetic receive "
                                   "times, or a (possibly cut) recording to a clean copy. A cut recording is "
                                   "reported and everything before the cut is converted.")
    p.add_argument("input", metavar="INPUT", help=".mcap recording or raw byte capture")
    p.add_argument("-o", "--output", required=True, metavar="OUTPUT", help="output file: .csv or .mcap")
    p.add_argument("--protocol", choices=sorted(PROTOCOLS),
                   help="wire protocol of the bytes (default: the one the recording names)")
    p.add_argument("--port", help="raw channel of a recording with several ports; the port name of a capture")
    p.add_argument("--baud", type=int, default=SYNTHETIC_BAUD,
                   help=f"line speed that paces a raw capture's synthetic receive times (default {SYNTHETIC_BAUD})")
    p.add_argument("--chunk-bytes", type=int, default=SYNTHETIC_CHUNK_BYTES,
                   help=f"bytes per synthetic read of a raw capture (default {SYNTHETIC_CHUNK_BYTES})")
    p.set_defaults(run=run)


def _say(text: str) -> None:
    print(f"imurig convert: {text}", file=sys.stderr)


def run(args) -> int:
    out = Path(args.output)
    kind = out.suffix.lower()
    if kind not in OUTPUT_KINDS:
        raise InputError(f"{args.output}: output must end with .csv (samples) or .mcap (recording)")
    if Path(args.input).resolve() == out.resolve():
        raise InputError(f"{args.output}: output is the input; choose another name")
    capture = open_capture(args.input, port=args.port, baud=args.baud, chunk_bytes=args.chunk_bytes)
    for note in capture.notes:
        _say(note)
    if kind == ".mcap" and not capture.synthetic_times:
        return _copy_recording(args, capture)
    protocol = _protocol(args, capture)
    decoder = make_decoder(protocol, sensor_id=capture.port)
    samples = decode_capture(capture, decoder)
    if kind == ".csv":
        with open_output(str(out)) as f:
            rows = write_samples_csv(f, samples)
        _say(f"{args.input}: {rows} gyro samples written to {out}; {decoder.stats.summary()}")
        return 0
    _write_capture_recording(args, capture, protocol, out)
    return 0


def _protocol(args, capture: Capture) -> str:
    if args.protocol:
        return args.protocol
    named = capture.recording.protocol_for(capture.port) if capture.recording else None
    if named is None:
        what = "the capture has no metadata" if capture.recording is None else "the recording does not name it"
        raise InputError(f"{args.input}: which protocol? {what}; give --protocol ({', '.join(sorted(PROTOCOLS))})")
    if named not in PROTOCOLS:
        raise InputError(f"{args.input}: the recording names protocol {named!r}, which this imurig does not know; "
                         f"give --protocol ({', '.join(sorted(PROTOCOLS))})")
    return named


def _write_capture_recording(args, capture: Capture, protocol: str, out: Path) -> None:
    """A raw capture as a recording: chunks with synthetic times, and the decoded samples at their chunk's time."""
    start_ns = Path(args.input).stat().st_mtime_ns
    meta = session_metadata(protocol=protocol, port=capture.port, source=str(args.input), synthetic_times="true",
                            synthetic_baud=args.baud, synthetic_chunk_bytes=args.chunk_bytes)
    decoder = make_decoder(protocol, sensor_id=capture.port)
    n_samples = 0
    with RecordingWriter(out, metadata=meta, flush_thread=False) as w:
        w.write_event_log_time("open", start_ns, port=capture.port, protocol=protocol, baud=args.baud,
                               device=f"raw capture {Path(args.input).name} (synthetic receive times)")
        log_ns = start_ns
        for t, data in capture.chunks:
            log_ns = start_ns + int(round(t * 1e9))
            w.write_raw_log_time(capture.port, data, log_ns)
            for s in decoder.feed(data, t):
                w.write_sample_log_time(s.sensor_id, sample_to_json(s), log_ns)
                n_samples += 1
        for s in decoder.flush():
            w.write_sample_log_time(s.sensor_id, sample_to_json(s), log_ns)
            n_samples += 1
        w.write_event_log_time("close", log_ns, port=capture.port)
    _say(f"{args.input}: {len(capture.chunks)} reads, {capture.n_bytes} bytes and {n_samples} decoded samples "
         f"written to {out} (synthetic receive times at {args.baud} baud); {decoder.stats.summary()}")


def _copy_recording(args, capture: Capture) -> int:
    """Everything a recording holds (raw reads of every port, events, samples, metadata) into a clean file."""
    rec = capture.recording if capture.recording is not None else read_recording(args.input)
    meta = dict(rec.metadata)
    meta["converted_from"] = str(args.input)
    if rec.truncated:
        meta["converted_from_cut_file"] = rec.truncation_reason
    entries = [(t, 0, port, data) for port, reads in rec.raw.items() for t, data in reads]
    entries += [(t, 1, "", ev) for t, ev in rec.events]
    entries += [(t, 2, sensor, obj) for sensor, objs in rec.samples.items() for t, obj in objs]
    entries.sort(key=lambda e: (e[0], e[1]))
    with RecordingWriter(args.output, metadata=meta, flush_thread=False) as w:
        for t, what, name, payload in entries:
            if what == 0:
                w.write_raw_log_time(name, payload, t)
            elif what == 1:
                w.write_event_object(payload, t)
            else:
                w.write_sample_log_time(name, payload, t)
    _say(f"{args.input}: {len(entries)} messages copied to {args.output}")
    return 0
