"""``imurig replay LOG``: a recording through the live decoder and the rig stream into the ribbon view (window, PNG
or movie)."""
from __future__ import annotations

import sys
from pathlib import Path

from imurig.cli.commands._common import add_estimator_options
from imurig.drivers.protocols import PROTOCOLS
from imurig.errors import InputError
from imurig.viz.keys import help_sentence

#: --colour: what the trails are coloured by; the error kinds need --reference
COLOURS = ("time", "speed", "point", "error", "heading-error", "inclination-error")
ERROR_COLOURS = {"error": "total", "heading-error": "heading", "inclination-error": "inclination"}
SCREENSHOT_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")   # what pyvista's screenshot writes
MOVIE_SUFFIXES = (".mp4", ".gif")


def add_view_options(p, live: bool) -> None:
    """The view's options, the same live and in replay (``--trail-s``, ``--path``, ``--no-labels``, ``--tube``,
    ``--follow``, ``--lean``, ``--size``)."""
    from imurig.viz.view import DEFAULT_TRAIL_S

    default = f"{DEFAULT_TRAIL_S:g} s" + ("" if live else " in a window, the whole log in a --screenshot or --movie")
    p.add_argument("--trail-s", metavar="S|all", default=None, type=parse_trail,
                   help=f"time window of the trails, older parts fading (default {default}; all: everything)")
    p.add_argument("--path", choices=("frame", "parallel"), default="frame",
                   help="frame: each point's frame-driven ribbon (width along its body's y axis); parallel: beside it, "
                        "the parallel-transport ribbon of the point's path (closed loops corrected), so that the "
                        "twist the path alone does not explain shows as the angle between the two (default frame)")
    p.add_argument("--no-labels", action="store_true", help="no names at the traced points and bodies")
    p.add_argument("--size", default="1024x768", metavar="WxH", help="window/image size in pixels (default 1024x768)")
    p.add_argument("--tube", action="store_true", help="sweep a tube (circular cross-section) instead of a ribbon")
    p.add_argument("--follow", action="store_true", help="camera follows the body (key f toggles)")
    p.add_argument("--lean", action="store_true",
                   help="no shaded sphere or gradient, unlit trail, the world axes drawn in the scene instead of "
                        "the corner marker: cheaper frames in software rendering")
    p.add_argument("--msaa", type=int, default=0, metavar="N",
                   help="anti-aliasing samples of the window (default 0: off; a software renderer, as on a machine "
                        "without a GPU, draws several times slower with 8; on a GPU 4 or 8 is cheap and smoother)")


def parse_trail(text: str) -> float:
    """``--trail-s``: seconds > 0, or ``all`` (infinity: everything)."""
    if text.strip().lower() in ("all", "inf"):
        return float("inf")
    try:
        value = float(text)
    except ValueError:
        value = 0.0
    if not value > 0:
        import argparse

        raise argparse.ArgumentTypeError(f"takes seconds > 0 or 'all', got {text!r}")
    return value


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
                        "one port per sensor, its device clocks put on the recording's receive clock")
    add_view_options(p, live=False)
    p.set_defaults(run=run)


def parse_size(text: str) -> tuple[int, int]:
    """``"800x600"`` -> (800, 600), or an InputError naming --size."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        w = h = 0
    if w < 64 or h < 64:
        raise InputError(f"--size takes WIDTHxHEIGHT in pixels, each at least 64 (e.g. 1024x768), got {text!r}")
    return w, h


def stream_params(args, offline: bool):
    """The rig stream's settings from ``--estimator`` and ``--bias``."""
    from imurig.rig.estimate.bias import BiasSpec
    from imurig.rig.estimate.estimators import estimator_class
    from imurig.rig.stream import StreamParams

    estimator_class(args.estimator)        # a missing package is named before any work
    return StreamParams(estimator=args.estimator, bias=BiasSpec.parse(args.bias, offline=offline))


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


def view_options(args, offscreen: bool, title: str):
    """The view's options from the command line (live and replay share them)."""
    import math

    from imurig.viz.view import DEFAULT_TRAIL_S, ViewOptions

    trail = args.trail_s if args.trail_s is not None else (math.inf if offscreen else DEFAULT_TRAIL_S)
    colour = args.colour
    error_label = "error"
    if colour in ERROR_COLOURS:
        error_label = {"total": "error", "heading": "heading error", "inclination": "inclination error"}[
            ERROR_COLOURS[colour]]
        colour = "error"
    return ViewOptions(colour=colour, tube=args.tube, follow=args.follow, lean=args.lean, title=title,
                       trail_s=None if math.isinf(trail) else trail, labels=not args.no_labels,
                       paths=("frame", "parallel") if args.path == "parallel" else ("frame",),
                       error_label=error_label)


def run(args) -> int:
    offscreen = check_args(args)
    size = parse_size(args.size)
    from imurig.drivers.replay import ReplayClock

    stream = replay_stream(args, ReplayClock(args.speed, paused=offscreen), say=lambda text: print(
        f"imurig replay: {text}", file=sys.stderr))
    from imurig.viz.scene import new_plotter
    from imurig.viz.view import RibbonView

    first = next(iter(stream.replay.channels.values()))
    options = view_options(args, offscreen, f"imurig replay {first.capture.path.name}")
    if offscreen:
        options.frozen_budget = 1_000_000   # a still can afford every ring
        options.still = bool(args.screenshot) and not args.movie
    plotter = new_plotter(offscreen, size, options.title, multi_samples=args.msaa)
    view = RibbonView(plotter, stream.rig, options, frames=stream.step, playback=stream)
    code = _show(args, view, stream, plotter, offscreen)
    for sensor, changes in stream.bias_changes().items():
        for change in changes[:1]:
            print(f"imurig replay: {sensor}: {change.summary()}", file=sys.stderr)
    return code


def broad_reference(path: str, block, params, rate_hz: float):
    """(kept here for its callers) :func:`imurig.cli.commands._replay_reference.broad_reference`."""
    from imurig.cli.commands._replay_reference import broad_reference as make

    return make(path, block, params, rate_hz)


def replay_stream(args, clock, say=lambda text: None):
    """The rig stream a replay runs (``args``: log, port, rig, protocol, estimator, bias, reference and its
    options): every channel decoded once for its rate and clock map, then replayed on ``clock`` through
    :class:`RigStream`. ``say`` gets a line per channel."""
    from imurig.cli.commands._replay_reference import replay_reference
    from imurig.drivers.sources import open_replay
    from imurig.rig.model import default_rig, load_rig, pointers_rig
    from imurig.rig.stream import RigStream, SensorSetup, block_rate_hz

    params = stream_params(args, offline=False)
    rig = load_rig(args.rig) if args.rig else None
    reference_path = getattr(args, "reference", None)
    channels = sensor_channels(args.log, args.port or [], rig, args.rig)
    if channels is not None and len(channels) > 1 and reference_path:
        raise InputError("--reference and --colour error take a replay of one sensor (a BROAD trial's log)")
    replay = open_replay(args.log, channels, args.protocol, clock)
    sensors = list(replay.channels)
    if len(sensors) > 1 and reference_path:
        raise InputError(f"{args.log}: --reference and --colour error take a replay of one sensor; choose the "
                         f"port with --port ({', '.join(sensors)})")
    if rig is None:
        rig = default_rig(sensors[0]) if len(sensors) == 1 else pointers_rig(sensors)
    setups = {}
    kind = ERROR_COLOURS.get(getattr(args, "colour", None) or "error", "total")
    for sensor, ch in replay.channels.items():
        name = ch.capture.port if sensor == ch.capture.port.rsplit("/", 1)[-1] else f"{sensor} = {ch.capture.port}"
        say(f"{args.log}: {name} ({ch.protocol}): {ch.summary}")
        for note in ch.capture.notes:
            say(note)
        rate = block_rate_hz(ch.block, params.estimator)
        reference = q0 = None
        if reference_path:
            q0, reference = replay_reference(reference_path, ch.block, params, rate, kind=kind,
                                             markers=getattr(args, "markers", None),
                                             marker_unit=getattr(args, "marker_unit", None),
                                             lab_up=getattr(args, "lab_up", "z"),
                                             check_folder=getattr(args, "from_check", None), say=say)
        setups[sensor] = SensorSetup(q0=q0, rate_hz=rate, reference=reference)
    stream = RigStream(rig, replay.sources, params, setups, to_host=replay.to_host, replay=replay)
    say(f"{len(sensors)} port{'s' if len(sensors) > 1 else ''}, {replay.duration_s:.2f} s of log; estimator "
        f"{params.estimator}, bias {args.bias}")
    return stream


def sensor_channels(log: str, ports: list[str], rig, rig_path: str | None) -> dict[str, str | None] | None:
    """Sensor id -> recording channel to replay (one channel: ``{sensor: port or None}``), or None for every port
    of the recording, each its own sensor. Several channels replay together for several ``--port`` or a rig with
    several sensors. A rig's sensors take the ``--port SENSOR=PORT`` given, else the port a live recording names
    for them (its metadata), else the port named like them. Raises :class:`InputError` saying how to map what is
    missing."""
    from imurig.rig.channels.recording_rig import rig_channels
    from imurig.cli.commands._common import parse_sensor_ports
    from imurig.drivers.capture import find_channel
    from imurig.drivers.recording import is_mcap, read_recording

    sensors = rig.sensors if rig is not None else ()
    given = parse_sensor_ports(ports)                  # checked as everywhere
    if len(sensors) == 1 and len(given) > 1:
        raise InputError(f"{rig_path}: the rig has one sensor ({sensors[0]}); give one --port, or a rig with a "
                         f"sensor per port")
    if not sensors and len(given) <= 1:
        return dict(given) or None                     # None: the recording's ports, each its own sensor
    mcap = Path(log).is_file() and is_mcap(log)
    if not mcap:
        if len(sensors) > 1 or len(given) > 1:
            raise InputError(f"{log}: a raw byte capture holds one port; several sensors need an .mcap recording")
        return {sensors[0]: next(iter(given.values()), None)}
    if len(sensors) == 1 and given:
        return {sensors[0]: next(iter(given.values()))}
    rec = read_recording(log, keep_decoded=False)
    if not sensors:
        given = {sensor: find_channel(rec, port, log) for sensor, port in given.items()}
        if len(set(given.values())) != len(given):
            raise InputError("--port: the same port drives two sensors")
        return given
    if not rec.raw:                                    # open_replay says what the file lacks
        return {s: None for s in sensors} if len(sensors) == 1 else {s: s for s in sensors}
    return rig_channels(rec, rig, given, rig_path)


def _movie_progress(path: str):
    """A progress callback printing ``frame k/n`` to stderr every 2 s (in place on a terminal)."""
    import time

    interactive = sys.stderr.isatty()
    state = {"next": time.monotonic() + 2.0}

    def report(done: int, total: int) -> None:
        now = time.monotonic()
        if now < state["next"] and done < total:
            return
        state["next"] = now + 2.0
        line = f"imurig replay: {path}: frame {done}/{total}"
        if interactive:
            print("\r" + line + ("\n" if done == total else ""), end="", file=sys.stderr, flush=True)
        elif done < total:
            print(line, file=sys.stderr, flush=True)

    return report


def _show(args, view, stream, plotter, offscreen: bool) -> int:
    """Screenshot, movie or the interactive window of a prepared replay view."""
    import math

    from imurig.viz.run import bind_replay_keys, movie_span, run_window, screenshot_at, write_movie

    if args.screenshot:
        screenshot_at(view, stream, args.at, args.screenshot)
        print(f"imurig replay: wrote {args.screenshot}", file=sys.stderr)
    if args.movie:
        start, end = movie_span(stream.duration_s, args.at, args.length)
        frames = int(math.floor((end - start) * args.fps / args.speed + 1e-9)) + 1
        what = (f"replay {start:.1f}–{end:.1f} s ({end - start:.1f} s of log at x{args.speed:g}: {frames} frames, "
                f"{frames / args.fps:.1f} s at {args.fps} fps)")
        print(f"imurig replay: {args.movie}: {what}", file=sys.stderr)
        n = write_movie(view, stream, args.movie, args.speed, fps=args.fps, start_s=start, end_s=end,
                        progress=_movie_progress(args.movie))
        print(f"imurig replay: wrote {args.movie} ({n} frames: {what.split(' (')[0]})", file=sys.stderr)
    if offscreen:
        plotter.close()
        return 0
    bind_replay_keys(view, stream)
    stream.clock.seek(0.0)                   # start the clock once the window is ready
    run_window(view)
    return 0
