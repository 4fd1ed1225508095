"""``imurig live --port P``: live IMUs in the ribbon view, recorded while shown. This command checks its options;
the session (``cli/sessions/live.py``) opens the ports, records and shows."""
from __future__ import annotations

import time
from pathlib import Path

from imurig.cli.commands._common import PORT_HELP, add_estimator_options, parse_baud
from imurig.cli.sessions.view_options import add_view_options
from imurig.cli.signals import StopSignals
from imurig.drivers.protocols import PROTOCOLS
from imurig.errors import InputError
from imurig.viz.keys import help_sentence


def add_parser(sub) -> None:
    p = sub.add_parser("live", help="show live IMUs in the ribbon view (and record them)",
                       description="Read serial ports or network and BLE links, decode them, integrate the gyro and show the ribbon swept by "
                                   "each body as the samples arrive, recording every byte to an .mcap file unless "
                                   "--no-record. With --screenshot it runs offscreen for --duration seconds and "
                                   "saves the last frame. " + help_sentence("live") + " "
                                   "A rig with several sensors takes one --port per sensor; each device's clock is "
                                   "mapped to the host's receive clock so that the rig is posed at matching times. "
                                   "Ctrl-C (SIGINT) or SIGTERM stops it and closes the recording cleanly, however "
                                   "the process was started.",
                       epilog="exit status: 0 when the window is closed or --duration has run out; 130 after "
                              "Ctrl-C/SIGINT and 143 after SIGTERM (the recording is closed with its footer, and "
                              "no --screenshot is taken); 1 on an error. A recording that fails (disk full) is "
                              "said in one line while the view goes on.")
    p.add_argument("--port", required=True, action="append", metavar="[SENSOR=]PORT",
                   help=PORT_HELP)
    p.add_argument("--baud", default="auto", help="line rate, or 'auto' to try the common rates (default auto)")
    p.add_argument("--protocol", default="auto", choices=["auto", *sorted(PROTOCOLS)],
                   help="wire protocol (default auto: detected from the bytes)")
    p.add_argument("--rig", metavar="RIG.toml",
                   help="rig file: every point of interest sweeps a ribbon, every body shows its frame (default: a "
                        "unit pointer along the sensor's x axis); a rig with several sensors needs a --port each")
    p.add_argument("--no-calibration", action="store_true",
                   help="apply no sensor calibration, whatever the rig file's [sensor.ID] tables say (the "
                        "standard channels and the poses then come from the raw samples)")
    rec = p.add_mutually_exclusive_group()
    rec.add_argument("-o", "--output", metavar="REC.mcap",
                     help="recording to write (default imurig-live-YYYYmmdd-HHMMSS.mcap here)")
    rec.add_argument("--no-record", action="store_true", help="show only, record nothing")
    rec.add_argument("--no-host-info", action="store_true",
                     help="leave this machine's host name and the full command line (paths, port names) out of the "
                          "recording's metadata, where they are stored by default")
    p.add_argument("--overwrite", action="store_true",
                   help="replace REC.mcap and PNG if they exist (as record does; default: refuse)")
    p.add_argument("--duration", type=float, metavar="S", help="stop after S seconds (default: until closed)")
    p.add_argument("--screenshot", metavar="PNG", help="run offscreen for --duration s, save the last frame")
    p.add_argument("--colour", choices=("time", "speed", "point", "error", "heading-error", "inclination-error"),
                   default=None,
                   help="colour by time, angular speed, traced point, or the total, heading or inclination error "
                        "against --reference (default: time for one point, point for a rig; error with "
                        "--reference)")
    p.add_argument("--reference", metavar="URL",
                   help="an optical reference streamed beside the IMUs: qtm://HOST[:PORT] (Qualisys QTM's RT "
                        "protocol) or natnet://HOST[:PORT] (OptiTrack Motive); the rig file's markers = [...] or "
                        "reference = \"NAME\" say which streamed markers or rigid body each body follows. The "
                        "mount and the world are found online from the first seconds of motion (or the mount read "
                        "from --from-check); the HUD shows the reference's rate, latency, occlusions and each "
                        "body's error, the ribbon is coloured by it, the a key turns the IMU world onto the mocap's, "
                        "and its frames are recorded in the same file")
    p.add_argument("--from-check", metavar="OUTDIR",
                   help="with --reference: take the sensor-to-cluster mount from a check output folder (its "
                        "metrics.json) instead of finding it online")
    add_estimator_options(p, bias_auto="as the samples come, updated whenever the sensor is still; the HUD shows it")
    add_view_options(p, live=True)
    p.add_argument("--serve", nargs="?", const="", metavar="HOST:PORT",
                   help="also stream the standard channels (ROS 2 Imu, MagneticField, tf2 transforms) to a Foxglove "
                        "WebSocket server at HOST:PORT (default 127.0.0.1:8765, this machine only; 0.0.0.0:8765 "
                        "lets other machines connect): in Foxglove, Open connection -> Foxglove WebSocket -> "
                        "ws://HOST:PORT")
    p.set_defaults(run=run)


def default_output(now: float | None = None) -> Path:
    """``imurig-live-YYYYmmdd-HHMMSS.mcap`` in the working folder (local time)."""
    return Path(time.strftime("imurig-live-%Y%m%d-%H%M%S.mcap", time.localtime(now)))


def run(args) -> int:
    with StopSignals() as stops:        # SIGINT/SIGTERM however the process was started (cli/signals.py)
        status = _run(args, stops)
    return stops.end(status)         # after a signal: exit now, without tearing the VTK scene down


def _run(args, stops: StopSignals) -> int:
    from imurig.cli.commands._common import check_output, require_display, sensor_ports_and_rig
    from imurig.cli.sessions.live import run_live
    from imurig.cli.sessions.streams import stream_params
    from imurig.cli.sessions.view_options import SCREENSHOT_SUFFIXES, parse_size

    if args.duration is not None and not args.duration > 0:      # nan too: a window that would never end
        raise InputError(f"--duration takes a positive number of seconds, got {args.duration}")
    if args.screenshot and args.duration is None:
        raise InputError("--screenshot needs --duration S (how long to run before the picture)")
    check_output(args.screenshot, "--screenshot", suffixes=SCREENSHOT_SUFFIXES, example="live.png",
                 overwrite=args.overwrite, inputs=[args.rig])
    size = parse_size(args.size)
    out = None if args.no_record else check_output(args.output or str(default_output()), "-o",
                                                     overwrite=args.overwrite, example="session.mcap",
                                                     inputs=[args.rig], keep_partial=True)
    if not args.screenshot:
        require_display("live", "--screenshot PNG with --duration S")
    ports, rig = sensor_ports_and_rig(args.port, args.rig)     # sensor id -> port
    if args.no_calibration and rig is not None:
        from imurig.rig.applied_calibration import uncalibrated_rig

        rig = uncalibrated_rig(rig)
    baud, protocol = parse_baud(args.baud), args.protocol
    if baud is not None and protocol == "auto":
        raise InputError("--protocol auto needs --baud auto (detection tries both); give --protocol with --baud")
    if args.colour in ("error", "heading-error", "inclination-error") and not args.reference:
        raise InputError(f"--colour {args.colour} needs --reference qtm://HOST or natnet://HOST")
    if args.from_check and not args.reference:
        raise InputError("--from-check needs --reference (the mount it reads is of the reference's body)")
    if args.reference:
        from imurig.drivers.reference.base import parse_reference_url

        parse_reference_url(args.reference)
        if rig is None:
            raise InputError(f"--reference {args.reference} needs --rig RIG.toml naming each body's markers = "
                             f"[...] or reference = \"NAME\"")
        if args.colour is None:
            args.colour = "error"
    params = stream_params(args, offline=False)
    return run_live(args, stops, out=out, size=size, ports=ports, rig=rig, baud=baud, protocol=protocol,
                    params=params)
