"""The replay session (``imurig replay``): a recording's channels through the rig stream on a replay clock, into
the ribbon view: a still (``--screenshot``), a movie (``--movie``) or the interactive window."""
from __future__ import annotations

import sys

from imurig.cli.sessions.streams import estimator_words, say_heading, stream_params
from imurig.cli.sessions.view_options import ERROR_COLOURS, view_options
from imurig.drivers.ports import default_sensor_id
from imurig.errors import InputError
from imurig.rig.estimate.estimators import resolve_estimator
from imurig.rig.channels.recording_rig import sensor_channels


def run_replay(args, offscreen: bool, size: tuple[int, int]) -> int:
    """Replay ``args.log`` (the parsed ``imurig replay`` options, checked) offscreen or in a window of ``size``
    pixels; says each channel, what it writes and the bias it found on stderr; returns the exit status."""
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


def replay_stream(args, clock, say=lambda text: None):
    """The rig stream a replay runs (``args``: log, port, rig, protocol, estimator, bias, reference and its
    options): every channel decoded once for its rate and clock map, then replayed on ``clock`` through
    :class:`RigStream`. ``say`` gets a line per channel."""
    from imurig.drivers.sources import open_replay
    from imurig.rig.applied_calibration import calibrated_block, describe_rig
    from imurig.rig.check.replay_reference import replay_reference
    from imurig.rig.model import default_rig, load_rig, pointers_rig
    from imurig.rig.stream import RigStream, SensorSetup, block_rate_hz

    params = stream_params(args, offline=False)
    rig = load_rig(args.rig) if args.rig else None
    if rig is not None and getattr(args, "no_calibration", False):
        from imurig.rig.applied_calibration import uncalibrated_rig

        rig = uncalibrated_rig(rig)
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
        name = ch.capture.port if sensor == default_sensor_id(ch.capture.port) else f"{sensor} = {ch.capture.port}"
        say(f"{args.log}: {name} ({ch.protocol}): {ch.summary}")
        for note in ch.capture.notes:
            say(note)
        rate = block_rate_hz(ch.block, params.estimator)
        reference = q0 = None
        if reference_path:
            # aligned on the samples the stream poses: corrected by the rig file's table, as the stream does
            block = calibrated_block(ch.block, rig.calibrations.get(sensor))
            q0, reference = replay_reference(reference_path, block, params, rate, kind=kind,
                                             markers=getattr(args, "markers", None),
                                             marker_unit=getattr(args, "marker_unit", None),
                                             lab_up=getattr(args, "lab_up", "z"),
                                             check_folder=getattr(args, "from_check", None), say=say)
        setups[sensor] = SensorSetup(q0=q0, rate_hz=rate, reference=reference)
    stream = RigStream(rig, replay.sources, params, setups, to_host=replay.to_host, replay=replay)
    say(f"{len(sensors)} port{'s' if len(sensors) > 1 else ''}, {replay.duration_s:.2f} s of log; estimator "
        f"{estimator_words(params.estimator, replay)}, bias {args.bias}; "
        f"{describe_rig(rig.calibrations, rig.sensors)}")
    # a replay knows its sensors' samples: which estimator each runs, so the heading stage settles now
    stream.heading.settle({s: resolve_estimator(params.estimator, replay.channels[s].block.accel_m_s2 is not None)
                           for s in rig.sensors if s in replay.channels})
    say_heading(stream, say)
    return stream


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
