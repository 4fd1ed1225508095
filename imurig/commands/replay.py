"""``imurig replay LOG [--speed X] [--screenshot PNG] [--movie MP4]``: a recording through the decoder to the view."""
from __future__ import annotations

import sys

from drivers.capture import decode_capture, open_capture
from drivers.protocols import PROTOCOLS, make_decoder
from drivers.sample import samples_to_block
from imurig.errors import InputError, NotYetAvailable
from rig.integrate import integrate


def add_parser(sub) -> None:
    p = sub.add_parser("replay", help="replay a recording in the ribbon view (or render it to a PNG)",
                       description="Replay a recording (.mcap) or a raw byte capture through the same decoder "
                                   "as live, integrate it and show the ribbon swept by the body.")
    p.add_argument("log", metavar="LOG", help=".mcap recording or raw byte capture")
    p.add_argument("--protocol", choices=sorted(PROTOCOLS),
                   help="wire protocol (default: the one the recording names)")
    p.add_argument("--port", help="raw channel of a recording with several ports")
    p.add_argument("--speed", type=float, default=1.0, help="replay speed factor (default 1: real time)")
    p.add_argument("--screenshot", metavar="PNG", help="render offscreen after the whole log, save PNG, exit")
    p.add_argument("--movie", metavar="MP4", help="render the replay offscreen to a movie")
    p.set_defaults(run=run)


def run(args) -> int:
    if args.movie:
        raise NotYetAvailable("--movie is not yet available (issue 5); use --screenshot PNG")
    if args.speed <= 0:
        raise InputError(f"--speed must be > 0, got {args.speed}")
    capture = open_capture(args.log, port=args.port)
    protocol = args.protocol
    if protocol is None:
        protocol = capture.recording.metadata.get("protocol") if capture.recording else None
        if protocol is None:
            raise InputError(f"{args.log}: the log does not name its protocol; give --protocol "
                             f"({', '.join(sorted(PROTOCOLS))})")
    decoder = make_decoder(protocol, sensor_id=capture.port)
    samples = decode_capture(capture, decoder)
    block = samples_to_block(samples)
    if len(block) < 2:
        raise InputError(f"{args.log}: fewer than 2 gyro samples decoded as {protocol} ({decoder.stats.summary()})")
    q, report = integrate(block.t_s, block.gyro_rad_s)
    t = block.t_s[report.kept_indices]
    print(f"imurig replay: {args.log}: {decoder.stats.summary()}; {report.summary()}", file=sys.stderr)
    from viz.scene import render_orientations

    render_orientations(t, q, screenshot=args.screenshot, title=f"imurig replay {args.log}")
    if args.screenshot:
        print(f"imurig replay: wrote {args.screenshot}", file=sys.stderr)
    return 0
