"""``imurig decode INPUT [--protocol P|auto] [-o OUT.csv]``: bytes -> samples CSV (a recording names its protocol;
a raw capture needs ``--protocol``)."""
from __future__ import annotations

import os
import sys

from imurig.drivers.capture import decode_capture, open_capture
from imurig.drivers.csvline import DEFAULT_COLUMNS
from imurig.drivers.detect import detect_protocol
from imurig.drivers.inputs import AUTO, DETECT_BYTES, capture_protocol
from imurig.drivers.protocols import PROTOCOLS, make_decoder
from imurig.drivers.samples_csv import write_samples_csv
from imurig.cli.commands._common import add_overwrite_option, check_output, open_output
from imurig.errors import InputError


def add_parser(sub) -> None:
    p = sub.add_parser("decode", help="decode a raw byte capture or an .mcap recording to a samples CSV",
                       description="Decode a raw byte capture or an .mcap recording. Writes t,gx,gy,gz "
                                   "(+ax,ay,az,mx,my,mz when present) in s, rad/s, m/s², one row per gyro sample.")
    p.add_argument("input", metavar="INPUT", help="raw byte capture or .mcap recording")
    p.add_argument("--protocol", choices=[*sorted(PROTOCOLS), AUTO],
                   help="wire protocol of the bytes (default: the one a recording names; a raw capture needs it); "
                        "auto: guess it from the first bytes")
    p.add_argument("--port", help="raw channel of a recording with several ports")
    p.add_argument("-o", "--output", help="samples CSV to write (default: stdout)")
    add_overwrite_option(p, "OUT.csv")
    csv = p.add_argument_group("csv protocol (Arduino-style lines)")
    csv.add_argument("--columns", help=f"column names in order, _ skips one (default {DEFAULT_COLUMNS}; "
                                       "without t the receive time is used)")
    csv.add_argument("--gyro-unit", choices=["dps", "rad_s", "raw131"], help="gyro unit (default dps)")
    csv.add_argument("--accel-unit", choices=["g", "m_s2", "raw16384"], help="accelerometer unit (default g)")
    csv.add_argument("--time-unit", choices=["s", "ms", "us"], help="unit of the t column (default s)")
    p.set_defaults(run=run)


def run(args) -> int:
    check_output(args.output, "-o", example="samples.csv", overwrite=args.overwrite, inputs=[args.input])
    capture = open_capture(args.input, port=args.port)
    for note in capture.notes:
        print(f"imurig decode: {note}", file=sys.stderr)
    options = {"columns": args.columns, "gyro_unit": args.gyro_unit, "accel_unit": args.accel_unit,
               "time_unit": args.time_unit}
    protocol, detected = capture_protocol(capture, args.protocol)
    if detected:
        print(f"imurig decode: {detected}", file=sys.stderr)
    decoder = make_decoder(protocol, sensor_id=capture.port, **options)
    samples = decode_capture(capture, decoder)
    if not samples:
        found = detect_protocol(capture.head(DETECT_BYTES))
        if found.protocol is not None and found.protocol != protocol:
            raise InputError(f"{args.input}: no {protocol} samples found; the bytes look like {found.note}: "
                             f"try --protocol {found.protocol}")
        if found.protocol == "csv" == protocol:
            raise InputError(f"{args.input}: no line matched --columns {args.columns or DEFAULT_COLUMNS}; "
                             f"found {found.note}: give --columns with one name per number (_ to skip one)")
    try:
        with open_output(args.output) as out:
            rows = write_samples_csv(out, samples)
    except BrokenPipeError:                       # stdout closed early (``imurig decode … | head``)
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        rows = "some"
    print(f"imurig decode: {args.input}: {rows} gyro samples written ({protocol}); {decoder.stats.summary()}",
          file=sys.stderr)
    return 0
