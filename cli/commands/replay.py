"""``imurig replay LOG``: a recording through the live decoder and the rig stream into the ribbon view (window, PNG
or movie). This command checks its options; the session (``cli/sessions/replay.py``) runs the replay."""
from __future__ import annotations

from imurig.cli.commands._common import add_estimator_options
from imurig.cli.sessions.view_options import (
    COLOURS,
    ERROR_COLOURS,
    MOVIE_SUFFIXES,
    SCREENSHOT_SUFFIXES,
    add_view_options,
    parse_size,
)
from imurig.drivers.protocols import PROTOCOLS
from imurig.errors import InputError
from imurig.viz.keys import help_sentence


def add_parser(sub) -> None:
    p = sub.add_parser("replay", help="replay a recording in the ribbon view (or render it to a PNG or movie)",
                       description="Replay a recording (.mcap) or a raw byte capture through the same decoder "
                                   "and the same rig stream as live (bias, estimator, rig posing), and show the "
                                   "ribbon swept by each traced point. Times (--at) are replay positions: seconds "
                                   "from the start of the recording, at the pace the bytes were received. A "
                                   "recording of several ports replays every port, one body each, unless --port or "
                                   "--rig say otherwise. " + help_sentence("replay"))
    p.add_argument("log", metavar="LOG", help=".mcap recording or raw byte capture")
    p.add_argument("--protocol", choices=["auto", *sorted(PROTOCOLS)],
                   help="wire protocol (default: the one the recording names; auto: detect it from the bytes)")
    p.add_argument("--port", action="append", metavar="[SENSOR=]PORT",
                   help="raw channel of a recording with several ports; repeat to replay several together, and "
                        "give SENSOR=PORT to say which rig sensor a port drives (default: every port, or the rig's "
                        "sensor ids matched to the ports' names)")
    p.add_argument("--speed", type=float, default=1.0, help="replay speed factor (default 1: real time)")
    p.add_argument("--screenshot", metavar="PNG", help="render offscreen at --at (default: the end), save, exit")
    p.add_argument("--movie", metavar="MP4|GIF",
                   help="render the replay offscreen to a movie: from --at (default 0) for --length s of replay "
                        "(default: to the end), paced by --speed, so it lasts LENGTH/SPEED s; the command says "
                        "what it records")
    p.add_argument("--at", type=float, metavar="T",
                   help="replay position in s of the --screenshot (default: the end), or where the --movie starts "
                        "(default 0; everything before it is drawn in its first frame)")
    p.add_argument("--length", type=float, metavar="S",
                   help="seconds of replay the --movie records from --at (default: to the end)")
    p.add_argument("--fps", type=int, default=30, help="movie frames per second (default 30)")
    p.add_argument("--overwrite", action="store_true", help="replace PNG or MP4 if it exists (default: refuse)")
    p.add_argument("--colour", choices=COLOURS, default=None,
                   help="colour the trails by time, angular speed, traced point (a colour each, time fading), or "
                        "the total, heading or inclination error against --reference (default: time for one "
                        "point, point for a rig)")
    p.add_argument("--reference", metavar="REF",
                   help="what imurig check takes: markers (C3D, TRC, CSV), an orientation CSV (t,qw,qx,qy,qz) or "
                        "a BROAD trial (the one the log was made from); the clock offset and the mount are found "
                        "(or read from --from-check), the HUD shows the current error, --colour error colours by it")
    p.add_argument("--from-check", metavar="OUTDIR",
                   help="take the clock offset, sensor mount and estimator alignment from a check output folder "
                        "(its metrics.json) instead of finding them")
    p.add_argument("--markers", metavar="A,B,C[,...]", type=lambda text: tuple(text.split(",")),
                   help="the reference's cluster markers in order (default: all; as in imurig check)")
    p.add_argument("--marker-unit", choices=("m", "mm"), default=None, help="unit of a marker CSV (default m)")
    p.add_argument("--lab-up", choices=("x", "y", "z"), default="z",
                   help="up axis of the marker lab frame, for heading and inclination errors (default z)")
    add_estimator_options(p, bias_auto="as the replay runs, as live does")
    p.add_argument("--rig", metavar="RIG.toml",
                   help="rig file: every point of interest sweeps a ribbon, every body shows its frame "
                        "(default: a unit pointer along the sensor's x axis); a rig with several sensors replays "
                        "one port per sensor, its device clocks put on the recording's receive clock; its "
                        "[sensor.ID] tables calibrate the samples")
    p.add_argument("--no-calibration", action="store_true",
                   help="apply no sensor calibration, whatever the rig file's [sensor.ID] tables say")
    add_view_options(p, live=False)
    p.set_defaults(run=run)



def check_args(args) -> bool:
    """Refuse bad options and bad output paths before the log is read; True for an offscreen run."""
    from pathlib import Path

    from imurig.cli.commands._common import check_output, require_display

    if args.speed <= 0:
        raise InputError(f"--speed must be > 0, got {args.speed}")
    if args.fps <= 0:
        raise InputError(f"--fps must be > 0, got {args.fps}")
    parse_size(args.size)
    if args.colour in ERROR_COLOURS and not args.reference:
        raise InputError(f"--colour {args.colour} needs --reference (markers, an orientation CSV or a BROAD trial)")
    if args.from_check and not args.reference:
        raise InputError("--from-check needs --reference: the file the check scored against")
    if args.reference and not Path(args.reference).is_file():
        raise InputError(f"--reference {args.reference}: no such file")
    inputs = [args.log, args.rig, args.reference, args.from_check]
    check_output(args.screenshot, "--screenshot", suffixes=SCREENSHOT_SUFFIXES, example="replay.png",
                 overwrite=args.overwrite, inputs=inputs)
    check_output(args.movie, "--movie", suffixes=MOVIE_SUFFIXES, example="replay.mp4", overwrite=args.overwrite,
                 inputs=inputs)
    if args.movie:
        from imurig.errors import require_module

        require_module("imageio", "movie", "--movie")
        if args.movie.lower().endswith(".mp4"):
            require_module("imageio_ffmpeg", "movie", "--movie (MP4)")
    offscreen = bool(args.screenshot or args.movie)
    if args.at is not None and not offscreen:
        raise InputError("--at is the replay position of --screenshot or the start of --movie; a window starts at "
                         "0 (seek with the slider or the arrow keys)")
    if getattr(args, "length", None) is not None:
        if not args.movie:
            raise InputError("--length is the seconds of replay a --movie records; give --movie MP4|GIF")
        if not args.length > 0:
            raise InputError(f"--length takes seconds of replay > 0, got {args.length:g}")
    if args.at is not None and args.at < 0:
        raise InputError(f"--at takes a replay position in s (≥ 0), got {args.at:g}")
    if not offscreen:
        require_display("replay", "--screenshot PNG or --movie MP4")
    return offscreen


def run(args) -> int:
    offscreen = check_args(args)
    size = parse_size(args.size)
    from imurig.cli.sessions.replay import run_replay

    return run_replay(args, offscreen, size)
