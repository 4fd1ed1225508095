"""Make ``vn310_imu_deltatheta.bin``: a VN-310's IMU output, with its DeltaTheta, as VectorNav binary packets.

The values are real: ``instinct_vn310_imu.csv`` is INSTINCT's test log
``test/data/VectorNav/FixedSize/vn310-imu.csv`` (UniStuttgart-INS/INSTINCT, commit 701b170, MPL-2.0:
``LICENSE.INSTINCT.MPL-2.0.txt``): 18 whole outputs of a VN-310 at 100 Hz, one row each (the file ends inside a
19th), as INSTINCT logged them from the sensor. INSTINCT keeps its own file format, not the wire bytes, so this
script puts each row back on the wire with imurig's own encoder (``imurig.drivers.vectornav.encode_binary``): the
Time group's TimeStartup and the IMU group's fields in the order the sensor sends them (uncompensated mag, accel,
gyro, temperature, pressure, DeltaTime + DeltaTheta, DeltaVel, mag, accel, angular rate), float32 as on the wire.
Run from the repository root: ``python tests/data/vectornav/make_vn310_deltatheta.py``.
"""
from __future__ import annotations

import csv
import struct
from pathlib import Path

from imurig.drivers import vectornav as vn

HERE = Path(__file__).resolve().parent
IMU = vn.GROUP_IMU
#: (IMU group field bit, CSV columns) in the order of the bits
FIELDS = ((1, "IMU::UncompMag::{} [Gauss]"), (2, "IMU::UncompAccel::{} [m/s^2]"), (3, "IMU::UncompGyro::{} [rad/s]"),
          (4, ("IMU::Temp [Celsius]",)), (5, ("IMU::Pres [kPa]",)),
          (6, ("IMU::DeltaTime [s]", *(f"IMU::DeltaTheta::{a} [deg]" for a in "XYZ"))),
          (7, "IMU::DeltaVel::{} [m/s]"), (8, "IMU::Mag::{} [Gauss]"), (9, "IMU::Accel::{} [m/s^2]"),
          (10, "IMU::AngularRate::{} [rad/s]"))


def packets(rows: list[dict]) -> bytes:
    out = bytearray()
    for row in rows:
        fields = {vn.TIME_STARTUP: struct.pack("<Q", int(row["Time::TimeStartup [ns]"]))}
        for bit, cols in FIELDS:
            names = [cols.format(a) for a in "XYZ"] if isinstance(cols, str) else list(cols)
            fields[(IMU, bit)] = struct.pack(f"<{len(names)}f", *(float(row[c]) for c in names))
        out += vn.encode_binary(fields)
    return bytes(out)


def main() -> None:
    with open(HERE / "instinct_vn310_imu.csv", newline="") as f:
        rows = [r for r in csv.DictReader(f) if None not in r.values()]    # (INSTINCT's file ends inside a row)
    (HERE / "vn310_imu_deltatheta.bin").write_bytes(packets(rows))


if __name__ == "__main__":
    main()
