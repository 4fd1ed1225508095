"""Arduino-style text lines: one sample per line of comma-separated numbers, no framing, no checksum (sans-I/O).

The user says what the columns are and in which units: ``columns="t,gx,gy,gz,ax,ay,az"`` (``_`` skips a column;
without ``t`` the host receive time is used), ``gyro_unit`` ``dps|rad_s|raw131`` (MPU6050 counts at ±250 °/s,
131 per °/s), ``accel_unit`` ``g|m_s2|raw16384`` (MPU6050 counts at ±2 g), ``time_unit`` ``s|ms|us``. Fields may
also be separated by tabs, spaces or semicolons (``Serial.print(x); Serial.print("\t")`` sketches).
"""
from __future__ import annotations

import math
import re

from imurig.drivers.decoder import DelimitedDecoder, GapDetector, Unwrapper, host_time
from imurig.drivers.sample import Sample
from imurig.errors import InputError

STANDARD_GRAVITY_M_S2 = 9.80665
MPU6050_LSB_PER_DPS = 131.0            # ±250 °/s full scale
MPU6050_LSB_PER_G = 16384.0            # ±2 g full scale
MAX_LINE_BYTES = 512
ARDUINO_CLOCK_WRAP = 1 << 32           # millis()/micros() are u32 on AVR boards

GYRO_RAD_S_PER_UNIT = {"dps": math.pi / 180.0, "rad_s": 1.0, "raw131": math.pi / 180.0 / MPU6050_LSB_PER_DPS}
ACCEL_M_S2_PER_UNIT = {"g": STANDARD_GRAVITY_M_S2, "m_s2": 1.0,
                       "raw16384": STANDARD_GRAVITY_M_S2 / MPU6050_LSB_PER_G}
S_PER_TIME_UNIT = {"s": 1.0, "ms": 1e-3, "us": 1e-6}
COLUMN_NAMES = ("t", "gx", "gy", "gz", "ax", "ay", "az", "mx", "my", "mz", "qw", "qx", "qy", "qz", "_")
DEFAULT_COLUMNS = "t,gx,gy,gz,ax,ay,az"

_SPLIT = re.compile(rb"[,;\t ]+")


def _choice(value: str, table: dict, param: str) -> float:
    try:
        return table[value]
    except KeyError:
        raise InputError(f"{param} {value!r} is not known; expected one of {', '.join(table)}", param=param) from None


def parse_columns(columns: str) -> list[str]:
    """Validate a ``columns`` option: names from :data:`COLUMN_NAMES`, gx, gy, gz required, groups complete."""
    names = [c.strip() for c in columns.split(",")]
    unknown = [c for c in names if c not in COLUMN_NAMES]
    if unknown:
        raise InputError(f"columns {columns!r}: unknown column(s) {', '.join(unknown)}; "
                         f"use {', '.join(COLUMN_NAMES)} (_ skips a column)", param="columns")
    repeated = sorted({c for c in names if c != "_" and names.count(c) > 1})
    if repeated:
        raise InputError(f"columns {columns!r}: column(s) {', '.join(repeated)} given twice", param="columns")
    for group in (("gx", "gy", "gz"), ("ax", "ay", "az"), ("mx", "my", "mz"), ("qw", "qx", "qy", "qz")):
        present = [c for c in group if c in names]
        if group[0] == "gx" and len(present) != 3:
            raise InputError(f"columns {columns!r}: needs gx,gy,gz (the gyro is what imurig integrates)",
                             param="columns")
        if present and len(present) != len(group):
            raise InputError(f"columns {columns!r}: has {','.join(present)} but not all of {','.join(group)}",
                             param="columns")
    return names


class CsvLineDecoder(DelimitedDecoder):
    """Incremental decoder of numeric text lines, one :class:`Sample` per well-formed line.

    A line is well formed when it has exactly as many fields as ``columns`` and every field is a finite number.
    Anything else (a boot banner, a header, a half line at the start, a line cut by a reset) is counted as skipped
    bytes; blank lines and ``\\r\\n`` endings are fine. A first line that was cut but still parses with the right
    field count cannot be told apart from a good one. Time: the ``t`` column in ``time_unit`` (integer ms/µs
    counters are unwrapped modulo 2³², as Arduino ``millis()``/``micros()`` wrap), with gaps flagged; else the host
    receive time with ``FLAG_HOST_TIME``. Magnetometer columns are passed through (``mag_unit="au"``).
    """

    protocol = "csv"
    detect_preference = 90          # any lines of numbers: the weakest evidence
    max_segment_bytes = MAX_LINE_BYTES

    def __init__(self, sensor_id: str = "imu", columns: str = DEFAULT_COLUMNS, gyro_unit: str = "dps",
                 accel_unit: str = "g", time_unit: str = "s") -> None:
        super().__init__(sensor_id)
        names = parse_columns(columns)
        self.columns = names
        self._n = len(names)
        self._k_gyro = _choice(gyro_unit, GYRO_RAD_S_PER_UNIT, "gyro_unit")
        self._k_accel = _choice(accel_unit, ACCEL_M_S2_PER_UNIT, "accel_unit")
        self._k_time = _choice(time_unit, S_PER_TIME_UNIT, "time_unit")
        self._integer_clock = time_unit in ("ms", "us")
        idx = {c: i for i, c in enumerate(names) if c != "_"}
        self._t = idx.get("t")
        self._g = (idx["gx"], idx["gy"], idx["gz"])
        self._a = (idx["ax"], idx["ay"], idx["az"]) if "ax" in idx else None
        self._m = (idx["mx"], idx["my"], idx["mz"]) if "mx" in idx else None
        self._q = (idx["qw"], idx["qx"], idx["qy"], idx["qz"]) if "qw" in idx else None
        self._used = sorted(idx.values())
        self._clock = Unwrapper(ARDUINO_CLOCK_WRAP)
        self._gaps = GapDetector()

    def _segment(self, line: bytes, n_bytes: int, rx_time_s: float | None, out: list[Sample]) -> None:
        text = line.strip()
        if not text:
            self.stats.bytes_skipped += n_bytes
            return
        fields = _SPLIT.split(text)
        if len(fields) != self._n:
            self.stats.bytes_skipped += n_bytes
            return
        try:
            values = [float(fields[i]) for i in self._used]
        except ValueError:
            self.stats.bytes_skipped += n_bytes
            return
        if not all(math.isfinite(v) for v in values):
            self.stats.bytes_skipped += n_bytes
            return
        v = dict(zip(self._used, values))
        self.stats.frames += 1
        if self._t is not None:
            raw_t = v[self._t]
            if self._integer_clock and raw_t.is_integer() and 0 <= raw_t < ARDUINO_CLOCK_WRAP:
                raw_t = float(self._clock.update(int(raw_t))[0])
            t_s = raw_t * self._k_time
            flags = self._gap_flag(self._gaps, t_s)
        else:
            t_s, flags = host_time(rx_time_s)
        kg, ka = self._k_gyro, self._k_accel
        g = self._g
        accel = mag = quat = None
        if self._a is not None:
            a = self._a
            accel = (v[a[0]] * ka, v[a[1]] * ka, v[a[2]] * ka)
        if self._m is not None:
            mag = tuple(v[i] for i in self._m)
        if self._q is not None:
            q = [v[i] for i in self._q]
            norm = math.sqrt(sum(c * c for c in q))
            quat = tuple(c / norm for c in q) if norm > 0.5 else None
        out.append(Sample(
            sensor_id=self.sensor_id, t_s=t_s,
            gyro_rad_s=(v[g[0]] * kg, v[g[1]] * kg, v[g[2]] * kg),
            accel_m_s2=accel, mag=mag, mag_unit="au" if mag is not None else "", quat_wxyz=quat, flags=flags,
        ))
