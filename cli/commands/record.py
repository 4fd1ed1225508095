"""``imurig record``: record serial ports to an .mcap file (raw bytes with receive times, events, samples). This
command checks its options; the session (``cli/sessions/record.py``) records."""
from __future__ import annotations

from imurig.cli.commands._common import PORT_HELP, check_output, parse_baud, sensor_ports_and_rig
from imurig.cli.signals import StopSignals
from imurig.drivers.protocols import PROTOCOLS
from imurig.errors import InputError
from imurig.rig.estimate.estimators import ALL_ESTIMATORS, AUTO_ESTIMATOR


def add_parser(sub) -> None:
    p = sub.add_parser(
        "record", help="record a serial port to an .mcap file (raw bytes with receive times)",
        description="Record serial ports (or TCP, UDP and BLE links) to an .mcap file: the bytes of every read() verbatim with its receive "
                    "time, events (open with port, baud, USB ids and protocol; close; error; reconnect; gap), the "
                    "decoded samples as a JSON convenience copy, the standard channels (per sensor a ROS 2 "
                    "sensor_msgs/Imu with imurig's orientation estimate and a MagneticField; tf2 transforms of every "
                    "body and traced point of the rig) and metadata (imurig version, host, command line, rig "
                    "file). Ctrl-C (SIGINT) or SIGTERM stops and closes the file cleanly, however the process was "
                    "started (also as a background job of a script). After an unplug the port is found again "
                    "(same path or same USB serial number) and reopened unless --no-reconnect.",
        epilog="exit status: 0 when --duration has run out; 130 after Ctrl-C/SIGINT and 143 after SIGTERM (the "
               "file is closed with its footer in each case); 1 on an error: a port lost with --no-reconnect, a "
               "decoder that failed, or a recording that failed (disk full, file removed), printed in one line.")
    p.add_argument("--port", action="append", required=True, metavar="[SENSOR=]PORT",
                   help=PORT_HELP)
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
    p.add_argument("--no-host-info", action="store_true",
                   help="leave this machine's host name and the full command line (paths, port names) out of the "
                        "recording's metadata, where they are stored by default")
    p.add_argument("--rig", metavar="RIG.toml",
                   help="rig file of the standard channels: frame ids and transform tree (default: a unit pointer "
                        "per sensor); a rig with several sensors needs a --port each; its text is kept in the "
                        "recording")
    p.add_argument("--no-calibration", action="store_true",
                   help="apply no sensor calibration, whatever the rig file's [sensor.ID] tables say (the "
                        "standard channels and the poses then come from the raw samples)")
    p.add_argument("--estimator", choices=(AUTO_ESTIMATOR, *ALL_ESTIMATORS), default=AUTO_ESTIMATOR,
                   help="orientation estimator of the standard channels, as imurig live runs it (default auto: "
                        "vqf for a sensor with an accelerometer, else gyro)")
    p.add_argument("--bias", default="auto", metavar="SPEC",
                   help="gyro bias before the estimator: auto (default: found from rest online), none, or X,Y,Z "
                        "in rad/s")
    p.set_defaults(run=run)


def run(args) -> int:
    with StopSignals() as stops:
        status = _record(args, stops)
    return stops.end(status)         # after a signal: exit now, the file is closed


def _record(args, stops: StopSignals) -> int:
    from imurig.cli.sessions.record import run_record
    from imurig.cli.sessions.streams import stream_params

    out = check_output(args.output, "-o", overwrite=args.overwrite, example="session.mcap", inputs=[args.rig],
                       keep_partial=True)
    if args.duration is not None and not args.duration > 0:      # nan too: a recording that would never end
        raise InputError(f"--duration takes a positive number of seconds, got {args.duration}")
    baud = parse_baud(args.baud)
    ports, rig = sensor_ports_and_rig(args.port, args.rig)     # sensor id -> port
    if args.no_calibration and rig is not None:
        from imurig.rig.applied_calibration import uncalibrated_rig

        rig = uncalibrated_rig(rig)
    params = stream_params(args, offline=False)

    return run_record(args, stops, out=out, baud=baud, ports=ports, rig=rig, params=params)
