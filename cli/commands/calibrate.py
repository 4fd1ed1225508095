"""``imurig calibrate --rig RIG.toml IMU... -o RIG_OUT.toml``: sensor-to-segment mounts without markers.

The calibration is the library's (``rig.calibrate``): a static pose the rig file states and the hinges' joint axes
from the gyros (and accelerometers). This command reads the IMUs (one recording with a port per sensor, or
``SENSOR=PATH`` each), checks the output before any work, prints what it did per body and writes the rig file with
the new mounts (``q_body_sensor``), which ``live``, ``replay`` and ``check`` take.
"""
from __future__ import annotations

import json
import sys

from imurig.drivers.inputs import AUTO
from imurig.drivers.protocols import PROTOCOLS
from imurig.errors import InputError


def add_parser(sub) -> None:
    p = sub.add_parser(
        "calibrate", help="sensor-to-segment mounts from a static pose and hinge joints (no markers)",
        description="Calibrate the mounts (q_body_sensor) of a rig's IMUs without markers: from a static pose whose "
                    "segment orientations the rig file states (pose = [w, x, y, z] per body; default identity) "
                    "and from every hinge joint (hinge = true), whose axis the two gyros find (Seel et al. 2014; "
                    "with Olsson et al.'s 2020 accelerometer term). Writes a rig file with the new mounts.")
    p.add_argument("imu", nargs="*", metavar="IMU",
                   help="one recording with a port per sensor, or SENSOR=PATH for each sensor")
    p.add_argument("--rig", metavar="RIG.toml", help="the rig (bodies, poses, hinges); required for the mounts")
    p.add_argument("-o", "--output", required=True, metavar="RIG_OUT.toml", help="the calibrated rig file")
    p.add_argument("--overwrite", action="store_true", help="replace RIG_OUT.toml if it exists (default: refuse)")
    p.add_argument("--static", dest="static_s", metavar="T0,T1",
                   help="the static pose's window, s on the IMU time line (default: the first 1 s where every "
                        "sensor rests)")
    p.add_argument("--no-static", action="store_true", help="do not use a static pose (hinges only)")
    p.add_argument("--no-hinges", action="store_true", help="do not fit hinge axes (static pose only)")
    p.add_argument("--port", action="append", metavar="SENSOR=PORT",
                   help="the port of a sensor not named like it in the recording (repeat)")
    p.add_argument("--protocol", choices=[*sorted(PROTOCOLS), AUTO],
                   help="wire protocol of raw captures or a recording that does not name one")
    p.add_argument("--json", action="store_true", help="print what was done as JSON on stdout")
    what = p.add_argument_group("sensor calibration (instead of the mounts; written as [sensor.ID] tables)")
    what.add_argument("--mag", action="store_true",
                      help="magnetometer hard and soft iron, m = S (m_raw - h), from the recording(s) or live from "
                           "--port")
    what.add_argument("--accel", action="store_true",
                      help="accelerometer bias, scale and misalignment, a = M (a_raw - b), from static poses")
    what.add_argument("--gyro", action="store_true", help="gyroscope bias (and scale), w = G (w_raw - b)")
    # -- magnetometer options (cli/sessions/mag_calibration.py) --
    mag = p.add_argument_group("magnetometer (--mag)")
    mag.add_argument("--duration", dest="duration_s", type=float, metavar="S",
                     help="live (--port): stop reading after S s and write (default: until q, the window closes or "
                          "Ctrl-C)")
    mag.add_argument("--baud", help="live (--port): the line rate (default: detected)")
    mag.add_argument("--soft-iron", choices=("symmetric", "full"), default="symmetric",
                     help="S symmetric (default: rotates nothing) or full (its rotation from the field's constant "
                          "dip to the accelerometer's gravity)")
    mag.add_argument("--field-norm", type=float, metavar="B",
                     help="the local field's norm in the samples' unit to scale S to (default: det S = 1)")
    mag.add_argument("--fusion", metavar="FILE.json|FILE.h",
                     help="also write x-io Fusion's softIronMatrix and hardIronOffset (JSON, or C for .h/.c)")
    mag.add_argument("--screenshot", metavar="PNG",
                     help="save a picture of the coverage view (live: rendered offscreen, needs --duration)")

    # -- accelerometer and gyroscope options (cli/sessions/imu_calibration.py) --
    p.add_argument("--gravity", dest="gravity_m_s2", type=float, metavar="M_S2",
                   help="--accel: the local gravity the poses are fitted to, m/s² (default standard 9.80665)")
    p.add_argument("--accel-method", choices=("auto", "symmetric", "diagonal", "six-position"),
                   help="--accel: gravity-norm fit of any poses (auto: symmetric M with >= 9 poses, diagonal with "
                        "6-8 covering each axis up and down) or six-position (each axis up and down, square to a "
                        "jig; full M)")
    p.add_argument("--gyro-scale", choices=("none", "poses", "reference"), default="none",
                   help="--gyro: also fit scale and misalignment G, from the moves between the accelerometer poses "
                        "(poses) or from a BROAD trial's optical orientation (reference); default bias only")

    p.set_defaults(run=run)


def run(args) -> int:
    from imurig.cli.commands._common import check_output

    if args.mag:
        from imurig.cli.commands._common import parse_baud, require_display
        from imurig.cli.sessions.mag_calibration import (FUSION_SUFFIXES, SCREENSHOT_SUFFIXES, check_mag_arguments,
                                                         run_mag_calibration)

        inputs = check_mag_arguments(args)

        def output(path, option, suffixes, example):
            return check_output(path, option, suffixes=suffixes, example=example, overwrite=args.overwrite,
                                inputs=inputs) if path else None

        out = output(args.output, "-o", (".toml",), "rig.toml")
        fusion = output(args.fusion, "--fusion", FUSION_SUFFIXES, "mag_fusion.json")
        shot = output(args.screenshot, "--screenshot", SCREENSHOT_SUFFIXES, "coverage.png")
        if args.port and shot is None:
            require_display("calibrate", "--screenshot PNG with --duration S")
        return run_mag_calibration(args, out=out, fusion=fusion, shot=shot,
                                   baud=parse_baud(args.baud) if args.baud else None)
    if args.accel or args.gyro:
        from imurig.cli.sessions.imu_calibration import run_imu_calibration

        # the output is refused before any work (sessions import no command helper)
        return run_imu_calibration(args, check_output(args.output, "-o", suffixes=(".toml",), example="rig.toml",
                                                      overwrite=args.overwrite,
                                                      inputs=[*args.imu, *([args.rig] if args.rig else [])]))
    if not args.imu:
        raise InputError("give the IMU recording(s) to calibrate the mounts from (one recording with a port per "
                         "sensor, or SENSOR=PATH each)")
    if not args.rig:
        raise InputError("--rig RIG.toml is required to calibrate the mounts (its bodies, poses and hinges)",
                         param="rig")

    out = check_output(args.output, "-o", suffixes=(".toml",), example="rig.toml", overwrite=args.overwrite,
                       inputs=[*args.imu, args.rig])
    if args.no_static and args.no_hinges:
        raise InputError("--no-static and --no-hinges leave nothing to calibrate from")
    from imurig.cli.commands._common import parse_floats
    from imurig.drivers.ports import sensor_ports
    from imurig.rig.mount_calibration import calibrate
    from imurig.rig.imu_inputs import load_rig_imus
    from imurig.rig.model import dump_rig, load_rig

    static = tuple(parse_floats(args.static_s, 2, "--static")) if args.static_s else None
    rig = load_rig(args.rig)
    ports = sensor_ports(args.port) if args.port else None
    blocks, notes, label = load_rig_imus(rig, args.imu, args.protocol, ports)
    for note in notes:
        print(f"imurig calibrate: {note}", file=sys.stderr)
    cal = calibrate(rig, blocks, static=not args.no_static, static_s=static, hinges=not args.no_hinges)
    for w in cal.warnings:
        print(f"imurig calibrate: warning: {w}", file=sys.stderr)
    if cal.static_window_s is not None:
        print(f"imurig calibrate: static pose {cal.static_window_s[0]:.2f}–{cal.static_window_s[1]:.2f} s",
              file=sys.stderr)
    for child, h in cal.hinges.items():
        print(f"imurig calibrate: hinge {rig.body(child).parent}–{child}: axis "
              f"[{', '.join(f'{x:+.3f}' for x in h.j_parent)}] in {rig.body(rig.body(child).parent).sensor}, "
              f"[{', '.join(f'{x:+.3f}' for x in h.j_child)}] in {rig.body(child).sensor} "
              f"(residual {h.residual_rad_s:.3f} rad/s over {h.n_samples} samples"
              f"{', gyro + accelerometer' if h.with_accel else ', gyro'})", file=sys.stderr)
    for name, c in cal.bodies.items():
        print(f"imurig calibrate: {name:<18} {c.method:<13} changed {c.change_deg:6.2f}°", file=sys.stderr)
    header = (f"Calibrated by imurig calibrate from {label}\n(rig {args.rig}; "
              + ", ".join(f"{n}: {c.method} {c.change_deg:.2f}°" for n, c in cal.bodies.items()) + ")")
    out.write_text(dump_rig(cal.rig, header))
    print(f"imurig calibrate: wrote {out}", file=sys.stderr)
    if args.json:
        from imurig.cli.report import jsonable

        print(json.dumps(jsonable(cal.as_dict()), indent=2))
    return 0
