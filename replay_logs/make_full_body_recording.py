#!/usr/bin/env python3
"""Turn qmt's 16-IMU full-body example (a MATLAB file) into an imurig recording of 16 Xsens ports.

Each segment's IMU (gyro rad/s, accel m/s², 100 Hz) is encoded as the Xsens MTData2 bytes an MTi would send
(``make_broad_recording.encode_stream``: PacketCounter, SampleTimeFine, Acceleration, RateOfTurn, float32), one port
per segment named after it (``hip``, ``lower_back``, …, as udev names a device by its serial number), each device
switched on at its own time (its own SampleTimeFine origin) and read every 16 ms at its own phase. The rig file
``replay_logs/full_body.toml`` names the same sensors, so a replay matches the ports by itself:

    python replay_logs/make_full_body_recording.py path/to/full_body_example_data.mat \\
        replay_logs/full_body_xsens.mcap --seconds 75

The source is qmt's ``examples/full_body_example_data.mat`` (github dlaidig/qmt; SPDX-FileCopyrightText: 2021 Bo
Yang; MIT, ``replay_logs/full_body/LICENSE.MIT.txt``). What it holds, after qmt's own example: standing 0–4 s,
sitting 12–39 s, walking 55–75 s and 76–98.5 s (times from the first sample).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import scipy.io

sys.path.insert(0, str(Path(__file__).resolve().parent))

from make_broad_recording import TICKS_APART, encode_stream, write_recording  # noqa: E402

#: the segments in the order of the rig file (each parent before its children)
SEGMENTS = ("hip", "lower_back", "upper_back", "head", "upper_arm_left", "forearm_left", "hand_left",
            "upper_arm_right", "forearm_right", "hand_right", "upper_leg_left", "lower_leg_left", "foot_left",
            "upper_leg_right", "lower_leg_right", "foot_right")
FIRST_TICKS = 2_000_000           # SampleTimeFine of the first device's first sample (200 s after power-on)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("mat", type=Path, help="qmt's full_body_example_data.mat")
    ap.add_argument("output", type=Path)
    ap.add_argument("--seconds", type=float, default=None, help="only the first S seconds")
    args = ap.parse_args()
    d = scipy.io.loadmat(args.mat, squeeze_me=True, struct_as_record=False)
    t = np.asarray(d["t"], dtype=np.float64)
    rate_hz = float(1.0 / np.median(np.diff(t)))
    n = len(t) if args.seconds is None else min(len(t), int(round(args.seconds * rate_hz)))
    streams = []
    for k, seg in enumerate(SEGMENTS):
        gyr = np.asarray(d[seg].gyr, dtype=np.float64)[:n]
        acc = np.asarray(d[seg].acc, dtype=np.float64)[:n]
        streams.append(encode_stream(gyr, acc, None, rate_hz, (FIRST_TICKS + k * TICKS_APART) % 2**32))
    metadata = {
        "protocol": ",".join("xsens" for _ in SEGMENTS),
        "ports": ",".join(SEGMENTS),
        "source": f"qmt full-body example (examples/full_body_example_data.mat, github dlaidig/qmt; 2021 Bo Yang), "
                  f"MIT; the first {n / rate_hz:g} s of 16 IMUs, gyro and accelerometer re-encoded as Xsens MTData2 "
                  f"float32",
        "sample_rate_hz": f"{rate_hz:.6f}",
        "made_by": "replay_logs/make_full_body_recording.py",
    }
    write_recording(args.output, list(SEGMENTS), streams, metadata, "qmt full-body IMU (re-encoded)",
                    Path(__file__).resolve().parent / "full_body.toml")
    total = sum(len(s) for s, _ in streams)
    print(f"{args.output}: {len(SEGMENTS)} ports, {n} samples each ({n / rate_hz:g} s), {total} bytes of MTData2, "
          f"{args.output.stat().st_size} bytes on disk")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
