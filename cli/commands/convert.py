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

The work is :func:`imurig.rig.channels.convert.convert_file`; this parses the options and prints.
"""
from __future__ import annotations

import sys

from imurig.cli.commands._common import add_overwrite_option, check_output
from imurig.drivers.capture import SYNTHETIC_BAUD, SYNTHETIC_CHUNK_BYTES
from imurig.drivers.inputs import AUTO
from imurig.drivers.protocols import PROTOCOLS
from imurig.errors import InputError
from imurig.rig.channels.convert import DEFAULT_ESTIMATOR, convert_file
from imurig.rig.estimate.estimators import ALL_ESTIMATORS, AUTO_ESTIMATOR

OUTPUT_KINDS = (".csv", ".mcap", ".rrd")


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
    p.add_argument("--estimator", choices=(AUTO_ESTIMATOR, *ALL_ESTIMATORS),
                   help=f"orientation estimator of the standard channels (default {DEFAULT_ESTIMATOR}); giving it "
                        f"recomputes a recording's standard channels")
    p.add_argument("--bias", metavar="SPEC",
                   help="gyro bias for the standard channels: auto (default: found from rest as live does), none, "
                        "or X,Y,Z in rad/s; giving it recomputes a recording's standard channels")
    p.set_defaults(run=run)


def _say(text: str) -> None:
    print(f"imurig convert: {text}", file=sys.stderr)


def run(args) -> int:
    out = check_output(args.output, "-o", example="out.csv", overwrite=args.overwrite, inputs=[args.input, args.rig])
    if out.suffix.lower() not in OUTPUT_KINDS:
        raise InputError(f"-o {args.output}: output must end with .csv (samples), .mcap (recording) or .rrd (Rerun)")
    lines = convert_file(args.input, out, say=_say, protocol=args.protocol, ports=args.port or [], baud=args.baud,
                         chunk_bytes=args.chunk_bytes, rig_path=args.rig, estimator=args.estimator, bias=args.bias,
                         write_rrd=_write_rrd)
    for line in lines:
        print(line, file=sys.stderr)
    return 0


def _write_rrd(out, posed) -> str:
    from imurig.cli.rrd import write_rrd

    try:
        return write_rrd(out, posed)
    except RuntimeError as exc:          # Rerun's file writer says only that its thread stopped: tell why
        import errno
        import shutil

        if shutil.disk_usage(out.parent).free < 1 << 20:
            raise OSError(errno.ENOSPC, "No space left on device", str(out)) from exc
        raise InputError(f"cannot write {out}: {exc}") from exc
