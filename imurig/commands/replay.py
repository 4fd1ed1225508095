"""``imurig replay LOG``: a recording through the live decoder into the ribbon view (window, PNG or movie)."""
from __future__ import annotations

import sys

from drivers.capture import open_capture
from drivers.protocols import PROTOCOLS, make_decoder
from imurig.errors import InputError

COLOURS = ("time", "speed", "error")


def add_parser(sub) -> None:
    p = sub.add_parser("replay", help="replay a recording in the ribbon view (or render it to a PNG or movie)",
                       description="Replay a recording (.mcap) or a raw byte capture through the same decoder "
                                   "as live, integrate it and show the ribbon swept by the body. Times (--at) are "
                                   "replay positions: seconds from the start of the recording, at the pace the "
                                   "bytes were received.")
    p.add_argument("log", metavar="LOG", help=".mcap recording or raw byte capture")
    p.add_argument("--protocol", choices=sorted(PROTOCOLS),
                   help="wire protocol (default: the one the recording names)")
    p.add_argument("--port", action="append", metavar="[SENSOR=]PORT",
                   help="raw channel of a recording with several ports; repeat to replay several together, and "
                        "give SENSOR=PORT to say which rig sensor a port drives (default: the rig's sensor ids "
                        "matched to the ports' names)")
    p.add_argument("--speed", type=float, default=1.0, help="replay speed factor (default 1: real time)")
    p.add_argument("--screenshot", metavar="PNG", help="render offscreen at --at (default: the end), save, exit")
    p.add_argument("--movie", metavar="MP4|GIF", help="render the replay offscreen to a movie (paced by --speed)")
    p.add_argument("--at", type=float, metavar="T", help="replay position in s for --screenshot; end of --movie")
    p.add_argument("--fps", type=int, default=30, help="movie frames per second (default 30)")
    p.add_argument("--size", default="1024x768", metavar="WxH", help="window/image size in pixels (default 1024x768)")
    p.add_argument("--colour", choices=COLOURS, default="time", help="colour the ribbon by time, angular speed or error against --reference (default time)")
    p.add_argument("--reference", metavar="BROAD.hdf5",
                   help="reference orientations (the BROAD trial the log was made from): the integrator starts so "
                        "that it meets the reference at its first valid row, the HUD shows the current error, "
                        "--colour error colours by it")
    p.add_argument("--bias", default="none", metavar="SPEC",
                   help="gyro bias subtracted before integrating: none (default), auto (the log's first rest "
                        "phase), X,Y,Z in rad/s, or rest:T0,T1 (a window in device time, s)")
    p.add_argument("--rig", metavar="RIG.toml",
                   help="rig file: every point of interest sweeps a ribbon, every body shows its frame "
                        "(default: a unit pointer along the sensor's x axis); a rig with several sensors replays "
                        "one port per sensor, its device clocks put on the recording's receive clock")
    p.add_argument("--lean", action="store_true",
                   help="no shaded sphere or gradient, unlit trail: cheaper frames in software rendering")
    p.add_argument("--tube", action="store_true", help="sweep a tube (circular cross-section) instead of a ribbon")
    p.add_argument("--follow", action="store_true", help="camera follows the body (key f toggles)")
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


def load_reference(path: str, bias_rad_s=None):
    """A BROAD trial's ``opt_quat`` as a function of time from the first sample (s) -> (N, 4), NaN where the
    optical tracking was lost or past the end, and the integrator's start ``q0``: chosen so that the trial's own
    gyro, integrated (causal4, less ``bias_rad_s``) from it, meets the reference exactly at its first valid row."""
    import numpy as np

    from drivers.broad import is_broad, read_broad
    from rig import quat
    from rig.integrate import integrate

    if not is_broad(path):
        raise InputError(f"{path}: not a BROAD trial (HDF5 with imu_gyr, opt_quat, ...)")
    trial = read_broad(path)
    ref = trial.opt_quat
    valid = np.flatnonzero(np.all(np.isfinite(ref), axis=1))
    if not len(valid):
        raise InputError(f"{path}: opt_quat has no valid row")

    def at(t_rel_s: np.ndarray) -> np.ndarray:
        i = np.rint(np.asarray(t_rel_s) * trial.rate_hz).astype(np.int64)
        out = np.full((len(i), 4), np.nan)
        ok = (i >= 0) & (i < len(ref))
        out[ok] = ref[i[ok]]
        return out

    v = int(valid[0])
    q_rel, _ = integrate(trial.t_s[:v + 1], trial.block.gyro_rad_s[:v + 1], method="causal4",
                         bias_rad_s=bias_rad_s)
    return at, quat.normalize(quat.multiply(ref[v], quat.conjugate(q_rel[-1])))


def run(args) -> int:
    if args.speed <= 0:
        raise InputError(f"--speed must be > 0, got {args.speed}")
    if args.fps <= 0:
        raise InputError(f"--fps must be > 0, got {args.fps}")
    size = parse_size(args.size)
    rig = None
    if args.rig:
        from rig.model import load_rig

        rig = load_rig(args.rig)
    channels = sensor_channels(args.log, args.port or [], rig, args.rig)
    if channels is None:
        port = args.port[0].split("=", 1)[-1] if args.port else None
        return _run_one(args, size, rig, port)
    return _run_several(args, size, rig, channels)


def sensor_channels(log: str, ports: list[str], rig, rig_path: str | None) -> dict[str, str] | None:
    """Sensor id -> recording channel when several channels replay together (several --port, or a rig with several
    sensors); None for the one-channel replay. Raises :class:`InputError` saying how to map what is missing."""
    from drivers.capture import find_channel
    from drivers.recording import is_mcap, read_recording
    from imurig.commands._common import match_rig_sensors, parse_sensor_ports

    sensors = rig.sensors if rig is not None else ()
    if len(sensors) <= 1 and len(ports) <= 1:
        return None
    if len(sensors) == 1:
        raise InputError(f"{rig_path}: the rig has one sensor ({sensors[0]}); give one --port, or a rig with a "
                         f"sensor per port")
    if not is_mcap(log):
        raise InputError(f"{log}: a raw byte capture holds one port; several sensors need an .mcap recording")
    rec = read_recording(log)
    names = list(rec.raw)
    given = {sensor: find_channel(rec, port, log) for sensor, port in parse_sensor_ports(ports).items()}
    if len(set(given.values())) != len(given):
        raise InputError("--port: the same port drives two sensors")
    if not sensors:
        return given
    return match_rig_sensors(given, rig, rig_path, {n.rsplit("/", 1)[-1]: n for n in names})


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


def _show(args, view, source, plotter, offscreen: bool) -> int:
    """Screenshot, movie or the interactive window of a prepared replay view."""
    from viz.run import bind_replay_keys, run_window, screenshot_at, write_movie

    if args.screenshot:
        screenshot_at(view, source, args.at, args.screenshot)
        print(f"imurig replay: wrote {args.screenshot}", file=sys.stderr)
    if args.movie:
        n = write_movie(view, source, args.movie, args.speed, fps=args.fps, end_s=args.at,
                        progress=_movie_progress(args.movie))
        print(f"imurig replay: wrote {args.movie} ({n} frames)", file=sys.stderr)
    if offscreen:
        plotter.close()
        return 0
    bind_replay_keys(view, source)
    source.clock.seek(0.0)                   # start the clock once the window is ready
    run_window(view)
    return 0


def _run_several(args, size, rig, channels: dict[str, str]) -> int:
    """Several channels on one replay clock (a rig with several sensors, or pointers side by side)."""
    import numpy as np

    from drivers.capture import channel_protocols, decode_capture, open_captures
    from drivers.clockmap import offline_clock_map
    from drivers.replay import ReplayClock
    from drivers.sample import samples_to_block
    from rig.bias import resolve_bias
    from viz.scene import new_plotter
    from viz.sources import MultiReplaySource
    from viz.view import RibbonView, ViewOptions

    if args.reference or args.colour == "error":
        raise InputError("--reference and --colour error take a replay of one sensor (a BROAD trial's log)")
    captures = open_captures(args.log, list(channels.values()))
    protocols = channel_protocols(captures[0].recording)
    offscreen = bool(args.screenshot or args.movie)
    clock = ReplayClock(args.speed, paused=offscreen)
    inputs, biases, to_host = {}, {}, {}
    for (sensor, channel), capture in zip(channels.items(), captures):
        protocol = args.protocol or protocols.get(channel)
        if protocol is None:
            raise InputError(f"{args.log}: the recording does not name the protocol of port {channel}; give "
                             f"--protocol ({', '.join(sorted(PROTOCOLS))})")
        check, pairs = make_decoder(protocol, sensor_id=sensor), []
        block = samples_to_block(decode_capture(capture, check, pairs))
        if len(block) < 2:
            raise InputError(f"{args.log}: port {channel}: fewer than 2 gyro samples decoded as {protocol} "
                             f"({check.stats.summary()})")
        name = channel if sensor == channel else f"{sensor} = {channel}"
        print(f"imurig replay: {args.log}: {name} ({protocol}): {check.stats.summary()}", file=sys.stderr)
        bias = resolve_bias(args.bias, block.t_s, block.gyro_rad_s)
        if bias.source != "none":
            biases[sensor] = bias.bias_rad_s
            print(f"imurig replay: {sensor}: {bias.summary()}", file=sys.stderr)
        inputs[sensor] = (capture, lambda protocol=protocol, sensor=sensor: make_decoder(protocol, sensor_id=sensor))
        to_host[sensor] = offline_clock_map(*np.array(pairs).T)
    source = MultiReplaySource(inputs, clock, to_host)
    print(f"imurig replay: {len(inputs)} ports, {source.duration_s:.2f} s of log", file=sys.stderr)
    options = ViewOptions(colour=args.colour, tube=args.tube, follow=args.follow, lean=args.lean,
                          title=f"imurig replay {captures[0].path.name}", rig=rig, bias_rad_s=biases or None)
    if offscreen:
        options.frozen_budget = 1_000_000   # a still can afford every ring
    plotter = new_plotter(offscreen, size, options.title)
    view = RibbonView(plotter, source, options, clock=clock)
    for sensor in inputs:
        view.add_sensor(sensor)
    return _show(args, view, source, plotter, offscreen)


def _run_one(args, size, rig, port: str | None) -> int:
    capture = open_capture(args.log, port=port)
    protocol = args.protocol
    if protocol is None:
        if capture.recording is not None:
            from drivers.capture import channel_protocols

            protocol = channel_protocols(capture.recording).get(capture.port)
        if protocol is None:
            raise InputError(f"{args.log}: the log does not name its protocol; give --protocol "
                             f"({', '.join(sorted(PROTOCOLS))})")
    from drivers.capture import decode_capture
    from drivers.replay import ReplayClock
    from drivers.sample import samples_to_block
    from rig.bias import resolve_bias
    from viz.sources import ReplaySource

    offscreen = bool(args.screenshot or args.movie)
    check = make_decoder(protocol, sensor_id=capture.port)
    block = samples_to_block(decode_capture(capture, check))
    gyro = len(block)
    if gyro < 2:
        raise InputError(f"{args.log}: fewer than 2 gyro samples decoded as {protocol} ({check.stats.summary()})")
    clock = ReplayClock(args.speed, paused=offscreen)
    source = ReplaySource(capture, lambda: make_decoder(protocol, sensor_id=capture.port), clock)
    print(f"imurig replay: {args.log}: {check.stats.summary()}; {source.duration_s:.2f} s of log",
          file=sys.stderr)
    from viz.scene import new_plotter
    from viz.view import RibbonView, ViewOptions

    options = ViewOptions(colour=args.colour, tube=args.tube, follow=args.follow, lean=args.lean,
                          title=f"imurig replay {capture.path.name}")
    options.rig = rig
    bias = resolve_bias(args.bias, block.t_s, block.gyro_rad_s)
    if bias.source != "none":
        options.bias_rad_s = bias.bias_rad_s
        print(f"imurig replay: {bias.summary()}", file=sys.stderr)
    if args.reference:
        options.reference, options.q0 = load_reference(args.reference, options.bias_rad_s)
    elif args.colour == "error":
        raise InputError("--colour error needs --reference BROAD.hdf5")
    if offscreen:
        options.frozen_budget = 1_000_000   # a still can afford every ring
    plotter = new_plotter(offscreen, size, options.title)
    view = RibbonView(plotter, source, options, clock=clock)
    view.add_sensor(capture.port)
    return _show(args, view, source, plotter, offscreen)
