"""``imurig decode INPUT --protocol P [-o OUT.csv]``: bytes -> samples CSV."""
from __future__ import annotations

import sys

from drivers.capture import decode_capture, open_capture
from drivers.protocols import PROTOCOLS, make_decoder
from drivers.samples_csv import write_samples_csv
from imurig.commands._common import open_output


def add_parser(sub) -> None:
    p = sub.add_parser("decode", help="decode a raw byte capture or an .mcap recording to a samples CSV",
                       description="Decode a raw byte capture or an .mcap recording. Writes t,gx,gy,gz "
                                   "(+ax,ay,az,mx,my,mz when present) in s, rad/s, m/s², one row per gyro sample.")
    p.add_argument("input", metavar="INPUT", help="raw byte capture or .mcap recording")
    p.add_argument("--protocol", required=True, choices=sorted(PROTOCOLS), help="wire protocol of the bytes")
    p.add_argument("--port", help="raw channel of a recording with several ports")
    p.add_argument("-o", "--output", help="samples CSV to write (default: stdout)")
    p.set_defaults(run=run)


def run(args) -> int:
    capture = open_capture(args.input, port=args.port)
    for note in capture.notes:
        print(f"imurig decode: {note}", file=sys.stderr)
    decoder = make_decoder(args.protocol, sensor_id=capture.port)
    samples = decode_capture(capture, decoder)
    with open_output(args.output) as out:
        rows = write_samples_csv(out, samples)
    print(f"imurig decode: {args.input}: {rows} gyro samples written; {decoder.stats.summary()}", file=sys.stderr)
    return 0
