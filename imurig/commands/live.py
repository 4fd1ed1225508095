"""``imurig live --port P``: live IMUs in the ribbon view, recorded while shown."""
from __future__ import annotations

import signal
import sys
import time
from pathlib import Path

import numpy as np

from drivers.protocols import PROTOCOLS
from imurig.commands._common import parse_baud
from imurig.errors import InputError

FRAME_S = 1.0 / 60.0


def add_parser(sub) -> None:
    p = sub.add_parser("live", help="show live IMUs in the ribbon view (and record them)",
                       description="Read serial ports, decode them, integrate the gyro and show the ribbon swept by "
                                   "each body as the samples arrive, recording every byte to an .mcap file unless "
                                   "--no-record. With --screenshot it runs offscreen for --duration seconds and "
                                   "saves the last frame. Keys in the window: f follow/fixed camera, h help, q quit. "
                                   "A rig with several sensors takes one --port per sensor; each device's clock is "
                                   "mapped to the host's receive clock so that the rig is posed at matching times.")
    p.add_argument("--port", required=True, action="append", metavar="[SENSOR=]PORT",
                   help="serial device (/dev/ttyUSB0, a udev symlink); repeat for several sensors, as SENSOR=PORT "
                        "to say which rig sensor it is (default sensor id: the device's file name)")
    p.add_argument("--baud", default="auto", help="line rate, or 'auto' to try the common rates (default auto)")
    p.add_argument("--protocol", default="auto", choices=["auto", *sorted(PROTOCOLS)],
                   help="wire protocol (default auto: detected from the bytes)")
    p.add_argument("--rig", metavar="RIG.toml",
                   help="rig file: every point of interest sweeps a ribbon, every body shows its frame (default: a "
                        "unit pointer along the sensor's x axis); a rig with several sensors needs a --port each")
    rec = p.add_mutually_exclusive_group()
    rec.add_argument("-o", "--output", metavar="REC.mcap",
                     help="recording to write (default imurig-live-YYYYmmdd-HHMMSS.mcap here)")
    rec.add_argument("--no-record", action="store_true", help="show only, record nothing")
    p.add_argument("--duration", type=float, metavar="S", help="stop after S seconds (default: until closed)")
    p.add_argument("--screenshot", metavar="PNG", help="run offscreen for --duration s, save the last frame")
    p.add_argument("--size", default="1024x768", metavar="WxH", help="window/image size (default 1024x768)")
    p.add_argument("--colour", choices=("time", "speed"), default="time", help="colour by time or angular speed")
    p.add_argument("--tube", action="store_true", help="sweep a tube instead of a ribbon")
    p.add_argument("--follow", action="store_true", help="camera follows the body (key f toggles)")
    p.add_argument("--bias", default="none", metavar="X,Y,Z",
                   help="gyro bias subtracted before integrating, rad/s (default none)")
    p.add_argument("--lean", action="store_true",
                   help="no shaded sphere or gradient, unlit trail: cheaper frames in software rendering")
    p.set_defaults(run=run)




def default_output(now: float | None = None) -> Path:
    """``imurig-live-YYYYmmdd-HHMMSS.mcap`` in the working folder (local time)."""
    return Path(time.strftime("imurig-live-%Y%m%d-%H%M%S.mcap", time.localtime(now)))


def run(args) -> int:
    from drivers.recording import RecordingWriter
    from drivers.serial_source import SerialSource
    from imurig.commands._common import match_rig_sensors, parse_sensor_ports, port_settings, recording_metadata
    from imurig.commands.replay import parse_size

    if args.duration is not None and args.duration <= 0:
        raise InputError(f"--duration takes a positive number of seconds, got {args.duration}")
    if args.screenshot and args.duration is None:
        raise InputError("--screenshot needs --duration S (how long to run before the picture)")
    if args.screenshot and not Path(args.screenshot).parent.exists():
        raise InputError(f"{args.screenshot}: folder {Path(args.screenshot).parent} does not exist")
    size = parse_size(args.size)
    out = None if args.no_record else Path(args.output) if args.output else default_output()
    if out is not None and not out.parent.exists():
        raise InputError(f"{out}: folder {out.parent} does not exist")
    ports = parse_sensor_ports(args.port)            # sensor id -> port
    rig = None
    if args.rig:
        from rig.model import load_rig

        rig = load_rig(args.rig)
        if len(rig.sensors) > 1:
            ports = match_rig_sensors(ports, rig, args.rig)
        elif len(ports) > 1:
            raise InputError(f"{args.rig}: the rig has one sensor ({rig.sensors[0]}) and {len(ports)} ports are "
                             f"given; give one --port, or a rig with a sensor per port")
    baud, protocol = parse_baud(args.baud), args.protocol
    if baud is not None and protocol == "auto":
        raise InputError("--protocol auto needs --baud auto (detection tries both); give --protocol with --baud")
    found, _ = port_settings(list(ports.values()), baud, protocol, "live")
    settings = dict(zip(ports, found))               # sensor id -> (port, baud, protocol)
    bias = None
    if args.bias != "none":
        from imurig.commands._common import parse_floats

        bias = parse_floats(args.bias, 3, "--bias")

    writer = None
    if out is not None:
        metadata = recording_metadata(list(settings.values()), sensors=",".join(settings))
        writer = RecordingWriter(out, metadata=metadata)
    from viz.run import FramePacer, run_window
    from viz.scene import new_plotter
    from viz.sources import MultiSource
    from viz.view import RibbonView, ViewOptions

    offscreen = bool(args.screenshot)
    title = "imurig live " + " ".join(p for p, _, _ in settings.values())
    options = ViewOptions(colour=args.colour, tube=args.tube, follow=args.follow, lean=args.lean,
                          title=title, rig=rig, bias_rad_s=None if bias is None else np.array(bias))
    pacer = FramePacer()
    sources = {sensor: SerialSource(port, port_baud, port_protocol, sensor_id=sensor, recorder=writer,
                                    tap=pacer.notify)
               for sensor, (port, port_baud, port_protocol) in settings.items()}
    source = next(iter(sources.values())) if len(sources) == 1 else MultiSource(sources)
    previous_term = signal.signal(signal.SIGTERM, _raise_interrupt)
    stopped_by = "closed"
    plotter = None
    started = []
    try:
        plotter = new_plotter(offscreen, size, options.title)
        view = RibbonView(plotter, source, options)
        for sensor in sources:
            view.add_sensor(sensor)
        for src in sources.values():
            src.start()
            started.append(src)
        try:
            if offscreen:
                _run_offscreen(view, args.duration)
                view.aim_camera()
                view.save_screenshot(args.screenshot)
                stopped_by = "duration"
            else:
                run_window(view, seconds=args.duration, pacer=pacer)
        except KeyboardInterrupt:
            stopped_by = "Ctrl-C"
    finally:
        for src in started:
            src.stop()
        if writer is not None:
            writer.close()
        if plotter is not None:
            plotter.close()
        signal.signal(signal.SIGTERM, previous_term)
    for src in started:
        print(f"imurig live: {src.status.summary()}", file=sys.stderr)
    if args.screenshot:
        print(f"imurig live: wrote {args.screenshot}", file=sys.stderr)
    if out is not None:
        print(f"imurig live: {out}: recording closed ({stopped_by})", file=sys.stderr)
    return 0


def _run_offscreen(view, duration_s: float) -> None:
    """Drain and update at 60 frames/s for ``duration_s`` (no rendering until the picture)."""
    t_end = time.monotonic() + duration_s
    next_frame = time.monotonic()
    while time.monotonic() < t_end:
        view.step()
        next_frame += FRAME_S
        pause = next_frame - time.monotonic()
        if pause > 0:
            time.sleep(pause)
    view.step()


def _raise_interrupt(signum, frame) -> None:
    raise KeyboardInterrupt
