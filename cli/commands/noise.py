"""``imurig noise REC [--window T0,T1|longest] [--max-tau S] [-o ALLAN.png] [--json]``: the noise of a static
recording: overlapping Allan deviation per sensor and axis, and the figures a datasheet gives.

The analysis is the library's (``rig.calibration.noise``); the session (``cli.sessions.noise``) reads the file,
prints the table and draws the log-log plot.
"""
from __future__ import annotations

from imurig.drivers.inputs import AUTO
from imurig.drivers.protocols import PROTOCOLS


def add_parser(sub) -> None:
    p = sub.add_parser(
        "noise", help="Allan deviation of a static recording: random walk, bias instability, rate random walk",
        description="Measure a still IMU's noise: the overlapping Allan deviation of each gyro and accelerometer "
                    "axis at octave-spaced τ, and the noise model fitted to it (angle/velocity random walk read "
                    "at τ = 1 s, bias instability = flat level / 0.664, rate random walk read at τ = 3 s), in "
                    "datasheet units (°/√h, °/h, °/h/√h; m/s/√h, µg) and SI. Refuses a recording that moves.")
    p.add_argument("imu", metavar="REC",
                   help="a static recording (.mcap), raw capture (with --protocol), samples CSV or BROAD HDF5")
    p.add_argument("--window", dest="window_s", metavar="T0,T1|longest",
                   help="the still stretch to measure, s on the recording's clock; longest: the longest still "
                        "stretch found (default: the whole recording, which must be still)")
    p.add_argument("--max-tau", dest="max_tau_s", type=float, metavar="S",
                   help="longest τ, s (default: an eighth of the stretch; the stretch must be 8 τ long)")
    p.add_argument("--sensor", dest="sensors", choices=("gyro", "accel"), action="append",
                   help="the sensor to measure (repeat; default: gyro and accel, those the file has)")
    p.add_argument("-o", "--output", metavar="ALLAN.png", help="the log-log plot with the slopes marked (PNG)")
    p.add_argument("--overwrite", action="store_true", help="replace ALLAN.png if it exists (default: refuse)")
    p.add_argument("--protocol", choices=[*sorted(PROTOCOLS), AUTO],
                   help="wire protocol of a raw capture or a recording that does not name one; auto: guess it")
    p.add_argument("--port", help="raw channel of a recording with several ports")
    p.add_argument("--json", action="store_true", help="print the curves and figures as JSON on stdout")
    p.set_defaults(run=run)


def run(args) -> int:
    """Check the options and the output before any reading, then the session measures, prints and plots."""
    from imurig.cli.commands._common import check_output, parse_floats
    from imurig.cli.sessions.noise import run_noise
    from imurig.errors import InputError

    window = args.window_s
    if window is not None and window.strip() != "longest":
        t0, t1 = parse_floats(window, 2, "--window")
        if not t1 > t0:
            raise InputError(f"--window {window}: give T0,T1 with T1 after T0 (s), or longest")
        window = (t0, t1)
    if args.max_tau_s is not None and not args.max_tau_s > 0:
        raise InputError(f"--max-tau takes a positive number of seconds, got {args.max_tau_s:g}")
    out = check_output(args.output, "-o", suffixes=(".png",), overwrite=args.overwrite, inputs=[args.imu],
                       example="allan.png")
    return run_noise(args, window, out)
