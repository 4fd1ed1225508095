"""``imurig integrate INPUT [--protocol P] [--port PORT] [-o ORIENT.csv] [--method M] [--bias B] [--q0 Q]
[--estimator E] [--rig RIG.toml] [--calibration [SENSOR=]RIG.toml | --no-calibration]``: samples to orientations
(and traced points), one row per input sample. INPUT is any IMU file ``drivers.inputs.open_samples`` reads: a
recording, a raw byte capture, a samples CSV, a BROAD trial. The sensor calibration (the ``--rig`` file's
``[sensor.ID]`` table, or ``--calibration``'s; ``rig.calibrations``) corrects the samples before the bias and the
estimator; the summary line says which ran."""
from __future__ import annotations

import sys

from imurig.cli.commands._common import (
    add_calibration_options,
    add_overwrite_option,
    check_output,
    chosen_calibration,
    open_output,
)
from imurig.drivers.inputs import AUTO, open_samples
from imurig.drivers.protocols import PROTOCOLS
from imurig.drivers.samples_csv import check_csv_seconds
from imurig.errors import InputError
from imurig.rig.applied_calibration import calibrated_block, describe
from imurig.rig.check.orientation_csv import write_orientation_csv
from imurig.rig.estimate.bias import BiasSpec
from imurig.rig.estimate.estimators import ALL_ESTIMATORS
from imurig.rig.estimate.integrate import METHODS, RATE_METHODS
from imurig.rig.model import default_rig, load_rig
from imurig.rig.orientations import orient_samples, remove_bias, start_orientation


def add_parser(sub) -> None:
    p = sub.add_parser(
        "integrate", help="integrate gyro samples to orientations (t,qw,qx,qy,qz)",
        description="Estimate q_ref_body for every input sample: gyro integration (default) or a fusion filter. "
                    "One output row per input sample (NaN where a sample was dropped); with the gyro, the first "
                    "row is --q0 at the first sample's time. Bias, gaps and dropped samples are reported on stderr.")
    p.add_argument("samples", metavar="INPUT",
                   help="recording (.mcap), raw byte capture (with --protocol), samples CSV (t,gx,gy,gz[,ax,ay,az,"
                        "mx,my,mz] in s, rad/s, m/s²) or a BROAD trial .hdf5")
    p.add_argument("--protocol", choices=[*sorted(PROTOCOLS), AUTO],
                   help="wire protocol of a raw capture (default for a recording: the one it names); auto: guess "
                        "it from the first bytes")
    p.add_argument("--port", help="raw channel of a recording with several ports")
    p.add_argument("-o", "--output", help="orientation CSV to write (default: stdout)")
    add_overwrite_option(p, "ORIENT.csv")
    p.add_argument("--method", choices=METHODS, default=None,
                   help="gyro integration method (default: centred4, the most accurate one for rate samples)")
    p.add_argument("--bias", default="none",
                   help="gyro bias: auto (the first rest ≥ 1 s, applied from the start), online (found from rest as "
                        "live and replay do), none, X,Y,Z in rad/s, or rest:T0,T1 (a rest window, s)")
    p.add_argument("--q0", default="1,0,0,0",
                   help="initial orientation W,X,Y,Z (default identity); for a BROAD trial 'ref' starts at the "
                        "first valid reference orientation (rows before it are NaN)")
    p.add_argument("--estimator", choices=ALL_ESTIMATORS, default="gyro",
                   help="gyro (integration), vqf or fusion (need accel; give q_ENU_sensor, q0 unused)")
    p.add_argument("--rig", metavar="RIG.toml",
                   help="rig file with one sensor: write body orientations and NAME_x,NAME_y,NAME_z of its points "
                        "(its [sensor.ID] table, if any, calibrates the samples)")
    add_calibration_options(p)
    p.set_defaults(run=run)


def _read_input(args):
    """(block, BROAD trial or None): the samples of any IMU file, and a BROAD trial's reference (for ``--q0 ref``
    and the RMSE)."""
    from imurig.drivers.broad import is_broad, read_broad

    block = open_samples(args.samples, args.protocol, args.port)
    check_csv_seconds(args.samples, block.t_s)
    for note in block.notes:
        print(f"imurig integrate: {note}", file=sys.stderr)
    return block, read_broad(args.samples) if is_broad(args.samples) else None


def run(args) -> int:
    check_output(args.output, "-o", example="orientation.csv", overwrite=args.overwrite,
                 inputs=[args.samples, args.rig, (args.calibration or "").rpartition("=")[2] or None])
    block, trial = _read_input(args)
    if len(block) == 0:
        raise InputError(f"{args.samples}: no samples")
    q0, start = start_orientation(args.q0, trial)
    rig = load_rig(args.rig) if args.rig else default_rig("imu")
    if len(rig.sensors) != 1:
        raise InputError(f"{args.rig}: rig has {len(rig.sensors)} sensors ({', '.join(rig.sensors)}); "
                         f"{args.samples} holds one sensor")
    # The sensor calibration first (the estimators take corrected samples), then the bias from the whole input
    # (a rest before the first reference row counts), then the pipeline runs from the start row on the corrected
    # rates; a corrupt rate is dropped, the step over it a gap (remove_bias).
    calibration, source = chosen_calibration(args, rig, "integrate")
    if args.method is not None and args.method not in RATE_METHODS and args.estimator == "gyro":
        if calibration is not None and "gyro" in calibration.parts:
            raise InputError(f"--method {args.method}: the gyro calibration ({source}) corrects the rates, not the "
                             f"device's increments; use one of {', '.join(RATE_METHODS)} (or --no-calibration)")
    if args.method is not None and args.method not in RATE_METHODS and args.estimator == "gyro":
        if (args.method == "deltaq" and block.delta_q_wxyz is None
                or args.method == "deltatheta" and block.delta_theta_rad is None):
            raise InputError(f"--method {args.method} needs device increments, which {args.samples} does not "
                             f"have; use one of {', '.join(RATE_METHODS)}")
    block = calibrated_block(block, calibration)
    removed = remove_bias(block, BiasSpec.parse(args.bias, offline=True))
    result = orient_samples(removed, rig, estimator=args.estimator, method=args.method, q0=q0, start=start,
                            points=bool(args.rig))
    report = result.report
    if report.dropped_invalid:
        print(f"imurig integrate: warning: {args.samples}: {report.invalid_summary()}", file=sys.stderr)
    with open_output(args.output) as out:
        write_orientation_csv(out, block.t_s, result.q_ref_body, result.points_m)
    name = args.samples
    what = f"{args.estimator}" + (f" ({report.summary()})" if args.estimator == "gyro" else
                                  f"; {len(report.gap_indices)} gaps, "
                                  f"{report.dropped_out_of_order + report.dropped_invalid} samples dropped")
    print(f"imurig integrate: {name}: {result.count} orientations by {what}; "
          f"{removed.summary}; {describe(calibration)}" + (f" ({source})" if calibration is not None else ""),
          file=sys.stderr)
    if trial is not None and (args.estimator != "gyro" or args.q0.strip() == "ref"):
        from imurig.rig.check.metrics import broad_rmse_deg

        rmse = broad_rmse_deg(result.q_ref_body, trial.opt_quat, trial.movement)
        print(f"imurig integrate: BROAD RMSE vs opt_quat: total {rmse['total']:.2f}°, heading "
              f"{rmse['heading']:.2f}°, inclination {rmse['inclination']:.2f}°", file=sys.stderr)
    return 0
