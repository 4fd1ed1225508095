"""``imurig integrate SAMPLES.csv [-o ORIENT.csv] [--method M] [--bias auto|none|X,Y,Z] [--q0 W,X,Y,Z]``."""
from __future__ import annotations

import sys

import numpy as np

from drivers.samples_csv import read_samples_csv
from imurig.commands._common import open_output, parse_floats
from imurig.errors import InputError
from rig.integrate import METHODS, integrate
from rig.orientation_csv import write_orientation_csv


def add_parser(sub) -> None:
    p = sub.add_parser("integrate", help="integrate gyro samples to orientations (t,qw,qx,qy,qz)",
                       description="Integrate body-frame gyro rates to q_ref_body. One output row per input "
                                   "sample; the first row is --q0 at the first sample's time.")
    p.add_argument("samples", metavar="SAMPLES.csv", help="samples CSV (t,gx,gy,gz,… in s, rad/s)")
    p.add_argument("-o", "--output", help="orientation CSV to write (default: stdout)")
    p.add_argument("--method", choices=METHODS, default=None,
                   help="integration method (default: the most accurate one for the input)")
    p.add_argument("--bias", default="none", help="gyro bias: auto (from rest), none, or X,Y,Z in rad/s")
    p.add_argument("--q0", default="1,0,0,0", help="initial orientation W,X,Y,Z (default identity)")
    p.set_defaults(run=run)


def run(args) -> int:
    block = read_samples_csv(args.samples)
    q0 = np.array(parse_floats(args.q0, 4, "--q0"))
    if not np.isclose(np.linalg.norm(q0), 1.0, atol=1e-6):
        raise InputError(f"--q0 must be a unit quaternion W,X,Y,Z, got norm {np.linalg.norm(q0):.6g}")
    if args.bias == "none":
        bias = None
    elif args.bias == "auto":
        raise InputError("--bias auto is not available yet; give --bias X,Y,Z in rad/s or --bias none")
    else:
        bias = np.array(parse_floats(args.bias, 3, "--bias"))
    q, report = integrate(block.t_s, block.gyro_rad_s, method=args.method, q0=q0, bias_rad_s=bias)
    t = block.t_s[report.kept_indices]
    with open_output(args.output) as out:
        write_orientation_csv(out, t, q)
    print(f"imurig integrate: {args.samples}: {len(q)} orientations; {report.summary()}", file=sys.stderr)
    return 0
