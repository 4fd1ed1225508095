"""``imurig integrate SAMPLES.csv|TRIAL.hdf5 [-o ORIENT.csv] [--method M] [--bias B] [--q0 Q] [--estimator E]
[--rig RIG.toml]``: samples to orientations (and traced points), one row per input sample."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from drivers.sample import SampleBlock
from drivers.samples_csv import read_samples_csv
from imurig.commands._common import open_output, parse_floats
from imurig.errors import InputError
from rig import quat
from rig.bias import resolve_bias
from rig.estimators import ALL_ESTIMATORS, estimate
from rig.integrate import METHODS, RATE_METHODS, integrate
from rig.orientation_csv import write_orientation_csv


def add_parser(sub) -> None:
    p = sub.add_parser(
        "integrate", help="integrate gyro samples to orientations (t,qw,qx,qy,qz)",
        description="Estimate q_ref_body for every input sample: gyro integration (default) or a fusion filter. "
                    "One output row per input sample (NaN where a sample was dropped); with the gyro, the first "
                    "row is --q0 at the first sample's time. Bias, gaps and dropped samples are reported on stderr.")
    p.add_argument("samples", metavar="SAMPLES.csv",
                   help="samples CSV (t,gx,gy,gz[,ax,ay,az,mx,my,mz] in s, rad/s, m/s²) or a BROAD trial .hdf5")
    p.add_argument("-o", "--output", help="orientation CSV to write (default: stdout)")
    p.add_argument("--method", choices=METHODS, default=None,
                   help="gyro integration method (default: centred4, the most accurate one for rate samples)")
    p.add_argument("--bias", default="none",
                   help="gyro bias: auto (first rest ≥ 1 s), none, X,Y,Z in rad/s, or rest:T0,T1 (a rest window, s)")
    p.add_argument("--q0", default="1,0,0,0",
                   help="initial orientation W,X,Y,Z (default identity); for a BROAD trial 'ref' starts at the "
                        "first valid reference orientation (rows before it are NaN)")
    p.add_argument("--estimator", choices=ALL_ESTIMATORS, default="gyro",
                   help="gyro (integration), vqf or fusion (need accel; give q_ENU_sensor, q0 unused)")
    p.add_argument("--rig", metavar="RIG.toml",
                   help="rig file with one sensor: write body orientations and NAME_x,NAME_y,NAME_z of its points")
    p.set_defaults(run=run)


def _read_input(path: str):
    """(block, BROAD trial or None)."""
    from drivers.broad import is_broad, read_broad

    p = Path(path)
    if p.is_file() and is_broad(p):
        trial = read_broad(p)
        return trial.block, trial
    return read_samples_csv(p), None


def _q0(text: str, trial) -> tuple[np.ndarray, int]:
    if text.strip() == "ref":
        if trial is None:
            raise InputError("--q0 ref needs a BROAD trial (.hdf5) as input; give --q0 W,X,Y,Z")
        valid = np.flatnonzero(np.isfinite(trial.opt_quat).all(axis=1))
        if not len(valid):
            raise InputError(f"{trial.name}: no valid reference orientation for --q0 ref")
        return trial.opt_quat[valid[0]], int(valid[0])
    q0 = np.array(parse_floats(text, 4, "--q0"))
    if not np.isclose(np.linalg.norm(q0), 1.0, atol=1e-6):
        raise InputError(f"--q0 must be a unit quaternion W,X,Y,Z, got norm {np.linalg.norm(q0):.6g}")
    return q0, 0


def run(args) -> int:
    block, trial = _read_input(args.samples)
    if len(block) == 0:
        raise InputError(f"{args.samples}: no samples")
    q0, start = _q0(args.q0, trial)
    if args.method is not None and args.method not in RATE_METHODS and args.estimator == "gyro":
        if args.method == "deltaq" and block.delta_q_wxyz is None or args.method == "deltatheta":
            raise InputError(f"--method {args.method} needs device increments, which {args.samples} does not "
                             f"have; use one of {', '.join(RATE_METHODS)}")
    bias = resolve_bias(args.bias, block.t_s, block.gyro_rad_s)
    sub = block if start == 0 else SampleBlock(
        t_s=block.t_s[start:], gyro_rad_s=block.gyro_rad_s[start:],
        accel_m_s2=None if block.accel_m_s2 is None else block.accel_m_s2[start:],
        mag=None if block.mag is None else block.mag[start:], mag_unit=block.mag_unit,
        flags=block.flags[start:], sensor_id=block.sensor_id)
    q = np.full((len(block), 4), np.nan)
    q[start:] = estimate(args.estimator, sub, q0=q0, bias_rad_s=bias.bias_rad_s, method=args.method)
    _, report = integrate(sub.t_s, sub.gyro_rad_s, method=args.method if args.method in RATE_METHODS else None,
                          q0=q0, bias_rad_s=bias.bias_rad_s)   # the report of gaps and drops for stderr
    points = None
    if args.rig:
        from rig.model import load_rig

        rig = load_rig(args.rig)
        if len(rig.sensors) != 1:
            raise InputError(f"{args.rig}: rig has {len(rig.sensors)} sensors ({', '.join(rig.sensors)}); "
                             f"{args.samples} holds one sensor")
        poses = rig.world_poses(np.where(np.isnan(q), quat.IDENTITY, q))
        driven = next(b for b in rig.bodies if b.sensor == rig.sensors[0])
        q_body = quat.multiply(q, quat.conjugate(driven.q_body_sensor))
        points = {name: np.where(np.isnan(q[:, :1]), np.nan, path)
                  for name, path in rig.traced_paths(poses=poses).items()}
        q = q_body
    with open_output(args.output) as out:
        write_orientation_csv(out, block.t_s, q, points)
    name = args.samples
    what = f"{args.estimator}" + (f" ({report.summary()})" if args.estimator == "gyro" else
                                  f"; {len(report.gap_indices)} gaps, "
                                  f"{report.dropped_out_of_order + report.dropped_invalid} samples dropped")
    print(f"imurig integrate: {name}: {int(np.isfinite(q[:, 0]).sum())} orientations by {what}; "
          f"{bias.summary()}", file=sys.stderr)
    if trial is not None and (args.estimator != "gyro" or args.q0.strip() == "ref"):
        from rig.metrics import broad_rmse_deg

        rmse = broad_rmse_deg(q, trial.opt_quat, trial.movement)
        print(f"imurig integrate: BROAD RMSE vs opt_quat: total {rmse['total']:.2f}°, heading "
              f"{rmse['heading']:.2f}°, inclination {rmse['inclination']:.2f}°", file=sys.stderr)
    return 0
