"""``imurig export REC --rig RIG.toml -o OUT.csv|OUT.sto``: a whole rig recording as a table, one row per pose.

The poses are the rig stream's (``rig.stream.pose_batch``), tared to the rig file's calibration pose
(``rig.export``): per body its orientation, per traced point its position, per joint its angles (CSV); or each IMU's
orientation as OpenSim's quaternion table (``.sto``, OpenSense). ``--screenshot`` draws the exported poses.
"""
from __future__ import annotations

import sys

from imurig.drivers.inputs import AUTO
from imurig.drivers.protocols import PROTOCOLS
from imurig.errors import InputError
from imurig.rig.estimate.estimators import ALL_ESTIMATORS, AUTO_ESTIMATOR


def add_parser(sub) -> None:
    p = sub.add_parser(
        "export", help="a rig recording as a table: body orientations, traced points, joint angles (CSV or .sto)",
        description="Export a whole rig recording, one row per pose frame: every body's orientation, every traced "
                    "point, every joint angle (CSV), or every IMU's orientation as OpenSim's quaternion table "
                    "(.sto, for OpenSense). Each sensor's earth frame is tared so that its body is in the rig "
                    "file's calibration pose (pose = [w, x, y, z]) at the first common rest.")
    p.add_argument("log", metavar="REC", help="a recording with a port per sensor (or one sensor's file)")
    p.add_argument("--rig", required=True, metavar="RIG.toml",
                   help="the rig (its [sensor.ID] tables calibrate the samples)")
    p.add_argument("--no-calibration", action="store_true",
                   help="apply no sensor calibration, whatever the rig file's [sensor.ID] tables say")
    p.add_argument("-o", "--output", required=True, metavar="OUT.csv|OUT.sto", help="the table to write")
    p.add_argument("--overwrite", action="store_true", help="replace OUT and PNG if they exist (default: refuse)")
    p.add_argument("--estimator", choices=(AUTO_ESTIMATOR, *ALL_ESTIMATORS), default=AUTO_ESTIMATOR,
                   help="orientation estimator per sensor (default auto: vqf where a sensor has an accelerometer, "
                        "with the joint heading smoothed over the recording in a rig with known joints; else gyro)")
    p.add_argument("--bias", default="auto", metavar="SPEC",
                   help="gyro bias: auto (each sensor's first rest, else the common rest), none, X,Y,Z rad/s")
    p.add_argument("--tare", default="auto", metavar="auto|none|T",
                   help="put every body in its calibration pose at the first common rest (auto), at T s from the "
                        "start, or not at all (none)")
    p.add_argument("--port", action="append", metavar="SENSOR=PORT",
                   help="the port of a sensor not named like it in the recording (repeat)")
    p.add_argument("--protocol", choices=[*sorted(PROTOCOLS), AUTO],
                   help="wire protocol of a raw capture or a recording that does not name one")
    p.add_argument("--screenshot", metavar="PNG", help="also draw the exported poses (offscreen) to this PNG")
    p.add_argument("--at", type=float, default=None, metavar="T",
                   help="time (s from the start) of the --screenshot (default: the end)")
    p.add_argument("--trail", type=float, default=4.0, metavar="S",
                   help="seconds of ribbon drawn behind each point in the --screenshot (default 4)")
    p.set_defaults(run=run)


def _tare(text: str):
    if text == "none":
        return None
    if text == "auto":
        return "auto"
    try:
        return float(text)
    except ValueError:
        raise InputError(f"--tare takes auto, none or a time in s, got {text!r}") from None


def run(args) -> int:
    from imurig.cli.commands._common import check_output
    from imurig.rig.export import EXPORT_SUFFIXES

    inputs = [args.log, args.rig]
    out = check_output(args.output, "-o", suffixes=EXPORT_SUFFIXES, example="rig.sto", overwrite=args.overwrite,
                       inputs=inputs)
    shot = check_output(args.screenshot, "--screenshot", suffixes=(".png",), example="rig.png",
                        overwrite=args.overwrite, inputs=inputs)
    if args.trail <= 0:
        raise InputError(f"--trail must be > 0 s, got {args.trail}")
    tare_at = _tare(args.tare)
    from imurig.drivers.ports import sensor_ports
    from imurig.rig.estimate.estimators import estimator_class
    from imurig.rig.export import export_rig, write_export
    from imurig.rig.model import load_rig

    estimator_class(args.estimator)          # a missing package is named before any work
    rig = load_rig(args.rig)
    if args.no_calibration:
        from imurig.rig.applied_calibration import uncalibrated_rig

        rig = uncalibrated_rig(rig)
    ports = _sensor_ports(args.log, rig, sensor_ports(args.port or []), args.rig)
    data = export_rig(rig, args.log, ports=ports, protocol=args.protocol, estimator=args.estimator, bias=args.bias,
                      tare_at=tare_at)
    for note in data.notes:
        print(f"imurig export: {note}", file=sys.stderr)
    write_export(out, rig, data)
    tare = f"tared at {data.tare_s:.2f} s" if data.tare_s is not None else "no tare"
    angles = sum(len(a) for a in data.angles_deg.values())
    print(f"imurig export: {len(data.t_s)} poses at {data.rate_hz:.1f} Hz, {len(rig.bodies)} bodies, "
          f"{len(data.points_m)} points, {angles} joint angles, {args.estimator}, {tare}; wrote {out}",
          file=sys.stderr)
    if shot is not None:
        draw_export(rig, data, shot, args.at, args.trail, export_title(args.log))
        print(f"imurig export: wrote {shot}", file=sys.stderr)
    return 0


def export_title(log: str) -> str:
    """The picture's title: the command and the recording's file name (a path is too long for a small window)."""
    from pathlib import Path

    return f"imurig export {Path(log).name}"


def _sensor_ports(log: str, rig, given: dict[str, str], rig_path: str) -> dict[str, str] | None:
    """{rig sensor: port} of a recording as ``imurig replay`` matches them (the ``--port`` given, else the ports
    a live recording names for its sensors, else the ports named like them); a raw capture keeps what is given."""
    from pathlib import Path

    from imurig.drivers.recording import is_mcap, read_recording
    from imurig.rig.channels.recording_rig import rig_channels

    if not (Path(log).is_file() and is_mcap(log)):
        return given or None
    rec = read_recording(log, keep_decoded=False)
    if not rec.raw:
        return given or None                         # the export says what the file lacks
    return rig_channels(rec, rig, given, rig_path)


def draw_export(rig, data, path, at_s: float | None, trail_s: float, title: str) -> None:
    """The exported poses from ``at_s − trail_s`` to ``at_s`` in the ribbon view, offscreen, to a PNG."""
    from imurig.rig.export import export_frame
    from imurig.viz.scene import new_plotter
    from imurig.viz.view import RibbonView, ViewOptions

    end = data.t_s[-1] if at_s is None else float(at_s)
    if not data.t_s[0] <= end <= data.t_s[-1]:
        raise InputError(f"--at {end:g} s is outside the export (0–{data.t_s[-1]:.2f} s)")
    frame = export_frame(rig, data, end, trail_s)
    options = ViewOptions(title=title, time_origin_s=0.0)      # t: the export's time, as --at gives it
    options.frozen_budget = 1_000_000
    plotter = new_plotter(True, (1024, 768), title)
    view = RibbonView(plotter, rig, options)
    view.draw(frame)
    view.save_screenshot(path)
    plotter.close()
