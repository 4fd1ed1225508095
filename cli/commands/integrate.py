"""``imurig integrate INPUT [--protocol P] [--port PORT] [-o ORIENT.csv] [--method M] [--bias B] [--q0 Q]
[--estimator E] [--rig RIG.toml]``: samples to orientations (and traced points), one row per input sample. INPUT is
any IMU file ``drivers.inputs.open_samples`` reads: a recording, a raw byte capture, a samples CSV, a BROAD trial."""
from __future__ import annotations

import sys
from dataclasses import replace

import numpy as np

from imurig.cli.commands._common import add_overwrite_option, check_output, open_output
from imurig.drivers.inputs import AUTO, open_samples
from imurig.drivers.protocols import PROTOCOLS
from imurig.drivers.sample import FLAG_GAP_BEFORE
from imurig.drivers.samples_csv import check_csv_seconds
from imurig.errors import InputError
from imurig.rig.check.orientation_csv import write_orientation_csv
from imurig.rig.estimate.bias import BiasSpec
from imurig.rig.estimate.estimators import ALL_ESTIMATORS
from imurig.rig.estimate.integrate import MAX_RATE_RAD_S, METHODS, RATE_METHODS, integrate
from imurig.rig.model import default_rig, load_rig
from imurig.rig.stream import SensorSetup, StreamParams, pose_batch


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
                   help="rig file with one sensor: write body orientations and NAME_x,NAME_y,NAME_z of its points")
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


def _q0(text: str, trial) -> tuple[np.ndarray, int]:
    if text.strip() == "ref":
        if trial is None:
            raise InputError("--q0 ref needs a BROAD trial (.hdf5) as input; give --q0 W,X,Y,Z")
        valid = np.flatnonzero(np.isfinite(trial.opt_quat).all(axis=1))
        if not len(valid):
            raise InputError(f"{trial.name}: no valid reference orientation for --q0 ref")
        return trial.opt_quat[valid[0]], int(valid[0])
    try:
        q0 = np.array([float(v) for v in text.split(",")])
    except ValueError:
        q0 = np.zeros(0)
    if len(q0) != 4 or not np.isfinite(q0).all():
        raise InputError(f"--q0 takes a unit quaternion W,X,Y,Z (e.g. 1,0,0,0, the identity) or ref, got {text!r}")
    if not np.isclose(np.linalg.norm(q0), 1.0, atol=1e-6):
        raise InputError(f"--q0 must be a unit quaternion W,X,Y,Z (e.g. 1,0,0,0), got norm "
                         f"{np.linalg.norm(q0):.6g}")
    return q0, 0


def run(args) -> int:
    check_output(args.output, "-o", example="orientation.csv", overwrite=args.overwrite,
                 inputs=[args.samples, args.rig])
    block, trial = _read_input(args)
    if len(block) == 0:
        raise InputError(f"{args.samples}: no samples")
    q0, start = _q0(args.q0, trial)
    if args.method is not None and args.method not in RATE_METHODS and args.estimator == "gyro":
        if (args.method == "deltaq" and block.delta_q_wxyz is None
                or args.method == "deltatheta" and block.delta_theta_rad is None):
            raise InputError(f"--method {args.method} needs device increments, which {args.samples} does not "
                             f"have; use one of {', '.join(RATE_METHODS)}")
    # The bias comes from the whole input (a rest before the first reference row counts), then the pipeline runs
    # from the start row on the corrected rates.
    # A rate that is not finite or beyond any sensor's range is a corrupt sample: it is dropped (by every estimator)
    # and the step over it is a gap, flagged here so the pipeline never integrates across it; nor does it enter the
    # bias (it would poison a rest's mean).
    invalid = ~(np.abs(block.gyro_rad_s) <= MAX_RATE_RAD_S).all(axis=1)
    if invalid.any():
        flags = block.flags if len(block.flags) == len(block) else np.zeros(len(block), dtype=np.int64)
        block = replace(block, flags=np.where(invalid, flags | FLAG_GAP_BEFORE, flags))
    spec = BiasSpec.parse(args.bias, offline=True)
    bias, bias_summary = spec.resolve(block.t_s, np.where(invalid[:, None], np.nan, block.gyro_rad_s))
    corrected = replace(block, gyro_rad_s=block.gyro_rad_s - bias)
    params = StreamParams(estimator=args.estimator, method=args.method, bias=BiasSpec("none"))
    sub = corrected if start == 0 else corrected.rows(slice(start, None))
    rig = load_rig(args.rig) if args.rig else default_rig("imu")
    if len(rig.sensors) != 1:
        raise InputError(f"{args.rig}: rig has {len(rig.sensors)} sensors ({', '.join(rig.sensors)}); "
                         f"{args.samples} holds one sensor")
    sensor = rig.sensors[0]
    frame = pose_batch(rig, {sensor: sub}, params, {sensor: SensorSetup(q0=q0)})
    rows = start + frame.lead_rows
    driven = next(b.name for b in rig.bodies if b.sensor == sensor)
    q = np.full((len(block), 4), np.nan)
    q[rows] = frame.q_ref_body[driven]
    points = None
    if args.rig:
        points = {}
        for name, path in frame.points_m.items():
            points[name] = np.full((len(block), 3), np.nan)
            points[name][rows] = path
    theta = sub.delta_theta_rad if args.method == "deltatheta" and args.estimator == "gyro" else None
    _, report = integrate(sub.t_s, sub.gyro_rad_s, method=args.method if args.method in RATE_METHODS or
                          theta is not None else None, q0=q0,
                          delta_theta_rad=theta)   # the report of gaps and drops for stderr
    if report.dropped_invalid:
        print(f"imurig integrate: warning: {args.samples}: {report.invalid_summary()}", file=sys.stderr)
    report.bias_rad_s = tuple(float(b) for b in np.mean(np.reshape(bias, (-1, 3)), axis=0))
    with open_output(args.output) as out:
        write_orientation_csv(out, block.t_s, q, points)
    name = args.samples
    what = f"{args.estimator}" + (f" ({report.summary()})" if args.estimator == "gyro" else
                                  f"; {len(report.gap_indices)} gaps, "
                                  f"{report.dropped_out_of_order + report.dropped_invalid} samples dropped")
    print(f"imurig integrate: {name}: {int(np.isfinite(q[:, 0]).sum())} orientations by {what}; "
          f"{bias_summary}", file=sys.stderr)
    if trial is not None and (args.estimator != "gyro" or args.q0.strip() == "ref"):
        from imurig.rig.check.metrics import broad_rmse_deg

        rmse = broad_rmse_deg(q, trial.opt_quat, trial.movement)
        print(f"imurig integrate: BROAD RMSE vs opt_quat: total {rmse['total']:.2f}°, heading "
              f"{rmse['heading']:.2f}°, inclination {rmse['inclination']:.2f}°", file=sys.stderr)
    return 0
